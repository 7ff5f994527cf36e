"""Near-isometric flattening of one disk chart: LSCM start, then flip-free ARAP.

The ARAP here is the per-triangle local/global method of Liu et al. 2008
("A local/global approach to mesh parameterization"): the energy
``sum_t A_t |J_t - R_t|_F^2`` is minimised alternately over the rotations
``R_t`` (closed form in 2D) and the 2D positions (one sparse solve with a
prefactored matrix). Each global step is taken along the line from the current
positions only as far as no triangle inverts (the largest step at which a
triangle's signed area reaches zero is the smallest positive root of a
quadratic), so a flip-free start stays flip-free. Because the energy is a
convex quadratic along that line with its minimum at the full step, every
shortened step still lowers it.

The start is LSCM (libigl); if LSCM inverts a triangle the start is Tutte's
embedding onto a circle (always flip-free). For a developable chart LSCM is
already an exact isometry up to scale, so ARAP only confirms it.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from ..jit import compiled

_AREA_EPS = 1e-14


def local_frames(points: np.ndarray, tris: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each triangle laid isometrically in its own plane, seen from its normal side.

    Parameters
    ----------
    points : (p, 3) float64
    tris : (k, 3) int64

    Returns
    -------
    inv_x : (k, 2, 2) float64
        Inverse of ``[x2 - x1, x3 - x1]`` (columns) in the local frame.
    areas : (k,) float64
        3D triangle areas.
    """
    p1, p2, p3 = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    e1, e2 = p2 - p1, p3 - p1
    l1 = np.linalg.norm(e1, axis=1)
    xhat = e1 / np.maximum(l1, 1e-300)[:, None]
    cross = np.cross(e1, e2)
    dbl = np.linalg.norm(cross, axis=1)
    yhat = np.cross(cross / np.maximum(dbl, 1e-300)[:, None], xhat)
    x = np.zeros((len(tris), 2, 2))
    x[:, 0, 0] = l1
    x[:, 0, 1] = np.einsum("ij,ij->i", e2, xhat)
    x[:, 1, 1] = np.einsum("ij,ij->i", e2, yhat)
    det = x[:, 0, 0] * x[:, 1, 1]
    inv = np.zeros_like(x)
    inv[:, 0, 0] = x[:, 1, 1] / det
    inv[:, 0, 1] = -x[:, 0, 1] / det
    inv[:, 1, 1] = x[:, 0, 0] / det
    return inv, 0.5 * dbl


