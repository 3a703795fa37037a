"""Benchmark of a render from the store: the site and the paper, cold and with the render cache.

Usage::

    bash scripts/build                                  # once: the demo store in results/
    .venv/bin/python benchmarks/bench_render.py         # renders into a temporary folder

A render is what ``sitegen build --render-only``, a no-op ``sitegen build`` and every rebuild of
``sitegen serve`` spend their time on. The first render here starts from an empty render cache
(every poster, histogram and figure drawn); the next ones find every image in it, as a second
build or a ``serve`` rebuild after a page edit does. The store is copied first, so nothing of the
project is touched.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sitegen.build import render  # noqa: E402
from sitegen.catalog import load_catalog  # noqa: E402
from sitegen.config import load_config  # noqa: E402
from sitegen.store import Store  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", type=Path, default=ROOT / "sitegen.toml")
    parser.add_argument("--warm", type=int, default=3, help="renders with a filled cache")
    args = parser.parse_args()
    config = load_config(args.config)
    if not Store(config.path("results")).has_per_crop():
        print(f"no store at {config.path('results')}: run `bash scripts/build` first")
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        shutil.copytree(config.path("results"), tmp / "results")
        config = config.with_paths(results=tmp / "results", site=tmp / "site",
                                   paper=tmp / "paper")
        config = dataclasses.replace(config, paths=dataclasses.replace(
            config.paths, render_cache=tmp / "render-cache"))
        store, catalog = Store(config.path("results")), load_catalog(config.path("catalog"))
        n = len(store.read_per_crop())

        def once() -> float:
            start = time.perf_counter()
            render(config, store, catalog)
            return time.perf_counter() - start

        cold = once()
        warm = [once() for _ in range(args.warm)]
    print(f"\nrender of {n} crops (site and paper), {args.config.name}:")
    print(f"  cold render cache: {cold:6.2f} s")
    print(f"  warm render cache: {min(warm):6.2f} s best, {statistics.median(warm):6.2f} s median "
          f"of {len(warm)}  ({cold / min(warm):.1f}x faster)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
