"""Membrane roughness, protrusion density and curvature shares of a whole crop (SPEC section 2,
the wider suite).

Every cell of at least :attr:`SuiteParams.min_cell_volume_nm3` is surfaced as Metric 8 surfaces
its one cell (Gaussian of 1.5 voxels, marching cubes at 0.5), and its ECS-facing vertices (an ECS
voxel within one voxel, max-norm) form the crop's membrane. On it:

Deviation from the membrane smoothed at scale s
    The membrane "smoothed at s" is the 0.5 level set of the cell's indicator blurred with a
    Gaussian of sigma s: a sinusoid of wavelength L keeps exp(-2 pi^2 s^2 / L^2) of its amplitude,
    the attenuation that defines a Gaussian scale (for a flat membrane; a curved one also shrinks,
    see below). The deviation d_s(v) of a vertex is its signed
    distance to that surface, positive outside (sticking into the ECS). Near the surface, where
    the blurred indicator f_s(v) lies in [0.05, 0.95], d_s = -s Phi^-1(f_s(v)) (Phi the normal
    distribution function): exact for a plane, sub-voxel everywhere, since f_s is interpolated
    (cubic splines on a coarsened grid, trilinear on the voxels). Farther away (|d_s| > 1.64 s)
    the plane model no longer holds and d_s is the distance to the nearest vertex of the smoothed
    surface's own mesh, signed by f_s; that mesh is cut on the blur's grid (at most s / 3 a
    side), small beside |d_s|. A cell that vanishes at scale s (its blurred mask never reaches
    0.5) has no smoothed surface there and is left out of that scale.

Roughness
    The area-weighted RMS of d_s over the membrane, for s in :attr:`SuiteParams.roughness_scales_nm`
    (30, 60 and 120 nm), vertex areas one third of the adjacent faces' areas.

Protrusions and indentations
    A protrusion is a vertex whose deviation from the membrane smoothed at
    :attr:`SuiteParams.protrusion_smoothing_nm` (200 nm) is the largest within
    :attr:`SuiteParams.protrusion_radius_nm` (100 nm, Euclidean, on the same cell; ties to the
    lower vertex index) and exceeds the lowest deviation of that ball by more than
    :attr:`SuiteParams.protrusion_amplitude_nm` (10 nm): the amplitude is read within 100 nm, not
    from zero, because the smoothed surface of a curved cell lies inside it (a smooth ball of
    1 um reads +40 nm everywhere, see :func:`local_extrema`). An indentation is the same inward.
    Extremes are counted on the membrane measured at 200 nm (below) and judged against their
    whole ball, which may reach into the band beyond; the densities are counts per um^2 of the
    counted membrane.

    The roughness keeps the curvature shift: the deviation of a smooth ball of radius R at
    scale s is about s^2 / R, so larger scales read curved cells as rougher. That is what
    "deviation from itself smoothed" means (a mesh smoothed by Laplacian steps shrinks the same
    way); compare crops of like cell size.

Curvature shares
    The published mean curvature H of Metric 8 (1-ring cotangent, sign calibrated on a 400 nm
    sphere pushed through this module's own surface step) at every membrane vertex farther than
    :attr:`SuiteParams.curvature_face_trim_nm` (60 nm, Metric 8's curvature trim) from each crop
    face, pooled over the crop's cells, one value per vertex as in Metric 8's per-crop
    statistics: the percentiles of |H| and of H, the standard deviation of |H| (the study labels
    its column "|H| std"), the |H| interquartile range, and the shares of convex
    (H > :attr:`SuiteParams.flat_curvature_per_nm`), concave (H < -that) and flat vertices.
    The standard deviation follows the rare vertices of marching cubes' sliver triangles, whose
    tiny area gives an |H| of up to hundreds per nm; the IQR is the robust spread.

Volume faces
    The blur extends the crop beyond a face by repeating the voxels on it (scipy's ``nearest``
    mode, edge replication), so a membrane that runs into a face is not capped there, and
    marching cubes leaves the surface open at the face. The replication still bends a membrane
    that meets the face at a slant, within
    about the blur's reach, so each scale s is read only on vertices farther than
    :data:`TRIM_SCALES` s from every face (and always :data:`FACE_TRIM_VOX` voxels, Metric 8's cap
    trim). Measured on a tilted slab: without the band the 120 nm roughness of a flat membrane
    reads 4.8 nm; with 1 s 1.1 nm, with 1.5 s 0.44 nm (the band chosen), with 2 s 0.15 nm but
    too little membrane left in a 1 um crop for the 200 nm scale.
"""

