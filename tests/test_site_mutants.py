"""The static site's behaviour that the whole-site tests leave open, pinned one rule at a time
(a mutation review of sitegen.render.site, .views and .pages).

Most tests drive the renderer's own pieces on a few hand-made rows (a SiteData, a page context,
a folder or two), so that each runs in well under a second; the few that need a store use a
store of a handful of the study's crops. Every expected value comes from a docstring, the
specification or an independent computation, as each test says.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import re
import sys
from pathlib import Path

import html5lib
import numpy as np
import pandas as pd
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from site_demo import HOSTILE, ROOT, STUDY_CATALOG, STUDY_PER_CROP, site_config  # noqa: E402

from sitegen.catalog import CatalogEntry, load_catalog  # noqa: E402
from sitegen.config import parse_config  # noqa: E402
from sitegen.errors import ConfigError, PageError, StoreError  # noqa: E402
from sitegen.render import page_globals, pages  # noqa: E402
from sitegen.render import site  # noqa: E402
from sitegen.render import views  # noqa: E402
from sitegen.render.format import MISSING, fmt  # noqa: E402
from sitegen.render.gallery import CropAssets  # noqa: E402
from sitegen.stats import gap_floor_crops  # noqa: E402
from sitegen.store import Store  # noqa: E402


# ---------------------------------------------------------------------------------------------
# A page context on hand-made rows
# ---------------------------------------------------------------------------------------------

def _entry(crop, tissue="Liver", prep="Chemical", region_group="", dataset="jrc_x"):
    return CatalogEntry(crop=crop, dataset=dataset, tissue=tissue, prep=prep,
                        region_group=region_group, anatomy="hepatocyte", source="s3://b/" + crop,
                        row=2)


def _per_crop(rows):
    """A per-crop frame: each row a dict; the headline columns default to plain values."""
    base = {"tissue": "Liver", "prep": "Chemical", "region_group": "", "voxel_nm": 16.0,
            "gap_bounded_frac": 0.1, "abs_curvature_p50_nm-1": 0.004,
            "abs_deviation_p50_nm": 1.5, "gap_p50_nm": 30.0, "frac_convex": 0.5,
            "frac_protrusion": 0.5}
    return pd.DataFrame([{**base, **r} for r in rows])


def _ctx(root, per_crop, *, tables=None, suite=None, manifest=None, config=None, assets=None,
         published=None):
    config = config or site_config(root)
    entries = tuple(_entry(r["crop"], r["tissue"], r["prep"], r["region_group"])
                    for r in per_crop.to_dict("records"))
    data = site.SiteData(per_crop=per_crop, tables=tables or {}, tables_from_store=True,
                         manifest=manifest or {}, catalog=list(entries), entries=entries,
                         published=published or {}, suite=suite or {})
    if assets is None:
        assets = {e.crop: CropAssets(crop=e.crop, channels={}, neuroglancer_url="https://ng.test/#!x",
                                     mesh_folder=None) for e in entries}
    return page_globals.Context(config=config, data=data, figures=[], assets=assets,
                                outlier_crops={},
                                env=site._environment(pages._search_dirs(config, "templates")),
                                built="2000-01-01 00:00 UTC", base_url=site.DEFAULT_LOCAL_BASE,
                                pages=pages.site_pages(config))


def _helpers(ctx, page="results.html"):
    stash = page_globals.Stash()
    return page_globals.PageGlobals(ctx, page, stash).as_globals(), stash


def _shown(stash, markup) -> str:
    """What a helper's output reads as in the page: placeholders restored, tags dropped."""
    return re.sub(r"<[^>]+>", "", stash.restore(str(markup))).strip()


def _parse(text: str):
    return html5lib.HTMLParser(strict=True, namespaceHTMLElements=False).parse(text)


def _fragment(text: str):
    """A piece of a page (a helper's block): parsed leniently, as it has no document around it."""
    return html5lib.HTMLParser(namespaceHTMLElements=False).parse(text)


def _text(el) -> str:
    return "".join(el.itertext())


def _small_store(root: Path, crops: int = 6) -> tuple[Store, Path]:
    """A store of the study's first ``crops`` per-crop rows (tables aggregated), and a catalog
    of those crops."""
    from sitegen.build import aggregate

    root.mkdir(parents=True)
    table = pd.read_csv(STUDY_PER_CROP).iloc[:crops]
    table.to_csv(root / "membrane_topology_per_crop.csv", index=False)
    with STUDY_CATALOG.open(newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if r["crop"] in set(table["crop"])]
    catalog = root.parent / "catalog.csv"
    with catalog.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    store = Store(root)
    aggregate(store)
    return store, catalog


# ---------------------------------------------------------------------------------------------
# Gathering the store
# ---------------------------------------------------------------------------------------------

def test_the_site_shows_the_catalogs_crops_only_and_fails_when_none_has_a_row(tmp_path):
    """gather(): 'Crops of the store that the catalog does not list are not shown: the catalog
    says what the study is'; a catalog none of whose crops has a row is a StoreError."""
    store, catalog_path = _small_store(tmp_path / "results")
    catalog = load_catalog(catalog_path)
    # A catalog of three of the store's six crops.
    rows = list(csv.DictReader(catalog_path.open(newline="", encoding="utf-8")))
    three = tmp_path / "three.csv"
    with three.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows[:3])
    data = site.gather(store, load_catalog(three))
    assert list(data.per_crop["crop"]) == [r["crop"] for r in rows[:3]]
    assert [e.crop for e in data.entries] == [r["crop"] for r in rows[:3]]
    # The published table has no dataset column: the catalog's is added, crop by crop.
    assert "dataset" not in pd.read_csv(store.per_crop_path).columns
    assert list(data.per_crop["dataset"]) == [catalog[r["crop"]].dataset for r in rows[:3]]
    other = tmp_path / "other.csv"
    rows[0]["crop"] = "crop99999"
    with other.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerow(rows[0])
    with pytest.raises(StoreError, match=r"none of the catalog's 1 crops has a row in the store"):
        site.gather(store, load_catalog(other))


