"""``sitegen build``: the whole build, in order, in one function (:func:`build`).

1. **Catalog.** Every row is validated before any work starts, so a typo fails in a second, not
   after an hour of analysis.
2. **Analysis** of the crops whose stored results are stale. A crop is fresh when the manifest's
   entry for it has the same *fingerprint* (source identity, ECS classes and scale read, analysis
   parameters, analysis code) as now, its row and arrays are in the store, and its data are
   those it was analysed from (a local crop's files, a remote crop's metadata documents); how
   each of these is judged is :mod:`sitegen.freshness`. Its wider-suite rows have a fingerprint
   of their own (the same source, ``[suite]``, the surface's Gaussian and the suite's code):
   when only that one differs, the crop is read again and the suite alone is run, which is most
   of a crop's time. Each stale crop is
   located (a phantom recipe is generated into the phantom cache on first use), read through
   :func:`sitegen.io.open_crop` (the same reader for phantoms and for the bucket), analysed by
   :func:`sitegen.analysis.analyze_crop`, and written to the store: arrays first, then its row,
   then its manifest entry, each write atomic (:mod:`sitegen.recording`). An interrupted build
   therefore leaves every crop either complete or stale, never half-recorded. A crop that fails
   is reported with its name and reason and skipped; the others go on. Crops are analysed one after the other, in local
   processes (``workers``), or on a Dask cluster (``scheduler``, the address of a
   ``dask.distributed`` scheduler): only the analysis runs remotely; every result comes back to
   this process, which alone writes the store, so the store's atomicity does not depend on the
   cluster.
3. **Measurement figures** of the pipeline itself (noise floor of |H|, thin-feature bias,
   effective protrusion scale), kept in the manifest with what they were measured with, and
   measured again when the parameters, the analysis code or the phantom generator change.
4. **Aggregation**: the per-crop rows, put in the catalog's order (whatever order the crops
   finished in), become the tables (:func:`sitegen.stats.build_tables`), written back to the
   store.
5. **Rendering**: the site and the paper's generated files, from the store alone. They come last
   because every page may quote any table.

``--render-only`` skips steps 2 and 3: the store is taken as it is (a folder holding only a
per-crop CSV in the published schema is enough).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import shutil
import sys
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import pandas as pd

from .catalog import Catalog, CatalogEntry
from .config import Config
from .errors import CatalogError, ConfigError, SitegenError, StoreError
from .io import Crop, data_record, open_crop
from .remote import (REMOTE_ERRORS, em_array, is_remote, metadata_record, server_of,
                     unreachable_servers)
from . import freshness, recording
from .console import few, log
from .store import MANIFEST_FILE, PER_CROP_FILE, json_plain
from .stop import checkpoint

__all__ = ["build", "locate", "read_crop", "analyze_entry", "analyse_stale", "aggregate"]

#: Catalog columns copied into each per-crop row (the published table carries them too).
ROW_LABELS = ("crop", "tissue", "prep", "region_group", "anatomy")


@dataclass(frozen=True)
class CropOutcome:
    """What happened to one crop in the analysis stage."""

    crop: str
    ok: bool
    message: str
    seconds: float = 0.0


def identical_results(per_crop, explained: Iterable[set[str]] = ()) -> list[str]:
    """Crops whose measured values are all the same, to the bit: the same data listed twice
    (a copy under another name, with its ids renumbered), which the tables would count as two
    crops. Compared over the row's real-valued columns, which no two crops of different data
    share; one line per set of such crops. A set within one of ``explained`` (crops the catalog
    already named as reading one source) is not said again."""
    columns = [c for c in per_crop.columns if per_crop[c].dtype.kind == "f"]
    if not columns or len(per_crop) < 2:
        return []
    same = per_crop[per_crop.duplicated(subset=columns, keep=False)]
    known = [set(s) for s in explained]
    out = []
    for _, group in same.groupby(columns, dropna=False, sort=False):
        crops = sorted(str(c) for c in group["crop"])
        if any(set(crops) <= s for s in known):
            continue
        out.append(f"crops {', '.join(crops)} have identical results (all {len(columns)} "
                   "measured values): the same data listed twice? The tables count them as "
                   f"{len(crops)} crops")
    return sorted(out)


def failure_reason(outcome: CropOutcome) -> str:
    """A failed crop's message without the leading parts that name the crop itself (its name,
    or the path or URL it was read from), so that crops failing for one reason read alike: a
    mistyped ``[data] scale`` fails every crop with "class 'cell': no multiscales dataset
    's9' ...", each after its own path."""
    reason = outcome.message
    while True:
        head, sep, rest = reason.partition(": ")
        if not sep or outcome.crop not in head or not rest:
            return reason
        reason = rest


def shared_failures(failed: Sequence[CropOutcome]) -> list[tuple[str, list[str]]]:
    """The reasons that two or more of ``failed`` share, with their crops, most crops first:
    what one fix (a configuration key, a server) would mend at once."""
    by_reason: dict[str, list[str]] = defaultdict(list)
    for outcome in failed:
        by_reason[failure_reason(outcome)].append(outcome.crop)
    return sorted(((r, c) for r, c in by_reason.items() if len(c) > 1),
                  key=lambda rc: (-len(rc[1]), rc[0]))


def _crops(n: int) -> str:
    """'1 crop', '2 crops'."""
    return f"{n} crop{'' if n == 1 else 's'}"


# ---------------------------------------------------------------------------------------------
# Locating and reading crops


def locate(config: Config, catalog: Catalog, entry: CatalogEntry) -> str:
    """Where ``entry``'s crop group is: a path or URL, generating a phantom first if needed."""
    if entry.is_phantom:
        from .phantoms import materialize

        return str(materialize(entry.source, config.path("phantom_cache"),
                               dataset=entry.dataset, crop=entry.crop))
    return catalog.resolve_source(entry)


def read_crop(config: Config, catalog: Catalog, entry: CatalogEntry) -> Crop:
    """Locate and read one catalog crop with the configured ECS classes and scale level."""
    from .errors import CropReadError

    def read() -> Crop:
        return open_crop(locate(config, catalog, entry), ecs_classes=config.data.ecs_classes,
                         scale=config.data.scale, timeout_s=config.data.read_timeout_s)

    try:
        try:
            crop = read()
        except CropReadError as exc:
            if not entry.is_phantom:
                raise
            # A phantom's cached copy is sitegen's own, made from its recipe: one damaged on
            # disk is made again, once, rather than failing every --force build of the crop.
            # One that reads as the generator wrote it (its s0, its 'ecs') is not damaged: the
            # settings ask for what it does not hold, and it is kept.
            cached = locate(config, catalog, entry)
            try:
                open_crop(cached)
            except CropReadError:
                pass
            else:
                raise CropReadError(
                    f"{exc}; the cached phantom reads as it was made, and is kept: a phantom "
                    "holds scale level s0 (and coarser) and the ECS class 'ecs' ([data] scale, "
                    "[data] ecs_classes)") from None
            shutil.rmtree(cached, ignore_errors=True)
            log(f"  {entry.crop}: its cached phantom could not be read ({exc}); made again")
            crop = read()
    except CropReadError as exc:
        # A relative path written from where the user stood, not from the catalog's folder,
        # reads as a missing crop: say where it was taken from (in words that name no crop,
        # so that several crops missing alike are one reason in the build's summary).
        # (A relative path is the one source resolve_source changes, but for a ~ it expands.)
        relative = (catalog.resolve_source(entry) != entry.source
                    and not entry.source.startswith("~"))
        if relative and "no such crop (the folder does not exist" in str(exc):
            raise CropReadError(f"{exc}; a relative source is taken from the catalog's folder, "
                                f"{catalog.path.parent}") from None
        raise
    cell_voxels = int(np.count_nonzero(crop.cells))
    overlap = int(np.count_nonzero(crop.ecs & (crop.cells != 0)))
    if cell_voxels and overlap > OVERLAP_REFUSE_FRACTION * cell_voxels:
        classes = ", ".join(repr(c) for c in config.data.ecs_classes)
        raise CropReadError(
            f"{crop.url}: the ECS ({classes}) covers {overlap} of the {cell_voxels} voxels "
            f"labelled as a cell ({overlap / cell_voxels:.0%}): with more than "
            f"{OVERLAP_REFUSE_FRACTION:.0%} of the cells also ECS the masks cannot say where a "
            "membrane is (an inverted ECS mask, or the wrong class?)")
    return crop


