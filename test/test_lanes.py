"""lanes.py: the primitives that let one float formula run on floats or on B lanes at once, and what they promise.

The bit-for-bit claims are about this platform's numpy and libm (the docstring's premise): if one fails here, a
formula's lanes still agree with its floats to rounding."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agno_msgs_free_pkg import lanes

RNG = np.random.default_rng(42)
X = RNG.uniform(-4.0, 4.0, 20000)
Y = RNG.uniform(-4.0, 4.0, 20000)


@pytest.mark.parametrize(("name", "values"), [
    ("sin", X), ("cos", X), ("asin", X / 4),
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
    assert lanes.maximum(1.0, 2.0) == 2.0
    assert lanes.of(lane) is lanes and lanes.of(1.0) is lanes.floats and lanes.floats.sin is math.sin


def test_stack_and_rows_round_trip():
    values = [1.0, np.array([2.0, 3.0])]
    stacked = lanes.stack(values)
    np.testing.assert_array_equal(stacked, [[1.0, 1.0], [2.0, 3.0]])
    assert [list(r) for r in lanes.rows(stacked)] == [[1.0, 1.0], [2.0, 3.0]]
    assert lanes.rows(np.array([1.0, 2.0])) == [1.0, 2.0] and lanes.stack([1.0, 2.0]).shape == (2,)
