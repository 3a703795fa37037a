"""The curvature shares of the suite's topology table (SPEC section 2; the study's columns).

The suite surfaces every large cell as Metric 8 surfaces its one cell and reads the published
1-ring H on the ECS-facing membrane away from the crop's faces. These tests check that reading
against analytic answers, against an independent computation (libigl on meshes made by
Metric 8's own surface step), and the flat cut against the study's published table.
"""

from __future__ import annotations

import math
from pathlib import Path

import igl
import numpy as np
import pandas as pd
import pytest

import smoothed_surface as ss
from sitegen.analysis import roughness as R
from sitegen.analysis.suite import SuiteParams
from sitegen.analysis.surface import mesh_mask
from sitegen.phantoms import make

P = SuiteParams()
ROOT = Path(__file__).resolve().parents[1]
STUDY_SUITE = ROOT / "study" / "results" / "suite"


def test_the_shares_split_at_the_flat_cut_with_its_ends_flat():
    h = np.array([-0.003, -0.002, -0.001, 0.0, 0.002, 0.005, np.nan])
    row = R.curvature_shares(h, 0.002)
    assert row["fraction_concave"] == pytest.approx(1 / 6)
    assert row["fraction_convex"] == pytest.approx(1 / 6)
    assert row["fraction_flat"] == pytest.approx(4 / 6)
    a = np.abs(h[:-1])
    assert row["curvature_std_per_nm"] == pytest.approx(np.std(a))
    assert row["curvature_iqr_per_nm"] == pytest.approx(np.percentile(a, 75) - np.percentile(a, 25))
    assert row["curvature_signed_p10_per_nm"] == pytest.approx(np.percentile(h[:-1], 10))
    assert all(math.isnan(v) for v in R.curvature_shares(np.array([np.nan]), 0.002).values())


@pytest.mark.parametrize("scope", ["native", "matched"])
def test_the_flat_cut_is_the_one_the_studys_table_implies(scope):
    # Each published crop's flat share F = P(|H| <= t) must lie between the |H| quartiles that
    # bracket it: F >= 0.5 needs t >= the median, F <= 0.25 needs t <= p25, and so on. Over the
    # 55 crops these brackets leave 0.0019998..0.0020117 /nm (both scopes).
    table = pd.read_csv(STUDY_SUITE / f"{scope}_topology.csv")
    low, high = 0.0, math.inf
    for _, r in table.iterrows():
        quartiles = ((0.25, r.curvature_abs_p25_per_nm), (0.5, r.curvature_abs_median_per_nm),
                     (0.75, r.curvature_abs_p75_per_nm))
        low = max([low] + [v for q, v in quartiles if q <= r.fraction_flat])
        high = min([high] + [v for q, v in quartiles if q >= r.fraction_flat])
    print(f"\n{scope}: the table allows a flat cut in [{low:.7f}, {high:.7f}] /nm")
    assert low <= P.flat_curvature_per_nm <= high
    # The Methods page reads this bracket off the store's rows (views.flat_cut_bracket, printed
    # outward by fmt_bracket), and the parameter's doc quotes it.
    from sitegen.render.format import fmt_bracket
    from sitegen.render.views import flat_cut_bracket

    found = flat_cut_bracket([table])
    assert (found["lo"], found["hi"], found["n"]) == (low, high, 55)
    assert fmt_bracket(low, high) == (f"{low:.7f}", f"{high:.7f}")
    quoted = f"between {low:.7f} and {high:.7f} /nm"
    assert quoted in SuiteParams.field_docs()["flat_curvature_per_nm"]
    shares = table.fraction_convex + table.fraction_concave + table.fraction_flat
    np.testing.assert_allclose(shares, 1.0, atol=1e-12)
    # The study's IQR is the |H| quartile difference, as here.
    np.testing.assert_allclose(table.curvature_iqr_per_nm,
                               table.curvature_abs_p75_per_nm - table.curvature_abs_p25_per_nm,
                               rtol=1e-9)


