"""Mesh-based membrane topology of one crop ("Metric 8", SPEC section 1).

Public: :func:`analyze_crop` (arrays in, :class:`CropResult` out) and :class:`Params` (every
parameter with the published default). The steps live in topic modules: ``select``, ``grid``,
``surface``, ``curvature``, ``protrusion``, ``gap``, ``patch``, ``summary``; ``calibration``
measures the pipeline's own figures (noise floor, thin-feature bias, effective smoothing scale).
"""

from .params import Params
from .pipeline import CropResult, analyze_crop

__all__ = ["analyze_crop", "CropResult", "Params"]
