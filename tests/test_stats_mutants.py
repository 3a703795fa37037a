"""Gaps a mutation review of sitegen.stats and sitegen.suite_stats found: behaviour the
docstrings promise that no test pinned. Each test names the change it catches (S.. a change to
stats.py, U.. one to suite_stats.py, numbered as in that review) and says what the change was.

Expected values come from hand computations shown in the docstrings, analytic probabilities, or
scipy / numpy / zlib directly on the same data, never from the code under test.
"""

from __future__ import annotations

import itertools
import math
import re
import zlib
from fractions import Fraction

import numpy as np
import pandas as pd
import pytest
import scipy.stats

from sitegen import stats
from sitegen import suite_stats as S
from sitegen.schema import SUMMARY_COLUMNS
from test_stats_edges import _rows  # a table of crops: (crop, tissue, region, prep, values)

H, D, G = "abs_curvature_p50_nm-1", "abs_deviation_p50_nm", "gap_p50_nm"
CHEM, HPF = stats.PREP_CHEMICAL, stats.PREP_HPF


# ------------------------------------------------------------------ stats.py: quantiles, n

def test_quantiles_ignore_infinite_values_too():
    """quantile_type6 docstring: 'NaN and infinite entries are ignored'. [1, 2, 3, inf]: type 6
    on 1, 2, 3 gives median x_2 = 2 (h = 2), Q1 x_1 = 1 (h = 1), Q3 x_3 = 3 (h = 3). Keeping
    the inf (n = 4, h = 2.5) would give a median of 2.5 and a Q3 of inf. (Kills S04:
    ~isnan in place of isfinite.)"""
    x = [1.0, 2.0, 3.0, math.inf]
    assert stats.quantile_type6(x, 0.5) == 2.0
    assert stats.summarize(x) == (2.0, 1.0, 3.0)
    assert np.percentile([1.0, 2.0, 3.0], [50, 25, 75], method="weibull").tolist() == [2.0, 1.0, 3.0]


def test_n_crops_counts_rows_whatever_column_is_missing():
    """Module docstring: "A group's n_crops counts its rows". The existing test leaves a gap
    missing; here |H| is missing for one of three crops: n_crops is still 3, and the |H| median
    is type 6 of the two finite values 0.001, 0.003 (h = 1.5: 0.002). (Kills S46: n_crops from
    the finite count of |H|.)"""
    table = _rows([(f"c{i}", "Liver", "A", prep, {H: v})
                   for i, (prep, v) in enumerate([(CHEM, 0.001), (CHEM, 0.003), (CHEM, math.nan),
                                                  (HPF, 0.002)])])
    row = stats.overall(table).set_index("prep").loc[CHEM]
    assert row["n_crops"] == 3
    want = np.percentile([0.001, 0.003], 50, method="weibull")
    assert row[f"{H}_median"] == pytest.approx(want, rel=1e-15)
    matched = stats.region_matched(table).set_index("prep")
    assert matched.loc[CHEM, "n_crops"] == 3 and matched.loc[HPF, "n_crops"] == 1


# ------------------------------------------------------------------ stats.py: row order

def test_region_matched_rows_are_sorted_by_tissue_region_and_prep():
    """region_matched docstring: 'sorted by (tissue, region_group, prep)' ('Chemical' before
    'Rapid HPF'). (Kills S49: preps walked HPF first.)"""
    spec = [(f"{r}{p[0]}{i}", t, r, p, {}) for t, r in (("Liver", "B"), ("Heart", "A"))
            for p in (HPF, CHEM) for i in range(2)]
    out = stats.region_matched(_rows(spec))
    keys = list(zip(out["tissue"], out["region_group"], out["prep"]))
    assert keys == sorted(keys) == [("Heart", "A", CHEM), ("Heart", "A", HPF),
                                    ("Liver", "B", CHEM), ("Liver", "B", HPF)]


