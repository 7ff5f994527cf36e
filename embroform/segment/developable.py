"""Moving a surface slightly toward a piecewise-developable one (``--developable``).

EvoDevelop's idea: a surface a fraction of a percent away from the input may
split into far fewer developable patches. The surface is moved toward the
nearest surface that is developable piece by piece on a provisional
segmentation:

1. The input is segmented with a looser error target,
   ``DevelopableParams.provisional_rms_edge_error`` (the built-in segmenter
   with ``max_rms_edge_error`` raised), so it has fewer pieces than the
   segmentation's error bound allows.
2. Each piece is flattened (LSCM, then ARAP), which gives every face a flat
   triangle; a surface made of those triangles, bent but not stretched, is
   developable piece by piece.
3. The vertices are moved toward such a surface by local/global steps (as in
   ARAP): the *local* step turns each face's flat triangle rigidly onto the
   face as it is now (best rotation, with its face side where the input
   face's was, so a face folded over is asked to unfold); the *global* step solves for the positions ``y`` minimising

       sum_f sum_k w_fk |(y_(k+1) - y_k) - T_fk|^2 / W
         + fidelity_weight * E0 * sum_v m_v |y_v - x_v|^2 / (M r^2)

   with ``T_fk`` the turned flat edge ``k`` of face ``f``, ``w_fk`` the face's
   area over the squared flat edge length (a relative error, as the
   segmentation's RMS edge error weighs it), ``W`` their sum, ``m_v`` a third
   of the area around ``v``, ``M`` their sum, ``x`` the input and ``E0`` the
   first term at the input. It is one sparse linear system (factorised once
   per round); after each solve every vertex's move is clipped to ``r =
   max_displacement * diagonal``.
4. Steps 2-3 are repeated ``rounds`` times (the flattening of the moved
   pieces is closer to developable each time).

Every vertex moves by at most ``r``; a point of a moved face and the point
with the same barycentric coordinates on the input face are at most ``r``
apart, so the two-sided Hausdorff distance between the surfaces is at most
``max_displacement`` of the diagonal; :func:`hausdorff` measures it. The
provisional patches are the segmentation when they flatten within the error
bound (``SegmentParams.max_rms_edge_error``) on the moved surface; otherwise
the stage segments the moved surface as any other.

The cost per local/global step is linear in the mesh (a batched 3x2 SVD per
face and a back-substitution), and the steps are capped by
``work_face_iterations`` / faces, so a mesh of 200 000 faces stays bounded.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import trimesh
from scipy.sparse import coo_matrix, diags
from scipy.sparse.linalg import factorized

from ..params import DevelopableParams, SegmentParams
from ..progress import NEVER, CancelToken, Progress, no_progress
from ..results import freeze
from .topology import Topology, build_topology


@dataclass(frozen=True)
class Developed:
    """A surface moved toward a piecewise-developable one.

    Attributes
    ----------
    vertices : (n, 3) float64
        The moved vertex positions (mesh units); the faces are the input's.
    labels : (m,) int64
        The provisional segmentation the surface was moved toward.
    hausdorff : float
        Measured two-sided Hausdorff distance between the moved and the input
        surfaces, as a fraction of the input's bounding-box diagonal
        (:func:`hausdorff`).
    max_displacement : float
        Largest vertex move, as a fraction of the diagonal: an upper bound of
        the true Hausdorff distance.
    mean_displacement : float
        Area-weighted mean vertex move, as a fraction of the diagonal.
    rms_before, rms_after : float
        Pooled RMS edge error of the provisional patches flattened on the
        input and on the moved surface.
    steps : int
        Local/global steps run.
    flipped_faces : int
        Faces whose normal turned by more than 90 degrees.
    """

    vertices: np.ndarray
    labels: np.ndarray
    hausdorff: float
    max_displacement: float
    mean_displacement: float
    rms_before: float
    rms_after: float
    steps: int
    flipped_faces: int


def develop(
    mesh, params: DevelopableParams, segment_params: SegmentParams, seed: int = 0,
    progress: Progress = no_progress, cancel: CancelToken = NEVER,
) -> Developed:
    """Move a mesh's vertices, each by at most ``params.max_displacement`` of the diagonal, toward developable.

    Parameters
    ----------
    mesh : Mesh
        Welded, closed mesh (its faces are kept).
    params : DevelopableParams
    segment_params : SegmentParams
        The segmentation's parameters; the provisional segmentation uses
        them with ``max_rms_edge_error = params.provisional_rms_edge_error``.
    seed : int
        Seeds the provisional segmentation and the Hausdorff samples.
    progress : Progress
        Called as ``progress("segment", fraction, message)``.
    cancel : CancelToken
        Polled at every step.

    Returns
    -------
    Developed
    """
    from .stage import segment

    x0 = np.asarray(mesh.vertices, np.float64)
    faces = np.asarray(mesh.faces, np.int64)
    diag = float(np.linalg.norm(x0.max(axis=0) - x0.min(axis=0)))
    r = params.max_displacement * diag
    progress("segment", 0.0, "developable: provisional segmentation")
    labels = segment(mesh, replace(segment_params, max_rms_edge_error=params.provisional_rms_edge_error), seed, cancel=cancel).labels
    steps = max(1, min(params.local_steps, params.work_face_iterations // max(1, len(faces) * params.rounds)))
    topo = build_topology(x0, faces)
    mass = np.bincount(faces.ravel(), np.repeat(topo.areas / 3.0, 3), len(x0))
    up = topo.normals
    x, fit, unit, rms_before = x0, None, None, 0.0
    for round_ in range(params.rounds):
        progress("segment", 0.1 + 0.3 * round_ / params.rounds, f"developable: round {round_ + 1}/{params.rounds}")
        flat_edges, rms = _flat_edges(topo, labels, segment_params)
        weight = topo.areas[:, None] / np.maximum(np.einsum("fki,fki->fk", flat_edges, flat_edges), 1e-300)
        weight /= weight.sum()
        if round_ == 0:
            rms_before = rms
            # fidelity weight 1: every vertex moved by r costs as much as the input's misfit
            unit = _gap_energy(x0, faces, _turned(x0, faces, flat_edges, up), weight) / (mass.sum() * r * r) * mass
            fit = params.fidelity_weight * unit
        x = _fit_steps(x0, x, faces, _Fit(flat_edges, weight, up, fit, unit, r), steps, cancel)
        topo = build_topology(x, faces)
    moved = np.linalg.norm(x - x0, axis=1)
    return Developed(
        vertices=freeze(x),
        labels=freeze(labels),
        hausdorff=hausdorff(x0, x, faces, params.hausdorff_samples, seed) / diag,
        max_displacement=float(moved.max()) / diag,
        mean_displacement=float(mass @ moved) / float(mass.sum()) / diag,
        rms_before=rms_before,
        rms_after=_flat_edges(topo, labels, segment_params)[1],
        steps=steps * params.rounds,
        flipped_faces=int((np.einsum("ij,ij->i", _face_cross(x0, faces), _face_cross(x, faces)) < 0).sum()),
    )


@dataclass(frozen=True)
class _Fit:
    """One round's fixed data: flat edges (m, 3, 2), edge weights (m, 3), input normals (m, 3), cap ``r``.

    ``fit`` ((n,)) is each vertex's pull toward the input, raised in place
    (never below ``unit``) where a solve went past the cap; it carries over
    to the next round.
    """

    flat_edges: np.ndarray
    weight: np.ndarray
    up: np.ndarray
    fit: np.ndarray
    unit: np.ndarray
    r: float


def _fit_steps(x0: np.ndarray, x: np.ndarray, faces: np.ndarray, data: _Fit, steps: int, cancel: CancelToken) -> np.ndarray:
    """``steps`` local/global steps from ``x`` ((n, 3)); the positions after them, each within ``r`` of ``x0``."""
    n = len(x0)
    laplacian = _laplacian(faces, data.weight, n)
    solve = factorized((laplacian + diags(data.fit)).tocsc())
    for _ in range(steps):
        cancel.check()
        rhs = _divergence(faces, data.weight, _turned(x, faces, data.flat_edges, data.up), n) + data.fit[:, None] * x0
        y = np.column_stack([solve(rhs[:, k]) for k in range(3)])
        over = np.linalg.norm(y - x0, axis=1) > data.r
        if over.any():
            # a vertex past the cap is held closer from now on, so the surface bends back smoothly
            data.fit[over] = np.maximum(4.0 * data.fit[over], data.unit[over])
            solve = factorized((laplacian + diags(data.fit)).tocsc())
        x = _clip(x0, y, data.r)
    return x


def _flat_edges(topo: Topology, labels: np.ndarray, params: SegmentParams) -> tuple[np.ndarray, float]:
    """Each patch flattened: (m, 3, 2) flat edges ``k -> k+1`` of every face, and the pooled RMS edge error."""
    from ..flatten import flatten_faces, pooled_rms

    flat = np.zeros((topo.n_faces, 3, 2))
    patches = []
    for r in range(int(labels.max()) + 1):
        fids = np.flatnonzero(labels == r)
        patch = flatten_faces(topo, fids, r, params.arap_iterations, params.polish_iterations)
        corners = patch.uv[patch.triangles]  # local triangles keep the mesh's corner order
        flat[fids] = np.roll(corners, -1, axis=1) - corners
        patches.append(patch)
    return flat, pooled_rms(patches)


def _turned(y: np.ndarray, faces: np.ndarray, flat_edges: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(m, 3, 3) the flat edges of every face turned rigidly onto its triangle in ``y``.

    The best rotation (a 3x2 SVD), with the flat triangle's face side toward
    ``up`` ((m, 3), the input's normals): a face that the moved surface has
    folded over is asked to unfold.
    """
    corners = y[faces]
    edges = np.roll(corners, -1, axis=1) - corners
    u, _, vt = np.linalg.svd(np.einsum("fki,fkj->fij", edges, flat_edges), full_matrices=False)
    frame = u @ vt
    mirrored = np.einsum("fi,fi->f", np.cross(frame[:, :, 0], frame[:, :, 1]), up) < 0
    u[mirrored, :, 1] *= -1.0
    return np.einsum("fij,fkj->fki", u @ vt, flat_edges)


