"""Every way a crop can be unreadable gets one message that names the URL and the problem."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest

from sitegen import phantoms
from sitegen.errors import CropReadError
from sitegen.io import open_crop
from types import SimpleNamespace


@pytest.fixture
def phantom():
    return phantoms.make("slabs", gap_nm=32.0, thickness_nm=64.0, width_nm=96.0, voxel_nm=8.0)


def _write(phantom, root, crop="crop5", **kw):
    return phantoms.write_crop(phantom, root, dataset="ds", crop=crop, **kw)


def test_a_folder_or_a_server_without_the_crop_group_says_what_is_missing_once(tmp_path,
                                                                             http_root):
    """A folder that exists but holds no zarr group, and a server that answers 404 for the
    group's documents, are "no such crop", each saying what was not there and naming the URL
    once (zarr's own message named it a second time)."""
    empty = tmp_path / "ds" / "ds.zarr" / "recon-1" / "labels" / "groundtruth" / "crop7"
    empty.mkdir(parents=True)
    with pytest.raises(CropReadError) as info:
        open_crop(str(empty))
    assert str(info.value) == (f"{empty}: no such crop (no zarr group there: no zarr.json, "
                               ".zgroup or .zattrs in the folder)")
    # A source that is a file is not called a folder.
    script = tmp_path / "mk.py"
    script.write_text("print('not a crop')\n")
    with pytest.raises(CropReadError) as info:
        open_crop(str(script))
    assert str(info.value) == f"{script}: no such crop (it is a file, not a crop's zarr folder)"
    folder, base = http_root
    url = f"{base}/ds/ds.zarr/recon-1/labels/groundtruth/crop404"
    with pytest.raises(CropReadError) as info:
        open_crop(url)
    assert str(info.value) == (f"{url}: no such crop (no zarr group there: the server answers "
                               "404 Not Found for its zarr.json, .zgroup and .zattrs)")


def test_a_source_one_level_off_the_crop_says_which_folder_to_name(tmp_path, phantom):
    """The dataset's container and one class's group are no crop: each error says which folder
    a crop's source names instead."""
    crop = _write(phantom, tmp_path)
    container = crop.parents[3]
    assert container.name == "ds.zarr"
    with pytest.raises(CropReadError) as info:
        open_crop(str(container))
    assert str(info.value) == (
        f"{container}: no 'cell' array in this crop (the crop has recon-1); this looks like a "
        "folder above the crop: a crop's source is its own folder, <dataset>.zarr/recon-1/"
        "labels/groundtruth/crop<N>, which holds one group per class (cell, ecs, ...)")
    with pytest.raises(CropReadError) as info:
        open_crop(str(crop / "cell"))
    assert str(info.value).startswith(f"{crop / 'cell'}: no 'cell' array in this crop (the crop "
                                      "has s0")
    assert str(info.value).endswith("); this looks like one class's group (its scale levels): a "
                                    "crop's source is the crop's folder above it, which holds "
                                    "one group per class")


@pytest.mark.parametrize("members,hint", [
    ("recon-1", "above"), ("recon-1, notes", "above"), ("crop1, crop2", "above"),
    ("s0, s1", "class"), ("s0", "class"), ("s0, mask", ""), ("ecs, bm", ""), ("", "")])
def test_the_level_hint_reads_the_members_a_source_one_level_off_has(members, hint):
    """A member of the layout above a crop (recon-1, a crop folder) anywhere among the members
    says the source is above the crop; members that are all scale levels say it is one class's
    group; anything else gives no hint."""
    from sitegen.io import _level_hint

    said = _level_hint(members)
    assert ("folder above the crop" in said) == (hint == "above")
    assert ("one class's group" in said) == (hint == "class")
    assert (said == "") == (hint == "")


def test_no_such_crop(tmp_path):
    url = str(tmp_path / "ds" / "ds.zarr" / "recon-1" / "labels" / "groundtruth" / "crop404")
    with pytest.raises(CropReadError, match=re.escape(url) + r": no such crop \(the folder does "
                                            r"not exist\)$"):
        open_crop(url)
    # A file:// URL names the folder it looked in, which the URL as written may not show.
    with pytest.raises(CropReadError, match=re.escape(f"file://{url}: no such crop (the folder "
                                                      f"does not exist: {url})")):
        open_crop(f"file://{url}")


def test_no_such_crop_over_http(http_root):
    _, base = http_root
    url = f"{base}/ds/ds.zarr/recon-1/labels/groundtruth/crop404"
    with pytest.raises(CropReadError, match=re.escape(url) + r": no such crop"):
        open_crop(url)


def test_unsupported_scheme():
    with pytest.raises(CropReadError, match=r"gopher://x/crop1: unsupported URL scheme 'gopher'"):
        open_crop("gopher://x/crop1")


def test_missing_cell_array(tmp_path, phantom):
    path = _write(phantom, tmp_path, classes={"ecs": phantom.ecs.astype(np.uint8)})
    with pytest.raises(CropReadError, match=r"crop5: no 'cell' array in this crop \(the crop has ecs\)"):
        open_crop(path)


def test_missing_ecs_array(tmp_path, phantom):
    path = _write(phantom, tmp_path, classes={"cell": phantom.cells})
    with pytest.raises(CropReadError, match=r"crop5: no ECS array in this crop \(looked for 'ecs'; "
                                            r"the crop has cell\)"):
        open_crop(path)


def test_shapes_disagree(tmp_path, phantom):
    classes = {"cell": phantom.cells, "ecs": phantom.ecs[:-1].astype(np.uint8)}
    path = _write(phantom, tmp_path, classes=classes)
    with pytest.raises(CropReadError, match=r"crop5: shapes disagree: 'cell' is \(\d+, 12, 12\), "
                                            r"'ecs' is \(\d+, 12, 12\)"):
        open_crop(path)


def _edit_attrs(group_path, edit):
    """Rewrite the attributes of a class group, whichever zarr format holds them."""
    v2 = group_path / ".zattrs"
    if v2.exists():
        attrs = json.loads(v2.read_text())
        v2.write_text(json.dumps(edit(attrs)))
        return
    meta_file = group_path / "zarr.json"
    meta = json.loads(meta_file.read_text())
    meta["attributes"] = edit(meta.get("attributes", {}))
    meta_file.write_text(json.dumps(meta))


@pytest.mark.parametrize("zarr_format,ngff", [(2, "0.4"), (3, "0.5")])
def test_voxel_sizes_disagree(tmp_path, phantom, zarr_format, ngff):
    path = _write(phantom, tmp_path, zarr_format=zarr_format, ngff=ngff)

    def double_scale(attrs):
        ms = attrs["ome"]["multiscales"] if "ome" in attrs else attrs["multiscales"]
        ms[0]["datasets"][0]["coordinateTransformations"][0]["scale"] = [16.0, 16.0, 16.0]
        return attrs

    _edit_attrs(path / "ecs", double_scale)
    with pytest.raises(CropReadError, match=r"crop5: voxel sizes disagree: 'cell' is "
                                            r"\(8\.0, 8\.0, 8\.0\) nm, 'ecs' is \(16\.0, 16\.0, 16\.0\) nm"):
        open_crop(path)


def test_no_multiscales_metadata(tmp_path, phantom):
    path = _write(phantom, tmp_path)
    _edit_attrs(path / "cell", lambda attrs: {})
    with pytest.raises(CropReadError, match=r"crop5: class 'cell' has no multiscales metadata"):
        open_crop(path)


def _set_transform(kind, value):
    def edit(attrs):
        ms = attrs["ome"]["multiscales"] if "ome" in attrs else attrs["multiscales"]
        for t in ms[0]["datasets"][0]["coordinateTransformations"]:
            if t["type"] == kind:
                t[kind] = value
        return attrs
    return edit


def _multiscale_wide_scale(attrs):
    ms = attrs["ome"]["multiscales"] if "ome" in attrs else attrs["multiscales"]
    ms[0]["coordinateTransformations"] = [{"type": "scale", "scale": [2, 2, 2]}]
    return attrs


def _first_multiscale(edit):
    def apply(attrs):
        ms = attrs["ome"]["multiscales"] if "ome" in attrs else attrs["multiscales"]
        edit(ms[0])
        return attrs
    return apply


@pytest.mark.parametrize("edit, message", [
    (_set_transform("scale", ["a", 8, 8]), r"class 'cell': the scale of dataset 's0' must be 3 numbers "
                                           r"\(z, y, x\) \(JSON numbers, not strings\), got \['a', 8, 8\]"),
    # A string scale times a multiscale-wide 2 was "1616" nm, read without a word; a boolean, 1 nm.
    (lambda attrs: _multiscale_wide_scale(_set_transform("scale", ["16", "16", "16"])(attrs)),
     r"class 'cell': the scale of dataset 's0' must be 3 numbers \(z, y, x\) \(JSON numbers, not strings\), got \['16', '16', '16'\]"),
    (_set_transform("scale", [True, True, True]), r"class 'cell': the scale of dataset 's0' must be 3 "
                                                  r"numbers \(z, y, x\), got \[True, True, True\]"),
    (_set_transform("translation", "abc"), r"class 'cell': the translation of dataset 's0' must be 3 "
                                           r"numbers \(z, y, x\), got 'abc'"),
    (lambda attrs: {"multiscales": "nonsense"}, r"class 'cell': multiscales must be a list of "
                                                r"objects, got 'nonsense'"),
    # An empty list is there, and said so, not "neither key in its attributes".
    (lambda attrs: {"multiscales": []}, r"class 'cell' has no multiscales metadata \(its "
                                        r"'multiscales' is an empty list\)$"),
    (_first_multiscale(lambda m: m.update(datasets="s0")), r"class 'cell': the multiscale's "
                                                          r"datasets must be a list of objects"),
    (_first_multiscale(lambda m: m["datasets"][0].update(coordinateTransformations=["scale"])),
     r"class 'cell': the coordinateTransformations of dataset 's0' must be a list of objects"),
    (_set_transform("scale", [float("inf"), 8, 8]), r"class 'cell': voxel size must be positive "
                                                    r"and finite"),
    (_set_transform("translation", [float("nan"), 0, 0]), r"class 'cell': translation must be "
                                                          r"finite"),
    # Beyond what float64 nm resolve to a voxel: it once failed as a ZeroDivisionError bug.
    (_set_transform("translation", [1e20, 0, 0]), r"class 'cell': translation .* lies beyond "
                                                  r"1 m \(1e9 nm\): a unit or metadata error"),
])
def test_malformed_geometry_is_one_read_error(tmp_path, phantom, edit, message):
    # Each once surfaced as an "unexpected ... (a sitegen bug)" or a misleading "offsets
    # disagree"; now one error naming the crop and the class.
    path = _write(phantom, tmp_path)
    _edit_attrs(path / "cell", edit)
    with pytest.raises(CropReadError, match=r"crop5: " + message):
        open_crop(path)


def test_empty_cell_array(tmp_path, phantom):
    classes = {"cell": np.zeros_like(phantom.cells), "ecs": phantom.ecs.astype(np.uint8)}
    path = _write(phantom, tmp_path, classes=classes)
    with pytest.raises(CropReadError, match=r"crop5: the 'cell' array is empty"):
        open_crop(path)


def test_missing_scale_level(tmp_path, phantom):
    path = _write(phantom, tmp_path, levels=1)
    with pytest.raises(CropReadError, match=r"class 'cell': no multiscales dataset 's1' \(has s0; "
                                            r"the level read is \[data\] scale\)"):
        open_crop(path, scale="s1")


def test_array_listed_but_missing(tmp_path, phantom):
    path = _write(phantom, tmp_path)
    shutil.rmtree(path / "cell" / "s0")
    with pytest.raises(CropReadError, match=r"class 'cell': array 's0' is listed in the metadata "
                                            r"but missing"):
        open_crop(path)


def test_corrupt_chunk(tmp_path, phantom):
    path = _write(phantom, tmp_path)
    chunk = next(p for p in (path / "cell" / "s0").rglob("*") if p.is_file() and not p.name.startswith("."))
    chunk.write_bytes(b"not a chunk")
    with pytest.raises(CropReadError, match=r"crop5: class 'cell': cannot read array 's0' at "
                                            r"chunk \(\d+, \d+, \d+\), voxels z \d+-\d+, y "):
        open_crop(path)


@pytest.mark.parametrize("edit, message", [
    # zarr opened the array and then divided by its chunk edge: "ZeroDivisionError".
    ({"chunks": [0, 0, 0]}, r"crop5: class 'cell': array 's0': its metadata gives chunks "
                            r"\(0, 0, 0\); every chunk edge must be a whole number of voxels "
                            r"above 0$"),
    # A dtype of 8 bytes (or 1) over chunks of 4-byte ids: numpy's "cannot reshape array of
    # size ..." alone.
    ({"dtype": "<f8"}, r"crop5: class 'cell': cannot read array 's0' at chunk \(0, 0, 0\), "
                       r"voxels [^:]*: a chunk does not decode to the \d+ x \d+ x \d+ voxels of "
                       r"float64 \(8 byte\(s\) each\) that the array's metadata gives, so its "
                       r"dtype or chunks do not describe its data \(ValueError: "),
    ({"dtype": "|u1"}, r"voxels of uint8 \(1 byte\(s\) each\) that the array's metadata "),
])
def test_array_metadata_that_does_not_describe_its_chunks(tmp_path, phantom, edit, message):
    path = _write(phantom, tmp_path, zarr_format=2, ngff="0.4")
    meta = path / "cell" / "s0" / ".zarray"
    assert json.loads(meta.read_text())["dtype"] == "<u4"
    meta.write_text(json.dumps({**json.loads(meta.read_text()), **edit}))
    with pytest.raises(CropReadError, match=message):
        open_crop(path)


@pytest.mark.parametrize("zarr_format,ngff", [(2, "0.4"), (3, "0.5")])
def test_a_corrupt_chunk_is_named_by_its_place(tmp_path, phantom, zarr_format, ngff):
    """Of a crop's many chunk files, the error names the one that cannot be read, by its index
    in the chunk grid and the voxels it holds, so that one file can be fetched again."""
    import zarr

    path = _write(phantom, tmp_path, chunks=8, zarr_format=zarr_format, ngff=ngff)
    array = zarr.open_array(str(path / "cell" / "s0"), mode="r")
    assert array.nchunks > 1
    # The chunk (0, 1, 0): its file, whichever key encoding the format uses.
    key = "0.1.0" if zarr_format == 2 else "c/0/1/0"
    chunk = path / "cell" / "s0" / key
    assert chunk.is_file()
    chunk.write_bytes(b"not a chunk")
    c = array.chunks
    rng = f"z 0-{c[0] - 1}, y {c[1]}-{min(2 * c[1], array.shape[1]) - 1}, x 0-{c[2] - 1}"
    with pytest.raises(CropReadError, match=re.escape(
            f"crop5: class 'cell': cannot read array 's0' at chunk (0, 1, 0), voxels {rng} (")):
        open_crop(path)


def _in_unit(unit, per_nm, axis_units=None):
    """Restate a class's geometry in another unit: scale and translation times ``per_nm``."""
    def edit(attrs):
        ms = attrs["ome"]["multiscales"] if "ome" in attrs else attrs["multiscales"]
        for i, axis in enumerate(ms[0]["axes"]):
            axis["unit"] = axis_units[i] if axis_units else unit
        for t in ms[0]["datasets"][0]["coordinateTransformations"]:
            t[t["type"]] = [v * f for v, f in zip(t[t["type"]], per_nm)]
        return attrs
    return edit


@pytest.mark.parametrize("zarr_format,ngff", [(2, "0.4"), (3, "0.5")])
@pytest.mark.parametrize("unit,axis_units,per_nm", [
    ("angstrom", None, (10.0, 10.0, 10.0)),
    ("micrometer", None, (1e-3, 1e-3, 1e-3)),
    (None, ["micrometer", "nanometer", "angstrom"], (1e-3, 1.0, 10.0)),
])
def test_geometry_in_another_unit_is_read_in_nm(tmp_path, phantom, zarr_format, ngff, unit,
                                                axis_units, per_nm):
    """The same crop, its metadata restated in angstrom, micrometres, or one unit per axis,
    reads back with the same voxel size and offset in nm (it was once read as if in nm: an 8 nm
    crop in angstrom came out 80 nm and gave gaps ten times too wide)."""
    path = _write(phantom, tmp_path, zarr_format=zarr_format, ngff=ngff)
    want = open_crop(path)
    for name in ("cell", "ecs"):
        _edit_attrs(path / name, _in_unit(unit, per_nm, axis_units))
    crop = open_crop(path)
    assert crop.voxel_size_nm == pytest.approx(want.voxel_size_nm, rel=1e-12)
    assert crop.offset_nm == pytest.approx(want.offset_nm, rel=1e-12, abs=1e-9)
    np.testing.assert_array_equal(crop.cells, want.cells)


@pytest.mark.parametrize("unit,per_nm", [("Micrometre", 1e-3), ("NANOMETER", 1.0), ("um", 1e-3),
                                         ("\u00b5m", 1e-3), ("Angstrom", 10.0)])
def test_a_unit_name_reads_in_any_case_and_spelling(tmp_path, phantom, unit, per_nm):
    """A unit's name is matched in any case and in either spelling (UDUNITS-2 reads both
    "micrometer" and "micrometre"); a symbol is matched as written."""
    path = _write(phantom, tmp_path)
    want = open_crop(path)
    for name in ("cell", "ecs"):
        _edit_attrs(path / name, _in_unit(unit, (per_nm,) * 3))
    assert open_crop(path).voxel_size_nm == pytest.approx(want.voxel_size_nm, rel=1e-12)


@pytest.mark.parametrize("unit", ["Mm", "PM", "NM", "Um"])
def test_a_unit_symbol_in_another_case_is_refused_not_guessed(tmp_path, phantom, unit):
    """In a symbol the case is the prefix: "Mm" is a megametre and "PM" a petametre, not a
    millimetre and a picometre. Read as lower case, an 8 nm crop written as 8e-15 Mm came out
    8e-09 nm without an error; each is refused, and the message says symbols are lower case."""
    path = _write(phantom, tmp_path)
    _edit_attrs(path / "cell", _in_unit(unit, (1.0, 1.0, 1.0)))
    with pytest.raises(CropReadError, match=rf"crop5: class 'cell': axis 'z' has unit '{unit}' "
                                            r"\(axes\[\]\.unit\), which is not a length.*"
                                            r"must be in lower case"):
        open_crop(path)


def test_a_translation_of_exactly_one_metre_is_accepted(tmp_path, phantom):
    """MAX_TRANSLATION_NM is 'the largest |translation| ... accepted: one metre'; 1e9 nm itself
    reads (only beyond it is a unit or metadata error)."""
    path = _write(phantom, tmp_path)
    want = open_crop(path).offset_nm
    moved = (1e9, 0.0, -1e9)
    for name in ("cell", "ecs"):
        _edit_attrs(path / name, _set_transform("translation", list(moved)))
    # The offset moves with the translation by as much as the translation moved.
    shift = np.subtract(moved, phantom.translation_nm)
    assert open_crop(path).offset_nm == pytest.approx(np.add(want, shift), rel=1e-12)


def test_an_unknown_axis_unit_is_refused(tmp_path, phantom):
    path = _write(phantom, tmp_path)
    _edit_attrs(path / "cell", _in_unit("furlong", (1.0, 1.0, 1.0)))
    with pytest.raises(CropReadError, match=r"crop5: class 'cell': axis 'z' has unit 'furlong' "
                                            r"\(axes\[\]\.unit\), which is not a length"):
        open_crop(path)


def test_multiscale_wide_transform_applies_after_the_dataset_transform(tmp_path, phantom):
    """NGFF: x = S2 (S1 i + T1) + T2 for a dataset transform (S1, T1) then a multiscale one."""
    path = _write(phantom, tmp_path)
    s1 = phantom.voxel_size_nm
    t1 = phantom.translation_nm
    s2, t2 = (2.0, 1.0, 0.5), (10.0, -20.0, 30.0)

    def add_global(attrs):
        attrs["multiscales"][0]["coordinateTransformations"] = [
            {"type": "scale", "scale": list(s2)}, {"type": "translation", "translation": list(t2)}]
        return attrs

    for name in ("cell", "ecs"):
        _edit_attrs(path / name, add_global)
    crop = open_crop(path)
    voxel = tuple(a * b for a, b in zip(s1, s2))
    assert crop.voxel_size_nm == pytest.approx(voxel)
    assert crop.translation_nm == pytest.approx(tuple(b * t + c for t, b, c in zip(t1, s2, t2)))
    assert crop.offset_nm == pytest.approx(tuple(t - v / 2 for t, v in zip(crop.translation_nm, voxel)))


def _set_array_encoding(array_path, encoding):
    def edit(attrs):
        attrs["cellmap"]["annotation"]["annotation_type"]["encoding"] = encoding
        return attrs
    _edit_attrs(array_path, edit)


def test_unknown_voxels_are_neither_ecs_nor_cell(tmp_path, phantom):
    """CellMap encodings may mark unannotated voxels 'unknown': they count as nothing."""
    ecs = phantom.ecs.astype(np.uint8)
    cells = phantom.cells.copy()
    unknown = np.zeros(ecs.shape, bool)
    unknown[:, :3, :] = True                     # a strip of the crop left unannotated
    ecs[unknown] = 255
    cells[unknown] = 4_000_000_000
    path = _write(phantom, tmp_path, classes={"cell": cells, "ecs": ecs}, levels=1)
    _set_array_encoding(path / "ecs" / "s0", {"absent": 0, "present": 1, "unknown": 255})
    _set_array_encoding(path / "cell" / "s0", {"absent": 0, "unknown": 4_000_000_000})
    crop = open_crop(path)
    np.testing.assert_array_equal(crop.ecs, phantom.ecs & ~unknown)
    np.testing.assert_array_equal(crop.cells, np.where(unknown, 0, phantom.cells))


@pytest.mark.parametrize("zarr_format", [2, 3])
def test_a_chunk_the_server_does_not_deliver_is_an_error_not_background(http_root, phantom,
                                                                        zarr_format):
    """A 404 for a chunk reads as the fill value, which zarr cannot tell from a chunk never
    written: the crop would lose part of a cell silently. The array's own complement_counts
    (CellMap metadata, written by the phantom generator too) catch it."""
    folder, base = http_root
    path = _write(phantom, folder, zarr_format=zarr_format, chunks=8)
    url = f"{base}/{path.relative_to(folder).as_posix()}"
    intact = open_crop(url)
    np.testing.assert_array_equal(intact.cells, phantom.cells)
    level = path / "cell" / "s0"
    meta = {".zarray", ".zattrs", "zarr.json", ".zgroup"}
    chunks = [p for p in level.rglob("*") if p.is_file() and p.name not in meta]
    # The chunk holding the most cell voxels: compressed size grows with its content.
    max(chunks, key=lambda p: p.stat().st_size).unlink()
    with pytest.raises(CropReadError, match=r"class 'cell': array 's0' reads \d+ absent voxels "
                                            r"\(value 0\), its metadata's complement_counts says "
                                            r"\d+: part of the array is missing or unreadable"):
        open_crop(url)


@pytest.mark.parametrize("zarr_format,meta", [(2, ".zattrs"), (3, "zarr.json")])
def test_metadata_that_is_no_json_is_a_read_error(http_root, phantom, zarr_format, meta):
    # What a misconfigured server sends with status 200: an HTML page where JSON belongs. It
    # used to surface as an unexpected JSONDecodeError, reported as a bug in sitegen.
    folder, base = http_root
    path = _write(phantom, folder, zarr_format=zarr_format)
    (path / "ecs" / meta).write_text("<html><body>Service unavailable</body></html>")
    for url, where in ((str(path), f" in ecs/{meta}"),
                       (f"{base}/{path.relative_to(folder).as_posix()}", "")):
        # Asking whether the crop has the class already parses the broken file: the error names
        # the crop, the class and the cause, and for a local crop the file (a remote crop's
        # document is named by its URL: test_a_remote_document_that_is_no_json_is_named_by_its_url).
        with pytest.raises(CropReadError, match=re.escape(url) + r": class 'ecs': cannot read its "
                                                r"metadata" + re.escape(where)
                                                + r" \(JSONDecodeError: "):
            open_crop(url)


@pytest.mark.parametrize("doc", ["cell/.zattrs", "cell/.zgroup", "cell/s0/.zarray",
                                 "cell/s0/.zattrs", ".zattrs", ".zgroup"])
def test_a_local_document_that_is_no_json_is_named_by_its_file(tmp_path, phantom, doc):
    path = _write(phantom, tmp_path, zarr_format=2)
    (path / doc).write_text("{not json")
    with pytest.raises(CropReadError, match=re.escape(f" in {doc} (JSONDecodeError: ")) as err:
        open_crop(str(path))
    # Its file is named; no server was asked, so none is said to have answered.
    assert "server" not in str(err.value)


@pytest.mark.parametrize("zarr_format, doc, text, said", [
    (2, "cell/.zattrs", '"hello"', "a JSON string, not an object"),
    (2, "ecs/.zattrs", "7", "a JSON number, not an object"),
    (2, ".zattrs", "[1, 2]", "a JSON array, not an object"),
    (3, "cell/zarr.json", None, "its attributes are a JSON string, not an object"),
])
def test_a_metadata_document_that_is_json_but_no_object_is_named_by_its_file(
        tmp_path, phantom, zarr_format, doc, text, said):
    """A document that parses, but as a string, a number or a list where zarr needs an object:
    zarr raises TypeError ("Expected dict with string keys"), which was reported as a sitegen
    bug naming neither the class nor the file."""
    path = _write(phantom, tmp_path, zarr_format=zarr_format)
    if text is None:   # zarr v3: the attributes inside the node's zarr.json
        node = json.loads((path / doc).read_text())
        node["attributes"] = "hello"
        text = json.dumps(node)
    (path / doc).write_text(text)
    with pytest.raises(CropReadError, match=re.escape(f" in {doc} ({said})")):
        open_crop(str(path))


def _dataset_transforms(transforms):
    return _first_multiscale(lambda m: m["datasets"][0].update(coordinateTransformations=transforms))


def _wide_transforms(transforms):
    return _first_multiscale(lambda m: m.update(coordinateTransformations=transforms))


_S8 = {"type": "scale", "scale": [8.0, 8.0, 8.0]}
_T0 = {"type": "translation", "translation": [0.0, 0.0, 0.0]}


@pytest.mark.parametrize("edit, message", [
    # Read as 8 nm, the affine and the rotation ignored: the voxels misplaced without a word.
    (_wide_transforms([{"type": "affine", "affine": [[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0]]}]),
     r"class 'cell': the multiscale lists a coordinate transformation of type 'affine'; sitegen "
     r"reads scale, translation and identity only"),
    (_dataset_transforms([_S8, {"type": "rotation", "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}]),
     r"class 'cell': dataset 's0' lists a coordinate transformation of type 'rotation'"),
    # Two scales: the last one was taken (16 nm), silently.
    (_dataset_transforms([_S8, {"type": "scale", "scale": [16.0, 16.0, 16.0]}]),
     r"class 'cell': dataset 's0' lists 2 scale transformations; OME-NGFF allows one"),
    (_dataset_transforms([_T0, _S8]),
     r"class 'cell': dataset 's0' lists its translation before its scale; OME-NGFF puts the "
     r"scale first"),
    (_dataset_transforms([{"type": "scale", "path": "scale.bin"}]),
     r"class 'cell': dataset 's0' gives its scale by the path 'scale.bin' of a binary array"),
])
def test_coordinate_transformations_ngff_does_not_allow_are_refused(tmp_path, phantom, edit,
                                                                     message):
    path = _write(phantom, tmp_path)
    _edit_attrs(path / "cell", edit)
    with pytest.raises(CropReadError, match=message):
        open_crop(path)


@pytest.mark.parametrize("scale, unit, said", [
    # 8 nm written with the unit "micrometer": 8000 nm voxels, which were analysed and pooled.
    ([8.0, 8.0, 8.0], "micrometer", "8000, 8000, 8000 nm (z, y, x; the axes' unit 'micrometer')"),
    # Micrometres with the unit left out: 0.008 nm voxels, which failed as "cell 4 vanishes on
    # the 16 nm working grid".
    ([0.008, 0.008, 0.008], None, "0.008, 0.008, 0.008 nm (z, y, x; no unit on the axes, so nm)"),
    ([8.0, 8.0, 2000.0], "nanometer", "8, 8, 2000 nm"),
])
def test_a_voxel_no_membrane_volume_has_is_a_unit_mistake_named_as_such(tmp_path, phantom, scale,
                                                                          unit, said):
    path = _write(phantom, tmp_path)
    for name in ("cell", "ecs"):
        def edit(attrs):
            attrs = _set_transform("scale", scale)(attrs)
            for axis in attrs["multiscales"][0]["axes"]:
                axis.pop("unit", None)
                if unit is not None:
                    axis["unit"] = unit
            return attrs
        _edit_attrs(path / name, edit)
    with pytest.raises(CropReadError, match=r"class 'cell': the scale of dataset 's0' gives a "
                       r"voxel of " + re.escape(said) + r".*, outside 0.1-1000 nm, the voxels of "
                       r"a volume that resolves membranes: is the scale in another unit"):
        open_crop(path)


def test_the_edges_of_the_voxel_range_are_accepted(tmp_path, phantom):
    """0.1 nm and 1000 nm themselves are voxels (VOXEL_RANGE_NM is inclusive)."""
    from sitegen.io import VOXEL_RANGE_NM

    assert VOXEL_RANGE_NM == (0.1, 1000.0)
    path = _write(phantom, tmp_path)
    for name in ("cell", "ecs"):
        _edit_attrs(path / name, _set_transform("scale", [0.1, 1000.0, 8.0]))
    assert open_crop(path).voxel_size_nm == pytest.approx((0.1, 1000.0, 8.0))


def test_a_stalled_server_fails_the_crop_within_the_read_timeout(tmp_path, phantom):
    """A server that accepts the connection and then sends nothing for a chunk used to hold the
    crop for the client's default five minutes and fail it as 'TimeoutError: '."""
    import functools
    import http.server
    import threading
    import time

    folder = tmp_path / "bucket"
    path = _write(phantom, folder)

    class Stalling(http.server.SimpleHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 - the base class's name
            name = self.path.rsplit("/", 1)[-1]
            if "/cell/s0/" in self.path and not name.startswith((".z", "zarr.json")):
                time.sleep(5)  # longer than the timeout below; the client gives up first
                return
            super().do_GET()

        def log_message(self, format, *args):  # noqa: A002
            pass

    server = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(Stalling, directory=str(folder)))
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/{path.relative_to(folder).as_posix()}"
        start = time.perf_counter()
        with pytest.raises(CropReadError, match=r"class 'cell': cannot read array 's0': the server "
                                                r"sent nothing for longer than the read timeout "
                                                r"\(\[data\] read_timeout_s\)"):
            open_crop(url, timeout_s=0.5)
        # One stalled chunk at a time, at most a few in flight: well under the 5 s stall.
        assert time.perf_counter() - start < 4.5
    finally:
        server.shutdown()
        server.server_close()


def test_a_label_array_of_floats_is_refused(tmp_path, phantom):
    # A float ECS array holding NaN was read as "0 ECS voxels" and failed as a cell problem.
    ecs = phantom.ecs.astype(np.float32)
    ecs[0, 0, 0] = np.nan
    path = _write(phantom, tmp_path, classes={"cell": phantom.cells, "ecs": ecs})
    with pytest.raises(CropReadError, match=r"crop5: class 'ecs': array 's0' holds float32, "
                                            r"expected integer labels \(write the mask as an "
                                            r"integer type, e\.g\. uint8, or as boolean\)$"):
        open_crop(path)
    # The cells are instance ids, never a mask: their hint says so.
    cells = _write(phantom, tmp_path / "cells",
                   classes={"cell": phantom.cells.astype(np.float64), "ecs": phantom.ecs})
    with pytest.raises(CropReadError, match=r"crop5: class 'cell': array 's0' holds float64, "
                                            r"expected integer labels \(write the instance ids "
                                            r"as an integer type, e\.g\. uint32\)$"):
        open_crop(cells)


def test_a_mask_value_its_encoding_does_not_name_is_an_error(tmp_path, phantom):
    """An ECS mask written as 0/255 under an encoding of present = 1 would read as no ECS at all
    (and fail later as 'no cell touches the ECS'); the reader names the class, the array, the
    stray value and the encoding instead."""
    ecs = phantom.ecs.astype(np.uint8) * 255
    path = _write(phantom, tmp_path, classes={"cell": phantom.cells, "ecs": ecs}, levels=1)
    _set_array_encoding(path / "ecs" / "s0", {"absent": 0, "present": 1})
    with pytest.raises(CropReadError, match=re.escape(
            f"{path}: class 'ecs': array 's0' holds values {{255}} that its encoding "
            "(cellmap.annotation.annotation_type.encoding: absent=0, present=1) does not name")):
        open_crop(path)


def test_an_encoding_value_that_is_not_a_number_is_named(tmp_path, phantom):
    path = _write(phantom, tmp_path, levels=1)
    _set_array_encoding(path / "ecs" / "s0", {"absent": "zero", "present": 1})
    with pytest.raises(CropReadError, match=re.escape(
            f"{path}: class 'ecs': array 's0' has cellmap.annotation.annotation_type.encoding"
            "['absent'] = 'zero', not an integer")):
        open_crop(path)


def test_a_complement_count_that_is_not_a_number_is_named(tmp_path, phantom):
    """complement_counts is what catches a chunk the server did not deliver; stated but not a
    number, it is an error naming the class and array, not a check silently skipped."""
    path = _write(phantom, tmp_path, levels=1)

    def edit(attrs):
        attrs["cellmap"]["annotation"]["complement_counts"]["absent"] = "many"
        return attrs
    _edit_attrs(path / "cell" / "s0", edit)
    with pytest.raises(CropReadError, match=re.escape(
            f"{path}: class 'cell': array 's0' has cellmap.annotation.complement_counts"
            "['absent'] = 'many', not a count")):
        open_crop(path)


@pytest.mark.parametrize("stated", [1.5, True])
def test_a_complement_count_that_is_not_whole_is_not_a_count(tmp_path, phantom, stated):
    """1.5 was cut to 1 by int(), and the mismatch then said the metadata "says 1"."""
    path = _write(phantom, tmp_path, levels=1)

    def edit(attrs):
        attrs["cellmap"]["annotation"]["complement_counts"]["absent"] = stated
        return attrs
    _edit_attrs(path / "cell" / "s0", edit)
    with pytest.raises(CropReadError, match=re.escape(
            f"{path}: class 'cell': array 's0' has cellmap.annotation.complement_counts"
            f"['absent'] = {stated!r}, not a count")):
        open_crop(path)


def test_a_multiscale_wide_transform_that_is_not_3d_is_named(tmp_path, phantom):
    """A multiscale-wide scale of two entries used to cut the dataset's own 3-D scale to two, and
    the error then blamed the dataset."""
    path = _write(phantom, tmp_path, levels=1)

    def edit(attrs):
        attrs["multiscales"][0]["coordinateTransformations"] = [{"type": "scale", "scale": [1, 1]}]
        return attrs
    _edit_attrs(path / "ecs", edit)
    with pytest.raises(CropReadError, match=re.escape(
            f"{path}: class 'ecs': the multiscale-wide scale transform is not 3-D: [1, 1]")):
        open_crop(path)


def _ms(attrs):
    return attrs["ome"]["multiscales"] if "ome" in attrs else attrs["multiscales"]


def _wide(value):
    def edit(attrs):
        _ms(attrs)[0]["coordinateTransformations"] = [{"type": "scale", "scale": value}]
        return attrs
    return edit


def _as_dict(attrs):
    d = _ms(attrs)[0]["datasets"][0]
    d["coordinateTransformations"] = {str(i): t for i, t in enumerate(d["coordinateTransformations"])}
    return attrs


def _wrap_first(attrs):
    ms = _ms(attrs)
    ms[0] = "s0"
    return attrs


@pytest.mark.parametrize("edit, message", [
    # A multiscale-wide scale of strings or booleans, as the dataset's own.
    (_wide(["2", "2", "2"]), r"class 'cell': the multiscale-wide scale must be 3 numbers "
                             r"\(z, y, x\) \(JSON numbers, not strings\), got \['2', '2', '2'\]"),
    (_wide([True, 2, 2]), r"class 'cell': the multiscale-wide scale must be 3 numbers"),
    # Two numbers, not three.
    (_set_transform("scale", [8, 8]), r"class 'cell': the scale of dataset 's0' must be 3 numbers "
                                      r"\(z, y, x\), got \[8, 8\]"),
    # An object of objects is not a list of them.
    (_as_dict, r"class 'cell': the coordinateTransformations of dataset 's0' must be a list of "
               r"objects"),
    # A multiscales list whose first item is not an object.
    (_wrap_first, r"class 'cell': multiscales must be a list of objects"),
])
def test_more_malformed_geometry_is_one_read_error(tmp_path, edit, message):
    phantom = phantoms.make("slabs", gap_nm=32.0, thickness_nm=64.0, width_nm=96.0, voxel_nm=8.0)
    path = _write(phantom, tmp_path)
    _edit_attrs(path / "cell", edit)
    with pytest.raises(CropReadError, match=r"crop5: " + message):
        open_crop(path)


def test_labels_edited_in_place_read_with_a_note_when_every_chunk_is_on_disk(tmp_path, phantom):
    """A proofreader erases a cell and leaves complement_counts as it was. With a file for every
    chunk no chunk can be missing, so the count is stale: the crop is read as it is, and the note
    says why the count disagrees. Where a chunk file is missing, the same disagreement could be a
    lost chunk, and the read fails, naming both causes."""
    import zarr

    path = _write(phantom, tmp_path)
    array = zarr.open_array(str(path / "cell" / "s0"), mode="r+")
    data = array[...]
    erased = int(np.count_nonzero(data == data.max()))
    data[data == data.max()] = 0
    array[...] = data
    assert array.nchunks_initialized == array.nchunks
    crop = open_crop(str(path))
    np.testing.assert_array_equal(crop.cells, data)
    stated = int(np.count_nonzero(phantom.cells == 0))
    assert crop.metadata["notes"] == (
        f"class 'cell': array 's0' reads {stated + erased} absent voxels (value 0), its "
        f"metadata's complement_counts says {stated}; every chunk is on disk, so the count is "
        "stale (labels edited without updating cellmap.annotation.complement_counts): read as "
        "it is",)
    assert open_crop(str(_write(phantom, tmp_path / "intact"))).metadata["notes"] == ()

    sparse = _write(phantom, tmp_path / "sparse", chunks=4)
    array = zarr.open_array(str(sparse / "cell" / "s0"), mode="r+")
    data = array[...]
    data[data == data.max()] = 0
    array[...] = data      # chunks now all absent are not written (zarr's default): removed
    assert array.nchunks_initialized < array.nchunks
    with pytest.raises(CropReadError, match=re.escape(
            "part of the array is missing or unreadable (a chunk file that is missing reads as "
            "absent), or the labels were edited without updating "
            "cellmap.annotation.complement_counts")):
        open_crop(str(sparse))


def test_a_class_the_study_counted_as_ecs_left_out_is_noted(tmp_path, phantom):
    bm = np.zeros(phantom.ecs.shape, np.uint8)
    classes = {"cell": phantom.cells, "ecs": phantom.ecs.astype(np.uint8), "bm": bm}
    path = _write(phantom, tmp_path, classes=classes)
    assert open_crop(str(path)).metadata["notes"] == (
        "the crop has class 'bm', which the ECS classes asked for ('ecs') leave out of the ECS; "
        'the study counted it as ECS (ecs_classes = ["ecs", "bm"])',)
    assert open_crop(str(path), ecs_classes=("ecs", "bm")).metadata["notes"] == ()


def test_REV_an_empty_crop_group_says_it_lists_nothing(tmp_path):
    import zarr

    path = tmp_path / "ds" / "crop5"
    zarr.open_group(str(path), mode="w")
    with pytest.raises(CropReadError, match=re.escape(
            "no 'cell' array in this crop (the crop has nothing that its store lists)")):
        open_crop(str(path))


def test_REV_ecs_labels_edited_in_place_are_noted_too(tmp_path, phantom):
    """The stale-count note of an ECS class reaches the crop's notes, as the cell's does."""
    import zarr

    path = _write(phantom, tmp_path)
    array = zarr.open_array(str(path / "ecs" / "s0"), mode="r+")
    data = array[...]
    data[: data.shape[0] // 2] = 0
    array[...] = data
    assert array.nchunks_initialized == array.nchunks
    notes = open_crop(str(path)).metadata["notes"]
    assert len(notes) == 1 and notes[0].startswith("class 'ecs': array 's0' reads ")
    assert notes[0].endswith("so the count is stale (labels edited without updating "
                             "cellmap.annotation.complement_counts): read as it is")


def test_REV_one_missing_chunk_file_of_a_local_crop_is_an_error(tmp_path, phantom):
    """A local crop that lost a single chunk file (not a writer's left-out empty chunk) fails:
    not every chunk is on disk, so the count cannot be called stale."""
    path = _write(phantom, tmp_path, chunks=8)
    level = path / "cell" / "s0"
    meta = {".zarray", ".zattrs", "zarr.json", ".zgroup"}
    chunks = [p for p in level.rglob("*") if p.is_file() and p.name not in meta]
    max(chunks, key=lambda p: p.stat().st_size).unlink()
    with pytest.raises(CropReadError, match=re.escape(
            "part of the array is missing or unreadable (a chunk file that is missing reads as "
            "absent)")):
        open_crop(str(path))


def test_REV_a_remote_chunk_the_listing_shows_but_the_server_withholds_is_an_error(tmp_path,
                                                                                   phantom):
    """A server whose folder listing names every chunk but answers 404 for one: a remote crop
    is never taken to have every chunk (its listing is not its delivery)."""
    import functools
    import http.server
    import threading

    path = _write(phantom, tmp_path, chunks=8)
    level = path / "cell" / "s0"
    meta = {".zarray", ".zattrs", "zarr.json", ".zgroup"}
    chunks = [p for p in level.rglob("*") if p.is_file() and p.name not in meta]
    withheld = "/" + max(chunks, key=lambda p: p.stat().st_size).relative_to(tmp_path).as_posix()

    class Withholding(http.server.SimpleHTTPRequestHandler):   # lists folders, as many do
        def log_message(self, *args):
            pass

        def send_head(self):
            if self.path.split("?")[0] == withheld:
                self.send_error(404, "withheld")
                return None
            return super().send_head()

    server = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(Withholding, directory=str(tmp_path)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/{path.relative_to(tmp_path).as_posix()}"
        with pytest.raises(CropReadError, match=re.escape(
                "(a chunk the server did not deliver reads as absent)")):
            open_crop(url, timeout_s=10)
    finally:
        server.shutdown()
        server.server_close()


_OPEN_IN_A_CHILD = """
import sys
from sitegen.errors import CropReadError
from sitegen.io import open_crop
try:
    open_crop(sys.argv[1])
except CropReadError as exc:
    print(exc)
else:
    print("READ")
"""


def _open_in_a_child(path):
    """open_crop in a child process, bounded in time: a read that hangs (the old behaviour on a
    pipe) is killed, and the test fails rather than hanging the suite."""
    import subprocess
    import sys

    try:
        done = subprocess.run([sys.executable, "-c", _OPEN_IN_A_CHILD, str(path)],
                              capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail(f"open_crop({path}) did not return within 60 s")
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


@pytest.mark.parametrize("zarr_format", [2, 3])
@pytest.mark.parametrize("what", ["chunk", "document", "device"])
def test_a_pipe_or_a_device_where_zarr_reads_is_refused_not_read(tmp_path, phantom, zarr_format,
                                                                 what):
    """A named pipe at a chunk's or a metadata document's name would hang the build (a read of
    it waits for a writer), and a chunk linked to /dev/zero would be read without end: the crop
    is refused, naming the class, the array, the file and what it is."""
    import os

    path = _write(phantom, tmp_path, zarr_format=zarr_format)
    level = path / "ecs" / "s0"
    meta = {".zarray", ".zattrs", "zarr.json", ".zgroup"}
    chunk = min(p for p in level.rglob("*") if p.is_file() and p.name not in meta)
    key = chunk.relative_to(level).as_posix()
    if what == "document":
        doc = path / "cell" / ("zarr.json" if zarr_format == 3 else ".zattrs")
        doc.unlink()
        os.mkfifo(doc)
        expected = (f"crop5: class 'cell': {doc.name} is not a file but a named pipe: a read of "
                    "it waits for a writer, forever")
    elif what == "chunk":
        chunk.unlink()
        os.mkfifo(chunk)
        expected = (f"crop5: class 'ecs': array 's0': chunk {key!r} is not a file but a named "
                    "pipe")
    else:
        chunk.unlink()
        chunk.symlink_to("/dev/zero")
        expected = (f"crop5: class 'ecs': array 's0': chunk {key!r} is not a file but a "
                    "character device: a read of it may never end")
    said = _open_in_a_child(path)
    assert expected in said, said


def test_a_pipe_zarr_never_reads_is_left_alone(tmp_path, phantom):
    """A pipe whose name is no chunk's (``pipe`` beside the chunks) is not read by zarr, so it
    does not stop the crop."""
    import os

    path = _write(phantom, tmp_path, zarr_format=2)
    os.mkfifo(path / "cell" / "s0" / "pipe")
    os.mkfifo(path / "cell" / "s0" / "0.0.x")
    assert _open_in_a_child(path) == "READ"


def _both_copies(change=None, drop_level=False):
    """Attributes holding the multiscales twice: the NGFF 0.4 copy is kept and a 0.5 copy is
    added under ``ome`` (as a converter that kept the old one writes them), the 0.5 copy
    changed by ``change``."""
    import copy

    def edit(attrs):
        ms = copy.deepcopy(attrs["multiscales"])
        for m in ms:
            m.pop("version", None)
        if change:
            change(ms[0]["datasets"][0]["coordinateTransformations"])
        if drop_level:
            ms[0]["datasets"] = ms[0]["datasets"][1:]
        attrs["ome"] = {"version": "0.5", "multiscales": ms}
        return attrs
    return edit


def test_two_multiscales_copies_that_agree_are_read(tmp_path, phantom):
    path = _write(phantom, tmp_path, zarr_format=2, ngff="0.4")
    alone = open_crop(path)
    _edit_attrs(path / "cell", _both_copies())
    _edit_attrs(path / "ecs", _both_copies())
    read = open_crop(path)
    assert read.voxel_size_nm == alone.voxel_size_nm == (8.0, 8.0, 8.0)
    assert read.offset_nm == alone.offset_nm
    np.testing.assert_array_equal(read.cells, alone.cells)


@pytest.mark.parametrize("field", ["scale", "translation"])
def test_two_multiscales_copies_that_disagree_are_refused(tmp_path, phantom, field):
    """Which copy is stale cannot be told: the crop is refused, both geometries named, rather
    than read at either (the 0.5 copy alone was read before, whatever the 0.4 one said)."""
    at = "(" + ", ".join(f"{t:g}" for t in phantom.translation_nm) + ")"
    moved = [t + 100.0 for t in phantom.translation_nm]

    def change(transforms):
        for t in transforms:
            if t["type"] == field:
                t[field] = [16.0, 16.0, 16.0] if field == "scale" else moved
    five = (f"voxel (16, 16, 16) nm at {at} nm" if field == "scale" else
            "voxel (8, 8, 8) nm at (" + ", ".join(f"{t:g}" for t in moved) + ") nm")
    path = _write(phantom, tmp_path, zarr_format=2, ngff="0.4")
    _edit_attrs(path / "ecs", _both_copies(change))
    with pytest.raises(CropReadError, match=re.escape(
            "crop5: class 'ecs': the attributes hold two multiscales metadata that disagree on "
            f"level 's0': 'ome.multiscales' (NGFF 0.5) gives {five}, 'multiscales' (NGFF 0.4) "
            f"gives voxel (8, 8, 8) nm at {at} nm; remove the stale one")):
        open_crop(path)


def test_a_multiscales_copy_without_the_level_is_named(tmp_path, phantom):
    path = _write(phantom, tmp_path, zarr_format=2, ngff="0.4", levels=2)
    _edit_attrs(path / "cell", _both_copies(drop_level=True))
    with pytest.raises(CropReadError, match=re.escape(
            "crop5: class 'cell': no multiscales dataset 's0' (has s1; the level read is [data] "
            "scale) (in 'ome.multiscales': the attributes hold both 'ome.multiscales' and "
            "'multiscales')")):
        open_crop(path)


def test_a_class_whose_metadata_zarr_cannot_read_is_named_so_with_zarrs_words(tmp_path, phantom,
                                                                              recwarn):
    """A zarr v3 class folder whose zarr.json names a node type that does not fit it: zarr
    lists no such member and says why in a warning. The error says the folder is there and
    carries zarr's words, rather than 'no cell array' beside a library warning printed on its
    own."""
    import json

    path = _write(phantom, tmp_path, zarr_format=3)
    doc = path / "cell" / "zarr.json"
    meta = json.loads(doc.read_text())
    meta["node_type"] = "array"
    doc.write_text(json.dumps(meta))
    with pytest.raises(CropReadError, match=re.escape(
            f"{path}: class 'cell': its folder is there, but zarr reads no group from its "
            "metadata (the crop has ecs); zarr says: ")):
        open_crop(str(path)).read()
    assert not [w for w in recwarn if "zarr" in str(w.filename)]


PAGE = "<html><body>Service unavailable, please try again later</body></html>"


@pytest.mark.parametrize("zarr_format,meta", [(2, ".zattrs"), (3, "zarr.json")])
@pytest.mark.parametrize("node", [".", "cell", "cell/s0", "ecs", "ecs/s0"])
def test_a_remote_document_that_is_no_json_is_named_by_its_url(http_root, phantom, zarr_format,
                                                                 meta, node):
    """A server that answers one of a crop's metadata documents with an HTML page (status 200):
    the crop group's own, a class's or an array's. zarr's JSONDecodeError says where in the
    text, not which document; the error asks again and names the document by its URL, with how
    it begins (40 characters), and says what the server may have sent."""
    folder, base = http_root
    path = _write(phantom, folder, zarr_format=zarr_format)
    if node.endswith("s0") and zarr_format == 2:
        meta = ".zarray"   # a v2 array's own document; its .zattrs may be absent
    (path / node / meta).write_text(PAGE)
    url = f"{base}/{path.relative_to(folder).as_posix()}"
    with pytest.raises(CropReadError) as err:
        open_crop(url).read()
    where = url + ("" if node == "." else f"/{node}")
    said = str(err.value)
    assert said.startswith(f"{url}: "), said
    assert said.endswith(
        f"; {where}/{meta} is not JSON (it begins '<html><body>Service unavailable, please...'"
        "): the server may have answered with a page of its own, such as an error page"), said
    assert "JSONDecodeError: Expecting value: line 1 column 1 (char 0)" in said


def test_a_remote_document_that_parses_when_asked_again_gets_the_general_hint(monkeypatch):
    """The second request is a courtesy: where the server now answers every document with JSON
    (or answers none), the message keeps zarr's error and says only that one of the documents
    was not JSON."""
    from sitegen import io as sio

    class Answers:
        def __init__(self, body):
            self.body = body

        def cat(self, paths, on_error="raise"):
            return {p: self.body for p in paths}

    general = ("; one of its metadata documents is not JSON: the server may have answered "
               "with a page of its own, such as an error page")
    assert sio._not_json_hint(Answers(b"{}"), "h/crop1", "http://h/crop1", ".") == general
    assert sio._not_json_hint(Answers(FileNotFoundError("x")), "h/crop1", "http://h/crop1",
                              "cell") == general
    named = sio._not_json_hint(Answers(b"  \n"), "h/crop1", "http://h/crop1", "cell")
    assert named.startswith("; http://h/crop1/cell/zarr.json is not JSON (it is 3 bytes of "
                            "blank text)"), named

    class Broken:
        def cat(self, paths, on_error="raise"):
            raise ConnectionResetError("gone")

    assert sio._not_json_hint(Broken(), "h/crop1", "http://h/crop1", ".") == general


class _Answers:
    def __init__(self, body):
        self.body = body

    def cat(self, paths, on_error="raise"):
        return {p: self.body for p in paths}


def test_the_hint_quotes_forty_characters_and_marks_only_a_longer_body():
    """The hint quotes the first 40 characters of the document, and marks with ... only a body
    longer than that."""
    from sitegen import io as sio

    long = sio._not_json_hint(_Answers(b"abcdefghij" * 5), "h/c", "http://h/c", ".")
    assert f"(it begins '{'abcdefghij' * 4}...')" in long
    exact = sio._not_json_hint(_Answers(b"abcdefghij" * 4), "h/c", "http://h/c", ".")
    assert f"(it begins '{'abcdefghij' * 4}')" in exact


def test_a_body_that_is_not_text_is_named_not_a_crash():
    """A gzip page (bytes that are not UTF-8): json.loads raises UnicodeDecodeError, a
    ValueError that is no JSONDecodeError; the hint must still name the document, never
    replace the error it explains."""
    from sitegen import io as sio

    hint = sio._not_json_hint(_Answers(b"\x1f\x8b\x08\x00\xff\xfe"), "h/c", "http://h/c", "cell")
    assert hint.startswith("; http://h/c/cell/zarr.json is not JSON (it begins ")


def test_only_a_json_decode_error_is_a_json_error():
    """Only a document that does not parse is a JSON error: zarr's other ValueError and
    TypeError (JSON that is no object) get no second request."""
    from sitegen import io as sio

    assert sio._is_json_error(json.JSONDecodeError("Expecting value", "<html>", 0))
    assert not sio._is_json_error(ValueError("Expected dict with string keys"))
    assert not sio._is_json_error(TypeError("Expected dict with string keys"))


def test_the_second_request_uses_the_groups_options_without_its_event_loop(monkeypatch):
    """The documents are asked for again with the options the group was opened with (its
    timeouts), less the asynchronous file system's own event loop."""
    import fsspec

    from sitegen import io as sio

    seen = {}

    def url_to_fs(url, **kwargs):
        seen.update(url=url, kwargs=kwargs)
        raise ConnectionError("offline")

    monkeypatch.setattr(fsspec.core, "url_to_fs", url_to_fs)
    fs = SimpleNamespace(storage_options={"client_kwargs": {"timeout": 7}, "asynchronous": True,
                                          "loop": object()})
    group = SimpleNamespace(store=SimpleNamespace(fs=fs))
    exc = json.JSONDecodeError("Expecting value", "<html>", 0)
    hint = sio._remote_not_json(group, "http://h/crop1", "cell", exc)
    assert hint.startswith("; one of its metadata documents is not JSON")
    assert seen == {"url": "http://h/crop1", "kwargs": {"client_kwargs": {"timeout": 7}}}


@pytest.mark.parametrize("zarr_format,ngff", [(2, "0.4"), (3, "0.5")])
def test_a_local_crop_without_counts_that_lacks_chunk_files_is_read_with_a_note(
        tmp_path, phantom, zarr_format, ngff):
    """Without cellmap.annotation.complement_counts a lost chunk file cannot be told from a
    chunk its writer left out: the crop is read (the voxels as the fill value), and the note
    says how many chunks of which class have no file. With every chunk on disk there is no
    note; with the counts stated the same loss is an error (the tests above)."""
    import zarr

    path = _write(phantom, tmp_path, chunks=8, zarr_format=zarr_format, ngff=ngff)
    level = path / "cell" / "s0"

    def no_counts(attrs):
        attrs.get("ome", attrs).pop("cellmap", None)
        attrs.pop("cellmap", None)
        return attrs

    _edit_attrs(level, no_counts)
    array = zarr.open_array(str(level), mode="r")
    assert "cellmap" not in array.attrs.asdict()
    total = int(array.nchunks)
    assert open_crop(str(path)).metadata["notes"] == ()
    meta = {".zarray", ".zattrs", "zarr.json", ".zgroup"}
    chunks = [p for p in level.rglob("*") if p.is_file() and p.name not in meta]
    assert len(chunks) == total
    lost = max(chunks, key=lambda p: p.stat().st_size)
    lost.unlink()
    crop = open_crop(str(path))
    assert crop.metadata["notes"] == (
        f"class 'cell': 1 of {total} chunks of array 's0' have no file and read as the fill "
        "value (0): a writer may leave out chunks that hold nothing else, but a lost chunk reads "
        "the same, and the array states no cellmap.annotation.complement_counts to tell the two "
        "apart",)
    # The voxels of the lost chunk read as the fill value, and only those changed.
    assert (crop.cells != phantom.cells).any() and (crop.cells[crop.cells != phantom.cells] == 0).all()


# Added after a mutation review of the session's changes (see the commit).
# The phantom "slabs" (gap 32, thickness 64, width 96, voxel 8) is 20 x 12 x 12 voxels: with
# chunks of 8 its grid is 3 x 2 x 2 = 12 chunks, the last (2, 1, 1) cut short in z (16-19).

def _slabs():
    return phantoms.make("slabs", gap_nm=32.0, thickness_nm=64.0, width_nm=96.0, voxel_nm=8.0)


def test_of_two_corrupt_chunks_the_first_in_the_grid_is_named(tmp_path):
    """Kills i14 (the grid searched in another order)."""
    path = phantoms.write_crop(_slabs(), tmp_path, dataset="ds", crop="crop5", chunks=8,
                               zarr_format=2, ngff="0.4")
    for key in ("0.1.0", "2.0.1"):
        (path / "cell" / "s0" / key).write_bytes(b"not a chunk")
    with pytest.raises(CropReadError, match=re.escape(
            "cannot read array 's0' at chunk (0, 1, 0), voxels z 0-7, y 8-11, x 0-7 (")):
        open_crop(path)


@pytest.mark.parametrize("zarr_format, ngff", [(2, "0.4"), (3, "0.5")])
def test_a_folder_in_place_of_a_chunk_file_is_named_as_that_chunk(tmp_path, zarr_format, ngff):
    """zarr reads a chunk whose file is a folder (a copy gone wrong) as missing, that is as the
    fill value: the crop was analysed with a hole in it and a note that a writer may leave such
    chunks out (or, with counts, failed as a count mismatch). It fails naming the chunk, its
    voxels and its key, in either zarr format, with or without the counts."""
    for counts in (True, False):
        path = phantoms.write_crop(_slabs(), tmp_path / str(counts), dataset="ds", crop="crop5",
                                   chunks=8, zarr_format=zarr_format, ngff=ngff)
        import zarr

        array = zarr.open_array(path / "cell" / "s0", mode="r")
        key = array.metadata.encode_chunk_key((2, 0, 1))
        chunk = path / "cell" / "s0" / key
        assert chunk.is_file()
        chunk.unlink()
        chunk.mkdir()
        if not counts:
            for meta in (path / "cell" / "s0").glob(".zattrs"):
                meta.write_text("{}")
            if zarr_format == 3:
                doc = json.loads((path / "cell" / "s0" / "zarr.json").read_text())
                doc.get("attributes", {}).pop("cellmap", None)
                (path / "cell" / "s0" / "zarr.json").write_text(json.dumps(doc))
            assert "complement_counts" not in str(zarr.open_array(path / "cell" / "s0").attrs.asdict())
        with pytest.raises(CropReadError, match=re.escape(
                f"class 'cell': cannot read array 's0' at chunk (2, 0, 1), voxels z 16-19, y 0-7, "
                f"x 8-11: its chunk {key!r} is a folder, not a file")):
            open_crop(path)


def test_the_chunk_search_stops_above_its_limit_and_not_at_it(tmp_path, monkeypatch):
    """Kills i3 ('>' made '>='): a grid of exactly _CHUNKS_TO_SEARCH chunks is still searched;
    one chunk more than the limit, the error says no place."""
    from sitegen import io as sio

    path = phantoms.write_crop(_slabs(), tmp_path, dataset="ds", crop="crop5", chunks=8,
                               zarr_format=2, ngff="0.4")
    (path / "cell" / "s0" / "0.1.0").write_bytes(b"not a chunk")
    monkeypatch.setattr(sio, "_CHUNKS_TO_SEARCH", 12)
    with pytest.raises(CropReadError, match=re.escape("cannot read array 's0' at chunk (0, 1, 0)")):
        open_crop(path)
    monkeypatch.setattr(sio, "_CHUNKS_TO_SEARCH", 11)
    with pytest.raises(CropReadError, match=r"class 'cell': cannot read array 's0' \("):
        open_crop(path)


# Kills i10 (the local-path check dropped): a remote array is never counted by its listing
# (a listing is not what the server delivers), so a bucket crop without counts, one chunk file
# short, is read without the local note. moto's S3 server on 127.0.0.1 lists its keys.

def test_a_bucket_crop_without_counts_gets_no_left_out_chunk_note(tmp_path):
    import json
    from test_remote import _moto_bucket

    local = tmp_path / "export"
    path = phantoms.write_crop(_slabs(), local, dataset="ds", crop="crop5", chunks=8,
                               zarr_format=2, ngff="0.4")
    level = path / "cell" / "s0"
    attrs = json.loads((level / ".zattrs").read_text()) if (level / ".zattrs").exists() else {}
    attrs.pop("cellmap", None)
    (level / ".zattrs").write_text(json.dumps(attrs))
    (level / "2.1.1").unlink()
    assert open_crop(path).metadata["notes"][0].startswith("class 'cell': 1 of 12 chunks")
    with _moto_bucket("left-out-bucket") as (fs, options):
        fs.put(str(local / "ds"), "left-out-bucket/", recursive=True)
        url = f"s3://left-out-bucket/{path.relative_to(local).as_posix()}"
        assert open_crop(url, storage_options=options).metadata["notes"] == ()


# Kills i12 (_stated_absent without its 'absent' key): counts that do not say how many voxels
# are absent are no counts (_check_counts reads none), so a lost chunk file is still noted.

def test_counts_without_absent_are_no_counts_and_a_lost_chunk_is_noted(tmp_path):
    import json

    path = phantoms.write_crop(_slabs(), tmp_path, dataset="ds", crop="crop5", chunks=8,
                               zarr_format=2, ngff="0.4")
    level = path / "cell" / "s0"
    attrs = json.loads((level / ".zattrs").read_text())
    del attrs["cellmap"]["annotation"]["complement_counts"]["absent"]
    (level / ".zattrs").write_text(json.dumps(attrs))
    (level / "2.1.1").unlink()
    assert open_crop(path).metadata["notes"] == (
        "class 'cell': 1 of 12 chunks of array 's0' have no file and read as the fill value (0): "
        "a writer may leave out chunks that hold nothing else, but a lost chunk reads the same, "
        "and the array states no cellmap.annotation.complement_counts to tell the two apart",)
