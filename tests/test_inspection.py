"""The study's inspection record adds to its published per-crop rows what the table leaves out."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd
import pytest

from sitegen.inspection import INSPECTION_COLUMNS, with_inspection

ROOT = Path(__file__).resolve().parents[1]
REF = ROOT / "reference" / "ecs-analysis"


@pytest.fixture(scope="module")
def published():
    return pd.read_csv(REF / "results" / "membrane_topology_per_crop.csv", keep_default_na=False)


@pytest.fixture(scope="module")
def records():
    return json.loads((REF / "docs" / "membranes" / "manifest_inspect.json").read_text("utf-8"))


def test_the_record_and_the_table_are_one_run_and_its_statistics_are_added(published, records):
    """Every published crop has a record that agrees with its row on the values both hold
    (patch faces exactly, ecs_frac and bd-clip to the record's three decimals); the added
    columns are the record's values, crop by crop (SPEC section 1.10's cell id, full-cell face
    count, ECS-facing fraction, gap face count and colour range), and the published columns are
    untouched. SPEC's example: the cortex crop whose ECS-facing fraction is 0.42 (crop1033,
    0.419 in the record) has an ecs_frac of 0.048."""
    out = with_inspection(published, records)
    pd.testing.assert_frame_equal(out[published.columns], published)
    by_crop = {r["crop"]: r for r in records}
    assert set(out["crop"]) == set(by_crop)
    for row in out.to_dict("records"):
        r = by_crop[row["crop"]]
        assert row["cell_id"] == r["cell"] and row["n_cells"] == r["n_cells"]
        assert row["total_faces"] == r["total_faces"] and row["gap_faces"] == r["gap_faces"]
        assert row["ecs_facing_frac"] == r["ecs_facing_frac"]
        assert [row["gap_clim_lo_nm"], row["gap_clim_hi_nm"]] == r["gap_clim_nm"]
        assert row["gap_faces"] <= row["patch_faces"] <= row["total_faces"]
    one = out.set_index("crop").loc["crop1033"]
    assert one["ecs_facing_frac"] == 0.419 and round(one["ecs_frac"], 3) == 0.048


def test_a_value_the_row_has_is_kept_and_a_crop_without_a_record_is_left_alone(published,
                                                                                records):
    rows = published.head(3).copy()
    rows["ecs_facing_frac"] = [0.5, None, None]
    out = with_inspection(rows, [r for r in records if r["crop"] != rows["crop"].iloc[2]])
    assert out["ecs_facing_frac"].iloc[0] == 0.5
    assert out["ecs_facing_frac"].iloc[1] == next(
        r["ecs_facing_frac"] for r in records if r["crop"] == rows["crop"].iloc[1])
    assert out[list(INSPECTION_COLUMNS)].iloc[2].isna().all()


def test_a_record_of_another_run_or_without_a_field_is_named(published, records):
    rows = published.head(1)
    crop = rows["crop"].iloc[0]
    record = dict(next(r for r in records if r["crop"] == crop))
    other = {**record, "patch_faces": record["patch_faces"] + 1}
    with pytest.raises(ValueError, match=re.escape(
            f"{crop}: field 'patch_faces': the inspection record has {other['patch_faces']}, "
            "the per-crop table") + ".*not the same run"):
        with_inspection(rows, [other])
    lacking = {k: v for k, v in record.items() if k != "gap_faces"}
    with pytest.raises(ValueError, match=re.escape(
            f"{crop}: field 'gap_faces': the inspection record gives no number for it")):
        with_inspection(rows, [lacking])


@pytest.mark.parametrize("column", ["ecs_frac", "gap_bounded_frac"])
def test_fractions_agree_to_half_a_unit_of_the_records_third_decimal(published, records, column):
    """The record prints fractions to three decimals: a row within 5e-4 of it is the same run
    (4e-4 off is accepted), one beyond is not (6e-4 off raises)."""
    from sitegen.inspection import with_inspection

    rows = published.head(1).copy()
    record = next(r for r in records if r["crop"] == rows["crop"].iloc[0])
    rows[column] = float(record[column]) + 4e-4
    assert with_inspection(rows, [record])["cell_id"].iloc[0] == record["cell"]
    rows[column] = float(record[column]) + 6e-4
    with pytest.raises(ValueError, match=re.escape(f"field {column!r}") + ".*not the same run"):
        with_inspection(rows, [record])


def test_a_record_without_a_shared_field_is_not_checked_on_it(published, records):
    """A shared value only the row holds cannot disagree: the record is used."""
    from sitegen.inspection import with_inspection

    rows = published.head(1)
    record = dict(next(r for r in records if r["crop"] == rows["crop"].iloc[0]))
    del record["gap_bounded_frac"]
    out = with_inspection(rows, [record])
    assert out["ecs_facing_frac"].iloc[0] == record["ecs_facing_frac"]


def test_a_crop_without_a_record_does_not_stop_the_rows_after_it(published, records):
    """A crop the record does not hold gets no inspection statistics; the rows after it do."""
    from sitegen.inspection import with_inspection

    rows = published.head(3)
    first = rows["crop"].iloc[0]
    out = with_inspection(rows, [r for r in records if r["crop"] != first])
    assert out["n_cells"].isna().tolist() == [True, False, False]
    assert out["n_cells"].iloc[2] == next(r["n_cells"] for r in records
                                          if r["crop"] == rows["crop"].iloc[2])
