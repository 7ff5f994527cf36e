"""``embroform submit``, ``worker``, ``jobs``, ``job``, ``step``, ``cancel``, ``retry``, ``simulate``
(owner: the job database issue).

Every command works on the job database of the data folder (``--data-dir`` or
``$EMBROFORM_DATA``); the logic lives in :mod:`jobs`, this module only parses
arguments and prints.
"""

from __future__ import annotations

import argparse
import getpass
import json
import sys
from typing import Any

from embroform.params import DEFAULT_HOOP, DEFAULT_MATERIAL, HOOPS, MATERIALS
from jobs import queue, report, steps
from jobs.db import JobDB
from jobs.states import ALL_STEPS, PHYSICAL_STEPS

from .common import data_dir, database, open_db
from .pipeline_cmds import add_recipe_args, recipe_from_args

_STAGES = ("mesh", "segment", "flatten", "graph", "layout", "points", "areas", "route", "stitches", "export")


def _operator(args: argparse.Namespace) -> str:
    return getattr(args, "operator", None) or getpass.getuser()


def _print_json(value: Any) -> None:
    json.dump(value, sys.stdout, indent=2, default=str)
    sys.stdout.write("\n")


# ------------------------------------------------------------------ handlers


def cmd_submit(args: argparse.Namespace) -> int:
    with open_db(args) as db:
        sub = queue.submit(db, args.mesh, material=args.material, hoop=args.hoop, priority=args.priority,
                           until=args.until, repair=args.repair, recipe=recipe_from_args(args))
    if args.json:
        _print_json({"job_ids": list(sub.job_ids), "batch_id": sub.batch_id})
    else:
        if sub.batch_id:
            print(f"batch {sub.batch_id}: {len(sub.job_ids)} jobs")
        for job_id in sub.job_ids:
            print(job_id)
    return 0


def cmd_worker(args: argparse.Namespace) -> int:
    from jobs.worker import run_workers

    folder = data_dir(args)
    with open_db(args) as db:  # create and migrate once, before the workers race
        where = db.backend.location
    if not args.quiet:
        print(f"{args.jobs} worker(s) on {where}" + (" (burst)" if args.burst else ""), flush=True)
    return run_workers(folder, args.jobs, burst=args.burst, lease_s=args.lease, poll_s=args.poll, quiet=args.quiet,
                       database=database(args))


def _pct(job: dict[str, Any]) -> str:
    if job["state"] == "computing" and job["progress_stage"]:
        return f"{job['progress_stage']} {100 * (job['progress'] or 0):.0f}%"
    if job["state"] == "failed":
        return f"failed in {job['error_stage'] or '?'}"
    return ""


def cmd_jobs(args: argparse.Namespace) -> int:
    with open_db(args) as db:
        steps.recover(db)  # a machine step whose process died shows as needing attention
        rows = db.jobs(state=args.state, batch_id=args.batch)
    if args.json:
        _print_json([report.job_summary(j) for j in rows])
        return 0
    if not rows:
        print("no jobs")
        return 0
    print(f"{'ID':>5}  {'STATE':<16} {'NAME':<24} {'MATERIAL':<13} {'PRIO':>4}  {'BATCH':<12} NOTE")
    for j in rows:
        print(f"{j['id']:>5}  {j['state']:<16} {j['name'][:24]:<24} {j['material']:<13} {j['priority']:>4}  "
              f"{(j['batch_id'] or '-'):<12} {_pct(j)}")
    return 0


