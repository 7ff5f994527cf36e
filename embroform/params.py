"""Every parameter of the pipeline, in one place, with the paper's defaults.

Lengths are millimetres on the fabric (``*_mm``) unless the name says mesh
units (``*_mesh_units``) or the docstring says otherwise. Angles are radians
unless named ``*_deg``. The paper's section is given for each group.

``Params`` is frozen. Make a variant with :meth:`Params.replace`, for example
``Params().replace(layout={"anneal_max_iter": 200})``.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

from .errors import ParamsError
from .tunnel import TunnelGeometry

# --------------------------------------------------------------------------- hoops


@dataclass(frozen=True)
class Hoop:
    """An embroidery hoop's usable field.

    Attributes
    ----------
    name : str
        Preset name (``custom`` for a user-given size).
    width_mm, height_mm : float
        The embroidery field, width across the machine and height along it.
    """

    name: str
    width_mm: float
    height_mm: float

    @property
    def aspect(self) -> float:
        """Aspect ratio r = long side / short side of the field."""
        return max(self.width_mm, self.height_mm) / min(self.width_mm, self.height_mm)

    @property
    def area_mm2(self) -> float:
        return self.width_mm * self.height_mm


HOOPS: dict[str, Hoop] = {
    h.name: h
    for h in (
        # The paper's hoop (section 5.2): Bernina Jumbo, 260 x 400 mm field.
        Hoop("bernina-jumbo", 260.0, 400.0),
        Hoop("bernina-maxi", 210.0, 400.0),
        Hoop("bernina-large-oval", 145.0, 255.0),
        Hoop("bernina-medium", 100.0, 130.0),
        Hoop("bernina-small", 50.0, 72.0),
        Hoop("brother-200x300", 200.0, 300.0),
        Hoop("generic-100", 100.0, 100.0),
    )
}
DEFAULT_HOOP = "bernina-jumbo"


def parse_hoop(text: str) -> Hoop:
    """A hoop from a preset name or ``WxH`` in millimetres (``260x400``).

    Raises
    ------
    ParamsError
        If the text is neither a preset nor a positive ``WxH``.
    """
    key = text.strip().lower()
    if key in HOOPS:
        return HOOPS[key]
    parts = key.replace("×", "x").split("x")
    if len(parts) == 2:
        try:
            w, h = float(parts[0]), float(parts[1])
        except ValueError:
            w = h = -1.0
        if w > 0 and h > 0:
            return Hoop("custom", w, h)
    raise ParamsError(
        f"Unknown hoop '{text}'.",
        f"Use one of {', '.join(HOOPS)} or a custom field as WIDTHxHEIGHT in mm (for example 260x400).",
    )


# ----------------------------------------------------------------------- materials


@dataclass(frozen=True)
class LaserSetting:
    """One laser operation's settings.

    Attributes
    ----------
    power_pct : float
        Laser power, percent of the machine's maximum (GRBL ``$30``).
    speed_mm_min : float
        Feed rate in mm/min for G-code output.
    speed_pct : float
        Speed in percent, for lasers driven through a print driver (PDF).
    passes : int
        Number of passes.
    frequency_hz : float
        Pulse frequency for lasers that have one (print-driver lasers).
    """

    power_pct: float
    speed_mm_min: float
    speed_pct: float
    passes: int = 1
    frequency_hz: float = 1000.0


# The paper's engrave setting for the calibration grid on the stabiliser
# (section 5.2): 2 % power, 100 % speed, 500 Hz.
ENGRAVE_ON_STABILISER = LaserSetting(power_pct=2.0, speed_mm_min=6000.0, speed_pct=100.0, passes=1, frequency_hz=500.0)


@dataclass(frozen=True)
class Material:
    """A sheet material (paper Figure 11) with its laser settings.

    The physical figures are the paper's. The cut settings are starting points
    for a 40 W class CO2 / diode laser and are meant to be tuned per shop (the
    job database keeps an editable copy).
    """

    key: str
    name: str
    thickness_mm: float
    weight_g_m2: float
    bending_rigidity_mN_m: float
    cut: LaserSetting
    engrave: LaserSetting = ENGRAVE_ON_STABILISER


MATERIALS: dict[str, Material] = {
    m.key: m
    for m in (
        Material("cotton", "light acrylic-coated cotton", 0.2, 180.0, 0.036, LaserSetting(30.0, 1200.0, 40.0, 1)),
        Material("waxed-cotton", "dry waxed organic cotton", 0.3, 227.0, 0.058, LaserSetting(35.0, 1000.0, 35.0, 1)),
        Material("tpu", "transparent TPU vinyl", 0.2, 225.0, 0.039, LaserSetting(20.0, 1500.0, 50.0, 1)),
        Material("faux-leather", "faux leather", 1.5, 426.0, 0.328, LaserSetting(60.0, 600.0, 20.0, 2)),
        Material("felt", "polyester felt", 1.4, 173.0, 0.166, LaserSetting(45.0, 800.0, 30.0, 1)),
    )
}
DEFAULT_MATERIAL = "felt"


# ------------------------------------------------------------------- stage params


@dataclass(frozen=True)
class MeshParams:
    """Mesh intake (section 4.1, input).

    Attributes
    ----------
    max_faces : int
        Largest mesh accepted; bigger meshes should be decimated first.
    weld_tolerance : float
        Vertices closer than this fraction of the bounding-box diagonal are welded.
    repair_max_hole_fraction : float
        With ``--repair``, holes whose boundary is shorter than this fraction of
        the bounding-box diagonal are filled; longer holes are refused.
    subdivide : int or None
        Loop subdivision levels applied after intake. ``None`` (default) is
        automatic: a crumpled mesh, one with more than
        ``crumpled_saddle_fraction`` of its vertices saddles (face angles
        summing to over 370 degrees, typical of a heavily decimated mesh), is
        subdivided one level at a time until at most ``smooth_saddle_fraction``
        are, for at most ``max_auto_subdivide`` levels and ``auto_subdivide_max_faces``.
        Crumpled patches curl into their neighbours when flattened, so such a
        mesh cannot be packed; the Loop surface moves by a fraction of a
        percent of the size on average and a few percent at the sharpest tips
        (the knight: 0.26 % and 3.96 %; measured and reported as
        ``Mesh.deviation_mean`` and ``Mesh.deviation``). ``0``
        never subdivides; ``N`` applies exactly N levels.
    crumpled_saddle_fraction, smooth_saddle_fraction : float
        Fractions of saddle vertices (0-1) that start and end the automatic
        subdivision (the meshes that pack without it have under 5 %).
    max_auto_subdivide : int
        Most levels the automatic subdivision applies (each multiplies the
        face count by 4).
    auto_subdivide_max_faces : int
        The automatic subdivision stops before a level that would give more
        faces than this (segmenting grows with the face count; the meshes the
        pipeline is tuned for have 2 000 to 20 000).
    """

    max_faces: int = 200_000
    weld_tolerance: float = 1e-7
    repair_max_hole_fraction: float = 0.05
    subdivide: int | None = None
    crumpled_saddle_fraction: float = 0.2
    smooth_saddle_fraction: float = 0.05
    max_auto_subdivide: int = 3
    auto_subdivide_max_faces: int = 50_000


@dataclass(frozen=True)
class SegmentParams:
    """Piecewise-developable segmentation (section 4.1; D-Charts-style).

    Attributes
    ----------
    max_rms_edge_error : float
        The one trade-off knob: charts are split until the flattened
        area-weighted RMS edge-length error is at most this fraction, or
        ``max_patches`` is reached. Lower gives more patches and less distortion.
    max_patches : int
        Upper bound on the number of patches.
    min_patch_faces : int
        No split makes a patch with fewer faces (a patch whose flattening is
        invalid may still be split below it); smaller pieces join a neighbour.
    lloyd_iterations : int
        Refinement iterations of region growing per pass.
    sharp_angle_deg : float
        Edges with a larger dihedral angle (degrees) bound the first charts.
    min_patch_area : float
        Smallest patch as a fraction of the mesh's area (crease regions below
        it join their neighbours).
    cone_tolerance : float
        Normal deviation from a chart's fitted normal cone (about radians)
        that region growing regards as a good fit.
    arap_iterations : int
        ARAP iterations when flattening candidate charts.
    polish_iterations : int
        Edge-length polishing iterations when flattening candidate charts.
    split_points : int
        Points of largest distortion tried as cut points when splitting a chart.
    fair_rings : int
        Boundary fairing: each boundary may be straightened within this many
        face rings of where it was (0 = no fairing).
    fair_tolerance : float
        Fairing keeps a straightened boundary only if the two charts' squared
        edge error grows by at most this fraction.
    smooth_passes : int
        Passes of the mode filter that smooths each new boundary (0 = none).
    max_edge_ratio : float
        Once the RMS target is met, charts whose largest edge error exceeds
        this multiple of ``max_rms_edge_error`` are split further while
        patches remain below ``max_patches`` (0 = off).
    merge : bool
        Finally join neighbouring patches while the RMS stays within 95 % of
        ``max_rms_edge_error`` and the largest edge error within its limit.
    coarse_above : int
        A mesh with more faces is segmented on a copy simplified to
        ``coarse_faces`` faces and the labels are carried back
        (:mod:`embroform.segment.coarse`); 0 = always the full mesh.
    coarse_faces : int
        Face count of that simplified copy.
    coarse_rms_fraction : float
        The copy is segmented to this fraction of ``max_rms_edge_error``, so
        that its patches, carried back, flatten within the target on the full
        mesh, where each further split flattens large charts (spot
        subdivided twice: 19 patches at RMS 0.0153 in 28 s at 0.9, 20 at
        0.0152 in 37 s at 1.0).
    min_angle_deg : float
        Clean-up: a patch corner sharper than this (degrees) that is not a
        3D corner gives its faces to the neighbouring patch.
    corner_window : float
        Clean-up: boundary length over which a corner's sharpness is
        measured, as a fraction of the square root of the mesh's area. At
        the scale a layout usually gets, 0.016 is about the 3 mm window of
        ``boundary_spikes``.
    clean_passes : int
        Passes of the clean-up (0 = none).
    """

    max_rms_edge_error: float = 0.02
    max_patches: int = 25
    min_patch_faces: int = 12
    lloyd_iterations: int = 4
    sharp_angle_deg: float = 60.0
    min_patch_area: float = 0.005
    cone_tolerance: float = 0.15
    arap_iterations: int = 10
    polish_iterations: int = 5
    split_points: int = 2
    fair_rings: int = 3
    fair_tolerance: float = 0.05
    smooth_passes: int = 2
    max_edge_ratio: float = 12.5
    merge: bool = True
    coarse_above: int = 20_000
    coarse_faces: int = 6_000
    coarse_rms_fraction: float = 0.9
    min_angle_deg: float = 75.0
    corner_window: float = 0.016
    clean_passes: int = 3


@dataclass(frozen=True)
class DevelopableParams:
    """Optional deformation toward a piecewise-developable surface before segmenting (``--developable``).

    Not in the paper; EvoDevelop's idea (its segmentation moves the surface
    within a small shape error). The method is in
    :mod:`embroform.segment.developable` and docs/geometry.md.

    Attributes
    ----------
    enabled : bool
        Deform before segmenting (off by default: the input surface is segmented).
    max_displacement : float
        Largest move of any vertex, as a fraction of the bounding-box
        diagonal; it bounds the two-sided Hausdorff distance to the input
        (``developable_hausdorff``). In (0, 0.05].
    provisional_rms_edge_error : float
        The surface is moved toward the patches of a provisional
        segmentation with this error target (``SegmentParams.max_rms_edge_error``),
        looser than the segmentation's so that it has fewer patches; in (0, 0.2].
    rounds : int
        Rounds of flattening the provisional patches and moving the surface
        toward them.
    local_steps : int
        Local/global steps per round.
    fidelity_weight : float
        Weight of the mean squared move (moving every vertex by the whole cap
        costs this fraction of the input's distance from developable);
        positive, smaller moves further within the cap.
    work_face_iterations : int
        Work budget: at most this many faces times steps in all, so a big
        mesh runs fewer steps per round (always at least one).
    hausdorff_samples : int
        Points sampled on each surface (besides its vertices) to measure the
        Hausdorff distance.
    """

    enabled: bool = False
    max_displacement: float = 0.01
    provisional_rms_edge_error: float = 0.03
    rounds: int = 3
    local_steps: int = 30
    fidelity_weight: float = 0.1
    work_face_iterations: int = 2_000_000
    hausdorff_samples: int = 20_000

    def __post_init__(self) -> None:
        checks = (
            ("enabled", isinstance(self.enabled, bool), "true or false", "--developable, or --set developable.enabled=true"),
            ("max_displacement", _number(self.max_displacement) and 0 < self.max_displacement <= 0.05,
             "a fraction of the diagonal in (0, 0.05]", "--set developable.max_displacement=0.01"),
            ("provisional_rms_edge_error", _number(self.provisional_rms_edge_error) and 0 < self.provisional_rms_edge_error <= 0.2,
             "an edge error in (0, 0.2]", "--set developable.provisional_rms_edge_error=0.03"),
            ("rounds", _whole(self.rounds, 1), "a whole number, 1 or more", "--set developable.rounds=3"),
            ("local_steps", _whole(self.local_steps, 1), "a whole number, 1 or more", "--set developable.local_steps=30"),
            ("fidelity_weight", _number(self.fidelity_weight) and self.fidelity_weight > 0,
             "positive (the input anchors the surface)", "--set developable.fidelity_weight=0.1"),
            ("work_face_iterations", _whole(self.work_face_iterations, 1), "a whole number, 1 or more",
             "--set developable.work_face_iterations=2000000"),
            ("hausdorff_samples", _whole(self.hausdorff_samples, 0), "a whole number, 0 or more",
             "--set developable.hausdorff_samples=20000"),
        )
        for name, ok, what, example in checks:
            if not ok:
                raise ParamsError(f"developable.{name} must be {what}; got {getattr(self, name)!r}.", f"Use for example {example}.")


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and value == value


def _whole(value: Any, least: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= least


@dataclass(frozen=True)
class FlattenParams:
    """Per-patch flattening: LSCM, then ARAP (section 4.1).

    Attributes
    ----------
    arap_iterations : int
        ARAP local/global iterations after the LSCM start.
    polish_iterations : int
        Local/global iterations on the edge lengths after ARAP (flip-free).
    outline_window_mm : float
        Window of the outline figures' turning (``boundary_turning_mean``),
        millimetres on the fabric.
    spike_angle_deg : float
        An outline point is a spike (``boundary_spikes``) where, over that
        window, its angle is below this.
    """

    arap_iterations: int = 30
    polish_iterations: int = 30
    outline_window_mm: float = 3.0
    spike_angle_deg: float = 60.0


LAYOUT_OBJECTIVES = ("lacing", "bbox")
"""The layout objectives a run may choose (``LayoutParams.objective``)."""

SPLIT_MODES = ("auto", "never")
"""What the layout does with unpackable patches (``LayoutParams.split``): split them, or refuse."""


@dataclass(frozen=True)
class LayoutParams:
    """Packing the patches into one connected layout (section 4.1).

    Attributes
    ----------
    spanning_trees : int
        Number of distinct weighted random spanning trees (paper: 20).
    anneal_t0 : float
        Simulated annealing initial temperature (paper: 1).
    anneal_cooling : float
        Geometric cooling rate per iteration (paper: 0.995).
    anneal_max_iter : int
        Maximum annealing iterations per tree (paper: 5000).
    anneal_patience : int
        Convergence stop: in the second half of the iterations (once the
        overlap penalty has its full weight and the temperature, below 4e-6,
        accepts no uphill move), a tree stops after this many iterations in a
        row without a new best state. 0 (the default) runs all
        ``anneal_max_iter``. Not in the paper: a speed knob with a price.
        ``benchmarks/bench_layout.py --patience 1000 0`` on spot: 13.0 s and
        134.1 mm against 16.5 s and 136.3 mm for the full runs (fandisk:
        127.4 mm both, 14.8 s against 20.3 s).
    overlap_penalty : float
        Weight of the overlap area in the objective (heavy).
    clearance_mm : float or None
        Gap kept between contour parts that do not touch. ``None`` derives it:
        two tunnels facing each other each reach ``d_out`` beyond their
        boundary, plus a skirt margin around each, so
        ``2 * (d_out + skirt_margin)`` = 7 mm with the paper's values.
    margin_mm : float
        Margin kept free inside the hoop's field on every side.
    size_mm : float or None
        Requested largest dimension of the finished object; ``None`` = as
        large as the hoop allows.
    split : str
        What to do when no tree packs without overlap: ``"auto"`` (the
        default) splits the offending patch along the collision and packs
        again (the paper's remedy), reporting each split; ``"never"`` stops
        with the collision (:data:`SPLIT_MODES`).
    workers : int
        Processes annealing the trees in parallel, and routing the two orders of the lacing
        areas (:func:`embroform.lacing.order.areas_by_route`); 0 = the usable cores (at most 2).
    glue_band_mm : float
        Seam band: where the two flattened copies of a glued (kept) seam lie
        within this distance of each other they are glued (the cut closes
        them), and overlap of the two patches within it of those copies is
        not a collision. Converted to mesh units at the largest scale the
        patch area allows, so on the fabric it is at most this wide.
    objective : str
        What the annealing minimises: ``"bbox"``, the paper's fixed-aspect
        bounding box alone, or ``"lacing"``, the box plus the lacing term
        (the distance between the two copies of every seam, docs/layout.md).
    lacing_weight : float
        Weight of the lacing term against the box term (``objective="lacing"``).
        The term is this weight times the length-weighted mean distance
        between matched points of a seam's two copies (rungs over a patch
        count three times), divided by the side of a square as large as all
        patches together (mesh units over mesh units, dimensionless like the
        box term ``size / size_lb``, which is about 1.2 to 1.6). At weight 1
        a mean gap of a tenth of that side costs as much as a box 10 % of
        ``size_lb`` larger.
    lacing_splits : int
        With ``split="auto"``, at most this many patches are cut in two after
        the layout packs, each so that an open seam that cannot open as a V
        gets a free corner, and kept only if the lacing cost falls
        (docs/layout.md, "Splitting for the lacing"); 0 keeps the
        segmentation's patches.
    lacing_split_candidates : int
        Pruned boundaries tried per such split (those blocking the costliest
        seams without a V), each by cutting either of its two patches.
    lacing_split_gain : float
        Fraction by which a split must lower the layout's lacing cost (in mesh
        units, so whatever the scale), with the short schedule it is tried at
        and with the full one, to be kept. The route's string per tunnel
        varies by about a tenth between layouts of nearly equal lacing cost,
        so a smaller fall is not worth a patch.
    lacing_split_min_size : float
        Fraction of the object size before a split that the layout after it
        must keep.
    """

    spanning_trees: int = 20
    anneal_t0: float = 1.0
    anneal_cooling: float = 0.995
    anneal_max_iter: int = 5000
    anneal_patience: int = 0
    overlap_penalty: float = 1000.0
    clearance_mm: float | None = None
    margin_mm: float = 10.0
    size_mm: float | None = None
    split: str = "auto"
    workers: int = 0
    glue_band_mm: float = 0.5
    objective: str = "lacing"
    lacing_weight: float = 2.0
    lacing_splits: int = 1
    lacing_split_candidates: int = 2
    lacing_split_gain: float = 0.1
    lacing_split_min_size: float = 0.95


@dataclass(frozen=True)
class PointsParams:
    """Merge point sets on the contour (sections 3.3, 4.2).

    Attributes
    ----------
    window_mesh_units : int
        Sliding window (in contour mesh edges) for turning angles (paper: 3).
    top_fraction : float
        Fraction of segments with the largest turning angle taken (paper: 0.10).
    max_spacing_mm : float or None
        Largest gap between neighbouring points on a boundary (paper: 20 mm);
        ``None`` adds no points (Figure 13, left).
    min_spacing_mm : float or None
        Closest two merge points may be (tunnel centres); closer candidates
        crowd and only the most curved is kept. ``None`` derives it from the
        tunnel: ``length + 2 * skirt_margin + stitch_gap`` (7 mm), so the
        lacing's stitch points beside one tunnel stay out of the next one's
        skirt box.
    min_gap_mm : float or None
        A set whose points are closer than this to each other is dropped (its
        boundaries already nearly meet). ``None`` derives ``2 * d_out`` (4 mm):
        closer, the two tunnels would overlap beyond their boundaries.
    """

    window_mesh_units: int = 3
    top_fraction: float = 0.10
    max_spacing_mm: float | None = 20.0
    min_spacing_mm: float | None = None
    min_gap_mm: float | None = None


CRITERIA: dict[str, PointsParams] = {
    # Paper Figure 13: top 10 % curvature; + max 2 cm; + max 1 cm.
    "top10": PointsParams(top_fraction=0.10, max_spacing_mm=None),
    "top10-20mm": PointsParams(top_fraction=0.10, max_spacing_mm=20.0),
    "top10-10mm": PointsParams(top_fraction=0.10, max_spacing_mm=10.0),
}
DEFAULT_CRITERIA = "top10-20mm"


@dataclass(frozen=True)
class AreasParams:
    """Lacing areas and their order (section 4.3).

    Attributes
    ----------
    anneal_t0, anneal_cooling, anneal_max_iter
        Simulated annealing over area order and entry points (paper: 1, 0.99, 3000).
    crossing_cost_mm : float
        A second order is tried, annealed with each connection between two
        areas paying, besides its length, this many mm for each rung of any
        area (the straight segment between two consecutive tunnels of a
        zig-zag) that it crosses; both orders are routed and the one whose
        lacing crosses itself less is kept (docs/route.md, "Order"). 0 keeps
        the paper's order alone.
    """

    anneal_t0: float = 1.0
    anneal_cooling: float = 0.99
    anneal_max_iter: int = 3000
    crossing_cost_mm: float = 50.0


@dataclass(frozen=True)
class TunnelParams:
    """Hollow edge tunnels and the lacing route (sections 3.2, 3.3, 6.2).

    The box, skirt and reach derived from these are :attr:`geometry`, built
    and checked once when the parameters are made (the length must be an
    even multiple of the stitch gap).

    Attributes
    ----------
    width_mm : float
        Tunnel width across the string (paper: 3 mm).
    stitch_gap_mm : float
        Gap between tunnel stitches, tie-in and tie-off (paper: 0.8 mm).
    length_mm : float
        Tunnel length along the string, the longest four stitches (paper: 3.2 mm).
    d_in_mm : float
        How far the tunnel reaches inside the patch (paper: 2 mm).
    d_out_mm : float
        How far the tunnel reaches beyond the boundary (paper: 2 mm).
    skirt_margin_mm : float
        Margin around a tunnel's bounding box free of lacing stitches (paper: 1.5 mm).
    detour_offset_mm : float
        Offset of detoured stitch points beyond the current outermost (paper: 0.8 mm).
    seat_shift_mm : float
        How far a tunnel may slide along the contour from its merge point to
        find material under its tie-ins at a sharp corner (not in the paper;
        see ``embroform.lacing.seating``).
    seat_turn_deg : float
        How far a tunnel may turn off the contour's local direction for the
        same reason.
    """

    width_mm: float = 3.0
    stitch_gap_mm: float = 0.8
    length_mm: float = 3.2
    d_in_mm: float = 2.0
    d_out_mm: float = 2.0
    skirt_margin_mm: float = 1.5
    detour_offset_mm: float = 0.8
    seat_shift_mm: float = 6.0
    seat_turn_deg: float = 25.0

    def __post_init__(self) -> None:
        self.geometry  # noqa: B018 -- derives and checks the tunnel's geometry once, here

    @cached_property
    def geometry(self) -> TunnelGeometry:
        """The tunnel's box, skirt and reach (:class:`embroform.tunnel.TunnelGeometry`), checked on construction.

        Raises
        ------
        ParamsError
            If a dimension is not positive or the length is not an even
            multiple of the stitch gap.
        """
        return TunnelGeometry.from_params(self)


@dataclass(frozen=True)
class StitchParams:
    """Stitch plan and embroidery time estimate (sections 3.1, 5.2).

    Attributes
    ----------
    curve_stitch_spacing_mm : float
        Spacing of holding stitches on curved lacing runs.
    trim_gap_mm : float
        Travel between tunnels longer than this gets a trim.
    machine_speed_spm : float
        Stitches per minute; slow by default (the paper ran the lowest speed).
    colour_change_s, trim_s : float
        Fixed time per colour change (includes the bobbin change) and per trim.
    jump_s : float
        Time per jump record.
    """

    curve_stitch_spacing_mm: float = 6.0
    trim_gap_mm: float = 12.0
    machine_speed_spm: float = 400.0
    colour_change_s: float = 120.0
    trim_s: float = 3.0
    jump_s: float = 0.15


STRING_MODES = ("one", "areas")
"""Named ways to lay the pull-up string; a whole number N asks for N strings (``StringsParams.mode``)."""


def strings_mode(value: Any) -> str | int:
    """``"one"``, ``"areas"`` or a whole number of strings (at least 1) from a ``--strings`` value.

    Raises
    ------
    ParamsError
        For anything else (``0``, ``-2``, ``x``, ``1.5``).
    """
    text = str(value).strip().lower()
    if text in STRING_MODES:
        return text
    if not isinstance(value, bool) and text.isdigit() and int(text) >= 1:
        return int(text)
    raise ParamsError(
        f"--strings must be one, areas or a whole number of strings (1 or more); got {value!r}.",
        "Use --strings one (a single string, the default), --strings areas (one per lacing area) "
        "or for example --strings 3.",
    )


@dataclass(frozen=True)
class StringsParams:
    """How many pull-up strings the lacing is split into (paper section 8.2; docs/route.md).

    Attributes
    ----------
    mode : str or int
        ``"one"`` (the paper's single string), ``"areas"`` (one string per
        lacing area, small areas joined to a neighbour) or N (N strings of
        about equal pull distance, split between areas only).
    min_area_tunnels : int
        With ``"areas"``, an area with fewer tunnels than this gets no string
        of its own: it joins the neighbouring string (before or after it in
        the lacing order) whose pull is shorter.
    """

    mode: str | int = "one"
    min_area_tunnels: int = 6


@dataclass(frozen=True)
class LacingTargets:
    """What a lacing that pulls up reaches, read from the machine files (../shared/docs/lacing.md).

    The run checks its figures against these and names every one it misses,
    with what to blame (:mod:`embroform.export.lacing_check`); they never
    change the lacing.

    Attributes
    ----------
    over_sheet_fraction_max : float
        Largest share of the string's length lying on the sheet
        (``lacing_over_sheet_fraction``).
    crossings_per_tunnel_max : float
        Largest number of self-crossings per tunnel (``lacing_crossings`` /
        ``tunnels``).
    crossings_in_areas_max : int
        Largest number of crossings inside one lacing area
        (``lacing_crossings_in_areas``).
    string_per_tunnel_max_mm : float
        Longest string per tunnel, millimetres (``string_per_tunnel_mm``).
    penetrations_in_sheet_max : int
        Largest number of lacing needle penetrations through the sheet
        (``lacing_penetrations_in_sheet``).
    """

    over_sheet_fraction_max: float = 0.10
    crossings_per_tunnel_max: float = 0.10
    crossings_in_areas_max: int = 0
    string_per_tunnel_max_mm: float = 45.0
    penetrations_in_sheet_max: int = 0


# ---------------------------------------------------------------------- Params


@dataclass(frozen=True)
class Params:
    """All pipeline parameters. ``seed`` drives every random choice.

    ``material`` names a preset of :data:`MATERIALS`; ``material_settings``,
    when given, is that material as the shop has edited it (its laser
    settings tuned on their machine, as kept in the job database) and is what
    the laser files and the report use.
    """

    seed: int = 0
    hoop: Hoop = field(default_factory=lambda: HOOPS[DEFAULT_HOOP])
    material: str = DEFAULT_MATERIAL
    mesh: MeshParams = field(default_factory=MeshParams)
    segment: SegmentParams = field(default_factory=SegmentParams)
    developable: DevelopableParams = field(default_factory=DevelopableParams)
    flatten: FlattenParams = field(default_factory=FlattenParams)
    layout: LayoutParams = field(default_factory=LayoutParams)
    points: PointsParams = field(default_factory=lambda: CRITERIA[DEFAULT_CRITERIA])
    areas: AreasParams = field(default_factory=AreasParams)
    tunnel: TunnelParams = field(default_factory=TunnelParams)
    stitch: StitchParams = field(default_factory=StitchParams)
    strings: StringsParams = field(default_factory=StringsParams)
    targets: LacingTargets = field(default_factory=LacingTargets)
    material_settings: Material | None = None

    def __post_init__(self) -> None:
        if self.material not in MATERIALS:
            raise ParamsError(
                f"Unknown material '{self.material}'.",
                f"Use one of {', '.join(MATERIALS)}.",
            )
        if self.material_settings is not None:
            for op in ("cut", "engrave"):
                ls = getattr(self.material_settings, op)
                if not (0 <= ls.power_pct <= 100 and ls.speed_mm_min > 0 and 0 < ls.speed_pct <= 100
                        and ls.passes >= 1 and ls.frequency_hz > 0):
                    raise ParamsError(
                        f"The {op} setting of material '{self.material_settings.key}' is not usable: {ls}.",
                        "Power and speed are percentages (power 0-100, speed 1-100), the feed and the "
                        "frequency positive and the passes at least 1; fix the material's settings.",
                    )
        object.__setattr__(self, "strings", dataclasses.replace(self.strings, mode=strings_mode(self.strings.mode)))
        if isinstance(self.strings.min_area_tunnels, bool) or not isinstance(self.strings.min_area_tunnels, int) \
                or self.strings.min_area_tunnels < 1:
            raise ParamsError(
                f"strings.min_area_tunnels must be a whole number of tunnels (1 or more); got {self.strings.min_area_tunnels!r}.",
                "Use for example --set strings.min_area_tunnels=6.",
            )
        sub = self.mesh.subdivide
        if sub is not None and (isinstance(sub, bool) or not isinstance(sub, int) or not 0 <= sub <= 4):
            raise ParamsError(
                f"mesh.subdivide must be a whole number of Loop subdivision levels from 0 to 4, or none "
                f"for automatic; got {sub!r}.",
                "Use 0 to keep the mesh as it is, 1 or 2 for a crumpled mesh, or leave it out.",
            )
        if not 0 < self.points.top_fraction <= 1:
            raise ParamsError("points.top_fraction must be in (0, 1].")
        if self.layout.size_mm is not None and self.layout.size_mm <= 0:
            raise ParamsError("The requested object size must be positive (mm).")
        if self.layout.objective not in LAYOUT_OBJECTIVES:
            raise ParamsError(
                f"layout.objective must be one of {', '.join(LAYOUT_OBJECTIVES)}; got {self.layout.objective!r}.",
                "Use --set layout.objective=lacing (box and lacing) or --set layout.objective=bbox (box alone).",
            )
        seg = self.segment
        if seg.coarse_above > 0 and not 0 < seg.coarse_faces < seg.coarse_above:
            raise ParamsError(
                f"segment.coarse_faces must be positive and below segment.coarse_above ({seg.coarse_above}); "
                f"got {seg.coarse_faces}.",
                "Use for example --set segment.coarse_faces=6000, or --set segment.coarse_above=0 to segment the full mesh.",
            )
        if not 0 < seg.coarse_rms_fraction <= 1:
            raise ParamsError(
                f"segment.coarse_rms_fraction must be above 0 and at most 1; got {seg.coarse_rms_fraction!r}.",
                "Use for example --set segment.coarse_rms_fraction=0.9 (1 segments the copy to the full target).",
            )
        if self.layout.split not in SPLIT_MODES:
            raise ParamsError(
                f"layout.split must be one of {', '.join(SPLIT_MODES)}; got {self.layout.split!r}.",
                "Use --split auto (split unpackable patches, the default) or --split never (refuse them).",
            )
        if not self.layout.lacing_weight >= 0:
            raise ParamsError(
                f"layout.lacing_weight must be zero or positive; got {self.layout.lacing_weight!r}.",
                "Use for example --set layout.lacing_weight=1.",
            )
        if self.layout.lacing_splits < 0 or self.layout.lacing_split_candidates < 1:
            raise ParamsError(
                f"layout.lacing_splits must be zero or more and layout.lacing_split_candidates at least 1; got "
                f"{self.layout.lacing_splits!r} and {self.layout.lacing_split_candidates!r}.",
                "Use for example --set layout.lacing_splits=0 (no splits for the lacing).",
            )
        if not self.areas.crossing_cost_mm >= 0:
            raise ParamsError(
                f"areas.crossing_cost_mm must be zero or positive; got {self.areas.crossing_cost_mm!r}.",
                "Use for example --set areas.crossing_cost_mm=0 (the paper's order alone).",
            )

    @property
    def clearance_mm(self) -> float:
        """Gap between non-touching contour parts (derived if not set)."""
        if self.layout.clearance_mm is not None:
            return self.layout.clearance_mm
        return self.tunnel.geometry.clearance_mm

    @property
    def material_preset(self) -> Material:
        """The material in use: the shop's edited copy if given, else the preset."""
        return self.material_settings if self.material_settings is not None else MATERIALS[self.material]

    def replace(self, **changes: Any) -> Params:
        """A copy with top-level fields or whole groups replaced.

        A group may be given as a mapping of its fields, which are merged into
        the current group: ``replace(layout={"anneal_max_iter": 100})``.
        """
        out: dict[str, Any] = {}
        for key, value in changes.items():
            if not hasattr(self, key):
                raise ParamsError(f"Unknown parameter group '{key}'.")
            current = getattr(self, key)
            if isinstance(value, dict) and dataclasses.is_dataclass(current):
                try:
                    value = dataclasses.replace(current, **value)
                except TypeError as exc:
                    raise ParamsError(f"Unknown parameter in '{key}': {exc}.") from exc
            out[key] = value
        return dataclasses.replace(self, **out)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Params:
        kwargs: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            if f.name not in data:
                continue
            value = data[f.name]
            default = getattr(cls(), f.name)
            if dataclasses.is_dataclass(default) and isinstance(value, dict):
                value = type(default)(**value)
            kwargs[f.name] = value
        return cls(**kwargs)


