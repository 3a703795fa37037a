"""Stores for the site tests: a demo store with real meshes, and the published study's table.

The demo store is made the way a build would make it, but small: each crop of the demo catalog
is a phantom (the catalog's recipe at a coarser voxel and a smaller extent, so the whole store
takes seconds), its cell with the largest ECS interface is surfaced with
:func:`sitegen.analysis.surface.mesh_mask`, and H, d and g are computed with the analysis' own
curvature and protrusion functions and a distance transform. The per-crop row is summarised from
those arrays with plain percentiles; it only has to be a store in the published schema, not the
analysis' exact numbers (those are another module's tests).
"""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import ndimage

from sitegen import phantoms
from sitegen.analysis.curvature import cotan_mean_curvature, vertex_normals
from sitegen.analysis.protrusion import protrusion
from sitegen.analysis.surface import mesh_mask
from sitegen.catalog import load_catalog
from sitegen.config import parse_config
from sitegen.stats import build_tables
from sitegen.store import Store, crop_entry

ROOT = Path(__file__).resolve().parents[1]
DEMO_CATALOG = ROOT / "content" / "crops_demo.csv"
STUDY_CATALOG = ROOT / "content" / "crops_study.csv"
STUDY_PER_CROP = ROOT / "reference" / "ecs-analysis" / "results" / "membrane_topology_per_crop.csv"
STUDY_INSPECT = ROOT / "reference" / "ecs-analysis" / "docs" / "membranes" / "manifest_inspect.json"

#: Text no page may ever run or mangle (the catalog is authored by people, in a spreadsheet).
HOSTILE = "<script>window.__pwned = 1</script> & \"double\" 'single' <b>bold</b>"


