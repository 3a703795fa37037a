"""The named quantities: macro names, identities, and one formatter for every number."""

from __future__ import annotations

import re

import pytest

from paper_support import StoreValues, study_store
from sitegen.analysis.params import Params
from sitegen.render.format import MISSING, fmt, kind_of
from sitegen.render.quantities import (FIGURES, FIGURES_PATH, READING_GUIDE, TABLE_KEYS,
                                       QuantityError, collect_quantities,
                                       figure_quantities, has_all_figures, macro_word)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    store = study_store(tmp_path_factory.mktemp("quantities") / "results")
    return store, collect_quantities(store, Params())


@pytest.mark.parametrize("label, word", [
    ("Liver", "Liver"),
    ("Rapid HPF", "RapidHPF"),
    ("Space of Disse", "SpaceOfDisse"),
    ("DCT base", "DCTBase"),
    ("PCT brush border", "PCTBrushBorder"),
    ("PCT S1", "PCTSOne"),
    ("zone 10", "ZoneOneZero"),
    ("a&b_c {d}", "ABCD"),
    ("Rétine & co_1", "RetineCoOne"),  # accents dropped, not the letters (R-tine)
    ("Müller glia", "MullerGlia"),
])
def test_macro_word(label, word):
    assert macro_word(label) == word


def test_macro_word_needs_a_letter_or_digit():
    with pytest.raises(QuantityError, match="no letter or digit"):
        macro_word(" & ")


def test_names_are_letters_only_and_unique(study):
    _, quantities = study
    names = [q.macro for q in quantities]
    assert all(re.fullmatch(r"[A-Za-z]+", n) for n in names)
    assert len(names) == len(set(names))
    # The naming scheme's example, and one name of each family.
    for name in ("LiverChemicalAbsHMedian", "LiverHPFN", "CortexChemicalBdClipMedian",
                 "LiverHepatocyteLateralChemicalAbsDIqrHi", "HeartIntercalatedDiscGapRatio",
                 "HeartIntercalatedDiscAbsHRatioNoOutliers", "NCrops", "NOutlierCandidates",
                 "HGuideFlat", "RGuideSpike", "ProtrusionSigmaNm", "FlatNoiseFloorAbsH"):
        assert name in names


def test_table_quantities_are_fmt_of_the_store_value(study):
    # One formatter: each table macro's text is fmt(store value, kind of its column), the store
    # value being looked up here by its identity, independently of how the quantity was built.
    store, quantities = study
    table_qs = [q for q in quantities if q.origin == "table"]
    assert len(table_qs) > 500
    values = StoreValues(store)
    for q in table_qs:
        value = values.value(q.table, q.data_key, q.column, TABLE_KEYS[q.table])
        assert q.text == fmt(value, kind_of(q.column)), q.macro


def test_counts_come_from_the_store(study):
    store, quantities = study
    by_name = {q.macro: q for q in quantities}
    per_crop = store.read_per_crop()
    assert by_name["NCrops"].text == fmt(len(per_crop), "count")
    assert by_name["NCropsChemical"].text == fmt((per_crop["prep"] == "Chemical").sum(), "count")
    assert by_name["NOutlierCandidates"].text == fmt(len(store.read_table("outliers")), "count")
    n_matched = len(store.read_table("sensitivity"))
    assert by_name["NMatchedRegionGroups"].text == fmt(n_matched, "count")
    # The study store holds the published rows, none computed by it and none synthetic: the
    # methods text then says the values are imported (paper/methods_membrane_topology.tex).
    assert by_name["NCropsImported"].text == fmt(len(per_crop), "count") == "55"
    assert by_name["NCropsSynthetic"].text == "0"


