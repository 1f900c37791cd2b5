"""A RigidBodyPlant of B bodies: B runs side by side reproduce B scalar plants (lanes.py), and the lane forms of
ShiftingCom.at, euler_from_quaternion and body_rates_to_euler_rates give each lane's float result."""

from __future__ import annotations

import math

import numpy as np
import pytest
from agno_msgs_free_pkg.allocation import CarrierActuators, ControlAllocator
from agno_msgs_free_pkg.model import VehicleParams, body_rates_to_euler_rates, euler_from_quaternion
from agno_msgs_free_pkg.plant import ImperfectRotors, PlantState, RigidBodyPlant, RotorErrors, ShiftingCom
from agno_msgs_free_pkg.vehicles import RigidBodyParams, RotorAllocator, load_vehicle

P = VehicleParams()
BODIES = [P, RigidBodyParams(P.mass * 1.3, (3.227 * 1.2, 0.061 * 0.8, 3.277 * 1.25)),
          VehicleParams(mass=3.6, inertia=(3.4, 0.07, 3.45)), RigidBodyParams(P.mass * 0.85, (2.9, 0.055, 3.0), 9.79)]
# Small along x: T c_x pitches the beam, whose Iyy is 50x smaller than Ixx.
COMS = [(0.0, 0.0, 0.0), (0.001, -0.02, 0.01), ShiftingCom((0.0, 0.0, 0.0), (0.002, 0.03, 0.0), 1.0, 2.0),
        ShiftingCom((0.0005, 0.0, 0.02), (-0.001, 0.03, 0.0), 2.5)]
ERRORS = [None, RotorErrors((1.1, 0.9)), RotorErrors(time_constant=0.03), RotorErrors((0.8, 1.2), 0.05)]
B, STEPS, DT = len(BODIES), 500, 0.01
TOLERANCE = 1e-12  # the lanes' matrix products (BLAS over (n, B)) round differently from a run's (n,)


def _pushes(seed: int):
    """(lanes' human, lane b's human) pushing every axis differently per lane; the lanes' gives 6 lane values with f_z
    one float shared by all lanes (the plant takes a list that mixes them) or the (6, B) array of the same values."""
    rng = np.random.default_rng(seed)
    amplitude, omega, phase = rng.uniform(0.5, 4.0, (6, B)), rng.uniform(0.5, 5.0, (6, B)), rng.uniform(0, 6, (6, B))
    amplitude[3:] *= np.array([0.3, 0.005, 0.3])[:, None]  # N m; pitch: Iyy is small

    def rows(t: float) -> list:
        w = amplitude * np.sin(omega * t + phase)
        return [w[0], w[1], 2.0 * math.sin(1.3 * t), w[3], w[4], w[5]]

    def lane(b: int):
        return lambda t: np.array([v if isinstance(v, float) else v[b] for v in rows(t)])

    return rows, lane


def _commander(seed: int):
    """(k, eta, eta_dot) -> per-UAV commands (8, B): a PD hold of attitude and height about each lane's hover (the
    open-loop beam tumbles within seconds) plus seeded noise, with bursts that saturate rotors high and low."""
    rng = np.random.default_rng(seed)
    mass = np.array([b.mass for b in BODIES])
    weight, inertia = mass * np.array([b.g for b in BODIES]), np.array([b.inertia for b in BODIES]).T
    noise = np.array([0.3, 0.01, 0.01, 0.01] * 2)[:, None]  # N, N m
    allocation = ControlAllocator(P).matrix  # roll by differential thrust (eq. 9)

    def command(k: int, eta: np.ndarray, eta_dot: np.ndarray) -> np.ndarray:
        thrust = weight - mass * (2.0 * eta[2] + 2.0 * eta_dot[2])
        torque = -inertia * (16.0 * eta[3:] + 8.0 * eta_dot[3:])
        u = allocation @ np.concatenate([thrust[None], torque]) + rng.normal(0.0, 1.0, (8, B)) * noise
        if k % 100 < 4:
            u[[0, 4]] += rng.uniform(15.0, 25.0, (2, B))  # beyond the UAVs' 35 N
            u[[3, 7]] += rng.choice([-1.0, 1.0], B) * 1.5  # a yaw torque that needs rotor forces below 0
        return u

    return command


