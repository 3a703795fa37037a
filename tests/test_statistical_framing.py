"""What the pages say about the reach of their own statistics: the floor of an exact p-value
of a few crops, how many rows of a table could read p < 0.05 at all (and so how many would by
chance), and how many tissue-preparation groups draw every crop from one FIB-SEM volume, where
the preparation cannot be told apart from the sample.

Expected values come from scipy's exact Mann-Whitney test, from enumerating labellings, from
binomial coefficients (``math.comb``) on the table the site offers for download, and from the
catalog read with pandas: never from the renderer's own helpers.
"""

from __future__ import annotations

import html
import itertools
import math
import re

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from sitegen import stats
from site_demo import STUDY_CATALOG, built_site


@pytest.mark.parametrize("n1,n2", [(1, 1), (1, 3), (2, 2), (2, 3), (3, 3), (3, 4), (4, 4),
                                   (2, 7), (5, 6)])
def test_the_smallest_exact_p_is_that_of_two_separated_groups(n1, n2):
    """2 / C(n1 + n2, n1), capped at 1: scipy's exact two-sided test of two groups that do not
    overlap gives it, and no labelling of distinct values gives less (enumerated)."""
    x = np.arange(n1) + 100.0
    y = np.arange(n2, dtype=float)
    scipy_p = sps.mannwhitneyu(x, y, alternative="two-sided", method="exact").pvalue
    assert stats.smallest_mann_whitney_p(n1, n2) == pytest.approx(scipy_p, rel=1e-12)
    pooled = np.arange(n1 + n2, dtype=float)
    least = min(stats.mann_whitney_p(pooled[list(c)], np.delete(pooled, list(c)))[0]
                for c in itertools.combinations(range(n1 + n2), n1))
    assert stats.smallest_mann_whitney_p(n1, n2) == pytest.approx(least, rel=1e-12)


def test_the_smallest_p_of_the_pages_examples_and_of_an_empty_group():
    """The Methods page's two figures: two crops a side cannot go below 1/3, three against four
    not below 2/35; an empty group has no p."""
    assert stats.smallest_mann_whitney_p(2, 2) == pytest.approx(1 / 3, rel=1e-15)
    assert stats.smallest_mann_whitney_p(3, 4) == pytest.approx(2 / 35, rel=1e-15)
    assert math.isnan(stats.smallest_mann_whitney_p(0, 4))


def _words(path) -> str:
    text = re.sub(r"<[^>]+>", " ", path.read_text(encoding="utf-8"))
    return re.sub(r"\s+", " ", html.unescape(text))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    return built_site("study", tmp_path_factory)


def test_the_suite_page_counts_the_rows_that_could_pass_by_chance(study):
    """The sentence under the native suite table: how many rows have groups large enough for an
    exact p below 0.05 (counted here from the downloadable table by 2 / C(n1 + n2, n1) < 0.05),
    and one in twenty of those. The study's tables hold many two-against-two rows, so the count
    is well below the row count, and the page must not say 'one row in twenty' of every row."""
    table = pd.read_csv(study.site / "tables" / "suite_stats_native.csv")
    n1 = table["n_chem"].astype(int)
    n2 = table["n_hpf"].astype(int)
    reachable = int(sum(2 / math.comb(a + b, a) < 0.05 for a, b in zip(n1, n2)))
    assert 0 < reachable < len(table)
    words = _words(study.site / "suite.html")
    assert (f"Of these {len(table)} rows, {int((table['mw_p'] < 0.05).sum())} have p < 0.05"
            in words)
    assert f"Only {reachable} of the rows have groups large enough" in words
    assert (f"on average, at most one in twenty of those below 0.05: {0.05 * reachable:.1f} "
            "rows.") in words
    assert "one row in twenty reads p < 0.05" not in words


def test_the_matched_tables_are_counted_as_the_native_ones_are(study):
    """The resolution-matched suite tables get their own count (a reader saw 19 native rows
    below 0.05, 15 of them Cortex at 2 nm against 8 nm, and no word on the matched ones): rows
    below 0.05, rows that keep q < 0.05, and rows that could pass at all, counted here from the
    downloadable table."""
    table = pd.read_csv(study.site / "tables" / "suite_stats_matched.csv")
    reachable = int(sum(2 / math.comb(int(a) + int(b), int(a)) < 0.05
                        for a, b in zip(table["n_chem"], table["n_hpf"])))
    words = _words(study.site / "suite.html")
    assert (f"Of these {len(table)} rows, {int((table['mw_p'] < 0.05).sum())} have p < 0.05 and "
            f"{int((table['mw_q'] < 0.05).sum())} keep q < 0.05; {reachable} have groups large "
            "enough for an exact p to fall below 0.05, of which chance alone would bring about "
            f"{0.05 * reachable:.1f} there.") in words


