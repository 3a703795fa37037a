"""``sitegen serve``: builds, serves on 127.0.0.1 under the site root, rebuilds on a change."""

from __future__ import annotations

import dataclasses
import json
import sys
import threading
import time
import urllib.request
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from site_demo import STUDY_CATALOG, make_study_store, site_config, wait_for  # noqa: E402

from sitegen.render.serve import serve, snapshot  # noqa: E402

#: The tag serve adds to each HTML page it sends, for build generation {0}.
LIVE_TAG = '<script data-sitegen-serve="{0}" src="/.sitegen-serve/reload.js" defer></script>'


def _get(url: str) -> str:
    with urllib.request.urlopen(url, timeout=10) as response:
        return response.read().decode("utf-8")


def _wait_for(predicate, timeout_s: float = 60.0) -> bool:
    return wait_for(predicate, timeout_s, every_s=0.2)


def test_serve_builds_serves_and_rebuilds_on_content_change(tmp_path, capsys):
    make_study_store(tmp_path / "results", with_geometry=False)
    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    # A project page overrides sitegen's own (Pelican-style); editing it must trigger a rebuild.
    (pages / "index.md").write_text("---\ntitle: Overview\n---\nFirst version.\n", encoding="utf-8")
    config = site_config(tmp_path)
    config = dataclasses.replace(config, paths=dataclasses.replace(
        config.paths, catalog=STUDY_CATALOG, results=tmp_path / "results", site=tmp_path / "site"))
    stop = threading.Event()
    ready: list[str] = []
    result: list[int] = []
    thread = threading.Thread(target=lambda: result.append(
        serve(config, 0, stop=stop, poll_s=0.2, on_ready=ready.append)), daemon=True)
    thread.start()
    try:
        assert _wait_for(lambda: bool(ready)), "server never came up"
        url = ready[0]
        assert url.startswith("http://127.0.0.1:")
        assert "First version." in _get(url + "index.html")
        # Neuroglancer, on another origin, may fetch the site's files (CORS), fresh each time.
        with urllib.request.urlopen(url + "index.html", timeout=10) as response:
            assert response.headers["Access-Control-Allow-Origin"] == "*"
            assert response.headers["Cache-Control"] == "no-store"
        assert "Methods" in _get(url + "methods.html")
        # Live reload: every served page names the build it came from (the file on disk does
        # not), and the state says which build is up.
        served = _get(url + "methods.html")
        assert served.count('<script data-sitegen-serve="0" src="/.sitegen-serve/reload.js"') == 1
        assert served.index("data-sitegen-serve") < served.rindex("</body>")
        assert "sitegen-serve" not in (tmp_path / "site" / "methods.html").read_text("utf-8")
        assert served.replace(LIVE_TAG.format(0), "") == (
            tmp_path / "site" / "methods.html").read_text("utf-8")
        assert 'data-sitegen-serve="0"' in _get(url)  # the folder's index.html as well
        assert "location.reload()" in _get(url + ".sitegen-serve/reload.js")
        assert json.loads(_get(url + ".sitegen-serve/state")) == {"generation": 0, "error": None}
        # The state (a failed build's error names local paths) is for the site's own pages only.
        with urllib.request.urlopen(url + ".sitegen-serve/state", timeout=10) as response:
            assert response.headers["Access-Control-Allow-Origin"] is None
        assert "sitegen-serve" not in _get(url + "tables/per_crop.csv")
        time.sleep(0.05)  # a distinct mtime even on coarse file systems
        (pages / "index.md").write_text("---\ntitle: Overview\n---\nSecond version.\n", encoding="utf-8")
        assert _wait_for(lambda: "Second version." in _get(url + "index.html")), "no rebuild"
        assert _wait_for(lambda: json.loads(_get(url + ".sitegen-serve/state"))["generation"] == 1)
        assert 'data-sitegen-serve="1"' in _get(url + "index.html")
        # A broken edit keeps the previous site up: wait until serve has tried the rebuild and
        # said it failed, then the old page must still be served.
        capsys.readouterr()
        (pages / "index.md").write_text("{{ undefined_name }}", encoding="utf-8")
        log: list[str] = []
        assert _wait_for(lambda: log.append(capsys.readouterr().err) or
                         "rebuild failed, still serving the previous site" in "".join(log)), \
            "serve never reported the failed rebuild"
        assert "undefined_name" in "".join(log)
        assert "Second version." in _get(url + "index.html")
        # ... and the open pages are told why: same generation, the error beside it.
        state = json.loads(_get(url + ".sitegen-serve/state"))
        assert state["generation"] == 1 and "undefined_name" in state["error"]
        # In the words of the log line: where, and the template's own error, not the class of
        # sitegen's error around it ("ConfigError: .../index.md:1: UndefinedError: ...").
        assert state["error"].startswith(str(pages / "index.md")), state["error"]
        time.sleep(0.05)
        (pages / "index.md").write_text("---\ntitle: Overview\n---\nThird version.\n", encoding="utf-8")
        assert _wait_for(lambda: json.loads(_get(url + ".sitegen-serve/state")) ==
                         {"generation": 2, "error": None}), "the fixed edit never cleared the error"
    finally:
        stop.set()
        thread.join(timeout=30)
    assert result == [0]


