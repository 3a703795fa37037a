"""How a crop's results enter and leave the store, and how the store follows the catalog.

A new record is written whole or not at all: the crop's earlier record is first set aside (not
deleted), then its arrays, meshes, manifest entry, suite rows and last its per-crop row are
written, each atomically, and only then is the earlier one dropped (:func:`record_crop`): a crop
shows in no table or page until its row is written, and its row is never without its entry.
A crop whose new record cannot be written gets its earlier one back where that still matches
its inputs (:func:`unrecord`); a stale crop whose analysis failed is not published with results
of other inputs (:func:`forget_failed`). Crops the catalog no longer lists are set aside whole, and come
back when it lists them again (:func:`sync_with_catalog`).
"""

from __future__ import annotations

import contextlib
import dataclasses
from typing import TYPE_CHECKING, Any, Iterable, Mapping, Sequence

import pandas as pd

from . import freshness
from .catalog import Catalog, CatalogEntry
from .config import Config
from .console import few, log
from .errors import SitegenError, StoreError
from .store import CELLS_NAME

if TYPE_CHECKING:
    from .build import AnalysedCrop, AnalysedSuite

__all__ = ["same_folder_rewritten", "record_crop", "record_suite", "unrecord", "NotSetAside",
           "forget_failed", "forget_suite", "set_aside_for_replacement", "sync_with_catalog",
           "order_as_catalog", "failed_aside", "FAILED_ASIDE"]


def same_folder_rewritten(store, catalog: Catalog, config: Config, entry: CatalogEntry,
                          fingerprints: tuple[str, str], versions: tuple[str, str],
                          manifest: dict) -> bool:
    """A local crop whose source is written otherwise than when it was analysed but names the
    same folder (:func:`sitegen.freshness.recorded_spelling`) is the same input: its manifest
    entry takes the new writing and the fingerprints that go with it, so that only what else
    changed (parameters, code, the data themselves) can make it stale. True when the entry was
    rewritten."""
    recorded = manifest.get("crops", {}).get(entry.crop)
    was = freshness.recorded_spelling(catalog, config, entry, recorded)
    if was is None:
        return False
    updated = dict(recorded)
    updated["source"] = freshness.source_identity(entry, config)
    changed = False
    for key, fingerprint, new, version in (
            ("fingerprint", freshness.crop_fingerprint, fingerprints[0], versions[0]),
            ("suite_fingerprint", freshness.suite_fingerprint, fingerprints[1], versions[1])):
        if recorded.get(key) is not None and recorded.get(key) == fingerprint(was, config, version):
            updated[key] = new
            changed = True
    if not changed:
        return False      # stale for another reason as well: analysed again, as it would be
    store.update_manifest(crop=entry.crop, entry=updated)
    return True


