"""Across-crop statistics (SPEC section 2): per-crop rows in, the study's tables out.

Pure functions on a per-crop :class:`pandas.DataFrame` in the published schema
(:data:`sitegen.schema.PUBLISHED_PER_CROP_COLUMNS`); no I/O. The tables hold raw, unrounded values
and are laid out like the published study's files so that the two compare file to file; every column
is documented in :mod:`sitegen.schema`.

Conventions
-----------
Quartiles and medians
    Hyndman & Fan (1996) type 6, the convention that reproduces the study's tables to the last bit
    (numpy's ``method='weibull'``, R's ``type=6``, ``scipy.stats.mstats.mquantiles(alphap=0,
    betap=0)``); numpy's default ``linear`` (type 7) does not. For sorted values x_1..x_n and
    probability p, h = (n + 1) p, j = floor(h), g = h - j and Q(p) = (1 - g) x_j + g x_{j+1}, with
    Q = x_1 when h <= 1 and Q = x_n when h >= n. It is evaluated in exactly that form,
    (1 - g) a + g b, because numpy's ``weibull`` evaluates the same interpolation as a + g (b - a) and
    so misses the published by-tissue table in the last bit in 7 of its 126 current cells.
Missing values
    A group's ``n_crops`` counts its rows; medians and quartiles are taken over the finite values of
    each column, and are NaN when there is none.
Region groups
    A crop with an empty ``region_group`` belongs to no region group: it is neither matched nor
    screened for outliers (:attr:`Tables.ungrouped_crops` lists them). A region group is *matched*
    when it holds at least one Chemical and one Rapid HPF crop.
Row order
    Every table is sorted by its key columns, so it does not depend on the order of the input rows.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from fractions import Fraction
from itertools import combinations, combinations_with_replacement
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import pandas as pd

from sitegen.errors import StoreError
from sitegen.render.format import fmt
from sitegen.schema import METRICS, METRIC8_TABLE_COLUMNS, SUMMARY_COLUMNS, TABLE_COLUMNS

PREP_CHEMICAL = "Chemical"
PREP_HPF = "Rapid HPF"

#: Outlier screen (SPEC 2): a crop is a candidate when its |H| or |d| is above HIGH or below LOW
#: times its group median, in groups of at least MIN_N crops.
OUTLIER_HIGH = 1.7
OUTLIER_LOW = 0.6
OUTLIER_MIN_N = 3

#: Level of the Cliff's delta intervals.
CONFIDENCE = 0.95
#: Largest number of (Chemical resample, HPF resample) pairs enumerated by the exact bootstrap;
#: beyond it a Monte Carlo bootstrap with BOOTSTRAP_B draws and a fixed seed is used.
EXACT_BOOTSTRAP_MAX_PAIRS = 1_000_000
BOOTSTRAP_B = 20_000
BOOTSTRAP_SEED = 20261213

_REQUIRED = ("crop", "tissue", "prep", "region_group", *SUMMARY_COLUMNS)


# ---------------------------------------------------------------------------------------------
# Quantiles
# ---------------------------------------------------------------------------------------------

def quantile_type6(values: Iterable[float], p: float) -> float:
    """Hyndman-Fan type 6 quantile of the finite ``values`` at probability ``p``.

    Parameters
    ----------
    values : iterable of float
        Sample; NaN and infinite entries are ignored.
    p : float
        Probability in [0, 1].

    Returns
    -------
    float
        Q(p) = (1 - g) x_j + g x_{j+1} with h = (n + 1) p, j = floor(h), g = h - j (1-based
        order statistics), clamped to the extreme order statistics; NaN for an empty sample.
    """
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"Invalid probability {p!r}. Should be in [0, 1].")
    x = np.sort(np.asarray(list(values) if not isinstance(values, np.ndarray) else values,
                           dtype=float))
    x = x[np.isfinite(x)]
    n = x.size
    if n == 0:
        return math.nan
    h = (n + 1) * p
    if h <= 1.0:
        return float(x[0])
    if h >= n:
        return float(x[-1])
    j = math.floor(h)
    g = h - j
    if g == 0.0:
        return float(x[j - 1])
    return float((1.0 - g) * x[j - 1] + g * x[j])


def summarize(values: Iterable[float]) -> tuple[float, float, float]:
    """Median, first and third quartile (type 6) of the finite ``values``; NaNs when empty."""
    x = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=float)
    return quantile_type6(x, 0.5), quantile_type6(x, 0.25), quantile_type6(x, 0.75)


def _ratio(num: float, den: float) -> float:
    """num / den, NaN where it is undefined (missing value, zero or non-finite denominator)."""
    if not (math.isfinite(num) and math.isfinite(den)) or den == 0.0:
        return math.nan
    return num / den


# ---------------------------------------------------------------------------------------------
# Input checks and grouping
# ---------------------------------------------------------------------------------------------

def _checked(per_crop: pd.DataFrame) -> pd.DataFrame:
    """A copy with the columns the statistics need, labels as plain strings, values as floats."""
    missing = [c for c in _REQUIRED if c not in per_crop.columns]
    if missing:
        raise StoreError(f"per-crop table: missing column {missing[0]!r} "
                         f"(the statistics need {', '.join(_REQUIRED)})")
    df = per_crop.copy()
    for col in ("crop", "tissue", "prep", "region_group"):
        # A missing region group may arrive as NaN, None or pd.NA; it means "no group".
        df[col] = ["" if pd.isna(v) else str(v).strip() for v in df[col]]
    duplicated = df["crop"][df["crop"].duplicated()]
    if len(duplicated):
        raise StoreError(f"per-crop table: column 'crop': duplicate crop {duplicated.iloc[0]!r}")
    for col in SUMMARY_COLUMNS:
        try:
            df[col] = pd.to_numeric(df[col], errors="raise").astype(float)
        except (TypeError, ValueError) as exc:
            raise StoreError(f"per-crop table: column {col!r}: not numeric ({exc})") from None
    return df


def _summary_row(group: pd.DataFrame) -> dict[str, float | int]:
    row: dict[str, float | int] = {"n_crops": int(len(group))}
    for col in SUMMARY_COLUMNS:
        med, lo, hi = summarize(group[col].to_numpy(dtype=float))
        row[f"{col}_median"] = med
        row[f"{col}_iqr_lo"] = lo
        row[f"{col}_iqr_hi"] = hi
    return row


def _frame(rows: list[dict], table: str) -> pd.DataFrame:
    columns = list(TABLE_COLUMNS[table])
    df = pd.DataFrame(rows, columns=columns)
    for name, col in TABLE_COLUMNS[table].items():
        if col.dtype == "int":
            df[name] = df[name].astype("int64")
        elif col.dtype == "float":
            df[name] = df[name].astype("float64")
        elif col.dtype == "bool":
            df[name] = df[name].astype(bool)
        else:
            df[name] = df[name].astype(str)
    return df.reset_index(drop=True)


def _matched_groups(df: pd.DataFrame) -> list[tuple[str, str]]:
    """(tissue, region_group) pairs, non-empty group, holding both preps; sorted."""
    grouped = df[df["region_group"] != ""]
    preps = grouped.groupby(["tissue", "region_group"])["prep"].agg(set)
    return sorted(k for k, v in preps.items() if {PREP_CHEMICAL, PREP_HPF} <= v)


def _excluding(df: pd.DataFrame, exclude: Iterable[str]) -> pd.DataFrame:
    return df[~df["crop"].isin(set(exclude))]


# ---------------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------------

def overall(per_crop: pd.DataFrame, *, exclude: Iterable[str] = ()) -> pd.DataFrame:
    """Per (tissue, prep): ``n_crops`` and median / Q1 / Q3 of every summarised column.

    Parameters
    ----------
    per_crop : DataFrame
        Per-crop rows in the published schema.
    exclude : iterable of str, optional
        Crops left out (the outlier candidates, for ``overall_no_outliers``). A (tissue, prep) group
        left empty keeps its row with ``n_crops`` 0 and NaN statistics.

    Returns
    -------
    DataFrame
        Columns of ``membrane_topology_by_tissue.csv``: tissue, prep, n_crops, then
        ``<col>_median``, ``<col>_iqr_lo``, ``<col>_iqr_hi`` for each of
        :data:`sitegen.schema.SUMMARY_COLUMNS`; sorted by (tissue, prep).
    """
    df = _checked(per_crop)
    keys = sorted(set(zip(df["tissue"], df["prep"])))
    kept = _excluding(df, exclude)
    rows = []
    for tissue, prep in keys:
        group = kept[(kept["tissue"] == tissue) & (kept["prep"] == prep)]
        stats = _summary_row(group)   # an empty group: n_crops 0, NaN statistics
        rows.append({"tissue": tissue, "prep": prep, **stats})
    return _frame(rows, "overall")


def one_prep_group_crops(per_crop: pd.DataFrame) -> list[str]:
    """The crops of region groups imaged with one preparation only (within their tissue):
    the region-matched table leaves them out, and they weigh on one side of a per-tissue row."""
    if "region_group" not in per_crop.columns:
        return []
    df = pd.DataFrame({c: per_crop[c].fillna("").astype(str).str.strip()
                       for c in ("crop", "tissue", "prep", "region_group")})
    grouped = df[df["region_group"] != ""]
    preps = grouped.groupby(["tissue", "region_group"])["prep"].transform("nunique")
    return sorted(grouped.loc[preps == 1, "crop"])


def one_prep_groups(per_crop: pd.DataFrame) -> list[dict[str, Any]]:
    """The region groups of :func:`one_prep_group_crops`, one dict each (tissue, region_group,
    prep, n: its crops), sorted by tissue and group: the site's Results and the paper's
    region-matched caption name them, since that table leaves them out."""
    lone = per_crop[per_crop["crop"].astype(str).isin(one_prep_group_crops(per_crop))]
    return [{"tissue": str(tissue), "region_group": str(group),
             "prep": str(sub["prep"].iloc[0]), "n": len(sub)}
            for (tissue, group), sub in lone.groupby(["tissue", "region_group"], sort=True)]


def overall_without_one_prep_groups(per_crop: pd.DataFrame) -> pd.DataFrame:
    """:func:`overall` without the crops of :func:`one_prep_group_crops`, for the tissues that
    have such a group only: how far those groups move their tissue's per-tissue rows (the
    study's Liver Chemical median |H|, 0.0048 with its three Space of Disse crops, is about the
    HPF one's without them). Crops in no region group stay: nothing says they are unmatched."""
    lone = one_prep_group_crops(per_crop)
    df = _checked(per_crop)
    tissues = set(df.loc[df["crop"].astype(str).isin(lone), "tissue"])
    table = overall(per_crop, exclude=lone)
    return table[table["tissue"].isin(tissues)].reset_index(drop=True)


