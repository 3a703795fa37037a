"""Analytic shapes and flat membranes: geometries whose curvature, gap or protrusion is known."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import PhantomError
from .base import (CELL_DTYPE, Phantom, _centres, _finish, _floats, _shape_for, _subvoxel, _voxel,
                   recipe)


# --------------------------------------------------------------------------------------------
# Analytic shapes: one convex or curved cell (id 1) in ECS


@recipe
def recipe_sphere(
    *, radius_nm: float = 400.0, voxel_nm: Any = 8.0, margin_nm: float = 160.0, seed: int = 0,
    jitter: bool = True,
) -> Phantom:
    """A ball of radius ``radius_nm`` (cell 1) surrounded by ECS.

    Truth: ``centre_nm`` (local frame), ``radius_nm``, ``mean_curvature`` = 1/R (1/nm, convex > 0).
    """
    vox = _voxel(voxel_nm)
    side = 2 * (radius_nm + margin_nm)
    shape = _shape_for(side, vox)
    centre = np.asarray(shape) * np.asarray(vox) / 2 + _subvoxel(seed, vox, jitter)
    z, y, x = _centres(shape, vox)
    inside = (z - centre[0]) ** 2 + (y - centre[1]) ** 2 + (x - centre[2]) ** 2 <= radius_nm**2
    truth = {"centre_nm": centre.tolist(), "radius_nm": radius_nm, "mean_curvature": 1 / radius_nm}
    return _finish("sphere", inside.astype(CELL_DTYPE), ~inside, vox, seed, truth)


@recipe
def recipe_cylinder(
    *, radius_nm: float = 50.0, length_nm: float = 960.0, voxel_nm: Any = 8.0,
    margin_nm: float = 160.0, seed: int = 0, jitter: bool = True,
) -> Phantom:
    """An infinite cylinder of radius ``radius_nm`` along x (cell 1), spanning the crop, in ECS.

    Truth: ``axis_nm`` (z, y of the axis, local frame), ``radius_nm``, ``mean_curvature`` = 1/(2r).
    """
    vox = _voxel(voxel_nm)
    side = 2 * (radius_nm + margin_nm)
    shape = _shape_for((side, side, length_nm), vox)
    centre = np.asarray(shape) * np.asarray(vox) / 2 + _subvoxel(seed, vox, jitter)
    z, y, x = _centres(shape, vox)
    inside = np.broadcast_to((z - centre[0]) ** 2 + (y - centre[1]) ** 2 <= radius_nm**2, shape)
    truth = {
        "axis_nm": centre[:2].tolist(),
        "radius_nm": radius_nm,
        "mean_curvature": 1 / (2 * radius_nm),
    }
    return _finish("cylinder", inside.astype(CELL_DTYPE), ~inside, vox, seed, truth)


@recipe
def recipe_torus(
    *, major_nm: float = 300.0, minor_nm: float = 100.0, voxel_nm: Any = 8.0,
    margin_nm: float = 160.0, seed: int = 0, jitter: bool = True,
) -> Phantom:
    """A torus (cell 1) in ECS: ring of radius ``major_nm`` in the y-x plane, tube ``minor_nm``.

    Truth: ``centre_nm``, the radii. Mean curvature at a surface point at tube angle theta
    (measured from the outer equator) is (R + 2 r cos theta) / (2 r (R + r cos theta)).
    """
    vox = _voxel(voxel_nm)
    side_xy = 2 * (major_nm + minor_nm + margin_nm)
    side_z = 2 * (minor_nm + margin_nm)
    shape = _shape_for((side_z, side_xy, side_xy), vox)
    centre = np.asarray(shape) * np.asarray(vox) / 2 + _subvoxel(seed, vox, jitter)
    z, y, x = _centres(shape, vox)
    rho = np.sqrt((y - centre[1]) ** 2 + (x - centre[2]) ** 2)
    inside = (rho - major_nm) ** 2 + (z - centre[0]) ** 2 <= minor_nm**2
    truth = {"centre_nm": centre.tolist(), "major_nm": major_nm, "minor_nm": minor_nm}
    return _finish("torus", inside.astype(CELL_DTYPE), ~inside, vox, seed, truth)


@recipe
def recipe_ellipsoid(
    *, semi_axes_nm: Any = (400.0, 250.0, 150.0), voxel_nm: Any = 8.0, margin_nm: float = 160.0,
    seed: int = 0, jitter: bool = True,
) -> Phantom:
    """An ellipsoid (cell 1) in ECS with semi-axes (a, b, c) along (z, y, x), in nm.

    Truth: ``centre_nm``, ``semi_axes_nm``.
    """
    vox = _voxel(voxel_nm)
    axes = np.asarray(_floats(semi_axes_nm, 3, "semi_axes_nm"))
    shape = _shape_for(2 * (axes + margin_nm), vox)
    centre = np.asarray(shape) * np.asarray(vox) / 2 + _subvoxel(seed, vox, jitter)
    z, y, x = _centres(shape, vox)
    q = ((z - centre[0]) / axes[0]) ** 2 + ((y - centre[1]) / axes[1]) ** 2
    q = q + ((x - centre[2]) / axes[2]) ** 2
    inside = q <= 1.0
    truth = {"centre_nm": centre.tolist(), "semi_axes_nm": axes.tolist()}
    return _finish("ellipsoid", inside.astype(CELL_DTYPE), ~inside, vox, seed, truth)


# --------------------------------------------------------------------------------------------
# Flat membranes: slabs, a dome, a dimple


@recipe
def recipe_slabs(
    *, gap_nm: float = 48.0, thickness_nm: float = 400.0, width_nm: float = 960.0,
    voxel_nm: Any = 8.0, lone: bool = False, seed: int = 0,
) -> Phantom:
    """Two slab cells stacked along z (ids 1 below, 2 above) with an ECS gap of ``gap_nm``.

    Each slab spans the crop in y and x. With ``lone=True`` cell 2 is replaced by ECS (one cell,
    no other cell in the crop). Truth: ``gap_nm`` and the z of the two membranes (local frame).
    """
    vox = _voxel(voxel_nm)
    depth = 2 * thickness_nm + gap_nm
    shape = _shape_for((depth, width_nm, width_nm), vox)
    z, _, _ = _centres(shape, vox)
    z = np.broadcast_to(z, shape)
    cells = np.zeros(shape, CELL_DTYPE)
    cells[z < thickness_nm] = 1
    if not lone:
        cells[z >= thickness_nm + gap_nm] = 2
    ecs = cells == 0
    truth = {"gap_nm": gap_nm, "membrane_z_nm": [thickness_nm, thickness_nm + gap_nm]}
    return _finish("slabs", cells, ecs, vox, seed, truth)


@recipe
def recipe_dome(
    *, height_nm: float = 120.0, base_radius_nm: float = 240.0, thickness_nm: float = 320.0,
    width_nm: float = 960.0, above_nm: float = 320.0, voxel_nm: Any = 8.0, seed: int = 0,
) -> Phantom:
    """A flat cell (id 1) whose top membrane carries a spherical-cap bump, with ECS above.

    The cap has base radius ``base_radius_nm`` and height ``height_nm``; its sphere radius is
    (a^2 + h^2) / (2 h). Truth: ``apex_nm``, ``cap_radius_nm``, the membrane z.
    """
    vox = _voxel(voxel_nm)
    shape = _shape_for((thickness_nm + above_nm, width_nm, width_nm), vox)
    z, y, x = _centres(shape, vox)
    cy, cx = shape[1] * vox[1] / 2, shape[2] * vox[2] / 2
    rs = (base_radius_nm**2 + height_nm**2) / (2 * height_nm)
    cz = thickness_nm + height_nm - rs
    cap = (z - cz) ** 2 + (y - cy) ** 2 + (x - cx) ** 2 <= rs**2
    inside = (z < thickness_nm) | (cap & (z >= thickness_nm))
    truth = {
        "membrane_z_nm": thickness_nm,
        "apex_nm": [thickness_nm + height_nm, cy, cx],
        "cap_radius_nm": rs,
        "height_nm": height_nm,
    }
    return _finish("dome", inside.astype(CELL_DTYPE), ~inside, vox, seed, truth)


@recipe
def recipe_dimple(
    *, radius_nm: float = 150.0, depth_nm: float = 150.0, thickness_nm: float = 480.0,
    width_nm: float = 960.0, above_nm: float = 240.0, voxel_nm: Any = 8.0, seed: int = 0,
) -> Phantom:
    """A flat cell (id 1) with a spherical dimple of radius ``radius_nm`` carved from its top.

    The carving sphere's centre sits ``radius_nm - depth_nm`` above the membrane, so the dimple is
    ``depth_nm`` deep; ECS fills the dimple and the space above. On the dimple the membrane is
    concave: H = -1/radius_nm. Truth: ``centre_nm``, ``radius_nm``, ``mean_curvature``.
    """
    vox = _voxel(voxel_nm)
    shape = _shape_for((thickness_nm + above_nm, width_nm, width_nm), vox)
    z, y, x = _centres(shape, vox)
    centre = np.array([thickness_nm + radius_nm - depth_nm, shape[1] * vox[1] / 2,
                       shape[2] * vox[2] / 2])
    hole = (z - centre[0]) ** 2 + (y - centre[1]) ** 2 + (x - centre[2]) ** 2 <= radius_nm**2
    inside = np.broadcast_to(z < thickness_nm, shape) & ~hole
    truth = {
        "centre_nm": centre.tolist(),
        "radius_nm": radius_nm,
        "membrane_z_nm": thickness_nm,
        "mean_curvature": -1 / radius_nm,
    }
    return _finish("dimple", inside.astype(CELL_DTYPE), ~inside, vox, seed, truth)


# --------------------------------------------------------------------------------------------
# More flat membranes (test geometries of the analysis)


@recipe
def recipe_wavy_slab(
    *, amplitude_nm: float = 24.0, wavelength_nm: float = 320.0, thickness_nm: float = 240.0,
    width_nm: float = 960.0, above_nm: float = 160.0, voxel_nm: Any = 8.0, seed: int = 0,
) -> Phantom:
    """A slab cell (id 1) whose top membrane is a sinusoid along x, with ECS above.

    The membrane is at z = thickness_nm + amplitude_nm * cos(2 pi x / wavelength_nm) (x local,
    from the crop's corner), constant along y. ``width_nm`` (y and x) is rounded up to a whole
    number of wavelengths so the surface is periodic across the crop. Truth: the membrane's mean
    z, ``amplitude_nm``, ``wavelength_nm``.
    """
    vox = _voxel(voxel_nm)
    if not 0 < amplitude_nm < thickness_nm:
        raise PhantomError(f"amplitude_nm ({amplitude_nm:g}) must be > 0 and below "
                           f"thickness_nm ({thickness_nm:g})")
    periods = max(1, int(np.ceil(width_nm / wavelength_nm - 1e-9)))
    width = periods * wavelength_nm
    shape = _shape_for((thickness_nm + amplitude_nm + above_nm, width, width), vox)
    z, _, x = _centres(shape, vox)
    top = thickness_nm + amplitude_nm * np.cos(2 * np.pi * x / wavelength_nm)
    inside = np.broadcast_to(z < top, shape)
    truth = {
        "membrane_z_nm": thickness_nm,
        "amplitude_nm": amplitude_nm,
        "wavelength_nm": wavelength_nm,
        "periods": periods,
    }
    return _finish("wavy_slab", inside.astype(CELL_DTYPE), ~inside, vox, seed, truth)


@recipe
def recipe_sphere_above_slab(
    *, radius_nm: float = 160.0, gap_nm: float = 48.0, thickness_nm: float = 160.0,
    width_nm: float = 640.0, above_nm: float = 160.0, shift_nm: Any = (5.3, -3.1, 6.7),
    voxel_nm: Any = 8.0, seed: int = 0,
) -> Phantom:
    """A ball (cell 1) hovering ``gap_nm`` above a slab cell (id 2) that spans the crop's bottom.

    The slab's membrane is at z = thickness_nm; the ball's centre at thickness_nm + gap_nm +
    radius_nm, centred in y and x, then moved by ``shift_nm`` (z, y, x; the same physical shift at
    every voxel size, so that one geometry can be written at several and sits at a generic
    sub-voxel position, and the gap is gap_nm + shift_nm[0]); ECS everywhere else. The ball is the cell with the larger
    ECS interface when 4 pi R^2 > width^2. Truth: ``centre_nm``, ``radius_nm``, ``gap_nm``.
    """
    vox = _voxel(voxel_nm)
    shift = np.asarray(_floats(shift_nm, 3, "shift_nm"))
    depth = thickness_nm + gap_nm + 2 * radius_nm + above_nm
    shape = _shape_for((depth, width_nm, width_nm), vox)
    z, y, x = _centres(shape, vox)
    centre = np.array([thickness_nm + gap_nm + radius_nm, shape[1] * vox[1] / 2,
                       shape[2] * vox[2] / 2]) + shift
    ball = (z - centre[0]) ** 2 + (y - centre[1]) ** 2 + (x - centre[2]) ** 2 <= radius_nm**2
    cells = np.zeros(shape, CELL_DTYPE)
    cells[np.broadcast_to(z < thickness_nm, shape)] = 2
    cells[ball] = 1
    truth = {"centre_nm": centre.tolist(), "radius_nm": radius_nm,
             "gap_nm": gap_nm + float(shift[0]), "membrane_z_nm": thickness_nm}
    return _finish("sphere_above_slab", cells, cells == 0, vox, seed, truth)


@recipe
def recipe_tilted_slab(
    *, tilt_deg: float = 23.0, azimuth_deg: float = 31.0, size_nm: float = 960.0,
    voxel_nm: Any = 8.0, seed: int = 0,
) -> Phantom:
    """A flat membrane at a slant to the grid: cell 1 below a plane through the crop's centre.

    The plane's normal is tilted ``tilt_deg`` from z, towards the direction ``azimuth_deg`` in
    the y-x plane; ECS is above it. A grid-aligned slab rasterises to an exactly flat staircase-free
    mesh (|H| = 0), so this is the membrane that shows the measurement floor of |H|. Truth:
    ``normal`` (z, y, x), ``centre_nm``, ``mean_curvature`` = 0.
    """
    vox = _voxel(voxel_nm)
    shape = _shape_for(size_nm, vox)
    t, a = np.radians(tilt_deg), np.radians(azimuth_deg)
    normal = np.array([np.cos(t), np.sin(t) * np.cos(a), np.sin(t) * np.sin(a)])
    centre = np.asarray(shape) * np.asarray(vox) / 2 + _subvoxel(seed, vox, True)
    z, y, x = _centres(shape, vox)
    side = (z - centre[0]) * normal[0] + (y - centre[1]) * normal[1] + (x - centre[2]) * normal[2]
    inside = side < 0
    truth = {"normal": normal.tolist(), "centre_nm": centre.tolist(), "mean_curvature": 0.0}
    return _finish("tilted_slab", inside.astype(CELL_DTYPE), ~inside, vox, seed, truth)
