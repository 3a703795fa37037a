"""sitegen check: staleness, paper numbers, site numbers and provenance, on the real study.

The site here is a small hand-written page that follows the sync contract of sitegen.render.site
(``data-table`` / ``data-key`` / ``data-column`` cells, ``data-figure`` and ``data-count-of``
spans), its numbers formatted from the store values with the one formatter, so that check's
comparisons are tested without the site renderer (tests/test_paper_site_sync.py uses the real one).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import shutil

from pathlib import Path

import pytest

from paper_support import STUDY_CATALOG, StoreValues, aggregate, study_config, study_store
from sitegen.check import check, run_check, site_numbers
from sitegen.render.format import fmt, kind_of
from sitegen.render.paper import NUMBERS_FILE, render_paper
from sitegen.render.quantities import FIGURES, FIGURES_PATH, TABLE_KEYS
from sitegen.render.stamp import STAMP_FILE, write_stamp
from sitegen.store import crop_entry

#: Cells the fixture site shows: (table, column), for every row of the table.
SITE_CELLS = (("overall", "abs_curvature_p50_nm-1_median"), ("overall", "n_crops"),
              ("overall", "gap_bounded_frac_median"), ("sensitivity", "d_ratio_chem_over_hpf"),
              # The wider suite's statistics have theirs in numbers-suite.tex.
              ("suite_stats_native", "hpf_median"), ("suite_stats_matched", "cliff_delta"),
              # per_crop has no paper macro: check compares it with the store directly.
              ("per_crop", "abs_deviation_p50_nm"))


def write_site(site_dir, store):
    """A one-page site following the contract, numbers from the store through fmt."""
    values = StoreValues(store)
    cells = []
    for table, column in SITE_CELLS:
        frame = store.read_per_crop() if table == "per_crop" else store.read_table(table)
        for _, row in frame.iterrows():
            key = "|".join(str(row[k]) for k in TABLE_KEYS[table])
            text = fmt(values.value(table, key, column, TABLE_KEYS[table]), kind_of(column))
            cells.append(f'<td data-table="{table}" data-key="{key}" data-column="{column}">'
                         f'{text}</td>')
    n_crops = fmt(len(store.read_per_crop()), "count")
    figure = FIGURES[0]
    figures = store.read_manifest()["store"].get(FIGURES_PATH[0], {}).get(FIGURES_PATH[1], {})
    page = ("<!doctype html><html><body><p>The study has "
            f'<span data-count-of="per_crop">{n_crops}</span> crops; the noise floor is '
            f'<span data-figure="{FIGURES_PATH[0]}" data-field="{FIGURES_PATH[1]}.{figure.key}">'
            f"{fmt(figures.get(figure.key), figure.kind)}</span>.</p>"
            f"<table><tr>{''.join(cells)}</tr></table></body></html>")
    site_dir.mkdir(parents=True, exist_ok=True)
    (site_dir / "results.html").write_text(page, encoding="utf-8")
    write_stamp(site_dir, store, what="site")


def fresh(tmp_path, *, manifest=False, analysis=None):
    """Store, paper and site rendered from one state; returns (config, store)."""
    store = study_store(tmp_path / "results")
    config = study_config(tmp_path, store, analysis=analysis)
    if manifest:
        from sitegen.freshness import code_version, source_identity
        from sitegen.catalog import load_catalog

        for entry in load_catalog(config.path("catalog")):
            store.update_manifest(crop=entry.crop, entry=crop_entry(
                source=source_identity(entry, config), params=dataclasses.asdict(config.analysis),
                code_version=code_version()))
    render_paper(config, store, config.path("paper"))
    write_site(config.path("site"), store)
    return config, store


def test_fresh_render_passes(tmp_path):
    config, _ = fresh(tmp_path)
    assert len(site_numbers(config.path("site"))) > 50
    assert check(config) == []


def test_a_store_change_names_the_stale_outputs(tmp_path):
    config, store = fresh(tmp_path)
    per_crop = store.read_per_crop()
    per_crop.loc[0, "abs_curvature_p50_nm-1"] *= 3.0
    store.write_per_crop(per_crop)
    aggregate(store)
    problems = check(config)
    stale = [p for p in problems if "is stale" in p]
    assert any(p.startswith(f"paper {config.path('paper')} is stale") for p in stale)
    assert any(p.startswith(f"site {config.path('site')} is stale") for p in stale)
    assert all("membrane_topology_per_crop.csv changed" in p for p in stale)
    # And the macros whose value changed are named (which ones depends on the quartiles moved).
    assert any("AbsH" in p and "the store gives" in p for p in problems)


def test_touching_the_store_makes_the_outputs_stale(tmp_path):
    # An output older than its store is stale even when no number changed; the message says so.
    config, store = fresh(tmp_path)
    # As if the store were touched an hour after the render: the outputs are an hour older.
    earlier = os.stat(store.per_crop_path).st_mtime - 3600
    for what in ("site", "paper"):
        for path in config.path(what).rglob("*"):
            os.utime(path, (earlier, earlier))
    problems = check(config)
    for what in ("site", "paper"):
        assert any(p.startswith(f"{what} {config.path(what)} is older than the store: modified "
                                "after the render: ") and "membrane_topology_per_crop.csv" in p
                   and "(their content is unchanged)" in p for p in problems), problems
    # Rendering again makes it pass: an identical rebuild is not stale.
    render_paper(config, store, config.path("paper"))
    write_site(config.path("site"), store)
    assert check(config) == []


def test_an_output_without_its_stamp_is_reported(tmp_path):
    """Renderers write the stamp last, so a folder without one is an unfinished render."""
    config, store = fresh(tmp_path)
    (config.path("site") / STAMP_FILE).unlink()
    problems = check(config)
    assert any(p.startswith(f"site {config.path('site')} has no stamp: its render did not finish")
               for p in problems), problems
    assert not any(p.startswith("paper ") for p in problems)


def test_an_interrupted_paper_render_leaves_no_stamp(tmp_path, monkeypatch):
    config, store = fresh(tmp_path)
    import sitegen.render.paper as paper

    def broken(*args, **kwargs):
        raise RuntimeError("interrupted")

    monkeypatch.setattr(paper, "write_stamp", broken)
    with pytest.raises(RuntimeError, match="interrupted"):
        render_paper(config, store, config.path("paper"))
    assert not (config.path("paper") / STAMP_FILE).exists()
    assert any(p.startswith(f"paper {config.path('paper')} has no stamp") for p in check(config))


def test_missing_outputs_are_named(tmp_path):
    store = study_store(tmp_path / "results")
    config = study_config(tmp_path, store)
    problems = check(config)
    assert f"site {config.path('site')}: not rendered (run `sitegen build`)" in problems
    assert f"paper {config.path('paper')}: not rendered (run `sitegen build`)" in problems


def test_a_site_number_that_differs_from_its_macro(tmp_path):
    config, store = fresh(tmp_path)
    page = config.path("site") / "results.html"
    row = store.read_table("overall").iloc[0]
    key = f"{row['tissue']}|{row['prep']}"
    column = "abs_curvature_p50_nm-1_median"
    right = fmt(row[column], kind_of(column))
    html = page.read_text()
    cell = f'data-key="{key}" data-column="{column}">{right}<'
    assert cell in html
    page.write_text(html.replace(cell, f'data-key="{key}" data-column="{column}">9.9999<'))
    problems = check(config)
    assert problems == [f"site results.html: overall[{key}].{column} shows '9.9999', the paper's "
                        f"\\{row['tissue']}{'HPF' if row['prep'] == 'Rapid HPF' else 'Chemical'}"
                        f"AbsHMedian is '{right}'"]


def test_a_site_number_without_macro_is_checked_against_the_store(tmp_path):
    config, store = fresh(tmp_path)
    page = config.path("site") / "results.html"
    row = store.read_per_crop().iloc[0]
    column = "abs_deviation_p50_nm"
    right = fmt(row[column], kind_of(column))
    html = page.read_text()
    cell = f'data-key="{row["crop"]}" data-column="{column}">{right}<'
    page.write_text(html.replace(cell, f'data-key="{row["crop"]}" data-column="{column}">-1.00<'))
    assert check(config) == [f"site results.html: per_crop[{row['crop']}].{column} shows '-1.00', "
                             f"the store gives '{right}'"]


def test_a_hand_edited_macro_is_named(tmp_path):
    config, store = fresh(tmp_path)
    numbers = config.path("paper") / NUMBERS_FILE
    text = numbers.read_text()
    n_crops = fmt(len(store.read_per_crop()), "count")
    numbers.write_text(text.replace(f"\\newcommand{{\\NCrops}}{{{n_crops}}}",
                                    "\\newcommand{\\NCrops}{56}"))
    problems = check(config)
    assert f"paper {numbers}: \\NCrops is '56', the store gives '{n_crops}' (derived)" in problems
    # The site's count shows the store's value, so it now disagrees with the paper's macro too.
    assert (f"site results.html: count of per_crop shows '{n_crops}', the paper's \\NCrops is '56'"
            in problems)


def test_a_hand_edited_or_missing_suite_macro_is_named_with_its_file(tmp_path):
    """The suite's statistics are macros of numbers-suite.tex: check reads them there, names a
    hand-edited one by that file and its store cell, compares the site's cell with it, and
    names every one missing when the file is gone."""
    from sitegen.render.paper import SUITE_NUMBERS_FILE

    config, store = fresh(tmp_path)
    suite_numbers = config.path("paper") / SUITE_NUMBERS_FILE
    row = store.read_table("suite_stats_native").iloc[0]
    key = "|".join(str(row[k]) for k in TABLE_KEYS["suite_stats_native"])
    right = fmt(row["hpf_median"], kind_of("hpf_median"))
    text = suite_numbers.read_text(encoding="utf-8")
    macro = "SuiteNativeEcsFractionCortexHPFMedian"   # the first row: ECS fraction, Cortex
    line = f"\\newcommand{{\\{macro}}}{{{right}}}"
    assert line in text
    suite_numbers.write_text(text.replace(line, f"\\newcommand{{\\{macro}}}{{9.99}}"),
                             encoding="utf-8")
    problems = check(config)
    identity = f"suite_stats_native[{key}].hpf_median"
    assert (f"paper {suite_numbers}: \\{macro} is '9.99', the store gives '{right}' ({identity})"
            in problems)
    assert (f"site results.html: {identity} shows '{right}', the paper's \\{macro} is '9.99'"
            in problems)
    # Moved into numbers.tex, it is named as missing from its own file and out of place there.
    numbers = config.path("paper") / NUMBERS_FILE
    suite_numbers.write_text(text.replace(line + "\n", ""), encoding="utf-8")
    numbers.write_text(numbers.read_text(encoding="utf-8") + line + "\n", encoding="utf-8")
    problems = check(config)
    assert f"paper {suite_numbers}: \\{macro} ({identity}) is missing" in problems
    assert f"paper {numbers}: \\{macro} belongs in {SUITE_NUMBERS_FILE}" in problems
    render_paper(config, store, config.path("paper"))
    suite_numbers.unlink()
    problems = check(config)
    assert f"paper {suite_numbers}: \\{macro} ({identity}) is missing" in problems
    assert not any(p.startswith(f"paper {numbers}:") for p in problems)


def test_a_prefixed_set_is_checked_under_its_prefixed_names(tmp_path):
    """[paper] macro_prefix: every macro of numbers.tex carries the prefix (and no switch of the
    methods section is written), check agrees with the set as written and names a hand-edited
    prefixed macro by its own name, and a set rendered without the prefix is all missing."""
    import dataclasses as dc

    from sitegen.config import PaperConfig
    from sitegen.render.paper import read_numbers

    config, store = fresh(tmp_path)
    from sitegen.render.paper import SUITE_NUMBERS_FILE

    plain = read_numbers(config.path("paper") / NUMBERS_FILE)
    plain_suite = read_numbers(config.path("paper") / SUITE_NUMBERS_FILE)
    supp = dc.replace(config, paper=PaperConfig(macro_prefix="Supp"))
    render_paper(supp, store, supp.path("paper"))
    numbers = supp.path("paper") / NUMBERS_FILE
    macros = read_numbers(numbers)
    assert macros == {"Supp" + name: text for name, text in plain.items()}
    assert "ifSitegen" not in numbers.read_text(encoding="utf-8")
    # Its suite numbers are prefixed too, and its numbers.tex keeps one flag of its own for
    # them (the first set's \ifSitegenSuiteNumbers says nothing of this store's).
    suite_macros = read_numbers(supp.path("paper") / SUITE_NUMBERS_FILE)
    assert suite_macros == {"Supp" + name: text for name, text in plain_suite.items()}
    assert suite_macros
    assert ("\\newif\\ifSuppSitegenSuiteNumbers\n\\SuppSitegenSuiteNumberstrue\n"
            in numbers.read_text(encoding="utf-8"))
    assert check(supp) == []
    # The plain config reads the prefixed file: every quantity is missing (capped list).
    assert any("\\NCrops (derived) is missing" in p for p in check(config))
    n_crops = fmt(len(store.read_per_crop()), "count")
    numbers.write_text(numbers.read_text(encoding="utf-8").replace(
        f"\\newcommand{{\\SuppNCrops}}{{{n_crops}}}", "\\newcommand{\\SuppNCrops}{56}"),
        encoding="utf-8")
    problems = check(supp)
    assert f"paper {numbers}: \\SuppNCrops is '56', the store gives '{n_crops}' (derived)" in problems


def test_check_agrees_with_a_render_that_quotes_the_sites_address(tmp_path, monkeypatch):
    """The site's address in numbers.tex (SITEGEN_SITE_URL, as the Pages workflow sets it) is
    not one of the store's numbers: check once named it "not a quantity of the store any
    more" after every such render."""
    monkeypatch.setenv("SITEGEN_SITE_URL", "https://lab.github.io/ecs-study/")
    config, _ = fresh(tmp_path)
    assert "SitegenSiteUrl" in (config.path("paper") / NUMBERS_FILE).read_text(encoding="utf-8")
    assert check(config) == []


