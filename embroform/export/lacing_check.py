"""The lacing's figures against what a lacing that pulls up reaches, and what to blame where it does not.

A run whose lacing misses a target still writes every file: the check says
which target, by how much, and what is to blame (the places and causes of
crossings, the areas whose string lies on the sheet, for a long string the
string straight from tunnel to tunnel and the open seams far apart or with no
V), the way the layout names unpackable patches.
The limits are :class:`embroform.params.LacingTargets`; the figures are those
read from the machine files (:mod:`embroform.export.lacing_figures`) and the
layout's and route's figures in the run's metrics.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from typing import Any

from ..lacing.route import BETWEEN_AREAS
from ..lacing.strings import TAIL_CROSSING
from ..params import LacingTargets

_SHOWN = 3
"""Causes, areas, seams or places named in one target's blame."""


def _first(texts: list[str]) -> str:
    """The first ``_SHOWN`` texts joined, and how many more there are."""
    return ", ".join(texts[:_SHOWN]) + (f" and {len(texts) - _SHOWN} more" if len(texts) > _SHOWN else "")


def _places(items: list[Mapping[str, Any]]) -> str:
    return _first([f"({p['x_mm']:.0f}, {p['y_mm']:.0f})" for p in items])


def _crossings_blame(m: Mapping[str, Any], in_areas: bool = False) -> str:
    listed = m.get("lacing_crossing_list", [])
    if in_areas:  # leave out the causes that only cross between areas
        listed = [c for c in listed if c["reason"] not in (BETWEEN_AREAS, TAIL_CROSSING)]
    causes = Counter(c["reason"] for c in listed).most_common(_SHOWN)
    text = "; ".join(f"{n} {why}" for why, n in causes)
    return f"causes: {text} (every crossing's place and cause in lacing_crossing_list)" if text else ""


def _seams_blame(m: Mapping[str, Any], limit: float) -> str:
    """The layout's part in a long string: the straight string, the open seams' gaps, the farthest, those with no V."""
    parts = []
    straight = m.get("string_per_tunnel_straight_mm")
    if straight is not None:
        verdict = ("no route reaches the limit on this layout" if straight > limit
                   else "the route's ways round skirts and crossings add the rest")
        parts.append(f"straight from tunnel to tunnel the string would be {straight:.0f} mm a tunnel "
                     f"(string_per_tunnel_straight_mm): {verdict}")
    if m.get("layout_seam_gap_mean_mm"):
        parts.append(f"the open seams' two copies lie {m['layout_seam_gap_mean_mm']:.0f} mm apart on average "
                     "(layout_seam_gap_mean_mm), and every rung crosses that gap")
    far = m.get("layout_farthest_seams", [])[:_SHOWN]
    if far:
        pairs = ", ".join(f"{a}-{b} ({s['gap_mean_mm']:.0f} mm apart)" for s in far for a, b in [s["patches"]])
        parts.append(f"the open seams farthest apart join patches {pairs}")
    seams = m.get("layout_seams_without_v", [])
    if seams:
        pairs = _first([f"{a}-{b}" for s in seams for a, b in [s["patches"]]])
        share = m.get("layout_lacing_share_without_v", 0.0)
        parts.append(f"{len(seams)} open seams no spanning tree can open as a V (patches {pairs}) carry "
                     f"{share:.0%} of the layout's lacing cost: the segmentation has no corner where they are")
    if parts:
        return "; ".join(parts)
    return (f"every seam is glued or opens as a V beside a touching edge, but matched points of the V's two sides "
            f"lie {m.get('layout_lacing_cost', 0.0):.0f} mm apart on average (layout_lacing_cost): "
            "the V's are wide (route.png)")


def _sheet_blame(m: Mapping[str, Any]) -> str:
    by_area = sorted(m.get("lacing_over_sheet_by_area", {}).items(), key=lambda kv: -kv[1])[:_SHOWN]
    parts = [f"area {a} {mm:.0f} mm" for a, mm in by_area]
    if m.get("transit_over_sheet_mm", 0.0) > 0:
        parts.append(f"transits {m['transit_over_sheet_mm']:.0f} mm at {_places(m.get('transit_over_sheet_list', []))}")
    return "string on the sheet: " + ", ".join(parts) if parts else ""


def check_lacing(m: Mapping[str, Any], targets: LacingTargets) -> list[dict[str, Any]]:
    """Each target with its figure, limit, whether it is met and, if not, what to blame.

    Parameters
    ----------
    m : mapping
        The run's metrics after the export (the lacing figures read from the files included).
    targets : LacingTargets

    Returns
    -------
    list of dict
        ``figure`` (the metric), ``value``, ``limit``, ``met`` and ``blame``
        (empty where met).
    """
    tunnels = max(int(m.get("tunnels", 0)), 1)
    rows = [
        ("lacing_over_sheet_fraction", m["lacing_over_sheet_fraction"], targets.over_sheet_fraction_max, _sheet_blame),
        ("lacing_crossings", m["lacing_crossings"], round(targets.crossings_per_tunnel_max * tunnels, 1), _crossings_blame),
        ("lacing_crossings_in_areas", m["lacing_crossings_in_areas"], targets.crossings_in_areas_max,
         lambda m: _crossings_blame(m, in_areas=True)),
        ("string_per_tunnel_mm", m["string_per_tunnel_mm"], targets.string_per_tunnel_max_mm,
         lambda m: _seams_blame(m, targets.string_per_tunnel_max_mm)),
        ("lacing_penetrations_in_sheet", m["lacing_penetrations_in_sheet"], targets.penetrations_in_sheet_max,
         lambda m: "at " + _places(m.get("lacing_penetrations_in_sheet_list", []))),
    ]
    out = []
    for figure, value, limit, blame in rows:
        met = value <= limit
        out.append({"figure": figure, "value": value, "limit": limit, "met": met, "blame": "" if met else blame(m)})
    return out


def missed_lines(checks: list[Mapping[str, Any]]) -> list[str]:
    """One line per missed target, for the run summary and the report."""
    return [f"{c['figure']} {c['value']} > {c['limit']}" + (f": {c['blame']}" if c["blame"] else "")
            for c in checks if not c["met"]]