def test_effect_size_metrics_come_in_the_order_h_d_g():
    """effect_sizes docstring: 'metrics in the order H, d, g'. (Kills S50.)"""
    spec = [(f"c{i}", "Liver", "A", p, {}) for i, p in enumerate([CHEM, CHEM, HPF, HPF])]
    out = stats.effect_sizes(_rows(spec))
    assert out["metric"].tolist() == ["H", "d", "g"]
    assert out["column"].tolist() == [H, D, G]


# ------------------------------------------------------------------ stats.py: outlier screen count

def test_screened_groups_counts_grouped_groups_of_at_least_three():
    """screened_groups docstring: groups 'with a region group and at least OUTLIER_MIN_N (3)
    crops'. Liver/A/Chemical 3 crops (counted: exactly 3), Liver/A/HPF 2 (not), Liver/B/Chemical
    4 (counted), Liver/''/Chemical 5 (no region group: not) -> 2. (Kills S14: '>' for '>=',
    which gives 1; S15: ungrouped crops screened, which gives 3.)"""
    spec = [(f"a{i}", "Liver", "A", CHEM, {}) for i in range(3)]
    spec += [(f"ah{i}", "Liver", "A", HPF, {}) for i in range(2)]
    spec += [(f"b{i}", "Liver", "B", CHEM, {}) for i in range(4)]
    spec += [(f"u{i}", "Liver", "", CHEM, {}) for i in range(5)]
    assert stats.screened_groups(_rows(spec)) == 2


# ------------------------------------------------------------------ stats.py: empty samples

def test_an_empty_sample_gives_nan_delta_and_nan_p():
    """cliffs_delta: 'NaN when either sample has no finite value'; mann_whitney_p: NaN and
    'none (empty group)'. (Kills S23, which divides 0 by 0, and S32, which returns p = 1 from
    the single labelling of zero items.)"""
    assert math.isnan(stats.cliffs_delta([], [1.0, 2.0]))
    assert math.isnan(stats.cliffs_delta([math.nan], [1.0, 2.0]))
    for x, y in (([], [1.0, 2.0]), ([1.0, 2.0], [math.nan])):
        p, method = stats.mann_whitney_p(x, y)
        assert math.isnan(p) and method == "none (empty group)"


def test_effect_sizes_of_a_metric_missing_in_one_prep_are_nan_not_a_crash():
    """A matched group whose HPF crops all lack a gap (g NaN): the g row has n_hpf 0 and NaN
    delta, intervals and p; H and d are computed as usual. (Kills S23 end to end: the table
    raised ZeroDivisionError.)"""
    spec = [(f"c{i}", "Liver", "A", CHEM, {G: 10.0 + i}) for i in range(3)]
    spec += [(f"h{i}", "Liver", "A", HPF, {G: math.nan}) for i in range(3)]
    out = stats.effect_sizes(_rows(spec)).set_index("metric")
    g = out.loc["g"]
    assert (g["n_chem"], g["n_hpf"]) == (3, 0)
    for col in ("cliffs_delta", "ci95_lo", "ci95_hi", "score95_lo", "score95_hi", "mann_whitney_p"):
        assert math.isnan(g[col]), col
    assert out.loc["H", "cliffs_delta"] == 0.0        # all H equal (1.0): every pair tied


# ------------------------------------------------------------------ stats.py: effect-size p-value

