"""rpt_cli.plots: the smoothing oracle, the colour mapping and that every figure renders to a real PNG, atomically."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from matplotlib.colors import to_rgba
from PIL import Image

from rpt_cli import plots
from rpt_cli.plots import (
    label_colors,
    moving_average,
    plot_bars,
    plot_eval_over_training,
    plot_matrix,
    plot_training_curves,
)

# ---------------------------------------------------------------------------------------------------------------------
# moving_average


def test_moving_average_oracle() -> None:
    np.testing.assert_allclose(moving_average([1, 2, 3, 4, 5], 2), [1, 1.5, 2.5, 3.5, 4.5])
    np.testing.assert_allclose(moving_average([1, 2, 3, 4, 5], 3), [1, 1.5, 2, 3, 4])


def test_moving_average_window_one_is_identity() -> None:
    y = np.array([3.0, -1.0, 4.0, 1.5, 9.0])
    out = moving_average(y, 1)
    np.testing.assert_allclose(out, y)
    assert out.shape == y.shape


def test_moving_average_long_window_gives_cumulative_means() -> None:
    y = np.array([2.0, 4.0, 9.0, -3.0])
    expected = np.cumsum(y) / np.arange(1, 5)
    np.testing.assert_allclose(moving_average(y, 10), expected)
    np.testing.assert_allclose(moving_average(y, 4), expected)


def test_moving_average_matches_naive_loop() -> None:
    y = np.random.default_rng(1).normal(size=257)
    for w in (1, 2, 7, 100, 300):
        naive = [y[max(0, i - w + 1) : i + 1].mean() for i in range(y.size)]
        np.testing.assert_allclose(moving_average(y, w), naive, rtol=1e-12, atol=1e-12)


def test_moving_average_empty_and_nan_stays_local() -> None:
    assert moving_average([], 5).shape == (0,)
    out = moving_average([1.0, np.nan, 3.0, 5.0, 7.0], 2)
    assert np.isnan(out[1]) and np.isnan(out[2])
    np.testing.assert_allclose(out[[0, 3, 4]], [1.0, 4.0, 6.0])


@pytest.mark.parametrize("window", [0, -3, 1.5, True])
def test_moving_average_bad_window(window: object) -> None:
    with pytest.raises(ValueError):
        moving_average([1.0, 2.0], window)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------------------------------
# label_colors


def test_label_colors_stable_and_distinct() -> None:
    labels = [f"method-{c}" for c in "jihgfedcba"]
    a = label_colors(labels)
    b = label_colors(reversed(labels))
    c = label_colors(sorted(labels) + labels)  # duplicates do not shift anything
    assert a == b == c
    assert set(a) == set(labels)
    assert len(set(a.values())) == 10
    assert all(v.startswith("#") and len(v) == 7 for v in a.values())


def test_known_methods_have_fixed_colours() -> None:
    known = ["ippo", "shared-ppo", "rpt", "ddqn", "a2c", "dqn", "scripted:random", "scripted:brake-circle",
             "scripted:greedy"]  # fmt: skip
    got = label_colors(known)
    assert got == {k: plots.METHOD_COLORS[k] for k in known}
    assert len(set(got.values())) == len(known)
    assert got["ippo"] == "#1f77b4"  # tab10's first colour
    # Other labels never take a known method's colour.
    assert not set(label_colors(f"l{i:02d}" for i in range(30)).values()) & set(plots.METHOD_COLORS.values())


def test_a_method_keeps_its_colour_across_reports() -> None:
    """The colour of a label does not depend on the other labels of the report (it used to be its place among the
    sorted labels: rpt was orange beside ippo and green beside ippo and shared-ppo)."""
    first = label_colors(["ippo", "rpt", "my-method"])
    second = label_colors(["a2c", "rpt", "shared-ppo", "ddqn", "scripted:greedy", "my-method", "zeta"])
    assert first["rpt"] == second["rpt"] == plots.METHOD_COLORS["rpt"]
    assert first["my-method"] == second["my-method"]  # hashed: the same in every process and report
    code = "from rpt_cli.plots import label_colors; print(label_colors(['my-method'])['my-method'])"
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert other.stdout.strip() == first["my-method"]


def test_method_colours_hold_in_two_figures(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Two bar charts of different method sets draw the shared methods' bars in one colour each."""
    figures = _capture_figures(monkeypatch)
    one = _bar_table(["self"], True)
    plot_bars(one, tmp_path / "one.png", title="t")
    two = pd.concat([one.assign(label=one["label"].replace({"self-play": "ippo"})),
                     one.assign(label="shared-ppo", kind="method"),
                     one.assign(label="a2c", kind="method")]).drop_duplicates(["label", "condition"])  # fmt: skip
    plot_bars(two, tmp_path / "two.png", title="t")
    colours = [_bar_colours(fig) for fig in figures]
    assert colours[0]["rpt"] == colours[1]["rpt"] == to_rgba(plots.METHOD_COLORS["rpt"])
    assert colours[1]["ippo"] == to_rgba(plots.METHOD_COLORS["ippo"])


