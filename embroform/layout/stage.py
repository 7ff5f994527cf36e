"""The connected 2D layout: all patches packed into one piece that fills the hoop.

Paper section 4.1, second half. The flattened patches are joined into one
connected, non-overlapping piece (the cut line of the laser) by keeping a
spanning tree of the patch graph's boundaries and letting each kept boundary
touch at one short mesh edge; simulated annealing picks the touching edges so
that the layout fits the embroidery hoop's aspect ratio as tightly as
possible, and the layout is then scaled to millimetres.

Coordinate convention (used by every later stage and every output file)
-------------------------------------------------------------------------
Everything in a :class:`Layout` is in **millimetres in the hoop frame**: the
centre of the hoop's embroidery field is ``(0, 0)``, ``x`` runs along the
field's width (``hoop.width_mm``), ``y`` along its height (``hoop.height_mm``),
``y`` up, and the face side of the fabric faces the viewer (the needle). A
patch vertex with flattened coordinates ``uv`` (mesh units, from
:class:`embroform.flatten.FlatPatch`) lands at::

    p_mm = scale_mm_per_unit * R(angles[i]) @ uv + offsets_mm[i]

with ``R(a) = [[cos a, -sin a], [sin a, cos a]]`` -- a rotation, never a
reflection (``Layout.matrix(i)`` gives it as a 2x3 matrix).

The contour and its mapping to the mesh
---------------------------------------
``contour_mm`` is the merged outer contour, one simple counter-clockwise
polygon (the first point is not repeated). Contour edge ``i`` runs from point
``i`` to point ``(i + 1) % c``; it is a boundary edge of patch
``contour_patch[i]``, and point ``i`` is the copy of global mesh vertex
``contour_vertex[i]`` (local vertex ``contour_local[i]`` of that patch). So
every contour edge ``(contour_vertex[i], contour_vertex[i+1])`` is one mesh
edge; the same 3D edge appears a second time elsewhere on the contour (the
other patch's copy) unless it is glued (part of a kept boundary's touching
span, listed in ``touch_span``). Merge points match contour points through
these shared 3D vertex ids.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import networkx as nx
import numpy as np
import shapely

from ..errors import LayoutError
from ..flatten import FlatPatches, boundary_is_simple
from ..graph import PatchGraph
from ..mesh import Mesh
from ..params import Hoop, Params, tolerances
from ..procpool import default_workers
from ..progress import NEVER, CancelToken, Progress, no_progress
from .anneal import (
    Problem,
    Schedule,
    TreeResult,
    anneal_trees,
    rooted_tree,
    states_per_second,
)
from .contour import (
    Placed,
    draw_layout,
    fit_scale,
    merged_contour,
    place_tree,
    repair,
    touch_vertices,
)
from .geometry import (
    Hinge,
    boundary_samples,
    build_hinges,
    convex_hull,
    distance_fields,
    polygon_area,
    rotation,
)
from .lacing import fan_tree, lacing_figures, seam_samples, seams_without_v
from .split import Collision


@dataclass(frozen=True)
class Layout:
    """The packed, connected layout in millimetres in the hoop frame.

    Attributes
    ----------
    hoop : Hoop
        The hoop the layout was fitted to.
    scale_mm_per_unit : float
        Millimetres on the fabric per mesh unit.
    angles : (n,) float64
        Rotation of each patch (radians, counter-clockwise), applied to its
        flattened ``uv`` before scaling and translating (see module docstring).
    offsets_mm : (n, 2) float64
        Translation of each patch in mm (hoop frame).
    parent : (n,) int64
        Parent patch in the spanning tree; ``-1`` for the root.
    kept : (n - 1,) int64
        Indices (into ``PatchGraph.boundaries``) of the kept boundaries: the
        spanning tree. Every other boundary is open and will be laced.
    touch_edge : (n - 1,) int64
        For each kept boundary, the index ``j`` of the mesh edge at which its
        two patches touch: the edge from ``vertices[j]`` to ``vertices[j + 1]``
        of the boundary's chain.
    touch_span : (n - 1, 2) int64
        First and last chain edge index (inclusive) of the run of edges around
        ``touch_edge`` whose two copies coincide in the layout (more than one
        edge only where both copies are straight, e.g. CAD creases). These
        edges are glued and do not appear on the contour.
    touch_vertices : (n - 1, 2) int64
        Global mesh vertex ids of each kept boundary's touching edge.
    contour_mm : (c, 2) float64
        The merged outer contour (the cut line), simple, counter-clockwise.
    contour_patch : (c,) int64
        Patch owning contour edge ``i`` (from point ``i`` to ``i + 1``).
    contour_vertex : (c,) int64
        Global mesh vertex id of contour point ``i``.
    contour_local : (c,) int64
        Local vertex index of contour point ``i`` in patch ``contour_patch[i]``.
    hoop_rotation : float
        Rotation (radians) applied to the whole layout to fit the hoop best
        (already included in ``angles`` and ``offsets_mm``).
    bbox_mm : (4,) float64
        ``[xmin, ymin, xmax, ymax]`` of the contour.
    margin_mm : float
        Margin kept free inside the hoop on every side.
    allowance_mm : float
        Extra room kept around the contour for the tunnels and the lacing
        (``d_out + skirt_margin + detour_offset``).
    clearance_mm : float
        Clearance required between patches that do not touch.
    overlap_area_mm2 : float
        Total pairwise overlap area of the patches (0 for a valid layout).
    min_clearance_mm : float
        Smallest distance between two patches that do not touch (touching
        means joined by a kept boundary or meeting at a glued corner point);
        ``inf`` when every pair touches.
    object_max_dim_mm : float
        Largest axis-aligned dimension of the 3D mesh times the scale: the
        size of the finished object.
    max_object_dim_mm : float
        The largest object size this layout allows in this hoop.
    hoop_fill : float
        Layout area / hoop area.
    spanning_trees : int
        Number of distinct spanning trees tried.
    anneal_states_per_s : float
        Annealing throughput (evaluated states per second, all workers).
    anneal_states : int
        Number of annealing states evaluated in total.
    anneal_iterations_mean : float
        Iterations run per tree on average (fewer than ``anneal_max_iter``
        where a tree converged; see ``LayoutParams.anneal_patience``).
    pruned : tuple of int
        Boundaries pruned because their patches overlap wherever they touch.
    best_tree : int
        Index of the winning spanning tree among those tried.
    splits : tuple of str
        What was split to make the shape packable (empty unless requested).
    notes : tuple of str
        Anything the result could not achieve (for example a clearance below
        the one asked for); empty when all is well.
    objective : str
        The annealing objective that chose this layout (``LayoutParams.objective``).
    lacing_cost_mm : float
        The lacing cost of the layout: the length-weighted mean distance
        between matched points of every seam's two copies, rungs over a patch
        counting three times (:mod:`embroform.layout.lacing`), in mm.
    seam_gap_mean_mm, seam_gap_max_mm : float
        Mean and largest distance between matched copies of the open seams
        (boundaries not in the spanning tree), mm.
    farthest_seams : (k, 4) float64
        The open seams whose copies lie farthest apart on average (the ones
        to blame for a long lacing), farthest first: boundary index, its two
        patches, mean distance in mm.
    seams_without_v : (m, 4) float64
        The open seams that no spanning tree can open as a V because a
        boundary at each of their corners is pruned
        (:func:`embroform.layout.lacing.seams_without_v`), farthest first, in
        the columns of ``farthest_seams``.
    lacing_share_without_v : float
        Their share of ``lacing_cost_mm`` (0 to 1).
    """

    hoop: Hoop
    scale_mm_per_unit: float
    angles: np.ndarray
    offsets_mm: np.ndarray
    parent: np.ndarray
    kept: np.ndarray
    kept_patches: np.ndarray
    touch_edge: np.ndarray
    touch_span: np.ndarray
    touch_vertices: np.ndarray
    contour_mm: np.ndarray
    contour_patch: np.ndarray
    contour_vertex: np.ndarray
    contour_local: np.ndarray
    hoop_rotation: float
    bbox_mm: np.ndarray
    margin_mm: float
    allowance_mm: float
    clearance_mm: float
    overlap_area_mm2: float
    min_clearance_mm: float
    object_max_dim_mm: float
    max_object_dim_mm: float
    hoop_fill: float
    spanning_trees: int
    anneal_states_per_s: float
    anneal_states: int
    pruned: tuple[int, ...] = ()
    best_tree: int = 0
    splits: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    anneal_iterations_mean: float = 0.0
    objective: str = "bbox"
    lacing_cost_mm: float = 0.0
    seam_gap_mean_mm: float = 0.0
    seam_gap_max_mm: float = 0.0
    farthest_seams: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    seams_without_v: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    lacing_share_without_v: float = 0.0

    @property
    def n_patches(self) -> int:
        return int(len(self.angles))

    def matrix(self, i: int) -> np.ndarray:
        """The 2x3 matrix taking patch ``i``'s ``uv`` (mesh units) to mm.

        Returns
        -------
        (2, 3) float64
            ``[s R | t]``: ``p_mm = M[:, :2] @ uv + M[:, 2]``.
        """
        c, s = np.cos(self.angles[i]), np.sin(self.angles[i])
        k = self.scale_mm_per_unit
        return np.array([[k * c, -k * s, self.offsets_mm[i, 0]], [k * s, k * c, self.offsets_mm[i, 1]]])

    def place(self, i: int, uv: np.ndarray) -> np.ndarray:
        """Map points of patch ``i`` from ``uv`` (p, 2) mesh units to (p, 2) mm."""
        m = self.matrix(i)
        return np.asarray(uv, float) @ m[:, :2].T + m[:, 2]


# ------------------------------------------------------------------ stage

REPAIR_CANDIDATES = 3
"""Best candidates given an exact repair of their overlaps before the next is tried."""

FAN_TREE_SHARE = 0.5
"""With the lacing objective, the share of the spanning trees drawn in fans around corners
(:func:`embroform.layout.lacing.fan_tree`) instead of by Wilson's algorithm."""

