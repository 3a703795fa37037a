"""Tests added by a mutation review of curvature.py and protrusion.py (SPEC section 1, steps 4-6).

Each test pins a rule that a small change of the code (a mutant) broke without any other test of
the analysis failing. Expected values are analytic answers on hand-built meshes (a square
bipyramid, a regular tetrahedron, a collinear strip, a triangulated grid) or an independent
computation (a breadth-first search), never the code's own output.

The square bipyramid used below: apex and antipode at +-a on the first axis, a square equator of
circumradius b in the other two, eight faces wound outward. By its symmetries every vertex normal
is exactly an axis vector, so the apex's normal is exactly perpendicular to the four equatorial
normals and opposite to the antipode's. With s^2 = 2 a^2 + b^2 (by hand):

* every face has |cross| = b s, so every barycentric vertex area is A = 4 (b s / 2) / 3 = 2 b s / 3;
* apex: each of its 4 edges has both opposite angles gamma with cot gamma = b / s, so
  (L V)_apex = (b / s) sum (p - q_k) = (4 a b / s) e_apex and H_apex = 3 a / s^2;
* equator: edges to the apices have weight b / s, edges along the equator a^2 / (b s), so
  (L V)_q = 2 (a^2 + b^2) / s e_q and H_q = 3 (a^2 + b^2) / (2 b s^2).

With a = 2 b: s = 3 b, H_apex = 2 / (3 b), H_q = 5 / (6 b); b = 50 nm gives 1/75 and 1/60 per nm
(a = b is the regular octahedron, H = 1/R at every vertex, as it must be).
"""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from sitegen.analysis import curvature
from sitegen.analysis.protrusion import (calibrated_iterations, protrusion, published_iterations,
                                         step_variance_nm2)

B_NM = 50.0
H_APEX = 2.0 / (3.0 * B_NM)  # 1/75 per nm
H_EQUATOR = 5.0 / (6.0 * B_NM)  # 1/60 per nm
# Float64 arithmetic on coordinates that are exact in binary (0, +-50, +-100): a few ulps of
# H ~ 1e-2 per nm; 1e-12 relative leaves summation order only.
RTOL = 1e-12


def _bipyramid(b: float = B_NM):
    a = 2.0 * b
    v = np.array([[a, 0, 0], [-a, 0, 0], [0, b, 0], [0, 0, b], [0, -b, 0], [0, 0, -b]], float)
    eq = [2, 3, 4, 5]
    faces = []
    for k in range(4):
        q0, q1 = eq[k], eq[(k + 1) % 4]
        faces += [[0, q0, q1], [1, q1, q0]]
    return v, np.array(faces)


def _tetrahedron(h: float = 10.0):
    """Regular tetrahedron of edge h centred on the origin, wound outward, radial unit normals."""
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) * h / np.sqrt(8)
    f = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    return v, f, v / np.linalg.norm(v, axis=1)[:, None]


def _grid(n: int = 6):
    """A regular n x n vertex grid in the plane, each square split along the same diagonal."""
    idx = np.arange(n * n).reshape(n, n)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    return np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])


# --------------------------------------------------------------------------------------------
# curvature.py: input checks


def test_face_indices_must_lie_within_the_vertex_array():
    """An index equal to V (one past the end) or negative (numpy would wrap it to the end of the
    array) is refused, not read as another vertex."""
    v, f = _bipyramid()
    with pytest.raises(ValueError, match="faces index vertices 0..5, got indices 0..6"):
        curvature.cotan_mean_curvature(v, np.vstack([f, [[0, 2, 6]]]))
    with pytest.raises(ValueError, match="faces index vertices 0..5"):
        curvature.vertex_normals(v, np.vstack([f, [[0, 2, -1]]]))


def test_given_terms_must_be_cotan_terms_of_this_mesh():
    """``terms=`` takes only a CotanTerms (a bare tuple is refused with TypeError) whose three
    arrays all match the mesh (an area array of another length is refused)."""
    v, f = _bipyramid()
    t = curvature.cotan_terms(v, f)
    for fn in (curvature.cotan_mean_curvature, curvature.robust_mean_curvature):
        with pytest.raises(TypeError, match="terms must come from cotan_terms"):
            fn(v, f, terms=tuple(t))
        with pytest.raises(ValueError, match="terms are for a mesh of"):
            fn(v, f, terms=curvature.CotanTerms(t.lv, t.area[:-1], t.normal))


