"""The built-in segmentation's working state (see :mod:`embroform.segment`)."""

from __future__ import annotations

import numpy as np

from ..errors import SegmentationError
from ..flatten import FlatPatch, flatten_faces
from ..params import SegmentParams
from ..progress import CancelToken, Progress
from .flatcache import FlatCache
from .grow import (
    DualGraph,
    cone_factors,
    distances_from,
    farthest,
    grow,
    mode_filter,
    reconnect,
    shortest_path,
    smooth_boundaries,
)
from .smooth import corner_angles, sharp_corners, sharpness
from .topology import (
    Topology,
    boundary_chains,
    chart_shape,
    corner_vertices,
    face_components,
    sharp_edges,
)

_INVALID = 1e30
_INVALID_RMS = 0.1
_COARSE_REGION = 0.04
_FAIR_GAIN = 0.03
_MERGE_MARGIN = 0.98
MEND_PASSES = 4
"""Passes of :meth:`Segmenter._mend_outlines` per ``clean_passes``."""


class Segmenter:
    """Greedy, flattening-driven splitting of charts into developable disks.

    Parameters
    ----------
    topo : Topology
    graph : DualGraph
    params : SegmentParams
    seed : int
    progress : Progress
    cancel : CancelToken
    copy : bool
        ``topo`` is a simplified copy whose labels are carried back to the
        full mesh (:mod:`.coarse`), so its outlines are not the ones cut:
        :meth:`_mend` judges them as the clean-up does.
    """

    def __init__(
        self, topo: Topology, graph: DualGraph, params: SegmentParams, seed: int, progress: Progress, cancel: CancelToken, copy: bool = False
    ) -> None:
        self.topo = topo
        self.copy = copy
        self.graph = graph
        self.params = params
        self.rng = np.random.default_rng(seed)
        self.progress = progress
        self.cancel = cancel
        self.total_area = float(topo.areas.sum())
        self.labels = np.zeros(topo.n_faces, dtype=np.int64)
        self.flats: dict[int, FlatPatch] = {}
        self.stuck: set[int] = set()
        self.next_label = 1
        # no fall-backs: a chart whose boundary crosses itself is split, not
        # flattened worse
        self._flat_cache = FlatCache(topo, (params.arap_iterations, params.polish_iterations, False))
        f = topo.faces
        order = np.argsort(f.reshape(-1), kind="stable")
        self._vf_order = order // 3
        self._vf_start = np.searchsorted(f.reshape(-1)[order], np.arange(len(topo.vertices) + 1))

    # ------------------------------------------------------------ driver

    def run(self) -> np.ndarray:
        """Segment; returns labels (m,) int64 numbered 0 .. n-1."""
        self.progress("segment", 0.0, "creases")
        self._initial()
        self.progress("segment", 0.05, "disks")
        self._make_disks()
        self.progress("segment", 0.15, "flattening charts")
        for r in self._live():
            self._flatten(r)
        self._split_to_target()
        if self.params.fair_rings > 0:
            self.progress("segment", 0.9, "fairing boundaries")
            self._fair()
            self._split_to_target()  # fairing may have nudged the error past the target
        self._lower_max_error()
        if self.params.merge:
            self.progress("segment", 0.96, "merging")
            self._merge()
        if self.params.clean_passes > 0:
            self.progress("segment", 0.98, "removing sharp corners")
            self._clean()
            if self.params.fair_rings > 0:
                self._fair()  # straightens what the clean-up left, then the clean-up takes what that made sharp
                if self.params.merge:
                    self._merge()
                self._clean()
                self._split_to_target()
            self._mend_outlines()
        self.progress("segment", 1.0, f"done: {len(self._live())} charts, RMS {self._pooled_rms():.4f}")
        return self._compact()

    def _split_to_target(self) -> None:
        """Split the worst chart until the RMS target or the patch limit is reached.

        Charts with an invalid flattening are split first, even past the limit.
        """
        target = self.params.max_rms_edge_error
        while True:
            self.cancel.check()
            live = self._live()
            invalid = [r for r in live if self._badness(r) >= _INVALID and r not in self.stuck]
            rms = self._pooled_rms()
            if not invalid and (rms <= target or len(live) >= self.params.max_patches):
                return
            cand = invalid or [r for r in live if r not in self.stuck]
            if not cand:
                return
            worst = max(cand, key=lambda r: (self._badness(r), -r))
            self.progress("segment", min(0.9, 0.15 + 0.75 * len(live) / max(self.params.max_patches, 1)), f"{len(live)} charts, RMS {rms:.4f}")
            if not self._split_best(worst):
                self.stuck.add(worst)

    def _lower_max_error(self) -> None:
        """With patches to spare, split charts whose largest edge error is above the limit."""
        limit = self.params.max_edge_ratio * self.params.max_rms_edge_error
        if limit <= 0:
            return
        tried: set[int] = set()
        while len(self._live()) < self.params.max_patches:
            self.cancel.check()
            cand = [r for r in self._live() if r not in tried and self.flats[r].max_edge_error > limit]
            if not cand:
                return
            worst = max(cand, key=lambda r: (self.flats[r].max_edge_error, -r))
            self.progress("segment", 0.97, f"lowering the largest edge error ({self.flats[worst].max_edge_error:.2f})")
            if not self._split_best(worst, by_max=True):
                tried.add(worst)

    def _merge(self) -> None:
        """Join neighbouring charts while the result stays within the targets.

        Best first: of all neighbouring pairs whose union passes the tests
        below, the one that adds least squared edge error is joined, until
        none passes (unions are flattened once and kept while both charts
        stay as they are). A pair passes if its common boundary is not mostly
        a sharp crease, the union is a disk with a valid flattening, its
        largest edge error stays within the limit of :meth:`_lower_max_error`
        (or the pair's own), and the pooled RMS stays at most
        ``_MERGE_MARGIN`` times the target.
        """
        topo = self.topo
        sharp = sharp_edges(topo, self.params.sharp_angle_deg)
        limit = self.params.max_edge_ratio * self.params.max_rms_edge_error
        budget = (_MERGE_MARGIN * self.params.max_rms_edge_error) ** 2 * self.total_area
        unions: dict[tuple[int, int, int, int], FlatPatch | None] = {}
        while True:
            self.cancel.check()
            total = sum(self._score(f) for f in self.flats.values())
            best = None
            for a, b in sorted({p for p, _ in boundary_chains(topo, self.labels)}):
                key = (a, b, len(self.flats[a].faces), len(self.flats[b].faces))
                if key not in unions:
                    unions[key] = self._union(a, b, sharp, limit)
                joined = unions[key]
                if joined is None:
                    continue
                added = self._score(joined) - self._score(self.flats[a]) - self._score(self.flats[b])
                if total + added <= budget and (best is None or added < best[0]):
                    best = (added, a, b, joined)
            if best is None:
                return
            _, a, b, joined = best
            self.labels[self.labels == b] = a
            self.flats[a] = joined
            del self.flats[b]

    def _union(self, a: int, b: int, sharp: np.ndarray, limit: float) -> FlatPatch | None:
        """Flattening of charts ``a`` and ``b`` joined, or None if the union fails a test of :meth:`_merge`."""
        topo = self.topo
        ef = topo.edge_faces
        la, lb = self.labels[ef[:, 0]], self.labels[ef[:, 1]]
        shared = ((la == a) & (lb == b)) | ((la == b) & (lb == a))
        if sharp[shared].mean() > 0.5:
            return None  # keep seams on creases
        union = (self.labels == a) | (self.labels == b)
        shape = chart_shape(topo, union)
        if not shape.is_disk:
            return None
        joined = self._flat_cache.flatten(np.flatnonzero(union), a, shape)
        if joined.flipped or not joined.boundary_simple:
            return None
        if joined.max_edge_error > max(limit, self.flats[a].max_edge_error, self.flats[b].max_edge_error):
            return None
        return joined

    # ------------------------------------------------------------ clean-up

    def _clean(self) -> None:
        """Remove chart corners sharper than ``min_angle_deg`` (spikes and slits).

        Sharpness is measured over ``corner_window`` of boundary length
        (:func:`~embroform.segment.smooth.sharp_corners`); 3D corners keep
        theirs. Each pass is adopted as far as :meth:`_adopt` allows, for
        ``clean_passes`` passes or until nothing changes. The pooled RMS may
        grow up to ``max_rms_edge_error``, or, where that is already passed
        (the patch limit stopped the splitting), the squared error by
        ``fair_tolerance`` over the whole clean-up.
        """
        judge = self._corner_judge()
        start = sum(self._score(f) for f in self.flats.values())
        target = self.params.max_rms_edge_error**2 * self.total_area
        budget = target if start <= target else start * (1.0 + self.params.fair_tolerance)
        for _ in range(self.params.clean_passes):
            self.cancel.check()
            if not self._adopt(sharp_corners(self.topo, self.labels, *judge), budget):
                return

    def _corner_judge(self) -> tuple[np.ndarray, float, np.ndarray, float]:
        """``(angles, limit, exempt, window)``: how :func:`~.smooth.sharp_corners` judges this mesh's corners."""
        return (
            corner_angles(self.topo),
            np.radians(self.params.min_angle_deg),
            corner_vertices(self.topo, self.params.sharp_angle_deg),
            self.params.corner_window * np.sqrt(self.total_area),
        )

    def _mend_outlines(self) -> None:
        """Remove the sharp corners that the charts' flattened outlines still have, one corner at a time.

        As :meth:`_clean`, but judged on the flattened outline too (where a
        slit flattens sharper than its 3D angle), each corner adopted on its
        own (:meth:`_adopt`), corners whose mending lowers the error first,
        and passes that alternate between filling slits (at their whole
        bottom) and opening them.
        The error bound is the target for the flattening the flatten stage
        makes (finer than the segmentation's own), so the squared error may
        grow to the target times the ratio of the two.
        """
        judge = self._corner_judge()
        start = sum(self._score(f) for f in self.flats.values())
        budget = self.params.max_rms_edge_error**2 * self.total_area * start / max(self._final_score(), 1e-300)
        idle = 0
        refused: dict[tuple, tuple] = {}  # a move refused while its charts stay as they were is not tried again
        for k in range(MEND_PASSES * self.params.clean_passes):
            self.cancel.check()
            new = sharp_corners(self.topo, self.labels, *judge, self.flats, widen=bool(k % 2), whole_bottom=True)
            kept = False
            for cap in (None, budget):
                if cap is not None and cap <= sum(self._score(f) for f in self.flats.values()):
                    break  # no room for error to grow: the first sweep took all there is
                for faces in self._moves(new):
                    key = (faces.tobytes(), new[faces].tobytes(), cap is None)
                    charts = sorted(set(self.labels[faces].tolist()) | set(new[faces].tolist()))
                    sizes = tuple(len(self.flats[c].faces) for c in charts)
                    if refused.get(key) == sizes:
                        continue
                    if self._mend(faces, new[faces], cap, judge):
                        kept = True
                    else:
                        refused[key] = sizes
            idle = 0 if kept else idle + 1
            if idle == 2:  # neither filling nor opening mends anything more
                return

    def _mend(self, faces: np.ndarray, to: np.ndarray, cap: float | None, judge: tuple) -> bool:
        """Move ``faces`` to charts ``to`` if :meth:`_adopt` takes it and the charts it touches get less sharp.

        Less sharp: fewer corners sharper than the angle the outline figures
        count (``FlattenParams.spike_angle_deg``), or as many and less
        turning beyond the limit, summed (a move may leave two corners
        within that angle where there was one sharper). The move holds the
        moves of corners that share a vertex, so where it pinches a chart
        only the part that does goes back. On a simplified copy (``copy``)
        corners count at the limit itself and a pinching move goes back
        whole, as in the clean-up: the outlines cut are those of the full
        mesh, where the mode filter of the carried labels smooths away the
        copy's fine outline, and the charts such mending leaves on the copy
        flatten past the target there (spot subdivided twice: 22 patches
        instead of 19, each further split flattening large charts). ``cap`` is the error budget
        (None: the error may not grow); ``judge`` is :meth:`_corner_judge`.
        """
        from ..params import FlattenParams

        spike = judge[1] if self.copy else np.radians(FlattenParams().spike_angle_deg)
        charts = set(self.labels[faces].tolist()) | set(to.tolist())
        old_labels, old_flats = self.labels, {c: self.flats[c] for c in charts}
        before = sharpness(self.topo, old_labels, *judge, self.flats, charts, spike)
        trial = old_labels.copy()
        trial[faces] = to
        now = sum(self._score(f) for f in self.flats.values())
        if not self._adopt(trial, now if cap is None else max(now, cap), by_parts=not self.copy):
            return False
        if sharpness(self.topo, self.labels, *judge, self.flats, charts, spike) < before:
            return True
        self.labels = old_labels
        self.flats.update(old_flats)
        return False

    def _final_score(self) -> float:
        """Pooled squared error (area times RMS squared) of the charts flattened as the flatten stage does."""
        from ..params import FlattenParams

        fp = FlattenParams()
        return sum(self._score(flatten_faces(self.topo, f.faces, r, fp.arap_iterations, fp.polish_iterations)) for r, f in self.flats.items())

    def _moves(self, new: np.ndarray) -> list[np.ndarray]:
        """The changes of the relabelling ``new``, one per sharp corner: groups of changed faces that share vertices."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        moved = np.flatnonzero(new != self.labels)
        if len(moved) == 0:
            return []
        incidence = coo_matrix((np.ones(3 * len(moved)), (np.repeat(np.arange(len(moved)), 3), self.topo.faces[moved].reshape(-1))))
        n, group = connected_components(incidence @ incidence.T, directed=False)
        return [moved[group == g] for g in range(n)]

    def _adopt(self, new: np.ndarray, budget: float, by_parts: bool = False) -> bool:
        """Take as much of the relabelling ``new`` as keeps every chart a disk within the error bound.

        Changes that keep a chart from being a disk are undone first
        (:meth:`_undo_breaking`). Then, while a changed chart's flattening
        is invalid, its largest edge error passes the larger of the limit of
        :meth:`_lower_max_error` and its old one, or the pooled squared error
        passes ``budget``, the changes of the chart whose error grew most are
        undone.

        Parameters
        ----------
        new : (m,) int64
        budget : float
            Largest pooled squared error (area times RMS squared).
        by_parts : bool
            Passed to :meth:`_undo_breaking`.

        Returns
        -------
        bool
            Whether any change was kept.
        """
        topo = self.topo
        old = self.labels
        new = new.copy()
        limit = self.params.max_edge_ratio * self.params.max_rms_edge_error
        flats: dict[int, FlatPatch] = {}
        for _ in range(len(self.flats) + 1):
            self.cancel.check()
            moved = new != old
            charts = sorted(set(old[moved].tolist()) | set(new[moved].tolist()))
            shapes = {c: chart_shape(topo, new == c) for c in charts if np.any(new == c)}
            broken = [c for c in charts if c not in shapes or not shapes[c].is_disk]
            if broken:
                self._undo_breaking(old, new, broken[0], by_parts)
                continue
            if not charts:
                return False
            for c in charts:
                if c not in flats or not np.array_equal(flats[c].faces, np.flatnonzero(new == c)):
                    flats[c] = self._flat_cache.flatten(np.flatnonzero(new == c), c, shapes[c])
            growth = {}
            for c in charts:
                f = flats[c]
                bad = f.flipped or not f.boundary_simple or f.max_edge_error > max(limit, self.flats[c].max_edge_error)
                growth[c] = np.inf if bad else self._score(f) - self._score(self.flats[c])
            total = sum(self._score(f) for f in self.flats.values()) + sum(self._score(flats[c]) - self._score(self.flats[c]) for c in charts)
            worst = max(charts, key=lambda c: (growth[c], -c))
            if growth[worst] < np.inf and total <= budget:
                self.labels = new
                for c in charts:
                    self.flats[c] = flats[c]
                return True
            undo = moved & ((old == worst) | (new == worst))
            new[undo] = old[undo]
        return False

    def _undo_breaking(self, old: np.ndarray, new: np.ndarray, c: int, by_parts: bool = False) -> None:
        """Undo (in place in ``new``) moves that keep chart ``c`` from being a disk.

        What left the chart is undone first (with ``by_parts``, the first
        edge-connected part of it whose undoing alone makes the chart a
        disk, else all of it); otherwise the first face that entered it and
        whose undoing alone makes it a disk, else everything that entered it.
        """
        moved = new != old
        leaving = moved & (old == c)
        if leaving.any():
            if by_parts:
                parts = face_components(self.topo, leaving)
                for part in range(int(parts.max()) + 1):
                    undo = parts == part
                    moved_to = new[undo]
                    new[undo] = old[undo]
                    if chart_shape(self.topo, new == c).is_disk:
                        return
                    new[undo] = moved_to
            new[leaving] = old[leaving]
            return
        entering = np.flatnonzero(moved & (new == c))
        for f in entering.tolist():
            new[f] = old[f]
            if chart_shape(self.topo, new == c).is_disk:
                return
            new[f] = c
        new[entering] = old[entering]

    def _live(self) -> list[int]:
        return np.unique(self.labels).tolist()

    def _compact(self) -> np.ndarray:
        # number patches by their first face so the order is stable
        _, first = np.unique(self.labels, return_index=True)
        order = np.argsort(first)
        remap = np.empty(self.labels.max() + 1, dtype=np.int64)
        uniq = np.unique(self.labels)
        remap[uniq[order]] = np.arange(len(uniq))
        return remap[self.labels]

    def _new_label(self) -> int:
        lab = self.next_label
        self.next_label += 1
        return lab

    # ------------------------------------------------------------ quality

    def _flatten(self, r: int) -> FlatPatch:
        fids = np.flatnonzero(self.labels == r)
        flat = self._flat_cache.flatten(fids, r)
        self.flats[r] = flat
        return flat

    def _badness(self, r: int) -> float:
        flat = self.flats[r]
        if flat.flipped or not flat.boundary_simple:
            return _INVALID + flat.area
        return flat.area * flat.rms_edge_error**2

    def _score(self, flat: FlatPatch) -> float:
        """Squared error contribution, with an invalid chart counted as badly distorted."""
        err = flat.rms_edge_error**2
        if flat.flipped or not flat.boundary_simple:
            err = max(err, _INVALID_RMS**2)
        return flat.area * err

    def _pooled_rms(self) -> float:
        total = sum(f.area for f in self.flats.values())
        return float(np.sqrt(sum(f.area * f.rms_edge_error**2 for f in self.flats.values()) / total))

    # ------------------------------------------------------------ fairing

    def _fair(self) -> None:
        """Straighten every open boundary chain between two charts.

        Each chain is replaced by the shortest edge path between its two end
        corners through the interior of the two charts, within
        ``fair_rings`` face rings of the old chain, and the two charts are
        re-cut along it; failing that, their common boundary is mode-filtered
        (corners fixed). A re-cut is kept only if both charts stay disks with
        valid flattenings and their squared error grows by at most
        ``fair_tolerance`` (relative).
        """
        topo = self.topo
        nv = len(topo.vertices)
        keys = topo.edges[:, 0] * nv + topo.edges[:, 1]
        for pair, chain in boundary_chains(topo, self.labels):
            self.cancel.check()
            a, b = pair
            if chain[0] == chain[-1] or len(chain) < 4:
                continue
            if not (np.any(self.labels == a) and np.any(self.labels == b)):
                continue
            for new in (self._fair_chain(a, b, chain, keys), self._mode_pair(a, b)):
                if new is not None and self._try_recut(a, b, new):
                    break

    def _mode_pair(self, a: int, b: int) -> np.ndarray | None:
        """Labels with the boundary between charts ``a`` and ``b`` mode-filtered.

        Faces touching a third chart stay, so corners do not move.
        """
        if self.params.smooth_passes <= 0:
            return None
        topo = self.topo
        union = (self.labels == a) | (self.labels == b)
        outside = np.zeros(len(topo.vertices), dtype=bool)
        outside[topo.faces[~union].reshape(-1)] = True
        movable = union & ~outside[topo.faces].any(axis=1)
        new = mode_filter(self.graph, self.labels, movable, a, b, self.params.smooth_passes)
        new = smooth_boundaries(topo, new, movable)
        return None if np.array_equal(new, self.labels) else new

    def _try_recut(self, a: int, b: int, new: np.ndarray) -> bool:
        """Adopt ``new`` labels for charts ``a`` and ``b`` if both stay good disks."""
        topo = self.topo
        pa, pb = new == a, new == b
        if not (pa.any() and pb.any()):
            return False
        sa = chart_shape(topo, pa)
        sb = chart_shape(topo, pb) if sa.is_disk else None
        if not (sa.is_disk and sb.is_disk):
            return False
        if min(pa.sum(), pb.sum()) < min(self.params.min_patch_faces, len(self.flats[a].faces), len(self.flats[b].faces)):
            return False
        fa = self._flat_cache.flatten(np.flatnonzero(pa), a, sa)
        fb = self._flat_cache.flatten(np.flatnonzero(pb), b, sb)
        if fa.flipped or fb.flipped or not (fa.boundary_simple and fb.boundary_simple):
            return False
        old = self._score(self.flats[a]) + self._score(self.flats[b])
        if self._score(fa) + self._score(fb) > old * (1.0 + self.params.fair_tolerance):
            return False
        self.labels = new
        self.flats[a], self.flats[b] = fa, fb
        return True

    def _fair_chain(self, a: int, b: int, chain: np.ndarray, keys: np.ndarray, labels: np.ndarray | None = None) -> np.ndarray | None:
        """Labels with the chain between charts ``a`` and ``b`` replaced by a shortest path."""
        labels = self.labels if labels is None else labels
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components, dijkstra

        topo = self.topo
        nv = len(topo.vertices)
        union = (labels == a) | (labels == b)
        outside = np.zeros(nv, dtype=bool)
        outside[topo.faces[~union].reshape(-1)] = True
        # corridor: faces of the union within fair_rings rings of the chain
        near = np.zeros(topo.n_faces, dtype=bool)
        on_chain = np.zeros(nv, dtype=bool)
        on_chain[chain] = True
        near[union & on_chain[topo.faces].any(axis=1)] = True
        for _ in range(self.params.fair_rings - 1):
            near = near | (union & near[topo.neighbors].any(axis=1))
        u, v = int(chain[0]), int(chain[-1])
        ok_vertex = ~outside
        ok_vertex[[u, v]] = True
        fe = topo.face_edges[near].reshape(-1)
        fe = np.unique(fe)
        ends = topo.edges[fe]
        inside = union[topo.edge_faces[fe]].all(axis=1) & ok_vertex[ends].all(axis=1)
        fe, ends = fe[inside], ends[inside]
        if len(fe) == 0:
            return None
        w = topo.edge_lengths[fe]
        graph = coo_matrix((np.r_[w, w], (np.r_[ends[:, 0], ends[:, 1]], np.r_[ends[:, 1], ends[:, 0]])), shape=(nv, nv)).tocsr()
        dist, pred = dijkstra(graph, indices=u, return_predecessors=True)
        if not np.isfinite(dist[v]):
            return None
        path = [v]
        while path[-1] != u:
            path.append(int(pred[path[-1]]))
        path = path[::-1]
        old_len = float(np.linalg.norm(np.diff(topo.vertices[chain], axis=0), axis=1).sum())
        if dist[v] >= old_len * (1.0 - _FAIR_GAIN):
            return None  # already nearly straight: not worth a re-cut
        pv = np.asarray(path, dtype=np.int64)
        pk = np.minimum(pv[:-1], pv[1:]) * nv + np.maximum(pv[:-1], pv[1:])
        cut = np.zeros(len(keys), dtype=bool)
        cut[np.searchsorted(keys, pk)] = True
        ef = topo.edge_faces
        keep = union[ef[:, 0]] & union[ef[:, 1]] & ~cut
        m = topo.n_faces
        _, comp = connected_components(coo_matrix((np.ones(int(keep.sum())), (ef[keep, 0], ef[keep, 1])), shape=(m, m)), directed=False)
        ids = np.unique(comp[union])
        if len(ids) != 2:
            return None
        new = labels.copy()
        areas = topo.areas
        got = []
        for cid in ids:
            part = union & (comp == cid)
            in_a = float(areas[part & (labels == a)].sum())
            in_b = float(areas[part & (labels == b)].sum())
            lab = a if in_a >= in_b else b
            new[part] = lab
            got.append(lab)
        if got[0] == got[1]:
            return None
        return new

    # ------------------------------------------------------------ first charts

    def _initial(self) -> None:
        topo, graph = self.topo, self.graph
        ef = topo.edge_faces
        smooth = ~sharp_edges(topo, self.params.sharp_angle_deg)
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        m = topo.n_faces
        a, b = ef[smooth, 0], ef[smooth, 1]
        _, comp = connected_components(coo_matrix((np.ones(len(a)), (a, b)), shape=(m, m)), directed=False)
        area = np.bincount(comp, weights=topo.areas)
        count = np.bincount(comp)
        # a crease region stands alone if it is big, or has few faces but a large area (a box side)
        big = np.flatnonzero((area >= self.params.min_patch_area * self.total_area) & ((count >= self.params.min_patch_faces) | (area >= _COARSE_REGION * self.total_area)))
        if len(big) <= 1:
            self.labels[:] = 0
            self.next_label = 1
            return
        remap = np.full(len(area), -1, dtype=np.int64)
        remap[big] = np.arange(len(big))
        lab = remap[comp]
        free = lab < 0
        if np.any(free):
            nb = topo.neighbors
            seeds = [(int(f), int(lab[f])) for f in np.flatnonzero(~free & free[nb].any(axis=1))]
            allowed = free.copy()
            allowed[[f for f, _ in seeds]] = True
            owner = grow(graph, allowed, seeds)
            lab[owner >= 0] = owner[owner >= 0]
        self.labels = lab
        self.next_label = int(lab.max()) + 1

    # ------------------------------------------------------------ disks

    def _make_disks(self) -> None:
        for _ in range(20 * self.params.max_patches):
            self.cancel.check()
            changed = False
            for r in self._live():
                mask = self.labels == r
                shape = chart_shape(self.topo, mask)
                if shape.is_disk:
                    continue
                changed = True
                if shape.components > 1:
                    self._separate(r, mask)
                elif not self._split_topology(r):
                    raise SegmentationError(f"Chart {r} ({int(mask.sum())} faces) {shape.defect()} and could not be split into disks.", "Try another --seed or report the mesh.")
                break
            if not changed:
                return
        raise SegmentationError("Could not make every chart a topological disk.", "Try another --seed or report the mesh.")

    def _separate(self, r: int, mask: np.ndarray) -> None:
        comp = face_components(self.topo, mask)
        sizes = np.bincount(comp[mask])
        keep = int(np.argmax(sizes))
        for c in range(len(sizes)):
            if c == keep:
                continue
            part = comp == c
            if sizes[c] < self.params.min_patch_faces:
                nbl = self.labels[self.topo.neighbors[part]]
                nbl = nbl[nbl != r]
                if len(nbl):
                    self.labels[part] = int(np.bincount(nbl).argmax())
                    continue
            self.labels[part] = self._new_label()

    def _split_topology(self, r: int) -> bool:
        """Split a non-disk chart, preferring a split into two disks."""
        best = None
        for new in self._candidates(r, with_cuts=False):
            a = chart_shape(self.topo, new == r)
            b = chart_shape(self.topo, new == self.next_label)
            score = (a.is_disk + b.is_disk, -abs(int((new == r).sum()) - int((new == self.next_label).sum())))
            if best is None or score > best[0]:
                best = (score, new)
        if best is None:
            return False
        self.labels = best[1]
        self._new_label()
        return True

    # ------------------------------------------------------------ splits

    def _split_best(self, r: int, by_max: bool = False) -> bool:
        """Split chart ``r`` by the candidate with least resulting error.

        With ``by_max`` a candidate must lower the chart's largest edge error
        by a tenth without raising its squared error; the lowest maximum wins.
        """
        lab_new = self.next_label
        current = self._score(self.flats[r])
        current_max = self.flats[r].max_edge_error
        # a chart whose flattening is invalid may be split below the size limit
        min_faces = self.params.min_patch_faces if self._badness(r) < _INVALID else 1
        best = None
        seen: set[bytes] = set()
        for new in self._candidates(r, with_cuts=True):
            self.cancel.check()
            pa, pb = new == r, new == lab_new
            key = np.packbits(pa).tobytes()
            if key in seen:
                continue
            seen.add(key)
            if min(pa.sum(), pb.sum()) < min_faces:
                continue
            sa = chart_shape(self.topo, pa)
            sb = chart_shape(self.topo, pb) if sa.is_disk else None
            if not (sa.is_disk and sb.is_disk):
                continue
            bound = current if best is None or by_max else min(current, best[0])
            big, small = ((pa, sa), (pb, sb)) if pa.sum() >= pb.sum() else ((pb, sb), (pa, sa))
            f_big = self._flat_cache.flatten(np.flatnonzero(big[0]), r if big[0] is pa else lab_new, big[1])
            if self._score(f_big) >= bound:
                continue  # the larger part alone is already no better
            f_small = self._flat_cache.flatten(np.flatnonzero(small[0]), r if small[0] is pa else lab_new, small[1])
            fa, fb = (f_big, f_small) if big[0] is pa else (f_small, f_big)
            score = self._score(fa) + self._score(fb)
            if by_max:
                worst_max = max(fa.max_edge_error, fb.max_edge_error)
                valid = not (fa.flipped or fb.flipped) and fa.boundary_simple and fb.boundary_simple
                if valid and score < bound and worst_max < 0.9 * current_max and (best is None or worst_max < best[0]):
                    best = (worst_max, new, fa, fb)
            elif score < bound:
                best = (score, new, fa, fb)
        if best is None:
            return False
        self.labels = best[1]
        self._new_label()
        self.flats[r] = best[2]
        self.flats[lab_new] = best[3]
        return True

    def _candidates(self, r: int, with_cuts: bool):
        """Yield label arrays with chart ``r`` split into ``r`` and ``next_label``."""
        mask = self.labels == r
        for labels, pinned in self._raw_candidates(r, with_cuts):
            movable = mask.copy()
            movable[pinned] = False
            yield self._smoothed(r, movable, self._open_enclosed(r, mask, labels))

    def _open_enclosed(self, r: int, mask: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """If one part encloses the other, give the inner part a corridor to the chart's rim.

        The corridor is the cheapest strip of the outer part's faces from the
        inner part to the chart's outer boundary; moving it to the inner part
        cuts the ring open, so both parts can be disks.
        """
        new_lab = self.next_label
        nb = self.topo.neighbors
        for inner, outer in ((new_lab, r), (r, new_lab)):
            outer_mask = labels == outer
            if len(chart_shape(self.topo, outer_mask).loops) <= 1:
                continue
            fids = np.flatnonzero(outer_mask)
            nl = labels[nb[fids]]
            sources = fids[(nl == inner).any(axis=1)].tolist()
            targets = set(fids[(~mask[nb[fids]]).any(axis=1)].tolist())
            if not sources or not targets:
                continue
            path = shortest_path(self.graph, outer_mask, sources, targets)
            if path:
                labels = labels.copy()
                labels[path] = inner
        return labels

    def _raw_candidates(self, r: int, with_cuts: bool):
        mask = self.labels == r
        fids = np.flatnonzero(mask)
        if len(fids) < 2:
            return
        start = int(fids[self.rng.integers(len(fids))])
        a = farthest(distances_from(self.graph, mask, [start]))
        b = farthest(distances_from(self.graph, mask, [a]))
        if a == b:
            return
        yield self._lloyd_split(r, mask, a, b), []
        if with_cuts and r in self.flats:
            for p in self._worst_points(r, self.params.split_points):
                ring = self._ring(p, mask)
                if len(ring) < 4:
                    continue
                k = len(ring)
                for i, j in ((0, k // 2), (k // 4, (3 * k) // 4)):
                    yield self._grow_split(r, mask, ring[i], ring[j], None), ring
                far = farthest(distances_from(self.graph, mask, [ring[0]]))
                if far != ring[0]:
                    yield self._lloyd_split(r, mask, ring[0], far), ring

    def _grow_split(self, r: int, mask: np.ndarray, a: int, b: int, factors) -> np.ndarray:
        new_lab = self.next_label
        owner = grow(self.graph, mask, [(a, r), (b, new_lab)], factors)
        labels = self.labels.copy()
        labels[owner >= 0] = owner[owner >= 0]
        return smooth_boundaries(self.topo, labels, mask)

    def _smoothed(self, r: int, mask: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """Mode-filter the new boundary of a split, unless that breaks a part's disk shape.

        Only faces in ``mask`` move: a cut through a cone point keeps the
        point's faces fixed so that the seam still runs through it.
        """
        if self.params.smooth_passes <= 0:
            return labels
        new_lab = self.next_label
        seeds = np.array([int(np.flatnonzero(labels == lab)[0]) for lab in (r, new_lab) if np.any(labels == lab)])
        out = mode_filter(self.graph, labels, mask, r, new_lab, self.params.smooth_passes)
        out = smooth_boundaries(self.topo, reconnect(self.topo, out, seeds), mask)
        for lab in (r, new_lab):
            part = out == lab
            if not part.any() or not chart_shape(self.topo, part).is_disk:
                return labels
        return out

    def _lloyd_split(self, r: int, mask: np.ndarray, a: int, b: int) -> np.ndarray:
        new_lab = self.next_label
        fids = np.flatnonzero(mask)
        labels = self._grow_split(r, mask, a, b, None)
        for _ in range(self.params.lloyd_iterations):
            factors = cone_factors(self.topo, labels, [r, new_lab], fids, self.params.cone_tolerance)
            seeds = []
            for lab in (r, new_lab):
                part = labels == lab
                if not part.any():
                    return labels
                seeds.append(self._centre(part))
            nxt = self._grow_split(r, mask, seeds[0], seeds[1], factors)
            if np.array_equal(nxt, labels):
                break
            labels = nxt
        return labels

    def _centre(self, part: np.ndarray) -> int:
        """Face of ``part`` farthest from its boundary (ties: lowest id)."""
        nb = self.topo.neighbors
        fids = np.flatnonzero(part)
        edge = fids[(~part[nb[fids]]).any(axis=1)]
        if len(edge) == 0 or len(edge) == len(fids):
            return int(fids[0])
        return farthest(distances_from(self.graph, part, edge.tolist()))

    def _worst_points(self, r: int, count: int = 2) -> list[int]:
        """Interior vertices of chart ``r`` with the largest local flattening error."""
        flat = self.flats[r]
        err = _face_errors(self.topo, flat)
        tri = flat.triangles
        acc = np.zeros(len(flat.vertices))
        np.add.at(acc, tri.reshape(-1), np.repeat(err * self.topo.areas[flat.faces], 3))
        acc[flat.boundary] = -1.0
        out: list[int] = []
        for i in np.argsort(-acc, kind="stable"):
            if acc[i] <= 0 or len(out) >= count:
                break
            v = int(flat.vertices[i])
            if all(np.linalg.norm(self.topo.vertices[v] - self.topo.vertices[u]) > 0.2 * np.sqrt(flat.area) for u in out):
                out.append(v)
        return out

    def _ring(self, v: int, mask: np.ndarray) -> list[int]:
        """Faces of chart ``mask`` around vertex ``v``, ordered by angle."""
        faces = self._vf_order[self._vf_start[v] : self._vf_start[v + 1]]
        faces = faces[mask[faces]]
        topo = self.topo
        n = topo.normals[faces].sum(axis=0)
        n /= max(np.linalg.norm(n), 1e-300)
        d = topo.centroids[faces] - topo.vertices[v]
        x = d[0] - n * (d[0] @ n)
        x /= max(np.linalg.norm(x), 1e-300)
        y = np.cross(n, x)
        ang = np.arctan2(d @ y, d @ x)
        return faces[np.argsort(ang, kind="stable")].tolist()

    # ------------------------------------------------------------ refining given labels

    def refine(self, labels: np.ndarray) -> np.ndarray:
        """Check given disk labels (carried from a simplified copy) on this mesh and split where they fail.

        A chart that is no disk on this mesh is split into disks first; every chart is then flattened; charts whose flattening is invalid are split,
        and more while the pooled RMS is above the target and patches remain,
        then those whose largest edge error is above its limit, as in
        :meth:`run`. Returns labels (m,) int64 numbered 0 .. n-1.
        """
        self.labels = np.asarray(labels, dtype=np.int64).copy()
        self.next_label = int(self.labels.max()) + 1
        self.progress("segment", 0.85, "checking the patches on the full mesh")
        self._make_disks()  # a chart carried back can close round a hole of the copy into a ring
        for r in self._live():
            self.cancel.check()
            self._flatten(r)
        self._split_to_target()
        self._lower_max_error()
        return self._compact()


def _face_errors(topo: Topology, flat: FlatPatch) -> np.ndarray:
    from .arap import edge_errors

    pts = topo.vertices[flat.vertices]
    return np.mean(edge_errors(pts, flat.uv, flat.triangles) ** 2, axis=1)
