"""The site's search index: every page cut into its sections, for the search box of every page.

The companion is a static site read from a web server or from ``file://``, so the search runs in
the reader's browser (``templates/static/site.js``) over an index written here, after the
pages: one entry per section of each page (a heading with an ``id`` starts one; the text before
the first starts the page's own entry), each with the page's title, the section's heading, its
page-relative link and its running text.

What is read is the text a reader searches for: the prose, the headings, lists and captions.
Left out are the parts that would bury it: tables (their numbers and the column definitions
repeated on every crop page; the caption sitegen writes above a table stays, a ``<caption>``
inside one goes with it), the navigation, scripts, mathematics
(MathML reads as a run of symbols), the gallery's cards (each crop has its own page, where its
card's name, tissue, preparation and region are indexed; its statistics and links are not) and
the footer (it holds the build time, and the index must be the same bytes when
nothing a reader sees changed: :func:`sitegen.render.site.render_site` keeps a site whose files
are unchanged), and whatever a template marks with :data:`SKIP_CLASS` (the notes every crop
page repeats). A page without ``<main>`` has no entry.

The index is a classic script (``window.sitegenSearchIndex = [...]``), not JSON: a browser
fetches no JSON from ``file://``, and a script it loads from there. The pages load it on the
first use of the search box, not before.
"""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser
from pathlib import Path
from typing import Sequence

__all__ = ["INDEX_FILE", "SKIP_CLASS", "page_sections", "search_index", "write_search_index"]

#: The class that keeps an element out of the index: a template marks with it the text every
#: page of a kind repeats (a crop page's notes on its tables), which would only bury the rest.
SKIP_CLASS = "search-skip"

#: Where the index lies in the site (the pages name it in ``data-search-index``).
INDEX_FILE = "static/search-index.js"

# Elements whose whole content stays out of the index, and the classes that do the same.
_SKIPPED_TAGS = frozenset({"script", "style", "nav", "table", "math", "svg", "footer", "header",
                           "template", "noscript", "button", "select", "form"})
_SKIPPED_CLASSES = frozenset({"cards", "card-stats", "card-links", "viewer-box", "definitions",
                              "crumbs", "skip", "filters", "narrow-hint", SKIP_CLASS,
                              # a footnote's number in the text, and its way back ("↩")
                              "footnote-ref", "footnote-backref"})
# Elements that never close (their end tag never comes, so they open no skipped region).
_VOID = frozenset({"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta",
                   "source", "track", "wbr"})
_HEADINGS = frozenset({"h1", "h2", "h3"})
_BLOCKS = frozenset({"p", "li", "dt", "dd", "div", "section", "article", "h1", "h2", "h3", "h4",
                     "h5", "h6", "br", "tr", "td", "th", "figcaption", "caption", "blockquote",
                     "pre", "ul", "ol", "dl", "figure", "details", "summary"})


