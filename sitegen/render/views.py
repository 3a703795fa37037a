"""Number views: how a store value becomes page text, with the sync attributes (the contract
in :mod:`sitegen.render.site`).

A template never rounds or computes: it receives, from here, the text ``fmt`` made and the
``data-table`` / ``data-key`` / ``data-column`` (or ``data-figure``) attributes that let
``sitegen check`` find the value again.
"""

from __future__ import annotations

import math
import re
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd
from markupsafe import Markup

from sitegen.render.format import MISSING, fmt, kind_of
from sitegen.schema import PER_CROP_COLUMNS, TABLE_COLUMNS, TABLE_KEYS

__all__ = ["empty_table_text", "named_cell", "named_cells", "TABLE_KEYS", "SHOWN_COLUMNS", "CROP_STAT_COLUMNS", "CROP_SUITE_COLUMNS", "crop_suite_columns", "crop_provenance",
           "column_header", "display_units", "is_text_column", "text_cell", "row_key", "number_attrs", "number_text", "RowView",
           "table_rows", "table_view", "measured_value", "measured_span", "MISSING"]


#: Columns shown in each rendered table (the CSV download has them all).
_SUMMARY_SHOWN = ("abs_curvature_p50_nm-1", "abs_deviation_p50_nm", "gap_p50_nm", "gap_bounded_frac")
SHOWN_COLUMNS: dict[str, tuple[str, ...]] = {
    "overall": ("tissue", "prep", "n_crops",
                *[f"{c}_{s}" for c in _SUMMARY_SHOWN for s in ("median", "iqr_lo", "iqr_hi")
                  if not (c == "gap_bounded_frac" and s != "median")]),
    "region_matched": ("tissue", "region_group", "prep", "n_crops",
                       *[f"{c}_{s}" for c in _SUMMARY_SHOWN[:3] for s in ("median", "iqr_lo", "iqr_hi")],
                       "gap_bounded_frac_median"),
    # The crop's own |H| and |d| beside their ratios, as the paper's table has them; the study's
    # sentence (its "reason", rounded as the study printed it) is in the CSV download.
    "outliers": ("crop", "tissue", "region_group", "prep", "channel", "abs_curvature_p50_nm-1",
                 "H_ratio", "group_median_H", "abs_deviation_p50_nm", "d_ratio", "group_median_d",
                 "group_n"),
    "sensitivity": ("tissue", "region_group", "n_chem", "n_hpf", "H_ratio_chem_over_hpf",
                    "d_ratio_chem_over_hpf", "g_ratio_chem_over_hpf", "n_chem_no_outliers",
                    "n_hpf_no_outliers", "H_ratio_chem_over_hpf_no_outliers",
                    "d_ratio_chem_over_hpf_no_outliers", "g_ratio_chem_over_hpf_no_outliers",
                    "n_changed"),
    "effect_sizes": ("tissue", "region_group", "metric", "n_chem", "n_hpf", "cliffs_delta",
                     "score95_lo", "score95_hi", "ci95_lo", "ci95_hi", "mann_whitney_p",
                     "mann_whitney_q", "ci_method"),
}
SHOWN_COLUMNS["suite_stats_native"] = SHOWN_COLUMNS["suite_stats_matched"] = (
    "label", "group_value", "n_chem", "n_hpf", "chem_median", "chem_ci_lo", "chem_ci_hi",
    "hpf_median", "hpf_ci_lo", "hpf_ci_hi", "cliff_delta", "mw_p", "mw_q", "direction")
SHOWN_COLUMNS["consilience"] = (
    "tissue", "region_group", "n_chem", "n_hpf", "m5_chem_nm", "m5_hpf_nm", "m8_chem_nm",
    "m8_hpf_nm", "m5_delta", "m8_delta", "agree")
SHOWN_COLUMNS["overall_no_outliers"] = SHOWN_COLUMNS["overall"]
#: A second view of a table, ``"<table>:<view>"`` (Results' ``results_table(..., view=...)``):
#: the per-tissue shares of convex and protruding vertices, which the headline table leaves out.
SHOWN_COLUMNS["overall:shares"] = (
    "tissue", "prep", "n_crops",
    *[f"{c}_{s}" for c in ("frac_convex", "frac_protrusion") for s in ("median", "iqr_lo", "iqr_hi")])
SHOWN_COLUMNS["region_matched_no_outliers"] = SHOWN_COLUMNS["region_matched"]
#: Every crop's row on Results, its name linking to its page: the headline medians and bd-clip,
#: as the gallery's cards give them, in one table a reader can sort.
SHOWN_COLUMNS["per_crop"] = ("crop", "tissue", "prep", "region_group", *_SUMMARY_SHOWN[:3],
                             "gap_bounded_frac", "frac_convex", "frac_protrusion")

