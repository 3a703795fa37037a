"""``sitegen serve``: build the site, serve it on 127.0.0.1, rebuild when its inputs change.

The server only ever binds the loopback interface: it is a preview for the author, not a host.
Inputs watched (by polling modification times once a second, so no file-watching dependency is
needed): the project's ``content/`` and ``templates/`` (and sitegen's own, which they override),
the results store and the catalog file; and the configuration file, whose edit is applied as a
build would apply it (the store brought up to date with it first), except one of ``[paths]``,
which needs a restart. A rebuild renders into a temporary folder and swaps it in
(:func:`sitegen.render.site.render_site`), so the server never serves half a site; a rebuild that
fails prints its error and the previous site stays up.

Live reload, as ``mkdocs serve`` does it: every HTML page the server sends (never the files on
disk, which stay exactly what the build wrote) carries one script tag naming the build generation
it was served from. The script polls ``/.sitegen-serve/state`` once a second and reloads the page
when a newer build is up; while the last rebuild failed it shows the error in a banner over the
previous site, so an author editing a page sees both without looking at the terminal.
"""

from __future__ import annotations

import functools
import http.server
import io
import json
import os
import threading
from pathlib import Path
from typing import Callable, Iterable

from sitegen.console import log, python_warnings_logged, warnings_logged, warnings_since
from sitegen.errors import SitegenError, StoreBusyError
from sitegen.store import Store

__all__ = ["serve", "watched_paths", "snapshot", "default_builder", "inject_live_reload", "LiveState",
           "once_the_store_is_free"]

HOST = "127.0.0.1"


def once_the_store_is_free(action: Callable[[], None], *, then: str,
                           stop: threading.Event | None = None, poll_s: float = 1.0) -> bool:
    """Run ``action``; while another build holds the store, wait for it and try again.

    ``sitegen build`` refuses a store that another build is writing (two builds would redo and
    overwrite each other's crops). A preview started beside a build has no such reason to
    refuse: it says once that it waits, and what it will do then (``then``), and goes on as
    soon as that build is done. Returns True once ``action`` has run, False if ``stop`` was set
    meanwhile. Ctrl-C stops the wait like any other.
    """
    stop = stop or threading.Event()
    told = False
    while True:
        try:
            action()
            return True
        except StoreBusyError as exc:
            if not told:
                log(f"sitegen serve: {exc.reason}; serve {then} once it has finished")
                told = True
            # Wait on the lock itself: trying the action again each second said its first
            # lines (the catalog's and the store's) every time.
            while True:
                if stop.wait(poll_s):
                    return False
                if exc.lock is None or Store.lock_is_free(exc.lock):
                    break


def watched_paths(config) -> list[Path]:
    """The folders and files whose change triggers a rebuild."""
    from sitegen.render.site import REPO_ROOT

    paths = [config.root / "content", config.root / "templates", REPO_ROOT / "content",
             REPO_ROOT / "templates", config.path("results"), config.path("catalog")]
    out: list[Path] = []
    for p in paths:
        if p.resolve() not in [o.resolve() for o in out]:
            out.append(p)
    return out


def snapshot(paths: Iterable[Path], *, ignore: Iterable[Path] = ()) -> dict[str, tuple[int, int]]:
    """(mtime_ns, size) of every file under ``paths``; temporary files and ``ignore`` left out."""
    skip = [Path(p).resolve() for p in ignore]
    state: dict[str, tuple[int, int]] = {}
    for root in paths:
        root = Path(root)
        files = [root] if root.is_file() else (root.rglob("*") if root.is_dir() else [])
        for f in files:
            if f.name.startswith(".") or not f.is_file():
                continue
            resolved = f.resolve()
            if any(s == resolved or s in resolved.parents for s in skip):
                continue
            try:
                st = f.stat()
            except FileNotFoundError:  # removed between listing and stat: the next poll sees it
                continue
            state[str(f)] = (st.st_mtime_ns, st.st_size)
    return state


def _inside(path: str, folder: Path) -> bool:
    resolved = Path(path).resolve()
    return resolved == folder or folder in resolved.parents