def test_the_macro_prefix_is_letters_only(tmp_path):
    from sitegen.config import ConfigError, parse_config

    assert parse_config({"paper": {"macro_prefix": "Supp"}}, root=tmp_path,
                        where="t").paper.macro_prefix == "Supp"
    for bad in ("S1", "Supp-", "\\Supp", "Süpp"):
        with pytest.raises(ConfigError, match="macro_prefix must be letters only"):
            parse_config({"paper": {"macro_prefix": bad}}, root=tmp_path, where="t")


def test_manifest_matching_catalog_and_parameters_passes(tmp_path):
    config, _ = fresh(tmp_path, manifest=True)
    assert check(config) == []


def test_manifest_parameters_that_differ_are_named(tmp_path):
    config, store = fresh(tmp_path, manifest=True)
    changed = study_config(tmp_path, store, analysis={"protrusion_sigma_nm": 30.0})
    problems = check(changed)
    n = len(store.read_manifest()["crops"])
    assert any(f"{n} crop(s) were computed with analysis.protrusion_sigma_nm = 60.0, the catalog "
               "and configuration now give 30.0" in p for p in problems)


def test_a_store_behind_the_configuration_is_named_first_with_the_fix_that_mends_it(tmp_path):
    """After an edit of sitegen.toml that no build has applied, the store is the cause: check
    names it first, by the key of sitegen.toml (surface_sigma_vox is an [analysis] key, which the
    suite's record holds too: named once, by its table), and the outputs' advice is a build, since
    a render of the store as it is cannot mend them. The paper, rendered from that store, quotes
    the store's parameters, and check compares it with those, not with the configuration's."""
    from sitegen.freshness import suite_dict

    config, store = fresh(tmp_path, manifest=True)
    manifest = store.read_manifest()
    for crop, entry in manifest["crops"].items():
        store.update_manifest(crop=crop, entry={**entry, "suite": suite_dict(config)})
    changed = study_config(tmp_path, store, analysis={"surface_sigma_vox": 1.625})
    render_paper(changed, store, changed.path("paper"))  # what `build --render-only` writes
    (changed.path("paper") / STAMP_FILE).unlink()
    problems = check(changed)
    n = len(manifest["crops"])
    crops = [e.crop for e in changed.load_catalog()]  # the catalog's order, as check lists them
    assert problems[0] == (f"manifest {store.manifest_path}: {n} crop(s) were computed with "
                           "analysis.surface_sigma_vox = 1.5, the catalog and configuration now "
                           f"give 1.625 ({', '.join(crops[:6])} and {n - 6} more); rebuild them")
    assert not [p for p in problems if "suite.surface_sigma_vox" in p]
    assert sum("surface_sigma_vox" in p for p in problems) == 1
    assert not [p for p in problems if "SurfaceSigma" in p], problems
    (stale,) = [p for p in problems if p.startswith("paper ")]
    assert stale.endswith("has no stamp: its render did not finish (or it predates stamps, "
                          "or sitegen did not write it); run `sitegen build`")
    # The site's advice is the same, whichever way it is stale: older than the store ...
    site = changed.path("site")
    write_stamp(site, store, what="site")
    for f in site.rglob("*"):
        os.utime(f, ns=(1_000_000_000, 1_000_000_000))
    (stale,) = [p for p in check(changed) if p.startswith("site ")]
    assert "is older than the store" in stale and stale.endswith("; run `sitegen build`")
    # ... or rendered from other pages or settings.
    write_stamp(site, store, what="site", inputs={"content/pages/index.md": "0" * 64})
    (stale,) = [p for p in check(changed) if p.startswith("site ")]
    assert "its pages, templates, catalog or settings changed" in stale
    assert stale.endswith("; run `sitegen build`")


