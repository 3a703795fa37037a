"""``sitegen serve``: build the site, serve it on 127.0.0.1, rebuild when its inputs change.

The server only ever binds the loopback interface: it is a preview for the author, not a host.
Inputs watched (by polling modification times once a second, so no file-watching dependency is
needed): the project's ``content/`` and ``templates/`` (and sitegen's own, which they override),
the results store and the catalog file. A rebuild renders into a temporary folder and swaps it in
(:func:`sitegen.render.site.render_site`), so the server never serves half a site; a rebuild that
fails prints its error and the previous site stays up.
"""

from __future__ import annotations

import functools
import http.server
import os
import sys
import threading
from pathlib import Path
from typing import Callable, Iterable

from sitegen.errors import SitegenError

__all__ = ["serve", "watched_paths", "snapshot", "default_builder"]

HOST = "127.0.0.1"


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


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


def default_builder(config, base_url: str) -> Callable[[], None]:
    """Render the site from the store as ``build --render-only`` does (no analysis: serving is
    for reading): the store follows the catalog's labels first and its tables are recomputed, so
    that a relabelled crop moves in the tables as on its page."""
    from sitegen.build import aggregate, sync_with_catalog
    from sitegen.catalog import load_catalog
    from sitegen.render.site import render_site
    from sitegen.store import Store

    def build() -> None:
        store = Store(config.path("results"))
        catalog = load_catalog(config.path("catalog"))
        with store.exclusive("build"):
            for line in sync_with_catalog(store, catalog):
                _log(f"store: {line}")
            aggregate(store)
            render_site(config, store, catalog, config.path("site"), base_url=base_url, log=_log)

    return build


class _Handler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # noqa: A002 - base-class signature
        pass

    def end_headers(self):
        # A preview must show the latest build, never a cached page.
        self.send_header("Cache-Control", "no-store")
        # Neuroglancer runs on its own origin and fetches the crop meshes the site holds
        # (neuroglancer/<crop>/): without this header the browser refuses it the files. The
        # server listens on 127.0.0.1 only, so this exposes nothing beyond this machine.
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()


def serve(config, port: int = 8000, *, builder: Callable[[], None] | None = None,
          stop: threading.Event | None = None, poll_s: float = 1.0,
          on_ready: Callable[[str], None] | None = None) -> int:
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

    Returns
    -------
    int
        0 after a clean stop; 2 when the first build fails (nothing to serve).
    """
    if port < 0 or port > 65535:
        raise ValueError(f"Invalid port {port!r}. Should be in 0..65535.")
    site = config.path("site")
    httpd = http.server.ThreadingHTTPServer(
        (HOST, port), functools.partial(_Handler, directory=str(site)))
    url = f"http://{HOST}:{httpd.server_address[1]}/"
    build = builder or default_builder(config, url)
    watched = watched_paths(config)
    try:
        build()
    except (SitegenError, OSError, ValueError) as exc:
        _log(f"sitegen serve: error: the first build failed: {exc}")
        httpd.server_close()
        return 2
    state = snapshot(watched, ignore=[site])
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    _log(f"sitegen serve: {url} (Ctrl-C to stop); watching {', '.join(map(str, watched))}")
    if on_ready:
        on_ready(url)
    stop = stop or threading.Event()
    try:
        while not stop.wait(poll_s):
            now = snapshot(watched, ignore=[site])
            if now == state:
                continue
            changed = sorted(set(now.items()) ^ set(state.items()))
            _log(f"sitegen serve: {len(changed)} change(s), e.g. {os.path.relpath(changed[0][0])}; "
                 "rebuilding")
            try:
                build()
                _log("sitegen serve: rebuilt")
            except Exception as exc:  # noqa: BLE001 - a broken edit must not stop the preview
                _log(f"sitegen serve: rebuild failed, still serving the previous site: {exc}")
            # After the build: its own writes to the store (the tables) are not a change.
            state = snapshot(watched, ignore=[site])
    except KeyboardInterrupt:
        pass
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=5)
    return 0