def test_given_terms_are_used_not_recomputed(monkeypatch):
    """The pipeline computes the cotangent terms once and hands them to both estimators: with
    ``terms=`` given, neither estimator goes over the faces again (the face geometry is not
    recomputed), and the answer is the one the terms carry (the bipyramid's by hand)."""
    v, f = _bipyramid()
    t = curvature.cotan_terms(v, f)

    def refuse(*args, **kwargs):
        raise AssertionError("face geometry recomputed although terms were given")

    monkeypatch.setattr(curvature, "_face_geometry", refuse)
    expected = [H_APEX, H_APEX] + [H_EQUATOR] * 4
    np.testing.assert_allclose(curvature.cotan_mean_curvature(v, f, terms=t), expected, rtol=RTOL)
    np.testing.assert_allclose(curvature.robust_mean_curvature(v, f, radius_nm=0.0, terms=t),
                               expected, rtol=RTOL)


def test_a_vertex_no_face_uses_has_a_zero_normal():
    """vertex_normals: an unused vertex gets the zero vector (docstring), not 0/0 = NaN, and the
    used ones are the bipyramid's axis normals."""
    v, f = _bipyramid()
    n = curvature.vertex_normals(np.vstack([v, [[7.0, 7.0, 7.0]]]), f)
    np.testing.assert_array_equal(n[-1], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(n[:6], [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, 0, 1], [0, -1, 0],
                                       [0, 0, -1]], atol=1e-15)


# --------------------------------------------------------------------------------------------
# curvature.py: the robust estimator on the bipyramid


def test_zero_support_is_the_one_ring_estimate_by_radius_or_rings():
    """rho = 0, given as ``radius_nm=0`` or as ``rings=0``, is allowed and pools nothing: each
    vertex keeps its own (L V)_i . n_i / (2 A_i), here the bipyramid's hand values; flipping the
    winding flips every sign."""
    v, f = _bipyramid()
    expected = np.array([H_APEX, H_APEX] + [H_EQUATOR] * 4)
    for kw in ({"radius_nm": 0.0}, {"rings": 0}):
        np.testing.assert_allclose(curvature.robust_mean_curvature(v, f, **kw), expected,
                                   rtol=RTOL)
        np.testing.assert_allclose(curvature.robust_mean_curvature(v, f[:, ::-1], **kw),
                                   -expected, rtol=RTOL)


def test_pooling_leaves_out_exactly_perpendicular_normals():
    """The ball pools only vertices whose normal faces the same way, n_j . n_i > 0 strictly. On
    the bipyramid every other vertex is exactly perpendicular (dot 0) or opposite (dot -1), so even
    a ball holding the whole mesh (rho = 1000 nm, diameter 200 nm) leaves each vertex its own
    value. Pooling the perpendicular ones too would give the apex (I_p + 4 I_q) / (2 * 5 A) =
    2 / (125 b) = 0.016 per nm instead of 1/75."""
    v, f = _bipyramid()
    expected = np.array([H_APEX, H_APEX] + [H_EQUATOR] * 4)
    h = curvature.robust_mean_curvature(v, f, radius_nm=1000.0)
    np.testing.assert_allclose(h, expected, rtol=RTOL)


def test_rings_radius_and_pooled_are_checked():
    """rings must be a plain integer (True is not 1 ring), radius_nm a number >= 0 (NaN is not),
    pooled a (V,) mask."""
    v, f = _bipyramid()
    with pytest.raises(ValueError, match="rings must be an integer >= 0, got True"):
        curvature.robust_mean_curvature(v, f, rings=True)
    with pytest.raises(ValueError, match="radius_nm must be >= 0, got nan"):
        curvature.robust_mean_curvature(v, f, radius_nm=float("nan"))
    with pytest.raises(ValueError, match=r"pooled must be a \(6,\) bool mask"):
        curvature.robust_mean_curvature(v, f, radius_nm=10.0, pooled=np.ones(5, bool))


# --------------------------------------------------------------------------------------------
# curvature.py: ring neighbourhoods


def _bfs_rings(faces, n_vertices, rings):
    nbr = [set() for _ in range(n_vertices)]
    for a, b, c in faces.tolist():
        for i, j in ((a, b), (b, c), (c, a)):
            nbr[i].add(j)
            nbr[j].add(i)
    out = []
    for s in range(n_vertices):
        dist = {s: 0}
        todo = deque([s])
        while todo:
            i = todo.popleft()
            if dist[i] == rings:
                continue
            for j in nbr[i]:
                if j not in dist:
                    dist[j] = dist[i] + 1
                    todo.append(j)
        out.append(sorted(dist))
    return out


@pytest.mark.parametrize("rings", [0, 1, 2, 3])
def test_ring_matrix_is_the_k_hop_neighbourhood_of_every_vertex(rings):
    """Row i of ring_matrix holds exactly the vertices within ``rings`` edges of i, the diagonal
    always set and every stored entry 1 (a pattern, not path counts), for every vertex of a
    6 x 6 grid, boundary and corners included (an edge on the boundary is wound one way only),
    against a breadth-first search on the undirected edge graph. rings = 0 is the identity."""
    faces = _grid(6)
    ring = curvature.ring_matrix(faces, 36, rings)
    expected = _bfs_rings(faces, 36, rings)
    for i in range(36):
        assert ring[i].indices.tolist() == expected[i], i
    assert np.all(ring.data == 1)


