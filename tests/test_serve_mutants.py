"""Rules of ``sitegen serve`` pinned by a mutation review (sitegen/render/serve.py, the serve
verb of sitegen/cli.py): what is watched, what a snapshot holds, where the live-reload tag goes,
what the server answers, how it treats failures, and what the page script does.

Every server here binds 127.0.0.1 on a free port and is stopped and joined before its test ends.
"""

from __future__ import annotations

import gc
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
import warnings
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import missing_tool  # noqa: E402
from site_demo import STUDY_CATALOG, site_config, wait_for  # noqa: E402

from sitegen.render import serve as serve_mod  # noqa: E402
from sitegen.render.serve import inject_live_reload, serve, snapshot, watched_paths  # noqa: E402


def _wait_for(predicate, timeout_s: float = 20.0) -> bool:
    return wait_for(predicate, timeout_s)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Serving:
    """serve() with a builder on a free port in a thread; ``close()`` stops and joins it."""

    def __init__(self, config, builder, port: int = 0, poll_s: float = 0.05, **options):
        self.stop, self.ready, self.result = threading.Event(), [], []
        self.error: list[BaseException] = []

        def run():
            try:
                self.result.append(serve(config, port, builder=builder, stop=self.stop,
                                         poll_s=poll_s, on_ready=self.ready.append, **options))
            except BaseException as exc:  # noqa: BLE001 - reported by the test
                self.error.append(exc)

        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()
        assert _wait_for(lambda: bool(self.ready) or bool(self.result) or bool(self.error))
        self.url = (self.ready or [None])[0]

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=10)
        assert not self.thread.is_alive()


def _unclosed_listener(caught, port: int) -> list[str]:
    """The unclosed-socket warnings, among ``caught``, of a socket on 127.0.0.1:``port``."""
    return [str(w.message) for w in caught if issubclass(w.category, ResourceWarning)
            and f"laddr=('127.0.0.1', {port})" in str(w.message)]


def _site_builder(site: Path, calls: list):
    def build():
        calls.append(1)
        (site / "sub").mkdir(parents=True, exist_ok=True)
        (site / "index.html").write_text("<html><body><p>home</p></body></html>")
        (site / "sub" / "index.html").write_text("<html><body><p>sub page</p></body></html>")
        (site / "style.css").write_text("p { color: red }")
    return build


def _project_page(tmp_path, text: str):
    """A project whose index page holds ``text``, and a stand-in site builder: (config, the
    page, the builder's calls, the builder)."""
    config = site_config(tmp_path)
    page = config.root / "content" / "pages" / "index.md"
    page.parent.mkdir(parents=True)
    page.write_text(text)
    calls: list = []
    return config, page, calls, _site_builder(config.path("site"), calls)


def _assert_one_edit_rebuilds_once(config, builder, page: Path, calls: list, capsys) -> None:
    """Serve with ``builder``, edit ``page`` once, and see exactly one rebuild follow it."""
    server = _Serving(config, builder)
    try:
        time.sleep(0.3)
        page.write_text("two, edited\n")
        assert _wait_for(lambda: len(calls) >= 2)
        time.sleep(0.6)  # a dozen polls
    finally:
        server.close()
    assert calls == [1, 1]
    assert capsys.readouterr().err.count("rebuilding") == 1


@pytest.fixture(scope="module")
def running(tmp_path_factory):
    """One server of a tiny site (a page, a folder with its own page, a stylesheet)."""
    root = tmp_path_factory.mktemp("serve")
    config = site_config(root)
    calls: list = []
    server = _Serving(config, _site_builder(config.path("site"), calls))
    assert server.url is not None, server.error
    yield server
    server.close()


# --- what is watched, what a snapshot holds -------------------------------------------------------

