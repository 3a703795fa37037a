"""Reading CellMap crops: every zarr / NGFF flavour, local and over HTTP and S3, against the truth
the phantom generator returns."""

from __future__ import annotations

import numpy as np
import pytest

from sitegen import phantoms
from sitegen.io import open_crop

FLAVOURS = [(2, "0.4"), (3, "0.4"), (3, "0.5")]


@pytest.fixture(scope="module")
def slab_phantom():
    return phantoms.make("slabs", gap_nm=48.0, thickness_nm=96.0, width_nm=256.0, voxel_nm=8.0,
                         seed=5)


def _assert_matches(crop, phantom):
    assert crop.shape == phantom.shape
    assert crop.voxel_size_nm == pytest.approx(phantom.voxel_size_nm, rel=0, abs=0)
    # The reader returns the corner of voxel 0; the file holds its centre (NGFF translation).
    assert crop.offset_nm == pytest.approx(phantom.offset_nm, abs=1e-9)
    assert crop.translation_nm == pytest.approx(phantom.translation_nm, abs=1e-9)
    np.testing.assert_array_equal(crop.cells, phantom.cells)
    np.testing.assert_array_equal(crop.ecs, phantom.ecs)
    assert crop.cells.dtype.kind == "u"
    assert set(np.unique(crop.cells)) == set(np.unique(phantom.cells))


@pytest.mark.parametrize("zarr_format,ngff", FLAVOURS)
@pytest.mark.parametrize("voxel_nm", [4.0, 8.0, "4,4,8"])
def test_local_read_matches_truth(tmp_path, zarr_format, ngff, voxel_nm):
    ph = phantoms.make("slabs", gap_nm=48.0, thickness_nm=64.0, width_nm=128.0, voxel_nm=voxel_nm,
                       seed=3)
    path = phantoms.write_crop(ph, tmp_path, dataset="jrc_phantom-1", crop="crop42",
                               zarr_format=zarr_format, ngff=ngff)
    assert path.as_posix().endswith("jrc_phantom-1/jrc_phantom-1.zarr/recon-1/labels/groundtruth/crop42")
    crop = open_crop(path)
    _assert_matches(crop, ph)
    assert crop.name == "crop42"
    assert crop.metadata["zarr_format"] == zarr_format
    assert crop.metadata["ngff_version"] == ngff
    assert crop.metadata["ecs_classes"] == ("ecs",)
    # A non-zero translation, as in the bucket: an offset bug cannot hide behind zeros.
    assert all(o > 0 for o in crop.offset_nm)


def test_file_url_reads_the_same(tmp_path, slab_phantom):
    path = phantoms.write_crop(slab_phantom, tmp_path, dataset="ds", crop="crop1", zarr_format=3,
                               ngff="0.5")
    _assert_matches(open_crop(path.as_uri()), slab_phantom)


def test_coarser_level_has_its_own_voxel_and_offset(tmp_path, slab_phantom):
    path = phantoms.write_crop(slab_phantom, tmp_path, dataset="ds", crop="crop1")
    s1 = open_crop(path, scale="s1")
    assert s1.voxel_size_nm == tuple(2 * v for v in slab_phantom.voxel_size_nm)
    # s1's voxel 0 covers native voxels 0 and 1: same corner as s0.
    assert s1.offset_nm == pytest.approx(slab_phantom.offset_nm, abs=1e-9)


@pytest.mark.parametrize("zarr_format,ngff", FLAVOURS)
def test_http_read_equals_local_read(http_root, slab_phantom, zarr_format, ngff):
    folder, base = http_root
    path = phantoms.write_crop(slab_phantom, folder, dataset="jrc_phantom-2", crop="crop7",
                               zarr_format=zarr_format, ngff=ngff)
    local = open_crop(path)
    url = f"{base}/{path.relative_to(folder).as_posix()}"
    remote = open_crop(url)
    assert remote.url == url
    _assert_matches(remote, slab_phantom)
    np.testing.assert_array_equal(remote.cells, local.cells)
    np.testing.assert_array_equal(remote.ecs, local.ecs)
    assert remote.voxel_size_nm == local.voxel_size_nm
    assert remote.offset_nm == local.offset_nm
    assert remote.metadata["zarr_format"] == zarr_format