CROP_STAT_COLUMNS = (
    "voxel_nm", "native_voxel_nm", "coarse_flag", "patch_faces", "total_faces", "ecs_facing_frac", "ecs_frac", "gap_bounded_frac",
    "n_curvature_kept", "n_gap_kept", "curvature_p10_nm-1", "curvature_p50_nm-1",
    "curvature_p90_nm-1", "abs_curvature_p50_nm-1", "abs_curvature_p90_nm-1", "frac_convex",
    "frac_concave", "deviation_p10_nm", "deviation_p50_nm", "deviation_p90_nm",
    "abs_deviation_p50_nm", "abs_deviation_p90_nm", "frac_protrusion", "frac_indent",
    "gap_p10_nm", "gap_p50_nm", "gap_p90_nm", "gap_clim_lo_nm", "gap_clim_hi_nm", "cell_id",
    "n_cells", "ecs_cell_overlap_voxels",
)

#: The wider suite's values on a crop page: (metric table, column, label), native and matched.
CROP_SUITE_COLUMNS = (
    ("volume_fraction", "ecs_fraction", "ECS volume fraction"),
    ("ecs_width", "narrow_percentiles_nm_p50", "median half-width w of the narrow ECS (nm)"),
    ("voronoi_gap", "percentiles_nm_p50", "median Voronoi gap (nm)"),
    ("voronoi_gap", "contact_fractions_p40", "share of Voronoi faces under 40 nm"),
    ("sa_v", "sa_v_ecs_per_nm", "ECS-facing S/V (1/nm)"),
    ("sa_v", "cell_density_per_um3", "cells per µm³"),
    ("topology", "roughness_rms_nm_p30", "roughness at 30 nm (nm)"),
    ("topology", "roughness_rms_nm_p60", "roughness at 60 nm (nm)"),
    ("topology", "roughness_rms_nm_p120", "roughness at 120 nm (nm)"),
    ("topology", "protrusion_density_per_um2", "protrusions per µm²"),
    ("topology", "indentation_density_per_um2", "indentations per µm²"),
    ("topology", "protrusion_count", "protrusions counted"),
    ("topology", "extrema_area_um2", "membrane they were counted on (µm²)"),
    ("topology", "indentation_count", "indentations counted"),
    # The whole crop's membrane at the suite's voxel, with a flat class: not the analysed
    # cell's frac_convex (H > 0 on its patch at 16 nm) shown above them.
    ("topology", "curvature_abs_median_per_nm", "median |H|, membrane of all cells (1/nm)"),
    ("topology", "fraction_convex", "convex share, all cells (H > flat cut)"),
    ("topology", "fraction_flat", "flat share, all cells (|H| <= flat cut)"),
    ("topology", "fraction_concave", "concave share, all cells (H < -flat cut)"),
)


def crop_suite_columns(suite: Mapping[str, pd.DataFrame]) -> list[tuple[str, str, str]]:
    """:data:`CROP_SUITE_COLUMNS` for a store's per-crop suite tables (``suite``, by name):
    the roughness at each scale the tables hold, and the contact share under 40 nm where the
    tables hold it, else under the smallest threshold they hold."""
    from sitegen.suite_stats import CONTACT_PREFIX, ROUGHNESS_PREFIX, display_label, scales_in

    def held(metric: str, prefix: str) -> list[float]:
        return scales_in([c for scope in ("native", "matched")
                          for c in getattr(suite.get(f"{scope}_{metric}"), "columns", ())], prefix)

    scales, thresholds = held("topology", ROUGHNESS_PREFIX), held("voronoi_gap", CONTACT_PREFIX)
    out: list[tuple[str, str, str]] = []
    for metric, column, label in CROP_SUITE_COLUMNS:
        if column.startswith(ROUGHNESS_PREFIX) and scales:
            if column == f"{ROUGHNESS_PREFIX}30":
                out += [(metric, f"{ROUGHNESS_PREFIX}{v:g}",
                         display_label(f"{ROUGHNESS_PREFIX}{v:g}")) for v in scales]
        elif column.startswith(CONTACT_PREFIX) and thresholds:
            t = 40.0 if 40.0 in thresholds else thresholds[0]
            contact = f"{CONTACT_PREFIX}{t:g}"
            out.append((metric, contact, display_label(contact)))
        else:
            out.append((metric, column, label))
    return out

