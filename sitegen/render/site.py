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

import math

import contextlib
import dataclasses
import datetime as _dt
import functools
import html as _html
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
import numpy as np
import pandas as pd
from markupsafe import Markup, escape as _escape_html

from sitegen.errors import ConfigError, PageError, StoreError
from sitegen.render import figures as figs
from sitegen.render import glb
from sitegen.render import neuroglancer as ng_module
from sitegen.store import PUBLISHED_FILES, table_csv
from sitegen.render.format import KINDS, fmt, fmt_bracket, kind_of
from sitegen.render.stamp import STAMP_FILE, write_stamp
from sitegen.render.gallery import CropAssets, build_crop_assets
from sitegen.render.mathml import restore_math, stash_math_lines
from sitegen.render.pages import (PAGES, REPO_ROOT, _RESERVED_STEMS, _find_page, _read_page,
                                  _search_dirs, _split_front_matter, page_title, site_inputs,
                                  site_pages)
from sitegen.render.quantities import and_list, has_all_figures
from sitegen.render.references import READING_GUIDE, REFERENCES, WHOLE_CELL_RADIUS_NM
from sitegen.render.urls import relative_url, site_url_from_env
from sitegen.render.views import cell_fraction_mirror as mirrored_cell_fraction
from sitegen.render.views import (CROP_STAT_COLUMNS, SHOWN_COLUMNS, TABLE_KEYS, RowView,
                                  crop_provenance, names_tubules,
                                  crop_suite_columns,
                                  column_tip, is_text_column, text_cell, empty_table_text,
                                  column_header, measured_span, measured_value,
                                  no_kind_choice, number_attrs, number_text, row_key, table_rows,
                                  table_view, flat_cut_bracket,
                                  suite_origin as views_suite_origin)
from sitegen.stats import PREP_CHEMICAL, PREP_HPF, build_tables, gap_counts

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
    """

    per_crop: pd.DataFrame
    tables: Mapping[str, pd.DataFrame]
    tables_from_store: bool
    manifest: Mapping[str, Any]
    catalog: Any
    entries: tuple
    published: Mapping[str, pd.DataFrame] = field(default_factory=dict)
    suite: Mapping[str, pd.DataFrame] = field(default_factory=dict)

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
    if "dataset" not in per_crop.columns:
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
                    published=published, suite=suite)


# ---------------------------------------------------------------------------------------------
# Number views: the only way a value reaches a page
# ---------------------------------------------------------------------------------------------

def _gradient(cmap: str) -> str:
    from matplotlib import colormaps

    stops = colormaps[cmap](np.linspace(0, 1, 11))[:, :3]
    parts = [f"#{int(round(r * 255)):02x}{int(round(g * 255)):02x}{int(round(b * 255)):02x}"
             for r, g, b in stops]
    return f"linear-gradient(to right, {', '.join(parts)})"


# ---------------------------------------------------------------------------------------------
# Rendering
# ---------------------------------------------------------------------------------------------

class _Stash:
    """Block HTML kept out of Markdown's way: placeholders in, HTML back after conversion."""

    def __init__(self) -> None:
        self.tag = "HTMLSTASH" + secrets.token_hex(4).upper()
        self.items: dict[str, str] = {}
        self.blocks: set[str] = set()

    def put(self, html_text: str) -> Markup:
        """An inline placeholder for ``html_text``."""
        key = f"{self.tag}X{len(self.items)}X"
        self.items[key] = str(html_text)
        return Markup(key)

    def block(self, html_text: str) -> Markup:
        """A placeholder that is a paragraph of its own, whatever text surrounds the call."""
        key = self.put(html_text)
        self.blocks.add(str(key))
        return Markup("\n\n") + key + Markup("\n\n")

    def restore(self, text: str) -> str:
        for key, value in self.items.items():
            if key in self.blocks:
                text = text.replace(f"<p>{key}</p>", value)
            text = text.replace(key, value)
        return text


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


@dataclass
class _Context:
    """What a page render needs; built once per build, shared read-only by the page renders."""

    config: Any
    data: SiteData
    figures: list
    assets: dict[str, CropAssets]
    outlier_crops: dict[str, Mapping[str, Any]]
    env: jinja2.Environment
    built: str
    base_url: str
    suite_files: tuple[str, ...] = ()
    pages: tuple[tuple[str, str, str], ...] = PAGES


def flagged_on(outlier: Mapping[str, Any]) -> str:
    """What an outlier candidate was flagged on, in the page's words: '|H|', '|d|' or '|H| and
    |d|' (the outliers table's ``channel``: H, d or both)."""
    channel = str(outlier["channel"])
    return {"H": "|H|", "d": "|d|", "both": "|H| and |d|"}.get(channel, channel)


def _card(ctx: _Context, entry, page: str) -> dict[str, Any]:
    row = ctx.data.row(entry.crop)
    assets = ctx.assets[entry.crop]
    channels = []
    for name, ch in assets.channels.items():
        # A range the card does not take from the store as it stands is plain text, without the
        # attributes that tie a number to its store cell: a symmetric lo (-hi), a widened hi, and
        # the n/a of a channel that has no range (no kept gap, though the store has a default).
        no_range = not (math.isfinite(ch.lo) and math.isfinite(ch.hi))
        lo_text = (Markup("<span>{}</span>").format(fmt(ch.lo, kind_of(ch.hi_column)))
                   if ch.lo_column is None or no_range else
                   Markup("<span {}>{}</span>").format(number_attrs("per_crop", entry.crop, ch.lo_column),
                                                       number_text(ch.lo, ch.lo_column)))
        hi_attrs = number_attrs("per_crop", entry.crop, ch.hi_column)
        hi_text = (Markup("<span>{}</span>").format(fmt(ch.hi, kind_of(ch.hi_column)))
                   if ch.widened or no_range else
                   Markup("<span {}>{}</span>").format(hi_attrs, number_text(ch.hi, ch.hi_column)))
        channels.append({
            "name": name, "label": ch.label, "lo": lo_text, "hi": hi_text, "widened": ch.widened,
            "gradient": _gradient(ch.cmap), "empty": no_range,
            "glb": relative_url(page, ch.glb) if ch.glb else None,
            "poster": relative_url(page, ch.poster) if ch.poster else None,
        })
    outlier = ctx.outlier_crops.get(entry.crop)
    coarse = row is not None and str(row.get("coarse_flag", "")).lower() == "true"
    return {
        "coarse": str(row.get("native_voxel_nm", "")) if coarse else None,
        "crop": entry.crop, "dataset": entry.dataset, "tissue": entry.tissue, "prep": entry.prep,
        "region_group": entry.region_group, "anatomy": entry.anatomy, "note": entry.note,
        "region_filter": _region_names(ctx.data.entries).get((entry.region_group, entry.tissue), ""),
        "bdclip": RowView("per_crop", row).num("gap_bounded_frac"),
        "view": RowView("per_crop", row),
        "outlier": outlier,
        "flagged_on": flagged_on(outlier) if outlier is not None else None,
        "outlier_view": RowView("outliers", outlier) if outlier is not None else None,
        "channels": channels, "has_mesh": assets.has_mesh,
        "neuroglancer": assets.neuroglancer_url,
        "page": relative_url(page, f"crops/{entry.crop}.html"),
    }


