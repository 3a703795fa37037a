"""The site's figures (matplotlib; SVG for the page, PNG for download), each with alt text.

* ``strip``: per tissue, one dot per crop, Chemical against Rapid HPF, of signed median
  curvature, median |d| and the protrusion share (SPEC section 2).
* ``cliffs_delta``: the Cliff's delta matrix, matched region groups by metric, warm = Chemical
  higher, each cell annotated with delta and its 95% interval.
* ``region_matched``: per matched region group, the Chemical and HPF medians with their
  interquartile ranges, one panel per summarised metric.
* ``suite_region_native`` and ``suite_region_matched``: the wider metric suite across region
  groups, at native resolution and resolution-matched, one panel per metric: each prep's median
  with its 95% percentile-bootstrap interval, computed exactly (drawn where the store has the
  suite).

Every number drawn as text goes through :func:`sitegen.render.format.fmt`. Output is made
reproducible (no date in the SVG metadata, a fixed hash salt) so an unchanged store rebuilds
byte-identical figures.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")  # no display here; must precede pyplot
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from sitegen.render.cache import RenderCache, cache_key  # noqa: E402
from sitegen.render.format import fmt, kind_of  # noqa: E402
from sitegen.render.quantities import and_list  # noqa: E402
from sitegen.schema import PER_CROP_COLUMNS, SUMMARY_COLUMNS  # noqa: E402
from sitegen.stats import CONFIDENCE, PREP_CHEMICAL, PREP_HPF  # noqa: E402
from sitegen.suite_stats import MIN_N  # noqa: E402

__all__ = ["Figure", "render_figures", "PREP_COLOURS"]

matplotlib.rcParams["svg.hashsalt"] = "sitegen"
PREP_COLOURS = {PREP_CHEMICAL: "#c0392b", PREP_HPF: "#2471a3"}
#: The two reds and blues are alike in lightness (1.03:1): printed in grey, or to a reader who
#: cannot tell red from blue, a dot-and-whisker pair is told apart by its marker (and by its
#: place: Chemical is the upper of each pair).
PREP_MARKERS = {PREP_CHEMICAL: "o", PREP_HPF: "s"}
PREP_KEY = "red circles Chemical, blue squares Rapid HPF, Chemical the upper of each pair"

STRIP_METRICS = (
    ("curvature_p50_nm-1", "median signed H (1/nm)"),
    ("abs_deviation_p50_nm", "median |d| (nm)"),
    ("frac_protrusion", "protrusion share (d > 0)"),
)
METRIC_LABELS = {
    "abs_curvature_p50_nm-1": "|H| (1/nm)",
    "abs_deviation_p50_nm": "|d| (nm)",
    "gap_p50_nm": "g (nm)",
    "frac_convex": "convex share (H > 0)",
    "frac_protrusion": "protrusion share (d > 0)",
    "gap_bounded_frac": "bd-clip",
}


@dataclass(frozen=True)
class Figure:
    """One rendered figure: its key, title, alt text and site paths of the SVG and the PNG."""

    key: str
    title: str
    alt: str
    caption: str
    svg: str
    png: str
    #: The SVG's own size in CSS pixels, written on the page's <img> so that the page lays out
    #: before the image arrives (no shift as lazy images load); 0 where it is unknown.
    width: int = 0
    height: int = 0


_SVG_SIZE = re.compile(rb'<svg\b[^>]*?\swidth="([0-9.]+)pt"[^>]*?\sheight="([0-9.]+)pt"')


def svg_size(path: Path) -> tuple[int, int]:
    """(width, height) in CSS pixels of a matplotlib SVG (its root's size in points, 96 px per
    72 pt), or (0, 0) for an SVG that does not state its size so."""
    with open(path, "rb") as f:
        head = f.read(4096)
    m = _SVG_SIZE.search(head)
    if m is None:
        return 0, 0
    return tuple(round(float(v) * 96 / 72) for v in m.groups())  # type: ignore[return-value]


def _few_ticks(ax) -> None:
    """Five intervals at most (six labels) on a panel's value axis: matplotlib's own choice put
    seven four-decimal labels ("0.002 0.003 ... 0.008") edge to edge under a panel a third of
    the figure wide."""
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10]))


def _sized(fig: Figure, out_dir: Path) -> Figure:
    width, height = svg_size(out_dir / Path(fig.svg).name)
    return dataclasses.replace(fig, width=width, height=height)


def _save(fig, out_dir: Path, key: str, prefix: str = "figures") -> tuple[str, str]:
    out_dir.mkdir(parents=True, exist_ok=True)
    # The tight box is measured once, for both files: bbox_inches="tight" draws the figure an
    # extra time per file to measure it (a quarter of a crop's histograms' time).
    box = fig.get_tightbbox(fig.canvas.get_renderer()).padded(plt.rcParams["savefig.pad_inches"])
    fig.savefig(out_dir / f"{key}.svg", metadata={"Date": None}, bbox_inches=box)
    fig.savefig(out_dir / f"{key}.png", dpi=130, metadata={"Software": None}, bbox_inches=box)
    plt.close(fig)
    return f"{prefix}/{key}.svg", f"{prefix}/{key}.png"


#: How far a strip plot's dots spread on either side of their preparation's place (x = 0, 1).
STRIP_HALF_WIDTH = 0.12


def strip_offsets(crops: Sequence[str], half_width: float = STRIP_HALF_WIDTH) -> np.ndarray:
    """x offsets of one preparation's dots in a strip panel, one per crop: spread evenly over
    [-half_width, +half_width] in the order of the crops' names. A crop so keeps its place in
    every row of its tissue's column (a reader can follow it from metric to metric), and the
    figure does not depend on the order of the store's rows."""
    n = len(crops)
    if n < 2:
        return np.zeros(n)
    rank = np.argsort(np.argsort(np.asarray(crops, dtype=str), kind="stable"), kind="stable")
    return -half_width + 2.0 * half_width * rank / (n - 1)