_SHORT = {
    "abs_curvature_p50_nm-1": "|H|", "abs_deviation_p50_nm": "|d|", "gap_p50_nm": "g",
    "gap_bounded_frac": "bd-clip", "frac_convex": "convex", "frac_protrusion": "protrusion",
}
_STAT = {"median": "median", "iqr_lo": "Q1", "iqr_hi": "Q3"}
#: Headers of the wider suite's tables, whose column names are the study's.
_PLAIN = {
    "label": "measure", "group_value": "group", "chem_median": "Chem median",
    "chem_ci_lo": "Chem 95% lo", "chem_ci_hi": "Chem 95% hi", "hpf_median": "HPF median",
    "hpf_ci_lo": "HPF 95% lo", "hpf_ci_hi": "HPF 95% hi", "cliff_delta": "delta",
    "mw_p": "p", "mw_q": "q (BH)",
    # The consilience table: the two gaps by their names (Metric 8 is the whole mesh analysis,
    # of which g is one channel).
    "m5_chem_nm": "Voronoi gap Chem", "m5_hpf_nm": "Voronoi gap HPF",
    "m8_chem_nm": "g Chem", "m8_hpf_nm": "g HPF", "m5_delta": "delta Voronoi",
    "m8_delta": "delta g",
    # The outlier table: ratios and medians of the per-crop |H| and |d| (never the signed H).
    "H_ratio": "|H| ratio", "d_ratio": "|d| ratio", "group_median_H": "group median |H|",
    "group_median_d": "group median |d|", "group_n": "group n",
    "abs_curvature_p50_nm-1": "crop's |H|", "abs_deviation_p50_nm": "crop's |d|",
    "score95_lo": "score 95% lo", "score95_hi": "score 95% hi",
    "ci95_lo": "bootstrap 95% lo", "ci95_hi": "bootstrap 95% hi",
    # Plain words for the remaining identifiers (the CSV keeps the names, the tooltip both).
    "n_crops": "crops", "region_group": "region group", "n_chem": "n Chem", "n_hpf": "n HPF",
    "n_chem_no_outliers": "n Chem (excl.)", "n_hpf_no_outliers": "n HPF (excl.)",
    "n_changed": "n changed", "cliffs_delta": "delta", "mann_whitney_p": "p",
    "mann_whitney_q": "q (BH)",
    "ci_method": "bootstrap method",
}
#: Plain labels of the per-crop columns a crop page lists (the column's name is in its tooltip).
_PLAIN_PER_CROP = {
    "voxel_nm": "working voxel", "working_voxel_nm": "working voxel z,y,x",
    "native_voxel_nm": "native voxel z,y,x",
    "coarse_flag": "coarser than the working grid", "patch_faces": "patch faces",
    "total_faces": "faces of the whole cell's mesh", "ecs_facing_frac": "ECS-facing share of the mesh",
    "ecs_frac": "ECS volume fraction", "n_curvature_kept": "vertices kept for H",
    "n_deviation_kept": "vertices kept for d", "n_gap_kept": "vertices kept for g",
    "curvature_p10_nm-1": "H p10", "curvature_p50_nm-1": "H median", "curvature_p90_nm-1": "H p90",
    "abs_curvature_p50_nm-1": "|H| median", "abs_curvature_p90_nm-1": "|H| p90",
    "frac_convex": "convex share (H > 0)", "frac_concave": "concave share (H < 0)",
    "deviation_p10_nm": "d p10", "deviation_p50_nm": "d median", "deviation_p90_nm": "d p90",
    "abs_deviation_p50_nm": "|d| median", "abs_deviation_p90_nm": "|d| p90",
    "frac_protrusion": "protrusion share (d > 0)", "frac_indent": "indentation share (d < 0)",
    "gap_p10_nm": "g p10", "gap_p50_nm": "g median", "gap_p90_nm": "g p90",
    "gap_clim_lo_nm": "g colour scale, low end", "gap_clim_hi_nm": "g colour scale, high end",
    "cell_id": "analysed cell (id)", "n_cells": "cells in the crop",
    "ecs_cell_overlap_voxels": "voxels labelled both ECS and cell",
}


def _column_docs(table: str) -> Mapping[str, Any]:
    """The schema's documentation of a store table's columns, by column name."""
    return PER_CROP_COLUMNS if table == "per_crop" else TABLE_COLUMNS.get(table, {})


def is_text_column(table: str, column: str) -> bool:
    doc = _column_docs(table).get(column)
    return doc is not None and doc.dtype in ("str", "bool")


#: How the effect-size table's metric keys are shown: the measures its deltas compare.
EFFECT_METRIC_LABELS = {"H": "|H|", "d": "|d|", "g": "g"}
#: What an outlier candidate was flagged on (the outliers table's ``channel``), in the words of
#: its cards and of the paper's table.
OUTLIER_CHANNEL_LABELS = {"H": "|H|", "d": "|d|", "both": "|H| and |d|"}


