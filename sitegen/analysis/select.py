"""Cell choice: the cell with the largest cell-ECS interface (SPEC section 1, step 1).

The interface of a cell is counted as the number of voxel faces where a voxel of that cell touches
an ECS voxel across one of the six face neighbours (6-neighbourhood). Ties go to the lowest cell
id. The count is made on the native grid, before the working grid (step 2), as SPEC orders it.
"""

from __future__ import annotations

import numpy as np

from ..errors import AnalysisError

__all__ = ["cell_ids_present", "ecs_interface_counts", "choose_cell"]

#: Above this largest id, distinct ids are found by sorting instead of a histogram of all ids.
_BINCOUNT_MAX_ID = 1 << 24


def cell_ids_present(cells: np.ndarray) -> np.ndarray:
    """Sorted distinct non-zero ids of ``cells`` ((Z, Y, X) integer array, 0 = no cell).

    Neighbouring voxels mostly hold the same id, so only the first voxel of each run of equal ids
    along the flat array is read: one comparison of the crop with itself shifted by a voxel finds
    the runs (about 3 % of a tissue crop's voxels), and a table of "seen" flags indexed by id is
    filled from their ids alone. On the benchmark's 256^3 crop this takes 35 ms, against 90 ms for
    flagging every voxel and more for ``unique`` (a sort) or ``bincount`` (which converts the
    whole crop to intp first).
    """
    flat = np.ascontiguousarray(cells).reshape(-1)
    if not flat.size:
        return np.zeros(0, dtype=np.int64)
    top = int(flat.max())
    if top == 0:
        return np.zeros(0, dtype=np.int64)
    starts = flat[np.concatenate(([0], np.flatnonzero(flat[1:] != flat[:-1]) + 1))]
    if top < _BINCOUNT_MAX_ID:
        seen = np.zeros(top + 1, bool)
        seen[starts] = True
        ids = np.flatnonzero(seen)
    else:
        ids = np.unique(starts)
    return ids[ids != 0].astype(np.int64)


def ecs_interface_counts(
    cells: np.ndarray, ecs: np.ndarray, *, ids: np.ndarray | None = None
) -> dict[int, int]:
    """Count, per cell id, the voxel faces shared between that cell and the ECS.

    Parameters
    ----------
    cells : (Z, Y, X) integer array
        Instance ids, 0 = no cell.
    ecs : (Z, Y, X) bool array
        Extracellular space.
    ids : array of int, optional
        The crop's cell ids, if already known (:func:`cell_ids_present`).

    Returns
    -------
    counts : dict
        ``{cell id: number of 6-neighbour faces between a voxel of that cell and an ECS voxel}``
        for every cell present in ``cells`` (0 for cells without ECS contact).

    Notes
    -----
    Only the ECS voxels are visited: their flat indices are found once, and each of the six face
    neighbours is read by an index offset. ECS is a small fraction of a crop, so this costs far
    less than comparing six shifted copies of the whole volume.
    """
    cells = np.ascontiguousarray(cells)
    ecs = np.ascontiguousarray(ecs, dtype=bool)
    shape = cells.shape
    if ids is None:
        ids = cell_ids_present(cells)
    counts = {int(i): 0 for i in ids}
    if not len(ids):
        return counts
    flat_cells = cells.reshape(-1)
    idx = np.flatnonzero(ecs)
    if not len(idx):
        return counts
    strides = (shape[1] * shape[2], shape[2], 1)
    top = int(ids.max())
    if top < _BINCOUNT_MAX_ID:
        hist = _interface_histogram(flat_cells, ecs, idx, strides, top)
        labels = np.flatnonzero(hist)
        labels = labels[labels != 0]
        n_faces = hist[labels]
    else:
        coords = np.unravel_index(idx, shape)
        neighbours = []
        for axis in range(3):
            c = coords[axis]
            for step in (-1, 1):
                ok = (c > 0) if step < 0 else (c < shape[axis] - 1)
                n = flat_cells[idx[ok] + step * strides[axis]]
                neighbours.append(n[n != 0])
        labels, n_faces = np.unique(np.concatenate(neighbours), return_counts=True)
        keep = labels != 0
        labels, n_faces = labels[keep], n_faces[keep]
    for lab, n in zip(labels, n_faces):
        counts[int(lab)] = int(n)
    return counts