def test_watched_paths_include_sitegens_own_content_and_templates(tmp_path):
    """The module docstring: content/ and templates/ of the project *and sitegen's own, which
    they override*, are watched."""
    from sitegen.render.site import REPO_ROOT

    watched = {p.resolve() for p in watched_paths(site_config(tmp_path))}
    assert (REPO_ROOT / "content").resolve() in watched
    assert (REPO_ROOT / "templates").resolve() in watched


def test_watched_paths_name_each_folder_once():
    """A project rooted at sitegen's own checkout: its content/ is sitegen's, watched (and
    listed in the startup line) once."""
    from sitegen.render.site import REPO_ROOT

    watched = [p.resolve() for p in watched_paths(site_config(REPO_ROOT))]
    assert len(watched) == len(set(watched))


def test_snapshot_holds_files_not_folders(tmp_path):
    """A snapshot is of *every file*: a folder (whose time changes when an editor drops a
    temporary file in it) is no entry."""
    (tmp_path / "pages").mkdir()
    (tmp_path / "pages" / "a.md").write_text("x")
    assert list(snapshot([tmp_path])) == [str(tmp_path / "pages" / "a.md")]


def test_snapshot_sees_a_same_size_edit_by_its_time(tmp_path):
    """(mtime_ns, size): an edit that keeps the size ("one" -> "two") shows by its time."""
    page = tmp_path / "a.md"
    page.write_text("one")
    first = snapshot([tmp_path])
    page.write_text("two")
    stamp = page.stat().st_mtime_ns + 10**9
    os.utime(page, ns=(stamp, stamp))
    assert snapshot([tmp_path]) != first


def test_snapshot_of_a_file_is_that_file(tmp_path):
    """A watched path may be a file (the catalog): its snapshot holds it."""
    catalog = tmp_path / "crops.csv"
    catalog.write_text("crop\n")
    assert list(snapshot([catalog])) == [str(catalog)]


def test_a_file_removed_between_listing_and_stat_is_left_for_the_next_poll(tmp_path,
                                                                           monkeypatch):
    """A file that vanishes between the listing and its stat (an editor's save) is skipped, not
    an error that would stop the preview."""
    import pathlib

    gone = tmp_path / "b.md"
    gone.write_text("x")
    (tmp_path / "a.md").write_text("x")
    real_stat = pathlib.Path.stat
    seen = {"n": 0}

    def flaky_stat(self, *args, **kwargs):
        if self.name == "b.md":
            seen["n"] += 1
            if seen["n"] > 1:  # listed (and found a file), then removed before its stat
                raise FileNotFoundError(2, "No such file or directory", str(self))
        return real_stat(self, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "stat", flaky_stat)
    assert list(snapshot([tmp_path])) == [str(tmp_path / "a.md")]


# --- the live-reload tag -------------------------------------------------------------------------

def test_the_tag_goes_before_an_upper_case_body_end():
    """HTML tags are case-insensitive: a page closed by </BODY> gets the tag before it."""
    page = b"<HTML><BODY><p>x</p></BODY></HTML>"
    out = inject_live_reload(page, 2)
    assert out.endswith(b"</script></BODY></HTML>")
    assert out.startswith(b"<HTML><BODY><p>x</p><script")


def test_the_tag_goes_before_a_body_end_at_the_very_start():
    """'before its last </body>': a </body> at offset 0 is still found."""
    out = inject_live_reload(b"</body>", 3)
    assert out == (b'<script data-sitegen-serve="3" src="/.sitegen-serve/reload.js" defer>'
                   b"</script></body>")


# --- what the server answers ---------------------------------------------------------------------

def test_a_query_string_does_not_change_what_is_served(running):
    """A URL's query (?...) is not part of the path: the folder's page still carries the tag,
    the state is still the state."""
    with urllib.request.urlopen(running.url + "?from=link", timeout=10) as r:
        assert b'data-sitegen-serve="0"' in r.read()
    with urllib.request.urlopen(running.url + ".sitegen-serve/state?t=1", timeout=10) as r:
        assert json.loads(r.read()) == {"generation": 0, "error": None}