def _some_of(part: int, whole: int) -> str:
    """'3 of the 20 crops', or where they are all: 'all 20 crops', 'both crops', 'the crop'
    (for the provenance note)."""
    if part != whole:
        return f"{fmt(part, 'count')} of the {fmt(whole, 'count')} crop{'' if whole == 1 else 's'}"
    return {1: "the crop", 2: "both crops"}.get(whole, f"all {fmt(whole, 'count')} crops")


def _page_globals(ctx: _Context, page: str, stash: _Stash) -> dict[str, Any]:
    data = ctx.data
    anchors: set[str] = set()   # the ids this page's tables have taken so far

    def frame_of(table: str) -> pd.DataFrame:
        # A page names a table: say which exist when it is not one of them.
        if table == "per_crop":
            return data.per_crop
        if table not in data.tables:
            raise PageError(f"no table {table!r} (tables: per_crop, "
                            f"{', '.join(sorted(data.tables))})")
        return data.tables[table]

    def value(table: str, key: str, column: str, kind: str | None = None) -> Markup:
        if kind is not None:
            raise PageError(no_kind_choice(column))
        frame = frame_of(table)
        hits = [r for r in frame.to_dict("records") if row_key(table, r) == key]
        if len(hits) != 1:
            keys = sorted({row_key(table, r) for r in frame.to_dict("records")})
            shown = ", ".join(repr(k) for k in keys[:8]) + (", ..." if len(keys) > 8 else "")
            raise PageError(f"table {table!r} has {len(hits)} rows with key {key!r} (a key is "
                            f"{'|'.join(TABLE_KEYS.get(table, ('crop',)))}; keys: {shown})")
        return RowView(table, hits[0], stash.put).num(column)

    def render_block(template: str, **kw: Any) -> Markup:
        return stash.block(ctx.env.get_template(template).render(**_base_vars(ctx, page), **kw))

    def results_table(name: str, caption: str = "", view: str | None = None,
                      **where: str) -> Markup:
        # ``where`` keeps the rows whose columns equal the values given (e.g. one group type of
        # the suite's statistics); the CSV download is always the whole table. ``view`` shows
        # another set of its columns (views.SHOWN_COLUMNS["<name>:<view>"]).
        if view is not None and f"{name}:{view}" not in SHOWN_COLUMNS:
            raise PageError(f"results_table({name!r}, view={view!r}): table {name!r} has no view "
                            f"{view!r}" + _views_of(name))
        frame = frame_of(name)
        for column, value in where.items():
            frame = frame[frame[column].astype(str) == str(value)]
        # The anchor names the selection too: one table shown twice (per tissue, per region
        # group) gets two ids, as HTML requires.
        anchor = "-".join(["table", name, *(re.sub(r"[^A-Za-z0-9_-]+", "-", str(v))
                                            for v in ((view,) if view else ()) + tuple(where.values()))])
        # The same selection twice on a page, or two values that read alike once slugged ("a b"
        # and "a-b"), get -2, -3, ...: ids stay unique, and the first keeps the plain one.
        base, k = anchor, 1
        while anchor in anchors:
            k += 1
            anchor = f"{base}-{k}"
        anchors.add(anchor)
        # The per-crop table's names link to the crops' own pages (every crop of the store has
        # one).
        links = ({e.crop: relative_url(page, f"crops/{e.crop}.html") for e in data.entries}
                 if name == "per_crop" else None)
        # Its outlier candidates carry the cards' badge, linking to the candidates' table: the
        # rows the tables "without the candidates" leave out are seen where every crop is.
        badges = ({crop: {"text": "outlier candidate", "href": relative_url(
                       page, "results.html#outlier-candidates"),
                   "title": f"Outlier candidate (flagged on {flagged_on(o)}): "
                            "never rejected automatically; left out of the tables without the "
                            "candidates"}
                   for crop, o in ctx.outlier_crops.items()}
                  if name == "per_crop" else None)
        return render_block("_table.html", table=table_view(frame, name, view, links, badges),
                            caption=caption,
                            empty=empty_table_text(name, data.per_crop), anchor=anchor)

    def has_table(name: str) -> bool:
        return name in data.tables

    def has_suite(name: str) -> bool:
        # Whether the store holds the wider suite's per-crop table ``name`` with rows (the
        # study's imported suite has no matched volume fractions, for one).
        frame = data.suite.get(name)
        return frame is not None and not frame.empty

    def has_figure(key: str) -> bool:
        return any(f.key == key for f in ctx.figures)

    def cell_fraction_mirror() -> dict[str, str] | None:
        # Whether the suite's cell-fraction rows mirror its ECS-fraction rows (views).
        crops = mirrored_cell_fraction(data.suite.get("native_volume_fraction"))
        return None if crops is None else {"crops": fmt(crops, "count")}

    def figure(key: str) -> Markup:
        fig = next((f for f in ctx.figures if f.key == key), None)
        if fig is None:
            raise PageError(f"no figure {key!r} (figures: "
                            f"{', '.join(f.key for f in ctx.figures)})")
        return render_block("_figure.html", fig=fig)

    def gallery() -> Markup:
        cards = [_card(ctx, e, page) for e in data.entries]
        return render_block("_gallery.html", cards=cards, filters=_filters(data.entries))

    def reading_guide() -> Markup:
        rows = [{"h": fmt(e.h_per_nm, "parameter"), "r": fmt(e.radius_nm, "sigma"),
                 "rc": fmt(e.cylinder_radius_nm, "sigma"), "what": e.meaning}
                for e in READING_GUIDE]
        return render_block("_reading_guide.html", rows=rows)

    def references() -> Markup:
        return render_block("_references.html", refs=REFERENCES)

    def cite(*numbers: int) -> Markup:
        links = [Markup('<a href="#ref-{0}">{0}</a>').format(int(n)) for n in numbers]
        return stash.put(Markup("[") + Markup(", ").join(links) + Markup("]"))

    def count(table: str) -> Markup:
        if table == "ungrouped":
            frame = data.per_crop[data.per_crop["region_group"] == ""]
        else:
            frame = frame_of(table)
        return stash.put(Markup('<span data-count-of="{}">{}</span>').format(
            table, fmt(len(frame), "count")))

    def measured(key: str, kind: str) -> Markup:
        # A key no measurement gives is a misspelling (one the store lacks reads "n/a": a store
        # measured by older code, or one never measured).
        from sitegen.analysis.calibration import FIGURE_KEYS
        from sitegen.analysis.suite_calibration import SUITE_FIGURE_KEYS

        keys = (FIGURE_KEYS - {"params"}) | SUITE_FIGURE_KEYS
        if key not in keys:
            raise PageError(f"no measured figure {key!r} (figures: {', '.join(sorted(keys))})")
        known_kind(kind)
        return stash.put(measured_span(data.manifest, key, kind))

    def known_kind(kind: str) -> None:
        if kind not in KINDS:
            raise PageError(f"unknown number kind {kind!r} (kinds: {', '.join(KINDS)}; "
                            "sitegen.render.format)")

    def named(where: Any, name: str, what: str, prefix: str = "") -> Any:
        # A helper's name that the code does not define: the page's misspelling, named with the
        # names it could have meant.
        if not isinstance(name, str) or name.startswith("_") or not hasattr(where, name):
            known = (sorted(f.name for f in dataclasses.fields(where))
                     if dataclasses.is_dataclass(where) else
                     sorted(n for n in vars(where) if n.isupper() and not n.startswith("_")))
            raise PageError(f"no {what} {str(prefix) + str(name)!r} ({what}s: {', '.join(known)})")
        return getattr(where, name)

    def quoted(label: str, value: Any, kind: str) -> Markup:
        # A parameter or rule quoted in the text, tagged so a test can trace it to the code.
        known_kind(kind)
        return stash.put(Markup('<span data-param="{}" data-kind="{}">{}</span>').format(
            label, kind, fmt(value, kind)))

    def param(name: str, kind: str) -> Markup:
        # Analysis parameters come from the configuration, so the Methods text follows a change.
        return quoted(name, named(ctx.config.analysis, name, "[analysis] parameter"), kind)

    def stat_param(name: str, kind: str) -> Markup:
        # The across-crop rules (outlier thresholds, interval level) as sitegen.stats applies them.
        import sitegen.stats as stats_module

        return quoted(f"stats.{name}", named(stats_module, name, "statistics rule", "stats."), kind)

    def bootstrap_coverage() -> dict[str, str]:
        # How often a median's percentile-bootstrap interval can cover the true median with n
        # crops: the interval never leaves [min, max], which brackets the median with probability
        # 1 - 2^(1-n). "enough" is the fewest crops that reach the nominal level (six at 95 %),
        # "short" the coverage of each smaller n from two, computed rather than typed.
        import sitegen.stats as stats_module

        words = dict(enumerate(("zero", "one", "two", "three", "four", "five", "six", "seven",
                                "eight", "nine", "ten")))
        n, short = 2, []
        while 1 - 2.0 ** (1 - n) < stats_module.CONFIDENCE:
            short.append(f"{100 * (1 - 2.0 ** (1 - n)):.0f} % with "
                         + (f"{words.get(n, n)} crops" if n == 2 else f"{words.get(n, n)}"))
            n += 1
        return {"enough": str(words.get(n, n)),
                "short": ", ".join(short[:-1]) + (", " if len(short) > 2 else " and ") + short[-1]
                if len(short) > 1 else "".join(short)}

    def suite_measures() -> str:
        # How many per-crop measures the suite's statistics test (sitegen.suite_stats), at the
        # scales and thresholds the store's tables were measured at (22 at the study's).
        from sitegen.suite_stats import metrics_of_tables

        return fmt(len(metrics_of_tables(data.suite, "native")), "count")

    def summary_param(name: str, kind: str) -> Markup:
        # The per-crop summary's fixed rules (the gap colour range) as sitegen.analysis.summary
        # applies them.
        import sitegen.analysis.summary as summary_module

        return quoted(f"summary.{name}", named(summary_module, name, "summary rule", "summary."),
                      kind)

    def provenance_note() -> Markup:
        # Where this build's per-crop numbers come from; the pages must never present phantoms
        # as data, or the study's imported values as this pipeline's measurements.
        origin = crop_provenance(data.per_crop, data.manifest)
        parts = []
        if origin["synthetic"]:
            one = origin["synthetic"] == 1
            parts.append(Markup(
                "<strong>{} of this build {}</strong>, written in "
                "the CellMap layout by the companion's generator to stand in for the bucket's crops; "
                "{} numbers demonstrate the pipeline and are not results of the study.").format(
                _some_of(origin["synthetic"], origin["rows"]).capitalize(),
                "is a synthetic phantom" if one else "are synthetic phantoms",
                "its" if one else "their"))
        if origin["elsewhere"]:
            # A project's own crops: what the pages say of CellMap's data is not said of them.
            parts.append(Markup(
                "{} of this build {} read from outside the CellMap bucket, from the sources "
                "its catalog names (in CellMap's layout).").format(
                _some_of(origin["elsewhere"], origin["rows"]).capitalize(),
                "was" if origin["elsewhere"] == 1 else "were"))
        if origin["imported"]:
            published = ctx.config.site.published_url.strip()
            table = (Markup('<a href="{}">the study\'s published per-crop table</a>').format(
                published) if published else Markup("the study's published per-crop table"))
            parts.append(Markup(
                "<strong>The per-crop values of {} are imported</strong> ({}{}): this build did not measure them; it computed the "
                "tables, figures and pages from them. The Methods describe how <code>sitegen</code> "
                "measures a crop when it analyses one; the imported values were measured by the "
                "study's own scripts, which follow the same specification but may differ where "
                "these pages name a choice of <code>sitegen</code>'s (such as where the contact "
                "gap is sampled, the suite's flat cut, or the area its protrusion densities are "
                "counted on).").format(
                _some_of(origin["imported"], origin["rows"]), table,
                # The inspection record's statistics (sitegen.inspection), where rows hold them.
                (Markup(", with the statistics of the study's inspection record that the table "
                        "leaves out, such as the ECS-facing fraction")
                 if "ecs_facing_frac" in data.per_crop.columns else Markup(""))
                + (Markup(", and its wider metric suite") if data.suite else Markup(""))))
            if has_all_figures(data.manifest):
                suite_floors = all(measured_value(data.manifest, k) is not None for k in (
                    "suite_tilted_roughness_max_nm", "suite_tilted_fraction_flat",
                    "suite_sinusoid_error_max", "suite_sphere_area_factor"))
                parts.append(Markup(
                    "The figures the Methods give of the method itself (the noise floor of |H|, "
                    "the bias on a thin cylinder, the effective scale of the protrusion smoothing{}) "
                    "are <code>sitegen</code>'s own, measured on test surfaces at this build's "
                    "parameters (<code>sitegen measure</code>).").format(
                    Markup(", the floors of the wider suite's membrane measures")
                    if suite_floors else Markup("")))
        if not parts:
            return Markup("")
        return stash.block(Markup('<p class="provenance" data-provenance="{}">{}</p>').format(
            ",".join(f"{k}={v}" for k, v in sorted(origin.items())), Markup(" ").join(parts)))

    def has_column(*columns: str) -> bool:
        # What this store's per-crop table holds: a render-only build of the published table
        # lacks the extras (robust channel, adaptive gap range), and the text must follow.
        return all(c in data.per_crop.columns for c in columns)

    def suite_origin() -> str | None:
        # Whose wider-suite rows the store holds (views.suite_origin, as the paper reads it).
        return views_suite_origin(data.suite.get("native_topology"))

    def flat_cut() -> dict[str, str] | None:
        # The flat cuts the store's suite rows allow (views.flat_cut_bracket), printed as a
        # bracket that holds them: on the study's imported rows, where its unstated cut lies.
        found = flat_cut_bracket([data.suite.get("native_topology"),
                                  data.suite.get("matched_topology")])
        if found is None or found["lo"] <= 0:
            return None
        lo, hi = fmt_bracket(found["lo"], found["hi"])
        return {"lo": lo, "hi": hi, "n": fmt(found["n"], "count")}

    def published_check(name: str) -> Markup:
        # Where the store keeps a study's published version of a table, say how the recomputed
        # one compares, row by row: a reader holding the paper's table must not be left to find a
        # difference alone.
        published = data.published.get(name)
        if published is None:
            return Markup("")
        from sitegen import stats as stats_module

        keys = TABLE_KEYS[name]
        diffs = stats_module.differences_from_published(data.tables[name], published, keys)
        rows = {d["key"] for d in diffs}
        # Rows of this table that differ (in both with other values, or here only).
        ours_differ = {d["key"] for d in diffs if d["column"] is not None or d["ours"]}
        n = len(data.tables[name])
        parts = [Markup("Compared with the study's published <code>{}</code> (kept in the store): "
                        "{} of the {} rows here agree with it to float rounding.").format(
            PUBLISHED_FILES[name], fmt(n - len(ours_differ), "count"), fmt(n, "count"))]
        for key in sorted(rows):
            label = " / ".join(key)
            n_diff = next((d for d in diffs if d["key"] == key and d["column"] == "n_crops"), None)
            if n_diff is not None:
                group = data.per_crop[data.per_crop[list(keys)].astype(str).apply(tuple, axis=1)
                                      == key]
                parts.append(Markup("{} differs: n = {} here, {} in the published table, while the "
                                    "per-crop table holds {} such crops; the row here is computed "
                                    "from them.").format(
                    label, fmt(n_diff["ours"], "count"), fmt(n_diff["published"], "count"),
                    fmt(len(group), "count")))
                # Which of them the published row holds, where one set of them reproduces it.
                row = next(r for r in published.to_dict("records")
                           if tuple(str(r[k]) for k in keys) == key)
                subsets = stats_module.published_subsets(data.per_crop, keys, key, row)
                if len(subsets) == 1:
                    others = sorted(set(group["crop"].astype(str)) - set(subsets[0]))
                    parts.append(Markup("Its published values are those of {} alone, summarised "
                                        "as here: the published table leaves out {}.").format(
                        and_list(subsets[0]), and_list(others)))
            else:
                columns = sorted({d["column"] for d in diffs if d["key"] == key and d["column"]})
                parts.append(Markup("{} differs in {}.").format(
                    label, ", ".join(columns) if columns else "its presence"))
        return stash.block(Markup('<p class="published-check" data-published-table="{}">{}</p>').format(
            name, Markup(" ").join(parts)))

    def gap_floor() -> dict[str, Any] | None:
        # Crops whose median gap is one working voxel, the least the grid can read (the paper
        # quotes the total as \NCropsGapAtFloor).
        from sitegen.stats import gap_at_floor

        if "gap_p50_nm" not in data.per_crop.columns:
            return None
        voxel = ctx.config.analysis.working_voxel_nm
        table = gap_at_floor(data.per_crop, voxel)
        if not table["at_floor"].sum():
            return None
        groups = [{"tissue": r.tissue, "prep": r.prep, "at": fmt(int(r.at_floor), "count"),
                   "n": fmt(int(r.n_with_gap), "count")}
                  for r in table.itertuples() if r.at_floor]
        return {"voxel": fmt(voxel, "parameter"), "next": fmt(voxel * math.sqrt(2), "gap"),
                "at": fmt(int(table["at_floor"].sum()), "count"),
                "n": fmt(int(table["n_with_gap"].sum()), "count"), "groups": groups}

    def concordance() -> dict[str, str] | None:
        # How closely the crops' median |d| follows their median |H| (sitegen.stats; the paper
        # quotes the same figure as \AbsHAbsDSpearman).
        from sitegen.stats import CONCORDANCE_MIN_CROPS, CONCORDANCE_STRONG, channel_concordance

        rho, n = channel_concordance(data.per_crop)
        if not math.isfinite(rho):
            return None
        # "Strong" needs the crops to say it: below CONCORDANCE_MIN_CROPS a rank correlation of
        # 1 is too likely by chance (1/6 with three crops) to conclude from. Only a positive one
        # is the concordance the text explains (|d| ranking the crops as |H| does).
        few = n < CONCORDANCE_MIN_CROPS
        return {"rho": fmt(rho, "delta"), "n": fmt(n, "count"), "few": few,
                "strong": rho >= CONCORDANCE_STRONG and not few}

    def multiple_testing(name: str) -> dict[str, str] | None:
        # How many rows of a statistics table (the suite's, or Metric 8's effect sizes) pass
        # p < 0.05, how many survive a 5 % false-discovery rate (its q column), and how many
        # could pass at all: an exact p of a few crops has a floor (two per preparation: 1/3),
        # so chance alone makes at most one in twenty of those rows, not of every row, read
        # p < 0.05.
        from sitegen.stats import smallest_mann_whitney_p

        frame = data.tables.get(name)
        # The suite's statistics name them mw_p / mw_q, Metric 8's effect sizes in full.
        p_col, q_col = (("mann_whitney_p", "mann_whitney_q") if name == "effect_sizes"
                        else ("mw_p", "mw_q"))
        if frame is None or frame.empty or q_col not in frame.columns:
            return None
        p = pd.to_numeric(frame[p_col], errors="coerce")
        q = pd.to_numeric(frame[q_col], errors="coerce")
        sizes = zip(pd.to_numeric(frame["n_chem"], errors="coerce").fillna(0).astype(int),
                    pd.to_numeric(frame["n_hpf"], errors="coerce").fillna(0).astype(int))
        reachable = sum(1 for n1, n2 in sizes if smallest_mann_whitney_p(n1, n2) < 0.05)
        return {"rows": fmt(len(frame), "count"), "p05": fmt(int((p < 0.05).sum()), "count"),
                "q05": fmt(int((q < 0.05).sum()), "count"),
                "reachable": fmt(reachable, "count"),
                "by_chance": fmt(0.05 * reachable, "gap")}  # a row count to one decimal

    def volumes() -> dict[str, str]:
        # How many (tissue, preparation) groups draw all their crops from one dataset (one
        # FIB-SEM volume): there the preparation cannot be told apart from the sample.
        frame = data.per_crop
        per_group = frame.groupby(["tissue", "prep"], sort=True)["dataset"].nunique()
        several = [f"{tissue} {prep}, from {fmt(int(n), 'count')} volumes"
                   for (tissue, prep), n in per_group.items() if n > 1]
        return {"groups": fmt(len(per_group), "count"),
                "one": fmt(int((per_group == 1).sum()), "count"),
                "several": and_list(several) if 0 < len(several) < len(per_group) else ""}

    def gapless_groups() -> list[dict[str, str]]:
        # (tissue, prep) groups where some crops have no median gap (a lone cell, or every
        # vertex boundary-uncertain): their g is over fewer crops than the table's n says.
        if "gap_p50_nm" not in data.per_crop.columns:
            return []
        counts = gap_counts(data.per_crop, ["tissue", "prep"])
        return [{"tissue": r.tissue, "prep": r.prep, "with_gap": fmt(r.n_with_gap, "count"),
                 "n": fmt(r.n_crops, "count")}
                for r in counts.itertuples(index=False) if r.n_with_gap < r.n_crops]

    def one_prep_groups() -> list[dict[str, str]]:
        # Region groups whose crops are all of one preparation: the region-matched table leaves
        # them out, so the page names them rather than let them vanish.
        per_crop = data.per_crop
        grouped = per_crop[per_crop["region_group"].astype(str) != ""]
        out = []
        for (tissue, group), sub in grouped.groupby(["tissue", "region_group"], sort=True):
            preps = sorted(set(sub["prep"].astype(str)))
            if len(preps) == 1:
                out.append({"tissue": str(tissue), "region_group": str(group), "prep": preps[0],
                            "n": len(sub)})
        return out

    def region_mixing_note(url_of_results: str) -> Markup:
        # A per-tissue row pools its tissue's region groups, whatever preparations imaged them:
        # a group imaged with one preparation only weighs on one side of the row's comparison.
        # The paper says so under its per-tissue table; the pages say it beside theirs.
        lone = one_prep_groups()
        ungrouped = int((data.per_crop["region_group"].astype(str) == "").sum())
        why = []
        if lone:
            why.append(Markup("{} {} imaged with one preparation only").format(
                and_list([Markup("{} {} ({} {} crop{})").format(
                    g["tissue"], g["region_group"], g["n"], g["prep"],
                    "" if g["n"] == 1 else "s") for g in lone]),
                "was" if len(lone) == 1 else "were"))
        if ungrouped:
            why.append(Markup("{} crop{} no region group, and so no match").format(
                ungrouped, " has" if ungrouped == 1 else "s have"))
        matched = "region_matched" in data.tables and len(data.tables["region_matched"]) > 0
        text = Markup("A per-tissue row pools the tissue's region groups, so a region imaged "
                      "with one preparation only can move it.")
        if why:
            text += Markup(" In this build, {}.").format(and_list(why))
        if matched:
            text += Markup(' The <a href="{}">region-matched groups</a>, which hold the region '
                           "fixed, are the comparison to read for an effect of the "
                           "preparation.").format(url_of_results + "#region-matched")
        else:
            text += Markup(" This build has no region group imaged with both preparations, "
                           "so no comparison holds the region fixed.")
        return text

    def native_voxel_mismatches(alike: bool = False) -> list[dict[str, str]]:
        # Tissues whose two preparations were imaged at different native voxels: there a native
        # width or gap percentile can be the voxel floor itself, and the text must say so. With
        # ``alike``, the tissues whose two preparations share their voxels instead, so that the
        # text names every tissue.
        frame = data.suite.get("native_ecs_width")
        if frame is None or "voxel_nm" not in frame.columns:
            return []
        # The suite's voxel_nm is the largest edge; where this store read the crop, its native
        # voxel z,y,x says whether the edges differ, and a voxel is then named whole.
        edges: dict[str, tuple[float, ...]] = {}
        per_crop = data.per_crop
        if "native_voxel_nm" in per_crop.columns:
            for crop, text in zip(per_crop["crop"].astype(str), per_crop["native_voxel_nm"]):
                axes = _voxel_edges(text)
                if axes is not None:
                    edges[crop] = axes

        def voxel(crop: str, largest: float) -> tuple[float, ...]:
            axes = edges.get(crop)
            return axes if axes is not None and len(set(axes)) > 1 else (largest,)

        def words(axes: tuple[float, ...]) -> str:
            return (f"{fmt(axes[0], 'parameter')} nm" if len(axes) == 1 else
                    " × ".join(fmt(a, "parameter") for a in axes) + " nm (z, y, x)")

        out = []
        for tissue, sub in frame.groupby("tissue", sort=True):
            sizes = {}
            for prep in (PREP_CHEMICAL, PREP_HPF):
                mine = sub[sub["prep"] == prep]
                largest = pd.to_numeric(mine["voxel_nm"], errors="coerce")
                sizes[prep] = sorted({voxel(str(c), float(v)) for c, v in
                                      zip(mine.get("crop", pd.Series("", index=mine.index)),
                                          largest) if math.isfinite(v)},
                                     key=lambda axes: (max(axes), axes))
            if all(sizes.values()) and (sizes[PREP_CHEMICAL] == sizes[PREP_HPF]) == alike:
                out.append({"tissue": str(tissue), **{
                    prep: (and_list([fmt(a[0], "parameter") for a in v_list], "or") + " nm"
                           if all(len(a) == 1 for a in v_list) else
                           and_list([words(a) for a in v_list], "or"))
                    for prep, v_list in sizes.items()}})
        return out

    def native_voxels() -> dict[str, Any] | None:
        # The crops' native voxel sizes, for the text: from the per-crop rows (what this store
        # read), else from the suite's per-crop tables (an imported store: the study's record).
        # Crops coarser than the working grid are named, with their voxel.
        per_crop = data.per_crop
        sizes: set[float] = set()
        anisotropic = 0
        if "native_voxel_nm" in per_crop.columns:
            for text in per_crop["native_voxel_nm"]:
                axes = _voxel_edges(text)
                if axes is not None:
                    sizes |= set(axes)
                    anisotropic += len(set(axes)) > 1   # as the crop pages decide it
        frame = data.suite.get("native_ecs_width")
        if not sizes and frame is not None and "voxel_nm" in frame.columns:
            sizes = set(pd.to_numeric(frame["voxel_nm"], errors="coerce").dropna())
        sizes = {v for v in sizes if math.isfinite(v) and v > 0}
        if not sizes:
            return None
        words = [fmt(v, "parameter") for v in sorted(sizes)]
        coarse = []
        if "coarse_flag" in per_crop.columns:
            flagged = per_crop[per_crop["coarse_flag"].astype("boolean").fillna(False)]
            coarse = [{"crop": r["crop"], "voxel": str(r.get("native_voxel_nm", ""))}
                      for r in flagged.to_dict("records")]
        return {"sizes": and_list(words, "or"), "n_anisotropic": anisotropic,
                "coarse": coarse}

    def has_measured(*keys: str) -> bool:
        return all(measured_value(data.manifest, k) is not None for k in keys)

    def suite_param(name: str, kind: str) -> Markup:
        # The wider suite's parameters come from the configuration ([suite]).
        return quoted(f"suite.{name}", named(ctx.config.suite, name, "[suite] parameter"), kind)

    def suite_default(name: str, kind: str) -> Markup:
        # A [suite] parameter's default, quoted where the text says why the default is what it is.
        from sitegen.analysis.suite import SuiteParams

        return quoted(f"suite_default.{name}", named(SuiteParams(), name, "[suite] parameter"),
                      kind)

    def suite_is_default(name: str) -> bool:
        from sitegen.analysis.suite import SuiteParams

        return getattr(ctx.config.suite, name) == getattr(SuiteParams(), name)

    def suite_trim_is_metric8() -> bool:
        # The suite's curvature shares are trimmed as Metric 8's curvature channel (sigma_d) by
        # default; the two are separate settings, and the text says so when they differ.
        return ctx.config.suite.curvature_face_trim_nm == ctx.config.analysis.protrusion_sigma_nm

    def suite_list(name: str) -> Markup:
        # A list parameter of [suite] ("20, 40 and 80"), each value quoted from the configuration.
        spans = [quoted(f"suite.{name}.{i}", t, "parameter")
                 for i, t in enumerate(getattr(ctx.config.suite, name))]
        return Markup(and_list(spans)) if spans else Markup("")

    def suite_derived() -> dict[str, str]:
        # Figures the suite's text derives from its parameters, computed rather than typed: the
        # edge of a cube of the minimum cell volume, the shrinkage s^2/R of a smooth cell of
        # radius 1 um at the protrusion smoothing s, and what of a 1 um crop lies farther than
        # TRIM_SCALES s from its faces.
        import sitegen.analysis.roughness as roughness_module

        suite = ctx.config.suite
        s = suite.protrusion_smoothing_nm
        return {"cube_edge": fmt(suite.min_cell_volume_nm3 ** (1 / 3), "sigma"),
                "shrink_1um": fmt(s**2 / 1000.0, "sigma"), "smoothing": fmt(s, "parameter"),
                "central_1um": fmt(max(0.0, 1000.0 - 2 * roughness_module.TRIM_SCALES * s),
                                   "sigma")}

    def ecs_classes() -> Markup:
        # Which label classes make the ECS mask ([data] ecs_classes), and at which level.
        names = ctx.config.data.ecs_classes
        listed = and_list([Markup("<code>{}</code>").format(n) for n in names])
        return stash.put(Markup('<span data-ecs-classes="{}">{}</span>').format(
            ",".join(names), listed))

    def suite_thresholds() -> Markup:
        # The Voronoi gap's contact thresholds.
        return suite_list("contact_thresholds_nm")

    def suite_gap_floor() -> dict[str, Any] | None:
        # The Voronoi gap cannot read below three voxels (w >= one voxel on either side, plus
        # the face's own): a contact share under a threshold at or below that floor counts no
        # face, by construction, at the matched voxel (and at any native voxel as coarse).
        # None when every threshold lies above the matched voxel's floor.
        suite = ctx.config.suite
        floor = 3 * suite.matched_voxel_nm
        under = [t for t in suite.contact_thresholds_nm if t <= floor]
        if not under:
            return None
        words = [fmt(t, "parameter") for t in under]
        return {"voxel": fmt(suite.matched_voxel_nm, "parameter"), "floor": fmt(floor, "parameter"),
                "under": and_list(words)}

    def roughness_param(name: str, kind: str) -> Markup:
        import sitegen.analysis.roughness as roughness_module

        return quoted(f"roughness.{name}", getattr(roughness_module, name), kind)

    def roughness_differs(name: str, analysis_name: str) -> bool:
        # The suite's own fixed choice against the [analysis] key Metric 8's section quotes:
        # where they differ, the suite's text names both rather than "as in section 3".
        import sitegen.analysis.roughness as roughness_module

        return getattr(roughness_module, name) != named(ctx.config.analysis, analysis_name,
                                                        "[analysis] parameter")

    def suite_scales() -> Markup:
        # The roughness scales.
        return suite_list("roughness_scales_nm")

    def suite_stat_param(name: str, kind: str) -> Markup:
        import sitegen.suite_stats as suite_stats_module

        return quoted(f"suite_stats.{name}",
                      named(suite_stats_module, name, "suite statistics rule", "suite_stats."), kind)

    def suite_published_check(name: str) -> Markup:
        # The suite's statistics against the study's published table: the deterministic columns
        # must agree; the intervals and p-values were obtained differently, and the text says how.
        published = data.published.get(name)
        if published is None or name not in data.tables:
            return Markup("")
        from sitegen import stats as stats_module

        ours, keys = data.tables[name], TABLE_KEYS[name]
        n = len(ours)

        def agreeing(columns: tuple[str, ...]) -> int:
            diffs = stats_module.differences_from_published(
                ours[[*keys, *columns]], published[[*keys, *columns]], keys)
            return n - len({d["key"] for d in diffs if d["column"] is not None or d["ours"]})

        exact = agreeing(("n_chem", "n_hpf", "chem_median", "hpf_median", "diff_median", "mw_u",
                          "cliff_delta"))
        ends = agreeing(("chem_ci_lo", "chem_ci_hi", "hpf_ci_lo", "hpf_ci_hi"))
        diff_ends = agreeing(("diff_ci_lo", "diff_ci_hi"))
        p_rows = agreeing(("mw_p",))

        def excludes_zero(frame: pd.DataFrame, suffix: str = "") -> pd.Series:
            lo = pd.to_numeric(frame["diff_ci_lo" + suffix], errors="coerce")
            hi = pd.to_numeric(frame["diff_ci_hi" + suffix], errors="coerce")
            return (lo > 0) | (hi < 0)

        paired = ours.merge(published, on=list(keys), suffixes=("", "_pub"))
        same_direction = int((paired["direction"] == paired["direction_pub"]).sum())
        same_zero = int((excludes_zero(paired) == excludes_zero(paired, "_pub")).sum())
        text = Markup(
            "Compared with the study's published <code>{}</code> (kept in the store): the counts, "
            "medians, U and Cliff's delta agree to float rounding in {} of the {} rows here, and the "
            "direction in {}. The intervals of each preparation's median agree exactly in {} rows: "
            "the study drew Monte Carlo resamples, which land next to the exact quantile now and "
            "then. For the same reason the interval of the difference of medians agrees in {} "
            "rows, and whether it excludes zero in {}. The p-values agree in {} rows: the study's "
            "are scipy's default, a normal approximation when values tie or both preparations "
            "hold more than 8 crops; the ones here are "
            "exact.").format(PUBLISHED_FILES[name], fmt(exact, "count"), fmt(n, "count"),
                             fmt(same_direction, "count"), fmt(ends, "count"),
                             fmt(diff_ends, "count"), fmt(same_zero, "count"),
                             fmt(p_rows, "count"))
        # Where the two p-values fall on opposite sides of 0.05, a sentence of the paper of the
        # form "significant for X" would change: name those rows.
        both = paired
        ours_p = pd.to_numeric(both["mw_p"], errors="coerce")
        their_p = pd.to_numeric(both["mw_p_pub"], errors="coerce")
        crossing = both[(ours_p < 0.05) != (their_p < 0.05)]
        if len(crossing):
            # Each row by the name the table above prints for it, not the study's label.
            from sitegen.suite_stats import display_label, metrics_of_tables

            shown = {label: display_label(column, label)
                     for _, column, label in metrics_of_tables(data.suite, "native")}
            items = [Markup("{} in {} ({} here, {} in the study's)").format(
                # In the table's own p format, so that the sentence and the table above it
                # print one value alike (0.044, not 0.0442 beside it).
                shown.get(r["label"], r["label"]), r["group_value"],
                fmt(float(op), kind_of("mw_p")), fmt(float(tp), kind_of("mw_p")))
                for (_, r), op, tp in zip(crossing.iterrows(), ours_p[crossing.index],
                                          their_p[crossing.index])]
            text += Markup(" The two fall on opposite sides of 0.05 in {} {}: {}.").format(
                fmt(len(crossing), "count"), "row" if len(crossing) == 1 else "rows",
                Markup("; ").join(items))
        return stash.block(Markup('<p class="published-check" data-published-table="{}">{}</p>')
                           .format(name, text))

    return {
        "value": value, "rows": lambda t: table_rows(frame_of(t), t, stash.put),
        "results_table": results_table,
        "figure": figure, "gallery": gallery, "reading_guide": reading_guide,
        # The guide's caveat on "cell body", as the paper's \GuideWholeCell... macros print it.
        "whole_cell_radius_um": fmt(WHOLE_CELL_RADIUS_NM / 1000, "count"),
        # Each guide line's |H| and radii as its table prints them, for the text around it.
        "guide": {e.name: {"h": fmt(e.h_per_nm, "parameter"), "r": fmt(e.radius_nm, "sigma"),
                           "rc": fmt(e.cylinder_radius_nm, "sigma")} for e in READING_GUIDE},
        "whole_cell_abs_h": fmt(1 / WHOLE_CELL_RADIUS_NM, "parameter"),
        "references": references, "cite": cite, "count": count, "measured": measured,
        "has_measured": has_measured, "param": param, "stat_param": stat_param, "summary_param": summary_param,
        "provenance_note": provenance_note, "has_column": has_column, "suite_origin": suite_origin,
        "flat_cut": flat_cut,
        "has_table": has_table, "has_figure": has_figure, "has_suite": has_suite, "suite_param": suite_param,
        "cell_fraction_mirror": cell_fraction_mirror,
        "suite_default": suite_default, "suite_is_default": suite_is_default,
        "suite_trim_is_metric8": suite_trim_is_metric8,
        "suite_thresholds": suite_thresholds, "suite_gap_floor": suite_gap_floor,
        "suite_scales": suite_scales,
        "ecs_classes": ecs_classes, "ecs_class_names": tuple(ctx.config.data.ecs_classes),
        "suite_derived": suite_derived,
        "data_scale": ctx.config.data.scale,
        "roughness_param": roughness_param,
        "roughness_differs": roughness_differs, "bootstrap_coverage": bootstrap_coverage,
        "suite_measures": suite_measures,
        "suite_stat_param": suite_stat_param, "suite_published_check": suite_published_check,
        "published_check": published_check, "tables_from_store": data.tables_from_store,
        "native_voxel_mismatches": native_voxel_mismatches, "gapless_groups": gapless_groups,
        "one_prep_groups": one_prep_groups, "volumes": volumes,
        "region_mixing_note": region_mixing_note,
        "native_voxels": native_voxels,
        "multiple_testing": multiple_testing, "concordance": concordance, "gap_floor": gap_floor,
        "ungrouped": tuple(sorted(data.per_crop.loc[data.per_crop["region_group"] == "", "crop"])),
        # Where the per-crop rows come from (views.crop_provenance): a project whose crops
        # are all its own is not said to show CellMap's mouse volumes.
        "crop_origin": crop_provenance(data.per_crop, data.manifest),
        # Whether the region-matched table names the kidney's PCT or DCT (spelled out once).
        "tubule_groups": names_tubules(data.tables["region_matched"]["region_group"])
        if "region_matched" in data.tables else False,
        # Catalog crops the store has no row for (a build of some crops into a new store, a
        # crop whose results were lost): the pages say the site shows fewer than the catalog.
        "n_per_crop": len(data.per_crop),
        "catalog_missing": tuple(e.crop for e in (data.catalog or ())
                                 if e.crop not in set(data.per_crop["crop"])),
        "n_catalog": len(data.catalog) if data.catalog is not None else len(data.per_crop),
        "outlier_crops": tuple(ctx.outlier_crops),
        "glb_budget": fmt(glb.FACE_BUDGET, "count"),
        "suite_files": tuple(ctx.suite_files),
    }


