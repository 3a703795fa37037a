"""The suite's own measured figures (sitegen.analysis.suite_calibration), which Methods quotes.

Each figure is checked against an answer computed here another way or known analytically:
the sinusoid's mesh amplitude by scipy and scikit-image directly, the Gaussian attenuation
exp(-2 pi^2 s^2 / L^2), the voxel-face area of a ball (3/2 of its area, the mean of
|n_x| + |n_y| + |n_z| over directions), and the roughness and shares of the same phantoms run
through the suite's own table. The bounds are the ones the suite's tests argue (a flat
membrane tilted to an 8 nm grid below 0.6 nm of roughness, test_suite_roughness; about three
quarters flat, test_suite_curvature; a ball's faces at 3/2 to 2 %, test_suite_metrics).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage
from skimage import measure

from sitegen.analysis import roughness as R
from sitegen.analysis import suite_calibration as SC
from sitegen.analysis.suite import SuiteParams
from sitegen.phantoms import make


@pytest.fixture(scope="module")
def figures():
    return SC.suite_figures()


def test_the_keys_are_the_figures_returned_and_json_numbers(figures):
    assert set(figures) == SC.SUITE_FIGURE_KEYS
    for key, value in figures.items():
        values = value if isinstance(value, list) else [value]
        assert all(isinstance(v, float) and math.isfinite(v) for v in values), key


def test_a_tilted_flat_membrane_is_the_floor_at_every_scale(figures):
    rough = figures["suite_tilted_roughness_nm"]
    assert figures["suite_scales_nm"] == list(SuiteParams().roughness_scales_nm)
    assert len(rough) == 3 and figures["suite_tilted_roughness_max_nm"] == max(rough)
    assert max(rough) < 0.6
    # The larger the scale, the more of the staircase it sees as roughness.
    assert rough == sorted(rough)
    assert 0.7 < figures["suite_tilted_fraction_flat"] < 0.8
    shares = (figures["suite_tilted_fraction_flat"] + figures["suite_tilted_fraction_convex"]
              + figures["suite_tilted_fraction_concave"])
    assert shares == pytest.approx(1.0, abs=1e-12)
    assert abs(figures["suite_tilted_fraction_convex"]
               - figures["suite_tilted_fraction_concave"]) < 0.05


def _independent_amplitude(wavelength: float) -> float:
    # The meshed upper membrane, blurred and meshed by scipy and scikit-image directly, and its
    # cosine fitted by least squares.
    ph = make("wavy_slab", amplitude_nm=SC.SINUSOID_AMPLITUDE_NM, wavelength_nm=wavelength,
              thickness_nm=320, width_nm=960, above_nm=480, voxel_nm=SC.VOXEL_NM)
    f = ndimage.gaussian_filter((ph.cells == 1).astype(np.float32), R.SURFACE_SIGMA_VOX,
                                mode="nearest")
    verts, _, _, _ = measure.marching_cubes(f, 0.5, spacing=(SC.VOXEL_NM,) * 3)
    top = verts[verts[:, 0] > ph.truth["membrane_z_nm"] - 3 * ph.truth["amplitude_nm"]]
    x = top[:, 2] + SC.VOXEL_NM / 2
    a = np.c_[np.ones_like(x), np.cos(2 * np.pi * x / wavelength), np.sin(2 * np.pi * x / wavelength)]
    coef, *_ = np.linalg.lstsq(a, top[:, 0], rcond=None)
    return math.hypot(coef[1], coef[2])


def test_the_sinusoid_follows_the_gaussian_prediction(figures):
    lam = figures["suite_sinusoid_wavelength_nm"]
    amp = _independent_amplitude(lam)
    # float32 blurs of the same mask, the same to the bit (roughness._padded_gaussian's claim);
    # the vertices are float32 as well (scaled to nm before or after marching cubes), so the
    # fits agree to about 1e-7.
    assert figures["suite_sinusoid_mesh_amplitude_nm"] == pytest.approx(amp, rel=1e-6)
    s0 = R.SURFACE_SIGMA_VOX * SC.VOXEL_NM

    def keep(s):
        return math.exp(-2 * math.pi ** 2 * s ** 2 / lam ** 2)

    predicted = [amp * (1 - keep(s) / keep(s0)) / math.sqrt(2) for s in figures["suite_scales_nm"]]
    np.testing.assert_allclose(figures["suite_sinusoid_predicted_nm"], predicted, rtol=1e-6)
    errors = [abs(g / p - 1) for g, p in zip(figures["suite_sinusoid_roughness_nm"], predicted)]
    assert figures["suite_sinusoid_error_max"] == pytest.approx(max(errors), rel=1e-5)
    # Measured: 1.3, 6.0 and 5.6 % at 30, 60 and 120 nm. 10 % bounds them and still fails a
    # smoothing scale 10 % too wide, which moves the 60 nm prediction by +18 % at this
    # wavelength (test_suite_roughness's sinusoid test argues the same bound).
    assert figures["suite_sinusoid_error_max"] < 0.10


def test_the_roughness_and_shares_are_the_suite_tables_own(figures):
    # The figures are the suite's table on the phantoms, not a separate computation.
    p = SuiteParams()
    ph = make("tilted_slab", voxel_nm=SC.VOXEL_NM)
    row = R.membrane_topology(ph.cells, ph.ecs, (SC.VOXEL_NM,) * 3, p)
    assert figures["suite_tilted_roughness_nm"] == [row[f"roughness_rms_nm_p{s:g}"]
                                                    for s in p.roughness_scales_nm]
    assert figures["suite_tilted_fraction_flat"] == row["fraction_flat"]


def test_a_digitised_ball_reads_three_halves_of_its_area(figures):
    assert figures["suite_sphere_area_factor"] == pytest.approx(1.5, rel=0.02)


def test_the_figures_follow_the_configured_suite_and_surface():
    # Two scales of the user's, a finer flat cut, a wider surface Gaussian: each figure is
    # measured at what the build is configured with.
    base = SC.suite_figures()
    p = SuiteParams(roughness_scales_nm=(40.0, 80.0), flat_curvature_per_nm=0.001)
    got = SC.suite_figures(p)
    assert got["suite_scales_nm"] == [40.0, 80.0] and len(got["suite_tilted_roughness_nm"]) == 2
    assert len(got["suite_sinusoid_roughness_nm"]) == 2
    # A finer cut leaves less of the staircase's membrane flat.
    assert got["suite_tilted_fraction_flat"] < base["suite_tilted_fraction_flat"] - 0.1
    wide = SC.suite_figures(surface_sigma_vox=2.0)
    # The surface's own Gaussian already smooths more, so less of the ripple is left to lose.
    assert all(w < b for w, b in zip(wide["suite_sinusoid_predicted_nm"],
                                     base["suite_sinusoid_predicted_nm"]))
    # Measured 6.4 % (4.9, 6.4 and 5.5 %): the same bound as at the default surface.
    assert wide["suite_sinusoid_error_max"] < 0.10


def test_a_scale_the_membrane_cannot_hold_reads_none():
    # At 2 um, more than 1.5 s from every face of a 960 nm membrane is nowhere: the roughness
    # there is no number, and the maximum is over the scales that have one.
    got = SC.suite_figures(SuiteParams(roughness_scales_nm=(30.0, 2000.0)))
    assert got["suite_tilted_roughness_nm"][1] is None
    assert got["suite_tilted_roughness_max_nm"] == got["suite_tilted_roughness_nm"][0]


def test_each_share_is_the_suite_tables_own():
    # Each of the three shares, not only the flat one (a swap of convex and concave would
    # still sum to one and split evenly).
    p = SuiteParams()
    got = SC.suite_figures(p)
    ph = make("tilted_slab", voxel_nm=SC.VOXEL_NM)
    row = R.membrane_topology(ph.cells, ph.ecs, (SC.VOXEL_NM,) * 3, p)
    for share in ("flat", "convex", "concave"):
        assert got[f"suite_tilted_fraction_{share}"] == row[f"fraction_{share}"], share


def test_the_surface_gaussian_reaches_every_phantom():
    # [analysis] surface_sigma_vox = 2: the flat membrane's figures are the suite's table at
    # that Gaussian, and the sinusoid's amplitude is fitted to the surface it gives.
    p = SuiteParams()
    wide = SC.suite_figures(surface_sigma_vox=2.0)
    ph = make("tilted_slab", voxel_nm=SC.VOXEL_NM)
    row = R.membrane_topology(ph.cells, ph.ecs, (SC.VOXEL_NM,) * 3, p, surface_sigma_vox=2.0)
    assert wide["suite_tilted_roughness_nm"] == [row[f"roughness_rms_nm_p{s:g}"]
                                                 for s in p.roughness_scales_nm]
    assert wide["suite_tilted_fraction_flat"] == row["fraction_flat"]
    w = make("wavy_slab", amplitude_nm=SC.SINUSOID_AMPLITUDE_NM, wavelength_nm=480.0,
             thickness_nm=320, width_nm=960, above_nm=480, voxel_nm=SC.VOXEL_NM)
    f = ndimage.gaussian_filter((w.cells == 1).astype(np.float32), 2.0, mode="nearest")
    verts, _, _, _ = measure.marching_cubes(f, 0.5, spacing=(SC.VOXEL_NM,) * 3)
    top = verts[verts[:, 0] > w.truth["membrane_z_nm"] - 3 * w.truth["amplitude_nm"]]
    x = top[:, 2] + SC.VOXEL_NM / 2
    a = np.c_[np.ones_like(x), np.cos(2 * np.pi * x / 480.0), np.sin(2 * np.pi * x / 480.0)]
    coef, *_ = np.linalg.lstsq(a, top[:, 0], rcond=None)
    assert wide["suite_sinusoid_mesh_amplitude_nm"] == pytest.approx(math.hypot(*coef[1:]),
                                                                     rel=1e-6)


def test_the_ball_is_its_exact_face_count():
    # The lattice ball of radius 60 voxels about a voxel centre (every voxel within R, R
    # included), clear of the crop's faces, its voxel faces counted by np.diff: each 64 nm^2.
    i = np.arange(126) - 63
    z, y, x = np.meshgrid(i, i, i, indexing="ij")
    ball = ((z * z + y * y + x * x) <= 3600).astype(np.int8)
    faces = sum(np.count_nonzero(np.diff(ball, axis=a)) for a in range(3))
    got = SC.suite_figures()["suite_sphere_area_factor"]
    assert got == pytest.approx(faces * 64.0 / (4 * math.pi * 480.0 ** 2), rel=1e-12)


def test_a_size_cut_above_the_ball_still_measures_its_faces():
    # The voxel-face factor is a property of the count, not of the size cut: a cut of 1 um^3
    # (above the 0.46 um^3 ball) must not make it read 0, as it once did. The flat membrane's
    # cells fall under that cut too: its figures are then not given (None), not 0.
    got = SC.suite_figures(SuiteParams(min_cell_volume_nm3=1e9))
    assert got["suite_sphere_area_factor"] == SC.suite_figures()["suite_sphere_area_factor"]
    assert got["suite_tilted_fraction_flat"] is None and got["suite_tilted_roughness_max_nm"] is None


def test_a_scale_finer_than_the_surfaces_own_gaussian_is_compared_too():
    # At s below the surface's s0 (12 nm) the membrane smoothed at s is rougher than the mesh,
    # and the deviation's amplitude is A |1 - keep(s) / keep(s0)|: a positive prediction, so
    # every scale is judged, as the page's "at every scale" says.
    got = SC.suite_figures(SuiteParams(roughness_scales_nm=(8.0, 30.0)))
    lam, amp, s0 = 480.0, got["suite_sinusoid_mesh_amplitude_nm"], R.SURFACE_SIGMA_VOX * SC.VOXEL_NM

    def keep(s):
        return math.exp(-2 * math.pi ** 2 * s ** 2 / lam ** 2)

    assert got["suite_sinusoid_predicted_nm"][0] == pytest.approx(
        amp * (keep(8.0) / keep(s0) - 1) / math.sqrt(2), rel=1e-12)
    assert got["suite_sinusoid_predicted_nm"][0] > 0
    errors = [abs(g / p - 1) for g, p in zip(got["suite_sinusoid_roughness_nm"],
                                             got["suite_sinusoid_predicted_nm"])]
    assert got["suite_sinusoid_error_max"] == max(errors)
