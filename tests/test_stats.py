"""sitegen.stats against the published study's tables, plus property tests of the statistics.

Expected numbers come from the reference files in ``reference/ecs-analysis/results/`` (read here
with the csv/json modules, independently of the code under test), never typed by hand.

Tolerance: the published files print every float in full round-trip form (``repr``), and the
statistics are the same IEEE-754 operations the study used (sort, then (1 - g) a + g b for a type-6
quantile, one division for a ratio), which are exactly rounded on every conforming platform. So the
tables are compared bit for bit (``==``). A looser tolerance would hide exactly the difference that
matters here: numpy's own ``weibull`` evaluates the same interpolation as a + g (b - a) and misses
seven published cells by one ulp (see ``test_numpy_forms_miss_the_published_cells``).
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from itertools import product
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import scipy.stats
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sitegen import stats
from sitegen.errors import StoreError
from sitegen.schema import METRICS, SUMMARY_COLUMNS, TABLE_COLUMNS
from sitegen.store import Store

RESULTS = Path(__file__).resolve().parent.parent / "reference" / "ecs-analysis" / "results"
PER_CROP_CSV = RESULTS / "membrane_topology_per_crop.csv"

# Three published aggregate files predate the per-crop table by one revision (PROVENANCE.md): their
# Cortex / Rapid HPF row has n=2 where the per-crop table has 5 crops. Those rows are compared with
# membrane_topology_aggregates.json (same revision as the per-crop table) instead.
STALE_ROW = ("Cortex", "Rapid HPF")
STALE_FILES = ("membrane_topology_by_tissue.csv", "membrane_topology_by_region.csv",
               "membrane_topology_by_tissue_no_outliers.csv")


# ---------------------------------------------------------------------------------------------
# Reference readers (independent of sitegen)
# ---------------------------------------------------------------------------------------------

def reference_csv(name: str) -> tuple[list[str], list[dict[str, str]]]:
    with open(RESULTS / name, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        return list(reader.fieldnames or []), list(reader)


def reference_json(name: str):
    return json.loads((RESULTS / name).read_text(encoding="utf-8"))


def as_number(text: str) -> float:
    return float(text)


def assert_cell(ours, expected, where: str) -> None:
    """One cell: text compared as text, numbers bit for bit (NaN equal to NaN)."""
    if isinstance(expected, str) and not _is_number(expected):
        assert ours == expected, where
        return
    value = float(expected)
    if math.isnan(value):
        assert math.isnan(float(ours)), where
    else:
        assert float(ours) == value, f"{where}: {float(ours)!r} != {value!r}"


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def paired_groups(rows) -> set[tuple[str, str]]:
    """(tissue, region_group) of non-empty region groups that list both preps."""
    preps: dict[tuple[str, str], set[str]] = {}
    for row in rows:
        if row["region_group"]:
            preps.setdefault((row["tissue"], row["region_group"]), set()).add(row["prep"])
    return {k for k, v in preps.items() if v >= {"Chemical", "Rapid HPF"}}


def row_by_key(table: pd.DataFrame, **key) -> pd.Series:
    mask = np.ones(len(table), dtype=bool)
    for column, value in key.items():
        mask &= (table[column] == value).to_numpy()
    assert mask.sum() == 1, f"expected one row for {key}, found {mask.sum()}"
    return table[mask].iloc[0]


# ---------------------------------------------------------------------------------------------
# Fixtures
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def published(tmp_path_factory) -> pd.DataFrame:
    """The published per-crop table, read through a store that holds only that file."""
    root = tmp_path_factory.mktemp("published_store")
    shutil.copy(PER_CROP_CSV, root / PER_CROP_CSV.name)
    return Store(root).read_per_crop()


@pytest.fixture(scope="module")
def tables(published) -> stats.Tables:
    return stats.build_tables(published)


@pytest.fixture(scope="module")
def per_crop_rows() -> list[dict[str, str]]:
    return reference_csv(PER_CROP_CSV.name)[1]


# ---------------------------------------------------------------------------------------------
# Reproduction of the published tables
# ---------------------------------------------------------------------------------------------

def test_stale_rows_are_the_documented_ones(tables):
    # Guards the exclusion below: the stale files say n=2, the current revision and we say 5.
    for name in STALE_FILES:
        _, rows = reference_csv(name)
        cortex_hpf = [r for r in rows if (r["tissue"], r["prep"]) == STALE_ROW]
        assert [int(r["n_crops"]) for r in cortex_hpf] == [2], name
    current = [r for r in reference_json("membrane_topology_aggregates.json")["by_tissue"]
               if (r["tissue"], r["prep"]) == STALE_ROW]
    assert [r["n_crops"] for r in current] == [5]
    assert row_by_key(tables.overall, tissue="Cortex", prep="Rapid HPF")["n_crops"] == 5


@pytest.mark.parametrize("table, reference", [
    ("overall", "membrane_topology_by_tissue.csv"),
    ("overall_no_outliers", "membrane_topology_by_tissue_no_outliers.csv"),
])
def test_overall_reproduces_by_tissue_files(tables, table, reference):
    header, rows = reference_csv(reference)
    ours = getattr(tables, table)
    assert list(ours.columns) == header
    assert set(zip(ours["tissue"], ours["prep"])) == {(r["tissue"], r["prep"]) for r in rows}
    for row in rows:
        if (row["tissue"], row["prep"]) == STALE_ROW:
            continue
        mine = row_by_key(ours, tissue=row["tissue"], prep=row["prep"])
        for column in header:
            assert_cell(mine[column], row[column], f"{reference} {row['tissue']}/{row['prep']} {column}")


@pytest.mark.parametrize("table, key", [
    ("overall", "by_tissue"), ("overall_no_outliers", "by_tissue_no_outliers"),
])
def test_overall_reproduces_aggregates_json_including_cortex_hpf(tables, table, key):
    expected = reference_json("membrane_topology_aggregates.json")[key]
    ours = getattr(tables, table)
    assert len(ours) == len(expected)
    for row in expected:
        mine = row_by_key(ours, tissue=row["tissue"], prep=row["prep"])
        assert list(row) == list(ours.columns)
        for column, value in row.items():
            assert_cell(mine[column], value if isinstance(value, str) else repr(value),
                        f"{key} {row['tissue']}/{row['prep']} {column}")


@pytest.mark.parametrize("table, reference, json_key", [
    ("region_matched", "membrane_topology_by_region.csv", "by_region"),
    ("region_matched_no_outliers", "membrane_topology_by_region_no_outliers.csv",
     "by_region_no_outliers"),
])
def test_region_matched_reproduces_by_region_files(tables, table, reference, json_key):
    header, rows = reference_csv(reference)
    ours = getattr(tables, table)
    assert list(ours.columns) == header
    paired = paired_groups(rows)
    expected_keys = {(r["tissue"], r["region_group"], r["prep"]) for r in rows
                     if (r["tissue"], r["region_group"]) in paired}
    assert set(zip(ours["tissue"], ours["region_group"], ours["prep"])) == expected_keys
    json_rows = reference_json("membrane_topology_aggregates.json")[json_key]
    for source, source_rows in ((reference, rows), (json_key, json_rows)):
        for row in source_rows:
            if (row["tissue"], row["region_group"]) not in paired:
                continue   # single-prep groups and crops without a region group are not matched
            mine = row_by_key(ours, tissue=row["tissue"], region_group=row["region_group"],
                              prep=row["prep"])
            for column in header:
                value = row[column]
                assert_cell(mine[column], value if isinstance(value, str) else repr(value),
                            f"{source} {row['tissue']}/{row['region_group']}/{row['prep']} {column}")


def test_sensitivity_reproduces_chem_vs_hpf(tables):
    header, rows = reference_csv("membrane_topology_chem_vs_hpf.csv")
    ours = tables.sensitivity
    assert list(ours.columns) == header + ["n_changed"]
    assert len(ours) == len(rows)
    json_rows = reference_json("membrane_topology_aggregates.json")["chem_vs_hpf"]
    for source_rows in (rows, json_rows):
        for row in source_rows:
            mine = row_by_key(ours, tissue=row["tissue"], region_group=row["region_group"])
            for column in header:
                value = row[column]
                assert_cell(mine[column], value if isinstance(value, str) else repr(value),
                            f"{row['region_group']} {column}")
            changed = (int(row["n_chem"]) != int(row["n_chem_no_outliers"])
                       or int(row["n_hpf"]) != int(row["n_hpf_no_outliers"]))
            assert bool(mine["n_changed"]) is changed


def test_outliers_reproduce_topology_outliers_json(tables, per_crop_rows):
    expected = reference_json("topology_outliers.json")
    ours = tables.outliers
    assert list(ours["crop"]) == list(expected)          # same crops, same order
    # The study's fields first, in its order; then the crop's own medians, which the tables
    # show beside the ratios.
    own = ["abs_curvature_p50_nm-1", "abs_deviation_p50_nm"]
    assert list(ours.columns) == ["crop", *next(iter(expected.values())), *own]
    published = {r["crop"]: r for r in per_crop_rows}
    for crop, fields in expected.items():
        mine = row_by_key(ours, crop=crop)
        for column, value in fields.items():
            if isinstance(value, str):
                assert mine[column] == value, f"{crop} {column}"
            else:
                assert mine[column] == value, f"{crop} {column}: {mine[column]!r} != {value!r}"
        for column in own:   # the published per-crop table's value, as read
            assert mine[column] == float(published[crop][column]), f"{crop} {column}"
        # Each ratio is the crop's own median over the group's, as the study computed it.
        assert mine["abs_curvature_p50_nm-1"] / fields["group_median_H"] == pytest.approx(
            fields["H_ratio"], rel=1e-12)
        assert mine["abs_deviation_p50_nm"] / fields["group_median_d"] == pytest.approx(
            fields["d_ratio"], rel=1e-12)


def test_the_groups_most_of_whose_crops_are_flagged_are_counted_from_the_published_candidates(
        tables):
    """The published candidates (topology_outliers.json, read with json) counted per group by
    hand: three of the six Chemical Hepatocyte lateral crops, one of the six HPF ones. Only the
    first is more than a third of its group."""
    expected = reference_json("topology_outliers.json")
    counts: dict[tuple, list] = {}
    for fields in expected.values():
        key = (fields["tissue"], fields["region_group"], fields["prep"])
        counts.setdefault(key, []).append(fields["group_n"])
    table = stats.flagged_per_group(tables.outliers)
    got = {(r.tissue, r.region_group, r.prep): (r.flagged, r.group_n) for r in table.itertuples()}
    assert got == {key: (len(ns), ns[0]) for key, ns in counts.items()}
    assert list(table["share"]) == sorted(table["share"], reverse=True)
    spread = stats.spread_groups(tables.outliers)
    assert [(r.tissue, r.region_group, r.prep, r.flagged, r.group_n)
            for r in spread.itertuples()] == [("Liver", "Hepatocyte lateral", "Chemical", 3, 6)]


@pytest.mark.parametrize(("flagged", "n", "spread"), [
    (1, 3, False),   # three crops cannot tell a stray crop from a spread group
    (2, 6, False),   # a third exactly is not more than a third
    (2, 5, True), (3, 6, True), (2, 4, True), (1, 2, True)])
def test_a_group_is_spread_when_more_than_a_third_of_it_is_flagged(flagged, n, spread):
    frame = pd.DataFrame({"crop": [f"c{i}" for i in range(flagged)], "tissue": "Liver",
                          "region_group": "G", "prep": stats.PREP_CHEMICAL, "group_n": n})
    assert stats.flagged_per_group(frame)[["flagged", "group_n"]].values.tolist() == [[flagged, n]]
    assert len(stats.spread_groups(frame)) == int(spread)
    assert stats.flagged_per_group(frame.iloc[:0]).empty
    assert stats.spread_groups(frame.iloc[:0]).empty


def test_a_tissue_row_without_its_one_preparation_groups_is_the_median_of_the_crops_left(
        published, per_crop_rows):
    """The published rows read with csv: the region groups whose crops are all of one
    preparation (Kidney PCT base and brush border, Liver Space of Disse: Chemical only), and
    the per-tissue medians over the other crops. Nine Liver Chemical crops remain, so the
    median is the middle value itself, exactly (``statistics.median``); an even count's is the
    mean of the middle two, as type 6 gives it (to rounding)."""
    import statistics

    preps: dict[tuple[str, str], set[str]] = {}
    for r in per_crop_rows:
        if r["region_group"]:
            preps.setdefault((r["tissue"], r["region_group"]), set()).add(r["prep"])
    lone = sorted(r["crop"] for r in per_crop_rows
                  if r["region_group"] and len(preps[(r["tissue"], r["region_group"])]) == 1)
    assert stats.one_prep_group_crops(published) == lone and len(lone) == 6
    table = stats.overall_without_one_prep_groups(published)
    assert sorted(set(table["tissue"])) == ["Kidney", "Liver"]   # Heart has no such group
    for row in table.to_dict("records"):
        left = [r for r in per_crop_rows if r["tissue"] == row["tissue"]
                and r["prep"] == row["prep"] and r["crop"] not in lone]
        assert row["n_crops"] == len(left)
        for column in ("abs_curvature_p50_nm-1", "abs_deviation_p50_nm"):
            expected = statistics.median(float(r[column]) for r in left)
            assert row[f"{column}_median"] == pytest.approx(expected, rel=1e-12), (
                row["tissue"], row["prep"], column)
    liver = table[(table["tissue"] == "Liver") & (table["prep"] == stats.PREP_CHEMICAL)]
    assert int(liver["n_crops"].item()) == 9


def test_ungrouped_crops_are_counted_and_never_matched_or_screened(tables, per_crop_rows):
    expected = sorted(r["crop"] for r in per_crop_rows if r["region_group"] == "")
    assert list(tables.ungrouped_crops) == expected
    assert tables.n_ungrouped == len(expected) > 0
    assert "" not in set(tables.region_matched["region_group"])
    assert "" not in set(tables.sensitivity["region_group"])
    assert "" not in set(tables.effect_sizes["region_group"])
    assert not set(tables.outliers["crop"]) & set(expected)


def test_every_table_column_is_documented(tables):
    for name, table in tables.as_mapping().items():
        assert list(table.columns) == list(TABLE_COLUMNS[name]), name


def test_quartiles_are_hyndman_fan_type_6():
    # Type 6 is numpy's 'weibull'; the two evaluations agree to rounding on arbitrary data.
    rng = np.random.default_rng(7)
    for n in range(1, 15):
        x = rng.lognormal(size=n)
        for p in (0.25, 0.5, 0.75):
            assert stats.quantile_type6(x, p) == pytest.approx(
                np.percentile(x, 100 * p, method="weibull"), rel=1e-15, abs=0)


def test_numpy_forms_miss_the_published_cells(published):
    # Why the quantile is spelled out: numpy's default (type 7) is not the study's convention, and
    # numpy's weibull (a + g (b - a)) misses some published cells in the last bit.
    _, rows = reference_csv("membrane_topology_by_tissue.csv")
    misses = {"linear": 0, "weibull": 0, "type6": 0}
    for row in rows:
        if (row["tissue"], row["prep"]) == STALE_ROW:
            continue
        group = published[(published["tissue"] == row["tissue"]) & (published["prep"] == row["prep"])]
        for column in SUMMARY_COLUMNS:
            x = group[column].to_numpy(float)
            for suffix, p in (("_iqr_lo", 0.25), ("_iqr_hi", 0.75)):
                want = as_number(row[column + suffix])
                misses["linear"] += np.percentile(x, 100 * p, method="linear") != want
                misses["weibull"] += np.percentile(x, 100 * p, method="weibull") != want
                misses["type6"] += stats.quantile_type6(x, p) != want
    assert misses["type6"] == 0
    assert misses["linear"] > 0 and misses["weibull"] > 0


# ---------------------------------------------------------------------------------------------
# Effect sizes
# ---------------------------------------------------------------------------------------------

def test_effect_sizes_match_mann_whitney_u(tables, published):
    table = tables.effect_sizes
    assert len(table) == 3 * len(tables.sensitivity)
    for _, row in table.iterrows():
        group = published[(published["tissue"] == row["tissue"])
                          & (published["region_group"] == row["region_group"])]
        chem = group.loc[group["prep"] == "Chemical", METRICS[row["metric"]]].to_numpy(float)
        hpf = group.loc[group["prep"] == "Rapid HPF", METRICS[row["metric"]]].to_numpy(float)
        u = scipy.stats.mannwhitneyu(chem, hpf, method="asymptotic").statistic
        assert row["cliffs_delta"] == pytest.approx(2 * u / (chem.size * hpf.size) - 1, abs=1e-12)
        assert (row["n_chem"], row["n_hpf"]) == (chem.size, hpf.size)
        sens = row_by_key(tables.sensitivity, tissue=row["tissue"], region_group=row["region_group"])
        assert (row["n_chem"], row["n_hpf"]) == (sens["n_chem"], sens["n_hpf"])
        if min(chem.size, hpf.size) < 2:
            assert math.isnan(row["ci95_lo"]) and math.isnan(row["ci95_hi"])
        else:
            assert -1 <= row["ci95_lo"] <= row["ci95_hi"] <= 1


def test_effect_sizes_carry_the_benjamini_hochberg_q_of_their_p_over_the_table(tables):
    """q = min over j >= rank of p_(j) m / j, capped at 1 (Benjamini and Hochberg 1995), over the
    m rows with a p: computed here by its definition, not by scipy, on the study's table."""
    table = tables.effect_sizes
    p = table["mann_whitney_p"].to_numpy(float)
    finite = np.isfinite(p)
    m = int(finite.sum())
    assert m >= 10
    order = np.argsort(p[finite], kind="stable")
    ranked = p[finite][order] * m / np.arange(1, m + 1)
    q_sorted = np.minimum(np.minimum.accumulate(ranked[::-1])[::-1], 1.0)
    expected = np.full(len(p), np.nan)
    expected[np.flatnonzero(finite)[order]] = q_sorted
    np.testing.assert_allclose(table["mann_whitney_q"].to_numpy(float), expected, rtol=1e-12)
    assert (table["mann_whitney_q"][finite] >= table["mann_whitney_p"][finite]).all()


