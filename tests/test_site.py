"""Whole-site tests: the demo and the render-only study sites, checked offline file by file.

What each test shows is in its docstring. The browser checks are in test_browser.py.
"""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
import subprocess
import sys
from collections import defaultdict
from pathlib import Path
from urllib.parse import unquote, urlsplit

import html5lib
import neuroglancer
import numpy as np
import pandas as pd
import pygltflib
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from site_demo import (HOSTILE, ROOT, STUDY_CATALOG, built_site, make_study_store,  # noqa: E402
                       site_config, study_site_table)

from sitegen.catalog import load_catalog  # noqa: E402
from sitegen.errors import StoreError  # noqa: E402
from sitegen.render import glb  # noqa: E402
from sitegen.render import neuroglancer as ng  # noqa: E402
from sitegen.render.format import fmt  # noqa: E402
from sitegen.render.format import kind_of
from sitegen.render.site import PAGES, TABLE_KEYS, render_site  # noqa: E402
from sitegen.render.views import CROP_SUITE_COLUMNS  # noqa: E402
from conftest import missing_tool  # noqa: E402

XHTML = "{http://www.w3.org/1999/xhtml}"
LINK_ATTRS = ("href", "src", "poster", "data-src", "data-glb", "data-poster")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return built_site("demo", tmp_path_factory)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    return built_site("study", tmp_path_factory)


def _pages(site: Path) -> list[Path]:
    return sorted(site.rglob("*.html"))


def _parse(path: Path):
    # strict=True: the first parse error (a stray end tag, a bad attribute) raises.
    parser = html5lib.HTMLParser(strict=True, namespaceHTMLElements=False)
    return parser.parse(path.read_bytes())


def _cells(site: Path):
    """Every element carrying data-table, from every page: (page, element)."""
    for page in _pages(site):
        for el in _parse(page).iter():
            if isinstance(el.tag, str) and el.get("data-table") is not None:
                yield page, el


def _text(el) -> str:
    return "".join(el.itertext())


def _badges(el) -> list[str]:
    """The texts of the badges (links of class badge) in ``el``."""
    return [_text(a) for a in el.iter("a") if "badge" in (a.get("class") or "").split()]


def _unbadged(el) -> str:
    """``el``'s text without its badges (and the space before one)."""
    text = _text(el)
    for badge in _badges(el):
        text = text.replace(" " + badge, "", 1)
    return text


# --- completeness -------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["demo", "study"])
def test_complete_site_is_written(kind, tmp_path_factory):
    """Both builds write every page, one page per crop, the CSVs, figures, JS and .nojekyll."""
    built = built_site(kind, tmp_path_factory)
    site = built.site
    for _, page, _ in PAGES:
        assert (site / page).is_file(), page
    for entry in built.catalog:
        assert (site / "crops" / f"{entry.crop}.html").is_file(), entry.crop
    from sitegen.schema import SUITE_COLUMNS

    for name in [*TABLE_KEYS]:
        if name in SUITE_COLUMNS:       # the wider suite per crop: its own folder, where held
            assert (site / "tables" / "suite" / f"{name}.csv").is_file() == (
                name in built.store.list_suite()), name
            continue
        assert (site / "tables" / f"{name}.csv").is_file(), name
    for fig in ("strip", "cliffs_delta", "region_matched", "suite_region_native"):
        assert (site / "figures" / f"{fig}.svg").is_file() and (site / "figures" / f"{fig}.png").is_file()
    assert (site / "vendor" / "model-viewer.min.js").stat().st_size > 100_000
    assert (site / "vendor" / "MODEL_VIEWER_VERSION.txt").is_file()
    assert (site / ".nojekyll").is_file()
    assert all(p.is_file() and site in p.parents for p in built.files)
    # No leftovers of the atomic swap.
    assert not [p for p in site.parent.iterdir() if p.name.startswith(f".{site.name}.")]


def test_demo_gallery_has_meshes_and_the_study_has_none(demo, study):
    """The demo store has meshes: one GLB and one poster per channel per crop; the study has none."""
    for entry in demo.catalog:
        for channel in glb.CHANNELS:
            assert (demo.site / "gallery" / entry.crop / f"{channel}.glb").is_file()
            assert (demo.site / "gallery" / entry.crop / f"{channel}.png").is_file()
    assert not (study.site / "gallery").exists()
    gallery = (study.site / "gallery.html").read_text(encoding="utf-8")
    assert gallery.count('class="card"') == len(study.catalog) == 55


def test_glb_budget_and_measured_total(demo):
    """Every gallery GLB is within the face budget; the total is measured and kept in bounds.

    Budget: glb.FACE_BUDGET faces per mesh. The bound on the total follows from it: ~20 bytes per
    face (12 for indices, 16 per vertex at V ~ F/2) plus a JSON header, for 3 channels per crop.
    """
    total = 0
    faces = 0
    paths = sorted((demo.site / "gallery").rglob("*.glb"))
    # One GLB per channel (curvature, protrusion, gap) of every crop: no file, no budget kept.
    assert len(paths) == 3 * len(demo.catalog), [p.name for p in paths]
    for path in paths:
        gltf = pygltflib.GLTF2.load(str(path))
        prim = gltf.meshes[0].primitives[0]
        n_faces = gltf.accessors[prim.indices].count // 3
        assert 0 < n_faces <= glb.FACE_BUDGET, path
        faces += n_faces
        total += path.stat().st_size
    n_glb = 3 * len(demo.catalog)
    assert total <= n_glb * (glb.FACE_BUDGET * 20 + 4096)
    print(f"\nGLB budget {glb.FACE_BUDGET} faces/mesh; demo gallery: {n_glb} GLBs, "
          f"{faces} faces, {total / 1e6:.2f} MB in all")


# --- HTML and links ----------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["demo", "study"])
def test_every_page_parses_strictly(kind, tmp_path_factory):
    """html5lib's strict parser accepts every page (it raises on the first parse error)."""
    built = built_site(kind, tmp_path_factory)
    pages = list(_pages(built.site))
    # Every fixed page and one page per catalogued crop, at least: an empty site must not pass.
    assert len(pages) >= len(PAGES) + len(built.catalog), [p.name for p in pages]
    for page in pages:
        tree = _parse(page)
        # html5lib does not check id uniqueness; HTML requires it (an anchor to the second of
        # two equal ids lands on the first: the suite's per-region table on its per-tissue one).
        ids = [el.get("id") for el in tree.iter() if isinstance(el.tag, str) and el.get("id")]
        assert sorted({i for i in ids if ids.count(i) > 1}) == [], page.name


#: Elements whose text is not prose: "x.Y" there may be a name, not two sentences run together.
_NOT_PROSE = {"script", "style", "code", "pre", "math", "kbd", "samp"}


def _prose(el, skip: bool = False):
    """The text nodes of ``el`` outside :data:`_NOT_PROSE` elements, each on its own."""
    skip = skip or (isinstance(el.tag, str) and el.tag in _NOT_PROSE)
    if not skip and el.text:
        yield el.text
    for child in el:
        yield from _prose(child, skip)
        if not skip and child.tail:
            yield child.tail


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_no_sentence_runs_into_the_next(kind, tmp_path_factory):
    """No text of any page has a full stop, colon or semicolon glued to the next word's capital
    letter: a template's line break after a {% endif %} is dropped (trim_blocks), and Methods
    once read "does not depend on the downsampling.A voxel should be" on both sites."""
    site = built_site(kind, tmp_path_factory).site
    glued, nodes = [], 0
    for page in _pages(site):
        for text in _prose(_parse(page)):
            nodes += 1
            glued += [f"{page.relative_to(site)}: ...{text[max(0, m.start() - 30):m.end() + 20]}..."
                      for m in re.finditer(r"[a-z)][.;:][A-Z]", text)]
    assert nodes > 1000 and glued == []


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_offline_link_check(kind, tmp_path_factory):
    """Every page-relative href/src (and viewer asset) resolves to a file inside the site, every
    fragment to an id on its page; no link is absolute-path or leaves the site folder."""
    site = built_site(kind, tmp_path_factory).site
    ids: dict[Path, set[str]] = {}
    links = []
    for page in _pages(site):
        tree = _parse(page)
        ids[page] = {el.get("id") for el in tree.iter() if isinstance(el.tag, str) and el.get("id")}
        for el in tree.iter():
            if not isinstance(el.tag, str):
                continue
            for attr in LINK_ATTRS:
                value = el.get(attr)
                if value:
                    links.append((page, attr, value))
    checked = 0
    for page, attr, value in links:
        parts = urlsplit(value)
        if parts.scheme in ("http", "https", "mailto"):
            assert attr == "href", f"{page}: {attr}={value!r} loads from outside the site"
            continue
        if value == "data:,":  # the empty favicon: it stops the browser asking for /favicon.ico
            continue
        assert not parts.scheme and not parts.netloc and not value.startswith("/"), (page, value)
        target = page if not parts.path else (page.parent / unquote(parts.path)).resolve()
        assert site.resolve() in target.parents or target == site.resolve(), (page, value)
        assert target.is_file(), f"{page.relative_to(site)}: {value!r} does not resolve"
        if parts.fragment and target.suffix == ".html":
            assert parts.fragment in ids[target], f"{page.relative_to(site)}: #{parts.fragment} missing"
        checked += 1
    assert checked > 100


# --- the sync contract -------------------------------------------------------------------------

def _figure_kind(key: str) -> str:
    """The display kind a measured figure must print with: the paper's (quantities.FIGURES), or
    for a figure only the site quotes, its unit's, read from its key."""
    from sitegen.render.quantities import FIGURES

    paper = {f.key: f.kind for f in FIGURES}
    if key in paper:
        return paper[key]
    if key.endswith("_nm-1"):
        return "curvature"
    if key.endswith("_bias"):
        return "percent"
    if "iterations" in key:
        return "count"
    if key.endswith("_voxel_held_out_nm") or key.endswith("_native_voxel_nm"):
        return "parameter"   # a voxel size, as every voxel size prints
    if key.endswith("_deg"):
        return "parameter"   # an angle a phantom was drawn at
    if key.endswith("_sigma_eff_calibrated_nm") or key.endswith("_sigma_eff_published_nm"):
        return "sigma"
    # The suite's figures (sitegen.analysis.suite_calibration): the phantoms' own sizes print
    # as parameters, a roughness as a length, a share or a relative error as a percentage, and
    # an area over the true area as a ratio.
    if key in ("suite_voxel_nm", "suite_sphere_radius_nm", "suite_sinusoid_wavelength_nm"):
        return "parameter"
    if key == "suite_tilted_roughness_max_nm":
        return "length"
    if key.startswith("suite_tilted_fraction_") or key == "suite_sinusoid_error_max":
        return "percent"
    if key == "suite_sphere_area_factor":
        return "ratio"
    if key in ("flat_tilted_frac_convex", "flat_tilted_frac_protrusion"):
        return "fraction"   # a share of vertices, as the tables print the crops' shares
    raise AssertionError(f"no display kind known for the measured figure {key!r}")


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_every_rendered_number_equals_the_store_value_formatted(kind, tmp_path_factory):
    """Each data-table/data-key/data-column element's text is fmt(store value, kind of column).

    The store is read afresh here (Store.read_table / read_per_crop), not from the renderer's
    memory, and each row is found by its key columns.
    """
    from sitegen.schema import SUITE_COLUMNS

    built = built_site(kind, tmp_path_factory)
    frames = {name: built.store.read_table(name) for name in TABLE_KEYS
              if name != "per_crop" and name not in SUITE_COLUMNS}
    frames["per_crop"] = built.store.read_per_crop()
    # The wider suite per crop, quoted on the crop pages.
    frames.update({name: built.store.read_suite(name) for name in built.store.list_suite()})
    lookup = {
        name: {"|".join(str(v) for v in row): i
               for i, row in enumerate(frame[list(TABLE_KEYS[name])].itertuples(index=False))}
        for name, frame in frames.items()
    }
    seen_tables = set()
    n = 0
    for page, el in _cells(built.site):
        table, key, column = el.get("data-table"), el.get("data-key"), el.get("data-column")
        assert table in frames, (page, table)
        assert key in lookup[table], f"{page.name}: key {key!r} not in table {table!r}"
        value = frames[table].iloc[lookup[table][key]][column]
        assert _text(el) == fmt(value, kind_of(column)), (page.name, table, key, column)
        seen_tables.add(table)
        n += 1
    # Measurement figures: data-figure + data-field is the path under manifest["store"].
    manifest = built.store.read_manifest()
    figures = 0
    for page in _pages(built.site):
        for el in _parse(page).iter():
            if isinstance(el.tag, str) and el.get("data-figure") is not None:
                node = manifest["store"].get(el.get("data-figure"), {})
                for part in el.get("data-field").split("."):
                    node = node.get(part) if isinstance(node, dict) else None
                # Every figure the pages quote is in the store (the study's as `sitegen measure`
                # put them there).
                assert node is not None, (page.name, el.attrib)
                key = el.get("data-field").rsplit(".", 1)[-1]
                kind = el.get("data-kind")
                # The kind is the page author's: it must be the paper's kind for a figure the
                # paper quotes too (else the two print one figure differently), and the unit's
                # for the others.
                assert kind == _figure_kind(key), (page.name, key, kind)
                assert _text(el) == fmt(node, kind), (page.name, el.attrib)
                figures += 1
    assert figures > 0
    results = _parse(built.site / "results.html")
    td = [el for el in results.iter("td") if el.get("data-table")]
    assert td and all(el.get("data-column") for el in td)
    # Every table with rows on the Results page is exercised.
    assert {t for t in TABLE_KEYS if t != "per_crop" and t not in SUITE_COLUMNS
            and len(frames[t])} <= seen_tables
    # ... and every per-crop suite table a crop page quotes from.
    quoted = {f"{scope}_{metric}" for scope in ("native", "matched")
              for metric, _, _ in CROP_SUITE_COLUMNS} & set(built.store.list_suite())
    assert quoted and quoted <= seen_tables
    assert n > 200


def test_results_cells_cover_every_row_of_each_table(demo):
    """Each results table shows each of the store's rows once (no row lost or duplicated); a
    second view of a table's columns (views.SHOWN_COLUMNS["<table>:<view>"]) shows them all
    again, once."""
    from sitegen.render.views import SHOWN_COLUMNS
    from sitegen.schema import SUITE_COLUMNS

    blocks = [(d.get("id"), next(d.iter("table")))
              for name in ("results.html", "suite.html") for d in _parse(demo.site / name).iter("div")
              if "table-block" in (d.get("class") or "").split()]
    views = {f"table-{k.replace(':', '-')}" for k in SHOWN_COLUMNS if ":" in k}
    assert views and views <= {anchor for anchor, _ in blocks}
    for name in TABLE_KEYS:
        if name == "per_crop" or name in SUITE_COLUMNS:   # per-crop tables: downloads, crop pages
            continue
        frame = demo.store.read_table(name)
        expected = ["|".join(str(v) for v in row) for row in frame[list(TABLE_KEYS[name])].itertuples(index=False)]
        for anchor, table in blocks:
            if anchor in views and table.get("data-store-table") == name:
                assert [tr.get("data-key") for tr in table.iter("tr")
                        if tr.get("data-key") is not None] == expected, anchor
        tables = [t for anchor, t in blocks
                  if t.get("data-store-table") == name and anchor not in views]
        assert tables, name
        keys = [tr.get("data-key") for t in tables for tr in t.iter("tr") if tr.get("data-key") is not None]
        if len(tables) == 1:
            assert keys == expected, name
        else:
            # Shown in parts (the suite's statistics: per tissue, then per region group): every
            # row once, across the parts.
            assert sorted(keys) == sorted(expected), name


# --- Neuroglancer -------------------------------------------------------------------------------

def _ng_links(site: Path) -> dict[str, str]:
    tree = _parse(site / "gallery.html")
    out = {}
    for card in tree.iter("article"):
        link = next(a for a in card.iter("a") if "ng-link" in (a.get("class") or ""))
        out[card.get("data-crop")] = link.get("href")
    return out


def test_study_neuroglancer_links_match_crop_metadata(study):
    """Each study link parses, and its layers, sources, segments, highlighted cell and position
    are the crop's, read field by field against the study's own inspection records (which the
    store carries as imported geometry) and the catalog."""
    records = {r["crop"]: r for r in json.loads(
        (ROOT / "reference" / "ecs-analysis" / "docs" / "membranes" / "manifest_inspect.json")
        .read_text(encoding="utf-8"))}
    # The study counted basement membrane as ECS: the crops with bm voxels, read from the
    # study's volume-fraction table, show a bm layer beside ecs, so that a reader sees all of
    # what was measured.
    bm = set(pd.read_csv(ROOT / "reference" / "ecs-analysis" / "results"
                         / "native_volume_fraction.csv").query("ecs_bm_voxels > 0")["crop"])
    assert {"crop1026", "crop1027", "crop1030", "crop1032"} <= bm
    links = _ng_links(study.site)
    assert set(links) == {e.crop for e in study.catalog}
    for entry in study.catalog:
        state = neuroglancer.parse_url(links[entry.crop])
        rec = records[entry.crop]
        ecs = ["ecs", "bm"] if entry.crop in bm else ["ecs"]
        assert [layer.name for layer in state.layers] == ["em", *ecs, "cells"]
        assert state.layers["em"].type == "image"
        assert [s.url for s in state.layers["em"].source] == [
            f"zarr://s3://janelia-cosem-datasets/{entry.dataset}/{entry.dataset}.zarr/recon-1/em/fibsem-uint8"]
        for name in ecs:
            assert state.layers[name].type == "segmentation"
            assert [s.url for s in state.layers[name].source] == [f"zarr://{entry.source}/{name}"]
        assert [s.url for s in state.layers["cells"].source] == [f"zarr://{entry.source}/cell"]
        assert sorted(int(s) for s in state.layers["cells"].segments) == sorted(rec["cell_ids"])
        # The published table has no cell_id; the inspection record names the analysed cell,
        # which the store's row carries (sitegen.inspection) and the link highlights.
        row = study.store.read_per_crop().set_index("crop").loc[entry.crop]
        assert int(row["cell_id"]) == int(rec["cell"])
        assert dict(state.layers["cells"].segment_colors) == {int(rec["cell"]): ng.ANALYSED_COLOUR}
        vox = np.full(3, float(rec["voxel_nm"]))
        centre = (np.asarray(rec["translation_nm"], float) - vox / 2
                  + np.asarray(rec["crop_shape_vox"]) * vox / 2)
        assert list(state.dimensions.names) == ["z", "y", "x"]
        assert np.allclose(state.dimensions.scales, 1e-9)
        assert np.allclose(state.position, centre)


def test_demo_neuroglancer_links_point_at_the_sites_own_meshes(demo):
    """Phantom crops are not in the bucket: the link's one layer is the precomputed meshes the
    site wrote, whose fragment is the store's mesh of the analysed cell; position is the crop's."""
    manifest = demo.store.read_manifest()["crops"]
    links = _ng_links(demo.site)
    for entry in demo.catalog:
        state = neuroglancer.parse_url(links[entry.crop])
        assert [layer.name for layer in state.layers] == ["cells"]
        (source,) = [s.url for s in state.layers["cells"].source]
        assert source.startswith("precomputed://") and source.endswith(f"/neuroglancer/{entry.crop}")
        row = demo.store.read_per_crop().set_index("crop").loc[entry.crop]
        segments = sorted(int(s) for s in state.layers["cells"].segments)
        assert int(row["cell_id"]) in segments
        # The analysed cell stands out; the others keep Neuroglancer's colours.
        assert dict(state.layers["cells"].segment_colors) == {int(row["cell_id"]): ng.ANALYSED_COLOUR}
        folder = demo.site / "neuroglancer" / entry.crop
        assert json.loads((folder / "info").read_text()) == {"@type": "neuroglancer_legacy_mesh"}
        xyz, tri = ng.read_legacy_fragment(folder / f"{int(row['cell_id'])}.frag")
        arrays = demo.store.read_arrays(entry.crop)
        # The fragment stores float32 nm: coordinates below 2^17 nm round by at most
        # 2^17 x 2^-24 = 0.008 nm.
        assert np.allclose(xyz, arrays["vertices"][:, ::-1], atol=1e-2)
        assert len(tri) == len(arrays["faces"])
        src = manifest[entry.crop]["crop"]  # the crop's metadata, as the build records it
        centre = (np.asarray(src["offset_nm"]) + np.asarray(src["shape"]) * np.asarray(src["voxel_size_nm"]) / 2)
        assert np.allclose(state.position, centre)


