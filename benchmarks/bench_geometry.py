"""Benchmark of the geometry stages on the shared meshes.

Prints, per mesh, the wall time of intake, segmentation, flattening and the
patch graph, the CPU time of the first three (the figure to compare on a
shared, busy machine), the peak resident memory of the process that ran them (each mesh
runs in a fresh Python process, so the figure is that mesh's own peak), and
the figures the issue asks for: patches, pooled area-weighted RMS and maximum
edge-length error, flipped triangles and self-crossing boundaries, and the
outline figures ``boundary_turning_mean`` (rad/mm) and ``boundary_spikes``
(with the sharp points at 3D corners after a slash). Those are in
millimetres, so the layout runs after the timed stages to fix the scale (its
time is the ``layout s`` column); where it cannot pack the patches the
outline figures show ``-``.

``--sizes MESH`` runs one mesh as published and Loop-subdivided once and twice
(spot: 5 856, 23 424 and 93 696 faces), side by side: how the cost grows with
the mesh.

Usage::

    python benchmarks/bench_geometry.py [--meshes DIR] [--seed N] [MESH ...]
    python benchmarks/bench_geometry.py --sizes spot.obj

The meshes are read in place from ``../shared/meshes`` (or ``--meshes``).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

DEFAULT_MESHES = ("spot.obj", "bunny.off", "decimated-knight.off", "fandisk.obj")


def run_one(path: Path, seed: int, subdivide: int | None) -> dict:
    from embroform.flatten import flatten
    from embroform.graph import build_graph
    from embroform.mesh import load_mesh
    from embroform.params import Params

    params = Params().replace(mesh={"subdivide": subdivide}) if subdivide is not None else Params()
    c0 = time.process_time()
    t0 = time.perf_counter()
    mesh = load_mesh(path, params.mesh)
    t1 = time.perf_counter()
    seg = segment_mesh(mesh, params, seed)
    t2 = time.perf_counter()
    peak_segment_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    flat = flatten(mesh, seg, params.flatten)
    t3 = time.perf_counter()
    c3 = time.process_time()
    graph = build_graph(mesh, seg)
    t4 = time.perf_counter()
    peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    outline = outline_row(mesh, flat, graph, params)
    t5 = time.perf_counter()
    return {
        "mesh": path.name,
        "faces": len(mesh.faces),
        "mesh_s": t1 - t0,
        "segment_s": t2 - t1,
        "flatten_s": t3 - t2,
        "graph_s": t4 - t3,
        "total_s": t3 - t0,
        "cpu_s": c3 - c0,
        "peak_mib": peak_kib / 1024,
        "peak_segment_mib": peak_segment_kib / 1024,
        "patches": seg.n_patches,
        "boundaries": len(graph.boundaries),
        "rms": flat.rms_edge_error,
        "max": flat.max_edge_error,
        "flipped": flat.flipped,
        "crossing": flat.self_crossing,
        "layout_s": t5 - t4,
        **outline,
    }


def outline_row(mesh, flat, graph, params) -> dict:
    """Outline figures at the layout's scale (``None`` where the layout fails)."""
    from embroform.errors import EmbroFormError
    from embroform.flatten import outline_totals, outlines
    from embroform.layout import layout

    try:
        lay = layout(flat, graph, mesh, params)
    except EmbroFormError as exc:
        return {"turning": None, "spikes": None, "corner_spikes": None, "layout_error": type(exc).__name__}
    mean, spikes, corners = outline_totals(outlines(mesh, flat, lay.scale_mm_per_unit, params.flatten, params.segment.sharp_angle_deg), flat)
    return {"turning": mean, "spikes": spikes, "corner_spikes": corners, "layout_error": None}


def segment_mesh(mesh, params, seed):
    from embroform.segment import segment

    return segment(mesh, params.segment, seed=seed)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("meshes", nargs="*", default=list(DEFAULT_MESHES), help="mesh file names inside --meshes")
    ap.add_argument("--meshes", dest="folder", default=str(Path(__file__).resolve().parents[1].parent / "shared" / "meshes"), help="folder of the shared meshes")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sizes", metavar="MESH", help="one mesh at --subdivide 0, 1 and 2, side by side")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    ap.add_argument("--subdivide", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        print(json.dumps(run_one(Path(args.one), args.seed, args.subdivide)))
        return 0
    runs = [(args.sizes, level) for level in (0, 1, 2)] if args.sizes else [(name, None) for name in args.meshes]
    rows = []
    for name, level in runs:
        path = Path(args.folder) / name
        if not path.exists():
            print(f"skip {name}: {path} not found", file=sys.stderr)
            continue
        cmd = [sys.executable, __file__, "--one", str(path), "--seed", str(args.seed)]
        cmd += ["--subdivide", str(level)] if level is not None else []
        out = subprocess.run(cmd, capture_output=True, text=True, check=True)
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        r = rows[-1]
        print(f"# {r['mesh']} ({r['faces']} faces): done in {r['total_s'] + r['graph_s']:.2f} s", file=sys.stderr)
    head = "| mesh | faces | intake s | segment s | flatten s | graph s | intake+seg+flat s | same, CPU s | peak RSS after segment MiB | peak RSS MiB | patches | boundaries | RMS edge error | max edge error | flipped | self-crossing | layout s | turning rad/mm | spikes / at corners |"
    print(head)
    print("|" + "|".join(["---"] * (head.count("|") - 1)) + "|")
    for r in rows:
        print(
            f"| {r['mesh']} | {r['faces']} | {r['mesh_s']:.2f} | {r['segment_s']:.2f} | {r['flatten_s']:.2f} | {r['graph_s']:.2f} | "
            f"{r['total_s']:.2f} | {r['cpu_s']:.2f} | {r['peak_segment_mib']:.0f} | {r['peak_mib']:.0f} | {r['patches']} | {r['boundaries']} | {r['rms']:.4f} | {r['max']:.3f} | {r['flipped']} | {r['crossing']} | "
            f"{r['layout_s']:.1f} | {_fmt(r['turning'], '.4f')} | {_fmt(r['spikes'], 'd')} / {_fmt(r['corner_spikes'], 'd')} |"
        )
    return 0


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


if __name__ == "__main__":
    raise SystemExit(main())
