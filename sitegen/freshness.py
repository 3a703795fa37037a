"""What a crop's stored results depend on, and whether they still hold.

A crop's Metric 8 results and its wider-suite rows each have a *fingerprint*: a hash of the
crop's source identity (:func:`source_identity`: its source, the ECS classes and scale level
read, a phantom's generator), the parameters they use, and the code that computes them
(:func:`code_version`, :func:`suite_code_version`: hashes of the analysis and reader sources,
so that an edit of the site's templates leaves every crop fresh). A build analyses a crop again
when a fingerprint differs (:func:`stale_reasons` says why, in a user's words), when its stored
files are incomplete, or when its data changed in place (:func:`crop_data_changed`, by the
record its manifest entry keeps of the crop's files or remote metadata documents).
``sitegen check`` uses the same functions, so the two agree on what is fresh.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path
from typing import Any, Mapping, NamedTuple

from . import __version__
from .catalog import Catalog, CatalogEntry
from .config import Config
from .io import crop_files, data_changed, data_record, local_path
from .remote import REMOTE_ERRORS, is_remote, metadata_record

__all__ = ["code_version", "suite_code_version", "SUITE_ONLY_MODULES", "source_identity",
           "params_dict", "suite_dict", "data_classes", "crop_fingerprint", "suite_fingerprint",
           "recorded_spelling", "stored_freshness", "stale_reasons", "crop_data_changed",
           "DataLook", "DATA_SAME", "DATA_CHANGED", "DATA_UNREADABLE", "DATA_UNSEEN",
           "DATA_UNREACHED", "unreached_reason"]


def data_classes(config: Config) -> list[str]:
    """The label classes a build reads from each crop: ``cell`` and the ECS classes."""
    return ["cell", *config.data.ecs_classes]


def _source_hash(*parts: str) -> str:
    """SHA-256 (12 hex digits) of the Python sources under ``sitegen/<part>`` (file or folder)."""
    package = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for part in parts:
        target = package / part
        files = sorted(target.rglob("*.py")) if target.is_dir() else [target]
        for path in files:
            digest.update(path.relative_to(package).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


#: Modules only the wider suite runs: editing them leaves Metric 8's results fresh.
SUITE_ONLY_MODULES = ("suite.py", "roughness.py", "suite_calibration.py")


def _analysis_sources(*, suite: bool) -> list[str]:
    package = Path(__file__).resolve().parent / "analysis"
    # Every module, in sub-packages too (none yet), named by its path inside the package.
    names = sorted(p.relative_to(package).as_posix() for p in package.rglob("*.py"))
    return [f"analysis/{n}" for n in names if suite or n not in SUITE_ONLY_MODULES] + ["io.py"]


def code_version() -> str:
    """sitegen's version and a hash of the code that decides a crop's Metric 8 results.

    That code is the analysis (less the modules only the wider suite runs,
    :data:`SUITE_ONLY_MODULES`) and the reader (how labels, ECS classes and offsets are read).
    Hashing their sources rather than taking a git commit means that editing the site's templates
    does not make every crop stale, while any change to the numerics or the reading does.
    """
    return f"{__version__}+analysis.{_source_hash(*_analysis_sources(suite=False))}"


def suite_code_version() -> str:
    """The same for the wider suite's rows: the whole analysis package (the suite surfaces cells
    with Metric 8's own steps) and the reader."""
    return f"{__version__}+suite.{_source_hash(*_analysis_sources(suite=True))}"


def params_dict(config: Config) -> dict[str, Any]:
    """What Metric 8's results depend on in the configuration: its ``[analysis]`` table."""
    return dataclasses.asdict(config.analysis)


def suite_dict(config: Config) -> dict[str, Any]:
    """What the suite's rows depend on in the configuration: its own table, and the Gaussian with
    which it surfaces every cell (Metric 8's ``surface_sigma_vox``)."""
    return {**dataclasses.asdict(config.suite),
            "surface_sigma_vox": config.analysis.surface_sigma_vox}


