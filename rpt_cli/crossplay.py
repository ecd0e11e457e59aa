"""``rpt crossplay``: the cross-play matrix of a set of runs (methods x seeds).

Cell (guest G, host H) averages, over every slot k, the team made of H's target policies with G's policy in slot
k, on the same episode seeds for every cell. The diagonal (G = H) is each run's self-play. The split table
compares self-play with cross-play between seeds of the same method, with other methods' runs and with the held-out
partner runs (``partners``: they are in the matrix, and get their own column rather than counting as another
method): a method whose seeds only work with themselves has learned an arbitrary convention ("handshake"), not the
task. Every gap is cross-play minus self-play (``*_minus_self``): negative when the seeds do worse together.

Files written into the output folder::

    crossplay_episodes.csv   one row per (host, guest, slot, episode)
    crossplay.csv            one row per (host, guest, slot): episodes, mean, std, se, 95% CI
    crossplay_matrix.csv     guest x host, the mean over slots
    crossplay_split.csv      per method: self-play, cross-play with its other seeds, with other methods' runs, with
                             the partner runs (``partners``), and each minus self-play
    crossplay.md             the matrix and the split as Markdown, with their caveats
    crossplay.png            the matrix as a heatmap
    crossplay.json           inputs, command and versions; ``empty_cells``: why cells of crossplay_split.csv are
                             empty (NaN), e.g. a method with one seed has no cross-play between its seeds

A big matrix can be played in parts, side by side (``rpt sweep`` does, one part per worker): ``--part I/N`` plays
the host teams ``I, I + N, ...`` (1-based) and writes only ``parts/part-I-of-N.csv`` (their episodes) and
``parts/part-I-of-N.json`` (how they were made). A run without ``--part`` then takes every host's episodes from a
part made with the same runs, episodes, seeds, mode, copies and code revision, plays the hosts no part covers, and
writes the files above: the same bytes as playing the whole matrix in one go (``tests/test_evaluate.py``).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from rpt_cli.errors import RptError
from rpt_cli.evaluate import (
    check_partner,
    crossplay_pair,
    load_team,
    refuse_overwrite,
    selfplay,
)
from rpt_cli.evaluate import versions as package_versions
from rpt_cli.progress import Task, task
from rpt_cli.runfolder import write_atomic
from rpt_cli.team import Team

PARTS = "parts"
"""The subfolder of the output folder that holds the parts of a matrix played in parts."""

FILES = (
    "crossplay_episodes.csv",
    "crossplay.csv",
    "crossplay_matrix.csv",
    "crossplay_split.csv",
    "crossplay.md",
    "crossplay.png",
    "crossplay.json",
)


def run_labels(teams: Sequence[Team]) -> list[str]:
    """``method/s<seed>``, or the folder name where two runs would share a label."""
    labels = [f"{t.method}/s{t.run_seed}" for t in teams]
    if len(set(labels)) < len(labels):
        labels = [t.run.name if t.run else t.label for t in teams]
    if len(set(labels)) < len(labels):
        raise RptError("two of the runs share a folder name; pass distinct run folders")
    return labels


def markdown_table(df: pd.DataFrame, floatfmt: str = ".2f", index: bool = False) -> str:
    """A GitHub Markdown table (no extra dependency)."""
    frame = df.reset_index() if index else df
    cols = [str(c) for c in frame.columns]

    def cell(v: Any) -> str:
        if isinstance(v, float | np.floating):
            return "" if np.isnan(v) else format(float(v), floatfmt)
        return str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join(lines)


def run_crossplay(
    runs: Sequence[Path],
    out: Path,
    *,
    episodes: int,
    seed: int = 0,
    deterministic: bool = False,
    force: bool = False,
    num_envs: int = 64,
    command: str | None = None,
    part: tuple[int, int] | None = None,
    partners: Sequence[Path] = (),
    allow_changed_env: bool = False,
) -> str:
    """Play the matrix and write its files; returns a one-paragraph summary. With ``part = (I, N)``, play only
    part I of N (the module's docstring) and write it under ``out/parts``. ``partners``: those of ``runs`` that
    are held-out ZSC partners (the split table's ``partners`` column, not "other methods"). ``allow_changed_env``:
    play runs whose --env factory changed since training."""
    from rpt_cli.plots import plot_matrix
    from rpt_cli.stats import summarize

    if len(runs) < 2:
        raise RptError(f"cross-play needs at least two run folders, got {len(runs)}; list every run of the matrix")
    if len({Path(r).resolve() for r in runs}) < len(runs):
        raise RptError("a run folder is listed twice")
    teams = [load_team(Path(r), allow_changed_env=allow_changed_env) for r in runs]
    for t in teams[1:]:
        check_partner(teams[0], t)
    labels = run_labels(teams)
    resolved = [Path(r).resolve() for r in runs]
    for p in partners:
        if Path(p).resolve() not in resolved:
            raise RptError(f"--partner-run {p} is not one of the cross-play runs; list it among the runs too")
    partner_paths = {Path(p).resolve() for p in partners}
    partner_labels = {lab for lab, r in zip(labels, resolved, strict=True) if r in partner_paths}
    made = _settings(runs, episodes=episodes, seed=seed, deterministic=deterministic, num_envs=num_envs)

    def host_rows(h: int, pairs: Task) -> pd.DataFrame:
        """Every guest (the host itself on the diagonal) in every slot of host ``h``'s team; ``pairs`` counts the
        (host, guest) pairs played on the progress display."""
        host, frames = teams[h], []
        for g, guest in enumerate(teams):
            pairs.describe(f"cross-play: {labels[g]} in {labels[h]}'s team")
            if g == h:
                sp = selfplay(host, episodes, seed, deterministic, num_envs=num_envs)
                df = pd.concat([sp.assign(swapped_slot=slot) for slot in host.slots], ignore_index=True)
                df["partner"] = guest.label
            else:
                df = crossplay_pair(host, guest, episodes, seed, deterministic, num_envs=num_envs)
            df.insert(0, "guest", labels[g])
            df.insert(0, "host", labels[h])
            frames.append(df)
            pairs.advance()
        return pd.concat(frames, ignore_index=True)

    if part is not None:
        index, count = part
        stem = out / PARTS / f"part-{index}-of-{count}"
        # The sidecar, written last, marks a finished part; a table without one is left from an interrupted part.
        refuse_overwrite([stem.with_suffix(".json")], force)
        hosts = list(range(index - 1, len(teams), count))
        with task("cross-play", len(hosts) * len(teams), "pairs") as pairs:
            rows = pd.concat([host_rows(h, pairs) for h in hosts], ignore_index=True) if hosts else pd.DataFrame()
        stem.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(stem.with_suffix(".csv"), rows.to_csv(index=False))
        meta = {**made, "part": [index, count], "hosts": [labels[h] for h in hosts], "command": command}
        write_atomic(stem.with_suffix(".json"), json.dumps(meta, indent=2) + "\n")
        return f"cross-play part {index}/{count}: {len(hosts)} of {len(teams)} host teams -> {stem}.csv"

    refuse_overwrite([out / f for f in FILES], force)
    played, part_files = _played_parts(out, made)
    with task("cross-play", sum(label not in played for label in labels) * len(teams), "pairs") as pairs:
        frames = [played[label] if label in played else host_rows(h, pairs) for h, label in enumerate(labels)]
    episodes_df = pd.concat(frames, ignore_index=True).rename(columns={"swapped_slot": "slot"})
    bounds = teams[0].env.team_return_bounds(teams[0].team_roles)
    cells = []
    for (host_label, guest_label, slot), group in episodes_df.groupby(["host", "guest", "slot"], sort=False):
        s = summarize([group["team_return"].to_numpy()], bounds=bounds)
        cells.append({"host": host_label, "guest": guest_label, "slot": slot, "episodes": s.episodes, "mean": s.mean,
                      "std": s.std, "se": s.se, "ci_low": s.ci_low, "ci_high": s.ci_high})  # fmt: skip
    cells_df = pd.DataFrame(cells)
    matrix = cells_df.groupby(["guest", "host"], sort=False)["mean"].mean().unstack("host")
    matrix = matrix.loc[labels, labels]
    values = matrix.to_numpy(float)
    at = {lab: i for i, lab in enumerate(labels)}

    def cell(guest_label: str, host_label: str) -> float:
        return float(values[at[guest_label], at[host_label]])

    method_of = {lab: t.method for lab, t in zip(labels, teams, strict=True)}

    def mean_of(cells: list[float]) -> float:
        return float(np.mean(cells)) if cells else np.nan

    split_rows = []
    groups = [
        (m, [lab for lab in labels if method_of[lab] == m and lab not in partner_labels], "method")
        for m in dict.fromkeys(method_of[lab] for lab in labels if lab not in partner_labels)
    ]
    if partner_labels:
        groups.append(("partners", [lab for lab in labels if lab in partner_labels], "partners"))
    for method, mine, kind in groups:
        others = [lab for lab in labels if lab not in mine and lab not in partner_labels]
        diag = [cell(lab, lab) for lab in mine]
        same = [cell(a, b) for a in mine for b in mine if a != b]
        # The group's policies as guests in other runs' teams, and other runs' policies in its teams.
        cross = [cell(a, b) for a in mine for b in others] + [cell(b, a) for a in mine for b in others]
        with_partners = [cell(a, b) for a in mine for b in partner_labels if b not in mine]
        with_partners += [cell(b, a) for a in mine for b in partner_labels if b not in mine]
        self_play = float(np.mean(diag))
        split_rows.append({
            "method": method, "kind": kind, "runs": len(mine), "self_play": self_play,
            "cross_play_same_method": mean_of(same), "cross_play_other_methods": mean_of(cross),
            "cross_play_partners": mean_of(with_partners),
            "same_method_minus_self": mean_of(same) - self_play,
            "other_methods_minus_self": mean_of(cross) - self_play,
            "partners_minus_self": mean_of(with_partners) - self_play,
        })  # fmt: skip
    split = pd.DataFrame(split_rows)
    gaps = _missing_notes(split_rows, bool(partner_labels))
    mode = "deterministic" if deterministic else "stochastic"
    caveat = (
        f"{len(teams)} runs, {episodes} episodes per (host, guest, slot) on episode seeds "
        f"{seed}..{seed + episodes - 1}, "
        f"{mode} actions; a cell is the mean over the {len(teams[0].slots)} slots of the guest's policy in "
        "that slot of the host's team; the diagonal is self-play."
    )
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "crossplay_episodes.csv", episodes_df.to_csv(index=False))
    write_atomic(out / "crossplay.csv", cells_df.to_csv(index=False))
    write_atomic(out / "crossplay_matrix.csv", matrix.to_csv())
    write_atomic(out / "crossplay_split.csv", split.to_csv(index=False))
    md = [
        "# Cross-play",
        "",
        caveat,
        "",
        "## Mean team return (rows: guest policy, columns: host team)",
        "",
        markdown_table(matrix.rename_axis("guest \\ host"), index=True),
        "",
        "## Self-play vs cross-play",
        "",
        markdown_table(split),
        "",
        *([f"Empty cells: {'; '.join(gaps)}.", ""] if gaps else []),
    ]
    write_atomic(out / "crossplay.md", "\n".join(md))
    plot_matrix(matrix, out / "crossplay.png", title="Cross-play: mean team return", xlabel="host team",
                ylabel="guest policy (one slot)", note=caveat)  # fmt: skip
    meta = {
        "runs": [str(Path(r).resolve()) for r in runs],
        "parts": [str(p.resolve()) for p in part_files],
        "labels": labels,
        "partners": sorted(partner_labels, key=labels.index),
        "episodes": episodes,
        "seed": seed,
        "deterministic": deterministic,
        "command": command,
        "versions": package_versions(),
    }
    if gaps:
        meta["empty_cells"] = gaps  # why crossplay_split.csv leaves those cells empty (NaN): nothing to average
    write_atomic(out / "crossplay.json", json.dumps(meta, indent=2) + "\n")
    return "\n".join([f"cross-play of {len(teams)} runs -> {out}", *split_lines(split_rows, bool(partner_labels))])


#: Printed for a split cell with nothing to average (NaN in crossplay_split.csv).
NO_ESTIMATE = "—"


def _missing_notes(rows: Sequence[dict[str, Any]], partners: bool) -> list[str]:
    """Why cells of the split table are empty (NaN in crossplay_split.csv), column by column."""
    notes = []
    if any(np.isnan(r["cross_play_same_method"]) for r in rows):
        notes.append("cross_play_same_method of a method with one seed: no between-seed estimate")
    if any(np.isnan(r["cross_play_other_methods"]) for r in rows):
        notes.append("cross_play_other_methods where no other method's runs were played")
    if any(np.isnan(r["cross_play_partners"]) for r in rows):
        notes.append("cross_play_partners of a group without partner runs outside it" if partners
                     else "cross_play_partners: no --partner-run given")  # fmt: skip
    return notes


def split_lines(rows: Sequence[dict[str, Any]], partners: bool) -> list[str]:
    """The split table as the lines ``rpt crossplay`` prints: an empty cell as :data:`NO_ESTIMATE`, with a note
    saying why, never "nan"."""

    def num(v: float) -> str:
        return NO_ESTIMATE if np.isnan(v) else f"{v:.1f}"

    lines = []
    for row in rows:
        same = num(row["cross_play_same_method"])
        if np.isnan(row["cross_play_same_method"]):
            same += " (one seed: no between-seed estimate)"
        other = num(row["cross_play_other_methods"])
        if np.isnan(row["cross_play_other_methods"]):
            other += " (no other method's runs)"
        with_partners = num(row["cross_play_partners"])
        if np.isnan(row["cross_play_partners"]):
            with_partners += " (no partner run outside the group)"
        lines.append(
            f"  {row['method']}: self-play {num(row['self_play'])}, cross-play same method {same}, "
            f"other methods {other}" + (f", partners {with_partners}" if partners else "")
        )
    return lines


def parse_part(text: str) -> tuple[int, int]:
    """``"I/N"`` -> ``(I, N)`` with ``1 <= I <= N``; an RptError otherwise."""
    index, sep, count = text.partition("/")
    try:
        i, n = int(index), int(count)
    except ValueError:
        i = n = 0
    if not sep or not 1 <= i <= n:
        raise RptError(f"--part must be I/N with 1 <= I <= N (part I of N), got {text!r}")
    return i, n


def _settings(runs: Sequence[Path], *, episodes: int, seed: int, deterministic: bool, num_envs: int) -> dict[str, Any]:
    """What decides a matrix's episodes: a part is used only where all of it matches."""
    return {
        "runs": [str(Path(r).resolve()) for r in runs],
        "episodes": episodes,
        "seed": seed,
        "deterministic": deterministic,
        "num_envs": num_envs,
        "versions": package_versions(),
    }


def _played_parts(out: Path, made: dict[str, Any]) -> tuple[dict[str, pd.DataFrame], list[Path]]:
    """(host label -> its episodes, the part files they came from) for every host that a part under
    ``out/parts`` made with the settings ``made`` holds. Parts made otherwise (other runs or episodes, other
    code) are left alone and their hosts played again."""
    played: dict[str, pd.DataFrame] = {}
    files: list[Path] = []
    folder = out / PARTS
    for sidecar in sorted(folder.glob("part-*-of-*.json")) if folder.is_dir() else []:
        try:
            meta = json.loads(sidecar.read_text())
        except (OSError, ValueError):
            continue
        table = sidecar.with_suffix(".csv")
        if not isinstance(meta, dict) or {k: meta.get(k) for k in made} != made or not table.is_file():
            continue
        hosts = [h for h in meta.get("hosts", []) if h not in played]
        if not hosts:
            continue
        # pandas writes floats by repr and reads them back to the same bits; labels stay strings ("NA" is one).
        try:
            rows = pd.read_csv(table, keep_default_na=False, na_values=[""])
        except (OSError, ValueError):
            continue
        if "host" not in rows.columns or not set(hosts) <= set(rows["host"]):
            continue
        for host in hosts:
            played[host] = rows[rows["host"] == host].reset_index(drop=True)
        files.append(table)
    return played, files