def signed_areas(uv: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Signed 2D areas (positive = counter-clockwise).

    Parameters
    ----------
    uv : (p, 2) float64
    tris : (k, 3) int64

    Returns
    -------
    (k,) float64
    """
    a, b, c = uv[tris[:, 0]], uv[tris[:, 1]], uv[tris[:, 2]]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def _gradient_operator(inv_x: np.ndarray, tris: np.ndarray, n: int) -> sp.csr_matrix:
    """Sparse ``G`` with ``(G @ uv)[2t + k] = J_t[:, k]``, shape (2k, n)."""
    k = len(tris)
    rows, cols, vals = [], [], []
    for col in range(2):
        r = 2 * np.arange(k) + col
        m0, m1 = inv_x[:, 0, col], inv_x[:, 1, col]
        rows += [r, r, r]
        cols += [tris[:, 0], tris[:, 1], tris[:, 2]]
        vals += [-(m0 + m1), m0, m1]
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(2 * k, n))


def _closest_rotations(jac: np.ndarray) -> np.ndarray:
    """Closest rotation to each 2x2 matrix, shape (k, 2, 2)."""
    a, b, c, d = jac[:, 0, 0], jac[:, 0, 1], jac[:, 1, 0], jac[:, 1, 1]
    theta = np.arctan2(c - b, a + d)
    cs, sn = np.cos(theta), np.sin(theta)
    rot = np.empty_like(jac)
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1] = cs, -sn, sn, cs
    return rot


def _max_safe_step(uv: np.ndarray, step: np.ndarray, tris: np.ndarray) -> float:
    """Largest ``alpha`` in (0, 1] keeping every triangle's area positive.

    Each doubled signed area is ``q0 + q1 alpha + q2 alpha^2`` with ``q0 > 0``.
    If every one stays positive on [0, 1] the full step is taken; otherwise
    0.8 times the smallest positive root (:func:`_first_root`).
    """
    root = _first_root(uv, step, tris)
    return 1.0 if root == np.inf else float(min(1.0, 0.8 * root))


@compiled
def _first_root(uv: np.ndarray, step: np.ndarray, tris: np.ndarray) -> float:
    """Smallest positive finite root of the areas of the triangles that can reach zero on [0, 1] (inf: none).

    One compiled pass over the triangles (a few array operations each would
    cost more in call overhead than in arithmetic for charts of a few hundred
    triangles); ``tests/geometry/test_speedups.py`` checks it against the
    vectorised formulas, to the last bit.
    """
    best = np.inf
    for t in range(tris.shape[0]):
        i0, i1, i2 = tris[t, 0], tris[t, 1], tris[t, 2]
        ea0, ea1 = uv[i1, 0] - uv[i0, 0], uv[i1, 1] - uv[i0, 1]
        eb0, eb1 = uv[i2, 0] - uv[i0, 0], uv[i2, 1] - uv[i0, 1]
        da0, da1 = step[i1, 0] - step[i0, 0], step[i1, 1] - step[i0, 1]
        db0, db1 = step[i2, 0] - step[i0, 0], step[i2, 1] - step[i0, 1]
        q0 = ea0 * eb1 - ea1 * eb0
        q2 = da0 * db1 - da1 * db0
        q1 = ea0 * db1 - ea1 * db0 + da0 * eb1 - da1 * eb0
        # a triangle can reach zero area on [0, 1] only if its area at 1 is not
        # positive, or if a convex parabola has its minimum inside (0, 1) at or below 0
        dips = q2 > 0 and q1 < 0 and -q1 < 2 * q2
        if not (q0 + q1 + q2 <= 0 or (dips and 4 * q0 * q2 - q1 * q1 <= 0)):
            continue
        disc = q1 * q1 - 4 * q2 * q0
        sq = np.sqrt(0.0 if disc < 0.0 else disc)
        a1, a0 = abs(q1), abs(q0)
        scale = np.nan if (a1 != a1 or a0 != a0) else (a1 if a1 >= a0 else a0)
        if abs(q2) > 1e-14 * scale:
            roots = ((-q1 - sq) / (2 * q2), (-q1 + sq) / (2 * q2))
        elif q1 != 0.0:
            roots = (-q0 / q1, np.inf)
        else:
            continue  # no root: the area is the constant q0
        for r in roots:
            if np.isfinite(r) and r > 0 and r < best:
                best = r
    return best


def _pinned_solver(lap: sp.csc_matrix):
    """Factor ``lap`` with vertex 0 pinned (it fixes the translation).

    Returns the factorisation of ``lap[1:, 1:]`` and column 0 below the
    diagonal, shape (n - 1, 1), for moving the pinned vertex to the right side.
    """
    lap = lap.tocsc()
    col0 = lap[1:, 0].toarray()
    return _factor(lap[1:, 1:]), col0


def _factor(mat: sp.spmatrix):
    """Sparse LU of a symmetric positive definite matrix (minimum-degree ordering on A + A^T)."""
    return splu(sp.csc_matrix(mat), permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})


def _two_far_vertices(points: np.ndarray, loop: np.ndarray) -> tuple[int, int]:
    p = points[loop]
    a = int(loop[np.argmax(np.linalg.norm(p - p[0], axis=1))])
    b = int(loop[np.argmax(np.linalg.norm(p - points[a], axis=1))])
    return a, b


def _lscm(points: np.ndarray, tris: np.ndarray, loop: np.ndarray) -> np.ndarray | None:
    import igl

    a, b = _two_far_vertices(points, loop)
    if a == b:
        return None
    try:
        out = igl.lscm(points, tris, np.array([a, b], dtype=np.int64), np.array([[0.0, 0.0], [1.0, 0.0]]))
    except Exception:  # libigl reports solver failures as generic runtime errors
        return None
    # libigl 2.6 returns (uv, Q); 2.5 returned (ok, uv): take the (p, 2) array
    items = out if isinstance(out, tuple) else (out,)
    for item in items:
        if isinstance(item, np.ndarray) and item.shape == (len(points), 2):
            uv = np.asarray(item, dtype=np.float64)
            return uv if np.all(np.isfinite(uv)) else None
    return None


def _tutte(points: np.ndarray, tris: np.ndarray, loop: np.ndarray) -> np.ndarray:
    n = len(points)
    seg = np.linalg.norm(points[np.roll(loop, -1)] - points[loop], axis=1)
    t = np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / max(seg.sum(), 1e-300)
    uv = np.zeros((n, 2))
    uv[loop, 0] = np.cos(2 * np.pi * t)
    uv[loop, 1] = np.sin(2 * np.pi * t)
    e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    adj = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)).tocsr()
    lap = sp.diags(np.asarray(adj.sum(axis=1)).ravel()) - adj
    free = np.setdiff1d(np.arange(n), loop)
    if len(free):
        lff = lap[free][:, free].tocsc()
        rhs = -(lap[free][:, loop] @ uv[loop])
        uv[free] = _factor(lff).solve(rhs)
    return uv


def _normalise(uv: np.ndarray, tris: np.ndarray, area3d: float) -> np.ndarray:
    """Reflect to counter-clockwise if needed and scale to the 3D area."""
    sa = signed_areas(uv, tris)
    if sa.sum() < 0:
        uv = uv * np.array([-1.0, 1.0])
        sa = -sa
    total = sa.sum()
    if total > 0:
        uv = uv * np.sqrt(area3d / total)
    return uv - uv.mean(axis=0)


def flatten_disk(points: np.ndarray, tris: np.ndarray, loop: np.ndarray, iterations: int, polish: int = 0, tol: float = 1e-12) -> np.ndarray:
    """Flatten one disk chart near-isometrically, counter-clockwise, flip-free.

    Parameters
    ----------
    points : (p, 3) float64
        The chart's vertex positions.
    tris : (k, 3) int64
        Local triangles, counter-clockwise seen from outside.
    loop : (b,) int64
        Local boundary loop.
    iterations : int
        Maximum ARAP local/global iterations.
    polish : int
        Iterations of :func:`polish_edge_lengths` after ARAP.
    tol : float
        Stop when the relative energy decrease falls below this.

    Returns
    -------
    (p, 2) float64
        2D positions in mesh units. No triangle has non-positive area unless
        the chart is degenerate.
    """
    inv_x, areas = local_frames(points, tris)
    area3d = float(areas.sum())
    uv = _lscm(points, tris, loop)
    n = len(points)
    g = _gradient_operator(inv_x, tris, n)
    w = np.repeat(areas, 2)
    gw = g.T.multiply(w).tocsr()
    lap = (gw @ g).tocsc()
    solver, lap_f0 = _pinned_solver(lap)

    def flip_free(u: np.ndarray) -> bool:
        return bool(np.all(signed_areas(u, tris) > _AREA_EPS * area3d))

    def run(u: np.ndarray, count: int, safe: bool) -> np.ndarray:
        prev = np.inf
        for _ in range(count):
            jac = (g @ u).reshape(-1, 2, 2).transpose(0, 2, 1)
            rot = _closest_rotations(jac)
            energy = float(np.sum(areas * np.sum((jac - rot) ** 2, axis=(1, 2))))
            if (np.isfinite(prev) and prev - energy <= tol * prev) or energy <= 1e-24 * area3d:
                break
            prev = energy
            rhs = gw @ rot.transpose(0, 2, 1).reshape(-1, 2)
            target = u.copy()
            target[1:] = solver.solve(rhs[1:] - lap_f0 * u[0])
            step = target - u
            u = u + (_max_safe_step(u, step, tris) if safe else 1.0) * step
            if not safe and flip_free(u):
                break
        return u

    if uv is not None:
        uv = _normalise(uv, tris, area3d)
        if not flip_free(uv):
            # plain ARAP from LSCM usually unfolds the few inverted triangles
            uv = run(uv, max(iterations, 10), safe=False)
            uv = uv if flip_free(uv) else None
    count = iterations
    if uv is None:
        uv = _normalise(_tutte(points, tris, loop), tris, area3d)
        count = 3 * iterations  # Tutte's start is far from isometric
    uv = run(uv, count, safe=True)
    if polish > 0:
        uv = polish_edge_lengths(points, tris, areas, uv, polish)
    return uv


def polish_edge_lengths(points: np.ndarray, tris: np.ndarray, areas: np.ndarray, uv: np.ndarray, iterations: int, tol: float = 1e-10) -> np.ndarray:
    """Lower the area-weighted squared relative edge-length error directly.

    Local/global iterations on ``sum_e w_e |u_i - u_j - l_e d_e|^2 / l_e^2``:
    the local step sets each edge's direction ``d_e`` to its current one, the
    global step is one solve with a positive-weight graph Laplacian. The
    energy equals the area-weighted squared relative edge error of
    :func:`edge_errors` (``w_e`` is a third of the area of the edge's
    triangles), and each step is shortened as in ARAP so no triangle inverts.

    Parameters
    ----------
    points : (p, 3) float64
    tris : (k, 3) int64
    areas : (k,) float64
        3D triangle areas (:func:`local_frames`).
    uv : (p, 2) float64
        Flip-free start.
    iterations : int
    tol : float
        Stop when the relative energy decrease falls below this.

    Returns
    -------
    (p, 2) float64
    """
    n = len(points)
    half = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    hw = np.tile(areas / 3.0, 3)
    lo, hi = half.min(axis=1), half.max(axis=1)
    ukey, inv = np.unique(lo * n + hi, return_inverse=True)
    edges = np.stack([ukey // n, ukey % n], axis=1)
    w = np.bincount(inv.reshape(-1), weights=hw, minlength=len(edges))
    length = np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1)
    k = w / np.maximum(length, 1e-300) ** 2
    i, j = edges[:, 0], edges[:, 1]
    lap = sp.coo_matrix((np.r_[k, k, -k, -k], (np.r_[i, j, i, j], np.r_[i, j, j, i])), shape=(n, n)).tocsc()
    solver, lap_f0 = _pinned_solver(lap)
    inc = sp.coo_matrix((np.r_[np.ones(len(i)), -np.ones(len(j))], (np.r_[i, j], np.r_[np.arange(len(i)), np.arange(len(j))])), shape=(n, len(edges))).tocsr()
    prev = np.inf
    for _ in range(iterations):
        vec = uv[i] - uv[j]
        cur = np.linalg.norm(vec, axis=1)
        energy = float(np.sum(w * (cur / np.maximum(length, 1e-300) - 1.0) ** 2))
        if (np.isfinite(prev) and prev - energy <= tol * prev) or energy <= 1e-28:
            break
        prev = energy
        target_vec = vec * (length / np.maximum(cur, 1e-300))[:, None]
        rhs = inc @ (target_vec * k[:, None])
        target = uv.copy()
        target[1:] = solver.solve(rhs[1:] - lap_f0 * uv[0])
        step = target - uv
        uv = uv + _max_safe_step(uv, step, tris) * step
    return uv


def edge_errors(points: np.ndarray, uv: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Relative length error of each triangle's three edges.

    Parameters
    ----------
    points : (p, 3) float64
    uv : (p, 2) float64
    tris : (k, 3) int64

    Returns
    -------
    (k, 3) float64
        ``|uv length / 3D length - 1|`` for edges ``(0,1), (1,2), (2,0)``.
    """
    nxt = tris[:, [1, 2, 0]]
    l3 = np.linalg.norm(points[nxt] - points[tris], axis=2)
    l2 = np.linalg.norm(uv[nxt] - uv[tris], axis=2)
    return np.abs(l2 / np.maximum(l3, 1e-300) - 1.0)
