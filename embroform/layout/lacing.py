"""The lacing the layout leaves: how far apart the two copies of each seam lie.

Every boundary of the patch graph appears twice in the layout, once on each
of its two patches, except where it is glued (a kept boundary's touching
span). The lacing zig-zags between the two copies, and when the string is
pulled each rung shortens to nothing (docs/layout.md, "The lacing term"). So
the zig-zag a layout needs grows with the distance between matched points of
the two copies, and a rung that lies over its own patches (copies facing
away from each other, across the sheet rather than across an opening) cannot
shorten at all.

Matched points are the same point of the same mesh edge on the two patches:
a seam parameter ``s = j + f`` on chain edge ``j`` gives one point in each
patch's ``uv`` (as the merge points are matched, docs/route.md). Each seam
gets a few such pairs, spread evenly in 3D arc length, fixed in the patches'
own frames; a state of the annealing only moves them with their patches.

The lacing cost of a layout, in mesh units, is the length-weighted mean gap::

    cost = sum_i w_i * g_i * (1 + SHEET_WEIGHT * cover_i) / sum_i w_i

``w_i`` is the 3D seam length sample ``i`` stands for, ``g_i`` the distance
between its two copies, ``cover_i`` the fraction of the ``SHEET_PROBES``
points on the straight segment between them that lie inside one of the
seam's two patches (deeper than ``SHEET_DEPTH`` distance-field cells).
Glued samples have ``g_i = 0``. A sample's term depends on its two patches'
placements only, so a move of the annealing re-measures only the samples of
seams between the moved subtree and the rest. A rung across a third patch is
not surcharged: it is long, and its length counts. :func:`seam_gaps`
computes the terms with numpy (the reference for the compiled kernel
:func:`embroform.layout.kernel.lacing`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..flatten import FlatPatches
from .geometry import DistanceFields, Hinge, invert_rigid

LACING_SAMPLES = 256
"""Matched sample pairs over all seams together (spread in proportion to the seams' lengths)."""

MIN_SEAM_SAMPLES = 2
"""Sample pairs on every seam, however short."""

SHEET_WEIGHT = 2.0
"""Extra cost of a rung lying wholly over its own patches, in units of its length (a rung over
the sheet cannot shorten when the string is pulled, so it counts three times)."""

SHEET_PROBES = (0.25, 0.5, 0.75)
"""Points along a rung (fractions of its length) tested for lying over a patch."""

SHEET_DEPTH = 1.0
"""A probe lies over a patch when it is this many distance-field cells inside it (so that a
rung grazing a boundary, or ending on one, does not count)."""


@dataclass(frozen=True)
class SeamSamples:
    """Matched point pairs on the two copies of every seam, in the patches' own frames.

    Attributes
    ----------
    patches : (S, 2) int64
        The two patches of the sample's seam (``Hinge.a``, ``Hinge.b``).
    uv : (S, 4) float64
        The point in patch ``patches[:, 0]``'s ``uv`` (columns 0, 1) and the
        same point in patch ``patches[:, 1]``'s ``uv`` (columns 2, 3).
    weight : (S,) float64
        3D seam length the sample stands for (mesh units); they sum to the
        total length of all seams.
    boundary : (S,) int64
        Boundary index of the sample's seam.
    """

    patches: np.ndarray
    uv: np.ndarray
    weight: np.ndarray
    boundary: np.ndarray

    def __len__(self) -> int:
        return int(len(self.weight))


def seam_samples(
    hinges: list[Hinge], flat: FlatPatches, vertices: np.ndarray, count: int = LACING_SAMPLES
) -> SeamSamples:
    """Matched sample pairs along every boundary (pruned ones too: they are laced like any other).

    Parameters
    ----------
    hinges : list of Hinge
        One per boundary (their chains and local vertex indices).
    flat : FlatPatches
    vertices : (V, 3) float64
        Mesh vertices (for the 3D arc length along each chain).
    count : int
        About this many pairs in all; each seam gets at least ``MIN_SEAM_SAMPLES``.
    """
    lengths = [np.linalg.norm(np.diff(vertices[h.chain], axis=0), axis=1) for h in hinges]
    total = float(sum(seg.sum() for seg in lengths)) or 1.0
    pats, uvs, weights, bounds = [], [], [], []
    for h, seg in zip(hinges, lengths, strict=True):
        length = float(seg.sum())
        if length <= 0:
            continue
        m = max(MIN_SEAM_SAMPLES, int(round(count * length / total)))
        at = (np.arange(m) + 0.5) / m * length
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        j = np.clip(np.searchsorted(cum, at, side="right") - 1, 0, len(seg) - 1)
        f = ((at - cum[j]) / np.maximum(seg[j], 1e-300))[:, None]
        ua, ub = flat.patches[h.a].uv, flat.patches[h.b].uv
        pa = (1 - f) * ua[h.local_a[j]] + f * ua[h.local_a[j + 1]]
        pb = (1 - f) * ub[h.local_b[j]] + f * ub[h.local_b[j + 1]]
        pats.append(np.tile([h.a, h.b], (m, 1)))
        uvs.append(np.hstack([pa, pb]))
        weights.append(np.full(m, length / m))
        bounds.append(np.full(m, h.boundary))
    if not pats:
        return SeamSamples(np.zeros((0, 2), np.int64), np.zeros((0, 4)), np.zeros(0), np.zeros(0, np.int64))
    return SeamSamples(
        np.vstack(pats).astype(np.int64), np.vstack(uvs), np.concatenate(weights),
        np.concatenate(bounds).astype(np.int64),
    )


def seam_gaps(seams: SeamSamples, t: np.ndarray, fields: DistanceFields) -> tuple[np.ndarray, np.ndarray]:
    """Distance between the two copies of each sample, and the share of its rung over a patch.

    Parameters
    ----------
    seams : SeamSamples
    t : (n, 3, 3) float64
        Placement of every patch (mesh units).
    fields : DistanceFields
        The patches' signed distance fields (for the probes).

    Returns
    -------
    gap : (S,) float64
        Distance between the copies (mesh units).
    cover : (S,) float64
        Fraction of the ``SHEET_PROBES`` on the segment between the copies
        that lie inside one of the seam's two patches.
    """
    a, b = seams.patches[:, 0], seams.patches[:, 1]
    pa = np.einsum("sij,sj->si", t[a, :2, :2], seams.uv[:, :2]) + t[a, :2, 2]
    pb = np.einsum("sij,sj->si", t[b, :2, :2], seams.uv[:, 2:]) + t[b, :2, 2]
    gap = np.linalg.norm(pb - pa, axis=1)
    probes = np.stack([pa + q * (pb - pa) for q in SHEET_PROBES], axis=1)  # (S, P, 2)
    inv = invert_rigid(t)
    covered = np.zeros(probes.shape[:2], dtype=bool)
    for own in (a, b):
        local = np.einsum("sij,spj->spi", inv[own, :2, :2], probes) + inv[own, None, :2, 2]
        patch = np.repeat(own, len(SHEET_PROBES))
        d = fields.at(patch, local.reshape(-1, 2), np.inf).reshape(covered.shape)
        covered |= d < -SHEET_DEPTH * fields.cell[own][:, None]
    return gap, covered.mean(axis=1)


def lacing_cost(seams: SeamSamples, gap: np.ndarray, cover: np.ndarray) -> float:
    """Length-weighted mean gap with rungs over the sheet surcharged (mesh units; module docstring)."""
    if not len(seams):
        return 0.0
    return float(np.sum(seams.weight * gap * (1 + SHEET_WEIGHT * cover)) / seams.weight.sum())


@dataclass(frozen=True)
class LacingFigures:
    """What a layout leaves to lace, in mesh units (the layout scales them to mm).

    Attributes
    ----------
    cost : float
        :func:`lacing_cost` of the layout (all seams, glued parts count 0).
    open_gap_mean, open_gap_max : float
        Mean and largest distance between matched copies over the samples of
        the open seams (boundaries not kept in the spanning tree); 0 when
        every boundary is kept.
    farthest : (k, 4) float64
        The ``FARTHEST_SEAMS`` open seams whose copies lie farthest apart on
        average, farthest first: boundary index, its two patches, mean gap.
    without_v : (m, 4) float64
        The open seams that no tree can open as a V (:func:`seams_without_v`),
        farthest first, in the same columns.
    without_v_share : float
        Their share of the lacing cost (0 to 1).
    """

    cost: float
    open_gap_mean: float
    open_gap_max: float
    farthest: np.ndarray
    without_v: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    without_v_share: float = 0.0


def lacing_figures(
    seams: SeamSamples, t: np.ndarray, fields: DistanceFields, kept: np.ndarray, no_v: frozenset[int] = frozenset()
) -> LacingFigures:
    """:class:`LacingFigures` of a placement ``t`` (n, 3, 3) with kept boundaries ``kept`` (k,) int.

    ``no_v`` are the boundaries no tree can open as a V (:func:`seams_without_v`); the open ones
    among them are listed, farthest first, with their share of the lacing cost.
    """
    gap, cover = seam_gaps(seams, t, fields)
    open_ = ~np.isin(seams.boundary, kept)
    g = gap[open_]
    rows = []
    for b in np.unique(seams.boundary[open_]):
        at = seams.boundary == b
        a, c = seams.patches[at][0]
        rows.append((float(b), float(a), float(c), float(gap[at].mean())))
    rows.sort(key=lambda r: -r[3])
    term = seams.weight * gap * (1 + SHEET_WEIGHT * cover)
    blocked = open_ & np.isin(seams.boundary, list(no_v))
    return LacingFigures(
        lacing_cost(seams, gap, cover), float(g.mean()) if len(g) else 0.0, float(g.max()) if len(g) else 0.0,
        np.asarray(rows[:FARTHEST_SEAMS], dtype=np.float64).reshape(-1, 4),
        np.asarray([r for r in rows if int(r[0]) in no_v], dtype=np.float64).reshape(-1, 4),
        float(term[blocked].sum() / term.sum()) if term.sum() > 0 else 0.0,
    )


def seams_without_v(hinges: list[Hinge], pruned: tuple[int, ...]) -> frozenset[int]:
    """Boundaries that no spanning tree can open as a V, whatever the touching edges.

    A seam opens as a V with its apex at one of its corners when the patches
    around that corner are joined through the other boundaries ending there,
    each touching at the corner (a fan, :func:`fan_tree`). A pruned boundary
    cannot be kept, so a corner where another boundary ending there is pruned
    cannot be the apex. A seam with no such corner free (or a closed loop,
    which has no corners) is laced wherever the tree puts its two copies:
    its rungs are as long as the tree path between its patches makes them.
    Only a new segmentation (other corners, fewer pruned boundaries) helps.

    Parameters
    ----------
    hinges : list of Hinge
    pruned : tuple of int
        Boundaries pruned because their patches overlap wherever they touch.

    Returns
    -------
    frozenset of int
        Boundary indices (pruned ones included: their copies can still form a V).
    """
    return frozenset(b for b, corners in _pruned_at_corners(hinges, pruned).items() if all(corners))


def v_blockers(
    hinges: list[Hinge], pruned: tuple[int, ...], without_v: np.ndarray, lengths: dict[int, float]
) -> list[tuple[int, float]]:
    """Pruned boundaries ranked by the open seams without a V they keep from opening at a corner.

    An open seam without a V (:func:`seams_without_v`) has a pruned boundary
    among the others ending at each of its corners. Each such pruned
    boundary is charged the seam's mean gap times its length (its share of
    the lacing cost, as :func:`lacing_cost` weighs it) once per seam; a
    split that makes it usable, or takes it away from the corner, is what
    could let the seam open as a V there.

    Parameters
    ----------
    hinges : list of Hinge
    pruned : tuple of int
    without_v : (m, 4) float64
        The layout's open seams without a V: boundary, its two patches, mean gap.
    lengths : dict
        Boundary index -> its 3D length.

    Returns
    -------
    list of (boundary, charge)
        Highest charge first, then lowest boundary index.
    """
    blocked = _pruned_at_corners(hinges, pruned)
    charge: dict[int, float] = {}
    for row in without_v:
        seam = int(row[0])
        for o in set().union(*blocked[seam]):
            charge[o] = charge.get(o, 0.0) + float(row[3]) * lengths[seam]
    return sorted(charge.items(), key=lambda kv: (-kv[1], kv[0]))


FARTHEST_SEAMS = 3
"""Open seams named in a layout's figures as the ones whose copies lie farthest apart."""

FAN_BIAS = 4.0
"""How much more likely the fan draw (:func:`fan_tree`) takes a boundary that continues a fan."""


def fan_tree(
    n: int,
    hinges: list[Hinge],
    lengths: dict[int, float],
    usable: list[int],
    rng: np.random.Generator,
    bias: float = FAN_BIAS,
) -> list[tuple[int, int, int]]:
    """A random spanning tree grown in fans around shared corners (randomised Prim).

    From a random patch the tree grows one boundary at a time, each drawn
    among those joining the tree to a new patch with probability in
    proportion to its length, times ``1 + bias`` when it continues a fan: it
    ends at a corner where a kept boundary already ends that serves no other
    corner. Both then serve that corner (their touching edges belong there,
    see :func:`apex_choice`). A corner whose patches are all joined through
    boundaries ending there, touching there, leaves its one open seam as a
    V opening with its apex at the corner; a chain of patches joined end to
    end leaves a seam whose copies lie at the two ends of the chain.

    Parameters
    ----------
    n : int
        Number of patches.
    hinges : list of Hinge
        One per boundary (their patches and chains).
    lengths : dict
        Boundary index -> its length (positive).
    usable : list of int
        Boundaries the tree may keep (not pruned); they must connect all patches.
    rng : numpy Generator
    bias : float

    Returns
    -------
    list of (boundary, patch, patch)
        The ``n - 1`` kept boundaries.
    """
    ends = {b: _corners(hinges[b]) for b in usable}
    serves: dict[int, int] = {}  # kept boundary -> the corner it serves (absent: none yet)
    at: dict[int, list[int]] = {}  # corner -> kept boundaries ending there
    in_tree = np.zeros(n, dtype=bool)
    in_tree[int(rng.integers(n))] = True
    out: list[tuple[int, int, int]] = []
    while len(out) < n - 1:
        frontier = [b for b in usable if in_tree[hinges[b].a] != in_tree[hinges[b].b]]
        if not frontier:
            raise ValueError("the usable boundaries do not connect every patch")
        fan = [_fan_corner(ends[b], at, serves) for b in frontier]
        w = np.asarray([lengths[b] * (1.0 + bias * (c is not None)) for b, c in zip(frontier, fan, strict=True)])
        k = int(np.searchsorted(np.cumsum(w), rng.random() * w.sum(), side="right"))
        b, corner = frontier[min(k, len(frontier) - 1)], fan[min(k, len(frontier) - 1)]
        if corner is not None:
            serves[b] = corner
            for other in at[corner]:
                serves.setdefault(other, corner)
        for c in ends[b]:
            at.setdefault(c, []).append(b)
        h = hinges[b]
        in_tree[h.a] = in_tree[h.b] = True
        out.append((b, h.a, h.b))
    return out


def _pruned_at_corners(hinges: list[Hinge], pruned: tuple[int, ...]) -> dict[int, list[set[int]]]:
    """Boundary index -> per corner of its chain, the other pruned boundaries ending there."""
    at: dict[int, list[int]] = {}
    for h in hinges:
        for c in _corners(h):
            at.setdefault(c, []).append(h.boundary)
    bad = set(pruned)
    return {h.boundary: [{b for b in at[c] if b != h.boundary and b in bad} for c in _corners(h)] for h in hinges}


def _corners(h: Hinge) -> tuple[int, ...]:
    """The end vertices of a boundary's chain (none for a closed loop)."""
    return () if h.closed else (int(h.chain[0]), int(h.chain[-1]))


def _fan_corner(ends: tuple[int, ...], at: dict[int, list[int]], serves: dict[int, int]) -> int | None:
    """A corner of a boundary where a kept boundary ends that is free to serve it, or None."""
    for c in ends:
        if any(serves.get(b, c) == c for b in at.get(c, ())):
            return c
    return None
