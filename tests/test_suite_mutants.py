"""Behaviour of the wider suite, the roughness metric, the calibration figures and the parameter
schemas that the other tests left open (a mutation review of ``sitegen.analysis.suite``,
``roughness``, ``calibration`` and ``params``).

Every expected number is an analytic answer (voxel counts and face areas of boxes, the Lipschitz
bound of a signed distance, the Gaussian attenuation law), a value a docstring or the schema
states, or an independent computation (a brute-force loop, the public API on the same input).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sitegen.analysis import calibration as C
from sitegen.analysis import roughness as R
from sitegen.analysis.params import Params
from sitegen.analysis.suite import (SuiteParams, ecs_width, matched_grid, nearest_cell,
                                    suite_rows, surface_to_volume, volume_fraction, voronoi_gap)
from sitegen.errors import AnalysisError
from sitegen.phantoms import make

from test_suite_metrics import _random_crop, slabs

P = SuiteParams()


# ---------------------------------------------------------------------------------------------
# Params (SPEC section 1): defaults and the ranges __post_init__ states


def test_the_pipeline_defaults_its_docstring_lists():
    """analyze_crop's docstring: 'threshold 0.5, ..., pad 4 voxels, ... robust curvature over 4
    rings' (test_config checks the others)."""
    p = Params()
    assert p.downsample_threshold == 0.5
    assert p.bbox_pad_vox == 4
    assert p.robust_rings == 4


@pytest.mark.parametrize("name", ["working_voxel_nm", "surface_sigma_vox", "calibration_radius_nm",
                                  "protrusion_sigma_nm", "protrusion_lambda"])
@pytest.mark.parametrize("value", [0.0, -0.5])
def test_params_refuse_a_non_positive_length_or_step(name, value):
    with pytest.raises(ValueError, match=f"^{name} must be a finite number > 0"):
        Params(**{name: value})


@pytest.mark.parametrize("name", ["downsample_threshold", "patch_face_vertex_frac"])
def test_fractions_lie_in_the_half_open_unit_interval(name):
    """(0, 1]: 1 is allowed (a block or face wholly inside), 0 is not, and the error names the
    field."""
    assert getattr(Params(**{name: 1.0}), name) == 1.0
    with pytest.raises(ValueError, match=rf"^{name} must lie in \(0, 1\], got 0\.0"):
        Params(**{name: 0.0})


def test_surface_level_excludes_both_ends():
    with pytest.raises(ValueError, match=r"^surface_level must lie in \(0, 1\), got 0\.0"):
        Params(surface_level=0.0)
    assert Params(surface_level=0.999).surface_level == 0.999


def test_protrusion_lambda_is_allowed_up_to_one_and_no_further():
    """'1 moves each vertex onto its neighbours' mean' (allowed); beyond 1 the step overshoots."""
    assert Params(protrusion_lambda=1.0).protrusion_lambda == 1.0
    with pytest.raises(ValueError, match=r"^protrusion_lambda must lie in \(0, 1\], got 1\.5"):
        Params(protrusion_lambda=1.5)


def test_the_calibration_sphere_may_be_exactly_four_working_voxels():
    """'at least 4 working voxels': 64 nm at 16 nm and 32 nm at 8 nm are allowed."""
    assert Params(calibration_radius_nm=64.0).calibration_radius_nm == 64.0
    assert Params(working_voxel_nm=8.0, calibration_radius_nm=32.0).calibration_radius_nm == 32.0
    with pytest.raises(ValueError, match="calibration_radius_nm must be at least 4 working voxels"):
        Params(working_voxel_nm=8.0, calibration_radius_nm=31.9)


def test_a_negative_cap_trim_is_refused():
    with pytest.raises(ValueError, match=r"^cap_trim_vox must be a finite number >= 0, got -1\.0"):
        Params(cap_trim_vox=-1.0)
    assert Params(cap_trim_vox=0.0).cap_trim_vox == 0.0


# ---------------------------------------------------------------------------------------------
# SuiteParams


@pytest.mark.parametrize("name", ["matched_voxel_nm", "narrow_width_nm", "min_cell_volume_nm3",
                                  "protrusion_smoothing_nm", "protrusion_amplitude_nm",
                                  "protrusion_radius_nm", "flat_curvature_per_nm"])
def test_suite_params_refuse_zero(name):
    with pytest.raises(ValueError, match=f"^{name} must be a finite number > 0, got 0"):
        SuiteParams(**{name: 0})


def test_a_zero_curvature_trim_is_allowed():
    """'>= 0': a trim of 0 reads the curvature on all the membrane."""
    assert SuiteParams(curvature_face_trim_nm=0.0).curvature_face_trim_nm == 0.0


@pytest.mark.parametrize("name", ["contact_thresholds_nm", "roughness_scales_nm"])
@pytest.mark.parametrize("values", [(), (20.0, 20.0, 40.0), (40.0, float("inf"))])
def test_scale_lists_must_be_non_empty_strictly_increasing_and_finite(name, values):
    with pytest.raises(ValueError, match=f"^{name} must be positive and increasing, each finite"):
        SuiteParams(**{name: values})


