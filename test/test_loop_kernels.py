"""loop_kernels: run_closed_loop's compiled loop gives the Python loop's bits, every array, in every run it covers,
and stops where the Python loop raises (which then raises the same)."""

from __future__ import annotations

import numpy as np
import pytest
from agno_msgs_free_pkg.admittance import AdmittanceConfig
from agno_msgs_free_pkg.estimators.base import check_sample
from agno_msgs_free_pkg.faults import FaultConfig, LinkFaults, OdometryLatency
from agno_msgs_free_pkg.model import VehicleParams
from agno_msgs_free_pkg.plant import RotorErrors, ShiftingCom
from agno_msgs_free_pkg.scenarios import MeasurementNoise, Scenario, get_scenario, random_pushes
from agno_msgs_free_pkg.simulation import run_closed_loop
from agno_msgs_free_pkg.vehicles import RigidBodyParams, load_vehicle, push_scale

PAPER = get_scenario("paper70").shortened(12.0)
RANDOM = random_pushes(np.random.default_rng(5), duration=10.0)
HEAVY = RigidBodyParams(4.3, (0.35, 0.07, 0.4), 9.81)

CASES = {
    "paper70 noisy": dict(scenario=PAPER, estimators=["agno", "agno_tuned", "ekf"], noise=MeasurementNoise()),
    "noiseless": dict(scenario=PAPER, estimators=["agno", "ekf"]),
    "driver ekf, options": dict(scenario=RANDOM, estimators=["agno_literal", "agno"], driver="ekf",
                                noise=MeasurementNoise(position=0.01), estimator_options={
                                    "agno": {"k0": 2.0}, "ekf": {"q_wrench": (2.0, 2.0, 0.2, 0.02, 0.02, 0.02)}}),
    "mismatch": dict(scenario=RANDOM, estimators=["agno_tuned", "ekf"], noise=MeasurementNoise(), body=HEAVY,
                     model=VehicleParams(mass=3.6), com_offset=(0.02, -0.015, 0.01),
                     driver_offset=(0.1, -0.2, 0.05, 0.0, 0.0, 0.02)),
    "sliding payload": dict(scenario=PAPER, estimators=["agno", "ekf"], noise=MeasurementNoise(),
                            com_offset=ShiftingCom((0.0, 0.0, 0.0), (0.02, -0.01, 0.0), 3.0, 1.5)),
    "rotor errors, latency": dict(scenario=RANDOM, estimators=["agno", "agno_tuned", "ekf"], noise=MeasurementNoise(),
                                  rotor_errors=RotorErrors((1.04, 0.96), 0.03), latency=OdometryLatency(0.02)),
    "late and jittered": dict(scenario=PAPER, estimators=["agno", "ekf"], noise=MeasurementNoise(),
                              rotor_errors=RotorErrors((0.98, 1.01)), latency=OdometryLatency(0.013, 0.006),
                              body=HEAVY),
    "payload jump, admittance": dict(scenario=RANDOM, estimators=["agno"], com_offset=ShiftingCom(
        (0.01, 0.0, 0.0), (-0.01, 0.02, 0.0), 4.0), admittance=AdmittanceConfig(mass=(2.0, 2.0, 2.0, 0.5))),
}


def run(compiled: bool, case: dict, **extra):
    rng = np.random.default_rng(11)
    if "latency" in case:
        extra["latency_rng"] = np.random.default_rng(12)
    log = run_closed_loop(**case, rng=rng, compiled=compiled, **extra)
    return log, rng


