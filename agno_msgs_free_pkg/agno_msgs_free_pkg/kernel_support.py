"""What every compiled kernel module (``*_kernels.py``, numba) shares: the compile options and Python's builtin
min/max rule, which the float forms the kernels replaced used (so the kernels keep their bits, NaN included)."""

from __future__ import annotations

import numba

JIT = dict(cache=True, nogil=True, error_model="numpy")
"""numba.njit options: cached machine code (``__pycache__`` beside the module), the GIL released, numpy's error
model (x / 0 is inf, no exception)."""


@numba.njit(**JIT)
def builtin_min(a: float, b: float) -> float:
    """Builtin min(a, b): a unless b < a (a NaN in b is passed over; min(nan, 0.0) is nan)."""
    return b if b < a else a


@numba.njit(**JIT)
def builtin_max(a: float, b: float) -> float:
    """Builtin max(a, b): a unless b > a (so max(0.0, nan) is 0.0 and max(nan, 0.0) nan)."""
    return b if b > a else a
