"""A mutation review of the figures, the command line and the phantom generator: behaviour the
rest of the suite left open, pinned here on small inputs whose answers are known by construction
(synthetic tables, the recipes' docstrings, the command line's documented exit statuses)."""

from __future__ import annotations

import errno
import inspect
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sitegen.errors import PhantomError
from sitegen.stats import PREP_CHEMICAL, PREP_HPF

CHEM, HPF = PREP_CHEMICAL, PREP_HPF


# =============================================================================================
# Figures
# =============================================================================================

@pytest.fixture
def drawn(monkeypatch):
    """Each matplotlib figure as drawn, by key, before it is saved and closed."""
    from sitegen.render import figures

    kept = {}
    save = figures._save

    def keep(fig, out_dir, key, prefix="figures"):
        kept[key] = fig
        return save(fig, out_dir, key, prefix)

    monkeypatch.setattr(figures, "_save", keep)
    return kept


#: Per-crop values of the strip plot by (tissue, prep): (H, |d|, protrusion fraction) per crop;
#: one crop of Liver HPF has no finite H (a NaN is left out of the dots and of the median).
STRIP_DATA = {
    ("Liver", CHEM): [(0.010, 2.0, 0.60), (0.020, 4.0, 0.70), (0.060, 9.0, 0.90)],
    ("Liver", HPF): [(-0.010, 1.0, 0.40), (np.nan, 1.5, 0.45), (0.000, 3.0, 0.55),
                     (0.004, 3.5, 0.50)],
    ("Kidney", CHEM): [(0.030, 5.0, 0.65), (0.050, 6.0, 0.75)],
    ("Kidney", HPF): [(0.002, 0.5, 0.35)],
}
STRIP_COLUMNS = ("curvature_p50_nm-1", "abs_deviation_p50_nm", "frac_protrusion")


def _per_crop() -> pd.DataFrame:
    rows, n = [], 0
    for (tissue, prep), values in STRIP_DATA.items():
        for v in values:
            n += 1
            rows.append({"crop": f"crop{n}", "tissue": tissue, "prep": prep,
                         **dict(zip(STRIP_COLUMNS, v))})
    return pd.DataFrame(rows)


def _dots(ax, colour):
    """(x, y) of the dots drawn in ``colour`` on ``ax``."""
    from matplotlib.colors import to_hex

    lines = [ln for ln in ax.get_lines() if ln.get_marker() == "o"
             and to_hex(ln.get_color()) == to_hex(colour)]
    assert len(lines) == 1
    return np.asarray(lines[0].get_xdata(), float), np.asarray(lines[0].get_ydata(), float)


def test_the_strip_plot_puts_each_crop_in_its_tissues_column_at_its_preps_place(tmp_path, drawn):
    """One column per tissue (titled with it, in the top row), one row per metric (labelled in the
    first column), each dot one crop of that tissue: Chemical (red) at x = 0 ('Chem'), Rapid HPF
    (blue) at x = 1 ('HPF'), jittered by less than a quarter of the gap between them; a black bar
    at each prep's median of its finite values; a line at H = 0 in the signed-curvature row and
    at one half in the protrusion share's."""
    from sitegen.render.figures import PREP_COLOURS, STRIP_METRICS, _strip

    _strip(_per_crop(), tmp_path)
    fig = drawn["strip"]
    tissues = ["Kidney", "Liver"]
    cols = len(tissues)
    grid = [[fig.axes[r * cols + c] for c in range(cols)] for r in range(len(STRIP_METRICS))]
    for c, tissue in enumerate(tissues):
        assert grid[0][c].get_title() == tissue
        for r in range(1, len(STRIP_METRICS)):
            assert grid[r][c].get_title() == ""
    for r, (_, label) in enumerate(STRIP_METRICS):
        assert grid[r][0].get_ylabel() == label
    for c, tissue in enumerate(tissues):
        for r, (column, _) in enumerate(STRIP_METRICS):
            ax = grid[r][c]
            assert [t.get_text() for t in ax.get_xticklabels()] == ["Chem", "HPF"]
            # The signed curvature (convex > 0, the caption) has its zero marked; the others
            # (|d|, a fraction) have no sign to mark.
            zero = [ln for ln in ax.get_lines() if ln.get_marker() in ("None", "", None)
                    and np.allclose(ln.get_ydata(), 0.0)]
            assert len(zero) == (1 if column == "curvature_p50_nm-1" else 0), (tissue, column)
            # The protrusion share has its half marked (as many vertices out as in), with room
            # above and below its dots.
            half = [ln for ln in ax.get_lines() if ln.get_marker() in ("None", "", None)
                    and np.allclose(ln.get_ydata(), 0.5)]
            assert len(half) == (1 if column == "frac_protrusion" else 0), (tissue, column)
            if column == "frac_protrusion":
                # More room than matplotlib's own 5 %: a tenth of the span at each end.
                low, high = ax.get_ylim()
                y = np.concatenate([_dots(ax, PREP_COLOURS[p])[1] for p in (CHEM, HPF)] + [[0.5]])
                span = y.max() - y.min()
                assert low <= y.min() - 0.1 * span and high >= y.max() + 0.1 * span
            bars = [seg for coll in ax.collections for seg in coll.get_segments()]
            for place, prep in enumerate((CHEM, HPF)):
                expected = np.array([v[STRIP_COLUMNS.index(column)]
                                     for v in STRIP_DATA[(tissue, prep)]])
                expected = expected[np.isfinite(expected)]
                x, y = _dots(ax, PREP_COLOURS[prep])
                np.testing.assert_allclose(np.sort(y), np.sort(expected))
                assert np.all(np.abs(x - place) <= 0.25), (tissue, column, prep)
                # The median bar, centred on the prep's place.
                mine = [s for s in bars if abs(np.mean(s[:, 0]) - place) < 1e-9]
                assert len(mine) == 1, (tissue, column, prep)
                np.testing.assert_allclose(mine[0][:, 1], np.median(expected))


def test_a_crop_keeps_its_place_in_every_row_and_the_rows_order_moves_no_dot(tmp_path, drawn):
    """Each crop's dot has one x in all three rows of its tissue's column, so a reader can follow
    it from metric to metric: its preparation's place plus an offset spread evenly over
    +-0.12 in the order of the crops' names (Liver Chemical: crop1, crop2, crop3 at -0.12, 0,
    +0.12). The store's rows in another order (two builds whose crops finished in another
    order) draw the same figure, to the byte."""
    from sitegen.render.figures import PREP_COLOURS, STRIP_METRICS, _strip

    _strip(_per_crop(), tmp_path)
    fig = drawn["strip"]
    liver = [fig.axes[r * 2 + 1] for r in range(len(STRIP_METRICS))]   # columns: Kidney, Liver
    for ax in liver:
        x, y = _dots(ax, PREP_COLOURS[CHEM])
        np.testing.assert_allclose(x, [-0.12, 0.0, 0.12], atol=1e-12)
    # Liver HPF: crop5 has no finite H, so the H row leaves its dot out; the others keep their x.
    hpf = [_dots(ax, PREP_COLOURS[HPF])[0] for ax in liver]
    np.testing.assert_allclose(hpf[1], 1 + np.array([-0.12, -0.04, 0.04, 0.12]), atol=1e-12)
    np.testing.assert_allclose(hpf[0], hpf[1][[0, 2, 3]], atol=1e-12)
    np.testing.assert_allclose(hpf[2], hpf[1], atol=1e-12)
    # A lone crop (Kidney HPF) sits at its preparation's place.
    np.testing.assert_allclose(_dots(fig.axes[0], PREP_COLOURS[HPF])[0], [1.0])

    first = (tmp_path / "strip.png").read_bytes()
    shuffled = _per_crop().sample(frac=1.0, random_state=3).reset_index(drop=True)
    assert shuffled["crop"].tolist() != _per_crop()["crop"].tolist()
    _strip(shuffled, tmp_path / "again")
    assert (tmp_path / "again" / "strip.png").read_bytes() == first


