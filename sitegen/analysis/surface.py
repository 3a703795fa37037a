"""The membrane surface: Gaussian-smoothed binary mask, surfaced by marching cubes, in nm.

SPEC section 1, step 3. The chosen cell's mask is cut to its bounding box plus a pad, smoothed with
a 3D Gaussian of sigma = 1.5 working voxels (24 nm at 16 nm) and surfaced at iso-level 0.5 with
scikit-image's marching cubes (Lorensen & Cline 1987). Vertices are returned in the crop's physical
frame, z, y, x, in nm.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from skimage import measure

__all__ = ["bounding_box", "mesh_mask"]


def bounding_box(mask: np.ndarray, pad: int) -> tuple[slice, slice, slice] | None:
    """The bounding box of ``mask``'s true voxels grown by ``pad`` voxels, clipped to the array.

    Returns None for an empty mask.
    """
    if not mask.any():
        return None
    box = []
    for axis in range(3):
        other = tuple(a for a in range(3) if a != axis)
        hit = np.flatnonzero(mask.any(axis=other))
        box.append(slice(max(0, hit[0] - pad), min(mask.shape[axis], hit[-1] + 1 + pad)))
    return tuple(box)  # type: ignore[return-value]


def mesh_mask(
    mask: np.ndarray,
    voxel_size_nm,
    *,
    offset_nm=(0.0, 0.0, 0.0),
    sigma_vox: float = 1.5,
    level: float = 0.5,
    pad: int = 4,
) -> tuple[np.ndarray, np.ndarray]:
    """Surface a binary mask: Gaussian blur, then marching cubes at ``level``.

    Parameters
    ----------
    mask : (Z, Y, X) bool array
        The object (e.g. the chosen cell) on the working grid.
    voxel_size_nm : (3,) floats
        Voxel edge lengths, z, y, x, in nm.
    offset_nm : (3,) floats
        Physical position of the corner of voxel 0 of ``mask`` (nm).
    sigma_vox : float
        Gaussian sigma in voxels (isotropic in voxel units).
    level : float
        Iso-level on the smoothed mask (0.5 = the blurred boundary).
    pad : int
        Voxels of background added on every side, so that an object touching the array's faces is
        closed by marching cubes (those caps are trimmed later, SPEC step 8).

    Returns
    -------
    vertices_nm : (V, 3) float64
        Vertex positions, z, y, x, in nm, physical frame. A voxel's centre ``i`` sits at
        ``offset_nm + (i + 0.5) * voxel_size_nm``.
    faces : (F, 3) int64
        Triangles wound counter-clockwise seen from outside the object (normals point out).
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 3:
        raise ValueError(f"mask must be 3-D (Z, Y, X), got shape {mask.shape}")
    if not mask.any():
        raise ValueError("mask is empty: there is no surface to extract")
    vox = np.asarray(voxel_size_nm, dtype=float)
    field = np.pad(mask.astype(np.float32), pad, mode="constant")
    field = ndimage.gaussian_filter(field, sigma=sigma_vox, mode="constant", truncate=4.0)
    if not (field.min() < level < field.max()):
        raise ValueError(f"smoothed mask never crosses level {level}: object too thin to surface")
    verts, faces, _, _ = measure.marching_cubes(field, level=level, spacing=tuple(vox))
    # scikit-image winds the faces of a bright object inward; flip them so normals point out of
    # the object. The sign of the curvature is still fixed by calibration (SPEC step 4), this only
    # makes the mesh conventional.
    faces = np.ascontiguousarray(faces[:, ::-1], dtype=np.int64)
    verts = verts.astype(np.float64) + (np.asarray(offset_nm, float) + (0.5 - pad) * vox)
    return verts, faces
