"""The paper's generated LaTeX: tables and number macros from the results store.

:func:`render_paper` writes into ``paper/generated/`` (``[paths] paper``)::

    table-overall.tex          per (tissue, prep): n, |H|, |d|, g median [Q1, Q3], bd-clip
    table-region-matched.tex   per matched region group and prep, the same columns
    table-outliers.tex         the outlier candidates with their values, ratios, group medians, n
    table-sensitivity.tex      Chem/HPF ratios with all crops and with the candidates excluded
    table-effect-sizes.tex     Cliff's delta per matched region group, its two intervals, p, q
    table-suite-region.tex     the wider suite per region group: medians, intervals, delta, p, q
                               (where the store has the suite; its tissue rows are on the site)
    table-consilience.tex      Metric 5 beside Metric 8 per region group (idem)
    table-per-crop.tex         every crop: its medians of |H|, |d| and g, bd-clip and the two
                               shares, the rows of the site's "Every crop" table (a longtable
                               for a supplement; the methods section does not place it)
    numbers.tex                one \\newcommand per quoted number (sitegen.render.quantities)
    numbers-suite.tex          the same for every cell of the wider suite's statistics, both
                               scopes (where the store has the suite; input it to quote them)
    quantities.json            each macro's identity (store table, row key, column / figure key)
    sitegen-stamp.json         the store content the files were made from (sitegen.render.stamp)

Each table is a bare booktabs ``tabular`` (the manuscript chooses float, caption and size),
except the long ones (:data:`LONG_TABLES`: the suite's per region group and the per-crop table),
which are each a ``longtable`` with its own caption and label macros; all are set with
siunitx ``S`` columns whose ``table-format`` is read off the formatted numbers themselves. Every
number is ``fmt(value, kind)`` of a store value, the same call the site makes; every text from the
catalog or the store's label columns goes through :func:`sitegen.latex.escape_latex`.

:func:`sitegen.render.latexmk.compile_pdf` compiles them into a PDF.
"""

from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Callable, Mapping, Sequence

import pandas as pd
from pylatex import LongTable, MultiColumn, NoEscape, Tabular

from sitegen.config import Config
from sitegen.errors import SitegenError, StoreError
from sitegen.latex import escape_latex
from sitegen.render.format import MISSING, fmt, kind_of
from sitegen.render.quantities import (QUANTITY_TABLES, SUITE_NUMBER_TABLES, TABLE_KEYS,
                                       Quantity, and_list, collect_quantities, has_all_figures,
                                       quoted_config)
from sitegen.render.stamp import STAMP_FILE, write_stamp
from sitegen.render.urls import SITE_URL_ENV, site_url_from_env
from sitegen.render.views import (cell_fraction_mirror, code_versions, empty_table_text,
                                  gap_floor_note, gap_floor_voxels, named_cells, names_tubules,
                                  suite_origin)
from sitegen.stats import channels_concordant, gap_floor_crops, one_prep_groups
from sitegen.store import Store, rows_changed_words, write_text_unless_same

__all__ = ["render_paper", "table_cells", "Cell", "PaperError", "numbers_tex", "read_numbers",
           "tex_number", "NUMBERS_FILE", "SUITE_NUMBERS_FILE", "QUANTITIES_FILE", "TABLE_FILES",
           "OPTIONAL_TABLES", "table_rows",
           "shown_rows"]

NUMBERS_FILE = "numbers.tex"
#: The wider suite's statistics as macros (``\\Suite<Scope><Measure><Group><Stat>``): about
#: 5,300 of them for the study, so a file of their own, which a manuscript inputs where it
#: quotes the suite, and which a store without the suite does not have.
SUITE_NUMBERS_FILE = "numbers-suite.tex"
QUANTITIES_FILE = "quantities.json"
#: Store table -> generated file.
TABLE_FILES = {
    "overall": "table-overall.tex",
    "region_matched": "table-region-matched.tex",
    "outliers": "table-outliers.tex",
    "sensitivity": "table-sensitivity.tex",
    "effect_sizes": "table-effect-sizes.tex",
    "suite_stats_matched": "table-suite-region.tex",
    "consilience": "table-consilience.tex",
    "per_crop": "table-per-crop.tex",
}
#: Tables written only when the store holds them (a published per-crop table alone has no
#: wider suite), and the rows of each that the paper shows (column -> value).
OPTIONAL_TABLES = {"suite_stats_matched": {"group_type": "region_group"}, "consilience": {}}
#: Tables long enough to need pages of their own: written as a ``longtable`` (caption macro,
#: label), not a tabular for a float: a row per measure of suite_stats.STATS_METRICS per group,
#: and a row per crop.
LONG_TABLES = {"suite_stats_matched": ("SitegenSuiteRegionCaption", "SitegenSuiteRegionLabel"),
               "per_crop": ("SitegenPerCropCaption", "SitegenPerCropLabel")}

#: Each long table's label, which the methods text refers to through the same macro: a
#: manuscript that sets a second generated set's table beside the first renames it before the
#: second \input (``\renewcommand{\SitegenSuiteRegionLabel}{tab:demo-suite-region}``).
LONG_TABLE_LABELS = {"SitegenSuiteRegionLabel": "tab:mt-suite-region",
                     "SitegenPerCropLabel": "tab:mt-per-crop"}
#: Each long table in the words of the warnings that it runs into the margin or cannot be set in
#: columns, and what the manuscript can do about the first.
LONG_TABLE_NAMES = {
    "SitegenSuiteRegionCaption": (
        "the wider suite's table per region group",
        "In the methods section,\n    define \\string\\SitegenNoSuiteTable\\space before its "
        "\\string\\input\\space to leave the table\n    to the companion site, or set it in a "
        "wider text"),
    "SitegenPerCropCaption": (
        "the per-crop table",
        "Input it in a smaller\n    font (\\string\\footnotesize) or a wider text, or leave it "
        "to the companion site"),
}
#: The long table's captions, provided by its own file (unless the manuscript defined them
#: first), so that it can be input anywhere: in the methods section, a supplement, an appendix.
#: They quote numbers.tex's macros (the suite's crop minimum, the confidence level) and cite
#: one of the methods section's references.
LONG_TABLE_CAPTIONS = {
    "SitegenSuiteRegionShortCaption": "The wider metric suite per region group",
    "SitegenSuiteRegionCaption": (
        "The wider metric suite per region group with at least \\SuiteMinN{} crops of each "
        "preparation (each measure in italics above its region groups), on the crops brought "
        "to \\SuiteMatchedVoxelNm\\,nm voxels (a crop "
        "already that coarse as it is), so that a difference is not one of voxel size: median "
        "across crops with its percentile-bootstrap interval at a nominal "
        "\\ConfidencePercent\\,\\% (low, high; computed exactly, not resampled), Cliff's "
        "delta ($\\delta > 0$: Chemical higher), the exact permutation $p$-value and its "
        "Benjamini--Hochberg $q$-value \\cite{benjamini1995} over every row of the matched "
        "suite statistics (per tissue and per region group, on the companion site). With $n$ "
        "crops the interval never reaches beyond the smallest and largest of them, which "
        "bracket the median with probability only $1 - 2^{1-n}$ (75\\,\\% at $n = 3$), so for "
        "small groups it shows the spread of the crops rather than a \\ConfidencePercent\\,\\% "
        "confidence interval. Medians and bounds have three significant digits, so a share just "
        "below 1 prints as 1.00, while $\\delta$ and $p$ compare the crops' unrounded values. "
        "The values at each crop's native voxel are on the companion site."),
    "SitegenPerCropShortCaption": "Membrane topology of every crop",
    "SitegenPerCropCaption": (
        "Membrane topology of every crop, the values the other tables summarise: the median over "
        "the crop's patch of $|H|$, $|d|$ and $g$, its bd-clip (the fraction of the patch's "
        "vertices dropped from the gap channel) and the shares of its vertices that are convex "
        "($H > 0$) and protruding ($d > 0$). A crop without a region group is matched with no "
        "other and screened for no outlier. n/a: no vertex kept for that channel (a lone cell "
        "has no finite gap)."),
}