def test_reading_guide_is_the_spec_constants_through_fmt(study):
    _, quantities = study
    by_name = {q.macro: q for q in quantities}
    # SPEC section 1, step 5, typed out here so that a changed constant is caught: "0.001 flat
    # (1000 nm), 0.005 gentle bend, 0.010 cell body, 0.020 microvillus shaft (50 nm), 0.050 sharp
    # microvillus tip, 0.100 very sharp spike".
    spec = [(0.001, "flat"), (0.005, "gentle bend"), (0.010, "cell body"),
            (0.020, "microvillus shaft"), (0.050, "sharp microvillus tip"),
            (0.100, "very sharp spike")]
    assert [(e.h_per_nm, e.meaning) for e in READING_GUIDE] == spec
    assert by_name["RGuideFlat"].text == fmt(1000.0, "sigma")
    assert by_name["RGuideMicrovillusShaft"].text == fmt(50.0, "sigma")
    assert by_name["CGuideMicrovillusShaft"].text == fmt(25.0, "sigma")
    for entry in READING_GUIDE:
        assert by_name[f"HGuide{entry.name}"].text == fmt(entry.h_per_nm, "parameter")
        assert by_name[f"RGuide{entry.name}"].text == fmt(1.0 / entry.h_per_nm, "sigma")
        # A cylinder is curved one way only: H = 1/(2r), so its radius is half the sphere's.
        assert by_name[f"CGuide{entry.name}"].text == fmt(0.5 / entry.h_per_nm, "sigma")


def test_parameters_follow_the_configuration():
    params = Params(protrusion_sigma_nm=45.0)
    from sitegen.render.quantities import parameter_quantities

    by_name = {q.macro: q for q in parameter_quantities(params)}
    assert by_name["ProtrusionSigmaNm"].text == fmt(45.0, "sigma")
    assert by_name["SurfaceSigmaNm"].text == fmt(params.surface_sigma_vox * params.working_voxel_nm,
                                                 "sigma")


def test_figures_absent_read_missing():
    qs = figure_quantities({"store": {}})
    assert [q.macro for q in qs] == [f.macro for f in FIGURES]
    assert all(q.text == MISSING for q in qs)
    assert not has_all_figures({"store": {}})


def test_figures_present_are_formatted():
    # Arbitrary inputs: the expectation is fmt of each, whatever the values.
    figures = {f.key: 0.125 * (i + 1) for i, f in enumerate(FIGURES)}
    for f in FIGURES:
        if f.kind == "count":
            figures[f.key] = 12
    manifest = {"store": {FIGURES_PATH[0]: {FIGURES_PATH[1]: figures}}}
    qs = figure_quantities(manifest)
    assert has_all_figures(manifest)
    for f, q in zip(FIGURES, qs):
        assert q.figure == f.key and q.text == fmt(figures[f.key], f.kind)


def test_colliding_region_names_are_an_error(tmp_path):
    # 'Glomerular' and 'glomerular' are different region groups that read the same as macro names.
    def rename(per_crop):
        glom = per_crop[per_crop["region_group"] == "Glomerular"]
        moved = [glom.index[glom["prep"] == prep][0] for prep in ("Chemical", "Rapid HPF")]
        per_crop.loc[moved, "region_group"] = "glomerular"
        return per_crop

    store = study_store(tmp_path / "results", edit=rename)
    assert set(store.read_table("sensitivity")["region_group"]) >= {"Glomerular", "glomerular"}
    with pytest.raises(QuantityError, match=r"share the macro \\KidneyGlomerular"):
        collect_quantities(store, Params())


def test_suite_parameters_read_exactly_and_the_scales_as_one_phrase():
    # The methods text quotes the scales as one macro, so any number of them reads right; a
    # configured length that is not a whole nm is printed as configured.
    from sitegen.analysis.suite import SuiteParams
    from sitegen.render.quantities import suite_parameter_quantities

    texts = {q.macro: q.text for q in suite_parameter_quantities(
        SuiteParams(roughness_scales_nm=(30.0, 60.0), matched_voxel_nm=12.5))}
    assert texts["SuiteRoughnessScalesNm"] == "30 and 60"
    assert texts["SuiteMatchedVoxelNm"] == "12.5"
    assert texts["SuiteFlatCurvature"] == "0.002"
    default = {q.macro: q.text for q in suite_parameter_quantities(SuiteParams())}
    assert default["SuiteRoughnessScalesNm"] == "30, 60 and 120"
    assert all(name.isalpha() for name in default)


