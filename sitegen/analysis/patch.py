"""The ECS-facing patch and the volume-boundary rules of the channels (SPEC section 1, steps 8-9).

Patch (step 8)
    A vertex is ECS-facing when the centre of an ECS voxel of the working grid lies within
    ``Params.ecs_facing_radius_vox`` (1) voxel of it in the max-norm, i.e. within one voxel edge
    along every axis. The set is dilated ``Params.ecs_dilate_rings`` (2) ring-neighbour steps on the
    mesh edge graph (closing single-vertex dropouts). A face is in the patch when at least
    ``Params.patch_face_vertex_frac`` (50 %) of its vertices are ECS-facing (2 of 3). Patch faces
    with a vertex within ``Params.cap_trim_vox`` (2) voxels of any face of the volume are dropped:
    that is where marching cubes closed the cell with a cap against the crop's face. Distances to
    a face are along the face's normal axis, in that axis's voxel edges.

Channels (step 9)
    Curvature and protrusion keep the patch faces none of whose vertices lies within
    ``Params.protrusion_sigma_nm`` (sigma_d = 60 nm, L-infinity) of a volume face; the gap keeps the
    patch faces whose three vertices have a gap (not boundary-uncertain).

Counts of the per-crop table are of vertices where the study's are (its ``n_*_kept`` are the
vertices of its patch mesh, ``patch_faces`` and ``gap_faces`` faces), see :mod:`.summary`.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

from .protrusion import edge_adjacency

__all__ = [
    "ecs_facing_vertices",
    "dilate_on_mesh",
    "faces_with_fraction",
    "wall_distance_vox",
    "patch_faces",
    "vertices_of",
]


def ecs_facing_vertices(vertices_nm, ecs, voxel_size_nm, offset_nm, *, radius_vox: int = 1):
    """Bool (V,): an ECS voxel centre lies within ``radius_vox`` voxels (max-norm) of the vertex.

    Parameters
    ----------
    vertices_nm : (V, 3) floats
        Vertices, z, y, x (nm), physical frame.
    ecs : (Z, Y, X) bool
        ECS on the working grid; voxels outside the array are not ECS.
    voxel_size_nm, offset_nm : (3,) floats
        Working voxel edges and the physical corner of the grid's voxel 0 (nm).
    radius_vox : int
        The max-norm radius in voxels (SPEC: 1).
    """
    ecs = np.asarray(ecs, dtype=bool)
    vox = np.asarray(voxel_size_nm, float)
    # Position in voxel-centre units: voxel i's centre is at u = i.
    u = (np.asarray(vertices_nm, float) - np.asarray(offset_nm, float)) / vox - 0.5
    eps = 1e-6
    lo = np.ceil(u - radius_vox - eps).astype(np.int64)
    hi = np.floor(u + radius_vox + eps).astype(np.int64)
    span = int((hi - lo).max()) + 1 if len(u) else 0
    shape = np.asarray(ecs.shape)
    flat = ecs.reshape(-1)
    strides = np.array([shape[1] * shape[2], shape[2], 1])
    # Per axis and offset: is lo + o a candidate (within the radius and inside the array)?
    valid = [[(lo[:, a] + o <= hi[:, a]) & (lo[:, a] + o >= 0) & (lo[:, a] + o < shape[a])
              for o in range(span)] for a in range(3)]
    base = (lo * strides).sum(axis=1)
    facing = np.zeros(len(u), bool)
    for dz in range(span):
        for dy in range(span):
            okzy = valid[0][dz] & valid[1][dy]
            for dx in range(span):
                ok = okzy & valid[2][dx] & ~facing
                sel = np.flatnonzero(ok)
                if not len(sel):
                    continue
                hit = flat[base[sel] + dz * strides[0] + dy * strides[1] + dx]
                facing[sel[hit]] = True
    return facing


def dilate_on_mesh(mask, faces, rings: int, *, adjacency: sparse.spmatrix | None = None):
    """Grow a vertex set by ``rings`` steps along the mesh's edges (bool (V,) -> bool (V,))."""
    out = np.asarray(mask, dtype=bool).copy()
    if rings <= 0:
        return out
    adj = edge_adjacency(faces, len(out)) if adjacency is None else adjacency
    for _ in range(rings):
        out |= (adj @ out.astype(np.float64)) > 0
    return out


def faces_with_fraction(vertex_mask, faces, frac: float) -> np.ndarray:
    """Bool (F,): at least ``frac`` of the face's three vertices are set."""
    count = np.asarray(vertex_mask, bool)[np.asarray(faces)].sum(axis=1)
    return count >= frac * 3 - 1e-9


def wall_distance_vox(vertices_nm, offset_nm, extent_nm, voxel_size_nm) -> np.ndarray:
    """Distance from each vertex to the nearest volume face, in voxels of that face's axis."""
    p = np.asarray(vertices_nm, float) - np.asarray(offset_nm, float)
    ext = np.asarray(extent_nm, float)
    vox = np.asarray(voxel_size_nm, float)
    return (np.minimum(p, ext - p) / vox).min(axis=1)


def vertices_of(face_mask, faces, n_vertices: int) -> np.ndarray:
    """Bool (V,): vertices used by at least one selected face."""
    out = np.zeros(n_vertices, bool)
    out[np.asarray(faces)[np.asarray(face_mask, bool)].ravel()] = True
    return out


def patch_faces(
    vertices_nm, faces, ecs, voxel_size_nm, *, offset_nm, extent_nm, radius_vox: int = 1,
    rings: int = 2, frac: float = 0.5, cap_trim_vox: float = 2.0,
    adjacency: sparse.spmatrix | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ECS-facing patch of a cell's mesh (SPEC step 8).

    Parameters
    ----------
    vertices_nm, faces : arrays
        The cell's mesh (nm, physical frame, z, y, x).
    ecs : (Z, Y, X) bool
        Working-grid ECS.
    voxel_size_nm, offset_nm : (3,) floats
        Working voxel edges and physical corner of voxel 0 (nm).
    extent_nm : (3,) floats
        The crop's extent from that corner (nm).
    radius_vox, rings, frac, cap_trim_vox
        SPEC's 1 voxel (max-norm), 2 rings, 50 % and 2 voxels (see the module docstring).

    Returns
    -------
    patch : (F,) bool
        Faces in the patch.
    facing_raw : (V,) bool
        Vertices with an ECS voxel within ``radius_vox`` before the dilation.
    facing : (V,) bool
        After the dilation.
    """
    raw = ecs_facing_vertices(vertices_nm, ecs, voxel_size_nm, offset_nm, radius_vox=radius_vox)
    facing = dilate_on_mesh(raw, faces, rings, adjacency=adjacency)
    patch = faces_with_fraction(facing, faces, frac)
    near = wall_distance_vox(vertices_nm, offset_nm, extent_nm, voxel_size_nm) <= cap_trim_vox
    patch &= ~near[np.asarray(faces)].any(axis=1)
    return patch, raw, facing
