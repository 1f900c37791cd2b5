"""paper70 has the paper's four phases (erratum 16); the noise model is the errata's and is seeded."""

import numpy as np
import pytest
from agno_msgs_free_pkg.scenarios import MeasurementNoise, Scenario, get_scenario

S = get_scenario("paper70")


def window(t0, t1):
    t = np.arange(t0, t1, 0.01)
    return np.array([S.wrench(x) for x in t])


def test_duration_and_phases():
    assert S.duration == 70.0
    assert [p[:2] for p in S.phases] == [(0.0, 2.0), (8.0, 12.0), (32.0, 36.0), (43.0, 56.0)]


def test_rapid_start():
    w = window(0.0, 2.0)
    assert np.abs(w[:, 0]).max() >= 2.5 and np.argmax(np.abs(w[:, 0]) >= 2.5) * 0.01 < 1.0


def test_reversals():
    w = window(8.0, 12.0)
    assert w[:, 0].max() > 1.0 and w[:, 0].min() < -1.0


def test_bidirectional():
    w = window(32.0, 36.0)
    for ch in (0, 1):
        assert w[:, ch].max() > 1.0 and w[:, ch].min() < -1.0
    assert np.all(w[:, 0] * w[:, 1] <= 0)  # x and y pushed in opposite senses together


def test_coupled_force_torque():
    w = window(43.0, 56.0)
    both = (np.linalg.norm(w[:, :3], axis=1) > 1.0) & (np.abs(w[:, 5]) > 0.2)
    assert both.mean() > 0.5
    assert w[:, 5].max() > 0 and w[:, 5].min() < 0
    assert np.all(window(0.0, 43.0)[:, 5] == 0)  # torque only in the coupled phase


def test_interpolation_and_frame():
    assert S.wrench(0.8)[0] == pytest.approx(3.0)
    assert S.wrench(0.55)[0] == pytest.approx(1.5)
    assert np.all(S.wrench(20.0)[3:5] == 0)  # only world-z torque
    assert np.array_equal(S.wrench(1e3), S.wrench(70.0))


def test_shortened():
    s = S.shortened(10.0)
    assert s.duration == 10.0 and s.wrench(9.3)[0] == pytest.approx(S.wrench(9.3)[0])


@pytest.mark.parametrize("rows", [((0.0, 0, 0, 0, 0),), ((0.0, 0, 0, 0, 0), (0.0, 1, 1, 1, 1)),
                                  ((1.0, 0, 0, 0, 0), (2.0, 0, 0, 0, 0)), ((0.0, 0, 0, 0), (1.0, 0, 0, 0))])
def test_bad_keyframes(rows):
    with pytest.raises(ValueError):
        Scenario("bad", rows)


def test_unknown_scenario():
    with pytest.raises(ValueError, match="available"):
        get_scenario("nope")


def test_noise_model_is_the_errata_and_seeded():
    noise = MeasurementNoise()
    np.testing.assert_allclose(noise.sigmas(), np.repeat([0.003, 0.003, 0.02, 0.01], 3))
    a = noise.sample(np.zeros(6), np.zeros(6), np.random.default_rng(5))
    b = noise.sample(np.zeros(6), np.zeros(6), np.random.default_rng(5))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    draws = np.array([np.concatenate(noise.sample(np.zeros(6), np.zeros(6), np.random.default_rng(s)))
                      for s in range(2000)])
    np.testing.assert_allclose(draws.std(axis=0), noise.sigmas(), rtol=0.08)
    with pytest.raises(ValueError):
        MeasurementNoise(position=-1.0)
