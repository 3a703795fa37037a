"""The paper's edges: what render_paper and the methods section promise in their comments and
paper/README, each pinned by a test that fails if the promise is broken (a mutation review of
the paper's code found these unguarded). The compile tests need TeX, as in test_paper_render.
"""

from __future__ import annotations

import re

import pytest

from paper_support import study_config, study_store
from sitegen.render import latexmk, paper
from sitegen.render.format import fmt
from sitegen.render.latexmk import PAPER_DIR, compile_pdf
from sitegen.render.paper import TABLE_FILES, render_paper
from sitegen.stats import gap_floor_crops
from sitegen.store import Store
from test_paper_render import (_before_input, _compile_manuscript, _manuscript,
                               _pdf_words, _wrapper, needs_tex, needs_tex_fixture)  # noqa: F401


def _outlier_header(tmp_path, store):
    config = study_config(tmp_path / store.root.name, store)
    render_paper(config, store, config.path("paper"))
    table = (config.path("paper") / TABLE_FILES["outliers"]).read_text(encoding="utf-8")
    return next(line for line in table.splitlines() if line.startswith("crop&"))


# --- _anatomy_adds_nothing -------------------------------------------------------------------

def test_a_flagged_crop_with_a_blank_anatomy_brings_no_anatomy_column(tmp_path):
    """A flagged crop's anatomy that is blank says nothing beyond its region group, so the
    outlier table has no anatomy column (_anatomy_adds_nothing: 'blank or its region group's
    name')."""
    flagged = study_store(tmp_path / "results").read_table("outliers")["crop"]

    def blank(per_crop):
        per_crop.loc[per_crop["crop"] == flagged.iloc[0], "anatomy"] = ""
        return per_crop

    assert _outlier_header(tmp_path, study_store(tmp_path / "blank", edit=blank)).startswith(
        "crop&tissue&region group&prep&flagged on&{crop}&")


# --- the per-crop table's candidate mark -----------------------------------------------------

def _per_crop_tex(tmp_path, store):
    config = study_config(tmp_path / store.root.name, store)
    render_paper(config, store, config.path("paper"))
    return (config.path("paper") / TABLE_FILES["per_crop"]).read_text(encoding="utf-8")


def test_the_per_crop_table_marks_the_outlier_candidates_and_says_what_the_mark_means(tmp_path):
    """Each crop of the outlier table, and no other, has the dagger after its name in the
    per-crop table, and the caption then says what it means; a store whose screen flags no crop
    (every crop's |H| and |d| at its group's median) marks none and leaves the sentence out."""
    store = study_store(tmp_path / "results")
    candidates = set(store.read_table("outliers")["crop"].astype(str))
    assert len(candidates) == 4   # the study's screen (topology_outliers.json has these four)
    tex = _per_crop_tex(tmp_path, store)
    # The longtable's own rows (the width probe before it sets them too, in a box never placed).
    body = tex.split("\\endlastfoot")[1]
    rows = [line for line in body.splitlines() if line.startswith("crop1")]
    assert len(rows) == len(store.read_per_crop())
    marked = {line.split("&")[0].removesuffix(paper.CANDIDATE_MARK)
              for line in rows if line.split("&")[0].endswith(paper.CANDIDATE_MARK)}
    assert marked == candidates
    # The caption's last words but one: the study's four crops at the gap floor add theirs.
    assert paper.CANDIDATE_NOTE + paper.gap_floor_caption(
        gap_floor_crops(store.read_per_crop(), 16.0), 16.0) + "}" in tex

    def flat(per_crop):
        per_crop["abs_curvature_p50_nm-1"] = 0.003
        per_crop["abs_deviation_p50_nm"] = 2.0
        return per_crop

    flat_store = study_store(tmp_path / "flat", edit=flat)
    assert flat_store.read_table("outliers").empty
    tex = _per_crop_tex(tmp_path, flat_store)
    assert paper.CANDIDATE_MARK not in tex and "outlier candidate," not in tex