# --- catalog text is text ----------------------------------------------------------------------

def test_hostile_catalog_text_is_escaped(demo):
    """Catalog text with <script>, & and quotes appears as text: no script element carries it,
    the parsed text equals the raw string, and attributes built from it stay intact."""
    for page in [demo.site / "gallery.html", demo.site / "crops" / "crop9003.html"]:
        raw = page.read_text(encoding="utf-8")
        assert "<script>window.__pwned" not in raw
        assert "&lt;script&gt;window.__pwned" in raw
        tree = _parse(page)
        assert all("__pwned" not in _text(s) for s in tree.iter("script"))
        texts = [_text(p) for p in tree.iter("p") if "card-anatomy" in (p.get("class") or "")]
        assert HOSTILE in texts
        assert not [b for b in tree.iter("b")]  # the <b> of the catalog never became an element


# --- failure leaves the old site ---------------------------------------------------------------

def test_failed_render_leaves_the_previous_site(tmp_path, study, monkeypatch):
    """A render that fails, before writing (no per-crop table) or half-way (a figure raises),
    keeps the previous site exactly as it was and leaves no temporary folder."""
    from sitegen.render import site as site_module
    from sitegen.store import Store

    site = tmp_path / "site"
    shutil.copytree(study.site, site)
    before = {p.relative_to(site): p.read_bytes() for p in site.rglob("*") if p.is_file()}
    with pytest.raises(StoreError, match="file not found"):
        render_site(site_config(tmp_path), Store(tmp_path / "missing"), study.catalog, site)

    def broken(*args, **kwargs):
        raise RuntimeError("figure failed")

    monkeypatch.setattr(site_module.figs, "render_figures", broken)
    with pytest.raises(RuntimeError, match="figure failed"):
        render_site(site_config(tmp_path), study.store, study.catalog, site)
    after = {p.relative_to(site): p.read_bytes() for p in site.rglob("*") if p.is_file()}
    assert after == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".site.")]


def test_a_malformed_crop_geometry_in_the_manifest_is_one_error_naming_the_crop(tmp_path):
    """A hand-edited geometry (a shape of two values) stops the render with one error naming
    the manifest, the crop and the field, not a traceback from inside the link's maker."""
    store = make_study_store(tmp_path / "results")
    manifest = store.read_manifest()
    manifest["store"]["imported_geometry"]["crops"]["crop1029"]["shape"] = [100, 75]
    store.write_manifest(manifest)
    catalog = load_catalog(ROOT / "content" / "crops_study.csv")
    with pytest.raises(StoreError, match=r"manifest\.json: crop crop1029: shape: expected 3 values "
                                         r"\(z, y, x\), got \[100, 75\]$"):
        render_site(site_config(tmp_path), store, catalog, tmp_path / "site")


def test_render_only_store_without_tables_computes_them(tmp_path):
    """A store holding only the published per-crop CSV renders; the tables are computed from it."""
    store = make_study_store(tmp_path / "results", with_tables=False, with_geometry=False)
    catalog = load_catalog(ROOT / "content" / "crops_study.csv")
    render_site(site_config(tmp_path), store, catalog, tmp_path / "site")
    results = (tmp_path / "site" / "results.html").read_text(encoding="utf-8")
    assert "tables were computed from it" in results
    assert (tmp_path / "site" / "tables" / "overall.csv").is_file()
    # Such a store has no wider suite: its page, still linked, says so and shows no table.
    assert "This store holds no wider suite, only" in " ".join(results.split())
    suite = _parse(tmp_path / "site" / "suite.html")
    assert "This store holds no wider suite: it was built from the per-crop membrane table alone" in (
        " ".join(_text(suite).split()))
    assert not list(suite.iter("table"))


def test_the_wider_suite_has_its_own_page_under_results(demo):
    """The wider suite's tables are on suite.html, not on Results (they made the study's Results
    page a megabyte). Results keeps a section of that name which links there (so an old
    results.html#suite link still lands on it), the navigation keeps its five links on every
    page and marks Results on the suite's page, whose crumb leads back to Results."""
    suite_tables = {"suite_stats_native", "suite_stats_matched", "consilience"}

    def tables(name):
        return {t.get("data-store-table") for t in _parse(demo.site / name).iter("table")
                if t.get("data-store-table")}

    assert suite_tables <= tables("suite.html")
    assert not tables("results.html") & suite_tables
    assert "per_crop" in tables("results.html") and "per_crop" not in tables("suite.html")
    results = _parse(demo.site / "results.html")
    heading = next(h for h in results.iter("h2") if h.get("id") == "suite")
    section = []
    for el in results.iter():
        if el is heading:
            section = [el]
        elif section and el.tag == "h2":
            break
        elif section:
            section.append(el)
    assert "suite.html" in [a.get("href") for el in section for a in el.iter("a")]
    # The ids the suite's sections had on Results stay there, so an old link lands beside the
    # link to their page rather than at the top.
    assert {"consilience", "at-each-crops-native-voxel", "matched-to-one-voxel-size"} <= {
        el.get("id") for el in section}
    # A table shown in parts says that its download is the whole table; one shown whole does not.
    suite_page = _parse(demo.site / "suite.html")
    for name, page in (("suite.html", suite_page), ("results.html", results)):
        for block in page.iter("div"):
            if "table-block" not in (block.get("class") or "").split():
                continue
            table = next(block.iter("table")).get("data-store-table")
            download = next(p for p in block.iter("p") if p.get("class") == "download")
            assert ("the whole table, every group" in _text(download)) == table.startswith(
                "suite_stats"), (name, block.get("id"))
    for name in ("index.html", "results.html", "suite.html", "crops/crop9001.html"):
        nav = next(n for n in _parse(demo.site / name).iter("nav") if n.get("aria-label") == "Site")
        links = [(_text(a), a.get("aria-current")) for a in nav.iter("a")]
        assert [label for label, _ in links] == ["Overview", "Methods", "Results", "Figures",
                                                 "Gallery"], name
        current = {"index.html": ("Overview", "page"), "results.html": ("Results", "page"),
                   "suite.html": ("Results", "true"), "crops/crop9001.html": ("Gallery", "true")}
        assert [(label, mark) for label, mark in links if mark] == [current[name]], name
    suite = _parse(demo.site / "suite.html")
    crumb = next(p for p in suite.iter("p") if p.get("class") == "crumbs")
    assert [a.get("href") for a in crumb.iter("a")] == ["results.html"]
    # The index's "where to go" names the page, and the search reaches it.
    assert "suite.html" in [a.get("href") for a in _parse(demo.site / "index.html").iter("a")]
    assert '"suite.html' in (demo.site / "static" / "search-index.js").read_text(encoding="utf-8")


# --- the Methods page --------------------------------------------------------------------------

def test_methods_has_mathml_reading_guide_and_doi_references(demo):
    """Equations are MathML (no TeX left, no CDN), the H guide is a table, references link DOIs."""
    page = demo.site / "methods.html"
    raw = page.read_text(encoding="utf-8")
    tree = _parse(page)
    assert len([el for el in tree.iter() if el.tag.endswith("math")]) >= 5
    assert "$$" not in raw and "\\frac" not in raw and "\\(" not in raw
    guide = next(t for t in tree.iter("table") if "reading-guide" in (t.get("class") or ""))
    assert len(list(guide.iter("tr"))) == 7
    # Each line: |H|, the sphere radius 1/|H| and the cylinder radius 1/(2|H|) (SPEC's 0.020 /nm
    # "microvillus shaft (50 nm)" is a 25 nm cylinder).
    shaft = next(tr for tr in guide.iter("tr") if "microvillus shaft" in _text(tr))
    assert [_text(td) for td in shaft.iter("td")][:3] == ["0.02", fmt(50.0, "sigma"),
                                                        fmt(25.0, "sigma")]
    refs = [a.get("href") for a in tree.iter("a") if (a.get("href") or "").startswith("https://doi.org/")]
    assert len(refs) >= 10 and "https://doi.org/10.1145/37401.37422" in refs
    cited = {a.get("href") for a in tree.iter("a") if (a.get("href") or "").startswith("#ref-")}
    assert cited and all(c[1:] in {el.get("id") for el in tree.iter("li")} for c in cited)
    # Numbered by first citation, as a reader expects: the citations in reading order, each
    # number's first use, run 1, 2, 3, ..., and every reference of the list is cited.
    order = [int(a.get("href")[len("#ref-"):]) for a in tree.iter("a")
             if (a.get("href") or "").startswith("#ref-")]
    first = list(dict.fromkeys(order))
    listed = [el for el in tree.iter("li") if (el.get("id") or "").startswith("ref-")]
    assert first == list(range(1, len(listed) + 1)), first
    # A title that ends in a question mark takes no full stop after it.
    assert not [_text(li) for li in listed if "?." in _text(li)]
    assert "cdn" not in raw.lower()


# --- the workflow ------------------------------------------------------------------------------

def _actionlint(path: Path) -> list[dict]:
    """Run actionlint on ``path``: a native binary on PATH if there is one, else the npm
    WebAssembly build that scripts/test installs into .cache/tools/actionlint (the test itself
    installs nothing)."""
    native = shutil.which("actionlint")
    if native:
        proc = subprocess.run([native, "-format", "{{json .}}", str(path)], capture_output=True,
                              text=True, timeout=60)
        # 0: clean, 1: problems found; anything else is the linter failing, not a clean file.
        assert proc.returncode in (0, 1), proc.stderr
        return json.loads(proc.stdout or "[]")
    node = shutil.which("node")
    module = ROOT / ".cache" / "tools" / "actionlint" / "node_modules" / "actionlint"
    if not (node and module.is_dir()):
        missing_tool("actionlint is not installed (neither on PATH nor in .cache/tools)")
    script = ("const {createLinter} = require(process.argv[1]);"
              "const fs = require('fs');"
              "createLinter().then(lint => console.log(JSON.stringify("
              "lint(fs.readFileSync(process.argv[2], 'utf8'), process.argv[2]))));")
    proc = subprocess.run([node, "-e", script, str(module), str(path)], capture_output=True,
                          text=True, timeout=120, check=True)
    return json.loads(proc.stdout)


def test_pages_workflow_passes_actionlint(tmp_path):
    """The Pages workflow lints clean, and the linter is live: a broken copy is reported."""
    workflow = ROOT / ".github" / "workflows" / "pages.yml"
    assert _actionlint(workflow) == []
    text = workflow.read_text(encoding="utf-8")
    for needed in ("actions/upload-pages-artifact@", "actions/deploy-pages@", "pages: write",
                   "id-token: write",
                   # sitegen's pages, templates and paper folder are read from its checkout
                   "pip install -e .",
                   # a site that warned is not published (README, --strict)
                   "sitegen build --strict"):
        assert needed in text
    broken = tmp_path / "broken.yml"
    broken.write_text(text.replace("steps.deployment.outputs.page_url", "steps.deployment.outputs.page_url }}${{ github.nosuch"),
                      encoding="utf-8")
    assert _actionlint(broken)


def test_colour_ranges_on_cards_come_from_the_store(demo):
    """The colour bar's upper end is the store's value (symmetric channels: lo = -hi)."""
    per_crop = demo.store.read_per_crop().set_index("crop")
    tree = _parse(demo.site / "gallery.html")
    cards = list(tree.iter("article"))
    # A card for every crop of the store: an empty gallery must not pass.
    assert sorted(c.get("data-crop") for c in cards) == sorted(per_crop.index)
    for card in cards:
        crop = card.get("data-crop")
        bars = {d.get("data-channel"): d for d in card.iter("div") if "colorbar" in (d.get("class") or "")}
        hi = next(s for s in bars["curvature"].iter("span") if s.get("class") == "hi")
        (inner,) = [s for s in hi.iter("span") if s.get("data-column")]
        assert inner.get("data-column") == "abs_curvature_p90_nm-1"
        value = per_crop.loc[crop, "abs_curvature_p90_nm-1"]
        assert _text(inner) == fmt(value, "curvature")
        lo = next(s for s in bars["curvature"].iter("span") if s.get("class") == "lo")
        assert _text(lo) == fmt(-value, "curvature")
        assert not math.isnan(value)


def test_every_card_shows_its_bd_clip_and_the_flagged_ones_their_badge(study):
    """SPEC section 3: bd-clip on every gallery card, an outlier badge where flagged. Counted from
    the store: each card holds exactly one bd-clip value, equal to fmt of its gap_bounded_frac,
    beside the crop's three headline medians (|H|, |d|, g, each fmt of its store cell), and the
    badge is on exactly the outlier table's crops (the study flags four)."""
    per_crop = study.store.read_per_crop().set_index("crop")
    flagged = set(study.store.read_table("outliers")["crop"])
    assert len(flagged) == 4
    tree = _parse(study.site / "gallery.html")
    cards = list(tree.iter("article"))
    assert {c.get("data-crop") for c in cards} == set(per_crop.index)
    badged = set()
    for card in cards:
        crop = card.get("data-crop")
        (stats,) = [p for p in card.iter("p") if p.get("class") == "card-stats"]
        values = [el for el in stats.iter() if el.get("data-column") == "gap_bounded_frac"]
        assert len(values) == 1, crop
        assert _text(values[0]) == fmt(per_crop.loc[crop, "gap_bounded_frac"], "fraction"), crop
        medians = [(el.get("data-column"), _text(el)) for el in stats.iter()
                   if el.get("data-table") == "per_crop" and el.get("data-column") != "gap_bounded_frac"]
        assert medians == [(c, fmt(per_crop.loc[crop, c], kind_of(c)))
                           for c in ("abs_curvature_p50_nm-1", "abs_deviation_p50_nm", "gap_p50_nm")]
        assert _text(stats).startswith("median |H| ") and " · bd-clip " in _text(stats)
        # Each with its unit as the tables' headers write it (1/nm, not "per nm").
        h, d, g = (t for _, t in medians)
        # A median gap of one working voxel says so (test_a_median_gap_at_the_grids_floor...).
        floor = " (the grid's floor)" if per_crop.loc[crop, "gap_p50_nm"] == 16.0 else ""
        assert (f"median |H| {h}\u00a01/nm · |d| {d}\u00a0nm · g {g}\u00a0nm{floor} · "
                "bd-clip") in _text(stats)
        if any("outlier" in (s.get("class") or "").split() for s in card.iter("span")):
            badged.add(crop)
    assert badged == flagged


def test_the_overview_says_over_how_many_crops_its_gap_is_taken(demo):
    """The headline table counts every crop, but g is the median over the crops with a gap: the
    Overview says so per group, as Results does (counted here from the per-crop table)."""
    per_crop = demo.store.read_per_crop()
    text = " ".join(_text(_parse(demo.site / "index.html")).split())
    lacking = []
    for (tissue, prep), group in per_crop.groupby(["tissue", "prep"], sort=True):
        with_gap = int(group["gap_p50_nm"].notna().sum())
        if with_gap < len(group):
            lacking.append(f"{tissue} / {prep}, {with_gap} of {len(group)}")
    assert lacking, "the demo has a group in which a crop has no gap"
    assert ("The crops column counts every crop, but g is the median over the crops that have a "
            "gap: " + "; ".join(lacking) + ".") in text
    assert "Where bd-clip is high, g rests on the part of the patch far from the crop's faces" in text


def test_a_card_without_a_gap_says_n_a_without_a_unit(demo):
    """A lone cell (bd-clip 1) has no finite gap: its card reads "g n/a", not "g n/a nm"."""
    per_crop = demo.store.read_per_crop().set_index("crop")
    lone = [c for c in per_crop.index if not per_crop.loc[c, "gap_p50_nm"] == per_crop.loc[c, "gap_p50_nm"]]
    assert lone, "the demo has a crop without a finite gap"
    tree = _parse(demo.site / "gallery.html")
    seen = []
    for card in tree.iter("article"):
        if card.get("data-crop") in lone:
            seen.append(card.get("data-crop"))
            (stats,) = [p for p in card.iter("p") if p.get("class") == "card-stats"]
            assert " · g n/a · bd-clip" in _text(stats) and "n/a\u00a0nm" not in _text(stats)
    assert sorted(seen) == sorted(lone)


def test_empty_outlier_table_says_how_many_groups_were_screened(demo):
    """No candidate is a finding: the Results page says how many (tissue, region group, prep)
    groups of three or more crops were screened (counted here from the per-crop table)."""
    from collections import Counter

    per_crop = demo.store.read_per_crop()
    groups = Counter((r.tissue, r.region_group, r.prep)
                     for r in per_crop.itertuples() if r.region_group)
    screened = sum(1 for n in groups.values() if n >= 3)
    results = (demo.site / "results.html").read_text(encoding="utf-8")
    # The demo's phantom groups are regular, so the screen flags nothing there.
    assert len(demo.store.read_table("outliers")) == 0 and screened > 0
    assert f"No crop flagged: {fmt(screened, 'count')} group(s) of 3 or more crops" in results
    assert "lie within 0.60\u20131.70 times its group median" in results
    assert "No rows: no group qualifies." not in results.split('id="table-outliers"')[1].split("</table>")[0]