def test_scale_lists_are_stored_as_tuples_of_floats():
    """A list given (as a caller may) is kept as a tuple of floats: the frozen parameters stay
    hashable and compare equal to the same values given as a tuple."""
    p = SuiteParams(contact_thresholds_nm=[20, 40], roughness_scales_nm=[30, 60])
    assert p.contact_thresholds_nm == (20.0, 40.0) and type(p.contact_thresholds_nm) is tuple
    assert p.roughness_scales_nm == (30.0, 60.0) and type(p.roughness_scales_nm) is tuple
    assert hash(p) == hash(SuiteParams(contact_thresholds_nm=(20.0, 40.0),
                                       roughness_scales_nm=(30.0, 60.0)))


# ---------------------------------------------------------------------------------------------
# Input checks of the suite's metrics


def test_bad_voxel_sizes_and_mismatched_masks_are_analysis_errors():
    cells = np.zeros((4, 4, 4), np.uint32)
    ecs = cells == 0
    with pytest.raises(AnalysisError, match="voxel_size_nm must be three positive numbers"):
        volume_fraction(cells, ecs, (8.0, 0.0, 8.0))
    with pytest.raises(AnalysisError, match="voxel_size_nm must be three positive numbers"):
        volume_fraction(cells, ecs, (8.0, 8.0))
    with pytest.raises(AnalysisError, match="cells and ecs must be 3-D arrays of one shape"):
        volume_fraction(cells, ecs[:, :, :3], (8.0, 8.0, 8.0))


# ---------------------------------------------------------------------------------------------
# Volume fraction and surface to volume with overlapping labels


def test_a_voxel_both_cell_and_ecs_counts_as_ecs_only():
    """'the cell fraction: voxels labelled as a cell (and not ECS)'; the volumes are the counts
    times the voxel volume."""
    cells = np.zeros((10, 10, 10), np.uint32)
    cells[:, :, :5] = 3                     # 500 cell voxels
    ecs = cells == 0                        # 500 ECS voxels
    ecs[:2, :, 4] = True                    # 20 of the cell's voxels are also ECS
    row = volume_fraction(cells, ecs, (4.0, 4.0, 4.0))
    assert (row["ecs_voxels"], row["cell_voxels"], row["unlabelled_voxels"]) == (520, 480, 0)
    assert row["cell_fraction"] == pytest.approx(0.48)
    assert row["ecs_volume_um3"] == pytest.approx(520 * 64 / 1e9)
    assert row["cell_volume_um3"] == pytest.approx(480 * 64 / 1e9)


def test_an_ecs_voxel_of_the_same_cell_is_no_ecs_facing_face():
    """'faces against an ECS voxel not of the same cell': a voxel inside a box cell that is also
    marked ECS adds no ECS-facing area; the box's own surface is all there is."""
    a, b, c = 10, 6, 4
    cells = np.zeros((a + 4, b + 4, c + 4), np.uint32)
    cells[2:2 + a, 2:2 + b, 2:2 + c] = 7
    ecs = cells == 0
    ecs[6, 5, 4] = True                     # inside the box, labelled 7 as well
    vox = (8.0, 4.0, 2.0)
    row = surface_to_volume(cells, ecs, vox, params=SuiteParams(min_cell_volume_nm3=1.0))
    lz, ly, lx = a * 8.0, b * 4.0, c * 2.0
    assert row["total_ecs_facing_sa_nm2"] == pytest.approx(2 * (lz * ly + ly * lx + lz * lx))


def test_only_cells_of_at_least_the_minimum_volume_count_in_every_sa_v_column():
    """A cell of exactly the cut passes ('at least'); two small cells, touching each other and a
    crop face, add nothing to the cell-cell or outer areas or the density."""
    cells = np.zeros((20, 20, 30), np.uint32)
    cells[0:10, 2:12, 2:12] = 1             # 1000 voxels on the z = 0 face
    cells[0:2, 15:17, 25:27] = 3            # 8 voxels on the z = 0 face ...
    cells[2:4, 15:17, 25:27] = 4            # ... touching cell 3 over 4 faces
    face, voxel = 64.0, 512.0
    p = SuiteParams(min_cell_volume_nm3=1000 * voxel)
    row = surface_to_volume(cells, cells == 0, (8.0, 8.0, 8.0), params=p)
    assert row["n_cells_total"] == 3 and row["n_cells_passing"] == 1
    assert row["total_cell_volume_nm3"] == pytest.approx(1000 * voxel)
    assert row["total_outer_sa_nm2"] == pytest.approx(100 * face)
    assert row["total_cell_cell_sa_nm2"] == 0.0
    assert row["total_ecs_facing_sa_nm2"] == pytest.approx(500 * face)   # five 10 x 10 sides
    assert row["cell_density_per_um3"] == pytest.approx(1 / (cells.size * voxel / 1e9))


# ---------------------------------------------------------------------------------------------
# ECS width and Voronoi gap


def test_narrow_voxels_are_those_strictly_below_the_threshold():
    """w < narrow_width_nm: with the threshold on a width that occurs (96 nm = 12 voxels) that
    width is not narrow; the narrow mean and SD are those of the narrow widths alone."""
    cells = np.zeros((4, 4, 60), np.uint32)
    cells[:, :, :2] = 1
    row = ecs_width(cells == 0, (8.0, 8.0, 8.0), params=SuiteParams(narrow_width_nm=96.0))
    widths = np.arange(1, 59) * 8.0                  # one per column, 16 columns
    narrow = widths[widths < 96.0]                   # 8 .. 88 nm: 11 values
    assert row["n_narrow_voxels"] == 16 * 11
    assert row["narrow_fraction"] == pytest.approx(11 / 58)
    assert row["narrow_mean_nm"] == pytest.approx(narrow.mean())
    assert row["narrow_std_nm"] == pytest.approx(narrow.std())
    assert row["narrow_percentiles_nm_p90"] == pytest.approx(np.percentile(narrow, 90))