def _paper_switch(tmp_path, store, name: str) -> bool:
    """Render the paper from ``store`` and read numbers.tex's switch ``\\if<name>``."""
    from sitegen.render.paper import NUMBERS_FILE

    config = study_config(tmp_path / store.root.name, store)
    render_paper(config, store, config.path("paper"))
    text = (config.path("paper") / NUMBERS_FILE).read_text(encoding="utf-8")
    (line,) = [ln for ln in text.splitlines() if ln.startswith(f"\\{name}")]
    return line.endswith("true")


# --- the cell fraction that mirrors the ECS fraction -----------------------------------------

def test_the_paper_says_when_the_cell_fraction_only_mirrors_the_ecs_fraction(tmp_path):
    """The study's suite holds every crop's cell volume fraction as one minus its ECS fraction,
    so its two rows of the suite's statistics are one measure counted twice among the q-values:
    \\ifSitegenCellFractionMirror is true and the methods text says so. One crop whose fractions
    do not add to one (a voxel neither ECS nor cell) makes it false; so does a store without
    the suite."""
    import pandas as pd

    def switch(store):
        return _paper_switch(tmp_path, store, "SitegenCellFractionMirror")

    store = study_store(tmp_path / "results")
    assert switch(store)
    path = store.suite_path("native_volume_fraction")
    frame = pd.read_csv(path)
    frame.loc[0, "cell_fraction"] = 1.0 - frame.loc[0, "ecs_fraction"] - 0.01
    frame.to_csv(path, index=False)
    from paper_support import aggregate

    aggregate(store)   # the tables of the edited rows, as a build computes them
    assert not switch(store)
    assert not switch(study_store(tmp_path / "no-suite", suite=False))
    methods = (latexmk.PAPER_DIR / "methods_membrane_topology.tex").read_text(encoding="utf-8")
    assert ("\\ifSitegenCellFractionMirror{}\nEvery crop's cell volume fraction here is one minus "
            "its ECS fraction") in methods


# --- the stale-table removal -----------------------------------------------------------------

def test_a_suite_less_render_keeps_the_authors_files_named_like_tables(tmp_path):
    """A render removes only the generated tables this store lacks (TABLE_FILES' names), never
    an author's own file that happens to be named like one (table-own.tex)."""
    store = study_store(tmp_path / "results", suite=False)
    config = study_config(tmp_path, store)
    out = config.path("paper")
    out.mkdir(parents=True)
    (out / "table-own.tex").write_text("% the author's own table\n", encoding="utf-8")
    render_paper(config, store, out)
    assert (out / "table-own.tex").read_text(encoding="utf-8") == "% the author's own table\n"
    assert not (out / TABLE_FILES["consilience"]).exists()


# --- the site's address ----------------------------------------------------------------------

def _url_lines(url):
    return paper.numbers_tex([], measured=False, site_url=url).splitlines()


@pytest.mark.parametrize("bad", ["https://x.org/a{b/", "https://x.org/a}b/", "https://x.org/a\\b/",
                                 "https://x.org/a^b/", "https://x.org/a b/"])
def test_an_address_with_a_brace_backslash_caret_or_space_is_left_out(bad):
    """Characters TeX reads as commands or that end the address (_SAFE_URL's comment): such an
    address is left out, with the comment, never written into \\SitegenSiteUrl."""
    got = _url_lines(bad)
    assert r"\SitegenSiteUrlfalse" in got and not any("SitegenSiteUrl}{" in x for x in got), bad


def test_an_http_address_is_quoted():
    """A plain-http address (a lab's own server) is quoted as well as an https one."""
    assert r"\providecommand{\SitegenSiteUrl}{http://lab.example.org/ecs/}" in _url_lines(
        "http://lab.example.org/ecs/")


# --- the header ------------------------------------------------------------------------------

def test_a_store_at_the_projects_root_is_named_by_its_folder(tmp_path):
    """A store that is the configuration's folder itself is named by its folder ('project'), not
    '.'."""
    project = tmp_path / "project"
    store = Store(project)
    header = paper._header_comment(study_config(project, store), store).splitlines()[0]
    assert header == "% Generated by `sitegen paper` from the results store 'project'."


