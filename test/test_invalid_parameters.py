"""The invalid-parameter table (issue 5): every node refuses each bad value with a reason, at start-up and live.

Start-up: ``parameter_overrides`` (what ``-p`` and ``--params-file`` become) -> the node constructor raises a
ValueError naming the parameter and giving the reason. Live: ``set_parameters`` -> successful False with the
reason ("read-only" for the fixed-at-start parameters), and the node keeps every parameter value, its
validated config and its core object (so its behaviour) exactly as they were. Real rclpy nodes on a private
Context; set_parameters needs no spinning, so no DDS traffic is involved.

``test/bench/invalid_parameter_table.py`` prints the same table (CASES) with the messages, as markdown.
"""

from __future__ import annotations

import math
from array import array

import pytest
from agno_controller.admittance_node import AdmittanceNode
from agno_controller.controller_node import ControllerNode
from agno_estimator.estimator_node import EstimatorNode
from agno_sim_node.plant_sim import PlantSimNode
from rclpy.parameter import Parameter
from ros_helpers import ros_context

pytestmark = pytest.mark.ros

NAN, INF = math.nan, math.inf
OUT_OF_RANGE, WRONG_TYPE = "out of range", "type"  # rclpy's own refusals (declared ranges and types)

# node kind -> (constructor, start-up overrides every instance gets, the table and core object to compare)
NODES = {
    "estimator (agno)": (EstimatorNode, [], lambda n: (n.settings, n._screen.estimator)),
    "estimator (ekf)": (EstimatorNode, [("estimator", "ekf")], lambda n: (n.settings, n._screen.estimator)),
    "admittance": (AdmittanceNode, [("start_pose", [0.0, 0.0, 1.0, 0.0]), ("workspace", [1.0, 1.0, 0.5])],
                   lambda n: (n.settings, n.filter, n.filter.config)),
    "controller": (ControllerNode, [], lambda n: (n.settings, n.controller)),
    "plant_sim": (PlantSimNode, [], lambda n: (n.runner.config, n.runner)),
}

