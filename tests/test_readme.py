"""The README's worked example of a crop of one's own: its code and catalog row, as written
there, make a crop that the reader opens, locally and over a loopback HTTP server, and that a
build measures."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pandas as pd

from sitegen.cli import main
from sitegen.io import open_crop

ROOT = Path(__file__).resolve().parents[1]


def _example() -> tuple[str, str]:
    """The README's example: (the Python block after its marker, the catalog block after it)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    after = text[text.index("<!-- own-crop example -->"):]
    code = re.search(r"```python\n(.*?)```", after, re.S).group(1)
    catalog = re.search(r"```\n(crop,dataset,.*?)```", after, re.S).group(1)
    return code, catalog


def test_the_readmes_own_crop_example_is_a_crop_the_build_measures(http_root, capsys):
    """Run where the README says (the folder above data/, here the one a loopback server
    serves), the example writes a crop of two slab cells 32 nm apart at 8 nm voxels: the reader
    opens it from the path and from the URL the README gives (with this server's port), and a
    build of the README's catalog row measures a median gap within one 8 nm voxel of 32 nm
    (the issue's tolerance for a slab gap) and warns of nothing."""
    code, catalog = _example()
    folder, base = http_root
    here = Path.cwd()
    os.chdir(folder)
    try:
        exec(compile(code, "README.md", "exec"), {})
    finally:
        os.chdir(here)
    (folder / "crops.csv").write_text(catalog, encoding="utf-8")
    row = pd.read_csv(folder / "crops.csv").iloc[0]
    local = open_crop(str(folder / row["source"]))
    assert local.voxel_size_nm == (8.0, 8.0, 8.0)
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    url = re.search(r"`(http://127\.0\.0\.1:8001/\S+)`", text).group(1)
    assert url.endswith(row["source"])
    remote = open_crop(url.replace("http://127.0.0.1:8001", base.rstrip("/")))
    assert (remote.cells == local.cells).all() and (remote.ecs == local.ecs).all()
    cfg = folder / "sitegen.toml"
    cfg.write_text('[paths]\ncatalog = "crops.csv"\n', encoding="utf-8")
    capsys.readouterr()
    assert main(["build", "--config", str(cfg), "--strict"]) == 0
    err = capsys.readouterr().err
    assert "  crop1: cell 1, " in err and "warning" not in err
    measured = pd.read_csv(folder / "results" / "membrane_topology_per_crop.csv").iloc[0]
    assert abs(measured["gap_p50_nm"] - 32.0) <= 8.0
