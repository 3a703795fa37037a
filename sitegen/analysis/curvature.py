"""Signed mean curvature of a triangle mesh (1/nm): the published estimator and a robust one.

SPEC section 1, steps 4 and 5.

Sign convention, everywhere in this module: faces wound counter-clockwise seen from outside
(normals point out of the object, as :func:`sitegen.analysis.surface.mesh_mask` returns them), and
H > 0 where the surface is convex (a sphere of radius R has H = +1/R, a cylinder +1/(2r)); for a
cell this is membrane bulging into the ECS. The pipeline does not trust the winding alone: it
multiplies H by :func:`calibrate_sign`, the factor that makes a synthetic 400 nm sphere come out
positive.

The published estimator (:func:`cotan_mean_curvature`) is strictly local (the 1-ring). On
marching-cubes meshes of binary-derived fields it is right on average but noisy per vertex (p90 of
the per-vertex relative error 43-150 % on spheres of 100-800 nm, table below): the cotangent
weights of marching-cubes triangles are irregular (35 % median error even on the mesh of an
exactly blurred ball), and the blurred binary mask ripples. :func:`robust_mean_curvature` estimates
the same quantity as a mean over a ball of about ``rings`` edges (about 64 nm at 16 nm working
voxels): wide enough to average most of that noise, narrow enough not to average a dimple with
its rim.

Choice of the robust estimator, by measurement
----------------------------------------------
Per-vertex |H_est - H_ref| / |H_ref| in %, median/p90, against "the smoothed surface" (the
analytic shape blurred by the same 24 nm Gaussian, ``tests/smoothed_surface.py``), on binary
phantoms at 16 nm surfaced by :func:`~sitegen.analysis.surface.mesh_mask` (one sub-voxel placement
each; the spread over placements is about +-0.3 points). Cylinder: r = 50 nm, away from its caps.
Torus (300, 100) nm, ellipsoid (400, 250, 150) nm::

    candidate                    R100     R200     R300     R400     R800    cyl50    torus   ellips
    1-ring cotan (published)  14.3/43  21.1/52  27.8/70  32.9/83 54.3/143  23.2/78  28.7/95 29.1/103
    ring-3 ratio of sums      1.8/4.0  3.5/9.1   5.3/14   6.2/18  12.2/33  3.1/5.2   7.6/19   6.6/20
    ring-4 ratio of sums      1.1/2.7  2.4/6.2  3.5/9.2   4.3/12   8.1/22  1.7/4.2   5.6/13   6.4/15
    ring-4 vector sum . n_i   11.6/14  4.0/7.6  3.6/9.6   4.3/12   8.1/22  20.7/24   7.7/14   6.8/18
    quadric fit, ring 2        3.9/11   7.9/20  12.7/33  15.9/45  29.6/84  12.6/27  12.0/36  11.4/56
    quadric fit, ring 4       12.3/18   4.2/12   6.1/16   7.4/21  14.0/40  38.8/60   8.9/26   8.9/25
    normals LS fit, ring 4    3.0/6.8  4.0/9.4   5.1/13   6.0/16  10.6/30   3.9/10   7.4/18   7.0/20
    quadratic fit of H, 64nm  2.6/6.6   5.9/14   9.3/23  11.3/31  20.8/60  4.4/9.2   9.3/25   8.0/33
    ratio sums, 48 nm ball    1.6/3.5  3.1/8.0   4.8/13   6.0/17  11.2/32  2.0/4.0   5.4/14   6.1/18
    ratio sums, 56 nm ball    1.2/2.7  2.4/6.1  3.7/9.4   4.4/13   8.5/23  1.1/3.7  3.9/9.9   5.9/15
    CHOSEN 4 x median edge    0.9/2.2  1.9/5.1  3.1/7.7  3.7/9.8   6.9/19  1.8/3.5  2.9/7.6   7.1/15
    ratio sums, 72 nm ball    0.7/1.7  1.6/4.1  2.7/6.7  3.2/8.5   6.0/16  1.7/2.2  2.6/7.2   7.4/15
    ratio sums, 80 nm ball    0.6/1.4  1.4/3.5  2.3/5.8  2.9/7.2   5.2/14  1.2/4.1  2.1/5.6   8.8/16

(R: spheres by radius in nm. CHOSEN: a ball of 4 x the median edge, about 66 nm at 16 nm voxels.
"normals LS fit": the shape operator fitted to the normals' variation; "quadric fit": a height
quadric in the tangent frame; "quadratic fit of H": local quadratic regression of the 1-ring H.)

Also tried and dropped: Gaussian-tapered, Epanechnikov and cone weights in the ball (no better
than the flat ball of the same reach), a kernel optimised for a model ripple spectrum (oscillating
weights; p90 > 90 %), and Lepski-type per-vertex choice of the radius (no gain on the ellipsoid,
whose pooling bias is smooth and so undetectable against the noise).

Second round (``benchmarks/curvature_candidates.py``, which rebuilds every case and prints this
table). Same figures, but the worst over sub-voxel placements (spheres of 100-400 nm at 2, 800 nm
at 3); "dimple": median H on the 150 nm dimple / on a 140 nm-wide hemispherical one (radius 70 nm),
each as a fraction of the smoothed surface's (the current estimator keeps 0.70 of the narrow one's);
time per 100k vertices on the shared 2-core machine, all in one run under load, comparable only
within the column (the current estimator: 1.4 s there, 0.45 s alone)::

    candidate                        R100  R200  R400   R800  cyl50 torus ellips  dimple  s/100k
    CURRENT (ball 4 x median edge)    1/2   2/6  4/10  6.9/19  2/4   3/8  7.1/15  1.01/.70  1.4
    (b) Gaussian s = rho/2, 66 nm     1/3   3/8  5/13  9.3/26  1/3   5/11 5.7/16  1.01/.78  3.1
    (b) Gaussian s = rho/2, 80 nm     1/2   2/6  3/9   6.3/18  1/3   3/7  6.6/14  1.00/.68  1.4
    (b) Epanechnikov 64 nm            1/3   3/8  5/14  9.8/27  1/4   5/11 5.5/16  1.01/.81  0.9
    (b) Epanechnikov 72 nm            1/2   2/7  4/11  7.9/22  1/2   4/9  6.0/14  1.01/.75  1.1
    (b) Epanechnikov 80 nm            1/2   2/6  4/9   6.3/18  1/3   3/7  6.6/14  1.00/.69  1.7
    (b) Epanechnikov 88 nm            1/2   2/5  3/8   5.2/15  1/3   2/6  7.2/14  1.00/.62  2.5
    (a) Taubin k=.1 x10 + 48 nm ball  2/5   4/10 6/16 11.2/31  2/4   5/14 6.3/18  1.01/.81  0.8
    (a) same, cotangent weights       2/5   4/10 6/16 11.4/32  2/4   5/13 5.9/18  1.00/.86  1.2
    (a) Taubin k=.1 x20 + 32 nm ball  4/10  7/18 11/28 19/55   3/8   8/23 8.6/30  1.03/.91  0.8
    (a) Taubin k=.05 x100 + 48 nm     3/7   4/9  6/14  9.6/26  3/5   5/12 6.3/17  1.02/.86  3.7
    (a) Taubin k=.05 x100 + 32 nm     5/11  6/16 9/23  15/41   5/10  8/20 8.0/24  1.02/.94  3.5
    (a) Taubin k=.1 x40, 1-ring H    30/97 35/123 38/131 48/151 7/22 33/107 36/118 1.08/1.09 1.3
    (c) APSS sphere fit 48 nm         2/5   4/12 8/22  15/43   8/18  7/25 8.1/26  1.03/.88  1.1
    (c) APSS 64 nm                    2/3   3/8  5/14  9.5/27 12/25  5/18 6.8/18  1.01/.78  2.7
    (c) APSS 66 nm, Epanechnikov      2/4   3/9  6/17 11.5/33 11/16  5/15 5.5/18  1.01/.82  2.0
    (c) APSS 80 nm, (1 - d^2/r^2)^4   2/5   4/11 7/20 13.5/39  8/13  6/16 5.7/20  1.02/.84  2.9
    (d) 2 P32 - P32 P32               4/11  9/22 16/44 30/86   6/12 11/31 11/49   1.03/.99  0.4
    (d) P48 - 9 (P16 P48 - P48)       4/12  7/20 11/32 20/64   7/26 10/29 14/46   1.00/.85  0.5
    (d) P66 - 7.6 (P24 P66 - P66)     4/10  7/17 11/29 21/55   5/17  9/24 12/36   1.03/.86  0.9
    (d) P48 + .5 (P48 - P48 P48)      2/5   4/13 8/21  15/42   3/6   7/18 6.3/22  1.00/.95  0.8
    (d) P64 + .3 (P64 - P64 P64)      1/3   3/8  5/12  8.7/24  2/4   3/9  6.0/16  1.02/.78  1.7
    (e) div n, 1-ring n, pool 66 nm   1/2   2/5  3/9   6.0/17  2/3   3/7  7.5/15  1.01/.66  1.0
    (e) div n, n smoothed 32 + pool 32 3/6  4/10 7/18  12/35   4/7   8/19 6.1/20  1.02/.82  0.5
    (e) div n, n smoothed 48 + pool 16 4/8  4/9  6/14  9.8/27  4/12  8/17 6.3/18  1.03/.79  0.7
    (e) div n, n smoothed 66, no pool 3/9   4/10 5/11  6.6/18 12/46  6/17 7.9/18  1.01/.62  1.0
    anisotropic 80 x 50 nm window     1/2   3/8  4/10  7.4/19  1/4   2/6  7.7/17  0.99/.62  2.5

((a) Taubin lambda|mu smoothing of the positions, lambda = 0.5, pass band k = 1/lambda + 1/mu, then
the ratio of sums; (b) the ratio of sums with tapered weights; (c) Guennebaud & Gross's algebraic
sphere fitted to positions and normals, H = 2 u4 / |grad s| at the vertex; (d) two-scale bias
corrections, P_r the ball mean of radius r, from P_r f ~ f + r^2/8 Lap f; (e) the surface
divergence of the vertex-normal field (= 2H), per face, averaged to vertices; "anisotropic": a flat
elliptical window, long across the grid terraces of the axis nearest the normal.) None meets 6 % on
both the 800 nm sphere and the ellipsoid. What each family shows: (b) at equal pooling bias on the
ellipsoid a taper buys at most about 10 % lower noise at 800 nm (the Epanechnikov 80 nm window and
the flat 64 nm ball both put 4.9 % of pure bias on the ellipsoid, measured by pooling the reference
itself: 6.3 against 7.2 % at 800 nm), far from the 25 % the two cases together need; (a) a Taubin
filter strong enough to damp wavelengths below 100 nm (x100 at k = 0.05: transfer about 0.3 at 100
nm, 0.8 at 150 nm and 0.98 at 200 nm, estimated on a regular lattice) leaves 9.6 % at 800 nm with a
48 nm ball, so the ripple that matters is longer than 100 nm, the scale of the shapes themselves;
(c) a sphere fit is the best estimator on an exact mesh (0.4/1.1 % at R = 800 on the mesh of an
exactly blurred ball, against 0.9/2.5 % for the chosen one) but follows the ripple of the
binary-mask surface more closely than pooling does; (d) every correction of the pooling bias
re-amplifies the long-wavelength ripple it was averaging (transfer 1 - (1 - K)^2), and within a
total support near 64 nm the ball it corrects is too small; (e) the 1-ring divergence pooled over
66 nm equals a flat ball of about 72 nm (same trade-off).

Third round: what the binary data allow (``tests/test_curvature_floor.py``). The exact curvature
of the surface the pipeline meshes (the level-set curvature of the blurred binary mask,
differentiated analytically, no mesh in between) already misses several criteria against the
smoothed analytic surface: it is concave at 5.4-6.4 % of the vertices of an 800 nm sphere (2.9-3.1 %
at 600 nm), and its median on the ellipsoid is +7.4 and +10.6 % at two placements. Pooling that
exact curvature over the chosen ball errs per vertex as much as this estimator does (6.9 against
6.7 % at 800 nm, 6.9 against 7.1 % on the ellipsoid, the two agreeing per vertex to about 1 %): the
estimator has reached the data's limit for a pooled estimate of the meshed surface. Beating it
needs an estimate of the *unrasterised* shape. One was measured: the smoothest field consistent
with the binary mask (a thin-plate energy on the grid, each voxel centre kept on its side of the
surface, solved by L-BFGS-B in a 3-voxel band; after Lempitsky, CVPR 2010), blurred by the same
24 nm and its level-set curvature read at the vertices::

    candidate                        R100  R200  R400   R800  cyl50  torus  ellips  s (R800)
    constrained thin-plate field     1/3   3/7   5/14  9.1/24  12/27  3/9   4.7/14    10
    same, 2-voxel band               -     4/10  -    13.7/37   5/7   -     6.2/23     5

It is the only candidate under 6 % on the ellipsoid (median bias +2.4 and +5.9 % at two
placements), but the surface's position inside the band is set by the energy, not the data, so
the 50 nm cylinder comes out 12-19 % too curved, and at 10 s for the 800 nm sphere (0.5 s here)
it would spend ten times the whole crop's time budget. Not adopted.

What limits every candidate is not the triangulation: on a mesh of the *exactly* blurred ball
(no binary mask) the 4-ring ratio of sums errs by 1.9/4.3 % and a ring-4 quadric by 0.5/1.8 % at
R = 800 nm. The blurred binary mask carries a terrace ripple whose curvature peaks near 100 nm
wavelength; a pooled estimate's noise falls as (support radius)^-1.5 (measured 64 -> 72 -> 80 nm:
7.2 -> 6.0 -> 5.2 % at R = 800), while its resolution bias on shapes whose H varies grows as the
radius squared (ellipsoid: 2.8 % of pure pooling bias at 48 nm, 4.9 % at 64 nm). Within the 64 nm
that keeps a 150 nm dimple apart from its rim, no candidate reaches the issue's 6 % median on
both the 800 nm sphere and the ellipsoid (second round above: the long-wavelength ripple is
attenuated by the same second moment of the window that makes the pooling bias, whatever the
window's shape). The chosen one is the ratio of sums in a ball of
``rings`` x the median edge length: of the supports <= 66 nm the best on every sphere and on the
torus, 0.7 points behind the 56 nm ball on the cylinder and 1.2 points behind it on the ellipsoid
(pooling bias), and 2.5 % median on the dimple (concave everywhere on it). Wider supports are one
argument away (``radius_nm``) where a study can afford the resolution. The benchmark's 75k-vertex
mesh takes about 0.3 s on one core of the 2-core machine (``benchmarks/bench_crop.py``).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from ..errors import AnalysisError
from .params import Params
from .surface import mesh_mask

__all__ = [
    "CotanTerms",
    "cotan_terms",
    "vertex_normals",
    "cotan_laplacian",
    "vertex_areas",
    "cotan_mean_curvature",
    "ring_matrix",
    "median_edge_length",
    "robust_mean_curvature",
    "curvature_sign",
    "calibrate_sign",
]


# --------------------------------------------------------------------------------------------
# Input checks


def _check_mesh(vertices_nm, faces) -> tuple[np.ndarray, np.ndarray]:
    """Coerce and validate a triangle mesh before any work."""
    v = np.asarray(vertices_nm, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices_nm must have shape (V, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must have shape (F, 3), got {f.shape}")
    if len(f) == 0:
        raise ValueError("faces is empty: there is no surface")
    if not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"faces must hold integer vertex indices, got dtype {f.dtype}")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(
            f"faces index vertices 0..{len(v) - 1}, got indices {f.min()}..{f.max()}"
        )
    if not np.isfinite(v).all():
        raise ValueError("vertices_nm holds non-finite coordinates")
    return v, f.astype(np.int64, copy=False)


# --------------------------------------------------------------------------------------------
# Discrete operators


def _face_geometry(v: np.ndarray, f: np.ndarray):
    """Per-face cross product (twice the area times the unit normal) and corner cotangents."""
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cross = np.cross(p1 - p0, p2 - p0)
    dbl_area = np.linalg.norm(cross, axis=1)
    # cot of the corner at vertex k = (a . b) / |a x b| with a, b the two edges leaving k.
    dots = np.stack([
        np.einsum("ij,ij->i", p1 - p0, p2 - p0),
        np.einsum("ij,ij->i", p2 - p1, p0 - p1),
        np.einsum("ij,ij->i", p0 - p2, p1 - p2),
    ], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cot = dots / dbl_area[:, None]
    # A zero-area face (marching cubes may emit them) has no defined angles; it contributes
    # nothing to the Laplacian, as it contributes nothing to the area.
    cot[dbl_area <= 0] = 0.0
    return cross, dbl_area, cot


def vertex_normals(vertices_nm, faces) -> np.ndarray:
    """Area-weighted unit vertex normals.

    Parameters
    ----------
    vertices_nm : (V, 3) array of float
        Vertex positions, z, y, x, in nm.
    faces : (F, 3) array of int
        Triangles; the normal of a face (i, j, k) is (v_j - v_i) x (v_k - v_i), so it points out of
        the object for counter-clockwise (outward) winding.

    Returns
    -------
    normals : (V, 3) float64
        Sum of the incident faces' normals weighted by their areas, normalised to unit length
        (zero for a vertex that no face uses).
    """
    v, f = _check_mesh(vertices_nm, faces)
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return _normals_from_cross(len(v), f, cross)


def _normals_from_cross(n_vertices: int, f: np.ndarray, cross: np.ndarray) -> np.ndarray:
    n = np.zeros((n_vertices, 3))
    for k in range(3):
        for axis in range(3):
            n[:, axis] += np.bincount(f[:, k], weights=cross[:, axis], minlength=n_vertices)
    length = np.linalg.norm(n, axis=1)
    return n / np.where(length > 0, length, 1.0)[:, None]


def cotan_laplacian(vertices_nm, faces) -> sparse.csr_matrix:
    """The cotangent Laplacian L = D - W, positive semi-definite (V, V) sparse matrix.

    W_ij = (cot a_ij + cot b_ij) / 2 for an edge (i, j), with a_ij and b_ij the angles opposite the
    edge in its two triangles (Pinkall & Polthier 1993; Meyer et al. 2003), and D = diag(W 1). With
    this sign, (L V)_i = 2 A_i H_i n_i for outward normals n_i (convex H > 0). Units: none.
    """
    v, f = _check_mesh(vertices_nm, faces)
    _, _, cot = _face_geometry(v, f)
    return _laplacian(len(v), f, cot)


def _laplacian(n_vertices: int, f: np.ndarray, cot: np.ndarray) -> sparse.csr_matrix:
    # The corner at k is opposite the edge (k+1, k+2).
    rows = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    cols = np.concatenate([f[:, 2], f[:, 0], f[:, 1]])
    w = 0.5 * np.concatenate([cot[:, 0], cot[:, 1], cot[:, 2]])
    w_mat = sparse.coo_matrix((w, (rows, cols)), shape=(n_vertices, n_vertices)).tocsr()
    w_mat = w_mat + w_mat.T
    degree = np.asarray(w_mat.sum(axis=1)).ravel()
    return (sparse.diags(degree) - w_mat).tocsr()


def vertex_areas(vertices_nm, faces) -> np.ndarray:
    """Barycentric vertex areas A_i (nm^2): one third of the area of every incident triangle."""
    v, f = _check_mesh(vertices_nm, faces)
    _, dbl_area, _ = _face_geometry(v, f)
    return _barycentric(len(v), f, dbl_area)


def _barycentric(n_vertices: int, f: np.ndarray, dbl_area: np.ndarray) -> np.ndarray:
    third = dbl_area / 6.0
    return sum(np.bincount(f[:, k], weights=third, minlength=n_vertices) for k in range(3))


class CotanTerms(NamedTuple):
    """The per-vertex quantities both curvature estimators are made of (see :func:`cotan_terms`)."""

    lv: np.ndarray
    """(V, 3) (L V)_i with L the cotangent Laplacian: 2 A_i H_i n_i (nm)."""
    area: np.ndarray
    """(V,) barycentric vertex areas A_i (nm^2)."""
    normal: np.ndarray
    """(V, 3) area-weighted unit vertex normals (as :func:`vertex_normals`)."""


def cotan_terms(vertices_nm, faces) -> CotanTerms:
    """The cotangent Laplacian of the positions, the vertex areas and the vertex normals, from one
    pass over the faces. Both estimators are made of these; the pipeline computes them once and
    hands them to both (``terms=``)."""
    v, f = _check_mesh(vertices_nm, faces)
    return _cotan_terms(v, f)


def _cotan_terms(v: np.ndarray, f: np.ndarray) -> CotanTerms:
    cross, dbl_area, cot = _face_geometry(v, f)
    lap = _laplacian(len(v), f, cot)
    return CotanTerms(lap @ v, _barycentric(len(v), f, dbl_area),
                      _normals_from_cross(len(v), f, cross))


def _given_terms(terms, v: np.ndarray, f: np.ndarray) -> CotanTerms:
    if terms is None:
        return _cotan_terms(v, f)
    if not isinstance(terms, CotanTerms):
        raise TypeError(f"terms must come from cotan_terms(), got {type(terms).__name__}")
    if not (terms.lv.shape == terms.normal.shape == v.shape and terms.area.shape == (len(v),)):
        raise ValueError(f"terms are for a mesh of {len(terms.area)} vertices, not {len(v)}")
    return terms


def cotan_mean_curvature(vertices_nm, faces, *, terms: CotanTerms | None = None) -> np.ndarray:
    """Signed mean curvature by the cotangent formula (the published estimator, SPEC step 5).

    H_i n_i = (L V)_i / (2 A_i), with L the cotangent Laplacian of :func:`cotan_laplacian`
    (weights (cot a + cot b) / 2) and A_i the barycentric vertex area (a third of each incident
    triangle). |H_i| is the length of that vector; its sign is the sign of its dot product with
    the area-weighted vertex normal.

    Parameters
    ----------
    vertices_nm : (V, 3) array of float
        Vertex positions, z, y, x, in nm.
    faces : (F, 3) array of int
        Triangles wound outward (counter-clockwise seen from outside).
    terms : CotanTerms, optional
        :func:`cotan_terms` of this mesh, when already computed.

    Returns
    -------
    H : (V,) float64
        Mean curvature in 1/nm: +1/R on a sphere of radius R with outward winding (flipping the
        winding flips the sign). NaN for a vertex without area (unused or on degenerate faces only).
    """
    v, f = _check_mesh(vertices_nm, faces)
    lv, area, normal = _given_terms(terms, v, f)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = np.linalg.norm(lv, axis=1) / (2.0 * area)
    sign = np.sign(np.einsum("ij,ij->i", lv, normal))
    h = np.where(sign < 0, -h, h)
    h[~(area > 0)] = np.nan
    return h


# --------------------------------------------------------------------------------------------
# Ring neighbourhoods


def ring_matrix(faces, n_vertices: int, rings: int) -> sparse.csr_matrix:
    """(V, V) CSR matrix of 0/1 (float32 ones where set, so that it multiplies vertex values
    directly): entry (i, j) is set when j is at most ``rings`` edges from i.

    Computed as the sparsity pattern of (I + A)^rings, A the mesh's vertex adjacency, so no
    per-vertex graph search runs in Python. The diagonal is always set.
    """
    f = np.asarray(faces, dtype=np.int64)
    if rings < 0:
        raise ValueError(f"rings must be >= 0, got {rings!r}")
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], np.arange(n_vertices)])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0], np.arange(n_vertices)])
    one = sparse.coo_matrix(
        (np.ones(len(rows), np.float32), (rows, cols)), shape=(n_vertices, n_vertices)
    ).tocsr()
    one = ((one + one.T) > 0).astype(np.float32)
    out = sparse.identity(n_vertices, dtype=np.float32, format="csr")
    for _ in range(rings):
        out = out @ one
        out.data[:] = 1.0  # keep the pattern, not path counts (they overflow float32 slowly)
    out = out.tocsr()
    out.sort_indices()
    return out


def median_edge_length(vertices_nm, faces) -> float:
    """Median edge length of the mesh (nm); about the working voxel on marching-cubes meshes
    (16.4 nm measured at 16 nm voxels), so it turns a count of rings into a distance."""
    v, f = _check_mesh(vertices_nm, faces)
    edges = np.concatenate([
        v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 1]], v[f[:, 0]] - v[f[:, 2]],
    ])
    return float(np.median(np.linalg.norm(edges, axis=1)))


# --------------------------------------------------------------------------------------------
# The robust estimator


def ball_pairs(vertices_nm, radius_nm: float) -> tuple[np.ndarray, np.ndarray]:
    """Every unordered pair of vertices at most ``radius_nm`` apart, once: two index arrays.

    Found in C by a KD-tree (far cheaper than powers of the adjacency matrix: 0.14 s against 0.7 s
    for 4 rings on a 100k-vertex mesh). The two columns come back contiguous: the robust
    estimator gathers and filters along millions of pairs, and strided columns made its stage
    half again as slow (0.47 against 0.30 s on the benchmark's 74k-vertex mesh, with the same
    pairs in the same order, so the same sums to the bit). The search releases the GIL, so the
    pipeline runs it on a second thread while the published curvature is computed.
    """
    v = np.asarray(vertices_nm, dtype=np.float64)
    a, b = np.ascontiguousarray(
        cKDTree(v).query_pairs(float(radius_nm), output_type="ndarray").T)
    return a, b


def robust_mean_curvature(vertices_nm, faces, *, rings: int = 4, radius_nm: float | None = None,
                          pooled=None, terms: CotanTerms | None = None,
                          pairs: tuple[np.ndarray, np.ndarray] | None = None):
    """Signed mean curvature pooled over a ball of about ``rings`` mesh rings (1/nm).

    The area-weighted mean of the cotangent mean curvature over the surface within a ball of
    radius rho around the vertex, as a ratio of sums (the chosen candidate; the measurements
    behind the choice are in the module docstring)::

        H_i = sum_j (L V)_j . n_j  /  (2 sum_j A_j),    j: |v_j - v_i| <= rho and n_j . n_i > 0

    with L, A and n as in :func:`cotan_mean_curvature` ((L V)_j . n_j = 2 A_j H_j, the vertex's
    integrated curvature, so the ratio is the mean of H over the patch's area). Projecting each
    vertex's mean-curvature vector on its own normal drops its tangential part, which is pure
    triangulation noise; pooling averages the remaining jitter of marching-cubes vertices.

    The support is a Euclidean ball, not a ring of graph hops: ring neighbourhoods of marching-cubes
    meshes are ragged (the 4-ring of a vertex reaches 76 nm at its farthest, median, yet covers
    only 86 % of the area of a 66 nm disk), and the isotropic ball averages the noise better
    (module docstring: 6.9 against 8.1 % median on an 800 nm sphere). Vertices whose normal faces
    away (n_j . n_i <= 0) are left out, so that the other wall of a narrow cleft or of a thin
    sheet never enters the average.

    Parameters
    ----------
    vertices_nm : (V, 3) array of float
        Vertex positions, z, y, x, in nm.
    faces : (F, 3) array of int
        Triangles wound outward.
    rings : int
        Support in mesh rings: rho = rings x the mesh's median edge length (about the working
        voxel, so 4 rings is about 64 nm at 16 nm). 0 gives the 1-ring estimate projected on the
        normal. Keep it small: wider pooling averages a dimple with its convex rim.
    radius_nm : float, optional
        rho in nm, overriding ``rings``.
    pooled : (V,) bool, optional
        The vertices whose terms enter their neighbours' averages (default: all). The pipeline
        leaves out the band within sigma_d of the crop's faces, where the surface bends into the
        marching-cubes cap: a ball reaching into it would carry the cap's curvature up to rho
        farther in than the published channel's trim (SPEC step 9). A vertex's own term always
        counts.
    terms : CotanTerms, optional
        :func:`cotan_terms` of this mesh, when already computed.
    pairs : (a, b) index arrays, optional
        :func:`ball_pairs` of these vertices at this radius, when already found.

    Returns
    -------
    H : (V,) float64
        Mean curvature in 1/nm, convex > 0 for outward winding (the sign follows the winding, as
        the published estimator's does). NaN for a vertex without area.
    """
    v, f = _check_mesh(vertices_nm, faces)
    if radius_nm is None:
        if isinstance(rings, bool) or not isinstance(rings, (int, np.integer)) or rings < 0:
            raise ValueError(f"rings must be an integer >= 0, got {rings!r}")
        radius = rings * median_edge_length(v, f)
    else:
        radius = float(radius_nm)
        if not radius >= 0:
            raise ValueError(f"radius_nm must be >= 0, got {radius_nm!r}")
    if pooled is not None:
        pooled = np.asarray(pooled, bool)
        if pooled.shape != (len(v),):
            raise ValueError(f"pooled must be a ({len(v)},) bool mask, got {pooled.shape}")
    lv, area, normal = _given_terms(terms, v, f)
    integrated = np.einsum("ij,ij->i", lv, normal)  # 2 A_j H_j
    num = integrated.copy()
    den = area.copy()
    if radius > 0:
        # Each unordered pair (i, j) once (ball_pairs), added both ways. A vertex left out of the
        # pooling gives its neighbours a zero term, so no pair is dropped on its account and the
        # pair list is filtered once, by the normals, whose three columns are made contiguous
        # first for the same reason as the pairs' (ball_pairs).
        a, b = ball_pairs(v, radius) if pairs is None else pairs
        nz, ny, nx = np.ascontiguousarray(normal.T, dtype=np.float32)
        same_side = nz[a] * nz[b] + ny[a] * ny[b] + nx[a] * nx[b] > 0
        i, j = a[same_side], b[same_side]
        del a, b
        give_h, give_a = integrated, area
        if pooled is not None:
            give_h, give_a = np.where(pooled, integrated, 0.0), np.where(pooled, area, 0.0)
        n = len(v)
        num += np.bincount(i, give_h[j], n) + np.bincount(j, give_h[i], n)
        den += np.bincount(i, give_a[j], n) + np.bincount(j, give_a[i], n)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = num / (2.0 * den)
    h[~(den > 0)] = np.nan
    return h


# --------------------------------------------------------------------------------------------
# Sign calibration (SPEC step 4)


def curvature_sign(curvature) -> int:
    """The factor (+1 or -1) that makes the median of ``curvature`` positive.

    Raises AnalysisError when the median is zero or undefined (no sign can be read off).
    """
    h = np.asarray(curvature, dtype=np.float64).ravel()
    h = h[np.isfinite(h)]
    median = np.median(h) if len(h) else np.nan
    if not np.isfinite(median) or median == 0:
        raise AnalysisError(f"cannot calibrate the curvature sign: median H is {median!r}")
    return 1 if median > 0 else -1


def calibrate_sign(params: Params | None = None) -> int:
    """SPEC step 4: the factor (+1 or -1) by which the pipeline multiplies H.

    A synthetic convex sphere of radius ``params.calibration_radius_nm`` is rasterised at the
    working voxel size (:func:`sitegen.phantoms.make` ``"sphere"``, centre on the grid), surfaced
    with the pipeline's own :func:`~sitegen.analysis.surface.mesh_mask` settings (sigma, level,
    pad) and measured with :func:`cotan_mean_curvature`; the factor is the one that makes its median
    H positive, so the convention (convex = positive) rests on this measurement, not on a library's
    face orientation. With :func:`mesh_mask`'s outward winding it is +1. Cached per ``params``.
    """
    if params is None:
        params = Params()
    if not isinstance(params, Params):
        raise TypeError(
            f"params must be a sitegen.analysis.params.Params, got {type(params).__name__}"
        )
    return _calibrated_sign(params)


@functools.lru_cache(maxsize=16)
def _calibrated_sign(params: Params) -> int:
    from .. import phantoms  # the package's synthetic shapes; imported late, only needed here

    sphere = phantoms.make(
        "sphere", radius_nm=params.calibration_radius_nm, voxel_nm=params.working_voxel_nm,
        seed=0, jitter=False,
    )
    vertices, faces = mesh_mask(
        sphere.cells > 0, sphere.voxel_size_nm, offset_nm=sphere.offset_nm,
        sigma_vox=params.surface_sigma_vox, level=params.surface_level, pad=params.bbox_pad_vox,
    )
    return curvature_sign(cotan_mean_curvature(vertices, faces))