SAMPLES_PER_PATCH = 64
"""Boundary samples per patch in the annealing (at least one per distance-field cell)."""

GLUE_TOLERANCE = 1e-6
"""Two copies of a chain vertex closer than this fraction of the mesh size coincide (glued)."""


@dataclass(frozen=True)
class Prepared:
    """The layout problem before annealing (reused by the benchmark).

    Attributes
    ----------
    problem : Problem
    hinges : list of Hinge
    trees : list of Tree
    seeds : list of int
    pruned : tuple of int
    allowance_mm, clearance_mm : float
    usable_mm : (float, float)
        Hoop field minus margins and allowances.
    mesh_max_dim : float
        Largest axis-aligned dimension of the mesh (mesh units).
    fixed_scale : float
        Requested scale (mm per unit) or 0.
    area_tol : float
        Overlap areas (mesh units squared) up to this are numerical noise
        (``Tolerances.area_mm2`` at the largest possible scale).
    hull_list : list of (h, 2) float64
        Convex hull of each patch in its ``uv``.
    notes : tuple of str
    band : float
        Seam band in mesh units (``LayoutParams.glue_band_mm`` at the largest
        possible scale): overlap of two glued patches within it of their
        glued seam copies is not overlap.
    """

    problem: Problem
    hinges: list
    trees: list
    seeds: list
    pruned: tuple[int, ...]
    allowance_mm: float
    clearance_mm: float
    usable_mm: tuple[float, float]
    mesh_max_dim: float
    fixed_scale: float
    area_tol: float
    hull_list: list = field(default_factory=list)
    notes: tuple[str, ...] = field(default=())
    band: float = 0.0


