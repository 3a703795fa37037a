"""The crop catalog: which crops the study analyses, and what each one is.

A catalog is a CSV file with one row per crop and these columns (more columns are kept as extras)::

    crop          crop name, e.g. crop1033; used in file paths, so letters, digits, '_' and '-' only
    dataset       the volume the crop was cut from, e.g. CellMap's jrc_mus-liver-3 (same
                  character rule): one sample, prepared one way (:func:`mixed_preparation_datasets`)
    tissue        Cortex, Heart, Kidney, Liver, ...
    prep          'Chemical' or 'Rapid HPF'
    region_group  anatomical group used to match crops across preps ('' = none), named within
                  its tissue (two tissues' groups of one name are two groups)
    anatomy       free text describing the crop's region
    source        where the crop group is: a local path, file://, http(s)://, s3:// URL of
                  .../labels/groundtruth/crop<N>, or a phantom recipe 'phantom:<recipe>?k=v&...'

Two extra columns have a meaning: ``note``, free text shown on the crop's gallery card and its
page (a caveat a reader should see there, as the study's crops whose labels CellMap may not
publish yet), and ``cell_id``, the id of the cell to analyse in that crop where it should not
be the one with the largest ECS interface (SPEC step 1: "a caller may also name the cell"; say,
a scattered fragment label that outranks the real cells); empty for the usual choice. The others
are kept and not used.

Rows are validated when the catalog is loaded; every bad row is named in one
:class:`CatalogError`, a line each (the first :data:`MAX_ROW_PROBLEMS`, then a count of the rest),
with the file, the row number (as a spreadsheet shows it, the header being row 1), the crop and
the field.
"""

from __future__ import annotations

import codecs
import csv
import io
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Mapping
from urllib.parse import urlparse

from .errors import CatalogError, PhantomError

__all__ = ["CatalogEntry", "Catalog", "load_catalog", "PREPS", "REQUIRED_COLUMNS", "SAFE_NAME"]

#: The two sample preparations the study compares, as the catalog spells them.
PREPS = ("Chemical", "Rapid HPF")

#: The URL schemes the reader opens besides a local path or file:// (sitegen.io.open_crop).
READ_SCHEMES = ("http", "https", "s3")

REQUIRED_COLUMNS = ("crop", "dataset", "tissue", "prep", "region_group", "anatomy", "source")
#: At most this many bad rows are named in a catalog's error (then a count of the rest).
MAX_ROW_PROBLEMS = 20

#: Names that end up in file paths: no separators, no dot-dot, no leading punctuation.
SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,127}$")


@dataclass(frozen=True)
class CatalogEntry:
    """One crop of the catalog. ``source`` is as written; see :meth:`is_phantom`."""

    crop: str
    dataset: str
    tissue: str
    prep: str
    region_group: str
    anatomy: str
    source: str
    row: int
    extras: Mapping[str, str] = field(default_factory=dict)

    @property
    def note(self) -> str:
        """The catalog's ``note`` for this crop, shown on its card and page ('' for none)."""
        return str(self.extras.get("note") or "").strip()

    @property
    def cell_id(self) -> int | None:
        """The cell the catalog names for analysis (its ``cell_id``), or None: the crop's cell
        with the largest ECS interface is analysed."""
        text = str(self.extras.get("cell_id") or "").strip()
        return int(text) if text else None

    @property
    def is_phantom(self) -> bool:
        return self.source.startswith("phantom:")


@dataclass(frozen=True)
class Catalog:
    """The validated rows of a catalog file, in file order."""

    path: Path
    entries: tuple[CatalogEntry, ...]

    def __iter__(self) -> Iterator[CatalogEntry]:
        return iter(self.entries)

    def __len__(self) -> int:
        return len(self.entries)

    def __getitem__(self, crop: str) -> CatalogEntry:
        for entry in self.entries:
            if entry.crop == crop:
                return entry
        raise KeyError(crop)

    def counts(self) -> dict[tuple[str, str], int]:
        """Number of crops per (tissue, prep)."""
        out: dict[tuple[str, str], int] = {}
        for e in self.entries:
            out[(e.tissue, e.prep)] = out.get((e.tissue, e.prep), 0) + 1
        return out

    def resolve_source(self, entry: CatalogEntry) -> str:
        """The entry's source with a relative local path made absolute against the catalog's
        folder, and a leading ``~`` expanded to the user's home."""
        src = entry.source
        if entry.is_phantom or "://" in src or urlparse(src).scheme.lower() == "file":
            return src   # a URL (file:/data/crop1, one slash, too): its path is absolute
        if src == "~" or src.startswith(("~/", "~\\")):
            # A CSV is no shell: ~ would otherwise be a folder of that name beside the catalog.
            # Only the user's own ~ (a ~name folder beside the catalog stays one); without a
            # home to expand to, the path is taken as written and its read says it is missing.
            try:
                return str(Path(src).expanduser())
            except RuntimeError:
                pass
        if Path(src).is_absolute():
            return src
        return str((self.path.parent / src).resolve())


