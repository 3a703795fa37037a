"""The 16 nm working grid (SPEC section 1, step 2).

Every crop is analysed on an isotropic grid of ``Params.working_voxel_nm`` (16 nm). A finer crop is
box-downsampled: binary masks by the block mean of the native mask, thresholded at
``Params.downsample_threshold`` (0.5, inclusive: a block half inside is inside); cell ids by block
majority, ties to the lowest id (0 included, so a block half cell, half nothing stays nothing, as
the binary rule would keep the ECS there).

Resampling rule (documented, never a silent truncation)
-------------------------------------------------------
The working voxel ``j`` along an axis covers ``[j w, (j + 1) w)`` nm from the crop's corner, ``w``
the working edge; the native voxel ``i`` covers ``[i a, (i + 1) a)``. Each native voxel contributes
to a working voxel with the length of their overlap (exact box integration), per axis, and the 3-D
weight is the product of the three. With a whole factor (``w / a`` = 2, 4, 8) this is the plain
block mean and block vote; with a fractional factor (e.g. 6 nm native: 16 / 6 = 2.67) a native
voxel that straddles two working voxels is shared between them by overlap, instead of being rounded
into one block. Anisotropic crops (e.g. native 4, 4, 8 nm) get a different factor per axis. The
grid has ``ceil(n a / w)`` voxels per axis: a last block that the crop fills only in part is
averaged over the part that exists (nothing is dropped, and the crop's own faces, not the grid's,
are the volume faces of the boundary rules). The working grid's voxel 0 has the same corner as the
native voxel 0.

An axis whose native voxel is at least the working edge is kept as it is (no upsampling); a crop
with any axis coarser than the working edge is flagged (``coarse``), as SPEC asks. Such a grid can
be anisotropic (e.g. 16, 16, 32 nm); the surface's Gaussian is then 1.5 voxels of each axis, and
the flag tells the reader that its numbers are not on the common 16 nm footing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "AxisTable",
    "WorkingGrid",
    "working_voxel_size",
    "axis_table",
    "block_mean",
    "downsample_mask",
    "block_majority",
    "to_working_grid",
    "cell_mask_on_grid",
]

#: Relative tolerance when comparing voxel sizes (nm) and block means with the threshold.
_TOL = 1e-9


@dataclass(frozen=True)
class AxisTable:
    """How the working voxels of one axis draw on the native voxels.

    ``index[j, k]`` is the k-th native voxel that overlaps working voxel j and ``weight[j, k]`` the
    overlap in native-voxel lengths (0 for unused slots, whose index repeats a valid one);
    ``norm[j]`` is the sum of the weights (the length of working voxel j inside the crop). A
    table of ``None`` means the identity (native voxel = working voxel).
    """

    index: np.ndarray
    weight: np.ndarray

    @property
    def n_working(self) -> int:
        return len(self.index)

    @property
    def norm(self) -> np.ndarray:
        return self.weight.sum(axis=1)


@dataclass(frozen=True)
class WorkingGrid:
    """A crop on its working grid.

    Attributes
    ----------
    cells : (Z, Y, X) integer array
        Cell ids on the working grid (block majority), 0 = no cell.
    ecs : (Z, Y, X) bool array
        ECS on the working grid (block mean >= threshold).
    voxel_size_nm : (3,) tuple of float
        Working voxel edges, z, y, x (nm): the working edge, or the native edge on an axis that
        was already coarser.
    native_voxel_nm : (3,) tuple of float
        The crop's native voxel edges, z, y, x (nm).
    native_shape : (3,) tuple of int
        The native array's shape; ``native_shape * native_voxel_nm`` is the crop's extent.
    tables : tuple of three AxisTable or None
        The per-axis resampling (None = identity), reused for the chosen cell's mask.
    coarse : bool
        True when a native edge is coarser than the working edge.
    """

    cells: np.ndarray
    ecs: np.ndarray
    voxel_size_nm: tuple[float, float, float]
    native_voxel_nm: tuple[float, float, float]
    native_shape: tuple[int, int, int]
    tables: tuple
    coarse: bool

    @property
    def extent_nm(self) -> np.ndarray:
        """The crop's size along z, y, x (nm): where its volume faces are, from its corner."""
        return np.asarray(self.native_shape, float) * np.asarray(self.native_voxel_nm, float)

    @property
    def resampled(self) -> bool:
        """Whether any axis was downsampled."""
        return any(t is not None for t in self.tables)


