"""Catalogs: the study's 55 crops, the demo, and a clear error for every bad row."""

from __future__ import annotations

import codecs
import csv
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from sitegen.catalog import PREPS, load_catalog
from sitegen.errors import CatalogError

ROOT = Path(__file__).resolve().parents[1]
HEADER = "crop,dataset,tissue,prep,region_group,anatomy,source\n"
GOOD = "crop1,ds-1,Liver,Chemical,Hepatocyte lateral,Lateral membrane,phantom:sphere?radius_nm=200\n"


def _write(tmp_path, *rows, header=HEADER):
    path = tmp_path / "crops.csv"
    path.write_text(header + "".join(rows))
    return path


def test_study_catalog_counts():
    catalog = load_catalog(ROOT / "content" / "crops_study.csv")
    assert len(catalog) == 55
    # Issue 2's acceptance: Cortex 7/5, Heart 4/4, Kidney 7/6, Liver 12/10 (Chemical / Rapid HPF).
    expected = {"Cortex": (7, 5), "Heart": (4, 4), "Kidney": (7, 6), "Liver": (12, 10)}
    counts = catalog.counts()
    for tissue, (chem, hpf) in expected.items():
        assert counts[(tissue, "Chemical")] == chem
        assert counts[(tissue, "Rapid HPF")] == hpf


def test_study_catalog_agrees_with_the_published_tables():
    """Every crop's tissue, prep, region group and anatomy as the published per-crop table has them
    (an anatomy it leaves blank, crop1116's and crop1141's, as the study's manifest names it), its
    dataset as the study's manifest has it, and its source in the CellMap bucket's layout."""
    ref = ROOT / "reference" / "ecs-analysis"
    with open(ref / "results" / "membrane_topology_per_crop.csv", newline="") as fh:
        published = {r["crop"]: r for r in csv.DictReader(fh)}
    with open(ref / "dataset_crop_manifest.csv", newline="") as fh:
        manifest = {r["crop"]: r for r in csv.DictReader(fh)}
    catalog = load_catalog(ROOT / "content" / "crops_study.csv")
    assert {e.crop for e in catalog} == set(published)
    for e in catalog:
        row = published[e.crop]
        anatomy = row["anatomy"] or manifest[e.crop]["anatomical_region"]
        assert (e.tissue, e.prep, e.region_group, e.anatomy) == (
            row["tissue"], row["prep"], row["region_group"], anatomy)
        assert e.dataset == manifest[e.crop]["dataset"]
        assert e.source == (f"s3://janelia-cosem-datasets/{e.dataset}/{e.dataset}.zarr/recon-1/"
                            f"labels/groundtruth/{e.crop}")


def test_the_study_overview_says_which_crops_of_the_manifest_are_not_here():
    """The study's crops_note ([site], said on the Overview) agrees with the study's data: the
    manifest's count, each crop it leaves out of the analysis, and each crop it marks for
    analysis that the published per-crop table has no row of (the note's words are read
    against the manifest, not the other way round)."""
    from sitegen.config import load_config

    ref = ROOT / "reference" / "ecs-analysis"
    with open(ref / "dataset_crop_manifest.csv", newline="") as fh:
        manifest = list(csv.DictReader(fh))
    with open(ref / "results" / "membrane_topology_per_crop.csv", newline="") as fh:
        published = {r["crop"] for r in csv.DictReader(fh)}
    note = " ".join(load_config(ROOT / "content" / "study.toml").site.crops_note.split())
    left_out = [r["crop"] for r in manifest if r["in_analysis"] != "yes"]
    unreported = [r["crop"] for r in manifest
                  if r["in_analysis"] == "yes" and r["crop"] not in published]
    assert len(manifest) - len(left_out) - len(unreported) == len(published) == 55
    assert f"Its crop manifest lists {len(manifest)}:" in note
    assert left_out == ["crop1113", "crop1114", "crop1115"] and unreported == ["crop1117", "crop1139"]
    assert all(r["label_export_pending"] == "yes" for r in manifest if r["crop"] in left_out)
    assert ("three Cortex Rapid HPF crops (crop1113, crop1114 and crop1115), whose labels were "
            "still to be exported") in note
    assert ("two more that it marks for analysis (crop1117 and crop1139, also Cortex Rapid "
            "HPF) have no row in the published results") in note
    assert {(r["tissue"], r["prep"]) for r in manifest
            if r["crop"] in left_out + unreported} == {("Cortex", "Rapid HPF")}
    # The published crops whose labels the manifest still marks as to be exported, by number
    # (a run of consecutive numbers written "a to b").
    pending = sorted(int(r["crop"][4:]) for r in manifest
                     if r["crop"] in published and r["label_export_pending"] == "yes")
    runs: list[list[int]] = []
    for n in pending:
        if runs and n == runs[-1][-1] + 1:
            runs[-1].append(n)
        else:
            runs.append([n])
    named = [name for r in runs
             for name in ([f"crop{r[0]} to crop{r[-1]}"] if len(r) > 2 else [f"crop{n}" for n in r])]
    listed = ", ".join(named[:-1]) + " and " + named[-1]
    assert (f"The manifest marks the labels of {len(pending)} of the crops here as still to be "
            f"exported too ({listed}):") in note, listed
    # And the two crops labelled from the manifest, where the published table has no anatomy.
    with open(ref / "results" / "membrane_topology_per_crop.csv", newline="") as fh:
        blank = sorted(r["crop"] for r in csv.DictReader(fh) if not r["anatomy"].strip())
    assert blank == ["crop1116", "crop1141"]
    assert ("Two crops whose anatomy the published table leaves blank (crop1116 and crop1141) "
            "are labelled from the manifest.") in note
    # The manifest's voxel_size against the native voxel of the published tables: twice it for
    # the crops the note names, and the published voxel counts fit the finer voxel (the crop's
    # extent from the inspection record, its 16 nm shape), a count 8 times too large for the
    # manifest's.
    import json

    with open(ref / "results" / "native_volume_fraction.csv", newline="") as fh:
        native = {r["crop"]: r for r in csv.DictReader(fh)}
    extent = {r["crop"]: [n * r["voxel_nm"] for n in r["crop_shape_vox"]] for r in json.loads(
        (ref / "docs" / "membranes" / "manifest_inspect.json").read_text())}
    twice = []
    for r in manifest:
        if r["crop"] not in published:
            continue
        voxel, listed = float(native[r["crop"]]["native_voxel_nm"]), float(r["voxel_size"][:-2])
        assert r["voxel_size"].endswith("nm") and listed in (voxel, 2 * voxel), r["crop"]
        counted = float(native[r["crop"]]["total_voxels"])
        assert 0.9 < counted / np.prod([e / voxel for e in extent[r["crop"]]]) < 1.1, r["crop"]
        if listed != voxel:
            twice.append((r["tissue"], r["prep"], voxel, listed))
    # Per tissue, against its published Chemical crops: every one of Cortex and Kidney, and 7
    # of the 12 of Liver (the other 5 are labelled at 8 nm, as the manifest lists them).
    chemical = Counter(r["tissue"] for r in manifest
                       if r["crop"] in published and r["prep"] == "Chemical")
    assert Counter(t[0] for t in twice) == {"Cortex": chemical["Cortex"],
                                            "Kidney": chemical["Kidney"], "Liver": 7}
    assert chemical["Liver"] == 12 and {t[1] for t in twice} == {"Chemical"}
    assert len(twice) == 21
    assert {t[2:] for t in twice} == {(2.0, 4.0), (4.0, 8.0)}
    assert native["crop1034"]["total_voxels"] == str(400 ** 3) and extent["crop1034"] == [800.0] * 3
    assert ("For 21 Chemical crops, all of Cortex's and Kidney's and 7 of Liver's 12, the "
            "manifest's voxel size is twice the voxel of their labels (4 nm for labels at 2 nm, 8 nm for labels at 4 nm): "
            "the study's published voxel counts are those of the finer voxel (crop1034, 800 nm on "
            "a side, has 400³ of them), so the sizes quoted here are the labels'.") in note