def test_a_folder_without_its_slash_is_redirected_to_it(running):
    """/sub is answered as the plain file server does, by a redirect to /sub/ (so the page's
    relative links resolve), where the page carries the tag."""
    with urllib.request.urlopen(running.url + "sub", timeout=10) as r:
        assert r.geturl() == running.url + "sub/"
        body = r.read()
    assert b"sub page" in body and b'data-sitegen-serve="0"' in body


def test_the_state_is_json_and_pages_are_html_of_their_exact_length(running):
    """The state is served (200) as application/json; a page's Content-Length is its body's."""
    with urllib.request.urlopen(running.url + ".sitegen-serve/state", timeout=10) as r:
        assert r.status == 200
        assert r.headers["Content-Type"] == "application/json"
    with urllib.request.urlopen(running.url + "index.html", timeout=10) as r:
        body = r.read()
        assert r.headers["Content-Type"] == "text/html; charset=utf-8"
        assert int(r.headers["Content-Length"]) == len(body)
    with urllib.request.urlopen(running.url + "style.css", timeout=10) as r:
        assert b"sitegen-serve" not in r.read()


def test_an_unknown_serve_resource_is_404(running):
    """Under /.sitegen-serve/ only the state and the script exist."""
    with pytest.raises(urllib.error.HTTPError) as missing:
        urllib.request.urlopen(running.url + ".sitegen-serve/other", timeout=10)
    assert missing.value.code == 404
    missing.value.close()


# --- ports, failures, stopping -------------------------------------------------------------------

def test_port_65535_is_a_port(tmp_path):
    """'0..65535': the last port is not refused as invalid (it may be busy: that is OSError)."""
    from sitegen.errors import SitegenError

    def fails():
        raise SitegenError("nothing to build")

    try:
        assert serve(site_config(tmp_path), 65535, builder=fails) == 2
    except OSError:
        pass


def test_a_first_build_that_the_file_system_refuses_is_status_2(tmp_path, capsys):
    """A first build failing with an OSError (a full disk, no permission) is status 2 with one
    line, not a traceback."""
    def fails():
        raise PermissionError(13, "Permission denied", str(tmp_path / "site"))

    assert serve(site_config(tmp_path), 0, builder=fails) == 2
    assert "the first build failed" in capsys.readouterr().err


def test_a_failed_first_build_frees_its_port(tmp_path):
    """serve returns 2 with its listening socket closed by it (not left to the garbage
    collector, which warns of it): the port can be listened on again at once."""
    from sitegen.errors import SitegenError

    def fails():
        raise SitegenError("nothing to build")

    port = _free_port()
    gc.collect()  # earlier tests' garbage is not this test's
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert serve(site_config(tmp_path), port, builder=fails) == 2
        gc.collect()
    assert not _unclosed_listener(caught, port)
    with socket.socket() as again:
        again.bind(("127.0.0.1", port))
        again.listen(1)


def test_after_a_stop_the_server_no_longer_answers(tmp_path):
    """A clean stop (status 0) takes the server down and closes its socket itself (no
    unclosed-socket warning): its address refuses connections."""
    config = site_config(tmp_path)
    gc.collect()  # earlier tests' garbage is not this test's
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        server = _Serving(config, _site_builder(config.path("site"), []))
        url = server.url
        urllib.request.urlopen(url, timeout=10).close()
        server.close()
        gc.collect()
    assert not _unclosed_listener(caught, int(url.rstrip("/").rsplit(":", 1)[1]))
    assert server.result == [0]
    with pytest.raises(urllib.error.URLError):
        urllib.request.urlopen(url, timeout=2)