def test_a_store_missing_one_of_its_tables_has_them_all_computed(tmp_path):
    """SiteData: the tables are the store's, 'computed with build_tables when the store has
    none'; a store that lost one of them cannot be read as a complete set either, so the whole
    set is computed from the per-crop rows."""
    from sitegen.stats import TABLE_NAMES

    store, catalog_path = _small_store(tmp_path / "results")
    store.table_path("sensitivity").unlink()
    data = site.gather(store, load_catalog(catalog_path))
    assert data.tables_from_store is False
    assert set(TABLE_NAMES) <= set(data.tables)


def test_tables_computed_at_render_time_download_as_the_store_writes_them(tmp_path):
    """A store that lost a table has the set computed by the site (above); the downloads are
    then written by the store's own serialiser (store.table_csv), so each is the text the
    store itself wrote for the same rows, byte for byte."""
    store, catalog_path = _small_store(tmp_path / "results", crops=12)
    written = {p.name: p.read_text(encoding="utf-8")
               for p in store.table_path("overall").parent.glob("*.csv")}
    store.table_path("sensitivity").unlink()
    site.render_site(site_config(tmp_path), store, load_catalog(catalog_path), tmp_path / "site")
    assert len(written) >= 7
    for name, text in written.items():
        assert (tmp_path / "site" / "tables" / name).read_text(encoding="utf-8") == text, name


def test_a_crop_without_a_suite_row_reads_none():
    """SiteData.suite_row: 'The crop's row of per-crop suite table name, or None' (a store whose
    suite lacks the table too)."""
    data = site.SiteData(per_crop=_per_crop([{"crop": "c1"}]), tables={}, tables_from_store=True,
                         manifest={}, catalog=[], entries=(), suite={})
    assert data.suite_row("native_volume_fraction", "c1") is None
    assert data.row("c1")["crop"] == "c1"
    with pytest.raises(KeyError):
        data.row("c2")


# ---------------------------------------------------------------------------------------------
# Cards and crop pages
# ---------------------------------------------------------------------------------------------

def test_a_colour_bar_gradient_is_the_colour_map_at_eleven_even_stops():
    """The colour bar of a card is the channel's map sampled at 11 even stops, each the nearest
    8-bit colour (matplotlib's own to_hex of the sample): viridis runs from #440154 to #fde725
    (its published end colours), and the diverging map of H and d is rounded alike."""
    from matplotlib import colormaps
    from matplotlib.colors import to_hex

    for cmap in ("viridis", "RdBu_r"):
        stops = re.findall(r"#[0-9a-f]{6}", page_globals.gradient(cmap))
        assert stops == [to_hex(c) for c in colormaps[cmap](np.linspace(0, 1, 11))], cmap
    stops = re.findall(r"#[0-9a-f]{6}", page_globals.gradient("viridis"))
    assert (stops[0], stops[-1]) == ("#440154", "#fde725")


def test_a_coarse_crop_has_its_badge_with_its_native_voxel(tmp_path):
    """SPEC: a crop coarser than the working grid is flagged, and its card names its native
    voxel (the per-crop table's coarse_flag True, read back from the CSV as a boolean)."""
    per_crop = _per_crop([{"crop": "c1", "native_voxel_nm": "24,24,24"},
                          {"crop": "c2", "native_voxel_nm": "8,8,8"}])
    per_crop["coarse_flag"] = pd.array([True, False], dtype="boolean")
    ctx = _ctx(tmp_path, per_crop)
    cards = {e.crop: page_globals.card(ctx, e, "gallery.html") for e in ctx.data.entries}
    assert cards["c1"]["coarse"] == "24,24,24"
    assert cards["c2"]["coarse"] is None


def test_a_crop_page_names_an_anisotropic_working_grid_whole(tmp_path):
    """The crop page: 'voxel_nm holds the largest edge; a grid whose edges differ is shown whole,
    z,y,x' (the working_voxel_nm column), and an isotropic grid by its one edge."""
    per_crop = _per_crop([{"crop": "c1", "voxel_nm": 24.0, "working_voxel_nm": "16,16,24"},
                          {"crop": "c2", "voxel_nm": 16.0, "working_voxel_nm": "16,16,16"}])
    ctx = _ctx(tmp_path, per_crop)
    shown = {}
    for entry in ctx.data.entries:
        tree = _parse(site._render_crop_page(ctx, entry, None))
        (table,) = [t for t in tree.iter("table") if t.get("data-store-table") == "per_crop"]
        shown[entry.crop] = {_text(tr.find("th")): _text(tr.find("td")) for tr in table.iter("tr")}
    assert shown["c1"].get("working voxel z,y,x (nm)") == "16,16,24"
    assert "working voxel (nm)" not in shown["c1"]
    assert shown["c2"].get("working voxel (nm)") == fmt(16.0, "parameter")
    assert "working voxel z,y,x (nm)" not in shown["c2"]


