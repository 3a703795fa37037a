"""Contact gap g (nm) and its volume-boundary rule (SPEC section 1, steps 7 and 9).

g at a vertex is the Euclidean distance (nm) from the vertex's sampling voxel to the nearest voxel
of any *other* cell: the exact EDT of the "not another cell" field on the working grid, voxel
centre to voxel centre (the ``edt`` package: Felzenszwalb & Huttenlocher's parabola envelopes). The sampling voxel is the one that
contains the point half a voxel outward along the vertex normal (on the ECS side): a vertex of a
flat face sits exactly between a cell voxel and an ECS voxel, where plain rounding would pick either
and the gap would jump by a voxel; half a voxel outward is the centre of the first ECS voxel, so
two flat membranes 48 nm apart read 48 nm.

Restricting the work, without changing the result
-------------------------------------------------
The EDT runs on the chosen cell's box plus a margin, not on the whole crop. Inside a box, the EDT
is the exact distance to the nearest other-cell voxel *in the box*. A voxel outside the box lies,
from sampling voxel i, at least M_i away (nm), M_i the distance along an axis from i to the first
voxel beyond a side of the box that is a cut (a side on the crop's own face hides nothing). So
where the box EDT is <= M_i it is the whole crop's value, exactly. Where it is larger the vertex
is either certainly dropped by the boundary rule below (M_i > d_wall, so the true g > d_wall too)
or the box is grown to cover min(g_box, d_wall) around those vertices and the EDT run again; the
whole crop is the last resort. The result is therefore the whole-crop EDT at every vertex whose gap
is kept (tested against scipy's ``distance_transform_edt`` of the whole crop).

Boundary rule (step 9)
----------------------
The EDT overestimates when the nearest other cell lies outside the crop. With d_wall the
L-infinity distance (nm) from the vertex to the nearest of the crop's six faces, a vertex with
g > d_wall is boundary-uncertain: its gap is dropped (NaN), not clipped. A crop without another
cell gives g = inf, so every vertex is dropped.
"""

from __future__ import annotations

import edt
import numpy as np

__all__ = ["sample_voxels", "wall_distance_nm", "edt_in_box", "contact_gap"]


def sample_voxels(vertices_nm, normals, voxel_size_nm, offset_nm, shape) -> np.ndarray:
    """Working-grid index (V, 3) of the voxel containing ``vertex + normal * voxel / 2``.

    Parameters
    ----------
    vertices_nm : (V, 3) floats
        Vertices, z, y, x (nm), physical frame.
    normals : (V, 3) floats
        Outward unit normals.
    voxel_size_nm, offset_nm : (3,) floats
        Working voxel edges and the physical corner of the grid's voxel 0 (nm).
    shape : (3,) ints
        The grid's shape; indices are clipped into it.
    """
    vox = np.asarray(voxel_size_nm, float)
    q = np.asarray(vertices_nm, float) + 0.5 * vox * np.asarray(normals, float)
    idx = np.floor((q - np.asarray(offset_nm, float)) / vox).astype(np.int64)
    return np.clip(idx, 0, np.asarray(shape) - 1)


def wall_distance_nm(vertices_nm, offset_nm, extent_nm) -> np.ndarray:
    """d_wall: L-infinity distance (nm) from each vertex to the nearest of the crop's six faces.

    The faces are at ``offset_nm`` and ``offset_nm + extent_nm`` along each axis. Negative for a
    vertex beyond a face (a marching-cubes cap can poke out by a fraction of a voxel).
    """
    p = np.asarray(vertices_nm, float) - np.asarray(offset_nm, float)
    ext = np.asarray(extent_nm, float)
    return np.minimum(p, ext - p).min(axis=1)


def edt_in_box(not_other: np.ndarray, voxel_size_nm, *, threads: int = 2) -> np.ndarray:
    """Exact anisotropic EDT (nm) of a bool field: distance to the nearest False voxel.

    The box's sides are not walls (``black_border=False``); a field without a False voxel gives
    inf everywhere.
    """
    field = np.ascontiguousarray(not_other, dtype=bool)
    if field.all():
        return np.full(field.shape, np.inf, np.float32)
    return edt.edt(field, anisotropy=tuple(float(v) for v in voxel_size_nm),
                   black_border=False, parallel=threads)


def _grown_margin(g_box: np.ndarray, d_wall: np.ndarray, vox: np.ndarray) -> np.ndarray:
    """The next pass's margin (voxels) of a vertex the box left unsettled. The distance that
    decides it is at most min(g_box, d_wall): the box's distance bounds it from above, and one
    beyond d_wall is dropped anyway. The margin covers that far from the sampled voxel, plus a
    voxel, in voxels of the finest axis so that every axis reaches it."""
    return np.ceil((np.minimum(g_box, d_wall) + vox.max()) / vox.min())