def text_cell(value: Any) -> str:
    """The shown text of a text or flag column: yes / no for a flag, the value as written else,
    and a missing value (None, NaN, pandas' NA) as the formatter's :data:`MISSING`, as the
    paper's table prints it (str() printed Python's "None")."""
    if value is None or (pd.api.types.is_scalar(value) and not isinstance(value, str)
                         and pd.isna(value)):
        return MISSING
    return ("yes" if value else "no") if isinstance(value, (bool, np.bool_)) else str(value)


_UNIT_SIGNS = (("um^3", "µm³"), ("um^2", "µm²"), ("nm^3", "nm³"), ("nm^2", "nm²"))


def display_units(text: str) -> str:
    """A schema text (ASCII units, as the CSV files' documentation writes them) for a page:
    ``um^3`` as ``µm³``, ``nm^2`` as ``nm²``, as the rest of the site writes units."""
    for ascii_unit, sign in _UNIT_SIGNS:
        text = text.replace(ascii_unit, sign)
    return text


#: How a column's unit reads in its tooltip and definition: a label has none, and a
#: dimensionless value says so (the schema writes it "1").
_UNIT_WORDS = {"text": None, "1": "dimensionless"}


def column_tip(column: str, doc) -> str:
    """A column's tooltip: its name, its meaning and its unit, from its schema ``doc`` (a
    :class:`sitegen.schema.Column`; None: the name alone)."""
    if doc is None:
        return column
    # A flag's unit is no unit at all: it says yes or no (stored as True / False).
    unit = "yes/no" if doc.dtype == "bool" else _UNIT_WORDS.get(doc.unit, doc.unit)
    return display_units(f"{column}: {doc.meaning}" + (f" [{unit}]" if unit else ""))


def column_meaning(column: str, doc) -> str:
    """A column's meaning and unit, as its tooltip gives them after its name; for a column the
    schema does not document, "not documented" (every column of a store table is, see
    :mod:`sitegen.schema`, and a test holds them to it)."""
    if doc is None:
        return "not documented"
    return column_tip(column, doc)[len(column) + 2:]


def column_header(table: str, column: str) -> tuple[str, str]:
    """(short label, tooltip) of a column, from :mod:`sitegen.schema`."""
    doc = _column_docs(table).get(column)
    tip = column_tip(column, doc)
    label = _PLAIN.get(column, column)
    if table == "per_crop":
        label = _PLAIN_PER_CROP.get(column, label)
    for base, short in _SHORT.items():
        for suffix, stat in _STAT.items():
            if column == f"{base}_{suffix}":
                label = f"{short} {stat}"
    label = label.replace("_ratio_chem_over_hpf", " Chem/HPF").replace("_no_outliers", " (excl.)")
    if label.startswith(("H Chem/HPF", "d Chem/HPF")):  # ratios of the medians of |H| and |d|
        label = f"|{label[0]}|{label[1:]}"
    for base, short in _SHORT.items():  # a ratio column, "|H| Chem/HPF"; bd-clip by its name
        if label.startswith(base + " ") or (label == base == "gap_bounded_frac"):
            label = short + label[len(base):]
    # A dimensioned column says its unit in the header itself, not only in the tooltip (which a
    # touch screen never shows). Ratios, fractions and counts are dimensionless.
    if doc is not None and doc.unit in ("nm", "1/nm") and "_ratio_" not in column:
        label = f"{label} ({doc.unit})"
    return label, tip



def no_kind_choice(column: str) -> str:
    """Why a page cannot pass a kind with a store number: the site and the paper print a column
    the same way everywhere, so its kind is the column's own."""
    return (f"a table's number is rounded as its column's kind ({column!r}: "
            f"{kind_of(column)!r}, sitegen.render.format.COLUMN_KINDS), the same on every page and "
            "in the paper; leave out the kind")


def row_key(table: str, row: Mapping[str, Any]) -> str:
    return "|".join(str(row[k]) for k in TABLE_KEYS[table])


def number_attrs(table: str, key: str, column: str) -> Markup:
    return Markup('data-table="{}" data-key="{}" data-column="{}"').format(table, key, column)


def number_text(value: Any, column: str) -> str:
    return fmt(value, kind_of(column))