def test_a_suite_measure_held_at_one_voxel_only_is_listed_with_n_a_for_the_other(tmp_path):
    """A crop page lists a wider-suite measure where either scope has it. A store that holds
    no matched table at all (the study's imported suite) shows "not in store" there and says
    once, under the table, which table it lacks (the study's 55 crop pages read a bare "n/a",
    unexplained); a matched table that lacks only this crop shows n/a, and no such note."""
    per_crop = _per_crop([{"crop": "c1", "ecs_frac": 0.25}, {"crop": "c2", "ecs_frac": 0.5}])
    native = pd.DataFrame([{"crop": c, "tissue": "Liver", "prep": "Chemical",
                            "ecs_fraction": v} for c, v in (("c1", 0.25), ("c2", 0.5))])

    def shown(suite):
        ctx = _ctx(tmp_path, per_crop, suite=suite)
        tree = _parse(site._render_crop_page(ctx, ctx.data.entries[0], None))
        suites = [t for t in tree.iter("table") if "suite" in (t.get("class") or "").split()]
        assert len(suites) == 1
        notes = [_text(p) for p in tree.iter("p") if _text(p).startswith('"Not in store"')]
        return [[_text(c) for c in tr] for tr in suites[0].find("tbody").iter("tr")], notes

    rows, notes = shown({"native_volume_fraction": native})
    assert rows == [["ECS volume fraction", fmt(0.25, "value"), "not in store"]]
    assert notes == ['"Not in store": the store holds no matched_volume_fraction table for any '
                     "crop, so the page has nothing to show there (n/a, by contrast, is a value "
                     "this crop lacks in a table the store holds)."]
    matched = native[native["crop"] == "c2"]
    rows, notes = shown({"native_volume_fraction": native, "matched_volume_fraction": matched})
    assert rows == [["ECS volume fraction", fmt(0.25, "value"), "n/a"]] and notes == []


# ---------------------------------------------------------------------------------------------
# The pages' helpers
# ---------------------------------------------------------------------------------------------

def test_provenance_counts_a_part_of_the_crops_and_says_what_else_is_imported(tmp_path):
    """The provenance note, for a store that computed some crops and imported the others:
    "<k> of the <n>" imported (crop_provenance: a row without a fingerprint was not computed
    here), 'and its wider metric suite' where the store holds one, and the sentence on the
    method's own figures only where the manifest holds them all (has_all_figures)."""
    per_crop = _per_crop([{"crop": "c1"}, {"crop": "c2"}, {"crop": "c3"}])
    manifest = {"crops": {"c1": {"fingerprint": "abc", "source": {"source": "s3://b/c1"}},
                          "c2": {"source": {"source": "s3://b/c2"}}}}
    figures_sentence = "The values the Methods quote of the method itself"
    g, stash = _helpers(_ctx(tmp_path, per_crop, manifest=manifest))
    text = _shown(stash, g["provenance_note"]())
    assert "The per-crop values of 2 of the 3 crops are imported" in text
    assert "(the study's published per-crop table): this build" in text
    assert figures_sentence not in text
    shipped = json.loads((ROOT / "study" / "results" / "manifest.json").read_text("utf-8"))
    measured = {**manifest, "store": {"measurements": shipped["store"]["measurements"]}}
    suite = {"native_topology": pd.DataFrame({"crop": ["c2"]})}
    g, stash = _helpers(_ctx(tmp_path, per_crop, manifest=measured, suite=suite))
    text = _shown(stash, g["provenance_note"]())
    assert "(the study's published per-crop table, and its wider metric suite)" in text
    assert figures_sentence in text


def test_a_value_whose_key_names_two_rows_is_an_error(tmp_path):
    """value(table, key, column): a key names one row; two rows of that key are as wrong as none
    (which of them would the text quote?)."""
    overall = pd.DataFrame([{"tissue": "Liver", "prep": "Chemical", "n_crops": 2},
                            {"tissue": "Liver", "prep": "Chemical", "n_crops": 3}])
    g, _ = _helpers(_ctx(tmp_path, _per_crop([{"crop": "c1"}]), tables={"overall": overall}))
    with pytest.raises(PageError, match=r"table 'overall' has 2 rows with key 'Liver\|Chemical'"):
        g["value"]("overall", "Liver|Chemical", "n_crops")


def test_a_results_table_selection_shows_the_rows_it_names(tmp_path):
    """results_table(name, caption, **where) 'keeps the rows whose columns equal the values
    given' (the suite's statistics per tissue, then per region group), under an id that names
    the selection."""
    stats = pd.DataFrame([
        {"metric": "volume_fraction", "column": "ecs_fraction", "label": "ECS frac",
         "group_type": gt, "group_value": gv, "n_chem": 2, "n_hpf": 2, "chem_median": 0.2}
        for gt, gv in (("tissue", "Liver"), ("region_group", "Lobule"), ("region_group", "Zone"))])
    g, stash = _helpers(_ctx(tmp_path, _per_crop([{"crop": "c1"}]),
                             tables={"suite_stats_native": stats}))
    html = stash.restore(str(g["results_table"]("suite_stats_native", "Per region group.",
                                                group_type="region_group")))
    tree = _fragment(html)
    keys = [tr.get("data-key") for tr in tree.iter("tr") if tr.get("data-key")]
    assert keys == ["volume_fraction|ecs_fraction|region_group|Lobule",
                    "volume_fraction|ecs_fraction|region_group|Zone"]
    ids = [el.get("id") for el in tree.iter() if el.get("id")]
    assert ids[0] == "table-suite_stats_native-region_group"


def test_the_ungrouped_count_is_of_the_crops_without_a_region_group(tmp_path):
    """count('ungrouped'): 'the crops without a region group'."""
    per_crop = _per_crop([{"crop": "c1", "region_group": ""},
                          {"crop": "c2", "region_group": "Lobule"},
                          {"crop": "c3", "region_group": "Lobule"}])
    g, stash = _helpers(_ctx(tmp_path, per_crop))
    assert stash.restore(str(g["count"]("ungrouped"))) == '<span data-count-of="ungrouped">1</span>'
    assert g["ungrouped"] == ("c1",)