def _strip(per_crop: pd.DataFrame, out_dir: Path) -> Figure:
    from sitegen.stats import one_prep_group_crops

    tissues = sorted(set(per_crop["tissue"]))
    # A crop of a region group imaged with one preparation only is drawn hollow: such crops
    # move one side of their tissue's column (the study's Liver Chemical |d|, 3.18 nm with its
    # three Space of Disse crops, is 1.46 nm without them, against 1.44 nm after HPF).
    lone = set(one_prep_group_crops(per_crop))
    # One y-axis per row: side by side, the tissues' columns compare at a glance.
    fig, axes = plt.subplots(len(STRIP_METRICS), len(tissues), squeeze=False, sharey="row",
                             figsize=(2.2 * len(tissues) + 1, 2.1 * len(STRIP_METRICS)))
    for col, tissue in enumerate(tissues):
        sub = per_crop[per_crop["tissue"] == tissue]
        for row, (column, label) in enumerate(STRIP_METRICS):
            ax = axes[row][col]
            for i, prep in enumerate((PREP_CHEMICAL, PREP_HPF)):
                group = sub[sub["prep"] == prep]
                names = group["crop"].astype(str).tolist()
                offsets = strip_offsets(names)
                values = group[column].to_numpy(dtype=float)
                finite = np.isfinite(values)
                hollow = np.array([name in lone for name in names], dtype=bool)
                for mask, face in ((finite & ~hollow, PREP_COLOURS[prep]),
                                   (finite & hollow, "none")):
                    if mask.any():
                        ax.plot(i + offsets[mask], values[mask], "o", ms=4, alpha=0.8,
                                color=PREP_COLOURS[prep], markerfacecolor=face)
                values = values[finite]
                if len(values):
                    ax.hlines(np.median(values), i - 0.25, i + 0.25, color="k", lw=1.2)
            if column.startswith("curvature"):
                ax.axhline(0.0, color="0.6", lw=0.6, ls=":")
            elif column == "frac_protrusion":
                # One half: as many vertices out as in. The row's dots are read against it, and
                # a little room above and below keeps those at the ends off the frame.
                ax.axhline(0.5, color="0.6", lw=0.6, ls=":")
                ax.margins(y=0.12)
            ax.set_xticks([0, 1], ["Chem", "HPF"])
            ax.set_xlim(-0.6, 1.6)
            if row == 0:
                ax.set_title(tissue)
            if col == 0:
                ax.set_ylabel(label)
    fig.tight_layout()
    svg, png = _save(fig, out_dir, "strip")
    counts = ", ".join(
        f"{t} {fmt(int(((per_crop['tissue'] == t) & (per_crop['prep'] == PREP_CHEMICAL)).sum()), 'count')}"
        f" Chemical / {fmt(int(((per_crop['tissue'] == t) & (per_crop['prep'] == PREP_HPF)).sum()), 'count')}"
        " HPF" for t in tissues)
    hollow_words = ""
    if lone:
        groups = sorted({(str(t), str(g)) for t, g, c in zip(
            per_crop["tissue"], per_crop["region_group"], per_crop["crop"].astype(str))
            if c in lone})
        hollow_words = ("Hollow dots are the crops of region groups imaged with one preparation "
                        "only (" + and_list([f"{t} {g}" for t, g in groups]) + "). ")
    alt = ("Strip plots, one column per tissue and one row per metric (median signed curvature H, "
           "median |d|, protrusion share); each dot is one crop, red Chemical, blue Rapid HPF, "
           "black bars the medians, dotted lines at H = 0 and at a protrusion share of one half. "
           f"{hollow_words}Crops per tissue: {counts}.")
    return Figure("strip", "Per-crop values by tissue and preparation", alt,
                  "One dot per crop, at the same place in each row; black bars are medians "
                  "across crops. The three rows: "
                  "signed curvature (the median H; convex > 0, so convex and concave parts "
                  "of a patch offset each other, while the tables report |H|), the median |d| "
                  "(how far the membrane departs from itself smoothed, which the study plots as "
                  "roughness; not the wider suite's RMS roughness) and the protrusion share "
                  "(the share of vertices with d > 0, its dotted line at one half; the "
                  "smoothing shrinks a convex membrane, which lifts d there, so on a mostly "
                  "convex patch this share is above one half without any protrusion). A column pools its tissue's region "
                  "groups, so a region imaged with one preparation only moves one side of it; "
                  "the region-matched panel holds the region fixed. "
                  f"{hollow_words}Crops per tissue: {counts}.", svg, png)


