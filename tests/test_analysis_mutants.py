"""Tests added by a mutation review of select, patch, gap and summary (SPEC section 1).

Each test pins one rule that a small change of the code (a mutant) broke without any other test
of the analysis failing. Expected values come from SPEC's rule applied by hand to a designed
geometry, never from the code's own output.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from sitegen import phantoms
from sitegen.analysis import analyze_crop
from sitegen.analysis import gap as gap_module
from sitegen.analysis.curvature import vertex_normals
from sitegen.analysis.gap import contact_gap, wall_distance_nm
from sitegen.analysis.patch import ecs_facing_vertices
from sitegen.analysis.select import ecs_interface_counts
from sitegen.analysis.summary import crop_stats


# --------------------------------------------------------------------------------------------
# select.py / pipeline: the cell is chosen on the native grid (SPEC step 1 before step 2)


def _comb_crop():
    """8 nm native crop, every block of the 16 nm grid aligned to even indices.

    Cell 1: a plain 14 x 12 x 12 box in ECS: 2 (168 + 168 + 144) = 960 native voxel faces touch
    the ECS; on the working grid (7 x 6 x 6) 2 (42 + 42 + 36) = 240.
    Cell 2: a 12^3 cube with six one-voxel-wide fins (1 x 2 x 12 native voxels, at even x) on
    top, separated by one-voxel ECS slots. Native: 6 * 144 - 6 * 12 (fin feet) + 6 * (12 + 2 * 24
    + 2 * 2) (fin top, sides, ends) = 1176 faces, so cell 2 wins. On the working grid each fin
    block is half cell 2, half ECS: the id majority ties to the lowest id (0) and the fins vanish,
    leaving a 6^3 cube, 6 * 36 = 216 < 240 faces: counted there, cell 1 would win.
    """
    cells = np.zeros((20, 16, 36), np.uint32)
    cells[2:16, 2:14, 2:14] = 1
    cells[2:14, 2:14, 20:32] = 2
    for x in range(20, 32, 2):
        cells[14:16, 2:14, x] = 2
    return cells, cells == 0


def test_cell_choice_counts_faces_on_the_native_grid():
    cells, ecs = _comb_crop()
    assert ecs_interface_counts(cells, ecs) == {1: 960, 2: 1176}
    assert analyze_crop(cells, ecs, 8.0).cell_id == 2


# --------------------------------------------------------------------------------------------
# summary.py: the gap's p10 and p90 (only its p50 was pinned)


def test_gap_percentiles_p10_p50_p90_by_hand():
    # Strip of 11 vertices, faces (i, i+1, i+2); the patch is faces 0-5 (vertices 0-7). Kept
    # gaps: vertices 0-4 = [0, 40, 10, 30, 20] (unsorted; 0 is a real gap, cells in contact);
    # 5-7 are boundary-uncertain (NaN); 8-10 lie outside the patch (1000 nm, must not count).
    # Sorted [0, 10, 20, 30, 40], numpy's linear rule at rank q/100 * 4: p10 = 0.4 * 10 = 4,
    # p50 = 20, p90 = 30 + 0.6 * 10 = 36; p95 = 38 < 120, so the colour range is [0, 120].
    nan = np.nan
    faces = np.array([[i, i + 1, i + 2] for i in range(9)])
    gap = np.array([0, 40, 10, 30, 20, nan, nan, nan, 1000, 1000, 1000], float)
    patch = np.arange(9) < 6
    h = np.zeros(11)
    s = crop_stats(cell_id=1, faces=faces, curvature=h, curvature_robust=h, protrusion=h,
                   gap=gap, patch=patch, curvature_kept=patch,
                   gap_kept=np.isfinite(gap)[faces].all(axis=1) & patch,
                   voxel_size_nm=(16.0,) * 3, native_voxel_nm=(16.0,) * 3, coarse=False,
                   n_cells=2, ecs_volume_frac=0.1)
    assert s["gap_p10_nm"] == pytest.approx(4.0, abs=1e-12)
    assert s["gap_p50_nm"] == pytest.approx(20.0, abs=1e-12)
    assert s["gap_p90_nm"] == pytest.approx(36.0, abs=1e-12)
    assert s["n_gap_kept"] == 5 and s["gap_bounded_frac"] == pytest.approx(1 - 5 / 8)
    assert (s["gap_clim_lo_nm"], s["gap_clim_hi_nm"]) == (0.0, 120.0)
    assert s["gap_faces"] == 3  # faces 0, 1, 2: vertices 0-4 all kept


# --------------------------------------------------------------------------------------------
# patch.py: "within one voxel" survives float rounding of the crop's position


def test_ecs_facing_at_exactly_one_voxel_with_a_non_dyadic_corner():
    # Voxel 0's corner at 8.4 nm (a translation that is not a multiple of a power of two). The
    # ECS voxel (2, 2, 2) has its centre at 8.4 + 40 = 48.4 nm; a vertex at 48.4 + 16 = 64.4 nm
    # (and at 48.4 - 16 = 32.4 nm) on one axis is exactly one voxel edge away, within SPEC's
    # "one voxel (max-norm)" as the suite's own boundary test reads it. In float,
    # (64.4 - 8.4) / 16 - 0.5 is 3 + 4e-16, not 3: the rule must not hinge on that last bit.
    ecs = np.zeros((5, 5, 5), bool)
    ecs[2, 2, 2] = True
    off = (8.4, 8.4, 8.4)
    points = np.array([[64.4, 48.4, 48.4], [48.4, 64.4, 48.4], [48.4, 48.4, 64.4],
                       [32.4, 48.4, 48.4], [64.4, 64.4, 64.4], [64.9, 48.4, 48.4]])
    assert (64.4 - 8.4) / 16 - 0.5 != 3.0  # the premise: this position is not exact in float
    facing = ecs_facing_vertices(points, ecs, (16.0,) * 3, off)
    assert facing.tolist() == [True, True, True, True, True, False]


# --------------------------------------------------------------------------------------------
# pipeline: SPEC step 9's sigma_d band is inclusive ("within 60 nm")


def test_curvature_band_includes_a_vertex_exactly_sigma_d_from_a_volume_face():
    # A coarse 24 nm crop is analysed on its own grid (SPEC step 2). Mesh vertices sit on voxel
    # centres along two axes, at (k + 0.5) * 24 nm from a face: k = 2 gives exactly 60 nm =
    # sigma_d, outside the 2-voxel (48 nm) cap trim, so such faces are in the patch and must be
    # out of the curvature and protrusion channels ("a vertex within sigma_d"; the suite reads
    # "within 2 voxels" of the cap trim inclusively too). At 16 nm no vertex lands on 60 nm.
    ph = phantoms.make("slabs", gap_nm=72.0, thickness_nm=384.0, width_nm=768.0, voxel_nm=24.0)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    assert res.stats["coarse_flag"] is True
    extent = np.asarray(ph.shape) * 24.0
    face_wall = wall_distance_nm(res.vertices_nm, ph.offset_nm, extent)[res.faces].min(axis=1)
    on_band_edge = res.patch & (face_wall == 60.0)
    assert on_band_edge.sum() > 0
    assert not (res.curvature_kept & on_band_edge).any()
    assert not (res.deviation_kept & on_band_edge).any()
    assert np.array_equal(res.curvature_kept, res.patch & (face_wall > 60.0))


# --------------------------------------------------------------------------------------------
# gap.py: the restricted EDT's growth pass on a grid coarse along one axis


@pytest.mark.parametrize("margin_vox", [1, 2])
def test_restricted_edt_settles_in_two_passes_on_a_grid_coarse_along_x(monkeypatch, margin_vox):
    # A crop coarser than 16 nm along x only is analysed on a (16, 16, 48) nm grid. With a tiny
    # first margin the box must grow once: the module's argument (grow by min(g, d_wall) + one
    # voxel, in every axis's own voxels) settles every vertex in the second pass. Growing in
    # voxels of the largest edge covers too little along the fine axes and loops for ever; the
    # EDT is wrapped here (the pipeline's call included) so that such a loop fails after 4
    # passes instead of hanging. Values: scipy's exact EDT of the whole crop at the sampling
    # voxel (SPEC step 7), then the d_wall rule (step 9).
    real = gap_module.edt_in_box
    calls = []

    def bounded(*args, **kwargs):
        calls.append(1)
        assert len(calls) <= 4, "the restricted EDT does not settle (box not growing)"
        return real(*args, **kwargs)

    monkeypatch.setattr(gap_module, "edt_in_box", bounded)  # the pipeline's gap too
    vox = (16.0, 16.0, 48.0)
    ph = phantoms.make("sphere_above_slab", voxel_nm=vox)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    assert res.stats["coarse_flag"] is True
    calls.clear()
    normals = vertex_normals(res.vertices_nm, res.faces)
    extent = np.asarray(ph.shape) * np.asarray(vox)
    gap, _, info = contact_gap(res.vertices_nm, normals, ph.cells, res.cell_id, vox,
                               offset_nm=ph.offset_nm, extent_nm=extent, margin_vox=margin_vox)
    assert info["edt_passes"] <= 2
    not_other = (ph.cells == 0) | (ph.cells == res.cell_id)
    field = ndimage.distance_transform_edt(not_other, sampling=vox)
    idx = np.floor((res.vertices_nm + np.asarray(vox) / 2 * normals - np.asarray(ph.offset_nm))
                   / np.asarray(vox)).astype(int)
    idx = np.clip(idx, 0, np.asarray(ph.shape) - 1)
    ref = field[idx[:, 0], idx[:, 1], idx[:, 2]]
    d_wall = wall_distance_nm(res.vertices_nm, ph.offset_nm, extent)
    np.testing.assert_allclose(gap, np.where(ref <= d_wall, ref, np.nan), rtol=1e-5, atol=1e-3)
    assert np.isfinite(gap).sum() > 50


# --------------------------------------------------------------------------------------------
# summary.py / pipeline: face counts on a cell partly against another cell


def test_face_counts_of_a_cell_partly_against_another_cell():
    # A 480 nm ball pressed 240 nm into another cell: by Archimedes a quarter of its area faces
    # that cell, where the gap is 0 nm (finite, far from the volume faces). So the patch is
    # clearly smaller than the mesh, and faces off the patch have a gap (the suite's checks run
    # on a ball wholly in ECS and on slabs, where the off-patch faces all lie at the volume
    # faces, gapless). SPEC step 10: patch face count, full-cell face count, ECS-facing
    # fraction, gap-channel face count: the gap channel is a channel of the patch.
    ph = phantoms.make("sphere_contact", radius_nm=480.0, contact_nm=-240.0, voxel_nm=16.0)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    s = res.stats
    assert s["total_faces"] == len(res.faces)
    assert s["patch_faces"] == int(res.patch.sum()) < len(res.faces)
    assert s["ecs_facing_frac"] == pytest.approx(s["patch_faces"] / s["total_faces"], rel=1e-12)
    assert abs(s["patch_faces"] / s["total_faces"] - ph.truth["ecs_area_frac"]) <= 0.05
    gapped = np.isfinite(res.gap)[res.faces].all(axis=1)
    assert (gapped & ~res.patch).sum() > 100  # the premise: off-patch faces with a gap
    assert np.array_equal(res.gap_kept, res.patch & gapped)
    assert s["gap_faces"] == int((res.patch & gapped).sum()) <= s["patch_faces"]


def test_a_box_that_stops_growing_is_an_error_not_a_hang(monkeypatch):
    # The restricted EDT ends because its box grows each pass until every vertex is settled.
    # Were the growth rule broken (here: the first margin kept for ever), the same box would
    # come back and the loop would never end; it must fail at once, naming the box instead.
    ph = phantoms.make("sphere_above_slab", voxel_nm=16.0)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    normals = vertex_normals(res.vertices_nm, res.faces)
    extent = np.asarray(ph.shape) * 16.0
    monkeypatch.setattr(gap_module, "_grown_margin", lambda g, d, vox: np.ones(len(g)))
    with pytest.raises(RuntimeError, match="stopped growing"):
        contact_gap(res.vertices_nm, normals, ph.cells, res.cell_id, (16.0,) * 3,
                    offset_nm=ph.offset_nm, extent_nm=extent, margin_vox=1)