def test_a_site_rendered_from_a_store_behind_the_configuration_is_not_called_stale(tmp_path):
    """`build --render-only` after an edit of [suite]: the site shows the store's [suite]
    values (and its stamp records them), so check names the store as behind the configuration
    and says nothing of the site, which was said to have "settings changed since it was
    rendered" just after that render. An edit of [site] after it still makes the site stale."""
    import dataclasses as dc

    from sitegen.freshness import suite_dict
    from sitegen.catalog import load_catalog
    from sitegen.render.site import render_site

    config, store = fresh(tmp_path, manifest=True)
    manifest = store.read_manifest()
    for crop, entry in manifest["crops"].items():
        store.update_manifest(crop=crop, entry={**entry, "suite": suite_dict(config)})
    changed = dc.replace(config, suite=dc.replace(config.suite, flat_curvature_per_nm=0.003))
    shutil.rmtree(changed.path("site"))
    render_site(changed, store, load_catalog(changed.path("catalog")), changed.path("site"))
    problems = check(changed)
    assert not [p for p in problems if p.startswith("site ")], problems
    assert any("crop(s) were computed with suite.flat_curvature_per_nm = 0.002, the catalog "
               "and configuration now give 0.003" in p and p.endswith("; rebuild them")
               for p in problems), problems
    retitled = dc.replace(changed, site=dc.replace(changed.site, title="Another title"))
    (stale,) = [p for p in check(retitled) if p.startswith("site ")]
    assert stale.endswith("settings changed since it was rendered (sitegen.toml [site] "
                          "changed); run `sitegen build`")


