"""Bad input at scale: mutated mesh files through ``embroform run`` and ``embroform submit``.

Each case is a file (or a folder, a FIFO, a dangling link) made from a valid
closed mesh by one mutation: truncated, binary garbage, NaN or 1e30
coordinates, zero-area or duplicate faces, non-manifold fans, out-of-range
indices, an empty file, a wrong extension, a non-UTF-8 file name. Every case
goes through ``run CASE --out DIR --until STAGE`` and ``submit CASE`` as a
separate process with a time bound. A case passes when the command exits 0,
or exits 2 with a one-paragraph ``error:`` message and no traceback, within
the bound; a ``run`` that fails leaves no stage files, and a ``submit`` that
is refused queues nothing.

Usage::

    python benchmarks/fuzz_intake.py [--cases 200] [--until mesh] [--seed 0] [--bound 60]

Prints the figures: files tried, refused with a message, accepted, tracebacks,
hangs, other failures (each failure with its case and output).
"""

from __future__ import annotations

import argparse
import os
import sqlite3
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

MUTATIONS = (
    "truncated", "garbage", "nan", "huge", "zero_area", "duplicate", "fan", "bad_index",
    "empty", "folder", "fifo", "dangling_link", "wrong_extension", "non_utf8_name", "flipped",
    "lines_only", "intact",
)


@dataclass(frozen=True)
class Case:
    name: str
    mutation: str
    path: bytes
    """File-system path as bytes (names need not be UTF-8)."""


@dataclass(frozen=True)
class Outcome:
    case: Case
    command: str
    code: int | None
    """Exit code; ``None`` when the process was killed at the bound."""
    seconds: float
    output: str


def _base_meshes() -> list[trimesh.Trimesh]:
    from embroform.examples import example_mesh

    shapes = [example_mesh(name) for name in ("egg", "pebble", "cone")]
    shapes += [trimesh.creation.icosphere(subdivisions=2), trimesh.creation.box(extents=(2.0, 1.0, 0.7))]
    return [trimesh.Trimesh(s.vertices, s.faces, process=False) for s in shapes]


def _obj_text(v: np.ndarray, f: np.ndarray, fmt: str = "{:.9g}") -> bytes:
    lines = ["v " + " ".join(fmt.format(x) for x in p) for p in v]
    lines += ["f " + " ".join(str(i + 1) for i in t) for t in f]
    return ("\n".join(lines) + "\n").encode()


def _mutate(kind: str, mesh: trimesh.Trimesh, rng: np.random.Generator, folder: Path, k: int) -> Case:
    v, f = np.array(mesh.vertices), np.array(mesh.faces)
    ext = str(rng.choice([".obj", ".stl", ".ply", ".off"]))
    name = f"case{k:03d}_{kind}"
    path = folder / (name + ext)
    if kind in ("truncated", "intact", "wrong_extension"):
        data = trimesh.Trimesh(v, f, process=False).export(file_type=ext[1:])
        data = data.encode() if isinstance(data, str) else data
        if kind == "truncated":
            data = data[: int(rng.integers(1, max(2, len(data) - 1)))]
        if kind == "wrong_extension":
            path = folder / (name + str(rng.choice([".obj", ".stl", ".ply", ".off"])))
            other = str(rng.choice([e for e in ("obj", "stl", "ply", "off") if "." + e != path.suffix]))
            data = trimesh.Trimesh(v, f, process=False).export(file_type=other)
            data = data.encode() if isinstance(data, str) else data
        path.write_bytes(data)
    elif kind == "garbage":
        path.write_bytes(rng.integers(0, 256, int(rng.integers(1, 20000)), dtype=np.uint8).tobytes())
    elif kind in ("nan", "huge"):
        idx = rng.choice(len(v), size=int(rng.integers(1, 4)), replace=False)
        v[idx, int(rng.integers(0, 3))] = np.nan if kind == "nan" else float(rng.choice([1e30, -1e30, 1e300]))
        path = path.with_suffix(".obj")
        path.write_bytes(_obj_text(v, f))
    elif kind == "zero_area":
        t = int(rng.integers(0, len(f)))
        f = np.vstack([f, [[f[t, 0], f[t, 0], f[t, 1]]], [[f[t, 0], f[t, 1], f[t, 1]]]])
        path = path.with_suffix(".obj")
        path.write_bytes(_obj_text(v, f))
    elif kind == "duplicate":
        extra = f[rng.choice(len(f), size=int(rng.integers(1, 10)))]
        path = path.with_suffix(".obj")
        path.write_bytes(_obj_text(v, np.vstack([f, extra[:, ::-1] if rng.random() < 0.5 else extra])))
    elif kind == "fan":
        a, b = f[int(rng.integers(0, len(f))), :2]
        apex = len(v)
        v = np.vstack([v, v[a] + rng.normal(size=3)])
        path = path.with_suffix(".obj")
        path.write_bytes(_obj_text(v, np.vstack([f, [[a, b, apex]], [[b, a, apex]]])))
    elif kind == "bad_index":
        f = f.copy()
        f[int(rng.integers(0, len(f))), int(rng.integers(0, 3))] = len(v) + int(rng.integers(0, 50))
        path = path.with_suffix(".obj")
        path.write_bytes(_obj_text(v, f))
    elif kind == "flipped":
        flip = rng.random(len(f)) < 0.3
        f[flip] = f[flip][:, ::-1]
        path = path.with_suffix(".obj")
        path.write_bytes(_obj_text(v, f))
    elif kind == "lines_only":
        path = path.with_suffix(".obj")
        body = "".join(f"v {p[0]} {p[1]} {p[2]}\n" for p in v) + "l 1 2\nl 2 3\n"
        path.write_bytes(body.encode())
    elif kind == "empty":
        path.write_bytes(b"" if rng.random() < 0.5 else b"   \n\n")
    elif kind == "folder":
        path.mkdir()
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "dangling_link":
        os.symlink(folder / "nowhere.obj", path)
    elif kind == "non_utf8_name":
        raw = os.fsencode(folder) + b"/" + name.encode() + b"\xff\xfe" + ext.encode()
        data = trimesh.Trimesh(v, f, process=False).export(file_type=ext[1:])
        with open(raw, "wb") as fh:
            fh.write(data.encode() if isinstance(data, str) else data)
        return Case(name, kind, raw)
    return Case(name, kind, os.fsencode(path))


