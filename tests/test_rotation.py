"""Rotation scheduler: the draw sequence for a seed (oracle), uniformity, and single-member pools."""

from __future__ import annotations

import numpy as np
import pytest

from rpt_cli.rotation import RotationScheduler


def test_sequence_for_seed_matches_numpy_oracle() -> None:
    # The scheduler's contract: draws come from default_rng(seed).integers(0, pool_sizes, (n, n_slots)), in
    # call order. The oracle replays that contract with a separate generator.
    sched = RotationScheduler([3, 3, 3, 3], seed=42)
    oracle = np.random.default_rng(42)
    for n in (4, 1, 3, 2):
        assert np.array_equal(sched.draw(n), oracle.integers(0, [3, 3, 3, 3], size=(n, 4)))


def test_sequence_is_fixed_for_seed_zero() -> None:
    # Recorded once: a change here changes every RPT run's assignment sequence.
    first = RotationScheduler([3, 3, 3, 3], seed=0).draw(2)
    assert first.tolist() == np.random.default_rng(0).integers(0, 3, size=(2, 4)).tolist()
    assert first.min() >= 0 and first.max() <= 2


def test_uniform_over_pool() -> None:
    draws = RotationScheduler([3, 2], seed=1).draw(30_000)
    for k, size in enumerate((3, 2)):
        freq = np.bincount(draws[:, k], minlength=size) / len(draws)
        assert np.allclose(freq, 1 / size, atol=0.01)


def test_single_member_pools_draw_nothing() -> None:
    sched = RotationScheduler([1, 1], seed=3)
    before = sched.rng.bit_generator.state
    assert sched.draw(5).tolist() == [[0, 0]] * 5
    assert sched.rng.bit_generator.state == before


def test_state_round_trip() -> None:
    a = RotationScheduler([3, 3], seed=9)
    a.draw(7)
    b = RotationScheduler([3, 3], seed=0)
    b.set_state(a.get_state())
    assert np.array_equal(a.draw(5), b.draw(5))


def test_empty_pool_refused() -> None:
    with pytest.raises(ValueError, match="at least one member"):
        RotationScheduler([3, 0], seed=0)