def short_caption_macro(caption_macro: str) -> str:
    """The macro of a long table's short caption (its line in a list of tables):
    ``SitegenSuiteRegionCaption`` -> ``SitegenSuiteRegionShortCaption``."""
    return caption_macro.removesuffix("Caption") + "ShortCaption"


class PaperError(SitegenError):
    """The paper cannot be rendered or compiled (names the file and the reason)."""


# ---------------------------------------------------------------------------------------------
# Table layouts
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Cell:
    """One body cell of a generated table.

    Attributes
    ----------
    text : str
        LaTeX source of the cell: ``fmt(value, kind)`` for a number, escaped text for a label.
    table, key, column : str, tuple of str, str
        For a number: the store identity of its value (as in :mod:`sitegen.render.quantities`).
    post : str
        A mark after a number (a median gap at the grid's floor), or "".
    """

    text: str
    table: str | None = None
    key: tuple[str, ...] = ()
    column: str | None = None
    #: A mark set after the number (:data:`GAP_FLOOR_TEX`), outside what siunitx aligns.
    post: str = ""

    @property
    def is_number(self) -> bool:
        return self.column is not None


def _label(row: pd.Series, column: str) -> Cell:
    return Cell(escape_latex(str(row[column])))


def _number(table: str, row: pd.Series, column: str) -> Cell:
    key = tuple(str(row[k]) for k in TABLE_KEYS[table])
    # Escaped: a formatted number is digits, a point and a sign, except the p-value "<0.001".
    text = escape_latex(fmt(row[column], kind_of(column)))
    return Cell(text, table=table, key=key, column=column)


@dataclass(frozen=True)
class Column:
    """One column of a generated table: header, alignment, and how a row fills it.

    ``numeric`` columns are siunitx ``S`` columns, aligned on the decimal point, unless
    ``mixed``: a column whose rows hold quantities of different units and magnitudes (0.00263
    /nm above 172 nm) is set flush right instead, since one decimal format would be as wide as
    the widest integer part plus the longest fraction. ``wrap`` columns hold free text that wraps
    in a fixed width (``width``) instead of widening the table; ``group`` is a header spanning a
    run of columns. A ``heading`` column is no column: its text heads each run of rows that share
    it, as a line of its own across the table (the suite's measure above its region groups).
    """

    header: str
    numeric: bool
    cell: Callable[[pd.Series], Cell]
    group: str = ""
    wrap: bool = False
    mixed: bool = False
    width: str = "3.2cm"
    heading: bool = False


_METRIC_HEADERS = (
    ("abs_curvature_p50_nm-1", r"$|H|$ (\si{\per\nano\metre})"),
    ("abs_deviation_p50_nm", r"$|d|$ (\si{\nano\metre})"),
    ("gap_p50_nm", r"$g$ (\si{\nano\metre})"),
)


def _summary_columns(table: str, labels: Sequence[tuple[str, str]]) -> list[Column]:
    cols = [Column(header, False, lambda r, c=col: _label(r, c)) for col, header in labels]
    cols.append(Column("$n$", True, lambda r: _number(table, r, "n_crops")))
    for metric, group in _METRIC_HEADERS:
        for stat, header in (("_median", "median"), ("_iqr_lo", "Q1"), ("_iqr_hi", "Q3")):
            cols.append(Column(header, True, lambda r, c=metric + stat: _number(table, r, c),
                               group=group))
    cols.append(Column("median", True, lambda r: _number(table, r, "gap_bounded_frac_median"),
                       group="bd-clip"))
    return cols


# The outlier table's groups name the quantity alone: each holds a ratio beside two values, so
# the unit is given where it applies, in the caption (the methods section's), not over all three.
_H_GROUP = r"$|H|$"
_D_GROUP = r"$|d|$"


def _outlier_columns(per_crop: pd.DataFrame) -> list[Column]:
    rows = per_crop.set_index("crop", drop=False)

    def crop_value(column: str) -> Callable[[pd.Series], Cell]:
        return lambda r: _number("outliers", r, column)

    def anatomy(r: pd.Series) -> Cell:
        return Cell(escape_latex(str(rows.loc[r["crop"]].get("anatomy", ""))))

    return [
        Column("crop", False, lambda r: _label(r, "crop")),
        Column("tissue", False, lambda r: _label(r, "tissue")),
        Column("region group", False, lambda r: _label(r, "region_group")),
        Column("prep", False, lambda r: _label(r, "prep")),
        Column("anatomy", False, anatomy, wrap=True),
        Column("flagged on", False, _flagged_on),
        Column("crop", True, crop_value("abs_curvature_p50_nm-1"), group=_H_GROUP),
        Column(r"$\times$ median", True, lambda r: _number("outliers", r, "H_ratio"),
               group=_H_GROUP),
        Column("group median", True, lambda r: _number("outliers", r, "group_median_H"),
               group=_H_GROUP),
        Column("crop", True, crop_value("abs_deviation_p50_nm"), group=_D_GROUP),
        Column(r"$\times$ median", True, lambda r: _number("outliers", r, "d_ratio"),
               group=_D_GROUP),
        Column("group median", True, lambda r: _number("outliers", r, "group_median_d"),
               group=_D_GROUP),
        Column("$n$", True, lambda r: _number("outliers", r, "group_n")),
    ]


#: The outliers table's ``channel`` (what the crop was flagged on), as the paper's table says it:
#: the site's table says the same (page_globals.flagged_on), so a ratio inside the thresholds (a crop
#: flagged on the other channel) is never read as the reason.
_FLAGGED_ON = {"H": r"$|H|$", "d": r"$|d|$", "both": r"$|H|$ and $|d|$"}


def _flagged_on(row: pd.Series) -> Cell:
    channel = str(row["channel"])
    return Cell(_FLAGGED_ON.get(channel) or escape_latex(channel))


def _anatomy_adds_nothing(outliers: pd.DataFrame, per_crop: pd.DataFrame) -> bool:
    """Whether every flagged crop's catalog anatomy is blank or its region group's name (as in
    the study's catalog): the outlier table then leaves the column out, which only repeated the
    column beside it and widened a table that is already shrunk to fit."""
    if "anatomy" not in per_crop.columns or outliers.empty:
        return True
    rows = per_crop.set_index("crop", drop=False)
    for crop in outliers["crop"]:
        row = rows.loc[crop]
        anatomy = "" if pd.isna(row.get("anatomy")) else str(row["anatomy"]).strip()
        if anatomy and anatomy != str(row.get("region_group", "")).strip():
            return False
    return True


def _n_pair(suffix: str) -> Callable[[pd.Series], Cell]:
    def cell(r: pd.Series) -> Cell:
        chem = fmt(r[f"n_chem{suffix}"], "count")
        hpf = fmt(r[f"n_hpf{suffix}"], "count")
        # The mark tells the reader which rows the exclusion changed (table note in the methods).
        mark = "*" if suffix and bool(r["n_changed"]) else ""
        return Cell(f"{chem}/{hpf}{mark}")
    return cell


def _sensitivity_columns() -> list[Column]:
    cols = [Column("tissue", False, lambda r: _label(r, "tissue")),
            Column("region group", False, lambda r: _label(r, "region_group"))]
    for suffix, group in (("", "all crops"), ("_no_outliers", "candidates excluded")):
        cols.append(Column("$n$ Chem/HPF", False, _n_pair(suffix), group=group))
        for metric, header in (("H", "$|H|$"), ("d", "$|d|$"), ("g", "$g$")):
            column = f"{metric}_ratio_chem_over_hpf{suffix}"
            cols.append(Column(header, True, lambda r, c=column: _number("sensitivity", r, c),
                               group=group))
    return cols


