"""Phantom crops: synthetic CellMap ground truth with known geometry.

The CellMap bucket cannot be reached from the machines that test this project, so every test and the
offline demo read crops that this module writes, in exactly the bucket's layout and metadata
(``<dataset>/<dataset>.zarr/recon-1/labels/groundtruth/crop<N>/{cell,ecs}/s0``; zarr v2 or v3;
OME-NGFF multiscales v0.4 or v0.5), through the same reader that reads the bucket
(:func:`sitegen.io.open_crop`).

A *recipe* is a named function ``recipe(*, voxel_nm, seed, ...) -> Phantom`` that rasterises a
geometry at the centres of the native voxels. It returns the label arrays together with the ground
truth it was built from (radii, gap widths, designed fractions), so that tests compare the pipeline
with the answer it should give. Every recipe is deterministic: the same parameters and seed give
the same arrays, bit for bit.

Coordinates: arrays are indexed z, y, x. Geometry is defined in the crop's *local* frame, in nm from
the corner of voxel 0; the physical frame adds ``offset_nm`` (the corner of voxel 0), and the
OME-NGFF translation is ``offset_nm + voxel_size_nm / 2`` (the centre of voxel 0).

A catalog row points at a recipe with a source string ``phantom:<recipe>?<key>=<value>&...``
(see :func:`parse_source`); :func:`materialize` writes it into a cache folder on first use.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import inspect
import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping
from urllib.parse import parse_qsl

import numpy as np

from .errors import PhantomError

__all__ = [
    "Phantom",
    "RECIPES",
    "make",
    "parse_source",
    "write_crop",
    "materialize",
    "crop_group_path",
]

CELL_DTYPE = np.uint32


@dataclass(frozen=True)
class Phantom:
    """A synthetic crop and the ground truth it was built from.

    Attributes
    ----------
    recipe : str
        Name of the recipe that made it.
    params : mapping
        The recipe's parameters, defaults filled in.
    cells : (Z, Y, X) uint32 array
        Instance ids, 0 = no cell.
    ecs : (Z, Y, X) bool array
        Extracellular space.
    voxel_size_nm : (3,) tuple of float
        Native voxel size, z, y, x, in nm.
    offset_nm : (3,) tuple of float
        Physical position of the corner of voxel 0, z, y, x, in nm.
    truth : mapping
        Recipe-specific ground truth in the local frame (nm from the corner of voxel 0).
    """

    recipe: str
    params: Mapping[str, Any]
    cells: np.ndarray
    ecs: np.ndarray
    voxel_size_nm: tuple[float, float, float]
    offset_nm: tuple[float, float, float]
    truth: Mapping[str, Any] = field(default_factory=dict)

    @property
    def translation_nm(self) -> tuple[float, float, float]:
        """OME-NGFF translation: the centre of voxel 0, ``offset_nm + voxel_size_nm / 2`` (nm)."""
        return tuple(float(o + v / 2) for o, v in zip(self.offset_nm, self.voxel_size_nm))

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.cells.shape)


# --------------------------------------------------------------------------------------------
# Recipe registry and helpers


RECIPES: dict[str, Callable[..., Phantom]] = {}


def recipe(func: Callable[..., Phantom]) -> Callable[..., Phantom]:
    """Register ``func`` as a recipe under its name without the ``recipe_`` prefix.

    The registered function records its parameters, defaults filled in, in ``Phantom.params``.
    """
    name = func.__name__.removeprefix("recipe_")
    sig = inspect.signature(func)

    @functools.wraps(func)
    def wrapper(**kwargs: Any) -> Phantom:
        bound = sig.bind(**kwargs)
        bound.apply_defaults()
        result = func(**bound.arguments)
        params = {k: _jsonable(v) for k, v in bound.arguments.items()}
        return dataclasses.replace(result, params=params)

    RECIPES[name] = wrapper
    return wrapper


def _voxel(voxel_nm: Any) -> tuple[float, float, float]:
    """Normalise a voxel size given as a number, a 'z,y,x' string or a 3-sequence."""
    if isinstance(voxel_nm, str):
        parts = [p for p in voxel_nm.replace("x", ",").split(",") if p.strip()]
        voxel_nm = [float(p) for p in parts]
    if np.isscalar(voxel_nm):
        voxel_nm = [float(voxel_nm)] * 3
    vox = tuple(float(v) for v in voxel_nm)
    if len(vox) != 3 or not all(v > 0 for v in vox):
        raise PhantomError(f"voxel_nm must be a positive number or three of them, got {voxel_nm!r}")
    return vox


def _shape_for(extent_nm: Any, vox: tuple[float, float, float]) -> tuple[int, int, int]:
    ext = np.broadcast_to(np.asarray(extent_nm, dtype=float), (3,))
    shape = tuple(int(max(1, round(e / v))) for e, v in zip(ext, vox))
    return shape


def _centres(shape: tuple[int, int, int], vox: tuple[float, float, float]):
    """Open grids of voxel-centre coordinates (local nm), broadcastable to ``shape``."""
    z = (np.arange(shape[0]) + 0.5) * vox[0]
    y = (np.arange(shape[1]) + 0.5) * vox[1]
    x = (np.arange(shape[2]) + 0.5) * vox[2]
    return z[:, None, None], y[None, :, None], x[None, None, :]


def _offset(seed: int, vox: tuple[float, float, float]) -> tuple[float, float, float]:
    """A non-zero, seed-dependent crop corner (whole voxels, as in the bucket)."""
    rng = np.random.default_rng([seed, 7919])
    steps = rng.integers(100, 4000, size=3)
    return tuple(float(s * v) for s, v in zip(steps, vox))


def _subvoxel(seed: int, vox: tuple[float, float, float], jitter: bool) -> np.ndarray:
    """A seed-dependent sub-voxel shift of an analytic centre (nm), or zero."""
    if not jitter:
        return np.zeros(3)
    rng = np.random.default_rng([seed, 104729])
    return rng.uniform(-0.5, 0.5, size=3) * np.asarray(vox)


def _finish(name: str, cells: np.ndarray, ecs: np.ndarray, vox, seed: int, truth) -> Phantom:
    cells = np.ascontiguousarray(cells, dtype=CELL_DTYPE)
    ecs = np.ascontiguousarray(ecs, dtype=bool)
    return Phantom(
        recipe=name,
        params={},  # filled in by the @recipe wrapper
        cells=cells,
        ecs=ecs,
        voxel_size_nm=vox,
        offset_nm=_offset(seed, vox),
        truth=dict(truth),
    )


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
    ext = np.broadcast_to(np.asarray(_floats(size_nm, None, "size_nm"), float), (3,))
    shape = _shape_for(ext, vox)
    if n_cells < 2:
        raise PhantomError(f"packed_cells: n_cells must be >= 2, got {n_cells}")
    rng = np.random.default_rng(seed)
    seeds = rng.uniform(0, 1, size=(n_cells, 3)) * np.asarray(shape) * np.asarray(vox)
    # One width per unordered pair, drawn in a fixed order so the result does not depend on
    # which pairs turn out to be neighbours.
    widths = gap_nm * np.exp(gap_log_sd * rng.standard_normal((n_cells, n_cells)))
    widths = np.triu(widths, 1)
    widths = widths + widths.T

    cells = np.zeros(shape, CELL_DTYPE)
    ecs = np.zeros(shape, bool)
    _, y, x = _centres(shape, vox)
    yy, xx = np.broadcast_arrays(y[0], x[0])
    plane = np.stack([yy.ravel(), xx.ravel()], axis=1)
    for k in range(shape[0]):
        zc = (k + 0.5) * vox[0]
        pts = np.column_stack([np.full(len(plane), zc), plane])
        d2 = ((pts[:, None, :] - seeds[None, :, :]) ** 2).sum(axis=2)
        two = np.argpartition(d2, 1, axis=1)[:, :2]
        rows = np.arange(len(pts))
        swap = d2[rows, two[:, 0]] > d2[rows, two[:, 1]]
        two[swap] = two[swap][:, ::-1]
        a, b = two[:, 0], two[:, 1]
        sep = np.linalg.norm(seeds[a] - seeds[b], axis=1)
        dist_plane = (d2[rows, b] - d2[rows, a]) / (2 * sep)
        in_gap = dist_plane < widths[a, b] / 2
        cells[k] = np.where(in_gap, 0, a + 1).reshape(shape[1:])
        ecs[k] = in_gap.reshape(shape[1:])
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
    depth = base_nm + lumen_nm + (base_nm if opposite_cell else 0.0)
    shape = _shape_for((depth, width_nm, width_nm), vox)
    z, y, x = _centres(shape, vox)
    if length_nm < radius_nm:
        raise PhantomError("microvilli: length_nm must be at least radius_nm")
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
        raise PhantomError("wavy_slab: amplitude_nm must be > 0 and below thickness_nm")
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
        raise PhantomError("sphere_contact: contact_nm must lie strictly within +-radius_nm")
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
    depth = thickness_nm + gap_nm + 2 * radius_nm + above_nm
    shape = _shape_for((depth, width_nm, width_nm), vox)
    z, y, x = _centres(shape, vox)
    shift = np.asarray(_floats(shift_nm, 3, "shift_nm"))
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


# --------------------------------------------------------------------------------------------
# Recipe parameters: defaults, parsing of catalog source strings


def _jsonable(value: Any) -> Any:
    if isinstance(value, (tuple, list, np.ndarray)):
        return [float(v) for v in value]
    return value


def _floats(value: Any, n: int | None, name: str) -> list[float]:
    if isinstance(value, str):
        value = [float(p) for p in value.replace("x", ",").split(",") if p.strip()]
    if np.isscalar(value):
        value = [float(value)]
    out = [float(v) for v in value]
    if n is not None and len(out) != n:
        raise PhantomError(f"{name} needs {n} numbers, got {value!r}")
    return out


def _coerce(recipe_name: str, key: str, text: str, default: Any) -> Any:
    """Convert a source-string value to the type of the recipe parameter's default."""
    try:
        if isinstance(default, bool):
            if text.lower() in ("1", "true", "yes"):
                return True
            if text.lower() in ("0", "false", "no"):
                return False
            raise ValueError(text)
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float):
            return float(text)
        if isinstance(default, (tuple, list)):
            return tuple(_floats(text, len(default), key))
        return text  # voxel_nm and size_nm accept a number or 'z,y,x'
    except (ValueError, PhantomError) as exc:
        raise PhantomError(
            f"phantom recipe {recipe_name!r}: parameter {key!r} has a bad value {text!r} ({exc})"
        ) from None


