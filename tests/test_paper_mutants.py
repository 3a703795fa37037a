"""A mutation review of the paper's LaTeX (sitegen.render.paper), its escaping (sitegen.latex),
the results schema (sitegen.schema) and the record comparison (sitegen.records): each test pins
a behaviour the rest of the suite left open.

The generated tables are read back here by their own headers: each column's header (and the
group header above it) names the store column whose value the cells must hold, as the module's
docstring and the schema say, and each cell is compared with ``fmt`` of that store value read
independently of the renderer's own cell identities.
"""

from __future__ import annotations

import re
import shutil
import stat
from pathlib import Path
from types import MappingProxyType

import pandas as pd
import pytest

from paper_support import study_config, study_store
from sitegen.latex import escape_latex
from sitegen.records import field_differences
from sitegen.render import latexmk, paper
from sitegen.render.format import fmt, kind_of
from sitegen.render.latexmk import compile_pdf, latex_log_problems
from sitegen.render.paper import NUMBERS_FILE, TABLE_FILES, PaperError, numbers_tex, render_paper
from sitegen.render.quantities import Quantity
from sitegen.store import Store


# ---------------------------------------------------------------------------------------------
# Reading a generated table back
# ---------------------------------------------------------------------------------------------

_AMP = re.compile(r"(?<!\\)&")
_ROW_END = re.compile(r"\\\\")
_MULTICOLUMN = re.compile(r"^\\multicolumn\{(\d+)\}\{[^}]*\}\{(.*)\}$", re.S)


def _braced(text: str, start: int) -> tuple[str, int]:
    """The content of the brace group opening at ``text[start]`` and the index after it."""
    assert text[start] == "{"
    depth = 0
    for i in range(start, len(text)):
        depth += {"{": 1, "}": -1}.get(text[i], 0)
        if depth == 0:
            return text[start + 1:i], i + 1
    raise AssertionError("unbalanced braces")


def _spec_items(spec: str) -> list[str]:
    """The column specifiers of a tabular's preamble (booktabs' @{} at either end dropped)."""
    spec = spec.removeprefix("@{}").removesuffix("@{}")
    return spec.split(" ")


def _row_cells(line: str) -> list[str]:
    return [c.strip() for c in _AMP.split(line.strip())]


def _unbrace(cell: str) -> str:
    return cell[1:-1] if cell.startswith("{") and cell.endswith("}") else cell


class Table:
    """A generated table: its column specifiers, (group, header) per column, and body rows."""

    def __init__(self, text: str) -> None:
        self.text = text
        env = "longtable" if r"\begin{longtable}" in text else "tabular"
        begin = text.index(rf"\begin{{{env}}}") + len(rf"\begin{{{env}}}")
        spec, after = _braced(text, begin)
        self.spec = _spec_items(spec)
        body = text[after:]
        head_end = r"\endfirsthead" if env == "longtable" else r"\midrule%"
        head = body[body.index(r"\toprule%") + len(r"\toprule%"):body.index(head_end)]
        lines = [x.strip() for x in head.splitlines()]
        rows = [x.removesuffix("%").removesuffix("\\\\") for x in lines
                if x.endswith("\\\\%")]
        self.cmidrules = re.findall(r"\\cmidrule\(lr\)\{(\d+)-(\d+)\}", head)
        if len(rows) == 2:
            groups = []
            for cell in _row_cells(rows[0]):
                found = _MULTICOLUMN.match(cell)
                groups += [found.group(2)] * int(found.group(1)) if found else [cell]
        else:
            groups = [""] * len(_row_cells(rows[-1]))
        headers = [_unbrace(c) for c in _row_cells(rows[-1])]
        assert len(groups) == len(headers) == len(self.spec), (groups, headers, self.spec)
        self.columns = list(zip(groups, headers))
        if env == "longtable":
            rest = body[body.index(r"\endlastfoot%") + len(r"\endlastfoot%"):
                        body.index(r"\end{longtable}")]
        else:
            rest = body[body.index(r"\midrule%") + len(r"\midrule%"):body.index(r"\bottomrule")]
        # A heading line (Column.heading: the suite's measure) spans the table in italics, after
        # a little space, and "\\*" keeps it with the row below: it is kept as that row's
        # heading, not as a row of its own.
        self.rows: list[list[str]] = []
        self.headings: list[str | None] = []
        pending = None
        for piece in _ROW_END.split(rest):
            piece = piece.lstrip("*").lstrip("%").strip().removeprefix(r"\addlinespace[3pt]")
            if not piece:
                continue
            found = _MULTICOLUMN.match(piece)
            if (found and int(found.group(1)) == len(self.spec)
                    and found.group(2).startswith(r"\textit{")):
                assert pending is None, piece   # two headings over one row
                pending = found.group(2)[len(r"\textit{"):-1]
                continue
            self.rows.append(_row_cells(piece))
            self.headings.append(pending)
            pending = None
        assert pending is None, "a heading over no row"


def _plain_number(text: str) -> bool:
    return re.fullmatch(r"-?\d+(\.\d+)?", text) is not None


def _s_cell(text: str) -> str:
    """How an S column writes a formatted number: bare when it is a plain number, braced
    otherwise (n/a, <0.001), so that siunitx does not try to parse it."""
    return text if _plain_number(text) else "{" + text + "}"


def _flush_right_cell(text: str) -> str:
    """How a flush-right (mixed-unit) column writes a formatted number: as running text, with a
    real minus sign (README: a negative number starts with \\ensuremath{-})."""
    if _plain_number(text):
        return r"\ensuremath{-}" + text[1:] if text.startswith("-") else text
    return "{" + text + "}"


def _value(row, column):
    return fmt(row[column], kind_of(column))


def _pair(row, suffix=""):
    return f"{fmt(row['n_chem' + suffix], 'count')}/{fmt(row['n_hpf' + suffix], 'count')}"


