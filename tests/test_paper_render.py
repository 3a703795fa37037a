"""render_paper on the render-only real study, and the LaTeX compile of the methods section.

The compile tests need TeX (Debian texlive-latex-recommended, -extra, -science, lmodern, latexmk),
which ``scripts/test`` installs; they are not skipped where it is installed, so they run in CI.
The print check reads the PDF's text with ``pdftotext`` (Debian poppler-utils).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from paper_support import SPECIAL_ANATOMY, StoreValues, study_config, study_store
from sitegen.render import latexmk, paper
from sitegen.render.format import fmt, kind_of
from sitegen.render.latexmk import compile_pdf, latex_log_problems
from sitegen.render.paper import (GAP_FLOOR_TEX, NUMBERS_FILE, QUANTITIES_FILE,
                                  SUITE_NUMBERS_FILE, TABLE_FILES, PaperError, read_numbers,
                                  render_paper, table_cells, table_rows, tex_number)
from sitegen.render.quantities import FIGURES, FIGURES_PATH, TABLE_KEYS, collect_quantities
from sitegen.render.stamp import STAMP_FILE
from sitegen.store import Store
from conftest import missing_tool  # noqa: E402

@pytest.fixture
def needs_tex_fixture():
    if shutil.which("latexmk") is None:
        missing_tool("TeX (latexmk) is not installed")


needs_tex = pytest.mark.usefixtures("needs_tex_fixture")


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("paper")
    store = study_store(tmp / "results")
    config = study_config(tmp, store)
    written = render_paper(config, store, config.path("paper"))
    return config, store, written


def test_writes_every_table_numbers_and_the_stamp_last(rendered):
    config, _, written = rendered
    out = config.path("paper")
    assert {p.name for p in written} == {*TABLE_FILES.values(), NUMBERS_FILE, SUITE_NUMBERS_FILE,
                                         QUANTITIES_FILE, STAMP_FILE}
    assert written[-1].name == STAMP_FILE
    for name in TABLE_FILES.values():
        text = (out / name).read_text()
        assert r"\toprule" in text and r"\bottomrule" in text and "S[table-format=" in text


def test_a_store_without_the_suite_renders_without_its_tables(tmp_path):
    from sitegen.render.paper import OPTIONAL_TABLES

    store = study_store(tmp_path / "results", suite=False)
    config = study_config(tmp_path, store)
    out = config.path("paper")
    # The folder held another store's suite tables (a render of a store with the suite): they
    # go, or a manuscript would set that store's numbers beside this store's text.
    optional = {TABLE_FILES[n] for n in OPTIONAL_TABLES} | {SUITE_NUMBERS_FILE}
    out.mkdir(parents=True)
    for name in optional:
        (out / name).write_text("% another store's table\n", encoding="utf-8")
    (out / "notes.tex").write_text("% the author's own file\n", encoding="utf-8")
    written = {p.name for p in render_paper(config, store, out)}
    assert written == {*TABLE_FILES.values(), NUMBERS_FILE, QUANTITIES_FILE, STAMP_FILE} - optional
    assert {p.name for p in out.iterdir()} == written | {"notes.tex"}
    numbers = (out / NUMBERS_FILE).read_text(encoding="utf-8")
    assert "\\SitegenConsilienceTablefalse" in numbers and "\\SitegenSuiteRegionRowsfalse" in numbers
    assert "\\SitegenSuiteNumbersfalse" in numbers


def test_table_cells_are_fmt_of_the_store_and_appear_in_order(rendered):
    config, store, _ = rendered
    values = StoreValues(store)
    cells = table_cells(store)
    for name, rows in cells.items():
        assert len(rows) == len(table_rows(store, name)), name
        tex_rows = _body_rows(config.path("paper") / TABLE_FILES[name])
        assert len(tex_rows) == len(rows)
        for row, tex_row in zip(rows, tex_rows):
            assert len(row) == len(tex_row), (name, row, tex_row)
            for cell, tex in zip(row, tex_row):
                if not cell.is_number:
                    # A label cell's text is its LaTeX source; pylatex starts each row after "%"
                    # and a newline.
                    assert tex.removeprefix("%\n").strip() == cell.text, (name, tex)
                    continue
                if cell.is_number:
                    expected = fmt(values.value(cell.table, "|".join(cell.key), cell.column,
                                                TABLE_KEYS[cell.table]), kind_of(cell.column))
                    assert cell.text == expected
                    # An S column braces what is not a plain number (n/a); a mark (a median
                    # gap at the grid's floor) follows the number, outside what siunitx reads.
                    assert cell.post in ("", GAP_FLOOR_TEX)
                    assert cell.post == "" or cell.column == "gap_p50_nm"
                    assert tex in (expected + cell.post, "{" + expected + "}" + cell.post)


def _body_rows(path):
    """The cells of each body row of a generated tabular (between \\midrule and \\bottomrule),
    or of a longtable (after its head and feet, which end at \\endlastfoot)."""
    text = path.read_text()
    if r"\begin{longtable}" in text:
        body = text.split(r"\endlastfoot%", 1)[1].split(r"\end{longtable}", 1)[0]
    else:
        body = text.split(r"\midrule%", 1)[1].split(r"\bottomrule", 1)[0]
    rows, heading = [], None
    for r in body.split("\\\\"):
        # "\\*" ends a heading line (the suite's measure, across the table): it is the first
        # cell of every row under it, as table_cells gives it. It ends the rows of a measure's
        # block too (but its last), which a page may not break between.
        r = r.strip().removeprefix("*").rstrip("%").strip().removeprefix("%").strip()
        found = re.fullmatch(r"(?:\\addlinespace\[3pt\])?\\multicolumn\{\d+\}\{l\}"
                             r"\{\\textit\{(.*)\}\}", r.removeprefix("%\n").strip(), re.S)
        if found:
            heading = found.group(1)
        elif r:
            rows.append(([heading] if heading is not None else []) + r.split("&"))
    return rows


def test_numbers_tex_defines_every_quantity_as_formatted(rendered):
    config, store, _ = rendered
    macros = read_numbers(config.path("paper") / NUMBERS_FILE)
    suite_macros = read_numbers(config.path("paper") / SUITE_NUMBERS_FILE)
    quantities = collect_quantities(store, config.analysis, config.suite)
    # The two files split the quantities between them: the suite's statistics in their own.
    suite_tables = ("suite_stats_native", "suite_stats_matched", "consilience")
    assert macros == {q.macro: tex_number(q.text) for q in quantities
                      if q.table not in suite_tables}
    assert suite_macros == {q.macro: tex_number(q.text) for q in quantities
                            if q.table in suite_tables}
    # Fourteen per row of each scope's statistics, eight per consilience row.
    rows = sum(len(store.read_table(t)) for t in suite_tables[:2])
    consilience = len(store.read_table("consilience"))
    assert rows > 300 and consilience > 3
    assert len(suite_macros) == 14 * rows + 8 * consilience
    assert "\\SitegenSuiteNumberstrue" in (config.path("paper") / NUMBERS_FILE).read_text()
    # A negative number's sign is a real minus in running text; everything else as formatted.
    negative = [q for q in quantities if q.text.startswith("-")]
    both = {**macros, **suite_macros}
    assert negative and all(both[q.macro] == r"\ensuremath{-}" + q.text[1:] for q in negative)
    # The measurement figures are absent from a render-only store: the text is told so.
    text = (config.path("paper") / NUMBERS_FILE).read_text()
    assert "\\SitegenMeasuredfalse" in text
    assert "\\SitegenEcsHasBmtrue" in text  # the study's configuration: ecs and bm


def _assert_clean_log(pdf, *, left_out: str = ""):
    """No error, no undefined reference, no table running into the margin, and no warning of
    sitegen's, except, where ``left_out`` names a long table, the one that it is left out of a
    text in columns."""
    log = pdf.with_suffix(".log").read_text(errors="replace")
    if left_out:
        warning = (f"Package sitegen Warning: {left_out} is left out here: a longtable cannot be "
                   "set in two columns.")
        assert warning in log
        log = log.replace(warning, "")
    assert "Undefined control sequence" not in log
    assert not [line for line in log.splitlines() if line.startswith("! ")]
    assert latex_log_problems(log) == []
    # A table wider than the text: the adjustbox tables shrink to fit, the longtable cannot.
    assert "in alignment" not in " ".join(l for l in log.splitlines() if l.startswith("Overfull"))
    # Nor does a text wide enough for the suite's table get sitegen's warning that it is not.
    assert "Package sitegen Warning" not in log


def _pdf_words(pdf) -> str:
    """The PDF's text with all whitespace removed (lines wrap anywhere)."""
    if shutil.which("pdftotext") is None:
        pytest.fail("pdftotext missing: install Debian poppler-utils (scripts/test's apt list)")
    # -raw: the words in the order they were typeset, so that two columns do not interleave.
    text = subprocess.run(["pdftotext", "-raw", "-enc", "UTF-8", str(pdf), "-"],
                          capture_output=True, text=True, check=True).stdout
    return re.sub(r"\s+", "", text)


def _has_words(words: str, phrase: str) -> bool:
    """Whether ``phrase`` (whitespace removed, as :func:`_pdf_words` gives the PDF) is in
    ``words`` however TeX hyphenated it at a line's end ("permuta-tion")."""
    return re.search("-?".join(re.escape(c) for c in phrase), words) is not None


