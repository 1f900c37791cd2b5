"""The robustness study's perturbations (study.py and the closed loop): each has an effect the estimators see, with a
number derived by hand; every config refuses what is out of range with its reason; the draws are seeded and stable.

Effect runs are noise-free hovers (or one slow push) with the admittance held (virtual mass 1e4 in x, y, z: the
reference moves at most |f| / 1e4 m/s^2, so m a is negligible against the effects checked) and the fast estimators
(agno_tuned, ekf); Table I's agno converges in ~2 s (erratum 11) and is left out to keep the runs short.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from agno_msgs_free_pkg.admittance import AdmittanceConfig
from agno_msgs_free_pkg.allocation import CarrierActuators
from agno_msgs_free_pkg.estimators import make_estimator
from agno_msgs_free_pkg.faults import DelayLine, FaultConfig, OdometryLatency
from agno_msgs_free_pkg.model import VehicleParams, hover_input
from agno_msgs_free_pkg.plant import ImperfectRotors, RigidBodyPlant, RotorErrors, ShiftingCom
from agno_msgs_free_pkg.scenarios import (
    PUSH_KINDS,
    MeasurementNoise,
    PushBounds,
    Scenario,
    get_scenario,
    random_pushes,
)
from agno_msgs_free_pkg.simulation import run_closed_loop
from agno_msgs_free_pkg.study import (
    RunParameters,
    StudyConfig,
    closed_loop_arguments,
    draw_run,
    run_seed,
    run_streams,
    varied_columns,
)
from agno_msgs_free_pkg.vehicles import load_vehicle

P = VehicleParams()
WEIGHT = P.mass * P.g  # 38.259 N
FAST = ["agno_tuned", "ekf"]
HELD = AdmittanceConfig(mass=(1e4,) * 4)


def still(duration: float) -> Scenario:
    return Scenario("still", ((0.0, 0.0, 0.0, 0.0, 0.0), (duration, 0.0, 0.0, 0.0, 0.0)))


def parameters(**changes) -> RunParameters:
    """Nominal values (nothing perturbed, no noise) with ``changes``: a run's draw written by hand."""
    values = dict(run=0, mass_scale=1.0, inertia_scale=(1.0, 1.0, 1.0), com=(0.0, 0.0), com_shift=(0.0, 0.0),
                  com_shift_time=0.0, thrust_scale=(1.0, 1.0), motor_lag=0.0, latency_ms=0.0, jitter_ms=0.0,
                  noise_scale=0.0, scenario=still(6.0))
    return RunParameters(**{**values, **changes})


def fly(study: StudyConfig, drawn: RunParameters, noise_rng=None, latency_rng=None, **extra):
    args = closed_loop_arguments(study, drawn, noise_rng, latency_rng)
    return run_closed_loop(estimators=FAST, **{**args, **extra})


def late_mean(log, name: str, column: int, since: float, world: bool = True) -> float:
    values = (log.estimates_world if world else log.estimates)[name]
    return float(values[log.t >= since, column].mean())


# ------------------------------------------------------------------------------------------ effects


def test_a_heavier_plant_is_seen_as_a_downward_push_of_the_extra_weight():
    # Plant 10 % heavier, model nominal, hovering still: f_hat = m_model a - (T - m_model g) with T = m_plant g at
    # rest, so f_hat_z = -(m_plant - m_model) g = -0.1 m g = -3.8259 N (tolerance: 0.01 N >> m a at 4e-4 m/s^2).
    log = fly(StudyConfig(measurement_noise=False, mass=0.1), parameters(mass_scale=1.1), admittance=HELD)
    for name in FAST:
        assert late_mean(log, name, 2, 5.0) == pytest.approx(-0.1 * WEIGHT, abs=0.01)
        assert abs(late_mean(log, name, 0, 5.0)) < 1e-3