def test_a_private_name_is_not_a_rule_a_page_may_quote(tmp_path):
    """A helper's name that starts with '_' is no rule or parameter of the code's, though the
    module has it: the page's misspelling, named as such."""
    import sitegen.stats as stats_module

    assert hasattr(stats_module, "_REQUIRED")
    g, _ = _helpers(_ctx(tmp_path, _per_crop([{"crop": "c1"}])))
    with pytest.raises(PageError, match=r"no statistics rule 'stats\._REQUIRED'"):
        g["stat_param"]("_REQUIRED", "count")


def test_the_gap_floor_note_is_only_for_crops_at_one_working_voxel(tmp_path):
    """gap_floor(): 'Crops whose median gap is one working voxel'; none at the floor, no note. One
    of two crops at 16 nm: 1 of 2, and the next distance between voxel centres, 16 sqrt 2."""
    g, _ = _helpers(_ctx(tmp_path, _per_crop([{"crop": "c1", "gap_p50_nm": 20.0},
                                              {"crop": "c2", "gap_p50_nm": 30.0}])))
    assert g["gap_floor"]() is None
    g, _ = _helpers(_ctx(tmp_path, _per_crop([{"crop": "c1", "gap_p50_nm": 16.0},
                                              {"crop": "c2", "gap_p50_nm": 30.0}])))
    floor = g["gap_floor"]()
    assert (floor["at"], floor["n"], floor["voxel"], floor["next"]) == ("1", "2", "16", "22.6")


def test_a_crop_at_its_own_coarser_floor_is_marked_with_its_own_floor(tmp_path):
    """A crop analysed at its own 32 nm voxel cannot read below 32 nm: its 32 nm median is at
    its floor and is marked, with its floor named, in the text, the table's note (only where the
    table shows it) and its own cell's title; a 16 nm crop is marked at one working voxel."""
    per_crop = _per_crop([
        {"crop": "c1", "gap_p50_nm": 16.0, "working_voxel_nm": "16,16,16"},
        {"crop": "c2", "gap_p50_nm": 32.0, "working_voxel_nm": "32,32,32", "tissue": "Cortex"},
        {"crop": "c3", "gap_p50_nm": 32.0, "working_voxel_nm": "16,16,16"},
        {"crop": "c4", "gap_p50_nm": 30.0, "working_voxel_nm": "16,16,16"}])
    ctx = dataclasses.replace(_ctx(tmp_path, per_crop),
                              gap_floor_crops=gap_floor_crops(per_crop, 16.0))
    g, stash = _helpers(ctx)
    floor = g["gap_floor"]()
    assert (floor["at"], floor["n"], floor["own"]) == ("2", "4", [{"crop": "c2", "voxel": "32"}])
    def fragment(markup):
        return html5lib.parseFragment(stash.restore(str(markup)), namespaceHTMLElements=False)

    doc = fragment(g["results_table"]("per_crop"))
    titles = {td.find("span").text: td.find("span[@class='mark']").get("title")
              for td in doc.iter("td") if "marked" in td.get("class", "")}
    assert set(titles) == {"16.0", "32.0"}
    own = "one working voxel (16 nm; 32 nm for c2, analysed at its own coarser voxel)"
    assert own in titles["32.0"] and "one working voxel (16 nm), " in titles["16.0"]
    notes = ["".join(p.itertext()) for p in doc.iter("p") if p.get("class") == "table-note"]
    assert len(notes) == 1 and own in notes[0]
    # The part of the table without c2 says nothing of its floor.
    part = fragment(g["results_table"]("per_crop", tissue="Liver"))
    notes = ["".join(p.itertext()) for p in part.iter("p") if p.get("class") == "table-note"]
    assert len(notes) == 1 and "one working voxel (16 nm), " in notes[0]


def test_the_groups_of_one_preparation_are_those_the_matched_table_leaves_out(tmp_path):
    """one_prep_groups(): region groups whose crops are all of one preparation, with their count
    of crops; a group with both preparations is in the region-matched table instead."""
    per_crop = _per_crop([
        {"crop": "c1", "region_group": "Lobule", "prep": "Chemical"},
        {"crop": "c2", "region_group": "Lobule", "prep": "Rapid HPF"},
        {"crop": "c3", "region_group": "Zone", "prep": "Chemical"},
        {"crop": "c4", "region_group": "Zone", "prep": "Chemical"}])
    g, _ = _helpers(_ctx(tmp_path, per_crop))
    assert g["one_prep_groups"]() == [{"tissue": "Liver", "region_group": "Zone",
                                       "prep": "Chemical", "n": 2}]


def test_native_voxel_mismatches_name_differing_voxels_by_their_edge(tmp_path):
    """native_voxel_mismatches(): tissues whose two preparations were imaged at different native
    voxels, an isotropic voxel named by its one edge ('8 nm'); equal voxels are no mismatch."""
    def frame(chem, hpf):
        return pd.DataFrame([{"crop": "c1", "tissue": "Liver", "prep": "Chemical", "voxel_nm": chem},
                             {"crop": "c2", "tissue": "Liver", "prep": "Rapid HPF", "voxel_nm": hpf}])

    per_crop = _per_crop([{"crop": "c1", "native_voxel_nm": "8,8,8"},
                          {"crop": "c2", "prep": "Rapid HPF", "native_voxel_nm": "16,16,16"}])
    g, _ = _helpers(_ctx(tmp_path, per_crop, suite={"native_ecs_width": frame(8.0, 16.0)}))
    assert g["native_voxel_mismatches"]() == [{"tissue": "Liver", "Chemical": "8 nm",
                                               "Rapid HPF": "16 nm"}]
    same = per_crop.assign(native_voxel_nm="8,8,8")
    g, _ = _helpers(_ctx(tmp_path, same, suite={"native_ecs_width": frame(8.0, 8.0)}))
    assert g["native_voxel_mismatches"]() == []


