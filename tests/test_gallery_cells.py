"""The gallery's Neuroglancer mesh source names each cell's mesh by the cell's own id."""

from __future__ import annotations

import json
import urllib.parse
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from sitegen.errors import StoreError
from sitegen.render.gallery import build_crop_assets


class _Store:
    """A store holding the analysed cell's mesh and no other cells' (no cells.npz)."""

    manifest_path = Path("manifest.json")

    def __init__(self):
        sphere = trimesh.creation.icosphere(subdivisions=2, radius=400.0)
        v = np.asarray(sphere.vertices)
        self.arrays = {"vertices": v, "faces": np.asarray(sphere.faces),
                       "curvature": np.full(len(v), 1 / 400.0), "protrusion": v[:, 1] / 100,
                       "gap": 20 + np.abs(v[:, 2]) / 10}

    def read_arrays(self, crop, name="mesh"):
        if name != "mesh":
            raise StoreError("no cells.npz")
        return self.arrays


_ROW = {"abs_curvature_p90_nm-1": 0.008, "abs_deviation_p90_nm": 3.0, "gap_p50_nm": 30.0,
        "gap_clim_lo_nm": 16.0, "gap_clim_hi_nm": 80.0}


@pytest.mark.parametrize("row_cell, imported, mesh_id", [
    (6, None, 6),      # a row analysed here names its cell
    (None, 6, 6),      # an imported row: the study's record names it
    (None, None, None),  # neither: the mesh has no id to go under
])
def test_the_analysed_cells_mesh_goes_under_the_id_the_link_highlights(tmp_path, row_cell,
                                                                        imported, mesh_id):
    """The precomputed source holds the analysed cell's mesh as segment <id> (files '<id>:0'
    and '<id>.frag'), the id the link colours; a row without a cell_id takes it from the
    imported record, as the link does. It once went under segment 1, another cell of the crop,
    while the highlighted cell 6 had no mesh."""
    row = dict(_ROW, **({"cell_id": row_cell} if row_cell is not None else {}))
    assets = build_crop_assets(store=_Store(), entry=SimpleNamespace(crop="c", dataset="d",
                                                                     source="phantom:x"),
                               row=row, manifest_entry={"cell_ids": [1, 6]}, out_dir=tmp_path,
                               site_base_url="http://127.0.0.1:8000", imported_cell=imported)
    state = json.loads(urllib.parse.unquote(assets.neuroglancer_url.split("#!", 1)[1]))
    cells = next(layer for layer in state["layers"] if layer["name"] == "cells")
    files = {p.name for p in (tmp_path / "neuroglancer" / "c").iterdir()}
    if mesh_id is None:
        assert files == {"info"} and not cells.get("segmentColors")
    else:
        assert files == {"info", f"{mesh_id}:0", f"{mesh_id}.frag"}
        assert list(cells["segmentColors"]) == [str(mesh_id)]