def test_gap_floor_macros_count_crops_with_a_gap_at_the_configured_voxel():
    """\\NCropsWithGap counts the crops that have a median gap (not every crop: a lone cell has
    none), and \\NCropsGapAtFloor those at exactly one working voxel of the configured grid (8 nm
    here, so 16 nm is no longer the floor). Counted by hand on four rows."""
    import math

    import pandas as pd

    from sitegen.render.quantities import _floor_quantities

    per_crop = pd.DataFrame({"crop": ["a", "b", "c", "d"], "tissue": ["Liver"] * 4,
                             "prep": ["Chemical"] * 4,
                             "gap_p50_nm": [8.0, 16.0, math.nan, 24.0]})
    got = {q.macro: q.text for q in _floor_quantities(per_crop, Params(working_voxel_nm=8.0))}
    assert got == {"NCropsGapAtFloor": "1", "NCropsWithGap": "3"}
    got = {q.macro: q.text for q in _floor_quantities(per_crop, Params())}
    assert got == {"NCropsGapAtFloor": "1", "NCropsWithGap": "3"}  # 16 nm, crop b
    per_crop.loc[1, "gap_p50_nm"] = 32.0
    got = {q.macro: q.text for q in _floor_quantities(per_crop, Params())}
    assert got == {"NCropsGapAtFloor": "0", "NCropsWithGap": "3"}


def test_effect_size_macros_name_the_interval_and_the_test_they_hold(study):
    """Each effect-size macro is the column its name says: Score -> Newcombe's score interval,
    Boot -> the bootstrap's, MannWhitneyP -> the exact p. Read from the store's table by hand,
    for every row."""
    store, quantities = study
    by_macro = {q.macro: q for q in quantities}
    table = store.read_table("effect_sizes")
    assert len(table) > 0
    for _, row in table.iterrows():
        stem = (macro_word(row["tissue"]) + macro_word(row["region_group"])
                + {"H": "AbsH", "d": "AbsD", "g": "Gap"}[row["metric"]])
        for suffix, column in (("CliffsDeltaScoreLo", "score95_lo"),
                               ("CliffsDeltaScoreHi", "score95_hi"),
                               ("CliffsDeltaBootLo", "ci95_lo"), ("CliffsDeltaBootHi", "ci95_hi"),
                               ("MannWhitneyP", "mann_whitney_p")):
            q = by_macro[stem + suffix]
            assert (q.table, q.column) == ("effect_sizes", column)
            assert q.text == fmt(row[column], kind_of(column))
    assert not any(m.endswith(("CliffsDeltaLo", "CliffsDeltaHi")) for m in by_macro)


def test_numbers_say_which_protrusion_count_the_build_runs(tmp_path):
    """\\ifSitegenCalibratedCount follows [analysis] protrusion_iterations, so that the methods
    section neither claims the published count nor the sigma_d trim for a calibrated build."""
    from paper_support import study_config, study_store
    from sitegen.render.paper import NUMBERS_FILE, render_paper

    store = study_store(tmp_path / "results")
    for rule, flag in (("published", r"\SitegenCalibratedCountfalse"),
                       ("calibrated", r"\SitegenCalibratedCounttrue")):
        config = study_config(tmp_path / rule, store, analysis={"protrusion_iterations": rule})
        render_paper(config, store, config.path("paper"))
        lines = (config.path("paper") / NUMBERS_FILE).read_text(encoding="utf-8").splitlines()
        assert r"\newif\ifSitegenCalibratedCount" in lines and flag in lines, rule
        # The study's store holds its imported suite rows, whose densities the text qualifies.
        assert r"\SitegenSuiteImportedtrue" in lines, rule
    bare = study_store(tmp_path / "bare", suite=False)
    config = study_config(tmp_path / "bare-out", bare)
    render_paper(config, bare, config.path("paper"))
    assert r"\SitegenSuiteImportedfalse" in (config.path("paper") / NUMBERS_FILE).read_text(
        encoding="utf-8").splitlines()