@needs_tex
def test_methods_compile_on_the_study(rendered):
    config, _, _ = rendered
    pdf = compile_pdf(config.path("paper"))
    assert pdf.is_file() and pdf.stat().st_size > 0
    _assert_clean_log(pdf)
    # The study store holds the published rows: the text says they are imported, not measured
    # here, and says nothing of phantoms.
    words = _pdf_words(pdf)
    assert "Theper-cropvaluesof55cropsarethestudy'spublishedones,imported" in words.replace("’", "'")
    assert "syntheticphantoms" not in words
    # The study's configuration counts basement membrane as ECS, and the text says so.
    assert "togetherwiththebasementmembranewhereitisannotated,whichthestudycountedasECS" in words
    # The study has liver crops of both preparations: the statistics paragraph quotes them.
    assert "Inliver,forexample,themedian|H|is" in words
    # Its suite rows are the study's too: their densities have the study's denominator.
    assert "thedensitiesofthecropsimportedherearethestudy'sown" in words.replace("’", "'")
    # Region groups qualify for the suite's table: it is placed, and the text refers to it.
    assert "\\SitegenSuiteRegionRowstrue" in (config.path("paper") / NUMBERS_FILE).read_text()
    assert re.search(r"permutationp-value\(seeTable\d+\)", words)
    assert "Thewidermetricsuiteperregiongroupwithatleast" in words.replace("’", "'")
    assert "Theanalysiscovers55crops" in words
    # How many tissue-preparation groups were cut from one volume each, counted here from the
    # study's crop manifest (reference/ecs-analysis): all but Cortex Rapid HPF (two volumes).
    import pandas as pd

    from paper_support import STUDY_CATALOG

    manifest = pd.read_csv(STUDY_CATALOG.parents[1] / "reference" / "ecs-analysis"
                           / "dataset_crop_manifest.csv")
    study = pd.read_csv(STUDY_CATALOG)[["crop", "tissue", "prep"]].merge(manifest[["crop", "dataset"]])
    volumes = study.groupby(["tissue", "prep"])["dataset"].nunique()
    assert len(study) == 55 and len(volumes) == 8 and (volumes == 1).sum() == 7
    assert (f"thecropsof{(volumes == 1).sum()}ofthe{len(volumes)}tissue-preparationgroupseach"
            "comefromasingleFIB-SEMvolume") in words
    # Its software paragraph names the sitegen that computed the tables, and no analysis code:
    # the per-crop values are imported.
    from sitegen import __version__

    assert f"Thetablesandstatisticswerecomputedwithsitegen{__version__}.Arrays" in words
    # Its region groups name the kidney's tubules, so the region-matched caption spells them out.
    assert "PCTandDCT:theproximalandthedistalconvolutedtubuleofthekidney." in words
    # And it names the region groups it leaves out, those imaged with one preparation only, as
    # the site's Results do: counted here from the study's catalog (Kidney's PCT base and brush
    # border and Liver's Space of Disse, all Chemical).
    grouped = pd.read_csv(STUDY_CATALOG).dropna(subset=["region_group"])
    preps = grouped.groupby(["tissue", "region_group"])["prep"].agg(["nunique", "first", "size"])
    lone = preps[preps["nunique"] == 1]
    assert len(lone) == 3, lone
    named = [f"{t}{g}({n}{p}crop{'' if n == 1 else 's'})".replace(" ", "")
             for (t, g), p, n in zip(lone.index, lone["first"], lone["size"])]
    assert _has_words(words, "Notinthistable,becausetheircropsareofonepreparationonly:"
                      + ",".join(named[:-1]) + "and" + named[-1] + "."), named
    # The wrapper's supplement: the per-crop longtable, a row per crop of the store, over two
    # pages (its header repeated under "Table N, continued").
    assert "Membranetopologyofeverycrop,thevaluestheothertablessummarise" in words
    store_crops = list(rendered[1].read_per_crop()["crop"])
    assert len(store_crops) == 55 and all(crop in words for crop in store_crops)
    assert re.search(r"Table\d+,continued", words)
    # The text is wide enough for the mean-curvature display's one line (its narrow form is
    # for a column: test_a_manuscript_in_multicols_...).
    assert "(cotαij+cotβij)(vi−vj)," in words and "wij=" not in words
    # Table numbers print as the site prints them: siunitx must not group digits (0.002 63).
    text = subprocess.run(["pdftotext", "-layout", str(pdf), "-"], capture_output=True, text=True,
                          check=True).stdout
    assert re.search(r"\b0\.00\d{3}\b", text)
    # (A grouped number ends its column; two adjacent flush-right cells read "0.143 1.00".)
    assert not re.search(r"\b\d\.\d{3} \d{1,3}(?![\d.])", text)
    # The suite's table breaks only between its measures' blocks: every page it continues on
    # opens, under its repeated header, with a measure's heading, never with a region group's
    # row whose measure is named only on the page before.
    number = re.search(r"Table (\d+): The wider metric suite per region group", text).group(1)
    # (Each row's first cell is its measure's heading, the second its region group.)
    groups = {row[1] for row in _body_rows(config.path("paper") / "table-suite-region.tex")}
    continued = [page for page in text.split("\f") if f"Table {number}, continued" in page]
    assert continued and groups >= {"Hepatocyte lateral", "Bile canaliculus"}
    for page in continued:
        lines = [line.strip() for line in page.splitlines() if line.strip()]
        first = lines[next(i for i, line in enumerate(lines) if line.startswith("region group")) + 1]
        assert not any(first.startswith(group) for group in groups), first


@needs_tex
def test_methods_compile_with_measurement_figures(tmp_path):
    # The \ifSitegenMeasured branch quotes every figure macro; it must compile too.
    store = study_store(tmp_path / "results")
    figures = {f.key: (12 if f.kind == "count" else 0.25) for f in FIGURES}
    store.update_manifest(key=FIGURES_PATH[0], entry={FIGURES_PATH[1]: figures})
    config = study_config(tmp_path, store)
    render_paper(config, store, config.path("paper"))
    assert "\\SitegenMeasuredtrue" in (config.path("paper") / NUMBERS_FILE).read_text()
    _assert_clean_log(compile_pdf(config.path("paper")))


@needs_tex
def test_cells_the_catalog_named_are_listed_in_the_compiled_methods(tmp_path):
    """Where the catalog named the analysed cell of some crops (their manifest records of the
    source hold a cell_id), the methods' cell choice lists them, and the text compiles; a crop
    name's underscore is escaped there."""
    def underscore(per_crop):
        per_crop.loc[per_crop.index[0], "crop"] = "crop_x1"
        return per_crop

    store = study_store(tmp_path / "results", edit=underscore)
    crops = list(store.read_per_crop()["crop"])[:2]
    assert crops[0] == "crop_x1"
    for crop, cell in zip(crops, (7, 12)):
        store.update_manifest(crop=crop, entry={"source": {"source": "x", "cell_id": cell}})
    config = study_config(tmp_path, store)
    render_paper(config, store, config.path("paper"))
    numbers = (config.path("paper") / NUMBERS_FILE).read_text()
    assert "\\SitegenNamedCellstrue" in numbers
    assert (f"\\providecommand{{\\SitegenNamedCells}}{{crop\\_x1 (cell~7) \\SitegenAnd{{}} "
            f"{crops[1]} (cell~12)}}") in numbers
    pdf = compile_pdf(config.path("paper"))
    _assert_clean_log(pdf)
    assert _has_words(_pdf_words(pdf), f"For{crops[0]}(cell7)and{crops[1]}(cell12)the"
                                        "cropcatalognamesthecelltoanalyseinstead.")


@needs_tex
def test_catalog_specials_compile_and_print_as_written(tmp_path):
    store = study_store(tmp_path / "results")
    candidate = store.read_table("outliers")["crop"].iloc[0]

    def special(per_crop):
        per_crop.loc[per_crop["crop"] == candidate, "anatomy"] = SPECIAL_ANATOMY
        return per_crop

    store = study_store(tmp_path / "results", edit=special)
    config = study_config(tmp_path, store)
    render_paper(config, store, config.path("paper"))
    pdf = compile_pdf(config.path("paper"))
    _assert_clean_log(pdf)
    # The anatomy column wraps, so compare with all whitespace removed.
    assert re.sub(r"\s+", "", SPECIAL_ANATOMY) in _pdf_words(pdf)


def test_the_outlier_table_has_an_anatomy_column_only_where_it_says_more(tmp_path):
    """In the study's catalog every flagged crop's anatomy is its region group's name: the
    paper's outlier table then leaves the column out (it repeated the one beside it, in a table
    shrunk to fit). A flagged crop whose anatomy says more brings the column back."""
    def header(store):
        config = study_config(tmp_path / store.root.name, store)
        render_paper(config, store, config.path("paper"))
        table = (config.path("paper") / TABLE_FILES["outliers"]).read_text(encoding="utf-8")
        return next(line for line in table.splitlines() if line.startswith("crop&"))

    store = study_store(tmp_path / "results")
    flagged = store.read_table("outliers")["crop"]
    rows = store.read_per_crop().set_index("crop").loc[flagged]
    assert len(flagged) and (rows["anatomy"] == rows["region_group"]).all()
    assert header(store).startswith("crop&tissue&region group&prep&flagged on&{crop}&")

    def more(per_crop):
        per_crop.loc[per_crop["crop"] == flagged.iloc[0], "anatomy"] = "Hepatocyte, near a sinusoid"
        return per_crop

    assert header(study_store(tmp_path / "edited", edit=more)).startswith(
        "crop&tissue&region group&prep&anatomy&flagged on&{crop}&")


def test_compile_says_clearly_when_latexmk_is_missing(rendered, monkeypatch):
    config, _, _ = rendered
    monkeypatch.setattr(latexmk.shutil, "which", lambda name: None)
    with pytest.raises(PaperError, match="latexmk not found.*apt-get install"):
        compile_pdf(config.path("paper"))


def test_compile_reports_the_latex_error(rendered, tmp_path):
    config, _, _ = rendered
    if shutil.which("latexmk") is None:
        missing_tool("TeX (latexmk) is not installed")
    broken = tmp_path / "generated"
    shutil.copytree(config.path("paper"), broken)
    numbers = broken / NUMBERS_FILE
    # Drop one macro the methods text quotes: the compile must fail and say which.
    numbers.write_text("\n".join(line for line in numbers.read_text().splitlines()
                                 if not line.startswith(r"\newcommand{\NCrops}")))
    with pytest.raises(PaperError, match="Undefined control sequence"):
        compile_pdf(broken, paper_dir=latexmk.PAPER_DIR)


