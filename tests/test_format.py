"""The one number formatter: rounding rules, and a declared kind for every shown column."""

from __future__ import annotations

import math

import pytest

from sitegen.render.format import KINDS, MISSING, P_BELOW, fmt, fmt_beside, kind_of
from sitegen.schema import PER_CROP_COLUMNS, TABLE_COLUMNS


@pytest.mark.parametrize("value,kind,text", [
    (0.0030754625, "curvature", "0.00308"),
    (-0.00667, "curvature", "-0.00667"),
    (0.000593, "curvature", "0.000593"),  # a flat liver membrane: three digits, not 0.0006
    (0.0123, "curvature", "0.0123"),
    (0.0009996, "curvature", "0.00100"),  # rounds up a decade: still three digits
    (0.1, "curvature", "0.100"),
    (2.304794, "length", "2.30"),
    (48.0, "gap", "48.0"),
    (0.1825, "fraction", "0.182"),      # 0.1825 is 0.18249999... in binary: rounds down
    (1.5922622864889986, "ratio", "1.59"),
    (-0.3333333, "delta", "-0.33"),
    (7, "count", "7"),
    (19700, "count", "19700"),
    (27.46, "sigma", "27"),
    (0.183, "percent", "18.3"),
    (0.0571, "pvalue", "0.057"),
    (0.5, "parameter", "0.5"),
    (400.0, "parameter", "400"),
    (0.95, "percent_parameter", "95"),   # a set level, not a measurement: no spurious ".0"
    (0.07, "percent_parameter", "7"),    # 0.07 * 100 is 7.000000000000001 in floating point
    (0.1234567, "parameter", "0.1234567"),  # exact, not 6 significant digits (0.123457)
    (2.56e6, "parameter", "2560000"),    # fixed point, not 2.56e+06
    (-12.5, "parameter", "-12.5"),
    (0.0, "parameter", "0"),
    (1e-7, "parameter", "1e-07"),
    (1e-5, "parameter", "0.00001"),      # fixed point down to 1e-6
    (2.5e10, "parameter", "25000000000"),  # and up to 1e15
    (2.5e16, "parameter", "2.5e+16"),
    (0.5, "percent_parameter", "50"),
])
def test_rounding(value, kind, text):
    assert fmt(value, kind) == text
    # The text is what Python's own fixed-point rounding gives: one rule, no second formatter.
    if kind == "curvature":
        # Significant digits: Python's alternate-form 'g' rounding agrees where it prints
        # fixed-point (|x| >= 1e-4; below, it switches to an exponent, which the site must not).
        assert text == f"{value:#.{KINDS[kind]}g}"
    elif kind not in ("count", "parameter", "percent", "percent_parameter"):
        assert text == f"{value:.{KINDS[kind]}f}"


@pytest.mark.parametrize("value,text", [(1.0048e-13, "1.00e-13"), (-2e-9, "-2.00e-09"),
                                        (9.99e-7, "9.99e-07"), (1.2e-6, "0.00000120")])
def test_tiny_values_print_in_scientific_notation(value, text):
    # crop9041's median H of 1e-13 (a flat patch) printed as 0.000000000000100, wide enough to
    # push its crop page off a phone's screen. Below 1e-6 the significant-digit kinds switch to
    # an exponent, with the same three digits.
    assert fmt(value, "value") == text
    assert fmt(value, "curvature") == (text if abs(value) >= 1e-9 else "0")


@pytest.mark.parametrize("value", [9.9996e-7, -9.9996e-7, 9.9951e-7])
def test_the_switch_to_an_exponent_reads_the_rounded_value(value):
    # 9.9996e-07 rounds to the three digits of 1e-06, which prints in fixed point; it prints
    # alike, not as "1.00e-06" beside a "0.00000100" of the same three digits.
    same = fmt(math.copysign(1e-6, value), "value")
    assert fmt(value, "value") == same == ("-" if value < 0 else "") + "0.00000100"


@pytest.mark.parametrize("value", [1.0048e-13, -3e-12, 9.9e-10])
def test_a_curvature_below_a_millimetre_radius_is_zero(value):
    # A median H of 1e-13 /nm is the rounding noise of H on a flat patch (a reader took 1.00e-13
    # for a measurement); below 1e-9 /nm (R > 1 mm) a curvature prints as zero, as 0.0 does.
    assert fmt(value, "curvature") == fmt(0.0, "curvature") == "0"
    assert fmt(1e-9, "curvature") == "1.00e-09"


def test_negative_zero_is_zero():
    # A zero of a significant-digit kind is "0": "0.000" beside a "0.0000102" in one column of
    # a crop table read as the larger.
    assert fmt(-0.0, "curvature") == fmt(0.0, "value") == "0"
    assert fmt(-0.00001, "curvature") == "-0.0000100"  # small, not zero: three digits, no exponent
    assert fmt(-0.004, "length") == "0.00"


