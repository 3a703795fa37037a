"""Protrusion / indentation d (nm): the membrane against itself smoothed (SPEC section 1, step 6).

A copy of the vertex positions is smoothed by random-walk Laplacian iterations
(Desbrun et al. 1999)::

    v <- v - lambda D^-1 L v  =  (1 - lambda) v + lambda * (mean of v's edge neighbours)

with ``L = D - A`` the graph Laplacian of the mesh's edges (A the adjacency, D the degrees) and
lambda = ``Params.protrusion_lambda`` (0.5). ``d_i`` is the projection of (original - smoothed) on
the outward unit vertex normal: d > 0 sticks out into the ECS, d < 0 is an indentation.

Iteration count
---------------
*published* (the default, ``Params.protrusion_iterations``): N = round(sigma_d^2 / (2 h^2 lambda))
with sigma_d = ``Params.protrusion_sigma_nm`` (60 nm) and h the mesh's mean edge length (about 12
iterations at 16 nm). It does not smooth at sigma_d: each step moves a vertex towards the mean of
its neighbours, a kernel whose variance along a tangent direction is lambda * s^2, with s^2 half the
mean squared tangential length of a vertex's edges (s^2 ~ h^2 / 2 on a surface). After N steps the
kernel is close to a Gaussian of variance N lambda s^2 ~ N lambda h^2 / 2, i.e. sigma ~ sigma_d / 2
for the published N. :func:`effective_sigma` in :mod:`sitegen.analysis.calibration` measures it on
sinusoidal surfaces.

*calibrated*: N = round(sigma_d^2 / (c lambda s^2)) with s^2 measured on the mesh itself (see
:func:`step_variance_nm2`) and c the walk's efficiency, measured once on sinusoidal membranes by
:func:`sitegen.analysis.calibration.walk_efficiency` (c ~ 0.72: a random walk on an irregular
marching-cubes mesh diffuses more slowly than its mean step says). Its effective sigma, measured on
sinusoids, is sigma_d; it is about 5x the published count (64 against 12 at 16 nm).
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

__all__ = [
    "edge_adjacency",
    "mean_edge_length",
    "step_variance_nm2",
    "published_iterations",
    "calibrated_iterations",
    "smooth_random_walk",
    "protrusion",
]


def _edges(faces: np.ndarray) -> np.ndarray:
    """Unique undirected edges (E, 2), smaller index first."""
    coo = _upper_pattern(faces).tocoo()
    return np.stack([coo.row.astype(np.int64), coo.col.astype(np.int64)], axis=1)


def _upper_pattern(faces: np.ndarray, n_vertices: int | None = None) -> sparse.csr_matrix:
    """(V, V) CSR with one entry per undirected edge (i < j); duplicates are summed by scipy's
    linear-time conversion, far cheaper than a sort-based unique on large meshes."""
    f = np.asarray(faces, dtype=np.int64)
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    n = (int(f.max()) + 1 if f.size else 0) if n_vertices is None else n_vertices
    m = sparse.csr_matrix((np.ones(len(lo)), (lo, hi)), shape=(n, n))
    m.sum_duplicates()
    m.data[:] = 1.0
    return m


def edge_adjacency(faces, n_vertices: int) -> sparse.csr_matrix:
    """Symmetric (V, V) adjacency of the mesh edges, entries 1.0 (float64 CSR, no diagonal)."""
    upper = _upper_pattern(faces, n_vertices)
    return (upper + upper.T).tocsr()


def mean_edge_length(vertices_nm, faces) -> float:
    """h: the mean length of the mesh's unique edges (nm)."""
    v = np.asarray(vertices_nm, dtype=np.float64)
    e = _edges(faces)
    return float(np.linalg.norm(v[e[:, 1]] - v[e[:, 0]], axis=1).mean())