def test_stronger_rotors_are_seen_as_an_upward_push():
    # Both quadrotors' thrust coefficients 10 % high: the body needs s T_reported = m g, so the estimators (told the
    # nominal T_reported) see f_z = (1 - 1/s) m g = 3.4781 N.
    log = fly(StudyConfig(measurement_noise=False, thrust=0.1), parameters(thrust_scale=(1.1, 1.1)), admittance=HELD)
    for name in FAST:
        assert late_mean(log, name, 2, 5.0) == pytest.approx((1 - 1 / 1.1) * WEIGHT, abs=0.01)


def test_thrust_errors_are_per_rotor_on_a_multirotor_preset():
    x500 = load_vehicle("x500")
    study = StudyConfig(measurement_noise=False, thrust=0.1, vehicle="x500")
    assert study.thrust_groups() == len(x500.rotors) == 4
    drawn = parameters(thrust_scale=(1.1,) * 4, scenario=still(5.0))
    log = fly(study, drawn, admittance=HELD)
    for name in FAST:
        assert late_mean(log, name, 2, 4.0) == pytest.approx((1 - 1 / 1.1) * x500.mass * x500.g, abs=0.01)


def test_a_static_com_offset_is_seen_as_the_thrust_moment_about_the_true_com():
    # CoM 2 cm forward: about it the thrust has the body moment c_x T about y (and none about x).
    log = fly(StudyConfig(measurement_noise=False, com=0.02), parameters(com=(0.02, 0.0)), admittance=HELD)
    thrust = float(log.u[log.t >= 5.0, 0].mean())
    assert thrust == pytest.approx(WEIGHT, rel=1e-3)
    for name in FAST:
        assert late_mean(log, name, 4, 5.0, world=False) == pytest.approx(0.02 * thrust, abs=1e-3)  # 0.765 N m
        assert abs(late_mean(log, name, 3, 5.0, world=False)) < 1e-6


def test_a_shifting_payload_appears_when_it_slides():
    # The CoM moves 2 cm to the left (+y) at t = 3 s over 0.5 s: from then on M_x = -c_y T = -0.765 N m.
    study = StudyConfig(measurement_noise=False, com_shift=0.02, com_shift_ramp=0.5)
    log = fly(study, parameters(com_shift=(0.0, 0.02), com_shift_time=3.0, scenario=still(7.0)), admittance=HELD)
    thrust = float(log.u[log.t >= 6.0, 0].mean())
    before = log.t < 3.0
    for name in FAST:
        assert np.abs(log.estimates[name][before, 3:]).max() < 1e-9
        assert late_mean(log, name, 3, 6.0, world=False) == pytest.approx(-0.02 * thrust, abs=1e-3)


def test_an_inertia_error_is_seen_as_a_torque_while_the_vehicle_accelerates_in_yaw():
    # A 0.1 N m yaw push, the yaw admittance without damping: the vehicle keeps accelerating in yaw. About z at level
    # attitude I_plant psi_dd = tau + m_z, and an estimator with I_model sees m_z_hat = m_z - (I_plant - I_model)
    # psi_dd: with Izz 20 % high that is 0.1 - 0.6554 psi_dd (psi_dd from the true state). Nominal: m_z_hat = 0.1.
    push = Scenario("yaw", ((0.0, 0.0, 0.0, 0.0, 0.0), (0.5, 0.0, 0.0, 0.0, 0.0), (0.7, 0.0, 0.0, 0.0, 0.1),
                            (5.0, 0.0, 0.0, 0.0, 0.1)))
    free_yaw = AdmittanceConfig(mass=(1e4, 1e4, 1e4, 0.95), damping=(1.54, 1.54, 1.54, 0.0))
    study = StudyConfig(measurement_noise=False, inertia=0.2)
    window = None
    for scale in (1.0, 1.2):
        log = fly(study, parameters(inertia_scale=(1.0, 1.0, scale), scenario=push), admittance=free_yaw)
        window = (log.t >= 3.0) & (log.t <= 5.0)
        psi_dd = float(np.gradient(log.eta_dot[:, 5], log.t)[window].mean())
        assert psi_dd > 0.05  # rad/s^2: it does accelerate
        expected = 0.1 - (scale - 1.0) * P.inertia[2] * psi_dd
        for name in FAST:
            seen = float(log.estimates_world[name][window, 3].mean())
            assert seen == pytest.approx(expected, abs=2e-3)
        if scale > 1:
            assert 0.1 - expected > 0.035  # the effect (0.04 N m) is far beyond the tolerance


