"""Job queue figures: claims per second with 1, 4 and 8 processes, and submit → ready with -j 2.

Usage::

    python benchmarks/bench_queue.py                 # both parts
    python benchmarks/bench_queue.py --claims-only --jobs 4000
    python benchmarks/bench_queue.py --until segment --dir /var/tmp
    pg_virtualenv python benchmarks/bench_queue.py --postgresql --procs 8 --repeat 1

The claim part queues ``--jobs`` tiny jobs and lets P processes claim them
(claim only, no pipeline) from a common start; the database is in ``--dir``
(its file system matters: every claim is a committed ``synchronous=FULL``
transaction). Every claimed job id is collected: a duplicate ends the run.
The batch part submits the shared meshes that pass intake and runs
``embroform worker -j 2 --burst`` on them, timing each job from its
submission to ``ready``.

``--postgresql`` reaches the server that libpq's environment names (``PGHOST``,
``PGPORT``, ``PGUSER``, ``PGPASSWORD``, as ``pg_virtualenv`` sets them),
makes a fresh database for each run, and prints the claim figures of both
backends side by side. It then shows crash recovery on PostgreSQL: an
``embroform worker`` process SIGKILLed while it computes example:pebble,
its job reclaimed and finished by another worker within the lease; and a
process SIGKILLed while a machine step runs, the step never sent again and
left ``needs_attention``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import trimesh

from jobs import queue, steps
from jobs.db import JobDB
from jobs.errors import SubmitError, TransitionError

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("EMBROFORM_SHARED_MESHES", REPO.parent / "shared" / "meshes"))
LEASE_S = 5.0
"""The lease of the recovery runs."""


@contextmanager
def fresh_database(postgresql: bool) -> Iterator[str | None]:
    """``None`` (SQLite in the data folder), or the URL of a new database on libpq's server, dropped after."""
    if not postgresql:
        yield None
        return
    import psycopg

    name = f"bench_{uuid.uuid4().hex[:12]}"
    params = {k.lower()[2:]: os.environ[k] for k in ("PGHOST", "PGPORT", "PGUSER", "PGPASSWORD") if os.environ.get(k)}
    base = "postgresql:///{}?" + "&".join(f"{k}={v}" for k, v in params.items())
    with psycopg.connect(base.format("postgres"), autocommit=True) as admin:
        admin.execute(f"CREATE DATABASE {name}")
    try:
        yield base.format(name)
    finally:
        with psycopg.connect(base.format("postgres"), autocommit=True) as admin:
            admin.execute(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")


def _claimer(data_dir: str, database: str | None, index: int, start, out: str) -> None:
    db = JobDB.in_folder(data_dir, timeout=60.0, database=database)
    start.wait()
    got = []
    while (lease := queue.claim(db, f"bench-{index}", lease_s=3600)) is not None:
        got.append(lease.job_id)
    db.close()
    Path(out).write_text(json.dumps(got))


def bench_claims(n_jobs: int, procs: int, base: Path, postgresql: bool = False) -> float:
    """Claims per second with ``procs`` processes on ``n_jobs`` queued jobs (each claimed once, or exit)."""
    with tempfile.TemporaryDirectory(dir=base) as tmp, fresh_database(postgresql) as database:
        data = Path(tmp) / "data"
        meshes = Path(tmp) / "meshes"
        meshes.mkdir()
        trimesh.creation.icosphere(subdivisions=1).export(meshes / "ball.obj")
        with JobDB.in_folder(data, database=database) as db:
            mesh = queue.check_mesh(meshes / "ball.obj", [meshes])
            queue.enqueue(db, [mesh] * n_jobs)
        ctx = multiprocessing.get_context("fork")
        start = ctx.Event()
        outs = [Path(tmp) / f"claims-{i}.json" for i in range(procs)]
        ps = [ctx.Process(target=_claimer, args=(str(data), database, i, start, str(outs[i]))) for i in range(procs)]
        for p in ps:
            p.start()
        time.sleep(0.5)  # every process has opened the database
        t0 = time.perf_counter()
        start.set()
        for p in ps:
            p.join()
        dt = time.perf_counter() - t0
        claimed = [job for o in outs for job in json.loads(o.read_text())]
        if len(claimed) != n_jobs or len(set(claimed)) != n_jobs:
            raise SystemExit(f"claimed {len(claimed)} of {n_jobs} jobs, {len(claimed) - len(set(claimed))} twice")
        return n_jobs / dt


def _host(data: Path, database: str, *args: str) -> subprocess.Popen:
    """An embroform command in a session of its own: a "host" whose processes die together (killpg)."""
    return subprocess.Popen([sys.executable, "-m", "tui", "--data-dir", str(data), "--database", database, "-q",
                             *args], cwd=REPO, start_new_session=True)


def _stop(host: subprocess.Popen) -> None:
    os.killpg(host.pid, signal.SIGTERM)
    try:
        host.wait(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(host.pid, signal.SIGKILL)
        host.wait()


def _wait(predicate, timeout: float, what: str) -> float:
    t0 = time.monotonic()
    while not predicate():
        if time.monotonic() - t0 > timeout:
            raise SystemExit(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.05)
    return time.monotonic() - t0


def bench_worker_killed(base: Path) -> None:
    """SIGKILL a worker that computes a job; another worker reclaims and finishes it."""
    from embroform.examples import write_example

    with tempfile.TemporaryDirectory(dir=base) as tmp, fresh_database(True) as database:
        tmp = Path(tmp)
        write_example("pebble", tmp / "pebble.obj")
        with JobDB.in_folder(tmp / "office", database=database) as db:
            job_id = queue.submit(db, [tmp / "pebble.obj"], roots=[tmp], until="layout").job_ids[0]
            first = _host(tmp / "host-1", database, "worker", "--lease", str(LEASE_S), "--poll", "0.2")
            _wait(lambda: db.job(job_id)["progress_stage"] is not None, 120, "the first worker to compute")
            stage = db.job(job_id)["progress_stage"]
            os.killpg(first.pid, signal.SIGKILL)  # the worker process and its command, as a host dying
            first.wait()
            killed = time.time()
            second = _host(tmp / "host-2", database, "worker", "--lease", str(LEASE_S), "--poll", "0.2")
            try:
                _wait(lambda: any(e["kind"] == "reclaimed" for e in db.events(job_id)), 60, "the reclaim")
                reclaimed = next(e for e in db.events(job_id) if e["kind"] == "reclaimed")
                _wait(lambda: db.job(job_id)["state"] in ("ready", "failed"), 300, "the job to finish")
            finally:
                _stop(second)
            job = db.job(job_id)
            print(f"recovery: worker SIGKILLed in stage {stage}; job {job_id} reclaimed by "
                  f"{reclaimed['actor']} {reclaimed['at'] - killed:.1f} s later (lease {LEASE_S:g} s), "
                  f"then {job['state']} after {job['attempts']} attempts (fencing token {job['token']})")


class SlowMachine:
    """A machine adapter that logs each job it receives and takes a minute (killed before it ends)."""

    name, kind, model = "bench-laser", "laser", "bench"

    def __init__(self, log: Path) -> None:
        self.log = log

    def run(self, step, files, settings, progress, cancel) -> str:
        with open(self.log, "a") as fh:
            fh.write(f"{step}\n")
        end = time.monotonic() + 60
        while time.monotonic() < end:
            cancel.check()
            time.sleep(0.05)
        return "finished"


def _station(data: str, database: str, job_id: int, log: str) -> None:
    from jobs.machine import run_station_step

    with JobDB.in_folder(data, database=database) as db:
        run_station_step(db, job_id, "laser_cut", SlowMachine(Path(log)), "bench", lease_s=LEASE_S)


def bench_step_killed(base: Path) -> None:
    """SIGKILL a station process while its machine step runs: never sent again, needs attention."""
    from jobs.engine import Engine

    with tempfile.TemporaryDirectory(dir=base) as tmp, fresh_database(True) as database:
        tmp = Path(tmp)
        trimesh.creation.box().export(tmp / "box.stl")
        log = tmp / "machine.log"
        with JobDB.in_folder(tmp / "office", database=database) as db:
            job_id = queue.submit(db, [tmp / "box.stl"], roots=[tmp], until="mesh").job_ids[0]
            queue.complete(db, queue.claim(db, "bench"))  # the step machine needs a computed job
            proc = multiprocessing.get_context("fork").Process(
                target=_station, args=(str(tmp / "station"), database, job_id, str(log)))
            proc.start()
            _wait(lambda: log.exists() and log.read_text(), 30, "the machine to get the step")
            os.kill(proc.pid, signal.SIGKILL)
            proc.join()
            killed = time.monotonic()
            with Engine(db) as engine:
                while db.step(job_id, "laser_cut")["state"] == "started":
                    engine.reap(LEASE_S, station_s=LEASE_S)
                    time.sleep(0.2)
                tasks = db.query("SELECT status FROM procrastinate_jobs WHERE queue_name = 'station-bench'")
            flagged = time.monotonic() - killed
            try:
                steps.start_step(db, job_id, "laser_cut")
                again = "started again (wrong)"
            except TransitionError:
                again = "refused to start again"
            step = db.step(job_id, "laser_cut")
            print(f"machine step: station process SIGKILLed mid-step; {flagged:.1f} s later the step is "
                  f"{step['state']}, its task {tasks[0]['status']}, sent {len(log.read_text().splitlines())} time(s); "
                  f"a new start was {again}")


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
    ap.add_argument("--postgresql", action="store_true",
                    help="claims on both backends side by side, then crash recovery on PostgreSQL (libpq's server)")
    args = ap.parse_args()
    fs = subprocess.run(["df", "-T", str(args.dir)], capture_output=True, text=True).stdout.splitlines()[-1:]
    print(f"database folder {args.dir} ({' '.join(fs[0].split()[1:2]) if fs else '?'}), {os.cpu_count()} CPUs")
    backends = (False, True) if args.postgresql else (False,)
    if not args.batch_only:
        for p in args.procs:
            for postgresql in backends:
                runs = sorted(bench_claims(args.jobs, p, args.dir, postgresql) for _ in range(args.repeat))
                print(f"claims, {'postgresql' if postgresql else 'sqlite':<10}: {p} process(es): median "
                      f"{statistics.median(runs):6.0f} claims/s, range {runs[0]:.0f}-{runs[-1]:.0f} over "
                      f"{args.repeat} runs of {args.jobs} jobs, 0 claimed twice")
    if args.postgresql and not args.claims_only:
        bench_worker_killed(args.dir)
        bench_step_killed(args.dir)
    elif not args.claims_only:
        bench_batch(args.until, args.workers, args.dir)


if __name__ == "__main__":
    main()