@pytest.mark.parametrize("seed", [0, 1])
def test_gap_sd_is_the_population_sd_of_a_brute_force_list(seed):
    """gap_std_nm: SD with ddof 0 (schema and module docstring) over every boundary face; the
    faces listed by a brute-force loop, widths by brute force too."""
    cells, ecs = _random_crop(seed)
    vox = np.array([8.0, 6.0, 4.0])
    owner = nearest_cell(cells, vox)
    walls = np.argwhere(~ecs) * vox
    width = np.zeros(cells.shape)
    for idx in np.argwhere(ecs):
        width[tuple(idx)] = np.linalg.norm(walls - idx * vox, axis=1).min()
    gaps = []
    for idx in np.argwhere(ecs):
        for axis in range(3):
            nb = idx.copy()
            nb[axis] += 1
            if nb[axis] < cells.shape[axis] and ecs[tuple(nb)] and owner[tuple(idx)] != owner[tuple(nb)]:
                gaps.append(width[tuple(idx)] + vox[axis] + width[tuple(nb)])
    row = voronoi_gap(cells, ecs, vox)
    assert len(gaps) > 10
    assert row["gap_std_nm"] == pytest.approx(np.std(gaps))
    for q in (10, 25, 75, 90):
        assert row[f"percentiles_nm_p{q}"] == pytest.approx(np.percentile(gaps, q))


def test_nearest_cell_of_a_crop_without_cells_is_zero_everywhere():
    """'0 when no cell exists', in the crop's own dtype."""
    cells = np.zeros((3, 4, 5), np.uint16)
    owner = nearest_cell(cells, (8.0, 8.0, 8.0))
    assert owner.dtype == np.uint16 and owner.shape == cells.shape and not owner.any()


def test_a_crop_ecs_throughout_has_no_gap_even_where_cells_are_labelled():
    """An all-ECS crop has no w (NaN), so its faces have no gap: none is counted, every
    statistic is NaN, even when cell labels lie under the ECS."""
    cells = np.zeros((6, 6, 6), np.uint32)
    cells[:, :, :2] = 1
    cells[:, :, 4:] = 2
    row = voronoi_gap(cells, np.ones(cells.shape, bool), (8.0, 8.0, 8.0))
    assert row["n_boundary_faces"] == 0
    assert math.isnan(row["gap_mean_nm"]) and math.isnan(row["contact_fractions_p40"])


# ---------------------------------------------------------------------------------------------
# The matched grid


def test_the_last_whole_matched_voxel_includes_the_native_voxel_straddling_its_far_edge():
    """77 voxels of 5 nm: the 48th matched voxel, [376, 384) nm, takes 4 nm from native voxel 75
    ([375, 380)) and 4 nm from native voxel 76 ([380, 385)). Only voxel 76 is ECS: the block
    mean is 0.5, inside at the inclusive threshold. Without voxel 76 it would read 0."""
    cells = np.ones((77, 4, 4), np.uint32)
    ecs = np.zeros(cells.shape, bool)
    ecs[76] = True
    cells[76] = 0
    _, me, ms, _ = matched_grid(cells, ecs, (5.0, 8.0, 8.0))
    assert me.shape[0] == 48 and ms[0] == 8.0
    assert me[47].all() and not me[:47].any()


def test_a_whole_number_of_matched_voxels_is_kept_despite_float_rounding():
    """90 x 5.6 nm = 504 nm = 63 matched voxels exactly (90 * 5.6 / 8 is 62.999... in floats)."""
    cells = np.zeros((90, 4, 4), np.uint32)
    cells[:45] = 1
    mc, _, ms, _ = matched_grid(cells, cells == 0, (5.6, 8.0, 8.0))
    assert mc.shape[0] == 63 and ms[0] == 8.0


# ---------------------------------------------------------------------------------------------
# suite_rows


def test_suite_rows_have_exactly_the_schemas_columns():
    """Each row's keys are its table's columns in sitegen.schema (less the catalog labels):
    the study's percentile columns p10 .. p90, and the matched rows' native_voxel_nm,
    analysis_voxel_nm and coarse, which the native rows do not carry, also when the matched
    rows are the native ones (an 8 nm crop). Every row carries voxel_nm, the topology rows
    too (they once lacked it, and their stored table had no such column)."""
    from sitegen.schema import SUITE_COLUMNS

    labels = {"crop", "tissue", "prep", "region_group"}
    for vox in ((8.0, 8.0, 8.0), (4.0, 4.0, 4.0)):
        cells, ecs, _ = slabs(8, depth=8, side=8, vox=vox)
        rows = suite_rows(cells, ecs, vox)
        assert set(rows) == set(SUITE_COLUMNS)
        for name, row in rows.items():
            assert set(row) == set(SUITE_COLUMNS[name]) - labels, (vox, name)
            # The grid it was measured on: the matched grid is 8 nm (a coarser crop its own).
            on = vox[0] if name.startswith("native_") else max(vox[0], 8.0)
            assert row["voxel_nm"] == on, (vox, name)