def test_snapshot_sees_changes_and_ignores_temporaries(tmp_path):
    (tmp_path / "a.md").write_text("x")
    (tmp_path / ".a.md.123.tmp").write_text("x")
    first = snapshot([tmp_path])
    assert list(first) == [str(tmp_path / "a.md")]
    (tmp_path / "a.md").write_text("longer")
    assert snapshot([tmp_path]) != first


def test_snapshot_sees_a_rewrite_of_the_same_time_and_skips_ignored_folders(tmp_path):
    """An edit that keeps the file's time (a copy with its times, a clock too coarse) still
    shows by its size; files under an ignored folder (the site being written) never show."""
    import os

    page = tmp_path / "a.md"
    page.write_text("x")
    site = tmp_path / "site"
    site.mkdir()
    (site / "index.html").write_text("<p>")
    first = snapshot([tmp_path], ignore=[site])
    assert list(first) == [str(page)]
    stamp = page.stat().st_mtime_ns
    page.write_text("xy")
    os.utime(page, ns=(stamp, stamp))
    assert snapshot([tmp_path], ignore=[site]) != first


def test_serve_watches_the_projects_pages_templates_store_and_catalog(tmp_path):
    from sitegen.render.serve import watched_paths

    config = site_config(tmp_path)
    watched = {p.resolve() for p in watched_paths(config)}
    for path in (config.root / "content", config.root / "templates", config.path("results"),
                 config.path("catalog")):
        assert path.resolve() in watched, path


def test_the_live_reload_script_goes_before_the_last_body_end():
    """A page may quote '</body>' in its text (escaped or in a code sample); the script goes
    before the document's own closing tag, the last, and at the end of a page without one."""
    from sitegen.render.serve import inject_live_reload

    page = b"<html><body><pre>&lt;/body&gt; or </BODY> in a sample</pre><p>x</p></body></html>"
    out = inject_live_reload(page, 7)
    assert out.startswith(page[:page.rindex(b"</body>")])
    assert out.endswith(b'<script data-sitegen-serve="7" src="/.sitegen-serve/reload.js" defer>'
                        b"</script></body></html>")
    assert inject_live_reload(b"<p>bare</p>", 1).startswith(b"<p>bare</p><script")


def _serving(config, builder):
    """serve() with ``builder`` on a free port in a thread: (url, stop event, thread, result)."""
    stop, ready, result = threading.Event(), [], []
    thread = threading.Thread(target=lambda: result.append(
        serve(config, 0, builder=builder, stop=stop, poll_s=0.1, on_ready=ready.append)),
        daemon=True)
    thread.start()
    assert _wait_for(lambda: bool(ready) or bool(result), timeout_s=30)
    return (ready or [None])[0], stop, thread, result


