"""PNG figures for ``rpt report``: training curves, evaluation over training, grouped bars and matrices.

Matplotlib is used through its object API only (``Figure`` with an Agg canvas, ``fig.savefig``): no pyplot state,
no global rcParams changes, no GUI backend. Every function creates the output folder, writes the PNG atomically
(a temporary file in the same folder, then ``os.replace``) and returns the path.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import os
import textwrap
import uuid
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import Normalize, to_hex, to_rgb
from matplotlib.figure import Figure
from matplotlib.layout_engine import ConstrainedLayoutEngine
from matplotlib.patches import Rectangle
from matplotlib.ticker import EngFormatter, MaxNLocator
from numpy.typing import ArrayLike

__all__ = [
    "label_colors",
    "moving_average",
    "plot_bars",
    "plot_eval_over_training",
    "plot_matrix",
    "plot_training_curves",
]

DPI = 150
FIGSIZE = (7.0, 4.2)
GRID_ALPHA = 0.3
BAND_ALPHA = 0.2
NOTE_FONTSIZE = 7.5
LEGEND_FONTSIZE = 8.5
# Baselines are grey and dashed; several baselines differ by dash pattern and shade.
_BASELINE_DASHES: tuple[tuple[int, tuple[float, ...]], ...] = (
    (0, (5.0, 2.5)),
    (0, (2.0, 2.0)),
    (0, (7.0, 2.0, 1.5, 2.0)),
    (0, (1.0, 1.5)),
)
_BASELINE_GREYS = ("0.2", "0.45", "0.3", "0.55")


def moving_average(y: ArrayLike, window: int) -> np.ndarray:
    """Trailing mean over the last ``window`` values; the first values average what exists. Same length as ``y``."""
    if isinstance(window, bool) or not isinstance(window, int | np.integer) or window < 1:
        raise ValueError(f"window must be an integer >= 1, got {window!r}")
    arr = np.asarray(y, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"y must be one-dimensional, got shape {arr.shape}")
    n = arr.size
    if n == 0:
        return arr.copy()
    w = min(int(window), n)
    # Direct convolution: a NaN only spoils the windows that contain it.
    sums = np.convolve(arr, np.ones(w))[:n]
    counts = np.minimum(np.arange(1, n + 1), w)
    return sums / counts


#: The colour of each method and scripted policy rpt knows (tab10's), the same in every figure of every report.
METHOD_COLORS: dict[str, str] = {
    "ippo": "#1f77b4",
    "shared-ppo": "#ff7f0e",
    "rpt": "#2ca02c",
    "ddqn": "#d62728",
    "a2c": "#9467bd",
    "dqn": "#8c564b",
    "scripted:random": "#7f7f7f",
    "scripted:brake-circle": "#bcbd22",
    "scripted:greedy": "#17becf",
}
#: Where any other label's colour comes from: tab10's colour no method has, then tab20b's, none of them a method's.
FALLBACK_COLORS: tuple[str, ...] = ("#e377c2", *(to_hex(colormaps["tab20b"](i)) for i in range(20)))


def label_colors(labels: Iterable[str]) -> dict[str, str]:
    """Label -> hex colour, the same for a label whatever else a report holds: a known method's or scripted
    policy's from :data:`METHOD_COLORS`; any other label's from :data:`FALLBACK_COLORS` at a place its name's hash
    picks (sha256, so it holds across processes). Two other labels of one figure that hash to one colour would be
    told apart by nothing, so the one sorted later takes the next free colour."""
    mapping: dict[str, str] = {}
    taken: set[str] = set()
    for label in sorted({str(label) for label in labels}):
        if label in METHOD_COLORS:
            mapping[label] = METHOD_COLORS[label]
            continue
        start = int.from_bytes(hashlib.sha256(label.encode()).digest()[:8], "big") % len(FALLBACK_COLORS)
        ring = [FALLBACK_COLORS[(start + k) % len(FALLBACK_COLORS)] for k in range(len(FALLBACK_COLORS))]
        color = next((c for c in ring if c not in taken), ring[0])
        mapping[label] = color
        taken.add(color)
    return mapping


# --------------------------------------------------------------------------------------------------------------------
# shared helpers


def _colors_for(labels: Iterable[str], colors: Mapping[str, str] | None) -> dict[str, str]:
    """The mapping for this figure's labels; an explicit ``colors`` mapping (e.g. one per report) wins."""
    mapping = label_colors(labels)
    if colors:
        mapping.update({k: v for k, v in colors.items() if k in mapping})
    return mapping


