"""Poster images of the gallery meshes: what a card shows before its 3D viewer is revealed.

A poster is an orthographic view of the same decimated, coloured mesh the GLB holds, seen the way
model-viewer first shows it (from +z in glTF's frame, y up: the cards set its camera-orbit to
"0deg 90deg", level with the mesh, rather than its default 15 degrees from above), drawn back to
front with matplotlib.
Colours are the sRGB ones of the colour bar, so poster and viewer agree.
"""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from sitegen.render.glb import to_gltf_frame  # noqa: E402

__all__ = ["poster_png", "POSTER_SIZE_PX"]

POSTER_SIZE_PX = (320, 240)
BACKGROUND = "#f4f4f2"


def poster_png(vertices_nm, faces, srgb_colors) -> bytes:
    """PNG bytes of the mesh coloured per face (mean of its vertices' sRGB colours)."""
    xyz, tri = to_gltf_frame(vertices_nm, faces)
    rgb = np.asarray(srgb_colors, float)
    face_rgb = rgb[tri].mean(axis=1)
    depth = xyz[tri, 2].mean(axis=1)
    order = np.argsort(depth)  # far (small z) first: the painter's algorithm
    # Simple shading by the face normal's z component, so the shape reads in a still image.
    normal = np.cross(xyz[tri[:, 1]] - xyz[tri[:, 0]], xyz[tri[:, 2]] - xyz[tri[:, 0]])
    length = np.linalg.norm(normal, axis=1)
    shade = 0.55 + 0.45 * np.abs(normal[:, 2]) / np.maximum(length, 1e-12)
    colours = np.clip(face_rgb * shade[:, None], 0, 1)[order]
    polys = xyz[tri[order]][:, :, :2]
    w, h = POSTER_SIZE_PX
    fig = plt.figure(figsize=(w / 100, h / 100), dpi=100)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_facecolor(BACKGROUND)
    fig.patch.set_facecolor(BACKGROUND)
    ax.add_collection(PolyCollection(polys, facecolors=colours, edgecolors=colours, linewidths=0.2))
    lo, hi = xyz[:, :2].min(axis=0), xyz[:, :2].max(axis=0)
    centre, half = (lo + hi) / 2, max((hi - lo).max() / 2, 1e-9) * 1.08
    aspect = w / h
    ax.set_xlim(centre[0] - half * aspect, centre[0] + half * aspect)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_axis_off()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, facecolor=BACKGROUND, metadata={"Software": None})
    plt.close(fig)
    return buffer.getvalue()