def test_strict_serve_shows_a_builds_warnings_until_a_rebuild_has_none(tmp_path, capsys):
    """serve --strict: the warnings the build served logged (its own lines and Python's) are in
    the state the open pages read, so that they say them, and said in the log; a rebuild that
    warns again says them again (a Python warning too, shown once per place per build), one
    without warnings clears them. Without --strict the state holds none."""
    from sitegen.console import log

    config, page, calls, good = _project_page(tmp_path, "warn\n")

    def builder():
        good()
        if "warn" in page.read_text():
            log("warning: analysis: crop9 is not in the catalog")
            warnings.warn("a library's own warning", UserWarning, stacklevel=1)
            log("  crop9: warning: a crop's own line, indented in the log")

    def state(server):
        return json.loads(urllib.request.urlopen(server.url + ".sitegen-serve/state",
                                                 timeout=10).read())

    server = _Serving(config, builder, strict=True)
    try:
        first = state(server)
        assert first["generation"] == 0 and first["error"] is None
        assert len(first["warnings"]) == 3, first
        assert first["warnings"][0] == "warning: analysis: crop9 is not in the catalog"
        assert re.fullmatch(r"warning: UserWarning: a library's own warning "
                            r"\(test_serve_mutants\.py:\d+\)", first["warnings"][1])
        # On the page without the log's indent.
        assert first["warnings"][2] == "crop9: warning: a crop's own line, indented in the log"
        assert ("sitegen serve: --strict: the build warned 3 time(s) (above); open pages say "
                "so until a rebuild warns no more") in capsys.readouterr().err
        page.write_text("warn again\n")
        assert _wait_for(lambda: state(server)["generation"] == 1)
        assert state(server) == {**first, "generation": 1}
        page.write_text("all is well\n")
        assert _wait_for(lambda: state(server) == {"generation": 2, "error": None})
    finally:
        server.close()
    assert server.result == [0], server.error
    page.write_text("warn\n")
    server = _Serving(config, builder)
    try:
        assert state(server) == {"generation": 0, "error": None}
    finally:
        server.close()
    # What was logged before serve started, from the count it is given (the command line's
    # bringing the store up to date), is the first build's too.
    from sitegen.console import warnings_logged

    page.write_text("all is well\n")
    start = warnings_logged()
    log("warning: analysis: said while the store was brought up to date")
    server = _Serving(config, builder, strict=True, warned_from=start)
    try:
        assert state(server)["warnings"] == [
            "warning: analysis: said while the store was brought up to date"]
    finally:
        server.close()


def test_a_rebuild_that_raises_any_error_keeps_serving_and_names_it(tmp_path):
    """'a broken edit must not stop the preview': an unexpected error (not a SitegenError) in a
    rebuild keeps the previous site up, the state naming the error's type and text."""
    config, page, calls, good = _project_page(tmp_path, "one\n")

    def builder():
        if calls:
            calls.append(1)
            raise RuntimeError("boom in a template filter")
        good()

    server = _Serving(config, builder)
    try:
        page.write_text("two, edited\n")
        state = lambda: json.loads(urllib.request.urlopen(  # noqa: E731
            server.url + ".sitegen-serve/state", timeout=10).read())
        assert _wait_for(lambda: state()["error"] is not None)
        assert state() == {"generation": 0, "error": "RuntimeError: boom in a template filter"}
        assert b"home" in urllib.request.urlopen(server.url, timeout=10).read()
        assert server.thread.is_alive()
    finally:
        server.close()
    assert server.result == [0], server.error


@pytest.mark.parametrize("site", ["content/site", "results/site"])
def test_a_site_inside_a_watched_folder_is_not_a_change(tmp_path, capsys, site):
    """What a build writes itself (the site) is no input: with the site kept under content/ or
    in the store's folder, one edit brings one rebuild, whose own rewrite of the site brings no
    other."""
    from sitegen.config import parse_config

    config = parse_config({"paths": {"site": site}}, root=tmp_path, where="(test)")
    page = tmp_path / "content" / "pages" / "index.md"
    page.parent.mkdir(parents=True)
    page.write_text("one\n")
    calls: list = []
    _assert_one_edit_rebuilds_once(config, _site_builder(config.path("site"), calls), page, calls,
                                   capsys)


