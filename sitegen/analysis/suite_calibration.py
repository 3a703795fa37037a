"""The wider suite's own measured figures, on phantoms whose answer is known (SPEC section 2).

The Methods page says how far the suite's membrane measures can be trusted: how rough a flat
membrane reads, how well a sinusoid's roughness follows the Gaussian prediction, how flat a flat
membrane reads in the curvature shares, and how much a voxel-face count overstates a smooth
membrane's area. Those answers depend on the configured ``[suite]`` table (its scales and flat
cut) and on ``[analysis] surface_sigma_vox``, so the build measures them at the configured values
and keeps them in the store with the Metric 8 figures (:func:`suite_figures`); the page quotes
the store, never a typed number.

The phantoms are drawn at 8 nm, the study's common (matched) voxel:

* a flat membrane tilted to the grid (the ``tilted_slab`` phantom, the one the Metric 8 floor is
  measured on), whose roughness at every scale and whose curvature shares are the suite's floor:
  a flat membrane has no roughness and is all flat, so whatever it reads is the staircase of the
  grid seen through the method;
* a sinusoidal membrane (wavelength 480 nm, amplitude 24 nm): a Gaussian of sigma s keeps
  ``exp(-2 pi^2 s^2 / L^2)`` of a ripple of wavelength L, so a ripple of amplitude A that the
  surface's own Gaussian s0 has already smoothed has, at scale s, the RMS deviation
  ``A |1 - keep(s) / keep(s0)| / sqrt(2)``. A is fitted by least squares to the meshed surface's
  own vertices (the binary mask does not hold a 24 nm cosine exactly), so the figure judges the
  smoothing, not the digitisation;
* a digitised ball (radius 480 nm), whose voxel-face area over 4 pi R^2 should be 3/2, the mean
  of |n_x| + |n_y| + |n_z| over directions.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .. import phantoms
from . import roughness
from .suite import SuiteParams, surface_to_volume

__all__ = ["SUITE_FIGURE_KEYS", "suite_figures", "VOXEL_NM", "SINUSOID_WAVELENGTH_NM",
           "SINUSOID_AMPLITUDE_NM", "SPHERE_RADIUS_NM"]

#: Voxel of the suite's test phantoms (nm): the study's matched voxel.
VOXEL_NM = 8.0
#: The sinusoidal membrane: wavelength and amplitude (nm), several voxels high and long against
#: the largest of the study's scales (a 120 nm blur keeps 29 % of it, exp(-2 pi^2 s^2 / L^2)).
SINUSOID_WAVELENGTH_NM = 480.0
SINUSOID_AMPLITUDE_NM = 24.0
#: Radius of the digitised ball (nm): 60 voxels, so the count of faces is a smooth average.
SPHERE_RADIUS_NM = 480.0

#: The keys :func:`suite_figures` returns (every one prefixed ``suite_``, so that they share the
#: manifest's figures with :data:`sitegen.analysis.calibration.FIGURE_KEYS` without a clash).
SUITE_FIGURE_KEYS = frozenset({
    "suite_voxel_nm", "suite_scales_nm",
    "suite_tilted_roughness_nm", "suite_tilted_roughness_max_nm",
    "suite_tilted_fraction_flat", "suite_tilted_fraction_convex", "suite_tilted_fraction_concave",
    "suite_sinusoid_wavelength_nm", "suite_sinusoid_amplitude_nm",
    "suite_sinusoid_mesh_amplitude_nm", "suite_sinusoid_roughness_nm",
    "suite_sinusoid_predicted_nm", "suite_sinusoid_error_max",
    "suite_sphere_radius_nm", "suite_sphere_area_factor",
})


def _roughness(row: dict, scales: tuple[float, ...]) -> list[float]:
    return [float(row[f"roughness_rms_nm_p{s:g}"]) for s in scales]


def _mesh_amplitude(mask: np.ndarray, sigma_vox: float, wavelength_nm: float,
                    membrane_z_nm: float, amplitude_nm: float) -> float:
    """The amplitude of the cosine along x that the meshed upper membrane of ``mask`` holds
    (least squares over the vertices within three amplitudes of the membrane's mean height)."""
    surface = roughness._cell_surface(mask, sigma_vox)
    if surface is None:
        return math.nan
    verts_nm = surface[0] * VOXEL_NM
    top = verts_nm[verts_nm[:, 0] > membrane_z_nm - 3 * amplitude_nm]
    # Vertices sit in the voxel-centre frame; the phantom's cosine is drawn from the crop's corner.
    x = top[:, 2] + VOXEL_NM / 2
    phase = 2 * np.pi * x / wavelength_nm
    design = np.c_[np.ones_like(x), np.cos(phase), np.sin(phase)]
    coef, *_ = np.linalg.lstsq(design, top[:, 0], rcond=None)
    return float(math.hypot(coef[1], coef[2]))


def suite_figures(params: SuiteParams | None = None,
                  surface_sigma_vox: float = roughness.SURFACE_SIGMA_VOX) -> dict[str, Any]:
    """The suite's figures at ``params`` and the surface's Gaussian ``surface_sigma_vox``.

    Keys (:data:`SUITE_FIGURE_KEYS`): ``suite_tilted_roughness_nm`` (one value per scale of
    ``suite_scales_nm``) and its maximum, the floor of the roughness; ``suite_tilted_fraction_*``,
    the curvature shares of that flat membrane at the configured flat cut (a fraction, 0.76 =
    76 % flat); ``suite_sinusoid_roughness_nm`` against ``suite_sinusoid_predicted_nm`` from the
    mesh's own amplitude, and ``suite_sinusoid_error_max`` the largest |relative difference| over
    the scales; ``suite_sphere_area_factor``, voxel-face area over 4 pi R^2 (3/2 expected).
    A figure the method cannot give at these parameters (a scale the membrane is too small for)
    is None, which the pages print as ``n/a``.
    """
    params = SuiteParams() if params is None else params
    sigma = float(surface_sigma_vox)
    vox = (VOXEL_NM,) * 3
    scales = tuple(float(s) for s in params.roughness_scales_nm)

    tilted = phantoms.make("tilted_slab", voxel_nm=VOXEL_NM)
    row = roughness.membrane_topology(tilted.cells, tilted.ecs, vox, params,
                                      surface_sigma_vox=sigma)
    tilted_rough = _roughness(row, scales)
    finite = [v for v in tilted_rough if math.isfinite(v)]

    wavy = phantoms.make("wavy_slab", amplitude_nm=SINUSOID_AMPLITUDE_NM,
                         wavelength_nm=SINUSOID_WAVELENGTH_NM, thickness_nm=320.0,
                         width_nm=960.0, above_nm=480.0, voxel_nm=VOXEL_NM)
    wavy_row = roughness.membrane_topology(wavy.cells, wavy.ecs, vox, params,
                                           surface_sigma_vox=sigma)
    amplitude = _mesh_amplitude(wavy.cells == 1, sigma, SINUSOID_WAVELENGTH_NM,
                                float(wavy.truth["membrane_z_nm"]), SINUSOID_AMPLITUDE_NM)

    def keep(s: float) -> float:
        return math.exp(-2 * math.pi ** 2 * s ** 2 / SINUSOID_WAVELENGTH_NM ** 2)

    # Below the surface's own Gaussian (s < s0) the membrane smoothed at s keeps more of the
    # ripple than the mesh does, and the deviation is as large the other way: its amplitude is
    # A |1 - keep(s) / keep(s0)|, so every scale is judged.
    s0 = sigma * VOXEL_NM
    predicted = [amplitude * abs(1 - keep(s) / keep(s0)) / math.sqrt(2) for s in scales]
    got = _roughness(wavy_row, scales)
    errors = [abs(g / p - 1) for g, p in zip(got, predicted) if math.isfinite(g) and p > 0]

    n = int(2 * SPHERE_RADIUS_NM / VOXEL_NM) + 6
    z, y, x = np.indices((n, n, n)) * VOXEL_NM
    c = n / 2 * VOXEL_NM
    ball = (((z - c) ** 2 + (y - c) ** 2 + (x - c) ** 2) <= SPHERE_RADIUS_NM ** 2).astype(np.uint32)
    # The factor is the count's own, whatever size cut [suite] sets: every cell counts here
    # (a cut above the ball's 0.46 um^3 read 0).
    faces = surface_to_volume(ball, ball == 0, vox,
                              params=dataclasses.replace(params, min_cell_volume_nm3=1.0))

    figures = {
        "suite_voxel_nm": VOXEL_NM,
        "suite_scales_nm": list(scales),
        "suite_tilted_roughness_nm": tilted_rough,
        "suite_tilted_roughness_max_nm": max(finite) if finite else math.nan,
        "suite_tilted_fraction_flat": float(row["fraction_flat"]),
        "suite_tilted_fraction_convex": float(row["fraction_convex"]),
        "suite_tilted_fraction_concave": float(row["fraction_concave"]),
        "suite_sinusoid_wavelength_nm": SINUSOID_WAVELENGTH_NM,
        "suite_sinusoid_amplitude_nm": SINUSOID_AMPLITUDE_NM,
        "suite_sinusoid_mesh_amplitude_nm": amplitude,
        "suite_sinusoid_roughness_nm": got,
        "suite_sinusoid_predicted_nm": predicted,
        "suite_sinusoid_error_max": max(errors) if errors else math.nan,
        "suite_sphere_radius_nm": SPHERE_RADIUS_NM,
        "suite_sphere_area_factor": float(faces["total_ecs_facing_sa_nm2"])
        / (4 * math.pi * SPHERE_RADIUS_NM ** 2),
    }
    return {k: _finite(v) for k, v in figures.items()}


def _finite(value: Any) -> Any:
    """NaN as None (JSON has no NaN), in lists too."""
    if isinstance(value, list):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
