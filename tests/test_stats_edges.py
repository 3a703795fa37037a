"""The edges of the code behind the published numbers (sitegen.stats, sitegen.suite_stats and
the paper's quantities), where a mutation review found that a plausible slip passed the suite:
missing values, the outlier screen's strict bounds, a preparation emptied by the screen, the
direction of the effect-size intervals, the bootstrap's exact/Monte Carlo switch and its
inverse-CDF quantiles where a cumulative share lands on p exactly, a rank correlation against a
linear one, and the macros the methods text quotes.

Expected values come from the reference files (read with csv/json), hand computations shown in
the docstrings and comments, analytic facts, or scipy/numpy directly, never from the code under
test.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import re
from fractions import Fraction
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sitegen import stats
from sitegen import suite_stats as S
from sitegen.schema import SUMMARY_COLUMNS

RESULTS = Path(__file__).resolve().parents[1] / "reference" / "ecs-analysis" / "results"

H, D, G = "abs_curvature_p50_nm-1", "abs_deviation_p50_nm", "gap_p50_nm"
CHEM, HPF = "Chemical", "Rapid HPF"


def _rows(spec):
    """spec: list of (crop, tissue, region, prep, {column: value}); other columns 1.0."""
    rows = []
    for crop, tissue, region, prep, values in spec:
        row = {"crop": crop, "tissue": tissue, "region_group": region, "prep": prep}
        row.update({c: 1.0 for c in SUMMARY_COLUMNS})
        row.update(values)
        rows.append(row)
    return pd.DataFrame(rows)


# ------------------------------------------------------------------ stats.py: missing values

def test_medians_skip_missing_values_and_n_crops_counts_rows():
    """Module docstring: 'n_crops counts its rows; medians and quartiles are taken over the
    finite values'. Gap [10, 20, 30, NaN]: type 6 on the three finite values, n = 3:
    Q1 h = 4 * 0.25 = 1 -> x1 = 10; median h = 2 -> 20; Q3 h = 3 -> 30. n_crops = 4 rows.
    (Catches S06: NaN kept in the sort gives median 25; S39: n_crops = finite count = 3.)"""
    assert stats.quantile_type6([1.0, 2.0, 3.0, float("nan")], 0.5) == 2.0
    table = _rows([(f"c{i}", "Liver", "A", CHEM, {G: v})
                   for i, v in enumerate([10.0, 20.0, 30.0, float("nan")])])
    row = stats.overall(table).iloc[0]
    assert row["n_crops"] == 4
    assert (row[f"{G}_iqr_lo"], row[f"{G}_median"], row[f"{G}_iqr_hi"]) == (10.0, 20.0, 30.0)
    # independent: numpy's type 6 on the finite values
    assert np.allclose(np.percentile([10.0, 20.0, 30.0], [25, 50, 75], method="weibull"),
                       [10.0, 20.0, 30.0])


# ------------------------------------------------------------------ stats.py: outlier screen

@pytest.mark.parametrize("value", [1.7, 0.6])
@pytest.mark.parametrize("column", [H, D])
def test_a_ratio_of_exactly_1_7_or_0_6_is_not_flagged(value, column):
    """SPEC / OUTLIER docstring: 'MORE than 1.7 or LESS than 0.6 times the group median'.
    Group 1, 1, value: type-6 median x_2 = 1.0, so the ratio is value / 1.0 == value exactly.
    (Catches S12 '>=' and S13 '<='.)"""
    table = _rows([(f"c{i}", "Liver", "A", CHEM, {column: v})
                   for i, v in enumerate([1.0, 1.0, value])])
    assert stats.outliers(table).empty


def _screen_table():
    # Group A, Chemical: |H| 1e-3, 1e-3, 1e-2, 1e-2 -> type-6 median (h = 2.5) = 5.5e-3;
    # ratios 0.18 (< 0.6) and 1.82 (> 1.7): all four flagged, Chemical emptied.
    # Group B, Chemical: |H| 1, 1, 1, 5 (x1e-3) -> median 1e-3, only b3 (ratio 5) flagged.
    # HPF: two crops per group (never screened).
    spec = [(f"a{i}", "Liver", "A", CHEM, {H: v}) for i, v in enumerate([1e-3, 1e-3, 1e-2, 1e-2])]
    spec += [(f"ah{i}", "Liver", "A", HPF, {H: 1e-3}) for i in range(2)]
    spec += [(f"b{i}", "Liver", "B", CHEM, {H: v}) for i, v in enumerate([1e-3, 1e-3, 1e-3, 5e-3])]
    spec += [(f"bh{i}", "Liver", "B", HPF, {H: 1e-3}) for i in range(2)]
    return _rows(spec)


def test_a_prep_emptied_by_the_screen_keeps_its_rows_and_counts_as_changed():
    """region_matched docstring: 'Which groups are matched is decided on all crops, so that the
    table with the candidates excluded has the same rows (a prep left empty: n_crops 0, NaN)';
    overall docstring: 'A (tissue, prep) group left empty keeps its row'; sensitivity:
    'n_changed (True where excluding the candidates changed EITHER n)'.
    (Catches S10, S11 and S21.)"""
    t = stats.build_tables(_screen_table())
    assert sorted(t.outliers["crop"]) == ["a0", "a1", "a2", "a3", "b3"]
    keys = ["tissue", "region_group", "prep"]
    assert (t.region_matched_no_outliers[keys].values.tolist()
            == t.region_matched[keys].values.tolist())
    a_chem = t.region_matched_no_outliers.set_index(keys).loc[("Liver", "A", CHEM)]
    assert a_chem["n_crops"] == 0 and math.isnan(a_chem[f"{H}_median"])
    # Overall: Liver/Chemical has 8 crops, 5 excluded -> 3 remain; remove all Chemical crops
    # of the tissue by screening only group A to see the empty row kept.
    only_a = _screen_table()
    only_a = only_a[~only_a["crop"].str.startswith("b")]
    ov = stats.overall(only_a, exclude=["a0", "a1", "a2", "a3"]).set_index(["tissue", "prep"])
    assert list(ov.index) == [("Liver", CHEM), ("Liver", HPF)]
    assert ov.loc[("Liver", CHEM), "n_crops"] == 0
    sens = t.sensitivity.set_index("region_group")
    # A: n_chem 4 -> 0, n_hpf 2 -> 2; B: n_chem 4 -> 3, n_hpf 2 -> 2: only one n changes.
    assert (sens.loc["B", "n_chem"], sens.loc["B", "n_chem_no_outliers"]) == (4, 3)
    assert (sens.loc["B", "n_hpf"], sens.loc["B", "n_hpf_no_outliers"]) == (2, 2)
    assert bool(sens.loc["A", "n_changed"]) and bool(sens.loc["B", "n_changed"])


# ------------------------------------------------------------------ stats.py: effect sizes

def _newcombe_lower_root(m, n, confidence=0.95):
    """theta_hat = 1: the lower root of (t - 1)^2 = z^2 V(t), V written out from Hanley and
    McNeil's Q1 = t/(2-t), Q2 = 2t^2/(1+t) with both sizes N = (m+n)/2 (Newcombe 2006)."""
    from scipy.optimize import brentq
    from scipy.stats import norm

    z = norm.ppf((1 + confidence) / 2)
    big_n = (m + n) / 2

    def f(t):
        v = (t * (1 - t) + (big_n - 1) * (t / (2 - t) - t * t)
             + (big_n - 1) * (2 * t * t / (1 + t) - t * t)) / (m * n)
        return (t - 1) ** 2 - z * z * v

    return 2 * brentq(f, 0.3, 0.9, xtol=1e-15) - 1