def test_a_project_marked_by_its_sitegen_toml_alone_names_a_store_by_its_path_within(tmp_path):
    from paper_support import study_config
    from sitegen.render import paper

    project = tmp_path / "home" / "me" / "project"
    content = project / "content"
    content.mkdir(parents=True)
    (project / "sitegen.toml").write_text("")
    store = Store(project / "study" / "results")
    header = paper._header_comment(study_config(content, store), store).splitlines()[0]
    assert header == "% Generated by `sitegen paper` from the results store 'study/results'."


# The configuration's own folder is looked at first, so a home folder kept under git (dotfiles)
# above a project does not become the project.
def test_a_git_home_above_the_project_does_not_name_a_store_beside_it_by_its_path(tmp_path):
    from paper_support import study_config
    from sitegen.render import paper

    home = tmp_path / "home" / "me"
    project = home / "project"
    project.mkdir(parents=True)
    (home / ".git").mkdir()
    (project / "sitegen.toml").write_text("")
    store = Store(home / "Dropbox" / "grant" / "results")
    header = paper._header_comment(study_config(project, store), store).splitlines()[0]
    assert header == "% Generated by `sitegen paper` from the results store 'results'."


# --- the methods text ------------------------------------------------------------------------

def test_no_sentence_of_the_methods_text_starts_with_a_count():
    """No sentence of the section opens on a count macro: a sentence never starts with a
    numeral."""
    text = " ".join((PAPER_DIR / "methods_membrane_topology.tex").read_text(
        encoding="utf-8").replace("\n\n", " \\par ").split())
    starts = re.findall(r"(?:[.!?]\)?|\\par|\})\s+(\\N[A-Z][A-Za-z]*\{\})", text)
    assert starts == [], starts


# --- LaTeX: the suite table's macros ---------------------------------------------------------

def _supplement(config, manuscript, body):
    preamble = _wrapper().split(r"\begin{document}")[0]
    return _compile_manuscript(config, manuscript, preamble + "\\begin{document}\n" + body + (
        "\\begin{thebibliography}{9}\\bibitem{benjamini1995} Y. Benjamini and Y. Hochberg.\n"
        "\\end{thebibliography}\n\\end{document}\n"))


@needs_tex
@pytest.mark.parametrize("file_name, macro", [("table-suite-region", "SuiteRegion"),
                                              ("table-per-crop", "PerCrop")])
def test_a_second_sets_table_takes_a_caption_of_its_own_as_the_readme_says(tmp_path, file_name,
                                                                          macro):
    """paper/README says the second set's \\renewcommand of the caption macros comes after the
    first set's \\input; the first table, input in a group, must leave them defined (a \\def
    would leave \\renewcommand on an undefined macro, a LaTeX error)."""
    config, manuscript, _ = _manuscript(tmp_path)
    table = ("{\\footnotesize\\setlength{\\tabcolsep}{2.5pt}\\input{\\SitegenGenerated "
             + file_name + "}}\n")
    pdf = _supplement(config, manuscript, table + "\\clearpage\n"
                      f"\\renewcommand{{\\Sitegen{macro}Label}}{{tab:second-{file_name}}}\n"
                      f"\\renewcommand{{\\Sitegen{macro}Caption}}{{The second set's table.}}\n"
                      f"\\renewcommand{{\\Sitegen{macro}ShortCaption}}{{Second table}}\n" + table)
    assert "Table2:Thesecondset'stable." in _pdf_words(pdf).replace("\u2019", "'")


@needs_tex
def test_a_supplement_that_names_its_own_label_refers_to_it(tmp_path):
    """A supplement that defines \\SitegenSuiteRegionLabel before the table alone gets "Table 1"
    from \\SitegenSuiteTable, not an undefined reference."""
    config, manuscript, _ = _manuscript(tmp_path)
    pdf = _supplement(config, manuscript,
                      "\\newcommand{\\SitegenSuiteRegionLabel}{tab:supp-suite}\n"
                      "The suite is in \\SitegenSuiteTable.\n"
                      "{\\footnotesize\\setlength{\\tabcolsep}{2.5pt}"
                      "\\input{\\SitegenGenerated table-suite-region}}\n")
    assert "ThesuiteisinTable1." in _pdf_words(pdf)


