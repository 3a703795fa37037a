"""What a page's Markdown can call, and what every page render is given.

A page of ``content/pages/`` (and each of the site's own pages) is a Jinja template rendered to
Markdown, then to HTML. :class:`PageGlobals` is the set of names it sees: numbers from the
store's tables and the manifest's measurement figures, parameters quoted from the configuration
and the code, tables, figures, the gallery, references, and the notes that follow the store
(where its rows come from, how a recomputed table compares with the study's published one).
:func:`base_vars` are the names every template has (its URL helper, the navigation), and
:func:`card` is one crop's gallery card, which the gallery and the crop's own page share.
"""

from __future__ import annotations

import dataclasses
import html as _html
import math
import re
import secrets
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Mapping

import jinja2
import numpy as np
import pandas as pd
from markupsafe import Markup

from sitegen import __version__
from sitegen.errors import PageError
from sitegen.render import glb
from sitegen.render.format import KINDS, fmt, fmt_beside, fmt_bracket, kind_of
from sitegen.render.gallery import CropAssets
from sitegen.render.pages import PAGES, navigation
from sitegen.render.quantities import and_list, has_all_figures
from sitegen.render.references import READING_GUIDE, REFERENCES, WHOLE_CELL_RADIUS_NM
from sitegen.render.search import INDEX_FILE as SEARCH_INDEX
from sitegen.render.urls import relative_url
from sitegen.render.views import cell_fraction_mirror as mirrored_cell_fraction
from sitegen.render.views import (GAP_FLOOR_MARK, GAP_FLOOR_WORDS, OUTLIER_CHANNEL_LABELS,
                                  SHOWN_COLUMNS, TABLE_KEYS,
                                  RowView, code_versions, crop_provenance, empty_table_text,
                                  flat_cut_bracket, gap_floor_note, gap_floor_voxels,
                                  measured_span, measured_value,
                                  names_tubules, no_kind_choice, number_attrs, number_text,
                                  row_key, table_rows, table_view)
from sitegen.render.views import named_cells as views_named_cells
from sitegen.render.views import suite_origin as views_suite_origin
from sitegen.stats import PREP_CHEMICAL, PREP_HPF, gap_counts
from sitegen.store import PUBLISHED_FILES

if TYPE_CHECKING:
    from sitegen.render.site import SiteData


__all__ = ["PageGlobals", "Context", "Stash", "base_vars", "card", "filters", "gradient",
           "flagged_on", "voxel_edges"]


def plain_text(html_text: str) -> str:
    """The words of an HTML fragment: its tags dropped, its entities read."""
    return _html.unescape(re.sub(r"<[^>]+>", "", html_text))


#: How a sentence names a preparation ("after chemical fixation").
_PREP_PHRASES = {PREP_CHEMICAL: "chemical fixation", PREP_HPF: "HPF"}


class Stash:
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

    def plain(self, text: str) -> str:
        """``text`` with every placeholder replaced by the words of its HTML (tags dropped): what
        a heading's id is made from, so that the id does not carry this build's random tag."""
        for key, value in self.items.items():
            if key in text:
                text = text.replace(key, plain_text(value))
        return text

    def restore(self, text: str) -> str:
        """``text`` with every placeholder replaced by its HTML (a block's without the
        paragraph Markdown wrapped it in)."""
        for key, value in self.items.items():
            if key in self.blocks:
                text = text.replace(f"<p>{key}</p>", value)
            text = text.replace(key, value)
        return text


@dataclass
class Context:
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
    #: The crops whose median gap is their grid's floor, each with that floor in nm
    #: (sitegen.stats.gap_floor_crops), marked in the every-crop table and on their cards.
    gap_floor_crops: Mapping[str, float] = dataclasses.field(default_factory=dict)


def flagged_on(outlier: Mapping[str, Any]) -> str:
    """What an outlier candidate was flagged on, in the page's words: '|H|', '|d|' or '|H| and
    |d|' (the outliers table's ``channel``: H, d or both)."""
    channel = str(outlier["channel"])
    return OUTLIER_CHANNEL_LABELS.get(channel, channel)


def gradient(cmap: str) -> str:
    """A colour bar's CSS: the colour map ``cmap`` as a left-to-right gradient of 11 stops."""
    from matplotlib import colormaps

    stops = colormaps[cmap](np.linspace(0, 1, 11))[:, :3]
    parts = [f"#{int(round(r * 255)):02x}{int(round(g * 255)):02x}{int(round(b * 255)):02x}"
             for r, g, b in stops]
    return f"linear-gradient(to right, {', '.join(parts)})"


def card(ctx: Context, entry, page: str) -> dict[str, Any]:
    """One crop's gallery card, as ``_card.html`` renders it on the gallery and on the crop's
    page: its labels, bd-clip and medians (tied to their store cells), an outlier badge where
    flagged, each channel's colour bar with its range, mesh and poster, and its links."""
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
            "gradient": gradient(ch.cmap), "empty": no_range,
            "glb": relative_url(page, ch.glb) if ch.glb else None,
            "poster": relative_url(page, ch.poster) if ch.poster else None,
        })
    outlier = ctx.outlier_crops.get(entry.crop)
    coarse = row is not None and str(row.get("coarse_flag", "")).lower() == "true"
    return {
        "coarse": str(row.get("native_voxel_nm", "")) if coarse else None,
        "crop": entry.crop, "dataset": entry.dataset, "tissue": entry.tissue, "prep": entry.prep,
        "region_group": entry.region_group, "anatomy": entry.anatomy, "note": entry.note,
        "region_filter": region_names(ctx.data.entries).get((entry.region_group, entry.tissue), ""),
        "bdclip": RowView("per_crop", row).num("gap_bounded_frac"),
        "view": RowView("per_crop", row),
        "outlier": outlier,
        "flagged_on": flagged_on(outlier) if outlier is not None else None,
        "outlier_view": RowView("outliers", outlier) if outlier is not None else None,
        "gap_floor": (gap_floor_note(gap_floor_voxels(
                          {entry.crop: ctx.gap_floor_crops[entry.crop]},
                          ctx.config.analysis.working_voxel_nm))
                      if entry.crop in ctx.gap_floor_crops else None),
        "channels": channels, "has_mesh": assets.has_mesh,
        "neuroglancer": assets.neuroglancer_url,
        "page": relative_url(page, f"crops/{entry.crop}.html"),
    }