# ---------------------------------------------------------------------------------------------
# The analysis stage


@dataclass(frozen=True)
class AnalysedCrop:
    """One crop's analysis, ready to be written to the store (picklable, for worker processes)."""

    entry: CatalogEntry
    row: dict[str, Any]
    arrays: dict[str, np.ndarray]
    cells: dict[str, np.ndarray]
    meshes: dict[str, bytes]
    crop_meta: dict[str, Any]
    seconds: float
    #: The wider suite's rows; None when they were not run (the stored ones are fresh).
    suite: dict[str, dict[str, Any]] | None = dataclasses.field(default_factory=dict)
    #: The crop's data record (:func:`sitegen.io.data_record`, or for a remote crop
    #: :func:`sitegen.remote.metadata_record`), taken before it was read; None for a phantom (its
    #: generator is in the fingerprint) or a source that could not be looked at.
    data: dict[str, str] | None = None


#: A crop whose cell and ECS masks overlap on more than this share of its cell voxels is named
#: in the build's log: beyond a boundary slip of the annotation, the overlap decides what the
#: membrane faces, and Metric 8 (cells from their labels) and the suite (ECS first) read it
#: differently.
OVERLAP_WARN_FRACTION = 0.01
#: ... and one whose ECS covers more than this share of its cell voxels fails: such masks (an
#: ECS exported inverted, a class that is not the ECS) cannot say where a membrane is, and the
#: whole cell would read as ECS-facing.
OVERLAP_REFUSE_FRACTION = 0.5


def _em_array(catalog: Catalog, entry: CatalogEntry, config: Config) -> tuple[str | None, list[str]]:
    """The EM volume a crop of the CellMap bucket has beside it, for its Neuroglancer link
    (:func:`sitegen.remote.em_array`: ``recon-1/em/fibsem-uint16``, say, or ``""`` for none),
    with a note for the log where it could not be looked up; (None, []) for any other crop,
    whose link has no EM layer. A dataset's EM is not always 8-bit (SPEC section 4), and a link
    to an EM volume that is not there shows none."""
    from .render.neuroglancer import bucket_crop

    source = catalog.resolve_source(entry)
    if entry.is_phantom or bucket_crop(source) is None:
        return None, []
    try:
        return em_array(source, timeout_s=config.data.read_timeout_s), []
    except (*REMOTE_ERRORS, OSError) as exc:
        return None, [f"its dataset's EM volume could not be looked up ({type(exc).__name__}: "
                      f"{exc}); the Neuroglancer link names the 8-bit one"]


def analyze_entry(config: Config, catalog: Catalog, entry: CatalogEntry, *,
                  suite: bool = True) -> AnalysedCrop:
    """Read and analyse one crop; everything the store needs, nothing written yet.
    ``suite=False`` leaves the wider suite out (the store's rows of it are kept)."""
    from .analysis import analyze_crop
    from .analysis.suite import suite_rows

    start = time.perf_counter()
    # The data record is taken before the read, so that an edit made while the crop is read is
    # found by the next build; a file that cannot be looked at is left to the read, which names
    # what is wrong.
    data = None
    if not entry.is_phantom:
        source, classes = catalog.resolve_source(entry), freshness.data_classes(config)
        if is_remote(source):
            with contextlib.suppress(*REMOTE_ERRORS):
                data = metadata_record(source, classes, config.data.scale,
                                       timeout_s=config.data.read_timeout_s)
        else:
            with contextlib.suppress(OSError):
                data = data_record(source, classes, config.data.scale)
    crop = read_crop(config, catalog, entry)
    em = _em_array(catalog, entry, config)
    try:
        result = analyze_crop(crop.cells, crop.ecs, crop.voxel_size_nm, offset_nm=crop.offset_nm,
                              cell_id=entry.cell_id, params=config.analysis)
        suite_start = time.perf_counter()
        suite_out = suite_rows(crop.cells, crop.ecs, crop.voxel_size_nm, params=config.suite,
                               surface_sigma_vox=config.analysis.surface_sigma_vox) if suite else None
        suite_s = time.perf_counter() - suite_start
    except SitegenError as exc:
        raise type(exc)(f"{entry.crop}: {exc}{_cell_hint(entry, exc, crop, config)}") from None
    row: dict[str, Any] = {k: getattr(entry, k) for k in ROW_LABELS}
    row.update(result.stats)
    row["dataset"] = entry.dataset
    arrays = {
        "vertices": result.vertices_nm.astype(np.float32),
        "faces": result.faces.astype(np.int32),
        "curvature": result.curvature.astype(np.float32),
        "curvature_robust": result.curvature_robust.astype(np.float32),
        "protrusion": result.protrusion.astype(np.float32),
        "gap": result.gap.astype(np.float32),
        "patch": result.patch,
        "curvature_kept": result.curvature_kept,
        "deviation_kept": result.deviation_kept,
        "gap_kept": result.gap_kept,
        "ecs_facing": result.ecs_facing,
    }
    from .render.gallery import channel_meshes

    meshes = {f"{name}.glb": mesh.glb for name, mesh in channel_meshes(arrays, row).items()}
    neighbourhood = _cell_arrays(crop, config)
    crop_meta = {
        "url": crop.url,
        "shape": list(crop.shape),
        "voxel_size_nm": list(crop.voxel_size_nm),
        "offset_nm": list(crop.offset_nm),
        "translation_nm": list(crop.translation_nm),
        "zarr_format": crop.metadata.get("zarr_format"),
        "ngff_version": crop.metadata.get("ngff_version"),
        "ecs_classes_found": list(crop.metadata.get("ecs_classes", ())),
        "cell_id": int(result.cell_id),
        "cell_ids": [int(c) for c in np.unique(crop.cells) if c != 0],
        "cell_voxels": int(np.count_nonzero(crop.cells)),
        **({"cell_pieces": _pieces(crop.cells)} if result.stats.get("n_cells") == 1 else {}),
        "read_notes": list(crop.metadata.get("notes", ())) + em[1],
        **({"em_array": em[0]} if em[0] is not None else {}),
        "timings_s": {**{k: round(float(v), 4) for k, v in result.timings_s.items()},
                      **({"suite": round(suite_s, 4)} if suite else {})},
    }
    return AnalysedCrop(entry, row, arrays, neighbourhood, meshes, crop_meta,
                        time.perf_counter() - start, suite_out, data)


def _cell_hint(entry: CatalogEntry, exc: BaseException, crop: Crop | None = None,
               config: Config | None = None) -> str:
    """What a user can do about an error of the analysed cell: the catalog chose it, or can
    choose another (its ``cell_id`` column), unless the crop itself is too thin for any cell
    to be surfaced."""
    if not str(exc).startswith("cell "):
        return ""
    if crop is not None and config is not None and "too thin to surface" in str(exc):
        # A slab filling the crop across its thinnest axis, t voxels thick, smooths to at most
        # erf(t / (2 sqrt(2) sigma)) at its middle, and every cell of the crop lies inside such
        # a slab, so smooths to no more: below t = 2 sqrt(2) sigma erfinv(level) (2.02 voxels
        # for the study's sigma 1.5 and level 0.5) no cell of the crop can reach the level.
        from scipy.special import erfinv

        from .analysis.pipeline import _grid_words

        p = config.analysis
        grid = [max(v, p.working_voxel_nm) for v in crop.voxel_size_nm]
        thick = [math.ceil(n * v / g - 1e-9)
                 for n, v, g in zip(crop.shape, crop.voxel_size_nm, grid)]
        axis = int(np.argmin(thick))
        limit = 2 * math.sqrt(2) * p.surface_sigma_vox * float(erfinv(p.surface_level))
        if thick[axis] <= limit:
            return (f"; the crop itself is {crop.shape[axis] * crop.voxel_size_nm[axis]:g} nm "
                    f"thick along {'zyx'[axis]}, {thick[axis]:g} voxel(s) of the "
                    f"{_grid_words(grid, p)}, and no cell that thin can be surfaced: smoothed "
                    f"by [analysis] surface_sigma_vox = {p.surface_sigma_vox:g}, even a slab "
                    f"{limit:.2f} voxels thick stays under the level {p.surface_level:g}")
    if entry.cell_id is not None:
        return " (the cell the catalog's field 'cell_id' names)"
    return ("; the catalog's column 'cell_id' can name another cell of the crop to analyse "
            "(empty: the cell with the largest ECS interface)")


