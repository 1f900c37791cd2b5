"""Lanes of the controller, the admittance and the allocation: B runs side by side give each run's scalar result.

The references are scalar objects (the path the nodes and agno-sim run), one per lane, fed the same values. Four
lanes with different clocks and pushes cover the horizontal-force (tilt) limit, rotor saturation in allocate_within
and rotor clipping, an estimate beyond the admittance's bound (hold) and a non-finite one, the acceleration, velocity
and workspace limits, and a repeated controller time. numpy's elementwise functions give math's bits here, and
lanes.matvec each lane's matrix products; only hypot may differ in the last bit, hence the 1e-12 tolerance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from agno_msgs_free_pkg.admittance import AdmittanceConfig, AdmittanceFilter
from agno_msgs_free_pkg.allocation import CarrierActuators, ControlAllocator
from agno_msgs_free_pkg.control import FlightController, Reference
from agno_msgs_free_pkg.model import VehicleParams

from agno_msgs_free_pkg import lanes

P = VehicleParams()
B, STEPS = 4, 300
# Small walls (0.4 m in x and y) so the reference brakes to them; the other settings the defaults.
CONFIG = AdmittanceConfig(workspace=(0.4, 0.4, 1.0))
TOL = 1e-12


class Recording(FlightController):
    """A scalar controller that notes whether the horizontal-force limit scaled its force: the backstepping force
    (control.py's docstring) recomputed from the update's inputs and the disturbance it adapted."""

    tilt_limited = False

    def update(self, t, eta, eta_dot, ref):
        out = super().update(t, eta, eta_dot, ref)
        g, m = self.position_gains, self.params.mass
        c1, c2 = np.array(g.c1), np.array(g.c2)
        e1, e_v = eta[:3] - ref.eta[:3], eta_dot[:3] - ref.eta_dot[:3]
        force = m * (ref.eta_ddot[:3] - c1 * e_v - e1 - c2 * (e_v + c1 * e1)) - self.disturbance
        force[2] = max(force[2] + m * self.params.g, 0.2 * m * self.params.g)
        self.tilt_limited |= math.hypot(force[0], force[1]) >= math.tan(g.max_tilt) * force[2] * (1 - 1e-12)
        return out


def trajectories(seed: int = 7) -> dict:
    """Per step k and lane b: times, estimates (4,), measured eta and eta_dot (6,), each (STEPS, ..., B)."""
    rng = np.random.default_rng(seed)
    k = np.arange(STEPS)[:, None]
    dt = np.array([0.01, 0.013, 0.007, 0.0105])
    t = np.array([0.0, 0.3, 1.1, 2.0]) + k * dt
    wrench = np.stack([amp * np.sin(0.02 * k * (1 + b) + rng.uniform(0, 6, 4)[None, :]) for b, amp in
                       enumerate(([2.0, 2.0, 1.0, 0.3], [40.0, -30.0, 20.0, 5.0], [3.0, 3.0, 3.0, 1.0],
                                  [1.0, 1.0, 0.5, 15.0]))], axis=-1) + 0.3 * rng.normal(size=(STEPS, 4, B))
    wrench[100:140, 0, 2] = 80.0  # beyond the 50 N bound: lane 2 holds
    wrench[200, 1, 2], wrench[201, 3, 2] = np.nan, np.inf
    eta = 0.05 * np.cumsum(rng.normal(size=(STEPS, 6, B)), axis=0)
    eta[:, 3:5] = 0.3 * np.tanh(eta[:, 3:5])
    eta[:, 5] = 3.0 * np.sin(0.01 * k + np.arange(B))  # yaw across +-pi: the yaw error wraps
    eta[:, 0, 1] += 5.0  # 5 m off in x: lane 1 asks for more horizontal force than the tilt limit allows
    eta_dot = rng.normal(size=(STEPS, 6, B)) * np.array([0.3, 0.3, 0.3, 0.5, 0.5, 0.2])[:, None]
    eta_dot[150:, 3:, 3] *= 8.0  # lane 3 turns fast: large attitude rate errors
    return dict(t=t, wrench=wrench, eta=eta, eta_dot=eta_dot)


def controller_time(t: np.ndarray) -> np.ndarray:
    """The controller's times: lane 3 repeats a time once (dt = 0 there: its command filter must not move)."""
    t = t.copy()
    t[120, 3] = t[119, 3]
    return t


def diff(a, b) -> float:
    """Largest |a - b| of the finite entries; the others must be the same."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    finite = np.isfinite(a)
    assert np.array_equal(finite, np.isfinite(b)) and np.array_equal(a[~finite], b[~finite], equal_nan=True)
    return float(np.abs(np.where(finite, a - b, 0.0)).max(initial=0.0))


def is_lane_state(value) -> bool:
    if value is None or type(value) is float:
        return True
    if type(value) is np.ndarray:
        return value.shape in ((B,), (value.shape[0], B))
    return type(value) in (list, tuple) and all(is_lane_state(v) for v in value)


def test_lanes_reproduce_scalar_objects():
    data = trajectories()
    t_ctl = controller_time(data["t"])
    start = np.array([0.1, -0.2, 1.0, 0.0, 0.0, 0.3])
    filt, ctl = AdmittanceFilter(CONFIG, start), FlightController(P)
    alloc, act = ControlAllocator(P), CarrierActuators(P)
    filters, controllers = [AdmittanceFilter(CONFIG, start) for _ in range(B)], [Recording(P) for _ in range(B)]
    worst = dict.fromkeys(("reference", "controller", "allocate_within", "produced", "rotor_forces"), 0.0)
    hit = dict.fromkeys(("hold", "velocity", "acceleration", "wall", "allocation", "clipping"), False)
    for k in range(STEPS):
        if k == 50:  # lane 0's reference found 1 m beyond its x wall (as after a workspace change): put back on it
            filt._pos[0] = filt._pos[0] + np.array([1.0, 0.0, 0.0, 0.0])
            filters[0]._pos[0] += 1.0
        ref = filt.update(data["t"][k], data["wrench"][k])
        w = ctl.update(t_ctl[k], data["eta"][k], data["eta_dot"][k], ref)
        u_q = alloc.allocate_within(w)
        unconstrained = alloc.allocate(w)  # beyond the rotors' range: produced clips
        produced, clipped = act.produced(u_q), act.produced(unconstrained)
        forces = act.limits.rotor_forces(unconstrained)
        assert ref.eta.shape == (6, B) and w.shape == (4, B) and u_q.shape == (8, B) and produced.shape == (4, B)
        for b in range(B):
            ref_b = filters[b].update(data["t"][k, b], data["wrench"][k, :, b])
            w_b = controllers[b].update(t_ctl[k, b], data["eta"][k, :, b], data["eta_dot"][k, :, b], ref_b)
            u_b = alloc.allocate_within(w_b)
            for key, lane, scalar in (("reference", np.r_[ref.eta[:, b], ref.eta_dot[:, b], ref.eta_ddot[:, b]],
                                       np.r_[ref_b.eta, ref_b.eta_dot, ref_b.eta_ddot]),
                                      ("controller", w[:, b], w_b), ("allocate_within", u_q[:, b], u_b),
                                      ("produced", produced[:, b], act.produced(u_b)),
                                      ("produced", clipped[:, b], act.produced(alloc.allocate(w_b))),
                                      ("rotor_forces", forces[..., b], act.limits.rotor_forces(alloc.allocate(w_b)))):
                worst[key] = max(worst[key], diff(lane, scalar))
            hit["hold"] |= not filters[b].usable(data["wrench"][k, :, b])
            hit["velocity"] |= bool(np.any(np.isclose(np.abs(ref_b.eta_dot[:3]), CONFIG.velocity_limit[:3])))
            hit["acceleration"] |= bool(np.any(np.isclose(np.abs(ref_b.eta_ddot[[0, 1, 2, 5]]),
                                                          CONFIG.acceleration_limit)))
            hit["wall"] |= bool(np.any(np.isclose(np.abs(ref_b.eta[:2] - start[:2]), CONFIG.workspace[:2])))
            hit["allocation"] |= not np.allclose(u_b, alloc.allocate(w_b))
            hit["clipping"] |= act.limits.saturates(alloc.allocate(w_b))
    print("max |lanes - scalar|:", worst)
    assert all(hit.values()), hit
    assert any(c.tilt_limited for c in controllers) and not all(c.tilt_limited for c in controllers)
    assert max(worst.values()) <= TOL, worst
    for obj, state in ((filt, ("_t", "_pos", "_vel", "_acc")), (ctl, ("_t", "_disturbance", "_tilt"))):
        assert all(is_lane_state(getattr(obj, name)) for name in state)
    assert filt.healthy().shape == ctl.healthy().shape == (B,)


def test_masked_steps_match_scalar_objects_that_skip_them():
    """A lane masked out of a step (lanes.step_where) continues like a scalar object that never saw that step."""
    data = trajectories(seed=11)
    rng = np.random.default_rng(5)
    masks = rng.uniform(size=(STEPS, B)) < 0.6
    masks[0] = True
    filt, ctl = AdmittanceFilter(CONFIG), FlightController(P)
    filters, controllers = [AdmittanceFilter(CONFIG) for _ in range(B)], [FlightController(P) for _ in range(B)]
    last_ref, last_w = [None] * B, [None] * B
    worst = 0.0
    for k in range(STEPS):
        mask = masks[k]

        def step(k=k):
            ref = filt.update(data["t"][k], data["wrench"][k])
            return ref, ctl.update(data["t"][k], data["eta"][k], data["eta_dot"][k], ref)

        # The first update primes every lane (its state was None).
        ref, w = lanes.step_where((filt, ctl), mask, step) if k else step()
        for b in np.flatnonzero(mask):
            last_ref[b] = filters[b].update(data["t"][k, b], data["wrench"][k, :, b])
            last_w[b] = controllers[b].update(data["t"][k, b], data["eta"][k, :, b], data["eta_dot"][k, :, b],
                                              last_ref[b])
            worst = max(worst, diff(ref.eta[:, b], last_ref[b].eta), diff(w[:, b], last_w[b]))
        # The state of every lane, stepped or not, is its scalar object's.
        kept = filt.reference()
        for b in range(B):
            scalar = filters[b].reference()
            worst = max(worst, diff(kept.eta_dot[:, b], scalar.eta_dot), diff(kept.eta[:, b], scalar.eta))
            worst = max(worst, diff(np.array(ctl._disturbance)[:, b], controllers[b].disturbance),
                        diff(np.array(ctl._tilt)[:, b], controllers[b]._tilt), diff(ctl._t[b], controllers[b]._t))
    print("max |lanes - scalar| with masks:", worst)
    assert worst <= TOL


def test_gather_step_scatter_is_the_masked_step():
    """Stepping a gather of the stepping lanes (lanes.gather, lanes.scatter) gives the masked step's state and
    outputs, bit for bit, for the admittance and the controller."""
    data = trajectories(seed=13)
    rng = np.random.default_rng(6)
    masked, compact = (AdmittanceFilter(CONFIG), FlightController(P)), (AdmittanceFilter(CONFIG), FlightController(P))

    def step(filt, ctl, k, pick):
        ref = filt.update(data["t"][k][pick], data["wrench"][k][:, pick])
        return ref, ctl.update(data["t"][k][pick], data["eta"][k][:, pick], data["eta_dot"][k][:, pick], ref)

    everything = np.arange(B)
    for objects in (masked, compact):
        step(*objects, 0, everything)
    for k in range(1, STEPS):
        index = np.sort(rng.choice(B, rng.integers(1, B + 1), replace=False))
        ref, w = lanes.step_where(masked, np.isin(everything, index), lambda: step(*masked, k, everything))
        subs = [lanes.gather(obj, index, B) for obj in compact]
        sub_ref, sub_w = step(*subs, k, index)
        for obj, sub in zip(compact, subs):
            lanes.scatter(obj, sub, index, B)
        assert np.array_equal(sub_w, w[:, index], equal_nan=True)
        assert np.array_equal(sub_ref.eta, ref.eta[:, index], equal_nan=True)
        for a, b in zip(masked, compact):
            for key in ("_t", "_pos", "_vel", "_acc", "_disturbance", "_tilt"):
                if hasattr(a, key):
                    shape = np.broadcast_shapes(np.shape(getattr(a, key)), np.shape(getattr(b, key)))
                    assert np.array_equal(np.broadcast_to(getattr(a, key), shape),
                                          np.broadcast_to(getattr(b, key), shape), equal_nan=True), (key, k)


def test_lanes_refuse_what_only_one_run_supports():
    t, wrench = np.array([0.1, 0.2]), np.zeros((4, 2))
    with pytest.raises(ValueError, match="lanes"):
        AdmittanceFilter().update(t, wrench, desired=Reference.hold(np.zeros(6)))
    with pytest.raises(ValueError, match="lanes"):
        AdmittanceFilter(AdmittanceConfig(dead_band=(0.5,) * 4)).update(t, wrench)
    # No check raises in lanes: a non-finite estimate holds its lane, the others move.
    ref = AdmittanceFilter().update(t, np.array([[np.nan, 5.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]))
    assert ref.eta_ddot[0, 0] == 0.0 and ref.eta_ddot[0, 1] > 0.0
