"""The per-crop membrane-topology pipeline ("Metric 8", SPEC section 1): arrays in, CropResult out.

The steps, in order, each in its own module:

1. cell choice (:mod:`.select`): the cell with the most cell-ECS voxel faces, ties to the lowest id;
2. working grid (:mod:`.grid`): 16 nm, block mean + 0.5 for masks, block majority for ids;
3. surface (:mod:`.surface`): the cell's box + pad, Gaussian sigma 1.5 voxels, marching cubes 0.5;
4. sign calibration (:func:`.curvature.calibrate_sign`, a 400 nm sphere must come out convex);
5. H, published cotangent estimator and the robust one (:mod:`.curvature`);
6. protrusion d (:mod:`.protrusion`), random-walk smoothing at sigma_d = 60 nm;
7. contact gap g (:mod:`.gap`), EDT of "not another cell", sampled on the ECS side;
8. ECS-facing patch (:mod:`.patch`);
9. volume-boundary rules: gap g > d_wall dropped (bd-clip); curvature and protrusion faces within
   sigma_d of a volume face dropped;
10. per-crop statistics (:mod:`.summary`).

Normals: the outward normal used by d and g is the area-weighted vertex normal times the calibrated
sign, so all three channels share one sign convention, fixed by the sphere (convex = bulging into
the ECS: H > 0; d > 0 sticks out into the ECS; g is sampled on the ECS side).
"""

from __future__ import annotations

import functools
import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from ..errors import AnalysisError
from . import curvature as _curv
from .gap import contact_gap, wall_distance_nm
from .grid import cell_mask_on_grid, to_working_grid
from .params import Params
from .patch import patch_faces, vertices_of
from .protrusion import edge_adjacency, protrusion, published_iterations
from .select import cell_ids_present, choose_cell
from .summary import crop_stats
from .surface import mesh_mask

__all__ = ["CropResult", "analyze_crop", "validate_inputs"]