def _capture_figures(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """The figures the plot functions save from now on, drawn (so their texts have their final places)."""
    figures: list[Any] = []
    save = plots._save

    def keep(fig: Any, out: Path) -> Path:
        path = save(fig, out)
        fig.canvas.draw()
        figures.append(fig)
        return path

    monkeypatch.setattr(plots, "_save", keep)
    return figures


def _bar_colours(fig: Any) -> dict[str, tuple[float, float, float, float]]:
    ax = fig.axes[0]
    return {c.get_label(): c.patches[0].get_facecolor() for c in ax.containers if hasattr(c, "patches")}


# ---------------------------------------------------------------------------------------------------------------------
# figures


def _check_png(path: Path) -> None:
    assert path.is_file()
    with Image.open(path) as im:
        assert im.format == "PNG"
        width, height = im.size
        assert width > 500 and height > 300
        colors = im.convert("RGB").getcolors(maxcolors=1 << 20)
        assert colors is not None and len(colors) > 16, "image looks blank"


def _only(folder: Path, name: str) -> None:
    assert sorted(p.name for p in folder.iterdir()) == [name], "temporary files left behind"


def _curve(rng: np.random.Generator, n: int = 400, offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    x = np.sort(rng.uniform(0, 1.5e6, n)) + offset
    y = 40 * (1 - np.exp(-x / 4e5)) + rng.normal(0, 5, n)
    return x, y


def test_training_curves_several_and_one_seed(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    curves = {
        "rpt": [_curve(rng) for _ in range(3)],
        "self-play": [_curve(rng, offset=1e4) for _ in range(2)],
        "fcp": [_curve(rng)],
    }
    out = tmp_path / "a" / "b" / "training.png"
    got = plot_training_curves(
        curves, out, window=50, baselines={"random": 2.0, "scripted": 25.0}, note="budget 1.5M steps; window 50"
    )
    assert got == out
    _check_png(out)
    _only(out.parent, "training.png")


def test_training_curves_single_seed_no_baselines(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    out = plot_training_curves({"only": [_curve(rng, n=30)]}, tmp_path / "one.png", baselines={})
    _check_png(out)
    _only(tmp_path, "one.png")


def test_training_curves_disjoint_seeds_and_errors(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    curves = {"x": [_curve(rng, n=50), _curve(rng, n=50, offset=5e6)]}  # no common x range
    _check_png(plot_training_curves(curves, tmp_path / "disjoint.png", window=5))
    with pytest.raises(ValueError):
        plot_training_curves({}, tmp_path / "empty.png")
    with pytest.raises(ValueError):
        plot_training_curves({"bad": [([0, 1, 2], [1.0, 2.0])]}, tmp_path / "bad.png")
    with pytest.raises(ValueError):
        plot_training_curves({"bad": [([0, 2, 1], [1.0, 2.0, 3.0])]}, tmp_path / "bad.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["disjoint.png"]


def _eval_points(seeds: int, conditions: list[str], with_se: bool) -> pd.DataFrame:
    rng = np.random.default_rng(3)
    rows = []
    for label, scale in (("rpt", 50.0), ("self-play", 35.0)):
        for seed in range(seeds):
            for cond in conditions:
                for x in np.linspace(0, 1e6, 6):
                    row = {"label": label, "seed": seed, "condition": cond, "x": x}
                    row["mean"] = scale * (1 - np.exp(-x / 3e5)) + rng.normal(0, 2)
                    if with_se:
                        row["se"] = 1.5
                    rows.append(row)
    return pd.DataFrame(rows)


@pytest.mark.parametrize(
    ("seeds", "conditions", "with_se"),
    [(3, ["self", "held-out"], False), (1, ["self"], True), (1, ["a", "b", "c"], False)],
)
def test_eval_over_training(tmp_path: Path, seeds: int, conditions: list[str], with_se: bool) -> None:
    out = tmp_path / "deep" / "eval.png"
    got = plot_eval_over_training(
        _eval_points(seeds, conditions, with_se), out, baselines={"random": 1.0}, note="20 episodes per point"
    )
    assert got == out
    _check_png(out)
    _only(out.parent, "eval.png")


def test_eval_over_training_no_baselines_and_errors(tmp_path: Path) -> None:
    _check_png(plot_eval_over_training(_eval_points(2, ["self"], True), tmp_path / "e.png", baselines={}))
    with pytest.raises(ValueError):
        plot_eval_over_training(pd.DataFrame({"label": ["a"], "x": [0]}), tmp_path / "bad.png")


def _bar_table(conditions: list[str], kinds: bool) -> pd.DataFrame:
    rows = []
    for cond in conditions:
        for label, mean, kind in (("rpt", 52.0, "method"), ("self-play", 40.0, "method"), ("random", -3.0, "baseline")):
            row = {"label": label, "condition": cond, "mean": mean, "ci_low": mean - 4.0, "ci_high": mean + 6.0}
            if kinds:
                row["kind"] = kind
            rows.append(row)
    return pd.DataFrame(rows)


@pytest.mark.parametrize(("conditions", "kinds"), [(["self", "cross-play", "scripted"], True), (["self"], False)])
def test_bars(tmp_path: Path, conditions: list[str], kinds: bool) -> None:
    out = tmp_path / "x" / "bars.png"
    got = plot_bars(_bar_table(conditions, kinds), out, title="Final evaluation", note="95% bootstrap CI")
    assert got == out
    _check_png(out)
    _only(out.parent, "bars.png")


def test_bars_missing_ci_and_duplicates(tmp_path: Path) -> None:
    table = _bar_table(["self", "cross"], True)
    table.loc[0, "ci_low"] = np.nan
    table.loc[1, "ci_high"] = 10.0  # a CI that misses the mean must not make negative error bars
    _check_png(plot_bars(table, tmp_path / "b.png", title="t"))
    with pytest.raises(ValueError):
        plot_bars(pd.concat([table, table.iloc[:1]]), tmp_path / "dup.png", title="t")


#: The labels of the report's bars: three methods, or one method beside the scripted teams (the README quickstart).
METHODS = (("ippo", 12.3, "method"), ("shared-ppo", 8.1, "method"), ("rpt", 15.0, "method"))
QUICKSTART = (("ippo", -12.3, "method"), ("scripted:random", -18.1, "baseline"),
              ("scripted:brake-circle", 30.0, "baseline"), ("scripted:greedy", 55.5, "baseline"))  # fmt: skip


def _slot_table(partners: list[str], slots: list[str], labels: tuple[tuple[str, float, str], ...] = METHODS
                ) -> pd.DataFrame:  # fmt: skip
    """The table of ``bars_zsc_slots_<mode>.png``: a condition per partner and swapped slot, as rpt report names it."""
    rows = []
    for partner in partners:
        for slot in slots:
            for label, mean, kind in labels:
                rows.append({"label": label, "condition": f"{partner}: {slot} swapped", "mean": mean,
                             "ci_low": mean - 2.0, "ci_high": mean + 2.0, "kind": kind})  # fmt: skip
    return pd.DataFrame(rows)


@pytest.mark.parametrize("labels", [METHODS, QUICKSTART], ids=["3 methods", "ippo and 3 scripted"])
@pytest.mark.parametrize(
    ("partners", "slots"),
    [
        (["ddqn"], ["drone_0", "drone_1"]),
        (["ddqn"], ["drone_0", "drone_1", "observer_0", "observer_1"]),
        (["ddqn_seed100", "scripted:greedy"], ["drone_0", "drone_1", "observer_0", "observer_1"]),
        (["ddqn", "scripted:greedy", "scripted:brake-circle"], ["drone_0", "drone_1", "observer_0", "observer_1"]),
        (["ddqn", "scripted:greedy", "scripted:brake-circle"], [f"drone_{i}" for i in range(5)] + ["observer_0"]),
        # The report's own condition names (rpt report: "ZSC (<partner>, all slots)").
        (["ZSC (ddqn_seed100, all slots)"], ["drone_0", "drone_1", "observer_0", "observer_1"]),
    ],
)
def test_slot_tick_labels_do_not_overlap(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, partners: list[str], slots: list[str],
    labels: tuple[tuple[str, float, str], ...],
) -> None:  # fmt: skip
    """The bars of ZSC by swapped slot: no two tick labels share a pixel (they read "drone_0 swappedrone_1
    swapped" when each was wrapped to a width it did not fit, or tilted so that their boxes crossed)."""
    figures = _capture_figures(monkeypatch)
    table = _slot_table(partners, slots, labels)
    _check_png(plot_bars(table, tmp_path / "slots.png", title="ZSC by swapped slot"))
    (fig,) = figures
    renderer = fig.canvas.get_renderer()
    ticks = [t for t in fig.axes[0].get_xticklabels() if t.get_text()]
    assert len(ticks) == len(partners) * len(slots)
    assert {t.get_text().replace("\n", " ") for t in ticks} == set(table["condition"])
    boxes = sorted((t.get_window_extent(renderer) for t in ticks), key=lambda b: b.x0)
    for left, right in itertools.pairwise(boxes):
        assert left.x1 < right.x0, (left, right)
    # Every label lies inside the figure.
    width, height = fig.canvas.get_width_height()
    assert all(b.x0 >= 0 and b.y0 >= 0 and b.x1 <= width and b.y1 <= height for b in boxes)


@pytest.mark.parametrize("shape", [(5, 5), (3, 7)])
def test_matrix_with_nan_cells(tmp_path: Path, shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(4)
    values = rng.uniform(-10, 60, shape)
    values[0, 1] = np.nan
    values[-1, -1] = np.nan
    m = pd.DataFrame(values, index=[f"row {i}" for i in range(shape[0])], columns=[f"col {j}" for j in range(shape[1])])
    out = tmp_path / "m" / "matrix.png"
    got = plot_matrix(m, out, title="Cross-play", xlabel="partner", ylabel="policy", note="mean over 100 episodes")
    assert got == out
    _check_png(out)
    _only(out.parent, "matrix.png")


def test_matrix_degenerate(tmp_path: Path) -> None:
    all_nan = pd.DataFrame(np.full((2, 2), np.nan))
    _check_png(plot_matrix(all_nan, tmp_path / "nan.png", title="t", xlabel="x", ylabel="y"))
    const = pd.DataFrame(np.ones((2, 3)))
    _check_png(plot_matrix(const, tmp_path / "const.png", title="t", xlabel="x", ylabel="y", fmt=".0f"))
    with pytest.raises(ValueError):
        plot_matrix(pd.DataFrame(), tmp_path / "empty.png", title="t", xlabel="x", ylabel="y")


def test_overwrite_and_failed_write_leave_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    table = _bar_table(["self"], True)
    out = tmp_path / "bars.png"
    plot_bars(table, out, title="first")
    first = out.read_bytes()
    plot_bars(table, out, title="second, overwriting")
    assert out.read_bytes() != first
    _only(tmp_path, "bars.png")

    def boom(*args: object, **kwargs: object) -> None:
        raise RuntimeError("disk full")

    monkeypatch.setattr(plots.Figure, "savefig", boom)
    with pytest.raises(RuntimeError):
        plot_bars(table, out, title="third")
    _only(tmp_path, "bars.png")
    assert out.read_bytes() != first  # the previous complete file is untouched


def test_no_pyplot_imported() -> None:
    code = (
        "import sys, tempfile, pathlib, pandas as pd\n"
        "from rpt_cli import plots\n"
        "d = pathlib.Path(tempfile.mkdtemp())\n"
        "plots.plot_matrix(pd.DataFrame([[1.0, 2.0], [3.0, 4.0]]), d / 'm.png', title='t', xlabel='x', ylabel='y')\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-W", "error", "-c", code], check=True, cwd=Path(__file__).resolve().parents[1])


def test_curve_points_average_seeds_at_each_checkpoint() -> None:
    """RPT's target policy reaches a checkpoint with different own steps in each seed: a point of the curve is the
    seeds' mean at that checkpoint (placed at their mean x), not one seed per distinct x."""
    from rpt_cli.plots import curve_points

    rows = pd.DataFrame({"seed": [0, 1, 0, 1], "step": [1000, 1000, 2000, 2000], "x": [310, 350, 640, 700],
                         "mean": [10.0, 20.0, 30.0, 50.0], "se": [1.0, 3.0, 2.0, 2.0]})  # fmt: skip
    g = curve_points(rows)
    assert list(g["xm"]) == [330.0, 670.0] and list(g["m"]) == [15.0, 40.0] and list(g["k"]) == [2, 2]
    assert list(g["se_col"]) == [2.0, 2.0]
    assert len(curve_points(rows.drop(columns="step"))) == 4  # without steps: grouped by x


def test_diagnostic_bins_against_hand_computed_values() -> None:
    from rpt_cli.plots import diagnostic_bins

    rows = pd.DataFrame({
        "group": ["g"] * 7,
        "seed": [0, 0, 0, 0, 1, 1, 1],
        "learner": ["g_0", "g_0", "g_1", "g_1", "g_0", "g_0", "g_0"],
        "own_steps": [1, 3, 1, 3, 0.5, 1.0, 3.0],
        "v": [2.0, 4.0, 6.0, 8.0, 1.0, -1.0, 0.0],
    })  # fmt: skip
    got = diagnostic_bins(rows, "v", bins=2)  # edges 0, 1.5, 3; centres 0.75, 2.25
    # Seed 0: learners (2, 4) and (6, 8) -> (4, 6). Seed 1: bin 0 holds 1 and -1 -> 0; bin 1 -> 0.
    np.testing.assert_allclose(got["x"], [0.75, 2.25])
    np.testing.assert_allclose(got["mean"], [2.0, 3.0])
    np.testing.assert_allclose(got["se"], [np.std([4, 0], ddof=1) / np.sqrt(2), np.std([6, 0], ddof=1) / np.sqrt(2)])
    assert list(got["seeds"]) == [2, 2]
    # A bin a learner skipped is interpolated within its range; bins outside it are left out of its mean.
    gap = pd.DataFrame({"group": "h", "seed": 0, "learner": "h_0", "own_steps": [0.5, 5.5], "v": [0.0, 4.0]})
    got = diagnostic_bins(gap, "v", bins=3)  # bins of width 5.5 / 3: the points fall in the first and the last
    np.testing.assert_allclose(got["mean"], [0.0, 2.0, 4.0])
    assert got["se"].isna().all() and list(got["seeds"]) == [1, 1, 1]


def test_bars_show_the_whole_interval(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A mean above 0 with an interval reaching below it (two simple_adversary runs: ci_low -12.1 to -19.4): the
    axis holds the interval's low end, not only the bar (it used to start at 0)."""
    figures = _capture_figures(monkeypatch)
    table = pd.DataFrame([{"label": "ippo", "condition": "self-play", "mean": 3.5, "ci_low": -19.4, "ci_high": 26.4},
                          {"label": "rpt", "condition": "self-play", "mean": -2.0, "ci_low": -4.0,
                           "ci_high": 41.0}])  # fmt: skip
    plot_bars(table, tmp_path / "b.png", title="t")
    low, high = figures[0].axes[0].get_ylim()
    assert low <= -19.4 and high >= 41.0