def test_the_strip_plots_text_counts_each_tissues_crops_per_preparation(tmp_path):
    """The alt text and the caption give, per tissue, its number of Chemical and of HPF crops
    (every row, a NaN value included)."""
    from sitegen.render.figures import _strip

    figure = _strip(_per_crop(), tmp_path)
    counts = "Crops per tissue: Kidney 2 Chemical / 1 HPF, Liver 3 Chemical / 4 HPF."
    assert counts in figure.alt and counts in figure.caption


def test_the_crops_of_a_one_preparation_group_are_drawn_hollow_and_the_caption_says_so(
        tmp_path, drawn):
    """A crop of a region group imaged with one preparation only (here Liver's group K, crop3,
    Chemical only; group G has both) is drawn hollow, at its place, the others filled; the alt
    text and the caption name the group. Without region groups nothing is hollow."""
    from matplotlib.colors import to_hex

    from sitegen.render.figures import PREP_COLOURS, STRIP_METRICS, _strip

    per_crop = _per_crop()
    liver = per_crop["tissue"] == "Liver"
    per_crop["region_group"] = ""
    per_crop.loc[liver, "region_group"] = "G"
    per_crop.loc[per_crop["crop"] == "crop3", "region_group"] = "K"
    figure = _strip(per_crop, tmp_path)
    words = "Hollow dots are the crops of region groups imaged with one preparation only (Liver K)."
    assert words in figure.alt and words in figure.caption
    red = to_hex(PREP_COLOURS[CHEM])
    for r in range(len(STRIP_METRICS)):
        ax = drawn["strip"].axes[r * 2 + 1]   # the Liver column
        lines = [ln for ln in ax.get_lines() if ln.get_marker() == "o"
                 and to_hex(ln.get_color()) == red]
        hollow = [ln for ln in lines if ln.get_markerfacecolor() == "none"]
        filled = [ln for ln in lines if ln.get_markerfacecolor() != "none"]
        assert len(hollow) == len(filled) == 1
        # crop3 is the last of Liver Chemical by name: at +0.12, its value of this row.
        column = STRIP_METRICS[r][0]
        np.testing.assert_allclose(hollow[0].get_xdata(), [0.12], atol=1e-12)
        np.testing.assert_allclose(
            hollow[0].get_ydata(),
            [STRIP_DATA[("Liver", CHEM)][2][STRIP_COLUMNS.index(column)]])
        np.testing.assert_allclose(filled[0].get_xdata(), [-0.12, 0.0], atol=1e-12)
    plain = _strip(_per_crop(), tmp_path / "plain")
    assert "Hollow" not in plain.alt and "Hollow" not in plain.caption


def _effects() -> pd.DataFrame:
    """Two groups x three metrics; Kidney B has one HPF crop (no interval)."""
    rows = []
    for metric, delta in (("H", 0.2), ("d", -0.9), ("g", 0.5)):
        rows.append({"tissue": "Liver", "region_group": "A", "metric": metric,
                     "cliffs_delta": delta, "n_chem": 4, "n_hpf": 5,
                     "score95_lo": delta - 0.31, "score95_hi": min(delta + 0.27, 1.0),
                     "ci95_lo": delta - 0.11, "ci95_hi": min(delta + 0.07, 1.0),
                     "mann_whitney_p": abs(delta) / 3})
    for metric, delta in (("H", 1.0), ("d", 1.0), ("g", -1.0)):
        rows.append({"tissue": "Kidney", "region_group": "B", "metric": metric,
                     "cliffs_delta": delta, "n_chem": 3, "n_hpf": 1,
                     "score95_lo": np.nan, "score95_hi": np.nan,
                     "ci95_lo": np.nan, "ci95_hi": np.nan})
    return pd.DataFrame(rows)


def test_the_delta_matrix_states_each_cells_score_interval_and_greys_single_crop_groups(
        tmp_path, drawn):
    """Each cell: delta and its score interval (the Newcombe one the caption names, not the
    bootstrap's), or '(n = 1 on a side)'; a group with a single crop on one side is grey (masked), its
    saturated delta of 1 notwithstanding; the colour scale is delta's own range, [-1, 1]; the
    columns are |H|, |d| and g; alt and caption name the rows, the columns and the 95 % level."""
    from sitegen.render.figures import _delta_matrix
    from sitegen.render.format import fmt

    effects = _effects()
    figure = _delta_matrix(effects, tmp_path)
    ax = drawn["cliffs_delta"].axes[0]
    texts = {(round(t.get_position()[1]), round(t.get_position()[0])): t for t in ax.texts}
    for _, r in effects.iterrows():
        i = 0 if r["tissue"] == "Liver" else 1
        j = ["H", "d", "g"].index(r["metric"])
        text = texts[(i, j)].get_text()
        if i == 0:
            # Every number drawn goes through fmt (the module's docstring), 'delta': 2 decimals.
            assert text == (f"{fmt(r['cliffs_delta'], 'delta')}\n"
                            f"[{fmt(r['score95_lo'], 'delta')}, {fmt(r['score95_hi'], 'delta')}]\n"
                            f"p = {fmt(r['mann_whitney_p'], 'pvalue')}")
        else:
            assert text.endswith("\n(n = 1 on a side)"), text
            assert texts[(i, j)].get_color() == "black"
    image = ax.images[0]
    grid = image.get_array()
    assert not np.ma.getmaskarray(grid)[0].any() and np.ma.getmaskarray(grid)[1].all()
    np.testing.assert_allclose(grid[0], [0.2, -0.9, 0.5])
    assert image.get_clim() == (-1.0, 1.0)
    assert [t.get_text() for t in ax.get_xticklabels()] == ["|H|", "|d|", "g"]
    assert "for 2 matched region groups (rows) and 3 metrics (columns)" in figure.alt
    assert "its 95 % score interval" in figure.alt and "[95 % score interval" in figure.caption


def test_a_delta_matrix_without_any_group_is_drawn_empty_and_says_so(tmp_path, drawn):
    """No region group holds both preparations: an empty matrix with the three metric columns
    and a note, not a crash."""
    from sitegen.render.figures import _delta_matrix

    figure = _delta_matrix(_effects().iloc[0:0], tmp_path)
    ax = drawn["cliffs_delta"].axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["|H|", "|d|", "g"]
    assert "no matched region groups" in [t.get_text() for t in ax.texts]
    assert "for 0 matched region groups" in figure.alt


def _matched() -> pd.DataFrame:
    """Two region groups, each with both preps; every statistic distinct and known."""
    from sitegen.schema import SUMMARY_COLUMNS

    rows = []
    for g, (tissue, group, n_chem, n_hpf) in enumerate((("Liver", "A", 3, 2), ("Kidney", "B", 5, 4))):
        for p, (prep, n) in enumerate(((CHEM, n_chem), (HPF, n_hpf))):
            row = {"tissue": tissue, "region_group": group, "prep": prep, "n_crops": n}
            for k, column in enumerate(SUMMARY_COLUMNS):
                med = 10.0 * (k + 1) + 3.0 * g + p
                row.update({f"{column}_median": med, f"{column}_iqr_lo": med - 0.5 - 0.1 * p,
                            f"{column}_iqr_hi": med + 1.5 + 0.2 * g})
            rows.append(row)
    return pd.DataFrame(rows)


def _errorbars(ax):
    """{label: (x of the dots, y of the dots, [(lo, hi) of each whisker])}."""
    out = {}
    for container in ax.containers:
        data, _, bars = container.lines
        whiskers = [(min(s[:, 0]), max(s[:, 0])) for s in bars[0].get_segments()]
        out[container.get_label()] = (np.asarray(data.get_xdata(), float),
                                      np.asarray(data.get_ydata(), float), whiskers)
    return out


#: matplotlib's marker codes, as a reader of the alt text is told them.
_MARKER_WORDS = {"o": "circles", "s": "squares", "^": "triangles", "D": "diamonds"}


