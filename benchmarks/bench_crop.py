"""Benchmark of the per-crop analysis (issue 3): per-stage seconds, peak memory, and a speed-up
against a straightforward reference, on a tissue phantom.

Usage::

    .venv/bin/python benchmarks/bench_crop.py                 # 256^3 working voxels, 40 cells
    .venv/bin/python benchmarks/bench_crop.py --size 384 --no-reference   # the memory check

The phantom is ``packed_cells`` at 16 nm native (so the working grid is the native grid), about
``size`` voxels a side, cached under the system's temporary folder because building it takes far
longer than analysing it. Reading is excluded: the arrays are in memory before the clock starts.

The reference runs the same mathematics without restricting the work to the chosen cell's
neighbourhood, as a first implementation would: interface counts from shifted copies of the whole
crop and ``np.unique``; the whole crop's mask smoothed and surfaced; SciPy's single-threaded
``distance_transform_edt`` of "not another cell" over the whole crop; the ECS dilated over the whole
crop for the patch. Curvature and protrusion work on the mesh alone, so both sides run the same
code there. The script checks that both give the same mesh and the same gaps.

Targets (issue 3): analysis < 1.0 s on the 2-core machine and >= 5x faster than the reference;
peak memory for a 384^3 crop < 1.5 GB.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
from scipy import ndimage

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sitegen import phantoms  # noqa: E402
from sitegen.analysis import Params, analyze_crop  # noqa: E402
from sitegen.analysis import curvature as curv  # noqa: E402
from sitegen.analysis.gap import sample_voxels, wall_distance_nm  # noqa: E402
from sitegen.analysis.patch import (dilate_on_mesh, faces_with_fraction,  # noqa: E402
                                    wall_distance_vox)
from sitegen.analysis.protrusion import edge_adjacency, protrusion  # noqa: E402
from sitegen.analysis.surface import mesh_mask  # noqa: E402


def load_phantom(size: int, n_cells: int, seed: int, cache: bool):
    path = Path(tempfile.gettempdir()) / f"sitegen-bench-{size}-{n_cells}-{seed}.npz"
    if cache and path.exists():
        z = np.load(path)
        return z["cells"], z["ecs"], tuple(z["vox"]), tuple(z["off"]), 0.0
    t = time.perf_counter()
    ph = phantoms.make("packed_cells", n_cells=n_cells, size_nm=size * 16.0, gap_nm=40.0,
                       gap_log_sd=0.4, voxel_nm=16.0, seed=seed)
    built = time.perf_counter() - t
    if cache:
        np.savez(path, cells=ph.cells, ecs=ph.ecs, vox=ph.voxel_size_nm, off=ph.offset_nm)
    return ph.cells, ph.ecs, ph.voxel_size_nm, ph.offset_nm, built


def reference(cells, ecs, vox, offset, params: Params) -> tuple[dict, dict]:
    """The straightforward pipeline, stage by stage (seconds) and its results."""
    t: dict[str, float] = {}
    clock = time.perf_counter()

    def lap(name):
        nonlocal clock
        now = time.perf_counter()
        t[name] = now - clock
        clock = now

    counts = np.zeros(int(cells.max()) + 1, np.int64)
    for axis in range(3):
        n = cells.shape[axis]
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis], hi[axis] = slice(0, n - 1), slice(1, n)
        for c_sl, e_sl in ((lo, hi), (hi, lo)):
            touching = np.where(ecs[tuple(e_sl)], cells[tuple(c_sl)], 0)
            labels, k = np.unique(touching, return_counts=True)
            counts[labels] += k
    counts[0] = 0
    cid = int(np.argmax(counts))
    lap("select")
    verts, faces = mesh_mask(cells == cid, vox, offset_nm=offset,
                             sigma_vox=params.surface_sigma_vox, level=params.surface_level,
                             pad=params.bbox_pad_vox)
    lap("surface")
    sign = curv.calibrate_sign(params)
    normals = sign * curv.vertex_normals(verts, faces)
    h = sign * curv.cotan_mean_curvature(verts, faces)
    lap("curvature")
    hr = sign * curv.robust_mean_curvature(verts, faces, rings=params.robust_rings)
    lap("curvature_robust")
    adj = edge_adjacency(faces, len(verts))
    d, _, _ = protrusion(verts, faces, normals, sigma_nm=params.protrusion_sigma_nm,
                         lam=params.protrusion_lambda, adjacency=adj)
    lap("protrusion")
    not_other = (cells == 0) | (cells == cid)
    field = ndimage.distance_transform_edt(not_other, sampling=vox)
    idx = sample_voxels(verts, normals, vox, offset, cells.shape)
    g = field[idx[:, 0], idx[:, 1], idx[:, 2]]
    extent = np.asarray(cells.shape) * np.asarray(vox)
    gap = np.where(g <= wall_distance_nm(verts, offset, extent), g, np.nan)
    lap("gap")
    near = ndimage.binary_dilation(ecs, structure=np.ones((3, 3, 3), bool))
    u = np.rint((verts - np.asarray(offset)) / np.asarray(vox) - 0.5).astype(int)
    u = np.clip(u, 0, np.asarray(cells.shape) - 1)
    facing = dilate_on_mesh(near[u[:, 0], u[:, 1], u[:, 2]], faces, params.ecs_dilate_rings,
                            adjacency=adj)
    patch = faces_with_fraction(facing, faces, params.patch_face_vertex_frac)
    patch &= ~(wall_distance_vox(verts, offset, extent, vox) <= params.cap_trim_vox)[faces].any(1)
    lap("patch")
    return t, {"cell_id": cid, "vertices": verts, "faces": faces, "gap": gap, "patch": patch,
               "curvature": h, "curvature_robust": hr, "protrusion": d}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=256, help="working voxels per side (default 256)")
    ap.add_argument("--cells", type=int, default=40, help="cells in the phantom (default 40)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3, help="timed analysis runs (default 3)")
    ap.add_argument("--no-reference", action="store_true", help="skip the reference pipeline")
    ap.add_argument("--no-cache", action="store_true", help="rebuild the phantom")
    args = ap.parse_args(argv)

    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} "
          f"(1/5/15 min), {os.cpu_count()} CPUs")
    cells, ecs, vox, offset, built = load_phantom(args.size, args.cells, args.seed,
                                                  not args.no_cache)
    print(f"phantom: packed_cells {cells.shape} at {vox[0]:g} nm, "
          f"{len(np.unique(cells[::4, ::4, ::4])) - 1}+ cells, ECS {ecs.mean():.3f}"
          + (f", built in {built:.1f} s" if built else ", from cache"))
    params = Params()

    # Peak memory of one analysis (numpy reports its buffers to tracemalloc).
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    first = time.perf_counter()
    res = analyze_crop(cells, ecs, vox, offset_nm=offset, params=params)
    first = time.perf_counter() - first
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    input_mb = (cells.nbytes + ecs.nbytes) / 2**20
    print(f"first run (traced, includes the cached sign calibration): {first:.3f} s")
    print(f"peak memory of the analysis above its input: {peak / 2**20:.0f} MiB "
          f"(input arrays {input_mb:.0f} MiB; total {peak / 2**20 + input_mb:.0f} MiB)")

    runs = []
    for _ in range(args.repeat):
        t = time.perf_counter()
        res = analyze_crop(cells, ecs, vox, offset_nm=offset, params=params)
        runs.append((time.perf_counter() - t, dict(res.timings_s)))
    totals = [r[0] for r in runs]
    best = min(runs, key=lambda r: r[0])
    print(f"\nanalysis: cell {res.cell_id}, {len(res.vertices_nm)} vertices, "
          f"{len(res.faces)} faces, "
          f"patch {res.stats['patch_faces']} faces, "
          f"EDT over {res.diagnostics['edt_voxels']} voxels "
          f"({res.diagnostics['edt_voxels'] / cells.size:.1%} of the crop, "
          f"{res.diagnostics['edt_passes']} pass)")
    print(f"{'stage':<18}{'best run (s)':>14}")
    for name, sec in best[1].items():
        print(f"{name:<18}{sec:>14.3f}")
    print(f"{'TOTAL':<18}{best[0]:>14.3f}   (median of {len(totals)}: "
          f"{statistics.median(totals):.3f} s, all: {', '.join(f'{x:.3f}' for x in totals)})")

    if not args.no_reference:
        t = time.perf_counter()
        ref_t, ref = reference(cells, ecs, vox, offset, params)
        ref_total = time.perf_counter() - t
        print("\nreference (whole crop, scipy EDT):")
        for name, sec in ref_t.items():
            print(f"{name:<18}{sec:>14.3f}")
        print(f"{'TOTAL':<18}{ref_total:>14.3f}")
        same_mesh = (ref["cell_id"] == res.cell_id and ref["faces"].shape == res.faces.shape
                     and np.allclose(ref["vertices"], res.vertices_nm, atol=1e-6))
        gap_ok = np.allclose(ref["gap"], res.gap, equal_nan=True, atol=1e-3)
        print(f"same cell and mesh: {same_mesh}; same gaps (NaN included): {gap_ok}; "
              f"patch agreement {np.mean(ref['patch'] == res.patch):.4f}")
        print(f"speed-up (reference / best run): {ref_total / best[0]:.1f}x; "
              f"gap stage alone {ref_t['gap'] / best[1]['gap']:.1f}x")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\nprocess max RSS (phantom, reference and all): {rss:.0f} MiB")
    print(f"load at the end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
