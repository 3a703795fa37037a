"""Measure candidate robust mean-curvature estimators on the issue-3 case set.

Run from the repository root::

    .venv/bin/python benchmarks/curvature_candidates.py [candidate-substring ...]

Cases (binary 16 nm phantoms surfaced by ``mesh_mask``; references from
``tests/smoothed_surface.py`` through the test module's ``case``): spheres of 100-800 nm at 2-3
sub-voxel placements (the worst placement is printed), the r = 50 nm cylinder away from its caps,
the (300, 100) torus, the (400, 250, 150) ellipsoid, and dimples of radius 150 nm (the test's) and
70 nm (140 nm wide, a hemisphere) on which the median H is compared with the smoothed surface's.
Prints, per candidate, median/p90 of the per-vertex |relative error| in %, the dimples' median H as
a fraction of the reference's, and the time per 100k vertices.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from sitegen import phantoms  # noqa: E402
from sitegen.analysis import curvature as cv  # noqa: E402
from sitegen.analysis.surface import mesh_mask  # noqa: E402

# ------------------------------------------------------------------------------------------------
# Cases


def load_cases():
    import smoothed_surface as ss
    import test_curvature as tc

    cases = {}
    for shape, size, seeds in [("sphere", 100, (0, 1)), ("sphere", 200, (0, 1)),
                               ("sphere", 400, (0, 1)), ("sphere", 800, (0, 1, 2)),
                               ("cylinder", 50, (0,)), ("torus", 0, (0,)),
                               ("ellipsoid", 0, (0,)), ("dimple", 150, (0,))]:
        for seed in seeds:
            c = tc.case(shape, float(size), seed)
            cases[(shape, size, seed)] = (c.vertices, c.faces, c.keep, c.h_ref)
    r = 70.0  # a 140 nm-wide hemispherical dimple
    ph = phantoms.make("dimple", radius_nm=r, depth_nm=r, voxel_nm=16.0, seed=0)
    v, f = mesh_mask(ph.cells == 1, ph.voxel_size_nm, offset_nm=ph.offset_nm)
    centre = np.asarray(ph.truth["centre_nm"]) + np.asarray(ph.offset_nm)
    membrane_z = ph.offset_nm[0] + ph.truth["membrane_z_nm"]
    dist = np.linalg.norm(v - centre, axis=1)
    keep = (np.abs(dist - r) < ss.SIGMA_NM) & (v[:, 0] < centre[0] - r * np.cos(np.pi / 4))
    cases[("dimple", 70, 0)] = (v, f, keep, ss.grid_reference(ss.dimple_sd(membrane_z, centre, r),
                                                              v[keep]))
    return cases


# ------------------------------------------------------------------------------------------------
# Building blocks


def pairs(v, normal, radius):
    """Directed pairs (i, j), i != j, |v_i - v_j| <= radius, n_i . n_j > 0, and their distances."""
    i, j = cKDTree(v).query_pairs(radius, output_type="ndarray").T
    same = np.einsum("ij,ij->i", normal[i], normal[j]) > 0
    i, j = i[same], j[same]
    d = np.linalg.norm(v[i] - v[j], axis=1)
    return np.concatenate([i, j]), np.concatenate([j, i]), np.concatenate([d, d])


def pool(values, weights, ii, jj, w_pair, self_w=1.0):
    """Weighted mean sum_j w_ij a_j x_j / sum_j w_ij a_j (a: weights, x: values); the vertex
    itself enters with w = self_w."""
    n = len(weights)
    num = self_w * weights * values + np.bincount(ii, w_pair * weights[jj] * values[jj],
                                                  minlength=n)
    den = self_w * weights + np.bincount(ii, w_pair * weights[jj], minlength=n)
    return num / den


def terms(v, f):
    lv, area, normal = cv._cotan_terms(v, f)
    return np.einsum("ij,ij->i", lv, normal), area, normal


def ratio_ball(v, f, radius, kernel="flat"):
    integ, area, normal = terms(v, f)
    ii, jj, d = pairs(v, normal, radius)
    w = {"flat": np.ones_like(d), "epan": 1 - (d / radius) ** 2,
         "gauss": np.exp(-0.5 * (d / (radius / 2.0)) ** 2)}[kernel]
    h1 = np.divide(integ, 2 * area, out=np.zeros_like(area), where=area > 0)
    return pool(h1, area, ii, jj, w)


def uniform_laplacian(v, f):
    n = len(v)
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    a = sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)).tocsr()
    a = ((a + a.T) > 0).astype(float)
    deg = np.asarray(a.sum(axis=1)).ravel()
    return sparse.diags(1 / deg) @ a  # random-walk averaging operator


def taubin(v, f, lam, mu, iters, weights="uniform"):
    """Taubin lambda|mu smoothing: v <- v + lam (M v - v), then v <- v + mu (M v - v)."""
    out = v.copy()
    for _ in range(iters):
        if weights == "uniform":
            m = uniform_laplacian(out, f)
        else:  # cotangent, normalised (tangentially stable)
            lap = cv.cotan_laplacian(out, f)
            deg = lap.diagonal()
            m = sparse.diags(1 / deg) @ (sparse.diags(deg) - lap)
        out = out + lam * (m @ out - out)
        out = out + mu * (m @ out - out)
    return out


def taubin_then_pool(v, f, lam, mu, iters, radius, weights="uniform"):
    vs = taubin(v, f, lam, mu, iters, weights)
    if radius <= 0:
        integ, area, normal = terms(vs, f)
        return integ / (2 * area)
    return ratio_ball(vs, f, radius)


def two_scale(v, f, rho, r, factor=None):
    """Bias-corrected pooling: P_rho f ~ f + rho^2/8 Lap f, so f ~ P - (rho/r)^2 (P_r P - P)."""
    integ, area, normal = terms(v, f)
    h1 = integ / (2 * area)
    ii, jj, _ = pairs(v, normal, rho)
    p = pool(h1, area, ii, jj, 1.0)
    ii2, jj2, _ = pairs(v, normal, r)
    pp = pool(p, area, ii2, jj2, 1.0)
    k = (rho / r) ** 2 if factor is None else factor
    return p - k * (pp - p)


def apss(v, f, radius, beta=1.0, kernel="flat"):
    """Algebraic sphere fit to positions and normals (Guennebaud & Gross 2007), weighted by area
    and a kernel of the distance; H = 2 u4 / |grad s| at the vertex (exact on a sphere)."""
    _, area, normal = terms(v, f)
    ii, jj, d = pairs(v, normal, radius)
    ii = np.concatenate([ii, np.arange(len(v))])
    jj = np.concatenate([jj, np.arange(len(v))])
    d = np.concatenate([d, np.zeros(len(v))])
    w = {"flat": np.ones_like(d), "epan": 1 - (d / radius) ** 2,
         "apss": (1 - (d / radius) ** 2) ** 4}[kernel] * area[jj]
    n = len(v)
    p = v[jj] - v[ii]  # local coordinates
    nr = normal[jj]
    sw = np.bincount(ii, w, minlength=n)
    swp = np.stack([np.bincount(ii, w * p[:, k], minlength=n) for k in range(3)], 1) / sw[:, None]
    swn = np.stack([np.bincount(ii, w * nr[:, k], minlength=n) for k in range(3)], 1) / sw[:, None]
    swpn = np.bincount(ii, w * np.einsum("ij,ij->i", p, nr), minlength=n) / sw
    swpp = np.bincount(ii, w * np.einsum("ij,ij->i", p, p), minlength=n) / sw
    u4 = 0.5 * beta * (swpn - np.einsum("ij,ij->i", swp, swn)) / (
        swpp - np.einsum("ij,ij->i", swp, swp))
    u = swn - 2 * u4[:, None] * swp
    # gradient at the vertex (local origin) is u
    return 2 * u4 / np.linalg.norm(u, axis=1)


def face_grad_op(v, f):
    """Per-face gradients of the three hat functions: (F, 3 corners, 3 xyz)."""
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    nrm = np.cross(p1 - p0, p2 - p0)
    a2 = np.linalg.norm(nrm, axis=1)
    un = nrm / np.where(a2 > 0, a2, 1)[:, None]
    e = [p2 - p1, p0 - p2, p1 - p0]  # edge opposite corner k
    g = np.stack([np.cross(un, ek) for ek in e], 1) / np.where(a2 > 0, a2, 1)[:, None, None]
    return g, a2 / 2


def divergence_of_normals(v, f, rho_smooth, rho_pool):
    """Smooth the unit normal field over a ball, take its surface divergence per face (= 2H),
    average to vertices by area, then pool over a second ball."""
    integ, area, normal = terms(v, f)
    if rho_smooth > 0:
        ii, jj, _ = pairs(v, normal, rho_smooth)
        ns = np.stack([pool(normal[:, k], area, ii, jj, 1.0) for k in range(3)], 1)
        ns /= np.linalg.norm(ns, axis=1)[:, None]
    else:
        ns = normal
    g, fa = face_grad_op(v, f)
    div = np.einsum("fkx,fkx->f", g, ns[f])  # sum_k grad(phi_k) . n_k
    n = len(v)
    hv = sum(np.bincount(f[:, k], fa * div, minlength=n) for k in range(3)) / (3 * area) / 2
    if rho_pool > 0:
        ii, jj, _ = pairs(v, normal, rho_pool)
        hv = pool(hv, area, ii, jj, 1.0)
    return hv


# ------------------------------------------------------------------------------------------------
# Candidates: name -> function(v, f) -> H


def anisotropic_ball(v, f, across, along):
    """Flat elliptical window, long axis across the terraces of the grid axis closest to the
    normal (the tangent projection of that axis), short axis along them."""
    integ, area, normal = terms(v, f)
    ii, jj, _ = pairs(v, normal, max(across, along))
    axis = np.eye(3)[np.argmax(np.abs(normal), 1)]
    t = axis - np.einsum("ij,ij->i", axis, normal)[:, None] * normal
    t /= np.maximum(np.linalg.norm(t, axis=1), 1e-9)[:, None]
    s = np.cross(normal, t)
    dv = v[jj] - v[ii]
    q = (np.einsum("ij,ij->i", dv, t[ii]) / across) ** 2 + (
        np.einsum("ij,ij->i", dv, s[ii]) / along) ** 2
    return pool(integ / (2 * area), area, ii, jj, (q <= 1).astype(float))


def candidates():
    def taubin_mu(kpb, lam=0.5):  # pass-band wavenumber k_PB = 1/lam + 1/mu
        return 1.0 / (kpb - 1.0 / lam)

    c = {
        "CURRENT robust (4 x edge ball)": lambda v, f: cv.robust_mean_curvature(v, f),
        "ratio sums 72 nm ball": lambda v, f: ratio_ball(v, f, 72.0),
    }
    # (b) integral quantities with tapered weights
    for rho, ker in [(66.0, "gauss"), (80.0, "gauss"), (64.0, "epan"), (72.0, "epan"),
                     (80.0, "epan"), (88.0, "epan")]:
        label = "Gaussian s=rho/2" if ker == "gauss" else "Epanechnikov"
        c[f"ratio sums {label}, {rho:g} nm"] = lambda v, f, rho=rho, ker=ker: ratio_ball(
            v, f, rho, ker)
    # (a) Taubin low-pass of the positions, then the ratio of sums in a smaller ball
    for kpb, it, rho, w in [(0.1, 10, 48.0, "uniform"), (0.1, 10, 48.0, "cot"),
                            (0.1, 20, 32.0, "uniform"), (0.05, 100, 48.0, "uniform"),
                            (0.05, 100, 32.0, "uniform"), (0.1, 40, 0.0, "uniform")]:
        c[f"Taubin {w[:3]} kPB={kpb:g} x{it} + {rho:g} nm ball"] = (
            lambda v, f, kpb=kpb, it=it, rho=rho, w=w: taubin_then_pool(
                v, f, 0.5, taubin_mu(kpb), it, rho, w))
    # (c) algebraic sphere fit
    for rho, ker in [(48.0, "flat"), (64.0, "flat"), (66.0, "epan"), (80.0, "apss")]:
        c[f"APSS sphere fit {rho:g} nm {ker}"] = lambda v, f, rho=rho, ker=ker: apss(
            v, f, rho, kernel=ker)
    # (d) bias-corrected two-scale combinations
    for rho, r, k in [(32.0, 32.0, 1.0), (48.0, 16.0, None), (66.0, 24.0, None),
                      (48.0, 48.0, 0.5), (64.0, 64.0, 0.3)]:
        kk = "(rho/r)^2" if k is None else f"{k:g}"
        c[f"two-scale P{rho:g} + {kk} (P - P{r:g}P)"] = (
            lambda v, f, rho=rho, r=r, k=k: two_scale(v, f, rho, r, k))
    # (e) divergence of a (smoothed) normal field
    for rs, rp in [(0.0, 66.0), (32.0, 32.0), (48.0, 16.0), (66.0, 0.0)]:
        c[f"div of normals smoothed {rs:g} + pool {rp:g}"] = (
            lambda v, f, rs=rs, rp=rp: divergence_of_normals(v, f, rs, rp))
    c["anisotropic window 80 across x 50 along"] = lambda v, f: anisotropic_ball(v, f, 80., 50.)
    return c


ORDER = ["sphere 100", "sphere 200", "sphere 400", "sphere 800", "cylinder 50", "torus",
         "ellipsoid"]


def evaluate(fn, cases):
    rows = {}
    t_total, n_total = 0.0, 0
    for (shape, size, seed), (v, f, keep, href) in cases.items():
        t0 = time.perf_counter()
        h = fn(v, f)
        t_total += time.perf_counter() - t0
        n_total += len(v)
        hk = h[keep]
        name = f"{shape} {size}" if shape in ("sphere", "cylinder", "dimple") else shape
        if shape == "dimple":
            rows.setdefault(name, []).append((np.median(hk) / np.median(href), np.mean(hk < 0)))
        else:
            e = np.abs(hk - href) / np.abs(href)
            rows.setdefault(name, []).append((np.median(e), np.percentile(e, 90), np.mean(hk > 0)))
    return rows, t_total * 1e5 / n_total


def fmt(rows, per100k):
    out = []
    ok = True
    for name in ORDER:
        r = np.array(rows[name])
        med, p90 = r[:, 0].max(), r[:, 1].max()  # worst placement
        ok &= med <= 0.06 and p90 <= 0.25
        out.append(f"{100 * med:4.1f}/{100 * p90:<4.0f}")
    d150, d70 = rows["dimple 150"][0], rows["dimple 70"][0]
    out.append(f"{d150[0]:.2f}/{d70[0]:.2f}")
    ok &= d150[1] == 1.0 and abs(d150[0] - 1) < 0.4 and d70[0] > 0.6
    out.append(f"{per100k:5.2f}s")
    return "  ".join(out), ok


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 epilog="Without a substring every candidate is measured "
                                        "(minutes on 2 cores).")
    ap.add_argument("names", nargs="*", metavar="candidate-substring",
                    help="measure only the candidates whose name holds one of these")
    argv = ap.parse_args(argv).names
    cases = load_cases()
    print(f"{'candidate':<44}" + "  ".join(f"{n[:9]:>9}" for n in ORDER)
          + "  dimp150/70   t/100k")
    for name, fn in candidates().items():
        if argv and not any(a in name for a in argv):
            continue
        rows, per100k = evaluate(fn, cases)
        line, ok = fmt(rows, per100k)
        print(f"{name:<44}{line}  {'PASS' if ok else ''}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