def step_variance_nm2(vertices_nm, faces, normals) -> float:
    """s^2: variance, along one tangent direction, of a step to a random edge neighbour (nm^2).

    For vertex i with neighbours j, t_ij is the part of (v_j - v_i) in i's tangent plane; a
    random-walk step picks j uniformly, and its second moment per tangent direction is
    mean_j |t_ij|^2 / 2 (two tangent directions). s^2 is the mean of that over the vertices.
    """
    v = np.asarray(vertices_nm, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    e = _edges(faces)
    both = np.concatenate([e, e[:, ::-1]])
    d = v[both[:, 1]] - v[both[:, 0]]
    ni = n[both[:, 0]]
    t2 = (d**2).sum(axis=1) - np.einsum("ij,ij->i", d, ni) ** 2
    nv = len(v)
    deg = np.bincount(both[:, 0], minlength=nv)
    per_vertex = np.bincount(both[:, 0], weights=t2, minlength=nv)
    used = deg > 0
    return float((per_vertex[used] / deg[used]).mean() / 2.0)


def published_iterations(sigma_nm: float, h_nm: float, lam: float) -> int:
    """N = round(sigma^2 / (2 h^2 lambda)), the study's count (at least 1)."""
    return max(1, int(round(sigma_nm**2 / (2.0 * h_nm**2 * lam))))


def calibrated_iterations(sigma_nm: float, s2_nm2: float, lam: float, *,
                          efficiency: float = 1.0) -> int:
    """N = round(sigma^2 / (c lambda s^2)) (at least 1).

    With c = 1 this is the count whose kernel variance, by the step variance s^2, is sigma^2; the
    measured efficiency c < 1 of the walk on marching-cubes meshes
    (:func:`sitegen.analysis.calibration.walk_efficiency`) corrects it so that the effective
    sigma, measured on sinusoids, is sigma.
    """
    return max(1, int(round(sigma_nm**2 / (efficiency * lam * s2_nm2))))


def smooth_random_walk(
    vertices_nm, faces, n_iterations: int, lam: float = 0.5, *,
    adjacency: sparse.spmatrix | None = None,
) -> np.ndarray:
    """Apply ``n_iterations`` steps of v <- (1 - lambda) v + lambda D^-1 A v; returns a copy (nm).

    A vertex without edges stays where it is. ``adjacency`` (from :func:`edge_adjacency`) may be
    passed to avoid rebuilding it.
    """
    v = np.array(vertices_nm, dtype=np.float64)
    adj = edge_adjacency(faces, len(v)) if adjacency is None else adjacency
    deg = np.asarray(adj.sum(axis=1)).ravel()
    inv = np.divide(1.0, deg, out=np.zeros_like(deg), where=deg > 0)
    step = sparse.diags(inv * lam) @ adj
    keep = np.where(deg > 0, 1.0 - lam, 1.0)[:, None]
    step = step.tocsr()
    for _ in range(int(n_iterations)):
        v = keep * v + step @ v
    return v


def protrusion(
    vertices_nm, faces, normals, *, sigma_nm: float = 60.0, lam: float = 0.5,
    iterations: str | int = "published", adjacency: sparse.spmatrix | None = None,
    efficiency: float = 1.0,
) -> tuple[np.ndarray, int, float]:
    """Signed protrusion d (nm) of every vertex.

    Parameters
    ----------
    vertices_nm : (V, 3) float array
        Vertex positions, z, y, x (nm).
    faces : (F, 3) int array
        Triangles.
    normals : (V, 3) float array
        Outward unit vertex normals (out of the cell, into the ECS), sign already calibrated.
    sigma_nm : float
        sigma_d, the smoothing scale (SPEC: 60 nm).
    lam : float
        lambda, the step of each iteration (SPEC: 0.5).
    iterations : {'published', 'calibrated'} or int
        How N is chosen (see the module docstring); an int is used as it is.
    adjacency : sparse matrix, optional
        The mesh's :func:`edge_adjacency`, if already built.
    efficiency : float
        The walk's measured efficiency c, used by the 'calibrated' rule (see
        :func:`calibrated_iterations`).

    Returns
    -------
    d : (V,) float64
        (original - smoothed) . normal, nm; > 0 protrudes into the ECS, < 0 is an indentation.
    n_iterations : int
        The N that was used.
    h_nm : float
        The mesh's mean edge length (nm).
    """
    v = np.asarray(vertices_nm, dtype=np.float64)
    h = mean_edge_length(v, faces)
    if isinstance(iterations, str):
        if iterations == "published":
            n_iter = published_iterations(sigma_nm, h, lam)
        elif iterations == "calibrated":
            n_iter = calibrated_iterations(sigma_nm, step_variance_nm2(v, faces, normals), lam,
                                           efficiency=efficiency)
        else:
            raise ValueError(
                f"iterations must be 'published', 'calibrated' or an int, got {iterations!r}")
    else:
        n_iter = int(iterations)
        if n_iter < 0:
            raise ValueError(f"iterations must be >= 0, got {iterations!r}")
    smoothed = smooth_random_walk(v, faces, n_iter, lam, adjacency=adjacency)
    d = np.einsum("ij,ij->i", v - smoothed, np.asarray(normals, dtype=np.float64))
    return d, n_iter, h