def _brute_force_bootstrap(x, y, confidence=0.95):
    """Every ordered resample of x and of y, with the inverse-CDF percentile interval."""
    deltas = [stats.cliffs_delta(np.asarray(x)[list(i)], np.asarray(y)[list(j)])
              for i in product(range(len(x)), repeat=len(x))
              for j in product(range(len(y)), repeat=len(y))]
    alpha = (1 - confidence) / 2
    lo, hi = np.quantile(deltas, [alpha, 1 - alpha], method="inverted_cdf")
    return float(lo), float(hi)


@pytest.mark.parametrize("x, y", [
    ([1.0, 2.0], [1.5, 3.0, 0.5]),
    ([1.0, 2.0, 2.0], [2.0, 3.0, 0.5]),        # ties
    ([0.1, 0.4, 0.3], [0.2, 0.5, 0.05, 0.35]),
])
def test_exact_bootstrap_equals_brute_force_enumeration(x, y):
    lo, hi, method = stats.cliffs_delta_interval(x, y)
    assert method == "exact bootstrap"
    assert (lo, hi) == pytest.approx(_brute_force_bootstrap(x, y), abs=1e-12)


def test_monte_carlo_fallback_is_reproducible():
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=9), rng.normal(0.5, size=9)
    first = stats.cliffs_delta_interval(x, y, label="g")
    assert first == stats.cliffs_delta_interval(x[::-1], y, label="g")
    assert first[2].startswith("bootstrap B=")
    assert -1 <= first[0] <= first[1] <= 1


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_monte_carlo_fallback_agrees_with_the_exact_interval(seed, monkeypatch):
    """Forced onto the Monte Carlo path, a case small enough to enumerate must land on the exact
    interval to within its Monte Carlo error. With B = 20000 resamples the tail probability of a
    2.5 % quantile is estimated to sqrt(0.025 x 0.975 / B) = 0.0011. Without ties the bootstrap
    distribution of delta for 5 x 6 crops moves in steps of 2/30, not 1/30: 30 delta =
    sum c_i c'_j s_ij with every s_ij = +-1 and sum c_i c'_j = 30, so it is even. Near the tails
    each step holds 0.3-4.9 % of the mass (enumerated for these seeds), so the estimate can miss
    by one step where the exact share lies within a few 0.1 % of 2.5 %, and by two only
    beyond about 3 sigma (the bound allows one step plus rounding; it allowed half a step, so
    that the test held only for the seed it was written with: a review found a seed one higher
    missing by a step)."""
    rng = np.random.default_rng(seed)
    x, y = rng.normal(size=5), rng.normal(size=6)
    exact = stats.cliffs_delta_interval(x, y, label="g")
    assert exact[2] == "exact bootstrap"
    assert -1 < exact[0] < exact[1] < 1  # both ends inside, so both are really compared
    monkeypatch.setattr(stats, "EXACT_BOOTSTRAP_MAX_PAIRS", 0)
    mc = stats.cliffs_delta_interval(x, y, label="g")
    assert mc[2].startswith("bootstrap B=20000")
    print(f"\nseed {seed}: exact [{exact[0]:.4f}, {exact[1]:.4f}], Monte Carlo "
          f"[{mc[0]:.4f}, {mc[1]:.4f}]")
    for end in (*exact[:2], *mc[:2]):  # every end is a multiple of the step, 2/30
        assert abs(end * 15 - round(end * 15)) < 1e-9, end
    assert mc[0] == pytest.approx(exact[0], abs=2 / 30 + 1e-9)
    assert mc[1] == pytest.approx(exact[1], abs=2 / 30 + 1e-9)