@needs_tex
def test_a_section_input_twice_keeps_the_first_tables_label(tmp_path):
    """The section may be input twice (its own comment); \\SitegenSuiteTable keeps the label of
    the first placement."""
    config, manuscript, _ = _manuscript(tmp_path)
    (manuscript / "wrapper.tex").write_text(_before_input(
        _wrapper(),
        "\\input{methods_membrane_topology}\n\\clearpage\n"
        "\\renewcommand{\\SitegenSuiteRegionLabel}{tab:again-suite-region}\n"
        "\\newcommand{\\SitegenNoBibliography}{}\n\\input{methods_membrane_topology}\n"
        "Afterwards: \\SitegenSuiteTable.\n"), encoding="utf-8")
    # Its labels are then defined twice: the log is not checked, only the reference.
    pdf = compile_pdf(config.path("paper"), paper_dir=manuscript)
    aux = pdf.with_suffix(".aux").read_text(errors="replace")
    first = re.search(r"\\newlabel\{tab:mt-suite-region\}\{\{(\d+)\}", aux).group(1)
    assert f"Afterwards:Table{first}." in _pdf_words(pdf)


@needs_tex
def test_the_suite_table_measures_itself_against_the_line(tmp_path):
    """The suite's table is measured against \\linewidth, not \\textwidth (the docstring of
    _width_check: 'wider than the line'); a line narrower than the text warns."""
    config, manuscript, _ = _manuscript(tmp_path)
    preamble = _wrapper().split(r"\begin{document}")[0]
    (manuscript / "wrapper.tex").write_text(preamble + (
        "\\begin{document}\n{\\footnotesize\\setlength{\\tabcolsep}{2.5pt}"
        "\\setlength{\\linewidth}{300pt}\\input{\\SitegenGenerated table-suite-region}}\n"
        "\\begin{thebibliography}{9}\\bibitem{benjamini1995} Y. Benjamini.\\end{thebibliography}\n"
        "\\end{document}\n"), encoding="utf-8")
    pdf = compile_pdf(config.path("paper"), paper_dir=manuscript)
    log = "".join(pdf.with_suffix(".log").read_text(errors="replace").split())
    assert "andthetext300.0pt:itrunsintothemargin" in log


@needs_tex
def test_the_per_crop_table_measures_itself_and_says_what_to_do(tmp_path):
    """The per-crop longtable warns, as the suite's does, where the line is narrower than it,
    and its advice is its own (a smaller font, a wider text, the site), not the suite's
    \\SitegenNoSuiteTable, which the methods section reads and which would not leave it out."""
    config, manuscript, _ = _manuscript(tmp_path)
    preamble = _wrapper().split(r"\begin{document}")[0]
    (manuscript / "wrapper.tex").write_text(preamble + (
        "\\begin{document}\n{\\footnotesize\\setlength{\\linewidth}{300pt}"
        "\\input{\\SitegenGenerated table-per-crop}}\n\\end{document}\n"), encoding="utf-8")
    pdf = compile_pdf(config.path("paper"), paper_dir=manuscript)
    log = "".join(pdf.with_suffix(".log").read_text(errors="replace").splitlines())
    found = re.search(r"Package sitegen Warning: the per-crop table is (\d+\.\d+)pt wide, and the "
                      r"text 300\.0pt: it runs into the margin\. Input it in a smaller +font "
                      r"\(\\footnotesize\) or a wider text, or leave it to the companion site", log)
    assert found, "no width warning"
    assert 300 < float(found.group(1)) < 600
    assert "SitegenNoSuiteTable" not in log


# --- LaTeX: the site's address --------------------------------------