def working_voxel_size(native_voxel_nm, working_voxel_nm: float = 16.0):
    """Working voxel edges (nm, z, y, x) and the coarse flag for a native voxel size.

    Each axis finer than ``working_voxel_nm`` goes to it; an axis at least as coarse keeps its
    native edge. ``coarse`` is True when any native edge exceeds the working edge.
    """
    native = tuple(float(v) for v in native_voxel_nm)
    out = tuple(working_voxel_nm if v < working_voxel_nm * (1 - _TOL) else v for v in native)
    coarse = any(v > working_voxel_nm * (1 + _TOL) for v in native)
    return out, coarse


def axis_table(n_native: int, native_nm: float, working_nm: float) -> AxisTable | None:
    """The overlap table of one axis (see the module docstring), or None for the identity."""
    if abs(native_nm - working_nm) <= _TOL * working_nm or native_nm > working_nm:
        return None
    ratio = working_nm / native_nm  # working voxel length in native voxels
    n_work = max(1, math.ceil(n_native / ratio - _TOL))
    starts = np.arange(n_work) * ratio
    ends = np.minimum(starts + ratio, n_native)
    first = np.floor(starts + _TOL).astype(np.int64)
    last = np.ceil(ends - _TOL).astype(np.int64)  # exclusive
    width = int((last - first).max())
    index = first[:, None] + np.arange(width)[None, :]
    lo = np.maximum(index, starts[:, None])
    hi = np.minimum(index + 1, ends[:, None])
    weight = np.clip(hi - lo, 0.0, None)
    weight[index >= last[:, None]] = 0.0
    # Whole factors give overlaps of exactly 1; snapping keeps the block vote's ties exact.
    weight[np.abs(weight - 1.0) < 1e-9] = 1.0
    index = np.minimum(index, n_native - 1)
    return AxisTable(index=index, weight=weight)


def _resample_axis(arr: np.ndarray, axis: int, table: AxisTable | None) -> np.ndarray:
    if table is None:
        return arr
    norm = table.norm
    out = None
    for k in range(table.index.shape[1]):
        w = table.weight[:, k] / norm
        shape = [1, 1, 1]
        shape[axis] = len(w)
        term = np.take(arr, table.index[:, k], axis=axis) * w.reshape(shape).astype(np.float32)
        out = term if out is None else out + term
    return out


def block_mean(mask: np.ndarray, tables) -> np.ndarray:
    """Overlap-weighted mean of a native binary mask on the working grid (float32, 0..1).

    ``tables`` are the three :class:`AxisTable` (or None) of z, y, x. The mean is separable, so it
    is applied one axis at a time, starting with the axis that shrinks the array most.
    """
    out = np.asarray(mask, dtype=np.float32)
    order = sorted(range(3), key=lambda a: (tables[a] is None, -(out.shape[a])))
    for axis in order:
        out = _resample_axis(out, axis, tables[axis])
    return out


def downsample_mask(mask: np.ndarray, tables, threshold: float = 0.5) -> np.ndarray:
    """A native binary mask on the working grid: block mean >= ``threshold`` (bool)."""
    if all(t is None for t in tables):
        return np.asarray(mask, dtype=bool)
    return block_mean(mask, tables) >= threshold - 1e-6