#: Writer options a source string may carry besides the recipe's own parameters.
WRITER_OPTIONS = {"zarr_format": 2, "ngff": "0.4"}


def parse_source(source: str) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """Split ``phantom:<recipe>?k=v&...`` into (recipe, recipe params, writer options).

    Writer options are ``zarr_format`` (2 or 3) and ``ngff`` ('0.4' or '0.5').
    Raises :class:`PhantomError` naming the recipe and key for anything unknown or malformed.
    """
    if not source.startswith("phantom:"):
        raise PhantomError(f"not a phantom source: {source!r} (expected 'phantom:<recipe>?...')")
    body = source[len("phantom:"):]
    name, _, query = body.partition("?")
    if name not in RECIPES:
        raise PhantomError(f"unknown phantom recipe {name!r} (known: {', '.join(sorted(RECIPES))})")
    sig = inspect.signature(RECIPES[name]).parameters
    params: dict[str, Any] = {}
    options = dict(WRITER_OPTIONS)
    for key, text in parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query)):
        if key in WRITER_OPTIONS:
            options[key] = int(text) if key == "zarr_format" else text
        elif key in sig:
            params[key] = _coerce(name, key, text, sig[key].default)
        else:
            raise PhantomError(
                f"phantom recipe {name!r} has no parameter {key!r} "
                f"(known: {', '.join(list(sig) + list(WRITER_OPTIONS))})"
            )
    _check_writer_options(options)
    return name, params, options


