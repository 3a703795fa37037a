"""``sitegen check``: is what was published still what the store says?

:func:`check` returns one line per problem (empty: all is well); :func:`run_check` prints them and
gives the exit status. It looks at five things, each from files alone (it renders nothing):

1. **Staleness.** ``site/`` and ``paper/generated/`` each hold a stamp (:mod:`sitegen.render.stamp`)
   with the SHA-256 of every store file they were rendered from; a store file that changed,
   appeared or disappeared since makes that output stale, and the line names the output and the
   files. An output older than the store (a store touched or copied after the render) is stale
   too, and the line says the content is the same; an output without a stamp is a render that
   did not finish (both renderers write their stamp last). The stamp also holds the digest of
   every file the renderer wrote: one edited, corrupted or deleted since is named.
2. **Paper numbers.** Every macro of ``numbers.tex`` must equal ``fmt`` of the store value of its
   quantity, recomputed now (:func:`sitegen.render.quantities.collect_quantities`).
3. **Site numbers.** Every number the site marks with the sync attributes (``data-table`` /
   ``data-key`` / ``data-column``, ``data-figure`` / ``data-field``, ``data-count-of``) must equal
   the paper's macro of the same quantity, character for character; a marked number the paper has
   no macro for must equal ``fmt`` of its store value.
4. **Provenance.** The store's per-crop rows must be the catalog's crops with the catalog's labels,
   and each crop's manifest entry must record the source, parameters and analysis code the build
   would use now, for Metric 8 and for the wider suite (the same identities
   :func:`sitegen.freshness.crop_fingerprint` and :func:`sitegen.freshness.suite_fingerprint`
   hash), and a
   local crop's files must still be those it was analysed from (:func:`sitegen.io.data_record`;
   check stays offline, so a remote crop's data are compared by the next build alone). A store
   without per-crop manifest entries (the published table alone, for a render-only build) has no
   recorded provenance: only its rows are checked.
5. **Copies.** The site's downloads (the tables' CSV files) and meshes (the GLBs) must be the
   store's files byte for byte.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections import defaultdict
from dataclasses import dataclass
from html.parser import HTMLParser
from pathlib import Path
from typing import Any, Mapping, TextIO

from sitegen.config import Config
from sitegen.errors import SitegenError, StoreError
from sitegen.render.latexmk import PDF_FILE, pdf_staleness
from sitegen.render.paper import (NUMBERS_FILE, QUANTITIES_FILE, SUITE_NUMBERS_FILE, read_numbers,
                                  tex_number)
from sitegen.render.quantities import (FIGURES_PATH, SUITE_NUMBER_TABLES, TABLE_KEYS,
                                       collect_quantities, quoted_config, quoted_parameters)
from sitegen.schema import SUITE_COLUMNS
from sitegen.render.format import fmt, kind_of
from sitegen.records import ABSENT_JSON, field_differences
from sitegen.render.stamp import (KEPT_IN_SITE, added_outputs, changed_files, changed_inputs,
                                  changed_outputs, newer_than, read_stamp,
                                  rendered_from_elsewhere)
from sitegen.render.views import measured_value
from sitegen.store import Store, rows_changed_words

__all__ = ["check", "run_check", "site_numbers", "SiteNumber"]

#: At most this many lines per kind of number mismatch; the rest are counted in one line.
MAX_LINES = 20
#: What :func:`_stale` says of an output rendered from an earlier state of the store.
STORE_MOVED = "the store changed since it was rendered"
_LABELS = ("tissue", "prep", "region_group", "anatomy")


def run_check(config: Config, *, out: TextIO | None = None, note: str = "") -> int:
    """Print :func:`check`'s problems, one a line (to ``out``, default the current stdout); 0
    when there is none, else 1. A ``note`` on what is most likely wrong (run outside a project,
    no sitegen.toml) follows the problems on stderr, unless one of them already said it."""
    out = sys.stdout if out is None else out
    problems = check(config)
    for line in problems:
        print(line, file=out)
    if not problems:
        print("sitegen check: site, paper and store agree", file=out)
    elif note and not any("run sitegen in the project's folder" in line for line in problems):
        print(f"sitegen check: note: {note}", file=sys.stderr)
    return 1 if problems else 0


def check(config: Config) -> list[str]:
    """Every disagreement between the store, the site, the paper and the catalog.

    Parameters
    ----------
    config : Config
        Gives the store (``[paths] results``), the site, the paper's generated folder, the catalog
        and the analysis parameters.

    Returns
    -------
    list of str
        One line per problem, each naming the part concerned; empty when everything agrees.
    """
    # A configuration a build refuses before any work (a store that is a file, a site folder
    # that is the store) is reported as the build reports it: compared as it stands, the store
    # and the site would only yield a list of symptoms, with a remedy that build then refuses.
    problem = config.paths_problem()
    if problem is not None:
        return [f"configuration refused (a build stops on it before any work): {problem}"]
    store = Store(config.path("results"))
    if not store.has_per_crop():
        if config.source is None and not config.path("catalog").is_file():
            # No project here at all: a build would fail on the default catalog too.
            return [f"store {store.root}: no per-crop table ({store.per_crop_path.name}), and no "
                    "sitegen.toml or catalog to build one from: run sitegen in the project's "
                    "folder (or name its file with --config), or start one with `sitegen new`"]
        try:
            config.load_catalog()
        except SitegenError as exc:
            # The build this asks for would stop on the catalog: say what it would say.
            return [f"store {store.root}: no per-crop table ({store.per_crop_path.name}), and the "
                    f"catalog a build would read it from is refused: {exc}"]
        return [f"store {store.root}: no per-crop table ({store.per_crop_path.name}); run "
                "`sitegen build` first"]
    try:
        store.read_per_crop()
    except StoreError as exc:
        # Nothing can be compared with a store that cannot be read: say that, and only that.
        return [f"store {store.root}: {exc}; nothing can be checked against it"]
    problems: list[str] = []
    # An output rendered from another store would differ from this one in every file: name the
    # cause once instead of listing the thousands of numbers it explains.
    for what, folder in (("site", config.path("site")), ("paper", config.path("paper"))):
        rendered_from = rendered_from_elsewhere(folder, store)
        if rendered_from:
            problems.append(f"{what} {folder} was rendered from the store {rendered_from}, not "
                            f"from {store.root.resolve()}; render it from this one "
                            "(`sitegen build --render-only`) or check it with its own --results")
    if problems:
        return problems
    # Not from sitegen.render.site, which would import the renderer's matplotlib and trimesh.
    from sitegen.render.pages import site_inputs

    # The store against the catalog and the configuration first: where it is stale, that is the
    # cause of what follows, and only a build (not a render of the store as it is) mends it.
    provenance = _provenance(config, store)
    problems += provenance
    try:
        changed = store.tables_out_of_date()
    except StoreError as exc:
        changed, problems = [], problems + [f"store {exc}"]
    if changed:
        # Site and paper may agree with the tables and still contradict the per-crop rows.
        problems.append(f"store {store.root}: its aggregate tables were computed before "
                        f"{rows_changed_words(changed)} last changed; "
                        "`sitegen build --render-only` computes them again")
    fix = "sitegen build" if provenance else "sitegen build --render-only"
    # The site's settings as its render quotes them: a store computed with other [analysis],
    # [suite] or [data] values shows (and records) those, and the lines above already say
    # that the store, not the site, is behind the configuration.
    try:
        quoted, _ = quoted_config(config, store.read_manifest())
    except SitegenError:   # a manifest that cannot be read: the lines above say why
        quoted = config
    site_stale = _stale("site", config.path("site"), store, site_inputs(quoted), fix=fix)
    site_stale += _added_to_site(config.path("site"))
    # A navigation that names no page: the render the lines advise would stop on it, so say why.
    from sitegen.render.pages import nav_problem

    nav = nav_problem(config)
    if nav is not None:
        site_stale.append(f"site: {nav}")
    paper_stale = _stale("paper", config.path("paper"), store, fix=fix)
    problems += site_stale + paper_stale
    stale_pdf = pdf_staleness(config.path("paper"))
    if stale_pdf:
        problems.append(f"paper {config.path('paper') / PDF_FILE} {stale_pdf}; compile it again "
                        "(`sitegen paper --pdf`) or delete it")
    # An output rendered from an earlier store differs from this one in many numbers, which its
    # line above explains: a few of them are shown, as examples, and the rest counted.
    quantities, macros, numbers_problems = _paper_numbers(
        config, store, explained=_store_moved(paper_stale))
    problems += numbers_problems
    problems += _site_problems(config, store, quantities, macros,
                               explained=_store_moved(site_stale))
    problems += _site_copies(config, store, explained=_store_moved(site_stale))
    return config.advice(problems)


def _site_copies(config: Config, store: Store, explained: bool = False) -> list[str]:
    """The site's downloads and meshes are the store's files themselves: any other bytes (an
    edited CSV, a corrupted mesh) are a site that disagrees with its store, whatever the pages
    say. The bytes are compared each time (filecmp's verdicts are cached by size and time
    within a process, and a same-size edit with the original's times would pass)."""
    site = config.path("site")
    if not (site / "tables").is_dir():
        return []
    pairs = [(site / "tables" / "per_crop.csv", store.per_crop_path)]
    pairs += [(site / "tables" / f"{name}.csv", store.table_path(name))
              for name in store.list_tables()]
    pairs += [(site / "tables" / "suite" / f"{name}.csv", store.suite_path(name))
              for name in store.list_suite()]
    for crop in store.list_crops():
        for mesh in sorted(store.crop_dir(crop).glob("*.glb")):
            pairs.append((site / "gallery" / crop / mesh.name, mesh))
    lines = []
    for copy, original in pairs:
        where = copy.relative_to(site).as_posix()
        if not original.is_file():
            continue
        if not copy.is_file():
            lines.append(f"site {where}: missing (the store has {original.relative_to(store.root).as_posix()})")
        elif copy.read_bytes() != original.read_bytes():
            lines.append(f"site {where}: differs from the store's "
                         f"{original.relative_to(store.root).as_posix()}; the site's copy must be "
                         "the store's file itself")
    return _capped(lines, "site files that differ from the store", explained)


# ---------------------------------------------------------------------------------------------
# 1. Staleness
# ---------------------------------------------------------------------------------------------

def _listing(names: list[str], limit: int = 6) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def _by_folder(changes: list[str]) -> list[str]:
    """:func:`changed_files`' lines with each folder's files told as one, a crop's folder
    (``crops/<crop>/``) and the store's others (``suite/``, ``tables/``) alike:
    ``'crops/c1/ removed (6 files)'``, ``'tables/ changed (3 files: 2 changed, 1 added)'``; a
    folder with one change keeps its line. A crop set aside, or analysed anew, changes every
    file of its folder, and six lines a crop buried the rest."""
    import re

    line_re = re.compile(r"^(crops/[^/]+/|[^/]+/)?.+ (changed|added|removed)$")
    groups: dict[str, list[str]] = {}
    for line in changes:
        m = line_re.match(line)
        if m and m[1]:
            groups.setdefault(m[1], []).append(m[2])
    out, told = [], set()
    for line in changes:
        m = line_re.match(line)
        folder = m[1] if m else None
        if not folder or len(groups[folder]) == 1:
            out.append(line)
        elif folder not in told:
            told.add(folder)
            verbs = groups[folder]
            if len(set(verbs)) == 1:
                out.append(f"{folder} {verbs[0]} ({len(verbs)} files)")
            else:
                each = ", ".join(f"{verbs.count(v)} {v}" for v in ("changed", "added", "removed")
                                 if v in verbs)
                out.append(f"{folder} changed ({len(verbs)} files: {each})")
    return out


def _added_to_site(folder: Path) -> list[str]:
    """Files put into a rendered site by hand: they are not what sitegen wrote, and a build,
    which replaces the whole folder, refuses it while they are there."""
    stamp = read_stamp(folder) if folder.is_dir() else None
    added = added_outputs(stamp or {}, folder, keep=KEPT_IN_SITE)
    if not added:
        return []
    return [f"site {folder}: {len(added)} file(s) that its render did not write "
            f"({_listing(added)}); a build replaces the whole folder, so it refuses to while "
            "they are there: move them out, or delete them"]


def _stale(what: str, folder: Path, store: Store,
           inputs: Mapping[str, str] | None = None,
           fix: str = "sitegen build --render-only") -> list[str]:
    if not folder.is_dir() or not any(folder.iterdir()):
        return [f"{what} {folder}: not rendered (run `sitegen build`)"]
    stamp = read_stamp(folder)
    if stamp is None:
        # Both renderers write their stamp last: without one, the render did not finish.
        return [f"{what} {folder} has no stamp: its render did not finish (or it predates "
                f"stamps, or sitegen did not write it); run `{fix}`"]
    # Files of the output edited, corrupted or deleted since the renderer wrote them: a line of
    # their own, beside any other reason the output is stale.
    altered = changed_outputs(stamp, folder)
    touched = ([f"{what} {folder}: {len(altered)} file(s) differ from what sitegen wrote "
                f"({_listing(altered)}); run `{fix}` to write them again"] if altered else [])
    changed = changed_files(stamp, store)
    if changed:
        return [f"{what} {folder} is stale: {STORE_MOVED} "
                f"({_listing(_by_folder(changed))}); run `{fix}`", *touched]
    edited = changed_inputs(stamp, inputs) if inputs is not None else []
    if edited:
        return [f"{what} {folder} is stale: its pages, templates, catalog or settings changed "
                f"since it was rendered ({_listing(edited)}); run `{fix}`", *touched]
    # An output older than the store is stale even when the hashes agree (a touched or copied
    # store): a render is cheap, and a check that waves through an output older than its
    # source would not be the check its users expect. The message says the content is the same.
    newer = newer_than(folder, store)
    if newer:
        return [f"{what} {folder} is older than the store: modified after the render: "
                f"{_listing(newer)} (their content is unchanged); run `{fix}`", *touched]
    return touched


# ---------------------------------------------------------------------------------------------
# 2. Paper numbers
# ---------------------------------------------------------------------------------------------

#: How many number lines are shown where a stale render (named on its own line) explains them.
EXPLAINED_LINES = 3


def _store_moved(stale_lines: list[str]) -> bool:
    """Whether :func:`_stale`'s lines say the store changed since the output was rendered."""
    return any(STORE_MOVED in line for line in stale_lines)


def _capped(lines: list[str], what: str, explained: bool = False) -> list[str]:
    """At most :data:`MAX_LINES` of ``lines`` and a count of the rest; where ``explained`` (the
    output is stale, as a line of its own says), only :data:`EXPLAINED_LINES` of them."""
    limit = EXPLAINED_LINES if explained else MAX_LINES
    if len(lines) <= limit:
        return lines
    why = ", as a render of the store as it is would write them" if explained else ""
    return lines[:limit] + [f"... and {len(lines) - limit} more {what}{why}"]


def _identity(q: Mapping[str, Any]) -> str:
    if q.get("table"):
        return f"{q['table']}[{q['key']}].{q['column']}"
    if q.get("figure"):
        return f"figure {q['figure']}"
    return str(q.get("origin", ""))


def _paper_numbers(config: Config, store: Store, explained: bool = False
                   ) -> tuple[list[dict], dict[str, str], list[str]]:
    """(the generated quantities' records, the macros of numbers.tex and numbers-suite.tex,
    problems); ``explained``: see :func:`_capped`."""
    folder = config.path("paper")
    numbers = folder / NUMBERS_FILE
    if not numbers.is_file():
        return [], {}, ([f"paper {folder}: {NUMBERS_FILE} is missing (run `sitegen paper`)"]
                        if folder.is_dir() else [])
    # The wider suite's statistics are in a file of their own beside it; each file is read for
    # its own macros, so one in the wrong file is named as missing from its own.
    suite_numbers = folder / SUITE_NUMBERS_FILE
    files = {numbers: read_numbers(numbers),
             suite_numbers: read_numbers(suite_numbers) if suite_numbers.is_file() else {}}
    macros = {**files[numbers], **files[suite_numbers]}
    try:
        # The parameters the render quotes (the store's own, after an edit of sitegen.toml that
        # no build has applied yet), so that the check compares the paper with what a render
        # of this store writes.
        analysis, suite, _ = quoted_parameters(config.analysis, config.suite, store.read_manifest())
        current = [q.to_json() for q in collect_quantities(
            store, analysis, suite, prefix=config.paper.macro_prefix)]
    except SitegenError as exc:
        return [], macros, [f"paper {folder}: cannot recompute its numbers from the store: {exc}"]
    mismatches = []
    expected_in: dict[Path, set[str]] = {numbers: set(), suite_numbers: set()}
    for q in current:
        expected = tex_number(q["text"])
        where = suite_numbers if q.get("table") in SUITE_NUMBER_TABLES else numbers
        expected_in[where].add(q["macro"])
        written = files[where]
        if q["macro"] not in written:
            mismatches.append(f"paper {where}: \\{q['macro']} ({_identity(q)}) is missing")
        elif written[q["macro"]] != expected:
            mismatches.append(f"paper {where}: \\{q['macro']} is '{written[q['macro']]}', the "
                              f"store gives '{expected}' ({_identity(q)})")
    for path, written in files.items():
        other = suite_numbers if path == numbers else numbers
        mismatches += [f"paper {path}: \\{name} belongs in {other.name}"
                       if name in expected_in[other]
                       else f"paper {path}: \\{name} is not a quantity of the store any more"
                       for name in sorted(set(written) - expected_in[path])]
    # The identities the paper was generated with (quantities.json) decide which site number a
    # macro is compared with; without the file, today's identities stand in.
    records = current
    path = folder / QUANTITIES_FILE
    if path.is_file():
        try:
            records = json.loads(path.read_text(encoding="utf-8"))["quantities"]
        except (json.JSONDecodeError, KeyError, TypeError):
            mismatches.append(f"paper {path}: not a readable quantities file")
    return records, macros, _capped(mismatches, "paper numbers that differ from the store",
                                    explained)


# ---------------------------------------------------------------------------------------------
# 3. Site numbers
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SiteNumber:
    """A number the site marks with the sync attributes.

    Attributes
    ----------
    page : str
        The page, relative to the site folder.
    attrs : dict
        Its ``data-*`` attributes.
    text : str
        Its text content, stripped.
    """

    page: str
    attrs: Mapping[str, str]
    text: str

    def where(self) -> str:
        a = self.attrs
        if "data-table" in a:
            return f"{a['data-table']}[{a.get('data-key', '')}].{a.get('data-column', '')}"
        if "data-figure" in a:
            field = a.get("data-field")
            return f"figure {a['data-figure']}" + (f".{field}" if field else "")
        return f"count of {a.get('data-count-of', '')}"


_MARKERS = ("data-table", "data-figure", "data-count-of")


class _Collector(HTMLParser):
    """Collects the text of every element that carries one of the sync attributes."""

    def __init__(self, page: str) -> None:
        super().__init__(convert_charrefs=True)
        self.page = page
        self.open: list[tuple[str, dict[str, str], list[str]]] = []
        self.found: list[SiteNumber] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        values = {k: (v or "") for k, v in attrs}
        if any(m in values for m in _MARKERS):
            self.open.append((tag, {k: v for k, v in values.items() if k.startswith("data-")}, []))

    def handle_data(self, data: str) -> None:
        for _, _, parts in self.open:
            parts.append(data)

    def handle_endtag(self, tag: str) -> None:
        for i in range(len(self.open) - 1, -1, -1):
            if self.open[i][0] == tag:
                _, attrs, parts = self.open.pop(i)
                self.found.append(SiteNumber(self.page, attrs, "".join(parts).strip()))
                return


def site_numbers(site_dir: Path | str) -> list[SiteNumber]:
    """Every marked number of every page of the site, in page order."""
    site = Path(site_dir)
    out: list[SiteNumber] = []
    for path in sorted(site.rglob("*.html")):
        collector = _Collector(path.relative_to(site).as_posix())
        collector.feed(path.read_text(encoding="utf-8", errors="replace"))
        collector.close()
        out.extend(collector.found)
    return out


def _figure_path(attrs: Mapping[str, str]) -> tuple[str, ...]:
    """The path under ``manifest["store"]`` that a data-figure span names."""
    path = (attrs["data-figure"], *[p for p in attrs.get("data-field", "").split(".") if p])
    # A bare figure key (no field) names one of the measurement figures.
    return path if len(path) > 1 else (*FIGURES_PATH, path[0])


def _store_text(store: Store, tables: dict, table: str, key: str, column: str) -> str | None:
    """fmt of the store value at (table, key, column); None when the store has no such cell.

    ``tables`` caches each table as {row key: row}, read once per check.
    """
    if table not in TABLE_KEYS:
        return None
    if table not in tables:
        frame = _store_frame(store, table)
        rows: dict[str, Any] | None = None
        if frame is not None:
            keyed = defaultdict(list)
            for _, row in frame.iterrows():
                keyed["|".join(str(row[k]) for k in TABLE_KEYS[table])].append(row)
            # A key that two rows share identifies neither: it compares with nothing.
            rows = {k: v[0] for k, v in keyed.items() if len(v) == 1}
        tables[table] = rows
    rows = tables[table]
    row = rows.get(key) if rows is not None else None
    if row is None or column not in row.index:
        return None
    return fmt(row[column], kind_of(column))


def _site_problems(config: Config, store: Store, records: list[dict],
                   macros: Mapping[str, str], explained: bool = False) -> list[str]:
    folder = config.path("site")
    if not folder.is_dir():
        return []
    by_cell = {(q["table"], q["key"], q["column"]): q for q in records if q.get("table")}
    by_figure = {(*FIGURES_PATH, q["figure"]): q for q in records if q.get("figure")}
    by_count = {q["count_of"]: q for q in records if q.get("count_of")}
    manifest = store.read_manifest()
    tables: dict = {}
    lines = []
    for number in site_numbers(folder):
        a = number.attrs
        if "data-table" in a:
            q = by_cell.get((a["data-table"], a.get("data-key", ""), a.get("data-column", "")))
        elif "data-figure" in a:
            q = by_figure.get(_figure_path(a))
        else:
            q = by_count.get(a.get("data-count-of", ""))
        if q is not None and q["macro"] in macros:
            macro_text = macros[q["macro"]]
            if tex_number(number.text) != macro_text:
                lines.append(f"site {number.page}: {number.where()} shows '{number.text}', the "
                             f"paper's \\{q['macro']} is '{macro_text}'")
            continue
        # No macro of its own: the number is compared with the store's value.
        if "data-table" in a:
            try:
                expected = _store_text(store, tables, a["data-table"], a.get("data-key", ""),
                                       a.get("data-column", ""))
            except KeyError:
                continue  # a column without a declared kind: nothing to compare it with
        elif "data-figure" in a:
            path = _figure_path(a)
            if path[:-1] != FIGURES_PATH:
                continue  # no figure of the measurements: nothing the store keeps
            try:
                expected = fmt(measured_value(manifest, path[-1]), a.get("data-kind", ""))
            except KeyError:
                lines.append(f"site {number.page}: {number.where()} has no number kind the site "
                             f"knows (data-kind {a.get('data-kind', '')!r})")
                continue
            except ValueError as exc:  # a kind the value cannot be (a count of 2.5)
                lines.append(f"site {number.page}: {number.where()} cannot be shown as data-kind "
                             f"{a.get('data-kind', '')!r} ({exc})")
                continue
        else:
            expected = _store_count(store, a.get("data-count-of", ""))
        if expected is None:
            lines.append(f"site {number.page}: {number.where()} shows '{number.text}', but the "
                         "store has no such value")
        elif expected != number.text:
            lines.append(f"site {number.page}: {number.where()} shows '{number.text}', the "
                         f"store gives '{expected}'")
    return _capped(lines, "site numbers that differ", explained)


def _store_frame(store: Store, table: str):
    """The store's table named ``table`` (``per_crop``, a suite per-crop table or an aggregate
    table); None when the store has no such table or cannot read it."""
    if table not in TABLE_KEYS and table not in SUITE_COLUMNS:
        return None
    try:
        if table == "per_crop":
            return store.read_per_crop()
        if table in SUITE_COLUMNS:
            return store.read_suite(table)  # None where the store has no such file
        return store.read_table(table)
    except SitegenError:
        return None


def _store_count(store: Store, table: str) -> str | None:
    """fmt of the number of rows of a store table (``ungrouped``: the crops without a region
    group, as the site's ``count`` helper counts them); None when the store has no such table."""
    frame = _store_frame(store, "per_crop" if table == "ungrouped" else table)
    if frame is not None and table == "ungrouped":
        frame = frame[frame["region_group"].fillna("") == ""]
    return None if frame is None else fmt(len(frame), "count")


# ---------------------------------------------------------------------------------------------
# 4. Provenance: store rows and manifest against the catalog and the parameters
# ---------------------------------------------------------------------------------------------

#: Keys of the suite's record that are [analysis] keys of sitegen.toml (freshness.suite_dict).
_SHARED = {"suite.surface_sigma_vox": "analysis.surface_sigma_vox"}

def _provenance(config: Config, store: Store) -> list[str]:
    try:
        catalog = config.load_catalog()
    except SitegenError as exc:
        # (Its message names the catalog's file, and each bad row.)
        return [f"catalog refused (the store is compared with it once it loads): {exc}"]
    from sitegen.render.quantities import catalog_label_problem

    # Labels the paper could not name apart: a build refuses the catalog for them, so it is
    # refused here too (the store would be compared with labels no build will ever record).
    problem = catalog_label_problem(catalog)
    if problem is not None:
        return [f"catalog refused (the store is compared with it once it loads): "
                f"{catalog.path}: {problem}"]
    try:
        per_crop = store.read_per_crop()
        manifest = store.read_manifest()
    except SitegenError as exc:
        return [f"store {store.root}: {exc}"]
    lines = []
    rows = {str(r["crop"]): r for _, r in per_crop.iterrows()}
    listed = {e.crop for e in catalog}
    missing = [e.crop for e in catalog if e.crop not in rows]
    extra = sorted(set(rows) - listed)
    if missing:
        # A crop whose re-analysis failed is kept in set_aside/ (sitegen.recording.forget_failed):
        # say so, so that its results are not thought lost.
        from .recording import failed_aside

        aside = store.set_aside
        held = failed_aside(store)
        failed = [c for c in missing if c in held]
        lines.append(f"store {store.root}: {len(missing)} catalog crop(s) have no row "
                     f"({_listing(missing)}); catalog {catalog.path}"
                     + (f"; {len(failed)} of them failed their re-analysis and are kept in "
                        f"{aside.root} until a build analyses them ({_listing(failed)})"
                        if failed else "")
                     + "; `sitegen build` analyses them, or names why a crop fails")
    if extra:
        lines.append(f"store {store.root}: {len(extra)} crop(s) are not in the catalog "
                     f"{catalog.path} ({_listing(extra)})")
    for entry in catalog:
        row = rows.get(entry.crop)
        if row is None:
            continue
        for label in _LABELS:
            if label in row.index and str(row[label]) != getattr(entry, label):
                lines.append(f"store {store.root}: crop {entry.crop} has {label} '{row[label]}', "
                             f"the catalog says '{getattr(entry, label)}'")
    lines += _manifest_problems(config, catalog, manifest, set(rows), store)
    return lines


def _manifest_problems(config: Config, catalog, manifest: Mapping[str, Any], rows: set[str],
                       store: Store) -> list[str]:
    # The build's own notion of a crop's inputs, so that check and build agree on freshness.
    from sitegen.freshness import (DATA_CHANGED, DATA_UNREADABLE, code_version,
                                   crop_data_changed, crop_fingerprint, recorded_spelling,
                                   source_differences, source_identity, suite_code_version,
                                   suite_dict, suite_fingerprint)

    params = dataclasses.asdict(config.analysis)
    version = code_version()
    # The measured figures are checked whoever made the rows (the study's imported store
    # carries sitegen's own measurements).
    lines = _measurement_problems(store, manifest, params, version,
                                  suite_dict(config), suite_code_version())
    recorded = manifest.get("crops", {})
    if not recorded:
        return lines  # the published table alone: no provenance of its rows to compare
    suite = suite_dict(config)
    suite_version = suite_code_version()
    grouped: dict[tuple[str, str, str], list[str]] = defaultdict(list)
    edited: list[str] = []
    respelled: list[str] = []
    unrecorded = [e.crop for e in catalog if e.crop in rows and e.crop not in recorded]
    if unrecorded:
        lines.append(f"manifest {store.manifest_path}: no entry for {len(unrecorded)} crop(s) "
                     f"({_listing(unrecorded)})")
    # The build's own test: a crop whose mesh, cells' meshes or suite rows are gone or damaged
    # is analysed again (a removed cells.npz left its Neuroglancer link naming cells whose
    # meshes the site no longer had, and check said all agreed).
    # (An entry without a fingerprint is an imported record, the study's, with no files.)
    damaged = [e.crop for e in catalog if e.crop in rows
               and "fingerprint" in (recorded.get(e.crop) or {})
               and not store.crop_files_readable(e.crop)]
    if damaged:
        lines.append(f"store {store.root}: the stored files of {len(damaged)} crop(s) are "
                     f"missing or cannot be read ({_listing(damaged)}); rebuild them")
    for entry in catalog:
        got = recorded.get(entry.crop)
        if got is None:
            continue
        # The same folder written another way is the same input: the build records the new
        # writing and analyses nothing again, so what else differs is judged as recorded.
        was = recorded_spelling(catalog, config, entry, got)
        if was is not None:
            respelled.append(entry.crop)
        judged = was or entry
        diffs = []
        for key, what, now_record, differences in (
                ("source", "the source", source_identity(judged, config), source_differences),
                ("params", "the [analysis] parameters", params,
                 lambda then, now: field_differences(then, now, "analysis."))):
            if isinstance(got.get(key), Mapping):
                diffs += differences(got[key], now_record)
            else:   # one cause, not a line for every field the record would hold
                diffs.append((f"no record of {what}", "", ""))
        if "suite" in got:  # recorded since the suite's parameters could differ per crop
            # The suite's record holds the [analysis] key it shares (surface_sigma_vox): a change
            # of its value is named by its table, and once where both records hold it (a
            # record without the field is the suite record's own story, named as such).
            diffs += [d for d in ((_SHARED.get(n, n) if ABSENT_JSON not in (then, now) else n,
                                   then, now)
                                  for n, then, now in field_differences(got.get("suite"), suite, "suite."))
                      if d not in diffs]
        if got.get("code_version") != version:
            diffs.append(("code_version", json.dumps(got.get("code_version")), json.dumps(version)))
        if "suite_code_version" in got and got["suite_code_version"] != suite_version:
            diffs.append(("suite_code_version", json.dumps(got["suite_code_version"]),
                          json.dumps(suite_version)))
        # Whatever the entry does not spell out (an older entry without the suite's parameters
        # or fingerprint): the build's own test of freshness decides.
        for key, now in (("fingerprint", crop_fingerprint(judged, config, version)),
                         ("suite_fingerprint", suite_fingerprint(judged, config, suite_version))):
            if not diffs and "fingerprint" in got and got.get(key) != now:
                diffs.append((key, json.dumps(got.get(key)), json.dumps(now)))
        for diff in diffs:
            grouped[diff].append(entry.crop)
        if not diffs and crop_data_changed(config, catalog, entry, got, remote=False).status in (
                DATA_CHANGED, DATA_UNREADABLE):
            edited.append(entry.crop)
    for (name, then, now), crops in sorted(grouped.items()):
        if name.startswith("no record of "):
            lines.append(f"manifest {store.manifest_path}: the entries of {len(crops)} crop(s) "
                         f"hold {name} ({_listing(crops)}); rebuild them")
            continue
        if then == ABSENT_JSON:
            # An entry written before sitegen recorded this field: say so, not '= "<absent>"'.
            lines.append(f"manifest {store.manifest_path}: {len(crops)} crop(s) were computed "
                         f"before the store recorded {name}, which the catalog and configuration "
                         f"now give as {now} ({_listing(crops)}); rebuild them")
            continue
        if now == ABSENT_JSON:
            # A field the entry recorded that is gone now: an optional column of the catalog
            # left empty since (a source's cell_id), or a field this sitegen no longer has.
            gone = ("which the catalog and configuration no longer give"
                    if name.startswith("source.") else "which this sitegen no longer records")
            lines.append(f"manifest {store.manifest_path}: {len(crops)} crop(s) were computed "
                         f"with {name} = {then}, {gone} ({_listing(crops)}); rebuild them")
            continue
        lines.append(f"manifest {store.manifest_path}: {len(crops)} crop(s) were computed with "
                     f"{name} = {then}, the catalog and configuration now give {now} "
                     f"({_listing(crops)}); rebuild them")
    if edited:
        lines.append(f"manifest {store.manifest_path}: the data of {len(edited)} crop(s) changed "
                     f"in place since they were analysed, or cannot be looked at "
                     f"({_listing(edited)}); rebuild them")
    if respelled:
        lines.append(f"manifest {store.manifest_path}: the catalog writes the source of "
                     f"{len(respelled)} crop(s) another way than when they were analysed, naming "
                     f"the same folder ({_listing(respelled)}); a build records the new writing "
                     "and keeps their results, analysing nothing again")
    orphans = sorted(set(recorded) - {e.crop for e in catalog})
    if orphans:
        lines.append(f"manifest {store.manifest_path}: entries for crop(s) not in the catalog "
                     f"({_listing(orphans)})")
    return lines


def _measurement_problems(store: Store, manifest: Mapping[str, Any], params: Mapping[str, Any],
                          version: str, suite: Mapping[str, Any], suite_version: str) -> list[str]:
    lines: list[str] = []
    measured = manifest.get("store", {}).get(FIGURES_PATH[0])
    if isinstance(measured, Mapping):
        for name, then, now in field_differences(measured.get("params"), params, "analysis."):
            lines.append(f"manifest {store.manifest_path}: the measurement figures were computed "
                         f"with {name} = {then}, the configuration now gives {now}; run "
                         "`sitegen measure`")
        if "code_version" in measured and measured["code_version"] != version:
            lines.append(f"manifest {store.manifest_path}: the measurement figures were computed "
                         f"by analysis code {measured['code_version']}, the code is now {version}; "
                         "run `sitegen measure`")
        # The suite's figures (recorded since the store kept them): its own table and code. The
        # [analysis] key its record shares is named once, by the line above.
        if "suite" in measured:
            for name, then, now in field_differences(measured.get("suite"), suite, "suite."):
                if name in _SHARED and ABSENT_JSON not in (then, now):
                    continue
                lines.append(f"manifest {store.manifest_path}: the suite's measurement figures "
                             f"were computed with {name} = {then}, the configuration now gives "
                             f"{now}; run `sitegen measure`")
        elif "figures" in measured:
            lines.append(f"manifest {store.manifest_path}: the suite's measurement figures are "
                         "missing or record no parameters (measured before the store kept them); "
                         "run `sitegen measure`")
        if "suite_code_version" in measured and measured["suite_code_version"] != suite_version:
            lines.append(f"manifest {store.manifest_path}: the suite's measurement figures were "
                         f"computed by suite code {measured['suite_code_version']}, the code is "
                         f"now {suite_version}; run `sitegen measure`")
        from sitegen.phantoms.layout import generator_hash

        if "phantoms" in measured and measured["phantoms"] != generator_hash():
            lines.append(f"manifest {store.manifest_path}: the measurement figures were computed "
                         f"on phantoms of generator {measured['phantoms']}, the generator is now "
                         f"{generator_hash()}; run `sitegen measure`")
    return lines
