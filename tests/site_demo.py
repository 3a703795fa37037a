"""Stores for the site tests: a demo store with real meshes, and the published study's table.

The demo store is what ``sitegen build`` writes, only smaller: each crop of the demo catalog is
its phantom recipe at 16 nm and a smaller extent, analysed by the real build (reader, pipeline,
GLBs, cell meshes, manifest, measurement figures, tables).
"""

from __future__ import annotations

import csv
import shutil
import time
from pathlib import Path


from sitegen import phantoms
from sitegen.catalog import load_catalog
from sitegen.config import parse_config
from sitegen.render import neuroglancer as ng
from sitegen.store import Store

ROOT = Path(__file__).resolve().parents[1]
DEMO_CATALOG = ROOT / "content" / "crops_demo.csv"
STUDY_CATALOG = ROOT / "content" / "crops_study.csv"
STUDY_PER_CROP = ROOT / "reference" / "ecs-analysis" / "results" / "membrane_topology_per_crop.csv"
STUDY_INSPECT = ROOT / "reference" / "ecs-analysis" / "docs" / "membranes" / "manifest_inspect.json"

#: Text no page may ever run or mangle (the catalog is authored by people, in a spreadsheet).
HOSTILE = "<script>window.__pwned = 1</script> & \"double\" 'single' <b>bold</b>"


def wait_for(predicate, timeout_s: float = 60.0, every_s: float = 0.05) -> bool:
    """Whether ``predicate()`` came true within ``timeout_s``, asked every ``every_s``: what a
    test of a server or a watcher in another thread waits on."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(every_s)
    return False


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


def small_catalog(catalog_path: Path, out: Path) -> Path:
    """The catalog with each phantom recipe at 16 nm, in a 640 nm crop with at most 8 cells
    where the recipe has those parameters (same crops, labels and texts)."""
    with Path(catalog_path).open(newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        name, params, options = phantoms.parse_source(row["source"])
        params["voxel_nm"] = 16
        if "size_nm" in params:
            params["size_nm"] = 640
        if "n_cells" in params:
            params["n_cells"] = min(int(params["n_cells"]), 8)
        query = "&".join(f"{k}={','.join(map(str, v)) if isinstance(v, (list, tuple)) else v}"
                         for k, v in {**params, **options}.items())
        row["source"] = f"phantom:{name}?{query}"
    with out.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return out


def make_demo_store(root: Path, catalog_path: Path = DEMO_CATALOG) -> tuple[Store, Path]:
    """Run the real build's analysis on a shrunk copy of the demo catalog into a store at ``root``.

    Every crop goes through :func:`sitegen.build.analyse_stale` (reader, pipeline, GLBs, cell
    meshes, manifest), the pipeline's measurement figures are computed, and the tables are
    aggregated: the store is what ``sitegen build`` writes, only smaller. Returns the store and
    the shrunk catalog it was built from.
    """
    from sitegen.build import _measurements, aggregate, analyse_stale

    root.mkdir(parents=True, exist_ok=True)
    catalog_file = small_catalog(catalog_path, root.parent / "crops_small.csv")
    config = parse_config({"paths": {"catalog": str(catalog_file), "results": str(root),
                                     "phantom_cache": str(root.parent / "phantoms")}},
                          root=root.parent, where="(test)")
    catalog = load_catalog(catalog_file)
    store = Store(root)
    failed = [o for o in analyse_stale(config, catalog, list(catalog), store) if not o.ok]
    assert not failed, failed
    _measurements(config, store)
    aggregate(store)
    return store, catalog_file


def make_study_store(root: Path, *, with_tables: bool = True, with_geometry: bool = True,
                     with_measurements: bool = True) -> Store:
    """A store holding the published per-crop table (and, optionally, its tables and geometry).

    The geometry (translation, working-grid shape, cell ids) is the study's own inspection
    manifest, written into the store's manifest the way a build records each crop's metadata.
    """
    import json

    root.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(STUDY_PER_CROP, root / "membrane_topology_per_crop.csv")
    store = Store(root)
    # Labelled from the study's catalog, as a build labels the store's rows (two crops take
    # their anatomy from the study's manifest where the published table leaves it blank).
    from sitegen.recording import sync_with_catalog

    sync_with_catalog(store, load_catalog(STUDY_CATALOG))
    # And the statistics of the study's inspection record, as the shipped store's rows have
    # them (scripts/make_study_catalog.py).
    from sitegen.inspection import with_inspection

    store.write_per_crop(with_inspection(
        store.read_per_crop(), json.loads(STUDY_INSPECT.read_text(encoding="utf-8"))))
    # As the shipped study store holds them (scripts/make_study_catalog.py): the published
    # per-tissue tables and statistics, to be compared with the recomputed ones, and the
    # study's wider suite per crop (imported rows).
    from sitegen.schema import SUITE_COLUMNS
    from sitegen.store import PUBLISHED_DIR, PUBLISHED_FILES, SUITE_DIR

    (root / PUBLISHED_DIR).mkdir(exist_ok=True)
    for file in PUBLISHED_FILES.values():
        shutil.copyfile(STUDY_PER_CROP.parent / file, root / PUBLISHED_DIR / file)
    (root / SUITE_DIR).mkdir(exist_ok=True)
    for name in SUITE_COLUMNS:
        if (STUDY_PER_CROP.parent / f"{name}.csv").is_file():
            shutil.copyfile(STUDY_PER_CROP.parent / f"{name}.csv", root / SUITE_DIR / f"{name}.csv")
    if with_tables:
        from sitegen.build import aggregate

        aggregate(store)
    if with_geometry:
        # As the shipped study store holds it (scripts/make_study_catalog.py).
        with open(STUDY_PER_CROP.parent / "native_volume_fraction.csv", newline="",
                  encoding="utf-8") as fh:
            classes = ng.study_ecs_classes(csv.DictReader(fh))
        store.update_manifest(key=ng.IMPORTED_GEOMETRY, entry=ng.imported_geometry(
            json.loads(STUDY_INSPECT.read_text(encoding="utf-8")), provenance="test",
            ecs_classes=classes))
    if with_measurements:
        # As the shipped study store holds them (`sitegen measure`; their being current is
        # test_site's test_the_shipped_study_store_holds_current_measurement_figures).
        shipped = json.loads((ROOT / "study" / "results" / "manifest.json").read_text("utf-8"))
        store.update_manifest(key="measurements", entry=shipped["store"]["measurements"])
    return store


def site_config(root: Path, site: dict | None = None):
    """A configuration rooted at ``root`` (templates and pages come from the checkout), with
    ``site`` as its [site] table."""
    return parse_config({"site": site} if site else {}, root=root, where="(test)")


def study_site_table() -> dict:
    """The [site] table of the study's configuration (content/study.toml), which the study site
    is rendered with (its crops_note)."""
    import tomllib

    with open(ROOT / "content" / "study.toml", "rb") as fh:
        return tomllib.load(fh)["site"]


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
            store, catalog_path = make_demo_store(root / "results", demo_catalog(root))
        elif kind == "study":
            catalog_path = STUDY_CATALOG
            store = make_study_store(root / "results")
        else:
            raise ValueError(f"unknown site kind {kind!r}")
        site = root / "site"
        config = site_config(root, study_site_table() if kind == "study" else None)
        files = render_site(config, store, load_catalog(catalog_path), site)
        _BUILT[kind] = BuiltSite(root, store, catalog_path, site, files)
    return _BUILT[kind]