@dataclass(frozen=True)
class AnalysedSuite:
    """One crop's wider-suite rows alone, for a crop whose Metric 8 results in the store are
    fresh (only ``[suite]``, or code only the suite runs, changed)."""

    entry: CatalogEntry
    suite: dict[str, dict[str, Any]]
    seconds: float
    suite_s: float


def analyze_suite_entry(config: Config, catalog: Catalog, entry: CatalogEntry) -> AnalysedSuite:
    """Read one crop and compute its wider-suite rows; nothing written yet."""
    from .analysis.suite import suite_rows

    start = time.perf_counter()
    crop = read_crop(config, catalog, entry)
    suite_start = time.perf_counter()
    try:
        suite = suite_rows(crop.cells, crop.ecs, crop.voxel_size_nm, params=config.suite,
                           surface_sigma_vox=config.analysis.surface_sigma_vox)
    except SitegenError as exc:
        raise type(exc)(f"{entry.crop}: {exc}") from None
    now = time.perf_counter()
    return AnalysedSuite(entry, suite, now - start, now - suite_start)


#: Face budget of each neighbouring cell's mesh in the store (for Neuroglancer, not for measuring).
CELL_MESH_FACES = 3000


def _pieces(cells: np.ndarray) -> int:
    """How many separate pieces (face-connected) the cell voxels of ``cells`` make.

    The labels are counted in 16-bit integers where they fit (a crop is labelled at its native
    resolution: 256 MB at 512^3 against 512 MB in scipy's default int32), else in wider ones.
    """
    from scipy import ndimage

    mask = cells != 0
    for dtype in (np.uint16, np.int32):
        try:
            return int(ndimage.label(mask, output=np.empty(mask.shape, dtype)))
        except RuntimeError:   # "insufficient bit-depth": more pieces than the type counts
            continue
    return int(ndimage.label(mask, output=np.empty(mask.shape, np.int64)))


def _cell_arrays(crop: Crop, config: Config) -> dict[str, np.ndarray]:
    """Every cell's surface, decimated for display: ``vertices_<id>``, ``faces_<id>``."""
    from .analysis.cells import cell_surfaces
    from .render.glb import decimate

    out = {}
    for cid, (vertices, faces) in cell_surfaces(crop.cells, crop.voxel_size_nm,
                                                offset_nm=crop.offset_nm,
                                                params=config.analysis).items():
        vertices, faces, _ = decimate(vertices, faces, {}, max_faces=CELL_MESH_FACES)
        out[f"vertices_{cid}"] = vertices.astype(np.float32)
        out[f"faces_{cid}"] = faces.astype(np.int32)
    return out


def _die_with_parent(parent: int) -> None:
    """Worker initializer: on Linux, the kernel ends this worker when the build that started it
    dies (a kill -9 of the build left its workers computing, orphaned, for minutes)."""
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        try:
            PR_SET_PDEATHSIG = 1
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL))
        except (OSError, AttributeError):  # no prctl here: the worker ends with its queue
            pass
        # The parent may have died before the call: then this worker is already an orphan.
        if os.getppid() != parent:
            os._exit(1)
    # Ctrl-C reaches the whole process group: the build stops its workers itself (_stop_pool),
    # rather than every worker printing its own KeyboardInterrupt traceback.
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # And a SIGTERM ends the worker as by default, not by the build's own handler (inherited
    # on fork), which raises in the build's process to stop it in order.
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel a pool's queued crops and end its running workers at once (the build was
    interrupted: a crop half analysed is not kept, so there is nothing to wait for)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(Exception):
            process.terminate()


def crop_warnings(config: Config, stats: Mapping[str, Any], meta: Mapping[str, Any],
                  suite: Mapping[str, Any] | None) -> list[str]:
    """What a crop's analysis warns of, from what the store keeps of it: its per-crop row
    (``stats``), its manifest entry's ``crop`` record (``meta``: the notes of its reading, its
    cell voxels and pieces) and its wider-suite rows. One line each, without the crop's name.

    Computed from the record, not from the analysis run, so a build that finds the crop fresh
    says the same as the build that analysed it, and ``--strict`` fails on a crop's problem
    however the store was cached."""
    out = list(meta.get("read_notes", ()))
    overlap, cell_voxels = stats.get("ecs_cell_overlap_voxels"), meta.get("cell_voxels")
    if _number(overlap) and cell_voxels and overlap > OVERLAP_WARN_FRACTION * cell_voxels:
        out.append(f"{int(overlap)} voxels ({overlap / cell_voxels:.1%} of the cell voxels) are "
                   "labelled both as a cell and as ECS (ecs_cell_overlap_voxels); Metric 8 "
                   "surfaces each cell from its label while the wider suite counts those voxels "
                   "as ECS, so the two read them differently: check the crop's annotation")
    # One cell id in the whole crop, in several separate pieces: a 'cell' class written as
    # one id for every cell (a semantic mask), which Metric 8 would take for one cell
    # spanning the crop, with no gap to read. (One piece is a lone cell, as a phantom
    # ball: analysed as SPEC says, its gap n/a.)
    pieces = meta.get("cell_pieces", 0)
    if pieces > 1:
        out.append(f"its cell labels hold one id only ({_id_text(stats.get('cell_id'))}), in "
                   f"{pieces} separate pieces, so it is analysed as one cell with no gap g "
                   "(bd-clip 1): its 'cell' class may be a semantic mask (one id for every "
                   "cell) rather than instance labels (one id per cell), which Metric 8 needs")
    # A patch wholly within the curvature trim's band of the crop's faces (a small crop, or
    # a cell against a face) keeps no vertex for |H| and |d|: their columns are empty, and
    # the tables count the crop with them left out. Said here, not found later in a table.
    faces = stats.get("patch_faces")
    faces = int(faces) if _number(faces) else 0
    empty = [name for name, column in (("curvature", "n_curvature_kept"),
                                       ("protrusion", "n_deviation_kept"))
             if _number(stats.get(column)) and stats.get(column) == 0 and faces > 0]
    if empty:
        out.append(f"no vertex of its {faces} patch faces is kept for {' and '.join(empty)}: "
                   "the patch lies within the trim of the crop's faces (sigma_d, Methods "
                   "section 7), so those columns are empty")
    # The suite's per-cell measures (surface-to-volume, roughness, curvature shares) take only
    # the cells of at least [suite] min_cell_volume_nm3: where none of a crop's is that large,
    # they are n/a and its cell density 0, which the tables showed without a word.
    sa_v = (suite or {}).get("native_sa_v") or {}
    if sa_v.get("n_cells_total") and not sa_v.get("n_cells_passing"):
        out.append(f"none of its {sa_v['n_cells_total']} cells reaches the wider suite's "
                   f"[suite] min_cell_volume_nm3 = {config.suite.min_cell_volume_nm3:g} nm^3, "
                   "so its per-cell measures (surface-to-volume, roughness, curvature shares) "
                   "are n/a and its cell density 0")
    return out


def _number(value: Any) -> bool:
    """A stored count that is there (a missing one reads None or NaN from the table)."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not (
        isinstance(value, (float, np.floating)) and math.isnan(value))


def _id_text(value: Any) -> str:
    return str(int(value)) if _number(value) else str(value)


def _recorded_warnings(store, config: Config, crops: Sequence[str]) -> dict[str, list[str]]:
    """:func:`crop_warnings` of each of ``crops`` from its record in the store (those with a
    row and a manifest entry of this store; an imported row has no record to read)."""
    if not crops or not store.has_per_crop():
        return {}
    entries = store.read_manifest()["crops"]
    rows = store.read_per_crop().set_index("crop")
    out = {}
    for crop in crops:
        if crop not in rows.index or crop not in entries:
            continue
        stats = {k: (None if v is pd.NA else v) for k, v in rows.loc[crop].to_dict().items()}
        lines = crop_warnings(config, stats, entries[crop].get("crop") or {},
                              store.read_crop_suite(crop))
        if lines:
            out[crop] = lines
    return out


def _memory_suspects(config: Config) -> str:
    """What an out-of-memory crop's message points to: the [analysis] and [suite] keys set
    away from their defaults (a huge Gaussian allocates a huge padded volume), or, where every
    one is the default, the keys that make a crop's arrays larger."""
    from .analysis.params import Params
    from .analysis.suite import SuiteParams

    changed = [f"[{table}] {f.name} = {getattr(now, f.name)!r}"
               for table, now, default in (("analysis", config.analysis, Params()),
                                           ("suite", config.suite, SuiteParams()))
               for f in dataclasses.fields(now) if getattr(now, f.name) != getattr(default, f.name)]
    if changed:
        return "set away from the defaults: " + ", ".join(changed)
    return "a [data] scale or [analysis] bbox_pad_vox that makes its arrays larger"