def test_catalog_that_differs_from_the_store_is_named(tmp_path):
    config, store = fresh(tmp_path, manifest=True)
    with open(STUDY_CATALOG, newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    dropped, relabelled = rows[0]["crop"], rows[1]
    relabelled["tissue"] = "Spleen"
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows[1:])
    catalog = tmp_path / "catalog.csv"
    catalog.write_text(buffer.getvalue(), encoding="utf-8")
    problems = check(study_config(tmp_path, store, catalog=catalog))
    assert any(f"1 crop(s) are not in the catalog {catalog} ({dropped})" in p for p in problems)
    assert any(f"crop {relabelled['crop']} has tissue" in p and "the catalog says 'Spleen'" in p
               for p in problems)
    assert any("entries for crop(s) not in the catalog" in p and dropped in p for p in problems)


def test_a_catalog_that_does_not_load_is_named_before_the_store_is_compared(tmp_path):
    """A catalog with a bad row: check's first line says the catalog was refused, with the
    catalog's own message (its file, row and field), and that the store waits for it."""
    config, store = fresh(tmp_path, manifest=True)
    lines = Path(STUDY_CATALOG).read_text(encoding="utf-8").splitlines()
    lines[1] = lines[1].replace(",Chemical,", ",Chemically,").replace(",Rapid HPF,", ",HPF?,")
    catalog = tmp_path / "catalog.csv"
    catalog.write_text("\n".join(lines) + "\n", encoding="utf-8")
    problems = check(study_config(tmp_path, store, catalog=catalog))
    assert problems[0].startswith("catalog refused (the store is compared with it once it "
                                  f"loads): {catalog}: row 2 (")
    assert "field 'prep'" in problems[0]
    assert not any(p.startswith("provenance") for p in problems)


