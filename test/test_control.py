"""Flight control: tilt mapping, NFTSMC attitude convergence, adaptive backstepping hold against a push."""

import numpy as np
import pytest
from agno_msgs_free_pkg.control import AttitudeGains, FlightController, PositionGains, Reference, sig
from agno_msgs_free_pkg.model import VehicleParams, rotation_matrix, wrap_angle
from agno_msgs_free_pkg.plant import PlantState, RigidBodyPlant

P = VehicleParams()


def test_sig_and_wrap():
    np.testing.assert_allclose([sig(x, 0.5) for x in (-4.0, 0.0, 9.0)], [-2.0, 0.0, 3.0])
    np.testing.assert_allclose(wrap_angle(np.array([np.pi + 0.1, -np.pi - 0.1, 0.3])), [-np.pi + 0.1, np.pi - 0.1, 0.3])


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_tilt_points_body_z_along_the_force(yaw):
    rng = np.random.default_rng(1)
    for _ in range(10):
        force = np.r_[rng.normal(size=2) * 10, 20 + rng.uniform(0, 20)]
        phi, theta = FlightController._tilt_from_force(force, yaw)
        np.testing.assert_allclose(rotation_matrix([phi, theta, yaw])[:, 2], force / np.linalg.norm(force), atol=1e-12)


def closed_loop(seconds, ref, push=None, start=None):
    plant = RigidBodyPlant(P, PlantState.at_rest(start))
    ctl = FlightController(P)
    push = push or (lambda _t: np.zeros(6))
    for k in range(int(seconds / 0.01)):
        t = k * 0.01
        w = ctl.update(t, plant.state.eta(), plant.state.eta_dot(), ref)
        plant.step(plant.allocator.allocate_within(w), 0.01, push)
    return plant, ctl


def test_attitude_and_yaw_converge_from_an_offset():
    plant, _ = closed_loop(12.0, Reference.hold(np.zeros(6)), start=np.array([0, 0, 0, 0.15, -0.1, 0.3]))
    np.testing.assert_allclose(plant.state.eta()[3:], 0.0, atol=1e-4)
    np.testing.assert_allclose(plant.state.eta()[:3], 0.0, atol=5e-3)


def test_position_hold_learns_a_constant_push():
    push = np.array([2.0, -1.0, 1.5, 0.0, 0.0, 0.0])
    plant, ctl = closed_loop(40.0, Reference.hold(np.zeros(6)), push=lambda _t: push)
    g, m = ctl.position_gains, P.mass
    c1, c2 = np.array(g.c1), np.array(g.c2)
    # Leakage steady state (hand-derived): e2 = sigma d^, e2 = c1 e1 at rest, and the force balance
    # d - d^ = m (e1 + c2 e2); so d^ = d / (1 + m sigma (1 + c1 c2) / c1) and p = e1 = sigma d^ / c1.
    expected = push[:3] / (1 + m * g.sigma * (1 + c1 * c2) / c1)
    np.testing.assert_allclose(ctl.disturbance, expected, rtol=1e-3)
    np.testing.assert_allclose(plant.state.position, g.sigma * expected / c1, rtol=1e-2)


def test_tracks_a_moving_reference():
    t_end, v = 6.0, np.array([0.5, -0.3, 0.2])
    plant = RigidBodyPlant(P, PlantState.at_rest())
    ctl = FlightController(P)
    for k in range(int(t_end / 0.01)):
        t = k * 0.01
        ref = Reference(np.r_[v * t, 0, 0, 0], np.r_[v, 0, 0, 0], np.zeros(6))
        plant.step(plant.allocator.allocate_within(ctl.update(t, plant.state.eta(), plant.state.eta_dot(), ref)), 0.01)
    np.testing.assert_allclose(plant.state.position, v * t_end, atol=0.05)


@pytest.mark.parametrize("bad", [dict(c1=(0.0, 1.0, 1.0)), dict(gamma=-1.0), dict(max_tilt=2.0), dict(sigma=-0.1)])
def test_invalid_position_gains(bad):
    with pytest.raises(ValueError):
        PositionGains(**bad)


@pytest.mark.parametrize("bad", [dict(g2=2.0), dict(g1=1.1, g2=1.2), dict(rho=1.0), dict(k1=(1.0, -1.0, 1.0))])
def test_invalid_attitude_gains(bad):
    with pytest.raises(ValueError):
        AttitudeGains(**bad)
