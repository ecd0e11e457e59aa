"""Env robustness by fuzzing (experiments/fuzz_env.py): random in-space play over every preset and both drone action
modes raises nothing and yields no NaN/inf, episode lengths stay within max_cycles, and out-of-space actions are
refused with a clear error. Also checks that the fuzzer itself notices injected faults, so a clean run means
something. The long default fuzz of one preset is marked slow."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest
from conftest import load_script

from envs.hemac import PRESETS, HeMACCore, HeMACParallelEnv

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "fuzz_env.py"


def _load() -> ModuleType:
    return load_script(SCRIPT, "rpt_experiments_fuzz_env")


fz = _load()

CASES = [(name, discrete) for name in PRESETS for discrete in (True, False)]
IDS = [f"{name}-{'discrete' if d else 'continuous'}" for name, d in CASES]

#: Quick sizes: 16 copies so that some survivor episodes run to the time limit within 20,000 cycles.
QUICK = {"core_cycles": 20_000, "facade_steps": 300, "seed": 0, "copies": 16}


@cache
def quick(preset: str, discrete: bool) -> dict[str, Any]:
    return fz.fuzz(preset, discrete, **QUICK)


def _clean(r: dict[str, Any]) -> None:
    detail = json.dumps(r["findings"], default=str)[:2000]
    assert r["exceptions"] == 0, detail
    assert r["warnings"] == 0, detail
    assert r["nonfinite"] == 0, detail
    assert r["length_violations"] == 0, detail
    assert r["seed_mismatches"] == 0, detail
    assert r["api_violations"] == 0, detail
    assert r["probes_changed_state"] == 0, detail
    p = r["probes"]
    assert p["total"] > 0 and p["refused"] == p["total"], (p, detail)
    assert r["core_max_episode_length"] <= r["max_cycles"]
    assert r["facade_max_episode_length"] <= r["max_cycles"]
    assert fz.failures(r) == []


@pytest.mark.parametrize(("preset", "discrete"), CASES, ids=IDS)
def test_quick_fuzz_is_clean(preset: str, discrete: bool) -> None:
    r = quick(preset, discrete)
    _clean(r)
    assert r["core_cycles"] >= QUICK["core_cycles"] and r["facade_steps"] == QUICK["facade_steps"]
    assert r["core_episodes"] > 50 and r["facade_episodes"] > 0  # auto-resets and facade resets were exercised
    assert r["core_forced_resets"] > 0
    assert r["obs_out_of_bounds"] == 0


def test_quick_fuzz_reaches_the_time_limit() -> None:
    # Random play ends episodes early; the survivor episodes are what exercise truncation at max_cycles.
    limits = sum(quick(p, d)["core_end_reasons"].get("time_limit", 0) for p, d in CASES)
    assert limits > 0
    assert max(quick(p, d)["core_max_episode_length"] for p, d in CASES) == PRESETS["simple_fleet_2q2o"].max_cycles


def test_required_probes_cover_the_acceptance_list() -> None:
    kinds = quick("simple_fleet_2q2o", False)["facade_probe_kinds"]
    required = {k for k, v in kinds.items() if v["required"]}
    for label in ("Discrete -1", "Discrete n", "Discrete float 2.5", "Discrete None", "Box NaN", "Box +inf"):
        assert label in required
    assert {"Box shape (2,)", "Box above high", "Box below low"} <= required
    for label in required:
        assert kinds[label]["message"].startswith("ValueError: action "), kinds[label]


def test_fuzz_is_deterministic() -> None:
    args = ("fleet_3q1o", False, 3_000, 100)
    a, b = fz.fuzz(*args, seed=5, copies=8), fz.fuzz(*args, seed=5, copies=8)
    c = fz.fuzz(*args, seed=6, copies=8)
    for r in (a, b, c):
        r.pop("seconds")
    assert a == b
    assert (a["core_episodes"], a["core_end_reasons"]) != (c["core_episodes"], c["core_end_reasons"])


def test_cli_writes_the_table_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "fuzz.json"
    argv = ["--steps", "640", "--facade-steps", "50", "--presets", "simple_fleet_1q1o", "--copies", "8"]
    rc = fz.main([*argv, "--json", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "| simple_fleet_1q1o | discrete |" in text and "| simple_fleet_1q1o | continuous |" in text
    doc = json.loads(out.read_text())
    assert doc["ok"] is True and len(doc["results"]) == 2
    assert doc["results"][0]["core_cycles"] == 640


# ---------------------------------------------------------------- the fuzzer notices faults


SMALL = {"core_cycles": 2_000, "facade_steps": 100, "seed": 1, "copies": 8}


def _patch_step(monkeypatch: pytest.MonkeyPatch, fault: Any) -> None:
    real = HeMACCore.step
    calls = [0]

    def step(self: HeMACCore, *args: Any, **kwargs: Any) -> Any:
        calls[0] += 1
        return fault(real(self, *args, **kwargs), calls[0])

    monkeypatch.setattr(HeMACCore, "step", step)


def test_fuzzer_counts_an_injected_nan(monkeypatch: pytest.MonkeyPatch) -> None:
    def fault(res: Any, k: int) -> Any:
        if k % 40 == 0:
            res.drone_obs[0, 0, 1] = np.nan
        return res

    _patch_step(monkeypatch, fault)
    r = fz.fuzz("simple_fleet_2q2o", True, **SMALL)
    assert r["nonfinite"] > 0 and fz.failures(r)


def test_fuzzer_counts_out_of_bounds_obs_as_a_finding(monkeypatch: pytest.MonkeyPatch) -> None:
    def fault(res: Any, k: int) -> Any:
        if k % 40 == 0:
            res.observer_obs[0, 0, 4] = 2e4
        return res

    _patch_step(monkeypatch, fault)
    r = fz.fuzz("simple_fleet_2q2o", True, **SMALL)
    assert r["obs_out_of_bounds"] > 0 and r["nonfinite"] == 0
    assert fz.failures(r) == [] and fz.failures(r, strict=True)


def test_fuzzer_counts_wrong_episode_lengths(monkeypatch: pytest.MonkeyPatch) -> None:
    _patch_step(monkeypatch, lambda res, k: res._replace(episode_length=res.episode_length * 2))
    r = fz.fuzz("simple_fleet_2q2o", False, **SMALL)
    assert r["length_violations"] > 0 and fz.failures(r)


def test_fuzzer_records_an_exception(monkeypatch: pytest.MonkeyPatch) -> None:
    def fault(res: Any, k: int) -> Any:
        if k == 30:
            raise FloatingPointError("injected")
        return res

    _patch_step(monkeypatch, fault)
    r = fz.fuzz("simple_fleet_1q1o", True, **SMALL)
    assert r["exceptions"] == 1 and "FloatingPointError: injected" in json.dumps(r["findings"])


def test_fuzzer_notices_unchecked_actions(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(HeMACParallelEnv, "_check_action", lambda self, agent, action: None)
    r = fz.fuzz("simple_fleet_2q2o", False, **SMALL)
    assert r["probes"]["refused"] < r["probes"]["total"] and fz.failures(r)


# ---------------------------------------------------------------- the stricter probes (facade and batched core)


@pytest.mark.parametrize("discrete", [True, False], ids=["discrete", "continuous"])
def test_every_extra_and_core_probe_is_refused(discrete: bool) -> None:
    r = quick("simple_fleet_2q2o", discrete)
    assert fz.failures(r, strict=True) == []


# ---------------------------------------------------------------- long run


@pytest.mark.slow
@pytest.mark.parametrize("discrete", [True, False], ids=["discrete", "continuous"])
def test_default_long_fuzz_of_one_preset(discrete: bool) -> None:
    r = fz.fuzz("fleet_3q1o", discrete, core_cycles=1_000_000, facade_steps=20_000, seed=0)
    _clean(r)
    assert r["core_cycles"] == 1_000_000
    assert r["core_end_reasons"].get("time_limit", 0) > 0
    assert r["core_end_reasons"].get("drone_obstacle_collision", 0) > 0