def test_effect_sizes_p_value_is_the_groups_exact_mann_whitney_p():
    """The mann_whitney_p column of effect_sizes was never compared with anything. Group A:
    three Chemical crops above four HPF crops, exact two-sided p = 2 / C(7, 3) = 2/35. Group B:
    interleaved values without ties, p = scipy's exact Mann-Whitney p on the same values.
    (Kills S36: the p-value of Chemical against itself, which is 1.)"""
    a_chem, a_hpf = [5.0, 6.0, 7.0], [1.0, 2.0, 3.0, 4.0]
    b_chem, b_hpf = [1.0, 4.0, 6.0], [2.0, 3.0, 5.0, 7.0]
    spec = []
    for region, chem, hpf in (("A", a_chem, a_hpf), ("B", b_chem, b_hpf)):
        spec += [(f"{region}c{i}", "Liver", region, CHEM, {H: v * 1e-3, D: v, G: v})
                 for i, v in enumerate(chem)]
        spec += [(f"{region}h{i}", "Liver", region, HPF, {H: v * 1e-3, D: v, G: v})
                 for i, v in enumerate(hpf)]
    out = stats.effect_sizes(_rows(spec))
    want_b = scipy.stats.mannwhitneyu(b_chem, b_hpf, method="exact").pvalue
    assert 0.1 < want_b < 1.0
    for _, row in out.iterrows():
        want = 2 / math.comb(7, 3) if row["region_group"] == "A" else want_b
        assert row["mann_whitney_p"] == pytest.approx(want, rel=1e-12), row["region_group"]
        assert row["p_method"] == "exact"


# ------------------------------------------------------------------ stats.py: Monte Carlo seed

def test_monte_carlo_seed_is_fixed_from_the_label():
    """_seed / cliffs_delta_interval docstring: the fallback's seed is 'fixed from label', each
    interval's seed depending only on its own label (BOOTSTRAP_SEED + CRC-32 of the label, as
    the method string says). (Kills S27: one seed for every label.)"""
    rng = np.random.default_rng(11)
    x, y = rng.normal(size=7), rng.normal(size=7)   # 1716^2 pairs: Monte Carlo
    methods = {}
    for label in ("Liver|A|H", "Liver|A|d"):
        _, _, methods[label] = stats.cliffs_delta_interval(x, y, label=label)
        assert methods[label] == (f"bootstrap B={stats.BOOTSTRAP_B} "
                                  f"seed={stats.BOOTSTRAP_SEED + zlib.crc32(label.encode())}")
    assert len(set(methods.values())) == 2


def test_effect_sizes_seed_each_group_and_metric_apart():
    """Seven crops per prep force the Monte Carlo path; each (tissue, region group, metric)
    interval gets its own seed, so no two rows share one. (Kills S65: every row seeded from the
    same empty label.)"""
    rng = np.random.default_rng(12)
    spec = []
    for region in ("A", "B"):
        for prep in (CHEM, HPF):
            spec += [(f"{region}{prep[0]}{i}", "Liver", region, prep,
                      {H: v * 1e-3, D: v, G: 10 * v})
                     for i, v in enumerate(rng.uniform(1, 2, 7))]
    out = stats.effect_sizes(_rows(spec))
    assert out["ci_method"].str.startswith("bootstrap B=").all()
    labels = [f"Liver|{r}|{m}" for r, m in zip(out["region_group"], out["metric"])]
    want = [f"bootstrap B={stats.BOOTSTRAP_B} seed={stats.BOOTSTRAP_SEED + zlib.crc32(s.encode())}"
            for s in labels]
    assert out["ci_method"].tolist() == want and len(set(want)) == 6


# ------------------------------------------------------------------ stats.py: gap floor

def test_gap_at_floor_counts_exactly_one_voxel_and_finite_medians_only():
    """gap_at_floor docstring: crops 'whose median gap is exactly one working voxel'. With a
    16 nm voxel: 0, 8 (below one voxel) and 16.001 are not at the floor, 16 is; an infinite
    median is no median gap. (Kills S41: '<= voxel'; S40: inf counted as a gap.)"""
    frame = pd.DataFrame({"tissue": ["Liver"] * 5, "prep": [CHEM] * 5,
                          "gap_p50_nm": [0.0, 8.0, 16.0, 16.001, math.inf]})
    out = stats.gap_at_floor(frame, 16.0)
    assert out.to_dict("records") == [
        {"tissue": "Liver", "prep": CHEM, "n_with_gap": 4, "at_floor": 1}]


# ------------------------------------------------------------------ stats.py: subset search cap

