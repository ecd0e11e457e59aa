"""Rule-by-rule oracle tests of HeMAC Simple Fleet (the rules of `envs/hemac/SPEC.md`, sections 2–11 and
the project's decisions in section 13).

Each test builds an exact situation by writing the batched core's public state arrays after a reset, steps one
cycle (or a few) with ``auto_reset=False``, and compares against numbers computed by hand here from the spec's
formulas, never by calling the code under test. Randomness is switched off where a rule does not need it (wind,
target heading noise, target speed) so that every expected value is exact.

World frame: x east, y up. The Simple Fleet search area is the pentagon (100,100), (250,100), (820,480),
(600,800), (100,620).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest

from envs.hemac import (
    PRESETS,
    HeMACCore,
    ScenarioError,
    get_preset,
    make_config,
    parallel_env,
)

# ---------------------------------------------------------------- independent oracles

#: SPEC.md section 2, written out again here (not imported) so that the preset is checked against the spec.
PENTAGON = ((100.0, 100.0), (250.0, 100.0), (820.0, 480.0), (600.0, 800.0), (100.0, 620.0))

#: SPEC.md section 2 road graph: the nodes are world coordinates as given (no vertical flip).
_ROAD_NODES = {1: (200, 200), 2: (200, 500), 3: (300, 500), 4: (400, 500), 5: (400, 650), 6: (400, 300),
               7: (600, 650)}  # fmt: skip
_ROAD_EDGES = ((1, 2), (2, 3), (3, 4), (4, 5), (4, 6), (5, 7))
ROADS_WORLD = [(*_ROAD_NODES[a], *_ROAD_NODES[b]) for a, b in _ROAD_EDGES]

#: Quiet world: no wind, no heading noise, static targets, so that positions are exactly computable.
QUIET = {"drone_wind_std": 0.0, "target_heading_noise": 0.0, "target_speed": 0.0}

#: Agent order: observers first, then drones.
OBS0, OBS1, DRN0, DRN1 = 0, 1, 2, 3


def inside_pentagon(x: float, y: float, closed: bool = False) -> bool:
    """The pentagon is convex and counter-clockwise: inside means left of every edge (cross product > 0).

    ``closed`` also accepts points on the boundary: integer target spawns can land exactly on the y = 100 or
    x = 100 edge, and the spec does not say which side of the boundary they belong to.
    """
    n = len(PENTAGON)
    for k in range(n):
        (ax, ay), (bx, by) = PENTAGON[k], PENTAGON[(k + 1) % n]
        cross = (bx - ax) * (y - ay) - (by - ay) * (x - ax)
        if cross < 0 or (cross == 0 and not closed):
            return False
    return True


def rect_touches_axis_segment(rect: Sequence[float], seg: Sequence[float]) -> bool:
    """Closed rect (x0, y0, x1, y1) against an axis-aligned segment (every road edge is vertical or horizontal)."""
    x0, y0, x1, y1 = rect
    sx0, sy0, sx1, sy1 = seg
    lo_x, hi_x = min(sx0, sx1), max(sx0, sx1)
    lo_y, hi_y = min(sy0, sy1), max(sy0, sy1)
    return lo_x <= x1 and x0 <= hi_x and lo_y <= y1 and y0 <= hi_y


def test_oracles_themselves() -> None:
    # The oracles above must be right for the rest to mean anything.
    assert inside_pentagon(397.2, 458.2)
    assert not inside_pentagon(50.0, 500.0)
    assert inside_pentagon(169.0, 100.0, closed=True) and not inside_pentagon(169.0, 100.0)
    assert not inside_pentagon(700.0, 200.0)  # below the (250,100)-(820,480) edge
    assert all(s[0] == s[2] or s[1] == s[3] for s in ROADS_WORLD)
    assert rect_touches_axis_segment((150, 300, 250, 400), ROADS_WORLD[0])  # x = 200, y in [200, 500]
    assert not rect_touches_axis_segment((210, 300, 250, 400), ROADS_WORLD[0])


# ---------------------------------------------------------------- building exact situations


def quiet_core(scenario: str = "simple_fleet_2q2o", seed: int = 0, **overrides: object) -> HeMACCore:
    """One copy, reset with ``seed``, then placed in the standard quiet layout (see :func:`place_quiet`)."""
    cfg = make_config(scenario, **{**QUIET, **overrides})
    core = HeMACCore(cfg, num_envs=1)
    core.reset(seeds=[seed])
    place_quiet(core)
    return core


def place_quiet(core: HeMACCore) -> None:
    """A layout where nothing happens unless a test arranges it.

    * observers at (300 + 200 o, 850) heading north (π/2): every target is inside the pentagon (y <= 800), so a
      north-facing observer above it never sees one; with action 2 (straight) it survives 13 cycles
      (850 + 10 k + 12 <= 1000);
    * drones at (300 + 50 d, 400) at rest, full charge, far from the base and the targets;
    * base centred at (650, 600); targets at (200, 200 + 60 t), heading 0; no obstacles; frame 0.
    """
    i = 0
    core.n_obstacles[i] = 0
    core.obstacles[i] = 0.0
    for o in range(core.n_observers):
        core.observer_pos[i, o] = (300.0 + 200.0 * o, 850.0)
        core.observer_heading[i, o] = math.pi / 2
        core.observer_estimate[i, o] = (0.0, 0.0)
        core.observer_has_estimate[i, o] = False
    for d in range(core.n_drones):
        core.drone_pos[i, d] = (300.0 + 50.0 * d, 400.0)
        core.drone_vel[i, d] = (0.0, 0.0)
        core.drone_acc[i, d] = (0.0, 0.0)
        core.drone_charge[i, d] = core.config.drone_max_charge
        core.drone_charging[i, d] = False
    core.base[i] = (650.0, 600.0)
    for t in range(core.config.n_targets):
        core.target_pos[i, t] = (200.0, 200.0 + 60.0 * t)
        core.target_heading[i, t] = 0.0
    core.frame[i] = 0


def cycle(core: HeMACCore, observers: int | Sequence[int] = 2, drones: object = 0):
    """One cycle of copy 0 (no auto-reset). ``observers``/``drones``: one action for all, or one per agent."""
    no, nd = core.n_observers, core.n_drones
    oa = np.broadcast_to(np.asarray(observers, dtype=np.int64), (no,)).reshape(1, no)
    if core.config.drone_discrete_actions:
        da = np.broadcast_to(np.asarray(drones, dtype=np.int64), (nd,)).reshape(1, nd)
    else:
        da = np.broadcast_to(np.asarray(drones, dtype=np.float64), (nd, 3)).reshape(1, nd, 3)
    return core.step(oa, da, auto_reset=False)


# ---------------------------------------------------------------- presets (SPEC.md sections 3 and 13)


def test_default_preset_is_the_seed_papers_simple_fleet_2q2o() -> None:
    cfg = get_preset("simple_fleet_2q2o")
    assert cfg == make_config()
    assert (cfg.n_observers, cfg.n_drones, cfg.n_targets) == (2, 2, 1)
    assert cfg.search_area == PENTAGON
    assert (cfg.area_width, cfg.area_height, cfg.time_factor, cfg.max_cycles) == (1000.0, 1000.0, 1.0, 600)
    assert (cfg.min_obstacles, cfg.max_obstacles) == (0, 0)
    assert (cfg.observer_speed, cfg.observer_comm_range, cfg.observer_sensing_range) == (10.0, 150.0, 200.0)
    assert cfg.observer_hfov == pytest.approx(math.pi / 6)
    assert (cfg.target_speed, cfg.target_size, cfg.target_heading_noise) == (2.0, 8.0, 0.02)
    assert cfg.drone_discrete_actions
    assert (cfg.drone_max_speed, cfg.drone_max_thrust, cfg.drone_max_charge) == (10.0, 4.0, 100.0)
    assert (cfg.drone_capture_radius, cfg.charging_distance, cfg.charge_rate, cfg.base_size) == (50, 50, 9, 100)
    assert cfg.capture_recharge == 0.0
    assert (cfg.capture_reward, cfg.out_of_map_penalty, cfg.out_of_search_area_penalty) == (10, -20, -10)
    assert cfg.obstacle_penalty == -20
    teams = {name: (p.n_drones, p.n_observers) for name, p in PRESETS.items()}
    assert teams["simple_fleet_1q1o"] == (1, 1)
    assert teams["simple_fleet_3q1o"] == (3, 1)
    assert teams["simple_fleet_5q2o"] == (5, 2)
    assert any(p.max_obstacles > 0 for name, p in PRESETS.items() if name.startswith("fleet_"))


# ---------------------------------------------------------------- battery (SPEC.md section 6, base)


def test_battery_drains_one_per_flying_step_braking_included() -> None:
    core = quiet_core()
    # drone_0 flies NE (action 1), drone_1 brakes (action 0) 400 away from the base: both lose 1 per step.
    for k in range(1, 4):
        cycle(core, drones=[1, 0])
        assert core.drone_charge[0].tolist() == [100.0 - k, 100.0 - k]
    assert core.drone_pos[0, 1].tolist() == [350.0, 400.0]  # braking from rest, no wind: it stays


def test_battery_charges_nine_per_step_at_the_base_up_to_max_charge() -> None:
    core = quiet_core()
    # Base rect [600, 700] x [550, 650]; drone_0 at (650, 699) is 699 - 650 = 49 < 50 from its top edge.
    core.drone_pos[0, 0] = (650.0, 699.0)
    core.drone_vel[0, 0] = (2.0, -1.0)  # stored velocity is kept while charging
    core.drone_charge[0, 0] = 10.0
    expected = [19.0, 28.0, 37.0, 46.0, 55.0, 64.0, 73.0, 82.0, 91.0, 100.0, 100.0]  # 10 + 9 k, capped at 100
    for want in expected:
        cycle(core, drones=[0, 1])
        assert core.drone_charge[0, 0] == want
        assert core.drone_pos[0, 0].tolist() == [650.0, 699.0]  # no move while charging
        assert core.drone_vel[0, 0].tolist() == [2.0, -1.0]
        assert core.drone_charging[0, 0]
    assert core.drone_charge[0, 1] == 100.0 - len(expected)  # drone_1 flew and drained meanwhile


def test_recharge_request_just_outside_charging_distance_brakes_and_drains() -> None:
    core = quiet_core()
    core.drone_pos[0, 0] = (650.0, 700.5)  # 50.5 from the base rect's top edge: not < 50
    core.drone_charge[0, 0] = 10.0
    res = cycle(core, drones=[0, 0])
    assert core.drone_charge[0, 0] == 9.0
    assert not core.drone_charging[0, 0]
    assert core.drone_pos[0, 0].tolist() == [650.0, 700.5]  # braked from rest
    assert not res.terminated[0]


def test_charge_nine_above_cap_is_capped() -> None:
    core = quiet_core()
    core.drone_pos[0, 0] = (650.0, 600.0)  # inside the base rect: distance 0
    core.drone_charge[0, 0] = 95.0
    cycle(core, drones=[0, 0])
    assert core.drone_charge[0, 0] == 100.0  # min(95 + 9, 100)


def test_drone_at_zero_charge_is_frozen_not_penalised_nor_terminated() -> None:
    core = quiet_core()
    core.drone_charge[0, 0] = 0.0
    core.drone_vel[0, 0] = (3.0, -2.0)
    core.drone_acc[0, 0] = (0.5, 0.25)
    for _ in range(3):
        res = cycle(core, drones=[1, 0])
        assert core.drone_pos[0, 0].tolist() == [300.0, 400.0]
        assert core.drone_vel[0, 0].tolist() == [3.0, -2.0]
        assert core.drone_acc[0, 0].tolist() == [0.5, 0.25]
        assert core.drone_charge[0, 0] == 0.0
        assert res.rewards[0].tolist() == [0.0, 0.0, 0.0, 0.0]
        assert not res.terminated[0] and not res.truncated[0]
        assert res.end_reason[0] == 0


def test_drone_runs_down_to_zero_then_freezes() -> None:
    core = quiet_core()
    core.drone_charge[0, 0] = 2.0
    cycle(core, drones=[1, 0])
    cycle(core, drones=[1, 0])
    assert core.drone_charge[0, 0] == 0.0
    frozen_at = core.drone_pos[0, 0].copy()
    assert frozen_at[0] > 300.0 and frozen_at[1] > 400.0  # it did fly NE for two steps
    cycle(core, drones=[1, 0])
    assert core.drone_pos[0, 0].tolist() == frozen_at.tolist()
    assert core.drone_charge[0, 0] == 0.0


def test_frozen_drone_still_captures_a_target_within_50() -> None:
    core = quiet_core()
    core.drone_charge[0, 0] = 0.0
    core.target_pos[0, 0] = (300.0, 430.0)  # 30 from the frozen drone_0
    res = cycle(core, drones=[1, 0])
    assert res.captures[0].tolist() == [1, 0]
    assert res.rewards[0].tolist() == [10.0, 10.0, 10.0, 10.0]
    assert core.drone_pos[0, 0].tolist() == [300.0, 400.0]


def test_frozen_drone_at_the_base_still_charges() -> None:
    core = quiet_core()
    core.drone_pos[0, 0] = (650.0, 699.0)
    core.drone_charge[0, 0] = 0.0
    cycle(core, drones=[0, 0])
    assert core.drone_charge[0, 0] == 9.0
    cycle(core, drones=[0, 0])
    assert core.drone_charge[0, 0] == 18.0


def test_continuous_recharge_component_above_zero_requests_charge() -> None:
    core = quiet_core(drone_discrete_actions=False)
    core.drone_pos[0, 0] = (650.0, 600.0)
    core.drone_pos[0, 1] = (655.0, 600.0)
    core.drone_charge[0] = (50.0, 50.0)
    cycle(core, drones=[[0.0, 0.0, 0.1], [0.0, 0.0, 0.0]])
    assert core.drone_charge[0].tolist() == [59.0, 49.0]  # 0.1 > 0 charges; 0.0 is no request


# ---------------------------------------------------------------- kinematics (SPEC.md section 6, steps 1-5)


def test_one_drone_step_from_rest_matches_the_hand_computation() -> None:
    core = quiet_core()
    cycle(core, drones=[1, 0])
    # Action 1: desired u = (10, 10); v0 = (0, 0); previous a = (0, 0); dt = 1; drag 0.02; max thrust 4.
    # 1. commanded a = (u - v)/dt + 0.02 u |u| = 10 + 2 = 12 on each axis.
    # 2. |(12, 12)| = 16.97 > 4: ax = 12 * 4 / sqrt(12² + 12²) = 2.828427;
    #    quirk: ay uses the already-rescaled ax: ay = 12 * 4 / sqrt(2.828427² + 12²) = 48 / sqrt(152) = 3.893314.
    ax = 12.0 * 4.0 / math.sqrt(288.0)
    ay = 48.0 / math.sqrt(152.0)
    assert ax == pytest.approx(2.828427, abs=1e-6) and ay == pytest.approx(3.893314, abs=1e-6)
    assert math.hypot(ax, ay) == pytest.approx(4.8123, abs=1e-4)  # slightly more than max_thrust
    # 3. drag on v0 = 0 is 0, wind is off. 4. lag: a = 0.6 a_new + 0.4 * 0 = (1.697056, 2.335989).
    ax, ay = 0.6 * ax, 0.6 * ay
    # 5. position += v dt + a dt² / 2 = (0.848528, 1.167994); v += a dt.
    assert core.drone_pos[0, 0, 0] == pytest.approx(300.0 + 0.848528, abs=1e-6)
    assert core.drone_pos[0, 0, 1] == pytest.approx(400.0 + 1.167994, abs=1e-6)
    assert core.drone_vel[0, 0].tolist() == pytest.approx([ax, ay], abs=1e-12)
    assert core.drone_acc[0, 0].tolist() == pytest.approx([1.697056, 2.335989], abs=1e-6)
    assert core.drone_charge[0, 0] == 99.0


def test_second_drone_step_uses_drag_and_the_previous_acceleration() -> None:
    core = quiet_core()
    cycle(core, drones=[1, 0])
    cycle(core, drones=[1, 0])
    # After step 1 (previous test): v1 = a1 = 0.6 * (2.828427, 3.893314) = (1.697056, 2.335989),
    # p1 = (300.848528, 401.167994).
    vx1, vy1 = 0.6 * 12 * 4 / math.sqrt(288), 0.6 * 48 / math.sqrt(152)
    px1, py1 = 300 + vx1 / 2, 400 + vy1 / 2
    # Step 2: commanded = (10 - v1) + 0.02 * 10 * 10 = (10.302944, 9.664011); norm 14.13 > 4.
    cx, cy = 10 - vx1 + 2, 10 - vy1 + 2
    cx = cx * 4 / math.hypot(cx, cy)
    cy = cy * 4 / math.hypot(cx, cy)  # the quirk again
    # drag 0.02 v |v| is subtracted, then the lag mixes in the previous acceleration with weight 0.4.
    ax2 = 0.6 * (cx - 0.02 * vx1 * abs(vx1)) + 0.4 * vx1
    ay2 = 0.6 * (cy - 0.02 * vy1 * abs(vy1)) + 0.4 * vy1
    assert core.drone_pos[0, 0].tolist() == pytest.approx([px1 + vx1 + ax2 / 2, py1 + vy1 + ay2 / 2], abs=1e-9)
    assert core.drone_vel[0, 0].tolist() == pytest.approx([vx1 + ax2, vy1 + ay2], abs=1e-9)
    assert core.drone_acc[0, 0].tolist() == pytest.approx([ax2, ay2], abs=1e-9)


def test_diagonal_flight_overshoots_like_the_reference() -> None:
    # SPEC.md section 6, measured on the reference: |v| overshoots to about 15.4 at step 5, then settles near
    # the steady diagonal speed sqrt(2) * 10 = 14.1 (no wind here, so the numbers are exact for this code).
    core = quiet_core()
    core.drone_pos[0, 0] = (200.0, 200.0)
    speeds = []
    for _ in range(15):
        cycle(core, drones=[1, 0])
        speeds.append(math.hypot(*core.drone_vel[0, 0]))
    assert int(np.argmax(speeds)) == 4
    assert speeds[4] == pytest.approx(15.4, abs=0.05)
    assert speeds[-1] == pytest.approx(math.sqrt(2) * 10, abs=0.1)
    assert core.drone_vel[0, 0].tolist() == pytest.approx([10.0, 10.0], abs=0.15)


@pytest.mark.parametrize(("action", "sx", "sy"), [(1, 1, 1), (2, 1, -1), (3, -1, 1), (4, -1, -1)])
def test_discrete_drone_actions_are_the_four_diagonals(action: int, sx: int, sy: int) -> None:
    core = quiet_core()
    cycle(core, drones=[action, 0])
    # Same magnitudes as the NE step above, signs per the action table (1 NE, 2 SE, 3 NW, 4 SW).
    dx, dy = core.drone_pos[0, 0] - (300.0, 400.0)
    assert dx == pytest.approx(sx * 0.848528, abs=1e-6)
    assert dy == pytest.approx(sy * 1.167994, abs=1e-6)


def test_discrete_magnitudes_do_not_depend_on_max_speed() -> None:
    # SPEC.md section 6: the discrete table is a fixed ±10 per axis whatever drone_max_speed is.
    core = quiet_core(drone_max_speed=3.0)
    cycle(core, drones=[1, 0])
    assert (core.drone_pos[0, 0] - (300.0, 400.0)).tolist() == pytest.approx([0.848528, 1.167994], abs=1e-6)


def test_continuous_small_command_is_not_rescaled() -> None:
    core = quiet_core(drone_discrete_actions=False)
    cycle(core, drones=[[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    # commanded ax = (1 - 0)/1 + 0.02 * 1 * 1 = 1.02 <= 4, no rescale; lag 0.6 * 1.02 = 0.612; dx = 0.306.
    assert core.drone_vel[0, 0].tolist() == pytest.approx([0.612, 0.0], abs=1e-12)
    assert core.drone_pos[0, 0].tolist() == pytest.approx([300.306, 400.0], abs=1e-12)
    assert core.drone_charge[0].tolist() == [99.0, 99.0]


def test_continuous_action_beyond_max_speed_is_clipped_by_the_core() -> None:
    core = quiet_core(drone_discrete_actions=False)
    cycle(core, drones=[[30.0, 30.0, 0.0], [10.0, 10.0, 0.0]])
    # Both are commanded (10, 10) after clipping to the ±max_speed box, so they move alike.
    assert (core.drone_pos[0, 0] - (300.0, 400.0)).tolist() == pytest.approx(
        (core.drone_pos[0, 1] - (350.0, 400.0)).tolist(), abs=1e-12
    )


def test_wind_perturbs_velocity_only_slightly() -> None:
    still = quiet_core()
    windy = quiet_core(drone_wind_std=0.1)
    for _ in range(6):
        cycle(still, drones=[1, 4])
        cycle(windy, drones=[1, 4])
        gap = np.abs(windy.drone_vel[0] - still.drone_vel[0])
        # wind N(0, 0.1) per axis per step enters a with weight 0.6: six steps move v by well under 1.
        assert gap.max() < 1.0
    assert gap.max() > 0.0


def test_observer_turns_18_degrees_and_flies_10_per_step() -> None:
    core = quiet_core()
    core.observer_pos[0] = ((400.0, 400.0), (400.0, 400.0))
    core.observer_heading[0] = (0.0, 0.0)
    cycle(core, observers=[1, 0])
    # left: heading π/10, position (400 + 10 cos 18°, 400 + 10 sin 18°) = (409.5106, 403.0902)
    # right: heading 2π - π/10 (kept in [0, 2π)), position (409.5106, 396.9098)
    assert core.observer_heading[0].tolist() == pytest.approx([math.pi / 10, 2 * math.pi - math.pi / 10])
    assert core.observer_pos[0, 0].tolist() == pytest.approx([409.5106, 403.0902], abs=1e-4)
    assert core.observer_pos[0, 1].tolist() == pytest.approx([409.5106, 396.9098], abs=1e-4)
    for action in (2, 3, 4):
        core.observer_pos[0, 0] = (400.0, 400.0)
        core.observer_heading[0, 0] = math.pi / 2
        cycle(core, observers=[action, 2])
        assert core.observer_heading[0, 0] == pytest.approx(math.pi / 2)
        assert core.observer_pos[0, 0].tolist() == pytest.approx([400.0, 410.0], abs=1e-9)


# ---------------------------------------------------------------- targets (SPEC.md sections 4 and 8)


@pytest.mark.parametrize(
    ("scenario", "travel"),
    [
        ("simple_fleet_2q2o", 8.0),  # 4 agents x speed 2
        ("simple_fleet_1q1o", 4.0),  # 2 agents x 2
        ("simple_fleet_3q1o", 8.0),  # 4 agents x 2
        ("simple_fleet_5q2o", 14.0),  # 7 agents x 2
    ],
)
def test_target_moves_once_per_agent_turn(scenario: str, travel: float) -> None:
    core = quiet_core(scenario, target_speed=2.0)
    core.target_pos[0, 0] = (300.0, 550.0)  # well inside the pentagon; > 100 from every drone
    core.target_heading[0, 0] = math.pi / 4
    cycle(core)
    dx, dy = core.target_pos[0, 0] - (300.0, 550.0)
    assert math.hypot(dx, dy) == pytest.approx(travel, abs=1e-9)
    assert dx == pytest.approx(travel / math.sqrt(2), abs=1e-9)
    cycle(core)
    assert math.hypot(*(core.target_pos[0, 0] - (300.0, 550.0))) == pytest.approx(2 * travel, abs=1e-9)


def test_target_move_leaving_the_polygon_is_refused_and_turns_90_degrees() -> None:
    core = quiet_core(target_speed=2.0)
    core.target_pos[0, 0] = (101.0, 400.0)
    core.target_heading[0, 0] = math.pi  # west, towards the x = 100 edge
    cycle(core)
    # move 1: (99, 400) is outside -> stays, heading π + π/2 = 3π/2 (south);
    # moves 2-4 (4 agents): 3 x 2 south -> (101, 394).
    assert core.target_pos[0, 0].tolist() == pytest.approx([101.0, 394.0], abs=1e-9)
    assert core.target_heading[0, 0] == pytest.approx(3 * math.pi / 2)


def test_target_move_into_an_obstacle_is_refused_and_turns_90_degrees() -> None:
    core = quiet_core(min_obstacles=1, max_obstacles=1, target_speed=2.0)
    core.n_obstacles[0] = 1
    core.obstacles[0, 0] = (305.0, 490.0, 330.0, 510.0)
    core.target_pos[0, 0] = (300.0, 500.0)
    core.target_heading[0, 0] = 0.0
    cycle(core)
    # move 1: the 8x8 body at (302, 500) spans x in [298, 306], overlapping x0 = 305 -> stays, heading π/2;
    # moves 2-4 north: body x in [296, 304] clears the obstacle -> (300, 506).
    assert core.target_pos[0, 0].tolist() == pytest.approx([300.0, 506.0], abs=1e-9)
    assert core.target_heading[0, 0] == pytest.approx(math.pi / 2)


# ---------------------------------------------------------------- capture (SPEC.md sections 8 and 9)


@pytest.mark.parametrize(("gap", "captured"), [(49.9, True), (50.1, False)])
def test_capture_needs_distance_below_50(gap: float, captured: bool) -> None:
    core = quiet_core()
    core.target_pos[0, 0] = (350.0, 400.0 + gap)  # gap above drone_1; 100+ from drone_0
    res = cycle(core)
    assert res.captures[0].tolist() == ([0, 1] if captured else [0, 0])
    assert res.rewards[0].tolist() == ([10.0] * 4 if captured else [0.0] * 4)
    moved = core.target_pos[0, 0].tolist() != [350.0, 400.0 + gap]
    assert moved == captured


@pytest.mark.parametrize("drone", [0, 1])
def test_capture_pays_every_agent_and_respawns_the_target_in_the_pentagon(drone: int) -> None:
    core = quiet_core()
    core.target_pos[0, 0] = (300.0 + 50.0 * drone, 430.0)  # 30 from the chosen drone, 58.3 from the other
    res = cycle(core)
    want = [0, 0]
    want[drone] = 1
    assert res.captures[0].tolist() == want
    # +10 to each of the 4 agents: team return +40 (SPEC.md section 9).
    assert res.rewards[0].tolist() == [10.0, 10.0, 10.0, 10.0]
    assert float(res.rewards[0].sum()) == 40.0
    assert not res.terminated[0] and res.end_reason[0] == 0
    x, y = core.target_pos[0, 0]
    # Reference random spawn: integer x, y in [15, 985), x shifted by +8, accepted inside the pentagon.
    assert inside_pentagon(x, y, closed=True)
    assert x == int(x) and y == int(y)
    assert 23 <= x <= 992 and 15 <= y <= 984
    assert (x, y) != (300.0 + 50.0 * drone, 430.0)


@pytest.mark.parametrize(("scenario", "team_return"), [("simple_fleet_1q1o", 20.0), ("simple_fleet_5q2o", 70.0)])
def test_capture_team_return_is_ten_per_agent(scenario: str, team_return: float) -> None:
    core = quiet_core(scenario)
    core.target_pos[0, 0] = (300.0, 430.0)
    res = cycle(core)
    assert res.captures[0, 0] == 1
    assert res.rewards[0].tolist() == [10.0] * core.n_agents
    assert float(res.rewards[0].sum()) == team_return


def test_two_captures_in_one_cycle_pay_twenty_each() -> None:
    core = quiet_core(n_targets=2)
    core.target_pos[0] = ((300.0, 430.0), (350.0, 370.0))  # one per drone
    res = cycle(core)
    assert res.captures[0].tolist() == [1, 1]
    assert res.rewards[0].tolist() == [20.0, 20.0, 20.0, 20.0]


def test_capture_recharge_adds_charge_to_the_capturing_drone() -> None:
    core = quiet_core(capture_recharge=5.0)
    core.drone_charge[0] = (50.0, 98.0)
    core.target_pos[0, 0] = (300.0, 430.0)
    cycle(core, drones=[1, 0])
    # drone_0: 50 - 1 (flight) + 5 (capture) = 54; drone_1: 98 - 1 = 97, no capture.
    assert core.drone_charge[0].tolist() == [54.0, 97.0]
    core.drone_charge[0, 0] = 99.0
    core.target_pos[0, 0] = tuple(core.drone_pos[0, 0] + (0.0, 20.0))
    cycle(core, drones=[0, 0])
    assert core.drone_charge[0, 0] == 100.0  # min(99 - 1 + 5, 100)


def test_reference_rules_give_no_charge_for_a_capture() -> None:
    core = quiet_core()
    core.drone_charge[0] = (50.0, 50.0)
    core.target_pos[0, 0] = (300.0, 430.0)
    res = cycle(core, drones=[0, 0])
    assert res.captures[0, 0] == 1
    assert core.drone_charge[0].tolist() == [49.0, 49.0]


# ---------------------------------------------------------------- penalties and termination (SPEC.md sections 9, 10)


@pytest.mark.parametrize(
    ("pos", "reward", "reason"),
    [
        ((-5.0, 500.0), -20.0, 1),  # left of the map
        ((999.5, 500.0), -20.0, 1),  # the 1x1 body [999.5, 1000.5] sticks out of the map
        ((500.0, 1000.5), -20.0, 1),  # above the map
        ((50.0, 500.0), -10.0, 2),  # in the map, west of the x = 100 edge
        ((700.0, 200.0), -10.0, 2),  # in the map, below the (250,100)-(820,480) edge
    ],
)
def test_drone_leaving_the_map_or_search_area(pos: tuple[float, float], reward: float, reason: int) -> None:
    core = quiet_core()
    core.drone_pos[0, 1] = pos  # braking from rest: it stays where it was put
    res = cycle(core)
    assert res.rewards[0].tolist() == [0.0, 0.0, 0.0, reward]  # only the violating agent pays
    assert res.terminated[0] and not res.truncated[0]
    assert res.end_reason[0] == reason
    assert res.episode_length[0] == 1


def test_drone_hitting_obstacles_pays_20_per_obstacle() -> None:
    core = quiet_core("fleet_3q1o")
    core.n_obstacles[0] = 2
    core.obstacles[0, 0] = (290.0, 390.0, 310.0, 410.0)  # both cover drone_0's body [300, 301] x [399, 400]
    core.obstacles[0, 1] = (299.0, 395.0, 305.0, 420.0)
    res = cycle(core)
    # fleet_3q1o agents: observer_0, drone_0, drone_1, drone_2
    assert res.rewards[0].tolist() == [0.0, -40.0, 0.0, 0.0]
    assert res.terminated[0]
    assert res.end_reason[0] == 4


def test_touching_an_obstacle_edge_is_not_a_collision() -> None:
    core = quiet_core("fleet_3q1o")
    core.n_obstacles[0] = 1
    core.obstacles[0, 0] = (301.0, 390.0, 320.0, 410.0)  # starts where drone_0's body [300, 301] ends
    res = cycle(core)
    assert res.rewards[0].tolist() == [0.0, 0.0, 0.0, 0.0]
    assert not res.terminated[0]


def test_out_of_search_area_and_obstacle_in_one_cycle_add_up() -> None:
    core = quiet_core("fleet_3q1o")
    core.n_obstacles[0] = 1
    core.obstacles[0, 0] = (40.0, 490.0, 60.0, 510.0)
    core.drone_pos[0, 2] = (50.0, 500.0)  # outside the pentagon and inside the obstacle
    res = cycle(core)
    assert res.rewards[0].tolist() == [0.0, 0.0, 0.0, -30.0]  # -10 + -20
    assert res.end_reason[0] == 2 | 4


@pytest.mark.parametrize(("x", "refused"), [(21.5, True), (22.5, False)])
def test_observer_leaving_the_map_is_refused_and_penalised(x: float, refused: bool) -> None:
    core = quiet_core()
    core.observer_pos[0, 0] = (x, 500.0)
    core.observer_heading[0, 0] = math.pi  # west: the next centre is x - 10
    res = cycle(core)
    if refused:
        # 21.5 - 10 = 11.5 < 12 (half of the 24 px body): the move is refused and the episode ends.
        assert core.observer_pos[0, 0].tolist() == [21.5, 500.0]
        assert res.rewards[0].tolist() == [-20.0, 0.0, 0.0, 0.0]
        assert res.terminated[0] and res.end_reason[0] == 8
    else:
        # 22.5 - 10 = 12.5 >= 12: still fully inside.
        assert core.observer_pos[0, 0].tolist() == pytest.approx([12.5, 500.0])
        assert res.rewards[0].tolist() == [0.0, 0.0, 0.0, 0.0]
        assert not res.terminated[0]


def test_observer_leaving_the_search_area_is_allowed() -> None:
    core = quiet_core()
    core.observer_pos[0, 0] = (50.0, 500.0)
    res = cycle(core)
    assert not res.terminated[0]
    assert res.rewards[0].tolist() == [0.0, 0.0, 0.0, 0.0]


def test_two_violations_each_agent_pays_its_own_plus_the_team_term() -> None:
    core = quiet_core()
    core.observer_pos[0, 1] = (500.0, 990.0)  # heading north: 1000 - 12 < 1000 -> out of map
    core.drone_pos[0, 0] = (50.0, 500.0)  # out of the search area
    core.target_pos[0, 0] = (350.0, 420.0)  # captured by drone_1 in the same cycle
    res = cycle(core)
    # observer_1: -20 + 10; drone_0: -10 + 10; the others +10.
    assert res.rewards[0].tolist() == [10.0, -10.0, 0.0, 10.0]
    assert res.captures[0].tolist() == [0, 1]
    assert res.terminated[0]
    assert res.end_reason[0] == 2 | 8
    assert core.frame[0] == 0  # a terminal cycle does not count towards truncation


def test_termination_after_some_cycles_reports_the_episode_length() -> None:
    core = quiet_core()
    for k in (1, 2):
        res = cycle(core)
        assert not res.terminated[0] and res.episode_length[0] == 0 and core.frame[0] == k
    core.drone_pos[0, 0] = (50.0, 500.0)
    res = cycle(core)
    assert res.terminated[0]
    assert res.episode_length[0] == 3  # two survived cycles + the terminating one
    assert core.frame[0] == 2


FACADE_END_CASES = [
    ("drone_pos", 0, (-5.0, 500.0), "drone_0", -20.0, "drone_out_of_map"),
    ("drone_pos", 1, (50.0, 500.0), "drone_1", -10.0, "drone_out_of_search_area"),
    ("observer_pos", 0, (500.0, 990.0), "observer_0", -20.0, "observer_out_of_map"),
]


@pytest.mark.parametrize(("field", "index", "pos", "agent", "reward", "reason"), FACADE_END_CASES)
def test_facade_ends_every_agent_together_with_the_reason(
    field: str, index: int, pos: tuple[float, float], agent: str, reward: float, reason: str
) -> None:
    env = parallel_env("simple_fleet_2q2o", **QUIET)
    env.reset(seed=3)
    place_quiet(env.core)
    getattr(env.core, field)[0, index] = pos
    actions = {a: 2 if a.startswith("observer") else 0 for a in env.agents}
    _, rew, term, trunc, infos = env.step(actions)
    assert rew == {a: (reward if a == agent else 0.0) for a in env.possible_agents}
    assert term == dict.fromkeys(env.possible_agents, True)
    assert trunc == dict.fromkeys(env.possible_agents, False)
    assert env.agents == []
    for a in env.possible_agents:
        assert infos[a]["end_reason"] == reason
        assert infos[a]["episode_length"] == 1


def test_facade_end_reason_names_both_violations() -> None:
    env = parallel_env("simple_fleet_2q2o", **QUIET)
    env.reset(seed=3)
    place_quiet(env.core)
    env.core.observer_pos[0, 0] = (500.0, 990.0)
    env.core.drone_pos[0, 1] = (-5.0, 500.0)
    _, rew, term, _, infos = env.step(dict.fromkeys(env.agents, 0))
    assert rew == {"observer_0": -20.0, "observer_1": 0.0, "drone_0": 0.0, "drone_1": -20.0}
    assert all(term.values())
    assert infos["drone_0"]["end_reason"] == "drone_out_of_map+observer_out_of_map"


def test_facade_infos_while_running() -> None:
    env = parallel_env("simple_fleet_2q2o", **QUIET)
    env.reset(seed=3)
    place_quiet(env.core)
    env.core.target_pos[0, 0] = (360.0, 420.0)  # 22.4 from drone_1; 62 from drone_0 after its NE step
    _, rew, term, trunc, infos = env.step({"observer_0": 2, "observer_1": 2, "drone_0": 1, "drone_1": 0})
    assert rew == dict.fromkeys(env.possible_agents, 10.0)
    assert not any(term.values()) and not any(trunc.values())
    assert infos["drone_0"]["captures"] == 0 and infos["drone_1"]["captures"] == 1
    assert infos["drone_0"]["charge"] == 99.0 and infos["drone_1"]["charge"] == 99.0
    assert all(infos[a]["team_captures"] == 1 and infos[a]["end_reason"] == "" for a in env.possible_agents)
    assert all("episode_length" not in infos[a] for a in env.possible_agents)
    assert env.agents == env.possible_agents


# ---------------------------------------------------------------- truncation (SPEC.md section 10)


def test_truncation_exactly_at_max_cycles() -> None:
    core = quiet_core(max_cycles=5)
    for k in range(1, 5):
        res = cycle(core, observers=1, drones=0)
        assert not res.truncated[0] and not res.terminated[0]
        assert core.frame[0] == k and res.episode_length[0] == 0
    res = cycle(core, observers=1, drones=0)
    assert res.truncated[0] and not res.terminated[0]
    assert res.end_reason[0] == 16
    assert res.episode_length[0] == 5 and core.frame[0] == 5


def test_facade_truncation_with_a_surviving_policy() -> None:
    # "brake + circle" (SPEC.md section 14) survives: drones at rest without wind never move, observers circle.
    env = parallel_env("simple_fleet_2q2o", max_cycles=5, drone_wind_std=0.0)
    env.reset(seed=11)
    policy = {"observer_0": 1, "observer_1": 1, "drone_0": 0, "drone_1": 0}
    for _ in range(4):
        _, _, term, trunc, infos = env.step(policy)
        assert not any(term.values()) and not any(trunc.values())
    _, _, term, trunc, infos = env.step(policy)
    assert term == dict.fromkeys(env.possible_agents, False)
    assert trunc == dict.fromkeys(env.possible_agents, True)
    assert all(infos[a]["end_reason"] == "time_limit" for a in env.possible_agents)
    assert all(infos[a]["episode_length"] == 5 for a in env.possible_agents)
    assert env.agents == []
    with pytest.raises(RuntimeError):
        env.step(policy)


# ---------------------------------------------------------------- observations (SPEC.md sections 5 and 6)


def test_observation_dimensions() -> None:
    # observer 11; drone 9 + 2 Nd.
    for name, nd in (("simple_fleet_1q1o", 1), ("simple_fleet_2q2o", 2), ("simple_fleet_3q1o", 3),
                     ("simple_fleet_5q2o", 5), ("fleet_3q1o", 3)):  # fmt: skip
        env = parallel_env(name)
        obs, _ = env.reset(seed=0)
        for a in env.possible_agents:
            want = (11,) if a.startswith("observer") else (9 + 2 * nd,)
            assert env.observation_space(a).shape == want
            assert obs[a].shape == want and obs[a].dtype == np.float32
            assert env.observation_space(a).contains(obs[a])
    assert parallel_env().observation_space("drone_0").shape == (13,)


def test_observer_observation_with_a_target_in_view() -> None:
    core = quiet_core()
    core.observer_pos[0, 0] = (300.0, 300.0)
    core.observer_heading[0, 0] = 0.0
    # After the move the observer is at (310, 300); the detection point (target + (-4, +4)) is (400, 300):
    # distance 90, bearing 0 -> seen.
    core.target_pos[0, 0] = (404.0, 296.0)
    res = cycle(core)
    want = [1000.0, 404.0, 296.0, 0.0, 310.0, 300.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    assert res.observer_obs[0, 0].tolist() == want
    assert res.observer_obs[0, 0].dtype == np.float32
    # observer_1 (blind, heading north from (500, 850) -> (500, 860)): flag -1000, target 0, 0.
    want1 = np.array([-1000.0, 0.0, 0.0, math.pi / 2, 500.0, 860.0, 0, 0, 0, 0, 0], dtype=np.float32)
    assert res.observer_obs[0, 1].tolist() == want1.tolist()


def test_observer_observation_heading_is_wrapped_to_0_2pi() -> None:
    core = quiet_core()
    core.observer_pos[0, 0] = (400.0, 400.0)
    core.observer_heading[0, 0] = 0.0
    core.observer_has_estimate[0, 0] = True  # an old sighting
    core.observer_estimate[0, 0] = (111.0, 222.0)
    res = cycle(core, observers=[0, 2])
    # 0 - π/10 wraps to 2π - π/10 = 5.969026
    assert res.observer_obs[0, 0, 3] == np.float32(2 * math.pi - math.pi / 10)
    # nothing in view: flag -1000 and 0, 0; the last estimate is not shown (but is still broadcast)
    assert res.observer_obs[0, 0, 0:3].tolist() == [-1000.0, 0.0, 0.0]
    assert core.comm[0].tolist() == [111.0, 222.0]


def test_drone_observation_layout() -> None:
    core = quiet_core()
    core.drone_pos[0] = ((130.0, 140.0), (200.0, 130.0))
    core.drone_charge[0] = (37.0, 50.0)
    core.base[0] = (240.0, 170.0)  # rect [190, 290] x [120, 220]: drone_1 is inside it, drone_0 is 60 away
    core.comm[0] = (160.0, 100.0)  # no observer holds an estimate, so the slot keeps this value
    res = cycle(core, drones=[0, 0])
    o0, o1 = res.drone_obs[0, 0].tolist(), res.drone_obs[0, 1].tolist()
    # [0:2] broadcast - own, clipped ±50: (160 - 130, 100 - 140) = (30, -40); (160 - 200, 100 - 130) = (-40, -30)
    assert o0[0:2] == [30.0, -40.0] and o1[0:2] == [-40.0, -30.0]
    # [2] charge / max: drone_0 brakes (37 - 1 = 36); drone_1 charges at the base (50 + 9 = 59)
    assert o0[2] == pytest.approx(0.36) and o1[2] == pytest.approx(0.59)
    # [3:5] base centre - own, clipped ±50: (110, 30) -> (50, 30); (40, 40)
    assert o0[3:5] == [50.0, 30.0] and o1[3:5] == [40.0, 40.0]
    # [5:9] E, N, W, S half-plane distances to the pentagon boundary, capped at 50.
    # drone_0 (130, 140) near the (100, 100) corner: bottom edge y = 100 and west edge x = 100.
    #   E (x >= 130): bottom edge at (130, 100) -> 40 (the west edge has no point with x >= 130)
    #   N (y >= 140): west edge at (100, 140) -> 30;  W: min(30, 40) = 30;  S (y <= 140): (100, 140) -> 30
    assert o0[5:9] == pytest.approx([40.0, 30.0, 30.0, 30.0], abs=1e-5)
    # drone_1 (200, 130): E: bottom edge (200, 100) -> 30 (the (250,100) vertex is sqrt(50² + 30²) = 58.3);
    #   N (y >= 130): nearest is (295, 130) on the (250,100)-(820,480) edge, 95 -> capped 50;
    #   W: (200, 100) -> 30;  S: (200, 100) -> 30
    assert o1[5:9] == pytest.approx([30.0, 50.0, 30.0, 30.0], abs=1e-5)
    # [9:13] every drone - own, in agent order, self = (0, 0), raw
    assert o0[9:13] == [0.0, 0.0, 70.0, -10.0]
    assert o1[9:13] == [-70.0, 10.0, 0.0, 0.0]


def test_drone_observation_clips_broadcast_and_caps_far_walls() -> None:
    core = quiet_core()
    core.drone_pos[0] = ((400.0, 450.0), (460.0, 470.0))  # > 50 from every pentagon edge
    core.comm[0] = (900.0, 0.0)
    core.base[0] = (100.0, 900.0)
    res = cycle(core, drones=[0, 0])
    o0 = res.drone_obs[0, 0].tolist()
    assert o0[0:2] == [50.0, -50.0]  # (500, -450) clipped
    assert o0[3:5] == [-50.0, 50.0]  # (-300, 450) clipped
    assert o0[5:9] == [50.0, 50.0, 50.0, 50.0]
    assert o0[9:13] == [0.0, 0.0, 60.0, 20.0]  # raw, not clipped at 50


def test_drone_observation_sees_obstacle_edges() -> None:
    core = quiet_core(min_obstacles=1, max_obstacles=1)
    core.n_obstacles[0] = 1
    core.obstacles[0, 0] = (420.0, 380.0, 440.0, 500.0)  # its west side x = 420 is 20 east of drone_1 (400, 400)
    core.drone_pos[0, 1] = (400.0, 400.0)
    res = cycle(core)
    # E: (420, 400) -> 20; N: the y >= 400 part of the west side, (420, 400) -> 20; W: nothing within 50 -> 50;
    # S: the y <= 400 part of the west side, (420, 400) -> 20 (the bottom side's corner (420, 380) is 28.3).
    o1 = res.drone_obs[0, 1].tolist()
    assert o1[5:9] == pytest.approx([20.0, 20.0, 50.0, 20.0], abs=1e-5)


# ---------------------------------------------------------------- detection cone (SPEC.md section 5)


def _detect(bearing_deg: float, dist: float, heading: float = 0.0) -> bool:
    """Observer_0 ends the cycle at (310, 300) with ``heading``; the detection point (target + (-4, +4)) is put
    at ``dist`` along ``heading + bearing``. Returns the observation's in-view flag."""
    core = quiet_core()
    core.drone_pos[0] = ((600.0, 650.0), (650.0, 650.0))  # out of the way of every target placed here
    core.observer_heading[0, 0] = heading
    core.observer_pos[0, 0] = (310.0 - 10.0 * math.cos(heading), 300.0 - 10.0 * math.sin(heading))
    ang = heading + math.radians(bearing_deg)
    px, py = 310.0 + dist * math.cos(ang), 300.0 + dist * math.sin(ang)
    core.target_pos[0, 0] = (px + 4.0, py - 4.0)
    res = cycle(core)
    assert core.observer_pos[0, 0].tolist() == pytest.approx([310.0, 300.0])
    seen = res.observer_obs[0, 0, 0] == 1000.0
    assert (core.observer_sees[0, 0] == 0) == seen
    return bool(seen)