def record_crop(store, config: Config, done: AnalysedCrop, fingerprints: tuple[str, str],
                versions: tuple[str, str], order: Sequence[str] | None = None) -> None:
    """Write a crop's new analysis to the store in place of its earlier record: arrays, meshes,
    its manifest entry with the ``fingerprints`` (Metric 8's, the suite's) and code
    ``versions`` it was made with, its suite rows, and last its per-crop row (in the catalog's
    place, given the catalog's crops as ``order``). A Metric 8 run alone
    (``done.suite`` None) keeps the crop's fresh suite rows and their record."""
    from .store import crop_entry

    crop = done.entry.crop
    suite, meta = done.suite, done.crop_meta
    kept = {"suite": freshness.suite_dict(config), "suite_code_version": versions[1],
            "suite_fingerprint": fingerprints[1]}
    if suite is None:  # Metric 8 alone: the crop keeps its (fresh) suite rows and their record
        suite = store.read_crop_suite(crop) or {}
        before = store.read_manifest()["crops"].get(crop, {})
        kept = {k: before.get(k) for k in kept}
        meta = {**meta, "timings_s": {**meta["timings_s"], **{
            k: v for k, v in before.get("crop", {}).get("timings_s", {}).items() if k == "suite"}}}
    # The crop's old record goes first, and its new row comes last: until the row is written
    # the crop is simply absent (no renderer shows a crop without a row, and the next build
    # clears what was written of it), so an interruption never pairs new meshes with an old row,
    # nor leaves a row without its manifest entry, which a render would take for an imported
    # one. A record this store computed is set aside whole, marked as after a failure,
    # not deleted: if the new one cannot be written (a full disk, a folder it may not write),
    # :func:`unrecord` puts it back or leaves it aside, and after an interruption the next
    # build that analyses the crop brings it back and decides again whether it is fresh.
    _set_aside_or_keep(store, crop)
    store.write_arrays(crop, done.arrays)
    store.write_arrays(crop, done.cells, name=CELLS_NAME)
    for name, data in done.meshes.items():
        store.write_bytes(crop, name, data)
    store.write_crop_suite(crop, suite)
    store.update_manifest(crop=crop, entry=crop_entry(
        source=freshness.source_identity(done.entry, config), params=freshness.params_dict(config),
        code_version=versions[0], fingerprint=fingerprints[0], **kept,
        seconds=round(done.seconds, 3), crop=meta,
        **({"data": done.data} if done.data is not None else {}),
    ))
    _publish_suite_rows(store, crop, suite, done.row)
    store.upsert_per_crop(pd.DataFrame([done.row]), order)   # the record is whole from here on
    store.set_aside.remove_crops([crop])   # the old one is spent


def _publish_suite_rows(store, crop: str, suite: Mapping[str, Any],
                        labels: Mapping[str, Any]) -> None:
    """Put the crop's rows of the wider suite into ``suite/`` at once, as its per-crop row is,
    under its row's labels. The aggregation (:func:`sitegen.build.collect_suite`) does the same
    for every crop, but a build interrupted before it (Ctrl-C, a kill) never gets there: its
    recorded crops then had their per-crop rows without their suite rows, and the pages of the
    last render showed suite numbers the store no longer held."""
    from .schema import SUITE_COLUMNS

    keys = ("tissue", "prep", "region_group")
    rows = {}
    for name, values in suite.items():
        if isinstance(values, Mapping):
            frame = pd.DataFrame([{"crop": crop, **dict(values), **{k: labels.get(k) for k in keys}}])
            # In collect_suite's column order, so that a table this row starts reads as it will.
            order = [c for c in SUITE_COLUMNS.get(name, ()) if c in frame.columns]
            rows[name] = frame[order + [c for c in frame.columns if c not in order]]
    store.replace_suite_rows([crop], rows)


def set_aside_for_replacement(store, crop: str) -> None:
    """Move the crop's current record (row, folder, manifest entry, suite rows) to the set-aside
    area before a new one is written; one without a manifest entry of this store (an imported
    row, or leftovers of an interrupted write) is removed, as before."""
    if crop in store.crops_with_rows() and crop in store.read_manifest()["crops"]:
        _move_aside_marked(store, crop)
    store.remove_crops([crop])


class NotSetAside(StoreError):
    """The crop's earlier record could not be set aside to make room for its new one (a folder
    the store may not move): nothing new was written, and the earlier record is where it was."""