def test_the_matched_rows_use_the_callers_parameters():
    """The matched 8 nm grid of a 4 nm slab pair has a 40 nm gap (test_suite_metrics): with a
    single contact threshold of 50 nm every face is a contact, in both scopes, and the default
    thresholds' columns are absent."""
    cells, ecs, _ = slabs(8, depth=8, side=8, vox=(4.0, 4.0, 4.0))
    rows = suite_rows(cells, ecs, (4.0, 4.0, 4.0),
                      params=SuiteParams(contact_thresholds_nm=(50.0,)))
    for scope in ("native", "matched"):
        row = rows[f"{scope}_voronoi_gap"]
        assert row["contact_fractions_p50"] == 1.0
        assert "contact_fractions_p40" not in row


def test_suite_rows_surface_the_roughness_with_the_given_sigma():
    """suite_rows(surface_sigma_vox=2.5) reaches the topology row: the 24 nm ripple of 480 nm
    then reads the Gaussian attenuation's 30 nm roughness for a 20 nm surface blur,
    24 (exp(-k 20^2) - exp(-k 30^2)) / sqrt(2), k = 2 pi^2 / 480^2 (0.69 nm; 1.05 nm at 12 nm),
    within the 8 % of test_suite_roughness."""
    ph = make("wavy_slab", amplitude_nm=24, wavelength_nm=480, thickness_nm=320, width_nm=960,
              above_nm=480, voxel_nm=8)
    rows = suite_rows(ph.cells, ph.ecs, (8.0, 8.0, 8.0), surface_sigma_vox=2.5)
    k = 2 * np.pi**2 / 480.0**2
    predicted = 24.0 * (np.exp(-k * 20.0**2) - np.exp(-k * 30.0**2)) / np.sqrt(2)
    for scope in ("native", "matched"):
        assert rows[f"{scope}_topology"]["roughness_rms_nm_p30"] == pytest.approx(predicted,
                                                                                  rel=0.08)


# ---------------------------------------------------------------------------------------------
# Roughness: cells, ids and scales


def _two_balls(ids=(3, 7)):
    shape = (70, 90, 60)
    z, y, x = np.ogrid[:shape[0], :shape[1], :shape[2]]
    cells = np.zeros(shape, np.int64)
    cells[(z - 30.3) ** 2 + (y - 25.6) ** 2 + (x - 30.2) ** 2 <= 18.0 ** 2] = ids[0]
    cells[(z - 38.1) ** 2 + (y - 63.4) ** 2 + (x - 29.7) ** 2 <= 17.5 ** 2] = ids[1]
    return cells


def test_large_cell_ids_give_the_same_row_as_small_ones():
    """Ids above the crop's voxel count take the other bounding-box path: the row of a crop is
    that of the same crop relabelled 1 and 2."""
    small = _two_balls((1, 2))
    large = _two_balls((10**7 + 5, 3 * 10**9))
    a = R.membrane_topology(small, small == 0, (8, 8, 8), P)
    b = R.membrane_topology(large, large == 0, (8, 8, 8), P)
    assert a["n_cells_considered"] == b["n_cells_considered"] == 2
    assert a["n_cells_included"] == 2
    for key, value in a.items():
        assert b[key] == pytest.approx(value, rel=1e-12, nan_ok=True), key


def test_a_cell_that_vanishes_at_a_scale_leaves_the_other_cells_reading_of_it():
    """A 144 nm cube vanishes at 120 nm (test_suite_roughness); beside a 280 nm ball that does
    not, the crop's 120 nm roughness is the ball's alone (the cube is left out, not a NaN that
    spoils the crop, nor a zero-weight area that dilutes it); at 30 nm both count."""
    shape = (100, 100, 160)
    z, y, x = np.ogrid[:shape[0], :shape[1], :shape[2]]
    ball = np.zeros(shape, np.uint32)
    ball[(z - 50.2) ** 2 + (y - 49.7) ** 2 + (x - 110.4) ** 2 <= 35.0 ** 2] = 2
    both = ball.copy()
    both[41:59, 41:59, 21:39] = 1
    p = SuiteParams(min_cell_volume_nm3=1.0)
    alone = R.membrane_topology(ball, ball == 0, (8, 8, 8), p)
    row = R.membrane_topology(both, both == 0, (8, 8, 8), p)
    assert row["n_cells_included"] == 2 and alone["n_cells_included"] == 1
    assert math.isfinite(alone["roughness_rms_nm_p120"])
    assert row["roughness_rms_nm_p120"] == pytest.approx(alone["roughness_rms_nm_p120"],
                                                         rel=1e-9)
    assert row["roughness_rms_nm_p30"] != pytest.approx(alone["roughness_rms_nm_p30"], rel=1e-3)


def test_a_cell_of_exactly_the_minimum_volume_is_included():
    """'Every cell of at least min_cell_volume_nm3': 18^3 voxels of 512 nm^3 at a cut of just
    that volume."""
    cells = np.zeros((60, 60, 60), np.uint32)
    cells[21:39, 21:39, 21:39] = 1
    row = R.membrane_topology(cells, cells == 0, (8, 8, 8),
                              SuiteParams(min_cell_volume_nm3=18**3 * 512.0))
    assert row["n_cells_included"] == 1