def test_motor_lag_is_seen_as_the_thrust_that_has_not_come_yet():
    # A vertical push rising 1 N/s with the vehicle held: the controller lowers its thrust at ~1 N/s, a rotor lag tau
    # leaves the produced thrust tau dT/dt above the command the estimators are told: +tau * 1 N/s = +0.1 N of f_z.
    push = Scenario("lift", ((0.0, 0.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0, 0.0), (5.0, 0.0, 0.0, 4.0, 0.0),
                             (5.5, 0.0, 0.0, 4.0, 0.0)))
    study = StudyConfig(measurement_noise=False, motor_lag=0.2)
    plain, lagged = (fly(study, parameters(motor_lag=tau, scenario=push), admittance=HELD) for tau in (0.0, 0.1))
    window = (plain.t >= 3.0) & (plain.t <= 5.0)
    slope = np.polyfit(lagged.t[window], lagged.u[window, 0], 1)[0]
    assert slope == pytest.approx(-1.0, abs=0.01)
    for name in FAST:
        extra = lagged.estimates_world[name][window, 2] - plain.estimates_world[name][window, 2]
        assert float(extra.mean()) == pytest.approx(0.1 * -slope, abs=0.005)


def test_odometry_latency_delays_what_estimators_and_controller_see():
    # 30 ms = 3 samples: at t_k everything runs on the sample measured at t_{k-3}; estimates[k] is what a fresh
    # estimator fed samples 0..k-3 (with the input applied before each) returns, bit for bit.
    study = StudyConfig(latency=50.0)
    drawn = parameters(latency_ms=30.0, noise_scale=1.0, scenario=get_scenario("paper70").shortened(2.0))
    log = fly(study, drawn, noise_rng=np.random.default_rng(3))
    np.testing.assert_allclose(log.t[3:] - log.odometry_stamp[3:], 0.03, rtol=0, atol=1e-12)
    assert np.all(np.isnan(log.odometry_stamp[:3])) and np.all(log.estimates["ekf"][:3] == 0)
    replay = make_estimator("ekf", P, 0.01)
    for j in range(log.t.size - 3):
        again = replay.update(log.t[j], log.eta_meas[j], log.eta_dot_meas[j], log.u[j])
        np.testing.assert_array_equal(log.estimates["ekf"][j + 3], again)
    # The controller answers late samples too: the same run without latency flies differently.
    prompt = fly(StudyConfig(), parameters(noise_scale=1.0, scenario=drawn.scenario),
                 noise_rng=np.random.default_rng(3))
    np.testing.assert_array_equal(prompt.odometry_stamp, prompt.t)
    assert np.abs(prompt.eta - log.eta).max() > 1e-4


def test_jitter_spreads_the_delay_within_its_bound_in_order():
    study = StudyConfig(measurement_noise=False, latency=50.0, jitter=20.0)
    drawn = parameters(latency_ms=20.0, jitter_ms=15.0, scenario=still(2.0))
    log = fly(study, drawn, latency_rng=np.random.default_rng(1))
    age = np.round((log.t - log.odometry_stamp)[np.isfinite(log.odometry_stamp)], 9)
    # Sample j arrives at t_j + 20 ms + U(0, 15 ms): by t_j + 30 ms with probability 10/15 (every earlier sample is in
    # by then: FIFO adds nothing), else by t_j + 40 ms. So the newest sample at t_k is 30 ms old 2/3 of the time and
    # 40 ms old 1/3 of it (198 steps: the std of that fraction is 0.034).
    assert set(age.tolist()) == {0.03, 0.04}
    assert float(np.mean(age == 0.04)) == pytest.approx(1 / 3, abs=0.1)
    assert np.all(np.diff(log.odometry_stamp[np.isfinite(log.odometry_stamp)]) >= 0)  # FIFO


