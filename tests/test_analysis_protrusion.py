"""Protrusion / indentation d (SPEC section 1, step 6; issue 3)."""

from __future__ import annotations

import numpy as np
import pytest

from sitegen import phantoms
from sitegen.analysis import Params, analyze_crop
from sitegen.analysis.protrusion import smooth_random_walk


def _run(name, params=None, **kw):
    ph = phantoms.make(name, **kw)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm, params=params)
    return ph, res


def _independent_mean_edge(vertices, faces):
    edges = {tuple(sorted(e)) for f in faces.tolist() for e in ((f[0], f[1]), (f[1], f[2]),
                                                                 (f[2], f[0]))}
    e = np.array(sorted(edges))
    return np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1).mean()


def test_published_iteration_count_is_the_default():
    assert Params().protrusion_iterations == "published"
    ph, res = _run("slabs", lone=True, thickness_nm=320.0, width_nm=480.0, voxel_nm=16.0)
    h = _independent_mean_edge(res.vertices_nm, res.faces)
    n = round(60.0**2 / (2 * h**2 * 0.5))
    assert res.stats["protrusion_iterations"] == n
    assert res.stats["mean_edge_nm"] == pytest.approx(h, rel=1e-9)
    # SPEC: "about 12 at h = 17 nm"; 16 nm marching-cubes meshes have h of 17-18 nm.
    assert 10 <= n <= 13


def test_flat_slab_has_no_protrusion():
    # A flat membrane is its own smoothed version: d vanishes except where the slab's box edges
    # (at the volume faces) round off, and those are dropped by the 60 nm rule. Bound from the
    # issue: median |d| < 1 nm.
    ph, res = _run("slabs", gap_nm=64.0, thickness_nm=320.0, width_nm=640.0, voxel_nm=8.0)
    assert res.stats["n_deviation_kept"] > 500
    assert res.stats["abs_deviation_p50_nm"] < 1.0


@pytest.mark.parametrize("rule", ["published", "calibrated"])
def test_flat_slab_into_the_faces_reads_flat_with_either_count(rule):
    """A flat membrane running into the crop's faces: the walk carries the surface's bend into
    the marching-cubes cap some way in, the farther the more iterations. The trim follows the
    walk's reach (sigma_d sqrt(N / N_published)): with the published count it is SPEC's 60 nm
    and the channel's faces are the curvature channel's; the calibrated count (about 5x the
    iterations) trims some 140 nm. Before, a shared 60 nm trim left the calibrated |d| p90 at
    3.3 nm on this flat membrane (measured), above the smallest p90 of any crop of the study
    (1.44 nm) and so indistinguishable from real membrane; bound: a third of that."""
    ph, res = _run("slabs", lone=True, gap_nm=320.0, thickness_nm=480.0, width_nm=1600.0,
                   voxel_nm=8.0, params=Params(protrusion_iterations=rule))
    s = res.stats
    print(f"\n{rule}: N = {s['protrusion_iterations']}, trim {s['protrusion_trim_nm']:.0f} nm, "
          f"|d| p90 {s['abs_deviation_p90_nm']:.3f} nm on {s['n_deviation_kept']} vertices")
    assert s["abs_deviation_p90_nm"] < 1.44 / 3
    if rule == "published":
        assert s["protrusion_trim_nm"] == 60.0
        np.testing.assert_array_equal(res.deviation_kept, res.curvature_kept)
    else:
        ratio = s["protrusion_iterations"] / round(60.0**2 / (2 * s["mean_edge_nm"] ** 2 * 0.5))
        assert s["protrusion_trim_nm"] == pytest.approx(60.0 * np.sqrt(ratio), rel=1e-12)
        assert 0 < s["n_deviation_kept"] < s["n_curvature_kept"]


def test_microvillus_tip_protrudes_more_than_its_shaft():
    # One villus (r 50 nm, 300 nm tall) on a slab. With the published count (sigma_eff ~ 27 nm)
    # the issue measured ~12 nm at the tip and ~5 nm on the shaft: the tip sticks out of its
    # neighbourhood along the axis as well, the shaft only around it.
    ph, res = _run("microvilli", radius_nm=50.0, length_nm=300.0, spacing_nm=480.0,
                   width_nm=480.0, base_nm=240.0, lumen_nm=480.0, opposite_cell=False,
                   voxel_nm=8.0)
    t = ph.truth
    v = res.vertices_nm - np.asarray(ph.offset_nm)
    ay, ax = t["axes_yx_nm"][0]
    rad = np.hypot(v[:, 1] - ay, v[:, 2] - ax)
    tip = (v[:, 0] > t["tip_z_nm"] - 25.0) & (rad < 40.0)
    mid = (t["membrane_z_nm"] + t["shaft_top_z_nm"]) / 2
    shaft = (np.abs(v[:, 0] - mid) < 40.0) & (rad < 80.0)
    assert tip.sum() >= 5 and shaft.sum() >= 50
    d_tip, d_shaft = np.median(res.protrusion[tip]), np.median(res.protrusion[shaft])
    print(f"microvillus: d tip {d_tip:.2f} nm, shaft {d_shaft:.2f} nm")
    assert d_tip > 0 and d_shaft > 0
    assert d_tip > 1.5 * d_shaft


def test_dimple_is_an_indentation():
    # A 150 nm spherical dimple: the membrane lies below its smoothed self there (d < 0).
    ph, res = _run("dimple", radius_nm=150.0, depth_nm=150.0, thickness_nm=320.0, width_nm=800.0,
                   above_nm=160.0, voxel_nm=8.0)
    v = res.vertices_nm - np.asarray(ph.offset_nm)
    c = np.asarray(ph.truth["centre_nm"])
    on = (np.abs(np.linalg.norm(v - c, axis=1) - 150.0) < 20.0)
    on &= v[:, 0] < ph.truth["membrane_z_nm"] - 40.0
    assert on.sum() > 100
    # Beyond what a flat membrane may read (the flat-slab bound, median |d| < 1 nm),
    # so the sign is the dimple's, not noise (measured -3.9 nm).
    assert np.median(res.protrusion[on]) < -1.0


def test_the_random_walk_step_divides_by_each_vertex_s_own_degree():
    """A square pyramid whose base is cut by the diagonal 1-3: vertices 0 (apex), 1 and 3 have
    four neighbours, 2 and 4 three. Two steps of v <- (1 - lambda) v + lambda mean(neighbours),
    with the neighbour lists written out by hand, so a step that divided by another degree
    than the vertex's own (the mesh's largest, say) would differ."""
    v = np.array([[0.0, 0, 2], [1, 1, 0], [-1, 1, 0], [-1, -1, 0], [1, -1, 0]])
    f = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1], [1, 3, 2], [1, 4, 3]])
    neighbours = {0: [1, 2, 3, 4], 1: [0, 2, 3, 4], 2: [0, 1, 3], 3: [0, 1, 2, 4], 4: [0, 1, 3]}
    expect = v.copy()
    for _ in range(2):
        expect = np.array([0.5 * expect[i] + 0.5 * expect[n].mean(axis=0)
                           for i, n in sorted(neighbours.items())])
    np.testing.assert_allclose(smooth_random_walk(v, f, 2, 0.5), expect)


def test_smoothing_is_the_random_walk_step():
    # v <- v - lambda D^-1 L v on a tetrahedron (every degree 3), checked by hand.
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    f = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])  # tetrahedron: all degrees 3
    out = smooth_random_walk(v, f, 1, 0.5)
    expect = 0.5 * v + 0.5 * (v.sum(axis=0) - v) / 3
    np.testing.assert_allclose(out, expect)