@pytest.mark.parametrize(
    ("bearing", "dist", "seen"),
    [
        (0.0, 100.0, True),
        (14.9, 100.0, True),
        (-14.9, 100.0, True),
        (15.1, 100.0, False),  # just outside ±hfov/2 = ±15°
        (-15.1, 100.0, False),
        (25.0, 100.0, False),  # inside the drawn ±30° cone, but not detected
        (-25.0, 100.0, False),
        (0.0, 199.9, True),
        (0.0, 200.1, False),
        (180.0, 50.0, False),
    ],
)
def test_detection_cone(bearing: float, dist: float, seen: bool) -> None:
    assert _detect(bearing, dist) is seen
    assert _detect(bearing, dist, heading=2.0) is seen  # same geometry, another heading


def test_detection_uses_the_offset_target_point() -> None:
    # Kept quirk: the tested point is the target's top-left pixel, (x - 4, y + 4) in the world frame.
    core = quiet_core()
    core.observer_pos[0, 0] = (300.0, 300.0)
    core.observer_heading[0, 0] = 0.0
    core.target_pos[0, 0] = (512.0, 300.0)  # true distance 202 from (310, 300) ...
    res = cycle(core)
    # ... but the point (508, 304) is sqrt(198² + 4²) = 198.04 away: seen.
    assert res.observer_obs[0, 0, 0] == 1000.0
    assert res.observer_obs[0, 0, 1:3].tolist() == [512.0, 300.0]  # the observation shows the true position
    core = quiet_core()
    core.observer_pos[0, 0] = (700.0, 300.0)
    core.observer_heading[0, 0] = math.pi
    core.target_pos[0, 0] = (492.0, 300.0)  # true distance 198 from (690, 300) ...
    res = cycle(core)
    # ... but the point (488, 304) is sqrt(202² + 4²) = 202.04 away: not seen.
    assert res.observer_obs[0, 0, 0] == -1000.0


