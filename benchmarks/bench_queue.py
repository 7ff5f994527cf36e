"""Job queue figures: claims per second with 1, 4 and 8 processes, and submit → ready with -j 2.

Usage::

    python benchmarks/bench_queue.py                 # both parts
    python benchmarks/bench_queue.py --claims-only --jobs 4000
    python benchmarks/bench_queue.py --until segment --dir /var/tmp

The claim part queues ``--jobs`` tiny jobs and lets P processes claim them
(claim only, no pipeline) from a common start; the database is in ``--dir``
(its file system matters: every claim is a committed ``synchronous=FULL``
transaction). The batch part submits the shared meshes that pass intake and
runs ``embroform worker -j 2 --burst`` on them, timing each job from its
submission to ``ready``.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import trimesh

from jobs import queue
from jobs.db import JobDB
from jobs.errors import SubmitError

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("EMBROFORM_SHARED_MESHES", REPO.parent / "shared" / "meshes"))


def _claimer(data_dir: str, index: int, start, counts) -> None:
    db = JobDB.in_folder(data_dir, timeout=60.0)
    start.wait()
    n = 0
    while queue.claim(db, f"bench-{index}", lease_s=3600) is not None:
        n += 1
    counts[index] = n
    db.close()


def bench_claims(n_jobs: int, procs: int, base: Path) -> float:
    """Claims per second with ``procs`` processes on ``n_jobs`` queued jobs."""
    with tempfile.TemporaryDirectory(dir=base) as tmp:
        data = Path(tmp) / "data"
        meshes = Path(tmp) / "meshes"
        meshes.mkdir()
        trimesh.creation.icosphere(subdivisions=1).export(meshes / "ball.obj")
        with JobDB.in_folder(data) as db:
            mesh = queue.check_mesh(meshes / "ball.obj", [meshes])
            queue.enqueue(db, [mesh] * n_jobs)
        ctx = multiprocessing.get_context("fork")
        start = ctx.Event()
        counts = ctx.Array("i", procs)
        ps = [ctx.Process(target=_claimer, args=(str(data), i, start, counts)) for i in range(procs)]
        for p in ps:
            p.start()
        time.sleep(0.5)  # every process has opened the database
        t0 = time.perf_counter()
        start.set()
        for p in ps:
            p.join()
        dt = time.perf_counter() - t0
        if sum(counts) != n_jobs:
            raise SystemExit(f"claimed {sum(counts)} of {n_jobs} jobs")
        return n_jobs / dt


def bench_batch(until: str | None, workers: int, base: Path) -> None:
    """Submit the shared meshes and time submit → ready with ``workers`` processes."""
    if not SHARED.is_dir():
        print(f"batch: {SHARED} is absent; skipped")
        return
    with tempfile.TemporaryDirectory(dir=base) as tmp:
        data = Path(tmp) / "data"
        ok, refused = [], []
        with JobDB.in_folder(data) as db:
            t_submit = time.time()
            for mesh in sorted(SHARED.iterdir()):
                if mesh.suffix.lower() not in (".obj", ".off", ".stl", ".ply"):
                    continue
                try:
                    ok.extend(queue.submit(db, [mesh], roots=[SHARED], until=until).job_ids)
                except SubmitError as exc:
                    refused.append((mesh.name, exc.message[:90]))
            t_queued = time.time()
        print(f"batch: {len(ok)} jobs queued in {t_queued - t_submit:.1f} s (until={until or 'all available'}); "
              f"refused at submit: {', '.join(n for n, _ in refused) or 'none'}")
        t0 = time.time()
        subprocess.run([sys.executable, "-m", "tui", "--data-dir", str(data), "-q", "worker",
                        "-j", str(workers), "--burst"], check=True, cwd=REPO)
        wall = time.time() - t0
        with JobDB.in_folder(data) as db:
            print(f"{'job':>4} {'mesh':<22} {'state':<8} {'submit→settled s':>17}  stages")
            for job in db.jobs():
                done = [e for e in db.events(job["id"]) if e["kind"] in ("computed", "failed")]
                took = f"{done[-1]['at'] - job['created_at']:.1f}" if done else "-"
                stages = [e["detail"]["stage"] for e in db.events(job["id"]) if e["kind"] == "stage_done"]
                note = job["error_message"][:60] if job["error_message"] else ",".join(s for s in stages if s != "metrics")
                print(f"{job['id']:>4} {job['name']:<22} {job['state']:<8} {took:>17}  {note}")
            print(f"batch: all {len(ok)} jobs settled {wall:.1f} s after the workers started "
                  f"({time.time() - t_submit:.1f} s after the first submit), -j {workers}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=2000, help="jobs for the claim benchmark")
    ap.add_argument("--procs", type=int, nargs="+", default=[1, 4, 8])
    ap.add_argument("--repeat", type=int, default=3, help="runs per process count (the machine may be shared)")
    ap.add_argument("--dir", type=Path, default=Path(tempfile.gettempdir()), help="where the databases go")
    ap.add_argument("--until", default=None, help="last stage for the batch (default: all available)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--claims-only", action="store_true")
    ap.add_argument("--batch-only", action="store_true")
    args = ap.parse_args()
    fs = subprocess.run(["df", "-T", str(args.dir)], capture_output=True, text=True).stdout.splitlines()[-1:]
    print(f"database folder {args.dir} ({' '.join(fs[0].split()[1:2]) if fs else '?'}), {os.cpu_count()} CPUs")
    if not args.batch_only:
        for p in args.procs:
            runs = sorted(bench_claims(args.jobs, p, args.dir) for _ in range(args.repeat))
            print(f"claims: {p} process(es): median {statistics.median(runs):6.0f} claims/s, "
                  f"range {runs[0]:.0f}-{runs[-1]:.0f} over {args.repeat} runs of {args.jobs} jobs")
    if not args.claims_only:
        bench_batch(args.until, args.workers, args.dir)


if __name__ == "__main__":
    main()
