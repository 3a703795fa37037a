"""Tests pinning rules of the working grid, the surface, the all-cells meshes and the pipeline's
input checks that a mutation review found unguarded (grid.py, surface.py, cells.py,
pipeline.py). Expected values come from exact rational arithmetic, closed-form 1-D Gaussian
sums, numpy reshape means, or the docstrings' words; never from the code under test."""

from __future__ import annotations

import dataclasses
import itertools
import math
from fractions import Fraction

import numpy as np
import pytest
from scipy.spatial import cKDTree

from sitegen.analysis import Params, analyze_crop
from sitegen.analysis.cells import cell_surfaces
from sitegen.analysis.grid import to_working_grid
from sitegen.analysis.pipeline import validate_inputs
from sitegen.analysis.surface import bounding_box, mesh_mask
from sitegen.errors import AnalysisError


# --------------------------------------------------------------------------------------------
# grid.py: an exact (rational) reference of the resampling rule of the module docstring


def _axis_overlaps(n: int, native_nm: float, working_nm: float) -> list[dict[int, Fraction]]:
    """Per working voxel j: {native voxel i: length of [j w, (j+1) w) & [i a, (i+1) a) & crop,
    in native-voxel lengths}, exactly; the identity where the native voxel is not finer."""
    a, w = Fraction(native_nm), Fraction(working_nm)
    if a >= w:
        return [{i: Fraction(1)} for i in range(n)]
    extent = n * a
    out = []
    for j in range(math.ceil(extent / w)):
        lo, hi = j * w, min((j + 1) * w, extent)
        row = {}
        for i in range(n):
            o = min(hi, (i + 1) * a) - max(lo, i * a)
            if o > 0:
                row[i] = o / a
        out.append(row)
    return out


def _exact_grid(ids: np.ndarray, ecs: np.ndarray, vox, working_nm: float = 16.0):
    """Block vote (largest overlap-weighted share, ties to the lowest id, 0 included) and block
    mean >= 1/2 of the ECS, in exact rational arithmetic."""
    tabs = [_axis_overlaps(n, a, working_nm) for n, a in zip(ids.shape, vox)]
    shape = tuple(len(t) for t in tabs)
    cells = np.zeros(shape, ids.dtype)
    inside = np.zeros(shape, bool)
    for jz, jy, jx in itertools.product(*(range(s) for s in shape)):
        totals: dict[int, Fraction] = {}
        mass = norm = Fraction(0)
        for (iz, wz), (iy, wy), (ix, wx) in itertools.product(
                tabs[0][jz].items(), tabs[1][jy].items(), tabs[2][jx].items()):
            wt = wz * wy * wx
            label = int(ids[iz, iy, ix])
            totals[label] = totals.get(label, Fraction(0)) + wt
            norm += wt
            mass += wt * bool(ecs[iz, iy, ix])
        best = max(totals.values())
        cells[jz, jy, jx] = min(lab for lab, v in totals.items() if v == best)
        inside[jz, jy, jx] = mass / norm >= Fraction(1, 2)
    return cells, inside


@pytest.mark.parametrize("vox", [(6.0, 6.0, 6.0), (8.0, 8.0, 8.0), (16.0, 16.0, 8.0),
                                 (4.0, 12.0, 6.0)])
def test_block_vote_and_mean_equal_exact_rational_box_integration(vox):
    """Grid docstring: ids by overlap-weighted block majority (ties to the lowest id, 0
    included), masks by overlap-weighted block mean >= 0.5, exact box integration per axis,
    whole and fractional factors, one axis left as it is. Random ids in {0, 3, 5}: many blocks
    are mixed, and a majority that is not the lowest id must win."""
    rng = np.random.default_rng(11)
    shape = tuple(int(math.ceil(40.0 / v)) + 1 for v in vox)
    ids = rng.choice(np.array([0, 3, 5], np.uint32), size=shape, p=[0.3, 0.3, 0.4])
    ecs = rng.random(shape) < 0.5
    exact_cells, exact_ecs = _exact_grid(ids, ecs, vox)
    grid = to_working_grid(ids, ecs, vox)
    np.testing.assert_array_equal(grid.cells, exact_cells)
    np.testing.assert_array_equal(grid.ecs, exact_ecs)
    # The vote is not trivially "the lowest id": some blocks elect a higher one.
    mixed_high = exact_cells == 5
    assert mixed_high.any()


