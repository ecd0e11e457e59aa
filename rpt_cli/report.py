"""``rpt report``: result tables, pairwise tests and plots from evaluated runs.

Inputs are run folders. From each it reads the final evaluations in ``eval/`` (written by ``rpt eval`` and
``rpt zsc``), the training episodes (``episodes.csv``) and the periodic evaluations (``eval_during_training.csv``).

Unit of replication. Runs of one method with different seeds are its replicates: with two seeds or more, a
method's mean is the mean of its seed means, its standard error and bootstrap CI are across seeds (the CI by a
two-level bootstrap, seeds then episodes), and methods are compared with Welch's t and Mann-Whitney U on seed
means. With one seed per method the only test possible is the paired one over common episodes: it says whether
those two trained policies differ, not whether the methods do, and the tables say so.

Pairing. Every evaluation with the same seed plays the same episodes (and in ZSC swaps the same slot), so two
methods' scores can be differenced episode by episode; the paired t-test, the Wilcoxon signed-rank test and a
bootstrap CI of the mean difference use those differences. Holm's correction is applied over the comparisons of
each condition.

Files written into the output folder::

    results.csv / results.md     per condition, mode, (swapped slot) and method or baseline: seeds, episodes,
                                 mean, std, SE, 95% CI, IQM across seeds and across episodes, median
    comparisons.csv              every pair: difference, CIs, paired and unpaired tests, effect sizes, verdict
    zsc_gap.csv                  per ZSC condition and method: ZSC minus self-play on the same episodes, tests
    report.md                    the tables with their caveats and the plots
    training_curves.png          team return vs target-policy agent steps (moving average), seeds as a band
    eval_over_training.png       periodic evaluations (self-play, ZSC) vs target-policy agent steps
    bars_<mode>.png              self-play and ZSC means with 95% CIs (Tables 1-2), baselines hatched
    bars_zsc_slots_<mode>.png    ZSC per swapped slot
    crossplay*.csv, .png         with ``crossplay=DIR`` (``rpt report --crossplay DIR``): the cross-play tables
                                 and heatmap of ``rpt crossplay``, copied, and their section in report.md
    report.json                  inputs, command, versions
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
    EVAL_DIR,
    TeamPolicies,
    load_team,
    read_eval,
    refuse_overwrite,
    run_scenario,
    scripted_team,
    selfplay,
    write_atomic,
    zsc,
)
from rpt_cli.evaluate import versions as package_versions

BASELINES = ("random", "brake-circle", "greedy")
METHOD_ORDER = ("ippo", "shared-ppo", "rpt", "ddqn", "a2c", "dqn")
ALPHA = 0.05
REPORT_FILES = ("results.csv", "results.md", "comparisons.csv", "zsc_gap.csv", "report.md", "report.json")
CROSSPLAY_COPIED = ("crossplay.csv", "crossplay_matrix.csv", "crossplay_split.csv", "crossplay.png")


@dataclass
class RunInfo:
    path: Path
    method: str
    seed: int
    scenario: Any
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
        if not (run / "team.json").is_file():
            raise RptError(f"{run} is not a run folder (no team.json); make one with: rpt train --out {run}")
        scenario, _, train = run_scenario(run)
        team = json.loads((run / "team.json").read_text())
        summary_file = run / "summary.json"
        summary = json.loads(summary_file.read_text()) if summary_file.is_file() else {}
        info = RunInfo(run, str(team["method"]), int(train.get("seed", 0)), scenario, train, summary)
        folder = run / EVAL_DIR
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
        if info.scenario != first.scenario:
            raise RptError(
                f"{info.path} was trained on {info.scenario.name} and {first.path} on {first.scenario.name} "
                "(or with other overrides); report runs of one scenario together"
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


def _baseline_frames(cond: Condition, scenario: Any) -> dict[str, pd.DataFrame]:
    """The scripted teams on the condition's episodes (in ZSC with the same partner, in the same slots)."""
    seed, episodes, _ = _common_episodes(cond)
    out: dict[str, pd.DataFrame] = {}
    partner: TeamPolicies | None = None
    if cond.kind == "zsc":
        meta = next(m for _, _, m in cond.runs if int(m["seed"]) == seed and int(m["episodes"]) == episodes)
        if meta.get("partner_run"):
            partner_path = Path(meta["partner_run"])
            if not partner_path.is_dir():
                return out
            partner = load_team(partner_path)
        else:
            partner = scripted_team(str(meta["partner"]).split(":", 1)[1], scenario)
        pdet = bool(meta.get("partner_deterministic", True))
    for name in BASELINES:
        team = scripted_team(name, scenario)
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
    from rpt_cli.stats import holm, paired_comparison, seed_comparison, summarize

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
        # Pairwise comparisons over all episodes of the condition.
        cond_comps: list[dict[str, Any]] = []
        for a, b in itertools.combinations(labels, 2):
            if kinds[a] == "baseline" and kinds[b] == "baseline":
                continue
            ra, rb = by_label[a], by_label[b]
            row: dict[str, Any] = {"condition": cond.name, "mode": cond.mode, "a": a, "b": b,
                                   "seeds_a": len(ra), "seeds_b": len(rb)}  # fmt: skip
            ea, eb = _episode_means(ra), _episode_means(rb)
            if ea is not None and eb is not None and ea.index.equals(eb.index):
                p = paired_comparison(ea.to_numpy(), eb.to_numpy())
                row.update({
                    "episodes_paired": p.n, "mean_a": p.mean_a, "mean_b": p.mean_b, "diff": p.mean_diff,
                    "paired_ci_low": p.ci_low, "paired_ci_high": p.ci_high, "paired_t": p.t, "p_paired_t": p.p_t,
                    "p_wilcoxon": p.p_wilcoxon, "d_z": p.d_z,
                })  # fmt: skip
            if len(ra) >= 2 and len(rb) >= 2:
                u = seed_comparison([d["team_return"].mean() for _, d in ra], [d["team_return"].mean() for _, d in rb])
                row.update({
                    "mean_a": u.mean_a, "mean_b": u.mean_b, "diff": u.diff, "seeds_ci_low": u.ci_low,
                    "seeds_ci_high": u.ci_high, "welch_t": u.welch_t, "p_welch": u.p_welch, "mwu_u": u.mwu_u,
                    "p_mwu": u.p_mwu, "hedges_g": u.hedges_g,
                })  # fmt: skip
                row["unit"] = "seeds (Welch)"
                row["p"] = u.p_welch
            elif "p_paired_t" in row:
                row["unit"] = "episodes (paired t)"
                row["p"] = row["p_paired_t"]
            else:
                row["unit"] = "none (different episodes and < 2 seeds)"
                row["p"] = np.nan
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
    return pd.DataFrame(rows), pd.DataFrame(comps)


