"""The pipeline's measured figures: effective protrusion scale, noise floor, thin-feature bias."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sitegen import phantoms
from sitegen.analysis import Params, analyze_crop
from sitegen.analysis.calibration import effective_sigma, measurement_figures, walk_efficiency


@pytest.fixture(scope="module")
def figures():
    return measurement_figures(Params())


#: Calibrated / published iteration count implied by SPEC's "about 4x ... reach 50-58 nm" for 60 nm.
CAL_RATIO = (4 * (60 / 58) ** 2, 4 * (60 / 50) ** 2)


def test_published_count_smooths_well_below_sigma_d(figures):
    # SPEC 6 / the issue: the published N (~12 at h ~ 17 nm) attenuates sinusoids as a Gaussian of
    # 25-30 nm, not 60 nm (SPEC and the issue both measured that band; here 27.5 nm). It is
    # reported (the Methods page quotes it) and held to the measured band.
    pub = figures["protrusion_sigma_eff_published_nm"]
    n_pub = figures["protrusion_iterations_published"]
    print(f"effective sigma, published N={n_pub}: {pub:.1f} nm")
    assert 25.0 <= pub <= 30.0
    assert 10 <= figures["protrusion_iterations_published"] <= 13


def test_calibrated_count_smooths_at_sigma_d_on_unseen_surfaces(figures):
    # The calibration is fitted on 240/360/480 nm sinusoids from 8 nm masks. Checked here on
    # other wavelengths from 4 nm masks: within 10 % of sigma_d = 60 nm (the bound).
    cal = effective_sigma(Params(), "calibrated", wavelengths_nm=(300.0, 420.0),
                          native_voxel_nm=4.0)
    eff = walk_efficiency(Params())
    print(f"calibrated N={cal['iterations']}, efficiency {eff['efficiency']:.3f}: "
          f"sigma {cal['sigma_nm']:.1f} nm, per wavelength {cal['sigma_by_wavelength_nm']}")
    assert cal["sigma_nm"] == pytest.approx(60.0, rel=0.10)
    # The figure the Methods page quotes is this held-out measurement, not the fit.
    assert figures["protrusion_sigma_eff_calibrated_nm"] == pytest.approx(cal["sigma_nm"], rel=1e-12)
    assert figures["protrusion_wavelengths_held_out_nm"] == [300.0, 420.0]
    assert figures["protrusion_sigma_eff_calibrated_fit_nm"] == pytest.approx(eff["sigma_nm"])
    # SPEC: "about 4x as many iterations reach 50-58 nm". A diffusion's scale grows as sqrt(N), so
    # reaching 60 nm takes 4 (60/58)^2 = 4.3 to 4 (60/50)^2 = 5.8 times the published count by
    # SPEC's own figures (measured 64 / 12 = 5.3).
    n_pub = figures["protrusion_iterations_published"]
    assert CAL_RATIO[0] * n_pub <= cal["iterations"][0] <= CAL_RATIO[1] * n_pub


def test_calibrated_option_in_the_pipeline_uses_the_calibrated_count():
    ph = phantoms.make("slabs", lone=True, thickness_nm=320.0, width_nm=480.0, voxel_nm=16.0)
    params = dataclasses.replace(Params(), protrusion_iterations="calibrated")
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm, params=params)
    pub = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    ratio = res.stats["protrusion_iterations"] / pub.stats["protrusion_iterations"]
    assert CAL_RATIO[0] <= ratio <= CAL_RATIO[1]  # measured 63 / 12 = 5.25
    assert res.stats["protrusion_iterations_rule"] == "calibrated"


def test_the_figure_keys_are_the_figures_measured(figures):
    from sitegen.analysis.calibration import FIGURE_KEYS

    assert set(figures) == FIGURE_KEYS


def test_the_tilted_membranes_angle_and_voxel_are_those_it_was_drawn_with(figures):
    """The Methods page quotes the angle and voxel from the store: they are the recipe's own
    defaults (read from its signature), recovered from the phantom's normal to float rounding."""
    import inspect

    from sitegen.analysis.calibration import NATIVE_VOXEL_NM
    from sitegen.phantoms.shapes import recipe_tilted_slab

    drawn = inspect.signature(recipe_tilted_slab).parameters["tilt_deg"].default
    assert figures["flat_tilted_tilt_deg"] == pytest.approx(drawn, abs=1e-9)
    assert figures["flat_native_voxel_nm"] == NATIVE_VOXEL_NM