def test_a_catalog_a_build_refuses_for_its_labels_is_refused_by_check_too(tmp_path):
    """Two spellings of one tissue that the paper's macros cannot tell apart: a build refuses
    the catalog; check said nothing of it and compared the store with labels no build will
    ever record ("crop1 has tissue 'Liver', the catalog says ...")."""
    config, store = fresh(tmp_path, manifest=True)
    lines = Path(STUDY_CATALOG).read_text(encoding="utf-8").splitlines()
    header = lines[0].split(",")
    col = header.index("tissue")
    rows = [line.split(",") for line in lines[1:3]]
    rows[0][col], rows[1][col] = "Kid ney", "Kid-ney"
    catalog = tmp_path / "catalog.csv"
    catalog.write_text("\n".join([lines[0]] + [",".join(r) for r in rows] + lines[3:]) + "\n",
                       encoding="utf-8")
    problems = check(study_config(tmp_path, store, catalog=catalog))
    assert problems == [
        f"catalog refused (the store is compared with it once it loads): {catalog}: row 3 "
        f"({rows[1][header.index('crop')]}): field 'tissue': 'Kid-ney' and 'Kid ney' (row 2) read "
        "alike in the paper's macros (KidNey); spell them the same or apart"], problems


@pytest.mark.parametrize("path, value", [("results", "catalog"), ("site", "results")])
def test_paths_a_build_refuses_are_refused_by_check_as_the_build_says(tmp_path, path, value):
    """A store that is a file (the catalog), a site folder that is the store: a build stops on
    them before any work, and check said "no per-crop table; run sitegen build first" or listed
    thirty missing pages with a remedy the build refuses. It now says what the build says."""
    config, store = fresh(tmp_path, manifest=True)
    config = config.with_paths(**{path: config.path(value)})
    problem = config.output_problem()
    assert problem is not None and problem == config.paths_problem()
    assert check(config) == [
        f"configuration refused (a build stops on it before any work): {problem}"]
    assert ("it is a file, not a results store folder" if path == "results"
            else "the site folder is replaced as a whole on every build, and it is the results "
                 "store") in problem


def test_run_check_exit_status(tmp_path):
    config, store = fresh(tmp_path)
    out = io.StringIO()
    assert run_check(config, out=out) == 0
    assert "agree" in out.getvalue()
    per_crop = store.read_per_crop()
    per_crop.loc[0, "gap_p50_nm"] += 16.0
    store.write_per_crop(per_crop)
    out = io.StringIO()
    assert run_check(config, out=out) == 1
    assert "is stale" in out.getvalue()


@pytest.mark.parametrize("attrs, text", [
    ('data-table="overall" data-key="Liver|Chemical" data-column="n_crops"', " 12 "),
    ('data-figure="measurements" data-field="figures.x"', "n/a"),
])
def test_site_numbers_reads_nested_markup(tmp_path, attrs, text):
    (tmp_path / "p.html").write_text(f"<div><td {attrs}><b>{text}</b></td><td>1</td></div>")
    found = site_numbers(tmp_path)
    assert [(n.page, n.text) for n in found] == [("p.html", text.strip())]


def test_an_unreadable_store_or_another_stores_output_is_one_cause_not_thousands(tmp_path):
    """A --results that is no store, or a site rendered from another store, used to flood the
    check with every number of the site; each now gives one line with the cause."""
    config, store = fresh(tmp_path / "a")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "membrane_topology_per_crop.csv").write_text("a,b\n1,2\n")
    bad = config.with_paths(results=tmp_path / "bad")
    (line,) = check(bad)
    assert line.startswith(f"store {(tmp_path / 'bad').resolve()}: ")
    assert line.endswith("; nothing can be checked against it")
    other = study_store(tmp_path / "other")
    lines = check(config.with_paths(results=other.root))
    assert lines == [
        f"{what} {config.path(what)} was rendered from the store {store.root.resolve()}, not from "
        f"{other.root.resolve()}; render it from this one (`sitegen build --render-only`) or "
        "check it with its own --results" for what in ("site", "paper")]


