"""Neuroglancer links of the gallery, and the precomputed meshes the site hosts for them.

Every link is built with the ``neuroglancer`` package (:class:`neuroglancer.ViewerState`,
:func:`neuroglancer.url_state.to_url_fragment`, with the ``#`` it leaves in colours escaped for
HTML), never by string pasting, and tests read it back with :func:`neuroglancer.parse_url`.

What a link shows
-----------------
Dimensions ``z, y, x`` in nm (scale 1 nm, the axis order of the whole project), centred on the
crop: ``position = offset + extent / 2`` with ``offset`` the corner of voxel 0 (the OME-NGFF
translation minus half a voxel) and ``extent = shape * voxel size``. Layers:

``em``
    For a crop of the CellMap bucket: its dataset's EM,
    ``zarr://s3://janelia-cosem-datasets/<dataset>/<dataset>.zarr/recon-1/em/fibsem-uint8``, or
    the ``-uint16`` or ``-int16`` volume where the build found that one beside the crop
    (``em_array`` of its manifest entry; none where it found none of them).
``ecs`` (and ``bm``, ...)
    The crop's ECS mask, ``zarr://<crop group>/ecs``, and a layer for every other label array the
    analysis counted as ECS (the study's ``bm``, basement membrane): those the build found in the
    crop, those an imported record names, or else the configured ``[data] ecs_classes``.
``cells``
    The crop's cell instance labels, ``zarr://<crop group>/cell``, with every cell id of the crop
    selected, so Neuroglancer shows all of them; plus, where the store holds meshes, a second
    source ``precomputed://<site>/neuroglancer/<crop>`` with those meshes (the bucket's ground
    truth crops carry no meshes of their own). A crop served over HTTP(S) from elsewhere gets
    ``ecs`` and ``cells`` from its own URL (no ``em``: its EM is not known to be anywhere); a
    phantom or a local crop has no sources a browser could reach: its link holds the site's meshes
    only. The analysed cell (the one whose membrane the gallery shows)
    is drawn in :data:`ANALYSED_COLOUR`, the others in :data:`OTHER_CELLS_COLOUR`.

The view is zoomed to the crop (:data:`CROSS_SECTION_PIXELS`, :data:`PROJECTION_EXTENTS`), in
four panels where the link has a volume to slice, in one 3D view where it has meshes alone.

Where the crop's geometry comes from
------------------------------------
:func:`crop_geometry` reads the store manifest's entry of the crop (``manifest["crops"][crop]``),
from its ``crop`` mapping (what ``sitegen build`` records), its ``source`` mapping or the entry
itself: ``voxel_size_nm`` (z, y, x), ``translation_nm``
(OME-NGFF: centre of voxel 0) or ``offset_nm`` (corner of voxel 0), ``shape`` (voxels, z, y, x)
and ``cell_ids``; and ``em_array``, the EM volume the build found beside a bucket crop. Without
them the link has no position (Neuroglancer then centres on the data)
and selects no segment; nothing is guessed. A store whose rows were imported rather than computed
(the published study's table) can carry the same facts as *imported geometry*, one store-level
manifest entry (:data:`IMPORTED_GEOMETRY`, made by :func:`imported_geometry` from the study's own
inspection manifest): the gallery falls back on it for crops the build did not record, and takes
the analysed cell from it where the per-crop row has no ``cell_id``.

Meshes are written in Neuroglancer's legacy precomputed mesh format: ``info`` =
``{"@type": "neuroglancer_legacy_mesh"}``, per segment a manifest ``<id>:0`` listing one fragment,
and the fragment: uint32 vertex count, float32 x, y, z vertices in nm, uint32 triangle indices,
all little-endian.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import neuroglancer
import numpy as np

__all__ = [
    "NEUROGLANCER_APP", "BUCKET", "CropGeometry", "crop_geometry", "bucket_crop", "em_source",
    "em_assumed",
    "crop_link", "write_precomputed_meshes", "read_legacy_fragment", "IMPORTED_GEOMETRY",
    "imported_geometry", "imported_geometry_of", "study_ecs_classes",
]

#: Store-level manifest key of the geometry of imported crops (``manifest["store"][...]``).
IMPORTED_GEOMETRY = "imported_geometry"

NEUROGLANCER_APP = "https://neuroglancer-demo.appspot.com/"
BUCKET = "janelia-cosem-datasets"
_BUCKET_PREFIXES = (f"s3://{BUCKET}/", f"https://{BUCKET}.s3.amazonaws.com/",
                    f"http://{BUCKET}.s3.amazonaws.com/")
EM_ARRAY = "recon-1/em/fibsem-uint8"
#: Colour of the analysed cell in the cells layer, a saturated yellow, and of the crop's other
#: cells, a grey: Neuroglancer's own colours for the other ids include yellows close to it (the
#: package's colour of id 6 is #ffda45, of id 13 #ffe031), so the analysed cell could not be told
#: from them.
ANALYSED_COLOUR = "#ffd000"
OTHER_CELLS_COLOUR = "#a0a0a0"
#: The view's zoom, from the crop's largest extent E (nm): the cross-sections at E / 400 nm per
#: screen pixel, so the crop about fills a panel of 400 pixels; the 3D view's height 2 E, room
#: for the crop seen along its diagonal (Neuroglancer's defaults, 1 nm per pixel and 1024 nm,
#: showed a fraction of a micrometre-sized crop).
CROSS_SECTION_PIXELS = 400.0
PROJECTION_EXTENTS = 2.0


@dataclass(frozen=True)
class CropGeometry:
    """Where a crop lies in its dataset (nm, z, y, x) and which cells it holds.

    Attributes
    ----------
    offset_nm : (3,) float or None
        Corner of voxel 0.
    voxel_size_nm : (3,) float or None
    shape : (3,) int or None
        Voxels along z, y, x.
    cell_ids : tuple of int
        Instance ids present (empty when unknown).
    ecs_classes : tuple of str or None
        The crop's label arrays that were read as ECS (``ecs``, and ``bm`` where the study
        counted basement membrane as ECS); None when not recorded.
    em_array : str or None
        The dataset's EM volume as the build found it beside the crop
        (``recon-1/em/fibsem-uint16``), ``""`` when it found none; None when not looked up
        (:data:`EM_ARRAY` is named then).
    """

    offset_nm: tuple[float, float, float] | None
    voxel_size_nm: tuple[float, float, float] | None
    shape: tuple[int, int, int] | None
    cell_ids: tuple[int, ...] = ()
    ecs_classes: tuple[str, ...] | None = None
    em_array: str | None = None

    @property
    def extent_nm(self) -> tuple[float, float, float] | None:
        """shape * voxel size, or None when either is unknown."""
        if self.voxel_size_nm is None or self.shape is None:
            return None
        return tuple(float(n * v) for n, v in zip(self.shape, self.voxel_size_nm))

    @property
    def centre_nm(self) -> tuple[float, float, float] | None:
        """offset + shape * voxel / 2, or None when any part is unknown."""
        if self.offset_nm is None or self.voxel_size_nm is None or self.shape is None:
            return None
        return tuple(float(o + n * v / 2.0)
                     for o, n, v in zip(self.offset_nm, self.shape, self.voxel_size_nm))


def _triple(value: Any, cast, name: str) -> tuple | None:
    if value is None:
        return None
    try:
        values = tuple(cast(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected 3 numbers (z, y, x), got {value!r}") from None
    if len(values) != 3:
        raise ValueError(f"{name}: expected 3 values (z, y, x), got {value!r}")
    return values


def crop_geometry(entry: Mapping[str, Any] | None) -> CropGeometry:
    """The geometry of a crop from its manifest entry (see the module docstring for the keys).

    Raises ``ValueError`` naming the field that is not what it should be (a shape of two
    values, a cell id that is no number)."""
    entry = dict(entry or {})
    fields: dict[str, Any] = {}
    # The build records the crop's metadata under "crop"; a hand-made store may put it in
    # "source" or at the top level. Later ones win.
    for part in ("source", "crop"):
        if isinstance(entry.get(part), Mapping):
            fields.update(entry[part])
    fields.update({k: v for k, v in entry.items() if k not in ("source", "crop")})
    voxel = _triple(fields.get("voxel_size_nm"), float, "voxel_size_nm")
    offset = _triple(fields.get("offset_nm"), float, "offset_nm")
    if offset is None and fields.get("translation_nm") is not None and voxel is not None:
        # OME-NGFF translation is the centre of voxel 0.
        offset = tuple(t - v / 2.0 for t, v in zip(
            _triple(fields["translation_nm"], float, "translation_nm"), voxel))
    shape = _triple(fields.get("shape"), int, "shape")
    try:
        cells = tuple(sorted(int(c) for c in fields.get("cell_ids", ()) if int(c) != 0))
    except (TypeError, ValueError):
        raise ValueError(f"cell_ids: expected a list of whole numbers, got "
                         f"{fields.get('cell_ids')!r}") from None
    # The build records the classes it found in the crop; an imported record, those it had.
    found = fields.get("ecs_classes_found", fields.get("ecs_classes"))
    classes = tuple(str(c) for c in found) if isinstance(found, (list, tuple)) else None
    em = fields.get("em_array")
    if em is not None and not isinstance(em, str):
        raise ValueError(f"em_array: expected the EM volume's path or '', got {em!r}")
    return CropGeometry(offset_nm=offset, voxel_size_nm=voxel, shape=shape, cell_ids=cells,
                        ecs_classes=classes, em_array=em)


def imported_geometry(records, *, provenance: str,
                      ecs_classes: Mapping[str, Sequence[str]] | None = None) -> dict[str, Any]:
    """The store-level entry holding the geometry of crops whose rows were imported.

    ``records`` are the study's inspection records (``docs/membranes/manifest_inspect.json``):
    per crop ``voxel_nm`` (isotropic), ``translation_nm``, ``crop_shape_vox``, ``cell_ids`` and
    ``cell`` (the analysed cell). ``ecs_classes``: per crop, the label arrays the study read as
    ECS (:func:`study_ecs_classes`). Returns ``{"provenance": ..., "crops": {crop: entry}}`` with
    each entry in the keys :func:`crop_geometry` reads, plus ``analysed_cell``.
    """
    crops = {}
    for item in records:
        vox = float(item["voxel_nm"])
        crop = str(item["crop"])
        crops[crop] = {
            "voxel_size_nm": [vox] * 3,
            "translation_nm": [float(t) for t in item["translation_nm"]],
            "shape": [int(s) for s in item["crop_shape_vox"]],
            "cell_ids": sorted(int(c) for c in item["cell_ids"]),
            "analysed_cell": int(item["cell"]),
        }
        if ecs_classes is not None and crop in ecs_classes:
            crops[crop]["ecs_classes"] = list(ecs_classes[crop])
    return {"provenance": provenance, "crops": crops}


def study_ecs_classes(volume_fraction: Iterable[Mapping[str, Any]]) -> dict[str, list[str]]:
    """Per crop, the label arrays the study counted as ECS, from its native volume-fraction rows
    (``native_volume_fraction.csv``): ``ecs`` always, and ``bm`` where the crop has basement
    membrane voxels (``ecs_bm_voxels`` > 0)."""
    out = {}
    for row in volume_fraction:
        bm = float(row.get("ecs_bm_voxels") or 0)
        out[str(row["crop"])] = ["ecs", "bm"] if bm > 0 else ["ecs"]
    return out


def imported_geometry_of(manifest: Mapping[str, Any], crop: str) -> Mapping[str, Any] | None:
    """The imported geometry entry of ``crop`` in a store manifest, or None."""
    store = manifest.get("store", {}) if isinstance(manifest, Mapping) else {}
    entry = store.get(IMPORTED_GEOMETRY, {}) if isinstance(store, Mapping) else {}
    crops = entry.get("crops", {}) if isinstance(entry, Mapping) else {}
    found = crops.get(crop)
    return found if isinstance(found, Mapping) else None


def bucket_crop(source: str) -> str | None:
    """``s3://janelia-cosem-datasets/...`` form of a catalog source in the CellMap bucket, else None."""
    for prefix in _BUCKET_PREFIXES:
        if source.startswith(prefix):
            return f"s3://{BUCKET}/" + source[len(prefix):].rstrip("/")
    return None