# (node kind, parameter, invalid value, fragment of the reason expected both at start-up and live)
CASES = [
    ("estimator (agno)", "estimator", "nope", "unknown estimator 'nope'"),
    ("estimator (agno)", "estimator", 3, WRONG_TYPE),
    ("estimator (agno)", "dt", 0.0, OUT_OF_RANGE),
    ("estimator (agno)", "dt", -0.01, OUT_OF_RANGE),
    ("estimator (agno)", "dt", NAN, OUT_OF_RANGE),
    ("estimator (agno)", "dt", INF, OUT_OF_RANGE),
    ("estimator (agno)", "dt", 1, WRONG_TYPE),
    ("estimator (agno)", "k0", 0.0, OUT_OF_RANGE),
    ("estimator (agno)", "k0", -1.0, OUT_OF_RANGE),
    ("estimator (agno)", "k0", NAN, OUT_OF_RANGE),
    ("estimator (agno)", "k0", "big", WRONG_TYPE),
    ("estimator (agno)", "k0", True, WRONG_TYPE),
    ("estimator (agno)", "k1", -0.3, OUT_OF_RANGE),
    ("estimator (agno)", "k2", INF, OUT_OF_RANGE),
    ("estimator (agno)", "damping", 0.7, "damping needs a bandwidth"),
    ("estimator (agno)", "damping", -0.5, OUT_OF_RANGE),
    ("estimator (agno)", "bandwidth", [4.0] * 5, "bandwidth must be 6 values (or one) in [0.001, 10000] rad/s"),
    ("estimator (agno)", "bandwidth", [-4.0] * 6, "bandwidth[0] must be in [0.001, 10000] rad/s"),
    ("estimator (agno)", "bandwidth", [NAN] * 6, "bandwidth[0] must be in [0.001, 10000] rad/s"),
    ("estimator (agno)", "bandwidth", "wide", "bandwidth must be a double array"),
    ("estimator (agno)", "output_filter", [-1.0] * 6, "output_filter[0] must be in [0, 10000] rad/s"),
    ("estimator (agno)", "kappa_rate_compensation", 1.0, WRONG_TYPE),
    ("estimator (agno)", "wrench_frame", "ned", "wrench_frame must be one of ['body', 'world']"),
    ("estimator (agno)", "control_timeout", 0.0, OUT_OF_RANGE),
    ("estimator (agno)", "control_timeout", NAN, OUT_OF_RANGE),
    ("estimator (agno)", "queue_depth", 0, OUT_OF_RANGE),
    ("estimator (ekf)", "q_wrench", [-1.0] * 6, "q_wrench[0] must be in [1e-12, 1e+08] (unit of the field)"),
    ("estimator (ekf)", "r_eta", [1.0] * 4, "r_eta must be 6 values (or one) in [1e-12, 1e+08] (unit of the field)"),
    ("estimator (ekf)", "p0_wrench", [0.0], "p0_wrench[0] must be in [1e-12, 1e+08] (unit of the field)"),
    ("estimator (ekf)", "q_eta", [NAN], "q_eta[0] must be in [1e-12, 1e+08] (unit of the field)"),
    ("admittance", "mass", [0.0] * 4, "mass[0] must be in [0.001, 10000] kg | kg m^2"),
    ("admittance", "mass", [-0.95] * 4, "mass[0] must be in [0.001, 10000] kg | kg m^2"),
    ("admittance", "mass", [0.95] * 3, "mass must be 4 values (or one) in [0.001, 10000] kg | kg m^2"),
    ("admittance", "mass", [0.95] * 5, "mass must be 4 values (or one) in [0.001, 10000] kg | kg m^2"),
    ("admittance", "mass", [INF] * 4, "mass[0] must be in [0.001, 10000] kg | kg m^2"),
    ("admittance", "mass", 0.95, WRONG_TYPE),
    ("admittance", "mass", [1, 1, 1, 1], WRONG_TYPE),
    ("admittance", "damping", [-1.54] * 4, "damping[0] must be in [0, 10000] N s/m | N m s/rad"),
    ("admittance", "stiffness", [NAN] * 4, "stiffness[0] must be in [0, 10000] N/m | N m/rad"),
    ("admittance", "velocity_limit", [0.0] * 4, "velocity_limit[0] must be in [0.001, 100] m/s | rad/s"),
    ("admittance", "velocity_limit", [INF] * 4, "velocity_limit[0] must be in [0.001, 100] m/s | rad/s"),
    ("admittance", "acceleration_limit", [3.0, 3.0, 3.0, -0.3], "acceleration_limit[3] must be"),
    ("admittance", "workspace", [0.0, 1.0, 1.0], "workspace[0] must be in [0.001, 10000] m"),
    ("admittance", "workspace", [1.0, 1.0], "workspace must be 3 values (or one) in [0.001, 10000] m"),
    ("admittance", "workspace", [NAN, 1.0, 1.0], "workspace[0] must be in [0.001, 10000] m"),
    ("admittance", "wrench_bound", [0.0] * 4, "wrench_bound[0] must be in [0.001, 10000] N | N m"),
    ("admittance", "wrench_bound", [NAN] * 4, "wrench_bound[0] must be in [0.001, 10000] N | N m"),
    ("admittance", "estimate_timeout", 0.0, OUT_OF_RANGE),
    ("admittance", "estimate_timeout", NAN, OUT_OF_RANGE),
    ("admittance", "rate", 0.0, OUT_OF_RANGE),
    ("admittance", "rate", INF, OUT_OF_RANGE),
    ("admittance", "start_pose", [0.0, NAN, 1.0, 0.0], "start_pose must be 4 values [x, y, z, yaw]"),
    ("admittance", "start_pose", [0.0, 0.0, 1.0], "start_pose must be 4 values [x, y, z, yaw]"),
    ("controller", "c1", [-1.2] * 3, "c1[0] must be in [0.01, 100] 1/s"),
    ("controller", "c1", [1.2] * 2, "c1 must be 3 values (or one) in [0.01, 100] 1/s"),
    ("controller", "c1", "fast", WRONG_TYPE),
    ("controller", "c2", [0.0] * 3, "c2[0] must be in [0.01, 100] 1/s"),
    ("controller", "gamma", -2.0, OUT_OF_RANGE),
    ("controller", "gamma", NAN, OUT_OF_RANGE),
    ("controller", "gamma", 2, WRONG_TYPE),
    ("controller", "sigma", -0.02, OUT_OF_RANGE),
    ("controller", "sigma", INF, OUT_OF_RANGE),
    ("controller", "d_max", 0.0, OUT_OF_RANGE),
    ("controller", "max_tilt", 2.0, OUT_OF_RANGE),
    ("controller", "max_tilt", NAN, OUT_OF_RANGE),
    ("controller", "alpha", [NAN] * 3, "alpha[0] must be in [0.001, 1000]"),
    ("controller", "beta", [0.0] * 3, "beta[0] must be in [0.001, 1000]"),
    ("controller", "g1", 1.1, "g1 > g2"),
    ("controller", "g1", INF, OUT_OF_RANGE),
    ("controller", "g2", 2.5, OUT_OF_RANGE),
    ("controller", "g2", NAN, OUT_OF_RANGE),
    ("controller", "k1", [-36.0] * 3, "k1[0] must be in [0.001, 10000] 1/s^2"),
    ("controller", "k2", [1.0] * 4, "k2 must be 3 values (or one) in [0.001, 10000] 1/s^2"),
    ("controller", "rho", 1.0, OUT_OF_RANGE),
    ("controller", "filter_bandwidth", 0.0, OUT_OF_RANGE),
    ("controller", "max_angular_acceleration", [0.0] * 3, "max_angular_acceleration[0] must be"),
    ("controller", "weights", [1.0] * 7, "weights must be 8 values (or one) in [0.001, 1000]"),
    ("controller", "weights", [1.0] * 7 + [0.0], "weights[7] must be in [0.001, 1000]"),
    ("controller", "reference_timeout", 0.0, OUT_OF_RANGE),
    ("plant_sim", "scenario", "nope", "unknown scenario 'nope'"),
    ("plant_sim", "scenario_file", "/nonexistent/push.yaml", "cannot read it"),
    ("plant_sim", "rate", 0.0, OUT_OF_RANGE),
    ("plant_sim", "rate", -100.0, OUT_OF_RANGE),
    ("plant_sim", "rate", NAN, OUT_OF_RANGE),
    ("plant_sim", "rate", 100, WRONG_TYPE),
    ("plant_sim", "real_time_factor", 0.0, OUT_OF_RANGE),
    ("plant_sim", "duration", 100.0, "duration must be in [0, 70] s"),
    ("plant_sim", "duration", -1.0, OUT_OF_RANGE),
    ("plant_sim", "substeps", 0, OUT_OF_RANGE),
    ("plant_sim", "substeps", 2.0, WRONG_TYPE),
    ("plant_sim", "republish_period", -0.5, OUT_OF_RANGE),
    ("plant_sim", "seed", -1, OUT_OF_RANGE),
    ("plant_sim", "noise", "yes", WRONG_TYPE),
    ("plant_sim", "lockstep", "no", WRONG_TYPE),
    ("plant_sim", "truth_subscribers", -1, OUT_OF_RANGE),
]


