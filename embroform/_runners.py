"""Stage runners: call a pure stage, save its result, pictures and figures.

Each runner takes the :class:`RunContext`, stores the stage result on it,
adds its figures to ``ctx.metrics`` (documented key by key in
docs/metrics.md) and returns the files it wrote. Only ``pipeline.py`` calls
these. A stage's owner adds its runner here, following the pattern.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from .draw import Canvas
from .errors import MeshError
from .params import Params
from .progress import CancelToken, Progress
from .results import atomic_write_bytes, atomic_write_text, save_result


@dataclass
class RunContext:
    """Mutable state of one pipeline run (never leaves ``embroform``)."""

    mesh_path: Path
    out_dir: Path
    params: Params
    labels_path: Path | None
    repair: bool
    progress: Progress
    cancel: CancelToken
    results: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)

    def sub_progress(self, stage: str) -> Progress:
        def report(_stage: str, fraction: float, message: str = "") -> None:
            self.progress(stage, fraction, message)

        return report


def write_picture(ctx: RunContext, canvas: Canvas, name: str, png_px: int = 1200) -> list[Path]:
    """Write ``name.svg`` and ``name.png`` into the run folder."""
    svg = ctx.out_dir / f"{name}.svg"
    png = ctx.out_dir / f"{name}.png"
    atomic_write_text(svg, canvas.to_svg())
    atomic_write_bytes(png, canvas.to_png(png_px))
    return [svg, png]


def _run_mesh(ctx: RunContext) -> list[Path]:
    from .mesh import load_mesh, saddle_fraction

    mesh_params = ctx.params.mesh
    if ctx.labels_path is not None:
        if mesh_params.subdivide:
            raise MeshError(
                f"A labels file gives one label per face of the file's mesh, so the mesh cannot also be subdivided "
                f"(mesh.subdivide={mesh_params.subdivide}).",
                "Leave out --subdivide, or label the subdivided mesh instead.",
            )
        mesh_params = replace(mesh_params, subdivide=0)
    mesh = load_mesh(ctx.mesh_path, mesh_params, repair=ctx.repair)
    ctx.results["mesh"] = mesh
    ctx.metrics.update(
        {
            "mesh_name": mesh.name,
            "mesh_sha256": mesh.sha256,
            "vertices": int(len(mesh.vertices)),
            "faces": mesh.n_faces,
            "mesh_extent": [round(float(x), 6) for x in mesh.extent],
            "mesh_repairs": list(mesh.repairs),
            "mesh_saddle_fraction": round(saddle_fraction(mesh), 4),
            "mesh_subdivisions": mesh.subdivisions,
            "mesh_deviation": round(mesh.deviation, 5),
            "mesh_deviation_mean": round(mesh.deviation_mean, 5),
        }
    )
    return save_result(mesh, ctx.out_dir, "mesh")


def _run_segment(ctx: RunContext) -> list[Path]:
    from .segment import Segmentation, segment, segmentation_from_labels

    dev, files = _run_developable(ctx) if ctx.params.developable.enabled else (None, [])
    mesh = ctx.results["mesh"]
    if ctx.labels_path is not None:
        from .labels import read_labels

        seg = segmentation_from_labels(mesh, read_labels(ctx.labels_path))
    elif dev is not None and dev.rms_after <= ctx.params.segment.max_rms_edge_error:
        # the patches the surface was moved toward now flatten within the bound: they are the segmentation
        seg = Segmentation(labels=dev.labels, n_patches=int(dev.labels.max()) + 1, method="developable")
    else:
        seg = segment(mesh, ctx.params.segment, seed=ctx.params.seed, progress=ctx.sub_progress("segment"), cancel=ctx.cancel)
    ctx.results["segment"] = seg
    ctx.metrics["patches"] = int(seg.n_patches)
    ctx.metrics["segmentation_method"] = seg.method
    return files + save_result(seg, ctx.out_dir, "segmentation")


def _run_developable(ctx: RunContext):
    """``--developable``: move the surface toward piecewise developable; every later stage works on the moved mesh.

    Returns the :class:`~embroform.segment.developable.Developed` result and the files written.
    """
    from .segment.developable import develop

    t0 = time.perf_counter()
    mesh = ctx.results["mesh"]
    dev = develop(mesh, ctx.params.developable, ctx.params.segment, seed=ctx.params.seed,
                  progress=ctx.sub_progress("segment"), cancel=ctx.cancel)
    note = (f"moved toward piecewise developable (--developable): Hausdorff distance {dev.hausdorff:.2%} of the "
            f"diagonal, mean move {dev.mean_displacement:.2%}")
    ctx.results["mesh"] = replace(mesh, vertices=dev.vertices, repairs=(*mesh.repairs, note))
    ctx.metrics.update(
        {
            "developable_hausdorff": round(dev.hausdorff, 6),
            "developable_max_displacement": round(dev.max_displacement, 6),
            "developable_mean_displacement": round(dev.mean_displacement, 6),
            "developable_rms_before": round(dev.rms_before, 6),
            "developable_rms_after": round(dev.rms_after, 6),
            "developable_provisional_patches": int(dev.labels.max()) + 1,
            "developable_steps": dev.steps,
            "developable_flipped_faces": dev.flipped_faces,
            "developable_time_s": round(time.perf_counter() - t0, 3),
        }
    )
    return dev, save_result(dev, ctx.out_dir, "developable")


def _run_flatten(ctx: RunContext) -> list[Path]:
    from .flatten import flatten
    from .pictures import draw_flat_patches

    flat = flatten(ctx.results["mesh"], ctx.results["segment"], ctx.params.flatten, progress=ctx.sub_progress("flatten"), cancel=ctx.cancel)
    ctx.results["flatten"] = flat
    ctx.metrics.update(
        {
            "flatten_rms_edge_error": round(float(flat.rms_edge_error), 6),
            "flatten_max_edge_error": round(float(flat.max_edge_error), 6),
            "flipped_triangles": int(flat.flipped),
            "flatten_per_patch": [
                {
                    "patch": p.index,
                    "faces": int(len(p.faces)),
                    "rms_edge_error": round(float(p.rms_edge_error), 6),
                    "max_edge_error": round(float(p.max_edge_error), 6),
                    "area_ratio": round(float(p.area_ratio), 6),
                    "flipped": int(p.flipped),
                }
                for p in flat.patches
            ],
        }
    )
    files = save_result(flat, ctx.out_dir, "flat_patches")
    files += write_picture(ctx, draw_flat_patches(flat), "flatten")
    return files


def _run_graph(ctx: RunContext) -> list[Path]:
    from .graph import build_graph

    g = build_graph(ctx.results["mesh"], ctx.results["segment"])
    ctx.results["graph"] = g
    ctx.metrics["boundaries"] = len(g.boundaries)
    ctx.metrics["corners"] = int(len(g.corners))
    ctx.metrics["boundary_length_total"] = round(float(sum(b.length for b in g.boundaries)), 6)
    return save_result(g, ctx.out_dir, "patch_graph")


def _run_layout(ctx: RunContext) -> list[Path]:
    from .layout import draw_layout, layout, layout_with_splits

    files: list[Path] = []
    args = (ctx.results["flatten"], ctx.results["graph"], ctx.results["mesh"], ctx.params)
    if ctx.params.layout.split == "auto":
        lay, flat, graph, seg = layout_with_splits(*args, progress=ctx.sub_progress("layout"), cancel=ctx.cancel)
        if seg is not None:
            # later stages work on the split patches: replace and re-save the earlier results
            ctx.results.update({"segment": seg, "flatten": flat, "graph": graph})
            ctx.metrics["patches"] = int(seg.n_patches)
            files += save_result(seg, ctx.out_dir, "segmentation")
            files += save_result(flat, ctx.out_dir, "flat_patches")
            files += save_result(graph, ctx.out_dir, "patch_graph")
    else:
        lay = layout(*args, progress=ctx.sub_progress("layout"), cancel=ctx.cancel)
    ctx.results["layout"] = lay
    w, h = lay.bbox_mm[2] - lay.bbox_mm[0], lay.bbox_mm[3] - lay.bbox_mm[1]
    ctx.metrics.update(
        {
            "overlap_area_mm2": round(lay.overlap_area_mm2, 6),
            "min_clearance_mm": round(lay.min_clearance_mm, 3) if lay.min_clearance_mm != float("inf") else None,
            "layout_bbox_mm": [round(float(w), 3), round(float(h), 3)],
            "hoop_mm": [lay.hoop.width_mm, lay.hoop.height_mm],
            "hoop_fill": round(lay.hoop_fill, 4),
            "object_max_dim_mm": round(lay.object_max_dim_mm, 2),
            "layout_objective": lay.objective,
            "layout_lacing_cost": round(lay.lacing_cost_mm, 3),
            "layout_seam_gap_mean_mm": round(lay.seam_gap_mean_mm, 3),
            "layout_seam_gap_max_mm": round(lay.seam_gap_max_mm, 3),
            "layout_farthest_seams": [
                {"boundary": int(b), "patches": [int(a), int(c)], "gap_mean_mm": round(float(g), 3)}
                for b, a, c, g in lay.farthest_seams
            ],
            "layout_seams_without_v": [
                {"boundary": int(b), "patches": [int(a), int(c)], "gap_mean_mm": round(float(g), 3)}
                for b, a, c, g in lay.seams_without_v
            ],
            "layout_lacing_share_without_v": round(lay.lacing_share_without_v, 4),
            "spanning_trees": lay.spanning_trees,
            "anneal_states_per_s": round(lay.anneal_states_per_s, 1),
            "anneal_iterations_mean": round(lay.anneal_iterations_mean, 1),
            "layout_scale_mm_per_unit": round(lay.scale_mm_per_unit, 6),
            "layout_pruned_boundaries": list(lay.pruned),
            "layout_notes": list(lay.notes),
            "layout_splits": list(lay.splits),
        }
    )
    ctx.metrics.update(_outline_metrics(ctx, lay.scale_mm_per_unit))
    files += save_result(lay, ctx.out_dir, "layout")
    files += write_picture(ctx, draw_layout(lay, ctx.results["flatten"]), "layout")
    return files


def _outline_metrics(ctx: RunContext, mm_per_unit: float) -> dict[str, Any]:
    """The flattened outlines' smoothness, in millimetres: known once the layout has fixed the scale."""
    from .flatten import outline_totals, outlines

    flat = ctx.results["flatten"]
    figures = outlines(ctx.results["mesh"], flat, mm_per_unit, ctx.params.flatten, ctx.params.segment.sharp_angle_deg)
    mean, spikes, corners = outline_totals(figures, flat)
    return {
        "boundary_turning_mean": round(mean, 5),
        "boundary_spikes": spikes,
        "boundary_corner_spikes": corners,
        "boundary_per_patch": [
            {"patch": f.patch, "turning_mean": round(f.turning_mean, 5), "spikes": f.spikes, "corner_spikes": f.corners} for f in figures
        ],
    }


