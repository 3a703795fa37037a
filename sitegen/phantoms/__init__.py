"""Phantom crops: synthetic CellMap ground truth with known geometry.

The CellMap bucket cannot be reached from the machines that test this project, so every test and the
offline demo read crops that this module writes, in exactly the bucket's layout and metadata
(``<dataset>/<dataset>.zarr/recon-1/labels/groundtruth/crop<N>/{cell,ecs}/s0``; zarr v2 or v3;
OME-NGFF multiscales v0.4 or v0.5), through the same reader that reads the bucket
(:func:`sitegen.io.open_crop`).

A *recipe* is a named function ``recipe(*, voxel_nm, seed, ...) -> Phantom`` that rasterises a
geometry at the centres of the native voxels. It returns the label arrays together with the ground
truth it was built from (radii, gap widths, designed fractions), so that tests compare the pipeline
with the answer it should give. Every recipe is deterministic: the same parameters and seed give
the same arrays, bit for bit.

Coordinates: arrays are indexed z, y, x. Geometry is defined in the crop's *local* frame, in nm from
the corner of voxel 0; the physical frame adds ``offset_nm`` (the corner of voxel 0), and the
OME-NGFF translation is ``offset_nm + voxel_size_nm / 2`` (the centre of voxel 0).

A catalog row points at a recipe with a source string ``phantom:<recipe>?<key>=<value>&...``
(see :func:`parse_source`); :func:`materialize` writes it into a cache folder on first use.
"""

from __future__ import annotations

from . import shapes, tissue  # noqa: F401  (importing them registers their recipes)
from .base import RECIPES, WRITER_OPTIONS, Phantom, make, parse_source, recipe
from .layout import crop_group_path, materialize, write_crop

__all__ = [
    "Phantom",
    "RECIPES",
    "WRITER_OPTIONS",
    "make",
    "parse_source",
    "recipe",
    "write_crop",
    "materialize",
    "crop_group_path",
]