@needs_tex
@pytest.mark.slow
def test_methods_compile_on_a_small_demo_store(tmp_path):
    # A demo store analysed here from two phantom crops of the demo catalog (one Liver crop per
    # prep: the methods text quotes the Liver medians). Its tables are sparse (one matched region
    # group, no group large enough for the outlier screen, so an empty outliers table), which is
    # the case the study's full tables never exercise.
    from sitegen.build import aggregate, analyse_stale
    from sitegen.catalog import load_catalog
    from sitegen.config import parse_config
    from sitegen.store import Store

    from paper_support import ROOT

    config = parse_config({"paths": {"results": str(tmp_path / "results"),
                                     "paper": str(tmp_path / "generated"),
                                     "catalog": str(ROOT / "content" / "crops_demo.csv"),
                                     "phantom_cache": str(tmp_path / "phantoms")}},
                          root=tmp_path, where="demo test config")
    catalog = load_catalog(config.path("catalog"))
    entries = [next(e for e in catalog if e.tissue == "Liver" and e.prep == prep and e.region_group)
               for prep in ("Chemical", "Rapid HPF")]
    store = Store(config.path("results"))
    outcomes = analyse_stale(config, catalog, entries, store)
    assert all(o.ok for o in outcomes), outcomes
    aggregate(store)
    assert store.read_table("outliers").empty
    render_paper(config, store, config.path("paper"))
    # One crop a side: no region group qualifies for the wider suite's table, which is then not
    # placed, and the text points to the companion site instead of printing "Table ??" (the
    # log check below fails on an undefined reference).
    assert "\\SitegenSuiteRegionRowsfalse" in (config.path("paper") / NUMBERS_FILE).read_text()
    pdf = compile_pdf(config.path("paper"))
    _assert_clean_log(pdf)
    words = _pdf_words(pdf)
    # Both crops are phantoms: the text says so, in bold, where it names the data.
    assert "Inthisbuild,2ofthe2cropsaresyntheticphantoms" in words and "theirnumbers" in words
    # They were analysed here: the software paragraph names the analysis code's versions.
    from sitegen import __version__
    from sitegen.freshness import code_version, suite_code_version

    assert _has_words(words, f"computedwithsitegen{__version__},andtheper-cropvaluesitmeasured"
                             f"bytheanalysiscode{code_version()}(thewidersuite’s:"
                             f"{suite_code_version()}),aversionandahashofitssourcefiles.")
    assert "Theanalysiscovers2crops" in words
    # Two liver crops: no kidney tubule to spell out.
    assert "\\SitegenTubuleGroupsfalse" in (config.path("paper") / NUMBERS_FILE).read_text()
    assert "PCTandDCT" not in words
    assert _has_words(words, "exactpermutationp-value(seethecompanionsite)")
    assert "??" not in words
    assert "Thewidermetricsuiteperregiongroupwithatleast" not in words.replace("’", "'")
    # The suite's table file is then a captionless tabular saying so (render_paper's empty
    # branch), which must not sit in the running text either.
    assert "No rows: no group qualifies." in (config.path("paper") / TABLE_FILES[
        "suite_stats_matched"]).read_text(encoding="utf-8")
    assert "Norows:nogroupqualifies" not in words
    # One phantom of the two (numbers.tex as a store of one phantom and one measured crop
    # writes it): singular verb and pronoun.
    numbers = config.path("paper") / NUMBERS_FILE
    text = numbers.read_text()
    assert "\\newcommand{\\NCropsSynthetic}{2}" in text
    numbers.write_text(text.replace("\\newcommand{\\NCropsSynthetic}{2}",
                                    "\\newcommand{\\NCropsSynthetic}{1}"))
    words = _pdf_words(compile_pdf(config.path("paper")))
    assert "Inthisbuild,1ofthe2cropsisasyntheticphantom" in words and "itsnumbers" in words


def test_an_undefined_reference_is_a_problem_of_the_log():
    """latexmk exits 0 on a reference left undefined, and the PDF prints "??": the log check
    names it, as it names errors."""
    log = ("LaTeX Warning: Reference `tab:mt-suite-region' on page 4 undefined on input line 322.\n"
           "LaTeX Warning: Citation `nosuch' on page 2 undefined on input line 10.\n"
           "LaTeX Warning: There were undefined references.\n"
           "LaTeX Warning: Label(s) may have changed. Rerun to get cross-references right.\n")
    problems = latex_log_problems(log)
    assert len(problems) == 2
    assert "tab:mt-suite-region" in problems[0] and "nosuch" in problems[1]


def test_every_reference_of_the_methods_section_is_cited():
    """A bibliography entry that the text never cites is a dangling reference in the manuscript."""
    from paper_support import ROOT

    tex = (ROOT / "paper" / "methods_membrane_topology.tex").read_text(encoding="utf-8")
    keys = re.findall(r"\\bibitem\{([^}]+)\}", tex)
    # The suite table's caption comes with the generated table, and cites from the same list.
    cites = tex + "".join(paper.LONG_TABLE_CAPTIONS.values())
    cited = {k.strip() for group in re.findall(r"\\cite\{([^}]+)\}", cites) for k in group.split(",")}
    assert len(keys) >= 10
    assert [k for k in keys if k not in cited] == []
    assert sorted(cited - set(keys)) == []


@needs_tex
def test_an_empty_outlier_table_says_what_was_screened_and_compiles(tmp_path):
    # With no candidate the paper's outlier table was headers over nothing, while the site said
    # how many groups were screened. Every crop's |H| and |d| set to its group's median: no
    # crop departs from it, so none is flagged, and the table says so in the PDF.
    from sitegen.stats import METRICS

    def no_outliers(per_crop):
        for col in (METRICS["H"], METRICS["d"]):
            per_crop[col] = per_crop.groupby(["tissue", "region_group", "prep"])[col].transform("median")
        return per_crop

    store = study_store(tmp_path / "results", edit=no_outliers)
    assert store.read_table("outliers").empty
    config = study_config(tmp_path, store)
    render_paper(config, store, config.path("paper"))
    table = (config.path("paper") / TABLE_FILES["outliers"]).read_text()
    assert r"\emph{No crop flagged: " in table
    # No anatomy says more than its region group when no crop is flagged: no anatomy column.
    header = next(line for line in table.splitlines() if line.startswith("crop&"))
    assert header.startswith("crop&tissue&region group&prep&flagged on&{crop}&") and "anatomy" not in header
    pdf = compile_pdf(config.path("paper"))
    _assert_clean_log(pdf)
    assert "Nocropflagged:" in _pdf_words(pdf)
    assert "within0.60\u20131.70timesitsgroupmedian" in _pdf_words(pdf)   # a range: an en dash


def _manuscript(tmp_path):
    """The study's paper files rendered, and a manuscript folder holding a copy of the methods
    section: (config, manuscript folder, the section's text)."""
    from sitegen.render.latexmk import PAPER_DIR

    store = study_store(tmp_path / "results")
    config = study_config(tmp_path, store)
    render_paper(config, store, config.path("paper"))
    manuscript = tmp_path / "manuscript"
    manuscript.mkdir()
    methods = (PAPER_DIR / "methods_membrane_topology.tex").read_text(encoding="utf-8")
    (manuscript / "methods_membrane_topology.tex").write_text(methods, encoding="utf-8")
    return config, manuscript, methods


def _wrapper() -> str:
    """The text of the paper's own wrapper document, which a test edits into a manuscript."""
    from sitegen.render.latexmk import PAPER_DIR

    return (PAPER_DIR / "wrapper.tex").read_text(encoding="utf-8")


def _before_input(wrapper: str, text: str) -> str:
    """The wrapper with ``text`` put where the methods section is input (``text`` ends with the
    \\input itself)."""
    assert r"\input{methods_membrane_topology}" in wrapper
    return wrapper.replace(r"\input{methods_membrane_topology}", text)


def _compile_manuscript(config, manuscript, wrapper: str, *, left_out: str = ""):
    """Write ``wrapper`` into the manuscript folder, compile it with the generated files, check
    that its log is clean (``left_out``: see _assert_clean_log), and return the PDF's path."""
    (manuscript / "wrapper.tex").write_text(wrapper, encoding="utf-8")
    pdf = compile_pdf(config.path("paper"), paper_dir=manuscript)
    _assert_clean_log(pdf, left_out=left_out)
    return pdf


#: The wrapper's supplement: the per-crop table after the methods section.
_PER_CROP_INPUT = ("\\clearpage\n{\\footnotesize\\setlength{\\tabcolsep}{3pt}"
                   "\\input{\\SitegenGenerated table-per-crop}}\n")


def _without_per_crop(wrapper: str) -> str:
    """The wrapper as a manuscript without its supplement, the per-crop table."""
    assert _PER_CROP_INPUT in wrapper
    return wrapper.replace(_PER_CROP_INPUT, "")


@needs_tex
def test_a_manuscript_with_its_own_bibliography_can_drop_the_sections(tmp_path):
    """\\SitegenNoBibliography before the \\input leaves out the section's thebibliography; the
    manuscript's own provides the keys, and the document compiles cleanly with one list."""
    config, manuscript, methods = _manuscript(tmp_path)
    keys = re.findall(r"\\bibitem\{([^}]+)\}", methods)
    assert "newcombe2006" in keys
    own = "\n".join(rf"\bibitem{{{k}}} Entry {k} of the manuscript's own list." for k in keys)
    pdf = _compile_manuscript(config, manuscript, _before_input(
        _wrapper(),
        "\\newcommand{\\SitegenNoBibliography}{}\n\\input{methods_membrane_topology}\n"
        f"\\begin{{thebibliography}}{{99}}\n{own}\n\\end{{thebibliography}}"))
    words = _pdf_words(pdf)
    assert "Entrynewcombe2006ofthemanuscript" in words
    assert "Newcombe,Confidenceintervals" not in words  # the section's own list is gone


def _bibitems(methods: str) -> dict[str, str]:
    """The section's thebibliography: key -> the entry's text."""
    body = methods[methods.index(r"\begin{thebibliography}"):methods.index(r"\end{thebibliography}")]
    parts = re.split(r"\\bibitem\{([^}]+)\}", body)[1:]
    return dict(zip(parts[::2], parts[1::2]))


def _bib_entries(bib: str) -> dict[str, str]:
    """A .bib file: key -> the entry's fields' text."""
    parts = re.split(r"^@\w+\{([^,]+),", bib, flags=re.M)[1:]
    return dict(zip(parts[::2], parts[1::2]))


