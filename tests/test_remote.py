"""What a build keeps of a remote crop to tell whether its data changed (sitegen.remote), over a
loopback HTTP server standing in for the bucket."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest

from sitegen import phantoms
from sitegen.io import open_crop


@contextlib.contextmanager
def _moto_bucket(bucket: str):
    """moto's S3 server on 127.0.0.1 with ``bucket`` made, standing in for the CellMap bucket:
    yields an s3fs filesystem on it and the storage options that reach it."""
    import moto.server as moto_server  # test extra
    import s3fs

    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    try:
        host, port = server.get_host_and_port()
        options = {"anon": False, "key": "testing", "secret": "testing",
                   "client_kwargs": {"endpoint_url": f"http://{host}:{port}",
                                     "region_name": "eu-west-1"}}
        fs = s3fs.S3FileSystem(**options)
        fs.mkdir(bucket)  # moto's buckets outlive its server: each test names its own
        yield fs, options
    finally:
        server.stop()

FLAVOURS = [(2, "0.4"), (3, "0.4"), (3, "0.5")]


@pytest.fixture(scope="module")
def slab_phantom():
    return phantoms.make("slabs", gap_nm=48.0, thickness_nm=96.0, width_nm=256.0, voxel_nm=8.0,
                         seed=5)


@pytest.mark.parametrize("zarr_format,ngff", FLAVOURS)
def test_a_remote_crop_is_recorded_by_its_metadata_documents(http_root, slab_phantom,
                                                            zarr_format, ngff):
    """A remote crop's record hashes its metadata documents as the
    server sends them: a mirror under another path has the same record; an annotation edit
    re-exported with its attributes (CellMap's voxel counts move), a class added, and the crop
    gone are changes; an edit of a chunk alone, behind unchanged documents, is not seen (the
    chunks are not fetched, README)."""
    import shutil

    import zarr

    from sitegen.remote import metadata_record

    folder, base = http_root
    classes = ["cell", "ecs", "bm"]

    def write(where, ecs=None, bm=None):
        arrays = {"cell": slab_phantom.cells, "ecs": (slab_phantom.ecs if ecs is None else ecs)}
        if bm is not None:
            arrays["bm"] = bm
        path = phantoms.write_crop(slab_phantom, folder / where, dataset="jrc_phantom-1",
                                   crop="crop7", zarr_format=zarr_format, ngff=ngff,
                                   classes={k: v.astype(np.uint8) if v.dtype == bool else v
                                            for k, v in arrays.items()})
        return path, f"{base}/{path.relative_to(folder).as_posix()}"

    path, url = write("a")
    record = metadata_record(url, classes, "s0")
    assert set(record) == {"metadata"}
    assert metadata_record(write("mirror")[1], classes, "s0") == record
    assert metadata_record(url, classes, "s0") == record

    # A chunk rewritten alone, its voxel counts kept (an ECS voxel and a voxel outside the ECS
    # swap values; the read's count check passes), behind unchanged documents: not seen.
    ecs = zarr.open_array(str(path / "ecs" / "s0"), mode="r+")
    swapped = ecs[:]
    inside, outside = np.argwhere(swapped == 1)[0], np.argwhere(swapped == 0)[0]
    swapped[tuple(inside)], swapped[tuple(outside)] = 0, 1
    ecs[:] = swapped
    assert not np.array_equal(open_crop(url).ecs, slab_phantom.ecs)
    assert metadata_record(url, classes, "s0") == record

    # The annotation re-exported: fewer ECS voxels, and the array's counts say so.
    edited = slab_phantom.ecs.copy()
    edited[: edited.shape[0] // 2] = False
    shutil.rmtree(folder / "a")
    write("a", ecs=edited)
    assert metadata_record(url, classes, "s0") != record

    # A class added where the build reads it.
    shutil.rmtree(folder / "a")
    write("a", bm=np.zeros_like(slab_phantom.ecs))
    assert metadata_record(url, classes, "s0") != record

    # The crop gone from that address (moved, or the path mistyped): no document at all, no
    # record; a build keeps its results, unverified, as for a local crop not where it was.
    shutil.rmtree(folder / "a")
    assert metadata_record(url, classes, "s0") is None


def test_a_remote_record_raises_when_the_server_cannot_answer(http_root, slab_phantom):
    """No server, or one that answers with an error: the record raises one of remote.REMOTE_ERRORS
    (what a build catches to keep the crop's results unverified), never a record of nothing."""
    import http.server
    import threading

    from sitegen.remote import REMOTE_ERRORS, metadata_record

    with pytest.raises(REMOTE_ERRORS):
        metadata_record("http://127.0.0.1:9/jrc_phantom-1/crop7", ["cell"], "s0", timeout_s=5)

    class Failing(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 - the base class's name
            self.send_error(503, "busy")

        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Failing)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        with pytest.raises(REMOTE_ERRORS):
            metadata_record(f"http://127.0.0.1:{server.server_address[1]}/ds/crop7", ["cell"], "s0",
                        timeout_s=5)
    finally:
        server.shutdown()
        server.server_close()


def test_an_s3_crop_is_recorded_the_same_way(tmp_path, slab_phantom):
    """Through s3fs, with moto's server on 127.0.0.1 standing in for the bucket: a key the
    bucket lacks is an absent document (not an error), a URL with a trailing '/' is the same
    crop, a re-export with an edit is a change, and the same bytes uploaded again are not."""
    from sitegen.remote import metadata_record

    with _moto_bucket("record-bucket") as (fs, options):

        def upload(ecs):
            local = tmp_path / "export"
            if local.exists():
                import shutil
                shutil.rmtree(local)
            path = phantoms.write_crop(slab_phantom, local, dataset="jrc_phantom-3", crop="crop9",
                                       zarr_format=2, classes={"cell": slab_phantom.cells,
                                                               "ecs": ecs.astype(np.uint8)})
            if fs.exists("record-bucket/jrc_phantom-3"):
                fs.rm("record-bucket/jrc_phantom-3", recursive=True)
            fs.put(str(local / "jrc_phantom-3"), "record-bucket/", recursive=True)
            return f"s3://record-bucket/{path.relative_to(local).as_posix()}"

        url = upload(slab_phantom.ecs)
        record = metadata_record(url, ["cell", "ecs", "bm"], "s0", storage_options=options)
        # A catalog URL ending in '/' names the same group (S3 keys of 'crop9//zarr.json' would
        # all be absent, and every change unseen).
        assert metadata_record(url + "/", ["cell", "ecs", "bm"], "s0",
                               storage_options=options) == record
        assert metadata_record(upload(slab_phantom.ecs), ["cell", "ecs", "bm"], "s0",
                               storage_options=options) == record
        edited = slab_phantom.ecs.copy()
        edited[: edited.shape[0] // 2] = False
        assert metadata_record(upload(edited), ["cell", "ecs", "bm"], "s0",
                               storage_options=options) != record


def test_each_document_counts_the_crop_groups_and_the_class_groups_too(http_root, slab_phantom):
    """Not only the arrays' documents: an edit of the crop group's attributes, of a class
    group's multiscales (its voxel size) or of zarr v2's consolidated metadata alone is a
    change of the record."""
    import json

    import zarr

    from sitegen.remote import metadata_record

    folder, base = http_root
    classes = ["cell", "ecs"]
    for fmt, ngff in ((2, "0.4"), (3, "0.5")):
        path = phantoms.write_crop(slab_phantom, folder / f"v{fmt}", dataset="jrc_phantom-1",
                                   crop="crop7", zarr_format=fmt, ngff=ngff)
        url = f"{base}/{path.relative_to(folder).as_posix()}"
        if fmt == 2:
            zarr.consolidate_metadata(str(path))
        documents = ([path / ".zattrs", path / "ecs" / ".zattrs", path / ".zmetadata"] if fmt == 2
                     else [path / "zarr.json", path / "ecs" / "zarr.json"])
        for document in documents:
            before = metadata_record(url, classes, "s0")
            text = document.read_text()
            data = json.loads(text)
            (data["attributes"] if fmt == 3 else data)["edited"] = document.name
            document.write_text(json.dumps(data))
            assert metadata_record(url, classes, "s0") != before, document
            document.write_text(text)
            assert metadata_record(url, classes, "s0") == before, document


def test_a_bucket_that_answers_403_for_what_it_lacks_is_read_as_one_that_answers_404(tmp_path,
                                                                                     slab_phantom):
    """A public bucket that does not let anonymous readers list it answers 403 for a key it
    does not hold: such documents are absent, as a 404 says, so the record is the same as from
    a server that answers 404 (a v2 crop, whose zarr.json is asked for first, included)."""
    import functools
    import http.server
    import threading

    from conftest import _QuietHandler
    from sitegen.remote import metadata_record

    path = phantoms.write_crop(slab_phantom, tmp_path, dataset="jrc_phantom-1", crop="crop7",
                               zarr_format=2, ngff="0.4")
    rel = path.relative_to(tmp_path).as_posix()

    class Forbidding(_QuietHandler):
        def send_error(self, code, message=None, explain=None):
            super().send_error(403 if code == 404 else code, "AccessDenied")

    records = []
    for handler in (_QuietHandler, Forbidding):
        server = http.server.ThreadingHTTPServer(
            ("127.0.0.1", 0), functools.partial(handler, directory=str(tmp_path)))
        threading.Thread(target=server.serve_forever, daemon=True).start()
        try:
            records.append(metadata_record(f"http://127.0.0.1:{server.server_address[1]}/{rel}",
                                           ["cell", "ecs", "bm"], "s0", timeout_s=10))
        finally:
            server.shutdown()
            server.server_close()
    assert records[0] == records[1]


def test_an_s3_endpoint_out_of_reach_raises_a_remote_error_and_options_carry_the_timeouts():
    """botocore's own error for an endpoint nobody answers is one of REMOTE_ERRORS (what the
    build catches); the options read with the configured timeout, and S3 anonymously unless
    the caller says otherwise."""
    from sitegen.remote import REMOTE_ERRORS, _options, metadata_record

    options = {"anon": True, "client_kwargs": {"endpoint_url": "http://127.0.0.1:9"},
               "config_kwargs": {"connect_timeout": 2, "retries": {"max_attempts": 1}}}
    with pytest.raises(REMOTE_ERRORS):
        metadata_record("s3://bucket/ds/crop7", ["cell"], "s0", storage_options=options)
    http_options = _options("https://example.invalid/crop7", None, 7.0)
    timeout = http_options["client_kwargs"]["timeout"]
    assert (timeout.sock_connect, timeout.sock_read, timeout.total) == (7.0, 7.0, None)
    s3 = _options("s3://bucket/crop7", None, 7.0)
    assert s3["anon"] is True and s3["config_kwargs"] == {"connect_timeout": 7.0,
                                                           "read_timeout": 7.0}
    assert _options("s3://bucket/crop7", {"anon": False}, 7.0)["anon"] is False


def test_an_s3_endpoint_out_of_reach_is_a_server_that_cannot_be_reached(tmp_path, slab_phantom):
    """botocore's error for an endpoint nobody answers (EndpointConnectionError, a branch of
    its tree apart from the read timeouts) is a connection failure: a build looks at such a
    bucket once instead of reading each of its crops (about 11 s a crop with botocore's own
    retries, measured on a closed loopback port). A bucket that answers, with moto's server on
    127.0.0.1, is reachable, whether it holds the crop or not."""
    import socket

    import botocore.exceptions

    from sitegen.remote import connection_failure, unreachable_servers

    spare = socket.socket()
    spare.bind(("127.0.0.1", 0))
    closed = f"http://127.0.0.1:{spare.getsockname()[1]}"
    spare.close()
    options = {"anon": True, "client_kwargs": {"endpoint_url": closed},
               "config_kwargs": {"connect_timeout": 2, "retries": {"max_attempts": 1}}}
    urls = ["s3://bucket/ds/crop1", "s3://bucket/ds/crop2"]
    found = unreachable_servers(urls, ["cell"], "s0", storage_options=options)
    assert list(found) == ["s3://bucket"]
    url, exc = found["s3://bucket"]
    assert url == "s3://bucket/ds/crop1"
    assert isinstance(exc, botocore.exceptions.EndpointConnectionError) and connection_failure(exc)
    assert not isinstance(exc, botocore.exceptions.HTTPClientError)   # the branch once missed

    with _moto_bucket("reach-bucket") as (fs, options):
        phantoms.write_crop(slab_phantom, tmp_path / "export", dataset="ds", crop="crop1")
        fs.put(str(tmp_path / "export" / "ds"), "reach-bucket/", recursive=True)
        held = "s3://reach-bucket/ds/ds.zarr/recon-1/labels/groundtruth/crop1"
        assert unreachable_servers([held, "s3://reach-bucket/ds/nothing-here"], ["cell"], "s0",
                                   storage_options=options) == {}


def test_an_s3_crop_out_of_reach_fails_with_one_line_and_no_tracebacks_at_exit(tmp_path):
    """zarr asks for a crop group's documents concurrently and abandons the others at the first
    error; with s3fs those abandoned requests printed three "Exception ignored" tracebacks when
    the process ended, after the build's one-line reason. The reader now asks once first
    (sitegen.io._reach). Only a fresh process shows what is printed at exit."""
    import subprocess
    import sys

    script = (
        "from sitegen.io import open_crop, CropReadError\n"
        "options = {'anon': True, 'client_kwargs': {'endpoint_url': 'http://127.0.0.1:9'},\n"
        "           'config_kwargs': {'connect_timeout': 2, 'retries': {'max_attempts': 1}}}\n"
        "try:\n"
        "    open_crop('s3://bucket/ds/crop7', storage_options=options)\n"
        "except CropReadError as exc:\n"
        "    print(exc)\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("s3://bucket/ds/crop7: cannot open the crop group "
                                  "(EndpointConnectionError: "), done.stdout
    assert "Exception ignored" not in done.stderr and "Traceback" not in done.stderr, done.stderr


@pytest.mark.parametrize("answers, raises", [
    ((ConnectionError("refused"),) * 3, True),
    ((ConnectionError("refused"), FileNotFoundError("zarr.json"), FileNotFoundError(".zattrs")), False),
    ((PermissionError("403"),) * 3, False),
    ((ConnectionError("refused"), b"{}", b"{}"), False),
])
def test_REV_reach_raises_only_when_the_server_answers_no_document(monkeypatch, answers, raises):
    """_reach raises the server's error only where all three documents failed, and none for
    being absent (404) or withheld (403, which a bucket that is not listable says of a key it
    lacks): those are left to zarr."""
    import fsspec

    from sitegen import io as sio

    class Fake:
        def cat(self, paths, on_error):
            return dict(zip(paths, answers))

    monkeypatch.setattr(fsspec.core, "url_to_fs", lambda url, **kw: (Fake(), "bucket/crop7/"))
    if raises:
        with pytest.raises(ConnectionError):
            sio._reach("s3://bucket/crop7/", {})
    else:
        sio._reach("s3://bucket/crop7/", {})


class _Stalling:
    """A loopback file server of ``folder`` that records every path asked of it and answers
    nothing, for longer than the reader's timeout, to a path that names a crop in ``stall``."""

    def __init__(self, folder, stall, delay_s=3.0):
        import functools
        import http.server
        import threading
        import time

        seen = self.seen = []

        class Handler(http.server.SimpleHTTPRequestHandler):
            def log_message(self, format, *args):  # noqa: A002 - the base class's name
                pass

            def list_directory(self, path):
                self.send_error(404, "no listing")

            def do_GET(self):
                seen.append(self.path)
                if any(f"/{crop}/" in f"{self.path}/" for crop in stall):
                    time.sleep(delay_s)
                    return
                super().do_GET()

        class Server(http.server.ThreadingHTTPServer):
            daemon_threads = True
            request_queue_size = 128

        self._server = Server(("127.0.0.1", 0), functools.partial(Handler, directory=str(folder)))
        threading.Thread(target=self._server.serve_forever, daemon=True).start()
        self.base = f"http://127.0.0.1:{self._server.server_address[1]}"

    def close(self):
        self._server.shutdown()
        self._server.server_close()


def _remote_project(tmp_path, rows):
    cfg = tmp_path / "sitegen.toml"
    (tmp_path / "crops.csv").write_text("crop,dataset,tissue,prep,region_group,anatomy,source\n"
                                        + "".join(rows))
    cfg.write_text('[paths]\ncatalog = "crops.csv"\nphantom_cache = "cache"\n'
                   '[data]\nread_timeout_s = 1.0\n')
    return cfg


def test_a_server_out_of_reach_fails_its_crops_in_one_look(tmp_path, capsys):
    """A server that answers nothing (stalling on every path), and a port where no server
    listens: each is looked at once, with two of its crops' metadata, and its other crops are
    not read at all, where each used to wait out the read timeout twice over (about 2 s a
    crop here, 2 min a crop at the default 60 s: hours for an offline study). The phantom
    crop is analysed; the log says each server's reason once."""
    import socket

    from sitegen.cli import main

    silent = _Stalling(tmp_path, stall=[f"crop{i}" for i in range(1, 5)])
    spare = socket.socket()
    spare.bind(("127.0.0.1", 0))
    closed = f"http://127.0.0.1:{spare.getsockname()[1]}"
    spare.close()
    path = "ds.zarr/recon-1/labels/groundtruth"
    rows = [f"crop{i},ds,Liver,Chemical,,a,{silent.base}/{path}/crop{i}\n" for i in range(1, 5)]
    rows += [f"crop{i},ds,Liver,Chemical,,a,{closed}/{path}/crop{i}\n" for i in (5, 6)]
    rows += ["crop7,ph,Liver,Rapid HPF,,a,phantom:sphere?radius_nm=96&margin_nm=32&voxel_nm=16\n"]
    try:
        assert main(["build", "--config", str(_remote_project(tmp_path, rows))]) == 1
    finally:
        silent.close()
    err = capsys.readouterr().err
    asked = {p.split("/groundtruth/")[1].split("/")[0] for p in silent.seen}
    assert asked == {"crop1", "crop2"}, silent.seen
    # The wait is said before it begins: at the default 60 s a stalling server held the log
    # still for two minutes, and the build looked hung.
    ask = ("analysis: asking 2 server(s) for their stale crops first ("
           + ", ".join(sorted([silent.base, closed]))
           + "); one that does not answer within [data] read_timeout_s = 1 s is given up")
    assert ask in err and err.index(ask) < err.index("could not be reached"), err
    assert (f"analysis: the server {silent.base} could not be reached (SocketTimeoutError: "
            "Timeout on reading data from socket, [data] read_timeout_s = 1 s); its 4 stale "
            "crop(s) are not read: crop1, crop2, crop3, crop4") in err
    # A refusal is no wait: the timeout is not named beside it, nor aiohttp's "ssl:default",
    # which a plain http:// server has nothing to do with.
    refused = next(line for line in err.splitlines()
                   if line.startswith(f"analysis: the server {closed} could not be reached "))
    assert "(ClientConnectorError: Cannot connect to host 127.0.0.1:" in refused, refused
    assert "read_timeout_s" not in refused and "ssl:" not in refused, refused
    assert "FAILED" not in err                       # said once per server, not per crop
    assert "crop7: cell 1," in err
    assert (f"  4 of them for one reason: its server {silent.base} could not be reached "
            "(SocketTimeoutError: Timeout on reading data from socket); none of the 4 stale "
            "crop(s) it holds was read, and a later build tries them again (crop1, crop2, "
            "crop3, crop4)") in err
    assert "  2 of them for one reason: its server " in err


def test_a_server_that_stalls_on_one_crop_is_still_read_for_the_others(tmp_path, capsys,
                                                                       slab_phantom):
    """The first crop's metadata never comes, the second's does: the server is reachable, the
    second crop is analysed, and the first fails on its own, with its own reason."""
    from sitegen.cli import main

    folder = tmp_path / "bucket"
    for crop in ("crop1", "crop2"):
        phantoms.write_crop(slab_phantom, folder, dataset="ds", crop=crop)
    server = _Stalling(folder, stall=["crop1"])
    path = "ds/ds.zarr/recon-1/labels/groundtruth"
    rows = [f"{crop},ds,Liver,Chemical,,a,{server.base}/{path}/{crop}\n"
            for crop in ("crop1", "crop2")]
    try:
        assert main(["build", "--config", str(_remote_project(tmp_path, rows))]) == 1
    finally:
        server.close()
    err = capsys.readouterr().err
    assert "could not be reached" not in err
    assert "crop2: cell " in err
    assert f"crop1: FAILED: {server.base}/{path}/crop1: " in err and "Timeout" in err


@pytest.mark.parametrize("name,kw", [
    ("EndpointConnectionError", {"endpoint_url": "http://127.0.0.1:1"}),
    ("ConnectTimeoutError", {"endpoint_url": "http://127.0.0.1:1"}),
    ("ProxyConnectionError", {"proxy_url": "http://127.0.0.1:1"}),
    ("ReadTimeoutError", {"endpoint_url": "http://127.0.0.1:1"}),
    ("ConnectionClosedError", {"endpoint_url": "http://127.0.0.1:1"}),
])
def test_each_of_botocores_connection_errors_is_a_connection_failure(name, kw):
    """Both branches of botocore's tree (ConnectionError: refused, timed out, a proxy out of
    reach; HTTPClientError: a read that timed out, a connection closed), and not an error the
    server's answer or the client's own set-up gives."""
    import botocore.exceptions

    from sitegen.remote import connection_failure

    assert connection_failure(getattr(botocore.exceptions, name)(**kw))
    assert not connection_failure(botocore.exceptions.NoCredentialsError())


def test_the_em_volume_beside_a_bucket_crop_is_found_by_its_group_document():
    """SPEC section 4: a dataset's EM is recon-1/em/fibsem-uint8, or -uint16, or -int16. Over an
    S3 server (moto on 127.0.0.1) standing in for the bucket: a dataset with only a 16-bit
    volume (a v2 group, .zattrs) gives that one; with an 8-bit volume too (a v3 group,
    zarr.json) the 8-bit one, looked for first; with none of them "" (the link then has no EM
    layer); a URL outside the CellMap layout None."""
    from sitegen.remote import em_array

    with _moto_bucket("em-lookup") as (fs, options):
        recon = "em-lookup/jrc_x-1/jrc_x-1.zarr/recon-1"
        crop = f"s3://{recon}/labels/groundtruth/crop7"
        fs.pipe(f"{recon}/labels/groundtruth/crop7/.zgroup", b'{"zarr_format": 2}')
        assert em_array(crop, storage_options=options) == ""
        fs.pipe(f"{recon}/em/fibsem-uint16/.zattrs", b"{}")
        assert em_array(crop, storage_options=options) == "recon-1/em/fibsem-uint16"
        assert em_array(crop + "/", storage_options=options) == "recon-1/em/fibsem-uint16"
        fs.pipe(f"{recon}/em/fibsem-uint8/zarr.json", b'{"zarr_format": 3, "node_type": "group"}')
        assert em_array(crop, storage_options=options) == "recon-1/em/fibsem-uint8"
        assert em_array("s3://em-lookup/jrc_x-1/crop7", storage_options=options) is None


def test_the_em_lookup_over_http_reads_a_404_as_absent(http_root):
    """The same over the loopback HTTP server, where an absent document is a 404: a signed
    16-bit volume alone is found; a server that answers nothing is an error, not 'none'."""
    from sitegen.remote import REMOTE_ERRORS, em_array

    folder, base = http_root
    recon = folder / "jrc_y-1" / "jrc_y-1.zarr" / "recon-1"
    (recon / "labels" / "groundtruth" / "crop3").mkdir(parents=True)
    crop = f"{base}/jrc_y-1/jrc_y-1.zarr/recon-1/labels/groundtruth/crop3"
    assert em_array(crop) == ""
    (recon / "em" / "fibsem-int16").mkdir(parents=True)
    (recon / "em" / "fibsem-int16" / ".zgroup").write_text('{"zarr_format": 2}')
    assert em_array(crop) == "recon-1/em/fibsem-int16"
    with pytest.raises(REMOTE_ERRORS):
        em_array("http://127.0.0.1:9/jrc_y-1/jrc_y-1.zarr/recon-1/labels/groundtruth/crop3",
                 timeout_s=2.0)