# ---------------------------------------------------------------- broadcast (SPEC.md section 7)


def test_broadcast_slot_holds_the_centroid_at_reset() -> None:
    core = HeMACCore(make_config(), num_envs=3)
    _, drone_obs = core.reset(seeds=[0, 1, 2])
    # SPEC.md section 2: the pentagon's centroid is about (397.2, 458.2).
    assert core.comm == pytest.approx(np.array([[397.2, 458.2]] * 3), abs=0.05)
    for i in range(3):
        for d in range(2):
            rel = np.clip(core.comm[i] - core.drone_pos[i, d], -50.0, 50.0)
            assert drone_obs[i, d, 0:2].tolist() == pytest.approx(rel.tolist(), abs=1e-4)


def test_detection_is_broadcast_to_drones_in_the_same_cycle() -> None:
    core = quiet_core()
    core.observer_pos[0, 0] = (300.0, 300.0)
    core.observer_heading[0, 0] = 0.0
    core.target_pos[0, 0] = (404.0, 296.0)  # detection point (400, 300): 100 ahead of the observer
    core.drone_pos[0, 0] = (364.0, 256.0)  # 56.6 from the target: no capture
    res = cycle(core)
    assert core.observer_has_estimate[0].tolist() == [True, False]
    assert core.observer_estimate[0, 0].tolist() == [404.0, 296.0]
    assert core.comm[0].tolist() == [404.0, 296.0]
    # drone_0: (404 - 364, 296 - 256) = (40, 40); drone_1 at (350, 400): (54, -104) clipped to (50, -50)
    assert res.drone_obs[0, 0, 0:2].tolist() == [40.0, 40.0]
    assert res.drone_obs[0, 1, 0:2].tolist() == [50.0, -50.0]