def default_builder(config, base_url: str) -> Callable[[], None]:
    """Render the site and the paper from the store as ``build --render-only`` does (no
    analysis: serving is for reading): the store follows the catalog's labels first and its
    tables are recomputed, so that a relabelled crop moves in the tables as on its page. The
    paper is rendered too, so that ``sitegen check`` agrees after a rebuild as after a build."""
    from sitegen.build import aggregate
    from sitegen.console import few
    from sitegen.recording import order_as_catalog, sync_with_catalog
    from sitegen.render.paper import render_paper
    from sitegen.render.site import render_site
    from sitegen.store import Store

    def build() -> None:
        store = Store(config.path("results"))
        catalog = config.load_catalog()
        with store.exclusive("build"):
            for line in sync_with_catalog(store, catalog):
                log(f"store: {line}")
            order_as_catalog(store, catalog)
            # A crop just added to the catalog has no results until a build analyses it: said
            # on every rebuild, or a new row would vanish from the preview without a word.
            stored = (set(store.read_per_crop()["crop"].astype(str)) if store.has_per_crop()
                      else set())
            missing = [e.crop for e in catalog if e.crop not in stored]
            if missing:
                log(f"sitegen serve: {len(missing)} of the catalog's {len(catalog)} crops "
                    f"{'has' if len(missing) == 1 else 'have'} no results yet and "
                    f"{'is' if len(missing) == 1 else 'are'} left out of the preview "
                    f"({few(missing)}): `sitegen build` analyses "
                    f"{'it' if len(missing) == 1 else 'them'}")
            aggregate(store)
            render_site(config, store, catalog, config.path("site"), base_url=base_url, log=log)
            render_paper(config, store, config.path("paper"))

    return build


#: Where the live-reload script and the build state are served (not a path a site can hold:
#: the site's own files never start with a dot).
LIVE_PREFIX = "/.sitegen-serve/"

#: The live-reload script: it reloads when the build generation differs from the one the page
#: was served from, and shows the last rebuild's error while there is one. Text only (no HTML
#: from the error is ever parsed).
LIVE_SCRIPT = """\
(function () {
  "use strict";
  var tag = document.querySelector("script[data-sitegen-serve]");
  if (!tag) { return; }
  var served = tag.getAttribute("data-sitegen-serve");
  var banner = null;
  function say(state) {
    var warnings = state.warnings || [];
    if (!state.error && !warnings.length) {
      if (banner) { banner.remove(); banner = null; }
      return;
    }
    /* A failed rebuild in red; under --strict, a build that warned in dark amber: the site is
       this build's, and `sitegen build --strict` would fail on it. */
    var kind = state.error ? "sitegen-serve-error" : "sitegen-serve-warnings";
    if (!banner) {
      banner = document.createElement("div");
      banner.setAttribute("role", "alert");
      banner.className = kind;
      banner.style.cssText = "position:fixed;left:0;right:0;bottom:0;z-index:2147483647;" +
        "margin:0;padding:0.75em 1em;color:#fff;font:14px/1.4 monospace;" +
        "white-space:pre-wrap;max-height:40vh;overflow:auto";
      document.body.appendChild(banner);
    }
    banner.className = kind;
    banner.style.background = state.error ? "#7a1010" : "#5c3d00";
    banner.textContent = state.error
      ? "sitegen serve: the last rebuild failed; this is the previous site.\\n" + state.error
      : "sitegen serve --strict: this build warned " + warnings.length + " time(s), so " +
        "`sitegen build --strict` fails on it:\\n" + warnings.join("\\n");
  }
  function poll() {
    fetch("%(state)s", {cache: "no-store"}).then(function (r) { return r.json(); })
      .then(function (state) {
        if (String(state.generation) !== served) { location.reload(); return; }
        say(state);
        setTimeout(poll, 1000);
      })
      .catch(function () { setTimeout(poll, 2000); });  /* the server is restarting or gone */
  }
  poll();
})();
""" % {"state": LIVE_PREFIX + "state"}