#: The fields of :func:`source_identity` that are settings of ``sitegen.toml``, by the name the
#: file gives them: a build's or check's line names ``data.ecs_classes``, the key a user edits,
#: not the record's ``source.ecs_classes``.
SETTING_NAMES = {"source.ecs_classes": "data.ecs_classes", "source.scale": "data.scale"}


def source_differences(then: Mapping[str, Any],
                       now: Mapping[str, Any]) -> list[tuple[str, str, str]]:
    """``field_differences`` of two source identities, each named as a user knows it
    (:data:`SETTING_NAMES`; the other fields keep their ``source.`` name)."""
    from .records import field_differences

    return [(SETTING_NAMES.get(name, name), was, is_now)
            for name, was, is_now in field_differences(then, now, "source.")]


def source_identity(entry: CatalogEntry, config: Config) -> dict[str, Any]:
    """What identifies the crop's input: its source, and which classes and level are read."""
    identity = {
        "source": entry.source,
        "dataset": entry.dataset,
        "ecs_classes": list(config.data.ecs_classes),
        "scale": config.data.scale,
    }
    if entry.cell_id is not None:
        # Only where the catalog names one: the usual choice keeps the identity it always had.
        identity["cell_id"] = entry.cell_id
    if entry.is_phantom:
        # A phantom is made by code: a change to the generator is a change of the input.
        from .phantoms.layout import generator_hash

        identity["generator"] = generator_hash()
    return identity


def _hash(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:20]


def crop_fingerprint(entry: CatalogEntry, config: Config, version: str | None = None) -> str:
    """A hash of everything a crop's Metric 8 row and arrays depend on. Its stored GLBs and
    decimated cell meshes are made by :mod:`sitegen.render` code outside the hash
    (:func:`code_version`), so after an edit there they follow only with ``--force``."""
    return _hash({"source": source_identity(entry, config), "params": params_dict(config),
                  "code": version or code_version()})


def suite_fingerprint(entry: CatalogEntry, config: Config, version: str | None = None) -> str:
    """A hash of everything a crop's wider-suite rows depend on. Kept apart from
    :func:`crop_fingerprint`, so that a change of ``[suite]`` re-runs the suite alone, and a
    change of an ``[analysis]`` key the suite does not use re-runs Metric 8 alone."""
    # The suite measures the whole crop, whichever cell Metric 8 analyses.
    source = {k: v for k, v in source_identity(entry, config).items() if k != "cell_id"}
    return _hash({"source": source, "suite": suite_dict(config),
                  "code": version or suite_code_version()})


def recorded_spelling(catalog: Catalog, config: Config, entry: CatalogEntry,
                      recorded: Any) -> CatalogEntry | None:
    """``entry`` as its manifest record ``recorded`` spells its source, when that spelling
    differs from the catalog's but names the same local folder (``../data/c1`` for
    ``/home/me/data/c1``, a ``file://`` URL for a path) and nothing else of the source's
    identity changed; None otherwise. Such a crop is the same input, written another way."""
    if (not isinstance(recorded, Mapping) or entry.is_phantom
            or not isinstance(recorded.get("source"), Mapping)):
        return None
    before = recorded["source"].get("source")
    if not isinstance(before, str) or before == entry.source or before.startswith("phantom:"):
        return None
    was = dataclasses.replace(entry, source=before)
    now_folder, was_folder = (local_path(catalog.resolve_source(e)) for e in (entry, was))
    if now_folder is None or was_folder is None or (
            os.path.normpath(now_folder.absolute()) != os.path.normpath(was_folder.absolute())):
        return None
    if recorded["source"] != source_identity(was, config):
        return None       # something else of its identity changed too (classes, level)
    return was