def test_broadcast_goes_stale_after_a_capture() -> None:
    core = quiet_core(seed=5)
    core.observer_pos[0, 0] = (300.0, 300.0)
    core.observer_heading[0, 0] = 0.0
    core.target_pos[0, 0] = (404.0, 296.0)  # seen by observer_0, then captured by drone_1
    core.drone_pos[0, 1] = (404.0, 326.0)
    res = cycle(core)
    assert res.captures[0].tolist() == [0, 1]
    new_target = core.target_pos[0, 0].copy()
    assert new_target.tolist() != [404.0, 296.0]
    assert core.observer_sees[0, 0] == -1  # precondition: the respawned target is out of view
    for _ in range(3):
        # The slot and the estimate keep the captured position; observer_0 rebroadcasts it every cycle.
        assert core.comm[0].tolist() == [404.0, 296.0]
        assert core.observer_has_estimate[0, 0]
        assert core.observer_estimate[0, 0].tolist() == [404.0, 296.0]
        core.observer_pos[0, 0] = (300.0, 300.0)  # keep it looking at the old spot
        res = cycle(core)
        assert core.observer_sees[0, 0] == -1
    assert res.drone_obs[0, 0, 0:2].tolist() == [50.0, -50.0]  # (404 - 300, 296 - 400) clipped