def test_the_methods_page_names_the_groups_drawn_from_one_volume(study):
    """Section 8 says how many tissue-preparation groups take all their crops from one dataset
    (one FIB-SEM volume), counted here from the study's catalog: there a preparation effect is
    also a sample effect."""
    catalog = pd.read_csv(STUDY_CATALOG)
    per_group = catalog.groupby(["tissue", "prep"])["dataset"].nunique()
    assert 1 <= (per_group == 1).sum() < len(per_group)   # the study: all but Cortex / Rapid HPF
    words = _words(study.site / "methods.html")
    assert (f"{int((per_group == 1).sum())} of this build's {len(per_group)} tissue-preparation "
            "groups draw all their crops from a single volume") in words
    # ... and names the others, with their count of volumes.
    others = " and ".join(f"{t} {p}, from {n} volumes" for (t, p), n in per_group.items() if n > 1)
    assert f"from a single volume, its dataset (all but {others})." in words
    assert "The unit of these comparisons is the crop" in words


@pytest.mark.parametrize("kind", ["study", "demo"])
def test_a_cell_fraction_that_mirrors_the_ecs_fraction_is_said_to(kind, tmp_path_factory):
    """Where each crop's cell fraction is one minus its ECS fraction (the study's table holds
    them so, to 3e-8), the cell fraction's rows are the ECS fraction's with delta negated and
    the same p (checked here, row by row): the page says it is one measure counted twice. A
    store where they differ gets no such sentence."""
    built = built_site(kind, tmp_path_factory)
    per_crop = pd.read_csv(built.site / "tables" / "suite" / "native_volume_fraction.csv")
    mirrored = bool(((per_crop["ecs_fraction"] + per_crop["cell_fraction"] - 1).abs() < 1e-6).all())
    words = _words(built.site / "suite.html")
    said = (f"In this store each of the {len(per_crop)} crops has a cell volume fraction of one "
            "minus its ECS fraction (to within 10-6), so the cell fraction's rows mirror the ECS "
            "fraction's (delta negated, the same p): one measure, which counts twice among the "
            "rows and their q-values.")
    assert (said in words.replace("10 -6", "10-6").replace("10-6 )", "10-6)")) == mirrored
    if kind == "study":
        assert mirrored
        stats = pd.read_csv(built.site / "tables" / "suite_stats_native.csv")
        rows = stats[stats["metric"] == "volume_fraction"].set_index(
            ["group_type", "group_value", "column"])
        groups = {k[:2] for k in rows.index}
        assert groups
        for g in groups:
            ecs, cell = rows.loc[(*g, "ecs_fraction")], rows.loc[(*g, "cell_fraction")]
            assert cell["cliff_delta"] == pytest.approx(-ecs["cliff_delta"], abs=1e-12)
            assert cell["mw_p"] == pytest.approx(ecs["mw_p"], rel=1e-12)


def test_a_cell_fraction_that_does_not_mirror_the_ecs_fraction_gets_no_such_sentence(tmp_path):
    """The other side of the test above, which both built sites leave untried (their fractions
    mirror): one crop of the study whose fractions add to 0.99 (a voxel neither ECS nor cell)
    and the page no longer calls the two rows one measure."""
    from site_demo import make_study_store, site_config, study_site_table
    from sitegen.build import aggregate
    from sitegen.catalog import load_catalog
    from sitegen.render.site import render_site

    store = make_study_store(tmp_path / "results")
    path = store.suite_path("native_volume_fraction")
    frame = pd.read_csv(path)
    frame.loc[0, "cell_fraction"] = 1.0 - frame.loc[0, "ecs_fraction"] - 0.01
    frame.to_csv(path, index=False)
    aggregate(store)   # the suite's statistics from the edited rows, as a build computes them
    site = tmp_path / "site"
    render_site(site_config(tmp_path, study_site_table()), store, load_catalog(STUDY_CATALOG),
                site)
    words = _words(site / "suite.html")
    assert "rows mirror the ECS fraction's" not in words
    assert "cell volume fraction" in words   # the rows are there, only the sentence is not