def region_matched(per_crop: pd.DataFrame, *, exclude: Iterable[str] = ()) -> pd.DataFrame:
    """Per (tissue, region group, prep) for matched region groups: n and medians [Q1, Q3].

    Parameters
    ----------
    per_crop : DataFrame
        Per-crop rows in the published schema.
    exclude : iterable of str, optional
        Crops left out. Which groups are matched is decided on all crops, so that the table with
        the candidates excluded has the same rows (a prep left empty: ``n_crops`` 0, NaN).

    Returns
    -------
    DataFrame
        Columns of ``membrane_topology_by_region.csv``; sorted by (tissue, region_group, prep).
        Crops without a region group never appear.
    """
    df = _checked(per_crop)
    kept = _excluding(df, exclude)
    rows = []
    for tissue, region in _matched_groups(df):
        for prep in (PREP_CHEMICAL, PREP_HPF):
            group = kept[(kept["tissue"] == tissue) & (kept["region_group"] == region)
                         & (kept["prep"] == prep)]
            stats = _summary_row(group)   # an empty group: n_crops 0, NaN statistics
            rows.append({"tissue": tissue, "region_group": region, "prep": prep, **stats})
    return _frame(rows, "region_matched")


def _reason(symbol: str, value: float, ratio: float, region: str, prep: str, median: float,
            n: int) -> str:
    # The study's sentence, character for character. Its numbers are rounded by the one
    # formatter, with the kinds that print the study's precision: study_h (4 decimals), length
    # (2) and ratio (2).
    if symbol == "H":
        return (f"|H| {fmt(value, 'study_h')} is {fmt(ratio, 'ratio')}\u00d7 the {region} {prep} "
                f"median ({fmt(median, 'study_h')}, n={fmt(n, 'count')})")
    return (f"|d| {fmt(value, 'length')} nm is {fmt(ratio, 'ratio')}\u00d7 the {region} {prep} "
            f"median ({fmt(median, 'length')} nm, n={fmt(n, 'count')})")