def _set_aside_or_keep(store, crop: str) -> None:
    """:func:`set_aside_for_replacement`, or, where that fails half-way (the row and entry
    copied aside, the crop's folder not movable), the earlier record put back whole and
    :class:`NotSetAside` raised: the crop then fails with its earlier results kept as they
    were, rather than split between the two stores or deleted by the clean-up of a new record
    that was never written."""
    from .store import move_crops, settle_crops

    had_record = crop in store.crops_with_rows() and crop in store.read_manifest()["crops"]
    try:
        set_aside_for_replacement(store, crop)
    except (SitegenError, OSError) as exc:
        if not had_record:
            raise
        aside = store.set_aside
        try:
            if crop in store.crops_with_rows():
                # Stopped before the store handed the row over: the crop is still the store's,
                # and what was copied aside goes (settle_crops leaves the row, so it goes first).
                if crop in aside.crops_with_rows():
                    table = aside.read_per_crop()
                    aside.write_per_crop(table[table["crop"] != crop].reset_index(drop=True))
                settle_crops(store, aside, [crop])
            elif crop in aside.crops_with_rows():
                move_crops(aside, store, [crop])
            if crop in store.read_manifest()["crops"]:
                _clear_failed_mark(store, crop)
        except (SitegenError, OSError) as again:
            raise NotSetAside(f"its earlier results could not be set aside to write the new "
                              f"ones ({exc}), nor put back ({again}); they are in "
                              f"{store.root} and {store.set_aside.root}, and the next build "
                              "that can write both settles them") from None
        raise NotSetAside(f"its earlier results could not be set aside to write the new ones "
                          f"({exc}); they are kept as they were") from None


def unrecord(store, crop: str, *, still_valid: bool) -> None:
    """A crop whose new record could not be written: its partial record is removed, and the
    earlier one, set aside by :func:`record_crop`, comes back when it still matches the crop's
    inputs (``still_valid``, a --force re-run) or else stays aside, as after a failed
    analysis (:func:`forget_failed`)."""
    from .store import move_crops

    try:
        store.remove_crops([crop])
    except (SitegenError, OSError) as exc:
        log(f"  {crop}: warning: its partial record could not be removed ({exc}); the next "
            "build analyses it again")
        return
    if crop not in store.set_aside.crops_with_rows():
        return
    if still_valid:
        move_crops(store.set_aside, store, [crop])
        _clear_failed_mark(store, crop)
        log(f"  {crop}: keeps its earlier results, which still match its source, parameters "
            "and code")
    else:
        log(f"  {crop}: its earlier results no longer match and stay set aside in "
            f"{store.set_aside.root}, out of the site and the paper")


def record_suite(store, config: Config, done: AnalysedSuite, fingerprint: str,
                 version: str) -> None:
    """Replace a crop's wider-suite rows, its Metric 8 results left as they are."""
    crop = done.entry.crop
    entry = dict(store.read_manifest()["crops"][crop])
    # The entry stops vouching for the suite's rows before they change, so an interruption
    # between the two writes leaves the rows stale (run again next time), never mislabelled.
    entry.pop("suite_fingerprint", None)
    store.update_manifest(crop=crop, entry=entry)
    store.write_crop_suite(crop, done.suite)
    # Under the catalog's labels, which its row carries too (sync_with_catalog wrote them).
    _publish_suite_rows(store, crop, done.suite, dataclasses.asdict(done.entry))
    meta = dict(entry.get("crop", {}))
    meta["timings_s"] = {**meta.get("timings_s", {}), "suite": round(done.suite_s, 4)}
    entry.update(suite=freshness.suite_dict(config), suite_code_version=version,
                 suite_fingerprint=fingerprint, crop=meta)
    store.update_manifest(crop=crop, entry=entry)


def forget_suite(store, crop: str) -> None:
    """A crop whose suite alone was run again and failed: its Metric 8 results are fresh and
    kept, its suite rows (of other parameters or code) are not published. Best effort: what
    cannot be written now stays stale in the manifest and is run again by the next build."""
    with contextlib.suppress(SitegenError, OSError, KeyError):
        entry = dict(store.read_manifest()["crops"][crop])
        entry.pop("suite_fingerprint", None)
        store.update_manifest(crop=crop, entry=entry)
        store.write_crop_suite(crop, {})
        log(f"  {crop}: keeps its Metric 8 results, which are fresh; its earlier suite rows no "
            "longer match and are removed")