def _effect_size_columns() -> list[Column]:
    metric = {"H": "$|H|$", "d": "$|d|$", "g": "$g$"}
    return [Column("tissue", False, lambda r: _label(r, "tissue")),
            Column("region group", False, lambda r: _label(r, "region_group")),
            Column("metric", False, lambda r: Cell(metric.get(str(r["metric"]),
                                                              escape_latex(str(r["metric"]))))),
            Column("$n$ Chem/HPF", False, _n_pair("")),
            Column(r"$\delta$", True, lambda r: _number("effect_sizes", r, "cliffs_delta")),
            Column("low", True, lambda r: _number("effect_sizes", r, "score95_lo"),
                   group="score interval"),
            Column("high", True, lambda r: _number("effect_sizes", r, "score95_hi"),
                   group="score interval"),
            Column("low", True, lambda r: _number("effect_sizes", r, "ci95_lo"),
                   group="bootstrap interval"),
            Column("high", True, lambda r: _number("effect_sizes", r, "ci95_hi"),
                   group="bootstrap interval"),
            Column("$p$", True, lambda r: _number("effect_sizes", r, "mann_whitney_p")),
            Column("$q$", True, lambda r: _number("effect_sizes", r, "mann_whitney_q"))]


def _measure_label(text: str) -> str:
    """A suite measure's label in the paper's typesetting: its "(1/nm)" in siunitx, as the
    text's nm^-1, and the flat cut's comparisons in math ("|H| <= flat cut" with a real less-or-
    equal sign, "-flat cut" with a minus, not a hyphen), as is any other |H| ("SD of |H|"). The
    relation's space after it comes from math, "$H > {}$flat cut": a text space after "$H >{}$"
    added a second (2.8 pt wider, measured)."""
    out = escape_latex(text).replace("(1/nm)", r"(\si{\per\nano\metre})")
    out = out.replace("|H|", "$|H|$").replace("$|H|$ <= ", r"$|H| \le {}$")
    return out.replace("H < -", r"$H < -$").replace("H > ", r"$H > {}$")


#: The mark after a measure of the suite's table that is shown at the native voxel (the
#: matched statistics lack it: the study's imported suite has no matched volume fractions), and
#: the sentence its caption then adds.
NATIVE_MARK = r"$^{\ast}$"
NATIVE_NOTE = (f" {NATIVE_MARK}: at each crop's native voxel, the matched statistics holding no "
               "such measure; its $q$-value is over the native suite statistics.")


def _suite_columns() -> list[Column]:
    """The suite's table per region group: the matched statistics' rows, and ahead of them
    (marked) the native rows of any measure the matched ones lack (:func:`_suite_region_rows`);
    each number is traced to the table its row came from (``source``)."""
    from sitegen.suite_stats import display_label

    def measure(r: pd.Series) -> Cell:
        text = _measure_label(display_label(str(r["column"]), str(r["label"])))
        return Cell(text + (NATIVE_MARK if r["source"] == "suite_stats_native" else ""))

    def number(column: str) -> Callable[[pd.Series], Cell]:
        return lambda r: _number(str(r["source"]), r, column)

    # The measure heads its rows (Column.heading): in a column of its own, some twenty words
    # wrapped to three to five lines on every row, and the table ran to six pages.
    cols = [Column("measure", False, measure, heading=True),
            Column("region group", False, lambda r: _label(r, "group_value")),
            Column("$n$ Chem/HPF", False, _n_pair(""))]
    for prep, group in (("chem", "Chemical"), ("hpf", "Rapid HPF")):
        for stat, header in (("median", "median"), ("ci_lo", "low"), ("ci_hi", "high")):
            cols.append(Column(header, True, number(f"{prep}_{stat}"), group=group, mixed=True))
    cols += [Column(r"$\delta$", True, number("cliff_delta")),
             Column("$p$", True, number("mw_p")),
             Column("$q$", True, number("mw_q"))]
    return cols


def _suite_region_rows(store: Store, matched: pd.DataFrame) -> pd.DataFrame:
    """The rows of the suite's table per region group, each with its ``source`` table: the
    matched statistics' (every crop on one voxel, as the methods text says the curvature
    shares must be compared), and ahead of them the native rows of each measure the matched
    statistics lack, so that no measure goes missing."""
    rows = matched.assign(source="suite_stats_matched")
    if "suite_stats_native" not in set(store.list_tables()):
        return rows
    native = store.read_table("suite_stats_native")
    for column, value in OPTIONAL_TABLES["suite_stats_matched"].items():   # the same groups
        native = native[native[column].astype(str) == value]
    native = native[~native["metric"].isin(set(matched["metric"]))]
    return pd.concat([native.assign(source="suite_stats_native"), rows], ignore_index=True)


def _consilience_columns() -> list[Column]:
    t = "consilience"
    cols = [Column("tissue", False, lambda r: _label(r, "tissue")),
            Column("region group", False, lambda r: _label(r, "region_group")),
            Column("$n$ Chem/HPF", False, _n_pair(""))]
    # The two gaps by their names: Metric 8 is the whole mesh analysis, g one of its channels.
    for metric, group in (("m5", r"Voronoi gap, Metric 5 (\si{\nano\metre})"),
                          ("m8", r"contact gap $g$, Metric 8 (\si{\nano\metre})")):
        for prep, header in (("chem", "Chem"), ("hpf", "HPF")):
            cols.append(Column(header, True, lambda r, c=f"{metric}_{prep}_nm": _number(t, r, c),
                               group=group))
    cols += [Column(r"$\delta$ Voronoi", True, lambda r: _number(t, r, "m5_delta")),
             Column(r"$\delta$ $g$", True, lambda r: _number(t, r, "m8_delta")),
             Column("agree", False, lambda r: Cell("n/a" if pd.isna(r["agree"])
                                                   else ("yes" if bool(r["agree"]) else "no")))]
    return cols


#: The mark after an outlier candidate's name in the per-crop table (the site's badge), and
#: the sentence its caption then adds.
CANDIDATE_MARK = r"$^{\dagger}$"
CANDIDATE_NOTE = (f" {CANDIDATE_MARK}: an outlier candidate, never rejected automatically "
                  "but left out of the summaries without the candidates.")
#: The mark after a median gap of one working voxel (the site's ``views.GAP_FLOOR_MARK``).
GAP_FLOOR_TEX = r"$^{\ddagger}$"


def gap_floor_caption(floors: Mapping[str, float], working_voxel_nm: float) -> str:
    """The per-crop caption's sentence on :data:`GAP_FLOOR_TEX`, for the marked crops
    ``floors`` (crop: floor in nm): the site's note under its table (``views.gap_floor_note``),
    in LaTeX."""
    voxels = gap_floor_voxels(floors, working_voxel_nm, thin_space=chr(92) + ",",
                              name=escape_latex)
    # "marks", not a colon: the note has its own colon ("... at the grid's floor: the crop's").
    return f" {GAP_FLOOR_TEX} marks {gap_floor_note(voxels, g='$g$')}"


def _per_crop_columns(candidates: frozenset[str] = frozenset(),
                      gap_floor: Mapping[str, float] = MappingProxyType({})) -> list[Column]:
    """The site's "Every crop" table (views.SHOWN_COLUMNS["per_crop"]), column for column; the
    outlier ``candidates`` carry :data:`CANDIDATE_MARK` after their names, as the site's rows
    carry a badge, and the median gaps of the ``gap_floor`` crops carry
    :data:`GAP_FLOOR_TEX`, as the site's cells carry its mark."""
    t = "per_crop"

    def crop(r: pd.Series) -> Cell:
        name = _label(r, "crop")
        return Cell(name.text + CANDIDATE_MARK) if str(r["crop"]) in candidates else name

    def number(r: pd.Series, column: str) -> Cell:
        cell = _number(t, r, column)
        if column == "gap_p50_nm" and str(r["crop"]) in gap_floor:
            return dataclasses.replace(cell, post=GAP_FLOOR_TEX)
        return cell

    cols = [Column("crop", False, crop)]
    cols += [Column(header, False, lambda r, c=col: _label(r, c))
             for col, header in (("tissue", "tissue"), ("prep", "prep"),
                                 ("region_group", "region group"))]
    cols += [Column(header, True, lambda r, c=metric: number(r, c), group="median")
             for metric, header in _METRIC_HEADERS]
    cols.append(Column("bd-clip", True, lambda r: _number(t, r, "gap_bounded_frac")))
    cols += [Column(header, True, lambda r, c=column: _number(t, r, c), group="share")
             for column, header in (("frac_convex", "convex"), ("frac_protrusion", "protruding"))]
    return cols


