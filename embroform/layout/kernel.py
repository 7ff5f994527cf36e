"""Compiled inner loop of the layout annealing (numba).

The annealing evaluates tens of thousands of states per tree, each touching
only a few hundred boundary samples: with numpy, the time goes into the
overhead of some 25 small array calls per state, not into arithmetic. These
kernels do one state's work in one call each, with the same formulas as the
vectorised reference methods of :class:`embroform.layout.anneal.Annealer`
(``extents``, ``size_of``, ``near_pair_terms``, ``pair_terms``, ``cost``),
which tests compare them against.

The kernels write into buffers the caller owns (no allocation per state) and
are compiled once per machine (see :func:`embroform.jit.compiled` for where the
machine code is kept).

Arrays of a problem (see :func:`pack`)::

    hulls    (n, h, 2) float64   convex hull vertices per patch (padded)
    dirs     (k, 2)    float64   the ANGLES unit directions
    fpar     (n, 8)    float64   per patch: field origin x, y, 1/cell, nx, ny,
                                 offset into ``values``, overlap tolerance,
                                 sample spacing
    values   (N,)      float64   all distance-field values
    samples  (M, 2)    float64   boundary samples, patch after patch
    s_range  (n, 2)    int64     first sample and sample count per patch
    gsafe    (n, n)    float64   extra clearance per pair (field error)
    box      (k // 2, 4) int64   direction indices of the box's width (two)
                                 and height (two) for each of its rotations
    scal     (13,)     float64   see ``S_*`` below

and of the lacing term (:func:`lacing`, :mod:`embroform.layout.lacing`)::

    seam_pat (S, 2)    int64     the two patches of each seam sample
    seam_uv  (S, 4)    float64   the sample in each patch's own frame
    seam_w   (S,)      float64   seam length each sample stands for
    probes   (P,)      float64   fractions along a rung tested for the sheet
    rungs    (S,)      float64   each sample's rung length, surcharged over the sheet
"""

from __future__ import annotations

import numpy as np

from ..jit import compiled

(S_WIDTH, S_HEIGHT, S_SIZE_LB, S_AREA, S_CLEAR_MM, S_FIXED, S_CAP, S_FAR, S_OVERLAP_W, S_BBOX, S_LACING,
 S_SHEET, S_DEPTH) = range(13)
"""Indices into the scalars array: usable hoop width and height (mm), the area's lower bound
of the size, total patch area, clearance (mm), requested scale (0: none), box cap (mesh
units), far-pair slack, overlap weight, 1.0 for the box term (0.0: overlap only), the
lacing term's factor (``lacing_weight / (sum of seam weights * sqrt(area))``, 0: no lacing
term), the surcharge of a rung over the sheet, and the probe depth in field cells (see
:mod:`embroform.layout.lacing`)."""

BIG = 1e30


def pack(
    hulls: np.ndarray,
    dirs: np.ndarray,
    field_par: np.ndarray,
    spacing: np.ndarray,
    values: np.ndarray,
    samples: np.ndarray,
    s_start: np.ndarray,
    s_count: np.ndarray,
    gsafe: np.ndarray,
    w_idx: tuple[np.ndarray, np.ndarray],
    h_idx: tuple[np.ndarray, np.ndarray],
    scalars: list[float],
) -> tuple:
    """The problem's arrays in the dtypes and layout the kernels take (see the module docstring)."""
    fpar = np.ascontiguousarray(np.concatenate([field_par, spacing[:, None]], axis=1), dtype=np.float64)
    box = np.ascontiguousarray(np.stack([w_idx[0], w_idx[1], h_idx[0], h_idx[1]], axis=1), dtype=np.int64)
    s_range = np.ascontiguousarray(np.stack([s_start, s_count], axis=1), dtype=np.int64)
    return (
        np.ascontiguousarray(hulls, dtype=np.float64),
        np.ascontiguousarray(dirs, dtype=np.float64),
        fpar,
        np.ascontiguousarray(values, dtype=np.float64),
        np.ascontiguousarray(samples, dtype=np.float64),
        s_range,
        np.ascontiguousarray(gsafe, dtype=np.float64),
        box,
        np.asarray(scalars, dtype=np.float64),
    )