def test_last_writer_wins() -> None:
    core = quiet_core()
    core.observer_has_estimate[0] = (True, True)
    core.observer_estimate[0] = ((111.0, 222.0), (333.0, 444.0))
    cycle(core)
    assert core.comm[0].tolist() == [333.0, 444.0]  # observer_1 acts after observer_0
    core = quiet_core()
    core.observer_has_estimate[0] = (True, False)
    core.observer_estimate[0, 0] = (111.0, 222.0)
    cycle(core)
    assert core.comm[0].tolist() == [111.0, 222.0]


def test_without_obstacles_the_range_is_infinite() -> None:
    core = quiet_core()
    core.observer_pos[0, 0] = (20.0, 20.0)  # far from anything
    core.observer_heading[0, 0] = math.pi / 4
    core.observer_has_estimate[0, 0] = True
    core.observer_estimate[0, 0] = (111.0, 222.0)
    cycle(core)
    assert core.comm[0].tolist() == [111.0, 222.0]


@pytest.mark.parametrize(("start_y", "sent"), [(639.0, True), (641.0, False)])
def test_with_obstacles_an_observer_relays_only_near_an_obstacle_centre(start_y: float, sent: bool) -> None:
    core = quiet_core(min_obstacles=1, max_obstacles=1)
    core.n_obstacles[0] = 1
    core.obstacles[0, 0] = (490.0, 490.0, 510.0, 510.0)  # centre (500, 500)
    core.observer_pos[0, 0] = (500.0, start_y)  # heading north: after the move 149 (or 151) from the centre
    core.observer_has_estimate[0, 0] = True
    core.observer_estimate[0, 0] = (111.0, 222.0)
    core.comm[0] = (397.0, 458.0)
    cycle(core)
    assert core.comm[0].tolist() == ([111.0, 222.0] if sent else [397.0, 458.0])