def _seeds_text(n: int) -> str:
    return f"{n} seed" if n == 1 else f"{n} seeds"


def _fmt_value(v: float) -> str:
    """Compact number for labels: 3 significant digits, no exponent for ordinary returns."""
    a = abs(v)
    if a >= 1000:
        return f"{v:,.0f}"
    if a >= 100:
        return f"{v:.0f}"
    if a >= 10:
        return f"{v:.1f}"
    return f"{v:.2f}"


def _note_lines(note: str | None, width_in: float) -> list[str]:
    if not note:
        return []
    chars = max(40, int(width_in * 72 / (NOTE_FONTSIZE * 0.56)))
    lines: list[str] = []
    for para in note.splitlines():
        lines.extend(textwrap.wrap(para, chars) or [""])
    return lines


def _new_figure(
    note: str | None, figsize: tuple[float, float] = FIGSIZE, *, compress: bool = False
) -> tuple[Figure, list[str]]:
    """A constrained-layout figure on an Agg canvas, with room reserved at the bottom for the note."""
    lines = _note_lines(note, figsize[0])
    bottom = 0.0
    if lines:
        bottom = (len(lines) * NOTE_FONTSIZE * 1.3 + 6.0) / (figsize[1] * 72)
    fig = Figure(
        figsize=figsize,
        dpi=DPI,
        layout=ConstrainedLayoutEngine(rect=(0.0, bottom, 1.0, 1.0 - bottom), compress=compress),
    )
    FigureCanvasAgg(fig)
    return fig, lines


def _draw_note(fig: Figure, lines: list[str]) -> None:
    if lines:
        fig.text(
            0.01, 0.01, "\n".join(lines), ha="left", va="bottom", fontsize=NOTE_FONTSIZE, color="0.4", linespacing=1.3
        )


def _style_axes(ax: Axes, *, grid_axis: Literal["both", "x", "y"] = "both") -> None:
    ax.grid(True, axis=grid_axis, alpha=GRID_ALPHA)
    ax.set_axisbelow(True)
    ax.spines[["top", "right"]].set_visible(False)


def _eng_xaxis(ax: Axes, nbins: int = 6) -> None:
    ax.xaxis.set_major_locator(MaxNLocator(nbins=nbins, steps=[1, 2, 2.5, 5, 10]))
    ax.xaxis.set_major_formatter(EngFormatter(sep=""))


def _draw_baselines(ax: Axes, baselines: Mapping[str, float] | None, *, with_labels: bool = True) -> None:
    """Dashed grey horizontal lines, labelled "name = value" for the legend."""
    for i, (name, value) in enumerate((baselines or {}).items()):
        v = float(value)
        if not np.isfinite(v):
            continue
        ax.axhline(
            v,
            color=_BASELINE_GREYS[i % len(_BASELINE_GREYS)],
            linestyle=_BASELINE_DASHES[i % len(_BASELINE_DASHES)],
            linewidth=1.2,
            label=f"{name} = {_fmt_value(v)}" if with_labels else None,
            zorder=1.5,
        )


def _legend(ax: Axes, **kwargs: Any) -> None:
    """A legend only when something carries a label (no "No artists with labels" warning)."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles, labels, fontsize=LEGEND_FONTSIZE, framealpha=0.9, **kwargs)


def _save(fig: Figure, out: Path) -> Path:
    """Write ``fig`` to ``out`` as a PNG atomically (temporary name in the same folder, then ``os.replace``)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "xb") as fh:
            fig.savefig(fh, format="png", dpi=DPI)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, out)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    return out