def _id(case) -> str:
    kind, name, value, _ = case
    return f"{kind}-{name}={value!r}"


def _overrides(kind: str, extra=()) -> list[Parameter]:
    return [Parameter(name, value=value) for name, value in [*NODES[kind][1], *extra]]


def refuse_at_start(context, kind: str, name: str, value) -> str:
    """The ValueError message of starting ``kind`` with name=value ('' if it started: a defect)."""
    make = NODES[kind][0]
    try:
        node = make(context=context, parameter_overrides=_overrides(kind, [(name, value)]))
    except ValueError as err:
        return str(err)
    node.destroy_node()
    return ""


def refuse_live(node, name: str, value) -> tuple[bool, str]:
    (result,) = node.set_parameters([Parameter(name, value=value)])
    return result.successful, result.reason


def _values(node) -> dict:
    """Every declared parameter's value, arrays as lists (NaN-aware comparison below)."""
    return {name: (list(p.value) if isinstance(p.value, list | tuple | array) else p.value)
            for name, p in node.get_parameters_by_prefix("").items()}


def _same(a, b) -> bool:
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))


@pytest.fixture(scope="module")
def context():
    with ros_context() as (ctx, _executor):
        yield ctx


@pytest.fixture(scope="module")
def live(context):
    """One node of each kind, shared: refused changes must leave it as it was, so sharing is part of the test."""
    nodes = {kind: NODES[kind][0](context=context, parameter_overrides=_overrides(kind)) for kind in NODES}
    yield nodes
    for node in nodes.values():
        node.destroy_node()


@pytest.mark.parametrize("case", CASES, ids=_id)
def test_refused_at_start_up_with_the_parameter_named(context, case):
    kind, name, value, reason = case
    message = refuse_at_start(context, kind, name, value)
    assert message, f"{kind} started with {name}={value!r}"
    # Named as a parameter ('k0' from rclpy, k0=... from the table), not just inside the node's name.
    assert (f"'{name}'" in message or f"{name}=" in message) and reason in message, message


@pytest.mark.parametrize("case", CASES, ids=_id)
def test_refused_live_and_the_node_unchanged(live, case):
    kind, name, value, reason = case
    node = live[kind]
    before_values, before_state = _values(node), NODES[kind][2](node)
    ok, message = refuse_live(node, name, value)
    assert not ok, f"{kind} accepted {name}={value!r}"
    read_only = node.describe_parameter(name).read_only
    assert ("read-only" if read_only else reason) in message, message
    after_values, after_state = _values(node), NODES[kind][2](node)
    assert after_values.keys() == before_values.keys()
    assert all(_same(after_values[k], before_values[k]) for k in before_values), name
    assert all(a is b for a, b in zip(after_state, before_state)), "config or core object replaced"


@pytest.mark.parametrize(("kind", "name", "value"), [
    ("estimator (agno)", "k0", 1.0), ("admittance", "damping", [3.0] * 4), ("controller", "gamma", 1.0),
    ("plant_sim", "substeps", 4),
])
def test_a_valid_change_after_the_refusals_still_applies(live, kind, name, value):
    """Refusals leave nothing pending: the next valid change applies (replacing the config)."""
    node = live[kind]
    before = NODES[kind][2](node)[0]
    ok, message = refuse_live(node, name, value)
    assert ok, message
    assert NODES[kind][2](node)[0] is not before and _same(_values(node)[name], value)