def _told_apart_without_colour(figure, fig) -> None:
    """Each prep's dots have a marker of their own on every panel (the red and the blue are alike
    in grey, 1.03:1), the legend shows it, and the alt text names it with its prep."""
    for ax in fig.axes:
        if not ax.containers:
            continue
        markers = {c.get_label(): c.lines[0].get_marker() for c in ax.containers}
        assert set(markers) == {CHEM, HPF} and markers[CHEM] != markers[HPF], markers
        for prep, marker in markers.items():
            assert f"{_MARKER_WORDS[marker]} {prep}" in figure.alt, (prep, figure.alt)
    from matplotlib.lines import Line2D

    legend = next(ax.get_legend() for ax in fig.axes if ax.get_legend() is not None)
    # Each entry's sample is its whisker (no marker), its caps ('|') and its dot, in order.
    dots = [ln.get_marker() for ln in legend.findobj(Line2D)
            if ln.get_marker() not in ("None", "none", "", None, "|", "_")]
    shown = dict(zip([t.get_text() for t in legend.get_texts()], dots))
    assert shown == markers and len(dots) == 2, (shown, markers)
    assert "Chemical the upper of each pair" in figure.alt


def test_the_region_panel_draws_each_preps_median_and_quartiles_for_its_group(tmp_path, drawn):
    """Per summarised metric, each prep's median (dot) and [Q1, Q3] (whiskers) per group, the
    groups labelled 'tissue: group (n_chem/n_hpf)' with the crop counts of the table, and each
    panel's axis named by the metric's label the alt text lists."""
    from sitegen.render.figures import _region_panel
    from sitegen.schema import SUMMARY_COLUMNS

    matched = _matched()
    figure = _region_panel(matched, tmp_path)
    axes = drawn["region_matched"].axes
    groups = [("Liver", "A"), ("Kidney", "B")]
    assert [t.get_text() for t in axes[0].get_yticklabels()] == ["Liver: A (3/2)", "Kidney: B (5/4)"]
    listed = figure.alt.split("one per metric (")[1].split("), for")[0].split(", ")
    assert [axes[k].get_xlabel() for k in range(len(SUMMARY_COLUMNS))] == listed
    for k, column in enumerate(SUMMARY_COLUMNS):
        bars = _errorbars(axes[k])
        for prep in (CHEM, HPF):
            x, _, whiskers = bars[prep]
            sub = matched[matched["prep"] == prep].set_index(["tissue", "region_group"])
            np.testing.assert_allclose(x, [sub.loc[g, f"{column}_median"] for g in groups])
            np.testing.assert_allclose(whiskers, [(sub.loc[g, f"{column}_iqr_lo"],
                                                   sub.loc[g, f"{column}_iqr_hi"]) for g in groups])
        # Chemical is drawn above HPF in each group's row (the alt text says so).
        assert np.all(bars[CHEM][1] < bars[HPF][1]) and axes[k].yaxis_inverted()
    _told_apart_without_colour(figure, drawn["region_matched"])


def test_a_region_panel_without_any_group_says_so_in_every_panel(tmp_path, drawn):
    """No region group holds both preparations (a catalog without region groups): each metric's
    panel keeps its axis name and says there is nothing to show, as the delta matrix does, and
    no legend names dots that are not drawn."""
    from sitegen.render.figures import _region_panel
    from sitegen.schema import SUMMARY_COLUMNS

    figure = _region_panel(_matched().iloc[0:0], tmp_path)
    axes = drawn["region_matched"].axes
    for k in range(len(SUMMARY_COLUMNS)):
        assert [t.get_text() for t in axes[k].texts] == ["no matched region groups"], k
        assert axes[k].get_xlabel() and not axes[k].get_xticks().size
    assert all(ax.get_legend() is None for ax in axes)
    assert "for 0 matched region groups" in figure.alt


def _suite_stats(columns=None) -> pd.DataFrame:
    """Region-group rows for two groups of every suite panel metric, and a tissue row that is no
    region group."""
    from sitegen.render.figures import SUITE_PANEL

    rows = []
    for k, (column, _) in enumerate(columns or SUITE_PANEL):
        for g, group in enumerate(("lateral", "apical", "unplaced")):
            base = 100.0 * (k + 1) + 10.0 * g
            rows.append({"metric": "m", "column": column, "label": column,
                         "group_type": "region_group", "group_value": group,
                         "n_chem": 3 + g, "n_hpf": 2 + k % 2,
                         "chem_median": base, "chem_ci_lo": base - 2.0, "chem_ci_hi": base + 3.0,
                         "hpf_median": base + 5.0, "hpf_ci_lo": base + 4.0, "hpf_ci_hi": base + 9.0})
        rows.append({"metric": "m", "column": column, "label": column, "group_type": "tissue",
                     "group_value": "Liver", "n_chem": 9, "n_hpf": 9,
                     "chem_median": -1.0, "chem_ci_lo": -2.0, "chem_ci_hi": 0.0,
                     "hpf_median": -1.0, "hpf_ci_lo": -2.0, "hpf_ci_hi": 0.0})
    return pd.DataFrame(rows)


@pytest.mark.parametrize("scope,where", [("native", "at each crop's native voxel"),
                                         ("matched", "matched to one common voxel")])
def test_the_suite_panel_draws_region_groups_with_their_bootstrap_intervals(tmp_path, drawn,
                                                                            scope, where):
    """Nine panels on a 3 x 3 grid; only region-group rows (not a tissue row) as groups, in the
    other figures' order and labels (by tissue, "Tissue: group"; it used to sort them by name
    alone, mixing the tissues), a group no crop places last; each dot at its group's labelled
    place, at that prep's median, whiskers its interval; the image, the alt text and the title
    say which scope it is; the caption says 95 %."""
    from sitegen.render.figures import SUITE_PANEL, _suite_panel

    stats = _suite_stats()
    per_crop = pd.DataFrame({"crop": ["c1", "c2", "c3"], "tissue": ["Liver", "Kidney", "Kidney"],
                             "region_group": ["apical", "lateral", "lateral"]})
    figure = _suite_panel(stats, per_crop, tmp_path, scope)
    fig = drawn[f"suite_region_{scope}"]
    assert fig.axes[0].get_gridspec().ncols == 3 and fig.axes[0].get_gridspec().nrows == 3
    assert where in fig._suptitle.get_text() and where in figure.alt
    assert f"({scope})" in figure.title
    assert "95 % percentile-bootstrap intervals (computed exactly" in figure.caption
    assert "95 % bootstrap interval" in figure.alt
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_yticklabels()]
    # With each group's crop counts, the most any measure has (Chemical 3 + g; HPF 2 or 3).
    assert labels == ["Kidney: lateral (3/3)", "Liver: apical (4/3)", "unplaced (5/3)"]
    assert "crop counts (Chemical/HPF) beside its name" in figure.caption
    _told_apart_without_colour(figure, fig)
    names = dict(zip(labels, ["lateral", "apical", "unplaced"]))
    ticks = ax.get_yticks()
    for k, (column, _) in enumerate(SUITE_PANEL):
        bars = _errorbars(fig.axes[k])
        sub = stats[(stats["column"] == column) & (stats["group_type"] == "region_group")]
        sub = sub.set_index("group_value")
        for prep, name in ((CHEM, "chem"), (HPF, "hpf")):
            x, y, whiskers = bars[prep]
            assert len(x) == 3
            for xi, yi, (lo, hi) in zip(x, y, whiskers):
                group = names[labels[int(np.argmin(np.abs(ticks - yi)))]]
                assert xi == sub.at[group, f"{name}_median"], (column, prep, group)
                assert (lo, hi) == pytest.approx((sub.at[group, f"{name}_ci_lo"],
                                                  sub.at[group, f"{name}_ci_hi"]))


