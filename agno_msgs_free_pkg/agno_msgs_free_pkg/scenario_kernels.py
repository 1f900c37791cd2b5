"""A scenario's push (scenarios.py: its keyframes linearly interpolated), compiled (numba): one implementation for
Scenario.wrench and for the compiled closed loop (loop_kernels).

The table is Scenario.push_table: keyframe times (n,) and rows [f_x, f_y, f_z, m_z] (n, 4); the push is (6,) [f world
(N), torque world (N m)]. It runs the float forms it replaced (bisect_right and the linear interpolation), bit for
bit.
"""

from __future__ import annotations

import numba
import numpy as np

from .kernel_support import JIT


@numba.njit(**JIT)
def push(times: np.ndarray, rows: np.ndarray, t: float, out: np.ndarray) -> None:
    """out (6,) = the push at time t (s) of the keyframe times (n,) and rows [f_x, f_y, f_z, m_z] (n, 4)."""
    count = len(times)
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


def warm_up() -> None:
    """Load (or, the first time, compile) :func:`push` for the argument types scenarios.py passes."""
    push(np.zeros(2), np.zeros((2, 4)), 0.0, np.empty(6))
