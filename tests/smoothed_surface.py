"""Test helper: "the smoothed surface", the reference that separates an estimator's error from the
bias of the 24 nm blur (issue 3).

The pipeline blurs a *binary* 16 nm mask with a Gaussian of sigma 24 nm and surfaces it at 0.5.
The blur moves the surface and changes its curvature (a cylinder of radius 50 nm comes out about
15 % too curved), so comparing the mesh's H with the analytic H mixes two errors. The reference
here applies the same blur to the *analytic* shape, sampled finely, and takes the mean curvature
of the 0.5 level set of that smooth field:

    H = -div(grad f / |grad f|) / 2         (f = 1 inside, so convex gives H > 0)

Two implementations:

- :func:`grid_reference` works for any shape given its signed distance: the indicator is sampled
  on a fine grid (default 4 nm) cropped to the points' box plus 4 sigma, anti-aliased by partial
  volume (occupancy clip(1/2 - sd/step, 0, 1), exact for a plane, second order for a curved
  surface), blurred with the same Gaussian, differentiated by central differences, and
  interpolated trilinearly. Each query point is first moved onto the 0.5 level set by two Newton
  steps along grad f, so that a vertex that sits a few nm off the analytic level set (binary
  rasterisation) reads the curvature of *the* surface, not of a neighbouring level set.
- :func:`radial_reference` is exact for shapes whose blurred field is radially symmetric (a ball,
  an infinite cylinder): the blurred indicator at distance rho from the centre (axis) is the
  probability that a Gaussian point around rho falls inside, a non-central chi-square CDF; the 0.5
  level set is a sphere (cylinder) of radius rho_0 and H = 1/rho_0 (1/(2 rho_0)). It needs no grid,
  which keeps large spheres cheap; a test checks it against :func:`grid_reference`.

All coordinates are physical nm, z, y, x, in the frame of the mesh (phantom local + offset_nm).
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy import ndimage, optimize, stats

SIGMA_NM = 24.0  # 1.5 working voxels of 16 nm, SPEC step 3


# --------------------------------------------------------------------------------------------
# Signed distances of the analytic shapes (negative inside), physical frame


def sphere_sd(centre_nm, radius_nm) -> Callable[[np.ndarray], np.ndarray]:
    c = np.asarray(centre_nm, float)
    return lambda p: np.linalg.norm(p - c, axis=-1) - radius_nm


def cylinder_sd(axis_zy_nm, radius_nm) -> Callable[[np.ndarray], np.ndarray]:
    """Infinite cylinder along x."""
    a = np.asarray(axis_zy_nm, float)
    return lambda p: np.linalg.norm(p[..., :2] - a, axis=-1) - radius_nm


def torus_sd(centre_nm, major_nm, minor_nm) -> Callable[[np.ndarray], np.ndarray]:
    """Ring in the y-x plane (exact signed distance)."""
    c = np.asarray(centre_nm, float)

    def sd(p):
        d = p - c
        rho = np.hypot(d[..., 1], d[..., 2])
        return np.hypot(rho - major_nm, d[..., 0]) - minor_nm

    return sd


def ellipsoid_sd(centre_nm, semi_axes_nm) -> Callable[[np.ndarray], np.ndarray]:
    """First-order signed distance F / |grad F| of F = sqrt(q) - 1 (q = sum (x_k/a_k)^2).

    Exact on the surface and to first order off it, which is all the partial-volume sampling
    needs (it only uses sd within half a grid step of the surface).
    """
    c = np.asarray(centre_nm, float)
    a = np.asarray(semi_axes_nm, float)

    def sd(p):
        d = (p - c) / a
        s = np.sqrt(np.sum(d * d, axis=-1))
        grad = np.sqrt(np.sum((d / a) ** 2, axis=-1)) / np.maximum(s, 1e-12)
        return (s - 1.0) / grad

    return sd


def dimple_sd(membrane_z_nm, centre_nm, radius_nm) -> Callable[[np.ndarray], np.ndarray]:
    """Half-space z < membrane minus a ball: max(z - zm, -(|p - c| - r)), a bound on the true
    distance that is exact away from the dimple's rim (all the sampling uses)."""
    c = np.asarray(centre_nm, float)
    def sd(p):
        return np.maximum(p[..., 0] - membrane_z_nm, radius_nm - np.linalg.norm(p - c, axis=-1))

    return sd


# --------------------------------------------------------------------------------------------
# Analytic mean curvature (of the unblurred shape), physical frame


def torus_h(points_nm, centre_nm, major_nm, minor_nm) -> np.ndarray:
    """(R + 2 r cos t) / (2 r (R + r cos t)), t the tube angle from the outer equator."""
    d = np.asarray(points_nm, float) - np.asarray(centre_nm, float)
    rho = np.hypot(d[:, 1], d[:, 2])
    cos_t = (rho - major_nm) / np.maximum(np.hypot(rho - major_nm, d[:, 0]), 1e-12)
    return (major_nm + 2 * minor_nm * cos_t) / (2 * minor_nm * (major_nm + minor_nm * cos_t))


