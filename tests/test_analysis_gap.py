"""Contact gap g and its volume-boundary rule (SPEC section 1, steps 7 and 9; issue 3)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from sitegen import phantoms
from sitegen.analysis import analyze_crop
from sitegen.analysis.curvature import vertex_normals
from sitegen.analysis.gap import contact_gap, sample_voxels, wall_distance_nm


def _run(name, **kw):
    ph = phantoms.make(name, **kw)
    return ph, analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)


def _d_wall(points_nm, offset_nm, extent_nm):
    """SPEC 9's d_wall, written out here rather than taken from sitegen.analysis.gap: the
    distance from each point to the nearest of the crop's six faces, the planes at offset and
    offset + extent along z, y and x (negative beyond a face)."""
    p = np.asarray(points_nm, float)
    faces = []
    for axis in range(3):
        low = offset_nm[axis]
        high = offset_nm[axis] + extent_nm[axis]
        faces += [p[:, axis] - low, high - p[:, axis]]
    return np.min(np.stack(faces), axis=0)


def test_the_wall_distance_is_to_the_nearest_of_the_six_faces():
    """Points in a crop of 100 x 200 x 300 nm whose corner is at (1000, 0, -50): each nearest
    face worked out by hand."""
    offset, extent = (1000.0, 0.0, -50.0), (100.0, 200.0, 300.0)
    points = np.array([[1010.0, 50.0, 240.0],    # 10 nm above the low z face; x: 290 / 10 -> 10
                       [1050.0, 100.0, 100.0],   # the middle: 50 (z), 100 (y), 150 (x) -> 50
                       [1060.0, 195.0, 100.0],   # 5 nm from the high y face
                       [1050.0, 100.0, 253.0],   # 3 nm beyond the high x face (250): -3
                       [998.0, 100.0, 100.0]])   # 2 nm below the low z face: -2
    expected = [10.0, 50.0, 5.0, -3.0, -2.0]
    np.testing.assert_allclose(_d_wall(points, offset, extent), expected)
    np.testing.assert_allclose(wall_distance_nm(points, offset, extent), expected)


def _oriented(cells, ecs, orientation):
    """The slab crop as built (membranes across z, the analysed cell's facing +z), mirrored in z
    (facing -z), or turned so that the membranes lie across x (facing -x)."""
    if orientation == "as built":
        return cells, ecs
    if orientation == "mirrored":
        return cells[::-1].copy(), ecs[::-1].copy()
    return np.ascontiguousarray(cells.transpose(2, 1, 0)[:, :, ::-1]), \
        np.ascontiguousarray(ecs.transpose(2, 1, 0)[:, :, ::-1])


@pytest.mark.parametrize("orientation", ["as built", "mirrored", "across x"])
@pytest.mark.parametrize("gap_nm", [32.0, 64.0, 128.0])
def test_slab_gap_median_reads_the_designed_gap(gap_nm, orientation):
    # Native 8 nm, so the working grid is a real 2x downsampling. The gaps are whole working
    # voxels, and with SPEC's tie rule (sample half a voxel outward, on the ECS side) the EDT
    # between voxel centres reads the gap exactly on the flat part; the 8 nm tolerance is
    # half a working voxel, the most a wrong tie choice could not explain (it costs 16 nm).
    # The membrane faces +z, -z and -x in turn: for a membrane facing +z plain rounding of the
    # vertex happens to land on the ECS side, for one facing -z on the cell side, so only the
    # three orientations together show that the tie rule, not luck, reads the gap.
    ph = phantoms.make("slabs", gap_nm=gap_nm, thickness_nm=320.0, width_nm=640.0, voxel_nm=8.0)
    cells, ecs = _oriented(ph.cells, ph.ecs, orientation)
    res = analyze_crop(cells, ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    s = res.stats
    assert res.cell_id == 1  # equal interfaces: ties go to the lowest id
    assert s["n_gap_kept"] > 100
    assert abs(s["gap_p50_nm"] - gap_nm) <= 8.0, s["gap_p50_nm"]
    # Every kept value is bounded by the wall distance (SPEC 9): no vertex keeps g > d_wall.
    d_wall = _d_wall(res.vertices_nm, ph.offset_nm, np.asarray(cells.shape) * 8.0)
    kept = np.isfinite(res.gap)
    assert np.all(res.gap[kept] <= d_wall[kept])


def test_bd_clip_is_the_patch_fraction_of_dropped_vertices():
    # A 128 nm gap in a 640 nm wide crop: near the side faces d_wall < 128 nm, so those patch
    # vertices are boundary-uncertain; bd-clip must be exactly their share of the patch vertices.
    ph, res = _run("slabs", gap_nm=128.0, thickness_nm=320.0, width_nm=640.0, voxel_nm=16.0)
    patch_v = np.zeros(len(res.vertices_nm), bool)
    patch_v[res.faces[res.patch].ravel()] = True
    dropped = patch_v & ~np.isfinite(res.gap)
    assert dropped.any()
    assert res.stats["gap_bounded_frac"] == pytest.approx(dropped.sum() / patch_v.sum())
    assert res.stats["n_gap_kept"] == int((patch_v & np.isfinite(res.gap)).sum())
    # gap_faces: patch faces whose three vertices keep a gap.
    assert res.stats["gap_faces"] == int(np.isfinite(res.gap)[res.faces[res.patch]].all(1).sum())


def test_lone_cell_gives_bd_clip_one_and_no_gap():
    ph, res = _run("slabs", lone=True, gap_nm=64.0, thickness_nm=320.0, width_nm=480.0,
                   voxel_nm=16.0)
    s = res.stats
    assert s["n_cells"] == 1
    assert s["gap_bounded_frac"] == 1.0
    assert s["n_gap_kept"] == 0 and s["gap_faces"] == 0
    assert not np.isfinite(res.gap).any()
    assert np.isnan(s["gap_p50_nm"])
    # Without a kept gap the colour range is the study's floor, [0, 120] nm (26 of its 55 crops
    # store that range; sitegen.analysis.summary, "Adaptive gap colour range").
    assert (s["gap_clim_lo_nm"], s["gap_clim_hi_nm"]) == (0.0, 120.0)


@pytest.mark.parametrize("margin_vox", [1, 8, 40])
def test_restricted_edt_equals_whole_crop_scipy_edt_where_kept(margin_vox):
    # The EDT runs on the cell's box plus a margin. Where a gap is kept, it must be the whole
    # crop's EDT (scipy, exact) at the same sampling voxel, whatever the margin: a 1-voxel
    # margin forces the growth pass, 40 voxels covers the crop.
    ph = phantoms.make("packed_cells", n_cells=10, size_nm=1280.0, gap_nm=48.0, gap_log_sd=0.5,
                       voxel_nm=16.0, seed=3)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    normals = vertex_normals(res.vertices_nm, res.faces)
    extent = np.asarray(ph.shape) * 16.0
    gap, g_edt, info = contact_gap(res.vertices_nm, normals, ph.cells, res.cell_id,
                                   ph.voxel_size_nm, offset_nm=ph.offset_nm, extent_nm=extent,
                                   margin_vox=margin_vox)
    not_other = (ph.cells == 0) | (ph.cells == res.cell_id)
    ref_field = ndimage.distance_transform_edt(not_other, sampling=ph.voxel_size_nm)
    # The sampling voxel, computed here from SPEC's rule rather than by sample_voxels: the voxel
    # holding the point half a voxel out along the normal (offset_nm is voxel 0's corner).
    idx = np.floor((res.vertices_nm + 8.0 * normals - np.asarray(ph.offset_nm)) / 16.0)
    idx = np.clip(idx.astype(int), 0, np.asarray(ph.shape) - 1)
    assert np.array_equal(idx, sample_voxels(res.vertices_nm, normals, ph.voxel_size_nm,
                                             ph.offset_nm, ph.shape))
    ref = ref_field[idx[:, 0], idx[:, 1], idx[:, 2]]
    d_wall = _d_wall(res.vertices_nm, ph.offset_nm, extent)
    ref_gap = np.where(ref <= d_wall, ref, np.nan)
    # The edt package works in float32 (rounding ~1e-7 relative, below 1e-3 nm at these
    # sub-micron distances); scipy's is float64. Both are exact EDTs, so the tolerance only
    # absorbs that precision.
    np.testing.assert_allclose(gap, ref_gap, rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(res.gap, ref_gap, rtol=1e-5, atol=1e-3)
    assert np.isfinite(gap).sum() > 100
    if margin_vox == 1:
        assert info["edt_passes"] >= 2
