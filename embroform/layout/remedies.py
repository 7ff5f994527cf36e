"""Remedies that change the patches: splitting for packing (the paper's) and for the lacing.

:func:`layout_with_splits` runs :func:`embroform.layout.layout` and, when the
patches cannot be packed, cuts the offending patch across its collision and
tries again. Once the shape packs it cuts patches for the lacing too
(:func:`lacing_split`): an open seam whose every corner has a pruned boundary
among the others ending there cannot open as a V, so its copies lie wherever
the tree puts them; cutting one patch of such a pruned boundary across its
collision can make the boundary usable, or move it off the corner. A split is
kept only when the layout's lacing cost falls (issue 15: the patches chosen
by what packs and laces, not only by the error target).
"""

from __future__ import annotations

from dataclasses import replace

from ..errors import LayoutError
from ..flatten import FlatPatches
from ..graph import PatchGraph
from ..mesh import Mesh
from ..params import Params
from ..progress import NEVER, CancelToken, Progress, no_progress
from ..segment import Segmentation
from .lacing import v_blockers
from .split import hinge_collision, hinge_collisions, pick_collision, split_patch
from .stage import RESEGMENT_HINT, Layout, UnpackableError, layout, prepare, with_mesh_advice


def layout_with_splits(
    flat: FlatPatches,
    graph: PatchGraph,
    mesh: Mesh,
    params: Params,
    progress: Progress = no_progress,
    cancel: CancelToken = NEVER,
    max_splits: int = 12,
) -> tuple[Layout, FlatPatches, PatchGraph, Segmentation | None]:
    """:func:`layout`, splitting offending patches until the shape packs (the paper's remedy), then for the lacing.

    Each time the patches cannot be packed, one of the two colliding patches
    is cut in two (:func:`embroform.layout.split.split_patch`) and the layout
    is tried again, at most ``max_splits`` times. For a pruned boundary every
    touching edge and both patches are candidates; the one cut is the one
    whose best chord frees the touching edge of the overlap at least cost
    (:func:`embroform.layout.split.pick_collision`). Once the shape packs, up
    to ``params.layout.lacing_splits`` more patches are cut so that seams
    without a V get a free corner (:func:`lacing_split`).

    Returns
    -------
    layout : Layout
        With ``splits`` saying what was split.
    flat, graph : FlatPatches, PatchGraph
        The patches and graph the layout refers to (new ones if anything was split).
    segmentation : Segmentation or None
        The new labels, or ``None`` if nothing was split.

    Raises
    ------
    LayoutError
        If the shape still does not pack after ``max_splits`` splits, or a
        split is impossible.
    """
    splits: list[str] = []
    seg = None
    lp = params.layout
    # while splitting, collisions are found with a short schedule; the result gets the full one
    quick = params.replace(
        layout={"anneal_max_iter": max(200, lp.anneal_max_iter // 4), "spanning_trees": min(lp.spanning_trees, 8)}
    )
    for _round in range(max_splits + 1):
        try:
            if splits:
                layout(flat, graph, mesh, quick, progress, cancel)
            lay = layout(flat, graph, mesh, params, progress, cancel)
            break
        except UnpackableError as err:
            if len(splits) == max_splits:
                raise with_mesh_advice(UnpackableError(
                    f"{err.message} (after {len(splits)} splits: {'; '.join(splits)})",
                    f"Splitting did not make the shape packable. {RESEGMENT_HINT}",
                    err.hinge, err.collisions, err.part,
                ), mesh) from err
            if err.collisions:
                cols = list(err.collisions)
            elif err.hinge is not None:
                cols = hinge_collisions(flat, err.hinge, err.hinge.a) + hinge_collisions(flat, err.hinge, err.hinge.b)
            else:
                raise with_mesh_advice(UnpackableError(
                    err.message, f"Splitting cannot help: no boundary of the patches collides. {RESEGMENT_HINT}",
                    err.hinge, err.collisions, err.part,
                ), mesh) from err
            col = pick_collision(flat, cols)
            if col is None:
                done = f" (after {len(splits)} splits: {'; '.join(splits)})" if splits else ""
                raise with_mesh_advice(UnpackableError(
                    f"{err.message}{done} Neither patch of the collision can be cut further.", RESEGMENT_HINT,
                    err.hinge, err.collisions, err.part,
                ), mesh) from err
            flat, graph, seg, report = split_patch(mesh, flat, col)
            splits.append(report)
            progress("layout", 0.0, report)
    for _round in range(lp.lacing_splits):
        better = lacing_split(lay, flat, graph, mesh, params, quick, progress, cancel)
        if better is None:
            break
        lay, flat, graph, seg, report = better
        splits.append(report)
        progress("layout", 1.0, report)
    return replace(lay, splits=tuple(splits)), flat, graph, seg


def lacing_split(
    lay: Layout,
    flat: FlatPatches,
    graph: PatchGraph,
    mesh: Mesh,
    params: Params,
    quick: Params,
    progress: Progress = no_progress,
    cancel: CancelToken = NEVER,
) -> tuple[Layout, FlatPatches, PatchGraph, Segmentation, str] | None:
    """One split that lets a seam without a V open, if it lowers the lacing cost.

    The pruned boundaries blocking the corners of the layout's open seams
    without a V are ranked by the lacing those seams carry
    (:func:`embroform.layout.lacing.v_blockers`). For the first
    ``lacing_split_candidates`` of them, each of the two patches is cut across
    the collision at the boundary's least-overlapping edge
    (:func:`embroform.layout.split.split_patch`, a chord, both parts keeping
    their flattening) and laid out with the short schedule ``quick``. If the
    cut whose layout laces least brings the lacing cost (mesh units) to at
    most ``1 - lacing_split_gain`` of the current one, it is laid out with
    ``params``' schedule, and kept if that layout does so too and its object
    keeps at least ``lacing_split_min_size`` of the current size.

    Returns
    -------
    tuple or None
        The new layout, patches, graph, labels and a line for the layout's
        ``splits``; ``None`` if no cut qualifies.
    """
    lp = params.layout
    if not len(lay.seams_without_v):
        return None
    hinges = prepare(flat, graph, mesh, quick).hinges
    lengths = {bd.index: bd.length for bd in graph.boundaries}
    ranked = v_blockers(hinges, lay.pruned, lay.seams_without_v, lengths)[: lp.lacing_split_candidates]
    best: tuple[float, tuple[FlatPatches, PatchGraph, Segmentation, str]] | None = None
    for b, _charge in ranked:
        h = hinges[b]
        for patch in (h.a, h.b):
            cancel.check()
            try:
                cut = split_patch(mesh, flat, hinge_collision(flat, h, patch))
                trial = layout(cut[0], cut[1], mesh, quick, cancel=cancel)
            except LayoutError:  # no chord cuts the collision off, or the parts do not pack
                continue
            cost = trial.lacing_cost_mm / trial.scale_mm_per_unit
            progress("layout", 1.0, f"lacing split tried: {cut[3]} (lacing cost {cost * lay.scale_mm_per_unit:.1f} mm)")
            if best is None or cost < best[0]:
                best = (cost, cut)
    target = (1.0 - lp.lacing_split_gain) * lay.lacing_cost_mm / lay.scale_mm_per_unit
    if best is None or best[0] > target:
        return None
    flat2, graph2, seg2, report = best[1]
    try:
        out = layout(flat2, graph2, mesh, params, progress, cancel)
    except UnpackableError:
        return None
    smaller = out.object_max_dim_mm < lp.lacing_split_min_size * lay.object_max_dim_mm
    if out.lacing_cost_mm / out.scale_mm_per_unit > target or smaller:
        return None
    line = f"for the lacing: {report} (lacing cost {lay.lacing_cost_mm:.1f} -> {out.lacing_cost_mm:.1f} mm)"
    return out, flat2, graph2, seg2, line


__all__ = ["lacing_split", "layout_with_splits"]
