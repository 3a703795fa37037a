"""Roughness and protrusion density (SPEC section 2) on phantoms whose answer is known.

The sinusoid's expected roughness is analytic: a Gaussian of sigma s keeps exp(-2 pi^2 s^2 / L^2)
of a ripple of wavelength L. Its amplitude is the one the meshed membrane really has, fitted by
least squares to the mesh's own vertices (the binary 8 nm mask does not hold a 24 nm cosine
exactly), so the test checks the smoothing, not the phantom's digitisation.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import ndimage
from skimage import measure

from sitegen.analysis import roughness as R
from sitegen.analysis.suite import SuiteParams
from sitegen.phantoms import make

P = SuiteParams()


def _rough(row):
    return [row[f"roughness_rms_nm_p{s:g}"] for s in P.roughness_scales_nm]


def test_axis_aligned_flat_membranes_have_no_roughness_and_no_extremes():
    # Exactly 0 where the blur runs on the voxels themselves (30 nm); at 60 and 120 nm it runs on
    # coarser blocks, whose box-and-Gaussian is Gaussian to within 1 % of a deviation (next
    # tests): measured 0.05 and 0.13 nm.
    ph = make("slabs", voxel_nm=8)
    row = R.membrane_topology(ph.cells, ph.ecs, (8, 8, 8), P)
    assert row["n_cells_included"] == 2
    assert row["roughness_rms_nm_p30"] < 1e-9
    assert max(_rough(row)) < 0.2
    assert row["protrusion_count"] == row["indentation_count"] == 0


def test_a_tilted_flat_membrane_stays_below_the_floor():
    # The staircase of a plane tilted to the grid is all a flat membrane can show: measured
    # 0.12, 0.20 and 0.44 nm at 30, 60 and 120 nm.
    ph = make("tilted_slab", voxel_nm=8)
    row = R.membrane_topology(ph.cells, ph.ecs, (8, 8, 8), P)
    print("\ntilted slab roughness (nm):", [round(v, 3) for v in _rough(row)])
    assert max(_rough(row)) < 0.6
    assert row["protrusion_count"] == row["indentation_count"] == 0


def _mesh_amplitude(ph, wavelength):
    f = ndimage.gaussian_filter((ph.cells == 1).astype(np.float32), R.SURFACE_SIGMA_VOX,
                                mode="nearest")
    verts, _, _, _ = measure.marching_cubes(f, 0.5, spacing=(8.0, 8.0, 8.0))
    top = verts[verts[:, 0] > ph.truth["membrane_z_nm"] - 3 * ph.truth["amplitude_nm"]]
    x = top[:, 2] + 4.0                      # voxel-centre frame to the crop's corner
    a = np.c_[np.ones_like(x), np.cos(2 * np.pi * x / wavelength), np.sin(2 * np.pi * x / wavelength)]
    coef, *_ = np.linalg.lstsq(a, top[:, 0], rcond=None)
    return math.hypot(coef[1], coef[2])


def test_a_sinusoid_is_attenuated_as_a_gaussian_of_the_scale():
    lam = 480.0
    ph = make("wavy_slab", amplitude_nm=24, wavelength_nm=lam, thickness_nm=320, width_nm=960,
              above_nm=480, voxel_nm=8)
    row = R.membrane_topology(ph.cells, ph.ecs, (8, 8, 8), P)
    amp = _mesh_amplitude(ph, lam)

    def keep(s):
        return math.exp(-2 * math.pi ** 2 * s ** 2 / lam ** 2)

    s0 = R.SURFACE_SIGMA_VOX * 8.0
    for s, got in zip(P.roughness_scales_nm, _rough(row)):
        expected = amp * (1 - keep(s) / keep(s0)) / math.sqrt(2)
        print(f"\ns = {s:g} nm: roughness {got:.2f} nm, Gaussian attenuation {expected:.2f} nm")
        # At 30 nm the ripple's 1.1 nm is near the tilted-plane floor. At 60 and 120 nm the
        # measured misses are -5.9 % and +5.7 % (printed); 10 % bounds them, and still fails a
        # smoothing scale 10 % too wide, which moves the 60 nm figure by +18 % (the expected
        # value's 1 - keep(s) / keep(s0) at s = 66 against 60 nm, for this wavelength).
        if s >= 60:
            assert got == pytest.approx(expected, rel=0.10)


def test_every_microvillus_tip_away_from_the_faces_is_one_protrusion():
    ph = make("microvilli", voxel_nm=8)
    row = R.membrane_topology(ph.cells, ph.ecs, (8, 8, 8), P)
    extent = np.asarray(ph.cells.shape) * 8.0
    # Extremes are looked for farther than 1.5 s from every face (Methods section 10), written
    # here rather than read from R.TRIM_SCALES, so that a change of that constant is caught.
    band = 1.5 * P.protrusion_smoothing_nm
    tips = [np.array([ph.truth["tip_z_nm"], y, x]) for y, x in ph.truth["axes_yx_nm"]]
    inside = [t for t in tips if np.minimum(t, extent - t).min() > band]
    assert len(inside) >= 1
    assert row["protrusion_count"] == len(inside)
    # The density is the count over the membrane it was counted on, which the row states: the
    # membrane farther than the band from every face, a part of the whole.
    assert row["protrusion_density_per_um2"] == pytest.approx(
        row["protrusion_count"] / row["extrema_area_um2"], rel=1e-12)
    assert 0 < row["extrema_area_um2"] < row["total_ecs_surface_nm2"] / 1e6


def test_a_dimple_is_one_indentation():
    ph = make("dimple", voxel_nm=8)
    row = R.membrane_topology(ph.cells, ph.ecs, (8, 8, 8), P)
    assert row["indentation_count"] == 1 and row["protrusion_count"] == 0


def test_a_shallow_ripple_has_no_extreme_above_the_amplitude():
    # A 12 nm ripple of 480 nm keeps about 8 nm of deviation from the 200 nm smoothing: below
    # the 10 nm threshold, so no protrusion or indentation is counted.
    ph = make("wavy_slab", amplitude_nm=12, wavelength_nm=480, thickness_nm=320, width_nm=960,
              above_nm=480, voxel_nm=8)
    row = R.membrane_topology(ph.cells, ph.ecs, (8, 8, 8), P)
    assert row["protrusion_count"] == row["indentation_count"] == 0


@pytest.mark.parametrize("pad, sigma", [
    ([(5, 7), (0, 3), (9, 0)], (1.5, 1.5, 1.5)),      # a face without padding: `nearest` there
    ([(17, 17), (17, 17), (17, 17)], (3.75, 3.75, 3.75)),
    ([(4, 4), (6, 2), (0, 0)], (1.2, 2.6, 0.0)),      # an axis left unblurred
])
def test_the_padded_gaussian_is_the_gaussian_of_the_padded_core_to_the_bit(pad, sigma):
    # Padding each axis just before its own pass must change nothing, not even the last bit:
    # the roughness and the surfaces are then those of the plain blur of the padded box.
    rng = np.random.default_rng(2)
    core = rng.uniform(size=(23, 19, 29)) > 0.6
    expected = ndimage.gaussian_filter(np.pad(core.astype(np.float32), pad), sigma=sigma,
                                       mode="nearest", truncate=4.0)
    got = R._padded_gaussian(core, pad, sigma)
    assert got.dtype == np.float32 and got.shape == expected.shape
    assert np.array_equal(got, expected)


def test_the_coarse_blur_is_the_block_mean_blurred_as_the_docstring_says():
    # An independent reading of _blurred's contract: block means of the indicator (blocks of m
    # voxels from voxel 0; a partial last block completed with its face voxels), zeros around
    # the region's blocks as far as the blur reaches, `nearest` beyond the array, and the
    # Gaussian whose variance plus the box's m^2 / 12 is the asked one.
    rng = np.random.default_rng(5)
    labels = rng.integers(0, 3, size=(37, 29, 41))
    labels[20:, 10:, 30:] = 2                       # the cell runs into the far faces
    region = (slice(12, 37), slice(8, 29), slice(25, 41))
    vox = np.array([8.0, 8.0, 16.0])
    scale = 60.0
    field, m, origin = R._blurred(labels, 2, region, scale, vox)
    assert list(m) == [2, 2, 1]
    shape = np.array(labels.shape)
    blocks = -(-shape // m)
    ind = np.pad(labels == 2, [(0, b * k - n) for b, k, n in zip(blocks, m, shape)], mode="edge")
    lo = np.array([r.start for r in region]) // m
    hi = -(-np.array([r.stop for r in region]) // m)
    means = np.zeros(blocks)
    for j in itertools.product(*(range(a, b) for a, b in zip(lo, hi))):
        block = ind[tuple(slice(i * k, (i + 1) * k) for i, k in zip(j, m))]
        means[j] = block.mean()
    sigma = np.sqrt((scale / vox) ** 2 - m**2 / 12.0) / m
    reach = np.ceil(4.0 * sigma).astype(int) + 1
    a, b = np.maximum(lo - reach, 0), np.minimum(hi + reach, blocks)
    expected = ndimage.gaussian_filter(means[tuple(slice(i, k) for i, k in zip(a, b))],
                                       sigma=sigma, mode="nearest", truncate=4.0)
    np.testing.assert_allclose(field, expected, rtol=0, atol=1e-6)   # float32 against float64
    np.testing.assert_array_equal(origin, a * m + (m - 1) / 2.0)


def test_local_extrema_equal_a_brute_force_search():
    rng = np.random.default_rng(4)
    pts = rng.uniform(0, 1000, size=(400, 3))
    vals = rng.normal(10, 6, size=400)
    vals[::50] = vals[1::50]              # some ties
    got = set(R.local_extrema(pts, vals, 10.0, 100.0))
    expected = set()
    for i in range(len(pts)):
        ball = np.flatnonzero(np.linalg.norm(pts - pts[i], axis=1) <= 100.0)
        largest = all(vals[i] > vals[j] or (vals[i] == vals[j] and i <= j) for j in ball)
        if largest and vals[i] - vals[ball].min() > 10.0:
            expected.add(i)
    assert got == expected and expected


def test_local_extrema_on_a_membrane_equal_a_brute_force_search():
    # A membrane-like case: a sheet of vertices 8 nm apart carrying smooth bumps, rounded to
    # whole nm so that many heads tie. Most heads are then outranked by a neighbouring head,
    # the shortcut the search takes before it reads whole balls; the extremes must be those of
    # a search over every point's ball.
    from scipy.spatial import cKDTree

    g = np.arange(0.0, 1000.0, 8.0)
    y, x = np.meshgrid(g, g, indexing="ij")
    z = 3.0 * np.sin(x / 37.0) * np.cos(y / 53.0)          # a ripple in z, not flat
    pts = np.column_stack([z.ravel(), y.ravel(), x.ravel()])
    rng = np.random.default_rng(7)
    centres = rng.uniform(0, 1000, size=(12, 2))
    vals = np.zeros(len(pts))
    for cy, cx in centres:
        vals += 30.0 * np.exp(-((pts[:, 1] - cy) ** 2 + (pts[:, 2] - cx) ** 2) / (2 * 60.0**2))
    vals = np.round(vals + rng.normal(0, 0.4, len(pts)))
    tree = cKDTree(pts)
    expected = set()
    for i, ball in enumerate(tree.query_ball_point(pts, 100.0)):
        ball = np.asarray(ball)
        rivals = (vals[ball] > vals[i]) | ((vals[ball] == vals[i]) & (ball < i))
        if not rivals.any() and vals[i] - vals[ball].min() > 10.0:
            expected.add(i)
    got = R.local_extrema(pts, vals, 10.0, 100.0)
    assert list(got) == sorted(got) and set(got) == expected and len(expected) >= 5


def test_a_smooth_ball_has_no_extremes_and_reads_its_curvature_shift():
    # A ball of radius R smoothed at s shrinks by about s^2 / R (its mesh, already smoothed at
    # the surface's sigma0, by sigma0^2 / R): every vertex deviates by (s^2 - sigma0^2) / R,
    # 20 nm at 120 nm for R = 700 nm. That is the roughness; no vertex stands out of its
    # neighbourhood, so no protrusion or indentation is counted although all exceed 10 nm.
    r = 700.0
    ph = make("sphere", radius_nm=r, margin_nm=400, voxel_nm=8)
    row = R.membrane_topology(ph.cells, ph.ecs, (8, 8, 8), P)
    s0 = R.SURFACE_SIGMA_VOX * 8.0
    for s, got in zip(P.roughness_scales_nm, _rough(row)):
        assert got == pytest.approx((s * s - s0 * s0) / r, rel=0.05), s
    assert row["protrusion_count"] == row["indentation_count"] == 0


def test_anisotropic_voxels_measure_the_same_ripple():
    # The same 24 nm ripple with 4 nm voxels across it: the face band is measured in nm per
    # axis, so the same membrane is kept (measured 4.35 vs 4.17 nm at 60, 12.8 vs 12.9 at 120).
    iso = make("wavy_slab", amplitude_nm=24, wavelength_nm=480, thickness_nm=320, width_nm=960,
               above_nm=480, voxel_nm=8)
    aniso = make("wavy_slab", amplitude_nm=24, wavelength_nm=480, thickness_nm=320, width_nm=960,
                 above_nm=480, voxel_nm=(8, 8, 4))
    a = R.membrane_topology(iso.cells, iso.ecs, (8, 8, 8), P)
    b = R.membrane_topology(aniso.cells, aniso.ecs, (8, 8, 4), P)
    # The 6 % is a measured bound (4.3 % at 60 nm), not a derived one. What it guards: a face
    # band counted in voxels rather than in nm would be half as wide across x on the finer
    # grid, and measure another part of the membrane.
    for s in (60, 120):
        assert b[f"roughness_rms_nm_p{s}"] == pytest.approx(a[f"roughness_rms_nm_p{s}"], rel=0.06)
    # A ripple's crest is a ridge, not a peak: no vertex is the one largest deviation within
    # 100 nm along it, so neither grid counts a protrusion, and the finer grid adds none.
    assert a["protrusion_density_per_um2"] == b["protrusion_density_per_um2"] == 0.0
    assert a["extrema_area_um2"] > 0 and b["extrema_area_um2"] > 0


def test_a_cell_that_vanishes_at_a_scale_is_left_out_of_it():
    # A 144 nm cube disappears when blurred at 120 nm (its blurred mask stays below 0.5): it
    # has no smoothed surface there, so it adds nothing to that scale instead of a clipped value.
    cells = np.zeros((100, 100, 100), np.uint32)      # 800 nm: the cube is far from the faces
    cells[41:59, 41:59, 41:59] = 1
    row = R.membrane_topology(cells, cells == 0, (8, 8, 8),
                              SuiteParams(min_cell_volume_nm3=1.0))
    assert row["roughness_rms_nm_p30"] > 0
    assert math.isnan(row["roughness_rms_nm_p120"])
    assert math.isnan(row["protrusion_density_per_um2"]) and math.isnan(row["protrusion_count"])


def test_deviation_of_a_plane_is_its_exact_offset():
    # A half-space indicator; points at known heights above and below its face.
    mask = np.zeros((400, 16, 16), bool)
    mask[:200] = True                      # face between voxel rows 199 and 200: z = 199.5 voxels
    z = 199.5 + np.array([0.0, 1.5, -2.5, 12.0, -20.0])
    pts = np.c_[z, np.full(5, 10.0), np.full(5, 10.0)]
    # Within 1 % of the offset (plus 0.05 nm): the blur on coarse blocks is a box composed with
    # a Gaussian of the same variance, not a Gaussian exactly.
    for s in (16.0, 30.0, 120.0):
        d = R.deviation_from_smoothed(mask, pts, s, np.array([4.0, 4.0, 4.0]))
        assert d == pytest.approx((z - 199.5) * 4.0, rel=0.01, abs=0.05), s


def test_deviation_far_from_a_curved_surface_is_its_distance_to_it():
    # Beyond |d| = 1.64 s (f_s outside [NEAR_F, 1 - NEAR_F]) the plane model no longer holds
    # and d is the distance to the smoothed surface's mesh. On a ball of 300 nm blurred at
    # 60 nm, whose 0.5 level set has the exact radius r05 (non-central chi-square,
    # smoothed_surface.radial_reference), points 2-3 s off it along three directions are
    # within 2 % of rho - r05: measured 0.9 % at worst (4 nm voxels digitise the ball; the
    # smoothed mesh is cut on 20 nm blocks). The plane model there errs by up to 44 % (it
    # reads a curved field as a flat one), so a switch moved outward is caught.
    from smoothed_surface import radial_reference

    v, radius, s, n = 4.0, 300.0, 60.0, 200
    c = (n - 1) / 2
    z, y, x = np.ogrid[:n, :n, :n]
    mask = ((z - c) ** 2 + (y - c) ** 2 + (x - c) ** 2) * v * v <= radius**2
    r05 = 1.0 / radial_reference("sphere", radius, s)
    rho = r05 + np.array([-2.5, -2.0, 2.0, 2.5, 3.0]) * s
    dirs = np.array([[1.0, 0.0, 0.0], [0.6, 0.8, 0.0], [0.48, 0.6, 0.64]])
    pts = np.concatenate([c + np.outer(rho, u) / v for u in dirs])
    expected = np.tile(rho - r05, len(dirs))
    d = R.deviation_from_smoothed(mask, pts, s, np.array([v, v, v]))
    assert d == pytest.approx(expected, rel=0.02)


def test_a_crop_without_ecs_or_without_large_cells_gives_nan_not_a_crash():
    cells = np.zeros((30, 30, 30), np.uint32)
    cells[:, :, :15] = 1
    cells[:, :, 15:] = 2
    row = R.membrane_topology(cells, np.zeros(cells.shape, bool), (8, 8, 8), P)
    assert row["n_cells_considered"] == 2 and row["n_cells_included"] == 0
    assert all(math.isnan(v) for v in _rough(row))
    assert math.isnan(row["protrusion_density_per_um2"]) and math.isnan(row["protrusion_count"])
    tiny = np.zeros((30, 30, 30), np.uint32)
    tiny[10:13, 10:13, 10:13] = 5                   # 27 voxels: below the volume cut
    row = R.membrane_topology(tiny, tiny == 0, (8, 8, 8), P)
    assert row["n_cells_included"] == 0 and math.isnan(row["roughness_rms_nm_p60"])


def test_the_surface_sigma_is_the_configured_one():
    # A smoother surface (2.5 voxels instead of 1.5) is closer to its own 30 nm smoothing: for
    # the 24 nm ripple the Gaussian attenuation predicts 0.041 instead of 0.063 of the amplitude.
    ph = make("wavy_slab", amplitude_nm=24, wavelength_nm=480, thickness_nm=320, width_nm=960,
              above_nm=480, voxel_nm=8)
    narrow = R.membrane_topology(ph.cells, ph.ecs, (8, 8, 8), P, surface_sigma_vox=1.5)
    wide = R.membrane_topology(ph.cells, ph.ecs, (8, 8, 8), P, surface_sigma_vox=2.5)
    # The prediction: the surface keeps A exp(-2 pi^2 s0^2 / l^2) of the ripple, the 30 nm
    # smoothing A exp(-2 pi^2 30^2 / l^2), and the RMS of their difference is that amplitude
    # over sqrt(2): 1.05 nm at s0 = 12 nm, 0.69 nm at 20 nm. Within 8 %: the staircase of the
    # 8 nm mask adds its own small ripple (measured +1.9 % and -3.5 %).
    k = 2 * np.pi**2 / 480.0**2
    for row, s0 in ((narrow, 12.0), (wide, 20.0)):
        predicted = 24.0 * (np.exp(-k * s0**2) - np.exp(-k * 30.0**2)) / np.sqrt(2)
        assert row["roughness_rms_nm_p30"] == pytest.approx(predicted, rel=0.08), s0


def test_ecs_facing_membrane_does_not_depend_on_the_parity_of_its_voxel_index():
    """The suite's membrane is Metric 8's ECS-facing rule (an ECS voxel centre within one voxel,
    max-norm). A cell whose top is covered on one half by a one-voxel sheet of another cell has
    its ECS 1.5 voxels away there (not facing) and 0.5 voxel away on the other half (facing).
    Moving the whole scene up one voxel must not change the facing area: rounding the half-voxel
    vertices of a flat face first (to the even index) used to count the covered half on one
    parity only, doubling the area. The sheet itself is below the minimum cell volume."""
    size = 40
    areas = []
    for k in (20, 21):
        cells = np.zeros((size + 2, size, size), np.int32)
        cells[:k] = 1
        cells[k, :, : size // 2] = 2
        ecs = cells == 0
        row = R.membrane_topology(cells, ecs, (8.0, 8.0, 8.0), P)
        assert row["n_cells_included"] == 1
        areas.append(row["total_ecs_surface_nm2"])
    print(f"\nECS-facing area at z = 19.5 and 20.5 voxels: {areas[0]:.0f}, {areas[1]:.0f} nm^2")
    # The same mesh translated by one voxel: equal to rounding (1e-9 relative).
    assert areas[0] == pytest.approx(areas[1], rel=1e-9)
    # And the area itself, counted by hand. The cell's top is flat (the sheet is another cell),
    # its vertices on the voxel-centre grid, each holding one voxel face (64 nm^2) of area. Kept:
    # vertices more than FACE_TRIM_VOX = 2 voxels from a crop face measured from the voxel-centre
    # grid, so x and y in 2..37 (36 each); facing: x >= 19, within one voxel of the first ECS
    # voxel beside the sheet (x = 20), so 19 columns. 36 x 19 voxel faces; the covered half,
    # counted as well, would be 36 x 36.
    assert R.FACE_TRIM_VOX == 2
    assert areas[0] == pytest.approx(36 * 19 * 64.0, rel=1e-9)


def test_vertex_areas_are_a_third_of_each_adjacent_face_and_zero_for_a_lone_vertex():
    """Each vertex holds a third of the area of every face it belongs to; a vertex of no face (the
    last one here) holds none, and the array still has one entry per vertex."""
    verts = np.array([[0, 0, 0], [4, 0, 0], [0, 3, 0], [0, 0, 5], [9, 9, 9]], float)
    faces = np.array([[0, 1, 2], [0, 1, 3]])
    areas = R._vertex_areas(verts, faces)
    first, second = 0.5 * 4 * 3, 0.5 * 4 * 5          # right triangles: 6 and 10
    np.testing.assert_allclose(areas, [(first + second) / 3, (first + second) / 3, first / 3,
                                       second / 3, 0.0], rtol=1e-15)


@pytest.mark.parametrize("m", [(8, 8, 4), (7, 7, 7), (3, 1, 5)])
def test_block_counts_are_the_blocks_true_voxels_past_one_byte(m):
    """Each block's count of True voxels, by a plain loop over the blocks. Blocks of 256 and 343
    voxels, all True, count 256 and 343: a count that no longer fits a byte must not wrap."""
    from sitegen.analysis import roughness as R

    rng = np.random.default_rng(7)
    c = (2, 3, 2)
    inside = rng.uniform(size=tuple(a * k for a, k in zip(c, m))) > 0.3
    inside[:m[0], :m[1], :m[2]] = True                       # one full block
    got = R._block_counts(inside, np.array(m))
    expected = np.zeros(c, dtype=np.int64)
    for j in np.ndindex(*c):
        expected[j] = inside[tuple(slice(i * k, (i + 1) * k) for i, k in zip(j, m))].sum()
    assert expected[0, 0, 0] == np.prod(m)
    np.testing.assert_array_equal(np.asarray(got, dtype=np.int64), expected)


@pytest.mark.parametrize("vox,scale", [((8.0, 8.0, 8.0), 30.0), ((8.0, 8.0, 16.0), 48.0),
                                       ((8.0, 8.0, 8.0), 60.0)])
def test_a_cells_deviation_is_that_of_its_indicator_in_the_whole_crop(vox, scale):
    """_cell_deviation's contract: deviation_from_smoothed of the cell's indicator over the
    whole crop (no box, no band, no mask), whatever blur band and fallbacks it uses inside.
    At (8, 8, 16) nm and 48 nm the blur coarsens x and y by 2 but not z: a band there would
    read a spline prefiltered on a truncated field."""
    from sitegen.analysis import roughness as R

    rng = np.random.default_rng(11)
    shape = (40, 44, 36)
    z, y, x = np.indices(shape)
    cells = np.zeros(shape, dtype=np.int32)
    cells[(z - 18) ** 2 / 100 + (y - 22) ** 2 / 144 + (x - 17) ** 2 / 64 < 1] = 3
    cells[(z > 30) & (y > 5) & (y < 20)] = 5                 # a slab on the far face
    cid = 3
    bbox = R._bounding_boxes(cells)[cid]
    mask = cells[bbox] == cid
    # Points on and near the cell's membrane, and a few well outside it (plane model's far end).
    pts = np.argwhere(mask ^ np.pad(mask, 1)[2:, 1:-1, 1:-1]).astype(float)
    pts += np.array([b.start for b in bbox]) + rng.uniform(-0.5, 0.5, size=pts.shape)
    pts = pts[::3]
    if vox[2] == vox[0]:    # (far points make the banded reading fall back to the whole field)
        pts = np.vstack([pts, [[18.0, 22.0, 2.0], [3.0, 40.0, 30.0]]])
    vox = np.array(vox)
    expected = R.deviation_from_smoothed(cells == cid, pts, scale, vox)
    got = R._cell_deviation(cells, cid, bbox, pts, scale, vox, mask)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)