def contact_gap(
    vertices_nm, normals, cells, cell_id: int, voxel_size_nm, *, offset_nm, extent_nm,
    margin_vox: int = 6, threads: int = 2, others_present: bool | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Contact gap of every vertex, with the boundary rule applied.

    Parameters
    ----------
    vertices_nm : (V, 3) floats
        Vertices, z, y, x (nm), physical frame.
    normals : (V, 3) floats
        Outward unit normals (sign calibrated).
    cells : (Z, Y, X) int array
        Working-grid cell ids, 0 = none.
    cell_id : int
        The chosen cell; every other non-zero id is "another cell".
    voxel_size_nm : (3,) floats
        Working voxel edges (nm).
    offset_nm : (3,) floats
        Physical corner of the grid's voxel 0 (nm).
    extent_nm : (3,) floats
        The crop's extent (nm) from that corner: where its volume faces are.
    margin_vox : int
        First margin (working voxels) around the vertices' box; any margin gives the same result
        (see the module docstring), a good one avoids a second EDT.
    threads : int
        Threads of the EDT.
    others_present : bool, optional
        Whether the crop holds another cell (computed when not given).

    Returns
    -------
    gap : (V,) float64
        g in nm, NaN where boundary-uncertain (g > d_wall).
    g_edt : (V,) float64
        The distance before the rule (inf without another cell), exact where it is <= d_wall.
    info : dict
        ``edt_voxels`` (voxels transformed, all passes) and ``edt_passes``.
    """
    cells = np.asarray(cells)
    vox = np.asarray(voxel_size_nm, float)
    shape = np.asarray(cells.shape)
    v = np.asarray(vertices_nm, float)
    d_wall = wall_distance_nm(v, offset_nm, extent_nm)
    n = len(v)
    info = {"edt_voxels": 0, "edt_passes": 0}
    if others_present is None:
        others_present = bool(np.any((cells != 0) & (cells != cell_id)))
    if not others_present or n == 0:
        g = np.full(n, np.inf)
        return np.full(n, np.nan), g, info
    idx = sample_voxels(v, normals, vox, offset_nm, shape)
    g = np.full(n, np.inf)
    todo = np.ones(n, bool)
    radius = np.full(n, float(margin_vox))  # per-vertex margin, voxels
    lo_box = hi_box = None
    while todo.any():
        lo = np.floor(idx[todo] - radius[todo, None]).astype(np.int64).min(axis=0)
        hi = np.ceil(idx[todo] + radius[todo, None]).astype(np.int64).max(axis=0) + 1
        lo = np.maximum(lo, 0)
        hi = np.minimum(hi, shape)
        if lo_box is not None:  # grow, never shrink, so a pass always adds information
            lo, hi = np.minimum(lo, lo_box), np.maximum(hi, hi_box)
            if np.array_equal(lo, lo_box) and np.array_equal(hi, hi_box):
                # The same box would give the same distances and leave the same vertices
                # unsettled, for ever; the growth rule above makes this unreachable.
                raise RuntimeError(f"contact_gap: the EDT box {lo}..{hi} stopped growing with "
                                   f"{int(todo.sum())} vertices unsettled")
        lo_box, hi_box = lo, hi
        box = tuple(slice(a, b) for a, b in zip(lo, hi))
        sub = cells[box]
        dist = edt_in_box((sub == 0) | (sub == cell_id), vox, threads=threads)
        info["edt_voxels"] += int(sub.size)
        info["edt_passes"] += 1
        sel = np.flatnonzero(todo)
        local = idx[sel] - lo
        g_box = dist[local[:, 0], local[:, 1], local[:, 2]].astype(np.float64)
        # M_i: distance to the first voxel beyond a cut side of the box (inf on the crop's faces).
        m_lo = np.where(lo > 0, (local + 1) * vox, np.inf)
        m_hi = np.where(hi < shape, (hi - lo - local) * vox, np.inf)
        certain = np.minimum(m_lo, m_hi).min(axis=1)
        exact = g_box <= certain
        dropped_anyway = certain > d_wall[sel]
        # Where not exact but certainly dropped, g_box is an upper bound above d_wall: NaN below.
        g[sel] = g_box
        done = exact | dropped_anyway
        todo[sel[done]] = False
        left = sel[~done]
        if len(left):
            radius[left] = _grown_margin(g_box[~done], d_wall[left], vox)
    gap = np.where(g <= d_wall, g, np.nan)
    return gap, g, info
