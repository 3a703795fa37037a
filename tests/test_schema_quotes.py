"""The column documentation (sitegen.schema: the tables' tooltips, the CSV downloads' data
dictionary) is static text, so where it quotes a rule of the code or a parameter's default it
must quote the code's own value: each quoted figure is read back from the text here and
compared with the constant or default it names, so that changing one without the other fails."""

from __future__ import annotations

import re

import pytest

from sitegen import schema, stats, suite_stats
from sitegen.analysis import roughness
from sitegen.analysis.params import Params
from sitegen.analysis.suite import SuiteParams


def _doc(table: str | None, column: str) -> str:
    where = schema.PER_CROP_COLUMNS if table is None else (
        schema.TABLE_COLUMNS.get(table) or schema.SUITE_COLUMNS[f"native_{table}"])
    return where[column].meaning


def _figures(text: str, pattern: str) -> list[float]:
    found = [float(x) for x in re.findall(pattern, text)]
    assert found, (pattern, text)
    return found


@pytest.mark.parametrize("table, column, pattern, value", [
    (None, "voxel_nm", r"working_voxel_nm, ([\d.]+) nm by default", Params().working_voxel_nm),
    ("outliers", "group_n", r"at least (\d+)\)", stats.OUTLIER_MIN_N),
    ("effect_sizes", "ci95_lo", r"([\d.]+)% percentile-bootstrap", 100 * stats.CONFIDENCE),
    ("effect_sizes", "score95_lo", r"([\d.]+)% score interval", 100 * stats.CONFIDENCE),
    ("suite_stats_native", "chem_ci_lo", r"([\d.]+)% percentile-bootstrap",
     100 * stats.CONFIDENCE),
    ("suite_stats_native", "direction", r"< ([\d.]+),", suite_stats.NEGLIGIBLE_DELTA),
    ("consilience", "agree", r"below ([\d.]+) in absolute", suite_stats.NEGLIGIBLE_DELTA),
    ("ecs_width", "n_narrow_voxels", r"narrow_width_nm, ([\d.]+) nm by default",
     SuiteParams().narrow_width_nm),
    ("topology", "curvature_abs_median_per_nm", r"\(([\d.]+) nm by default",
     SuiteParams().curvature_face_trim_nm),
    ("topology", "fraction_convex", r"([\d.]+) /nm by default", SuiteParams().flat_curvature_per_nm),
    ("topology", "protrusion_density_per_um2", r"from a ([\d.]+) nm smoothing",
     SuiteParams().protrusion_smoothing_nm),
    ("topology", "protrusion_density_per_um2", r"more than ([\d.]+) nm above",
     SuiteParams().protrusion_amplitude_nm),
    ("topology", "protrusion_density_per_um2", r"within ([\d.]+) nm", SuiteParams().protrusion_radius_nm),
    ("topology", "extrema_area_um2", r"([\d.]+) x the", roughness.TRIM_SCALES),
    ("topology", "extrema_area_um2", r"the ([\d.]+) nm smoothing", SuiteParams().protrusion_smoothing_nm),
])
def test_a_column_doc_quotes_the_codes_own_value(table, column, pattern, value):
    assert _figures(_doc(table, column), pattern) == [pytest.approx(value)]


def test_a_doc_that_quotes_a_configurable_default_says_it_is_the_default():
    """A [suite] or [analysis] value a user can change is quoted as the default it is, not as
    the value of every store."""
    for table, column in ((None, "voxel_nm"), ("ecs_width", "n_narrow_voxels"),
                          ("topology", "protrusion_density_per_um2"),
                          ("topology", "extrema_area_um2")):
        assert "by default" in _doc(table, column), (table, column)