def _views_of(table: str) -> str:
    """The views of ``table`` its error names (" (it has 'shares')"), for a results_table call
    that asks for another."""
    views = [k.split(":", 1)[1] for k in SHOWN_COLUMNS if k.startswith(f"{table}:")]
    return f" (it has {', '.join(map(repr, views))})" if views else " (it has none)"


def _region_names(entries) -> dict[tuple[str, str], str]:
    """The gallery filter's name of each (region group, tissue): the statistics' own
    (:func:`sitegen.suite_stats.region_group_names`), "lateral (Kidney)" where two tissues
    share a name, so that choosing it does not show both tissues' crops as one group."""
    from sitegen.suite_stats import region_group_names

    return region_group_names({(e.region_group, e.tissue) for e in entries if e.region_group})


def _filters(entries) -> dict[str, Any]:
    return {
        "tissue": sorted({e.tissue for e in entries}),
        "prep": sorted({e.prep for e in entries}),
        "region_group": sorted(set(_region_names(entries).values())),
        # Crops without a region group can be picked out too (the gallery's "(none)").
        "ungrouped": any(not e.region_group for e in entries),
    }


def _base_vars(ctx: _Context, page: str) -> dict[str, Any]:
    def url(target: str) -> str:
        return relative_url(page, target)

    return {
        "url": url, "page": page, "title": ctx.config.site.title,
        "description": ctx.config.site.description, "built": ctx.built,
        "crops_note": ctx.config.site.crops_note.strip(),
        "nav": [{"label": label, "href": url(path), "current": path == page}
                for _, path, label in ctx.pages],
        "root": url("./"), "ng_base": ctx.base_url,
        # Whether any crop of this store has a mesh: a render-only build of a published table
        # has none, and the pages must neither promise the 3D view nor load its viewer.
        "any_mesh": any(a.has_mesh for a in ctx.assets.values()),
        # Bucket crops whose link names the 8-bit EM without a record of it (imported rows).
        "em_assumed": sum(a.em_assumed for a in ctx.assets.values()),
    }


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


