"""The pipeline runner: stages in order, each result saved, figures collected.

``run_pipeline`` is the one entry point used by ``embroform run``, the job
worker (``jobs``) and the tests. Stage functions themselves are pure; this
module is the only place in ``embroform`` that writes the files of a run
(all through atomic renames, into ``out_dir`` only).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ._runners import RUNNERS as _RUNNERS
from ._runners import RunContext
from .errors import Cancelled, EmbroFormError, InputError
from .params import Params
from .progress import NEVER, CancelToken, Progress, no_progress
from .results import atomic_write_text

STAGES: tuple[str, ...] = (
    "mesh",
    "segment",
    "flatten",
    "graph",
    "layout",
    "points",
    "areas",
    "route",
    "stitches",
    "export",
)
"""All stages in order; ``--until`` takes any of these names."""


@dataclass(frozen=True)
class PipelineResult:
    """What a run produced.

    Attributes
    ----------
    out_dir : Path
    stages_done : tuple of str
        Stages that ran, in order.
    metrics : dict
        The content of ``metrics.json`` (documented in docs/metrics.md).
    files : tuple of Path
        Every file written, ``metrics.json`` last.
    """

    out_dir: Path
    stages_done: tuple[str, ...]
    metrics: dict[str, Any]
    files: tuple[Path, ...] = field(default_factory=tuple)


def available_stages() -> tuple[str, ...]:
    """Stages this build implements (later stages arrive with their issues)."""
    return tuple(s for s in STAGES if s in _RUNNERS)


def run_pipeline(
    mesh_path: str | Path,
    out_dir: str | Path,
    params: Params | None = None,
    *,
    until: str | None = None,
    labels_path: str | Path | None = None,
    repair: bool = False,
    progress: Progress = no_progress,
    cancel: CancelToken = NEVER,
    on_stage_done: Callable[[str, list[Path]], None] | None = None,
) -> PipelineResult:
    """Run the pipeline on a mesh file and write every stage's files.

    Parameters
    ----------
    mesh_path : path
        OBJ/STL/PLY/OFF/GLB file.
    out_dir : path
        Folder for all outputs (created). Existing files of the same names are
        replaced atomically.
    params : Params
    until : str, optional
        Last stage to run (default: the last available).
    labels_path : path, optional
        Face labels (EvoDevelop format) to use instead of the built-in segmentation.
    repair : bool
        Apply the safe mesh repairs (keep the largest body, fill small holes, part sheets touching at a vertex).
    progress, cancel
        Progress callback and cancel token, polled inside every stage.
    on_stage_done : callable, optional
        Called with ``(stage, files_written)`` after each stage (the job
        worker records artifacts with it).

    Raises
    ------
    EmbroFormError
        Any stage's error, with the stage's files written so far kept.
    """
    params = params or Params()
    stages = available_stages()
    last = until or stages[-1]
    if last not in STAGES:
        raise InputError(f"Unknown stage '{last}'.", f"Use one of: {', '.join(STAGES)}.")
    if last not in stages:
        raise InputError(
            f"Stage '{last}' is not available in this version.",
            f"Available stages: {', '.join(stages)}.",
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ctx = RunContext(
        mesh_path=Path(mesh_path),
        out_dir=out,
        params=params,
        labels_path=Path(labels_path) if labels_path else None,
        repair=repair,
        progress=progress,
        cancel=cancel,
    )
    done: list[str] = []
    timings: dict[str, float] = {}
    files: list[Path] = []
    stage = ""
    try:
        for stage in stages[: stages.index(last) + 1]:
            cancel.check()
            progress(stage, 0.0, "starting")
            t0 = time.perf_counter()
            written = _RUNNERS[stage](ctx)
            timings[stage] = round(time.perf_counter() - t0, 4)
            done.append(stage)
            files.extend(written)
            progress(stage, 1.0, "done")
            if on_stage_done:
                on_stage_done(stage, list(written))
    except EmbroFormError as err:
        # the figures of the stages that ran, and why the next one stopped: a failed run
        # leaves a record (and replaces any metrics.json of an earlier run in this folder)
        failure = {"stage": stage, "message": err.message, "hint": err.hint, "cancelled": isinstance(err, Cancelled)}
        _write_metrics(out, ctx.metrics, done, timings, failure)
        raise
    metrics_path, metrics = _write_metrics(out, ctx.metrics, done, timings)
    files.append(metrics_path)
    return PipelineResult(out, tuple(done), metrics, tuple(files))


def _write_metrics(
    out: Path, figures: dict, done: list[str], timings: dict[str, float], failure: dict | None = None
) -> tuple[Path, dict]:
    """Write ``metrics.json`` atomically: the stages' figures, the stages run and their times."""
    metrics = dict(figures)
    metrics["stages"] = list(done)
    metrics["timings_s"] = dict(timings)
    metrics["timings_s"]["total"] = round(sum(timings.values()), 4)
    if failure is not None:
        metrics["failed"] = failure
    path = out / "metrics.json"
    atomic_write_text(path, json.dumps(metrics, indent=2, sort_keys=False) + "\n")
    return path, metrics
