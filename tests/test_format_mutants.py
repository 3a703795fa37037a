"""Pins found unguarded by a mutation review of the number formatter and the paper's quantities.

Most of the suite checks the site and the paper against ``fmt(value, kind_of(column))``, i.e.
against the formatter itself, so a change of a rounding rule, a column's kind or a macro's
meaning passes unseen there. Each test here states its expected text as derived by hand from the
rule the module docstrings give (sitegen/render/format.py, sitegen/render/quantities.py) or from
SPEC, never from the code's own output.
"""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from paper_support import PUBLISHED_PER_CROP, study_store
from sitegen.analysis.params import Params
from sitegen.render.format import fmt, kind_of
from sitegen.render.quantities import (FIGURES, FIGURES_PATH, collect_quantities,
                                       figure_quantities, guide_quantities, parameter_quantities)


# --- format.py: the rounding rule -------------------------------------------------------------

@pytest.mark.parametrize("value, kind, text", [
    # The docstring's own example: 0.0135 is stored as 0.013499999..., so at three decimals it
    # prints 0.013 (a decimal half-up or half-even rounding of "0.0135" would give 0.014).
    (0.0135, "fraction", "0.013"),
    # The mirror case: 0.0125 is stored as 0.01250000000000000069..., above the tie, so 0.013
    # (a half-even rounding of the decimal text "0.0125" would give 0.012).
    (0.0125, "fraction", "0.013"),
    # 0.045 is stored as 0.04499999999999999833...: below the tie, 0.04 at two decimals.
    (0.045, "delta", "0.04"),
])
def test_a_decimal_tie_is_decided_by_the_stored_binary_value(value, kind, text):
    assert fmt(value, kind) == text


@pytest.mark.parametrize("value, kind, text", [
    # Exact binary ties (0.125, 2.5, 48.25 are exactly representable): Python's formatting, the
    # rule the docstring names, rounds an exact tie to the even digit, not up.
    (0.125, "ratio", "0.12"),
    (2.5, "sigma", "2"),
    (48.25, "gap", "48.2"),
    (0.375, "delta", "0.38"),   # 7 is odd: the even neighbour is up
])
def test_an_exact_binary_tie_rounds_to_even_as_python_formatting_does(value, kind, text):
    assert fmt(value, kind) == text


# --- format.py: magnitudes and the significant-digit kinds -------------------------------------

def test_the_scientific_switch_is_strictly_below_one_millionth():
    """SCIENTIFIC_BELOW: 'Below this magnitude the significant-digit kinds print in scientific
    notation'. 1e-6 itself is not below it: fixed point, three significant digits, i.e. 1.00
    in the 6th..8th decimals -> 0.00000100."""
    assert fmt(1e-6, "value") == "0.00000100"
    assert fmt(-1e-6, "value") == "-0.00000100"
    assert fmt(1e-6, "curvature") == "0.00000100"


@pytest.mark.parametrize("value, kind, text", [
    # Three significant digits need no decimal at or above 100: 104.9 -> 105 (COLUMN_KINDS'
    # comment on m5_: "105, not 104.9"), 999.6 -> 1000 (rounded up a decade, still no decimal).
    (104.9, "value", "105"),
    (999.6, "value", "1000"),
    (48.46, "value", "48.5"),  # the table's example 48.5: one decimal for two integer digits
])
def test_a_large_value_gets_no_decimals(value, kind, text):
    assert fmt(value, kind) == text


def test_a_value_of_five_integer_digits_prints_every_integer_digit():
    """Three significant digits end in the hundreds for 12345: no decimals, and the integer
    digits beyond the third are kept, not zeroed (12300 would read as a count rounded by
    hand; format.py's table says so)."""
    assert fmt(12345.0, "value") == "12345"
    assert fmt(-12345.4, "value") == "-12345"


def test_infinity_keeps_its_sign():
    """fmt yields 'inf' for an infinite value (paper.numbers_tex: "digits, '.', '-', 'inf' or
    'n/a'"): not n/a, which means absent, and with its sign, as any other number keeps it."""
    assert fmt(math.inf, "ratio") == "inf"
    assert fmt(-math.inf, "ratio") == "-inf"
    assert fmt(-math.inf, "curvature") == "-inf"


