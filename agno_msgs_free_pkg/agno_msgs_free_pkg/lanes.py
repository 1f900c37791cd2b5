"""Lanes: the core's kernels run on one sample or on B independent runs side by side, with one implementation.

The per-step kernels (the estimators, controller, allocation, admittance and the plant's RK4) are compiled (numba)
and loop over B lanes themselves, lanes last; one run is B = 1 (``*_kernels.py``). The rest of the core (the
plant's inputs, the Euler conversions, the world channels, the pushes) is written in scalar arithmetic that runs on
Python floats, because one sample through numpy costs ~1 us per call (a node and ``agno-sim`` step one run at a
time), and on B runs at once when every scalar is a numpy array of shape (B,) -- a *lane value*: arithmetic
operators already work on both; the functions below are the ones that do not (``math`` takes floats only, builtin
``min``/``max`` and ``if`` need one truth value). Each dispatches on its arguments' type, so a float costs one extra
Python call and an array one numpy call for all B runs.

Conventions
-----------
* A lane value is a Python float or a float array of shape (B,), one entry per run (lane).
* A vector is a list of lane values, or an array of shape (n,) (one run) or (n, B) (lanes last, so a constant
  matrix maps it with ``matrix @ v`` either way, or with :func:`matvec` to each lane's bits); :func:`rows` turns
  either into its list of n lane values.
* A stack of matrices is (n, m) for one run or (B, n, m) for B (lanes first: numpy's batched linear algebra).
* A masked step (some lanes take a sample, others wait): :func:`step_where` steps every lane and puts back the
  state of the waiting ones. When only a few lanes step, :func:`gather` a copy of the object with just those lanes,
  step it, and :func:`scatter` it back: the same arithmetic per lane, on fewer lanes.

numpy's sin, cos, asin, atan2, exp and expm1 give the same bits as ``math``'s on this platform (checked by
test_lanes), so a lane reproduces a scalar run to rounding (matrix products aside: :func:`matvec`).
"""

from __future__ import annotations

import copy
import math
import sys
from collections.abc import Callable
from types import ModuleType
from typing import TypeVar

import numpy as np

_ARRAY = np.ndarray
T = TypeVar("T")


def is_lanes(*values) -> bool:
    """Whether any of the values is a lane array (B runs) rather than a float."""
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
exp = _unary(math.exp, np.exp)
expm1 = _unary(math.expm1, np.expm1)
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


def where(condition, a, b):
    """``a if condition else b`` per lane. For lanes both a and b are evaluated: keep them finite where unused
    (guard a division, do not rely on the branch)."""
    if type(condition) is _ARRAY or is_lanes(a, b):
        return np.where(condition, a, b)
    return a if condition else b


def isfinite(x):
    """math.isfinite per lane."""
    return np.isfinite(x) if type(x) is _ARRAY else math.isfinite(x)


def matvec(matrix: np.ndarray, v: np.ndarray) -> np.ndarray:
    """matrix @ v of a vector (n,), or of B lanes' vectors (n, B) with each lane's product the bits of its own
    vector's: one matrix product over all lanes sums in an order that differs from one vector's and depends on B."""
    if type(v) is _ARRAY and v.ndim == 2:
        return np.matmul(matrix, v.T[:, :, None])[..., 0].T
    return matrix @ v


def _where_floats(condition, a, b):
    return a if condition else b


# The float side of each function above (and rows of an (n,) array), called directly: a kernel that makes dozens of
# calls picks ``lanes`` or ``lanes.floats`` once per call, because each function's type check costs about as much as
# the float operation it dispatches (a controller update with ~40 of them ran 2.2x slower on one sample). A module
# object: its attributes are found faster than a namespace's.
floats = ModuleType(f"{__name__}.floats", "This module's functions for Python floats only.")
vars(floats).update(sin=math.sin, cos=math.cos, exp=math.exp, expm1=math.expm1, asin=math.asin, atan2=math.atan2,
                    minimum=min, maximum=max, where=_where_floats, isfinite=math.isfinite, rows=np.ndarray.tolist)


