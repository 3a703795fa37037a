"""The per-crop analysis at its edges: ids past the histogram table, grids coarse on one axis,
anisotropic voxels, ties at the boundary rules, hand-built meshes for the walk and the step
variance, per-crop statistics known by hand, and parameters that must reach the pipeline.

Each case is one a mutation review of sitegen/analysis found unguarded. Every expected number is
an analytic answer or an independent computation (brute force, scipy, a hand-built grid), with
its tolerance argued beside it.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage, optimize, stats

from sitegen import phantoms
from sitegen.analysis import Params, analyze_crop
from sitegen.analysis import curvature
from sitegen.analysis.gap import contact_gap, sample_voxels, wall_distance_nm
from sitegen.analysis.grid import cell_mask_on_grid, to_working_grid
from sitegen.analysis.patch import (dilate_on_mesh, ecs_facing_vertices, faces_with_fraction,
                                    patch_faces)
from sitegen.analysis.protrusion import (edge_adjacency, mean_edge_length, protrusion,
                                         smooth_random_walk, step_variance_nm2)
from sitegen.analysis.select import cell_ids_present, ecs_interface_counts
from sitegen.analysis.summary import crop_stats, gap_colour_range
from sitegen.analysis.surface import mesh_mask
from test_analysis_select_patch import _brute_force_interface


def _vertices_of(face_mask, faces, n):
    out = np.zeros(n, bool)
    out[np.asarray(faces)[np.asarray(face_mask, bool)].ravel()] = True
    return out


# --------------------------------------------------------------------------------------------
# select.py: ids of 2^24 and more take another code path


def test_interface_counts_with_ids_beyond_the_histogram_table():
    # The same random crop as the suite's brute-force test, with ids moved above 2^24 so that
    # the sort-based path runs. Counts are integers: exact equality.
    rng = np.random.default_rng(5)
    small = rng.integers(0, 6, size=(9, 11, 7)).astype(np.uint32)
    ecs = (small == 0) & (rng.random(small.shape) < 0.8)
    cells = np.where(small > 0, small + np.uint32((1 << 24) + 1000), 0).astype(np.uint32)
    counts = ecs_interface_counts(cells, ecs)
    assert min(counts) > (1 << 24)
    assert {k: v for k, v in counts.items() if v} == _brute_force_interface(cells, ecs)


@pytest.mark.parametrize("offset", [0, (1 << 24) + 1000])
def test_cell_ids_are_every_distinct_nonzero_id_whatever_the_runs(offset):
    # cell_ids_present reads only the first voxel of each run of equal ids: crops of long runs,
    # of single voxels and of one id, below and above 2^24 (the sort-based path), against unique.
    rng = np.random.default_rng(11)
    for shape, n_ids, run in (((9, 11, 7), 6, 1), ((4, 5, 64), 40, 9), ((3, 3, 3), 1, 1),
                              ((2, 2, 2), 2, 8)):
        small = np.repeat(rng.integers(0, n_ids + 1, size=-(-np.prod(shape) // run)), run)
        small = small[:np.prod(shape)].reshape(shape)
        cells = np.where(small > 0, small + offset, 0).astype(np.uint64)
        expected = np.unique(cells)
        np.testing.assert_array_equal(cell_ids_present(cells), expected[expected != 0])
    assert len(cell_ids_present(np.zeros((3, 3, 3), np.uint32))) == 0


# --------------------------------------------------------------------------------------------
# grid.py


def test_a_half_filled_block_is_inside_for_the_ecs_too():
    # SPEC step 2 / grid docstring: block mean >= 0.5, inclusive. A 2x2x2 block of 8 nm voxels
    # with its lower half ECS has mean exactly 4/8 (an exclusive threshold would lose it).
    ecs = np.zeros((4, 4, 4), bool)
    ecs[0] = True            # block (0, *, *) half ECS, block (1, *, *) none
    grid = to_working_grid(np.zeros((4, 4, 4), np.uint32), ecs, (8.0, 8.0, 8.0))
    assert grid.ecs[0].all() and not grid.ecs[1].any()


def test_a_cells_box_on_a_grid_coarse_on_one_axis_only():
    # Native (32, 8, 8) nm: z is kept as it is (identity table), y and x are 2x block means.
    # The box returned by cell_mask_on_grid, put back at its origin, must be the whole crop's
    # working mask, computed here by a reshape mean (independent), and hold all of it
    # (the box's origin on the axis kept as it is must not be dropped).
    cells = np.zeros((12, 20, 20), np.uint32)
    cells[5:9, 6:15, 3:12] = 4
    cells[0:2, :, :] = 7
    grid = to_working_grid(cells, cells == 0, (32.0, 8.0, 8.0))
    mask, origin = cell_mask_on_grid(cells, 4, grid)
    full = (cells == 4).reshape(12, 10, 2, 10, 2).mean(axis=(2, 4)) >= 0.5
    placed = np.zeros_like(full)
    box = tuple(slice(o, o + s) for o, s in zip(origin, mask.shape))
    placed[box] = mask
    assert origin[0] == 5
    np.testing.assert_array_equal(placed, full)


def test_volume_faces_are_the_crops_own_faces_with_a_fractional_factor():
    # 6 nm native: 107 voxels = 642 nm across y and x, a 41-voxel working grid = 656 nm. The
    # boundary rules measure from the crop's faces (grid docstring), so the patch is the
    # untrimmed patch minus faces within 32 nm of the *crop's* faces, and no kept gap exceeds
    # the wall distance to them (not the grid's faces, 14 nm farther on the far sides).
    ph = phantoms.make("slabs", gap_nm=64.0, thickness_nm=320.0, width_nm=640.0, voxel_nm=6.0)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    extent = np.asarray(ph.shape) * 6.0
    grid = to_working_grid(ph.cells, ph.ecs, ph.voxel_size_nm)
    d_wall = wall_distance_nm(res.vertices_nm, ph.offset_nm, extent)
    face_wall = d_wall[res.faces].min(axis=1)
    facing = dilate_on_mesh(ecs_facing_vertices(res.vertices_nm, grid.ecs, 16.0, ph.offset_nm),
                            res.faces, 2)
    untrimmed = faces_with_fraction(facing, res.faces, 0.5)
    np.testing.assert_array_equal(res.patch, untrimmed & (face_wall > 32.0))
    np.testing.assert_array_equal(res.curvature_kept, res.patch & (face_wall > 60.0))
    kept = np.isfinite(res.gap)
    assert kept.sum() > 100 and np.all(res.gap[kept] <= d_wall[kept])


# --------------------------------------------------------------------------------------------
# surface.py


def test_mesh_of_an_anisotropic_grid_keeps_each_axis_scale_and_the_voxel_centres():
    # A 320 nm ball at (32, 16, 16) nm voxels, no sub-voxel jitter. The surface must be a ball
    # in nm: its half-extent along each axis equals the radius of the blurred ball's level set
    # up to rasterisation (half a voxel of that axis at most, 16 nm along z, 8 nm along y, x),
    # and its centre is the ball's (same bound). Spacing in x, y, z order would halve the z
    # half-extent (~160 nm off); an offset in x, y, z order moves the centre by 56 nm in z and
    # x.
    ph = phantoms.make("sphere", radius_nm=320.0, voxel_nm=(32.0, 16.0, 16.0), margin_nm=160.0,
                       jitter=False)
    v, _ = mesh_mask(ph.cells == 1, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    centre = np.asarray(ph.truth["centre_nm"]) + np.asarray(ph.offset_nm)
    half = (v.max(axis=0) - v.min(axis=0)) / 2
    mid = (v.max(axis=0) + v.min(axis=0)) / 2
    # The blur (1.5 voxels per axis: 48 nm along z, 24 nm along y and x) shrinks the ball by
    # about sigma^2 / R: 7 nm along z, 2 nm along y and x; 20 nm covers that plus rasterisation.
    np.testing.assert_allclose(half, 320.0, atol=20.0)
    assert np.all(np.abs(mid - centre) <= np.asarray(ph.voxel_size_nm) / 2), (mid, centre)


def _level_radius(level, radius_nm, sigma_nm):
    """Radius of the `level` set of a Gaussian-blurred ball (exact: non-central chi-square)."""
    s2 = sigma_nm**2
    return optimize.brentq(lambda r: stats.ncx2.cdf(radius_nm**2 / s2, 3, r**2 / s2) - level,
                           radius_nm - 6 * sigma_nm, radius_nm + 6 * sigma_nm, xtol=1e-9)


def test_the_iso_level_is_the_one_asked_for():
    # Lower iso-levels lie farther out. Between levels 0.25 and 0.5 the exact blurred ball's
    # radius grows by ~16 nm (sigma 24 nm); the binary mask's rasterisation moves both levels
    # alike, so the difference of the median vertex radii matches within 3 nm (measured residual
    # well under 1 nm). A level mirrored (1 - level) surfaces 0.75 instead: -16 nm.
    ph = phantoms.make("sphere", radius_nm=320.0, voxel_nm=16.0, seed=1)
    centre = np.asarray(ph.truth["centre_nm"]) + np.asarray(ph.offset_nm)
    radii = {}
    for level in (0.25, 0.5):
        v, _ = mesh_mask(ph.cells == 1, ph.voxel_size_nm, offset_nm=ph.offset_nm, level=level)
        radii[level] = np.median(np.linalg.norm(v - centre, axis=1))
    expected = _level_radius(0.25, 320.0, 24.0) - _level_radius(0.5, 320.0, 24.0)
    assert expected > 10.0
    assert radii[0.25] - radii[0.5] == pytest.approx(expected, abs=3.0)


# --------------------------------------------------------------------------------------------
# curvature.py


def test_robust_default_support_is_four_median_edges():
    # SPEC: rho = rings x the mesh's median edge length. The median is computed here over the
    # unique edges (each edge of a closed mesh appears twice among the faces' edges, which does
    # not move a median); equal arrays expected, the same code path with radius_nm given
    # (not the mean edge, nor one ring more).
    ph = phantoms.make("sphere", radius_nm=200.0, voxel_nm=16.0, seed=2)
    v, f = mesh_mask(ph.cells == 1, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    e = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1),
                  axis=0)
    rho = 4 * np.median(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1))
    np.testing.assert_allclose(curvature.robust_mean_curvature(v, f),
                               curvature.robust_mean_curvature(v, f, radius_nm=rho),
                               rtol=1e-12, atol=0)


def test_a_zero_area_face_contributes_nothing():
    # curvature docstring: a zero-area face has no angles and contributes nothing. A face
    # joining two vertices of a sphere mesh to a copy of the first leaves every existing
    # vertex's H as it was (both estimators), and the copy (no area) gets NaN, which must not
    # spread.
    ph = phantoms.make("sphere", radius_nm=200.0, voxel_nm=16.0, seed=0)
    v, f = mesh_mask(ph.cells == 1, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    a, b = f[0, 0], f[0, 1]
    v2 = np.vstack([v, v[a]])
    f2 = np.vstack([f, [[a, len(v), b]]])
    # The robust one at a fixed radius: the extra edges would move the median edge, hence rho.
    for fn in (curvature.cotan_mean_curvature,
               lambda v, f: curvature.robust_mean_curvature(v, f, radius_nm=64.0)):
        h, h2 = fn(v, f), fn(v2, f2)
        np.testing.assert_allclose(h2[:len(v)], h, rtol=1e-9, atol=1e-15)
    assert np.isnan(curvature.cotan_mean_curvature(v2, f2)[-1])


# --------------------------------------------------------------------------------------------
# protrusion.py


def test_step_variance_on_a_regular_tetrahedron():
    # Edge h, radial unit normals. For vertex i and neighbour j, d . n_i = (cos(theta) - 1) R
    # with cos(theta) = -1/3 and R = h sqrt(6) / 4, so (d . n_i)^2 = 2 h^2 / 3 and |t_ij|^2 =
    # h^2 / 3; per tangent direction s^2 = h^2 / 6 (float exact to 1e-12). Without the / 2 it
    # would be h^2 / 3; without the tangential projection, h^2 / 2.
    h = 10.0
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) * h / np.sqrt(8)
    f = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    n = v / np.linalg.norm(v, axis=1)[:, None]
    assert mean_edge_length(v, f) == pytest.approx(h, rel=1e-12)
    assert step_variance_nm2(v, f, n) == pytest.approx(h**2 / 6, rel=1e-12)


def test_walk_on_an_open_mesh_and_an_isolated_vertex():
    # The triangle strip of the suite (faces (i, i+1, i+2)) on the x axis, unit spacing, plus a
    # ninth vertex no face uses. By hand: edges join i to i+1 and i+2, so the unique edges are
    # 7 of length 1 and 6 of length 2 (mean 19 / 13), every adjacency entry is 1, and one step
    # moves vertex 0 to (1 - lam) 0 + lam (1 + 2) / 2 = 0.75 at lam = 0.5; the isolated vertex
    # stays (docstring); a mean over half-edges, or entries of 2 on shared edges, would not.
    faces = np.array([[i, i + 1, i + 2] for i in range(6)])
    v = np.zeros((9, 3))
    v[:8, 2] = np.arange(8.0)
    v[8] = (5.0, 5.0, 5.0)
    assert mean_edge_length(v[:8], faces) == pytest.approx(19 / 13, rel=1e-12)
    adj = edge_adjacency(faces, 9)
    assert set(np.unique(adj.data)) == {1.0}
    out = smooth_random_walk(v, faces, 1, 0.5)
    assert out[0, 2] == pytest.approx(0.75, abs=1e-12)
    np.testing.assert_array_equal(out[8], v[8])


def test_zero_iterations_is_no_smoothing():
    # protrusion(): "an int is used as it is"; only a negative count is refused. N = 0 leaves
    # the mesh as it is, so d = 0 exactly.
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
    f = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    d, n_iter, _ = protrusion(v, f, v / np.sqrt(3), iterations=0)
    assert n_iter == 0 and np.all(d == 0)


# --------------------------------------------------------------------------------------------
# gap.py


@pytest.mark.parametrize("margin_vox", [2, 20])
def test_a_gap_equal_to_the_wall_distance_is_kept(margin_vox):
    # Hand-built 16 nm grid, 20^3 voxels, corner at the origin. A vertex at (160, 168, 48) nm,
    # normal +z: its sampling voxel is (10, 10, 3) (centre (168, 168, 56)); d_wall = 48 (x
    # face). The only other-cell voxel is (7, 10, 3): 3 voxels down, g = 48 nm exactly. SPEC
    # drops g > d_wall only, so g = 48 is kept. With a 2-voxel margin the other cell lies just
    # beyond the box's cut side, where the exactness bound equals d_wall: the gap must still be
    # found (not dropped as "certainly above d_wall"); with a margin covering the crop it is
    # found in one pass (a strict g < d_wall would drop it). Distances are whole multiples of 16
    # nm, exact in float32 and float64.
    cells = np.zeros((20, 20, 20), np.uint32)
    cells[7, 10, 3] = 2
    cells[15:, 15:, 15:] = 1
    vertex = np.array([[160.0, 168.0, 48.0]])
    normal = np.array([[1.0, 0.0, 0.0]])
    assert sample_voxels(vertex, normal, (16.0,) * 3, (0.0,) * 3, cells.shape).tolist() == \
        [[10, 10, 3]]
    gap, g_edt, _ = contact_gap(vertex, normal, cells, 1, (16.0,) * 3, offset_nm=(0.0,) * 3,
                                extent_nm=(320.0,) * 3, margin_vox=margin_vox)
    assert g_edt[0] == 48.0 and gap[0] == 48.0


def test_a_crop_flagged_coarse_never_shows_the_working_voxel():
    """A native edge of 16.000001 nm is coarser than the 16 nm grid (flagged, analysed on its
    own edge), and its row says so in digits: it read '16,16,16' beside the flag."""
    ph = phantoms.make("sphere", radius_nm=160.0, voxel_nm=16.0)
    vox = (16.000001, 16.0, 16.0)
    res = analyze_crop(ph.cells, ph.ecs, vox, offset_nm=ph.offset_nm)
    assert res.stats["coarse_flag"] is True
    assert res.stats["working_voxel_nm"] == res.stats["native_voxel_nm"] == "16.000001,16,16"
    plain = analyze_crop(ph.cells, ph.ecs, 16.0, offset_nm=ph.offset_nm)
    assert plain.stats["coarse_flag"] is False and plain.stats["working_voxel_nm"] == "16,16,16"


def test_gap_on_an_anisotropic_grid_is_the_whole_crops_scipy_edt():
    # A crop coarser than 16 nm along z only is analysed on a (32, 16, 16) nm grid (flagged).
    # The gap is the exact anisotropic EDT at the sampling voxel, computed here by scipy on the
    # whole crop; float32 against float64 (rtol 1e-5, atol 1e-3 nm, as the suite's test argues).
    # The anisotropy in x, y, z order would scale z distances by 1/2 and x ones by 2; the stats'
    # voxel_nm is the largest edge, 32, not the smallest.
    ph = phantoms.make("sphere_above_slab", voxel_nm=(32.0, 16.0, 16.0))
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    assert res.stats["coarse_flag"] is True and res.stats["voxel_nm"] == 32.0
    normals = curvature.vertex_normals(res.vertices_nm, res.faces)
    not_other = (ph.cells == 0) | (ph.cells == res.cell_id)
    ref_field = ndimage.distance_transform_edt(not_other, sampling=ph.voxel_size_nm)
    vox = np.asarray(ph.voxel_size_nm)
    idx = np.floor((res.vertices_nm + vox / 2 * normals - np.asarray(ph.offset_nm)) / vox)
    idx = np.clip(idx.astype(int), 0, np.asarray(ph.shape) - 1)
    ref = ref_field[idx[:, 0], idx[:, 1], idx[:, 2]]
    d_wall = wall_distance_nm(res.vertices_nm, ph.offset_nm, np.asarray(ph.shape) * vox)
    ref_gap = np.where(ref <= d_wall, ref, np.nan)
    np.testing.assert_allclose(res.gap, ref_gap, rtol=1e-5, atol=1e-3)
    assert np.isfinite(res.gap).sum() > 50


# --------------------------------------------------------------------------------------------
# patch.py


def test_ecs_facing_reads_the_first_and_last_voxels_of_the_array():
    # Voxels at index 0 and at the last index are inside the array and count (index 0
    # too); reads beyond the last index must not wrap into the next row.
    ecs = np.zeros((5, 5, 5), bool)
    ecs[0, 0, 0] = True
    ecs[0, 1, 0] = True          # flat index 5: what (0, 0, 5) would alias to
    points = np.array([[8.0, 8.0, 8.0],       # centre of voxel (0, 0, 0)
                       [8.0, 8.0, 72.0]])     # centre of voxel (0, 0, 4): no ECS within 1 voxel
    facing = ecs_facing_vertices(points, ecs, (16.0,) * 3, (0.0,) * 3)
    assert facing.tolist() == [True, False]


def _two_triangles(first_x, second_x):
    v = np.array([[80.0, 80.0, first_x], [96.0, 80.0, first_x], [80.0, 96.0, first_x],
                  [80.0, 80.0, second_x], [96.0, 80.0, second_x], [80.0, 96.0, second_x]])
    return v, np.array([[0, 1, 2], [3, 4, 5]])


def test_cap_trim_includes_a_face_exactly_two_voxels_from_a_volume_face():
    # SPEC step 8: faces with a vertex *within* 2 voxels of a volume face are dropped; 32 nm at
    # 16 nm is within (a strict < would keep it). Called with patch_faces' defaults, which are
    # SPEC's (a 3-voxel default would also drop the 48 nm face). All-ECS grid, so only the trim
    # decides; coordinates are exact in float.
    v, f = _two_triangles(32.0, 48.0)
    patch, _, _ = patch_faces(v, f, np.ones((10, 10, 10), bool), (16.0,) * 3,
                              offset_nm=(0.0,) * 3, extent_nm=(160.0,) * 3)
    assert patch.tolist() == [False, True]


def test_cap_trim_counts_voxels_of_the_faces_own_axis():
    # patch docstring: distances to a face are in that face's axis's voxel edges. On a (32, 16,
    # 16) nm grid, a face 40 nm from a z face is 1.25 voxels away (trimmed), one 40 nm from an x
    # face is 2.5 voxels away (kept). Counting in the smallest edge would keep the first.
    v = np.array([[40.0, 160.0, 160.0], [40.0, 176.0, 160.0], [40.0, 160.0, 176.0],
                  [160.0, 160.0, 40.0], [176.0, 160.0, 40.0], [160.0, 176.0, 40.0]])
    f = np.array([[0, 1, 2], [3, 4, 5]])
    patch, _, _ = patch_faces(v, f, np.ones((10, 20, 20), bool), (32.0, 16.0, 16.0),
                              offset_nm=(0.0,) * 3, extent_nm=(320.0,) * 3)
    assert patch.tolist() == [False, True]


# --------------------------------------------------------------------------------------------
# summary.py


def _strip_stats(curv, robust, gap, patch, curv_kept, **kw):
    faces = np.array([[i, i + 1, i + 2] for i in range(9)])  # 11 vertices
    return crop_stats(
        cell_id=1, faces=faces, curvature=np.asarray(curv, float),
        curvature_robust=np.asarray(robust, float), protrusion=np.asarray(curv, float) * 100,
        gap=np.asarray(gap, float), patch=np.asarray(patch), curvature_kept=np.asarray(curv_kept),
        gap_kept=np.asarray(patch), voxel_size_nm=(16.0,) * 3, native_voxel_nm=(8.0,) * 3,
        coarse=False, n_cells=2, ecs_volume_frac=0.3, **kw)


def test_per_crop_row_on_values_known_by_hand():
    # Faces (i, i+1, i+2) of an 11-vertex strip. The curvature channel keeps faces 0-3 (vertices
    # 0-5), the patch is faces 0-5 (vertices 0-7). Values chosen so that each statistic has one
    # answer by hand (numpy's default linear interpolation, summary docstring): kept H = [-3,
    # -1, 0, 2, 4, nan]: finite values [-3, -1, 0, 2, 4] -> p10 = -2.2, p50 = 0, p90 = 3.2; |H|
    # = [3, 1, 0, 2, 4] -> p50 = 2, p90 = 3.6; convex 2 of 6 kept vertices, concave 2 of 6 (the
    # NaN and the 0 in neither, so they sum to 4/6, not 1). Robust over the *kept* vertices:
    # [10, 20, 30, 40, 50, 60] -> p50 = 35 (the patch's vertices 6, 7 hold 1000). Gap over the
    # patch: vertices 0-7 with 6 and 7 finite but outside the curvature channel -> n_gap_kept
    # counts them. Float results equal to 1e-12. Each number tells one rule: the percentile's
    # interpolation (not nearest), fractions over all kept vertices (not the defined ones), the
    # gap over its own channel, the robust H over the curvature channel (not the patch), the p90
    # of |H| (with its absolute value).
    nan = np.nan
    curv = [-3, -1, 0, 2, 4, nan, 7, 7, 7, 7, 7]
    robust = [10, 20, 30, 40, 50, 60, 1000, 1000, 1000, 1000, 1000]
    gap = [nan, 10, 20, 30, nan, nan, 40, 50, 60, 60, 60]
    patch = np.arange(9) < 6
    kept = np.arange(9) < 4
    s = _strip_stats(curv, robust, gap, patch, kept)
    assert s["curvature_p10_nm-1"] == pytest.approx(-2.2, abs=1e-12)
    assert s["curvature_p50_nm-1"] == pytest.approx(0.0, abs=1e-12)
    assert s["curvature_p90_nm-1"] == pytest.approx(3.2, abs=1e-12)
    assert s["abs_curvature_p50_nm-1"] == pytest.approx(2.0, abs=1e-12)
    assert s["abs_curvature_p90_nm-1"] == pytest.approx(3.6, abs=1e-12)
    assert s["frac_convex"] == pytest.approx(2 / 6) and s["frac_concave"] == pytest.approx(2 / 6)
    assert s["curvature_robust_p50_nm-1"] == pytest.approx(35.0, abs=1e-12)
    assert s["n_curvature_kept"] == 6 and s["patch_vertices"] == 8
    assert s["n_gap_kept"] == 5                      # vertices 1, 2, 3, 6, 7
    assert s["gap_bounded_frac"] == pytest.approx(1 - 5 / 8)
    assert s["gap_p50_nm"] == pytest.approx(30.0, abs=1e-12)  # median of [10, 20, 30, 40, 50]


def test_empty_sets_give_nan():
    # summary docstring: "Empty sets give NaN" (not fractions of 0, nor a bd-clip of 1).
    nan = np.nan
    s = _strip_stats([1.0] * 11, [1.0] * 11, [nan] * 11, np.zeros(9, bool), np.zeros(9, bool))
    assert np.isnan(s["frac_convex"]) and np.isnan(s["frac_indent"])
    assert np.isnan(s["gap_bounded_frac"]) and np.isnan(s["curvature_p50_nm-1"])


def test_gap_colour_range_rounds_to_a_tenth_and_ignores_undefined_gaps():
    # p95 of 0, 0.1004, ..., 300.4 (linear) is 0.95 x 300.4 = 285.38 -> 285.4 at 0.1 nm (not
    # rounded to 1 nm); NaN and inf are not gaps and must not change it.
    g = np.linspace(0.0, 300.4, 3001)
    assert gap_colour_range(g) == (0.0, 285.4)
    assert gap_colour_range(np.concatenate([g, [np.nan, np.inf, np.nan]])) == (0.0, 285.4)


def test_pipeline_percentiles_on_a_curved_crop():
    # The suite's check of the per-crop percentiles runs on a flat slab, where every kept H and
    # d is ~0 and within its absolute tolerance whatever is computed (the wrong percentile,
    # pooling or absolute value all passed it). The dimple has H and d of both signs on its kept
    # vertices; the same recomputation from the result's arrays must agree to 1e-12 relative
    # (same numbers, same numpy).
    ph = phantoms.make("dimple", radius_nm=150.0, depth_nm=150.0, thickness_nm=320.0,
                       width_nm=800.0, above_nm=160.0, voxel_nm=16.0)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    s = res.stats
    curv_v = _vertices_of(res.curvature_kept, res.faces, len(res.vertices_nm))
    patch_v = _vertices_of(res.patch, res.faces, len(res.vertices_nm))
    dev_v = _vertices_of(res.deviation_kept, res.faces, len(res.vertices_nm))
    h, hr, d = res.curvature[curv_v], res.curvature_robust[curv_v], res.protrusion[dev_v]
    assert curv_v.sum() < patch_v.sum() and (h > 0).any() and (h < 0).any()
    for q in (10, 50, 90):
        assert s[f"curvature_p{q}_nm-1"] == pytest.approx(np.percentile(h, q), rel=1e-12)
        assert s[f"curvature_robust_p{q}_nm-1"] == pytest.approx(np.percentile(hr, q), rel=1e-12)
        assert s[f"deviation_p{q}_nm"] == pytest.approx(np.percentile(d, q), rel=1e-12)
    for q in (50, 90):
        assert s[f"abs_curvature_p{q}_nm-1"] == pytest.approx(np.percentile(np.abs(h), q),
                                                               rel=1e-12)
        assert s[f"abs_deviation_p{q}_nm"] == pytest.approx(np.percentile(np.abs(d), q),
                                                            rel=1e-12)


# --------------------------------------------------------------------------------------------
# pipeline.py


def test_ecs_frac_is_counted_on_the_native_grid():
    # SPEC step 10: the crop's ECS volume fraction on its native grid. At 8 nm the working
    # grid's fraction differs (0.7081 against 0.7066 here, measured), so a native count is told
    # apart well beyond float rounding.
    ph = phantoms.make("sphere_above_slab", voxel_nm=8.0)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    assert res.stats["ecs_frac"] == pytest.approx(np.count_nonzero(ph.ecs) / ph.ecs.size,
                                                  rel=1e-12)


def _spec_patch(res, ph, ecs_w, rings, trim_nm):
    """SPEC step 8 from the helpers: raw ECS-facing, dilated, 2 of 3 vertices, cap trim."""
    raw = ecs_facing_vertices(res.vertices_nm, ecs_w, 16.0, ph.offset_nm)
    d_wall = wall_distance_nm(res.vertices_nm, ph.offset_nm,
                              np.asarray(ph.shape) * np.asarray(ph.voxel_size_nm))
    away = d_wall[res.faces].min(axis=1) > trim_nm
    return faces_with_fraction(dilate_on_mesh(raw, res.faces, rings), res.faces, 0.5) & away


@pytest.mark.parametrize("case", ["rings", "trim", "threshold"])
def test_patch_parameters_reach_the_pipeline(case):
    # Non-default patch parameters (sitegen.toml [analysis]) must be the ones applied: the patch
    # is recomputed from the helpers with the same values, each on a crop where it matters
    # (the dilation rings, on the contact line of a pressed ball; the cap trim, on slabs running
    # into the faces; the ECS threshold, at 8 nm where blocks are partly ECS, its block mean
    # recomputed by reshape).
    if case == "rings":
        ph = phantoms.make("sphere_contact", radius_nm=480.0, contact_nm=-240.0, voxel_nm=16.0)
        params, ecs_w, rings, trim = Params(ecs_dilate_rings=0), ph.ecs, 0, 32.0
    elif case == "trim":
        ph = phantoms.make("slabs", gap_nm=64.0, thickness_nm=320.0, width_nm=640.0,
                           voxel_nm=16.0)
        params, ecs_w, rings, trim = Params(cap_trim_vox=3.0), ph.ecs, 2, 48.0
    else:
        ph = phantoms.make("sphere_contact", radius_nm=320.0, contact_nm=-100.0, voxel_nm=8.0)
        z, y, x = (s // 2 for s in ph.shape)
        assert (2 * z, 2 * y, 2 * x) == ph.shape
        ecs_w = ph.ecs.reshape(z, 2, y, 2, x, 2).mean(axis=(1, 3, 5)) >= 0.25
        params, rings, trim = Params(downsample_threshold=0.25), 2, 32.0
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm,
                       params=params)
    np.testing.assert_array_equal(res.patch, _spec_patch(res, ph, ecs_w, rings, trim))


def test_robust_rings_reach_the_pipeline():
    # robust_rings = 0: no pooling, H_i = (L V)_i . n_i / (2 A_i), computed here from libigl's
    # operators (igl's L has the opposite sign), the sign calibrated +1.
    import igl   # a declared test dependency: missing, it fails as any missing tool does

    ph = phantoms.make("sphere", radius_nm=200.0, voxel_nm=16.0, seed=1)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm,
                       params=Params(robust_rings=0))
    v, f = res.vertices_nm, res.faces
    lv = -(igl.cotmatrix(v, f) @ v)
    area = igl.massmatrix(v, f, igl.MASSMATRIX_TYPE_BARYCENTRIC).diagonal()
    n = igl.per_vertex_normals(v, f, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_AREA)
    np.testing.assert_allclose(res.curvature_robust, np.einsum("ij,ij->i", lv, n) / (2 * area),
                               rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize("rings", [4, 3])
def test_the_pipelines_robust_channel_is_the_estimator_on_its_own(rings):
    # The pipeline finds the ball's vertex pairs on a second thread before the rest of the
    # estimator runs: the channel must be what robust_mean_curvature gives by itself, with the
    # ball of `rings` median edges and the pooling the pipeline documents (vertices beyond sigma_d
    # of the crop's faces). Same pairs, same order, same sums: equal to the bit.
    ph = phantoms.make("sphere", radius_nm=200.0, voxel_nm=16.0, seed=1)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm,
                       params=Params(robust_rings=rings))
    v, f = res.vertices_nm, res.faces
    extent = np.asarray(ph.cells.shape) * np.asarray(ph.voxel_size_nm)
    pooled = wall_distance_nm(v, ph.offset_nm, extent) > Params().protrusion_sigma_nm
    alone = curvature.robust_mean_curvature(v, f, rings=rings, pooled=pooled)
    assert np.isfinite(alone).all()
    np.testing.assert_array_equal(res.curvature_robust, alone)


@pytest.mark.parametrize("voxel, grid", [
    ((8.0, 8.0, 8.0), "the 16 nm working grid"),
    ((32.0, 32.0, 32.0), "the crop's own 32 nm grid (coarser than the 16 nm working voxel)"),
    ((32.0, 16.0, 16.0), "the crop's own 32 x 16 x 16 nm grid (coarser than the 16 nm working "
                         "voxel)")])
def test_an_empty_patch_names_the_grid_the_crop_was_analysed_on(voxel, grid):
    """The ECS is one layer on the crop's face, so every ECS-facing face lies within the cap
    trim: no patch. The error names the grid the crop was analysed on: a crop coarser than the
    working voxel keeps its own (a 100 nm crop was said to fail 'on the 16 nm working grid')."""
    from sitegen.errors import AnalysisError

    cells = np.zeros((24, 24, 24), np.uint32)
    cells[1:] = 5
    ecs = np.zeros(cells.shape, bool)
    ecs[0] = True
    with pytest.raises(AnalysisError) as err:
        analyze_crop(cells, ecs, voxel)
    assert str(err.value).startswith(f"cell 5 has no ECS-facing membrane on {grid}: ")


@pytest.mark.parametrize("trim, problem", [
    # Wider than half the crop: no point of it is that far from its faces (24 voxels of 16 nm:
    # 12). The setting is named, not the cell, whose catalog column the build would suggest.
    (12.0, "[analysis] cap_trim_vox = 12 voxels leaves no membrane: no point of the crop is "
           "farther than 12 voxels from its faces on the 16 nm working grid, half its smallest "
           "extent; lower cap_trim_vox (the study's: 2)"),
    # Narrower, but wider than any point of the ball's membrane lies from the faces (12 - 5 /
    # sqrt(3) = 9.1 voxels, on its diagonals): the cell's error, naming both settings.
    (10.0, "cell 5 has no ECS-facing membrane on the 16 nm working grid: none of its "),
])
def test_a_cap_trim_that_leaves_no_membrane_names_the_setting(trim, problem):
    """A ball of 5 voxels' radius in the middle of a 24^3 crop, ECS around it, analysed with the
    default trim, then with one too wide."""
    from sitegen.errors import AnalysisError

    z, y, x = np.mgrid[:24, :24, :24]
    cells = np.where((z - 11.5) ** 2 + (y - 11.5) ** 2 + (x - 11.5) ** 2 < 25, 5, 0)
    ecs = cells == 0
    assert analyze_crop(cells.astype(np.uint32), ecs, (16.0,) * 3).stats["cell_id"] == 5
    with pytest.raises(AnalysisError) as err:
        analyze_crop(cells.astype(np.uint32), ecs, (16.0,) * 3,
                     params=Params(cap_trim_vox=trim))
    assert str(err.value).startswith(problem), str(err.value)
    if trim == 10.0:
        assert ("lies both within 1 voxel(s) of an ECS voxel ([analysis] ecs_facing_radius_vox) "
                "and farther than 10 voxels from the volume's faces ([analysis] cap_trim_vox)"
                ) in str(err.value)


def test_a_cell_whose_ecs_vanishes_on_the_working_grid_is_one_clear_error():
    """A cell that touches the ECS in its native 8 nm voxels (one ECS voxel: the cell choice
    finds its faces), whose ECS is gone on the 16 nm working grid (a 2^3 block with one ECS
    voxel in eight is not ECS at the 0.5 threshold): no face of the mesh is ECS-facing, so the
    patch is empty. That is an AnalysisError naming the cell and why, not a crop analysed into
    NaN statistics and an empty mesh (whose GLB export failed with numpy's "zero-size array to
    reduction operation", reported as a sitegen bug)."""
    from sitegen.errors import AnalysisError

    cells = np.zeros((48, 48, 48), np.uint32)
    cells[8:40, 8:40, 8:40] = 5
    ecs = np.zeros(cells.shape, bool)
    ecs[24, 24, 40] = True          # one voxel against the cube's +x face
    with pytest.raises(AnalysisError, match=r"^cell 5 has no ECS-facing membrane on the 16 nm "
                       r"working grid: none of its \d+ surface faces .*\(no ECS voxel is left "
                       r"on that grid: ECS thinner than half a working voxel vanishes"):
        analyze_crop(cells, ecs, (8.0, 8.0, 8.0))