def test_a_site_figure_or_count_without_a_macro_is_checked_against_the_store(tmp_path):
    """A measurement figure or a row count the paper has no macro for is compared with the
    store all the same: fmt of the manifest's figure in the span's own kind, and the number of
    the table's rows (ungrouped: the crops without a region group). (The figure is written into
    the manifest by hand, which check's look at the measurements names: only the site's lines
    are read here.)"""
    config, store = fresh(tmp_path)
    manifest = store.read_manifest()
    manifest["store"].setdefault("measurements", {}).setdefault("figures", {})[
        "cylinder_curvature_robust_bias"] = 0.1127
    store.write_manifest(manifest)
    per_crop = store.read_per_crop()
    ungrouped = fmt(int((per_crop["region_group"].fillna("") == "").sum()), "count")
    page = config.path("site") / "results.html"

    def spans(bias: str, count: str, kind: str = "percent") -> None:
        extra = (f'<p><span data-figure="measurements" data-field="figures.'
                 f'cylinder_curvature_robust_bias" data-kind="{kind}">{bias}</span> '
                 f'<span data-count-of="ungrouped">{count}</span></p>')
        page.write_text(original.replace("</body>", extra + "</body>"), encoding="utf-8")
        write_stamp(config.path("site"), store, what="site")

    original = page.read_text(encoding="utf-8")
    write_stamp(config.path("paper"), store, what="paper")
    def site_lines():
        return [p for p in check(config) if p.startswith("site ")]

    spans("11.3", ungrouped)
    assert site_lines() == []
    spans("99.9", "7" if ungrouped != "7" else "8")
    problems = site_lines()
    assert ("site results.html: figure measurements.figures.cylinder_curvature_robust_bias shows "
            "'99.9', the store gives '11.3'") in problems
    assert any(p.startswith("site results.html: count of ungrouped shows '") and
               p.endswith(f"the store gives '{ungrouped}'") for p in problems)
    spans("11.3", ungrouped, kind="furlongs")
    assert site_lines() == ["site results.html: figure measurements.figures."
                             "cylinder_curvature_robust_bias has no number kind the site knows "
                             "(data-kind 'furlongs')"]


def test_every_kind_of_row_count_is_checked_and_a_missing_table_is_named(tmp_path):
    """A count span of the per-crop table (through the paper's macro), of an aggregate table or
    of a suite table is compared with the number of its rows; one of a table the store lacks (a name no table has,
    or a suite table whose file is gone) says the store has no such value, and a figure shown
    in a kind its value cannot be is named, not a traceback."""
    config, store = fresh(tmp_path)
    write_stamp(config.path("paper"), store, what="paper")
    page = config.path("site") / "results.html"
    original = page.read_text(encoding="utf-8")
    suite = store.list_suite()[0]
    counts = {"per_crop": len(store.read_per_crop()), "overall": len(store.read_table("overall")),
              suite: len(store.read_suite(suite))}

    def site_lines(spans: str) -> list[str]:
        page.write_text(original.replace("</body>", f"<p>{spans}</p></body>"), encoding="utf-8")
        write_stamp(config.path("site"), store, what="site")
        return [p for p in check(config) if p.startswith("site ")]

    right = "".join(f'<span data-count-of="{t}">{n}</span>' for t, n in counts.items())
    assert site_lines(right) == []
    wrong = "".join(f'<span data-count-of="{t}">{n + 1}</span>' for t, n in counts.items())
    # The per-crop count has a macro of the paper's (\NCrops), the others are the store's alone.
    assert site_lines(wrong) == [
        f"site results.html: count of {t} shows '{n + 1}', "
        + (f"the paper's \\NCrops is '{n}'" if t == "per_crop" else f"the store gives '{n}'")
        for t, n in counts.items()]
    assert site_lines('<span data-count-of="nope">3</span>') == [
        "site results.html: count of nope shows '3', but the store has no such value"]
    store.suite_path(suite).unlink()
    assert site_lines(f'<span data-count-of="{suite}">3</span>') == [
        f"site results.html: count of {suite} shows '3', but the store has no such value"]
    manifest = store.read_manifest()
    manifest["store"].setdefault("measurements", {}).setdefault("figures", {})[
        "flat_aligned_vertices"] = 2.5
    store.write_manifest(manifest)
    assert site_lines('<span data-figure="measurements" data-field="figures.flat_aligned_vertices" '
                      'data-kind="count">2</span>') == [
        "site results.html: figure measurements.figures.flat_aligned_vertices cannot be shown as "
        "data-kind 'count' (a count must be a whole number, got 2.5)"]


def test_a_project_moved_whole_is_still_checked_against_its_own_store(tmp_path):
    """Site, paper and store moved together (a copy of the project, a clone of a repository that
    holds them) are the same outputs of the same store: the stamps name the store by its path
    from each output too. Another store at the old path's place is still told apart."""
    from sitegen.store import Store

    config, _ = fresh(tmp_path / "a")
    shutil.copytree(tmp_path / "a", tmp_path / "moved")
    moved = study_config(tmp_path / "moved", Store(tmp_path / "moved" / "results"))
    assert check(moved) == []
    # The copy's store is not the original's, though both are stores of the same results.
    lines = check(config.with_paths(results=tmp_path / "moved" / "results"))
    assert len(lines) == 2 and all("was rendered from the store" in line for line in lines)


def test_REV_a_stamp_written_before_store_from_output_still_names_its_own_store(tmp_path):
    """Outputs stamped by an earlier sitegen (the store by its absolute path only) are still
    of this store."""
    import json

    from sitegen.render.stamp import STAMP_FILE

    config, _ = fresh(tmp_path)
    for what in ("site", "paper"):
        path = config.path(what) / STAMP_FILE
        stamp = json.loads(path.read_text())
        del stamp["store_from_output"]
        path.write_text(json.dumps(stamp))
    assert check(config) == []