def make_cases(n: int, seed: int, folder: Path) -> list[Case]:
    """``n`` cases, every mutation at least once when ``n`` allows."""
    rng = np.random.default_rng(seed)
    bases = _base_meshes()
    kinds = [MUTATIONS[k % len(MUTATIONS)] for k in range(n)]
    return [_mutate(kind, bases[k % len(bases)], rng, folder, k) for k, kind in enumerate(kinds)]


def _cli(args: list[bytes], bound: float, env: dict[str, str]) -> tuple[int | None, float, str]:
    t0 = time.perf_counter()
    cmd = [os.fsencode(sys.executable), b"-m", b"tui", *args]
    try:
        done = subprocess.run(cmd, capture_output=True, timeout=bound, env=env, stdin=subprocess.DEVNULL)
        code, out = done.returncode, (done.stdout + done.stderr).decode("utf-8", "replace")
    except subprocess.TimeoutExpired as exc:
        code, out = None, ((exc.stdout or b"") + (exc.stderr or b"")).decode("utf-8", "replace")
    return code, time.perf_counter() - t0, out


def judge(o: Outcome) -> str:
    """``accepted``, ``refused``, ``traceback``, ``hang`` or ``bad`` (wrong code or message)."""
    if o.code is None:
        return "hang"
    if "Traceback" in o.output or "internal error" in o.output:
        return "traceback"
    if o.code == 0:
        return "accepted"
    errors = [line for line in o.output.splitlines() if line.startswith("error:")]
    return "refused" if o.code == 2 and errors else "bad"


def run_case(case: Case, work: Path, until: str, bound: float) -> list[Outcome]:
    """``run`` and ``submit`` of one case, each checked for what it left behind."""
    env = dict(os.environ, EMBROFORM_DATA=str(work / "data"), EMBROFORM_MESH_ROOTS=str(work),
               PYTHONIOENCODING="utf-8")
    out = work / f"out-{case.name}"
    outcomes = []
    code, secs, text = _cli([b"run", case.path, b"--out", os.fsencode(out), b"--until", until.encode()],
                            bound, env)
    if code not in (0, None) and out.exists():
        leftovers = sorted(p.name for p in out.iterdir() if p.name != "metrics.json")
        if leftovers:
            text += f"\n[fuzz] a refused run left stage files: {leftovers}"
            code = -1
    outcomes.append(Outcome(case, "run", code, secs, text))
    before = _queued(work / "data")
    code, secs, text = _cli([b"submit", case.path], bound, env)
    after = _queued(work / "data")
    if code not in (0, None) and after != before:
        text += f"\n[fuzz] a refused submit queued {after - before} job(s)"
        code = -1
    if code == 0 and after != before + 1:
        text += f"\n[fuzz] an accepted submit queued {after - before} job(s), not 1"
        code = -1
    outcomes.append(Outcome(case, "submit", code, secs, text))
    return outcomes


def _queued(data: Path) -> int:
    db = data / "jobs.db"
    if not db.exists():
        return 0
    with sqlite3.connect(db) as con:
        return int(con.execute("SELECT count(*) FROM jobs WHERE state = 'queued'").fetchone()[0])


def fuzz(n: int, seed: int, until: str, bound: float, work: Path) -> list[Outcome]:
    cases_dir = work / "cases"
    cases_dir.mkdir(parents=True)
    outcomes: list[Outcome] = []
    for case in make_cases(n, seed, cases_dir):
        outcomes.extend(run_case(case, work, until, bound))
    return outcomes


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--until", default="mesh", help="last stage of 'run' for accepted files (default mesh)")
    ap.add_argument("--bound", type=float, default=60.0, help="seconds a command may take")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="embroform-fuzz-") as tmp:
        t0 = time.perf_counter()
        outcomes = fuzz(args.cases, args.seed, args.until, args.bound, Path(tmp))
        wall = time.perf_counter() - t0
    verdicts = [judge(o) for o in outcomes]
    print(f"files tried: {args.cases} ({len(outcomes)} commands: run --until {args.until}, submit), {wall:.0f} s")
    for what in ("refused", "accepted", "traceback", "hang", "bad"):
        print(f"  {what:<10} {verdicts.count(what):>4}")
    print(f"  slowest    {max(o.seconds for o in outcomes):.1f} s (bound {args.bound:g} s)")
    by_mutation: dict[str, list[str]] = {}
    for o, v in zip(outcomes, verdicts, strict=True):
        by_mutation.setdefault(o.case.mutation, []).append(v)
    for kind, vs in by_mutation.items():
        print(f"  {kind:<16} " + ", ".join(f"{v} {vs.count(v)}" for v in sorted(set(vs))))
    failures = [(o, v) for o, v in zip(outcomes, verdicts, strict=True) if v in ("traceback", "hang", "bad")]
    for o, v in failures:
        print(f"\n--- {v}: {o.command} {o.case.name} ({o.case.mutation}), exit {o.code}\n{o.output[-1500:]}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