def some_of(part: int, whole: int) -> str:
    """'3 of the 20 crops', or where they are all: 'all 20 crops', 'both crops', 'the crop'
    (for the provenance note)."""
    if part != whole:
        return f"{fmt(part, 'count')} of the {fmt(whole, 'count')} crop{'' if whole == 1 else 's'}"
    return {1: "the crop", 2: "both crops"}.get(whole, f"all {fmt(whole, 'count')} crops")


class PageGlobals:
    """The names a page's Markdown (a Jinja template) can call, bound to one page's render.

    Each helper puts what it returns through the page's :class:`Stash`, so Markdown never sees
    (and never mangles) the HTML; every number it prints is ``fmt`` of a store value, tagged with
    the attributes of the sync contract (:mod:`sitegen.render.site`). A name a page misspells,
    or a table, column or figure the store lacks, raises :class:`~sitegen.errors.PageError` with
    the names it could have meant. :meth:`as_globals` is what the template sees.
    """

    def __init__(self, ctx: Context, page: str, stash: Stash) -> None:
        self.ctx, self.page, self.stash = ctx, page, stash
        self.data = ctx.data
        self.anchors: set[str] = set()   # the ids this page's tables have taken so far

    def _frame_of(self, table: str) -> pd.DataFrame:
        """A page names a table: say which exist when it is not one of them."""
        if table == "per_crop":
            return self.data.per_crop
        if table not in self.data.tables:
            raise PageError(f"no table {table!r} (tables: per_crop, "
                            f"{', '.join(sorted(self.data.tables))})")
        return self.data.tables[table]

    def value(self, table: str, key: str, column: str, kind: str | None = None) -> Markup:
        """One number of a store table: the row whose key columns, joined by '|', read ``key``
        (``per_crop``: the crop's name), in its column's own kind (``kind`` may not be chosen)."""
        if kind is not None:
            raise PageError(no_kind_choice(column))
        frame = self._frame_of(table)
        hits = [r for r in frame.to_dict("records") if row_key(table, r) == key]
        if len(hits) != 1:
            keys = sorted({row_key(table, r) for r in frame.to_dict("records")})
            shown = ", ".join(repr(k) for k in keys[:8]) + (", ..." if len(keys) > 8 else "")
            raise PageError(f"table {table!r} has {len(hits)} rows with key {key!r} (a key is "
                            f"{'|'.join(TABLE_KEYS.get(table, ('crop',)))}; keys: {shown})")
        return RowView(table, hits[0], self.stash.put).num(column)

    def _render_block(self, template: str, **kw: Any) -> Markup:
        compiled = self.ctx.env.get_template(template)
        return self.stash.block(compiled.render(**base_vars(self.ctx, self.page), **kw))

    def results_table(self, name: str, caption: str = "", view: str | None = None,
                      **where: str) -> Markup:
        """``where`` keeps the rows whose columns equal the values given (e.g. one group type of the
        suite's statistics); the CSV download is always the whole table. ``view`` shows another set
        of its columns (views.SHOWN_COLUMNS["<name>:<view>"])."""
        if view is not None and f"{name}:{view}" not in SHOWN_COLUMNS:
            raise PageError(f"results_table({name!r}, view={view!r}): table {name!r} has no view "
                            f"{view!r}" + views_of(name))
        frame = self._frame_of(name)
        for column, value in where.items():
            frame = frame[frame[column].astype(str) == str(value)]
        # The anchor names the selection too: one table shown twice (per tissue, per region
        # group) gets two ids, as HTML requires.
        chosen = ((view,) if view else ()) + tuple(where.values())
        anchor = "-".join(["table", name, *(re.sub(r"[^A-Za-z0-9_-]+", "-", str(v))
                                            for v in chosen)])
        # The same selection twice on a page, or two values that read alike once slugged ("a b"
        # and "a-b"), get -2, -3, ...: ids stay unique, and the first keeps the plain one.
        base, k = anchor, 1
        while anchor in self.anchors:
            k += 1
            anchor = f"{base}-{k}"
        self.anchors.add(anchor)
        # The per-crop table's names link to the crops' own pages (every crop of the store has
        # one).
        links = ({e.crop: relative_url(self.page, f"crops/{e.crop}.html")
                  for e in self.data.entries} if name == "per_crop" else None)
        # Its outlier candidates carry the cards' badge, linking to the candidates' table: the
        # rows the tables "without the candidates" leave out are seen where every crop is.
        badges = ({crop: {"text": "outlier candidate", "href": relative_url(
                       self.page, "results.html#outlier-candidates"),
                   "title": f"Outlier candidate (flagged on {flagged_on(o)}): "
                            "never rejected automatically; left out of the tables without the "
                            "candidates"}
                   for crop, o in self.ctx.outlier_crops.items()}
                  if name == "per_crop" else None)
        # Its median gaps at the grid's floor carry a mark, explained under the table, as the
        # paper's per-crop table marks them.
        marks = (self._gap_floor_marks(set(frame["crop"].astype(str)))
                 if name == "per_crop" else None)
        table = table_view(frame, name, view, links, badges, marks)
        if name == "per_crop":
            # "Also in per_crop.csv" names only what the download holds: an imported table's
            # dataset comes from the catalog (each crop's page names it), not from the file.
            table["more"] = [m for m in table["more"] if m["column"] not in self.data.from_catalog]
        return self._render_block("_table.html", table=table,
                                  caption=caption, part=bool(where),
                                  empty=empty_table_text(name, self.data.per_crop), anchor=anchor)

    def _gap_floor_marks(self, shown: set[str]) -> dict[str, dict[str, dict[str, str]]]:
        """The marks of the shown crops whose median gap is at their grid's floor: one note for
        the table, quoting the floors of those crops only, and each cell's title its own."""
        working = self.ctx.config.analysis.working_voxel_nm
        floors = {c: nm for c, nm in self.ctx.gap_floor_crops.items() if c in shown}
        note = gap_floor_note(gap_floor_voxels(floors, working))
        return {crop: {"gap_p50_nm": {
                    "symbol": GAP_FLOOR_MARK, "words": GAP_FLOOR_WORDS, "note": note,
                    "title": gap_floor_note(gap_floor_voxels({crop: nm}, working))}}
                for crop, nm in floors.items()}

    def has_table(self, name: str) -> bool:
        """Whether the store holds the aggregate table ``name``."""
        return name in self.data.tables

    def has_suite(self, name: str) -> bool:
        """Whether the store holds the wider suite's per-crop table ``name`` with rows (the study's
        imported suite has no matched volume fractions, for one)."""
        frame = self.data.suite.get(name)
        return frame is not None and not frame.empty

    def has_figure(self, key: str) -> bool:
        """Whether this build drew the figure ``key``."""
        return any(f.key == key for f in self.ctx.figures)

    def cell_fraction_mirror(self) -> dict[str, str] | None:
        """Whether the suite's cell-fraction rows mirror its ECS-fraction rows (views)."""
        crops = mirrored_cell_fraction(self.data.suite.get("native_volume_fraction"))
        return None if crops is None else {"crops": fmt(crops, "count")}

    def figure(self, key: str) -> Markup:
        """A figure of this build, with its caption and downloads."""
        fig = next((f for f in self.ctx.figures if f.key == key), None)
        if fig is None:
            raise PageError(f"no figure {key!r} (figures: "
                            f"{', '.join(f.key for f in self.ctx.figures)})")
        return self._render_block("_figure.html", fig=fig)

    def gallery(self) -> Markup:
        """The gallery: one card per crop, with its filters."""
        cards = [card(self.ctx, e, self.page) for e in self.data.entries]
        return self._render_block("_gallery.html", cards=cards, filters=filters(self.data.entries))

    def reading_guide(self) -> Markup:
        """The reading guide of |H| values, as a table (sitegen.render.references)."""
        rows = [{"h": fmt(e.h_per_nm, "parameter"), "r": fmt(e.radius_nm, "sigma"),
                 "rc": fmt(e.cylinder_radius_nm, "sigma"), "what": e.meaning}
                for e in READING_GUIDE]
        return self._render_block("_reading_guide.html", rows=rows)

    def references(self) -> Markup:
        """The numbered reference list, with DOI links."""
        return self._render_block("_references.html", refs=REFERENCES)

    def named_cells(self) -> list[dict[str, Any]]:
        """The crops whose cell the catalog named instead of the usual choice (its ``cell_id``
        column), each as ``crop`` and ``cell``, in the store's order; empty for none."""
        crops = [str(c) for c in self.data.per_crop["crop"]]
        return [{"crop": crop, "cell": cell}
                for crop, cell in views_named_cells(self.data.manifest, crops)]

    def cite(self, *numbers: int) -> Markup:
        """A citation of the numbered references, linked to the list: [1, 3]."""
        links = [Markup('<a href="#ref-{0}">{0}</a>').format(int(n)) for n in numbers]
        return self.stash.put(Markup("[") + Markup(", ").join(links) + Markup("]"))

    def count(self, table: str) -> Markup:
        """The number of rows of a store table (``ungrouped``: the crops without a region group)."""
        if table == "ungrouped":
            frame = self.data.per_crop[self.data.per_crop["region_group"] == ""]
        else:
            frame = self._frame_of(table)
        return self.stash.put(Markup('<span data-count-of="{}">{}</span>').format(
            table, fmt(len(frame), "count")))

    def measured(self, key: str, kind: str) -> Markup:
        """A key no measurement gives is a misspelling (one the store lacks reads "n/a": a store
        measured by older code, or one never measured)."""
        from sitegen.analysis.calibration import FIGURE_KEYS
        from sitegen.analysis.suite_calibration import SUITE_FIGURE_KEYS

        keys = (FIGURE_KEYS - {"params"}) | SUITE_FIGURE_KEYS
        if key not in keys:
            raise PageError(f"no measured figure {key!r} (figures: {', '.join(sorted(keys))})")
        self._known_kind(kind)
        return self.stash.put(measured_span(self.data.manifest, key, kind))

    def _known_kind(self, kind: str) -> None:
        if kind not in KINDS:
            raise PageError(f"unknown number kind {kind!r} (kinds: {', '.join(KINDS)}; "
                            "sitegen.render.format)")

    def _named(self, where: Any, name: str, what: str, prefix: str = "") -> Any:
        """A helper's name that the code does not define: the page's misspelling, named with the
        names it could have meant."""
        if not isinstance(name, str) or name.startswith("_") or not hasattr(where, name):
            known = (sorted(f.name for f in dataclasses.fields(where))
                     if dataclasses.is_dataclass(where) else
                     sorted(n for n in vars(where) if n.isupper() and not n.startswith("_")))
            raise PageError(f"no {what} {str(prefix) + str(name)!r} ({what}s: {', '.join(known)})")
        return getattr(where, name)

    def _quoted(self, label: str, value: Any, kind: str) -> Markup:
        """A parameter or rule quoted in the text, tagged so a test can trace it to the code."""
        self._known_kind(kind)
        return self.stash.put(Markup('<span data-param="{}" data-kind="{}">{}</span>').format(
            label, kind, fmt(value, kind)))

    def param(self, name: str, kind: str) -> Markup:
        """Analysis parameters come from the configuration, so the Methods text follows a change."""
        return self._quoted(name, self._named(self.ctx.config.analysis, name,
                                              "[analysis] parameter"), kind)

    def stat_param(self, name: str, kind: str) -> Markup:
        """The across-crop rules (outlier thresholds, interval level) as sitegen.stats applies them.
        """
        import sitegen.stats as stats_module

        return self._quoted(f"stats.{name}",
                            self._named(stats_module, name, "statistics rule", "stats."), kind)

    def bootstrap_coverage(self) -> dict[str, str]:
        """How often a median's percentile-bootstrap interval can cover the true median with n
        crops: the interval never leaves [min, max], which brackets the median with probability 1 -
        2^(1-n). "enough" is the fewest crops that reach the nominal level (six at 95 %), "short"
        the coverage of each smaller n from two, computed rather than typed."""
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

    def suite_measures(self) -> str:
        """How many per-crop measures the suite's statistics test (sitegen.suite_stats), at the
        scales and thresholds the store's tables were measured at (22 at the study's)."""
        from sitegen.suite_stats import metrics_of_tables

        return fmt(len(metrics_of_tables(self.data.suite, "native")), "count")

    def summary_param(self, name: str, kind: str) -> Markup:
        """The per-crop summary's fixed rules (the gap colour range) as sitegen.analysis.summary
        applies them."""
        import sitegen.analysis.summary as summary_module

        return self._quoted(f"summary.{name}",
                            self._named(summary_module, name, "summary rule", "summary."), kind)

    def provenance_note(self) -> Markup:
        """Where this build's per-crop numbers come from; the pages must never present phantoms as
        data, or the study's imported values as this pipeline's measurements."""
        origin = crop_provenance(self.data.per_crop, self.data.manifest)
        parts = []
        if origin["synthetic"]:
            one = origin["synthetic"] == 1
            parts.append(Markup(
                "<strong>{} of this build {}</strong>, written in "
                "the CellMap layout by the companion's generator to stand in for the bucket's crops; "
                "{} numbers demonstrate the pipeline and are not results of the study.").format(
                some_of(origin["synthetic"], origin["rows"]).capitalize(),
                "is a synthetic phantom" if one else "are synthetic phantoms",
                "its" if one else "their"))
        if origin["elsewhere"]:
            # A project's own crops: what the pages say of CellMap's data is not said of them.
            parts.append(Markup(
                "{} of this build {} read from outside the CellMap bucket, from the sources "
                "its catalog names (in CellMap's layout).").format(
                some_of(origin["elsewhere"], origin["rows"]).capitalize(),
                "was" if origin["elsewhere"] == 1 else "were"))
        if origin["imported"]:
            published = self.ctx.config.site.published_url.strip()
            table = (Markup('<a href="{}">the study\'s published per-crop table</a>').format(
                published) if published else Markup("the study's published per-crop table"))
            parts.append(Markup(
                "<strong>The per-crop values of {} are imported</strong> ({}{}): this build did not measure them; it computed the "
                "tables, figures and pages from them. The Methods describe how <code>sitegen</code> "
                "measures a crop when it analyses one; the imported values were measured by the "
                "study's own scripts, which follow the same specification but may differ where "
                "these pages name a choice of <code>sitegen</code>'s (such as where the contact "
                "gap is sampled, or in the wider suite what counts as a cell voxel and the area "
                "its protrusion densities are counted on).").format(
                some_of(origin["imported"], origin["rows"]), table,
                # The inspection record's statistics (sitegen.inspection), where rows hold them.
                (Markup(", with the statistics of the study's inspection record that the table "
                        "leaves out, such as the ECS-facing fraction")
                 if "ecs_facing_frac" in self.data.per_crop.columns else Markup(""))
                + (Markup(", and its wider metric suite") if self.data.suite else Markup(""))))
            if has_all_figures(self.data.manifest):
                suite_floors = all(measured_value(self.data.manifest, k) is not None for k in (
                    "suite_tilted_roughness_max_nm", "suite_tilted_fraction_flat",
                    "suite_sinusoid_error_max", "suite_sphere_area_factor"))
                parts.append(Markup(
                    "The values the Methods quote of the method itself (the noise floor of |H|, "
                    "the bias on a thin cylinder, the effective scale of the protrusion smoothing{}) "
                    "are <code>sitegen</code>'s own, measured on test surfaces at this build's "
                    "parameters (<code>sitegen measure</code>).").format(
                    Markup(", the floors of the wider suite's membrane measures")
                    if suite_floors else Markup("")))
        if not parts:
            return Markup("")
        return self.stash.block(Markup('<p class="provenance" data-provenance="{}">{}</p>').format(
            ",".join(f"{k}={v}" for k, v in sorted(origin.items())), Markup(" ").join(parts)))

    def has_column(self, *columns: str) -> bool:
        """What this store's per-crop table holds: a render-only build of the published table lacks
        the extras (robust channel, adaptive gap range), and the text must follow."""
        return all(c in self.data.per_crop.columns for c in columns)

    def suite_origin(self) -> str | None:
        """Whose wider-suite rows the store holds (views.suite_origin, as the paper reads it)."""
        return views_suite_origin(self.data.suite.get("native_topology"))

    def flat_cut(self) -> dict[str, str] | None:
        """The flat cuts the store's suite rows allow (views.flat_cut_bracket), printed as a bracket
        that holds them: on the study's imported rows, where its unstated cut lies."""
        found = flat_cut_bracket([self.data.suite.get("native_topology"),
                                  self.data.suite.get("matched_topology")])
        if found is None or found["lo"] <= 0:
            return None
        lo, hi = fmt_bracket(found["lo"], found["hi"])
        return {"lo": lo, "hi": hi, "n": fmt(found["n"], "count")}

    def published_check(self, name: str) -> Markup:
        """Where the store keeps a study's published version of a table, say how the recomputed one
        compares, row by row: a reader holding the paper's table must not be left to find a
        difference alone."""
        published = self.data.published.get(name)
        if published is None:
            return Markup("")
        from sitegen import stats as stats_module

        keys = TABLE_KEYS[name]
        diffs = stats_module.differences_from_published(self.data.tables[name], published, keys)
        rows = {d["key"] for d in diffs}
        # Rows of this table that differ (in both with other values, or here only).
        ours_differ = {d["key"] for d in diffs if d["column"] is not None or d["ours"]}
        n = len(self.data.tables[name])
        parts = [Markup("Compared with the study's published <code>{}</code> (kept in the store): "
                        "{} of the {} rows here agree with it to float rounding.").format(
            PUBLISHED_FILES[name], fmt(n - len(ours_differ), "count"), fmt(n, "count"))]
        for key in sorted(rows):
            label = " / ".join(key)
            n_diff = next((d for d in diffs if d["key"] == key and d["column"] == "n_crops"), None)
            if n_diff is not None:
                per_crop = self.data.per_crop
                group = per_crop[per_crop[list(keys)].astype(str).apply(tuple, axis=1) == key]
                parts.append(Markup("{} differs: n = {} here, {} in the published table, while the "
                                    "per-crop table holds {} such crops; the row here is computed "
                                    "from them.").format(
                    label, fmt(n_diff["ours"], "count"), fmt(n_diff["published"], "count"),
                    fmt(len(group), "count")))
                # Which of them the published row holds, where one set of them reproduces it.
                row = next(r for r in published.to_dict("records")
                           if tuple(str(r[k]) for k in keys) == key)
                subsets = stats_module.published_subsets(self.data.per_crop, keys, key, row)
                if len(subsets) == 1:
                    others = sorted(set(group["crop"].astype(str)) - set(subsets[0]))
                    parts.append(Markup("Its published values are those of {} alone, summarised "
                                        "as here: the published table leaves out {}.").format(
                        and_list(subsets[0]), and_list(others)))
            else:
                columns = sorted({d["column"] for d in diffs if d["key"] == key and d["column"]})
                parts.append(Markup("{} differs in {}.").format(
                    label, ", ".join(columns) if columns else "its presence"))
        return self.stash.block(Markup('<p class="published-check" data-published-table="{}">{}</p>')
                                .format(name, Markup(" ").join(parts)))

    def gap_floor(self) -> dict[str, Any] | None:
        r"""Crops whose median gap is their grid's floor, the least it can read: one working
        voxel, or for a crop analysed at its own coarser voxel its smallest edge, ``own`` (the
        paper quotes the total as \NCropsGapAtFloor)."""
        from sitegen.stats import gap_at_floor, gap_floor_crops, own_floors

        if "gap_p50_nm" not in self.data.per_crop.columns:
            return None
        voxel = self.ctx.config.analysis.working_voxel_nm
        table = gap_at_floor(self.data.per_crop, voxel)
        if not table["at_floor"].sum():
            return None
        groups = [{"tissue": r.tissue, "prep": r.prep, "at": fmt(int(r.at_floor), "count"),
                   "n": fmt(int(r.n_with_gap), "count")}
                  for r in table.itertuples() if r.at_floor]
        # A crop analysed at its own coarser voxel has its own floor: the text names those.
        own = [{"crop": crop, "voxel": fmt(nm, "parameter")} for crop, nm in
               sorted(own_floors(gap_floor_crops(self.data.per_crop, voxel), voxel).items())]
        return {"voxel": fmt(voxel, "parameter"), "next": fmt(voxel * math.sqrt(2), "gap"),
                "own": own, "at": fmt(int(table["at_floor"].sum()), "count"),
                "n": fmt(int(table["n_with_gap"].sum()), "count"), "groups": groups}

    def outlier_spread(self) -> list[dict[str, str]]:
        r"""The screened groups in which the screen flags more than a third of the crops
        (sitegen.stats.spread_groups; the paper counts them as \NOutlierSpreadGroups)."""
        from sitegen.stats import spread_groups

        return [{"flagged": fmt(int(r.flagged), "count"), "n": fmt(int(r.group_n), "count"),
                 "group": f"{r.tissue} {r.region_group} {r.prep}"}
                for r in spread_groups(self.data.tables["outliers"]).itertuples()]

    def concordance(self) -> dict[str, str] | None:
        r"""How closely the crops' median |d| follows their median |H| (sitegen.stats; the paper
        quotes the same figure as \AbsHAbsDSpearman)."""
        from sitegen.stats import CONCORDANCE_MIN_CROPS, channel_concordance, channels_concordant

        rho, n = channel_concordance(self.data.per_crop)
        if not math.isfinite(rho):
            return None
        # "Strong" needs the crops to say it: below CONCORDANCE_MIN_CROPS a rank correlation of
        # 1 is too likely by chance (1/6 with three crops) to conclude from. Only a positive one
        # is the concordance the text explains (|d| ranking the crops as |H| does). The paper's
        # \ifSitegenChannelsConcordant is the same test.
        return {"rho": fmt(rho, "delta"), "n": fmt(n, "count"),
                "few": n < CONCORDANCE_MIN_CROPS,
                "strong": channels_concordant(self.data.per_crop)}

    def multiple_testing(self, name: str) -> dict[str, str] | None:
        """How many rows of a statistics table (the suite's, or Metric 8's effect sizes) pass p <
        0.05, how many survive a 5 % false-discovery rate (its q column), and how many could pass at
        all: an exact p of a few crops has a floor (two per preparation: 1/3), so chance alone makes
        at most one in twenty of those rows, not of every row, read p < 0.05."""
        from sitegen.stats import smallest_mann_whitney_p

        frame = self.data.tables.get(name)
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

    def volumes(self) -> dict[str, str]:
        """How many (tissue, preparation) groups draw all their crops from one dataset (one FIB-SEM
        volume): there the preparation cannot be told apart from the sample."""
        from sitegen.stats import volumes_per_group

        per_group = volumes_per_group(self.data.per_crop)
        several = [f"{tissue} {prep}, from {fmt(int(n), 'count')} volumes"
                   for (tissue, prep), n in per_group.items() if n > 1]
        return {"groups": fmt(len(per_group), "count"),
                "one": fmt(int((per_group == 1).sum()), "count"),
                "several": and_list(several) if 0 < len(several) < len(per_group) else ""}

    def gapless_groups(self) -> list[dict[str, str]]:
        """(tissue, prep) groups where some crops have no median gap (a lone cell, or every vertex
        boundary-uncertain): their g is over fewer crops than the table's n says."""
        if "gap_p50_nm" not in self.data.per_crop.columns:
            return []
        counts = gap_counts(self.data.per_crop, ["tissue", "prep"])
        return [{"tissue": r.tissue, "prep": r.prep, "with_gap": fmt(r.n_with_gap, "count"),
                 "n": fmt(r.n_crops, "count")}
                for r in counts.itertuples(index=False) if r.n_with_gap < r.n_crops]

    def one_prep_groups(self) -> list[dict[str, str]]:
        """Region groups whose crops are all of one preparation: the region-matched table leaves
        them out, so the page names them rather than let them vanish. Their crops are
        :func:`sitegen.stats.one_prep_group_crops`, which the tables and figures use too (the
        paper's region-matched caption names the same groups)."""
        from sitegen.stats import one_prep_groups

        return one_prep_groups(self.data.per_crop)

    def _without_one_prep_groups(self) -> list[Markup]:
        r"""Per tissue with a region group imaged with one preparation only, its per-tissue
        medians of |H| and |d| without that group's crops, beside the row's own ("Liver's median
        |H| and |d| are 0.00248 and 1.46 nm after chemical fixation (9 crops; 0.00479 and 3.18 nm
        with them), against ..."): how far the group moves the row (sitegen.stats; the paper quotes
        the same figures as \<Tissue><Prep>AbsHMedianBothPreps and ...AbsDMedianBothPreps)."""
        from sitegen.stats import overall_without_one_prep_groups

        h, d = (f"{c}_median" for c in ("abs_curvature_p50_nm-1", "abs_deviation_p50_nm"))
        without = overall_without_one_prep_groups(self.data.per_crop)
        every = {(r["tissue"], r["prep"]): r
                 for r in self.data.tables["overall"].to_dict("records")}
        out = []
        for tissue, rows in without.groupby("tissue", sort=True):
            sides = []
            for r in rows.to_dict("records"):
                if not r["n_crops"]:
                    continue
                n = int(r["n_crops"])
                side = Markup("{}\u00a01/nm and {}\u00a0nm after {} ({} crop{}").format(
                    fmt(r[h], kind_of(h)), fmt(r[d], kind_of(d)),
                    _PREP_PHRASES.get(r["prep"], r["prep"]),
                    fmt(n, "count"), "" if n == 1 else "s")
                full = every.get((r["tissue"], r["prep"]))
                if full is not None and int(full["n_crops"]) != n:
                    side += Markup("; {} and {}\u00a0nm with them").format(
                        fmt(full[h], kind_of(h)), fmt(full[d], kind_of(d)))
                sides.append(side + Markup(")"))
            if len(sides) == 2:
                out.append(Markup("{}'s median |H| and |d| are {}").format(
                    tissue, Markup(", against ").join(sides)))
        return out

    def region_mixing_note(self, url_of_results: str) -> Markup:
        """A per-tissue row pools its tissue's region groups, whatever preparations imaged them: a
        group imaged with one preparation only weighs on one side of the row's comparison. The paper
        says so under its per-tissue table; the pages say it beside theirs."""
        lone = self.one_prep_groups()
        ungrouped = int((self.data.per_crop["region_group"].astype(str) == "").sum())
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
        matched = len(self.data.tables.get("region_matched", ())) > 0
        text = Markup("A per-tissue row pools the tissue's region groups, so a region imaged "
                      "with one preparation only can move it.")
        if why:
            text += Markup(" In this build, {}.").format(and_list(why))
        moved = self._without_one_prep_groups()
        if moved:
            text += Markup(" Without {}: {}.").format(
                "that group's crops" if len(lone) == 1 else "those groups' crops",
                Markup("; ").join(moved))
        if matched:
            text += Markup(' The <a href="{}">region-matched groups</a>, which hold the region '
                           "fixed, are the fairer comparison for an effect of the "
                           "preparation.").format(url_of_results + "#region-matched")
            # They do not hold the sample fixed: where a group's crops all come from one
            # volume, a difference of the preparations is also one of two samples.
            v = self.volumes()
            if v["one"] != "0":
                text += Markup(' They do not hold the sample fixed: {} of the {} tissue and '
                               "preparation groups draw all their crops from one FIB-SEM volume, "
                               "where a difference of the preparations is also one between two "
                               'samples (<a href="{}">Methods</a>).').format(
                    "all" if v["one"] == v["groups"] else v["one"], v["groups"],
                    relative_url(self.page, "methods.html"))
        else:
            text += Markup(" This build has no region group imaged with both preparations, "
                           "so no comparison holds the region fixed.")
        return text

    def native_voxel_mismatches(self, alike: bool = False) -> list[dict[str, str]]:
        """Tissues whose two preparations were imaged at different native voxels: there a native
        width or gap percentile can be the voxel floor itself, and the text must say so. With
        ``alike``, the tissues whose two preparations share their voxels instead, so that the text
        names every tissue."""
        frame = self.data.suite.get("native_ecs_width")
        if frame is None or "voxel_nm" not in frame.columns:
            return []
        # The suite's voxel_nm is the largest edge; where this store read the crop, its native
        # voxel z,y,x says whether the edges differ, and a voxel is then named whole.
        edges: dict[str, tuple[float, ...]] = {}
        per_crop = self.data.per_crop
        if "native_voxel_nm" in per_crop.columns:
            for crop, text in zip(per_crop["crop"].astype(str), per_crop["native_voxel_nm"]):
                axes = voxel_edges(text)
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

    def native_voxels(self) -> dict[str, Any] | None:
        """The crops' native voxel sizes, for the text: from the per-crop rows (what this store
        read), else from the suite's per-crop tables (an imported store: the study's record). Crops
        coarser than the working grid are named, with their voxel."""
        per_crop = self.data.per_crop
        sizes: set[float] = set()
        anisotropic = 0
        if "native_voxel_nm" in per_crop.columns:
            for text in per_crop["native_voxel_nm"]:
                axes = voxel_edges(text)
                if axes is not None:
                    sizes |= set(axes)
                    anisotropic += len(set(axes)) > 1   # as the crop pages decide it
        frame = self.data.suite.get("native_ecs_width")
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

    def has_measured(self, *keys: str) -> bool:
        """Whether the store holds every one of these measured figures of the method."""
        return all(measured_value(self.data.manifest, k) is not None for k in keys)

    def suite_param(self, name: str, kind: str) -> Markup:
        """The wider suite's parameters come from the configuration ([suite])."""
        return self._quoted(f"suite.{name}",
                            self._named(self.ctx.config.suite, name, "[suite] parameter"), kind)

    def suite_default(self, name: str, kind: str) -> Markup:
        """A [suite] parameter's default, quoted where the text says why the default is what it is.
        """
        from sitegen.analysis.suite import SuiteParams

        return self._quoted(f"suite_default.{name}",
                            self._named(SuiteParams(), name, "[suite] parameter"), kind)

    def suite_is_default(self, name: str) -> bool:
        """Whether the [suite] parameter ``name`` has its default value."""
        from sitegen.analysis.suite import SuiteParams

        return getattr(self.ctx.config.suite, name) == getattr(SuiteParams(), name)

    def suite_trim_is_metric8(self) -> bool:
        """The suite's curvature shares are trimmed as Metric 8's curvature channel (sigma_d) by
        default; the two are separate settings, and the text says so when they differ."""
        config = self.ctx.config
        return config.suite.curvature_face_trim_nm == config.analysis.protrusion_sigma_nm

    def _suite_list(self, name: str) -> Markup:
        """A list parameter of [suite] ("20, 40 and 80"), each value quoted from the configuration.
        """
        spans = [self._quoted(f"suite.{name}.{i}", t, "parameter")
                 for i, t in enumerate(getattr(self.ctx.config.suite, name))]
        return Markup(and_list(spans)) if spans else Markup("")

    def suite_derived(self) -> dict[str, str]:
        """Figures the suite's text derives from its parameters, computed rather than typed: the
        edge of a cube of the minimum cell volume, the shrinkage s^2/R of a smooth cell of radius 1
        um at the protrusion smoothing s, and what of a 1 um crop lies farther than TRIM_SCALES s
        from its faces."""
        import sitegen.analysis.roughness as roughness_module

        suite = self.ctx.config.suite
        s = suite.protrusion_smoothing_nm
        return {"cube_edge": fmt(suite.min_cell_volume_nm3 ** (1 / 3), "sigma"),
                "shrink_1um": fmt(s**2 / 1000.0, "sigma"), "smoothing": fmt(s, "parameter"),
                "central_1um": fmt(max(0.0, 1000.0 - 2 * roughness_module.TRIM_SCALES * s),
                                   "sigma")}

    def ecs_classes(self) -> Markup:
        """Which label classes make the ECS mask ([data] ecs_classes), and at which level."""
        names = self.ctx.config.data.ecs_classes
        listed = and_list([Markup("<code>{}</code>").format(n) for n in names])
        return self.stash.put(Markup('<span data-ecs-classes="{}">{}</span>').format(
            ",".join(names), listed))

    def suite_thresholds(self) -> Markup:
        """The Voronoi gap's contact thresholds."""
        return self._suite_list("contact_thresholds_nm")

    def suite_gap_floor(self) -> dict[str, Any] | None:
        """The Voronoi gap cannot read below three voxels (w >= one voxel on either side, plus the
        face's own): a contact share under a threshold at or below that floor counts no face, by
        construction, at the matched voxel (and at any native voxel as coarse). None when every
        threshold lies above the matched voxel's floor."""
        suite = self.ctx.config.suite
        floor = 3 * suite.matched_voxel_nm
        under = [t for t in suite.contact_thresholds_nm if t <= floor]
        if not under:
            return None
        words = [fmt(t, "parameter") for t in under]
        return {"voxel": fmt(suite.matched_voxel_nm, "parameter"), "floor": fmt(floor, "parameter"),
                "under": and_list(words)}

    def roughness_param(self, name: str, kind: str) -> Markup:
        """A fixed constant of the suite's roughness measure (sitegen.analysis.roughness), quoted."""
        import sitegen.analysis.roughness as roughness_module

        return self._quoted(f"roughness.{name}", getattr(roughness_module, name), kind)

    def roughness_differs(self, name: str, analysis_name: str) -> bool:
        """The suite's own fixed choice against the [analysis] key Metric 8's section quotes: where
        they differ, the suite's text names both rather than "as in section 3"."""
        import sitegen.analysis.roughness as roughness_module

        return getattr(roughness_module, name) != self._named(
            self.ctx.config.analysis, analysis_name, "[analysis] parameter")

    def suite_scales(self) -> Markup:
        """The roughness scales."""
        return self._suite_list("roughness_scales_nm")

    def suite_stat_param(self, name: str, kind: str) -> Markup:
        """A rule of the suite's statistics (sitegen.suite_stats), quoted as the code applies it."""
        import sitegen.suite_stats as suite_stats_module

        return self._quoted(f"suite_stats.{name}",
                            self._named(suite_stats_module, name, "suite statistics rule",
                                        "suite_stats."), kind)

    def suite_published_check(self, name: str) -> Markup:
        """The suite's statistics against the study's published table: the deterministic columns
        must agree; the intervals and p-values were obtained differently, and the text says how."""
        published = self.data.published.get(name)
        if published is None or name not in self.data.tables:
            return Markup("")
        from sitegen import stats as stats_module

        ours, keys = self.data.tables[name], TABLE_KEYS[name]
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
                     for _, column, label in metrics_of_tables(self.data.suite, "native")}
            items = [Markup("{} in {} ({} here, {} in the study's)").format(
                # In the table's own p format, so that the sentence and the table above it
                # print one value alike (0.044, not 0.0442 beside it), with a digit more where
                # that format would put a value on the other side of 0.05 (the study's 0.04975
                # is not "0.050").
                shown.get(r["label"], r["label"]), r["group_value"],
                fmt_beside(float(op), kind_of("mw_p"), 0.05),
                fmt_beside(float(tp), kind_of("mw_p"), 0.05))
                for (_, r), op, tp in zip(crossing.iterrows(), ours_p[crossing.index],
                                          their_p[crossing.index])]
            text += Markup(" The two fall on opposite sides of 0.05 in {} {}: {}.").format(
                fmt(len(crossing), "count"), "row" if len(crossing) == 1 else "rows",
                Markup("; ").join(items))
        return self.stash.block(Markup('<p class="published-check" data-published-table="{}">{}</p>')
                                .format(name, text))

    def as_globals(self) -> dict[str, Any]:
        """What the page's template sees: every public method of this class under its own name,
        and the few values pages read as they are."""
        data, config = self.data, self.ctx.config
        helpers = {name: getattr(self, name) for name, member in vars(PageGlobals).items()
                   if callable(member) and not name.startswith("_") and name != "as_globals"}
        per_crop = data.per_crop
        return {
            **helpers,
            "rows": lambda table: table_rows(self._frame_of(table), table, self.stash.put),
            # The guide's caveat on "cell body", as the paper's \GuideWholeCell... macros print it.
            "whole_cell_radius_um": fmt(WHOLE_CELL_RADIUS_NM / 1000, "count"),
            # Each guide line's |H| and radii as its table prints them, for the text around it.
            "guide": {e.name: {"h": fmt(e.h_per_nm, "parameter"), "r": fmt(e.radius_nm, "sigma"),
                               "rc": fmt(e.cylinder_radius_nm, "sigma")} for e in READING_GUIDE},
            "whole_cell_abs_h": fmt(1 / WHOLE_CELL_RADIUS_NM, "parameter"),
            "ecs_class_names": tuple(config.data.ecs_classes),
            "data_scale": config.data.scale,
            "tables_from_store": data.tables_from_store,
            "ungrouped": tuple(sorted(per_crop.loc[per_crop["region_group"] == "", "crop"])),
            # Where the per-crop rows come from (views.crop_provenance): a project whose crops
            # are all its own is not said to show CellMap's mouse volumes.
            "crop_origin": crop_provenance(per_crop, data.manifest),
            # Whether the region-matched table names the kidney's PCT or DCT (spelled out once).
            "tubule_groups": names_tubules(data.tables["region_matched"]["region_group"])
            if "region_matched" in data.tables else False,
            # Catalog crops the store has no row for (a build of some crops into a new store, a
            # crop whose results were lost): the pages say the site shows fewer than the catalog.
            "n_per_crop": len(per_crop),
            "catalog_missing": tuple(e.crop for e in (data.catalog or ())
                                     if e.crop not in set(per_crop["crop"])),
            "n_catalog": len(data.catalog) if data.catalog is not None else len(per_crop),
            "outlier_crops": tuple(self.ctx.outlier_crops),
            "glb_budget": fmt(glb.FACE_BUDGET, "count"),
            "suite_files": tuple(self.ctx.suite_files),
        }


