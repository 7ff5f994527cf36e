"""The connected 2D layout: all patches packed into one piece that fills the hoop.

Paper section 4.1, second half. The flattened patches are joined into one
connected, non-overlapping piece (the cut line of the laser) by keeping a
spanning tree of the patch graph's boundaries and letting each kept boundary
touch at one short mesh edge; simulated annealing picks the touching edges so
that the layout fits the embroidery hoop's aspect ratio as tightly as
possible, and the layout is then scaled to millimetres.

Coordinate convention (used by every later stage and every output file)
-------------------------------------------------------------------------
Everything in a :class:`Layout` is in **millimetres in the hoop frame**: the
centre of the hoop's embroidery field is ``(0, 0)``, ``x`` runs along the
field's width (``hoop.width_mm``), ``y`` along its height (``hoop.height_mm``),
``y`` up, and the face side of the fabric faces the viewer (the needle). A
patch vertex with flattened coordinates ``uv`` (mesh units, from
:class:`embroform.flatten.FlatPatch`) lands at::

    p_mm = scale_mm_per_unit * R(angles[i]) @ uv + offsets_mm[i]

with ``R(a) = [[cos a, -sin a], [sin a, cos a]]`` -- a rotation, never a
reflection (``Layout.matrix(i)`` gives it as a 2x3 matrix).

The contour and its mapping to the mesh
---------------------------------------
``contour_mm`` is the merged outer contour, one simple counter-clockwise
polygon (the first point is not repeated). Contour edge ``i`` runs from point
``i`` to point ``(i + 1) % c``; it is a boundary edge of patch
``contour_patch[i]``, and point ``i`` is the copy of global mesh vertex
``contour_vertex[i]`` (local vertex ``contour_local[i]`` of that patch). So
every contour edge ``(contour_vertex[i], contour_vertex[i+1])`` is one mesh
edge; the same 3D edge appears a second time elsewhere on the contour (the
other patch's copy) unless it is glued (part of a kept boundary's touching
span, listed in ``touch_span``). Merge points match contour points through
these shared 3D vertex ids.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import Hoop


@dataclass(frozen=True)
class Layout:
    """The packed, connected layout in millimetres in the hoop frame.

    Attributes
    ----------
    hoop : Hoop
        The hoop the layout was fitted to.
    scale_mm_per_unit : float
        Millimetres on the fabric per mesh unit.
    angles : (n,) float64
        Rotation of each patch (radians, counter-clockwise), applied to its
        flattened ``uv`` before scaling and translating (see module docstring).
    offsets_mm : (n, 2) float64
        Translation of each patch in mm (hoop frame).
    parent : (n,) int64
        Parent patch in the spanning tree; ``-1`` for the root.
    kept : (n - 1,) int64
        Indices (into ``PatchGraph.boundaries``) of the kept boundaries: the
        spanning tree. Every other boundary is open and will be laced.
    touch_edge : (n - 1,) int64
        For each kept boundary, the index ``j`` of the mesh edge at which its
        two patches touch: the edge from ``vertices[j]`` to ``vertices[j + 1]``
        of the boundary's chain.
    touch_span : (n - 1, 2) int64
        First and last chain edge index (inclusive) of the run of edges around
        ``touch_edge`` whose two copies coincide in the layout (more than one
        edge only where both copies are straight, e.g. CAD creases). These
        edges are glued and do not appear on the contour.
    contour_mm : (c, 2) float64
        The merged outer contour (the cut line), simple, counter-clockwise.
    contour_patch : (c,) int64
        Patch owning contour edge ``i`` (from point ``i`` to ``i + 1``).
    contour_vertex : (c,) int64
        Global mesh vertex id of contour point ``i``.
    contour_local : (c,) int64
        Local vertex index of contour point ``i`` in patch ``contour_patch[i]``.
    hoop_rotation : float
        Rotation (radians) applied to the whole layout to fit the hoop best
        (already included in ``angles`` and ``offsets_mm``).
    bbox_mm : (4,) float64
        ``[xmin, ymin, xmax, ymax]`` of the contour.
    margin_mm : float
        Margin kept free inside the hoop on every side.
    allowance_mm : float
        Extra room kept around the contour for the tunnels and the lacing
        (``d_out + skirt_margin + detour_offset``).
    clearance_mm : float
        Clearance required between patches that do not touch.
    overlap_area_mm2 : float
        Total pairwise overlap area of the patches (0 for a valid layout).
    min_clearance_mm : float
        Smallest distance between two patches that do not touch (touching
        means joined by a kept boundary or meeting at a glued corner point);
        ``inf`` when every pair touches.
    object_max_dim_mm : float
        Largest axis-aligned dimension of the 3D mesh times the scale: the
        size of the finished object.
    max_object_dim_mm : float
        The largest object size this layout allows in this hoop.
    hoop_fill : float
        Layout area / hoop area.
    spanning_trees : int
        Number of distinct spanning trees tried.
    anneal_states_per_s : float
        Annealing throughput (evaluated states per second, all workers).
    anneal_states : int
        Number of annealing states evaluated in total.
    pruned : tuple of int
        Boundaries pruned because their patches overlap wherever they touch.
    best_tree : int
        Index of the winning spanning tree among those tried.
    splits : tuple of str
        What was split to make the shape packable (empty unless requested).
    """

    hoop: Hoop
    scale_mm_per_unit: float
    angles: np.ndarray
    offsets_mm: np.ndarray
    parent: np.ndarray
    kept: np.ndarray
    touch_edge: np.ndarray
    touch_span: np.ndarray
    contour_mm: np.ndarray
    contour_patch: np.ndarray
    contour_vertex: np.ndarray
    contour_local: np.ndarray
    hoop_rotation: float
    bbox_mm: np.ndarray
    margin_mm: float
    allowance_mm: float
    clearance_mm: float
    overlap_area_mm2: float
    min_clearance_mm: float
    object_max_dim_mm: float
    max_object_dim_mm: float
    hoop_fill: float
    spanning_trees: int
    anneal_states_per_s: float
    anneal_states: int
    pruned: tuple[int, ...] = ()
    best_tree: int = 0
    splits: tuple[str, ...] = ()

    @property
    def n_patches(self) -> int:
        return int(len(self.angles))

    def matrix(self, i: int) -> np.ndarray:
        """The 2x3 matrix taking patch ``i``'s ``uv`` (mesh units) to mm.

        Returns
        -------
        (2, 3) float64
            ``[s R | t]``: ``p_mm = M[:, :2] @ uv + M[:, 2]``.
        """
        c, s = np.cos(self.angles[i]), np.sin(self.angles[i])
        k = self.scale_mm_per_unit
        return np.array([[k * c, -k * s, self.offsets_mm[i, 0]], [k * s, k * c, self.offsets_mm[i, 1]]])

    def place(self, i: int, uv: np.ndarray) -> np.ndarray:
        """Map points of patch ``i`` from ``uv`` (p, 2) mesh units to (p, 2) mm."""
        m = self.matrix(i)
        return np.asarray(uv, float) @ m[:, :2].T + m[:, 2]