# ---------------------------------------------------------------- obstacles and spawning (SPEC.md sections 5, 6, 8, 11)


def test_obstacle_count_is_uniform_in_min_max_inclusive() -> None:
    core = HeMACCore(make_config("fleet_3q1o", min_obstacles=2, max_obstacles=4), num_envs=600)
    core.reset(seeds=0)
    counts = np.bincount(core.n_obstacles, minlength=6).tolist()
    assert counts[0] == counts[1] == counts[5] == 0
    # 600 draws, expected 200 each (std 11.5): a wide band still catches an exclusive upper bound.
    assert all(150 <= c <= 250 for c in counts[2:5]), counts


def test_obstacle_count_min_equal_max() -> None:
    core = HeMACCore(make_config("fleet_3q1o", min_obstacles=3, max_obstacles=3), num_envs=100)
    core.reset(seeds=0)
    assert core.n_obstacles.tolist() == [3] * 100
    core.reset()
    assert core.n_obstacles.tolist() == [3] * 100
    core = HeMACCore(make_config(), num_envs=50)
    core.reset(seeds=0)
    assert core.n_obstacles.tolist() == [0] * 50


def test_spawn_rules() -> None:
    n = 300
    core = HeMACCore(make_config("fleet_3q1o"), num_envs=n)
    core.reset(seeds=1000)
    half = 12.0
    for i in range(n):
        for x, y in core.observer_pos[i]:
            assert inside_pentagon(x, y)
        for x, y in core.drone_pos[i]:
            assert inside_pentagon(x, y)
            for k in range(core.n_obstacles[i]):
                x0, y0, x1, y1 = core.obstacles[i, k]
                assert not (x0 < x + 1 and x < x1 and y0 < y and y - 1 < y1)  # body [x, x+1] x [y-1, y]
        for x, y in core.target_pos[i]:
            assert inside_pentagon(x, y, closed=True)
            assert x == int(x) and y == int(y)
        bx, by = core.base[i]
        base_rect = (bx - 50, by - 50, bx + 50, by + 50)
        assert inside_pentagon(bx, by)
        assert not any(rect_touches_axis_segment(base_rect, s) for s in ROADS_WORLD)
        for k in range(core.n_obstacles[i]):
            x0, y0, x1, y1 = core.obstacles[i, k]
            w, h = x1 - x0, y1 - y0
            # integer sides in [10, 149] (stored as centre ± side/2, so allow rounding)
            assert w == pytest.approx(round(w), abs=1e-9) and h == pytest.approx(round(h), abs=1e-9)
            assert 10 <= round(w) <= 149 and 10 <= round(h) <= 149
            assert inside_pentagon((x0 + x1) / 2, (y0 + y1) / 2)
            assert not any(rect_touches_axis_segment((x0, y0, x1, y1), s) for s in ROADS_WORLD)
            assert not (x0 < base_rect[2] and base_rect[0] < x1 and y0 < base_rect[3] and base_rect[1] < y1)
    core = HeMACCore(make_config("simple_fleet_5q2o"), num_envs=n)
    core.reset(seeds=2000)
    for i in range(n):
        (ax, ay), (bx, by) = core.observer_pos[i]
        assert abs(ax - bx) >= 2 * half or abs(ay - by) >= 2 * half  # 24x24 bodies do not overlap
        assert all(inside_pentagon(x, y) for x, y in core.drone_pos[i])
        assert core.drone_charge[i].tolist() == [100.0] * 5
        assert core.frame[i] == 0