def test_an_edit_saved_during_a_rebuild_triggers_the_next_and_a_missing_page_is_404(tmp_path):
    """The second build (the first rebuild) is slow, and the page is edited while it runs: that
    edit must bring a third build, not be taken for part of the second. A page that is not there
    gets a plain 404."""
    import os
    import urllib.error

    config = site_config(tmp_path)
    page = config.root / "content" / "pages" / "index.md"
    page.parent.mkdir(parents=True)
    page.write_text("one\n")
    site = config.path("site")
    calls: list[float] = []

    def builder():
        calls.append(time.monotonic())
        site.mkdir(parents=True, exist_ok=True)
        (site / "index.html").write_text(f"<html><body>build {len(calls)}</body></html>")
        if len(calls) == 2:  # an edit while the rebuild runs
            time.sleep(0.3)
            page.write_text("three, saved during the second build\n")
            stamp = time.time_ns() + 10**9
            os.utime(page, ns=(stamp, stamp))
            time.sleep(0.3)

    url, stop, thread, result = _serving(config, builder)
    try:
        assert url is not None
        with pytest.raises(urllib.error.HTTPError) as missing:
            urllib.request.urlopen(url + "nosuch.html", timeout=10)
        assert missing.value.code == 404
        time.sleep(0.3)
        page.write_text("two, a longer edit\n")
        assert _wait_for(lambda: len(calls) >= 3, timeout_s=20), calls
    finally:
        stop.set()
        thread.join(timeout=30)
    assert result == [0]


def test_a_rebuild_that_finds_another_build_writing_the_store_waits_for_it(tmp_path, capsys):
    """A `sitegen build` run beside serve holds the store when an edit comes: serve's rebuild
    is refused ("another sitegen build is writing this store"). It says so once, and rebuilds
    as soon as that build is done; it once kept the refusal, on every open page's banner, until
    some later edit (the other build's own writes are not inputs it watches)."""
    from sitegen.store import Store

    config = site_config(tmp_path)
    page = config.root / "content" / "pages" / "index.md"
    page.parent.mkdir(parents=True)
    page.write_text("one\n")
    site, store = config.path("site"), Store(config.path("results"))
    calls = []

    def builder():   # takes the store as a build does
        with store.exclusive():
            calls.append(1)
            site.mkdir(parents=True, exist_ok=True)
            (site / "index.html").write_text(f"<html><body>build {len(calls)}</body></html>")

    url, stop, thread, result = _serving(config, builder)
    try:
        with store.exclusive():   # the other build
            time.sleep(0.2)
            page.write_text("two, saved while the other build runs\n")
            time.sleep(1.0)       # ten looks, each refused
            assert calls == [1]
        assert _wait_for(lambda: json.loads(_get(url + ".sitegen-serve/state")) ==
                         {"generation": 1, "error": None}, timeout_s=20)
        assert "build 2" in _get(url + "index.html")
        time.sleep(0.5)
    finally:
        stop.set()
        thread.join(timeout=30)
    assert result == [0] and len(calls) == 2
    err = capsys.readouterr().err
    assert err.count("another sitegen build is writing this store") == 1, err
    assert "serve rebuilds once it has finished" in err and err.count("rebuilding") == 1, err


def _held_store(store):
    """Another build holding ``store`` in a thread: (held, release, thread)."""
    held, release = threading.Event(), threading.Event()

    def other():
        with store.exclusive():
            held.set()
            release.wait(60)

    thread = threading.Thread(target=other, daemon=True)
    thread.start()
    assert held.wait(10)
    return held, release, thread


def test_a_first_build_that_finds_another_build_writing_the_store_waits_for_it(tmp_path,
                                                                               capsys):
    """serve started while a `sitegen build` writes the store: it says once that it waits, and
    builds and serves as soon as that build is done (it once gave up with status 2, nothing
    served, though the other build was bringing the store up to date for it)."""
    from sitegen.store import Store

    config = site_config(tmp_path)
    site, store = config.path("site"), Store(config.path("results"))
    tries, calls = [], []

    def builder():   # takes the store as a build does
        tries.append(1)
        with store.exclusive():
            calls.append(1)
            site.mkdir(parents=True, exist_ok=True)
            (site / "index.html").write_text("<html><body>first build</body></html>")

    _, release, other = _held_store(store)
    stop, ready, result = threading.Event(), [], []
    thread = threading.Thread(target=lambda: result.append(
        serve(config, 0, builder=builder, stop=stop, poll_s=0.1, on_ready=ready.append)),
        daemon=True)
    thread.start()
    try:
        assert _wait_for(lambda: len(tries) == 1, timeout_s=20)
        # Refused once, it waits on the store's lock: not trying the build again each poll,
        # which said the build's first lines (the catalog's, the store's) every time.
        time.sleep(0.6)
        assert (len(tries), ready, result, calls) == (1, [], [], [])
        release.set()
        other.join(timeout=10)
        assert _wait_for(lambda: bool(ready) or bool(result), timeout_s=20)
        assert ready, result
        assert "first build" in _get(ready[0] + "index.html")
    finally:
        release.set()
        stop.set()
        thread.join(timeout=30)
    assert result == [0] and calls == [1] and len(tries) == 2
    err = capsys.readouterr().err
    assert err.count("another sitegen build is writing this store") == 1, err
    assert "serve builds the site once it has finished" in err, err
    # Its own advice, not the build's ("wait for it to finish or use another --results").
    assert "use another --results" not in err, err
    assert "the first build failed" not in err, err