# ---------------------------------------------------------------------------------------------
# The rendered study
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def study(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("paper-mutants")
    store = study_store(tmp / "results")
    config = study_config(tmp, store)
    render_paper(config, store, config.path("paper"))
    return tmp, config, store


def _table(config, name) -> Table:
    return Table((config.path("paper") / TABLE_FILES[name]).read_text(encoding="utf-8"))


def _store_copy(study, name: str) -> tuple[object, Store]:
    """A copy of the study's store, and a configuration pointing at it (its own paper folder)."""
    tmp, _, store = study
    root = tmp / name
    shutil.copytree(store.root, root / "results")
    copy = Store(root / "results")
    return study_config(root, copy), copy


# Every expected layout below is (group header, column header, what the cell holds) per column,
# in the order of the module's docstring: "per (tissue, prep): n, |H|, |d|, g median [Q1, Q3],
# bd-clip" and likewise for the others. A cell is ("label", column), ("number", column), or a
# callable of the store row giving the cell's LaTeX.

_H = r"$|H|$ (\si{\per\nano\metre})"
_D = r"$|d|$ (\si{\nano\metre})"
_G = r"$g$ (\si{\nano\metre})"


def _summary_layout(labels):
    out = [("", header, ("label", column)) for column, header in labels]
    out.append(("", "$n$", ("number", "n_crops")))
    for group, column in ((_H, "abs_curvature_p50_nm-1"), (_D, "abs_deviation_p50_nm"),
                          (_G, "gap_p50_nm")):
        out += [(group, "median", ("number", f"{column}_median")),
                (group, "Q1", ("number", f"{column}_iqr_lo")),
                (group, "Q3", ("number", f"{column}_iqr_hi"))]
    out.append(("bd-clip", "median", ("number", "gap_bounded_frac_median")))
    return out


def _check_layout(table: Table, layout, frame: pd.DataFrame, *, flush_right=()):
    assert [(g, h) for g, h, _ in layout] == table.columns
    assert len(table.rows) == len(frame)
    for cells, (_, row) in zip(table.rows, frame.iterrows()):
        assert len(cells) == len(layout)
        for j, (cell, (group, header, what)) in enumerate(zip(cells, layout)):
            if callable(what):
                expected = what(row)
            elif what[0] == "label":
                expected = escape_latex(str(row[what[1]]))
            else:
                text = _value(row, what[1])
                right = (group, header) in flush_right
                expected = _flush_right_cell(text) if right else _s_cell(text)
                # A number column is an S column aligned on the decimal point (module
                # docstring), or flush right where its rows mix units (README).
                spec = table.spec[j]
                assert spec == "r" if right else spec.startswith("S["), (group, header, spec)
            assert cell == expected, (group, header, dict(row))


def test_the_summary_tables_put_each_statistic_under_its_own_header(study):
    """table-overall and table-region-matched: under |H| (per nm), |d| (nm) and g (nm) the
    median, Q1 and Q3 columns hold each group's median, first and third quartile of that
    measure, and bd-clip's median column its median bd-clip; n is the group's crop count,
    written as a bare integer in its S column."""
    _, config, store = study
    _check_layout(_table(config, "overall"),
                  _summary_layout((("tissue", "tissue"), ("prep", "prep"))),
                  store.read_table("overall"))
    _check_layout(_table(config, "region_matched"),
                  _summary_layout((("tissue", "tissue"), ("region_group", "region group"),
                                   ("prep", "prep"))),
                  store.read_table("region_matched"))


def test_the_per_crop_table_gives_each_crops_own_medians_in_the_stores_order(study):
    """table-per-crop: a row per crop of the store, in its order; the crop and its labels, then
    under 'median' the crop's median |H|, |d| and g, its bd-clip, and under 'share' its convex
    and protruding shares, each fmt of its own per-crop cell in an S column. An outlier
    candidate's name (one of the study's four) carries the dagger, and a median gap of exactly
    one working voxel (16 nm: four of the study's crops) the double dagger after it."""
    _, config, store = study
    candidates = set(store.read_table("outliers")["crop"])
    assert len(candidates) == 4
    at_floor = set(store.read_per_crop().query("gap_p50_nm == 16.0")["crop"])
    assert len(at_floor) == 4
    layout = [("", "crop", lambda r: escape_latex(r["crop"]) + (
                  paper.CANDIDATE_MARK if r["crop"] in candidates else "")),
              ("", "tissue", ("label", "tissue")),
              ("", "prep", ("label", "prep")), ("", "region group", ("label", "region_group")),
              ("median", _H, ("number", "abs_curvature_p50_nm-1")),
              ("median", _D, ("number", "abs_deviation_p50_nm")),
              ("median", _G, lambda r: _s_cell(_value(r, "gap_p50_nm")) + (
                  paper.GAP_FLOOR_TEX if r["crop"] in at_floor else "")),
              ("", "bd-clip", ("number", "gap_bounded_frac")),
              ("share", "convex", ("number", "frac_convex")),
              ("share", "protruding", ("number", "frac_protrusion"))]
    per_crop = store.read_per_crop()
    assert len(per_crop) == 55 and (per_crop["region_group"] == "").any()
    _check_layout(_table(config, "per_crop"), layout, per_crop)


def test_the_outlier_table_gives_the_crops_own_values_beside_its_ratios(study):
    """table-outliers: 'flagged on' names the channel that flagged the crop, as the site's table
    does (crop1118 is flagged on |d| alone, its |H| ratio 0.64 inside the thresholds); under |H|
    and |d|, 'crop' is the crop's own median (its per-crop row), 'x median' its ratio to the group
    median, 'group median' the group's; n the group's size. No unit over the three: the ratio
    has none (the caption gives them)."""
    _, config, store = study
    per_crop = store.read_per_crop().set_index("crop")
    outliers = store.read_table("outliers").set_index("crop")
    assert outliers.loc["crop1118", "channel"] == "d"
    assert outliers.loc["crop1044", "channel"] == "both"
    words = {"H": "$|H|$", "d": "$|d|$", "both": "$|H|$ and $|d|$"}
    # The groups name the quantity without a unit: a ratio sits under each beside two values.
    _H, _D = "$|H|$", "$|d|$"
    layout = [("", "crop", ("label", "crop")), ("", "tissue", ("label", "tissue")),
              ("", "region group", ("label", "region_group")), ("", "prep", ("label", "prep")),
              ("", "flagged on", lambda r: words[r["channel"]]),
              (_H, "crop", lambda r: _s_cell(_value(per_crop.loc[r["crop"]],
                                                     "abs_curvature_p50_nm-1"))),
              (_H, r"$\times$ median", ("number", "H_ratio")),
              (_H, "group median", ("number", "group_median_H")),
              (_D, "crop", lambda r: _s_cell(_value(per_crop.loc[r["crop"]],
                                                     "abs_deviation_p50_nm"))),
              (_D, r"$\times$ median", ("number", "d_ratio")),
              (_D, "group median", ("number", "group_median_d")),
              ("", "$n$", ("number", "group_n"))]
    _check_layout(_table(config, "outliers"), layout, store.read_table("outliers"))


def test_the_sensitivity_table_gives_all_crops_first_then_the_candidates_excluded(study):
    """table-sensitivity: 'all crops' holds n Chem/HPF and the three Chem/HPF ratios with every
    crop, 'candidates excluded' the same without the outlier candidates, its n marked '*' where
    the exclusion changed it."""
    _, config, store = study
    layout = [("", "tissue", ("label", "tissue")), ("", "region group", ("label", "region_group"))]
    for suffix, group in (("", "all crops"), ("_no_outliers", "candidates excluded")):
        mark = (lambda r: "*" if bool(r["n_changed"]) else "") if suffix else (lambda r: "")
        layout.append((group, "$n$ Chem/HPF", lambda r, s=suffix, m=mark: _pair(r, s) + m(r)))
        for metric, header in (("H", "$|H|$"), ("d", "$|d|$"), ("g", "$g$")):
            layout.append((group, header, ("number", f"{metric}_ratio_chem_over_hpf{suffix}")))
    frame = store.read_table("sensitivity")
    assert frame["n_changed"].astype(bool).any()   # the mark is exercised
    _check_layout(_table(config, "sensitivity"), layout, frame)


def test_the_effect_size_table_names_each_metric_and_keeps_its_two_intervals_apart(study):
    """table-effect-sizes: the metric 'H' is |H|, 'd' |d|, 'g' g (schema); the score interval's
    columns hold score95_lo/hi, the bootstrap interval's ci95_lo/hi, p the Mann-Whitney p and q
    its Benjamini-Hochberg q-value over the table."""
    _, config, store = study
    names = {"H": "$|H|$", "d": "$|d|$", "g": "$g$"}
    layout = [("", "tissue", ("label", "tissue")), ("", "region group", ("label", "region_group")),
              ("", "metric", lambda r: names[r["metric"]]),
              ("", "$n$ Chem/HPF", _pair),
              ("", r"$\delta$", ("number", "cliffs_delta")),
              ("score interval", "low", ("number", "score95_lo")),
              ("score interval", "high", ("number", "score95_hi")),
              ("bootstrap interval", "low", ("number", "ci95_lo")),
              ("bootstrap interval", "high", ("number", "ci95_hi")),
              ("", "$p$", ("number", "mann_whitney_p")),
              ("", "$q$", ("number", "mann_whitney_q"))]
    frame = store.read_table("effect_sizes")
    # The two intervals differ somewhere, or the test could not tell them apart.
    assert (frame["score95_lo"] != frame["ci95_lo"]).any()
    assert (frame["score95_hi"] != frame["ci95_hi"]).any()
    _check_layout(_table(config, "effect_sizes"), layout, frame)


def test_the_consilience_table_sets_metric_5_beside_metric_8_per_preparation(study):
    """table-consilience: the Voronoi gap (Metric 5) and the contact gap g (Metric 8), each
    Chem then HPF, both deltas, and 'agree' yes / no / n/a (empty: a prep has < 2 crops)."""
    _, config, store = study
    v5 = r"Voronoi gap, Metric 5 (\si{\nano\metre})"
    g8 = r"contact gap $g$, Metric 8 (\si{\nano\metre})"
    layout = [("", "tissue", ("label", "tissue")), ("", "region group", ("label", "region_group")),
              ("", "$n$ Chem/HPF", _pair),
              (v5, "Chem", ("number", "m5_chem_nm")), (v5, "HPF", ("number", "m5_hpf_nm")),
              (g8, "Chem", ("number", "m8_chem_nm")), (g8, "HPF", ("number", "m8_hpf_nm")),
              ("", r"$\delta$ Voronoi", ("number", "m5_delta")),
              ("", r"$\delta$ $g$", ("number", "m8_delta")),
              ("", "agree", lambda r: "n/a" if pd.isna(r["agree"])
               else "yes" if bool(r["agree"]) else "no")]
    frame = store.read_table("consilience")
    agree = frame["agree"]
    assert agree.isna().any() and (agree.dropna().astype(bool)).any() \
        and (~agree.dropna().astype(bool)).any()   # all three answers are exercised
    _check_layout(_table(config, "consilience"), layout, frame)


_SUITE_FLUSH = [(prep, stat) for prep in ("Chemical", "Rapid HPF")
                for stat in ("median", "low", "high")]


def _suite_layout():
    layout = [("", "region group", ("label", "group_value")), ("", "$n$ Chem/HPF", _pair)]
    for prep, group in (("chem", "Chemical"), ("hpf", "Rapid HPF")):
        for part, header in (("median", "median"), ("ci_lo", "low"), ("ci_hi", "high")):
            layout.append((group, header, ("number", f"{prep}_{part}")))
    layout += [("", r"$\delta$", ("number", "cliff_delta")), ("", "$p$", ("number", "mw_p")),
               ("", "$q$", ("number", "mw_q"))]
    return layout


def _suite_measures(table: Table) -> list[str]:
    """Each row's measure: the heading above it, or above the nearest row before it."""
    out, current = [], None
    for heading in table.headings:
        current = heading if heading is not None else current
        out.append(current)
    return out


def _check_suite(table: Table, frame: pd.DataFrame):
    """The suite table's rows against ``frame``, cell by cell, and its measures: one heading
    over each run of rows of one measure (a row starts a run where its store row's measure
    differs from the row before's), reading the suite's display label as the paper sets it."""
    from sitegen.render.paper import NATIVE_MARK, _measure_label
    from sitegen.suite_stats import display_label

    keys = [(str(c), str(lab)) for c, lab in zip(frame["column"], frame["label"])]
    starts = [i == 0 or keys[i] != keys[i - 1] for i in range(len(keys))]
    assert len(table.headings) == len(keys)
    assert [h is not None for h in table.headings] == starts
    measures = [m.removesuffix(NATIVE_MARK) for m in _suite_measures(table)]
    assert measures == [_measure_label(display_label(c, lab)) for c, lab in keys]
    _check_layout(table, _suite_layout(), frame, flush_right=_SUITE_FLUSH)


def _suite_rows(store) -> pd.DataFrame:
    """What table-suite-region shows, from the store's tables directly: the native
    region-group rows of each measure the matched statistics lack (the study's imported suite
    has no matched volume fractions), then the matched region-group rows."""
    native, matched = (store.read_table(f"suite_stats_{scope}") for scope in ("native", "matched"))
    native, matched = (t[t["group_type"] == "region_group"] for t in (native, matched))
    return pd.concat([native[~native["metric"].isin(set(matched["metric"]))], matched])


def test_the_suite_table_shows_the_region_group_rows_with_each_prep_under_its_name(study):
    """table-suite-region: only the suite statistics' region-group rows (OPTIONAL_TABLES: its
    tissue rows are on the site), at the matched voxel, with the native rows of a measure the
    matched statistics lack ahead of them, marked; Chemical's median and interval under
    'Chemical', Rapid HPF's under 'Rapid HPF', then delta, p and q."""
    from sitegen.render.paper import NATIVE_MARK

    _, config, store = study
    frame = store.read_table("suite_stats_matched")
    regional = frame[frame["group_type"] == "region_group"]
    assert 0 < len(regional) < len(frame)
    rows = _suite_rows(store)
    native = len(rows) - len(regional)
    # The study: its two volume fractions in each of its five region groups.
    assert native == 10 and set(rows["metric"].iloc[:native]) == {"volume_fraction"}
    table = _table(config, "suite_stats_matched")
    assert [NATIVE_MARK in m for m in _suite_measures(table)] == \
        [True] * native + [False] * len(regional)
    assert NATIVE_MARK + ": at each crop's native voxel" in (
        config.path("paper") / TABLE_FILES["suite_stats_matched"]).read_text(encoding="utf-8")
    _check_suite(table, rows)


def test_the_suite_tables_value_columns_are_flush_right_with_a_real_minus(study):
    """README: the suite table's value columns are flush right (each row has its own unit), and
    a negative number there is running text, so it starts with \\ensuremath{-}, not a hyphen."""
    config, store = _store_copy(study, "negative-suite")
    frame = store.read_table("suite_stats_matched")
    row = frame.index[frame["group_type"] == "region_group"][0]
    frame["chem_median"] = frame["chem_median"].astype(float)
    frame.loc[row, "chem_median"] = -0.00123
    store.write_table("suite_stats_matched", frame)
    render_paper(config, store, config.path("paper"))
    table = _table(config, "suite_stats_matched")
    values = [i for i, (g, _) in enumerate(table.columns) if g in ("Chemical", "Rapid HPF")]
    assert len(values) == 6 and all(table.spec[i] == "r" for i in values)
    rows = _suite_rows(store)
    first_matched = len(rows) - int((frame["group_type"] == "region_group").sum())
    assert table.rows[first_matched][values[0]] == r"\ensuremath{-}0.00123"
    _check_suite(table, rows)


# ---------------------------------------------------------------------------------------------
# Column specifiers and rules
# ---------------------------------------------------------------------------------------------

def _expected_format(cells) -> str:
    """siunitx table-format for the plain numbers among ``cells``, computed here: a sign if any
    is negative, the most integer digits, the most decimals."""
    numbers = [c for c in cells if _plain_number(c)]
    sign = "-" if any(c.startswith("-") for c in numbers) else ""
    ints = max(len(c.lstrip("-").split(".")[0]) for c in numbers)
    decimals = max(len(c.split(".")[1]) if "." in c else 0 for c in numbers)
    return f"{sign}{ints}.{decimals}"


_LOCKS = ("round-mode=none", "group-digits=none", "output-decimal-marker={.}",
          "drop-zero-decimal=false", "minimum-integer-digits=0", "minimum-decimal-digits=0")


@pytest.mark.parametrize("name", sorted(TABLE_FILES))
def test_every_s_column_is_as_wide_as_its_numbers_and_locks_siunitx(study, name):
    """Each S column's table-format fits every number in it (sign, integer digits, decimals),
    and locks the options README names (no rounding, no grouping, '.' as the decimal marker, no
    padding), whatever the manuscript's \\sisetup."""
    _, config, _ = study
    table = _table(config, name)
    s_columns = [j for j, spec in enumerate(table.spec) if spec.startswith("S[")]
    assert s_columns
    for j in s_columns:
        options = table.spec[j][2:-1].split(",")
        cells = [row[j] for row in table.rows]
        assert options[0] == f"table-format={_expected_format(cells)}", (name, table.columns[j])
        for lock in _LOCKS:
            assert lock in options, (name, lock)


def test_the_rules_under_the_group_headers_span_exactly_their_columns(study):
    """\\cmidrule(lr){a-b} under each group header covers the run of columns (1-based) that the
    group's \\multicolumn spans; in table-overall |H| is columns 4-6 after tissue, prep and n."""
    _, config, _ = study
    for name in TABLE_FILES:
        table = _table(config, name)
        runs = []
        for j, (group, _) in enumerate(table.columns, start=1):
            if group and runs and runs[-1][0] == group and runs[-1][2] == j - 1:
                runs[-1][2] = j
            elif group:
                runs.append([group, j, j])
        assert [(str(a), str(b)) for _, a, b in runs] == table.cmidrules, name
    assert _table(config, "overall").cmidrules[0] == ("4", "6")


def test_group_spans_are_runs_of_adjacent_columns():
    """_group_spans: a group header spans a *run*; the same group name again after another
    column starts a new span (it is not merged across the column between)."""
    def col(group):
        return paper.Column("h", True, lambda r: None, group=group)

    spans = paper._group_spans([col("a"), col("a"), col(""), col("a"), col("b")])
    assert spans == [("a", 1, 2), ("a", 4, 4), ("b", 5, 5)]


# ---------------------------------------------------------------------------------------------
# Catalog texts and empty tables
# ---------------------------------------------------------------------------------------------

_NAME = "Lobule_3 & 50% #2"


def test_every_catalog_text_in_a_table_is_escaped_and_the_anatomy_column_wraps(study):
    """Tissue, region group and anatomy texts reach every table through escape_latex (a region
    group 'Lobule_3 & 50% #2' printed raw would split the row and comment out its rest), the
    suite table's region group too; the outlier table's anatomy column wraps in 3.2 cm, ragged
    right."""
    config, store = _store_copy(study, "specials")
    per_crop = store.read_per_crop()
    crop = store.read_table("outliers")["crop"].iloc[0]
    group = per_crop.loc[per_crop["crop"] == crop, "region_group"].iloc[0]
    per_crop.loc[per_crop["region_group"] == group, "region_group"] = _NAME
    per_crop.loc[per_crop["crop"] == crop, "anatomy"] = "near a {sinusoid} ~ 5 um_x"
    store.write_per_crop(per_crop)
    from paper_support import aggregate

    aggregate(store)
    for scope in ("native", "matched"):   # the table shows rows of both
        suite = store.read_table(f"suite_stats_{scope}")
        regional = suite["group_type"] == "region_group"
        suite.loc[regional, "group_value"] = (suite.loc[regional, "group_value"].astype(str)
                                              + " & co_1")
        store.write_table(f"suite_stats_{scope}", suite)
    render_paper(config, store, config.path("paper"))
    escaped = escape_latex(_NAME)
    assert escaped == r"Lobule\_3 \& 50\% \#2"
    for name, column in (("overall", None), ("region_matched", 1), ("outliers", 2),
                         ("sensitivity", 1), ("effect_sizes", 1)):
        table = _table(config, name)
        if column is not None:
            assert escaped in [row[column] for row in table.rows], name
        assert all(len(row) == len(table.columns) for row in table.rows), name
    outliers = _table(config, "outliers")
    j = [h for _, h in outliers.columns].index("anatomy")
    assert outliers.spec[j] == r">{\raggedright\arraybackslash}p{3.2cm}"
    assert outliers.rows[0][j] == r"near a \{sinusoid\} \textasciitilde{} 5 um\_x"
    table = _table(config, "suite_stats_matched")
    assert table.rows and all(row[0].endswith(r" \& co\_1") for row in table.rows)


def test_an_effect_size_metric_outside_the_three_is_written_as_escaped_text(study):
    """A metric the table has no symbol for is printed as its name, escaped like any text."""
    config, store = _store_copy(study, "metric-name")
    frame = store.read_table("effect_sizes")
    frame["metric"] = frame["metric"].astype(object)
    frame.loc[frame.index[0], "metric"] = "g_50%"
    store.write_table("effect_sizes", frame)
    render_paper(config, store, config.path("paper"))
    assert _table(config, "effect_sizes").rows[0][2] == r"g\_50\%"


def test_an_empty_table_says_so_in_one_escaped_note_across_all_its_columns(study):
    """With no outlier candidate the table is headers and one note spanning every column; the
    note is escaped LaTeX text (its range's en dash becomes \\textendash{}, as
    empty_table_text's docstring says)."""
    config, store = _store_copy(study, "no-outliers")
    store.write_table("outliers", store.read_table("outliers").iloc[0:0])
    render_paper(config, store, config.path("paper"))
    text = (config.path("paper") / TABLE_FILES["outliers"]).read_text(encoding="utf-8")
    table = Table(text)
    notes = re.findall(r"\\multicolumn\{(\d+)\}\{p\{0\.8\\linewidth\}\}\{\\emph\{(.*)\}\}\\\\", text)
    assert len(notes) == 1
    span, note = notes[0]
    assert int(span) == len(table.columns)
    assert note.startswith("No crop flagged: ")
    assert r"0.60\textendash{}1.70 times" in note and "\u2013" not in text


def test_a_suite_table_without_region_group_rows_is_a_note_and_the_flag_says_so(study):
    """A store whose suite statistics hold tissue rows only: table-suite-region is a note
    ('No rows'), not a longtable, and numbers.tex says \\SitegenSuiteRegionRowsfalse, so the
    methods section points to the site instead of a table without a label."""
    config, store = _store_copy(study, "no-region-rows")
    for scope in ("native", "matched"):
        frame = store.read_table(f"suite_stats_{scope}")
        store.write_table(f"suite_stats_{scope}", frame[frame["group_type"] != "region_group"])
    render_paper(config, store, config.path("paper"))
    out = config.path("paper")
    assert "No rows: no group qualifies." in (out / TABLE_FILES["suite_stats_matched"]).read_text(
        encoding="utf-8")
    lines = (out / NUMBERS_FILE).read_text(encoding="utf-8").splitlines()
    assert r"\SitegenSuiteRegionRowsfalse" in lines and r"\SitegenSuiteRegionRowstrue" not in lines


# ---------------------------------------------------------------------------------------------
# numbers.tex
# ---------------------------------------------------------------------------------------------

def test_the_bm_flag_is_false_for_a_configuration_without_basement_membrane(study):
    """\\ifSitegenEcsHasBm: true only when [data] ecs_classes holds 'bm'."""
    from sitegen.config import parse_config

    tmp, _, store = study
    config = parse_config({"paths": {"results": str(store.root), "paper": str(tmp / "ecs-only"),
                                     "catalog": str(study[1].path("catalog"))},
                           "data": {"ecs_classes": ["ecs"]}}, root=tmp, where="test config")
    render_paper(config, store, config.path("paper"))
    lines = (config.path("paper") / NUMBERS_FILE).read_text(encoding="utf-8").splitlines()
    assert r"\SitegenEcsHasBmfalse" in lines and r"\SitegenEcsHasBmtrue" not in lines


def test_a_store_with_imported_and_computed_suite_rows_counts_as_imported(study):
    """suite_origin 'mixed' (some rows carry extrema_area_um2, some do not): some densities are
    the study's, so \\ifSitegenSuiteImported is true."""
    config, store = _store_copy(study, "mixed-suite")
    tables = {name: store.read_suite(name) for name in store.list_suite()}
    topology = tables["native_topology"]
    topology["extrema_area_um2"] = pd.Series([float("nan")] * len(topology), dtype=float)
    topology.loc[topology.index[0], "extrema_area_um2"] = 12.5
    store.write_suite(tables)
    from paper_support import aggregate

    aggregate(store)   # the tables of these rows, as a build computes them (else paper refuses)
    from sitegen.render.views import suite_origin

    assert suite_origin(store.read_suite("native_topology")) == "mixed"
    render_paper(config, store, config.path("paper"))
    lines = (config.path("paper") / NUMBERS_FILE).read_text(encoding="utf-8").splitlines()
    assert r"\SitegenSuiteImportedtrue" in lines


def test_the_calibrated_flag_follows_the_count_the_stores_numbers_were_computed_with(study):
    """render_paper quotes the parameters the store's crops record (quoted_parameters), and
    \\ifSitegenCalibratedCount follows the same: every crop computed with the calibrated count
    under a configuration that now says 'published' still reads calibrated."""
    config, store = _store_copy(study, "recorded-calibrated")
    assert config.analysis.protrusion_iterations == "published"
    manifest = store.read_manifest()
    for crop in store.read_per_crop()["crop"]:
        manifest["crops"][crop] = {"params": {"protrusion_iterations": "calibrated"}}
    store.write_manifest(manifest)
    render_paper(config, store, config.path("paper"))
    lines = (config.path("paper") / NUMBERS_FILE).read_text(encoding="utf-8").splitlines()
    assert r"\SitegenCalibratedCounttrue" in lines


def test_a_prefixed_set_writes_its_macros_without_the_sections_switches(study):
    """[paper] macro_prefix: numbers.tex holds the prefixed number macros and one flag of its
    own (whether its numbers-suite.tex is there); the section's \\newif switches and
    \\SitegenSuiteTable belong to the unprefixed set (a second \\newif of one of them would
    overwrite the first set's flags)."""
    import dataclasses as dc

    from sitegen.config import PaperConfig

    tmp, config, store = study
    supp = dc.replace(study_config(tmp / "supp", store), paper=PaperConfig(macro_prefix="Supp"))
    render_paper(supp, store, supp.path("paper"))
    text = (supp.path("paper") / NUMBERS_FILE).read_text(encoding="utf-8")
    assert r"\newcommand{\SuppNCrops}" in text
    assert r"\newcommand{\SuppNCrops}" in text and "SitegenSuiteTable" not in text
    assert re.findall(r"\\newif\\if\w+", text) == [r"\newif\ifSuppSitegenSuiteNumbers"]


def _quantity(**kw):
    base = dict(macro="Foo", kind="count", value=3.0, text="3", what="w", origin="table",
                table="overall", key=("Liver", "Chemical"), column="n_crops")
    return Quantity(**{**base, **kw})


def test_each_macro_has_one_comment_line_naming_its_whole_identity():
    """A quantity's description on several lines stays one comment line (a newline would end the
    comment and put the rest into the document), naming table, row key and column."""
    text = numbers_tex([_quantity(what="first line\nsecond  line")], measured=False)
    lines = text.splitlines()
    i = lines.index(r"\newcommand{\Foo}{3}")
    assert lines[i - 1] == "% first line second line [table=overall key=Liver|Chemical column=n_crops]"


def test_a_site_address_with_a_query_is_quoted():
    """_SAFE_URL leaves out only the characters TeX cannot hold (% # ~ & \\ { } ^ and spaces): an
    address with a query string ('?', '=', '+') is kept."""
    lines = numbers_tex([], measured=False, site_url="https://x.org/ecs/?v=2+b").splitlines()
    assert r"\providecommand{\SitegenSiteUrl}{https://x.org/ecs/?v=2+b}" in lines


# ---------------------------------------------------------------------------------------------
# The LaTeX log and compile_pdf (a stand-in latexmk: no TeX needed)
# ---------------------------------------------------------------------------------------------

def test_the_log_check_names_errors_and_floats_too_large_each_with_its_next_line():
    """latex_log_problems: a '! ' error line and a 'Float too large for page' line are problems,
    each quoted with the line after it (where TeX says which input line)."""
    log = ("This is pdfTeX\n"
           "! Missing $ inserted.\n"
           "l.12 a_b\n"
           "LaTeX Warning: Float too large for page by 40.0pt on input line 80.\n"
           "[3]\n"
           "Overfull \\hbox (1.0pt too wide) in paragraph\n")
    assert latex_log_problems(log) == [
        "! Missing $ inserted. l.12 a_b",
        "LaTeX Warning: Float too large for page by 40.0pt on input line 80. [3]"]


def test_the_log_warnings_are_each_one_line_named_by_the_file_tex_was_reading():
    """latex_log_warnings: what TeX warned of on the page, each on one line (a package's and a
    font's continuation lines joined, their "(name)" dropped) and named by the innermost file
    open in the log's parentheses; a box's contents (which may hold a parenthesis alone) are
    not read as files; underfull boxes, rerun requests (on a warning's first line or its
    continuation, LaTeX's, rerunfilecheck's, biblatex's) and the problems of
    latex_log_problems are left out."""
    from sitegen.render.latexmk import latex_log_warnings

    log = ("This is pdfTeX\n"
           "(./wrapper.tex (/usr/share/texlive/texmf-dist/tex/latex/base/article.cls\n"
           "Document Class: article\n"
           ") (/work/out/numbers.tex)\n"
           "(./methods.tex\n"
           "Overfull \\hbox (3.5pt too wide) in paragraph at lines 40--42\n"
           "[]\\T1/lmr/m/n/10 a lone paren ( here\n"
           " []\n"
           "\n"
           "Underfull \\hbox (badness 10000) in paragraph at lines 50--51\n"
           "[]\\T1/lmr/m/n/10 another ) alone\n"
           "\n"
           "LaTeX Font Warning: Font shape `T1/lmr/bx/sc' undefined\n"
           "(Font)              using `T1/lmr/bx/n' instead on input line 65.\n"
           "\n"
           "Missing character: There is no \u2603 in font lmr10!\n"
           "(/work/out/table-overall.tex\n"
           "Package siunitx Warning: Something odd\n"
           "(siunitx)                on input line 3.\n"
           ")\n"
           "LaTeX Warning: Reference `tab:x' on page 2 undefined on input line 70.\n"
           ")\n"
           "LaTeX Warning: Label(s) may have changed. Rerun to get cross-references right.\n"
           "Package rerunfilecheck Warning: File `wrapper.out' has changed.\n"
           "(rerunfilecheck)                Rerun to get outlines right\n"
           "(rerunfilecheck)                or use package `bookmark'.\n"
           "Package biblatex Warning: Please (re)run Biber on the file:\n"
           "(biblatex)                wrapper\n"
           "Overfull \\vbox (2.0pt too high) has occurred while \\output is active\n"
           "\n"
           "LaTeX Warning: You have requested package `x',\n"
           "               but the package provides `y'.\n"
           "\n"
           "(babel) (\n"
           "Class article Warning: Odd size\n"
           "(/usr/share/texlive/texmf-dist/tex/latex/base/size10.clo\n"
           "Class article Warning: Inside a class file\n"
           ")\n"
           ")\n"
           "LaTeX Warning: The lone parenthesis closed, the wrapper is still open.\n"
           "\n"
           ")\n"
           "LaTeX Warning: After the last file closed.\n")
    assert latex_log_warnings(log) == [
        "methods.tex: Overfull \\hbox (3.5pt too wide) in paragraph at lines 40--42",
        "methods.tex: LaTeX Font Warning: Font shape `T1/lmr/bx/sc' undefined using "
        "`T1/lmr/bx/n' instead on input line 65.",
        "methods.tex: Missing character: There is no \u2603 in font lmr10!",
        "table-overall.tex: Package siunitx Warning: Something odd on input line 3.",
        "wrapper.tex: Overfull \\vbox (2.0pt too high) has occurred while \\output is active",
        # A LaTeX warning's continuation, indented; "(babel)" and a lone "(" open nothing that
        # is a file; a class's warning inside a file of TeX's own is named by its whole path.
        "wrapper.tex: LaTeX Warning: You have requested package `x', but the package provides "
        "`y'.",
        "wrapper.tex: Class article Warning: Odd size",
        "/usr/share/texlive/texmf-dist/tex/latex/base/size10.clo: Class article Warning: Inside "
        "a class file",
        "wrapper.tex: LaTeX Warning: The lone parenthesis closed, the wrapper is still open.",
        # After every file has closed (the log's end), no file is named.
        "LaTeX Warning: After the last file closed."]


def _fake_latexmk(tmp_path, monkeypatch, *, log: str | None, exit_code: int) -> Path:
    """A latexmk that records its working folder, writes ``log`` as wrapper.log into -outdir and
    exits with ``exit_code``."""
    script = tmp_path / "bin" / "latexmk"
    script.parent.mkdir(parents=True, exist_ok=True)
    record = tmp_path / "cwd.txt"
    lines = ["#!/bin/sh", f'pwd > "{record}"',
             'for a in "$@"; do case "$a" in -outdir=*) out="${a#-outdir=}";; esac; done']
    if log is not None:
        (tmp_path / "log.txt").write_text(log, encoding="utf-8")
        lines.append(f'cp "{tmp_path / "log.txt"}" "$out/wrapper.log"')
    lines.append(f"exit {exit_code}")
    script.write_text("\n".join(lines) + "\n")
    script.chmod(script.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setattr(latexmk.shutil, "which", lambda name: str(script) if name == "latexmk" else None)
    return record


def _generated(tmp_path, name="generated") -> Path:
    out = tmp_path / "doc" / name
    out.mkdir(parents=True)
    (out / NUMBERS_FILE).write_text("% numbers\n", encoding="utf-8")
    return out


def test_a_compile_that_exits_zero_with_an_error_in_its_log_fails(tmp_path, monkeypatch):
    """compile_pdf fails when the log holds an error even if latexmk exited 0, and when latexmk
    fails with a clean log; the message quotes the log's problem."""
    out = _generated(tmp_path)
    _fake_latexmk(tmp_path, monkeypatch, log="! Undefined control sequence.\nl.3 \\Nope\n",
                  exit_code=0)
    with pytest.raises(PaperError, match=r"failed \(exit 0\).*Undefined control sequence"):
        compile_pdf(out, paper_dir=latexmk.PAPER_DIR)
    _fake_latexmk(tmp_path, monkeypatch, log="all fine\n", exit_code=12)
    with pytest.raises(PaperError, match=r"failed \(exit 12\)"):
        compile_pdf(out, paper_dir=latexmk.PAPER_DIR)
    _fake_latexmk(tmp_path, monkeypatch, log="all fine\n", exit_code=0)
    assert compile_pdf(out, paper_dir=latexmk.PAPER_DIR) == out.resolve() / "wrapper.pdf"


def test_a_wrapper_beside_the_generated_folder_is_the_one_compiled(tmp_path, monkeypatch):
    """compile_pdf's paper_dir defaults to the generated folder's parent when that holds a
    wrapper.tex (a manuscript's own), else the repository's paper/."""
    out = _generated(tmp_path)
    record = _fake_latexmk(tmp_path, monkeypatch, log="", exit_code=0)
    compile_pdf(out)
    assert Path(record.read_text().strip()).resolve() == latexmk.PAPER_DIR.resolve()
    (out.parent / "wrapper.tex").write_text("% the manuscript's own\n", encoding="utf-8")
    compile_pdf(out)
    assert Path(record.read_text().strip()).resolve() == out.parent.resolve()


def test_a_generated_folder_whose_path_holds_a_space_is_refused_before_tex_runs(tmp_path,
                                                                                 monkeypatch):
    """TeX cannot take a file name with a space: compile_pdf says so (naming the folder) and
    never starts latexmk."""
    out = _generated(tmp_path, name="my generated")
    record = _fake_latexmk(tmp_path, monkeypatch, log="", exit_code=0)
    with pytest.raises(PaperError, match="holds a space or a LaTeX special"):
        compile_pdf(out, paper_dir=latexmk.PAPER_DIR)
    assert not record.exists()


def test_an_unknown_engine_is_a_paper_error_naming_the_known_ones(tmp_path):
    with pytest.raises(PaperError, match=r"unknown TeX engine 'context' \(one of pdflatex, "
                                         r"lualatex, xelatex\)"):
        compile_pdf(tmp_path, engine="context")


# ---------------------------------------------------------------------------------------------
# records.field_differences
# ---------------------------------------------------------------------------------------------

def test_a_field_recorded_as_null_differs_from_one_not_recorded():
    """'"<absent>"' where one record lacks the field: a recorded null is a value, not an
    absence, and each side is JSON text."""
    assert field_differences({"a": None}, {}, "analysis.") == [("analysis.a", "null", '"<absent>"')]
    assert field_differences({}, {"a": None}, "analysis.") == [("analysis.a", '"<absent>"', "null")]
    assert field_differences({"a": 1, "b": [1, 2]}, {"a": 1, "b": (1, 2)}, "analysis.") == []


def test_an_empty_record_lacks_every_field_and_any_mapping_is_a_record():
    """An empty recorded mapping holds no field (each current one is absent from it, not the
    whole record a value of its own), and a read-only mapping compares as the dict it wraps."""
    assert field_differences({}, {"x": 1, "y": {"z": 2}}, "suite.") == [
        ("suite.x", '"<absent>"', "1"), ("suite.y.z", '"<absent>"', "2")]
    assert field_differences(MappingProxyType({"x": 1}), {"x": 1}, "suite.") == []


# ---------------------------------------------------------------------------------------------
# schema: units, types and keys
# ---------------------------------------------------------------------------------------------

def _all_tables():
    from sitegen.schema import PER_CROP_COLUMNS, SUITE_COLUMNS, TABLE_COLUMNS

    return {"per_crop": PER_CROP_COLUMNS, **TABLE_COLUMNS, **SUITE_COLUMNS}


def test_every_unit_is_one_of_the_schemas_documented_units():
    """The module docstring's list: nm, 1/nm, nm^2, nm^3, um^2, um^3, 1/um^2, 1/um^3, 1,
    count, text, and ROW_UNIT."""
    from sitegen.schema import ROW_UNIT

    known = {"nm", "1/nm", "nm^2", "nm^3", "um^2", "um^3", "1/um^2", "1/um^3", "1", "count",
             "text", ROW_UNIT}
    bad = [(t, n, c.unit) for t, cols in _all_tables().items() for n, c in cols.items()
           if c.unit not in known]
    assert bad == []


#: A column's name states its unit (the published names are the contract: gap_p50_nm,
#: curvature_p50_nm-1, cell_density_per_um3 ...), checked in this order.
_NAME_UNITS = [(r"_nm-1$", "1/nm"), (r"_per_nm$", "1/nm"), (r"_per_um2$", "1/um^2"),
               (r"_per_um3$", "1/um^3"), (r"_nm$", "nm"), (r"_nm_p\d+$", "nm"),
               (r"_nm2$", "nm^2"), (r"_nm3$", "nm^3"), (r"_um2$", "um^2"), (r"_um3$", "um^3"),
               (r"(^|_)frac(tion)?(_|$)", "1"), (r"_over_", "1"), (r"_ratio", "1"),
               (r"(^|_)delta$", "1")]


def test_each_columns_unit_is_the_one_its_name_states():
    """voxel_nm is in nm, abs_deviation_p50_nm in nm, gap_bounded_frac and every fraction
    dimensionless, a ratio (H_ratio_chem_over_hpf, m5_over_m8_chem) dimensionless, a density per
    um^3 in 1/um^3."""
    wrong = []
    for table, cols in _all_tables().items():
        for name, col in cols.items():
            for pattern, unit in _NAME_UNITS:
                if re.search(pattern, name):
                    if col.unit != unit:
                        wrong.append((table, name, col.unit, unit))
                    break
    assert wrong == []


def test_counts_are_integers_and_integers_counts():
    """A column whose unit is 'count' is parsed as int (n_crops, group_n, patch_faces,
    edt_voxels ...: shown and written without decimals), and an int column is a count; a text
    column is a str."""
    wrong = [(t, n, c.unit, c.dtype) for t, cols in _all_tables().items()
             for n, c in cols.items()
             if (c.unit == "count") != (c.dtype == "int") or (c.unit == "text" and c.dtype != "str")]
    assert wrong == []


@pytest.mark.parametrize("table", ["overall", "overall_no_outliers", "region_matched",
                                   "region_matched_no_outliers"])
def test_a_summary_statistic_has_the_unit_of_the_column_it_summarises(table):
    """The median, Q1 and Q3 across crops of a per-crop column are in that column's unit."""
    from sitegen.schema import PER_CROP_COLUMNS, SUMMARY_COLUMNS, TABLE_COLUMNS

    cols = TABLE_COLUMNS[table]
    assert cols["n_crops"].dtype == "int"
    for name in SUMMARY_COLUMNS:
        for part in ("median", "iqr_lo", "iqr_hi"):
            assert cols[f"{name}_{part}"].unit == PER_CROP_COLUMNS[name].unit, (name, part)


def test_the_no_outlier_tables_say_their_candidates_are_excluded():
    """Each statistic of overall_no_outliers / region_matched_no_outliers says that the outlier
    candidates are excluded (its tooltip and CSV documentation), unlike the table with them."""
    from sitegen.schema import TABLE_COLUMNS

    for table in ("overall", "region_matched"):
        for name, col in TABLE_COLUMNS[f"{table}_no_outliers"].items():
            if name in ("tissue", "prep", "region_group"):
                continue
            assert "excluded" in col.meaning, (table, name)
            assert "excluded" not in TABLE_COLUMNS[table][name].meaning, (table, name)


def test_the_suite_statistics_of_a_measure_are_in_the_rows_unit():
    """suite_stats_*: the medians, intervals and the difference are in each row's measure's own
    unit (ROW_UNIT), never one fixed unit; U, p, q and delta are dimensionless."""
    from sitegen.schema import ROW_UNIT, SUITE_TABLE_COLUMNS

    for table in ("suite_stats_native", "suite_stats_matched"):
        cols = SUITE_TABLE_COLUMNS[table]
        for prefix in ("chem", "hpf", "diff"):
            for part in ("median", "ci_lo", "ci_hi"):
                assert cols[f"{prefix}_{part}"].unit == ROW_UNIT, (table, prefix, part)
        for name in ("mw_u", "mw_p", "mw_q", "cliff_delta"):
            assert (cols[name].unit, cols[name].dtype) == ("1", "float"), (table, name)


def test_a_half_integer_mann_whitney_u_round_trips_through_the_store(tmp_path):
    """U counts ties as 1/2 (its meaning), so the store keeps 2.5 as 2.5."""
    from sitegen.schema import SUITE_TABLE_COLUMNS

    row = {c: ("x" if col.dtype == "str" else 1 if col.dtype == "int" else 0.5)
           for c, col in SUITE_TABLE_COLUMNS["suite_stats_native"].items()}
    row["mw_u"] = 2.5
    store = Store(tmp_path)
    store.write_table("suite_stats_native", pd.DataFrame([row]))
    assert store.read_table("suite_stats_native")["mw_u"].tolist() == [2.5]


def test_every_column_the_suite_writes_for_a_crop_is_documented_under_its_table():
    """sitegen.analysis.suite.suite_rows on a small two-cell crop: each of its ten tables'
    columns is in SUITE_COLUMNS under that table's name (the matched scope's voxel columns under
    matched_* alone), so the store parses it by the schema and the site can say what it is."""
    import numpy as np

    from sitegen.analysis.suite import suite_rows
    from sitegen.schema import SUITE_COLUMNS

    cells = np.zeros((24, 24, 24), np.int32)
    cells[4:20, 4:11, 4:20] = 1
    cells[4:20, 13:20, 4:20] = 2
    rows = suite_rows(cells, cells == 0, (16.0, 16.0, 16.0))
    assert sorted(rows) == sorted(SUITE_COLUMNS)
    for name, row in rows.items():
        assert [c for c in row if c not in SUITE_COLUMNS[name]] == [], name
    for name, cols in SUITE_COLUMNS.items():
        matched = {"native_voxel_nm", "analysis_voxel_nm", "coarse"} <= set(cols)
        assert matched == name.startswith("matched_"), name


def test_the_key_columns_identify_each_row_and_follow_the_tables_column_order(study):
    """TABLE_KEYS: a row's key (its values joined by '|', the site's data-key) is unique in its
    table, and the key columns are in the order the table carries them."""
    from sitegen.schema import TABLE_COLUMNS, TABLE_KEYS

    _, _, store = study
    for table, keys in TABLE_KEYS.items():
        if table in TABLE_COLUMNS:
            order = list(TABLE_COLUMNS[table])
            assert [order.index(k) for k in keys] == sorted(order.index(k) for k in keys), table
        frame = store.read_per_crop() if table == "per_crop" else (
            store.read_table(table) if table in store.list_tables() else store.read_suite(table))
        if frame is None or frame.empty:
            continue
        joined = frame[list(keys)].astype(str).agg("|".join, axis=1)
        assert joined.is_unique, table


def test_an_anatomy_equal_to_its_region_group_but_for_spaces_adds_no_column(study):
    """_anatomy_adds_nothing compares the two texts without their surrounding spaces: a region
    group written 'Hepatocyte lateral ' in the per-crop table is the anatomy 'Hepatocyte
    lateral', so the outlier table still leaves the anatomy column out."""
    from paper_support import aggregate

    config, store = _store_copy(study, "spaced-group")
    per_crop = store.read_per_crop()
    crop = store.read_table("outliers")["crop"].iloc[0]
    group = per_crop.loc[per_crop["crop"] == crop, "region_group"].iloc[0]
    flagged = store.read_table("outliers")["crop"]
    assert (per_crop.set_index("crop").loc[flagged, "anatomy"]
            == per_crop.set_index("crop").loc[flagged, "region_group"]).all()
    per_crop.loc[per_crop["region_group"] == group, "region_group"] = group + " "
    store.write_per_crop(per_crop)
    aggregate(store)
    assert crop in set(store.read_table("outliers")["crop"])
    render_paper(config, store, config.path("paper"))
    assert "anatomy" not in [h for _, h in _table(config, "outliers").columns]


def test_a_store_without_its_aggregate_tables_is_refused_with_the_step_that_makes_them(study,
                                                                                       tmp_path):
    """render_paper on a store lacking aggregate tables names the missing tables; with per-crop
    rows the fix is `sitegen build --render-only`, without any the analysis has to run first."""
    from sitegen.errors import StoreError
    from sitegen.render.quantities import QUANTITY_TABLES

    _, config, study_store_ = study
    bare = Store(tmp_path / "bare")
    bare.root.mkdir()
    shutil.copyfile(study_store_.per_crop_path, bare.per_crop_path)
    with pytest.raises(StoreError) as info:
        render_paper(config, bare, tmp_path / "out")
    message = str(info.value)
    assert all(name in message for name in QUANTITY_TABLES)
    assert "`sitegen build --render-only` computes them" in message
    empty = Store(tmp_path / "empty")
    empty.root.mkdir()
    with pytest.raises(StoreError, match=r"no per-crop table either: run `sitegen build` first"):
        render_paper(config, empty, tmp_path / "out2")


def test_sitegen_paper_computes_the_tables_of_a_store_of_rows_alone(study, tmp_path, capsys):
    """A fresh clone's study store has per-crop rows and no tables: ``sitegen paper`` computes
    them first, says so, and writes the same files as a render from the tables a build wrote
    (the fixture's). A store with tables is taken as it is: the second run computes nothing."""
    from sitegen.cli import main
    from sitegen.store import SUITE_DIR

    _, config, store = study
    bare = Store(tmp_path / "results")
    bare.root.mkdir()
    shutil.copyfile(store.per_crop_path, bare.per_crop_path)
    shutil.copytree(store.root / SUITE_DIR, bare.root / SUITE_DIR)
    assert not bare.list_tables()
    toml = tmp_path / "sitegen.toml"
    toml.write_text(f'[paths]\nresults = "{bare.root.as_posix()}"\n'
                    f'paper = "{(tmp_path / "generated").as_posix()}"\n'
                    f'catalog = "{config.path("catalog").as_posix()}"\n'
                    '[data]\necs_classes = ["ecs", "bm"]\n', encoding="utf-8")
    assert main(["paper", "--config", str(toml)]) == 0
    err = capsys.readouterr().err
    assert "has per-crop rows but no aggregate tables yet: computing them first" in err, err
    assert sorted(bare.list_tables()) == sorted(store.list_tables())
    for name in store.list_tables():
        pd.testing.assert_frame_equal(bare.read_table(name), store.read_table(name))
    written = sorted(p.name for p in (tmp_path / "generated").iterdir())
    assert written == sorted(p.name for p in config.path("paper").iterdir())

    def body(path):
        # The header and quantities.json name the store by its folder; all else is the same.
        return [line for line in path.read_text(encoding="utf-8").splitlines()
                if not line.startswith(("% Generated by `sitegen paper` from the results store",
                                        ' "store": '))]

    for name in written:
        if name != paper.STAMP_FILE:  # the stamp holds the files' hashes, so it differs with them
            assert body(tmp_path / "generated" / name) == body(config.path("paper") / name), name
    assert main(["paper", "--config", str(toml)]) == 0
    assert "computing them first" not in capsys.readouterr().err