def _flagged(ratio: float) -> bool:
    return math.isfinite(ratio) and (ratio > OUTLIER_HIGH or ratio < OUTLIER_LOW)


def screened_groups(per_crop: pd.DataFrame) -> int:
    """How many (tissue, region group, prep) groups the outlier screen looks at: those with a
    region group and at least :data:`OUTLIER_MIN_N` crops (the groups :func:`outliers` walks)."""
    df = _checked(per_crop)
    df = df[df["region_group"] != ""]
    sizes = df.groupby(["tissue", "region_group", "prep"], sort=True).size()
    return int((sizes >= OUTLIER_MIN_N).sum())


def outliers(per_crop: pd.DataFrame) -> pd.DataFrame:
    """Outlier candidates: crops far from their (tissue, region group, prep) group median.

    In every group with at least :data:`OUTLIER_MIN_N` crops and a non-empty region group, a crop is
    flagged when its |H| (``abs_curvature_p50_nm-1``) or its |d| (``abs_deviation_p50_nm``) is more
    than :data:`OUTLIER_HIGH` or less than :data:`OUTLIER_LOW` times the group median (the crop
    itself included in the median). Candidates, never automatic rejections. A ratio is NaN where the
    crop's value is missing or the group median is missing or zero; a NaN ratio never flags. Each
    channel is screened on the crops that have a value of it: a group whose |H| (or |d|) is
    missing for all but two crops is not screened on |H| (or |d|), and the sentence's n counts
    the crops with a value (``group_n`` stays the group's size).

    Returns
    -------
    DataFrame
        One row per flagged crop with the fields of ``topology_outliers.json`` (crop, reason,
        channel, H_ratio, d_ratio, group_median_H, group_median_d, group_n, tissue, prep,
        region_group), then the crop's own abs_curvature_p50_nm-1 and abs_deviation_p50_nm;
        sorted by (tissue, region_group, prep, crop).
    """
    df = _checked(per_crop)
    df = df[df["region_group"] != ""]
    h_col, d_col = METRICS["H"], METRICS["d"]
    rows = []
    for (tissue, region, prep), group in df.groupby(["tissue", "region_group", "prep"], sort=True):
        n = int(len(group))
        if n < OUTLIER_MIN_N:
            continue
        # Each channel is screened on the crops that have a value of it, and only when those
        # are enough: a missing value neither joins the median nor counts towards the n.
        values = {c: group[c].to_numpy(dtype=float) for c in (h_col, d_col)}
        counts = {c: int(np.isfinite(v).sum()) for c, v in values.items()}
        med_h, med_d = (quantile_type6(values[c], 0.5) if counts[c] >= OUTLIER_MIN_N
                        else float("nan") for c in (h_col, d_col))
        for crop, h, d in sorted(zip(group["crop"], group[h_col], group[d_col])):
            h_ratio, d_ratio = _ratio(float(h), med_h), _ratio(float(d), med_d)
            flag_h, flag_d = _flagged(h_ratio), _flagged(d_ratio)
            if not (flag_h or flag_d):
                continue
            parts = []
            if flag_h:
                parts.append(_reason("H", float(h), h_ratio, region, prep, med_h, counts[h_col]))
            if flag_d:
                parts.append(_reason("d", float(d), d_ratio, region, prep, med_d, counts[d_col]))
            rows.append({
                "crop": crop,
                "reason": "; ".join(parts),
                "channel": "both" if (flag_h and flag_d) else ("H" if flag_h else "d"),
                "H_ratio": h_ratio,
                "d_ratio": d_ratio,
                "group_median_H": med_h,
                "group_median_d": med_d,
                "group_n": n,
                "tissue": tissue,
                "prep": prep,
                "region_group": region,
                h_col: float(h),
                d_col: float(d),
            })
    return _frame(rows, "outliers")


def flagged_per_group(outlier_table: pd.DataFrame) -> pd.DataFrame:
    """Per screened group that holds a candidate: how many of its crops the screen flagged.

    Read from the :func:`outliers` table alone (its ``group_n`` is the group's size). Columns
    tissue, region_group, prep, flagged, group_n, share (flagged / group_n); sorted by share,
    largest first, then by the group's labels. Where more than :data:`OUTLIER_SPREAD_SHARE` of a
    group is flagged, see :func:`spread_groups`.
    """
    columns = ["tissue", "region_group", "prep", "flagged", "group_n", "share"]
    if not len(outlier_table):
        return pd.DataFrame(columns=columns)
    out = (outlier_table.groupby(["tissue", "region_group", "prep"], sort=True)
           .agg(flagged=("crop", "size"), group_n=("group_n", "first")).reset_index())
    out["share"] = out["flagged"] / out["group_n"]
    out = out.sort_values(["share", "tissue", "region_group", "prep"],
                          ascending=[False, True, True, True], kind="stable")
    return out[columns].reset_index(drop=True)


#: The share of a group's crops the screen may flag before the group reads as spread rather
#: than as holding a stray crop or two: with more than a third of it flagged (2 of 5, 3 of 6),
#: the group median is not the typical value a few crops stray from, and the tables without the
#: candidates describe the crops left, not a cleaned group. One of three is not enough to say
#: so: three crops cannot tell a stray crop from a spread group.
OUTLIER_SPREAD_SHARE = 1 / 3


def spread_groups(outlier_table: pd.DataFrame) -> pd.DataFrame:
    """The rows of :func:`flagged_per_group` whose share is more than
    :data:`OUTLIER_SPREAD_SHARE` (a small tolerance, so that 2 of 6 does not count)."""
    table = flagged_per_group(outlier_table)
    return table[table["share"] > OUTLIER_SPREAD_SHARE + 1e-12].reset_index(drop=True)