# --------------------------------------------------------------------------------------------
# curvature.py: sign calibration


def test_curvature_sign_reads_the_median_of_the_finite_values():
    """The factor is the sign of the median of the finite values: NaN (vertices without area) is
    ignored, and one strongly concave vertex among convex ones does not turn it (the mean of
    [-10, 1, 2, nan] is negative, its finite median 1)."""
    assert curvature.curvature_sign([np.nan, 1.0, 2.0]) == 1
    assert curvature.curvature_sign([-10.0, 1.0, 2.0, np.nan]) == 1
    assert curvature.curvature_sign([10.0, -1.0, -2.0]) == -1


def test_calibrate_sign_refuses_anything_but_params():
    with pytest.raises(TypeError, match="params must be a sitegen.analysis.params.Params"):
        curvature.calibrate_sign({"calibration_radius_nm": 400.0})


# --------------------------------------------------------------------------------------------
# protrusion.py: iteration counts


def test_published_count_rounds_to_nearest_and_is_at_least_one():
    """N = round(sigma^2 / (2 h^2 lambda)), at least 1. Values by hand: 3600 / 240.25 = 14.98 -> 15
    (not floored to 14); 3600 / 289 = 12.46 -> 12 (not raised to 13); 3600 / (2 * 256 * 0.25) =
    28.1 -> 28 (lambda in the denominator); 1 / 10000 -> 1 (never 0)."""
    assert published_iterations(60.0, 15.5, 0.5) == 15
    assert published_iterations(60.0, 17.0, 0.5) == 12
    assert published_iterations(60.0, 16.0, 0.25) == 28
    assert published_iterations(1.0, 100.0, 0.5) == 1


def test_calibrated_count_rounds_to_nearest_and_is_at_least_one():
    """N = round(sigma^2 / (c lambda s^2)), at least 1. By hand: 3600 / (0.72 * 0.5 * 130) =
    76.92 -> 77 (not floored to 76); with c = 1: 3600 / 65 = 55.38 -> 55; 1 / (0.5 * 300) -> 1."""
    assert calibrated_iterations(60.0, 130.0, 0.5, efficiency=0.72) == 77
    assert calibrated_iterations(60.0, 130.0, 0.5) == 55
    assert calibrated_iterations(1.0, 300.0, 0.5) == 1


# --------------------------------------------------------------------------------------------
# protrusion.py: the step variance s^2


def _strip():
    """Eight collinear vertices at unit spacing on the last axis, faces (i, i+1, i+2): vertex i is
    joined to i +- 1 and i +- 2. Vertices 0 and 3 have a normal across the line, (1, 0, 0); the
    others one along it, (0, 0, 1)."""
    faces = np.array([[i, i + 1, i + 2] for i in range(6)])
    v = np.zeros((8, 3))
    v[:, 2] = np.arange(8.0)
    n = np.zeros((8, 3))
    n[:, 2] = 1.0
    n[[0, 3]] = (1.0, 0.0, 0.0)
    return v, faces, n


def test_step_variance_is_the_vertex_mean_of_own_plane_steps():
    """s^2 = mean over vertices of (mean over i's edges of |t_ij|^2) / 2, t_ij the step projected
    on i's *own* tangent plane. On the strip a vertex with its normal along the line has steps
    along it (|t|^2 = 0); vertices 0 and 3 have theirs in plane (|t|^2 = |d|^2): vertex 0 steps
    1 and 2 (mean of squares 2.5), vertex 3 steps 2, 1, 1, 2 (2.5). So s^2 = (2.5 + 2.5) / 8 / 2
    = 0.3125, exact in float. Projecting on the neighbour's normal instead gives 0.2604, a mean
    over half-edges (sum |t|^2 / 26 half-edges / 2) 0.2885."""
    v, f, n = _strip()
    assert step_variance_nm2(v, f, n) == pytest.approx(0.3125, rel=1e-12)


def test_step_variance_ignores_a_vertex_without_edges():
    """A vertex no face uses has no step: it is left out of the mean (the strip's 0.3125 stays),
    not counted as 0/0 (nor as a zero, which would give 0.3125 * 8 / 9)."""
    v, f, n = _strip()
    v9 = np.vstack([v, [[5.0, 5.0, 5.0]]])
    n9 = np.vstack([n, [[1.0, 0.0, 0.0]]])
    with np.errstate(invalid="raise", divide="raise"):
        assert step_variance_nm2(v9, f, n9) == pytest.approx(0.3125, rel=1e-12)


