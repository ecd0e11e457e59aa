"""Typed, validated scenario configs for HeMAC Simple Fleet and the presets rpt ships.

Every number of the environment's rules is a field here (SPEC.md section 3); a preset is only a set of values.
A bad value is refused with a :class:`ScenarioError` whose message names the field, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from rpt_cli.errors import did_you_mean

Point = tuple[float, float]

#: Simple Fleet search area (SPEC.md section 2), world frame (x east, y up).
PENTAGON: tuple[Point, ...] = ((100.0, 100.0), (250.0, 100.0), (820.0, 480.0), (600.0, 800.0), (100.0, 620.0))

#: The reference's road graph, in world coordinates (x east, y up) like every other position here: no y flip
#: (SPEC.md section 2). It exists in every scenario: the base and obstacles avoid it.
ROAD_NODES: dict[int, Point] = {
    1: (200.0, 200.0),
    2: (200.0, 500.0),
    3: (300.0, 500.0),
    4: (400.0, 500.0),
    5: (400.0, 650.0),
    6: (400.0, 300.0),
    7: (600.0, 650.0),
}
ROAD_EDGES: tuple[tuple[int, int], ...] = ((1, 2), (2, 3), (3, 4), (4, 5), (4, 6), (5, 7))


class ScenarioError(ValueError):
    """A scenario config value (or name) that the environment refuses."""


@dataclass(frozen=True)
class ScenarioConfig:
    """One HeMAC scenario. Units: world units (1 unit = 1 m = 1 px), seconds, radians."""

    name: str = "simple_fleet_2q2o"
    """Preset name this config came from (free text for custom configs)."""
    n_observers: int = 2
    """Number of observer agents (high-altitude scouts)."""
    n_drones: int = 2
    """Number of drone agents (quadcopters that capture targets)."""
    n_targets: int = 1
    """Number of moving targets (points of interest)."""
    area_width: float = 1000.0
    """Map width in world units."""
    area_height: float = 1000.0
    """Map height in world units."""
    search_area: tuple[Point, ...] = PENTAGON
    """Search polygon vertices (world frame). Drones must stay inside it; targets move inside it."""
    time_factor: float = 1.0
    """Seconds per step (dt). Simple Fleet uses 1."""
    max_cycles: int = 600
    """Truncation after this many non-terminal cycles."""
    min_obstacles: int = 0
    """Fewest obstacles drawn at reset (inclusive)."""
    max_obstacles: int = 0
    """Most obstacles drawn at reset (inclusive; the reference's exclusive bound is fixed, SPEC.md section 13)."""
    obstacle_min_size: int = 10
    """Smallest obstacle side (inclusive integer)."""
    obstacle_max_size: int = 149
    """Largest obstacle side (inclusive integer)."""
    observer_comm_range: float = 150.0
    """With obstacles, an observer relays its estimate only within this distance of an obstacle centre."""
    observer_speed: float = 10.0
    """Observer constant speed (units/s)."""
    observer_turn_rate: float = math.pi / 10
    """Observer turn per step for actions 0 (right) and 1 (left), radians."""
    observer_hfov: float = math.pi / 6
    """Observer camera horizontal field of view; detection is within ±hfov/2 of the heading."""
    observer_sensing_range: float = 200.0
    """Observer camera range: a target is seen at distance < this."""
    observer_size: float = 24.0
    """Observer body side; the observer leaves the map when its centre is within size/2 of an edge."""
    target_speed: float = 2.0
    """Target speed per move; a target moves once per agent turn (8 units/cycle with 4 agents)."""
    target_size: float = 8.0
    """Target body side."""
    target_heading_noise: float = 0.02
    """Std of the Gaussian heading perturbation per target move, radians."""
    drone_discrete_actions: bool = True
    """Discrete(5) drone actions (Simple Fleet) or continuous Box(±max_speed, (3,))."""
    drone_max_speed: float = 10.0
    """Bound of the continuous drone action (desired velocity); velocity itself is not clipped."""
    drone_max_thrust: float = 4.0
    """Acceleration norm limit (with the reference's y-rescaling quirk)."""
    drone_max_charge: float = 100.0
    """Battery capacity; one unit is drained per flying step."""
    drone_size: float = 1.0
    """Drone body side (40 cm rounded up to 1 px)."""
    drone_capture_radius: float = 50.0
    """A target closer than this to a drone is captured."""
    drone_drag: float = 0.02
    """Quadratic drag coefficient (a -= drag * v * |v|)."""
    drone_wind_std: float = 0.1
    """Std of the Gaussian wind acceleration per axis per step."""
    drone_lag: float = 0.6
    """Actuation lag: a = lag * a_new + (1 - lag) * a_previous."""
    charging_distance: float = 50.0
    """A recharge request charges when the drone is closer than this to the base rect."""
    charge_rate: float = 9.0
    """Charge gained per charging step."""
    capture_recharge: float = 0.0
    """Charge gained by the capturing drone per capture (0 = reference rules; the seed paper's text reads >0)."""
    base_size: float = 100.0
    """Side of the square charging station."""
    capture_reward: float = 10.0
    """Team reward per capture, paid to every agent."""
    out_of_map_penalty: float = -20.0
    """Individual reward when an agent leaves the map (episode terminates)."""
    out_of_search_area_penalty: float = -10.0
    """Drone individual reward when it leaves the search area (episode terminates)."""
    obstacle_penalty: float = -20.0
    """Drone individual reward per obstacle hit (episode terminates)."""
    obs_clip: float = 50.0
    """Clip of the drone's relative broadcast-target and base entries."""
    drone_range_cap: float = 50.0
    """Cap of the drone's four half-plane distance entries."""
    roads: bool = True
    """Whether the reference road graph is present (the base and obstacles avoid it)."""
    extra: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)
    """Unused; kept so that dataclasses.replace works on configs loaded from newer files."""

    def __post_init__(self) -> None:
        def bad(fname: str, why: str) -> ScenarioError:
            return ScenarioError(f"scenario field '{fname}' = {getattr(self, fname)!r} is invalid: {why}")

        for fname in ("n_observers", "n_drones", "n_targets", "max_cycles", "min_obstacles", "max_obstacles"):
            v = getattr(self, fname)
            if not isinstance(v, int) or isinstance(v, bool):
                raise bad(fname, "must be an integer")
        if self.n_drones < 1 or self.n_drones > 32:
            raise bad("n_drones", "must be between 1 and 32")
        if self.n_observers < 0 or self.n_observers > 32:
            raise bad("n_observers", "must be between 0 and 32")
        if self.n_targets < 1 or self.n_targets > 16:
            raise bad("n_targets", "must be between 1 and 16")
        if self.max_cycles < 1:
            raise bad("max_cycles", "must be at least 1")
        if self.min_obstacles < 0:
            raise bad("min_obstacles", "must be >= 0")
        if self.max_obstacles < self.min_obstacles or self.max_obstacles > 64:
            raise bad("max_obstacles", f"must be between min_obstacles ({self.min_obstacles}) and 64")
        if not (1 <= self.obstacle_min_size <= self.obstacle_max_size):
            raise bad("obstacle_min_size", "must be >= 1 and <= obstacle_max_size")
        positive = (
            "area_width",
            "area_height",
            "time_factor",
            "observer_speed",
            "observer_sensing_range",
            "observer_size",
            "target_size",
            "drone_max_speed",
            "drone_max_thrust",
            "drone_max_charge",
            "drone_size",
            "drone_capture_radius",
            "charging_distance",
            "base_size",
            "obs_clip",
            "drone_range_cap",
        )
        for fname in positive:
            v = getattr(self, fname)
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
                raise bad(fname, "must be a finite number > 0")
        non_negative = (
            "observer_comm_range",
            "observer_turn_rate",
            "target_speed",
            "target_heading_noise",
            "drone_drag",
            "drone_wind_std",
            "charge_rate",
            "capture_recharge",
            "capture_reward",
        )
        for fname in non_negative:
            v = getattr(self, fname)
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
                raise bad(fname, "must be a finite number >= 0")
        if not (0 < self.observer_hfov <= 2 * math.pi):
            raise bad("observer_hfov", "must be in (0, 2π]")
        if not (0 < self.drone_lag <= 1):
            raise bad("drone_lag", "must be in (0, 1]")
        for fname in ("out_of_map_penalty", "out_of_search_area_penalty", "obstacle_penalty"):
            v = getattr(self, fname)
            if not isinstance(v, int | float) or not math.isfinite(v):
                raise bad(fname, "must be a finite number")
        poly = self.search_area
        if len(poly) < 3:
            raise bad("search_area", "needs at least 3 vertices")
        for p in poly:
            if len(p) != 2 or not all(math.isfinite(c) for c in p):
                raise bad("search_area", "vertices must be finite (x, y) pairs")
            if not (0 <= p[0] <= self.area_width and 0 <= p[1] <= self.area_height):
                raise bad("search_area", f"vertex {p} lies outside the {self.area_width}x{self.area_height} map")
        if polygon_area(poly) <= 0:
            raise bad("search_area", "polygon has zero area")
        # Observers spawn inside the search area, and an observer within size/2 of an edge is out of the map.
        half = self.observer_size / 2
        if self.n_observers and not any(
            half < x < self.area_width - half and half < y < self.area_height - half for x, y in poly
        ):
            raise bad("search_area", "no vertex is far enough from the map edge for an observer to spawn")

    @property
    def n_agents(self) -> int:
        """Agents per copy: observers then drones."""
        return self.n_observers + self.n_drones

    @property
    def agents(self) -> list[str]:
        """Agent names in cycle order (observers act first)."""
        return [f"observer_{i}" for i in range(self.n_observers)] + [f"drone_{i}" for i in range(self.n_drones)]

    @property
    def drone_obs_dim(self) -> int:
        """Drone observation length: 9 + 2 * n_drones."""
        return 9 + 2 * self.n_drones

    def replace(self, **changes: Any) -> ScenarioConfig:
        """A copy with some fields changed; unknown field names are refused."""
        check_fields(changes)
        return dataclasses.replace(self, **changes)