def stored_freshness(store, entry: CatalogEntry, fingerprints: tuple[str, str], manifest: dict,
                     rows: set[str]) -> tuple[bool, bool]:
    """Whether the crop's stored (Metric 8 results, wider-suite rows) are fresh: each needs its
    fingerprint, and both need the crop's row and readable files (else the crop is run whole)."""
    recorded = manifest.get("crops", {}).get(entry.crop, {})
    if not (entry.crop in rows and store.crop_files_readable(entry.crop)):
        return False, False
    return (recorded.get("fingerprint") == fingerprints[0],
            recorded.get("suite_fingerprint") == fingerprints[1])


def _source_change(then: Any, now: Mapping[str, Any]) -> str:
    """'its source changed', or, where only the server of a remote source moved (another host,
    port or scheme, the same path), 'its server changed (http://a:8765 -> http://a:8767)': one
    reason for all the crops of a moved server, which a user can tell from a new crop."""
    from urllib.parse import urlparse

    was = then.get("source") if isinstance(then, Mapping) else None
    if isinstance(was, str):
        a, b = urlparse(was), urlparse(str(now.get("source", "")))
        remote = {"http", "https", "s3", "gs"}
        if (a.scheme in remote and b.scheme in remote and a.path == b.path
                and a.query == b.query and (a.scheme, a.netloc) != (b.scheme, b.netloc)):
            return f"its server changed ({a.scheme}://{a.netloc} -> {b.scheme}://{b.netloc})"
    return "its source changed"


def stale_reasons(config: Config, entry: CatalogEntry, recorded: Mapping[str, Any] | None,
                  versions: tuple[str, str]) -> list[str]:
    """Why a crop with stale results is analysed again, in a user's words: what its manifest
    entry recorded that the catalog, the configuration or the code now give otherwise."""
    if not isinstance(recorded, Mapping) or "fingerprint" not in recorded:
        return ["not analysed before"]
    from .records import field_differences

    reasons = []
    then_source, now_source = recorded.get("source"), source_identity(entry, config)
    if then_source != now_source:
        # Which part, as check names it: a [data] edit is not "its source changed".
        parts = (source_differences(then_source, now_source)
                 if isinstance(then_source, Mapping) else [("source.source", "", "")])
        for name, then, now in parts:
            if (name == "source.generator" and isinstance(then_source, Mapping)
                    and then_source.get("source") != now_source.get("source")):
                continue   # a phantom replaced by data (or back): its source changed, no more
            reason = {"source.source": _source_change(then_source, now_source),
                      "source.generator": "the phantom generator changed",
                      "source.cell_id": "the catalog's cell_id changed"}.get(
                          name, f"{name} {then} -> {now}")
            if reason not in reasons:
                reasons.append(reason)
    compared = [(recorded.get("params"), params_dict(config), "analysis.")]
    if isinstance(recorded.get("suite"), Mapping):
        # The suite's record holds the [analysis] key it shares, named once, as analysis.*.
        def own(record):
            return {k: v for k, v in record.items() if k != "surface_sigma_vox"}

        compared.append((own(recorded["suite"]), own(suite_dict(config)), "suite."))
    reasons += [f"{name} {then} -> {now}" for then_record, now_record, prefix in compared
                if isinstance(then_record, Mapping)
                for name, then, now in field_differences(then_record, now_record, prefix)]
    if recorded.get("code_version") != versions[0]:
        reasons.append("the analysis code changed")
    if "suite_code_version" in recorded and recorded["suite_code_version"] != versions[1]:
        reasons.append("the suite's code changed")
    return reasons or ["its stored files are incomplete"]


#: What :func:`crop_data_changed` finds of a crop's data.
DATA_SAME, DATA_CHANGED, DATA_UNREADABLE, DATA_UNSEEN, DATA_UNREACHED = (
    "same", "changed", "unreadable", "unseen", "unreached")


class DataLook(NamedTuple):
    """What :func:`crop_data_changed` found: its status (a ``DATA_*``), a record to keep in the
    crop's manifest entry or None, and, for :data:`DATA_UNREACHED` and :data:`DATA_UNSEEN`,
    why, in words."""

    status: str
    record: dict[str, str] | None = None
    reason: str | None = None


