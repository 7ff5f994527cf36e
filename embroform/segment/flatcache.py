"""The segmenter's memory of the charts it has flattened.

The segmenter judges many face sets more than once: a move refused by
:meth:`.charts.Segmenter._adopt` is tried again in the next pass, a split
candidate repeats one seen for another chart, a union is rebuilt after an
unrelated change. A flattening depends only on the faces and the iteration
counts, so a repeated face set takes the map made the first time, which is
the same map to the last bit.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import replace

import numpy as np

from ..flatten import FlatPatch, flatten_faces
from .topology import ChartShape, Topology

CACHE_MESHES = 16
"""Faces of all flattenings kept, together, as a multiple of the mesh's faces (on spot, the bunny and the knight every repeat is still found)."""

CACHE_FACES = 300_000
"""At most this many faces of flattenings kept (about 16 MB), whatever the mesh."""


class FlatCache:
    """:func:`~embroform.flatten.flatten_faces` with the recent results kept.

    Parameters
    ----------
    topo : Topology
    iterations : tuple of (int, int, bool)
        ``iterations, polish, fallbacks`` of every flattening.
    limit : int, optional
        Faces of all kept flattenings together, at most; by default
        ``CACHE_MESHES`` times the mesh's, and at most ``CACHE_FACES``. The
        least recently used are forgotten first.
    """

    def __init__(self, topo: Topology, iterations: tuple[int, int, bool], limit: int | None = None) -> None:
        self.topo = topo
        self.iterations = iterations
        self.limit = min(CACHE_MESHES * topo.n_faces, CACHE_FACES) if limit is None else limit
        self._kept: OrderedDict[bytes, FlatPatch] = OrderedDict()
        self._faces = 0

    def flatten(self, fids: np.ndarray, index: int, shape: ChartShape | None = None) -> FlatPatch:
        """The flattening of faces ``fids`` recorded as patch ``index``.

        Parameters
        ----------
        fids : (k,) int64
            Global face ids (a topological disk).
        index : int
        shape : ChartShape, optional
            :func:`~.topology.chart_shape` of the faces, where the caller has it.

        Returns
        -------
        FlatPatch
        """
        fids = np.asarray(fids, dtype=np.int64)
        key = fids.tobytes()
        flat = self._kept.get(key)
        if flat is None:
            flat = flatten_faces(self.topo, fids, index, *self.iterations, shape=shape)
            self._keep(key, flat)
        else:
            self._kept.move_to_end(key)
        return flat if flat.index == index else replace(flat, index=index)

    def _keep(self, key: bytes, flat: FlatPatch) -> None:
        self._kept[key] = flat
        self._faces += len(flat.faces)
        while self._faces > self.limit and len(self._kept) > 1:
            _, old = self._kept.popitem(last=False)
            self._faces -= len(old.faces)
