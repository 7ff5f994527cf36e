"""Stage runners: call a pure stage, save its result, pictures and figures.

Each runner takes the :class:`RunContext`, stores the stage result on it,
adds its figures to ``ctx.metrics`` (documented key by key in
docs/metrics.md) and returns the files it wrote. Only ``pipeline.py`` calls
these. A stage's owner adds its runner here, following the pattern.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .draw import Canvas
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
    from .mesh import load_mesh

    mesh = load_mesh(ctx.mesh_path, ctx.params.mesh, repair=ctx.repair)
    ctx.results["mesh"] = mesh
    ext = mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)
    ctx.metrics.update(
        {
            "mesh_name": mesh.name,
            "mesh_sha256": mesh.sha256,
            "vertices": int(len(mesh.vertices)),
            "faces": mesh.n_faces,
            "mesh_extent": [round(float(x), 6) for x in ext],
            "mesh_repairs": list(mesh.repairs),
        }
    )
    return save_result(mesh, ctx.out_dir, "mesh")


def _run_segment(ctx: RunContext) -> list[Path]:
    from .segment import segment, segmentation_from_labels

    mesh = ctx.results["mesh"]
    if ctx.labels_path is not None:
        from .labels import read_labels

        seg = segmentation_from_labels(mesh, read_labels(ctx.labels_path))
    else:
        seg = segment(mesh, ctx.params.segment, seed=ctx.params.seed, progress=ctx.sub_progress("segment"), cancel=ctx.cancel)
    ctx.results["segment"] = seg
    ctx.metrics["patches"] = int(seg.n_patches)
    ctx.metrics["segmentation_method"] = seg.method
    return save_result(seg, ctx.out_dir, "segmentation")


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


RUNNERS: dict[str, Callable[[RunContext], list[Path]]] = {
    "mesh": _run_mesh,
    "segment": _run_segment,
    "flatten": _run_flatten,
    "graph": _run_graph,
}
"""Implemented stages in pipeline order (pipeline.STAGES gives the full list)."""
