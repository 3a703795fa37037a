"""The per-crop statistics of the study's inspection manifest that its published table leaves out.

The study published its per-crop results as ``results/membrane_topology_per_crop.csv`` and, beside
it, an inspection record of every crop (``docs/membranes/manifest_inspect.json``), written by the
same run: their patch face counts, ECS volume fractions and bd-clips agree crop for crop. The
record also holds statistics SPEC section 1.10 lists for a per-crop row that the published table
does not carry: the analysed cell's id, the crop's cell count, the face count of the cell's whole
mesh, the ECS-facing fraction, the gap channel's face count and the gap's colour range.
:func:`with_inspection` adds them to imported rows, so that the study's crop pages show them, as
the study's own values, where a build of sitegen's would show its own. (The record's geometry
goes into the store's manifest instead: :func:`sitegen.render.neuroglancer.imported_geometry`.)
"""

from __future__ import annotations

from typing import Any, Iterable, Mapping

import numpy as np
import pandas as pd

__all__ = ["INSPECTION_COLUMNS", "with_inspection"]

#: Per-crop column: how it is read from an inspection record.
INSPECTION_COLUMNS: dict[str, Any] = {
    "cell_id": lambda r: int(r["cell"]),
    "n_cells": lambda r: int(r["n_cells"]),
    "total_faces": lambda r: int(r["total_faces"]),
    "gap_faces": lambda r: int(r["gap_faces"]),
    "ecs_facing_frac": lambda r: float(r["ecs_facing_frac"]),
    "gap_clim_lo_nm": lambda r: float(r["gap_clim_nm"][0]),
    "gap_clim_hi_nm": lambda r: float(r["gap_clim_nm"][1]),
}

#: The columns both sources hold, which must agree for the record to be the table's run: the
#: face count exactly, the fractions to the record's three printed decimals.
_SHARED = {"patch_faces": 0.0, "ecs_frac": 5e-4, "gap_bounded_frac": 5e-4}


def with_inspection(per_crop: pd.DataFrame,
                    records: Iterable[Mapping[str, Any]]) -> pd.DataFrame:
    """``per_crop`` with the :data:`INSPECTION_COLUMNS` of each crop's inspection record added
    where the row has no value of its own (a value the row has is never replaced).

    Raises
    ------
    ValueError
        Naming the crop, the field and both values, where a record disagrees with the row on a
        value both hold (:data:`_SHARED`: it is then a record of another run), or a record lacks
        a field or holds one that is not a number.
    """
    by_crop = {str(r["crop"]): r for r in records}
    out = per_crop.copy()
    for column in INSPECTION_COLUMNS:
        if column not in out.columns:
            out[column] = np.nan
        out[column] = out[column].astype(object)
    for i, crop in enumerate(out["crop"].astype(str)):
        record = by_crop.get(crop)
        if record is None:
            continue
        for column, tolerance in _SHARED.items():
            ours = pd.to_numeric(out.iloc[i].get(column), errors="coerce")
            theirs = record.get(column)
            if pd.notna(ours) and theirs is not None and abs(float(theirs) - ours) > tolerance:
                raise ValueError(f"{crop}: field {column!r}: the inspection record has {theirs}, "
                                 f"the per-crop table {ours}: not the same run")
        for column, read in INSPECTION_COLUMNS.items():
            if pd.notna(out.iloc[i][column]):
                continue
            try:
                out.iat[i, out.columns.get_loc(column)] = read(record)
            except (KeyError, IndexError, TypeError, ValueError) as exc:
                raise ValueError(f"{crop}: field {column!r}: the inspection record gives no "
                                 f"number for it ({type(exc).__name__}: {exc})") from None
    for column in INSPECTION_COLUMNS:
        out[column] = pd.to_numeric(out[column])
        if column != "ecs_facing_frac" and not column.startswith("gap_clim"):
            out[column] = out[column].astype("Int64")
    return out