def test_axis_aligned_flat_membranes_are_all_flat():
    # Every vertex of an axis-aligned plane has a planar 1-ring: H is 0 up to rounding.
    ph = make("slabs", voxel_nm=8)
    row = R.membrane_topology(ph.cells, ph.ecs, (8, 8, 8), P)
    assert row["fraction_flat"] == 1.0
    assert row["curvature_abs_p75_per_nm"] < 1e-12


def test_a_tilted_flat_membrane_reads_about_three_quarters_flat():
    # The staircase of a tilted plane is the 1-ring's noise floor at 8 nm: |H| p50 0.0011 /nm,
    # and about a quarter of the vertices beyond the 0.002 cut (measured 0.762 flat, equally
    # split between convex and concave). Methods says "about three quarters".
    ph = make("tilted_slab", voxel_nm=8)
    row = R.membrane_topology(ph.cells, ph.ecs, (8, 8, 8), P)
    assert 0.7 < row["fraction_flat"] < 0.8
    assert abs(row["fraction_convex"] - row["fraction_concave"]) < 0.05
    assert abs(row["curvature_signed_median_per_nm"]) < 1e-4


@pytest.mark.parametrize("seed", [0, 1])
def test_a_ball_reads_its_smoothed_curvature_and_no_concave_membrane(seed):
    # R = 200 nm at 8 nm voxels is, in voxel units, the 400 nm sphere at 16 nm of Metric 8's
    # tests: its median within 4 % of the smoothed surface's (the figure, of which
    # +-2.5 % is sub-voxel placement), and fewer than 1 % of vertices concave (there, > 99 %
    # have H > 0 for this geometry; a concave vertex here needs H < -0.002, stricter still).
    r = 200.0
    ph = make("sphere", radius_nm=r, margin_nm=200, voxel_nm=8, seed=seed)
    row = R.membrane_topology(ph.cells, ph.ecs, (8, 8, 8), P)
    reference = ss.radial_reference("sphere", r, sigma_nm=R.SURFACE_SIGMA_VOX * 8.0)
    print(f"\nball {r:g} nm seed {seed}: median H {row['curvature_signed_median_per_nm']:.6f}, "
          f"smoothed {reference:.6f}, convex {row['fraction_convex']:.3f}, "
          f"concave {row['fraction_concave']:.4f}")
    assert row["curvature_signed_median_per_nm"] == pytest.approx(reference, rel=0.04)
    assert row["fraction_concave"] < 0.01
    assert row["curvature_abs_median_per_nm"] == row["curvature_signed_median_per_nm"]


def _two_cells():
    """A ball cut by the crop's z = 0 face and a free ball, in ECS, at 8 nm."""
    shape = (70, 90, 60)
    z, y, x = np.ogrid[:shape[0], :shape[1], :shape[2]]
    cells = np.zeros(shape, np.uint32)
    cells[(z - 8.3) ** 2 + (y - 25.6) ** 2 + (x - 30.2) ** 2 <= 22.0 ** 2] = 3
    cells[(z - 42.1) ** 2 + (y - 63.4) ** 2 + (x - 29.7) ** 2 <= 17.5 ** 2] = 7
    return cells, cells == 0