class UnpackableError(LayoutError):
    """The patches cannot be packed without overlap.

    Attributes
    ----------
    hinge : Hinge or None
        The pruned boundary that would have joined the separated patches
        (when pruning disconnected the graph).
    collisions : tuple of Collision
        Where the best candidate overlaps, seen from each of the two patches
        (when every candidate overlaps).
    part : frozenset of int
        The patches cut off from the rest (when pruning disconnected the graph).
    """

    def __init__(
        self,
        message: str,
        hint: str = "",
        hinge: Hinge | None = None,
        collisions: tuple[Collision, ...] = (),
        part: frozenset[int] = frozenset(),
    ) -> None:
        super().__init__(message, hint)
        self.hinge = hinge
        self.collisions = collisions
        self.part = part


def with_mesh_advice(err: UnpackableError, mesh: Mesh) -> UnpackableError:
    """``err`` with a sentence added to its hint when the mesh itself is why (mostly saddles)."""
    from ..mesh import saddle_advice

    advice = saddle_advice(mesh)
    if not advice or advice in err.hint:
        return err
    return UnpackableError(
        err.message, f"{err.hint} {advice}".strip(), hinge=err.hinge, collisions=err.collisions, part=err.part
    )


SPLIT_HINT = (
    "Let the layout cut the offending patch (--split auto, the default), or segment the mesh again "
    "with more patches."
)

RESEGMENT_HINT = (
    "Segment the mesh into more, smaller patches (for example --set segment.max_rms_edge_error=0.012 "
    "--set segment.max_patches=40) or with an external segmentation (--labels FILE)."
)


