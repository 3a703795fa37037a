"""One geometry at several native voxel sizes gives the same per-crop medians (issue 3)."""

from __future__ import annotations

import numpy as np
import pytest

from sitegen import phantoms
from sitegen.analysis import analyze_crop

NATIVE = (16.0, 8.0, 4.0, "4,4,8")
COLUMNS = ("abs_curvature_p50_nm-1", "abs_curvature_robust_p50_nm-1", "abs_deviation_p50_nm",
           "gap_p50_nm")


@pytest.fixture(scope="module")
def rows():
    out = {}
    for vox in NATIVE:
        # A 160 nm ball hovering 48 nm above a slab cell, at a generic sub-voxel position (the
        # same physical shift at every voxel size): |H|, |d| and g all non-trivial.
        ph = phantoms.make("sphere_above_slab", voxel_nm=vox)
        res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
        assert res.cell_id == 1
        out[str(vox)] = res.stats
    return out


@pytest.mark.parametrize("column", COLUMNS)
def test_medians_agree_within_ten_percent(rows, column):
    # Everything is analysed on the 16 nm grid; what differs is only how the native masks
    # rasterise the same geometry before the block mean. The bound: 10 %.
    values = {k: r[column] for k, r in rows.items()}
    print(column, values)
    # Every value a number first: Python's min and max pass over a NaN that is not first.
    assert len(values) == len(NATIVE) and all(np.isfinite(v) for v in values.values()), values
    lo, hi = min(values.values()), max(values.values())
    assert lo > 0
    assert hi / lo - 1 <= 0.10, values


def test_working_grid_is_16_nm_and_native_is_recorded(rows):
    for key, row in rows.items():
        assert row["voxel_nm"] == 16.0
        assert row["working_voxel_nm"] == "16,16,16"
        assert row["coarse_flag"] is False
    assert rows["4,4,8"]["native_voxel_nm"] == "4,4,8"
    assert rows["4.0"]["native_voxel_nm"] == "4,4,4"