def test_effect_size_intervals_are_oriented_chemical_minus_hpf():
    """Three Chemical crops all above four HPF crops (the study's Bile canaliculus pattern):
    delta = +1 (positive: Chemical higher, effect_sizes docstring); every bootstrap resample is
    separated too, so the bootstrap interval is the point [1, 1]; Newcombe's score interval is
    [2 t* - 1, 1] with t* the root above (~0.0794). (Catches S25 and S26: intervals computed
    HPF vs Chemical read [-1, -1] and [-1, -0.079] beside delta = +1.)"""
    chem, hpf = [5.0, 6.0, 7.0], [1.0, 2.0, 3.0, 4.0]
    spec = [(f"c{i}", "Liver", "A", CHEM, {H: v * 1e-3, D: v, G: 10 * v}) for i, v in enumerate(chem)]
    spec += [(f"h{i}", "Liver", "A", HPF, {H: v * 1e-3, D: v, G: 10 * v}) for i, v in enumerate(hpf)]
    eff = stats.effect_sizes(_rows(spec))
    want_lo = _newcombe_lower_root(3, 4)
    assert 0.07 < want_lo < 0.09
    assert len(eff) == 3
    for _, row in eff.iterrows():
        assert row["cliffs_delta"] == 1.0
        assert (row["ci95_lo"], row["ci95_hi"]) == (1.0, 1.0)
        assert row["score95_lo"] == pytest.approx(want_lo, abs=1e-9)
        assert row["score95_hi"] == 1.0
        assert row["score95_lo"] <= row["cliffs_delta"] <= row["score95_hi"]