def _interface_histogram(flat_cells, ecs, idx, strides, top: int) -> np.ndarray:
    """Histogram by id of the six face neighbours of the ECS voxels ``idx`` (flat indices).

    Each neighbour is read at ``idx +- stride`` without a per-voxel boundary test: an ECS voxel on
    the crop's face reads a wrong voxel (the next row, or a clipped index), and the few such
    reads, found from the face's own ECS voxels, are subtracted again. Index 0 of the histogram
    (no cell) is meaningless and ignored by the caller.
    """
    hist = np.zeros(top + 1, np.int64)
    for axis in range(3):
        for step, face in ((-1, 0), (1, -1)):
            off = step * strides[axis]
            hist += np.bincount(np.take(flat_cells, idx + off, mode="clip"), minlength=top + 1)
            on_face = _face_indices(ecs, axis, face)
            if len(on_face):
                wrong = np.take(flat_cells, on_face + off, mode="clip")
                hist -= np.bincount(wrong, minlength=top + 1)
    return hist


def _face_indices(ecs: np.ndarray, axis: int, face: int) -> np.ndarray:
    """Flat indices of the ECS voxels on one face of the crop (index ``face`` along ``axis``)."""
    shape = ecs.shape
    pos = face % shape[axis]
    sl = [slice(None)] * 3
    sl[axis] = pos
    local = np.flatnonzero(ecs[tuple(sl)])
    other = [a for a in range(3) if a != axis]
    sub = np.unravel_index(local, tuple(shape[a] for a in other))
    full = [None, None, None]
    full[axis] = np.full(len(local), pos, np.int64)
    full[other[0]], full[other[1]] = sub
    return np.ravel_multi_index(tuple(full), shape)

def choose_cell(
    cells: np.ndarray, ecs: np.ndarray, cell_id: int | None = None, *,
    ids: np.ndarray | None = None,
) -> tuple[int, int]:
    """The cell to analyse and its ECS interface (voxel faces).

    Parameters
    ----------
    cells, ecs : (Z, Y, X) arrays
        As in :func:`ecs_interface_counts`.
    cell_id : int, optional
        A cell the caller names; it must exist and touch the ECS.
    ids : array of int, optional
        The crop's cell ids, if already known.

    Returns
    -------
    cell_id : int
        The named cell, or the cell with the most cell-ECS voxel faces (ties: lowest id).
    interface_faces : int
        Its number of cell-ECS voxel faces.

    Raises
    ------
    AnalysisError
        When the crop holds no cell, no cell touches the ECS, or the named cell is absent or has no
        ECS contact.
    """
    counts = ecs_interface_counts(cells, ecs, ids=ids)
    if not counts:
        raise AnalysisError("the crop holds no cell (every voxel of 'cells' is 0)")
    if cell_id is not None:
        cell_id = int(cell_id)
        if cell_id not in counts:
            raise AnalysisError(
                f"cell {cell_id} is not in the crop (cells present: {_few(sorted(counts))})"
            )
        if counts[cell_id] == 0:
            raise AnalysisError(f"cell {cell_id} has no face in contact with the ECS")
        return cell_id, counts[cell_id]
    best = max(counts.values())
    if best == 0:
        raise AnalysisError(
            f"no cell touches the ECS ({len(counts)} cells, "
            f"{int(np.count_nonzero(ecs))} ECS voxels)"
        )
    chosen = min(c for c, n in counts.items() if n == best)
    return chosen, best


def _few(values: list[int], n: int = 10) -> str:
    text = ", ".join(str(v) for v in values[:n])
    return text + (", ..." if len(values) > n else "")