def test_a_list_parameter_reads_as_a_list_in_words(tmp_path):
    """suite_list: 'A list parameter of [suite] ("20, 40 and 80")', each value a quoted span;
    the default contact thresholds are 20, 40, 80, 160 and 320 nm (SuiteParams)."""
    g, stash = _helpers(_ctx(tmp_path, _per_crop([{"crop": "c1"}])))
    assert _shown(stash, g["suite_thresholds"]()) == "20, 40, 80, 160 and 320"
    assert _shown(stash, g["suite_scales"]()) == "30, 60 and 120"


def test_the_suite_texts_figures_are_computed_from_its_parameters(tmp_path):
    """suite_derived(): the edge of a cube of the minimum cell volume (2.56e6 nm^3: 'a cube of
    about 137 nm', SuiteParams), the shrinkage s^2/R of a 1 um cell at s = 200 nm (40 nm) and
    what of a 1 um crop lies farther than TRIM_SCALES s = 1.5 x 200 nm from both its faces."""
    g, _ = _helpers(_ctx(tmp_path, _per_crop([{"crop": "c1"}])))
    assert g["suite_derived"]() == {"cube_edge": "137", "shrink_1um": "40", "smoothing": "200",
                                    "central_1um": "400"}


def test_several_ecs_classes_are_named_each_and_joined_in_words(tmp_path):
    """ecs_classes(): which label classes make the ECS mask, each as code, 'ecs and bm'."""
    config = parse_config({"data": {"ecs_classes": ["ecs", "bm"]}}, root=tmp_path, where="(test)")
    g, stash = _helpers(_ctx(tmp_path, _per_crop([{"crop": "c1"}]), config=config))
    assert stash.restore(str(g["ecs_classes"]())) == (
        '<span data-ecs-classes="ecs,bm"><code>ecs</code> and <code>bm</code></span>')


def test_the_gallery_filters_offer_the_groups_and_none_where_a_crop_has_no_group():
    """filters: the gallery's region filter lists the groups there are, and '(none)' picks out
    the crops without one whenever one such crop is shown."""
    mixed = [_entry("c1", region_group="Lobule"), _entry("c2", region_group=""),
             _entry("c3", tissue="Heart", prep="Rapid HPF", region_group="Zone")]
    assert page_globals.filters(mixed) == {"tissue": ["Heart", "Liver"], "prep": ["Chemical", "Rapid HPF"],
                                    "region_group": ["Lobule", "Zone"], "ungrouped": True}
    assert page_globals.filters(mixed[:1])["ungrouped"] is False


def test_the_navigation_marks_the_page_it_is_on(tmp_path):
    """base_vars: one navigation entry per page but the sub-pages, page-relative, the current page
    marked aria-current="page" on that page alone, and its section "true" on a sub-page (the wider
    suite belongs to Results) and on a crop's page (the gallery), where the crumb names the
    parent."""
    ctx = _ctx(tmp_path, _per_crop([{"crop": "c1"}]))

    def marks(page):
        return [(n["label"], n["href"], n["current"])
                for n in page_globals.base_vars(ctx, page)["nav"]]

    assert marks("results.html") == [
        ("Overview", "index.html", None), ("Methods", "methods.html", None),
        ("Results", "results.html", "page"), ("Figures", "figures.html", None),
        ("Gallery", "gallery.html", None)]
    assert [m[2] for m in marks("suite.html")] == [None, None, "true", None, None]
    assert page_globals.base_vars(ctx, "suite.html")["parent"] == {"label": "Results",
                                                                   "href": "results.html"}
    assert page_globals.base_vars(ctx, "results.html")["parent"] is None
    crop = marks("crops/c1.html")
    assert crop[0][1] == "../index.html"
    assert [m[2] for m in crop] == [None, None, None, None, "true"]


def test_text_from_the_catalog_is_escaped_in_a_markdown_page(tmp_path):
    """Catalog text is text on every page (test_site's hostile catalog, there on the cards):
    also where a Markdown page prints it, here a tissue name in the gapless groups' sentence."""
    per_crop = _per_crop([{"crop": "c1", "tissue": HOSTILE, "gap_p50_nm": float("nan")}])
    own = tmp_path / "content" / "pages"
    own.mkdir(parents=True)
    (own / "notes.md").write_text("---\ntitle: Notes\n---\n{% for g in gapless_groups() %}"
                                  "{{ g.tissue }}{% endfor %}\n", encoding="utf-8")
    ctx = _ctx(tmp_path, per_crop)
    html = site._render_markdown_page(ctx, "notes", "notes.html")
    assert "<script>window.__pwned" not in html and "<b>bold</b>" not in html
    tree = _parse(html)
    assert not list(tree.iter("b"))
    assert HOSTILE in _text(tree.find(".//main"))


def test_a_page_without_a_title_is_headed_by_its_name(tmp_path):
    """A project page without front matter: its navigation label and its heading are its name
    in words ('About'), as MkDocs names a page it finds."""
    own = tmp_path / "content" / "pages"
    own.mkdir(parents=True)
    (own / "about.md").write_text("Some words.\n", encoding="utf-8")
    ctx = _ctx(tmp_path, _per_crop([{"crop": "c1"}]))
    assert ctx.pages[-1] == ("about", "about.html", "About")
    tree = _parse(site._render_markdown_page(ctx, "about", "about.html"))
    assert _text(tree.find(".//h1")) == "About"
    assert _text(tree.find(".//title")).startswith("About | ")


@pytest.mark.parametrize("voxel", ["16,16,24,8", "0,16,16", "-16,16,16"])
def test_a_voxel_is_three_positive_edges_or_none(voxel):
    """voxel_edges: 'None when it is not three finite positive numbers'."""
    assert page_globals.voxel_edges(voxel) is None
    assert site._anisotropic(voxel) is False


# ---------------------------------------------------------------------------------------------
# The output folder
# ---------------------------------------------------------------------------------------------