@pytest.mark.parametrize("form", ["list", "array"])
def test_lanes_reproduce_scalar_plants(form):
    rows, lane_push = _pushes(7)
    human = rows if form == "list" else (lambda t: np.array(np.broadcast_arrays(*rows(t))))
    actuators = CarrierActuators(P)
    plant = RigidBodyPlant(BODIES, substeps=2, actuators=actuators, com_offset=COMS, rotor_errors=ERRORS)
    runs = [RigidBodyPlant(BODIES[b], PlantState.at_rest(), 2, actuators=actuators, com_offset=COMS[b],
                           rotor_errors=ERRORS[b]) for b in range(B)]
    pushes = [lane_push(b) for b in range(B)]
    command, commands = _commander(11), []
    worst: dict[str, float] = {}
    tilt = 0.0

    def compare(name: str, lanes_value, per_lane) -> None:
        diff = np.abs(np.asarray(lanes_value) - np.stack(per_lane, axis=-1)).max()
        worst[name] = max(worst.get(name, 0.0), float(diff))

    for k in range(STEPS):
        eta, eta_dot = plant.state.measurement()
        tilt = max(tilt, float(np.abs(eta[3:5]).max()))
        compare("eta", eta, [r.state.measurement()[0] for r in runs])
        compare("eta_dot", eta_dot, [r.state.measurement()[1] for r in runs])
        compare("true_wrench", plant.true_wrench(human), [r.true_wrench(p) for r, p in zip(runs, pushes)])
        commands.append(command(k, eta, eta_dot))
        u = plant.step(commands[-1], DT, human)
        assert u.shape == (4, B)
        compare("u", u, [r.step(commands[-1][:, b], DT, p) for b, (r, p) in enumerate(zip(runs, pushes))])
        compare("state", plant.state.as_vector(), [r.state.as_vector() for r in runs])
    assert plant.time == runs[0].time
    print(f"lanes vs scalar plants ({form}, max tilt {tilt:.2f} rad): "
          + ", ".join(f"{name} {value:.1e}" for name, value in worst.items()))
    assert 0.02 < tilt < 1.0  # the runs move, and stay away from the Euler singularity the measurement has
    assert sum(actuators.limits.saturates(u[:, b]) for u in commands for b in range(B)) >= 4 * 5 * B
    assert max(worst.values()) <= TOLERANCE, worst


def test_shifting_com_lanes_are_each_offset():
    offsets = [*COMS, ShiftingCom((0.0, 0.01, 0.0), (0.02, 0.0, -0.01), 0.0, 0.5)]
    stacked = ShiftingCom.lanes(offsets)
    for t in [0.0, 0.25, 0.5, 0.7, 1.0, 1.5, 2.5, 2.9, 3.0, 3.1, 10.0]:
        got = stacked.at(t)
        for b, c in enumerate(offsets):
            expected = c.at(t) if isinstance(c, ShiftingCom) else c
            assert [float(v[b]) for v in got] == list(expected)
    with pytest.raises(ValueError, match="ShiftingCom.lanes: offset"):
        ShiftingCom.lanes([(0.0, 0.0, 2.0)])


def test_euler_lanes_are_each_run_bit_for_bit():
    rng = np.random.default_rng(5)
    q = rng.normal(size=(4, 64))
    q /= np.linalg.norm(q, axis=0)
    q[:, 0] = [math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0]  # r21 rounds above 1: the clip
    omega = rng.normal(size=(3, 64))
    xi = euler_from_quaternion(q)
    assert np.array_equal(euler_from_quaternion(list(q)), xi)
    rates = body_rates_to_euler_rates(xi, list(omega))
    assert xi.shape == rates.shape == (3, 64)
    for b in range(64):
        one = euler_from_quaternion(q[:, b].tolist())
        assert np.array_equal(xi[:, b], one)
        assert np.array_equal(rates[:, b], body_rates_to_euler_rates(one, omega[:, b].tolist()))


def test_lanes_refuse_what_they_cannot_run():
    x500 = load_vehicle("x500")
    with pytest.raises(ValueError, match="CarrierActuators"):
        RigidBodyPlant([x500], actuators=RotorAllocator(x500), com_offset=[(0.0, 0.0, 0.0)], rotor_errors=[None])
    with pytest.raises(ValueError, match="per-lane errors need the carrier's actuators"):
        ImperfectRotors(RotorAllocator(x500), [RotorErrors()])
    with pytest.raises(ValueError, match="per lane, got 2 bodies"):
        RigidBodyPlant([P, P], actuators=CarrierActuators(P), com_offset=[(0.0, 0.0, 0.0)], rotor_errors=[None, None])
    with pytest.raises(ValueError, match="per lane, got 2 bodies"):  # the one-run defaults are not per lane
        RigidBodyPlant([P, P], actuators=CarrierActuators(P))
    with pytest.raises(ValueError, match="start at rest"):
        RigidBodyPlant([P], PlantState.at_rest(), actuators=CarrierActuators(P), com_offset=[(0.0, 0.0, 0.0)],
                       rotor_errors=[None])
    with pytest.raises(ValueError, match="thrust_scale"):  # each lane's errors checked as its run's
        RigidBodyPlant([P, P], actuators=CarrierActuators(P), com_offset=[(0.0, 0.0, 0.0)] * 2,
                       rotor_errors=[None, RotorErrors((1.0,) * 3)])