def _run_points(ctx: RunContext) -> list[Path]:
    from .lacing.points import KIND_NAMES, draw_points, merge_points

    ms = merge_points(
        ctx.results["layout"], ctx.results["graph"], ctx.results["mesh"], ctx.params,
        progress=ctx.sub_progress("points"), cancel=ctx.cancel,
    )
    ctx.results["points"] = ms
    kinds = {name: int((ms.set_kind == k).sum()) for k, name in enumerate(KIND_NAMES)}
    ctx.metrics.update(
        {
            "merge_sets": ms.n_sets,
            "merge_points": ms.n_points,
            "merge_sets_by_kind": kinds,
            "merge_candidates": ms.candidates,
            "merge_dropped_close": ms.dropped_close,
            "merge_dropped_crowded": ms.dropped_crowded,
            "merge_added_spacing": ms.added_spacing,
            "merge_dropped_shallow": ms.dropped_shallow,
            "merge_moved_shallow": ms.moved_shallow,
            "merge_dropped_ends_on_sheet": ms.dropped_ends_on_sheet,
            "merge_moved_ends_on_sheet": ms.moved_ends_on_sheet,
            "merge_corner_copies_dropped": ms.corner_copies_dropped,
            "merge_corner_sets_dropped": ms.corner_sets_dropped,
            "merge_long_gaps": ms.long_gaps,
            "merge_max_gap_mm": round(ms.max_gap_mm, 3),
        }
    )
    files = save_result(ms, ctx.out_dir, "merge_sets")
    files += write_picture(ctx, draw_points(ms, ctx.results["layout"]), "points")
    return files