def test_block_vote_majority_beats_a_lower_minority():
    """Block majority: a 2x2x2 block (8 nm -> 16 nm) holding cell 5 in 6 voxels and cell 3 in 2
    is cell 5; 7 voxels of cell 5 and 1 of nothing (0) is cell 5 too."""
    ids = np.full((2, 2, 2), 5, np.uint32)
    ids[0, 0, :] = 3
    assert to_working_grid(ids, ids == 0, (8.0, 8.0, 8.0)).cells[0, 0, 0] == 5
    ids = np.full((2, 2, 2), 5, np.uint32)
    ids[1, 1, 1] = 0
    assert to_working_grid(ids, ids == 0, (8.0, 8.0, 8.0)).cells[0, 0, 0] == 5


def test_a_tie_of_fractional_shares_goes_to_the_lowest_id():
    """Ties to the lowest id also when the shares are sums of fractions (6 nm native: working
    voxel 1 of an axis takes 1/3, 1, 1, 1/3 of native voxels 2..5). Cell 7 in voxels 2, 3 and
    cell 3 in voxels 4, 5 each hold exactly 4/3 native voxels: a tie, so cell 3, although the
    two shares differ in floating point."""
    ids = np.zeros((2, 2, 8), np.uint32)
    ids[..., 2:4] = 7
    ids[..., 4:6] = 3
    assert (Fraction(1, 3) + 1) == (1 + Fraction(1, 3))  # the designed tie, exactly
    grid = to_working_grid(ids, ids == 0, (16.0, 16.0, 6.0))
    assert grid.cells.shape == (2, 2, 3)
    assert (grid.cells[:, :, 1] == 3).all()


def test_a_voxel_already_at_the_working_edge_is_not_flagged_coarse():
    """working_voxel_size: coarse is True only when a native edge *exceeds* the working edge;
    16 nm along an axis, or a (16, 16, 32) crop, keep their edges and only the latter is
    flagged."""
    g16 = to_working_grid(np.ones((3, 3, 3), np.uint8), np.zeros((3, 3, 3), bool),
                          (16.0, 8.0, 8.0))
    assert g16.coarse is False and g16.voxel_size_nm == (16.0, 16.0, 16.0)
    g32 = to_working_grid(np.ones((3, 3, 3), np.uint8), np.zeros((3, 3, 3), bool),
                          (16.0, 16.0, 32.0))
    assert g32.coarse is True and g32.voxel_size_nm == (16.0, 16.0, 32.0)


# --------------------------------------------------------------------------------------------
# surface.py


def test_bounding_box_grows_by_pad_and_is_clipped_to_the_array():
    """bounding_box: the true voxels' box grown by `pad` on every side, clipped to the array;
    None for an empty mask."""
    mask = np.zeros((10, 12, 14), bool)
    mask[1, 5, 13] = True
    mask[3, 7, 9] = True
    assert bounding_box(mask, 2) == (slice(0, 6), slice(3, 10), slice(7, 14))
    assert bounding_box(mask, 0) == (slice(1, 4), slice(5, 8), slice(9, 14))
    assert bounding_box(np.zeros((3, 3, 3), bool), 1) is None