def make(name: str, **params: Any) -> Phantom:
    """Build phantom ``name`` with ``params`` (unknown names or parameters raise PhantomError)."""
    if name not in RECIPES:
        raise PhantomError(f"unknown phantom recipe {name!r} (known: {', '.join(sorted(RECIPES))})")
    sig = inspect.signature(RECIPES[name]).parameters
    unknown = sorted(set(params) - set(sig))
    if unknown:
        raise PhantomError(f"phantom recipe {name!r} has no parameter(s) {', '.join(unknown)}")
    return RECIPES[name](**params)


# --------------------------------------------------------------------------------------------
# Writing in the CellMap layout


def crop_group_path(root: os.PathLike | str, dataset: str, crop: str) -> Path:
    """``<root>/<dataset>/<dataset>.zarr/recon-1/labels/groundtruth/<crop>``, as in the bucket."""
    return Path(root) / dataset / f"{dataset}.zarr" / "recon-1" / "labels" / "groundtruth" / crop


def _check_writer_options(options: Mapping[str, Any]) -> None:
    if options.get("zarr_format") not in (2, 3):
        raise PhantomError(f"zarr_format must be 2 or 3, got {options.get('zarr_format')!r}")
    if options.get("ngff") not in ("0.4", "0.5"):
        raise PhantomError(f"ngff must be '0.4' or '0.5', got {options.get('ngff')!r}")
    if options.get("ngff") == "0.5" and options.get("zarr_format") != 3:
        raise PhantomError("OME-NGFF 0.5 is defined on zarr v3 only (use zarr_format=3)")


