"""Evaluation metrics: the four channels the paper reports and their RMSE."""

from __future__ import annotations

import math

import numpy as np

from . import lanes

CHANNELS = ("fx", "fy", "fz", "mz")
"""f_x, f_y, f_z (world ENU, N) and m_z (torque about world z, N m)."""


def world_channels(wrench: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """[f_x, f_y, f_z, m_z] from [f_ex world, M_ex body] at attitude xi: m_z = (R(xi) M_body)_z.

    In Python floats (numpy scalars cost several times more): the closed loop calls it at every step. For B runs
    (lanes.py): wrench (6, B) and xi (>= 2, B) give (4, B)."""
    f1, f2, f3, m1, m2, m3 = lanes.rows(np.asarray(wrench, dtype=float))
    phi, theta = xi[0], xi[1]  # numpy scalars are fine here: math's functions return floats
    ops = lanes.of(phi)
    sf, cf = ops.sin(phi), ops.cos(phi)
    st, ct = ops.sin(theta), ops.cos(theta)
    return np.array([f1, f2, f3, -cf * st * m1 + sf * m2 + cf * ct * m3])


def rmse(estimate: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Per-channel root-mean-square error over rows of (N, 4) arrays of CHANNELS."""
    err = np.asarray(estimate, dtype=float) - np.asarray(truth, dtype=float)
    if err.ndim != 2 or err.shape[1] != 4:
        raise ValueError(f"rmse: expected (N, 4) arrays, got {err.shape}")
    return {c: float(np.sqrt(np.mean(err[:, i] ** 2))) for i, c in enumerate(CHANNELS)}


def metrics_table(truth_world: np.ndarray, estimates_world: dict[str, np.ndarray],
                  us_per_step: dict[str, float]) -> dict[str, dict]:
    """The metrics.json schema: {name: {"rmse": {fx, fy, fz, mz}, "us_per_step": float}}."""
    return {name: {"rmse": rmse(est, truth_world), "us_per_step": float(us_per_step.get(name, math.nan))}
            for name, est in estimates_world.items()}


def format_table(table: dict[str, dict]) -> str:
    """Fixed-width RMSE table for terminals."""
    lines = [f"{'estimator':<14}" + "".join(f"{c + (' [N m]' if c == 'mz' else ' [N]'):>12}" for c in CHANNELS)
             + f"{'us/step':>10}"]
    for name, row in table.items():
        rmses = row["rmse"] or dict.fromkeys(CHANNELS, math.nan)  # None: no truth to compare with
        lines.append(f"{name:<14}" + "".join(f"{rmses[c]:>12.4f}" for c in CHANNELS)
                     + f"{row['us_per_step']:>10.1f}")
    return "\n".join(lines)
