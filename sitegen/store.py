"""The results store: the only code that writes ``results/``, and the one that parses its files (the
render stamp hashes them, ``check`` compares their bytes, the site copies its CSVs).

Layout (every column is documented in :mod:`sitegen.schema`)::

    results/
      membrane_topology_per_crop.csv   one row per crop: published columns first, then extras
      tables/<name>.csv                aggregate tables (sitegen.stats), raw unrounded values
      crops/<crop>/mesh.npz            per-vertex / per-face arrays of one crop
      crops/<crop>/<name>              other per-crop files, e.g. curvature.glb
      crops/<crop>/suite.json          the crop's wider-suite rows (native and matched)
      suite/<scope>_<metric>.csv       the wider suite per crop, in the study's file names
      tables/suite_stats_<scope>.csv   its Chemical-vs-HPF statistics; tables/consilience.csv
      manifest.json                    what was computed from what, and when
      set_aside/                       crops a catalog no longer lists, or whose re-analysis
                                       failed, laid out as a store of their own (rows, crops/,
                                       suite/, manifest), kept whole until a build brings them
                                       back (Store.set_aside)

A folder holding only a per-crop CSV in the published schema is a valid store: a render-only build
reads it and recomputes the tables.

Every write goes to a temporary file in the target's own folder (named ``.<name>.<random>.tmp``,
so no reader ever takes it for data), is flushed and fsynced, then renamed over the target with
:func:`os.replace`, which is atomic on POSIX; the folder is fsynced so the rename itself survives a
crash. A writer killed mid-write leaves the previous file intact and, at worst, a stale temporary
file that :meth:`Store.temp_files` lists and :meth:`Store.remove_temp_files` removes.

Floats are written in Python's shortest round-trip form (``repr``) and read back with ``float``,
so a value survives a write/read cycle bit for bit. CSV columns are typed on reading by
:mod:`sitegen.schema` (``str``, ``int``, ``float``, ``bool``), unknown columns by inference; an
empty cell is a missing value: NaN in a float column, ``<NA>`` in an int or bool column (then
pandas' nullable ``Int64`` / ``boolean``), ``''`` in a text column (an empty ``region_group``
means "no region group").
"""

from __future__ import annotations

import contextlib
import csv
import datetime as _dt
import fcntl
import io
import json
import math
import os
import re
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import IO, Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np
import pandas as pd

from sitegen.errors import StoreBusyError, StoreError
from sitegen.schema import PER_CROP_COLUMNS, PUBLISHED_PER_CROP_COLUMNS, SUITE_COLUMNS, TABLE_COLUMNS

PER_CROP_FILE = "membrane_topology_per_crop.csv"
TABLES_DIR = "tables"
SUITE_DIR = "suite"
SUITE_CROP_FILE = "suite.json"
CROPS_DIR = "crops"
SET_ASIDE_DIR = "set_aside"
MANIFEST_FILE = "manifest.json"
#: The file of ``tables/`` that records what its set was computed from: the sha256 of the
#: per-crop table and of each ``suite/`` table, written in the same atomic set.
TABLES_SOURCES_FILE = "sources.json"
#: The entry of TABLES_SOURCES_FILE that is not a file: what else the tables were computed with.
COMPUTED_WITH_KEY = "(computed with)"
#: Optional folder of a store with the aggregate tables a study published, under their published
#: file names, kept to be compared with the tables recomputed here (never rendered as results).
PUBLISHED_DIR = "published"
#: Published file name of each store table that :meth:`Store.read_published` can compare.
PUBLISHED_FILES = {
    "overall": "membrane_topology_by_tissue.csv",
    "overall_no_outliers": "membrane_topology_by_tissue_no_outliers.csv",
    "suite_stats_native": "stats_native.csv",
}
MESH_NAME = "mesh"
#: The crop's cells' meshes (``vertices_<id>`` / ``faces_<id>``), for the Neuroglancer links.
CELLS_NAME = "cells"
MANIFEST_FORMAT = 1

_TEMP_SUFFIX = ".tmp"
# The process umask, read once (os.umask can only be read by setting it).
_UMASK = os.umask(0o022)
os.umask(_UMASK)
# A crop name or per-crop file name is one path component of ordinary characters: no separators,
# no '..', and no leading dot (leading dots are reserved for temporary files).
_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")
_INT_RE = re.compile(r"^[+-]?\d+$")
_ARRAY_KEY_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def validate_name(name: str, *, what: str = "crop name") -> str:
    """Return ``name`` if it is safe as one path component, else raise StoreError.

    Raises
    ------
    StoreError
        If ``name`` is empty, contains a path separator, is '.' or '..', starts with a dot or
        holds characters other than letters, digits, '_', '-' and '.'.
    """
    if not isinstance(name, str) or not _NAME_RE.match(name) or ".." in name:
        raise StoreError(f"Invalid {what} {name!r}: use letters, digits, '_', '-' and '.', "
                         "no path separators, no '..', no leading dot")
    return name


# ---------------------------------------------------------------------------------------------
# Atomic writes
# ---------------------------------------------------------------------------------------------

def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _holds_text(path: Path, text: str) -> bool:
    """Whether the file at ``path`` holds exactly ``text`` (UTF-8); False where it cannot be read."""
    try:
        return path.read_bytes() == text.encode("utf-8")
    except OSError:
        return False


def write_text_unless_same(path: Path | str, text: str) -> bool:
    """Write ``text`` to ``path`` atomically (:func:`atomic_writer`, UTF-8), unless the file
    already holds exactly that text: then it is left as it is, its time included, so a tool
    that watches it (make, latexmk) sees no change. Returns whether it wrote."""
    path = Path(path)
    if _holds_text(path, text):
        return False
    with atomic_writer(path, mode="w") as handle:
        handle.write(text)
    return True