def forget_failed(store, crop: str, manifest: dict, *, still_valid: bool = False) -> None:
    """A stale crop whose analysis failed must not be published with its earlier results.

    Results this store computed earlier (the crop has a manifest entry) came from other inputs,
    parameters or code: they leave the published store, set aside whole in ``set_aside/``
    (:func:`_move_aside_marked`), not deleted. A failure is often the configuration's, not the
    crop's (a mistyped ``[data] scale`` fails every crop alike), and what took a download and
    an analysis to make must survive a typo: the next build that analyses the crop brings them
    back (:data:`FAILED_ASIDE`; a render-only build does not), and they are fresh again if they
    match its configuration. A row imported without a manifest entry (such
    as the study's published table) is kept, and the log says so. ``still_valid``: the earlier
    results match this crop's inputs, parameters and code (the crop was re-run by ``--force``,
    and the failure was this run's, e.g. a read error or a worker that died): they are kept.
    """
    if still_valid:
        # Said alike for a remote and a local crop, and whatever failed (a read, a worker that
        # died): "a local crop's data; rebuild it with --force" read oddly to a user who had
        # just passed --force for a crop on a server that was down.
        log(f"  {crop}: keeps its earlier results, which still match its source, parameters "
            "and code: only this --force re-run of it failed")
        return
    if crop in manifest.get("crops", {}):
        if crop in store.crops_with_rows():
            _move_aside_marked(store, crop)
            log(f"  {crop}: its earlier results no longer match and are set aside in "
                f"{store.set_aside.root}, out of the site and the paper; a build that they "
                "match again (its source, data, parameters and code) takes them back unanalysed")
        else:
            store.remove_crops([crop])   # an entry without a row: nothing to keep
    elif store.has_per_crop() and crop in set(store.read_per_crop()["crop"]):
        log(f"  {crop}: keeps its imported row (not computed by this store)")


#: Per-crop columns whose value is the catalog's, not the analysis's.
CATALOG_COLUMNS = ("tissue", "prep", "region_group", "anatomy", "dataset")


#: The manifest key that marks a crop set aside because its re-analysis failed
#: (:func:`forget_failed`): its results no longer matched, so it comes back only in a build
#: that analyses it, never into a render-only build or one limited by --crop to other crops.
FAILED_ASIDE = "set_aside_after_failure"


def _move_aside_marked(store, crop: str) -> None:
    """Move a crop's whole record to ``store``'s set-aside area, marked :data:`FAILED_ASIDE`."""
    from .store import move_crops

    move_crops(store, store.set_aside, [crop])
    entry = dict(store.set_aside.read_manifest()["crops"][crop])
    store.set_aside.update_manifest(crop=crop, entry={**entry, FAILED_ASIDE: True})


def _clear_failed_mark(store, crop: str) -> None:
    """Drop the :data:`FAILED_ASIDE` mark of a crop brought back into ``store``."""
    entry = dict(store.read_manifest()["crops"][crop])
    entry.pop(FAILED_ASIDE, None)
    store.update_manifest(crop=crop, entry=entry)


def failed_aside(store) -> set[str]:
    """The crops in ``store``'s set-aside area that were set aside because their re-analysis
    failed (:data:`FAILED_ASIDE`): what :func:`sync_with_catalog` holds back and what
    ``sitegen check`` names as kept, not lost."""
    aside = store.set_aside
    if not aside.manifest_path.is_file():
        return set()
    return {c for c, e in aside.read_manifest()["crops"].items() if e.get(FAILED_ASIDE)}


