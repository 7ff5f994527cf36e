"""Whether a change to the geometry code kept its results: labels and flattened uv, saved and compared.

Runs intake, segmentation and flattening on one mesh at the default
parameters and the given seed, and either saves the patch of every face and
every patch's uv (with its vertices and triangles) to an ``.npz`` file, or
compares them with one saved before. A speed-up of the segmentation or the
flattening should print ``IDENTICAL``; otherwise the first difference is
named (differing labels, or the largest uv difference where the labels agree).
The CPU and wall seconds of the three stages are printed too.

Usage::

    python benchmarks/same_geometry.py save MESH FILE.npz [--seed N] [--subdivide N]
    python benchmarks/same_geometry.py compare MESH FILE.npz [--seed N] [--subdivide N]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def arrays(mesh_path: Path, seed: int, subdivide: int | None) -> tuple[dict[str, np.ndarray], dict]:
    """The labels and per-patch arrays of one run, and its figures."""
    from embroform.flatten import flatten
    from embroform.mesh import load_mesh
    from embroform.params import Params
    from embroform.segment import segment

    params = Params() if subdivide is None else Params().replace(mesh={"subdivide": subdivide})
    c0, t0 = time.process_time(), time.perf_counter()
    mesh = load_mesh(mesh_path, params.mesh)
    seg = segment(mesh, params.segment, seed=seed)
    flat = flatten(mesh, seg, params.flatten)
    figures = {"cpu_s": round(time.process_time() - c0, 2), "wall_s": round(time.perf_counter() - t0, 2), "patches": seg.n_patches, "rms": flat.rms_edge_error}
    out = {"labels": seg.labels}
    for p in flat.patches:
        out[f"uv{p.index}"], out[f"vertices{p.index}"], out[f"triangles{p.index}"] = p.uv, p.vertices, p.triangles
    return out, figures


def difference(saved: dict[str, np.ndarray], now: dict[str, np.ndarray]) -> str:
    """``IDENTICAL``, or the first way ``now`` differs from ``saved``."""
    if set(saved) != set(now):
        return f"DIFFERENT patches: {len(saved)} arrays saved, {len(now)} now"
    if not np.array_equal(saved["labels"], now["labels"]):
        return f"DIFFERENT labels on {int(np.count_nonzero(saved['labels'] != now['labels']))} faces"
    worst = 0.0
    for key in sorted(saved):
        a, b = saved[key], now[key]
        if a.shape != b.shape or (key[0] != "u" and not np.array_equal(a, b)):
            return f"DIFFERENT {key}"
        if key[0] == "u" and not np.array_equal(a, b):
            worst = max(worst, float(np.abs(a - b).max()))
    return "IDENTICAL" if worst == 0.0 else f"labels identical, uv differ by up to {worst:.3g}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("action", choices=("save", "compare"))
    ap.add_argument("mesh", type=Path)
    ap.add_argument("file", type=Path, help=".npz file written by save")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--subdivide", type=int)
    args = ap.parse_args(argv)
    now, figures = arrays(args.mesh, args.seed, args.subdivide)
    if args.action == "save":
        np.savez(args.file, **now)
        status = "saved"
    else:
        with np.load(args.file) as saved:
            status = difference(dict(saved), now)
    print(json.dumps({"mesh": args.mesh.name, **figures, "status": status}))
    return 0 if status in ("saved", "IDENTICAL") else 1


if __name__ == "__main__":
    raise SystemExit(main())