def em_assumed(source: str, geometry: "CropGeometry") -> bool:
    """Whether :func:`crop_link` names the dataset's 8-bit EM (:data:`EM_ARRAY`) for this crop
    without a record that it is there: a crop of the bucket whose geometry names no EM volume
    (an imported row, which no build read; a build records the one it found, or ``""``)."""
    return bucket_crop(source) is not None and geometry.em_array is None


def em_source(dataset: str, array: str = EM_ARRAY) -> str:
    """The Neuroglancer source of a dataset's FIB-SEM volume in the bucket (by default the
    8-bit one)."""
    return f"zarr://s3://{BUCKET}/{dataset}/{dataset}.zarr/{array}"


def crop_link(*, dataset: str, source: str, geometry: CropGeometry,
              mesh_url: str | None = None, mesh_ids: tuple[int, ...] = (),
              analysed_cell: int | None = None, ecs_classes: Sequence[str] = ("ecs",)) -> str:
    """The Neuroglancer URL of one crop (see the module docstring for what it holds).

    Parameters
    ----------
    dataset : str
        The crop's CellMap dataset (catalog).
    source : str
        The catalog source; a bucket URL gives the em / ecs / cells layers.
    geometry : CropGeometry
    mesh_url : str, optional
        Absolute URL of the folder :func:`write_precomputed_meshes` wrote, if any.
    mesh_ids : tuple of int
        Segment ids that folder holds.
    analysed_cell : int, optional
        The analysed cell's id; coloured :data:`ANALYSED_COLOUR` when the link shows it.
    ecs_classes : sequence of str
        The label arrays read as ECS, one layer each, when the geometry does not record the
        crop's own (the configured ``[data] ecs_classes``).
    """
    state = neuroglancer.ViewerState()
    state.dimensions = neuroglancer.CoordinateSpace(names=["z", "y", "x"], units="nm",
                                                    scales=[1, 1, 1])
    crop_url = bucket_crop(source)
    # A crop served over HTTP(S) elsewhere: its own labels, without an EM of the bucket's.
    web_url = source.rstrip("/") if source.startswith(("http://", "https://")) else None
    segments = sorted(set(geometry.cell_ids) | set(mesh_ids))
    cell_sources = []
    if crop_url is not None and geometry.em_array != "":
        state.layers["em"] = neuroglancer.ImageLayer(
            source=em_source(dataset, geometry.em_array or EM_ARRAY))
    if crop_url is not None or web_url is not None:
        labels = crop_url or web_url
        # One layer per label array the analysis counted as ECS: a reader who checks a crop
        # sees all of what was measured (the study added basement membrane, bm, to ecs).
        for name in geometry.ecs_classes or tuple(ecs_classes):
            state.layers[name] = neuroglancer.SegmentationLayer(source=f"zarr://{labels}/{name}",
                                                                segments=[1])
        cell_sources.append(f"zarr://{labels}/cell")
    if mesh_url is not None:
        cell_sources.append(f"precomputed://{mesh_url.rstrip('/')}")
    if cell_sources:
        shown = analysed_cell is not None and analysed_cell in segments
        state.layers["cells"] = neuroglancer.SegmentationLayer(
            source=cell_sources, segments=segments,
            segment_colors={analysed_cell: ANALYSED_COLOUR} if shown else {},
            **({"segment_default_color": OTHER_CELLS_COLOUR} if shown else {}))
        state.selected_layer.layer = "cells"
    centre = geometry.centre_nm
    if centre is not None:
        state.position = list(centre)
    extent = geometry.extent_nm
    if extent is not None:
        state.cross_section_scale = max(extent) / CROSS_SECTION_PIXELS
        state.projection_scale = PROJECTION_EXTENTS * max(extent)
    # Slices need a volume; a link with the site's meshes alone shows them in one 3D view
    # (four panels left three of them empty).
    state.layout = "4panel" if crop_url is not None or web_url is not None else "3d"
    # The package leaves '#' unescaped in the fragment (a segment colour "#ffd000"), which HTML
    # does not allow in a URL's fragment; %23 reads back the same, here (parse_url) and in the
    # app, which decodes every escape the package writes (%22 for each quote).
    fragment = neuroglancer.url_state.to_url_fragment(state).replace("#", "%23")
    return f"{NEUROGLANCER_APP}#!{fragment}"


