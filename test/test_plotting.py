"""Tests of the figure writer: valid PNGs of sane size, shape checks, NaN tolerance."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from agno_msgs_free_pkg.plotting import CHANNELS, rmse, write_figures
from matplotlib.image import imread

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
NAMES = ("path_3d.png", "wrench_estimates.png", "wrench_errors.png")


def synthetic_run(n: int = 701, seed: int = 0):
    """A 14-s push: helical CoM path (world ENU, m), smooth true wrench (N, N m), two noisy estimates."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 14.0, n)
    position = np.column_stack([np.cos(0.4 * t), np.sin(0.4 * t), 1.0 + 0.05 * t])
    truth = np.column_stack([2 * np.sin(0.5 * t), 1.5 * np.cos(0.3 * t), 0.5 * np.sin(t), 0.3 * np.sin(0.2 * t)])
    estimates = {
        "agno": truth + 0.02 * rng.standard_normal(truth.shape),
        "ekf": truth + 0.1 * rng.standard_normal(truth.shape),
    }
    return t, position, truth, estimates


def assert_png(path: Path) -> None:
    assert path.is_file() and path.stat().st_size > 0
    assert path.stat().st_size < 500_000, f"{path.name} is {path.stat().st_size} bytes"
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    height, width = imread(path).shape[:2]
    assert 400 <= width <= 2000 and 400 <= height <= 2000, (width, height)


def test_writes_three_valid_pngs(tmp_path: Path) -> None:
    t, position, truth, estimates = synthetic_run()
    out = tmp_path / "figs" / "nested"  # created on demand
    paths = write_figures(t, position, truth, estimates, out, phases=[(0.0, 2.0, "init"), (8.0, 12.0, "reversal")])
    assert [p.name for p in paths] == list(NAMES)
    assert all(p.parent == out for p in paths)
    for p in paths:
        assert_png(p)


def test_non_finite_estimates_do_not_crash(tmp_path: Path) -> None:
    t, position, truth, estimates = synthetic_run()
    estimates["agno"][100:150, 0] = np.nan
    estimates["agno"][300, 2] = np.inf
    estimates["ekf"][:, 3] = np.nan  # a channel with no finite sample at all
    estimates["diverged"] = truth + np.linspace(0.0, 1e6, t.size)[:, None]
    for p in write_figures(t, position, truth, estimates, tmp_path):
        assert_png(p)


def test_no_estimators_no_force_no_motion(tmp_path: Path) -> None:
    t, position, truth, _ = synthetic_run(n=50)
    hover = np.tile(position[0], (t.size, 1))
    for p in write_figures(t, hover, np.zeros_like(truth), {}, tmp_path):
        assert_png(p)


@pytest.mark.parametrize(
    "change, reason",
    [
        (lambda d: d.update(t=d["t"][:-1]), "position"),
        (lambda d: d.update(t=d["t"][::-1].copy()), "non-decreasing"),
        (lambda d: d.update(position=d["position"][:, :2]), "position"),
        (lambda d: d.update(truth=d["truth"][:, :3]), "truth"),
        (lambda d: d.update(truth=np.full_like(d["truth"], np.nan)), "finite"),
        (lambda d: d["estimates"].update(ekf=d["estimates"]["ekf"][1:]), "'ekf'"),
        (lambda d: d["estimates"].update(ekf=d["estimates"]["ekf"].T), "'ekf'"),
        (lambda d: d.update(arrow_every=0.0), "arrow_every"),
        (lambda d: d.update(phases=[(5.0, 1.0, "backwards")]), "phase"),
        (lambda d: d.update(phases=[(1.0, 5.0)]), "phase"),
    ],
)
def test_bad_inputs_raise_value_error(tmp_path: Path, change, reason: str) -> None:
    t, position, truth, estimates = synthetic_run(n=20)
    args = {"t": t, "position": position, "truth": truth, "estimates": estimates, "arrow_every": 2.0, "phases": ()}
    change(args)
    with pytest.raises(ValueError, match=reason):
        write_figures(out_dir=tmp_path, **args)
    assert not any((tmp_path / name).exists() for name in NAMES)


def test_rmse_ignores_non_finite() -> None:
    assert rmse(np.array([3.0, np.nan, -4.0, np.inf])) == pytest.approx(np.sqrt(12.5))
    assert np.isnan(rmse(np.array([np.nan])))
    assert len(CHANNELS) == 4