def test_demo_catalog_covers_every_tissue_and_prep():
    catalog = load_catalog(ROOT / "content" / "crops_demo.csv")
    pairs = set(catalog.counts())
    assert pairs == {(t, p) for t in ("Cortex", "Heart", "Kidney", "Liver") for p in PREPS}
    assert all(e.is_phantom for e in catalog)


def test_a_catalog_may_name_the_cell_of_a_crop(tmp_path):
    """The optional column cell_id names the cell to analyse (SPEC step 1); empty, the usual
    choice. The id as written is kept whole, up to the largest a label may hold."""
    header = HEADER.rstrip("\n") + ",cell_id\n"
    row = GOOD.rstrip("\n")
    path = _write(tmp_path, row + ",\n", row.replace("crop1", "crop2") + ", 7 \n",
                  row.replace("crop1", "crop3") + f",{2**63 - 1}\n", header=header)
    catalog = load_catalog(path)
    assert [e.cell_id for e in catalog] == [None, 7, 2**63 - 1]
    assert load_catalog(_write(tmp_path, GOOD)).entries[0].cell_id is None   # no such column


@pytest.mark.parametrize("value", ["0", "-3", "1.5", "7a", "1e3", str(2**63), "\u0663"])
def test_a_cell_id_that_is_not_one_names_the_row_and_the_field(tmp_path, value):
    header = HEADER.rstrip("\n") + ",cell_id\n"
    path = _write(tmp_path, GOOD.rstrip("\n") + f",{value}\n", header=header)
    with pytest.raises(CatalogError, match=re.escape(
            f"{path}: row 2 (crop1): field 'cell_id' {value!r} is not a cell id: a positive "
            "whole number below 2^63")):
        load_catalog(path)


def test_unknown_prep(tmp_path):
    """A prep of another case or spacing is named with the one it may be, and so is a word of
    one ('HPF', as the site shortens 'Rapid HPF'); another word is not ('Rapid' could be no
    other, but 'Frozen' is none)."""
    path = _write(tmp_path, GOOD, "crop2,ds-1,Liver,chemical,,x,phantom:sphere\n",
                  "crop3,ds-1,Liver,rapid  hpf,,x,phantom:sphere\n",
                  "crop4,ds-1,Liver,Frozen,,x,phantom:sphere\n",
                  "crop5,ds-1,Liver,HPF,,x,phantom:sphere\n")
    with pytest.raises(CatalogError) as info:
        load_catalog(path)
    known = "(expected one of 'Chemical', 'Rapid HPF'"
    assert str(info.value).splitlines() == [
        f"{path}: row 3 (crop2): field 'prep' has unknown prep 'chemical' {known}; did you mean "
        "'Chemical'?)",
        f"{path}: row 4 (crop3): field 'prep' has unknown prep 'rapid  hpf' {known}; did you "
        "mean 'Rapid HPF'?)",
        f"{path}: row 5 (crop4): field 'prep' has unknown prep 'Frozen' {known})",
        f"{path}: row 6 (crop5): field 'prep' has unknown prep 'HPF' {known}; did you mean "
        "'Rapid HPF'?)"]


def test_a_row_names_every_bad_field_in_one_line(tmp_path):
    """A row with several bad fields names them all at once (an empty dataset and no source
    took two runs to find), in the order of the columns."""
    path = _write(tmp_path, GOOD, "crop2,,Liver,Chem,,an,\n")
    with pytest.raises(CatalogError) as info:
        load_catalog(path)
    assert str(info.value) == (
        f"{path}: row 3 (crop2): field 'dataset' is empty; field 'prep' has unknown prep 'Chem' "
        "(expected one of 'Chemical', 'Rapid HPF'); field 'source' is missing (a crop URL, path "
        "or phantom recipe)")