def cmd_job(args: argparse.Namespace) -> int:
    with open_db(args) as db:
        steps.recover(db)
        rep = report.job_report(db, args.id)
    if args.json:
        _print_json(rep)
        return 0
    print(f"job {rep['id']}  {rep['name']}  [{rep['state']}]")
    print(f"  mesh      {rep['mesh_path']}  (sha256 {rep['mesh_sha256'][:16]}…)")
    print(f"  material  {rep['material']}   hoop {rep['hoop']}   priority {rep['priority']}   "
          f"batch {rep['batch_id'] or '-'}")
    print(f"  folder    {rep['folder']}")
    if rep["error_message"]:
        print(f"  error     in stage {rep['error_stage']}: {rep['error_message']}")
    print("steps:")
    for s in rep["steps"]:
        extra = " ".join(x for x in (
            f"attempts {s['attempts']}" if s["attempts"] else "",
            f"by {s['operator']}" if s["operator"] else "",
            f"on {s['device']}" if s["device"] else "",
            s["started_at"] or "", f"- {s['message']}" if s["message"] else "") if x)
        print(f"  {s['name']:<11} {s['state']:<16} {extra}")
        if s["note"]:
            for line in s["note"].splitlines():
                print(f"  {'':<11} note: {line}")
    current = next((s for s in rep["steps"] if s["name"] == rep["step"]), None)
    if current and current["name"] != "compute" and current["state"] in ("started", "needs_attention"):
        name, label = current["name"], "now" if current["state"] == "started" else "needs attention"
    else:
        name, label = rep["next_step"], "next"
    if name:
        instr = next(s for s in rep["steps"] if s["name"] == name)["instructions"]
        print(f"{label}: {name} - {instr.get('title', '')}")
        for item in instr.get("checklist", []):
            print(f"  [ ] {item}")
        for f in instr.get("files", []):
            print(f"  file: {f}")
    print("files:")
    for a in rep["files"]:
        print(f"  {a['stage']:<9} {a['kind']:<10} {a['size']:>9}  {a['path']}")
    print("events:")
    for e in rep["events"]:
        move = f"{e['from_state'] or ''} → {e['to_state']}" if e["to_state"] else ""
        d = e["detail"] or {}
        what = d.get("stage") or d.get("message") or d.get("note") or d.get("reason") or d.get("text") or ""
        print(f"  {e['at']}  {e['kind']:<16} {e['step'] or '':<11} {move:<28} {e['actor']}  {what}".rstrip())
    return 0


def cmd_step(args: argparse.Namespace) -> int:
    operator = _operator(args)
    with open_db(args) as db:
        step = args.step
        if step is None:
            if args.action == "start":
                nxt = steps.next_step(db, args.id)
                if nxt is None:
                    from jobs.errors import TransitionError

                    raise TransitionError(f"Job {args.id} has no step to start now (it is '{db.job(args.id)['state']}').",
                                          f"See: embroform job {args.id}")
                step = nxt.value
            else:
                step = db.job(args.id)["step"]
        if args.action == "start" and args.station:
            from .station_steps import run_on_station

            return run_on_station(db, args.id, step, args.station, operator=operator, quiet=args.quiet)
        if args.action == "start":
            steps.recover(db)
            steps.start_step(db, args.id, step, operator=operator)
        elif args.action == "confirm":
            steps.confirm(db, args.id, step, operator=operator, note=args.note)
        elif args.action == "redo":
            steps.redo(db, args.id, step, operator=operator, note=args.note)
        else:
            if not args.note:
                from jobs.errors import JobError

                raise JobError("A note needs its text.", f"embroform step {args.id} note {step} -m 'TEXT'")
            steps.add_note(db, args.id, step, args.note, operator=operator)
        job = db.job(args.id)
    if not args.quiet:
        print(f"job {args.id}: {args.action} {step} → job is '{job['state']}'")
    return 0


def cmd_cancel(args: argparse.Namespace) -> int:
    with open_db(args) as db:
        for job_id in args.id:
            queue.cancel(db, job_id, reason=args.reason or "", actor=_operator(args))
    return 0


def cmd_materials(args: argparse.Namespace) -> int:
    from jobs.errors import JobError
    from jobs.materials import edit_material

    with open_db(args) as db:
        if args.set:
            key, *pairs = args.set
            changes = {}
            for pair in pairs:
                field, sep, value = pair.partition("=")
                if not sep:
                    raise JobError(f"'{pair}' is not FIELD=VALUE.", "For example: cut.power_pct=40")
                changes[field.strip()] = value.strip()
            edit_material(db, key, changes)
        rows = db.materials()
    if args.json:
        _print_json(rows)
        return 0
    print(f"{'KEY':<13} {'NAME':<28} {'MM':>4} {'G/M2':>5} {'mN·m':>6}  {'CUT':<30} ENGRAVE")
    for m in rows:
        c, e = m["cut"], m["engrave"]
        cut = f"{c['power_pct']:g} %, {c['speed_mm_min']:g} mm/min, {c['passes']}x"
        eng = f"{e['power_pct']:g} %, {e['speed_pct']:g} % speed, {e['frequency_hz']:g} Hz"
        print(f"{m['key']:<13} {m['name'][:28]:<28} {m['thickness_mm']:>4g} {m['weight_g_m2']:>5g} "
              f"{m['bending_rigidity_mN_m']:>6g}  {cut:<30} {eng}")
    return 0