from __future__ import annotations

import functools
import itertools
import math
from typing import Any

import numpy as np
from scipy import ndimage, special
from scipy.spatial import cKDTree
from skimage import measure

from .curvature import cotan_mean_curvature, curvature_sign
from .patch import ecs_facing_vertices

__all__ = ["membrane_topology", "deviation_from_smoothed", "local_extrema", "curvature_shares",
           "NEAR_F", "CURVATURE_COLUMNS"]

#: f_s within [NEAR_F, 1 - NEAR_F] uses the plane model d = -s Phi^-1(f): |d| < 1.64 s.
NEAR_F = 0.05
#: The blur runs on coarse voxels of at most scale / COARSEN (two of them per sigma; 1.5 is a
#: third faster and lifts the tilted-plane floor at 120 nm from 0.44 to 0.55 nm).
COARSEN = 3.0
#: Sigma of the surface's own Gaussian, in voxels (SPEC section 1, step 3): the default of
#: ``surface_sigma_vox``, which the build takes from ``[analysis] surface_sigma_vox``.
SURFACE_SIGMA_VOX = 1.5
#: The iso-level of the suite's cell surfaces: the level at which a blurred flat membrane
#: stays where it was, as the "smoothed at s" surfaces are 0.5 level sets too. The suite's own,
#: whatever ``[analysis] surface_level`` (Metric 8's) says.
SURFACE_LEVEL = 0.5
#: A vertex faces the ECS when an ECS voxel centre lies within this many voxels (max-norm):
#: Metric 8's test at its default radius, whatever ``[analysis] ecs_facing_radius_vox`` says.
ECS_FACING_RADIUS_VOX = 1
#: A cell's surface blur runs (and marching cubes looks) this many voxels beyond the cell's
#: box, not the whole of its padding: every cube that crosses the level lies within one voxel.
SURFACE_BAND_VOX = 2
#: Where a scale's blur runs on the voxels themselves, the blur that a deviation reads keeps
#: this many voxels around the cell's box (its vertices lie within one voxel of the box, and
#: the trilinear reading touches the next voxel), not the blur's whole reach.
DEVIATION_BAND_VOX = 3
#: Vertices this many voxels or fewer from a crop face are left out (Metric 8's cap trim).
FACE_TRIM_VOX = 2.0
#: A scale s is measured on the membrane farther than TRIM_SCALES * s from every crop face.
TRIM_SCALES = 1.5
#: The curvature columns, in the study's order (:func:`curvature_shares`).
CURVATURE_COLUMNS = (
    "curvature_abs_median_per_nm", "curvature_abs_p25_per_nm", "curvature_abs_p75_per_nm",
    "curvature_signed_median_per_nm", "curvature_signed_p10_per_nm",
    "curvature_signed_p90_per_nm", "curvature_std_per_nm", "curvature_iqr_per_nm",
    "fraction_convex", "fraction_concave", "fraction_flat",
)
#: Radius (nm) and voxel (nm) of the sphere that fixes the sign of H (SPEC section 1, step 4).
CALIBRATION_RADIUS_NM = 400.0
CALIBRATION_VOXEL_NM = 16.0


def _grow(bbox: tuple[slice, ...], pad: int, shape) -> tuple[slice, ...]:
    """A bounding box grown by ``pad`` voxels, clipped to the array."""
    return tuple(slice(max(0, b.start - pad), min(n, b.stop + pad)) for b, n in zip(bbox, shape))


