"""The gallery's per-crop assets and card data: GLBs, posters, colour ranges, Neuroglancer links.

For each crop of the catalog that the per-crop table holds:

* the colour range of each channel, from the crop's own store row: curvature and protrusion
  symmetric about zero at the crop's 90th percentile of |H| / |d| (``abs_curvature_p90_nm-1``,
  ``abs_deviation_p90_nm``), so the scale covers nine vertices in ten and keeps the sign readable;
  gap over the crop's adaptive range (``gap_clim_lo_nm`` .. ``gap_clim_hi_nm``; a store without
  them, such as the published table, uses ``gap_p10_nm`` .. ``gap_p90_nm``). A range that collapses
  to a point (a crop whose every gap is one voxel) is widened upward by one working voxel, so the
  colour bar still has two distinct ends;
* where the store holds the crop's mesh (``crops/<crop>/mesh.npz``): the patch mesh decimated to
  :data:`sitegen.render.glb.FACE_BUDGET` faces, one GLB per channel and a poster PNG;
* the Neuroglancer link (:mod:`sitegen.render.neuroglancer`) and, where the store has meshes,
  the precomputed mesh folder it points to.

Nothing here rounds a number: ranges stay raw and the templates format them with the one
formatter.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from sitegen.errors import StoreError
from sitegen.render import glb, neuroglancer as ng
from sitegen.render.cache import RenderCache, cache_key
from sitegen.render.posters import poster_png
from sitegen.store import CELLS_NAME

__all__ = ["ChannelAsset", "ChannelMesh", "CropAssets", "channel_meshes", "channel_range",
           "build_crop_assets", "RANGE_COLUMNS"]

#: Store columns each channel's colour range is read from: (lo column or None for -hi, hi column).
RANGE_COLUMNS: dict[str, tuple[tuple[str | None, str], ...]] = {
    "curvature": ((None, "abs_curvature_p90_nm-1"),),
    "protrusion": ((None, "abs_deviation_p90_nm"),),
    "gap": (("gap_clim_lo_nm", "gap_clim_hi_nm"), ("gap_p10_nm", "gap_p90_nm")),
}


@dataclass(frozen=True)
class ChannelAsset:
    """One channel of one crop: the range (raw store values) and, if meshed, its files.

    ``lo_column`` is None for a symmetric range (lo = -hi).
    """

    name: str
    label: str
    cmap: str
    lo: float
    hi: float
    lo_column: str | None
    hi_column: str
    widened: bool
    glb: str | None = None
    poster: str | None = None
    n_faces: int = 0
    glb_bytes: int = 0


@dataclass(frozen=True)
class CropAssets:
    """Everything a gallery card and a crop page need besides the store row."""

    crop: str
    channels: Mapping[str, ChannelAsset]
    neuroglancer_url: str
    mesh_folder: str | None
    files: tuple[Path, ...] = field(default_factory=tuple)
    #: Whether the link's EM layer names the dataset's 8-bit volume unlooked-up: a crop of the
    #: bucket whose record names no EM volume (an imported row; a build records the one found).
    em_assumed: bool = False

    @property
    def has_mesh(self) -> bool:
        return any(c.glb for c in self.channels.values())

    @property
    def glb_total_bytes(self) -> int:
        return sum(c.glb_bytes for c in self.channels.values())


def _value(row: Mapping[str, Any], column: str) -> float:
    value = row.get(column)
    try:
        number = float(value)
    except (TypeError, ValueError):
        return math.nan
    return number


def _whole(value: Any) -> int | None:
    """A cell id as an exact int (ids reach 2^63, beyond a float's 2^53), or None if missing."""
    if value is None or value is pd.NA:
        return None
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return int(value)
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return int(number) if math.isfinite(number) and number == round(number) else None


def channel_range(row: Mapping[str, Any], name: str) -> tuple[float, float, str | None, str, bool]:
    """(lo, hi, lo column, hi column, widened) of channel ``name`` for one per-crop row.

    lo and hi are NaN when the row holds no finite value for any of the channel's range columns,
    and for the gap channel of a crop that kept no gap at all (no finite ``gap_p50_nm``: every
    vertex boundary-uncertain, bd-clip 1): the store still records its default range [0, 120],
    but no vertex is coloured by it, so its colour bar must say n/a rather than show a range.
    """
    if name == "gap" and not math.isfinite(_value(row, "gap_p50_nm")):
        lo_col, hi_col = RANGE_COLUMNS[name][0]
        return math.nan, math.nan, lo_col, hi_col, False
    for lo_col, hi_col in RANGE_COLUMNS[name]:
        hi = _value(row, hi_col)
        lo = -hi if lo_col is None else _value(row, lo_col)
        if not (math.isfinite(lo) and math.isfinite(hi)):
            continue
        widened = False
        if hi <= lo:
            step = _value(row, "voxel_nm")
            step = step if math.isfinite(step) and step > 0 else 1.0
            if lo_col is None:
                # |H| or |d| p90 of zero: a flat crop; give the scale the smallest visible span.
                hi = abs(hi) + (1e-4 if name == "curvature" else 0.01)
                lo = -hi
            else:
                hi = lo + step
            widened = True
        return lo, hi, lo_col, hi_col, widened
    # No value at all (e.g. every gap vertex boundary-uncertain): the channel is drawn grey and
    # its colour bar says n/a, rather than inventing a range.
    lo_col, hi_col = RANGE_COLUMNS[name][0]
    return math.nan, math.nan, lo_col, hi_col, False


@dataclass(frozen=True)
class ChannelMesh:
    """One channel's coloured, decimated patch mesh and its GLB."""

    vertices_nm: np.ndarray
    faces: np.ndarray
    colours: np.ndarray
    glb: bytes


def channel_meshes(arrays: Mapping[str, np.ndarray], row: Mapping[str, Any], *,
                   face_budget: int = glb.FACE_BUDGET) -> dict[str, ChannelMesh]:
    """The patch mesh of a crop, decimated to ``face_budget`` faces and coloured per channel.

    One function makes the GLBs for both the results store (``crops/<crop>/<channel>.glb``,
    written by the build) and the site, so the two are the same bytes. Colours follow
    :func:`channel_range` of the crop's row; a channel without a finite range is drawn grey.
    """
    vertices, faces, values = glb.patch_mesh(dict(arrays))
    vertices, faces, values = glb.decimate(vertices, faces, values, max_faces=face_budget)
    out = {}
    for name, style in glb.CHANNELS.items():
        lo, hi, *_ = channel_range(row, name)
        v = values.get(name, np.full(len(vertices), np.nan))
        if math.isfinite(lo) and math.isfinite(hi):
            colours = glb.channel_colors(v, style, lo, hi)
        else:
            colours = np.tile(np.asarray(glb.NEUTRAL_SRGB), (len(vertices), 1))
        out[name] = ChannelMesh(vertices, faces, colours, glb.glb_bytes(vertices, faces, colours))
    return out


def _cached_channel_meshes(cache: RenderCache | None, arrays: Mapping[str, np.ndarray],
                           row: Mapping[str, Any], face_budget: int) -> dict[str, ChannelMesh]:
    """:func:`channel_meshes`, or its result kept in the render cache: once the images come from
    the cache, decimating every crop's mesh again is most of a re-render's time.

    Keyed by every stored array (by name), each channel's colour range, the face budget, the
    versions of numpy and of trimesh (which writes the GLB) and the render code, so a hit is the
    bytes a fresh decimation would write. Counted apart from ``cache``: its hits and misses (the
    build's log line) count images."""
    import trimesh

    cache = RenderCache(None if cache is None else cache.folder)
    parts: list[Any] = [face_budget, [channel_range(row, name)[:2] for name in glb.CHANNELS],
                        np.__version__, trimesh.__version__]
    for name in sorted(arrays):
        parts += [name, np.asarray(arrays[name])]
    key = cache_key("channel_meshes", *parts)
    names = ["mesh.npz", *(f"{name}.glb" for name in glb.CHANNELS)]
    hit = cache.get(key, names)
    if hit is not None:
        with np.load(io.BytesIO(hit["mesh.npz"])) as npz:
            return {name: ChannelMesh(npz["vertices"], npz["faces"], npz[f"colours_{name}"],
                                      hit[f"{name}.glb"]) for name in glb.CHANNELS}
    meshes = channel_meshes(arrays, row, face_budget=face_budget)
    first = next(iter(meshes.values()))  # every channel shares the decimated mesh
    buffer = io.BytesIO()
    np.savez(buffer, vertices=first.vertices_nm, faces=first.faces,
             **{f"colours_{name}": mesh.colours for name, mesh in meshes.items()})
    cache.put(key, {"mesh.npz": buffer.getvalue(),
                    **{f"{name}.glb": mesh.glb for name, mesh in meshes.items()}})
    return meshes


def _cell_meshes(store, crop: str, arrays: Mapping[str, np.ndarray], cell_id: int | None):
    meshes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    if cell_id is not None and "vertices" in arrays and "faces" in arrays:
        meshes[int(cell_id)] = (arrays["vertices"], arrays["faces"])
    # Other cells' meshes, where the analysis stored them: crops/<crop>/cells.npz with
    # vertices_<id> / faces_<id>.
    try:
        others = store.read_arrays(crop, name=CELLS_NAME)
    except StoreError:
        others = {}
    for key in others:
        # The analysed cell keeps its full mesh; the others come decimated from cells.npz.
        if key.startswith("vertices_") and f"faces_{key[9:]}" in others and int(key[9:]) not in meshes:
            meshes[int(key[9:])] = (others[key], others[f"faces_{key[9:]}"])
    return meshes


def _cached_poster(cache: RenderCache | None, vertices, faces, colours) -> bytes:
    """The poster PNG, drawn or taken from the render cache (keyed by the mesh, its colours
    and the drawing code)."""
    cache = cache or RenderCache(None)
    key = cache_key("poster", np.asarray(vertices), np.asarray(faces), np.asarray(colours))
    hit = cache.get(key, ["poster.png"])
    if hit is not None:
        return hit["poster.png"]
    data = poster_png(vertices, faces, colours)
    cache.put(key, {"poster.png": data})
    return data


def build_crop_assets(*, store, entry, row: Mapping[str, Any], manifest_entry: Mapping[str, Any] | None,
                      out_dir: Path, site_base_url: str, face_budget: int = glb.FACE_BUDGET,
                      imported_cell: int | None = None, ecs_classes: tuple[str, ...] = ("ecs",),
                      cache: RenderCache | None = None) -> CropAssets:
    """Write one crop's GLBs, poster and Neuroglancer meshes under ``out_dir`` (the site root).

    Parameters
    ----------
    store : sitegen.store.Store
    entry : sitegen.catalog.CatalogEntry
    row : mapping
        The crop's per-crop row.
    manifest_entry : mapping or None
        ``manifest["crops"][crop]``, or the crop's imported geometry (for the Neuroglancer link).
    out_dir : Path
        The site root being written.
    site_base_url : str
        Absolute URL of the site root, for the precomputed mesh source of the link.
    imported_cell : int, optional
        The analysed cell as an imported record has it, for rows without a ``cell_id``.
    ecs_classes : tuple of str
        The configured ECS classes, for a link whose manifest entry does not say which of them
        the crop has.
    """
    crop = entry.crop
    ranges = {name: channel_range(row, name) for name in glb.CHANNELS}
    try:
        arrays = store.read_arrays(crop)
    except StoreError:
        arrays = None
    files: list[Path] = []
    channels: dict[str, ChannelAsset] = {}
    mesh_folder = None
    mesh_ids: tuple[int, ...] = ()
    analysed = _whole(row.get("cell_id"))
    if analysed is None and imported_cell is not None:
        analysed = int(imported_cell)  # the study's record of which cell it analysed
    if arrays is not None and "vertices" in arrays and "faces" in arrays:
        meshes = _cached_channel_meshes(cache, arrays, row, face_budget)
        gallery_dir = out_dir / "gallery" / crop
        gallery_dir.mkdir(parents=True, exist_ok=True)
        for name, style in glb.CHANNELS.items():
            lo, hi, lo_col, hi_col, widened = ranges[name]
            mesh = meshes[name]
            vertices, faces, colours, data = mesh.vertices_nm, mesh.faces, mesh.colours, mesh.glb
            path = gallery_dir / f"{name}.glb"
            path.write_bytes(data)
            poster = gallery_dir / f"{name}.png"
            poster.write_bytes(_cached_poster(cache, vertices, faces, colours))
            files += [path, poster]
            channels[name] = ChannelAsset(name, style.label, style.cmap, lo, hi, lo_col, hi_col,
                                          widened, glb=f"gallery/{crop}/{name}.glb",
                                          poster=f"gallery/{crop}/{name}.png",
                                          n_faces=int(len(faces)), glb_bytes=len(data))
        # The analysed cell's mesh goes under the id the link highlights; with no id known it
        # is left out of the link's source (under a made-up id it would pose as another cell).
        meshes = _cell_meshes(store, crop, arrays, analysed)
        mesh_folder = f"neuroglancer/{crop}"
        files += ng.write_precomputed_meshes(out_dir / mesh_folder, meshes)
        mesh_ids = tuple(sorted(meshes))
    else:
        for name, style in glb.CHANNELS.items():
            lo, hi, lo_col, hi_col, widened = ranges[name]
            channels[name] = ChannelAsset(name, style.label, style.cmap, lo, hi, lo_col, hi_col, widened)
    try:
        geometry = ng.crop_geometry(manifest_entry)
    except ValueError as exc:
        raise StoreError(f"{store.manifest_path}: crop {crop}: {exc}") from None
    link = ng.crop_link(dataset=entry.dataset, source=entry.source, geometry=geometry,
                        mesh_url=(site_base_url.rstrip("/") + "/" + mesh_folder) if mesh_folder else None,
                        mesh_ids=mesh_ids, analysed_cell=analysed, ecs_classes=ecs_classes)
    return CropAssets(crop=crop, channels=channels, neuroglancer_url=link, mesh_folder=mesh_folder,
                      files=tuple(files),
                      em_assumed=ng.em_assumed(entry.source, geometry))