def zsc_gaps(conditions: Sequence[Condition], baselines: dict[int, dict[str, pd.DataFrame]]) -> pd.DataFrame:
    """Per ZSC condition and method (or baseline): ZSC minus self-play of the same policies on the same episodes.

    The gap is what swapping the partner into one slot costs a team (negative) or gives it. Episode j of both
    evaluations starts from the same environment seed, so the gap is paired episode by episode: the paired t and
    Wilcoxon tests and the bootstrap CI are over episodes (per episode, the mean over seeds). With two seeds or
    more, the paired t over seed means (one gap per seed) is the test, as seeds are the unit of replication. Holm's
    correction runs over the rows of each ZSC condition.
    """
    from rpt_cli.stats import holm, paired_comparison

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
            pairs = [(s_by_seed[k], z_by_seed[k]) for k in seeds]
            if not pairs:
                continue
            es = _episode_means([(k, s) for k, (s, _) in zip(seeds, pairs, strict=True)])
            ez = _episode_means([(k, z) for k, (_, z) in zip(seeds, pairs, strict=True)])
            row: dict[str, Any] = {"condition": zc.name, "mode": zc.mode, "label": label, "kind": kinds[label],
                                   "seeds": len(seeds)}  # fmt: skip
            seed_gaps = [float(z["team_return"].mean() - s["team_return"].mean()) for s, z in pairs]
            row.update({"self_play": float(np.mean([s["team_return"].mean() for s, _ in pairs])),
                        "zsc": float(np.mean([z["team_return"].mean() for _, z in pairs])),
                        "gap": float(np.mean(seed_gaps)),
                        "seed_gaps": " ".join(f"{g:.2f}" for g in seed_gaps)})  # fmt: skip
            if es is not None and ez is not None and es.index.equals(ez.index) and len(es) >= 2:
                pc = paired_comparison(ez.to_numpy(), es.to_numpy())
                row.update({"episodes_paired": pc.n, "gap_ci_low": pc.ci_low, "gap_ci_high": pc.ci_high,
                            "p_paired_t": pc.p_t, "p_wilcoxon": pc.p_wilcoxon, "d_z": pc.d_z})  # fmt: skip
            if len(pairs) >= 2:
                ps = paired_comparison([z["team_return"].mean() for _, z in pairs],
                                       [s["team_return"].mean() for s, _ in pairs])  # fmt: skip
                row.update({"p_seeds": ps.p_t, "unit": "seeds (paired t over seed means)", "p": ps.p_t})
            elif "p_paired_t" in row:
                row.update({"unit": "episodes (paired t)", "p": row["p_paired_t"]})
            else:
                row.update({"unit": "none (different episodes)", "p": np.nan})
            group.append(row)
        for r, p_adj in zip(group, holm([r["p"] for r in group]) if group else [], strict=True):
            r["p_holm"] = p_adj
            if not np.isfinite(p_adj):
                r["verdict"] = "not testable"
            elif p_adj >= ALPHA:
                r["verdict"] = "no significant gap"
            else:
                r["verdict"] = f"ZSC {'lower' if r['gap'] < 0 else 'higher'} (p_holm={p_adj:.3g})"
        rows += group
    return pd.DataFrame(rows)