def test_gap_colour_bar_is_na_where_no_gap_was_kept(demo):
    """A crop with bd-clip 1 keeps no gap: its gap colour bar reads n/a at both ends, though the
    store holds the default range [0, 120] nm for it (gallery.channel_range), and shows the
    mesh's grey with a note of why, not a gradient labelled n/a to n/a."""
    per_crop = demo.store.read_per_crop()
    none_kept = per_crop.loc[~np.isfinite(per_crop["gap_p50_nm"].astype(float)), "crop"].tolist()
    assert none_kept, "the demo should hold a crop without any kept gap (a lone cell)"
    gallery = _parse(demo.site / "gallery.html")
    for crop in none_kept:
        card = next(el for el in gallery.iter() if el.get("id") == f"card-{crop}")
        bar = next(el for el in card.iter() if el.get("class") == "colorbar"
                   and el.get("data-channel") == "gap")
        ends = [_text(el) for el in bar.iter() if el.get("class") in ("lo", "hi")]
        assert ends == ["n/a", "n/a"], (crop, ends)
        # No gradient to read: the bar is the mesh's grey, and the note says why.
        (strip,) = [el for el in bar.iter() if "bar" in (el.get("class") or "").split()]
        assert strip.get("class") == "bar empty" and strip.get("style") is None
        note = " ".join(_text(next(el for el in bar.iter() if el.get("class") == "legend-note"))
                        .split())
        bd_clip = fmt(per_crop.set_index("crop").loc[crop, "gap_bounded_frac"], "fraction")
        assert note == ("no value anywhere: every vertex is grey (no other cell lies within the "
                        f"crop's reach of this one: bd-clip {bd_clip})"), note
    # That grey is the meshes' own (glb.NEUTRAL_SRGB), in the stylesheet.
    css = (demo.site / "static" / "site.css").read_text(encoding="utf-8")
    rule = css.split(".colorbar .bar.empty {", 1)[1].split("}", 1)[0]
    grey = "#" + "".join(f"{round(255 * c):02x}" for c in glb.NEUTRAL_SRGB)
    assert f"background: {grey};" in rule, (rule, grey)


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_every_quoted_parameter_is_the_one_the_code_applies(kind, tmp_path_factory):
    """Each data-param span (Methods and Results quote the pipeline's parameters and rules) reads
    fmt of the value the code uses: the analysis parameters of the build's configuration, the
    statistics' rules in sitegen.stats, the summary's in sitegen.analysis.summary."""
    import sitegen.analysis.summary as summary_module
    import sitegen.stats as stats_module
    import sitegen.analysis.roughness as roughness_module
    import sitegen.suite_stats as suite_stats_module
    from sitegen.analysis.params import Params
    from sitegen.analysis.suite import SuiteParams

    built = built_site(kind, tmp_path_factory)
    seen = set()
    texts = defaultdict(set)
    for page in _pages(built.site):
        for el in _parse(page).iter():
            name = el.get("data-param") if isinstance(el.tag, str) else None
            if name is None:
                continue
            texts[name].add(_text(el))
            if name.startswith(("suite.contact_thresholds_nm.", "suite.roughness_scales_nm.")):
                field, index = name.split(".")[1], int(name.rsplit(".", 1)[1])
                value = getattr(SuiteParams(), field)[index]
                assert _text(el) == fmt(value, el.get("data-kind")), (page.name, name)
                seen.add(name)
                continue
            source, _, attr = name.rpartition(".")
            value = getattr({"stats": stats_module, "summary": summary_module,
                             "suite_stats": suite_stats_module, "suite": SuiteParams(),
                             "suite_default": SuiteParams(),
                             "roughness": roughness_module,
                             "": Params()}[source], attr)
            assert _text(el) == fmt(value, el.get("data-kind")), (page.name, name)
            seen.add(name)
    print(f"\n{kind}: {len(seen)} distinct parameters quoted")
    # One parameter reads alike wherever it is quoted (the negligible-delta cut read 0.147 in
    # one paragraph and 0.15 in another).
    assert {n: t for n, t in texts.items() if len(t) > 1} == {}
    assert {"working_voxel_nm", "stats.CONFIDENCE", "suite.matched_voxel_nm",
            "suite_stats.NEGLIGIBLE_DELTA", "suite.contact_thresholds_nm.4"} <= seen
    # The gap colour rule is quoted in both: the demo's meshes are drawn over it, and the
    # study's store (no meshes, no adaptive range) describes what a build from its crops draws.
    assert "summary.GAP_CLIM_FLOOR_NM" in seen


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_pages_say_where_the_per_crop_numbers_come_from(kind, tmp_path_factory):
    """The demo must not pass its phantoms off as CellMap data, nor the study build the published
    values as its own measurements: Overview and Methods say which it is, counted from the
    catalog's sources (phantom:...) and from the manifest (rows without a fingerprint were not
    computed by this store)."""
    built = built_site(kind, tmp_path_factory)
    phantoms_n = sum(e.source.startswith("phantom:") for e in built.catalog)
    manifest = built.store.read_manifest().get("crops", {})
    rows = built.store.read_per_crop()["crop"]
    imported = sum(1 for c in rows if not manifest.get(c, {}).get("fingerprint"))
    expected = (f"computed={len(rows) - imported},elsewhere=0,imported={imported},rows={len(rows)},"
                f"synthetic={phantoms_n if kind == 'demo' else 0}")
    for name in ("index.html", "methods.html"):
        note = [el for el in _parse(built.site / name).iter() if el.get("class") == "provenance"]
        assert len(note) == 1 and note[0].get("data-provenance") == expected, (name, expected)
        text = _text(note[0])
        links = [a for a in note[0].iter("a") if "published per-crop table" in _text(a)]
        if kind == "demo":
            assert phantoms_n == len(rows) and "synthetic phantoms" in text
            assert f"All {len(rows)} crops of this build are synthetic phantoms" in text
            assert links == []
        else:
            assert imported == len(rows) == 55 and "imported" in text
            assert "The per-crop values of all 55 crops are imported" in text
            # The study's [site] published_url: the imported table links to where it was
            # published, so a reader can trace its numbers.
            assert [a.get("href") for a in links] == ["https://github.com/avweigel/ecs-analysis"]


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_methods_describes_what_this_store_holds(kind, tmp_path_factory):
    """The published table has neither the robust channel nor the adaptive gap range; Methods
    says the first for the study build and describes both for the demo's own analysis."""
    built = built_site(kind, tmp_path_factory)
    text = " ".join(_text(_parse(built.site / "methods.html")).split())
    columns = set(built.store.read_per_crop().columns)
    has_extras = {"abs_curvature_robust_p50_nm-1", "gap_clim_hi_nm"} <= columns
    assert has_extras == (kind == "demo")
    assert ("which has no robust columns" in text) == (not has_extras)
    # The test configuration keeps the default ECS classes (ecs alone): Methods names them and
    # says that the study also counted basement membrane.
    page = (built.site / "methods.html").read_text(encoding="utf-8")
    assert '<span data-ecs-classes="ecs"><code>ecs</code></span>' in page
    assert "the study also counted basement membrane (bm) as ECS" in text
    # The gap's colour range: the demo's meshes are drawn over the adaptive range its store
    # holds; the study's store has none and no meshes, so Methods describes the range a build
    # from the crops would draw, not a fallback that draws nothing.
    assert "drawn from its 10th to its 90th percentile" not in text
    assert "th percentile of g, so that crops with tight contacts share one scale" in text
    assert ("This build's store holds no meshes" in text) == (kind == "study")


def test_the_shipped_study_store_carries_the_studys_geometry():
    """study/results/manifest.json is scripts/make_study_catalog.py's output: the imported
    geometry of all 55 crops, equal to what the study's inspection records give, and no crop
    entry (the rows are imported, not computed, so a full build may never drop them)."""
    import sitegen.render.neuroglancer as ngm

    records = json.loads((ROOT / "reference" / "ecs-analysis" / "docs" / "membranes"
                          / "manifest_inspect.json").read_text(encoding="utf-8"))
    manifest = json.loads((ROOT / "study" / "results" / "manifest.json").read_text(encoding="utf-8"))
    shipped = manifest["store"][ngm.IMPORTED_GEOMETRY]
    with open(ROOT / "reference" / "ecs-analysis" / "results" / "native_volume_fraction.csv",
              newline="", encoding="utf-8") as fh:
        classes = ngm.study_ecs_classes(csv.DictReader(fh))
    assert shipped["crops"] == ngm.imported_geometry(records, provenance="",
                                                     ecs_classes=classes)["crops"]
    assert len(shipped["crops"]) == 55 and manifest.get("crops", {}) == {}
    assert "manifest_inspect.json" in shipped["provenance"]


def test_the_shipped_study_store_holds_current_measurement_figures():
    """The study's Methods page quotes sitegen's own figures of the method, kept in
    study/results/manifest.json with the parameters and the analysis code they were measured with.
    After a change to the analysis or the reader they are stale, and this test says so."""
    from sitegen.freshness import code_version, params_dict
    from sitegen.config import load_config
    from sitegen.render.quantities import has_all_figures

    manifest = json.loads((ROOT / "study" / "results" / "manifest.json").read_text(encoding="utf-8"))
    measured = manifest["store"]["measurements"]
    refresh = "run: .venv/bin/sitegen measure --config content/study.toml, and commit the manifest"
    assert measured["code_version"] == code_version(), f"stale measurement figures; {refresh}"
    from sitegen.phantoms.layout import generator_hash

    assert measured["phantoms"] == generator_hash(), f"phantoms changed since; {refresh}"
    config = load_config(ROOT / "content" / "study.toml")
    assert measured["params"] == params_dict(config), refresh
    assert has_all_figures(manifest)
    # ... and the suite's, with its own table and code.
    from sitegen.analysis.suite_calibration import SUITE_FIGURE_KEYS
    from sitegen.freshness import suite_code_version, suite_dict

    assert measured["suite_code_version"] == suite_code_version(), f"stale suite figures; {refresh}"
    assert measured["suite"] == json.loads(json.dumps(suite_dict(config))), refresh
    assert SUITE_FIGURE_KEYS <= set(measured["figures"])


def test_study_results_say_how_they_compare_with_the_published_tables(study):
    """The store keeps the study's published per-tissue tables; Results says, row by row, where
    the recomputed table differs. Independently of the renderer: counting the published table's
    n against the per-crop table finds exactly one stale row (Cortex / Rapid HPF, published 2,
    per-crop 5), and every other row agrees."""
    import pandas as pd

    published = pd.read_csv(ROOT / "reference" / "ecs-analysis" / "results"
                            / "membrane_topology_by_tissue.csv")
    per_crop = study.store.read_per_crop()
    stale = [(r.tissue, r.prep, r.n_crops, int(((per_crop["tissue"] == r.tissue)
                                                 & (per_crop["prep"] == r.prep)).sum()))
             for r in published.itertuples() if r.n_crops != ((per_crop["tissue"] == r.tissue)
                                                              & (per_crop["prep"] == r.prep)).sum()]
    assert stale == [("Cortex", "Rapid HPF", 2, 5)]
    notes = {el.get("data-published-table"): " ".join(_text(el).split())
             for name in ("results.html", "suite.html") for el in _parse(study.site / name).iter()
             if el.get("class") == "published-check"}
    assert set(notes) == {"overall", "overall_no_outliers", "suite_stats_native"}
    suite_note = notes.pop("suite_stats_native")
    n_stats = len(pd.read_csv(ROOT / "reference" / "ecs-analysis" / "results" / "stats_native.csv"))
    # Deterministic columns all agree (tests/test_suite_stats.py checks them one by one).
    assert (f"agree to float rounding in {fmt(n_stats, 'count')} of the {fmt(n_stats, 'count')} "
            "rows here") in suite_note
    # Whether the interval of the difference of medians excludes zero: counted here from the two
    # files (keyed by metric, label and group), not by the renderer's code. The two intervals were
    # drawn differently (exact here, Monte Carlo in the study), so their ends differ in many rows,
    # but, an independent reviewer found, never on which side of zero they lie.
    ours_stats = study.store.read_table("suite_stats_native")
    keys = ["metric", "column", "label", "group_type", "group_value"]
    paired = ours_stats.merge(pd.read_csv(ROOT / "reference" / "ecs-analysis" / "results"
                                          / "stats_native.csv"), on=keys, suffixes=("", "_pub"))
    assert len(paired) == n_stats

    def excludes_zero(suffix):
        return ((paired["diff_ci_lo" + suffix] > 0) | (paired["diff_ci_hi" + suffix] < 0)).to_numpy()

    assert excludes_zero("").any() and not excludes_zero("").all()
    same_zero = int((excludes_zero("") == excludes_zero("_pub")).sum())
    assert same_zero == n_stats
    assert f"and whether it excludes zero in {fmt(same_zero, 'count')}." in suite_note
    assert "the interval of the difference of medians agrees in" in suite_note
    # Rows where the exact p and the study's (scipy's default, which reproduces all 198 of its
    # values, an independent reviewer found) fall on opposite sides of 0.05 are named.
    # "Here" is the exact permutation p, recomputed below by brute force over every labelling;
    # "the study's" is its stats_native.csv.
    import itertools

    def exact_p(file, column, group_column, group):
        table = pd.read_csv(ROOT / "study" / "results" / "suite" / file)
        table = table[table[group_column] == group]
        values = table[column].to_numpy(float)
        chem = (table["prep"] == "Chemical").to_numpy()
        n, k = len(values), int(chem.sum())

        def u(mask):
            a, b = values[mask], values[~mask]
            return ((a[:, None] > b[None, :]).sum() + 0.5 * (a[:, None] == b[None, :]).sum())

        centre = k * (n - k) / 2
        observed = abs(u(chem) - centre)
        hits = total = 0
        for pick in itertools.combinations(range(n), k):
            mask = np.zeros(n, bool)
            mask[list(pick)] = True
            hits += abs(u(mask) - centre) >= observed - 1e-9
            total += 1
        return hits / total

    study_p = pd.read_csv(ROOT / "reference" / "ecs-analysis" / "results" / "stats_native.csv")

    def theirs(metric, group):
        (p,) = study_p[(study_p["label"] == metric) & (study_p["group_value"] == group)]["mw_p"]
        return p

    crossing = [("gap p50 nm", "Cortex", exact_p("native_voronoi_gap.csv", "percentiles_nm_p50",
                                                   "tissue", "Cortex")),
                ("contact<80nm", "Cortex", exact_p("native_voronoi_gap.csv",
                                                     "contact_fractions_p80", "tissue", "Cortex")),
                ("cells/um3", "Bile canaliculus", exact_p("native_sa_v.csv", "cell_density_per_um3",
                                                          "region_group", "Bile canaliculus"))]
    # Named as the table above prints them, not by the study's labels.
    shown = {"gap p50 nm": "Voronoi gap (Metric 5), p50 (nm)",
             "contact<80nm": "share of Voronoi faces under 80 nm",
             "cells/um3": "cells per µm³"}
    # In the table's p format (three decimals), as the table above prints the same cells, but
    # never so few digits that a value prints on the wrong side of 0.05 (the study's 0.04975
    # for cells per µm³ is not "0.050"): each printed value is its own value rounded to the
    # digits printed, on its side of 0.05, and has three decimals unless those would cross.
    head = "The two fall on opposite sides of 0.05 in 3 rows: "
    assert head in suite_note
    listed = suite_note.split(head, 1)[1]
    for m, g, p in crossing:
        assert (p < 0.05) != (theirs(m, g) < 0.05)
        found = re.search(re.escape(f"{shown[m]} in {g} (") + r"([0-9.]+) here, ([0-9.]+) in the "
                          r"study's\)", listed)
        assert found, (m, g)
        for printed, value in zip(found.groups(), (p, theirs(m, g))):
            places = len(printed.split(".")[1])
            assert float(printed) == round(value, places), (m, g, printed, value)
            assert (float(printed) < 0.05) == (value < 0.05), (m, g, printed, value)
            crosses = (round(value, 3) < 0.05) != (value < 0.05)
            assert places == (4 if crosses else 3), (m, g, printed)
    assert "0.044 here" in listed and "0.0442" not in listed
    assert "0.050 in the study's" not in listed
    for text in notes.values():
        assert f"{fmt(len(published) - 1, 'count')} of the {fmt(len(published), 'count')} rows here agree" in text
        assert ("Cortex / Rapid HPF differs: n = 5 here, 2 in the published table, while the "
                "per-crop table holds 5 such crops") in text
        assert text.count(" differs") == 1
        # Which two: the study's PROVENANCE (reference/ecs-analysis) names crop1116 and crop1141
        # as the published row's, found here by summarising every pair of the five.
        assert ("Its published values are those of crop1116 and crop1141 alone, summarised as "
                "here: the published table leaves out crop1140, crop1142 and crop1143.") in text


def test_study_results_say_where_g_sits_at_its_floor_and_how_d_follows_h(study):
    """Counted from the published per-crop table, independently of sitegen: 4 of the 7 Cortex
    Chemical crops have a median gap of exactly one working voxel (16 nm), and across the 55
    crops the median |d| follows the median |H| with Spearman's rho 0.98 (scipy on the raw
    columns). Results says both, and the paper's macros carry the same numbers."""
    import pandas as pd
    from scipy.stats import spearmanr

    table = pd.read_csv(ROOT / "reference" / "ecs-analysis" / "results"
                        / "membrane_topology_per_crop.csv")
    at = table[table["gap_p50_nm"] == 16.0]
    assert list(at[["tissue", "prep"]].drop_duplicates().itertuples(index=False, name=None)) == [
        ("Cortex", "Chemical")]
    n_cortex = int(((table["tissue"] == "Cortex") & (table["prep"] == "Chemical")).sum())
    rho = spearmanr(table["abs_curvature_p50_nm-1"], table["abs_deviation_p50_nm"]).statistic
    text = " ".join(_text(_parse(study.site / "results.html")).split())
    assert (f"{len(at)} of the {table['gap_p50_nm'].notna().sum()} crops with a median gap sit "
            f"exactly at that floor (Cortex / Chemical: {len(at)} of {n_cortex}; marked \u2021 in "
            "the every-crop table and \"the grid's floor\" on their cards)") in text
    # The next distance between voxel centres is the face diagonal: 16 nm x sqrt(1 + 1).
    assert "(16 nm), and its next value is 22.6 nm." in text
    # The Overview's headline table shows those groups' g too, so it says the same under it
    # (a reader took Cortex's 16.0 against 27.7 for a measured difference).
    overview = " ".join(_text(_parse(study.site / "index.html")).split())
    assert (f"g cannot read below one working voxel (16 nm, next 22.6 nm), and {len(at)} of the "
            f"{table['gap_p50_nm'].notna().sum()} crops with a median gap sit at that floor "
            f"(Cortex / Chemical: {len(at)} of {n_cortex}): there a difference of one grid step "
            "is the grid's resolution.") in overview
    assert (f"Across the 55 crops, Spearman's rank correlation of the median |d| with the median "
            f"|H| is rho = {fmt(rho, 'delta')}.") in text
    assert "alike, and here they do: they are one line of evidence, not two" in text
    from sitegen.render.quantities import collect_quantities
    from sitegen.analysis.params import Params

    macros = {q.macro: q.text for q in collect_quantities(study.store, Params())}
    assert macros["NCropsGapAtFloor"] == fmt(len(at), "count")
    assert macros["AbsHAbsDSpearman"] == fmt(rho, "delta") == "0.98"


def test_study_results_say_which_group_the_outlier_screen_flags_most_of(study):
    """Three of the six Chemical Hepatocyte lateral crops are candidates: a spread group, not a
    group with a stray crop, and Results says so (counted here from the site's own download)."""
    text = " ".join(_text(_parse(study.site / "results.html")).split())
    flagged = pd.read_csv(study.site / "tables" / "outliers.csv").groupby(
        ["tissue", "region_group", "prep"]).agg(k=("crop", "size"), n=("group_n", "first"))
    spread = [(key, r.k, r.n) for key, r in flagged.iterrows() if r.k / r.n > 1 / 3]
    assert len(spread) == 1
    (tissue, region, prep), k, n = spread[0]
    assert (f"The screen flags {k} of the {n} {tissue} {region} {prep} crops. Where more than a "
            "third of a group is far from its median, the group is spread") in text


def test_study_results_say_how_far_the_one_preparation_groups_move_the_tissue_rows(study):
    """Liver's Chemical row holds its three Space of Disse crops, a region imaged after
    chemical fixation only; without them its median |H| and |d| are about HPF's. The figures
    are recomputed here from the site's per-crop download (the middle of nine values)."""
    import statistics

    table = pd.read_csv(study.site / "tables" / "per_crop.csv", keep_default_na=False,
                        na_values=[""])
    liver = table[(table["tissue"] == "Liver") & (table["prep"] == "Chemical")]
    left = liver[liver["region_group"] != "Space of Disse"]
    h = fmt(statistics.median(left["abs_curvature_p50_nm-1"]), "curvature")
    d = fmt(statistics.median(left["abs_deviation_p50_nm"]), "length")
    h_all = fmt(statistics.median(liver["abs_curvature_p50_nm-1"]), "curvature")
    d_all = fmt(statistics.median(liver["abs_deviation_p50_nm"]), "length")
    for page in ("results.html", "index.html"):
        text = " ".join(_text(_parse(study.site / page)).split()).replace("\u00a0", " ")
        assert (f"Liver's median |H| and |d| are {h} 1/nm and {d} nm after chemical fixation "
                f"({len(left)} crops; {h_all} and {d_all} nm with them), against ") in text, page


def test_demo_results_have_no_published_comparison(demo):
    page = _parse(demo.site / "results.html")
    assert not [el for el in page.iter() if el.get("class") == "published-check"]


def test_check_names_site_downloads_and_meshes_that_are_not_the_stores(demo, tmp_path):
    """The site's CSV downloads and GLB meshes are the store's files themselves. An edited
    download or a corrupted mesh passed `sitegen check` (only the pages' numbers were read)."""
    import dataclasses
    import shutil

    from sitegen.check import _site_copies

    copy = tmp_path / "site"
    shutil.copytree(demo.site, copy)
    config = site_config(demo.root)
    config = dataclasses.replace(config, paths=dataclasses.replace(
        config.paths, results=demo.store.root, site=copy))
    assert _site_copies(config, demo.store) == []
    overall = copy / "tables" / "overall.csv"
    overall.write_text(overall.read_text().replace("Liver", "Livre", 1))
    mesh = sorted((copy / "gallery").glob("*/curvature.glb"))[0]
    mesh.write_bytes(mesh.read_bytes()[:-16])
    (copy / "tables" / "suite" / "native_sa_v.csv").unlink()
    problems = _site_copies(config, demo.store)
    crop = mesh.parent.name
    assert problems == [
        "site tables/overall.csv: differs from the store's tables/overall.csv; the site's copy "
        "must be the store's file itself",
        "site tables/suite/native_sa_v.csv: missing (the store has suite/native_sa_v.csv)",
        f"site gallery/{crop}/curvature.glb: differs from the store's crops/{crop}/curvature.glb; "
        "the site's copy must be the store's file itself",
    ]


