"""What the binary 16 nm data allow: the curvature of the meshed surface itself (issue 3).

Some of the issue's curvature criteria compare an estimator with "the smoothed surface", the
*analytic* shape blurred by 24 nm. The pipeline never sees that surface: it meshes the blurred
*binary* mask, whose 0.5 level set carries the rasterisation's terrace ripple. Where that surface
itself misses a criterion, no estimator that measures it can meet the criterion except by
accident; the published 1-ring estimator is such an estimator, fixed by SPEC.

``smoothed_surface.meshed_surface_reference`` computes the meshed surface's exact curvature (the
level-set curvature of the blurred mask, differentiated analytically). The tests below check it
against an analytic answer, then record where the data set the floor. Figures print with
``pytest -s``.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy import stats

import smoothed_surface as ss
from sitegen.analysis import curvature
from test_curvature import case, phantom, rel_error

VOXEL_NM = 16.0


@functools.lru_cache(maxsize=None)
def surface_h(shape: str, size: float, seed: int) -> np.ndarray:
    """The meshed surface's own H at the compared vertices of ``case(shape, size, seed)``."""
    c = case(shape, size, seed)
    ph = phantom(shape, size, seed)
    h = ss.meshed_surface_reference(ph.cells == 1, VOXEL_NM, ph.offset_nm, c.vertices)
    return h[c.keep]