def _episode_means(runs: list[tuple[int, pd.DataFrame]]) -> pd.Series | None:
    """Per episode seed, the mean over seeds (None when the seeds were evaluated on different episodes)."""
    frames = [d.set_index("episode_seed")["team_return"] for _, d in runs]
    if any(not f.index.equals(frames[0].index) for f in frames[1:]):
        return None
    return pd.concat(frames, axis=1).mean(axis=1)


def _verdict(r: dict[str, Any]) -> str:
    p = r.get("p_holm")
    if p is None or not np.isfinite(p):
        return "not testable"
    if p >= ALPHA:
        return "no significant difference"
    better = r["a"] if r["diff"] > 0 else r["b"]
    return f"{better} higher (p_holm={p:.3g})"


def training_curves(infos: Sequence[RunInfo]) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """method -> per seed (x = target-policy agent steps per slot, y = team return) from episodes.csv."""
    curves: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for info in sorted(infos, key=lambda i: (_method_key(i.label), i.seed)):
        path = info.path / "episodes.csv"
        team = json.loads((info.path / "team.json").read_text())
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


def eval_points(infos: Sequence[RunInfo]) -> pd.DataFrame:
    """Evaluation-over-training points: eval_during_training.csv, or the run's checkpoint evaluations
    (eval/over_training_*.csv) for the conditions the periodic evaluation did not cover."""
    frames = []
    names = {"selfplay": "self-play"}
    for info in infos:
        sources = [info.path / "eval_during_training.csv", *info.curves]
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
                                        "x": df["target_agent_steps"], "mean": df["mean"],
                                        "se": df["se"]}))  # fmt: skip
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
    from rpt_cli.plots import label_colors, plot_bars, plot_eval_over_training, plot_training_curves

    xp_meta, xp_md = read_crossplay(crossplay) if crossplay is not None else (None, None)
    infos = load_runs(runs)
    conditions = collect_conditions(infos)
    if not conditions:
        raise RptError(
            f"none of the {len(infos)} runs has evaluations in eval/; run rpt eval RUN and rpt zsc RUN first"
        )
    modes = sorted({c.mode for c in conditions})
    planned = [out / f for f in REPORT_FILES] + [out / f"bars_{m}.png" for m in modes]
    if crossplay is not None:
        planned += [out / f for f in CROSSPLAY_COPIED]
    refuse_overwrite(planned, force)
    scenario = infos[0].scenario
    base = {i: _baseline_frames(c, scenario) for i, c in enumerate(conditions)} if baselines else {}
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
        md += "\n" + _crossplay_markdown(xp_meta, xp_md, {str(i.path.resolve()) for i in infos})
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


_RESULT_COLS = ["label", "seeds", "episodes", "mean", "std", "se", "ci_low", "ci_high", "iqm_seeds", "iqm_episodes"]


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
        "two or more (CI: two-level bootstrap, seeds then episodes), across episodes when it has one. With one "
        "seed per method, the paired test over common episodes compares two trained policies, not two methods. "
        "Scripted baselines are evaluated on the same episode seeds (and in ZSC with the same partner in the same "
        "slots). IQM: interquartile mean.",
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
                cols = [k for k in ("a", "b", "seeds_a", "seeds_b", "diff", "paired_ci_low", "paired_ci_high",
                                    "p_paired_t", "p_wilcoxon", "d_z", "p_welch", "p_mwu", "hedges_g", "unit",
                                    "p_holm", "verdict") if k in c.columns]  # fmt: skip
                parts += ["Pairwise comparisons (a - b):", "", markdown_table(c[cols], floatfmt=".3g"), ""]
    if gaps is not None and not gaps.empty:
        parts += ["## ZSC gap: ZSC minus self-play of the same policies", "",
                  "Negative: the partner in one slot costs the team. Paired over the same episode seeds; with two "
                  "seeds or more the test is the paired t over seed means (seed_gaps). Holm over each condition's "
                  "rows.", ""]  # fmt: skip
        for (gcond, gmode), g in gaps.groupby(["condition", "mode"], sort=False):
            cols = [k for k in ("label", "seeds", "self_play", "zsc", "gap", "gap_ci_low", "gap_ci_high",
                                "seed_gaps", "p_paired_t", "p_wilcoxon", "p_seeds", "unit", "p_holm", "verdict")
                    if k in g.columns]  # fmt: skip
            parts += [f"### {gcond}, {gmode} actions", "", markdown_table(g[cols], floatfmt=".3g"), ""]
    if plots:
        parts += ["## Plots", ""] + [f"![{p}]({p})" for p in plots] + [""]
    return "\n".join(parts)