#: What a crop's job runs: everything, or the part of it whose stored results are stale.
PARTS = ("all", "metric8", "suite")


def _analyze_job(args: tuple[Config, Catalog, CatalogEntry, str]
                 ) -> AnalysedCrop | AnalysedSuite | CropOutcome:
    """One crop's job: the whole analysis, Metric 8 alone or the wider suite alone (``PARTS``)."""
    config, catalog, entry, part = args
    start = time.perf_counter()
    try:
        if part == "suite":
            return analyze_suite_entry(config, catalog, entry)
        return analyze_entry(config, catalog, entry, suite=part == "all")
    except SitegenError as exc:
        return CropOutcome(entry.crop, False, str(exc), time.perf_counter() - start)
    except MemoryError as exc:
        return CropOutcome(entry.crop, False, f"out of memory ({str(exc) or 'an allocation failed'}): "
                           f"this crop, at these parameters ({_memory_suspects(config)}), "
                           "needs more memory than this machine has", time.perf_counter() - start)
    except Exception as exc:  # a bug met by one crop must not stop the others; it is reported
        return CropOutcome(entry.crop, False, f"unexpected {type(exc).__name__}: {exc} "
                           "(a sitegen bug: please report it with this crop)",
                           time.perf_counter() - start)


def analyse_stale(config: Config, catalog: Catalog, entries: Sequence[CatalogEntry], store, *,
                  workers: int = 1, force: bool = False, scheduler: str | None = None,
                  connect_timeout_s: float = 30.0) -> list[CropOutcome]:
    """Analyse the stale crops among ``entries`` and write each to the store as it finishes.

    ``workers`` > 1 runs them in that many local processes; ``scheduler`` (a Dask scheduler
    address, e.g. ``tcp://10.0.0.5:8786``) runs them on that cluster's workers instead, which must
    be able to import sitegen and read the crops' sources. Either way the results are written
    here, one crop at a time, as they arrive.
    """
    if scheduler and workers > 1:
        raise SitegenError("choose either --workers (local processes) or --scheduler (a Dask "
                           "cluster), not both")
    if scheduler:
        _check_scheduler_address(scheduler)
    versions = (freshness.code_version(), freshness.suite_code_version())
    manifest = store.read_manifest()
    rows = set(store.read_per_crop()["crop"]) if store.has_per_crop() else set()
    todo, outcomes = [], []
    valid: set[str] = set()  # forced crops whose stored results still match
    edited, unreadable, unseen, adopted = [], [], [], []
    unreached: dict[str, list[str]] = defaultdict(list)  # reason -> the remote crops it kept out
    why: dict[str, list[str]] = defaultdict(list)  # reason -> the stale crops it applies to
    looked = []
    rewritten = []   # crops whose source names the folder it named, written another way
    for entry in entries:
        fps = (freshness.crop_fingerprint(entry, config, versions[0]),
               freshness.suite_fingerprint(entry, config, versions[1]))
        if recording.same_folder_rewritten(store, catalog, config, entry, fps, versions, manifest):
            rewritten.append(entry.crop)
            manifest = store.read_manifest()
        looked.append((entry, fps, *freshness.stored_freshness(store, entry, fps, manifest, rows)))
    if rewritten:
        log(f"analysis: {len(rewritten)} crop(s) name the folder they named before, written "
            f"another way (relative or absolute, a path or a file:// URL): their results are "
            f"kept, and the new writing recorded: {few(rewritten)}")
    # Each crop with fresh results has its data compared with the record; a remote crop's look
    # waits on its server, so the looks run side by side.
    to_compare = [entry for entry, _, metric8, suite in looked if metric8 or suite]
    with ThreadPoolExecutor(max_workers=max(1, min(8, len(to_compare)))) as pool:
        data_looks = dict(zip((e.crop for e in to_compare), pool.map(
            lambda e: freshness.crop_data_changed(config, catalog, e, manifest["crops"][e.crop]),
            to_compare)))
    for entry, fps, metric8, suite in looked:
        if metric8 or suite:
            recorded = manifest["crops"][entry.crop]
            status, record, reason = data_looks[entry.crop]
            if status == freshness.DATA_UNSEEN:
                unseen.append((entry.crop, reason))
            elif status == freshness.DATA_UNREACHED:
                unreached[str(reason)].append(entry.crop)
            elif status != freshness.DATA_SAME:
                (edited if status == freshness.DATA_CHANGED else unreadable).append(entry.crop)
                metric8 = suite = False
            elif record is not None:
                # Same bytes, or a first record: the entry vouches for them from now on.
                if not isinstance(recorded.get("data"), dict):
                    adopted.append(entry.crop)
                store.update_manifest(crop=entry.crop, entry={**recorded, "data": record})
        if metric8 and suite and not force:
            outcomes.append(CropOutcome(entry.crop, True, "fresh"))
            continue
        if metric8 and suite:
            valid.add(entry.crop)
        # Only the stale part runs again: the suite is most of a crop's time.
        part = "all" if force or metric8 == suite else "suite" if metric8 else "metric8"
        todo.append((entry, fps, part))
        if not (metric8 and suite) and entry.crop not in (*edited, *unreadable):
            recorded = manifest.get("crops", {}).get(entry.crop)
            for reason in freshness.stale_reasons(config, entry, recorded, versions):
                why[reason].append(entry.crop)
    if edited:
        log(f"analysis: the data of {len(edited)} crop(s) changed in place since they were "
            f"analysed: {few(edited)}")
    if unreadable:
        log(f"analysis: {len(unreadable)} crop(s) have files that cannot be looked at, and are "
            f"read again: {few(unreadable)}")
    if unseen:
        by_reason: dict[str, list[str]] = {}
        for crop, reason in unseen:
            by_reason.setdefault(reason or "not seen", []).append(crop)
        log(f"warning: analysis: {len(unseen)} crop(s) are not where the catalog says; their "
            "results are kept, unverified: "
            + "; ".join(f"{few(crops)} ({reason})" for reason, crops in by_reason.items()))
    if unreached:
        n = sum(len(crops) for crops in unreached.values())
        log(f"warning: analysis: the metadata of {n} remote crop(s) could not be fetched to "
            f"compare with what was analysed; their results are kept, unverified: "
            + "; ".join(f"{few(crops)} ({reason})" for reason, crops in unreached.items()))
    if adopted:
        log(f"analysis: {len(adopted)} crop(s) were analysed before sitegen recorded their "
            f"data; their data as they are now are recorded: {few(adopted)}")
    asked = "" if len(entries) == len(catalog) else f" (of the {len(entries)} asked for)"
    alone = [f"{n} for {what} alone" for what, n in (
        ("Metric 8", sum(p == "metric8" for *_, p in todo)),
        ("the wider suite", sum(p == "suite" for *_, p in todo))) if n]
    alone_note = f"; {', '.join(alone)}" if alone else ""
    log(f"analysis: {len(todo)} stale crop(s), {len(entries) - len(todo)} fresh{asked}"
        f"{alone_note}")
    for reason, crops in why.items():
        log(f"  {reason}: {len(crops)} crop(s) ({few(crops)})")
    fresh = [o.crop for o in outcomes if o.message == "fresh"]
    kept = _recorded_warnings(store, config, fresh)
    if kept:
        # A fresh crop's problems are its data's, and stay until they are fixed: said again,
        # as when it was analysed, so a build that reuses the store warns as one that does not.
        log(f"analysis: {len(kept)} fresh crop(s) warned when they were analysed, "
            "and still do:")
        for crop, lines in kept.items():
            for line in lines:
                log(f"  {crop}: warning: {line}")
    if force:
        log("  --force: every asked-for crop is analysed again")
    fingerprints = {e.crop: fps for e, fps, _ in todo}
    parts = {e.crop: part for e, _, part in todo}
    # A server that cannot be reached from here fails its crops at once, in one look, rather
    # than each crop waiting out the read timeout again. (A Dask cluster's workers may reach a
    # server this machine does not: there the workers are left to try.)
    dead: dict[str, str] = {}    # crop -> its failure
    if not scheduler:
        sources = {e.crop: catalog.resolve_source(e) for e, _, _ in todo if not e.is_phantom}
        remote = {crop: url for crop, url in sources.items() if is_remote(url)}
        if remote:
            # A server that accepts the connection and never answers holds the build for the
            # read timeout (twice: a second crop is tried) without a word otherwise.
            servers = sorted({server_of(url) for url in remote.values()})
            log(f"analysis: asking {len(servers)} server(s) for their stale crops first "
                f"({few(servers)}); one that does not answer within [data] read_timeout_s = "
                f"{config.data.read_timeout_s:g} s is given up")
        unreachable = unreachable_servers(list(remote.values()), freshness.data_classes(config),
                                          config.data.scale, timeout_s=config.data.read_timeout_s)
        for server, (_, exc) in unreachable.items():
            crops = [c for c, url in remote.items() if server_of(url) == server]
            reason = (f"its server {server} could not be reached "
                      f"({freshness.unreached_reason(exc)}); none of the {len(crops)} stale "
                      "crop(s) it holds was read, and a later build tries them again")
            # The timeout is named where the wait ran out, not beside a refusal.
            waited = (f", [data] read_timeout_s = {config.data.read_timeout_s:g} s"
                      if freshness.timed_out(exc) else "")
            log(f"analysis: the server {server} could not be reached "
                f"({freshness.unreached_reason(exc)}{waited}); its {len(crops)} stale crop(s) "
                f"are not read: {few(crops)}")
            dead.update({c: f"{remote[c]}: {reason}" for c in crops})
    jobs = [(config, catalog, e, part) for e, _, part in todo if e.crop not in dead]

    def handle(result: AnalysedCrop | AnalysedSuite | CropOutcome, *, said: bool = False) -> None:
        """Store one crop's result, or take its failure (logged here unless ``said``)."""
        # An interruption a library swallowed during the crop's analysis (which may have failed
        # on it) stops the build here, before the crop is recorded either way.
        checkpoint()
        if isinstance(result, CropOutcome):
            outcomes.append(result)
            if not said:
                # (The line names the crop: a message that starts with its name drops it.)
                log(f"  {result.crop}: FAILED: {result.message.removeprefix(result.crop + ': ')}")
            if parts.get(result.crop) == "suite":
                # Its Metric 8 results are fresh and stay; only its stale suite rows go.
                recording.forget_suite(store, result.crop)
            else:
                recording.forget_failed(store, result.crop, manifest,
                                        still_valid=result.crop in valid)
            return
        crop = result.entry.crop
        try:
            if isinstance(result, AnalysedSuite):
                recording.record_suite(store, config, result, fingerprints[crop][1], versions[1])
            else:
                recording.record_crop(store, config, result, fingerprints[crop], versions,
                                      order=[e.crop for e in catalog])
        except (SitegenError, OSError) as exc:
            # OSError: the store's own writes (a full disk, a folder it may not write, a file
            # where the crop's folder should be) fail this crop, not the build.
            outcomes.append(CropOutcome(crop, False, str(exc), result.seconds))
            log(f"  {crop}: FAILED while storing: {exc}")
            if isinstance(exc, recording.NotSetAside):   # nothing new was written: nothing to undo
                if crop not in valid:
                    log(f"  {crop}: its earlier results no longer match its inputs but could "
                        "not be set aside either: they stay published, and check names them "
                        "stale, until a build can store the crop")
                return
            if isinstance(result, AnalysedSuite):
                recording.forget_suite(store, crop)
            else:
                recording.unrecord(store, crop, still_valid=crop in valid)
            return
        if isinstance(result, AnalysedSuite):
            outcomes.append(CropOutcome(crop, True, "analysed", result.seconds))
            log(f"  {crop}: wider suite only, its Metric 8 results are fresh "
                f"({result.seconds:.1f} s)")
        else:
            stats = result.row
            outcomes.append(CropOutcome(crop, True, "analysed", result.seconds))
            alone = ("; Metric 8 alone, its wider-suite rows are fresh" if result.suite is None
                     else "")
            log(f"  {crop}: cell {stats.get('cell_id')}, {stats.get('patch_faces')} patch "
                f"faces, bd-clip {stats.get('gap_bounded_frac', float('nan')):.3f}{alone} "
                f"({result.seconds:.1f} s)")
        # From the record, as a later build that finds the crop fresh says them
        # (_recorded_warnings), a part not run this time taken as stored.
        if isinstance(result, AnalysedSuite):
            lines = _recorded_warnings(store, config, [crop]).get(crop, [])
        else:
            lines = crop_warnings(config, result.row, result.crop_meta,
                                  result.suite if result.suite is not None
                                  else store.read_crop_suite(crop))
        for line in lines:
            log(f"  {crop}: warning: {line}")

    for crop, message in dead.items():   # each said above, with its server
        handle(CropOutcome(crop, False, message), said=True)
    if scheduler and jobs:
        _run_on_dask(scheduler, jobs, handle, connect_timeout_s)
    elif workers > 1 and len(jobs) > 1:
        # A worker that dies (killed for memory, say) breaks the whole pool: every crop still
        # queued fails with it. Those crops are run again, each in a process of its own, so
        # that only the one that kills its process fails.
        lost = []
        with ProcessPoolExecutor(max_workers=workers, initializer=_die_with_parent,
                                 initargs=(os.getpid(),)) as pool:
            futures = {pool.submit(_analyze_job, job): job for job in jobs}
            try:
                for future in as_completed(futures):
                    try:
                        result = future.result()
                    except BrokenProcessPool:
                        lost.append(futures[future])
                        continue
                    except Exception as exc:  # e.g. a result that could not be sent back
                        result = CropOutcome(futures[future][2].crop, False,
                                             f"its worker failed ({type(exc).__name__}: {exc})")
                    handle(result)
            except KeyboardInterrupt:
                _stop_pool(pool)
                raise
        if lost:
            log(f"analysis: a worker process died; {len(lost)} crop(s) it took down with it run "
                "again, one process each")
        for job in lost:
            with ProcessPoolExecutor(max_workers=1, initializer=_die_with_parent,
                                     initargs=(os.getpid(),)) as alone:
                try:
                    result = alone.submit(_analyze_job, job).result()
                except BrokenProcessPool as exc:  # this crop kills its process
                    result = CropOutcome(job[2].crop, False,
                                         f"its worker process died ({type(exc).__name__}: {exc})")
                except KeyboardInterrupt:   # as in the pool: its worker ignores SIGINT
                    _stop_pool(alone)
                    raise
            handle(result)
    else:
        for job in jobs:
            handle(_analyze_job(job))
    return outcomes