def test_published_subsets_give_up_beyond_max_subsets():
    """published_subsets docstring: 'Empty ... when there are more than MAX_SUBSETS to try'.
    17 crops, a published row of 8: C(17, 8) = 24,310 > 20,000, so nothing is tried, although
    crops c0..c7 reproduce the row (summarised here by numpy's 'weibull', the type-6
    quantile). (Kills S43: the cap dropped, which finds the subset.)"""
    assert math.comb(17, 8) == 24_310 > stats.MAX_SUBSETS
    rng = np.random.default_rng(17)
    per_crop = pd.DataFrame({"crop": [f"c{i:02d}" for i in range(17)], "tissue": "T", "prep": "P",
                             **{c: rng.uniform(1, 2, 17) for c in SUMMARY_COLUMNS}})
    pick = per_crop.iloc[:8]
    row = {"tissue": "T", "prep": "P", "n_crops": 8}
    for c in SUMMARY_COLUMNS:
        q1, med, q3 = np.quantile(pick[c].to_numpy(), [0.25, 0.5, 0.75], method="weibull")
        row.update({f"{c}_median": med, f"{c}_iqr_lo": q1, f"{c}_iqr_hi": q3})
    assert stats.published_subsets(per_crop, ("tissue", "prep"), ("T", "P"), row) == []


# ------------------------------------------------------------------ suite_stats.py

def test_median_intervals_of_one_crop_are_nan():
    """median_interval: 'NaN interval with fewer than 2 values'; the difference likewise
    ('none (n < 2)'), while the point values are still given. (Kills U07 and U08, which
    report the degenerate interval [x, x].)"""
    assert S.median_interval([3.0])[0] == 3.0
    med, lo, hi, method = S.median_interval([3.0])
    assert math.isnan(lo) and math.isnan(hi) and method == "none (n < 2)"
    for x, y in (([3.0], [1.0, 2.0]), ([1.0, 2.0], [3.0])):
        diff, lo, hi, method = S.median_difference_interval(x, y)
        assert diff == pytest.approx(np.median(x) - np.median(y))
        assert math.isnan(lo) and math.isnan(hi) and method == "none (n < 2)"


def _median_law_by_listing(x):
    """Exact bootstrap law of the median of x, by listing all n^n ordered resamples."""
    law: dict[float, int] = {}
    for idx in itertools.product(range(len(x)), repeat=len(x)):
        v = float(np.median(np.asarray(x)[list(idx)]))
        law[v] = law.get(v, 0) + 1
    return law


def test_difference_interval_at_a_level_needing_a_fine_fraction():
    """At 99.5 % alpha is 1/400. For 5 distinct values a resample's median is the smallest
    value when 3 or more of the 5 draws hit it: (10*4^2 + 5*4 + 1) / 5^5 = 181/3125 (checked
    by listing). So the smallest difference x_1 - y_5 has probability (181/3125)^2 = 0.00335:
    above 1/400, it is the 99.5 % interval's lower end; below 1/200, it is not the 99 % one.
    (Kills U27: the level rounded to a denominator of 100, 0.995 -> 99/100.)"""
    x = np.array([10.0, 11.0, 13.0, 16.0, 20.0])
    y = np.array([0.0, 1.5, 2.5, 4.0, 7.0])
    law = _median_law_by_listing(x)
    assert Fraction(law[10.0], 5 ** 5) == Fraction(181, 3125)
    p_min = Fraction(181, 3125) ** 2
    assert Fraction(1, 400) <= p_min < Fraction(1, 200)
    _, lo, hi, _ = S.median_difference_interval(x, y, confidence=0.995)
    assert (lo, hi) == (x[0] - y[-1], x[-1] - y[0])
    _, lo99, hi99, _ = S.median_difference_interval(x, y, confidence=0.99)
    assert lo99 > x[0] - y[-1] and hi99 < x[-1] - y[0]