class RowView:
    """One table row as a template sees it: labels escaped, numbers as spans, nothing to compute."""

    def __init__(self, table: str, row: Mapping[str, Any],
                 wrap: Callable[[Markup], Markup] | None = None):
        self.table = table
        self._row = row
        self.key = row_key(table, row)
        # In a Markdown page every span is stashed: its data-key holds '|', a table cell separator.
        self._wrap = wrap or (lambda m: m)

    def label(self, column: str) -> str:
        value = self._row.get(column, "")
        return "" if value is None or (isinstance(value, float) and math.isnan(value)) else str(value)

    def num(self, column: str, kind: str | None = None) -> Markup:
        from sitegen.errors import PageError

        if kind is not None:
            raise PageError(no_kind_choice(column))
        if column not in self._row:
            raise PageError(f"table {self.table!r} has no column {column!r} (columns: "
                            f"{', '.join(map(str, self._row))})")
        return self._wrap(Markup("<span {}>{}</span>").format(
            number_attrs(self.table, self.key, column), number_text(self._row[column], column)))

    def with_unit(self, column: str, unit: str) -> Markup:
        """:meth:`num` and its unit ('48.0 nm'), written as the tables' headers write it; a
        missing value is 'n/a' alone, not 'n/a nm'."""
        number = self.num(column)
        if number_text(self._row[column], column) == MISSING:
            return number
        return number + Markup("\u00a0") + unit

    def __getitem__(self, column: str) -> Markup:
        return self.num(column)



def table_rows(frame: pd.DataFrame, table: str, wrap=None) -> list[RowView]:
    """Every row of ``frame`` (store table ``table``) as a :class:`RowView`."""
    return [RowView(table, r, wrap) for r in frame.to_dict("records")]


#: A results table of more rows than this scrolls in a box no taller than the screen, its
#: header row kept in view: further down the suite's 110 rows a reader saw bare columns of
#: numbers and could not tell delta from p from q.
TALL_TABLE_ROWS = 20


#: The mark after a median gap of one working voxel, the grid's floor, in the every-crop table
#: (the site's, and the paper's as ``$^{\ddagger}$``), and the words a screen reader says for it.
GAP_FLOOR_MARK = "\u2021"
GAP_FLOOR_WORDS = "at the grid's floor"


def gap_floor_voxels(floors: Mapping[str, float], working_voxel_nm: float, *,
                     thin_space: str = " ", name: Callable[[str], str] = str) -> str:
    """The floor the gap-floor note quotes, unit included: the working voxel, and, for the
    marked crops among ``floors`` (crop: floor in nm, as ``sitegen.stats.gap_floor_crops``
    gives them) that were analysed at their own coarser voxel, their own floor and names,
    e.g. '16 nm; 32 nm for crop7, analysed at its own coarser voxel'."""
    from sitegen.render.quantities import and_list
    from sitegen.stats import own_floors

    own: dict[str, list[str]] = {}
    for crop, nm in sorted(own_floors(floors, working_voxel_nm).items(),
                           key=lambda item: (item[1], item[0])):
        own.setdefault(fmt(nm, "parameter"), []).append(name(crop))
    parts = [f"{fmt(working_voxel_nm, 'parameter')}{thin_space}nm"]
    parts += [f"{value}{thin_space}nm for {and_list(crops)}, analysed at "
              f"{'its' if len(crops) == 1 else 'their'} own coarser voxel"
              for value, crops in own.items()]
    return "; ".join(parts)


def gap_floor_note(voxel: str, *, g: str = "g") -> str:
    """What the gap-floor mark means, for the note under a table that carries it; ``voxel``
    is the floor as printed, unit included (:func:`gap_floor_voxels`). The paper's per-crop
    caption says it in the same words, with ``g="$g$"`` and LaTeX in ``voxel``."""
    return (f"{g} {GAP_FLOOR_WORDS}: the crop's median gap is one working voxel "
            f"({voxel}), the least {g} reads where membranes do not touch, so "
            "it says only that the membrane comes within one voxel of another cell.")