def _check_scheduler_address(address: str) -> None:
    """Refuse an address that names no scheduler (no port, say) before anything runs: given one,
    distributed's Client fails half-way through its start, and its clean-up then waits a minute
    and prints a traceback at exit."""
    try:
        from distributed.comm import parse_address, parse_host_port
    except ImportError as exc:  # pragma: no cover - distributed is a declared dependency
        raise SitegenError("--scheduler needs the 'distributed' package") from exc
    try:
        scheme, location = parse_address(address)
        if scheme != "inproc":
            parse_host_port(location)
    except ValueError as exc:
        raise SitegenError(f"--scheduler {address!r} is not a Dask scheduler's address ({exc}): "
                           "write it as tcp://HOST:PORT, e.g. tcp://10.0.0.5:8786") from None


def _refused(address: str, timeout_s: float) -> None:
    """Fail at once where nothing listens at a TCP scheduler's address: distributed's Client
    retries a refused connection until its timeout (30 s), and a Ctrl-C in that wait left it
    half-started, waiting another minute at exit and printing a traceback. A host that does
    not answer at all is left to the Client's own timeout."""
    import socket

    from distributed.comm import parse_address, parse_host_port

    scheme, location = parse_address(address)
    if scheme not in ("tcp", "tls"):
        return
    host, port = parse_host_port(location)
    try:
        socket.create_connection((host, port), timeout=min(timeout_s, 5.0)).close()
    except ConnectionRefusedError:
        raise SitegenError(f"cannot reach the Dask scheduler at {address}: nothing listens "
                           f"there (connection refused); start the scheduler, or check the "
                           "address") from None
    except OSError:
        return   # unreachable or slow: the Client's own timeout and message