def layout(
    flat: FlatPatches,
    graph: PatchGraph,
    mesh: Mesh,
    params: Params,
    progress: Progress = no_progress,
    cancel: CancelToken = NEVER,
) -> Layout:
    """Pack the flattened patches into one connected layout fitted to the hoop.

    Parameters
    ----------
    flat : FlatPatches
    graph : PatchGraph
    mesh : Mesh
        Used for the object's size (its largest dimension).
    params : Params
        ``params.layout`` (trees, annealing schedule, margin, requested size),
        ``params.hoop``, ``params.clearance_mm`` and the tunnel dimensions.
    progress, cancel
        Progress callback (stage ``"layout"``) and cancel token.

    Returns
    -------
    Layout

    Raises
    ------
    LayoutError
        If the patches cannot be connected or packed without overlap (the
        message names the colliding pair; :func:`layout_with_splits` is the
        remedy that ``params.layout.split == "auto"`` runs),
        or if the requested object size does not fit the hoop.
    """
    try:
        prep = prepare(flat, graph, mesh, params, progress, cancel)
        lp = params.layout
        workers = lp.workers or default_workers()
        schedule = Schedule(lp.anneal_t0, lp.anneal_cooling, lp.anneal_max_iter, lp.anneal_patience)
        t0 = time.perf_counter()
        results = anneal_trees(
            prep.problem, prep.trees, prep.seeds, schedule, objective=lp.objective, workers=workers,
            progress=progress, cancel=cancel,
        )
        rate = states_per_second(results, time.perf_counter() - t0)
        cancel.check()
        out = finish(prep, results, flat, params, rate)
    except UnpackableError as err:
        raise with_mesh_advice(err, mesh) from err
    progress("layout", 1.0, f"{out.object_max_dim_mm:.0f} mm object in {params.hoop.name}")
    return out


# ------------------------------------------------------------------ preparation


def prepare(
    flat: FlatPatches,
    graph: PatchGraph,
    mesh: Mesh,
    params: Params,
    progress: Progress = no_progress,
    cancel: CancelToken = NEVER,
) -> Prepared:
    """Hinges, pruning, candidate trees and the annealing problem (no annealing yet).

    Raises
    ------
    LayoutError
        See :func:`layout`.
    """
    lp, tun, hoop = params.layout, params.tunnel, params.hoop
    n = len(flat.patches)
    if n == 0:
        raise LayoutError("There are no patches to lay out.", "Run the segmentation first.")
    allowance = tun.geometry.allowance_mm
    usable = (hoop.width_mm - 2 * (lp.margin_mm + allowance), hoop.height_mm - 2 * (lp.margin_mm + allowance))
    if min(usable) <= 0:
        raise LayoutError(
            f"The {hoop.name} hoop ({hoop.width_mm:g} x {hoop.height_mm:g} mm) leaves no room inside its "
            f"{lp.margin_mm:g} mm margin and the {allowance:g} mm kept for tunnels and lacing.",
            "Choose a larger hoop or a smaller margin.",
        )
    crossing = [p.index for p in flat.patches if not boundary_is_simple(p.uv, p.boundary)]
    if crossing:
        raise LayoutError(
            f"The flattened outline of patch(es) {crossing} crosses or touches itself, so the patch cannot be "
            "cut from one sheet.",
            "Split those patches (in the labels file, if the segmentation came from one) so that each flattens "
            "without folding over itself, or use the built-in segmentation, which never makes such patches.",
        )
    mesh_max_dim = float(np.ptp(mesh.vertices, axis=0).max())
    polys = [p.uv[p.boundary] for p in flat.patches]
    area = float(sum(abs(polygon_area(q)) for q in polys))
    size_lb = float(np.sqrt(area / (usable[0] * usable[1])))
    fixed = 0.0
    if lp.size_mm is not None:
        fixed = lp.size_mm / mesh_max_dim
        if fixed * size_lb > 1.0:
            raise LayoutError(
                f"An object of {lp.size_mm:g} mm does not fit the {hoop.name} hoop: its patches alone would "
                f"cover {area * fixed**2:.0f} mm2, more than the usable {usable[0] * usable[1]:.0f} mm2.",
                "Ask for a smaller size, choose a larger hoop, or leave the size out to get the largest that fits.",
            )
    clearance = params.clearance_mm
    scale_hi = fixed or 1.0 / size_lb
    glue_tol = GLUE_TOLERANCE * mesh_max_dim
    area_tol = tolerances().area_mm2 / scale_hi**2
    # at the largest possible scale, so that the band is at most glue_band_mm on the fabric
    band = lp.glue_band_mm / scale_hi
    hinges = build_hinges(flat, graph, len(mesh.vertices), glue_tol, area_tol, band)
    pruned = tuple(h.boundary for h in hinges if h.overlap.all())
    cancel.check()
    progress("layout", 0.03, f"{len(hinges)} boundaries, {len(pruned)} pruned")
    rng = np.random.default_rng(np.random.SeedSequence([params.seed, 3]))
    kept_sets = draw_trees(n, hinges, graph, lp.spanning_trees, rng, pruned)
    if lp.objective == "lacing" and len(kept_sets) == lp.spanning_trees:
        # more trees than asked for exist: give a share of the places to trees grown in fans
        fans = round(FAN_TREE_SHARE * lp.spanning_trees)
        fan_rng = np.random.default_rng(np.random.SeedSequence([params.seed, 7]))
        kept_sets = kept_sets[: lp.spanning_trees - fans]
        kept_sets += draw_fan_trees(n, hinges, graph, fans, fan_rng, pruned, kept_sets)
    root = int(np.argmax([abs(polygon_area(q)) for q in polys]))
    trees = [rooted_tree(n, root, ks) for ks in kept_sets]
    seeds = [int(np.random.SeedSequence([params.seed, 5, i]).generate_state(1)[0]) for i in range(len(trees))]
    cap = 3.0 * clearance * size_lb if not fixed else 1.5 * clearance / fixed
    fields = distance_fields(flat, pad=cap)
    perimeter = np.asarray([np.linalg.norm(np.roll(q, -1, 0) - q, axis=1).sum() for q in polys])
    spacing = np.maximum(fields.cell, perimeter / SAMPLES_PER_PATCH)
    samples = [boundary_samples(q, float(c)) for q, c in zip(polys, spacing, strict=True)]
    counts = np.asarray([len(s) for s in samples], np.int64)
    hulls = [convex_hull(q) for q in polys]
    hmax = max(len(h) for h in hulls)
    hull_arr = np.stack([np.vstack([h, np.repeat(h[:1], hmax - len(h), axis=0)]) for h in hulls])
    problem = Problem(
        samples=np.vstack(samples),
        s_start=np.cumsum(counts) - counts,
        s_count=counts,
        s_spacing=spacing,
        hulls=hull_arr,
        fields=fields,
        width_mm=usable[0],
        height_mm=usable[1],
        size_lb=size_lb,
        area=area,
        clearance_mm=clearance,
        fixed_scale=fixed,
        cap=cap,
        penalty=lp.overlap_penalty,
        motions=[h.motions for h in hinges],
        allowed=[distinct_placements(h, glue_tol) for h in hinges],
        ends=[h.ends for h in hinges],
        pairs=[(h.a, h.b) for h in hinges],
        seams=seam_samples(hinges, flat, mesh.vertices),
        lacing_weight=lp.lacing_weight,
    )
    progress("layout", 0.08, f"{len(trees)} spanning trees")
    return Prepared(
        problem, hinges, trees, seeds, pruned, allowance, clearance, usable, mesh_max_dim, fixed, area_tol, hulls,
        band=band,
    )


