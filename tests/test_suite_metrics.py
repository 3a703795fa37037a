"""The wider metric suite (SPEC section 2) on shapes whose answer is known exactly.

Every expected number is either an analytic answer (slab gaps, box areas, the 3/2 face-area
factor of a digitised sphere) or an independent brute-force computation on a small volume.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sitegen.analysis.suite import (PERCENTILES, SuiteParams, ecs_width, nearest_cell, suite_rows,
                                    surface_to_volume, volume_fraction, voronoi_gap)


def slabs(n_gap: int, *, depth: int = 6, side: int = 12, vox=(8.0, 8.0, 8.0)):
    """Two slab cells (ids 1 and 2) with ``n_gap`` ECS voxels between them along x."""
    cells = np.zeros((side, side, 2 * depth + n_gap), np.uint32)
    cells[:, :, :depth] = 1
    cells[:, :, depth + n_gap:] = 2
    return cells, cells == 0, vox


# ---------------------------------------------------------------------------------------------
# ECS width and Voronoi gap on two slabs


@pytest.mark.parametrize("n_gap", [2, 3, 4, 7])
def test_slab_gap_is_the_distance_between_voxel_centres(n_gap):
    # Every boundary face of two flat membranes with n ECS voxels between them reads (n + 1) s:
    # the width of each side is the distance to its cell's last voxel centre.
    cells, ecs, vox = slabs(n_gap)
    row = voronoi_gap(cells, ecs, vox)
    expected = (n_gap + 1) * 8.0
    assert row["n_boundary_faces"] == 12 * 12  # one face per (z, y) column
    assert row["gap_min_nm"] == pytest.approx(expected, abs=1e-9)
    assert row["gap_mean_nm"] == pytest.approx(expected, abs=1e-9)
    assert row["gap_std_nm"] == pytest.approx(0.0, abs=1e-9)
    for q in PERCENTILES:
        assert row[f"percentiles_nm_p{q}"] == pytest.approx(expected, abs=1e-9)
    for t in SuiteParams().contact_thresholds_nm:
        assert row[f"contact_fractions_p{t:g}"] == (1.0 if expected < t else 0.0)


def test_gap_floor_is_three_voxels_and_a_single_voxel_gap_has_no_face():
    row = voronoi_gap(*slabs(2))
    assert row["gap_min_nm"] == pytest.approx(24.0)      # SPEC: 24 nm at 8 nm
    row = voronoi_gap(*slabs(1))
    assert row["n_boundary_faces"] == 0
    assert math.isnan(row["gap_min_nm"]) and math.isnan(row["percentiles_nm_p50"])


def test_slab_width_percentiles_match_the_explicit_list():
    n_gap, vox = 7, (8.0, 8.0, 8.0)
    cells, ecs, _ = slabs(n_gap)
    row = ecs_width(ecs, vox)
    # Independent: voxel i of the gap (1..n) is min(i, n + 1 - i) voxels from a cell.
    per_column = np.array([min(i, n_gap + 1 - i) * 8.0 for i in range(1, n_gap + 1)])
    values = np.tile(per_column, 12 * 12)
    assert row["n_ecs_voxels"] == values.size
    for q in PERCENTILES:
        assert row[f"full_percentiles_nm_p{q}"] == pytest.approx(np.percentile(values, q))
    assert row["narrow_fraction"] == 1.0
    assert row["narrow_mean_nm"] == pytest.approx(values.mean())
    assert row["narrow_std_nm"] == pytest.approx(values.std())


def test_anisotropic_slabs_use_the_spacing_across_the_face():
    cells, ecs, _ = slabs(4, vox=(8.0, 8.0, 4.0))    # x, the gap's axis, at 4 nm
    row = voronoi_gap(cells, ecs, (8.0, 8.0, 4.0))
    assert row["percentiles_nm_p50"] == pytest.approx(5 * 4.0)
    assert row["voxel_nm"] == 8.0


def test_crop_faces_are_not_walls():
    # One cell against a crop face; ECS runs to the opposite face. The width grows up to that
    # face (the distance to the cell), instead of being cut by it.
    cells = np.zeros((10, 10, 30), np.uint32)
    cells[:, :, :5] = 1
    row = ecs_width(cells == 0, (8.0, 8.0, 8.0))
    widths = np.tile(np.arange(1, 26) * 8.0, 100)
    assert row["full_percentiles_nm_p90"] == pytest.approx(np.percentile(widths, 90))


def test_narrow_fraction_splits_at_the_threshold():
    cells = np.zeros((4, 4, 60), np.uint32)
    cells[:, :, :2] = 1
    row = ecs_width(cells == 0, (8.0, 8.0, 8.0), params=SuiteParams(narrow_width_nm=100.0))
    widths = np.arange(1, 59) * 8.0
    assert row["narrow_fraction"] == pytest.approx(np.mean(widths < 100.0))
    assert row["narrow_percentiles_nm_p50"] == pytest.approx(np.median(widths[widths < 100.0]))


def test_a_crop_without_a_wall_or_without_cells_gives_nan_not_a_crash():
    ecs = np.ones((5, 5, 5), bool)
    row = ecs_width(ecs, (8, 8, 8))
    assert row["n_ecs_voxels"] == 125 and math.isnan(row["full_percentiles_nm_p50"])
    assert math.isnan(row["narrow_fraction"])
    cells = np.zeros((5, 5, 5), np.uint32)
    gap = voronoi_gap(cells, ecs, (8, 8, 8))
    assert gap["n_boundary_faces"] == 0 and math.isnan(gap["gap_mean_nm"])
    sav = surface_to_volume(cells, ecs, (8, 8, 8))
    assert sav["n_cells_passing"] == 0 and math.isnan(sav["sa_v_ecs_per_nm"])


# ---------------------------------------------------------------------------------------------
# Brute force on small random volumes


def _random_crop(seed: int, shape=(7, 8, 9)):
    rng = np.random.default_rng(seed)
    cells = rng.choice([0, 1, 2, 3], size=shape, p=[0.55, 0.15, 0.15, 0.15]).astype(np.uint32)
    ecs = (cells == 0) & (rng.random(shape) < 0.9)   # some voxels are neither cell nor ECS
    return cells, ecs


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_nearest_cell_is_a_nearest_cell(seed):
    cells, _ = _random_crop(seed)
    vox = np.array([8.0, 6.0, 4.0])
    owner = nearest_cell(cells, vox)
    pts = np.argwhere(cells > 0) * vox
    ids = cells[cells > 0]
    for idx in itertools.product(*map(range, cells.shape)):
        d = np.linalg.norm(pts - np.asarray(idx) * vox, axis=1)
        nearest = set(ids[np.isclose(d, d.min())])
        assert owner[idx] in nearest


@pytest.mark.parametrize("shape,vox", [((64, 64, 64), (8.0, 8.0, 8.0)), ((40, 33, 57), (8.0, 6.0, 4.0))])
def test_nearest_cell_padding_changes_no_owner(shape, vox):
    """The padded feature transform (a speed measure) gives, voxel for voxel, the owner of the plain
    unpadded transform: ties between equidistant cells included, which a packed Voronoi phantom has
    in plenty on its bisector planes."""
    from scipy import ndimage

    from sitegen.phantoms import make
    size = [n * v for n, v in zip(shape, vox)]
    ph = make("packed_cells", n_cells=12, size_nm=size, voxel_nm=list(vox), seed=3)
    cells = ph.cells
    assert cells.shape == shape
    idx = ndimage.distance_transform_edt(cells == 0, sampling=vox, return_distances=False,
                                         return_indices=True)
    plain = cells[idx[0], idx[1], idx[2]]
    owner = nearest_cell(cells, vox)
    assert owner.dtype == cells.dtype
    np.testing.assert_array_equal(owner, plain)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_voronoi_gap_faces_match_a_brute_force_loop(seed):
    cells, ecs = _random_crop(seed)
    vox = np.array([8.0, 6.0, 4.0])
    owner = nearest_cell(cells, vox)
    # Width by brute force: distance to the nearest non-ECS voxel.
    walls = np.argwhere(~ecs) * vox
    width = np.zeros(cells.shape)
    for idx in np.argwhere(ecs):
        width[tuple(idx)] = np.linalg.norm(walls - idx * vox, axis=1).min()
    gaps = []
    for idx in np.argwhere(ecs):
        for axis in range(3):
            nb = idx.copy()
            nb[axis] += 1
            if nb[axis] >= cells.shape[axis] or not ecs[tuple(nb)]:
                continue
            if owner[tuple(idx)] != owner[tuple(nb)]:
                gaps.append(width[tuple(idx)] + vox[axis] + width[tuple(nb)])
    gaps = np.sort(gaps)
    row = voronoi_gap(cells, ecs, vox)
    assert row["n_boundary_faces"] == gaps.size
    assert row["gap_min_nm"] == pytest.approx(gaps.min())
    assert row["gap_mean_nm"] == pytest.approx(gaps.mean())
    assert row["percentiles_nm_p50"] == pytest.approx(np.percentile(gaps, 50))
    assert row["contact_fractions_p40"] == pytest.approx(np.mean(gaps < 40))
    w = ecs_width(ecs, vox)
    assert w["full_percentiles_nm_p75"] == pytest.approx(np.percentile(width[ecs], 75))


@pytest.mark.parametrize("seed", [0, 1])
def test_surface_to_volume_faces_match_a_brute_force_loop(seed):
    cells, ecs = _random_crop(seed)
    vox = np.array([8.0, 6.0, 4.0])
    area = {0: vox[1] * vox[2], 1: vox[0] * vox[2], 2: vox[0] * vox[1]}
    ecs_sa = cell_sa = outer_sa = 0.0
    for idx in np.argwhere(cells > 0):
        c = cells[tuple(idx)]
        for axis, step in itertools.product(range(3), (-1, 1)):
            nb = idx.copy()
            nb[axis] += step
            if not 0 <= nb[axis] < cells.shape[axis]:
                outer_sa += area[axis]
            elif cells[tuple(nb)] != c and ecs[tuple(nb)]:
                ecs_sa += area[axis]
            elif cells[tuple(nb)] not in (0, c):
                cell_sa += area[axis]
    row = surface_to_volume(cells, ecs, vox, params=SuiteParams(min_cell_volume_nm3=1.0))
    volume = np.count_nonzero(cells) * vox.prod()
    assert row["total_ecs_facing_sa_nm2"] == pytest.approx(ecs_sa)
    assert row["total_cell_cell_sa_nm2"] == pytest.approx(cell_sa)
    assert row["total_outer_sa_nm2"] == pytest.approx(outer_sa)
    assert row["sa_v_ecs_per_nm"] == pytest.approx(ecs_sa / volume)


# ---------------------------------------------------------------------------------------------
# Surface to volume and volume fraction, analytic


def test_box_cell_in_ecs_has_the_analytic_surface_to_volume():
    a, b, c = 10, 6, 4
    cells = np.zeros((a + 4, b + 4, c + 4), np.uint32)
    cells[2:2 + a, 2:2 + b, 2:2 + c] = 7
    vox = (8.0, 4.0, 2.0)
    row = surface_to_volume(cells, cells == 0, vox, params=SuiteParams(min_cell_volume_nm3=1.0))
    lz, ly, lx = a * 8.0, b * 4.0, c * 2.0
    assert row["total_ecs_facing_sa_nm2"] == pytest.approx(2 * (lz * ly + ly * lx + lz * lx))
    assert row["total_cell_volume_nm3"] == pytest.approx(lz * ly * lx)
    assert row["sa_v_ecs_per_nm"] == pytest.approx(
        2 * (lz * ly + ly * lx + lz * lx) / (lz * ly * lx))
    total_um3 = cells.size * 64.0 / 1e9
    assert row["cell_density_per_um3"] == pytest.approx(1 / total_um3)


def test_small_cells_are_left_out_and_touching_cells_share_a_cell_cell_face():
    cells = np.zeros((20, 20, 30), np.uint32)
    cells[2:12, 2:12, 2:12] = 1         # 1000 voxels at 8 nm: 5.12e5 nm^3, above the cut below
    cells[2:12, 2:12, 12:22] = 2        # touches cell 1 over a 10 x 10 face
    cells[15:17, 15:17, 25:27] = 3      # 8 voxels: below the cut
    p = SuiteParams(min_cell_volume_nm3=1e5)
    row = surface_to_volume(cells, cells == 0, (8.0, 8.0, 8.0), params=p)
    face = 64.0
    assert row["n_cells_total"] == 3 and row["n_cells_passing"] == 2
    assert row["total_cell_cell_sa_nm2"] == pytest.approx(2 * 100 * face)
    assert row["total_ecs_facing_sa_nm2"] == pytest.approx(2 * 500 * face)
    assert row["sa_v_ecs_per_nm"] == pytest.approx(1000 * face / (2000 * 512.0))


def test_digitised_sphere_area_is_three_halves_of_the_true_area():
    # Over a sphere, a voxel surface's area is the integral of |n_z| + |n_y| + |n_x|, whose mean
    # over directions is 3/2: voxel-face areas overestimate a smooth membrane by 50 %.
    # Tolerances: the z faces of a digitised ball are two per (y, x) column it holds, so their
    # area is twice a lattice-point count of a disc of r / vox = 60 voxels, off from pi r^2 by
    # well under 1 % (Gauss's circle problem; the columns near the rim whose chord holds no
    # lattice point are a ring under a voxel wide); the same for y and x, so 2 % bounds the area.
    # The volume is a lattice-point count of the ball, off by a relative R^-1.5 or so (0.2 %).
    # Measured: 1.4973 and 0.99924.
    r, vox = 480.0, 8.0
    n = int(2 * r / vox) + 6
    z, y, x = np.indices((n, n, n)) * vox
    c = (n / 2) * vox
    cells = (((z - c) ** 2 + (y - c) ** 2 + (x - c) ** 2) <= r * r).astype(np.uint32)
    row = surface_to_volume(cells, cells == 0, (vox,) * 3)
    assert row["total_ecs_facing_sa_nm2"] / (4 * math.pi * r * r) == pytest.approx(1.5, rel=0.02)
    assert row["total_cell_volume_nm3"] / (4 / 3 * math.pi * r ** 3) == pytest.approx(1, rel=0.01)


def test_volume_fraction_counts_each_voxel_once():
    cells = np.zeros((10, 10, 10), np.uint32)
    cells[:, :, :4] = 1
    ecs = np.zeros_like(cells, dtype=bool)
    ecs[:, :, 6:] = True
    row = volume_fraction(cells, ecs, (4.0, 4.0, 4.0))
    assert (row["ecs_voxels"], row["cell_voxels"], row["unlabelled_voxels"]) == (400, 400, 200)
    assert row["ecs_fraction"] == 0.4 and row["cell_fraction"] == 0.4
    assert row["total_volume_um3"] == pytest.approx(1000 * 64 / 1e9)


# ---------------------------------------------------------------------------------------------
# Native and resolution-matched rows


def test_matched_rows_bring_a_fine_crop_to_the_common_voxel():
    # 4 nm crop with 8 ECS voxels (32 nm) between two slabs: natively (8 + 1) x 4 = 36 nm,
    # matched to 8 nm the gap holds 4 voxels and reads (4 + 1) x 8 = 40 nm.
    cells, ecs, _ = slabs(8, depth=8, side=8, vox=(4.0, 4.0, 4.0))
    rows = suite_rows(cells, ecs, (4.0, 4.0, 4.0))
    assert rows["native_voronoi_gap"]["percentiles_nm_p50"] == pytest.approx(36.0)
    assert rows["matched_voronoi_gap"]["percentiles_nm_p50"] == pytest.approx(40.0)
    assert rows["matched_voronoi_gap"]["native_voxel_nm"] == 4.0
    assert rows["matched_voronoi_gap"]["analysis_voxel_nm"] == 8.0
    assert rows["native_volume_fraction"]["ecs_fraction"] == pytest.approx(
        rows["matched_volume_fraction"]["ecs_fraction"])


def test_matched_rows_of_a_crop_at_the_common_voxel_equal_its_native_rows():
    # suite_rows reuses the native rows when the matched grid is the native one; that rests on
    # the matched grid of an 8 nm crop being the crop itself, checked here on the arrays.
    from sitegen.analysis.suite import matched_grid

    cells, ecs = _random_crop(3, shape=(12, 12, 12))
    mc, me, ms, coarse = matched_grid(cells, ecs, (8.0, 8.0, 8.0))
    assert np.array_equal(mc, cells) and np.array_equal(me, ecs) and ms == (8.0, 8.0, 8.0)
    assert coarse is False
    rows = suite_rows(cells, ecs, (8.0, 8.0, 8.0))
    # The reused rows against the metrics measured afresh on the matched grid's own arrays
    # (suite_rows skips that work here, so comparing its matched rows with its native ones
    # would compare a value with its copy).
    from sitegen.analysis.suite import SuiteParams, _rows_at

    fresh = _rows_at(mc, me, np.asarray(ms, float), SuiteParams(), 1.5)
    for metric in ("volume_fraction", "ecs_width", "voronoi_gap", "sa_v"):
        matched = rows[f"matched_{metric}"]
        assert fresh[metric], metric
        for key, value in fresh[metric].items():
            assert matched[key] == pytest.approx(value, nan_ok=True), (metric, key)
        assert matched["coarse"] is False


def test_the_matched_grid_keeps_whole_voxels_only():
    # A 4 nm crop 21 voxels wide is 84 nm: ten whole 8 nm voxels (80 nm) are kept, and the
    # volume they stand for is exactly theirs.
    cells, ecs, _ = slabs(8, depth=6, side=21, vox=(4.0, 4.0, 4.0))   # x: 6 + 8 + 6 = 20 voxels
    rows = suite_rows(cells, ecs, (4.0, 4.0, 4.0))
    native, matched = rows["native_volume_fraction"], rows["matched_volume_fraction"]
    assert native["total_volume_um3"] == pytest.approx(21 * 21 * 20 * 64 / 1e9)
    assert matched["total_volume_um3"] == pytest.approx(10 * 10 * 10 * 512 / 1e9)
    assert matched["ecs_fraction"] == pytest.approx(native["ecs_fraction"])   # slabs along x


@pytest.mark.parametrize("n,a", [(77, 5.0), (66, 6.0), (100, 3.0), (64, 6.0), (33, 2.5)])
def test_a_fractional_factor_keeps_whole_matched_voxels_only(n, a):
    # 77 voxels of 5 nm are 385 nm: 48 whole 8 nm voxels (384 nm), never the 49th the
    # resampling starts beyond them (it once made the matched volume 392 nm long, 5.6 % more
    # than the crop's native volume).
    from sitegen.analysis.suite import matched_grid

    cells = np.zeros((n, 6, 6), np.uint32)
    cells[: n // 2] = 1
    mc, _, ms, coarse = matched_grid(cells, cells == 0, (a, 8.0, 8.0))
    assert not coarse and ms[0] == 8.0
    assert mc.shape[0] == math.floor(n * a / 8.0 + 1e-9)
    assert mc.shape[0] * 8.0 <= n * a
    # The half-filled axis keeps its cell share to within one matched voxel.
    assert abs(np.mean(mc != 0) - (n // 2) / n) <= 1.0 / mc.shape[0]


def test_a_coarse_crop_is_kept_and_flagged():
    cells, ecs, _ = slabs(3, vox=(16.0, 16.0, 16.0))
    rows = suite_rows(cells, ecs, (16.0, 16.0, 16.0))
    assert rows["matched_ecs_width"]["coarse"] is True
    assert rows["matched_ecs_width"]["analysis_voxel_nm"] == 16.0


def test_parameters_are_checked():
    with pytest.raises(ValueError, match="contact_thresholds_nm"):
        SuiteParams(contact_thresholds_nm=(40.0, 20.0))
    with pytest.raises(ValueError, match="narrow_width_nm"):
        SuiteParams(narrow_width_nm=0)