def _bounding_boxes(cells: np.ndarray) -> dict[int, tuple[slice, ...]]:
    """Each cell id's bounding box, in one pass over the crop. Ids are positive; 0 (and
    anything below) is no cell."""
    top = int(cells.max()) if cells.size else 0
    if top <= 0:
        return {}
    if top <= max(1 << 16, cells.size):
        # Ids as labels directly: scipy lists a box per id up to the largest (None where absent).
        # Integer labels are read as they are (a 512^3 crop's int64 copy would be 1 GiB).
        labels = cells if cells.dtype.kind in "iu" else cells.astype(np.int64)
        boxes = ndimage.find_objects(labels, max_label=top)
        return {i + 1: b for i, b in enumerate(boxes) if b is not None}
    ids, inverse = np.unique(cells, return_inverse=True)
    first = int(np.searchsorted(ids, 0, side="right"))   # ids[first:] are the cells
    # Labels 1.. for the cells; no cell (0 and anything below) at or below 0, which scipy skips.
    labels = (inverse.reshape(cells.shape) - (first - 1)).astype(np.int32)
    boxes = ndimage.find_objects(labels)
    return {int(ids[j]): boxes[j - first] for j in range(first, ids.size)}


def _padded_gaussian(core: np.ndarray, pad, sigma, out: np.ndarray | None = None) -> np.ndarray:
    """``gaussian_filter(np.pad(core, pad), sigma, mode="nearest", truncate=4.0)`` in float32,
    the same to the bit, with each axis padded only just before its own pass.

    The padding is zeros, and a line of zeros stays zeros under a blur along it, so a pass need
    not run over the zeros that stand beside the core in the axes still to come: the first pass
    runs on the core padded along its own axis alone, and so on. For a cell's box padded by the
    reach of the 30 nm blur this saves about a quarter of the work. ``out``, when given, is a
    float32 array (or view) of zeros of the padded shape that receives the field."""
    core = np.asarray(core)
    sigma = np.broadcast_to(np.asarray(sigma, float), (core.ndim,))
    pad = [tuple(int(w) for w in p) for p in pad]
    # One array of the padded shape with the core written in; each pass runs in place (as
    # scipy's own gaussian_filter runs its passes) on the view that spans the padding of the
    # axes done so far and of its own, and the core of the axes still to come: the lines that
    # padding axis by axis would have made and blurred, without a copy per axis (about 1.8x
    # faster on a cell's box, the same numbers to the bit).
    field = np.zeros([n + a + b for n, (a, b) in zip(core.shape, pad)], dtype=np.float32) \
        if out is None else out
    inner = tuple(slice(a, a + n) for n, (a, _) in zip(core.shape, pad))
    field[inner] = core
    for axis in range(core.ndim):
        if sigma[axis] > 1e-15:       # gaussian_filter's own rule for an axis left as it is
            view = field[tuple(slice(None) if k <= axis else inner[k] for k in range(core.ndim))]
            ndimage.gaussian_filter1d(view, sigma[axis], axis=axis, mode="nearest",
                                      truncate=4.0, output=view)
    return field