def test_exact_bootstrap_is_used_up_to_a_million_resample_pairs():
    """EXACT_BOOTSTRAP_MAX_PAIRS = 1,000,000 (documented): a resample of n is one of
    C(2n-1, n) multisets, so 6 vs 7 crops is C(11,6) C(13,7) = 462 * 1716 = 792,792 pairs
    (exact) and 7 vs 7 is 1716^2 = 2,944,656 (Monte Carlo). (Catches S31.) Those two leave any
    threshold between them possible; 3 vs 10 crops, C(5,3) C(19,10) = 10 * 92,378 = 923,780
    pairs (exact), and 2 vs 11, C(3,2) C(21,11) = 3 * 352,716 = 1,058,148 (Monte Carlo), pin it
    to within 7 % below and 6 % above the million."""
    assert math.comb(11, 6) * math.comb(13, 7) == 792_792
    assert math.comb(5, 3) * math.comb(19, 10) == 923_780
    assert math.comb(3, 2) * math.comb(21, 11) == 1_058_148
    rng = np.random.default_rng(1)
    for n1, n2, exact in ((6, 7, True), (7, 7, False), (3, 10, True), (2, 11, False)):
        _, _, method = stats.cliffs_delta_interval(rng.normal(size=n1), rng.normal(size=n2),
                                                   label="g")
        if exact:
            assert method == "exact bootstrap", (n1, n2, method)
        else:
            assert method.startswith("bootstrap B=20000"), (n1, n2, method)


def test_monte_carlo_interval_ends_are_values_delta_can_take():
    """Docstring: the interval is the quantiles 'inverse of the distribution function' of the
    resampled delta, so each end is an attained delta k / (n1 n2), here k / 49. (Catches S30,
    numpy's 'linear' interpolation, which gives 9.05 / 49 on these data.)"""
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=7), rng.normal(0.3, size=7)
    lo, hi, method = stats.cliffs_delta_interval(x, y, label="g")
    assert method.startswith("bootstrap B=")
    for end in (lo, hi):
        assert abs(end * 49 - round(end * 49)) < 1e-9, end * 49


# ---------------------------------------------- inverse-CDF quantiles that land on an atom exactly

def _inverse_cdf(values, p):
    """Smallest v with share(<= v) >= p, exact (Fractions)."""
    values = sorted(values)
    k = len(values)
    for i, v in enumerate(values):
        if Fraction(i + 1, k) >= p:
            return v
    return values[-1]


