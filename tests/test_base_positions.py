"""Where the charging station ("base") lands at reset: off the roads, with the reference's mean position.

The road graph's nodes are world coordinates, like the base's centre (envs/hemac/SPEC.md section 2, no y flip).
"On a road" here is the env's own rule for keeping the base off roads: the closed 100x100 base rect meets a road
segment (``_kernels.rect_hits_roads``). The segments are built in this file from the spec's node list, not taken
from the core, so a flipped graph in the core shows up. Reference mean of the base centre over resets of
simple_fleet_2q2o: (423.8, 452.6). Measured over seeds 0..9999: 0 % on roads, mean (427.0 ± 2.0, 456.5 ± 1.7)
(SE); the mirrored graph gave 24.3 % on roads and (409.7, 445.1), z = (−7.2, −4.3).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs.hemac import _kernels as K
from envs.hemac.config import ROAD_EDGES, ROAD_NODES
from envs.hemac.core import HeMACCore, road_segments

N_RESETS = 10_000
REFERENCE_MEAN = (423.8, 452.6)
#: SPEC.md section 2: nodes and edges, world frame (x east, y up)
SPEC_NODES = {1: (200, 200), 2: (200, 500), 3: (300, 500), 4: (400, 500), 5: (400, 650), 6: (400, 300), 7: (600, 650)}
SPEC_EDGES = ((1, 2), (2, 3), (3, 4), (4, 5), (4, 6), (5, 7))
SPEC_ROADS = np.array([(*SPEC_NODES[a], *SPEC_NODES[b]) for a, b in SPEC_EDGES], dtype=np.float64)


@pytest.fixture(scope="module")
def core() -> HeMACCore:
    c = HeMACCore("simple_fleet_2q2o", N_RESETS)
    c.reset(seeds=0)  # copy i is seeded i: 10,000 independent resets
    return c


def test_road_graph_is_in_world_coordinates(core: HeMACCore) -> None:
    assert {k: tuple(v) for k, v in ROAD_NODES.items()} == SPEC_NODES
    assert tuple(ROAD_EDGES) == SPEC_EDGES
    np.testing.assert_array_equal(road_segments(core.config), SPEC_ROADS)


def test_bases_are_off_the_roads(core: HeMACCore) -> None:
    half = core.config.base_size / 2
    on_road = np.array([K.rect_hits_roads(x - half, y - half, x + half, y + half, SPEC_ROADS) for x, y in core.base])
    assert on_road.mean() <= 0.01, f"{on_road.mean():.2%} of {N_RESETS} bases lie on a road"


def test_mean_base_position_matches_reference(core: HeMACCore) -> None:
    base = core.base
    assert len(np.unique(base, axis=0)) == N_RESETS  # every copy drew its own base
    mean = base.mean(axis=0)
    se = base.std(axis=0, ddof=1) / math.sqrt(N_RESETS)
    z = (mean - np.array(REFERENCE_MEAN)) / se
    assert np.all(np.abs(z) <= 3.0), f"mean base {mean.round(1)} ± {se.round(2)} vs {REFERENCE_MEAN}: z = {z.round(2)}"