def test_the_stores_own_writes_in_a_rebuild_bring_no_other(tmp_path, capsys):
    """Only the store is taken as the rebuild left it: a rebuild that rewrites a table in the
    store and removes a crop's file from it (aggregate, sync) after one edit is one rebuild, not
    the first of a chain."""
    config = site_config(tmp_path)
    page = tmp_path / "content" / "pages" / "index.md"
    page.parent.mkdir(parents=True)
    page.write_text("one\n")
    calls: list = []
    site_build = _site_builder(config.path("site"), calls)

    def builder():
        site_build()
        table = config.path("results") / "tables" / "overall.csv"
        table.parent.mkdir(parents=True, exist_ok=True)
        table.write_text("n\n" + "1\n" * len(calls))  # a different table each build
        stale = config.path("results") / "crops" / "crop9001.json"  # a crop dropped by a sync
        if len(calls) == 1:
            stale.parent.mkdir(parents=True, exist_ok=True)
            stale.write_text("{}")
        else:
            stale.unlink(missing_ok=True)

    _assert_one_edit_rebuilds_once(config, builder, page, calls, capsys)


def test_the_default_build_renders_the_site_for_the_address_served(tmp_path, monkeypatch):
    """serve renders the site for the address it serves it at (Neuroglancer's links to the crop
    meshes name it), not for the default local one."""
    import dataclasses

    import sitegen.build
    import sitegen.recording
    import sitegen.render.paper
    import sitegen.render.site

    seen: list = []
    monkeypatch.setattr(sitegen.recording, "sync_with_catalog", lambda store, catalog: [])
    monkeypatch.setattr(sitegen.build, "aggregate", lambda store: None)
    monkeypatch.setattr(sitegen.render.paper, "render_paper", lambda *a, **k: [])

    def fake_render_site(config, store, catalog, site_dir, *, base_url=None, log=None):
        seen.append(base_url)
        Path(site_dir).mkdir(parents=True, exist_ok=True)
        (Path(site_dir) / "index.html").write_text("<html><body>x</body></html>")

    monkeypatch.setattr(sitegen.render.site, "render_site", fake_render_site)
    config = site_config(tmp_path)
    config = dataclasses.replace(config, paths=dataclasses.replace(
        config.paths, catalog=STUDY_CATALOG, results=tmp_path / "results"))
    server = _Serving(config, None)
    try:
        assert server.url is not None, server.error
    finally:
        server.close()
    assert server.url.startswith("http://127.0.0.1:")
    assert seen == [server.url]


def test_an_edit_of_the_configuration_is_reported_once(tmp_path, capsys):
    """An edit of the configuration file is reported (it is not applied), once per edit: not
    before it, nor at every poll after it."""
    from sitegen.config import load_config

    cfg = tmp_path / "sitegen.toml"
    cfg.write_text("")
    config = load_config(cfg)
    server = _Serving(config, _site_builder(config.path("site"), []))
    try:
        time.sleep(0.4)  # polls before any edit: nothing to report
        err = capsys.readouterr().err
        assert "changed; stop and start serve again" not in err
        # The file is named among what serve watches.
        watching = next(line for line in err.splitlines() if "(Ctrl-C to stop); watching " in line)
        assert watching.endswith(f", {cfg.resolve()}") or watching.endswith(f", {cfg}"), watching
        cfg.write_text('[site]\ntitle = "Another"\n')
        said: list[str] = []

        def reported() -> bool:
            said.append(capsys.readouterr().err)
            return "changed; stop and start serve again" in "".join(said)

        # Waited for, not slept on: a loaded machine may take longer than a dozen polls.
        assert _wait_for(reported)
        time.sleep(0.8)  # over a dozen polls after it was reported
    finally:
        server.close()
    said.append(capsys.readouterr().err)
    assert "".join(said).count("changed; stop and start serve again") == 1