def test_bootstrap_quantiles_take_the_atom_whose_cumulative_share_equals_p():
    """At confidence 0.5 (alpha = 1/4) and two crops, the cumulative weight of an atom is often
    exactly p * total, where 'reaches' (>=) and 'exceeds' (>) differ. Expected by listing every
    ordered resample (4 per prep) with exact Fractions. (Catches S28, U03, U07; at 95 % the tie
    needs n^n divisible by 40, e.g. 10 crops, or 5 vs 4 crops for a difference.)"""
    # Median of [1, 2]: resamples (1,1) (1,2) (2,1) (2,2): medians 1, 1.5, 1.5, 2.
    # Inverse CDF at 1/4 -> 1 (share 1/4 reaches 1/4); at 3/4 -> 1.5 (share 3/4).
    assert S.median_interval([1.0, 2.0], confidence=0.5) == (1.5, 1.0, 1.5, "exact bootstrap")
    # y = [0, 0] always has median 0, so the difference has the law of median(x).
    assert S.median_difference_interval([1.0, 2.0], [0.0, 0.0], confidence=0.5)[:3] == (1.5, 1.0, 1.5)
    # Cliff's delta of x = [1, 3] vs y = [2, 2.5]: both y lie between the x, so a resample's
    # delta is (#3s - #1s) / 2 whatever y draws: -1 (1/4), 0 (1/2), +1 (1/4); inverse CDF at
    # 1/4 -> -1 and at 3/4 -> 0. Checked below by listing all 16 ordered resample pairs.
    x, y = [1.0, 3.0], [2.0, 2.5]
    deltas = []
    for i in itertools.product(range(2), repeat=2):
        for j in itertools.product(range(2), repeat=2):
            s = sum((x[a] > y[b]) - (x[a] < y[b]) for a in i for b in j)
            deltas.append(Fraction(s, 4))
    want = (float(_inverse_cdf(deltas, Fraction(1, 4))), float(_inverse_cdf(deltas, Fraction(3, 4))))
    assert want == (-1.0, 0.0)
    lo, hi, _ = stats.cliffs_delta_interval(x, y, confidence=0.5)
    assert (lo, hi) == want


# ------------------------------------------------------------------ stats.py: concordance

def test_channel_concordance_is_a_rank_correlation_not_a_linear_one():
    """Spearman's rho depends on ranks only: |H| = 1,2,3,4,100 (x1e-3) has ranks 1..5, |d| =
    2,1,4,5,3 has ranks 2,1,4,5,3, sum d^2 = 1+1+1+1+4 = 8, rho = 1 - 6*8/(5*24) = 0.6.
    (Catches S35, Pearson's r, which the existing test's evenly spaced |H| cannot tell apart.)"""
    frame = pd.DataFrame({H: [0.001, 0.002, 0.003, 0.004, 0.1], D: [2.0, 1.0, 4.0, 5.0, 3.0]})
    rho, n = stats.channel_concordance(frame)
    assert n == 5 and rho == pytest.approx(0.6, abs=1e-12)


# ------------------------------------------------------------------ suite_stats.py

def test_direction_at_exactly_the_negligible_bound_is_not_approx():
    """Module docstring: 'approx when |delta| is BELOW 0.147'. delta = 147/1000 (e.g. 25 vs 40
    crops) is not below. (Catches U09; equivalent for groups whose n_chem n_hpf is not a
    multiple of 1000.)"""
    assert S._direction(147 / 1000) == "Chem>HPF"
    assert S._direction(-147 / 1000) == "HPF>Chem"
    assert S._direction(146 / 1000) == "approx"


def test_consilience_ratios_of_both_preparations():
    """Same input as tests/test_suite_stats.py's first consilience test; HPF: Metric 5 medians
    of 70, 90 -> 80, Metric 8 of 60, 50 -> 55, ratio 80/55. (Catches U13.)"""
    per_crop = pd.DataFrame({"crop": list("abcd"), "tissue": ["T"] * 4, "region_group": ["R"] * 4,
                             "prep": [CHEM, CHEM, HPF, HPF], "gap_p50_nm": [20.0, 30.0, 60.0, 50.0]})
    voronoi = pd.DataFrame({"crop": list("abcd"), "percentiles_nm_p50": [30.0, 40.0, 70.0, 90.0]})
    row = S.consilience(voronoi, per_crop).iloc[0]
    assert row["m5_over_m8_chem"] == pytest.approx(35 / 25)
    assert row["m5_over_m8_hpf"] == pytest.approx(80 / 55)


