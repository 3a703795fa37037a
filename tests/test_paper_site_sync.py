"""The site and the paper, rendered from one store, show every shared number identically.

Uses the real site renderer and the real paper renderer on the study's store.
"""

from __future__ import annotations

from collections import defaultdict

import pytest

from paper_support import study_config, study_store
from sitegen.catalog import load_catalog
from sitegen.check import check, site_numbers
from sitegen.render.paper import NUMBERS_FILE, read_numbers, render_paper
from sitegen.render.quantities import FIGURES_PATH, collect_quantities

from sitegen.render import site


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sync")
    store = study_store(tmp / "results")
    config = study_config(tmp, store)
    site.render_site(config, store, load_catalog(config.path("catalog")), config.path("site"))
    render_paper(config, store, config.path("paper"))
    return config, store


def _shown(config):
    """Every marked site number by identity -> the set of texts it is shown with."""
    shown = defaultdict(set)
    for number in site_numbers(config.path("site")):
        a = number.attrs
        if "data-table" in a:
            shown[("table", a["data-table"], a.get("data-key", ""), a.get("data-column", ""))].add(
                number.text)
        elif "data-figure" in a:
            path = (a["data-figure"], *[p for p in a.get("data-field", "").split(".") if p])
            shown[("figure", *path)].add(number.text)
        elif "data-count-of" in a:
            shown[("count", a["data-count-of"])].add(number.text)
    return shown


def _identity(q):
    if q.table is not None:
        return ("table", q.table, q.data_key, q.column)
    if q.figure is not None:
        return ("figure", *FIGURES_PATH, q.figure)
    if q.count_of is not None:
        return ("count", q.count_of)
    return None


def test_every_macro_reads_as_the_site_shows_it(both):
    config, store = both
    macros = read_numbers(config.path("paper") / NUMBERS_FILE)
    shown = _shown(config)
    matched = 0
    for q in collect_quantities(store, config.analysis):
        texts = shown.get(_identity(q))
        if texts is None:
            continue  # the site does not show this quantity
        assert texts == {macros[q.macro]}, q.macro
        matched += 1
    # The site's results tables show at least the overall medians of |H|: all must have matched.
    overall = store.read_table("overall")
    assert matched >= len(overall)


def test_check_passes_on_the_fresh_render(both):
    config, _ = both
    assert check(config) == []


def test_site_and_paper_share_row_keys_and_reading_guide():
    # Both renderers join data-key from the same key columns and quote the same SPEC guide: one
    # definition each (sitegen.schema.TABLE_KEYS, sitegen.render.references.READING_GUIDE).
    from sitegen.render import quantities

    assert dict(site.TABLE_KEYS) == dict(quantities.TABLE_KEYS)
    assert site.READING_GUIDE is quantities.READING_GUIDE