def sensitivity(per_crop: pd.DataFrame, candidates: Iterable[str]) -> pd.DataFrame:
    """Chem/HPF ratios of the group medians of |H|, |d| and g, with all crops and without candidates.

    Parameters
    ----------
    per_crop : DataFrame
        Per-crop rows in the published schema.
    candidates : iterable of str
        The crops to exclude in the ``_no_outliers`` columns (normally ``outliers(per_crop)["crop"]``).

    Returns
    -------
    DataFrame
        One row per matched region group, laid out like ``membrane_topology_chem_vs_hpf.csv``, plus
        ``n_changed`` (True where excluding the candidates changed either n). Ratios are NaN where
        a median is missing (a prep left empty) or the HPF median is zero.
    """
    df = _checked(per_crop)
    excluded = set(candidates)
    rows = []
    for tissue, region in _matched_groups(df):
        group = df[(df["tissue"] == tissue) & (df["region_group"] == region)]
        row: dict[str, object] = {"tissue": tissue, "region_group": region}
        for suffix, sub in (("", group), ("_no_outliers", group[~group["crop"].isin(excluded)])):
            chem = sub[sub["prep"] == PREP_CHEMICAL]
            hpf = sub[sub["prep"] == PREP_HPF]
            row[f"n_chem{suffix}"] = int(len(chem))
            row[f"n_hpf{suffix}"] = int(len(hpf))
            for metric, col in METRICS.items():
                m_chem = quantile_type6(chem[col].to_numpy(dtype=float), 0.5)
                m_hpf = quantile_type6(hpf[col].to_numpy(dtype=float), 0.5)
                row[f"{metric}_chem{suffix}"] = m_chem
                row[f"{metric}_hpf{suffix}"] = m_hpf
                row[f"{metric}_ratio_chem_over_hpf{suffix}"] = _ratio(m_chem, m_hpf)
        row["n_changed"] = (row["n_chem"] != row["n_chem_no_outliers"]
                            or row["n_hpf"] != row["n_hpf_no_outliers"])
        rows.append(row)
    return _frame(rows, "sensitivity")


# ---------------------------------------------------------------------------------------------
# Cliff's delta
# ---------------------------------------------------------------------------------------------

def _finite_sorted(values: Iterable[float]) -> np.ndarray:
    x = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=float)
    return np.sort(x[np.isfinite(x)])


def cliffs_delta(x: Iterable[float], y: Iterable[float]) -> float:
    """Cliff's delta of ``x`` against ``y``: P(X > Y) - P(X < Y) over all pairs.

    Equal to 2U/(n_x n_y) - 1 with U the Mann-Whitney statistic of ``x`` (ties counting 1/2).
    In [-1, 1], antisymmetric (delta(x, y) = -delta(y, x)); NaN when either sample has no finite
    value. Non-finite entries are ignored.
    """
    a, b = _finite_sorted(x), _finite_sorted(y)
    if a.size == 0 or b.size == 0:
        return math.nan
    signs = np.sign(a[:, None] - b[None, :]).astype(np.int64)
    return float(signs.sum()) / float(a.size * b.size)


def _multisets(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every bootstrap resample of n items as a count vector, with how many orderings give it."""
    combos = list(combinations_with_replacement(range(n), n))
    counts = np.zeros((len(combos), n), dtype=np.int64)
    for row, combo in enumerate(combos):
        for i in combo:
            counts[row, i] += 1
    fact = [math.factorial(k) for k in range(n + 1)]
    mult = np.array([fact[n] // math.prod(fact[k] for k in c) for c in counts], dtype=np.int64)
    return counts, mult


def _n_multisets(n: int) -> int:
    return math.comb(2 * n - 1, n)


def _seed(label: str) -> int:
    # Each interval's seed depends only on its own label, so adding a region group to the catalog
    # does not move the other groups' intervals.
    return BOOTSTRAP_SEED + zlib.crc32(label.encode("utf-8"))


def cliffs_delta_interval(x: Iterable[float], y: Iterable[float], *,
                          confidence: float = CONFIDENCE,
                          label: str = "") -> tuple[float, float, str]:
    """Percentile-bootstrap interval of Cliff's delta, exact where the groups are small.

    The two samples are resampled independently (stratified bootstrap) and the interval is the
    (1 - confidence)/2 and (1 + confidence)/2 quantiles (inverse of the distribution function) of
    the resampled delta. With region groups of a few crops the bootstrap distribution can be
    *enumerated*: a resample of n items is a multiset with a multinomial weight, there are
    C(2n - 1, n) of them (462 for n = 6), and delta of a weighted pair is c_x^T S c_y / (n_x n_y)
    with S the sign matrix. So the interval is exact (no Monte Carlo error, no seed) while the
    number of pairs stays under :data:`EXACT_BOOTSTRAP_MAX_PAIRS`; beyond, :data:`BOOTSTRAP_B`
    Monte Carlo resamples with a seed fixed from ``label`` are used. Exact enumeration was chosen
    over a Monte Carlo default because it makes the published interval reproducible bit for bit
    and independent of any random stream; a permutation ("exact test") interval was not used
    because it tests a null rather than bounding delta.

    With fewer than 2 finite values in either sample the resampling has no spread to show (a single
    crop is always resampled as itself) and the interval is NaN. A known limit of the percentile
    bootstrap for delta: when the two samples do not overlap, every resample is separated too, so
    the interval collapses to the point +1 or -1 whatever n is. It is reported as computed, and
    :func:`mann_whitney_p` gives the exact p-value to read beside it (1/3 for two crops per prep).

    Parameters
    ----------
    x, y : iterable of float
        The Chemical and the HPF values; non-finite entries are ignored. Values are sorted first,
        so the result does not depend on their order.
    confidence : float, optional
        Coverage of the interval, in (0, 1).
    label : str, optional
        Names the comparison; seeds the Monte Carlo fallback.

    Returns
    -------
    lo, hi : float
        The interval, within [-1, 1].
    method : str
        'exact bootstrap', 'bootstrap B=<B> seed=<seed>' or 'none (n < 2)'.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"Invalid confidence {confidence!r}. Should be in (0, 1).")
    a, b = _finite_sorted(x), _finite_sorted(y)
    n1, n2 = a.size, b.size
    if n1 < 2 or n2 < 2:
        return math.nan, math.nan, "none (n < 2)"
    signs = np.sign(a[:, None] - b[None, :]).astype(np.int64)
    alpha = Fraction(1 - Fraction(confidence).limit_denominator(10**6)) / 2
    denom = n1 * n2
    if _n_multisets(n1) * _n_multisets(n2) <= EXACT_BOOTSTRAP_MAX_PAIRS:
        c1, w1 = _multisets(n1)
        c2, w2 = _multisets(n2)
        numer = (c1 @ signs) @ c2.T                      # integer n1*n2*delta per pair
        weight = w1[:, None] * w2[None, :]               # orderings giving that pair (exact ints)
        tally = np.zeros(2 * denom + 1, dtype=np.int64)
        np.add.at(tally, (numer + denom).ravel(), weight.ravel())
        cum = np.cumsum(tally)
        total = int(cum[-1])                             # n1**n1 * n2**n2

        def inverse_cdf(p: Fraction) -> float:
            # Smallest delta whose cumulative weight reaches p * total, in exact integers.
            k = int(np.searchsorted(cum * p.denominator >= p.numerator * total, True))
            return (k - denom) / denom

        return inverse_cdf(alpha), inverse_cdf(1 - alpha), "exact bootstrap"
    seed = _seed(label)
    rng = np.random.default_rng(seed)
    c1 = rng.multinomial(n1, np.full(n1, 1.0 / n1), size=BOOTSTRAP_B)
    c2 = rng.multinomial(n2, np.full(n2, 1.0 / n2), size=BOOTSTRAP_B)
    deltas = np.einsum("bi,ij,bj->b", c1, signs, c2) / denom
    lo, hi = np.quantile(deltas, [float(alpha), float(1 - alpha)], method="inverted_cdf")
    return float(lo), float(hi), f"bootstrap B={BOOTSTRAP_B} seed={seed}"