def test_serve_stopped_while_its_first_build_waits_for_the_store_ends_cleanly(tmp_path):
    """Stopped while waiting for another build: status 0, nothing built, and the port it had
    taken is given back."""
    import socket

    from sitegen.store import Store

    config = site_config(tmp_path)
    store = Store(config.path("results"))
    calls = []
    _, release, other = _held_store(store)
    def builder():
        with store.exclusive():
            calls.append(1)

    stop, result = threading.Event(), []
    with socket.socket() as probe:   # a free port
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    thread = threading.Thread(target=lambda: result.append(
        serve(config, port, builder=builder, stop=stop, poll_s=0.1)), daemon=True)
    try:
        thread.start()
        time.sleep(0.5)
        stop.set()
        thread.join(timeout=10)
        assert result == [0] and calls == []
        with socket.socket() as probe:   # bound again at once: serve closed its socket
            probe.bind(("127.0.0.1", port))
    finally:
        release.set()
        other.join(timeout=10)


def test_ctrl_c_during_the_first_build_reaches_the_command_line_and_frees_the_port(tmp_path):
    """Ctrl-C while the first build runs is not a clean stop (status 0): it goes on to the
    command line, which says what was kept (status 130), and the port is given back."""
    import socket

    config = site_config(tmp_path)
    with socket.socket() as probe:   # a free port
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]

    def builder():
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        serve(config, port, builder=builder, poll_s=0.1)
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", port))


def test_the_serve_verb_waits_for_a_build_that_holds_the_store_then_serves(tmp_path,
                                                                          monkeypatch, capsys):
    """`sitegen serve` brings the store up to date before serving; where another build is doing
    that already, it waits for it (once said) rather than exiting with the store's lock error,
    and then goes on to serve."""
    from sitegen import build as build_mod
    from sitegen.cli import main
    from sitegen.render import serve as serve_mod
    from sitegen.store import Store

    (tmp_path / "sitegen.toml").write_text("")
    store = Store(tmp_path / "results")
    seen, tries = [], []

    def build(config, **kwargs):   # takes the store as the real build does
        tries.append(1)
        with Store(config.path("results")).exclusive():
            seen.append("build")
        return 0

    monkeypatch.setattr(build_mod, "build", build)
    monkeypatch.setattr(serve_mod, "serve", lambda config, port, **k: seen.append("serve") or 0)
    _, release, other = _held_store(store)
    threading.Timer(1.5, release.set).start()   # the other build finishes
    try:
        assert main(["serve", "--config", str(tmp_path / "sitegen.toml"), "--port", "0"]) == 0
    finally:
        release.set()
    # Refused once, then it waited on the lock, and tried once more when that was free.
    assert seen == ["build", "serve"] and len(tries) == 2
    err = capsys.readouterr().err
    assert err.count("another sitegen build is writing this store") == 1, err
    assert "serve brings the store up to date and builds the site once it has finished" in err


def test_serve_does_not_rebuild_until_something_changes(tmp_path, capsys):
    """The first build's own writes (the site, the store's tables) are not a change: idle, serve
    builds once."""
    config = site_config(tmp_path)
    site = config.path("site")
    calls = []

    def builder():
        calls.append(1)
        site.mkdir(parents=True, exist_ok=True)
        (site / "index.html").write_text("<html><body>x</body></html>")

    url, stop, thread, result = _serving(config, builder)
    try:
        time.sleep(1.0)  # ten polls
    finally:
        stop.set()
        thread.join(timeout=30)
    assert result == [0] and calls == [1]
    assert "rebuilding" not in capsys.readouterr().err