def test_both_scopes_put_each_measure_in_the_same_place_and_say_which_one_lacks(tmp_path,
                                                                                drawn):
    """A matched suite without the volume fractions (the study's imported one) keeps their
    panel's place, empty and saying so, so that each measure sits where the native figure has
    it, rather than every panel after it moving one place; the alt text names the empty
    panel, and so does the caption. The native figure, which has them all, says nothing of
    the kind."""
    from sitegen.render.figures import SUITE_PANEL, _draw_figures

    lacking = SUITE_PANEL[0]
    assert lacking[0] == "ecs_fraction"
    matched = _suite_stats([p for p in SUITE_PANEL if p != lacking])
    figures = {f.key: f for f in _draw_figures(
        _per_crop(), _matched(), _effects(), tmp_path,
        {"native": _suite_stats(), "matched": matched})}
    labels = {scope: [ax.get_xlabel() for ax in drawn[f"suite_region_{scope}"].axes]
              for scope in ("native", "matched")}
    assert labels["native"] == labels["matched"] == [label for _, label in SUITE_PANEL]
    empty = drawn["suite_region_matched"].axes[0]
    assert [t.get_text() for t in empty.texts] == ["this store holds\nno such values"]
    assert _errorbars(empty) == {}
    assert all(_errorbars(ax) for ax in drawn["suite_region_matched"].axes[1:])
    assert figures["suite_region_matched"].alt.endswith(
        f"The panel of {lacking[1]} is empty: this store holds no such values matched to one "
        "common voxel.")
    assert "is empty" not in figures["suite_region_native"].alt
    # The caption under the figure says it too, and why the panel is kept, to every reader.
    assert figures["suite_region_matched"].caption.endswith(
        f"The panel of {lacking[1]} is empty: this store holds no such values matched to one "
        "common voxel; it keeps its place, so that each measure stands where it does in the "
        "other scope's figure.")
    assert "is empty" not in figures["suite_region_native"].caption
    assert all(not ax.texts for ax in drawn["suite_region_native"].axes)


def test_a_suite_table_without_region_group_rows_adds_no_figure(tmp_path):
    """A scope whose table holds no region-group row of the panel's metrics gets no figure; the
    other three are drawn."""
    from sitegen.render.figures import render_figures

    stats = _suite_stats()
    stats = stats[stats["group_type"] != "region_group"]
    figures = render_figures(_per_crop(), _matched(), _effects(), tmp_path,
                             suite_stats={"native": stats})
    assert [f.key for f in figures] == ["strip", "cliffs_delta", "region_matched"]


def test_a_scope_is_never_served_the_cached_figure_of_another(tmp_path):
    """One suite table drawn as 'native' and then as 'matched' through one cache: the second is
    the matched figure, not the native one from the cache."""
    from sitegen.render.cache import RenderCache
    from sitegen.render.figures import render_figures

    cache = RenderCache(tmp_path / "cache")
    tables = (_per_crop(), _matched(), _effects())
    first = render_figures(*tables, tmp_path / "a", suite_stats={"native": _suite_stats()},
                           cache=cache)
    second = render_figures(*tables, tmp_path / "b", suite_stats={"matched": _suite_stats()},
                            cache=cache)
    assert first[-1].key == "suite_region_native"
    assert second[-1].key == "suite_region_matched"
    assert (tmp_path / "b" / "suite_region_matched.svg").is_file()


def test_a_cache_index_this_code_cannot_read_is_drawn_anew(tmp_path):
    """A cached figure index whose entries are not this code's Figure records (the digest held):
    the figures are drawn, not an error."""
    from sitegen.render.cache import RenderCache
    from sitegen.render.figures import render_figures

    class Stale(RenderCache):
        def get(self, key, names, count=True):
            if names == ["figures.json"]:
                return {"figures.json": json.dumps([{"key": "strip", "width_px": 3}]).encode()}
            return super().get(key, names, count=count)

    figures = render_figures(_per_crop(), _matched(), _effects(), tmp_path / "f",
                             cache=Stale(tmp_path / "cache"))
    assert [f.key for f in figures] == ["strip", "cliffs_delta", "region_matched"]
    assert all((tmp_path / "f" / Path(f.svg).name).is_file() for f in figures)


def test_an_unchanged_input_redraws_byte_identical_figures_without_a_date(tmp_path):
    """The module's promise: no date in the SVG metadata and fixed ids and jitter, so the same
    tables give the same bytes, SVG and PNG, on every build."""
    from sitegen.render.figures import render_figures

    tables = (_per_crop(), _matched(), _effects())
    one = render_figures(*tables, tmp_path / "one", suite_stats={"native": _suite_stats()})
    render_figures(*tables, tmp_path / "two", suite_stats={"native": _suite_stats()})
    assert len(one) >= 3, one   # the strip plots, the delta matrix and the suite's panel at least
    for fig in one:
        for path in (fig.svg, fig.png):
            name = Path(path).name
            a, b = (tmp_path / "one" / name).read_bytes(), (tmp_path / "two" / name).read_bytes()
            assert a == b, name
        assert b"<dc:date>" not in (tmp_path / "one" / Path(fig.svg).name).read_bytes()


def test_histograms_leave_out_dropped_vertices_and_count_the_rest(tmp_path):
    """A channel with some NaN (dropped) vertices is drawn from its finite ones and counted by
    them; a channel with none finite is left out; no finite value at all gives no figure."""
    from sitegen.render.figures import crop_histograms

    values = {"curvature": np.r_[np.linspace(-0.01, 0.01, 10), np.full(5, np.nan)],
              "protrusion": np.full(7, np.nan),
              "gap": np.linspace(16.0, 80.0, 20)}
    fig = crop_histograms(values, tmp_path, "crop9")
    assert "(H 10 vertices; g 20 vertices)" in fig.alt
    assert fig.svg == "crops/crop9-histograms.svg" and (tmp_path / "crop9-histograms.svg").is_file()
    assert crop_histograms({"curvature": np.full(3, np.nan)}, tmp_path, "crop8") is None


@pytest.mark.parametrize("channels, said", [
    (("curvature", "protrusion", "gap"),
     " The red line marks zero (H: a flat membrane; d: no protrusion or indentation), not a median."),
    (("curvature", "gap"), " The red line marks zero (H: a flat membrane), not a median."),
    (("gap",), None),
])
def test_the_histograms_red_line_is_drawn_at_zero_and_said_to_be(tmp_path, drawn, channels, said):
    """The red line in the H and d panels is zero, not the median a reader may take it for:
    the caption and the alt text say so, for the signed channels drawn; g has no such line."""
    from matplotlib.colors import to_hex

    from sitegen.render.figures import crop_histograms

    values = {c: np.linspace(-3.0, 5.0, 30) + (20.0 if c == "gap" else 0.0) for c in channels}
    fig = crop_histograms(values, tmp_path, "crop9")
    for text in (fig.caption, fig.alt):
        assert (said in text) if said else ("red line" not in text), text
    for ax, channel in zip(drawn["crop9-histograms"].axes, channels):
        red = [ln.get_xdata()[0] for ln in ax.get_lines() if to_hex(ln.get_color()) == "#c0392b"]
        assert red == ([] if channel == "gap" else [0.0]), channel