def test_gap_counts_say_over_how_many_crops_each_groups_g_is_taken():
    """A group's N counts its crops; its g quartiles are over those with a median gap. Counted
    by hand on seven rows: Liver / Chemical holds three crops, one a lone cell without a gap
    (and in region group A, which both preps hold); the outlier candidate "c2" leaves the
    NoOutliers tables."""
    import math

    import pandas as pd

    from sitegen import stats
    from sitegen.render.quantities import _gap_count_quantities
    from sitegen.schema import SUMMARY_COLUMNS

    rows = [("c1", "Liver", "Chemical", "A", 30.0), ("c2", "Liver", "Chemical", "A", 40.0),
            ("c3", "Liver", "Chemical", "A", math.nan), ("h1", "Liver", "Rapid HPF", "A", 20.0),
            ("h2", "Liver", "Rapid HPF", "", math.nan), ("k1", "Kidney", "Chemical", "", 50.0),
            ("k2", "Kidney", "Rapid HPF", "", math.nan)]
    per_crop = pd.DataFrame(
        [{"crop": c, "tissue": t, "prep": p, "region_group": r,
          **{col: 1.0 for col in SUMMARY_COLUMNS}, "gap_p50_nm": g}
         for c, t, p, r, g in rows])
    outliers = pd.DataFrame({"crop": ["c2"]})
    tables = {"overall": stats.overall(per_crop),
              "overall_no_outliers": stats.overall(per_crop, exclude=["c2"]),
              "region_matched": stats.region_matched(per_crop),
              "region_matched_no_outliers": stats.region_matched(per_crop, exclude=["c2"]),
              "outliers": outliers}
    got = {q.macro: q.text for q in _gap_count_quantities(per_crop, tables)}
    assert got == {
        "KidneyChemicalGapN": "1", "KidneyHPFGapN": "0", "LiverChemicalGapN": "2",
        "LiverHPFGapN": "1",
        "KidneyChemicalGapNNoOutliers": "1", "KidneyHPFGapNNoOutliers": "0",
        "LiverChemicalGapNNoOutliers": "1", "LiverHPFGapNNoOutliers": "1",
        "LiverAChemicalGapN": "2", "LiverAHPFGapN": "1",
        "LiverAChemicalGapNNoOutliers": "1", "LiverAHPFGapNNoOutliers": "1",
    }
    # N beside it counts every crop: the gap count is the smaller one where a crop lacks g.
    assert tables["overall"].set_index(["tissue", "prep"]).loc[("Liver", "Chemical"), "n_crops"] == 3


def test_a_tissue_of_ones_own_is_no_slip_but_one_like_another_is():
    """unfamiliar_tissues warns of a tissue that resembles a study tissue ('Kidny', 'liver') or
    a larger tissue of the same catalog ('retina' beside 'Retina'), naming it; a project's own
    tissue that resembles none ('Retina', 'Lung' alone) gets no warning at every build."""
    from types import SimpleNamespace

    from sitegen.render.quantities import unfamiliar_tissues

    def lines(*rows):
        return unfamiliar_tissues([SimpleNamespace(tissue=t, crop=c) for t, c in rows])

    assert lines(("Retina", "r1"), ("Retina", "r2"), ("Lung", "l1"), ("Liver", "v1")) == []
    assert lines(("liver", "c1")) == [
        "tissue 'liver' (1 crop(s): c1) is not one of the study's tissues (Cortex, Heart, Kidney, "
        "Liver); it makes a group of its own; did you mean 'Liver'?"]
    assert lines(("Retina", "r1"), ("Retina", "r2"), ("retina", "r3")) == [
        "tissue 'retina' (1 crop(s): r3) makes a group of its own, apart from 'Retina' "
        "(2 crop(s)); did you mean 'Retina'?"]