def test_suite_skips_a_column_its_table_lacks():
    """suite_stats docstring: 'every metric ... whose per-crop table is in the store'; a table
    without one of its columns (an older store) gives rows for the columns it has. (Kills U30,
    which raised KeyError.)"""
    table = pd.DataFrame({"crop": list("abcd"), "tissue": ["T"] * 4, "region_group": ["R"] * 4,
                          "prep": [CHEM, CHEM, HPF, HPF], "ecs_fraction": [0.1, 0.2, 0.3, 0.4]})
    out = S.suite_stats({"native_volume_fraction": table}, scope="native")
    assert set(out["column"]) == {"ecs_fraction"} and len(out) == 2


def _consilience_inputs(rows):
    """rows: (crop, tissue, region, prep, metric 8, metric 5)."""
    per_crop = pd.DataFrame({"crop": [r[0] for r in rows], "tissue": [r[1] for r in rows],
                             "region_group": [r[2] for r in rows], "prep": [r[3] for r in rows],
                             "gap_p50_nm": [r[4] for r in rows]})
    voronoi = pd.DataFrame({"crop": [r[0] for r in rows], "percentiles_nm_p50": [r[5] for r in rows]})
    return voronoi, per_crop


def test_consilience_rows_only_for_region_groups_holding_both_preps():
    """consilience docstring: 'per region group holding both preps'. Crops without a region
    group (both preps present) and a group of Chemical crops only give no row; group R does.
    (Kills U12: the empty region group kept; U13: a one-prep group kept.)"""
    rows = [("a", "T", "R", CHEM, 20.0, 30.0), ("b", "T", "R", HPF, 40.0, 50.0),
            ("c", "T", "", CHEM, 20.0, 30.0), ("d", "T", "", CHEM, 21.0, 31.0),
            ("e", "T", "", HPF, 40.0, 50.0), ("f", "T", "", HPF, 41.0, 51.0),
            ("g", "T", "Q", CHEM, 20.0, 30.0), ("h", "T", "Q", CHEM, 25.0, 35.0)]
    out = S.consilience(*_consilience_inputs(rows))
    assert out["region_group"].tolist() == ["R"]


def test_consilience_takes_medians_not_means():
    """'the median over the crops of each prep': Chemical Metric 8 of 10, 20, 90 -> 20 (mean 40),
    Metric 5 of 30, 40, 200 -> 40 (mean 90); HPF 50, 60 -> 55 and 70, 80 -> 75; ratios 40/20,
    75/55. (Kills U22; the existing cases are symmetric, where mean = median.)"""
    rows = [("a", "T", "R", CHEM, 10.0, 30.0), ("b", "T", "R", CHEM, 20.0, 40.0),
            ("c", "T", "R", CHEM, 90.0, 200.0), ("d", "T", "R", HPF, 50.0, 70.0),
            ("e", "T", "R", HPF, 60.0, 80.0)]
    row = S.consilience(*_consilience_inputs(rows)).iloc[0]
    assert (row["m8_chem_nm"], row["m5_chem_nm"]) == (20.0, 40.0)
    assert (row["m8_hpf_nm"], row["m5_hpf_nm"]) == (55.0, 75.0)
    assert row["m5_over_m8_chem"] == pytest.approx(2.0)
    assert row["m5_over_m8_hpf"] == pytest.approx(75 / 55)


def test_a_region_name_of_two_tissues_is_two_groups_in_the_suite_statistics():
    """Metric 8's tables key a region group by (tissue, region_group); the suite's statistics
    must too, or two tissues' crops that share a region name are pooled into one row. Kidney and
    Liver each have a region 'lateral' with 2 + 2 crops: two rows, named with their tissue, each
    holding its own crops (Cliff's delta by hand: Kidney's Chemical crops all above its HPF
    ones, +1; Liver's all below, -1). A name of one tissue keeps its bare name."""
    rows = []
    for tissue, chem, hpf in (("Kidney", (0.7, 0.8), (0.1, 0.2)), ("Liver", (0.3, 0.4), (0.5, 0.6))):
        rows += [(tissue, "lateral", CHEM, v) for v in chem] + [(tissue, "lateral", HPF, v) for v in hpf]
    rows += [("Liver", "hilum", CHEM, v) for v in (0.1, 0.2)] + [("Liver", "hilum", HPF, v) for v in (0.3, 0.4)]
    table = pd.DataFrame({"crop": [f"c{i}" for i in range(len(rows))],
                          "tissue": [r[0] for r in rows], "region_group": [r[1] for r in rows],
                          "prep": [r[2] for r in rows], "ecs_fraction": [r[3] for r in rows]})
    out = S.suite_stats({"native_volume_fraction": table}, scope="native")
    region = out[(out["group_type"] == "region_group") & (out["column"] == "ecs_fraction")]
    got = {v: (n_c, n_h, d) for v, n_c, n_h, d in
           zip(region["group_value"], region["n_chem"], region["n_hpf"], region["cliff_delta"])}
    assert got == {"hilum": (2, 2, -1.0), "lateral (Kidney)": (2, 2, 1.0),
                   "lateral (Liver)": (2, 2, -1.0)}


