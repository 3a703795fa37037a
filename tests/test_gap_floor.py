"""The median gaps at the grid's floor, marked one by one: which crops (sitegen.stats), the site's
table cells and note (sitegen.render.views), the paper's cells, column spec and caption
(sitegen.render.paper), on small frames built here. The study-wide checks are in test_site
(test_a_median_gap_at_the_grids_floor_is_marked_in_every_table_of_crops)."""

from __future__ import annotations

import math

import pandas as pd

from sitegen.render import paper
from sitegen.render.views import GAP_FLOOR_MARK, gap_floor_note, gap_floor_voxels, table_view
from sitegen.stats import gap_at_floor, gap_floor_crops, gap_floor_nm


def _per_crop(gaps: dict[str, float]) -> pd.DataFrame:
    n = len(gaps)
    return pd.DataFrame({
        "crop": list(gaps), "tissue": ["Liver"] * n, "prep": ["Chemical"] * n,
        "region_group": [""] * n, "abs_curvature_p50_nm-1": [0.003] * n,
        "abs_deviation_p50_nm": [2.0] * n, "gap_p50_nm": list(gaps.values()),
        "gap_bounded_frac": [0.1] * n, "frac_convex": [0.5] * n, "frac_protrusion": [0.5] * n})


def test_the_floor_is_one_working_voxel_to_a_micro_nanometre():
    """A measured median is the float the analysis computed (16.000000000000004 is 16 nm); the
    next value g can take is sqrt(2) voxels, so 16.1 is not at the floor, nor is a crop without
    a gap; at an 8 nm working voxel the floor is 8 nm."""
    frame = _per_crop({"a": 16.000000000000004, "b": 16.1, "c": math.nan, "d": 16.0, "e": 8.0,
                       "f": 15.99999})
    assert gap_floor_crops(frame, 16.0) == {"a": 16.0, "d": 16.0}
    assert gap_floor_crops(frame, 8.0) == {"e": 8.0}
    counts = gap_at_floor(frame, 16.0)
    assert counts[["n_with_gap", "at_floor"]].values.tolist() == [[5, 2]]
    assert gap_floor_crops(frame.drop(columns="gap_p50_nm"), 16.0) == {}
    assert gap_floor_crops(frame.iloc[:0], 16.0) == {}


def test_a_crop_analysed_at_its_own_coarser_voxel_has_its_smallest_edge_as_its_floor():
    """The least non-zero distance between voxel centres is the finest axis's edge: 16 nm on a
    32 x 16 x 16 grid (one coarse axis), 32 nm on a 32 nm grid, where a median of 16 nm cannot
    occur and 32 nm is the floor. A working_voxel_nm the store cannot read (a published table
    has none; a garbled one) leaves the crop on the configured grid."""
    frame = _per_crop({"a": 16.0, "b": 32.0, "c": 16.0, "d": 32.0, "e": 16.0, "f": 24.0})
    frame["working_voxel_nm"] = ["16,16,16", "16,16,16", "32,16,16", "32,32,32", "n/a",
                                 "24,32,48"]
    assert gap_floor_nm(frame, 16.0).tolist() == [16.0, 16.0, 16.0, 32.0, 16.0, 24.0]
    assert gap_floor_crops(frame, 16.0) == {"a": 16.0, "c": 16.0, "d": 32.0, "e": 16.0,
                                            "f": 24.0}
    assert gap_at_floor(frame, 16.0)["at_floor"].tolist() == [5]
    # The note names the coarse crops with their own floor, the table's one note all of them.
    assert gap_floor_voxels({"a": 16.0}, 16.0) == "16 nm"
    assert gap_floor_voxels({"a": 16.0, "d": 32.0, "f": 24.0, "g": 32.0}, 16.0) == (
        "16 nm; 24 nm for f, analysed at its own coarser voxel; 32 nm for d and g, analysed "
        "at their own coarser voxel")
    assert "one working voxel (16 nm; 32 nm for d, analysed at its own coarser voxel), " in (
        gap_floor_note(gap_floor_voxels({"d": 32.0}, 16.0)))


def _mark(voxel: str = "16") -> dict[str, str]:
    note = gap_floor_note(f"{voxel} nm")
    return {"symbol": GAP_FLOOR_MARK, "words": "at the grid's floor", "title": note, "note": note}


def test_a_marked_cell_keeps_its_number_and_its_note_is_said_once():
    frame = _per_crop({"a": 16.0, "b": 22.6, "d": 16.0})
    marks = {c: {"gap_p50_nm": _mark()} for c in ("a", "d")}
    view = table_view(frame, "per_crop", marks=marks)
    marked = {(row["key"], cell["column"]) for row in view["rows"] for cell in row["cells"]
              if cell["mark"]}
    assert marked == {("a", "gap_p50_nm"), ("d", "gap_p50_nm")}
    texts = {row["key"]: [c["text"] for c in row["cells"] if c["column"] == "gap_p50_nm"]
             for row in view["rows"]}
    assert texts == {"a": ["16.0"], "b": ["22.6"], "d": ["16.0"]}
    assert view["notes"] == [{"symbol": GAP_FLOOR_MARK, "note": gap_floor_note("16 nm")}]
    # A part of the table that holds none of the marked crops says nothing of the mark.
    part = table_view(frame[frame["crop"] == "b"], "per_crop", marks=marks)
    assert part["notes"] == [] and not any(c["mark"] for r in part["rows"] for c in r["cells"])
    # The mark's note quotes the working voxel it was given.
    assert "one working voxel (8 nm)" in gap_floor_note(gap_floor_voxels({}, 8.0))


def test_the_papers_mark_follows_the_number_outside_what_siunitx_aligns():
    """Only the g cell of a floor crop carries the mark, after the number; its S column keeps
    room for it (table-space-text-post), and only where a row has one; the caption's sentence
    quotes the voxel in LaTeX."""
    frame = _per_crop({"a": 16.0, "b": 22.6})
    for floor in ({"a": 16.0}, {}):
        columns = paper._per_crop_columns(frozenset(), floor)
        rows = [[col.cell(r) for col in columns] for _, r in frame.iterrows()]
        g = [i for i, col in enumerate(columns) if col.header.startswith("$g$")]
        assert len(g) == 1
        posts = {(row[0].text, j) for row in rows for j, cell in enumerate(row) if cell.post}
        assert posts == ({("a", g[0])} if floor else set())
        assert [paper._tex_cell(row[g[0]], True) for row in rows] == (
            ["16.0" + paper.GAP_FLOOR_TEX, "22.6"] if floor else ["16.0", "22.6"])
        specs = paper._column_spec(columns, rows).split(" S[")
        reserved = [i for i, spec in enumerate(specs) if "table-space-text-post" in spec]
        assert len(reserved) == bool(floor)
        if floor:
            assert "table-space-text-post={$^{\\ddagger}$}" in specs[reserved[0]]
            assert specs[reserved[0]].startswith("table-format=2.1,")
    assert paper.gap_floor_caption({"a": 8.0}, 8.0) == (
        " $^{\\ddagger}$ marks $g$ at the grid's floor: the crop's median gap is one working "
        "voxel (8\\,nm), the least $g$ reads where membranes do not touch, so it says only that "
        "the membrane comes within one voxel of another cell.")
    # A coarse crop's name is LaTeX-escaped where the caption names it.
    assert "(16\\,nm; 32\\,nm for crop\\_7, analysed at its own coarser voxel)" in (
        paper.gap_floor_caption({"crop_7": 32.0}, 16.0))