def views_of(table: str) -> str:
    """The views of ``table`` its error names (" (it has 'shares')"), for a results_table call
    that asks for another."""
    views = [k.split(":", 1)[1] for k in SHOWN_COLUMNS if k.startswith(f"{table}:")]
    return f" (it has {', '.join(map(repr, views))})" if views else " (it has none)"


def region_names(entries) -> dict[tuple[str, str], str]:
    """The gallery filter's name of each (region group, tissue): the statistics' own
    (:func:`sitegen.suite_stats.region_group_names`), "lateral (Kidney)" where two tissues
    share a name, so that choosing it does not show both tissues' crops as one group."""
    from sitegen.suite_stats import region_group_names

    return region_group_names({(e.region_group, e.tissue) for e in entries if e.region_group})


def filters(entries) -> dict[str, Any]:
    """The gallery's filter choices: the tissues, preparations and region groups its crops have,
    and whether any crop has no region group."""
    return {
        "tissue": sorted({e.tissue for e in entries}),
        "prep": sorted({e.prep for e in entries}),
        "region_group": sorted(set(region_names(entries).values())),
        # Crops without a region group can be picked out too (the gallery's "(none)").
        "ungrouped": any(not e.region_group for e in entries),
    }


def software_note(per_crop: pd.DataFrame, manifest: Mapping[str, Any]) -> Markup:
    """The footer's sentence on what computed the per-crop values: the analysis code versions
    the manifest records (:func:`sitegen.render.views.code_versions`), for how many of the
    crops where some are imported, or that all are imported."""
    origin = crop_provenance(per_crop, manifest)
    versions = code_versions(per_crop, manifest)

    def named(values: list[str]) -> Markup:
        listed = and_list([Markup("<code>{}</code>").format(v) for v in values])
        return listed + (Markup(" (crops analysed at different times)") if len(values) > 1
                         else Markup(""))

    if not origin["computed"] or not versions["metric8"]:
        return Markup("The per-crop values are imported, not computed by sitegen.")
    whose = (Markup("The per-crop values were") if origin["computed"] == origin["rows"] else
             Markup("The per-crop values of {} of the {} crops were").format(
                 origin["computed"], origin["rows"]))
    suite = (Markup(" (the wider suite's: {})").format(named(versions["suite"]))
             if versions["suite"] else Markup(""))
    rest = Markup("; the others are imported") if origin["computed"] < origin["rows"] else ""
    return Markup("{} computed by the analysis code {}{}, a version and a hash of its source "
                  "files{}.").format(whose, named(versions["metric8"]), suite, rest)