def _labelling_counts(r: np.ndarray, k: int, *, dtype: Any = None) -> tuple[np.ndarray, int]:
    """How many k-subsets of the scores ``r`` (integers) have each sum, exactly.

    A subset-sum count, item by item: after item i, ``count[j, s]`` is the number of j-subsets of
    the first i items with sum ``s - offset``. No count exceeds the largest binomial coefficient
    C(n, n // 2), so while that fits in 62 bits the counts are machine integers (exact, and some
    hundred times faster); beyond it (n > 65) Python integers, exact however large the counts are.
    Returns (count of each sum, offset). ``dtype`` overrides that choice (tests compare them).
    """
    offset = int(np.abs(r).sum())
    if dtype is None:
        dtype = np.int64 if math.comb(len(r), len(r) // 2) < 2**62 else object
    count = np.zeros((k + 1, 2 * offset + 1), dtype=dtype)
    count[:] = 0
    count[0, offset] = 1
    for score in (int(v) for v in r):
        # Descending j, so each item is used at most once.
        for j in range(k, 0, -1):
            if score >= 0:
                count[j, score:] = count[j, score:] + count[j - 1, :count.shape[1] - score]
            else:
                count[j, :score] = count[j, :score] + count[j - 1, -score:]
    return count[k], offset


def mann_whitney_p(x: Iterable[float], y: Iterable[float], *, label: str = "") -> tuple[float, str]:
    """Two-sided permutation p-value of the Mann-Whitney test, exact for any sample sizes.

    The statistic is |Cliff's delta| (equivalently |U - n_x n_y / 2|); the p-value is the share of
    the C(n_x + n_y, n_x) relabellings of the pooled values whose statistic reaches the observed one,
    which handles ties exactly. The relabellings are counted, not listed: n_x n_y delta of a
    labelling is the sum of integer scores r_i = sum_j sign(z_i - z_j) over the values labelled x,
    so a subset-sum count gives how many labellings reach each value (:func:`_labelling_counts`).
    It complements the bootstrap interval, which collapses to a point when two small groups do
    not overlap (every resample is then separated too): two crops per prep that do not overlap
    give delta = 1 with interval [1, 1], but p = 1/3. ``label`` is accepted for symmetry with the
    interval functions; the p-value needs no seed.

    Returns
    -------
    p : float
        NaN when either sample has no finite value.
    method : str
        'exact', or 'none (empty group)'.
    """
    a, b = _finite_sorted(x), _finite_sorted(y)
    n1, n2 = a.size, b.size
    if n1 == 0 or n2 == 0:
        return math.nan, "none (empty group)"
    z = np.concatenate([a, b])
    r = np.sign(z[:, None] - z[None, :]).astype(np.int64).sum(axis=1)
    observed = abs(int(r[:n1].sum()))
    counts, offset = _labelling_counts(r, n1)
    sums = np.arange(counts.size) - offset
    hits = sum(int(c) for c in counts[np.abs(sums) >= observed])
    return float(Fraction(int(hits), math.comb(n1 + n2, n1))), "exact"


def smallest_mann_whitney_p(n1: int, n2: int) -> float:
    """The least two-sided p :func:`mann_whitney_p` can give groups of ``n1`` and ``n2`` values:
    2 / C(n1 + n2, n1), the two labellings that separate the groups completely (at most 1).

    Ties only raise it. Two crops per preparation can never read below 1/3, three against four
    not below 2/35 (about 0.057): a row whose least p is at or above a level can never pass it,
    whatever the data, so it cannot add to the rows that pass by chance. NaN for an empty group.
    """
    if n1 <= 0 or n2 <= 0:
        return math.nan
    return float(min(Fraction(1), Fraction(2, math.comb(n1 + n2, n1))))


def cliffs_delta_score_interval(x: Iterable[float], y: Iterable[float], *,
                                confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Newcombe's score interval of Cliff's delta (Newcombe 2006, Part 2, method 5).

    The percentile bootstrap (:func:`cliffs_delta_interval`) collapses to the point +1 or -1
    when the two preparations do not overlap, however few crops they hold; this interval stays
    as wide as the group sizes warrant. It is set on theta = P(X > Y) + P(X = Y) / 2 =
    (delta + 1) / 2, the Mann-Whitney effect size, as the two roots of

        (theta - theta_hat)^2 = z^2 V(theta),
        V(theta) = theta (1 - theta) / (m n) [(2N - 1) - 3 (N - 1) / ((2 - theta)(1 + theta))],

    Hanley and McNeil's variance with both group sizes replaced by their mean N = (m + n) / 2,
    and mapped back to delta = 2 theta - 1. A score interval solves for theta with the variance
    *at* theta, so it never degenerates at theta_hat = 0 or 1. Ties enter through theta_hat
    only (the variance is the continuous one), as in Newcombe's treatment. For two separated
    crops per preparation it reads about [-0.23, 1] at 95 %, which holds 0 as the exact p-value of
    1/3 says it should.

    Returns (lo, hi) within [-1, 1]; NaN when a preparation has fewer than 2 finite values (the
    bootstrap interval's rule, so both intervals exist for the same groups).
    """
    from scipy.optimize import brentq
    from scipy.stats import norm

    if not 0.0 < confidence < 1.0:
        raise ValueError(f"Invalid confidence {confidence!r}. Should be in (0, 1).")
    a, b = _finite_sorted(x), _finite_sorted(y)
    m, n = a.size, b.size
    if m < 2 or n < 2:
        return math.nan, math.nan
    theta_hat = (cliffs_delta(a, b) + 1.0) / 2.0
    z2 = float(norm.ppf((1.0 + confidence) / 2.0)) ** 2
    big_n = (m + n) / 2.0

    def bracket(t: float) -> float:  # V(theta) m n / (theta (1 - theta))
        return (2 * big_n - 1) - 3 * (big_n - 1) / ((2 - t) * (1 + t))

    # (theta - theta_hat)^2 - z^2 V(theta), with the factor (1 - theta) or theta divided out
    # at the ends, so that the root is bracketed by a strict change of sign.
    def lower(t: float) -> float:
        if theta_hat == 1.0:
            return (1 - t) - z2 * t * bracket(t) / (m * n)
        return (t - theta_hat) ** 2 - z2 * t * (1 - t) * bracket(t) / (m * n)

    def upper(t: float) -> float:
        if theta_hat == 0.0:
            return t - z2 * (1 - t) * bracket(t) / (m * n)
        return (t - theta_hat) ** 2 - z2 * t * (1 - t) * bracket(t) / (m * n)

    lo = 0.0 if theta_hat == 0.0 else brentq(lower, 0.0, theta_hat, xtol=1e-14)
    hi = 1.0 if theta_hat == 1.0 else brentq(upper, theta_hat, 1.0, xtol=1e-14)
    return 2.0 * lo - 1.0, 2.0 * hi - 1.0


def effect_sizes(per_crop: pd.DataFrame) -> pd.DataFrame:
    """Cliff's delta, Chemical vs HPF, per matched region group and metric, with a 95% interval.

    Returns
    -------
    DataFrame
        Columns tissue, region_group, metric ('H', 'd', 'g'), column, n_chem, n_hpf, cliffs_delta,
        ci95_lo, ci95_hi, ci_method, score95_lo, score95_hi, mann_whitney_p, p_method,
        mann_whitney_q (Benjamini-Hochberg over the table's rows); sorted by (tissue,
        region_group), metrics in the order H, d, g. Positive delta: Chemical higher. See
        :func:`cliffs_delta_interval` for the bootstrap interval,
        :func:`cliffs_delta_score_interval` for the score interval and :func:`mann_whitney_p`
        for the p-value.
    """
    df = _checked(per_crop)
    rows = []
    for tissue, region in _matched_groups(df):
        group = df[(df["tissue"] == tissue) & (df["region_group"] == region)]
        for metric, col in METRICS.items():
            chem = _finite_sorted(group.loc[group["prep"] == PREP_CHEMICAL, col].to_numpy(float))
            hpf = _finite_sorted(group.loc[group["prep"] == PREP_HPF, col].to_numpy(float))
            label = f"{tissue}|{region}|{metric}"
            lo, hi, method = cliffs_delta_interval(chem, hpf, label=label)
            score_lo, score_hi = cliffs_delta_score_interval(chem, hpf)
            p_value, p_method = mann_whitney_p(chem, hpf, label=label)
            rows.append({
                "tissue": tissue, "region_group": region, "metric": metric, "column": col,
                "n_chem": int(chem.size), "n_hpf": int(hpf.size),
                "cliffs_delta": cliffs_delta(chem, hpf),
                "ci95_lo": lo, "ci95_hi": hi, "ci_method": method,
                "score95_lo": score_lo, "score95_hi": score_hi,
                "mann_whitney_p": p_value, "p_method": p_method,
            })
    out = _frame(rows, "effect_sizes")
    # A table of groups x measures tested together: the q-value says which differences survive
    # a false-discovery rate over all of them, as the wider suite's statistics do.
    out["mann_whitney_q"] = bh_q_values(out["mann_whitney_p"])
    return out


def bh_q_values(p_values) -> np.ndarray:
    """Benjamini-Hochberg q-values of ``p_values`` (scipy's ``false_discovery_control``) over
    the finite ones; NaN where p is not finite."""
    p = pd.to_numeric(pd.Series(p_values), errors="coerce").to_numpy(dtype=float)
    q = np.full(len(p), np.nan)
    finite = np.isfinite(p)
    if finite.any():
        from scipy.stats import false_discovery_control

        q[finite] = false_discovery_control(p[finite], method="bh")
    return q


# ---------------------------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Tables:
    """Every across-crop table, computed from one per-crop table by :func:`build_tables`.

    Attributes
    ----------
    overall, overall_no_outliers : DataFrame
        Per (tissue, prep), all crops / outlier candidates excluded.
    region_matched, region_matched_no_outliers : DataFrame
        Per (tissue, region group, prep) of matched region groups.
    outliers : DataFrame
        The outlier candidates, one row per crop.
    sensitivity : DataFrame
        Chem/HPF ratios with and without the candidates, per matched region group.
    effect_sizes : DataFrame
        Cliff's delta with its interval per matched region group and metric.
    ungrouped_crops : tuple of str
        Crops with no region group (neither matched nor screened), sorted.
    """

    overall: pd.DataFrame
    overall_no_outliers: pd.DataFrame
    region_matched: pd.DataFrame
    region_matched_no_outliers: pd.DataFrame
    outliers: pd.DataFrame
    sensitivity: pd.DataFrame
    effect_sizes: pd.DataFrame
    ungrouped_crops: tuple[str, ...]

    @property
    def n_ungrouped(self) -> int:
        """How many crops have no region group."""
        return len(self.ungrouped_crops)

    def as_mapping(self) -> Mapping[str, pd.DataFrame]:
        """Table name (the CSV name under ``results/tables/``) -> table, in :data:`TABLE_NAMES` order."""
        return {name: getattr(self, name) for name in TABLE_NAMES}


#: Names of the aggregate tables, as written under results/tables/<name>.csv.
TABLE_NAMES: tuple[str, ...] = tuple(METRIC8_TABLE_COLUMNS)


#: |rho| at or above this is a strong concordance of the two channels' per-crop medians ...
CONCORDANCE_STRONG = 0.8
#: ... when at least this many crops carry it: with 10 crops, |rho| >= 0.8 happens by chance
#: with probability below 0.01 (two-sided, exact permutation law of Spearman's rho), while with 3
#: crops a rho of 1 happens one time in six.
CONCORDANCE_MIN_CROPS = 10


def channel_concordance(per_crop: pd.DataFrame) -> tuple[float, int]:
    """Spearman's rank correlation, across crops, of the per-crop median |H| and median |d|.

    At the published iteration count the protrusion smoothing displaces a gently curved membrane
    by about sigma_eff^2 H, so the two medians rank the crops nearly alike: a strong correlation
    says that |H| and |d| are not two independent lines of evidence. Returns (rho, n crops with
    both values); rho is NaN with fewer than three such crops or no variation.
    """
    from scipy.stats import spearmanr

    h = pd.to_numeric(per_crop["abs_curvature_p50_nm-1"], errors="coerce").to_numpy(float)
    d = pd.to_numeric(per_crop["abs_deviation_p50_nm"], errors="coerce").to_numpy(float)
    both = np.isfinite(h) & np.isfinite(d)
    n = int(both.sum())
    if n < 3 or np.ptp(h[both]) == 0 or np.ptp(d[both]) == 0:
        return math.nan, n
    return float(spearmanr(h[both], d[both]).statistic), n


def channels_concordant(per_crop: pd.DataFrame) -> bool:
    """Whether the crops' median |d| ranks them as their median |H| does, strongly enough to
    say that the two are one line of evidence: Spearman's rho of at least
    :data:`CONCORDANCE_STRONG` over at least :data:`CONCORDANCE_MIN_CROPS` crops (below that a
    rank correlation of 1 is too likely by chance to conclude from)."""
    rho, n = channel_concordance(per_crop)
    return math.isfinite(rho) and rho >= CONCORDANCE_STRONG and n >= CONCORDANCE_MIN_CROPS


def volumes_per_group(per_crop: pd.DataFrame) -> pd.Series:
    """Per (tissue, prep): how many FIB-SEM volumes (the catalog's ``dataset``) its crops were
    cut from. Where it is one, the crops share one animal, preparation run and imaging, and a
    difference between the preparations cannot be told apart from one between two samples."""
    return per_crop.groupby(["tissue", "prep"], sort=True)["dataset"].nunique()


def gap_floor_nm(per_crop: pd.DataFrame, working_voxel_nm: float) -> np.ndarray:
    """Per crop: the least non-zero g its grid can give (nm), the distance between neighbouring
    voxel centres along its finest axis. That is the working voxel, unless the crop was analysed
    at its own voxel because it is coarser than the working one on every axis: then it is the
    smallest edge of that grid (the store's ``working_voxel_nm``, 'z,y,x'). A crop without a
    readable ``working_voxel_nm`` (a published table) is on the working grid."""
    floor = np.full(len(per_crop), float(working_voxel_nm))
    if "working_voxel_nm" not in per_crop.columns:
        return floor
    for i, text in enumerate(per_crop["working_voxel_nm"].astype(str)):
        try:
            edges = [float(v) for v in text.split(",")]
        except ValueError:
            continue
        if len(edges) == 3 and all(math.isfinite(v) and v > 0 for v in edges):
            floor[i] = min(edges)
    return floor


def _at_floor(gap: np.ndarray, floor_nm: np.ndarray | float) -> np.ndarray:
    """Whether each median gap is its grid's floor (to a micro-nanometre: the store keeps the
    float the analysis wrote, 16.000000000000004 as well as 16.0)."""
    return np.isclose(gap, floor_nm, rtol=0, atol=1e-6)


def gap_floor_crops(per_crop: pd.DataFrame, working_voxel_nm: float) -> dict[str, float]:
    """The crops whose median gap is their grid's floor (:func:`gap_floor_nm`), each with that
    floor in nm, which the site's every-crop table, the gallery's cards and the paper's
    per-crop table mark one by one (:func:`gap_at_floor` counts them per group)."""
    if per_crop.empty or "gap_p50_nm" not in per_crop.columns:
        return {}
    gap = pd.to_numeric(per_crop["gap_p50_nm"], errors="coerce").to_numpy(float)
    floor = gap_floor_nm(per_crop, working_voxel_nm)
    at = _at_floor(gap, floor)
    return dict(zip(per_crop["crop"].astype(str)[at], floor[at].tolist()))


def own_floors(floors: Mapping[str, float], working_voxel_nm: float) -> dict[str, float]:
    """Of ``floors`` (crop: floor in nm, :func:`gap_floor_crops`), the crops analysed at their
    own coarser voxel: those whose floor is not the working voxel, which the text names."""
    return {crop: nm for crop, nm in floors.items()
            if not _at_floor(np.float64(nm), float(working_voxel_nm))}


def gap_at_floor(per_crop: pd.DataFrame, working_voxel_nm: float) -> pd.DataFrame:
    """Per (tissue, prep): crops with a median gap, and those whose median gap is exactly their
    grid's floor, the smallest non-zero distance between voxel centres the grid can give (one
    working voxel, or a crop's own smallest edge where it was analysed at its own coarser
    voxel: :func:`gap_floor_nm`).

    Such a crop's g says only that its membranes come within one voxel of another cell: its
    median cannot tell a 5 nm cleft from a 15 nm one. Columns tissue, prep, n_with_gap, at_floor;
    sorted by tissue and prep.
    """
    gap = pd.to_numeric(per_crop["gap_p50_nm"], errors="coerce").to_numpy(float)
    frame = pd.DataFrame({"tissue": per_crop["tissue"].astype(str).to_numpy(),
                          "prep": per_crop["prep"].astype(str).to_numpy(),
                          "has": np.isfinite(gap),
                          "floor": _at_floor(gap, gap_floor_nm(per_crop, working_voxel_nm))})
    out = (frame.groupby(["tissue", "prep"], sort=True)
           .agg(n_with_gap=("has", "sum"), at_floor=("floor", "sum")).reset_index())
    return out.astype({"n_with_gap": int, "at_floor": int})


def gap_counts(per_crop: pd.DataFrame, by: Sequence[str], *,
               exclude: Iterable[str] = ()) -> pd.DataFrame:
    """Per group of the ``by`` columns (as the summary tables group them, labels stripped):
    ``n_crops`` and ``n_with_gap``, the crops with a finite median gap, which a group's g
    quartiles are taken over (a lone cell has none). ``exclude`` leaves crops out, as the
    tables without the outlier candidates do. Sorted by the ``by`` columns."""
    df = _excluding(_checked(per_crop), exclude)
    df = df.assign(_has=np.isfinite(df["gap_p50_nm"].to_numpy(float)))
    out = (df.groupby(list(by), sort=True)
           .agg(n_crops=("crop", "size"), n_with_gap=("_has", "sum")).reset_index())
    return out.astype({"n_crops": int, "n_with_gap": int})


def build_tables(per_crop: pd.DataFrame) -> Tables:
    """Compute every across-crop table of SPEC section 2 from the per-crop rows.

    Parameters
    ----------
    per_crop : DataFrame
        Per-crop rows in the published schema (extra columns are ignored).

    Returns
    -------
    Tables

    Raises
    ------
    StoreError
        If a column the statistics need is missing or not numeric, or a crop is listed twice.
    """
    df = _checked(per_crop)
    out = outliers(df)
    candidates = tuple(out["crop"])
    ungrouped = tuple(sorted(df.loc[df["region_group"] == "", "crop"]))
    return Tables(
        overall=overall(df),
        overall_no_outliers=overall(df, exclude=candidates),
        region_matched=region_matched(df),
        region_matched_no_outliers=region_matched(df, exclude=candidates),
        outliers=out,
        sensitivity=sensitivity(df, candidates),
        effect_sizes=effect_sizes(df),
        ungrouped_crops=ungrouped,
    )


#: The most subsets :func:`published_subsets` tries (C(12, 6) = 924; C(20, 10) = 184,756 is not).
MAX_SUBSETS = 20_000


def published_subsets(per_crop: pd.DataFrame, keys: Sequence[str], key: Sequence[str],
                      published_row: Mapping[str, Any]) -> list[tuple[str, ...]]:
    """The sets of a group's crops whose summary row reproduces a published row of another n.

    A published table older than the per-crop table can hold a group with fewer crops (the
    study's Cortex / Rapid HPF row: n = 2 against 5). Every subset of the group's crops of the
    published n is summarised as the tables summarise a group (:func:`summarize`); the subsets
    whose every summary column the published row has agree with it to float rounding are
    returned (crop names sorted), so that a reader can be told which crops the published row
    holds. Empty when none does, or when there are more than :data:`MAX_SUBSETS` to try.
    """
    n = int(published_row.get("n_crops", -1))
    mask = np.ones(len(per_crop), bool)
    for column, value in zip(keys, key):
        mask &= (per_crop[column].astype(str) == str(value)).to_numpy()
    group = per_crop[mask]
    if not 0 < n < len(group) or math.comb(len(group), n) > MAX_SUBSETS:
        return []
    columns = [c for c in SUMMARY_COLUMNS if f"{c}_median" in published_row]
    values = {c: pd.to_numeric(group[c], errors="coerce").to_numpy(dtype=float) for c in columns}
    crops = group["crop"].astype(str).to_numpy()
    found = []
    for combo in combinations(range(len(group)), n):
        pick = list(combo)
        if all(_close(got, published_row.get(f"{c}_{stat}"))
               for c in columns
               for stat, got in zip(("median", "iqr_lo", "iqr_hi"), summarize(values[c][pick]))
               if f"{c}_{stat}" in published_row):
            found.append(tuple(sorted(crops[pick])))
    return found


def _close(a: float, b: Any) -> bool:
    """Equal to float rounding (relative 1e-9), or both missing."""
    b = float(b) if b is not None else math.nan
    return (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)


def differences_from_published(ours: pd.DataFrame, published: pd.DataFrame,
                               keys: Sequence[str]) -> list[dict[str, Any]]:
    """Rows of a recomputed table that differ from the published table of the same name.

    Rows are matched on ``keys``. A row differs when it is in one table only, or when a numeric
    column both tables have differs by more than float rounding (relative 1e-9). Each difference
    is ``{"key": (...), "column": name or None, "ours": value, "published": value}``, with
    column None for a row missing on one side (its value then says which side has it).
    """
    def index(frame):
        return {tuple(str(r[k]) for k in keys): r for r in frame.to_dict("records")}

    mine, theirs = index(ours), index(published)
    columns = [c for c in ours.columns if c in published.columns and c not in keys
               and pd.api.types.is_numeric_dtype(ours[c]) and pd.api.types.is_numeric_dtype(published[c])]
    out: list[dict[str, Any]] = []
    for key in sorted(set(mine) | set(theirs)):
        if key not in theirs or key not in mine:
            out.append({"key": key, "column": None, "ours": key in mine, "published": key in theirs})
            continue
        for column in columns:
            a, b = float(mine[key][column]), float(theirs[key][column])
            if not _close(a, b):
                out.append({"key": key, "column": column, "ours": a, "published": b})
    return out