@needs_tex
def test_the_sites_address_prints_with_the_url_package_alone(tmp_path, monkeypatch):
    """With url.sty but no hyperref, \\url prints its argument verbatim, so the macro must be
    expanded first."""
    config, manuscript, _ = _manuscript(tmp_path)
    monkeypatch.setenv("SITEGEN_SITE_URL", "https://lab.github.io/ecs-study/")
    render_paper(config, Store(config.path("results")), config.path("paper"))
    wrapper = _wrapper().replace(r"\usepackage[hidelinks]{hyperref}", r"\usepackage{url}")
    words = _pdf_words(_compile_manuscript(config, manuscript, wrapper))
    assert "Thecompanionwebsite(https://lab.github.io/ecs-study/),writtenfrom" in words


# --- a p-value below the table's three decimals ---------------------------------------------


@needs_tex
def test_a_p_value_below_a_thousandth_prints_as_less_than_it_in_table_and_pdf(tmp_path):
    """A permutation p-value is never zero, so one that rounds to 0.000 at three decimals is
    written "<0.001" (format's pvalue kind), in the effect-size table as a braced text cell of its
    S column, and the compiled PDF reads it so (T1 prints "<" as itself)."""
    store = study_store(tmp_path / "results")
    effects = store.read_table("effect_sizes")
    effects["mann_whitney_p"] = effects["mann_whitney_p"].astype(float)
    row = effects.index[0]
    effects.loc[row, "mann_whitney_p"] = 3.1e-6   # 2 / C(22, 10): separated groups of 12 and 10
    store.write_table("effect_sizes", effects)
    config = study_config(tmp_path, store)
    render_paper(config, store, config.path("paper"))
    table = (config.path("paper") / TABLE_FILES["effect_sizes"]).read_text(encoding="utf-8")
    lines = [line for line in table.splitlines() if "{<0.001}" in line]
    # The row's p cell, before its q (which the store's q, unedited here, gives).
    q = fmt(effects.loc[row, "mann_whitney_q"], "pvalue")
    assert len(lines) == 1 and lines[0].endswith(rf"&{{<0.001}}&{q}\\%")
    assert "0.000" not in table
    manuscript = tmp_path / "manuscript"
    manuscript.mkdir()
    (manuscript / "methods_membrane_topology.tex").write_text(
        (PAPER_DIR / "methods_membrane_topology.tex").read_text(encoding="utf-8"), encoding="utf-8")
    words = _pdf_words(_compile_manuscript(config, manuscript, _wrapper()))
    assert words.count("<0.001") == 1


# --- LaTeX: where the crops come from ---------------------------------------------------------

@needs_tex
@pytest.mark.parametrize("elsewhere, expected", [
    (0, "fromCellMapground-truthsegmentations[1,2].Thismesh-basedanalysis"),
    (55, "fromthesegmentationsthisproject'scatalognames,storedinthelayoutofCellMap'scrops"
         "[1,2].Thismesh"),
    (1, "fromCellMapground-truthsegmentations[1,2];1ofthemwasreadfromothersourcesthat"
        "thisproject'scatalognames,inthesamelayout.Thismesh"),
    (2, "[1,2];2ofthemwerereadfromothersources"),
])
def test_crops_read_from_outside_the_bucket_are_not_called_cellmaps(tmp_path, elsewhere,
                                                                    expected):
    """\\NCropsElsewhere (crop_provenance: crops read from outside the CellMap bucket) decides
    what the section says of the data's source: CellMap's segmentations where there are none,
    their layout alone where every crop is the project's own, both where some are. The count
    is set in the rendered numbers.tex (the study's 55 rows are imported: 0 of its own)."""
    config, _, _ = _manuscript(tmp_path)
    numbers = config.path("paper") / "numbers.tex"
    text = numbers.read_text(encoding="utf-8")
    assert "\\newcommand{\\NCropsElsewhere}{0}" in text and "\\newcommand{\\NCrops}{55}" in text
    numbers.write_text(text.replace("\\newcommand{\\NCropsElsewhere}{0}",
                                    f"\\newcommand{{\\NCropsElsewhere}}{{{elsewhere}}}"),
                       encoding="utf-8")
    words = _pdf_words(compile_pdf(config.path("paper"))).replace("\u2019", "'")
    assert expected in words


