"""One seeding tree per run: runs with different seeds share no env copy, the protocol's partner shares none with
any method run, and evaluation keeps its common random numbers."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from envs.hemac.config import make_config
from rpt_cli.config import PAPER_TOML, load_eval_settings
from rpt_cli.seeding import SCHEME, SeedTree, env_copy_seeds, member_seed, rotation_seed, scripted_seed
from rpt_cli.sweep import expand, load_protocol
from rpt_cli.vecenv import HeMACVecEnv


def first_states(seed: int, copies: int) -> set[bytes]:
    """Each copy's first-episode initial state (every observation of the first reset), as bytes."""
    env = HeMACVecEnv(make_config("simple_fleet_2q2o"), copies)
    obs = env.reset(seed)
    return {b"".join(o[i].tobytes() for o in obs) for i in range(copies)}


def test_seeds_0_and_1_share_no_env_copy() -> None:
    a, b = first_states(0, 64), first_states(1, 64)
    assert len(a) == len(b) == 64  # no two copies of one run start alike either
    assert not a & b


def test_the_protocols_partner_shares_no_env_copy_with_any_method_run() -> None:
    proto = load_protocol(PAPER_TOML)
    assert not set(proto.partner_seeds) & set(proto.seeds) and len(proto.partner_seeds) == 3
    # rpt zsc's default partner folder is the sweep's first partner.
    assert load_eval_settings().partner_seed == proto.partner_seeds[0]
    for k in proto.partner_seeds:
        partner = first_states(k, 64)
        for seed in proto.seeds:
            assert not partner & first_states(seed, 64), (k, seed)


def test_a_sweep_refuses_a_partner_seed_among_the_method_seeds(tmp_path: Path) -> None:
    from rpt_cli.errors import RptError

    with pytest.raises(RptError, match="partner's seed 100 is also a method seed"):
        expand(PAPER_TOML, seeds=(0, 100), out=tmp_path)


def test_children_are_distinct_and_stable() -> None:
    seeds = [env_copy_seeds(s, 256) for s in range(5)]
    flat = list(itertools.chain.from_iterable(seeds))
    assert len(set(flat)) == len(flat)
    # Named children of one root differ from each other and from the env copies.
    others = [rotation_seed(0), member_seed(0, 0), member_seed(0, 1), scripted_seed(0, 0)]
    assert len(set(others)) == len(others)
    # The values are a function of the scheme, not of the process: pinned so that a change is noticed (and
    # SCHEME bumped, since it changes what every seed draws).
    assert SCHEME == "rpt-seedtree-1"
    assert env_copy_seeds(0, 2) == [
        SeedTree.train(0).child("env", 0).int64(),
        SeedTree.train(0).child("env", 1).int64(),
    ]
    assert SeedTree.train(0).child("env", 0).int64() != SeedTree.eval(0).child("env", 0).int64()
    assert 0 <= member_seed(3, 7) < 2**32


def test_copy_count_does_not_change_a_copys_stream() -> None:
    # Copy i of a run is the same stream whatever the number of copies, so two runs with different copy counts
    # still share nothing across seeds and agree on their common copies.
    assert first_states(0, 4) <= first_states(0, 64)


def test_evaluation_keeps_common_random_numbers() -> None:
    from rpt_cli.evaluate import episode_seeds, zsc_swaps

    assert episode_seeds(5, 3) == [5, 6, 7]
    a, b = zsc_swaps(0, 200, [0, 1, 2, 3]), zsc_swaps(0, 200, [0, 1, 2, 3])
    assert np.array_equal(a, b) and set(a.tolist()) == {0, 1, 2, 3}
    assert not np.array_equal(a, zsc_swaps(1, 200, [0, 1, 2, 3]))


def test_versions_record_the_scheme_and_the_revision() -> None:
    from rpt_cli.config import TrainConfig
    from rpt_cli.runfolder import run_versions

    v = run_versions(TrainConfig())
    assert v["seeding"] == SCHEME
    assert "git_revision" in v and "git_dirty" in v