def _multiscales(name: str, vox, translation, version: str, levels: int) -> dict:
    datasets = []
    for lvl in range(levels):
        f = 2**lvl
        scale = [v * f for v in vox]
        # Level l's voxel 0 covers native voxels 0..f-1: its centre moves by (f - 1) / 2 voxels.
        trans = [t + (f - 1) * v / 2 for t, v in zip(translation, vox)]
        datasets.append({
            "path": f"s{lvl}",
            "coordinateTransformations": [
                {"type": "scale", "scale": scale},
                {"type": "translation", "translation": trans},
            ],
        })
    ms = {
        "axes": [{"name": a, "type": "space", "unit": "nanometer"} for a in "zyx"],
        "datasets": datasets,
        "name": name,
    }
    if version == "0.4":
        ms["version"] = "0.4"
        return {"multiscales": [ms]}
    return {"ome": {"version": "0.5", "multiscales": [ms]}}


def _annotation_attrs(class_name: str, data: np.ndarray, instance: bool) -> dict:
    present = int(np.count_nonzero(data))
    kind = "instance_segmentation" if instance else "semantic_segmentation"
    attrs = {
        "class_name": class_name,
        "annotation_type": {"type": kind, "encoding": {"absent": 0, "present": 1}},
        "complement_counts": {"absent": int(data.size - present)},
    }
    return {"cellmap": {"annotation": attrs}}