def test_the_bibtex_file_holds_the_sections_references():
    """paper/methods_membrane_topology.bib, for a manuscript with its own bibliography, has the
    same keys as the section's thebibliography and, entry by entry, the same DOI, year and
    authors' surnames (read from each list independently)."""
    from sitegen.render.latexmk import PAPER_DIR

    items = _bibitems((PAPER_DIR / "methods_membrane_topology.tex").read_text(encoding="utf-8"))
    entries = _bib_entries((PAPER_DIR / "methods_membrane_topology.bib").read_text(encoding="utf-8"))
    assert len(items) >= 19 and sorted(items) == sorted(entries)
    for key, item in items.items():
        entry = entries[key]
        doi = re.search(r"doi\.org/([^}]+)\}", item)
        field = re.search(r"doi\s*=\s*\{([^}]+)\}", entry)
        assert (doi and doi.group(1)) == (field and field.group(1)), key
        years = re.findall(r"\b(19\d\d|20\d\d)\b", item.split("doi")[0])
        year = re.search(r"year\s*=\s*\{(\d{4})\}", entry)
        assert (years[-1] if years else None) == (year and year.group(1)), key
        authors = re.search(r"author\s*=\s*\{(.+?)\},\n", entry, flags=re.S).group(1)
        surnames = [a.split(",")[0].strip("{} ") for a in authors.split(" and ") if a != "others"]
        for surname in surnames:
            assert surname.replace("{\\\"o}", '\\"o') in item, (key, surname)


@needs_tex
def test_a_manuscript_can_cite_the_sections_references_from_the_bibtex_file(tmp_path):
    """\\SitegenNoBibliography and the .bib in the manuscript's \\bibliography: BibTeX resolves
    every citation of the section (latexmk runs it), and the log is clean."""
    from sitegen.render.latexmk import PAPER_DIR

    config, manuscript, _ = _manuscript(tmp_path)
    shutil.copy(PAPER_DIR / "methods_membrane_topology.bib", manuscript)
    pdf = _compile_manuscript(config, manuscript, _before_input(
        _wrapper(),
        "\\newcommand{\\SitegenNoBibliography}{}\n\\input{methods_membrane_topology}\n"
        "\\bibliographystyle{plain}\\bibliography{methods_membrane_topology}"))
    words = _pdf_words(pdf)
    assert "Newcombe.Confidenceintervals" in words or "R.G.Newcombe.Confidence" in words, words[-3000:]


@needs_tex
def test_the_section_drops_into_a_plain_article(tmp_path):
    """A manuscript of the plain article class (its default 10 pt and margins, far narrower than
    the wrapper's), with labels of its own named as the section's once were: the section's labels
    (all mt-) clash with none, and with \\SitegenNoSuiteTable the suite's longtable, too wide
    for this text, is left out and the text points to the companion site instead. The log has
    no overfull table, no multiply defined or undefined label."""
    config, manuscript, _ = _manuscript(tmp_path)
    wrapper = _wrapper()
    assert r"\usepackage[margin=2cm]{geometry}" in wrapper
    assert r"\documentclass[11pt]{article}" in wrapper
    pdf = _compile_manuscript(config, manuscript, _before_input(
        _without_per_crop(wrapper).replace(r"\usepackage[margin=2cm]{geometry}", "").replace(
            r"\documentclass[11pt]{article}", r"\documentclass{article}"),
        "\\section{Our own}\\label{sec:membrane-topology}\n"
        "\\begin{table}[h]\\caption{Ours}\\label{tab:overall}\\end{table}\n"
        "Ours: Table~\\ref{tab:overall}; the section's: Table~\\ref{tab:mt-overall}.\n"
        "\\newcommand{\\SitegenNoSuiteTable}{}\n\\input{methods_membrane_topology}"))
    log = pdf.with_suffix(".log").read_text(errors="replace")
    assert "multiply defined" not in log and "undefined" not in log.lower().replace(
        "undefined control", "")
    # Nothing runs into the margin, the section's title included (its old wording, "...of the
    # ECS-facing cell surface", found no break at \Large in this class: 2.9 pt over).
    assert "Overfull" not in log
    words = _pdf_words(pdf)
    assert _has_words(words, "exactpermutationp-value(seethecompanionsite)")
    assert "Table1" in words and "Table2" in words


def _overall_numbers(config) -> list[str]:
    """The plain numbers of the generated overall table, as the formatter wrote them."""
    cells = [c.strip() for row in _body_rows(config.path("paper") / TABLE_FILES["overall"])
             for c in row]
    return [c for c in cells if re.fullmatch(r"\d+\.\d+", c)]


@needs_tex
def test_a_two_column_manuscript_with_its_own_siunitx_settings_prints_the_tables_as_generated(
        tmp_path):
    """A manuscript in two columns, whose \\sisetup rounds to one figure, groups digits and
    writes a decimal comma, and whose Methods heading holds the section one level down: the
    generated tables still print every number as the formatter wrote it (the S columns lock
    their options; round-mode=figures once printed 165.7 as 170), the tables span both columns,
    the suite's longtable (which LaTeX cannot set in two columns) is left to the companion site
    without being asked, the section is a subsection, and a negative macro in running text
    prints a real minus sign (U+2212), not a hyphen."""
    from sitegen.render.latexmk import PAPER_DIR

    config, manuscript, _ = _manuscript(tmp_path)
    macros = read_numbers(config.path("paper") / NUMBERS_FILE)
    negative = next(name for name, text in sorted(macros.items())
                    if text.startswith(r"\ensuremath{-}") and "CliffsDelta" in name)
    wrapper = _wrapper().replace(r"\documentclass[11pt]{article}",
                                 r"\documentclass[twocolumn]{article}")
    wrapper = wrapper.replace(r"\usepackage[hidelinks]{hyperref}",
                              r"\usepackage[hidelinks]{hyperref}\usepackage{etoolbox}" "\n"
                              r"\sisetup{round-mode=figures,round-precision=1,group-digits=all,"
                              r"group-minimum-digits=4,output-decimal-marker={,}}")
    pdf = _compile_manuscript(config, manuscript, _before_input(
        wrapper,
        "\\section{Methods}\nWe quote one effect: $\\delta$ was \\" + negative + "{} here.\n"
        "The suite's table: \\SitegenSuiteTable.\n"
        "\\AtBeginEnvironment{table*}{\\typeout{SITEGEN-WIDE}}\n"
        "\\newcommand{\\SitegenSection}{\\subsection}\n"
        "\\newcommand{\\SitegenSubsection}{\\subsubsection}\n"
        "\\input{methods_membrane_topology}"), left_out="the per-crop table")
    text = subprocess.run(["pdftotext", "-enc", "UTF-8", str(pdf), "-"], capture_output=True,
                          text=True, check=True).stdout
    printed = set(re.findall(r"\d+\.\d+", text))
    numbers = _overall_numbers(config)
    assert numbers and [n for n in numbers if n not in printed] == []
    words = _pdf_words(pdf)
    value = macros[negative].replace(r"\ensuremath{-}", "")
    assert f"was\u2212{value}here" in words
    # The longtable is left out (LaTeX stops on one in two columns), and the text points to the
    # site instead.
    assert _has_words(words, "exactpermutationp-value(seethecompanionsite)")
    assert "Thewidermetricsuiteperregiongroup" not in words.replace("’", "'")
    # The wrapper's supplement, the per-crop longtable, is left out as well, and says so (the
    # log check above): neither its caption nor a crop's row prints.
    assert "Membranetopologyofeverycrop" not in words and "crop1033" not in words
    # ... and so does a reference before the section (it was undefined there).
    assert "Thesuite\u2019stable:thecompanionsite." in words
    # Every table of the section is a float across both columns (table*).
    log = pdf.with_suffix(".log").read_text(errors="replace")
    assert log.count("SITEGEN-WIDE") == (PAPER_DIR / "methods_membrane_topology.tex").read_text(
        encoding="utf-8").count(r"\begin{SitegenTable}")
    aux = pdf.with_suffix(".aux").read_text(errors="replace")
    assert re.search(r"\\contentsline \{subsection\}\{\\numberline \{1\.1\}Membrane topology", aux)
    assert r"\contentsline {section}{\numberline {2}Membrane" not in aux


@needs_tex
def test_the_suite_longtable_continues_in_the_manuscript_language(tmp_path):
    """The longtable's continuation lines use \\tablename and the two words' macros, so that a
    manuscript in German reads 'Tabelle 7, Fortsetzung', not 'Table 7, continued'; a list of
    numbers (the roughness scales) takes its 'and' from \\SitegenAnd."""
    config, manuscript, _ = _manuscript(tmp_path)
    scales = read_numbers(config.path("paper") / NUMBERS_FILE)["SuiteRoughnessScalesNm"]
    assert scales == r"30, 60 \SitegenAnd{} 120"
    pdf = _compile_manuscript(config, manuscript, _before_input(
        _wrapper(),
        "\\renewcommand{\\SitegenAnd}{und}\n"
        "\\renewcommand{\\tablename}{Tabelle}\n"
        "\\newcommand{\\SitegenContinued}{Fortsetzung}\n"
        "\\newcommand{\\SitegenContinuedNext}{weiter auf der n\\\"achsten Seite}\n"
        "\\input{methods_membrane_topology}"))
    words = _pdf_words(pdf)
    assert re.search(r"Tabelle\d+,Fortsetzung", words)
    assert "weiteraufdernächstenSeite" in words
    assert "continued" not in words
    assert "Gaussianof30,60und120nm" in words


def test_the_paper_readme_lists_every_citation_key_a_manuscript_must_provide():
    """A manuscript with its own bibliography provides the section's keys: the README's list is
    the section's \\bibitem keys, no more, no fewer."""
    from sitegen.render.latexmk import PAPER_DIR

    methods = (PAPER_DIR / "methods_membrane_topology.tex").read_text(encoding="utf-8")
    readme = (PAPER_DIR / "README.md").read_text(encoding="utf-8")
    listed = readme.split("provides the section's citation keys in its", 1)[1].split("\n\n", 1)[0]
    assert set(re.findall(r"`([a-z0-9]+)`", listed)) == set(re.findall(r"\\bibitem\{([^}]+)\}",
                                                                       methods))


