"""Synthetic designs for the export tests: a circle patch, tunnels on it, a zig-zag lacing."""

from __future__ import annotations

import numpy as np

from embroform.params import Params
from embroform.stitches import StitchPlan, TunnelSpec, build_stitch_plan

RADIUS = 30.0


def circle_contour(radius: float = RADIUS, n: int = 120, centre=(0.0, 0.0)) -> np.ndarray:
    """(n, 2) float: a regular polygon approximating a circle, mm."""
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([radius * np.cos(t), radius * np.sin(t)]) + np.asarray(centre)


def circle_tunnels(
    radius: float = RADIUS, angles_deg=range(0, 360, 60), centre=(0.0, 0.0)
) -> list[TunnelSpec]:
    """Tunnels on the circle: outward normal across, tangent along."""
    out = []
    for k, a in enumerate(angles_deg):
        t = np.radians(a)
        n = np.array([np.cos(t), np.sin(t)])
        out.append(
            TunnelSpec(
                radius * n + np.asarray(centre), n, np.array([-n[1], n[0]]), merge_set=k // 2
            )
        )
    return out


def zigzag_lacing(
    radius: float = RADIUS,
    inner: float = 5.0,
    outer: float = 18.0,
    step_deg: float = 30.0,
    arc_deg: float = 40.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A zig-zag lacing around the circle (floats of about 25 mm) ending in a curved run.

    Returns
    -------
    xy : (k, 2) float
    mask : (k,) bool
        Zig-zag vertices are stitch points; the final arc has shape vertices
        only between its two end stitch points.
    """
    angles = np.arange(0.0, 301.0, step_deg)
    radii = np.where(np.arange(len(angles)) % 2 == 0, radius + inner, radius + outer)
    zig = np.column_stack([radii * np.cos(np.radians(angles)), radii * np.sin(np.radians(angles))])
    r_arc = radii[-1]
    arc_t = np.radians(np.linspace(angles[-1], angles[-1] + arc_deg, 21)[1:])
    arc = np.column_stack([r_arc * np.cos(arc_t), r_arc * np.sin(arc_t)])
    xy = np.vstack([zig, arc])
    mask = np.zeros(len(xy), dtype=bool)
    mask[: len(zig)] = True
    mask[-1] = True
    return xy, mask


def small_plan(params: Params | None = None) -> tuple[StitchPlan, np.ndarray]:
    """The golden-file design: 6 tunnels on a 30 mm circle, 25 mm floats, one curved run."""
    params = params or Params()
    xy, mask = zigzag_lacing()
    return build_stitch_plan(xy, mask, circle_tunnels(), params), circle_contour()


def long_float_plan(
    float_mm: float = 60.0, params: Params | None = None
) -> tuple[StitchPlan, np.ndarray]:
    """The small design with one extra straight float of ``float_mm`` at the end."""
    params = params or Params()
    xy, mask = zigzag_lacing()
    end = xy[-1]
    direction = -end / np.hypot(*end)
    extra = end + np.array([-direction[1], direction[0]]) * float_mm
    xy = np.vstack([xy, extra])
    mask = np.append(mask, True)
    return build_stitch_plan(xy, mask, circle_tunnels(), params), circle_contour()


def ring_design(
    n_tunnels: int, radius: float, params: Params | None = None
) -> tuple[StitchPlan, np.ndarray]:
    """A larger design: ``n_tunnels`` tunnels on a circle and a zig-zag through all of them."""
    params = params or Params()
    angles = np.linspace(0.0, 360.0, n_tunnels, endpoint=False)
    tunnels = circle_tunnels(radius, angles)
    lace_r = np.where(np.arange(n_tunnels) % 2 == 0, radius + 5.0, radius + 25.0)
    t = np.radians(angles + 180.0 / n_tunnels)
    xy = np.column_stack([lace_r * np.cos(t), lace_r * np.sin(t)])
    return build_stitch_plan(xy, np.ones(len(xy), bool), tunnels, params), circle_contour(
        radius, 720
    )


def short_plan(params: Params | None = None) -> tuple[StitchPlan, np.ndarray]:
    """A design whose floats all fit one record (under 12.7 mm): every format can keep it."""
    params = params or Params()
    xy, mask = zigzag_lacing(inner=5.0, outer=9.0, step_deg=15.0, arc_deg=20.0)
    return build_stitch_plan(xy, mask, circle_tunnels(), params), circle_contour()