def distinct_placements(h: Hinge, tol: float) -> np.ndarray:
    """Allowed edges of a hinge, one per distinct placement (j,) int64.

    Along a straight glued boundary every edge gives the same placement;
    annealing over such duplicates would only waste moves.
    """
    out: list[int] = []
    seen: list[np.ndarray] = []
    for k in h.allowed:
        m = h.motions[k]
        if not any(np.abs(m[:2] - q[:2]).max() <= tol for q in seen):
            seen.append(m)
            out.append(int(k))
    return np.asarray(out, dtype=np.int64)


def draw_trees(
    n: int,
    hinges: list[Hinge],
    graph: PatchGraph,
    count: int,
    rng: np.random.Generator,
    pruned: tuple[int, ...] = (),
) -> list[list[tuple[int, int, int]]]:
    """Distinct weighted random spanning trees of the pruned patch graph.

    Parallel boundaries (two patches sharing several) are collapsed to one
    graph edge weighted by their total length; each tree then keeps one of
    them, drawn with probability proportional to its length. Trees are drawn
    by :func:`weighted_spanning_tree` (Wilson's algorithm), so a tree's
    probability is proportional to the product of its boundary lengths: the
    distribution of ``networkx.random_spanning_tree(..., multiplicative=True)``,
    which computes it by repeated Laplacian determinants and took 1.5 s of
    spot's layout stage.

    Returns
    -------
    list of list of (boundary, patch, patch)
        At most ``count`` distinct trees (fewer if the graph has fewer).

    Raises
    ------
    LayoutError
        If the pruned graph is not connected (names the separated patches and
        the pruned boundaries that cut them off).
    """
    lengths = {b.index: float(b.length) for b in graph.boundaries}
    by_pair: dict[tuple[int, int], list[int]] = {}
    for h in hinges:
        if h.boundary not in pruned:
            by_pair.setdefault((h.a, h.b), []).append(h.boundary)
    g = nx.Graph()
    g.add_nodes_from(range(n))
    for (a, b), bs in by_pair.items():
        g.add_edge(a, b, weight=sum(lengths[x] for x in bs))
    if n > 1 and not nx.is_connected(g):
        comps = sorted((sorted(c) for c in nx.connected_components(g)), key=len)
        part = set(comps[0])
        cut = sorted(
            (h for h in hinges if h.boundary in pruned and (h.a in part) != (h.b in part)),
            key=lambda h: -lengths[h.boundary],
        )
        pairs = ", ".join(f"{h.a}-{h.b} (boundary {h.boundary})" for h in cut) or "none"
        raise UnpackableError(
            f"The patches cannot be joined into one piece: patch(es) {comps[0]} touch the rest only along "
            f"boundaries where the two patches overlap wherever they touch: {pairs}.",
            SPLIT_HINT,
            hinge=cut[0] if cut else None,
            part=frozenset(part),
        )
    if n == 1:
        return [[]]
    total = nx.number_of_spanning_trees(g)
    trees: list[frozenset] = []
    if total <= count:
        for t in nx.SpanningTreeIterator(g, weight="weight", minimum=False):
            trees.append(frozenset(tuple(sorted(e)) for e in t.edges()))
            if len(trees) >= count:
                break
    else:
        seen: set[frozenset] = set()
        attempts = 0
        nodes = sorted(g.nodes)
        w = nx.to_numpy_array(g, nodelist=nodes, weight="weight")
        while len(trees) < count and attempts < 3 * count:
            attempts += 1
            key = frozenset((nodes[min(a, b)], nodes[max(a, b)]) for a, b in weighted_spanning_tree(w, rng))
            if key not in seen:
                seen.add(key)
                trees.append(key)
    out = []
    for key in trees:
        kept = []
        for a, b in sorted(key):
            bs = by_pair[(a, b)]
            w = np.asarray([lengths[x] for x in bs])
            pick = bs[int(rng.choice(len(bs), p=w / w.sum()))] if len(bs) > 1 else bs[0]
            kept.append((pick, a, b))
        out.append(kept)
    return out


