"""The wider suite's statistics, against the study's published ``stats_native.csv``.

The study's per-crop suite tables (``reference/ecs-analysis/results/native_*.csv``) are the input;
its statistics table is the expected output. Medians, U, Cliff's delta and the direction are
deterministic and must agree to float rounding. The study's intervals are Monte Carlo bootstrap
estimates of quantiles that we compute exactly, and its p-values are scipy's default (a normal
approximation with ties), so those are compared as argued in each test.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import scipy.stats

from sitegen import suite_stats as S
from sitegen.stats import PREP_CHEMICAL, PREP_HPF

RESULTS = Path(__file__).resolve().parents[1] / "reference" / "ecs-analysis" / "results"
METRIC_TABLES = ("volume_fraction", "ecs_width", "voronoi_gap", "sa_v", "topology")
KEYS = ["metric", "column", "group_type", "group_value"]


def _read(name: str) -> pd.DataFrame:
    return pd.read_csv(RESULTS / name, keep_default_na=False, na_values=[""]).fillna(
        {"region_group": "", "group_value": ""})


@pytest.fixture(scope="module")
def published_inputs() -> dict[str, pd.DataFrame]:
    return {f"native_{m}": _read(f"native_{m}.csv") for m in METRIC_TABLES}


@pytest.fixture(scope="module")
def merged(published_inputs) -> pd.DataFrame:
    ours = S.suite_stats(published_inputs, scope="native")
    theirs = _read("stats_native.csv")
    both = ours.merge(theirs, on=KEYS, suffixes=("", "_pub"), how="outer", indicator=True)
    return both


def test_every_published_row_is_recomputed(merged):
    # 22 columns x (4 tissues + 5 region groups with >= 2 crops of each prep) = 198 rows.
    assert (merged["_merge"] == "both").all()
    assert len(merged) == 198


@pytest.mark.parametrize("column", ["n_chem", "n_hpf", "chem_median", "hpf_median", "diff_median",
                                    "mw_u", "cliff_delta"])
def test_deterministic_columns_equal_the_published_ones(merged, column):
    ours, theirs = merged[column].astype(float), merged[f"{column}_pub"].astype(float)
    assert np.allclose(ours, theirs, rtol=1e-9, atol=1e-15)


def test_directions_equal_the_published_ones(merged):
    assert (merged["direction"] == merged["direction_pub"]).all()


def test_published_p_values_are_scipys_default_and_ours_are_exact(merged, published_inputs):
    # The study's p is scipy's default mannwhitneyu (exact without ties below 8 crops, else a
    # normal approximation); ours is the exact permutation p. They must coincide where scipy is
    # exact, and scipy's default must reproduce every published p (so the difference is only
    # the method).
    same_method = 0
    for _, r in merged.iterrows():
        table = published_inputs[f"native_{r['metric']}"]
        hit = table[r["group_type"]].astype(str) == r["group_value"]
        x = table.loc[hit & (table["prep"] == PREP_CHEMICAL), r["column"]].dropna().to_numpy(float)
        y = table.loc[hit & (table["prep"] == PREP_HPF), r["column"]].dropna().to_numpy(float)
        default = scipy.stats.mannwhitneyu(x, y, alternative="two-sided").pvalue
        assert default == pytest.approx(r["mw_p_pub"], rel=1e-9)
        pooled = np.concatenate([x, y])
        if len(np.unique(pooled)) == pooled.size and max(x.size, y.size) < 8:
            same_method += 1
            assert r["mw_p"] == pytest.approx(r["mw_p_pub"], rel=1e-9)
    assert same_method >= 50     # the comparison above is not vacuous


def test_published_intervals_are_monte_carlo_estimates_of_ours(merged, published_inputs):
    # A Monte Carlo percentile lands on a support point of the bootstrap law next to the exact
    # quantile. So every published end must be a value the exact law can take, and nearly all
    # must be the exact quantile itself (measured: 198/198 Chemical, 197 and 196/198 HPF).
    exact = total = 0
    for _, r in merged.iterrows():
        table = published_inputs[f"native_{r['metric']}"]
        hit = table[r["group_type"]].astype(str) == r["group_value"]
        for prep, name in ((PREP_CHEMICAL, "chem"), (PREP_HPF, "hpf")):
            x = np.sort(table.loc[hit & (table["prep"] == prep), r["column"]].dropna().to_numpy(float))
            support, _ = S._median_distribution(x)
            for end in ("ci_lo", "ci_hi"):
                theirs = r[f"{name}_{end}_pub"]
                assert np.isclose(support, theirs, rtol=1e-9).any(), (r["label"], name, end)
                total += 1
                exact += bool(np.isclose(r[f"{name}_{end}"], theirs, rtol=1e-9))
    assert exact / total >= 0.99


def test_published_difference_intervals_are_monte_carlo_estimates_of_ours(merged, published_inputs):
    # The interval of the difference of medians, Chem - HPF. Its exact law has an atom for each
    # pair of a Chemical and an HPF median value (O(n^4) atoms, against the median's O(n^2)),
    # so a Monte Carlo percentile lands on the exact quantile less often than for the medians
    # above, and 18 of the 396 published ends lie between two atoms (a percentile interpolated
    # between draws). What holds for every end: the exact distribution function at the
    # published value is within 1 percentage point of the nominal 2.5 % (97.5 %); measured, the
    # farthest is 0.54 points off, about what the study's Monte Carlo spread allows. And our
    # ends are the exact quantiles: measured, 152 of 198 low ends and 159 of 198 high ends
    # equal the published ones to 1e-9, so at least 70 % must. Ends swapped, or the interval at
    # another confidence, match almost none (and break lo <= difference <= hi).
    exact = {"diff_ci_lo": 0, "diff_ci_hi": 0}
    for _, r in merged.iterrows():
        table = published_inputs[f"native_{r['metric']}"]
        hit = table[r["group_type"]].astype(str) == r["group_value"]
        sides = [np.sort(table.loc[hit & (table["prep"] == prep), r["column"]].dropna()
                         .to_numpy(float)) for prep in (PREP_CHEMICAL, PREP_HPF)]
        (va, wa), (vb, wb) = (S._median_distribution(x) for x in sides)
        atoms = np.subtract.outer(va, vb).ravel()
        weight = np.outer(np.array(wa, float), np.array(wb, float)).ravel()
        weight /= weight.sum()
        assert r["diff_ci_lo"] <= r["diff_median"] <= r["diff_ci_hi"], r["label"]
        for end, level in (("diff_ci_lo", 0.025), ("diff_ci_hi", 0.975)):
            theirs = r[f"{end}_pub"]
            slack = 1e-12 * max(1.0, abs(theirs))
            below, at_most = weight[atoms < theirs - slack].sum(), weight[atoms <= theirs + slack].sum()
            off = 0.0 if below <= level <= at_most else min(abs(level - below), abs(level - at_most))
            assert off <= 0.01, (r["label"], r["group_value"], end, off)
            exact[end] += bool(np.isclose(r[end], theirs, rtol=1e-9, atol=1e-15))
    assert min(exact.values()) / len(merged) >= 0.70, exact


@pytest.mark.parametrize("n", range(1, 8))
def test_exact_median_law_equals_brute_force_resampling(n):
    law = {(a, b): w for a, b, w in S._median_position_law(n)}
    counts = Counter()
    for draw in itertools.product(range(1, n + 1), repeat=n):
        d = sorted(draw)
        counts[(d[(n - 1) // 2], d[n // 2])] += 1
    assert law == dict(counts)


def test_median_interval_with_ties_equals_brute_force_quantiles():
    x = np.array([1.0, 2.0, 2.0, 5.0, 9.0])
    meds = sorted(float(np.median(x[list(c)])) for c in itertools.product(range(5), repeat=5))
    k = len(meds)
    # Inverse distribution function: the smallest value whose share reaches p.
    lo = meds[math.ceil(0.025 * k) - 1]
    hi = meds[math.ceil(0.975 * k) - 1]
    med, got_lo, got_hi, method = S.median_interval(x)
    assert (med, got_lo, got_hi, method) == (2.0, lo, hi, "exact bootstrap")


@pytest.mark.parametrize("x, y, confidence", [
    ([3.0, 4.0, 8.0], [1.0, 2.5, 2.5, 6.0], 0.95),
    ([0.1, 0.7, 0.7, 2.0, 3.5], [0.2, 0.3, 1.1, 1.1], 0.95),  # ties within and across
    ([0.1, 0.7, 0.7, 2.0, 3.5], [0.2, 0.3, 1.1, 1.1], 0.5),
    ([5.0, 1.0], [2.0, 2.0, 9.0, 4.0, 4.5], 0.9),
])
def test_median_difference_interval_equals_brute_force(x, y, confidence):
    """Every pair of resamples listed: the interval's ends are the inverse distribution
    function of the listed differences at alpha and 1 - alpha, exactly (the same floats)."""
    x, y = np.array(x), np.array(y)
    mx = [float(np.median(x[list(c)])) for c in itertools.product(range(len(x)), repeat=len(x))]
    my = [float(np.median(y[list(c)])) for c in itertools.product(range(len(y)), repeat=len(y))]
    diffs = np.sort(np.subtract.outer(np.array(mx), np.array(my)).ravel())
    k = len(diffs)
    alpha = (1 - confidence) / 2
    diff, lo, hi, _ = S.median_difference_interval(x, y, confidence=confidence)
    assert diff == pytest.approx(np.median(x) - np.median(y))
    assert lo == diffs[math.ceil(round(alpha * k, 6)) - 1]
    assert hi == diffs[math.ceil(round((1 - alpha) * k, 6)) - 1]


def test_groups_need_two_crops_of_each_prep(published_inputs):
    out = S.suite_stats(published_inputs, scope="native")
    groups = set(out.loc[out["group_type"] == "region_group", "group_value"])
    # DCT base (1 Chemical vs 3) and PCT lateral (1 vs 1) hold both preps but too few crops.
    assert "DCT base" not in groups and "PCT lateral" not in groups
    assert groups == {"Bile canaliculus", "Cardiac interstitial", "Glomerular",
                      "Hepatocyte lateral", "Intercalated disc"}


def test_a_group_needs_two_values_of_each_prep_not_just_two_crops():
    table = pd.DataFrame({"crop": list("abcd"), "tissue": ["T"] * 4, "region_group": ["R"] * 4,
                          "prep": [PREP_CHEMICAL, PREP_CHEMICAL, PREP_HPF, PREP_HPF],
                          "ecs_fraction": [0.1, 0.2, 0.3, 0.4],
                          "cell_fraction": [0.9, float("nan"), 0.7, 0.6]})
    out = S.suite_stats({"native_volume_fraction": table}, scope="native")
    assert set(out["column"]) == {"ecs_fraction"}          # cell_fraction: one Chemical value
    assert set(out["group_value"]) == {"T", "R"}


def test_missing_tables_give_no_rows_and_the_columns():
    out = S.suite_stats({}, scope="matched")
    assert out.empty and list(out.columns) == list(S.STATS_COLUMNS)


def test_consilience_sets_the_two_gaps_side_by_side():
    per_crop = pd.DataFrame({
        "crop": ["a", "b", "c", "d", "e"],
        "tissue": ["T"] * 5,
        "region_group": ["R", "R", "R", "R", ""],
        "prep": [PREP_CHEMICAL, PREP_CHEMICAL, PREP_HPF, PREP_HPF, PREP_HPF],
        "gap_p50_nm": [20.0, 30.0, 60.0, 50.0, 99.0],
    })
    voronoi = pd.DataFrame({"crop": ["a", "b", "c", "d", "e"],
                            "percentiles_nm_p50": [30.0, 40.0, 70.0, 90.0, 1.0]})
    out = S.consilience(voronoi, per_crop)
    assert len(out) == 1
    row = out.iloc[0]
    assert (row["n_chem"], row["n_hpf"]) == (2, 2)
    assert row["m5_chem_nm"] == 35.0 and row["m5_hpf_nm"] == 80.0
    assert row["m8_chem_nm"] == 25.0 and row["m8_hpf_nm"] == 55.0
    assert row["m5_over_m8_chem"] == pytest.approx(35 / 25)
    assert row["m5_delta"] == -1.0 and row["m8_delta"] == -1.0 and bool(row["agree"])


def test_the_build_sets_metric_8_beside_metric_5_resolution_matched():
    """Metric 5's floor of three voxels and its one voxel too many scale with the voxel: a
    Chemical crop at 4 nm beside an HPF one at 8 nm reads narrower for its voxel alone (the
    study's Kidney). Metric 8 reads every crop on one grid, so the consilience table takes
    Metric 5 resolution-matched; here the native table says Chemical is lower, the matched one
    says the reverse, and the table follows the matched one."""
    from sitegen.build import suite_tables

    per_crop = pd.DataFrame({
        "crop": ["a", "b", "c", "d"], "tissue": ["T"] * 4, "region_group": ["R"] * 4,
        "prep": [PREP_CHEMICAL, PREP_CHEMICAL, PREP_HPF, PREP_HPF],
        "gap_p50_nm": [40.0, 42.0, 30.0, 32.0],
    })
    native = pd.DataFrame({"crop": list("abcd"), "tissue": ["T"] * 4, "region_group": ["R"] * 4,
                           "prep": list(per_crop["prep"]), "voxel_nm": [4.0, 4.0, 8.0, 8.0],
                           "percentiles_nm_p50": [20.0, 22.0, 41.0, 43.0]})
    matched = native.assign(voxel_nm=8.0, percentiles_nm_p50=[50.0, 52.0, 41.0, 43.0])
    row = suite_tables({"native_voronoi_gap": native, "matched_voronoi_gap": matched},
                       per_crop)["consilience"].iloc[0]
    assert (row["m5_chem_nm"], row["m5_hpf_nm"]) == (51.0, 42.0)
    assert row["m5_delta"] == 1.0 and row["m8_delta"] == 1.0 and bool(row["agree"])


def test_consilience_uses_the_crops_with_both_gaps_and_three_way_directions():
    per_crop = pd.DataFrame({
        "crop": list("abcdefg"), "tissue": ["T"] * 7, "region_group": ["R"] * 7,
        "prep": [PREP_CHEMICAL] * 3 + [PREP_HPF] * 4,
        "gap_p50_nm": [10.0, 20.0, 30.0, 25.0, 26.0, 35.0, float("nan")],
    })
    # Crop g has no Metric 8 and crop f no Metric 5: both are left out of the group.
    voronoi = pd.DataFrame({"crop": list("abcdeg"),
                            "percentiles_nm_p50": [40.0, 50.0, 60.0, 45.0, 55.0, 99.0]})
    row = S.consilience(voronoi, per_crop).iloc[0]
    assert (row["n_chem"], row["n_hpf"]) == (3, 2)
    # Metric 5: Chem {40, 50, 60} vs HPF {45, 55}: signs (-,-), (+,-), (+,+): delta 0 -> approx
    # Metric 8: Chem {10, 20, 30} vs HPF {25, 26}: signs (-,-), (-,-), (+,+): delta -1/3 -> HPF>Chem
    assert row["m5_delta"] == pytest.approx(0.0) and row["m8_delta"] == pytest.approx(-1 / 3)
    assert not bool(row["agree"])


def test_consilience_judges_negligible_pairs_as_agreeing_and_single_crops_not_at_all():
    per_crop = pd.DataFrame({
        "crop": list("abcdefghij"), "tissue": ["T"] * 6 + ["U"] * 4,
        "region_group": ["R"] * 6 + ["Q"] * 4,
        "prep": [PREP_CHEMICAL] * 3 + [PREP_HPF] * 3 + [PREP_CHEMICAL] + [PREP_HPF] * 3,
        "gap_p50_nm": [10.0, 20.0, 30.0, 10.0, 20.0, 30.0, 50.0, 10.0, 20.0, 30.0],
    })
    voronoi = pd.DataFrame({"crop": list("abcdefghij"),
                            "percentiles_nm_p50": [1.0, 2.0, 3.0, 3.0, 2.0, 1.0,
                                                   90.0, 10.0, 20.0, 30.0]})
    out = S.consilience(voronoi, per_crop).set_index("region_group")
    # R: identical samples per metric, delta 0 for both: both negligible, which agrees.
    assert out.loc["R", "m5_delta"] == 0.0 and out.loc["R", "m8_delta"] == 0.0
    assert bool(out.loc["R", "agree"])
    # Q: one Chemical crop above every HPF one: delta +1 for both by construction, not judged.
    assert out.loc["Q", "m5_delta"] == 1.0 and out.loc["Q", "m8_delta"] == 1.0
    assert pd.isna(out.loc["Q", "agree"])


def test_q_values_are_benjamini_hochberg_over_the_whole_table(published_inputs):
    """The suite tests some two hundred rows per scope without correction; q is BH's adjustment
    over all of them. Checked against the procedure written out: q_(i) = min over j >= i of
    p_(j) m / j, capped at 1."""
    out = S.suite_stats(published_inputs, scope="native")
    p = out["mw_p"].to_numpy(float)
    m = len(p)
    order = np.argsort(p)
    ranked = p[order] * m / np.arange(1, m + 1)
    expected = np.empty(m)
    expected[order] = np.minimum(np.minimum.accumulate(ranked[::-1])[::-1], 1.0)
    np.testing.assert_allclose(out["mw_q"].to_numpy(float), expected, rtol=1e-12, atol=0)
    assert (out["mw_q"] >= out["mw_p"]).all()
    print(f"\n{m} rows: {int((out['mw_p'] < 0.05).sum())} with p < 0.05, "
          f"{int((out['mw_q'] < 0.05).sum())} with q < 0.05")


def test_the_tested_measures_follow_the_scales_and_thresholds_the_tables_hold(published_inputs):
    """At the study's scales and thresholds the measures are its 22, in its order (the
    published table's own list); a build whose [suite] sets other roughness scales gets its
    roughness tested at each of them, and other contact thresholds get their shares tested
    (the study tests 40 and 80 nm, of its five). A roughness the tables hold at 40 and 80 nm
    used to have no row at all: the list named only the study's 30, 60 and 120 nm."""
    published = _read("stats_native.csv")
    order = list(dict.fromkeys(zip(published["metric"], published["column"], published["label"])))
    assert list(S.STATS_METRICS) == order and len(S.STATS_METRICS) == 22
    assert S.metrics_of_tables(published_inputs, "native") == S.STATS_METRICS
    assert S.metrics_of_tables({}, "native") == S.STATS_METRICS

    # The study's tables with the roughness measured at 40.5 and 80 nm and contact thresholds
    # of 25 and 50 nm: the column names the suite writes for them.
    tables = dict(published_inputs)
    tables["native_topology"] = published_inputs["native_topology"].rename(columns={
        "roughness_rms_nm_p30": "roughness_rms_nm_p40.5", "roughness_rms_nm_p60": "roughness_rms_nm_p80"}
    ).drop(columns=["roughness_rms_nm_p120"])
    gap = published_inputs["native_voronoi_gap"]
    tables["native_voronoi_gap"] = gap.drop(columns=[c for c in gap.columns
                                                     if c.startswith("contact_fractions_p")]).assign(
        contact_fractions_p25=gap["contact_fractions_p20"], contact_fractions_p50=gap["contact_fractions_p40"])
    metrics = S.metrics_of_tables(tables, "native")
    columns = [c for _, c, _ in metrics]
    assert [c for c in columns if c.startswith("roughness")] == ["roughness_rms_nm_p40.5",
                                                                 "roughness_rms_nm_p80"]
    assert [c for c in columns if c.startswith("contact")] == ["contact_fractions_p25",
                                                               "contact_fractions_p50"]
    assert len(metrics) == 21
    stats = S.suite_stats(tables, scope="native")
    # The renamed columns carry the published values: their rows are the published rows of
    # the columns they came from, under the new names.
    for new, old in (("roughness_rms_nm_p40.5", "roughness_rms_nm_p30"),
                     ("roughness_rms_nm_p80", "roughness_rms_nm_p60"),
                     ("contact_fractions_p50", "contact_fractions_p40")):
        mine = stats[stats["column"] == new]
        theirs = published[published["column"] == old]
        both = mine.merge(theirs, on=["group_type", "group_value"], suffixes=("", "_pub"))
        assert len(both) == len(mine) == len(theirs) > 0, new
        np.testing.assert_allclose(both["chem_median"], both["chem_median_pub"], rtol=1e-12)
        np.testing.assert_allclose(both["cliff_delta"], both["cliff_delta_pub"], rtol=1e-12)
    # Thresholds that hold 40 or 80 nm test only those, as the study does.
    assert [c for _, c, _ in S.stats_metrics(thresholds=(10.0, 40.0, 300.0))
            if c.startswith("contact")] == ["contact_fractions_p40"]


def test_a_measure_at_any_scale_prints_what_it_is():
    assert S.display_label("roughness_rms_nm_p60") == "roughness at 60 nm (nm)"
    assert S.display_label("roughness_rms_nm_p40.5") == "roughness at 40.5 nm (nm)"
    assert S.display_label("contact_fractions_p25") == "share of Voronoi faces under 25 nm"
    assert S.display_label("ecs_fraction") == "ECS volume fraction"
    assert S.display_label("something_else", "its label") == "its label"
    # A column whose number is not written as the suite writes it is not a scale.
    assert S.scale_of("roughness_rms_nm_p060", S.ROUGHNESS_PREFIX) is None
    assert S.scale_of("roughness_rms_nm_pinf", S.ROUGHNESS_PREFIX) is None
    assert S.scale_of("roughness_rms_nm_p1000", S.ROUGHNESS_PREFIX) == 1000.0