@pytest.mark.parametrize("text, word", [
    ("0", "Zero"), ("7", "Seven"), ("13", "Thirteen"), ("20", "Twenty"), ("25", "TwentyFive"),
    ("60", "Sixty"), ("100", "OneHundred"), ("120", "OneHundredTwenty"),
    ("320", "ThreeHundredTwenty"), ("1000", "OneThousand"),
    ("2500", "TwoThousandFiveHundred"), ("1001", "OneThousandOne"),
    ("12.5", "TwelvePointFive"), ("40.25", "FortyPointTwoFive"),
    # Not a plain decimal, or a million and more: digit by digit, as macro_word spells digits.
    ("1e+07", "OneeZeroSeven"), ("1000000", "OneZeroZeroZeroZeroZeroZero"),
])
def test_number_word(text, word):
    from sitegen.render.quantities import number_word

    assert number_word(text) == word


@pytest.mark.parametrize("column, word", [
    ("ecs_fraction", "EcsFraction"), ("narrow_percentiles_nm_p25", "NarrowHalfWidthPTwentyFive"),
    ("percentiles_nm_p75", "VoronoiGapPSeventyFive"),
    ("contact_fractions_p40", "ContactShareUnderFortyNm"),
    ("roughness_rms_nm_p120", "RoughnessOneHundredTwentyNm"),
    ("roughness_rms_nm_p22.5", "RoughnessTwentyTwoPointFiveNm"),
    ("a_measure_of_ones_own", "AMeasureOfOnesOwn"),
])
def test_suite_measure_words(column, word):
    from sitegen.render.quantities import suite_measure_word

    assert suite_measure_word(column) == word


def test_suite_macros_name_every_statistic_of_both_scopes(study):
    """Fourteen macros per row of each scope's statistics table, named
    Suite<Scope><Measure><Group><Stat>; a region group is named with its tissue, as the
    region-matched macros name it."""
    store, quantities = study
    by_macro = {q.macro: q for q in quantities}
    for table, scope in (("suite_stats_native", "Native"), ("suite_stats_matched", "Matched")):
        frame = store.read_table(table)
        mine = [q for q in quantities if q.table == table]
        assert len(mine) == 14 * len(frame) and len(frame) > 150
        assert all(q.macro.startswith("Suite" + scope) for q in mine)
        # Every row's every statistic, under its own identity.
        assert len({(q.data_key, q.column) for q in mine}) == len(mine)
    q = by_macro["SuiteNativeEcsFractionLiverHepatocyteLateralCliffsDelta"]
    assert (q.table, q.data_key, q.column) == (
        "suite_stats_native", "volume_fraction|ecs_fraction|region_group|Hepatocyte lateral",
        "cliff_delta")
    q = by_macro["SuiteMatchedRoughnessSixtyNmLiverHPFMedian"]
    assert (q.table, q.data_key, q.column) == (
        "suite_stats_matched", "topology|roughness_rms_nm_p60|tissue|Liver", "hpf_median")
    assert "matched to one voxel size" in q.what and "roughness at 60 nm" in q.what
    # The consilience table's numbers beside them, by tissue and region group.
    frame = store.read_table("consilience")
    mine = [q for q in quantities if q.table == "consilience"]
    assert len(mine) == 8 * len(frame) and all(q.macro.startswith("SuiteConsilience") for q in mine)
    q = by_macro["SuiteConsilienceHeartIntercalatedDiscVoronoiGapHPF"]
    assert (q.data_key, q.column) == ("Heart|Intercalated disc", "m5_hpf_nm")


