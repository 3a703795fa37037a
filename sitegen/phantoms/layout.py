"""Writing phantoms in the CellMap layout, and the phantom cache of catalog crops."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .base import Phantom, _check_writer_options, make, parse_source


# --------------------------------------------------------------------------------------------
# Writing in the CellMap layout


def crop_group_path(root: os.PathLike | str, dataset: str, crop: str) -> Path:
    """``<root>/<dataset>/<dataset>.zarr/recon-1/labels/groundtruth/<crop>``, as in the bucket."""
    return Path(root) / dataset / f"{dataset}.zarr" / "recon-1" / "labels" / "groundtruth" / crop


def _multiscales(name: str, vox, translation, version: str, levels: int) -> dict:
    datasets = []
    for lvl in range(levels):
        f = 2**lvl
        scale = [v * f for v in vox]
        # Level l's voxel 0 covers native voxels 0..f-1: its centre moves by (f - 1) / 2 voxels.
        trans = [t + (f - 1) * v / 2 for t, v in zip(translation, vox)]
        datasets.append({
            "path": f"s{lvl}",
            "coordinateTransformations": [
                {"type": "scale", "scale": scale},
                {"type": "translation", "translation": trans},
            ],
        })
    ms = {
        "axes": [{"name": a, "type": "space", "unit": "nanometer"} for a in "zyx"],
        "datasets": datasets,
        "name": name,
    }
    if version == "0.4":
        ms["version"] = "0.4"
        return {"multiscales": [ms]}
    return {"ome": {"version": "0.5", "multiscales": [ms]}}


def _annotation_attrs(class_name: str, data: np.ndarray, instance: bool) -> dict:
    present = int(np.count_nonzero(data))
    kind = "instance_segmentation" if instance else "semantic_segmentation"
    # Instance arrays name only their background; a semantic class also its "present" value.
    encoding = {"absent": 0} if instance else {"absent": 0, "present": 1}
    attrs = {
        "class_name": class_name,
        "annotation_type": {"type": kind, "encoding": encoding},
        "complement_counts": {"absent": int(data.size - present)},
    }
    return {"cellmap": {"annotation": attrs}}


def write_crop(
    phantom: Phantom,
    root: os.PathLike | str,
    *,
    dataset: str = "phantom",
    crop: str = "crop1",
    zarr_format: int = 2,
    ngff: str = "0.4",
    chunks: int = 64,
    levels: int = 2,
    classes: Mapping[str, np.ndarray] | None = None,
) -> Path:
    """Write ``phantom`` as a CellMap ground-truth crop and return the crop group's path.

    Parameters
    ----------
    phantom : Phantom
        What to write.
    root : path
        Folder standing in for the bucket root.
    dataset, crop : str
        Names in the layout ``<dataset>/<dataset>.zarr/recon-1/labels/groundtruth/<crop>``.
    zarr_format : {2, 3}
        Zarr format of every group and array.
    ngff : {'0.4', '0.5'}
        OME-NGFF version of the ``multiscales`` metadata (0.5 needs zarr v3).
    chunks : int
        Chunk edge in voxels.
    levels : int
        Number of scale levels (s0 native, each further one 2x coarser by striding).
    classes : mapping, optional
        Label arrays to write, by class name; default ``{"cell": cells, "ecs": ecs}``.
    """
    import zarr

    _check_writer_options({"zarr_format": zarr_format, "ngff": ngff})
    if classes is None:
        classes = {"cell": phantom.cells, "ecs": phantom.ecs.astype(np.uint8)}
    path = crop_group_path(root, dataset, crop)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Create the intermediate groups of the layout, so that the dataset is a valid zarr hierarchy.
    container = Path(root) / dataset / f"{dataset}.zarr"
    for sub in (container, container / "recon-1", container / "recon-1" / "labels",
                container / "recon-1" / "labels" / "groundtruth"):
        if not ((sub / ".zgroup").exists() or (sub / "zarr.json").exists()):
            zarr.open_group(str(sub), mode="a", zarr_format=zarr_format)
    group = zarr.open_group(str(path), mode="w", zarr_format=zarr_format)
    group.attrs.update({
        "cellmap": {"annotation": {"class_names": list(classes), "source": f"phantom:{phantom.recipe}"}}
    })
    for name, data in classes.items():
        sub = group.create_group(name)
        sub.attrs.update(_multiscales(name, phantom.voxel_size_nm, phantom.translation_nm, ngff, levels))
        for lvl in range(levels):
            f = 2**lvl
            level = data[::f, ::f, ::f] if f > 1 else data
            arr = sub.create_array(
                f"s{lvl}", shape=level.shape, dtype=level.dtype,
                chunks=tuple(min(chunks, max(1, s)) for s in level.shape),
            )
            arr[...] = level
            arr.attrs.update(_annotation_attrs(name, level, instance=(name == "cell")))
    return path


def generator_hash() -> str:
    """Hash of this package's sources: a cached phantom from other generator code is rebuilt."""
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).resolve().parent.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _fingerprint(recipe_name: str, params: Mapping[str, Any], options: Mapping[str, Any]) -> str:
    text = json.dumps({"recipe": recipe_name, "params": params, "options": options,
                       "generator": generator_hash()}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def materialize(source: str, cache_dir: os.PathLike | str, *, dataset: str, crop: str) -> Path:
    """Write the phantom a catalog source names into ``cache_dir`` unless it is already there.

    The crop is written to a temporary folder and moved into place, so an interrupted run never
    leaves half a crop behind; a fingerprint of the recipe, parameters and writer options decides
    whether an existing copy is current. Returns the crop group's path.
    """
    name, params, options = parse_source(source)
    fp = _fingerprint(name, params, options)
    final = crop_group_path(cache_dir, dataset, crop)
    # The fingerprint sits outside the zarr hierarchy, where zarr does not see a stray file.
    stamp = Path(cache_dir) / ".stamps" / f"{dataset}__{crop}"
    if final.is_dir() and stamp.exists() and stamp.read_text().strip() == fp:
        return final
    phantom = make(name, **params)
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".phantom-", dir=cache_dir))
    try:
        written = write_crop(phantom, tmp, dataset=dataset, crop=crop, **options)
        final.parent.mkdir(parents=True, exist_ok=True)
        # The dataset's intermediate groups: copy their metadata once.
        for sub in (written.parents[i] for i in range(1, 5)):
            rel = sub.relative_to(tmp)
            for meta in (".zgroup", ".zattrs", "zarr.json"):
                if (sub / meta).exists() and not (cache_dir / rel / meta).exists():
                    (cache_dir / rel).mkdir(parents=True, exist_ok=True)
                    shutil.copy2(sub / meta, cache_dir / rel / meta)
        stamp.unlink(missing_ok=True)
        if final.exists():
            shutil.rmtree(final)
        os.replace(written, final)
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(fp + "\n")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return final
