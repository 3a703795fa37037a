"""Statistics of the wider metric suite (SPEC section 2): Chemical vs Rapid HPF, per metric.

For every metric of :func:`stats_metrics` (:data:`STATS_METRICS` at the study's roughness scales and
contact thresholds) whose per-crop table is in the store, and every tissue
and every region group with at least :data:`MIN_N` crops of each prep that have a value, one row in the study's
``stats_native.csv`` schema:

- the median of each prep, with a 95% percentile-bootstrap interval;
- the difference of the medians (Chemical - HPF), with its interval (the two preps resampled
  independently);
- the Mann-Whitney U of the Chemical crops (pairs where Chemical is higher, ties 1/2) and the
  two-sided p-value (:func:`sitegen.stats.mann_whitney_p`, exact permutation);
- Cliff's delta 2U/(n_chem n_hpf) - 1, and a direction: ``approx`` when |delta| is below
  :data:`NEGLIGIBLE_DELTA` (0.147, the conventional "negligible" bound, which reproduces every
  direction of the study's table), else ``Chem>HPF`` or ``HPF>Chem``.

The bootstrap law of a median is computed exactly, not sampled: a resample's median is one or
the mean of two order statistics, whose joint law follows from binomial counts
(:func:`_median_position_law`), with integer weights summing to n^n. The intervals therefore have
no Monte Carlo error and need no seed, for any n. Their ends are the 2.5% and 97.5% quantiles
(inverse of the distribution function) of the resampled medians, or of the difference of two
independent resampled medians.

The consilience table (:func:`consilience`) sets Metric 5 (the Voronoi gap, all appositions of a
crop) beside Metric 8 (the contact gap g of one cell's patch) per region group.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections import Counter
from fractions import Fraction
from typing import Iterable, Mapping

import numpy as np
import pandas as pd

from sitegen.stats import (CONFIDENCE, PREP_CHEMICAL, PREP_HPF, _finite_sorted, bh_q_values,
                           cliffs_delta, mann_whitney_p)

__all__ = ["STATS_METRICS", "MIN_N", "NEGLIGIBLE_DELTA", "median_interval",
           "median_difference_interval", "suite_stats", "consilience", "STATS_COLUMNS",
           "CONSILIENCE_COLUMNS", "stats_metrics", "metrics_of_tables", "display_label",
           "ROUGHNESS_PREFIX", "CONTACT_PREFIX", "TESTED_CONTACT_NM", "scale_of", "scales_in"]

#: The columns of the measures whose parameter is configured: the roughness at each scale of
#: ``[suite] roughness_scales_nm`` and the share of Voronoi faces under each threshold of
#: ``[suite] contact_thresholds_nm`` (``roughness_rms_nm_p30``, ``contact_fractions_p40``).
ROUGHNESS_PREFIX = "roughness_rms_nm_p"
CONTACT_PREFIX = "contact_fractions_p"
#: The contact thresholds whose shares the study tests (of its five, 20 to 320 nm).
TESTED_CONTACT_NM = (40.0, 80.0)

#: (metric table, column, label) of every statistic at the study's scales and thresholds, in
#: its order (:func:`stats_metrics` gives them at others). The table is the per-crop suite
#: table ``<scope>_<metric>``.
_STUDY_METRICS: tuple[tuple[str, str, str], ...] = (
    ("volume_fraction", "ecs_fraction", "ECS frac"),
    ("volume_fraction", "cell_fraction", "cell frac"),
    ("ecs_width", "narrow_percentiles_nm_p25", "width p25 nm"),
    ("ecs_width", "narrow_percentiles_nm_p50", "width p50 nm"),
    ("ecs_width", "narrow_percentiles_nm_p75", "width p75 nm"),
    ("ecs_width", "narrow_fraction", "frac <200nm"),
    ("voronoi_gap", "percentiles_nm_p25", "gap p25 nm"),
    ("voronoi_gap", "percentiles_nm_p50", "gap p50 nm"),
    ("voronoi_gap", "percentiles_nm_p75", "gap p75 nm"),
    ("voronoi_gap", "contact_fractions_p40", "contact<40nm"),
    ("voronoi_gap", "contact_fractions_p80", "contact<80nm"),
    ("sa_v", "sa_v_ecs_per_nm", "SA:V /nm"),
    ("sa_v", "cell_density_per_um3", "cells/um3"),
    ("topology", "fraction_convex", "frac convex"),
    ("topology", "fraction_concave", "frac concave"),
    ("topology", "fraction_flat", "frac flat"),
    ("topology", "curvature_std_per_nm", "|H| std /nm"),
    ("topology", "roughness_rms_nm_p30", "rough 30nm"),
    ("topology", "roughness_rms_nm_p60", "rough 60nm"),
    ("topology", "roughness_rms_nm_p120", "rough 120nm"),
    ("topology", "protrusion_density_per_um2", "prot/um2"),
    ("topology", "indentation_density_per_um2", "ind/um2"),
)


def scale_of(column: str, prefix: str) -> float | None:
    """The scale or threshold (nm) a column of ``prefix`` is measured at, None for another
    column: ``roughness_rms_nm_p40.5`` -> 40.5 (the suite writes it with ``:g``)."""
    if not column.startswith(prefix):
        return None
    try:
        value = float(column[len(prefix):])
    except ValueError:
        return None
    return value if math.isfinite(value) and f"{value:g}" == column[len(prefix):] else None


def scales_in(columns: Iterable[object], prefix: str) -> list[float]:
    """The scales or thresholds (nm) that ``columns`` hold a ``prefix`` column of, ascending."""
    return sorted({v for c in columns if (v := scale_of(str(c), prefix)) is not None})


def stats_metrics(scales: Iterable[float] = (30.0, 60.0, 120.0),
                  thresholds: Iterable[float] = (20.0, 40.0, 80.0, 160.0, 320.0),
                  ) -> tuple[tuple[str, str, str], ...]:
    """The measures the statistics test, at the suite's configured ``scales`` (roughness) and
    ``thresholds`` (contact shares), in the study's order: at its own values, its 22.

    The roughness is tested at every scale, as the study tests it at each of its three. The
    contact shares are tested under :data:`TESTED_CONTACT_NM` (40 and 80 nm), the two of its
    five thresholds the study tests, where the thresholds hold them; thresholds that hold
    neither are all tested (a build that chose its own has no study's choice to follow).
    """
    scales = sorted({float(v) for v in scales})
    thresholds = sorted({float(v) for v in thresholds})
    tested = [t for t in thresholds if t in TESTED_CONTACT_NM] or thresholds
    out: list[tuple[str, str, str]] = []
    for metric, column, label in _STUDY_METRICS:
        if column.startswith(CONTACT_PREFIX):
            if column == f"{CONTACT_PREFIX}{TESTED_CONTACT_NM[0]:g}":
                out += [(metric, f"{CONTACT_PREFIX}{t:g}", f"contact<{t:g}nm") for t in tested]
        elif column.startswith(ROUGHNESS_PREFIX):
            if column == f"{ROUGHNESS_PREFIX}30":
                out += [(metric, f"{ROUGHNESS_PREFIX}{v:g}", f"rough {v:g}nm") for v in scales]
        else:
            out.append((metric, column, label))
    return tuple(out)


#: The statistics at the study's scales and thresholds (the defaults of ``[suite]``).
STATS_METRICS: tuple[tuple[str, str, str], ...] = stats_metrics()


def metrics_of_tables(tables: Mapping[str, pd.DataFrame], scope: str) -> tuple[
        tuple[str, str, str], ...]:
    """:func:`stats_metrics` at the scales and thresholds a store's per-crop tables were
    measured at, read from their columns (a store of the study's own tables holds its values);
    the defaults where a table is absent."""
    def found(metric: str, prefix: str) -> list[float] | None:
        frame = tables.get(f"{scope}_{metric}")
        if frame is None:
            return None
        return scales_in(frame.columns, prefix) or None

    scales = found("topology", ROUGHNESS_PREFIX)
    thresholds = found("voronoi_gap", CONTACT_PREFIX)
    return stats_metrics(*([scales] if scales else []),
                         **({"thresholds": thresholds} if thresholds else {}))

#: What the pages and the paper print for each measure (by its column): the study's labels
#: ("width p25 nm", "prot/um2") stay in the tables as their keys, but do not say that the width
#: is the narrow ECS's half-width or that "gap" is the Voronoi gap of Metric 5.
DISPLAY_LABELS: dict[str, str] = {
    "ecs_fraction": "ECS volume fraction",
    "cell_fraction": "cell volume fraction",
    "narrow_percentiles_nm_p25": "narrow ECS half-width, p25 (nm)",
    "narrow_percentiles_nm_p50": "narrow ECS half-width, p50 (nm)",
    "narrow_percentiles_nm_p75": "narrow ECS half-width, p75 (nm)",
    "narrow_fraction": "share of ECS voxels of half-width under 200 nm",
    "percentiles_nm_p25": "Voronoi gap (Metric 5), p25 (nm)",
    "percentiles_nm_p50": "Voronoi gap (Metric 5), p50 (nm)",
    "percentiles_nm_p75": "Voronoi gap (Metric 5), p75 (nm)",
    "contact_fractions_p40": "share of Voronoi faces under 40 nm",
    "contact_fractions_p80": "share of Voronoi faces under 80 nm",
    "sa_v_ecs_per_nm": "ECS-facing surface / cell volume (1/nm)",
    "cell_density_per_um3": "cells per µm³",
    # All cells' membrane, cut at [suite] flat_curvature_per_nm: not Metric 8's frac_convex
    # (one cell's patch, H > 0), which the Results page shows too.
    "fraction_convex": "convex share, all cells (H > flat cut)",
    "fraction_concave": "concave share, all cells (H < -flat cut)",
    "fraction_flat": "flat share, all cells (|H| <= flat cut)",
    "curvature_std_per_nm": "SD of |H| (1/nm)",
    "protrusion_density_per_um2": "protrusions per µm²",
    "indentation_density_per_um2": "indentations per µm²",
}


def display_label(column: str, label: str | None = None) -> str:
    """What the pages and the paper print for the measure of ``column``
    (:data:`DISPLAY_LABELS`, and the roughness and contact shares at any scale or threshold);
    ``label`` (the study's), or the column, for any other."""
    if column in DISPLAY_LABELS:
        return DISPLAY_LABELS[column]
    scale = scale_of(column, ROUGHNESS_PREFIX)
    if scale is not None:
        return f"roughness at {scale:g} nm (nm)"
    threshold = scale_of(column, CONTACT_PREFIX)
    if threshold is not None:
        return f"share of Voronoi faces under {threshold:g} nm"
    return column if label is None else label

#: Fewest crops of each prep for a group to get a row (a median of one crop has no interval).
MIN_N = 2
#: |Cliff's delta| below this reads 'approx' (Romano et al. 2006's "negligible").
NEGLIGIBLE_DELTA = 0.147

STATS_COLUMNS = ("metric", "column", "label", "group_type", "group_value", "n_chem", "n_hpf",
                 "chem_median", "chem_ci_lo", "chem_ci_hi", "hpf_median", "hpf_ci_lo",
                 "hpf_ci_hi", "diff_median", "diff_ci_lo", "diff_ci_hi", "mw_u", "mw_p",
                 "cliff_delta", "direction", "ci_method", "p_method", "mw_q")

CONSILIENCE_COLUMNS = ("tissue", "region_group", "n_chem", "n_hpf", "m5_chem_nm", "m5_hpf_nm",
                       "m8_chem_nm", "m8_hpf_nm", "m5_over_m8_chem", "m5_over_m8_hpf",
                       "m5_delta", "m8_delta", "agree")


def _alpha(confidence: float) -> Fraction:
    return Fraction(1 - Fraction(confidence).limit_denominator(10**6)) / 2


@functools.lru_cache(maxsize=None)
def _median_position_law(n: int) -> tuple[tuple[int, int, int], ...]:
    """The exact bootstrap law of the median of n sorted values, by positions.

    A resample draws n positions uniformly with replacement; N(t), the draws at positions <= t,
    is Binomial(n, t/n). For odd n = 2m - 1 the median is the order statistic X(m), and
    P(X(m) <= a) = P(N(a) >= m). For even n = 2m it is (X(m) + X(m+1)) / 2, and for a <= b
    P(X(m) <= a, X(m+1) > b) = P(N(a) = m, no draw in (a, b]) = C(2m, m) (a/n)^m ((n-b)/n)^m,
    so P(X(m) <= a, X(m+1) <= b) follows, and the joint law is its second difference.

    Returns ``(a, b, weight)`` triples (1-based positions of the two middle order statistics,
    a = b for odd n) with integer weights summing to n^n: exact, whatever n.
    """
    total = n ** n

    def at_least(k: int, t: int) -> int:
        # n^n P(N(t) >= k), N(t) ~ Binomial(n, t/n): sum_j C(n, j) t^j (n - t)^(n - j).
        return sum(math.comb(n, j) * t ** j * (n - t) ** (n - j) for j in range(k, n + 1))

    if n % 2:
        m = (n + 1) // 2
        cdf = [at_least(m, t) for t in range(n + 1)]
        return tuple((a, a, cdf[a] - cdf[a - 1]) for a in range(1, n + 1) if cdf[a] > cdf[a - 1])
    m = n // 2
    f_m = [at_least(m, t) for t in range(n + 1)]
    f_m1 = [at_least(m + 1, t) for t in range(n + 1)]
    both = math.comb(2 * m, m)

    def joint(a: int, b: int) -> int:
        # n^n P(X(m) <= a, X(m+1) <= b).
        if a <= 0 or b <= 0:
            return 0
        if a <= b:
            return f_m[a] - both * a ** m * (n - b) ** m
        return f_m1[b]

    out = []
    for a in range(1, n + 1):
        for b in range(a, n + 1):
            w = joint(a, b) - joint(a - 1, b) - joint(a, b - 1) + joint(a - 1, b - 1)
            if w:
                out.append((a, b, w))
    assert sum(w for _, _, w in out) == total
    return tuple(out)


def _median_distribution(x: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """Values and exact integer weights of the bootstrap distribution of the median of ``x``
    (sorted), merged over equal values."""
    law = _median_position_law(x.size)
    merged: dict[float, int] = {}
    for a, b, w in law:
        v = float((x[a - 1] + x[b - 1]) / 2.0)
        merged[v] = merged.get(v, 0) + w
    values = sorted(merged)
    return np.array(values), [merged[v] for v in values]


def _quantiles(values: np.ndarray, weights: list[int], confidence: float) -> tuple[float, float]:
    """The alpha and 1 - alpha quantiles (inverse of the distribution function) of a discrete
    law with exact integer weights, ``values`` sorted."""
    alpha = _alpha(confidence)
    total = sum(weights)
    cum = list(itertools.accumulate(weights))

    def inverse_cdf(p: Fraction) -> float:
        # Smallest value whose cumulative weight reaches p * total, in exact integers.
        for v, c in zip(values, cum):
            if c * p.denominator >= p.numerator * total:
                return float(v)
        return float(values[-1])

    return inverse_cdf(alpha), inverse_cdf(1 - alpha)


def median_interval(values: Iterable[float], *, confidence: float = CONFIDENCE,
                    label: str = "") -> tuple[float, float, float, str]:
    """Median of ``values`` (finite ones) and its percentile-bootstrap interval.

    Returns (median, lo, hi, method); NaN interval with fewer than 2 values.
    """
    x = _finite_sorted(values)
    if x.size == 0:
        return math.nan, math.nan, math.nan, "none (empty)"
    med = float(np.median(x))
    if x.size < 2:
        return med, math.nan, math.nan, "none (n < 2)"
    v, w = _median_distribution(x)
    lo, hi = _quantiles(v, w, confidence)
    return med, lo, hi, "exact bootstrap"


def median_difference_interval(x: Iterable[float], y: Iterable[float], *,
                               confidence: float = CONFIDENCE,
                               label: str = "") -> tuple[float, float, float, str]:
    """median(x) - median(y) and the percentile-bootstrap interval of that difference."""
    a, b = _finite_sorted(x), _finite_sorted(y)
    if a.size == 0 or b.size == 0:
        return math.nan, math.nan, math.nan, "none (empty)"
    diff = float(np.median(a) - np.median(b))
    if a.size < 2 or b.size < 2:
        return diff, math.nan, math.nan, "none (n < 2)"
    va, wa = _median_distribution(a)
    vb, wb = _median_distribution(b)
    alpha = _alpha(confidence)
    lo, hi = (_difference_quantile(va, wa, vb, wb, p) for p in (alpha, 1 - alpha))
    return diff, lo, hi, "exact bootstrap"


def _difference_quantile(va: np.ndarray, wa: list[int], vb: np.ndarray, wb: list[int],
                         p: Fraction) -> float:
    """The p-quantile (inverse distribution function) of X - Y for independent discrete X and Y
    with sorted values ``va``, ``vb`` and exact integer weights: the smallest difference
    x_i - y_j (in floating point, as it is printed) whose cumulative weight reaches p.

    The law of X - Y has up to len(va) len(vb) atoms (O(n^4) for medians of n crops); rather than
    tabulating it, the atoms are sorted as floats and bisected, each step weighing the pairs at or
    below a candidate exactly: row i of the difference matrix falls as y_j rises, so its pairs at
    or below d are a suffix of the row, weighed by w_i times a suffix sum of ``wb``.
    """
    diffs = va[:, None] - vb[None, :]
    suffix_b = list(itertools.accumulate(reversed(wb), initial=0))[::-1]  # suffix_b[k] = sum wb[k:]
    n_b = len(vb)
    need = p.numerator * (sum(wa) * sum(wb))

    def reaches(d: float) -> bool:
        below = np.count_nonzero(diffs <= d, axis=1)
        weight = sum(w * suffix_b[n_b - int(c)] for w, c in zip(wa, below) if c)
        return weight * p.denominator >= need

    atoms = np.unique(diffs)
    lo, hi = 0, len(atoms) - 1  # the answer is atoms[hi]: the last atom reaches every p <= 1
    while lo < hi:
        mid = (lo + hi) // 2
        if reaches(float(atoms[mid])):
            hi = mid
        else:
            lo = mid + 1
    return float(atoms[hi])


def _mann_whitney_u(x: np.ndarray, y: np.ndarray) -> float:
    signs = np.sign(x[:, None] - y[None, :])
    return float(np.count_nonzero(signs > 0) + 0.5 * np.count_nonzero(signs == 0))


def _direction(delta: float) -> str:
    if not math.isfinite(delta):
        return ""
    if abs(delta) < NEGLIGIBLE_DELTA:
        return "approx"
    return "Chem>HPF" if delta > 0 else "HPF>Chem"


def region_group_names(pairs) -> dict[tuple[str, str], str]:
    """The name the statistics give each (region, tissue) pair of ``pairs``: the region's own,
    or "region (Tissue)" where two tissues share it (see :func:`_groups`)."""
    pairs = set(pairs)
    tissues_of = Counter(r for r, _ in pairs)
    return {(r, t): f"{r} ({t})" if tissues_of[r] > 1 else r for r, t in pairs}


def _groups(df: pd.DataFrame) -> list[tuple[str, str, pd.Series]]:
    """(group_type, group_value, rows) of every group holding both preps with MIN_N crops each:
    tissues by name, then region groups by tissue and then by name, as Metric 8's tables
    order them.

    A region group is a (tissue, region_group) pair, as Metric 8's tables key it: two tissues
    may each have a region of one name, and their crops are not pooled. Such a shared name is
    given with its tissue, "lateral (Kidney)"; a name of one tissue alone (the study's case) is
    given as it is."""
    tissue = df["tissue"].fillna("").astype(str)
    region = df["region_group"].fillna("").astype(str)
    keys = [("tissue", t, tissue == t) for t in sorted(set(tissue) - {""})]
    pairs = sorted({(r, t) for r, t in zip(region, tissue) if r}, key=lambda rt: (rt[1], rt[0]))
    names = region_group_names(pairs)
    for r, t in pairs:
        keys.append(("region_group", names[r, t], (region == r) & (tissue == t)))
    out = []
    for group_type, value, hit in keys:
        n = df.loc[hit, "prep"].value_counts()
        if n.get(PREP_CHEMICAL, 0) >= MIN_N and n.get(PREP_HPF, 0) >= MIN_N:
            out.append((group_type, value, hit))
    return out


def _row(metric: str, column: str, label: str, group_type: str, value: str,
         chem: np.ndarray, hpf: np.ndarray) -> dict:
    tag = f"{metric}|{column}|{group_type}|{value}"
    cm, clo, chi, method = median_interval(chem, label=tag + "|chem")
    hm, hlo, hhi, _ = median_interval(hpf, label=tag + "|hpf")
    dm, dlo, dhi, _ = median_difference_interval(chem, hpf, label=tag)
    delta = cliffs_delta(chem, hpf)
    p, p_method = mann_whitney_p(chem, hpf, label=tag)
    return {
        "metric": metric, "column": column, "label": label, "group_type": group_type,
        "group_value": value, "n_chem": int(chem.size), "n_hpf": int(hpf.size),
        "chem_median": cm, "chem_ci_lo": clo, "chem_ci_hi": chi,
        "hpf_median": hm, "hpf_ci_lo": hlo, "hpf_ci_hi": hhi,
        "diff_median": dm, "diff_ci_lo": dlo, "diff_ci_hi": dhi,
        "mw_u": _mann_whitney_u(chem, hpf) if chem.size and hpf.size else math.nan,
        "mw_p": p, "cliff_delta": delta, "direction": _direction(delta),
        "ci_method": method, "p_method": p_method,
    }


def suite_stats(tables: Mapping[str, pd.DataFrame], *, scope: str = "native") -> pd.DataFrame:
    """The Chemical-vs-HPF statistics of every suite metric at one ``scope``.

    Parameters
    ----------
    tables : mapping
        Per-crop suite tables by name (``<scope>_<metric>``), each with the columns crop, tissue,
        prep and region_group besides the metric's own.
    scope : 'native' or 'matched'

    Returns
    -------
    DataFrame
        Columns :data:`STATS_COLUMNS`, rows in the order of :func:`metrics_of_tables` (the
        measures at the scales and thresholds the tables were measured at), tissues first, then
        region groups by tissue and then by name. Empty (with the columns) when no table is present.
    """
    rows = []
    for metric, column, label in metrics_of_tables(tables, scope):
        table = tables.get(f"{scope}_{metric}")
        if table is None or column not in table.columns or table.empty:
            continue
        values = pd.to_numeric(table[column], errors="coerce")
        for group_type, value, hit in _groups(table):
            chem = _finite_sorted(values[hit & (table["prep"] == PREP_CHEMICAL)].to_numpy(float))
            hpf = _finite_sorted(values[hit & (table["prep"] == PREP_HPF)].to_numpy(float))
            if chem.size < MIN_N or hpf.size < MIN_N:
                # Too few crops with a value (e.g. no membrane far enough from the faces for
                # the 200 nm scale): the group has no row for this column.
                continue
            rows.append(_row(metric, column, label, group_type, value, chem, hpf))
    out = pd.DataFrame(rows, columns=list(STATS_COLUMNS))
    # Some two hundred tests per scope: the q-value says which differences survive a
    # false-discovery rate, over the whole table (scipy's Benjamini-Hochberg).
    out["mw_q"] = bh_q_values(out["mw_p"])
    return out


def consilience(voronoi: pd.DataFrame | None, per_crop: pd.DataFrame) -> pd.DataFrame:
    """Metric 5 beside Metric 8, per region group holding both preps.

    Metric 5 is each crop's median Voronoi gap (``percentiles_nm_p50`` of the Voronoi table
    given: the build gives the resolution-matched one, see below), Metric 8 each crop's median
    contact gap (``gap_p50_nm`` of the per-crop table). Only
    crops with both values are used, so the two metrics are compared on the same crops and
    ``n_chem`` / ``n_hpf`` count exactly those. Per (tissue, region group) with both preps: the
    median over the crops of each prep, their ratio Metric 5 / Metric 8 per prep, Cliff's delta
    Chemical vs HPF of each metric, and ``agree``: whether the two deltas get the same direction
    label ('approx' below 0.147 in absolute value, else 'Chem>HPF' or 'HPF>Chem'), so +0.15
    against +0.14 does not agree and two negligible deltas do; NA when a delta is undefined or a
    preparation holds fewer than ``MIN_N`` crops (one crop a side gives delta +-1 by
    construction). Metric 8 is read on one working grid (16 nm) for every crop; Metric 5 at the
    matched voxel (8 nm), since at its native voxel its floor of three voxels and its one voxel
    too many scale with the voxel, and the two preparations of a tissue were often imaged at
    different voxels (the study's Kidney: Chemical at 4 nm, HPF at 8 nm), so that a native
    comparison would read the voxel sizes.
    """
    empty = pd.DataFrame(columns=list(CONSILIENCE_COLUMNS))
    if voronoi is None or voronoi.empty or "gap_p50_nm" not in per_crop.columns:
        return empty
    m5 = voronoi.set_index("crop")["percentiles_nm_p50"]
    df = per_crop[["crop", "tissue", "region_group", "prep", "gap_p50_nm"]].copy()
    df["m5"] = df["crop"].map(m5)
    df["region_group"] = df["region_group"].fillna("").astype(str)
    df = df[np.isfinite(df["m5"].astype(float)) & np.isfinite(df["gap_p50_nm"].astype(float))]
    rows = []
    keys = sorted({(t, r) for t, r in zip(df["tissue"], df["region_group"]) if r})
    for tissue, region in keys:
        sub = df[(df["tissue"] == tissue) & (df["region_group"] == region)]
        chem, hpf = sub[sub["prep"] == PREP_CHEMICAL], sub[sub["prep"] == PREP_HPF]
        if chem.empty or hpf.empty:
            continue

        def med(frame: pd.DataFrame, col: str) -> float:
            v = _finite_sorted(frame[col].to_numpy(float))
            return float(np.median(v)) if v.size else math.nan

        d5 = cliffs_delta(chem["m5"].to_numpy(float), hpf["m5"].to_numpy(float))
        d8 = cliffs_delta(chem["gap_p50_nm"].to_numpy(float), hpf["gap_p50_nm"].to_numpy(float))
        # A preparation of one crop gives a delta of +-1 by construction: shown, not judged
        # (the suite's statistics need MIN_N crops per preparation too).
        judged = min(len(chem), len(hpf)) >= MIN_N and math.isfinite(d5) and math.isfinite(d8)
        agree = _direction(d5) == _direction(d8) if judged else pd.NA
        m5c, m5h = med(chem, "m5"), med(hpf, "m5")
        m8c, m8h = med(chem, "gap_p50_nm"), med(hpf, "gap_p50_nm")
        rows.append({
            "tissue": tissue, "region_group": region,
            "n_chem": len(chem), "n_hpf": len(hpf),
            "m5_chem_nm": m5c, "m5_hpf_nm": m5h, "m8_chem_nm": m8c, "m8_hpf_nm": m8h,
            "m5_over_m8_chem": m5c / m8c if m8c else math.nan,
            "m5_over_m8_hpf": m5h / m8h if m8h else math.nan,
            "m5_delta": d5, "m8_delta": d8, "agree": agree,
        })
    return pd.DataFrame(rows, columns=list(CONSILIENCE_COLUMNS)) if rows else empty