@dataclass(frozen=True)
class CropResult:
    """One crop's chosen cell: its mesh, per-vertex channels, patch and per-crop statistics.

    Attributes
    ----------
    cell_id : int
        The analysed cell.
    vertices_nm : (V, 3) float64
        The whole cell's mesh vertices, z, y, x, in nm, in the crop's physical frame.
    faces : (F, 3) int64
        Triangles, wound outward.
    curvature : (V,) float64
        Published signed mean curvature H (1/nm, cotangent estimator), convex > 0.
    curvature_robust : (V,) float64
        The robust estimator's H (1/nm), same sign convention.
    protrusion : (V,) float64
        d (nm): > 0 sticks out into the ECS, < 0 indentation.
    gap : (V,) float64
        Contact gap g (nm); NaN where boundary-uncertain (g > d_wall) or without another cell.
    patch : (F,) bool
        Faces of the ECS-facing patch (cap faces at the volume faces removed).
    curvature_kept : (F,) bool
        Patch faces kept in the curvature channel (no vertex within sigma_d of a volume face).
    deviation_kept : (F,) bool
        Patch faces kept in the protrusion channel: the same rule with the trim widened by
        sqrt(N / N_published) (``stats['protrusion_trim_nm']``), so equal to ``curvature_kept``
        with the published count.
    gap_kept : (F,) bool
        Patch faces kept in the gap channel (all three vertices have a gap).
    ecs_facing : (V,) bool
        Vertices ECS-facing after the ring dilation.
    stats : mapping
        The per-crop row (:func:`sitegen.analysis.summary.crop_stats`).
    timings_s : mapping
        Seconds per stage (for benchmarks; not part of the results).
    diagnostics : mapping
        How the work was done (``edt_voxels``, ``edt_passes`` of the restricted distance
        transform); not part of the results, which do not depend on it.
    """

    cell_id: int
    vertices_nm: np.ndarray
    faces: np.ndarray
    curvature: np.ndarray
    curvature_robust: np.ndarray
    protrusion: np.ndarray
    gap: np.ndarray
    patch: np.ndarray
    curvature_kept: np.ndarray
    deviation_kept: np.ndarray
    gap_kept: np.ndarray
    ecs_facing: np.ndarray
    stats: Mapping[str, Any]
    timings_s: Mapping[str, float] = field(default_factory=dict, compare=False)
    diagnostics: Mapping[str, Any] = field(default_factory=dict, compare=False)

    def submesh(self, face_mask: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The mesh cut to ``face_mask`` (default: the patch), vertices renumbered.

        Returns a dict with ``vertices_nm``, ``faces``, the per-vertex channels restricted to the
        kept vertices and ``vertex_index`` (their indices in the whole mesh).
        """
        mask = self.patch if face_mask is None else np.asarray(face_mask, bool)
        used = vertices_of(mask, self.faces, len(self.vertices_nm))
        index = np.flatnonzero(used)
        remap = np.full(len(self.vertices_nm), -1, np.int64)
        remap[index] = np.arange(len(index))
        return {
            "vertices_nm": self.vertices_nm[index],
            "faces": remap[self.faces[mask]],
            "curvature": self.curvature[index],
            "curvature_robust": self.curvature_robust[index],
            "protrusion": self.protrusion[index],
            "gap": self.gap[index],
            "vertex_index": index,
        }


def validate_inputs(cells, ecs, voxel_size_nm, offset_nm):
    """Coerce and check the crop's arrays and geometry before any work (raises AnalysisError)."""
    cells = np.asarray(cells)
    ecs = np.asarray(ecs)
    if cells.ndim != 3:
        raise AnalysisError(f"cells must be a 3-D (Z, Y, X) array, got shape {cells.shape}")
    if ecs.shape != cells.shape:
        raise AnalysisError(f"ecs has shape {ecs.shape}, cells {cells.shape}: they must match")
    if min(cells.shape) < 2:
        raise AnalysisError(
            f"the crop must be at least 2 voxels along every axis, got {cells.shape} (the "
            "shape of its 'cell' and 'ecs' arrays)")
    if not np.issubdtype(cells.dtype, np.integer):
        raise AnalysisError(f"cells must hold integer ids, got dtype {cells.dtype}")
    if ecs.dtype != bool:
        if not np.issubdtype(ecs.dtype, np.integer) or ecs.min() < 0 or ecs.max() > 1:
            raise AnalysisError(f"ecs must be a bool (or 0/1) mask, got dtype {ecs.dtype}")
        ecs = ecs.astype(bool)
    if cells.dtype.kind == "i" and cells.min() < 0:
        raise AnalysisError(f"the 'cell' labels hold a negative id ({cells.min()}); ids are "
                            "0 (no cell) or positive")
    if cells.dtype.kind == "u" and cells.dtype.itemsize == 8 and int(cells.max()) >= 2**63:
        # Ids are handled as int64 (they index tables and name mesh segments).
        raise AnalysisError(f"the 'cell' labels hold an id of 2^63 or more ({int(cells.max())}); "
                            "ids must fit a signed 64-bit integer")
    vox = np.broadcast_to(np.asarray(voxel_size_nm, dtype=float), (3,)) \
        if np.ndim(voxel_size_nm) == 0 else np.asarray(voxel_size_nm, dtype=float)
    if vox.shape != (3,) or not np.all(np.isfinite(vox)) or not np.all(vox > 0):
        raise AnalysisError(
            f"voxel_size_nm must be three positive numbers (z, y, x), got {voxel_size_nm!r}")
    off = np.asarray(offset_nm, dtype=float)
    if off.shape != (3,) or not np.all(np.isfinite(off)):
        raise AnalysisError(f"offset_nm must be three finite numbers (z, y, x), got {offset_nm!r}")
    return np.ascontiguousarray(cells), np.ascontiguousarray(ecs), tuple(vox), tuple(off)


_BACKGROUND: dict[int, ThreadPoolExecutor] = {}


def _background() -> ThreadPoolExecutor:
    """This process's one background thread for the robust curvature (see analyze_crop).

    Keyed by process id: a process forked from one whose executor already has a thread inherits
    the executor but not the thread, and would wait for it forever.
    """
    pid = os.getpid()
    if pid not in _BACKGROUND:
        _BACKGROUND[pid] = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sitegen-robust-h")
    return _BACKGROUND[pid]


@functools.lru_cache(maxsize=8)
def _calibrated_sign(params: Params) -> float:
    return float(_curv.calibrate_sign(params))


def _grid_words(voxel_nm, params: Params) -> str:
    """The grid a crop was analysed on, as an error names it: "16 nm working grid", or, for a
    crop coarser than the working voxel (kept at its own edge on those axes), "crop's own
    100 nm grid" ("32 x 16 x 16 nm" where its edges differ)."""
    edges = [float(v) for v in voxel_nm]
    if all(math.isclose(v, params.working_voxel_nm, rel_tol=1e-9) for v in edges):
        return f"{params.working_voxel_nm:g} nm working grid"
    size = (f"{edges[0]:g}" if len(set(edges)) == 1 else " x ".join(f"{v:g}" for v in edges))
    return (f"crop's own {size} nm grid (coarser than the {params.working_voxel_nm:g} nm "
            "working voxel)")


def analyze_crop(
    cells, ecs, voxel_size_nm, *, offset_nm=(0.0, 0.0, 0.0), cell_id: int | None = None,
    params: Params | None = None,
) -> CropResult:
    """Analyse one crop: mesh the chosen cell's membrane and measure H, d and g on its ECS patch.

    Parameters
    ----------
    cells : (Z, Y, X) integer array
        Instance ids on the native grid, 0 = no cell.
    ecs : (Z, Y, X) bool array
        Extracellular space on the native grid (the study counts basement membrane as ECS).
    voxel_size_nm : (3,) floats or float
        Native voxel edges, z, y, x, in nm (may differ per axis).
    offset_nm : (3,) floats
        Physical position of the corner of voxel 0, z, y, x, in nm (the OME-NGFF translation minus
        half a voxel).
    cell_id : int, optional
        Analyse this cell instead of the one with the largest cell-ECS interface.
    params : Params, optional
        Pipeline parameters; defaults equal the published study's (SPEC section 1): 16 nm working
        grid, threshold 0.5, Gaussian sigma 1.5 voxels, iso-level 0.5, pad 4 voxels, 400 nm
        calibration sphere, sigma_d 60 nm, lambda 0.5, published iteration count, ECS within 1
        voxel, 2 dilation rings, 50 % of a face's vertices, caps trimmed within 2 voxels, robust
        curvature over a ball of 4 median edge lengths.

    Returns
    -------
    CropResult

    Raises
    ------
    AnalysisError
        For malformed input, a crop without a cell or without cell-ECS contact, a named cell that
        is absent, or a cell too small to surface on the working grid.

    Notes
    -----
    The masks are taken as they are: an ECS mask that covers most of the cells (exported
    inverted, or the wrong class) is analysed, since every cell then touches "ECS". The build
    refuses such a crop when it reads it (``sitegen.build.OVERLAP_REFUSE_FRACTION``), before it
    calls this function.
    """
    params = Params() if params is None else params
    timings: dict[str, float] = {}
    clock = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[name] = now - clock
        clock = now

    cells, ecs, native_vox, offset = validate_inputs(cells, ecs, voxel_size_nm, offset_nm)
    ids = cell_ids_present(cells)
    cid, _ = choose_cell(cells, ecs, cell_id, ids=ids)
    lap("select")

    grid = to_working_grid(cells, ecs, native_vox, working_voxel_nm=params.working_voxel_nm,
                           threshold=params.downsample_threshold)
    mask, origin = cell_mask_on_grid(cells, cid, grid, params.downsample_threshold)
    if not mask.any():
        raise AnalysisError(
            f"cell {cid} vanishes on the {_grid_words(grid.voxel_size_nm, params)} "
            f"(smaller than half a voxel of it everywhere)"
        )
    vox = np.asarray(grid.voxel_size_nm, float)
    lap("grid")

    box_corner = np.asarray(offset) + np.asarray(origin) * vox
    try:
        verts, faces = mesh_mask(mask, vox, offset_nm=box_corner,
                                 sigma_vox=params.surface_sigma_vox, level=params.surface_level,
                                 pad=params.bbox_pad_vox)
    except ValueError as exc:
        raise AnalysisError(f"cell {cid} cannot be surfaced: {exc}") from None
    lap("surface")

    sign = _calibrated_sign(params)
    lap("sign")
    # The robust estimator's neighbour search needs only the vertices: it starts now, on the
    # background thread (see below), and overlaps the published curvature as well.
    radius = params.robust_rings * _curv.median_edge_length(verts, faces)
    pairs = _background().submit(_curv.ball_pairs, verts, radius) if radius > 0 else None
    terms = _curv.cotan_terms(verts, faces)  # shared by both estimators and the normals
    normals = sign * terms.normal
    h_pub = sign * _curv.cotan_mean_curvature(verts, faces, terms=terms)
    lap("curvature")
    # The robust estimator is the longest mesh stage and shares nothing with protrusion, gap and
    # patch: run it on a second thread (its KD-tree search and numpy work release the GIL), so the
    # two cores overlap it with those stages. "curvature_robust" then times only the wait. The
    # thread is one, so this job runs after the pair search above and waits on nothing.
    # Only vertices the curvature channel keeps (beyond sigma_d of the faces) are pooled.
    d_wall = wall_distance_nm(verts, offset, grid.extent_nm)
    robust = _background().submit(
        lambda: _curv.robust_mean_curvature(
            verts, faces, radius_nm=radius, pooled=d_wall > params.protrusion_sigma_nm,
            terms=terms, pairs=None if pairs is None else pairs.result()))

    adjacency = edge_adjacency(faces, len(verts))
    efficiency = 1.0
    if params.protrusion_iterations == "calibrated":
        from .calibration import walk_efficiency  # measured once per parameter set (cached)

        efficiency = walk_efficiency(params)["efficiency"]
    d, n_iter, h_edge = protrusion(verts, faces, normals, sigma_nm=params.protrusion_sigma_nm,
                                   lam=params.protrusion_lambda,
                                   iterations=params.protrusion_iterations, adjacency=adjacency,
                                   efficiency=efficiency)
    lap("protrusion")

    extent = grid.extent_nm
    others = bool(np.any(ids != cid))
    gap, _, gap_info = contact_gap(verts, normals, grid.cells, cid, vox, offset_nm=offset,
                                   extent_nm=extent, others_present=others)
    lap("gap")

    patch, _, facing = patch_faces(
        verts, faces, grid.ecs, vox, offset_nm=offset, extent_nm=extent,
        radius_vox=params.ecs_facing_radius_vox, rings=params.ecs_dilate_rings,
        frac=params.patch_face_vertex_frac, cap_trim_vox=params.cap_trim_vox, adjacency=adjacency,
    )
    near_band = d_wall <= params.protrusion_sigma_nm
    curv_kept = patch & ~near_band[faces].any(axis=1)
    # The protrusion channel's trim follows its smoothing's reach, which grows as sqrt(N): SPEC's
    # sigma_d for the published count, wider for a calibrated count (about 5x the iterations,
    # whose walk carries the cap's bend some 140 nm in; measured on a flat slab).
    n_pub = published_iterations(params.protrusion_sigma_nm, h_edge, params.protrusion_lambda)
    dev_trim = params.protrusion_sigma_nm * math.sqrt(max(1.0, n_iter / n_pub))
    dev_kept = patch & ~(d_wall <= dev_trim)[faces].any(axis=1)
    gap_kept = patch & np.isfinite(gap)[faces].all(axis=1)
    if not patch.any():
        # The cell touches the ECS in the native voxels (choose_cell), but on the working grid
        # no face of its surface is ECS-facing away from the volume's faces: every statistic
        # would be of nothing.
        n_ecs = int(np.count_nonzero(grid.ecs))
        # No point of the crop lies farther from its faces than half its smallest extent: a cap
        # trim that wide leaves no face of any cell, which is the setting's doing, not the
        # cell's (whose catalog column the build would point to).
        reach = min(e / v for e, v in zip(extent, vox)) / 2
        if params.cap_trim_vox >= reach:
            raise AnalysisError(
                f"[analysis] cap_trim_vox = {params.cap_trim_vox:g} voxels leaves no membrane: "
                f"no point of the crop is farther than {reach:g} voxels from its faces on the "
                f"{_grid_words(vox, params)}, half its smallest extent; lower cap_trim_vox "
                "(the study's: 2)")
        why = ("no ECS voxel is left on that grid: ECS thinner than half a working voxel "
               "vanishes when the crop is brought to it" if n_ecs == 0
               else f"the ECS holds {n_ecs} voxel(s) of that grid")
        raise AnalysisError(
            f"cell {cid} has no ECS-facing membrane on the {_grid_words(vox, params)}: "
            f"none of its {len(faces)} surface faces lies both within "
            f"{params.ecs_facing_radius_vox:g} voxel(s) of an ECS voxel "
            f"([analysis] ecs_facing_radius_vox) and farther than {params.cap_trim_vox:g} "
            f"voxels from the volume's faces ([analysis] cap_trim_vox) ({why})")
    lap("patch")
    h_rob = sign * robust.result()
    lap("curvature_robust")

    stats = crop_stats(
        cell_id=cid, faces=faces, curvature=h_pub, curvature_robust=h_rob, protrusion=d, gap=gap,
        patch=patch, curvature_kept=curv_kept, deviation_kept=dev_kept, gap_kept=gap_kept,
        voxel_size_nm=vox,
        native_voxel_nm=native_vox, coarse=grid.coarse, n_cells=len(ids),
        ecs_volume_frac=float(np.count_nonzero(ecs)) / ecs.size,
        extras={
            "protrusion_iterations": int(n_iter),
            "protrusion_iterations_rule": str(params.protrusion_iterations),
            "protrusion_trim_nm": float(dev_trim),
            "mean_edge_nm": float(h_edge),
            "edt_voxels": int(gap_info["edt_voxels"]),
            # Annotation check: a voxel should be a cell or ECS, not both. Such voxels are kept
            # in both masks as annotated; their count says whether that choice matters.
            "ecs_cell_overlap_voxels": int(np.count_nonzero(ecs & (cells != 0))),
        },
    )
    lap("stats")
    return CropResult(
        cell_id=cid, vertices_nm=verts, faces=faces, curvature=h_pub, curvature_robust=h_rob,
        protrusion=d, gap=gap, patch=patch, curvature_kept=curv_kept, deviation_kept=dev_kept,
        gap_kept=gap_kept, ecs_facing=facing, stats=stats, timings_s=timings,
        diagnostics={"edt_voxels": int(gap_info["edt_voxels"]),
                     "edt_passes": int(gap_info["edt_passes"])},
    )