def test_rows_are_numbered_as_a_spreadsheet_shows_them_blank_lines_included(tmp_path):
    """A blank line is a row of the spreadsheet, and a quoted field holding a line break is one
    row: the bad row below, after a blank row and a row of two lines, is row 5."""
    path = _write(tmp_path, GOOD, "\n", 'crop2,ds-1,Liver,Chemical,,"two\nlines",phantom:sphere\n',
                  "crop3,ds-1,Liver,chemical,,x,phantom:sphere\n")
    with pytest.raises(CatalogError, match=re.escape(f"{path}: row 5 (crop3): field 'prep'")):
        load_catalog(path)
    path = _write(tmp_path, GOOD, "\n", "\n")
    assert [e.crop for e in load_catalog(path)] == ["crop1"]


def test_a_quote_never_closed_is_named_with_the_lines_it_swallowed(tmp_path):
    """A field whose opening quote is never closed takes in every line after it, rows and all:
    the error says so, with the lines, where it said the row had too few fields and never named
    the two rows it had swallowed. A quoted line break in a note stays one row (above)."""
    path = _write(tmp_path, 'crop1,ds-1,Liver,Chemical,,"Lateral,phantom:sphere\n',
                  GOOD.replace("crop1", "crop2"), GOOD.replace("crop1", "crop3"))
    with pytest.raises(CatalogError) as err:
        load_catalog(path)
    assert str(err.value) == (
        f"{path}: row 2: the quote that opens field 'anatomy' is never closed where it should "
        "be: it runs on over line(s) 3-4, which read as rows of their own; close it (a quote "
        'inside a quoted field is written twice, "")')
    # Closed, the three rows read.
    path = _write(tmp_path, 'crop1,ds-1,Liver,Chemical,,"Lateral",phantom:sphere\n',
                  GOOD.replace("crop1", "crop2"), GOOD.replace("crop1", "crop3"))
    assert [e.crop for e in load_catalog(path)] == ["crop1", "crop2", "crop3"]


def test_a_row_with_more_fields_than_columns_names_the_crop_and_the_extra(tmp_path):
    path = _write(tmp_path, GOOD, "crop2,ds-1,Liver,Chemical,,Bile canaliculus, lateral,"
                                  "phantom:sphere\n")
    with pytest.raises(CatalogError, match=re.escape(
            f"{path}: row 3 (crop2): more fields than the header has columns (8 for 7; the "
            "extra: 'phantom:sphere'); a field holding a comma must be quoted")):
        load_catalog(path)


def test_a_row_with_more_fields_and_no_crop_name_says_so(tmp_path):
    path = _write(tmp_path, ",ds-1,Liver,Chemical,,x,phantom:sphere,extra\n")
    with pytest.raises(CatalogError, match=re.escape(
            f"{path}: row 2 (no crop name): more fields than the header has columns (8 for 7; "
            "the extra: 'extra')")):
        load_catalog(path)


def test_a_row_cut_short_says_so_and_which_fields_it_lacks(tmp_path):
    """A row of 3 fields under a header of 7 is named for its length: it once read "field
    'prep' has unknown prep ''", of a field the row never had. A row that lacks only fields
    that may be empty (its last, anatomy and source here are not) reads as before."""
    path = _write(tmp_path, "crop2,ds-1,Liver\n")
    with pytest.raises(CatalogError, match="^" + re.escape(
            f"{path}: row 2 (crop2): 3 field(s) for the header's 7 columns: none for prep, "
            "region_group, anatomy, source (an empty field still needs its comma)") + "$"):
        load_catalog(path)
    header = "crop,dataset,tissue,prep,source,region_group,anatomy\n"
    path = tmp_path / "short.csv"
    path.write_text(header + "crop2,ds-1,Liver,Chemical,phantom:sphere\n", encoding="utf-8")
    (entry,) = load_catalog(path)
    assert (entry.crop, entry.region_group, entry.anatomy) == ("crop2", "", "")
    # A short row with an error of a field it has is named for that error.
    path.write_text(header + "crop1,ds-1,Liver,Chemcal,phantom:sphere\n", encoding="utf-8")
    with pytest.raises(CatalogError, match="field 'prep' has unknown prep 'Chemcal'"):
        load_catalog(path)


def test_missing_source(tmp_path):
    path = _write(tmp_path, "crop7,ds-1,Heart,Rapid HPF,,x,\n")
    with pytest.raises(CatalogError, match=r"row 2 \(crop7\): field 'source' is missing"):
        load_catalog(path)


@pytest.mark.parametrize("source", ["ftp://host/ds.zarr/crop7", "gs://bucket/crop7"])
def test_a_source_of_a_scheme_the_reader_cannot_open_is_refused_with_the_catalog(tmp_path, source):
    """It used to pass the catalog and fail crop by crop once the analysis had begun."""
    path = _write(tmp_path, f"crop7,ds-1,Heart,Rapid HPF,,x,{source}\n")
    scheme = source.split(":", 1)[0]
    with pytest.raises(CatalogError, match=rf"row 2 \(crop7\): field 'source' has unsupported URL "
                                           rf"scheme '{scheme}'"):
        load_catalog(path)


@pytest.mark.parametrize("source", ["data/crop7", "/abs/crop7", "file:///abs/crop7",
                                    "http://127.0.0.1:9/crop7", "HTTPS://x/crop7", "s3://b/crop7"])
def test_every_source_the_reader_opens_passes_the_catalog(tmp_path, source):
    path = _write(tmp_path, f"crop7,ds-1,Heart,Rapid HPF,,x,{source}\n")
    assert [e.source for e in load_catalog(path)] == [source]