def cmd_retry(args: argparse.Namespace) -> int:
    with open_db(args) as db:
        for job_id in args.id:
            queue.requeue(db, job_id, reason="retry from the command line", actor=_operator(args))
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from jobs.devices import mock_embroidery, mock_laser
    from jobs.simulate import AutoOperator, simulate

    folder = data_dir(args)
    operator = AutoOperator()
    laser = mock_laser(time_scale=args.speed)
    embroidery = mock_embroidery(folder / "machines" / "embroidery-volume", operator, time_scale=args.speed * 4)
    try:
        with JobDB.in_folder(folder, database=database(args)) as db:
            sim = simulate(db, args.mesh, laser=laser, embroidery=embroidery, until=args.until,
                           material=args.material, hoop=args.hoop, operator=operator,
                           log=None if (args.quiet or args.json) else lambda m: print(m, flush=True))
    finally:
        laser.close()
    if args.json:
        _print_json({"job_id": sim.job_id, "state": sim.state, "placeholders": sim.placeholders,
                     "timeline": sim.timeline})
    else:
        print(f"timeline of job {sim.job_id} (seconds since submission):")
        for e in sim.timeline:
            print(f"  {e['t_s']:8.2f}  {e['kind']:<16} {e['step'] or '':<11} {e['to_state'] or '':<16} {e['what']}")
        if sim.placeholders:
            print("placeholder machine files (the pipeline stopped before export): " + ", ".join(sim.placeholders))
        print(f"job {sim.job_id}: {sim.state}")
    return 0 if sim.state == "done" else 1


# ------------------------------------------------------------------ parsers


