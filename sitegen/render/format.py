"""The one number formatter. Every number the site or the paper shows is rounded here, once.

The HTML pages and the LaTeX files both call :func:`fmt` with a store value and the *kind* of
quantity it is; nothing else rounds a number for display. That is what lets ``sitegen check`` and
the tests compare the site with the paper character for character.

Kinds and their rounding (chosen for the precision the data carry, not for looks):

========== ============================================ ==========================
kind       what                                         rounding
========== ============================================ ==========================
curvature  mean curvature H, 1/nm (typ. 0.0005-0.1)      3 significant digits (0.00308)
study_h    H inside the study's own outlier sentences    4 decimals (0.0031), as the study printed
length     protrusion d and other sub-voxel lengths, nm  2 decimals (2.30)
gap        contact gap g, nm (multiples of ~1 nm)        1 decimal (48.0)
fraction   fractions in [0, 1] (bd-clip, convex share)   3 decimals (0.183)
ratio      Chem/HPF ratios, outlier ratios               2 decimals (1.59)
delta      Cliff's delta in [-1, 1]                      2 decimals (-0.33)
count      counts (n, faces)                             integer, no separator
sigma      smoothing scales and radii, nm                0 decimals (27)
percent    a fraction shown as a percentage              1 decimal, no % sign
pvalue     p-values                                      3 decimals (0.057); <0.001 below
value      a wider-suite metric in its own unit           3 significant digits (0.0211, 48.5;
                                                            every integer digit: 12345)
parameter  a configured parameter (lambda, 1.5 voxels)   as few digits as exact, to 12 (1.5)
========== ============================================ ==========================

Curvature alone is rounded to significant digits, not decimals (and a zero of the significant-digit
kinds prints as ``0``, with no digits to count): per-crop medians of |H| span
two decades (0.0005 on flat liver membranes to 0.05 on microvilli), so fixed decimals either
print 0.0006 for two groups whose ratio is 0.89 or pad the large values with digits the data do
not carry. Three digits match the precision of a per-crop median (about 1 % for the thousands
of vertices of a patch).

A p-value that rounds to 0.000 but is not zero prints ``<0.001``: a permutation test's p is never
zero (its least value is one over the number of arrangements), so "0.000" would claim what the
test cannot show.

Negative numbers use the ASCII hyphen-minus, so the same string is valid in HTML and in a
siunitx column (the paper's macros make it a minus sign). A missing value (None or NaN) formats
as :data:`MISSING`.

Rounding is of the stored binary value, as Python's formatting (and the study's) rounds: a value
the CSV files write as 0.1845 is stored as 0.184499999..., so it prints 0.184 at three decimals,
and 0.0135 (stored as 0.013499999...) prints 0.013. A decimal "tie" is thus decided by the side
of it the stored value lies on; keeping this rule reproduces the study's printed sentences
character for character.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["fmt", "fmt_bracket", "KINDS", "MISSING", "COLUMN_KINDS", "kind_of"]

MISSING = "n/a"

#: Decimal places per kind (significant digits for the kinds in :data:`SIGNIFICANT`).
KINDS: dict[str, int] = {
    "curvature": 3,
    "study_h": 4,
    "length": 2,
    "gap": 1,
    "fraction": 3,
    "ratio": 2,
    "delta": 2,
    "count": 0,
    "sigma": 0,
    "percent": 1,
    "pvalue": 3,
    "value": 3,
    "parameter": -1,  # shortest exact form (to PARAMETER_DIGITS significant digits), see fmt
    "percent_parameter": -1,  # a set level in percent, shortest form: 0.95 -> 95
}

#: Kinds rounded to KINDS[kind] significant digits rather than decimal places.
SIGNIFICANT = frozenset({"curvature", "value"})
#: Below this magnitude the significant-digit kinds print in scientific notation (1.00e-07).
SCIENTIFIC_BELOW = 1e-6
#: A curvature below this (1/nm: a radius beyond a millimetre, a million times any crop) is zero.
#: It is well above the rounding noise of H on a flat patch (about 1e-13 /nm: coordinates of
#: 1e5 nm carry 1e-11 nm of float error, over areas of 16^2 nm^2) and far below the pipeline's
#: own noise floor of |H| (about 5e-4 /nm), so a median H of 1e-13 reads 0, not 1.00e-13.
CURVATURE_ZERO_BELOW = 1e-9
#: A positive p-value too small for the pvalue kind's three decimals.
P_BELOW = "<0.001"

#: The kind of every per-crop column and table column that is shown, by name or name prefix.
COLUMN_KINDS: dict[str, str] = {
    "curvature": "curvature",
    "abs_curvature": "curvature",
    "deviation": "length",
    "abs_deviation": "length",
    "gap_bounded_frac": "fraction",
    "gap": "gap",
    "frac_": "fraction",
    # The ECS volume fraction, to three significant digits as the suite's own count of it
    # (ecs_fraction) beside it on a crop's page: 0.048 over 0.0479 read as one value rounded
    # twice, where 0.0477 and 0.0479 are two counts (the page labels which is which).
    "ecs_frac": "value",
    "ecs_facing_frac": "fraction",
    "n_": "count",
    "patch_faces": "count",
    "total_faces": "count",
    "H_ratio": "ratio",
    "d_ratio": "ratio",
    "g_ratio": "ratio",
    "H_": "curvature",
    "d_": "length",
    "g_": "gap",
    "delta": "delta",
    "cliffs_delta": "delta",
    "ci95_": "delta",
    "score95_": "delta",
    "group_median_H": "curvature",
    "group_median_d": "length",
    "group_n": "count",
    "mann_whitney_p": "pvalue",
    "mann_whitney_q": "pvalue",
    "gap_faces": "count",
    "cell_id": "count",
    "patch_vertices": "count",
    "protrusion_iterations": "count",
    "edt_voxels": "count",
    "ecs_cell_overlap_voxels": "count",
    "mean_edge_nm": "length",
    "protrusion_trim_nm": "length",
    "voxel_nm": "parameter",
    "native_voxel_nm": "parameter",
    "native_voxel_": "parameter",
    "working_voxel_nm": "parameter",
    # The wider suite's statistics: medians and intervals in each metric's own unit (fractions,
    # nm, 1/nm, cells per um^3), so significant digits; the consilience table's gaps in nm.
    "chem_median": "value",
    "chem_ci_": "value",
    "hpf_median": "value",
    "hpf_ci_": "value",
    "diff_median": "value",
    "diff_ci_": "value",
    "mw_u": "parameter",
    "mw_p": "pvalue",
    "mw_q": "pvalue",
    "cliff_delta": "delta",
    "m5_": "value",   # as the suite's statistics print the same medians (105, not 104.9)
    "m8_": "gap",
    "m5_over_m8_": "ratio",
    "m5_delta": "delta",
    "m8_delta": "delta",
    # The wider suite per crop (crop pages), in significant digits as the suite's statistics
    # print their medians and intervals, so that a crop's value and a group's quartile that is
    # that crop's value read alike on its page and on Results (9.17 nm, not 9.2 beside 9.17):
    # a share of 0.000685 must not read 0.001 either.
    "full_percentiles_nm": "value",
    "narrow_percentiles_nm": "value",
    "narrow_mean_nm": "value",
    "narrow_std_nm": "value",
    "percentiles_nm": "value",
    "ecs_fraction": "value",
    "narrow_fraction": "value",
    "contact_fractions": "value",
    "cell_fraction": "value",
    "sa_v_ecs_per_nm": "value",
    "cell_density_per_um3": "value",
    # In significant digits, as the suite's tables print its medians (12.9, not 12.90).
    "roughness_rms_nm": "value",
    "protrusion_density_per_um2": "value",
    "indentation_density_per_um2": "value",
    "fraction_": "value",
    "protrusion_count": "count",
    "indentation_count": "count",
    "extrema_area_um2": "value",
}


def kind_of(column: str) -> str:
    """The display kind of a store column, by its longest matching name prefix.

    Raises KeyError for a column that has no declared kind, so that a new column cannot reach a
    page with an accidental rounding.
    """
    return _kind_of(column, tuple(COLUMN_KINDS.items()))


@functools.lru_cache(maxsize=4096)
def _kind_of(column: str, kinds: tuple[tuple[str, str], ...]) -> str:
    # Remembered per column (a render asks some 20,000 times, for a few hundred columns), and
    # per state of COLUMN_KINDS, so that a kind declared later is found.
    best = None
    for prefix, kind in kinds:
        if column.startswith(prefix) and (best is None or len(prefix) > len(best[0])):
            best = (prefix, kind)
    if best is None:
        raise KeyError(f"no display kind declared for column {column!r} (add it to COLUMN_KINDS)")
    return best[1]


#: Significant digits a parameter keeps: all a configured value can mean (a float carries 15 to
#: 17), less the last few, which hold the noise of a scaling such as 0.07 * 100 = 7.000000000000001.
PARAMETER_DIGITS = 12


def _shortest(number: float) -> str:
    """A parameter in the shortest form that gives its value to :data:`PARAMETER_DIGITS`
    significant digits, in fixed point (0.1234567, 2560000, 95) unless it is very small or
    large (1e-07, 2.5e+16)."""
    rounded = float(f"{number:.{PARAMETER_DIGITS}g}") + 0.0   # + 0.0: never "-0"
    if rounded == 0 or 1e-6 <= abs(rounded) < 1e15:
        return np.format_float_positional(rounded, trim="-")
    return f"{rounded:.{PARAMETER_DIGITS}g}"


def fmt(value: Any, kind: str) -> str:
    """Round ``value`` for display as a quantity of ``kind`` (see the module table).

    >>> fmt(0.0030754625, "curvature"), fmt(-2.304794, "length"), fmt(7, "count")
    ('0.00308', '-2.30', '7')
    >>> fmt(float("nan"), "gap")
    'n/a'
    """
    if kind not in KINDS:
        raise KeyError(f"unknown number kind {kind!r} (known: {', '.join(KINDS)})")
    if value is None or value is pd.NA:   # pd.NA: a missing value of a nullable integer column
        return MISSING
    if kind == "count" and isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return str(int(value))  # exactly: a cell id may exceed the 2^53 a float holds
    number = float(value)
    if math.isnan(number):
        return MISSING
    if math.isinf(number):
        return "inf" if number > 0 else "-inf"
    if kind in ("percent", "percent_parameter"):
        number *= 100.0
    if kind in ("parameter", "percent_parameter"):
        return _shortest(number)
    if kind == "count":
        if number != round(number):
            raise ValueError(f"a count must be a whole number, got {value!r}")
        return str(int(round(number)))
    places = KINDS[kind]
    if kind == "curvature" and abs(number) < CURVATURE_ZERO_BELOW:
        number = 0.0
    if kind in SIGNIFICANT and number == 0:
        # A zero has no significant digits to show: "0.000" beside a "0.0000102" of the same
        # column reads as the larger of the two.
        return "0"
    if kind in SIGNIFICANT:
        # Round to the significant digits first (0.0009996 becomes 0.00100, not 0.001000), then
        # print that value with exactly as many decimals as those digits need.
        rounded = float(f"{number:.{places - 1}e}")
        if abs(rounded) < SCIENTIFIC_BELOW:
            # Float noise around zero (a median H of 1e-13 on a flat patch) in fixed point would
            # be a row of zeros wide enough to push a table off a phone's screen. The rounded
            # value decides, so 9.9996e-07 and 1e-06, the same three digits, print alike.
            return f"{number:.{places - 1}e}"
        places = max(0, places - 1 - math.floor(math.log10(abs(rounded))))
    text = f"{number:.{places}f}"
    if kind == "pvalue" and number > 0 and float(text) == 0:
        return P_BELOW
    # Never show "-0.00": a value that rounds to zero is zero.
    if text.lstrip("-").strip("0.") == "":
        text = text.lstrip("-")
    return text


def fmt_beside(value: float, kind: str, threshold: float) -> str:
    """:func:`fmt`, with as many more digits as it takes for the printed value to fall on the
    same side of ``threshold`` as ``value`` itself: a sentence saying that two p-values "fall
    on opposite sides of 0.05" cannot print one of them, 0.04975, as 0.050.

    >>> fmt_beside(0.04975, "pvalue", 0.05), fmt_beside(0.057, "pvalue", 0.05)
    ('0.0498', '0.057')
    """
    text = fmt(value, kind)
    number = float(value)
    if not math.isfinite(number) or number == threshold:
        return text
    below = number < threshold
    # Up to 16 decimals: a double distinguishes any two values that far, and a value that
    # still prints as the threshold then is the threshold to a double's precision.
    places = len(text.split(".")[1]) if "." in text else 0
    while text not in (MISSING, P_BELOW) and (float(text) < threshold) != below and places < 16:
        places += 1
        text = f"{number:.{places}f}"
    return text


#: How much wider than the interval itself a printed bracket may be (:func:`fmt_bracket`).
BRACKET_SLACK = 0.02


def fmt_bracket(lo: float, hi: float) -> tuple[str, str]:
    """An interval [lo, hi] of positive numbers printed as a bracket that still holds it: the
    lower end rounded down and the upper end rounded up, at the fewest significant digits (3 or
    more) that widen it by at most :data:`BRACKET_SLACK` of its width. Used where a page states
    the range a value is pinned to, so that its printed ends never exclude a value inside."""
    if not (0 < lo <= hi) or not math.isfinite(hi):
        raise ValueError(f"fmt_bracket needs 0 < lo <= hi, got {lo!r}, {hi!r}")
    for digits in range(3, 16):
        exponent = math.floor(math.log10(hi))
        places = max(0, digits - 1 - exponent)
        scale = 10.0 ** places
        low, high = math.floor(lo * scale) / scale, math.ceil(hi * scale) / scale
        if high - low <= (1 + BRACKET_SLACK) * (hi - lo):
            break
    return f"{low:.{places}f}", f"{high:.{places}f}"