# --------------------------------------------------------------------- tolerances


@dataclass(frozen=True)
class Tolerances:
    """Numerical tolerances shared by all stages.

    Attributes
    ----------
    strict : bool
        Run expensive invariant checks after each stage (on in the tests,
        through ``EMBROFORM_STRICT=1``).
    geometric : float
        Relative tolerance for coincidence tests (fraction of a length scale).
    area_mm2 : float
        Overlap areas below this are treated as zero (numerical noise).
    """

    strict: bool = False
    geometric: float = 1e-9
    area_mm2: float = 1e-6


def tolerances() -> Tolerances:
    """Tolerances, with ``strict`` from the environment (``EMBROFORM_STRICT``)."""
    return Tolerances(strict=os.environ.get("EMBROFORM_STRICT", "") not in ("", "0"))


# --------------------------------------------------------------------- recipes

RECIPE_KEYS = ("seed", "criteria", "size_mm", "subdivide", "split", "workers", "strings", "developable", "set")
"""What a designer may ask of a run, as ``embroform run`` and ``embroform submit`` accept it:
``seed`` (int), ``criteria`` (a :data:`CRITERIA` name), ``size_mm`` (float or None),
``subdivide`` (levels 0-4, or None for automatic), ``split`` (a :data:`SPLIT_MODES` name, or None
for ``"auto"``), ``workers`` (layout processes, or None for the default), ``strings`` (``one``,
``areas`` or a number of strings, see :class:`StringsParams`; None for one), ``developable`` (bool:
move the surface toward piecewise developable before segmenting, :class:`DevelopableParams`) and ``set`` (a list
of ``GROUP.KEY=VALUE`` overrides)."""