def register(sub: argparse._SubParsersAction, formatter: type) -> None:
    """Add the job commands to the parser."""
    p = sub.add_parser(
        "submit", formatter_class=formatter, help="queue one or many meshes as jobs",
        description="Queue meshes for the pipeline. Each MESH is a file, a folder (all its mesh files) or a "
        "quoted glob; a folder, a glob or several meshes form a batch with a batch id. Every mesh is "
        "checked first (inside an allowed folder, readable, closed and valid) and every option too: if "
        "anything is refused, nothing is queued. Prints the new job ids, one per line.\n\n"
        "Allowed folders: $EMBROFORM_MESH_ROOTS (separated by ':'), else the current and the home folder.",
    )
    p.add_argument("mesh", nargs="+", metavar="MESH", help="mesh file, folder or quoted glob")
    p.add_argument("--material", default=DEFAULT_MATERIAL, help=f"sheet material ({', '.join(MATERIALS)}; default {DEFAULT_MATERIAL})")
    p.add_argument("--hoop", default=DEFAULT_HOOP, help=f"hoop preset or WxH in mm ({', '.join(HOOPS)}; default {DEFAULT_HOOP})")
    p.add_argument("--priority", type=int, default=0, help="higher runs first (default 0)")
    p.add_argument("--until", choices=_STAGES, default=None, help="last pipeline stage to run (default: all available)")
    p.add_argument("--repair", action="store_true", help="apply the safe mesh repairs")
    add_recipe_args(p)
    p.add_argument("--json", action="store_true", help="print {job_ids, batch_id} as JSON")
    p.set_defaults(func=cmd_submit)

    p = sub.add_parser(
        "worker", formatter_class=formatter, help="run the pipeline for queued jobs",
        description="Run N worker processes that claim queued jobs (highest priority first) and run the "
        "pipeline on them, each under a lease that is renewed while it works. A job whose worker died is "
        "reclaimed once its lease expires. Ctrl-C (or SIGTERM) gives the running jobs back to the queue.",
    )
    p.add_argument("-j", "--jobs", type=int, default=1, metavar="N", help="number of worker processes (default 1)")
    p.add_argument("--burst", action="store_true", help="exit when there is nothing left to claim")
    p.add_argument("--lease", type=float, default=queue.DEFAULT_LEASE_S, metavar="S",
                   help=f"lease in seconds (default {queue.DEFAULT_LEASE_S:g})")
    p.add_argument("--poll", type=float, default=1.0, metavar="S", help="seconds between looks at an empty queue")
    p.set_defaults(func=cmd_worker)

    p = sub.add_parser("jobs", formatter_class=formatter, help="list the jobs",
                       description="List the jobs of the data folder with their state, material, priority and batch.")
    p.add_argument("--state", default=None, help="only jobs in this state")
    p.add_argument("--batch", default=None, help="only jobs of this batch id")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_jobs)

    p = sub.add_parser("job", formatter_class=formatter, help="show one job: steps, instructions, files, events",
                       description="Show one job: its state, every step with attempts, operator and device, the "
                       "next step's instructions with the material's settings, its files and its audit log.")
    p.add_argument("id", type=int, help="job id")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_job)

    p = sub.add_parser(
        "step", formatter_class=formatter, help="start, confirm, redo or annotate a fabrication step",
        description="Walk a job through the physical steps of the paper (5.2): laser_cut, stabiliser, engrave, "
        "embroider, wash. 'start' records the step as started (default: the next one); 'confirm' says it "
        "finished (also for a step needing attention after a crash or a machine fault); 'redo' does a "
        "step again, resetting it and every later step ('redo compute' recomputes the job); 'note' adds "
        "a note. Steps cannot be skipped, and a started step is never sent twice by itself.",
    )
    p.add_argument("id", type=int, help="job id")
    p.add_argument("action", choices=("start", "confirm", "redo", "note"), help="what to do")
    p.add_argument("step", nargs="?", choices=[s.value for s in ALL_STEPS], default=None,
                   help=f"the step ({', '.join(s.value for s in PHYSICAL_STEPS)}; default: next or current)")
    p.add_argument("-m", "--note", default=None, help="note to record with the action")
    p.add_argument("--operator", default=None, help="who does it (default: the login name)")
    p.add_argument("--station", default=None, metavar="NAME",
                   help="with start: run the machine step on this station's machines (laser_cut, engrave: "
                   "stream the job's G-code with progress and ETA, Ctrl-C aborts with the laser off; "
                   "embroider: deliver the design, verified, then answer the machine's waits here)")
    p.set_defaults(func=cmd_step)

    p = sub.add_parser("cancel", formatter_class=formatter, help="cancel jobs",
                       description="Cancel jobs. A worker computing one stops at its next check; a machine "
                       "step running it is aborted. Cancelled jobs stay in the list, with their files.")
    p.add_argument("id", type=int, nargs="+", help="job ids")
    p.add_argument("--reason", default=None, help="why (recorded)")
    p.add_argument("--operator", default=None, help="who cancels (default: the login name)")
    p.set_defaults(func=cmd_cancel)

    p = sub.add_parser(
        "simulate", formatter_class=formatter, help="run one job from submission to done on mock machines",
        description="Submit MESH, compute it, and walk it through every physical step headless: the laser "
        "steps on the GRBL simulator, the embroidery step on a mock machine, the manual steps and the "
        "colour stop confirmed automatically. Prints the job's timeline from its audit log. If the "
        "pipeline stops before export (see --until), clearly named placeholder machine files are sent "
        "instead and the timeline says so. Uses the job database of --data-dir like every job command.",
    )
    p.add_argument("mesh", metavar="MESH", help="mesh file (inside an allowed folder, as for submit)")
    p.add_argument("--until", choices=_STAGES, default=None, help="last pipeline stage (default: all available)")
    p.add_argument("--material", default=DEFAULT_MATERIAL, help=f"sheet material (default {DEFAULT_MATERIAL})")
    p.add_argument("--hoop", default=DEFAULT_HOOP, help=f"hoop (default {DEFAULT_HOOP})")
    p.add_argument("--speed", type=float, default=50.0,
                   help="the mock laser runs this many times faster than real time, the embroidery machine 4x that (default 50)")
    p.add_argument("--json", action="store_true", help="print the result and timeline as JSON")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "materials", formatter_class=formatter, help="list or edit the sheet materials",
        description="List the shop's sheet materials (seeded with the paper's five) with their laser "
        "settings, or edit one: --set KEY FIELD=VALUE... where FIELD is name, thickness_mm, weight_g_m2, "
        "bending_rigidity_mN_m, or cut./engrave. followed by power_pct, speed_mm_min, speed_pct, passes, "
        "frequency_hz. Edits are recorded in the audit log and reach the instructions of jobs computed "
        "afterwards.",
    )
    p.add_argument("--set", nargs="+", metavar="ARG", help="KEY FIELD=VALUE [FIELD=VALUE ...]")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_materials)

    p = sub.add_parser("retry", formatter_class=formatter, help="queue failed jobs again",
                       description="Queue failed (or ready) jobs to be computed again; every step is reset.")
    p.add_argument("id", type=int, nargs="+", help="job ids")
    p.add_argument("--operator", default=None, help="who asks (default: the login name)")
    p.set_defaults(func=cmd_retry)
