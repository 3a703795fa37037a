"""Gallery meshes: vertex-coloured glTF 2.0 binaries (GLB) of a crop's ECS-facing patch.

Colour is the data here, so three things keep the colour bar honest:

* COLOR_0 holds **linear** RGB. glTF defines vertex colours as linear and the viewer converts to
  sRGB on output; matplotlib's colormaps are sRGB, so they are converted with the sRGB transfer
  function before they are stored (:func:`srgb_to_linear`). Without it every colour would come
  out too light.
* The material is **unlit** (``KHR_materials_unlit``), double-sided, base colour white, so no light
  or environment tints a vertex colour; the page shows it with ``tone-mapping="none"``.
* Ranges come from the store: curvature and protrusion are symmetric about zero (RdBu_r, red =
  convex / outward), gap uses the crop's adaptive range (viridis). Vertices a channel dropped
  (NaN: boundary-uncertain gap, or a face trimmed near the volume walls) are drawn in a neutral
  grey, never in a colour of the scale.

Meshes are decimated by vertex clustering to at most :data:`FACE_BUDGET` faces, so a gallery of
55 crops stays light (each card loads one GLB, and only when the reader asks for it).

Coordinates: the store's vertices are z, y, x in nm; glTF is x, y, z (y up) in metres by
convention, so vertices are written x, y, z in micrometres (a scale model-viewer frames well),
and the face winding is reversed because swapping the z and x axes is a reflection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from matplotlib import colormaps

__all__ = [
    "FACE_BUDGET", "NEUTRAL_SRGB", "CHANNELS", "ChannelStyle", "srgb_to_linear", "channel_colors",
    "decimate", "patch_mesh", "glb_bytes",
]

#: Largest face count of one gallery mesh. At about 20 bytes per face (positions, RGBA8 colours and
#: uint32 indices, V ~ F/2) this is ~120 KB per GLB, so that one card loads in well under a second
#: and the 3 x 55 GLBs of the study stay near 20 MB for the whole site.
FACE_BUDGET = 6000

#: Colour of a vertex the channel dropped (sRGB, 0-1): among the mid greys (a dark one reads as
#: shadow on the lit surface), the one farthest from every colour of both colour maps (CIE76
#: Delta E at least 27 from RdBu_r and from viridis, for normal vision; the lighter grey used
#: before, 0.72, came within 16 of RdBu_r's pale blue, too close on a shaded surface).
NEUTRAL_SRGB = (0.55, 0.55, 0.55)


@dataclass(frozen=True)
class ChannelStyle:
    """How one channel is coloured.

    Attributes
    ----------
    name : str
        ``curvature``, ``protrusion`` or ``gap`` (the mesh.npz array name).
    label : str
        What the colour bar says.
    cmap : str
        matplotlib colormap name.
    symmetric : bool
        Range symmetric about zero (diverging map) or the crop's own [lo, hi].
    """

    name: str
    label: str
    cmap: str
    symmetric: bool


CHANNELS: dict[str, ChannelStyle] = {
    "curvature": ChannelStyle("curvature", "mean curvature H (1/nm), red = convex", "RdBu_r", True),
    "protrusion": ChannelStyle("protrusion", "protrusion d (nm), red = outward", "RdBu_r", True),
    "gap": ChannelStyle("gap", "contact gap g (nm)", "viridis", False),
}


def srgb_to_linear(srgb: np.ndarray) -> np.ndarray:
    """The sRGB electro-optical transfer function (IEC 61966-2-1), values in [0, 1].

    c / 12.92 for c <= 0.04045, else ((c + 0.055) / 1.055) ** 2.4.
    """
    c = np.clip(np.asarray(srgb, dtype=float), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def channel_colors(values: np.ndarray, style: ChannelStyle, lo: float, hi: float) -> np.ndarray:
    """sRGB colours (N, 3) in [0, 1] of ``values`` on ``style``'s map over [lo, hi]; a value
    that is not finite -> grey: NaN (dropped) and inf (a gap with no cell across it) are no
    measurement to colour.

    Finite values outside the range take the end colours (the colour bar says "clipped at").
    """
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi <= lo:
        raise ValueError(f"Invalid colour range [{lo!r}, {hi!r}] for {style.name}. "
                         "Should be finite with lo < hi.")
    v = np.asarray(values, dtype=float)
    t = np.clip((v - lo) / (hi - lo), 0.0, 1.0)
    rgb = colormaps[style.cmap](np.nan_to_num(t, nan=0.5))[:, :3]
    rgb[~np.isfinite(v)] = NEUTRAL_SRGB
    return rgb


def patch_mesh(arrays: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """The ECS-facing patch of a crop's stored mesh, with each channel's per-vertex values.

    Parameters
    ----------
    arrays : dict
        ``Store.read_arrays(crop)``: ``vertices`` (V, 3) nm z, y, x; ``faces`` (F, 3); per-vertex
        ``curvature``, ``protrusion``, ``gap`` (NaN where dropped); optional per-face ``patch``
        (bool; all faces when absent), ``curvature_kept`` and ``deviation_kept`` (bool; faces
        kept in the curvature and the protrusion channel after their wall trims; the protrusion
        channel uses ``curvature_kept`` when its own is absent).

    Returns
    -------
    vertices_nm : (V', 3) float, z, y, x nm
    faces : (F', 3) int
    values : dict of channel name -> (V',) float, NaN where the channel has no value
    """
    vertices = np.asarray(arrays["vertices"], dtype=float)
    faces = np.asarray(arrays["faces"], dtype=np.int64)
    patch = np.asarray(arrays.get("patch", np.ones(len(faces), bool)), dtype=bool)
    if patch.shape != (len(faces),):
        raise ValueError(f"patch mask has shape {patch.shape}, expected ({len(faces)},)")
    values: dict[str, np.ndarray] = {}
    for name in CHANNELS:
        if name in arrays:
            values[name] = np.asarray(arrays[name], dtype=float).copy()
    # A vertex keeps its curvature / protrusion only when it belongs to a face kept in that
    # channel (the protrusion channel's own mask when stored, older stores share the curvature's).
    for name, key in (("curvature", "curvature_kept"), ("protrusion", "deviation_kept")):
        kept = arrays.get(key, arrays.get("curvature_kept"))
        if kept is None or name not in values:
            continue
        on_kept = np.zeros(len(vertices), bool)
        on_kept[faces[np.asarray(kept, bool)].ravel()] = True
        values[name][~on_kept] = np.nan
    sub = faces[patch]
    used, inverse = np.unique(sub.ravel(), return_inverse=True)
    return vertices[used], inverse.reshape(-1, 3), {k: v[used] for k, v in values.items()}


def _rows_as_keys(rows: np.ndarray) -> np.ndarray | None:
    """Integer rows (N, 3) as one int64 each, ordered as the rows are lexicographically, or None
    when their span would overflow int64. np.unique of these keys gives the same labels and
    first indices as np.unique(rows, axis=0), at a fraction of the cost."""
    low = rows.min(axis=0)
    span = rows.max(axis=0) - low + 1
    if float(span[0]) * float(span[1]) * float(span[2]) >= 2.0**62:
        return None
    shifted = rows - low
    return (shifted[:, 0] * span[1] + shifted[:, 1]) * span[2] + shifted[:, 2]


def _unique_rows(rows: np.ndarray, **kw):
    keys = _rows_as_keys(rows)
    return np.unique(rows, axis=0, **kw) if keys is None else np.unique(keys, **kw)


def _cluster(vertices, faces, values, cell_nm):
    keys = np.floor(vertices / cell_nm).astype(np.int64)
    _, label, counts = _unique_rows(keys, return_inverse=True, return_counts=True)
    label = label.ravel()
    n = len(counts)
    # bincount adds in index order, as np.add.at does: the same sums, bit for bit.
    new_v = np.stack([np.bincount(label, weights=vertices[:, k], minlength=n) for k in range(3)],
                     axis=1)
    new_v /= counts[:, None]
    new_vals = {}
    for name, v in values.items():
        finite = np.isfinite(v)
        total = np.bincount(label[finite], weights=v[finite], minlength=n)
        hits = np.bincount(label[finite], minlength=n).astype(float)
        with np.errstate(invalid="ignore", divide="ignore"):
            # A cluster shows the mean of the values it has; NaN (grey) only if it has none.
            new_vals[name] = np.where(hits > 0, total / np.maximum(hits, 1), np.nan)
    f = label[faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[keep]
    _, first = _unique_rows(np.sort(f, axis=1), return_index=True)
    f = f[np.sort(first)]
    return new_v, f, new_vals


def decimate(vertices_nm, faces, values: dict[str, np.ndarray], *, max_faces: int = FACE_BUDGET):
    """Vertex-clustering decimation to at most ``max_faces`` faces.

    Vertices are merged per cubic cell of edge ``s``; each merged vertex is the mean of its cluster
    (position and every channel value, NaN ignored); collapsed and duplicated faces are dropped.
    ``s`` grows from the mesh's mean edge length by factors of 1.1 until the budget holds, so the
    result is as fine as the budget allows, within that factor. A mesh already within budget is
    returned unchanged.

    Returns
    -------
    vertices_nm, faces, values
        As given, decimated.
    """
    v = np.asarray(vertices_nm, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    if max_faces < 1:
        raise ValueError(f"Invalid face budget {max_faces!r}. Should be at least 1.")
    if len(f) <= max_faces:
        return v, f, dict(values)
    edges = np.linalg.norm(v[f[:, [1, 2, 0]]] - v[f], axis=2)
    cell = float(edges.mean())
    while True:
        nv, nf, nvals = _cluster(v, f, values, cell)
        if len(nf) <= max_faces:
            return nv, nf, nvals
        cell *= 1.1


def _unlit(tree: dict) -> None:
    # trimesh writes vertex colours but no material; add the one material every primitive uses.
    tree["materials"] = [{
        "name": "unlit-vertex-colour",
        "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                                 "metallicFactor": 0.0, "roughnessFactor": 1.0},
        "doubleSided": True,
        "extensions": {"KHR_materials_unlit": {}},
    }]
    for mesh in tree.get("meshes", []):
        for prim in mesh.get("primitives", []):
            prim["material"] = 0
    used = set(tree.get("extensionsUsed", [])) | {"KHR_materials_unlit"}
    tree["extensionsUsed"] = sorted(used)


def to_gltf_frame(vertices_nm: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """z, y, x nm -> x, y, z micrometres, centred on the bounding box; winding reversed."""
    xyz = np.asarray(vertices_nm, dtype=float)[:, ::-1] / 1000.0
    xyz = xyz - (xyz.min(axis=0) + xyz.max(axis=0)) / 2.0
    return xyz, np.asarray(faces)[:, ::-1]


def glb_bytes(vertices_nm, faces, srgb_colors: np.ndarray) -> bytes:
    """A GLB of one mesh with per-vertex colours given in sRGB (stored as linear COLOR_0).

    Parameters
    ----------
    vertices_nm : (V, 3) float, z, y, x nm
    faces : (F, 3) int
    srgb_colors : (V, 3) float in [0, 1]
    """
    xyz, tri = to_gltf_frame(vertices_nm, faces)
    linear = srgb_to_linear(srgb_colors)
    rgba = np.empty((len(xyz), 4), np.uint8)
    rgba[:, :3] = np.round(linear * 255.0).astype(np.uint8)
    rgba[:, 3] = 255
    mesh = trimesh.Trimesh(vertices=xyz, faces=tri, vertex_colors=rgba, process=False)
    return trimesh.exchange.gltf.export_glb(mesh.scene(), include_normals=False,
                                            tree_postprocessor=_unlit)