def _block_counts(inside: np.ndarray, m) -> np.ndarray:
    """Each m-block's count of True voxels (``inside``'s shape a whole number of blocks), by
    adding the block's slices axis by axis in the narrowest unsigned integer that holds
    prod(m): whole numbers, so the counts are those of any order of summation (the same to the
    bit as summing the (c, m, c, m, c, m) view), at a fraction of the cost of numpy's reduction
    over an inner axis of a cast."""
    total = int(np.prod(m))
    dtype = np.uint8 if total <= 0xFF else np.uint16 if total <= 0xFFFF else np.int32
    x = inside.view(np.uint8)
    for axis, k in enumerate(int(k) for k in m):
        if k == 1:
            continue
        split = x.reshape(x.shape[:axis] + (x.shape[axis] // k, k) + x.shape[axis + 1:])
        part = [slice(None)] * split.ndim
        part[axis + 1] = 0
        acc = split[tuple(part)].astype(dtype)
        for j in range(1, k):
            part[axis + 1] = j
            acc += split[tuple(part)]
        x = acc
    return x


def _coarsening(scale_nm: float, voxel_nm: np.ndarray) -> np.ndarray:
    """The whole factor m per axis by which the blur at ``scale_nm`` coarsens the voxels."""
    return np.maximum(1, np.floor(scale_nm / (COARSEN * voxel_nm)).astype(int))


def _blurred(labels: np.ndarray, value, region: tuple[slice, ...], scale_nm: float,
             voxel_nm: np.ndarray, mask: np.ndarray | None = None, band: int | None = None):
    """The indicator ``labels == value`` blurred at ``scale_nm``, where the indicator is zero
    outside ``region``, on a grid coarsened by a whole factor m per axis.

    A Gaussian of several voxels is smooth on a coarser grid, so the indicator is block-averaged
    by m (coarse voxels at most a third of the scale; blocks aligned to voxel 0 of ``labels``)
    and blurred there with the Gaussian that, composed with the m-voxel box (variance
    m^2 / 12), has the variance of the asked one. The cost falls by about m^4; the field is read
    back with cubic splines, whose error on a Gaussian sampled at a third of its sigma is below
    1e-3 of the field. Only the region's blocks are averaged; zeros stand around them as far as
    the blur reaches or the array goes, and beyond an array face the field continues as its
    last block (scipy's ``nearest``), so a cell's blur costs its own box, not the crop.
    ``mask``, when given, is ``labels[region] == value`` with ``region`` the value's bounding
    box (no voxel of the value outside it): the indicator of the blocks is then that mask with
    False around it, the same booleans without comparing the labels again at every scale.
    ``band``, when given, keeps only that many blocks of the zeros around the region (not the
    blur's whole reach): a pass's lines then end on a zero that ``nearest`` repeats, so the
    field within the band is the same to the bit, and the field beyond it is left out.
    Returns (field, m, origin): coarse voxel j is centred on fine coordinate j m + origin.
    """
    m = _coarsening(scale_nm, voxel_nm)
    sigma = np.sqrt(np.maximum((scale_nm / voxel_nm) ** 2 - m**2 / 12.0, 0.0)) / m
    reach = np.ceil(4.0 * sigma).astype(int) + 1      # gaussian_filter's radius at truncate=4
    shape = np.asarray(labels.shape)
    lo = np.array([r.start for r in region]) // m     # first block of the region
    hi = -(-np.array([r.stop for r in region]) // m)  # one past its last block
    blocks = -(-shape // m)
    blocks_at = tuple(slice(a * k, min(b * k, n)) for a, b, k, n in zip(lo, hi, m, shape))
    if mask is None:
        inside = labels[blocks_at] == value
    else:
        inside = np.zeros([b.stop - b.start for b in blocks_at], dtype=bool)
        inside[tuple(slice(r.start - b.start, r.stop - b.start)
                     for r, b in zip(region, blocks_at))] = mask
    if np.any(m > 1):
        # A partial last block (at the array's far face) is completed with its face voxels.
        widths = [(0, (-n) % k) for n, k in zip(inside.shape, m)]
        if any(w for _, w in widths):
            inside = np.pad(inside, widths, mode="edge")
        # Each block's count of cell voxels, in integers: a count is a whole number, so the
        # float32 mean is the same to the bit in any order of summation.
        counts = _block_counts(inside, m)
        field = counts.astype(np.float32) / float(np.prod(m))
    else:
        field = inside          # _padded_gaussian writes it into its float32 field as 0 / 1
    if band is not None:
        reach = np.minimum(reach, int(band))
    before, after = np.minimum(lo, reach), np.minimum(blocks - hi, reach)
    field = _padded_gaussian(field, list(zip(before, after)), sigma)
    return field, m, (lo - before) * m + (m - 1) / 2.0


def _deviation(field: np.ndarray, m: np.ndarray, origin: np.ndarray, points_vox: np.ndarray,
               scale_nm: float, voxel_nm: np.ndarray, banded: bool = False):
    """The deviation of points (fine voxel coordinates) from the 0.5 level set of a field of
    :func:`_blurred`. ``banded``: the field is a band of the whole one (``_blurred``'s
    ``band``) that holds every voxel the reading touches; None is returned where the answer
    needs the whole field (the band does not cross 0.5, or a point lies beyond the plane
    model and needs the smoothed surface's mesh)."""
    coarse = (points_vox - origin) / m
    # Cubic splines on a coarsened field; on the voxels themselves (m = 1, a Gaussian of at least
    # two voxels) trilinear reading is within 1 % of a deviation and saves the spline prefilter,
    # which costs as much as the blur.
    order = 1 if np.all(m == 1) else 3
    fv = ndimage.map_coordinates(field, coarse.T, order=order, mode="nearest").astype(np.float64)
    if not field.min() < 0.5 < field.max():
        if banded:
            return None   # the whole field may still cross 0.5 beyond the band
        # The cell vanishes (or fills everything) at this scale: it has no smoothed surface.
        return np.full(len(points_vox), np.nan)
    d = -scale_nm * special.ndtri(np.clip(fv, NEAR_F, 1 - NEAR_F))
    far = (fv < NEAR_F) | (fv > 1 - NEAR_F)
    if banded and far.any():
        return None
    if far.any():
        verts, _, _, _ = measure.marching_cubes(field, 0.5)
        verts_nm = (verts * m + origin) * voxel_nm
        dist, _ = cKDTree(verts_nm).query(points_vox[far] * voxel_nm)
        d[far] = np.where(fv[far] < 0.5, dist, -dist)
    return d


def deviation_from_smoothed(indicator: np.ndarray, points_vox: np.ndarray, scale_nm: float,
                            voxel_nm: np.ndarray) -> np.ndarray:
    """Signed distance (nm, positive outside) of points to the indicator's surface smoothed at
    ``scale_nm`` (see the module docstring). ``points_vox`` are (N, 3) voxel coordinates in the
    indicator's array (voxel centres at integers)."""
    voxel_nm = np.asarray(voxel_nm, float)
    indicator = np.asarray(indicator, dtype=bool)
    whole = tuple(slice(0, n) for n in indicator.shape)
    f, m, origin = _blurred(indicator, True, whole, scale_nm, voxel_nm)
    return _deviation(f, m, origin, np.asarray(points_vox, float), scale_nm, voxel_nm)


def local_extrema(points_nm: np.ndarray, values: np.ndarray, amplitude: float,
                  radius_nm: float, tree: cKDTree | None = None) -> np.ndarray:
    """Indices of the points that are the largest within ``radius_nm`` (ties to the lower index)
    and stand more than ``amplitude`` above the lowest point of that ball, sorted.

    The amplitude is taken within the ball, not from zero: the smoothed surface of a curved
    membrane lies inside it (a sphere of radius R smoothed at s shrinks by about s^2 / R, 40 nm
    for R = 1 um at 200 nm), so every vertex of a smooth cell deviates outward by more than 10 nm
    and a threshold on the deviation itself would count its noise as protrusions. Points are
    binned into cubes of side radius / sqrt(3), inside which any two points are within the
    radius, so only each cube's largest point can be an extreme. A head that another head
    within the radius outranks is no extreme either (that head is a point of its ball), which a
    search among the few heads settles; the rest are checked against every point of their ball.
    ``tree``, when given, is ``cKDTree(points_nm)`` (protrusions and indentations search the
    same points: one tree serves both, the same balls).
    """
    if len(values) == 0:
        return np.empty(0, dtype=np.int64)
    cube = np.floor(points_nm / (radius_nm / math.sqrt(3.0))).astype(np.int64)
    cube -= cube.min(axis=0)
    span = cube.max(axis=0) + 1
    group = (cube[:, 0] * span[1] + cube[:, 1]) * span[2] + cube[:, 2]
    index = np.arange(len(values))
    # Within each cube: largest value first, ties to the lower index.
    order = np.lexsort((index, -values, group))
    heads = order[np.r_[True, group[order][1:] != group[order][:-1]]]
    # Heads among themselves: of two within the radius, the lower (ties: the higher index) loses.
    # On the suite benchmark's membranes this leaves 1.2 % of them for the ball searches below,
    # which were the cost (2.3-2.5 s to 0.7 s over its 72 calls, the same extremes).
    pairs = cKDTree(points_nm[heads]).query_pairs(radius_nm, output_type="ndarray")
    if len(pairs):
        a, b = heads[pairs[:, 0]], heads[pairs[:, 1]]
        a_wins = (values[a] > values[b]) | ((values[a] == values[b]) & (a < b))
        lost = np.zeros(len(values), dtype=bool)
        lost[np.where(a_wins, b, a)] = True
        heads = heads[~lost[heads]]
    if tree is None:
        tree = cKDTree(points_nm)
    out = []
    for chunk in np.array_split(heads, max(1, len(heads) // 2048)):
        # Each head's ball, flattened: `owner` says which head a neighbour belongs to.
        balls = tree.query_ball_point(points_nm[chunk], radius_nm, return_sorted=False)
        sizes = np.fromiter(map(len, balls), dtype=np.int64, count=len(balls))
        near = np.fromiter(itertools.chain.from_iterable(balls), dtype=np.int64,
                           count=int(sizes.sum()))
        owner = np.repeat(np.arange(len(chunk)), sizes)
        top = values[chunk]
        v = values[near]
        rival = (v > top[owner]) | ((v == top[owner]) & (near < chunk[owner]))
        beaten = np.bincount(owner, weights=rival, minlength=len(chunk)) > 0
        # Every ball holds its own head, so none is empty.
        lowest = np.minimum.reduceat(v, np.r_[0, np.cumsum(sizes)[:-1]])
        out.append(chunk[~beaten & (top - lowest > amplitude)])
    return np.sort(np.concatenate(out).astype(np.int64))


def _cell_deviation(cells: np.ndarray, cid: int, bbox: tuple[slice, ...],
                    points_crop_vox: np.ndarray, scale_nm: float,
                    voxel_nm: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """:func:`deviation_from_smoothed` of cell ``cid`` (inside ``bbox``, its bounding box, where
    ``mask`` is ``cells[bbox] == cid`` when given) in the whole crop."""
    if points_crop_vox.size == 0:
        return np.empty(0)
    if np.all(_coarsening(scale_nm, voxel_nm) == 1):
        # On the voxels themselves the reading is trilinear, so it touches the field only at
        # the voxels around each point, all within one voxel of the cell's box (the membrane's
        # vertices are): the blur of a band of DEVIATION_BAND_VOX voxels around the box holds
        # them to the bit (see _blurred's ``band``), at about half the cost of the blur's
        # whole reach at 30 nm on 8 nm voxels. A band that does not cross 0.5 (the whole field
        # may) or a point beyond the plane model (which reads the whole field's mesh) falls
        # back to the whole field, so the deviations are the same to the bit either way.
        f, m, origin = _blurred(cells, cid, bbox, scale_nm, voxel_nm, mask=mask,
                                band=DEVIATION_BAND_VOX)
        d = _deviation(f, m, origin, points_crop_vox, scale_nm, voxel_nm, banded=True)
        if d is not None:
            return d
    f, m, origin = _blurred(cells, cid, bbox, scale_nm, voxel_nm, mask=mask)
    return _deviation(f, m, origin, points_crop_vox, scale_nm, voxel_nm)


def _cell_surface(mask: np.ndarray, sigma_vox: float, pad=((0, 0),) * 3):
    """A cell's surface: its mask, with ``pad`` voxels of background around it, blurred by
    ``sigma_vox`` (beyond a crop face the voxels on it are repeated, so the surface stays open
    there) and
    marching cubes at :data:`SURFACE_LEVEL`. Returns vertices in voxel coordinates of the padded
    mask and faces wound outward, or None when the blurred mask never reaches that level.

    Only the :data:`SURFACE_BAND_VOX` voxels of the padding next to the mask are blurred (the
    rest stays 0) and marched: outside the mask's array the blurred indicator is at most the
    kernel's mass on one side of its centre, (1 - w_0) / 2 < 0.5, so every cube that crosses the
    level has its corners within one voxel of the mask's array, where the band's values are
    those of the whole padding to the bit (a pass's lines reach zeros either way, and
    ``nearest`` repeats a zero). Marching cubes meets the same crossing cubes in the same order
    on the same array shape: the same vertices and faces, to the bit."""
    pad = [tuple(int(w) for w in p) for p in pad]
    band = [(min(a, SURFACE_BAND_VOX), min(b, SURFACE_BAND_VOX)) for a, b in pad]
    cubes = None
    if band == pad:
        field = _padded_gaussian(mask, pad, sigma_vox)
    else:
        field = np.zeros([n + a + b for n, (a, b) in zip(mask.shape, pad)], dtype=np.float32)
        region = tuple(slice(a - c, a + n + d) for (a, _), (c, d), n in zip(pad, band, mask.shape))
        _padded_gaussian(mask, band, sigma_vox, out=field[region])
        cubes = np.zeros(field.shape, dtype=bool)
        cubes[region] = True
    if not field.min() < SURFACE_LEVEL < field.max():
        return None
    verts, faces, _, _ = measure.marching_cubes(field, SURFACE_LEVEL, mask=cubes)
    # scikit-image winds a bright object's faces inward; the sign of H is still calibrated.
    return verts, np.ascontiguousarray(faces[:, ::-1], dtype=np.int64)


@functools.lru_cache(maxsize=8)
def _curvature_sign(sigma_vox: float) -> int:
    """The factor that makes a convex 400 nm sphere, surfaced by :func:`_cell_surface`, come out
    with positive H (SPEC section 1, step 4, for this module's own surface step)."""
    from .. import phantoms  # the package's synthetic shapes, as Metric 8's calibration uses

    sphere = phantoms.make("sphere", radius_nm=CALIBRATION_RADIUS_NM,
                           voxel_nm=CALIBRATION_VOXEL_NM, seed=0, jitter=False)
    verts, faces = _cell_surface(sphere.cells > 0, sigma_vox)
    return curvature_sign(cotan_mean_curvature(verts * CALIBRATION_VOXEL_NM, faces))


def curvature_shares(h: np.ndarray, flat_per_nm: float) -> dict[str, float]:
    """The study's curvature columns (:data:`CURVATURE_COLUMNS`) of per-vertex H values (1/nm):
    percentiles by numpy's linear rule, the population standard deviation of |H|, the |H|
    interquartile range, and the shares with H above ``flat_per_nm`` (convex), below its
    negative (concave) and between (flat, ends included). All NaN without a finite value."""
    h = np.asarray(h, dtype=np.float64)
    h = h[np.isfinite(h)]
    if h.size == 0:
        return dict.fromkeys(CURVATURE_COLUMNS, math.nan)
    a = np.abs(h)
    a25, a50, a75 = np.percentile(a, [25, 50, 75])
    s10, s50, s90 = np.percentile(h, [10, 50, 90])
    convex = float(np.mean(h > flat_per_nm))
    concave = float(np.mean(h < -flat_per_nm))
    return dict(zip(CURVATURE_COLUMNS, (
        float(a50), float(a25), float(a75), float(s50), float(s10), float(s90),
        float(np.std(a)), float(a75 - a25), convex, concave,
        float(np.mean(a <= flat_per_nm)),
    )))


def _vertex_areas(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    # One bincount over the three corners in turn adds in the order np.add.at would, faster.
    return np.bincount(faces.T.ravel(), weights=np.tile(area / 3.0, 3), minlength=len(verts))


def membrane_topology(cells, ecs, voxel_size_nm, params: Any, *,
                      surface_sigma_vox: float = SURFACE_SIGMA_VOX) -> dict[str, float]:
    """Roughness and protrusion / indentation density of a crop's ECS-facing membrane.

    ``params`` is a :class:`sitegen.analysis.suite.SuiteParams`. Returns the study's column names
    for these quantities (``roughness_rms_nm_p<s>``, ``protrusion_density_per_um2``, ...), plus
    ``n_cells_considered`` (cells in the crop), ``n_cells_included`` (cells of the minimum volume
    with ECS-facing membrane) and ``total_ecs_surface_nm2`` (the membrane's mesh area).
    ``surface_sigma_vox`` is the surface's Gaussian in voxels, as Metric 8 smooths its cell.
    """
    cells = np.asarray(cells)
    ecs = np.asarray(ecs, dtype=bool)
    vox = np.asarray(voxel_size_nm, float)
    scales = tuple(float(s) for s in params.roughness_scales_nm)
    boxes = _bounding_boxes(cells)
    ids = sorted(boxes)
    voxel_volume = float(np.prod(vox))
    extent = np.asarray(cells.shape, float)

    sum_w = 0.0
    sum_wd2 = {s: 0.0 for s in scales}
    sum_ws = {s: 0.0 for s in scales}
    sum_wp = 0.0
    n_prot = n_ind = included = 0
    h_parts: list[np.ndarray] = []
    h_sign = _curvature_sign(float(surface_sigma_vox))
    for cid in ids:
        bbox = boxes[cid]
        mask = cells[bbox] == cid
        if np.count_nonzero(mask) * voxel_volume < params.min_cell_volume_nm3:
            continue
        # The surface needs a few voxels around the cell; each scale's blur its own 4 s.
        box = _grow(bbox, int(math.ceil(4 * surface_sigma_vox)) + 1, cells.shape)
        pad = [(b.start - g.start, g.stop - b.stop) for b, g in zip(bbox, box)]
        surface = _cell_surface(mask, surface_sigma_vox, pad)
        if surface is None:
            continue
        verts_vox, faces = surface
        origin = np.array([s.start for s in box], float)
        crop_vox = verts_vox + origin
        # Metric 8's own test (an ECS voxel centre within ECS_FACING_RADIUS_VOX voxels,
        # max-norm). Rounding the
        # vertex first would not do: a vertex of a flat face lies half-way between two voxels,
        # and which third voxel the rounding adds would depend on the parity of its index.
        facing = ecs_facing_vertices((crop_vox + 0.5) * vox, ecs, vox, (0.0, 0.0, 0.0),
                                     radius_vox=ECS_FACING_RADIUS_VOX)
        # Away from the crop's faces (Metric 8's cap trim), measured from the voxel-centre grid,
        # in voxels and in nm along each axis (the edges may differ).
        to_face = np.minimum(crop_vox + 0.5, extent - 0.5 - crop_vox)
        wall = to_face.min(axis=1)
        wall_nm = (to_face * vox).min(axis=1)
        keep = facing & (wall > FACE_TRIM_VOX)
        if not keep.any():
            continue
        verts_nm = verts_vox * vox
        area = _vertex_areas(verts_nm, faces)
        included += 1
        sum_w += float(area[keep].sum())
        bent = keep & (wall_nm > params.curvature_face_trim_nm)
        if bent.any():
            h_parts.append(h_sign * cotan_mean_curvature(verts_nm, faces)[bent])
        for s in scales:
            # Each scale over the membrane at least TRIM_SCALES * s from the crop's faces, where
            # the blur no longer sees past them.
            inner = keep & (wall_nm > TRIM_SCALES * s)
            d = _cell_deviation(cells, cid, bbox, crop_vox[inner], s, vox, mask)
            ok = np.isfinite(d)          # NaN: the cell has no surface left at this scale
            sum_wd2[s] += float(np.sum(area[inner][ok] * d[ok] ** 2))
            sum_ws[s] += float(area[inner][ok].sum())
        big_s = float(params.protrusion_smoothing_nm)
        radius = float(params.protrusion_radius_nm)
        # Extremes are counted on the membrane farther than TRIM_SCALES * s from the faces, and
        # judged against every vertex of their ball, which reaches `radius` beyond that region:
        # a slope at the region's edge then has its rivals and makes no false extreme.
        judged = keep & (wall_nm > TRIM_SCALES * big_s - radius)
        d200 = _cell_deviation(cells, cid, bbox, crop_vox[judged], big_s, vox, mask)
        if not np.isfinite(d200).all():
            continue
        counted = wall_nm[judged] > TRIM_SCALES * big_s
        sum_wp += float(area[judged][counted].sum())
        pts = verts_nm[judged]
        tree = cKDTree(pts) if len(pts) else None
        for outward in (1.0, -1.0):
            found = local_extrema(pts, outward * d200, params.protrusion_amplitude_nm, radius,
                                  tree=tree)
            n = int(np.count_nonzero(counted[found]))
            if outward > 0:
                n_prot += n
            else:
                n_ind += n
    um2 = sum_wp / 1e6
    row: dict[str, float] = {
        "n_cells_considered": len(ids),
        "n_cells_included": included,
        "total_ecs_surface_nm2": sum_w,
    }
    for s in scales:
        row[f"roughness_rms_nm_p{s:g}"] = math.sqrt(sum_wd2[s] / sum_ws[s]) if sum_ws[s] else math.nan
    row["extrema_area_um2"] = um2
    row["protrusion_density_per_um2"] = n_prot / um2 if um2 else math.nan
    row["indentation_density_per_um2"] = n_ind / um2 if um2 else math.nan
    # No membrane counted: the extremes were not looked for, which is not finding none.
    row["protrusion_count"] = n_prot if um2 else math.nan
    row["indentation_count"] = n_ind if um2 else math.nan
    h = np.concatenate(h_parts) if h_parts else np.empty(0)
    row.update(curvature_shares(h, params.flat_curvature_per_nm))
    return row