def test_a_flat_membrane_leans_neither_way(figures):
    """Results reads the crops' convex and protrusion shares against the tilted flat membrane's:
    its H is staircase noise whose bumps and dents balance, so its convex share is one half
    within 0.05; its d is noise too, plus the small outward lean of a closed cell that the
    smoothing shrinks (so within 0.15 of one half, never below 0.45)."""
    assert 0.45 < figures["flat_tilted_frac_convex"] < 0.55
    assert 0.45 < figures["flat_tilted_frac_protrusion"] < 0.65


def test_noise_floor_and_thin_feature_bias_are_measured(figures):
    # A grid-aligned slab meshes to an exactly flat surface (|H| ~ 0); a tilted one shows the
    # staircase floor, which must stay far below a gentle bend (0.005 /nm in SPEC's guide).
    for est in ("curvature", "curvature_robust"):
        assert figures[f"flat_aligned_abs_{est}_p50_nm-1"] < 1e-4
        floor = figures[f"flat_tilted_abs_{est}_p50_nm-1"]
        assert 0 < floor < 0.002
    # The 24 nm blur thins a 50 nm-radius cylinder. Its exact size: the 0.5 level set of the
    # blurred infinite cylinder has H = 1/(2 rho0) (tests/smoothed_surface.py, +14.9 % over
    # 1/(2r)). The measured median must be that smoothed surface's H within the 8 %
    # (the cylinder's own allowance), both for the published and for the robust channel.
    import smoothed_surface as ss

    smoothed = ss.radial_reference("cylinder", figures["cylinder_radius_nm"])
    assert smoothed * 2 * figures["cylinder_radius_nm"] - 1 == pytest.approx(0.149, abs=0.002)
    for key in ("cylinder_curvature_p50_nm-1", "cylinder_curvature_robust_p50_nm-1"):
        assert figures[key] == pytest.approx(smoothed, rel=0.08), key
    bias = figures["cylinder_curvature_bias"]
    print(f"noise floor |H| (tilted slab): {figures['flat_tilted_abs_curvature_p50_nm-1']:.2e} /nm "
          f"published, {figures['flat_tilted_abs_curvature_robust_p50_nm-1']:.2e} /nm robust; "
          f"cylinder r=50 nm bias {bias:+.1%} "
          f"(robust {figures['cylinder_curvature_robust_bias']:+.1%})")
    assert 0.05 < bias < 0.30
    assert 0.0 < figures["cylinder_curvature_robust_bias"] < 0.30
    # Everything is JSON-able scalars or lists (the store persists it).
    for key, value in figures.items():
        if key == "params":
            continue
        assert isinstance(value, (int, float, list, str)), key
        assert np.all(np.isfinite(np.asarray(value, float))), key


def test_an_inward_winding_changes_no_result(monkeypatch):
    """SPEC step 4: the sign convention rests on the calibration sphere, not on the library's face
    orientation. With every mesh wound inward (as scikit-image winds a bright object), the
    calibration factor turns to -1 and the pipeline's results stay what they were: H, d and g all
    use the calibrated sign (d and g through the outward normals)."""
    from sitegen.analysis import curvature as curv
    from sitegen.analysis import pipeline
    from sitegen.analysis.surface import mesh_mask

    ph = phantoms.make("packed_cells", n_cells=8, size_nm=960.0, gap_nm=48.0, voxel_nm=16.0,
                       seed=5)
    outward = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)

    def inward(*args, **kwargs):
        vertices, faces = mesh_mask(*args, **kwargs)
        return vertices, faces[:, ::-1].copy()

    monkeypatch.setattr(pipeline, "mesh_mask", inward)
    monkeypatch.setattr(curv, "mesh_mask", inward)
    # Both caches of the factor (the curvature module's and the pipeline's) measure again.
    caches = (curv._calibrated_sign, pipeline._calibrated_sign)
    for cache in caches:
        cache.cache_clear()
    try:
        assert curv.calibrate_sign(Params()) == -1
        flipped = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    finally:
        for cache in caches:
            cache.cache_clear()
    for key in ("curvature_p50_nm-1", "curvature_p90_nm-1", "curvature_robust_p50_nm-1",
                "deviation_p10_nm", "deviation_p50_nm", "deviation_p90_nm", "frac_convex",
                "frac_protrusion", "gap_p50_nm", "gap_bounded_frac", "patch_faces"):
        assert flipped.stats[key] == pytest.approx(outward.stats[key], rel=1e-9, abs=1e-12), key
    np.testing.assert_allclose(flipped.protrusion, outward.protrusion, rtol=1e-9, atol=1e-9)
    # Both signs occur, so a sign error could not hide: convex and concave vertices, protrusions
    # and indentations, and gaps kept.
    assert 0 < outward.stats["frac_convex"] < 1 and 0 < outward.stats["frac_protrusion"] < 1
    assert outward.stats["n_gap_kept"] > 100