def _layouts(per_crop: pd.DataFrame, candidates: frozenset[str] = frozenset(),
             gap_floor: Mapping[str, float] = MappingProxyType({})) -> dict[str, list[Column]]:
    return {
        "overall": _summary_columns("overall", (("tissue", "tissue"), ("prep", "prep"))),
        "region_matched": _summary_columns(
            "region_matched", (("tissue", "tissue"), ("region_group", "region group"),
                               ("prep", "prep"))),
        "outliers": _outlier_columns(per_crop),
        "sensitivity": _sensitivity_columns(),
        "effect_sizes": _effect_size_columns(),
        "suite_stats_matched": _suite_columns(),
        "consilience": _consilience_columns(),
        "per_crop": _per_crop_columns(candidates, gap_floor),
    }


def shown_rows(name: str, df: pd.DataFrame) -> pd.DataFrame:
    """The rows of store table ``name`` that its generated table shows (all, except where
    :data:`OPTIONAL_TABLES` selects some)."""
    for column, value in OPTIONAL_TABLES.get(name, {}).items():
        df = df[df[column].astype(str) == value]
    return df


def table_rows(store: Store, name: str) -> pd.DataFrame:
    """The rows that the generated table of store table ``name`` shows, in order: those
    :func:`shown_rows` keeps, and for the suite's table per region group, ahead of its matched
    rows, the native rows of the measures the matched statistics lack."""
    if name == "per_crop":
        return store.read_per_crop()
    df = shown_rows(name, store.read_table(name))
    return _suite_region_rows(store, df) if name == "suite_stats_matched" else df


def _table_parts(store: Store, working_voxel_nm: float
                 ) -> dict[str, tuple[list[Column], list[list[Cell]]]]:
    per_crop = store.read_per_crop()
    present = set(store.list_tables())
    out = {}
    floor = gap_floor_crops(per_crop, working_voxel_nm)
    for name, columns in _layouts(per_crop, outlier_candidates(store), floor).items():
        if name in OPTIONAL_TABLES and name not in present:
            continue
        df = per_crop if name == "per_crop" else table_rows(store, name)
        if name == "outliers" and _anatomy_adds_nothing(df, per_crop):
            columns = [c for c in columns if c.header != "anatomy"]
        out[name] = (columns, [[col.cell(row) for col in columns] for _, row in df.iterrows()])
    return out


def outlier_candidates(store: Store) -> frozenset[str]:
    """The crops of the store's outlier table (none where it has no such table yet)."""
    if "outliers" not in store.list_tables():
        return frozenset()
    return frozenset(store.read_table("outliers")["crop"].astype(str))


def table_cells(store: Store, working_voxel_nm: float | None = None
                ) -> dict[str, list[list[Cell]]]:
    """The body of every generated table: ``{table: rows of cells}``, in the store's row order;
    a median gap of ``working_voxel_nm`` (the default grid's, where not given) is marked.

    Exposed so that tests can compare each number cell with the store value of its identity.
    """
    if working_voxel_nm is None:
        from sitegen.analysis.params import Params

        working_voxel_nm = Params().working_voxel_nm
    return {name: rows for name, (_, rows) in _table_parts(store, working_voxel_nm).items()}


# ---------------------------------------------------------------------------------------------
# Writing tables
# ---------------------------------------------------------------------------------------------

_NUMBER_RE = re.compile(r"^-?\d+(\.\d+)?$")


def _table_format(texts: Sequence[str]) -> str:
    """siunitx ``table-format`` wide enough for every formatted number in a column."""
    numbers = [t for t in texts if _NUMBER_RE.match(t)]
    if not numbers:
        return "1.0"
    sign = "-" if any(t.startswith("-") for t in numbers) else ""
    ints = max(len(t.lstrip("-").split(".")[0]) for t in numbers)
    decimals = max(len(t.split(".")[1]) if "." in t else 0 for t in numbers)
    return f"{sign}{ints}.{decimals}"


def tex_number(text: str) -> str:
    """LaTeX source that typesets a formatted number (``fmt``'s text) in running text or in
    math: escaped as any text, and a leading ASCII hyphen-minus made a real minus sign
    (``\\ensuremath{-}``), which text mode would set as a hyphen. A list of numbers ("30, 60
    and 120", the roughness scales) takes the manuscript's word for "and", ``\\SitegenAnd``
    (English unless the manuscript defines it first). A missing value is ``\\textup{n/a}``."""
    if text == MISSING:
        # Upright in math as in text ("n/a" in math mode would be three italic variables).
        return r"\textup{n/a}"
    source = escape_latex(text).replace(" and ", r" \SitegenAnd{} ")
    return r"\ensuremath{-}" + source[1:] if source.startswith("-") else source


def _tex_cell(cell: Cell, numeric: bool, *, s_column: bool = True) -> str:
    # In an S column anything that is not a plain number (n/a, a header) must be braced, or
    # siunitx tries to parse it (braces are harmless in a flush-right column); siunitx sets a
    # number's sign itself. Elsewhere a number is text, with a real minus.
    if numeric and not s_column and _NUMBER_RE.match(cell.text):
        return tex_number(cell.text) + cell.post
    if numeric and not _NUMBER_RE.match(cell.text):
        return "{" + cell.text + "}" + cell.post
    # siunitx sets a mark after a number as its text-post, outside the aligned digits.
    return cell.text + cell.post


def _group_spans(columns: Sequence[Column]) -> list[tuple[str, int, int]]:
    """(group header, first column 1-based, last column) for each run of a non-empty group."""
    spans: list[tuple[str, int, int]] = []
    for i, col in enumerate(columns, start=1):
        if col.group and spans and spans[-1][0] == col.group and spans[-1][2] == i - 1:
            spans[-1] = (col.group, spans[-1][1], i)
        elif col.group:
            spans.append((col.group, i, i))
    return spans


#: siunitx options of every generated S column: print each number exactly as the formatter wrote
#: it, whatever the manuscript's \sisetup says. A manuscript's round-mode, digit grouping,
#: decimal marker or zero padding would otherwise re-round or restyle the table's numbers
#: silently (round-mode=figures printed 165.7 as 170 and a count 7 as 7.0), so that they no
#: longer read as the macros in the text and the companion site's cells.
S_COLUMN_LOCK = ",".join([
    "round-mode=none", "group-digits=none", "output-decimal-marker={.}",
    "input-decimal-markers={.}", "exponent-mode=input", "drop-exponent=false",
    "drop-zero-decimal=false", "zero-decimal-as-symbol=false", "minimum-integer-digits=0",
    "minimum-decimal-digits=0", "print-implicit-plus=false", "retain-explicit-plus=false",
    "retain-negative-zero=true", "bracket-negative-numbers=false",
])


#: The longest block of rows under one heading line that :func:`_body_rows` keeps on one page
#: (a page of the suite's long table holds about 45 rows in a 10 pt document).
KEPT_BLOCK_ROWS = 20


def _column_spec(columns: Sequence[Column], rows: Sequence[Sequence[Cell]]) -> str:
    specs = []
    for j, col in enumerate(columns):
        if col.numeric and col.mixed:
            specs.append("r")
        elif col.numeric:
            # Room for a mark after the numbers, where a row has one, so that it does not
            # run into the next column.
            posts = sorted({r[j].post for r in rows if r[j].post})
            space = f"table-space-text-post={{{posts[0]}}}," if posts else ""
            specs.append(f"S[table-format={_table_format([r[j].text for r in rows])},"
                         f"{space}{S_COLUMN_LOCK}]")
        elif col.wrap:
            specs.append(rf">{{\raggedright\arraybackslash}}p{{{col.width}}}")
        else:
            specs.append("l")
    return " ".join(specs)