def _check_row(path: Path, row_no: int, raw: Mapping[str, str],
               seen: dict[str, tuple[int, str]]) -> CatalogEntry:
    """The row's entry, or one error naming every field of the row that is wrong (a row with
    an empty dataset and no source says both at once, not one per run)."""
    values = {k: (raw.get(k) or "").strip() for k in REQUIRED_COLUMNS}
    crop = values["crop"]
    label = f"{path}: row {row_no}" + (f" ({crop})" if crop else "")
    problems: list[str] = []

    if not crop:
        problems.append("field 'crop' is empty")
    elif not SAFE_NAME.match(crop):
        problems.append(
            f"field 'crop' {crop!r} is not a safe name (it is used in file paths: letters, "
            "digits, '_' and '-' only, starting with a letter or digit)")
    elif crop.casefold() in seen:
        first_row, first = seen[crop.casefold()]
        if first == crop:
            problems.append(f"duplicate crop id {crop!r} (first on row {first_row})")
        else:
            # The id names the crop's results folder and its page: on a file system that
            # ignores case (macOS's and Windows' defaults) two ids that differ only in case
            # are one file.
            problems.append(f"crop id {crop!r} differs from {first!r} (row {first_row}) only in "
                            "case: on a file system that ignores case the two would share one "
                            "results folder and one page")
    if not values["dataset"]:
        problems.append("field 'dataset' is empty")
    elif not SAFE_NAME.match(values["dataset"]):
        problems.append(f"field 'dataset' {values['dataset']!r} is not a safe name")
    if not values["tissue"]:
        problems.append("field 'tissue' is empty")
    if values["prep"] not in PREPS:
        problems.append(f"field 'prep' has unknown prep {values['prep']!r} "
                        f"(expected one of {', '.join(repr(p) for p in PREPS)}"
                        + _case_hint(values["prep"], PREPS) + ")")
    problem = _source_problem(values["source"])
    if problem:
        problems.append(problem)
    extras = {k: (v or "") for k, v in raw.items() if k not in REQUIRED_COLUMNS and k is not None}
    named = str(extras.get("cell_id") or "").strip()
    if named and (not named.isascii() or not named.isdigit() or not 0 < int(named) < 2**63):
        problems.append(f"field 'cell_id' {named!r} is not a cell id: a positive whole number "
                        "below 2^63, the cell's id in the crop's 'cell' labels (leave it empty "
                        "to analyse the cell with the largest ECS interface)")
    if problems:
        raise CatalogError(f"{label}: " + "; ".join(problems))
    return CatalogEntry(row=row_no, extras=extras, **values)


def _case_hint(value: str, known) -> str:
    """'; did you mean 'Chemical'?' where ``value`` is one of ``known`` but for its case or
    spaces, or a word of one of them alone ('HPF', as the site itself shortens 'Rapid HPF')."""
    fold = " ".join(value.split()).casefold()
    match = next((k for k in known if k.casefold() == fold), None)
    if match is None and fold:
        words = [k for k in known if fold in k.casefold().split()]
        match = words[0] if len(words) == 1 else None
    return f"; did you mean {match!r}?" if match and match != value else ""


