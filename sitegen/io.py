"""Reading CellMap ground-truth crops (OME-Zarr, zarr v2 or v3) from disk, HTTP or S3.

A crop group sits at ``<dataset>/<dataset>.zarr/recon-1/labels/groundtruth/crop<N>`` and holds one
multiscale group per label class (``cell`` with instance ids, ``ecs``, ``bm``, ...), each with
arrays ``s0`` (native), ``s1``, ... and OME-NGFF ``multiscales`` metadata: version 0.4 at the
group attributes, 0.5 under ``ome``. The metadata's ``scale`` is the voxel size and its
``translation`` the centre of voxel 0, axes z, y, x, in each axis's ``unit`` (nanometres when none
is given; any other length is converted, an unknown unit refused). :func:`open_crop` returns the
offset of the *corner* of voxel 0, ``translation - voxel_size / 2``, which is what the analysis
works in.

Voxel size and offset are read from each crop's own metadata, never from a table.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import stat
import warnings

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence
from urllib.parse import unquote, urlparse

import numpy as np

from .errors import CropReadError

__all__ = ["Crop", "open_crop", "read_multiscale"]


@dataclass(frozen=True)
class Crop:
    """One crop's labels on their native grid.

    Attributes
    ----------
    url : str
        The crop group it was read from.
    name : str
        The crop group's name (e.g. ``crop1033``).
    cells : (Z, Y, X) integer array
        Instance ids of the ``cell`` class, 0 = no cell.
    ecs : (Z, Y, X) bool array
        Union of the ECS classes that the crop has.
    voxel_size_nm : (3,) tuple of float
        Voxel edge lengths, z, y, x, in nm.
    offset_nm : (3,) tuple of float
        Physical position of the corner of voxel 0, z, y, x, in nm.
    translation_nm : (3,) tuple of float
        OME-NGFF translation as stored: the centre of voxel 0.
    metadata : mapping
        ``zarr_format``, ``ngff_version``, ``ecs_classes`` (those found), ``scale`` (level read),
        ``attributes`` (the crop group's), ``class_attributes`` (each class array's), and
        ``notes``: what the build should warn of though the crop reads (a count of absent
        voxels that is stale, a class the study counted as ECS left out).
    """

    url: str
    name: str
    cells: np.ndarray
    ecs: np.ndarray
    voxel_size_nm: tuple[float, float, float]
    offset_nm: tuple[float, float, float]
    translation_nm: tuple[float, float, float]
    metadata: Mapping[str, Any] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.cells.shape)


@dataclass(frozen=True)
class _Level:
    data: np.ndarray
    voxel_size_nm: tuple[float, float, float]
    translation_nm: tuple[float, float, float]
    ngff_version: str
    attributes: Mapping[str, Any]
    #: What the build should tell the user about this array, though it reads (a warning each).
    notes: tuple[str, ...] = ()


def local_path(url: str) -> Path | None:
    """The folder a local crop source names (a path, a ``file://`` URL or a Windows drive path);
    None for a remote one (``http(s)://``, ``s3://``, any other scheme)."""
    parsed = urlparse(url)
    scheme = parsed.scheme.lower()
    if scheme == "file":
        return Path(unquote(parsed.path))
    if scheme == "" or (len(scheme) == 1 and url[1:3] in (":\\", ":/")):   # C:\ or C:/
        return Path(url)
    return None


#: The files of a zarr node that hold its metadata (zarr v2, with v2's consolidated metadata,
#: which zarr reads in place of the others where it exists, and v3).
_METADATA_FILES = (".zgroup", ".zattrs", ".zarray", ".zmetadata", "zarr.json")


def crop_files(url: str, classes: Sequence[str], scale: str) -> list[Path] | None:
    """The files :func:`open_crop` reads from a local crop: the crop group's metadata, each
    class group's metadata, and the regular files under the class's ``scale`` array (its
    metadata and chunks, through symbolic links to folders too), for ``classes`` that the crop
    has. A dot-file that is not zarr metadata (``.DS_Store``), a named pipe or a dangling link
    is no data of the crop, and is left out. Sorted; None for a remote source, whose files a
    build does not list (an HTTP server need not list folders), and for a folder this process
    does not see as a zarr group (absent, or one only a cluster's workers mount): there is
    nothing to compare, and a build keeps such a crop's results, as it did before it compared."""
    root = local_path(url)
    if root is None or not any((root / m).is_file() for m in _METADATA_FILES):
        return None
    found = [root / name for name in _METADATA_FILES if (root / name).is_file()]
    for name in classes:
        group = root / name
        found += [group / m for m in _METADATA_FILES if (group / m).is_file()]
        found += _data_files(group / scale)
    return sorted(found)


#: A path, relative to an array's folder, at which zarr looks for a chunk: "0.0.0" or "0/0/0"
#: (zarr v2, either separator), "c/0/0/0" or "c.0.0.0" (v3's default encoding).
_CHUNK_KEY = re.compile(r"(c[/.])?\d+([/.]\d+)*")
#: What a file at a path zarr reads may be, other than a regular file, and what reading it does.
_SPECIAL_FILES = ((stat.S_ISFIFO, "a named pipe: a read of it waits for a writer, forever"),
                  (stat.S_ISSOCK, "a socket"),
                  (stat.S_ISCHR, "a character device: a read of it may never end"),
                  (stat.S_ISBLK, "a block device"))


def _refuse_special_files(url: str, classes: Sequence[str], scale: str) -> None:
    """Refuse a local crop in which zarr would read something that is not a file: a named pipe
    (or a link to one) at a metadata document's name or a chunk's, where the read would hang the
    build, or a device such as ``/dev/zero``, whose read never ends. Such a thing elsewhere (a
    pipe called ``pipe`` beside the chunks) is never read, and is left alone."""
    root = local_path(url)
    if root is None or not root.is_dir():
        return
    places = [(root, "the crop group")]
    for name in classes:
        places += [(root / name, f"class {name!r}"),
                   (root / name / scale, f"class {name!r}: array {scale!r}")]
    for folder, where in places:
        candidates = [(folder / m, m) for m in _METADATA_FILES]
        if folder.name == scale and folder.is_dir():
            for path in _walk_files(folder):
                rel = path.relative_to(folder).as_posix()
                if _CHUNK_KEY.fullmatch(rel):
                    candidates.append((path, f"chunk {rel!r}"))
        for path, what in candidates:
            try:
                mode = os.stat(path).st_mode
            except OSError:   # absent, or a dangling link: zarr finds no file there either
                continue
            for test, meaning in _SPECIAL_FILES:
                if test(mode):
                    raise CropReadError(f"{url}: {where}: {what} is not a file but {meaning}")


def _walk_files(folder: Path):
    """Every entry but a folder under ``folder`` (files, pipes, links...), following links to
    folders once each (no loop) and skipping dot-folders (a snapshot), as zarr finds none of its
    keys there."""
    seen = set()
    for here, dirs, files in os.walk(folder, followlinks=True):
        real = os.path.realpath(here)
        if real in seen:
            dirs[:] = []
            continue
        seen.add(real)
        dirs[:] = [d for d in dirs if not d.startswith(".")]
        yield from (Path(here, name) for name in files)


def _data_files(folder: Path) -> list[Path]:
    """Regular files under ``folder`` (:func:`_walk_files`); a dot-file only if it is zarr
    metadata."""
    return [path for path in _walk_files(folder)
            if (not path.name.startswith(".") or path.name in _METADATA_FILES) and path.is_file()]


def data_record(url: str, classes: Sequence[str], scale: str,
                files: list[Path] | None = None) -> dict[str, str] | None:
    """What a build keeps to tell, next time, whether a local crop's data changed in place.

    ``stamp`` hashes each file's path, size and modification time: cheap, and it moves with any
    write. ``digest`` hashes each file's path and bytes: it decides when the stamp has moved but
    the data may not have (a copy that did not keep modification times). None for a remote
    source. Paths are relative to the crop group and written with ``/``, so a copied mirror
    keeps its digest. ``files``: the crop's :func:`crop_files`, when the caller has them.
    """
    files = files if files is not None else crop_files(url, classes, scale)
    if files is None:
        return None
    return {"stamp": _files_stamp(url, files), "digest": _files_digest(url, files)}


def data_changed(url: str, classes: Sequence[str], scale: str, recorded: Mapping[str, Any],
                 files: list[Path] | None = None) -> tuple[bool, dict[str, str] | None]:
    """Compare a local crop's data with its recorded :func:`data_record`.

    Returns ``(changed, refreshed)``: ``refreshed`` is a record to keep in place of the old one
    when only the stamp moved (the bytes are the same), else None. ``files`` as for
    :func:`data_record`.
    """
    files = files if files is not None else crop_files(url, classes, scale)
    if files is None:
        return False, None
    stamp = _files_stamp(url, files)
    if stamp == recorded.get("stamp"):
        return False, None
    digest = _files_digest(url, files)
    if digest != recorded.get("digest"):
        return True, None
    return False, {"stamp": stamp, "digest": digest}


def _relative(url: str, path: Path) -> str:
    return path.relative_to(local_path(url)).as_posix()  # type: ignore[arg-type]


def _files_stamp(url: str, files: Sequence[Path]) -> str:
    h = hashlib.sha256()
    for path in files:
        st = path.stat()
        h.update(f"{_relative(url, path)}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:32]


def _files_digest(url: str, files: Sequence[Path]) -> str:
    h = hashlib.sha256()
    for path in files:
        h.update(f"{_relative(url, path)}\0".encode())
        with open(path, "rb") as fh:
            h.update(hashlib.file_digest(fh, "sha256").digest())
    return h.hexdigest()[:32]


def _reach(url: str, options: Mapping[str, Any]) -> None:
    """Ask a remote crop's server for the crop group's documents once, before zarr does, and
    raise its error when it answers none of them (no server, a connection refused, an S3
    endpoint out of reach). zarr asks for them concurrently and abandons the others at the first
    error; with s3fs those abandoned requests print "Exception ignored" tracebacks at exit, after
    the build's own one-line reason. Documents the server says it lacks are left to zarr."""
    import fsspec

    fs, root = fsspec.core.url_to_fs(url, **options)
    root = root.rstrip("/")
    got = fs.cat([f"{root}/{n}" for n in ("zarr.json", ".zgroup", ".zattrs")], on_error="return")
    answers = list(got.values())
    failures = [a for a in answers if isinstance(a, BaseException)
                and not isinstance(a, (FileNotFoundError, PermissionError))]
    if len(failures) == len(answers) == 3:
        raise failures[0]


def _open_root(url: str, storage_options: Mapping[str, Any] | None, timeout_s: float = 60.0):
    """Open the crop group at ``url`` read-only, whatever the scheme and zarr format.

    Remote reads wait at most ``timeout_s`` for a connection or for the next bytes (the client
    libraries' own defaults let a stalled server hold a crop for five minutes).
    """
    import zarr

    parsed = urlparse(url)
    scheme = parsed.scheme.lower()
    options = dict(storage_options or {})
    if scheme in ("http", "https") and "client_kwargs" not in options:
        import aiohttp

        options["client_kwargs"] = {"timeout": aiohttp.ClientTimeout(
            total=None, sock_connect=timeout_s, sock_read=timeout_s)}
    elif scheme == "s3" and "config_kwargs" not in options:
        options["config_kwargs"] = {"connect_timeout": timeout_s, "read_timeout": timeout_s}
    local = local_path(url)
    if local is not None:
        target: Any = str(local)
        if not local.exists():
            raise CropReadError(f"{url}: no such crop (the folder does not exist"
                                + (f": {local})" if str(local) != url else ")"))
        if not local.is_dir():
            raise CropReadError(f"{url}: no such crop (it is a file, not a crop's zarr folder"
                                + (f": {local})" if str(local) != url else ")"))
        kwargs: dict[str, Any] = {}
    elif scheme in ("http", "https"):
        target, kwargs = url, {"storage_options": options} if options else {}
    elif scheme == "s3":
        options.setdefault("anon", True)
        target, kwargs = url, {"storage_options": options}
    else:
        raise CropReadError(f"{url}: unsupported URL scheme {scheme!r} (use a path, file://, "
                            "http(s):// or s3://)")
    try:
        if local is None:
            _reach(target, kwargs["storage_options"] if kwargs else {})
        return zarr.open_group(target, mode="r", **kwargs)
    except (FileNotFoundError, KeyError):
        # zarr's own words repeat the URL ("No group found in store '<url>' at path ''"); what
        # was missing is said instead. Over HTTP the store reads a 404 as a missing file (the
        # server was reached just above; another status is an error of its own, below).
        missing = ("the server answers 404 Not Found for its zarr.json, .zgroup and .zattrs"
                   if scheme in ("http", "https") else
                   "no zarr.json, .zgroup or .zattrs in the folder" if local is not None else
                   "none of its zarr.json, .zgroup and .zattrs is there")
        raise CropReadError(f"{url}: no such crop (no zarr group there: {missing})") from None
    except Exception as exc:  # zarr raises its own GroupNotFoundError, not a FileNotFoundError
        if type(exc).__name__ in ("GroupNotFoundError", "NodeTypeValidationError"):
            raise CropReadError(f"{url}: no such crop (no zarr group there)") from None
        hint = (_not_json_hint(None, target, url, ".", options)
                if local is None and _is_json_error(exc) else "")
        raise CropReadError(f"{url}: cannot open the crop group{_bad_document(url, '.', exc)} "
                            f"({type(exc).__name__}: {exc}){hint}") from None


#: The label classes whose union the study took as the ECS (SPEC): a crop that has one the read
#: leaves out is noted (:func:`open_crop`).
STUDY_ECS_CLASSES = ("ecs", "bm")

#: The largest |translation| or voxel edge accepted (nm): one metre.
MAX_TRANSLATION_NM = 1e9
#: The voxel edges (nm) of a volume that resolves membranes: from an angstrom to a micrometre.
#: CellMap's are 2 to 8 nm, and a FIB-SEM or serial-section volume stays within tens of nm. An
#: edge outside is a unit mistake (8 written with the unit "micrometer" is 8000 nm; 0.008 with
#: the unit left out, 0.008 nm), whose results would be pooled with the others'.
VOXEL_RANGE_NM = (0.1, 1000.0)
#: The transform types a multiscales dataset may list (OME-NGFF 0.4 and 0.5): at most one
#: scale, then at most one translation; "identity" changes nothing.
_TRANSFORM_TYPES = ("scale", "translation", "identity")


def _multiscales(attrs: Mapping[str, Any]) -> tuple[Any, str] | None:
    """The multiscales value (a list, unless the metadata is malformed: :func:`_geometry` says
    so) and its NGFF version from v0.4 or v0.5 attributes, or None."""
    if "ome" in attrs and isinstance(attrs["ome"], Mapping) and "multiscales" in attrs["ome"]:
        return attrs["ome"]["multiscales"], str(attrs["ome"].get("version", "0.5"))
    if "multiscales" in attrs:
        ms = attrs["multiscales"]
        first = ms[0] if isinstance(ms, list) and ms else None
        version = str(first.get("version", "0.4")) if isinstance(first, Mapping) else "0.4"
        return ms, version
    return None


#: Nanometres per unit, for the OME-NGFF axis units (UDUNITS-2 names, in either spelling) a
#: microscope volume can come in. A name is matched in any case ("Micrometer").
NM_PER_UNIT_NAME = {
    "picometer": 1e-3, "angstrom": 0.1, "nanometer": 1.0, "micrometer": 1e3, "millimeter": 1e6,
    "centimeter": 1e7, "decimeter": 1e8, "meter": 1e9, "micron": 1e3,
    "picometre": 1e-3, "nanometre": 1.0, "micrometre": 1e3, "millimetre": 1e6,
    "centimetre": 1e7, "decimetre": 1e8, "metre": 1e9,
}
#: The usual symbols, matched exactly: in a symbol the case is the prefix ("Mm" is a megametre,
#: "PM" a petametre), so "Mm" is refused rather than read as millimetres.
NM_PER_UNIT_SYMBOL = {
    "pm": 1e-3, "nm": 1.0, "um": 1e3, "\u00b5m": 1e3, "\u03bcm": 1e3, "mm": 1e6, "cm": 1e7,
    "m": 1e9,
}
#: Every unit sitegen reads. A unit outside these tables is refused, never guessed.
NM_PER_UNIT = {**NM_PER_UNIT_NAME, **NM_PER_UNIT_SYMBOL}


def _nm_per_unit(url: str, name: str, axes: Sequence[Any]) -> tuple[float, float, float]:
    """Nanometres per unit of each axis. An axis without a unit is in nanometres, CellMap's
    convention (NGFF recommends a unit but does not require one)."""
    factors = []
    for axis in axes or ({},) * 3:
        unit = axis.get("unit") if isinstance(axis, Mapping) else None
        if unit is None:
            factors.append(1.0)
            continue
        key = str(unit).strip()
        factor = NM_PER_UNIT_SYMBOL.get(key, NM_PER_UNIT_NAME.get(key.lower()))
        if factor is None:
            where = axis.get("name", "?")
            raise CropReadError(
                f"{url}: class {name!r}: axis {where!r} has unit {unit!r} (axes[].unit), which is "
                f"not a length sitegen knows; use one of "
                f"{', '.join(k for k in NM_PER_UNIT_NAME if not k.endswith('metre'))}"
                f" (a symbol such as nm or um must be in lower case)")
        factors.append(factor)
    return tuple(factors)


def _objects(url: str, name: str, where: str, values: Any) -> list[Mapping[str, Any]]:
    """``values``, a list of JSON objects (a missing one: empty), or one error naming the field."""
    values = [] if values is None else values
    if not isinstance(values, list) or not all(isinstance(v, Mapping) for v in values):
        raise CropReadError(f"{url}: class {name!r}: {where} must be a list of objects, got "
                            f"{values!r}"[:300])
    return values


def _numbers(url: str, name: str, where: str, values: Any) -> list[float] | None:
    """A transform's ``scale`` or ``translation``: three JSON numbers, or None when absent. A
    string or a boolean is refused by name: Python would multiply "16" by a multiscale-wide 2
    into "1616", and read true as 1 nm."""
    if values is None:
        return None
    if not (isinstance(values, list) and len(values) == 3 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)):
        text = (" (JSON numbers, not strings)" if isinstance(values, list)
                and any(isinstance(v, str) for v in values) else "")
        raise CropReadError(f"{url}: class {name!r}: {where} must be 3 numbers (z, y, x){text}, "
                            f"got {values!r}"[:300])
    return [float(v) for v in values]


def _transforms(url: str, name: str, dataset: Mapping[str, Any], multiscale: Mapping[str, Any],
                nm_per_unit: Sequence[float] = (1.0, 1.0, 1.0)):
    scale = translation = None
    path = dataset.get("path")
    own = _objects(url, name, f"the coordinateTransformations of dataset {path!r}",
                   dataset.get("coordinateTransformations"))
    _check_transform_list(url, name, f"dataset {path!r}", own)
    wide = _objects(url, name, "the multiscale's coordinateTransformations",
                    multiscale.get("coordinateTransformations"))
    _check_transform_list(url, name, "the multiscale", wide)
    for transform in own:
        kind = transform.get("type")
        if kind in ("scale", "translation"):
            values = _numbers(url, name, f"the {kind} of dataset {path!r}", transform.get(kind))
            if kind == "scale":
                scale = values
            else:
                translation = values
    # NGFF allows a multiscale-wide transform applied after the dataset's own, in its order:
    # x = S2 (S1 i + T1) + T2, so a later scale also scales the translation so far.
    for transform in wide:
        kind = transform.get("type")
        values = transform.get(kind) if kind in ("scale", "translation") else None
        if kind in ("scale", "translation") and (not isinstance(values, list) or len(values) != 3):
            # zip would silently cut a 3-D dataset transform to the length of this one.
            raise CropReadError(f"{url}: class {name!r}: the multiscale-wide {kind} transform is "
                                f"not 3-D: {values!r}")
        if kind in ("scale", "translation"):
            transform = {"type": kind, kind: _numbers(url, name, f"the multiscale-wide {kind}",
                                                      values)}
        if transform.get("type") == "scale" and scale is not None:
            scale = [a * b for a, b in zip(scale, transform["scale"])]
            if translation is not None:
                translation = [t * b for t, b in zip(translation, transform["scale"])]
        elif transform.get("type") == "translation":
            base = translation or [0.0, 0.0, 0.0]
            translation = [a + b for a, b in zip(base, transform["translation"])]
    if scale is None or len(scale) != 3:
        raise CropReadError(f"{url}: class {name!r}: multiscales dataset "
                            f"{dataset.get('path')!r} has no 3-D scale transform")
    translation = translation if translation is not None else [0.0, 0.0, 0.0]
    if len(translation) != 3:
        raise CropReadError(f"{url}: class {name!r}: translation is not 3-D: {translation!r}")
    if tuple(nm_per_unit) != (1.0, 1.0, 1.0):
        try:
            scale = [float(s) * f for s, f in zip(scale, nm_per_unit)]
            translation = [float(t) * f for t, f in zip(translation, nm_per_unit)]
        except (TypeError, ValueError):
            raise CropReadError(f"{url}: class {name!r}: scale {scale!r} and translation "
                                f"{translation!r} must be numbers") from None
    if not all(float(s) > 0 and math.isfinite(float(s)) for s in scale):
        raise CropReadError(f"{url}: class {name!r}: voxel size must be positive and finite, "
                            f"got {scale!r}")
    if not all(math.isfinite(float(t)) for t in translation):
        raise CropReadError(f"{url}: class {name!r}: translation must be finite, got "
                            f"{translation!r}")
    # nm in float64 resolve a voxel only up to about 1e12 nm; any real volume lies far inside a
    # metre (1e9 nm), and an offset beyond it is a unit or a metadata error.
    if not all(abs(float(t)) <= MAX_TRANSLATION_NM for t in translation) or \
            not all(float(s) <= MAX_TRANSLATION_NM for s in scale):
        raise CropReadError(f"{url}: class {name!r}: translation {translation!r} or voxel size "
                            f"{scale!r} lies beyond 1 m (1e9 nm): a unit or metadata error")
    low, high = VOXEL_RANGE_NM
    if not all(low <= float(s) <= high for s in scale):
        units = sorted({str(a.get("unit")) for a in multiscale.get("axes", [])
                        if isinstance(a, Mapping) and a.get("unit") is not None})
        said = (f"the axes' unit {' and '.join(map(repr, units))}" if units
                else "no unit on the axes, so nm")
        raise CropReadError(
            f"{url}: class {name!r}: the scale of dataset {path!r} gives a voxel of "
            f"{', '.join(f'{float(s):g}' for s in scale)} nm (z, y, x; {said}), outside "
            f"{low:g}-{high:g} nm, the voxels of a volume that resolves membranes: is the "
            "scale in another unit than the axes say?")
    return tuple(float(s) for s in scale), tuple(float(t) for t in translation)


def _check_transform_list(url: str, name: str, where: str, transforms) -> None:
    """A list of coordinate transformations as OME-NGFF allows it: scale, translation or
    identity, at most one scale and at most one translation, the scale first. Anything else (an
    affine, a rotation, a scale given by the path of a binary array, two scales) would be
    ignored or misread: the crop's voxels would be placed and sized wrong, silently."""
    kinds = [t.get("type") for t in transforms]
    for t, kind in zip(transforms, kinds):
        if kind not in _TRANSFORM_TYPES:
            raise CropReadError(f"{url}: class {name!r}: {where} lists a coordinate transformation "
                                f"of type {kind!r}; sitegen reads scale, translation and identity "
                                "only (OME-NGFF 0.4 and 0.5), and would misplace the voxels")
        if kind in ("scale", "translation") and kind not in t and "path" in t:
            raise CropReadError(f"{url}: class {name!r}: {where} gives its {kind} by the path "
                                f"{t['path']!r} of a binary array; give the {kind} as its "
                                "numbers (sitegen does not read transforms from arrays)")
    for kind in ("scale", "translation"):
        if kinds.count(kind) > 1:
            raise CropReadError(f"{url}: class {name!r}: {where} lists {kinds.count(kind)} "
                                f"{kind} transformations; OME-NGFF allows one")
    if "scale" in kinds and "translation" in kinds and kinds.index("translation") < kinds.index("scale"):
        raise CropReadError(f"{url}: class {name!r}: {where} lists its translation before its "
                            "scale; OME-NGFF puts the scale first (the translation is in "
                            "physical units, after the scale)")


_ENCODING_FIELD = "cellmap.annotation.annotation_type.encoding"


def _encoding(attributes: Mapping[str, Any]) -> Mapping[str, int]:
    """The ``cellmap.annotation.annotation_type.encoding`` of an array ({} when absent).

    Raises ValueError naming the entry when a value is not a whole number."""
    try:
        encoding = attributes["cellmap"]["annotation"]["annotation_type"]["encoding"]
    except (KeyError, TypeError):
        return {}
    if not isinstance(encoding, Mapping):
        return {}
    out = {}
    for key, value in encoding.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value):
            raise ValueError(f"has {_ENCODING_FIELD}[{str(key)!r}] = {value!r}, not an integer")
        out[str(key)] = int(value)
    return out


def semantic_mask(data: np.ndarray, attributes: Mapping[str, Any]) -> np.ndarray:
    """Where a semantic class is present: the voxels holding its encoding's ``present`` value.

    CellMap arrays state their encoding (``absent``, ``present``, and ``unknown`` where part of
    the crop was not annotated); unknown voxels are not the class. Without an encoding, any
    non-zero value is taken as present. A value the encoding does not name (a mask written as
    0/255 under an encoding of present = 1) raises ValueError rather than reading as absent.
    """
    encoding = _encoding(attributes)
    if "present" in encoding:
        # A comparison per named value (two or three), then the unnamed values themselves.
        stray_voxels = ~np.isin(data, np.array(sorted(set(encoding.values()))))
        if stray_voxels.any():
            stray = np.unique(data[stray_voxels])
            shown = ", ".join(str(v) for v in stray[:5].tolist()) + (", ..." if stray.size > 5 else "")
            raise ValueError(f"holds values {{{shown}}} that its encoding ({_ENCODING_FIELD}: "
                             + ", ".join(f"{k}={v}" for k, v in encoding.items())
                             + ") does not name")
        return data == encoding["present"]
    mask = data != 0
    for special in ("absent", "unknown"):
        if special in encoding:
            mask &= data != encoding[special]
    return mask


def instance_ids(data: np.ndarray, attributes: Mapping[str, Any]) -> np.ndarray:
    """Instance ids with the encoding's ``absent`` and ``unknown`` values both mapped to 0."""
    encoding = _encoding(attributes)
    special = [encoding[k] for k in ("absent", "unknown") if k in encoding and encoding[k] != 0]
    if not special:
        return data
    data = data.copy()
    data[np.isin(data, special)] = 0
    return data


def _geometry(url: str, name: str, attrs: Mapping[str, Any], scale_path: str):
    """(voxel size, translation, NGFF version) of level ``scale_path`` from a class's attributes.

    Attributes that hold the metadata twice, as NGFF 0.4 (``multiscales``) and as 0.5
    (``ome.multiscales``, a converter's output that kept the old copy), are read only where the
    two give the same geometry: which one is stale cannot be told, and reading either silently
    could place or scale the crop wrongly.
    """
    ome = attrs.get("ome")
    if "multiscales" in attrs and isinstance(ome, Mapping) and "multiscales" in ome:
        copies = {}
        for key, only in (("ome.multiscales", {"ome": ome}),
                          ("multiscales", {"multiscales": attrs["multiscales"]})):
            try:
                copies[key] = _one_geometry(url, name, only, scale_path)
            except CropReadError as exc:
                raise CropReadError(f"{exc} (in {key!r}: the attributes hold both "
                                    "'ome.multiscales' and 'multiscales')") from None
        (v5, t5, n5), (v4, t4, n4) = copies["ome.multiscales"], copies["multiscales"]
        if not (np.allclose(v5, v4, rtol=1e-9, atol=0) and np.allclose(t5, t4, rtol=0, atol=1e-6)):
            raise CropReadError(
                f"{url}: class {name!r}: the attributes hold two multiscales metadata that "
                f"disagree on level {scale_path!r}: 'ome.multiscales' (NGFF {n5}) gives voxel "
                f"{_nm(v5)} nm at {_nm(t5)} nm, 'multiscales' (NGFF {n4}) gives voxel {_nm(v4)} "
                f"nm at {_nm(t4)} nm; remove the stale one")
        return copies["ome.multiscales"]
    return _one_geometry(url, name, attrs, scale_path)


def _nm(values) -> str:
    return "(" + ", ".join(f"{v:g}" for v in values) + ")"


def _one_geometry(url: str, name: str, attrs: Mapping[str, Any], scale_path: str):
    found = _multiscales(attrs)
    if found is None:
        raise CropReadError(f"{url}: class {name!r} has no multiscales metadata "
                            "(neither 'multiscales' nor 'ome.multiscales' in its attributes)")
    if isinstance(found[0], list) and not found[0]:
        key = "ome.multiscales" if isinstance(attrs.get("ome"), Mapping) else "multiscales"
        raise CropReadError(f"{url}: class {name!r} has no multiscales metadata (its {key!r} "
                            "is an empty list)")
    multiscales, version = found
    multiscale = _objects(url, name, "multiscales", multiscales)[0]
    axes = [a.get("name") if isinstance(a, Mapping) else a for a in multiscale.get("axes", [])]
    if axes and [str(a).lower() for a in axes] != ["z", "y", "x"]:
        raise CropReadError(f"{url}: class {name!r}: axes are {axes}, expected z, y, x (the "
                            "reader does not reorder axes: write the array transposed to z, y, "
                            "x, and list its axes in that order)")
    nm_per_unit = _nm_per_unit(url, name, multiscale.get("axes", []))
    datasets = {d.get("path"): d for d in _objects(url, name, "the multiscale's datasets",
                                                   multiscale.get("datasets"))}
    if scale_path not in datasets:
        # The level is the configuration's ([data] scale): say so, since every crop of the
        # catalog fails alike when it is mistyped.
        raise CropReadError(f"{url}: class {name!r}: no multiscales dataset {scale_path!r} "
                            f"(has {', '.join(map(str, datasets)) or 'none'}; the level read is "
                            "[data] scale)")
    voxel, translation = _transforms(url, name, datasets[scale_path], multiscale, nm_per_unit)
    return voxel, translation, version


#: The names of zarr's metadata documents (v3, then v2's).
_DOCUMENT_NAMES = ("zarr.json", ".zgroup", ".zarray", ".zattrs", ".zmetadata")


def _bad_document(url: str, node: str | None, exc: BaseException) -> str:
    """Where a local crop's metadata that is no JSON lies, for the message: `` in
    cell/s0/.zattrs``, the first of the node's documents (``None``: of the whole crop's) that
    does not parse; "" otherwise (another error, a remote crop, every document parses). zarr's
    JSONDecodeError gives the position in the text, not the file."""
    folder = local_path(url)
    if folder is None or not isinstance(exc, (ValueError, TypeError)):
        return ""
    if node is None:
        paths = sorted(p for p in folder.rglob("*") if p.name in _DOCUMENT_NAMES)
    else:
        paths = [folder / node / doc for doc in _DOCUMENT_NAMES]
    for path in paths:
        try:
            document = json.loads(path.read_bytes())
        except FileNotFoundError:
            continue
        except (OSError, ValueError):
            if path.is_file():
                return f" in {path.relative_to(folder).as_posix()}"
            continue
        where = path.relative_to(folder).as_posix()
        if not isinstance(document, dict):   # JSON, but a string or a number, not an object
            return f" in {where} (a JSON {_json_type(document)}, not an object)"
        if "attributes" in document and not isinstance(document["attributes"], dict):
            return (f" in {where} (its attributes are a JSON "
                    f"{_json_type(document['attributes'])}, not an object)")
    return ""


def _is_json_error(exc: BaseException) -> bool:
    """Whether zarr's error is a document that does not parse as JSON (its JSONDecodeError)."""
    return isinstance(exc, ValueError) and "JSON" in type(exc).__name__


#: How much of a document that is not JSON the message quotes.
QUOTED_CHARS = 40


def _not_json_hint(fs: Any, root: str, url: str, node: str,
                   options: Mapping[str, Any] | None = None) -> str:
    """For a remote crop whose metadata zarr could not parse as JSON: ask the server once more
    for the node's documents (through ``fs``, the crop group at ``root``; with ``fs`` None,
    ``root`` is the group's URL, opened with ``options``) and name the first
    that is not JSON by its URL, with how it begins (an HTML error page served with status 200,
    typically). This costs requests only on the error path. Where every document now parses
    (the server's answer changed) or none can be fetched again, the hint says only that one of
    them was not JSON."""
    generic = ("; one of its metadata documents is not JSON: the server may have answered with "
               "a page of its own, such as an error page")
    inside = "" if node == "." else f"/{node}"
    try:
        if fs is None:
            import fsspec

            fs, root = fsspec.core.url_to_fs(root, **(options or {}))
        paths = {f"{root.rstrip('/')}{inside}/{doc}": doc for doc in _DOCUMENT_NAMES}
        got = fs.cat(list(paths), on_error="return")
    except Exception:  # noqa: BLE001 - a hint must never replace the error it explains
        return generic
    for path, doc in paths.items():
        body = got.get(path)
        if not isinstance(body, (bytes, bytearray)):
            continue   # absent (v2 and v3 documents are all asked for) or not delivered
        try:
            json.loads(body)
        except ValueError:
            text = bytes(body[:QUOTED_CHARS]).decode("utf-8", "replace")
            more = "..." if len(body) > QUOTED_CHARS else ""
            begins = (f"it begins {text.rstrip() + more!r}" if text.strip()
                      else f"it is {len(body)} bytes of blank text")
            return (f"; {url.rstrip('/')}{inside}/{doc} is not JSON ({begins}): the server may "
                    "have answered with a page of its own, such as an error page")
    return generic


def _remote_not_json(group: Any, url: str, node: str, exc: BaseException) -> str:
    """:func:`_not_json_hint` for a class or array of an open remote crop group, asked with the
    options the group was opened with; "" for a local crop
    (:func:`_bad_document` names its file) or another error."""
    if local_path(url) is not None or not _is_json_error(exc):
        return ""
    # The store's own file system is asynchronous (zarr drives it from its event loop): a
    # synchronous one is opened on the crop's URL with the same options, timeouts included.
    fs = getattr(getattr(group, "store", None), "fs", None)
    options = {k: v for k, v in (getattr(fs, "storage_options", None) or {}).items()
               if k not in ("asynchronous", "loop")}
    return _not_json_hint(None, url, url, node, options)


def _json_type(value: Any) -> str:
    """JSON's name for the type of a parsed value (a Python list is a JSON array)."""
    return {str: "string", list: "array", bool: "boolean", type(None): "null"}.get(
        type(value), "number")


#: The warnings :func:`_reissue` has issued again: each once, as the warnings module's default
#: shows a warning once per place (its own registry is reset by every catch_warnings, which
#: :func:`read_multiscale` enters for each class it reads).
_REISSUED: set[tuple[str, str, str, int]] = set()


def _reissue(caught: warnings.WarningMessage) -> None:
    """Issue a recorded warning again as its own module would have: under that module's name
    (so that a filter by module, ``-W ignore::UserWarning:zarr``, applies) and once."""
    import sys

    key = (str(caught.message), caught.category.__name__, caught.filename, caught.lineno)
    if key in _REISSUED:
        return
    _REISSUED.add(key)
    module = next((name for name, mod in list(sys.modules.items())
                   if getattr(mod, "__file__", None) == caught.filename), None)
    warnings.warn_explicit(caught.message, caught.category, caught.filename, caught.lineno,
                           module=module)


def _members(group) -> str:
    """The crop group's members, for a message that says which class is missing."""
    try:
        return ", ".join(sorted(group.keys())) or "nothing that its store lists"
    except Exception:  # noqa: BLE001 - the listing only words the message
        return "no members its store can list"


def _level_hint(members: str) -> str:
    """Where the members say the source names a level of the CellMap layout other than the
    crop's folder (the dataset's container above it, one class's group below it), what the
    source should name instead; else ''."""
    names = [m.strip() for m in members.split(",")]
    if any(re.fullmatch(r"recon-\d+|labels|groundtruth|crop\d+|em", n) for n in names):
        return ("; this looks like a folder above the crop: a crop's source is its own folder, "
                "<dataset>.zarr/recon-1/labels/groundtruth/crop<N>, which holds one group per "
                "class (cell, ecs, ...)")
    if names and all(re.fullmatch(r"s\d+", n) for n in names):
        return ("; this looks like one class's group (its scale levels): a crop's source is "
                "the crop's folder above it, which holds one group per class")
    return ""


def _has_class(group, url: str, name: str) -> bool:
    """Whether the open crop group has the member ``name``. zarr answers by reading the
    member's metadata, so a class whose documents do not parse fails here, before
    :func:`read_multiscale`: it is named as that function names it (its file, for a local crop;
    its document's URL, for a remote one)."""
    try:
        return name in group
    except _UNREADABLE as exc:
        raise CropReadError(f"{url}: class {name!r}: cannot read its metadata"
                            f"{_bad_document(url, name, exc)} ({type(exc).__name__}: {exc})"
                            + _remote_not_json(group, url, name, exc)) from None


def read_multiscale(group, url: str, name: str, scale_path: str = "s0") -> _Level:
    """Read level ``scale_path`` of the multiscale class group ``name`` of an open crop group."""
    import zarr

    # zarr words what it cannot read as warnings (a class whose zarr.json names no node type
    # it knows): they are kept for the error, not printed around it as a library's traceback.
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        try:
            sub = group[name]
            attrs = sub.attrs.asdict()
            missing = False
        except KeyError:
            missing, members = True, _members(group)
        except _UNREADABLE as exc:
            notes = sorted({str(w.message) for w in said})
            raise CropReadError(f"{url}: class {name!r}: cannot read its metadata"
                                f"{_bad_document(url, name, exc)} ({type(exc).__name__}: {exc})"
                                + (f"; zarr says: {'; '.join(notes)}" if notes else "")
                                + _remote_not_json(group, url, name, exc)) from None
    if missing:
        folder = local_path(url)
        there = folder is not None and (folder / name).is_dir()
        notes = sorted({str(w.message) for w in said})
        raise CropReadError(
            f"{url}: " + (f"class {name!r}: its folder is there, but zarr reads no group from "
                          "its metadata" if there else f"no {name!r} array in this crop")
            + f" (the crop has {members})" + _level_hint(members)
            + (f"; zarr says: {'; '.join(notes)}" if notes else ""))
    for w in said:   # a read that went through keeps its warnings, as zarr issued them
        _reissue(w)
    if not isinstance(sub, zarr.Group):
        raise CropReadError(f"{url}: {name!r} is an array, expected a multiscale group")
    try:
        voxel, translation, version = _geometry(url, name, attrs, scale_path)
    except (ValueError, TypeError, AttributeError, KeyError) as exc:
        # Metadata of the wrong shape (a string where a list belongs, a scale that is no
        # number): one error naming the class, not a crash inside the parsing.
        raise CropReadError(f"{url}: class {name!r}: malformed multiscales metadata "
                            f"({type(exc).__name__}: {exc})") from None
    try:
        array = sub[scale_path]
    except KeyError:
        raise CropReadError(f"{url}: class {name!r}: array {scale_path!r} is listed in the "
                            "metadata but missing") from None
    except _UNREADABLE as exc:
        raise CropReadError(f"{url}: class {name!r}: cannot read the metadata of array "
                            f"{scale_path!r}{_bad_document(url, f'{name}/{scale_path}', exc)} "
                            f"({type(exc).__name__}: {exc})"
                            + _remote_not_json(group, url, f"{name}/{scale_path}", exc)) from None
    chunks = tuple(getattr(array, "chunks", None) or ())
    if any(not isinstance(c, (int, np.integer)) or c <= 0 for c in chunks):
        # zarr opens such an array and then divides by its chunk edge.
        raise CropReadError(f"{url}: class {name!r}: array {scale_path!r}: its metadata gives "
                            f"chunks {chunks}; every chunk edge must be a whole number of voxels "
                            "above 0")
    try:
        data = np.asarray(array[...])
    except MemoryError:
        raise CropReadError(f"{url}: class {name!r}: array {scale_path!r} of shape "
                            f"{tuple(array.shape)} ({array.nbytes / 2**30:.1f} GiB) does not fit "
                            "in memory") from None
    except TimeoutError:
        raise CropReadError(f"{url}: class {name!r}: cannot read array {scale_path!r}: the "
                            "server sent nothing for longer than the read timeout ([data] "
                            "read_timeout_s)") from None
    except Exception as exc:  # a codec, a truncated chunk or the network: all mean "unreadable"
        # A chunk that decodes to another number of bytes than its metadata's chunk shape and
        # dtype hold: the metadata was edited, or belongs to other data.
        sizes = (f": a chunk does not decode to the {' x '.join(map(str, chunks))} voxels of "
                 f"{array.dtype} ({array.dtype.itemsize} byte(s) each) that the array's metadata "
                 "gives, so its dtype or chunks do not describe its data"
                 if isinstance(exc, ValueError) and "reshape" in str(exc) else "")
        raise CropReadError(f"{url}: class {name!r}: cannot read array {scale_path!r}"
                            f"{_unreadable_chunk(array)}{sizes} ({type(exc).__name__}: "
                            f"{exc})") from None
    if data.ndim != 3:
        raise CropReadError(f"{url}: class {name!r}: array is {data.ndim}-D, expected 3-D (z, y, x)")
    if not (np.issubdtype(data.dtype, np.integer) or data.dtype == bool):
        # The hint follows the class: the cells are instance ids, every other class a mask.
        hint = ("write the instance ids as an integer type, e.g. uint32" if name == "cell" else
                "write the mask as an integer type, e.g. uint8, or as boolean")
        raise CropReadError(f"{url}: class {name!r}: array {scale_path!r} holds {data.dtype}, "
                            f"expected integer labels ({hint})")
    folder = _chunk_folder(url, name, scale_path, array)
    if folder is not None:
        raise CropReadError(f"{url}: class {name!r}: cannot read array {scale_path!r}{folder}")
    array_attrs = array.attrs.asdict()
    notes: tuple[str, ...] = ()
    if scale_path == "s0":
        note = _check_counts(url, name, scale_path, data, array_attrs, array)
        if note is None and _stated_absent(array_attrs) is _NO_COUNTS:
            note = _left_out_chunks(url, name, scale_path, array)
        notes = (note,) if note else ()
    return _Level(data, voxel, translation, version, array_attrs, notes)


def _chunk_folder(url: str, name: str, scale_path: str, array) -> str | None:
    """Where a local array has a folder in place of a chunk file (a copy gone wrong), as
    ``" at chunk (0, 0, 0), voxels ...: its chunk '0.0.0' is a folder, not a file"``; else None.

    zarr reads such a chunk as missing, that is as the fill value, so the crop would be read
    with a hole in it: reported as the missing chunk's count mismatch, or (without counts) as a
    chunk left out on purpose. Looked for only where some chunk has no file, which is rare.
    """
    root = local_path(url)
    if root is None:
        return None
    try:
        if int(array.nchunks_initialized) >= int(array.nchunks):
            return None
        shape, chunks = tuple(array.shape), tuple(array.chunks)
        grid = tuple(-(-n // c) for n, c in zip(shape, chunks))
        if int(np.prod(grid)) > _CHUNKS_TO_SEARCH:
            return None
        for index in np.ndindex(*grid):
            key = array.metadata.encode_chunk_key(index)
            if (root / name / scale_path / key).is_dir():
                box = [(i * c, min((i + 1) * c, n) - 1) for i, c, n in zip(index, chunks, shape)]
                ranges = ", ".join(f"{axis} {lo}-{hi}" for axis, (lo, hi) in zip("zyx", box))
                return (f" at chunk {tuple(int(i) for i in index)}, voxels {ranges}: its chunk "
                        f"{key!r} is a folder, not a file")
    except Exception:  # noqa: BLE001 - an array that cannot say its chunks: nothing to add
        return None
    return None


#: The most chunks read one by one to find the one that cannot be read (the failure's path only).
_CHUNKS_TO_SEARCH = 4096


def _unreadable_chunk(array) -> str:
    """Where an array that failed to read fails: its first chunk that cannot be read, as
    ``" at chunk (0, 1, 0), voxels z 0-63, y 64-127, x 0-63"``, so that one file can be fetched
    or written again; "" where every chunk reads alone or there are too many to try."""
    try:
        shape, chunks = tuple(array.shape), tuple(array.chunks)
        grid = tuple(-(-n // c) for n, c in zip(shape, chunks))
        if len(shape) != 3 or int(np.prod(grid)) > _CHUNKS_TO_SEARCH:
            return ""
        for index in np.ndindex(*grid):
            box = tuple(slice(i * c, min((i + 1) * c, n)) for i, c, n in zip(index, chunks, shape))
            try:
                array[box]
            except Exception:  # noqa: BLE001 - the one being looked for
                ranges = ", ".join(f"{axis} {b.start}-{b.stop - 1}" for axis, b in zip("zyx", box))
                return f" at chunk {tuple(int(i) for i in index)}, voxels {ranges}"
    except Exception:  # noqa: BLE001 - an array that cannot say its chunks: nothing to add
        return ""
    return ""


def _every_chunk_on_disk(url: str, array) -> bool:
    """Whether a local array has a file for each of its chunks (so that no voxel read as the
    fill value came from a chunk that is missing). False for a remote one, whose listing (where
    a server gives one) need not match what it then delivers, and when the store cannot say."""
    if local_path(url) is None:
        return False
    try:
        return int(array.nchunks_initialized) == int(array.nchunks)
    except Exception:  # noqa: BLE001 - a store that cannot list: not known to be complete
        return False


#: What :func:`_stated_absent` returns for an array that states no count of absent voxels.
_NO_COUNTS = object()


def _stated_absent(attributes: Mapping[str, Any]) -> Any:
    """The array's ``cellmap.annotation.complement_counts['absent']`` as written, or
    :data:`_NO_COUNTS` where it states none."""
    try:
        return attributes["cellmap"]["annotation"]["complement_counts"]["absent"]
    except (KeyError, TypeError):
        return _NO_COUNTS


def _left_out_chunks(url: str, name: str, scale_path: str, array) -> str | None:
    """A note for a local array without ``complement_counts`` that has no file for some chunks.

    A writer may leave out a chunk that holds only the fill value (zarr 3 does so by default),
    and a chunk file lost in a copy reads the same: without the counts the two cannot be told
    apart, so the read goes on, and the build's log says how many chunks were read so. A
    remote array cannot be counted (its listing, where a server gives one, is not its delivery).
    """
    if local_path(url) is None:
        return None
    try:
        present, total = int(array.nchunks_initialized), int(array.nchunks)
    except Exception:  # noqa: BLE001 - a store that cannot list: nothing to say
        return None
    if present >= total:
        return None
    fill = array.fill_value
    fill = fill.item() if hasattr(fill, "item") else fill   # numpy's scalar, written as a number
    return (f"class {name!r}: {total - present} of {total} chunks of array {scale_path!r} have "
            f"no file and read as the fill value ({fill!r}): a writer may leave out "
            "chunks that hold nothing else, but a lost chunk reads the same, and the array "
            "states no cellmap.annotation.complement_counts to tell the two apart")


def _check_counts(url: str, name: str, scale_path: str, data: np.ndarray,
                  attributes: Mapping[str, Any], array=None) -> str | None:
    """The voxels read against the array's own ``cellmap.annotation.complement_counts``.

    A chunk that a server does not deliver (404) reads as the fill value, which zarr cannot tell
    from a chunk never written: the crop would be analysed with part of a cell or of the ECS
    missing, silently. CellMap arrays state how many of their voxels are ``absent``; where they
    do, the count read must match. Checked at s0 only, whose counts are surely its own.

    A local array with a file for every chunk cannot have lost one: there a mismatch means the
    count is stale (the labels were edited, and the attribute was not), and the array is read as
    it is, with a note (returned) for the build's log.
    """
    stated = _stated_absent(attributes)
    if stated is _NO_COUNTS:
        return None
    try:
        expected = int(stated)
        # 1.5 is no count (int() cut it to 1, and the mismatch then named "1"); nor is True.
        if isinstance(stated, bool) or (isinstance(stated, float) and not stated.is_integer()):
            raise ValueError(stated)
    except (TypeError, ValueError):
        # Stated but unreadable: the check that catches a missing chunk cannot run, and a crop
        # read without it could silently lack part of a cell.
        raise CropReadError(f"{url}: class {name!r}: array {scale_path!r} has "
                            f"cellmap.annotation.complement_counts['absent'] = {stated!r}, not a "
                            "count") from None
    try:
        absent_value = _encoding(attributes).get("absent", 0)
    except ValueError as exc:
        raise CropReadError(f"{url}: class {name!r}: array {scale_path!r} {exc}") from None
    found = int(np.count_nonzero(data == absent_value))
    if found == expected:
        return None
    told = (f"class {name!r}: array {scale_path!r} reads {found} absent voxels (value "
            f"{absent_value}), its metadata's complement_counts says {expected}")
    if array is not None and _every_chunk_on_disk(url, array):
        return (f"{told}; every chunk is on disk, so the count is stale (labels edited without "
                "updating cellmap.annotation.complement_counts): read as it is")
    where = ("a chunk the server did not deliver reads as absent" if local_path(url) is None
             else "a chunk file that is missing reads as absent")
    raise CropReadError(
        f"{url}: {told}: part of the array is missing or unreadable ({where}), or the labels "
        "were edited without updating cellmap.annotation.complement_counts")


def open_crop(
    url: str | Path,
    *,
    ecs_classes: Sequence[str] = ("ecs",),
    scale: str = "s0",
    storage_options: Mapping[str, Any] | None = None,
    timeout_s: float = 60.0,
) -> Crop:
    """Read a CellMap crop's ``cell`` instance labels and its ECS mask.

    Parameters
    ----------
    url : str or path
        The crop group: a local path, ``file://``, ``http(s)://`` or ``s3://`` URL ending in
        ``.../labels/groundtruth/crop<N>``. S3 is read anonymously (public bucket).
    ecs_classes : sequence of str
        Label classes whose union is the ECS (default ``("ecs",)``; the study used
        ``("ecs", "bm")``). Classes the crop lacks are skipped; a crop with none is an error.
    scale : str
        Multiscale level to read (``s0`` = native).
    storage_options : mapping, optional
        Passed to fsspec for remote URLs (e.g. an ``endpoint_url`` for an S3-compatible server).
    timeout_s : float
        How long a remote read may wait for the server (connection, or the next bytes).

    Raises
    ------
    CropReadError
        Naming the URL and what is wrong: no such crop, no ``cell`` or ECS array, no multiscales
        metadata, cell and ECS arrays whose shapes, voxel sizes or offsets disagree, an empty
        cell array.
    """
    url = str(url)
    if not ecs_classes:
        raise CropReadError(f"{url}: ecs_classes is empty: name at least one ECS label class")
    try:
        return _read_crop(url, ecs_classes, scale, storage_options, timeout_s)
    except CropReadError:
        raise
    except _UNREADABLE as exc:
        # Metadata that is no JSON (an HTML error page served with status 200), a server error
        # on a metadata file, a local file that cannot be read: the crop is unreadable, which is
        # bad input, not a bug.
        raise CropReadError(f"{url}: cannot read the crop's metadata"
                            f"{_bad_document(url, None, exc)} ({type(exc).__name__}: {exc})"
                            ) from None


def _unreadable_errors() -> tuple[type[BaseException], ...]:
    # TypeError: zarr's answer to a document that is JSON but not an object ("hello" as a
    # .zattrs: "Expected dict with string keys"), which the readers meet only in metadata.
    errors: list[type[BaseException]] = [ValueError, OSError, TypeError]
    try:
        import aiohttp

        errors.append(aiohttp.ClientError)
    except ImportError:  # only the HTTP and S3 readers bring it
        pass
    return tuple(errors)


_UNREADABLE = _unreadable_errors()


def _read_crop(url: str, ecs_classes: Sequence[str], scale: str,
               storage_options: Mapping[str, Any] | None, timeout_s: float) -> Crop:
    _refuse_special_files(url, ["cell", *ecs_classes], scale)
    group = _open_root(url, storage_options, timeout_s)
    cell = read_multiscale(group, url, "cell", scale)
    if not np.issubdtype(cell.data.dtype, np.integer):
        raise CropReadError(f"{url}: 'cell' holds {cell.data.dtype}, expected integer instance ids")

    # Asked one by one, not listed: an HTTP server or object store that serves files but does
    # not list folders (most do not) answers a member's own metadata, and a listing there is
    # empty. A member that is an array, not a multiscale group, is then named as such below.
    present = [c for c in ecs_classes if _has_class(group, url, c)]
    if not present:
        raise CropReadError(
            f"{url}: no ECS array in this crop (looked for {', '.join(map(repr, ecs_classes))}; "
            f"the crop has {_members(group)})"
        )
    notes = list(cell.notes)
    # A class the study counts as ECS that this read leaves out changes the ECS, and with it the
    # chosen cell and its patch: said, not assumed (checked by name, as above).
    for name in STUDY_ECS_CLASSES:
        if name not in ecs_classes and _has_class(group, url, name):
            notes.append(f"the crop has class {name!r}, which the ECS classes asked for "
                         f"({', '.join(map(repr, ecs_classes))}) leave out of the ECS; the "
                         "study counted it as ECS (ecs_classes = ["
                         + ", ".join(f'"{c}"' for c in STUDY_ECS_CLASSES) + "])")
    ecs = np.zeros(cell.data.shape, dtype=bool)
    class_attrs = {"cell": cell.attributes}
    for name in present:
        level = read_multiscale(group, url, name, scale)
        if level.data.shape != cell.data.shape:
            raise CropReadError(f"{url}: shapes disagree: 'cell' is {cell.data.shape}, "
                                f"{name!r} is {level.data.shape}")
        if not np.allclose(level.voxel_size_nm, cell.voxel_size_nm, rtol=1e-9, atol=0):
            raise CropReadError(f"{url}: voxel sizes disagree: 'cell' is {cell.voxel_size_nm} nm, "
                                f"{name!r} is {level.voxel_size_nm} nm")
        if not np.allclose(level.translation_nm, cell.translation_nm, rtol=0, atol=1e-6):
            raise CropReadError(f"{url}: offsets disagree: 'cell' is at {cell.translation_nm} nm, "
                                f"{name!r} at {level.translation_nm} nm")
        try:
            ecs |= semantic_mask(level.data, level.attributes)
        except ValueError as exc:
            raise CropReadError(f"{url}: class {name!r}: array {scale!r} {exc}") from None
        class_attrs[name] = level.attributes
        notes.extend(level.notes)
    try:
        cells = instance_ids(cell.data, cell.attributes)
    except ValueError as exc:
        raise CropReadError(f"{url}: class 'cell': array {scale!r} {exc}") from None
    if not np.any(cells):
        raise CropReadError(f"{url}: the 'cell' array is empty (no voxel belongs to a cell)")

    offset = tuple(t - v / 2 for t, v in zip(cell.translation_nm, cell.voxel_size_nm))
    metadata = {
        "zarr_format": int(group.metadata.zarr_format),
        "ngff_version": cell.ngff_version,
        "ecs_classes": tuple(present),
        "scale": scale,
        "attributes": group.attrs.asdict(),
        "class_attributes": class_attrs,
        "notes": tuple(notes),
    }
    name = url.rstrip("/").rsplit("/", 1)[-1]
    return Crop(
        url=url,
        name=name,
        cells=cells,
        ecs=ecs,
        voxel_size_nm=cell.voxel_size_nm,
        offset_nm=offset,  # type: ignore[arg-type]
        translation_nm=cell.translation_nm,
        metadata=metadata,
    )
