"""Tissue-like crops: packed cells with gaps of known width, microvilli, partial contacts."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import PhantomError
from .base import (CELL_DTYPE, MAX_VOXELS, Phantom, _centres, _finish, _floats, _grid_shape,
                   _shape_for, _subvoxel, _voxel, recipe)

#: The most float64 terms packed_cells holds at once (2^27, 1 GiB): a plane's distance to every
#: seed, or a width for every pair of cells.
MAX_PLANE_TERMS = 2**27


# --------------------------------------------------------------------------------------------
# Tissue-like crops


@recipe
def recipe_packed_cells(
    *, n_cells: int = 24, size_nm: Any = 1200.0, gap_nm: float = 40.0, gap_log_sd: float = 0.4,
    voxel_nm: Any = 8.0, seed: int = 0,
) -> Phantom:
    """Cells packed as a Voronoi tessellation of random seeds, with ECS gaps between them.

    Every pair of neighbouring cells (a, b) gets its own gap width w_ab, drawn from a log-normal
    distribution of median ``gap_nm`` and log-sd ``gap_log_sd`` (0 gives a constant gap). A voxel
    is ECS when its distance to the bisector plane of its two nearest seeds is below w_ab / 2, so
    the membranes of a and b stand w_ab apart along the plane's normal. Cells fill the crop to its
    faces, as tissue does. Truth: ``seeds_nm``, ``pair_gap_nm`` {"a-b": w_ab}, ``gap_nm``.
    """
    vox = _voxel(voxel_nm)
    if n_cells < 2:
        raise PhantomError(f"n_cells must be >= 2, got {n_cells}")
    ext = np.broadcast_to(np.asarray(_floats(size_nm, None, "size_nm"), float), (3,))
    # The generator holds every seed's distance for one plane at a time, and a width for every
    # pair of cells: both grow with n_cells, beyond the crop's own size.
    grid = _grid_shape(ext, vox)
    plane = grid[1] * grid[2]
    # (A crop too large in itself is refused as such, by _shape_for.)
    if math.prod(grid) <= MAX_VOXELS and max(plane, n_cells) * n_cells > MAX_PLANE_TERMS:
        raise PhantomError(
            f"n_cells = {n_cells} is too many for planes of {plane:,} voxels: the generator "
            f"would hold {max(plane, n_cells) * n_cells:,} distances at once, more than "
            f"{MAX_PLANE_TERMS:,} (1 GiB); give fewer cells or a coarser voxel_nm")
    shape = _shape_for(ext, vox)
    rng = np.random.default_rng(seed)
    seeds = rng.uniform(0, 1, size=(n_cells, 3)) * np.asarray(shape) * np.asarray(vox)
    # One width per unordered pair, drawn in a fixed order so the result does not depend on
    # which pairs turn out to be neighbours.
    widths = gap_nm * np.exp(gap_log_sd * rng.standard_normal((n_cells, n_cells)))
    widths = np.triu(widths, 1)
    widths = widths + widths.T

    cells = np.zeros(shape, CELL_DTYPE)
    ecs = np.zeros(shape, bool)
    z, y, x = _centres(shape, vox)
    # Squared distances to every seed, built separably (a plane's y and x terms are computed once)
    # in the order (dz^2 + dy^2) + dx^2 of a sum over the three axes.
    dy2 = (y[0, :, :, None] - seeds[:, 1]) ** 2          # (Y, 1, n)
    dx2 = (x[0, :, :, None] - seeds[:, 2]) ** 2          # (1, X, n)
    cols = np.arange(n_cells)
    for k in range(shape[0]):
        d2 = ((z[k, 0, 0] - seeds[:, 0]) ** 2 + dy2) + dx2   # (Y, X, n)
        a = d2.argmin(axis=2)
        da = np.take_along_axis(d2, a[..., None], axis=2)[..., 0]
        d2[a[..., None] == cols] = np.inf
        b = d2.argmin(axis=2)
        db = np.take_along_axis(d2, b[..., None], axis=2)[..., 0]
        sep = np.linalg.norm(seeds[a] - seeds[b], axis=-1)
        dist_plane = (db - da) / (2 * sep)
        in_gap = dist_plane < widths[a, b] / 2
        cells[k] = np.where(in_gap, 0, a + 1)
        ecs[k] = in_gap
    present = np.unique(cells[cells > 0])
    pair_gap = {
        f"{i + 1}-{j + 1}": float(widths[i, j])
        for i in range(n_cells) for j in range(i + 1, n_cells)
    }
    truth = {
        "seeds_nm": seeds.tolist(),
        "pair_gap_nm": pair_gap,
        "gap_nm": gap_nm,
        "cell_ids": present.tolist(),
    }
    return _finish("packed_cells", cells, ecs, vox, seed, truth)


@recipe
def recipe_microvilli(
    *, radius_nm: float = 50.0, length_nm: float = 300.0, spacing_nm: float = 240.0,
    base_nm: float = 240.0, lumen_nm: float = 520.0, width_nm: float = 960.0,
    opposite_cell: bool = True, voxel_nm: Any = 8.0, seed: int = 0,
) -> Phantom:
    """A brush border: microvilli on a flat cell reaching into an ECS lumen.

    Cell 1 is a slab of thickness ``base_nm`` (membrane at z = base_nm). On a square lattice of
    pitch ``spacing_nm`` stand cylinders of radius ``radius_nm`` whose total length, hemispherical
    tip included, is ``length_nm`` above the membrane. Above them is an ECS lumen; with
    ``opposite_cell`` the lumen is closed by a second cell (id 2) at the top, ``lumen_nm`` above
    the membrane. Truth: the villus axes (y, x), ``tip_z_nm``, ``membrane_z_nm``.
    """
    vox = _voxel(voxel_nm)
    if length_nm < radius_nm:
        raise PhantomError(f"length_nm ({length_nm:g}) must be at least radius_nm "
                           f"({radius_nm:g})")
    depth = base_nm + lumen_nm + (base_nm if opposite_cell else 0.0)
    shape = _shape_for((depth, width_nm, width_nm), vox)
    z, y, x = _centres(shape, vox)
    ny = max(1, int(shape[1] * vox[1] // spacing_nm))
    nx = max(1, int(shape[2] * vox[2] // spacing_nm))
    ys = (np.arange(ny) + 0.5) * (shape[1] * vox[1] / ny)
    xs = (np.arange(nx) + 0.5) * (shape[2] * vox[2] / nx)
    shaft_top = base_nm + length_nm - radius_nm
    inside = np.broadcast_to(z < base_nm, shape).copy()
    for vy in ys:
        for vx in xs:
            r2 = (y - vy) ** 2 + (x - vx) ** 2
            shaft = (r2 <= radius_nm**2) & (z >= base_nm - vox[0]) & (z <= shaft_top)
            tip = r2 + (z - shaft_top) ** 2 <= radius_nm**2
            inside |= shaft | tip
    cells = inside.astype(CELL_DTYPE)
    if opposite_cell:
        cells[np.broadcast_to(z >= base_nm + lumen_nm, shape)] = 2
    ecs = cells == 0
    truth = {
        "membrane_z_nm": base_nm,
        "tip_z_nm": base_nm + length_nm,
        "shaft_top_z_nm": shaft_top,
        "axes_yx_nm": [[float(a), float(b)] for a in ys for b in xs],
        "radius_nm": radius_nm,
    }
    return _finish("microvilli", cells, ecs, vox, seed, truth)


@recipe
def recipe_sphere_contact(
    *, radius_nm: float = 480.0, contact_nm: float = 0.0, margin_nm: float = 160.0,
    voxel_nm: Any = 16.0, seed: int = 0,
) -> Phantom:
    """A ball (cell 1) whose lower part is pressed into a second cell (id 2), the rest in ECS.

    Cell 2 fills every voxel below the plane z = z_c + contact_nm (z_c the ball's centre) that
    is not in the ball; ECS fills the rest. The ball's membrane is against cell 2 below the plane
    and against ECS above it. By Archimedes' hat-box theorem the ECS-facing share of the ball's
    area is (R - contact_nm) / (2 R). Truth: ``ecs_area_frac``, ``centre_nm``, ``radius_nm``.
    """
    vox = _voxel(voxel_nm)
    if not -radius_nm < contact_nm < radius_nm:
        raise PhantomError(f"contact_nm ({contact_nm:g}) must lie strictly within "
                           f"+-radius_nm ({radius_nm:g})")
    side = 2 * (radius_nm + margin_nm)
    shape = _shape_for(side, vox)
    centre = np.asarray(shape) * np.asarray(vox) / 2 + _subvoxel(seed, vox, True)
    z, y, x = _centres(shape, vox)
    ball = (z - centre[0]) ** 2 + (y - centre[1]) ** 2 + (x - centre[2]) ** 2 <= radius_nm**2
    below = np.broadcast_to(z < centre[0] + contact_nm, shape)
    cells = np.zeros(shape, CELL_DTYPE)
    cells[below & ~ball] = 2
    cells[ball] = 1
    truth = {
        "centre_nm": centre.tolist(),
        "radius_nm": radius_nm,
        "contact_nm": contact_nm,
        "ecs_area_frac": (radius_nm - contact_nm) / (2 * radius_nm),
    }
    return _finish("sphere_contact", cells, cells == 0, vox, seed, truth)
