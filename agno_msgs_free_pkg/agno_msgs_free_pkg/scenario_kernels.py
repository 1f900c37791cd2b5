"""A scenario's push (scenarios.py: its keyframes linearly interpolated), compiled (numba): one implementation for
Scenario.wrench and for the compiled closed loop (loop_kernels).

Tables are lanes first: keyframe times (B, n) and rows [f_x, f_y, f_z, m_z] (B, n, 4), lane b's first count[b] entries
its own (a scenario is B = 1: Scenario.push_table); the push is lanes last, (6, B) [f world (N), torque world (N m)].
Each lane runs the float forms these replaced (bisect_right and the linear interpolation), bit for bit.
"""

from __future__ import annotations

import numba
import numpy as np

from .kernel_support import JIT


@numba.njit(**JIT)
def push_lane(times: np.ndarray, rows: np.ndarray, count: int, t: float, out: np.ndarray) -> None:
    """out (6,) = the push at time t (s) of the table times (count,), rows (count, 4)."""
    lo, hi = 0, count
    while lo < hi:  # bisect_right: the first keyframe after t (a NaN t is after every one, as bisect counts)
        mid = (lo + hi) // 2
        if t < times[mid]:
            hi = mid
        else:
            lo = mid + 1
    out[3] = out[4] = 0.0
    if lo == 0 or lo == count:
        i = 0 if lo == 0 else count - 1
        out[0], out[1], out[2], out[5] = rows[i, 0], rows[i, 1], rows[i, 2], rows[i, 3]
        return
    t0, t1 = times[lo - 1], times[lo]
    a = (t - t0) / (t1 - t0)
    for j, row in enumerate((0, 1, 2, 5)):
        f, g = rows[lo - 1, j], rows[lo, j]
        out[row] = f + a * (g - f)


@numba.njit(**JIT)
def push(times: np.ndarray, rows: np.ndarray, count: np.ndarray, t: float, out: np.ndarray) -> None:
    """out (6, B) = each lane's push at the shared time t (s)."""
    value = np.empty(6)
    for b in range(len(count)):
        push_lane(times[b], rows[b], count[b], t, value)
        out[:, b] = value


def warm_up() -> None:
    """Load (or, the first time, compile) :func:`push` for the argument types scenarios.py passes, on one lane."""
    push(np.zeros((1, 2)), np.zeros((1, 2, 4)), np.full(1, 2, dtype=np.int64), 0.0, np.empty((6, 1)))
