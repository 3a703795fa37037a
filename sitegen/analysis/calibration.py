"""The pipeline's own measured figures, for the Methods page (issue 3, deliverables 3 and the
effective protrusion scale).

Every figure is measured by pushing a phantom from :mod:`sitegen.phantoms` through the real
pipeline (:func:`sitegen.analysis.analyze_crop`), with the caller's parameters:

- **Noise floor of |H|**: the median |H| (both estimators) over the kept vertices of a flat
  membrane. Two are reported: a grid-aligned slab (the issue's "slab cell"; its staircase-free
  mesh is exactly flat, so it reads ~0 and only shows that nothing spurious is added) and a slab
  tilted 23 degrees to the grid, whose staircase is what a real membrane sees: that is the floor.
- **Thin-feature bias**: a cylinder of radius 50 nm (true H = 1/(2r) = 0.01 /nm) comes out more
  curved, because the 24 nm blur thins it before marching cubes; reported as median H / true H - 1
  (expected about +15 %).
- **Effective protrusion scale**: sinusoidal membranes z = z0 + A cos(k x) of several wavelengths
  are meshed, smoothed with the published and the calibrated iteration counts, and the amplitude
  ratio r(k) of smoothed to original surface is fitted; a Gaussian of sigma attenuates a sinusoid
  by exp(-sigma^2 k^2 / 2), so sigma^2 is the least-squares slope of -ln r against k^2 / 2.
  Expected: 25-30 nm for the published count, sigma_d = 60 nm (within 10 %) for the calibrated one.
  The calibrated count is fitted on :data:`WAVELENGTHS_NM` (:func:`walk_efficiency`) and its
  reported sigma is measured on :data:`HELD_OUT_WAVELENGTHS_NM` from finer masks, which the fit
  never saw.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from .. import phantoms
from . import curvature as _curv
from .params import Params
from .pipeline import CropResult, _calibrated_sign, analyze_crop
from .protrusion import (calibrated_iterations, mean_edge_length, published_iterations,
                         smooth_random_walk, step_variance_nm2)

__all__ = [
    "WAVELENGTHS_NM",
    "HELD_OUT_WAVELENGTHS_NM",
    "FIGURE_KEYS",
    "run_phantom",
    "flat_noise_floor",
    "cylinder_bias",
    "effective_sigma",
    "walk_efficiency",
    "measurement_figures",
]

#: Wavelengths of the sinusoidal test membranes (nm): long enough against the mesh spacing
#: (h ~ 17 nm) for the walk's kernel to be near-Gaussian, short enough for a measurable
#: attenuation at sigma 25-60 nm (r from about 0.3 to 0.95).
WAVELENGTHS_NM = (240.0, 360.0, 480.0)
#: Amplitude of the sinusoids (nm): small against the wavelength (slope <= 0.63), several voxels.
AMPLITUDE_NM = 24.0
#: Native voxel of the calibration phantoms (nm): finer than the working grid, as in the data.
NATIVE_VOXEL_NM = 8.0
#: The surfaces on which the calibrated count is *checked* and its reported sigma measured: other
#: wavelengths, from finer masks, than the ones it is fitted on, so that the figure is a test of
#: the calibration and not its fit.
HELD_OUT_WAVELENGTHS_NM = (300.0, 420.0)
HELD_OUT_NATIVE_VOXEL_NM = 4.0


def run_phantom(
    name: str, params: Params | None = None, **recipe_params
) -> tuple[CropResult, dict]:
    """Build phantom ``name`` and analyse it; returns the result and the phantom's truth."""
    ph = phantoms.make(name, **recipe_params)
    result = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm, params=params)
    return result, dict(ph.truth)