def _header_rows(table, columns: Sequence[Column]) -> None:
    """The group headers (with their rules) and the column headers, added to ``table``."""
    spans = _group_spans(columns)
    if spans:
        header: list = []
        i = 1
        for group, first, last in spans:
            header.extend([""] * (first - i))
            header.append(MultiColumn(last - first + 1, align="c", data=NoEscape(group)))
            i = last + 1
        header.extend([""] * (len(columns) - i + 1))
        table.add_row(header)
        table.append(NoEscape("".join(rf"\cmidrule(lr){{{a}-{b}}}" for _, a, b in spans)))
    table.add_row([NoEscape("{" + c.header + "}" if c.numeric else c.header) for c in columns])
    table.append(NoEscape(r"\midrule"))


def _body_rows(table, columns: Sequence[Column], rows: Sequence[Sequence[Cell]],
               headings: Sequence[str | None] = ()) -> None:
    """The rows, each after its heading line where :func:`_without_headings` gave it one: set
    in italics across the table, a little space above it (but the first), and kept with the rows
    below it by ``\\*``, so that a page never ends on a heading. A heading's block of rows (a
    measure's region groups) is kept whole, so that no page of a long table opens on rows whose
    measure is named only on the page before; a block of more than :data:`KEPT_BLOCK_ROWS`
    rows keeps only its first row with the heading, since a block LaTeX may not break that is
    longer than a page would run off its foot."""
    starts = [i for i, heading in enumerate(headings) if heading is not None] + [len(rows)]
    kept: set[int] = set()   # the rows that a page may not end after
    for first, end in zip(starts, starts[1:]):
        kept.update(range(first, end - 1) if end - first <= KEPT_BLOCK_ROWS else ())
    for i, row in enumerate(rows):
        if i < len(headings) and headings[i] is not None:
            space = r"\addlinespace[3pt]" if i else ""
            table.append(NoEscape(rf"{space}\multicolumn{{{len(columns)}}}{{l}}"
                                  rf"{{\textit{{{headings[i]}}}}}\\*"))
        cells = [NoEscape(_tex_cell(cell, col.numeric, s_column=not col.mixed))
                 for cell, col in zip(row, columns)]
        if i in kept:
            table.append(NoEscape("&".join(cells) + r"\\*"))
        else:
            table.add_row(cells)


def _without_headings(columns: Sequence[Column], rows: Sequence[Sequence[Cell]]
                      ) -> tuple[list[Column], list[list[Cell]], list[str | None]]:
    """The columns and rows without their heading column (:attr:`Column.heading`), and per row
    the heading line that goes above it: the heading's text where it differs from the row
    before's, else None."""
    keep = [j for j, col in enumerate(columns) if not col.heading]
    heads = [j for j, col in enumerate(columns) if col.heading]
    headings: list[str | None] = []
    last = None
    for row in rows:
        text = " ".join(row[j].text for j in heads) if heads else None
        headings.append(text if text is not None and text != last else None)
        last = text
    return ([columns[j] for j in keep], [[row[j] for j in keep] for row in rows],
            headings if heads else [])


def _tabular(columns: Sequence[Column], rows: Sequence[Sequence[Cell]], *,
             empty: str | None = None) -> str:
    columns, rows, headings = _without_headings(columns, rows)
    table = Tabular(NoEscape(_column_spec(columns, rows)), width=len(columns), booktabs=True)
    _header_rows(table, columns)
    _body_rows(table, columns, rows, headings)
    if not rows and empty:
        n = len(columns)
        table.append(NoEscape(rf"\multicolumn{{{n}}}{{p{{0.8\linewidth}}}}{{\emph{{"
                              rf"{escape_latex(empty)}}}}}\\"))
    return table.dumps()


def _longtable(columns: Sequence[Column], rows: Sequence[Sequence[Cell]], caption_macro: str,
               label_macro: str) -> str:
    """A ``longtable`` that breaks across pages, its header repeated on each. Its caption is the
    macro ``caption_macro``, which the file provides (:data:`LONG_TABLE_CAPTIONS`) unless the
    manuscript defined it first."""
    columns, rows, headings = _without_headings(columns, rows)
    n = len(columns)
    label = "\\" + label_macro
    # Rules by hand: pylatex's booktabs option would put its top rule above the caption.
    table = LongTable(NoEscape(_column_spec(columns, rows)), width=n)
    table.append(NoEscape(rf"\caption[\{short_caption_macro(caption_macro)}]{{\{caption_macro}}}"
                          rf"\label{{{label}}}\\"))
    table.append(NoEscape(r"\toprule"))
    _header_rows(table, columns)
    table.append(NoEscape(r"\endfirsthead"))
    # The two continuation notes are the manuscript's language: \tablename follows babel, and
    # the words are macros a manuscript may define first (the file provides English ones).
    table.append(NoEscape(rf"\multicolumn{{{n}}}{{l}}{{\emph{{\tablename~\ref{{{label}}}, "
                          r"\SitegenContinued}}\\"))
    table.append(NoEscape(r"\toprule"))
    _header_rows(table, columns)
    table.append(NoEscape(r"\endhead"))
    table.append(NoEscape(rf"\midrule\multicolumn{{{n}}}{{r}}{{\emph{{\SitegenContinuedNext}}}}"
                          r"\\\endfoot"))
    table.append(NoEscape(r"\bottomrule\endlastfoot"))
    _body_rows(table, columns, rows, headings)
    # longtable sets its caption 4 in wide by default, narrower than the captions of the
    # section's other tables (floats, which take the line's width): the line's width here too,
    # unless the manuscript chose a width of its own.
    return (_width_check(columns, rows, headings, caption_macro)
            + r"\begingroup\ifdim\LTcapwidth=4in \setlength{\LTcapwidth}{\linewidth}\fi" "\n"
            + table.dumps() + r"\endgroup" "\n")


def _width_check(columns: Sequence[Column], rows: Sequence[Sequence[Cell]],
                 headings: Sequence[str | None], caption_macro: str) -> str:
    """LaTeX that sets the long table's header and rows as a plain ``tabular`` in a box that is
    never placed, and warns when that box, the table's natural width in the fonts in effect
    where it is input, is wider than the line: a longtable cannot shrink to fit, and LaTeX's own
    overfull-box messages do not say what to do."""
    probe = Tabular(NoEscape(_column_spec(columns, rows)), width=len(columns))
    _header_rows(probe, columns)
    _body_rows(probe, columns, rows, headings)
    what, advice = LONG_TABLE_NAMES[caption_macro]
    return ("\\setbox0=\\hbox{" + probe.dumps() + "}%\n"
            "\\ifdim\\wd0>\\linewidth\n"
            f"  \\PackageWarningNoLine{{sitegen}}{{{what} is \\the\\wd0 \\space wide, "
            f"and the text \\the\\linewidth: it runs into the margin. {advice}}}%\n"
            "\\fi\n")


def _in_one_column(caption_macro: str, body: str) -> str:
    """``body`` (a long table) set only where the text runs in one column: LaTeX cannot set a
    longtable in two columns (``\\twocolumn``, ``multicols``) and stops with an error there, so
    the file then sets nothing and says so, naming the table (a supplement in one column, or
    the companion site, has it)."""
    what, _ = LONG_TABLE_NAMES[caption_macro]
    # The kernel's names by \csname, so that the file leaves the catcode of @ as it found it
    # (\ifcsname, unlike \csname, does not define col@number where multicol is not loaded).
    return ("\\ifnum\\csname if@twocolumn\\endcsname 2 \\else\\ifcsname col@number\\endcsname"
            "\\csname col@number\\endcsname\\else 1 \\fi\\fi>1\n"
            f"  \\PackageWarningNoLine{{sitegen}}{{{what} is left out here: a longtable cannot "
            "be set in\n    two columns. Input it where the text runs in one (a supplement), or "
            "leave it to the\n    companion site}%\n"
            "\\else\n" + body + "\\fi\n")


