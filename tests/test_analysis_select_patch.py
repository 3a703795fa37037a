"""Cell choice, the working grid, the ECS-facing patch, boundary trims, input errors, columns."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

import smoothed_surface as ss

from sitegen import phantoms
from sitegen.analysis import analyze_crop
from sitegen.analysis.gap import wall_distance_nm
from sitegen.analysis.grid import axis_table, block_majority, block_mean, to_working_grid
from sitegen.analysis.patch import ecs_facing_vertices, faces_with_fraction, dilate_on_mesh
from sitegen.analysis.select import choose_cell, ecs_interface_counts
from sitegen.errors import AnalysisError

ROOT = Path(__file__).resolve().parents[1]
PUBLISHED = ROOT / "reference" / "ecs-analysis" / "results" / "membrane_topology_per_crop.csv"
CATALOG_COLUMNS = {"crop", "tissue", "prep", "region_group", "anatomy"}


# --------------------------------------------------------------------------------------------
# Cell choice


def _brute_force_interface(cells, ecs):
    counts = {}
    for axis in range(3):
        a = [slice(None)] * 3
        b = [slice(None)] * 3
        a[axis], b[axis] = slice(0, -1), slice(1, None)
        for ca, eb in ((cells[tuple(a)], ecs[tuple(b)]), (cells[tuple(b)], ecs[tuple(a)])):
            for cid in np.unique(ca[eb]):
                if cid:
                    counts[int(cid)] = counts.get(int(cid), 0) + int(np.sum((ca == cid) & eb))
    return counts


def test_interface_counts_match_a_brute_force_count():
    rng = np.random.default_rng(5)
    cells = rng.integers(0, 6, size=(9, 11, 7)).astype(np.uint32)
    ecs = (cells == 0) & (rng.random(cells.shape) < 0.8)
    counts = ecs_interface_counts(cells, ecs)
    brute = _brute_force_interface(cells, ecs)
    assert {k: v for k, v in counts.items() if v} == brute


def test_largest_interface_is_chosen_not_largest_volume():
    cells = np.zeros((20, 20, 40), np.uint32)
    cells[2:18, 2:18, 2:18] = 4          # big cube, but mostly wrapped by cell 9 ...
    cells[1:19, 1:19, 1:2] = 9
    cells[1:19, 1:2, 1:19] = 9
    cells[1:19, 18:19, 1:19] = 9
    cells[1:2, 1:19, 1:19] = 9
    cells[18:19, 1:19, 1:19] = 9
    cells[6:14, 6:14, 24:36] = 2         # ... a smaller block wholly in ECS has more contact
    ecs = cells == 0
    counts = ecs_interface_counts(cells, ecs)
    assert counts[2] > counts[4] and (cells == 4).sum() > (cells == 2).sum()
    brute = _brute_force_interface(cells, ecs)
    best = max(brute, key=lambda c: (brute[c], -c))
    assert choose_cell(cells, ecs)[0] == best


def test_ties_go_to_the_lowest_id_and_a_named_cell_wins():
    cells = np.zeros((12, 12, 30), np.uint32)
    cells[3:9, 3:9, 3:9] = 7
    cells[3:9, 3:9, 18:24] = 3           # the same cube: the same interface
    ecs = cells == 0
    assert choose_cell(cells, ecs) == (3, 6 * 36)
    res = analyze_crop(cells, ecs, 16.0)
    assert res.cell_id == 3
    assert analyze_crop(cells, ecs, 16.0, cell_id=7).cell_id == 7


# --------------------------------------------------------------------------------------------
# Working grid


def test_block_majority_ties_to_lowest_id_including_background():
    ids = np.zeros((2, 2, 2), np.uint32)
    ids[0] = 5
    ids[1] = 3
    tables = [axis_table(2, 8.0, 16.0)] * 3
    assert block_majority(ids, tables)[0, 0, 0] == 3
    ids[1] = 0  # half cell, half nothing: nothing, as the binary 0.5 rule keeps the ECS there
    assert block_majority(ids, tables)[0, 0, 0] == 0


@pytest.mark.parametrize("native", [2.0, 6.0])
def test_block_majority_votes_the_same_in_any_batch_size(native):
    """Mixed blocks are voted in batches, to bound the memory (a 2 nm block holds 512 native
    voxels): each block's vote is its own, so a batch of one block, a few, or all of them gives
    the same ids. Random labels mix every block; 6 nm is the fractional factor (16 / 6)."""
    rng = np.random.default_rng(3)
    ids = rng.integers(0, 6, size=(37, 29, 21)).astype(np.uint32)
    tables = [axis_table(n, native, 16.0) for n in ids.shape]
    whole = block_majority(ids, tables)
    for chunk in (1, 700, 1 << 20):
        np.testing.assert_array_equal(block_majority(ids, tables, chunk_voxels=chunk), whole)
    # Each block's vote, by brute force for a few blocks: the id with the largest overlap
    # weight, ties to the lowest.
    for j in [(0, 0, 0), (1, 2, 1), tuple(s - 1 for s in whole.shape)]:
        weight: dict[int, float] = {}
        for a, (ia, wa) in enumerate(zip(tables[0].index[j[0]], tables[0].weight[j[0]])):
            for ib, wb in zip(tables[1].index[j[1]], tables[1].weight[j[1]]):
                for ic, wc in zip(tables[2].index[j[2]], tables[2].weight[j[2]]):
                    if wa * wb * wc > 0:
                        k = int(ids[ia, ib, ic])
                        weight[k] = weight.get(k, 0.0) + wa * wb * wc
        best = max(weight.values())
        assert whole[j] == min(k for k, w in weight.items() if w >= best - 1e-12), j


def test_fractional_factor_conserves_volume_and_is_not_truncated():
    # 6 nm native -> 16 nm: 16 / 6 is not whole. 37 native voxels = 222 nm -> 14 working voxels
    # (the last partly filled): the overlap-weighted block mean keeps every native voxel.
    rng = np.random.default_rng(0)
    mask = rng.random((37, 20, 25)) < 0.4
    tables = [axis_table(n, 6.0, 16.0) for n in mask.shape]
    mean = block_mean(mask, tables)
    assert mean.shape == (14, 8, 10)
    # Working voxel volume inside the crop, in native voxels: the tables' row sums.
    vol = (tables[0].norm[:, None, None] * tables[1].norm[None, :, None]
           * tables[2].norm[None, None, :])
    assert float((mean * vol).sum()) == pytest.approx(mask.sum(), rel=1e-5)


def test_coarse_crop_is_analysed_as_is_and_flagged():
    ph = phantoms.make("sphere", radius_nm=320.0, voxel_nm=32.0, margin_nm=160.0)
    grid = to_working_grid(ph.cells, ph.ecs, ph.voxel_size_nm)
    assert grid.coarse and grid.voxel_size_nm == (32.0, 32.0, 32.0)
    assert grid.cells is ph.cells
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    assert res.stats["coarse_flag"] is True and res.stats["voxel_nm"] == 32.0
    # Analysed at its own 32 nm, the blur is 1.5 of those voxels (48 nm), so the reference is the
    # 320 nm ball blurred by 48 nm (exact, smoothed_surface.radial_reference). At R / voxel = 10
    # this is the 16 nm pipeline's 160 nm sphere in voxel units, where the published median lies
    # within the 4 % (+-2.5 % from sub-voxel placement plus 1.5 % of estimator bias).
    reference = ss.radial_reference("sphere", 320.0, sigma_nm=48.0)
    assert res.stats["abs_curvature_p50_nm-1"] == pytest.approx(reference, rel=0.04)


# --------------------------------------------------------------------------------------------
# Patch


@pytest.mark.parametrize("contact_nm", [0.0, -240.0])
def test_ecs_facing_fraction_matches_the_designed_area(contact_nm):
    # A 480 nm ball pressed into another cell: by Archimedes the ECS-facing share of its area is
    # (R - c) / (2 R), 0.5 and 0.75 here. The patch rule (ECS within one voxel, two rings of
    # dilation) extends the patch past the contact line by a band of ~2 voxels, an excess of about
    # band / (2 R) ~ 3-4 percentage points at R = 480 nm; the issue allows 5.
    ph = phantoms.make("sphere_contact", radius_nm=480.0, contact_nm=contact_nm, voxel_nm=16.0)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    assert res.cell_id == 1
    frac = res.stats["ecs_facing_frac"]
    print(f"contact {contact_nm}: ECS-facing {frac:.3f}, designed {ph.truth['ecs_area_frac']:.3f}")
    assert abs(frac - ph.truth["ecs_area_frac"]) <= 0.05
    # The ball touches no volume face: nothing is trimmed, all patch faces keep curvature.
    assert np.array_equal(res.curvature_kept, res.patch)


#: A triangle strip of 8 vertices: faces (i, i+1, i+2), so the edges join i to i+1 and i+2.
STRIP_FACES = np.array([[i, i + 1, i + 2] for i in range(6)])


def test_dilation_grows_the_set_ring_by_ring_along_the_edges():
    # By hand on the strip: from vertex 0, one ring reaches 1 and 2; two rings reach 3 and 4.
    start = np.zeros(8, bool)
    start[0] = True
    assert np.flatnonzero(dilate_on_mesh(start, STRIP_FACES, 0)).tolist() == [0]
    assert np.flatnonzero(dilate_on_mesh(start, STRIP_FACES, 1)).tolist() == [0, 1, 2]
    assert np.flatnonzero(dilate_on_mesh(start, STRIP_FACES, 2)).tolist() == [0, 1, 2, 3, 4]
    # A single-vertex dropout (vertex 4 of an otherwise facing run) is closed by one ring.
    run = np.ones(8, bool)
    run[4] = False
    assert dilate_on_mesh(run, STRIP_FACES, 1).all()


def test_a_patch_face_needs_half_of_its_vertices():
    # Faces (0,1,2), (1,2,3), ...: with vertices 0 and 1 set, the first face holds 2 of 3, the
    # second 1 of 3, the rest none. SPEC's 50 % takes 2 of 3; 1/3 would take one; all three, none.
    mask = np.zeros(8, bool)
    mask[[0, 1]] = True
    assert faces_with_fraction(mask, STRIP_FACES, 0.5).tolist() == [True] + [False] * 5
    assert faces_with_fraction(mask, STRIP_FACES, 1 / 3).tolist() == [True, True] + [False] * 4
    assert not faces_with_fraction(mask, STRIP_FACES, 1.0).any()


def test_ecs_facing_is_an_ecs_voxel_centre_within_one_voxel_in_the_max_norm():
    # One ECS voxel, index (2, 2, 2) of a 16 nm grid whose voxel 0 has its corner at the origin:
    # its centre is at (40, 40, 40) nm. Within one voxel edge on every axis (max-norm, the edge
    # itself included) a vertex faces it; a hair beyond, on any axis, it does not.
    ecs = np.zeros((5, 5, 5), bool)
    ecs[2, 2, 2] = True
    points = np.array([[40.0, 40.0, 40.0],          # at the centre
                       [56.0, 56.0, 24.0],          # one edge away on all three axes (a corner)
                       [56.5, 40.0, 40.0],          # beyond by half a nm on z
                       [40.0, 23.0, 40.0],          # beyond on y
                       [48.0, 48.0, 48.0]])         # on the voxel's own corner
    facing = ecs_facing_vertices(points, ecs, (16.0, 16.0, 16.0), (0.0, 0.0, 0.0))
    assert facing.tolist() == [True, True, False, False, True]
    # The radius is in voxels: two voxels reach the half-nm-beyond point too.
    assert ecs_facing_vertices(points, ecs, (16.0,) * 3, (0.0,) * 3, radius_vox=2)[2]


def test_the_pipelines_patch_is_the_three_rules_applied_in_turn():
    """The analysed patch is exactly: raw ECS-facing vertices, dilated by two rings, faces with
    two of three vertices set, minus faces within two voxels of a volume face. Each step is
    checked by hand above; here, that analyze_crop applies all of them (leaving one out changes
    the patch of this crop)."""
    ph = phantoms.make("sphere_contact", radius_nm=480.0, contact_nm=-240.0, voxel_nm=16.0)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    raw = ecs_facing_vertices(res.vertices_nm, ph.ecs, ph.voxel_size_nm, ph.offset_nm)
    d_wall = wall_distance_nm(res.vertices_nm, ph.offset_nm, np.asarray(ph.shape) * 16.0)
    away = d_wall[res.faces].min(axis=1) > 32.0
    spec = faces_with_fraction(dilate_on_mesh(raw, res.faces, 2), res.faces, 0.5) & away
    assert np.array_equal(res.patch, spec)
    undilated = faces_with_fraction(raw, res.faces, 0.5) & away
    one_of_three = faces_with_fraction(dilate_on_mesh(raw, res.faces, 2), res.faces, 1 / 3) & away
    assert (spec != undilated).sum() > 0 and (spec != one_of_three).sum() > 0


def test_faces_near_the_volume_faces_are_trimmed_as_spec_says():
    ph = phantoms.make("slabs", gap_nm=64.0, thickness_nm=320.0, width_nm=640.0, voxel_nm=16.0)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    extent = np.asarray(ph.shape) * 16.0
    d_wall = wall_distance_nm(res.vertices_nm, ph.offset_nm, extent)
    face_wall = d_wall[res.faces].min(axis=1)  # the face's vertex nearest to a volume face
    # Untrimmed, the ECS-facing rule also takes faces at the crop's side faces (the caps and
    # the rim of the top membrane): the trim must have removed them.
    facing = dilate_on_mesh(ecs_facing_vertices(res.vertices_nm, ph.ecs, 16.0, ph.offset_nm),
                            res.faces, 2)
    untrimmed = faces_with_fraction(facing, res.faces, 0.5)
    assert (untrimmed & (face_wall <= 32.0)).sum() > 0
    # Patch: no face with a vertex within two voxels (32 nm) of a volume face.
    assert face_wall[res.patch].min() > 32.0
    assert np.array_equal(res.patch, untrimmed & (face_wall > 32.0))
    # Curvature and protrusion: no kept face with a vertex within sigma_d = 60 nm ...
    assert face_wall[res.curvature_kept].min() > 60.0
    assert np.array_equal(res.curvature_kept, res.patch & (face_wall > 60.0))
    # ... while the geometry figures use the untrimmed patch, which holds the 32-60 nm band.
    band = res.patch & (face_wall <= 60.0)
    assert band.sum() > 0
    assert res.stats["patch_faces"] == int(res.patch.sum())
    assert res.stats["ecs_facing_frac"] == pytest.approx(res.patch.sum() / len(res.faces))


def test_the_robust_channel_does_not_pool_the_cap_band_into_kept_vertices():
    """A flat membrane running into the crop's faces (true H = 0). Its surface bends into the
    marching-cubes cap within about 2 sigma of the faces, which the sigma_d = 60 nm trim removes
    from the published channel. The robust channel pools a ball of about 66 nm, so a kept vertex
    at 70 nm used to average the bend in (mean H +0.0029 /nm at 70-80 nm, measured, three times
    the reading guide's 'flat'); pooling only kept vertices leaves it below half of 'flat'
    (measured 0.00015 /nm)."""
    ph = phantoms.make("slabs", lone=True, gap_nm=320.0, thickness_nm=480.0, width_nm=1600.0,
                       voxel_nm=8.0)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    kept = np.unique(res.faces[res.curvature_kept])
    extent = np.asarray(ph.cells.shape) * np.asarray(ph.voxel_size_nm)
    d_wall = wall_distance_nm(res.vertices_nm[kept], ph.offset_nm, extent)
    band = (d_wall > 60.0) & (d_wall <= 100.0)
    assert band.sum() > 100
    h_band = np.abs(res.curvature_robust[kept][band])
    print(f"\nflat slab, kept vertices 60-100 nm from the faces: mean |robust H| "
          f"{h_band.mean():.5f} /nm, 1-ring {np.abs(res.curvature[kept][band]).mean():.5f} /nm")
    assert h_band.mean() < 0.0005


# --------------------------------------------------------------------------------------------
# Errors and the per-crop row


@pytest.mark.parametrize(
    "cells, ecs, vox, message",
    [
        (np.zeros((4, 4)), np.zeros((4, 4), bool), 16.0, "3-D"),
        (np.ones((4, 4, 4), np.uint8), np.zeros((4, 4, 5), bool), 16.0, "must match"),
        (np.ones((4, 4, 4), float), np.zeros((4, 4, 4), bool), 16.0, "integer ids"),
        (np.zeros((6, 6, 6), np.uint8), np.ones((6, 6, 6), bool), 16.0, "no cell"),
        (np.ones((6, 6, 6), np.uint8), np.zeros((6, 6, 6), bool), 16.0, "no cell touches the ECS"),
        (np.ones((6, 6, 6), np.uint8), np.zeros((6, 6, 6), bool), (16.0, -1.0, 16.0),
         "voxel_size_nm"),
        (np.full((6, 6, 6), 2**63 + 5, np.uint64), np.zeros((6, 6, 6), bool), 16.0,
         r"an id of 2\^63 or more"),
    ],
)
def test_bad_input_raises_analysis_error(cells, ecs, vox, message):
    with pytest.raises(AnalysisError, match=message):
        analyze_crop(cells, ecs, vox)


def test_named_cell_must_exist_and_touch_the_ecs():
    cells = np.zeros((10, 10, 10), np.uint8)
    cells[2:8, 2:8, 2:8] = 1
    cells[4:6, 4:6, 4:6] = 2  # inside cell 1: no ECS contact
    ecs = cells == 0
    with pytest.raises(AnalysisError, match="cell 5 is not in the crop"):
        analyze_crop(cells, ecs, 16.0, cell_id=5)
    with pytest.raises(AnalysisError, match="cell 2 has no face in contact with the ECS"):
        analyze_crop(cells, ecs, 16.0, cell_id=2)


def test_stats_hold_every_published_column_and_the_extras():
    with PUBLISHED.open(newline="") as fh:
        header = next(csv.reader(fh))
    ph = phantoms.make("sphere_above_slab", voxel_nm=16.0)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    missing = [c for c in header if c not in CATALOG_COLUMNS and c not in res.stats]
    assert not missing
    extras = ["cell_id", "total_faces", "ecs_facing_frac", "gap_faces", "gap_clim_lo_nm",
              "gap_clim_hi_nm", "native_voxel_nm", "coarse_flag", "n_cells",
              "curvature_robust_p10_nm-1", "curvature_robust_p50_nm-1",
              "curvature_robust_p90_nm-1", "abs_curvature_robust_p50_nm-1",
              "abs_curvature_robust_p90_nm-1", "frac_convex_robust", "frac_concave_robust"]
    assert not [c for c in extras if c not in res.stats]
    s = res.stats
    # ecs_frac is the ECS volume fraction, not the ECS-facing fraction (SPEC 10).
    assert s["ecs_frac"] == pytest.approx(ph.ecs.mean())
    assert s["n_cells"] == 2 and s["total_faces"] == len(res.faces)
    assert s["frac_convex"] + s["frac_concave"] == pytest.approx(1.0, abs=1e-9)
    assert s["n_curvature_kept"] == s["n_deviation_kept"]
    # The study's colour range: from 0, and never below its 120 nm floor (sitegen.analysis.
    # summary, "Adaptive gap colour range").
    assert s["gap_clim_lo_nm"] == 0.0 and s["gap_clim_hi_nm"] >= 120.0
    # A ball: convex almost everywhere.
    assert s["frac_convex"] > 0.99


@pytest.mark.parametrize("dtype,value,message", [
    (np.int32, -5, "the 'cell' labels hold a negative id (-5); ids are 0 (no cell) or positive"),
    (np.uint64, 2**63, "the 'cell' labels hold an id of 2^63 or more (9223372036854775808)"),
])
def test_ids_the_analysis_cannot_hold_are_named(dtype, value, message):
    """Negative ids, and ids beyond a signed 64-bit integer, are refused before any work, in
    words that name the class the reader's messages name."""
    import re

    from sitegen.analysis import analyze_crop
    from sitegen.errors import AnalysisError

    cells = np.zeros((8, 8, 8), dtype)
    cells[2:6, 2:6, 2:6] = 1
    cells[0, 0, 0] = value
    with pytest.raises(AnalysisError, match=re.escape(message)):
        analyze_crop(cells, cells == 0, (16.0, 16.0, 16.0))
