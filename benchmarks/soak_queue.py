"""Soak the job queue: workers killed at random while they compute, and nothing is lost.

Usage::

    python benchmarks/soak_queue.py                      # 40 jobs, 4 workers, 2 busy loops, 5 minutes of kills
    python benchmarks/soak_queue.py --jobs 8 --workers 2 --seconds 30 --until segment

Submits ``--jobs`` jobs cycling over the built-in shapes and the small shared
meshes, starts ``embroform worker -j W`` (restarted whenever it ends) and,
for ``--seconds``, every 1–4 s does one of: SIGTERM the whole worker process
group (one action in eight), else SIGKILL a worker process, a compute process
or one of its pool's children (among the kinds that exist at that moment). Then it stops the chaos, runs ``embroform worker --burst``
until the queue is empty, and checks that every job is ``ready`` or
``failed`` with a reason, none ``computing``, every file in a job's ``out/``
is whole and is the newest recorded version of that path, no temporary file
or attempt folder is left, and the database passes ``PRAGMA
integrity_check``. Prints the figures; exits 1 if a check failed.
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from embroform.examples import write_example
from jobs import queue
from jobs.db import JobDB
from jobs.files import sha256_file

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("EMBROFORM_SHARED_MESHES", REPO.parent / "shared" / "meshes"))
SHAPES = ("egg", "pebble", "cone")
SMALL_SHARED = ("decimated-knight.off", "fandisk.obj")
GROUP_TERM_SHARE = 0.125
"""Share of the actions that SIGTERM the whole worker group (a restart: jobs begin again)."""

DRAIN_S = 900.0
"""Longest wait for the final burst worker to empty the queue."""


@dataclass
class Figures:
    """What the soak did and found."""

    jobs: int = 0
    kills: dict[str, int] = field(default_factory=lambda: {"worker": 0, "compute": 0, "pool": 0, "group_term": 0})
    killed_at: dict[int, float] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            return [int(p) for p in fh.read().split()]
    except OSError:
        return []


def _tree(parent: int) -> dict[str, list[int]]:
    """The worker parent's processes by role: workers, compute processes, pool children."""
    workers = _children(parent)
    computes = [c for w in workers for c in _children(w)]
    return {"worker": workers, "compute": computes, "pool": [p for c in computes for p in _children(c)]}


def _worker_cmd(data_dir: Path, lease_s: float, *extra: str) -> list[str]:
    return [sys.executable, "-m", "tui", "--data-dir", str(data_dir), "-q", "worker", "--lease", str(lease_s), *extra]


def _start_workers(data_dir: Path, n: int, lease_s: float) -> subprocess.Popen:
    return subprocess.Popen(_worker_cmd(data_dir, lease_s, "-j", str(n)), stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, start_new_session=True)


def submit_jobs(db: JobDB, folder: Path, n: int, until: str | None) -> list[int]:
    """``n`` jobs cycling over the built-in shapes and the small shared meshes that exist."""
    folder.mkdir(parents=True, exist_ok=True)
    meshes = []
    for shape in SHAPES:
        write_example(shape, folder / f"{shape}.obj")
        meshes.append(folder / f"{shape}.obj")
    for name in SMALL_SHARED:
        if (SHARED / name).exists():
            shutil.copyfile(SHARED / name, folder / name)
            meshes.append(folder / name)
    return [queue.submit(db, [meshes[i % len(meshes)]], roots=[folder], until=until, recipe={"seed": i}).job_ids[0]
            for i in range(n)]


def chaos(data_dir: Path, workers: int, seconds: float, lease_s: float, rng: random.Random,
          figures: Figures) -> None:
    """Kill at random for ``seconds``; the worker parent is restarted whenever it ended."""
    proc = _start_workers(data_dir, workers, lease_s)
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            time.sleep(rng.uniform(1.0, 4.0))
            if proc.poll() is not None:
                proc = _start_workers(data_dir, workers, lease_s)
                continue
            tree = _tree(proc.pid)
            present = [role for role, pids in tree.items() if pids]
            action = "group_term" if not present or rng.random() < GROUP_TERM_SHARE else rng.choice(present)
            if action == "group_term":
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait(timeout=15)
                figures.kills[action] += 1
                continue
            pid = rng.choice(tree[action])
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                continue
            figures.kills[action] += 1
            figures.killed_at[pid] = time.time()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=15)