def of(*values) -> ModuleType:
    """The functions for the values' kind: this module if any is a lane array, :data:`floats` if all are floats."""
    return _THIS if is_lanes(*values) else floats


def columns(values) -> np.ndarray:
    """A vector's lane values as one C-contiguous float (n, B) array, B = 1 for one run (the compiled kernels'
    layout): from an (n,) or (n, B) array, or a list of floats and (B,) arrays. :func:`rows` of it, or of its
    column 0 for one run, gives the lane values back."""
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


def _gather(value, index: np.ndarray, count: int):
    if type(value) is _ARRAY:
        if value.shape[0 if value.ndim == 3 else -1] != count:
            raise TypeError(f"lanes.gather: an array {value.shape} that is not a state of {count} lanes")
        return value[index] if value.ndim == 3 else value[..., index]
    if type(value) in (list, tuple):
        return type(value)(_gather(v, index, count) for v in value)
    return value


def gather(obj, index: np.ndarray, count: int):
    """A shallow copy of ``obj`` (``count`` lanes) whose state holds only the lanes ``index`` (int array, in that
    order). Every array attribute, also inside lists and tuples, must be a lane value, a vector or a matrix stack
    (the state of a primed kernel; its constants are floats or objects, which the copy shares). Step the copy, then
    :func:`scatter` it back."""
    sub = copy.copy(obj)
    vars(sub).update((key, _gather(value, index, count)) for key, value in vars(obj).items())
    return sub


def put(index: np.ndarray, count: int, new, old):
    """``old`` (a state entry of ``count`` lanes, or one value for all) with the lanes ``index`` replaced by ``new``
    (their values, in that order): written into ``old`` if it is a writable array of all lanes, else into a new
    array; lists and tuples entry by entry. An unchanged float stays one."""
    if type(new) is _ARRAY or type(old) is _ARRAY or (isinstance(new, float | int) and isinstance(old, float | int)):
        if type(new) is not _ARRAY and type(old) is not _ARRAY and new == old:
            return old  # a lane value the same in every lane (a float) that the step left alone
        shape = np.shape(new) if type(new) is _ARRAY else np.shape(old)[:-1] + (len(index),)
        stack = len(shape) == 3  # matrices: lanes first
        shape = (count, *shape[1:]) if stack else (*shape[:-1], count)
        # In place: a state of B lanes is large (the EKF's P is B x 18 x 18) and only a few lanes change.
        full = old if type(old) is _ARRAY and old.shape == shape and old.flags.writeable else np.array(
            np.broadcast_to(old, shape), dtype=float)
        if stack:
            full[index] = new
        else:
            full[..., index] = new
        return full
    if type(new) in (list, tuple) and type(old) in (list, tuple) and len(new) == len(old):
        return type(new)(put(index, count, a, b) for a, b in zip(new, old))
    if new is old or new == old:
        return old
    raise TypeError(f"lanes.put: cannot put {type(new).__name__} into {type(old).__name__} per lane")


def scatter(obj, sub, index: np.ndarray, count: int) -> None:
    """Write the state of ``sub`` (a :func:`gather` of ``obj`` at ``index``, stepped or not) back into those lanes
    of ``obj`` (``count`` lanes; its arrays are written in place, see :func:`put`); the other lanes keep theirs."""
    state = vars(obj)
    for key, new in vars(sub).items():
        state[key] = put(index, count, new, state[key])


_THIS = sys.modules[__name__]


def step_where(objects, mask: np.ndarray, step: Callable[[], T]) -> T:
    """A masked step: ``step()`` steps every lane of ``objects`` (the others' sample is garbage), then the lanes where
    ``mask`` is False get back the state they had before (a :func:`gather` of them, put back by :func:`scatter`:
    only the waiting lanes are copied). Returns what ``step()`` returns. Every object must be primed in every lane."""
    idle = np.flatnonzero(~np.asarray(mask))
    count = len(mask)
    waiting = [gather(obj, idle, count) for obj in objects] if len(idle) else []
    out = step()
    for obj, sub in zip(objects, waiting):
        scatter(obj, sub, idle, count)
    return out