def write_crop(
    phantom: Phantom,
    root: os.PathLike | str,
    *,
    dataset: str = "phantom",
    crop: str = "crop1",
    zarr_format: int = 2,
    ngff: str = "0.4",
    chunks: int = 64,
    levels: int = 2,
    classes: Mapping[str, np.ndarray] | None = None,
) -> Path:
    """Write ``phantom`` as a CellMap ground-truth crop and return the crop group's path.

    Parameters
    ----------
    phantom : Phantom
        What to write.
    root : path
        Folder standing in for the bucket root.
    dataset, crop : str
        Names in the layout ``<dataset>/<dataset>.zarr/recon-1/labels/groundtruth/<crop>``.
    zarr_format : {2, 3}
        Zarr format of every group and array.
    ngff : {'0.4', '0.5'}
        OME-NGFF version of the ``multiscales`` metadata (0.5 needs zarr v3).
    chunks : int
        Chunk edge in voxels.
    levels : int
        Number of scale levels (s0 native, each further one 2x coarser by striding).
    classes : mapping, optional
        Label arrays to write, by class name; default ``{"cell": cells, "ecs": ecs}``.
    """
    import zarr

    _check_writer_options({"zarr_format": zarr_format, "ngff": ngff})
    if classes is None:
        classes = {"cell": phantom.cells, "ecs": phantom.ecs.astype(np.uint8)}
    path = crop_group_path(root, dataset, crop)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Create the intermediate groups of the layout, so that the dataset is a valid zarr hierarchy.
    container = Path(root) / dataset / f"{dataset}.zarr"
    for sub in (container, container / "recon-1", container / "recon-1" / "labels",
                container / "recon-1" / "labels" / "groundtruth"):
        if not ((sub / ".zgroup").exists() or (sub / "zarr.json").exists()):
            zarr.open_group(str(sub), mode="a", zarr_format=zarr_format)
    group = zarr.open_group(str(path), mode="w", zarr_format=zarr_format)
    group.attrs.update({
        "cellmap": {"annotation": {"class_names": list(classes), "source": f"phantom:{phantom.recipe}"}}
    })
    for name, data in classes.items():
        sub = group.create_group(name)
        sub.attrs.update(_multiscales(name, phantom.voxel_size_nm, phantom.translation_nm, ngff, levels))
        for lvl in range(levels):
            f = 2**lvl
            level = data[::f, ::f, ::f] if f > 1 else data
            arr = sub.create_array(
                f"s{lvl}", shape=level.shape, dtype=level.dtype,
                chunks=tuple(min(chunks, max(1, s)) for s in level.shape),
            )
            arr[...] = level
            arr.attrs.update(_annotation_attrs(name, level, instance=(name == "cell")))
    return path


def _fingerprint(recipe_name: str, params: Mapping[str, Any], options: Mapping[str, Any]) -> str:
    text = json.dumps({"recipe": recipe_name, "params": params, "options": options}, sort_keys=True,
                      default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def materialize(source: str, cache_dir: os.PathLike | str, *, dataset: str, crop: str) -> Path:
    """Write the phantom a catalog source names into ``cache_dir`` unless it is already there.

    The crop is written to a temporary folder and moved into place, so an interrupted run never
    leaves half a crop behind; a fingerprint of the recipe, parameters and writer options decides
    whether an existing copy is current. Returns the crop group's path.
    """
    name, params, options = parse_source(source)
    fp = _fingerprint(name, params, options)
    final = crop_group_path(cache_dir, dataset, crop)
    # The fingerprint sits outside the zarr hierarchy, where zarr does not see a stray file.
    stamp = Path(cache_dir) / ".stamps" / f"{dataset}__{crop}"
    if final.is_dir() and stamp.exists() and stamp.read_text().strip() == fp:
        return final
    phantom = make(name, **params)
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".phantom-", dir=cache_dir))
    try:
        written = write_crop(phantom, tmp, dataset=dataset, crop=crop, **options)
        final.parent.mkdir(parents=True, exist_ok=True)
        # The dataset's intermediate groups: copy their metadata once.
        for sub in (written.parents[i] for i in range(1, 5)):
            rel = sub.relative_to(tmp)
            for meta in (".zgroup", ".zattrs", "zarr.json"):
                if (sub / meta).exists() and not (cache_dir / rel / meta).exists():
                    (cache_dir / rel).mkdir(parents=True, exist_ok=True)
                    shutil.copy2(sub / meta, cache_dir / rel / meta)
        stamp.unlink(missing_ok=True)
        if final.exists():
            shutil.rmtree(final)
        os.replace(written, final)
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(fp + "\n")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return final
