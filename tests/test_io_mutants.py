"""Behaviour of sitegen.io and sitegen.remote that the other reader tests leave open: found by
a mutation review. Each test pins one documented behaviour; numbers come from the phantom's own
truth, the SI definitions of the units, or the NGFF text, not from the reader's output."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import PureWindowsPath

import numpy as np
import pytest

from sitegen import phantoms
from sitegen.errors import CropReadError
from sitegen.io import instance_ids, local_path, open_crop, semantic_mask
from test_io_errors import _edit_attrs, _ms, _set_transform


@pytest.fixture
def phantom():
    return phantoms.make("slabs", gap_nm=32.0, thickness_nm=64.0, width_nm=96.0, voxel_nm=8.0)


def _write(phantom, root, crop="crop5", **kw):
    kw.setdefault("levels", 1)
    return phantoms.write_crop(phantom, root, dataset="ds", crop=crop, **kw)


def _both(path, edit):
    for name in ("cell", "ecs"):
        _edit_attrs(path / name, edit)


def _array_attrs(array_path, edit):
    _edit_attrs(array_path, edit)


def _annotation(attrs):
    return attrs["cellmap"]["annotation"]


# --------------------------------------------------------------------------------------------
# Local sources and the data record


def test_windows_drive_paths_are_local_with_either_slash():
    """local_path: ``C:\\...`` and ``C:/...`` both name a local folder; URLs with a real
    scheme do not."""
    assert local_path("C:/data/crop1") is not None
    assert PureWindowsPath(str(local_path("C:/data/crop1"))).parts[-1] == "crop1"
    assert local_path("C:\\data\\crop1") is not None
    assert local_path("http://example.invalid/crop1") is None
    assert local_path("s3://bucket/crop1") is None


def test_a_copy_with_new_mtimes_but_the_same_bytes_returns_a_refreshed_record(tmp_path, phantom):
    """data_changed: when only the stamp moved (a copy that did not keep modification times),
    the data is unchanged and the refreshed record (new stamp, same digest) is returned to keep;
    with it, the next comparison is quiet without hashing."""
    from sitegen.io import data_changed, data_record

    classes, scale = ["cell", "ecs"], "s0"
    path = _write(phantom, tmp_path / "a")
    record = data_record(str(path), classes, scale)
    copy = tmp_path / "b" / path.name
    shutil.copytree(path, copy, copy_function=shutil.copy)
    changed, refreshed = data_changed(str(copy), classes, scale, record)
    assert changed is False
    assert refreshed == data_record(str(copy), classes, scale)
    assert refreshed["digest"] == record["digest"] and refreshed["stamp"] != record["stamp"]
    assert data_changed(str(copy), classes, scale, refreshed) == (False, None)


def test_a_rewrite_that_keeps_the_mtime_but_not_the_size_is_a_change(tmp_path, phantom):
    """The stamp hashes each file's size as well as its modification time: a chunk replaced by
    other bytes of another length, its mtime restored (rsync -t, cp -p of another export), moves
    the stamp, and the digest then finds the change."""
    import os

    from sitegen.io import crop_files, data_changed, data_record

    classes, scale = ["cell", "ecs"], "s0"
    path = _write(phantom, tmp_path)
    record = data_record(str(path), classes, scale)
    chunk = next(p for p in crop_files(str(path), classes, scale)
                 if "/s0/" in p.as_posix() and not p.name.startswith(".") and p.name != "zarr.json")
    st = chunk.stat()
    chunk.write_bytes(chunk.read_bytes() + b"\0")
    os.utime(chunk, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert chunk.stat().st_mtime_ns == st.st_mtime_ns
    assert data_changed(str(path), classes, scale, record) == (True, None)


def test_data_record_uses_the_files_the_caller_passes(tmp_path, phantom):
    """data_record(files=...) hashes the files given (the caller's crop_files), not a fresh
    listing of the classes named."""
    from sitegen.io import crop_files, data_record

    path = _write(phantom, tmp_path)
    only_cell = crop_files(str(path), ["cell"], "s0")
    assert data_record(str(path), ["cell", "ecs"], "s0", files=only_cell) == \
        data_record(str(path), ["cell"], "s0")
    assert data_record(str(path), ["cell"], "s0") != data_record(str(path), ["cell", "ecs"], "s0")


# --------------------------------------------------------------------------------------------
# Remote read options


def _captured_reach(monkeypatch):
    from sitegen import io as sio

    seen = []

    def fake_reach(url, options):
        seen.append((url, dict(options)))
        raise FileNotFoundError(url)   # stop before zarr: nothing leaves the process

    monkeypatch.setattr(sio, "_reach", fake_reach)
    return seen


def test_s3_reads_are_anonymous_with_the_read_timeout_unless_the_caller_says_otherwise(
        monkeypatch):
    """open_crop on s3://: anonymous (the public bucket) and connect/read timeouts of timeout_s,
    where the caller's storage_options do not set them; the caller's own settings are kept."""
    seen = _captured_reach(monkeypatch)
    with pytest.raises(CropReadError, match=r"s3://bucket/ds/crop7: no such crop"):
        open_crop("s3://bucket/ds/crop7", timeout_s=7.0)
    (_, options), = seen
    assert options["anon"] is True
    assert options["config_kwargs"] == {"connect_timeout": 7.0, "read_timeout": 7.0}

    seen.clear()
    mine = {"anon": False, "config_kwargs": {"connect_timeout": 1}}
    with pytest.raises(CropReadError):
        open_crop("s3://bucket/ds/crop7", storage_options=mine, timeout_s=7.0)
    (_, options), = seen
    assert options["anon"] is False and options["config_kwargs"] == {"connect_timeout": 1}
    assert mine == {"anon": False, "config_kwargs": {"connect_timeout": 1}}  # not modified


def test_http_reads_carry_the_read_timeout(monkeypatch):
    seen = _captured_reach(monkeypatch)
    with pytest.raises(CropReadError):
        open_crop("http://127.0.0.1:9/ds/crop7", timeout_s=3.0)
    (_, options), = seen
    timeout = options["client_kwargs"]["timeout"]
    assert (timeout.total, timeout.sock_connect, timeout.sock_read) == (None, 3.0, 3.0)


# --------------------------------------------------------------------------------------------
# Geometry: units, axes, transforms, limits


def _restate(unit, nm_per_unit):
    """Every axis in ``unit``, and every transform value divided by its nanometres per unit."""
    def edit(attrs):
        ms = _ms(attrs)[0]
        for axis in ms["axes"]:
            axis["unit"] = unit
        for t in ms["datasets"][0]["coordinateTransformations"]:
            t[t["type"]] = [v / nm_per_unit for v in t[t["type"]]]
        return attrs
    return edit


# Nanometres per unit from the SI prefixes (independent of sitegen's table).
SI_UNITS = [
    ("picometer", 1e-3), ("angstrom", 0.1), ("nanometer", 1.0), ("micrometer", 1e3),
    ("millimeter", 1e6), ("centimeter", 1e7), ("decimeter", 1e8), ("meter", 1e9),
    ("pm", 1e-3), ("nm", 1.0), ("um", 1e3), ("\u00b5m", 1e3), ("\u03bcm", 1e3), ("micron", 1e3),
    ("mm", 1e6), ("cm", 1e7), ("m", 1e9),
    # Names in another case, and padded: the same unit.
    ("Micrometer", 1e3), ("NANOMETER", 1.0), (" nanometer ", 1.0), ("Angstrom", 0.1),
]


@pytest.mark.parametrize("unit,nm_per_unit", SI_UNITS)
def test_every_known_length_unit_is_converted_by_its_si_factor(tmp_path, phantom, unit,
                                                                nm_per_unit):
    path = _write(phantom, tmp_path)
    _both(path, _restate(unit, nm_per_unit))
    crop = open_crop(path)
    assert crop.voxel_size_nm == pytest.approx(phantom.voxel_size_nm, rel=1e-12)
    assert crop.translation_nm == pytest.approx(phantom.translation_nm, rel=1e-12)
    assert crop.offset_nm == pytest.approx(phantom.offset_nm, rel=1e-12)


def _drop_units(attrs):
    for axis in _ms(attrs)[0]["axes"]:
        axis.pop("unit", None)
    return attrs


def _drop_axes(attrs):
    _ms(attrs)[0].pop("axes")
    return attrs


@pytest.mark.parametrize("edit", [_drop_units, _drop_axes], ids=["no-unit", "no-axes"])
def test_axes_without_a_unit_are_in_nanometres(tmp_path, phantom, edit):
    """CellMap's convention: an axis with no unit, or no axes at all, is read in nm."""
    path = _write(phantom, tmp_path)
    _both(path, edit)
    crop = open_crop(path)
    assert crop.voxel_size_nm == phantom.voxel_size_nm
    assert crop.translation_nm == phantom.translation_nm


def _axis_names(names):
    def edit(attrs):
        for axis, n in zip(_ms(attrs)[0]["axes"], names):
            axis["name"] = n
        return attrs
    return edit


def test_axes_other_than_z_y_x_are_refused_and_their_case_does_not_matter(tmp_path, phantom):
    path = _write(phantom, tmp_path)
    _edit_attrs(path / "cell", _axis_names("xyz"))
    with pytest.raises(CropReadError, match=re.escape(
            "crop5: class 'cell': axes are ['x', 'y', 'z'], expected z, y, x (the reader does "
            "not reorder axes: write the array transposed to z, y, x, and list its axes in that "
            "order)")):
        open_crop(path)
    upper = _write(phantom, tmp_path / "upper")
    _both(upper, _axis_names("ZYX"))
    assert open_crop(upper).voxel_size_nm == phantom.voxel_size_nm


def test_a_dataset_without_transforms_has_no_scale(tmp_path, phantom):
    path = _write(phantom, tmp_path)

    def edit(attrs):
        _ms(attrs)[0]["datasets"][0].pop("coordinateTransformations")
        return attrs
    _edit_attrs(path / "cell", edit)
    with pytest.raises(CropReadError, match=re.escape(
            "crop5: class 'cell': multiscales dataset 's0' has no 3-D scale transform")):
        open_crop(path)


def _scale_only(wide_translation=None):
    def edit(attrs):
        ms = _ms(attrs)[0]
        d = ms["datasets"][0]
        d["coordinateTransformations"] = [t for t in d["coordinateTransformations"]
                                          if t["type"] == "scale"]
        if wide_translation is not None:
            ms["coordinateTransformations"] = [{"type": "translation",
                                                "translation": list(wide_translation)}]
        return attrs
    return edit


def test_a_missing_translation_is_zero(tmp_path, phantom):
    """NGFF's translation is optional: without one voxel 0 is centred at the origin, so its
    corner lies half a voxel below it."""
    path = _write(phantom, tmp_path)
    _both(path, _scale_only())
    crop = open_crop(path)
    assert crop.translation_nm == (0.0, 0.0, 0.0)
    assert crop.offset_nm == (-4.0, -4.0, -4.0)


def test_a_multiscale_wide_translation_applies_to_a_dataset_without_one(tmp_path, phantom):
    path = _write(phantom, tmp_path)
    _both(path, _scale_only((10.0, -20.0, 30.0)))
    crop = open_crop(path)
    assert crop.translation_nm == (10.0, -20.0, 30.0)
    assert crop.offset_nm == (6.0, -24.0, 26.0)


@pytest.mark.parametrize("scale", [[0.0, 8.0, 8.0], [8.0, -8.0, 8.0]])
def test_a_voxel_size_that_is_not_positive_is_refused(tmp_path, phantom, scale):
    path = _write(phantom, tmp_path)
    _edit_attrs(path / "cell", _set_transform("scale", scale))
    with pytest.raises(CropReadError, match=r"crop5: class 'cell': voxel size must be positive "
                                            r"and finite"):
        open_crop(path)


@pytest.mark.parametrize("kind,value", [
    ("translation", [2e9, 0.0, 0.0]),       # 2 m
    ("translation", [0.0, -2e9, 0.0]),      # 2 m the other way: |translation| counts
    ("scale", [8.0, 8.0, 2e9]),             # a 2 m voxel
])
def test_geometry_beyond_a_metre_is_refused(tmp_path, phantom, kind, value):
    path = _write(phantom, tmp_path)
    _edit_attrs(path / "cell", _set_transform(kind, value))
    with pytest.raises(CropReadError, match=r"crop5: class 'cell': translation .* or voxel size "
                                            r".* lies beyond 1 m \(1e9 nm\)"):
        open_crop(path)


def test_geometry_well_inside_a_metre_is_read(tmp_path, phantom):
    path = _write(phantom, tmp_path)
    _both(path, _set_transform("translation", [-5e8, 5e8, 0.0]))
    assert open_crop(path).translation_nm == (-5e8, 5e8, 0.0)


def test_an_empty_multiscales_list_is_no_multiscales_metadata(tmp_path, phantom):
    path = _write(phantom, tmp_path)
    _edit_attrs(path / "cell", lambda attrs: {"multiscales": []})
    with pytest.raises(CropReadError, match=r"crop5: class 'cell' has no multiscales metadata"):
        open_crop(path)


def test_ngff_05_metadata_without_a_version_is_05(tmp_path, phantom):
    path = _write(phantom, tmp_path, zarr_format=3, ngff="0.5")

    def edit(attrs):
        attrs["ome"].pop("version")
        return attrs
    _both(path, edit)
    assert open_crop(path).metadata["ngff_version"] == "0.5"


def test_ecs_and_cell_geometry_must_agree_closely(tmp_path, phantom):
    """Voxel sizes agree to a relative 1e-9 and translations to 1e-6 nm, or the crop is
    refused naming both."""
    path = _write(phantom, tmp_path / "voxel")
    _edit_attrs(path / "ecs", _set_transform("scale", [8.001, 8.0, 8.0]))
    with pytest.raises(CropReadError, match=re.escape(
            "crop5: voxel sizes disagree: 'cell' is (8.0, 8.0, 8.0) nm, 'ecs' is "
            "(8.001, 8.0, 8.0) nm")):
        open_crop(path)

    path = _write(phantom, tmp_path / "offset")
    t = phantom.translation_nm
    moved = [t[0] + 8.0, t[1], t[2]]
    _edit_attrs(path / "ecs", _set_transform("translation", moved))
    with pytest.raises(CropReadError, match=re.escape(
            f"crop5: offsets disagree: 'cell' is at {tuple(t)} nm, 'ecs' at {tuple(moved)} nm")):
        open_crop(path)


# --------------------------------------------------------------------------------------------
# Label arrays and encodings


def _encoding_attrs(encoding):
    return {"cellmap": {"annotation": {"annotation_type": {"encoding": encoding}}}}


@pytest.mark.parametrize("value", [True, 1.5, "1"])
def test_an_encoding_value_must_be_a_whole_number_not_a_boolean(value):
    with pytest.raises(ValueError, match=re.escape(
            f"has cellmap.annotation.annotation_type.encoding['present'] = {value!r}, "
            "not an integer")):
        semantic_mask(np.array([0, 1], np.uint8), _encoding_attrs({"absent": 0, "present": value}))


def test_a_whole_float_encoding_value_is_read_as_that_integer():
    mask = semantic_mask(np.array([0, 1, 2], np.uint8),
                         _encoding_attrs({"absent": 0.0, "present": 2.0, "unknown": 1}))
    np.testing.assert_array_equal(mask, [False, False, True])


def test_the_present_value_is_the_encodings_not_one(tmp_path, phantom):
    """A semantic class stored as absent = 1, present = 2 (some exports shift the labels):
    the ECS is where the array holds 2, the count check counting the 1s."""
    data = phantom.ecs.astype(np.uint8) + 1
    path = _write(phantom, tmp_path, classes={"cell": phantom.cells, "ecs": data})

    def edit(attrs):
        _annotation(attrs)["annotation_type"]["encoding"] = {"absent": 1, "present": 2}
        _annotation(attrs)["complement_counts"]["absent"] = int(np.count_nonzero(~phantom.ecs))
        return attrs
    _array_attrs(path / "ecs" / "s0", edit)
    crop = open_crop(path)
    np.testing.assert_array_equal(crop.ecs, phantom.ecs)
    assert crop.metadata["notes"] == ()


def test_stray_values_are_listed_up_to_five_then_elided():
    attrs = _encoding_attrs({"absent": 0, "present": 1})
    with pytest.raises(ValueError, match=re.escape("holds values {2, 3, 4, 5, 6} that")):
        semantic_mask(np.arange(7, dtype=np.uint8), attrs)
    with pytest.raises(ValueError, match=re.escape("holds values {2, 3, 4, 5, 6, ...} that")):
        semantic_mask(np.arange(8, dtype=np.uint8), attrs)


def test_unknown_voxels_are_not_the_class_without_a_present_value():
    """Without a ``present`` value any non-zero voxel is the class, except ``unknown`` ones."""
    mask = semantic_mask(np.array([0, 1, 7, 255], np.uint8),
                         _encoding_attrs({"absent": 0, "unknown": 255}))
    np.testing.assert_array_equal(mask, [False, True, True, False])


def test_instance_ids_map_a_non_zero_absent_value_to_zero():
    data = np.array([7, 1, 2, 9, 0], np.uint16)
    got = instance_ids(data, _encoding_attrs({"absent": 7, "unknown": 9}))
    np.testing.assert_array_equal(got, [0, 1, 2, 0, 0])
    np.testing.assert_array_equal(data, [7, 1, 2, 9, 0])   # the input is left as it was


def test_an_encoding_that_is_not_an_object_is_no_crash(tmp_path, phantom):
    """An encoding of the wrong JSON type either reads (as no encoding) or is a CropReadError;
    never an exception of another kind, which a build reports as a bug in sitegen."""
    path = _write(phantom, tmp_path)

    def edit(attrs):
        _annotation(attrs)["annotation_type"]["encoding"] = ["absent", "present"]
        return attrs
    _array_attrs(path / "ecs" / "s0", edit)
    try:
        crop = open_crop(path)
    except CropReadError:
        return
    np.testing.assert_array_equal(crop.ecs, phantom.ecs)


def test_a_class_stored_as_a_bare_array_is_named(tmp_path, phantom):
    import zarr

    path = _write(phantom, tmp_path)
    shutil.rmtree(path / "ecs")
    group = zarr.open_group(str(path), mode="a")
    group.create_array("ecs", shape=phantom.shape, dtype="uint8")[...] = phantom.ecs
    with pytest.raises(CropReadError, match=re.escape(
            "crop5: 'ecs' is an array, expected a multiscale group")):
        open_crop(path)


def test_a_label_array_that_is_not_3d_is_refused(tmp_path, phantom):
    import zarr

    path = _write(phantom, tmp_path)
    shutil.rmtree(path / "cell" / "s0")
    flat = zarr.open_array(str(path / "cell" / "s0"), mode="w", shape=phantom.shape[1:],
                           dtype="uint32", zarr_format=2)
    flat[...] = phantom.cells[0]
    with pytest.raises(CropReadError, match=re.escape(
            "crop5: class 'cell': array is 2-D, expected 3-D (z, y, x)")):
        open_crop(path)


def test_a_boolean_ecs_mask_reads_and_a_boolean_cell_array_is_refused(tmp_path, phantom):
    path = _write(phantom, tmp_path / "a", classes={"cell": phantom.cells, "ecs": phantom.ecs})
    np.testing.assert_array_equal(open_crop(path).ecs, phantom.ecs)
    path = _write(phantom, tmp_path / "b", classes={"cell": phantom.cells > 0,
                                                    "ecs": phantom.ecs.astype(np.uint8)})
    with pytest.raises(CropReadError, match=re.escape(
            "crop5: 'cell' holds bool, expected integer instance ids")):
        open_crop(path)


def test_voxel_counts_are_checked_at_s0_only(tmp_path, phantom):
    """A coarser level's complement_counts are not checked (only s0's are surely its own):
    a wrong count at s1 gives neither an error nor a note, and s1 is s0 strided by 2."""
    path = _write(phantom, tmp_path, levels=2)

    def edit(attrs):
        _annotation(attrs)["complement_counts"]["absent"] = 0
        return attrs
    _array_attrs(path / "cell" / "s1", edit)
    crop = open_crop(path, scale="s1")
    assert crop.metadata["notes"] == ()
    np.testing.assert_array_equal(crop.cells, phantom.cells[::2, ::2, ::2])
    assert crop.metadata["scale"] == "s1"


def test_an_array_without_an_encoding_counts_zero_as_absent(tmp_path, phantom):
    path = _write(phantom, tmp_path)

    def edit(attrs):
        _annotation(attrs).pop("annotation_type")
        return attrs
    _array_attrs(path / "cell" / "s0", edit)
    crop = open_crop(path)
    assert crop.metadata["notes"] == ()
    np.testing.assert_array_equal(crop.cells, phantom.cells)


# --------------------------------------------------------------------------------------------
# What open_crop returns and refuses


def test_the_crop_is_named_by_its_group_even_with_a_trailing_slash(tmp_path, phantom):
    path = _write(phantom, tmp_path)
    assert open_crop(str(path) + "/").name == "crop5"


def test_class_attributes_are_each_arrays_own(tmp_path, phantom):
    path = _write(phantom, tmp_path)
    attrs = open_crop(path).metadata["class_attributes"]
    assert set(attrs) == {"cell", "ecs"}
    counts = {k: _annotation(v)["complement_counts"]["absent"] for k, v in attrs.items()}
    assert counts == {"cell": int(np.count_nonzero(phantom.cells == 0)),
                      "ecs": int(np.count_nonzero(~phantom.ecs))}


def test_an_empty_list_of_ecs_classes_is_refused_by_name(tmp_path, phantom):
    path = _write(phantom, tmp_path)
    with pytest.raises(CropReadError, match=re.escape(
            f"{path}: ecs_classes is empty: name at least one ECS label class")):
        open_crop(path, ecs_classes=())


# --------------------------------------------------------------------------------------------
# sitegen.remote


def _edit_json(path, edit):
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


@pytest.mark.parametrize("zarr_format,ngff,doc", [(3, "0.5", "zarr.json"), (2, "0.4", ".zattrs")])
def test_a_remote_record_follows_the_level_it_reads(http_root, phantom, zarr_format, ngff, doc):
    """The record hashes the documents of the level the build reads: an edit of s1's array
    document moves the s1 record and not the s0 one, and an edit of s0's the other way."""
    from sitegen.remote import metadata_record

    folder, base = http_root
    path = _write(phantom, folder, zarr_format=zarr_format, ngff=ngff, levels=2)
    url = f"{base}/{path.relative_to(folder).as_posix()}"
    classes = ["cell", "ecs"]
    s0, s1 = (metadata_record(url, classes, s) for s in ("s0", "s1"))
    assert s0 != s1

    def mark(data):
        (data["attributes"] if zarr_format == 3 else data)["edited"] = True
    _edit_json(path / "cell" / "s1" / doc, mark)
    assert metadata_record(url, classes, "s1") != s1
    assert metadata_record(url, classes, "s0") == s0
    _edit_json(path / "cell" / "s0" / doc, mark)
    assert metadata_record(url, classes, "s0") != s0


def test_a_remote_record_binds_each_document_to_its_class(http_root, phantom):
    """Two classes whose documents are byte for byte the same are still different classes:
    reading one in place of the other is a change."""
    from sitegen.remote import metadata_record

    folder, base = http_root
    path = _write(phantom, folder, zarr_format=3, ngff="0.5")
    shutil.copytree(path / "ecs", path / "ecs2")
    url = f"{base}/{path.relative_to(folder).as_posix()}"
    assert metadata_record(url, ["cell", "ecs"], "s0") != metadata_record(url, ["cell", "ecs2"], "s0")


def test_remote_options_keep_the_callers_own_client_and_config_settings():
    from sitegen.remote import _options

    mine = {"client_kwargs": {"headers": {"x": "1"}}}
    assert _options("https://example.invalid/crop7", mine, 7.0) == mine
    s3 = _options("s3://bucket/crop7", {"config_kwargs": {"read_timeout": 1}}, 7.0)
    assert s3["config_kwargs"] == {"read_timeout": 1} and s3["anon"] is True


def test_metadata_record_passes_its_options_and_timeout_on(monkeypatch):
    from sitegen import remote

    seen = {}

    def fake(url, classes, scale, *, storage_options=None, timeout_s=60.0):
        seen.update(url=url, classes=classes, scale=scale, storage_options=storage_options,
                    timeout_s=timeout_s)
        return "d" * 32

    monkeypatch.setattr(remote, "metadata_digest", fake)
    options = {"anon": False}
    assert remote.metadata_record("s3://b/crop7", ["cell"], "s1", storage_options=options,
                                  timeout_s=4.0) == {"metadata": "d" * 32}
    assert seen == {"url": "s3://b/crop7", "classes": ["cell"], "scale": "s1",
                    "storage_options": options, "timeout_s": 4.0}


def test_a_permission_error_for_a_document_is_an_absent_document(monkeypatch):
    """s3fs raises PermissionError for a key an anonymous reader may not see (what a bucket
    that hides what it lacks answers): such a document is absent, as for a 404, not an error."""
    import fsspec

    from sitegen.remote import metadata_digest

    held = {"crop7/.zgroup": b'{"zarr_format": 2}', "crop7/.zattrs": b"{}",
            "crop7/cell/.zgroup": b'{"zarr_format": 2}', "crop7/cell/s0/.zarray": b"{}"}

    def fs_answering(missing):
        class Fake:
            def cat(self, paths, on_error):
                assert on_error == "return"
                return {p: held.get(p, missing(p)) for p in paths}
        return Fake()

    digests = []
    for missing in (FileNotFoundError, PermissionError):
        monkeypatch.setattr(fsspec.core, "url_to_fs",
                            lambda url, missing=missing, **kw: (fs_answering(missing), "crop7/"))
        digests.append(metadata_digest("s3://bucket/crop7", ["cell"], "s0"))
    assert digests[0] is not None and digests[0] == digests[1]


def test_a_remote_url_ending_in_a_slash_names_the_same_documents(monkeypatch):
    """metadata_digest asks for ``<crop>/zarr.json``, not ``<crop>//zarr.json``, whatever the
    filesystem's own root keeps of a trailing '/' (an object store holds no key with '//')."""
    import fsspec

    from sitegen.remote import metadata_digest

    held = {"bucket/crop7/zarr.json": b'{"zarr_format": 3, "node_type": "group"}',
            "bucket/crop7/cell/zarr.json": b'{"zarr_format": 3, "node_type": "group"}',
            "bucket/crop7/cell/s0/zarr.json": b'{"zarr_format": 3, "node_type": "array"}'}

    class Fake:
        def cat(self, paths, on_error):
            return {p: held.get(p, FileNotFoundError(p)) for p in paths}

    digests = []
    for root in ("bucket/crop7", "bucket/crop7/"):
        monkeypatch.setattr(fsspec.core, "url_to_fs", lambda url, root=root, **kw: (Fake(), root))
        digests.append(metadata_digest("s3://bucket/crop7/", ["cell"], "s0"))
    assert digests[0] is not None and digests[1] == digests[0]