@pytest.mark.parametrize("source", ["C:\\data\\ds.zarr\\crop7", "C:/data/ds.zarr/crop7",
                                    "d:/data/crop7"])
def test_a_windows_drive_path_passes_the_catalog(tmp_path, source):
    # Windows takes either separator; the forward-slash form was refused as URL scheme 'c'.
    from sitegen.io import local_path

    path = _write(tmp_path, f"crop7,ds-1,Heart,Rapid HPF,,x,{source}\n")
    assert [e.source for e in load_catalog(path)] == [source]
    assert local_path(source) == Path(source)


def test_duplicate_crop_id(tmp_path):
    path = _write(tmp_path, GOOD, GOOD.replace("Chemical", "Rapid HPF"))
    with pytest.raises(CatalogError, match=r"row 3 \(crop1\): duplicate crop id 'crop1' "
                                           r"\(first on row 2\)"):
        load_catalog(path)


def test_crop_ids_that_differ_only_in_case_are_refused(tmp_path):
    """'Crop1' beside 'crop1' names the same results folder and page on macOS and Windows."""
    path = _write(tmp_path, GOOD, GOOD.replace("crop1,", "Crop1,").replace("Chemical", "Rapid HPF"))
    with pytest.raises(CatalogError, match=re.escape(
            "row 3 (Crop1): crop id 'Crop1' differs from 'crop1' (row 2) only in case: on a file "
            "system that ignores case the two would share one results folder and one page")):
        load_catalog(path)


@pytest.mark.parametrize("name", ["../crop1", "crop/1", "crop 1", ".hidden", "crop1\\x"])
def test_unsafe_crop_name(tmp_path, name):
    path = _write(tmp_path, f'"{name}",ds-1,Liver,Chemical,,x,phantom:sphere\n')
    with pytest.raises(CatalogError, match=r"row 2 .*field 'crop' .* is not a safe name"):
        load_catalog(path)


def test_unsafe_dataset_name(tmp_path):
    path = _write(tmp_path, "crop1,../../etc,Liver,Chemical,,x,phantom:sphere\n")
    with pytest.raises(CatalogError, match=r"row 2 \(crop1\): field 'dataset' '../../etc' is not a "
                                           r"safe name"):
        load_catalog(path)


def test_missing_column(tmp_path):
    path = _write(tmp_path, "crop1,ds,Liver,Chemical,,x\n",
                  header="crop,dataset,tissue,prep,region_group,anatomy\n")
    with pytest.raises(CatalogError, match=r"missing column\(s\) source in the header row"):
        load_catalog(path)


@pytest.mark.parametrize("content", [b"", b"\n\n", codecs.BOM_UTF8, b"  \r\n"])
def test_an_empty_catalog_is_called_empty(tmp_path, content):
    """A file of nothing (or of blank lines) said its header missed all seven columns."""
    path = tmp_path / "crops.csv"
    path.write_bytes(content)
    with pytest.raises(CatalogError) as info:
        load_catalog(path)
    assert str(info.value) == (f"{path}: the file is empty; a catalog starts with the header "
                               "row crop,dataset,tissue,prep,region_group,anatomy,source and "
                               "lists one crop per row under it")


def test_a_catalog_of_another_separator_is_named_so(tmp_path):
    path = tmp_path / "semicolons.csv"
    path.write_text("crop;dataset;tissue;prep;region_group;anatomy;source\n"
                    "crop1;ds;Liver;Chemical;;x;phantom:sphere\n", encoding="utf-8")
    with pytest.raises(CatalogError, match=r"in the header row \(the header row is separated by "
                                           r"semicolons; a catalog is comma-separated\)$"):
        load_catalog(path)
    path.write_text("crop\tdataset\ttissue\tprep\tregion_group\tanatomy\tsource\n", encoding="utf-8")
    with pytest.raises(CatalogError, match=r"separated by tabs; a catalog is comma-separated\)$"):
        load_catalog(path)
    # A comma-separated header that lacks a column is told so plainly, though a header name or a
    # row holds a semicolon.
    path.write_text("crop,dataset,tissue,prep,region_group,anatomy;notes\n"
                    "crop1,ds;x,Liver,Chemical,,a;b\n", encoding="utf-8")
    with pytest.raises(CatalogError, match=r"missing column\(s\) anatomy, source in the header "
                                           r"row \('anatomy;notes' may be 'anatomy' misspelt or renamed: "):
        load_catalog(path)


_HINT_TAIL = (" misspelt or renamed: column names are exact, lower case and without spaces; a "
              "column of another name is kept as an extra)")


@pytest.mark.parametrize("header,row,said", [
    # Like a missing one in spelling or case: named with it.
    ("crop,dataset,tissue,prep,region,anatomy,Source,notes", "crop1,ds,Liver,Chemical,,x,"
     "phantom:sphere,n", "region_group, source in the header row ('region' may be "
     "'region_group' and 'Source' may be 'source'" + _HINT_TAIL),
    # Far from 'prep' in spelling, but a usual name for it: named too.
    ("crop,dataset,tissue,preparation,region_group,anatomy,URL", "crop1,ds,Liver,Chemical,,x,"
     "phantom:sphere", "prep, source in the header row ('preparation' may be 'prep' and 'URL' "
     "may be 'source'" + _HINT_TAIL),
    # A column like none of them (an extra): no hint.
    ("crop,dataset,tissue,prep,anatomy,source,notes", "crop1,ds,Liver,Chemical,x,"
     "phantom:sphere,n", "region_group in the header row"),
])
def test_a_misspelt_column_is_named_beside_the_one_it_may_be(tmp_path, header, row, said):
    """A header column that resembles a missing one ('region' for region_group, 'Source' for
    source), or goes by a usual other name of it ('preparation'), is named with it; a column
    like none of them (an extra) is not."""
    path = _write(tmp_path, row + "\n", header=header + "\n")
    with pytest.raises(CatalogError) as info:
        load_catalog(path)
    assert str(info.value) == f"{path}: missing column(s) {said}"


