"""Surfaces of every cell of a crop, for the Neuroglancer view of the whole neighbourhood.

The per-crop analysis meshes one cell; a reader exploring the crop in Neuroglancer wants all of
them. Each cell goes through the same steps as the analysed one (working grid, Gaussian blur,
marching cubes, SPEC steps 2-3), so the meshes line up with the analysed patch exactly.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from .grid import cell_mask_on_grid, to_working_grid
from .params import Params
from .select import cell_ids_present
from .surface import mesh_mask

__all__ = ["cell_surfaces"]


def cell_surfaces(cells, voxel_size_nm, *, offset_nm=(0.0, 0.0, 0.0),
                  params: Params | None = None) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Mesh every cell of a crop as the pipeline meshes the analysed one.

    Parameters
    ----------
    cells : (Z, Y, X) integer array
        Native instance ids, 0 = no cell.
    voxel_size_nm : (3,) floats
        Native voxel edges, z, y, x, in nm.
    offset_nm : (3,) floats
        Physical corner of voxel 0, nm.
    params : Params, optional
        Working grid and surface parameters (SPEC defaults).

    Returns
    -------
    dict
        ``{cell id: (vertices_nm (V, 3) z, y, x physical nm, faces (F, 3) outward)}``; a cell
        that vanishes on the working grid or is too thin to surface is left out.
    """
    params = Params() if params is None else params
    cells = np.asarray(cells)
    grid = to_working_grid(cells, np.zeros(cells.shape, bool), voxel_size_nm,
                           working_voxel_nm=params.working_voxel_nm,
                           threshold=params.downsample_threshold)
    vox = np.asarray(grid.voxel_size_nm, float)
    ids = cell_ids_present(cells)
    boxes = _native_boxes(cells, ids)
    out = {}
    for cid in ids:
        mask, origin = cell_mask_on_grid(cells, int(cid), grid, params.downsample_threshold,
                                         native_box=boxes.get(int(cid)))
        if not mask.any():
            continue
        corner = np.asarray(offset_nm, float) + np.asarray(origin) * vox
        try:
            out[int(cid)] = mesh_mask(mask, vox, offset_nm=corner, sigma_vox=params.surface_sigma_vox,
                                      level=params.surface_level, pad=params.bbox_pad_vox)
        except ValueError:
            continue  # too thin to cross the iso-level: nothing to show
    return out


#: Below this largest id, ``find_objects`` reads the ids as they are (it keeps a slot per id up
#: to the largest, about 50 bytes each); above it (CellMap's ids run to millions, and to 2**40),
#: the ids are first numbered 1..n, slab by slab.
_DIRECT_MAX_ID = 1 << 20
#: Native voxels per slab when the ids are renumbered (their numbers take 8 bytes each).
_SLAB_VOXELS = 1 << 22


def _native_boxes(cells: np.ndarray, ids: np.ndarray) -> dict[int, tuple[slice, slice, slice]]:
    """Each present cell's bounding box on the native grid (``ids``: the crop's sorted non-zero
    ids), found in one pass over the crop."""
    if not len(ids):
        return {}
    if int(ids[-1]) < _DIRECT_MAX_ID:
        found = ndimage.find_objects(cells, max_label=int(ids[-1]))
        return {int(i): found[int(i) - 1] for i in ids if found[int(i) - 1] is not None}
    lo = np.full((len(ids), 3), np.iinfo(np.int64).max)
    hi = np.zeros((len(ids), 3), np.int64)
    step = max(1, _SLAB_VOXELS // max(1, cells.shape[1] * cells.shape[2]))
    for z0 in range(0, cells.shape[0], step):
        slab = cells[z0:z0 + step]
        # In the ids' own type: searchsorted would compare uint64 with int64 as floats, which
        # tell 2**62 + 1 from 2**62 + 2 apart no more.
        number = np.searchsorted(ids, slab.astype(ids.dtype, copy=False)) + 1   # 1..n
        number[slab == 0] = 0
        for k, box in enumerate(ndimage.find_objects(number, max_label=len(ids))):
            if box is not None:
                start = (box[0].start + z0, box[1].start, box[2].start)
                stop = (box[0].stop + z0, box[1].stop, box[2].stop)
                lo[k] = np.minimum(lo[k], start)
                hi[k] = np.maximum(hi[k], stop)
    return {int(i): tuple(slice(int(a), int(b)) for a, b in zip(lo[k], hi[k]))
            for k, i in enumerate(ids) if hi[k, 0] > 0}