def draw_fan_trees(
    n: int,
    hinges: list[Hinge],
    graph: PatchGraph,
    count: int,
    rng: np.random.Generator,
    pruned: tuple[int, ...],
    taken: list[list[tuple[int, int, int]]],
) -> list[list[tuple[int, int, int]]]:
    """Up to ``count`` distinct trees drawn by :func:`embroform.layout.lacing.fan_tree`, none in ``taken``.

    The pruned graph must be connected (:func:`draw_trees` checks it first).
    """
    lengths = {b.index: max(float(b.length), 1e-12) for b in graph.boundaries}
    usable = [h.boundary for h in hinges if h.boundary not in pruned]
    seen = {frozenset(b for b, _u, _v in kept) for kept in taken}
    out: list[list[tuple[int, int, int]]] = []
    for _attempt in range(3 * count):
        if len(out) == count:
            break
        kept = fan_tree(n, hinges, lengths, usable, rng)
        key = frozenset(b for b, _u, _v in kept)
        if key not in seen:
            seen.add(key)
            out.append(sorted(kept))
    return out


def weighted_spanning_tree(weights: np.ndarray, rng: np.random.Generator) -> list[tuple[int, int]]:
    """A random spanning tree with probability proportional to the product of its edge weights.

    Wilson's algorithm: from each vertex not yet in the tree, a random walk
    (stepping along an edge with probability proportional to its weight) runs
    until it hits the tree; its loop-erased path joins the tree. For an
    undirected weighted graph this samples exactly the weighted spanning-tree
    distribution (Wilson 1996).

    Parameters
    ----------
    weights : (n, n) float
        Symmetric non-negative edge weights (0: no edge) of a connected graph.
    rng : numpy Generator

    Returns
    -------
    list of (int, int)
        The n - 1 tree edges ``(child, parent)``.
    """
    w = np.asarray(weights, dtype=np.float64)
    n = len(w)
    if n <= 1:
        return []
    cum = np.cumsum(w, axis=1)
    if (cum[:, -1] <= 0).any():
        raise ValueError("every vertex needs an edge of positive weight")
    in_tree = np.zeros(n, dtype=bool)
    nxt = np.full(n, -1, dtype=np.int64)
    root = int(rng.integers(n))
    in_tree[root] = True
    for start in rng.permutation(n):
        u = int(start)
        while not in_tree[u]:
            nxt[u] = min(int(np.searchsorted(cum[u], rng.random() * cum[u, -1], side="right")), n - 1)
            u = int(nxt[u])
        u = int(start)
        while not in_tree[u]:
            in_tree[u] = True
            u = int(nxt[u])
    return [(v, int(nxt[v])) for v in range(n) if v != root]


# ------------------------------------------------------------------ finishing