def test_suite_medians_and_counts_are_those_of_the_per_crop_suite(study):
    """An independent computation: each tissue's and region group's median across crops of
    each preparation, and the crop counts, straight from the per-crop suite tables with numpy,
    through the one formatter, are the macros' texts (the medians are order statistics, so
    they agree exactly, not within a tolerance)."""
    import numpy as np

    from sitegen.render.format import fmt

    store, quantities = study
    by_macro = {q.macro: q for q in quantities}
    checked = 0
    for scope, suite_table, column, word in (
            ("Native", "native_volume_fraction", "ecs_fraction", "EcsFraction"),
            ("Matched", "matched_topology", "roughness_rms_nm_p60", "RoughnessSixtyNm")):
        crops = store.read_suite(suite_table)
        for tissue in ("Liver", "Kidney"):
            for field, value, group in (("tissue", tissue, tissue),
                                        ("region_group", None, None)):
                rows = crops[crops["tissue"] == tissue]
                if field == "region_group":
                    # The first region group with two crops of each preparation (MIN_N).
                    counts = rows.groupby(["region_group", "prep"]).size().unstack(fill_value=0)
                    value = sorted(counts[(counts >= 2).all(axis=1)].index)[0]
                    rows = rows[rows["region_group"] == value]
                    group = tissue + macro_word(value)
                for prep, prep_word in (("Chemical", "Chemical"), ("Rapid HPF", "HPF")):
                    values = rows.loc[rows["prep"] == prep, column].to_numpy(float)
                    values = values[np.isfinite(values)]
                    stem = f"Suite{scope}{word}{group}"
                    assert by_macro[f"{stem}N{prep_word}"].text == str(values.size)
                    assert by_macro[f"{stem}{prep_word}Median"].text == fmt(np.median(values),
                                                                            "value")
                    checked += 1
    assert checked == 16


def test_a_shared_region_name_is_named_with_its_tissue_in_every_suite_table(tmp_path):
    """Two tissues with a region group of one name: the statistics call each "name (Tissue)"
    where the per-crop suite table holds both, and plain "name" where one tissue's crops have no
    row in it. The macros name the tissue either way, read off the table the row came from
    (they once took the name from the per-crop table of Metric 8, and left the tissue out)."""
    import pandas as pd

    from paper_support import aggregate

    def share(per_crop):
        moved = (per_crop["tissue"] == "Kidney") & (per_crop["region_group"] == "Glomerular")
        per_crop.loc[moved, "region_group"] = "Hepatocyte lateral"
        return per_crop

    store = study_store(tmp_path / "results", edit=share)
    kidney = set(store.read_per_crop().query(
        "tissue == 'Kidney' and region_group == 'Hepatocyte lateral'")["crop"])
    path = store.suite_path("native_volume_fraction")
    table = pd.read_csv(path)
    table[~table["crop"].isin(kidney)].to_csv(path, index=False)
    aggregate(store)
    stats = store.read_table("suite_stats_native")
    names = {(m, v) for m, v in zip(stats["metric"], stats["group_value"])
             if "Hepatocyte lateral" in v}
    assert ("volume_fraction", "Hepatocyte lateral") in names
    assert ("sa_v", "Hepatocyte lateral (Kidney)") in names
    macros = {q.macro: q for q in collect_quantities(store, Params())}
    ecs = macros["SuiteNativeEcsFractionLiverHepatocyteLateralHPFMedian"]
    assert ecs.data_key == "volume_fraction|ecs_fraction|region_group|Hepatocyte lateral"
    assert macros["SuiteNativeCellDensityKidneyHepatocyteLateralHPFMedian"].data_key == (
        "sa_v|cell_density_per_um3|region_group|Hepatocyte lateral (Kidney)")
    assert not any(m.startswith("SuiteNativeEcsFractionHepatocyteLateral") for m in macros)