def test_the_cell_volume_is_counted_with_the_anisotropic_voxel_volume():
    """18 x 18 x 36 voxels of 8 x 8 x 4 nm are 2.99e6 nm^3: below a 3e6 cut, above 2.9e6."""
    cells = np.zeros((50, 50, 80), np.uint32)
    cells[16:34, 16:34, 22:58] = 1
    vox = (8.0, 8.0, 4.0)
    volume = 18 * 18 * 36 * 256.0
    assert 2.9e6 < volume < 3.0e6
    out = R.membrane_topology(cells, cells == 0, vox, SuiteParams(min_cell_volume_nm3=3.0e6))
    inc = R.membrane_topology(cells, cells == 0, vox, SuiteParams(min_cell_volume_nm3=2.9e6))
    assert out["n_cells_included"] == 0 and inc["n_cells_included"] == 1


def test_a_large_cell_too_thin_for_a_surface_is_left_out_without_a_crash():
    """A one-voxel sheet of 100 x 100 voxels (5.1e6 nm^3, above the cut): its blurred mask peaks
    at erf(0.5 / (1.5 sqrt 2)) = 0.26 < 0.5, so it has no surface and is not included."""
    assert math.erf(0.5 / (1.5 * math.sqrt(2))) < 0.5
    cells = np.zeros((20, 110, 110), np.uint32)
    cells[10, 5:105, 5:105] = 1
    row = R.membrane_topology(cells, cells == 0, (8, 8, 8), P)
    assert row["n_cells_considered"] == 1 and row["n_cells_included"] == 0
    assert math.isnan(row["roughness_rms_nm_p30"]) and math.isnan(row["protrusion_count"])


def test_a_cell_that_fills_the_crop_at_a_scale_has_no_smoothed_surface_there():
    """A cell around a 40 nm ECS pocket: blurred at 30 nm the pocket is gone (the field never
    falls to 0.5: at its centre 1 - (2 Phi(20 / 30) - 1)^3 = 0.88), so no scale has a smoothed
    surface: the roughness is NaN, not a crash, and the pocket's membrane, seen from the cell,
    is concave throughout."""
    phi = 0.5 * (1 + math.erf((20 / 30) / math.sqrt(2)))
    assert 1 - (2 * phi - 1) ** 3 > 0.5
    cells = np.ones((30, 30, 30), np.uint32)
    cells[13:18, 13:18, 13:18] = 0
    row = R.membrane_topology(cells, cells == 0, (8, 8, 8), P)
    assert row["n_cells_included"] == 1
    assert all(math.isnan(row[f"roughness_rms_nm_p{s:g}"]) for s in P.roughness_scales_nm)
    assert math.isnan(row["protrusion_count"]) and math.isnan(row["indentation_count"])
    assert row["fraction_concave"] == 1.0


# ---------------------------------------------------------------------------------------------
# Roughness: extremes and their parameters


def test_an_extreme_must_stand_more_than_the_amplitude_above_its_ball():
    """'more than amplitude': a step of exactly the amplitude is no extreme."""
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 50.0]])
    assert list(R.local_extrema(pts, np.array([10.0, 0.0]), 10.0, 100.0)) == []
    assert list(R.local_extrema(pts, np.array([10.0, 0.0]), 9.999, 100.0)) == [0]


def test_a_tie_with_a_lower_index_in_the_ball_is_no_extreme_even_when_not_a_cube_head():
    """Ties go to the lower index, also against a point that is not the largest of its cube.
    F (index 0) and B (1) share a cube (side 100 / sqrt 3) at opposite corners; A (2), just
    across B's corner, ties with B but lies 101 nm from F; D (3) lies 80 nm below A. Checked by
    brute force over every ball: nothing is an extreme (A loses its tie with B, F stands only
    2 above B)."""
    pts = np.array([[0.5, 0.5, 0.5], [57.0, 57.0, 57.0], [59.0, 59.0, 59.0],
                    [139.0, 59.0, 59.0]])
    vals = np.array([12.0, 10.0, 10.0, -5.0])
    expected = []
    for i in range(len(pts)):
        ball = np.flatnonzero(np.linalg.norm(pts - pts[i], axis=1) <= 100.0)
        if all(vals[i] > vals[j] or (vals[i] == vals[j] and i <= j) for j in ball) \
                and vals[i] - vals[ball].min() > 10.0:
            expected.append(i)
    assert expected == []
    assert list(R.local_extrema(pts, vals, 10.0, 100.0)) == expected


def test_two_extremes_farther_apart_than_the_radius_are_both_found():
    """P and Q are 119.5 nm apart (beyond the 100 nm radius), each 20 or 15 above a low point
    60 nm away: both are extremes (the binning into cubes must not merge them)."""
    pts = np.array([[0.0, 0.0, 0.0], [69.0, 69.0, 69.0], [-60.0, 0.0, 0.0],
                    [129.0, 69.0, 69.0]])
    vals = np.array([20.0, 15.0, 0.0, 0.0])
    assert np.linalg.norm(pts[0] - pts[1]) > 100.0
    assert list(R.local_extrema(pts, vals, 10.0, 100.0)) == [0, 1]