def test_a_projects_static_file_overrides_sitegens(tmp_path):
    """Templates and their static files: 'The project's folder first, the sitegen checkout's as
    the default' (Pelican-style): the project's static/site.css is the site's."""
    static = tmp_path / "templates" / "static"
    static.mkdir(parents=True)
    (static / "site.css").write_text("body { color: red }\n", encoding="utf-8")
    out = tmp_path / "out"
    written = site._copy_assets(out, site_config(tmp_path))
    assert (out / "static" / "site.css").read_text(encoding="utf-8") == "body { color: red }\n"
    assert (out / "static" / "site.js").read_bytes() == (
        ROOT / "templates" / "static" / "site.js").read_bytes()
    assert out / "static" / "site.css" in written


def test_the_site_url_given_wins_over_the_environment_and_ends_in_a_slash(monkeypatch):
    """render_site's base_url: 'default $SITEGEN_SITE_URL, else DEFAULT_LOCAL_BASE'; a folder
    URL, so it ends in '/' however it is given."""
    from sitegen.render.urls import SITE_URL_ENV

    monkeypatch.setenv(SITE_URL_ENV, "https://env.example/proj/")
    assert site._site_base_url("https://u.github.io/repo") == "https://u.github.io/repo/"
    assert site._site_base_url(None) == "https://env.example/proj/"
    monkeypatch.setenv(SITE_URL_ENV, "https://env.example/proj")
    assert site._site_base_url(None) == "https://env.example/proj/"
    monkeypatch.delenv(SITE_URL_ENV)
    assert site._site_base_url(None) == site.DEFAULT_LOCAL_BASE


def _folder(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text, encoding="utf-8")
    return root


def test_an_unchanged_site_is_recognised_beside_a_hand_written_readme(tmp_path):
    """_same_site: the new site holds the old one's files 'byte for byte but for the footer's
    build time and the stamp (and a hand-written README.md that old keeps)'."""
    page = "<p>x</p><footer>Built 2024-01-01 10:00 UTC by sitegen 0.1.0.</footer>"
    new = _folder(tmp_path / "new", {"index.html": page.replace("2024", "2025"),
                                     "sitegen-stamp.json": "{}"})
    old = _folder(tmp_path / "old", {"index.html": page, "README.md": "mine\n",
                                     "sitegen-stamp.json": "{\"old\": 1}"})
    assert site._same_site(new, old) is True
    (old / "tables").mkdir()
    (old / "tables" / "x.csv").write_text("a\n", encoding="utf-8")
    assert site._same_site(new, old) is False
    assert site._same_site(new, tmp_path / "missing") is False


def test_the_swap_keeps_the_readme_and_leaves_no_old_site_behind(tmp_path):
    """_swap_in: the new site replaces the old as a whole; 'A hand-written README of the site
    folder (the repo tracks site/README.md) survives', and 'the previous site is removed only
    after the new one is in place' (nothing of it is left beside)."""
    live = _folder(tmp_path / "site", {"index.html": "old", "README.md": "mine\n",
                                       "gone.html": "old"})
    tmp = _folder(tmp_path / ".site.tmp-1", {"index.html": "new"})
    site._swap_in(tmp, live)
    assert sorted(p.name for p in live.iterdir()) == ["README.md", "index.html"]
    assert (live / "README.md").read_text(encoding="utf-8") == "mine\n"
    assert (live / "index.html").read_text(encoding="utf-8") == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["site"]


def test_the_site_folder_may_not_be_the_store(tmp_path):
    """render_site: 'ConfigError if the site folder may not be written as configured': a site
    folder that is the results store is refused before anything is read or written."""
    results = tmp_path / "results"
    results.mkdir()
    (results / "keep.txt").write_text("data\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"the site folder is replaced as a whole"):
        site.render_site(site_config(tmp_path), Store(results), [], results)
    assert [p.name for p in results.iterdir()] == ["keep.txt"]


def test_a_render_removes_what_a_killed_render_left_beside_the_site(tmp_path, monkeypatch):
    """render_site removes the 'staging folders of a render that was killed': both the new site
    being written (.site.tmp-*) and the old one being removed (.site.old-*)."""
    store, catalog_path = _small_store(tmp_path / "results", crops=3)

    def quick(out, config, store, data, base_url, say):
        (out / "index.html").write_text("<p>x</p>", encoding="utf-8")
        return [out / "index.html"]

    monkeypatch.setattr(site, "_render_into", quick)
    (tmp_path / ".site.tmp-dead").mkdir()
    (tmp_path / ".site.old-dead").mkdir()
    (tmp_path / ".site.old-dead" / "index.html").write_text("old", encoding="utf-8")
    written = site.render_site(site_config(tmp_path), store, load_catalog(catalog_path),
                               tmp_path / "site")
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".site")) == []
    assert (tmp_path / "site" / "index.html").is_file() and written[0] == tmp_path / "site" / "index.html"


# ---------------------------------------------------------------------------------------------
# Number views (views.py)
# ---------------------------------------------------------------------------------------------

def test_a_flag_reads_yes_or_no_and_a_missing_text_n_a():
    """text_cell: 'yes / no for a flag, the value as written else, and a missing value as the
    formatter's MISSING'."""
    assert [views.text_cell(v) for v in (True, False, np.bool_(True), np.bool_(False))] == [
        "yes", "no", "yes", "no"]
    assert views.text_cell("16,16,24") == "16,16,24"
    assert [views.text_cell(v) for v in (None, float("nan"), pd.NA)] == [MISSING] * 3
    assert views.is_text_column("per_crop", "coarse_flag") and views.is_text_column("per_crop", "tissue")
    assert not views.is_text_column("per_crop", "gap_p50_nm")