def _source_problem(source: str) -> str | None:
    """What is wrong with a row's ``source`` as the catalog can tell (before any read), or
    None."""
    if not source:
        return "field 'source' is missing (a crop URL, path or phantom recipe)"
    if source.startswith("phantom:"):
        from .phantoms import parse_source

        try:
            parse_source(source)
        except PhantomError as exc:
            return f"field 'source': {exc}"
        return None
    from .io import local_path

    parsed = urlparse(source)
    scheme = parsed.scheme.lower()
    if scheme == "file" and parsed.netloc not in ("", "localhost"):
        # file://../data/crop1 reads '..' as a host and looks in /data/crop1.
        return (f"field 'source' {source!r} names the host {parsed.netloc!r}: a file:// URL "
                "holds an absolute path (file:///path/to/crop, three slashes); a path relative "
                "to the catalog is written without file://")
    if scheme == "file" and not parsed.path.startswith("/"):
        return (f"field 'source' {source!r} is a file: URL of a relative path; a file: URL "
                "holds an absolute path (file:///path/to/crop), and a path relative to the "
                "catalog is written without file:")
    if local_path(source) is None and scheme not in READ_SCHEMES:
        # Refused with the catalog, not crop by crop after the analysis has begun.
        return (f"field 'source' has unsupported URL scheme {scheme!r} (use a path, file://, "
                "http(s)://, s3:// or a phantom: recipe)")
    return None


#: A crop id as CellMap writes them (crop1044).
_CELLMAP_CROP_ID = re.compile(r"crop\d+")
_CELLMAP_SOURCE = re.compile(r"(?:^|/)([^/]+)\.zarr/recon-[^/]+/labels/groundtruth/([^/]+)/?$")


def dataset_mismatches(catalog: "Catalog") -> list[str]:
    """Rows whose source lies in another CellMap dataset, or another crop folder, than their
    ``dataset`` and ``crop`` fields name (the folder only where both are crop ids of CellMap's
    form, ``crop<N>``: a project may name a crop of its own its own way).

    They are separate columns, so they can disagree by a copy-and-paste slip; the analysis
    reads the source, but the site and the tables name the crop by its fields, and for a crop of
    the CellMap bucket the Neuroglancer link shows the EM of the dataset the field names, so such
    a row would pair one dataset's segmentation with another's image. One line per row.
    """
    from urllib.parse import unquote

    from .render.neuroglancer import bucket_crop

    out = []
    for entry in catalog:
        found = _CELLMAP_SOURCE.search(entry.source)
        if not found:
            continue
        # A URL's path is percent-encoded ('my%20data' is the folder 'my data'); a plain path
        # is taken as written.
        named, folder = ((unquote(g) if "://" in entry.source else g) for g in found.groups())
        if named != entry.dataset:
            out.append(f"row {entry.row} ({entry.crop}): field 'dataset' is {entry.dataset!r} but "
                       f"its source lies in the dataset {named!r}; "
                       + ("the Neuroglancer link shows the EM of the dataset the field names"
                          if bucket_crop(entry.source) else
                          "the site and the tables name the dataset the field names"))
        # A crop id of CellMap's form names a crop of CellMap, and one of another folder is a
        # slip; an id of the project's own ('liver_chem_1') names the folder's crop its way.
        if folder != entry.crop and _CELLMAP_CROP_ID.fullmatch(entry.crop) \
                and _CELLMAP_CROP_ID.fullmatch(folder):
            out.append(f"row {entry.row} ({entry.crop}): its source is the crop folder "
                       f"{folder!r}; the site and the tables name it {entry.crop!r}")
    return out


def mixed_preparation_datasets(catalog: "Catalog") -> list[str]:
    """Datasets that hold crops of both preparations, one line each. A dataset is one volume,
    of one sample prepared one way, and Methods counts a group's volumes by it to say how
    independent its crops are; a name shared by a Chemical and an HPF crop is a slip (a copied
    row, a name for a whole project) that would count two volumes as one."""
    preps: dict[str, dict[str, list[str]]] = {}
    for entry in catalog:
        preps.setdefault(entry.dataset, {}).setdefault(entry.prep, []).append(entry.crop)
    out = []
    for dataset, by_prep in preps.items():
        if len(by_prep) > 1:
            held = "; ".join(f"{prep}: {', '.join(crops[:3])}{', ...' if len(crops) > 3 else ''}"
                             for prep, crops in sorted(by_prep.items()))
            out.append(f"dataset {dataset!r} holds crops of both preparations ({held}); a "
                       "dataset names one volume, prepared one way: give each volume a name of "
                       "its own")
    return out