def _gap_energy(y: np.ndarray, faces: np.ndarray, target: np.ndarray, weight: np.ndarray) -> float:
    corners = y[faces]
    gap = np.roll(corners, -1, axis=1) - corners - target
    return float(np.einsum("fk,fki,fki->", weight, gap, gap))


def _laplacian(faces: np.ndarray, weight: np.ndarray, n: int):
    """(n, n) sparse: the Hessian / 2 of ``sum w_fk |y_(k+1) - y_k - T|^2`` in each coordinate."""
    i, j, w = faces.ravel(), np.roll(faces, -1, axis=1).ravel(), weight.ravel()
    rows = np.concatenate([i, j, i, j])
    cols = np.concatenate([i, j, j, i])
    return coo_matrix((np.concatenate([w, w, -w, -w]), (rows, cols)), shape=(n, n)).tocsr()


def _divergence(faces: np.ndarray, weight: np.ndarray, target: np.ndarray, n: int) -> np.ndarray:
    """(n, 3): the linear term of that energy, ``sum w T`` into each edge's head and out of its tail."""
    wt = (weight[:, :, None] * target).reshape(-1, 3)
    heads, tails = np.roll(faces, -1, axis=1).ravel(), faces.ravel()
    return np.column_stack([np.bincount(heads, wt[:, k], n) - np.bincount(tails, wt[:, k], n) for k in range(3)])