def test_results_say_where_g_rests_on_fewer_crops_than_n(demo):
    # The overall table's n counts every crop; its g median is over the crops with a gap.
    import numpy as np

    per_crop = demo.store.read_per_crop()
    text = " ".join(_text(_parse(demo.site / "results.html")).split())
    expected = []
    for (tissue, prep), sub in per_crop.groupby(["tissue", "prep"], sort=True):
        k = int(np.isfinite(sub["gap_p50_nm"].astype(float)).sum())
        if k < len(sub):
            expected.append(f"{tissue} / {prep}, {k} of {len(sub)} crops")
    assert expected, "the demo holds crops without a gap (crop9041, crop9042)"
    for item in expected:
        assert item in text


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_no_cell_prints_a_programming_languages_missing_value(kind, tmp_path_factory):
    """A missing value is the formatter's n/a on every page, as in the paper: the consilience
    table's "agree" column printed Python's None for the study's single-crop groups."""
    built = built_site(kind, tmp_path_factory)
    site = built.site
    leaked = [(page.name, _text(el).strip()) for page in _pages(site)
              for el in _parse(page).iter() if el.tag in ("td", "th")
              and _text(el).strip() in ("None", "nan", "NaN", "<NA>", "NaT")]
    assert leaked == []
    if kind == "study":
        assert built.store.read_table("consilience")["agree"].isna().any()  # printed None


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_pages_write_units_with_their_signs(kind, tmp_path_factory):
    """µm³ and µm², in the text and in every tooltip, as Results writes them: the crop pages
    and the column tooltips printed the schema's ASCII 'um^3'."""
    site = built_site(kind, tmp_path_factory).site
    found = []
    for page in _pages(site):
        for el in _parse(page).iter():
            if not isinstance(el.tag, str):
                continue
            for text in (el.text or "", el.tail or "", el.get("title") or ""):
                if re.search(r"\b[un]m\^[23]", text):
                    found.append((page.name, text.strip()[:80]))
    assert found == []


def test_every_results_table_defines_its_columns_in_the_page(study):
    """Touch and keyboard users never see a tooltip: under each table a definitions list names
    every column header with its tooltip's text, on Results and on the wider suite's page."""
    blocks = [el for name in ("results.html", "suite.html") for el in _parse(study.site / name).iter("div")
              if "table-block" in (el.get("class") or "")]
    assert len(blocks) >= 10
    for block in blocks:
        # The column headers (not the rows' headers, nor the merged label a narrow screen shows
        # in place of the key columns).
        heads = [(_text(th), th.get("title")) for th in block.find(".//thead").iter("th")
                 if "row-label" not in (th.get("class") or "")]
        details = next(d for d in block.iter("details") if "definitions" in (d.get("class") or ""))
        shown = details.find("dl")   # the shown columns' list (the file's others follow it)
        terms = [_text(dt) for dt in shown.iter("dt")]
        meanings = [_text(dd) for dd in shown.iter("dd")]
        assert list(zip(terms, meanings)) == heads, block.get("id")


@pytest.mark.parametrize("kind", ["study", "demo"])
def test_every_column_a_table_says_its_download_holds_is_in_the_download(kind, tmp_path_factory):
    """"Also in <name>.csv, not shown here" names columns of that file, as the file's header
    has them. Both stores' per-crop tables hold the dataset column: a computed store's rows
    carry it, and a build writes the catalog's into the study's imported table, which named
    none (sync_with_catalog)."""
    import csv

    built = built_site(kind, tmp_path_factory)
    named = {}
    for page in ("results.html", "suite.html"):
        for block in _parse(built.site / page).iter("div"):
            if "table-block" not in (block.get("class") or ""):
                continue
            also = next((p for p in block.iter("p") if "also-in-file" in (p.get("class") or "")),
                        None)
            if also is None:
                continue
            file = re.fullmatch(r"Also in (\S+)\.csv, not shown here:", _text(also)).group(1)
            details = next(d for d in block.iter("details")
                           if "definitions" in (d.get("class") or ""))
            more = list(details)[list(details).index(also) + 1]   # the list after the line
            named.setdefault(file, set()).update(_text(dt) for dt in more.iter("dt"))
    assert "per_crop" in named
    for file, columns in named.items():
        path = built.site / "tables" / f"{file}.csv"
        if not path.is_file():
            path = built.site / "tables" / "suite" / f"{file}.csv"
        with path.open(newline="", encoding="utf-8") as handle:
            header = next(csv.reader(handle))
        assert columns <= set(header), (file, columns - set(header))
    per_crop = (built.site / "tables" / "per_crop.csv").read_text(encoding="utf-8").split("\n")[0]
    assert "dataset" in per_crop.split(",")
    assert "dataset" in named["per_crop"]


def test_suite_tables_print_what_each_measure_is(study):
    # The study's labels ("width p25 nm", "prot/um2") key the rows; the page prints what the
    # measure is (the width is the narrow ECS's half-width, the gap Metric 5's).
    from sitegen.suite_stats import DISPLAY_LABELS, STATS_METRICS, display_label

    # Every measure has its own words: the fixed ones by name, the roughness at any scale.
    assert set(DISPLAY_LABELS) == {column for _, column, _ in STATS_METRICS
                                   if not column.startswith("roughness")}
    assert all(display_label(column) != label for _, column, label in STATS_METRICS)
    text = " ".join(_text(_parse(study.site / "suite.html")).split())
    for label in ("narrow ECS half-width, p25 (nm)", "Voronoi gap (Metric 5), p50 (nm)",
                  "protrusions per µm²"):
        assert label in text
    assert "width p25 nm" not in text


def test_the_suite_page_says_how_many_rows_survive_a_false_discovery_rate(study):
    # Counted from the store's table, independently of the page's helper.
    import pandas as pd

    table = pd.read_csv(study.site / "tables" / "suite_stats_native.csv")
    p05, q05 = int((table["mw_p"] < 0.05).sum()), int((table["mw_q"] < 0.05).sum())
    assert p05 > q05  # the study's 19 rows below 0.05 do not survive BH over 198 tests
    text = " ".join(_text(_parse(study.site / "suite.html")).split())
    assert (f"Of these {len(table)} rows, {p05} have p < 0.05 and {q05} keep q < 0.05, the "
            "Benjamini-Hochberg q-value over the whole table") in text


@pytest.mark.parametrize("body,line,message", [
    ("Intro.\n\n{{ results_table(\"overal\") }}\n", 7,
     "PageError: no table 'overal' (tables: per_crop, consilience, "),
    ("Intro.\n{% for r in rows(\"overall\") %}{{ r.num(\"n_crop\") }}{% endfor %}\n", 6,
     "PageError: table 'overall' has no column 'n_crop' (columns: tissue, prep, n_crops, "),
    ("Intro.\n\n{{ 1 / 0 }}\n", 7, "ZeroDivisionError: division by zero"),
    ("{{ value(\"overall\", \"Liver\", \"n_crops\") }}\n", 5,
     "PageError: table 'overall' has 0 rows with key 'Liver' (a key is tissue|prep; keys: "
     "'Cortex|Chemical', 'Cortex|Rapid HPF', 'Heart|Chemical', "),
    ("{{ figure(\"nope\") }}\n", 5, "PageError: no figure 'nope' (figures: strip, "),
    # A view of a table that it lacks names the views it has.
    ("{{ results_table(\"overall\", view=\"share\") }}\n", 5,
     "PageError: results_table('overall', view='share'): table 'overall' has no view 'share' "
     "(it has 'shares')"),
    ("Intro.\n{{ provenance_notes() }}\n", 6, "UndefinedError: 'provenance_notes' is undefined"),
    ("Intro.\n\n\n{% if %}\n", 8, "TemplateSyntaxError: Expected an expression"),
    # Line breaks inside a displayed equation and inside inline math both count.
    ("$$\nx + y\n$$\nb \\(p\n+ q\\)\n{{ nope }}\n", 10, "UndefinedError: 'nope' is undefined"),
    ("$$\nx + y\n$$\nb \\(p\n+ q\\)\n{% if %}\n", 10, "TemplateSyntaxError: Expected an expression"),
    # A helper's misspelt name or kind, and a kind where the column decides it.
    ("Intro.\n{{ param(\"working_voxel\", \"parameter\") }}\n", 6,
     "PageError: no [analysis] parameter 'working_voxel' ([analysis] parameters: "),
    ("{{ param(\"working_voxel_nm\", \"bogus\") }}\n", 5,
     "PageError: unknown number kind 'bogus' (kinds: curvature, study_h, length, gap, "),
    ("{{ measured(\"flat_tilted_abs_curvature_p50_nm-1\", \"bogus\") }}\n", 5,
     "PageError: unknown number kind 'bogus' (kinds: "),
    ("{{ stat_param(\"OUTLIER_HIGHER\", \"ratio\") }}\n", 5,
     "PageError: no statistics rule 'stats.OUTLIER_HIGHER' (statistics rules: "),
    ("{{ value(\"overall\", \"Liver|Chemical\", \"gap_p50_nm_median\", \"gap\") }}\n", 5,
     "PageError: a table's number is rounded as its column's kind ('gap_p50_nm_median': 'gap', "),
    ("{% for r in rows(\"overall\") %}{{ r.num(\"n_crops\", \"count\") }}{% endfor %}\n", 5,
     "PageError: a table's number is rounded as its column's kind ('n_crops': 'count', "),
])
def test_a_mistake_in_a_page_is_one_error_naming_its_file_and_line(tmp_path, body, line, message):
    """An author's mistake in a content page: one error with the page's path, the line in the
    file (front matter counted) and what is wrong, not a traceback from inside the renderer."""
    store = make_study_store(tmp_path / "results", with_geometry=False)
    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    page = pages / "index.md"
    page.write_text("---\ntitle: Overview\nauthor: x\n---\n" + body, encoding="utf-8")
    from sitegen.errors import ConfigError

    with pytest.raises(ConfigError) as caught:
        render_site(site_config(tmp_path), store, load_catalog(ROOT / "content" / "crops_study.csv"),
                    tmp_path / "site")
    text = str(caught.value)
    assert "\n" not in text
    assert text.startswith(f"{page}:{line}: {message}"), text
    assert not (tmp_path / "site").exists()  # nothing half-rendered is left


def test_a_heading_holding_a_number_keeps_its_address_from_build_to_build(tmp_path):
    """A heading's id is made from its words with the number a helper put there (the stash's
    placeholder carries a tag that is new in every build, and the id changed with it). A
    project's own sub-page with its own heading gets the crumb under that heading, named as it
    is, and its browser title from it unless its front matter names one."""
    import pandas as pd

    store = make_study_store(tmp_path / "results", with_geometry=False)
    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    (pages / "notes.md").write_text(
        '## Gap of {{ value("overall", "Liver|Chemical", "gap_p50_nm_median") }} nm\n\nText.\n',
        encoding="utf-8")
    (pages / "suite.md").write_text("# Our suite\n\nText.\n", encoding="utf-8")
    catalog = load_catalog(ROOT / "content" / "crops_study.csv")
    ids = []
    for name in ("site-1", "site-2"):
        render_site(site_config(tmp_path), store, catalog, tmp_path / name)
        overall = pd.read_csv(tmp_path / name / "tables" / "overall.csv")   # the raw values
        gap = overall[(overall["tissue"] == "Liver") & (overall["prep"] == "Chemical")][
            "gap_p50_nm_median"].item()
        heading = next(h for h in _parse(tmp_path / name / "notes.html").iter("h2"))
        ids.append(heading.get("id"))
        assert _text(heading) == f"Gap of {fmt(gap, 'gap')} nm"
    assert ids[0] == ids[1] == "gap-of-" + re.sub(r"[^\w]", "", fmt(gap, "gap")) + "-nm"
    suite = _parse(tmp_path / "site-1" / "suite.html")
    main = next(el for el in suite.iter("main"))
    shown = [(el.tag, _text(el)) for el in main if el.tag in ("h1", "p")][:2]
    assert shown == [("h1", "Our suite"), ("p", "Results › Our suite")]
    # Without a front-matter title the browser's title is the heading's, as in MkDocs; a
    # page whose front matter names one keeps it (the navigation's label too).
    assert _text(next(suite.iter("title"))).startswith("Our suite | ")
    (pages / "suite.md").write_text("---\ntitle: Broader\n---\n# Our suite\n\nText.\n",
                                    encoding="utf-8")
    render_site(site_config(tmp_path), store, catalog, tmp_path / "site-3")
    titled = _parse(tmp_path / "site-3" / "suite.html")
    assert _text(next(titled.iter("title"))).startswith("Broader | ")


def test_a_page_that_is_not_utf8_is_one_error(tmp_path):
    store = make_study_store(tmp_path / "results", with_geometry=False)
    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    (pages / "index.md").write_bytes(b"\xff\xfeOverview in another encoding\n")
    from sitegen.errors import ConfigError

    with pytest.raises(ConfigError, match=r"index\.md: not UTF-8 text \(byte 0\)"):
        render_site(site_config(tmp_path), store, load_catalog(ROOT / "content" / "crops_study.csv"),
                    tmp_path / "site")


def test_a_fault_inside_sitegen_keeps_its_traceback_rather_than_blaming_the_page(tmp_path,
                                                                                 monkeypatch):
    """A KeyError raised inside a helper's own code is sitegen's bug: it must not be reported as
    a mistake on the page line that called the helper."""
    import sitegen.render.page_globals as page_globals

    store = make_study_store(tmp_path / "results", with_geometry=False)

    def broken(*args, **kwargs):
        return {}["rows"]

    monkeypatch.setattr(page_globals, "table_view", broken)
    with pytest.raises(KeyError, match="rows"):
        render_site(site_config(tmp_path), store, load_catalog(ROOT / "content" / "crops_study.csv"),
                    tmp_path / "site")


def test_a_mistake_in_a_template_names_the_template_file(tmp_path):
    store = make_study_store(tmp_path / "results", with_geometry=False)
    templates = tmp_path / "templates"
    templates.mkdir()
    (templates / "page.html").write_text("<html><body>{{ content }}{{ page_title.nosuch() }}"
                                         "</body></html>\n", encoding="utf-8")
    from sitegen.errors import ConfigError

    with pytest.raises(ConfigError) as caught:
        render_site(site_config(tmp_path), store, load_catalog(ROOT / "content" / "crops_study.csv"),
                    tmp_path / "site")
    assert str(caught.value).startswith(f"{templates / 'page.html'}:1: UndefinedError: "), caught.value


def test_page_warnings_name_an_unplaced_page_and_an_unknown_front_matter_key(tmp_path):
    from sitegen.render.site import page_warnings, site_pages

    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    (pages / "about.md").write_text("---\ntitle: About\n---\nHi.\n", encoding="utf-8")
    (pages / "Our Notes.md").write_text("Hi.\n", encoding="utf-8")
    (pages / "tables.md").write_text("Hi.\n", encoding="utf-8")
    (pages / "index.md").write_text("---\ntitel: Overview\n---\nHi.\n", encoding="utf-8")
    lines = page_warnings(site_config(tmp_path))
    assert lines == [
        f"{pages / 'Our Notes.md'}: not rendered: a page's name is lower-case letters, digits, '-' "
        "and '_'",
        f"{pages / 'index.md'}: front matter 'titel' is not a key a page has (title); it is ignored",
        f"{pages / 'tables.md'}: not rendered: 'tables' is a folder of the site"]
    # A page of the project's own is a page of the site, after sitegen's, by its title.
    assert site_pages(site_config(tmp_path))[-1] == ("about", "about.html", "About")
    # sitegen's own pages raise nothing.
    assert page_warnings(site_config(tmp_path / "elsewhere")) == []


def test_a_page_added_to_sitegens_own_pages_but_not_to_its_list_is_named(tmp_path, monkeypatch):
    """A page put in sitegen's own content/pages/ (a maintainer's new default page) is not a page
    of the site until PAGES lists it: the build says so, rather than leaving it out unseen, and
    points at the list; a project's own folder is read as before. sitegen's root is a copy here,
    so that no file is added to the checkout."""
    import shutil

    from sitegen.render import pages as pages_module
    from sitegen.render import site
    from sitegen.render.site import page_warnings, site_pages

    root = tmp_path / "sitegen"
    shutil.copytree(pages_module.REPO_ROOT / "content" / "pages", root / "content" / "pages")
    (root / "content" / "pages" / "glossary.md").write_text("---\ntitle: Glossary\n---\nHi.\n")
    monkeypatch.setattr(pages_module, "REPO_ROOT", root)
    monkeypatch.setattr(site, "REPO_ROOT", root)
    lines = page_warnings(site_config(root))
    assert lines == [f"{root / 'content' / 'pages' / 'glossary.md'}: not rendered: sitegen's own "
                     "pages are those of sitegen/render/pages.py's PAGES (add it there to publish "
                     "it on every site; a project's own page goes in its own content/pages/)"]
    assert [stem for stem, _, _ in site_pages(site_config(root))] == [
        stem for stem, _, _ in pages_module.PAGES]
    # Another project, whose own folder has no pages, hears of it too: its site falls back to
    # sitegen's folder, which holds the page.
    assert page_warnings(site_config(tmp_path / "elsewhere")) == lines


def test_a_second_render_draws_nothing_and_writes_the_same_images(demo, tmp_path):
    """The render cache: rendering the demo store again draws no image (every poster, histogram
    and figure comes from the cache the first render filled) and writes the same bytes."""
    logs: list[str] = []
    again = tmp_path / "again"
    render_site(site_config(demo.root), demo.store, demo.catalog, again, log=logs.append)
    line = next(x for x in logs if "from the render cache" in x)
    assert line.split(" drawn")[0].endswith(", 0"), line
    images = sorted(p.relative_to(demo.site) for p in demo.site.rglob("*.png"))
    assert len(images) > 60
    for rel in images:
        assert (again / rel).read_bytes() == (demo.site / rel).read_bytes(), rel
    # The search index holds no build time: a second render writes it again to the byte.
    from sitegen.render.search import INDEX_FILE

    assert (again / INDEX_FILE).read_bytes() == (demo.site / INDEX_FILE).read_bytes()


def test_a_render_that_changes_nothing_leaves_the_site_as_it_was(tmp_path):
    """A second render of the same store and pages changes no file of the site (only the footer's
    build time would differ): the pages keep their bytes, times and footer, the stamp is renewed
    (so check, which compares the stamp with the store, passes), and an edit of a page does
    replace the site."""
    import os

    from sitegen.check import check
    from sitegen.render.stamp import STAMP_FILE

    store = make_study_store(tmp_path / "results", with_geometry=False)
    config = site_config(tmp_path)
    catalog = load_catalog(ROOT / "content" / "crops_study.csv")
    site = config.path("site")
    render_site(config, store, catalog, site)
    pages = sorted(site.rglob("*.html"))
    old = b"Built 2000-01-01 00:00 UTC"
    for page in pages:  # as if the first render had been long ago
        text, n = re.subn(rb"Built [0-9-]+ [0-9:]+ UTC(?= by sitegen )", old, page.read_bytes())
        assert n == 1 and text.count(b"Built ") == 1, page  # the footer, and only it, says when
        page.write_bytes(text)
        os.utime(page, ns=(1_000_000_000, 1_000_000_000))
    before = {p: p.read_bytes() for p in pages}
    stamp_before = (site / STAMP_FILE).stat().st_mtime_ns
    logs: list[str] = []
    render_site(config, store, catalog, site, log=logs.append)
    assert f"site: {site} unchanged (its pages keep the time of the build that made them)" in logs
    assert sorted(site.rglob("*.html")) == pages
    assert all(p.read_bytes() == before[p] and p.stat().st_mtime_ns == 1_000_000_000 for p in pages)
    assert (site / STAMP_FILE).stat().st_mtime_ns > stamp_before
    assert not [p for p in check(config) if p.startswith("site ")]
    # A page edited: the site is rendered anew, with this build's time in its footer.
    own = tmp_path / "content" / "pages"
    own.mkdir(parents=True)
    index = (ROOT / "content" / "pages" / "index.md").read_text(encoding="utf-8")
    (own / "index.md").write_text(index + "\nOne more sentence.\n", encoding="utf-8")
    render_site(config, store, catalog, site)
    assert old not in (site / "index.html").read_bytes()
    assert b"One more sentence." in (site / "index.html").read_bytes()