def flat_noise_floor(params: Params | None = None) -> dict:
    """Median |H| (1/nm, both estimators) and |d| of a grid-aligned and of a tilted flat
    membrane, and the tilted one's shares of convex (H > 0) and protruding (d > 0) vertices."""
    out = {}
    aligned, _ = run_phantom("slabs", params, lone=True, gap_nm=64.0, thickness_nm=320.0,
                             width_nm=960.0, voxel_nm=NATIVE_VOXEL_NM)
    tilted, truth = run_phantom("tilted_slab", params, voxel_nm=NATIVE_VOXEL_NM)
    # What the pages say of the membranes: their native voxel, and the tilted one's angle to the
    # grid (its normal's to z), from the phantom itself.
    out["flat_native_voxel_nm"] = float(NATIVE_VOXEL_NM)
    out["flat_tilted_tilt_deg"] = float(np.degrees(np.arccos(abs(truth["normal"][0]))))
    for key, res in (("flat_aligned", aligned), ("flat_tilted", tilted)):
        out[f"{key}_abs_curvature_p50_nm-1"] = res.stats["abs_curvature_p50_nm-1"]
        out[f"{key}_abs_curvature_robust_p50_nm-1"] = res.stats["abs_curvature_robust_p50_nm-1"]
        out[f"{key}_abs_deviation_p50_nm"] = res.stats["abs_deviation_p50_nm"]
        out[f"{key}_vertices"] = res.stats["n_curvature_kept"]
    # The shares of convex and protruding vertices a flat membrane reads, the reference by which
    # Results reads the crops' shares. The tilted one only: on the grid-aligned slab H and d are
    # exactly 0 at most vertices, which count as neither.
    out["flat_tilted_frac_convex"] = tilted.stats["frac_convex"]
    out["flat_tilted_frac_protrusion"] = tilted.stats["frac_protrusion"]
    return out


def cylinder_bias(params: Params | None = None, radius_nm: float = 50.0) -> dict:
    """Relative bias of the median H on a cylinder of ``radius_nm`` (true H = 1 / (2 r))."""
    res, truth = run_phantom("cylinder", params, radius_nm=radius_nm, length_nm=960.0,
                             voxel_nm=NATIVE_VOXEL_NM)
    true_h = truth["mean_curvature"]
    kept = np.zeros(len(res.vertices_nm), bool)
    kept[res.faces[res.curvature_kept].ravel()] = True
    h_pub = float(np.median(res.curvature[kept]))
    h_rob = float(np.median(res.curvature_robust[kept]))
    return {
        "cylinder_radius_nm": float(radius_nm),
        "cylinder_true_curvature_nm-1": float(true_h),
        "cylinder_curvature_p50_nm-1": h_pub,
        "cylinder_curvature_robust_p50_nm-1": h_rob,
        "cylinder_curvature_bias": h_pub / true_h - 1.0,
        "cylinder_curvature_robust_bias": h_rob / true_h - 1.0,
    }


def _sinusoid_amplitude(points: np.ndarray, k: float) -> float:
    """Least-squares amplitude of z = a + b cos(k x) + c sin(k x) over ``points`` (z, y, x)."""
    z, x = points[:, 0], points[:, 2]
    design = np.column_stack([np.ones_like(x), np.cos(k * x), np.sin(k * x)])
    coef, *_ = np.linalg.lstsq(design, z, rcond=None)
    return float(np.hypot(coef[1], coef[2]))


def _mesh_params(params: Params) -> Params:
    """The parameters with which the calibration surfaces are meshed: the caller's, except the
    iteration rule (it does not change the mesh, and 'calibrated' would recurse into here)."""
    return dataclasses.replace(params, protrusion_iterations="published")


@functools.lru_cache(maxsize=8)
def _wavy_meshes(params: Params, wavelengths_nm: tuple, native_voxel_nm: float) -> tuple:
    """(wavelength, vertices in the local frame, faces, normals, top-centre mask) per wavelength."""
    out = []
    for wl in wavelengths_nm:
        width = wl * int(np.ceil(1440.0 / wl))
        ph = phantoms.make("wavy_slab", amplitude_nm=AMPLITUDE_NM, wavelength_nm=wl,
                           thickness_nm=160.0, width_nm=width, above_nm=128.0,
                           voxel_nm=native_voxel_nm)
        res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm,
                           params=params)
        v = res.vertices_nm - np.asarray(ph.offset_nm)  # local frame: x = 0 at the crop's corner
        normals = _calibrated_sign(params) * _curv.vertex_normals(res.vertices_nm, res.faces)
        extent = np.asarray(ph.shape) * np.asarray(ph.voxel_size_nm)
        # The top membrane, at least 5 sigma_d (300 nm) from the side walls, where the smoothing
        # of the slab's edges (which shrink) cannot reach.
        wall = min(300.0, 0.3 * width)
        top = (normals[:, 0] > 0.3) & (v[:, 0] > 160.0 - 3 * AMPLITUDE_NM)
        central = ((v[:, 1] > wall) & (v[:, 1] < extent[1] - wall)
                   & (v[:, 2] > wall) & (v[:, 2] < extent[2] - wall))
        out.append((wl, v, res.faces, normals, top & central))
    return tuple(out)


def _sigma_fit(ks, ratios) -> float:
    x = np.asarray(ks) ** 2 / 2
    y = -np.log(np.asarray(ratios))
    sigma2 = float((x * y).sum() / (x * x).sum())  # least squares through the origin
    return float(np.sqrt(max(sigma2, 0.0)))