def test_missing_values():
    assert fmt(None, "gap") == MISSING
    assert fmt(math.nan, "ratio") == MISSING


def test_count_must_be_whole():
    with pytest.raises(ValueError, match="a count must be a whole number"):
        fmt(2.5, "count")


def test_unknown_kind():
    with pytest.raises(KeyError, match="unknown number kind 'fancy'"):
        fmt(1.0, "fancy")


def _numeric(columns):
    return [name for name, col in columns.items() if col.dtype in ("float", "int")]


@pytest.mark.parametrize("table", sorted(TABLE_COLUMNS))
def test_every_numeric_table_column_has_a_kind(table):
    """A column reaching a page or the paper never falls back to an accidental rounding."""
    for column in _numeric(TABLE_COLUMNS[table]):
        assert kind_of(column) in KINDS, (table, column)


def test_every_numeric_per_crop_column_has_a_kind():
    for column in _numeric(PER_CROP_COLUMNS):
        assert kind_of(column) in KINDS, column
        # Columns documented as counts are shown as counts, never with decimals.
        if PER_CROP_COLUMNS[column].unit == "count":
            assert kind_of(column) == "count", column


# The kind each family of columns must print as, restated by hand from the table in the
# docstring of sitegen.render.format (what a quantity is decides its rounding), not read from
# COLUMN_KINDS, the lookup these tests check: a p-value printed to three significant digits, or
# an interval of delta printed as a fraction, must fail here.
@pytest.mark.parametrize("column, kind", [
    ("abs_curvature_p50_nm-1", "curvature"), ("curvature_robust_p50_nm-1", "curvature"),
    ("abs_curvature_p50_nm-1_iqr_lo", "curvature"), ("group_median_H", "curvature"),
    ("H_chem_no_outliers", "curvature"),
    ("abs_deviation_p50_nm", "length"), ("deviation_p50_nm", "length"), ("d_hpf", "length"),
    ("group_median_d", "length"), ("mean_edge_nm", "length"), ("protrusion_trim_nm", "length"),
    ("gap_p50_nm", "gap"), ("gap_p50_nm_iqr_hi", "gap"), ("g_chem", "gap"),
    ("m8_chem_nm", "gap"), ("gap_clim_hi_nm", "gap"),
    ("gap_bounded_frac", "fraction"), ("gap_bounded_frac_median", "fraction"),
    ("frac_convex", "fraction"), ("frac_protrusion_iqr_hi", "fraction"),
    ("ecs_facing_frac", "fraction"),
    ("H_ratio", "ratio"), ("d_ratio", "ratio"), ("g_ratio_chem_over_hpf_no_outliers", "ratio"),
    ("m5_over_m8_hpf", "ratio"),
    ("cliffs_delta", "delta"), ("ci95_lo", "delta"), ("ci95_hi", "delta"),
    ("score95_lo", "delta"), ("score95_hi", "delta"), ("cliff_delta", "delta"),
    ("m5_delta", "delta"), ("m8_delta", "delta"),
    ("n_crops", "count"), ("n_chem_no_outliers", "count"), ("group_n", "count"),
    ("patch_faces", "count"), ("total_faces", "count"), ("cell_id", "count"),
    ("protrusion_iterations", "count"), ("edt_voxels", "count"),
    ("mann_whitney_p", "pvalue"), ("mann_whitney_q", "pvalue"), ("mw_p", "pvalue"),
    ("mw_q", "pvalue"),
    ("chem_median", "value"), ("hpf_ci_hi", "value"), ("diff_ci_lo", "value"),
    ("m5_chem_nm", "value"), ("ecs_frac", "value"), ("ecs_fraction", "value"),
    ("roughness_rms_nm", "value"),
    ("voxel_nm", "parameter"), ("native_voxel_nm", "parameter"), ("mw_u", "parameter"),
])
def test_each_family_of_columns_prints_as_the_kind_of_quantity_it_is(column, kind):
    assert kind_of(column) == kind


def test_every_p_value_and_every_delta_column_prints_as_one():
    """The same, from each column's own meaning in the store's schema: every numeric column
    described as a p- or q-value rounds as a p-value (three decimals, <0.001 below), and every
    one described as Cliff's delta or an end of its interval rounds as a delta."""
    seen = 0
    for table, columns in TABLE_COLUMNS.items():
        for column in _numeric(columns):
            meaning = columns[column].meaning
            if "p-value" in meaning or "q-value" in meaning:
                assert kind_of(column) == "pvalue", (table, column)
                seen += 1
            elif "Cliff's delta" in meaning:
                assert kind_of(column) == "delta", (table, column)
                seen += 1
    # effect_sizes (delta, two intervals, p, q), the suite's (delta, p, q), consilience's deltas
    assert seen >= 12


def test_a_missing_value_of_a_nullable_integer_column_reads_n_a():
    # The suite's counts are empty where nothing was counted; pandas reads them as pd.NA.
    import pandas as pd

    from sitegen.render.format import MISSING, fmt

    assert fmt(pd.NA, "count") == MISSING
    assert fmt(pd.array([3, None], dtype="Int64")[0], "count") == "3"