def test_histograms_from_the_cache_are_those_a_fresh_drawing_makes(tmp_path):
    """Drawn for one crop into a cache, the same values for another crop come from the cache:
    under that crop's name, in crops/, the SVG an SVG and the PNG a PNG, byte for byte what a
    drawing without the cache gives. The same values under another channel are no hit."""
    from sitegen.render.cache import RenderCache
    from sitegen.render.figures import crop_histograms

    a = np.linspace(0.5, 9.5, 50)
    cache = RenderCache(tmp_path / "cache")
    first = crop_histograms({"curvature": a}, tmp_path / "x", "c1", cache=cache)
    hit = crop_histograms({"curvature": a}, tmp_path / "x", "c2", cache=cache)
    assert cache.hits == 1
    assert (hit.svg, hit.png) == ("crops/c2-histograms.svg", "crops/c2-histograms.png")
    assert (hit.width, hit.height) == (first.width, first.height) and hit.width > 0
    crop_histograms({"curvature": a}, tmp_path / "fresh", "c2")
    for suffix in ("svg", "png"):
        assert (tmp_path / "x" / f"c2-histograms.{suffix}").read_bytes() == \
            (tmp_path / "fresh" / f"c2-histograms.{suffix}").read_bytes()
    assert (tmp_path / "x" / "c2-histograms.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The same numbers as the gap channel: another figure (its axis is g), drawn anew.
    other = crop_histograms({"gap": a}, tmp_path / "x", "c3", cache=cache)
    assert cache.hits == 1 and "g 50 vertices" in other.alt
    fresh_gap = crop_histograms({"gap": a}, tmp_path / "fresh", "c3")
    assert (tmp_path / "x" / "c3-histograms.svg").read_bytes() == \
        (tmp_path / "fresh" / "c3-histograms.svg").read_bytes()
    assert fresh_gap.svg == "crops/c3-histograms.svg"


# =============================================================================================
# Command line
# =============================================================================================

@pytest.fixture
def cfg(tmp_path):
    path = tmp_path / "sitegen.toml"
    path.write_text("")
    return path


@pytest.fixture
def calls(monkeypatch):
    """Replace build, serve, measure and run_check by recorders returning 0."""
    import sitegen.build
    import sitegen.check
    import sitegen.render.serve

    seen = {}

    def recorder(name, status=0):
        def record(*args, **kwargs):
            seen[name] = (args, kwargs)
            return status
        return record

    monkeypatch.setattr(sitegen.build, "build", recorder("build"))
    monkeypatch.setattr(sitegen.build, "measure", recorder("measure"))
    monkeypatch.setattr(sitegen.render.serve, "serve", recorder("serve"))
    monkeypatch.setattr(sitegen.check, "run_check", recorder("check"))
    return seen


def test_measure_runs_on_the_configuration_given_and_returns_its_status(cfg, calls, monkeypatch):
    """`sitegen measure` hands build.measure the configuration it was given (a path override
    included) and exits with its status."""
    import sitegen.build
    from sitegen.cli import main

    assert main(["measure", "--config", str(cfg), "--results", str(cfg.parent / "r")]) == 0
    (config,), _ = calls["measure"]
    assert config.source == cfg.resolve() and config.path("results") == cfg.parent / "r"
    monkeypatch.setattr(sitegen.build, "measure", lambda config: 1)
    assert main(["measure", "--config", str(cfg)]) == 1


def test_build_passes_its_options_through(cfg, calls):
    from sitegen.cli import main

    assert main(["build", "--config", str(cfg), "--crop", "crop1", "--crop", "crop7",
                 "--workers", "3", "--force"]) == 0
    kwargs = calls["build"][1]
    assert kwargs == {"render_only": False, "crops": ["crop1", "crop7"], "workers": 3,
                      "force": True, "scheduler": None}
    assert main(["build", "--config", str(cfg), "--scheduler", "tcp://127.0.0.1:8786"]) == 0
    assert calls["build"][1]["scheduler"] == "tcp://127.0.0.1:8786"
    assert calls["build"][1]["force"] is False


def test_serve_brings_the_store_up_to_date_without_rendering_and_serves_on_its_port(
        cfg, calls, monkeypatch):
    """serve's build renders nothing (serve renders the site for the address it serves at) and
    serve gets the --port asked for, 8000 by default (its help)."""
    import sitegen.cli
    from sitegen.cli import main

    assert main(["serve", "--config", str(cfg), "--port", "0", "--render-only"]) == 0
    assert calls["build"][1]["render_outputs"] is False
    assert calls["build"][1]["render_only"] is True
    assert calls["serve"][0][1] == 0
    monkeypatch.setattr(sitegen.cli, "_check_port", lambda port: None)
    assert main(["serve", "--config", str(cfg)]) == 0
    assert calls["serve"][0][1] == 8000


def test_serve_strict_counts_the_warnings_of_bringing_the_store_up_to_date(cfg, calls, capsys,
                                                                          monkeypatch):
    """serve --strict: the warnings logged while the store is brought up to date (before serve
    starts) are the first build's, which the open pages then show; without it, none."""
    import sitegen.build
    import sitegen.cli
    from sitegen.cli import main
    from sitegen.console import log, warnings_since

    monkeypatch.setattr(sitegen.build, "build",
                        lambda *a, **k: log("warning: analysis: crop1 was not seen"))
    monkeypatch.setattr(sitegen.cli, "_check_port", lambda port: None)
    assert main(["serve", "--config", str(cfg), "--strict"]) == 0
    kwargs = calls["serve"][1]
    assert kwargs["strict"] is True
    assert warnings_since(kwargs["warned_from"]) == ["warning: analysis: crop1 was not seen"]
    assert main(["serve", "--config", str(cfg)]) == 0
    assert calls["serve"][1]["strict"] is False


@pytest.mark.parametrize("port", ["65536", "-1", "70000"])
def test_a_port_outside_the_range_is_one_error_before_any_build(cfg, calls, capsys, port):
    from sitegen.cli import main

    assert main(["serve", "--config", str(cfg), "--port", port]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"sitegen serve: error: --port {port}: a port lies in 0..65535"]
    assert "build" not in calls


def test_the_highest_port_is_in_range(cfg, calls, capsys):
    from sitegen.cli import main

    main(["serve", "--config", str(cfg), "--port", "65535"])
    assert "a port lies in" not in capsys.readouterr().err


@pytest.mark.parametrize("verb,argv,suffix", [
    ("build", [], " (crops already analysed are in the store)"),
    ("serve", ["--port", "0"], " (crops already analysed are in the store)"),
    ("build", ["--render-only"], ""),   # it analyses none
    ("serve", ["--port", "0", "--render-only"], ""),
    ("check", [], ""),
    ("measure", [], "")])
def test_ctrl_c_is_exit_130_with_one_line(cfg, monkeypatch, capsys, verb, argv, suffix):
    """128 + SIGINT, and one line saying what is kept (crops, for the verbs that analyse)."""
    import sitegen.build
    import sitegen.check
    from sitegen.cli import main

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    for name in ("build", "measure"):
        monkeypatch.setattr(sitegen.build, name, interrupted)
    monkeypatch.setattr(sitegen.check, "run_check", interrupted)
    assert main([verb, "--config", str(cfg), *argv]) == 130
    assert capsys.readouterr().err.strip().splitlines() == [
        f"sitegen {verb}: interrupted; what was finished is kept{suffix}, and the next run goes "
        "on from there"]


def test_a_file_system_refusal_is_one_line_naming_the_path_and_exit_2(cfg, monkeypatch, capsys):
    import sitegen.build
    from sitegen.cli import main

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", "/data/results/crop1.json")

    monkeypatch.setattr(sitegen.build, "build", full)
    assert main(["build", "--config", str(cfg)]) == 2
    # In words, with what to do (cli.os_error_text); the path lies in none of the project's
    # folders, so none is named.
    assert capsys.readouterr().err.strip().splitlines() == [
        "sitegen build: error: /data/results/crop1.json: no space left on the device; free some "
        "space"]


def test_only_a_run_without_any_configuration_warns_of_the_defaults(tmp_path, monkeypatch, calls,
                                                                    capsys):
    """--config given, or a sitegen.toml in the folder: no warning; neither: the warning."""
    from sitegen.cli import main

    monkeypatch.chdir(tmp_path)
    other = tmp_path / "other.toml"
    other.write_text("")
    assert main(["check", "--config", str(other)]) == 0
    assert "no sitegen.toml" not in capsys.readouterr().err
    assert main(["check"]) == 0
    assert "no sitegen.toml in" in capsys.readouterr().err
    (tmp_path / "sitegen.toml").write_text("")
    assert main(["check"]) == 0
    assert "no sitegen.toml" not in capsys.readouterr().err


def test_check_and_measure_exit_with_their_own_status(cfg, monkeypatch):
    import sitegen.build
    import sitegen.check
    from sitegen.cli import main

    monkeypatch.setattr(sitegen.check, "run_check", lambda config, note="": 1)
    monkeypatch.setattr(sitegen.build, "measure", lambda config: 1)
    assert main(["check", "--config", str(cfg)]) == 1
    assert main(["measure", "--config", str(cfg)]) == 1


def test_paper_pdf_with_a_macro_prefix_is_refused_before_any_writing(tmp_path, monkeypatch, capsys):
    import sitegen.render.latexmk
    import sitegen.render.paper
    from sitegen.cli import main

    def never(*args, **kwargs):
        raise AssertionError("rendered or compiled")

    monkeypatch.setattr(sitegen.render.paper, "render_paper", never)
    monkeypatch.setattr(sitegen.render.latexmk, "compile_pdf", never)
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text('[paper]\nmacro_prefix = "Supp"\n')
    assert main(["paper", "--config", str(cfg), "--pdf"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("sitegen paper: error: --pdf compiles the methods section")
    assert "'Supp'" in err


def test_paper_passes_pdf_and_refuses_a_results_store_that_is_a_file(tmp_path, monkeypatch,
                                                                      capsys):
    import sitegen.cli
    from sitegen.cli import main

    cfg = tmp_path / "sitegen.toml"
    cfg.write_text("")
    seen = {}
    monkeypatch.setattr(sitegen.cli, "_paper", lambda config, *, pdf: seen.setdefault("pdf", pdf) and 0)
    assert main(["paper", "--config", str(cfg), "--pdf"]) == 0 and seen["pdf"] is True
    monkeypatch.undo()
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["paper", "--config", str(cfg), "--results", str(tmp_path / "notes.txt")]) == 2
    assert (f"sitegen paper: error: --results {tmp_path / 'notes.txt'}: it is a file, "
            "not a results store folder") in capsys.readouterr().err


def test_version(capsys):
    from sitegen import __version__
    from sitegen.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"sitegen {__version__}"


# =============================================================================================
# Phantoms
# =============================================================================================

def _points(ph):
    """Voxel-centre coordinates (local nm), computed here: (idx + 0.5) * voxel."""
    vox = np.asarray(ph.voxel_size_nm)
    z, y, x = ((np.arange(ph.shape[i]) + 0.5) * vox[i] for i in range(3))
    return np.meshgrid(z, y, x, indexing="ij")


def _assert_labels(ph, cell1, cell2=None):
    expected = np.where(cell1, 1, 0)
    if cell2 is not None:
        expected = np.where(cell2 & ~cell1, 2, expected)
    np.testing.assert_array_equal(ph.cells, expected)
    np.testing.assert_array_equal(ph.ecs, expected == 0)


@pytest.mark.parametrize("vox", [16.0, (16.0, 12.0, 8.0)])
def test_sphere_is_the_ball_of_its_radius_about_a_centre_within_half_a_voxel_of_the_middle(vox):
    ph = _make("sphere", radius_nm=96.0, margin_nm=32.0, voxel_nm=vox, seed=3)
    z, y, x = _points(ph)
    c = np.asarray(ph.truth["centre_nm"])
    _assert_labels(ph, (z - c[0]) ** 2 + (y - c[1]) ** 2 + (x - c[2]) ** 2 <= 96.0 ** 2)
    middle = np.asarray(ph.shape) * np.asarray(ph.voxel_size_nm) / 2
    assert np.all(np.abs(c - middle) <= np.asarray(ph.voxel_size_nm) / 2)
    assert np.any(c != middle)                                   # jittered by default
    assert ph.truth["mean_curvature"] == pytest.approx(1 / 96.0)
    plain = _make("sphere", radius_nm=96.0, margin_nm=32.0, voxel_nm=vox, seed=3, jitter=False)
    assert plain.truth["centre_nm"] == pytest.approx(list(middle), abs=0)


def _make(name, **params):
    from sitegen.phantoms import make

    return make(name, **params)


def test_cylinder_runs_along_x_for_its_length():
    ph = _make("cylinder", radius_nm=40.0, length_nm=160.0, margin_nm=24.0, voxel_nm=8.0, seed=1)
    assert ph.shape[2] * 8.0 == 160.0 and ph.shape[0] == ph.shape[1] == 16
    z, y, x = _points(ph)
    a = ph.truth["axis_nm"]
    _assert_labels(ph, np.broadcast_to((z - a[0]) ** 2 + (y - a[1]) ** 2 <= 40.0 ** 2, ph.shape))
    assert ph.truth["mean_curvature"] == pytest.approx(1 / 80.0)


def test_torus_and_ellipsoid_follow_their_definitions():
    """Torus: ring of radius R in the y-x plane, tube r. Ellipsoid: semi-axes along z, y, x."""
    t = _make("torus", major_nm=96.0, minor_nm=32.0, margin_nm=16.0, voxel_nm=8.0, seed=2)
    z, y, x = _points(t)
    c = t.truth["centre_nm"]
    rho = np.hypot(y - c[1], x - c[2])
    _assert_labels(t, (rho - 96.0) ** 2 + (z - c[0]) ** 2 <= 32.0 ** 2)
    e = _make("ellipsoid", semi_axes_nm=(80.0, 56.0, 32.0), margin_nm=16.0, voxel_nm=8.0, seed=4)
    assert e.shape == (24, 18, 12)     # 2 (a + margin) / voxel along each axis
    z, y, x = _points(e)
    c = e.truth["centre_nm"]
    _assert_labels(e, ((z - c[0]) / 80) ** 2 + ((y - c[1]) / 56) ** 2 + ((x - c[2]) / 32) ** 2 <= 1)


def test_slabs_are_two_cells_of_their_thickness_across_the_gap():
    ph = _make("slabs", gap_nm=32.0, thickness_nm=64.0, width_nm=48.0, voxel_nm=8.0)
    assert ph.shape == (20, 6, 6)
    z = (np.arange(20) + 0.5) * 8.0
    profile = ph.cells[:, 0, 0]
    np.testing.assert_array_equal(profile, np.where(z < 64, 1, np.where(z < 96, 0, 2)))
    assert (ph.cells == ph.cells[:, :1, :1]).all()
    lone = _make("slabs", gap_nm=32.0, thickness_nm=64.0, width_nm=48.0, voxel_nm=8.0, lone=True)
    np.testing.assert_array_equal(lone.cells[:, 0, 0], np.where(z < 64, 1, 0))


def test_dome_is_a_spherical_cap_of_its_base_radius_and_height():
    """Cap of base radius a and height h on the membrane z = T: its sphere's radius is
    R_s = (a^2 + h^2) / (2 h) (the docstring), its centre R_s below the apex at z = T + h."""
    a, h, T, W, above = 96.0, 48.0, 64.0, 320.0, 96.0
    ph = _make("dome", height_nm=h, base_radius_nm=a, thickness_nm=T, width_nm=W, above_nm=above,
               voxel_nm=8.0)
    rs = (a * a + h * h) / (2 * h)
    assert ph.truth["cap_radius_nm"] == pytest.approx(rs)
    assert ph.truth["apex_nm"] == pytest.approx([T + h, W / 2, W / 2])
    z, y, x = _points(ph)
    cap = (z - (T + h - rs)) ** 2 + (y - W / 2) ** 2 + (x - W / 2) ** 2 <= rs ** 2
    _assert_labels(ph, (z < T) | (cap & (z >= T)))
    # Just above the membrane (the voxel centres at T + 4) the bump is a disc of radius about a.
    layer = int(T // 8)
    area = ph.cells[layer].sum() * 64.0
    radius = np.sqrt(rs ** 2 - (T + 4.0 - (T + h - rs)) ** 2)
    assert radius == pytest.approx(a, rel=0.05)
    assert np.sqrt(area / np.pi) == pytest.approx(radius, rel=0.05)


def test_dimple_is_carved_to_its_depth():
    R, depth, T = 80.0, 40.0, 96.0
    ph = _make("dimple", radius_nm=R, depth_nm=depth, thickness_nm=T, width_nm=256.0,
               above_nm=64.0, voxel_nm=8.0)
    assert ph.truth["centre_nm"][0] == pytest.approx(T + R - depth)
    assert ph.truth["mean_curvature"] == pytest.approx(-1 / R)
    z, y, x = _points(ph)
    hole = (z - (T + R - depth)) ** 2 + (y - 128.0) ** 2 + (x - 128.0) ** 2 <= R ** 2
    _assert_labels(ph, (z < T) & ~hole)
    # The deepest ECS voxel of the dimple lies within a voxel of T - depth.
    column = ph.cells[:, 16, 16]
    assert (T - depth) - 8 <= (np.argmax(column == 0)) * 8 <= T - depth + 8


def test_wavy_slab_is_a_cosine_over_whole_wavelengths_and_refuses_an_amplitude_past_its_slab():
    A, lam, T = 16.0, 64.0, 48.0
    ph = _make("wavy_slab", amplitude_nm=A, wavelength_nm=lam, thickness_nm=T, width_nm=150.0,
               above_nm=32.0, voxel_nm=8.0)
    assert ph.truth["periods"] == 3 and ph.shape[2] * 8.0 == 3 * lam   # 150 rounded up
    z, y, x = _points(ph)
    _assert_labels(ph, z < T + A * np.cos(2 * np.pi * x / lam))
    with pytest.raises(PhantomError, match="amplitude_nm"):
        _make("wavy_slab", amplitude_nm=T + 1.0, thickness_nm=T, voxel_nm=8.0)


def test_sphere_above_slab_gap_is_from_the_balls_lowest_point_to_the_membrane():
    R, gap, T = 48.0, 32.0, 48.0
    shift = (5.0, -3.0, 2.0)
    ph = _make("sphere_above_slab", radius_nm=R, gap_nm=gap, thickness_nm=T, width_nm=160.0,
               above_nm=32.0, shift_nm=shift, voxel_nm=8.0)
    c = np.asarray(ph.truth["centre_nm"])
    assert c == pytest.approx([T + gap + R + shift[0], 80.0 + shift[1], 80.0 + shift[2]])
    assert ph.truth["gap_nm"] == pytest.approx((c[0] - R) - T)
    z, y, x = _points(ph)
    ball = (z - c[0]) ** 2 + (y - c[1]) ** 2 + (x - c[2]) ** 2 <= R ** 2
    _assert_labels(ph, ball, np.broadcast_to(z < T, ph.shape))


def test_tilted_slab_normal_is_tilted_from_z_by_degrees_with_the_cell_below():
    tilt, azimuth = 30.0, 60.0
    ph = _make("tilted_slab", tilt_deg=tilt, azimuth_deg=azimuth, size_nm=128.0, voxel_nm=8.0, seed=5)
    t, a = np.radians(tilt), np.radians(azimuth)
    n = np.array([np.cos(t), np.sin(t) * np.cos(a), np.sin(t) * np.sin(a)])
    assert ph.truth["normal"] == pytest.approx(list(n))
    z, y, x = _points(ph)
    c = ph.truth["centre_nm"]
    _assert_labels(ph, (z - c[0]) * n[0] + (y - c[1]) * n[1] + (x - c[2]) * n[2] < 0)
    assert ph.cells[0, 8, 8] == 1 and ph.cells[-1, 8, 8] == 0


def test_microvilli_stand_on_their_lattice_to_their_length_under_the_opposite_cell():
    R, L, S, base, lumen, W = 16.0, 64.0, 64.0, 32.0, 96.0, 200.0
    ph = _make("microvilli", radius_nm=R, length_nm=L, spacing_nm=S, base_nm=base, lumen_nm=lumen,
               width_nm=W, voxel_nm=8.0)
    axes = np.asarray(ph.truth["axes_yx_nm"])
    n = int((ph.shape[1] * 8.0) // S)                 # 200 nm -> 25 voxels, 3 villi a side
    assert n == 3 and len(axes) == n * n
    pitch = ph.shape[1] * 8.0 / n
    assert np.allclose(np.unique(np.round(axes[:, 0], 6)), (np.arange(n) + 0.5) * pitch)
    z = (np.arange(ph.shape[0]) + 0.5) * 8.0
    # Each villus's topmost voxel lies within a voxel of the tip, base + length.
    j = int(axes[0][0] // 8.0)
    top = z[np.nonzero(ph.cells[:, j, j] == 1)[0].max()]
    assert base + L - 8.0 <= top <= base + L
    # The opposite cell fills everything from base + lumen up.
    np.testing.assert_array_equal(ph.cells[:, 0, 0] == 2, z >= base + lumen)
    with pytest.raises(PhantomError, match="length_nm"):
        _make("microvilli", radius_nm=R, length_nm=R - 1.0, voxel_nm=8.0)


@pytest.mark.parametrize("contact", [-48.0, 40.0])
def test_sphere_contact_presses_the_ball_into_the_cell_below_its_plane(contact):
    R = 96.0
    ph = _make("sphere_contact", radius_nm=R, contact_nm=contact, margin_nm=32.0, voxel_nm=16.0,
               seed=1)
    assert ph.truth["ecs_area_frac"] == pytest.approx((R - contact) / (2 * R))
    z, y, x = _points(ph)
    c = ph.truth["centre_nm"]
    ball = (z - c[0]) ** 2 + (y - c[1]) ** 2 + (x - c[2]) ** 2 <= R ** 2
    _assert_labels(ph, ball, np.broadcast_to(z < c[0] + contact, ph.shape))


@pytest.mark.parametrize("contact", [96.0, -96.0])
def test_a_contact_plane_at_the_balls_pole_is_refused(contact):
    with pytest.raises(PhantomError, match="contact_nm"):
        _make("sphere_contact", radius_nm=96.0, contact_nm=contact, voxel_nm=16.0)


def test_packed_cells_spread_their_seeds_over_the_crop_and_draw_gaps_about_their_median():
    """Seeds uniform over the crop (mean about half its extent); pair gaps log-normal about the
    median gap_nm (276 pairs of 24 cells: the sample median within 10 %); gap_log_sd = 0 gives
    the gap everywhere; fewer than two cells is refused."""
    ph = _make("packed_cells", n_cells=24, size_nm=(64.0, 96.0, 128.0), voxel_nm=(8.0, 8.0, 16.0),
               gap_nm=20.0, gap_log_sd=0.4, seed=3)
    seeds = np.asarray(ph.truth["seeds_nm"])
    extent = np.array([64.0, 96.0, 128.0])
    assert np.all((seeds >= 0) & (seeds <= extent))
    assert np.all(np.abs(seeds.mean(axis=0) / extent - 0.5) < 0.15)
    widths = np.array(list(ph.truth["pair_gap_nm"].values()))
    assert len(widths) == 24 * 23 // 2
    assert np.median(widths) == pytest.approx(20.0, rel=0.10)
    flat = _make("packed_cells", n_cells=5, size_nm=64.0, voxel_nm=16.0, gap_nm=20.0,
                 gap_log_sd=0.0, seed=1)
    assert set(flat.truth["pair_gap_nm"].values()) == {20.0}
    with pytest.raises(PhantomError, match="n_cells must be >= 2"):
        _make("packed_cells", n_cells=1, size_nm=64.0, voxel_nm=16.0)


def test_a_crops_extent_is_the_nearest_whole_number_of_voxels():
    """110 nm at 16 nm voxels: 6.9 voxels, written as 7 (112 nm, within half a voxel)."""
    ph = _make("slabs", gap_nm=32.0, thickness_nm=64.0, width_nm=110.0, voxel_nm=16.0)
    assert ph.shape[1:] == (7, 7)


def test_the_crop_corner_is_a_seed_dependent_whole_number_of_voxels_per_axis():
    vox = (8.0, 6.0, 4.0)
    a = _make("slabs", gap_nm=32.0, thickness_nm=64.0, width_nm=96.0, voxel_nm=vox, seed=1)
    b = _make("slabs", gap_nm=32.0, thickness_nm=64.0, width_nm=96.0, voxel_nm=vox, seed=2)
    for ph in (a, b):
        steps = np.asarray(ph.offset_nm) / np.asarray(vox)
        assert np.all(steps == np.round(steps)) and np.all(steps > 0)
        assert ph.translation_nm == pytest.approx(list(np.asarray(ph.offset_nm) + np.asarray(vox) / 2))
    assert a.offset_nm != b.offset_nm


@pytest.mark.parametrize("voxel", [0.0, (8.0, 8.0), (8.0, 0.0, 8.0)])
def test_a_bad_voxel_size_given_to_make_is_a_phantom_error(voxel):
    with pytest.raises(PhantomError, match="voxel_nm must be a positive number or three"):
        _make("sphere", voxel_nm=voxel)


def test_make_names_an_unknown_parameter():
    with pytest.raises(PhantomError, match=r"'sphere' has no parameter\(s\) radius"):
        _make("sphere", radius=3)


def test_a_phantom_records_every_parameter_with_its_default():
    from sitegen.phantoms import RECIPES

    ph = _make("sphere", radius_nm=96.0)
    defaults = {k: p.default for k, p in inspect.signature(RECIPES["sphere"]).parameters.items()}
    assert ph.params == dict(defaults, radius_nm=96.0)


@pytest.mark.parametrize("query,message", [
    ("phantom:slabs?thickness_nm=0", "thickness_nm must be positive, got 0.0"),
    ("phantom:slabs?width_nm=-5", "width_nm must be positive, got -5.0"),
    ("phantom:sphere?seed=1.5", "parameter 'seed' has a bad value '1.5'"),
    ("phantom:sphere?ngff=0.5", "OME-NGFF 0.5 is defined on zarr v3 only"),
])
def test_more_bad_source_strings_are_refused_when_read(query, message):
    from sitegen.phantoms import parse_source

    with pytest.raises(PhantomError, match=re.escape(message)):
        parse_source(query)


def test_a_boolean_source_parameter_reads_0_and_1():
    from sitegen.phantoms import parse_source

    assert parse_source("phantom:sphere?jitter=0")[1] == {"jitter": False}
    assert parse_source("phantom:sphere?jitter=1")[1] == {"jitter": True}


def test_written_arrays_state_their_encoding_and_absent_count(tmp_path):
    """Instance arrays name only their background, a semantic class also its 'present' value;
    complement_counts gives the number of absent (0) voxels of each level."""
    import zarr

    from sitegen.phantoms import write_crop

    ph = _make("slabs", gap_nm=32.0, thickness_nm=64.0, width_nm=48.0, voxel_nm=8.0)
    path = write_crop(ph, tmp_path, dataset="ds", crop="crop1")
    group = zarr.open_group(str(path), mode="r")
    for name, data, encoding in (("cell", ph.cells, {"absent": 0}),
                                 ("ecs", ph.ecs, {"absent": 0, "present": 1})):
        for lvl, f in ((0, 1), (1, 2)):
            arr = group[name][f"s{lvl}"]
            ann = arr.attrs["cellmap"]["annotation"]
            assert ann["annotation_type"]["encoding"] == encoding
            level = np.asarray(data)[::f, ::f, ::f]
            np.testing.assert_array_equal(arr[...], level.astype(arr.dtype))
            assert ann["complement_counts"] == {"absent": int((level == 0).sum())}


def test_materialize_reuses_a_current_copy_and_rewrites_for_other_options_or_code(
        tmp_path, monkeypatch):
    from sitegen.phantoms import layout

    source = "phantom:slabs?gap_nm=32&thickness_nm=64&width_nm=48&voxel_nm=8"
    path = layout.materialize(source, tmp_path, dataset="ds", crop="crop1")
    marker = path / "mine.txt"
    marker.write_text("x")        # gone when the crop is written again
    assert layout.materialize(source, tmp_path, dataset="ds", crop="crop1") == path
    assert marker.exists()
    layout.materialize(source + "&zarr_format=3", tmp_path, dataset="ds", crop="crop1")
    assert not marker.exists() and (path / "zarr.json").is_file()
    marker.write_text("x")
    monkeypatch.setattr(layout, "generator_hash", lambda: "another-generator")
    layout.materialize(source + "&zarr_format=3", tmp_path, dataset="ds", crop="crop1")
    assert not marker.exists()


def test_suite_groups_place_a_shared_region_name_in_each_of_its_tissues():
    """Where two tissues share a region name the suite table names each "region (Tissue)":
    the figure places each under its own tissue, labelled as the other figures label it."""
    from sitegen.render.figures import _suite_groups

    regions = pd.DataFrame({"group_value": ["lateral (Liver)", "hilum", "lateral (Kidney)"]})
    per_crop = pd.DataFrame({"tissue": ["Liver", "Kidney", "Liver", None],
                             "region_group": ["lateral", "lateral", "hilum", "hilum"]})
    assert _suite_groups(regions, per_crop) == (
        ["lateral (Kidney)", "hilum", "lateral (Liver)"],
        ["Kidney: lateral", "Liver: hilum", "Liver: lateral"])


def _label_gaps(ax) -> list[float]:
    """Pixels between the value axis's adjacent tick labels, as drawn."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(ax.figure)   # the figure was saved and closed: draw it anew
    canvas.draw()
    renderer = canvas.get_renderer()
    boxes = sorted((t.get_window_extent(renderer) for t in ax.get_xticklabels()
                    if t.get_visible() and t.get_text()), key=lambda b: b.x0)
    return [b.x0 - a.x1 for a, b in zip(boxes, boxes[1:])]


def test_the_panels_value_axes_carry_few_labels_that_do_not_touch(tmp_path, drawn):
    """The study's |H| panel showed seven labels 0.002 ... 0.008 nearly edge to edge: each
    panel of the region-matched and suite figures now has at most six, with room between."""
    from sitegen.render.figures import _region_panel, _suite_panel

    matched = _matched()
    for column in [c for c in matched.columns if c.endswith("_median")]:
        # Four-decimal values spread as the study's |H| medians are (0.0016 to 0.0078).
        lo, hi = matched[column].min(), matched[column].max()
        scale = (0.0078 - 0.0016) / (hi - lo) if hi > lo else 1.0
        for suffix in ("_median", "_iqr_lo", "_iqr_hi"):
            base = column[:-len("_median")] + suffix
            if base in matched:
                matched[base] = 0.0016 + (matched[base] - lo) * scale
    _region_panel(matched, tmp_path)
    stats = _suite_stats()
    for col in ("chem_median", "chem_ci_lo", "chem_ci_hi", "hpf_median", "hpf_ci_lo", "hpf_ci_hi"):
        stats[col] = stats[col] * 1e-5
    _suite_panel(stats, pd.DataFrame(), tmp_path, "native")
    for key in ("region_matched", "suite_region_native"):
        axes = [ax for ax in drawn[key].axes if ax.get_visible() and ax.axison]
        assert len(axes) >= 6, key
        for ax in axes:
            lo, hi = sorted(ax.get_xlim())
            ticks = [t for t in ax.get_xticks() if lo <= t <= hi]
            assert 2 <= len(ticks) <= 6, (key, ax.get_xlabel(), ticks)
            assert all(gap > 4 for gap in _label_gaps(ax)), (key, ax.get_xlabel(), _label_gaps(ax))


# Added after a mutation review of the session's changes (see the commit).
# Kill f5 and f6 (a caption's new definition dropped): the region panel's caption defines
# bd-clip, the suite panel's what the convex share counts.

def test_the_region_and_suite_captions_define_bd_clip_and_the_convex_share(tmp_path):
    import pandas as pd

    from sitegen.render.figures import _region_panel, _suite_panel

    region = _region_panel(_matched(), tmp_path)
    assert region.caption.endswith(
        "bd-clip is the share of a patch's vertices dropped from the gap channel because the "
        "nearest other cell may lie outside the crop.")
    per_crop = pd.DataFrame({"crop": ["c1", "c2", "c3"], "tissue": ["Liver", "Kidney", "Kidney"],
                             "region_group": ["apical", "lateral", "lateral"]})
    suite = _suite_panel(_suite_stats(), per_crop, tmp_path, "native")
    assert suite.caption.endswith(
        "The convex share counts the membrane's vertices whose H exceeds the suite's flat cut "
        "(Methods, section 10). The numbers, with the p-values, are in the per-region-group "
        "tables of the Wider suite page.")
