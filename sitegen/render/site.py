"""The web companion: every page, table, figure and 3D asset of ``site/``, from the store alone.

Entry point: :func:`render_site` ``(config, store, catalog, site_dir) -> list[Path]``. It never calls
the analysis. The order, and why:

1. Gather everything first (per-crop rows, the aggregate tables, the manifest, the catalog), so a
   missing or malformed input fails before a single file is written.
2. Write the whole site into a temporary folder beside ``site_dir``: assets (vendored JS, CSS),
   table CSVs, figures, GLBs, posters, Neuroglancer meshes, then the pages, which link to them.
3. Swap the temporary folder in for ``site_dir`` (two renames), so a failed render never leaves
   half a site; the previous site is removed only after the new one is in place.

Links are page-relative (:func:`sitegen.render.urls.relative_url`) and pages are ``page.html``
files, so the site works from ``file://`` (pages and posters; browsers refuse ES modules and
``fetch`` from ``file://``, so 3D needs ``http``), from ``sitegen serve`` and under a GitHub Pages
``/<repo>/`` sub-path alike.

Sync contract (``sitegen check`` and ``sitegen paper`` rely on it)
-----------------------------------------------------------------
* Every number cell of a rendered results table is::

      <td data-table="<store table name>" data-key="<row key values joined by '|'>"
          data-column="<store column name>">TEXT</td>

  where TEXT is exactly ``fmt(value, kind_of(column))`` of the store's value. The store table
  names are those of ``results/tables/`` plus ``per_crop`` for ``membrane_topology_per_crop.csv``;
  the key columns of each table are :data:`TABLE_KEYS` (in that order).
* A number in prose that comes from a table is a ``<span>`` with the same three attributes and the
  same TEXT rule.
* A number from the manifest's measurement figures
  (``manifest["store"]["measurements"]["figures"][<key>]``) is a
  ``<span data-figure="measurements" data-field="figures.<key>" data-kind="<kind>">TEXT</span>``
  with TEXT = ``fmt(value, kind)`` (``n/a`` when the store has not measured it).
* A count of rows is ``<span data-count-of="<table>">N</span>`` (``ungrouped``: the crops without
  a region group); an analysis parameter is ``<span data-param="<Params field>">`` or
  ``data-param="stats.<constant>"``, formatted by ``fmt`` too.
* Derived numbers that are not a store value (the lower end of a symmetric colour range, -hi) carry
  no ``data-*`` attributes and are formatted by the same ``fmt``.
* The kind of every column comes from :func:`sitegen.render.format.kind_of`, the one declaration
  the paper uses too.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import functools
import os
import re
import secrets
import shutil
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import jinja2
import markdown
import pandas as pd
from markupsafe import Markup, escape as _escape_html

from sitegen.errors import ConfigError, PageError, StoreError
from sitegen.render import figures as figs
from sitegen.render import glb
from sitegen.render import neuroglancer as ng_module
from sitegen.store import PUBLISHED_FILES, table_csv
from sitegen.render.stamp import STAMP_FILE, write_stamp
from sitegen.render.gallery import CropAssets, build_crop_assets
from sitegen.render.mathml import restore_math, stash_math_lines
from sitegen.render.page_globals import (Context, PageGlobals, Stash, base_vars, card,
                                         plain_text, voxel_edges)
from sitegen.render.pages import (PAGES, REPO_ROOT, _RESERVED_STEMS, _find_page, _read_page,
                                  _search_dirs, _split_front_matter, nav_problem, navigation,
                                  page_title, site_inputs, site_pages)
from sitegen.render.references import READING_GUIDE
from sitegen.render.search import write_search_index
from sitegen.render.urls import relative_url, site_url_from_env
from sitegen.render.views import (CROP_STAT_COLUMNS, TABLE_KEYS, RowView, column_header,
                                  column_tip, crop_suite_columns, is_text_column, named_cell,
                                  number_attrs, number_text, text_cell)
from sitegen.stats import build_tables, gap_floor_crops

# TABLE_KEYS (sitegen.schema) and READING_GUIDE (references) are defined once elsewhere; they are
# re-exported here because the site's sync contract is documented (and imported) here. So are
# PAGES, REPO_ROOT and site_pages (sitegen.render.pages, which `sitegen check` imports alone).
__all__ = ["render_site", "site_pages", "TABLE_KEYS", "READING_GUIDE", "PAGES",
           "REPO_ROOT", "DEFAULT_LOCAL_BASE", "SiteData", "gather"]


#: Where the precomputed meshes of the Neuroglancer links are served when no site URL is known
#: (``sitegen serve``'s default); the page's script rewrites it to the real site root at run time.
DEFAULT_LOCAL_BASE = "http://127.0.0.1:8000/"

# ---------------------------------------------------------------------------------------------
# Gathering
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SiteData:
    """Everything the pages are rendered from, read from the store before anything is written.

    Attributes
    ----------
    per_crop : DataFrame
        The store's per-crop table, rows in the store's order (the catalog's crops only), with
        the catalog's dataset added where the table lacks it.
    tables : mapping of str to DataFrame
        The aggregate tables, as the store holds them (``results/tables/``); computed with
        :func:`sitegen.stats.build_tables` when the store has none (``tables_from_store`` False).
    tables_from_store : bool
    manifest : dict
    catalog : sitegen.catalog.Catalog
    entries : tuple
        Catalog entries that have a per-crop row, in catalog order.
    published : mapping of str to DataFrame
        The published versions of tables the store keeps for comparison
        (:meth:`sitegen.store.Store.read_published`), by table name.
    from_catalog : tuple of str
        The columns of ``per_crop`` taken from the catalog, which its download (the store's
        file itself) does not hold: an imported table's ``dataset``.
    """

    per_crop: pd.DataFrame
    tables: Mapping[str, pd.DataFrame]
    tables_from_store: bool
    manifest: Mapping[str, Any]
    catalog: Any
    entries: tuple
    published: Mapping[str, pd.DataFrame] = field(default_factory=dict)
    suite: Mapping[str, pd.DataFrame] = field(default_factory=dict)
    from_catalog: tuple[str, ...] = ()

    @functools.cached_property
    def _positions(self) -> dict[str | None, dict[str, int]]:
        # Row position of each crop's first row, per table (None: the per-crop table), found
        # once: the pages look rows up by crop tens of times per crop.
        def first(frame: pd.DataFrame) -> dict[str, int]:
            out: dict[str, int] = {}
            for i, crop in enumerate(frame["crop"]):
                out.setdefault(crop, i)
            return out

        found = {name: first(frame) for name, frame in self.suite.items()
                 if frame is not None and "crop" in frame.columns}
        found[None] = first(self.per_crop)
        return found

    def suite_row(self, name: str, crop: str) -> dict[str, Any] | None:
        """The crop's row of per-crop suite table ``name``, or None."""
        at = self._positions.get(name, {}).get(crop)
        return None if at is None else self.suite[name].iloc[at].to_dict()

    def row(self, crop: str) -> dict[str, Any]:
        at = self._positions[None].get(crop)
        if at is None:
            raise KeyError(crop)
        return self.per_crop.iloc[at].to_dict()


def gather(store, catalog) -> SiteData:
    """Read the store (per-crop rows, tables, manifest) and match it to the catalog.

    Raises
    ------
    StoreError
        If the per-crop table is missing or unreadable, or a table the store lists is malformed.
    """
    per_crop = store.read_per_crop()
    known = {e.crop for e in catalog}
    entries = tuple(e for e in catalog if e.crop in set(per_crop["crop"]))
    if not entries:
        raise StoreError(f"{store.per_crop_path}: none of the catalog's {len(catalog)} crops has a "
                         "row in the store")
    # Crops of the store that the catalog does not list are not shown: the catalog says what the
    # study is (a build sets them aside first, sync_with_catalog). The overview names the
    # opposite case, catalog crops the store has no row for (catalog_missing).
    per_crop = per_crop[per_crop["crop"].isin(known)].reset_index(drop=True)
    from_catalog = () if "dataset" in per_crop.columns else ("dataset",)
    if from_catalog:
        per_crop["dataset"] = [catalog[c].dataset for c in per_crop["crop"]]
    from sitegen.schema import SUITE_TABLE_COLUMNS
    from sitegen.stats import TABLE_NAMES

    present = set(store.list_tables())
    if all(n in present for n in TABLE_NAMES):
        tables = {n: store.read_table(n) for n in TABLE_NAMES}
        from_store = True
    else:
        tables = dict(build_tables(per_crop).as_mapping())
        from_store = False
    # The wider suite's tables, where the store has them (a published per-crop table alone
    # has no suite).
    tables.update({n: store.read_table(n) for n in SUITE_TABLE_COLUMNS if n in present})
    published = {n: t for n in PUBLISHED_FILES if (t := store.read_published(n)) is not None}
    suite = {n: t for n in store.list_suite() if (t := store.read_suite(n)) is not None}
    return SiteData(per_crop=per_crop, tables=tables, tables_from_store=from_store,
                    manifest=store.read_manifest(), catalog=catalog, entries=entries,
                    published=published, suite=suite, from_catalog=from_catalog)


# ---------------------------------------------------------------------------------------------
# Rendering
# ---------------------------------------------------------------------------------------------


def _environment(template_dirs: Sequence[Path]) -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader([str(p) for p in template_dirs]),
        autoescape=jinja2.select_autoescape(["html", "md"], default_for_string=True,
                                            default=True),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    return env


#: What an author's mistake in a page or a template raises while it renders: a syntax error, an
#: undefined name, a table, column or figure that is not there (PageError, from the helpers),
#: and, raised by the template's own expressions, the errors of Python's operators.
_AUTHOR_ERRORS = (jinja2.TemplateError, PageError, ArithmeticError, LookupError, TypeError,
                  ValueError, AttributeError, RecursionError)


def _is_author_error(exc: BaseException) -> bool:
    """Whether ``exc`` is the page's or template's own mistake rather than a fault of sitegen.

    Jinja's errors and the helpers' PageError always are. Any other error is, only when the
    innermost frame it came from is the template's own code (``{{ 1 / 0 }}``) or Jinja's (a macro
    called with a wrong argument): raised inside sitegen's code, it is sitegen's bug, and keeps
    its traceback.
    """
    if isinstance(exc, (jinja2.TemplateError, PageError)):
        return True
    frames = list(traceback.walk_tb(exc.__traceback__))
    if not frames:
        return False
    name = frames[-1][0].f_code.co_filename
    return (name == "<template>" or name.endswith(".html")
            or f"{os.sep}jinja2{os.sep}" in name or isinstance(exc, RecursionError))


def _where_in_template(exc: BaseException, source: Path, line_offset: int,
                       line_map: Sequence[int] | None = None) -> str:
    """``path:line`` of the innermost template line ``exc`` passed through.

    A syntax error knows its line; a runtime error is located from the traceback, whose frames
    Jinja rewrites to the template's own lines (``<template>`` for a page's body, the file name
    for a template file). ``line_map`` gives, per line of a page's rendered body, the body's own
    line (equations are swapped for placeholders first, which moves lines).
    """

    def own(lineno: int) -> int:
        if line_map is not None and 0 < lineno <= len(line_map):
            lineno = line_map[lineno - 1] + 1
        return lineno + line_offset

    if isinstance(exc, jinja2.TemplateSyntaxError) and exc.lineno:
        name = exc.filename or "<template>"
        path = source if name == "<template>" else Path(name)
        return f"{path}:{own(exc.lineno) if name == '<template>' else exc.lineno}"
    where = None
    for frame, lineno in traceback.walk_tb(exc.__traceback__):
        name = frame.f_code.co_filename
        if name == "<template>":
            where = f"{source}:{own(lineno)}"
        elif name.endswith(".html") and Path(name).is_file():
            where = f"{name}:{lineno}"
    return where or str(source)


def _author_problem(exc: BaseException, source: Path, line_offset: int = 0,
                    line_map: Sequence[int] | None = None) -> ConfigError:
    what = exc.message if isinstance(exc, jinja2.TemplateError) and exc.message else str(exc)
    if isinstance(exc, KeyError):
        what = f"no such key {exc.args[0]!r}" if exc.args else "a key that is not there"
    return ConfigError(f"{_where_in_template(exc, source, line_offset, line_map)}: "
                       f"{type(exc).__name__}: "
                       f"{what}")


def _render_markdown_page(ctx: Context, stem: str, page: str) -> str:
    source = _find_page(ctx.config, stem)
    text = _read_page(source)
    meta, body = _split_front_matter(text, source)
    # The body's first line is this many lines into the file (after the front matter).
    line_offset = text[:len(text) - len(body)].count("\n")
    body, maths, line_map = stash_math_lines(body)
    stash = Stash()
    try:
        template = ctx.env.from_string(body)
        helpers = PageGlobals(ctx, page, stash).as_globals()
        expanded = template.render(**base_vars(ctx, page), **helpers)
    except _AUTHOR_ERRORS as exc:
        if not _is_author_error(exc):
            raise
        raise _author_problem(exc, source, line_offset, line_map) from exc
    # A heading's id is made from its words, numbers included, not from the stash's
    # placeholders, whose tag is new in every build: a section's address stays put.
    def slug(value: str, separator: str) -> str:
        return _heading_id(stash.plain(value), separator)

    # A page may place "[TOC]": a list of its sections (h2) and, under each, its subsections
    # (h3), as a navigation landmark.
    # As MkDocs pages write them: tables, {: #id } attributes, [TOC], "!!! note" admonitions,
    # [^1] footnotes (numbered in the order the text cites them) and ``` fenced code
    # (Python-Markdown's own extensions).
    converted = markdown.markdown(expanded, extensions=["tables", "attr_list", "toc",
                                                        "admonition", "footnotes", "fenced_code"],
                                  extension_configs={"toc": {"slugify": slug,
                                                             "toc_depth": "2-3",
                                                             "title": TOC_TITLE},
                                                     "footnotes": {
                                                         "USE_DEFINITION_ORDER": False}},
                                  output_format="html")
    converted = _TOC_RE.sub(lambda m: f'<nav class="toc" aria-label="{TOC_TITLE}">'
                            f'<p class="toctitle">{TOC_TITLE}</p>{m.group(1)}</ul>\n</nav>',
                            converted)
    # The page's own Markdown tables (the store's are still stashed): each in a box that scrolls
    # on a narrow screen, reachable by keyboard and named, as the results tables are.
    converted = _box_page_tables(converted)
    # A fenced code block scrolls sideways where a line is long: reachable by keyboard, as the
    # tables' boxes are.
    converted = converted.replace("<pre>", '<pre tabindex="0">')
    converted = _link_headings(restore_math(stash.restore(converted), maths))
    # A page that opens with its own heading (# Title) has it as its one h1, as in MkDocs; the
    # template adds the front matter's title only to a page without one.
    has_h1 = converted.lstrip().startswith("<h1")
    title, lead = page_title(stem, meta), ""
    heading = title
    if has_h1:
        # A sub-page's crumb goes under the page's own heading, and names the page as it does.
        end = converted.index("</h1>") + len("</h1>")
        lead, converted = converted[:end], converted[end:]
        heading = plain_text(lead).strip() or title
        # The browser's title follows the heading where the front matter names none, as in
        # MkDocs (the file name's words are a fallback, not a title).
        if not meta.get("title"):
            title = heading
    return _render_template(ctx, "page.html", **base_vars(ctx, page),
                            page_title=title, heading=heading, lead=Markup(lead),
                            content=Markup(converted), page_class=stem, has_h1=has_h1)


_HEADING_OR_TABLE_RE = re.compile(r"<h([23])[^>]*>(.*?)</h\1>|<table>", re.S)


def _box_page_tables(html: str) -> str:
    """Put each Markdown table of a page in a scrolling box named by the section it is in.

    The box is a keyboard stop (a region), so its name is what a screen reader announces: the
    heading above it ("Table" alone, as before, named nothing). Unlike a results table, whose
    first column is its whole row label, a page table's first column may be one key of
    several (tissue, then prep): it is not kept in view when the table scrolls (class
    ``page-table``), where it read "Cortex, Cortex" with the preparation scrolled away.
    """
    out, last, section = [], 0, ""
    for m in _HEADING_OR_TABLE_RE.finditer(html):
        if m.group(1):
            section = plain_text(m.group(2)).strip()
            continue
        out.append(html[last:m.start()])
        name = _escape_html(f"Table: {section}" if section else "Table")
        out.append(f'<div class="table-scroll page-table" role="region" tabindex="0" '
                   f'aria-label="{name}"><table>')
        last = m.end()
    out.append(html[last:])
    return "".join(out).replace("</table>", "</table></div>")


_SECTION_HEADING_RE = re.compile(r'<(h[23])((?:\s[^>]*)?\sid="([^"]+)"[^>]*)>(.*?)</\1>', re.S)


def _link_headings(html: str) -> str:
    """Make each section heading (h2, h3 with an id) a link to itself, as MDN's are, so that a
    reader can copy the address of a section (Methods, section 6) to send it. The link's text
    is the heading's, so the heading reads as before to a screen reader and to the search
    index; a heading that holds a link already is left as it is (links do not nest)."""
    def link(m: re.Match) -> str:
        tag, attrs, anchor, inner = m.groups()
        if "<a " in inner or "<a>" in inner:
            return m.group(0)
        return f'<{tag}{attrs}><a class="heading-link" href="#{anchor}">{inner}</a></{tag}>'

    return _SECTION_HEADING_RE.sub(link, html)


TOC_TITLE = "On this page"
_TOC_RE = re.compile(r'<div class="toc"><span class="toctitle">' + TOC_TITLE + r'</span>(.*?)</ul>\n</div>',
                     re.S)


def _heading_id(value: str, separator: str) -> str:
    """A heading's id, as Markdown's table of contents makes it, with ``sec-`` before one that
    would start with a digit ("## 2. A common working grid"): such an id is valid HTML, but a
    CSS selector (``#2-a-common...``) cannot name it, and validators flag it."""
    from markdown.extensions.toc import slugify

    slug = slugify(value, separator)
    return f"sec-{slug}" if slug[:1].isdigit() else slug


def _render_template(ctx: Context, name: str, **variables: Any) -> str:
    """A template file rendered; an author's mistake in it is one error naming file and line."""
    try:
        return ctx.env.get_template(name).render(**variables)
    except _AUTHOR_ERRORS as exc:
        if not _is_author_error(exc):
            raise
        raise _author_problem(exc, Path(name)) from exc


def column_doc_text(table: str, column: str) -> str:
    """A column's tooltip: its name, meaning and unit from :mod:`sitegen.schema`."""
    from sitegen.schema import suite_column_doc

    return column_tip(column, suite_column_doc(table, column))


def ecs_fraction_label(label: str, per_crop_value: Any, suite_value: Any) -> str | None:
    """How a crop page labels the per-crop table's ECS volume fraction beside the wider suite's
    native one: None (not shown: the suite's table shows the same number) when the two print
    alike as the suite prints its value, else the label marked as the per-crop table's (both
    columns print to three significant digits, format.COLUMN_KINDS)."""
    if number_text(per_crop_value, "ecs_fraction") == number_text(suite_value, "ecs_fraction"):
        return None
    return f"{label} (per-crop table; the wider suite's native count is below)"


def _anisotropic(voxel: Any) -> bool:
    """Whether a 'z,y,x' voxel text has edges that differ."""
    edges = voxel_edges(voxel)
    return edges is not None and len(set(edges)) > 1


def _no_kept_gap(row: Mapping[str, Any]) -> bool:
    """Whether a per-crop row kept no vertex for the gap channel (a lone cell; every vertex
    dropped by the boundary rule)."""
    return bool(pd.to_numeric(row.get("n_gap_kept"), errors="coerce") == 0)


def _render_crop_page(ctx: Context, entry, hist) -> str:
    page = f"crops/{entry.crop}.html"
    row = ctx.data.row(entry.crop)
    view = RowView("per_crop", row)
    # The ECS volume fraction is on the page twice where the wider suite has it too: the
    # per-crop table's and the suite's native one. sitegen counts both on the native voxels, so
    # the same number is shown once, in the suite's table; an imported row (the study counted
    # on its working grid) can differ, and is then labelled as the per-crop table's.
    native_fraction = ctx.data.suite_row("native_volume_fraction", entry.crop)
    native_fraction = (None if native_fraction is None or "ecs_fraction" not in native_fraction
                       else native_fraction["ecs_fraction"])
    stats = []
    for c in CROP_STAT_COLUMNS:
        if c == "voxel_nm" and _anisotropic(row.get("working_voxel_nm")):
            # voxel_nm holds the largest edge (the study's column); a grid whose edges differ
            # is shown whole, z,y,x, as the native voxel is.
            c = "working_voxel_nm"
        if c in row:
            label, tip = column_header("per_crop", c)
            if c == "ecs_frac" and native_fraction is not None:
                label = ecs_fraction_label(label, row[c], native_fraction)
                if label is None:
                    continue
            if c.startswith("gap_clim_") and _no_kept_gap(row):
                # The range a crop without a gap is stored with draws nothing: its card says n/a.
                label += " (unused: no vertex kept for g)"
            elif c == "cell_id" and named_cell(ctx.data.manifest, entry.crop) is not None:
                label += ", named by the catalog"
            elif c.startswith("gap_clim_") and not ctx.assets[entry.crop].has_mesh:
                # The row keeps the range its 3D view was coloured by; this page draws none.
                label += " (of the 3D view; no mesh of this crop here)"
            if is_text_column("per_crop", c):  # e.g. the native voxel 'z,y,x', the coarse flag
                stats.append({"label": label, "tip": tip, "attrs": None, "text": text_cell(row[c])})
                continue
            stats.append({"label": label, "tip": tip, "attrs": number_attrs("per_crop", view.key, c),
                          "text": number_text(row[c], c)})
    suite_rows = []
    absent: list[str] = []   # suite tables the store does not hold at all, whose cells are empty
    for metric, column, label in crop_suite_columns(ctx.data.suite):
        cells, missing = [], []
        for scope in ("native", "matched"):
            name = f"{scope}_{metric}"
            frame = ctx.data.suite.get(name)
            if frame is None or frame.empty or column not in frame.columns:
                # Not this crop's gap but the store's: said once under the table, by name.
                cells.append({"absent": True})
                missing.append(name)
                continue
            srow = ctx.data.suite_row(name, entry.crop)
            if srow is None or column not in srow:
                cells.append(None)
                continue
            cells.append({"attrs": number_attrs(name, entry.crop, column),
                          "text": number_text(srow[column], column)})
        if any(c and not c.get("absent") for c in cells):
            tip = column_doc_text(f"native_{metric}", column)
            suite_rows.append({"label": label, "tip": tip, "cells": cells})
            absent += [n for n in missing if n not in absent]
    # The crops before and after this one in the gallery's order (the catalog's), so that a
    # reader can walk the crops page by page without going back to the gallery each time.
    crops = [e.crop for e in ctx.data.entries]
    at = crops.index(entry.crop)
    walk = {side: {"crop": e.crop, "href": relative_url(page, f"crops/{e.crop}.html"),
                   "what": f"{e.tissue}, {e.prep}"}
            for side, e in (("previous", ctx.data.entries[at - 1] if at > 0 else None),
                            ("next", ctx.data.entries[at + 1] if at + 1 < len(crops) else None))
            if e is not None}
    return _render_template(
        ctx, "crop.html", **base_vars(ctx, page), walk=walk,
        page_title=f"{entry.crop}: {entry.tissue}, {entry.prep}",
        card=card(ctx, entry, page), stats=stats, hist=hist, entry=entry,
        csv=relative_url(page, "tables/per_crop.csv"), page_class="crop", suite_rows=suite_rows,
        suite_absent=absent)


def _copy_assets(out: Path, config) -> list[Path]:
    written = []
    for folder in reversed(_search_dirs(config, "templates")):
        for sub in ("static", "vendor"):
            src = folder / sub
            if src.is_dir():
                for path in src.rglob("*"):
                    if path.is_file():
                        target = out / sub / path.relative_to(src)
                        target.parent.mkdir(parents=True, exist_ok=True)
                        shutil.copyfile(path, target)
                        written.append(target)
    return written


def _write_tables(out: Path, store, data: SiteData) -> list[Path]:
    folder = out / "tables"
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, frame in data.tables.items():
        target = folder / f"{name}.csv"
        if data.tables_from_store:
            # The download is the store's file itself: raw values, nothing re-serialised.
            shutil.copyfile(store.table_path(name), target)
        else:
            # Computed here, written as the store writes its tables (integers as integers).
            target.write_text(table_csv(target, name, frame), encoding="utf-8")
        written.append(target)
    target = folder / "per_crop.csv"
    shutil.copyfile(store.per_crop_path, target)
    written.append(target)
    # The wider suite per crop, the store's files as they are (the study's own, where imported).
    for name in store.list_suite():
        target = folder / "suite" / f"{name}.csv"
        target.parent.mkdir(exist_ok=True)
        shutil.copyfile(store.suite_path(name), target)
        written.append(target)
    return written


def _site_base_url(base_url: str | None) -> str:
    base = base_url or site_url_from_env() or DEFAULT_LOCAL_BASE
    return base if base.endswith("/") else base + "/"


#: The footer's time of the build (base.html: "Built 2026-12-17 12:40 UTC by sitegen 0.1.0."),
#: the one part of a page that a build of the same store and inputs changes.
_BUILT_TIME = re.compile(rb"Built \d{4}-\d{2}-\d{2} \d{2}:\d{2} UTC\b")


def _same_site(new: Path, old: Path) -> bool:
    """Whether the rendered ``new`` holds the files of ``old``, byte for byte but for the
    footer's build time and the stamp (and a hand-written README.md that ``old`` keeps)."""
    if not old.is_dir():
        return False

    def listing(root: Path) -> set[str]:
        return {p.relative_to(root).as_posix() for p in root.rglob("*") if not p.is_dir()}

    ours, theirs = listing(new) - {STAMP_FILE}, listing(old) - {STAMP_FILE}
    if "README.md" not in ours:
        theirs.discard("README.md")
    if ours != theirs:
        return False
    for rel in ours:
        a, b = (new / rel).read_bytes(), (old / rel).read_bytes()
        if a != b and not (rel.endswith(".html")
                           and _BUILT_TIME.sub(b"", a) == _BUILT_TIME.sub(b"", b)):
            return False
    return True


def _swap_in(tmp: Path, site_dir: Path) -> None:
    old = site_dir.with_name(f".{site_dir.name}.old-{secrets.token_hex(4)}")
    if site_dir.exists():
        # A hand-written README of the site folder (the repo tracks site/README.md) survives.
        readme = site_dir / "README.md"
        if readme.is_file() and not (tmp / "README.md").exists():
            shutil.copyfile(readme, tmp / "README.md")
        os.replace(site_dir, old)
    os.replace(tmp, site_dir)
    shutil.rmtree(old, ignore_errors=True)


def render_site(config, store, catalog, site_dir: Path | str, *, base_url: str | None = None,
                log: Callable[[str], None] | None = None) -> list[Path]:
    """Write the complete web companion into ``site_dir`` from the store alone.

    Parameters
    ----------
    config : sitegen.config.Config
        Site title and description; ``config.root`` may hold ``templates/`` and
        ``content/pages/`` that override the project's own.
    store : sitegen.store.Store
    catalog : sitegen.catalog.Catalog
        Which crops the site shows, and their dataset, tissue, prep, region and source.
    site_dir : path-like
        The output folder; replaced as a whole once the new site is complete.
    base_url : str, optional
        Absolute URL of the published site (e.g. ``https://<user>.github.io/<repo>/``), used for
        the meshes Neuroglancer fetches; default ``$SITEGEN_SITE_URL``, else
        :data:`DEFAULT_LOCAL_BASE` (rewritten in the browser to wherever the site is served).
    log : callable, optional
        Receives one line per stage.

    Returns
    -------
    list of Path
        Every file written, under ``site_dir``.

    Raises
    ------
    StoreError
        If the store has no usable per-crop table, a table is malformed, or a crop's manifest
        entry is (nothing is written).
    ConfigError
        If the site folder may not be written as configured (:meth:`Config.output_problem`), or
        a page of the project is wrong (its file and line are named; a
        :class:`sitegen.errors.PageError`, raised as a ConfigError).
    """
    say = log or (lambda message: None)
    site_dir = Path(site_dir).resolve()
    # The folder is replaced as a whole: never one holding the store, the inputs or a user's files.
    problem = config.with_paths(site=site_dir).output_problem() or nav_problem(config)
    if problem is not None:
        raise ConfigError(problem)
    data = gather(store, catalog)
    # The pages quote the parameters the store's numbers were computed with (normally the
    # configuration's; see quoted_parameters).
    from sitegen.render.quantities import quoted_config

    config, notes = quoted_config(config, data.manifest)
    for note in notes:
        say(f"warning: {note}")
    site_dir.parent.mkdir(parents=True, exist_ok=True)
    # Staging folders of a render that was killed (never a live one: a build holds its store,
    # and serve renders in its own process).
    for stale in (*site_dir.parent.glob(f".{site_dir.name}.tmp-*"),
                  *site_dir.parent.glob(f".{site_dir.name}.old-*")):
        shutil.rmtree(stale, ignore_errors=True) if stale.is_dir() else stale.unlink(missing_ok=True)
    tmp = site_dir.with_name(f".{site_dir.name}.tmp-{secrets.token_hex(4)}")
    tmp.mkdir()
    try:
        written = _render_into(tmp, config, store, data, _site_base_url(base_url), say)
        # Every file of the new site is the renderer's: the stamp records them all, so that
        # check finds one edited or deleted later.
        outputs = [p.relative_to(tmp).as_posix() for p in tmp.rglob("*") if p.is_file()]
        # Last, inside the new site: which store state it shows (sitegen check compares).
        written.append(write_stamp(tmp, store, what="site", inputs=site_inputs(config),
                                   outputs=outputs))
        if _same_site(tmp, site_dir):
            # Nothing a reader sees changed, only the time the footer would give: the site stays
            # as it was, byte for byte (a published or committed site does not change on a build
            # that changed nothing), and only its stamp is renewed, which check reads. Its
            # outputs are digested as they stand in the site (their footers keep the old time).
            write_stamp(site_dir, store, what="site", inputs=site_inputs(config),
                        outputs=outputs)
            shutil.rmtree(tmp, ignore_errors=True)
            say(f"site: {site_dir} unchanged (its pages keep the time of the build that made them)")
        else:
            _swap_in(tmp, site_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [site_dir / p.relative_to(tmp) for p in written]


#: Front-matter keys a content page may set.
FRONT_MATTER_KEYS = ("title",)


def page_warnings(config) -> list[str]:
    """What an author of the project's pages should hear: a page whose name cannot be a page of
    the site (:func:`site_pages`), a page added to sitegen's own ``content/pages/`` that is not
    one of its :data:`PAGES` (sitegen's defaults are those alone; a project's own page goes in
    the project's folder), a front-matter key it does not know (a typo would be dropped)."""
    stems = [stem for stem, _, _ in site_pages(config)]
    lines = []
    own = REPO_ROOT / "content" / "pages"
    for folder in _search_dirs(config, "content", "pages"):
        if not folder.is_dir():
            continue
        sitegens = folder.resolve() == own.resolve()
        for path in sorted(folder.glob("*.md")):
            if path.stem not in stems:
                if sitegens:
                    lines.append(f"{path}: not rendered: sitegen's own pages are those of "
                                 "sitegen/render/pages.py's PAGES (add it there to publish it on "
                                 "every site; a project's own page goes in its own "
                                 "content/pages/)")
                else:
                    why = (f"'{path.stem}' is a folder of the site" if path.stem in _RESERVED_STEMS
                           else "a page's name is lower-case letters, digits, '-' and '_'")
                    lines.append(f"{path}: not rendered: {why}")
                continue
            meta, _ = _split_front_matter(_read_page(path), path)
            for key in sorted(set(meta) - set(FRONT_MATTER_KEYS)):
                lines.append(f"{path}: front matter {key!r} is not a key a page has "
                             f"({', '.join(FRONT_MATTER_KEYS)}); it is ignored")
    return lines


def _render_into(out: Path, config, store, data: SiteData, base_url: str, say) -> list[Path]:
    written: list[Path] = []
    for line in page_warnings(config):
        say(f"warning: {line}")
    if config.site.nav:
        # As MkDocs says of the pages its nav leaves out: written, but listed nowhere.
        listed, subpages = navigation(config, site_pages(config))
        left = [stem for stem, _, _ in site_pages(config)
                if stem not in {s for s, _, _ in listed} and stem not in subpages]
        if left:
            say(f"site: {len(left)} page(s) are not in [site] nav, so only a link of another "
                f"page leads to them: {', '.join(left)}")
    from sitegen.render.cache import RenderCache

    cache = RenderCache(config.path("render_cache"))
    env = _environment(_search_dirs(config, "templates"))
    written += _copy_assets(out, config)
    written += _write_tables(out, store, data)
    say(f"site: tables {', '.join(data.tables)} "
        f"({'from the store' if data.tables_from_store else 'computed from the per-crop rows'})")
    suite_stats = {scope: data.tables[f"suite_stats_{scope}"] for scope in ("native", "matched")
                   if f"suite_stats_{scope}" in data.tables}
    figure_list = figs.render_figures(data.per_crop, data.tables["region_matched"],
                                      data.tables["effect_sizes"], out / "figures",
                                      suite_stats=suite_stats, cache=cache)
    written += [out / f.svg for f in figure_list] + [out / f.png for f in figure_list]
    assets: dict[str, CropAssets] = {}
    for entry in data.entries:
        # A crop the build recorded has its own manifest entry; an imported row may have the
        # study's recorded geometry instead (neuroglancer.imported_geometry).
        recorded = data.manifest.get("crops", {}).get(entry.crop)
        imported = ng_module.imported_geometry_of(data.manifest, entry.crop)
        a = build_crop_assets(store=store, entry=entry, row=data.row(entry.crop), cache=cache,
                              manifest_entry=recorded if recorded is not None else imported,
                              out_dir=out, site_base_url=base_url,
                              imported_cell=(imported or {}).get("analysed_cell"),
                              ecs_classes=tuple(config.data.ecs_classes))
        assets[entry.crop] = a
        written += list(a.files)
    n_meshed = sum(a.has_mesh for a in assets.values())
    glb_bytes = sum(a.glb_total_bytes for a in assets.values())
    say(f"site: gallery of {len(assets)} crop{'' if len(assets) == 1 else 's'}, {n_meshed} "
        f"with meshes, "
        f"GLBs {glb_bytes / 1e6:.1f} MB in all (budget {glb.FACE_BUDGET} faces per mesh)")
    outliers = {r["crop"]: r for r in data.tables["outliers"].to_dict("records")}
    ctx = Context(config=config, data=data, figures=figure_list, assets=assets,
                   outlier_crops=outliers, env=env,
                   built=_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
                   base_url=base_url,
                   suite_files=tuple(store.list_suite()), pages=site_pages(config),
                   gap_floor_crops=gap_floor_crops(data.per_crop,
                                                   config.analysis.working_voxel_nm))
    for stem, page, _ in ctx.pages:
        target = out / page
        target.write_text(_render_markdown_page(ctx, stem, page), encoding="utf-8")
        written.append(target)
    (out / "crops").mkdir(exist_ok=True)
    for entry in data.entries:
        hist = None
        with contextlib.suppress(StoreError):
            arrays = store.read_arrays(entry.crop)
            if "vertices" in arrays and "faces" in arrays:
                _, _, values = glb.patch_mesh(arrays)
                hist = figs.crop_histograms(values, out / "crops", entry.crop, cache=cache)
        if hist is not None:
            written += [out / hist.svg, out / hist.png]
        target = out / "crops" / f"{entry.crop}.html"
        target.write_text(_render_crop_page(ctx, entry, hist), encoding="utf-8")
        written.append(target)
    # Last of the pages: the search index reads them as written.
    indexed = [page for _, page, _ in ctx.pages] + [f"crops/{e.crop}.html" for e in data.entries]
    written.append(write_search_index(out, indexed, config.site.title))
    if cache.hits or cache.misses:
        say(f"site: {cache.hits} drawing(s) from the render cache, {cache.misses} drawn "
            f"({cache.folder})")
    cache.prune()
    nojekyll = out / ".nojekyll"
    nojekyll.write_text("", encoding="utf-8")  # GitHub Pages: serve files as they are
    written.append(nojekyll)
    return written

