"""``sitegen build``: the whole build, in order, in one function.

1. Load the catalog. Every row is validated before any work starts, so a typo fails in a second,
   not after an hour of analysis.
2. Locate each crop: a phantom recipe is generated into the phantom cache on first use; a URL or a
   path is used as it is. Then each crop is read through :func:`sitegen.io.open_crop`, the same
   reader for phantoms and for the bucket.
3. (issue 3/4) Analyse the crops whose stored results are stale and write them to the store.
4. (issue 4) Aggregate the per-crop rows into the tables, written back to the store.
5. (issue 5/6) Render the site and the paper from the store alone.

A crop that cannot be read is reported with its name and skipped; the others go on.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .catalog import Catalog, CatalogEntry, load_catalog
from .config import Config
from .errors import SitegenError
from .io import Crop, open_crop

__all__ = ["build", "locate", "read_crop"]


@dataclass(frozen=True)
class CropFailure:
    crop: str
    message: str


def locate(config: Config, catalog: Catalog, entry: CatalogEntry) -> str:
    """Where ``entry``'s crop group is: a path or URL, generating a phantom first if needed."""
    if entry.is_phantom:
        from .phantoms import materialize

        return str(materialize(entry.source, config.path("phantom_cache"),
                               dataset=entry.dataset, crop=entry.crop))
    return catalog.resolve_source(entry)


def read_crop(config: Config, catalog: Catalog, entry: CatalogEntry) -> Crop:
    """Locate and read one catalog crop with the configured ECS classes and scale level."""
    return open_crop(locate(config, catalog, entry), ecs_classes=config.data.ecs_classes,
                     scale=config.data.scale)


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def build(config: Config, *, render_only: bool = False, crops: Sequence[str] | None = None) -> int:
    """Run the build; returns the process exit status (0 when every crop went through)."""
    catalog = load_catalog(config.path("catalog"))
    entries = [e for e in catalog if not crops or e.crop in crops]
    unknown = sorted(set(crops or ()) - {e.crop for e in catalog})
    if unknown:
        raise SitegenError(f"--crop names crop(s) not in {catalog.path}: {', '.join(unknown)}")
    _log(f"catalog {catalog.path}: {len(catalog)} crops")
    if render_only:
        _log("render-only: the results store is read as it is; no crop is read or analysed.")
        _log("aggregation and rendering are not implemented yet (issues 4, 5, 6); stopping here.")
        return 0

    failures: list[CropFailure] = []
    for entry in entries:
        try:
            crop = read_crop(config, catalog, entry)
        except SitegenError as exc:
            failures.append(CropFailure(entry.crop, str(exc)))
            _log(f"  {entry.crop}: FAILED: {exc}")
            continue
        n_cells = int(np.count_nonzero(np.unique(crop.cells)))
        _log(
            f"  {entry.crop}: {entry.tissue} / {entry.prep}: read {crop.shape} voxels of "
            f"{'x'.join(f'{v:g}' for v in crop.voxel_size_nm)} nm, ECS {crop.ecs.mean():.3f}, "
            f"{n_cells} cells"
        )
    _log("analysis, aggregation and rendering are not implemented yet (issues 3-6); "
         "the build stopped after reading the catalog's crops.")
    if failures:
        _log(f"{len(failures)} of {len(entries)} crops failed: {', '.join(f.crop for f in failures)}")
        return 1
    return 0
