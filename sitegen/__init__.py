"""sitegen: the web companion and manuscript numbers of a study of extracellular-space preservation.

Public entry points:

- :func:`sitegen.io.open_crop` reads a CellMap ground-truth crop (OME-Zarr v2/v3).
- :mod:`sitegen.phantoms` writes synthetic crops in the same layout, with their ground truth.
- :func:`sitegen.analysis.analyze_crop` measures one crop's ECS-facing membrane.
- ``sitegen`` (:mod:`sitegen.cli`) builds the site and the paper's numbers.
"""

__version__ = "0.1.0"