@needs_tex
def test_one_crop_is_one_crop(tmp_path):
    """\\NCrops of 1 reads "covers 1 crop", not "1 crops" (a project's first crop)."""
    config, _, _ = _manuscript(tmp_path)
    numbers = config.path("paper") / "numbers.tex"
    text = numbers.read_text(encoding="utf-8")
    assert "\\newcommand{\\NCrops}{55}" in text
    numbers.write_text(text.replace("\\newcommand{\\NCrops}{55}", "\\newcommand{\\NCrops}{1}"),
                       encoding="utf-8")
    assert "Theanalysiscovers1crop,30chemicallyfixed" in _pdf_words(compile_pdf(config.path("paper")))


def test_a_render_that_changes_no_number_leaves_the_papers_files_as_they_were(tmp_path):
    """A manuscript's own build (make, latexmk -pvc) watches the generated files: a render
    from the same store keeps each file (its inode and time), and one whose numbers changed
    rewrites only the files that print them. (The stamp, which no manuscript reads, is
    removed first and written last by every render, so that an interrupted one leaves none.)"""
    from sitegen.render.stamp import STAMP_FILE

    store = study_store(tmp_path / "results")
    config = study_config(tmp_path, store)
    out = config.path("paper")
    render_paper(config, store, out)

    def files():
        return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns, p.read_bytes())
                for p in out.iterdir() if p.is_file() and p.name != STAMP_FILE}

    before = files()
    assert TABLE_FILES["per_crop"] in before and len(before) >= 10
    render_paper(config, store, out)
    assert files() == before

    # One crop's bd-clip changes in the store's rows, and the tables are recomputed: the
    # per-crop table prints it, and the effect sizes (of |H|, |d| and g, not bd-clip) keep
    # their file. (A paper is not written from tables older than the rows: test_build_mutants.)
    from paper_support import aggregate

    rows = store.read_per_crop()
    rows.loc[0, "gap_bounded_frac"] = rows.loc[0, "gap_bounded_frac"] + 0.1
    store.write_per_crop(rows)
    aggregate(store)
    render_paper(config, store, out)
    moved = {name for name, (ino, mtime, _) in files().items() if (ino, mtime) != before[name][:2]}
    assert TABLE_FILES["per_crop"] in moved
    assert TABLE_FILES["effect_sizes"] not in moved
    assert all((out / name).read_bytes() != before[name][2] for name in moved)


# --- |H| and |d|, one line of evidence ---------------------------------------------------------

def test_the_paper_says_when_h_and_d_are_one_line_of_evidence(tmp_path):
    """\\ifSitegenChannelsConcordant follows sitegen.stats.channels_concordant, the Results
    page's test: true for the study (Spearman's rho of the per-crop medians, computed here with
    scipy, is above 0.8 over its 55 crops), so the methods text says 'here they do'; false where
    the crops' |d| is shuffled against their |H|."""
    import numpy as np
    from scipy.stats import spearmanr

    def switch(store):
        return _paper_switch(tmp_path, store, "SitegenChannelsConcordant")

    store = study_store(tmp_path / "results", suite=False)
    rows = store.read_per_crop()
    rho = spearmanr(rows["abs_curvature_p50_nm-1"], rows["abs_deviation_p50_nm"]).statistic
    assert rho > 0.8 and len(rows) >= 10
    assert switch(store)

    def shuffled(per_crop):
        d = per_crop["abs_deviation_p50_nm"].to_numpy()
        order = np.argsort(per_crop["abs_curvature_p50_nm-1"].to_numpy())
        per_crop.loc[per_crop.index[order], "abs_deviation_p50_nm"] = d[order][::-1]   # ranks reversed
        return per_crop

    other = study_store(tmp_path / "reversed", edit=shuffled, suite=False)
    rows = other.read_per_crop()
    assert spearmanr(rows["abs_curvature_p50_nm-1"], rows["abs_deviation_p50_nm"]).statistic < 0
    assert not switch(other)
    methods = (latexmk.PAPER_DIR / "methods_membrane_topology.tex").read_text(encoding="utf-8")
    assert "alike\\ifSitegenChannelsConcordant, and here they\ndo: they are one line of evidence" \
        in methods