def _clip(x0: np.ndarray, y: np.ndarray, r: float) -> np.ndarray:
    """``y`` with every vertex's move from ``x0`` shortened to at most ``r``."""
    d = y - x0
    length = np.linalg.norm(d, axis=1)
    return x0 + d * np.minimum(1.0, r / np.maximum(length, 1e-300))[:, None]


def hausdorff(a: np.ndarray, b: np.ndarray, faces: np.ndarray, samples: int, seed: int) -> float:
    """Two-sided Hausdorff distance between two meshes with the same faces (mesh units).

    Each surface is sampled at its vertices and at ``samples`` points drawn
    uniformly by area (``numpy.random.default_rng(seed)``); the distance of
    every sample to the other surface is exact (closest point on a triangle,
    ``trimesh.proximity.closest_point``), and the largest is returned. It is a
    lower bound of the true distance, which is at most the largest vertex move.

    Parameters
    ----------
    a, b : (n, 3) float
        Vertex positions of the two surfaces.
    faces : (m, 3) int
    samples : int
    seed : int
    """
    rng = np.random.default_rng(seed)
    worst = 0.0
    for src, dst in ((a, b), (b, a)):
        points = np.concatenate([src, _surface_samples(src, faces, samples, rng)])
        _, dist, _ = trimesh.proximity.closest_point(trimesh.Trimesh(dst, faces, process=False), points)
        worst = max(worst, float(dist.max()))
    return worst


def _face_cross(v: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m, 3) cross product of each face's edges: twice its area along its normal."""
    tri = v[faces]
    return np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])


def _surface_samples(v: np.ndarray, faces: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """(count, 3) points drawn uniformly by area on the surface."""
    tri = v[faces]
    area = np.linalg.norm(_face_cross(v, faces), axis=1)
    face = np.minimum(np.searchsorted(np.cumsum(area), rng.random(count) * area.sum()), len(faces) - 1)
    s, t = rng.random(count), rng.random(count)
    fold = s + t > 1.0
    s[fold], t[fold] = 1.0 - s[fold], 1.0 - t[fold]
    p = tri[face]
    return p[:, 0] + s[:, None] * (p[:, 1] - p[:, 0]) + t[:, None] * (p[:, 2] - p[:, 0])
