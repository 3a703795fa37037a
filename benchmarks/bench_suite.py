"""Benchmark of the wider metric suite (SPEC section 2): seconds per metric and peak memory.

Usage::

    .venv/bin/python benchmarks/bench_suite.py              # 256^3 voxels at 8 nm, 40 cells
    .venv/bin/python benchmarks/bench_suite.py --voxel 4    # the same extent at 4 nm (512^3 / 8)

The phantom is ``packed_cells`` (a Voronoi tissue with ECS gaps), built once and cached under the
system's temporary folder. Each metric is timed alone at the native voxel, then the whole
:func:`sitegen.analysis.suite.suite_rows` (native and matched to 8 nm), best of ``--repeat`` runs.
Peak memory is traced with tracemalloc over one ``suite_rows`` call (numpy allocations included).
The statistics over the study's 55 crops (``sitegen.suite_stats.suite_stats``) are timed too.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sitegen import phantoms  # noqa: E402
from sitegen.analysis import suite  # noqa: E402
from sitegen.analysis.roughness import membrane_topology  # noqa: E402
from sitegen.suite_stats import suite_stats  # noqa: E402


def load(size_nm: float, voxel: float, n_cells: int, seed: int):
    path = Path(tempfile.gettempdir()) / f"sitegen-bench-suite-{size_nm:g}-{voxel:g}-{n_cells}-{seed}.npz"
    if path.exists():
        z = np.load(path)
        return z["cells"], z["ecs"]
    ph = phantoms.make("packed_cells", n_cells=n_cells, size_nm=size_nm, gap_nm=40.0,
                       gap_log_sd=0.4, voxel_nm=voxel, seed=seed)
    np.savez(path, cells=ph.cells, ecs=ph.ecs)
    return ph.cells, ph.ecs


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def roughness_parts(cells, ecs, s, params) -> dict[str, float]:
    """Seconds spent in each step of :func:`membrane_topology` over one run: the module's steps
    are wrapped with a clock for that run and restored after."""
    from sitegen.analysis import roughness

    spent: dict[str, float] = {}
    steps = {"_cell_surface": "cell surfaces (blur + meshing)", "_blurred": "blur at scale s",
             "_deviation": "deviation (interpolation)", "local_extrema": "extremum search"}
    originals = {name: getattr(roughness, name) for name in steps}

    def clocked(name):
        def run(*args, **kwargs):
            t = time.perf_counter()
            try:
                return originals[name](*args, **kwargs)
            finally:
                label = steps[name]
                if name == "_blurred":
                    label = f"blur at {args[3]:g} nm"
                spent[label] = spent.get(label, 0.0) + time.perf_counter() - t
        return run

    try:
        for name in steps:
            setattr(roughness, name, clocked(name))
        t = time.perf_counter()
        membrane_topology(cells, ecs, s, params)
        total = time.perf_counter() - t
    finally:
        for name, fn in originals.items():
            setattr(roughness, name, fn)
    spent["rest (curvature, patch, areas)"] = total - sum(spent.values())
    spent["total"] = total
    return spent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size-nm", type=float, default=2048.0)
    ap.add_argument("--voxel", type=float, default=8.0)
    ap.add_argument("--cells", type=int, default=40)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    cells, ecs = load(args.size_nm, args.voxel, args.cells, args.seed)
    s = np.full(3, args.voxel)
    print(f"phantom: {cells.shape} voxels at {args.voxel:g} nm, {args.cells} cells, "
          f"ECS fraction {ecs.mean():.3f}")
    w = suite._width_field(ecs, s)
    params = suite.SuiteParams()
    stages = {
        "volume fraction": lambda: suite.volume_fraction(cells, ecs, s),
        "ECS width (EDT + percentiles)": lambda: suite.ecs_width(ecs, s),
        "nearest cell (feature transform)": lambda: suite.nearest_cell(cells, s),
        "Voronoi gap (given w)": lambda: suite.voronoi_gap(cells, ecs, s, width=w),
        "surface to volume": lambda: suite.surface_to_volume(cells, ecs, s),
        "roughness and protrusions (meshes)": lambda: membrane_topology(cells, ecs, s, params),
        "suite_rows (native + matched)": lambda: suite.suite_rows(cells, ecs, s),
    }
    for name, fn in stages.items():
        print(f"  {name:34s} {best(fn, args.repeat):7.3f} s")
    print("  roughness and protrusions, by part (one run, each step of the module timed):")
    for part, seconds in roughness_parts(cells, ecs, s, params).items():
        print(f"    {part:32s} {seconds:7.3f} s")
    tracemalloc.start()
    suite.suite_rows(cells, ecs, s)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(f"  peak traced memory of suite_rows: {peak / 2**20:.0f} MiB "
          f"(input {(cells.nbytes + ecs.nbytes) / 2**20:.0f} MiB)")

    results = ROOT / "reference" / "ecs-analysis" / "results"
    tables = {f"native_{m}": pd.read_csv(results / f"native_{m}.csv").fillna({"region_group": ""})
              for m in ("volume_fraction", "ecs_width", "voronoi_gap", "sa_v", "topology")}
    t = best(lambda: suite_stats(tables, scope="native"), args.repeat)
    print(f"statistics of the study's 55 crops (198 rows, exact bootstrap and p): {t:.3f} s")


if __name__ == "__main__":
    main()