def test_quartile_headers_name_the_lower_quartile_q1():
    """column_header: iqr_lo is the first quartile across crops (schema), so Q1; iqr_hi Q3."""
    from sitegen.schema import TABLE_COLUMNS

    assert TABLE_COLUMNS["overall"]["gap_p50_nm_iqr_lo"].meaning.startswith("First quartile")
    assert views.column_header("overall", "gap_p50_nm_iqr_lo")[0] == "g Q1 (nm)"
    assert views.column_header("overall", "gap_p50_nm_iqr_hi")[0] == "g Q3 (nm)"
    assert views.column_header("overall", "abs_curvature_p50_nm-1_iqr_lo")[0] == "|H| Q1 (1/nm)"


def test_the_sensitivity_ratios_are_headed_as_ratios_of_absolute_medians():
    """column_header: the sensitivity table's ratios are 'ratios of the medians of |H| and |d|',
    Chemical over HPF, and dimensionless (no unit in the header)."""
    header = {c: views.column_header("sensitivity", c)[0] for c in views.SHOWN_COLUMNS["sensitivity"]}
    assert header["H_ratio_chem_over_hpf"] == "|H| Chem/HPF"
    assert header["d_ratio_chem_over_hpf"] == "|d| Chem/HPF"
    assert header["g_ratio_chem_over_hpf"] == "g Chem/HPF"
    assert header["H_ratio_chem_over_hpf_no_outliers"] == "|H| Chem/HPF (excl.)"


def test_a_missing_label_is_empty_not_nan():
    """RowView.label: a label cell the store leaves empty (read back as NaN) prints nothing,
    never Python's 'nan'."""
    view = views.RowView("outliers", {"crop": "c1", "tissue": "Liver", "region_group": float("nan"),
                                      "prep": "Chemical", "channel": "H"})
    assert view.label("region_group") == "" and view.label("tissue") == "Liver"
    assert view.label("not_a_column") == ""


def test_a_flag_in_the_manifest_is_no_measured_figure():
    """measured_value: 'manifest[...][key], or None when not measured': a figure is a number;
    True or a text in its place is not one."""
    def manifest(value):
        return {"store": {"measurements": {"figures": {"k": value}}}}

    assert views.measured_value(manifest(0.5), "k") == 0.5
    assert views.measured_value(manifest(3), "k") == 3
    assert views.measured_value(manifest(True), "k") is None
    assert views.measured_value(manifest("0.5"), "k") is None
    assert views.measured_value({}, "k") is None


def test_a_manifest_entry_without_a_fingerprint_is_not_a_computed_crop():
    """crop_provenance: 'computed: rows this store's build analysed (their manifest entry has a
    fingerprint)'; synthetic: those of them whose source is a phantom recipe; elsewhere: those
    read from outside the CellMap bucket (another bucket, a folder), whichever way the bucket's
    address is written."""
    bucket = "janelia-cosem-datasets/jrc_mus-liver/jrc_mus-liver.zarr/recon-1/labels/groundtruth"
    per_crop = pd.DataFrame({"crop": ["a", "b", "c", "d", "e", "f", "g"]})
    manifest = {"crops": {"a": {"fingerprint": "1", "source": {"source": "phantom:sheets?x=1"}},
                          "b": {"fingerprint": "2", "source": {"source": "s3://b/c"}},
                          "c": {"source": {"source": "phantom:sheets"}},
                          "e": {"fingerprint": "3", "source": {"source": f"s3://{bucket}/crop1"}},
                          "f": {"fingerprint": "4", "source": {
                              "source": f"https://{bucket.replace('/', '.s3.amazonaws.com/', 1)}/crop2"}},
                          "g": {"fingerprint": "5", "source": {"source": "/data/crops/g.zarr"}}}}
    assert views.crop_provenance(per_crop, manifest) == {
        "rows": 7, "computed": 5, "synthetic": 1, "elsewhere": 2, "imported": 2}


def test_an_empty_outlier_table_counts_a_single_screened_group():
    """empty_table_text: an empty outlier table 'says how many groups were screened'; one group
    of three crops is one screened group, not none."""
    per_crop = _per_crop([{"crop": f"c{i}", "region_group": "Lobule"} for i in range(3)])
    text = views.empty_table_text("outliers", per_crop)
    assert text.startswith("No crop flagged: 1 group(s) of 3 or more crops were screened")
    two = per_crop.iloc[:2]
    assert views.empty_table_text("outliers", two).startswith("No group (tissue, region group, "
                                                              "preparation) holds 3 or more crops")


def test_a_suite_of_both_origins_is_mixed():
    """suite_origin: 'sitegen's own ("computed": they carry the area their extremes were counted
    on), the study's imported ones ("imported"), both ("mixed"), or None without a suite'."""
    def topology(areas):
        return pd.DataFrame({"crop": [f"c{i}" for i in range(len(areas))], "extrema_area_um2": areas})

    assert views.suite_origin(topology([1.0, 2.0])) == "computed"
    assert views.suite_origin(topology([float("nan"), float("nan")])) == "imported"
    assert views.suite_origin(topology([1.0, float("nan")])) == "mixed"
    assert views.suite_origin(pd.DataFrame({"crop": ["c1"]})) == "imported"
    assert views.suite_origin(topology([])) is None
    assert views.suite_origin(None) is None


def test_each_crop_suite_label_names_the_threshold_or_scale_of_its_column():
    """CROP_SUITE_COLUMNS: a label that names a distance ('Voronoi faces under 40 nm',
    'roughness at 60 nm') shows the column of that threshold or scale (contact_fractions_p40,
    roughness_rms_nm_p60)."""
    checked = 0
    for metric, column, label in views.CROP_SUITE_COLUMNS:
        said = re.search(r"(?:under |at )(\d+) nm", label)
        if said:
            assert column.endswith(f"_p{said.group(1)}"), (column, label)
            checked += 1
    assert checked == 4


