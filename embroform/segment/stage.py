"""Piecewise-developable segmentation (paper section 4.1).

The built-in method is a D-Charts-style segmentation (Julius, Kraevoy and
Sheffer 2005) driven by the flattening error itself:

1. Sharp creases (dihedral angle above ``sharp_angle_deg``) bound the first
   charts; regions too small to stand alone join their neighbours by region
   growing. A smooth mesh starts as one chart.
2. Every chart is made a topological disk: separate pieces are separated,
   rings, spheres and charts that touch themselves are split in two.
3. Greedy splitting: every chart is flattened (LSCM, then flip-free ARAP); the
   chart whose flattening is invalid (boundary crossing itself) or adds most
   squared edge error is split in two, trying several splits and keeping the
   best: a two-region Lloyd split with cone fitting (region growing where a
   region prefers faces whose normals lie on its fitted normal cone), and
   cuts through the vertex of largest distortion (a seam through a cone point
   such as a horn tip). Splitting stops when the pooled area-weighted RMS
   edge-length error is at most ``max_rms_edge_error`` or ``max_patches`` is
   reached. New boundaries are smoothed by a mode filter (no staircases or
   one-triangle teeth) unless that would break a part's disk shape.
4. Fairing: jagged boundary chains are replaced by shortest paths between
   their corners where the flattening error allows it.
5. With patches to spare, charts whose largest edge error exceeds
   ``max_edge_ratio * max_rms_edge_error`` are split through their worst
   point.
6. Merging: neighbouring charts are joined best first (least added error)
   while the union flattens within the bounds.
7. Clean-up: chart corners sharper than ``min_angle_deg`` over
   ``corner_window`` of boundary (one- and two-triangle spikes, slits) give
   their faces to the neighbouring chart where the disk shape and the error
   bound allow (:mod:`embroform.segment.smooth`); 3D corners keep theirs.
8. Mending: the corners still sharp on the charts' flattened outlines are
   mended one at a time, each kept only if the charts it touches come out
   less sharp (:meth:`.charts.Segmenter._mend_outlines`).

A mesh with more than ``coarse_above`` faces is segmented this way on a copy
simplified to ``coarse_faces`` faces, and the labels are carried back to the
full mesh (:mod:`.coarse`), so the cost stays bounded whatever the mesh's
size. The result depends only on the mesh, the parameters and ``seed``. The method
is described with measured figures in ``docs/geometry.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import LabelsError, SegmentationError
from ..params import SegmentParams
from ..progress import NEVER, CancelToken, Progress, no_progress
from .grow import DualGraph
from .topology import build_topology, chart_shape


@dataclass(frozen=True)
class Segmentation:
    """Face labels of a piecewise-developable segmentation.

    Attributes
    ----------
    labels : (m,) int64
        Patch index of each mesh face, in ``[0, n_patches)``; every patch is a
        connected topological disk.
    n_patches : int
        Number of patches.
    method : str
        ``"dcharts"`` (built in) or ``"labels-file"`` (imported).
    """

    labels: np.ndarray
    n_patches: int
    method: str


def segment(mesh, params: SegmentParams, seed: int = 0, progress: Progress = no_progress, cancel: CancelToken = NEVER) -> Segmentation:
    """Segment a closed mesh into few piecewise-developable disk patches.

    Parameters
    ----------
    mesh : Mesh
        Welded, closed, outward-oriented mesh.
    params : SegmentParams
    seed : int
        Drives every arbitrary choice; the same seed gives the same labels.
    progress : Progress
        Called as ``progress("segment", fraction, message)``.
    cancel : CancelToken
        Polled inside every loop.

    Returns
    -------
    Segmentation
        ``method == "dcharts"``; every patch a connected topological disk.
    """
    from .charts import Segmenter
    from .coarse import segment_coarse

    topo = build_topology(mesh.vertices, mesh.faces)
    if 0 < params.coarse_above < topo.n_faces:
        labels = segment_coarse(topo, params, seed, progress, cancel)
    else:
        labels = Segmenter(topo, DualGraph(topo), params, seed, progress, cancel).run()
    n = int(labels.max()) + 1
    for r in range(n):
        shape = chart_shape(topo, labels == r)
        if not shape.is_disk:  # an invariant of the method: say so rather than hand it on
            raise SegmentationError(f"Built-in segmentation produced patch {r}, which {shape.defect()}.", "Try another --seed and report the mesh.")
    return Segmentation(labels=labels, n_patches=n, method="dcharts")


def segmentation_from_labels(mesh, labels: np.ndarray) -> Segmentation:
    """Validate imported face labels (EvoDevelop's format) against a mesh.

    Labels may be any non-negative integers; they are renumbered to
    ``0 .. n-1`` in increasing order of the original values.

    Parameters
    ----------
    mesh : Mesh
    labels : (m,) integer array
        One patch label per face, in the mesh's face order.

    Returns
    -------
    Segmentation
        ``method == "labels-file"``.

    Raises
    ------
    LabelsError
        Wrong count, negative or non-integer labels, or a patch that is not
        one connected topological disk (the message names the patch and the
        defect).
    """
    arr = np.asarray(labels)
    m = int(len(mesh.faces))
    if arr.ndim != 1:
        raise LabelsError(f"Face labels must be a flat list of integers, got an array of shape {arr.shape}.", "Give one integer per face.")
    if len(arr) != m:
        raise LabelsError(
            f"The labels give {len(arr)} values but the mesh has {m} faces.",
            "Use the labels file written for this mesh (one integer per face, in the mesh's face order); intake does not reorder faces of a clean mesh.",
        )
    if arr.dtype.kind == "f":
        bad = np.flatnonzero(~np.isfinite(arr) | (arr != np.round(arr)))
        if len(bad):
            raise LabelsError(f"Label of face {int(bad[0])} is {arr[bad[0]]!r}, not an integer.", "Write one integer per face.")
        arr = arr.astype(np.int64)
    elif arr.dtype.kind not in "iu":
        raise LabelsError(f"Face labels must be integers, got values of type {arr.dtype}.", "Write one integer per face.")
    arr = arr.astype(np.int64)
    neg = np.flatnonzero(arr < 0)
    if len(neg):
        raise LabelsError(f"Face {int(neg[0])} has the negative label {int(arr[neg[0]])}; {len(neg)} faces have negative labels.", "Use labels 0, 1, 2, ...")
    values, dense = np.unique(arr, return_inverse=True)
    topo = build_topology(mesh.vertices, mesh.faces)
    for i, value in enumerate(values.tolist()):
        mask = dense == i
        shape = chart_shape(topo, mask)
        if not shape.is_disk:
            raise LabelsError(
                f"Patch {value} ({int(mask.sum())} faces) {shape.defect()}; every patch must be one topological disk.",
                "Split that patch (or join its pieces to neighbours) so that it is one disk, or use the built-in segmentation.",
            )
    return Segmentation(labels=dense.astype(np.int64), n_patches=len(values), method="labels-file")