# --------------------------------------------------------------------------------------------------------------------
# training curves


def _seed_arrays(x: ArrayLike, y: ArrayLike, label: str) -> tuple[np.ndarray, np.ndarray]:
    xs = np.asarray(x, dtype=float).ravel()
    ys = np.asarray(y, dtype=float).ravel()
    if xs.shape != ys.shape:
        raise ValueError(f"curve '{label}': x has {xs.size} values but y has {ys.size}")
    if xs.size > 1 and np.any(np.diff(xs) < 0):
        raise ValueError(f"curve '{label}': x must be non-decreasing (episodes in order)")
    return xs, ys


def plot_training_curves(
    curves: Mapping[str, Sequence[tuple[ArrayLike, ArrayLike]]],
    out: Path,
    *,
    window: int = 100,
    xlabel: str = "target-policy agent steps",
    ylabel: str = "team return (episode)",
    title: str = "Training",
    baselines: Mapping[str, float] | None = None,
    note: str | None = None,
    colors: Mapping[str, str] | None = None,
) -> Path:
    """Smoothed learning curves: one line per label (mean ± 1 SE across seeds when there are several)."""
    data: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for label, seeds in curves.items():
        arrays = [_seed_arrays(x, y, label) for x, y in seeds]
        arrays = [(xs, moving_average(ys, window)) for xs, ys in arrays if xs.size]
        if arrays:
            data[label] = arrays
    if not data:
        raise ValueError("plot_training_curves: no curve has any episode")
    palette = _colors_for(data, colors)
    fig, lines = _new_figure(note)
    ax = fig.add_subplot()
    for label, seeds in data.items():
        color = palette[label]
        legend = f"{label} ({_seeds_text(len(seeds))})"
        lo = max(xs[0] for xs, _ in seeds)
        hi = min(xs[-1] for xs, _ in seeds)
        if len(seeds) == 1:
            xs, ys = seeds[0]
            ax.plot(xs, ys, color=color, linewidth=1.6, label=legend)
        elif hi > lo:
            grid = np.linspace(lo, hi, 200)
            stack = np.vstack([np.interp(grid, xs, ys) for xs, ys in seeds])
            mean = stack.mean(axis=0)
            se = stack.std(axis=0, ddof=1) / np.sqrt(stack.shape[0])
            ax.plot(grid, mean, color=color, linewidth=1.6, label=legend)
            ax.fill_between(grid, mean - se, mean + se, color=color, alpha=BAND_ALPHA, linewidth=0)
        else:  # the seeds' x ranges do not overlap: no common grid, draw each seed thinly
            for k, (xs, ys) in enumerate(seeds):
                ax.plot(xs, ys, color=color, linewidth=1.0, alpha=0.8, label=legend if k == 0 else None)
    _draw_baselines(ax, baselines)
    _style_axes(ax)
    _eng_xaxis(ax)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    _legend(ax, loc="best")
    _draw_note(fig, lines)
    return _save(fig, out)


# --------------------------------------------------------------------------------------------------------------------
# evaluation during training


def _require_columns(df: pd.DataFrame, needed: Iterable[str], what: str) -> None:
    missing = [c for c in needed if c not in df.columns]
    if missing:
        raise ValueError(f"{what}: missing column(s) {', '.join(missing)}")


def curve_points(rows: pd.DataFrame) -> pd.DataFrame:
    """One label's evaluation points, one row per evaluation step (``step`` when given, else ``x``): the seeds'
    mean ``m``, their std ``s`` and count ``k``, the mean x ``xm`` and (with ``se``) the mean episode SE
    ``se_col``; sorted by ``xm``."""
    key = "step" if "step" in rows.columns else "x"
    g = rows.groupby(key).agg(m=("mean", "mean"), s=("mean", "std"), k=("mean", "count"), xm=("x", "mean"))
    if "se" in rows.columns:
        g["se_col"] = rows.groupby(key)["se"].mean()
    return g.sort_values("xm")