def test_the_rebuild_holds_the_store_like_a_build(tmp_path):
    """A rebuild writes the store (labels, tables): like ``build`` it holds the store for one
    writer, so a build already writing it refuses the rebuild with the one clear error."""
    import dataclasses

    from sitegen.errors import StoreError
    from sitegen.render.serve import default_builder
    from sitegen.store import Store

    config = site_config(tmp_path)
    config = dataclasses.replace(config, paths=dataclasses.replace(
        config.paths, catalog=STUDY_CATALOG, results=tmp_path / "results"))
    with Store(tmp_path / "results").exclusive("build"):
        with pytest.raises(StoreError, match="another sitegen build is writing this store"):
            default_builder(config, "http://127.0.0.1:1/")()


def test_defaults_poll_once_a_second_on_port_8000():
    """The docstring: inputs are polled once a second; the port is 8000 unless told (serve and
    the command line alike)."""
    import inspect

    from sitegen.cli import make_parser

    params = inspect.signature(serve).parameters
    assert params["poll_s"].default == 1.0
    assert params["port"].default == 8000
    assert make_parser().parse_args(["serve"]).port == 8000


# --- the command line ----------------------------------------------------------------------------

def test_the_serve_verb_passes_its_options_on(tmp_path, monkeypatch):
    """`sitegen serve --port P --site DIR --workers N` brings the store up to date in N processes
    without rendering (serve renders, for its own address), then serves on P the site at DIR;
    with --render-only nothing is analysed."""
    from sitegen import build as build_mod
    from sitegen.cli import main

    seen: list = []
    monkeypatch.setattr(build_mod, "build", lambda config, **k: seen.append(("build", k)) or 0)

    def fake_serve(config, port=8000, **kwargs):
        seen.append(("serve", port, config.path("site")))
        return 0

    monkeypatch.setattr(serve_mod, "serve", fake_serve)
    (tmp_path / "sitegen.toml").write_text("")
    port = _free_port()
    common = ["--config", str(tmp_path / "sitegen.toml"), "--port", str(port),
              "--site", str(tmp_path / "elsewhere")]
    assert main(["serve", *common, "--workers", "3"]) == 0
    assert seen == [("build", {"render_only": False, "workers": 3, "render_outputs": False}),
                    ("serve", port, tmp_path / "elsewhere")]
    seen.clear()
    assert main(["serve", *common, "--render-only"]) == 0
    assert seen[0] == ("build", {"render_only": True, "workers": 1, "render_outputs": False})


def test_serve_takes_only_a_positive_number_of_workers(tmp_path, monkeypatch, capsys):
    """--workers N: N local processes, so 1 or more, for serve as for build."""
    from sitegen import build as build_mod
    from sitegen.cli import main

    monkeypatch.setattr(build_mod, "build", lambda *a, **k: 0)
    monkeypatch.setattr(serve_mod, "serve", lambda *a, **k: 0)
    (tmp_path / "sitegen.toml").write_text("")
    with pytest.raises(SystemExit):
        main(["serve", "--config", str(tmp_path / "sitegen.toml"), "--port", "0",
              "--workers", "0"])
    assert "argument --workers: must be 1 or more, got 0" in capsys.readouterr().err


def test_an_interrupted_serve_says_the_analysed_crops_are_kept(tmp_path, monkeypatch, capsys):
    """serve analyses stale crops first: Ctrl-C then says those analysed are kept, status 130."""
    from sitegen import build as build_mod
    from sitegen.cli import main

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(build_mod, "build", interrupted)
    (tmp_path / "sitegen.toml").write_text("")
    assert main(["serve", "--config", str(tmp_path / "sitegen.toml"), "--port", "0"]) == 130
    assert "(crops already analysed are in the store)" in capsys.readouterr().err