def test_generated_files_carry_the_stores_name_not_the_authors_path(rendered):
    """The generated .tex files travel with a manuscript (to a journal, to arXiv): their header
    names the store's folder, never the path of the machine that wrote them."""
    config, store, _ = rendered
    path = str(store.root.resolve())
    written = sorted(config.path("paper").glob("*.tex"))
    from sitegen.render.paper import OPTIONAL_TABLES

    assert len(written) > len(TABLE_FILES) - len(OPTIONAL_TABLES), written   # tables, numbers
    for tex in written:
        text = tex.read_text(encoding="utf-8")
        assert path not in text, tex.name
        assert f"results store '{store.root.resolve().name}'" in text.splitlines()[0]


def test_the_header_tells_two_stores_of_one_project_apart(tmp_path):
    """Two stores of one project (the demo's results/, the study's study/results/) are named by
    their path within it (the project: the nearest folder at or above the configuration's that
    holds .git or sitegen.toml, else the configuration's folder), so two generated folders say
    which store wrote them; a store outside the project, by its folder's name alone (no path of
    the author's machine)."""
    from paper_support import study_config as config_for

    home = tmp_path / "home" / "me"
    project = home / "project"
    content = project / "content"        # a configuration kept in a subfolder, as the study's
    loose = home / "notes" / "content"   # ... in a folder of no project
    (project / ".git").mkdir(parents=True)
    for config_root, where, name in (
            (project, project / "results", "results"),
            (project, project / "study" / "results", "study/results"),
            (content, project / "study" / "results", "study/results"),
            (content, content / "results", "results"),
            (project, home / "elsewhere" / "store", "store"),
            # A store beside the project is outside it: not 'Dropbox/grant/results'.
            (project, home / "Dropbox" / "grant" / "results", "results"),
            (loose, home / "notes" / "study" / "results", "results"),
            (loose, loose / "results", "results")):
        store = Store(where)
        header = paper._header_comment(config_for(config_root, store), store).splitlines()[0]
        assert header == f"% Generated by `sitegen paper` from the results store '{name}'.", header


@needs_tex
def test_a_text_too_narrow_for_the_suite_table_gets_a_warning_that_says_what_to_do(tmp_path):
    """The suite's longtable measures itself where it is set: at 425 pt of text in the wrapper's
    11 pt it overflows (the study's is 440 pt wide there), and the log holds sitegen's warning
    with the table's width and the text's, naming \\SitegenNoSuiteTable, not only an overfull
    box. In a 10 pt document its fonts are smaller (410 pt), and at 440 pt, where the per-crop
    table (427 pt) fits too, it fits: no warning, no overfull table (a fixed threshold once
    warned there)."""
    config, manuscript, _ = _manuscript(tmp_path)
    wrapper = _wrapper()
    assert r"\usepackage[margin=2cm]{geometry}" in wrapper
    (manuscript / "wrapper.tex").write_text(wrapper.replace(
        r"\usepackage[margin=2cm]{geometry}", r"\usepackage[textwidth=425pt]{geometry}"),
        encoding="utf-8")
    pdf = compile_pdf(config.path("paper"), paper_dir=manuscript)
    # TeX folds log lines at 79 characters, so the two are compared without their spaces.
    log = "".join(pdf.with_suffix(".log").read_text(errors="replace").split())
    found = re.search(r"PackagesitegenWarning:thewidersuite'stableperregiongroupis"
                      r"(\d+\.\d+)ptwide,andthetext425\.0pt:itrunsintothemargin\.", log)
    assert found, "no width warning"
    assert 425 < float(found.group(1)) < 480
    assert "define\\SitegenNoSuiteTablebeforeits\\input" in log
    # Unfolded (a fold adds no character), the message reads as a sentence: the width is
    # followed by a space (a \\space right after \\wd0 ended the box number and was eaten).
    unfolded = "".join(pdf.with_suffix(".log").read_text(errors="replace").splitlines())
    assert f"is {found.group(1)}pt wide, and the text 425.0pt: it runs into the margin." in unfolded
    # The same table in a 10 pt document at 440 pt of text: it fits.
    wrapper = wrapper.replace(r"\documentclass[11pt]{article}", r"\documentclass[10pt]{article}")
    assert r"\documentclass[10pt]{article}" in wrapper
    _compile_manuscript(config, manuscript, wrapper.replace(
        r"\usepackage[margin=2cm]{geometry}", r"\usepackage[textwidth=440pt]{geometry}"))


@needs_tex
def test_a_calibrated_build_says_so_and_widens_its_trim_in_the_section(tmp_path):
    """With the calibrated protrusion count the section says the band of the curvature and
    protrusion trim grows with it, and compiles cleanly; the published build's text has no such
    clause."""
    store = study_store(tmp_path / "results")
    words = {}
    for rule in ("published", "calibrated"):
        config = study_config(tmp_path / rule, store, analysis={"protrusion_iterations": rule})
        render_paper(config, store, config.path("paper"))
        pdf = compile_pdf(config.path("paper"))
        _assert_clean_log(pdf)
        words[rule] = _pdf_words(pdf)
    clause = "withthecalibratedcounttheband"
    assert clause in words["calibrated"] and clause not in words["published"]


@needs_tex
@pytest.mark.parametrize("engine,fonts", [("pdflatex", "wrapper"), ("lualatex", "wrapper"),
                                          ("xelatex", "wrapper"), ("lualatex", "T1")])
def test_the_units_print_right_under_pdflatex_and_lualatex(tmp_path, engine, fonts):
    """The suite's labels carry µm³ and µm²: under either engine the PDF reads them so (a raw µ
    under LuaLaTeX with T1 fonts printed as ţ), and the reading guide's caveat quotes the
    whole cell's radius and |H| from numbers.tex. "T1": a pdfLaTeX preamble (T1 fonts, no
    fontspec) compiled with LuaLaTeX, where siunitx's \\micro in the caveat printed ţ."""
    from sitegen.render.references import WHOLE_CELL_RADIUS_NM

    config, manuscript, _ = _manuscript(tmp_path)
    wrapper = _wrapper()
    if fonts == "T1":
        choice = wrapper[wrapper.index(r"\ifPDFTeX"):wrapper.index(r"\fi", wrapper.index(r"\ifPDFTeX"))
                         + len(r"\fi")]
        assert "fontspec" in choice
        wrapper = wrapper.replace(choice, r"\usepackage[T1]{fontenc}\usepackage{lmodern}")
    (manuscript / "wrapper.tex").write_text(wrapper, encoding="utf-8")
    pdf = compile_pdf(config.path("paper"), paper_dir=manuscript, engine=engine)
    _assert_clean_log(pdf)
    words = _pdf_words(pdf)
    assert "cellsperµm3" in words and "protrusionsperµm2" in words
    assert not re.search("[ţşš]", words)
    radius, h = fmt(WHOLE_CELL_RADIUS_NM / 1000, "count"), fmt(1 / WHOLE_CELL_RADIUS_NM, "parameter")
    assert f"aradiusof{radius}µmgives{h}nm" in words


@needs_tex
@pytest.mark.parametrize("dropped", ["Liver|", "Liver|Rapid HPF"])
def test_the_section_compiles_on_a_store_without_liver_crops(tmp_path, dropped):
    """The section quotes liver as its example when the store has liver crops of both
    preparations; a store without them, or without the HPF ones (the numbers.tex then defines
    no \\Liver...HPF macros), drops the example sentence and still compiles."""
    tissue, prep = dropped.split("|")

    def drop(rows):
        gone = (rows["tissue"] == tissue) & ((rows["prep"] == prep) if prep else True)
        return rows[~gone].reset_index(drop=True)

    store = study_store(tmp_path / "results", edit=drop)
    config = study_config(tmp_path, store)
    render_paper(config, store, config.path("paper"))
    macros = read_numbers(config.path("paper") / NUMBERS_FILE)
    assert "LiverHPFAbsHMedian" not in macros
    assert ("LiverChemicalAbsHMedian" in macros) == bool(prep)
    pdf = compile_pdf(config.path("paper"))
    _assert_clean_log(pdf)
    words = _pdf_words(pdf)
    assert "Inliver,forexample" not in words and "Aper-tissuecontrastmixesregions" in words


def test_the_liver_example_reads_on_the_study(rendered):
    """...and on the study, whose store has them, the example is there (compiled by
    test_methods_compile_on_the_study; here its source branch is checked)."""
    config, _, _ = rendered
    macros = read_numbers(config.path("paper") / NUMBERS_FILE)
    assert "LiverChemicalAbsHMedian" in macros and "LiverHPFAbsHMedian" in macros


@needs_tex
def test_a_manuscript_in_multicols_gets_page_wide_tables_and_no_longtable(tmp_path):
    """Inside a multicols environment (package multicol), which takes only starred floats and
    no longtable: the tables are table* floats and all print, the suite's longtable is left to
    the companion site, and the log is clean (a plain table float there is dropped with a
    warning, a longtable stops the compile). In three columns of about 154 pt nothing sticks
    out of its column: the two displays set their narrow forms (one line each was 45 and 52 pt
    too wide) and a DOI breaks after its prefix (five were up to 30 pt too wide)."""
    from sitegen.render.latexmk import PAPER_DIR

    config, manuscript, _ = _manuscript(tmp_path)
    wrapper = _without_per_crop(_wrapper()).replace(
        r"\usepackage[hidelinks]{hyperref}",
        r"\usepackage{multicol}\usepackage{etoolbox}\usepackage[hidelinks]{hyperref}")
    # The manuscript's own references to the suite's table, before the section and after its
    # multicols group, say where it is as the section's do: they read "Table ??" (the section
    # left it out within its group only).
    pdf = _compile_manuscript(config, manuscript, _before_input(
        wrapper, "\\AtBeginEnvironment{table*}{\\typeout{SITEGEN-WIDE}}\n"
                 "Before: see \\SitegenSuiteTable.\n\n"
                 "\\begin{multicols}{3}\n\\input{methods_membrane_topology}\n"
                 # The per-crop longtable, input in the columns too, leaves itself out.
                 "{\\footnotesize\\input{\\SitegenGenerated table-per-crop}}\n\\end{multicols}\n"
                 "After: see \\SitegenSuiteTable.\n"), left_out="the per-crop table")
    log = pdf.with_suffix(".log").read_text(errors="replace")
    assert "not allowed" not in log
    assert [line for line in log.splitlines() if line.startswith("Overfull \\hbox")] == []
    tables = (PAPER_DIR / "methods_membrane_topology.tex").read_text(
        encoding="utf-8").count(r"\begin{SitegenTable}")
    assert log.count("SITEGEN-WIDE") == tables
    words = _pdf_words(pdf)
    assert _has_words(words, "exactpermutationp-value(seethecompanionsite)")
    assert "Before:seethecompanionsite." in words and "After:seethecompanionsite." in words
    # The mean-curvature display in its narrow form, its cotangent weights on a line of their own.
    assert "wij=cotαij+cotβij," in words and "(cotαij+cotβij)(vi−vj)" not in words
    assert "undefined" not in log
    # A dropped float takes its caption with it.
    assert "Outliercandidates:" in words and "Consilienceofthetwogapmeasures" in words
    assert "Membranetopologyofeverycrop" not in words and "crop1033" not in words


