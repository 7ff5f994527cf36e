"""Property tests: any route and tunnels in the hoop give files that pass the read-back checks."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from embroform.export import centre_design
from embroform.export.decode import decode_exp
from embroform.export.embroidery import FORMATS, FormatRefused, encode_verified, lacing_float_jumps
from embroform.export.laser import contour_rings
from embroform.params import Params
from embroform.stitches import StitchKind as K
from embroform.stitches import TunnelSpec, build_stitch_plan

from .designs import circle_contour

P = Params()
coord = st.floats(-90.0, 90.0, allow_nan=False)
point = st.tuples(coord, coord)


@st.composite
def designs(draw):
    lace = np.array(draw(st.lists(point, min_size=2, max_size=25)))
    mask = np.array(
        [True, *draw(st.lists(st.booleans(), min_size=len(lace) - 2, max_size=len(lace) - 2)), True]
    )
    angles = draw(st.lists(st.floats(0.0, 2 * np.pi), min_size=1, max_size=12))
    tunnels = []
    for k, t in enumerate(angles):
        n = np.array([np.cos(t), np.sin(t)])
        tunnels.append(TunnelSpec(60.0 * n, n, np.array([-n[1], n[0]]), k))
    return build_stitch_plan(lace, mask, tunnels, P)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(designs())
def test_exp_always_verifies_and_dst_jef_are_written_only_when_safe(plan):
    plan, _, _ = centre_design(plan, contour_rings(circle_contour(60.0)))
    data, figures = encode_verified(plan, "exp", P.hoop)
    d = decode_exp(data)
    assert figures["stitches"] == int((plan.kinds == K.STITCH).sum())
    assert d.count(K.COLOR_CHANGE) == 1
    for fmt in ("dst", "jef"):
        jumps = lacing_float_jumps(plan, FORMATS[fmt].max_move_units)
        safe = jumps.max(initial=0) < 3 if fmt == "dst" else jumps.max(initial=0) == 0
        try:
            encode_verified(plan, fmt, P.hoop)
            assert safe
        except FormatRefused:
            assert not safe