def _delta_matrix(effects: pd.DataFrame, out_dir: Path) -> Figure:
    metrics = list(dict.fromkeys(effects["metric"])) or ["H", "d", "g"]
    groups = list(dict.fromkeys(zip(effects["tissue"], effects["region_group"])))
    grid = np.full((max(len(groups), 1), len(metrics)), np.nan)
    # Each group's crop counts (Chemical/HPF), as the region-matched figure gives them.
    counts = {(r["tissue"], r["region_group"]): f"{fmt(int(r['n_chem']), 'count')}/"
              f"{fmt(int(r['n_hpf']), 'count')}" for _, r in effects.iterrows()}
    fig, ax = plt.subplots(figsize=(1.9 * len(metrics) + 3.6, 0.62 * max(len(groups), 1) + 1.4))
    for _, row in effects.iterrows():
        i = groups.index((row["tissue"], row["region_group"]))
        j = metrics.index(row["metric"])
        # With one crop on a side there is no spread to resample: the cell is drawn grey, not in
        # a saturated colour that would look like a strong effect.
        single = min(int(row["n_chem"]), int(row["n_hpf"])) < 2
        if not single:
            grid[i, j] = row["cliffs_delta"]
        # The score interval: the bootstrap's collapses to a point when the preps do not overlap.
        lo_key, hi_key = ("score95_lo", "score95_hi") if "score95_lo" in row else ("ci95_lo", "ci95_hi")
        interval = (f"[{fmt(row[lo_key], 'delta')}, {fmt(row[hi_key], 'delta')}]"
                    if np.isfinite(row[lo_key]) and np.isfinite(row[hi_key])
                    else "(n = 1 on a side)")   # which side, the row label's counts say
        text = f"{fmt(row['cliffs_delta'], 'delta')}\n{interval}"
        # And its exact p, so that a saturated cell of two crops a side (delta -1, p 1/3) does
        # not read as a strong finding by its colour alone.
        p = row.get("mann_whitney_p", np.nan)
        if not single and np.isfinite(p):
            text += f"\np = {fmt(p, 'pvalue')}"
        ax.text(j, i, text, ha="center", va="center", fontsize=9.5,
                color="white" if (not single and abs(row["cliffs_delta"]) > 0.6) else "black")
    cmap = matplotlib.colormaps["RdBu_r"].with_extremes(bad="#d5d8dc")
    image = ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, vmin=-1, vmax=1, aspect="auto")
    ax.set_xticks(range(len(metrics)), [f"|{m}|" if m in ("H", "d") else m for m in metrics])
    if groups:
        ax.set_yticks(range(len(groups)), [f"{t}: {g} ({counts[t, g]})" for t, g in groups])
    else:
        # No region group holds both preps: an empty matrix that says so, not a crash.
        ax.set_yticks([])
        ax.text(len(metrics) / 2 - 0.5, 0, "no matched region groups", ha="center", va="center")
    fig.colorbar(image, ax=ax, label="Cliff's delta (warm = Chemical higher)", shrink=0.8)
    fig.tight_layout()
    svg, png = _save(fig, out_dir, "cliffs_delta")
    level = fmt(CONFIDENCE, "percent_parameter")
    alt = (f"Heat map of Cliff's delta, Chemical against Rapid HPF, for {len(groups)} matched region "
           f"groups (rows) and {len(metrics)} metrics (columns); red means Chemical higher, blue "
           f"HPF higher, grey a group with a single crop on one side; each cell states delta, "
           f"and where both sides have two crops or more its {level} % score interval and the "
           f"exact p-value.")
    return Figure("cliffs_delta", "Effect sizes: Cliff's delta, Chemical vs HPF", alt,
                  f"Each cell: delta, [{level} % score interval (Newcombe)] and the exact "
                  "permutation p (with two crops a side it cannot go below 1/3, however "
                  "saturated the colour); each row's crop counts (Chemical/HPF) are beside its "
                  "name; grey cells have a single crop on one side: their delta is given, "
                  "without an interval or p. The Results page has the same numbers, the p of "
                  "the grey cells, the bootstrap intervals and the q-values.",
                  svg, png)


