"""Longest stall of the dashboard's event loop while a pipeline and a laser stream run.

The dashboard runs headless (Textual's ``run_test``) over the real job
database with the mock machines. A timer asks to tick every 10 ms and records
the gaps between ticks; a gap longer than 10 ms is time the event loop could
not run (a stall). Meanwhile:

- an ``embroform worker`` process computes a shared mesh (the whole available
  pipeline), with the dashboard polling its progress;
- the mock laser (controller's GRBL simulator behind the real LaserService)
  streams a generated job of many short G1 lines, started from the job screen
  exactly as the operator does;
- the operator watches one tab (``--tab``, default the devices tab with its
  progress bar), or with ``--flip`` flips between the tabs every 300 ms.

Prints the longest stall, the 99th percentile, how many gaps exceeded 50 and
100 ms, the event loop's own CPU time in the worst gaps (a gap with little of
it was the machine's other load, not the dashboard), and what ran. The first
``--warmup`` seconds, when each screen is drawn for the first time, are
reported apart. An idle dashboard is measured first as a baseline of what the
machine's own load costs. Target: longest stall under 100 ms.

    python benchmarks/bench_ui_stall.py [--mesh spot.obj] [--lines 4000] [--seconds 40]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def long_gcode(lines: int) -> str:
    """A zig-zag of ``lines`` short G1 moves at low power."""
    out = ["G21 G90", "M4 S0", "G0 X0 Y0"]
    for i in range(lines):
        out.append(f"G1 X{(i % 200) * 0.5:.1f} Y{(i // 200) * 0.5 + (i % 2) * 0.25:.2f} S40 F3000")
    out += ["M5 S0", "G0 X0 Y0"]
    return "\n".join(out) + "\n"


async def run(args: argparse.Namespace, linger: bool = False) -> dict:
    """One measurement; ``linger``: keep measuring for ``args.seconds`` even with nothing to wait for."""
    from embroform.examples import write_example
    from tui.adapters import JobsBackend, mock_machines
    from tui.app import DashboardApp

    tmp = Path(tempfile.mkdtemp(prefix="bench-ui-"))
    meshes = tmp / "meshes"
    meshes.mkdir()
    cheap = meshes / "pebble.obj"
    write_example("pebble", cheap)
    shared = Path(os.environ.get("EMBROFORM_SHARED_MESHES", REPO.parent / "shared" / "meshes")) / args.mesh
    roots = [meshes, shared.parent]
    data = tmp / "data"
    machines = mock_machines(data, time_scale=args.time_scale, stand_in_gcode=long_gcode(args.lines))
    backend = JobsBackend(data, machines, workers=1, until="mesh", mesh_roots=roots, worker_poll_s=0.2)
    backend.start()
    (laser_job,) = backend.submit([cheap], "cotton", "bernina-jumbo")
    end = time.monotonic() + 60
    while backend.job(laser_job).job.state != "ready":
        if time.monotonic() > end:
            raise SystemExit("the cheap job did not compute in 60 s")
        time.sleep(0.1)
    backend.until = None  # the shared mesh runs the whole available pipeline
    app = DashboardApp(backend, poll_interval=0.25)
    gaps: list[float] = []
    cpus: list[float] = []
    stamps: list[float] = []
    result: dict = {}
    async with app.run_test(size=(100, 30)) as pilot:
        while not app.started:
            await pilot.pause(0.05)
        last = [time.perf_counter(), time.thread_time()]
        t_start = last[0]

        def tick() -> None:
            # wall gap, and the event loop thread's own CPU time within it
            now, cpu = time.perf_counter(), time.thread_time()
            gaps.append(now - last[0])
            cpus.append(cpu - last[1])
            stamps.append(now - t_start)
            last[0], last[1] = now, cpu

        app.set_interval(0.01, tick)
        t0 = time.perf_counter()
        compute_id = None
        if shared.is_file() and not args.no_compute:
            compute_id = (await asyncio.to_thread(backend.submit, [shared], "cotton", "bernina-jumbo"))[0]
        app.open_job(laser_job)
        while app.detail is None:
            await pilot.pause(0.05)
        if not args.no_laser:
            app.call_backend("laser_cut", backend.run_step, laser_job, "laser_cut", group="machine")
        tabs = ["devices", "job", "queue", "log"]
        i = 0
        laser_done = compute_done = None
        while time.perf_counter() - t0 < args.seconds:
            await pilot.pause(0.3)
            if args.flip:
                app.action_show_tab(tabs[i % len(tabs)])
            elif i == 0:
                app.action_show_tab(args.tab)
            i += 1
            # read in a thread, as the app does: the event loop must not wait for the database
            if laser_done is None and (await asyncio.to_thread(backend.job, laser_job)).steps[1].state == "done":
                laser_done = time.perf_counter() - t0
            if compute_id is not None and compute_done is None and \
                    (await asyncio.to_thread(backend.job, compute_id)).job.state in ("ready", "failed"):
                compute_done = time.perf_counter() - t0
            if not linger and (laser_done is not None or args.no_laser) and \
                    (compute_id is None or compute_done is not None):
                break
        sim = machines[0].simulator
        result = {
            "ticks": len(gaps), "seconds": round(time.perf_counter() - t0, 1),
            "laser_lines_received": len(sim.received_lines), "laser_done_s": laser_done,
            "compute_mesh": shared.name if compute_id else None,
            "compute_state": backend.job(compute_id).job.state if compute_id else None,
            "compute_done_s": compute_done,
        }
    backend.close()
    shutil.rmtree(tmp, ignore_errors=True)
    warm = [g for g, t in zip(gaps[1:], stamps[1:], strict=True) if t < args.warmup]
    kept = [(g, c, t) for g, c, t in zip(gaps[1:], cpus[1:], stamps[1:], strict=True) if t >= args.warmup]
    stalls = sorted(max(0.0, g - 0.01) * 1000 for g, _, _ in kept)
    worst = sorted(kept, reverse=True)[:5]
    result.update({
        "longest_stall_ms": round(stalls[-1], 1) if stalls else None,
        "p99_stall_ms": round(stalls[int(0.99 * (len(stalls) - 1))], 1) if stalls else None,
        "median_gap_ms": round(statistics.median(g for g, _, _ in kept) * 1000, 1) if kept else None,
        "gaps_over_50ms": sum(s > 50 for s in stalls),
        "gaps_over_100ms": sum(s > 100 for s in stalls),
        "5_worst_gaps_ms": [round(g * 1000, 1) for g, _, _ in worst],
        "loop_cpu_ms_in_them": [round(c * 1000, 1) for _, c, _ in worst],
        "at_s": [round(t, 2) for _, _, t in worst],
        "longest_loop_busy_ms": round(max(c for _, c, _ in kept) * 1000, 1) if kept else None,
        "warmup_longest_gap_ms": round(max(warm) * 1000, 1) if warm else None,
    })
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mesh", default="spot.obj", help="shared mesh computed meanwhile (default spot.obj)")
    parser.add_argument("--lines", type=int, default=4000, help="G1 lines of the laser job (default 4000)")
    parser.add_argument("--time-scale", type=float, default=20.0, help="simulated laser speed-up (default 20)")
    parser.add_argument("--seconds", type=float, default=40.0, help="longest run (default 40)")
    parser.add_argument("--tab", default="devices", choices=("queue", "job", "devices", "log"),
                        help="the tab the operator watches (default devices)")
    parser.add_argument("--flip", action="store_true",
                        help="flip between the tabs every 300 ms (adds Textual's cost of drawing a new tab)")
    parser.add_argument("--no-compute", action="store_true", help="no pipeline meanwhile (baseline)")
    parser.add_argument("--no-laser", action="store_true", help="no laser stream meanwhile (baseline)")
    parser.add_argument("--warmup", type=float, default=2.0,
                        help="seconds at the start (first drawing of each screen) reported apart (default 2)")
    parser.add_argument("--baseline", type=float, default=8.0,
                        help="seconds of an idle dashboard measured first, for comparison (0: none)")
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    rows = []
    if args.baseline > 0:
        idle = argparse.Namespace(**{**vars(args), "no_compute": True, "no_laser": True, "flip": False,
                                     "seconds": args.baseline})
        rows.append(("idle dashboard (baseline)", asyncio.run(run(idle, linger=True))))
    rows.append(("pipeline + laser stream", asyncio.run(run(args))))
    for title, result in rows:
        print(f"-- {title}")
        width = max(len(k) for k in result)
        for key, value in result.items():
            print(f"{key:<{width}}  {value}")
    result = rows[-1][1]
    ok = result["longest_stall_ms"] is not None and result["longest_stall_ms"] < 100
    print(f"target: longest stall < 100 ms: {'met' if ok else 'NOT met'} "
          f"(the event loop's own longest busy stretch: {result['longest_loop_busy_ms']} ms)")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