def test_REV_check_counts_only_the_missing_crops_whose_re_analysis_failed(tmp_path):
    from sitegen.recording import FAILED_ASIDE
    from sitegen.store import move_crops

    config, store = fresh(tmp_path)
    first, second = sorted(store.read_per_crop()["crop"])[:2]
    move_crops(store, store.set_aside, [first, second])
    store.set_aside.update_manifest(crop=first, entry={FAILED_ASIDE: True})
    lines = [line for line in check(config) if "catalog crop(s) have no row" in line]
    assert len(lines) == 1 and "2 catalog crop(s) have no row" in lines[0], lines
    assert "; 1 of them failed their re-analysis and are kept in" in lines[0], lines


def test_a_store_on_another_drive_than_its_output_is_stamped_by_its_path_alone(tmp_path,
                                                                               monkeypatch):
    """On Windows a store on D: has no path from a site on C: (os.path.relpath raises
    ValueError): the stamp then names it by its absolute path alone, and the render goes on."""
    import json

    import sitegen.render.stamp as stamp_mod
    from sitegen.render.stamp import STAMP_FILE

    def across_drives(path, start=None):
        raise ValueError("path is on mount 'D:', start on mount 'C:'")

    monkeypatch.setattr(stamp_mod.os.path, "relpath", across_drives)
    config, _ = fresh(tmp_path)
    monkeypatch.undo()
    for what in ("site", "paper"):
        assert "store_from_output" not in json.loads((config.path(what) / STAMP_FILE).read_text())
    assert check(config) == []


@pytest.mark.parametrize("key, what", [("params", "the [analysis] parameters"),
                                       ("source", "the source")])
def test_an_entry_without_a_record_is_named_once_not_field_by_field(tmp_path, key, what):
    """A (hand-edited or truncated) entry that holds no params or source record: one line names
    it, rather than a false 'analysis = null, which this sitegen no longer records' and a line
    for every field the record would hold."""
    config, store = fresh(tmp_path, manifest=True)
    m = store.read_manifest()
    crop = sorted(m["crops"])[0]
    del m["crops"][crop][key]
    store.write_manifest(m)
    lines = [line for line in check(config) if line.startswith("manifest")]
    assert lines == [f"manifest {store.manifest_path}: the entries of 1 crop(s) hold no record "
                     f"of {what} ({crop}); rebuild them"]


def test_a_paper_file_edited_or_deleted_after_the_render_is_named(tmp_path):
    """The numbers check reads numbers.tex alone: a table edited by hand, or deleted, passed it.
    The stamp records every file the renderer wrote, so check names them; latexmk's PDF and
    its by-products beside them are not the renderer's and stay out of it (the PDF is judged
    by its own record of what it was compiled from, test_paper_render)."""
    import hashlib

    from sitegen.render.latexmk import PDF_INPUTS_FILE

    config, _ = fresh(tmp_path)
    paper_dir = config.path("paper")
    (paper_dir / "wrapper.pdf").write_bytes(b"%PDF-1.5 a compile's output")
    (paper_dir / "wrapper.aux").write_text("\\relax\n")
    numbers = paper_dir / "numbers.tex"
    (paper_dir / PDF_INPUTS_FILE).write_text(json.dumps({
        "paper_dir": str(paper_dir), "paper_from_out": ".",
        "files": {"out/numbers.tex": hashlib.sha256(numbers.read_bytes()).hexdigest()}}))
    assert check(config) == []
    overall = paper_dir / "table-overall.tex"
    overall.write_text(overall.read_text().replace("0.00", "0.99", 1))
    (paper_dir / "table-outliers.tex").unlink()
    lines = [p for p in check(config) if p.startswith(f"paper {paper_dir}: ")]
    assert lines == [f"paper {paper_dir}: 2 file(s) differ from what sitegen wrote "
                     "(table-outliers.tex removed, table-overall.tex changed); run "
                     "`sitegen build --render-only` to write them again"]


def test_a_site_file_edited_corrupted_or_deleted_after_the_render_is_named(tmp_path):
    """A rendered site (the real renderer, on the study store): a hand-edited Methods page (a
    parameter changed in its prose, which no number mark covers), a deleted crop page and a
    truncated figure are each named; a second render that changes nothing (the site kept
    byte for byte, only its stamp renewed) passes."""
    from sitegen.catalog import load_catalog
    from sitegen.render.site import render_site

    config, store = fresh(tmp_path)
    site_dir = config.path("site")
    shutil.rmtree(site_dir)
    render_site(config, store, load_catalog(config.path("catalog")), site_dir)
    render_site(config, store, load_catalog(config.path("catalog")), site_dir)
    assert check(config) == []
    methods = site_dir / "methods.html"
    text = methods.read_text(encoding="utf-8")
    quoted = 'data-param="working_voxel_nm" data-kind="parameter">16<'
    assert quoted in text
    methods.write_text(text.replace(quoted, quoted.replace(">16<", ">12<"), 1), encoding="utf-8")
    crop_page = sorted((site_dir / "crops").glob("*.html"))[0]
    crop_page.unlink()
    figure = sorted((site_dir / "figures").glob("*.svg"))[0]
    figure.write_bytes(figure.read_bytes()[:100])
    lines = [p for p in check(config) if p.startswith(f"site {site_dir}: ")]
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"site {site_dir}: 3 file(s) differ from what sitegen wrote (")
    for name in (f"crops/{crop_page.name} removed", f"figures/{figure.name} changed",
                 "methods.html changed"):
        assert name in lines[0]


