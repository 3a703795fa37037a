"""Benchmark of what a build spends comparing remote crops' data (their metadata documents).

Usage::

    .venv/bin/python benchmarks/bench_remote_check.py [--crops 55] [--latency-ms 50]

A build compares each remote crop whose results are fresh with the record of the metadata
documents it was analysed from (:mod:`sitegen.remote`). This script serves ``--crops`` phantom
crops (zarr v2, the CellMap bucket's format, with ``cell``, ``ecs`` and ``bm`` classes) from a
loopback HTTP server that waits ``--latency-ms`` before each answer, standing in for a bucket
across the internet, and times the comparison of every crop: one after the other, and side by
side as :func:`sitegen.build.analyse_stale` does it (8 threads). Nothing leaves 127.0.0.1.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import statistics
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sitegen import phantoms  # noqa: E402
from sitegen.remote import metadata_record  # noqa: E402

CLASSES = ["cell", "ecs", "bm"]


class _SlowHandler(http.server.SimpleHTTPRequestHandler):
    latency_s = 0.05
    requests = 0
    lock = threading.Lock()

    def log_message(self, format, *args):  # noqa: A002 - the base class's name
        pass

    def do_GET(self):  # noqa: N802 - the base class's name
        with self.lock:
            type(self).requests += 1
        time.sleep(self.latency_s)
        super().do_GET()


class _Server(http.server.ThreadingHTTPServer):
    # A bucket takes many connections at once; http.server's default backlog of 5 would make
    # the client's concurrent asks wait on retried connections instead.
    request_queue_size = 256
    daemon_threads = True


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--crops", type=int, default=55, help="crops served (the study has 55)")
    parser.add_argument("--latency-ms", type=float, default=50.0, help="wait before each answer")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        ph = phantoms.make("slabs", gap_nm=48.0, thickness_nm=96.0, width_nm=256.0, voxel_nm=8.0,
                           seed=5)
        paths = []
        for i in range(args.crops):
            paths.append(phantoms.write_crop(ph, folder, dataset="jrc_bench-1", crop=f"crop{i}",
                                             zarr_format=2, ngff="0.4"))
        _SlowHandler.latency_s = args.latency_ms / 1000.0
        server = _Server(("127.0.0.1", 0), functools.partial(_SlowHandler, directory=str(folder)))
        threading.Thread(target=server.serve_forever, daemon=True).start()
        base = f"http://127.0.0.1:{server.server_address[1]}"
        urls = [f"{base}/{p.relative_to(folder).as_posix()}" for p in paths]

        def look(url: str) -> dict:
            return metadata_record(url, CLASSES, "s0", timeout_s=30)

        look(urls[0])  # the HTTP client's first session, outside the timings
        _SlowHandler.requests = 0
        results = {}
        for name, threads in (("one after the other", 1), ("side by side (8 threads)", 8)):
            times = []
            for _ in range(args.repeat):
                start = time.perf_counter()
                with ThreadPoolExecutor(max_workers=threads) as pool:
                    records = list(pool.map(look, urls))
                times.append(time.perf_counter() - start)
            results[name] = times
            assert len({r["metadata"] for r in records}) == 1  # one phantom, one record
        requests = _SlowHandler.requests / (2 * args.repeat * args.crops)
        server.shutdown()
        server.server_close()

    print(f"{args.crops} remote crops (zarr v2, {len(CLASSES)} classes), {args.latency_ms:g} ms "
          f"per answer, {requests:.0f} requests per crop (two rounds: the format, then its "
          "documents, each asked at once)")
    for name, times in results.items():
        print(f"  {name:26s} best {min(times):6.2f} s, median {statistics.median(times):6.2f} s "
              f"({1000 * min(times) / args.crops:5.1f} ms per crop)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
