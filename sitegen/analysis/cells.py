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


#: Below this largest id, every cell's box is found in one pass (``find_objects`` lists a slot
#: per id up to the largest); above it (ids like 2**40), each cell's own scan finds its box.
_ONE_PASS_MAX_ID = 1 << 24


def _native_boxes(cells: np.ndarray, ids: np.ndarray) -> dict[int, tuple[slice, slice, slice]]:
    """Each present cell's bounding box on the native grid, found in one pass over the crop."""
    if not len(ids) or int(ids[-1]) >= _ONE_PASS_MAX_ID:
        return {}
    found = ndimage.find_objects(cells, max_label=int(ids[-1]))
    return {int(i): found[int(i) - 1] for i in ids if found[int(i) - 1] is not None}
