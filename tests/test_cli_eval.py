"""`rpt eval`, `rpt zsc`, `rpt crossplay`, `rpt report` from the command line: the end-to-end path (tiny ddqn and
ippo runs -> eval -> zsc -> report -> CSV tables and PNGs) and every error path (one line, non-zero exit,
nothing overwritten)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pandas as pd
import pytest
from conftest import rpt_in_process
from PIL import Image

from rpt_cli.config import load_eval_settings

rpt = rpt_in_process  # (exit code, stdout, stderr)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("cli") / "runs"
    from rpt_cli.config import load_train_config
    from rpt_cli.train import run

    for method, seed, steps in (("ddqn", 100, 1200), ("ddqn", 101, 600), ("ippo", 0, 1200), ("ippo", 1, 1200),
                                ("rpt", 0, 400)):  # fmt: skip
        out = root / f"{method}_seed{seed}"
        cfg = load_train_config(None, {"method": method, "seed": seed, "timesteps": steps, "num_envs": 4, "out": out,
                                       "eval_every": 600, "eval_episodes": 4, "checkpoint_every": 500})  # fmt: skip
        run(cfg, progress=False)
    return root


def test_end_to_end_eval_zsc_report(runs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    targets = ["ippo_seed0", "ippo_seed1", "rpt_seed0"]
    for name in targets:
        code, out, err = rpt(capsys, "eval", str(runs / name), "--episodes", "6")
        assert code == 0, err
        assert "self-play" in out and (runs / name / "eval" / "selfplay_stochastic.csv").is_file()
        code, out, err = rpt(capsys, "zsc", str(runs / name), "--partner", "ddqn", "--episodes", "6")
        assert code == 0, err
        # The default partner, [eval] partner_seed's run: its files are named by its folder.
        df = pd.read_csv(runs / name / "eval" / "zsc_ddqn_seed100_all_stochastic.csv", keep_default_na=False)
        assert len(df) == 6 and set(df["swapped_slot"]) <= {"observer_0", "observer_1", "drone_0", "drone_1"}
        meta = json.loads((runs / name / "eval" / "zsc_ddqn_seed100_all_stochastic.json").read_text())
        assert meta["partner_run"] == str((runs / "ddqn_seed100").resolve()) and meta["episodes"] == 6
        # Sampled draws depend on the episodes played side by side: the sidecar says how many copies were asked.
        assert meta["num_envs"] == load_eval_settings().num_envs
    code, out, err = rpt(capsys, "zsc", str(runs / "ippo_seed0"), "--partner", "scripted:greedy", "--episodes", "6",
                         "--deterministic")  # fmt: skip
    assert code == 0, err
    assert (runs / "ippo_seed0" / "eval" / "zsc_scripted-greedy_all_deterministic.csv").is_file()
    report = tmp_path / "report"
    code, out, err = rpt(capsys, "report", *(str(runs / n) for n in targets), "--out", str(report), "--window", "5")
    assert code == 0, err
    results = pd.read_csv(report / "results.csv", keep_default_na=False)
    any_slot = results[results["swapped_slot"] == "any"]
    stochastic = any_slot[any_slot["mode"] == "stochastic"]
    assert set(stochastic["label"]) == {"ippo", "rpt", "scripted:random", "scripted:brake-circle", "scripted:greedy"}
    ippo = stochastic[(stochastic["label"] == "ippo") & (stochastic["condition"] == "self-play")].iloc[0]
    assert ippo["seeds"] == 2 and ippo["episodes"] == 12
    comps = pd.read_csv(report / "comparisons.csv")
    assert {"unit", "test", "p_holm", "verdict", "d_z"} <= set(comps.columns)
    for png in ("training_curves.png", "eval_over_training.png", "bars_stochastic.png",
                "bars_deterministic.png", "bars_zsc_slots_stochastic.png", "diagnostics_ippo.png"):  # fmt: skip
        with Image.open(report / png) as im:
            assert im.size[0] > 500, png
    md = (report / "report.md").read_text()
    assert "## self-play, stochastic actions" in md and "Pairwise comparisons" in md and "seeds 0, 1" in md
    assert "![diagnostics_ippo.png](diagnostics_ippo.png)" in md  # from the runs' updates.csv
    # The report refuses to overwrite itself.
    before = (report / "results.csv").read_bytes()
    code, _, err = rpt(capsys, "report", str(runs / "ippo_seed0"), "--out", str(report))
    assert code == 2 and "already exists" in err and err.count("\n") == 1
    assert (report / "results.csv").read_bytes() == before
    # Cross-play from the command line.
    code, out, err = rpt(capsys, "crossplay", str(runs / "ippo_seed0"), str(runs / "rpt_seed0"), "--episodes", "3",
                         "--out", str(tmp_path / "xp"))  # fmt: skip
    assert code == 0, err
    assert "ippo: self-play" in out and "rpt: self-play" in out
    assert pd.read_csv(tmp_path / "xp" / "crossplay_matrix.csv", index_col=0).shape == (2, 2)
    # The report with the cross-play folder: its tables and heatmap copied, its section in report.md.
    with_xp = tmp_path / "report_xp"
    code, out, err = rpt(capsys, "report", *(str(runs / n) for n in targets), "--out", str(with_xp),
                         "--crossplay", str(tmp_path / "xp"))  # fmt: skip
    assert code == 0, err
    for f in ("crossplay_matrix.csv", "crossplay_split.csv", "crossplay.csv", "crossplay.png"):
        assert (with_xp / f).read_bytes() == (tmp_path / "xp" / f).read_bytes(), f
    md = (with_xp / "report.md").read_text()
    assert "## Cross-play" in md and "### Self-play vs cross-play" in md and "![crossplay.png](crossplay.png)" in md
    assert "rpt crossplay" in md and "not this report's" in md  # its 2 runs of the report's 3
    # Named relative to the report folder (report.json holds no absolute path: tests/test_sweep_paths.py).
    assert json.loads((with_xp / "report.json").read_text())["crossplay"] == "../xp"
    # One seed per method: no seed-level cross-play rows (tests/test_report.py checks the table itself).
    assert pd.read_csv(with_xp / "crossplay_seeds.csv").empty
    # A folder that is not a cross-play output is refused in one line, before anything is written.
    code, _, err = rpt(capsys, "report", str(runs / "ippo_seed0"), "--out", str(tmp_path / "report_bad"),
                       "--crossplay", str(report))  # fmt: skip
    assert code == 2 and "not a complete rpt crossplay folder (no crossplay.json)" in err and err.count("\n") == 1
    assert not (tmp_path / "report_bad").exists()


def test_eval_refuses_to_overwrite(runs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sp.csv"
    assert rpt(capsys, "eval", str(runs / "ippo_seed0"), "--episodes", "2", "--out", str(out))[0] == 0
    before = out.read_bytes()
    code, _, err = rpt(capsys, "eval", str(runs / "ippo_seed0"), "--episodes", "3", "--out", str(out))
    assert code == 2 and "already exists" in err and "--force" in err
    assert out.read_bytes() == before
    assert rpt(capsys, "eval", str(runs / "ippo_seed0"), "--episodes", "3", "--out", str(out), "--force")[0] == 0
    assert len(pd.read_csv(out)) == 3


def test_error_paths_are_one_line(runs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    unfinished = tmp_path / "unfinished"
    shutil.copytree(runs / "ippo_seed0", unfinished)
    (unfinished / "DONE").unlink()
    other = tmp_path / "ddqn_1q1o"
    from rpt_cli.config import load_train_config
    from rpt_cli.train import run

    run(load_train_config(None, {"method": "ddqn", "timesteps": 100, "num_envs": 2, "out": other,
                                 "scenario": "simple_fleet_1q1o"}), progress=False)  # fmt: skip
    capsys.readouterr()  # the short partner's learning_starts warning is not one of the cases
    ippo = str(runs / "ippo_seed0")
    missing_partner = tmp_path / "nowhere" / "ddqn_seed0"
    partner_unfinished = tmp_path / "ddqn_seed7"
    shutil.copytree(runs / "ddqn_seed100", partner_unfinished)
    (partner_unfinished / "DONE").unlink()
    cases = [
        (["eval", str(tmp_path / "nope")], "no run folder"),
        (["eval", str(empty)], "not a run folder"),
        (["eval", str(unfinished)], "unfinished run"),
        (["eval", ippo, "--checkpoint", "step_1"], "no checkpoint 'step_1'; .*available: step_0000000500"),
        (["eval", ippo, "--episodes", "0"], "Invalid value for '--episodes'"),
        (["eval", ippo, "--episods", "3"], "No such option: --episods"),
        (["zsc", ippo, "--partner", "ddqm"], "did you mean 'ddqn'"),
        (["zsc", ippo, "--partner", "scripted:gredy"], "did you mean 'scripted:greedy'"),
        (["zsc", ippo, "--partner-run", str(missing_partner)], "rpt train --method ddqn --scenario"),
        (["zsc", ippo, "--partner-run", str(other)], "trained on scenario simple_fleet_1q1o"),
        (["zsc", ippo, "--partner", "ddqn", "--partner-run", str(runs / "rpt_seed0")], "holds a rpt run, not ddqn"),
        (["zsc", ippo, "--partner-run", ippo], "is the evaluated run itself; .*another --partner-run"),
        (
            ["zsc", ippo, "--partner-run", str(partner_unfinished)],
            r"is unfinished \(no DONE file: still training, or stopped\); wait .*rpt train --resume --out",
        ),
        (
            [
                "zsc",
                ippo,
                "--partner-run",
                str(runs / "ddqn_seed100"),
                "--partner-run",
                str(runs / "ddqn_seed101"),
                "--out",
                str(tmp_path / "z.csv"),
            ],
            "--out names one file, but 2 partner runs are given",
        ),
        (
            ["zsc", ippo, "--partner-run", str(runs / "ddqn_seed100"), "--partner-run", str(runs / "ddqn_seed100")],
            "listed twice",
        ),
        (
            ["zsc", ippo, "--partner", "scripted:greedy", "--partner-run", str(runs / "ddqn_seed100")],
            "--partner-run is for learned partners",
        ),
        (["zsc", ippo, "--slots", "drone"], "did you mean 'drones'"),
        (["zsc", str(empty)], "not a run folder"),
        (["crossplay", ippo], "at least two"),
        (["crossplay", ippo, str(other)], "trained on scenario"),
        (["report", str(empty)], "not a run folder"),
        (["report", str(runs / "ddqn_seed100"), "--out", str(tmp_path / "r")], "no evaluations|none of the"),
        (["report", ippo, ippo], "listed twice"),
    ]
    for args, needle in cases:
        code, _, err = rpt(capsys, *args)
        assert code == 2, (args, code, err)
        assert "Traceback" not in err, args
        assert re.search(needle, err), (args, err)
        assert err.count("\n") == 1, (args, err)
    assert not (tmp_path / "r").exists()
    assert not (empty / "eval").exists()


def test_periodic_evaluation_file(runs: Path) -> None:
    df = pd.read_csv(runs / "ippo_seed0" / "eval_during_training.csv", keep_default_na=False)
    # At 0, every 600 env steps, and at the end; self-play only (no partner given).
    assert list(df["env_steps"]) == [0, 600, 1200] and set(df["condition"]) == {"selfplay"}
    assert list(df["target_agent_steps"]) == [0, 600, 1200]
    rpt_df = pd.read_csv(runs / "rpt_seed0" / "eval_during_training.csv", keep_default_na=False)
    # RPT's x axis counts its target PPO's own steps (about a third of the env steps).
    assert (rpt_df["target_agent_steps"] < rpt_df["env_steps"]).iloc[1:].all()


def test_checkpoint_curves(runs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = runs / "ippo_seed1"
    code, _, err = rpt(capsys, "eval", str(run), "--checkpoint", "all", "--episodes", "3", "--deterministic",
                         "--out", str(tmp_path / "sp.csv"))  # fmt: skip
    assert code == 0, err
    df = pd.read_csv(tmp_path / "sp.csv", keep_default_na=False)
    # Checkpoints at 500 and 1000 env steps, then the final policies at 1200.
    assert list(df["env_steps"]) == [500, 1000, 1200] and list(df["target_agent_steps"]) == [500, 1000, 1200]
    # Each point is the self-play evaluation of that checkpoint.
    from rpt_cli.evaluate import load_team, selfplay

    ref = selfplay(load_team(run, "step_500"), 3, 0, deterministic=True)["team_return"].mean()
    assert df["mean"].iloc[0] == pytest.approx(ref, abs=1e-4)
    code, _, err = rpt(capsys, "zsc", str(run), "--checkpoint", "all", "--episodes", "3",
                       "--out", str(tmp_path / "z.csv"))  # fmt: skip
    assert code == 0, err
    z = pd.read_csv(tmp_path / "z.csv", keep_default_na=False)
    assert set(z["condition"]) == {"zsc"} and set(z["partner"]) == {"ddqn_seed100"} and len(z) == 3
    # Curves with several partners: one file each, named by the partner run.
    two = ["--partner-run", str(runs / "ddqn_seed100"), "--partner-run", str(runs / "ddqn_seed101")]
    code, _, err = rpt(capsys, "zsc", str(run), "--checkpoint", "all", "--episodes", "2", "--deterministic", *two)
    assert code == 0, err
    for name in ("ddqn_seed100", "ddqn_seed101"):
        curve = run / "eval" / f"over_training_zsc_{name}_all_deterministic.csv"
        points = pd.read_csv(curve)
        assert list(points["env_steps"]) == [500, 1000, 1200] and set(points["partner"]) == {name}, name
        meta = json.loads(curve.with_suffix(".json").read_text())
        assert meta["kind"] == "rpt-eval-curve" and meta["partner_name"] == name and meta["partner"] == "ddqn"
        assert meta["partner_run"] == str((runs / name).resolve())


def test_evaluations_run_on_one_torch_thread_unless_eval_says_otherwise(tmp_path: Path) -> None:
    """A sweep runs one job per core: evaluations take one torch thread, as training does ([eval] torch_threads)."""
    import torch

    from rpt_cli.cli import _eval_settings
    from rpt_cli.errors import RptError

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        _eval_settings(None)
        assert torch.get_num_threads() == 1
        two = tmp_path / "two.toml"
        two.write_text("[eval]\ntorch_threads = 2\n")
        _eval_settings(two)
        assert torch.get_num_threads() == 2
        bad = tmp_path / "bad.toml"
        bad.write_text("[eval]\ntorch_threads = 0\n")
        with pytest.raises(RptError, match=r"\[eval\] torch_threads must be an integer in 1\.\.256, got 0"):
            _eval_settings(bad)
    finally:
        torch.set_num_threads(before)


def test_zsc_with_several_partner_runs(runs: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """One evaluation per partner run, on the same episodes, each its pair of files named by the partner's folder;
    the sidecar names the partner's method, run, name and seed. --partner is read from the partner's folder."""
    run = runs / "ippo_seed1"
    partners = [runs / "ddqn_seed100", runs / "ddqn_seed101"]
    code, out, err = rpt(capsys, "zsc", str(run), *(a for p in partners for a in ("--partner-run", str(p))),
                         "--episodes", "4", "--deterministic")  # fmt: skip
    assert code == 0, err
    frames = []
    for partner, seed in zip(partners, (100, 101), strict=True):
        stem = run / "eval" / f"zsc_{partner.name}_all_deterministic"
        df = pd.read_csv(stem.with_suffix(".csv"), keep_default_na=False)
        meta = json.loads(stem.with_suffix(".json").read_text())
        assert meta["partner"] == "ddqn" and meta["partner_name"] == partner.name and meta["partner_seed"] == seed
        assert meta["partner_run"] == str(partner.resolve()) and meta["condition"] == "zsc"
        assert f"with {partner.name}" in " ".join(out.split())
        frames.append(df)
    # Common random numbers: the same episode seeds and swapped slots against both partners.
    for col in ("episode_seed", "swapped_slot"):
        assert list(frames[0][col]) == list(frames[1][col])
    # Without --partner, any finished run is a partner, as its folder says; a scripted one keeps its name.
    code, _, err = rpt(capsys, "zsc", str(run), "--partner-run", str(runs / "rpt_seed0"), "--episodes", "2",
                       "--deterministic")  # fmt: skip
    assert code == 0, err
    meta = json.loads((run / "eval" / "zsc_rpt_seed0_all_deterministic.json").read_text())
    assert meta["partner"] == "rpt" and meta["partner_name"] == "rpt_seed0"
    code, _, err = rpt(capsys, "zsc", str(run), "--partner", "scripted:greedy", "--episodes", "2", "--deterministic")
    assert code == 0, err
    meta = json.loads((run / "eval" / "zsc_scripted-greedy_all_deterministic.json").read_text())
    assert meta["partner_name"] == meta["partner"] == "scripted:greedy"
    assert meta["partner_run"] is None and meta["partner_seed"] is None
    # Existing files are refused before any partner is played.
    before = (run / "eval" / "zsc_ddqn_seed101_all_deterministic.csv").read_bytes()
    code, _, err = rpt(capsys, "zsc", str(run), *(a for p in partners for a in ("--partner-run", str(p))),
                       "--episodes", "3", "--deterministic")  # fmt: skip
    assert code == 2 and "already exists" in err and err.count("\n") == 1
    assert (run / "eval" / "zsc_ddqn_seed101_all_deterministic.csv").read_bytes() == before