# ------------------------------------------------------------------ stats.py: Monte Carlo draws

def _seven_and_seven():
    rng = np.random.default_rng(21)
    return rng.normal(size=7), rng.normal(0.6, 1.0, size=7)   # 1716^2 resample pairs


def test_monte_carlo_interval_lies_within_one_step_of_the_exact_one(monkeypatch):
    """The Monte Carlo fallback estimates the same bootstrap quantiles the enumeration computes.
    With B = 20000 draws the 2.5 % quantile's probability errs by sqrt(0.025 * 0.975 / B), about
    0.001, less than the bootstrap mass of one value of delta near either end (0.006-0.01 here),
    so each end is the exact one or a neighbour. With 7 against 7 tie-free values, 49 delta is a
    sum of 49 signs, always odd, so neighbours are 2/49 apart. The exact interval is computed here
    by raising the enumeration's cap."""
    x, y = _seven_and_seven()
    lo, hi, method = stats.cliffs_delta_interval(x, y, label="Liver|A|H")
    assert method.startswith("bootstrap B=")
    monkeypatch.setattr(stats, "EXACT_BOOTSTRAP_MAX_PAIRS", 1716 ** 2)
    exact_lo, exact_hi, exact_method = stats.cliffs_delta_interval(x, y, label="Liver|A|H")
    assert exact_method == "exact bootstrap"
    assert abs(lo - exact_lo) <= 2 / 49 + 1e-12 and abs(hi - exact_hi) <= 2 / 49 + 1e-12


def test_monte_carlo_interval_is_redrawn_from_its_method_string():
    """The method string names the draws ('bootstrap B=<B> seed=<seed>'), so a reader redraws
    the interval with numpy alone: B multinomial resamples of each prep from
    default_rng(seed), Chemical first, and the inverted-CDF quantiles of delta. A change to the
    number of draws, or to the stream, breaks the string's promise."""
    x, y = _seven_and_seven()
    lo, hi, method = stats.cliffs_delta_interval(x, y, label="Liver|A|H")
    b, seed = (int(v) for v in re.fullmatch(r"bootstrap B=(\d+) seed=(\d+)", method).groups())
    rng = np.random.default_rng(seed)
    cx = rng.multinomial(7, [1 / 7] * 7, size=b)
    cy = rng.multinomial(7, [1 / 7] * 7, size=b)
    a, c = np.sort(x), np.sort(y)
    deltas = [np.sign(np.repeat(a, i)[:, None] - np.repeat(c, j)[None, :]).mean()
              for i, j in zip(cx[:2000], cy[:2000])]
    # The first 2000 redrawn resamples, with delta computed pair by pair, give the spread the
    # whole set's quantiles come from; the full set's quantiles are computed in integers.
    full = np.einsum("bi,ij,bj->b", cx, np.sign(a[:, None] - c[None, :]), cy) / 49
    assert np.allclose(full[:2000], deltas, atol=1e-12)
    want = np.quantile(full, [0.025, 0.975], method="inverted_cdf")
    assert (lo, hi) == (float(want[0]), float(want[1]))
