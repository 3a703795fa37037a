"""The wider metric suite the study compares Metric 8 with (SPEC section 2), one row per crop.

Voxel metrics of the whole crop, each computed at the crop's *native* voxel size and
*resolution-matched* (every crop brought to one common voxel, :attr:`SuiteParams.matched_voxel_nm`,
8 nm in the study, so that a difference between crops is not a voxel-size effect). The column
names are the study's (``reference/ecs-analysis/results/native_*.csv``), so a published table is a
valid store table and the project's own rows can be set beside it.

Volume fraction (``volume_fraction``)
    ECS voxels / all voxels, and the cell fraction: voxels labelled as a cell (and not ECS) / all
    voxels. Voxels that are neither are counted apart (``unlabelled_voxels``); in the study's own
    table cell + ECS = all for 54 of its 55 crops.

ECS width (``ecs_width``)
    w(v), for every ECS voxel v: the Euclidean distance (nm, voxel centre to voxel centre) to the
    nearest voxel that is not ECS, exact (the ``edt`` package, after Felzenszwalb & Huttenlocher
    2012). An ECS voxel beside a membrane has w = one voxel edge, so w is a half-width rounded up to the grid. Crop
    faces are not walls: the distance runs to the nearest non-ECS voxel *inside* the crop, and
    what lies beyond a face is unknown, so near a face w can only overestimate (a wall just
    outside is unseen); nothing is clipped. Percentiles p10/p25/p50/p75/p90 over every ECS voxel
    and over the "narrow" ones (w < :attr:`SuiteParams.narrow_width_nm`, 200 nm), the narrow ones'
    mean and standard deviation (population, ddof = 0), and the narrow fraction. A crop that is
    ECS throughout has no w (NaN).

Voronoi gap, "Metric 5" (``voronoi_gap``)
    Every voxel is given the id of its nearest cell voxel (Euclidean, scipy's exact feature
    transform; ties go to the voxel scipy's transform returns). Every pair of face-adjacent ECS
    voxels owned by different cells is a *boundary face*, with gap = w(v1) + s + w(v2), s the
    voxel edge across the face. Two flat membranes with n ECS voxels between them read (n + 1) s:
    the distance between the two cells' voxel centres, one voxel more than the n s of ECS, so the
    figure is an upper bound, and since a boundary face needs two ECS voxels its floor is 3 s
    (24 nm at 8 nm). Per crop: the faces' min, mean, SD (ddof = 0), percentiles, and the fraction
    of faces with gap strictly below each of :attr:`SuiteParams.contact_thresholds_nm`
    (20, 40, 80, 160 and 320 nm; column ``contact_fractions_p<T>``).

Surface to volume (``sa_v``)
    For every cell, its volume (voxels x voxel volume) and its membrane area counted in voxel
    faces (6-neighbourhood, each face its own area on an anisotropic grid): faces against an ECS
    voxel not of the same cell (ECS-facing), against another cell (cell-cell), and on the crop's
    own faces (outer). S/V = the ECS-facing area / the cell volume, both pooled over the cells of
    at least :attr:`SuiteParams.min_cell_volume_nm3` (2.56e6 nm^3, a cube of about 137 nm, so
    fragments cut by the crop faces do not dominate); cell density = those cells per um^3 of crop.

Roughness and protrusion density (``topology``)
    The crop's ECS-facing membrane, every cell of the minimum volume surfaced as Metric 8
    surfaces its one cell: the RMS deviation from itself smoothed at 30, 60 and 120 nm, and the
    local extremes of the deviation from a 200 nm smoothing, per um^2 (see
    :mod:`sitegen.analysis.roughness`), and the curvature shares of the study's table: the
    percentiles of Metric 8's 1-ring H on that membrane and its convex, concave and flat shares.

Numbers are computed in float64 and percentiles with numpy's default (linear) rule, as the
per-crop statistics of Metric 8. Everything here is a pure function of arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import edt
import numpy as np
from scipy import ndimage

from ..errors import AnalysisError
from .grid import to_working_grid
from .params import _doc
from .roughness import membrane_topology

__all__ = [
    "SuiteParams",
    "SUITE_METRICS",
    "PERCENTILES",
    "volume_fraction",
    "ecs_width",
    "nearest_cell",
    "voronoi_gap",
    "surface_to_volume",
    "matched_grid",
    "suite_rows",
]

#: The percentiles reported for the ECS width and the Voronoi gap.
PERCENTILES = (10, 25, 50, 75, 90)


@dataclass(frozen=True)
class SuiteParams:
    """Parameters of the wider metric suite; each default is the study's (SPEC section 2)."""

    matched_voxel_nm: float = _doc(
        "The common voxel edge every crop is brought to for the resolution-matched metrics (nm). "
        "Finer crops are box-downsampled as for the working grid (block mean of the binary masks "
        "thresholded at 0.5, cell ids by block majority); coarser crops stay as they are.",
        default=8.0,
    )
    narrow_width_nm: float = _doc(
        "ECS voxels with a width w below this are the 'narrow' ones, summarised apart (nm).",
        default=200.0,
    )
    min_cell_volume_nm3: float = _doc(
        "Cells smaller than this are left out of the surface-to-volume ratio and the cell "
        "density (nm^3).",
        default=2.56e6,
    )
    contact_thresholds_nm: tuple[float, ...] = _doc(
        "The Voronoi gap's contact fractions: the share of boundary faces with a gap below each "
        "of these (nm).",
        default=(20.0, 40.0, 80.0, 160.0, 320.0),
    )
    roughness_scales_nm: tuple[float, ...] = _doc(
        "Roughness: the RMS deviation of the membrane from itself smoothed at each of these "
        "Gaussian scales (nm).",
        default=(30.0, 60.0, 120.0),
    )
    protrusion_smoothing_nm: float = _doc(
        "Protrusions and indentations are extremes of the deviation from the membrane smoothed "
        "at this Gaussian scale (nm).",
        default=200.0,
    )
    protrusion_amplitude_nm: float = _doc(
        "A protrusion (indentation) deviates by more than this outward (inward) (nm).",
        default=10.0,
    )
    protrusion_radius_nm: float = _doc(
        "... and is the largest (smallest) deviation within this distance (nm).",
        default=100.0,
    )
    flat_curvature_per_nm: float = _doc(
        "Membrane with |H| at or below this counts as flat in the curvature shares; above it, "
        "convex (H > 0) or concave (H < 0) (1/nm). The study does not state its cut; its table "
        "fixes it: in every one of its 55 crops the flat share lies between the |H| quartiles "
        "only for a cut between 0.0019998 and 0.0020117 /nm.",
        default=0.002,
    )
    curvature_face_trim_nm: float = _doc(
        "The curvature shares are read on membrane farther than this from every crop face, "
        "Metric 8's trim of its curvature channel (sigma_d) (nm).",
        default=60.0,
    )

    @classmethod
    def field_docs(cls) -> dict[str, str]:
        """Each parameter's name and meaning, in declaration order."""
        return {f.name: f.metadata.get("doc", "") for f in fields(cls)}

    def __post_init__(self) -> None:
        for name in ("matched_voxel_nm", "narrow_width_nm", "min_cell_volume_nm3",
                     "protrusion_smoothing_nm", "protrusion_amplitude_nm", "protrusion_radius_nm",
                     "flat_curvature_per_nm"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if not (self.curvature_face_trim_nm >= 0 and math.isfinite(self.curvature_face_trim_nm)):
            raise ValueError(f"curvature_face_trim_nm must be a finite number >= 0, got "
                             f"{self.curvature_face_trim_nm!r}")
        for name in ("contact_thresholds_nm", "roughness_scales_nm"):
            values = tuple(float(v) for v in getattr(self, name))
            if not values or any(not (v > 0 and math.isfinite(v)) for v in values) \
                    or list(values) != sorted(set(values)):
                raise ValueError(f"{name} must be positive and increasing, each finite, got "
                                 f"{getattr(self, name)!r}")
            object.__setattr__(self, name, values)


#: The suite's metrics, in the order of the study's tables.
SUITE_METRICS = ("volume_fraction", "ecs_width", "voronoi_gap", "sa_v", "topology")


def _spacing(voxel_size_nm) -> np.ndarray:
    s = np.asarray(voxel_size_nm, float)
    if s.shape != (3,) or not np.all(s > 0):
        raise AnalysisError(f"voxel_size_nm must be three positive numbers, got {voxel_size_nm!r}")
    return s


def _voxel_nm(s: np.ndarray) -> float:
    # The column the study calls voxel_nm: the edge of its isotropic voxels. On an anisotropic
    # grid the largest edge is given (it sets the gap floor along that axis).
    return float(s.max())


def _pct(values: np.ndarray, prefix: str) -> dict[str, float]:
    if values.size == 0:
        return {f"{prefix}_p{q}": float("nan") for q in PERCENTILES}
    got = np.percentile(values, PERCENTILES)
    return {f"{prefix}_p{q}": float(v) for q, v in zip(PERCENTILES, got)}


def _masks(cells, ecs) -> tuple[np.ndarray, np.ndarray]:
    cells = np.asarray(cells)
    ecs = np.asarray(ecs, dtype=bool)
    if cells.ndim != 3 or ecs.shape != cells.shape:
        raise AnalysisError(f"cells and ecs must be 3-D arrays of one shape, got {cells.shape} "
                            f"and {ecs.shape}")
    return cells, ecs


# ---------------------------------------------------------------------------------------------
# Volume fraction

def volume_fraction(cells, ecs, voxel_size_nm) -> dict[str, float]:
    """ECS and cell volume fractions of a crop (see the module docstring)."""
    cells, ecs = _masks(cells, ecs)
    s = _spacing(voxel_size_nm)
    total = int(ecs.size)
    n_ecs = int(np.count_nonzero(ecs))
    n_cell = int(np.count_nonzero((cells != 0) & ~ecs))
    um3 = float(np.prod(s)) / 1e9
    return {
        "voxel_nm": _voxel_nm(s),
        "total_voxels": total,
        "ecs_voxels": n_ecs,
        "cell_voxels": n_cell,
        "unlabelled_voxels": total - n_ecs - n_cell,
        "ecs_fraction": n_ecs / total,
        "cell_fraction": n_cell / total,
        "ecs_volume_um3": n_ecs * um3,
        "cell_volume_um3": n_cell * um3,
        "total_volume_um3": total * um3,
    }


# ---------------------------------------------------------------------------------------------
# ECS width

def _width_field(ecs: np.ndarray, s: np.ndarray) -> np.ndarray:
    """w squared at every voxel, float32 (0 outside the ECS; inf everywhere when the crop is all
    ECS): read it with :func:`_root`.

    The squared distance comes from ``edt``; its root is taken in float64 only where a value is
    read, so that w on an isotropic grid is exactly s sqrt(k) (k an integer, exact in float32
    below 2^24), as the study's float64 figures are, while the field costs 4 bytes a voxel.
    """
    field = np.ascontiguousarray(ecs, dtype=bool)
    if field.all():
        return np.full(field.shape, np.inf, dtype=np.float32)
    return edt.edtsq(field, anisotropy=tuple(float(v) for v in s), black_border=False, parallel=2)


def _root(squared: np.ndarray) -> np.ndarray:
    """w from values of :func:`_width_field`, in float64."""
    return np.sqrt(squared, dtype=np.float64)


def ecs_width(ecs, voxel_size_nm, *, params: SuiteParams | None = None,
              width: np.ndarray | None = None) -> dict[str, float]:
    """Percentiles of the ECS half-width w over the crop's ECS voxels (see the module docstring).

    ``width`` may pass a precomputed :func:`_width_field` (the Voronoi gap uses the same one).
    """
    p = params or SuiteParams()
    ecs = np.asarray(ecs, dtype=bool)
    s = _spacing(voxel_size_nm)
    w_all = _width_field(ecs, s) if width is None else width
    w = _root(w_all[ecs])
    w = w[np.isfinite(w)]
    narrow = w[w < p.narrow_width_nm]
    n = int(np.count_nonzero(ecs))
    row: dict[str, float] = {
        "voxel_nm": _voxel_nm(s),
        "n_ecs_voxels": n,
        "n_narrow_voxels": int(narrow.size),
        "narrow_fraction": narrow.size / w.size if w.size else float("nan"),
    }
    row.update(_pct(w, "full_percentiles_nm"))
    row.update(_pct(narrow, "narrow_percentiles_nm"))
    row["narrow_mean_nm"] = float(narrow.mean()) if narrow.size else float("nan")
    row["narrow_std_nm"] = float(narrow.std()) if narrow.size else float("nan")
    return row


# ---------------------------------------------------------------------------------------------
# Voronoi gap ("Metric 5")

#: Padding (voxels, along axes 0, 1, 2) of the feature transform's arrays: it holds no cell,
#: and keeps their strides off powers of two (see :func:`nearest_cell`).
_FT_PAD = (1, 1, 0)


def nearest_cell(cells, voxel_size_nm) -> np.ndarray:
    """The id of the nearest cell voxel at every voxel (Euclidean, in nm); 0 when no cell exists.

    A cell voxel owns itself. Uses scipy's exact feature transform with int32 indices (12 bytes
    a voxel), gathered plane by plane.
    """
    cells = np.asarray(cells)
    s = _spacing(voxel_size_nm)
    inside = cells != 0
    if not inside.any():
        return np.zeros(cells.shape, dtype=cells.dtype)
    # The transform's arrays keep the crop's logical axes (z, y, x) but lie in memory as
    # (x, z, y), each voxel's three indices side by side. scipy's transform runs its passes along
    # axes 0 and 1 within planes of fixed x and its last pass along x, a line per (z, y), so this
    # order keeps each pass's memory local: 1.5-2.1x faster on benchmarks/bench_suite.py's 512^3
    # crop than C order. The transform works on logical indices and coordinates alone, so its
    # scan order, its ties and its indices are those of the plain C-order transform. The
    # padding, which holds no cell and so changes no nearest voxel, keeps the strides off powers
    # of two, which otherwise hit the same cache sets (about 2.3x slower on a 256^3 or 512^3
    # crop). tests/test_suite_metrics.py checks the owners against the plain transform, voxel
    # for voxel.
    z, y, x = cells.shape
    shape = (z + _FT_PAD[0], y + _FT_PAD[1], x + _FT_PAD[2])
    field = np.ones((shape[2], shape[0], shape[1]), dtype=bool).transpose(1, 2, 0)
    np.logical_not(inside, out=field[:z, :y, :x])
    indices = np.empty((shape[2], shape[0], shape[1], 3), dtype=np.int32).transpose(3, 1, 2, 0)
    ndimage.distance_transform_edt(field, sampling=s, return_distances=False,
                                   return_indices=True, indices=indices)
    del field
    # The owners are allocated once the transform's own temporaries are gone (its peak), and
    # gathered one plane at a time: fancy indexing widens the int32 indices to 8 bytes each, 24
    # bytes a voxel for the whole crop at once.
    owner = np.empty(cells.shape, dtype=cells.dtype)
    for k in range(z):
        owner[k] = cells[indices[0, k, :y, :x], indices[1, k, :y, :x], indices[2, k, :y, :x]]
    return owner


def _boundary_faces(ecs: np.ndarray, owner: np.ndarray, w: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Gap (nm) of every face between two ECS voxels owned by different cells (``w`` squared, as
    :func:`_width_field` gives it)."""
    gaps = []
    for axis in range(3):
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis] = slice(None, -1)
        hi[axis] = slice(1, None)
        lo, hi = tuple(lo), tuple(hi)
        face = ecs[lo] & ecs[hi] & (owner[lo] != owner[hi]) & (owner[lo] != 0) & (owner[hi] != 0)
        gaps.append(_root(w[lo][face]) + s[axis] + _root(w[hi][face]))
    return np.concatenate(gaps) if gaps else np.empty(0)


def voronoi_gap(cells, ecs, voxel_size_nm, *, params: SuiteParams | None = None,
                width: np.ndarray | None = None) -> dict[str, float]:
    """Metric 5: the gap across every ECS face that separates two cells' Voronoi regions."""
    p = params or SuiteParams()
    cells, ecs = _masks(cells, ecs)
    s = _spacing(voxel_size_nm)
    w = _width_field(ecs, s) if width is None else width
    owner = nearest_cell(cells, s)
    gap = _boundary_faces(ecs, owner, w, s)
    gap = gap[np.isfinite(gap)]
    row: dict[str, float] = {"voxel_nm": _voxel_nm(s), "n_boundary_faces": int(gap.size)}
    empty = gap.size == 0
    row["gap_min_nm"] = float("nan") if empty else float(gap.min())
    row["gap_mean_nm"] = float("nan") if empty else float(gap.mean())
    row["gap_std_nm"] = float("nan") if empty else float(gap.std())
    row.update(_pct(gap, "percentiles_nm"))
    for t in p.contact_thresholds_nm:
        row[f"contact_fractions_p{t:g}"] = float("nan") if empty else float(np.mean(gap < t))
    return row


# ---------------------------------------------------------------------------------------------
# Surface to volume

def _compact_ids(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ids present, sorted; each voxel's index into them), without sorting the whole volume
    when the ids are small enough for a look-up table."""
    lo, hi = int(cells.min()), int(cells.max())
    if lo >= 0 and hi < (1 << 24):
        present = np.bincount(cells.ravel(), minlength=hi + 1) > 0
        ids = np.flatnonzero(present).astype(cells.dtype)
        lut = np.zeros(hi + 1, dtype=np.int32)
        lut[ids] = np.arange(ids.size, dtype=np.int32)
        return ids, lut[cells]
    ids, compact = np.unique(cells, return_inverse=True)
    return ids, compact.reshape(cells.shape).astype(np.int32)


def surface_to_volume(cells, ecs, voxel_size_nm, *,
                      params: SuiteParams | None = None) -> dict[str, float]:
    """ECS-facing membrane area over cell volume, pooled over the cells that pass the size cut."""
    p = params or SuiteParams()
    cells, ecs = _masks(cells, ecs)
    s = _spacing(voxel_size_nm)
    ids, compact = _compact_ids(cells)
    k = ids.size
    face_area = np.array([s[1] * s[2], s[0] * s[2], s[0] * s[1]])
    ecs_faces = np.zeros(k)
    cell_faces = np.zeros(k)
    outer = np.zeros(k)
    for axis in range(3):
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis] = slice(None, -1)
        hi[axis] = slice(1, None)
        a, b = compact[tuple(lo)], compact[tuple(hi)]
        ea, eb = ecs[tuple(lo)], ecs[tuple(hi)]
        differ = a != b
        # A cell voxel's face against an ECS voxel that is not the same cell; face by face.
        ecs_faces += face_area[axis] * (np.bincount(a[differ & eb], minlength=k)
                                        + np.bincount(b[differ & ea], minlength=k))
        both = differ & (ids[a] != 0) & (ids[b] != 0)
        cell_faces += face_area[axis] * (np.bincount(a[both], minlength=k)
                                         + np.bincount(b[both], minlength=k))
        first = [slice(None)] * 3
        last = [slice(None)] * 3
        first[axis] = 0
        last[axis] = -1
        outer += face_area[axis] * (np.bincount(compact[tuple(first)].ravel(), minlength=k)
                                    + np.bincount(compact[tuple(last)].ravel(), minlength=k))
    volume = np.bincount(compact.ravel(), minlength=k) * float(np.prod(s))
    is_cell = ids != 0
    passing = is_cell & (volume >= p.min_cell_volume_nm3)
    total_volume_um3 = cells.size * float(np.prod(s)) / 1e9
    v = float(volume[passing].sum())
    sa = float(ecs_faces[passing].sum())
    return {
        "voxel_nm": _voxel_nm(s),
        "n_cells_total": int(is_cell.sum()),
        "n_cells_passing": int(passing.sum()),
        "total_cell_volume_nm3": v,
        "total_ecs_facing_sa_nm2": sa,
        "total_cell_cell_sa_nm2": float(cell_faces[passing].sum()),
        "total_outer_sa_nm2": float(outer[passing].sum()),
        "cell_density_per_um3": int(passing.sum()) / total_volume_um3,
        "sa_v_ecs_per_nm": sa / v if v > 0 else float("nan"),
    }


# ---------------------------------------------------------------------------------------------
# Native and resolution-matched rows

def matched_grid(cells, ecs, voxel_size_nm, *, params: SuiteParams | None = None):
    """The crop on the matched grid: (cells, ecs, voxel_size_nm, coarse).

    Only whole matched voxels are kept: along an axis whose extent is not a whole number of
    matched edges, what lies beyond the last whole one (less than one matched edge, e.g. 4 nm
    of a 4 nm crop 21 voxels wide, or 1 nm of a 5 nm crop 77 voxels wide) is left out, so that
    every matched voxel stands for its full volume in the fractions, areas and densities. With
    a whole factor (2, 4, 8 nm native) that is exact; with a fractional one the last whole
    matched voxel is resampled from the native voxels that overlap it, the one straddling its
    far edge included, as the working grid does, and the partial matched voxel the resampling
    makes beyond it is dropped.
    """
    p = params or SuiteParams()
    cells, ecs = np.asarray(cells), np.asarray(ecs, dtype=bool)
    native = np.asarray(voxel_size_nm, float)
    keep, whole = [], []
    for n, a in zip(cells.shape, native):
        if a >= p.matched_voxel_nm:
            keep.append(n)
            whole.append(None)
            continue
        count = max(1, math.floor(n * a / p.matched_voxel_nm + 1e-9))
        whole.append(count)
        keep.append(min(n, max(1, int(math.ceil(count * p.matched_voxel_nm / a - 1e-9)))))
    box = tuple(slice(0, k) for k in keep)
    grid = to_working_grid(cells[box], ecs[box], voxel_size_nm,
                           working_voxel_nm=p.matched_voxel_nm)
    cut = tuple(slice(0, k) for k in whole)
    return grid.cells[cut], grid.ecs[cut], tuple(grid.voxel_size_nm), grid.coarse


def _rows_at(cells, ecs, s, p: SuiteParams, sigma: float) -> dict[str, dict[str, float]]:
    w = _width_field(ecs, s)
    return {
        "volume_fraction": volume_fraction(cells, ecs, s),
        "ecs_width": ecs_width(ecs, s, params=p, width=w),
        "voronoi_gap": voronoi_gap(cells, ecs, s, params=p, width=w),
        "sa_v": surface_to_volume(cells, ecs, s, params=p),
        "topology": {"voxel_nm": _voxel_nm(s),
                     **membrane_topology(cells, ecs, s, p, surface_sigma_vox=sigma)},
    }


def suite_rows(cells, ecs, voxel_size_nm, *, params: SuiteParams | None = None,
               surface_sigma_vox: float = 1.5) -> dict[str, dict[str, float]]:
    """Every suite metric of one crop, native and resolution-matched.

    ``surface_sigma_vox`` is the Gaussian (in voxels of each grid) with which the roughness
    surfaces every cell, Metric 8's ``[analysis] surface_sigma_vox`` in a build.

    Returns
    -------
    dict
        ``"native_<metric>"`` and ``"matched_<metric>"`` (metric in :data:`SUITE_METRICS`) ->
        that metric's columns. Every row carries ``voxel_nm`` (the grid it was measured on); the
        matched rows also carry ``native_voxel_nm``, ``analysis_voxel_nm`` and ``coarse`` (the
        crop's native voxel is coarser than the matched one, so it was left as it is).
    """
    p = params or SuiteParams()
    cells, ecs = _masks(cells, ecs)
    if cells.size and cells.dtype.kind in "if" and cells.min() < 0:
        # As Metric 8 refuses them: each metric would otherwise read a negative id its own way.
        raise AnalysisError(f"the 'cell' labels hold a negative id ({cells.min()}); ids are "
                            "0 (no cell) or positive")
    s = _spacing(voxel_size_nm)
    native = _rows_at(cells, ecs, s, p, surface_sigma_vox)
    out = {f"native_{k}": v for k, v in native.items()}
    mc, me, ms, coarse = matched_grid(cells, ecs, s, params=p)
    ms = np.asarray(ms, float)
    # A crop already at (or coarser than) the matched voxel is its own matched grid.
    same = np.array_equal(ms, s)
    matched = {k: dict(v) for k, v in native.items()} if same else _rows_at(mc, me, ms, p, surface_sigma_vox)
    for k, v in matched.items():
        v.update({"native_voxel_nm": _voxel_nm(s), "analysis_voxel_nm": _voxel_nm(ms),
                  "coarse": bool(coarse)})
        out[f"matched_{k}"] = v
    return out