def test_bad_phantom_recipe(tmp_path):
    path = _write(tmp_path, "crop1,ds-1,Liver,Chemical,,x,phantom:sphere?radius=3\n")
    with pytest.raises(CatalogError, match=r"row 2 \(crop1\): field 'source': phantom recipe "
                                           r"'sphere' has no parameter 'radius'"):
        load_catalog(path)
    path = _write(tmp_path, "crop1,ds-1,Liver,Chemical,,x,phantom:cube\n")
    with pytest.raises(CatalogError, match=r"unknown phantom recipe 'cube'"):
        load_catalog(path)
    path = _write(tmp_path, "crop1,ds-1,Liver,Chemical,,x,phantom:sphere?radius_nm=big\n")
    with pytest.raises(CatalogError, match=r"parameter 'radius_nm' has a bad value 'big'"):
        load_catalog(path)


@pytest.mark.parametrize("query,message", [
    ("voxel_nm=-8", "voxel_nm must be positive, got -8"),
    ("radius_nm=0", "radius_nm must be positive, got 0"),
])
def test_a_phantom_size_that_is_not_positive_is_refused_with_the_catalog(tmp_path, query, message):
    path = _write(tmp_path, f"crop1,ds-1,Liver,Chemical,,x,phantom:sphere?{query}\n")
    with pytest.raises(CatalogError, match=rf"row 2 \(crop1\): field 'source': phantom recipe "
                                           rf"'sphere': {message}"):
        load_catalog(path)
    path = _write(tmp_path, "crop1,ds-1,Liver,Chemical,,x,phantom:packed_cells?n_cells=0\n")
    with pytest.raises(CatalogError, match=r"n_cells must be at least 1, got 0"):
        load_catalog(path)
    # A signed offset stays free: a ball pressed into its neighbour has contact_nm < 0.
    load_catalog(_write(tmp_path, "crop1,ds-1,Liver,Chemical,,x,"
                                  "phantom:sphere_contact?contact_nm=-240\n"))


@pytest.mark.parametrize("query,message", [
    ("packed_cells?n_cells=1", r"'packed_cells': n_cells must be >= 2, got 1"),
    ("microvilli?radius_nm=60&length_nm=40",
     r"'microvilli': length_nm \(40\) must be at least radius_nm \(60\)"),
    ("sphere_contact?radius_nm=300&contact_nm=300",
     r"'sphere_contact': contact_nm \(300\) must lie strictly within \+-radius_nm \(300\)"),
    ("wavy_slab?amplitude_nm=250", r"'wavy_slab': amplitude_nm \(250\) must be > 0 and below "
                                   r"thickness_nm \(240\)"),
    ("wavy_slab?wavelength_nm=0", r"'wavy_slab': wavelength_nm must be positive, got 0.0"),
    ("dome?height_nm=0", r"'dome': height_nm must be positive, got 0.0"),
    # A crop of 64 voxels a plane, but a width for each of 10^10 pairs of cells (80 GB).
    ("packed_cells?n_cells=100000&size_nm=64", r"'packed_cells': n_cells = 100000 is too many "
                                               r"for planes of 64 voxels"),
    # No rule names an infinite size; the dry run's own failure still names recipe and values.
    ("sphere?radius_nm=inf", r"'sphere' cannot make a crop from radius_nm=inf "
                             r"\(OverflowError: cannot convert float infinity to integer\)"),
    # 40,000 voxels a side: had it been built, 6.4e13 voxels, far past this machine's memory.
    ("packed_cells?size_nm=160000&voxel_nm=4", r"'packed_cells': the crop would be 40000 x 40000 "
                                               r"x 40000 voxels \(64,000,000,000,000\) at "
                                               r"voxel_nm 4x4x4: more than the 1,073,741,824"),
])
def test_a_phantom_recipe_s_own_rules_are_checked_when_the_catalog_is_read(tmp_path, query,
                                                                          message):
    """A rule that ties two of a recipe's values together, or a crop too large to hold, used to
    fail the crop only when a build reached it; the catalog now refuses the row, naming it, and
    without building the crop (the recipe runs only as far as its crop's shape)."""
    path = _write(tmp_path, f"crop1,ds-1,Liver,Chemical,,x,phantom:{query}\n")
    with pytest.raises(CatalogError, match=rf"row 2 \(crop1\): field 'source': phantom recipe "
                                           rf"{message}"):
        load_catalog(path)


def test_no_recipe_allocates_its_crop_before_it_asks_its_shape():
    """The catalog's dry run stops each recipe where it asks its crop's shape: a recipe that
    allocated a grid before that point would build it (in part) for every catalog read. Every
    recipe's default crop holds at least 300,000 voxels, so even a boolean grid of it would take
    more than the 64 KiB the dry run may use here."""
    import math
    import tracemalloc

    from sitegen.phantoms.base import RECIPES, check_params

    assert len(RECIPES) >= 13
    for name in sorted(RECIPES):
        tracemalloc.start()
        try:
            shape = check_params(name, {})
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert math.prod(shape) >= 300_000, name
        assert peak < 2**16, (name, peak)