def _region_panel(matched: pd.DataFrame, out_dir: Path) -> Figure:
    groups = list(dict.fromkeys(zip(matched["tissue"], matched["region_group"])))
    ncol = 3
    nrow = int(np.ceil(len(SUMMARY_COLUMNS) / ncol))
    fig, axes = plt.subplots(nrow, ncol, squeeze=False,
                             figsize=(4.2 * ncol, 0.32 * max(len(groups), 1) * nrow + 1.8 * nrow))
    y = np.arange(len(groups))
    for k, column in enumerate(SUMMARY_COLUMNS):
        ax = axes[k // ncol][k % ncol]
        for shift, prep in ((-0.15, PREP_CHEMICAL), (0.15, PREP_HPF)):
            sub = matched[matched["prep"] == prep].set_index(["tissue", "region_group"])
            med = np.array([sub.loc[g, f"{column}_median"] if g in sub.index else np.nan for g in groups])
            lo = np.array([sub.loc[g, f"{column}_iqr_lo"] if g in sub.index else np.nan for g in groups])
            hi = np.array([sub.loc[g, f"{column}_iqr_hi"] if g in sub.index else np.nan for g in groups])
            ax.errorbar(med, y + shift, xerr=[med - lo, hi - med], fmt=PREP_MARKERS[prep],
                        ms=4, capsize=2, color=PREP_COLOURS[prep], label=prep)
        ax.set_yticks(y, [f"{t}: {g} ({_n_pair(matched, t, g)})" for t, g in groups]
                      if k % ncol == 0 else [""] * len(groups))
        ax.set_xlabel(METRIC_LABELS.get(column, column))
        if not groups:
            # No region group holds both preps: each panel says so, as the heat map does,
            # rather than showing empty axes around nothing.
            ax.set_xticks([])
            ax.text(0.5, 0.5, "no matched region groups", ha="center", va="center",
                    transform=ax.transAxes)
            continue
        _few_ticks(ax)
        ax.invert_yaxis()
    for k in range(len(SUMMARY_COLUMNS), nrow * ncol):
        axes[k // ncol][k % ncol].axis("off")
    if groups:
        axes[0][0].legend(fontsize=9, loc="best")
    fig.tight_layout()
    svg, png = _save(fig, out_dir, "region_matched")
    alt = (f"Dot-and-whisker panels, one per metric ({', '.join(METRIC_LABELS[c] for c in SUMMARY_COLUMNS)}), "
           f"for {len(groups)} matched region groups: the median across crops (dot) and the "
           f"interquartile range (whiskers); {PREP_KEY}.")
    return Figure("region_matched", "Region-matched comparison of the membrane measures", alt,
                  "Medians across crops with [Q1, Q3]; only region groups holding both "
                  "preparations, their crop counts (Chemical/HPF) beside their names. With three or "
                  "fewer crops, [Q1, Q3] runs from the smallest crop to the largest. bd-clip is the "
                  "share of a patch's vertices dropped from the gap channel because the nearest "
                  "other cell may lie outside the crop.", svg, png)


def _n_pair(matched: pd.DataFrame, tissue: str, group: str) -> str:
    """'n_chem/n_hpf' of a region group in the region-matched table."""
    sub = matched[(matched["tissue"] == tissue) & (matched["region_group"] == group)]
    n = {prep: int(sub.loc[sub["prep"] == prep, "n_crops"].sum()) for prep in (PREP_CHEMICAL, PREP_HPF)}
    return f"{n[PREP_CHEMICAL]}/{n[PREP_HPF]}"


#: The suite metrics drawn in the ``suite_region`` panel (stats column, axis label).
SUITE_PANEL = (
    ("ecs_fraction", "ECS volume fraction"),
    ("narrow_percentiles_nm_p50", "median half-width w of the narrow ECS (nm)"),
    ("percentiles_nm_p50", "median Voronoi gap (nm)"),
    ("contact_fractions_p40", "share of Voronoi faces under 40 nm"),
    ("sa_v_ecs_per_nm", "ECS-facing S/V (1/nm)"),
    ("cell_density_per_um3", "cells per µm³"),
    ("roughness_rms_nm_p60", "roughness at 60 nm (nm)"),
    ("protrusion_density_per_um2", "protrusions per µm²"),
    ("fraction_convex", "convex share, all cells (H > flat cut)"),
)


def suite_panels(columns: set[str]) -> list[tuple[str, str]]:
    """The :data:`SUITE_PANEL` measures among ``columns`` (those the statistics hold), with the
    roughness at the middle of the scales it was tested at and the contact share under the
    smallest threshold tested, where the build's [suite] scales or thresholds are not the
    study's (its 60 nm and 40 nm)."""
    from sitegen.suite_stats import CONTACT_PREFIX, ROUGHNESS_PREFIX, display_label, scales_in

    def pick(prefix: str, middle: bool) -> float | None:
        found = scales_in(columns, prefix)
        return (found[(len(found) - 1) // 2 if middle else 0]) if found else None

    rough, contact = pick(ROUGHNESS_PREFIX, True), pick(CONTACT_PREFIX, False)
    chosen = {
        f"{ROUGHNESS_PREFIX}60": None if rough is None else (
            f"{ROUGHNESS_PREFIX}{rough:g}", display_label(f"{ROUGHNESS_PREFIX}{rough:g}")),
        f"{CONTACT_PREFIX}40": None if contact is None else (
            f"{CONTACT_PREFIX}{contact:g}", display_label(f"{CONTACT_PREFIX}{contact:g}")),
    }
    out = []
    for column, label in SUITE_PANEL:
        if column in chosen:
            if chosen[column] is None:
                continue
            column, label = chosen[column]
        if column in columns:
            out.append((column, label))
    return out


def _suite_groups(regions: pd.DataFrame, per_crop: pd.DataFrame) -> tuple[list[str], list[str]]:
    """The suite table's region groups in the order the other figures give them (by tissue,
    then by name) and their labels, "Tissue: group" as there. The table names a group by its
    region alone, or as "region (Tissue)" where two tissues share the name; a group the
    per-crop table does not place sorts last, by its name, labelled as the table names it."""
    from sitegen.suite_stats import region_group_names

    placed: dict[str, tuple[str, str]] = {}   # table's name -> (tissue, label)
    if {"tissue", "region_group"} <= set(per_crop.columns):
        pairs = {(r, t) for r, t in zip(per_crop["region_group"], per_crop["tissue"])
                 if isinstance(r, str) and r and isinstance(t, str) and t}
        placed = {name: (t, f"{t}: {r}") for (r, t), name in region_group_names(pairs).items()}
    groups = sorted({str(g) for g in regions["group_value"]},
                    key=lambda g: (g not in placed, placed.get(g, ("", ""))[0], g))
    return groups, [placed[g][1] if g in placed else g for g in groups]


def _suite_panel(stats: pd.DataFrame, per_crop: pd.DataFrame, out_dir: Path,
                 scope: str, slots: list[tuple[str, str]] | None = None) -> Figure | None:
    """One scope's panels. ``slots``: the panels of every scope drawn, so that the two figures
    put each measure in the same place; one this scope lacks (an imported suite's matched
    volume fractions) is an empty panel that says so, not a shift of every panel after it."""
    regions = stats[stats["group_type"] == "region_group"]
    own = suite_panels(set(regions["column"].astype(str)))
    if not own:
        return None
    panels = slots or own
    missing = [column for column, label in panels if (column, label) not in own]
    groups, labels = _suite_groups(regions, per_crop)
    # Each group's crop counts (Chemical/HPF) beside its name, as the other figures give them:
    # the most crops any of the panel's measures has there (a measure can lack a crop).
    counts = regions[regions["column"].isin([c for c, _ in own])].assign(
        group_value=lambda t: t["group_value"].astype(str)).groupby("group_value")[
        ["n_chem", "n_hpf"]].max()
    labels = [f"{label} ({fmt(int(counts.at[g, 'n_chem']), 'count')}/"
              f"{fmt(int(counts.at[g, 'n_hpf']), 'count')})" for g, label in zip(groups, labels)]
    ncol = 3 if len(panels) <= 9 else 4      # nine panels fill a 3 x 3 grid
    nrow = int(np.ceil(len(panels) / ncol))
    fig, axes = plt.subplots(nrow, ncol, squeeze=False,
                             figsize=(3.6 * ncol, 0.36 * max(len(groups), 1) * nrow + 1.7 * nrow))
    y = np.arange(len(groups))
    where = "at each crop's native voxel" if scope == "native" else "matched to one common voxel"
    for k, (column, label) in enumerate(panels):
        ax = axes[k // ncol][k % ncol]
        if column in missing:
            ax.set_xticks([])
            ax.set_yticks(y, labels if k % ncol == 0 else [""] * len(groups))
            ax.tick_params(labelsize=8.5)
            ax.set_ylim(len(groups) - 0.5, -0.5)
            ax.set_xlabel(label, fontsize=9.5)
            # The figure's title says where ("matched to one common voxel"), as the alt text
            # does: "not in this store" over "matched to ..." read as one odd phrase.
            ax.text(0.5, 0.5, "this store holds\nno such values", transform=ax.transAxes,
                    ha="center", va="center", fontsize=9.5, color="0.35")
            continue
        sub = regions[regions["column"] == column].assign(
            group_value=lambda t: t["group_value"].astype(str)).set_index("group_value")
        for shift, prep, name in ((-0.15, PREP_CHEMICAL, "chem"), (0.15, PREP_HPF, "hpf")):
            med = np.array([sub.at[g, f"{name}_median"] if g in sub.index else np.nan for g in groups])
            lo = np.array([sub.at[g, f"{name}_ci_lo"] if g in sub.index else np.nan for g in groups])
            hi = np.array([sub.at[g, f"{name}_ci_hi"] if g in sub.index else np.nan for g in groups])
            ax.errorbar(med, y + shift, xerr=[med - lo, hi - med], fmt=PREP_MARKERS[prep],
                        ms=4, capsize=2, color=PREP_COLOURS[prep], label=prep)
        ax.set_yticks(y, labels if k % ncol == 0 else [""] * len(groups))
        # Sizes read on a screen at the page's width (a reader found 7 pt ticks too small).
        ax.set_xlabel(label, fontsize=9.5)
        ax.tick_params(labelsize=8.5)
        _few_ticks(ax)
        ax.invert_yaxis()
    for k in range(len(panels), nrow * ncol):
        axes[k // ncol][k % ncol].axis("off")
    legend_at = next(k for k, (column, _) in enumerate(panels) if column not in missing)
    axes[legend_at // ncol][legend_at % ncol].legend(fontsize=8.5, loc="best")
    # The two scopes look alike: the image itself says which it is.
    fig.suptitle(f"Wider metric suite, {where}", fontsize=11)
    fig.tight_layout()
    key = f"suite_region_{scope}"
    svg, png = _save(fig, out_dir, key)
    level = fmt(100 * CONFIDENCE, "sigma")
    alt = (f"Dot-and-whisker panels, one per metric of the wider suite "
           f"({', '.join(label for _, label in own)}), measured {where}, for {len(groups)} "
           f"region groups with at least {fmt(MIN_N, 'count')} crops of each preparation: the "
           "median across crops "
           f"(dot) and its {level} % bootstrap interval (whiskers); {PREP_KEY}."
           + (f" The panel of {and_list([lab for c, lab in panels if c in missing])} is empty: "
              f"this store holds no such values {where}." if missing else ""))
    return Figure(key, f"The wider metric suite across region groups ({scope})", alt,
                  f"Medians across crops with {level} % percentile-bootstrap intervals (computed "
                  "exactly; with a few crops they show the crops' spread and cover the median "
                  "less often than that: Methods, section 10); region groups with at least "
                  f"{fmt(MIN_N, 'count')} crops of each preparation, each with its crop counts "
                  "(Chemical/HPF) beside its name. The convex share counts the membrane's "
                  "vertices whose H exceeds the suite's flat cut (Methods, section 10). The "
                  "numbers, with the p-values, are in the per-region-group tables of the Wider "
                  "suite page."
                  + (f" The panel of {and_list([lab for c, lab in panels if c in missing])} is "
                     f"empty: this store holds no such values {where}; it keeps its place, so "
                     "that each measure stands where it does in the other scope's figure."
                     if missing else ""), svg, png)


def render_figures(per_crop: pd.DataFrame, region_matched: pd.DataFrame,
                   effect_sizes: pd.DataFrame, out_dir: Path,
                   suite_stats: dict[str, pd.DataFrame] | None = None,
                   cache: RenderCache | None = None) -> list[Figure]:
    """Draw every figure into ``out_dir`` (the site's ``figures/`` folder).

    ``suite_stats`` maps a scope ('native', 'matched') to its suite statistics table; a panel
    is drawn for each that has region-group rows. With a ``cache``, the whole set is taken from it
    when the same tables were drawn before by the same code.
    """
    import json

    cache = cache or RenderCache(None)
    tables = [per_crop, region_matched, effect_sizes,
              *(t for _, t in sorted((suite_stats or {}).items()))]
    key = cache_key("figures", sorted((suite_stats or {})),
                    *(t.to_csv(index=False) for t in tables))
    # The index is the first of the entry's two reads, counted by the second (the files it
    # lists) or, where there is none, as a miss here: one drawing, one count.
    index = cache.get(key, ["figures.json"], count=False)
    listed = None
    if index is not None:
        try:
            listed = [Figure(**f) for f in json.loads(index["figures.json"])]
        except (ValueError, TypeError):  # the digest held, but not what this code reads
            listed = None
    if listed is not None:
        names = [Path(p).name for f in listed for p in (f.svg, f.png)]
        files = cache.get(key, names)
        if files is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
            for name, data in files.items():
                (out_dir / name).write_bytes(data)
            return listed
    else:
        cache.misses += 1
    drawn = _draw_figures(per_crop, region_matched, effect_sizes, out_dir, suite_stats)
    files = {Path(p).name: (out_dir / Path(p).name).read_bytes()
             for f in drawn for p in (f.svg, f.png)}
    files["figures.json"] = json.dumps([dataclasses.asdict(f) for f in drawn]).encode()
    cache.put(key, files)
    return drawn


def _draw_figures(per_crop: pd.DataFrame, region_matched: pd.DataFrame,
                  effect_sizes: pd.DataFrame, out_dir: Path,
                  suite_stats: dict[str, pd.DataFrame] | None = None) -> list[Figure]:
    # kind_of is consulted so that a metric without a declared display kind fails here, loudly.
    for column, _ in STRIP_METRICS:
        kind_of(column)
        PER_CROP_COLUMNS[column]
    out = [_strip(per_crop, out_dir), _delta_matrix(effect_sizes, out_dir),
           _region_panel(region_matched, out_dir)]
    # One set of panel places for every scope, so that the figures compare side by side.
    slots = suite_panels({str(c) for table in (suite_stats or {}).values()
                          for c in table.loc[table["group_type"] == "region_group", "column"]})
    for scope, table in (suite_stats or {}).items():
        fig = _suite_panel(table, per_crop, out_dir, scope, slots)
        if fig is not None:
            out.append(fig)
    return [_sized(f, out_dir) for f in out]


HIST_CHANNELS = (
    ("curvature", "H (1/nm)"),
    ("protrusion", "d (nm)"),
    ("gap", "g (nm)"),
)


def crop_histograms(values: dict, out_dir: Path, crop: str,
                    cache: RenderCache | None = None) -> Figure | None:
    """Histograms of one crop's per-vertex H, d and g over its patch (NaN = dropped, left out).

    Returns None when the crop has no per-vertex values in the store. With a ``cache``, the
    images are taken from it when the same values were drawn before by the same code.
    """
    present = [(k, label) for k, label in HIST_CHANNELS
               if k in values and np.isfinite(np.asarray(values[k], float)).any()]
    if not present:
        return None
    finite = {name: np.asarray(values[name], float) for name, _ in present}
    finite = {name: v[np.isfinite(v)] for name, v in finite.items()}
    counts = [f"{label.split(' ')[0]} {fmt(len(finite[name]), 'count')} vertices"
              for name, label in present]
    key_name = f"{crop}-histograms"
    names = [f"{key_name}.svg", f"{key_name}.png"]
    cache = cache or RenderCache(None)
    key = cache_key("histograms", tuple(present), *finite.values())
    hit = cache.get(key, ["histograms.svg", "histograms.png"])
    if hit is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / names[0]).write_bytes(hit["histograms.svg"])
        (out_dir / names[1]).write_bytes(hit["histograms.png"])
        svg, png = f"crops/{names[0]}", f"crops/{names[1]}"
    else:
        fig, axes = plt.subplots(1, len(present), figsize=(3.0 * len(present), 2.3),
                                 squeeze=False)
        for ax, (name, label) in zip(axes[0], present):
            # One filled outline, not 40 bars: the same picture, drawn in a third less time.
            ax.hist(finite[name], bins=40, color="#5d6d7e", histtype="stepfilled")
            if name != "gap":
                ax.axvline(0.0, color="#c0392b", lw=0.8)
            ax.set_xlabel(label)
        axes[0][0].set_ylabel("vertices")
        fig.tight_layout()
        svg, png = _save(fig, out_dir, key_name, prefix="crops")
        cache.put(key, {"histograms.svg": (out_dir / names[0]).read_bytes(),
                        "histograms.png": (out_dir / names[1]).read_bytes()})
    # The red line at zero of the signed channels, said in words: it is no median.
    meaning = {"curvature": "a flat membrane", "protrusion": "no protrusion or indentation"}
    marked = [(label.split(" (")[0], meaning[name]) for name, label in present if name in meaning]
    zero = (f" The red line marks zero ({'; '.join(f'{m}: {w}' for m, w in marked)}), not a "
            "median." if marked else "")
    alt = (f"Histograms of the per-vertex channels of {crop} over its ECS-facing patch "
           f"({'; '.join(counts)}); vertices a channel dropped are left out.{zero}")
    return _sized(Figure(f"{crop}-histograms", f"{crop}: per-vertex distributions", alt,
                         "Per-vertex values over the patch (decimated meshes are not used "
                         f"here).{zero}", svg, png), out_dir)
