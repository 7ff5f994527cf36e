"""Boundary clean-up of a segmentation: sharp corners.

Pure functions over face labels. They reassign faces from one chart to a
neighbouring one and check neither the flattening error nor the disk shape,
which the caller (:class:`embroform.segment.charts.Segmenter`) does.

:func:`sharp_corners` moves the faces at the tip of a spike, or at the
bottom of a slit, of a chart's boundary: where the chart's boundary turns
more sharply than a limit within a window of its length, judged on the
geodesic turning or also on the chart's flattened outline;
:func:`sharpness` measures how sharp given charts' corners are.
"""

from __future__ import annotations

import numpy as np

from .topology import Topology


def corner_angles(topo: Topology) -> np.ndarray:
    """(m, 3) float64: the angle of each face at each of its corners, radians."""
    v = topo.vertices[topo.faces]
    out = np.empty((topo.n_faces, 3))
    for k in range(3):
        a = v[:, (k + 1) % 3] - v[:, k]
        b = v[:, (k + 2) % 3] - v[:, k]
        cosang = np.einsum("ij,ij->i", a, b) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
        out[:, k] = np.arccos(np.clip(cosang, -1.0, 1.0))
    return out


def sharp_corners(
    topo: Topology,
    labels: np.ndarray,
    angles: np.ndarray,
    limit: float,
    exempt: np.ndarray,
    window: float,
    flats: dict | None = None,
    widen: bool = False,
    whole_bottom: bool = False,
) -> np.ndarray:
    """Relabelling that removes the chart corners sharper than ``limit``.

    Along each chart's boundary loop, the chart turns by ``pi - a`` at a
    vertex where its face angles sum to ``a`` (the geodesic turning, which
    a near-isometric flattening about keeps). Where a chart's flattening is
    given, the turning of its flattened outline counts too, wherever it is
    the sharper of the two: the flattening opens a slit or narrows a spike
    beyond its 3D angle (a slit's bottom stretches, its sides do not), and
    the outline is what is cut and laced. Where the turning summed over
    ``window`` of boundary length exceeds ``pi - limit``, the loop has a
    spike (a tip sharper than ``limit``): the chart's faces at the tip go to
    the other chart across their edges (:func:`give_away`). Where it falls
    below ``-(pi - limit)``, the loop has a slit: the other charts' faces at
    its bottom go to the chart, or, with ``widen``, the chart's faces there
    that border another chart go to it (the slit's bottom opens to a
    blunter angle; filling it would take the curvature it relieves into the
    chart).

    Parameters
    ----------
    topo : Topology
    labels : (m,) int64
    angles : (m, 3) float64
        :func:`corner_angles`.
    limit : float
        Radians.
    exempt : (n,) bool
        Vertices whose sharp corners stay (3D corners).
    window : float
        Boundary length over which the turning is summed, mesh units
        (0: each vertex alone).
    flats : dict of int to FlatPatch, optional
        Flattenings of charts at true scale; one counts only while its faces
        are the chart's.
    widen : bool
        Open slits instead of filling them.
    whole_bottom : bool
        Fill a slit at its whole bottom, the loop's vertices within half of
        ``window`` of its tip, not at its tip alone (a slit that is sharp
        only over the window, as a notch as wide as a few edges is, keeps
        its sides when only its tip is filled).

    Returns
    -------
    (m,) int64
        New labels (slits are closed before spikes are given away; a face at
        both keeps the slit's choice).
    """
    from ..flatten import run_tips

    n = len(topo.vertices)
    flat_faces = topo.faces.reshape(-1)
    order = np.argsort(flat_faces, kind="stable")
    starts = np.searchsorted(flat_faces[order], np.arange(n + 1))
    spikes = np.zeros(len(labels), dtype=bool)
    out = labels.copy()
    closing = np.zeros(len(labels), dtype=bool)
    for r, loop, total in _loop_turnings(topo, labels, angles, window, flats or {}):
        sign = np.where(np.abs(total) > np.pi - limit, np.sign(total), 0.0)
        for tip in run_tips(sign, np.abs(total)):
            v = int(loop[tip])
            if exempt[v]:
                continue
            at_v = order[starts[v] : starts[v + 1]] // 3
            if sign[tip] > 0:
                spikes[at_v[labels[at_v] == r]] = True
            elif widen:
                own_v = at_v[labels[at_v] == r]
                spikes[own_v[(labels[topo.neighbors[own_v]] != r).any(axis=1)]] = True
            else:
                if whole_bottom:
                    at_v = np.concatenate([order[starts[u] : starts[u + 1]] // 3 for u in _window_vertices(topo, loop, tip, window).tolist()])
                others = at_v[labels[at_v] != r]
                out[others] = r
                closing[others] = True
    given = give_away(topo, labels, spikes & ~closing)
    out[~closing] = given[~closing]
    return out


def _window_vertices(topo: Topology, loop: np.ndarray, tip: int, window: float) -> np.ndarray:
    """The vertices of a boundary ``loop`` within half of ``window`` of arc length (in 3D) of ``loop[tip]``, the tip included."""
    seg = np.linalg.norm(topo.vertices[np.roll(loop, -1)] - topo.vertices[loop], axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    d = np.abs(s - s[tip])
    d = np.minimum(d, seg.sum() - d)
    return loop[d <= 0.5 * window]


def sharpness(
    topo: Topology, labels: np.ndarray, angles: np.ndarray, limit: float, exempt: np.ndarray, window: float, flats: dict, charts,
    count_limit: float | None = None,
) -> tuple[int, float]:
    """How sharp the given charts' corners are, as :func:`sharp_corners` judges them.

    Returns
    -------
    count : int
        Corners sharper than ``count_limit`` (radians; default ``limit``)
        that are not at ``exempt`` vertices.
    excess : float
        The turning beyond ``pi - limit`` summed over the loops' vertices
        that are not ``exempt``, radians.
    """
    from ..flatten import run_tips

    count_limit = limit if count_limit is None else count_limit
    count, excess = 0, 0.0
    for _, loop, total in _loop_turnings(topo, labels, angles, window, flats, charts):
        turn = np.where(exempt[loop], 0.0, np.abs(total))
        deep = np.maximum(turn - (np.pi - count_limit), 0.0)
        count += len(run_tips(np.sign(total) * (deep > 0), deep))
        excess += float(np.maximum(turn - (np.pi - limit), 0.0).sum())
    return count, excess


def _loop_turnings(topo: Topology, labels: np.ndarray, angles: np.ndarray, window: float, flats: dict, charts=None):
    """Yield ``(chart, loop, turning)`` for every disk chart (or those in ``charts``): its boundary loop and the windowed turning there.

    The turning is the geodesic one (``pi`` less the chart's face angles at
    each loop vertex), or the flattened outline's where the chart has a
    current flattening in ``flats`` and that turns more sharply, each summed
    over ``window`` of boundary length (:func:`embroform.flatten.window_sums`).
    """
    from ..flatten import window_sums, windowed_turning
    from .topology import chart_shape

    width = int(labels.max()) + 1
    uniq, inv = np.unique(topo.faces.reshape(-1) * width + np.repeat(labels, 3), return_inverse=True)
    own = np.bincount(inv, weights=angles.reshape(-1))
    for r in np.unique(labels).tolist() if charts is None else sorted(charts):
        mask = labels == r
        flat = flats.get(r)
        current = flat is not None and len(flat.faces) == int(mask.sum()) and bool(mask[flat.faces].all())
        if current:
            loop = flat.vertices[flat.boundary]
        else:
            shape = chart_shape(topo, mask)
            if not shape.is_disk:
                continue
            loop = shape.loops[0]
        turn = np.pi - own[np.searchsorted(uniq, loop * width + r)]
        seg = np.linalg.norm(topo.vertices[np.roll(loop, -1)] - topo.vertices[loop], axis=1)
        total = window_sums(turn, seg, window)
        if current:
            planar = windowed_turning(flat.uv[flat.boundary], window)
            total = np.where(np.abs(planar) > np.abs(total), planar, total)
        yield r, loop, total


def give_away(topo: Topology, labels: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Move each of ``faces`` to the other chart it shares most edge length with.

    Parameters
    ----------
    topo : Topology
    labels : (m,) int64
    faces : (m,) bool

    Returns
    -------
    (m,) int64
        New labels; a face with no edge on another chart keeps its label.
    """
    out = labels.copy()
    fids = np.flatnonzero(faces)
    if len(fids) == 0:
        return out
    nl = labels[topo.neighbors[fids]]
    length = topo.edge_lengths[topo.face_edges[fids]]
    other = nl != labels[fids][:, None]
    best = np.where(other, length, -1.0)
    # the same chart across two edges counts both
    for k in range(3):
        for j in range(3):
            if j != k:
                best[:, k] += np.where(other[:, k] & (nl[:, j] == nl[:, k]), length[:, j], 0.0)
    pick = np.argmax(best, axis=1)
    ok = best[np.arange(len(fids)), pick] > 0
    out[fids[ok]] = nl[np.arange(len(fids)), pick][ok]
    return out