def table_view(frame: pd.DataFrame, table: str, view: str | None = None,
               links: Mapping[str, str] | None = None,
               badges: Mapping[str, Mapping[str, str]] | None = None,
               marks: Mapping[str, Mapping[str, Mapping[str, str]]] | None = None
               ) -> dict[str, Any]:
    """Headers and cells of a rendered table; each number cell carries the sync attributes.
    ``view`` picks another set of the table's columns (``SHOWN_COLUMNS["<table>:<view>"]``);
    ``links`` maps a ``crop`` cell's text to the URL its name links to (a crop's page);
    ``badges`` maps it to a badge set after the name (``text``, ``title``, ``href``: the
    outlier candidates of the every-crop table, linking to the candidates' table); ``marks``
    maps it to {column: mark}, a mark set after that row's number in that column (``symbol``,
    ``words`` for a screen reader, ``title``, ``note``: the median gaps at the grid's floor),
    and each mark's note is said once under the table (``notes``)."""
    columns = [c for c in SHOWN_COLUMNS[f"{table}:{view}" if view else table] if c in frame.columns]
    headers = [dict(zip(("label", "tip"), column_header(table, c)), column=c) for c in columns]
    rows = []
    for record in frame.to_dict("records"):
        key = row_key(table, record)
        cells = []
        for c in columns:
            if c == "label" and table.startswith("suite_stats") and "column" in record:
                # The study's label is the row's key; the page prints what the measure is.
                from sitegen.suite_stats import display_label

                text = display_label(str(record["column"]), record[c])
                cells.append({"text": text_cell(text), "attrs": None, "column": c})
            elif c == "channel" and table == "outliers":
                # 'both' in the CSV; "|H| and |d|" on the cards and in the paper's table.
                text = OUTLIER_CHANNEL_LABELS.get(str(record[c]), record[c])
                cells.append({"text": text_cell(text), "attrs": None, "column": c})
            elif c == "metric" and table == "effect_sizes":
                # The deltas compare the crops' |H| and |d| (the CSV keeps the key 'H', 'd'),
                # as the paper's table and the heat map name them.
                text = EFFECT_METRIC_LABELS.get(str(record[c]), record[c])
                cells.append({"text": text_cell(text), "attrs": None, "column": c})
            elif is_text_column(table, c):
                cells.append({"text": text_cell(record[c]), "attrs": None, "column": c,
                              "href": (links or {}).get(str(record[c])) if c == "crop" else None,
                              "badge": (badges or {}).get(str(record[c])) if c == "crop" else None})
            else:
                mark = ((marks or {}).get(str(record.get("crop", "")), {}).get(c)
                        if table == "per_crop" else None)
                cells.append({"text": number_text(record[c], c),
                              "attrs": number_attrs(table, key, c), "column": c, "mark": mark})
        rows.append({"key": key, "cells": cells})
    # The leading text columns name the row: row headers for a screen reader, and on a narrow
    # screen, where only one column stays in view as the table scrolls, one merged label
    # ("Liver · Chemical") stands in for them.
    n_keys = next((i for i, c in enumerate(columns) if not is_text_column(table, c)), len(columns))
    # Where the table's own key leads and names a row alone (a crop's name), the text columns
    # after it are columns like the others: on a phone the outliers' merged label was "crop1044
    # · Liver · Hepatocyte lateral · Chemical · both", five lines tall in its narrow column.
    own = tuple(TABLE_KEYS.get(table, ()))
    if own and len(own) < n_keys and tuple(columns[:len(own)]) == own:
        n_keys = len(own)
    for row in rows:
        for i, cell in enumerate(row["cells"]):
            cell["row_header"] = i < n_keys
            cell["first_key"] = i == 0 < n_keys
            cell.setdefault("href", None)
            cell.setdefault("badge", None)
            cell.setdefault("mark", None)
        row["label"] = " · ".join(str(c["text"]) for c in row["cells"][:n_keys] if str(c["text"]))
        # The merged label (a narrow screen's only key cell) links where its crop's name does.
        row["href"] = next((c["href"] for c in row["cells"][:n_keys] if c.get("href")), None)
        row["badge"] = next((c["badge"] for c in row["cells"][:n_keys] if c.get("badge")), None)
    # The every-crop table's text columns after the crop's name (tissue, prep, region group)
    # set the numbers a phone's width away: there they are said under the name instead
    # ("Cortex · Chemical"), their own columns hidden, so that a crop's context and its
    # numbers are seen together (site.css).
    n_context = 0
    if table == "per_crop" and n_keys == 1:
        n_context = next((i for i, c in enumerate(columns) if not is_text_column(table, c)),
                         len(columns)) - n_keys
    for h in headers:
        h["context"] = False
    for h in headers[n_keys:n_keys + n_context]:
        h["context"] = True
    for row in rows:
        shown = row["cells"][n_keys:n_keys + n_context]
        for cell in row["cells"]:
            cell["context"] = False
        for cell in shown:
            cell["context"] = True
        row["context"] = " · ".join(str(c["text"]) for c in shown if str(c["text"]))
    merged = " · ".join(h["label"] for h in headers[:n_keys]) if n_keys > 1 else None
    # The download holds every column of the store's table, the shown ones and the rest (the
    # convex shares of the per-tissue tables, the bootstrap's method...): each is defined on the
    # page too, by its name in the file.
    docs = _column_docs(table)
    more = [{"column": str(c), "meaning": column_meaning(str(c), docs.get(c))}
            for c in frame.columns if c not in columns]
    used = [cell["mark"] for row in rows for cell in row["cells"] if cell["mark"]]
    notes = list({m["symbol"]: {"symbol": m["symbol"], "note": m["note"]} for m in used}.values())
    return {"name": table, "headers": headers, "rows": rows, "csv": f"tables/{table}.csv",
            "merged_label": merged, "n_keys": n_keys, "more": more,
            "tall": len(rows) > TALL_TABLE_ROWS, "notes": notes}



