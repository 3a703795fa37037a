"""The site and the paper, rendered from one store, show every shared number identically.

Uses the real site renderer and the real paper renderer on the study's store.
"""

from __future__ import annotations

import json
from collections import defaultdict

import pytest

from paper_support import ROOT, study_config, study_store
from sitegen.catalog import load_catalog
from sitegen.check import check, site_numbers
from sitegen.render.paper import NUMBERS_FILE, read_numbers, render_paper, tex_number
from sitegen.render.quantities import FIGURES_PATH, collect_quantities
from sitegen.render.views import SHOWN_COLUMNS

from sitegen.render import site


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sync")
    store = study_store(tmp / "results")
    # The method's measured figures too, as `sitegen measure` wrote them into the shipped study
    # store: without them every figure reads n/a on both sides, and a figure printed with two
    # roundings would pass unseen.
    shipped = json.loads((ROOT / "study" / "results" / "manifest.json").read_text(encoding="utf-8"))
    store.update_manifest(key=FIGURES_PATH[0], entry=shipped["store"][FIGURES_PATH[0]])
    config = study_config(tmp, store)
    site.render_site(config, store, load_catalog(config.path("catalog")), config.path("site"))
    render_paper(config, store, config.path("paper"))
    return config, store


def _shown(config):
    """Every marked site number by identity -> the set of texts it is shown with."""
    shown = defaultdict(set)
    for number in site_numbers(config.path("site")):
        a = number.attrs
        if "data-table" in a:
            shown[("table", a["data-table"], a.get("data-key", ""), a.get("data-column", ""))].add(
                number.text)
        elif "data-figure" in a:
            path = (a["data-figure"], *[p for p in a.get("data-field", "").split(".") if p])
            shown[("figure", *path)].add(number.text)
        elif "data-count-of" in a:
            shown[("count", a["data-count-of"])].add(number.text)
    return shown


def _identity(q):
    if q.table is not None:
        return ("table", q.table, q.data_key, q.column)
    if q.figure is not None:
        return ("figure", *FIGURES_PATH, q.figure)
    if q.count_of is not None:
        return ("count", q.count_of)
    return None


def test_every_macro_reads_as_the_site_shows_it(both):
    config, store = both
    from sitegen.render.paper import SUITE_NUMBERS_FILE

    macros = read_numbers(config.path("paper") / NUMBERS_FILE)
    macros.update(read_numbers(config.path("paper") / SUITE_NUMBERS_FILE))
    shown = _shown(config)
    matched, unshown = 0, []
    suite_matched = 0
    for q in collect_quantities(store, config.analysis, config.suite):
        texts = shown.get(_identity(q))
        if texts is None:
            # Only quantities the site has no place for may be missing from it: a column the
            # results tables show must be on the site for every row.
            if q.table in SHOWN_COLUMNS and q.column in SHOWN_COLUMNS[q.table]:
                unshown.append(q.macro)
            continue
        # The macro is the site's text as LaTeX source (a minus sign as \ensuremath{-}).
        assert {tex_number(t) for t in texts} == {macros[q.macro]}, q.macro
        matched += 1
        suite_matched += q.table in ("suite_stats_native", "suite_stats_matched", "consilience")
    assert unshown == []
    # The wider suite's page shows eleven of each row's fourteen statistics (not the difference
    # of the medians and its interval, which its CSV holds) and all eight numbers of each
    # consilience row: each compared with its macro.
    assert suite_matched == 11 * sum(len(store.read_table(t))
                                     for t in ("suite_stats_native", "suite_stats_matched")) \
        + 8 * len(store.read_table("consilience"))
    assert matched >= sum(len(store.read_table(t)) for t in ("overall", "region_matched", "sensitivity"))
    # Every measured figure the paper quotes is a value here (not n/a on both sides), and those
    # the site shows too were compared above.
    from sitegen.render.quantities import FIGURES

    assert [f.macro for f in FIGURES if macros[f.macro] == "n/a"] == []
    compared = {f.key for f in FIGURES if ("figure", *FIGURES_PATH, f.key) in shown}
    assert len(compared) >= 5, compared


def test_check_passes_on_the_fresh_render(both):
    config, _ = both
    assert check(config) == []


def test_site_and_paper_share_row_keys_and_reading_guide():
    # A guard against a second definition creeping in: both renderers join data-key from the
    # same key columns and quote the same SPEC guide, one definition each
    # (sitegen.schema.TABLE_KEYS, sitegen.render.references.READING_GUIDE). The next test
    # compares what each prints.
    from sitegen.render import quantities

    assert dict(site.TABLE_KEYS) == dict(quantities.TABLE_KEYS)
    assert site.READING_GUIDE is quantities.READING_GUIDE