def _render_markdown_page(ctx: _Context, stem: str, page: str) -> str:
    source = _find_page(ctx.config, stem)
    text = _read_page(source)
    meta, body = _split_front_matter(text, source)
    # The body's first line is this many lines into the file (after the front matter).
    line_offset = text[:len(text) - len(body)].count("\n")
    body, maths, line_map = stash_math_lines(body)
    stash = _Stash()
    try:
        template = ctx.env.from_string(body)
        expanded = template.render(**_base_vars(ctx, page), **_page_globals(ctx, page, stash))
    except _AUTHOR_ERRORS as exc:
        if not _is_author_error(exc):
            raise
        raise _author_problem(exc, source, line_offset, line_map) from exc
    # A page may place "[TOC]": a list of its sections (h2) and, under each, its subsections
    # (h3), as a navigation landmark.
    converted = markdown.markdown(expanded, extensions=["tables", "attr_list", "toc"],
                                  extension_configs={"toc": {"slugify": _heading_id,
                                                             "toc_depth": "2-3",
                                                             "title": TOC_TITLE}},
                                  output_format="html")
    converted = _TOC_RE.sub(lambda m: f'<nav class="toc" aria-label="{TOC_TITLE}">'
                            f'<p class="toctitle">{TOC_TITLE}</p>{m.group(1)}</ul>\n</nav>',
                            converted)
    # The page's own Markdown tables (the store's are still stashed): each in a box that scrolls
    # on a narrow screen, reachable by keyboard and named, as the results tables are.
    converted = _box_page_tables(converted)
    converted = restore_math(stash.restore(converted), maths)
    # A page that opens with its own heading (# Title) has it as its one h1, as in MkDocs; the
    # template adds the front matter's title only to a page without one.
    has_h1 = converted.lstrip().startswith("<h1")
    return _render_template(ctx, "page.html", **_base_vars(ctx, page),
                            page_title=page_title(stem, meta),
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
            section = _html.unescape(re.sub(r"<[^>]+>", "", m.group(2))).strip()
            continue
        out.append(html[last:m.start()])
        name = _escape_html(f"Table: {section}" if section else "Table")
        out.append(f'<div class="table-scroll page-table" role="region" tabindex="0" '
                   f'aria-label="{name}"><table>')
        last = m.end()
    out.append(html[last:])
    return "".join(out).replace("</table>", "</table></div>")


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


def _render_template(ctx: _Context, name: str, **variables: Any) -> str:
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
    alike as the suite prints its value, else the label marked as the per-crop table's. They
    are compared as suite values, not each by its own kind: those round alike only above 0.1
    (0.0479 is 0.048 as a fraction, 0.0479 as a suite value)."""
    if number_text(per_crop_value, "ecs_fraction") == number_text(suite_value, "ecs_fraction"):
        return None
    return f"{label} (per-crop table; the wider suite's native count is below)"


def _voxel_edges(voxel: Any) -> tuple[float, float, float] | None:
    """The three edges of a 'z,y,x' voxel text (the per-crop tables' voxel columns), or None
    when it is not three finite positive numbers."""
    try:
        edges = tuple(float(p) for p in str(voxel).split(",") if p.strip())
    except ValueError:
        return None
    if len(edges) != 3 or not all(math.isfinite(e) and e > 0 for e in edges):
        return None
    return edges  # type: ignore[return-value]


def _anisotropic(voxel: Any) -> bool:
    """Whether a 'z,y,x' voxel text has edges that differ."""
    edges = _voxel_edges(voxel)
    return edges is not None and len(set(edges)) > 1


def _no_kept_gap(row: Mapping[str, Any]) -> bool:
    """Whether a per-crop row kept no vertex for the gap channel (a lone cell; every vertex
    dropped by the boundary rule)."""
    return bool(pd.to_numeric(row.get("n_gap_kept"), errors="coerce") == 0)


def _render_crop_page(ctx: _Context, entry, hist) -> str:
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
    return _render_template(
        ctx, "crop.html", **_base_vars(ctx, page),
        page_title=f"{entry.crop}: {entry.tissue}, {entry.prep}",
        card=_card(ctx, entry, page), stats=stats, hist=hist, entry=entry,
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


#: The footer's time of the build (base.html), the one part of a page that a build of the same
#: store and inputs changes.
_BUILT_TIME = re.compile(rb"Built \d{4}-\d{2}-\d{2} \d{2}:\d{2} UTC\.")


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
    problem = config.with_paths(site=site_dir).output_problem()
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
    the site (:func:`site_pages`), a front-matter key it does not know (a typo would be
    dropped)."""
    stems = [stem for stem, _, _ in site_pages(config)]
    lines = []
    own = REPO_ROOT / "content" / "pages"
    for folder in _search_dirs(config, "content", "pages"):
        if not folder.is_dir():
            continue
        for path in sorted(folder.glob("*.md")):
            if path.stem not in stems:
                if folder.resolve() != own.resolve():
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
    ctx = _Context(config=config, data=data, figures=figure_list, assets=assets,
                   outlier_crops=outliers, env=env,
                   built=_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
                   base_url=base_url,
                   suite_files=tuple(store.list_suite()), pages=site_pages(config))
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
    if cache.hits or cache.misses:
        say(f"site: {cache.hits} drawing(s) from the render cache, {cache.misses} drawn "
            f"({cache.folder})")
    cache.prune()
    nojekyll = out / ".nojekyll"
    nojekyll.write_text("", encoding="utf-8")  # GitHub Pages: serve files as they are
    written.append(nojekyll)
    return written