def test_spawns_are_spread_over_the_pentagon() -> None:
    # Uniform in the polygon: the mean of many spawn points is near the centroid (397.2, 458.2).
    core = HeMACCore(make_config("simple_fleet_5q2o"), num_envs=400)
    core.reset(seeds=7)
    mean = core.drone_pos.reshape(-1, 2).mean(axis=0)  # 2,000 points, std of the mean about 4
    assert mean.tolist() == pytest.approx([397.2, 458.2], abs=20.0)


# ---------------------------------------------------------------- config validation (SPEC.md section 13)


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"n_drones": -1}, "n_drones"),
        ({"n_drones": 0}, "n_drones"),
        ({"n_observers": -2}, "n_observers"),
        ({"n_targets": 1.5}, "n_targets"),
        ({"min_obstacles": 3, "max_obstacles": 2}, "max_obstacles"),
        ({"min_obstacles": -1}, "min_obstacles"),
        ({"target_speed": float("nan")}, "target_speed"),
        ({"observer_speed": float("nan")}, "observer_speed"),
        ({"drone_max_speed": float("inf")}, "drone_max_speed"),
        ({"drone_max_charge": 0.0}, "drone_max_charge"),
        ({"drone_wind_std": -0.1}, "drone_wind_std"),
        ({"max_cycles": 0}, "max_cycles"),
        ({"drone_lag": 1.5}, "drone_lag"),
        ({"search_area": ((100, 100), (1100, 100), (500, 800))}, "search_area"),
        ({"search_area": ((100, 100), (900, 100))}, "search_area"),
        ({"search_area": ((100, 100), (900, 100), (500, float("nan")))}, "search_area"),
    ],
)
def test_bad_config_values_are_refused_naming_the_field(overrides: dict[str, object], field: str) -> None:
    with pytest.raises(ScenarioError, match=f"'{field}'"):
        make_config("simple_fleet_2q2o", **overrides)
    with pytest.raises(ValueError, match=f"'{field}'"):  # a ScenarioError is a ValueError
        parallel_env(**overrides)