def _run_areas(ctx: RunContext) -> list[Path]:
    from .lacing.areas import draw_areas
    from .lacing.order import areas_by_route

    ms = ctx.results["points"]
    la, rt, trials = areas_by_route(
        ms, ctx.results["layout"], ctx.params, seed=ctx.params.seed, progress=ctx.sub_progress("areas"), cancel=ctx.cancel
    )
    ctx.results["areas"] = la
    ctx.results["route_of_areas"] = (la, rt)  # the route stage lays this route rather than routing again
    ctx.metrics.update(
        {
            "lacing_areas": la.n_areas,
            "areas_orders_tried": [
                {"crossing_cost_mm": t.crossing_cost_mm, "crossings": t.crossings,
                 "crossings_in_areas": t.crossings_in_areas, "lacing_length_mm": round(t.lacing_length_mm, 3)}
                for t in trials
            ],
            "areas_connect_length_mm": round(la.connect_length_mm, 3),
            "areas_merged_single": la.merged_single,
            "areas_direction_conflicts": la.direction_conflicts,
            "areas_unassigned_sets": [
                {"set": int(s), "x_mm": round(float(xy[0]), 3), "y_mm": round(float(xy[1]), 3)}
                for s, xy in zip(la.unassigned, la.unassigned_xy, strict=True)
            ],
        }
    )
    files = save_result(la, ctx.out_dir, "lacing_areas")
    files += write_picture(ctx, draw_areas(la, ms, ctx.results["layout"]), "areas")
    return files


