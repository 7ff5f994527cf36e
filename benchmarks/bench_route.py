"""Benchmark of the merge points, lacing areas and route stages (issue 4).

For each mesh, the pipeline runs once up to the layout (its results are
loaded back from the run folder), then points + areas + route run for each
criteria preset of the paper's Figure 13, timed together. Printed: the
criteria table (merge sets and tunnels per preset), the stage time, and the
route's figures (crossings, skirt violations, seam closure, unlaced sets,
lacing length, pull distance).

Usage::

    python benchmarks/bench_route.py [MESH ...] [--out DIR]

Default meshes: spot.obj, fandisk.obj, decimated-knight.off from
../shared/meshes, then the built-in examples (``example:cone``,
``example:egg``, ``example:pebble``). A mesh whose layout stage fails is
reported and skipped. Target: points + areas + route for spot.obj under 5 s.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from embroform.areas import lacing_areas
from embroform.errors import EmbroFormError
from embroform.graph import PatchGraph
from embroform.layout import Layout
from embroform.mesh import Mesh
from embroform.params import CRITERIA, Params
from embroform.pipeline import run_pipeline
from embroform.points import merge_points
from embroform.results import load_result
from embroform.route import route

MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"
DEFAULT = ("spot.obj", "fandisk.obj", "decimated-knight.off")
EXAMPLES = ("example:cone", "example:egg", "example:pebble")
PRESETS = ("top10", "top10-20mm", "top10-10mm")


def bench(mesh_path: Path, out: Path) -> list[dict]:
    t0 = time.perf_counter()
    run_pipeline(mesh_path, out, Params(), until="layout")
    t_layout = time.perf_counter() - t0
    mesh = load_result(Mesh, out, "mesh")
    graph = load_result(PatchGraph, out, "patch_graph")
    lay = load_result(Layout, out, "layout")
    rows = []
    for name in PRESETS:
        params = Params().replace(points=CRITERIA[name])
        t = time.perf_counter()
        ms = merge_points(lay, graph, mesh, params)
        t_points = time.perf_counter() - t
        la = lacing_areas(ms, lay, params, seed=params.seed)
        t_areas = time.perf_counter() - t - t_points
        rt = route(la, ms, lay, params)
        total = time.perf_counter() - t
        rows.append(
            {
                "mesh": mesh_path.name, "criteria": name, "patches": lay.n_patches,
                "object_mm": lay.object_max_dim_mm, "sets": ms.n_sets, "tunnels": rt.n_tunnels,
                "areas": la.n_areas, "s_points": t_points, "s_areas": t_areas, "s_total": total,
                "crossings": rt.lacing_crossings, "skirt": rt.skirt_violations, "extra_pass": rt.extra_tunnel_passes,
                "overlaps": rt.tunnel_overlaps, "dir_viol": rt.direction_violations,
                "seams": rt.seams_laced_fraction, "unlaced": rt.merge_sets_unlaced,
                "lacing_mm": rt.lacing_length_mm, "pull_mm": rt.pull_distance_mm, "layout_s": t_layout,
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*", default=[*(str(MESHES / m) for m in DEFAULT), *EXAMPLES])
    ap.add_argument("--out", type=Path, default=None, help="keep the run folders here")
    args = ap.parse_args(argv)
    base = args.out or Path(tempfile.mkdtemp(prefix="bench_route_"))
    rows: list[dict] = []
    for m in args.meshes:
        path = Path(m)
        if m.startswith("example:"):
            from embroform.examples import write_example

            path = base / f"{m.split(':', 1)[1]}.obj"
            base.mkdir(parents=True, exist_ok=True)
            write_example(m.split(":", 1)[1], path)
        try:
            rows += bench(path, base / path.stem)
        except EmbroFormError as exc:
            print(f"{path.name}: the pipeline stopped before the route: {exc}", file=sys.stderr)
    if not rows:
        return 1
    print("\nCriteria table (paper Figure 13: the 10 cm bird had 40, 54, 72 tunnels)")
    print(f"{'mesh':<22}{'object mm':>10}" + "".join(f"{p:>14}" for p in PRESETS))
    for mesh in dict.fromkeys(r["mesh"] for r in rows):
        sel = [r for r in rows if r["mesh"] == mesh]
        print(f"{mesh:<22}{sel[0]['object_mm']:>10.0f}" + "".join(f"{r['tunnels']:>14d}" for r in sel))
    print("\nPer run (times in seconds; points + areas + route together in 'total')")
    head = ("mesh", "criteria", "sets", "tunnels", "areas", "points", "areas_s", "total", "cross", "skirt", "xpass",
            "overlap", "dirv", "seams", "unlaced", "lacing_mm", "pull_mm")
    print(" ".join(f"{h:>10}" for h in head))
    for r in rows:
        vals = (r["mesh"][:10], r["criteria"], r["sets"], r["tunnels"], r["areas"], f"{r['s_points']:.2f}",
                f"{r['s_areas']:.2f}", f"{r['s_total']:.2f}", r["crossings"], r["skirt"], r["extra_pass"],
                r["overlaps"], r["dir_viol"], f"{r['seams']:.4f}", r["unlaced"], f"{r['lacing_mm']:.0f}", f"{r['pull_mm']:.0f}")
        print(" ".join(f"{v:>10}" for v in vals))
    spot = [r for r in rows if r["mesh"] == "spot.obj" and r["criteria"] == "top10-20mm"]
    if spot:
        ok = spot[0]["s_total"] < 5.0
        print(f"\nspot.obj points + areas + route at the default criteria: {spot[0]['s_total']:.2f} s (target < 5 s: {'met' if ok else 'NOT met'})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
