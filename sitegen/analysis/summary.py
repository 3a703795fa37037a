"""Per-crop statistics: one row of ``results/membrane_topology_per_crop.csv`` (SPEC step 10).

Column names follow the published table (the compatibility contract), then the project's extras.

What is counted
---------------
The study's counts are read off its table: ``n_gap_kept`` is at most its patch mesh's vertex count
(10314 of 10315 for crop1033, with ``patch_faces`` = 19700 faces), and ``1 - n_gap_kept / nverts``
equals its ``gap_bounded_frac`` for every crop; so ``n_curvature_kept``, ``n_deviation_kept`` and
``n_gap_kept`` count *vertices* of the patch, and ``patch_faces``, ``gap_faces`` and
``total_faces`` count faces. The same here:

- patch vertices: the vertices of the patch faces;
- ``n_curvature_kept``: vertices of the patch faces kept by the sigma_d rule; ``n_deviation_kept``
  the same for the protrusion channel, equal with the published count (a calibrated count's
  wider smoothing widens its trim, see ``protrusion_trim_nm``);
- ``n_gap_kept``: patch vertices whose gap is not boundary-uncertain; ``gap_bounded_frac`` (bd-clip)
  = 1 - n_gap_kept / patch vertices; ``gap_faces``: patch faces whose three vertices keep a gap;
- ``ecs_facing_frac`` = patch_faces / total_faces (0.419 = 19700 / 47000 in the study's manifest);
- ``ecs_frac``: the crop's ECS *volume* fraction on its native grid (SPEC step 10).

Percentiles are numpy's default (linear interpolation) over the kept vertices with a defined value.
``frac_convex`` / ``frac_concave`` are the fractions of *all* kept vertices with H > 0 / H < 0, and
``frac_protrusion`` / ``frac_indent`` with d > 0 / d < 0, so a vertex with an undefined H (no area)
is in neither: in the study's table the two curvature fractions sum to 0.985-1 (crop1122: 0.985),
the deviation ones to exactly 1. Empty sets give NaN.

Adaptive gap colour range
-------------------------
The study stored ``gap_clim_nm`` = [0, hi] per crop: hi = 120 nm for 26 of its 55 crops, otherwise
a value between the crop's gap p90 and the maximum gap (e.g. crop1145: p90 270.6, clim 292.4,
max 354.5; crop1031: p90 45.3, max 469.5, clim 120). The rule here: lo = 0 and
hi = max(120 nm, p95 of the kept gap), rounded to 0.1 nm as the study stored it. 120 nm is the
floor so that crops with tight contacts share one scale; the p95 keeps a wide crop's range from
being set by its few largest gaps. Without a kept gap the range is [0, 120].
"""

from __future__ import annotations

import numpy as np

__all__ = ["PUBLISHED_COLUMNS", "GAP_CLIM_FLOOR_NM", "GAP_CLIM_PERCENTILE", "gap_colour_range",
           "channel_stats", "crop_stats"]

#: The published per-crop columns the analysis produces (the catalog gives crop, tissue, prep,
#: region_group and anatomy), in the published order.
PUBLISHED_COLUMNS = (
    "voxel_nm", "patch_faces", "ecs_frac", "gap_bounded_frac", "n_curvature_kept",
    "n_deviation_kept", "n_gap_kept", "curvature_p10_nm-1", "curvature_p50_nm-1",
    "curvature_p90_nm-1", "abs_curvature_p50_nm-1", "abs_curvature_p90_nm-1", "frac_convex",
    "frac_concave", "deviation_p10_nm", "deviation_p50_nm", "deviation_p90_nm",
    "abs_deviation_p50_nm", "abs_deviation_p90_nm", "frac_protrusion", "frac_indent",
    "gap_p10_nm", "gap_p50_nm", "gap_p90_nm",
)

#: Lower bound of the upper end of the gap colour range (nm), the study's common 120 nm.
GAP_CLIM_FLOOR_NM = 120.0
#: Percentile of the kept gap that sets the upper end when above the floor.
GAP_CLIM_PERCENTILE = 95.0