def ellipsoid_h(points_nm, centre_nm, semi_axes_nm) -> np.ndarray:
    """H = h^3 (a^2 + b^2 + c^2 - |x|^2) / (2 a^2 b^2 c^2), h = 1 / sqrt(sum x_k^2 / a_k^4),
    at the point scaled radially onto the ellipsoid."""
    a = np.asarray(semi_axes_nm, float)
    d = np.asarray(points_nm, float) - np.asarray(centre_nm, float)
    d = d / np.sqrt(np.sum((d / a) ** 2, axis=1))[:, None]
    h = 1.0 / np.sqrt(np.sum(d**2 / a**4, axis=1))
    return h**3 * (np.sum(a**2) - np.sum(d**2, axis=1)) / (2 * np.prod(a**2))


# --------------------------------------------------------------------------------------------
# The references


def radial_reference(kind: str, radius_nm: float, sigma_nm: float = SIGMA_NM) -> float:
    """Exact H of the 0.5 level set of a Gaussian-blurred ball ('sphere') or infinite cylinder
    ('cylinder') of radius ``radius_nm`` (1/nm, convex > 0).

    The blurred indicator at distance rho is P(|rho e + sigma Z| <= r), Z standard normal in
    dimension 3 (ball) or 2 (cylinder cross-section): ncx2.cdf(r^2/s^2, df, rho^2/s^2).
    """
    df = {"sphere": 3, "cylinder": 2}[kind]
    s2 = sigma_nm**2

    def field(rho):
        return stats.ncx2.cdf(radius_nm**2 / s2, df, rho**2 / s2) - 0.5

    rho0 = optimize.brentq(field, max(radius_nm - 6 * sigma_nm, 1e-6), radius_nm + 6 * sigma_nm,
                           xtol=1e-9)
    return 1.0 / rho0 if kind == "sphere" else 1.0 / (2.0 * rho0)