def _max_nearest(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance from a point of `a` to its nearest point of `b` (nm)."""
    return float(cKDTree(b).query(a)[0].max())


def _sampled_gaussian(sigma: float, radius: int = 40) -> np.ndarray:
    k = np.arange(-radius, radius + 1, dtype=float)
    g = np.exp(-0.5 * (k / sigma) ** 2)
    return g / g.sum()


@pytest.mark.parametrize("sigma_vox, level", [(1.5, 0.5), (1.2, 0.4)])
def test_a_flat_slab_surfaces_where_the_blurred_mask_crosses_the_level(sigma_vox, level):
    """SPEC step 3 / mesh_mask: Gaussian blur of sigma_vox voxels of the binary mask (zeros
    beyond it), surface at `level`, vertex of voxel centre i at offset + (i + 0.5) * voxel.
    A slab three voxels thick along z, wide in y and x: away from its rim the field along z is
    the 1-D sum of the sampled Gaussian over the slab (closed form), and marching cubes puts the
    vertex where the linear interpolation of that field crosses the level."""
    vox = (16.0, 10.0, 12.0)
    offset = (100.0, -30.0, 7.0)
    mask = np.zeros((9, 30, 30), bool)
    mask[3:6] = True
    v, _ = mesh_mask(mask, vox, offset_nm=offset, sigma_vox=sigma_vox, level=level)
    g = _sampled_gaussian(sigma_vox)
    r = (len(g) - 1) // 2

    def f(i):  # 1-D field at mask index i: sum of g(i - k) over the slab's k = 3, 4, 5
        return sum(g[r + i - k] for k in (3, 4, 5))

    below = next(i for i in range(3, -1, -1) if f(i) < level)  # last sample below the level
    z_cross = below + (level - f(below)) / (f(below + 1) - f(below))
    expected_z = offset[0] + (z_cross + 0.5) * vox[0]
    centre = (v[:, 1] == offset[1] + 15.5 * vox[1]) & (v[:, 2] == offset[2] + 15.5 * vox[2])
    zs = np.sort(v[centre, 0])
    assert len(zs) == 2
    # 1e-3 nm: the 4-sigma truncation of the kernel moves the crossing by 4e-4 nm; a 3-sigma one
    # by 7e-3 nm, a sigma or level not the one given by far more. Far face by symmetry (centre 4).
    assert zs[0] == pytest.approx(expected_z, abs=1e-3)
    assert zs[1] == pytest.approx(2 * (offset[0] + 4.5 * vox[0]) - expected_z, abs=1e-3)


def test_the_surface_does_not_depend_on_the_pad():
    """mesh_mask: the blur sees background (zeros) beyond the mask, and the pad only makes room
    for marching cubes to close an object at the mask's faces. So a ball cut by the mask's faces
    gives the same vertices with pad 1 as with pad 6 (a blur that reflected or extended the
    array at its edges would see the object mirrored beyond the face)."""
    zz, yy, xx = np.mgrid[0:14, 0:16, 0:12]
    mask = (zz - 3.0) ** 2 + (yy - 8.0) ** 2 + (xx - 11.0) ** 2 <= 30.0  # cut at z=0, x=11
    assert mask[0].any() and mask[:, :, -1].any()
    v1, f1 = mesh_mask(mask, (16.0, 16.0, 16.0), pad=1)
    v6, f6 = mesh_mask(mask, (16.0, 16.0, 16.0), pad=6)
    assert len(v1) == len(v6) and len(f1) == len(f6)
    assert _max_nearest(v1, v6) < 1e-3 and _max_nearest(v6, v1) < 1e-3  # nm (float32 blur)


def test_mesh_mask_refuses_empty_thin_and_flat_input_by_name():
    """mesh_mask names why it cannot surface: an empty mask, one too thin to cross the level
    after the blur (one voxel: peak (g0)^3 ~ 0.019 < 0.5), a mask that is not 3-D."""
    with pytest.raises(ValueError, match="mask is empty"):
        mesh_mask(np.zeros((4, 4, 4), bool), (16.0, 16.0, 16.0))
    one = np.zeros((5, 5, 5), bool)
    one[2, 2, 2] = True
    with pytest.raises(ValueError, match="too thin to surface"):
        mesh_mask(one, (16.0, 16.0, 16.0))
    with pytest.raises(ValueError, match="3-D"):
        mesh_mask(np.ones((4, 4), bool), (16.0, 16.0))


# --------------------------------------------------------------------------------------------
# cells.py


_CELLS_PARAMS = Params(working_voxel_nm=24.0, downsample_threshold=0.4, surface_sigma_vox=1.2,
                       surface_level=0.45, bbox_pad_vox=3)
_CELLS_OFFSET = (40.0, -16.0, 12.0)


@pytest.fixture(scope="module")
def crop_cells():
    """An 8 nm crop, 48^3 voxels: a ball (5) cut by the crop's y = 0 face, a box (9), a block of
    3x3x3 native voxels that is a single 24 nm working voxel (12: too thin to surface) and one
    native voxel (20: a 1/27 share, vanishes)."""
    zz, yy, xx = np.mgrid[0:48, 0:48, 0:48]
    cells = np.zeros((48, 48, 48), np.uint32)
    cells[(zz - 20.3) ** 2 + (yy - 6.0) ** 2 + (xx - 22.7) ** 2 <= 13.2 ** 2] = 5
    cells[33:44, 30:45, 5:19] = 9
    cells[3:6, 39:42, 39:42] = 12
    cells[45, 2, 45] = 20
    return cells


def _reference_mesh(cells: np.ndarray, cid: int, p: Params):
    """SPEC steps 2-3 on the whole working grid by numpy alone: the plain 3x3x3 block mean of
    the native mask (8 -> 24 nm) >= threshold, then mesh_mask with the parameters."""
    share = (cells == cid).reshape(16, 3, 16, 3, 16, 3).mean(axis=(1, 3, 5))
    whole = share >= p.downsample_threshold - 1e-9
    return mesh_mask(whole, (p.working_voxel_nm,) * 3, offset_nm=_CELLS_OFFSET,
                     sigma_vox=p.surface_sigma_vox, level=p.surface_level, pad=p.bbox_pad_vox)


def test_every_cell_is_meshed_as_the_spec_meshes_the_analysed_one(crop_cells):
    """cell_surfaces: each cell through SPEC steps 2-3 with the given parameters (working
    edge, threshold, sigma, level, pad), in the crop's physical frame; cells that vanish or are
    too thin to surface left out, and 0 (no cell) never meshed."""
    p = _CELLS_PARAMS
    out = cell_surfaces(crop_cells, (8.0, 8.0, 8.0), offset_nm=_CELLS_OFFSET, params=p)
    assert sorted(out) == [5, 9]  # 0 is no cell; 12 too thin and 20 vanish: left out
    for cid in (5, 9):
        ref_v, ref_f = _reference_mesh(crop_cells, cid, p)
        v, f = out[cid]
        assert len(v) == len(ref_v) and len(f) == len(ref_f)
        assert _max_nearest(v, ref_v) < 1e-3 and _max_nearest(ref_v, v) < 1e-3


def test_the_pipeline_meshes_with_the_parameters_it_is_given(crop_cells):
    """analyze_crop, SPEC steps 2-3: the analysed cell's mesh is the block mean >= the given
    threshold on the given working grid, blurred by the given sigma and surfaced at the given
    level (each differs from its default here)."""
    p = _CELLS_PARAMS
    res = analyze_crop(crop_cells, crop_cells == 0, 8.0, offset_nm=_CELLS_OFFSET, cell_id=5,
                       params=p)
    ref_v, ref_f = _reference_mesh(crop_cells, 5, p)
    # The ball has blocks whose share lies in [0.4, 0.5): the threshold given matters.
    default_v, _ = _reference_mesh(crop_cells, 5, dataclasses.replace(p, downsample_threshold=0.5))
    assert len(default_v) != len(ref_v) or _max_nearest(default_v, ref_v) > 1.0
    assert len(res.vertices_nm) == len(ref_v) and len(res.faces) == len(ref_f)
    assert _max_nearest(res.vertices_nm, ref_v) < 1e-3
    assert _max_nearest(ref_v, res.vertices_nm) < 1e-3


@pytest.mark.parametrize("native", [8.0, 6.0, 16.0])
def test_every_cells_box_found_in_one_pass_gives_the_meshes_of_its_own_scan(crop_cells,
                                                                            monkeypatch, native):
    """cell_surfaces finds every cell's native box in one pass (find_objects) instead of one
    scan of the crop per cell; the meshes are those of the scan per cell (taken where the ids
    are too large for one pass), on a whole-number factor, a fractional one and no resampling."""
    import sitegen.analysis.cells as cells_module

    fast = cell_surfaces(crop_cells, (native,) * 3, offset_nm=_CELLS_OFFSET)
    monkeypatch.setattr(cells_module, "_native_boxes", lambda cells, ids: {})
    slow = cell_surfaces(crop_cells, (native,) * 3, offset_nm=_CELLS_OFFSET)
    assert sorted(fast) == sorted(slow) and len(fast) >= 2
    for cid in fast:
        np.testing.assert_array_equal(fast[cid][0], slow[cid][0])
        np.testing.assert_array_equal(fast[cid][1], slow[cid][1])


@pytest.mark.parametrize("renumbered", [False, True])
def test_each_cells_native_box_is_its_bounding_box(crop_cells, monkeypatch, renumbered):
    """_native_boxes: the bounding box of every id, read directly or, for large ids, after
    numbering them 1..n in slabs (here slabs of a few planes, so that boxes span several), with
    ids far beyond the direct reach and a float's (2**62 + id: compared as floats, uint64 ids
    against the int64 list numbered every cell alike)."""
    import sitegen.analysis.cells as cells_module

    cells = crop_cells.astype(np.uint64)
    if renumbered:
        cells[cells > 0] += np.uint64(2**62)
        monkeypatch.setattr(cells_module, "_SLAB_VOXELS", 5 * 48 * 48)
    ids = np.unique(cells[cells > 0])
    boxes = cells_module._native_boxes(cells, ids)
    assert sorted(boxes) == [int(i) for i in ids]
    for cid, box in boxes.items():
        where = np.argwhere(cells == cid)
        assert [(s.start, s.stop) for s in box] == list(zip(where.min(0), where.max(0) + 1))


def test_a_thin_cell_is_left_out_not_an_error():
    """cell_surfaces: a cell too thin to surface (one working voxel) is left out, the others
    are meshed."""
    cells = np.zeros((20, 20, 20), np.uint8)
    cells[4:14, 4:14, 4:14] = 2
    cells[17, 17, 17] = 3
    out = cell_surfaces(cells, (16.0, 16.0, 16.0))
    assert sorted(out) == [2]


def test_the_all_cells_mesh_of_the_analysed_cell_is_the_analysed_mesh(crop_cells):
    """cells docstring: every cell goes through the same steps as the analysed one, so the
    meshes line up with the analysed patch exactly. With a pad of 0 (no background added
    around the cell's box) the box faces leave the mesh open, and both must agree on that too."""
    p = Params(bbox_pad_vox=0)
    res = analyze_crop(crop_cells, crop_cells == 0, 8.0, offset_nm=_CELLS_OFFSET, cell_id=9,
                       params=p)
    v, f = cell_surfaces(crop_cells, (8.0, 8.0, 8.0), offset_nm=_CELLS_OFFSET, params=p)[9]
    np.testing.assert_array_equal(v, res.vertices_nm)
    np.testing.assert_array_equal(f, res.faces)


# --------------------------------------------------------------------------------------------
# pipeline.py: validate_inputs and analyze_crop's refusals


def _ok_crop():
    cells = np.zeros((6, 6, 6), np.uint8)
    cells[1:5, 1:5, 1:5] = 1
    return cells, cells == 0


@pytest.mark.parametrize("shape", [(1, 6, 6), (6, 6, 1)])
def test_a_crop_one_voxel_thin_is_refused(shape):
    """validate_inputs: at least 2 voxels along every axis."""
    cells = np.ones(shape, np.uint8)
    with pytest.raises(AnalysisError, match="at least 2 voxels along every axis"):
        validate_inputs(cells, cells == 0, 16.0, (0, 0, 0))


@pytest.mark.parametrize("ecs", [
    np.full((6, 6, 6), 2, np.uint8),           # integers beyond 0/1
    np.full((6, 6, 6), -1, np.int16),          # a negative integer
    np.zeros((6, 6, 6), np.float32),           # floats, even 0.0 / 1.0
])
def test_ecs_must_be_a_bool_or_0_1_mask(ecs):
    """validate_inputs: ecs is a bool mask, or integers 0 and 1; anything else is refused."""
    cells, _ = _ok_crop()
    with pytest.raises(AnalysisError, match="ecs must be a bool"):
        validate_inputs(cells, ecs, 16.0, (0, 0, 0))


def test_a_0_1_ecs_is_coerced_to_bool_and_a_scalar_voxel_to_three():
    """validate_inputs coerces: a 0/1 integer mask becomes bool, a scalar voxel edge (z, y, x)
    three equal edges, the offset a tuple of floats."""
    cells, ecs = _ok_crop()
    c, e, vox, off = validate_inputs(cells, ecs.astype(np.uint8), 8, [1, 2, 3])
    assert e.dtype == bool and np.array_equal(e, ecs)
    assert vox == (8.0, 8.0, 8.0) and off == (1.0, 2.0, 3.0)


@pytest.mark.parametrize("vox", [(16.0, 0.0, 16.0), (16.0, np.inf, 16.0), (np.nan, 16.0, 16.0),
                                 (16.0, 16.0), 0.0])
def test_voxel_size_must_be_three_finite_positive_numbers(vox):
    """validate_inputs: voxel_size_nm is three positive finite numbers (or one for all)."""
    cells, ecs = _ok_crop()
    with pytest.raises(AnalysisError, match="voxel_size_nm must be three positive numbers"):
        validate_inputs(cells, ecs, vox, (0, 0, 0))


@pytest.mark.parametrize("off", [(0.0, np.nan, 0.0), (np.inf, 0.0, 0.0), (0.0, 0.0), 5.0])
def test_offset_must_be_three_finite_numbers(off):
    """validate_inputs: offset_nm is three finite numbers (z, y, x)."""
    cells, ecs = _ok_crop()
    with pytest.raises(AnalysisError, match="offset_nm must be three finite numbers"):
        validate_inputs(cells, ecs, 16.0, off)


def test_a_cell_smaller_than_half_a_working_voxel_is_said_to_vanish():
    """analyze_crop: a named cell whose block mean stays below 0.5 everywhere (one 8 nm voxel
    is 1/8 of a 16 nm block) is refused with words saying it vanishes on the working grid."""
    cells = np.zeros((16, 16, 16), np.uint8)
    cells[2:12, 2:12, 2:12] = 1
    cells[14, 14, 14] = 2
    with pytest.raises(AnalysisError, match="cell 2 vanishes on the 16 nm working grid"):
        analyze_crop(cells, cells == 0, 8.0, cell_id=2)


def test_a_cell_too_thin_to_surface_is_named():
    """analyze_crop: a cell present on the working grid but too thin to cross the iso-level
    after the blur (one 16 nm voxel) is refused, naming the cell and the reason."""
    cells = np.zeros((10, 10, 10), np.uint8)
    cells[1:8, 1:8, 1:8] = 1
    cells[9, 9, 9] = 2
    with pytest.raises(AnalysisError, match="cell 2 cannot be surfaced: .*too thin to surface"):
        analyze_crop(cells, cells == 0, 16.0, cell_id=2)


@pytest.mark.parametrize("dtype", [np.int8, np.int64])
def test_the_ignore_label_minus_one_is_refused_as_a_negative_id(dtype):
    """validate_inputs: ids are 0 (no cell) or positive; -1, the usual 'ignore' label, is a
    negative id and is refused by name."""
    cells, ecs = _ok_crop()
    cells = cells.astype(dtype)
    cells[0, 0, 0] = -1
    with pytest.raises(AnalysisError, match=r"negative id \(-1\)"):
        validate_inputs(cells, ecs, 16.0, (0, 0, 0))


@pytest.fixture(scope="module")
def cut_ball(crop_cells):
    """Cell 5 of `crop_cells` analysed with the defaults: it is cut by the crop's y = 0 face, so
    its patch holds faces within sigma_d of a volume face (patch != curvature_kept)."""
    return analyze_crop(crop_cells, crop_cells == 0, 8.0, offset_nm=_CELLS_OFFSET, cell_id=5)


def test_submesh_defaults_to_the_patch_and_cuts_every_channel(cut_ball):
    """CropResult.submesh: default face mask = the patch; vertices renumbered; every per-vertex
    channel (H, robust H, d, g) restricted to the kept vertices, in vertex_index order."""
    res = cut_ball
    assert (res.patch & ~res.curvature_kept).any()  # the two masks differ here
    sub = res.submesh()
    used = np.unique(res.faces[res.patch])
    np.testing.assert_array_equal(sub["vertex_index"], used)
    assert len(sub["faces"]) == int(res.patch.sum())
    assert sub["faces"].max() == len(used) - 1
    np.testing.assert_array_equal(sub["vertices_nm"][sub["faces"]],
                                  res.vertices_nm[res.faces[res.patch]])
    for name in ("curvature", "curvature_robust", "protrusion", "gap"):
        np.testing.assert_array_equal(sub[name], getattr(res, name)[used])


def test_the_protrusion_trim_is_never_narrower_than_sigma_d(crop_cells, monkeypatch):
    """CropResult.deviation_kept: sigma_d widened by sqrt(N / N_published), never narrowed: a
    count below the published one keeps the trim at sigma_d, so deviation_kept equals
    curvature_kept."""
    from sitegen.analysis import pipeline
    from sitegen.analysis.protrusion import protrusion as real

    def fewer(*args, **kwargs):
        _, n, _ = real(*args, **kwargs)
        kwargs["iterations"] = max(1, n // 4)
        return real(*args, **kwargs)

    monkeypatch.setattr(pipeline, "protrusion", fewer)
    res = analyze_crop(crop_cells, crop_cells == 0, 8.0, offset_nm=_CELLS_OFFSET, cell_id=5)
    assert res.stats["protrusion_trim_nm"] == 60.0
    np.testing.assert_array_equal(res.deviation_kept, res.curvature_kept)