def test_the_port_check_takes_port_65535_as_a_port():
    """'a port lies in 0..65535': 65535 is not refused as out of range."""
    from sitegen.cli import _check_port
    from sitegen.errors import SitegenError

    try:
        _check_port(65535)
    except SitegenError as exc:
        assert "a port lies in" not in str(exc)


def test_the_port_check_accepts_a_port_a_stopped_server_just_left():
    """Stop serve and start it again on the same port: the server's own bind reuses an address
    whose connections linger (TIME_WAIT), so the port check must too."""
    import http.server

    from sitegen.cli import _check_port

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    port = httpd.server_address[1]
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    try:
        # HTTP/1.0: read to the end, so that the server closes first (its side in TIME_WAIT)
        with socket.create_connection(("127.0.0.1", port), timeout=10) as client:
            client.sendall(b"GET /nosuch HTTP/1.0\r\n\r\n")
            while client.recv(4096):
                pass
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=5)
    _check_port(port)


# --- the page script (run in node with a stand-in DOM) ---------------------------------------

_HARNESS = r"""
const fs = require("fs");
const scenario = JSON.parse(process.argv[2]);
const source = fs.readFileSync(process.argv[3], "utf8");
const events = [];
let banner = null;
function element() {
  return { attrs: {}, style: {}, className: "", textContent: "",
    setAttribute(k, v) { this.attrs[k] = v; }, getAttribute(k) { return this.attrs[k]; },
    remove() { events.push(["remove"]); } };
}
global.document = {
  querySelector(sel) {
    return sel === "script[data-sitegen-serve]" ?
      { getAttribute: (k) => (k === "data-sitegen-serve" ? scenario.served : null) } : null;
  },
  createElement() { return element(); },
  body: { appendChild(el) { banner = el; events.push(["append", el.className, el.attrs.role]); } },
};
global.location = { reload() { events.push(["reload"]); } };
let i = 0;
global.fetch = (url, opts) => {
  events.push(["fetch", url, opts ? opts.cache || null : null]);
  const r = scenario.responses[i++];
  if (r === undefined) { return new Promise(() => {}); }
  if (r === "down") { return Promise.reject(new Error("down")); }
  return Promise.resolve({ json: () => Promise.resolve(r) });
};
global.setTimeout = (fn, ms) => { events.push(["wait", ms]); fn(); };
let said = false;
process.on("beforeExit", () => {
  if (said) { return; }
  said = true;
  events.push(["class", banner ? banner.className : null]);
  events.push(["banner", banner ? banner.textContent : null]);
  process.stdout.write(JSON.stringify(events));
});
eval(source);
"""


@pytest.fixture(scope="module")
def run_script(tmp_path_factory):
    node = shutil.which("node")
    if node is None:
        missing_tool("node is not installed")
    folder = tmp_path_factory.mktemp("js")
    (folder / "harness.js").write_text(_HARNESS)
    (folder / "reload.js").write_text(serve_mod.LIVE_SCRIPT)

    def run(served: str, responses: list) -> list:
        out = subprocess.run([node, str(folder / "harness.js"),
                              json.dumps({"served": served, "responses": responses}),
                              str(folder / "reload.js")],
                             capture_output=True, text=True, timeout=20, check=True)
        return json.loads(out.stdout)
    return run


def test_the_script_reloads_only_when_a_newer_build_is_up(run_script):
    """Same generation: no reload, the next look a second later; another generation: reload,
    and no further poll from this page. The state is fetched uncached."""
    events = run_script("1", [{"generation": 1, "error": None}, {"generation": 2, "error": None}])
    assert events[:4] == [["fetch", "/.sitegen-serve/state", "no-store"], ["wait", 1000],
                          ["fetch", "/.sitegen-serve/state", "no-store"], ["reload"]]
    assert events[4:] == [["class", None], ["banner", None]]