@contextlib.contextmanager
def atomic_writer(path: Path | str, *, mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; on success rename it over ``path``.

    The data reach the disk (flush + fsync) before the rename, so ``path`` holds either its previous
    content or the complete new one, never a torn file. On an exception the temporary file is
    removed and ``path`` is untouched.

    Parameters
    ----------
    path : path-like
        The target file; its folder is created if missing.
    mode : {'wb', 'w'}
        Binary, or text with UTF-8 encoding and '\\n' newlines.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"Invalid mode {mode!r}. Should be 'wb' or 'w'.")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=_TEMP_SUFFIX)
    tmp = Path(tmp_name)
    try:
        # mkstemp makes the file private (0600); give the result the permissions a plain open()
        # would, so the built site can serve what the store wrote.
        os.fchmod(fd, 0o666 & ~_UMASK)
        kwargs = {"encoding": "utf-8", "newline": "\n"} if mode == "w" else {}
        with os.fdopen(fd, mode, **kwargs) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        if isinstance(exc, OSError) and exc.filename is None and exc.errno is not None:
            # A write that fails (a full disk) names no file: name the one being written.
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        raise
    _fsync_dir(path.parent)


def atomic_write_bytes(path: Path | str, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_writer`)."""
    with atomic_writer(path, mode="wb") as handle:
        handle.write(data)


# ---------------------------------------------------------------------------------------------
# CSV parsing
# ---------------------------------------------------------------------------------------------

def _parse_column(path: Path, name: str, raw: pd.Series, dtype: str | None,
                  crops: pd.Series | None) -> pd.Series:
    """Parse one column read as text; ``dtype`` None infers int, float, bool or text."""

    def where(i: int) -> str:
        return f"crop {crops.iloc[i]!r}" if crops is not None else f"row {i + 2}"

    values = [str(v) for v in raw]
    if dtype == "str":
        return pd.Series(values, index=raw.index, dtype=str)
    stripped = [v.strip() for v in values]
    if dtype is None:
        present = [v for v in stripped if v != ""]
        if present and all(v in ("True", "False") for v in present):
            dtype = "bool"
        elif present and all(_INT_RE.match(v) for v in present):
            dtype = "int"
        else:
            try:
                [float(v) for v in present]
                dtype = "float"
            except ValueError:
                return pd.Series(values, index=raw.index, dtype=str)
    # An empty cell in an int or bool column is a missing value (a row written before the column
    # existed, e.g. a published row beside our own): nullable Int64 / boolean then.
    if dtype == "bool":
        out_b: list[bool | None] = []
        for i, v in enumerate(stripped):
            if v not in ("True", "False", ""):
                raise StoreError(f"{path}: column {name!r}, {where(i)}: expected True or False, "
                                 f"got {v!r}")
            out_b.append(None if v == "" else v == "True")
        return pd.Series(out_b, index=raw.index, dtype="boolean" if None in out_b else bool)
    if dtype == "int":
        out_i: list[int | None] = []
        for i, v in enumerate(stripped):
            if v != "" and not _INT_RE.match(v):
                raise StoreError(f"{path}: column {name!r}, {where(i)}: expected an integer, "
                                 f"got {v!r}")
            out_i.append(None if v == "" else int(v))
        return pd.Series(out_i, index=raw.index, dtype="Int64" if None in out_i else "int64")
    out_f = []
    for i, v in enumerate(stripped):
        if v == "":
            out_f.append(math.nan)
            continue
        try:
            # Python's float() is correctly rounded, so repr-written values come back bit for bit.
            out_f.append(float(v))
        except ValueError:
            raise StoreError(f"{path}: column {name!r}, {where(i)}: expected a number, "
                             f"got {v!r}") from None
    return pd.Series(out_f, index=raw.index, dtype="float64")


def _read_csv_text(path: Path) -> pd.DataFrame:
    if not path.is_file():
        raise StoreError(f"{path}: file not found")
    try:
        # pandas renames a repeated column 'x' to 'x.1'; read the header itself to catch that.
        with open(path, newline="", encoding="utf-8") as handle:
            header = next(csv.reader(handle), [])
    except (UnicodeDecodeError, csv.Error) as exc:
        raise StoreError(f"{path}: not a readable CSV ({exc})") from None
    seen: set[str] = set()
    for name in header:
        if name in seen:
            raise StoreError(f"{path}: column {name!r} appears twice")
        seen.add(name)
    try:
        # Everything as text first: the store, not pandas, decides each column's type, so an empty
        # region_group stays '' and floats are parsed by float() (correctly rounded).
        table = pd.read_csv(path, dtype=str, keep_default_na=False, na_filter=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise StoreError(f"{path}: not a readable CSV ({exc})") from None
    # Every row has the header's fields, as the store wrote it: pandas pads a short row with
    # empty values, so a quote left unclosed by a hand edit, which swallows the row's next
    # fields, would surface as a misleading value of some later column.
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            reader = csv.reader(handle)
            records = [(reader.line_num, record) for record in reader]
    except csv.Error as exc:
        raise StoreError(f"{path}: not a readable CSV ({exc})") from None
    for number, (line, record) in enumerate(records[1:], start=1):
        if record and len(record) != len(header):
            # Named by the file's line as an editor shows it (a row quoting a line break ends
            # on a later one), and by its crop where the row begins with one.
            crop = f", {record[0]}" if header[:1] == ["crop"] and record[0].strip() else ""
            raise StoreError(
                f"{path}: row {number} (line {line}{crop}) has {len(record)} field(s) where "
                f"the header has {len(header)}" + ("; a quote (\") left unclosed?"
                                                   if any("," in v for v in record) else ""))
    return table


def _parse_table(path: Path, raw: pd.DataFrame, docs: Mapping[str, Any]) -> pd.DataFrame:
    crops = raw["crop"] if "crop" in raw.columns else None
    out = {}
    for name in raw.columns:
        doc = docs.get(name)
        out[name] = _parse_column(path, name, raw[name], doc.dtype if doc else None, crops)
    return pd.DataFrame(out, columns=list(raw.columns))


def catalog_order(crops: Iterable[Any], order: Sequence[str]) -> list[int]:
    """The positions of ``crops`` in ``order``'s order, crops it does not name last by name."""
    rank = {crop: i for i, crop in enumerate(order)}
    crops = [str(c) for c in crops]
    return sorted(range(len(crops)), key=lambda i: (rank.get(crops[i], len(rank)), crops[i]))


def _repr_float(value: float) -> str:
    # repr of a Python float: the shortest string that reads back to the same double (numpy 2's
    # own repr would write 'np.float64(...)').
    return repr(float(value))


def _typed_for_csv(path: Path, df: pd.DataFrame, docs: Mapping[str, Any]) -> pd.DataFrame:
    """Documented int / bool columns that pandas turned into floats / objects (a concat with rows
    lacking the column leaves NaN) go back to nullable integers / booleans, so '3' is not written
    as '3.0'."""
    out = df.copy()
    for name, doc in docs.items():
        if name not in out.columns:
            continue
        column = out[name]
        if doc.dtype == "int" and pd.api.types.is_float_dtype(column):
            finite = column[column.notna()]
            if not (np.isfinite(finite) & (finite == np.round(finite))).all():
                bad = finite[~(np.isfinite(finite) & (finite == np.round(finite)))].iloc[0]
                raise StoreError(f"{path}: column {name!r}: expected integers, got {float(bad)!r}")
            out[name] = column.astype("Int64")
        elif doc.dtype == "bool" and column.dtype == object:
            values = [None if (v is None or v is pd.NA or (isinstance(v, float) and math.isnan(v)))
                      else v for v in column]
            if any(v not in (True, False, None) for v in values):
                bad = next(v for v in values if v not in (True, False, None))
                raise StoreError(f"{path}: column {name!r}: expected True or False, got {bad!r}")
            out[name] = pd.Series(values, index=column.index, dtype="boolean")
    return out


def _format_csv(df: pd.DataFrame) -> str:
    buffer = io.StringIO()
    df.to_csv(buffer, index=False, lineterminator="\n", float_format=_repr_float)
    return buffer.getvalue()


def table_csv(path: Path | str, name: str, table: pd.DataFrame) -> str:
    """An aggregate table ``name`` as the store writes it (``path`` names it in errors):
    documented integer and boolean columns typed back, floats in round-trip form. The site's
    download of a table computed at render time is the same text."""
    return _format_csv(_typed_for_csv(Path(path), table, TABLE_COLUMNS.get(name, {})))


def _check_unique_columns(path: Path | str, df: pd.DataFrame) -> None:
    seen: set[str] = set()
    for name in map(str, df.columns):
        if name in seen:
            raise StoreError(f"{path}: column {name!r} appears twice")
        seen.add(name)


def _check_per_crop(path: Path | str, df: pd.DataFrame) -> None:
    _check_unique_columns(path, df)
    missing = [c for c in PUBLISHED_PER_CROP_COLUMNS if c not in df.columns]
    if missing:
        raise StoreError(f"{path}: missing published column {missing[0]!r} "
                         f"({len(missing)} missing)")
    crops = [str(c) for c in df["crop"]]
    seen: set[str] = set()
    for crop in crops:
        if crop in seen:
            raise StoreError(f"{path}: column 'crop': duplicate crop {crop!r}")
        seen.add(crop)
        try:
            validate_name(crop)
        except StoreError as exc:
            raise StoreError(f"{path}: column 'crop': {exc}") from None


def per_crop_column_order(columns: list[str]) -> list[str]:
    """Published columns in the published order, then our documented extras, then any others."""
    published = list(PUBLISHED_PER_CROP_COLUMNS)
    documented = [c for c in PER_CROP_COLUMNS if c not in PUBLISHED_PER_CROP_COLUMNS and c in columns]
    others = [c for c in columns if c not in PER_CROP_COLUMNS]
    return published + documented + others


# ---------------------------------------------------------------------------------------------
# The store
# ---------------------------------------------------------------------------------------------

def json_plain(value: Any) -> Any:
    """``value`` with numpy scalars made Python ones, recursively through dicts, lists and
    tuples, and a non-finite float made None: what the store's JSON files hold (written with
    ``allow_nan=False``, since NaN is not JSON), and a reader takes None as "not measured"."""
    if isinstance(value, Mapping):
        return {k: json_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_plain(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


class Store:
    """A results store rooted at a folder (normally ``results/``).

    Parameters
    ----------
    root : path-like
        The store's folder. It need not exist until the first write.
    """

    def __init__(self, root: Path | str) -> None:
        self.root = Path(root)

    def __repr__(self) -> str:
        return f"Store({str(self.root)!r})"

    # -- paths ---------------------------------------------------------------------------------

    @property
    def per_crop_path(self) -> Path:
        """``<root>/membrane_topology_per_crop.csv``."""
        return self.root / PER_CROP_FILE

    @property
    def manifest_path(self) -> Path:
        """``<root>/manifest.json``."""
        return self.root / MANIFEST_FILE

    def table_path(self, name: str) -> Path:
        """``<root>/tables/<name>.csv``; ``name`` is validated."""
        return self.root / TABLES_DIR / f"{validate_name(name, what='table name')}.csv"

    def suite_path(self, name: str) -> Path:
        """``<root>/suite/<name>.csv``; ``name`` is validated. The file need not exist."""
        return self.root / SUITE_DIR / f"{validate_name(name, what='table name')}.csv"

    def crop_dir(self, crop: str) -> Path:
        """``<root>/crops/<crop>/``; ``crop`` is validated."""
        return self.root / CROPS_DIR / validate_name(crop)

    def crop_file(self, crop: str, name: str) -> Path:
        """``<root>/crops/<crop>/<name>``; both are validated. The file need not exist."""
        return self.crop_dir(crop) / validate_name(name, what="file name")

    # -- per-crop rows -------------------------------------------------------------------------

    def has_per_crop(self) -> bool:
        """Whether the per-crop CSV exists."""
        return self.per_crop_path.is_file()

    def read_per_crop(self) -> pd.DataFrame:
        """Read the per-crop table.

        Returns
        -------
        DataFrame
            Columns as in the file (published first when we wrote it), typed by
            :data:`sitegen.schema.PER_CROP_COLUMNS`; unknown columns typed by inference (int, float,
            True/False, else text). Text columns hold str ('' where empty).

        Raises
        ------
        StoreError
            If the file is missing or unreadable, a published column is missing, a value does not
            parse, a crop appears twice or a crop name is unsafe.
        """
        path = self.per_crop_path
        try:
            raw = _read_csv_text(path)
            _check_per_crop(path, raw)
            return _parse_table(path, raw, PER_CROP_COLUMNS)
        except StoreError as exc:
            if not path.is_file():
                raise
            # Every command reads this table first, so its error is the one the user sees
            # whatever they ran: it says what to do, as a damaged manifest's does.
            raise StoreError(f"{exc}; put it right, or restore the file (from version "
                             "control or a backup)") from None

    def write_per_crop(self, per_crop: pd.DataFrame) -> Path:
        """Write the per-crop table atomically: published columns first, then every extra given.

        Raises
        ------
        StoreError
            If a published column is missing, a crop appears twice or a crop name is unsafe.
        """
        path = self.per_crop_path
        _check_per_crop(path, per_crop)
        ordered = _typed_for_csv(path, per_crop[per_crop_column_order(list(per_crop.columns))],
                                 PER_CROP_COLUMNS)
        with atomic_writer(path, mode="w") as handle:
            handle.write(_format_csv(ordered))
        return path

    def upsert_per_crop(self, rows: pd.DataFrame,
                        order: Sequence[str] | None = None) -> pd.DataFrame:
        """Replace the rows of the crops in ``rows`` where they stand (append new crops) and write
        the table.

        A replaced row keeps its place, so that a build interrupted while it analysed crops again
        (``--force``) leaves the rows in the order they had. With ``order`` (the catalog's crops)
        the table is put in that order, crops it does not name last by name, so that a build
        whose workers finish out of turn and which is interrupted before its end still leaves
        the rows in the catalog's order. Columns present on one side only are
        kept, empty on the other side's rows. Like :meth:`update_manifest`, the
        read-modify-write holds a lock, so local worker processes may call it at once.

        Returns
        -------
        DataFrame
            The table as written.
        """
        _check_per_crop("rows to upsert", rows)
        with self._locked("per_crop"):
            if self.has_per_crop():
                old = self.read_per_crop()
                place = {crop: i for i, crop in enumerate(old["crop"])}
                kept = ~old["crop"].isin(set(rows["crop"]))
                rank = [i for i, k in enumerate(kept) if k]
                rank += [place.get(crop, len(old) + j) for j, crop in enumerate(rows["crop"])]
                merged = pd.concat([old[kept], rows], ignore_index=True, sort=False)
                merged = merged.iloc[np.argsort(rank, kind="stable")].reset_index(drop=True)
            else:
                merged = rows.reset_index(drop=True)
            if order is not None:
                merged = merged.iloc[catalog_order(merged["crop"], order)].reset_index(drop=True)
            self.write_per_crop(merged)
        return merged

    # -- aggregate tables ----------------------------------------------------------------------

    def write_table(self, name: str, table: pd.DataFrame) -> Path:
        """Write ``results/tables/<name>.csv`` atomically, raw values in round-trip form."""
        path = self.table_path(name)
        _check_unique_columns(path, table)
        text = table_csv(path, name, table)
        with atomic_writer(path, mode="w") as handle:
            handle.write(text)
        return path

    def write_tables(self, tables: Mapping[str, pd.DataFrame], *,
                     computed_with: str | None = None) -> list[Path]:
        """Replace the whole set of aggregate tables at once.

        The tables are written into a staging folder beside ``tables/``, which is then renamed
        into place; the previous set is moved aside first and deleted last. A reader therefore
        sees the old set or the new one, never a mix of tables computed from two different
        per-crop tables. A crash between the two renames leaves no ``tables/`` at all (the next
        ``sitegen build --render-only`` recomputes it); a crash before them leaves the old set
        and a staging folder that :meth:`remove_temp_files` removes. Tables of the old set that
        are not in ``tables`` are gone afterwards.

        Returns
        -------
        list of Path
            The table files, in the order given.
        """
        def record(texts: Mapping[Path, str]) -> dict[str, str]:
            import hashlib

            entry = {**self.rows_digest()}
            if computed_with:
                # With what, and the tables it gave, so that a table edited since is told apart.
                entry[COMPUTED_WITH_KEY] = {
                    "version": computed_with,
                    "tables": {p.name: hashlib.sha256(t.encode("utf-8")).hexdigest()
                               for p, t in texts.items()}}
            return {TABLES_SOURCES_FILE: json.dumps(entry, indent=1, sort_keys=True) + "\n"}

        return self._write_set(TABLES_DIR, tables, TABLE_COLUMNS, extra=record)

    def tables_computed_with(self, version: str) -> bool:
        """Whether the aggregate tables were written with ``computed_with=version``
        (:meth:`write_tables`) and are as written: the same table files, none edited, none
        missing, none added. (Whether the rows they came from changed since is
        :meth:`tables_out_of_date`.)"""
        import hashlib

        folder = self.root / TABLES_DIR
        try:
            entry = json.loads((folder / TABLES_SOURCES_FILE).read_text(encoding="utf-8"))
            entry = entry[COMPUTED_WITH_KEY]
            if entry["version"] != version or not isinstance(entry["tables"], dict):
                return False
            present = {p.name for p in folder.glob("*.csv") if not p.name.startswith(".")}
            return present == set(entry["tables"]) and all(
                hashlib.sha256((folder / name).read_bytes()).hexdigest() == digest
                for name, digest in entry["tables"].items())
        except (OSError, ValueError, KeyError, TypeError):
            return False

    def rows_digest(self) -> dict[str, str]:
        """The sha256 of the files the aggregate tables are computed from, as they are now: the
        per-crop table and each ``suite/`` table, by their paths in the store."""
        import hashlib

        files = [self.per_crop_path] if self.has_per_crop() else []
        files += [self.suite_path(name) for name in self.list_suite()]
        return {f.relative_to(self.root).as_posix(): hashlib.sha256(f.read_bytes()).hexdigest()
                for f in files}

    def tables_out_of_date(self) -> list[str]:
        """The store's files that changed since its aggregate tables were computed from them
        (a build interrupted after it recorded crops and before it aggregated them; a per-crop
        table edited by hand): empty when the tables are those of the rows as they are, and
        for a set written before the tables recorded their sources."""
        path = self.root / TABLES_DIR / TABLES_SOURCES_FILE
        if not path.is_file():
            return []
        try:
            recorded = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise StoreError(f"{path}: unreadable ({exc}); `sitegen build --render-only` "
                             "writes it again") from None
        if not isinstance(recorded, dict):
            raise StoreError(f"{path}: not an object of files; `sitegen build --render-only` "
                             "writes it again")
        recorded.pop(COMPUTED_WITH_KEY, None)   # not a file of the store
        now = self.rows_digest()
        return sorted(k for k in set(recorded) | set(now) if recorded.get(k) != now.get(k))

    def write_suite(self, tables: Mapping[str, pd.DataFrame]) -> list[Path]:
        """Replace the whole set of ``suite/`` tables at once, as :meth:`write_tables` does."""
        return self._write_set(SUITE_DIR, tables, SUITE_COLUMNS)

    def _write_set(self, folder_name: str, tables: Mapping[str, pd.DataFrame],
                   docs: Mapping[str, Mapping[str, Any]],
                   extra: Callable[[Mapping[Path, str]], Mapping[str, str]] | None = None,
                   ) -> list[Path]:
        """Write ``tables`` as the folder's whole set, with the files ``extra`` makes of the
        tables' texts (file name -> text) beside them."""
        self.root.mkdir(parents=True, exist_ok=True)
        folder = self.root / folder_name
        texts: dict[Path, str] = {}
        for name, table in tables.items():
            target = folder / f"{validate_name(name, what='table name')}.csv"
            _check_unique_columns(target, table)
            texts[target] = _format_csv(_typed_for_csv(target, table, docs.get(name, {})))
        tables_written = list(texts)
        texts.update({folder / name: text for name, text in
                      (extra(dict(texts)) if extra else {}).items()})
        if self._same_set(folder, texts):
            # Nothing changed: the files keep their times, so a render made from them is not
            # taken for stale (a re-aggregation of the same rows rewrote every table).
            return tables_written
        staging = Path(tempfile.mkdtemp(prefix=f".{folder_name}.", suffix=_TEMP_SUFFIX,
                                        dir=self.root))
        try:
            written = []
            for target, text in texts.items():
                with atomic_writer(staging / target.name, mode="w") as handle:
                    handle.write(text)
                written.append(target)
            os.chmod(staging, 0o777 & ~_UMASK)
            retired = None
            if folder.exists():
                retired = Path(tempfile.mkdtemp(prefix=f".{folder_name}.old.", suffix=_TEMP_SUFFIX,
                                                dir=self.root))
                os.replace(folder, retired / folder_name)
            os.replace(staging, folder)
            _fsync_dir(self.root)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        if retired is not None:
            shutil.rmtree(retired, ignore_errors=True)
        return [p for p in written if p in tables_written]

    @staticmethod
    def _same_set(folder: Path, texts: Mapping[Path, str]) -> bool:
        """Whether ``folder`` holds exactly these files with exactly these contents."""
        if not folder.is_dir():
            return False
        present = {p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")}
        if present != set(texts):
            return False
        return all(_holds_text(p, text) for p, text in texts.items())

    def read_table(self, name: str) -> pd.DataFrame:
        """Read ``results/tables/<name>.csv``, typed by :data:`sitegen.schema.TABLE_COLUMNS`.

        Raises
        ------
        StoreError
            If the file is missing or unreadable, or a documented column is missing or malformed.
        """
        path = self.table_path(name)
        raw = _read_csv_text(path)
        docs = TABLE_COLUMNS.get(name, {})
        missing = [c for c in docs if c not in raw.columns]
        if missing:
            raise StoreError(f"{path}: missing column {missing[0]!r} of table {name!r}")
        return _parse_table(path, raw, docs)

    def read_published(self, name: str) -> pd.DataFrame | None:
        """The published version of table ``name`` (``published/<file>``), typed like
        :meth:`read_table`, or None when the store holds none."""
        file = PUBLISHED_FILES.get(name)
        path = self.root / PUBLISHED_DIR / file if file else None
        if path is None or not path.is_file():
            return None
        raw = _read_csv_text(path)
        known = TABLE_COLUMNS.get(name, {})
        docs = {c: d for c, d in known.items() if c in raw.columns}
        return _parse_table(path, raw, docs)

    def list_tables(self) -> list[str]:
        """Names of the tables present, sorted (temporary files are never listed)."""
        folder = self.root / TABLES_DIR
        if not folder.is_dir():
            return []
        return sorted(p.stem for p in folder.glob("*.csv") if not p.name.startswith("."))

    def list_suite(self) -> list[str]:
        """Names of the ``suite/`` tables present, sorted."""
        folder = self.root / SUITE_DIR
        if not folder.is_dir():
            return []
        return sorted(p.stem for p in folder.glob("*.csv") if not p.name.startswith("."))

    def read_suite(self, name: str) -> pd.DataFrame | None:
        """``suite/<name>.csv`` typed by :data:`sitegen.schema.SUITE_COLUMNS` (columns the file
        lacks are simply absent: the study's topology tables hold only its own), or None."""
        path = self.suite_path(name)
        if not path.is_file():
            return None
        raw = _read_csv_text(path)
        docs = {c: d for c, d in SUITE_COLUMNS.get(name, {}).items() if c in raw.columns}
        return _parse_table(path, raw, docs)

    def write_crop_suite(self, crop: str, rows: Mapping[str, Mapping[str, Any]]) -> Path:
        """Write a crop's suite rows (``<scope>_<metric>`` -> columns) to ``crops/<crop>/suite.json``."""
        data = json_plain(rows)
        text = json.dumps(data, indent=1, sort_keys=True, allow_nan=False)
        return self.write_bytes(crop, SUITE_CROP_FILE, text.encode("utf-8"))

    def read_crop_suite(self, crop: str) -> dict[str, dict[str, Any]] | None:
        """A crop's suite rows (None for a missing value), or None when it has none."""
        path = self.crop_file(crop, SUITE_CROP_FILE)
        if not path.is_file():
            return None
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError) as exc:
            raise StoreError(f"{path}: not readable JSON ({exc})") from None
        if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
            raise StoreError(f"{path}: expected an object of tables, each an object of columns")
        return data

    def crop_files_readable(self, crop: str) -> bool:
        """Whether the crop's mesh archive, its cells' meshes and its suite rows can be read
        back: a damaged or missing file (cut short by a full disk, edited or removed by hand)
        makes the crop stale, so that the build analyses it again rather than stopping at it
        every time, or publishing a Neuroglancer link to cells whose meshes are gone. Parses
        ``suite.json`` and reads the two archives' directories only."""
        mesh = self.crop_file(crop, f"{MESH_NAME}.npz")
        cells = self.crop_file(crop, f"{CELLS_NAME}.npz")
        if not (mesh.is_file() and cells.is_file()
                and self.crop_file(crop, SUITE_CROP_FILE).is_file()):
            return False
        try:
            self.read_crop_suite(crop)
            with np.load(cells, allow_pickle=False):
                pass   # a crop without other cells has an empty one
            with np.load(mesh, allow_pickle=False) as archive:
                return bool(archive.files)
        except (StoreError, OSError, ValueError, zipfile.BadZipFile, EOFError):
            return False

    # -- per-crop arrays and files -------------------------------------------------------------

    def write_arrays(self, crop: str, arrays: Mapping[str, np.ndarray], *,
                     name: str = MESH_NAME) -> Path:
        """Write a crop's arrays to ``crops/<crop>/<name>.npz`` (compressed), atomically.

        Parameters
        ----------
        crop : str
            Crop name.
        arrays : mapping of str to array
            E.g. ``vertices`` (V, 3) nm z, y, x; ``faces`` (F, 3); per-vertex ``curvature``,
            ``protrusion``, ``gap``; per-face channel masks. Keys must be identifiers; object
            arrays are refused (they would need pickle to read back).
        name : str, optional
            File stem, ``mesh`` by default.

        Raises
        ------
        StoreError
            If a name is unsafe, a key is not an identifier, an array has object dtype, or
            ``vertices`` / ``faces`` are present but not of shape (N, 3).
        """
        path = self.crop_file(crop, f"{validate_name(name, what='array file name')}.npz")
        checked: dict[str, np.ndarray] = {}
        for key, value in arrays.items():
            if not isinstance(key, str) or not _ARRAY_KEY_RE.match(key):
                raise StoreError(f"{path}: invalid array name {key!r}: use an identifier")
            array = np.asarray(value)
            if array.dtype == object:
                raise StoreError(f"{path}: array {key!r} has object dtype; use a numeric or bool array")
            if key in ("vertices", "faces") and (array.ndim != 2 or array.shape[1] != 3):
                raise StoreError(f"{path}: array {key!r} must have shape (N, 3), got {array.shape}")
            checked[key] = array
        with atomic_writer(path, mode="wb") as handle:
            np.savez_compressed(handle, **checked)
        return path

    def read_arrays(self, crop: str, *, name: str = MESH_NAME) -> dict[str, np.ndarray]:
        """Read ``crops/<crop>/<name>.npz`` into a dict of arrays (no pickle).

        Raises
        ------
        StoreError
            If the file is missing or is not a readable npz archive.
        """
        path = self.crop_file(crop, f"{validate_name(name, what='array file name')}.npz")
        if not path.is_file():
            raise StoreError(f"{path}: file not found")
        try:
            with np.load(path, allow_pickle=False) as archive:
                return {key: archive[key] for key in archive.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise StoreError(f"{path}: not a readable npz archive ({exc})") from None

    def write_bytes(self, crop: str, name: str, data: bytes) -> Path:
        """Write ``data`` to ``crops/<crop>/<name>`` atomically (e.g. a GLB)."""
        path = self.crop_file(crop, name)
        atomic_write_bytes(path, bytes(data))
        return path

    def read_bytes(self, crop: str, name: str) -> bytes:
        """Read ``crops/<crop>/<name>``.

        Raises
        ------
        StoreError
            If the file is missing.
        """
        path = self.crop_file(crop, name)
        if not path.is_file():
            raise StoreError(f"{path}: file not found")
        return path.read_bytes()

    def list_crops(self) -> list[str]:
        """Crops with a folder under ``crops/``, sorted (temporary and unsafe names skipped)."""
        folder = self.root / CROPS_DIR
        if not folder.is_dir():
            return []
        return sorted(p.name for p in folder.iterdir()
                      if p.is_dir() and _NAME_RE.match(p.name) and ".." not in p.name)

    # -- manifest ------------------------------------------------------------------------------

    def read_manifest(self) -> dict[str, Any]:
        """Read ``manifest.json``; an empty manifest when the file does not exist.

        Returns
        -------
        dict
            ``{"format": 1, "crops": {crop: entry}, "store": {key: entry}}``.

        Raises
        ------
        StoreError
            If the file is not valid JSON or not shaped like a manifest.
        """
        path = self.manifest_path
        if not path.is_file():
            return {"format": MANIFEST_FORMAT, "crops": {}, "store": {}}
        # sitegen writes it whole (atomically), so a damaged one was edited or damaged on disk:
        # without it no crop can be told fresh, so the remedy is a backup or a new analysis.
        remedy = ("; restore it from a backup, or move the store folder aside and run "
                  "`sitegen build`, which analyses every crop again")
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise StoreError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: "
                             f"{exc.msg}){remedy}") from None
        except UnicodeDecodeError as exc:
            raise StoreError(f"{path}: not UTF-8 text (at byte offset {exc.start}), so not a "
                             f"manifest sitegen wrote{remedy}") from None
        _check_manifest(path, data)
        return data

    def write_manifest(self, manifest: Mapping[str, Any]) -> Path:
        """Write ``manifest.json`` atomically.

        Raises
        ------
        StoreError
            If ``manifest`` is not shaped like a manifest or is not JSON-serialisable.
        """
        path = self.manifest_path
        data = {"format": MANIFEST_FORMAT, "crops": {}, "store": {}, **dict(manifest)}
        _check_manifest(path, data)
        try:
            text = json.dumps(data, indent=1, sort_keys=True, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise StoreError(f"{path}: manifest is not JSON-serialisable ({exc})") from None
        with atomic_writer(path, mode="w") as handle:
            handle.write(text + "\n")
        return path

    def update_manifest(self, *, entry: Mapping[str, Any], crop: str | None = None,
                        key: str | None = None) -> dict[str, Any]:
        """Set one entry of the manifest (read, modify, atomic write) under a lock.

        Exactly one of ``crop`` (a per-crop entry: source identity, parameters, code version,
        timestamp; see :func:`crop_entry`) or ``key`` (a store-level entry, e.g. measured figures
        such as the effective protrusion scale) names the entry; it replaces any previous one.
        An ``flock`` on ``.manifest.lock`` serialises updaters on one machine; processes on
        different machines should leave the manifest to the coordinating process.

        Returns
        -------
        dict
            The manifest as written.
        """
        if (crop is None) == (key is None):
            raise StoreError(f"{self.manifest_path}: update_manifest needs exactly one of crop= "
                             "or key=")
        if crop is not None:
            validate_name(crop)
        with self._locked("manifest"):
            manifest = self.read_manifest()
            section, name = ("crops", crop) if crop is not None else ("store", key)
            manifest[section][name] = dict(entry)
            self.write_manifest(manifest)
        return manifest

    def remove_crops(self, crops) -> list[str]:
        """Remove crops from the store: their rows, their ``crops/<crop>/`` folders and their
        manifest entries (each file rewritten atomically). Returns the crops that were present.

        The row goes first, so a crop interrupted half-way is at worst a folder without a row,
        which no renderer shows.
        """
        crops = sorted({validate_name(c) for c in crops})
        present: set[str] = set()
        with self._locked("per_crop"):
            if self.has_per_crop():
                table = self.read_per_crop()
                hit = table["crop"].isin(crops)
                present |= set(table.loc[hit, "crop"])
                if hit.any():
                    self.write_per_crop(table[~hit].reset_index(drop=True))
        with self._locked("manifest"):
            manifest = self.read_manifest()
            known = [c for c in crops if c in manifest["crops"]]
            if known:
                for crop in known:
                    del manifest["crops"][crop]
                self.write_manifest(manifest)
            present |= set(known)
        for crop in crops:
            folder = self.crop_dir(crop)
            if folder.is_dir():
                shutil.rmtree(folder)
                present.add(crop)
        return sorted(present)

    # -- crops a catalog no longer lists -------------------------------------------------------

    @property
    def set_aside(self) -> "Store":
        """The ``set_aside/`` area: a store of its own, for the crops a catalog no longer lists,
        and for those whose re-analysis failed (their earlier results no longer match).

        Narrowing a catalog (or pointing a run at a smaller one), or a configuration typo that
        fails every crop, must not destroy results that took a bucket download and minutes of
        analysis to make, nor imported rows that cannot be made again. Such crops are moved
        here whole (:func:`move_crops`): their row, their
        ``crops/<crop>/`` folder, their manifest entry and their rows of the wider suite; a
        catalog that lists them again moves them back, and the build then decides from their
        manifest entry, as for any crop, whether they are still fresh. Renderers never read it.
        """
        return Store(self.root / SET_ASIDE_DIR)

    def crops_with_rows(self) -> set[str]:
        """The crops of the per-crop table (empty without one)."""
        return set(self.read_per_crop()["crop"]) if self.has_per_crop() else set()

    def crops_held(self) -> set[str]:
        """Every crop of which the store holds anything: a row, a folder, a manifest entry or
        a row of the wider suite."""
        held = self.crops_with_rows() | set(self.list_crops())
        if self.manifest_path.is_file():
            held |= set(self.read_manifest()["crops"])
        for name in self.list_suite():
            table = self.read_suite(name)
            if table is not None and "crop" in table.columns:
                held |= set(table["crop"])
        return held

    def suite_rows(self, crops) -> dict[str, pd.DataFrame]:
        """The rows of ``crops`` in each ``suite/`` table that has any, by table name."""
        crops = set(crops)
        out = {}
        for name in self.list_suite():
            table = self.read_suite(name)
            if table is not None and "crop" in table.columns:
                hit = table[table["crop"].isin(crops)]
                if len(hit):
                    out[name] = hit
        return out

    def replace_suite_rows(self, crops, rows: Mapping[str, pd.DataFrame]) -> None:
        """Rewrite the ``suite/`` set with the rows of ``crops`` replaced by ``rows`` (none:
        removed). Nothing is written when the set would not change."""
        crops = set(crops)
        names = self.list_suite()
        tables = {name: self.read_suite(name) for name in names}
        if not rows and not any(t is not None and "crop" in t.columns and t["crop"].isin(crops).any()
                                for t in tables.values()):
            return
        out = {}
        for name in sorted(set(names) | set(rows)):
            table = tables.get(name)
            if table is not None and "crop" in table.columns:
                table = table[~table["crop"].isin(crops)]
            if name in rows:
                table = rows[name] if table is None else pd.concat(
                    [table, rows[name]], ignore_index=True, sort=False)
            if table is not None and len(table):
                out[name] = table.reset_index(drop=True)
        self.write_suite(out)

    @contextlib.contextmanager
    def _locked(self, what: str) -> Iterator[None]:
        # An flock on a dot-file beside the data serialises read-modify-write cycles between
        # processes of one machine (the lock file is never taken for data: it starts with a dot).
        self.root.mkdir(parents=True, exist_ok=True)
        with open(self.root / f".{what}.lock", "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    @contextlib.contextmanager
    def exclusive(self, what: str = "build") -> Iterator[None]:
        """Hold the store for one writer (a build) or refuse at once.

        Per-operation locks keep two writers from corrupting a file, but two builds would still
        remove and rewrite each other's crops; the second is refused with one clear error, the
        first's process id in it. The lock is an ``flock``, so a killed build releases it. A store
        folder this hold created and nothing else wrote into (a build whose every crop failed)
        is removed again, lock file and all, so a failed first build leaves no store behind.
        """
        created = not self.root.exists()
        path = self.root / f".{what}.lock"
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            lock = open(path, "a+")
        except PermissionError as exc:
            raise StoreError(f"{self.root}: the results store cannot be written here "
                             f"({exc.strerror}: {exc.filename}); a build writes its results "
                             "there: give it a folder it may write ([paths] results, or "
                             "--results)") from None
        with lock:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                lock.seek(0)
                holder = lock.read().strip() or "unknown"
                reason = (f"{self.root}: another sitegen {what} is writing this store "
                          f"(process {holder})")
                raise StoreBusyError(f"{reason}; wait for it to finish or use another --results",
                                     lock=str(path), reason=reason) from None
            try:
                lock.seek(0)
                lock.truncate()
                lock.write(str(os.getpid()))
                lock.flush()
                yield
            finally:
                # Removed while still held, so no other build can take this lock file meanwhile
                # (one that opened the folder in between keeps it: the rmdir then fails, quietly,
                # rather than hiding why this build stopped).
                if created and [p.name for p in self.root.iterdir()] == [path.name]:
                    path.unlink()
                    with contextlib.suppress(OSError):
                        self.root.rmdir()
                fcntl.flock(lock, fcntl.LOCK_UN)

    @staticmethod
    def lock_is_free(path: str | Path) -> bool:
        """Whether no process holds the lock file ``path`` (:meth:`exclusive`'s): taken and let
        go at once, to wait for a build without trying, and logging, the whole action again."""
        try:
            with open(path, "a+") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
                fcntl.flock(lock, fcntl.LOCK_UN)
        except BlockingIOError:
            return False
        except OSError:
            return True   # gone with its store, or unreadable: the action says what is wrong
        return True

    # -- housekeeping --------------------------------------------------------------------------

    def temp_files(self) -> list[Path]:
        """Temporary files and staging folders left by interrupted writes, sorted."""
        if not self.root.is_dir():
            return []
        return sorted(p for p in self.root.rglob(f".*{_TEMP_SUFFIX}") if p.is_file() or p.is_dir())

    def remove_temp_files(self) -> list[Path]:
        """Delete :meth:`temp_files` (only while no writer runs) and return what was removed."""
        removed = self.temp_files()
        for path in removed:
            if path.is_dir():
                shutil.rmtree(path, ignore_errors=True)
            else:
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
        return removed


def move_crops(src: Store, dst: Store, crops) -> None:
    """Move crops, whole, from the store ``src`` to the store ``dst`` (see
    :attr:`Store.set_aside`).

    Everything is copied to ``dst`` first: the rows, the suite rows and the manifest entries.
    Then the rows leave ``src``, and from that moment the crops belong to ``dst``, the store that
    holds their rows; :func:`settle_crops` then moves their folders and removes the rest of
    ``src``'s copy. An interruption at any point leaves each crop whole in one store, with at
    most leftovers in the other, which the next :func:`settle_crops` clears.
    """
    crops = sorted({validate_name(c) for c in crops})
    if not crops:
        return
    if src.has_per_crop():
        table = src.read_per_crop()
        moving = table["crop"].isin(crops)
        if moving.any():
            dst.upsert_per_crop(table[moving].reset_index(drop=True))
            dst.replace_suite_rows(crops, src.suite_rows(crops))
            entries = {c: e for c, e in src.read_manifest()["crops"].items() if c in crops}
            if entries:
                with dst._locked("manifest"):
                    manifest = dst.read_manifest()
                    manifest["crops"].update(entries)
                    dst.write_manifest(manifest)
            with src._locked("per_crop"):
                table = src.read_per_crop()
                src.write_per_crop(table[~table["crop"].isin(crops)].reset_index(drop=True))
    settle_crops(dst, src, crops)


def settle_crops(owner: Store, other: Store, crops) -> None:
    """Clear what ``other`` still holds of crops whose rows ``owner`` holds: a crop's folder is
    moved to ``owner`` when ``owner`` has none, otherwise removed, and its manifest entry and
    suite rows are removed. Writes nothing when ``other`` holds nothing of them."""
    crops = sorted({validate_name(c) for c in crops})
    for crop in crops:
        folder = other.crop_dir(crop)
        if folder.is_dir():
            target = owner.crop_dir(crop)
            if target.is_dir():
                shutil.rmtree(folder)
            else:
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(folder, target)
                _fsync_dir(target.parent)
    if other.manifest_path.is_file():
        recorded = [c for c in crops if c in other.read_manifest()["crops"]]
        if recorded:
            other.remove_crops(recorded)
    other.replace_suite_rows(crops, {})


def _check_manifest(path: Path, data: Any) -> None:
    if not isinstance(data, dict):
        raise StoreError(f"{path}: manifest must be a JSON object, got {type(data).__name__}")
    for section in ("crops", "store"):
        if not isinstance(data.get(section), dict):
            raise StoreError(f"{path}: manifest field {section!r} must be an object")
    for crop, entry in data["crops"].items():
        validate_name(crop)
        if not isinstance(entry, dict):
            raise StoreError(f"{path}: manifest entry of crop {crop!r} must be an object")


def crop_entry(*, source: Mapping[str, Any] | str, params: Mapping[str, Any], code_version: str,
               timestamp: str | None = None, **extra: Any) -> dict[str, Any]:
    """A per-crop manifest entry: what the crop's results were computed from, and when.

    Parameters
    ----------
    source : mapping or str
        What identifies the crop's input (:func:`sitegen.freshness.source_identity`: its source,
        dataset, the ECS classes and scale read, a phantom's generator hash); the record of its
        data, by which a build finds an edit in place, is kept apart, under ``data``.
    params : mapping
        The analysis parameters used (``dataclasses.asdict(Params)``).
    code_version : str
        sitegen's version and a hash of the sources that decide the results
        (:func:`sitegen.freshness.code_version`: ``<version>+analysis.<hash>``), not a git commit.
    timestamp : str, optional
        ISO 8601 UTC time; now when omitted.
    **extra
        Anything else worth keeping (timings, the cell chosen, warnings).
    """
    when = timestamp or _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    return {"source": source, "params": dict(params), "code_version": code_version,
            "timestamp": when, **extra}


def rows_changed_words(files: list[str]) -> str:
    """:meth:`Store.tables_out_of_date`'s files in a few words: the per-crop table by name,
    the ``suite/`` tables counted."""
    suite = [f for f in files if f.startswith(f"{SUITE_DIR}/")]
    words = [f for f in files if f not in suite]
    if suite:
        words.append(f"{len(suite)} {SUITE_DIR}/ table(s)")
    return " and ".join(words)