def _weighted_mode(labels: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Row-wise label of largest total weight; ties to the lowest label. (M, K) -> (M,)."""
    m, k = labels.shape
    order = np.argsort(labels, axis=1, kind="stable")
    lab = np.take_along_axis(labels, order, axis=1)
    wts = np.take_along_axis(weights, order, axis=1)
    new_run = np.ones((m, k), bool)
    new_run[:, 1:] = lab[:, 1:] != lab[:, :-1]
    run = np.cumsum(new_run, axis=1) - 1
    flat_run = (np.arange(m)[:, None] * k + run).ravel()
    totals = np.bincount(flat_run, weights=wts.ravel(), minlength=m * k).reshape(m, k)
    # Overlaps are sums of products of fractions: round away float noise so that equal shares
    # tie exactly. Runs are in ascending label order, so the first maximum is the lowest label.
    totals = np.round(totals, 9)
    best_run = np.argmax(totals, axis=1)
    # Position of the first element of run `best_run` in each row.
    pos = np.argmax((run == best_run[:, None]) & new_run, axis=1)
    return lab[np.arange(m), pos]


def block_majority(ids: np.ndarray, tables, *, chunk_voxels: int = 1 << 20) -> np.ndarray:
    """Cell ids on the working grid by overlap-weighted block majority, ties to the lowest id.

    Most blocks hold a single id; only the mixed ones are sorted and voted, so the cost stays
    close to one pass over the native array. Work is done in slabs of about ``chunk_voxels``
    working voxels, and the mixed blocks are voted in batches of about ``chunk_voxels`` native
    voxels (a block of a 2 nm crop holds 512), to bound the memory: voted all at once, a 512^3
    crop at 2 nm whose blocks were all mixed took 7.8 GB beyond its labels.
    """
    if all(t is None for t in tables):
        return ids
    tabs = []
    for axis, t in enumerate(tables):
        if t is None:
            n = ids.shape[axis]
            t = AxisTable(index=np.arange(n)[:, None], weight=np.ones((n, 1)))
        tabs.append(t)
    tz, ty, tx = tabs
    out = np.empty((tz.n_working, ty.n_working, tx.n_working), dtype=ids.dtype)
    combos = [(a, b, c) for a in range(tz.index.shape[1]) for b in range(ty.index.shape[1])
              for c in range(tx.index.shape[1])]
    step = max(1, chunk_voxels // max(1, ty.n_working * tx.n_working))
    for z0 in range(0, tz.n_working, step):
        iz, wz = tz.index[z0:z0 + step], tz.weight[z0:z0 + step]
        base = ids[np.ix_(iz[:, 0], ty.index[:, 0], tx.index[:, 0])]
        mixed = np.zeros(base.shape, bool)
        for a, b, c in combos[1:]:
            used = ((wz[:, a] > 0)[:, None, None] & (ty.weight[:, b] > 0)[None, :, None]
                    & (tx.weight[:, c] > 0)[None, None, :])
            cand = ids[np.ix_(iz[:, a], ty.index[:, b], tx.index[:, c])]
            mixed |= (cand != base) & used
        block = out[z0:z0 + step]
        block[...] = base
        if mixed.any():
            found = np.nonzero(mixed)
            batch = max(1, chunk_voxels // len(combos))
            for start in range(0, len(found[0]), batch):
                zi, yi, xi = (f[start:start + batch] for f in found)
                labs = np.stack([ids[iz[zi, a], ty.index[yi, b], tx.index[xi, c]]
                                 for a, b, c in combos], axis=1)
                wts = np.stack([wz[zi, a] * ty.weight[yi, b] * tx.weight[xi, c]
                                for a, b, c in combos], axis=1)
                block[zi, yi, xi] = _weighted_mode(labs, wts)
    return out


def to_working_grid(
    cells: np.ndarray, ecs: np.ndarray, voxel_size_nm, *, working_voxel_nm: float = 16.0,
    threshold: float = 0.5,
) -> WorkingGrid:
    """Bring a crop to the working grid.

    Parameters
    ----------
    cells : (Z, Y, X) integer array
        Native cell ids, 0 = no cell.
    ecs : (Z, Y, X) bool array
        Native ECS mask.
    voxel_size_nm : (3,) floats
        Native voxel edges, z, y, x (nm).
    working_voxel_nm : float
        The working edge (SPEC: 16 nm).
    threshold : float
        Block-mean threshold of binary masks (SPEC: 0.5).

    Returns
    -------
    WorkingGrid
        With the arrays unchanged (not copied) when no axis needs downsampling.
    """
    native = tuple(float(v) for v in voxel_size_nm)
    work, coarse = working_voxel_size(native, working_voxel_nm)
    tables = tuple(axis_table(n, a, w) for n, a, w in zip(cells.shape, native, work))
    cells_w = block_majority(cells, tables)
    ecs_w = downsample_mask(ecs, tables, threshold)
    return WorkingGrid(
        cells=cells_w, ecs=ecs_w, voxel_size_nm=work, native_voxel_nm=native,
        native_shape=tuple(int(s) for s in cells.shape), tables=tables, coarse=coarse,
    )


def cell_mask_on_grid(
    cells: np.ndarray, cell_id: int, grid: WorkingGrid, threshold: float = 0.5,
    native_box: tuple[slice, slice, slice] | None = None,
) -> tuple[np.ndarray, tuple[int, int, int]]:
    """The chosen cell's binary mask on the working grid, cut to the cell's working box.

    The mask is the block mean of the native ``cells == cell_id`` thresholded like every binary
    mask (SPEC step 2), computed only over the native box of the cell. ``native_box``, the
    cell's bounding box on the native grid (as ``scipy.ndimage.find_objects`` gives it), spares
    the scan of the whole crop that finds it: a caller meshing every cell finds all the boxes
    in one pass (:func:`sitegen.analysis.cells.cell_surfaces`; one scan per cell made a crop of
    3,375 cells spend 87 s there).

    Returns
    -------
    mask : (z, y, x) bool array
        The cell on the working grid, within its box.
    origin : (3,) tuple of int
        Working-grid index of the box's voxel 0.
    """
    cells = np.asarray(cells)
    if native_box is None:
        native_mask = cells == cell_id
        # Native bounding box of the cell.
        lo, hi = [], []
        for axis in range(3):
            other = tuple(a for a in range(3) if a != axis)
            hit = np.flatnonzero(native_mask.any(axis=other))
            lo.append(int(hit[0]))
            hi.append(int(hit[-1]) + 1)
    else:
        lo = [int(s.start) for s in native_box]
        hi = [int(s.stop) for s in native_box]
    if not grid.resampled:
        box = tuple(slice(a, b) for a, b in zip(lo, hi))
        return cells[box] == cell_id, tuple(lo)
    sub = []
    wlo = []
    for axis, table in enumerate(grid.tables):
        if table is None:
            wlo.append(lo[axis])
            sub.append((slice(lo[axis], hi[axis]), None))
            continue
        rows = np.flatnonzero(((table.index >= lo[axis]) & (table.index < hi[axis])
                               & (table.weight > 0)).any(axis=1))
        j0, j1 = int(rows[0]), int(rows[-1]) + 1
        idx = table.index[j0:j1]
        n0 = int(idx.min())
        n1 = int(idx.max()) + 1
        wlo.append(j0)
        sub.append((slice(n0, n1), AxisTable(index=idx - n0, weight=table.weight[j0:j1])))
    # `piece` holds every native voxel the box's working voxels draw on, so the block means are
    # those of the whole crop.
    piece = cells[tuple(s for s, _ in sub)] == cell_id
    mean = block_mean(piece, tuple(t for _, t in sub))
    return mean >= threshold - 1e-6, tuple(wlo)