@pytest.mark.parametrize("column, value, text", [
    ("full_percentiles_nm_p50", 9.1734, "9.17"), ("narrow_mean_nm", 9.1734, "9.17"),
    ("ecs_fraction", 0.047894, "0.0479"), ("narrow_fraction", 0.000685, "0.000685"),
])
def test_the_suites_per_crop_values_keep_three_significant_digits(column, value, text):
    """As the suite's statistics print their medians and intervals (Results), so that a crop's
    value and a group's quartile that is that value read alike."""
    from sitegen.render.views import number_text

    assert number_text(value, column) == text


@pytest.mark.parametrize("p, text", [
    (0.0004999, "<0.001"),   # rounds to 0.000 at three decimals, and is not zero
    (3.1e-6, "<0.001"),      # the least exact p of 12 against 10 crops, 2 / C(22, 10)
    (0.0005, "0.001"),       # stored just above 0.0005: rounds up to a printable 0.001
    (0.0, "0.000"),          # a zero stays what it is (no permutation test gives one)
    (0.0025252525, "0.003"),  # the study's least p (6 against 6 crops), three decimals
])
def test_a_p_value_too_small_for_three_decimals_prints_as_below_a_thousandth(p, text):
    assert fmt(p, "pvalue") == text


@pytest.mark.parametrize("lo,hi,expected", [
    # The study's flat-cut bracket (Methods): five digits separate its ends within 2 % of width.
    (0.001999833445805823, 0.0020116956951635296, ("0.0019998", "0.0020117")),
    # Three digits are the least, and an end already on the grid stays where it is.
    (0.0019, 0.0021, ("0.00190", "0.00210")),
    (123.456, 125.01, ("123.45", "125.01")),
    (1.5, 1.5, ("1.50", "1.50")),
])
def test_a_bracket_prints_ends_that_still_hold_it(lo, hi, expected):
    """Rounded outward (lower end down, upper up), at the fewest significant digits that widen
    the interval by at most 2 % of its width: the printed ends never exclude a value inside."""
    from sitegen.render.format import BRACKET_SLACK, fmt_bracket

    low, high = fmt_bracket(lo, hi)
    assert (low, high) == expected
    assert float(low) <= lo and float(high) >= hi
    assert float(high) - float(low) <= (1 + BRACKET_SLACK) * (hi - lo) + 1e-12


def test_a_bracket_needs_an_ordered_positive_interval():
    from sitegen.render.format import fmt_bracket

    for lo, hi in ((0.0, 1.0), (2.0, 1.0), (1.0, math.inf)):
        with pytest.raises(ValueError, match="fmt_bracket needs 0 < lo <= hi"):
            fmt_bracket(lo, hi)


@pytest.mark.parametrize("lo,hi,expected", [
    # 3 digits (step 1e-5): 0.00190..0.00202 widens 0.0001114 by 7.7 %; 4 digits (step 1e-6):
    # 0.001900..0.002012 by 0.54 %. The upper end 0.0020114 must go UP to 0.002012 (a rounding
    # to nearest would print 0.002011 and exclude hi).
    (0.0019, 0.0020114, ("0.001900", "0.002012")),
    # width 0.4998: 3 digits give 5.00..5.51 (+2.04 %, over the 2 % slack), 4 digits
    # 5.005..5.505 (+0.04 %).
    (5.0051, 5.5049, ("5.005", "5.505")),
    # hi >= 1000: 3 significant digits would need negative places (1230..5680); no decimals
    # are printed instead: 1230..5679 widens 4448.5 by 0.01 %.
    (1230.4, 5678.9, ("1230", "5679")),
])
def test_a_bracket_rounds_outward_at_the_fewest_digits_within_the_slack(lo, hi, expected):
    from sitegen.render.format import fmt_bracket

    assert fmt_bracket(lo, hi) == expected
    low, high = map(float, expected)
    assert low <= lo and high >= hi


@pytest.mark.parametrize(("value", "printed"), [
    (0.04975, "0.0498"),   # the study's p for cells per µm³: three decimals would say 0.050
    (0.0496, "0.0496"),
    (0.0499999, "0.0499999"),   # as many digits as it takes
    (0.057, "0.057"), (0.0504, "0.050"),   # 0.050 is not below 0.05, nor is 0.0504
    (0.05, "0.050"), (0.0001, P_BELOW), (float("nan"), MISSING)])
def test_a_value_beside_a_threshold_prints_on_its_own_side_of_it(value, printed):
    got = fmt_beside(value, "pvalue", 0.05)
    assert got == printed
    if printed not in (P_BELOW, MISSING):
        assert (float(got) < 0.05) == (value < 0.05)
        assert float(got) == round(value, len(got.split(".")[1]))   # rounded, not cut
