"""Simulated annealing of the touching edges for one spanning tree (the hot loop).

The state of a tree is, for every kept boundary, which of its allowed chain
edges the two patches touch at. A move changes one boundary's edge; only the
subtree hanging below it moves (one rigid motion applied to its patches), so
only its hull extents and its distance terms against the rest are recomputed.

Cost of a state (``objective="bbox"``, the paper's)::

    f = size / size_lb + w * (10 * overlap / c**2 + sum(clearance shortfall) / c)

``size`` is the hoop-aspect bounding box of the layout in mesh units per mm
of usable hoop (its inverse is the scale in mm per mesh unit), minimised over
``ANGLES`` rotations of the whole layout; ``size_lb`` is the size the patch
area alone would need. ``c`` is the clearance in mesh units at the state's
own scale (``clearance_mm * size``), or at the requested scale. ``overlap``
sums how deep boundary samples of a patch lie inside a non-adjacent patch
(bilinear signed distance fields, tolerance ``OVERLAP_TOL`` cells). The penalty weight ``w``
grows from 1 to ``Problem.penalty`` over the first half of the run. Tree-
adjacent pairs need no test: their relative placement is fixed by the chosen
edge, and only edges at which they do not overlap (checked exactly) are
allowed. ``objective="lacing"`` adds the lacing term to the size term::

    f = size / size_lb + lacing_weight * lacing_cost / sqrt(area) + w * (...)

``lacing_cost`` is the length-weighted mean distance between the two copies
of every seam, rungs over a patch surcharged (mesh units;
:mod:`embroform.layout.lacing`), so the term is that mean gap as a fraction
of the side of a square as large as all the patches. ``objective="overlap"``
drops the size term (the naive formulation; used for the benchmark
comparison).

Each state's numeric work (moving the subtree and its hull extents, the box
size, re-measuring its pairs, the cost) runs in the compiled kernels of
:mod:`embroform.layout.kernel`, one call each; the vectorised methods here
(``extents``, ``size_of``, ``pair_terms``, ``near_pair_terms``,
``candidates``, ``cost``, ``place``) compute the same terms with numpy: they
evaluate the first state and are the reference the kernels are tested against.

Runs are independent per tree and seeded per tree, so a pool of processes
gives the same answer as one process.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import partial

import numpy as np

from .. import procpool
from ..params import LAYOUT_OBJECTIVES
from ..progress import CancelToken, Progress
from . import kernel
from .geometry import DistanceFields, invert_rigid
from .lacing import SHEET_DEPTH, SHEET_PROBES, SHEET_WEIGHT, SeamSamples, seam_gaps

TOPOLOGY_MOVES = 0.3
"""Fraction of moves that exchange a kept boundary (when the annealer may change the tree)."""

APEX_MOVES = 0.1
"""Fraction of edge moves that, with the lacing term, jump to the allowed edge nearest one end of
the boundary (its corner), where every seam ending there can open as a V."""

PENALTY_START = 1.0
"""Penalty weight at the first iteration; it grows geometrically to ``Problem.penalty``."""

OVERLAP_WEIGHT = 10.0
"""Penalty of an overlap one clearance square in size, relative to one pair touching with no clearance."""

OVERLAP_TOL = 0.1
"""Penetration (in distance-field cells) below which a sample does not count as inside."""

FIELD_ERROR = 0.25
"""Assumed error of the bilinear distance fields (cells), kept as extra clearance."""

FAR_SLACK = 1.5
"""A pair whose hulls are this many clearances apart (plus field error) is not sampled (see
:meth:`Annealer.near_pair_terms`): the slack covers later states whose box, and so whose
clearance in mesh units, is larger."""

ANGLES = 72
"""Directions (over the full circle) used for the rotated bounding box in the loop."""

BIG = 1e30

OBJECTIVES = (*LAYOUT_OBJECTIVES, "overlap")
"""Annealing objectives: those a run may choose, and overlap alone (the benchmark's naive formulation)."""

WARM_UP_ITERATIONS = 20
"""Iterations of the throw-away run that loads the compiled kernels before worker processes fork."""


@dataclass(frozen=True)
class Problem:
    """Everything a tree's annealing needs, independent of the tree (picklable).

    Attributes
    ----------
    samples : (N, 2) float64
        Boundary samples of all patches in local ``uv``, patch after patch.
    s_start, s_count : (n,) int64
        Slice of ``samples`` of each patch.
    s_spacing : (n,) float64
        Largest gap between samples of each patch (weights the overlap depth).
    hulls : (n, h, 2) float64
        Convex hull vertices per patch (padded by repeating the first).
    fields : DistanceFields
    width_mm, height_mm : float
        Usable hoop field (minus margins and allowances).
    size_lb : float
        ``sqrt(area / (width_mm * height_mm))``.
    area : float
        Total patch area in mesh units squared.
    clearance_mm : float
    fixed_scale : float
        Requested scale in mm per mesh unit, or 0 (scale follows the state).
    cap : float
        Pairs whose boxes are farther apart than this (mesh units) are not tested.
    penalty : float
    motions, allowed, ends : list
        Per boundary: hinge motions (K, 3, 3) taking patch ``b`` into patch
        ``a``'s frame, the allowed edge indices (j,), the glued-run end vertex
        ids (K, 2).
    pairs : list of (int, int)
        The two patches of each boundary.
    seams : SeamSamples
        Matched sample pairs on the two copies of every seam (the lacing term).
    lacing_weight : float
        Weight of the lacing term (``LayoutParams.lacing_weight``).
    """

    samples: np.ndarray
    s_start: np.ndarray
    s_count: np.ndarray
    s_spacing: np.ndarray
    hulls: np.ndarray
    fields: DistanceFields
    width_mm: float
    height_mm: float
    size_lb: float
    area: float
    clearance_mm: float
    fixed_scale: float
    cap: float
    penalty: float
    motions: list
    allowed: list
    ends: list
    pairs: list
    seams: SeamSamples
    lacing_weight: float

    @property
    def n(self) -> int:
        return int(len(self.s_start))


@dataclass(frozen=True)
class Schedule:
    """Annealing schedule: initial temperature, geometric cooling, iterations.

    ``patience``: once the penalty has its full weight (the second half of
    the iterations), stop after this many iterations in a row without a new
    best state; 0 runs every iteration.
    """

    t0: float
    cooling: float
    iterations: int
    patience: int = 0


@dataclass(frozen=True)
class TreeResult:
    """Best state found for one tree.

    Attributes
    ----------
    tree : int
        Index of the tree among the candidates.
    choice : (n - 1,) int64
        Touching chain edge of each tree edge (same order as ``Tree.edges``).
    cost, penalty, size : float
        Objective, penalty part and box size of the best state.
    states : int
        States evaluated.
    iterations : int
        Iterations run (fewer than the schedule's when it converged first).
    seconds : float
    final_tree : Tree
        The tree of the best state (differs from the start with topology moves).
    """

    tree: int
    choice: np.ndarray
    cost: float
    penalty: float
    size: float
    states: int
    seconds: float
    final_tree: Tree | None = None
    iterations: int = 0


@dataclass(frozen=True)
class Tree:
    """A rooted spanning tree: ``edges[e] = (boundary, parent, child)`` in BFS order."""

    root: int
    edges: tuple[tuple[int, int, int], ...]


def rooted_tree(n: int, root: int, kept: list[tuple[int, int, int]]) -> Tree:
    """Root a spanning tree given as ``(boundary, patch, patch)`` triples."""
    adj: dict[int, list[tuple[int, int]]] = {i: [] for i in range(n)}
    for b, u, v in kept:
        adj[u].append((b, v))
        adj[v].append((b, u))
    order, seen, queue = [], {root}, [root]
    while queue:
        u = queue.pop(0)
        for b, v in sorted(adj[u]):
            if v not in seen:
                seen.add(v)
                order.append((b, u, v))
                queue.append(v)
    return Tree(root, tuple(order))


def edge_motions(problem: Problem, boundary: int, parent: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Allowed edges of a tree edge, their child->parent motions and glued-run ends."""
    allowed = problem.allowed[boundary]
    m = problem.motions[boundary][allowed]
    if problem.pairs[boundary][0] != parent:
        m = invert_rigid(m)
    return allowed, m, problem.ends[boundary][allowed]


def junction_pairs(n: int, hinges: list[tuple[int, int, np.ndarray]]) -> np.ndarray:
    """(n, n) bool of patches glued together at a common point by hinges ``(u, v, end_ids)``.

    Two hinges that share a patch and an end vertex id glue their patches at
    the same point; patches of such a group of three or more meet there.
    """
    at: dict[int, list[tuple[int, int]]] = {}
    for u, v, ends in hinges:
        for g in ends:
            at.setdefault(int(g), []).append((u, v))
    out = np.zeros((n, n), dtype=bool)
    rows: list[int] = []
    cols: list[int] = []
    for pairs in at.values():
        if len(pairs) < 2:
            continue
        comp: dict[int, int] = {}
        for u, v in pairs:
            comp[_find(comp, u)] = _find(comp, v)
        groups: dict[int, list[int]] = {}
        for x in list(comp):
            groups.setdefault(_find(comp, x), []).append(x)
        for members in groups.values():
            if len(members) > 2:
                for x in members:
                    rows.extend([x] * len(members))
                    cols.extend(members)
    if rows:
        out[rows, cols] = True
    return out


def _find(comp: dict[int, int], x: int) -> int:
    """Union-find root of ``x`` (adds ``x`` as its own root if new)."""
    while comp.setdefault(x, x) != x:
        x = comp[x]
    return x


class Annealer:
    """One tree's annealing state and moves (see the module docstring)."""

    def __init__(self, problem: Problem, tree: Tree, objective: str = "bbox", topology: bool = True) -> None:
        if objective not in OBJECTIVES:
            raise ValueError(f"unknown annealing objective {objective!r}; use one of {OBJECTIVES}")
        self.p = problem
        self.objective = objective
        self.topology = topology
        n = problem.n
        self.n = n
        k = ANGLES
        ang = 2 * np.pi * np.arange(k) / k
        self.dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        half = np.arange(k // 2)
        self.w_idx = (half, half + k // 2)
        self.h_idx = ((half + k // 4) % k, (half + 3 * k // 4) % k)
        self.triu = np.triu(np.ones((n, n), dtype=bool), 1)
        f = problem.fields
        tol = OVERLAP_TOL * f.cell
        self.field_par = np.stack(
            [f.origin[:, 0], f.origin[:, 1], f.inv_cell, f.nx, f.ny, f.offset, tol], axis=1
        )
        # distance-field error plus half a sample gap: the annealing keeps this much extra clearance
        err = FIELD_ERROR * f.cell + 0.5 * problem.s_spacing
        self.gsafe = np.maximum(err[:, None], err[None, :])
        usable = [b for b, al in enumerate(problem.allowed) if len(al)]
        self.bnd = np.asarray(usable, dtype=np.int64)
        self.bnd_a = np.asarray([problem.pairs[b][0] for b in usable], dtype=np.int64)
        self.bnd_b = np.asarray([problem.pairs[b][1] for b in usable], dtype=np.int64)
        seams = problem.seams
        # the lacing term's factor: lacing_weight * (weighted mean gap) / sqrt(area)
        self.lacing_factor = (
            problem.lacing_weight / (float(seams.weight.sum()) * np.sqrt(problem.area))
            if objective == "lacing" and len(seams) else 0.0
        )
        scalars = [0.0] * 13
        scalars[kernel.S_WIDTH] = problem.width_mm
        scalars[kernel.S_HEIGHT] = problem.height_mm
        scalars[kernel.S_SIZE_LB] = problem.size_lb
        scalars[kernel.S_AREA] = problem.area
        scalars[kernel.S_CLEAR_MM] = problem.clearance_mm
        scalars[kernel.S_FIXED] = problem.fixed_scale
        scalars[kernel.S_CAP] = problem.cap
        scalars[kernel.S_FAR] = FAR_SLACK
        scalars[kernel.S_OVERLAP_W] = OVERLAP_WEIGHT
        scalars[kernel.S_BBOX] = 0.0 if objective == "overlap" else 1.0
        scalars[kernel.S_LACING] = self.lacing_factor
        scalars[kernel.S_SHEET] = SHEET_WEIGHT
        scalars[kernel.S_DEPTH] = SHEET_DEPTH
        self.k_seam_pat = np.ascontiguousarray(seams.patches, dtype=np.int64)
        self.k_seam_uv = np.ascontiguousarray(seams.uv, dtype=np.float64)
        self.k_seam_w = np.ascontiguousarray(seams.weight, dtype=np.float64)
        self.k_probes = np.asarray(SHEET_PROBES, dtype=np.float64)
        (self.k_hulls, self.k_dirs, self.k_fpar, self.k_values, self.k_samples, self.k_srange, self.k_gsafe,
         self.k_box, self.k_scal) = kernel.pack(
            problem.hulls, self.dirs, self.field_par, problem.s_spacing, f.values, problem.samples,
            problem.s_start, problem.s_count, self.gsafe, self.w_idx, self.h_idx, scalars,
        )
        self.states = 0
        self._motions: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._setup(tree)

    def _setup(self, tree: Tree) -> None:
        """Per-tree arrays: parents, motions, subtrees, adjacency, junction neighbours."""
        n = self.n
        self.tree = tree
        self.parent = np.full(n, -1, dtype=np.int64)
        self.allowed, self.mot, self.ends = [], [], []
        self.sub: list[np.ndarray] = []
        children: dict[int, list[int]] = {i: [] for i in range(n)}
        for b, u, v in tree.edges:
            self.parent[v] = u
            children[u].append(v)
            al, m, en = self.edge_motions(b, u)
            self.allowed.append(al)
            self.mot.append(m)
            self.ends.append(en)
        for _b, _u, v in tree.edges:
            stack, members = [v], []
            while stack:
                x = stack.pop()
                members.append(x)
                stack.extend(children[x])
            self.sub.append(np.asarray(sorted(members), dtype=np.int64))
        self.adj = np.zeros((n, n), dtype=bool)
        for _b, u, v in tree.edges:
            self.adj[u, v] = self.adj[v, u] = True
        np.fill_diagonal(self.adj, True)
        self.rest_mask = []
        for sub in self.sub:
            rest = np.ones(n, dtype=bool)
            rest[sub] = False
            self.rest_mask.append(rest)
        # tree edges sharing a patch with each tree edge (junctions can only form among them)
        self.near_edges = []
        for e, (_b, u, v) in enumerate(tree.edges):
            self.near_edges.append([f for f, (_b2, u2, v2) in enumerate(tree.edges) if f != e and {u2, v2} & {u, v}])
        self.movable = np.asarray([e for e, al in enumerate(self.allowed) if len(al) > 1], dtype=np.int64)
        self.in_sub = [~r for r in self.rest_mask]
        # the kernels' view of the tree: edge ends and motions padded to the longest edge list
        self.k_eu = np.asarray([u for _b, u, _v in tree.edges], dtype=np.int64)
        self.k_ev = np.asarray([v for _b, _u, v in tree.edges], dtype=np.int64)
        longest = max((len(m) for m in self.mot), default=1)
        self.k_mot = np.zeros((len(self.mot), longest, 3, 3))
        for e, m in enumerate(self.mot):
            self.k_mot[e, : len(m)] = m
        self.kept = np.zeros(len(self.p.allowed), dtype=bool)
        self.kept[[b for b, _u, _v in tree.edges]] = True

    def edge_motions(self, boundary: int, parent: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`edge_motions`, kept for the run: topology moves ask for the same ones again."""
        key = (boundary, parent)
        got = self._motions.get(key)
        if got is None:
            got = self._motions[key] = edge_motions(self.p, boundary, parent)
        return got

    # ---------------------------------------------------------------- state
    def place(self, choice: np.ndarray) -> np.ndarray:
        """Global transforms (n, 3, 3) of every patch for a choice of edges."""
        t = np.zeros((self.n, 3, 3))
        t[self.tree.root] = np.eye(3)
        for e, (_b, u, v) in enumerate(self.tree.edges):
            t[v] = t[u] @ self.mot[e][choice[e]]
        return t

    def extents(self, t: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Hull support values (len(idx), ANGLES) of patches ``idx`` under ``t``."""
        h = self.p.hulls[idx]
        g = np.einsum("sij,shj->shi", t[idx, :2, :2], h) + t[idx, None, :2, 2]
        return (g @ self.dirs.T).max(axis=1)

    def size_of(self, ext: np.ndarray) -> float:
        """Hoop-aspect box size (mesh units per usable mm) from per-patch extents."""
        e = ext.max(axis=0)
        w = e[self.w_idx[0]] + e[self.w_idx[1]]
        h = e[self.h_idx[0]] + e[self.h_idx[1]]
        return float(np.min(np.maximum(w / self.p.width_mm, h / self.p.height_mm)))

    def exempt(self, choice: np.ndarray, extra: tuple | None = None, drop: int = -1) -> np.ndarray:
        """Pairs that meet at a glued corner point (n, n) bool: no clearance between them.

        ``extra = (u, v, ends)`` adds a hinge and ``drop`` removes tree edge
        ``drop`` (for evaluating a topology move).
        """
        hinges = [(u, v, self.ends[e][choice[e]]) for e, (_b, u, v) in enumerate(self.tree.edges) if e != drop]
        if extra is not None:
            hinges.append(extra)
        return junction_pairs(self.n, hinges)

    def junction_may_change(self, e: int, old: int, new: int, choice: np.ndarray) -> bool:
        ends = set(self.ends[e][old].tolist()) | set(self.ends[e][new].tolist())
        return any(set(self.ends[f][choice[f]].tolist()) & ends for f in self.near_edges[e])

    def pair_terms(self, t: np.ndarray, q: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Approximate distance and overlap of patch pairs ``(q[i], r[i])``.

        Returns
        -------
        dmin : (m,) float64
            Smallest signed distance between the two boundaries (negative:
            one reaches inside the other).
        overlap : (m,) float64
            Summed penetration depth times sample spacing (about the area).
        """
        m = len(q)
        if m == 0:
            return np.zeros(0), np.zeros(0)
        p = self.p
        own = np.concatenate([q, r])
        oth = np.concatenate([r, q])
        rel = np.einsum("mij,mjk->mik", invert_rigid(t[own]), t[oth])
        cnt = p.s_count[oth]
        starts = np.cumsum(cnt) - cnt
        pid = np.repeat(np.arange(2 * m), cnt)
        idx = np.arange(int(cnt.sum())) + np.repeat(p.s_start[oth] - starts, cnt)
        g = rel[pid]
        xy = np.einsum("sij,sj->si", g[:, :2, :2], p.samples[idx]) + g[:, :2, 2]
        d = p.fields.at(own[pid], xy, BIG)
        tol = OVERLAP_TOL * p.fields.cell[own[pid]]
        dmin = np.minimum.reduceat(d, starts)
        pen = np.add.reduceat(np.maximum(0.0, -d - tol) * p.s_spacing[oth[pid]], starts)
        return np.minimum(dmin[:m], dmin[m:]), pen[:m] + pen[m:]

    def clearance_units(self, size: float) -> float:
        """The clearance in mesh units for a state of box size ``size`` (or at the requested scale)."""
        p = self.p
        return p.clearance_mm / p.fixed_scale if p.fixed_scale > 0 else p.clearance_mm * size

    def near_pair_terms(
        self, t: np.ndarray, ext: np.ndarray, size: float, q: np.ndarray, r: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`pair_terms` for the pairs that may come within the clearance; a bound for the rest.

        The hulls' support values along the ``ANGLES`` directions give, for
        each pair, the widest gap between their projections: a lower bound
        of their distance. A pair whose bound exceeds ``FAR_SLACK`` times the
        clearance (plus its field error) can neither overlap nor fall short
        of the clearance, in this state or one up to ``FAR_SLACK`` times as
        large, so its distance terms are not sampled: its bound stands for
        its distance and its overlap is 0. The cost is unchanged.
        """
        if len(q) == 0:
            return np.zeros(0), np.zeros(0)
        k = ANGLES
        gap = (-ext[r][:, (np.arange(k) + k // 2) % k] - ext[q]).max(axis=1)
        c_u = self.clearance_units(size)
        near = gap < FAR_SLACK * (c_u + self.gsafe[q, r])
        d = gap.copy()
        o = np.zeros(len(q))
        if near.any():
            d[near], o[near] = self.pair_terms(t, q[near], r[near])
        return d, o

    def candidates(
        self, ext: np.ndarray, rows: np.ndarray, cols_mask: np.ndarray, adj: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Non-adjacent pairs (row in ``rows``, column in mask) whose boxes come within ``cap``."""
        k = ANGLES
        xmax, xmin = ext[:, 0], -ext[:, k // 2]
        ymax, ymin = ext[:, k // 4], -ext[:, 3 * k // 4]
        c = self.p.cap
        near = (
            (xmin[rows, None] <= xmax[None, :] + c)
            & (xmin[None, :] <= xmax[rows, None] + c)
            & (ymin[rows, None] <= ymax[None, :] + c)
            & (ymin[None, :] <= ymax[rows, None] + c)
            & cols_mask[None, :]
            & ~(self.adj if adj is None else adj)[rows]
        )
        i, j = np.nonzero(near)
        return rows[i], j

    def cost(
        self, size: float, dmin: np.ndarray, ov: np.ndarray, exempt: np.ndarray, adj: np.ndarray | None = None
    ) -> tuple[float, float]:
        """Size term and unweighted penalty of a state from its box size and pair matrices.

        The objective is ``base + weight * penalty``; the weight grows during
        the run (see :meth:`run`).
        """
        p = self.p
        c_u = self.clearance_units(size)
        mask = self.triu & ~(self.adj if adj is None else adj) & ~exempt
        viol = np.maximum(0.0, c_u + self.gsafe[mask] - dmin[mask]).sum() / c_u if c_u > 0 else 0.0
        # overlap is counted in clearance squares and weighs more than any clearance shortfall
        unit = max(c_u, 0.01 * np.sqrt(p.area)) ** 2
        pen = OVERLAP_WEIGHT * float(ov[self.triu].sum()) / unit + float(viol)
        base = 0.0 if self.objective == "overlap" else size / p.size_lb
        return base, pen

    def rungs(self, t: np.ndarray) -> np.ndarray:
        """Each seam sample's rung under transforms ``t``: its length, surcharged over the sheet (S,)."""
        gap, cover = seam_gaps(self.p.seams, t, self.p.fields)
        return gap * (1 + SHEET_WEIGHT * cover)

    def lacing_term(
        self, t: np.ndarray, size: float, adj: np.ndarray | None = None, exempt: np.ndarray | None = None
    ) -> float:
        """The lacing term of a state (0 unless the objective is ``"lacing"``).

        A rung between two patches that must keep the clearance (neither
        tree-adjacent nor meeting at a glued corner, ``adj`` and ``exempt``)
        counts at least the clearance: copies cannot come closer without a
        collision, so the term does not pull them into one.
        """
        if not self.lacing_factor:
            return 0.0
        a, b = self.p.seams.patches[:, 0], self.p.seams.patches[:, 1]
        apart = ~(self.adj if adj is None else adj)[a, b]
        if exempt is not None:
            apart &= ~exempt[a, b]
        rungs = self.rungs(t)
        rungs = np.where(apart, np.maximum(rungs, self.clearance_units(size)), rungs)
        return self.lacing_factor * float(np.dot(self.p.seams.weight, rungs))

    # ---------------------------------------------------------------- annealing
    def initial(self) -> np.ndarray:
        return np.asarray([len(al) // 2 for al in self.allowed], dtype=np.int64)

    def evaluate(self, choice: np.ndarray):
        """Full evaluation of a state: transforms, extents, pair matrices, cost."""
        t = self.place(choice)
        ext = self.extents(t, np.arange(self.n))
        dmin = np.full((self.n, self.n), BIG)
        ov = np.zeros((self.n, self.n))
        i, j = self.candidates(ext, np.arange(self.n), np.ones(self.n, dtype=bool))
        keep = i < j
        i, j = i[keep], j[keep]
        d, o = self.pair_terms(t, i, j)
        dmin[i, j] = dmin[j, i] = d
        ov[i, j] = ov[j, i] = o
        ex = self.exempt(choice)
        size = self.size_of(ext)
        base, pen = self.cost(size, dmin, ov, ex)
        return t, ext, dmin, ov, ex, size, base + self.lacing_term(t, size, self.adj, ex), pen

    def run(self, schedule: Schedule, seed: int, tree_index: int = 0, cancel: CancelToken | None = None) -> TreeResult:
        """Anneal from the middle edges; return the best state seen.

        Two kinds of move: change one kept boundary's touching edge (the
        paper's; with the lacing term, ``APEX_MOVES`` of them jump to an end
        of the boundary), or -- with ``topology`` -- exchange a kept boundary
        for another unpruned boundary joining the same two parts of the tree
        (the subtree below it is re-hinged elsewhere).
        """
        t_start = time.perf_counter()
        rng = np.random.default_rng(seed)
        choice = self.initial()
        t, ext, dmin, ov, ex, size, base, pen = self.evaluate(choice)
        heavy = self.p.penalty
        best = (base + heavy * pen, pen, size, choice.copy(), self.tree)
        t_n, ext_n, dmin_n, ov_n = np.empty_like(t), np.empty_like(ext), np.empty_like(dmin), np.empty_like(ov)
        rungs = self.rungs(t) if self.lacing_factor else np.zeros(len(self.p.seams))
        rungs_n = np.empty_like(rungs)
        self.states = 1
        temp = schedule.t0
        n_it = schedule.iterations
        uni = rng.random((n_it, 4))
        logu = np.log(rng.random(n_it) + 1e-300)
        patience = schedule.patience
        last_best = 0
        ran = 0
        for it in range(n_it):
            if cancel is not None and it % 256 == 0:
                cancel.check()
            if patience and 2 * it >= n_it and it - last_best >= patience:
                break
            ran = it + 1
            # penalty weight grows geometrically from 1 to the heavy weight, so
            # early states may cross overlaps while the result ends free of them
            weight = PENALTY_START * (heavy / PENALTY_START) ** min(1.0, 2.0 * it / max(1, n_it - 1))
            threshold = base + weight * pen - temp * logu[it]
            temp *= schedule.cooling
            if not len(self.tree.edges):
                break
            move = self._propose(uni[it], choice, t)
            if move is None:
                continue
            self.states += 1
            e, s, delta, new_edge = move
            size_n = kernel.move(t, ext, s, delta, self.k_hulls, self.k_dirs, self.k_box, self.k_scal, t_n, ext_n)
            # a move whose box (and lacing) alone already fails the Metropolis test needs no distances
            box_n = 0.0 if self.objective == "overlap" else size_n / self.p.size_lb
            if box_n > threshold:
                continue
            _b, u, v = self.tree.edges[e]
            if new_edge is None:
                old = int(choice[e])
                choice[e] = self._last_new
                adj_n = self.adj
                ex_n = self.exempt(choice) if self.junction_may_change(e, old, self._last_new, choice) else ex
            else:
                b2, y, x, k2 = new_edge
                adj_n = self.adj.copy()
                adj_n[u, v] = adj_n[v, u] = False
                adj_n[x, y] = adj_n[y, x] = True
                _al2, _m2, en2 = self.edge_motions(b2, y)
                ex_n = self.exempt(choice, extra=(y, x, en2[k2]), drop=e)
            lacing_n = 0.0
            if self.lacing_factor:
                lacing_n = kernel.lacing(
                    t_n, self.in_sub[e], rungs, self.k_seam_pat, self.k_seam_uv, self.k_seam_w, self.k_probes,
                    self.k_fpar, self.k_values, self.k_scal, size_n, adj_n, ex_n, rungs_n,
                )
                if box_n + lacing_n > threshold:
                    if new_edge is None:
                        choice[e] = old
                    continue
            base_n, pen_n = kernel.pairs_and_cost(
                t_n, ext_n, size_n, self.in_sub[e], adj_n, ex_n, dmin, ov, self.k_fpar, self.k_values,
                self.k_samples, self.k_srange, self.k_gsafe, self.k_scal, dmin_n, ov_n,
            )
            base_n += lacing_n
            if base_n + weight * pen_n <= threshold:
                # the candidate's buffers become the state's; the old ones are reused next time
                t, t_n, ext, ext_n = t_n, t, ext_n, ext
                dmin, dmin_n, ov, ov_n = dmin_n, dmin, ov_n, ov
                rungs, rungs_n = rungs_n, rungs
                ex, size, base, pen = ex_n, size_n, base_n, pen_n
                f = base + heavy * pen
                if new_edge is not None:
                    choice = self._rehinge(e, new_edge, choice)
                # compose the hinges afresh: products of deltas would drift from rigid motions
                kernel.place(self.tree.root, self.k_eu, self.k_ev, self.k_mot, choice, t)
                # the box size breaks ties only for the box objective: overlap-only keeps
                # the first overlap-free state, as a naive implementation does
                tie = size < best[2] if self.objective != "overlap" else False
                if f < best[0] or (f == best[0] and tie):
                    best = (f, pen, size, choice.copy(), self.tree)
                    last_best = it
            elif new_edge is None:
                choice[e] = old
        return TreeResult(
            tree_index, best[3], float(best[0]), float(best[1]), float(best[2]), self.states,
            time.perf_counter() - t_start, best[4], ran,
        )

    def _propose(self, r: np.ndarray, choice: np.ndarray, t: np.ndarray):
        """A random move: ``(tree edge, moved patches, rigid delta, new edge or None)``."""
        n_edges = len(self.tree.edges)
        if self.topology and r[0] < TOPOLOGY_MOVES:
            e = int(r[1] * n_edges)
            _b, u, v = self.tree.edges[e]
            ins = self.in_sub[e]
            cross = np.flatnonzero((ins[self.bnd_a] != ins[self.bnd_b]) & ~self.kept[self.bnd])
            if len(cross):
                c = int(cross[int(r[2] * len(cross))])
                b2 = int(self.bnd[c])
                a2, bb2 = int(self.bnd_a[c]), int(self.bnd_b[c])
                y, x = (a2, bb2) if not ins[a2] else (bb2, a2)
                al2, m2, _en2 = self.edge_motions(b2, y)
                k2 = int(r[3] * len(al2))
                delta = kernel.hinge_delta(t[y], m2[k2], t[x])
                return e, self.sub[e], delta, (b2, y, x, k2)
        if not len(self.movable):
            return None
        e = int(self.movable[int(r[1] * len(self.movable))])
        al = self.allowed[e]
        old = int(choice[e])
        if self.lacing_factor and r[2] < APEX_MOVES:
            # touch at one end of the boundary: the opening then starts at the corner there
            new = 0 if r[3] < 0.5 else len(al) - 1
            if new == old:
                new = len(al) - 1 - old
        elif r[2] < 0.5:
            new = int(r[3] * (len(al) - 1))
            new += new >= old
        else:
            step = 1 + int(r[3] * 3)
            new = old + (step if r[2] < 0.75 else -step)
            if not 0 <= new < len(al):
                new = old - (new - old)
            new = min(max(new, 0), len(al) - 1)
            if new == old:
                new = (old + 1) % len(al)
        _b, u, v = self.tree.edges[e]
        self._last_new = new
        delta = kernel.hinge_delta(t[u], self.mot[e][new], t[v])
        return e, self.sub[e], delta, None

    def _rehinge(self, e: int, new_edge: tuple[int, int, int, int], choice: np.ndarray) -> np.ndarray:
        """Replace tree edge ``e`` by ``new_edge`` and rebuild the tree; returns the new choice."""
        b2, y, x, k2 = new_edge
        by_boundary = {b: int(choice[i]) for i, (b, _u, _v) in enumerate(self.tree.edges) if i != e}
        by_boundary[b2] = k2
        kept = [(b, u, v) for i, (b, u, v) in enumerate(self.tree.edges) if i != e] + [(b2, y, x)]
        tree = rooted_tree(self.n, self.tree.root, kept)
        self._setup(tree)
        # indices into a boundary's allowed edges do not depend on which side is the parent
        return np.asarray([by_boundary[b] for b, _u, _v in tree.edges], dtype=np.int64)


# ------------------------------------------------------------------ running trees

def _anneal_job(problem: Problem, job: tuple[int, Tree, int, Schedule, str]) -> TreeResult:
    index, tree, seed, schedule, objective = job
    return Annealer(problem, tree, objective).run(schedule, seed, index)


def anneal_trees(
    problem: Problem,
    trees: list[Tree],
    seeds: list[int],
    schedule: Schedule,
    *,
    objective: str = "bbox",
    workers: int = 1,
    progress: Progress,
    cancel: CancelToken,
) -> list[TreeResult]:
    """Anneal every tree (in ``workers`` processes) and return results in tree order.

    Raises
    ------
    Cancelled
        If the token is set; the worker processes are stopped.
    embroform.procpool.ProcessDied
        If a worker process ends before it returned its tree (never a wait for ever).
    """
    jobs = [(i, tr, sd, schedule, objective) for i, (tr, sd) in enumerate(zip(trees, seeds, strict=True))]
    results: list[TreeResult] = []
    if workers <= 1 or len(jobs) <= 1:
        for k, job in enumerate(jobs):
            cancel.check()
            index, tree, seed, sch, obj = job
            results.append(Annealer(problem, tree, obj).run(sch, seed, index, cancel))
            progress("layout", 0.1 + 0.8 * (k + 1) / len(jobs), f"tree {k + 1}/{len(jobs)} annealed")
        return results
    if procpool.START_METHOD == "fork":
        # compile the kernels (first run on a machine) or load them from the cache once, here,
        # so that the forked workers inherit them instead of each doing it again
        progress("layout", 0.1, "loading the annealing kernels (compiled on a machine's first run)")
        Annealer(problem, trees[0], objective).run(Schedule(schedule.t0, schedule.cooling, WARM_UP_ITERATIONS), 0)

    def annealed(done: int, total: int) -> None:
        progress("layout", 0.1 + 0.8 * done / total, f"tree {done}/{total} annealed")

    with procpool.ProcessPool(partial(_anneal_job, problem), min(workers, len(jobs)), name="embroform-anneal") as pool:
        return pool.map(jobs, cancel=cancel, on_result=annealed)


def states_per_second(results: list[TreeResult], wall_seconds: float) -> float:
    """Throughput of all workers together (evaluated states per wall-clock second)."""
    total = sum(r.states for r in results)
    return total / wall_seconds if wall_seconds > 0 else math.inf
