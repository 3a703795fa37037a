"""The quick start's scripts: the options scripts/build adds to `sitegen build`, and the process
count scripts/test gives pytest-xdist (scripts/env.sh), with the machine's core count stubbed."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _env_sh(tmp_path, cores: int, call: str, *args: str) -> str:
    """Run ``call ARGS`` after sourcing scripts/env.sh, on a machine that says it has
    ``cores`` cores (a stub nproc first on PATH)."""
    stub = tmp_path / "bin"
    stub.mkdir(exist_ok=True)
    (stub / "nproc").write_text(f"#!/bin/sh\necho {cores}\n")
    (stub / "nproc").chmod(0o755)
    env = {**os.environ, "PATH": f"{stub}{os.pathsep}{os.environ['PATH']}"}
    done = subprocess.run(["bash", "-c", f'source "{ROOT}/scripts/env.sh"; {call} "$@"', "_",
                           *args], capture_output=True, text=True, env=env, check=True)
    return done.stdout.strip()


@pytest.mark.parametrize("cores,expected", [(1, "1"), (2, "2"), (4, "4"), (16, "4")])
def test_one_process_per_core_up_to_four(tmp_path, cores, expected):
    assert _env_sh(tmp_path, cores, "cores_up_to_four") == expected


@pytest.mark.parametrize("args,expected", [
    ((), "--workers 2"),
    (("--crop", "crop9001", "--force"), "--workers 2"),
    # --render-only analyses nothing and sitegen refuses --workers beside it: the script's own
    # example (`bash scripts/build --config content/study.toml --render-only`) failed on two cores.
    (("--config", "content/study.toml", "--render-only"), ""),
    (("--workers", "3"), ""),
    (("--workers=3",), ""),
    (("--scheduler", "tcp://127.0.0.1:8786"), ""),
    (("--scheduler=tcp://127.0.0.1:8786",), ""),
])
def test_build_adds_workers_only_where_the_arguments_leave_the_choice_to_it(tmp_path, args,
                                                                            expected):
    assert _env_sh(tmp_path, 2, "build_workers_option", *args) == expected


def test_the_options_added_are_ones_sitegen_build_accepts_beside_the_arguments(tmp_path):
    """Whatever the script adds, sitegen's own check of the options (which refuses --workers
    with --render-only or --scheduler) lets the command line through: parsed, not run."""
    from sitegen.cli import make_parser

    for args in ([], ["--render-only"], ["--scheduler", "tcp://127.0.0.1:8786"], ["--crop", "c1"]):
        added = _env_sh(tmp_path, 2, "build_workers_option", *args).split()
        parsed = make_parser().parse_args(["build", *added, *args])
        assert not (parsed.render_only and parsed.workers != 1), args
        assert not (parsed.scheduler and parsed.workers != 1), args