@needs_tex
def test_a_manuscript_without_hyperref_compiles_and_lists_short_captions(tmp_path):
    """Without hyperref the references' links print as their text; a \\listoftables lists each
    table by its short caption, not by its whole caption."""
    config, manuscript, _ = _manuscript(tmp_path)
    wrapper = _wrapper().replace(r"\usepackage[hidelinks]{hyperref}", "")
    pdf = _compile_manuscript(config, manuscript, _before_input(
        wrapper, "\\listoftables\n\\input{methods_membrane_topology}"))
    words = _pdf_words(pdf)
    assert "doi:10.1145/37401.37422" in words
    lot = pdf.with_suffix(".lot").read_text(errors="replace")
    entries = [e.replace("{\\ignorespaces ", "").strip("{}") for e in re.findall(
        r"\\contentsline \{table\}\{\\numberline \{\d+\}(.*)\}\{\d+\}", lot)]
    assert len(entries) >= 7
    assert all(len(e) < 80 for e in entries), entries
    assert any(e.startswith("The wider metric suite per region group") for e in entries)


@needs_tex
def test_a_prefixed_second_set_is_input_beside_the_first(tmp_path):
    """Two stores' numbers in one manuscript: the second rendered with [paper] macro_prefix
    'Supp' is input beside the first's numbers.tex (without the prefix, 101 'already defined'
    errors), the methods section compiles on the first, and a prefixed macro prints the second
    store's number (a store of three crops fewer)."""
    import dataclasses as dc

    from sitegen.config import PaperConfig

    config, manuscript, _ = _manuscript(tmp_path)
    fewer = study_store(tmp_path / "results-2",
                        edit=lambda per_crop: per_crop.iloc[3:].reset_index(drop=True))
    second = dc.replace(study_config(tmp_path / "second", fewer),
                        paper=PaperConfig(macro_prefix="Supp"))
    render_paper(second, fewer, second.path("paper"))
    n_first = read_numbers(config.path("paper") / NUMBERS_FILE)["NCrops"]
    n_second = read_numbers(second.path("paper") / NUMBERS_FILE)["SuppNCrops"]
    assert int(n_second) == int(n_first) - 3
    wrapper = _wrapper().replace(
        r"\input{\SitegenGenerated numbers}",
        r"\input{\SitegenGenerated numbers}" "\n" rf"\input{{{second.path('paper')}/numbers}}")
    pdf = _compile_manuscript(config, manuscript, _before_input(
        wrapper, "The supplement's run holds \\SuppNCrops{} crops.\n"
                 "\\input{methods_membrane_topology}"))
    words = _pdf_words(pdf)
    assert f"Thesupplement'srunholds{n_second}crops." in words.replace("\u2019", "'")
    assert f"Theanalysiscovers{n_first}crops" in words


@needs_tex
@pytest.mark.parametrize("section", [r"\input{methods_membrane_topology}",
                                     r"{\small\input{methods_membrane_topology}}"])
def test_a_second_sets_suite_table_can_take_a_label_of_its_own(tmp_path, section):
    """Two generated sets in one manuscript (the study in the text, a second store's suite
    table in an appendix): renaming the long table's label macro before the second table's
    \\input keeps the labels apart, and each continuation line refers to its own table. So it
    does when the section is set in a group of its own (smaller type): the reference it keeps is
    global."""
    config, manuscript, _ = _manuscript(tmp_path)
    second = tmp_path / "second"
    second_store = study_store(tmp_path / "results-2")
    render_paper(study_config(tmp_path, second_store), second_store, second)
    pdf = _compile_manuscript(config, manuscript, _before_input(
        _wrapper(),
        section + "\n\\clearpage\\appendix\n"
        "\\renewcommand{\\SitegenSuiteRegionLabel}{tab:second-suite-region}\n"
        "See Table~\\ref{tab:second-suite-region}.\n"
        f"{{\\footnotesize\\setlength{{\\tabcolsep}}{{2.5pt}}\\input{{{second}/table-suite-region}}}}\n"
        "Afterwards the first set's is still \\SitegenSuiteTable.\n"))
    log = pdf.with_suffix(".log").read_text(errors="replace")
    assert "multiply defined" not in log
    aux = pdf.with_suffix(".aux").read_text(errors="replace")
    first = re.search(r"\\newlabel\{tab:mt-suite-region\}\{\{(\d+)\}", aux)
    other = re.search(r"\\newlabel\{tab:second-suite-region\}\{\{(\d+)\}", aux)
    assert first and other and first.group(1) != other.group(1)
    # \SitegenSuiteTable keeps the label its table was placed under (it followed the renamed
    # macro, and pointed at the second set's table).
    assert f"Afterwardsthefirstset'sisstillTable{first.group(1)}." in _pdf_words(pdf).replace(
        "\u2019", "'")


def test_the_suite_table_writes_inverse_nanometres_as_the_text_does(rendered):
    """The suite's labels say (1/nm) on the site; the paper's table writes the unit with
    siunitx, as its text does (nm^-1 by default), never as 1/nm."""
    config, _, _ = rendered
    table = (config.path("paper") / TABLE_FILES["suite_stats_matched"]).read_text(encoding="utf-8")
    assert r"(\si{\per\nano\metre})" in table and "1/nm" not in table


def test_the_suite_table_sets_the_flat_cuts_comparisons_in_math(rendered):
    """The curvature shares' labels compare H with the flat cut: the paper sets them in math
    (a less-or-equal sign, a minus), never as the site's ASCII '<=' or a hyphen for the minus."""
    config, _, _ = rendered
    table = (config.path("paper") / TABLE_FILES["suite_stats_matched"]).read_text(encoding="utf-8")
    for label in (r"flat share, all cells ($|H| \le {}$flat cut)",
                  r"concave share, all cells ($H < -$flat cut)",
                  r"convex share, all cells ($H > {}$flat cut)",
                  r"SD of $|H|$ (\si{\per\nano\metre})"):
        assert label in table, label
    assert "<=" not in table and "(H < -flat" not in table
    # One space on each side of the relation, math's own: a text space after "$H >{}$" made a
    # second one. |H| is math wherever it stands, as in the methods text (no upright "SD of |H|").
    assert "{}$ " not in table and " |H|" not in table


@needs_tex
def test_the_suite_table_can_be_set_alone_in_a_supplement(tmp_path):
    """A supplement that inputs numbers.tex and the suite's table, without the methods section:
    the table brings its caption and label (they were defined by the methods text, so this was
    an undefined control sequence), a reference before it reads "Table 1" through
    \\SitegenSuiteTable (numbers.tex defines it), and the log is clean."""
    from sitegen.render.latexmk import PAPER_DIR

    config, manuscript, _ = _manuscript(tmp_path)
    table = (config.path("paper") / TABLE_FILES["suite_stats_matched"]).read_text(encoding="utf-8")
    assert r"\label{\SitegenSuiteRegionLabel}" in table
    methods = (PAPER_DIR / "methods_membrane_topology.tex").read_text(encoding="utf-8")
    assert "ref{tab:mt-suite-region}" not in methods
    preamble = _wrapper().split(r"\begin{document}")[0]
    pdf = _compile_manuscript(config, manuscript, preamble + (
        "\\begin{document}\n"
        "The suite is in \\SitegenSuiteTable.\n"
        "{\\footnotesize\\setlength{\\tabcolsep}{2.5pt}\\input{\\SitegenGenerated table-suite-region}}\n"
        "\\begin{thebibliography}{9}\\bibitem{benjamini1995} Y. Benjamini and Y. Hochberg.\n"
        "\\end{thebibliography}\n\\end{document}\n"))
    words = _pdf_words(pdf).replace("\u2019", "'")
    assert "ThesuiteisinTable1." in words
    assert "Table1:Thewidermetricsuiteperregiongroupwithatleast" in words


@needs_tex
def test_endfloat_collects_every_table_of_the_section(tmp_path):
    """A journal that wants its tables at the end (package endfloat): with the README's two
    lines (the float environment defined first, then declared to endfloat) the section
    compiles cleanly, every table is set once, after the references, and the text's
    references resolve. The section placed a float inside \\IfFileExists's argument, where
    endfloat cannot find its end (a fatal error)."""
    if not shutil.which("kpsewhich") or not subprocess.run(
            ["kpsewhich", "endfloat.sty"], capture_output=True, text=True).stdout.strip():
        pytest.fail("endfloat.sty missing: install Debian texlive-latex-extra (scripts/test)")
    config, manuscript, _ = _manuscript(tmp_path)
    pdf = _compile_manuscript(config, manuscript, _wrapper().replace(
        r"\usepackage[hidelinks]{hyperref}",
        r"\usepackage[hidelinks]{hyperref}\usepackage[nomarkers]{endfloat}" "\n"
        r"\newenvironment{SitegenTable}{\begin{table}[tbp]}{\end{table}}" "\n"
        r"\DeclareDelayedFloatFlavor{SitegenTable}{table}"))
    words = _pdf_words(pdf)
    references = words.index("W.E.LorensenandH.E.Cline")
    for caption in ("Membranetopologypertissueandpreparation", "Consilienceofthetwogapmeasures",
                    "Effectsizes,ChemicalagainstHPF"):
        assert words.count(caption) == 2, caption   # the list of tables' line and the caption
        assert words.rindex(caption) > references, caption


