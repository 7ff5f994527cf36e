"""Benchmark of the route stage alone, and a check that two builds route the same.

Each RUN folder holds a run saved with ``embroform run MESH --out RUN
--until areas``. The route (:func:`embroform.lacing.route.route`) and the
strings (:func:`embroform.lacing.strings.split_strings`) run on its saved
layout, merge sets and lacing areas at the default options; the CPU time
(``time.process_time``, steadier than the wall clock on a loaded machine)
and the route's figures are printed.

``--save DIR`` writes each run's ``route`` and ``strings`` results into
DIR/RUN-NAME; ``--against DIR`` compares them, array by array and byte by
byte, with the ones an earlier build saved there (exit status 1 if any
differs).

Usage::

    python benchmarks/bench_route_stage.py RUN [RUN ...] [--save DIR] [--against DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from embroform.lacing.areas import LacingAreas
from embroform.lacing.points import MergeSets
from embroform.lacing.route import route
from embroform.lacing.strings import split_strings
from embroform.layout import Layout
from embroform.params import Params
from embroform.results import load_result, save_result

RESULTS = ("route", "strings")


def time_route(run: Path, out: Path) -> str:
    """Route the saved run, save the results into ``out``; one line of figures."""
    layout = load_result(Layout, run, "layout")
    ms = load_result(MergeSets, run, "merge_sets")
    areas = load_result(LacingAreas, run, "lacing_areas")
    params = Params()
    t0 = time.process_time()
    rt, strings = split_strings(route(areas, ms, layout, params), ms, layout, params)
    cpu = time.process_time() - t0
    save_result(rt, out, "route")
    save_result(strings, out, "strings")
    return (
        f"{run.name}: route stage {cpu:.2f} s CPU; tunnels {rt.n_tunnels}, lacing {rt.lacing_length_mm:.3f} mm, "
        f"crossings {rt.lacing_crossings}"
    )


def differences(a: Path, b: Path, names: tuple[str, ...] = RESULTS) -> list[str]:
    """What differs between the results ``names`` saved in ``a`` and in ``b`` (empty: the same bytes)."""
    out = []
    for name in names:
        if (a / f"{name}.json").read_bytes() != (b / f"{name}.json").read_bytes():
            out.append(f"{name}.json")
        with np.load(a / f"{name}.npz") as x, np.load(b / f"{name}.npz") as y:
            for key in sorted(set(x.files) | set(y.files)):
                if key not in x.files or key not in y.files or x[key].dtype != y[key].dtype or x[key].shape != y[key].shape:
                    out.append(f"{name}.npz:{key} (missing, type or shape)")
                elif x[key].tobytes() != y[key].tobytes():
                    out.append(f"{name}.npz:{key}")
    return out


def bench(doc: str, runs_help: str, time_one, names: tuple[str, ...], argv: list[str] | None) -> int:
    """Time ``time_one(run, out)`` on each run named in ``argv``, with ``--save`` and ``--against`` for the results ``names``."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help=runs_help)
    ap.add_argument("--save", type=Path, default=None, help="keep the results here, one folder per run")
    ap.add_argument("--against", type=Path, default=None, help="compare with the results an earlier build saved here, one folder per run")
    args = ap.parse_args(argv)
    base = args.save or Path(tempfile.mkdtemp(prefix="bench_stage_"))
    same = True
    for run in args.runs:
        out = base / run.name
        print(time_one(run, out), flush=True)
        if args.against is not None:
            diff = differences(args.against / run.name, out, names)
            same &= not diff
            print(f"    {'the same as' if not diff else 'differs from'} {args.against / run.name}" + "".join(f"\n    {d}" for d in diff))
    return 0 if same else 1


def main(argv: list[str] | None = None) -> int:
    return bench(__doc__, "run folders saved with --until areas", time_route, RESULTS, argv)


if __name__ == "__main__":
    sys.exit(main())