def test_meshed_surface_reference_is_exact_on_a_blurred_point():
    """One inside voxel blurs to a Gaussian bump of peak p = (2 pi sigma^2)^-3/2 (voxel units);
    its level set at p/2 is the sphere of radius sigma sqrt(2 ln 2) = 1.77 voxels, so H = 1 / that
    radius wherever the query points start. This is the narrowest field the helper can meet (the
    blur of a single voxel), where its spline interpolation errs most: measured within 0.08 %;
    0.2 % bounds it."""
    sigma = 1.5
    mask = np.zeros((9, 9, 9), bool)
    mask[4, 4, 4] = True
    peak = (2 * np.pi * sigma**2) ** -1.5
    radius_vox = sigma * np.sqrt(2 * np.log(2))
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(200, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    offset = np.array([100.0, -50.0, 20.0])
    centre_nm = offset + 4.5 * VOXEL_NM
    # Start the points off the level set (0.8 to 1.2 radii out) to exercise the Newton steps.
    start = centre_nm + directions * radius_vox * VOXEL_NM * rng.uniform(0.8, 1.2, (200, 1))
    h = ss.meshed_surface_reference(mask, VOXEL_NM, offset, start, sigma_vox=sigma,
                                    level=peak / 2)
    exact = 1.0 / (radius_vox * VOXEL_NM)
    print(f"\nblurred point: H {np.median(h):.6f} (range {h.min():.6f}..{h.max():.6f}), "
          f"exact {exact:.6f}")
    np.testing.assert_allclose(h, exact, rtol=2e-3)


def test_meshed_surface_reference_reads_zero_on_a_tilted_plane():
    """Voxel weights that follow a smooth step across an oblique plane, Phi(-(n.x - c) / s), blur
    to Phi(-(n.x - c) / sqrt(s^2 + sigma^2)) up to lattice aliasing of order
    exp(-2 pi^2 (s^2 + sigma^2)) ~ 1e-20, so the 0.5 level set is exactly the plane and H = 0.
    Measured |H| <= 2.4e-8 /nm; 1e-6 /nm is 0.1 % of an 800 nm sphere's curvature, the smallest
    the tests compare against."""
    n = np.array([0.8, 0.5, 0.33])
    n /= np.linalg.norm(n)
    centre = np.full(3, 20.0)
    grid = np.stack(np.meshgrid(*[np.arange(40) + 0.5] * 3, indexing="ij"), axis=-1)
    rng = np.random.default_rng(1)
    u = np.cross(n, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    a, b = rng.uniform(-8, 8, (2, 300))
    points_nm = (centre + a[:, None] * u + b[:, None] * w + 0.3 * n) * VOXEL_NM
    for s in (0.3, 1.0):
        weights = stats.norm.cdf(-(grid @ n - n @ centre) / s)
        h = ss.meshed_surface_reference(weights, VOXEL_NM, (0.0, 0.0, 0.0), points_nm)
        print(f"\ntilted plane, step width {s} voxel: max |H| {np.abs(h).max():.2e} /nm")
        assert np.abs(h).max() < 1e-6


def test_meshed_surface_reference_agrees_with_the_mesh_on_average():
    """On a 200 nm sphere the meshed surface's exact H and the 1-ring estimate must have the same
    area-weighted mean: sum_i (L V)_i . n_i / (2 sum_i A_i) is the discrete integral of the
    mesh's mean curvature, whose triangulation noise cancels over the surface, so the two differ
    only by the mesh's O(h^2 / R^2) discretisation (measured 0.04 %; 0.5 % bounds it). The exact
    H's median also sits within 3 % of the smoothed analytic sphere's (measured +0.8 and +2.5 %
    at two placements; 3 % is the issue's placement spread of about +-2.5 % plus margin).
    Catches a wrong frame, scale or sign in the reference."""
    for seed in (0, 1):
        c = case("sphere", 200.0, seed)
        h = surface_h("sphere", 200.0, seed)
        lv, area, normal = curvature._cotan_terms(c.vertices, c.faces)
        integrated = np.sum(np.einsum("ij,ij->i", lv, normal)) / (2 * np.sum(area))
        surface_mean = np.sum(area[c.keep] * h) / np.sum(area[c.keep])
        print(f"\nsphere 200 seed {seed}: surface median {np.median(h):.6f}, area-weighted mean "
              f"{surface_mean:.6f}; 1-ring integral {integrated:.6f}; smoothed {c.h_ref[0]:.6f}")
        assert abs(surface_mean / integrated - 1) < 0.005
        assert abs(np.median(h) / c.h_ref[0] - 1) < 0.03


@pytest.mark.parametrize("radius,seed", [(600.0, 0), (600.0, 1), (800.0, 0), (800.0, 1),
                                         (800.0, 2)])
def test_large_spheres_mesh_to_a_surface_that_is_concave_in_places(radius, seed):
    """The sign criterion (> 99 % of vertices convex) cannot hold at R >= 600 nm for an estimator
    of the meshed surface: the surface itself is concave at more than 1 % of the vertices
    (measured 2.9-3.1 % at 600 nm, 5.4-6.4 % at 800 nm), where the blurred terraces of the binary
    sphere bend the wrong way. The published 1-ring estimate is concave at more (4.1-4.3 % and
    8.0-8.9 %), its triangulation noise on top."""
    c = case("sphere", radius, seed)
    h = surface_h("sphere", radius, seed)
    one_ring = curvature.cotan_mean_curvature(c.vertices, c.faces)[c.keep]
    concave, concave_1ring = np.mean(h <= 0), np.mean(one_ring <= 0)
    print(f"\nsphere {radius:g} seed {seed}: meshed surface concave at {100 * concave:.2f} % of "
          f"vertices, 1-ring estimate at {100 * concave_1ring:.2f} %")
    assert concave > 0.01
    assert concave_1ring > concave
    # Judged against the surface it measures, the 1-ring keeps the sign within 3 points of it
    # (measured 1.2 points at 600 nm, 2.5-2.6 at 800 nm): the criterion proposed on the issue.
    assert concave_1ring - concave < 0.03


@pytest.mark.parametrize("seed", [0, 1])
def test_meshed_ellipsoid_has_a_median_curvature_beyond_three_percent(seed):
    """The ellipsoid criterion (median H within 3 % of the smoothed surface's) cannot hold for an
    estimator of the meshed surface: that surface's own median is more than 3 % above it
    (measured +7.4 and +10.6 % at two placements). The flat sides of a 150 nm semi-axis
    rasterise into wide terraces whose blurred steps are the strongest curvature there, and the
    skewed H distribution carries that into the median. The published estimator follows the
    surface (+7.1 and +11.6 %)."""
    c = case("ellipsoid", 0.0, seed)
    h = surface_h("ellipsoid", 0.0, seed)
    one_ring = curvature.cotan_mean_curvature(c.vertices, c.faces)[c.keep]
    ref = np.median(c.h_ref)
    shift, shift_1ring = np.median(h) / ref - 1, np.median(one_ring) / ref - 1
    print(f"\nellipsoid seed {seed}: meshed surface median {100 * shift:+.1f} %, 1-ring "
          f"{100 * shift_1ring:+.1f} % against the smoothed surface")
    assert shift > 0.03
    # Judged against the surface it measures, the 1-ring's median is within 3 % of that surface's
    # (measured 0.3 and 1.0 points): the criterion proposed on the issue.
    assert abs(shift_1ring - shift) < 0.03


@pytest.mark.parametrize("seed", [0, 1])
def test_meshed_torus_and_800_nm_sphere_medians_are_within_reach(seed):
    """The contrast to the ellipsoid: on the torus and the 800 nm sphere the meshed surface's own
    median is within the issue's 3 and 4 % (measured -2.4/-1.8 % and +1.6/+1.1 %), so the published
    estimator's misses there (-9 % and -5.5 %) are the 1-ring's noise, which SPEC fixes, not the
    data's."""
    for shape, size, bound in (("torus", 0.0, 0.03), ("sphere", 800.0, 0.04)):
        c = case(shape, size, seed)
        shift = np.median(surface_h(shape, size, seed)) / np.median(c.h_ref) - 1
        print(f"\n{shape} {size:g} seed {seed}: meshed surface median {100 * shift:+.1f} %")
        assert abs(shift) < bound


@pytest.mark.parametrize("shape,size", [("sphere", 800.0), ("ellipsoid", 0.0)])
def test_robust_estimator_errs_as_much_as_pooling_the_surface_itself(shape, size):
    """The robust channel's two per-vertex misses (module test_curvature) are the data's, not the
    estimator's: pooling the meshed surface's *exact* H over the same 66 nm ball errs as much
    against the smoothed surface (measured 6.9 vs 6.7 % at 800 nm, 6.9 vs 7.1 % on the
    ellipsoid), and the two agree per vertex to a median of 1.2 and 0.7 % of H. 1.5 points of
    per-vertex median error and a 2.5 % per-vertex agreement bound the difference of two
    estimates of one pooled quantity (triangulation noise of the 1-ring terms that the pool
    averages); a larger gap would mean the estimator, not the data, limits the figure."""
    c = case(shape, size, 0)
    radius = 4 * curvature.median_edge_length(c.vertices, c.faces)
    full = np.full(len(c.vertices), np.nan)
    full[c.keep] = surface_h(shape, size, 0)
    pooled_surface = ss.ball_mean(c.vertices, c.faces, full, radius)[c.keep]
    robust = curvature.robust_mean_curvature(c.vertices, c.faces, radius_nm=radius)[c.keep]
    e_surface = np.median(rel_error(pooled_surface, c.h_ref))
    e_robust = np.median(rel_error(robust, c.h_ref))
    agreement = np.median(np.abs(robust / pooled_surface - 1))
    print(f"\n{shape} {size:g}: per-vertex median error, pooled meshed surface "
          f"{100 * e_surface:.1f} %, robust estimator {100 * e_robust:.1f} %; they agree to "
          f"{100 * agreement:.1f} % (median)")
    assert e_surface > 0.06  # the data alone already miss the 6 % target
    assert abs(e_robust - e_surface) < 0.015
    assert agreement < 0.025
