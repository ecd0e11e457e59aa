"""``rpt report``: result tables, pairwise tests and plots from evaluated runs.

Inputs are run folders. From each it reads the final evaluations in ``eval/`` (written by ``rpt eval`` and
``rpt zsc``), the training episodes (``episodes.csv``) and the periodic evaluations (``eval_during_training.csv``).

Unit of replication. Runs of one method with different seeds are its replicates: with two seeds or more, a
method's mean is the mean of its seed means, and its standard error and 95 % CI are across seeds (the CI a t
interval with seeds - 1 df; a bootstrap over a handful of seeds undercovers). Every comparison is made on the unit
its design allows, and the tables give that unit, its n, the test's df and its power (``mde``, below):

* two methods with two seeds or more each: Welch's t on seed means (Welch–Satterthwaite df), with Mann-Whitney U
  and Hedges' g beside it;
* a method with two seeds or more against a one-seed reference (a scripted baseline, a one-seed method or
  partner run): per-seed differences on the common episodes (for each seed, the mean over the episode seeds it
  shares with the reference of method minus reference), then a one-sample t over the seeds (df seeds - 1);
* one seed on each side: the paired t (and Wilcoxon) over the common episodes (df episodes - 1). Its unit is the
  episode: it says whether those two trained policies differ, not whether the methods do, and nothing about the
  variance between seeds; the tables say so.

The ZSC gap (ZSC minus self-play of the same policies) is paired by seed the same way. Power: ``mde`` is the
smallest true difference the test would detect with 80 % probability at alpha 0.05 (two-sided, before Holm),
computed from the noncentral t distribution with the test's df and its SE from the observed SD
(``rpt_cli.stats.min_detectable_difference``). Holm's correction is applied over the comparisons of each
condition, and over the gap rows of each ZSC condition.

Files written into the output folder::

    results.csv / results.md     per condition, mode, (swapped slot) and method or baseline: seeds, episodes,
                                 mean, std, SE, 95% CI (ci_unit, ci_df), IQM across seeds and episodes, median
    comparisons.csv              every pair: unit, test, n, df, difference, SE, 95% CI, t, p, mde, effect
                                 sizes, Holm-adjusted p, verdict (COMPARISON_COLUMNS)
    zsc_gap.csv                  per ZSC condition and method: ZSC minus self-play, paired by seed, with unit,
                                 n, df, CI, p, mde (GAP_COLUMNS)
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
                                 the gap with seed-level (jackknife) intervals (CROSSPLAY_SEED_COLUMNS)
    report.json                  inputs, command, versions
    provenance.json              the git revision of the runs, their evaluations and this report
                                 (``make check-results`` compares it with the code)
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from rpt_cli.crossplay import markdown_table
from rpt_cli.errors import RptError
from rpt_cli.evaluate import (
    load_team,
    read_eval,
    refuse_overwrite,
    run_env,
    scripted_team,
    selfplay,
    write_atomic,
    zsc,
)
from rpt_cli.evaluate import versions as package_versions
from rpt_cli.provenance import write_provenance
from rpt_cli.runfolder import RunFolder, label_for
from rpt_cli.team import Team
from rpt_cli.vecenv import EnvSpec

BASELINES = ("random", "brake-circle", "greedy")
METHOD_ORDER = ("ippo", "shared-ppo", "rpt", "ddqn", "a2c", "dqn")
ALPHA = 0.05
REPORT_FILES = ("results.csv", "results.md", "comparisons.csv", "zsc_gap.csv", "report.md", "report.json")
CROSSPLAY_COPIED = ("crossplay.csv", "crossplay_matrix.csv", "crossplay_split.csv", "crossplay.png")
COMPARISON_COLUMNS = (
    "condition", "mode", "a", "b", "seeds_a", "seeds_b", "unit", "test", "n", "df", "episodes", "mean_a", "mean_b",
    "diff", "se", "ci_low", "ci_high", "t", "p", "mde", "seed_diffs", "d_z", "p_wilcoxon", "paired_t", "p_paired_t",
    "welch_t", "p_welch", "mwu_u", "p_mwu", "hedges_g", "p_holm", "verdict",
)  # fmt: skip
"""comparisons.csv, in order. ``unit`` is ``seeds``, ``episodes`` or ``none``; ``n`` counts that unit (for Welch:
both methods' seeds); ``df`` is the test's; ``mde`` the smallest difference it detects at 80 % power (alpha 0.05,
two-sided, noncentral t with the row's df and SE); ``episodes`` the common episodes a paired difference is over
(the fewest of any seed)."""
GAP_COLUMNS = (
    "condition", "mode", "label", "kind", "seeds", "unit", "test", "n", "df", "episodes", "self_play", "zsc", "gap",
    "se", "gap_ci_low", "gap_ci_high", "t", "p", "mde", "seed_gaps", "d_z", "p_wilcoxon", "p_holm", "verdict",
)  # fmt: skip
"""zsc_gap.csv, in order; ``unit``, ``n``, ``df``, ``mde`` and ``episodes`` as in :data:`COMPARISON_COLUMNS`."""
TEST_WELCH = "Welch t on seed means"
TEST_SEED_DIFFS = "t on per-seed differences"
TEST_EPISODES = "paired t on episodes"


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

    def __post_init__(self) -> None:
        self.label = self.label or self.method


@dataclass
class Condition:
    """One evaluation condition: self-play or ZSC with a partner, in one action mode, on one episode list."""

    kind: str
    partner: str | None
    slots: str | None
    deterministic: bool
    runs: list[tuple[RunInfo, pd.DataFrame, dict[str, Any]]] = field(default_factory=list)

    @property
    def name(self) -> str:
        return "self-play" if self.kind == "selfplay" else f"ZSC ({self.partner}, {self.slots} slots)"

    @property
    def mode(self) -> str:
        return "deterministic" if self.deterministic else "stochastic"


def _method_key(label: str) -> tuple[int, str]:
    method = label.split("@", 1)[0]
    return (METHOD_ORDER.index(method) if method in METHOD_ORDER else len(METHOD_ORDER), label)


def load_runs(runs: Sequence[Path]) -> list[RunInfo]:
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
        env, train = run_env(run)
        team = json.loads(rf.team.read_text())
        summary_file = rf.summary
        summary = json.loads(summary_file.read_text()) if summary_file.is_file() else {}
        info = RunInfo(run, str(team["method"]), int(train.get("seed", 0)), env, train, summary)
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
            df, meta = read_eval(csv_path)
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


def collect_conditions(infos: Sequence[RunInfo]) -> list[Condition]:
    conditions: dict[tuple[Any, ...], Condition] = {}
    for info in infos:
        for df, meta, path in info.evals:
            kind = str(meta["condition"])
            key = (kind, meta.get("partner"), meta.get("slots"), bool(meta["deterministic"]))
            cond = conditions.setdefault(key, Condition(kind, meta.get("partner"), meta.get("slots"), key[3]))
            if any(r[0] is info for r in cond.runs):
                other = next(r[2]["_path"] for r in cond.runs if r[0] is info)
                raise RptError(f"{info.path} has two evaluations of {cond.name} ({cond.mode}): {other} and {path}; "
                               "move one out of eval/")  # fmt: skip
            cond.runs.append((info, df, {**meta, "_path": str(path)}))
    order = {"selfplay": 0, "zsc": 1}
    return sorted(conditions.values(), key=lambda c: (c.deterministic, order.get(c.kind, 2), str(c.partner)))


def _common_episodes(cond: Condition) -> tuple[int, int, bool]:
    """The (seed, episodes) most evaluations of the condition used, and whether all did."""
    counts = Counter((int(m["seed"]), int(m["episodes"])) for _, _, m in cond.runs)
    (seed, episodes), _ = counts.most_common(1)[0]
    return seed, episodes, len(counts) == 1


def _baseline_frames(cond: Condition, env: EnvSpec) -> dict[str, pd.DataFrame]:
    """The scripted teams on the condition's episodes (in ZSC with the same partner, in the same slots): HeMAC's
    three, or ``random`` on other games."""
    seed, episodes, _ = _common_episodes(cond)
    out: dict[str, pd.DataFrame] = {}
    partner: Team | None = None
    if cond.kind == "zsc":
        meta = next(m for _, _, m in cond.runs if int(m["seed"]) == seed and int(m["episodes"]) == episodes)
        if meta.get("partner_run"):
            partner_path = Path(meta["partner_run"])
            if not partner_path.is_dir():
                return out
            partner = load_team(partner_path)
        else:
            partner = scripted_team(str(meta["partner"]).split(":", 1)[1], env)
        pdet = meta.get("partner_deterministic")  # None: the partner's actor-critics act as the team's
    for name in BASELINES if env.is_hemac else ("random",):
        team = scripted_team(name, env)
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


def _by_label(
    cond: Condition, baselines: dict[str, pd.DataFrame]
) -> tuple[dict[str, list[tuple[int, pd.DataFrame]]], dict[str, str], list[str]]:
    """A condition's per-episode frames by label (a list of (seed, frame) each), every label's kind (method or
    baseline), and the labels in table order: methods in the paper's order, then the baselines."""
    by_label: dict[str, list[tuple[int, pd.DataFrame]]] = {}
    for info, df, _ in cond.runs:
        by_label.setdefault(info.label, []).append((info.seed, df))
    kinds = dict.fromkeys(by_label, "method")
    for name, df in baselines.items():
        by_label[name] = [(0, df)]
        kinds[name] = "baseline"
    labels = sorted((lab for lab in by_label if kinds[lab] == "method"), key=_method_key)
    labels += [lab for lab in by_label if kinds[lab] == "baseline"]
    return by_label, kinds, labels


def build_tables(
    conditions: Sequence[Condition], baselines: dict[int, dict[str, pd.DataFrame]]
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The results table and the comparisons table."""
    from rpt_cli.stats import holm, summarize

    rows: list[dict[str, Any]] = []
    comps: list[dict[str, Any]] = []
    for ci, cond in enumerate(conditions):
        uniform = _common_episodes(cond)[2]
        by_label, kinds, labels = _by_label(cond, baselines.get(ci, {}))
        slot_values = ["any"]
        if cond.kind == "zsc":
            slot_values += sorted({s for runs in by_label.values() for _, df in runs for s in df["swapped_slot"]})
        for slot in slot_values:
            for label in labels:
                groups = []
                for _, df in by_label[label]:
                    part = df if slot == "any" else df[df["swapped_slot"] == slot]
                    groups.append(part["team_return"].to_numpy(float))
                if any(len(g) == 0 for g in groups):
                    continue
                s = summarize(groups)
                eval_seeds = sorted({int(d["episode_seed"].min()) for _, d in by_label[label]})
                rows.append({
                    "condition": cond.name, "mode": cond.mode, "swapped_slot": slot, "label": label,
                    "kind": kinds[label], **s.as_dict(),
                    "first_episode_seed": eval_seeds[0] if len(eval_seeds) == 1 else "mixed",
                })  # fmt: skip
        # Pairwise comparisons, each on the unit its design allows (see _compare).
        cond_comps: list[dict[str, Any]] = []
        for a, b in itertools.combinations(labels, 2):
            if kinds[a] == "baseline" and kinds[b] == "baseline":
                continue
            ra, rb = by_label[a], by_label[b]
            row: dict[str, Any] = {"condition": cond.name, "mode": cond.mode, "a": a, "b": b,
                                   "seeds_a": len(ra), "seeds_b": len(rb), **_compare(ra, rb)}  # fmt: skip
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
    return pd.DataFrame(rows), pd.DataFrame(comps, columns=list(COMPARISON_COLUMNS))


def zsc_gaps(conditions: Sequence[Condition], baselines: dict[int, dict[str, pd.DataFrame]]) -> pd.DataFrame:
    """Per ZSC condition and method (or baseline): ZSC minus self-play of the same policies on the same episodes.

    The gap is what swapping the partner into one slot costs a team (negative) or gives it. Episode j of both
    evaluations starts from the same environment seed, so the gap is paired by seed and by episode: for each seed,
    the mean over its common episode seeds of ZSC minus self-play. With two seeds or more the test is the one-sample
    t over those per-seed gaps (unit seeds, df seeds - 1); with one seed (and for the scripted baselines), the
    paired t over its common episodes (unit episodes: it is about that one policy and says nothing about seed
    variance). Every row has its unit, n, df and MDE (see COMPARISON_COLUMNS); Holm's correction runs over the rows
    of each ZSC condition.
    """
    from rpt_cli.stats import holm, paired_comparison, seed_paired_comparison

    selfplay_of = {c.mode: (i, c) for i, c in enumerate(conditions) if c.kind == "selfplay"}
    rows: list[dict[str, Any]] = []
    for zi, zc in enumerate(conditions):
        if zc.kind != "zsc" or zc.mode not in selfplay_of:
            continue
        si, sc = selfplay_of[zc.mode]
        sp = _by_label(sc, baselines.get(si, {}))[0]
        zs, kinds, labels = _by_label(zc, baselines.get(zi, {}))
        group: list[dict[str, Any]] = []
        for label in (lab for lab in labels if lab in sp):
            s_by_seed, z_by_seed = dict(sp[label]), dict(zs[label])
            seeds = sorted(set(s_by_seed) & set(z_by_seed))
            if not seeds:
                continue
            paired = [_common(_scores(z_by_seed[k]), _scores(s_by_seed[k])) for k in seeds]
            row: dict[str, Any] = {"condition": zc.name, "mode": zc.mode, "label": label, "kind": kinds[label],
                                   "seeds": len(seeds)}  # fmt: skip
            if any(len(z) == 0 for z, _ in paired):
                row.update({"unit": "none", "test": "not testable: a seed has no episode in common", "p": np.nan})
                group.append(row)
                continue
            zsc_means = np.array([z.mean() for z, _ in paired])
            sp_means = np.array([s.mean() for _, s in paired])
            seed_gaps = zsc_means - sp_means
            row.update({"self_play": float(sp_means.mean()), "zsc": float(zsc_means.mean()),
                        "gap": float(seed_gaps.mean()), "seed_gaps": " ".join(f"{g:.2f}" for g in seed_gaps),
                        "episodes": min(len(z) for z, _ in paired)})  # fmt: skip
            if len(seeds) >= 2:
                sr = seed_paired_comparison(seed_gaps)
                row.update({"unit": "seeds", "test": TEST_SEED_DIFFS, "n": sr.n, "df": sr.df, "se": sr.se,
                            "gap_ci_low": sr.ci_low, "gap_ci_high": sr.ci_high, "t": sr.t, "p": sr.p,
                            "mde": sr.mde, "d_z": sr.d_z})  # fmt: skip
            elif len(paired[0][0]) >= 2:
                z, s = paired[0]
                pc = paired_comparison(z.to_numpy(), s.to_numpy())
                row.update({"unit": "episodes", "test": TEST_EPISODES, "n": pc.n, "df": pc.df, "se": pc.se,
                            "gap_ci_low": pc.ci_low, "gap_ci_high": pc.ci_high, "t": pc.t, "p": pc.p_t,
                            "mde": pc.mde, "d_z": pc.d_z, "p_wilcoxon": pc.p_wilcoxon})  # fmt: skip
            else:
                row.update({"unit": "none", "test": "not testable: one seed and one common episode", "p": np.nan})
            group.append(row)
        for r, p_adj in zip(group, holm([r["p"] for r in group]) if group else [], strict=True):
            r["p_holm"] = p_adj
            if not np.isfinite(p_adj):
                r["verdict"] = "not testable"
            elif p_adj >= ALPHA:
                r["verdict"] = "no significant gap"
            else:
                unit = "" if r["unit"] == "seeds" else f", {r['unit']}"
                r["verdict"] = f"ZSC {'lower' if r['gap'] < 0 else 'higher'} (p_holm={p_adj:.3g}{unit})"
        rows += group
    return pd.DataFrame(rows, columns=list(GAP_COLUMNS)) if rows else pd.DataFrame()


def _scores(df: pd.DataFrame) -> pd.Series:
    """A run's team return per episode seed (the mean if an episode seed appears twice)."""
    return df.groupby("episode_seed", sort=True)["team_return"].mean()


def _common(x: pd.Series, y: pd.Series) -> tuple[pd.Series, pd.Series]:
    """Two per-episode-seed series restricted to the episode seeds they share, in the same order."""
    common = x.index.intersection(y.index).sort_values()
    return x.loc[common], y.loc[common]


def _compare(ra: list[tuple[int, pd.DataFrame]], rb: list[tuple[int, pd.DataFrame]]) -> dict[str, Any]:
    """One comparison of a against b (diff = a - b) on the unit the design allows.

    * Two seeds or more on both sides: Welch's t on the seed means (unit seeds, Welch–Satterthwaite df), with
      Mann-Whitney U and Hedges' g beside it.
    * Two seeds or more on one side, one on the other (a scripted baseline, a one-seed method or partner run): for
      each seed, the mean over the episode seeds it shares with the one-seed side of a minus b; then the one-sample
      t over those per-seed differences (unit seeds, df seeds - 1). Between-seed variance is in the test, which an
      analysis of seed-averaged episodes would leave out; the one-seed side is a fixed reference on those episodes.
    * One seed on both sides: the paired t (and Wilcoxon) over their common episodes (unit episodes, df
      episodes - 1): it compares two trained policies and says nothing about seed variance.
    """
    from rpt_cli.stats import paired_comparison, seed_comparison, seed_paired_comparison

    if len(ra) >= 2 and len(rb) >= 2:
        u = seed_comparison([d["team_return"].mean() for _, d in ra], [d["team_return"].mean() for _, d in rb])
        return {"unit": "seeds", "test": TEST_WELCH, "n": u.n_a + u.n_b, "df": u.df, "mean_a": u.mean_a,
                "mean_b": u.mean_b, "diff": u.diff, "se": u.se, "ci_low": u.ci_low, "ci_high": u.ci_high,
                "t": u.welch_t, "p": u.p_welch, "mde": u.mde, "welch_t": u.welch_t, "p_welch": u.p_welch,
                "mwu_u": u.mwu_u, "p_mwu": u.p_mwu, "hedges_g": u.hedges_g}  # fmt: skip
    if len(ra) >= 2 or len(rb) >= 2:
        multi_is_a = len(ra) >= 2
        multi, single = (ra, rb) if multi_is_a else (rb, ra)
        ref = _scores(single[0][1])
        paired = [_common(_scores(d), ref) for _, d in multi]
        if any(len(m) == 0 for m, _ in paired):
            return {"unit": "none", "test": "not testable: a seed shares no episode with the one-seed side",
                    "p": np.nan}  # fmt: skip
        m_means = np.array([m.mean() for m, _ in paired])
        r_means = np.array([r.mean() for _, r in paired])
        diffs = m_means - r_means if multi_is_a else r_means - m_means
        sr = seed_paired_comparison(diffs)
        mean_a, mean_b = (m_means, r_means) if multi_is_a else (r_means, m_means)
        return {"unit": "seeds", "test": TEST_SEED_DIFFS, "n": sr.n, "df": sr.df,
                "episodes": min(len(m) for m, _ in paired), "mean_a": float(mean_a.mean()),
                "mean_b": float(mean_b.mean()), "diff": sr.mean_diff, "se": sr.se, "ci_low": sr.ci_low,
                "ci_high": sr.ci_high, "t": sr.t, "p": sr.p, "mde": sr.mde,
                "seed_diffs": " ".join(f"{x:.2f}" for x in diffs), "d_z": sr.d_z}  # fmt: skip
    xa, xb = _common(_scores(ra[0][1]), _scores(rb[0][1]))
    if len(xa) < 2:
        return {"unit": "none", "test": "not testable: one seed each and fewer than 2 common episodes", "p": np.nan}
    pc = paired_comparison(xa.to_numpy(), xb.to_numpy())
    return {"unit": "episodes", "test": TEST_EPISODES, "n": pc.n, "df": pc.df, "episodes": pc.n,
            "mean_a": pc.mean_a, "mean_b": pc.mean_b, "diff": pc.mean_diff, "se": pc.se, "ci_low": pc.ci_low,
            "ci_high": pc.ci_high, "t": pc.t, "p": pc.p_t, "mde": pc.mde, "d_z": pc.d_z, "p_wilcoxon": pc.p_wilcoxon,
            "paired_t": pc.t, "p_paired_t": pc.p_t}  # fmt: skip


def _verdict(r: dict[str, Any]) -> str:
    p = r.get("p_holm")
    if p is None or not np.isfinite(p):
        return "not testable"
    if p >= ALPHA:
        return "no significant difference"
    better = r["a"] if r["diff"] > 0 else r["b"]
    unit = "" if r.get("unit") == "seeds" else f", {r.get('unit')}"
    return f"{better} higher (p_holm={p:.3g}{unit})"


def training_curves(infos: Sequence[RunInfo]) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """method -> per seed (x = target-policy agent steps per slot, y = team return) from episodes.csv."""
    curves: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for info in sorted(infos, key=lambda i: (_method_key(i.label), i.seed)):
        path = RunFolder(info.path).episodes
        team = json.loads(RunFolder(info.path).team.read_text())
        first = team["targets"][0]
        col = f"agent_steps_{first}"
        if not path.is_file():
            continue
        df = pd.read_csv(path)
        if col not in df.columns or df.empty:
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
        df = pd.read_csv(path, usecols=lambda c: c in wanted)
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
            df = pd.read_csv(path, keep_default_na=False)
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
) -> str:
    """Write the report files; returns a short text summary."""
    from rpt_cli.plots import label_colors, plot_bars, plot_diagnostics, plot_eval_over_training, plot_training_curves

    xp_meta, xp_md = read_crossplay(crossplay) if crossplay is not None else (None, None)
    infos = load_runs(runs)
    conditions = collect_conditions(infos)
    if not conditions:
        raise RptError(
            f"none of the {len(infos)} runs has evaluations in eval/; run rpt eval RUN and rpt zsc RUN first"
        )
    modes = sorted({c.mode for c in conditions})
    diagnostics = diagnostic_rows(infos)
    planned = [out / f for f in REPORT_FILES] + [out / f"bars_{m}.png" for m in modes]
    planned += [out / f"diagnostics_{label_for(label)}.png" for label in diagnostics]
    if crossplay is not None:
        planned += [out / f for f in (*CROSSPLAY_COPIED, "crossplay_seeds.csv")]
    refuse_overwrite(planned, force)
    base = {i: _baseline_frames(c, infos[0].env) for i, c in enumerate(conditions)} if baselines else {}
    results, comps = build_tables(conditions, base)
    gaps = zsc_gaps(conditions, base)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "results.csv", results.to_csv(index=False))
    write_atomic(out / "comparisons.csv", comps.to_csv(index=False))
    if not gaps.empty:
        write_atomic(out / "zsc_gap.csv", gaps.to_csv(index=False))
    else:
        (out / "zsc_gap.csv").unlink(missing_ok=True)  # a --force rerun leaves no stale table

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
    curves = training_curves(infos)
    if curves:
        plot_training_curves(curves, out / "training_curves.png", window=window, title="Training (team return)",
                             baselines={"brake-circle (self-play)": brake} if brake is not None else None,
                             note=f"moving average over {window} episodes; {caveat_runs}", colors=colors)  # fmt: skip
        plots.append("training_curves.png")
    points = eval_points(infos)
    if not points.empty:
        plot_eval_over_training(points, out / "eval_over_training.png",
                                title="Evaluation during training",
                                baselines={"brake-circle (self-play)": brake} if brake is not None else None,
                                note=caveat_runs, colors=colors)  # fmt: skip
        plots.append("eval_over_training.png")
    for label, rows in sorted(diagnostics.items(), key=lambda kv: _method_key(kv[0])):
        name = f"diagnostics_{label_for(label)}.png"
        plot_diagnostics(rows, out / name, title=f"Learner diagnostics: {label}",
                         note=f"updates.csv of each run, binned over own steps; {caveat_runs}")  # fmt: skip
        plots.append(name)
    for mode in modes:
        sub = results[(results["mode"] == mode) & (results["swapped_slot"] == "any")]
        table = pd.DataFrame({"label": sub["label"], "condition": sub["condition"], "mean": sub["mean"],
                              "ci_low": sub["ci_low"], "ci_high": sub["ci_high"], "kind": sub["kind"]})  # fmt: skip
        plot_bars(table, out / f"bars_{mode}.png", title=f"Mean team return, {mode} actions (95% CI)",
                  note=caveat_runs, colors=colors)  # fmt: skip
        plots.append(f"bars_{mode}.png")
        slots = results[(results["mode"] == mode) & (results["swapped_slot"] != "any")]
        if not slots.empty:
            table = pd.DataFrame({"label": slots["label"], "condition": slots["condition"].str.replace(
                r"^ZSC \((.*)\)$", r"\1", regex=True) + ": " + slots["swapped_slot"] + " swapped",
                "mean": slots["mean"], "ci_low": slots["ci_low"], "ci_high": slots["ci_high"],
                "kind": slots["kind"]})  # fmt: skip
            plot_bars(table, out / f"bars_zsc_slots_{mode}.png", title=f"ZSC by swapped slot, {mode} (95% CI)",
                      note=caveat_runs, colors=colors)  # fmt: skip
            plots.append(f"bars_zsc_slots_{mode}.png")

    md = _markdown(conditions, results, comps, caveat_runs, plots, command, gaps)
    if crossplay is not None and xp_meta is not None and xp_md is not None:
        copy_crossplay(crossplay, out)
        seeds_table = crossplay_seed_table(crossplay, xp_meta)
        write_atomic(out / "crossplay_seeds.csv", seeds_table.to_csv(index=False))
        md += "\n" + _crossplay_markdown(xp_meta, xp_md, {str(i.path.resolve()) for i in infos})
        md += "\n".join(_crossplay_seed_markdown(seeds_table))
    write_atomic(out / "results.md", _results_markdown(results))
    write_atomic(out / "report.md", md)
    meta = {
        "runs": [str(i.path.resolve()) for i in infos],
        "evaluations": [m["_path"] for c in conditions for _, _, m in c.runs],
        "baselines": baselines,
        "window": window,
        "crossplay": str(crossplay.resolve()) if crossplay is not None else None,
        "command": command,
        "versions": package_versions(),
    }
    write_atomic(out / "report.json", json.dumps(meta, indent=2) + "\n")
    # Which revision made the runs, their evaluations and this report (make check-results reads it).
    write_provenance(out, [i.path for i in infos], evaluations=[crossplay] if crossplay is not None else [])
    lines = [f"report of {len(infos)} runs, {len(conditions)} conditions -> {out}"]
    for _, r in results[results["swapped_slot"] == "any"].iterrows():
        lines.append(f"  {r['condition']:<28} {r['mode']:<13} {r['label']:<22} {r['mean']:8.2f} "
                     f"[{r['ci_low']:.2f}, {r['ci_high']:.2f}]  seeds {r['seeds']}, "
                     f"episodes {r['episodes']}")  # fmt: skip
    return "\n".join(lines)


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


#: The columns of crossplay_seeds.csv (``crossplay_seed_table``).
CROSSPLAY_SEED_COLUMNS = [
    "method", "seeds", "unit", "df", "self_play", "self_play_ci_low", "self_play_ci_high", "cross_play",
    "cross_play_se", "cross_play_ci_low", "cross_play_ci_high", "gap", "gap_se", "gap_ci_low", "gap_ci_high",
]  # fmt: skip


def crossplay_seed_table(folder: Path, meta: dict[str, Any]) -> pd.DataFrame:
    """Per method: self-play, cross-play between its seeds and the gap (cross-play minus self-play), with
    seed-level intervals (``rpt_cli.stats.crossplay_jackknife``: t over the seeds' self-play, jackknife over seeds
    for cross-play and the gap, ``seeds - 1`` df). Methods with fewer than 3 seeds get the means only."""
    from rpt_cli.stats import crossplay_jackknife

    matrix = pd.read_csv(folder / "crossplay_matrix.csv", index_col=0)
    labels = [str(x) for x in meta.get("labels", matrix.columns)]
    methods: dict[str, str] = {}
    for label, run in zip(labels, meta.get("runs", [None] * len(labels)), strict=True):
        team_file = RunFolder(run).team if run else None
        try:
            methods[label] = str(json.loads(team_file.read_text())["method"]) if team_file else ""
        except (OSError, ValueError, KeyError):
            methods[label] = ""
        methods[label] = methods[label] or label.split("/")[0]
    rows = []
    for method in dict.fromkeys(methods[lab] for lab in labels):
        mine = [lab for lab in labels if methods[lab] == method]
        if len(mine) < 2:
            continue
        m = matrix.loc[mine, mine].to_numpy(float)
        row: dict[str, Any] = {"method": method, "seeds": len(mine)}
        if len(mine) >= 3:
            e = crossplay_jackknife(m)
            row.update(unit="seeds (jackknife)", df=e.df, self_play=e.self_play, self_play_ci_low=e.self_play_ci[0],
                       self_play_ci_high=e.self_play_ci[1], cross_play=e.cross_play, cross_play_se=e.cross_play_se,
                       cross_play_ci_low=e.cross_play_ci[0], cross_play_ci_high=e.cross_play_ci[1], gap=e.gap,
                       gap_se=e.gap_se, gap_ci_low=e.gap_ci[0], gap_ci_high=e.gap_ci[1])  # fmt: skip
        else:
            off = ~np.eye(len(mine), dtype=bool)
            cross, self_play = float(m[off].mean()), float(np.diag(m).mean())
            row.update(unit="none (fewer than 3 seeds)", self_play=self_play, cross_play=cross, gap=cross - self_play)
        rows.append(row)
    return pd.DataFrame(rows, columns=CROSSPLAY_SEED_COLUMNS)


def _crossplay_seed_markdown(table: pd.DataFrame) -> list[str]:
    if table.empty:
        return []

    def ci(lo: Any, hi: Any) -> str:
        return f"[{lo:.2f}, {hi:.2f}]" if pd.notna(lo) else ""

    lines = [
        "### Cross-play between seeds, with seed-level intervals",
        "",
        "Per method, from the matrix above: self-play (the diagonal; t interval over seeds), cross-play between "
        "its seeds (the off-diagonal cells) and the gap, cross-play minus self-play. A seed is a row and a "
        "column, so the cells are not independent: the intervals are a jackknife over seeds (each seed's row and "
        "column left out in turn) with seeds - 1 df, checked by simulation (coverage 0.94-0.99). "
        "`crossplay_seeds.csv` holds the table.",
        "",
        "| method | seeds | self-play [95 % CI] | cross-play [95 % CI] | gap [95 % CI] |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in table.itertuples():
        lines.append(
            f"| {r.method} | {r.seeds} | {r.self_play:.2f} {ci(r.self_play_ci_low, r.self_play_ci_high)} | "
            f"{r.cross_play:.2f} {ci(r.cross_play_ci_low, r.cross_play_ci_high)} | "
            f"{r.gap:.2f} {ci(r.gap_ci_low, r.gap_ci_high)} |"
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


_RESULT_COLS = ["label", "seeds", "episodes", "mean", "std", "se", "ci_low", "ci_high", "ci_unit", "iqm_seeds",
                "iqm_episodes"]  # fmt: skip


def _results_markdown(results: pd.DataFrame) -> str:
    parts = ["# Results", ""]
    for (cond, mode, slot), g in results.groupby(["condition", "mode", "swapped_slot"], sort=False):
        title = f"{cond}, {mode}" + ("" if slot == "any" else f", {slot} swapped")
        parts += [f"## {title}", "", markdown_table(g[_RESULT_COLS]), ""]
    return "\n".join(parts)


def _markdown(
    conditions: Sequence[Condition],
    results: pd.DataFrame,
    comps: pd.DataFrame,
    caveat_runs: str,
    plots: Sequence[str],
    command: str | None,
    gaps: pd.DataFrame | None = None,
) -> str:
    parts = ["# rpt report", ""]
    if command:
        parts += [f"Command: `{command}`", ""]
    parts += [
        f"Runs: {caveat_runs}.",
        "",
        "Caveats: a method's mean is the mean of its seed means; SE and the 95% CI are across seeds when it has "
        "two or more (CI: t interval with seeds - 1 df, ci_unit = seeds), across episodes when it has one "
        "(bootstrap over that run's episodes, ci_unit = episodes: an interval for one trained policy, not for "
        "the method). Scripted baselines are evaluated on the same episode seeds (and in ZSC with the same partner "
        "in the same slots). IQM: interquartile mean.",
        "",
        "Comparisons: each row states its unit and n (the number of seeds, or of episodes), the test's df and its "
        "power as mde, the smallest true difference the test would detect with 80% probability at alpha 0.05 "
        "(two-sided, before Holm; noncentral t with the row's df and its SE from the observed SD). Two methods "
        "with two seeds or more each: Welch's t on seed means (Welch–Satterthwaite df). A method with two seeds "
        "or more against a one-seed reference (a scripted baseline or a one-seed run): per-seed differences on "
        "the common episodes, then a one-sample t over seeds (df seeds - 1). One seed on each side: paired t over "
        "the common episodes (unit episodes, df episodes - 1), which compares two trained policies and says "
        "nothing about the variance between seeds. Holm's correction runs over each condition's rows.",
        "",
    ]
    for cond in conditions:
        seed, episodes, uniform = _common_episodes(cond)
        sel = results[(results["condition"] == cond.name) & (results["mode"] == cond.mode)]
        parts += [f"## {cond.name}, {cond.mode} actions", ""]
        parts += [f"Episode seeds {seed}..{seed + episodes - 1} ({episodes} per run)"
                  + ("" if uniform else "; some runs were evaluated on other episodes (not paired)")
                  + ".", ""]  # fmt: skip
        parts += [markdown_table(sel[sel["swapped_slot"] == "any"][["kind", *_RESULT_COLS]]), ""]
        slots = sel[sel["swapped_slot"] != "any"]
        if not slots.empty:
            parts += ["By swapped slot:", "", markdown_table(slots[["swapped_slot", *_RESULT_COLS]]), ""]
        if not comps.empty:
            c = comps[(comps["condition"] == cond.name) & (comps["mode"] == cond.mode)]
            if not c.empty:
                cols = [k for k in ("a", "b", "seeds_a", "seeds_b", "unit", "test", "n", "df", "diff", "ci_low",
                                    "ci_high", "p", "mde", "d_z", "hedges_g", "p_wilcoxon", "p_mwu", "p_holm",
                                    "verdict") if k in c.columns and c[k].notna().any()]  # fmt: skip
                parts += ["Pairwise comparisons (a - b):", "", markdown_table(c[cols], floatfmt=".3g"), ""]
    if gaps is not None and not gaps.empty:
        parts += ["## ZSC gap: ZSC minus self-play of the same policies", "",
                  "Negative: the partner in one slot costs the team. Paired by seed: for each seed, the mean over "
                  "its common episode seeds of ZSC minus self-play (seed_gaps); with two seeds or more the test is "
                  "the one-sample t over those gaps (unit seeds, df seeds - 1), with one seed the paired t over "
                  "episodes (unit episodes: that one policy, nothing about seed variance). mde as above. Holm over "
                  "each condition's rows.", ""]  # fmt: skip
        for (gcond, gmode), g in gaps.groupby(["condition", "mode"], sort=False):
            cols = [k for k in ("label", "seeds", "unit", "n", "df", "self_play", "zsc", "gap", "gap_ci_low",
                                "gap_ci_high", "seed_gaps", "p", "mde", "p_wilcoxon", "p_holm", "verdict")
                    if k in g.columns and g[k].notna().any()]  # fmt: skip
            parts += [f"### {gcond}, {gmode} actions", "", markdown_table(g[cols], floatfmt=".3g"), ""]
    if plots:
        parts += ["## Plots", ""] + [f"![{p}]({p})" for p in plots] + [""]
    return "\n".join(parts)
