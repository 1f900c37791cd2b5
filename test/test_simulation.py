"""The closed loop on paper70: stable with and without noise, deterministic, and the CLI outputs."""

import json

import numpy as np
import pytest
from agno_msgs_free_pkg.cli import main
from agno_msgs_free_pkg.metrics import CHANNELS
from agno_msgs_free_pkg.scenarios import MeasurementNoise, get_scenario
from agno_msgs_free_pkg.simulation import run_closed_loop


@pytest.mark.parametrize("noisy", [False, True])
def test_paper70_closed_loop_is_stable(noisy):
    log = run_closed_loop(get_scenario("paper70"), ["agno"], noise=MeasurementNoise() if noisy else None,
                          rng=np.random.default_rng(0))
    assert np.all(np.isfinite(log.eta)) and np.all(np.isfinite(log.estimates["agno"]))
    assert np.abs(log.eta[:, 3:5]).max() < 0.2  # tilt
    assert np.abs(log.eta[:, :3] - log.reference[:, :3]).max() < 0.3  # tracks the admittance reference
    assert np.abs(log.eta[:, 5] - log.reference[:, 5]).max() < 0.2
    travelled = np.linalg.norm(log.eta[-1, :3] - log.eta[0, :3])
    assert travelled > 5.0  # the push really moved it (admittance follows the estimate)
    err = log.estimates_world["agno"] - log.truth_world
    assert np.sqrt(np.mean(err ** 2, axis=0)).max() < 1.5


def test_same_seed_same_run_other_seed_differs():
    sc = get_scenario("paper70").shortened(3.0)
    a, b, c = (run_closed_loop(sc, ["agno"], noise=MeasurementNoise(), rng=np.random.default_rng(s)) for s in (4, 4, 5))
    assert np.array_equal(a.estimates["agno"], b.estimates["agno"]) and np.array_equal(a.eta, b.eta)
    assert not np.array_equal(a.estimates["agno"], c.estimates["agno"])


def test_noise_requires_an_rng():
    with pytest.raises(ValueError, match="rng"):
        run_closed_loop(get_scenario("hover"), ["agno"], noise=MeasurementNoise())


def test_cli_writes_metrics_log_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["--scenario", "paper70", "--noise", "--duration", "2", "--estimators", "agno,ekf", "--out", str(out)]
    assert main(args) == 0
    table = json.loads((out / "metrics.json").read_text())
    assert set(table) == {"agno", "ekf"}
    for row in table.values():
        assert set(row["rmse"]) == set(CHANNELS) and row["us_per_step"] > 0
        assert all(np.isfinite(v) for v in row["rmse"].values())
    log = np.load(out / "log.npz")
    assert log["t"].shape == (201,) and log["estimate_world_ekf"].shape == (201, 4)
    header = (out / "log.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["t", "truth_fx", "truth_fy", "truth_fz", "truth_mz"]
    for png in ("path_3d.png", "wrench_estimates.png", "wrench_errors.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    printed = capsys.readouterr().out
    assert "agno" in printed and "fx [N]" in printed


def test_cli_refuses_unknown_estimator(tmp_path):
    with pytest.raises(SystemExit):
        main(["--estimators", "nope", "--out", str(tmp_path)])