class _Sections(HTMLParser):
    """Collect the title and, inside ``<main>``, the sections: (heading id, heading text, text)."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.title = ""
        self.sections: list[list] = [[None, "", []]]   # id, heading, text pieces
        self._in_title = False
        self._seen_title = False
        self._in_main = 0
        self._skip: list[str] = []          # the open skipped elements, innermost last
        self._heading: str | None = None    # tag of the heading being read
        self._heading_text: list[str] = []
        self._footnotes = 0                 # the page's footnotes read so far

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "title" and not self._in_main and not self._seen_title:
            # The page's own title, in its head (an SVG's <title> in the page is not it).
            self._in_title = self._seen_title = True
        if tag == "main":
            self._in_main += 1
            return
        if not self._in_main or tag in _VOID and tag != "br":
            return
        if self._skip:
            if tag == self._skip[-1] or tag in _SKIPPED_TAGS:
                self._skip.append(tag)
            return
        classes = set((a.get("class") or "").split())
        if tag in _SKIPPED_TAGS or classes & _SKIPPED_CLASSES:
            self._skip.append(tag)
            return
        if tag in _HEADINGS and self._heading is None:
            self._heading = tag
            self._heading_text = []
            if a.get("id"):
                self.sections.append([a["id"], "", []])
            return
        # A footnote (Python-Markdown's <li id="fn:2">, in the page's closing list) is an entry
        # of its own, found under its number, not a part of the page's last section.
        # Its number is its place in that list (the label in its id is the author's name for it).
        if tag == "li" and (a.get("id") or "").startswith("fn:") and self._heading is None:
            self._footnotes += 1
            self.sections.append([a["id"], f"Footnote {self._footnotes}", []])
            return
        if tag in _BLOCKS:
            self._text(" ")

    def handle_endtag(self, tag):
        if tag == "title":
            self._in_title = False
        if tag == "main":
            self._in_main = max(0, self._in_main - 1)
            return
        if self._skip:
            if tag == self._skip[-1]:
                self._skip.pop()
            return
        if tag == self._heading:
            text = _squash("".join(self._heading_text))
            section = self.sections[-1]
            if not section[1] and section[0] is not None:
                section[1] = text
            elif section[0] is None and not section[1] and tag == "h1":
                section[1] = text           # the page's own heading (h1) names its first part
            else:
                section[2].append(f" {text} ")
            self._heading = None
        elif tag in _BLOCKS:
            self._text(" ")

    def handle_data(self, data):
        if self._in_title:
            self.title += data
        elif self._in_main and not self._skip:
            if self._heading is not None:
                self._heading_text.append(data)
            else:
                self._text(data)

    def _text(self, data: str) -> None:
        # A break inside a heading (<br>, a nested block) separates the heading's own words.
        if self._heading is not None:
            self._heading_text.append(data)
        else:
            self.sections[-1][2].append(data)


def _squash(text: str) -> str:
    return re.sub(r"\s+", " ", text).strip()


def page_sections(html: str) -> tuple[str, list[tuple[str | None, str, str]]]:
    """The page's ``<title>`` and its sections in order: (heading id or None for the text before
    the first heading with an id, heading text, running text), whitespace squashed. Sections
    with neither heading nor text are left out."""
    parser = _Sections()
    parser.feed(html)
    parser.close()
    sections = [(sid, _squash(heading), _squash("".join(text)))
                for sid, heading, text in parser.sections]
    return _squash(parser.title), [s for s in sections if s[1] or s[2]]


def search_index(site: Path, pages: Sequence[str], site_title: str) -> list[dict[str, str]]:
    """One entry per section of each page, in the order of ``pages`` (site paths, e.g.
    ``methods.html``, ``crops/crop1.html``): ``u``, the link from the site root (with the
    section's ``#id``); ``p``, the page's title (the ``<title>`` without the site's name);
    ``h``, the section's heading; ``t``, its text."""
    entries = []
    suffix = f" | {_squash(site_title)}"
    for page in pages:
        title, sections = page_sections((site / page).read_text(encoding="utf-8"))
        if title.endswith(suffix):
            title = title[: -len(suffix)]
        for sid, heading, text in sections:
            entries.append({"u": page if sid is None else f"{page}#{sid}", "p": title,
                            "h": heading, "t": text})
    return entries


def write_search_index(site: Path, pages: Sequence[str], site_title: str) -> Path:
    """Write :data:`INDEX_FILE` into ``site`` for ``pages`` (see :func:`search_index`).
    The same pages give the same bytes."""
    entries = search_index(site, pages, site_title)
    # JSON is JavaScript, but for the line and paragraph separators (U+2028, U+2029), which a
    # JSON string may hold raw and a script only since ES2019: the texts hold none, every run
    # of whitespace being one space (_squash).
    payload = json.dumps(entries, ensure_ascii=False, separators=(",", ":"))
    target = site / INDEX_FILE
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text("// sitegen: the search index of this site (written by sitegen build).\n"
                      f"window.sitegenSearchIndex = {payload};\n", encoding="utf-8")
    return target