def test_noise_scale_multiplies_the_measurement_sigmas():
    log = fly(StudyConfig(noise=3.0), parameters(noise_scale=2.0, scenario=still(5.0)),
              noise_rng=np.random.default_rng(5), admittance=HELD)
    err = np.hstack([log.eta_meas - log.eta, log.eta_dot_meas - log.eta_dot]) / MeasurementNoise().sigmas()
    # 501 x 12 normals: the std of their std is 1/sqrt(2 n) = 0.9 %; 3 % is > 3 of those.
    assert float(err.std()) == pytest.approx(2.0, rel=0.03)


# ------------------------------------------------------------------------------------------ plant and links


def test_imperfect_rotors_scale_thrust_not_drag_and_lag_by_the_first_order_mean():
    nominal = CarrierActuators(P)
    command = nominal.allocator.allocate(np.array([WEIGHT, 0.0, 0.0, 0.5]))
    exact = nominal.produced(command)
    rotors = ImperfectRotors(nominal, RotorErrors(thrust_scale=(1.2, 0.8)))
    acting = rotors.acting(command, 0.01)
    np.testing.assert_allclose(rotors.produced(command), exact, atol=0)
    # Both UAVs carry half the weight here: 1.2 and 0.8 of it sum to the same T, and a roll torque
    # (1.2 - 0.8) (T/2) (+1 m) = 0.4 T/2 from the differential thrust; the yaw drag stays.
    assert acting[0] == pytest.approx(exact[0], rel=1e-12)
    assert acting[1] == pytest.approx(0.2 * WEIGHT, rel=1e-9)
    assert acting[3] == pytest.approx(exact[3], rel=1e-12)
    lag = ImperfectRotors(nominal, RotorErrors(time_constant=0.01))
    hover = nominal.allocator.allocate(hover_input(P))
    assert lag.acting(hover, 0.01)[0] == pytest.approx(WEIGHT)  # the first call starts at the command
    step = lag.acting(nominal.allocator.allocate(np.array([WEIGHT + 10.0, 0.0, 0.0, 0.0])), 0.01)
    # tau = dt: over the step the mean thrust is the command less 10 N (tau / dt)(1 - e^(-dt / tau)) = 6.32 N
    assert step[0] == pytest.approx(WEIGHT + 10.0 * (1 - (1 - math.exp(-1.0))), rel=1e-12)


def test_plant_reports_the_nominal_input_whatever_the_rotors_do():
    plain = RigidBodyPlant(P)
    strong = RigidBodyPlant(P, rotor_errors=RotorErrors(thrust_scale=(1.1, 1.1)))
    command = plain.allocator.allocate(hover_input(P))
    np.testing.assert_array_equal(strong.step(command, 0.01), plain.step(command, 0.01))
    # ... but the body climbs: a = 0.1 m g / m = 0.981 m/s^2
    assert strong.state.velocity[2] / 0.01 == pytest.approx(0.1 * P.g, rel=1e-9)
    assert abs(plain.state.velocity[2]) < 1e-12


def test_shifting_com_interpolates_its_offset():
    shift = ShiftingCom((0.0, 0.0, 0.0), (0.02, -0.04, 0.0), t0=1.0, ramp=2.0)
    assert shift.at(0.5) == (0.0, 0.0, 0.0) and shift.at(3.5) == (0.02, -0.04, 0.0)
    assert shift.at(2.0) == pytest.approx((0.01, -0.02, 0.0))
    assert ShiftingCom((0.0, 0.0, 0.0), (0.01, 0.0, 0.0), t0=1.0).at(1.0 + 1e-9) == (0.01, 0.0, 0.0)