def _parse_value(text: str) -> Any:
    low = text.lower()
    if low in ("none", "null"):
        return None
    if low in ("true", "false"):
        return low == "true"
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def params_from_recipe(
    recipe: dict[str, Any], *, hoop: str = DEFAULT_HOOP, material: str = DEFAULT_MATERIAL,
    material_settings: Material | None = None,
) -> Params:
    """The pipeline parameters of a recipe (see :data:`RECIPE_KEYS`); one builder for ``run`` and jobs.

    Raises
    ------
    ParamsError
        For an unknown key, criteria, group or field, or a value the parameters refuse.
    """
    unknown = sorted(set(recipe) - set(RECIPE_KEYS))
    if unknown:
        raise ParamsError(f"Unknown recipe option(s): {', '.join(unknown)}.", f"Use: {', '.join(RECIPE_KEYS)}.")
    criteria = recipe.get("criteria") or DEFAULT_CRITERIA
    if criteria not in CRITERIA:
        raise ParamsError(f"Unknown merge-point criteria '{criteria}'.", f"Use one of: {', '.join(CRITERIA)}.")
    groups: dict[str, dict[str, Any]] = {}
    for item in recipe.get("set") or ():
        key, sep, value = str(item).partition("=")
        group, dot, name = key.partition(".")
        if not sep or not dot:
            raise ParamsError(f"--set '{item}' is not GROUP.KEY=VALUE.", "For example --set layout.anneal_max_iter=500.")
        groups.setdefault(group, {})[name] = _parse_value(value)
    layout = groups.setdefault("layout", {})
    if recipe.get("size_mm") is not None:
        layout["size_mm"] = float(recipe["size_mm"])
    if recipe.get("split") is not None:
        layout["split"] = str(recipe["split"])
    if recipe.get("workers") is not None:
        layout["workers"] = int(recipe["workers"])
    if recipe.get("subdivide") is not None:
        groups.setdefault("mesh", {})["subdivide"] = int(recipe["subdivide"])
    if recipe.get("developable"):
        groups.setdefault("developable", {})["enabled"] = True
    if recipe.get("strings") is not None:
        groups.setdefault("strings", {})["mode"] = strings_mode(recipe["strings"])
    params = Params(seed=int(recipe.get("seed") or 0), hoop=parse_hoop(hoop), material=material,
                    points=CRITERIA[criteria], material_settings=material_settings)
    return params.replace(**{g: v for g, v in groups.items() if v})