def base_vars(ctx: Context, page: str) -> dict[str, Any]:
    """The names every template has: ``url()`` (a link made relative to this page), the page,
    the site's title and notes, the navigation with the current page marked, and whether the
    store has meshes (the 3D view is neither promised nor loaded without them)."""
    def url(target: str) -> str:
        return relative_url(page, target)

    # The section a page belongs to, marked in the navigation: a sub-page's parent (SUBPAGES,
    # unless [site] nav lists it), the gallery for a crop's page, else the page itself.
    listed, subpages = navigation(ctx.config, ctx.pages)
    here = next((stem for stem, path, _ in ctx.pages if path == page), None)
    section = subpages.get(here, "gallery" if page.startswith("crops/") else here)
    parent = next(({"label": label, "href": url(path)} for stem, path, label in ctx.pages
                   if stem == subpages.get(here)), None)

    return {
        "url": url, "page": page, "title": ctx.config.site.title,
        "description": ctx.config.site.description, "built": ctx.built,
        "crops_note": ctx.config.site.crops_note.strip(),
        "nav": [{"label": label, "href": url(path),
                 "current": "page" if path == page else ("true" if stem == section else None)}
                for stem, path, label in listed],
        "parent": parent,
        # Which sitegen and which analysis code computed the numbers (the footer), and where
        # its source is ([site] repo_url).
        "software": {"version": __version__,
                     "computed": software_note(ctx.data.per_crop, ctx.data.manifest)},
        "repo_url": ctx.config.site.repo_url.strip(),
        "root": url("./"), "ng_base": ctx.base_url, "search_index": url(SEARCH_INDEX),
        # Whether any crop of this store has a mesh: a render-only build of a published table
        # has none, and the pages must neither promise the 3D view nor load its viewer.
        "any_mesh": any(a.has_mesh for a in ctx.assets.values()),
        # Bucket crops whose link names the 8-bit EM without a record of it (imported rows).
        "em_assumed": sum(a.em_assumed for a in ctx.assets.values()),
    }


def voxel_edges(voxel: Any) -> tuple[float, float, float] | None:
    """The three edges of a 'z,y,x' voxel text (the per-crop tables' voxel columns), or None
    when it is not three finite positive numbers."""
    try:
        edges = tuple(float(p) for p in str(voxel).split(",") if p.strip())
    except ValueError:
        return None
    if len(edges) != 3 or not all(math.isfinite(e) and e > 0 for e in edges):
        return None
    return edges  # type: ignore[return-value]