def unreached_reason(exc: BaseException) -> str:
    """A server's error in words that crops refused alike share, so the build log groups them:
    an HTTP answer by its status and message (aiohttp's text names each document's URL), any
    other error by its type and message (a connection refused names the host, not the crop)."""
    status, message = getattr(exc, "status", None), getattr(exc, "message", None)
    if isinstance(status, int):
        return f"{type(exc).__name__}: HTTP {status}" + (f" {message}" if message else "")
    # aiohttp names the TLS context it would have used, also for a plain http:// server that
    # refused the connection ("Cannot connect to host h:80 ssl:default [...]"): no help here.
    text = str(exc).replace(" ssl:default", "").strip()
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def timed_out(exc: BaseException) -> bool:
    """Whether ``exc`` is a wait that ran out (a connection or read timeout), which
    ``[data] read_timeout_s`` sets, rather than a refusal or an unknown host."""
    import asyncio

    return isinstance(exc, (TimeoutError, asyncio.TimeoutError)) or "Timeout" in type(exc).__name__


def crop_data_changed(config: Config, catalog: Catalog, entry: CatalogEntry,
                      recorded: dict, *, remote: bool = True) -> DataLook:
    """Whether a crop's data changed in place since its results were computed, by the record
    its manifest entry keeps (:func:`sitegen.io.data_record`, or for a remote crop
    :func:`sitegen.remote.metadata_record`), as a :class:`DataLook`: its status
    :data:`DATA_SAME`, :data:`DATA_CHANGED`, or :data:`DATA_UNREADABLE` (a local file could not
    be looked at: the crop is read again, and the read reports why); its record one to keep in
    the entry (the old one refreshed, or a first one for an entry written before sitegen kept
    it, or whose record is not one), else None. A phantom: the same (its generator
    is in its fingerprint). A local folder this process does not see as a zarr group (moved
    away, emptied, or mounted only on a cluster's workers): :data:`DATA_UNSEEN`, whose results
    a build keeps, unverified; so is a remote crop whose server holds none of its documents (a
    moved bucket path, a proxy that answers 404). A remote crop is compared by its metadata
    documents; one whose
    server cannot be reached, or answers with an error: :data:`DATA_UNREACHED`, whose results a
    build keeps, unverified (an offline build still renders), with the reason in words (the
    error's type and message). ``remote=False``: a remote crop
    is not looked at (:data:`DATA_SAME`, no record), for a caller that stays offline."""
    if entry.is_phantom:
        return DataLook(DATA_SAME)
    url, classes, scale = (catalog.resolve_source(entry), data_classes(config),
                           config.data.scale)
    recorded_data = recorded.get("data")
    if is_remote(url):
        if not remote:
            return DataLook(DATA_SAME)
        try:
            now = metadata_record(url, classes, scale, timeout_s=config.data.read_timeout_s)
        except REMOTE_ERRORS as exc:
            return DataLook(DATA_UNREACHED, reason=unreached_reason(exc))
        if now is None:   # no document at that address: as a local crop not where it was
            return DataLook(DATA_UNSEEN, reason="the server answers 404 Not Found for each of "
                                                "its metadata documents")
        if not (isinstance(recorded_data, dict) and "metadata" in recorded_data):
            return DataLook(DATA_SAME, now)
        return DataLook(DATA_SAME if now == {"metadata": recorded_data["metadata"]} else DATA_CHANGED)
    try:
        files = crop_files(url, classes, scale)   # listed once, for every look below
        if files is None:
            folder = local_path(url)
            return DataLook(DATA_UNSEEN, reason=(
                "its folder holds no zarr group" if folder is not None and folder.is_dir()
                else "its folder does not exist"))
        if not isinstance(recorded_data, dict):
            return DataLook(DATA_SAME, data_record(url, classes, scale, files))
        changed, record = data_changed(url, classes, scale, recorded_data, files)
    except OSError:
        return DataLook(DATA_UNREADABLE)
    return DataLook(DATA_CHANGED if changed else DATA_SAME, record)