# --------------------------------------------------------------------------------------------
# protrusion.py: protrusion() on the regular tetrahedron


def test_protrusion_runs_exactly_the_given_steps_with_the_given_lambda():
    """On a regular tetrahedron centred on the origin (circumradius R = h sqrt(6) / 4) the mean of
    a vertex's three neighbours is -v / 3, so one step maps v to (1 - lambda - lambda / 3) v and N
    steps to (1 - 4 lambda / 3)^N v: d = R (1 - (1 - 4 lambda / 3)^N) along the radial normal.
    Checked for an integer N (used as it is) and a lambda other than 0.5 (used in the steps).
    float64 on O(10) nm: 1e-12 relative."""
    v, f, n = _tetrahedron(10.0)
    radius = 10.0 * np.sqrt(6) / 4
    for lam, n_steps in ((0.25, 3), (0.3, 2), (0.5, 1)):
        d, used, h = protrusion(v, f, n, lam=lam, iterations=n_steps)
        assert used == n_steps
        assert h == pytest.approx(10.0, rel=1e-12)
        np.testing.assert_allclose(d, radius * (1 - (1 - 4 * lam / 3) ** n_steps), rtol=1e-12)


def test_protrusion_rules_use_the_given_lambda_and_efficiency():
    """'published': N = round(sigma^2 / (2 h^2 lambda)) = 400 / (2 * 100 * 0.25) = 8 for sigma =
    20 nm, h = 10 nm, lambda = 0.25; 'calibrated': s^2 = h^2 / 6 on the tetrahedron (suite's hand
    value), N = round(400 / (c lambda h^2 / 6)) = 96 / c = 128 at c = 0.75. d follows from N as in
    the test above."""
    v, f, n = _tetrahedron(10.0)
    radius = 10.0 * np.sqrt(6) / 4
    d, used, _ = protrusion(v, f, n, sigma_nm=20.0, lam=0.25, iterations="published")
    assert used == 8
    np.testing.assert_allclose(d, radius * (1 - (2 / 3) ** 8), rtol=1e-12)
    _, used, _ = protrusion(v, f, n, sigma_nm=20.0, lam=0.25, iterations="calibrated",
                            efficiency=0.75)
    assert used == 128


def test_an_edge_shared_by_two_faces_counts_once():
    """h is the mean over *unique* undirected edges and the walk's adjacency has entries 1, also
    where an edge is wound both ways (the diagonal of two consistently wound triangles) beside
    edges wound one way (the boundary). Unit square split along 0-2: edges 1, 1, 1, 1, sqrt 2,
    so h = (4 + sqrt 2) / 5; one step at lambda = 0.5 moves vertex 0 to 0.5 v0 + 0.5 (v1 + v2 +
    v3) / 3 = (1/3, 1/3). Counting the diagonal twice would give (4 + 2 sqrt 2) / 6 and weight
    v2 double. float64: 1e-12."""
    from sitegen.analysis.protrusion import edge_adjacency, mean_edge_length, smooth_random_walk

    v = np.array([[0.0, 0, 0], [0, 0, 1], [0, 1, 1], [0, 1, 0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    assert mean_edge_length(v, f) == pytest.approx((4 + np.sqrt(2)) / 5, rel=1e-12)
    assert set(edge_adjacency(f, 4).data.tolist()) == {1.0}
    out = smooth_random_walk(v, f, 1, 0.5)
    np.testing.assert_allclose(out[0], [0.0, 1 / 3, 1 / 3], rtol=1e-12)


def test_walk_uses_the_given_adjacency_and_leaves_an_isolated_vertex_quietly(monkeypatch):
    """smooth_random_walk takes ``adjacency=`` so that the pipeline builds it once: given, it is
    not rebuilt. A vertex without edges stays where it is without any 1/0 being evaluated (no
    floating-point error even when numpy is told to raise). Tetrahedron plus one unused vertex:
    one step at lambda = 0.5 maps v to (1 - 2/3) v = v / 3 (centroid at the origin, as above)."""
    from sitegen.analysis import protrusion as prot

    v, f, _ = _tetrahedron(10.0)
    v5 = np.vstack([v, [[7.0, 7.0, 7.0]]])
    adj = prot.edge_adjacency(f, 5)

    def refuse(*args, **kwargs):
        raise AssertionError("adjacency rebuilt although it was given")

    monkeypatch.setattr(prot, "edge_adjacency", refuse)
    with np.errstate(all="raise"):
        out = prot.smooth_random_walk(v5, f, 1, 0.5, adjacency=adj)
    np.testing.assert_allclose(out[:4], v / 3, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(out[4], [7.0, 7.0, 7.0])
