"""``rpt report``: result tables, pairwise tests and plots from evaluated runs.

Inputs are run folders. From each it reads the final evaluations in ``eval/`` (written by ``rpt eval`` and
``rpt zsc``), the training episodes (``episodes.csv``) and the periodic evaluations (``eval_during_training.csv``).

Conditions. Self-play; ZSC with each partner, one condition per partner run (``ZSC (ddqn_seed100, all slots)``)
or scripted partner (``ZSC (scripted:greedy, all slots)``); and, for a partner method with two or more partner
runs, their pooled condition (``ZSC (ddqn, 3 partners pooled, all slots)``), in which the partners are a random
factor. Each partner's own self-play is printed beside it (``partners.csv``).

Estimands. Every seed of every method, and every scripted team, plays the same episodes (episode j on episode
seed j), so a method's data are a seeds x episodes array (seeds x partners x episodes when pooled) with crossed
random factors. A method's mean is its grand mean; its interval covers the method's expected return, with the
crossed random-effects variance of the mean (``rpt_cli.stats.crossed_mean``: ANOVA mean squares, Satterthwaite
df), which holds the episodes' shared difficulty as random. The t interval over seed means, kept beside it as
``ci_*_these_episodes``, is an interval for the method on these episodes. A comparison of a and b is the
difference of their grand means on the common episodes (``rpt_cli.stats.crossed_difference``: each side's seeds a
factor of their own, episodes and partners shared); a side with one seed (a scripted team, a one-seed run) is
taken as fixed, and one seed on each side compares the two policies over episodes (unit ``episodes``). The ZSC
gap is the crossed mean of ZSC minus self-play of the same seeds on the same episodes. Every row names its unit,
its estimand, n, the Satterthwaite df and its power: ``mde`` is the smallest true difference the test would
detect with 80 % probability at alpha 0.05 (two-sided, before Holm), from the noncentral t with the test's df and
SE (``rpt_cli.stats.min_detectable_difference``). Holm's correction is applied over the comparisons of each
condition, and over the gap rows of each ZSC condition. Coverage and size are checked by simulation
(``tests/test_calibration.py``).

Files written into the output folder::

    results.csv / results.md     per condition, mode, (swapped slot) and method or baseline: seeds, partners,
                                 episodes, mean, std, SE, 95% CI with its estimand (RESULT_COLUMNS), IQM, median
    comparisons.csv              every pair: unit, estimand, n, df, difference, SE, 95% CI, t, p, mde, effect
                                 sizes, Holm-adjusted p, verdict (COMPARISON_COLUMNS)
    zsc_gap.csv                  per ZSC condition and method: zsc_minus_self, paired by seed and episode, with
                                 unit, estimand, n, df, CI, p, mde (GAP_COLUMNS)
    partners.csv                 per ZSC partner: its own self-play beside each label's ZSC mean with it, its
                                 run folder (partner_run) relative to the report folder
    report.md                    the tables with their caveats and the plots
    training_curves.png          team return vs target-policy agent steps (moving average), seeds as a band
    eval_over_training.png       periodic evaluations (self-play, ZSC) vs target-policy agent steps
    diagnostics_<method>.png     per method whose runs wrote updates.csv: entropy, KL, value loss, explained
                                 variance, TD loss, epsilon over each learner's own steps (rpt_cli.plots)
    bars_<mode>.png              self-play and ZSC means with 95% CIs (Tables 1-2), baselines hatched
    bars_zsc_slots_<mode>.png    ZSC per swapped slot
    crossplay*.csv, .png         with ``crossplay=DIR`` (``rpt report --crossplay DIR``): the cross-play tables
                                 and heatmap of ``rpt crossplay``, copied, and their section in report.md
    crossplay_seeds.csv          with ``crossplay=DIR``: per method, self-play, cross-play between its seeds and
                                 cross_minus_self, with intervals over seeds and episodes (CROSSPLAY_SEED_COLUMNS)
    report.json                  inputs (paths relative to the report folder), command (as typed), versions
    provenance.json              the git revision of the runs, their evaluations and this report
                                 (``make check-results`` compares it with the code)
"""

from __future__ import annotations

import csv
import functools
import itertools
import json
import os
import re
import shutil
import tempfile
from collections import Counter
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from rpt_cli.ablations import base_method
from rpt_cli.crossplay import markdown_table
from rpt_cli.errors import RptError
from rpt_cli.evaluate import (
    load_team,
    read_eval,
    scripted_team,
    selfplay,
    zsc,
)
from rpt_cli.evaluate import versions as package_versions
from rpt_cli.progress import task
from rpt_cli.provenance import REPORT_CODE_PATHS, code_revision, relative_path, write_provenance
from rpt_cli.runfolder import RunFolder, eval_stem, label_for, run_env, write_atomic
from rpt_cli.sides import Opposition, opposed_roles, sides_text
from rpt_cli.team import Team
from rpt_cli.vecenv import EnvSpec

if TYPE_CHECKING:
    from rpt_cli.stats import Bounds, CrossedEstimate

FloatArray = NDArray[np.float64]

BASELINES = ("random", "brake-circle", "greedy")
METHOD_ORDER = ("ippo", "shared-ppo", "rpt", "ddqn", "a2c", "dqn")
ALPHA = 0.05
REPORT_FILES = (
    "results.csv", "results.md", "comparisons.csv", "zsc_gap.csv", "partners.csv", "report.md", "report.json",
)  # fmt: skip
CROSSPLAY_COPIED = ("crossplay.csv", "crossplay_matrix.csv", "crossplay_split.csv", "crossplay.png")
FACTORS = ("seed", "partner", "episode")
"""The crossed random factors of every array the tables are computed from (a factor of size one drops out)."""
TEST_CROSSED = "t on the crossed mean (Satterthwaite df)"
RESULT_COLUMNS = (
    "condition", "mode", "swapped_slot", "label", "kind", "seeds", "partners", "episodes", "mean", "std", "se",
    "ci_low", "ci_high", "ci_df", "ci_unit", "ci_estimand", "ci_low_these_episodes", "ci_high_these_episodes",
    "iqm_seeds", "iqm_episodes", "median", "first_episode_seed",
)  # fmt: skip
"""results.csv, in order. ``ci_low``/``ci_high`` cover ``ci_estimand`` (the method's expected return over seeds,
partners when pooled, and episodes; for one seed or a scripted team, that policy's over episodes), from the crossed
random-effects variance of the mean with Satterthwaite ``ci_df``; ``ci_unit`` names the random factors.
``ci_*_these_episodes`` (two seeds or more) is the t interval over seed means: the method on these episodes."""
COMPARISON_COLUMNS = (
    "condition", "mode", "a", "b", "seeds_a", "seeds_b", "partners", "unit", "test", "estimand", "n", "df",
    "episodes", "mean_a", "mean_b", "diff", "se", "ci_low", "ci_high", "t", "p", "mde", "seed_diffs", "d_z",
    "hedges_g", "p_holm", "verdict",
)  # fmt: skip
"""comparisons.csv, in order. ``diff`` is a - b; ``unit`` names the random factors (``seeds x episodes``,
``seeds x partners x episodes`` or ``episodes`` when each side has one seed) or ``none``; ``n`` counts both sides'
seeds; ``df`` is Satterthwaite's; ``mde`` the smallest difference the test detects at 80 % power (alpha 0.05,
two-sided, noncentral t with the row's df and SE); ``episodes`` the common episodes."""
GAP_COLUMNS = (
    "condition", "mode", "label", "kind", "seeds", "partners", "unit", "test", "estimand", "n", "df", "episodes",
    "self_play", "zsc", "zsc_minus_self", "se", "ci_low", "ci_high", "t", "p", "mde", "seed_gaps", "p_holm",
    "verdict",
)  # fmt: skip
"""zsc_gap.csv, in order; ``zsc_minus_self`` is ZSC minus self-play (negative: the partner costs the team)."""

ESTIMAND_METHOD = "the method's expected return (seeds and episodes random)"
ESTIMAND_POOLED = "the method's expected return with a new partner (seeds, partners and episodes random)"
ESTIMAND_POLICY = "this policy's expected return (episodes random)"
ESTIMAND_POLICY_POOLED = "this policy's expected return with a new partner (partners and episodes random)"


@dataclass
class RunInfo:
    path: Path
    method: str
    seed: int
    env: EnvSpec
    train: dict[str, Any]
    summary: dict[str, Any]
    label: str = ""
    """The method, or method@budget when the report holds runs of one method with different budgets."""
    evals: list[tuple[pd.DataFrame, dict[str, Any], Path]] = field(default_factory=list)
    curves: list[Path] = field(default_factory=list)
    """eval/over_training_*.csv: evaluations of the run's checkpoints (rpt eval/zsc --checkpoint all)."""
    team: dict[str, Any] = field(default_factory=dict)
    """The run's team.json (slots, members, targets)."""

    def __post_init__(self) -> None:
        self.label = self.label or self.method

    @functools.cached_property
    def episodes(self) -> pd.DataFrame | None:
        """The run's episodes.csv, read (and checked) once for every part of the report that uses it; None when
        the run has none."""
        path = RunFolder(self.path).episodes
        return read_csv(path, RUN_FILE_FIX) if path.is_file() else None

    @property
    def team_roles(self) -> tuple[str, ...]:
        """The roles ``rpt train --team`` named (empty: every agent is on the team)."""
        return tuple(str(r) for r in self.train.get("team", ()))


def _team_words(info: RunInfo) -> str:
    return ", ".join(info.team_roles) if info.team_roles else "every agent"