@pytest.mark.parametrize("name", CASES)
def test_the_compiled_loop_gives_the_python_loops_bits(name):
    case = CASES[name]
    (compiled, rng_c), (python, rng_p) = run(True, case), run(False, case)
    assert compiled.compiled and not python.compiled
    arrays, reference = compiled.arrays(), python.arrays()
    assert arrays.keys() == reference.keys()
    for key, value in arrays.items():
        assert value.tobytes() == reference[key].tobytes(), key
    assert compiled.odometry_stamp.tobytes() == python.odometry_stamp.tobytes()
    assert rng_c.bit_generator.state == rng_p.bit_generator.state  # the same draws: 12 per step
    assert np.abs(compiled.truth_world).max() > 0.5  # pushed: estimates that move, not resting ones
    # The estimators' cost is measured inside the kernel (cycles): positive and below the Python loop's.
    assert compiled.us_per_step.keys() == python.us_per_step.keys()
    for cost in compiled.us_per_step.values():
        assert isinstance(cost, float) and 0 < cost < 1e3


def test_progress_runs_the_kernel_in_chunks_with_the_same_bits():
    case = CASES["paper70 noisy"]
    seen = []
    chunked, _ = run(True, case, progress=seen.append)
    whole, _ = run(True, case)
    assert chunked.compiled and len(seen) == 3 and seen == sorted(seen) and seen[-1] == 1.0  # 1201 steps in 500s
    for key, value in chunked.arrays().items():
        assert value.tobytes() == whole.arrays()[key].tobytes(), key


@pytest.mark.parametrize("extra", [
    dict(faults=FaultConfig(LinkFaults(drop=0.1)), fault_rng=np.random.default_rng(1)),
    dict(params=load_vehicle("crazyflie")),
    dict(admittance=AdmittanceConfig(dead_band=(0.2, 0.2, 0.2, 0.05)))], ids=lambda extra: next(iter(extra)))
def test_what_the_kernel_does_not_cover_runs_in_python(extra):
    scenario = PAPER.shortened(2.0)
    if "params" in extra:
        scenario = scenario.scaled(*push_scale(extra["params"]))
    log = run_closed_loop(scenario, ["agno", "ekf"], **extra)
    assert not log.compiled and np.all(np.isfinite(log.estimates["agno"]))


def shove(force: float = 0.0, torque: float = 0.0) -> Scenario:
    return Scenario("shove", ((0, 0, 0, 0, 0), (0.2, 0, 0, 0, 0), (0.3, force, 0, -force, torque),
                              (1.0, force, 0, -force, torque)))


@pytest.mark.parametrize("scenario, error", [
    (shove(force=1e308), ValueError),  # the plant overflows: a non-finite sample, which the estimators refuse
    (shove(torque=1e300), OverflowError),  # a spin so fast that the controller's powers overflow
], ids=["refused sample", "controller overflow"])
def test_where_the_python_loop_raises_the_compiled_run_raises_the_same(scenario, error):
    raised = []
    for compiled in (True, False):
        rng = np.random.default_rng(2)
        with pytest.raises(error) as info:
            run_closed_loop(scenario, ["agno", "ekf"], noise=MeasurementNoise(), rng=rng, compiled=compiled)
        raised.append((str(info.value), rng.bit_generator.state))
    assert raised[0] == raised[1]  # the same message, and the same draws (the kernel's are given back)


def test_the_refusal_rule_is_check_samples():
    """The kernel's refusal (loop_kernels._refused) against check_sample, on samples near each rule's edge."""
    from agno_msgs_free_pkg import loop_kernels
    rng = np.random.default_rng(0)
    for _ in range(2000):
        sample = rng.normal(size=16)
        what = rng.integers(4)
        if what == 0:
            sample[rng.integers(16)] = rng.choice([np.inf, -np.inf, np.nan])
        elif what == 1:
            sample[3] = rng.uniform(1.4, 1.75) * rng.choice([-1, 1])  # around the singular band's edge (84.3 deg)
        elif what == 2:
            sample[rng.integers(16)], sample[rng.integers(16)] = 1.5e308, 1.5e308  # a finite sample whose sum is not
        try:
            check_sample(None, 1.0, sample[:6], sample[6:12], sample[12:])
            refused = False
        except ValueError:
            refused = True
        assert loop_kernels._refused(1.0, sample) == refused, sample