@compiled
def _compose(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out = a @ b`` for two (3, 3) rigid motions (last rows ``(0, 0, 1)``); ``out`` may not be ``b``."""
    for i in range(2):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]
    out[2, 0] = out[2, 1] = 0.0
    out[2, 2] = 1.0


@compiled
def box_size(ext: np.ndarray, box: np.ndarray, scal: np.ndarray) -> float:
    """Hoop-aspect box size (mesh units per usable mm) from per-patch extents (n, k)."""
    n, k_n = ext.shape
    e = np.empty(k_n)
    for k in range(k_n):
        v = -np.inf
        for i in range(n):
            if ext[i, k] > v:
                v = ext[i, k]
        e[k] = v
    best = np.inf
    for r in range(box.shape[0]):
        w = (e[box[r, 0]] + e[box[r, 1]]) / scal[S_WIDTH]
        h = (e[box[r, 2]] + e[box[r, 3]]) / scal[S_HEIGHT]
        s = w if w > h else h
        if s < best:
            best = s
    return best


@compiled
def move(
    t: np.ndarray,
    ext: np.ndarray,
    sub: np.ndarray,
    delta: np.ndarray,
    hulls: np.ndarray,
    dirs: np.ndarray,
    box: np.ndarray,
    scal: np.ndarray,
    t_out: np.ndarray,
    ext_out: np.ndarray,
) -> float:
    """Apply rigid ``delta`` to the patches ``sub``: writes ``t_out``, ``ext_out``; returns the box size.

    ``ext_out[s, k] = max_h (t_out[s] @ hulls[s, h]) . dirs[k]``: the support values of the moved hulls.
    """
    n, k_n = ext.shape
    for i in range(n):
        for a in range(3):
            for b in range(3):
                t_out[i, a, b] = t[i, a, b]
        for k in range(k_n):
            ext_out[i, k] = ext[i, k]
    for s in sub:
        _compose(delta, t[s], t_out[s])
        for k in range(k_n):
            ext_out[s, k] = -np.inf
        for h in range(hulls.shape[1]):
            x = t_out[s, 0, 0] * hulls[s, h, 0] + t_out[s, 0, 1] * hulls[s, h, 1] + t_out[s, 0, 2]
            y = t_out[s, 1, 0] * hulls[s, h, 0] + t_out[s, 1, 1] * hulls[s, h, 1] + t_out[s, 1, 2]
            for k in range(k_n):
                v = x * dirs[k, 0] + y * dirs[k, 1]
                if v > ext_out[s, k]:
                    ext_out[s, k] = v
    return box_size(ext_out, box, scal)


@compiled
def _one_way(
    t: np.ndarray, own: int, oth: int, fpar: np.ndarray, values: np.ndarray, samples: np.ndarray, s_range: np.ndarray
) -> tuple[float, float]:
    """Smallest field value of ``own`` at ``oth``'s samples, and their summed penetration x spacing."""
    # rel = inverse(t[own]) @ t[oth]
    a00, a01, a10, a11 = t[own, 0, 0], t[own, 1, 0], t[own, 0, 1], t[own, 1, 1]  # transpose of the rotation
    tx = t[oth, 0, 2] - t[own, 0, 2]
    ty = t[oth, 1, 2] - t[own, 1, 2]
    r00 = a00 * t[oth, 0, 0] + a01 * t[oth, 1, 0]
    r01 = a00 * t[oth, 0, 1] + a01 * t[oth, 1, 1]
    r10 = a10 * t[oth, 0, 0] + a11 * t[oth, 1, 0]
    r11 = a10 * t[oth, 0, 1] + a11 * t[oth, 1, 1]
    r02 = a00 * tx + a01 * ty
    r12 = a10 * tx + a11 * ty
    tol = fpar[own, 6]
    spacing = fpar[oth, 7]
    first, count = s_range[oth, 0], s_range[oth, 1]
    dmin = BIG
    pen = 0.0
    for q in range(first, first + count):
        px, py = samples[q, 0], samples[q, 1]
        d = _field_at(fpar, values, own, r00 * px + r01 * py + r02, r10 * px + r11 * py + r12)
        if d == BIG:
            continue  # outside the field: farther than its padding
        if d < dmin:
            dmin = d
        p = -d - tol
        if p > 0:
            pen += p * spacing
    return dmin, pen


@compiled
def _field_at(fpar: np.ndarray, values: np.ndarray, own: int, x: float, y: float) -> float:
    """Bilinear value of patch ``own``'s distance field at its local point ``(x, y)``; ``BIG`` off its grid."""
    ic = fpar[own, 2]
    fx = (x - fpar[own, 0]) * ic
    fy = (y - fpar[own, 1]) * ic
    nx, ny = int(fpar[own, 3]), int(fpar[own, 4])
    gx = np.floor(fx)
    gy = np.floor(fy)
    if gx < 0 or gx >= nx - 1 or gy < 0 or gy >= ny - 1:
        return BIG
    wx, wy = fx - gx, fy - gy
    c = int(fpar[own, 5]) + int(gy) * nx + int(gx)
    return (1 - wy) * ((1 - wx) * values[c] + wx * values[c + 1]) + wy * (
        (1 - wx) * values[c + nx] + wx * values[c + nx + 1]
    )


@compiled
def _rung(
    t: np.ndarray, i: int, seam_pat: np.ndarray, seam_uv: np.ndarray, probes: np.ndarray, fpar: np.ndarray,
    values: np.ndarray, scal: np.ndarray,
) -> float:
    """Length of seam sample ``i``'s rung, times ``1 + scal[S_SHEET] * cover`` (see :func:`lacing`)."""
    a, b = seam_pat[i, 0], seam_pat[i, 1]
    ax = t[a, 0, 0] * seam_uv[i, 0] + t[a, 0, 1] * seam_uv[i, 1] + t[a, 0, 2]
    ay = t[a, 1, 0] * seam_uv[i, 0] + t[a, 1, 1] * seam_uv[i, 1] + t[a, 1, 2]
    dx = t[b, 0, 0] * seam_uv[i, 2] + t[b, 0, 1] * seam_uv[i, 3] + t[b, 0, 2] - ax
    dy = t[b, 1, 0] * seam_uv[i, 2] + t[b, 1, 1] * seam_uv[i, 3] + t[b, 1, 2] - ay
    covered = 0
    for q in probes:
        px, py = ax + q * dx, ay + q * dy
        for p in (a, b):
            # the probe in patch p's frame: R^T (probe - translation)
            ux, uy = px - t[p, 0, 2], py - t[p, 1, 2]
            d = _field_at(fpar, values, p, t[p, 0, 0] * ux + t[p, 1, 0] * uy, t[p, 0, 1] * ux + t[p, 1, 1] * uy)
            if d < -scal[S_DEPTH] / fpar[p, 2]:
                covered += 1
                break
    cover = covered / probes.shape[0] if probes.shape[0] else 0.0
    return np.sqrt(dx * dx + dy * dy) * (1.0 + scal[S_SHEET] * cover)


@compiled
def lacing(
    t: np.ndarray,
    in_sub: np.ndarray,
    rungs: np.ndarray,
    seam_pat: np.ndarray,
    seam_uv: np.ndarray,
    seam_w: np.ndarray,
    probes: np.ndarray,
    fpar: np.ndarray,
    values: np.ndarray,
    scal: np.ndarray,
    size: float,
    adj: np.ndarray,
    exempt: np.ndarray,
    rungs_out: np.ndarray,
) -> float:
    """The lacing term after the patches ``in_sub`` moved: ``scal[S_LACING] * sum(seam_w * rungs_out)``.

    ``rungs`` holds each seam sample's rung before the move: its length
    times ``1 + scal[S_SHEET] * cover``, ``cover`` being the share of the
    ``probes`` along it that lie deeper than ``scal[S_DEPTH]`` cells inside
    one of its two patches, as :func:`embroform.layout.lacing.seam_gaps`
    computes. Only samples with one patch in ``in_sub`` and one outside are
    re-measured (the others moved rigidly or not at all); ``rungs_out`` gets
    all of them. In the sum, a rung between patches that are neither
    ``adj`` nor ``exempt`` counts at least the clearance at box size
    ``size`` (as :meth:`~embroform.layout.anneal.Annealer.lacing_term`).
    """
    c_u = scal[S_CLEAR_MM] / scal[S_FIXED] if scal[S_FIXED] > 0 else scal[S_CLEAR_MM] * size
    total = 0.0
    for i in range(seam_w.shape[0]):
        a, b = seam_pat[i, 0], seam_pat[i, 1]
        if in_sub[a] != in_sub[b]:
            rungs_out[i] = _rung(t, i, seam_pat, seam_uv, probes, fpar, values, scal)
        else:
            rungs_out[i] = rungs[i]
        r = rungs_out[i]
        if r < c_u and not adj[a, b] and not exempt[a, b]:
            r = c_u
        total += seam_w[i] * r
    return scal[S_LACING] * total


@compiled
def pair_terms(
    t: np.ndarray, a: int, b: int, fpar: np.ndarray, values: np.ndarray, samples: np.ndarray, s_range: np.ndarray
) -> tuple[float, float]:
    """Approximate signed distance and overlap of patches ``a`` and ``b`` (both ways)."""
    d1, p1 = _one_way(t, a, b, fpar, values, samples, s_range)
    d2, p2 = _one_way(t, b, a, fpar, values, samples, s_range)
    return min(d1, d2), p1 + p2


@compiled
def pairs_and_cost(
    t: np.ndarray,
    ext: np.ndarray,
    size: float,
    in_sub: np.ndarray,
    adj: np.ndarray,
    exempt: np.ndarray,
    dmin: np.ndarray,
    ov: np.ndarray,
    fpar: np.ndarray,
    values: np.ndarray,
    samples: np.ndarray,
    s_range: np.ndarray,
    gsafe: np.ndarray,
    scal: np.ndarray,
    dmin_out: np.ndarray,
    ov_out: np.ndarray,
) -> tuple[float, float]:
    """Re-measure every pair between the moved patches ``in_sub`` and the rest; return the cost.

    Pairs within ``cap`` whose hull projections leave a gap of less than
    the far-pair slack are sampled; farther ones keep their gap as a bound
    and no overlap; tree-adjacent pairs are not measured. Writes the new
    pair matrices to ``dmin_out`` and ``ov_out`` and returns ``(base,
    penalty)`` as :meth:`~embroform.layout.anneal.Annealer.cost` does.
    """
    n, k_n = ext.shape
    for i in range(n):
        for j in range(n):
            dmin_out[i, j] = dmin[i, j]
            ov_out[i, j] = ov[i, j]
    c_u = scal[S_CLEAR_MM] / scal[S_FIXED] if scal[S_FIXED] > 0 else scal[S_CLEAR_MM] * size
    cap = scal[S_CAP]
    half, quarter, three = k_n // 2, k_n // 4, (3 * k_n) // 4
    for i in range(n):
        if not in_sub[i]:
            continue
        for j in range(n):
            if in_sub[j]:
                continue
            d = BIG
            o = 0.0
            if (
                not adj[i, j]
                and -ext[i, half] <= ext[j, 0] + cap
                and -ext[j, half] <= ext[i, 0] + cap
                and -ext[i, three] <= ext[j, quarter] + cap
                and -ext[j, three] <= ext[i, quarter] + cap
            ):
                gap = -np.inf
                for k in range(k_n):
                    g = -ext[j, (k + half) % k_n] - ext[i, k]
                    if g > gap:
                        gap = g
                if gap < scal[S_FAR] * (c_u + gsafe[i, j]):
                    d, o = pair_terms(t, i, j, fpar, values, samples, s_range)
                else:
                    d = gap
            dmin_out[i, j] = dmin_out[j, i] = d
            ov_out[i, j] = ov_out[j, i] = o
    viol = 0.0
    overlap = 0.0
    for i in range(n):
        for j in range(i + 1, n):
            overlap += ov_out[i, j]
            if adj[i, j] or exempt[i, j]:
                continue
            short = c_u + gsafe[i, j] - dmin_out[i, j]
            if short > 0:
                viol += short
    viol = viol / c_u if c_u > 0 else 0.0
    unit = max(c_u, 0.01 * np.sqrt(scal[S_AREA])) ** 2
    pen = scal[S_OVERLAP_W] * overlap / unit + viol
    base = size / scal[S_SIZE_LB] if scal[S_BBOX] > 0 else 0.0
    return base, pen


@compiled
def place(root: int, eu: np.ndarray, ev: np.ndarray, mot: np.ndarray, choice: np.ndarray, t: np.ndarray) -> None:
    """Compose the hinges: ``t[v] = t[u] @ mot[e, choice[e]]`` for tree edges in BFS order."""
    for a in range(3):  # the root stays put; every other patch is reached by a tree edge
        for b in range(3):
            t[root, a, b] = 1.0 if a == b else 0.0
    for e in range(eu.shape[0]):
        _compose(t[eu[e]], mot[e, choice[e]], t[ev[e]])


@compiled
def hinge_delta(t_parent: np.ndarray, m: np.ndarray, t_child: np.ndarray) -> np.ndarray:
    """The rigid motion ``t_parent @ m @ inverse(t_child)`` that re-hinges a child (3, 3)."""
    a = np.empty((3, 3))
    _compose(t_parent, m, a)
    # inverse(t_child) = [R^T, -R^T x]; a @ inverse(t_child), last row (0, 0, 1)
    out = np.zeros((3, 3))
    cx, cy = t_child[0, 2], t_child[1, 2]
    for i in range(2):
        r0 = a[i, 0] * t_child[0, 0] + a[i, 1] * t_child[0, 1]
        r1 = a[i, 0] * t_child[1, 0] + a[i, 1] * t_child[1, 1]
        out[i, 0], out[i, 1] = r0, r1
        out[i, 2] = a[i, 2] - (r0 * cx + r1 * cy)
    out[2, 2] = 1.0
    return out