def test_suite_rows_list_tissues_then_region_groups_by_tissue():
    """suite_stats docstring: 'rows in STATS_METRICS order, tissues first by name, then region
    groups by tissue and then by name', the order of Metric 8's tables (it used to sort the
    region groups by name alone, mixing the tissues). (Catches U16.)"""
    inputs = {f"native_{m}": pd.read_csv(RESULTS / f"native_{m}.csv", keep_default_na=False,
                                         na_values=[""]).fillna({"region_group": ""})
              for m in ("volume_fraction", "ecs_width", "voronoi_gap", "sa_v", "topology")}
    out = S.suite_stats(inputs, scope="native")
    columns = [c for _, c, _ in S.STATS_METRICS]
    assert list(dict.fromkeys(out["column"])) == [c for c in columns if c in set(out["column"])]
    tissue_of = {r: t for table in inputs.values()
                 for r, t in zip(table["region_group"], table["tissue"]) if r}
    for _, block in out.groupby("column", sort=False):
        keys = [(False, v, "") if kind == "tissue" else (True, tissue_of[v], v)
                for kind, v in zip(block["group_type"], block["group_value"])]
        assert keys == sorted(keys)
        assert block["group_type"].iloc[0] == "tissue"
    # The study's region groups are not in alphabetical order once ordered by tissue, so the
    # order above is not the names' order by accident.
    regions = list(dict.fromkeys(out.loc[out["group_type"] == "region_group", "group_value"]))
    assert regions != sorted(regions)


# ------------------------------------------------------------------ render/quantities.py

