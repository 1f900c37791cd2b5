"""lanes.py: the primitives that let one scalar kernel run on floats or on B lanes, and what they promise.

The bit-for-bit claims are about this platform's numpy and libm (the docstring's premise): if one fails here, lanes
still agree with scalar runs to rounding, but test_lanes_loop's tolerances are the ones to look at."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agno_msgs_free_pkg import lanes

RNG = np.random.default_rng(42)
X = RNG.uniform(-4.0, 4.0, 20000)
Y = RNG.uniform(-4.0, 4.0, 20000)


@pytest.mark.parametrize(("name", "values"), [
    ("sin", X), ("cos", X), ("exp", X), ("expm1", X), ("asin", X / 4),
])
def test_unary_functions_give_maths_bits_per_lane(name, values):
    scalar = getattr(math, name)
    expected = np.array([scalar(v) for v in values.tolist()])
    np.testing.assert_array_equal(getattr(lanes, name)(values), expected)
    assert getattr(lanes, name)(0.5) == scalar(0.5) and type(getattr(lanes, name)(0.5)) is float


def test_atan2_gives_maths_bits_per_lane():
    np.testing.assert_array_equal(lanes.atan2(X, Y), [math.atan2(a, b) for a, b in zip(X.tolist(), Y.tolist())])
    assert lanes.atan2(0.5, -1.0) == math.atan2(0.5, -1.0)


def test_selections_propagate_nan_like_the_builtins():
    lane = np.array([np.nan, -3.0, 0.5, 9.0])
    np.testing.assert_array_equal(lanes.minimum(lanes.maximum(lane, -1.0), 1.0), [np.nan, -1.0, 0.5, 1.0])
    assert math.isnan(lanes.minimum(lanes.maximum(math.nan, -1.0), 1.0)) and lanes.minimum(9.0, 1.0) == 1.0
    np.testing.assert_array_equal(lanes.where(lane > 0, lane, 0.0), [0.0, 0.0, 0.5, 9.0])
    assert lanes.where(True, 1.0, 2.0) == 1.0 and lanes.maximum(1.0, 2.0) == 2.0
    assert lanes.of(lane) is lanes and lanes.of(1.0) is lanes.floats and lanes.floats.sin is math.sin


def test_matvec_gives_each_lane_its_own_products_bits_whatever_the_lane_count():
    matrix = RNG.standard_normal((4, 8))
    vectors = RNG.standard_normal((8, 37))
    whole = lanes.matvec(matrix, vectors)
    for b in range(37):
        np.testing.assert_array_equal(whole[:, b], matrix @ vectors[:, b])
    np.testing.assert_array_equal(lanes.matvec(matrix, vectors[:, :3]), whole[:, :3])


class _State:
    def __init__(self) -> None:
        self.t = np.array([0.0, 0.0, 0.0])
        self.vector = [np.zeros(3), 1.0]
        self.stack = np.zeros((3, 2, 2))
        self.name = "fixed"

    def step(self) -> None:
        self.t = self.t + 1.0
        self.vector[0] += 5.0  # in place: the waiting lanes must have been copied
        self.vector[1] = self.vector[1] * 2.0
        self.stack = self.stack + np.arange(3.0)[:, None, None]


def test_step_where_restores_the_lanes_that_did_not_step():
    state = _State()
    mask = np.array([True, False, True])
    assert lanes.step_where([state], mask, lambda: state.step() or "stepped") == "stepped"
    np.testing.assert_array_equal(state.t, [1.0, 0.0, 1.0])
    np.testing.assert_array_equal(state.vector[0], [5.0, 0.0, 5.0])
    np.testing.assert_array_equal(state.vector[1], [2.0, 1.0, 2.0])  # a float state becomes a lane value
    np.testing.assert_array_equal(state.stack[:, 0, 0], [0.0, 0.0, 2.0])  # 3-dim: lanes first
    assert state.name == "fixed"
    state.name = None
    with pytest.raises(TypeError, match="cannot put NoneType into str per lane"):
        lanes.step_where([state], mask, lambda: setattr(state, "name", "fixed"))


def test_stack_and_rows_round_trip():
    values = [1.0, np.array([2.0, 3.0])]
    stacked = lanes.stack(values)
    np.testing.assert_array_equal(stacked, [[1.0, 1.0], [2.0, 3.0]])
    assert [list(r) for r in lanes.rows(stacked)] == [[1.0, 1.0], [2.0, 3.0]]
    assert lanes.rows(np.array([1.0, 2.0])) == [1.0, 2.0] and lanes.stack([1.0, 2.0]).shape == (2,)