def _attenuation(meshes, counts, lam: float) -> tuple[list, list]:
    ks, ratios = [], []
    for (wl, v, faces, _, sel), n_iter in zip(meshes, counts):
        smooth = smooth_random_walk(v, faces, n_iter, lam)
        k = 2 * np.pi / wl
        ks.append(k)
        ratios.append(_sinusoid_amplitude(smooth[sel], k) / _sinusoid_amplitude(v[sel], k))
    return ks, ratios


@functools.lru_cache(maxsize=8)
def walk_efficiency(params: Params | None = None) -> dict:
    """Calibrate the iteration count on sinusoidal membranes (the 'calibrated' rule).

    A random walk on a marching-cubes mesh diffuses more slowly than the mean squared length of
    its steps says (a heterogeneous graph's effective diffusivity is below its arithmetic mean:
    short edges act as bottlenecks), so N = sigma_d^2 / (lambda s^2) smooths at about 0.85 sigma_d
    (51 nm for 60 nm at 16 nm; c ~ 0.72).
    The efficiency c is measured here, once per parameter set: the N that brings the fitted
    sigma of :data:`WAVELENGTHS_NM` closest to sigma_d is found by a few secant steps (sigma^2 is
    nearly proportional to N), and c = sigma_d^2 / (N lambda s^2) at that N, so that the
    calibrated rule gives that N back on these meshes. (The walk's own sigma_eff^2 / (N lambda
    s^2) differs from c by the fit's miss of sigma_d at that N: 60.2 nm, 0.7 %, at the defaults.)
    A crop's calibrated count is then round(sigma_d^2 / (c lambda s^2)) with its own mesh's s^2.

    Returns ``efficiency`` (c), ``iterations`` (the N found on the calibration meshes),
    ``sigma_nm`` (their fitted sigma at that N) and ``step_variance_nm2`` (their mean s^2).
    """
    params = _mesh_params(Params() if params is None else params)
    sig, lam = params.protrusion_sigma_nm, params.protrusion_lambda
    meshes = _wavy_meshes(params, WAVELENGTHS_NM, NATIVE_VOXEL_NM)
    s2 = float(np.mean([step_variance_nm2(v, f, n) for _, v, f, n, _ in meshes]))
    n_iter = calibrated_iterations(sig, s2, lam)
    tried: dict[int, float] = {}
    for _ in range(6):
        if n_iter in tried:
            break
        tried[n_iter] = _sigma_fit(*_attenuation(meshes, [n_iter] * len(meshes), lam))
        n_iter = max(1, int(round(n_iter * (sig / max(tried[n_iter], 1e-9)) ** 2)))
    best = min(tried, key=lambda n: abs(tried[n] - sig))
    return {
        "efficiency": float(sig**2 / (best * lam * s2)),
        "iterations": int(best),
        "sigma_nm": float(tried[best]),
        "step_variance_nm2": s2,
    }


def effective_sigma(
    params: Params | None = None, iterations: str | int = "published", *,
    wavelengths_nm=WAVELENGTHS_NM, native_voxel_nm: float = NATIVE_VOXEL_NM,
) -> dict:
    """Effective Gaussian sigma (nm) of the protrusion smoothing, from sinusoid attenuation.

    ``iterations`` is the rule ('published', 'calibrated') or a fixed count; each sinusoid's mesh
    gets the count the pipeline would give it. ``wavelengths_nm`` and ``native_voxel_nm`` choose
    the test surfaces (other than the calibration's, to check that the calibration carries over).

    Returns ``sigma_nm`` (the fit over all wavelengths), ``sigma_by_wavelength_nm``,
    ``attenuation`` (r per wavelength), ``wavelengths_nm``, ``iterations`` (N per mesh) and
    ``mean_edge_nm``.
    """
    params = _mesh_params(Params() if params is None else params)
    sig, lam = params.protrusion_sigma_nm, params.protrusion_lambda
    meshes = _wavy_meshes(params, tuple(float(w) for w in wavelengths_nm), float(native_voxel_nm))
    counts, edges = [], []
    for _, v, faces, normals, _ in meshes:
        h = mean_edge_length(v, faces)
        edges.append(h)
        if iterations == "published":
            counts.append(published_iterations(sig, h, lam))
        elif iterations == "calibrated":
            c = walk_efficiency(params)["efficiency"]
            counts.append(calibrated_iterations(sig, step_variance_nm2(v, faces, normals), lam,
                                                efficiency=c))
        else:
            counts.append(int(iterations))
    ks, ratios = _attenuation(meshes, counts, lam)
    per = [float(np.sqrt(max(0.0, -2 * np.log(r)) / k**2)) for k, r in zip(ks, ratios)]
    return {
        "sigma_nm": _sigma_fit(ks, ratios),
        "sigma_by_wavelength_nm": per,
        "attenuation": [float(r) for r in ratios],
        "wavelengths_nm": [float(w) for w in wavelengths_nm],
        "iterations": counts,
        "mean_edge_nm": float(np.mean(edges)),
    }