def cell_fraction_mirror(frame: pd.DataFrame | None) -> int | None:
    """The crops of a ``native_volume_fraction`` table when every one of them has a cell volume
    fraction of one minus its ECS fraction (to 1e-6; the study's table holds them so), else
    None. The two rows of the suite's statistics are then one measure, delta negated and the
    same p, though both are rows of the table and of its q-values: the site and the paper say
    so."""
    if frame is None or not {"ecs_fraction", "cell_fraction"} <= set(frame):
        return None
    both = frame[["ecs_fraction", "cell_fraction"]].apply(pd.to_numeric, errors="coerce").dropna()
    if both.empty or not ((both["ecs_fraction"] + both["cell_fraction"] - 1.0).abs() < 1e-6).all():
        return None
    return len(both)


def measured_value(manifest: Mapping[str, Any], key: str) -> float | None:
    """``manifest["store"]["measurements"]["figures"][key]``, or None when not measured (the
    lookup the paper's numbers make, :func:`sitegen.render.quantities.measurement_figures`)."""
    from sitegen.render.quantities import figure_value, measurement_figures

    return figure_value(measurement_figures(manifest), key)


def measured_span(manifest: Mapping[str, Any], key: str, kind: str) -> Markup:
    """A measurement figure as ``<span data-figure="measurements" data-field="figures.<key>">``;
    its text is ``fmt`` of the value (MISSING when the store has not measured it)."""
    from sitegen.render.quantities import FIGURES_PATH

    return Markup('<span data-figure="{}" data-field="{}" data-kind="{}">{}</span>').format(
        FIGURES_PATH[0], ".".join((*FIGURES_PATH[1:], key)), kind,
        fmt(measured_value(manifest, key), kind))


def crop_provenance(per_crop: pd.DataFrame, manifest: Mapping[str, Any]) -> dict[str, int]:
    """Where the per-crop rows of a store come from, counted for the pages that must say so.

    ``computed``: rows this store's build analysed (their manifest entry has a fingerprint);
    ``synthetic``: those of them whose source is a phantom recipe (the offline demo's stand-ins
    for CellMap crops); ``elsewhere``: those read from a source outside the CellMap bucket (a
    project's own crops, on disk or another server; a copy of a bucket crop kept elsewhere
    counts here too, since the source alone cannot tell); ``imported``: rows the store holds
    without having computed them, such as the published study's table. ``rows`` is their total.
    """
    from sitegen.render.neuroglancer import bucket_crop

    entries = manifest.get("crops", {}) if isinstance(manifest, Mapping) else {}
    computed = synthetic = elsewhere = 0
    for crop in per_crop["crop"].astype(str) if "crop" in per_crop.columns else ():
        entry = entries.get(crop)
        if not isinstance(entry, Mapping) or not entry.get("fingerprint"):
            continue
        computed += 1
        source = entry.get("source", {})
        text = str(source.get("source", "") if isinstance(source, Mapping) else "")
        if text.startswith("phantom:"):
            synthetic += 1
        elif bucket_crop(text) is None:
            elsewhere += 1
    rows = int(len(per_crop))
    return {"rows": rows, "computed": computed, "synthetic": synthetic, "elsewhere": elsewhere,
            "imported": rows - computed}


def code_versions(per_crop: pd.DataFrame, manifest: Mapping[str, Any]) -> dict[str, list[str]]:
    """The analysis code that computed the store's per-crop rows, as the manifest records it:
    ``metric8`` and ``suite``, each the distinct code versions
    (:func:`sitegen.freshness.code_version`: sitegen's version and a hash of the analysis
    source files, ``0.1.0+analysis.b9b4834aba1b``), the most crops' first. More than one is a
    store some of whose crops were analysed by other code (a partial rebuild); none, a store
    whose rows are imported."""
    from collections import Counter

    entries = manifest.get("crops", {}) if isinstance(manifest, Mapping) else {}
    counts: dict[str, Counter] = {"metric8": Counter(), "suite": Counter()}
    for crop in per_crop["crop"].astype(str) if "crop" in per_crop.columns else ():
        entry = entries.get(crop)
        if not isinstance(entry, Mapping) or not entry.get("fingerprint"):
            continue
        for key, field in (("metric8", "code_version"), ("suite", "suite_code_version")):
            version = str(entry.get(field) or "")
            if version:
                counts[key][version] += 1
    return {key: [v for v, _ in sorted(c.items(), key=lambda vc: (-vc[1], vc[0]))]
            for key, c in counts.items()}


#: The kidney's tubule abbreviations of the study's region group names ("PCT lateral", "DCT
#: base"), which a page or caption spells out where a table names them.
TUBULE_ABBREVIATIONS = re.compile(r"\b(PCT|DCT)\b")


