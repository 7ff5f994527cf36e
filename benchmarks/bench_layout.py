"""Benchmark of the layout stage (paper section 4.1): speed, object size, lacing, objective comparison.

For each mesh: segment, flatten and build the graph (not timed), then

1. the whole layout stage with the paper's schedule (20 trees x 5000
   iterations, both cores), once per objective (``--objectives``, default
   the box alone and the box with the lacing term): wall time, annealing
   states per second, the object size reached in the hoop, the lacing cost
   (``layout_lacing_cost``), the mean and largest distance between matched
   copies of the open seams, overlap and clearance (with ``--split``,
   offending patches are split until the shape packs);
2. the same trees annealed twice, once with the bounding-box objective and
   once with overlap alone (the naive formulation), side by side: the object
   size each reaches (from its best box, and after the exact checks).

Run from the repository root::

    python benchmarks/bench_layout.py                 # spot, fandisk, knight
    python benchmarks/bench_layout.py --split         # split unpackable shapes
    python benchmarks/bench_layout.py --meshes spot.obj --iterations 1000
    python benchmarks/bench_layout.py --meshes box3 cylinder   # synthetic inputs that pack
    python benchmarks/bench_layout.py --patience 1000 0   # convergence stop against all 5000 iterations
    python benchmarks/bench_layout.py --meshes example:pebble --objectives lacing --lacing-weight 0.5 1 2

With ``--patience N`` a tree stops early once, in the second half of its
iterations, N in a row bring no new best state (``layout.anneal_patience``;
the default 0 runs every iteration). With several values, each mesh is laid out once per
value and the table has a row for each.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from embroform.errors import EmbroFormError
from embroform.examples import example_mesh
from embroform.flatten import flatten
from embroform.graph import build_graph
from embroform.layout import finish, layout, layout_with_splits, prepare
from embroform.layout.anneal import Schedule, anneal_trees, states_per_second
from embroform.mesh import load_mesh
from embroform.params import LAYOUT_OBJECTIVES, Params, parse_hoop
from embroform.procpool import default_workers
from embroform.progress import NEVER, no_progress
from embroform.segment import segment

MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--meshes", nargs="*",
                    default=["spot.obj", "fandisk.obj", "bunny.off", "decimated-knight.off", "example:pebble"])
    ap.add_argument("--mesh-dir", type=Path, default=MESHES)
    ap.add_argument("--hoop", default="bernina-jumbo")
    ap.add_argument("--iterations", type=int, default=5000)
    ap.add_argument("--trees", type=int, default=20)
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--split", action="store_true", help="split unpackable shapes (as the pipeline does by default, --split auto)")
    ap.add_argument("--no-compare", action="store_true", help="skip the objective comparison")
    ap.add_argument("--patience", type=int, nargs="+", default=[Params().layout.anneal_patience],
                    help="convergence stop(s) to run (0 = every iteration)")
    ap.add_argument("--objectives", nargs="+", default=list(LAYOUT_OBJECTIVES[::-1]), choices=LAYOUT_OBJECTIVES,
                    help="layout objectives to run (layout.objective)")
    ap.add_argument("--lacing-weight", type=float, nargs="+", default=[Params().layout.lacing_weight],
                    help="lacing term weight(s) for the lacing objective (layout.lacing_weight)")
    args = ap.parse_args(argv)
    params = Params().replace(
        hoop=parse_hoop(args.hoop),
        layout={"anneal_max_iter": args.iterations, "spanning_trees": args.trees, "workers": args.workers},
    )
    workers = args.workers or default_workers()
    print(f"hoop {params.hoop.name} {params.hoop.width_mm:g} x {params.hoop.height_mm:g} mm, "
          f"{args.trees} trees x {args.iterations} iterations, {workers} worker(s)")
    rows = []
    for name in args.meshes:
        if name.startswith(("box", "cylinder")):
            mesh = _synthetic(name)
        elif name.startswith("example:"):
            mesh = example_mesh(name.split(":", 1)[1])
        else:
            path = args.mesh_dir / name
            if not path.exists():
                print(f"{name}: not found in {args.mesh_dir}", file=sys.stderr)
                continue
            mesh = load_mesh(path)
        seg = segment(mesh, params.segment, seed=params.seed)
        flat = flatten(mesh, seg, params.flatten)
        graph = build_graph(mesh, seg)
        print(f"\n== {name}: {seg.n_patches} patches, {len(graph.boundaries)} boundaries")
        if mesh.subdivisions:
            print(f"   intake: {mesh.repairs[-1]}")
        for patience, objective, weight in _variants(args):
            run_params = params.replace(
                layout={"anneal_patience": patience, "objective": objective, "lacing_weight": weight}
            )
            label = f"{name} {objective}"
            if objective == "lacing" and len(args.lacing_weight) > 1:
                label += f" w{weight:g}"
            if len(args.patience) > 1:
                label += f" (patience {patience})"
            flat2, graph2 = _one_layout(label, flat, graph, mesh, run_params, args.split, rows, seg.n_patches)
        if not args.no_compare:
            compare(flat2, graph2, mesh, params, workers)  # on the split patches if any were split
    print("\nobject size reached in the hoop")
    head = ("mesh objective", "object mm", "lacing cost mm", "open gap mean mm", "open gap max mm", "time s",
            "states/s", "iter/tree", "overlap mm2", "clearance mm", "fill", "patches", "splits")
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(head)]
    print("  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)))
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))
    return 0


def _one_layout(label, flat, graph, mesh, params, split, rows, n_patches):
    """Lay out once, print a line and add a table row; returns the (possibly split) patches and graph."""
    t0 = time.perf_counter()
    try:
        if split:
            lay, flat2, graph2, _s = layout_with_splits(flat, graph, mesh, params)
        else:
            lay, flat2, graph2 = layout(flat, graph, mesh, params), flat, graph
        wall = time.perf_counter() - t0
        rows.append((label, f"{lay.object_max_dim_mm:.1f}", f"{lay.lacing_cost_mm:.1f}", f"{lay.seam_gap_mean_mm:.1f}",
                     f"{lay.seam_gap_max_mm:.1f}", f"{wall:.1f}", f"{lay.anneal_states_per_s:.0f}",
                     f"{lay.anneal_iterations_mean:.0f}", f"{lay.overlap_area_mm2:.3g}", f"{lay.min_clearance_mm:.2f}",
                     f"{lay.hoop_fill:.3f}", str(len(flat2.patches)), str(len(lay.splits))))
        print(f"layout stage {wall:.1f} s, {lay.anneal_states_per_s:.0f} states/s, "
              f"{lay.anneal_iterations_mean:.0f} iterations per tree, "
              f"object {lay.object_max_dim_mm:.1f} mm, lacing cost {lay.lacing_cost_mm:.1f} mm, open seams' copies "
              f"{lay.seam_gap_mean_mm:.1f} mm apart on average ({lay.seam_gap_max_mm:.1f} at most) "
              f"(pruned {len(lay.pruned)} boundaries)")
        for s in lay.splits:
            print(f"  split: {s}")
        for n in lay.notes:
            print(f"  note: {n}")
    except EmbroFormError as err:
        flat2, graph2 = flat, graph
        wall = time.perf_counter() - t0
        rows.append((label, "unpackable", "-", "-", "-", f"{wall:.1f}", "-", "-", "-", "-", "-", str(n_patches), "-"))
        print(f"layout stage {wall:.1f} s: {err.message}")
    return flat2, graph2


def _variants(args: argparse.Namespace) -> list[tuple[int, str, float]]:
    """(patience, objective, lacing weight) of each layout to run per mesh."""
    out = []
    for patience in args.patience:
        for objective in args.objectives:
            weights = args.lacing_weight if objective == "lacing" else [Params().layout.lacing_weight]
            out += [(patience, objective, w) for w in weights]
    return out


def _synthetic(name: str):
    """``boxN``: a 1 x 1.5 x 2 box subdivided N times; ``cylinder``: a capped cylinder (r 0.5, h 1.5)."""
    import trimesh

    from embroform.mesh import mesh_from_arrays

    if name.startswith("cylinder"):
        m = trimesh.creation.cylinder(radius=0.5, height=1.5, sections=48).subdivide()
    else:
        m = trimesh.creation.box((1.0, 1.5, 2.0))
        for _ in range(int(name[3:] or 3)):
            m = m.subdivide()
    return mesh_from_arrays(m.vertices, m.faces, name)


def compare(flat, graph, mesh, params: Params, workers: int) -> None:
    """The same trees with the bounding-box objective and with overlap alone."""
    try:
        prep = prepare(flat, graph, mesh, params)
    except EmbroFormError as err:
        print(f"objective comparison skipped: {err.message}")
        return
    lp = params.layout
    schedule = Schedule(lp.anneal_t0, lp.anneal_cooling, lp.anneal_max_iter)
    print(f"objective comparison on the same {len(prep.trees)} trees:")
    print(f"  {'objective':<10} {'box-implied object mm':>22} {'penalty':>9} {'after exact checks':>20} {'states/s':>9}")
    for objective in ("bbox", "overlap"):
        t0 = time.perf_counter()
        results = anneal_trees(prep.problem, prep.trees, prep.seeds, schedule, objective=objective, workers=workers,
                               progress=no_progress, cancel=NEVER)
        rate = states_per_second(results, time.perf_counter() - t0)
        best = min(results, key=lambda r: (r.penalty > 0, r.penalty if objective == "overlap" else r.cost))
        implied = prep.mesh_max_dim / best.size
        try:
            final = f"{finish(prep, results, flat, params, rate).object_max_dim_mm:.1f} mm"
        except EmbroFormError:
            final = "overlaps"
        print(f"  {objective:<10} {implied:>22.1f} {best.penalty:>9.3g} {final:>20} {rate:>9.0f}")


if __name__ == "__main__":
    sys.exit(main())