def test_ecs_is_the_union_of_the_configured_classes(tmp_path):
    ph = phantoms.make("slabs", gap_nm=64.0, thickness_nm=64.0, width_nm=128.0, voxel_nm=8.0)
    bm = np.zeros_like(ph.ecs)
    bm[ph.ecs] = True
    bm[: bm.shape[0] // 2] &= False
    ecs_only = ph.ecs.copy()
    ecs_only[bm] = False
    classes = {"cell": ph.cells, "ecs": ecs_only.astype(np.uint8), "bm": bm.astype(np.uint8)}
    path = phantoms.write_crop(ph, tmp_path, dataset="ds", crop="crop3", classes=classes)
    np.testing.assert_array_equal(open_crop(path).ecs, ecs_only)
    both = open_crop(path, ecs_classes=("ecs", "bm"))
    np.testing.assert_array_equal(both.ecs, ph.ecs)
    assert both.metadata["ecs_classes"] == ("ecs", "bm")
    # A listed class the crop lacks ('bm' is annotated only where it exists) is skipped.
    path2 = phantoms.write_crop(ph, tmp_path, dataset="ds", crop="crop4")
    assert open_crop(path2, ecs_classes=("ecs", "bm")).metadata["ecs_classes"] == ("ecs",)


def test_s3_read_through_a_loopback_s3_server(tmp_path, slab_phantom):
    """s3:// goes through fsspec/s3fs; moto's server on 127.0.0.1 stands in for the bucket."""
    import moto.server as moto_server  # test extra
    import s3fs
    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    try:
        host, port = server.get_host_and_port()
        endpoint = f"http://{host}:{port}"
        options = {"anon": False, "key": "testing", "secret": "testing",
                   "client_kwargs": {"endpoint_url": endpoint, "region_name": "eu-west-1"}}
        fs = s3fs.S3FileSystem(**options)
        fs.mkdir("phantom-bucket")
        path = phantoms.write_crop(slab_phantom, tmp_path, dataset="jrc_phantom-3", crop="crop9",
                                   zarr_format=2)
        rel = path.relative_to(tmp_path).as_posix()
        fs.put(str(tmp_path / "jrc_phantom-3"), "phantom-bucket/", recursive=True)
        crop = open_crop(f"s3://phantom-bucket/{rel}", storage_options=options)
        _assert_matches(crop, slab_phantom)
    finally:
        server.stop()


def test_phantoms_are_deterministic():
    a = phantoms.make("packed_cells", n_cells=6, size_nm=256.0, gap_nm=32.0, voxel_nm=16.0, seed=9)
    b = phantoms.make("packed_cells", n_cells=6, size_nm=256.0, gap_nm=32.0, voxel_nm=16.0, seed=9)
    c = phantoms.make("packed_cells", n_cells=6, size_nm=256.0, gap_nm=32.0, voxel_nm=16.0, seed=10)
    np.testing.assert_array_equal(a.cells, b.cells)
    assert a.offset_nm == b.offset_nm
    assert not np.array_equal(a.cells, c.cells)


def test_hand_written_ngff_attributes_are_read_by_the_book(tmp_path):
    """The other tests read what sitegen's own writer wrote, so a convention both got wrong would
    pass. Here the metadata is typed out literally from the OME-NGFF 0.4 text: axes z, y, x,
    per-axis scale (8, 4, 2 nm, all different so an axis swap shows) and a translation that is
    the centre of voxel 0. The corner of voxel 0 is then translation - scale / 2."""
    import json

    import zarr

    crop = tmp_path / "jrc_hand-1" / "jrc_hand-1.zarr" / "recon-1" / "labels" / "groundtruth" / "crop7"
    cells = np.zeros((3, 4, 5), np.uint16)
    cells[0, :, :] = 1          # a layer at low z
    cells[:, :, 4] = 2          # a column at high x
    ecs = cells == 0
    zarr.open_group(str(crop), mode="w", zarr_format=2)
    for name, data in (("cell", cells), ("ecs", ecs.astype(np.uint8))):
        group = zarr.open_group(str(crop / name), mode="w", zarr_format=2)
        arr = group.create_array("s0", shape=data.shape, dtype=data.dtype, chunks=(2, 2, 2))
        arr[...] = data
        (crop / name / ".zattrs").write_text(json.dumps({"multiscales": [{
            "version": "0.4",
            "axes": [{"name": a, "type": "space", "unit": "nanometer"} for a in "zyx"],
            "datasets": [{"path": "s0", "coordinateTransformations": [
                {"type": "scale", "scale": [8.0, 4.0, 2.0]},
                {"type": "translation", "translation": [104.0, 52.0, 21.0]},
            ]}],
        }]}))
    got = open_crop(str(crop))
    assert got.voxel_size_nm == (8.0, 4.0, 2.0)
    assert got.translation_nm == (104.0, 52.0, 21.0)
    assert got.offset_nm == (100.0, 50.0, 20.0)
    np.testing.assert_array_equal(got.cells, cells)
    np.testing.assert_array_equal(got.ecs, ecs)


@pytest.mark.parametrize("zarr_format,ngff", FLAVOURS)
def test_data_record_follows_the_read_files_and_survives_a_copy(tmp_path, slab_phantom,
                                                                zarr_format, ngff):
    """The record a build keeps of a local crop (sitegen.io.data_record): its files are the
    crop's and the read classes' metadata and the read level's arrays, nothing of a class or a
    level it does not read; a copy with new modification times keeps the digest and moves the
    stamp; the same crop named by a percent-encoded file:// URL has the same record; a remote
    source has none."""
    import shutil
    import urllib.parse

    from sitegen.io import crop_files, data_changed, data_record

    path = phantoms.write_crop(slab_phantom, tmp_path / "a b", dataset="jrc_phantom-1",
                               crop="crop7", zarr_format=zarr_format, ngff=ngff)
    files = crop_files(str(path), ["cell", "ecs", "absent_class"], "s0")
    names = {f.relative_to(path).as_posix() for f in files}
    assert {n.split("/")[0] for n in names if "/" in n} == {"cell", "ecs"}
    every = {f.relative_to(path).as_posix() for f in path.rglob("*") if f.is_file()}
    expected = {n for n in every if n.count("/") == 0
                or (n.split("/")[0] in ("cell", "ecs")
                    and (n.count("/") == 1 or n.split("/")[1] == "s0"))}
    assert names == expected
    assert any("/s0/" in n and not n.endswith((".zarray", ".zattrs", "zarr.json")) for n in names)
    assert not any(n.split("/")[1:2] == ["s1"] for n in names)

    record = data_record(str(path), ["cell", "ecs"], "s0")
    copy = tmp_path / "copy" / path.name
    shutil.copytree(path, copy, copy_function=shutil.copy)  # new modification times
    moved = data_record(str(copy), ["cell", "ecs"], "s0")
    assert moved["digest"] == record["digest"] and moved["stamp"] != record["stamp"]
    url = "file://" + urllib.parse.quote(str(path))
    assert "%20" in url and data_record(url, ["cell", "ecs"], "s0") == record
    assert data_record("http://127.0.0.1:9/x/crop7", ["cell"], "s0") is None
    assert data_record("s3://bucket/x/crop7", ["cell"], "s0") is None
    # A folder this process cannot see (a cluster's workers mount it): nothing to compare, so
    # the build keeps the crop's results rather than finding it changed on every run.
    assert data_record(str(tmp_path / "elsewhere" / "crop7"), ["cell"], "s0") is None
    assert data_changed(str(tmp_path / "elsewhere" / "crop7"), ["cell"], "s0", record) == (
        False, None)


def test_data_record_sees_what_zarr_reads_and_nothing_else(tmp_path, slab_phantom):
    """The record follows the files zarr reads, and no other: v2's consolidated metadata (which
    zarr reads in place of the rest), chunks behind a linked folder; not a Finder .DS_Store, a
    named pipe (which would block a read) or a folder that is no zarr group (emptied)."""
    import os
    import shutil

    import zarr

    from sitegen.io import crop_files, data_changed, data_record

    classes, scale = ["cell", "ecs"], "s0"
    v2 = phantoms.write_crop(slab_phantom, tmp_path / "v2", dataset="jrc_phantom-1",
                             crop="crop7", zarr_format=2, ngff="0.4")
    zarr.consolidate_metadata(str(v2))
    record = data_record(str(v2), classes, scale)
    meta = v2 / ".zmetadata"
    meta.write_text(meta.read_text().replace('"scale"', '"scale" ', 1))
    assert data_changed(str(v2), classes, scale, record)[0]

    v3 = phantoms.write_crop(slab_phantom, tmp_path / "v3", dataset="jrc_phantom-1",
                             crop="crop7", zarr_format=3, ngff="0.5")
    chunks = v3 / "cell" / scale / "c"
    assert chunks.is_dir()
    before = data_record(str(v3), classes, scale)
    shutil.move(str(chunks), str(tmp_path / "elsewhere"))
    chunks.symlink_to(tmp_path / "elsewhere", target_is_directory=True)
    listed = crop_files(str(v3), classes, scale)
    assert any(p.parent != chunks and chunks in p.parents for p in listed)
    assert data_record(str(v3), classes, scale)["digest"] == before["digest"]
    # A loop of links is walked once.
    (tmp_path / "elsewhere" / "loop").symlink_to(tmp_path / "elsewhere", target_is_directory=True)
    assert data_record(str(v3), classes, scale)["digest"] == before["digest"]
    one = next(p for p in sorted((tmp_path / "elsewhere").rglob("*")) if p.is_file())
    one.write_bytes(one.read_bytes()[::-1])
    assert data_changed(str(v3), classes, scale, before)[0]

    record = data_record(str(v3), classes, scale)
    (v3 / "cell" / scale / ".DS_Store").write_bytes(b"finder")
    os.mkfifo(v3 / "cell" / scale / "pipe")
    assert data_record(str(v3), classes, scale) == record
    assert data_changed(str(v3), classes, scale, record) == (False, None)

    empty = tmp_path / "emptied" / "crop7"
    empty.mkdir(parents=True)
    assert crop_files(str(empty), classes, scale) is None


def test_data_record_names_each_file_and_lists_them_in_one_order(tmp_path, slab_phantom):
    """The digest binds each file's bytes to its name (a chunk renamed is a change), the
    files come sorted (a copy whose folders list in another order keeps its digest), a dangling
    link is no file of the crop (it cannot be stat'ed), and a dot-folder (a snapshot) is not
    walked."""
    from sitegen.io import crop_files, data_changed, data_record

    classes, scale = ["cell", "ecs"], "s0"
    path = phantoms.write_crop(slab_phantom, tmp_path, dataset="jrc_phantom-1", crop="crop7",
                               zarr_format=2, ngff="0.4")
    listed = crop_files(str(path), classes, scale)
    assert listed == sorted(listed)
    record = data_record(str(path), classes, scale)
    level = path / "cell" / scale
    (level / "dangling").symlink_to(tmp_path / "nowhere")
    (level / ".snapshot").mkdir()
    (level / ".snapshot" / "0.0.0").write_bytes(b"old")
    assert data_record(str(path), classes, scale)["digest"] == record["digest"]
    # A chunk moved to another place of the array: the same bytes under another name.
    chunk = next(p for p in sorted(level.iterdir()) if p.is_file() and p.name[0].isdigit())
    chunk.rename(chunk.with_name(chunk.name + "9"))
    assert data_changed(str(path), classes, scale, record)[0]


def test_a_mask_without_an_encoding_takes_every_non_zero_value_as_present():
    """semantic_mask: 'Without an encoding, any non-zero value is taken as present', negative
    ones of a signed array too; an encoding's absent and unknown values are not present."""
    from sitegen.io import semantic_mask

    data = np.array([-1, 0, 1, 2, 255], dtype=np.int16)
    assert semantic_mask(data, {}).tolist() == [True, False, True, True, True]
    encoded = {"cellmap": {"annotation": {"annotation_type": {"encoding": {"unknown": 255}}}}}
    assert semantic_mask(data, encoded).tolist() == [True, False, True, True, False]