def _longtable_words(caption_macro: str, label_macro: str, note: str = "") -> str:
    """The longtable's continuation notes, label and captions, in English unless the manuscript
    defined them first; ``note`` ends the caption (what a mark in its rows means). Defined
    globally, though the table is input inside a group (its font size), as a \\providecommand
    at the top level would be: a manuscript that sets a second generated set's table after the
    first renews them (README)."""
    short = short_caption_macro(caption_macro)
    words = {"SitegenContinued": "continued",
             "SitegenContinuedNext": "continued on the next page",
             label_macro: LONG_TABLE_LABELS[label_macro],
             short: LONG_TABLE_CAPTIONS[short],
             caption_macro: LONG_TABLE_CAPTIONS[caption_macro] + note}
    return "".join(f"\\ifdefined\\{macro}\\else\\gdef\\{macro}{{{text}}}\\fi\n"
                   for macro, text in words.items())


def _project_root(config_root: Path) -> Path:
    """The project a configuration belongs to: the nearest folder at or above the
    configuration's that holds a `.git` or a `sitegen.toml` (the study's content/study.toml
    belongs to the repository above it), else the configuration's own folder. Not simply the
    folder above it: a store kept beside the project (~/Dropbox/grant/results) would then be
    named by a path of the author's machine."""
    for folder in (config_root, *config_root.parents):
        if (folder / ".git").exists() or (folder / "sitegen.toml").is_file():
            return folder
    return config_root


def _header_comment(config: Config, store: Store) -> str:
    # The store's path within the project (its folder name when it lies elsewhere), not its
    # absolute path: these files travel with a manuscript's sources (to a journal, to arXiv), and
    # the path of the author's machine is not theirs to carry. Within the project the path tells
    # two generated sets apart (the demo's `results`, the study's `study/results`).
    root = store.root.resolve()
    name = root.name
    for project in dict.fromkeys((config.root.resolve(), _project_root(config.root.resolve()))):
        if root.is_relative_to(project) and root != project:
            name = root.relative_to(project).as_posix()
            break
    return (f"% Generated by `sitegen paper` from the results store '{name}'.\n"
            "% Do not edit: every number is fmt(store value), rewritten on the next render.\n")


def _needs_comment(body: str, macros: set[str]) -> str:
    """What a manuscript must load before it inputs ``body``, read off the body itself: the
    packages its commands come from, the numbers.tex macros it quotes (a caption's), and the
    references it cites. A table input on its own, in a supplement, otherwise fails on the
    first command it lacks, and paper/README.md is not among the files that travel with it."""
    used = set(re.findall(r"\\([A-Za-z]+)", body))
    packages = [package for package, present in (
        ("booktabs", bool(used & {"toprule", "midrule", "bottomrule", "cmidrule"})),
        ("siunitx (version 3)", "si" in used or bool(re.search(r"(?<![A-Za-z])S\[", body))),
        ("longtable", "begin{longtable}" in body),
        ("array", "arraybackslash" in used or ">{" in body),
    ) if present]
    needs = [f"package{'s' if len(packages) > 1 else ''} {', '.join(packages)}"] if packages else []
    quoted = sorted(used & macros)
    if quoted:
        needs.append("numbers.tex input first (for " + ", ".join("\\" + m for m in quoted) + ")")
    lines = [f"% Needs {'; and '.join(needs)}.\n"] if needs else []
    cited = sorted(dict.fromkeys(
        key.strip() for keys in re.findall(r"\\cite\{([^}]*)\}", body) for key in keys.split(",")))
    if cited:
        lines.append(f"% It cites {', '.join(cited)} (methods_membrane_topology.bib).\n")
    return "".join(lines)


# ---------------------------------------------------------------------------------------------
# numbers.tex
# ---------------------------------------------------------------------------------------------

def _identity_comment(q: Quantity) -> str:
    if q.table is not None:
        return f"table={q.table} key={q.data_key} column={q.column}"
    if q.figure is not None:
        return f"figure={q.figure}"
    return q.origin


def _named_list(named: Sequence[tuple[str, int]]) -> str:
    """'crop2 (cell~7), crop4 (cell~1) \\SitegenAnd{} crop5 (cell~3)', crop names escaped."""
    return and_list([f"{escape_latex(crop)} (cell~{int(cell)})" for crop, cell in named],
                    r"\SitegenAnd{}")


def _one_prep_list(groups: Sequence[Mapping[str, Any]]) -> str:
    """'Kidney PCT base (1 Chemical crop) \\SitegenAnd{} Liver Space of Disse (3 Chemical
    crops)', as the site's Results name them, catalog text escaped."""
    return and_list([f"{escape_latex(g['tissue'])} {escape_latex(g['region_group'])} "
                     f"({int(g['n'])} {escape_latex(g['prep'])} crop{'' if g['n'] == 1 else 's'})"
                     for g in groups], r"\SitegenAnd{}")


