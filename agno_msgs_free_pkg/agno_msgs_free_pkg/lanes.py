"""Lanes: the core's float formulas run on one value or on many at once, with one implementation.

A few functions of the core (the Euler conversions, the world channels, the allocation's products) are written in
scalar arithmetic that runs on Python floats, because one sample through numpy costs ~1 us per call (a node steps one
sample at a time), and on many values at once when every scalar is a numpy array of shape (B,) -- a *lane value*, e.g.
every step of a log (run_closed_loop's world channels). Arithmetic operators already work on both; the functions below
are the ones that do not (``math`` takes floats only, builtin ``min``/``max`` need one truth value). Each dispatches on
its arguments' type, so a float costs one extra Python call and an array one numpy call for all B values.

Conventions
-----------
* A lane value is a Python float or a float array of shape (B,).
* A vector is a list of lane values, or an array of shape (n,) or (n, B) (lanes last); :func:`rows` turns either
  into its list of n lane values, :func:`columns` into the (n, B) layout of the compiled kernels (``*_kernels.py``,
  B = 1 for one value).

numpy's sin, cos, asin and atan2 give the same bits as ``math``'s on this platform (checked by test_lanes).
"""

from __future__ import annotations

import math
import sys
from types import ModuleType

import numpy as np

_ARRAY = np.ndarray


def is_lanes(*values) -> bool:
    """Whether any of the values is a lane array rather than a float."""
    for v in values:
        if type(v) is _ARRAY:
            return True
    return False


def _unary(scalar, vector):
    def function(x):
        return vector(x) if type(x) is _ARRAY else scalar(x)
    function.__name__ = scalar.__name__
    function.__doc__ = f"math.{scalar.__name__} of a float, numpy's {vector.__name__} of lanes."
    return function


sin = _unary(math.sin, np.sin)
cos = _unary(math.cos, np.cos)
asin = _unary(math.asin, np.arcsin)


def atan2(y, x):
    """math.atan2 of floats, numpy's arctan2 of lanes."""
    return np.arctan2(y, x) if is_lanes(y, x) else math.atan2(y, x)


def minimum(a, b):
    """min(a, b) per lane. For floats it is builtin min (a NaN in ``a`` is returned, as np.minimum does)."""
    return np.minimum(a, b) if is_lanes(a, b) else min(a, b)


def maximum(a, b):
    """max(a, b) per lane. For floats it is builtin max (a NaN in ``a`` is returned, as np.maximum does)."""
    return np.maximum(a, b) if is_lanes(a, b) else max(a, b)


# The float side of each function above (and rows of an (n,) array), called directly: a kernel that makes dozens of
# calls picks ``lanes`` or ``lanes.floats`` once per call, because each function's type check costs about as much as
# the float operation it dispatches (a controller update with ~40 of them ran 2.2x slower on one sample). A module
# object: its attributes are found faster than a namespace's.
floats = ModuleType(f"{__name__}.floats", "This module's functions for Python floats only.")
vars(floats).update(sin=math.sin, cos=math.cos, asin=math.asin, atan2=math.atan2, minimum=min, maximum=max,
                    rows=np.ndarray.tolist)


def of(*values) -> ModuleType:
    """The functions for the values' kind: this module if any is a lane array, :data:`floats` if all are floats."""
    return _THIS if is_lanes(*values) else floats


def columns(values) -> np.ndarray:
    """A vector's lane values as one C-contiguous float (n, B) array, B = 1 for one value (the compiled kernels'
    layout): from an (n,) or (n, B) array, or a list of floats and (B,) arrays."""
    if type(values) is _ARRAY:
        return np.ascontiguousarray(values.reshape(len(values), -1), dtype=float)
    return stack(values).reshape(len(values), -1)


def rows(v) -> list:
    """The n lane values of a vector: an (n,) array -> n floats, an (n, B) array -> n (B,) arrays, a list as is."""
    if type(v) is _ARRAY:
        return v.tolist() if v.ndim == 1 else list(v)
    return list(v)


def stack(values) -> np.ndarray:
    """A vector's lane values (floats and (B,) arrays mixed) as one (n,) or (n, B) array."""
    if not is_lanes(*values):
        return np.array(values, dtype=float)
    return np.array(np.broadcast_arrays(*values), dtype=float)


_THIS = sys.modules[__name__]