def _pct(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else float("nan")


def _frac(mask: np.ndarray) -> float:
    return float(np.mean(mask)) if len(mask) else float("nan")


def gap_colour_range(gap_kept_nm: np.ndarray) -> tuple[float, float]:
    """(lo, hi) of the gap colour scale (nm): (0, max(120, p95)), hi rounded to 0.1 nm."""
    g = np.asarray(gap_kept_nm, float)
    g = g[np.isfinite(g)]
    if not len(g):
        return 0.0, GAP_CLIM_FLOOR_NM
    return 0.0, round(max(GAP_CLIM_FLOOR_NM, float(np.percentile(g, GAP_CLIM_PERCENTILE))), 1)


def channel_stats(values: np.ndarray, *, name: str, unit: str, positive: str, negative: str,
                  suffix: str = "") -> dict:
    """p10/p50/p90 of a signed channel, p50/p90 of its magnitude, and its sign fractions.

    ``name`` is the published stem ('curvature' or 'deviation'), ``unit`` its suffix ('nm-1' or
    'nm'); ``suffix`` is inserted after the stem for a second estimator ('_robust').
    """
    every = np.asarray(values, float)
    v = every[np.isfinite(every)]
    stem = f"{name}{suffix}"
    return {
        f"{stem}_p10_{unit}": _pct(v, 10),
        f"{stem}_p50_{unit}": _pct(v, 50),
        f"{stem}_p90_{unit}": _pct(v, 90),
        f"abs_{stem}_p50_{unit}": _pct(np.abs(v), 50),
        f"abs_{stem}_p90_{unit}": _pct(np.abs(v), 90),
        # Over every kept vertex, as the study counted: an undefined value is in neither.
        f"{positive}{suffix}": _frac(every > 0),
        f"{negative}{suffix}": _frac(every < 0),
    }


def crop_stats(
    *, cell_id: int, faces: np.ndarray, curvature: np.ndarray, curvature_robust: np.ndarray,
    protrusion: np.ndarray, gap: np.ndarray, patch: np.ndarray, curvature_kept: np.ndarray,
    gap_kept: np.ndarray, deviation_kept: np.ndarray | None = None, voxel_size_nm, native_voxel_nm, coarse: bool, n_cells: int,
    ecs_volume_frac: float, extras: dict | None = None,
) -> dict:
    """The per-crop row (see the module docstring for every definition).

    Per-vertex channels are (V,) arrays over the whole cell mesh; ``patch``, ``curvature_kept``,
    ``deviation_kept`` (default: ``curvature_kept``) and ``gap_kept`` are (F,) face masks.
    """
    faces = np.asarray(faces)
    n_vertices = len(curvature)
    patch_v = _vertices_of(patch, faces, n_vertices)
    curv_v = _vertices_of(curvature_kept, faces, n_vertices)
    dev_v = curv_v if deviation_kept is None else _vertices_of(deviation_kept, faces, n_vertices)
    gap_v = patch_v & np.isfinite(gap)
    n_patch_v = int(patch_v.sum())
    n_gap_kept = int(gap_v.sum())
    patch_faces = int(np.count_nonzero(patch))
    total_faces = int(len(faces))
    vox = tuple(float(v) for v in voxel_size_nm)
    native = tuple(float(v) for v in native_voxel_nm)
    lo, hi = gap_colour_range(gap[gap_v])
    row = {
        "voxel_nm": max(vox),
        "patch_faces": patch_faces,
        "ecs_frac": float(ecs_volume_frac),
        "gap_bounded_frac": (1.0 - n_gap_kept / n_patch_v) if n_patch_v else float("nan"),
        "n_curvature_kept": int(curv_v.sum()),
        "n_deviation_kept": int(dev_v.sum()),
        "n_gap_kept": n_gap_kept,
    }
    row.update(channel_stats(curvature[curv_v], name="curvature", unit="nm-1",
                             positive="frac_convex", negative="frac_concave"))
    row.update(channel_stats(protrusion[dev_v], name="deviation", unit="nm",
                             positive="frac_protrusion", negative="frac_indent"))
    g = gap[gap_v]
    row.update({"gap_p10_nm": _pct(g, 10), "gap_p50_nm": _pct(g, 50), "gap_p90_nm": _pct(g, 90)})
    row.update({
        "cell_id": int(cell_id),
        "total_faces": total_faces,
        "ecs_facing_frac": patch_faces / total_faces if total_faces else float("nan"),
        "gap_faces": int(np.count_nonzero(gap_kept)),
        "patch_vertices": n_patch_v,
        "gap_clim_lo_nm": lo,
        "gap_clim_hi_nm": hi,
        # Ten significant digits: an edge the grid counts as coarser than the working one (by
        # more than 1e-9 of it) never reads as equal to it ('{:g}' printed 16.000001 as 16).
        "native_voxel_nm": ",".join(f"{v:.10g}" for v in native),
        "working_voxel_nm": ",".join(f"{v:.10g}" for v in vox),
        "coarse_flag": bool(coarse),
        "n_cells": int(n_cells),
    })
    row.update(channel_stats(curvature_robust[curv_v], name="curvature", unit="nm-1",
                             positive="frac_convex", negative="frac_concave", suffix="_robust"))
    if extras:
        row.update(extras)
    return row


def _vertices_of(face_mask, faces, n_vertices) -> np.ndarray:
    out = np.zeros(n_vertices, bool)
    out[faces[np.asarray(face_mask, bool)].ravel()] = True
    return out