OBSERVER_OBS_DIM = 11
"""Observer observation length (SPEC.md section 5)."""


def polygon_area(poly: tuple[Point, ...]) -> float:
    """Unsigned shoelace area."""
    s = 0.0
    for i in range(len(poly)):
        x0, y0 = poly[i]
        x1, y1 = poly[(i + 1) % len(poly)]
        s += x0 * y1 - x1 * y0
    return abs(s) / 2


def polygon_centroid(poly: tuple[Point, ...]) -> Point:
    """Area centroid of a simple polygon (the broadcast slot's value at reset, SPEC.md section 6)."""
    a = cx = cy = 0.0
    for i in range(len(poly)):
        x0, y0 = poly[i]
        x1, y1 = poly[(i + 1) % len(poly)]
        c = x0 * y1 - x1 * y0
        a += c
        cx += (x0 + x1) * c
        cy += (y0 + y1) * c
    a /= 2
    return (cx / (6 * a), cy / (6 * a))


_FIELDS = {f.name for f in dataclasses.fields(ScenarioConfig)} - {"extra"}


def check_fields(values: dict[str, Any]) -> None:
    """Refuse unknown field names with a close-match suggestion."""
    for key in values:
        if key not in _FIELDS:
            known = sorted(_FIELDS)
            raise ScenarioError(f"unknown scenario field '{key}'; {did_you_mean(key, known)}known: {', '.join(known)}")