def test_every_curvature_column_is_its_numpy_statistic():
    """The study's columns of curvature_shares: |H| median, p25, p75; signed median, p10, p90
    (numpy's linear rule); the population SD and the IQR of |H|; the three shares."""
    rng = np.random.default_rng(11)
    h = rng.normal(0.001, 0.004, size=501)
    a = np.abs(h)
    row = R.curvature_shares(h, 0.002)
    expected = {
        "curvature_abs_median_per_nm": np.median(a),
        "curvature_abs_p25_per_nm": np.percentile(a, 25),
        "curvature_abs_p75_per_nm": np.percentile(a, 75),
        "curvature_signed_median_per_nm": np.median(h),
        "curvature_signed_p10_per_nm": np.percentile(h, 10),
        "curvature_signed_p90_per_nm": np.percentile(h, 90),
        "curvature_std_per_nm": np.std(a),
        "curvature_iqr_per_nm": np.percentile(a, 75) - np.percentile(a, 25),
        "fraction_convex": np.mean(h > 0.002),
        "fraction_concave": np.mean(h < -0.002),
        "fraction_flat": np.mean(a <= 0.002),
    }
    assert list(row) == list(R.CURVATURE_COLUMNS)
    for name, value in expected.items():
        assert row[name] == pytest.approx(value, rel=1e-12), name


def test_a_membrane_exactly_two_voxels_from_a_crop_face_is_left_out():
    """'Vertices this many voxels or fewer from a crop face are left out' (FACE_TRIM_VOX = 2):
    a cell filling x >= 2 voxels has its membrane at x = 1.5 voxels, exactly 2 voxels from the
    x = 0 face measured from the voxel-centre grid, so none of it is kept."""
    assert R.FACE_TRIM_VOX == 2.0
    cells = np.zeros((30, 30, 40), np.uint32)
    cells[:, :, 2:] = 1
    row = R.membrane_topology(cells, cells == 0, (8, 8, 8), SuiteParams(min_cell_volume_nm3=1.0))
    assert row["n_cells_considered"] == 1
    assert row["n_cells_included"] == 0 and row["total_ecs_surface_nm2"] == 0.0


@pytest.fixture(scope="module")
def dimple():
    return make("dimple", voxel_nm=8)


def test_the_dimple_indentation_density_is_its_count_over_the_counted_membrane(dimple):
    row = R.membrane_topology(dimple.cells, dimple.ecs, (8, 8, 8), P)
    assert row["indentation_count"] == 1 and row["extrema_area_um2"] > 0
    assert row["indentation_density_per_um2"] == pytest.approx(1 / row["extrema_area_um2"],
                                                               rel=1e-12)
    assert row["protrusion_density_per_um2"] == 0.0


@pytest.mark.parametrize("change", [{"protrusion_amplitude_nm": 150.0},
                                    {"protrusion_radius_nm": 5.0}])
def test_no_extreme_can_stand_more_than_its_balls_radius_above_it(dimple, change):
    """A signed distance moves by at most the distance travelled, so within a ball of radius r
    no deviation is more than r from the centre's: with the amplitude above the radius
    (150 > 100 nm, or 10 > 5 nm) neither the dimple nor anything else is an extreme, while
    the counted membrane stays."""
    row = R.membrane_topology(dimple.cells, dimple.ecs, (8, 8, 8), SuiteParams(**change))
    assert row["extrema_area_um2"] > 0
    assert row["protrusion_count"] == 0 and row["indentation_count"] == 0


def test_the_protrusion_smoothing_sets_the_counted_band(dimple):
    """Extremes are counted farther than 1.5 s from every face: the dimple crop is 720 nm deep,
    so at s = 250 nm (a 375 nm band) no membrane is left and nothing was looked for."""
    assert dimple.cells.shape[0] * 8.0 / 2 < 1.5 * 250.0
    row = R.membrane_topology(dimple.cells, dimple.ecs, (8, 8, 8),
                              SuiteParams(protrusion_smoothing_nm=250.0))
    assert row["extrema_area_um2"] == 0.0
    assert math.isnan(row["protrusion_count"]) and math.isnan(row["indentation_count"])
    assert math.isnan(row["indentation_density_per_um2"])


def test_a_crop_without_counted_membrane_has_no_indentation_count():
    """The 144 nm cube of test_suite_roughness vanishes at 200 nm: not looked for, so NaN (the
    schema: 'empty likewise'), for the indentations as for the protrusions."""
    cells = np.zeros((100, 100, 100), np.uint32)
    cells[41:59, 41:59, 41:59] = 1
    row = R.membrane_topology(cells, cells == 0, (8, 8, 8), SuiteParams(min_cell_volume_nm3=1.0))
    assert math.isnan(row["indentation_count"]) and math.isnan(row["indentation_density_per_um2"])


# ---------------------------------------------------------------------------------------------
# Calibration figures


