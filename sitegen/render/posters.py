"""Poster images of the gallery meshes: what a card shows before its 3D viewer is revealed.

A poster is the same decimated, coloured mesh the GLB holds, seen the way model-viewer first shows
it (from +z in glTF's frame, y up: the cards set its camera-orbit to "0deg 90deg", level with the
mesh, rather than its default 15 degrees from above), drawn back to front with matplotlib.
It is drawn with model-viewer's own camera, so that the 3D view replaces it without a jump in size
or shape: a perspective one of :data:`VIEWER_FOV_DEG` vertical field of view, aimed at the centre
of the mesh's bounding box from :data:`VIEWER_DISTANCE` times the distance at which the bounding
sphere (about that centre, through the farthest vertex) just fills that field (model-viewer 4.x:
``camera-orbit`` radius ``auto`` = 105 % of ``idealCameraDistance``). Against the orthographic
poster framed on the x-y extent it replaced, the viewer's first frame was 13-43 % smaller.
The image is square: the sphere's framing always fits the mesh across a field as wide as it is tall
(model-viewer's ``idealAspect`` is at most 1), so in any viewer at least as wide as it is tall the
poster, scaled to fit (``background-size: contain``), is scaled to the viewer's height, as the view is.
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

__all__ = ["poster_png", "POSTER_SIZE_PX", "VIEWER_FOV_DEG", "VIEWER_DISTANCE"]

POSTER_SIZE_PX = (320, 320)
BACKGROUND = "#f4f4f2"
#: model-viewer's defaults, which the cards keep (no field-of-view, camera-orbit radius "auto").
VIEWER_FOV_DEG = 30.0
VIEWER_DISTANCE = 1.05
#: The darkest a face is shaded (a face seen edge-on), as a share of its colour.
SHADE_FLOOR = 0.8


def poster_png(vertices_nm, faces, srgb_colors) -> bytes:
    """PNG bytes of the mesh coloured per face (mean of its vertices' sRGB colours)."""
    xyz, tri = to_gltf_frame(vertices_nm, faces)  # centred on the bounding box
    rgb = np.asarray(srgb_colors, float)
    face_rgb = rgb[tri].mean(axis=1)
    half_fov = np.radians(VIEWER_FOV_DEG) / 2
    radius = max(float(np.linalg.norm(xyz, axis=1).max()), 1e-9)
    distance = VIEWER_DISTANCE * radius / np.sin(half_fov)  # camera on +z, outside the sphere
    depth = distance - xyz[:, 2]
    # Perspective: image coordinates in units of half the image's height.
    screen = xyz[:, :2] / (depth[:, None] * np.tan(half_fov))
    order = np.argsort(-depth[tri].mean(axis=1))  # far first: the painter's algorithm
    # Light shading by the face normal's z component, so the shape reads in a still image, and
    # light enough that a face keeps a colour of the bar's: shaded down to 55 %, the colours of a
    # third of a mesh's pixels were on no colour bar (a brown for the bar's salmon), and a white
    # face (H near 0) went to the grey that says "no value" (glb.NEUTRAL_SRGB). At 80 % at the
    # least, white stays well lighter than that grey.
    normal = np.cross(xyz[tri[:, 1]] - xyz[tri[:, 0]], xyz[tri[:, 2]] - xyz[tri[:, 0]])
    length = np.linalg.norm(normal, axis=1)
    shade = SHADE_FLOOR + (1 - SHADE_FLOOR) * np.abs(normal[:, 2]) / np.maximum(length, 1e-12)
    colours = np.clip(face_rgb * shade[:, None], 0, 1)[order]
    polys = screen[tri[order]]
    w, h = POSTER_SIZE_PX
    fig = plt.figure(figsize=(w / 100, h / 100), dpi=100)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_facecolor(BACKGROUND)
    fig.patch.set_facecolor(BACKGROUND)
    ax.add_collection(PolyCollection(polys, facecolors=colours, edgecolors=colours, linewidths=0.2))
    aspect = w / h
    ax.set_xlim(-aspect, aspect)
    ax.set_ylim(-1, 1)
    ax.set_axis_off()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, facecolor=BACKGROUND, metadata={"Software": None})
    plt.close(fig)
    return buffer.getvalue()
