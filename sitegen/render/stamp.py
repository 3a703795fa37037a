"""Stamps: which state of the results store a rendered output was made from.

A renderer writes ``sitegen-stamp.json`` into its output folder (``site/``, ``paper/generated/``)
after everything else, holding the SHA-256 of every file of the store it read. ``sitegen check``
hashes the store again and names each file that changed, appeared or disappeared since.

Content hashes catch a changed number even when clocks or copies make the output look newer; the
check also compares modification times (:func:`newer_than`), so an output older than its store
is reported too, saying that the content is the same. The stamp is written last (the paper's is
removed first), so a folder without one is a render that did not finish.

The stamp also holds the SHA-256 of every file the renderer wrote (``outputs``), so that check
finds a page, a table or a mesh edited, corrupted or deleted after the render
(:func:`changed_outputs`): the numbers check reads only the numbers the pages mark, and nothing
else would notice a hand-edited paragraph, a truncated mesh or a missing figure. Files the
renderer did not write (latexmk's PDF and its by-products beside the paper's files) are not
its outputs and are left alone.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Iterable, Mapping

from sitegen.store import SET_ASIDE_DIR, Store, atomic_writer

__all__ = ["STAMP_FILE", "store_digest", "output_digest", "write_stamp", "read_stamp",
           "changed_files", "changed_inputs", "changed_outputs", "added_outputs", "newer_than",
           "KEPT_IN_SITE"]

STAMP_FILE = "sitegen-stamp.json"
STAMP_FORMAT = 1


def _store_files(store: Store) -> list[Path]:
    # Dot-files are the store's temporary files and its manifest lock: not data. The set-aside
    # area holds crops the catalog does not list, which no renderer reads.
    if not store.root.is_dir():
        return []
    return sorted(p for p in store.root.rglob("*")
                  if p.is_file() and not any(part.startswith(".")
                                             for part in p.relative_to(store.root).parts)
                  and p.relative_to(store.root).parts[0] != SET_ASIDE_DIR)


def store_digest(store: Store) -> dict[str, str]:
    """SHA-256 of every data file of the store, by path relative to the store's root.

    Returns
    -------
    dict of str to str
        ``{"membrane_topology_per_crop.csv": "<hex>", "tables/overall.csv": "<hex>", ...}``,
        sorted by path; paths use '/' separators.
    """
    digest = {}
    for path in _store_files(store):
        digest[path.relative_to(store.root).as_posix()] = hashlib.sha256(
            path.read_bytes()).hexdigest()
    return digest


def output_digest(out_dir: Path | str, names: Iterable[str]) -> dict[str, str]:
    """SHA-256 of each of ``names`` (paths relative to ``out_dir``, '/'-separated) that exists
    as a file there, by name, sorted."""
    root = Path(out_dir)
    return {name: hashlib.sha256((root / name).read_bytes()).hexdigest()
            for name in sorted(set(names)) if (root / name).is_file()}


def write_stamp(out_dir: Path | str, store: Store, *, what: str,
                inputs: Mapping[str, str] | None = None,
                outputs: Iterable[str] | None = None) -> Path:
    """Write ``<out_dir>/sitegen-stamp.json`` recording the store's current content.

    Call it last, after every other file of the output is written, so that a render interrupted
    half-way leaves the previous stamp (or none), never a stamp claiming a complete render.

    Parameters
    ----------
    out_dir : path-like
        The output folder.
    store : Store
        The store the output was rendered from.
    what : str
        What the output is ('site', 'paper'), for people reading the file.
    inputs : mapping of str to str, optional
        Digests of what else the output was made from (the site's pages, templates, catalog and
        settings: :func:`sitegen.render.site.site_inputs`), compared by :func:`changed_inputs`.
    outputs : iterable of str, optional
        The files the renderer wrote, relative to ``out_dir``: their digests, taken now, are
        compared by :func:`changed_outputs`. The stamp itself is never among them.
    """
    path = Path(out_dir) / STAMP_FILE
    # The store by its absolute path, and by its path from the output folder: a project moved
    # or cloned whole (site, paper and store together) is still the same store.
    data = {"format": STAMP_FORMAT, "what": what, "store": str(store.root.resolve()),
            "files": store_digest(store)}
    try:
        data["store_from_output"] = Path(os.path.relpath(store.root.resolve(),
                                                         Path(out_dir).resolve())).as_posix()
    except ValueError:   # Windows: the store on another drive has no path from the output
        pass
    if inputs is not None:
        data["inputs"] = dict(inputs)
    if outputs is not None:
        data["outputs"] = output_digest(out_dir, (n for n in outputs if n != STAMP_FILE))
    with atomic_writer(path, mode="w") as handle:
        handle.write(json.dumps(data, indent=1, sort_keys=True) + "\n")
    return path


def rendered_from_elsewhere(out_dir: Path | str, store) -> str | None:
    """The store an output's stamp names when it is not ``store`` (neither by its absolute path
    nor by its path from the output folder), else None (also without a stamp). An output copied
    alone beside another store at the same relative place is taken as that store's: its files'
    digests then tell them apart, number by number, rather than this one line."""
    stamp = read_stamp(out_dir) if Path(out_dir).is_dir() else None
    recorded = (stamp or {}).get("store")
    if not recorded:
        return None
    here = store.root.resolve()
    if Path(recorded) == here:
        return None
    relative = stamp.get("store_from_output")
    if isinstance(relative, str) and (Path(out_dir).resolve() / relative).resolve() == here:
        return None
    return str(recorded)


def read_stamp(out_dir: Path | str) -> dict | None:
    """The stamp of ``out_dir``, or None when there is none or it is unreadable."""
    path = Path(out_dir) / STAMP_FILE
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("files"), dict):
        return None
    return data


def _differences(then: Mapping[str, str], now: Mapping[str, str]) -> list[str]:
    """``'<name> changed'``, ``added`` or ``removed`` for each name whose digest differs."""
    out = []
    for name in sorted(set(then) | set(now)):
        if name not in now:
            out.append(f"{name} removed")
        elif name not in then:
            out.append(f"{name} added")
        elif then[name] != now[name]:
            out.append(f"{name} changed")
    return out


def changed_files(stamp: Mapping, store: Store) -> list[str]:
    """Store files that differ from the stamp: ``'<path> changed'``, ``added``, ``removed``."""
    return _differences(stamp["files"], store_digest(store))


def changed_inputs(stamp: Mapping, inputs: Mapping[str, str]) -> list[str]:
    """Inputs other than the store that differ from the stamp's record of them (none when the
    stamp records none): ``'<name> changed'``, ``added`` or ``removed``."""
    then = stamp.get("inputs")
    return _differences(then, inputs) if isinstance(then, Mapping) else []


def changed_outputs(stamp: Mapping, out_dir: Path | str) -> list[str]:
    """The renderer's files that differ from the stamp's record of them: ``'<name> changed'`` or
    ``'<name> removed'`` (none when the stamp records no outputs, as a stamp written before
    sitegen recorded them does not)."""
    then = stamp.get("outputs")
    if not isinstance(then, Mapping):
        return []
    return _differences(then, output_digest(out_dir, then))


#: Files of a site folder that are not the render's and that a render keeps: the hand-written
#: README a repository tracks there.
KEPT_IN_SITE = ("README.md",)


def added_outputs(stamp: Mapping, out_dir: Path | str, keep: Iterable[str] = ()) -> list[str]:
    """Files of ``out_dir`` that the render recorded in ``stamp`` did not write (a page or a
    folder added by hand after it), by '/'-separated path, sorted; ``keep``, the stamp itself
    and dot-files are left out. None are named where the stamp records no outputs."""
    then = stamp.get("outputs")
    if not isinstance(then, Mapping):
        return []
    root = Path(out_dir)
    skip = {STAMP_FILE, *keep}
    # Dot-files are a desktop's or an editor's (.DS_Store, a swap file), not a page someone
    # added: a render never writes one it does not record (its .nojekyll is recorded).
    return sorted(name for name in (p.relative_to(root).as_posix() for p in root.rglob("*")
                                    if p.is_file())
                  if name not in then and name not in skip
                  and not any(part.startswith(".") for part in name.split("/")))


def newer_than(out_dir: Path | str, store: Store) -> list[str]:
    """Store files modified after the newest file of ``out_dir``: a store touched or copied after
    the render, whose files' hashes still match its stamp (check then says the content is the
    same)."""
    outputs = [p for p in Path(out_dir).rglob("*") if p.is_file()]
    if not outputs:
        return []
    newest_output = max(p.stat().st_mtime for p in outputs)
    return [p.relative_to(store.root).as_posix() for p in _store_files(store)
            if p.stat().st_mtime > newest_output]