def test_effective_sigma_reports_the_gaussian_sigma_of_each_attenuation():
    """Per wavelength, a Gaussian of sigma keeps r = exp(-sigma^2 k^2 / 2), so sigma =
    sqrt(-2 ln r) / k from the reported r; a fixed count is used as given on every mesh."""
    got = C.effective_sigma(Params(), 12, wavelengths_nm=(240.0, 480.0), native_voxel_nm=16.0)
    assert got["iterations"] == [12, 12]
    assert got["wavelengths_nm"] == [240.0, 480.0]
    for wl, r, sigma in zip(got["wavelengths_nm"], got["attenuation"],
                            got["sigma_by_wavelength_nm"]):
        k = 2 * math.pi / wl
        assert 0 < r < 1
        assert sigma == pytest.approx(math.sqrt(-2 * math.log(r)) / k, rel=1e-12)
    # The fit through the origin of -ln r against k^2 / 2.
    x = np.array([(2 * math.pi / wl) ** 2 / 2 for wl in got["wavelengths_nm"]])
    y = -np.log(got["attenuation"])
    assert got["sigma_nm"] == pytest.approx(math.sqrt((x * y).sum() / (x * x).sum()), rel=1e-12)


def test_the_walk_efficiency_reports_its_own_count_and_measured_sigma():
    """walk_efficiency's N, pushed back through effective_sigma on the same calibration surfaces,
    measures the sigma it reports; and 'a crop's calibrated count is round(sigma_d^2 /
    (c lambda s^2))', which on the calibration meshes' own s^2 is that N."""
    params = Params()
    eff = C.walk_efficiency(params)
    again = C.effective_sigma(params, eff["iterations"])
    assert again["iterations"] == [eff["iterations"]] * len(C.WAVELENGTHS_NM)
    assert eff["sigma_nm"] == pytest.approx(again["sigma_nm"], rel=1e-12)
    lam, sig = params.protrusion_lambda, params.protrusion_sigma_nm
    assert round(sig**2 / (eff["efficiency"] * lam * eff["step_variance_nm2"])) == eff["iterations"]
    # 'the N that brings the fitted sigma closest to sigma_d': no neighbouring count does better.
    for n in (eff["iterations"] - 1, eff["iterations"] + 1):
        other = C.effective_sigma(params, n)["sigma_nm"]
        assert abs(other - sig) >= abs(eff["sigma_nm"] - sig), n


def test_the_cylinder_bias_is_each_median_over_the_truth_minus_one():
    """'reported as median H / true H - 1', for the published and the robust channel, the medians
    over the vertices of the kept faces."""
    fig = C.cylinder_bias(Params())
    res, truth = C.run_phantom("cylinder", Params(), radius_nm=50.0, length_nm=960.0,
                               voxel_nm=C.NATIVE_VOXEL_NM)
    kept = np.unique(res.faces[res.curvature_kept])
    assert fig["cylinder_true_curvature_nm-1"] == pytest.approx(1 / (2 * 50.0))
    assert fig["cylinder_curvature_p50_nm-1"] == pytest.approx(np.median(res.curvature[kept]),
                                                               rel=1e-12)
    assert fig["cylinder_curvature_robust_p50_nm-1"] == pytest.approx(
        np.median(res.curvature_robust[kept]), rel=1e-12)
    for key in ("curvature", "curvature_robust"):
        assert fig[f"cylinder_{key}_bias"] == pytest.approx(
            fig[f"cylinder_{key}_p50_nm-1"] / fig["cylinder_true_curvature_nm-1"] - 1.0,
            rel=1e-12)


def test_the_flat_floors_name_each_slab_and_its_kept_vertices(monkeypatch):
    """flat_noise_floor reads the aligned slab's and the tilted slab's own statistics, the
    vertex count being the curvature channel's kept vertices, and the shares of convex and
    protruding vertices the tilted slab's alone."""
    seen = []

    def fake(name, params=None, **kw):
        seen.append(name)
        tag = {"slabs": 1.0, "tilted_slab": 2.0}[name]
        stats = {"abs_curvature_p50_nm-1": tag, "abs_curvature_robust_p50_nm-1": 10 * tag,
                 "abs_deviation_p50_nm": 100 * tag, "n_curvature_kept": int(1000 * tag),
                 "n_deviation_kept": -1, "frac_convex": 0.1 * tag, "frac_protrusion": 0.2 * tag}
        truth = {"normal": [0.6, 0.0, 0.8]} if name == "tilted_slab" else {}
        return type("Result", (), {"stats": stats})(), truth

    monkeypatch.setattr(C, "run_phantom", fake)
    out = C.flat_noise_floor(Params())
    assert sorted(seen) == ["slabs", "tilted_slab"]
    # The tilted slab's angle is its normal's to z (arccos 0.6 = 53.13 degrees).
    assert out["flat_tilted_tilt_deg"] == pytest.approx(53.130102354155978)
    assert out["flat_native_voxel_nm"] == C.NATIVE_VOXEL_NM
    for kind, tag in (("aligned", 1.0), ("tilted", 2.0)):
        assert out[f"flat_{kind}_abs_curvature_p50_nm-1"] == tag
        assert out[f"flat_{kind}_abs_curvature_robust_p50_nm-1"] == 10 * tag
        assert out[f"flat_{kind}_abs_deviation_p50_nm"] == 100 * tag
        assert out[f"flat_{kind}_vertices"] == int(1000 * tag)
    assert (out["flat_tilted_frac_convex"], out["flat_tilted_frac_protrusion"]) == (0.2, 0.4)
    assert "flat_aligned_frac_convex" not in out