def finish(prep: Prepared, results: list[TreeResult], flat: FlatPatches, params: Params, rate: float) -> Layout:
    """Pick the best candidate that passes the exact checks and fit it to the hoop.

    Raises
    ------
    LayoutError
        If every candidate overlaps (names the colliding pair), or the
        requested size does not fit.
    """
    order = sorted(results, key=lambda r: (r.penalty > 0, r.cost, r.tree))
    placed = None
    fallback = None
    first_bad = None
    for rank, r in enumerate(order):
        cand = place_tree(prep, flat, r.final_tree or prep.trees[r.tree], r.choice)
        if cand.overlaps and rank < REPAIR_CANDIDATES:
            cand = repair(prep, flat, cand)
        if cand.overlaps:
            first_bad = first_bad or cand
            continue
        if _contour_is_simple(prep, flat, cand):
            placed = (cand, r.tree)
            break
        # free of overlap, but the contour touches itself: keep looking, keep this one in reserve
        fallback = fallback or (cand, r.tree)
    placed = placed or fallback
    if placed is None:
        assert first_bad is not None
        (i, j), a = max(first_bad.overlaps.items(), key=lambda kv: kv[1])
        raise UnpackableError(
            f"No candidate layout is free of overlap: in the best one patches {i} and {j} collide "
            f"({a:.3g} mesh units squared), over {len(results)} spanning trees.",
            SPLIT_HINT,
            collisions=_collisions(prep, flat, first_bad, i, j),
        )
    return _to_layout(prep, flat, params, placed[0], results, rate, placed[1])


def _without_v_note(lay: Layout) -> str:
    """What the seams that cannot open as a V cost the lacing, naming them."""
    named = ", ".join(
        f"boundary {int(b)} (patches {int(a)}-{int(c)}, {g:.0f} mm apart)" for b, a, c, g in lay.seams_without_v[:4]
    )
    more = f" and {len(lay.seams_without_v) - 4} more" if len(lay.seams_without_v) > 4 else ""
    return (
        f"{len(lay.seams_without_v)} open seam(s) cannot open as a V at either corner, because a boundary at "
        f"each corner is pruned: {named}{more}; they make {100 * lay.lacing_share_without_v:.0f} % of the "
        "lacing cost. A segmentation with other corners there would let them."
    )


def _contour_is_simple(prep: Prepared, flat: FlatPatches, pl: Placed) -> bool:
    """Whether the merged contour of a candidate is a simple polygon (in mesh units)."""
    c_patch, c_local = merged_contour(prep, flat, pl)
    pts = np.asarray([
        flat.patches[i].uv[k] @ pl.transforms[i, :2, :2].T + pl.transforms[i, :2, 2]
        for i, k in zip(c_patch, c_local, strict=True)
    ])
    return bool(shapely.Polygon(pts).is_valid)


def _collisions(prep: Prepared, flat: FlatPatches, pl: Placed, i: int, j: int) -> tuple[Collision, Collision]:
    """The overlap of patches ``i`` and ``j`` seen from each of them, the larger first.

    Splitting the larger patch first keeps the pieces from getting ever smaller
    around one collision.
    """
    polys = [p.uv[p.boundary] @ pl.transforms[k, :2, :2].T + pl.transforms[k, :2, 2] for k, p in enumerate(flat.patches)]
    inter = shapely.intersection(shapely.Polygon(polys[i]), shapely.Polygon(polys[j]))
    centre_g = np.asarray(inter.centroid.coords[0])
    out = []
    for me, other in ((i, j), (j, i)):
        inv = np.linalg.inv(pl.transforms[me])
        fp = flat.patches[me]
        touch = fp.uv[fp.boundary].mean(axis=0)
        for (b, u, v), k in zip(pl.tree.edges, pl.edges, strict=True):
            if me in (u, v):
                loc = {int(g): q for q, g in enumerate(fp.vertices)}
                chain = prep.hinges[b].chain
                touch = fp.uv[[loc[int(chain[k])], loc[int(chain[k + 1])]]].mean(axis=0)
                break
        region = shapely.transform(inter, lambda xy, inv=inv: xy @ inv[:2, :2].T + inv[:2, 2])
        out.append(Collision(me, other, -1, touch, inv[:2, :2] @ centre_g + inv[:2, 2], region))
    out.sort(key=lambda c: -abs(polygon_area(polys[c.patch])))
    return out[0], out[1]