@pytest.mark.parametrize("trim_nm", [80.0, 120.0])
def test_the_shares_equal_libigl_on_metric_8s_surfaces(trim_nm):
    # Independent computation: each cell surfaced by Metric 8's mesh_mask (closed by padding,
    # where the suite leaves a face open), H from libigl's cotangent and mass matrices, and the
    # vertices kept by the same rule, farther than the trim from every face. The two fields
    # differ within the blur's reach of the face (6 voxels, 48 nm), and a vertex's 1-ring spans
    # a voxel more, so the trim here is 80 nm: beyond it the two surfaces are the same up to
    # marching cubes' float32 vertices (scikit-image computes them in float32, so the two
    # frames round differently: measured 3e-5 nm apart). That moves the 1-ring H of a vertex
    # by 2e-7 /nm at the median and up to 4e-4 /nm on a sliver triangle; over some 8000
    # vertices each H statistic agrees to 2e-3 of the |H| p75 (measured: 3e-6 /nm at worst, the
    # IQR, 0.4 of that) and the shares to a few vertices. Two trims, so that the one applied is
    # the one configured (the vertices between 80 and 120 nm of a face change every statistic).
    params = SuiteParams(curvature_face_trim_nm=trim_nm)
    vox = np.array([8.0, 8.0, 8.0])
    cells, ecs = _two_cells()
    extent = np.asarray(cells.shape) * vox
    parts = []
    for cid in (3, 7):
        v, f = mesh_mask(cells == cid, vox)
        lap = igl.cotmatrix(v, f)
        mass = igl.massmatrix(v, f, igl.MASSMATRIX_TYPE_BARYCENTRIC).diagonal()
        normals = igl.per_vertex_normals(v, f, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_AREA)
        hn = -(lap @ v) / (2 * mass[:, None])
        h = np.sign(np.einsum("ij,ij->i", hn, normals)) * np.linalg.norm(hn, axis=1)
        wall = np.minimum(v, extent - v).min(axis=1)
        parts.append(h[wall > params.curvature_face_trim_nm])
    expected = R.curvature_shares(np.concatenate(parts), params.flat_curvature_per_nm)
    row = R.membrane_topology(cells, ecs, vox, params)
    assert row["n_cells_included"] == 2
    n = sum(len(p) for p in parts)
    for name in R.CURVATURE_COLUMNS:
        print(f"\n{name}: {row[name]:.9g} here, {expected[name]:.9g} by libigl")
        if name.startswith("fraction"):
            assert abs(row[name] - expected[name]) <= 3 / n, name
        else:
            tol = 2e-3 * expected["curvature_abs_p75_per_nm"]
            assert abs(row[name] - expected[name]) <= tol, name


def test_every_cell_keeps_the_calibrated_sign():
    # Two copies of one ball, whole voxels apart, have the same meshes: the crop's shares must be
    # the single ball's. The balls (R 400 nm at 16 nm) survive the 200 nm smoothing (the blurred
    # ball's centre holds P(chi2_3 <= 4) = 0.74 > 0.5), so each one passes through the
    # protrusion count before the next one's H is read (a loop variable there once flipped the
    # sign of every cell after the first: half convex, half concave).
    n = 64
    z, y, x = np.ogrid[:n, :n, :n]
    ball = (z - 31.7) ** 2 + (y - 32.2) ** 2 + (x - 31.9) ** 2 <= 25.0 ** 2
    one = ball.astype(np.uint32)
    two = np.zeros((n, n, 2 * n), np.uint32)
    two[:, :, :n][ball] = 4
    two[:, :, n:][ball] = 9
    alone = R.membrane_topology(one, one == 0, (16, 16, 16), P)
    both = R.membrane_topology(two, two == 0, (16, 16, 16), P)
    assert both["n_cells_included"] == 2
    print(f"\nball alone: convex {alone['fraction_convex']:.3f}, "
          f"concave {alone['fraction_concave']:.4f}; two balls: convex "
          f"{both['fraction_convex']:.3f}, concave {both['fraction_concave']:.4f}")
    for name in ("fraction_convex", "fraction_concave", "fraction_flat"):
        assert both[name] == pytest.approx(alone[name], abs=1e-12), name
    assert both["fraction_concave"] < 0.01


def test_a_crop_without_large_cells_has_no_curvature():
    tiny = np.zeros((30, 30, 30), np.uint32)
    tiny[10:13, 10:13, 10:13] = 5
    row = R.membrane_topology(tiny, tiny == 0, (8, 8, 8), P)
    assert all(math.isnan(row[name]) for name in R.CURVATURE_COLUMNS)


def test_bad_curvature_parameters_are_refused():
    with pytest.raises(ValueError, match="flat_curvature_per_nm"):
        SuiteParams(flat_curvature_per_nm=0.0)
    with pytest.raises(ValueError, match="curvature_face_trim_nm"):
        SuiteParams(curvature_face_trim_nm=-1.0)