def plot_eval_over_training(
    points: pd.DataFrame,
    out: Path,
    *,
    title: str = "Evaluation during training",
    baselines: Mapping[str, float] | None = None,
    note: str | None = None,
    xlabel: str = "target-policy agent steps",
    ylabel: str = "mean team return",
    colors: Mapping[str, str] | None = None,
) -> Path:
    """One subplot per condition (shared y), one line per label: mean across seeds at each x, ± 1 SE band. With a
    ``step`` column (the env steps of the evaluation point, common to every seed), a point averages the seeds'
    evaluations at that step and sits at their mean x: RPT's target policy reaches a checkpoint with a different
    number of own steps in each seed, so grouping by x alone would draw one seed per point."""
    _require_columns(points, ("label", "seed", "condition", "x", "mean"), "plot_eval_over_training")
    df = points.dropna(subset=["x", "mean"])
    if df.empty:
        raise ValueError("plot_eval_over_training: no evaluation points")
    has_se = "se" in df.columns
    conditions = list(pd.unique(df["condition"]))
    labels = [str(v) for v in pd.unique(df["label"])]
    palette = _colors_for(labels, colors)
    n_seeds = df.groupby("label")["seed"].nunique()
    n = len(conditions)
    width = FIGSIZE[0] if n <= 2 else min(3.0 * n, 16.0)
    fig, lines = _new_figure(note, (width, FIGSIZE[1]))
    axes = fig.subplots(1, n, sharey=True, squeeze=False)[0]
    handles: dict[str, Any] = {}
    for j, (ax, cond) in enumerate(zip(axes, conditions, strict=True)):
        sub = df[df["condition"] == cond]
        for label in labels:
            rows = sub[sub["label"] == label]
            if rows.empty:
                continue
            g = curve_points(rows)
            xs = g["xm"].to_numpy(dtype=float)
            m = g["m"].to_numpy(dtype=float)
            k = g["k"].to_numpy(dtype=float)
            band = np.where(k > 1, g["s"].to_numpy(dtype=float) / np.sqrt(k), np.nan)
            if has_se:
                band = np.where(k > 1, band, g["se_col"].to_numpy(dtype=float))
            color = palette[label]
            name = f"{label} ({_seeds_text(int(n_seeds[label]))})"
            (line,) = ax.plot(xs, m, color=color, linewidth=1.5, marker="o", markersize=3.5, label=name)
            handles.setdefault(name, line)
            ok = np.isfinite(band)
            if ok.any():
                b = np.where(ok, band, 0.0)
                ax.fill_between(xs, m - b, m + b, where=ok, color=color, alpha=BAND_ALPHA, linewidth=0)
        _draw_baselines(ax, baselines, with_labels=j == 0)
        _style_axes(ax)
        _eng_xaxis(ax, nbins=6 if n <= 2 else 4)
        ax.set_title(str(cond), fontsize=10)
        ax.set_xlabel(xlabel)
        if j == 0:
            ax.set_ylabel(ylabel)
            for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                if lab not in handles and not lab.startswith("_"):
                    handles[lab] = h
    fig.suptitle(title)
    if handles:
        if n == 1:
            axes[0].legend(list(handles.values()), list(handles), fontsize=LEGEND_FONTSIZE, framealpha=0.9, loc="best")
        else:
            fig.legend(
                list(handles.values()),
                list(handles),
                loc="outside right upper",
                fontsize=LEGEND_FONTSIZE,
                frameon=False,
            )
    _draw_note(fig, lines)
    return _save(fig, out)


# --------------------------------------------------------------------------------------------------------------------
# grouped bars


def _greyed(color: str, amount: float = 0.55) -> tuple[float, float, float]:
    r, g, b = to_rgb(color)
    grey = 0.78
    return (r + (grey - r) * amount, g + (grey - g) * amount, b + (grey - b) * amount)