def _source_identity(catalog: "Catalog", entry) -> str:
    """The data a row reads: its source once a relative path is made absolute and a
    ``file://`` URL is a path (a phantom's recipe as it is)."""
    from .io import local_path

    source = catalog.resolve_source(entry)
    folder = None if entry.is_phantom else local_path(source)
    return str(folder.resolve()) if folder is not None else source.rstrip("/")


def shared_sources(catalog: "Catalog") -> list[str]:
    """Rows that read the same data as an earlier row (:func:`_source_identity`). Each would be
    analysed, and counted in the tables, as a crop of its own. One line per such row."""
    first: dict[str, str] = {}
    out = []
    for entry in catalog:
        key = _source_identity(catalog, entry)
        if key in first:
            out.append(f"row {entry.row} ({entry.crop}) reads the same data as {first[key]} "
                       f"({key}); both are analysed and counted as crops of their own")
        else:
            first[key] = entry.crop
    return out


def same_source_crops(catalog: "Catalog") -> list[set[str]]:
    """The sets of two or more crops that :func:`shared_sources` names as reading one source."""
    by_source: dict[str, set[str]] = {}
    for entry in catalog:
        by_source.setdefault(_source_identity(catalog, entry), set()).add(entry.crop)
    return [crops for crops in by_source.values() if len(crops) > 1]


def _catalog_row(path: Path, row_no: int, header: list[str], unnamed: list[int],
                 values: list[str], seen: dict[str, tuple[int, str]]) -> CatalogEntry:
    """One catalog row's entry, or a :class:`CatalogError` naming the row and its problem."""
    raw: dict[str, str | None] = dict(zip(header, values))
    raw.update({c: None for c in header[len(values):]})  # a row cut short
    if len(values) > len(header):
        crop = raw.get("crop") or "no crop name"
        raise CatalogError(f"{path}: row {row_no} ({crop}): more fields than the header has "
                           f"columns ({len(values)} for {len(header)}; the extra: "
                           f"{', '.join(map(repr, values[len(header):]))}); a field holding "
                           "a comma must be quoted")
    for i in unnamed:
        if i < len(values) and values[i].strip():
            crop = raw.get("crop") or "no crop name"
            raise CatalogError(f"{path}: row {row_no} ({crop}): column {i + 1} has no name in "
                               f"the header row but holds {values[i]!r}; name the column or "
                               "leave it empty")
        raw.pop(header[i], None)
    try:
        return _check_row(path, row_no, raw, seen)
    except CatalogError as exc:
        short = [c for c in header[len(values):] if c in REQUIRED_COLUMNS]
        if not any(f"field {c!r}" in str(exc) for c in short):
            raise   # an error of a field the row has (a typo, a repeated crop id)
        # A row cut short reads as empty fields, which say less than the row's length.
        crop = raw.get("crop") or "no crop name"
        raise CatalogError(f"{path}: row {row_no} ({crop}): {len(values)} field(s) for the "
                           f"header's {len(header)} columns: none for {', '.join(short)} "
                           "(an empty field still needs its comma)") from None


#: Other names a column is often given, which spelling alone does not bring near it
#: ('preparation' is far from 'prep').
_COLUMN_ALIASES = {
    "crop": ("crop_id", "crop_name", "name", "id"),
    "dataset": ("volume", "dataset_name", "dataset_id"),
    "prep": ("preparation", "fixation", "method", "prep_method"),
    "region_group": ("region", "group", "region_name"),
    "tissue": ("organ", "tissue_type"),
    "source": ("url", "path", "uri", "location", "zarr"),
}


def _unclosed_quote(header: list[str], values: list[str], first: int, last: int) -> str:
    """Where a quoted field of the row holds line breaks and what follows them reads as rows of
    their own (as many commas as a row has), the quote was most likely never closed: it took
    in the lines after it, and the row's own error (too few fields) would say nothing of
    them. Empty where the row has no such field (a note may hold a line break)."""
    for column, value in zip(header, values):
        lines = value.split("\n")[1:]
        if lines and any(line.count(",") >= len(header) - 2 for line in lines):
            name = column.strip() or "(unnamed)"
            return (f"the quote that opens field '{name}' is never closed where it should be: "
                    f"it runs on over line(s) {first + 1}-{last}, which read as rows of their "
                    "own; close it (a quote inside a quoted field is written twice, \"\")")
    return ""