def numbers_tex(quantities: Sequence[Quantity], *, measured: bool, header: str = "",
                ecs_has_bm: bool = False, calibrated_count: bool = False,
                suite_imported: bool = False, suite_region_rows: bool = True,
                consilience_table: bool = True, site_url: str | None = None,
                switches: bool = True, tubule_groups: bool = False,
                cell_fraction_mirror: bool = False, suite_numbers: bool = False,
                channels_concordant: bool = False,
                named: Sequence[tuple[str, int]] = (),
                one_prep: Sequence[Mapping[str, Any]] = (), prefix: str = "",
                software: Mapping[str, Sequence[str]] | None = None) -> str:
    """The text of ``numbers.tex``: one ``\\newcommand`` per quantity, with its identity.

    ``\\ifSitegenMeasured`` is true when the manifest holds every figure of
    :data:`sitegen.render.quantities.FIGURES` (Metric 8's; the suite's floors are not required),
    so that the methods text can quote them or say that a full build measures them;
    ``\\ifSitegenEcsHasBm`` when the configuration counts basement membrane (``bm``) as ECS;
    ``\\ifSitegenCalibratedCount`` when the protrusion smoothing runs the calibrated count rather
    than the published one (its trim then grows with it); ``\\ifSitegenSuiteImported`` when some
    of the wider suite's rows are the study's imported ones (their densities have another
    denominator); ``\\ifSitegenSuiteRegionRows`` when the wider suite's table per region group
    has rows (a store with no group of enough crops has none: the table is then not placed, and
    the text points to the companion site, rather than to a table without a label);
    ``\\ifSitegenConsilienceTable`` when ``table-consilience.tex`` was written (the store holds
    the wider suite); ``\\ifSitegenTubuleGroups`` when a region group of the region-matched
    table names the kidney's PCT or DCT (its caption then spells them out, as Results does);
    ``\\ifSitegenCellFractionMirror`` when the suite's table has rows and every crop's cell
    volume fraction is one minus its ECS fraction
    (:func:`sitegen.render.views.cell_fraction_mirror`: the two measures' rows are then one
    measure, counted twice among the q-values, as the wider suite's page says);
    ``\\ifSitegenChannelsConcordant`` when the crops' median |d| ranks them as their median |H|
    does (:func:`sitegen.stats.channels_concordant`: the two are then one line of evidence, as
    the Results page says);
    ``\\SitegenVersion`` (sitegen's version), and, from ``software``
    (:func:`sitegen.render.views.code_versions`), ``\\ifSitegenComputed`` when some per-crop
    values were computed by this store's builds, with ``\\SitegenAnalysisCode`` and
    ``\\SitegenSuiteCode`` (``\\ifSitegenSuiteComputed``), the versions of the analysis code
    that computed them (several, comma-separated, after a partial rebuild), for the section's
    software paragraph;
    ``\\ifSitegenSuiteNumbers`` when :data:`SUITE_NUMBERS_FILE` was written beside this file
    (the store holds the wider suite's statistics), so that a manuscript can input it only
    then; ``\\ifSitegenNamedCells`` when the catalog named the analysed cell of some crops
    (``named``, (crop, cell) pairs: :func:`sitegen.render.views.named_cells`), which
    ``\\SitegenNamedCells`` then lists ("crop2 (cell 7) and crop5 (cell 3)"), as the site's Methods do;
    ``\\ifSitegenOnePrepGroups`` when some region groups were imaged with one preparation
    only (``one_prep``: :func:`sitegen.stats.one_prep_groups`), which the region-matched table
    leaves out and ``\\SitegenOnePrepGroups`` then names, as the site's Results do;
    ``\\ifSitegenSiteUrl`` when the published site's address is known
    (``site_url``, from ``$SITEGEN_SITE_URL`` as for the site's Neuroglancer links), which
    ``\\SitegenSiteUrl`` then holds, so the text can say where the companion site is. The methods section places its floats by these flags, never inside a
    macro's argument (as ``\\IfFileExists`` would), so that packages that move floats, such as
    ``endfloat``, can collect them.

    ``\\SitegenSuiteTable`` ("Table N", or "the companion site" where the suite's table is
    left out: no rows, ``\\SitegenNoSuiteTable``, or two columns) is defined here, so that text
    before the methods section, or without it, may refer to the table. It refers to the label
    the methods section placed the table under (``\\SitegenSuiteTableLabel``, taken when it
    places it), so that renaming ``\\SitegenSuiteRegionLabel`` for a second generated set's
    table afterwards leaves it pointing at the first.

    ``switches=False`` (a set whose macros carry ``[paper] macro_prefix``) writes the number
    macros alone: the flags and ``\\SitegenSuiteTable`` are the methods section's, which belongs
    to the unprefixed set, and a second set's would overwrite them. Such a set's ``prefix``
    names the one flag it keeps, its own ``\\if<prefix>SitegenSuiteNumbers`` (a manuscript
    inputs the second set's suite numbers by it, whatever the first set has).
    """
    lines = [header.rstrip("\n"), r"\providecommand{\SitegenAnd}{and}"]
    if switches:
        lines += [
            r"\newif\ifSitegenMeasured",
            r"\SitegenMeasuredtrue" if measured else r"\SitegenMeasuredfalse",
            r"\newif\ifSitegenEcsHasBm",
            r"\SitegenEcsHasBmtrue" if ecs_has_bm else r"\SitegenEcsHasBmfalse",
            r"\newif\ifSitegenCalibratedCount",
            r"\SitegenCalibratedCounttrue" if calibrated_count else r"\SitegenCalibratedCountfalse",
            r"\newif\ifSitegenSuiteImported",
            r"\SitegenSuiteImportedtrue" if suite_imported else r"\SitegenSuiteImportedfalse",
            r"\newif\ifSitegenSuiteRegionRows",
            r"\SitegenSuiteRegionRowstrue" if suite_region_rows else r"\SitegenSuiteRegionRowsfalse",
            r"\newif\ifSitegenConsilienceTable",
            r"\SitegenConsilienceTabletrue" if consilience_table
            else r"\SitegenConsilienceTablefalse",
            r"\newif\ifSitegenTubuleGroups",
            r"\SitegenTubuleGroupstrue" if tubule_groups else r"\SitegenTubuleGroupsfalse",
            r"\newif\ifSitegenCellFractionMirror",
            r"\SitegenCellFractionMirrortrue" if cell_fraction_mirror
            else r"\SitegenCellFractionMirrorfalse",
            r"\newif\ifSitegenChannelsConcordant",
            r"\SitegenChannelsConcordanttrue" if channels_concordant
            else r"\SitegenChannelsConcordantfalse",
            r"\newif\ifSitegenSuiteNumbers",
            r"\SitegenSuiteNumberstrue" if suite_numbers else r"\SitegenSuiteNumbersfalse",
            r"\newif\ifSitegenNamedCells",
            r"\SitegenNamedCellstrue" if named else r"\SitegenNamedCellsfalse",
            # \providecommand, as \SitegenSiteUrl: a text, not one of the store's numbers.
            r"\providecommand{\SitegenNamedCells}{" + _named_list(named) + "}",
            r"\newif\ifSitegenOnePrepGroups",
            r"\SitegenOnePrepGroupstrue" if one_prep else r"\SitegenOnePrepGroupsfalse",
            r"\providecommand{\SitegenOnePrepGroups}{" + _one_prep_list(one_prep) + "}",
            *_SUITE_TABLE_REFERENCE, *_site_url_lines(site_url),
            *_software_lines(software or {})]
    elif prefix:
        lines += [rf"\newif\if{prefix}SitegenSuiteNumbers",
                  rf"\{prefix}SitegenSuiteNumbers{'true' if suite_numbers else 'false'}"]
    for q in quantities:
        # '%' in a comment line would end nothing, but a newline inside `what` would; keep one line.
        what = " ".join(q.what.split())
        lines.append(f"% {what} [{_identity_comment(q)}]")
        # fmt() yields digits, '.', '-', 'inf', 'n/a' or '<0.001' (and a list such as '30, 60
        # and 120'): escaped all the same so that a future
        # kind cannot break the file, and a negative number's sign set as a minus.
        lines.append(rf"\newcommand{{\{q.macro}}}{{{tex_number(q.text)}}}")
    return "\n".join(line for line in lines if line) + "\n"


#: A site address numbers.tex may hold as it is: TeX would read % # ~ & \\ { } ^ in a macro's
#: body as commands, comments or alignment, \\url or not.
_SAFE_URL = re.compile(r"^https?://[A-Za-z0-9._\-/:?=+]+$")


def _site_url_lines(site_url: str | None) -> list[str]:
    """``\\ifSitegenSiteUrl`` and ``\\SitegenSiteUrl`` (see :func:`numbers_tex`). An address
    with a character TeX cannot hold there is left out, and a comment says so."""
    lines = [r"\newif\ifSitegenSiteUrl"]
    if not site_url:
        return lines + [r"\SitegenSiteUrlfalse"]
    if not _SAFE_URL.match(site_url):
        return lines + [f"% the site's address ({SITE_URL_ENV}) holds a character TeX cannot "
                        "take here, so the text names no address", r"\SitegenSiteUrlfalse"]
    # \providecommand, not \newcommand: it is not one of the store's numbers (read_numbers and
    # check read the \newcommand lines as those).
    return lines + [r"\SitegenSiteUrltrue", rf"\providecommand{{\SitegenSiteUrl}}{{{site_url}}}"]


def _software_lines(software: Mapping[str, Sequence[str]]) -> list[str]:
    """``\\SitegenVersion``, ``\\ifSitegenComputed``, ``\\SitegenAnalysisCode``,
    ``\\ifSitegenSuiteComputed`` and ``\\SitegenSuiteCode`` (see :func:`numbers_tex`): texts,
    not the store's numbers, so ``\\providecommand`` (read_numbers and check read the
    ``\\newcommand`` lines). A version (``0.1.0+analysis.b9b4834aba1b``) is escaped as
    catalog text is, and may break across lines (:func:`_breakable`)."""
    from sitegen import __version__

    metric8, suite = (", ".join(_breakable(escape_latex(v)) for v in software.get(key, ()))
                      for key in ("metric8", "suite"))
    return [rf"\providecommand{{\SitegenVersion}}{{{escape_latex(__version__)}}}",
            r"\newif\ifSitegenComputed",
            r"\SitegenComputedtrue" if metric8 else r"\SitegenComputedfalse",
            rf"\providecommand{{\SitegenAnalysisCode}}{{{metric8}}}",
            r"\newif\ifSitegenSuiteComputed",
            r"\SitegenSuiteComputedtrue" if suite else r"\SitegenSuiteComputedfalse",
            rf"\providecommand{{\SitegenSuiteCode}}{{{suite}}}"]


def _breakable(version: str) -> str:
    """A code version (``0.1.0+analysis.b9b4834aba1b``) that a line may break after its ``+``
    and after the ``.`` before its hash: whole, it is one word wider than a narrow column."""
    head, plus, tail = version.partition("+")
    if not plus:
        return version
    name, dot, digest = tail.rpartition(".")
    return (f"{head}+\\allowbreak{{}}{name}.\\allowbreak{{}}{digest}" if dot
            else f"{head}+\\allowbreak{{}}{tail}")