@dataclass(eq=False)
class Condition:
    """One evaluation condition: self-play, or ZSC with one partner (a trained run or a scripted team), in one
    action mode. A pooled condition (``members`` set) holds the ZSC conditions of two or more trained partner runs
    of one method with the same slots and mode; its partners are a random factor crossed with the seeds and the
    episodes."""

    kind: str
    partner: str | None
    slots: str | None
    deterministic: bool
    runs: list[tuple[RunInfo, pd.DataFrame, dict[str, Any]]] = field(default_factory=list)
    partner_name: str | None = None
    """The partner run's folder name (``ddqn_seed100``) or the scripted partner (``scripted:greedy``)."""
    partner_run: str | None = None
    """The partner run's folder (absolute, to key conditions by; partners.csv records it relative to the report
    folder), when the partner is a trained run."""
    members: list[Condition] = field(default_factory=list)

    @property
    def pooled(self) -> bool:
        return bool(self.members)

    @property
    def name(self) -> str:
        if self.kind == "selfplay":
            return "self-play"
        # A run that names its team (--team) swaps its team's slots only: "all team slots", never "all slots".
        team = any(info.team_roles for c in self.parts for info, _, _ in c.runs)
        slots = f"{self.slots} team slots" if team and self.slots == "all" else f"{self.slots} slots"
        if self.pooled:
            return f"ZSC ({self.partner}, {len(self.members)} partners pooled, {slots})"
        return f"ZSC ({self.partner_name or self.partner}, {slots})"

    @property
    def mode(self) -> str:
        return "deterministic" if self.deterministic else "stochastic"

    @property
    def parts(self) -> list[Condition]:
        """The per-partner conditions whose data this one holds (itself unless pooled)."""
        return self.members or [self]


def _method_key(label: str) -> tuple[int, str]:
    # An ablation (shared-ppo:VARIANT) sorts after the method it varies.
    base = base_method(label.split("@", 1)[0])
    return (METHOD_ORDER.index(base) if base in METHOD_ORDER else len(METHOD_ORDER), label)


#: The way on from a damaged file of a run (episodes.csv, updates.csv, eval_during_training.csv).
RUN_FILE_FIX = "restore it from a copy, or train that run again"
#: The way on from a damaged evaluation file (eval/*.csv).
EVAL_FILE_FIX = "rerun that evaluation with --force"


def check_csv(path: Path, fix: str) -> None:
    """Refuse, in one line naming the file and the line, a CSV file whose rows do not all have one field per
    column of its header: a row torn by a killed writer, or two rows run together (pandas reads a short row as
    missing values, and stops at a long one with a message that names no file). ``fix``: the way on."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise RptError(f"cannot read {path}: the file is empty; {fix}")
            for row in reader:
                if row and len(row) != len(header):
                    raise RptError(f"cannot read {path}: line {reader.line_num} has {len(row)} fields where the "
                                   f"header has {len(header)} (a torn or mixed row); {fix}")  # fmt: skip
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise RptError(f"cannot read {path}: {_one_line(exc)}; {fix}") from None


def read_csv(path: Path, fix: str, **kwargs: Any) -> pd.DataFrame:
    """``pd.read_csv(path, **kwargs)`` of a file that ``check_csv`` accepts; a file pandas cannot read is refused in
    one line naming it (and the line, where pandas names one)."""
    check_csv(path, fix)
    try:
        return pd.read_csv(path, **kwargs)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, ValueError) as exc:
        raise RptError(f"cannot read {path}: {_one_line(exc)}; {fix}") from None


def _read_eval(path: Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    """``rpt_cli.evaluate.read_eval`` of a file that ``check_csv`` accepts."""
    check_csv(path, EVAL_FILE_FIX)
    return read_eval(path)


def _one_line(exc: BaseException) -> str:
    """An exception's message on one line ("Error tokenizing data. C error: Expected 3 fields in line 5, saw 4\\n")."""
    return re.sub(r"\s+", " ", str(exc)).strip() or type(exc).__name__


def load_runs(runs: Sequence[Path], allow_changed_env: bool = False) -> list[RunInfo]:
    infos: list[RunInfo] = []
    if not runs:
        raise RptError("give at least one run folder")
    if len({Path(r).resolve() for r in runs}) < len(runs):
        raise RptError("a run folder is listed twice")
    for run in map(Path, runs):
        if not run.is_dir():
            raise RptError(f"no run folder at {run}; make one with: rpt train --out {run}")
        rf = RunFolder(run)
        if not rf.team.is_file():
            raise RptError(f"{run} is not a run folder (no {rf.team.name}); make one with: rpt train --out {run}")
        env, train = run_env(run, allow_changed_env)
        team = json.loads(rf.team.read_text())
        summary_file = rf.summary
        summary = json.loads(summary_file.read_text()) if summary_file.is_file() else {}
        info = RunInfo(run, str(team["method"]), int(train.get("seed", 0)), env, train, summary, team=team)
        folder = rf.eval_dir
        for csv_path in sorted(folder.glob("*.csv")) if folder.is_dir() else []:
            json_path = csv_path.with_suffix(".json")
            if not json_path.is_file():
                continue
            try:
                kind = json.loads(json_path.read_text()).get("kind")
            except (OSError, json.JSONDecodeError):
                raise RptError(f"{json_path} is damaged; rerun that evaluation with --force") from None
            if kind == "rpt-eval-curve":
                info.curves.append(csv_path)
                continue
            df, meta = _read_eval(csv_path)
            if meta.get("checkpoint") is None:
                info.evals.append((df, meta, csv_path))
        infos.append(info)
    first = infos[0]
    for info in infos[1:]:
        if info.env != first.env:
            raise RptError(
                f"{info.path} was trained on {info.env.describe()} and {first.path} on {first.env.describe()}; "
                "report runs of one game together"
            )
        if info.team_roles != first.team_roles:
            raise RptError(
                f"{info.path} counts the team return of {_team_words(info)} and {first.path} of "
                f"{_team_words(first)} (rpt train --team); report runs whose team is the same"
            )
    budgets: dict[str, set[int]] = {}
    for info in infos:
        budgets.setdefault(info.method, set()).add(int(info.train.get("timesteps", 0)))
    for info in infos:
        steps = int(info.train.get("timesteps", 0))
        info.label = info.method if len(budgets[info.method]) == 1 else f"{info.method}@{_short(steps)}"
    seen: dict[tuple[str, int], Path] = {}
    for info in infos:
        key = (info.label, info.seed)
        if key in seen:
            raise RptError(f"{seen[key]} and {info.path} are both {info.label} seed {info.seed}; pass one of them")
        seen[key] = info.path
    return infos