def test_a_count_beyond_two_to_the_53_is_exact():
    """'exactly: a cell id may exceed the 2^53 a float holds'. 2**53 + 1 = 9007199254740993
    has no float of its own (a float rounds it to ...992)."""
    assert fmt(2**53 + 1, "count") == "9007199254740993"
    assert fmt(np.uint64(2**63 + 1), "count") == "9223372036854775809"


# --- format.py: parameters ---------------------------------------------------------------------

def test_a_parameter_keeps_twelve_significant_digits_and_no_more():
    """'as few digits as exact, to 12': 0.1234567890123 (13 significant digits) prints its first
    twelve, rounded: 0.123456789012 (the 13th digit, 3, rounds down)."""
    assert fmt(0.1234567890123, "parameter") == "0.123456789012"
    assert fmt(123456.7890123, "parameter") == "123456.789012"


@pytest.mark.parametrize("value, text", [
    # _shortest: fixed point from 1e-6 (inclusive) up to 1e15 (exclusive), as test_format's
    # comments say ("fixed point down to 1e-6", "and up to 1e15").
    (1e-6, "0.000001"),
    (-1e-6, "-0.000001"),
    (9.99e14, "999000000000000"),
    (1e15, "1e+15"),
])
def test_a_parameter_switches_to_an_exponent_at_the_documented_bounds(value, text):
    assert fmt(value, "parameter") == text


# --- format.py: the kind of each published column ---------------------------------------------

@pytest.mark.parametrize("column, value, text", [
    # p-values: 'pvalue', 3 decimals (0.057), whatever table they are in.
    ("mann_whitney_p", 0.0571, "0.057"),
    ("mw_p", 0.0571, "0.057"),
    ("mw_q", 0.1149, "0.115"),
    # bd-clip is a fraction (module table: "bd-clip, convex share", 3 decimals), not a gap.
    ("gap_bounded_frac", 0.1834, "0.183"),
    ("gap_bounded_frac_median", 0.0426, "0.043"),
    # |H| per crop and its group median: curvature, 3 significant digits.
    ("abs_curvature_p50_nm-1", 0.0030754625, "0.00308"),
    ("group_median_H", 0.000593, "0.000593"),
    # |d|: a sub-voxel length, 2 decimals.
    ("abs_deviation_p50_nm", 2.304794, "2.30"),
    # Outlier ratios: 'ratio', 2 decimals (0.45 stays 0.45, not the curvature's 0.450).
    ("H_ratio", 0.45, "0.45"),
    ("d_ratio", 1.5922, "1.59"),
    # Cliff's delta's score interval: 'delta', 2 decimals.
    ("score95_lo", -0.3333, "-0.33"),
    # Metric 5 gaps in the consilience table: 3 significant digits (105, not 104.9).
    ("m5_chem_nm", 104.9, "105"),
    ("m8_chem_nm", 48.04, "48.0"),
])
def test_each_published_column_rounds_as_its_kind_says(column, value, text):
    assert fmt(value, kind_of(column)) == text


# --- quantities.py: what each macro holds -------------------------------------------------------

@pytest.fixture(scope="module")
def study(tmp_path_factory):
    store = study_store(tmp_path_factory.mktemp("mutants") / "results")
    return store, collect_quantities(store, Params())


def test_iqr_macros_hold_the_quartile_their_name_says(study):
    """<...><Stat>: IqrLo is the first quartile, IqrHi the third; Q1 <= median <= Q3 for every
    row and metric that has all three."""
    _, quantities = study
    by_macro = {q.macro: q for q in quantities}
    checked = 0
    for q in quantities:
        # (The suite's medians come with a bootstrap interval, CiLo/CiHi, not quartiles.)
        if q.origin != "table" or not q.macro.endswith("Median") or q.table.startswith("suite"):
            continue
        stem = q.macro[: -len("Median")]
        lo, hi = by_macro[stem + "IqrLo"], by_macro[stem + "IqrHi"]
        assert lo.column.endswith("_iqr_lo") and hi.column.endswith("_iqr_hi"), stem
        assert q.column.endswith("_median"), stem
        if None not in (lo.value, q.value, hi.value):
            assert lo.value <= q.value <= hi.value, stem
            checked += 1
    assert checked > 50