def grid_reference(
    sd: Callable[[np.ndarray], np.ndarray],
    points_nm: np.ndarray,
    *,
    sigma_nm: float = SIGMA_NM,
    step_nm: float = 4.0,
    newton_steps: int = 2,
) -> np.ndarray:
    """Level-set mean curvature of the blurred analytic shape at (near) each point (1/nm).

    Parameters
    ----------
    sd : callable
        Signed distance (nm, negative inside) of the analytic shape, taking (..., 3) z, y, x nm.
    points_nm : (N, 3) array
        Query points (mesh vertices), physical nm.
    sigma_nm, step_nm : float
        Blur (the pipeline's 24 nm) and fine-grid step.

    Returns
    -------
    H : (N,) float64
        -div(grad f / |grad f|) / 2 on the 0.5 level set nearest each point.
    """
    pts = np.asarray(points_nm, float)
    margin = 4.0 * sigma_nm + 4 * step_nm
    lo = pts.min(axis=0) - margin
    n = np.ceil((pts.max(axis=0) + margin - lo) / step_nm).astype(int) + 1
    axes = [lo[k] + step_nm * np.arange(n[k]) for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    occupancy = np.clip(0.5 - sd(grid) / step_nm, 0.0, 1.0).astype(np.float32)
    del grid
    # 'nearest' continues shapes that leave the box (the cylinder along x, the dimple's slab) as
    # they continue in the phantom; closed shapes are surrounded by 4 sigma of zeros anyway.
    f = ndimage.gaussian_filter(occupancy, sigma_nm / step_nm, mode="nearest", truncate=4.0)
    del occupancy

    def at(field, p):
        idx = ((p - lo) / step_nm).T
        return ndimage.map_coordinates(field, idx, order=1, mode="nearest")

    grads = [g / step_nm for g in np.gradient(f)]
    p = pts.copy()
    for _ in range(newton_steps):
        g = np.stack([at(gk, p) for gk in grads], axis=1)
        p = p - ((at(f, p) - 0.5) / np.sum(g * g, axis=1))[:, None] * g
    g = np.stack([at(gk, p) for gk in grads], axis=1)
    hess = np.empty((len(p), 3, 3))
    for i in range(3):
        second = np.gradient(grads[i])
        for j in range(3):
            hess[:, i, j] = at(second[j] / step_nm, p)
        del second
    hess = 0.5 * (hess + hess.transpose(0, 2, 1))
    g2 = np.sum(g * g, axis=1)
    div = (g2 * np.trace(hess, axis1=1, axis2=2) - np.einsum("ni,nij,nj->n", g, hess, g))
    div = div / g2**1.5
    return -0.5 * div


# --------------------------------------------------------------------------------------------
# The meshed surface's own curvature (no estimator in between)


def meshed_surface_reference(
    mask: np.ndarray,
    voxel_nm: float,
    offset_nm,
    points_nm: np.ndarray,
    *,
    sigma_vox: float = SIGMA_NM / 16.0,
    level: float = 0.5,
    newton_steps: int = 3,
) -> np.ndarray:
    """Exact mean curvature of the surface the pipeline meshes, at (near) each point (1/nm).

    The pipeline blurs the binary working-grid mask with a sampled Gaussian and runs marching
    cubes on the samples. Those samples are the samples of the continuous field
    f(x) = sum_i B_i G_sigma(x - x_i), one normalised Gaussian per inside voxel centre x_i
    (the pipeline cuts its kernel at 4 sigma, a change of at most 3e-4 of the peak that moves
    the level set by about 1e-3 voxel; here the kernel runs to 8 sigma, so that the field is a
    true sum of Gaussians and its derivatives are consistent: cut at 4 sigma, the second
    derivative kernels lose 0.1 % of their moment and a plane reads |H| ~ 1e-5 /nm). Marching
    cubes interpolates the samples linearly, so its 0.5 level set is this field's to within a
    fraction of a nm. This function differentiates f exactly at the grid points (the mask
    filtered with sampled derivatives of the Gaussian) and interpolates each derivative between
    them with quintic B-splines; f is band-limited by the blur, and the helper's own error is
    measured in the tests (about 1e-8 /nm on a plane, 0.08 % on a sphere of 28 nm). Each point is
    first moved onto f = level by Newton steps along grad f.

    What it returns is the curvature of the blurred *binary* mask's surface, ripple included: the
    best any estimator that measures the meshed surface could do. Comparing it with
    :func:`grid_reference` (the blurred *analytic* shape) separates what the binary data already
    lack from what an estimator adds.

    Parameters
    ----------
    mask : (Z, Y, X) bool or float array
        The binary working-grid mask the mesh was made from.
    voxel_nm : float
        Isotropic voxel size (nm).
    offset_nm : (3,) floats
        Physical position of the corner of voxel 0 (the mesh's frame: voxel centre i at
        ``offset_nm + (i + 0.5) * voxel_nm``).
    points_nm : (N, 3) array
        Query points (mesh vertices), physical nm.
    """
    truncate = 8.0
    pad = int(np.ceil(truncate * sigma_vox)) + 2  # zeros beyond the kernel's reach
    # A float array is taken as given (weights per voxel centre); the tests use that to feed
    # smooth fields whose blurred level set is known exactly.
    field = np.pad(np.asarray(mask, dtype=np.float64), pad)
    orders = {
        "f": (0, 0, 0), "z": (1, 0, 0), "y": (0, 1, 0), "x": (0, 0, 1),
        "zz": (2, 0, 0), "yy": (0, 2, 0), "xx": (0, 0, 2),
        "zy": (1, 1, 0), "zx": (1, 0, 1), "yx": (0, 1, 1),
    }
    coeffs = {
        name: ndimage.spline_filter(
            ndimage.gaussian_filter(field, sigma_vox, order=o, mode="constant", truncate=truncate),
            order=5, mode="mirror",
        )
        for name, o in orders.items()
    }

    def at(name, p):
        return ndimage.map_coordinates(coeffs[name], p.T, order=5, prefilter=False, mode="mirror")

    p = (np.asarray(points_nm, float) - np.asarray(offset_nm, float)) / voxel_nm - 0.5 + pad
    for _ in range(newton_steps):
        g = np.stack([at(k, p) for k in "zyx"], axis=1)
        p = p - ((at("f", p) - level) / np.sum(g * g, axis=1))[:, None] * g
    g = np.stack([at(k, p) for k in "zyx"], axis=1)
    names = (("zz", "zy", "zx"), ("zy", "yy", "yx"), ("zx", "yx", "xx"))
    hess = np.stack([np.stack([at(names[i][j], p) for j in range(3)], axis=1)
                     for i in range(3)], axis=1)
    g2 = np.sum(g * g, axis=1)
    div = (g2 * np.trace(hess, axis1=1, axis2=2) - np.einsum("ni,nij,nj->n", g, hess, g))
    return -0.5 * div / g2**1.5 / voxel_nm


def ball_mean(vertices_nm, faces, values, radius_nm) -> np.ndarray:
    """Area-weighted mean of a per-vertex quantity over the vertices within ``radius_nm`` whose
    normals face the same way: the pooling of :func:`sitegen.analysis.curvature.
    robust_mean_curvature`, applied to any per-vertex field, computed independently here."""
    from scipy.spatial import cKDTree

    v = np.asarray(vertices_nm, float)
    f = np.asarray(faces)
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    area = np.zeros(len(v))
    normal = np.zeros((len(v), 3))
    for k in range(3):
        np.add.at(area, f[:, k], np.linalg.norm(cross, axis=1) / 6.0)
        np.add.at(normal, f[:, k], cross)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    out = np.empty(len(v))
    for i, nbrs in enumerate(cKDTree(v).query_ball_point(v, radius_nm)):
        nbrs = np.asarray(nbrs)
        nbrs = nbrs[normal[nbrs] @ normal[i] > 0]
        out[i] = np.sum(area[nbrs] * values[nbrs]) / np.sum(area[nbrs])
    return out