def _short(steps: int) -> str:
    """3000000 -> '3M', 500000 -> '500k'."""
    for unit, div in (("M", 1_000_000), ("k", 1_000)):
        if steps >= div and steps % (div // 10) == 0:
            value = steps / div
            return f"{value:g}{unit}"
    return str(steps)


def _partner_identity(meta: dict[str, Any], report_runs: dict[str, str]) -> tuple[str | None, str | None]:
    """(partner name, partner run folder) of a ZSC evaluation's sidecar; older sidecars name no partner run
    folder name, which is then read from the folder. A sidecar names the partner run where it was evaluated (an
    absolute path on that machine); where that is not one of the report's runs but exactly one of them has its
    folder name (``report_runs``: name -> resolved path, names that occur once), the partner is that run: a study
    restored from its store on another machine, or played from another checkout, reports the same."""
    run = meta.get("partner_run")
    resolved = str(Path(run).resolve()) if run else None
    if run and resolved not in report_runs.values() and Path(run).name in report_runs:
        resolved = report_runs[Path(run).name]
    name = meta.get("partner_name") or (Path(run).name if run else meta.get("partner"))
    return (str(name) if name is not None else None), resolved


def collect_conditions(infos: Sequence[RunInfo]) -> list[Condition]:
    """Self-play and one ZSC condition per partner (run or scripted team), slots and mode; then, for every partner
    method with two or more partner runs in the same slots and mode, their pooled condition after them."""
    conditions: dict[tuple[Any, ...], Condition] = {}
    names = Counter(info.path.name for info in infos)
    report_runs = {info.path.name: str(info.path.resolve()) for info in infos if names[info.path.name] == 1}
    for info in infos:
        for df, meta, path in info.evals:
            kind = str(meta["condition"])
            name, run = _partner_identity(meta, report_runs) if kind == "zsc" else (None, None)
            key = (kind, meta.get("partner"), name, meta.get("slots"), bool(meta["deterministic"]))
            cond = conditions.setdefault(
                key, Condition(kind, meta.get("partner"), meta.get("slots"), key[4], partner_name=name, partner_run=run)
            )
            if any(r[0] is info for r in cond.runs):
                other = next(r[2]["_path"] for r in cond.runs if r[0] is info)
                raise RptError(f"{info.path} has two evaluations of {cond.name} ({cond.mode}): {other} and {path}; "
                               "move one out of eval/")  # fmt: skip
            cond.runs.append((info, df, {**meta, "_path": str(path)}))
    order = {"selfplay": 0, "zsc": 1}
    singles = sorted(conditions.values(), key=lambda c: (c.deterministic, order.get(c.kind, 2), str(c.partner),
                                                         str(c.slots), str(c.partner_name)))  # fmt: skip
    out: list[Condition] = []
    for i, cond in enumerate(singles):
        out.append(cond)
        nxt = singles[i + 1] if i + 1 < len(singles) else None
        group = (cond.kind, cond.partner, cond.slots, cond.deterministic)
        if cond.partner_run is None or (nxt is not None and (nxt.kind, nxt.partner, nxt.slots, nxt.deterministic)
                                        == group and nxt.partner_run is not None):  # fmt: skip
            continue
        members = [c for c in singles if (c.kind, c.partner, c.slots, c.deterministic) == group and c.partner_run]
        if len(members) >= 2:
            out.append(Condition(cond.kind, cond.partner, cond.slots, cond.deterministic, members=members))
    return out


def _common_episodes(cond: Condition) -> tuple[int, int, bool]:
    """The (seed, episodes) most evaluations of the condition used, and whether all did."""
    counts = Counter((int(m["seed"]), int(m["episodes"])) for part in cond.parts for _, _, m in part.runs)
    (seed, episodes), _ = counts.most_common(1)[0]
    return seed, episodes, len(counts) == 1


def _baseline_frames(
    cond: Condition, env: EnvSpec, allow_changed_env: bool = False, team_roles: tuple[str, ...] = ()
) -> dict[str, pd.DataFrame]:
    """The scripted teams on the condition's episodes (in ZSC with the same partner, in the same slots): HeMAC's
    three, or ``random`` on other games; their team return counts the runs' team (``team_roles``). A pooled
    condition takes its members' (none are played for it)."""
    if cond.pooled:
        return {}
    seed, episodes, _ = _common_episodes(cond)
    out: dict[str, pd.DataFrame] = {}
    partner: Team | None = None
    if cond.kind == "zsc":
        meta = next(m for _, _, m in cond.runs if int(m["seed"]) == seed and int(m["episodes"]) == episodes)
        if meta.get("partner_run"):
            partner_path = Path(cond.partner_run or meta["partner_run"])  # the report's own partner run
            if not partner_path.is_dir():
                return out
            partner = load_team(partner_path, allow_changed_env=allow_changed_env)
        else:
            partner = scripted_team(str(meta["partner"]).split(":", 1)[1], env)
        pdet = meta.get("partner_deterministic")  # None: the partner's actor-critics act as the team's
    for name in BASELINES if env.is_hemac else ("random",):
        team = scripted_team(name, env)
        team.team_roles = team_roles
        if cond.kind == "selfplay":
            out[team.label] = selfplay(team, episodes, seed, cond.deterministic)
        else:
            assert partner is not None
            out[team.label] = zsc(team, partner, episodes, seed, cond.deterministic, pdet, str(cond.slots))
    return out


def _budget(info: RunInfo) -> str:
    steps = info.summary.get("env_steps")
    per_policy = int(info.train.get("timesteps", 0))
    return f"{per_policy:,} steps/policy" + (f" ({int(steps):,} env steps)" if steps else "")


#: label -> seed -> partner name ("" in self-play) -> that evaluation's per-episode frame.
Cells = dict[str, dict[int, dict[str, pd.DataFrame]]]


def _cells(
    cond: Condition, conditions: Sequence[Condition], baselines: dict[int, dict[str, pd.DataFrame]]
) -> tuple[Cells, dict[str, str], list[str]]:
    """A condition's per-episode frames by label, seed and partner, every label's kind (method or baseline), and
    the labels in table order: methods in the paper's order, then the baselines (one seed each, seed 0)."""
    index = {id(c): i for i, c in enumerate(conditions)}
    cells: Cells = {}
    kinds: dict[str, str] = {}
    for part in cond.parts:
        key = part.partner_name or ""
        for info, df, _ in part.runs:
            cells.setdefault(info.label, {}).setdefault(info.seed, {})[key] = df
            kinds[info.label] = "method"
        for name, df in baselines.get(index.get(id(part), -1), {}).items():
            cells.setdefault(name, {}).setdefault(0, {})[key] = df
            kinds[name] = "baseline"
    labels = sorted((lab for lab in cells if kinds[lab] == "method"), key=_method_key)
    labels += [lab for lab in cells if kinds[lab] == "baseline"]
    return cells, kinds, labels


def _scores(df: pd.DataFrame, slot: str = "any") -> pd.Series:
    """A run's team return per episode seed (the mean if an episode seed appears twice), in the episodes where
    ``slot`` was swapped (all of them for ``any``)."""
    part = df if slot == "any" else df[df["swapped_slot"] == slot]
    return part.groupby("episode_seed", sort=True)["team_return"].mean()


def _arrays(
    sides: Sequence[dict[int, dict[str, pd.DataFrame]]], slot: str = "any"
) -> tuple[list[tuple[list[int], FloatArray]], int] | None:
    """Each side as an array (seed, partner, episode) on the partners and episode seeds every side shares (seeds
    lacking one of those partners are left out), and the number of common episodes; None if nothing is shared."""
    partners = sorted(set.intersection(*(set(per) for side in sides for per in side.values())))
    if not partners:
        return None
    series = [{seed: [_scores(per[p], slot) for p in partners] for seed, per in sorted(side.items())
               if all(p in per for p in partners)} for side in sides]  # fmt: skip
    if any(not s for s in series):
        return None
    common: pd.Index | None = None
    for side in series:
        for per in side.values():
            for s in per:
                common = s.index if common is None else common.intersection(s.index)
    if common is None or len(common) == 0:
        return None
    common = common.sort_values()
    out = [(list(side), np.array([[s.loc[common].to_numpy(float) for s in per] for per in side.values()]))
           for side in series]  # fmt: skip
    return out, len(common)


def _unit(arrays: Sequence[FloatArray]) -> str:
    """The random factors an estimate treats as such: seeds (if any side has two or more), partners (if pooled)
    and episodes."""
    names = []
    if any(a.shape[0] >= 2 for a in arrays):
        names.append("seeds")
    if arrays[0].shape[1] >= 2:
        names.append("partners")
    names.append("episodes")
    return " x ".join(names)


def _estimate(values: FloatArray, bounds: Bounds | None = None, confidence: float = 0.95) -> CrossedEstimate | None:
    from rpt_cli.stats import crossed_mean

    try:
        return crossed_mean(values, FACTORS, confidence=confidence, bounds=bounds)
    except ValueError:
        return None


def team_bounds(infos: Sequence[RunInfo]) -> Bounds | None:
    """The bounds of the runs' team return where their env declares one player's (``metadata["return_bounds"]``):
    every interval is clipped to them, and a sample with no variance gets the bounded interval (rpt_cli.stats)."""
    return infos[0].env.team_return_bounds(infos[0].team_roles) if infos else None


def _check_bounds_hold(conditions: Sequence[Condition], bounds: Bounds | None) -> None:
    """Refuse, in one line, runs whose team returns leave the bounds their env declares (beyond round-off:
    ``rpt_cli.stats.leaves_bounds``, the test every interval applies)."""
    from rpt_cli.stats import leaves_bounds

    if bounds is None:
        return
    for cond in conditions:
        for part in cond.parts:
            for info, df, _ in part.runs:
                lo, hi = float(df["team_return"].min()), float(df["team_return"].max())
                if leaves_bounds(lo, hi, bounds):
                    raise RptError(
                        f"{info.path}: team returns run from {lo:g} to {hi:g}, outside the bounds its env declares "
                        f"({bounds[0]:g} to {bounds[1]:g}: metadata['return_bounds'] times the team's slots); fix the "
                        "env's metadata"
                    )


def build_tables(
    conditions: Sequence[Condition], baselines: dict[int, dict[str, pd.DataFrame]], bounds: Bounds | None = None
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The results table and the comparisons table. ``bounds``: the team return's (:func:`team_bounds`).

    The interval for the method's expected return (seeds, partners and episodes random) is never narrower than the
    one for these episodes (seeds random): where the crossed estimate comes out narrower (a variance component
    truncated at 0, or more df), it is widened to hold the other, since a broader target cannot be known better."""
    from rpt_cli.stats import holm, summarize, t_interval

    rows: list[dict[str, Any]] = []
    comps: list[dict[str, Any]] = []
    for cond in conditions:
        uniform = _common_episodes(cond)[2]
        cells, kinds, labels = _cells(cond, conditions, baselines)
        slot_values = ["any"]
        if cond.kind == "zsc":
            slot_values += sorted({s for per_seed in cells.values() for per in per_seed.values()
                                   for df in per.values() for s in df["swapped_slot"]})  # fmt: skip
        for slot in slot_values:
            for label in labels:
                got = _arrays([cells[label]], slot)
                if got is None:
                    continue
                ((_, arr),), _ = got
                s = summarize([a.ravel() for a in arr], bounds=bounds)
                est = _estimate(arr, bounds)
                one = arr.shape[0] == 1
                row = {"condition": cond.name, "mode": cond.mode, "swapped_slot": slot, "label": label,
                       "kind": kinds[label], **s.as_dict(), "partners": arr.shape[1]}  # fmt: skip
                row.update(
                    se=est.se if est else np.nan, ci_low=est.ci_low if est else np.nan,
                    ci_high=est.ci_high if est else np.nan, ci_df=est.df if est else np.nan, ci_unit=_unit([arr]),
                    ci_estimand=(ESTIMAND_POLICY_POOLED if cond.pooled else ESTIMAND_POLICY) if one
                    else (ESTIMAND_POOLED if cond.pooled else ESTIMAND_METHOD),
                )  # fmt: skip
                if not one:
                    lo, hi = t_interval(arr.mean(axis=(1, 2)), bounds=bounds)
                    row.update(ci_low_these_episodes=lo, ci_high_these_episodes=hi)
                    if np.isfinite(lo) and np.isfinite(row["ci_low"]):
                        row.update(ci_low=min(row["ci_low"], lo), ci_high=max(row["ci_high"], hi))
                eval_seeds = sorted({int(d["episode_seed"].min()) for per in cells[label].values()
                                     for d in per.values()})  # fmt: skip
                row["first_episode_seed"] = eval_seeds[0] if len(eval_seeds) == 1 else "mixed"
                rows.append(row)
        cond_comps: list[dict[str, Any]] = []
        for a, b in itertools.combinations(labels, 2):
            if kinds[a] == "baseline" and kinds[b] == "baseline":
                continue
            compared = _compare(cells[a], cells[b], kinds, bounds)
            row = {"condition": cond.name, "mode": cond.mode, "a": a, "b": b, **compared}
            cond_comps.append(row)
        adjusted = holm([r["p"] for r in cond_comps]) if cond_comps else np.array([])
        for r, p_adj in zip(cond_comps, adjusted, strict=True):
            r["p_holm"] = p_adj
            r["verdict"] = _verdict(r)
        comps += cond_comps
        if not uniform:
            for r in rows:
                if r["condition"] == cond.name and r["mode"] == cond.mode:
                    r["first_episode_seed"] = f"{r['first_episode_seed']} (runs differ)"
    results = pd.DataFrame(rows, columns=list(RESULT_COLUMNS)) if rows else pd.DataFrame()
    return results, pd.DataFrame(comps, columns=list(COMPARISON_COLUMNS))


def _compare(
    cells_a: dict[int, dict[str, pd.DataFrame]],
    cells_b: dict[int, dict[str, pd.DataFrame]],
    kinds: dict[str, str],
    bounds: Bounds | None = None,
) -> dict[str, Any]:
    """One comparison of a against b (diff = a - b) on the episodes (and partners) both share.

    Every case is the crossed random-effects difference (``rpt_cli.stats.crossed_difference``): each side's seeds
    are a random factor of their own, the common episodes (and partners) a random factor shared by both sides, so
    the interval covers the difference in expected return. A side with one seed (a scripted team, a one-seed run)
    contributes its episode variance only: its seed is taken as fixed. One seed on each side leaves only the
    episodes: the interval is about those two trained policies (unit ``episodes``).
    """
    from rpt_cli.stats import _hedges_g, crossed_difference

    got = _arrays([cells_a, cells_b])
    if got is None:
        return {"unit": "none", "test": "not testable: no episode (or partner) in common", "p": np.nan}
    ((seeds_a, xa), (seeds_b, xb)), episodes = got
    try:
        est = crossed_difference(xa, xb, FACTORS, bounds=bounds)
    except ValueError as exc:
        return {"unit": "none", "test": f"not testable: {exc}", "p": np.nan}
    na, nb = len(seeds_a), len(seeds_b)
    row: dict[str, Any] = {
        "seeds_a": na, "seeds_b": nb, "partners": xa.shape[1], "unit": _unit([xa, xb]), "test": TEST_CROSSED,
        "n": na + nb, "df": est.df, "episodes": episodes, "mean_a": float(xa.mean()), "mean_b": float(xb.mean()),
        "diff": est.mean, "se": est.se, "ci_low": est.ci_low, "ci_high": est.ci_high, "t": est.t, "p": est.p,
        "mde": est.mde,
    }  # fmt: skip
    if na >= 2 and nb >= 2:
        row["estimand"] = "difference in expected return (seeds and episodes random)"
        row["hedges_g"] = _hedges_g(xa.mean(axis=(1, 2)), xb.mean(axis=(1, 2)))
    elif na >= 2 or nb >= 2:
        multi, single = (xa, xb) if na >= 2 else (xb, xa)
        diffs = multi.mean(axis=(1, 2)) - single.mean()
        row["seed_diffs"] = " ".join(f"{x:.2f}" for x in (diffs if na >= 2 else -diffs))
        row["estimand"] = "the method's expected return minus the one-seed side's (its seed fixed; episodes random)"
    else:
        d = (xa - xb).ravel()
        sd = float(d.std(ddof=1)) if d.size > 1 else np.nan
        row["d_z"] = float(d.mean() / sd) if sd and np.isfinite(sd) and sd > 0 else np.nan
        row["estimand"] = "the difference between these two policies (episodes random)"
    if xa.shape[1] >= 2:
        row["estimand"] = row["estimand"].replace("episodes random", "partners and episodes random")
    return row


def zsc_gaps(
    conditions: Sequence[Condition], baselines: dict[int, dict[str, pd.DataFrame]], bounds: Bounds | None = None
) -> pd.DataFrame:
    """Per ZSC condition and method (or baseline): ZSC minus self-play of the same policies on the same episodes.

    ``zsc_minus_self`` is what swapping the partner into one slot costs a team (negative) or gives it. Episode j
    of both evaluations starts from the same environment seed, so the gap is paired by seed and by episode: the
    array ZSC[seed, partner, episode] - self-play[seed, episode] is a crossed random-effects sample whose mean's
    interval (``rpt_cli.stats.crossed_mean``) covers the expected gap over seeds, partners (when pooled) and
    episodes; with one seed (and for the scripted teams) it is over that policy's episodes. Holm's correction runs
    over the rows of each ZSC condition.
    """
    from rpt_cli.stats import difference_bounds, holm

    selfplay_of = {c.mode: c for c in conditions if c.kind == "selfplay"}
    rows: list[dict[str, Any]] = []
    for zc in conditions:
        if zc.kind != "zsc" or zc.mode not in selfplay_of:
            continue
        sp, _, _ = _cells(selfplay_of[zc.mode], conditions, baselines)
        zs, kinds, labels = _cells(zc, conditions, baselines)
        group: list[dict[str, Any]] = []
        for label in (lab for lab in labels if lab in sp):
            seeds = sorted(set(sp[label]) & set(zs[label]))
            if not seeds:
                continue
            zsub = {k: zs[label][k] for k in seeds}
            partners = sorted(set.intersection(*(set(per) for per in zsub.values())))
            spx = {k: dict.fromkeys(partners, next(iter(sp[label][k].values()))) for k in seeds}
            got = _arrays([zsub, spx]) if partners else None
            row: dict[str, Any] = {"condition": zc.name, "mode": zc.mode, "label": label, "kind": kinds[label]}
            if got is None:
                row.update({"seeds": len(seeds), "unit": "none", "test": "not testable: no episode in common",
                            "p": np.nan})  # fmt: skip
                group.append(row)
                continue
            ((zseeds, z), (sseeds, s)), episodes = got
            s = s[[sseeds.index(k) for k in zseeds]]
            gaps = z - s
            est = _estimate(gaps, difference_bounds(bounds))
            row.update({"seeds": len(zseeds), "partners": z.shape[1], "episodes": episodes,
                        "self_play": float(s.mean()), "zsc": float(z.mean()), "zsc_minus_self": float(gaps.mean()),
                        "seed_gaps": " ".join(f"{g:.2f}" for g in gaps.mean(axis=(1, 2))),
                        "unit": _unit([gaps]), "test": TEST_CROSSED,
                        "estimand": "expected ZSC minus self-play" + (
                            " (seeds" + (", partners" if z.shape[1] > 1 else "") + " and episodes random)"
                            if len(zseeds) > 1 else " of this policy (" + (
                                "partners and " if z.shape[1] > 1 else "") + "episodes random)")})  # fmt: skip
            if est is None:
                row.update({"test": "not testable: fewer than 2 episodes", "p": np.nan})
            else:
                row.update({"n": len(zseeds), "df": est.df, "se": est.se, "ci_low": est.ci_low,
                            "ci_high": est.ci_high, "t": est.t, "p": est.p, "mde": est.mde})  # fmt: skip
            group.append(row)
        for r, p_adj in zip(group, holm([r["p"] for r in group]) if group else [], strict=True):
            r["p_holm"] = p_adj
            if not np.isfinite(p_adj):
                r["verdict"] = "not testable"
            elif p_adj >= ALPHA:
                r["verdict"] = "no significant gap"
            else:
                r["verdict"] = f"ZSC {'lower' if r['zsc_minus_self'] < 0 else 'higher'} (p_holm={p_adj:.3g})"
        rows += group
    return pd.DataFrame(rows, columns=list(GAP_COLUMNS)) if rows else pd.DataFrame()


def _verdict(r: dict[str, Any]) -> str:
    p = r.get("p_holm")
    if p is None or not np.isfinite(p):
        return "not testable"
    if p >= ALPHA:
        return "no significant difference"
    better = r["a"] if r["diff"] > 0 else r["b"]
    unit = "" if "seeds" in str(r.get("unit")) else f", {r.get('unit')}"
    return f"{better} higher (p_holm={p:.3g}{unit})"


def partner_table(conditions: Sequence[Condition], results: pd.DataFrame, bounds: Bounds | None = None) -> pd.DataFrame:
    """Per ZSC partner (each trained partner run and each scripted partner) and mode: the partner's own self-play
    (from the partner run's ``eval/``: its mean over episodes with a t interval over them, an interval for that
    one policy) beside every label's mean ZSC return with it, so a reader sees whether a partner is competent."""
    from rpt_cli.stats import t_interval

    rows: list[dict[str, Any]] = []
    for cond in conditions:
        if cond.kind != "zsc" or cond.pooled:
            continue
        row: dict[str, Any] = {"condition": cond.name, "mode": cond.mode, "partner": cond.partner_name or cond.partner,
                               "partner_run": cond.partner_run or ""}  # fmt: skip
        row.update(partner_self_play=np.nan, partner_self_play_ci_low=np.nan, partner_self_play_ci_high=np.nan,
                   partner_episodes=np.nan)  # fmt: skip
        if cond.partner_run:
            path = RunFolder(cond.partner_run).eval_file(eval_stem("selfplay", cond.deterministic))
            if path.is_file():
                x = _read_eval(path)[0]["team_return"].to_numpy(float)
                lo, hi = t_interval(x, bounds=bounds) if x.size > 1 else (np.nan, np.nan)
                row.update(partner_self_play=float(x.mean()), partner_self_play_ci_low=lo,
                           partner_self_play_ci_high=hi, partner_episodes=int(x.size))  # fmt: skip
        elif not results.empty and str(cond.partner).startswith("scripted:"):
            # A scripted partner's self-play is its baseline row (the scripted team on the same episodes).
            base = results[(results["condition"] == "self-play") & (results["label"] == cond.partner)
                           & (results["mode"] == cond.mode) & (results["swapped_slot"] == "any")]  # fmt: skip
            if not base.empty:
                b = base.iloc[0]
                row.update(partner_self_play=float(b["mean"]), partner_self_play_ci_low=float(b["ci_low"]),
                           partner_self_play_ci_high=float(b["ci_high"]),
                           partner_episodes=int(b["episodes"]))  # fmt: skip
        if not results.empty:
            sel = results[(results["condition"] == cond.name) & (results["mode"] == cond.mode)
                          & (results["swapped_slot"] == "any")]  # fmt: skip
            for _, r in sel.iterrows():
                row[f"zsc {r['label']}"] = r["mean"]
        rows.append(row)
    return pd.DataFrame(rows)


def training_curves(infos: Sequence[RunInfo]) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """method -> per seed (x = target-policy agent steps per slot, y = team return) from episodes.csv."""
    curves: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for info in sorted(infos, key=lambda i: (_method_key(i.label), i.seed)):
        df = info.episodes
        if df is None or df.empty:
            continue
        team = info.team
        first = team["targets"][0]
        col = f"agent_steps_{first}"
        if col not in df.columns:
            continue
        plays = sum(1 for t in team["targets"] if t == first)
        curves.setdefault(info.label, []).append((df[col].to_numpy() / plays, df["team_return"].to_numpy()))
    return curves


def diagnostic_rows(infos: Sequence[RunInfo]) -> dict[str, pd.DataFrame]:
    """label -> the updates.csv rows of its runs (seed, learner, group, algo, own steps, the plotted diagnostics);
    runs trained without diagnostics have none. ``group``: the learner's name less its slot index (``ppo_drone``)."""
    from rpt_cli.plots import DIAGNOSTIC_PANELS

    wanted = ["learner", "algo", "own_steps", *(c for c, _ in DIAGNOSTIC_PANELS)]
    frames: dict[str, list[pd.DataFrame]] = {}
    for info in sorted(infos, key=lambda i: (_method_key(i.label), i.seed)):
        path = RunFolder(info.path).updates
        if not path.is_file():
            continue
        df = read_csv(path, RUN_FILE_FIX, usecols=lambda c: c in wanted)
        if df.empty:
            continue
        df.insert(0, "seed", info.seed)
        df.insert(2, "group", df["learner"].str.replace(r"_\d+$", "", regex=True))
        frames.setdefault(info.label, []).append(df)
    return {label: pd.concat(parts, ignore_index=True) for label, parts in frames.items()}


def eval_points(infos: Sequence[RunInfo]) -> pd.DataFrame:
    """Evaluation-over-training points: eval_during_training.csv, or the run's checkpoint evaluations
    (eval/over_training_*.csv) for the conditions the periodic evaluation did not cover."""
    frames = []
    names = {"selfplay": "self-play"}
    for info in infos:
        sources = [RunFolder(info.path).eval_during_training, *info.curves]
        covered: set[tuple[str, bool]] = set()
        for path in sources:
            if not path.is_file():
                continue
            df = read_csv(path, RUN_FILE_FIX if path.parent == info.path else EVAL_FILE_FIX, keep_default_na=False)
            if df.empty:
                continue
            df["condition"] = [names.get(c, f"ZSC ({p})") for c, p in zip(df["condition"], df["partner"], strict=True)]
            keys = set(zip(df["condition"], df["deterministic"].astype(str) == "True", strict=True))
            if keys <= covered:
                continue
            covered |= keys
            if "deterministic" in df.columns and df["deterministic"].astype(str).eq("True").all():
                df["condition"] = df["condition"] + " (deterministic)"
            frames.append(pd.DataFrame({"label": info.label, "seed": info.seed, "condition": df["condition"],
                                        "x": df["target_agent_steps"], "mean": df["mean"], "se": df["se"],
                                        "step": df["env_steps"]}))  # fmt: skip
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def build_report(
    runs: Sequence[Path],
    out: Path,
    *,
    baselines: bool = True,
    window: int = 100,
    force: bool = False,
    command: str | None = None,
    crossplay: Path | None = None,
    allow_changed_env: bool = False,
) -> str:
    """Write the report files into ``out``; returns a short text summary. ``allow_changed_env``: report runs
    whose --env factory changed since training (the baselines are played on the factory as it is now).

    Every input is read before anything is written, and the report is written into a temporary sibling folder
    that replaces ``out``'s report files only once all of it is written: a report that fails leaves ``out`` as it
    was (an existing report is replaced only with ``force``)."""
    from rpt_cli.plots import label_colors, plot_bars, plot_diagnostics, plot_eval_over_training, plot_training_curves

    xp_meta, xp_md = read_crossplay(crossplay) if crossplay is not None else (None, None)
    infos = load_runs(runs, allow_changed_env)
    code_md = run_code_markdown(infos)  # refuses runs of code not shown to train the same bits
    conditions = collect_conditions(infos)
    if not conditions:
        raise RptError(
            f"none of the {len(infos)} runs has evaluations in eval/; run rpt eval RUN and rpt zsc RUN first"
        )
    bounds = team_bounds(infos)
    _check_bounds_hold(conditions, bounds)
    modes = sorted({c.mode for c in conditions})
    diagnostics = diagnostic_rows(infos)
    curves = training_curves(infos)
    points = eval_points(infos)
    seeds_table = (
        crossplay_seed_table(crossplay, xp_meta, bounds) if crossplay is not None and xp_meta is not None else None
    )
    planned = [out / f for f in REPORT_FILES] + [out / f"bars_{m}.png" for m in modes]
    planned += [out / f"diagnostics_{label_for(label)}.png" for label in diagnostics]
    if crossplay is not None:
        planned += [out / f for f in (*CROSSPLAY_COPIED, "crossplay_seeds.csv")]
    refuse_existing_report(out, planned, force)
    # Every input is checked: the progress display (rpt report --progress) starts here, a line of the phases.
    phases = [*(["scripted baselines"] if baselines else []), "tables and tests", "plots", "files"]
    with task("report", len(phases), "phases") as bar, staged_report(out, force) as stage:
        base: dict[int, dict[str, pd.DataFrame]] = {}
        if baselines:
            bar.describe("report: scripted baselines")
            with task("scripted baselines", len(conditions), "conditions") as each:
                for i, c in enumerate(conditions):
                    base[i] = _baseline_frames(c, infos[0].env, allow_changed_env, infos[0].team_roles)
                    each.advance()
            bar.advance()
        bar.describe("report: tables and tests")
        results, comps = build_tables(conditions, base, bounds)
        gaps = zsc_gaps(conditions, base, bounds)
        partners = partner_table(conditions, results, bounds)
        bar.advance()
        bar.describe("report: plots")
        if not partners.empty:
            # The report names the partner runs relative to itself (a committed report names no machine's paths).
            partners["partner_run"] = [relative_path(p, out) if p else "" for p in partners["partner_run"]]
            write_atomic(stage / "partners.csv", partners.to_csv(index=False))
        write_atomic(stage / "results.csv", results.to_csv(index=False))
        write_atomic(stage / "comparisons.csv", comps.to_csv(index=False))
        if not gaps.empty:
            write_atomic(stage / "zsc_gap.csv", gaps.to_csv(index=False))

        seeds_of = {m: sorted(i.seed for i in infos if i.label == m) for m in {i.label for i in infos}}
        budgets = {m: sorted({_budget(i) for i in infos if i.label == m}) for m in seeds_of}
        caveat_runs = "; ".join(
            f"{m} (seed{'s' if len(s) > 1 else ''} {', '.join(map(str, s))}: {' / '.join(budgets[m])})"
            for m, s in sorted(seeds_of.items(), key=lambda kv: _method_key(kv[0]))
        )
        plots: list[str] = []
        # One colour per label in every figure.
        colors = label_colors([*seeds_of, *results["label"]])
        brake = _baseline_mean(results, "self-play", "scripted:brake-circle")
        if curves:
            plot_training_curves(curves, stage / "training_curves.png", window=window,
                                 title="Training (team return)",
                                 baselines={"brake-circle (self-play)": brake} if brake is not None else None,
                                 note=f"moving average over {window} episodes; {caveat_runs}",
                                 colors=colors)  # fmt: skip
            plots.append("training_curves.png")
        if not points.empty:
            plot_eval_over_training(points, stage / "eval_over_training.png",
                                    title="Evaluation during training",
                                    baselines={"brake-circle (self-play)": brake} if brake is not None else None,
                                    note=caveat_runs, colors=colors)  # fmt: skip
            plots.append("eval_over_training.png")
        for label, rows in sorted(diagnostics.items(), key=lambda kv: _method_key(kv[0])):
            name = f"diagnostics_{label_for(label)}.png"
            plot_diagnostics(rows, stage / name, title=f"Learner diagnostics: {label}",
                             note=f"updates.csv of each run, binned over own steps; {caveat_runs}")  # fmt: skip
            plots.append(name)
        for mode in modes:
            sub = results[(results["mode"] == mode) & (results["swapped_slot"] == "any")]
            table = pd.DataFrame({"label": sub["label"], "condition": sub["condition"], "mean": sub["mean"],
                                  "ci_low": sub["ci_low"], "ci_high": sub["ci_high"], "kind": sub["kind"]})  # fmt: skip
            plot_bars(table, stage / f"bars_{mode}.png", title=f"Mean team return, {mode} actions (95% CI)",
                      note=caveat_runs, colors=colors)  # fmt: skip
            plots.append(f"bars_{mode}.png")
            slots = results[(results["mode"] == mode) & (results["swapped_slot"] != "any")]
            if not slots.empty:
                table = pd.DataFrame({"label": slots["label"], "condition": slots["condition"].str.replace(
                    r"^ZSC \((.*)\)$", r"\1", regex=True) + ": " + slots["swapped_slot"] + " swapped",
                    "mean": slots["mean"], "ci_low": slots["ci_low"], "ci_high": slots["ci_high"],
                    "kind": slots["kind"]})  # fmt: skip
                plot_bars(table, stage / f"bars_zsc_slots_{mode}.png", title=f"ZSC by swapped slot, {mode} (95% CI)",
                          note=caveat_runs, colors=colors)  # fmt: skip
                plots.append(f"bars_zsc_slots_{mode}.png")

        bar.advance()
        bar.describe("report: files")
        md = _markdown(conditions, results, comps, caveat_runs, plots, command, gaps, partners, bounds)
        md += _sides_markdown(infos, conditions, window)
        md += code_md
        if crossplay is not None and xp_meta is not None and xp_md is not None and seeds_table is not None:
            copy_crossplay(crossplay, stage)
            write_atomic(stage / "crossplay_seeds.csv", seeds_table.to_csv(index=False))
            md += "\n" + _crossplay_markdown(xp_meta, xp_md, {str(i.path.resolve()) for i in infos})
            md += "\n".join(_crossplay_seed_markdown(seeds_table))
        write_atomic(stage / "results.md", _results_markdown(results))
        write_atomic(stage / "report.md", md)
        # Paths relative to the report folder (``out``, where ``stage`` goes), never absolute: a committed report
        # names its runs wherever the checkout lies; the command stays as it was typed.
        meta = {
            "runs": [relative_path(i.path, out) for i in infos],
            "evaluations": [relative_path(m["_path"], out) for c in conditions if not c.pooled for _, _, m in c.runs],
            "baselines": baselines,
            "window": window,
            "return_bounds": list(bounds) if bounds is not None else None,
            "crossplay": relative_path(crossplay, out) if crossplay is not None else None,
            "command": command,
            # git_dirty as provenance.json's report_dirty: the code a report runs differs from HEAD.
            "versions": {**package_versions(), **code_revision(paths=REPORT_CODE_PATHS)},
        }
        write_atomic(stage / "report.json", json.dumps(meta, indent=2) + "\n")
        # Which revision made the runs, their evaluations and this report (make check-results reads it).
        write_provenance(stage, [i.path for i in infos], evaluations=[crossplay] if crossplay is not None else [])
        bar.advance()

    def count(n: int, word: str) -> str:
        return f"{n} {word}{'' if n == 1 else 's'}"

    lines = [f"report of {count(len(infos), 'run')}, {count(len(conditions), 'condition')} -> {out}"]
    for _, r in results[results["swapped_slot"] == "any"].iterrows():
        ci = "—" if np.isnan(r["ci_low"]) else f"[{r['ci_low']:.2f}, {r['ci_high']:.2f}]"  # one episode: no CI
        lines.append(f"  {r['condition']:<28} {r['mode']:<13} {r['label']:<22} {r['mean']:8.2f} "
                     f"{ci}  seeds {r['seeds']}, episodes {r['episodes']}")  # fmt: skip
    return "\n".join(lines)


#: Report files named by a pattern (the others: ``REPORT_FILES``, ``REPORT_FIXED``): a report with --force removes
#: those of the report it replaces that it does not write itself.
REPORT_PATTERNS = ("bars_*.png", "diagnostics_*.png")
REPORT_FIXED = ("provenance.json", "training_curves.png", "eval_over_training.png", "crossplay_seeds.csv")


def _report_file(path: Path) -> bool:
    """Whether ``path`` is a file an ``rpt report`` writes."""
    name = path.name
    return name in (*REPORT_FILES, *REPORT_FIXED, *CROSSPLAY_COPIED) or any(path.match(p) for p in REPORT_PATTERNS)


def refuse_existing_report(out: Path, planned: Sequence[Path], force: bool) -> None:
    """Refuse, before anything is computed or written, to replace report files without ``force``."""
    if out.exists() and not out.is_dir():
        raise RptError(f"--out {out} exists and is not a folder; choose another --out")
    existing = [p for p in planned if p.exists()]
    if existing and not force:
        raise RptError(f"{existing[0]} already exists; pass --force to replace it or --out to write elsewhere")


@contextmanager
def staged_report(out: Path, force: bool) -> Iterator[Path]:
    """A temporary folder beside ``out`` to write a report into. When the block succeeds, its files go into place:
    the folder becomes ``out`` (if there was none), or its files replace ``out``'s one by one (renames on one file
    system), with ``force`` also removing the replaced report's files that this one does not write; files of
    others in ``out`` stay. When the block fails, the folder goes, and so do the parent folders made for it:
    nothing half-written is left."""
    made = [p for p in (out.parent, *out.parent.parents) if not p.exists()]
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    except OSError as exc:
        raise RptError(f"cannot write to {out.parent}: {exc.strerror}; choose another --out") from None
    try:
        yield stage
        if not out.exists():
            os.rename(stage, out)
            return
        stale = [p for p in out.iterdir() if _report_file(p) and not (stage / p.name).exists()] if force else []
        for path in sorted(stage.iterdir()):
            os.replace(path, out / path.name)
        for path in stale:
            path.unlink()
        stage.rmdir()
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        for folder in made:
            try:
                folder.rmdir()
            except OSError:
                break
        raise


def read_crossplay(folder: Path) -> tuple[dict[str, Any], str]:
    """The metadata and Markdown of an ``rpt crossplay`` output folder; a one-line error if it is not one."""
    meta_path = folder / "crossplay.json"
    missing = [f for f in ("crossplay.json", "crossplay.md", *CROSSPLAY_COPIED) if not (folder / f).is_file()]
    if missing:
        raise RptError(f"{folder} is not a complete rpt crossplay folder (no {missing[0]}); make it with "
                       f"rpt crossplay RUN... --out {folder}")  # fmt: skip
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as exc:
        raise RptError(f"cannot read {meta_path}: {exc}") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("runs"), list):
        raise RptError(f"{meta_path} is not an rpt crossplay record (no list of runs)")
    return meta, (folder / "crossplay.md").read_text()


def copy_crossplay(folder: Path, out: Path) -> None:
    """Copy the cross-play tables and heatmap into the report folder, each by an atomic rename."""
    for name in CROSSPLAY_COPIED:
        dest = out / name
        tmp = dest.with_name(f".{name}.tmp")
        try:
            shutil.copyfile(folder / name, tmp)
            os.replace(tmp, dest)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise RptError(f"cannot write {dest}: {exc.strerror}") from None


#: The way on from a damaged file of an ``rpt crossplay`` folder.
CROSSPLAY_FIX = "rerun rpt crossplay with --force"

#: The columns of crossplay_seeds.csv (``crossplay_seed_table``).
CROSSPLAY_SEED_COLUMNS = [
    "method", "kind", "seeds", "unit", "estimand", "df", "self_play", "self_play_ci_low", "self_play_ci_high",
    "cross_play", "cross_play_se", "cross_play_ci_low", "cross_play_ci_high", "cross_minus_self",
    "cross_minus_self_se", "cross_minus_self_ci_low", "cross_minus_self_ci_high",
]  # fmt: skip


def _crossplay_cells(episodes: pd.DataFrame, labels: Sequence[str]) -> FloatArray | None:
    """(guest, host, episode) team returns of ``labels``, each cell the mean over the slots the guest took, on the
    episode seeds every cell shares; None if a cell is missing."""
    sub = episodes[episodes["guest"].isin(labels) & episodes["host"].isin(labels)]
    table = sub.groupby(["guest", "host", "episode_seed"])["team_return"].mean()
    common: pd.Index | None = None
    per: dict[tuple[str, str], pd.Series] = {}
    for g in labels:
        for h in labels:
            try:
                s = table.loc[(g, h)]
            except KeyError:
                return None
            per[(g, h)] = s
            common = s.index if common is None else common.intersection(s.index)
    if common is None or len(common) < 2:
        return None
    return np.array([[per[(g, h)].loc[common].to_numpy(float) for h in labels] for g in labels])


def crossplay_seed_table(folder: Path, meta: dict[str, Any], bounds: Bounds | None = None) -> pd.DataFrame:
    """Per method (and the partner runs as a group of their own): self-play, cross-play between its seeds and
    ``cross_minus_self``, cross-play minus self-play. From the per-episode cells (``crossplay_episodes.csv``) the
    intervals are ``rpt_cli.stats.crossplay_estimate``'s: a jackknife over seeds plus the episodes' shared
    variance, for the method's expected cross-play; from the matrix alone, the seed jackknife (an interval for
    these episodes). Groups with fewer than 3 seeds get the means only."""
    from rpt_cli.stats import crossplay_estimate, crossplay_jackknife

    matrix = read_csv(folder / "crossplay_matrix.csv", CROSSPLAY_FIX, index_col=0)
    matrix.index = matrix.index.astype(str)
    matrix.columns = matrix.columns.astype(str)
    labels = [str(x) for x in meta.get("labels", matrix.columns)]
    partners = {str(x) for x in meta.get("partners", [])}
    episodes_file = folder / "crossplay_episodes.csv"
    episodes = (read_csv(episodes_file, CROSSPLAY_FIX, keep_default_na=False, na_values=[""],
                         dtype={"host": str, "guest": str}) if episodes_file.is_file() else None)  # fmt: skip
    methods: dict[str, str] = {}
    for label, run in zip(labels, meta.get("runs", [None] * len(labels)), strict=True):
        team_file = RunFolder(run).team if run else None
        try:
            methods[label] = str(json.loads(team_file.read_text())["method"]) if team_file else ""
        except (OSError, ValueError, KeyError):
            methods[label] = ""
        methods[label] = methods[label] or label.split("/")[0]
    groups = [(m, [lab for lab in labels if methods[lab] == m and lab not in partners], "method")
              for m in dict.fromkeys(methods[lab] for lab in labels if lab not in partners)]  # fmt: skip
    if partners:
        groups.append(("partners", [lab for lab in labels if lab in partners], "partners"))
    rows = []
    for method, mine, kind in groups:
        if len(mine) < 2:
            continue
        m = matrix.loc[mine, mine].to_numpy(float)
        row: dict[str, Any] = {"method": method, "kind": kind, "seeds": len(mine)}
        cells = _crossplay_cells(episodes, mine) if episodes is not None and len(mine) >= 3 else None
        if cells is not None:
            e = crossplay_estimate(cells, bounds=bounds)
            row.update(unit="seeds x episodes", estimand="the method's expected self-play, cross-play between its "
                       "seeds and their difference (seeds and episodes random)")  # fmt: skip
        elif len(mine) >= 3:
            e = crossplay_jackknife(m, bounds=bounds)
            row.update(unit="seeds (jackknife)", estimand="self-play, cross-play and their difference on these "
                       "episodes (seeds random, episodes fixed)")  # fmt: skip
        else:
            off = ~np.eye(len(mine), dtype=bool)
            cross, self_play = float(m[off].mean()), float(np.diag(m).mean())
            row.update(unit="none (fewer than 3 seeds)", self_play=self_play, cross_play=cross,
                       cross_minus_self=cross - self_play)  # fmt: skip
            rows.append(row)
            continue
        row.update(df=e.df, self_play=e.self_play, self_play_ci_low=e.self_play_ci[0],
                   self_play_ci_high=e.self_play_ci[1], cross_play=e.cross_play, cross_play_se=e.cross_play_se,
                   cross_play_ci_low=e.cross_play_ci[0], cross_play_ci_high=e.cross_play_ci[1],
                   cross_minus_self=e.gap, cross_minus_self_se=e.gap_se, cross_minus_self_ci_low=e.gap_ci[0],
                   cross_minus_self_ci_high=e.gap_ci[1])  # fmt: skip
        rows.append(row)
    return pd.DataFrame(rows, columns=CROSSPLAY_SEED_COLUMNS)


def _crossplay_seed_markdown(table: pd.DataFrame) -> list[str]:
    if table.empty:
        return []

    def ci(lo: Any, hi: Any) -> str:
        return f"[{lo:.2f}, {hi:.2f}]" if pd.notna(lo) else ""

    lines = [
        "### Cross-play between seeds",
        "",
        "Per method (and the partner runs as a group), from the matrix above: self-play (the diagonal), "
        "cross-play between its seeds (the off-diagonal cells) and cross-play minus self-play. A seed is a row and "
        "a column, so the cells are not independent: the intervals are a jackknife over seeds (each seed's row and "
        "column left out in turn, seeds - 1 df), with the episodes' shared variance added where the per-episode "
        "cells are at hand (unit seeds x episodes), checked by simulation (tests/test_calibration.py). "
        "`crossplay_seeds.csv` holds the table.",
        "",
        "| method | seeds | unit | self-play [95 % CI] | cross-play [95 % CI] | cross - self [95 % CI] |",
        "|---|---:|---|---:|---:|---:|",
    ]
    for r in table.itertuples():
        lines.append(
            f"| {r.method} | {r.seeds} | {r.unit} | {r.self_play:.2f} {ci(r.self_play_ci_low, r.self_play_ci_high)} | "
            f"{r.cross_play:.2f} {ci(r.cross_play_ci_low, r.cross_play_ci_high)} | "
            f"{r.cross_minus_self:.2f} {ci(r.cross_minus_self_ci_low, r.cross_minus_self_ci_high)} |"
        )
    return [*lines, ""]


def _crossplay_markdown(meta: dict[str, Any], md: str, report_runs: set[str]) -> str:
    """The cross-play section of report.md: ``rpt crossplay``'s Markdown one heading level down."""
    lines = md.splitlines()
    body = [("#" + ln if ln.startswith("#") else ln) for ln in lines[1:]]  # drop its title, demote the rest
    while body and not body[0].strip():
        body.pop(0)
    parts = ["## Cross-play", ""]
    if meta.get("command"):
        parts += [f"Command: `{meta['command']}`", ""]
    runs = {str(r) for r in meta["runs"]}
    if runs != report_runs:
        parts += [f"Its runs are not this report's: {len(runs & report_runs)} of its {len(runs)} runs are among "
                  f"the report's {len(report_runs)}.", ""]  # fmt: skip
    parts += [*body, "", "![crossplay.png](crossplay.png)", ""]
    return "\n".join(parts)


def _baseline_mean(results: pd.DataFrame, condition: str, label: str) -> float | None:
    sel = results[
        (results["condition"] == condition) & (results["label"] == label) & (results["swapped_slot"] == "any")
    ]
    return float(sel["mean"].iloc[0]) if len(sel) else None


_RESULT_COLS = ["label", "seeds", "partners", "episodes", "mean", "std", "ci_low", "ci_high", "ci_df", "ci_unit",
                "ci_low_these_episodes", "ci_high_these_episodes", "iqm_seeds", "iqm_episodes"]  # fmt: skip


def _present(df: pd.DataFrame, cols: Sequence[str]) -> list[str]:
    return [c for c in cols if c in df.columns and df[c].notna().any()]


def _results_markdown(results: pd.DataFrame) -> str:
    parts = ["# Results", "", CI_CAVEAT, ""]
    for (cond, mode, slot), g in results.groupby(["condition", "mode", "swapped_slot"], sort=False):
        title = f"{cond}, {mode}" + ("" if slot == "any" else f", {slot} swapped")
        parts += [f"## {title}", "", markdown_table(g[_present(g, _RESULT_COLS)]), ""]
    return "\n".join(parts)


CI_CAVEAT = (
    "Intervals (95 %) and what they cover. A method's mean is the grand mean over its seeds (and partners, when "
    "pooled) and the common episodes. Its interval (ci_low, ci_high) is for the method's expected return: seeds, "
    "partners (pooled rows) and episodes are random factors crossed with each other (every seed plays the same "
    "episodes), and the variance of the mean is the crossed random-effects one from the ANOVA mean squares, with "
    "Satterthwaite's df (ci_df); ci_unit names the factors. With one seed, or for a scripted team, the interval is "
    "for that one policy over episodes. ci_*_these_episodes (two seeds or more) is the t interval over seed means: "
    "an interval for the method on these fixed episodes, narrower because the episodes' shared difficulty is held "
    "fixed. Coverage and the tests' size are checked by simulation (tests/test_calibration.py)."
)


def opponent_table(conditions: Sequence[Condition]) -> pd.DataFrame:
    """With ``--team``: the opponents' mean return (``opponent_return``) of every label in every condition, over
    all its runs' episodes, beside the team's."""
    rows = []
    for cond in conditions:
        by_label: dict[str, list[pd.DataFrame]] = {}
        for info, df, _ in cond.runs:
            if "opponent_return" in df.columns:
                by_label.setdefault(info.label, []).append(df)
        for label, frames in sorted(by_label.items(), key=lambda kv: _method_key(kv[0])):
            both = pd.concat(frames)
            rows.append({
                "condition": cond.name, "mode": cond.mode, "label": label, "runs": len(frames),
                "episodes": len(both), "team_return": round(float(both["team_return"].mean()), 4),
                "opponent_return": round(float(both["opponent_return"].mean()), 4),
            })  # fmt: skip
    return pd.DataFrame(rows)


def opposed_runs(infos: Sequence[RunInfo], window: int) -> list[tuple[RunInfo, list[Opposition]]]:
    """Runs without ``--team`` whose roles' returns over their last ``window`` training episodes move against
    each other (:func:`rpt_cli.sides.opposed_roles`), with the opposed pairs."""
    found = []
    for info in infos:
        df = info.episodes
        if info.team_roles or df is None:
            continue
        slots = list(info.team["slots"])
        cols = [f"return_{s}" for s in slots]
        if not set(cols) <= set(df.columns):
            continue
        pairs = opposed_roles(slots, df[cols].tail(window).to_numpy(float).tolist())
        if pairs:
            found.append((info, pairs))
    return found


def run_revisions(run: Path) -> list[tuple[str | None, bool | None]]:
    """(git revision, dirty) of the code that trained a run: the one it started at, then each that resumed it."""
    try:
        doc = json.loads(RunFolder(run).versions.read_text())
    except (OSError, ValueError):
        return [(None, None)]
    out = [(doc.get("git_revision"), doc.get("git_dirty"))]
    for r in doc.get("resumed", []) if isinstance(doc.get("resumed"), list) else []:
        if isinstance(r, dict):
            out.append((r.get("git_revision"), r.get("git_dirty")))
    return list(dict.fromkeys(out))


def run_code_markdown(infos: Sequence[RunInfo]) -> str:
    """The report's "Code revisions" section: which revision trained each run. Runs trained by code that differs
    (rpt_cli.store.run_code_fingerprint: the tree of provenance.RUN_PATHS) are combined only where a committed
    same-bits record (python -m rpt_cli.samebits, experiments/same_bits/) shows the revisions train equal
    bits; else the report is refused in one line."""
    from rpt_cli.provenance import ROOT
    from rpt_cli.samebits import RECORDS, equal_code_groups, load_records
    from rpt_cli.store import run_code_fingerprint

    cache: dict[tuple[str | None, bool | None], str] = {}

    def fingerprint(rev: str | None, dirty: bool | None) -> str:
        if (rev, dirty) not in cache:
            fp = run_code_fingerprint(rev) if rev and dirty is False else None
            # A dirty or unknown revision is its own code: it matches only itself.
            cache[(rev, dirty)] = fp or f"{'dirty' if dirty else 'unknown'}:{rev}"
        return cache[(rev, dirty)]

    by_run = {i.path: run_revisions(i.path) for i in infos}
    fps = [fingerprint(r, d) for revs in by_run.values() for r, d in revs]
    groups = equal_code_groups(fps, load_records(ROOT / RECORDS)) if len(set(fps)) > 1 else [set(fps)]
    names = {fp: f"{rev[:12] if rev else 'no revision'}{' (dirty)' if d else ''}" for (rev, d), fp in cache.items()}
    if len(groups) > 1:
        sets = []
        for g in groups:
            runs = [p.name for p, revs in by_run.items() if any(fingerprint(r, d) in g for r, d in revs)]
            sets.append(f"{', '.join(sorted(names[f] for f in g))} ({len(runs)} runs: {runs[0]}...)")
        shown = [n for n in names.values() if not n.startswith("no ")][:2]
        hint = f"python -m rpt_cli.samebits {' '.join(n.split()[0] for n in shown)}" if len(shown) == 2 else "retrain"
        raise RptError(f"the runs were trained by code that differs ({'; '.join(sets)}) and no committed same-bits "
                       f"record shows equal bits; run {hint} and commit its record, or retrain")  # fmt: skip
    lines = ["", "## Code revisions", ""]
    if len(set(fps)) > 1:
        lines.append("The runs were trained by revisions whose run code differs; committed same-bits records "
                     "(experiments/same_bits/) show they train equal bits, so they are combined.")  # fmt: skip
        lines.append("")
    lines += ["| run | trained at | continued at | evaluated at |", "|---|---|---|---|"]
    for path, revs in by_run.items():
        first, rest = revs[0], revs[1:]
        evals = []
        for side in sorted((path / "eval").glob("*.json")) if (path / "eval").is_dir() else []:
            try:
                v = json.loads(side.read_text()).get("versions", {})
            except (OSError, ValueError, AttributeError):
                continue
            if isinstance(v, dict) and v.get("git_revision"):
                evals.append(f"{str(v['git_revision'])[:12]}{' (dirty)' if v.get('git_dirty') else ''}")
        lines.append(f"| {path.name} | {names[fingerprint(*first)]} | "
                     f"{', '.join(names[fingerprint(*r)] for r in rest) or '—'} | "
                     f"{', '.join(dict.fromkeys(evals)) or '—'} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def _sides_markdown(infos: Sequence[RunInfo], conditions: Sequence[Condition], window: int) -> str:
    """The report's statement of the game's sides: who the team return counts (``--team``) with the opponents'
    return apart, or, without it, the runs whose roles' returns are opposed."""
    first = infos[0]
    if first.team_roles:
        slots = list(first.team["slots"])
        table = opponent_table(conditions)
        team = sides_text(slots, first.team_roles)
        parts = ["## Team and opponents", "", f"Team: {team} (rpt train --team). team_return sums the team's "
                 "rewards alone; ZSC and cross-play swapped only the team's slots.", ""]  # fmt: skip
        if not table.empty:
            parts += ["The opponents' mean return beside the team's (episodes of every run pooled):", "",
                      markdown_table(table), ""]  # fmt: skip
        return "\n".join(parts) + "\n"
    opposed = opposed_runs(infos, window)
    if not opposed:
        return ""
    parts = ["## Sides", "", f"The team return sums every agent's reward, but over the last {window} training "
             "episodes of these runs the returns of two roles move against each other: if they are opponents, the "
             "sum mixes the sides. Train with --team ROLE for the team's roles: the team return then counts the "
             "team alone and the others' is reported apart.", ""]  # fmt: skip
    parts += [f"- {info.path.name}: {'; '.join(p.text() for p in pairs)}" for info, pairs in opposed]
    return "\n".join([*parts, ""]) + "\n"


def _bounds_note(bounds: Bounds | None) -> str:
    """How the report's intervals treat the team return's bounds, and a sample that shows no variance."""
    if bounds is None:
        return (
            "The env declares no return bounds: where every value an interval rests on is the same (no "
            "variance seen, which is not certainty), no interval or test can be given and the cells are blank."
        )
    return (
        f"The env declares the team return's bounds, {bounds[0]:g} to {bounds[1]:g} (a gap or difference "
        f"{bounds[0] - bounds[1]:g} to {bounds[1] - bounds[0]:g}): every interval is clipped to them, and where "
        "every value an interval rests on is the same (no variance seen, which is not certainty) the interval "
        "is the exact bounded one over the independent draws the data hold (one per seed, or per disjoint pair "
        "of seeds in cross-play; docs: evaluation), with its exact test."
    )


def _markdown(
    conditions: Sequence[Condition],
    results: pd.DataFrame,
    comps: pd.DataFrame,
    caveat_runs: str,
    plots: Sequence[str],
    command: str | None,
    gaps: pd.DataFrame | None = None,
    partners: pd.DataFrame | None = None,
    bounds: Bounds | None = None,
) -> str:
    parts = ["# rpt report", ""]
    if command:
        parts += [f"Command: `{command}`", ""]
    parts += [
        f"Runs: {caveat_runs}.",
        "",
        CI_CAVEAT + " Scripted baselines are evaluated on the same episode seeds (and in ZSC with the same partner "
        "in the same slots). IQM: interquartile mean.",
        "",
        "Comparisons (a - b): the difference of the two sides' grand means on their common episodes (and "
        "partners), with the crossed random-effects variance: each side's seeds a factor of their own, episodes "
        "(and partners) shared. The interval covers the difference in expected return; a one-seed side (a "
        "scripted team, a one-seed run) is taken as fixed, and one seed on each side compares those two policies "
        "over episodes (unit episodes). Each row states its unit, estimand, n (seeds), Satterthwaite df and mde, "
        "the smallest true difference the test would detect with 80 % probability at alpha 0.05 (two-sided, "
        "before Holm). Holm's correction runs over each condition's rows.",
        "",
        _bounds_note(bounds),
        "",
    ]
    if partners is not None and not partners.empty:
        parts += ["## Partners", "",
                  "Each ZSC partner's own self-play (a trained partner: its run's evaluation; a scripted one: its "
                  "baseline row; t interval over the episodes: that one policy) beside every label's mean ZSC return "
                  "with it.", "",
                  markdown_table(partners.drop(columns=["partner_run"], errors="ignore")), ""]  # fmt: skip
        blank = partners[partners["partner_self_play"].isna()] if "partner_self_play" in partners else partners
        for _, r in blank.iterrows():
            how = (f"`rpt eval` of the partner run, `{r['partner_run']}` from this report's folder (it has no "
                   "self-play evaluation)" if r["partner_run"]
                   else "the report's scripted baselines (rpt report without --no-baselines)")  # fmt: skip
            parts += [f"- {r['partner']}: no self-play to show; it comes from {how}.", ""]
    for cond in conditions:
        seed, episodes, uniform = _common_episodes(cond)
        sel = results[(results["condition"] == cond.name) & (results["mode"] == cond.mode)]
        parts += [f"## {cond.name}, {cond.mode} actions", ""]
        if cond.pooled:
            names = ", ".join(str(m.partner_name) for m in cond.members)
            parts += [f"Pooled over the partner runs {names}: partners are a random factor crossed with seeds and "
                      "episodes.", ""]  # fmt: skip
        parts += [f"Episode seeds {seed}..{seed + episodes - 1} ({episodes} per run)"
                  + ("" if uniform else "; some runs were evaluated on other episodes (not paired)")
                  + ".", ""]  # fmt: skip
        top = sel[sel["swapped_slot"] == "any"]
        parts += [markdown_table(top[["kind", *_present(top, _RESULT_COLS)]]), ""]
        slots = sel[sel["swapped_slot"] != "any"]
        if not slots.empty:
            parts += ["By swapped slot:", "", markdown_table(slots[["swapped_slot", *_present(slots, _RESULT_COLS)]]),
                      ""]  # fmt: skip
        if not comps.empty:
            c = comps[(comps["condition"] == cond.name) & (comps["mode"] == cond.mode)]
            if not c.empty:
                cols = _present(c, ("a", "b", "seeds_a", "seeds_b", "unit", "n", "df", "diff", "ci_low", "ci_high",
                                    "p", "mde", "d_z", "hedges_g", "p_holm", "verdict"))  # fmt: skip
                parts += ["Pairwise comparisons (a - b):", "", markdown_table(c[cols], floatfmt=".3g"), ""]
    if gaps is not None and not gaps.empty:
        parts += ["## ZSC gap: ZSC minus self-play of the same policies", "",
                  "zsc_minus_self, negative when the partner in one slot costs the team. Paired by seed and episode: "
                  "ZSC[seed, partner, episode] - self-play[seed, episode] as a crossed random-effects sample, so "
                  "the interval covers the expected gap over seeds, partners (pooled rows) and episodes; one seed "
                  "or a scripted team: that policy over episodes. seed_gaps: each seed's mean gap. Holm over each "
                  "condition's rows.", ""]  # fmt: skip
        for (gcond, gmode), g in gaps.groupby(["condition", "mode"], sort=False):
            cols = _present(g, ("label", "seeds", "partners", "unit", "n", "df", "self_play", "zsc", "zsc_minus_self",
                                "ci_low", "ci_high", "seed_gaps", "p", "mde", "p_holm", "verdict"))  # fmt: skip
            parts += [f"### {gcond}, {gmode} actions", "", markdown_table(g[cols], floatfmt=".3g"), ""]
    if plots:
        parts += ["## Plots", ""] + [f"![{p}]({p})" for p in plots] + [""]
    return "\n".join(parts)