#: The longest line of an upright tick label that is not wrapped further while it fits (characters).
UPRIGHT_LINE = 24


def _ticks_overlap(fig: Figure, ax: Axes) -> bool:
    """Whether two neighbouring x tick labels of ``ax`` overlap, measured on the laid-out figure."""
    fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    boxes = [t.get_window_extent(renderer) for t in ax.get_xticklabels() if t.get_text()]
    boxes.sort(key=lambda b: b.x0)
    return any(a.x1 + 1.0 > b.x0 for a, b in itertools.pairwise(boxes))


def _condition_ticks(fig: Figure, ax: Axes, conditions: list[str]) -> None:
    """Tick labels for the bar groups that do not overlap, tried in turn on the laid-out figure: each condition
    wrapped to its group's width (the usual few conditions); wrapped at every word; upright, in as few lines of at
    most ``UPRIGHT_LINE`` characters as it takes, then in more and smaller. (Lines tilted by 35 degrees were the
    old fallback: long ones ran into each other.)"""
    ax.set_xticks(range(len(conditions)))
    group_pt = (FIGSIZE[0] - 2.2) * 72 / (len(conditions) + 0.1)
    per_line = max(8, int(group_pt / (9 * 0.6)))
    longest = max(len(c) for c in conditions)
    word = max(len(w) for c in conditions for w in c.split() or [c])
    tries: list[tuple[int, float, int]] = [(per_line, 9.0, 0), (word, 8.0, 0)]
    # Upright: the fewest lines of at most UPRIGHT_LINE characters (a long line squeezes the bars), then more.
    fewest = min(3, -(-longest // UPRIGHT_LINE))
    for lines, size in [(n, 8.0) for n in range(fewest, 4)] + [(3, 7.0), (3, 6.0)]:
        tries.append((max(word, -(-longest // lines)), size, 90))
    for width, size, rotation in tries:
        labels = [textwrap.fill(c, width, break_long_words=False) for c in conditions]
        if rotation:
            ax.set_xticklabels(labels, fontsize=size, rotation=rotation, ha="center", va="top", multialignment="right")
        else:
            ax.set_xticklabels(labels, fontsize=size)
        if not _ticks_overlap(fig, ax):
            return


def plot_bars(
    table: pd.DataFrame,
    out: Path,
    *,
    title: str,
    ylabel: str = "mean team return",
    note: str | None = None,
    colors: Mapping[str, str] | None = None,
) -> Path:
    """Grouped bars (x groups = condition, one bar per label) with asymmetric CI error bars and the mean written on
    each bar; rows with ``kind == "baseline"`` are hatched and greyed. An optional ``n_seeds`` column shows in the
    legend."""
    _require_columns(table, ("label", "condition", "mean", "ci_low", "ci_high"), "plot_bars")
    df = table.dropna(subset=["mean"]).copy()
    if df.empty:
        raise ValueError("plot_bars: no rows with a mean")
    df["label"] = df["label"].astype(str)
    if df.duplicated(["label", "condition"]).any():
        raise ValueError("plot_bars: several rows for the same (label, condition)")
    kinds = df["kind"].fillna("method").astype(str) if "kind" in df.columns else pd.Series("method", index=df.index)
    df["_baseline"] = kinds.str.lower().eq("baseline")
    conditions = list(pd.unique(df["condition"]))
    all_labels = [str(v) for v in pd.unique(df["label"])]
    is_baseline = df.groupby("label")["_baseline"].any()
    labels = [lab for lab in all_labels if not is_baseline[lab]] + [lab for lab in all_labels if is_baseline[lab]]
    palette = _colors_for(labels, colors)

    fig, lines = _new_figure(note)
    ax = fig.add_subplot()
    n_lab = len(labels)
    group = 0.8
    width = group / n_lab
    n_bars = len(df)
    value_size = 7.0 if n_bars <= 24 else 6.0
    # Axes width is roughly the figure less the legend column; rotate the values when they are wider than a bar.
    bar_pt = (FIGSIZE[0] - 2.2) * 72 * width * 0.92 / (len(conditions) + 0.1)
    widest = max(len(_fmt_value(float(v))) for v in df["mean"])
    rotate = widest * value_size * 0.6 > bar_pt
    tops: list[float] = [0.0]
    for i, label in enumerate(labels):
        rows = df[df["label"] == label].set_index("condition")
        pos = [c for c in range(len(conditions)) if conditions[c] in rows.index]
        r = rows.loc[[conditions[c] for c in pos]]
        xs = np.asarray(pos, dtype=float) - group / 2 + width * (i + 0.5)
        mean = r["mean"].to_numpy(dtype=float)
        low = r["ci_low"].to_numpy(dtype=float)
        high = r["ci_high"].to_numpy(dtype=float)
        low = np.where(np.isfinite(low), low, mean)
        high = np.where(np.isfinite(high), high, mean)
        yerr = np.vstack([np.clip(mean - low, 0, None), np.clip(high - mean, 0, None)])
        base = bool(is_baseline[label])
        color = palette[label]
        legend = label
        if "n_seeds" in r.columns and r["n_seeds"].notna().any():
            legend = f"{label} ({_seeds_text(int(r['n_seeds'].max()))})"
        if base:
            legend += " [baseline]"
        ax.bar(
            xs,
            mean,
            width * 0.92,
            color=_greyed(color) if base else color,
            edgecolor="0.35" if base else color,
            hatch="///" if base else None,
            linewidth=0.6 if base else 0.0,
            label=legend,
            zorder=2,
        )
        ax.errorbar(xs, mean, yerr=yerr, fmt="none", ecolor="0.15", elinewidth=0.9, capsize=2.5, zorder=3)
        for x, m, lo, hi in zip(xs, mean, low, high, strict=True):
            up = m >= 0
            y = max(m, hi) if up else min(m, lo)
            tops.extend([y, m, lo, hi])  # the whole interval in view, the side away from the value included
            ax.annotate(
                _fmt_value(m),
                (x, y),
                xytext=(0, 2 if up else -2),
                textcoords="offset points",
                ha="center",
                va="bottom" if up else "top",
                rotation=90 if rotate else 0,
                fontsize=value_size,
                color="0.15",
            )
    lo_y, hi_y = min(tops), max(tops)
    span = (hi_y - lo_y) or 1.0
    pad = 0.16 if rotate else 0.09
    ax.set_ylim(lo_y - (span * pad if lo_y < 0 else 0.0), hi_y + (span * pad if hi_y > 0 else span * 0.02))
    ax.axhline(0.0, color="0.3", linewidth=0.8, zorder=2.5)
    ax.set_xlim(-0.55, len(conditions) - 0.45)
    _style_axes(ax, grid_axis="y")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    handles, names = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, names, loc="outside right upper", fontsize=LEGEND_FONTSIZE, frameon=False)
    _draw_note(fig, lines)
    # The tick labels last, on the figure as laid out with its legend and note: a wide legend (the scripted
    # teams' names) narrows the axes, and labels chosen before it overlapped.
    _condition_ticks(fig, ax, [str(c) for c in conditions])
    return _save(fig, out)


# --------------------------------------------------------------------------------------------------------------------
# matrices


def plot_matrix(
    matrix: pd.DataFrame,
    out: Path,
    *,
    title: str,
    xlabel: str,
    ylabel: str,
    fmt: str = ".1f",
    note: str | None = None,
    cmap: str = "viridis",
) -> Path:
    """Heatmap (index = rows, columns = cols) with every value written in its cell, a colourbar, NaN cells grey and
    the diagonal outlined when the matrix is square."""
    values = matrix.to_numpy(dtype=float)
    if values.ndim != 2 or values.size == 0:
        raise ValueError("plot_matrix: the matrix is empty")
    n_rows, n_cols = values.shape
    finite = np.isfinite(values)
    vmin, vmax = (float(values[finite].min()), float(values[finite].max())) if finite.any() else (0.0, 1.0)
    if vmin == vmax:
        vmin, vmax = vmin - 0.5, vmax + 0.5
    norm = Normalize(vmin=vmin, vmax=vmax)
    colormap = colormaps[cmap].with_extremes(bad="0.88")

    square = n_rows == n_cols
    fig, lines = _new_figure(note, compress=square)
    ax = fig.add_subplot()
    im = ax.imshow(
        np.ma.masked_invalid(values), cmap=colormap, norm=norm, aspect="equal" if square else "auto", origin="upper"
    )
    cbar = fig.colorbar(im, ax=ax, shrink=0.9, pad=0.02)
    cbar.ax.tick_params(labelsize=8)
    cbar.outline.set_linewidth(0.5)

    size = float(np.clip(90.0 / max(n_rows, n_cols, 1), 5.0, 10.0))
    for r in range(n_rows):
        for c in range(n_cols):
            v = values[r, c]
            if not np.isfinite(v):
                continue
            rr, gg, bb, _ = colormap(norm(v))
            luminance = 0.2126 * rr + 0.7152 * gg + 0.0722 * bb
            ax.text(
                c,
                r,
                format(v, fmt),
                ha="center",
                va="center",
                fontsize=size,
                color="black" if luminance > 0.5 else "white",
            )
    if square:
        for i in range(n_rows):
            ax.add_patch(Rectangle((i - 0.5, i - 0.5), 1, 1, fill=False, edgecolor="black", linewidth=1.6, zorder=3))

    col_names = [str(c) for c in matrix.columns]
    row_names = [str(r) for r in matrix.index]
    ax.set_xticks(range(n_cols))
    ax.set_yticks(range(n_rows))
    tick_size = float(np.clip(100.0 / max(n_rows, n_cols, 1), 6.0, 8.5))
    long_cols = n_cols > 6 or max((len(s) for s in col_names), default=0) > 8
    if long_cols:
        ax.set_xticklabels(col_names, rotation=45, ha="right", rotation_mode="anchor", fontsize=tick_size)
    else:
        ax.set_xticklabels(col_names, fontsize=tick_size)
    ax.set_yticklabels(row_names, fontsize=tick_size)
    ax.tick_params(length=0)
    ax.set_xticks(np.arange(-0.5, n_cols, 1.0), minor=True)
    ax.set_yticks(np.arange(-0.5, n_rows, 1.0), minor=True)
    ax.grid(which="minor", color="white", linewidth=1.0)
    ax.tick_params(which="minor", length=0)
    for spine in ax.spines.values():
        spine.set_visible(False)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    _draw_note(fig, lines)
    return _save(fig, out)


# --------------------------------------------------------------------------------------------------------------------
# learner diagnostics

#: The panels of a diagnostics figure: (updates.csv column, panel title), drawn where some learner reports it.
DIAGNOSTIC_PANELS: tuple[tuple[str, str], ...] = (
    ("entropy", "policy entropy (PPO, A2C)"),
    ("approx_kl", "approx. KL per update (PPO)"),
    ("value_loss", "value loss (PPO, A2C)"),
    ("explained_variance", "explained variance (PPO, A2C)"),
    ("loss", "TD loss (DQN, DDQN)"),
    ("epsilon", "epsilon (DQN, DDQN)"),
)


def diagnostic_bins(rows: pd.DataFrame, column: str, bins: int = 60) -> pd.DataFrame:
    """Per group, ``column`` on ``bins`` equal own-step bins: each learner's mean in each bin (bins it skipped
    are interpolated within its own range), averaged over the group's learners in each seed, then over the seeds,
    with the SE across seeds.

    ``rows``: columns ``group``, ``seed``, ``learner``, ``own_steps`` and ``column``. Returns ``group``, ``x`` (bin
    centre), ``mean``, ``se`` (NaN with one seed) and ``seeds``."""
    data = rows[["group", "seed", "learner", "own_steps", column]].dropna()
    out = []
    for group, sub in data.groupby("group", sort=True):
        hi = float(sub["own_steps"].max())
        edges = np.linspace(0.0, hi, bins + 1) if hi > 0 else np.array([0.0, 1.0])
        centres = (edges[:-1] + edges[1:]) / 2
        per_seed: dict[Any, list[np.ndarray]] = {}
        for (seed, _), one in sub.groupby(["seed", "learner"], sort=True):
            steps = one["own_steps"].to_numpy(float)
            idx = np.clip(np.searchsorted(edges, steps, side="right") - 1, 0, len(centres) - 1)
            means = pd.Series(one[column].to_numpy(float)).groupby(idx).mean()
            line = np.full(len(centres), np.nan)
            filled = means.index.to_numpy()
            span = np.arange(filled.min(), filled.max() + 1)
            line[span] = np.interp(centres[span], centres[filled], means.to_numpy())
            per_seed.setdefault(seed, []).append(line)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a bin no learner of a seed reached: NaN
            seeds = np.vstack([np.nanmean(np.vstack(lines), axis=0) for lines in per_seed.values()])
            count = np.isfinite(seeds).sum(axis=0)
            mean = np.nanmean(seeds, axis=0)
            se = np.nanstd(seeds, axis=0, ddof=1) / np.sqrt(count)
        keep = count > 0
        se[count < 2] = np.nan
        out.append(pd.DataFrame({"group": group, "x": centres[keep], "mean": mean[keep], "se": se[keep],
                                 "seeds": count[keep]}))  # fmt: skip
    return pd.concat(out, ignore_index=True) if out else pd.DataFrame(columns=["group", "x", "mean", "se", "seeds"])


def plot_diagnostics(rows: pd.DataFrame, out: Path, *, title: str, note: str | None = None, bins: int = 60) -> Path:
    """One panel per diagnostic any learner reports (``DIAGNOSTIC_PANELS``), over the learner's own steps: a line
    per learner group (the member names less their slot index, e.g. ``ppo_drone``), binned and averaged over the
    group's learners and then over seeds, with ± 1 SE across seeds as a band."""
    panels = [(c, t) for c, t in DIAGNOSTIC_PANELS if c in rows.columns and rows[c].notna().any()]
    if not panels:
        raise ValueError("plot_diagnostics: no learner reports any of the plotted diagnostics")
    ncols = 2 if len(panels) > 1 else 1
    nrows = (len(panels) + ncols - 1) // ncols
    fig, lines = _new_figure(note, (FIGSIZE[0] * (1.0 if ncols == 1 else 1.5), 2.6 * nrows + 0.8))
    palette = label_colors(rows["group"].unique())
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for k, (column, panel_title) in enumerate(panels):
        ax = axes[k // ncols][k % ncols]
        binned = diagnostic_bins(rows, column, bins)
        for group, sub in binned.groupby("group", sort=True):
            seeds = int(sub["seeds"].max())
            color = palette[str(group)]
            ax.plot(sub["x"], sub["mean"], color=color, linewidth=1.4, label=f"{group} ({_seeds_text(seeds)})")
            if seeds > 1:
                ax.fill_between(sub["x"], sub["mean"] - sub["se"], sub["mean"] + sub["se"], color=color,
                                alpha=BAND_ALPHA, linewidth=0)  # fmt: skip
        if column in ("loss", "value_loss", "approx_kl") and (binned["mean"] > 0).all():
            ax.set_yscale("log")
        _style_axes(ax)
        _eng_xaxis(ax, nbins=5)
        ax.set_title(panel_title, fontsize=LEGEND_FONTSIZE + 1)
        ax.set_xlabel("own steps of the learner")
        _legend(ax, loc="best")
    for k in range(len(panels), nrows * ncols):
        axes[k // ncols][k % ncols].set_visible(False)
    fig.suptitle(title)
    _draw_note(fig, lines)
    return _save(fig, out)