def test_the_largest_phantom_allowed_is_read_as_a_catalog_row_and_not_built(tmp_path):
    """1024^3 voxels is the limit itself: the row is accepted, and reading the catalog does not
    build the crop (that would take 5 GiB and minutes, where the check takes microseconds)."""
    import tracemalloc

    from sitegen.phantoms.base import MAX_VOXELS, check_params

    assert check_params("packed_cells", {"size_nm": 4096.0, "voxel_nm": 4.0}) == (1024,) * 3
    assert 1024**3 == MAX_VOXELS
    path = _write(tmp_path, "crop1,ds-1,Liver,Chemical,,x,"
                            "phantom:packed_cells?size_nm=4096&voxel_nm=4\n")
    tracemalloc.start()  # numpy reports its arrays to tracemalloc
    try:
        load_catalog(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 2**24, f"reading the catalog allocated {peak} bytes at its peak"
    with pytest.raises(CatalogError, match="1024 x 1024 x 1025 voxels"):
        load_catalog(_write(tmp_path, "crop1,ds-1,Liver,Chemical,,x,"
                                      '"phantom:packed_cells?size_nm=4096,4096,4100&voxel_nm=4"'
                                      "\n"))


def test_a_phantom_source_may_give_one_size_per_axis(tmp_path):
    """'voxel_nm=8x4x4' (anisotropic voxels) and 'size_nm=z,y,x' (a box, in a quoted CSV field)
    are what the recipes take; the crop written from such a source reads back with those
    voxels."""
    from sitegen.io import open_crop
    from sitegen.phantoms.layout import materialize

    source = "phantom:packed_cells?n_cells=3&size_nm=256,320,384&voxel_nm=8x4x4&seed=2"
    catalog = load_catalog(_write(tmp_path, f'crop1,ds-1,Liver,Chemical,,x,"{source}"\n'))
    path = materialize(catalog.entries[0].source, tmp_path / "cache", dataset="ds-1", crop="crop1")
    crop = open_crop(str(path))
    assert crop.voxel_size_nm == (8.0, 4.0, 4.0)
    assert crop.shape == (32, 80, 96)
    bad = _write(tmp_path, "crop1,ds-1,Liver,Chemical,,x,phantom:sphere?voxel_nm=8x0x4\n")
    with pytest.raises(CatalogError, match=r"'sphere': voxel_nm must be positive, got 0"):
        load_catalog(bad)
    bad = _write(tmp_path, "crop1,ds-1,Liver,Chemical,,x,phantom:sphere?voxel_nm=8x4\n")
    with pytest.raises(CatalogError, match=r"parameter 'voxel_nm' has a bad value '8x4'"):
        load_catalog(bad)


def test_a_bad_writer_option_is_a_catalog_error(tmp_path):
    path = _write(tmp_path, "crop1,ds-1,Liver,Chemical,,x,phantom:sphere?zarr_format=x\n")
    with pytest.raises(CatalogError, match=r"row 2 \(crop1\): field 'source': .*zarr_format must "
                                           r"be 2 or 3, got 'x'"):
        load_catalog(path)


def test_a_catalog_that_is_not_utf8_names_its_line(tmp_path):
    path = tmp_path / "crops.csv"
    path.write_bytes((HEADER + GOOD + "crop2,ds-1,C\xf6rtex,Chemical,,x,phantom:sphere\n")
                     .encode("latin-1"))
    with pytest.raises(CatalogError, match=r"line 3 is not UTF-8 text .*save the catalog as UTF-8"):
        load_catalog(path)


def test_a_doubled_header_column_is_refused(tmp_path):
    # The csv module would keep the last of two 'crop' columns silently.
    path = _write(tmp_path, "crop1,ds-1,Liver,Chemical,,x,phantom:sphere,y\n",
                  header="crop,dataset,tissue,prep,region_group,anatomy,source,crop\n")
    with pytest.raises(CatalogError, match=r"column\(s\) crop appear more than once"):
        load_catalog(path)


def test_a_quoted_line_break_stays_in_its_field(tmp_path):
    path = _write(tmp_path, 'crop1,ds-1,Liver,Chemical,,"two\nlines",phantom:sphere\n',
                  GOOD.replace('crop1', 'crop2'))
    catalog = load_catalog(path)
    assert catalog["crop1"].anatomy == "two\nlines"


def test_relative_source_resolves_against_the_catalog(tmp_path):
    path = _write(tmp_path, "crop1,ds-1,Liver,Chemical,,x,data/ds-1/crop1\n")
    catalog = load_catalog(path)
    assert catalog.resolve_source(catalog["crop1"]) == str((tmp_path / "data/ds-1/crop1").resolve())


def test_text_fields_are_kept_verbatim(tmp_path):
    path = _write(tmp_path, 'crop1,ds-1,Liver,Chemical,A & B,"<script>x</script> ""q"" 5%",'
                            "phantom:sphere\n")
    entry = load_catalog(path)["crop1"]
    assert entry.anatomy == '<script>x</script> "q" 5%'
    assert entry.region_group == "A & B"


def test_a_source_in_another_dataset_than_its_row_names_is_reported(tmp_path):
    """The dataset field names the crop's dataset on the site, and for a crop of the bucket it
    decides the Neuroglancer link's EM; a source path in another CellMap dataset or crop folder
    (a copy-and-paste slip) is reported, rows that agree are not, and every row of the study's
    catalog agrees."""
    from sitegen.catalog import dataset_mismatches

    gt = "recon-1/labels/groundtruth"
    bucket = "s3://janelia-cosem-datasets"
    path = _write(tmp_path, f"crop1,jrc_a-1,Liver,Chemical,,x,s3://b/jrc_a-1/jrc_a-1.zarr/{gt}/crop1\n"
                            f"crop2,jrc_a-1,Liver,Chemical,,x,/data/jrc_b-2/jrc_b-2.zarr/{gt}/crop7/\n"
                            "crop3,jrc_a-1,Liver,Chemical,,x,phantom:sphere\n"
                            f"crop4,jrc_a-1,Liver,Chemical,,x,{bucket}/jrc_b-2/jrc_b-2.zarr/{gt}/crop4\n"
                            f"liver_chem_1,jrc_a-1,Liver,Chemical,,x,/d/jrc_a-1/jrc_a-1.zarr/{gt}/crop9\n")
    # Only a crop of the bucket has an EM layer in its link; the crop's own folder is checked
    # against its name as well, where the name is a CellMap crop id (crop<N>): one of the
    # project's own form names the folder's crop its own way, and is not reported.
    assert dataset_mismatches(load_catalog(path)) == [
        "row 3 (crop2): field 'dataset' is 'jrc_a-1' but its source lies in the dataset "
        "'jrc_b-2'; the site and the tables name the dataset the field names",
        "row 3 (crop2): its source is the crop folder 'crop7'; the site and the tables name it "
        "'crop2'",
        "row 5 (crop4): field 'dataset' is 'jrc_a-1' but its source lies in the dataset "
        "'jrc_b-2'; the Neuroglancer link shows the EM of the dataset the field names"]
    study = load_catalog(Path(__file__).resolve().parents[1] / "content" / "crops_study.csv")
    assert len(study) == 55 and dataset_mismatches(study) == []
    # A URL's path may be percent-encoded: 'jrc%5Fa-1' is the dataset 'jrc_a-1', not another.
    path = _write(tmp_path, f"crop1,jrc_a-1,Liver,Chemical,,x,file:///d/jrc%5Fa-1/jrc%5Fa-1.zarr/{gt}/crop1\n"
                            f"crop2,jrc_a-1,Liver,Chemical,,x,http://127.0.0.1/jrc%5Fb-2/jrc%5Fb-2.zarr/{gt}/crop2\n"
                            f"crop3,jrc_a-1,Liver,Chemical,,x,http://127.0.0.1/jrc_a-1/jrc_a-1.zarr/{gt}/crop%33\n")
    assert dataset_mismatches(load_catalog(path)) == [
        "row 3 (crop2): field 'dataset' is 'jrc_a-1' but its source lies in the dataset "
        "'jrc_b-2'; the site and the tables name the dataset the field names"]


def test_rows_that_read_the_same_data_are_named(tmp_path):
    """A crop listed twice under two names (a relative path, the same folder as an absolute
    path and as a file:// URL, or one phantom recipe twice) would be analysed and counted twice:
    each later row is named with the first; distinct sources and the shipped catalogs give none."""
    from sitegen.catalog import shared_sources

    folder = tmp_path / "data" / "ds.zarr" / "recon-1" / "labels" / "groundtruth" / "crop1"
    path = _write(tmp_path,
                  "crop1,ds,Liver,Chemical,,a,data/ds.zarr/recon-1/labels/groundtruth/crop1\n",
                  f"crop2,ds,Liver,Chemical,,a,{folder}/\n",
                  f"crop3,ds,Liver,Chemical,,a,{folder.as_uri()}\n",
                  "crop4,ds,Liver,Chemical,,a,data/ds.zarr/recon-1/labels/groundtruth/crop4\n",
                  "crop5,ph-1,Liver,Chemical,,a,phantom:sphere?radius_nm=96\n",
                  "crop6,ph-1,Liver,Chemical,,a,phantom:sphere?radius_nm=96\n",
                  "crop7,ph-1,Liver,Chemical,,a,phantom:sphere?radius_nm=97\n")
    lines = shared_sources(load_catalog(path))
    assert lines == [
        f"row 3 (crop2) reads the same data as crop1 ({folder}); both are analysed and counted "
        "as crops of their own",
        f"row 4 (crop3) reads the same data as crop1 ({folder}); both are analysed and counted "
        "as crops of their own",
        "row 7 (crop6) reads the same data as crop5 (phantom:sphere?radius_nm=96); both are "
        "analysed and counted as crops of their own"]
    for shipped in ("crops_demo.csv", "crops_study.csv"):
        assert shared_sources(load_catalog(ROOT / "content" / shipped)) == []


def test_a_file_url_with_a_host_is_refused_and_a_home_path_is_expanded(tmp_path, monkeypatch):
    # file://../data/crop7 reads '..' as a host and looked in /data/crop7.
    path = _write(tmp_path, "crop7,ds-1,Heart,Rapid HPF,,x,file://../data/crop7\n")
    with pytest.raises(CatalogError, match=re.escape(
            "row 2 (crop7): field 'source' 'file://../data/crop7' names the host '..': a file:// "
            "URL holds an absolute path (file:///path/to/crop, three slashes)")):
        load_catalog(path)
    for fine in ("file:///data/crop7", "file://localhost/data/crop7"):
        assert load_catalog(_write(tmp_path, f"crop7,ds-1,Heart,Rapid HPF,,x,{fine}\n"))
    # A CSV is no shell: ~ is the user's home, not a folder named ~ beside the catalog.
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    catalog = load_catalog(_write(tmp_path, "crop7,ds-1,Heart,Rapid HPF,,x,~/data/crop7\n"))
    assert catalog.resolve_source(next(iter(catalog))) == str(tmp_path / "home" / "data" / "crop7")


def test_only_the_users_own_home_is_expanded(tmp_path, monkeypatch):
    """~name is no home of the user's: a folder '~backup' beside the catalog stays one (expanding
    it raised RuntimeError for a user who does not exist, and the build ended in a traceback),
    and without a home to expand to, ~/x is left as written."""
    path = _write(tmp_path, "crop7,ds-1,Heart,Rapid HPF,,x,~nosuchuser_xyz/data/crop7\n")
    catalog = load_catalog(path)
    assert catalog.resolve_source(next(iter(catalog))) == str(
        (tmp_path / "~nosuchuser_xyz" / "data" / "crop7").resolve())
    monkeypatch.setattr(Path, "expanduser", lambda self: (_ for _ in ()).throw(
        RuntimeError("Could not determine home directory.")))
    catalog = load_catalog(_write(tmp_path, "crop7,ds-1,Heart,Rapid HPF,,x,~/data/crop7\n"))
    assert catalog.resolve_source(next(iter(catalog))) == str((tmp_path / "~" / "data" / "crop7").resolve())


def test_every_bad_row_is_named_in_one_error(tmp_path):
    """Five bad rows took five runs to mend, one error each: every bad row is named at once,
    a line each, in the catalog's order (as the configuration names all its mistakes); one
    bad row reads as before. Past twenty, the rest are counted."""
    bad = ["crop2,ds-1,Liver,chemical,,x,phantom:sphere\n",       # prep
           "crop3,ds-1,Liver\n",                                   # cut short
           "crop1,ds-1,Liver,Chemical,,x,phantom:sphere\n",       # a repeated id
           "crop 4!,ds-1,Liver,Chemical,,x,phantom:sphere\n"]     # an unsafe name
    path = _write(tmp_path, GOOD, *bad)
    with pytest.raises(CatalogError) as err:
        load_catalog(path)
    lines = str(err.value).splitlines()
    assert [line.split(":")[1].strip() for line in lines] == ["row 3 (crop2)", "row 4 (crop3)",
                                                              "row 5 (crop1)", "row 6 (crop 4!)"]
    assert all(line.startswith(f"{path}: row ") for line in lines)
    assert "field 'prep'" in lines[0] and "3 field(s) for the header's 7 columns" in lines[1]
    many = _write(tmp_path, GOOD, *[f"crop{i},ds-1,Liver,chemical,,x,phantom:sphere\n"
                                    for i in range(10, 35)])
    with pytest.raises(CatalogError) as err:
        load_catalog(many)
    lines = str(err.value).splitlines()
    assert len(lines) == 21 and lines[-1] == f"{many}: ... and 5 more row(s) with problems"


def test_the_shipped_study_table_is_the_published_one_with_the_manifests_two_labels():
    """study/results/ holds the published per-crop table: every number and label as published,
    except the anatomy of the two crops the published table leaves blank, which the study's
    crop manifest gives (study/README.md says so, as does the Overview's crops_note), plus each
    crop's dataset, as the manifest names it, and the columns of the study's inspection record
    that the table leaves out (sitegen.inspection)."""
    import json

    import pandas as pd

    from sitegen.inspection import INSPECTION_COLUMNS, with_inspection

    ref = ROOT / "reference" / "ecs-analysis"
    shipped = pd.read_csv(ROOT / "study" / "results" / "membrane_topology_per_crop.csv",
                          keep_default_na=False)
    published = pd.read_csv(ref / "results" / "membrane_topology_per_crop.csv",
                            keep_default_na=False)
    manifest = pd.read_csv(ref / "dataset_crop_manifest.csv", keep_default_na=False)
    # After the published columns, the volume each crop was cut from, which a build writes
    # from the catalog (sync_with_catalog), then the inspection record's columns.
    assert list(shipped.columns) == [*published.columns, "dataset", *INSPECTION_COLUMNS]
    datasets = manifest.set_index("crop")["dataset"]
    assert (shipped.set_index("crop")["dataset"] == datasets.loc[shipped["crop"]].to_numpy()).all()
    records = json.loads((ref / "docs" / "membranes" / "manifest_inspect.json").read_text())
    added = with_inspection(published, records).set_index("crop").sort_index()
    for column in INSPECTION_COLUMNS:
        np.testing.assert_array_equal(
            shipped.set_index("crop").sort_index()[column].to_numpy(float),
            added[column].to_numpy(float), err_msg=column)
    shipped = shipped[list(published.columns)]
    shipped, published = (t.set_index("crop").sort_index() for t in (shipped, published))
    assert list(shipped.index) == list(published.index)
    relabelled = published.index[published["anatomy"] == ""]
    assert list(relabelled) == ["crop1116", "crop1141"]
    expected = published.copy()
    expected.loc[relabelled, "anatomy"] = manifest.set_index("crop").loc[
        relabelled, "anatomical_region"].to_numpy()
    assert (expected.loc[relabelled, "anatomy"] != "").all()
    pd.testing.assert_frame_equal(shipped, expected)


# Added after a mutation review of the session's changes (see the commit).
# Kills c5 (note's .strip() dropped): a note of blanks is no note (the card would print an empty
# "Note:"), and a note's surrounding blanks are not kept.

CAT_HEADER = "crop,dataset,tissue,prep,region_group,anatomy,source,note\n"
CAT_ROW = "crop1,ds-1,Liver,Chemical,Hepatocyte lateral,Lateral membrane,phantom:sphere?radius_nm=200"


def test_a_note_of_blanks_is_no_note_and_a_notes_blanks_are_dropped(tmp_path):
    path = tmp_path / "crops.csv"
    path.write_text(CAT_HEADER + CAT_ROW + ',"   "\n' + CAT_ROW.replace("crop1", "crop2")
                    + ',"  labels pending  "\n')
    one, two = load_catalog(path)
    assert one.note == ""
    assert two.note == "labels pending"


# Kills c2 (the ids seen kept as written, looked up casefolded): with the capitalised id first,
# 'crop1' after 'Crop1' was accepted, and so was 'Crop1' twice.

def test_case_clashes_and_duplicates_are_found_whichever_case_comes_first(tmp_path):
    from sitegen.errors import CatalogError

    row = CAT_ROW + ",\n"
    path = tmp_path / "crops.csv"
    path.write_text(CAT_HEADER + row.replace("crop1", "Crop1") + row)
    with pytest.raises(CatalogError, match=re.escape(
            "row 3 (crop1): crop id 'crop1' differs from 'Crop1' (row 2) only in case")):
        load_catalog(path)
    path.write_text(CAT_HEADER + row.replace("crop1", "Crop1") * 2)
    with pytest.raises(CatalogError, match=re.escape(
            "row 3 (Crop1): duplicate crop id 'Crop1' (first on row 2)")):
        load_catalog(path)
