"""The site's search index (sitegen/render/search.py): what it reads of a page, and that the
index of a built site reaches every page and every section of it, and nothing else.

The browser side (the search box, its keys, file://) is in test_browser.py."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from site_demo import HOSTILE, built_site  # noqa: E402

from sitegen.render.pages import PAGES  # noqa: E402
from sitegen.render.search import INDEX_FILE, page_sections, write_search_index  # noqa: E402

PAGE = """<!DOCTYPE html><html><head><title>Methods | A &amp; B</title>
<script>var hidden = "script text";</script></head>
<body><header><p>site header</p><nav><a href="x">nav link</a></nav></header>
<main id="main">
<h1>Methods</h1>
<p>Opening &lt;text&gt; with an&nbsp;entity.</p>
<nav class="toc"><a href="#a">On this page</a></nav>
<h2 id="sec-a">A. First <code>part</code></h2>
<p>Alpha words.</p><ul><li>listed</li><li>item</li></ul>
<div class="table-block"><p class="table-caption">A caption</p>
<table><tr><th>header cell</th><td>0.123</td></tr></table></div>
<p>Inline <math><mi>H</mi></math> maths.<svg><title>an icon</title></svg></p>
<h3>No id here</h3>
<p>Still section A.</p>
<h2 id="sec-b">B.<br>Second</h2>
<div class="cards"><article class="card"><h2 class="card-title">crop7</h2><div><p>card text</p></div></article></div>
<p class="search-skip">repeated <span>boilerplate</span></p>
<details class="definitions"><summary>Definitions</summary><dl><dt>term</dt><dd>defined</dd></dl></details>
<p>Beta words.</p>
</main>
<footer><p>Built 2026-01-01 00:00 UTC</p></footer>
</body></html>"""


def test_a_page_is_cut_at_its_headings_with_ids_and_keeps_only_its_prose():
    """Each heading with an id starts a section; a heading without one is text of the section
    it is in; the h1 names the part before the first; the title, entities and inline code come
    through as text; tables (their caption stays), navigation, scripts, maths, the gallery's
    cards, definitions, what a template marks search-skip, the header and the footer do not (an
    SVG's own <title> is not the page's); a break in a heading parts its words."""
    title, sections = page_sections(PAGE)
    assert title == "Methods | A & B"
    assert sections == [
        (None, "Methods", "Opening <text> with an entity."),  # &nbsp; reads as a space
        ("sec-a", "A. First part", "Alpha words. listed item A caption Inline maths. "
                                   "No id here Still section A."),
        ("sec-b", "B. Second", "Beta words."),
    ]


def test_nested_skipped_elements_end_where_the_outer_one_ends():
    """A skipped element holding others of its own kind (a definitions list inside a card,
    nested divs in a skipped div) is skipped whole, and the text after it is read again."""
    html = ("<main><div class='search-skip'><div><div>in</div>in</div>in</div><p>after</p>"
            "<table><tr><td><table><tr><td>in</td></tr></table>in</td></tr></table><p>end</p></main>")
    assert page_sections(html)[1] == [(None, "", "after end")]


def test_text_outside_main_is_never_read():
    assert page_sections("<html><body><p>loose</p><main><p>kept</p></main><p>after</p></body></html>")[1] \
        == [(None, "", "kept")]


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    built = built_site("demo", tmp_path_factory)
    text = (built.site / INDEX_FILE).read_text(encoding="utf-8")
    prefix = "window.sitegenSearchIndex = "
    body = text.split(prefix, 1)[1].rstrip().rstrip(";")
    return built, text, json.loads(body)


def _ids(html: str) -> list[str]:
    return re.findall(r'<h[23][^>]*\bid="([^"]+)"', html)


def test_the_index_reaches_every_page_and_every_section_of_the_built_site(demo):
    """Every page of the site (the five of PAGES and each crop's) has an entry; every h2 and h3
    with an id on those pages has its own, and every entry's link resolves: its file is in the
    site and its #fragment is an id on that page. Each entry is titled as its page's <title>
    says, without the site's name."""
    built, _, entries = demo
    site = built.site
    pages = [page for _, page, _ in PAGES] + sorted(f"crops/{p.name}" for p in (site / "crops").glob("*.html"))
    assert len(pages) > len(PAGES)
    by_page: dict[str, list[dict]] = {}
    for e in entries:
        by_page.setdefault(e["u"].split("#")[0], []).append(e)
    assert sorted(by_page) == sorted(pages)
    for page in pages:
        html = (site / page).read_text(encoding="utf-8")
        linked = [e["u"].split("#", 1)[1] for e in by_page[page] if "#" in e["u"]]
        assert linked == _ids(html), page
        for fragment in linked:
            assert f'id="{fragment}"' in html
        title = re.search(r"<title>(.*?) \| ", html).group(1)
        assert {e["p"] for e in by_page[page]} == {title.replace("&amp;", "&")}, page


def test_a_crop_is_found_by_its_name_tissue_region_and_dataset(demo):
    """A crop page's entry holds what a reader looks a crop up by: its name (the heading), tissue,
    preparation, anatomy and dataset; not its statistics or the notes every crop page repeats."""
    built, _, entries = demo
    row = next(r for r in built.store.read_per_crop().to_dict("records") if r["crop"] == "crop9001")
    entry = next(e for e in entries if e["u"] == "crops/crop9001.html")
    assert entry["h"].startswith("crop9001")
    for value in (row["tissue"], row["prep"], row["dataset"]):
        assert str(value) in entry["t"] + entry["h"], value
    assert "Values of the crop's row" not in entry["t"]
    assert "per_crop.csv" not in entry["t"]
    # Nor the headings every crop page has.
    assert "Statistics" not in entry["t"] and "wider metric suite" not in entry["t"]


def test_the_index_holds_no_build_time_and_the_catalogs_text_as_text(demo):
    """The footer's build time stays out, so that a build that changed nothing writes the same
    index (the site is then kept byte for byte: test_site's
    test_a_render_that_changes_nothing_leaves_the_site_as_it_was, and the same index from a
    second render in test_a_second_render_draws_nothing_and_writes_the_same_images); the
    hostile catalog text is in it as text, for site.js to show as text."""
    built, text, entries = demo
    assert "Built " not in text
    assert not re.search(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC", text)
    assert any(HOSTILE in e["t"] for e in entries)


def test_the_two_separators_json_holds_raw_never_reach_the_script(tmp_path):
    """U+2028 and U+2029 may stand raw in a JSON string but not, before ES2019, in a script:
    like any whitespace they become one space, in the title and heading too."""
    (tmp_path / "p.html").write_text("<title>P\u2029| S</title><main><h1>H\u2028I</h1>"
                                     "<p>a\u2028b\u2029c</p></main>", encoding="utf-8")
    text = write_search_index(tmp_path, ["p.html"], "S").read_text(encoding="utf-8")
    assert "\u2028" not in text and "\u2029" not in text
    body = text.split("window.sitegenSearchIndex = ", 1)[1].rstrip().rstrip(";")
    assert json.loads(body) == [{"u": "p.html", "p": "P", "h": "H I", "t": "a b c"}]


def test_a_footnotes_number_and_way_back_are_not_words_of_the_text():
    """A page's [^1] footnotes (Python-Markdown's markup): the number after a word, and the "↩"
    back to it, are left out, so "39.2[^4]" stays "39.2"; each note is an entry of its own,
    found by its number (its place in the list, not the author's label) and linked to it."""
    html = ('<main><h2 id="a">A</h2><p>The gap was 39.2<sup id="fnref:x"><a class="footnote-ref" '
            'href="#fn:x">1</a></sup> nm.</p><div class="footnote"><hr><ol><li id="fn:x"><p>On '
            'the ECS side.&#160;<a class="footnote-backref" href="#fnref:x">&#8617;</a></p></li>'
            '<li id="fn:7"><p>Second.</p></li></ol></div></main>')
    assert page_sections(html)[1] == [("a", "A", "The gap was 39.2 nm."),
                                      ("fn:x", "Footnote 1", "On the ECS side."),
                                      ("fn:7", "Footnote 2", "Second.")]
