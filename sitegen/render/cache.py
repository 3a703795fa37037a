"""A content-addressed cache of rendered images, so that a re-render redraws only what changed.

Drawing is most of a render's time (matplotlib: each crop's histograms and its three posters; of a
render-only build of the 20-crop demo, some 60 %), and most renders draw the same images again:
``sitegen serve`` after an edit of a page, a build after one crop changed. Each image is kept under
a key that hashes everything it is drawn from (the arrays, the labels, the source of the module
that draws it and the matplotlib version), so a changed input or drawing code is a new key, never
a stale image.

Entries are folders ``<key>/`` holding the files, written to a temporary folder and renamed into
place, so a reader sees a whole entry or none. An entry's time is refreshed when it is used, and
:meth:`RenderCache.prune` removes those unused for :data:`MAX_AGE_DAYS`.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import re
import shutil
import tempfile
import time
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

__all__ = ["RenderCache", "cache_key", "MAX_AGE_DAYS"]

#: Entries not used for this long are removed by :meth:`RenderCache.prune`.
MAX_AGE_DAYS = 30
#: The names of the cache's own folders: an entry (a key) and an entry being written.
_KEY_RE = re.compile(r"^[0-9a-f]{32}$")
_STAGING_RE = re.compile(r"^\.[0-9a-f]{32}\..+$")
#: Each entry's file of sha256 digests, written last: an entry without it is not whole.
DIGESTS = "digests.json"


@functools.lru_cache(maxsize=None)
def _code_digest(files: tuple[str, ...]) -> bytes:
    """One digest of the files' sources, read once per process: the code that runs is the code
    that was imported, whatever is edited on disk meanwhile."""
    h = hashlib.sha256()
    for path in files:
        h.update(Path(path).read_bytes())
    return h.digest()


def drawing_code() -> tuple[str, ...]:
    """The source files an image may depend on: every module of :mod:`sitegen.render` (the
    drawing code, the number formatter, the mesh frame), and the statistics, schema and suite
    labels the figures print. Erring wide: an edit of any of them redraws every image once,
    which costs a render; a missing one would leave a stale image."""
    package = Path(__file__).resolve().parents[1]
    files = sorted((package / "render").glob("*.py"))
    files += [package / name for name in ("stats.py", "schema.py", "suite_stats.py")]
    return tuple(str(f) for f in files)


def cache_key(kind: str, *parts: object, code: Iterable[str] | None = None) -> str:
    """A hex key of ``parts`` (arrays by dtype, shape and bytes; anything else by ``repr``), the
    source of the ``code`` files (default :func:`drawing_code`), matplotlib's version and its
    current settings (``rcParams``)."""
    import matplotlib

    h = hashlib.sha256()
    h.update(kind.encode())
    h.update(matplotlib.__version__.encode())
    # The settings a drawing obeys (a matplotlibrc in the project folder, MPLCONFIGDIR).
    h.update(repr(sorted(matplotlib.rcParams.items())).encode())
    h.update(_code_digest(tuple(drawing_code() if code is None else code)))
    for part in parts:
        if isinstance(part, np.ndarray):
            a = np.ascontiguousarray(part)
            h.update(f"{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
        else:
            h.update(repr(part).encode())
        h.update(b"\x00")
    return h.hexdigest()[:32]


class RenderCache:
    """Rendered files by key in ``folder``; ``RenderCache(None)`` keeps nothing."""

    def __init__(self, folder: Path | str | None) -> None:
        self.folder = None if folder is None else Path(folder)
        self.hits = 0
        self.misses = 0

    def get(self, key: str, names: Iterable[str], *, count: bool = True) -> dict[str, bytes] | None:
        """The files ``names`` of entry ``key``, or None when the entry is missing, partial or
        damaged (each file is checked against the digest written with it; a damaged entry is
        removed, so that the next :meth:`put` writes it again).

        Each call counts one hit or one miss, unless ``count`` is false: a caller that reads one
        entry in two calls (an index, then the files it names) counts the second only, so that
        a render's hits and misses each count drawings."""
        if self.folder is None:
            return None
        entry = self.folder / key
        try:
            digests = json.loads((entry / DIGESTS).read_text(encoding="utf-8"))
            files = {name: (entry / name).read_bytes() for name in names}
            if any(hashlib.sha256(data).hexdigest() != digests.get(name)
                   for name, data in files.items()):
                raise ValueError("damaged entry")
        except (OSError, ValueError, TypeError, AttributeError):
            self.misses += count
            if entry.is_dir():
                shutil.rmtree(entry, ignore_errors=True)
            return None
        with contextlib.suppress(OSError):
            os.utime(entry)
        self.hits += count
        return files

    def put(self, key: str, files: Mapping[str, bytes]) -> None:
        """Keep ``files`` as entry ``key`` (whole or not at all; a failure only costs the cache)."""
        if self.folder is None:
            return
        entry = self.folder / key
        if (entry / DIGESTS).is_file():
            return
        staging = None
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            staging = Path(tempfile.mkdtemp(prefix=f".{key}.", dir=self.folder))
            for name, data in files.items():
                with open(staging / name, "wb") as fh:
                    fh.write(data)
                    fh.flush()
                    os.fsync(fh.fileno())
            digests = {name: hashlib.sha256(data).hexdigest() for name, data in files.items()}
            (staging / DIGESTS).write_text(json.dumps(digests), encoding="utf-8")
            if entry.exists():  # an entry without its digests: a damaged one, replaced
                shutil.rmtree(entry, ignore_errors=True)
            os.replace(staging, entry)
        except OSError:
            if staging is not None:
                shutil.rmtree(staging, ignore_errors=True)

    def prune(self, max_age_days: float = MAX_AGE_DAYS) -> int:
        """Remove entries (and staging leftovers) unused for ``max_age_days``; returns how many.

        Only folders named as this cache names them (a key, or a staging folder of one) are ever
        touched: whatever else the folder holds is not the cache's to remove.
        """
        if self.folder is None or not self.folder.is_dir():
            return 0
        cutoff = time.time() - max_age_days * 86400
        removed = 0
        for entry in self.folder.iterdir():
            if not (_KEY_RE.match(entry.name) or _STAGING_RE.match(entry.name)):
                continue
            with contextlib.suppress(OSError):
                if entry.is_dir() and not entry.is_symlink() and entry.stat().st_mtime < cutoff:
                    shutil.rmtree(entry, ignore_errors=True)
                    removed += 1
        return removed