#: ``\\SitegenSuiteTable``, evaluated where the text uses it (see :func:`numbers_tex`).
_SUITE_TABLE_REFERENCE = (
    r"\makeatletter",
    r"\providecommand{\SitegenSuiteTableLabel}{\ifdefined\SitegenSuiteRegionLabel"
    r"\SitegenSuiteRegionLabel\else tab:mt-suite-region\fi}",
    r"\providecommand{\SitegenSuiteTable}{\ifdefined\SitegenNoSuiteTable the companion site"
    r"\else\ifdefined\SitegenSuiteTableOmitted the companion site"
    r"\else\if@twocolumn the companion site\else\ifSitegenSuiteRegionRows"
    r" Table~\ref{\SitegenSuiteTableLabel}\else the companion site\fi\fi\fi\fi}",
    r"\makeatother",
)


_NEWCOMMAND_RE = re.compile(r"^\\newcommand\{\\([A-Za-z]+)\}\{(.*)\}\s*$")


def read_numbers(path: Path | str) -> dict[str, str]:
    """The macros of a ``numbers.tex``: name -> expansion (as LaTeX source)."""
    out = {}
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        match = _NEWCOMMAND_RE.match(line)
        if match:
            out[match.group(1)] = match.group(2)
    return out


# ---------------------------------------------------------------------------------------------
# Entry points
# ---------------------------------------------------------------------------------------------

def _write_text(path: Path, text: str) -> Path:
    # An unchanged file keeps its time, so a manuscript's own build (make, ``latexmk -pvc``)
    # sees no change after a build that changed no number.
    write_text_unless_same(path, text)
    return path


def _shown_fractions_mirror(store: Store, parts) -> bool:
    """Whether the suite's table shows volume-fraction rows whose cell fraction only mirrors
    the ECS fraction (each crop's adding to one), read from the scope the rows come from."""
    rows = parts.get("suite_stats_matched", ((), ()))[1]
    if not rows:
        return False
    native = any(NATIVE_MARK in row[0].text for row in rows)
    scope = "native" if native else "matched"
    return cell_fraction_mirror(store.read_suite(f"{scope}_volume_fraction")) is not None


def render_paper(config: Config, store: Store, out_dir: Path | str) -> list[Path]:
    """Write the paper's generated files (tables, ``numbers.tex``) from the store alone.

    Parameters
    ----------
    config : Config
        Its ``[analysis]``, ``[suite]`` and ``[data]`` are quoted as :func:`quoted_config` gives
        them: the store's recorded values where every computed crop records other ones, else
        the configuration's.
    store : Store
        The results store, with its per-crop table and aggregate tables
        (:func:`sitegen.build.aggregate` writes them).
    out_dir : path-like
        The generated folder (normally ``config.path("paper")``); created if missing.

    Returns
    -------
    list of Path
        The files written, the stamp last.

    Raises
    ------
    StoreError
        If the store lacks a table, or its tables are not those of its rows as they are.
    QuantityError
        If two quantities get the same macro name.
    """
    missing = [name for name in QUANTITY_TABLES if name not in store.list_tables()]
    if missing:
        # Without per-crop rows there is nothing to aggregate yet: the analysis has to run first.
        hint = ("`sitegen build --render-only` computes them" if store.has_per_crop()
                else "the store has no per-crop table either: run `sitegen build` first")
        raise StoreError(f"{store.root}: no aggregate table(s) {', '.join(missing)} to render the "
                         f"paper from ({hint})")
    changed = store.tables_out_of_date()
    if changed:
        # The per-crop table would then say one thing and the summaries another.
        raise StoreError(f"{store.root}: its aggregate tables were computed before "
                         f"{rows_changed_words(changed)} last changed (a build interrupted "
                         "before it aggregated the crops it recorded?), so the paper would "
                         "contradict itself; `sitegen build --render-only` computes them again")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # The stamp goes first and comes back last: a render interrupted half-way leaves none, and
    # sitegen check reports the folder as incompletely rendered instead of trusting it.
    (out / STAMP_FILE).unlink(missing_ok=True)
    header = _header_comment(config, store)
    written = []
    per_crop = store.read_per_crop()
    # The settings as the site quotes them: the store's, where it was computed with others.
    quoted, _ = quoted_config(config, store.read_manifest())
    analysis, suite, read_with = quoted.analysis, quoted.suite, quoted.data
    parts = _table_parts(store, analysis.working_voxel_nm)
    prefix = config.paper.macro_prefix
    quantities = collect_quantities(store, analysis, suite, prefix=prefix)
    macros = {q.macro for q in quantities}
    for name, (columns, rows) in parts.items():
        if not rows:
            # An empty table says what its emptiness means, as the site's does (an empty outlier
            # table is a finding: no candidate in the groups screened), not headers over nothing.
            body = _tabular(columns, rows, empty=empty_table_text(name, per_crop))
        else:
            # The per-crop caption says what its candidates' mark means, where one is marked.
            marked = name == "per_crop" and bool(
                outlier_candidates(store) & set(per_crop["crop"].astype(str)))
            note = CANDIDATE_NOTE if marked else ""
            # And what its gap-floor mark means, where a row carries it.
            if name == "per_crop" and any(c.post == GAP_FLOOR_TEX for row in rows for c in row):
                note += gap_floor_caption(gap_floor_crops(per_crop, analysis.working_voxel_nm),
                                          analysis.working_voxel_nm)
            # The suite's caption says what its native mark means, where a row carries it.
            if name == "suite_stats_matched" and any(NATIVE_MARK in row[0].text for row in rows):
                note = NATIVE_NOTE
            body = (_longtable_words(*LONG_TABLES[name], note=note)
                    + _in_one_column(
                        LONG_TABLES[name][0], _longtable(columns, rows, *LONG_TABLES[name]))
                    if name in LONG_TABLES else _tabular(columns, rows))
        text = header + _needs_comment(body, macros) + body + "\n"
        written.append(_write_text(out / TABLE_FILES[name], text))
    # A table this store has no rows for (a store without the wider suite) is not left behind
    # from an earlier render, where a manuscript would set another store's numbers under this
    # store's text.
    for name, file_name in TABLE_FILES.items():
        if name not in parts:
            (out / file_name).unlink(missing_ok=True)
    # The suite's statistics go to a file of their own (SUITE_NUMBERS_FILE), where there are any.
    suite_numbers = [q for q in quantities if q.table in SUITE_NUMBER_TABLES]
    measured = has_all_figures(store.read_manifest())
    written.append(_write_text(out / NUMBERS_FILE, numbers_tex(
        [q for q in quantities if q.table not in SUITE_NUMBER_TABLES],
        measured=measured, header=header, suite_numbers=bool(suite_numbers),
        ecs_has_bm="bm" in read_with.ecs_classes,
        calibrated_count=analysis.protrusion_iterations == "calibrated",
        suite_imported=suite_origin(store.read_suite("native_topology")) in ("imported", "mixed"),
        suite_region_rows=bool(parts.get("suite_stats_matched", ((), ()))[1]),
        consilience_table="consilience" in parts,
        tubule_groups=names_tubules(store.read_table("region_matched")["region_group"]),
        cell_fraction_mirror=_shown_fractions_mirror(store, parts),
        channels_concordant=channels_concordant(per_crop),
        named=named_cells(store.read_manifest(), [str(c) for c in per_crop["crop"]]),
        one_prep=one_prep_groups(per_crop),
        site_url=site_url_from_env(), switches=not prefix, prefix=prefix,
        software=code_versions(per_crop, store.read_manifest()))))
    if suite_numbers:
        written.append(_write_text(out / SUITE_NUMBERS_FILE, numbers_tex(
            suite_numbers, measured=measured, header=header, switches=False)))
    else:   # not another store's suite under this one's numbers
        (out / SUITE_NUMBERS_FILE).unlink(missing_ok=True)
    written.append(_write_text(out / QUANTITIES_FILE, json.dumps(
        {"store": str(store.root.resolve()), "quantities": [q.to_json() for q in quantities]},
        indent=1) + "\n"))
    # The stamp goes last: a render interrupted before this line leaves no claim of freshness.
    written.append(write_stamp(out, store, what="paper",
                               outputs=[p.relative_to(out).as_posix() for p in written]))
    return written


