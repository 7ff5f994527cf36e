"""Export timings and figures for generated designs (stitch plan and every machine file).

Run: ``python benchmarks/bench_export.py [--tunnels 100] [--repeat 3]``

Prints, per design: the time to build the stitch plan, to encode and verify
each embroidery format, to write all machine files, and the figures
(stitches, jumps, trims, estimated embroidery minutes), plus the machine
speed at which the estimate would equal the paper's ~20 minutes for the bird.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from embroform.export import centre_design, write_machine_files  # noqa: E402
from embroform.export.embroidery import FormatRefused, encode_verified  # noqa: E402
from embroform.export.laser import contour_rings  # noqa: E402
from embroform.params import Params  # noqa: E402
from embroform.stitches import estimate_minutes  # noqa: E402
from tests.export.designs import ring_design  # noqa: E402  (the tests' synthetic designs)

PAPER_BIRD_MINUTES = 20.0
PAPER_BIRD_TUNNELS = 54


def best_of(repeat: int, fn):
    best, value = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        value = fn()
        best = min(best, time.perf_counter() - t0)
    return best, value


def run(n_tunnels: int, radius: float, repeat: int) -> None:
    params = Params()
    t_plan, (plan, contour) = best_of(repeat, lambda: ring_design(n_tunnels, radius, params))
    print(f"\n== {n_tunnels} tunnels on a {radius:g} mm circle ==")
    print(f"stitch plan         {t_plan * 1000:8.1f} ms   ({len(plan.kinds)} records)")
    centred, _, _ = centre_design(plan, contour_rings(contour))
    for fmt in ("exp", "dst", "jef", "pes", "vp3"):
        try:
            t, (data, _) = best_of(repeat, lambda f=fmt: encode_verified(centred, f, params.hoop))
            print(f"encode+verify {fmt}   {t * 1000:8.1f} ms   ({len(data)} bytes)")
        except FormatRefused as exc:
            print(f"encode+verify {fmt}      refused   ({exc.message[:70]}...)")
    with tempfile.TemporaryDirectory() as tmp:
        t_all, mf = best_of(repeat, lambda: write_machine_files(Path(tmp), plan, contour, params))
    print(f"write_machine_files {t_all * 1000:8.1f} ms   ({len(mf.paths)} files)")
    f = mf.figures
    print(
        f"figures: stitches {f['stitches']}, jumps {f['jumps']}, trims {f['trims']}, "
        f"colour changes {f['colour_changes']}, longest float {f['longest_float_mm']:.1f} mm, "
        f"lacing {f['lacing_length_mm'] / 10:.1f} cm"
    )
    sp = params.stitch
    print(
        f"estimated embroidery time {f['embroidery_minutes']:.1f} min at {sp.machine_speed_spm:g} spm"
    )
    if n_tunnels == PAPER_BIRD_TUNNELS:
        # The speed (records per minute, jumps included) at which the estimate meets the paper's figure.
        fixed = (f["trims"] * sp.trim_s + f["colour_changes"] * sp.colour_change_s) / 60.0
        spm = (f["stitches"] + f["jumps"]) / max(PAPER_BIRD_MINUTES - fixed, 1e-9)
        check = estimate_minutes(
            f["stitches"], 0, f["trims"], f["colour_changes"], sp.__class__(machine_speed_spm=spm)
        )
        print(
            f"paper: ~{PAPER_BIRD_MINUTES:g} min for the bird ({PAPER_BIRD_TUNNELS} tunnels); the estimate "
            f"reaches it at about {spm:.0f} records per minute (check: {check + f['jumps'] / spm:.1f} min)"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tunnels", type=int, default=100)
    ap.add_argument("--radius", type=float, default=100.0, help="circle radius, mm")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    run(args.tunnels, args.radius, args.repeat)
    run(PAPER_BIRD_TUNNELS, 90.0, args.repeat)


if __name__ == "__main__":
    main()