#: Every key :func:`measurement_figures` returns (a page may quote only these; a test keeps the
#: list and the function in step).
FIGURE_KEYS = frozenset({
    "sigma_d_nm", "protrusion_lambda", "params", "flat_native_voxel_nm", "flat_tilted_tilt_deg",
    *(f"flat_{kind}_{what}" for kind in ("aligned", "tilted")
      for what in ("abs_curvature_p50_nm-1", "abs_curvature_robust_p50_nm-1",
                   "abs_deviation_p50_nm", "vertices")),
    "flat_tilted_frac_convex", "flat_tilted_frac_protrusion",
    "cylinder_radius_nm", "cylinder_true_curvature_nm-1", "cylinder_curvature_p50_nm-1",
    "cylinder_curvature_robust_p50_nm-1", "cylinder_curvature_bias",
    "cylinder_curvature_robust_bias",
    "protrusion_walk_efficiency", "protrusion_sigma_eff_published_nm",
    "protrusion_sigma_eff_calibrated_nm", "protrusion_sigma_eff_calibrated_fit_nm",
    "protrusion_iterations_published", "protrusion_iterations_calibrated",
    "protrusion_mean_edge_nm", "protrusion_wavelengths_nm", "protrusion_wavelengths_held_out_nm",
    "protrusion_native_voxel_held_out_nm", "protrusion_attenuation_published",
    "protrusion_attenuation_calibrated", "protrusion_sigma_by_wavelength_published_nm",
    "protrusion_sigma_by_wavelength_calibrated_nm",
})


def measurement_figures(params: Params | None = None) -> dict:
    """Every measured figure the Methods page quotes, as a flat-ish JSON-able dict.

    Keys: the flat-membrane noise floors (``flat_tilted_abs_curvature_p50_nm-1`` is the floor,
    ``..._robust_...`` the robust estimator's), the cylinder bias (``cylinder_curvature_bias``,
    relative, e.g. 0.15 = 15 % too curved), the effective protrusion sigmas
    (``protrusion_sigma_eff_published_nm``, ``protrusion_sigma_eff_calibrated_nm``), the iteration
    counts on the sinusoid meshes, and the inputs of each measurement.
    """
    params = Params() if params is None else params
    figures: dict = {"sigma_d_nm": params.protrusion_sigma_nm,
                     "protrusion_lambda": params.protrusion_lambda}
    figures.update(flat_noise_floor(params))
    figures.update(cylinder_bias(params))
    pub = effective_sigma(params, "published")
    cal = effective_sigma(params, "calibrated", wavelengths_nm=HELD_OUT_WAVELENGTHS_NM,
                          native_voxel_nm=HELD_OUT_NATIVE_VOXEL_NM)
    eff = walk_efficiency(params)
    figures.update({
        "protrusion_walk_efficiency": eff["efficiency"],
        "protrusion_sigma_eff_published_nm": pub["sigma_nm"],
        "protrusion_sigma_eff_calibrated_nm": cal["sigma_nm"],
        "protrusion_iterations_published": int(np.median(pub["iterations"])),
        "protrusion_iterations_calibrated": int(np.median(cal["iterations"])),
        "protrusion_mean_edge_nm": pub["mean_edge_nm"],
        "protrusion_wavelengths_nm": pub["wavelengths_nm"],
        "protrusion_attenuation_published": pub["attenuation"],
        "protrusion_sigma_eff_calibrated_fit_nm": eff["sigma_nm"],
        "protrusion_wavelengths_held_out_nm": cal["wavelengths_nm"],
        "protrusion_native_voxel_held_out_nm": HELD_OUT_NATIVE_VOXEL_NM,
        "protrusion_attenuation_calibrated": cal["attenuation"],
        "protrusion_sigma_by_wavelength_published_nm": pub["sigma_by_wavelength_nm"],
        "protrusion_sigma_by_wavelength_calibrated_nm": cal["sigma_by_wavelength_nm"],
        "params": dataclasses.asdict(params),
    })
    return figures