def demo_catalog(folder: Path, *, hostile_crop: str = "crop9003") -> Path:
    """A copy of the demo catalog whose ``hostile_crop`` has :data:`HOSTILE` as its anatomy."""
    with DEMO_CATALOG.open(newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        if row["crop"] == hostile_crop:
            row["anatomy"] = HOSTILE
    path = folder / "crops_demo_hostile.csv"
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return path


def _interface_cell(cells: np.ndarray, ecs: np.ndarray) -> int:
    best, best_count = 0, -1
    for cid in np.unique(cells[cells > 0]):
        mask = cells == cid
        count = int((ndimage.binary_dilation(mask) & ecs).sum())
        if count > best_count:
            best, best_count = int(cid), count
    return best


def _crop_arrays(phantom) -> tuple[dict[str, np.ndarray], dict]:
    cells, ecs, vox = phantom.cells, phantom.ecs, np.asarray(phantom.voxel_size_nm, float)
    cid = _interface_cell(cells, ecs)
    vertices, faces = mesh_mask(cells == cid, vox, offset_nm=phantom.offset_nm)
    curvature = cotan_mean_curvature(vertices, faces)
    normals = vertex_normals(vertices, faces)
    d, _, _ = protrusion(vertices, faces, normals)
    idx = np.clip(np.floor((vertices + 0.5 * vox * normals - np.asarray(phantom.offset_nm)) / vox)
                  .astype(int), 0, np.asarray(cells.shape) - 1)
    other = (cells > 0) & (cells != cid)
    gap_field = ndimage.distance_transform_edt(~other, sampling=vox)
    gap = gap_field[idx[:, 0], idx[:, 1], idx[:, 2]]
    near_ecs = ndimage.binary_dilation(ecs, iterations=1)[idx[:, 0], idx[:, 1], idx[:, 2]]
    patch = near_ecs[faces].mean(axis=1) >= 0.5
    extent = np.asarray(cells.shape) * vox
    local = vertices - np.asarray(phantom.offset_nm)
    wall = np.minimum(local, extent - local).min(axis=1)
    gap = np.where(gap > wall, np.nan, gap)          # boundary-uncertain: dropped, as SPEC 1.9
    kept = (wall[faces] > 60.0).all(axis=1) & patch  # sigma_d wall trim of H and d
    arrays = {"vertices": vertices, "faces": faces, "curvature": curvature, "protrusion": d,
              "gap": gap, "patch": patch, "curvature_kept": kept}
    geometry = {"voxel_size_nm": list(map(float, vox)), "offset_nm": list(map(float, phantom.offset_nm)),
                "shape": list(map(int, cells.shape)),
                "cell_ids": sorted(int(c) for c in np.unique(cells[cells > 0]))}
    return arrays | {"_cell_id": np.asarray(cid)}, geometry


def _row(entry, arrays: dict, phantom) -> dict:
    faces, patch, kept = arrays["faces"], arrays["patch"], arrays["curvature_kept"]
    on = np.zeros(len(arrays["vertices"]), bool)
    on[faces[kept].ravel()] = True
    on_patch = np.zeros_like(on)
    on_patch[faces[patch].ravel()] = True
    h, d = arrays["curvature"][on], arrays["protrusion"][on]
    g_all = arrays["gap"][on_patch]
    g = g_all[np.isfinite(g_all)]

    def p(x, q):
        return float(np.percentile(x, q)) if len(x) else float("nan")

    return {
        "crop": entry.crop, "tissue": entry.tissue, "prep": entry.prep,
        "region_group": entry.region_group, "anatomy": entry.anatomy,
        "voxel_nm": float(max(phantom.voxel_size_nm)), "patch_faces": int(patch.sum()),
        "ecs_frac": float(phantom.ecs.mean()),
        "gap_bounded_frac": float(1 - len(g) / max(len(g_all), 1)),
        "n_curvature_kept": int(on.sum()), "n_deviation_kept": int(on.sum()), "n_gap_kept": int(len(g)),
        "curvature_p10_nm-1": p(h, 10), "curvature_p50_nm-1": p(h, 50), "curvature_p90_nm-1": p(h, 90),
        "abs_curvature_p50_nm-1": p(abs(h), 50), "abs_curvature_p90_nm-1": p(abs(h), 90),
        "frac_convex": float((h > 0).mean()), "frac_concave": float((h < 0).mean()),
        "deviation_p10_nm": p(d, 10), "deviation_p50_nm": p(d, 50), "deviation_p90_nm": p(d, 90),
        "abs_deviation_p50_nm": p(abs(d), 50), "abs_deviation_p90_nm": p(abs(d), 90),
        "frac_protrusion": float((d > 0).mean()), "frac_indent": float((d < 0).mean()),
        "gap_p10_nm": p(g, 10), "gap_p50_nm": p(g, 50), "gap_p90_nm": p(g, 90),
        "dataset": entry.dataset, "cell_id": int(arrays["_cell_id"]),
        "total_faces": int(len(faces)), "ecs_facing_frac": float(patch.mean()),
        "gap_clim_lo_nm": p(g, 2), "gap_clim_hi_nm": p(g, 98),
    }


def _figures(arrays: dict) -> dict:
    """Measurement figures in the build's layout, from one demo mesh (stand-ins for the build's
    calibration runs: the site only has to show what the manifest holds)."""
    from sitegen.analysis.protrusion import mean_edge_length, published_iterations

    h = mean_edge_length(arrays["vertices"], arrays["faces"])
    n_pub = published_iterations(60.0, h, 0.5)
    return {
        "protrusion_mean_edge_nm": h,
        "protrusion_iterations_published": n_pub,
        "protrusion_iterations_calibrated": 4 * n_pub,
        # The random walk's nominal scale sqrt(2 N lambda) h, which the build measures instead.
        "protrusion_sigma_eff_published_nm": float(np.sqrt(2 * n_pub * 0.5) * h),
        "protrusion_sigma_eff_calibrated_nm": float(np.sqrt(2 * 4 * n_pub * 0.5) * h),
        "flat_tilted_abs_curvature_p50_nm-1": float(np.nanmedian(np.abs(arrays["curvature"]))),
        "flat_tilted_abs_deviation_p50_nm": float(np.nanmedian(np.abs(arrays["protrusion"]))),
    }


def make_demo_store(root: Path, catalog_path: Path = DEMO_CATALOG) -> Store:
    """Analyse-lite every demo crop into a store at ``root`` (per-crop CSV, meshes, tables, manifest)."""
    store = Store(root)
    catalog = load_catalog(catalog_path)
    rows = []
    for entry in catalog:
        name, params, _ = phantoms.parse_source(entry.source)
        # Coarser and smaller than the catalog's recipe: the site only needs a real mesh per crop.
        small = dict(params)
        small["voxel_nm"] = 16
        if "size_nm" in small:
            small["size_nm"] = 640
        if "n_cells" in small:
            small["n_cells"] = min(int(small["n_cells"]), 8)
        phantom = phantoms.make(name, **small)
        arrays, geometry = _crop_arrays(phantom)
        store.write_arrays(entry.crop, {k: v for k, v in arrays.items() if not k.startswith("_")})
        store.update_manifest(crop=entry.crop, entry=crop_entry(
            source={"url": entry.source, **geometry}, params={}, code_version="test"))
        rows.append(_row(entry, arrays, phantom))
    per_crop = pd.DataFrame(rows)
    store.write_per_crop(per_crop)
    store.update_manifest(key="measurements", entry={"figures": _figures(arrays)})
    for name, table in build_tables(store.read_per_crop()).as_mapping().items():
        store.write_table(name, table)
    return store


def make_study_store(root: Path, *, with_tables: bool = True, with_geometry: bool = True) -> Store:
    """A store holding the published per-crop table (and, optionally, its tables and geometry).

    The geometry (translation, working-grid shape, cell ids) is the study's own inspection
    manifest, written into the store's manifest the way a build records each crop's metadata.
    """
    import json

    root.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(STUDY_PER_CROP, root / "membrane_topology_per_crop.csv")
    store = Store(root)
    if with_tables:
        for name, table in build_tables(store.read_per_crop()).as_mapping().items():
            store.write_table(name, table)
    if with_geometry:
        for item in json.loads(STUDY_INSPECT.read_text(encoding="utf-8")):
            vox = float(item["voxel_nm"])
            store.update_manifest(crop=item["crop"], entry=crop_entry(
                source={"voxel_size_nm": [vox] * 3, "translation_nm": item["translation_nm"],
                        "shape": item["crop_shape_vox"], "cell_ids": item["cell_ids"]},
                params={}, code_version="published"))
    return store


def site_config(root: Path):
    """A configuration rooted at ``root`` (templates and pages come from the checkout)."""
    return parse_config({}, root=root, where="(test)")


# ---------------------------------------------------------------------------------------------
# Built sites, shared by the site tests and the browser tests of one pytest run
# ---------------------------------------------------------------------------------------------

_BUILT: dict[str, "BuiltSite"] = {}


class BuiltSite:
    """A store, the catalog it was rendered with, and the site written from them."""

    def __init__(self, root: Path, store: Store, catalog_path: Path, site: Path, files: list[Path]):
        self.root, self.store, self.catalog_path, self.site, self.files = (
            root, store, catalog_path, site, files)
        self.catalog = load_catalog(catalog_path)


def built_site(kind: str, tmp_path_factory) -> BuiltSite:
    """The demo (``"demo"``) or the render-only study (``"study"``) site, built once per run."""
    from sitegen.render.site import render_site

    if kind not in _BUILT:
        root = tmp_path_factory.mktemp(f"site-{kind}")
        if kind == "demo":
            catalog_path = demo_catalog(root)
            store = make_demo_store(root / "results", catalog_path)
        elif kind == "study":
            catalog_path = STUDY_CATALOG
            store = make_study_store(root / "results")
        else:
            raise ValueError(f"unknown site kind {kind!r}")
        site = root / "site"
        files = render_site(site_config(root), store, load_catalog(catalog_path), site)
        _BUILT[kind] = BuiltSite(root, store, catalog_path, site, files)
    return _BUILT[kind]