def _misnamed_columns(missing: list[str], header: list[str]) -> str:
    """A hint naming, for each missing column, a column of the header that may be it under
    another spelling ('Source', 'region'), or '' where none resembles one: a column the catalog
    does not know is otherwise kept as an extra, so its name alone is no mistake."""
    import difflib

    others = [c for c in header if c.strip() and c not in REQUIRED_COLUMNS]
    pairs = []
    for name in missing:
        close = ([c for c in others if c.strip().casefold() == name]
                 or [c for c in others if c.strip().casefold() in _COLUMN_ALIASES.get(name, ())]
                 or difflib.get_close_matches(name, others, n=1, cutoff=0.6))
        if close:
            others.remove(close[0])
            pairs.append(f"{close[0]!r} may be {name!r}")
    if not pairs:
        return ""
    listed = pairs[0] if len(pairs) == 1 else f"{', '.join(pairs[:-1])} and {pairs[-1]}"
    return (f" ({listed} misspelt or renamed: column names are exact, lower case and without spaces; a "
            "column of another name is kept as an extra)")


def load_catalog(path: Path | str) -> Catalog:
    """Read and validate a catalog CSV (see the module docstring for its columns)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CatalogError(f"{path}: cannot read the catalog ({exc.strerror})") from None
    # A spreadsheet's "CSV UTF-8" starts with a byte order mark, no part of the first column's
    # name. It is cut off before decoding, so that a bad byte's offset counts lines of the text.
    body = data[len(codecs.BOM_UTF8):] if data.startswith(codecs.BOM_UTF8) else data
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = body[:exc.start].count(b"\n") + 1
        raise CatalogError(f"{path}: line {line} is not UTF-8 text (byte "
                           f"{exc.object[exc.start:exc.start + 1]!r}); save the catalog as "
                           "UTF-8") from None
    # A quoted field may hold a line break: the csv module reads the text as one stream. A
    # blank line is a row of its own, as a spreadsheet shows it, so rows are counted here
    # rather than by csv.DictReader, which skips blank lines.
    if not text.strip():
        raise CatalogError(f"{path}: the file is empty; a catalog starts with the header row "
                           f"{','.join(REQUIRED_COLUMNS)} and lists one crop per row under it")
    reader = csv.reader(io.StringIO(text, newline=""))
    header = next(reader, [])
    # Columns without a name: a spreadsheet exports its empty trailing columns as ",,". They
    # are left out, as long as no row holds a value there.
    unnamed = [i for i, c in enumerate(header) if not c.strip()]
    doubled = sorted({c for c in header if c.strip() and header.count(c) > 1})
    if doubled:
        raise CatalogError(f"{path}: column(s) {', '.join(doubled)} appear more than once in "
                           "the header row")
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        first = text.split("\n", 1)[0]
        other = next((name for sep, name in ((";", "semicolons"), ("\t", "tabs"))
                      if len(header) == 1 and sep in first), None)
        hint = (f" (the header row is separated by {other}; a catalog is comma-separated)"
                if other else _misnamed_columns(missing, header))
        raise CatalogError(f"{path}: missing column(s) {', '.join(missing)} in the header row{hint}")
    seen: dict[str, tuple[int, str]] = {}
    entries = []
    # Every bad row is named in one error, a line each, as the configuration names every
    # mistake of its file: a catalog with five bad rows took five runs to mend.
    problems: list[str] = []
    last_line = reader.line_num
    for row_no, values in enumerate(reader, start=2):
        first_line, last_line = last_line + 1, reader.line_num
        if not values:
            continue  # a blank line: an empty row
        unclosed = _unclosed_quote(header, values, first_line, last_line)
        if unclosed:
            problems.append(f"{path}: row {row_no}: {unclosed}")
            continue
        try:
            entry = _catalog_row(path, row_no, header, unnamed, values, seen)
        except CatalogError as exc:
            problems.append(str(exc))
            continue
        seen[entry.crop.casefold()] = (row_no, entry.crop)
        entries.append(entry)
    if problems:
        shown = problems[:MAX_ROW_PROBLEMS]
        if len(problems) > MAX_ROW_PROBLEMS:
            shown.append(f"{path}: ... and {len(problems) - MAX_ROW_PROBLEMS} more row(s) "
                         "with problems")
        raise CatalogError("\n".join(shown))
    if not entries:
        raise CatalogError(f"{path}: the catalog has no rows")
    return Catalog(path=path.resolve(), entries=tuple(entries))