def test_delay_line_delivers_in_order_after_the_latency():
    line = DelayLine(OdometryLatency(latency=0.03), None, 0.01, 6)
    assert [list(line.arrived(k)) for k in range(6)] == [[], [], [], [0], [1], [2]]
    assert line.arrival.tolist() == [3, 4, 5, 6, 6, 6]  # 6 = never (after the last step)
    jittery = DelayLine(OdometryLatency(latency=0.0, jitter=0.05), np.random.default_rng(0), 0.01, 200)
    delivered = [j for k in range(200) for j in jittery.arrived(k)]
    assert delivered == sorted(delivered) and len(delivered) >= 195
    # The schedule of one draw per step, written out: sample k is due at k dt + U(0, jitter), FIFO.
    rng, due, expected = np.random.default_rng(0), 0, []
    for k in range(200):
        due = max(k * 10_000_000 + round(float(rng.random()) * 0.05e9), due)
        expected.append(-(-due // 10_000_000))  # the first step at or after it
    assert jittery.arrival.tolist() == [min(s, 200) for s in expected]


# ------------------------------------------------------------------------------------------ refusals


@pytest.mark.parametrize(("config", "reason"), [
    (dict(mass=0.7), r"StudyConfig.mass must be in \[0, 0.5\] relative, got 0.7: half-width"),
    (dict(inertia=-0.1), r"StudyConfig.inertia must be in \[0, 0.5\]"),
    (dict(com=math.nan), r"StudyConfig.com must be in \[0, 0.1\] m, got nan: .*pitch torque authority"),
    (dict(com_shift=0.2), r"StudyConfig.com_shift must be in \[0, 0.1\] m"),
    (dict(thrust=True), r"StudyConfig.thrust must be in \[0, 0.3\]"),
    (dict(motor_lag="fast"), r"StudyConfig.motor_lag must be a number in \[0, 0.2\] s"),
    (dict(latency=500), r"StudyConfig.latency must be in \[0, 200\] ms, got 500: .*20 samples"),
    (dict(jitter=60), r"StudyConfig.jitter must be in \[0, 50\] ms"),
    (dict(noise=0.5), r"StudyConfig.noise must be in \[1, 10\] factor, got 0.5: .*log-uniform"),
    (dict(duration=1.0), r"StudyConfig.duration must be in \[2, 600\] s"),
    (dict(duration=80.0), r"must be <= 70 s for paper70"),
    (dict(scenario="circle"), r"StudyConfig.scenario must be one of paper70, random, got 'circle'"),
    (dict(driver="kalman"), r"StudyConfig.driver must be a registered estimator"),
    (dict(vehicle="no_such_vehicle"), r"no_such_vehicle"),
    (dict(measurement_noise="yes"), r"measurement_noise must be true or false"),
])
def test_invalid_studies_are_refused_with_their_reason(config, reason):
    with pytest.raises(ValueError, match=reason):
        StudyConfig(**config)


@pytest.mark.parametrize(("build", "reason"), [
    (lambda: RotorErrors(thrust_scale=(0.0, 1.0)), r"RotorErrors.thrust_scale\[0\] must be in \[0.5, 2\]"),
    (lambda: RotorErrors(time_constant=-0.01), r"RotorErrors.time_constant must be in \[0, 1\] s"),
    (lambda: OdometryLatency(latency=2.0), r"OdometryLatency.latency must be in \[0, 1\] s"),
    (lambda: OdometryLatency(jitter=math.inf), r"OdometryLatency.jitter must be in \[0, 1\] s"),
    (lambda: DelayLine(OdometryLatency(jitter=0.01), None, 0.01, 10), r"jitter of 0.01 s needs an rng"),
    (lambda: ShiftingCom((0.0, 0.0, 0.0), (2.0, 0.0, 0.0), 1.0), r"ShiftingCom: end must be 3 finite values within"),
    (lambda: ShiftingCom((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), -1.0), r"ShiftingCom: t0 must be finite and >= 0 s"),
    (lambda: ImperfectRotors(CarrierActuators(P), RotorErrors(thrust_scale=(1.0, 1.0, 1.0))),
     r"expected 2 \(one per quadrotor\) values, got 3"),
    (lambda: random_pushes(np.random.default_rng(0), 1.0), r"duration must be finite and >= 2 s, got 1.0"),
    (lambda: draw_run(StudyConfig(scenario="random"), np.random.default_rng(0)), r"needs a push_rng"),
    (lambda: run_seed(0, 4, 4), r"run must be in \[0, 4\), got 4"),
    (lambda: run_closed_loop(still(1.0), ["agno"], latency=OdometryLatency(0.01), faults=FaultConfig(),
                             fault_rng=np.random.default_rng(0)), r"latency and faults together"),
])
def test_invalid_perturbations_are_refused_with_their_reason(build, reason):
    with pytest.raises(ValueError, match=reason):
        build()


# ------------------------------------------------------------------------------------------ draws


def test_run_streams_are_the_spawned_children_of_the_study_seed():
    children = np.random.SeedSequence(42).spawn(10)
    for k in (0, 7):
        np.testing.assert_array_equal(run_seed(42, 10, k).generate_state(4), children[k].generate_state(4))
        streams = run_streams(42, 10, k)
        expected = [np.random.default_rng(s).random() for s in children[k].spawn(4)]
        assert [streams[name].random() for name in ("draw", "push", "noise", "latency")] == expected


def test_draws_stay_in_their_ranges_and_do_not_depend_on_what_else_varies():
    full = StudyConfig(mass=0.1, inertia=0.2, com=0.02, com_shift=0.03, thrust=0.05, motor_lag=0.05, latency=20.0,
                       jitter=5.0, noise=2.0, duration=20.0)
    rows = [draw_run(full, run_streams(7, 200, k)["draw"], run=k).row() for k in range(200)]
    for column, lo, hi in [("mass_scale", 0.9, 1.1), ("inertia_scale_y", 0.8, 1.2), ("com_x", -0.02, 0.02),
                           ("com_shift_y", -0.03, 0.03), ("com_shift_time", 5.0, 15.0), ("thrust_scale_2", 0.95, 1.05),
                           ("motor_lag", 0.0, 0.05), ("latency_ms", 0.0, 20.0), ("jitter_ms", 0.0, 5.0),
                           ("noise_scale", 0.5, 2.0)]:
        values = np.array([row[column] for row in rows])
        assert values.min() >= lo and values.max() <= hi, column
        assert values.max() - values.min() > 0.8 * (hi - lo), column  # uniform over most of the range
    assert np.median([row["noise_scale"] for row in rows]) == pytest.approx(1.0, abs=0.15)  # log-uniform
    mass_only = StudyConfig(mass=0.1, duration=20.0)
    for k in range(5):
        a = draw_run(full, run_streams(7, 200, k)["draw"], run=k)
        b = draw_run(mass_only, run_streams(7, 200, k)["draw"], run=k)
        assert a.mass_scale == b.mass_scale and b.com == (0.0, 0.0) and b.inertia_scale == (1.0, 1.0, 1.0)
    assert set(varied_columns(full)) == {"mass", "inertia", "com", "com_shift", "thrust", "motor_lag", "latency",
                                         "jitter", "noise"}
    assert varied_columns(mass_only) == {"mass": ["mass_scale"]}


def test_a_study_that_varies_nothing_is_the_plain_nominal_run():
    study = StudyConfig(duration=2.0)
    streams = run_streams(3, 5, 2)
    drawn = draw_run(study, streams["draw"], run=2)
    args = closed_loop_arguments(study, drawn, streams["noise"], streams["latency"])
    assert set(args) == {"scenario", "driver", "params", "noise", "rng"}
    log = run_closed_loop(estimators=["agno", "ekf"], **args)
    plain = run_closed_loop(get_scenario("paper70").shortened(2.0), ["agno", "ekf"], noise=MeasurementNoise(),
                            rng=np.random.default_rng(run_seed(3, 5, 2).spawn(4)[2]))
    for name in ("agno", "ekf"):
        np.testing.assert_array_equal(log.estimates[name], plain.estimates[name])
    np.testing.assert_array_equal(log.eta, plain.eta)


# ------------------------------------------------------------------------------------------ random pushes


def test_push_bounds_are_one_and_a_half_times_paper70s_extremes():
    b = PushBounds.paper70()
    assert b.force == (4.5, 3.0, 3.0)  # |f_x| 3, |f_y| 2, |f_z| 2 N in paper70
    assert b.force_norm == pytest.approx(1.5 * math.hypot(3.0, 1.5), abs=1e-9)  # (-3, 1.5, 0) N at 8.6-10 s
    assert b.torque == pytest.approx(0.6)  # 0.4 N m
    assert b.force_rate == pytest.approx(1.5 * math.hypot(5.0, 4.0) / 0.6, abs=1e-8)  # 33.4-34 s: (2.5,-2)->(-2.5,2)
    assert b.torque_rate == pytest.approx(1.5 * 0.8)  # 46.5-47.5 s: 0.4 -> -0.4 N m in 1 s
    assert b.min_ramp == pytest.approx(0.2)  # half of paper70's shortest ramp, 32.0-32.4 s


def test_random_pushes_keep_the_bounds_and_have_every_kind():
    b = PushBounds.paper70()
    kinds = set()
    for seed in range(20):
        scenario = random_pushes(np.random.default_rng(seed), 70.0)
        table = np.asarray(scenario.keyframes)
        assert table[0, 0] == 0.0 and table[-1, 0] == 70.0
        assert np.all(table[0, 1:] == 0) and np.all(table[-2:, 1:] == 0) and table[-2, 0] <= 68.0
        assert np.all(np.abs(table[:, 1:4]) <= np.array(b.force) + 1e-12)
        assert np.linalg.norm(table[:, 1:4], axis=1).max() <= b.force_norm + 1e-9
        assert np.abs(table[:, 4]).max() <= b.torque + 1e-12
        step = np.diff(table, axis=0)
        moving = np.any(step[:, 1:] != 0, axis=1)
        assert step[moving, 0].min() >= b.min_ramp - 1e-12
        assert (np.linalg.norm(step[moving, 1:4], axis=1) / step[moving, 0]).max() <= b.force_rate + 1e-9
        assert (np.abs(step[moving, 4]) / step[moving, 0]).max() <= b.torque_rate + 1e-9
        assert np.linalg.norm(table[:, 1:4], axis=1).max() > 1.0 and len(scenario.phases) >= 8
        kinds |= {label for _, _, label in scenario.phases}
    assert kinds == set(PUSH_KINDS)
    again = random_pushes(np.random.default_rng(3), 70.0)
    assert again.keyframes == random_pushes(np.random.default_rng(3), 70.0).keyframes
    assert again.keyframes != random_pushes(np.random.default_rng(4), 70.0).keyframes


def test_a_random_study_flies_its_drawn_push_scaled_to_the_vehicle():
    study = StudyConfig(scenario="random", duration=10.0, vehicle="x500")
    streams = run_streams(0, 3, 1)
    drawn = draw_run(study, streams["draw"], streams["push"], run=1)
    unscaled = random_pushes(run_streams(0, 3, 1)["push"], 10.0)
    x500 = load_vehicle("x500")
    force = x500.mass / P.mass
    np.testing.assert_allclose(np.asarray(drawn.scenario.keyframes)[:, 1:4],
                               np.asarray(unscaled.keyframes)[:, 1:4] * force, rtol=1e-12)
    assert drawn.row()["push_peak_force"] == pytest.approx(
        force * np.linalg.norm(np.asarray(unscaled.keyframes)[:, 1:4], axis=1).max())