def test_the_drawings_a_build_caches_are_not_a_change_where_they_lie_under_content(tmp_path,
                                                                                     capsys):
    """A configuration whose render cache lies in a watched folder (content/, as one kept in
    content/ would put it by default): an edit brings one rebuild, whose own new drawings there
    do not bring another."""
    from sitegen.config import parse_config

    config = parse_config({"paths": {"render_cache": "content/.cache/render"}}, root=tmp_path,
                          where="(test)")
    assert config.path("render_cache") == tmp_path / "content" / ".cache" / "render"
    site = config.path("site")
    calls = []

    def builder():
        calls.append(1)
        site.mkdir(parents=True, exist_ok=True)
        (site / "index.html").write_text("<html><body>x</body></html>")
        drawing = config.path("render_cache") / f"{len(calls)}.png"
        drawing.parent.mkdir(parents=True, exist_ok=True)
        drawing.write_bytes(b"png")

    page = tmp_path / "content" / "pages" / "index.md"
    page.parent.mkdir(parents=True)
    page.write_text("one\n")
    url, stop, thread, result = _serving(config, builder)
    try:
        time.sleep(0.3)
        page.write_text("two, edited\n")
        assert _wait_for(lambda: len(calls) >= 2, timeout_s=20), calls
        time.sleep(1.0)  # ten polls
    finally:
        stop.set()
        thread.join(timeout=30)
    assert result == [0] and calls == [1, 1]
    assert capsys.readouterr().err.count("rebuilding") == 1


def test_serve_stops_with_status_2_when_the_first_build_fails(tmp_path, capsys):
    from sitegen.errors import SitegenError

    def builder():
        raise SitegenError("no per-crop table")

    url, stop, thread, result = _serving(site_config(tmp_path), builder)
    thread.join(timeout=30)
    assert result == [2] and url is None
    assert "the first build failed: no per-crop table" in capsys.readouterr().err


def test_serve_refuses_a_bad_port(tmp_path):
    for port in (70000, 65536, -1):  # 65535 is the last port there is
        with pytest.raises(ValueError, match="Invalid port"):
            serve(site_config(tmp_path), port)


def test_serve_follows_a_catalog_relabel_in_the_tables_too(tmp_path, capsys):
    """A relabelled crop moved on its page but stayed counted under its old tissue in the tables,
    a site contradicting itself; the rebuild now syncs the store and recomputes the tables, and
    its own writes to the store do not trigger a rebuild again."""
    import csv

    make_study_store(tmp_path / "results", with_geometry=False)
    catalog = tmp_path / "crops.csv"
    catalog.write_text(Path(STUDY_CATALOG).read_text(encoding="utf-8"), encoding="utf-8")
    config = site_config(tmp_path)
    config = dataclasses.replace(config, paths=dataclasses.replace(
        config.paths, catalog=catalog, results=tmp_path / "results", site=tmp_path / "site"))
    stop = threading.Event()
    ready: list[str] = []
    thread = threading.Thread(target=lambda: serve(config, 0, stop=stop, poll_s=0.2,
                                                   on_ready=ready.append), daemon=True)
    thread.start()
    try:
        assert _wait_for(lambda: bool(ready)), "server never came up"
        rows = list(csv.DictReader(catalog.open(encoding="utf-8")))
        crop = next(r for r in rows if r["tissue"] == "Liver")["crop"]
        for r in rows:
            if r["crop"] == crop:
                r["tissue"] = "Kidney"
        time.sleep(0.05)
        with catalog.open("w", newline="", encoding="utf-8") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)

        def moved() -> bool:
            per_crop = _get(ready[0] + "tables/per_crop.csv")
            line = next(x for x in per_crop.splitlines() if x.startswith(crop + ","))
            return ",Kidney," in line

        assert _wait_for(moved), "the relabel never reached the store's table"
        from sitegen.store import Store

        store = Store(tmp_path / "results")
        kidney = store.read_per_crop().query("tissue == 'Kidney'")
        overall = store.read_table("overall")
        assert crop in set(kidney["crop"])
        assert overall.query("tissue == 'Kidney'")["n_crops"].sum() == len(kidney)
        capsys.readouterr()
        time.sleep(1.5)  # several polls: no rebuild without a change
        assert "rebuilding" not in capsys.readouterr().err

        # The catalog's crops in the reverse order: the store's rows, and so the tables, follow
        # it, as `build --render-only` puts them.
        time.sleep(0.05)
        with catalog.open("w", newline="", encoding="utf-8") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows[::-1])
        want = [r["crop"] for r in rows[::-1]]

        def reordered() -> bool:
            served = _get(ready[0] + "tables/per_crop.csv").splitlines()[1:]
            return [line.split(",", 1)[0] for line in served] == want

        assert _wait_for(reordered), "the catalog's order never reached the store's table"
        assert store.read_per_crop()["crop"].tolist() == want

        # A crop added to the catalog: serve renders the store as it is, so the crop is left out,
        # and the log says so and what analyses it.
        capsys.readouterr()
        time.sleep(0.05)
        with catalog.open("a", newline="", encoding="utf-8") as f:
            f.write("cropnew,ph-1,Liver,Chemical,,a,phantom:sphere?radius_nm=96&voxel_nm=16\n")
        said = []

        def told() -> bool:
            said.append(capsys.readouterr().err)
            return "sitegen serve: 1 of the catalog's" in "".join(said)

        assert _wait_for(told), "".join(said)
        assert (f"sitegen serve: 1 of the catalog's {len(rows) + 1} crops has no results yet and "
                "is left out of the preview (cropnew): `sitegen build` analyses it") in "".join(said)
        assert "cropnew" not in set(store.read_per_crop()["crop"])
    finally:
        stop.set()
        thread.join(timeout=30)