_SIMPLE = ScenarioConfig()

PRESETS: dict[str, ScenarioConfig] = {
    # The seed paper's team: Simple Fleet numbers with 2 drones + 2 observers (SPEC.md sections 3 and 13).
    "simple_fleet_2q2o": _SIMPLE,
    # The reference repository's Simple Fleet block as written (1 drone + 1 observer).
    "simple_fleet_1q1o": dataclasses.replace(_SIMPLE, name="simple_fleet_1q1o", n_observers=1, n_drones=1),
    "simple_fleet_3q1o": dataclasses.replace(_SIMPLE, name="simple_fleet_3q1o", n_observers=1, n_drones=3),
    "simple_fleet_5q2o": dataclasses.replace(_SIMPLE, name="simple_fleet_5q2o", n_observers=2, n_drones=5),
    # Fleet: obstacles that block drones and targets and act as the observers' only relays, two targets.
    "fleet_3q1o": dataclasses.replace(
        _SIMPLE, name="fleet_3q1o", n_observers=1, n_drones=3, n_targets=2, min_obstacles=2, max_obstacles=4
    ),
}


def get_preset(name: str) -> ScenarioConfig:
    """The preset called ``name``; an unknown name is refused with the closest match."""
    if name in PRESETS:
        return PRESETS[name]
    raise ScenarioError(
        f"unknown scenario '{name}'; {did_you_mean(name, sorted(PRESETS))}choices: {', '.join(sorted(PRESETS))}"
    )


def make_config(scenario: str | ScenarioConfig = "simple_fleet_2q2o", **overrides: Any) -> ScenarioConfig:
    """A preset (by name) or a config, with field overrides applied and validated."""
    base = get_preset(scenario) if isinstance(scenario, str) else scenario
    if not overrides:
        return base
    if "search_area" in overrides:
        overrides["search_area"] = tuple(tuple(float(c) for c in p) for p in overrides["search_area"])
    return base.replace(**overrides)