# Added after a mutation review of the session's changes: which statistic each stat word holds
# (two swapped columns kept every name unique and well formed), and the tissue of a region
# group where its per-crop suite table is gone.
_SUITE_STAT_WORDS = {
    "NChemical": "n_chem", "NHPF": "n_hpf", "ChemicalMedian": "chem_median",
    "ChemicalCiLo": "chem_ci_lo", "ChemicalCiHi": "chem_ci_hi", "HPFMedian": "hpf_median",
    "HPFCiLo": "hpf_ci_lo", "HPFCiHi": "hpf_ci_hi", "DiffMedian": "diff_median",
    "DiffCiLo": "diff_ci_lo", "DiffCiHi": "diff_ci_hi", "CliffsDelta": "cliff_delta",
    "MannWhitneyP": "mw_p", "MannWhitneyQ": "mw_q"}
_CONSILIENCE_STAT_WORDS = {
    "NChemical": "n_chem", "NHPF": "n_hpf", "VoronoiGapChemical": "m5_chem_nm",
    "VoronoiGapHPF": "m5_hpf_nm", "ContactGapChemical": "m8_chem_nm",
    "ContactGapHPF": "m8_hpf_nm", "VoronoiGapCliffsDelta": "m5_delta",
    "ContactGapCliffsDelta": "m8_delta"}


@pytest.mark.parametrize("tables, words", [
    (("suite_stats_native", "suite_stats_matched"), _SUITE_STAT_WORDS),
    (("consilience",), _CONSILIENCE_STAT_WORDS)])
def test_each_suite_macro_holds_the_statistic_its_name_says(study, tables, words):
    """The stat words paper/README.md documents, each over the store column it names, and every
    row with all of them."""
    from collections import Counter

    _, quantities = study
    mine = [q for q in quantities if q.table in tables]
    stems = Counter()
    for q in mine:
        word = next((w for w in sorted(words, key=len, reverse=True) if q.macro.endswith(w)), None)
        assert word is not None and q.column == words[word], (q.macro, q.column)
        stems[q.macro[:-len(word)]] += 1
    assert mine and set(stems.values()) == {len(words)}


def test_a_suite_row_is_named_with_its_tissue_where_its_per_crop_suite_table_is_gone(study):
    from sitegen.render.quantities import _suite_quantities

    store, quantities = study
    for table in ("suite_stats_native", "suite_stats_matched"):
        frame = store.read_table(table)
        gone = {m: None for m in set(frame["metric"].astype(str))}
        assert ([q.macro for q in _suite_quantities(table, frame, gone, store.read_per_crop())]
                == [q.macro for q in quantities if q.table == table])


def test_the_groups_cut_from_one_volume_are_counted_where_the_rows_name_their_volume():
    """\\NTissuePrepGroups and \\NTissuePrepGroupsOneVolume: the (tissue, prep) groups, and
    those whose crops all name one dataset (counted by hand on five rows: Liver Chemical from
    one volume, Liver HPF from two, Heart HPF from one); a table naming no volume (imported,
    never labelled from a catalog) has neither, and the methods text then speaks in general."""
    import pandas as pd

    from sitegen.render.quantities import _count_quantities

    per_crop = pd.DataFrame({
        "crop": list("abcde"), "tissue": ["Liver"] * 4 + ["Heart"],
        "prep": ["Chemical", "Chemical", "Rapid HPF", "Rapid HPF", "Rapid HPF"],
        "region_group": [""] * 5, "dataset": ["v1", "v1", "v2", "v3", "v4"],
        "abs_curvature_p50_nm-1": [0.002, 0.003, 0.004, 0.005, 0.006],
        "abs_deviation_p50_nm": [1.0, 2.0, 3.0, 4.0, 5.0]})
    tables = {"sensitivity": pd.DataFrame({"n_changed": []}), "outliers": pd.DataFrame({"crop": []})}
    got = {q.macro: q.text for q in _count_quantities(per_crop, tables)}
    assert (got["NTissuePrepGroups"], got["NTissuePrepGroupsOneVolume"]) == ("3", "2")
    got = {q.macro for q in _count_quantities(per_crop.drop(columns="dataset"), tables)}
    assert "NCrops" in got and not {"NTissuePrepGroups", "NTissuePrepGroupsOneVolume"} & got


