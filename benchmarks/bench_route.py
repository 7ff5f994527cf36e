"""Benchmark of the lacing: its figures read from the machine files (issue 14), and the criteria presets (issue 4).

Default: for each mesh the whole pipeline runs at the default options and
the lacing figures of ``metrics.json`` (read from ``design.exp`` and
``cut.gcode``, ../shared/docs/lacing.md) are printed per mesh with the
object size, the route's checks and the targets of issue 14; then where the
string lies on the sheet (the areas with most, and the transits that cross).

``--presets``: the pipeline runs once up to the layout, then points + areas
+ route run for each criteria preset of the paper's Figure 13, timed
together (target: spot.obj under 5 s at the default criteria).

Usage::

    python benchmarks/bench_route.py [MESH ...] [--out DIR] [--presets]

Default meshes: spot.obj, fandisk.obj, bunny.off, decimated-knight.off from
../shared/meshes, then ``example:pebble``. A mesh whose pipeline stops is
reported and skipped.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from embroform.errors import EmbroFormError
from embroform.graph import PatchGraph
from embroform.lacing.areas import lacing_areas
from embroform.lacing.points import merge_points
from embroform.lacing.route import route
from embroform.layout import Layout
from embroform.mesh import Mesh
from embroform.params import CRITERIA, Params
from embroform.pipeline import run_pipeline
from embroform.results import load_result

MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"
DEFAULT = ("spot.obj", "fandisk.obj", "bunny.off", "decimated-knight.off")
EXAMPLES = ("example:pebble",)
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


LACING_COLUMNS = (
    ("object_mm", "object_max_dim_mm", "{:.1f}"),
    ("tunnels", "tunnels", "{}"),
    ("string_m", "lacing_string_mm", "{:.1f}", 1e-3),
    ("on_sheet", "lacing_over_sheet_fraction", "{:.3f}"),
    ("cross", "lacing_crossings", "{}"),
    ("in_areas", "lacing_crossings_in_areas", "{}"),
    ("transit", "lacing_crossings_transit", "{}"),
    ("tr_sheet_mm", "transit_over_sheet_mm", "{:.0f}"),
    ("mm/tunnel", "string_per_tunnel_mm", "{:.1f}"),
    ("straight/t", "string_per_tunnel_straight_mm", "{:.1f}"),
    ("pen_sheet", "lacing_penetrations_in_sheet", "{}"),
    ("seams", "seams_laced_fraction", "{:.4f}"),
    ("skirt", "skirt_violations", "{}"),
    ("xpass", "extra_tunnel_passes", "{}"),
    ("overlap", "tunnel_overlaps", "{}"),
    ("areas+route_s", "areas_route_s", "{:.1f}"),
)


def lacing_targets(m: dict) -> list[str]:
    """The issue 14 targets this run misses, each with its figure: the run's own lacing check, then the route's invariants."""
    missed = [f"{c['figure']} <= {c['limit']} ({c['value']})" for c in m["lacing_targets"] if not c["met"]]
    invariants = [
        ("seams_laced_fraction = 1", m["seams_laced_fraction"] >= 1.0 - 1e-9, m["seams_laced_fraction"]),
        ("no skirt violation", m["skirt_violations"] == 0, m["skirt_violations"]),
        ("no extra tunnel pass", m["extra_tunnel_passes"] == 0, m["extra_tunnel_passes"]),
        ("no tunnel overlap", m["tunnel_overlaps"] == 0, m["tunnel_overlaps"]),
    ]
    return missed + [f"{name} ({value})" for name, ok, value in invariants if not ok]


def bench_lacing(mesh_path: Path, out: Path) -> dict:
    """The whole pipeline at the default options; its metrics.json."""
    res = run_pipeline(mesh_path, out, Params())
    m = dict(res.metrics)
    m["areas_route_s"] = m["timings_s"]["areas"] + m["timings_s"]["route"]  # the areas stage routes its orders
    m["mesh"] = mesh_path.name
    return m


def print_lacing(rows: list[dict]) -> None:
    print("\nLacing figures read from design.exp and cut.gcode (../shared/docs/lacing.md), default options")
    print(f"{'mesh':<22}" + "".join(f"{c[0]:>12}" for c in LACING_COLUMNS))
    for m in rows:
        vals = [c[2].format(m[c[1]] * (c[3] if len(c) > 3 else 1)) for c in LACING_COLUMNS]
        print(f"{m['mesh']:<22}" + "".join(f"{v:>12}" for v in vals))
    print("\nTargets of issue 14 missed, and where the string lies on the sheet")
    for m in rows:
        missed = lacing_targets(m)
        print(f"{m['mesh']}: {'all met' if not missed else 'missed: ' + '; '.join(missed)}")
        by_area = sorted(m["lacing_over_sheet_by_area"].items(), key=lambda kv: -kv[1])
        if by_area:
            print("    on the sheet inside areas (area: mm): " + ", ".join(f"{a}: {v:.0f}" for a, v in by_area[:6]))
        places = sorted(m["transit_over_sheet_list"], key=lambda p: -p["over_sheet_mm"])
        if places:
            print(f"    transits over the sheet: {len(places)}, longest at " + ", ".join(
                f"({p['x_mm']:.0f}, {p['y_mm']:.0f}) {p['over_sheet_mm']:.0f} mm" for p in places[:4]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*", default=[*(str(MESHES / m) for m in DEFAULT), *EXAMPLES])
    ap.add_argument("--out", type=Path, default=None, help="keep the run folders here")
    ap.add_argument("--presets", action="store_true", help="the criteria presets of issue 4 instead")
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
            if args.presets:
                rows += bench(path, base / path.stem)
            else:
                rows.append(bench_lacing(path, base / path.stem))
                print_lacing(rows[-1:])
        except EmbroFormError as exc:
            print(f"{path.name}: the pipeline stopped: {exc}", file=sys.stderr)
    if not rows:
        return 1
    if args.presets:
        print_presets(rows)
    else:
        print_lacing(rows)
    return 0


def print_presets(rows: list[dict]) -> None:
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


if __name__ == "__main__":
    raise SystemExit(main())