def test_the_reading_guides_caption_quotes_its_numbers_from_macros():
    """The caveat under the reading guide quotes the whole cell's radius and |H| through the
    macros numbers.tex defines, not as typed numbers."""
    from sitegen.render.latexmk import PAPER_DIR

    methods = (PAPER_DIR / "methods_membrane_topology.tex").read_text(encoding="utf-8")
    caption = methods[methods.index("Reading guide for the mean curvature"):
                      methods.index(r"\label{tab:mt-reading-guide}")]
    assert r"\GuideWholeCellRadiusUm" in caption and r"\GuideWholeCellAbsH" in caption
    assert not re.search(r"(?<![A-Za-z\\])\d", caption.replace(r"\si{", "")), caption


def test_a_missing_value_prints_upright_in_math_as_in_text(tmp_path):
    """A macro without a value is \\textup{n/a}: in math mode (the README's
    ``$\\delta = \\Macro$``) a bare n/a would be set as three italic variables. Checked by the
    fonts of a compiled page: the upright text font only, no math italic."""
    if shutil.which("pdflatex") is None or shutil.which("pdffonts") is None:
        missing_tool("pdflatex and pdffonts (TeX, poppler-utils)")
    missing = tex_number("n/a")
    assert missing == r"\textup{n/a}"
    (tmp_path / "m.tex").write_text(
        "\\documentclass{article}\\usepackage[T1]{fontenc}\\usepackage{lmodern}\n"
        f"\\newcommand{{\\Missing}}{{{missing}}}\n"
        "\\begin{document}\\pagestyle{empty}$\\Missing$ \\Missing\\end{document}\n", encoding="utf-8")
    subprocess.run(["pdflatex", "-interaction=nonstopmode", "m.tex"], cwd=tmp_path,
                   capture_output=True, check=True)
    fonts = subprocess.run(["pdffonts", "m.pdf"], cwd=tmp_path, capture_output=True, text=True,
                           check=True).stdout
    assert "LMRoman10-Regular" in fonts and "Italic" not in fonts, fonts


def test_numbers_tex_names_the_site_where_its_address_is_known():
    """$SITEGEN_SITE_URL, the address the site's Neuroglancer links use, is quoted as
    \\SitegenSiteUrl; an address with a character TeX would read as a command or a comment
    (%, #, ~, &) is left out with a comment, not written into a file that stops the compile."""
    def lines(url):
        return paper.numbers_tex([], measured=False, site_url=url).splitlines()

    assert r"\SitegenSiteUrlfalse" in lines(None) and not any("newcommand" in x for x in lines(None))
    got = lines("https://lab.github.io/ecs-study/")
    assert r"\SitegenSiteUrltrue" in got
    assert r"\providecommand{\SitegenSiteUrl}{https://lab.github.io/ecs-study/}" in got
    for bad in ("https://lab.github.io/a%20b/", "https://lab.org/~me/", "https://x.org/#top",
                "https://x.org/?a=1&b=2"):
        got = lines(bad)
        assert r"\SitegenSiteUrlfalse" in got and not any("newcommand" in x for x in got), bad
        assert any(x.startswith("% the site's address (SITEGEN_SITE_URL)") for x in got), bad


@needs_tex
def test_the_section_gives_the_sites_address(tmp_path, monkeypatch):
    """With $SITEGEN_SITE_URL set, the section's software paragraph says where the companion
    site is; without it, it names none (and compiles cleanly either way)."""
    config, manuscript, _ = _manuscript(tmp_path)
    monkeypatch.setenv("SITEGEN_SITE_URL", "https://lab.github.io/ecs-study/")
    store = Store(config.path("results"))
    render_paper(config, store, config.path("paper"))
    words = _pdf_words(_compile_manuscript(config, manuscript, _wrapper()))
    assert "Thecompanionwebsite(https://lab.github.io/ecs-study/),writtenfrom" in words
    monkeypatch.delenv("SITEGEN_SITE_URL")
    render_paper(config, store, config.path("paper"))
    words = _pdf_words(_compile_manuscript(config, manuscript, _wrapper()))
    assert "Thecompanionwebsite,writtenfrom" in words


@needs_tex
def test_an_address_with_an_underscore_compiles_without_hyperref(tmp_path, monkeypatch):
    """A GitHub Pages project's name may hold an _: in a manuscript without hyperref (the
    section's own \\url, \\texttt) it printed as a subscript outside math, a fatal error, and
    an address that cannot break must not stand out of its line."""
    config, manuscript, _ = _manuscript(tmp_path)
    monkeypatch.setenv("SITEGEN_SITE_URL", "https://lab.github.io/ecs_study/")
    render_paper(config, Store(config.path("results")), config.path("paper"))
    wrapper = _wrapper().replace(r"\usepackage[hidelinks]{hyperref}", "")
    assert r"\usepackage[hidelinks]{hyperref}" in _wrapper()
    pdf = _compile_manuscript(config, manuscript, wrapper)
    assert "(https://lab.github.io/ecs_study/)" in _pdf_words(pdf)
    # Nor past the margin: the plain address cannot break, and once stood out of its line.
    _assert_clean_log(pdf)


@needs_tex
def test_the_section_compiles_cleanly_on_a_store_without_the_suite(tmp_path):
    """Without the wider suite the consilience table is not placed, and the text no longer
    refers to it (it read "Table ??")."""
    store = study_store(tmp_path / "results", suite=False)
    config = study_config(tmp_path, store)
    render_paper(config, store, config.path("paper"))
    pdf = compile_pdf(config.path("paper"))
    _assert_clean_log(pdf)
    words = _pdf_words(pdf)
    assert "??" not in words and "Consilienceofthetwogapmeasures" not in words
    assert _has_words(words, "exactpermutationp-value(seethecompanionsite)")


def test_numbers_tex_says_whether_the_suite_table_has_rows():
    """The flag the methods section reads to place the suite's table or point to the site:
    true unless told otherwise."""
    assert "\\SitegenSuiteRegionRowstrue" in paper.numbers_tex([], measured=False)
    assert "\\SitegenSuiteRegionRowsfalse" in paper.numbers_tex([], measured=False,
                                                                 suite_region_rows=False)


def test_a_pdf_of_older_numbers_or_an_older_methods_text_is_named_stale(tmp_path,
                                                                       needs_tex_fixture):
    """`sitegen paper --pdf` records the files the PDF was compiled from; a later render of
    other numbers, or an edit of the methods section, makes `sitegen check` (and the build's
    log) name the PDF stale, with the file that moved, until it is compiled again. A PDF
    without the record cannot be vouched for."""
    from sitegen.check import check
    from sitegen.render.latexmk import PDF_INPUTS_FILE, pdf_staleness

    config, manuscript, methods = _manuscript(tmp_path)
    out = config.path("paper")
    (manuscript / "wrapper.tex").write_text(_wrapper(), encoding="utf-8")
    assert pdf_staleness(out) is None   # no PDF: nothing to say
    compile_pdf(out, paper_dir=manuscript)
    record = json.loads((out / PDF_INPUTS_FILE).read_text())
    read = {Path(p).name for p in record["files"]}
    assert {NUMBERS_FILE, "wrapper.tex", "methods_membrane_topology.tex",
            *TABLE_FILES.values()} <= read
    assert not any(name.endswith(".aux") for name in read)   # the compile's own output
    assert pdf_staleness(out) is None
    assert not any("wrapper.pdf" in line for line in check(config))
    # A render that writes the same numbers again leaves the PDF current.
    render_paper(config, Store(config.path("results")), out)
    assert pdf_staleness(out) is None
    numbers = out / NUMBERS_FILE
    numbers.write_text(numbers.read_text() + "% another render\n")
    assert pdf_staleness(out) == f"was compiled from another version of {NUMBERS_FILE}"
    assert any(line.startswith(f"paper {out / 'wrapper.pdf'} was compiled from another version "
                               f"of {NUMBERS_FILE}; compile it again (`sitegen paper --pdf`)")
               for line in check(config))
    (manuscript / "methods_membrane_topology.tex").write_text(methods + "% edited\n")
    assert pdf_staleness(out) == ("was compiled from another version of "
                                  f"{NUMBERS_FILE} and methods_membrane_topology.tex")
    compile_pdf(out, paper_dir=manuscript)
    assert pdf_staleness(out) is None
    # A project copied whole keeps its PDF current: the record names each file from its folder
    # (an edit of the original's methods text does not reach the copy).
    copy = tmp_path.parent / f"{tmp_path.name}-copy"
    shutil.copytree(tmp_path, copy)
    (manuscript / "methods_membrane_topology.tex").write_text(methods + "% again\n")
    assert pdf_staleness(copy / out.relative_to(tmp_path)) is None
    assert pdf_staleness(out) == ("was compiled from another version of "
                                  "methods_membrane_topology.tex")
    (out / "table-overall.tex").unlink()
    assert pdf_staleness(out) == ("was compiled from another version of "
                                  "methods_membrane_topology.tex; it was compiled from "
                                  "table-overall.tex, no longer there")
    (out / PDF_INPUTS_FILE).unlink()
    assert "no readable record" in pdf_staleness(out)


def test_a_compile_without_the_recorders_list_records_what_sitegen_writes_and_the_sources(
        tmp_path):
    """Where TeX left no recorder's list (an engine run without -recorder, a .fls deleted
    mid-compile), the record falls back to the files sitegen writes and the paper folder's .tex
    sources, each named from its folder; a file outside both folders, or one that is not there,
    is not recorded, and a .bib counts only where a .bbl was read."""
    from sitegen.render.latexmk import _compile_inputs, _sha256

    out, manuscript = tmp_path / "paper" / "generated", tmp_path / "paper"
    out.mkdir(parents=True)
    (out / NUMBERS_FILE).write_text("\\newcommand{\\x}{1}\n")
    present = list(TABLE_FILES.values())[:2]
    for name in present:
        (out / name).write_text("% table\n")
    (manuscript / "wrapper.tex").write_text("\\input{generated/numbers}\n")
    (manuscript / "refs.bib").write_text("@misc{a, title={A}}\n")
    files = _compile_inputs(out, manuscript)
    assert files == {f"out/{NUMBERS_FILE}": _sha256(out / NUMBERS_FILE),
                     **{f"out/{n}": _sha256(out / n) for n in present},
                     "paper/wrapper.tex": _sha256(manuscript / "wrapper.tex")}
    # With a recorder's list, only what it lists as read (less what the compile wrote) counts,
    # relative to its PWD, and a .bbl read brings the .bib files in.
    (manuscript / "wrapper.bbl").write_text("\\begin{thebibliography}{1}\\end{thebibliography}\n")
    (out / "wrapper.fls").write_text(
        f"PWD {manuscript}\nINPUT wrapper.tex\nINPUT generated/{NUMBERS_FILE}\n"
        "INPUT wrapper.bbl\nINPUT /usr/share/texmf/tex/latex/base/article.cls\n"
        "OUTPUT wrapper.aux\nINPUT wrapper.aux\n")
    (manuscript / "wrapper.aux").write_text("\\relax\n")
    assert set(_compile_inputs(out, manuscript)) == {
        "paper/wrapper.tex", f"out/{NUMBERS_FILE}", "paper/wrapper.bbl", "paper/refs.bib"}


