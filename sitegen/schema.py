"""Every column of every table in the results store: name -> meaning, unit, type.

This module is the one place where a column's meaning, unit and type are written (the pages'
column definitions and tooltips are made from it). The names are a contract: the renderers, the
LaTeX writer and later tools read them, and the published study's per-crop names
(``reference/ecs-analysis/results/membrane_topology_per_crop.csv``) are kept verbatim so that a
table in that schema is a valid store (SPEC 1.10).

Adding a per-crop column
------------------------
1. Compute it in :func:`sitegen.analysis.summary.crop_stats` (or the pipeline step it belongs
   to) and document it here, in :data:`PER_CROP_COLUMNS`, after the published columns.
2. Give it a display kind in :data:`sitegen.render.format.COLUMN_KINDS`, unless a prefix there
   already matches it (``kind_of`` names a column it cannot place).
3. To show it: on each crop's page, :data:`sitegen.render.views.CROP_STAT_COLUMNS` and its
   plain label in ``views._PLAIN_PER_CROP``; on Results' "Every crop" table,
   ``views.SHOWN_COLUMNS["per_crop"]``, which the paper's per-crop table follows column for
   column (``render.paper._per_crop_columns``, its caption, ``content/pages/results.md``'s
   caption and ``paper/README.md``; a test holds the two tables equal, and another the paper's
   width to the line). An imported store (the study's published table) has only the published
   columns and the inspection record's: the site leaves out a shown column the store lacks,
   while the paper's per-crop table reads every one of its columns, so it shows published ones
   alone.
4. An edit under ``sitegen/analysis/`` changes the code version: the shipped study store's
   measurement figures are then stale (``sitegen check`` says so) until
   ``sitegen measure --config content/study.toml`` records them again (commit
   ``study/results/manifest.json``).

Tables
------
``membrane_topology_per_crop.csv`` (:data:`PER_CROP_COLUMNS`)
    One row per crop: the published columns first, in the published order, then our extras.
``tables/<name>.csv`` (:data:`TABLE_COLUMNS`)
    The aggregate tables of :mod:`sitegen.stats` (SPEC section 2), raw unrounded values:
    ``overall``, ``overall_no_outliers``, ``region_matched``, ``region_matched_no_outliers``,
    ``outliers``, ``sensitivity``, ``effect_sizes`` (:data:`METRIC8_TABLE_COLUMNS`); and those of
    the wider suite (:mod:`sitegen.suite_stats`): ``suite_stats_native``, ``suite_stats_matched``,
    ``consilience`` (:data:`SUITE_TABLE_COLUMNS`).
``suite/<scope>_<metric>.csv`` (:data:`SUITE_COLUMNS`)
    The wider suite per crop, in the study's file names and columns.

Units: ``nm`` nanometres, ``1/nm`` inverse nanometres, ``nm^2``, ``nm^3``, ``um^2``, ``um^3``,
``1/um^2`` and ``1/um^3`` (the wider suite's areas, volumes and densities), ``1`` dimensionless,
``count`` a count, ``text`` a label, and :data:`ROW_UNIT` for a statistic of a table whose rows
are measures of different units (the row's measure gives it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping


#: The unit of a statistic whose table holds one measure per row: the row's measure's own.
ROW_UNIT = "the row's measure's unit"


@dataclass(frozen=True)
class Column:
    """Documentation of one table column.

    Attributes
    ----------
    meaning : str
        What the value is, in one or two sentences.
    unit : str
        One of the units of the module's docstring.
    dtype : str
        ``str``, ``int``, ``float`` or ``bool``: how the store parses the column when it reads it.
    """

    meaning: str
    unit: str
    dtype: str


def _c(meaning: str, unit: str, dtype: str = "float") -> Column:
    return Column(meaning=meaning, unit=unit, dtype=dtype)


_KEPT = ("over the patch vertices kept in the curvature channel (those of faces within sigma_d of "
         "a volume face dropped)")
_KEPT_D = ("over the patch vertices kept in the protrusion channel (those of faces within sigma_d "
           "of a volume face dropped)")
_KEPT_G = "over the patch vertices kept in the gap channel (boundary-uncertain ones dropped, Methods section 7)"

#: The published per-crop columns, in the published order (the compatibility contract).
PUBLISHED_PER_CROP_COLUMNS: Mapping[str, Column] = {
    "crop": _c("Crop name, unique in the table (CellMap's are 'crop<N>').", "text", "str"),
    "tissue": _c("Tissue, as the catalog names it (the study's are Cortex, Heart, Kidney and "
                 "Liver).", "text", "str"),
    "prep": _c("Sample preparation: 'Chemical' (fixation) or 'Rapid HPF' (high-pressure freezing).",
               "text", "str"),
    "region_group": _c(
        "Region group of the catalog, used to match Chemical with HPF crops of the same anatomy. "
        "Empty: the crop belongs to no region group (never matched, never screened for outliers).",
        "text", "str"),
    "anatomy": _c("Free-text anatomy of the crop (may be empty).", "text", "str"),
    "voxel_nm": _c("Voxel edge of the grid the crop was analysed on ([analysis] working_voxel_nm, "
                   "16 nm by default, or the crop's own voxel where that is coarser).",
                   "nm"),
    "patch_faces": _c("Faces of the ECS-facing patch (after the cap trim, before the channels' "
                      "trims near the crop's faces; Methods section 7).", "count", "int"),
    "ecs_frac": _c(
        "The crop's ECS volume fraction: ECS voxels / all voxels. sitegen counts them on the "
        "crop's native voxels; the study's published values differ from its own native ECS "
        "fraction by up to 0.003 in 50 of its 55 crops, beyond their 4-decimal rounding, so the "
        "study probably counted on the 16 nm working grid, and an imported row can differ from "
        "the suite's native ECS volume fraction of the same crop by that much. Not the "
        "ECS-facing fraction of the membrane, despite the study's column name; that one is "
        "'ecs_facing_frac'.", "1"),
    "gap_bounded_frac": _c(
        "bd-clip: fraction of the patch's vertices dropped from the gap channel because the nearest "
        "other cell may lie outside the crop (g_EDT > distance to the nearest volume face). The study "
        "printed it rounded to 3 decimals.", "1"),
    "n_curvature_kept": _c("Patch vertices kept in the curvature channel after the sigma_d wall trim.",
                           "count", "int"),
    "n_deviation_kept": _c("Patch vertices kept in the protrusion channel after its wall trim "
                           "(protrusion_trim_nm).", "count", "int"),
    "n_gap_kept": _c("Patch vertices kept in the gap channel (boundary-uncertain ones dropped).",
                     "count", "int"),
    "curvature_p10_nm-1": _c(f"10th percentile of signed mean curvature H {_KEPT}; convex > 0.", "1/nm"),
    "curvature_p50_nm-1": _c(f"Median of signed mean curvature H {_KEPT}.", "1/nm"),
    "curvature_p90_nm-1": _c(f"90th percentile of signed mean curvature H {_KEPT}.", "1/nm"),
    "abs_curvature_p50_nm-1": _c(f"Median of |H| {_KEPT}: the crop's |H| in every across-crop table.",
                                 "1/nm"),
    "abs_curvature_p90_nm-1": _c(f"90th percentile of |H| {_KEPT}.", "1/nm"),
    "frac_convex": _c(f"Fraction of H > 0 (bulging into ECS) {_KEPT}.", "1"),
    "frac_concave": _c(f"Fraction of H < 0 {_KEPT}.", "1"),
    "deviation_p10_nm": _c(f"10th percentile of protrusion d {_KEPT_D}; outward > 0.", "nm"),
    "deviation_p50_nm": _c(f"Median of protrusion d {_KEPT_D}.", "nm"),
    "deviation_p90_nm": _c(f"90th percentile of protrusion d {_KEPT_D}.", "nm"),
    "abs_deviation_p50_nm": _c(f"Median of |d| {_KEPT_D}: the crop's |d| in every across-crop table.",
                               "nm"),
    "abs_deviation_p90_nm": _c(f"90th percentile of |d| {_KEPT_D}.", "nm"),
    "frac_protrusion": _c(f"Fraction of d > 0 (sticking out into ECS) {_KEPT_D}.", "1"),
    "frac_indent": _c(f"Fraction of d < 0 {_KEPT_D}.", "1"),
    "gap_p10_nm": _c(f"10th percentile of the contact gap g {_KEPT_G}.", "nm"),
    "gap_p50_nm": _c(f"Median of the contact gap g {_KEPT_G}: the crop's g in every across-crop table.",
                     "nm"),
    "gap_p90_nm": _c(f"90th percentile of the contact gap g {_KEPT_G}.", "nm"),
}

#: Our own per-crop columns (names as :func:`sitegen.analysis.summary.crop_stats` and the build
#: write them), after the published ones. The store also keeps any other column it is given (after
#: these), so an analysis may add columns before they are listed here.
_ROBUST = ("of the robust curvature estimator (sitegen.analysis.curvature.robust_mean_curvature), "
           "same vertices and sign convention as the published one")
EXTRA_PER_CROP_COLUMNS: Mapping[str, Column] = {
    "dataset": _c("The volume (FIB-SEM dataset) the crop was cut from, e.g. CellMap's "
                  "'jrc_mus-liver-zon-1'; crops of one volume share its sample and preparation.",
                  "text", "str"),
    "cell_id": _c("Instance id of the analysed cell in the crop's 'cell' labels.", "count", "int"),
    "n_cells": _c("Number of cells (non-zero instance ids) in the crop.", "count", "int"),
    "total_faces": _c("Faces of the chosen cell's whole surface mesh (full-cell face count).",
                      "count", "int"),
    "gap_faces": _c("Patch faces whose three vertices keep a gap (gap-channel face count).",
                    "count", "int"),
    "patch_vertices": _c("Vertices of the patch faces (the denominator of gap_bounded_frac).",
                         "count", "int"),
    "ecs_facing_frac": _c("ECS-facing fraction of the cell's mesh: patch_faces / total_faces "
                          "(after the cap trim, before the channels' trims near the crop's "
                          "faces; Methods section 7).", "1"),
    "gap_clim_lo_nm": _c("Lower end of the adaptive colour range of the gap channel.", "nm"),
    "gap_clim_hi_nm": _c("Upper end of the adaptive colour range of the gap channel.", "nm"),
    "native_voxel_nm": _c("The crop's native voxel size 'z,y,x', read from its own metadata.",
                          "nm", "str"),
    "working_voxel_nm": _c("Voxel size 'z,y,x' of the grid the crop was analysed on.", "nm", "str"),
    "coarse_flag": _c("True when the crop is coarser than the working grid and was analysed at its "
                      "own voxel size (Methods section 2).", "1", "bool"),
    "curvature_robust_p10_nm-1": _c(f"10th percentile of signed H {_ROBUST}.", "1/nm"),
    "curvature_robust_p50_nm-1": _c(f"Median of signed H {_ROBUST}.", "1/nm"),
    "curvature_robust_p90_nm-1": _c(f"90th percentile of signed H {_ROBUST}.", "1/nm"),
    "abs_curvature_robust_p50_nm-1": _c(f"Median of |H| {_ROBUST}.", "1/nm"),
    "abs_curvature_robust_p90_nm-1": _c(f"90th percentile of |H| {_ROBUST}.", "1/nm"),
    "frac_convex_robust": _c(f"Fraction of H > 0 {_ROBUST}.", "1"),
    "frac_concave_robust": _c(f"Fraction of H < 0 {_ROBUST}.", "1"),
    "protrusion_iterations": _c("Laplacian smoothing iterations N used for the protrusion channel.",
                                "count", "int"),
    "protrusion_iterations_rule": _c("How N was chosen: 'published' (round(sigma_d^2 / (2 h^2 "
                                     "lambda))) or 'calibrated' (Methods section 5).", "text", "str"),
    "protrusion_trim_nm": _c("The protrusion channel's wall trim: sigma_d for the published "
                             "count, sigma_d sqrt(N / N_published) for a calibrated one.", "nm"),
    "mean_edge_nm": _c("Mean edge length h of the cell's mesh.", "nm"),
    "edt_voxels": _c("Voxels the gap channel's distance transform ran on (all passes).",
                     "count", "int"),
    "ecs_cell_overlap_voxels": _c("Native voxels labelled both as a cell and as ECS (an annotation "
                                  "conflict; kept in both masks as annotated).", "count", "int"),
}

PER_CROP_COLUMNS: Mapping[str, Column] = {**PUBLISHED_PER_CROP_COLUMNS, **EXTRA_PER_CROP_COLUMNS}

#: Per-crop columns summarised across crops (median, Q1, Q3), in the published tables' order.
SUMMARY_COLUMNS: tuple[str, ...] = (
    "abs_curvature_p50_nm-1",
    "abs_deviation_p50_nm",
    "gap_p50_nm",
    "frac_convex",
    "frac_protrusion",
    "gap_bounded_frac",
)

#: Short metric names of the comparison tables -> the per-crop column they read.
METRICS: Mapping[str, str] = {
    "H": "abs_curvature_p50_nm-1",
    "d": "abs_deviation_p50_nm",
    "g": "gap_p50_nm",
}

_QUARTILES = "Hyndman-Fan type 6 (numpy method='weibull')"


#: What each summarised per-crop column is, in a reader's words (the column's name follows it).
SUMMARY_WORDS: Mapping[str, str] = {
    "abs_curvature_p50_nm-1": "each crop's median |H| over its kept patch",
    "abs_deviation_p50_nm": "each crop's median |d| over its kept patch",
    "gap_p50_nm": "each crop's median contact gap g over its kept patch",
    "frac_convex": "each crop's convex share (H > 0)",
    "frac_protrusion": "each crop's protrusion share (d > 0)",
    "gap_bounded_frac": "each crop's bd-clip (the share of its patch dropped from the gap channel)",
}


def _summary_block(scope: str) -> dict[str, Column]:
    out: dict[str, Column] = {
        "n_crops": _c(f"Crops in the {scope}.", "count", "int"),
    }
    for name in SUMMARY_COLUMNS:
        base = PER_CROP_COLUMNS[name]
        what = f"{SUMMARY_WORDS[name]} ('{name}')"
        out[f"{name}_median"] = _c(f"Median across the {scope}'s crops of {what}.", base.unit)
        out[f"{name}_iqr_lo"] = _c(f"First quartile across the {scope}'s crops of {what} "
                                   f"({_QUARTILES}).", base.unit)
        out[f"{name}_iqr_hi"] = _c(f"Third quartile across the {scope}'s crops of {what} "
                                   f"({_QUARTILES}).", base.unit)
    return out


_KEY_TISSUE = {"tissue": PER_CROP_COLUMNS["tissue"], "prep": PER_CROP_COLUMNS["prep"]}
_KEY_REGION = {
    "tissue": PER_CROP_COLUMNS["tissue"],
    "region_group": _c("Region group (never empty here: crops without one are not a group).",
                       "text", "str"),
    "prep": PER_CROP_COLUMNS["prep"],
}
_EXCLUDED = (" Outlier candidates (table 'outliers') excluded; a group left empty has n_crops 0 "
             "and n/a (empty in the CSV).")


def _ratio_block() -> dict[str, Column]:
    out: dict[str, Column] = {
        "tissue": PER_CROP_COLUMNS["tissue"],
        "region_group": _KEY_REGION["region_group"],
    }
    for suffix, note in (("", " (all crops)"), ("_no_outliers", " (outlier candidates excluded)")):
        out[f"n_chem{suffix}"] = _c(f"Chemical crops of the region group{note}.", "count", "int")
        out[f"n_hpf{suffix}"] = _c(f"Rapid HPF crops of the region group{note}.", "count", "int")
        for metric, column in METRICS.items():
            unit = PER_CROP_COLUMNS[column].unit
            what = f"{SUMMARY_WORDS[column]} ('{column}')"
            out[f"{metric}_chem{suffix}"] = _c(f"Median across the Chemical crops{note} of {what}.",
                                               unit)
            out[f"{metric}_hpf{suffix}"] = _c(f"Median across the Rapid HPF crops{note} of {what}.",
                                              unit)
            out[f"{metric}_ratio_chem_over_hpf{suffix}"] = _c(
                f"{metric}_chem{suffix} / {metric}_hpf{suffix}; n/a (empty in the CSV) where "
                "either median is missing or the denominator is zero.", "1")
    # Our column order puts both n's before the medians as in the published file; rebuild it so.
    order = ["tissue", "region_group", "n_chem", "n_hpf"]
    for metric in METRICS:
        order += [f"{metric}_chem", f"{metric}_hpf", f"{metric}_ratio_chem_over_hpf"]
    order += ["n_chem_no_outliers", "n_hpf_no_outliers"]
    for metric in METRICS:
        order += [f"{metric}_chem_no_outliers", f"{metric}_hpf_no_outliers",
                  f"{metric}_ratio_chem_over_hpf_no_outliers"]
    order_map = {name: out[name] for name in order}
    order_map["n_changed"] = _c("True when excluding the outlier candidates changed n_chem or n_hpf.",
                                "1", "bool")
    return order_map


#: Columns of every Metric 8 aggregate table (sitegen.stats), in the order the tables carry them.
METRIC8_TABLE_COLUMNS: Mapping[str, Mapping[str, Column]] = {
    "overall": {**_KEY_TISSUE, **_summary_block("(tissue, prep) group")},
    "overall_no_outliers": {
        **_KEY_TISSUE,
        **{k: _c(v.meaning + _EXCLUDED, v.unit, v.dtype)
           for k, v in _summary_block("(tissue, prep) group").items()},
    },
    "region_matched": {**_KEY_REGION, **_summary_block("(tissue, region group, prep) group")},
    "region_matched_no_outliers": {
        **_KEY_REGION,
        **{k: _c(v.meaning + _EXCLUDED, v.unit, v.dtype)
           for k, v in _summary_block("(tissue, region group, prep) group").items()},
    },
    "outliers": {
        "crop": PER_CROP_COLUMNS["crop"],
        "reason": _c("One sentence per flagged channel: the crop's value, its ratio to the group "
                     "median, the group median and n, in the study's own words and rounding "
                     "(|H| in 1/nm, which the sentence leaves unsaid, to 4 decimals, where the "
                     "table's columns give 3 significant figures).", "text", "str"),
        "channel": _c("Which channel flagged the crop: 'H', 'd' or 'both'.", "text", "str"),
        "H_ratio": _c("The crop's |H| (abs_curvature_p50_nm-1) / the group median |H|.", "1"),
        "d_ratio": _c("The crop's |d| (abs_deviation_p50_nm) / the group median |d|.", "1"),
        "group_median_H": _c("Median |H| of the crop's (tissue, region group, prep) group.", "1/nm"),
        "group_median_d": _c("Median |d| of the crop's (tissue, region group, prep) group.", "nm"),
        "group_n": _c("Crops in the crop's (tissue, region group, prep) group (at least 3).",
                      "count", "int"),
        "tissue": PER_CROP_COLUMNS["tissue"],
        "prep": PER_CROP_COLUMNS["prep"],
        "region_group": _KEY_REGION["region_group"],
        # The crop's own medians, beside its ratios: the tables show these, not the sentence
        # (which rounds them as the study did, unlike every other number of the site).
        "abs_curvature_p50_nm-1": _c("The crop's median |H| (its abs_curvature_p50_nm-1).", "1/nm"),
        "abs_deviation_p50_nm": _c("The crop's median |d| (its abs_deviation_p50_nm).", "nm"),
    },
    "sensitivity": _ratio_block(),
    "effect_sizes": {
        "tissue": PER_CROP_COLUMNS["tissue"],
        "region_group": _KEY_REGION["region_group"],
        "metric": _c("'H' (|H|), 'd' (|d|) or 'g' (gap), as in the sensitivity table.", "text", "str"),
        "column": _c("The per-crop column the metric reads.", "text", "str"),
        "n_chem": _c("Chemical crops with a finite value of the metric.", "count", "int"),
        "n_hpf": _c("Rapid HPF crops with a finite value of the metric.", "count", "int"),
        "cliffs_delta": _c("Cliff's delta P(Chem > HPF) - P(Chem < HPF) = 2U/(n_chem n_hpf) - 1; "
                           "> 0: Chemical higher.", "1"),
        "ci95_lo": _c("Lower end of the 95% percentile-bootstrap interval of Cliff's delta "
                      "(n/a, empty in the CSV, when a prep has fewer than 2 crops). When the "
                      "two preps do not overlap every resample is separated too and the "
                      "interval is the point "
                      "+1 or -1: read mann_whitney_p beside it.", "1"),
        "ci95_hi": _c("Upper end of the 95% percentile-bootstrap interval of Cliff's delta.", "1"),
        "ci_method": _c("How the interval was obtained: 'exact bootstrap' (complete enumeration), "
                        "'bootstrap B=<B> seed=<seed>' (Monte Carlo) or 'none (n < 2)'.", "text", "str"),
        "score95_lo": _c("Lower end of Newcombe's 95% score interval of Cliff's delta (2006, "
                         "method 5); unlike the bootstrap it does not collapse when the preps do "
                         "not overlap. n/a (empty in the CSV) when a prep has fewer than 2 "
                         "crops.", "1"),
        "score95_hi": _c("Upper end of Newcombe's 95% score interval of Cliff's delta.", "1"),
        "mann_whitney_p": _c("Two-sided permutation p-value of the Mann-Whitney test (statistic "
                             "|delta|, ties handled exactly). Read it beside the interval: with two "
                             "crops per prep the interval of separated groups is a point, p is 1/3.",
                             "1"),
        "p_method": _c("'exact' (every relabelling counted, by subset sums) or 'none (empty group)'.",
                       "text", "str"),
        "mann_whitney_q": _c("Benjamini-Hochberg q-value of mann_whitney_p over every row of this "
                             "table with a p (scipy's false_discovery_control): the groups and "
                             "measures tested together. A row with q < 0.05 survives a 5% false "
                             "discovery rate; n/a (empty in the CSV) where p is.", "1"),
    },
}


#: Key columns of every table, in order: they identify a row. A row's ``data-key`` on the site and
#: its identity in the paper's quantities are these values joined by '|'.
TABLE_KEYS: Mapping[str, tuple[str, ...]] = {
    "per_crop": ("crop",),
    "overall": ("tissue", "prep"),
    "overall_no_outliers": ("tissue", "prep"),
    "region_matched": ("tissue", "region_group", "prep"),
    "region_matched_no_outliers": ("tissue", "region_group", "prep"),
    "outliers": ("crop",),
    "sensitivity": ("tissue", "region_group"),
    "effect_sizes": ("tissue", "region_group", "metric"),
    "suite_stats_native": ("metric", "column", "group_type", "group_value"),
    "suite_stats_matched": ("metric", "column", "group_type", "group_value"),
    "consilience": ("tissue", "region_group"),
}


def _suite_keys() -> dict[str, tuple[str, ...]]:
    return {name: ("crop",) for name in SUITE_COLUMNS}



# ---------------------------------------------------------------------------------------------
# The wider metric suite (SPEC section 2): results/suite/

_LABELS = {k: PER_CROP_COLUMNS[k] for k in ("crop", "tissue", "prep", "region_group")}
_VOXEL = {"voxel_nm": _c("Voxel edge the metric was measured on (the largest edge on an "
                         "anisotropic grid).", "nm")}
_MATCHED = {
    "native_voxel_nm": _c("The crop's native voxel edge (largest edge).", "nm"),
    "analysis_voxel_nm": _c("The matched grid's voxel edge (largest edge): the common 8 nm, or "
                            "the crop's own where it is coarser.", "nm"),
    "coarse": _c("True when the crop is coarser than the matched voxel and was kept as it is.",
                 "1", "bool"),
}


def _pcts(prefix: str, what: str, unit: str = "nm") -> dict[str, Column]:
    return {f"{prefix}_p{q}": _c(f"{q}th percentile (numpy linear) of {what}.", unit)
            for q in (10, 25, 50, 75, 90)}


_SUITE_METRIC_COLUMNS: Mapping[str, Mapping[str, Column]] = {
    "volume_fraction": {
        "total_voxels": _c("Voxels of the crop.", "count", "int"),
        "ecs_voxels": _c("ECS voxels (the configured ECS classes).", "count", "int"),
        "cell_voxels": _c("Voxels labelled as a cell and not ECS. The study's own table counts "
                          "every non-ECS voxel here.", "count", "int"),
        "unlabelled_voxels": _c("Voxels that are neither ECS nor a cell.", "count", "int"),
        "ecs_fraction": _c("ECS voxels / all voxels.", "1"),
        "cell_fraction": _c("Cell voxels / all voxels.", "1"),
        "ecs_volume_um3": _c("ECS volume.", "um^3"),
        "cell_volume_um3": _c("Cell volume.", "um^3"),
        "total_volume_um3": _c("Crop volume.", "um^3"),
    },
    "ecs_width": {
        "n_ecs_voxels": _c("ECS voxels.", "count", "int"),
        "n_narrow_voxels": _c("ECS voxels whose half-width w is below the narrow threshold "
                              "([suite] narrow_width_nm, 200 nm by default).",
                              "count", "int"),
        "narrow_fraction": _c("n_narrow_voxels / n_ecs_voxels.", "1"),
        **_pcts("full_percentiles_nm", "the ECS half-width w over every ECS voxel (distance "
                "to the nearest non-ECS voxel)"),
        **_pcts("narrow_percentiles_nm", "w over the narrow ECS voxels"),
        "narrow_mean_nm": _c("Mean w over the narrow ECS voxels.", "nm"),
        "narrow_std_nm": _c("Standard deviation (ddof 0) of w over the narrow ECS voxels.", "nm"),
    },
    "voronoi_gap": {
        "n_boundary_faces": _c("Faces between two ECS voxels owned by different cells (each "
                               "voxel owned by its nearest cell).", "count", "int"),
        "gap_min_nm": _c("Smallest boundary-face gap w(v1) + s + w(v2); at least 3 voxels.", "nm"),
        "gap_mean_nm": _c("Mean boundary-face gap.", "nm"),
        "gap_std_nm": _c("Standard deviation (ddof 0) of the boundary-face gap.", "nm"),
        **_pcts("percentiles_nm", "the boundary-face gap"),
        **{f"contact_fractions_p{t}": _c(f"Share of boundary faces with a gap below {t} nm.", "1")
           for t in (20, 40, 80, 160, 320)},
    },
    "sa_v": {
        "n_cells_total": _c("Cells in the crop.", "count", "int"),
        "n_cells_passing": _c("Cells of at least the minimum volume (2.56e6 nm^3).", "count", "int"),
        "total_cell_volume_nm3": _c("Volume of the passing cells.", "nm^3"),
        "total_ecs_facing_sa_nm2": _c("Voxel-face area of the passing cells against ECS.", "nm^2"),
        "total_cell_cell_sa_nm2": _c("Voxel-face area of the passing cells against another cell "
                                     "(each face counted for both cells).", "nm^2"),
        "total_outer_sa_nm2": _c("Voxel-face area of the passing cells on the crop's faces.",
                                 "nm^2"),
        "cell_density_per_um3": _c("Passing cells per um^3 of crop.", "1/um^3"),
        "sa_v_ecs_per_nm": _c("total_ecs_facing_sa_nm2 / total_cell_volume_nm3.", "1/nm"),
    },
    "topology": {
        "n_cells_considered": _c("Cells in the crop.", "count", "int"),
        "n_cells_included": _c("Cells of the minimum volume with ECS-facing membrane away from "
                               "the crop's faces.", "count", "int"),
        "total_ecs_surface_nm2": _c("Mesh area of the crop's ECS-facing membrane.", "nm^2"),
        "curvature_abs_median_per_nm": _c("Median |H| over the membrane's vertices farther than "
                                          "[suite] curvature_face_trim_nm (60 nm by default) "
                                          "from the crop's faces (Metric 8's 1-ring cotangent "
                                          "H, pooled over the cells).", "1/nm"),
        "curvature_abs_p25_per_nm": _c("25th percentile of that |H|.", "1/nm"),
        "curvature_abs_p75_per_nm": _c("75th percentile of that |H|.", "1/nm"),
        "curvature_signed_median_per_nm": _c("Median of the signed H (> 0: convex, bulging into "
                                             "the ECS).", "1/nm"),
        "curvature_signed_p10_per_nm": _c("10th percentile of the signed H.", "1/nm"),
        "curvature_signed_p90_per_nm": _c("90th percentile of the signed H.", "1/nm"),
        "curvature_std_per_nm": _c("Standard deviation of |H| (the study's label: '|H| std').",
                                   "1/nm"),
        "curvature_iqr_per_nm": _c("curvature_abs_p75_per_nm - curvature_abs_p25_per_nm.",
                                   "1/nm"),
        "fraction_convex": _c("Share of those vertices with H above the flat cut ([suite] "
                              "flat_curvature_per_nm, 0.002 /nm by default).", "1"),
        "fraction_concave": _c("Share with H below minus the flat cut.", "1"),
        "fraction_flat": _c("Share with |H| at most the flat cut.", "1"),
        "roughness_rms_nm_p30": _c("Area-weighted RMS deviation of the membrane from itself "
                                   "smoothed at 30 nm (Gaussian scale).", "nm"),
        "roughness_rms_nm_p60": _c("The same, smoothed at 60 nm.", "nm"),
        "roughness_rms_nm_p120": _c("The same, smoothed at 120 nm.", "nm"),
        "protrusion_density_per_um2": _c("Local maxima of the deviation from a 200 nm "
                                         "smoothing that stand more than 10 nm above the lowest "
                                         "deviation within 100 nm (by default: [suite] "
                                         "protrusion_smoothing_nm, protrusion_amplitude_nm, "
                                         "protrusion_radius_nm), per um^2 of the membrane "
                                         "they were counted on (extrema_area_um2); in rows "
                                         "imported from the study, which have no such area, "
                                         "per um^2 of the whole ECS-facing membrane "
                                         "(total_ecs_surface_nm2).", "1/um^2"),
        "indentation_density_per_um2": _c("Local minima of the same deviation more than 10 nm "
                                          "below the highest within 100 nm, per um^2 of the "
                                          "same membrane.", "1/um^2"),
        "extrema_area_um2": _c("Area of the membrane the extrema were counted on: farther than "
                               "1.5 x the 200 nm smoothing (by default) from every crop face, where the "
                               "smoothing sees whole membrane (the densities' denominator; small "
                               "in a small crop, where the densities rest on few counts).",
                               "um^2"),
        "protrusion_count": _c("Protrusions counted (empty where no membrane lay far enough "
                               "from the crop's faces to count them: not looked for, not none).",
                               "count", "int"),
        "indentation_count": _c("Indentations counted (empty likewise).", "count", "int"),
    },
}

#: Scopes of the suite's per-crop tables: the crop's own voxel, and the common matched voxel.
SUITE_SCOPES = ("native", "matched")

_STATS_DOCS: Mapping[str, Column] = {
    "metric": _c("The suite metric (its per-crop table).", "text", "str"),
    "column": _c("The per-crop column compared.", "text", "str"),
    "label": _c("Short label of the column.", "text", "str"),
    "group_type": _c("'tissue' or 'region_group'.", "text", "str"),
    "group_value": _c("The tissue or the region group (a region group's name that two tissues "
                      "share would be followed by its tissue, as in 'lateral (Kidney)').", "text", "str"),
    "n_chem": _c("Chemical crops with a finite value.", "count", "int"),
    "n_hpf": _c("Rapid HPF crops with a finite value.", "count", "int"),
    "chem_median": _c("Median over the Chemical crops.", ROW_UNIT),
    "chem_ci_lo": _c("Lower end of the exact 95% percentile-bootstrap interval of chem_median.",
                     ROW_UNIT),
    "chem_ci_hi": _c("Upper end of that interval.", ROW_UNIT),
    "hpf_median": _c("Median over the Rapid HPF crops.", ROW_UNIT),
    "hpf_ci_lo": _c("Lower end of the exact 95% bootstrap interval of hpf_median.", ROW_UNIT),
    "hpf_ci_hi": _c("Upper end of that interval.", ROW_UNIT),
    "diff_median": _c("chem_median - hpf_median.", ROW_UNIT),
    "diff_ci_lo": _c("Lower end of the exact 95% bootstrap interval of the difference (the two "
                     "preps resampled independently).", ROW_UNIT),
    "diff_ci_hi": _c("Upper end of that interval.", ROW_UNIT),
    "mw_u": _c("Mann-Whitney U of the Chemical crops: pairs where Chemical is higher, ties 1/2.",
               "1"),
    "mw_p": _c("Two-sided exact permutation p-value of the Mann-Whitney test (ties handled "
               "exactly). The study's table gives scipy's default here (a normal approximation "
               "when values tie or both preparations hold more than 8 crops).", "1"),
    "cliff_delta": _c("Cliff's delta 2U/(n_chem n_hpf) - 1; > 0: Chemical higher.", "1"),
    "direction": _c("'approx' when |delta| < 0.147, else 'Chem>HPF' or 'HPF>Chem'.", "text", "str"),
    "ci_method": _c("How the intervals were obtained ('exact bootstrap').", "text", "str"),
    "p_method": _c("How the p-value was obtained ('exact').", "text", "str"),
    "mw_q": _c("Benjamini-Hochberg q-value of mw_p over every row of this table (one scope: "
               "all measures, tissues and region groups): the false-discovery-rate level at "
               "which the row would count as a difference.", "1"),
}

_CONSILIENCE_DOCS: Mapping[str, Column] = {
    "tissue": PER_CROP_COLUMNS["tissue"],
    "region_group": _c("Region group holding both preps.", "text", "str"),
    "n_chem": _c("Chemical crops of the group.", "count", "int"),
    "n_hpf": _c("Rapid HPF crops of the group.", "count", "int"),
    "m5_chem_nm": _c("Median over the Chemical crops of the per-crop median Voronoi gap "
                     "(Metric 5, percentiles_nm_p50 of matched_voronoi_gap: every crop on one voxel, as "
                     "Metric 8 is).", "nm"),
    "m5_hpf_nm": _c("The same over the Rapid HPF crops.", "nm"),
    "m8_chem_nm": _c("Median over the Chemical crops of the per-crop median contact gap g "
                     "(Metric 8, gap_p50_nm).", "nm"),
    "m8_hpf_nm": _c("The same over the Rapid HPF crops.", "nm"),
    "m5_over_m8_chem": _c("m5_chem_nm / m8_chem_nm.", "1"),
    "m5_over_m8_hpf": _c("m5_hpf_nm / m8_hpf_nm.", "1"),
    "m5_delta": _c("Cliff's delta, Chemical vs HPF, of Metric 5.", "1"),
    "m8_delta": _c("Cliff's delta, Chemical vs HPF, of Metric 8.", "1"),
    "agree": _c("Whether the two deltas give the same direction label (negligible, 'approx', "
                "below 0.147 in absolute value, else the sign); n/a (empty in the CSV) when a "
                "preparation has fewer than two crops.", "1", "bool"),
}


def _suite_docs() -> dict[str, Mapping[str, Column]]:
    out: dict[str, Mapping[str, Column]] = {}
    for scope in SUITE_SCOPES:
        for metric, columns in _SUITE_METRIC_COLUMNS.items():
            extra = _MATCHED if scope == "matched" else {}
            out[f"{scope}_{metric}"] = {**_LABELS, **_VOXEL, **columns, **extra}
    return out


#: Columns of the per-crop tables under results/suite/ (``<scope>_<metric>``, the study's file
#: names and columns). The study's own files carry a few more columns (e.g. ``ecs_bm_voxels``),
#: read by inference.
SUITE_COLUMNS: Mapping[str, Mapping[str, Column]] = _suite_docs()

#: Columns of the suite's aggregate tables, written under results/tables/ beside the Metric 8
#: tables: the statistics per scope (the study's ``stats_native.csv`` schema, plus how each
#: figure was obtained) and the consilience table.
SUITE_TABLE_COLUMNS: Mapping[str, Mapping[str, Column]] = {
    **{f"suite_stats_{scope}": _STATS_DOCS for scope in SUITE_SCOPES},
    "consilience": _CONSILIENCE_DOCS,
}

#: Columns of every table under results/tables/: Metric 8's and the wider suite's.
TABLE_COLUMNS: Mapping[str, Mapping[str, Column]] = {**METRIC8_TABLE_COLUMNS, **SUITE_TABLE_COLUMNS}


def suite_column_doc(table: str, column: str) -> Column | None:
    """The doc of ``column`` of the per-crop suite table ``table``: :data:`SUITE_COLUMNS`', or for
    a roughness scale or contact threshold of a build's own ``[suite]`` (``roughness_rms_nm_p40``,
    ``contact_fractions_p25``), one written for it; None for a column the suite does not write."""
    doc = SUITE_COLUMNS.get(table, {}).get(column)
    if doc is not None or table not in SUITE_COLUMNS:
        return doc
    from sitegen.suite_stats import CONTACT_PREFIX, ROUGHNESS_PREFIX, scale_of

    scale = scale_of(column, ROUGHNESS_PREFIX)
    if scale is not None and table.endswith("_topology"):
        return _c("Area-weighted RMS deviation of the membrane from itself smoothed at "
                  f"{scale:g} nm (Gaussian scale; [suite] roughness_scales_nm).", "nm")
    threshold = scale_of(column, CONTACT_PREFIX)
    if threshold is not None and table.endswith("_voronoi_gap"):
        return _c(f"Share of boundary faces with a gap below {threshold:g} nm ([suite] "
                  "contact_thresholds_nm).", "1")
    return None


#: The per-crop suite tables are keyed by crop like the per-crop table (a crop page quotes them).
TABLE_KEYS = {**TABLE_KEYS, **_suite_keys()}