def test_no_outliers_macros_come_from_the_tables_without_the_candidates(study):
    """'the table without outlier candidates appends NoOutliers'; sensitivity '...Ratio' is the
    ratio with all crops and '...RatioNoOutliers' the one with the candidates excluded."""
    _, quantities = study
    n = 0
    for q in quantities:
        if q.origin != "table":
            continue
        if q.table in ("overall", "overall_no_outliers", "region_matched",
                       "region_matched_no_outliers"):
            assert q.macro.endswith("NoOutliers") == q.table.endswith("_no_outliers"), q.macro
            n += 1
        if q.table == "sensitivity":
            assert q.macro.endswith("NoOutliers") == q.column.endswith("_no_outliers"), q.macro
            n += 1
    assert n > 400


def test_the_crop_counts_are_counted_from_the_published_table(study):
    """NCropsHPF, NUngroupedCrops and NSensitivityChanged, counted here from the published CSV
    and the sensitivity table's n columns, not through the quantity code."""
    store, quantities = study
    texts = {q.macro: q.text for q in quantities}
    with open(PUBLISHED_PER_CROP, newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    hpf = sum(r["prep"] == "Rapid HPF" for r in rows)
    chem = sum(r["prep"] == "Chemical" for r in rows)
    ungrouped = sum(r["region_group"].strip() == "" for r in rows)
    assert texts["NCropsHPF"] == str(hpf) and texts["NCropsChemical"] == str(chem)
    assert hpf + chem == len(rows) and texts["NCrops"] == str(len(rows))
    assert texts["NUngroupedCrops"] == str(ungrouped)
    sens = store.read_table("sensitivity")
    changed = sum(int(a) != int(b) or int(c) != int(d) for a, b, c, d in zip(
        sens["n_chem"], sens["n_chem_no_outliers"], sens["n_hpf"], sens["n_hpf_no_outliers"]))
    assert texts["NSensitivityChanged"] == str(changed)


def test_a_macro_prefix_goes_in_front(study):
    """[paper] macro_prefix: 'Letters put before every macro name'."""
    store, quantities = study
    prefixed = collect_quantities(store, Params(), prefix="Demo")
    assert [q.macro for q in prefixed] == ["Demo" + q.macro for q in quantities]


def test_parameter_lengths_are_voxels_times_the_working_voxel():
    """On an 8 nm grid (hand arithmetic from Params' defaults): pad 4 vox = 32 nm, ECS-facing
    radius 1 vox = 8 nm, cap trim 2 vox = 16 nm, surface sigma 1.5 vox = 12 nm."""
    texts = {q.macro: q.text for q in parameter_quantities(Params(working_voxel_nm=8.0))}
    assert texts["WorkingVoxelNm"] == "8"
    assert texts["BBoxPadNm"] == "32"
    assert texts["EcsFacingRadiusNm"] == "8"
    assert texts["CapTrimNm"] == "16"
    assert texts["SurfaceSigmaNm"] == "12"


def test_the_statistics_rules_read_as_spec_gives_them():
    """SPEC: a face is in the patch with 'at least 50%' of its vertices; outlier screen 'more
    than 1.7x or less than 0.6x', groups 'n >= 3'; the interval level 95 % (percent, no '.0').
    The multiples in the ratio kind's two decimals, as the Methods page prints them."""
    texts = {q.macro: q.text for q in parameter_quantities(Params())}
    assert texts["PatchFaceVertexPercent"] == "50"
    assert texts["ConfidencePercent"] == "95"
    assert texts["OutlierHigh"] == "1.70"
    assert texts["OutlierLow"] == "0.60"
    assert texts["OutlierMinN"] == "3"
    assert texts["SurfaceSigmaNm"] == "24"   # 1.5 working voxels of 16 nm (SPEC 1.3)


def test_the_whole_cell_caveat_is_five_microns_and_its_curvature():
    """WHOLE_CELL_RADIUS_NM = 5000 nm: 5 um (nm / 1000), and a sphere of that radius has
    |H| = 1/R = 1/5000 = 0.0002 /nm."""
    texts = {q.macro: q.text for q in guide_quantities()}
    assert texts["GuideWholeCellRadiusUm"] == "5"
    assert texts["GuideWholeCellAbsH"] == "0.0002"


def test_measurement_figures_read_in_their_units():
    """A cylinder bias of 0.0123 is 1.23 %, shown as a percent to one decimal: 1.2 (no % sign);
    an effective sigma of 27.46 nm is a whole-nm sigma: 27; the flat floor of |H| 0.000593 keeps
    three significant digits; the mean edge 17.456 nm two decimals."""
    values = {"cylinder_curvature_bias": 0.0123, "protrusion_sigma_eff_published_nm": 27.46,
              "protrusion_sigma_eff_calibrated_nm": 55.5,
              "flat_tilted_abs_curvature_p50_nm-1": 0.000593,
              "protrusion_mean_edge_nm": 17.456}
    manifest = {"store": {FIGURES_PATH[0]: {FIGURES_PATH[1]: values}}}
    texts = {q.macro: q.text for q in figure_quantities(manifest)}
    assert texts["CylinderBiasPercent"] == "1.2"
    assert texts["EffectiveProtrusionSigma"] == "27"
    assert texts["CalibratedProtrusionSigma"] == "56"   # 55.5 is an exact tie: to even
    assert texts["FlatNoiseFloorAbsH"] == "0.000593"
    assert texts["ProtrusionMeanEdgeNm"] == "17.46"
    assert {f.macro for f in FIGURES} >= set(texts)


def test_a_boolean_is_not_a_measured_figure():
    """figure_value: a figure 'as a number'; true/false in a manifest is not one."""
    manifest = {"store": {FIGURES_PATH[0]: {FIGURES_PATH[1]: {"cylinder_radius_nm": True}}}}
    texts = {q.macro: q.text for q in figure_quantities(manifest)}
    assert texts["CylinderRadiusNm"] == "n/a"


# --- paper.py: the thin parts around fmt -------------------------------------------------------

def test_table_format_reserves_sign_integers_and_decimals():
    """siunitx table-format '-2.2': a sign, two integer digits, two decimals, for the widest of
    -0.33, 12.5 and 7; n/a is not a number and does not count."""
    from sitegen.render.paper import _table_format

    assert _table_format(["-0.33", "12.5", "7", "n/a"]) == "-2.2"
    assert _table_format(["0.183", "1.5"]) == "1.3"


def test_a_non_number_in_an_s_column_is_braced():
    """'In an S column anything that is not a plain number (n/a, a header) must be braced'."""
    from sitegen.render.paper import Cell, _tex_cell

    assert _tex_cell(Cell("n/a", column="x"), True) == "{n/a}"
    assert _tex_cell(Cell("-0.33", column="x"), True) == "-0.33"
    # Flush right (a mixed column): a number is text, with a real minus.
    assert _tex_cell(Cell("-0.33", column="x"), True, s_column=False) == r"\ensuremath{-}0.33"


def test_the_changed_n_mark_is_on_the_candidates_excluded_column_only():
    """The '*' marks the rows the exclusion changed, in the 'candidates excluded' n column."""
    import pandas as pd

    from sitegen.render.paper import _n_pair

    row = pd.Series({"n_chem": 4, "n_hpf": 3, "n_chem_no_outliers": 3, "n_hpf_no_outliers": 3,
                     "n_changed": True})
    assert _n_pair("")(row).text == "4/3"
    assert _n_pair("_no_outliers")(row).text == "3/3*"


def test_a_list_of_numbers_takes_the_manuscripts_and():
    """tex_number: 'A list of numbers ("30, 60 and 120", the roughness scales) takes the
    manuscript's word for "and", \\SitegenAnd'; a leading hyphen-minus is a real minus."""
    from sitegen.render.paper import tex_number

    assert tex_number("30, 60 and 120") == r"30, 60 \SitegenAnd{} 120"
    assert tex_number("-0.33") == r"\ensuremath{-}0.33"


def test_a_parameter_of_negative_zero_reads_zero():
    """The module's rule 'never -0' holds for parameters too (-0.0 + 0.0 is +0.0 in IEEE 754)."""
    assert fmt(-0.0, "parameter") == "0"
    assert fmt(-0.5, "parameter") == "-0.5"
