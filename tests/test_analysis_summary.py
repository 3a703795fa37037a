"""Per-crop statistics: the definitions read off the published table hold there, and here."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from sitegen import phantoms
from sitegen.analysis import analyze_crop
from sitegen.analysis.summary import gap_colour_range

ROOT = Path(__file__).resolve().parents[1]
REF = ROOT / "reference" / "ecs-analysis"


@pytest.fixture(scope="module")
def published():
    manifest = json.loads((REF / "docs" / "membranes" / "manifest_inspect.json").read_text())
    with (REF / "results" / "membrane_topology_per_crop.csv").open(newline="") as fh:
        rows = {r["crop"]: r for r in csv.DictReader(fh)}
    return [(m, rows[m["crop"]]) for m in manifest]


def test_the_study_s_table_bears_out_the_count_definitions_summary_py_uses(published):
    # A check of the reference, not of sitegen (the next test holds sitegen to the same rules):
    # the inference summary.py documents: n_*_kept count vertices of the patch mesh (nverts),
    # bd-clip = 1 - n_gap_kept / nverts (the study rounded it to 3 decimals), the ECS-facing
    # fraction = patch_faces / total_faces (rounded to 3), curvature and deviation share one rule.
    for m, r in published:
        assert int(r["n_gap_kept"]) <= m["nverts"]
        assert abs(1 - int(r["n_gap_kept"]) / m["nverts"] - float(r["gap_bounded_frac"])) <= 6e-4
        assert abs(m["patch_faces"] / m["total_faces"] - m["ecs_facing_frac"]) <= 6e-4
        assert r["n_curvature_kept"] == r["n_deviation_kept"]
        assert int(r["n_curvature_kept"]) <= m["nverts"]
        assert m["gap_faces"] <= m["patch_faces"] == int(r["patch_faces"])
        # H > 0 and H < 0: a vertex with H exactly 0 (or undefined) is in neither, so the two
        # curvature fractions may sum to a little less than 1 (0.985 for crop1122); d is always
        # defined, so its two fractions sum to 1.
        assert 0.98 <= float(r["frac_convex"]) + float(r["frac_concave"]) <= 1 + 1e-9
        assert float(r["frac_protrusion"]) + float(r["frac_indent"]) == pytest.approx(1, abs=1e-9)


def test_our_counts_follow_the_definitions_the_study_s_table_bears_out():
    """The per-crop counts and fractions, recounted from the result's own arrays: patch
    vertices are the vertices of the patch faces, bd-clip is the share of them without a gap,
    the ECS-facing fraction is patch faces over all faces, and with the published count the
    curvature and protrusion channels keep the same vertices."""
    ph = phantoms.make("sphere_contact", radius_nm=320.0, contact_nm=0.0, voxel_nm=16.0)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    s = res.stats
    used = np.unique(res.faces[res.patch])
    n_gap = int(np.isfinite(res.gap[used]).sum())
    # The contact drops part of the patch from the gap channel, so bd-clip is neither 0 nor 1
    # and the identity below is not 0 = 0.
    assert 0 < n_gap < len(used)
    assert s["patch_vertices"] == len(used)
    assert s["n_gap_kept"] == n_gap
    assert s["gap_bounded_frac"] == pytest.approx(1 - n_gap / len(used), abs=1e-12)
    assert s["patch_faces"] == int(res.patch.sum()) and s["total_faces"] == len(res.faces)
    assert s["ecs_facing_frac"] == pytest.approx(res.patch.sum() / len(res.faces), abs=1e-12)
    kept = len(np.unique(res.faces[res.curvature_kept]))
    assert s["n_curvature_kept"] == s["n_deviation_kept"] == kept
    assert s["gap_faces"] == int(res.gap_kept.sum()) <= s["patch_faces"]


def test_the_study_s_manifest_bears_out_the_gap_colour_range_rule(published):
    # A check of the reference, not of sitegen: test_gap_colour_range_rule holds sitegen to it.
    # The rule here: [0, max(120, p95)]. In the study's manifest the upper end is 120 nm or lies
    # between the crop's gap p90 and its largest gap, as a p95 would.
    for m, r in published:
        lo, hi = m["gap_clim_nm"]
        assert lo == 0.0 and hi >= 120.0
        if hi > 120.0:
            assert float(r["gap_p90_nm"]) - 0.1 <= hi <= m["ranges"]["gap"]["bounds"][1] + 0.1


def test_gap_colour_range_rule():
    g = np.linspace(0.0, 300.0, 3001)
    assert gap_colour_range(g) == (0.0, 285.0)
    assert gap_colour_range(np.full(50, 40.0)) == (0.0, 120.0)
    assert gap_colour_range(np.array([np.nan, np.inf])) == (0.0, 120.0)


def test_submesh_cuts_the_patch_with_its_channels():
    ph = phantoms.make("sphere_contact", radius_nm=320.0, contact_nm=0.0, voxel_nm=16.0)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    sub = res.submesh()
    assert len(sub["faces"]) == res.stats["patch_faces"]
    assert len(sub["vertices_nm"]) == res.stats["patch_vertices"]
    np.testing.assert_array_equal(sub["curvature"], res.curvature[sub["vertex_index"]])
    np.testing.assert_array_equal(sub["vertices_nm"][sub["faces"]],
                                  res.vertices_nm[res.faces[res.patch]])


def test_voxels_labelled_both_cell_and_ecs_are_counted_not_resolved():
    """An annotation conflict is reported, and the masks are used as annotated (Methods section 1).

    The phantom's masks are disjoint (0 conflicts). Marking one cell's interior voxels as ECS too
    must report exactly that many, and the count must not depend on anything but the labels."""
    ph = phantoms.make("sphere_contact", radius_nm=320.0, contact_nm=0.0, voxel_nm=16.0)
    assert not np.any(ph.ecs & (ph.cells != 0))
    clean = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    assert clean.stats["ecs_cell_overlap_voxels"] == 0
    ecs = ph.ecs.copy()
    inside = np.argwhere(ph.cells != 0)[::50]
    ecs[tuple(inside.T)] = True
    conflicted = analyze_crop(ph.cells, ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    assert conflicted.stats["ecs_cell_overlap_voxels"] == len(inside) > 0


def test_per_crop_percentiles_are_over_each_channels_own_kept_vertices():
    """A flat membrane running into the crop's side faces: its surface bends into the
    marching-cubes caps there, which SPEC step 9 leaves out of the curvature and protrusion
    summaries (faces within sigma_d of a volume face) but not out of the patch. Each summary is
    recomputed here with numpy from the result's arrays and its own face mask, and the trim is
    seen to matter: over the untrimmed patch the |H| p90 would be many times larger than over the
    kept vertices, where the flat membrane reads near zero."""
    ph = phantoms.make("slabs", lone=True, gap_nm=320.0, thickness_nm=480.0, width_nm=1600.0,
                       voxel_nm=16.0)
    res = analyze_crop(ph.cells, ph.ecs, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    s = res.stats

    def of(face_mask):
        out = np.zeros(len(res.vertices_nm), bool)
        out[res.faces[face_mask].ravel()] = True
        return out

    curv_v, dev_v, patch_v = of(res.curvature_kept), of(res.deviation_kept), of(res.patch)
    assert curv_v.sum() < patch_v.sum()  # the trim removed something
    h, d = res.curvature[curv_v], res.protrusion[dev_v]
    for q in (10, 50, 90):
        assert s[f"curvature_p{q}_nm-1"] == pytest.approx(np.percentile(h, q), abs=1e-15)
        assert s[f"deviation_p{q}_nm"] == pytest.approx(np.percentile(d, q), abs=1e-12)
    assert s["abs_curvature_p90_nm-1"] == pytest.approx(np.percentile(np.abs(h), 90), abs=1e-15)
    assert s["abs_deviation_p50_nm"] == pytest.approx(np.percentile(np.abs(d), 50), abs=1e-12)
    assert s["curvature_robust_p50_nm-1"] == pytest.approx(
        np.percentile(res.curvature_robust[curv_v], 50), abs=1e-15)
    assert s["frac_convex"] == pytest.approx((h > 0).mean())
    assert s["frac_protrusion"] == pytest.approx((d > 0).mean())
    assert s["n_curvature_kept"] == curv_v.sum() and s["n_deviation_kept"] == dev_v.sum()
    # The flat membrane is flat where it is summarised (the reading guide's "flat" is 0.001 /nm),
    # and the caps the trim left out are not.
    assert s["abs_curvature_p90_nm-1"] < 1e-4
    assert np.percentile(np.abs(res.curvature[patch_v]), 90) > 10 * s["abs_curvature_p90_nm-1"]


def test_the_published_ecs_frac_is_near_but_not_the_native_ecs_fraction():
    """What the ecs_frac tooltip says of the study's column: against the study's own native
    ECS fraction (its suite's volume fraction table) it differs beyond its 4-decimal rounding
    (half a unit of the 4th decimal) in 50 of the 55 crops, by at most 0.0031."""
    import pandas as pd

    ours = pd.read_csv(REF / "results" / "membrane_topology_per_crop.csv")[["crop", "ecs_frac"]]
    native = pd.read_csv(REF / "results" / "native_volume_fraction.csv")[["crop", "ecs_fraction"]]
    both = ours.merge(native, on="crop")
    diff = (both["ecs_frac"] - both["ecs_fraction"]).abs()
    assert len(both) == 55
    assert int((diff > 5e-5).sum()) == 50
    assert diff.max() == pytest.approx(0.0031, abs=0.0001)
    # And the tooltip says what was counted here (its "up to 0.003" is the maximum to one figure).
    from sitegen.schema import PER_CROP_COLUMNS

    tooltip = " ".join(PER_CROP_COLUMNS["ecs_frac"].meaning.split())
    assert (f"by up to {diff.max():.1g} in {int((diff > 5e-5).sum())} of its {len(both)} crops, "
            "beyond their 4-decimal rounding") in tooltip