def test_serve_render_only_previews_an_imported_store_and_check_agrees(tmp_path):
    """`sitegen serve --render-only` serves a store whose crops cannot be read here (the study's
    imported table: its sources are in the bucket) without trying to analyse any, renders the
    site once, for the address it serves, and the paper beside it; after a rebuild on an edit,
    `sitegen check` still finds site, paper and store in agreement (a re-aggregation of the same
    rows no longer rewrites the tables)."""
    import os
    import signal
    import subprocess

    make_study_store(tmp_path / "results", with_geometry=False)
    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    (pages / "index.md").write_text("---\ntitle: Overview\n---\nFirst.\n", encoding="utf-8")
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text(f'[paths]\ncatalog = "{STUDY_CATALOG}"\nresults = "results"\nsite = "site"\n'
                   'paper = "paper"\n', encoding="utf-8")
    serve_proc = subprocess.Popen(
        [sys.executable, "-m", "sitegen", "serve", "--config", str(cfg), "--render-only",
         "--port", "0"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    log: list[str] = []
    try:
        url = None
        deadline = time.monotonic() + 120
        while url is None and time.monotonic() < deadline:
            line = serve_proc.stderr.readline()
            if not line:
                break
            log.append(line)
            if line.startswith("sitegen serve: http://127.0.0.1:"):
                url = line.split()[2]
        assert url, "".join(log)
        text = "".join(log)
        assert "render-only: the store is taken as it is" in text
        assert text.count("site: gallery of") == 1  # rendered once, by serve
        assert "First." in _get(url + "index.html")
        from sitegen.check import check
        from sitegen.config import load_config

        assert check(load_config(cfg)) == []
        time.sleep(0.05)
        (pages / "index.md").write_text("---\ntitle: Overview\n---\nSecond.\n", encoding="utf-8")
        assert _wait_for(lambda: "Second." in _get(url + "index.html")), "no rebuild"
        assert _wait_for(lambda: check(load_config(cfg)) == [], timeout_s=30), check(load_config(cfg))
        # An edit of the configuration is applied as it is saved, as MkDocs's serve does: the
        # pages show the new title, and check agrees with the configuration as it now is.
        with cfg.open("a", encoding="utf-8") as fh:
            fh.write('[site]\ntitle = "Another title"\n')
        assert _wait_for(lambda: "Another title" in _get(url + "index.html")), "not applied"
        assert _wait_for(lambda: check(load_config(cfg)) == [], timeout_s=30), check(load_config(cfg))
        # An edit that does not load leaves the site up and says why over it; a [paths] edit
        # needs a restart (the server serves the folder it started on), and is not applied.
        good = cfg.read_text(encoding="utf-8")
        cfg.write_text(good.replace("[site]\n", "[site]\nbogus = 1\n"), encoding="utf-8")
        assert _wait_for(lambda: "bogus" in (json.loads(_get(url + ".sitegen-serve/state"))
                                             ["error"] or "")), "a broken edit was not shown"
        # The configuration's error begins with its path; the page says it once.
        shown = json.loads(_get(url + ".sitegen-serve/state"))["error"]
        assert shown.startswith(f"{cfg}: ") and shown.count(str(cfg)) == 1, shown
        assert "Another title" in _get(url + "index.html")
        cfg.write_text(good.replace('site = "site"', 'site = "elsewhere"').replace(
            "Another title", "A third title"), encoding="utf-8")
        import select

        said = ""
        deadline = time.monotonic() + 30
        while "stop and start serve again" not in said and time.monotonic() < deadline:
            ready, _, _ = select.select([serve_proc.stderr], [], [], 1.0)
            if ready:
                said += serve_proc.stderr.readline()
        assert (f"sitegen serve: {cfg} changed its [paths]; stop and start serve again to apply "
                f"them (this preview serves {tmp_path / 'site'})") in said
        time.sleep(2.0)   # two looks more: it stays unapplied, not applied a moment late
        assert "A third title" not in _get(url + "index.html")
        assert not (tmp_path / "elsewhere").exists()
    finally:
        os.killpg(serve_proc.pid, signal.SIGINT)
        try:
            serve_proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(serve_proc.pid, signal.SIGKILL)
    # Ctrl-C is how a preview ends: exit 0, and one line to say so (it used to end silently).
    assert serve_proc.returncode == 0
    rest = serve_proc.stderr.read().strip().splitlines()
    assert rest and rest[-1] == ("sitegen serve: stopped (Ctrl-C); the store keeps what was "
                                 "finished"), rest
    assert not any("Traceback" in line for line in rest), rest


def test_a_settings_edit_brings_the_store_up_to_date_before_the_rebuild_and_a_failure_waits(
        tmp_path, capsys):
    """An edit of sitegen.toml: serve reads it again and runs ``prepare`` (the command line's
    store update, which analyses the crops an [analysis] edit made stale) with the new settings,
    then rebuilds. A prepare that fails is shown as a failed rebuild and tried again on the next
    change, not on every look."""
    from sitegen.config import load_config
    from sitegen.errors import SitegenError

    cfg = tmp_path / "sitegen.toml"
    cfg.write_text('[paths]\nsite = "site"\n', encoding="utf-8")
    config = load_config(cfg)
    site = config.path("site")
    events: list[str] = []
    failures = [1]

    def builder():
        events.append("build")
        site.mkdir(parents=True, exist_ok=True)
        (site / "index.html").write_text(f"<html><body>build {events.count('build')}</body></html>")

    def prepare(new):
        events.append(f"prepare sigma={new.analysis.protrusion_sigma_nm:g}")
        if failures:
            failures.pop()
            raise SitegenError("a crop's data cannot be read just now")

    stop, ready, result = threading.Event(), [], []
    thread = threading.Thread(target=lambda: result.append(serve(
        config, 0, builder=builder, stop=stop, poll_s=0.1, on_ready=ready.append,
        reload=lambda: load_config(cfg), prepare=prepare)), daemon=True)
    thread.start()
    try:
        assert _wait_for(lambda: bool(ready), timeout_s=30)
        assert events == ["build"]
        time.sleep(0.05)
        cfg.write_text('[paths]\nsite = "site"\n[analysis]\nprotrusion_sigma_nm = 70.0\n',
                       encoding="utf-8")
        assert _wait_for(lambda: "a crop's data cannot be read just now" in (
            json.loads(_get(ready[0] + ".sitegen-serve/state"))["error"] or ""), timeout_s=20)
        time.sleep(1.0)   # ten looks: the failure is not retried until something changes
        assert events == ["build", "prepare sigma=70"]
        page = tmp_path / "content" / "pages" / "index.md"
        page.parent.mkdir(parents=True)
        page.write_text("an edit\n")
        assert _wait_for(lambda: events.count("build") == 2, timeout_s=20), events
        assert events == ["build", "prepare sigma=70", "prepare sigma=70", "build"]
        assert json.loads(_get(ready[0] + ".sitegen-serve/state")) == {"generation": 1,
                                                                        "error": None}
    finally:
        stop.set()
        thread.join(timeout=30)
    assert result == [0]
    assert f"sitegen serve: {cfg} changed; rebuilding with it" in capsys.readouterr().err


def test_a_site_only_edit_renders_without_a_store_update_and_a_broken_one_stays_said(
        tmp_path, capsys):
    """A [site] edit changes no crop: serve renders without running ``prepare`` (a store
    update, remote probes and all). An edit saved before serve started (while the command line
    brought the store up to date) is applied at once. A configuration that does not load stays
    said over the site through a rebuild for another edit, until a load succeeds."""
    from sitegen.config import load_config
    from sitegen.render.serve import snapshot

    cfg = tmp_path / "sitegen.toml"
    cfg.write_text('[paths]\nsite = "site"\n', encoding="utf-8")
    config = load_config(cfg)
    seen = snapshot([cfg])
    site = config.path("site")
    events: list[str] = []
    current = [config]

    def builder():
        events.append("build")
        site.mkdir(parents=True, exist_ok=True)
        (site / "index.html").write_text("<html><body>built</body></html>")

    def reload():
        current[0] = load_config(cfg)
        return current[0]

    time.sleep(0.05)
    cfg.write_text('[paths]\nsite = "site"\n[site]\ntitle = "Saved meanwhile"\n', encoding="utf-8")
    stop, ready, result = threading.Event(), [], []
    thread = threading.Thread(target=lambda: result.append(serve(
        config, 0, builder=builder, stop=stop, poll_s=0.1, on_ready=ready.append,
        reload=reload, prepare=lambda new: events.append("prepare"), config_seen=seen)),
        daemon=True)
    thread.start()
    try:
        assert _wait_for(lambda: bool(ready), timeout_s=30)
        assert _wait_for(lambda: events.count("build") == 2, timeout_s=20), events
        assert events == ["build", "build"] and current[0].site.title == "Saved meanwhile"
        state = ready[0] + ".sitegen-serve/state"
        time.sleep(0.05)
        cfg.write_text('[paths]\nsite = "site"\n[site]\ntitle = 3\n', encoding="utf-8")
        assert _wait_for(lambda: "site.title" in (json.loads(_get(state))["error"] or ""),
                         timeout_s=20)
        page = tmp_path / "content" / "pages" / "index.md"
        page.parent.mkdir(parents=True)
        page.write_text("an edit\n")
        assert _wait_for(lambda: events.count("build") == 3, timeout_s=20), events
        time.sleep(0.3)
        after = json.loads(_get(state))
        assert after["generation"] == 2 and "site.title" in after["error"]
        time.sleep(0.05)
        cfg.write_text('[paths]\nsite = "site"\n[site]\ntitle = "Fixed"\n', encoding="utf-8")
        assert _wait_for(lambda: json.loads(_get(state)) == {"generation": 3, "error": None},
                         timeout_s=20)
        assert "prepare" not in events
    finally:
        stop.set()
        thread.join(timeout=30)
    assert result == [0]


# Added after a mutation review of the session's changes (see the commit).
# Kills s4 (the path never added): an error that does not begin with the configuration's path
# (here not a SitegenError at all) is still said with it, once.

def test_a_reload_error_without_the_path_is_said_with_it(tmp_path):
    import json
    import threading
    import time

    from sitegen.config import load_config
    from sitegen.render.serve import serve, snapshot

    cfg = tmp_path / "sitegen.toml"
    cfg.write_text('[paths]\nsite = "site"\n', encoding="utf-8")
    config = load_config(cfg)
    site = config.path("site")

    def builder():
        site.mkdir(parents=True, exist_ok=True)
        (site / "index.html").write_text("<html><body>built</body></html>")

    def reload():
        raise RuntimeError("boom")

    stop, ready, result = threading.Event(), [], []
    thread = threading.Thread(target=lambda: result.append(serve(
        config, 0, builder=builder, stop=stop, poll_s=0.1, on_ready=ready.append,
        reload=reload, prepare=lambda new: None, config_seen=snapshot([cfg]))), daemon=True)
    thread.start()
    try:
        assert _wait_for(lambda: bool(ready), timeout_s=30)
        state = ready[0] + ".sitegen-serve/state"
        time.sleep(0.05)
        cfg.write_text('[paths]\nsite = "site"\n[site]\ntitle = "x"\n', encoding="utf-8")
        assert _wait_for(lambda: json.loads(_get(state))["error"] is not None, timeout_s=20)
        assert json.loads(_get(state))["error"] == f"{cfg}: RuntimeError: boom"
    finally:
        stop.set()
        thread.join(timeout=30)
    assert result == [0]