@needs_tex
def test_every_suite_macro_compiles_and_prints_as_formatted(tmp_path):
    """A manuscript that inputs numbers-suite.tex where ``\\ifSitegenSuiteNumbers`` says it is
    there, and typesets every one of its macros (about 5,300 for the study), compiles with a clean
    log and prints each as the formatter wrote it, a negative one with a real minus sign (that
    the site's cells read the same is tests/test_paper_site_sync.py's)."""
    config, manuscript, _ = _manuscript(tmp_path)
    suite_macros = read_numbers(config.path("paper") / SUITE_NUMBERS_FILE)
    store = Store(config.path("results"))
    quantities = {q.macro: q for q in collect_quantities(store, config.analysis, config.suite)}
    names = sorted(suite_macros)
    assert len(names) > 5000
    body = "\n".join(f"\\noindent[\\{name}]\\par" for name in names)
    document = ("\\documentclass{article}\n\\usepackage[T1]{fontenc}\n\\usepackage{lmodern}\n"
                "\\begin{document}\n\\input{numbers}\n"
                "\\ifSitegenSuiteNumbers\\input{numbers-suite}\\else\\SitegenNoSuiteNumbers\\fi\n"
                f"{body}\n\\end{{document}}\n")
    pdf = _compile_manuscript(config, manuscript, document)
    text = subprocess.run(["pdftotext", "-raw", "-enc", "UTF-8", str(pdf), "-"],
                          capture_output=True, text=True, check=True).stdout
    printed = re.findall(r"\[([^\]]*)\]", text)
    expected = [quantities[name].text.replace("-", "\u2212") for name in names]
    assert printed == expected
    assert any(t.startswith("\u2212") for t in printed)


def test_numbers_tex_names_the_analysis_code_of_the_store(tmp_path):
    """The software paragraph's texts (added after a mutation review): the imported study names
    sitegen's version and no analysis code; crops computed here name their code versions, the
    most crops' first, comma-separated and breakable, and the suite's flag follows the suite's
    own versions."""
    from sitegen import __version__

    store = study_store(tmp_path / "results")
    config = study_config(tmp_path, store)
    render_paper(config, store, config.path("paper"))
    text = (config.path("paper") / NUMBERS_FILE).read_text()
    assert r"\SitegenComputedfalse" in text and r"\SitegenSuiteComputedfalse" in text
    assert rf"\providecommand{{\SitegenVersion}}{{{__version__}}}" in text
    manifest = store.read_manifest()
    crops = list(store.read_per_crop()["crop"].astype(str))
    # Metric 8 computed, the wider suite's values imported: only the first flag.
    manifest.setdefault("crops", {})[crops[0]] = {"fingerprint": "f",
                                                  "code_version": "0.1.0+analysis.dddd"}
    store.write_manifest(manifest)
    render_paper(config, store, config.path("paper"))
    text = (config.path("paper") / NUMBERS_FILE).read_text()
    assert r"\SitegenComputedtrue" in text and r"\SitegenSuiteComputedfalse" in text
    for crop, version in zip(crops, ("0.1.0+analysis.aaaaaaaaaaaa", "0.1.0+analysis.aaaaaaaaaaaa",
                                     "0.0.9+analysis.bbbbbbbbbbbb")):
        manifest["crops"][crop] = {"fingerprint": "f", "code_version": version,
                                   "suite_code_version": "0.1.0+suite.cccc"}
    store.write_manifest(manifest)
    render_paper(config, store, config.path("paper"))
    text = (config.path("paper") / NUMBERS_FILE).read_text()
    assert r"\SitegenComputedtrue" in text and r"\SitegenSuiteComputedtrue" in text
    assert (r"\providecommand{\SitegenAnalysisCode}{0.1.0+\allowbreak{}analysis.\allowbreak{}"
            r"aaaaaaaaaaaa, 0.0.9+\allowbreak{}analysis.\allowbreak{}bbbbbbbbbbbb}") in text
    assert r"\providecommand{\SitegenSuiteCode}{0.1.0+\allowbreak{}suite.\allowbreak{}cccc}" in text


def test_paper_pdf_says_what_tex_warned_of_and_strict_fails_on_it(tmp_path, capsys,
                                                                  needs_tex_fixture):
    """`sitegen paper --pdf` names what TeX warned of on the page, by its file (here a word too
    long for the line, which TeX sets into the margin); with --strict it exits 1, the PDF
    written all the same. The project's own methods section compiles without a warning, so
    `--pdf --strict` passes on it."""
    from paper_support import STUDY_CATALOG
    from sitegen.cli import main
    from sitegen.render.latexmk import PAPER_DIR

    store = study_store(tmp_path / "results")
    for name in ("wrapper.tex", "methods_membrane_topology.tex",
                 "methods_membrane_topology.bib"):
        shutil.copyfile(PAPER_DIR / name, tmp_path / name)
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text(f'[paths]\nresults = "{store.root}"\npaper = "generated"\nsite = "site"\n'
                   f'catalog = "{STUDY_CATALOG}"\n[data]\necs_classes = ["ecs", "bm"]\n',
                   encoding="utf-8")
    assert main(["paper", "--pdf", "--strict", "--config", str(cfg)]) == 0
    assert "warning" not in capsys.readouterr().err
    methods = tmp_path / "methods_membrane_topology.tex"
    text = methods.read_text(encoding="utf-8")
    assert text.count("\n\n") > 3
    at = text.index("\n\n", len(text) // 2)
    methods.write_text(text[:at] + "\n\nA word " + "Supercalifragilistic" * 8 + " ends it.\n"
                       + text[at:], encoding="utf-8")
    line = text[:at].count("\n") + 3   # the paragraph's line (the next, empty one ends it)
    assert main(["paper", "--pdf", "--config", str(cfg)]) == 0
    err = capsys.readouterr().err
    said = [w for w in err.splitlines() if w.startswith("warning: paper: LaTeX: ")]
    assert len(said) == 1 and re.fullmatch(
        r"warning: paper: LaTeX: methods_membrane_topology\.tex: Overfull \\hbox "
        rf"\([\d.]+pt too wide\) in paragraph at lines {line}--{line + 1}", said[0]), said
    pdf = tmp_path / "generated" / "wrapper.pdf"
    pdf.unlink()
    assert main(["paper", "--pdf", "--strict", "--config", str(cfg)]) == 1
    err = capsys.readouterr().err
    assert said[0] in err.splitlines()
    assert ("sitegen paper: --strict: writing the paper warned 1 time(s) (above), so it fails; "
            "its outputs are written as without --strict") in err
    assert pdf.is_file()


def _needs(text: str) -> tuple[list[str], bool, list[str]]:
    """A generated table's header, read back: (the packages it names, whether it names
    numbers.tex, the citation keys it names)."""
    needs = re.search(r"^% Needs (.*)\.$", text, re.M)
    packages, numbers = [], False
    if needs:
        for part in needs.group(1).split("; and "):
            if part.startswith("package"):
                packages = [re.sub(r" \(.*\)$", "", p) for p in part.split(" ", 1)[1].split(", ")]
            numbers = numbers or part.startswith("numbers.tex input first")
    cites = re.search(r"^% It cites (.*) \(methods_membrane_topology\.bib\)\.$", text, re.M)
    return packages, numbers, cites.group(1).split(", ") if cites else []


@needs_tex
def test_each_table_compiles_alone_with_what_its_header_names(rendered, tmp_path):
    """A table input on its own (a supplement) needs only what its header comment names: an
    article loading those packages, inputting numbers.tex first where the header says so and
    holding the references it names, compiles the table with no undefined command or citation.
    The header is read off the table's commands, so a table that came to need another package
    or macro says so; before, only paper/README.md did, which does not travel with the files."""
    config, _, _ = rendered
    generated = config.path("paper")
    names = sorted(TABLE_FILES.values())
    seen_numbers = seen_cites = False
    for name in names:
        text = (generated / name).read_text()
        packages, numbers, cites = _needs(text)
        assert "booktabs" in packages and "siunitx" in packages, (name, packages)
        seen_numbers, seen_cites = seen_numbers or numbers, seen_cites or bool(cites)
        out, paper_dir = tmp_path / name.removesuffix(".tex"), tmp_path / f"{name}-doc"
        out.mkdir()
        paper_dir.mkdir()
        for f in (name, NUMBERS_FILE):
            shutil.copy(generated / f, out / f)
        body = (r"\input{\SitegenGenerated numbers}" if numbers else "") + "\n"
        body += rf"{{\footnotesize\input{{\SitegenGenerated {name.removesuffix('.tex')}}}}}" + "\n"
        if cites:
            body += ("\\begin{thebibliography}{9}\n"
                     + "".join(rf"\bibitem{{{k}}} A reference." + "\n" for k in cites)
                     + "\\end{thebibliography}\n")
        (paper_dir / "wrapper.tex").write_text(
            "\\documentclass{article}\n\\usepackage[a4paper,landscape,margin=1cm]{geometry}\n"
            + "".join(rf"\usepackage{{{p}}}" + "\n" for p in packages)
            + "\\begin{document}\n" + body + "\\end{document}\n")
        pdf = compile_pdf(out, paper_dir=paper_dir)   # raises on an error or an undefined one
        log = pdf.with_suffix(".log").read_text(errors="replace")
        assert "Undefined control sequence" not in log and "undefined" not in log.lower(), name
    # The study's suite table quotes numbers.tex's macros and cites a reference: both kinds of
    # line are exercised.
    assert seen_numbers and seen_cites