def test_the_advice_names_the_configuration_in_use(tmp_path, monkeypatch):
    """With a configuration other than ./sitegen.toml, every command check suggests carries its
    --config (run as written, it would otherwise render the project of ./sitegen.toml), and a
    changed setting is named in that file; with ./sitegen.toml the advice is left as it is."""
    config, store = fresh(tmp_path)
    (store.root / "membrane_topology_per_crop.csv").touch()
    other = dataclasses.replace(config, source=tmp_path / "conf" / "study2.toml")
    lines = ["site /x is stale: its pages, templates, catalog or settings changed since it was "
             "rendered (sitegen.toml [site] changed); run `sitegen build --render-only`",
             "store /r: 1 catalog crop(s) have no row (c1); `sitegen build` analyses them"]
    monkeypatch.chdir(tmp_path)
    assert other.advice(lines) == [
        "site /x is stale: its pages, templates, catalog or settings changed since it was "
        "rendered (study2.toml [site] changed); run `sitegen build --render-only --config "
        "conf/study2.toml`",
        "store /r: 1 catalog crop(s) have no row (c1); `sitegen build --config conf/study2.toml` "
        "analyses them"]
    here = dataclasses.replace(config, source=tmp_path / "sitegen.toml")
    assert here.advice(lines) == lines
    # And check itself: a store touched after the render, advice for this configuration.
    problems = check(other)
    assert any(p.endswith("run `sitegen build --render-only --config conf/study2.toml`")
               for p in problems), problems


def test_a_folder_without_a_store_is_told_what_would_make_one(tmp_path, monkeypatch):
    """No store: `sitegen build` makes one, where there is a project to build; in a folder with
    no sitegen.toml and no catalog that advice would fail too, so the line says where to run
    sitegen instead."""
    from sitegen.config import load_config

    monkeypatch.chdir(tmp_path)
    assert check(load_config(None)) == [
        f"store {tmp_path / 'results'}: no per-crop table (membrane_topology_per_crop.csv), and "
        "no sitegen.toml or catalog to build one from: run sitegen in the project's folder (or "
        "name its file with --config), or start one with `sitegen new`"]
    # A project whose catalog a build would refuse: the line says what the build would say.
    (tmp_path / "sitegen.toml").write_text("")
    (problem,) = check(load_config(tmp_path / "sitegen.toml"))
    assert problem.startswith(
        f"store {tmp_path / 'results'}: no per-crop table (membrane_topology_per_crop.csv), and "
        "the catalog a build would read it from is refused: "
        f"{tmp_path / 'content' / 'crops_demo.csv'}: cannot read the catalog"), problem
    (tmp_path / "sitegen.toml").write_text('[paths]\ncatalog = "crops.csv"\n')
    header = "crop,dataset,tissue,prep,region_group,anatomy,source\n"
    good = "crop1,ds,Liver,Chemical,,a,phantom:sphere?radius_nm=96&margin_nm=32&voxel_nm=16\n"
    (tmp_path / "crops.csv").write_text(header + good + "crop2,ds,Liver,Chemical,,a,\n")
    assert check(load_config(tmp_path / "sitegen.toml")) == [
        f"store {tmp_path / 'results'}: no per-crop table (membrane_topology_per_crop.csv), and "
        "the catalog a build would read it from is refused: "
        f"{tmp_path / 'crops.csv'}: row 3 (crop2): field 'source' is missing (a crop URL, path "
        "or phantom recipe)"]
    (tmp_path / "crops.csv").write_text(header + good)
    assert check(load_config(tmp_path / "sitegen.toml")) == [
        f"store {tmp_path / 'results'}: no per-crop table (membrane_topology_per_crop.csv); run "
        "`sitegen build` first"]


def test_a_stale_output_tells_the_store_s_changes_by_folder():
    """A crop set aside changes every file of its folder: the staleness line tells each folder
    once, with its count and what befell its files, and keeps a lone change's own line."""
    from sitegen.check import _by_folder

    changes = [*(f"crops/c1/{f} removed" for f in ("a.npz", "b.glb", "c.json")),
               "crops/c2/mesh.npz changed", "manifest.json changed",
               "tables/overall.csv changed", "tables/outliers.csv removed", "tables/x.csv changed",
               "suite/a.csv added", "suite/b.csv added"]
    assert _by_folder(changes) == [
        "crops/c1/ removed (3 files)", "crops/c2/mesh.npz changed", "manifest.json changed",
        "tables/ changed (3 files: 2 changed, 1 removed)", "suite/ added (2 files)"]
    assert _by_folder([]) == []