def test_unknown_field_is_refused_with_a_suggestion() -> None:
    with pytest.raises(ScenarioError, match=r"unknown scenario field 'n_drone'.*did you mean 'n_drones'"):
        make_config("simple_fleet_2q2o", n_drone=3)
    with pytest.raises(ScenarioError, match=r"'target_sped'.*did you mean 'target_speed'"):
        parallel_env(target_sped=1.0)


def test_unknown_preset_is_refused_with_a_suggestion() -> None:
    with pytest.raises(ScenarioError, match=r"unknown scenario 'simple_fleet_2q3o'.*did you mean 'simple_fleet_2q2o'"):
        make_config("simple_fleet_2q3o")
    with pytest.raises(ScenarioError, match=r"did you mean 'fleet_3q1o'"):
        parallel_env("fleet_3q2o")


# --------------------------------------------------------------- decisions: seeding and carry-over (SPEC.md section 13)


def _play(env, seed: int | None, action_seed: int, steps: int = 200) -> list[tuple]:
    """Run an episode (or ``steps`` cycles) with actions from a seeded generator; record everything."""
    obs, _ = env.reset(seed=seed)
    log: list[tuple] = [tuple(obs[a].tolist() for a in env.possible_agents)]
    gen = np.random.default_rng(action_seed)
    for _ in range(steps):
        acts = {a: int(gen.integers(5)) for a in env.agents}
        obs, rew, term, trunc, _ = env.step(acts)
        log.append((tuple(obs[a].tolist() for a in env.possible_agents), rew, term, trunc))
        if not env.agents:
            break
    return log


def test_reset_with_the_same_seed_replays_the_episode() -> None:
    env = parallel_env()
    first = _play(env, seed=42, action_seed=1)
    _play(env, seed=None, action_seed=2)  # something else in between
    second = _play(env, seed=42, action_seed=1)
    assert first == second
    assert len(first) > 2
    assert _play(env, seed=43, action_seed=1)[0] != first[0]


def test_observer_heading_and_drone_velocity_do_not_carry_over() -> None:
    fresh = parallel_env()
    fresh.reset(seed=9)
    used = parallel_env()
    used.reset(seed=1)
    for _ in range(3):
        used.step({"observer_0": 1, "observer_1": 0, "drone_0": 1, "drone_1": 4})
    assert np.abs(used.core.drone_vel).max() > 1.0  # it was moving when the episode was cut
    used.reset(seed=9)
    assert used.core.drone_vel.tolist() == [[[0.0, 0.0], [0.0, 0.0]]]
    assert used.core.drone_acc.tolist() == [[[0.0, 0.0], [0.0, 0.0]]]
    assert used.core.observer_heading.tolist() == fresh.core.observer_heading.tolist()
    assert used.core.observer_pos.tolist() == fresh.core.observer_pos.tolist()
    # A seedless reset also starts at rest, with headings drawn anew.
    for _ in range(3):
        used.step({"observer_0": 1, "observer_1": 0, "drone_0": 1, "drone_1": 4})
    before = used.core.observer_heading.copy()
    used.reset()
    assert used.core.drone_vel.tolist() == [[[0.0, 0.0], [0.0, 0.0]]]
    assert used.core.observer_heading.tolist() != before.tolist()
    assert ((used.core.observer_heading >= 0) & (used.core.observer_heading < 2 * math.pi)).all()


def test_copies_do_not_influence_each_other() -> None:
    # Copy i seeded with s plays the same episode whatever the other copies do.
    a = HeMACCore(make_config(), num_envs=2)
    b = HeMACCore(make_config(), num_envs=2)
    a.reset(seeds=[5, 6])
    b.reset(seeds=[5, 99])
    gen = np.random.default_rng(0)
    for _ in range(50):
        oa = gen.integers(0, 5, (2, 2))
        da = gen.integers(0, 5, (2, 2))
        ra = a.step(oa, da)
        ra_obs = ra.drone_obs[0].copy(), ra.observer_obs[0].copy(), ra.rewards[0].copy()
        oa2, da2 = oa.copy(), da.copy()
        oa2[1], da2[1] = gen.integers(0, 5, 2), gen.integers(0, 5, 2)
        rb = b.step(oa2, da2)
        assert ra_obs[0].tolist() == rb.drone_obs[0].tolist()
        assert ra_obs[1].tolist() == rb.observer_obs[0].tolist()
        assert ra_obs[2].tolist() == rb.rewards[0].tolist()


# ---------------------------------------------------------------- reference figures (SPEC.md section 14), loose bands


def _team_returns(policy: str, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    core = HeMACCore(make_config(), num_envs=n)
    core.reset(seeds=[seed + k for k in range(n)])
    gen = np.random.default_rng(seed)
    ret, length = np.zeros(n), np.zeros(n, np.int64)
    reason = np.zeros(n, np.int64)
    done = np.zeros(n, np.bool_)
    for _ in range(600):
        if policy == "random":
            oa, da = gen.integers(0, 5, (n, 2)), gen.integers(0, 5, (n, 2))
        else:  # "brake + circle": drones always 0, observers always 1
            oa, da = np.ones((n, 2), np.int64), np.zeros((n, 2), np.int64)
        res = core.step(oa, da, auto_reset=False)
        live = ~done
        ret[live] += res.rewards[live].sum(axis=1)
        ended = live & (res.terminated | res.truncated)
        length[ended] = res.episode_length[ended]
        reason[ended] = res.end_reason[ended]
        done |= ended
        if done.all():
            break
    assert done.all()
    return ret, length, reason


def test_statistics_land_near_the_reference_figures() -> None:
    # Reference, large samples (SPEC.md section 14): uniform random actions, length 32.30 +- 0.30 SE over 6,000
    # episodes (about 33.1 expected with this project's at-rest reset, SPEC.md section 13), every episode ends early.
    # Coarse bands here; tests/test_fidelity.py holds the tight ones.
    ret, length, reason = _team_returns("random", 400, seed=10_000)
    assert -11.0 < ret.mean() < -2.0
    assert 25.0 < length.mean() < 37.0
    assert not (reason == 16).any()
    assert set(np.unique(reason)) <= {1, 2, 8, 2 | 8, 1 | 8}
    # "brake + circle" (200 reference episodes): team return 97.8 (std 71.5), 0.6 % of episodes end early.
    ret, length, reason = _team_returns("brake+circle", 300, seed=20_000)
    assert 85.0 < ret.mean() < 140.0
    assert (ret % 10 == 0).all()  # only whole captures (+40) and the odd -10 of a drifting drone
    assert (length == 600).mean() > 0.97