def write_precomputed_meshes(folder: Path, meshes: Mapping[int, tuple[np.ndarray, np.ndarray]]) -> list[Path]:
    """Write ``{segment id: (vertices_nm z,y,x, faces)}`` as a legacy precomputed mesh source.

    Returns the files written.
    """
    folder.mkdir(parents=True, exist_ok=True)
    written = [folder / "info"]
    (folder / "info").write_text(json.dumps({"@type": "neuroglancer_legacy_mesh"}), encoding="utf-8")
    for seg, (vertices_nm, faces) in sorted(meshes.items()):
        xyz = np.ascontiguousarray(np.asarray(vertices_nm, float)[:, ::-1], dtype="<f4")
        # z,y,x -> x,y,z is a reflection; reverse the winding so normals still point outward.
        tri = np.ascontiguousarray(np.asarray(faces)[:, ::-1], dtype="<u4")
        frag = folder / f"{int(seg)}.frag"
        frag.write_bytes(np.array([len(xyz)], "<u4").tobytes() + xyz.tobytes() + tri.tobytes())
        manifest = folder / f"{int(seg)}:0"
        manifest.write_text(json.dumps({"fragments": [frag.name]}), encoding="utf-8")
        written += [manifest, frag]
    return written


def read_legacy_fragment(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a fragment written by :func:`write_precomputed_meshes`: (vertices x,y,z nm, faces)."""
    data = Path(path).read_bytes()
    n = int(np.frombuffer(data[:4], "<u4")[0])
    vertices = np.frombuffer(data[4:4 + 12 * n], "<f4").reshape(n, 3)
    faces = np.frombuffer(data[4 + 12 * n:], "<u4").reshape(-1, 3)
    return vertices, faces