def test_the_script_shows_a_failed_rebuild_and_clears_it(run_script):
    """While the last rebuild failed, a banner (role=alert) says so with the error's text; after a
    good rebuild of the same generation (none happens: a good one bumps it) the error clears and
    the banner is taken off the page."""
    events = run_script("4", [{"generation": 4, "error": "TemplateError: x"},
                              {"generation": 4, "error": None}])
    assert ["append", "sitegen-serve-error", "alert"] in events
    assert ["remove"] in events
    assert events.index(["remove"]) > events.index(["append", "sitegen-serve-error", "alert"])
    events = run_script("4", [{"generation": 4, "error": "TemplateError: x"}])
    assert events[-1][0] == "banner"
    assert events[-1][1].endswith("\nTemplateError: x")
    assert "the last rebuild failed" in events[-1][1]


def test_the_script_shows_a_strict_builds_warnings_and_a_failure_over_them(run_script):
    """Under --strict, the warnings of the build served are said on the page, each on its own
    line, in a banner of their own kind; a failed rebuild's error replaces them (the page is
    then the previous site's), and a build without warnings takes the banner off."""
    warned = {"generation": 3, "error": None,
              "warnings": ["warning: paper: LaTeX: m.tex: Overfull \\hbox", "warning: x"]}
    events = run_script("3", [warned])
    assert ["append", "sitegen-serve-warnings", "alert"] in events
    assert events[-1] == ["banner", "sitegen serve --strict: this build warned 2 time(s), so "
                                    "`sitegen build --strict` fails on it:\n"
                                    "warning: paper: LaTeX: m.tex: Overfull \\hbox\nwarning: x"]
    assert events[-2] == ["class", "sitegen-serve-warnings"]
    events = run_script("3", [warned, {**warned, "error": "TemplateError: x"}])
    assert events[-1][1].startswith("sitegen serve: the last rebuild failed")
    assert events[-2] == ["class", "sitegen-serve-error"]   # the same banner, now an error's
    assert "warning: x" not in events[-1][1]
    events = run_script("3", [warned, {"generation": 3, "error": None}])
    assert events.index(["remove"]) > events.index(["append", "sitegen-serve-warnings", "alert"])


def test_the_script_keeps_trying_while_the_server_is_down(run_script):
    """A failed look (the server restarting) is retried two seconds later, and a page then
    reloads once a newer build is up."""
    events = run_script("0", ["down", "down", {"generation": 1, "error": None}])
    assert [e for e in events if e[0] in ("wait", "reload")] == [["wait", 2000], ["wait", 2000],
                                                                  ["reload"]]


# --- an edit saved during the first build ---------------------------------------------------------

def _edit_during_first_build(config, page: Path, calls: list):
    def build():
        calls.append(page.read_text())
        site = config.path("site")
        site.mkdir(parents=True, exist_ok=True)
        (site / "index.html").write_text(f"<html><body>{calls[-1]}</body></html>")
        if len(calls) == 1:   # the author saves while the first build runs
            time.sleep(0.2)
            page.write_text("two, saved during the first build\n")
            time.sleep(0.2)
    return build


def test_an_edit_saved_during_the_first_build_is_built_next(tmp_path):
    """As after a rebuild, the first build's inputs are taken as they were when it started: an
    edit saved while it ran used to count as built, and the site kept the old text silently."""
    config = site_config(tmp_path)
    page = tmp_path / "content" / "pages" / "index.md"
    page.parent.mkdir(parents=True)
    page.write_text("one\n")
    calls: list = []
    stop = threading.Event()
    thread = threading.Thread(target=serve, args=(config, 0), daemon=True, kwargs=dict(
        builder=_edit_during_first_build(config, page, calls), stop=stop, poll_s=0.05))
    thread.start()
    try:
        assert _wait_for(lambda: len(calls) >= 2, timeout_s=10), calls
    finally:
        stop.set()
        thread.join(10)
    assert calls[0] == "one\n" and calls[1] == "two, saved during the first build\n"