def _run_on_dask(address: str, jobs: list, handle, connect_timeout_s: float) -> None:
    """Submit one task per crop to the Dask scheduler at ``address``; hand each result to
    ``handle`` as it completes. A task whose worker died fails only its own crop."""
    import uuid

    from distributed import Client   # present: _check_scheduler_address imported it first
    from distributed import as_completed as completed

    _refused(address, connect_timeout_s)
    try:
        client = Client(address, timeout=connect_timeout_s, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SitegenError(f"cannot reach the Dask scheduler at {address}: {exc}") from exc
    with client:
        n = len(client.scheduler_info().get("workers", {}))
        log(f"analysis on the Dask cluster at {address} ({n} worker(s))")
        run = uuid.uuid4().hex[:8]
        futures = {
            client.submit(_analyze_job, job, key=f"sitegen-analyse-{job[2].crop}-{run}",
                          pure=False): job[2].crop
            for job in jobs
        }
        for future in completed(list(futures), loop=client.loop):
            try:
                result = future.result()
            except Exception as exc:  # the worker died or the task could not run there
                result = CropOutcome(futures[future], False,
                                     f"its Dask task failed ({type(exc).__name__}: {exc})")
            future.release()
            handle(result)


def _measurements(config: Config, store) -> bool:
    """Keep the pipeline's own measured figures in the manifest, for the Methods page.

    They are measured on phantoms (:mod:`sitegen.analysis.calibration` for Metric 8,
    :mod:`sitegen.analysis.suite_calibration` for the wider suite), not on the catalog's crops,
    and are kept with what produced them: the ``[analysis]`` parameters, the analysis code and
    the phantom generator for Metric 8's; the suite's parameters
    (:func:`sitegen.freshness.suite_dict`) and code, and the generator, for the suite's. Each
    half is measured again when one of its inputs changed, the other kept. Returns whether either was (re)measured.
    """
    from .analysis.calibration import FIGURE_KEYS, measurement_figures
    from .analysis.suite_calibration import SUITE_FIGURE_KEYS, suite_figures
    from .phantoms.layout import generator_hash

    # As the manifest holds them (JSON: a tuple of scales reads back as a list).
    params = json.loads(json.dumps(freshness.params_dict(config)))
    suite = json.loads(json.dumps(freshness.suite_dict(config)))
    version, suite_version = freshness.code_version(), freshness.suite_code_version()
    # The figures are measured on phantoms: the generator's code is an input as well.
    phantoms = generator_hash()
    current = store.read_manifest().get("store", {}).get("measurements", {})
    kept = current.get("figures", {}) if isinstance(current.get("figures"), dict) else {}
    metric8_fresh = (current.get("params") == params and current.get("code_version") == version
                     and current.get("phantoms") == phantoms)
    suite_fresh = (current.get("suite") == suite
                   and current.get("suite_code_version") == suite_version
                   and current.get("phantoms") == phantoms
                   and SUITE_FIGURE_KEYS <= set(kept))
    if metric8_fresh and suite_fresh:
        return False
    # The fresh half's figures are kept; a key neither half gives (since renamed) is not.
    figures = {k: v for k, v in kept.items()
               if (k in SUITE_FIGURE_KEYS and suite_fresh)
               or (k in FIGURE_KEYS and metric8_fresh)}
    if not metric8_fresh:
        log("measuring the pipeline's noise floor, thin-feature bias and smoothing scale ...")
        with _measuring("Metric 8's figures", "[analysis]"):
            figures.update(measurement_figures(config.analysis))
    if not suite_fresh:
        log("measuring the suite's floors on a flat, a sinusoidal and a round membrane ...")
        with _measuring("the wider suite's floors", "[suite] and [analysis]"):
            figures.update(suite_figures(config.suite, config.analysis.surface_sigma_vox))
    store.update_manifest(key="measurements", entry={
        "params": params, "code_version": version, "phantoms": phantoms,
        "suite": suite, "suite_code_version": suite_version,
        "figures": json_plain(figures),
    })
    return True


@contextlib.contextmanager
def _measuring(what: str, sections: str):
    """A measurement on phantoms that fails (parameters that leave a phantom without a surface,
    an allocation past the machine's memory) is named as this step, with the settings it ran
    at, rather than as an error of a crop of the calibration phantoms ("cell 1 has no
    ECS-facing membrane") or a traceback."""
    try:
        yield
    except Exception as exc:  # noqa: BLE001 - reported as the step's failure, with its cause
        if not isinstance(exc, (SitegenError, ValueError, MemoryError)):
            raise SitegenError(f"measuring {what} on sitegen's phantoms met an unexpected "
                               f"{type(exc).__name__}: {exc} (a sitegen bug: please report it "
                               f"with this configuration's {sections} values)") from exc
        detail = "out of memory" if isinstance(exc, MemoryError) else str(exc)
        raise SitegenError(f"measuring {what} on sitegen's phantoms failed at this "
                           f"configuration's {sections} values, which the catalog's crops are "
                           f"analysed with too ({detail}); check those values") from None


def measure(config: Config) -> int:
    """Measure the pipeline's own figures into the store, without reading or analysing a crop.

    ``build`` does this after its analysis. A store whose per-crop values were imported (the
    study's published table) or that is rendered with ``--render-only`` gets its Methods figures
    (noise floor of |H|, thin-feature bias, effective protrusion scale) this way: they describe
    the method at the configured parameters, whoever measured the crops.
    """
    from .store import Store

    problem = config.results_problem()
    if problem is None and config.path("results") in (config.path("site"), config.path("paper")):
        problem = (f"{config.named('results')}: that is the site or the paper "
                   "folder, not a results store")
    if problem is None and not any((config.path("results") / name).is_file()
                                   for name in (PER_CROP_FILE, MANIFEST_FILE)):
        # The figures belong to a store's numbers: a mistyped --results (a missing folder, an
        # empty one, or any other folder) would otherwise get a manifest.json, silently.
        problem = (f"{config.named('results')}: no results store there; "
                   "`sitegen build` makes one, and `measure` adds its figures to a store that "
                   "is only rendered")
    if problem is not None:
        raise ConfigError(problem)
    store = Store(config.path("results"))
    with store.exclusive("build"):
        if _measurements(config, store):
            log(f"measurements: written to {store.manifest_path}")
        else:
            log(f"measurements: {store.manifest_path} already holds them for these parameters, "
                "this analysis code and these phantoms")
    return 0


# ---------------------------------------------------------------------------------------------
# Aggregation and rendering


def unfound_ecs_classes(config: Config, store, catalog: Catalog) -> list[str]:
    """A line for each configured ECS class that none of the catalog's analysed crops has.

    A class a crop lacks is no error (CellMap annotates ``bm`` only where there is basement
    membrane), so the read says nothing; but a class that no crop has at all is most likely a
    misspelt name ("BM" for "bm"), whose crops are then compared without it. Judged on the
    crops whose store record says which classes were found (an imported store records none).
    """
    crops = store.read_manifest().get("crops", {})
    listed = {e.crop for e in catalog}
    # (classes asked for, classes found) of each crop whose record says both: a crop read with
    # other [data] settings (a render-only build after an edit, which says so itself) was never
    # asked for the class, and says nothing of it.
    reads: list[tuple[set[str], set[str]]] = []
    for crop, record in crops.items():
        if crop not in listed:
            continue
        asked = (record.get("source") or {}).get("ecs_classes")
        found = (record.get("crop") or {}).get("ecs_classes_found")
        if isinstance(asked, list) and isinstance(found, list):
            reads.append((set(map(str, asked)), set(map(str, found))))
    lines = []
    for name in config.data.ecs_classes:
        asked_for = [found for asked, found in reads if name in asked]
        if asked_for and not any(name in found for found in asked_for):
            seen = set().union(*asked_for)
            lines.append(f"[data] ecs_classes names {name!r}, which none of the "
                         f"{len(asked_for)} analysed crops has (a misspelt class? the crops "
                         f"have {', '.join(map(repr, sorted(seen))) or 'none'})")
    return lines


def no_rows_problem(store, what: str) -> str | None:
    """Why a store whose per-crop table holds no row has nothing to render, or None.

    Such a store is what a build leaves when every crop failed (their earlier results set
    aside, the tables made to describe no crop): that build kept the site and the paper it had
    rendered, and ``what`` (the render asked for, 'the paper in paper/generated') would replace
    it with pages of no crop. A store with no per-crop table at all is another error
    (:func:`aggregate`'s, or the paper's own).
    """
    if not store.has_per_crop() or not store.read_per_crop().empty:
        return None
    aside = sorted(store.set_aside.crops_with_rows())
    why = (f" (set aside in {store.set_aside.root}: {few(aside)}, whose results no longer "
           "match their source, parameters or code)" if aside else "")
    return (f"{store.per_crop_path} holds no crop's results{why}, so there is nothing to "
            f"render; {what} keeps what it shows until a build that succeeds renders it again")


@dataclass(frozen=True)
class Aggregated:
    """What :func:`aggregate` leaves in the store's ``tables/``."""

    #: The tables of Metric 8, in their order (the wider suite's follow them in the store).
    names: tuple[str, ...]
    #: How many crops are in no region group.
    n_ungrouped: int
    #: False where the tables were already those of the store's rows and were kept.
    recomputed: bool


def statistics_version() -> str:
    """What the aggregate tables are computed with besides the store's rows: sitegen's version,
    a hash of its modules outside the analysis, the renderers and the phantoms (the statistics,
    the schema, the store), and the versions of the libraries they compute with."""
    from pathlib import Path

    import scipy

    from . import __version__
    from .freshness import _source_hash

    package = Path(__file__).resolve().parent
    modules = sorted(p.name for p in package.glob("*.py"))
    return (f"{__version__}+statistics.{_source_hash(*modules)} numpy {np.__version__} "
            f"pandas {pd.__version__} scipy {scipy.__version__}")


def aggregate(store) -> Aggregated:
    """Compute every table from the store's per-crop rows and write them back, unless the
    store's tables are already those of its rows, computed by this code.

    The wider suite's per-crop tables are collected first (:func:`collect_suite`), so that its
    statistics land in ``tables/`` in the same atomic set as Metric 8's. The tables record the
    files they were computed from (``tables/sources.json``, their SHA-256) and
    :func:`statistics_version`; where both match and every table is there, recomputing would
    write the same files, and the work (seconds, for the bootstrap intervals) is skipped.
    """
    from .schema import SUITE_SCOPES
    from .stats import TABLE_NAMES, _checked, build_tables

    if not store.has_per_crop():
        raise StoreError(f"{store.per_crop_path}: no per-crop table: nothing to aggregate "
                         "(run a build without --render-only first)")
    per_crop = store.read_per_crop()
    suite = collect_suite(store, per_crop)
    version = statistics_version()
    expected = set(TABLE_NAMES) | ({*(f"suite_stats_{s}" for s in SUITE_SCOPES), "consilience"}
                                   if suite else set())
    if (set(store.list_tables()) == expected and store.tables_computed_with(version)
            and not store.tables_out_of_date()):
        ungrouped = int((_checked(per_crop)["region_group"] == "").sum())
        return Aggregated(tuple(TABLE_NAMES), ungrouped, recomputed=False)
    tables = build_tables(per_crop)
    store.write_tables({**tables.as_mapping(), **suite_tables(suite, per_crop)},
                       computed_with=version)
    return Aggregated(tuple(tables.as_mapping()), tables.n_ungrouped, recomputed=True)


def collect_suite(store, per_crop: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """The wider suite's per-crop tables, brought up to date in ``suite/``.

    A crop's rows come from its ``crops/<crop>/suite.json`` (computed by this store) or, for a
    crop without one, from the rows already in ``suite/`` (imported, such as the study's
    published tables). Only crops of the per-crop table are kept, under its labels (which
    follow the catalog). ``suite/`` is rewritten whenever a crop has computed rows, and for a
    store of imported rows only when a crop or a label changes, so the shipped study store
    keeps its files as they were published.
    """
    from .schema import SUITE_COLUMNS

    labels = per_crop.set_index("crop")[["tissue", "prep", "region_group"]]
    computed = {crop: store.read_crop_suite(crop) for crop in per_crop["crop"]}
    tables: dict[str, pd.DataFrame] = {}
    changed = set(store.list_suite()) - set(SUITE_COLUMNS)
    for name in SUITE_COLUMNS:
        existing = store.read_suite(name)
        imported = {} if existing is None else {r["crop"]: r for r in existing.to_dict("records")}
        rows = []
        for crop in per_crop["crop"]:
            own = (computed.get(crop) or {}).get(name)
            if own is not None:
                row = {"crop": crop, **own}
                changed.add(name)
            elif crop in imported and computed.get(crop) is None:
                # Only a crop this store did not compute takes imported rows: one that has its
                # own (even none, after a failed suite) never falls back to rows of an earlier run.
                row = dict(imported[crop])
            else:
                continue
            for k in labels.columns:
                if k not in row or str(row[k]) != str(labels.at[crop, k]):
                    changed.add(name)
                row[k] = labels.at[crop, k]
            rows.append(row)
        if existing is not None and len(rows) != len(existing):
            changed.add(name)
        if rows:
            frame = pd.DataFrame(rows)
            order = [c for c in SUITE_COLUMNS[name] if c in frame.columns]
            tables[name] = frame[order + [c for c in frame.columns if c not in order]]
    if changed:
        store.write_suite(tables)
    return tables


def suite_tables(suite: dict[str, pd.DataFrame], per_crop: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """The suite's aggregate tables (statistics per scope, consilience), empty without a suite."""
    from .schema import SUITE_SCOPES
    from .suite_stats import consilience, suite_stats

    if not suite:
        return {}
    out = {f"suite_stats_{scope}": suite_stats(suite, scope=scope) for scope in SUITE_SCOPES}
    # Metric 5 at the matched voxel: its native floor (three voxels) and its one voxel too many
    # scale with the voxel, and the preparations of a tissue were often imaged at different
    # voxels (Kidney Chemical at 4 nm, HPF at 8 nm), so a native comparison reads the voxel.
    # Metric 8 is on one working grid for every crop.
    out["consilience"] = consilience(suite.get("matched_voronoi_gap"), per_crop)
    return out


def render(config: Config, store, catalog: Catalog | None, *, render_only: bool = False) -> None:
    """Render the site and the paper's generated files from the store alone."""
    from .render.latexmk import pdf_staleness
    from .render.paper import render_paper
    from .render.site import render_site

    site = config.path("site")
    written = render_site(config, store, catalog, site, log=log)
    # Where to look: the pages open from the folder as they are (every link is relative). The
    # serve command is this build's: its configuration, and no analysis where it did none (the
    # study's crops are not read from here).
    serve = "`sitegen serve" + (" --render-only" if render_only else "") + "`"
    (where,) = config.advice(
        [f"site: {len(written)} files in {site} (open {site / 'index.html'}, or {serve})"])
    log(where)
    checkpoint()
    written = render_paper(config, store, config.path("paper"))
    log(f"paper: {len(written)} files in {config.path('paper')}")
    stale_pdf = pdf_staleness(config.path("paper"))
    if stale_pdf:
        _compile_again(config, stale_pdf)


def _compile_again(config: Config, why: str) -> None:
    """Compile again the PDF that ``sitegen paper --pdf`` compiled before from numbers the
    render has just replaced (``why``, :func:`sitegen.render.latexmk.pdf_staleness`), so that
    the project's PDF never shows other numbers than its site. The build needs no TeX: without
    latexmk, or for a PDF compiled by hand (no record of its inputs), the stale PDF is named
    instead, with the command that compiles it."""
    import shutil

    from .render.latexmk import PDF_FILE, PDF_INPUTS_FILE, compile_pdf, compiled_warnings
    from .render.paper import PaperError

    out = config.path("paper")
    pdf = out / PDF_FILE
    if (shutil.which("latexmk") is None or config.paper.macro_prefix
            or not (out / PDF_INPUTS_FILE).is_file()):
        log(f"warning: {pdf} {why}; `sitegen paper --pdf` compiles it again")
        return
    log(f"paper: {pdf} {why}: compiling it again ...")
    try:
        compile_pdf(out)
    except PaperError as exc:
        log(f"warning: {pdf} {why}, and compiling it again failed: {exc}")
        return
    for warning in compiled_warnings(pdf):
        log(f"warning: paper: LaTeX: {warning}")
    log(f"paper: compiled {pdf}")


def _crop_hint(unknown: list[str], listed: list[str]) -> str:
    """'; did you mean crop1033?' for the first of ``unknown`` that is a listed crop but for
    its case, a missing 'crop' prefix (``--crop 1033``) or a slip of a digit or two."""
    import difflib

    by_fold = {name.casefold(): name for name in listed}
    for name in unknown:
        fold = name.strip().casefold()
        match = by_fold.get(fold) or by_fold.get(f"crop{fold}")
        if match is None:
            close = difflib.get_close_matches(fold, list(by_fold), n=1, cutoff=0.8)
            match = by_fold[close[0]] if close else None
        if match is not None:
            return f" (did you mean {match}?)"
    return ""


def build(config: Config, *, render_only: bool = False, crops: Iterable[str] | None = None,
          workers: int = 1, force: bool = False, scheduler: str | None = None,
          render_outputs: bool = True) -> int:
    """Run the build; returns the process exit status (0 when every crop went through).

    ``render_outputs=False`` stops after the tables (``serve`` renders the site itself, for the
    address it serves it at).
    """
    from .store import Store

    problem = config.output_problem()
    if problem is not None:
        raise ConfigError(problem)
    if render_outputs:
        from .render.pages import nav_problem
        from .render.urls import site_url_from_env

        site_url_from_env()   # a malformed address stops the build before any analysis
        problem = nav_problem(config)   # and so does a navigation that names no page
        if problem is not None:
            raise ConfigError(problem)
    catalog = config.load_catalog()
    from .render.quantities import catalog_label_problem

    problem = catalog_label_problem(catalog)
    if problem is not None:
        raise CatalogError(f"{catalog.path}: {problem}")
    from .render.quantities import unfamiliar_tissues

    from .catalog import dataset_mismatches, mixed_preparation_datasets, shared_sources

    for line in (unfamiliar_tissues(catalog) + dataset_mismatches(catalog)
                 + mixed_preparation_datasets(catalog) + shared_sources(catalog)):
        log(f"warning: {catalog.path}: {line}")
    crops = list(crops or ())
    unknown = sorted(set(crops) - {e.crop for e in catalog})
    if unknown:
        raise SitegenError(f"--crop names crop(s) not in {catalog.path}: {', '.join(unknown)}"
                           + _crop_hint(unknown, [e.crop for e in catalog]))
    entries = [e for e in catalog if not crops or e.crop in crops]
    store = Store(config.path("results"))
    log(f"catalog {catalog.path}: {_crops(len(catalog))}; store {store.root}")
    with store.exclusive("build"):
        return _build_held(config, store, catalog, entries, render_only=render_only,
                           workers=workers, force=force, scheduler=scheduler,
                           render_outputs=render_outputs)


def _build_held(config: Config, store, catalog: Catalog, entries: list[CatalogEntry], *,
                render_only: bool, workers: int, force: bool, scheduler: str | None,
                render_outputs: bool = True) -> int:
    """The build proper, while this process holds the store."""
    # Whatever an interrupted writer left (a staging folder, a half-written table) is no one's
    # now: this build holds the store.
    leftovers = store.remove_temp_files()
    if leftovers:
        log(f"store: removed {len(leftovers)} temporary file(s) an interrupted run left")
    if render_only:
        # A render of a store that holds rows but none of this catalog's crops (another
        # project's --results, or its store without its --config) would set every one of them
        # aside and then have nothing to render: refuse before anything moves.
        listed = {e.crop for e in catalog}
        held = store.crops_with_rows()
        if held and not (held & listed) and not (store.set_aside.crops_with_rows() & listed):
            raise ConfigError(
                f"--render-only: the store {store.root} holds {len(held)} crop(s), none of them "
                f"in the catalog {catalog.path} (e.g. {sorted(held)[0]}), so there is nothing "
                "to render; is it the store of another configuration (--config, --results, "
                "--catalog)? Nothing was moved")
    # Before the analysis: a crop the catalog lists comes back from set_aside/ (where a narrower
    # catalog, or a failed re-analysis, put it) and is then analysed only if it is stale.
    analysing = () if render_only else [e.crop for e in entries]
    for line in recording.sync_with_catalog(store, catalog, analysing=analysing):
        log(f"store: {line}")
    failed: list[CropOutcome] = []
    if not render_only:
        outcomes = analyse_stale(config, catalog, entries, store, workers=workers, force=force,
                                 scheduler=scheduler)
        # In the catalog's order, not the order the crops finished in.
        order = {e.crop: i for i, e in enumerate(entries)}
        failed = sorted((o for o in outcomes if not o.ok),
                        key=lambda o: order.get(o.crop, len(order)))
        if failed and (not store.has_per_crop() or store.read_per_crop().empty):
            # Nothing went through and no crop has results to publish: say so, with the
            # reasons above, before the method's figures are measured into a store with nothing
            # else. The tables are made to describe what the store now holds (no crop), so that
            # it is never left with the tables of crops it no longer publishes. The site and the
            # paper an earlier build rendered are left as they are (a reader may have them open,
            # and the failure is often a typo), but not unnamed: they show results the store has
            # just withdrawn.
            if store.has_per_crop():
                aggregate(store)
            earlier = [f"{what} in {config.path(what)}" for what in ("site", "paper")
                       if config.path(what).is_dir() and any(config.path(what).iterdir())]
            shared = shared_failures(failed)
            if len(failed) > 1 and shared and len(shared[0][1]) == len(failed):
                what = (f"all {len(failed)} crops failed, every one for the same reason: "
                        f"{shared[0][0]} ({few(shared[0][1])})")
            else:
                what = (f"all {len(failed)} crop(s) failed "
                        f"({', '.join(o.crop for o in failed)}; their reasons are above)")
            raise SitegenError(f"{what} and no crop has results that match this build's catalog, "
                               "parameters and code, so there is nothing to render"
                               + (f"; the {' and the '.join(earlier)} still show the earlier "
                                  "results, until a build that succeeds renders them again"
                                  if earlier else ""))
        _measurements(config, store)
    else:
        log("render-only: the store is taken as it is; no crop is read or analysed")
        problem = no_rows_problem(store, "the site and the paper")
        if problem is not None:
            raise SitegenError(f"--render-only: {problem}")
    checkpoint()
    recording.order_as_catalog(store, catalog)
    tables = aggregate(store)
    from .catalog import same_source_crops

    # A catalog that lists one source twice was warned of before the analysis: its two crops'
    # identical results are that warning's consequence, not news.
    for line in identical_results(store.read_per_crop(), same_source_crops(catalog)):
        log(f"warning: {line}")
    grouped = (f"{_crops(tables.n_ungrouped)} in no region group" if tables.n_ungrouped
               else "every crop in a region group")
    log(f"tables: {', '.join(tables.names)} ({grouped})")
    if store.list_suite():
        log(f"wider suite: {len(store.list_suite())} tables of per-crop values in "
            f"{store.root / 'suite'}")
    for line in unfound_ecs_classes(config, store, catalog):
        log(f"warning: {line}")
    missing = sorted(set(e.crop for e in catalog) - set(store.read_per_crop()["crop"]))
    if missing:
        tried = {o.crop for o in failed}
        untried = [c for c in missing if c not in tried]
        why = []
        if tried & set(missing):
            why.append(f"{len(tried & set(missing))} failed in this build (reasons above: a "
                       "source or a setting to put right, or a crop that can never be analysed, "
                       "such as one without cell-ECS contact, which belongs out of the catalog)")
        if untried:
            why.append(f"{len(untried)} {'was' if len(untried) == 1 else 'were'} not analysed (a "
                       "build without --render-only and --crop analyses them)")
        log(f"warning: {len(missing)} of the catalog's {len(catalog)} crops "
            f"{'has' if len(missing) == 1 else 'have'} no results in "
            f"the store and {'is' if len(missing) == 1 else 'are'} left out of the site and the "
            f"paper: {few(missing)}; "
            + "; ".join(why))
    if render_outputs:
        checkpoint()
        render(config, store, catalog, render_only=render_only)
    if failed:
        log(f"{len(failed)} of {len(entries)} crops failed: {', '.join(o.crop for o in failed)}")
        for reason, crops in shared_failures(failed):
            log(f"  {len(crops)} of them for one reason: {reason} ({few(crops)})")
        return 1
    return 0
