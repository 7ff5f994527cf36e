"""The whole `embroform run` at default parameters: every stage's time and the total.

Run from the repository root::

    python benchmarks/bench_run.py                    # spot.obj (targets: run at most 45 s, layout at most 15 s)
    python benchmarks/bench_run.py fandisk.obj example:pebble --repeat 2

Each mesh runs the full pipeline (paper schedules, both cores) into a
temporary folder; printed are the stage times, the total (best of
``--repeat``), the machine files written and the main figures of the run.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from embroform.errors import EmbroFormError
from embroform.params import Params
from embroform.pipeline import STAGES, run_pipeline

MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
TARGET_S = {"spot.obj": {"total": 45.0, "layout": 15.0}}
"""Issue 14's limits per mesh: the whole run and its stages, seconds."""
SHOP_FILES = ("design.exp", "design.inf", "design.dst", "design.jef", "cut.gcode", "engrave.gcode",
              "frame.gcode", "laser.pdf", "pattern.svg", "pattern.dxf", "report.pdf", "metrics.json")
FIGURES = ("patches", "object_max_dim_mm", "tunnels", "lacing_length_mm", "stitches", "jumps", "trims",
           "colour_changes", "embroidery_minutes", "formats_written")


def _mesh_path(name: str, tmp: Path) -> Path:
    if name.startswith("example:"):
        from embroform.examples import write_example

        path = tmp / f"{name.split(':', 1)[1]}.obj"
        write_example(name.split(":", 1)[1], path)
        return path
    path = Path(name)
    return path if path.exists() else MESHES / name


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("meshes", nargs="*", default=["spot.obj"])
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args(argv)
    status = 0
    for name in args.meshes:
        best = None
        with tempfile.TemporaryDirectory() as tmp_s:
            tmp = Path(tmp_s)
            mesh = _mesh_path(name, tmp)
            if not mesh.exists():
                print(f"{name}: not found", file=sys.stderr)
                status = 1
                continue
            for k in range(args.repeat):
                out = tmp / f"run{k}"
                t0 = time.perf_counter()
                try:
                    res = run_pipeline(mesh, out, Params())
                except EmbroFormError as err:
                    print(f"{name}: stopped: {err.message}")
                    status = 1
                    break
                wall = time.perf_counter() - t0
                if best is None or wall < best[0]:
                    written = [f for f in SHOP_FILES if (out / f).exists()]
                    best = (wall, dict(res.metrics), written)
        if best is None:
            continue
        wall, m, written = best
        times = m.get("timings_s", {})
        print(f"\n== {name}: whole run {wall:.1f} s (best of {args.repeat})")
        print("  " + "  ".join(f"{s} {times.get(s, 0):.2f}" for s in STAGES))
        print("  files: " + ", ".join(written))
        print("  " + ", ".join(f"{k} {m.get(k)}" for k in FIGURES))
        for what, limit in TARGET_S.get(Path(name).name, {}).items():
            took = wall if what == "total" else times.get(what, 0.0)
            print(f"  target: {what} at most {limit:g} s: {took:.1f} s, {'met' if took <= limit else 'NOT met'}")
    return status


if __name__ == "__main__":
    sys.exit(main())