def _to_layout(
    prep: Prepared, flat: FlatPatches, params: Params, pl: Placed, results: list[TreeResult], rate: float, best_tree: int
) -> Layout:
    lp, hoop = params.layout, params.hoop
    n = prep.problem.n
    t = pl.transforms
    pts = np.vstack([p.uv[p.boundary] @ t[i, :2, :2].T + t[i, :2, 2] for i, p in enumerate(flat.patches)])
    s_max, theta, _ext = fit_scale(pts, prep.usable_mm)
    max_dim = prep.mesh_max_dim * s_max
    scale = s_max
    if lp.size_mm is not None:
        if lp.size_mm > max_dim * (1 + 1e-9):
            raise LayoutError(
                f"An object of {lp.size_mm:g} mm does not fit the {hoop.name} hoop "
                f"({hoop.width_mm:g} x {hoop.height_mm:g} mm, {lp.margin_mm:g} mm margin): the largest this "
                f"layout allows is {max_dim:.1f} mm.",
                f"Ask for at most {np.floor(max_dim):.0f} mm, choose a larger hoop, or leave the size out.",
            )
        scale = lp.size_mm / prep.mesh_max_dim
    rot = rotation(theta)
    placed_pts = scale * pts @ rot.T
    centre = 0.5 * (placed_pts.min(axis=0) + placed_pts.max(axis=0))
    angles = np.array([theta + np.arctan2(t[i, 1, 0], t[i, 0, 0]) for i in range(n)])
    offsets = scale * t[:, :2, 2] @ rot.T - centre
    parent = np.full(n, -1, dtype=np.int64)
    for _b, u, v in pl.tree.edges:
        parent[v] = u
    kept = np.asarray([b for b, _u, _v in pl.tree.edges], np.int64)
    lacing = lacing_figures(prep.problem.seams, t, prep.problem.fields, kept, seams_without_v(prep.hinges, prep.pruned))
    draft = Layout(
        hoop=hoop, scale_mm_per_unit=float(scale), angles=angles, offsets_mm=offsets, parent=parent, kept=kept,
        kept_patches=np.asarray([(u, v) for _b, u, v in pl.tree.edges], np.int64).reshape(-1, 2),
        touch_edge=pl.edges, touch_span=pl.spans, touch_vertices=np.zeros((0, 2), np.int64),
        contour_mm=np.zeros((0, 2)), contour_patch=np.zeros(0, np.int64), contour_vertex=np.zeros(0, np.int64),
        contour_local=np.zeros(0, np.int64), hoop_rotation=float(theta), bbox_mm=np.zeros(4),
        margin_mm=lp.margin_mm, allowance_mm=prep.allowance_mm, clearance_mm=prep.clearance_mm,
        overlap_area_mm2=float(sum(pl.overlaps.values()) * scale**2),
        min_clearance_mm=float(pl.min_distance * scale), object_max_dim_mm=float(prep.mesh_max_dim * scale),
        max_object_dim_mm=float(max_dim), hoop_fill=0.0, spanning_trees=len(prep.trees),
        anneal_states_per_s=float(rate), anneal_states=int(sum(r.states for r in results)),
        anneal_iterations_mean=float(np.mean([r.iterations for r in results])) if results else 0.0,
        pruned=prep.pruned, best_tree=best_tree, objective=lp.objective,
        lacing_cost_mm=float(lacing.cost * scale), seam_gap_mean_mm=float(lacing.open_gap_mean * scale),
        seam_gap_max_mm=float(lacing.open_gap_max * scale),
        farthest_seams=lacing.farthest * np.array([1.0, 1.0, 1.0, scale]),
        seams_without_v=lacing.without_v * np.array([1.0, 1.0, 1.0, scale]),
        lacing_share_without_v=lacing.without_v_share,
    )
    c_patch, c_local = merged_contour(prep, flat, pl)
    c_mm = np.vstack([draft.place(int(i), flat.patches[int(i)].uv[[int(k)]]) for i, k in zip(c_patch, c_local, strict=True)])
    c_vertex = np.asarray([flat.patches[int(i)].vertices[int(k)] for i, k in zip(c_patch, c_local, strict=True)], np.int64)
    ring = shapely.Polygon(c_mm)
    notes = list(prep.notes)
    if not ring.is_valid:
        notes.append(f"The merged contour is not a simple polygon ({shapely.is_valid_reason(ring)}).")
    if len(draft.seams_without_v):
        notes.append(_without_v_note(draft))
    if draft.min_clearance_mm < prep.clearance_mm * (1 - 1e-6):
        notes.append(
            f"Smallest clearance between non-touching patches is {draft.min_clearance_mm:.2f} mm, "
            f"below the {prep.clearance_mm:g} mm asked for."
        )
    return replace(
        draft,
        touch_vertices=touch_vertices(prep, pl),
        contour_mm=c_mm,
        contour_patch=np.asarray(c_patch, np.int64),
        contour_vertex=c_vertex,
        contour_local=np.asarray(c_local, np.int64),
        bbox_mm=np.concatenate([c_mm.min(axis=0), c_mm.max(axis=0)]),
        hoop_fill=float(abs(polygon_area(c_mm)) / hoop.area_mm2),
        notes=tuple(notes),
    )


__all__ = ["Layout", "UnpackableError", "draw_layout", "fit_scale", "layout", "prepare"]
