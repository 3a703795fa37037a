"""Shared set-up of the paper and check tests: the render-only real study as a results store.

The store holds only the study's published per-crop table (copied from ``reference/``), plus the
tables that :func:`sitegen.stats.build_tables` computes from it, written as the build writes them.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd

from sitegen.recording import sync_with_catalog
from sitegen.catalog import load_catalog
from sitegen.config import Config, parse_config
from sitegen.store import Store

ROOT = Path(__file__).resolve().parents[1]
PUBLISHED_PER_CROP = (ROOT / "reference" / "ecs-analysis" / "results"
                      / "membrane_topology_per_crop.csv")
STUDY_CATALOG = ROOT / "content" / "crops_study.csv"

#: Every LaTeX special character (and the ones T1 needs to print right), in one anatomy text.
SPECIAL_ANATOMY = r"Lobule 3 & portal_tract: 50% {zone} #2 $x$ a~b c^d back\slash <ok> |bar|"


def aggregate(store: Store) -> None:
    """Recompute and write every table from the store's per-crop rows, as the build does
    (Metric 8's tables and, where the store holds the wider suite, its statistics)."""
    from sitegen.build import aggregate as build_aggregate

    build_aggregate(store)


def study_store(folder: Path, *, edit=None, suite: bool = True) -> Store:
    """A store in ``folder`` holding the published per-crop table and its aggregate tables.

    Parameters
    ----------
    edit : callable, optional
        ``edit(per_crop) -> per_crop`` applied before the tables are built (e.g. an anatomy text).
    suite : bool
        Also hold the study's wider suite per crop, as the shipped study store does.
    """
    store = Store(folder)
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(PUBLISHED_PER_CROP, store.per_crop_path)
    if suite:
        from sitegen.schema import SUITE_COLUMNS
        from sitegen.store import SUITE_DIR

        (folder / SUITE_DIR).mkdir(exist_ok=True)
        for name in SUITE_COLUMNS:
            source = PUBLISHED_PER_CROP.parent / f"{name}.csv"
            if source.is_file():
                shutil.copyfile(source, folder / SUITE_DIR / source.name)
    # Labelled from the study's catalog, as a build labels the store's rows (two crops take
    # their anatomy from the study's manifest where the published table leaves it blank).
    sync_with_catalog(store, load_catalog(STUDY_CATALOG))
    if edit is not None:
        store.write_per_crop(edit(store.read_per_crop()))
    aggregate(store)
    return store


def study_config(tmp: Path, store: Store, *, catalog: Path = STUDY_CATALOG,
                 analysis: dict | None = None) -> Config:
    """A configuration whose paths point into ``tmp`` (site, paper) and at ``store``."""
    data = {"paths": {"results": str(store.root), "site": str(tmp / "site"),
                      "paper": str(tmp / "generated"), "catalog": str(catalog)},
            "data": {"ecs_classes": ["ecs", "bm"]}}
    if analysis:
        data["analysis"] = analysis
    return parse_config(data, root=tmp, where="test config")


class StoreValues:
    """Raw store values looked up by identity, independently of the renderer (tables read once)."""

    def __init__(self, store: Store) -> None:
        self.store = store
        self._frames: dict[str, pd.DataFrame] = {}

    def _keyed(self, table: str, keys: tuple[str, ...]) -> pd.DataFrame:
        if table not in self._frames:
            frame = (self.store.read_per_crop() if table == "per_crop"
                     else self.store.read_table(table))
            frame = frame.copy()
            frame["_key"] = frame[list(keys)].astype(str).agg("|".join, axis=1)
            self._frames[table] = frame
        return self._frames[table]

    def value(self, table: str, key: str, column: str, keys: tuple[str, ...]):
        frame = self._keyed(table, keys)
        hits = frame[frame["_key"] == key]
        assert len(hits) == 1, f"{table}: {len(hits)} rows with key {key!r}"
        return hits.iloc[0][column]