def test_an_unclosed_front_matter_is_an_error_not_an_empty_page(tmp_path):
    store = make_study_store(tmp_path / "results", with_geometry=False)
    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    page = pages / "methods.md"
    page.write_text("---\ntitle: X\n\n# Methods\n\nImportant text.\n", encoding="utf-8")
    from sitegen.errors import ConfigError

    with pytest.raises(ConfigError, match=rf"^{page}:1: front matter opened by '---' is never closed"):
        render_site(site_config(tmp_path), store, load_catalog(ROOT / "content" / "crops_study.csv"),
                    tmp_path / "site")


@pytest.mark.parametrize("mistake, message", [
    ("{{ nope_at_300 }}", "UndefinedError: 'nope_at_300' is undefined"),
    ("{% if %}", "TemplateSyntaxError: Expected an expression"),  # found while compiling
])
def test_a_page_mistake_after_display_equations_is_on_its_own_line(tmp_path, mistake, message):
    """Equations are swapped for placeholders before the page is rendered, which moves lines: a
    mistake below several displayed equations was reported some lines off. Here sitegen's own
    Methods page (several $$ blocks) with a mistake put on its line 300, one that shows when the
    page runs and one that shows when it is compiled."""
    store = make_study_store(tmp_path / "results", with_geometry=False)
    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    lines = (ROOT / "content" / "pages" / "methods.md").read_text(encoding="utf-8").split("\n")
    assert sum(line.count("$$") for line in lines[:299]) >= 6  # equations above the mistake
    lines.insert(299, mistake)
    page = pages / "methods.md"
    page.write_text("\n".join(lines), encoding="utf-8")
    from sitegen.errors import ConfigError

    with pytest.raises(ConfigError) as caught:
        render_site(site_config(tmp_path), store, load_catalog(ROOT / "content" / "crops_study.csv"),
                    tmp_path / "site")
    assert str(caught.value).startswith(f"{page}:300: {message}"), caught.value


@pytest.mark.parametrize("key", ["noise_flor", "params"])
def test_a_misspelt_measured_figure_is_an_error_where_the_store_has_figures(tmp_path, key):
    """A store with the method's figures and a page asking for one it lacks: a misspelt key,
    named with the page's line, not an 'n/a' in the text (a store without any figures keeps its
    n/a and the Methods page's note). The measurements' own record of their parameters
    ("params") is no figure a page may quote either."""
    store = make_study_store(tmp_path / "results", with_geometry=False)
    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    page = pages / "index.md"
    page.write_text(f"---\ntitle: Overview\n---\n{{{{ measured(\"{key}\", \"curvature\") }}}}\n",
                    encoding="utf-8")
    from sitegen.errors import ConfigError

    with pytest.raises(ConfigError, match=rf"^{page}:4: PageError: no measured figure '{key}'"):
        render_site(site_config(tmp_path), store, load_catalog(ROOT / "content" / "crops_study.csv"),
                    tmp_path / "site")


def test_a_table_shown_twice_on_a_page_gets_ids_of_its_own(tmp_path):
    """An author's page shows one table twice, and two selections that read alike once made an id
    ("Rapid HPF" and "Rapid-HPF"): every table keeps an id of its own (HTML requires it, and a
    link lands on the table it names), the first of each the plain one."""
    store = make_study_store(tmp_path / "results", with_geometry=False)
    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    (pages / "index.md").write_text(
        "---\ntitle: Overview\n---\n"
        '{{ results_table("overall") }}\n\n{{ results_table("overall") }}\n\n'
        '{{ results_table("overall") }}\n\n'
        '{{ results_table("overall", prep="Rapid HPF") }}\n\n'
        '{{ results_table("overall", prep="Rapid-HPF") }}\n', encoding="utf-8")
    render_site(site_config(tmp_path), store, load_catalog(ROOT / "content" / "crops_study.csv"),
                tmp_path / "site")
    tree = _parse(tmp_path / "site" / "index.html")
    ids = [el.get("id") for el in tree.iter() if isinstance(el.tag, str)
           and (el.get("id") or "").startswith("table-overall")]
    assert ids == ["table-overall", "table-overall-2", "table-overall-3",
                   "table-overall-Rapid-HPF", "table-overall-Rapid-HPF-2"], ids


def test_the_text_follows_settings_that_leave_the_studys_defaults(tmp_path):
    """A build whose suite trim and sigma_d differ, and whose flat cut is not the study's: Methods
    no longer says the suite's trim is the analysed cell's, and says the flat cut was changed from
    the default the study's table pins down."""
    from sitegen.config import parse_config

    store = make_study_store(tmp_path / "results", with_geometry=False)
    config = parse_config({"analysis": {"protrusion_sigma_nm": 80.0},
                           "suite": {"flat_curvature_per_nm": 0.003}}, root=tmp_path, where="(test)")
    render_site(config, store, load_catalog(ROOT / "content" / "crops_study.csv"), tmp_path / "site")
    methods = " ".join(_text(_parse(tmp_path / "site" / "methods.html")).split())
    assert ("60 nm from every crop face (the analysed cell's curvature channel is trimmed at "
            "σd = 80 nm: the two are set apart") in methods
    assert "as the analysed cell's curvature channel is trimmed" not in methods
    assert "hence the default, 0.002 /nm; this build sets 0.003 /nm instead." in methods
    # And at the defaults, the plain sentences.
    render_site(site_config(tmp_path), store, load_catalog(ROOT / "content" / "crops_study.csv"),
                tmp_path / "site-defaults")
    default = " ".join(_text(_parse(tmp_path / "site-defaults" / "methods.html")).split())
    assert "60 nm from every crop face, as the analysed cell's curvature channel is trimmed" in default
    assert "0.0020117 /nm, hence the default here." in default


def test_the_suites_floors_are_the_stores_measured_figures(tmp_path):
    """Methods quotes the suite's floors (a tilted flat membrane's roughness and flat share, a
    sinusoid's agreement with the Gaussian prediction, a ball's voxel-face area) from the store,
    rounded as their kinds say; a store that never measured them says less, not "n/a"."""
    from sitegen.render.format import fmt

    store = make_study_store(tmp_path / "results", with_geometry=False)
    figures = store.read_manifest()["store"]["measurements"]["figures"]
    render_site(site_config(tmp_path), store, load_catalog(ROOT / "content" / "crops_study.csv"),
                tmp_path / "site")
    methods = " ".join(_text(_parse(tmp_path / "site" / "methods.html")).split())
    for sentence in (
            f"a ball of radius 480 nm digitised at 8 nm reads "
            f"{fmt(figures['suite_sphere_area_factor'], 'ratio')} times its true area",
            f"a flat membrane tilted to the grid, at 8 nm, then reads at most "
            f"{fmt(figures['suite_tilted_roughness_max_nm'], 'length')} nm at any scale, and a "
            f"sinusoid of wavelength 480 nm reads the roughness that this attenuation predicts "
            f"to within {fmt(figures['suite_sinusoid_error_max'], 'percent')} % at every scale.",
            f"a flat membrane tilted to the grid, at 8 nm, reads only "
            f"{fmt(figures['suite_tilted_fraction_flat'], 'percent')} % flat."):
        assert sentence in methods
    unmeasured = make_study_store(tmp_path / "bare", with_geometry=False, with_measurements=False)
    render_site(site_config(tmp_path), unmeasured,
                load_catalog(ROOT / "content" / "crops_study.csv"), tmp_path / "site-bare")
    bare = " ".join(_text(_parse(tmp_path / "site-bare" / "methods.html")).split())
    assert "even a flat membrane tilted to the grid reads partly curved." in bare
    assert "over directions). For one membrane" in bare
    assert "against its whole neighbourhood). A cell" in bare
    assert "times its true area" not in bare and "at any scale" not in bare


def test_the_provenance_note_names_the_suites_floors_only_when_all_are_measured(tmp_path):
    """The study's provenance note says the suite's floors are sitegen's own measurements only
    where the store holds every one the page quotes; one missing (the flat share) drops the
    clause, and Methods then says what it can without an 'n/a %' share."""
    catalog = load_catalog(ROOT / "content" / "crops_study.csv")
    clause = "the floors of the wider suite's membrane measures"

    def note(store, name):
        render_site(site_config(tmp_path), store, catalog, tmp_path / name)
        page = _parse(tmp_path / name / "methods.html")
        el = [e for e in page.iter() if e.get("class") == "provenance"]
        return " ".join(_text(el[0]).split()), " ".join(_text(page).split())

    full = make_study_store(tmp_path / "full", with_geometry=False)
    text, _ = note(full, "site-full")
    assert clause in text
    one_short = make_study_store(tmp_path / "short", with_geometry=False)
    entry = one_short.read_manifest()["store"]["measurements"]
    entry["figures"].pop("suite_tilted_fraction_flat")
    one_short.update_manifest(key="measurements", entry=entry)
    text, methods = note(one_short, "site-short")
    assert clause not in text
    assert "even a flat membrane tilted to the grid reads partly curved." in methods
    assert "n/a % flat" not in methods
    none = make_study_store(tmp_path / "none", with_geometry=False)
    entry = none.read_manifest()["store"]["measurements"]
    entry["figures"] = {k: v for k, v in entry["figures"].items() if not k.startswith("suite_")}
    none.update_manifest(key="measurements", entry=entry)
    text, _ = note(none, "site-none")
    assert "the effective scale of the protrusion smoothing)" in text and clause not in text