def drain(data_dir: Path, workers: int, lease_s: float) -> None:
    """Run burst workers until nothing is left to claim (expired leases included)."""
    end = time.monotonic() + DRAIN_S
    with JobDB.in_folder(data_dir) as db:
        while time.monotonic() < end:
            counts = db.counts()
            if not counts.get("queued") and not counts.get("computing"):
                return
            subprocess.run(_worker_cmd(data_dir, lease_s, "--burst", "-j", str(workers)), stdin=subprocess.DEVNULL,
                           stdout=subprocess.DEVNULL, timeout=DRAIN_S, check=False)
            time.sleep(1.0)  # a lease of a killed worker may still be running out


def check(data_dir: Path, ids: list[int], figures: Figures) -> dict[str, float]:
    """The invariants; problems go into ``figures.problems``. Returns the recovery figures."""
    waits, recoveries = [], 0
    with JobDB.in_folder(data_dir) as db:
        for job_id in ids:
            job = db.job(job_id)
            if job["state"] not in ("ready", "failed"):
                figures.problems.append(f"job {job_id} ended '{job['state']}'")
            if job["state"] == "failed" and not job["error_message"]:
                figures.problems.append(f"job {job_id} failed without a reason")
            folder = data_dir / job["folder"]
            if (folder / "attempts").exists():
                figures.problems.append(f"job {job_id}: an attempt folder was left")
            newest = {a["path"]: a["sha256"] for a in queue.current_artifacts(db, job_id)}
            for f in (folder / "out").rglob("*") if (folder / "out").exists() else ():
                rel = f.relative_to(data_dir).as_posix()
                if f.name.endswith(".tmp"):
                    figures.problems.append(f"job {job_id}: temporary file {rel} left")
                elif f.is_file() and rel in newest and sha256_file(f) != newest[rel]:
                    figures.problems.append(f"job {job_id}: {rel} is not the newest recorded version")
            for e in db.events(job_id):
                if e["kind"] in ("reclaimed", "given_back"):
                    recoveries += 1
                previous = (e["detail"] or {}).get("previous_owner") or ""
                pid = int(previous.rsplit(":", 1)[1]) if e["kind"] == "reclaimed" and ":" in previous else None
                if pid in figures.killed_at:
                    waits.append(e["at"] - figures.killed_at[pid])
    ok = sqlite3.connect(data_dir / "jobs.db").execute("PRAGMA integrity_check").fetchone()[0]
    if ok != "ok":
        figures.problems.append(f"integrity_check: {ok}")
    return {"recoveries": recoveries, "longest_wait_s": max(waits, default=0.0)}


def soak(data_dir: Path, *, jobs: int, workers: int, seconds: float, busy: int, until: str | None,
         lease_s: float = 10.0, seed: int = 0) -> tuple[Figures, dict[str, float]]:
    """Submit, kill at random, drain, check. Returns the figures and the recovery figures."""
    figures = Figures()
    rng = random.Random(seed)
    with JobDB.in_folder(data_dir) as db:
        ids = submit_jobs(db, data_dir.parent / f"{data_dir.name}-meshes", jobs, until)
    figures.jobs = len(ids)
    loops = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(busy)]
    try:
        chaos(data_dir, workers, seconds, lease_s, rng, figures)
        drain(data_dir, workers, lease_s)
    finally:
        for p in loops:
            p.kill()
            p.wait()
    return figures, check(data_dir, ids, figures)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=40)
    ap.add_argument("--workers", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=300.0)
    ap.add_argument("--busy", type=int, default=2, help="busy loops running meanwhile")
    ap.add_argument("--until", default=None, help="last stage of every job (default: all)")
    ap.add_argument("--lease", type=float, default=10.0, help="the workers' lease in seconds")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--data-dir", type=Path, default=None, help="default: a fresh temporary folder")
    args = ap.parse_args()
    data_dir = args.data_dir or Path(tempfile.mkdtemp(prefix="soak-")) / "data"
    t0 = time.monotonic()
    figures, rec = soak(data_dir, jobs=args.jobs, workers=args.workers, seconds=args.seconds, busy=args.busy,
                        until=args.until, lease_s=args.lease, seed=args.seed)
    with JobDB.in_folder(data_dir) as db:
        counts = db.counts()
    print(f"data: {data_dir}")
    print(f"jobs {figures.jobs}: {counts}; {time.monotonic() - t0:.0f} s in all")
    print("kills: " + ", ".join(f"{k} {v}" for k, v in figures.kills.items()))
    print(f"recoveries (reclaimed or given back): {rec['recoveries']}; longest wait of a job after its worker "
          f"was killed: {rec['longest_wait_s']:.1f} s")
    for p in figures.problems:
        print(f"PROBLEM: {p}")
    print("all checks passed" if not figures.problems else f"{len(figures.problems)} problem(s)")
    return 1 if figures.problems else 0


if __name__ == "__main__":
    sys.exit(main())