class LiveState:
    """The build generation the server is on, the last rebuild's error (None after a good
    one), and under ``--strict`` the warnings of the build served; shared by the rebuild loop
    and the request handlers."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.generation = 0
        self.error: str | None = None
        self.warnings: list[str] = []

    def built(self, warnings: Iterable[str] = ()) -> None:
        with self._lock:
            self.generation += 1
            self.error = None
            self.warnings = list(warnings)

    def failed(self, error: str) -> None:
        with self._lock:
            self.error = error

    def as_json(self) -> bytes:
        with self._lock:
            # The warnings only where there are some (there are none without --strict).
            return json.dumps({"generation": self.generation, "error": self.error,
                               **({"warnings": self.warnings} if self.warnings else {})}).encode()


def inject_live_reload(html: bytes, generation: int) -> bytes:
    """``html`` with the live-reload script tag before its last ``</body>`` (or at its end)."""
    tag = (f'<script data-sitegen-serve="{generation}" src="{LIVE_PREFIX}reload.js" defer>'
           "</script>").encode()
    at = html.lower().rfind(b"</body>")
    return html + tag if at < 0 else html[:at] + tag + html[at:]


class _Handler(http.server.SimpleHTTPRequestHandler):
    def __init__(self, *args, live: LiveState | None = None, **kwargs):
        self.live = live
        super().__init__(*args, **kwargs)

    def log_message(self, format, *args):  # noqa: A002 - base-class signature
        pass

    def send_head(self):
        path = self.path.split("?", 1)[0].split("#", 1)[0]
        if self.live is not None and path.startswith(LIVE_PREFIX):
            name = path[len(LIVE_PREFIX):]
            if name == "state":
                return self._send_bytes(self.live.as_json(), "application/json")
            if name == "reload.js":
                return self._send_bytes(LIVE_SCRIPT.encode(), "text/javascript; charset=utf-8")
            self.send_error(404, "not a sitegen serve resource")
            return None
        if self.live is not None:
            target = Path(self.translate_path(self.path))
            if target.is_dir() and path.endswith("/"):
                target = target / "index.html"
            if target.suffix == ".html":
                with self.live._lock:
                    generation = self.live.generation
                try:
                    page = target.read_bytes()
                except OSError:  # not there, or the site is being swapped: the plain answer
                    return super().send_head()
                return self._send_bytes(inject_live_reload(page, generation),
                                        "text/html; charset=utf-8")
        return super().send_head()

    def _send_bytes(self, body: bytes, content_type: str):
        self.send_response(200)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        return io.BytesIO(body)

    def end_headers(self):
        # A preview must show the latest build, never a cached page.
        self.send_header("Cache-Control", "no-store")
        # Neuroglancer runs on its own origin and fetches the crop meshes the site holds
        # (neuroglancer/<crop>/): without this header the browser refuses it the files. The
        # server listens on 127.0.0.1 only. The build state (its error text names local paths)
        # is for the site's own pages: no other origin may read it.
        if not self.path.startswith(LIVE_PREFIX):
            self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()


def _ignored(config) -> list[Path]:
    # What a build writes itself: the site, and the drawings it caches (which may lie under a
    # watched folder, as a configuration kept in content/ would put them by default).
    return [config.path("site"), config.path("render_cache")]


def _as_built(before: dict, after: dict, results: Path) -> dict:
    """The inputs as a build saw them: as they were when it started (``before``), so that an edit
    saved while it ran triggers the next one, except the store, taken as the build left it
    (``after``): its own writes there, the tables, are not a change."""
    state = {path: value for path, value in before.items() if not _inside(path, results)}
    state.update({path: value for path, value in after.items() if _inside(path, results)})
    return state


def serve(config, port: int = 8000, *, builder: Callable[[], None] | None = None,
          stop: threading.Event | None = None, poll_s: float = 1.0,
          on_ready: Callable[[str], None] | None = None,
          reload: Callable[[], object] | None = None,
          prepare: Callable[[object], None] | None = None,
          config_seen: dict | None = None, strict: bool = False,
          warned_from: int | None = None) -> int:
    """Build, serve ``config.path("site")`` on http://127.0.0.1:<port>/, rebuild on change.

    Parameters
    ----------
    config : sitegen.config.Config
    port : int
        TCP port on 127.0.0.1; 0 picks a free one (see ``on_ready``).
    builder : callable, optional
        What a (re)build runs; default :func:`default_builder` (render from the store).
    stop : threading.Event, optional
        Set it to stop serving (tests); otherwise Ctrl-C stops.
    poll_s : float
        Seconds between two looks at the inputs.
    on_ready : callable, optional
        Called with the site's URL once the first build is served.
    reload : callable, optional
        Reads the configuration again (its file, with the command line's overrides) when its file
        changes: the next build renders with it, after ``prepare``. A configuration that does
        not load is shown as a failed rebuild, and the previous one stays; one whose
        ``[paths]`` moved needs a restart (the server serves the folder it started on), and
        serve says so. Without it, an edit of the file is only reported.
    prepare : callable, optional
        Run with a reloaded configuration before its first build, where its ``[analysis]``,
        ``[suite]`` or ``[data]`` changed: the command line's ``build`` that brings the store
        up to date (such an edit makes crops stale), as before the first build.
    config_seen : dict, optional
        The configuration file's :func:`snapshot` when ``config`` was read (the command line
        reads it before the store is brought up to date): an edit saved since is applied at
        once. Default: as the first build ends.
    strict : bool
        Show the warnings a build logged (the log's ``warning:`` lines, Python's warnings
        among them) over every open page, until a rebuild logs none: the preview of what
        ``sitegen build --strict`` would fail on. The site is still that build's.
    warned_from : int, optional
        The :func:`sitegen.console.warnings_logged` from which the first build's warnings are
        counted (the command line brings the store up to date before it); default: as it
        starts.

    Returns
    -------
    int
        0 after a clean stop (also one while the first build still waits for another build
        that holds the store); 2 when the first build fails (nothing to serve).
    """
    if port < 0 or port > 65535:
        raise ValueError(f"Invalid port {port!r}. Should be in 0..65535.")
    site = config.path("site")
    live = LiveState()
    httpd = http.server.ThreadingHTTPServer(
        (HOST, port), functools.partial(_Handler, directory=str(site), live=live))
    url = f"http://{HOST}:{httpd.server_address[1]}/"
    build = builder or default_builder(config, url)
    watched = watched_paths(config)
    ignored = _ignored(config)
    results = Path(config.path("results")).resolve()
    stop = stop or threading.Event()
    before: dict = {}

    # The count of warnings logged before the build now served began (see served_warnings).
    warned = warnings_logged() if warned_from is None else warned_from

    def first_build() -> None:
        # The inputs as the first build starts: an edit saved while it runs is then built next,
        # as after any rebuild.
        before.clear()
        before.update(snapshot(watched, ignore=ignored))
        with python_warnings_logged():
            build()

    def served_warnings() -> list[str]:
        """Under --strict, the warnings since the last build's start (said in the log once)."""
        lines = warnings_since(warned) if strict else []
        if lines:
            log(f"sitegen serve: --strict: the build warned {len(lines)} time(s) (above); "
                "open pages say so until a rebuild warns no more")
        return lines

    try:
        built = once_the_store_is_free(first_build, then="builds the site", stop=stop,
                                       poll_s=poll_s)
    except (SitegenError, OSError, ValueError) as exc:
        log(f"sitegen serve: error: the first build failed: {exc}")
        httpd.server_close()
        return 2
    except KeyboardInterrupt:   # the command line says what was kept
        httpd.server_close()
        raise
    if not built:   # stopped while waiting for another build
        httpd.server_close()
        return 0
    live.warnings = served_warnings()   # (no page is served yet)
    state = _as_built(before, snapshot(watched, ignore=ignored), results)
    # The configuration's file: an edit of it is applied through ``reload`` (else reported).
    source = Path(config.source) if getattr(config, "source", None) else None
    config_state = (config_seen if config_seen is not None
                    else snapshot([source]) if source is not None else {})
    # A reload that failed: said over every rebuild's site until one succeeds (a rebuild for
    # another edit, with the configuration before, must not clear it as if all were well).
    config_error: str | None = None
    # After a reload: the store is to be brought up to date (``prepare``) before the next build,
    # and that build runs whatever else changed.
    unprepared = force = False
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    # The configuration's file is looked at too (an edit of it is applied, or reported).
    log(f"sitegen serve: {url} (Ctrl-C to stop); watching "
        f"{', '.join(map(str, [*watched, *([source] if source is not None else [])]))}")
    if on_ready:
        on_ready(url)
    waiting = False   # for another build that holds the store, to rebuild once it is done
    try:
        while not stop.wait(poll_s):
            if source is not None and snapshot([source]) != config_state:
                config_state = snapshot([source])
                if reload is None:
                    log(f"sitegen serve: {source} changed; stop and start serve again to apply "
                        "it (this preview keeps the configuration it started with)")
                else:
                    try:
                        new = reload()
                    except Exception as exc:  # noqa: BLE001 - a broken edit must not stop the preview
                        said = (str(exc) if isinstance(exc, SitegenError)
                                else f"{type(exc).__name__}: {exc}")
                        # The configuration's own errors begin with its path: not said twice.
                        config_error = (said if said.startswith(str(source))
                                        else f"{source}: {said}")
                        live.failed(config_error)
                        log(f"sitegen serve: {source} changed but does not load, still serving "
                            f"with the configuration before the edit: {exc}")
                        continue
                    config_error = None
                    if new.paths != config.paths or new.root != config.root:
                        log(f"sitegen serve: {source} changed its [paths]; stop and start serve "
                            f"again to apply them (this preview serves {site})")
                    else:
                        stale = (new.analysis, new.suite, new.data) != (
                            config.analysis, config.suite, config.data)
                        config, watched = new, watched_paths(new)
                        if builder is None:
                            build = default_builder(new, url)
                        force = True
                        unprepared = unprepared or (stale and prepare is not None)
                        log(f"sitegen serve: {source} changed; rebuilding with it")
            now = snapshot(watched, ignore=ignored)
            if now == state and not waiting and not force:
                # (waiting: try again, whatever changed since)
                continue
            # A file added, removed or modified (a modified one differs in both snapshots).
            changed = sorted({path for path in set(now) | set(state)
                              if now.get(path) != state.get(path)})
            if not waiting and changed:
                log(f"sitegen serve: {len(changed)} file(s) changed, e.g. "
                    f"{os.path.relpath(changed[0])}; rebuilding")
            force = False
            warned = warnings_logged()
            try:
                if unprepared:
                    # The store first (its crops stale after an [analysis] edit are analysed,
                    # as before the first build), then the site and the paper; until both are
                    # done the previous site is served, and a failure is retried on the next
                    # change.
                    with python_warnings_logged():
                        prepare(config)
                    unprepared = False
                with python_warnings_logged():
                    build()
                live.built(served_warnings())
                if config_error is not None:
                    live.failed(config_error)
                waiting = False
                log("sitegen serve: rebuilt (open pages reload)")
            except StoreBusyError as exc:
                # A build run beside serve holds the store: its writes are not taken as built,
                # so the next look tries again, until that build is done (serve once stayed on
                # this error, and on its banner, for good: the other build's last writes, to the
                # site and the paper, are not inputs it watches).
                if not waiting:
                    log(f"sitegen serve: {exc}; serve rebuilds once it has finished")
                waiting = True
                continue
            except Exception as exc:  # noqa: BLE001 - a broken edit must not stop the preview
                waiting = False
                # sitegen's own errors say what is wrong in their text, as the log line does
                # ("ConfigError: .../index.md:51: PageError: ..." named two classes, the first
                # no help); anything else is unexpected, and its type is part of the news.
                live.failed(str(exc) if isinstance(exc, SitegenError)
                            else f"{type(exc).__name__}: {exc}")
                log(f"sitegen serve: rebuild failed, still serving the previous site: {exc}")
            state = _as_built(now, snapshot(watched, ignore=ignored), results)
    except KeyboardInterrupt as exc:
        # Ctrl-C (or a SIGTERM) is how a preview server is meant to end: one line, exit 0.
        # A rebuild it cut short keeps what was finished, as an interrupted build does.
        from sitegen.stop import Terminated

        log(f"sitegen serve: stopped ({'SIGTERM' if isinstance(exc, Terminated) else 'Ctrl-C'})"
            "; the store keeps what was finished")
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=5)
    return 0