def test_measurement_figures_take_each_figure_from_its_own_measurement(monkeypatch):
    """The published figures come from the calibration wavelengths, the calibrated ones from the
    held-out wavelengths and 4 nm masks, and the inputs are the caller's parameters (here a
    non-default sigma_d and lambda). The measurements are stood in for, so only the assembly is
    under test."""
    calls = []

    def sigma(params, iterations="published", *, wavelengths_nm=C.WAVELENGTHS_NM,
              native_voxel_nm=C.NATIVE_VOXEL_NM):
        calls.append((iterations, tuple(wavelengths_nm), native_voxel_nm))
        tag = 1.0 if iterations == "published" else 2.0
        return {"sigma_nm": tag, "sigma_by_wavelength_nm": [tag + 0.1],
                "attenuation": [tag + 0.2], "wavelengths_nm": [float(w) for w in wavelengths_nm],
                "iterations": [int(10 * tag), int(10 * tag) + 2, int(10 * tag) + 4],
                "mean_edge_nm": tag + 0.3}

    monkeypatch.setattr(C, "effective_sigma", sigma)
    monkeypatch.setattr(C, "flat_noise_floor", lambda params: {})
    monkeypatch.setattr(C, "cylinder_bias", lambda params: {})
    monkeypatch.setattr(C, "walk_efficiency",
                        lambda params: {"efficiency": 0.7, "iterations": 60, "sigma_nm": 59.0,
                                        "step_variance_nm2": 150.0})
    params = Params(protrusion_sigma_nm=45.0, protrusion_lambda=0.25)
    fig = C.measurement_figures(params)
    assert sorted(calls) == sorted([("published", C.WAVELENGTHS_NM, C.NATIVE_VOXEL_NM),
                                    ("calibrated", C.HELD_OUT_WAVELENGTHS_NM,
                                     C.HELD_OUT_NATIVE_VOXEL_NM)])
    assert fig["sigma_d_nm"] == 45.0 and fig["protrusion_lambda"] == 0.25
    assert fig["params"] == dataclasses.asdict(params)
    assert fig["protrusion_sigma_eff_published_nm"] == 1.0
    assert fig["protrusion_sigma_eff_calibrated_nm"] == 2.0
    assert fig["protrusion_sigma_eff_calibrated_fit_nm"] == 59.0
    assert fig["protrusion_walk_efficiency"] == 0.7
    assert fig["protrusion_iterations_published"] == 12      # the median of 10, 12, 14
    assert fig["protrusion_iterations_calibrated"] == 22
    assert fig["protrusion_mean_edge_nm"] == 1.3
    assert fig["protrusion_wavelengths_nm"] == list(C.WAVELENGTHS_NM)
    assert fig["protrusion_wavelengths_held_out_nm"] == list(C.HELD_OUT_WAVELENGTHS_NM)
    assert fig["protrusion_native_voxel_held_out_nm"] == 4.0
    assert fig["protrusion_attenuation_published"] == [1.2]
    assert fig["protrusion_attenuation_calibrated"] == [2.2]
    assert fig["protrusion_sigma_by_wavelength_published_nm"] == [1.1]
    assert fig["protrusion_sigma_by_wavelength_calibrated_nm"] == [2.1]


def test_the_sinusoid_amplitude_is_phase_free():
    """_sinusoid_amplitude: the least-squares amplitude of a + b cos kx + c sin kx, whatever
    the phase (a shifted cosine of amplitude 7 reads 7)."""
    k = 2 * math.pi / 300.0
    x = np.linspace(0, 900, 451)
    pts = np.column_stack([5.0 + 7.0 * np.cos(k * x - 1.1), np.zeros_like(x), x])
    assert C._sinusoid_amplitude(pts, k) == pytest.approx(7.0, rel=1e-9)


def test_a_negative_cell_id_is_refused_by_the_suite_as_by_metric_8():
    """Ids are 0 (no cell) or positive. A negative id is refused with Metric 8's message rather
    than read each metric's own way (the volume fraction counted it as a cell)."""
    cells, ecs, _ = slabs(8, depth=8, side=8, vox=(8.0, 8.0, 8.0))
    cells = cells.astype(np.int64)
    cells[0, 0, 0] = -1
    with pytest.raises(AnalysisError, match=r"negative id \(-1\)"):
        suite_rows(cells, ecs, (8.0, 8.0, 8.0))


def test_bounding_boxes_of_large_ids_leave_out_zero_and_negative_labels():
    """roughness' bounding boxes: 'Ids are positive; 0 (and anything below) is no cell', on both
    of its paths. With an id beyond the crop's voxel count (the np.unique path) a negative id
    once gave the background (0) a box too, and membrane_topology surfaced it as a cell."""
    cells = np.zeros((30, 30, 30), np.int64)
    cells[5:25, 5:25, 5:15] = 10**7
    cells[0, 0, 0] = -1
    boxes = R._bounding_boxes(cells)
    assert sorted(boxes) == [10**7]
    assert boxes[10**7] == (slice(5, 25), slice(5, 25), slice(5, 15))
    small = np.where(cells > 0, 3, cells)      # the find_objects path, for comparison
    assert sorted(R._bounding_boxes(small)) == [3]
    assert R._bounding_boxes(small)[3] == boxes[10**7]