def sync_with_catalog(store, catalog: Catalog, *, analysing: Iterable[str] = ()) -> list[str]:
    """Make the store describe exactly the catalog's crops, as the catalog describes them.

    Crops the catalog does not list are set aside, whole, in the store's ``set_aside/`` area
    (:attr:`sitegen.store.Store.set_aside`), not deleted: a narrower catalog, even for one run,
    costs nothing that took a download and an analysis to make. Set-aside crops the catalog lists
    again are moved back; whether they are still fresh is then decided as for any crop, from
    their manifest entry. A crop set aside because its re-analysis failed (:data:`FAILED_ASIDE`)
    comes back only when it is in ``analysing``, the crops this build analyses if stale: a
    build that only renders would otherwise publish the results its failed build withdrew.
    The label columns of the remaining rows are rewritten from the catalog,
    so a relabelled crop moves to its new group without being re-analysed (labels do not enter
    the analysis). A table is rewritten only when something changed. Returns what was done, a
    line each.
    """
    from .store import move_crops, settle_crops

    listed = {e.crop for e in catalog}
    aside = store.set_aside
    here, there = store.crops_with_rows(), aside.crops_with_rows()
    done = []
    back = sorted((there & listed) - here)
    failed = failed_aside(store) & set(back)
    held = sorted(failed - set(analysing))
    back = [c for c in back if c not in held]
    # What the store holds of them without a row is what an interrupted write left (a new
    # record cut short after the old one was set aside): the set-aside record is the whole one.
    leftovers = [c for c in back if c in store.crops_held()]
    if leftovers:
        store.remove_crops(leftovers)
    move_crops(aside, store, back)
    for crop in sorted(failed - set(held)):   # back for this build to decide: the mark is spent
        _clear_failed_mark(store, crop)
    if held:
        done.append(f"{len(held)} crop(s) whose re-analysis failed stay set aside in "
                    f"{aside.root} until a build analyses them: {few(held)}")
    gone = sorted(here - listed)
    move_crops(store, aside, gone)
    # What an interrupted move left in the store that does not own the crop (the one without its
    # row; a crop with a row in both belongs where the catalog says).
    here, there = store.crops_with_rows(), aside.crops_with_rows()
    both = here & there
    settle_crops(store, aside, (both & listed) | ((aside.crops_held() - there) & here))
    settle_crops(aside, store, (both - listed) | ((store.crops_held() - here) & there))
    if gone:
        done.append(f"set aside {len(gone)} crop(s) the catalog does not list, in {aside.root} "
                    f"(kept whole; they come back when a catalog lists them): {few(gone)}")
    if back:
        done.append(f"brought back from {aside.root} {len(back)} crop(s) the catalog lists "
                    f"(analysed again only if stale): {few(back)}")
    if not store.has_per_crop():
        return done
    entries = {e.crop: e for e in catalog}
    rows = store.read_per_crop()
    changed = []
    for column in CATALOG_COLUMNS:
        want = rows["crop"].map(lambda c: getattr(entries[c], column))
        if column == "dataset" and column not in rows.columns:
            # An imported table (the study's published one) names no volume: the catalog's is
            # written in, so that the paper, which reads the store alone, can count the
            # groups cut from a single volume as the site does.
            rows[column] = want
            changed.append(f"{column} of every crop")
            continue
        if column not in rows.columns:
            continue
        have = rows[column].astype("string").fillna("")
        differ = (have != want).to_numpy()
        if differ.any():
            rows[column] = rows[column].astype(object)
            rows.loc[differ, column] = want[differ]
            changed += [f"{c}.{column}" for c in rows.loc[differ, "crop"]]
    if changed:
        store.write_per_crop(rows)
        done.append(f"relabelled from the catalog: {', '.join(changed)}")
    return done


def order_as_catalog(store, catalog: Catalog) -> bool:
    """Put the store's per-crop rows in the catalog's order, whatever order they were stored in.

    Local workers and a Dask cluster store each crop as it finishes, and a ``--crop`` build
    adds its crops first; the tables and the paper's per-crop table follow the rows' order, so
    without this two builds of one catalog would write different files from the same numbers.
    Rows of crops the catalog does not list (none, after :func:`sync_with_catalog`) would go
    last, by name. Returns whether the rows moved.
    """
    if not store.has_per_crop():
        return False
    from .store import catalog_order

    rows = store.read_per_crop()
    order = catalog_order(rows["crop"], [e.crop for e in catalog])
    if order == list(range(len(rows))):
        return False
    store.write_per_crop(rows.iloc[order].reset_index(drop=True))
    return True