def test_the_groups_the_screen_flags_most_of_are_counted():
    """\\NOutlierSpreadGroups counts the groups more than a third of whose crops are candidates,
    and \\OutlierMostFlagged of \\OutlierMostFlaggedN is the largest share (hand-made candidates:
    2 of 5 in one group, 1 of 6 in another); no candidate gives 0, 0 and 0."""
    import pandas as pd

    from sitegen.render.quantities import _count_quantities

    per_crop = pd.DataFrame({"crop": ["a"], "tissue": ["Liver"], "prep": ["Chemical"],
                             "region_group": [""], "abs_curvature_p50_nm-1": [0.002],
                             "abs_deviation_p50_nm": [1.0]})
    outliers = pd.DataFrame({"crop": ["a", "b", "c"], "tissue": "Liver",
                             "region_group": ["G", "G", "K"],
                             "prep": ["Chemical", "Chemical", "Rapid HPF"], "group_n": [5, 5, 6]})
    names = ("NOutlierSpreadGroups", "OutlierMostFlagged", "OutlierMostFlaggedN")
    tables = {"sensitivity": pd.DataFrame({"n_changed": []}), "outliers": outliers}
    got = {q.macro: q.text for q in _count_quantities(per_crop, tables)}
    assert tuple(got[m] for m in names) == ("1", "2", "5")
    tables["outliers"] = outliers.iloc[:0]
    got = {q.macro: q.text for q in _count_quantities(per_crop, tables)}
    assert tuple(got[m] for m in names) == ("0", "0", "0")


def test_a_tissue_row_without_its_one_preparation_groups_gets_its_own_macros():
    """``\\<Tissue><Prep>...BothPreps``: only for a tissue with a region group imaged with one
    preparation (hand-made rows: Liver's group K is Chemical only; Heart's groups have both), its
    rows without that group's crops, the median of the crops left (three values: the middle)."""
    import pandas as pd

    from sitegen.render.format import fmt
    from sitegen.render.quantities import _both_prep_quantities

    per_crop = pd.DataFrame({
        "crop": list("abcdefgh"), "tissue": ["Liver"] * 5 + ["Heart"] * 3,
        "prep": ["Chemical", "Chemical", "Chemical", "Chemical", "Rapid HPF",
                 "Chemical", "Rapid HPF", "Rapid HPF"],
        "region_group": ["G", "G", "", "K", "G", "J", "J", "J"],
        "abs_curvature_p50_nm-1": [0.002, 0.004, 0.003, 0.009, 0.001, 0.002, 0.003, 0.004],
        "abs_deviation_p50_nm": [1.0, 3.0, 2.0, 9.0, 1.5, 1.0, 2.0, 3.0],
        "gap_p50_nm": [16.0, 32.0, 48.0, 96.0, 22.6, 30.0, 40.0, 50.0],
        "frac_convex": 0.5, "frac_protrusion": 0.5, "gap_bounded_frac": 0.1})
    got = {q.macro: q.text for q in _both_prep_quantities(per_crop)}
    assert got == {
        "LiverChemicalNBothPreps": "3",
        "LiverChemicalAbsHMedianBothPreps": fmt(0.003, "curvature"),
        "LiverChemicalAbsDMedianBothPreps": fmt(2.0, "length"),
        "LiverChemicalGapMedianBothPreps": fmt(32.0, "gap"),
        "LiverHPFNBothPreps": "1",
        "LiverHPFAbsHMedianBothPreps": fmt(0.001, "curvature"),
        "LiverHPFAbsDMedianBothPreps": fmt(1.5, "length"),
        "LiverHPFGapMedianBothPreps": fmt(22.6, "gap")}