def test_the_reading_guide_prints_the_same_numbers_on_the_site_and_in_the_paper(both):
    """Row by row, |H|, the sphere's radius and the cylinder's, as the Methods page's table
    prints them and as the paper's macros (HGuide..., RGuide..., CGuide...) do."""
    import re

    config, _ = both
    macros = read_numbers(config.path("paper") / NUMBERS_FILE)
    html = (config.path("site") / "methods.html").read_text(encoding="utf-8")
    row = html.index("<td>microvillus shaft</td>")
    table = html[html.rindex("<tbody>", 0, row):html.index("</tbody>", row)]
    site_rows = [re.findall(r'<td class="num">([^<]*)</td>', row)
                 for row in re.findall(r"<tr>(.*?)</tr>", table, re.S)]
    names = sorted({k[len("HGuide"):] for k in macros if k.startswith("HGuide")})
    paper_rows = sorted([macros[f"HGuide{n}"], macros[f"RGuide{n}"], macros[f"CGuide{n}"]]
                        for n in names)
    assert len(site_rows) == 6 and all(len(r) == 3 for r in site_rows)
    assert sorted(site_rows) == paper_rows


def test_a_parameter_reads_the_same_on_the_site_and_in_the_paper(both):
    """Each parameter the Methods page quotes (its data-param spans) and the paper quotes under
    the same name (SurfaceLevel for surface_level, OutlierHigh for stats.OUTLIER_HIGH) prints
    the same characters in both: the iso-level once read 0.5 on the site and 0.50 in the
    paper."""
    import re

    config, _ = both
    macros = read_numbers(config.path("paper") / NUMBERS_FILE)
    html = (config.path("site") / "methods.html").read_text(encoding="utf-8")
    compared = {}
    for name, text in re.findall(r'<span data-param="([\w.]+)" data-kind="\w+">([^<]*)</span>',
                                 html):
        macro = "".join(w.title() for w in name.split(".")[-1].lower().split("_"))
        if macro in macros:
            compared[macro] = (tex_number(text), macros[macro])
    assert {"SurfaceLevel", "DownsampleThreshold", "ProtrusionLambda", "OutlierHigh",
            "OutlierLow"} <= set(compared)
    assert {m: pair for m, pair in compared.items() if pair[0] != pair[1]} == {}


def test_configured_parameters_are_printed_exactly_on_the_site_and_in_the_paper(tmp_path):
    """A parameter is quoted as configured, not rounded to a measurement's digits: with a
    12.5 nm working voxel, a Gaussian of 1.25 of its voxels and sigma_d = 62.5 nm, the Methods
    page and the paper read 12.5, 1.25, 62.5, and the lengths made of voxels 1.25 x 12.5 =
    15.625 nm (smoothing), 4 x 12.5 = 50 nm (padding), 2 x 12.5 = 25 nm (cap trim). A whole-nm
    reading once printed 12, 16 and 62, and the site's 1.2 voxels of 12 nm implied 14.4 nm."""
    import re

    store = study_store(tmp_path / "results")
    config = study_config(tmp_path, store, analysis={
        "working_voxel_nm": 12.5, "surface_sigma_vox": 1.25, "protrusion_sigma_nm": 62.5})
    site.render_site(config, store, load_catalog(config.path("catalog")), config.path("site"))
    render_paper(config, store, config.path("paper"))
    html = (config.path("site") / "methods.html").read_text(encoding="utf-8")
    shown = {}
    for name, text in re.findall(r'<span data-param="([\w.]+)" data-kind="\w+">([^<]*)</span>',
                                 html):
        shown.setdefault(name, set()).add(text)
    assert {k: shown[k] for k in ("working_voxel_nm", "surface_sigma_vox",
                                  "protrusion_sigma_nm")} == {
        "working_voxel_nm": {"12.5"}, "surface_sigma_vox": {"1.25"},
        "protrusion_sigma_nm": {"62.5"}}
    macros = read_numbers(config.path("paper") / NUMBERS_FILE)
    assert {k: macros[k] for k in ("WorkingVoxelNm", "SurfaceSigmaNm", "ProtrusionSigmaNm",
                                   "BBoxPadNm", "CapTrimNm", "EcsFacingRadiusNm")} == {
        "WorkingVoxelNm": "12.5", "SurfaceSigmaNm": "15.625", "ProtrusionSigmaNm": "62.5",
        "BBoxPadNm": "50", "CapTrimNm": "25", "EcsFacingRadiusNm": "12.5"}