@pytest.mark.parametrize("n,order,strong,few", [
    (3, "alike", False, True),       # rho = 1 by chance one time in six: says so
    (10, "alike", True, False),      # the smallest group that may conclude
    (12, "reversed", False, False),  # rho = -1: not the concordance the text explains
    (12, "shuffled", False, False),  # a weak rho: neither conclusion nor warning
])
def test_the_rank_correlation_sentence_concludes_only_where_the_crops_allow(tmp_path, n, order,
                                                                             strong, few):
    """Results gives Spearman's rho of the crops' median |d| and |H| and concludes that the two
    are one line of evidence only for a strong positive rho over at least CONCORDANCE_MIN_CROPS
    crops (10: |rho| >= 0.8 then happens by chance with probability 0.007); with fewer it says
    the correlation means little."""
    import pandas as pd
    from scipy.stats import spearmanr

    from sitegen.build import aggregate
    from sitegen.stats import CONCORDANCE_MIN_CROPS, CONCORDANCE_STRONG

    assert (CONCORDANCE_MIN_CROPS, CONCORDANCE_STRONG) == (10, 0.8)
    store = make_study_store(tmp_path / "results", with_tables=False, with_geometry=False)
    path = tmp_path / "results" / "membrane_topology_per_crop.csv"
    table = pd.read_csv(path).sort_values("abs_curvature_p50_nm-1").iloc[:: 55 // n][:n].copy()
    ranks = {"alike": np.arange(n), "reversed": np.arange(n)[::-1],
             "shuffled": np.array([3, 0, 7, 1, 9, 4, 11, 2, 5, 10, 6, 8])[:n]}[order]
    table["abs_deviation_p50_nm"] = 1.0 + ranks
    table.to_csv(path, index=False)
    aggregate(store)
    rho = spearmanr(table["abs_curvature_p50_nm-1"], table["abs_deviation_p50_nm"]).statistic
    render_site(site_config(tmp_path), store, load_catalog(ROOT / "content" / "crops_study.csv"),
                tmp_path / "site")
    text = " ".join(_text(_parse(tmp_path / "site" / "results.html")).split())
    assert (f"Across the {n} crops, Spearman's rank correlation of the median |d| with the median "
            f"|H| is rho = {fmt(rho, 'delta')}.") in text
    assert ("and here they do: they are one line of evidence, not two" in text) == strong
    assert ("with so few crops the correlation itself says little." in text) == few



def test_a_median_shown_in_two_tables_prints_alike(study):
    """The consilience table repeats medians that other tables of the same page show: Metric 5's
    from the suite's resolution-matched statistics (per region group), Metric 8's g from the
    region-matched table. Each is the same number there (checked here), so it must print the same
    (104.9 beside 105 once read as two results)."""
    from sitegen.render.format import kind_of

    cons = study.store.read_table("consilience")
    stats = study.store.read_table("suite_stats_matched")
    stats = stats[(stats["column"] == "percentiles_nm_p50") & (stats["group_type"] == "region_group")
                  & (stats["metric"] == "voronoi_gap")].set_index("group_value")
    matched = study.store.read_table("region_matched").set_index(["region_group", "prep"])
    checked = 0
    for row in cons.itertuples(index=False):
        for prep, side in (("Chemical", "chem"), ("Rapid HPF", "hpf")):
            m5, m8 = getattr(row, f"m5_{side}_nm"), getattr(row, f"m8_{side}_nm")
            # (The suite's statistics skip a group too small for them: nothing to repeat there.)
            if np.isfinite(m5) and row.region_group in stats.index:
                other = stats.loc[row.region_group, f"{side}_median"]
                assert m5 == pytest.approx(other, rel=1e-12)
                assert fmt(m5, kind_of(f"m5_{side}_nm")) == fmt(other, kind_of(f"{side}_median"))
                checked += 1
            if np.isfinite(m8):
                other = matched.loc[(row.region_group, prep), "gap_p50_nm_median"]
                assert m8 == pytest.approx(other, rel=1e-12)
                assert fmt(m8, kind_of(f"m8_{side}_nm")) == fmt(other, kind_of("gap_p50_nm_median"))
                checked += 1
    assert checked >= len(cons)


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_methods_say_whose_suite_densities_and_cell_fractions_these_are(kind, tmp_path_factory):
    """The study's imported suite rows divide their extrema by the whole ECS-facing membrane and
    count every non-ECS voxel as cell (ECS + cell = 1 in its table); sitegen's own rows do
    neither. Methods says which this build holds, read off the store's rows."""
    import pandas as pd

    built = built_site(kind, tmp_path_factory)
    topology = pd.read_csv(built.store.root / "suite" / "native_topology.csv")
    own = "extrema_area_um2" in topology.columns and topology["extrema_area_um2"].notna().all()
    assert own == (kind == "demo")
    if not own:   # the study's densities are counts over the whole membrane, exactly
        ratio = (topology["protrusion_count"] / topology["protrusion_density_per_um2"]
                 / (topology["total_ecs_surface_nm2"] / 1e6))
        assert np.allclose(ratio.dropna(), 1.0)
    text = " ".join(_text(_parse(built.site / "methods.html")).split())
    imported_densities = "The densities of this build are the study's own"
    own_densities = "here the count and the area come from the same region"
    assert (own_densities in text) == own and (imported_densities in text) == (not own)
    assert ("counts every voxel that is not ECS as cell" in text) == (not own)


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_no_page_shows_markdown_that_did_not_render(kind, tmp_path_factory):
    """A template tag that swallows a line break (Jinja's trim_blocks after an {% endif %}) joins
    a list item to the line before it, and its '- **Name**' then shows as typed; no page's text
    may hold Markdown's bold or list markers."""
    built = built_site(kind, tmp_path_factory)
    for page in _pages(built.site):
        text = _text(_parse(page))
        assert "**" not in text, page.name
        joined = re.search(r".{0,60}[.;:)]- [A-Z*].{0,40}", text, re.S)
        assert joined is None, (page.name, joined and joined.group(0))


# --- accessibility of tables, boxes and cards ---------------------------------------------------

@pytest.mark.parametrize("kind", ["demo", "study"])
def test_results_rows_are_named_by_row_headers_and_a_merged_label(kind, tmp_path_factory):
    """Each results row's key cells are row headers (a screen reader announces them with every
    cell), and a table keyed by several columns also carries the merged label a narrow screen
    keeps in view: the key cells' texts joined by ' · ', in a header of its own. Every
    scrolling box is a named region reachable by keyboard, and so is each table."""
    built = built_site(kind, tmp_path_factory)
    results = _parse(built.site / "results.html")
    merged_tables = 0
    for table in (t for t in results.iter("table") if "results" in (t.get("class") or "")):
        name = table.get("data-store-table")
        box = next(d for d in results.iter("div") if table in list(d))
        assert box.get("role") == "region" and box.get("tabindex") == "0", name
        assert box.get("aria-labelledby") or box.get("aria-label"), name
        assert table.get("aria-labelledby") or table.get("aria-label"), name
        for labelled in (box, table):
            if labelled.get("aria-labelledby"):
                target = [e for e in results.iter() if e.get("id") == labelled.get("aria-labelledby")]
                assert len(target) == 1 and _text(target[0]).strip(), name
        header = [th for th in table.find("thead").iter("th")]
        keys = [th for th in header if "key" in (th.get("class") or "").split()]
        columns = [th for th in header if "row-label" not in (th.get("class") or "")]
        frame = built.store.read_per_crop() if name == "per_crop" else built.store.read_table(name)
        frame_columns = list(frame.columns)
        n_keys = len(keys)
        assert n_keys >= 1, name
        for tr in table.find("tbody").iter("tr"):
            cells = [c for c in tr if c.tag in ("th", "td")]
            if len(cells) == 1 and "empty" in (cells[0].get("class") or ""):
                continue
            labels = [c for c in cells if "row-label" in (c.get("class") or "")]
            key_cells = [c for c in cells if "key" in (c.get("class") or "").split()]
            # A key cell with no text (a crop in no region group) is a plain cell: a header
            # must name something (axe's empty-table-header).
            assert len(key_cells) == n_keys and all(
                (c.tag == "th" and c.get("scope") == "row") if _text(c) else c.tag == "td"
                for c in key_cells), name
            assert all(c.tag == "td" for c in cells if c not in labels and c not in key_cells)
            if n_keys > 1:
                # The label joins the key cells' texts; a badge (an outlier candidate's) follows
                # the label as it follows the crop's name, so it is left out of both sides.
                assert len(labels) == 1 and labels[0].get("scope") == "row"
                assert _unbadged(labels[0]) == " · ".join(
                    t for t in (_unbadged(c) for c in key_cells) if t), name
                assert _badges(labels[0]) == _badges(key_cells[0]), name
            else:
                assert labels == []
        merged_tables += n_keys > 1
        assert len(columns) == len(header) - (1 if n_keys > 1 else 0)
        assert frame_columns  # the table is in the store
    assert merged_tables > 0
    # A table whose own key is one crop's name is named by it alone: the outliers' tissue,
    # region, preparation and channel scroll like any column, and no merged label piles them
    # into the one column a phone keeps in view.
    for name in ("outliers", "per_crop"):
        table = next(t for t in results.iter("table") if t.get("data-store-table") == name)
        header = list(table.find("thead").iter("th"))
        assert [_text(th) for th in header if "key" in (th.get("class") or "").split()] == ["crop"]
        assert not [th for th in header if "row-label" in (th.get("class") or "")], name
    # A page's own Markdown table (the index's) scrolls in a named region too.
    index = _parse(built.site / "index.html")
    assert len(list(index.iter("table"))) >= 1
    for table in index.iter("table"):
        box = next(d for d in index.iter("div") if table in list(d))
        assert box.get("role") == "region" and box.get("tabindex") == "0"
    methods = _parse(built.site / "methods.html")
    equations = [d for d in methods.iter("div") if d.get("class") == "equation"]
    assert equations and all(d.get("role") == "region" and d.get("tabindex") == "0"
                             and d.get("aria-label") for d in equations)
    # Each its own name (regions of one name are landmarks no one can tell apart: axe's
    # landmark-unique), numbered in the page's order.
    assert [d.get("aria-label") for d in equations] == [
        f"Equation {i}" for i in range(1, len(equations) + 1)]


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_cards_name_their_channel_group_and_crop_pages_do_not_link_to_themselves(
        kind, tmp_path_factory):
    """Each card's channel buttons are a group named after its crop; a card without a mesh has
    no buttons and no colour bars (there is nothing to recolour, nor a view to read a bar
    against: its medians are in its statistics line); on a crop's
    own page the card links neither its title nor a 'crop page' to the page itself."""
    built = built_site(kind, tmp_path_factory)
    gallery = _parse(built.site / "gallery.html")
    cards = [a for a in gallery.iter("article") if "card" in (a.get("class") or "")]
    assert cards
    for card in cards:
        crop = card.get("data-crop")
        groups = [d for d in card.iter("div") if d.get("role") == "group"]
        bars = [d for d in card.iter("div") if d.get("class") == "colorbar"]
        has_mesh = any(el.tag == "model-viewer" for el in card.iter())
        if has_mesh:
            assert len(groups) == 1 and groups[0].get("aria-label") == f"Colour channel of {crop}"
            assert sum(b.get("hidden") is None for b in bars) == 1
        else:
            assert groups == [] and not [b for b in card.iter("button")]
            assert bars == []
    assert any(any(el.tag == "model-viewer" for el in c.iter()) for c in cards) == (kind == "demo")
    for entry in built.catalog.entries:
        page = _parse(built.site / "crops" / f"{entry.crop}.html")
        boxes = [d for d in page.iter("div") if "table-scroll" in (d.get("class") or "")]
        assert boxes and all(d.get("role") == "region" and d.get("tabindex") == "0"
                             and d.get("aria-label") for d in boxes), entry.crop
        hrefs = [a.get("href") for a in page.iter("a")]
        assert f"{entry.crop}.html" not in hrefs and not any(
            (h or "").startswith(f"{entry.crop}.html#") for h in hrefs)


def test_neuroglancer_links_hold_no_raw_hash_in_their_fragment(demo):
    """HTML allows no '#' inside a URL's fragment; the package leaves the one of a segment
    colour raw. The links escape it, and read back to the same colours."""
    gallery = _parse(demo.site / "gallery.html")
    links = [a.get("href") for a in gallery.iter("a") if "ng-link" in (a.get("class") or "")]
    assert links
    coloured = 0
    for href in links:
        prefix, fragment = href.split("#!", 1)
        assert "#" not in fragment
        state = neuroglancer.parse_url(href)
        for layer in state.layers:
            colours = getattr(layer.layer, "segment_colors", None) or {}
            coloured += len(colours)
            assert all(re.fullmatch(r"#[0-9a-f]{6}", str(c)) for c in colours.values())
    assert coloured > 0


def test_the_reading_guides_caveat_quotes_the_formatter(demo):
    """The whole-cell caveat of the reading guide prints the radius and |H| as the paper's
    \\GuideWholeCell... macros do (fmt of the same constants)."""
    from sitegen.render.references import WHOLE_CELL_RADIUS_NM

    text = " ".join(_text(_parse(demo.site / "methods.html")).split())
    radius = fmt(WHOLE_CELL_RADIUS_NM / 1000, "count")
    h = fmt(1 / WHOLE_CELL_RADIUS_NM, "parameter")
    assert f"a {radius} µm radius gives {h} per nm" in text


def test_heading_ids_are_css_selectable(demo):
    """A numbered heading's id starts with sec-, not a digit, so that #id is a CSS selector
    (document.querySelector('#2-a-common-working-grid') throws); ids given in the page stay."""
    methods = _parse(demo.site / "methods.html")
    ids = [h.get("id") for h in methods.iter() if h.tag in ("h2", "h3") and h.get("id")]
    assert "sec-2-a-common-working-grid" in ids and "suite" in ids
    assert all(re.fullmatch(r"[A-Za-z][\w-]*", i) for i in ids), ids


def test_each_section_heading_links_to_itself(demo):
    """Every h2 and h3 with an id on a Markdown page is a link to its own address, with the
    heading's text as the link's, so a reader can copy a section's address; the page's list of
    sections still reads the headings' words (checked on Methods, whose every section heading
    has an id)."""
    checked = 0
    for name in ("index.html", "methods.html", "results.html", "suite.html"):
        tree = _parse(demo.site / name)
        toc = {a.get("href"): _text(a) for nav in tree.iter("nav") if nav.get("class") == "toc"
               for a in nav.iter("a")}
        for h in tree.iter():
            if h.tag not in ("h2", "h3") or not h.get("id"):
                continue
            links = list(h.iter("a"))
            assert [(a.get("class"), a.get("href")) for a in links] == [
                ("heading-link", f"#{h.get('id')}")], (name, h.get("id"))
            assert _text(links[0]) == _text(h)
            if toc:
                assert toc[f"#{h.get('id')}"] == _text(h), (name, h.get("id"))
            checked += 1
    assert checked >= 20
    methods = _parse(demo.site / "methods.html")
    assert all(h.get("id") for h in methods.iter() if h.tag in ("h2", "h3"))


def test_a_heading_holding_a_link_is_not_made_one():
    from sitegen.render.site import _link_headings

    html = ('<h2 id="a">Plain <em>words</em></h2><h3 class="x" id="b">With <a href="y.html">a '
            'link</a></h3><h2>No id</h2><h4 id="c">Deeper</h4>')
    assert _link_headings(html) == (
        '<h2 id="a"><a class="heading-link" href="#a">Plain <em>words</em></a></h2>'
        '<h3 class="x" id="b">With <a href="y.html">a link</a></h3><h2>No id</h2>'
        '<h4 id="c">Deeper</h4>')


def test_an_empty_results_table_spans_its_message_over_every_column(demo):
    """A table with no rows says so in one cell across all its columns, the merged label's
    header included (the demo's outlier table has no group large enough to screen)."""
    results = _parse(demo.site / "results.html")
    empties = 0
    for table in results.iter("table"):
        width = len(list(table.find("thead").iter("th"))) if table.find("thead") is not None else 0
        for cell in table.iter("td"):
            if "empty" in (cell.get("class") or ""):
                empties += 1
                assert int(cell.get("colspan")) == width, table.get("data-store-table")
    assert empties >= 1


def test_crop_pages_walk_the_crops_in_the_gallerys_order(study):
    """Each crop page links to the crop before and after it in the gallery's order (the
    catalog's): following "next" from the first page visits every crop once, "previous" leads
    back, the first has no previous and the last no next, and each link names its crop."""
    gallery = _parse(study.site / "gallery.html")
    order = [el.get("id")[len("card-"):] for el in gallery.iter()
             if (el.get("id") or "").startswith("card-")]
    assert order == [e.crop for e in study.catalog.entries] and len(order) > 2

    def walk(crop):
        crumbs = next(p for p in _parse(study.site / "crops" / f"{crop}.html").iter("p")
                      if p.get("class") == "crumbs")
        links = {a.get("rel"): a for a in crumbs.iter("a") if a.get("rel")}
        for rel, a in links.items():
            target = a.get("href")[:-len(".html")]
            word = "Previous" if rel == "prev" else "Next"
            assert _text(a) == f"{word} crop: {target}", crop
        return {rel: a.get("href")[:-len(".html")] for rel, a in links.items()}

    seen = []
    crop = order[0]
    while crop is not None:
        seen.append(crop)
        step = walk(crop)
        if len(seen) > 1:
            assert step["prev"] == seen[-2]
        else:
            assert "prev" not in step
        crop = step.get("next")
    assert seen == order


def test_crop_pages_name_their_rows_in_words(study):
    """A crop page's statistics are labelled as a reader reads them ('|H| median (1/nm)'), with
    the column's name kept in its tooltip and its definition, never as the bare column name."""
    from sitegen.render.views import CROP_STAT_COLUMNS

    page = _parse(study.site / "crops" / "crop1044.html")
    (table,) = [t for t in page.iter("table") if t.get("data-store-table") == "per_crop"]
    rows = {}
    for th in table.iter("th"):
        (cell,) = [td for td in table.iter("td") if td in list(_parent_row(table, th))]
        rows[cell.get("data-column") or _text(th)] = (_text(th), th.get("title") or "")
    shown = [c for c in CROP_STAT_COLUMNS if c in rows]
    assert len(shown) >= 20
    for column in shown:
        label, tip = rows[column]
        assert label != column and column not in label, (column, label)
        assert tip.startswith(f"{column}: "), (column, tip)
    assert rows["abs_curvature_p50_nm-1"][0] == "|H| median (1/nm)"
    assert rows["gap_p50_nm"][0] == "g median (nm)"
    assert rows["gap_bounded_frac"][0] == "bd-clip"


def test_a_crop_without_a_kept_gap_says_its_colour_scale_is_unused(demo):
    """A crop whose gap channel kept no vertex (the demo's lone cells) is stored with a default
    colour range that draws nothing, as its card says (n/a); its page's two rows of that range
    say so. A crop with a gap shows them plainly."""
    per_crop = demo.store.read_per_crop().set_index("crop")
    lone = set(per_crop.index[per_crop["n_gap_kept"] == 0])
    assert lone, "the demo should hold a crop without a gap"
    for crop in per_crop.index:
        labels = [_text(th) for th in _parse(demo.site / "crops" / f"{crop}.html").iter("th")
                  if _text(th).startswith("g colour scale")]
        suffix = " (unused: no vertex kept for g)" if crop in lone else ""
        assert labels == [f"g colour scale, low end (nm){suffix}",
                          f"g colour scale, high end (nm){suffix}"], crop


def test_a_crop_page_without_a_mesh_says_whose_colour_scale_its_row_keeps(study):
    """The study's crops have no mesh in the store, so their pages draw no colour scale; the
    two rows of the range their row keeps say that it is the 3D view's."""
    per_crop = study.store.read_per_crop()
    assert "gap_clim_hi_nm" in per_crop.columns
    for crop in list(per_crop["crop"])[:5]:
        labels = [_text(th) for th in _parse(study.site / "crops" / f"{crop}.html").iter("th")
                  if _text(th).startswith("g colour scale")]
        suffix = " (of the 3D view; no mesh of this crop here)"
        assert labels == [f"g colour scale, low end (nm){suffix}",
                          f"g colour scale, high end (nm){suffix}"], crop


@pytest.mark.parametrize("which", ["study", "demo"])
def test_a_crop_page_shows_the_ecs_volume_fraction_once_or_says_which_is_which(which, request):
    """The per-crop table's ECS volume fraction and the wider suite's native one are the same
    count where sitegen made both (the demo: every crop, fractions below 0.1 too), and are then
    shown once (in the suite's table), each to three significant digits; an
    imported row (the study counted on its 16 nm grid) can differ, and is then labelled as the
    per-crop table's, so that a page never shows two different numbers under one name."""
    from sitegen.render.format import fmt

    built = request.getfixturevalue(which)
    per_crop = built.store.read_per_crop().set_index("crop")
    native = built.store.read_suite("native_volume_fraction").set_index("crop")
    seen = {"same": 0, "differ": 0}
    for crop in per_crop.index:
        ours = fmt(per_crop.loc[crop, "ecs_frac"], "value")      # as the suite prints its own
        theirs = fmt(native.loc[crop, "ecs_fraction"], "value")
        doc = _parse(built.site / "crops" / f"{crop}.html")
        labels = [_text(th) for th in doc.iter("th")
                  if _text(th).startswith("ECS volume fraction")]
        # Each number as the suite prints its own: 0.0477 beside 0.0479, not 0.048.
        shown = {_text(tr.find("th")): _text(tr.find("td")) for tr in doc.iter("tr")
                 if tr.find("th") is not None and tr.find("td") is not None}
        if len(labels) == 2:
            assert shown[labels[0]] == ours, (crop, shown[labels[0]])
        if ours == theirs:
            seen["same"] += 1
            assert labels == ["ECS volume fraction"], (crop, labels)
        else:
            seen["differ"] += 1
            assert labels == ["ECS volume fraction (per-crop table; the wider suite's native "
                              "count is below)", "ECS volume fraction"], (crop, labels)
    if which == "study":   # the study has both kinds of crop
        assert seen["same"] > 0 and seen["differ"] > 0, seen
    else:                  # sitegen counts both on the native voxels: always the same
        assert seen["differ"] == 0, seen


@pytest.mark.parametrize("ours, theirs, shown", [
    (0.0479, 0.0479, False),   # the same count below 0.1
    (0.778809, 0.778809, False),
    (0.646, 0.648, True),      # an imported row, counted on the study's working grid
    (0.0312, 0.0331, True),
])
def test_the_per_crop_ecs_fraction_is_shown_only_where_it_differs_from_the_suites(
        ours, theirs, shown):
    from sitegen.render.site import ecs_fraction_label

    label = ecs_fraction_label("ECS volume fraction", ours, theirs)
    assert (label is not None) == shown
    if shown:
        assert label == ("ECS volume fraction (per-crop table; the wider suite's native count "
                         "is below)")


def _parent_row(table, cell):
    return next(tr for tr in table.iter("tr") if cell in list(tr))


def test_the_outlier_table_shows_each_crops_value_before_its_ratio_and_not_the_sentence(study):
    """The outlier table shows the crop's own |H| and |d| before their ratios and group
    medians, as the paper's table does; the study's sentence is in the CSV only."""
    page = _parse(study.site / "results.html")
    rows = {}
    for td in page.iter("td"):
        if td.get("data-table") == "outliers":
            rows.setdefault(td.get("data-key"), []).append(td.get("data-column"))
    assert rows, "the study flags outlier candidates"
    for key, columns in rows.items():
        numeric = [c for c in columns if c in (
            "abs_curvature_p50_nm-1", "H_ratio", "group_median_H", "abs_deviation_p50_nm",
            "d_ratio", "group_median_d", "group_n", "reason")]
        assert numeric == ["abs_curvature_p50_nm-1", "H_ratio", "group_median_H",
                           "abs_deviation_p50_nm", "d_ratio", "group_median_d", "group_n"], key
    headers = [_text(th) for th in page.iter("th")]
    assert "reason" not in headers


def test_REV_the_pct_dct_gloss_appears_with_the_kidney_groups(study):
    text = " ".join(_text(_parse(study.site / "results.html")).split())
    assert ("In the kidney's group names, PCT and DCT are the proximal and the distal convoluted "
            "tubule.") in text


@pytest.mark.parametrize("voxel, anisotropic", [
    ("16,16,24", True), ("16,16,16", False), ("16", False), ("nan,nan,nan", False),
    ("16,nan,16", False), ("", False), ("a,b,c", False), (None, False)])
def test_a_working_voxel_is_anisotropic_only_with_finite_edges_that_differ(voxel, anisotropic):
    from sitegen.render.site import _anisotropic

    assert _anisotropic(voxel) is anisotropic


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_every_column_of_a_tables_download_is_defined_beside_it(kind, tmp_path_factory):
    """The line under a table says each column of its CSV download is defined above it: the
    shown ones in their definitions, and the file's others (the per-tissue tables' convex and
    protrusion shares, the bootstrap's method of the suite's statistics) by their names in the
    file, with the schema's meaning. It once defined the shown columns alone."""
    from sitegen.schema import TABLE_COLUMNS

    built = built_site(kind, tmp_path_factory)
    checked, tables = 0, set()
    for page in _pages(built.site):
        for block in _parse(page).iter("div"):
            if "table-block" not in (block.get("class") or "").split():
                continue
            link = next(a for a in block.iter("a") if a.get("download") is not None)
            name = Path(link.get("href")).stem
            assert "each of its columns is defined above" in _text(block)
            columns = pd.read_csv(built.site / "tables" / f"{name}.csv", nrows=0).columns
            definitions = next(d for d in block.iter("details")
                               if "definitions" in (d.get("class") or ""))
            named = _text(definitions)
            for column in columns:
                assert f"{column}:" in named or f"{column}\n" in named or \
                    any(_text(c) == column for c in definitions.iter("code")), (page.name, name, column)
                doc = TABLE_COLUMNS.get(name, {}).get(column)
                if doc is not None:
                    assert doc.meaning.split(" (")[0][:40] in named.replace("µm²", "um^2")\
                        .replace("µm³", "um^3").replace("nm²", "nm^2").replace("nm³", "nm^3"), \
                        (name, column)
                checked += 1
            tables.add(name)
    assert checked and {"overall", "region_matched", "effect_sizes", "outliers"} <= tables
    if kind == "study":
        assert {"suite_stats_native", "suite_stats_matched", "consilience"} <= tables


def test_the_results_page_states_the_rounding_rule_as_the_formatter_applies_it(study):
    """Results says how a half is rounded (by the side of it the stored binary value lies on),
    with two medians of three-decimal values; the formatter rounds them as the page says."""
    from sitegen.render.format import fmt

    text = " ".join(_text(_parse(study.site / "results.html").find(".//main")).split())
    from decimal import Decimal

    assert ("the median of 0.184 and 0.185 is held just below 0.1845 and shows 0.184, that of "
            "0.190 and 0.191 just above 0.1905 and shows 0.191.") in text
    low, high = float(np.median([0.184, 0.185])), float(np.median([0.190, 0.191]))
    assert Decimal(low) < Decimal("0.1845") and Decimal(high) > Decimal("0.1905")
    assert fmt(low, "fraction") == "0.184" and fmt(high, "fraction") == "0.191"


def test_the_outlier_table_is_followed_by_its_rule(study):
    """The rule a candidate meets stands under its table (a reader found it in Methods alone),
    with the statistics' own thresholds."""
    from sitegen import stats
    from sitegen.render.format import fmt

    text = " ".join(_text(_parse(study.site / "results.html").find(".//main")).split())
    assert (f"A crop is a candidate when its median |H| or |d| is more than "
            f"{fmt(stats.OUTLIER_HIGH, 'ratio')} times, or less than {fmt(stats.OUTLIER_LOW, 'ratio')} "
            "times, the median of its (tissue, region group, preparation) group of at least "
            f"{stats.OUTLIER_MIN_N} crops, the crop itself counted in that median") in text


def test_a_card_names_the_anatomy_only_where_it_says_more_than_the_region_group(study):
    """In 30 of the study's 55 crops the anatomy is the region group's own words ("Hepatocyte
    lateral"), which each such card printed twice. Where the store holds no mesh at all, the
    gallery's cards have no viewer box (its introduction says why, once: the same line on all 55
    cards was 5000 px of a phone's page), and a crop's own page says so in one short line."""
    catalog = pd.read_csv(STUDY_CATALOG, keep_default_na=False)
    same = catalog[catalog["anatomy"] == catalog["region_group"]]
    other = catalog[(catalog["anatomy"] != catalog["region_group"]) & (catalog["anatomy"] != "")]
    assert len(same) and len(other)
    tree = _parse(study.site / "gallery.html")
    cards = {a.get("data-crop"): a for a in tree.iter("article")}
    assert set(cards) == set(catalog["crop"])

    def anatomy(crop):
        return [_text(p) for p in cards[crop].iter("p") if "card-anatomy" in (p.get("class") or "")]

    for row in same.itertuples():
        assert anatomy(row.crop) == [] and row.region_group in _text(cards[row.crop])
    for row in other.itertuples():
        assert anatomy(row.crop) == [row.anatomy]
    def boxes(card):
        return [d for d in card.iter("div") if "viewer-box" in (d.get("class") or "")]

    assert not any(boxes(card) for card in cards.values())
    assert "holds no meshes" in _text(next(tree.iter("main")))
    for crop in list(cards)[:3]:
        page = next(a for a in _parse(study.site / "crops" / f"{crop}.html").iter("article"))
        notes = [" ".join(_text(p).split()) for box in boxes(page) for p in box.iter("p")]
        assert notes == ["No mesh in the results store for this crop; its statistics and its "
                         "Neuroglancer link are below."]


def test_the_overview_says_what_the_configuration_notes_of_the_crops(study, demo):
    """[site] crops_note is a paragraph of its own after the crop count on the Overview, its
    markdown rendered; without one (the demo) the Overview goes on to the provenance note."""
    from sitegen.config import load_config

    note = " ".join(load_config(ROOT / "content" / "study.toml").site.crops_note.split())
    assert note.startswith("These are the crops of the study's published per-crop results.")
    paragraphs = [" ".join(_text(p).split()) for p in _parse(study.site / "index.html").iter("p")]
    at = next(i for i, p in enumerate(paragraphs) if "This build's results store holds 55" in p)
    assert paragraphs[at + 1] == note
    assert paragraphs[at + 2].startswith("The per-crop values of all 55 crops are imported")
    demo_paragraphs = [" ".join(_text(p).split())
                       for p in _parse(demo.site / "index.html").iter("p")]
    at = next(i for i, p in enumerate(demo_paragraphs) if "This build's results store holds" in p)
    assert "are synthetic phantoms" in demo_paragraphs[at + 1]
    assert not any("crop manifest" in p for p in demo_paragraphs)


def test_results_show_the_convex_and_protrusion_shares_per_tissue(study):
    """The per-tissue shares of convex (H > 0) and protruding (d > 0) vertices were in
    overall.csv and the paper's macros only: Results shows them per (tissue, prep), every row of
    the store's table once, beside the flat membrane's shares that read as "no lean"."""
    results = _parse(study.site / "results.html")
    block = next(d for d in results.iter("div") if d.get("id") == "table-overall-shares")
    (table,) = list(block.iter("table"))
    assert table.get("data-store-table") == "overall"
    columns = {el.get("data-column") for el in table.iter("td") if el.get("data-column")}
    assert columns == {"n_crops"} | {f"{c}_{s}" for c in ("frac_convex", "frac_protrusion")
                                     for s in ("median", "iqr_lo", "iqr_hi")}
    keys = [tr.get("data-key") for tr in table.iter("tr") if tr.get("data-key") is not None]
    overall = study.store.read_table("overall")
    assert sorted(keys) == sorted(f"{t}|{p}" for t, p in zip(overall["tissue"], overall["prep"]))
    figures = study.store.read_manifest()["store"]["measurements"]["figures"]
    text = " ".join(_text(results.find(".//main")).split())
    assert ("(the flat membrane tilted to the grid of the Methods reads "
            f"{fmt(figures['flat_tilted_frac_convex'], 'fraction')} convex and "
            f"{fmt(figures['flat_tilted_frac_protrusion'], 'fraction')} protruding)") in text



def test_methods_say_which_contact_share_the_voronoi_floor_empties(study):
    """A Voronoi gap reads at least three voxels, so the share of faces below 20 nm counts no
    face at the matched 8 nm voxel: Methods says so, and the study's own rows bear it out (every
    matched crop, and every crop at a native voxel of 8 nm, reads 0), where at 2 and 4 nm they
    do not."""
    text = " ".join(_text(_parse(study.site / "methods.html").find(".//main")).split())
    assert ("A share under a threshold at or below the floor counts no face, by construction: at "
            "the matched voxel of 8 nm the floor is 24 nm, so the share below 20 nm is zero in "
            "every crop there, and in every crop whose native voxel is as coarse.") in text
    matched = study.store.read_suite("matched_voronoi_gap")
    native = study.store.read_suite("native_voronoi_gap")
    assert len(matched) == 55 and (matched["contact_fractions_p20"] == 0).all()
    coarse = native[native["voxel_nm"] >= 8]
    fine = native[native["voxel_nm"] < 8]
    assert len(coarse) and (coarse["contact_fractions_p20"] == 0).all()
    assert len(fine) and (fine["contact_fractions_p20"] > 0).all()
    assert (matched["gap_min_nm"] >= 24 - 1e-9).all()


def test_the_consilience_definitions_name_the_matched_voronoi_gap_they_read(study):
    """Consilience reads Metric 5 resolution-matched, and its column definition says so (it said
    "native" after the table had moved to the matched rows). Each m5 median is recomputed here
    from the matched per-crop rows of the group's crops, and differs from the native one."""
    consilience = study.store.read_table("consilience")
    matched = study.store.read_suite("matched_voronoi_gap")
    native = study.store.read_suite("native_voronoi_gap")
    differs = 0
    for row in consilience.itertuples():
        for prep, column in (("Chemical", "m5_chem_nm"), ("Rapid HPF", "m5_hpf_nm")):
            def median(frame):
                sub = frame[(frame["tissue"] == row.tissue) & (frame["region_group"] == row.region_group)
                            & (frame["prep"] == prep)]
                return float(np.median(sub["percentiles_nm_p50"].dropna()))
            assert getattr(row, column) == pytest.approx(median(matched), rel=1e-12)
            differs += median(native) != pytest.approx(median(matched), rel=1e-6)
    assert differs > 0
    suite = _parse(study.site / "suite.html")
    block = next(d for d in suite.iter("div") if d.get("id") == "table-consilience")
    definitions = " ".join(_text(next(block.iter("details"))).split())
    assert ("m5_chem_nm: Median over the Chemical crops of the per-crop median Voronoi gap "
            "(Metric 5, percentiles_nm_p50 of matched_voronoi_gap") in definitions
    assert "native" not in definitions


def test_results_count_the_effect_sizes_p_and_q_below_five_percent(study):
    """Metric 8's effect-size table gives each p its Benjamini-Hochberg q over the table, as the
    suite's statistics do, and Results counts both, and the rows that could reach p < 0.05 at all
    (the smallest exact p of the group's sizes), from the table itself."""
    from sitegen.stats import smallest_mann_whitney_p

    table = pd.read_csv(study.site / "tables" / "effect_sizes.csv")
    assert "mann_whitney_q" in table.columns
    p05 = int((table["mann_whitney_p"] < 0.05).sum())
    q05 = int((table["mann_whitney_q"] < 0.05).sum())
    reachable = sum(smallest_mann_whitney_p(int(a), int(b)) < 0.05
                    for a, b in zip(table["n_chem"], table["n_hpf"]))
    assert 0 < reachable < len(table)
    text = " ".join(_text(_parse(study.site / "results.html").find(".//main")).split())
    assert (f"Of these {len(table)} rows (region groups times |H|, |d| and g), {p05} have "
            f"p < 0.05 and {q05} keep q < 0.05, the Benjamini-Hochberg q-value over the whole "
            f"table (column \"q (BH)\"); {reachable} of them have groups large enough") in text


def test_a_region_group_of_one_crop_is_said_to_show_no_spread(study):
    """Q1 = Q3 = the median in a group of one crop: Results names those groups, from the table,
    so that a zero-width quartile range is not read as crops that agree."""
    table = study.store.read_table("region_matched")
    singles = [f"{r.tissue} {r.region_group} {r.prep}" for r in table.itertuples() if r.n_crops == 1]
    assert singles == ["Kidney DCT base Chemical", "Kidney PCT lateral Chemical",
                       "Kidney PCT lateral Rapid HPF"]
    one = table[table["n_crops"] == 1]
    assert (one["abs_curvature_p50_nm-1_iqr_lo"] == one["abs_curvature_p50_nm-1_iqr_hi"]).all()
    text = " ".join(_text(_parse(study.site / "results.html").find(".//main")).split())
    assert (f"Where a group holds one crop ({', '.join(singles)}), its median, Q1 and Q3 are that "
            "crop's value: they show no spread because there is none to measure") in text


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_results_list_every_crop_each_linking_to_its_page(kind, tmp_path_factory):
    """Results' per-crop table has one row per crop of the store, in the store's order, each
    crop's name a link to its own page (a file the build wrote; the name is the row's one key,
    which a narrow screen keeps in view, so there is no merged label to link as well), and the
    headline medians, bd-clip and shares as fmt of the store's cells."""
    built = built_site(kind, tmp_path_factory)
    per_crop = built.store.read_per_crop()
    tree = _parse(built.site / "results.html")
    (table,) = [t for t in tree.iter("table") if t.get("data-store-table") == "per_crop"]
    rows = list(table.find("tbody").iter("tr"))
    assert [r.get("data-key") for r in rows] == list(per_crop["crop"].astype(str))
    shown = ("abs_curvature_p50_nm-1", "abs_deviation_p50_nm", "gap_p50_nm", "gap_bounded_frac",
             "frac_convex", "frac_protrusion")
    by_crop = per_crop.set_index("crop")
    candidates = set(built.store.read_table("outliers")["crop"].astype(str))
    # The study's screen flags crops (4 of them); the check below would hold vacuously otherwise.
    assert kind == "demo" or len(candidates) == 4
    for row in rows:
        crop = row.get("data-key")
        links = [a.get("href") for a in row.iter("a")]
        # An outlier candidate's name is followed, in both cells, by the cards' badge, a link to
        # the candidates' table on this page; no other crop has one.
        page = [f"crops/{crop}.html"]
        badge = ["results.html#outlier-candidates"] if crop in candidates else []
        assert links == page + badge, crop
        for a in row.iter("a"):
            if "badge" in a.get("class", "").split():
                assert _text(a) == "outlier candidate" and "outlier" in a.get("class").split()
        assert (built.site / "crops" / f"{crop}.html").is_file()
        # A number's cell carries its identity, or a marked one holds it in a span before the
        # mark (test_a_median_gap_at_the_grids_floor_is_marked_in_every_table_of_crops).
        cells = {el.get("data-column"): _text(el) for el in row.iter() if el.get("data-column")}
        assert list(cells) == list(shown), crop
        for column in shown:
            assert cells[column] == fmt(by_crop.loc[crop, column], kind_of(column)), (crop, column)


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_a_median_gap_at_the_grids_floor_is_marked_in_every_table_of_crops(kind,
                                                                           tmp_path_factory):
    """A crop whose median g is one working voxel (16 nm, the least g reads between membranes
    that do not touch) is marked where its g is shown one by one: after the number in Results'
    every-crop table, with the mark's meaning said once under the table, in words on its card
    (gallery and crop page), and in the paper's per-crop table, whose caption says what the
    mark means. The number itself keeps its identity and its text, so that `sitegen check`
    still reads it. In the study's published table 4 of the 55 crops have a median gap of
    exactly 16 nm (crop1033, crop1034, crop1035 and crop1046), read here off the shipped CSV;
    the demo's crops have none, and then nothing is marked or explained."""
    from sitegen.render.paper import GAP_FLOOR_TEX, render_paper

    study = built_site(kind, tmp_path_factory)
    per_crop = study.store.read_per_crop().set_index("crop")
    if kind == "study":
        published = pd.read_csv(ROOT / "study" / "results" / "membrane_topology_per_crop.csv")
        floor = set(published.loc[published["gap_p50_nm"] == 16.0, "crop"])
        assert floor == {"crop1033", "crop1034", "crop1035", "crop1046"}
    else:
        # A measured median is the float the analysis computed: one voxel to a micro-nanometre.
        floor = set(per_crop.index[np.isclose(per_crop["gap_p50_nm"], 16.0, rtol=0, atol=1e-6)])
        assert not floor and per_crop["gap_p50_nm"].notna().any()
    tree = _parse(study.site / "results.html")
    (block,) = [d for d in tree.iter("div") if d.get("id") == "table-per_crop"]
    (table,) = block.iter("table")
    seen = set()
    for row in table.find("tbody").iter("tr"):
        crop = row.get("data-key")
        marked = [td for td in row.iter("td") if "marked" in (td.get("class") or "").split()]
        if crop not in floor:
            assert not marked, crop
            continue
        (td,) = marked
        number, mark = list(td)
        assert number.get("data-column") == "gap_p50_nm"
        assert _text(number) == fmt(per_crop.loc[crop, "gap_p50_nm"], "gap") == "16.0"
        assert _text(mark) == "\u2021 at the grid's floor"
        assert "one working voxel (16 nm)" in mark.get("title")
        seen.add(crop)
    assert seen == floor
    notes = [p for p in block.iter("p") if "table-note" in (p.get("class") or "").split()]
    assert [" ".join(_text(p).split()) for p in notes] == [
        "\u2021 g at the grid's floor: the crop's median gap is one working voxel (16 nm), the "
        "least g reads where membranes do not touch, so it says only that the membrane comes "
        "within one voxel of another cell."] * bool(floor)
    # No other table of the page carries the mark or its note.
    assert sum("table-note" in (p.get("class") or "") for p in tree.iter("p")) == bool(floor)
    for crop in per_crop.index:
        for page in (study.site / "gallery.html", study.site / "crops" / f"{crop}.html"):
            (card,) = [a for a in _parse(page).iter("article") if a.get("data-crop") == crop]
            stats = " ".join(_text(card).split())
            assert ("(the grid's floor)" in stats) == (crop in floor), (page.name, crop)
    out = study.root / "paper-floor"
    render_paper(site_config(study.root, study_site_table() if kind == "study" else None),
                 study.store, out)
    tex = (out / "table-per-crop.tex").read_text(encoding="utf-8")
    body = tex[tex.index("\\endlastfoot"):]
    rows = {line.split("&")[0]: line for line in body.splitlines() if line.startswith("crop")}
    assert len(rows) == len(per_crop)
    for crop, line in rows.items():
        cells = line.split("&")
        assert (GAP_FLOOR_TEX in line) == (crop in floor), crop
        if crop in floor:
            assert cells[6] == "16.0" + GAP_FLOOR_TEX, crop   # the g column, and only it
    assert (("$^{\\ddagger}$ marks $g$ at the grid's floor: the crop's median gap is one working "
             "voxel (16\\,nm)") in tex) == bool(floor)
    assert ("ddagger" in tex) == bool(floor)


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_the_papers_per_crop_table_is_the_sites_every_crop_table(kind, tmp_path_factory):
    """The paper's table-per-crop.tex and Results' "Every crop" table, rendered from one store,
    hold the same rows in the same order and the same text in every cell, label or number
    (the paper's cells escaped for LaTeX), column for column."""
    from sitegen.latex import escape_latex
    from sitegen.render.paper import table_cells
    from sitegen.render.views import SHOWN_COLUMNS

    from sitegen.render.paper import CANDIDATE_MARK

    built = built_site(kind, tmp_path_factory)
    paper_rows = table_cells(built.store)["per_crop"]
    tree = _parse(built.site / "results.html")
    (table,) = [t for t in tree.iter("table") if t.get("data-store-table") == "per_crop"]
    site_rows = list(table.find("tbody").iter("tr"))
    assert len(paper_rows) == len(site_rows) == len(built.store.read_per_crop())
    for paper_row, site_row in zip(paper_rows, site_rows):
        crop = site_row.get("data-key")
        # The row's text cells (crop, its one key, then tissue, prep, region group), then its
        # numbers, each named by its store column. The site marks an outlier candidate with a
        # badge after its name, the paper with a dagger.
        key_cells = [c for c in site_row if c.tag in ("th", "td") and not c.get("data-column")
                     and "num" not in (c.get("class") or "").split()]
        assert "key" in key_cells[0].get("class", "").split()
        badged = bool(_badges(key_cells[0]))
        assert paper_row[0].text.endswith(CANDIDATE_MARK) == badged, crop
        paper_row = [type(paper_row[0])(paper_row[0].text.removesuffix(CANDIDATE_MARK)),
                     *paper_row[1:]]
        # The name's cell also says its tissue, prep and region group on a phone, whose
        # screen hides their columns: the same texts as those columns.
        (context,) = [_text(s) for s in key_cells[0].iter("span")
                      if "row-context" in (s.get("class") or "").split()]
        keys = [" ".join(_unbadged(c).split()) for c in key_cells]
        assert keys[0].endswith(" ".join(context.split())), crop
        keys[0] = keys[0].removesuffix(" ".join(context.split())).strip()
        assert context == " · ".join(k for k in keys[1:] if k), crop
        numbers = [(el.get("data-column"), _text(el)) for el in site_row.iter()
                   if el.get("data-column")]
        assert [c for c, _ in numbers] == list(SHOWN_COLUMNS["per_crop"][len(keys):]), crop
        assert keys[0] == crop and len(keys) == 4
        assert [cell.text for cell in paper_row] == [
            escape_latex(text) for text in keys + [t for _, t in numbers]], crop
        # The numbers the site marks (a median gap at the grid's floor) the paper marks too.
        marked = [c.get("data-column") for td in site_row.iter("td")
                  if "marked" in (td.get("class") or "").split()
                  for c in td.iter() if c.get("data-column")]
        assert [name for (name, _), cell in zip(numbers, paper_row[len(keys):])
                if cell.post] == marked, crop


def test_methods_states_the_flat_cut_the_suites_rows_allow(demo, study):
    """The Methods' bracket of the flat cut is read off the store's rows, not typed: on the
    study's imported rows it is the cut the study left unstated (the default, 0.002 /nm, lies
    inside), on a store sitegen measured it brackets the cut the rows were measured with."""
    bracket = re.compile(r"between (0\.\d+) and (0\.\d+) /nm")
    published = " ".join(_text(_parse(study.site / "methods.html")).split())
    found = re.search(r"the published flat shares of all 55 crops are consistent only with a cut "
                      + bracket.pattern, published)
    assert found, published[:200]
    lo, hi = map(float, found.groups())
    assert lo <= 0.002 <= hi and hi - lo < 2e-5
    own = " ".join(_text(_parse(demo.site / "methods.html")).split())
    assert "the published flat shares of all" not in own   # the demo's rows are not the study's
    found = re.search(r"this build's own rows, read the same way, allow cuts " + bracket.pattern,
                      own)
    assert found, own
    lo, hi = map(float, found.groups())
    assert lo <= 0.002 <= hi


def test_methods_says_where_a_links_em_volume_was_not_looked_up(demo, study):
    """A build records which EM volume a bucket crop's dataset holds; the study's imported rows
    were never read, so their links name the 8-bit volume unverified, and Methods says so with
    their count. The demo's phantoms have no EM layer at all, so nothing is said there."""
    published = " ".join(_text(_parse(study.site / "methods.html")).split())
    n = len(study.catalog)
    assert (f"for the {n} crops of this build whose EM no build looked up, the link names the "
            "8-bit one (fibsem-uint8), which a dataset holding only 16-bit EM lacks") in published
    own = " ".join(_text(_parse(demo.site / "methods.html")).split())
    assert "whose EM no build looked up" not in own


def test_the_per_tissue_tables_say_they_pool_regions_and_point_to_the_matched_ones(study):
    """A per-tissue row pools region groups imaged with one preparation only (the study's Liver
    Space of Disse crops are all Chemical), so the Overview's headline and the Results' first
    table say so, name those groups (read here from the published table itself) and link the
    region-matched comparison, as the paper says under its per-tissue table."""
    import pandas as pd

    from site_demo import STUDY_PER_CROP

    published = pd.read_csv(STUDY_PER_CROP, keep_default_na=False)
    grouped = published[published["region_group"] != ""]
    lone = sorted((t, g, sub["prep"].iloc[0], len(sub))
                  for (t, g), sub in grouped.groupby(["tissue", "region_group"])
                  if sub["prep"].nunique() == 1)
    assert ("Liver", "Space of Disse", "Chemical", 3) in lone
    named = [f"{t} {g} ({n} {p} crop{'' if n == 1 else 's'})" for t, g, p, n in lone]
    listed = ", ".join(named[:-1]) + " and " + named[-1] if len(named) > 1 else named[0]
    ungrouped = int((published["region_group"] == "").sum())
    # The volumes, from the catalog's datasets (the published table names none).
    catalog = pd.read_csv(STUDY_CATALOG, keep_default_na=False).set_index("crop")
    volumes = published.assign(dataset=published["crop"].map(catalog["dataset"])).groupby(
        ["tissue", "prep"])["dataset"].nunique()
    one, groups = int((volumes == 1).sum()), len(volumes)
    assert (one, groups) == (7, 8)   # the study: one group alone draws on two volumes
    for page, link in (("index.html", "results.html#region-matched"), ("results.html",
                                                                        "#region-matched")):
        root = _parse(study.site / page)
        text = " ".join(_text(root).split())
        assert ("A per-tissue row pools the tissue's region groups, so a region imaged with one "
                f"preparation only can move it. In this build, {listed} were imaged with one "
                f"preparation only and {ungrouped} crops have no region group, and so no match. "
                "Without those groups' crops: ") in text, page
        # What those groups' crops move the rows by (the next test recomputes Liver's).
        assert ("). The region-matched groups, which hold the region fixed, are the fairer "
                "comparison for an effect of the preparation. They do not hold the sample fixed: "
                f"{one} of the {groups} tissue and preparation groups draw all their crops from "
                "one FIB-SEM volume, where a difference of the preparations is also one between "
                "two samples (Methods).") in text, page
        assert any(a.get("href") == link and _text(a) == "region-matched groups"
                   for a in root.iter("a")), page
    caption = " ".join(_text(_parse(study.site / "figures.html")).split())
    assert "A column pools its tissue's region groups" in caption


def test_the_demo_says_every_group_draws_on_one_volume(demo):
    """In the demo every tissue and preparation group draws its crops from one dataset (counted
    here from its catalog), and the pages say "all of the N", not a count of them."""
    import pandas as pd

    catalog = pd.read_csv(demo.catalog_path, keep_default_na=False)
    volumes = catalog.groupby(["tissue", "prep"])["dataset"].nunique()
    assert (volumes == 1).all()
    text = " ".join(_text(_parse(demo.site / "index.html")).split())
    assert (f"They do not hold the sample fixed: all of the {len(volumes)} tissue and "
            "preparation groups draw all their crops from one FIB-SEM volume") in text


def test_the_sensitivity_table_says_candidates_leave_every_ratio_and_names_one_crop_sides(study):
    """Under the sensitivity table: a candidate leaves all three ratios (the crop is left out,
    as SPEC's "with the candidates excluded"), and the region groups where one preparation has
    a single crop, with or without the candidates, are named: counted here from the published
    per-crop table and the site's candidates."""
    import pandas as pd

    from site_demo import STUDY_PER_CROP

    published = pd.read_csv(STUDY_PER_CROP, keep_default_na=False)
    flagged = set(pd.read_csv(study.site / "tables" / "outliers.csv")["crop"])
    grouped = published[published["region_group"] != ""]
    singles = []
    for (tissue, group), sub in grouped.groupby(["tissue", "region_group"], sort=True):
        if sub["prep"].nunique() < 2:
            continue
        kept = sub[~sub["crop"].isin(flagged)]
        if (sub["prep"].value_counts() == 1).any() or (kept["prep"].value_counts() == 1).any():
            singles.append(f"{tissue} {group}")
    assert singles   # the study has such groups (Kidney PCT lateral: one crop a side)
    text = " ".join(_text(_parse(study.site / "results.html")).split())
    assert ("A candidate is left out of all three ratios, whichever of |H| and |d| flagged it: "
            "the tables without the candidates leave out the crop, not one of its values.") in text
    assert ("Where a preparation has one crop in the group, with or without the candidates ("
            + ", ".join(singles) + "), its side of the ratio is that one crop's value") in text


def test_the_overview_names_the_tissues_whose_preparations_were_labelled_at_other_voxels(study):
    """Beside the headline table's g (Cortex's 16.0 against 27.7 nm), the Overview says where the
    two preparations' labels come at different voxels, which the working grid does not wholly
    remove: read here from the study's suite table of label voxels, per tissue."""
    import pandas as pd

    from site_demo import ROOT

    voxels = pd.read_csv(ROOT / "study" / "results" / "suite" / "native_ecs_width.csv")
    said = []
    for tissue, sub in voxels.groupby("tissue", sort=True):
        sizes = {prep: sorted(set(sub.loc[sub["prep"] == prep, "voxel_nm"])) for prep in
                 ("Chemical", "Rapid HPF")}
        if sizes["Chemical"] != sizes["Rapid HPF"]:
            said.append(tissue + ", " + " against ".join(
                " or ".join(f"{v:g}" for v in sizes[prep]) + f" nm ({prep})"
                for prep in ("Chemical", "Rapid HPF")))
    assert said[0] == "Cortex, 2 nm (Chemical) against 8 nm (Rapid HPF)"
    text = " ".join(_text(_parse(study.site / "index.html")).split())
    assert ("The 16 nm grid does not wholly remove the labels' own resolution, a mask drawn coarse "
            "being coarse before it reaches the grid, and in " f"{len(said)} tissues the two "
            "preparations were labelled at different voxels: " + "; ".join(said)
            + " (Methods, section 2).") in text


def test_the_study_crop_pages_show_the_inspection_records_statistics(study):
    """SPEC section 1.10's per-crop statistics that the published table leaves out come from the
    study's inspection record (sitegen.inspection): crop1033's page shows its ECS-facing share
    (0.419 in the record, SPEC's 0.42 beside an ecs_frac of 0.048) and the whole mesh's faces,
    and the Overview says where those values come from."""
    page = " ".join(_text(_parse(study.site / "crops" / "crop1033.html")).split())
    assert "faces of the whole cell's mesh47000 ECS-facing share of the mesh0.419" in page
    assert "analysed cell (id)2 cells in the crop22" in page
    overview = " ".join(_text(_parse(study.site / "index.html")).split())
    assert ("with the statistics of the study's inspection record that the table leaves out, "
            "such as the ECS-facing fraction") in overview


def test_the_region_note_in_the_singular_and_without_a_matched_group(tmp_path):
    """A store of the study's three Liver Space of Disse crops (all Chemical) and one crop
    without a region group: one lone group ("was"), one ungrouped crop ("has"), and no region
    imaged with both preparations, so no link to a region-matched comparison."""
    import html5lib
    from site_demo import site_config, study_site_table

    from sitegen.build import aggregate
    from sitegen.catalog import load_catalog
    from sitegen.render.site import render_site

    store = make_study_store(tmp_path / "results", with_tables=False)
    rows = store.read_per_crop()
    disse = rows[(rows["tissue"] == "Liver") & (rows["region_group"] == "Space of Disse")]
    assert len(disse) == 3 and set(disse["prep"]) == {"Chemical"}
    one = rows[rows["region_group"] == ""].head(1)
    store.write_per_crop(pd.concat([disse, one]).reset_index(drop=True))
    aggregate(store)
    site = tmp_path / "site"
    render_site(site_config(tmp_path, study_site_table()), store, load_catalog(STUDY_CATALOG),
                site)
    parser = html5lib.HTMLParser(namespaceHTMLElements=False)
    root = parser.parse((site / "index.html").read_bytes())
    text = " ".join("".join(root.itertext()).split())
    assert ("A per-tissue row pools the tissue's region groups, so a region imaged with one "
            "preparation only can move it. In this build, Liver Space of Disse (3 Chemical crops) "
            "was imaged with one preparation only and 1 crop has no region group, and so no "
            "match. This build has no region group imaged with both preparations, so no "
            "comparison holds the region fixed.") in text


def test_a_catalog_note_is_shown_on_its_crops_card_and_page_and_nowhere_else(study):
    """The study's catalog notes the 15 crops whose labels its manifest marks as still to be
    exported (label_export_pending, read here from the reference itself): their gallery cards
    and crop pages say so beside the Neuroglancer link that may show empty label layers; the
    other crops' say nothing."""
    import csv

    with open(ROOT / "reference" / "ecs-analysis" / "dataset_crop_manifest.csv",
              newline="", encoding="utf-8") as fh:
        pending = {r["crop"] for r in csv.DictReader(fh) if r["label_export_pending"] == "yes"}
    crops = set(study.store.read_per_crop()["crop"])
    assert len(pending & crops) == 15

    def notes(page: Path) -> dict[str, str]:
        out = {}
        for card in _parse(page).iter("article"):
            for p in card.iter("p"):
                if p.get("class") == "card-note":
                    out[card.get("data-crop")] = " ".join(_text(p).split())
        return out

    shown = notes(study.site / "gallery.html")
    assert set(shown) == pending & crops
    assert all(text.startswith("Note: the study's crop manifest marks this crop's labels as "
                               "still to be exported") for text in shown.values())
    assert notes(study.site / "crops" / "crop1140.html") == {"crop1140": shown["crop1140"]}
    assert notes(study.site / "crops" / "crop1033.html") == {}


# Added after a mutation review of the session's changes (see the commit).
# Kills p9 (h3 not a section), p10 (no page-table class), p11 (every box 'Table'), p12 (the
# heading's markup and entities kept in the name), p13 (the name not escaped in its attribute).
# Only the browser test covered the name, on the index's one h2 ("Headline numbers").

def test_each_page_table_box_is_named_by_the_heading_above_it():
    from sitegen.render.site import _box_page_tables

    html = ("<table><tr><td>0</td></tr></table>"
            '<h2 id="a">Tissue &amp; <code>prep</code> "one"</h2><p>x</p>'
            "<table><tr><td>1</td></tr></table>"
            '<h3 id="b">Sub</h3><table><tr><td>2</td></tr></table>'
            "<h4>Deeper</h4><table><tr><td>3</td></tr></table>")
    out = _box_page_tables(html)
    opens = re.findall(r'<div class="table-scroll page-table" role="region" tabindex="0" '
                       r'aria-label="([^"]*)"><table>', out)
    assert opens == ["Table", "Table: Tissue &amp; prep &#34;one&#34;", "Table: Sub", "Table: Sub"]
    assert out.count("</table></div>") == 4
    assert '<h2 id="a">Tissue &amp; <code>prep</code> "one"</h2>' in out   # headings kept


# Added after a mutation review of the session's changes (see the commit).
# Kills p14 and p15 (a card link's aria-label dropped): the links name their crop.

def test_a_cards_links_name_their_crop_and_the_new_tab(tmp_path_factory):
    from site_demo import built_site

    study = built_site("study", tmp_path_factory)
    gallery = (study.site / "gallery.html").read_text(encoding="utf-8")
    crops = [e.crop for e in study.catalog.entries]
    for crop in crops:
        assert gallery.count(f'aria-label="Neuroglancer view of {crop} (opens in a new tab)"') == 1
        assert gallery.count(f'aria-label="crop page of {crop}"') == 1
    page = (study.site / "crops" / f"{crops[0]}.html").read_text(encoding="utf-8")
    assert f'aria-label="Neuroglancer view of {crops[0]} (opens in a new tab)"' in page
    assert "aria-label=\"crop page of" not in page


# Added after a mutation review of the session's changes (see the commit).
# Kills p3 (lo >= 0 taken as excluding zero), p4 (excludes zero read from lo > 0 alone), p5 (the
# published side compared with ours itself) and p6 (the interval's agreement read from its lower
# end alone). On the study's files every row agrees on excluding zero, so the sentence's count was
# the row count whatever the code; here two published rows are edited: r1 (its interval below zero
# in both files, ends equal) gets an upper end above zero, r2 (zero inside, ends equal) a wider
# upper end and a lower end of exactly 0.

def test_the_difference_interval_sentence_follows_the_published_ends(tmp_path):
    import pandas as pd
    from site_demo import STUDY_CATALOG, make_study_store, site_config, study_site_table

    from sitegen.render.site import render_site

    store = make_study_store(tmp_path / "results")
    config = site_config(tmp_path, study_site_table())
    catalog = load_catalog(STUDY_CATALOG)
    sentence = re.compile(r"the interval of the difference of medians agrees in (\d+) rows, "
                          r"and whether it excludes zero in (\d+)\.")

    def counts(name: str) -> tuple[int, int]:
        render_site(config, store, catalog, tmp_path / name)
        text = re.sub(r"<[^>]+>", "", (tmp_path / name / "suite.html").read_text("utf-8"))
        (found,) = sentence.findall(" ".join(text.split()))
        return int(found[0]), int(found[1])

    keys = ["metric", "column", "label", "group_type", "group_value"]
    published = store.root / "published" / "stats_native.csv"
    theirs = pd.read_csv(published)
    both = store.read_table("suite_stats_native").merge(theirs.reset_index(), on=keys,
                                                        suffixes=("", "_pub"))
    equal = ((both["diff_ci_lo"] == both["diff_ci_lo_pub"])
             & (both["diff_ci_hi"] == both["diff_ci_hi_pub"]))
    below = both[equal & (both["diff_ci_hi"] < 0)]
    around = both[equal & (both["diff_ci_lo"] < 0) & (both["diff_ci_hi"] > 0)]
    assert len(below) and len(around)
    ends, zero = counts("site-before")
    assert zero == len(both)
    r1, r2 = int(below["index"].iloc[0]), int(around["index"].iloc[0])
    theirs.loc[r1, "diff_ci_hi"] = abs(theirs.loc[r1, "diff_ci_hi"]) + 1.0
    theirs.loc[r2, "diff_ci_hi"] = theirs.loc[r2, "diff_ci_hi"] + 1.0
    theirs.loc[r2, "diff_ci_lo"] = 0.0       # [0, hi]: touches zero, does not exclude it (p3)
    theirs.to_csv(published, index=False)
    assert counts("site-after") == (ends - 2, zero - 1)


def _nav(path):
    nav = next(n for n in _parse(path).iter("nav") if n.get("aria-label") == "Site")
    return [(_text(a), a.get("href"), a.get("aria-current")) for a in nav.iter("a")]


def test_the_navigation_follows_site_nav(tmp_path):
    """[site] nav, as MkDocs' nav: its pages in its order (a project's own among them), those it
    leaves out still written and reachable but not listed; the wider suite listed is a page of
    its own (no crumb, marked itself), and a crop's page still marks the gallery."""
    store = make_study_store(tmp_path / "results", with_geometry=False)
    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    (pages / "notes.md").write_text("---\ntitle: Lab notes\n---\nText.\n", encoding="utf-8")
    catalog = load_catalog(ROOT / "content" / "crops_study.csv")
    config = site_config(tmp_path, {"nav": ["index", "results", "suite", "notes", "gallery"]})
    site = tmp_path / "site"
    said = []
    render_site(config, store, catalog, site, log=said.append)
    # As MkDocs does, the build names the pages the navigation leaves out.
    assert ("site: 2 page(s) are not in [site] nav, so only a link of another page leads to "
            "them: methods, figures") in said
    expected = [("Overview", "index.html"), ("Results", "results.html"),
                ("Wider suite", "suite.html"), ("Lab notes", "notes.html"),
                ("Gallery", "gallery.html")]
    for name, current in (("index.html", "Overview"), ("suite.html", "Wider suite"),
                          ("methods.html", None), ("figures.html", None)):
        links = _nav(site / name)
        assert [(label, href) for label, href, _ in links] == expected, name
        assert [label for label, _, mark in links if mark] == ([current] if current else []), name
    assert not [p for p in _parse(site / "suite.html").iter("p") if p.get("class") == "crumbs"]
    crop = next(p for p in sorted((site / "crops").glob("*.html")))
    assert [(label, mark) for label, _, mark in _nav(crop) if mark] == [("Gallery", "true")]
    # Left out of it, the wider suite stays under Results, with its crumb.
    config = site_config(tmp_path, {"nav": ["results", "index"]})
    render_site(config, store, catalog, site)
    links = _nav(site / "suite.html")
    assert links == [("Results", "results.html", "true"), ("Overview", "index.html", None)]
    crumb = next(p for p in _parse(site / "suite.html").iter("p") if p.get("class") == "crumbs")
    assert [a.get("href") for a in crumb.iter("a")] == ["results.html"]


def test_a_site_nav_that_names_no_page_is_one_error_before_any_work(tmp_path):
    from sitegen.config import ConfigError

    store = make_study_store(tmp_path / "results", with_geometry=False)
    catalog = load_catalog(ROOT / "content" / "crops_study.csv")
    config = site_config(tmp_path, {"nav": ["index", "resluts"]})
    with pytest.raises(ConfigError, match=r"\[site\] nav: 'resluts' is not a page of this site "
                                          r"\(did you mean 'results'\?\); its pages are index, "):
        render_site(config, store, catalog, tmp_path / "site")
    assert not (tmp_path / "site").exists()
    # Two names that are no page: both named in the one error, each with its near miss.
    with pytest.raises(ConfigError, match=r"\[site\] nav: 'result' \(did you mean 'results'\?\), "
                                          r"'galery' \(did you mean 'gallery'\?\) are not pages "
                                          r"of this site; its pages are index, "):
        render_site(site_config(tmp_path, {"nav": ["index", "result", "galery"]}), store,
                    catalog, tmp_path / "site")
    # `sitegen check` names it too, beside the site it finds stale.
    from sitegen.check import check

    render_site(site_config(tmp_path), store, catalog, tmp_path / "site")
    assert any("[site] nav: 'resluts' is not a page of this site" in line
               for line in check(config))
    for nav, problem in ((["index", "index"], "'index' is listed twice"),
                         (["Results"], "'Results' is not a page's name"),
                         (["index.md"], "'index.md' names a page by its file; write 'index'")):
        with pytest.raises(ConfigError, match=problem):
            site_config(tmp_path, {"nav": nav})


def test_every_footer_names_the_code_that_computed_the_numbers(demo, study, tmp_path):
    """The footer of every page says which sitegen built it and which analysis code computed the
    per-crop values: the code versions the manifest records for the store's crops (the demo's
    were computed by this checkout's code, so they are today's), for how many crops where some
    are imported, or that they are imported (the study's). With [site] repo_url it links the
    source code."""
    from sitegen import __version__
    from sitegen.freshness import code_version, suite_code_version

    def footer(path):
        return " ".join(_text(next(_parse(path).iter("footer"))).split())

    for path in _pages(demo.site):
        assert (
            f"by sitegen {__version__}. The per-crop values were computed by the analysis code "
            f"{code_version()} (the wider suite's: {suite_code_version()}), a version and a hash "
            "of its source files." in footer(path)), path
    for path in _pages(study.site):
        assert (f"by sitegen {__version__}. The per-crop values are imported, not computed by "
                "sitegen." in footer(path)), path
    assert "Source code" not in footer(demo.site / "index.html")
    # Two crops analysed by other code (a partial rebuild), the rest imported: how many, which
    # versions, and why two.
    store = make_study_store(tmp_path / "results", with_geometry=False)
    manifest = store.read_manifest()
    crops = list(store.read_per_crop()["crop"].astype(str))
    for crop, version in zip(crops, ("0.0.9+analysis.aaaaaaaaaaaa", "0.1.0+analysis.bbbbbbbbbbbb")):
        manifest.setdefault("crops", {})[crop] = {"fingerprint": "f", "code_version": version}
    store.write_manifest(manifest)
    config = site_config(tmp_path, {"repo_url": "https://github.com/lab/ecs-study"})
    render_site(config, store, load_catalog(ROOT / "content" / "crops_study.csv"),
                tmp_path / "site")
    text = footer(tmp_path / "site" / "index.html")
    assert (f"The per-crop values of 2 of the {len(crops)} crops were computed by the analysis "
            "code 0.0.9+analysis.aaaaaaaaaaaa and 0.1.0+analysis.bbbbbbbbbbbb (crops analysed at "
            "different times), a version and a hash of its source files; the others are "
            "imported." in text)
    link = next(a for a in next(_parse(tmp_path / "site" / "index.html").iter("footer")).iter("a"))
    assert (_text(link), link.get("href")) == ("Source code", "https://github.com/lab/ecs-study")

def test_a_sub_page_left_out_of_site_nav_is_not_said_to_be_unlisted(tmp_path):
    """The wider suite left out of [site] nav stays under Results: the build's note on the
    pages nav leaves out does not name it (added after a mutation review)."""
    store = make_study_store(tmp_path / "results", with_geometry=False)
    catalog = load_catalog(ROOT / "content" / "crops_study.csv")
    said = []
    render_site(site_config(tmp_path, {"nav": ["results", "index"]}), store, catalog,
                tmp_path / "site", log=said.append)
    note = next(line for line in said if "not in [site] nav" in line)
    assert note.startswith("site: 3 page(s) are not in [site] nav")
    assert note.split("leads to them: ")[1].split(", ") == ["methods", "figures", "gallery"]