def _csv(name):
    with open(RESULTS / name, newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def _word(label):
    # CamelCase per the quantities module docstring (the study's labels hold no digits).
    return "".join(w[:1].upper() + w[1:] for w in re.split(r"[^A-Za-z0-9]+", label) if w)


PREP = {CHEM: "Chemical", HPF: "HPF"}
METRIC = {H: "AbsH", D: "AbsD", G: "Gap", "frac_convex": "Convex",
          "frac_protrusion": "Protrusion", "gap_bounded_frac": "BdClip"}
STAT = {"_median": "Median", "_iqr_lo": "IqrLo", "_iqr_hi": "IqrHi"}


@pytest.fixture(scope="module")
def study_quantities(tmp_path_factory):
    from paper_support import study_store
    from sitegen.analysis.params import Params
    from sitegen.render.quantities import collect_quantities

    store = study_store(tmp_path_factory.mktemp("proposed") / "results")
    return {q.macro: q for q in collect_quantities(store, Params())}


def test_count_macros_quoted_by_the_methods_text(study_quantities):
    """\\NCropsHPF, \\NUngroupedCrops and \\NSensitivityChanged, counted from the reference
    files with the csv module. (Catches Q03, Q04, Q09.)"""
    rows = _csv("membrane_topology_per_crop.csv")
    assert study_quantities["NCropsHPF"].value == sum(r["prep"] == HPF for r in rows) == 25
    assert study_quantities["NCropsChemical"].value == sum(r["prep"] == CHEM for r in rows) == 30
    assert study_quantities["NUngroupedCrops"].value == sum(r["region_group"] == "" for r in rows) == 12
    changed = sum(r["n_chem"] != r["n_chem_no_outliers"] or r["n_hpf"] != r["n_hpf_no_outliers"]
                  for r in _csv("membrane_topology_chem_vs_hpf.csv"))
    assert study_quantities["NSensitivityChanged"].value == changed == 1


@pytest.mark.parametrize("key, suffix", [("by_tissue", ""), ("by_tissue_no_outliers", "NoOutliers")])
def test_summary_macros_hold_the_statistic_their_name_says(study_quantities, key, suffix):
    """<Tissue><Prep><Metric><Stat>: each macro's value is the published (current revision)
    aggregates.json cell it names. (Catches Q01, IqrLo/IqrHi swapped.)"""
    for row in json.loads((RESULTS / "membrane_topology_aggregates.json").read_text())[key]:
        stem = _word(row["tissue"]) + PREP[row["prep"]]
        assert study_quantities[f"{stem}N{suffix}"].value == row["n_crops"]
        for col, word in METRIC.items():
            for stat, sword in STAT.items():
                q = study_quantities[f"{stem}{word}{sword}{suffix}"]
                assert q.value == pytest.approx(row[col + stat], rel=1e-12), q.macro


def test_ratio_macros_with_and_without_the_candidates(study_quantities):
    """<Tissue><Region><Metric>Ratio and ...RatioNoOutliers against the published
    membrane_topology_chem_vs_hpf.csv; Hepatocyte lateral's two differ (its n changes), so a
    swap of the two names shows. (Catches Q02.)"""
    words = {"H": "AbsH", "d": "AbsD", "g": "Gap"}
    differ = 0
    for row in _csv("membrane_topology_chem_vs_hpf.csv"):
        stem = _word(row["tissue"]) + _word(row["region_group"])
        for metric, word in words.items():
            for suffix, name in (("", "Ratio"), ("_no_outliers", "RatioNoOutliers")):
                want = float(row[f"{metric}_ratio_chem_over_hpf{suffix}"])
                got = study_quantities[f"{stem}{word}{name}"].value
                assert (got is None and math.isnan(want)) or got == pytest.approx(want, rel=1e-12)
            differ += row[f"{metric}_ratio_chem_over_hpf"] != row[f"{metric}_ratio_chem_over_hpf_no_outliers"]
    assert differ >= 1


def test_parameter_macros_the_methods_text_quotes(study_quantities):
    """\\ConfidencePercent: the 95 % of the ci95 / score95 columns; \\OutlierMinN: SPEC's groups
    of at least three; \\CapTrimNm: cap_trim_vox voxels of working_voxel_nm nm each (nm);
    \\GuideWholeCellAbsH: |H| of a sphere is 1/R, R = \\GuideWholeCellRadiusUm um.
    (Catches Q06, Q07, Q13.)"""
    from sitegen.analysis.params import Params

    q = study_quantities
    assert q["ConfidencePercent"].value == 0.95 and q["ConfidencePercent"].text == "95"
    assert q["OutlierMinN"].value == 3
    p = Params()
    assert q["CapTrimNm"].value == pytest.approx(p.cap_trim_vox * p.working_voxel_nm)
    assert q["GuideWholeCellAbsH"].value == pytest.approx(1 / (q["GuideWholeCellRadiusUm"].value * 1000))


def test_concordance_macros_count_the_crops_with_both_values_and_keep_the_sign():
    """\\AbsHAbsDSpearmanN counts crops with both medians (4 of 5 here) and \\AbsHAbsDSpearman is
    rho itself: |d| falls as |H| rises, so rho = -1 (ranks reversed). (Catches Q05 and Q12,
    which the study's 55 complete crops and rho = +0.98 cannot.)"""
    from sitegen.render.quantities import _count_quantities

    per_crop = _rows([(f"c{i}", "Liver", "", CHEM, {H: h, D: d}) for i, (h, d) in
                      enumerate(zip([1e-3, 2e-3, 3e-3, 4e-3, 5e-3], [5.0, 4.0, 3.0, 2.0, float("nan")]))])
    tables = stats.build_tables(per_crop).as_mapping()
    got = {q.macro: q for q in _count_quantities(per_crop, tables, {})}
    assert got["AbsHAbsDSpearmanN"].value == 4
    assert got["AbsHAbsDSpearman"].value == pytest.approx(-1.0)