def _run_route(ctx: RunContext) -> list[Path]:
    from .lacing.route import route
    from .lacing.strings import draw_strings, split_strings, string_metrics

    layout = ctx.results["layout"]
    areas = ctx.results["areas"]
    routed, rt = ctx.results.pop("route_of_areas", (None, None))
    if routed is not areas:
        rt = route(areas, ctx.results["points"], layout, ctx.params, progress=ctx.sub_progress("route"), cancel=ctx.cancel)
    rt, strings = split_strings(rt, ctx.results["points"], layout, ctx.params, cancel=ctx.cancel)
    ctx.results["route"] = rt
    ctx.results["strings"] = strings
    ctx.metrics.update(
        {
            "tunnels": rt.n_tunnels,
            "lacing_length_mm": round(rt.lacing_length_mm, 3),
            "pull_distance_mm": round(rt.pull_distance_mm, 3),
            "lacing_crossings": rt.lacing_crossings,
            "lacing_crossing_list": [
                {"x_mm": round(float(xy[0]), 3), "y_mm": round(float(xy[1]), 3), "reason": why}
                for xy, why in zip(rt.crossing_xy, rt.crossing_reason, strict=True)
            ],
            "skirt_violations": rt.skirt_violations,
            "extra_tunnel_passes": rt.extra_tunnel_passes,
            "tunnel_overlaps": rt.tunnel_overlaps,
            "direction_violations": rt.direction_violations,
            "lacing_detours": rt.detours,
            "seams_laced_fraction": round(rt.seams_laced_fraction, 6),
            "max_laced_gap_mm": round(rt.max_laced_gap_mm, 3),
            "merge_sets_unlaced": rt.merge_sets_unlaced,
            "string_per_tunnel_straight_mm": round(rt.straight_length_mm / max(rt.n_tunnels, 1), 3),
        }
    )
    ctx.metrics.update(string_metrics(strings, layout))
    files = save_result(rt, ctx.out_dir, "route")
    files += save_result(strings, ctx.out_dir, "strings")
    files += write_picture(ctx, draw_strings(rt, strings, layout, ctx.params.tunnel.geometry), "route")
    return files


def _run_stitches(ctx: RunContext) -> list[Path]:
    from .stitches import plan_from_route

    plan = plan_from_route(ctx.results["route"], ctx.params, progress=ctx.sub_progress("stitches"), cancel=ctx.cancel)
    ctx.results["stitches"] = plan
    return save_result(plan, ctx.out_dir, "stitches")


REPORT_PICTURES = (
    ("Flattened patches", "flatten"),
    ("Layout in the hoop", "layout"),
    ("Merge point sets", "points"),
    ("Lacing areas", "areas"),
    ("Lacing route", "route"),
    ("Stitch plan (lacing purple, tunnels red)", "stitches"),
)


def _run_export(ctx: RunContext) -> list[Path]:
    from .export import write_machine_files, write_report
    from .export.lacing_check import check_lacing
    from .export.lacing_figures import figures_from_files
    from .stitches import draw_stitch_plan

    plan = ctx.results["stitches"]
    mf = write_machine_files(
        ctx.out_dir, plan, ctx.results["layout"].contour_mm, ctx.params,
        progress=ctx.sub_progress("export"), cancel=ctx.cancel,
    )
    ctx.metrics.update(mf.figures)
    ctx.metrics.update(figures_from_files(ctx.out_dir, ctx.results["route"], mf.figures["recentre_mm"], ctx.results["strings"]))
    checks = check_lacing(ctx.metrics, ctx.params.targets)
    ctx.metrics["lacing_targets"] = checks
    ctx.metrics["lacing_targets_missed"] = [c["figure"] for c in checks if not c["met"]]
    files = list(mf.paths)
    files += write_picture(ctx, draw_stitch_plan(mf.plan, mf.rings[-1]), "stitches")
    pictures = [(title, ctx.out_dir / f"{name}.png") for title, name in REPORT_PICTURES if (ctx.out_dir / f"{name}.png").exists()]
    ctx.cancel.check()
    files.append(
        write_report(
            ctx.out_dir / "report.pdf", pictures, dict(ctx.metrics), ctx.params,
            colour_stop_instruction=plan.colour_stop_instruction,
        )
    )
    return files


RUNNERS: dict[str, Callable[[RunContext], list[Path]]] = {
    "mesh": _run_mesh,
    "segment": _run_segment,
    "flatten": _run_flatten,
    "graph": _run_graph,
    "layout": _run_layout,
    "points": _run_points,
    "areas": _run_areas,
    "route": _run_route,
    "stitches": _run_stitches,
    "export": _run_export,
}
"""Every stage's runner, in pipeline order (the same order as pipeline.STAGES)."""