def test_a_crop_page_lists_the_native_voxel_and_the_overall_table_one_bd_clip():
    """The crop page lists the native voxel z,y,x (the label views gives it) as a text cell,
    and the overall table shows bd-clip once, by its median, beside the quartiles of |H|, |d|
    and g (the Overview's headline table quotes that median)."""
    assert "native_voxel_nm" in views.CROP_STAT_COLUMNS
    assert views.column_header("per_crop", "native_voxel_nm")[0].startswith("native voxel z,y,x")
    shown = views.SHOWN_COLUMNS["overall"]
    assert [c for c in shown if c.startswith("gap_bounded_frac")] == ["gap_bounded_frac_median"]
    for c in ("abs_curvature_p50_nm-1", "abs_deviation_p50_nm", "gap_p50_nm"):
        assert [s for s in shown if s.startswith(c + "_")] == [f"{c}_median", f"{c}_iqr_lo",
                                                               f"{c}_iqr_hi"]


# ---------------------------------------------------------------------------------------------
# Pages and inputs (pages.py)
# ---------------------------------------------------------------------------------------------

def _own_pages(root: Path, files: dict[str, str]) -> Path:
    folder = root / "content" / "pages"
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (folder / name).write_text(text, encoding="utf-8")
    return folder


def test_a_projects_page_names_follow_the_rule_and_keep_off_the_sites_folders(tmp_path):
    """site_pages: a page's name is 'lower-case letters, digits, '-' and '_'', not one of the
    site's folders (crops/, neuroglancer/, ...), and one of sitegen's own names overrides that
    page rather than adding one; a name with a dash is labelled in words."""
    _own_pages(tmp_path, {"Notes.md": "x\n", "crops.md": "x\n", "neuroglancer.md": "x\n",
                          "lab-notes.md": "x\n", "index.md": "---\ntitle: Home\n---\nx\n",
                          "zeta_2.md": "x\n"})
    extra = pages.site_pages(site_config(tmp_path))[len(pages.PAGES):]
    assert extra == (("lab-notes", "lab-notes.html", "Lab Notes"), ("zeta_2", "zeta_2.html", "Zeta_2"))
    warned = site.page_warnings(site_config(tmp_path))
    assert any(w.endswith("Notes.md: not rendered: a page's name is lower-case letters, digits, "
                          "'-' and '_'") for w in warned)
    assert any(w.endswith("crops.md: not rendered: 'crops' is a folder of the site") for w in warned)


def test_a_page_with_a_broken_front_matter_is_listed_and_fails_when_rendered(tmp_path):
    """site_pages: a page whose front matter is broken is kept ('rendering it then raises the
    page's own error'), under its name; listing the pages does not raise."""
    _own_pages(tmp_path, {"about.md": "---\ntitle: About\n\nno closing line\n"})
    assert pages.site_pages(site_config(tmp_path))[-1] == ("about", "about.html", "About")


def test_a_title_may_hold_a_colon():
    """Front matter is 'key: value' lines: the value is the rest of the line, colons included."""
    meta, body = pages._split_front_matter("---\ntitle: Results: the tables\n---\nBody\n")
    assert meta == {"title": "Results: the tables"} and body == "Body\n"


def test_the_stamps_inputs_follow_the_suite_the_catalog_and_an_overriding_template(tmp_path):
    """site_inputs: SHA-256 of 'every template and static file by the path it is used under (a
    project's overriding sitegen's), the catalog, and the [site], [data], [analysis] and [suite]
    settings'."""
    catalog = tmp_path / "crops.csv"
    catalog.write_bytes(STUDY_CATALOG.read_bytes())
    config = parse_config({"paths": {"catalog": str(catalog)}}, root=tmp_path, where="(test)")
    inputs = pages.site_inputs(config)
    assert inputs["catalog"] == hashlib.sha256(catalog.read_bytes()).hexdigest()
    assert inputs["templates/page.html"] == hashlib.sha256(
        (ROOT / "templates" / "page.html").read_bytes()).hexdigest()
    changed = parse_config({"paths": {"catalog": str(catalog)}, "suite": {"matched_voxel_nm": 32.0}},
                           root=tmp_path, where="(test)")
    other = pages.site_inputs(changed)
    assert {k for k in inputs if inputs[k] != other.get(k)} == {"sitegen.toml [suite]"}
    (tmp_path / "templates").mkdir()
    (tmp_path / "templates" / "page.html").write_text("{{ content }}\n", encoding="utf-8")
    assert pages.site_inputs(config)["templates/page.html"] == hashlib.sha256(
        b"{{ content }}\n").hexdigest()


def test_the_tubule_abbreviations_are_spelled_out_only_where_a_group_names_them():
    """names_tubules: PCT or DCT as a word of a region group's name (the study's "PCT lateral",
    "DCT base"), not as part of another word, nor for groups of other tissues."""
    assert views.names_tubules(["Hepatocyte lateral", "PCT lateral"])
    assert views.names_tubules(pd.Series(["DCT base"]))
    assert not views.names_tubules(["Hepatocyte lateral", "PCTX", "Glomerular", ""])
    assert not views.names_tubules([])


def test_the_provenance_note_counts_crops_in_words_that_fit_the_count():
    """some_of: part of the crops by number; all of them as 'all 20 crops', and two or one
    as 'both crops' and 'the crop' ('All 2 crops of this build' read oddly)."""
    from sitegen.render.page_globals import some_of

    assert some_of(3, 20) == "3 of the 20 crops" and some_of(1, 20) == "1 of the 20 crops"
    assert some_of(20, 20) == "all 20 crops" and some_of(1000, 1000) == "all 1000 crops"
    assert some_of(2, 2) == "both crops" and some_of(1, 2) == "1 of the 2 crops"
    assert some_of(1, 1) == "the crop"