def test_with_three_crops_or_fewer_the_quartiles_are_the_smallest_and_largest():
    """The region-matched table's caption and figure say so: type 6 puts Q1 at h = (n+1)/4,
    which is at most 1 for n <= 3 (the first order statistic), and Q3 at 3(n+1)/4 >= n (the
    last); at n = 4 both fall between order statistics."""
    for n in (1, 2, 3):
        x = [10.0 * (i + 1) for i in range(n)]
        assert (stats.quantile_type6(x, 0.25), stats.quantile_type6(x, 0.75)) == (x[0], x[-1])
    x = [10.0, 20.0, 30.0, 40.0]
    assert (stats.quantile_type6(x, 0.25), stats.quantile_type6(x, 0.75)) == (12.5, 37.5)


@pytest.mark.parametrize("n1, n2", [(2, 2), (3, 4), (5, 6)])
def test_mann_whitney_p_equals_scipy_exact_without_ties(n1, n2):
    rng = np.random.default_rng(n1 * 10 + n2)
    x, y = rng.normal(size=n1), rng.normal(0.7, size=n2)
    p, method = stats.mann_whitney_p(x, y)
    assert method == "exact"
    assert p == pytest.approx(scipy.stats.mannwhitneyu(x, y, method="exact").pvalue, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------------

def test_missing_column_is_reported(published):
    with pytest.raises(StoreError, match=r"per-crop table: missing column 'gap_p50_nm'"):
        stats.build_tables(published.drop(columns=["gap_p50_nm"]))


def test_duplicate_crop_is_reported(published):
    doubled = pd.concat([published, published.iloc[[0]]], ignore_index=True)
    with pytest.raises(StoreError, match=r"per-crop table: column 'crop': duplicate crop 'crop1033'"):
        stats.build_tables(doubled)


def test_non_numeric_column_is_reported(published):
    bad = published.copy()
    bad["frac_convex"] = bad["frac_convex"].astype(str)
    bad.loc[0, "frac_convex"] = "many"
    with pytest.raises(StoreError, match=r"per-crop table: column 'frac_convex': not numeric"):
        stats.build_tables(bad)


def test_bad_probability_and_confidence_are_refused():
    with pytest.raises(ValueError, match=r"Invalid probability 1.5"):
        stats.quantile_type6([1.0], 1.5)
    with pytest.raises(ValueError, match=r"Invalid confidence 1"):
        stats.cliffs_delta_interval([1.0, 2.0], [1.0, 2.0], confidence=1)


# ---------------------------------------------------------------------------------------------
# Properties
# ---------------------------------------------------------------------------------------------

_value = st.floats(min_value=1e-4, max_value=1e3, allow_nan=False, allow_infinity=False)


@st.composite
def per_crop_tables(draw, max_rows: int = 14) -> pd.DataFrame:
    """Small per-crop tables: two tissues, region groups '', 'A', 'B', both preps."""
    n = draw(st.integers(min_value=1, max_value=max_rows))
    rows = []
    for i in range(n):
        row = {
            "crop": f"crop{i}",
            "tissue": draw(st.sampled_from(["Liver", "Heart"])),
            "prep": draw(st.sampled_from([stats.PREP_CHEMICAL, stats.PREP_HPF])),
            "region_group": draw(st.sampled_from(["", "A", "B"])),
        }
        for column in SUMMARY_COLUMNS:
            row[column] = draw(_value)
        rows.append(row)
    return pd.DataFrame(rows)


_fast = settings(max_examples=40, deadline=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@_fast
@given(per_crop_tables(), st.randoms(use_true_random=False))
def test_tables_do_not_depend_on_row_order(table, random):
    order = list(range(len(table)))
    random.shuffle(order)
    shuffled = table.iloc[order].reset_index(drop=True)
    a, b = stats.build_tables(table), stats.build_tables(shuffled)
    for name in stats.TABLE_NAMES:
        pd.testing.assert_frame_equal(getattr(a, name), getattr(b, name), check_exact=True)
    assert a.ungrouped_crops == b.ungrouped_crops


@_fast
@given(per_crop_tables(max_rows=20))
def test_groups_of_fewer_than_three_are_never_flagged(table):
    flagged = stats.outliers(table)
    sizes = table.groupby(["tissue", "region_group", "prep"]).size()
    for _, row in flagged.iterrows():
        assert row["region_group"] != ""
        # SPEC: groups of one or two are skipped (3, not the module's constant, which a
        # mutation could lower).
        assert sizes[(row["tissue"], row["region_group"], row["prep"])] >= 3
        assert row["group_n"] >= 3


def test_small_groups_are_skipped_however_extreme():
    table = pd.DataFrame({
        "crop": ["crop1", "crop2"], "tissue": ["Liver"] * 2, "prep": [stats.PREP_CHEMICAL] * 2,
        "region_group": ["A"] * 2,
        **{c: [1e-4, 1e3] for c in SUMMARY_COLUMNS},
    })
    assert stats.outliers(table).empty


_sample = st.lists(st.floats(min_value=-1e3, max_value=1e3, allow_nan=False), min_size=1, max_size=6)


@settings(max_examples=60, deadline=None)
@given(_sample, _sample)
def test_cliffs_delta_is_antisymmetric_and_bounded(x, y):
    d = stats.cliffs_delta(x, y)
    assert -1.0 <= d <= 1.0
    assert stats.cliffs_delta(y, x) == -d
    lo, hi, _ = stats.cliffs_delta_interval(x, y)
    if min(len(x), len(y)) >= 2:
        assert -1.0 <= lo <= hi <= 1.0
    else:
        assert math.isnan(lo) and math.isnan(hi)


@_fast
@given(per_crop_tables(), st.data())
def test_ratios_are_nan_where_a_group_is_empty(table, data):
    candidates = data.draw(st.sets(st.sampled_from(list(table["crop"]))))
    sens = stats.sensitivity(table, candidates)
    for _, row in sens.iterrows():
        for suffix in ("", "_no_outliers"):
            for metric in METRICS:
                ratio = row[f"{metric}_ratio_chem_over_hpf{suffix}"]
                if row[f"n_chem{suffix}"] == 0 or row[f"n_hpf{suffix}"] == 0:
                    assert math.isnan(ratio)
                else:
                    assert ratio == row[f"{metric}_chem{suffix}"] / row[f"{metric}_hpf{suffix}"]
    matched = stats.region_matched(table, exclude=candidates)
    empty = matched[matched["n_crops"] == 0]
    assert empty[[c for c in matched.columns if c.endswith("_median")]].isna().all().all()


def test_zero_group_median_gives_nan_ratios_not_a_crash():
    table = pd.DataFrame({
        "crop": [f"crop{i}" for i in range(4)], "tissue": ["Liver"] * 4,
        "prep": [stats.PREP_CHEMICAL] * 3 + [stats.PREP_HPF], "region_group": ["A"] * 4,
        **{c: [0.0, 0.0, 5.0, 0.0] for c in SUMMARY_COLUMNS},
    })
    assert stats.outliers(table).empty      # ratio to a zero median is undefined, never flagged
    sens = stats.sensitivity(table, [])
    assert math.isnan(sens.loc[0, "H_ratio_chem_over_hpf"])


@pytest.mark.parametrize("missing", [None, float("nan"), pd.NA, "  "])
def test_missing_region_group_in_any_form_is_no_group(published, missing):
    table = published.astype({"region_group": object})
    empty = table["region_group"] == ""
    table.loc[empty, "region_group"] = missing
    tables = stats.build_tables(table)
    assert tables.n_ungrouped == int(empty.sum())
    pd.testing.assert_frame_equal(tables.region_matched, stats.build_tables(published).region_matched)


@pytest.mark.parametrize("table, reference", [
    ("overall", "membrane_topology_by_tissue.csv"),
    ("overall_no_outliers", "membrane_topology_by_tissue_no_outliers.csv"),
    ("region_matched", "membrane_topology_by_region.csv"),
    ("region_matched_no_outliers", "membrane_topology_by_region_no_outliers.csv"),
    ("sensitivity", "membrane_topology_chem_vs_hpf.csv"),
])
def test_written_tables_equal_the_published_files_line_for_line(tables, tmp_path, table, reference):
    # File to file, as text: every line we write (published columns only) is a line of the
    # published file, and every published line of a matched group is one of ours; only the stale
    # Cortex / Rapid HPF row differs.
    store = Store(tmp_path)
    path = store.write_table(table, getattr(tables, table))
    header, rows = reference_csv(reference)
    width = len(header)
    ours = {",".join(line.split(",")[:width])
            for line in path.read_text(encoding="utf-8").splitlines()}
    theirs = set((RESULTS / reference).read_text(encoding="utf-8").splitlines())
    # The by-region files also list single-prep groups; the ratio file lists matched groups only.
    paired = paired_groups(rows) if {"region_group", "prep"} <= set(header) else None

    def fields(line: str) -> dict[str, str]:
        return next(csv.DictReader([",".join(header), line]))

    for line in theirs - {",".join(header)}:
        row = fields(line)
        stale = (row["tissue"], row.get("prep")) == STALE_ROW
        matched = paired is None or (row["tissue"], row["region_group"]) in paired
        if matched and not stale:
            assert line in ours, line
    for line in ours - theirs:
        assert (fields(line)["tissue"], fields(line).get("prep")) == STALE_ROW, line


def test_differences_from_published_rows_columns_and_rounding():
    """A value off by float rounding agrees; a changed value and a row on one side only differ."""
    ours = pd.DataFrame({"tissue": ["A", "B", "C"], "n_crops": [3, 5, 2],
                         "gap_p50_nm_median": [10.0, 20.0, 30.0]})
    published = pd.DataFrame({"tissue": ["A", "B", "D"], "n_crops": [3, 2, 1],
                              "gap_p50_nm_median": [10.0 * (1 + 1e-12), 20.0, 40.0]})
    diffs = stats.differences_from_published(ours, published, ("tissue",))
    assert diffs == [
        {"key": ("B",), "column": "n_crops", "ours": 5.0, "published": 2.0},
        {"key": ("C",), "column": None, "ours": True, "published": False},
        {"key": ("D",), "column": None, "ours": False, "published": True},
    ]


def test_published_subsets_find_the_crops_a_smaller_published_row_holds():
    """A published row of n = 2 made from two of five crops (summarised here by numpy's
    'weibull' quantiles, the tables' type 6, as an independent computation): the one pair that
    reproduces it is found, and a row no pair reproduces finds none."""
    rng = np.random.default_rng(7)
    per_crop = pd.DataFrame({"crop": [f"c{i}" for i in range(5)], "tissue": "T", "prep": "P",
                             **{c: rng.uniform(1, 2, 5) for c in SUMMARY_COLUMNS}})
    pick = per_crop.iloc[[1, 3]]
    row = {"tissue": "T", "prep": "P", "n_crops": 2}
    for c in SUMMARY_COLUMNS:
        q1, med, q3 = np.quantile(pick[c].to_numpy(), [0.25, 0.5, 0.75], method="weibull")
        row.update({f"{c}_median": med, f"{c}_iqr_lo": q1, f"{c}_iqr_hi": q3})
    assert stats.published_subsets(per_crop, ("tissue", "prep"), ("T", "P"), row) == [("c1", "c3")]
    row[f"{SUMMARY_COLUMNS[0]}_median"] += 1e-3
    assert stats.published_subsets(per_crop, ("tissue", "prep"), ("T", "P"), row) == []
    # As many crops as the group holds, or more: nothing to choose.
    assert stats.published_subsets(per_crop, ("tissue", "prep"), ("T", "P"),
                                   {**row, "n_crops": 5}) == []


def test_published_subsets_on_the_study(published):
    """The study's published per-tissue Cortex / Rapid HPF row (n = 2) is crop1116 and crop1141,
    as its PROVENANCE records: the only pair of the five that reproduces it."""
    reference = pd.read_csv(RESULTS / "membrane_topology_by_tissue.csv")
    row = reference[(reference["tissue"] == "Cortex") & (reference["prep"] == "Rapid HPF")]
    (row,) = row.to_dict("records")
    assert row["n_crops"] == 2
    assert stats.published_subsets(published, ("tissue", "prep"), ("Cortex", "Rapid HPF"),
                                   row) == [("crop1116", "crop1141")]


@pytest.mark.parametrize("n1, n2", [(3, 4), (7, 8), (6, 6)])
def test_mann_whitney_p_with_ties_equals_brute_force_relabelling(n1, n2):
    # Independent: list every relabelling of the pooled values and compare |delta| directly.
    from itertools import combinations

    rng = np.random.default_rng(n1 * 100 + n2)
    x = rng.integers(0, 4, size=n1).astype(float)    # few distinct values: many ties
    y = rng.integers(1, 5, size=n2).astype(float)
    pooled = np.concatenate([x, y])
    observed = abs(stats.cliffs_delta(x, y))
    hits = total = 0
    for chosen in combinations(range(n1 + n2), n1):
        mask = np.zeros(n1 + n2, bool)
        mask[list(chosen)] = True
        total += 1
        hits += abs(stats.cliffs_delta(pooled[mask], pooled[~mask])) >= observed - 1e-12
    p, method = stats.mann_whitney_p(x, y)
    assert method == "exact"
    assert p == pytest.approx(hits / total, rel=1e-12)


def test_mann_whitney_p_is_exact_for_large_groups():
    # C(60, 30) ~ 1.2e17 relabellings are counted, not listed; without ties it equals scipy's
    # exact distribution.
    rng = np.random.default_rng(5)
    x, y = rng.normal(size=30), rng.normal(0.5, size=30)
    p, method = stats.mann_whitney_p(x, y)
    assert method == "exact"
    assert p == pytest.approx(scipy.stats.mannwhitneyu(x, y, method="exact").pvalue, rel=1e-9)


def test_labelling_counts_in_machine_integers_equal_the_python_integer_counts():
    """Up to 64 values the subset-sum counts run in int64 (no count exceeds C(n, n // 2) <
    2^62), beyond that in Python integers; both give the same counts, ties included, and they
    total C(n, k). At 70 values only Python integers hold C(70, 35) ~ 1.1e20."""
    rng = np.random.default_rng(8)
    for n, k in ((12, 5), (40, 17), (64, 32)):
        z = np.round(rng.normal(size=n), 1)  # ties
        r = np.sign(z[:, None] - z[None, :]).astype(np.int64).sum(axis=1)
        fast, off_fast = stats._labelling_counts(r, k)
        slow, off_slow = stats._labelling_counts(r, k, dtype=object)
        assert fast.dtype == np.int64 and off_fast == off_slow
        assert [int(c) for c in fast] == list(slow)
        assert sum(int(c) for c in fast) == math.comb(n, k)
    z = rng.normal(size=70)
    r = np.sign(z[:, None] - z[None, :]).astype(np.int64).sum(axis=1)
    counts, _ = stats._labelling_counts(r, 35)
    assert counts.dtype == object and sum(counts) == math.comb(70, 35)


# --------------------------------------------------------------------------------------------
# Newcombe's score interval of Cliff's delta


def _score_roots_by_grid(x, y, z=1.959963984540054):
    """The same equation solved independently: sign changes of (theta - theta_hat)^2 -
    z^2 V(theta) on a fine grid, V written out from Hanley and McNeil's Q1, Q2 with both group
    sizes set to N = (m + n) / 2 (not from the simplified bracket the module uses)."""
    m, n = len(x), len(y)
    signs = np.sign(np.subtract.outer(np.asarray(x, float), np.asarray(y, float)))
    theta_hat = (signs.mean() + 1) / 2
    big_n = (m + n) / 2
    t = np.linspace(1e-9, 1 - 1e-9, 2_000_001)
    q1, q2 = t / (2 - t), 2 * t**2 / (1 + t)
    v = (t * (1 - t) + (big_n - 1) * (q1 - t**2) + (big_n - 1) * (q2 - t**2)) / (m * n)
    f = (t - theta_hat) ** 2 - z**2 * v
    inside = f <= 0
    return 2 * t[inside].min() - 1, 2 * t[inside].max() - 1


@pytest.mark.parametrize("x,y", [([3.0, 4.0], [1.0, 2.0]), ([5.0, 6.0, 7.0], [1.0, 2.0, 3.0, 4.0]),
                                 ([1.0, 3.0, 5.0, 7.0, 9.0, 11.0], [2.0, 4, 6, 8, 10, 12]),
                                 ([1.0, 2.0, 2.0, 5.0], [2.0, 3.0, 0.5])])
def test_score_interval_solves_newcombes_equation(x, y):
    # Grid step 5e-7 in theta, so the two solutions agree to 1e-6 in delta.
    lo, hi = stats.cliffs_delta_score_interval(x, y)
    glo, ghi = _score_roots_by_grid(x, y)
    assert lo == pytest.approx(glo, abs=1e-6) and hi == pytest.approx(ghi, abs=1e-6)
    # Swapping the preparations mirrors the interval.
    mlo, mhi = stats.cliffs_delta_score_interval(y, x)
    assert (mlo, mhi) == pytest.approx((-hi, -lo), abs=1e-12)


def test_score_interval_does_not_collapse_where_the_bootstrap_does():
    # Two separated crops per preparation: the bootstrap is the point -1; the score interval
    # holds 0, as the exact two-sided p-value of 1/3 says it must.
    chem, hpf = [1.0, 2.0], [3.0, 4.0]
    lo, hi, _ = stats.cliffs_delta_interval(chem, hpf)
    assert lo == hi == -1.0
    slo, shi = stats.cliffs_delta_score_interval(chem, hpf)
    assert slo == -1.0 and 0.0 < shi < 1.0
    assert math.isnan(stats.cliffs_delta_score_interval([1.0], [2.0, 3.0])[0])


@pytest.mark.parametrize("m,n", [(6, 6), (4, 4)])
def test_score_interval_covers_the_true_delta_at_its_level(m, n):
    """Coverage by simulation: normal samples a shift of 1 SD apart, true delta =
    2 Phi(1 / sqrt 2) - 1 = 0.5205. 2000 replicates give a Monte Carlo SE of 0.005 at 95 %.
    The bound [0.935, 0.975] runs from the nominal 0.95 less 3 SE (an interval that covers
    less than that undercovers) to the measured 0.958 (both sizes; the score interval is a
    little conservative at these n) plus 3 SE. The percentile bootstrap covers about 0.87 and
    0.82 here (printed)."""
    from scipy.stats import norm

    rng = np.random.default_rng(20261213)
    true = 2 * norm.cdf(1 / math.sqrt(2)) - 1
    hits = boot_hits = 0
    for k in range(2000):
        x, y = rng.normal(1.0, 1.0, m), rng.normal(0.0, 1.0, n)
        lo, hi = stats.cliffs_delta_score_interval(x, y)
        hits += lo <= true <= hi
        if k < 300:
            blo, bhi, _ = stats.cliffs_delta_interval(x, y)
            boot_hits += blo <= true <= bhi
    print(f"\nm = {m}, n = {n}: score coverage {hits / 2000:.3f}, bootstrap {boot_hits / 300:.3f}")
    assert 0.935 <= hits / 2000 <= 0.975


def test_three_separated_crops_against_four_as_the_pages_say():
    """Methods, Results and the paper say: three Chemical crops all above four HPF crops give
    delta = 1, a score interval that excludes zero, and an exact two-sided p of 2/35 (the two
    complete separations out of C(7, 3) = 35 equally likely labellings)."""
    chem, hpf = [5.0, 6.0, 7.0], [1.0, 2.0, 3.0, 4.0]
    assert stats.cliffs_delta(chem, hpf) == 1.0
    lo, hi = stats.cliffs_delta_score_interval(chem, hpf)
    assert 0.0 < lo < 1.0 and hi == 1.0
    p, _ = stats.mann_whitney_p(chem, hpf)
    assert p == pytest.approx(2 / math.comb(7, 3), rel=1e-12)
    assert 0.05 < p < 0.06


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_a_small_groups_median_interval_stays_inside_its_range(n):
    """The pages say a median's percentile-bootstrap interval never leaves [min, max] of the n
    crops, so it covers the true median at most as often as that range does, 1 - 2^(1-n) (the
    median lies outside the range only if all n values fall on one side of it). Checked here on
    the interval itself; the coverages the pages print are checked against the binomial law in
    test_site_units (test_the_bootstrap_coverage_sentence_follows_the_confidence_level)."""
    from sitegen.suite_stats import median_interval

    rng = np.random.default_rng(n)
    for _ in range(20):
        x = rng.normal(size=n)
        _, lo, hi, _ = median_interval(x)
        assert x.min() <= lo <= hi <= x.max()


@pytest.mark.parametrize("value,flagged", [(1.71, True), (1.69, False), (0.59, True),
                                           (0.61, False)])
@pytest.mark.parametrize("column", ["abs_curvature_p50_nm-1", "abs_deviation_p50_nm"])
def test_outlier_thresholds_are_specs_1_7_and_0_6(value, flagged, column):
    """SPEC: flagged above 1.7x or below 0.6x the group median. A group of three crops at 1, 1 and
    ``value`` has median 1, so the third crop's ratio is ``value`` itself: just either side of
    each threshold, in each of the two measures (the published data leave 1.27-2.35 empty, so
    they cannot pin the upper one)."""
    rows = []
    for i, v in enumerate([1.0, 1.0, value]):
        row = {"crop": f"crop{i}", "tissue": "Liver", "prep": stats.PREP_CHEMICAL,
               "region_group": "A"}
        for c in SUMMARY_COLUMNS:
            row[c] = 1.0
        row[column] = v
        rows.append(row)
    found = stats.outliers(pd.DataFrame(rows))
    assert list(found["crop"]) == (["crop2"] if flagged else [])


def _one_group(column, values):
    """One (Liver, A, Chemical) group whose crops differ only in ``column``."""
    rows = []
    for i, v in enumerate(values):
        row = {"crop": f"crop{i}", "tissue": "Liver", "prep": stats.PREP_CHEMICAL,
               "region_group": "A"}
        row.update({c: 1.0 for c in SUMMARY_COLUMNS})
        row[column] = v
        rows.append(row)
    return pd.DataFrame(rows)


def test_a_missing_value_neither_joins_the_outlier_median_nor_counts_towards_n():
    """SPEC: groups of one or two are not screened. Three crops whose |H| is missing for one are
    two values of |H|: not screened on |H| (the crop at 0.001 against 0.004 would be flagged at
    a median of 0.0025). A fourth crop at 0.004 makes three values, median 0.004 (type 6 of
    0.001, 0.004, 0.004), so 0.001 is 0.25x it: flagged, and the sentence says n=3. |d| is
    screened on all four crops throughout."""
    def group(h_values):
        return _one_group("abs_curvature_p50_nm-1", h_values)

    assert stats.outliers(group([0.001, 0.004, float("nan")])).empty
    found = stats.outliers(group([0.001, 0.004, float("nan"), 0.004]))
    assert list(found["crop"]) == ["crop0"] and found["channel"].tolist() == ["H"]
    assert "0.25\u00d7 the A Chemical median (0.0040, n=3)" in found["reason"].iloc[0]
    assert found["group_n"].tolist() == [4]


def test_a_missing_protrusion_is_screened_on_its_own_count_too():
    """The mirror of the |H| case for |d|: two values of |d| are not screened, three are, and
    the |d| sentence gives the |d| count while |H| (all four present) is screened on four."""
    def group(d_values):
        return _one_group("abs_deviation_p50_nm", d_values)

    assert stats.outliers(group([1.0, 4.0, float("nan")])).empty
    found = stats.outliers(group([1.0, 4.0, float("nan"), 4.0]))
    assert list(found["crop"]) == ["crop0"] and found["channel"].tolist() == ["d"]
    assert "n=3)" in found["reason"].iloc[0]


def test_channel_concordance_is_spearmans_rho_of_the_two_medians():
    # Perfectly monotone: +1; reversed: -1; by hand otherwise (Pearson of the ranks, no ties).
    h = [0.001, 0.002, 0.003, 0.004, 0.005]
    frame = pd.DataFrame({"abs_curvature_p50_nm-1": h, "abs_deviation_p50_nm": [1, 2, 3, 4, 5]})
    assert stats.channel_concordance(frame) == (pytest.approx(1.0), 5)
    frame["abs_deviation_p50_nm"] = [5, 4, 3, 2, 1]
    assert stats.channel_concordance(frame)[0] == pytest.approx(-1.0)
    frame["abs_deviation_p50_nm"] = [2, 1, 4, 5, 3]          # ranks 2 1 4 5 3
    d2 = sum((a - b) ** 2 for a, b in zip([1, 2, 3, 4, 5], [2, 1, 4, 5, 3]))
    assert stats.channel_concordance(frame)[0] == pytest.approx(1 - 6 * d2 / (5 * (25 - 1)))
    # A crop without a value is left out; fewer than three crops give no correlation.
    frame.loc[0, "abs_deviation_p50_nm"] = float("nan")
    assert stats.channel_concordance(frame)[1] == 4
    assert math.isnan(stats.channel_concordance(frame.iloc[:3])[0])


def test_gap_at_floor_counts_medians_of_exactly_one_working_voxel():
    frame = pd.DataFrame({"tissue": ["Cortex"] * 4 + ["Liver"] * 2,
                          "prep": [stats.PREP_CHEMICAL] * 3 + [stats.PREP_HPF] * 3,
                          "gap_p50_nm": [16.0, 16.0, 22.627, float("nan"), 16.0, 32.0]})
    out = stats.gap_at_floor(frame, 16.0)
    assert out.to_dict("records") == [
        {"tissue": "Cortex", "prep": stats.PREP_CHEMICAL, "n_with_gap": 3, "at_floor": 2},
        {"tissue": "Cortex", "prep": stats.PREP_HPF, "n_with_gap": 0, "at_floor": 0},
        {"tissue": "Liver", "prep": stats.PREP_HPF, "n_with_gap": 2, "at_floor": 1}]
