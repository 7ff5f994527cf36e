"""Two floats that cross twice trade the stretch between the crossings (embroform.lacing.uncross)."""

import numpy as np

from embroform.geometry2d import polyline_length, segment_crossings
from embroform.lacing.uncross import swap_double_crossings

A = np.array([[0.0, 0.0], [10.0, 0.0]])
B = np.array([[0.0, -1.0], [3.0, 1.0], [7.0, 1.0], [10.0, -1.0]])  # crosses A at x = 1.5 and x = 8.5
C = np.array([[5.0, 0.5], [5.0, 3.0]])  # crosses B's middle stretch only
NO_FIXED = np.zeros((0, 2, 2))


def _crossings(*paths):
    a = np.vstack([p[:-1] for p in paths])
    b = np.vstack([p[1:] for p in paths])
    return len(segment_crossings(a, b))


def test_two_crossings_become_two_touches_and_the_string_stays():
    (a, b), swaps = swap_double_crossings([A, B], [0, 0], NO_FIXED, [], lambda q: True)
    assert swaps == 1
    assert _crossings(A, B) == 2 and _crossings(a, b) == 0
    assert np.allclose([a[0], a[-1], b[0], b[-1]], [A[0], A[-1], B[0], B[-1]])  # the same tunnels joined
    assert np.isclose(polyline_length(a) + polyline_length(b), polyline_length(A) + polyline_length(B))
    assert np.allclose(a[1], [1.5, 0.0]) and np.allclose(b[1], [1.5, 0.0])  # they meet at the crossing point


def test_no_trade_where_a_crossing_point_cannot_be_a_stitch():
    paths, swaps = swap_double_crossings([A, B], [0, 0], NO_FIXED, [], lambda q: q[0] > 5)
    assert swaps == 0
    assert all(np.array_equal(p, q) for p, q in zip(paths, [A, B], strict=True))


def test_no_trade_that_moves_a_crossing_into_an_area():
    # A laces area 0, B is a transit, C laces area 0 and crosses only B's middle stretch: trading would
    # give that stretch, and its crossing with C, to A's area
    _, swaps = swap_double_crossings([A, B, C], [0, -1, 0], NO_FIXED, [], lambda q: True)
    assert swaps == 0
    _, swaps = swap_double_crossings([A, B, C], [0, -1, 1], NO_FIXED, [], lambda q: True)
    assert swaps == 1


def test_a_fixed_segment_never_moves_and_counts_for_the_areas():
    # the same with C as a pass of area 0
    fixed = C.reshape(1, 2, 2)
    _, swaps = swap_double_crossings([A, B], [0, -1], fixed, [0], lambda q: True)
    assert swaps == 0
    (a, b), swaps = swap_double_crossings([A, B], [0, -1], fixed, [1], lambda q: True)
    assert swaps == 1 and _crossings(a, b) == 0


def test_a_path_that_crosses_itself_loses_the_loop():
    loop = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 3.0], [3.0, 3.0], [3.0, -2.0], [10.0, -2.0]])  # crosses itself at (3, 0)
    (p,), _ = swap_double_crossings([loop], [0], NO_FIXED, [], lambda q: True)
    assert np.allclose(p, [[0.0, 0.0], [3.0, 0.0], [3.0, -2.0], [10.0, -2.0]])
    (p,), _ = swap_double_crossings([loop], [0], NO_FIXED, [], lambda q: False)  # no stitch may go there
    assert np.array_equal(p, loop)