def names_tubules(region_groups) -> bool:
    """Whether a region group name among ``region_groups`` holds PCT or DCT as a word."""
    return any(TUBULE_ABBREVIATIONS.search(str(name)) for name in region_groups)


def empty_table_text(name: str, per_crop) -> str:
    """What an empty results table means. An empty outlier table is a finding (the screened groups
    hold no candidate), not an absence of groups, so it says how many groups were screened. The
    range of the screen is written with an en dash (the paper's escape sets it as
    ``\\textendash``), as a range is typeset, not with a hyphen."""
    if name != "outliers":
        return "No rows: no group qualifies."
    from sitegen import stats

    n = stats.screened_groups(per_crop) if len(per_crop) else 0
    if n == 0:
        return (f"No group (tissue, region group, preparation) holds {stats.OUTLIER_MIN_N} or more "
                "crops, so none was screened.")
    return (f"No crop flagged: {fmt(n, 'count')} group(s) of {stats.OUTLIER_MIN_N} or more crops "
            f"were screened, and every crop's |H| and |d| lie within "
            f"{fmt(stats.OUTLIER_LOW, 'ratio')}\u2013{fmt(stats.OUTLIER_HIGH, 'ratio')} times its group "
            "median.")


#: The |H| quantile columns of a suite topology row, with the share of vertices below each.
_ABS_QUARTILES = ((0.25, "curvature_abs_p25_per_nm"), (0.5, "curvature_abs_median_per_nm"),
                  (0.75, "curvature_abs_p75_per_nm"))


def flat_cut_bracket(topologies: Sequence[pd.DataFrame | None]) -> dict[str, Any] | None:
    """The interval of flat cuts c that every row of the suite's topology tables allows, read
    off its |H| quartiles and its flat share (the share of vertices with |H| <= c): a row whose
    flat share is above 1/4 (1/2, 3/4) puts c at or above its first quartile (median, third
    quartile) of |H|, and one whose share is below puts c below it. Returns ``lo``, ``hi`` and
    ``n``, the crops read, or None where the rows bound it on one side or none (or
    contradict each other). Applied to the study's published rows it recovers the cut the study
    left unstated; applied to sitegen's own it brackets the cut they were measured with."""
    lo, hi, crops = -np.inf, np.inf, set()
    for table in topologies:
        if table is None or "fraction_flat" not in table.columns:
            continue
        share = pd.to_numeric(table["fraction_flat"], errors="coerce")
        for level, column in _ABS_QUARTILES:
            if column not in table.columns:
                continue
            q = pd.to_numeric(table[column], errors="coerce")
            known = share.notna() & q.notna()
            above, below = q[known & (share > level)], q[known & (share < level)]
            if len(above):
                lo = max(lo, float(above.max()))
            if len(below):
                hi = min(hi, float(below.min()))
            crops |= set(table.loc[known, "crop"].astype(str)) if "crop" in table.columns else set()
    # A share above a level puts c at or above that quantile, one below puts it strictly
    # below: lo == hi is a contradiction too.
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo >= hi:
        return None
    return {"lo": lo, "hi": hi, "n": len(crops)}


def suite_origin(topology: pd.DataFrame | None) -> str | None:
    """Whose wider-suite rows a store holds, read off its ``native_topology`` table: sitegen's own
    (``"computed"``: they carry the area their extremes were counted on), the study's imported
    ones (``"imported"``), both (``"mixed"``), or None without a suite. The site's Methods and the
    paper's ``\\ifSitegenSuiteImported`` both follow it."""
    if topology is None or topology.empty:
        return None
    own = (pd.to_numeric(topology["extrema_area_um2"], errors="coerce").notna()
           if "extrema_area_um2" in topology.columns else pd.Series(False, index=topology.index))
    return "computed" if own.all() else "imported" if not own.any() else "mixed"


def named_cell(manifest: Mapping[str, Any], crop: str) -> int | None:
    """The cell the catalog named for ``crop`` when it was analysed (its manifest record of the
    source holds it; :func:`sitegen.freshness.source_identity`), or None: the usual choice."""
    record = (manifest.get("crops") or {}).get(crop)
    source = record.get("source") if isinstance(record, Mapping) else None
    named = source.get("cell_id") if isinstance(source, Mapping) else None
    return int(named) if isinstance(named, int) else None


def named_cells(manifest: Mapping[str, Any], crops: Sequence[str]) -> list[tuple[str, int]]:
    """(crop, cell) of each of ``crops`` whose cell the catalog named (:func:`named_cell`), in
    their order."""
    return [(c, n) for c in crops if (n := named_cell(manifest, c)) is not None]
