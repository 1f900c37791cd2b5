"""The closed loop of simulation.run_closed_loop, compiled (numba): its step loop in one kernel that calls the
kernels every part already runs (plant, push, measurement, estimators, admittance, controller, allocation), in the
loop's order, so a run gives the bits of the Python loop (test_loop_kernels).

It covers the paper's carrier (a VehicleParams plant, with or without another rigid body, a static or sliding CoM
offset and rotor errors), with or without measurement noise (the normals drawn beforehand: the same stream) and
odometry latency (faults.DelayLine's schedule), any AGNO or EKF estimators and a driver offset, the admittance without
a dead band: every run of a robustness study. Faults, other vehicles and a dead band run the Python loop. A sample
an estimator would refuse, or a controller update that Python's float math would raise on, stops the kernel with a
status: the caller then runs the Python loop, which raises the same error.

Arrays are as in the kernels they feed (lanes last, one lane): the plant state (13, 1), commands (8, 1), the AGNO
states (n, 31, 1), the EKF states (n, 18, 1) and covariances (n, 1, 18, 18). Why: the Python loop spent ~140 us per
step around kernels that compute in ~14 (bench_batch: 0.99 s against 0.10 s for a noisy 70-s paper70 run).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

from .admittance_kernels import update as admittance_update
from .allocation_kernels import allocate_within, carrier_forces, carrier_produced
from .control_kernels import update as control_update
from .estimators.agno_kernels import update as agno_update
from .estimators.ekf_kernels import update as ekf_update
from .kernel_support import JIT
from .model import SINGULAR_COS_PHI
from .plant_kernels import body_z_and_torque, com_at, measure_lane, rk4, rotor_acting
from .scenario_kernels import push

OK, REFUSED, CONTROL_FAILED = 0, 1, 2  # statuses: the run finished; an estimator would refuse sample k; see above


@intrinsic
def _cycles(typingctx):
    """The CPU's cycle counter (rdtsc on x86): timing inside a kernel, converted to seconds by the caller."""
    def codegen(context, builder, signature, args):
        counter = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.IntType(64), []),
                                                 "llvm.readcyclecounter")
        return builder.call(counter, [])
    return types.uint64(), codegen


@numba.njit(**JIT)
def cycle_count() -> int:
    """The cycle counter, for the Python around :func:`run` (its seconds per cycle)."""
    return _cycles()


@numba.njit(**JIT)
def _refused(t: float, sample: np.ndarray) -> bool:
    """estimators.base.check_sample's refusal of [eta, eta_dot, u] (16,) at t: a non-finite sum (its order: t plus
    each part's sum) or a roll within the singular band."""
    total = t
    for begin, end in ((0, 6), (6, 12), (12, 16)):
        part = 0.0
        for i in range(begin, end):
            part += sample[i]
        total += part
    return not math.isfinite(total) or not abs(math.cos(sample[3])) >= SINGULAR_COS_PHI


@numba.njit(**JIT)
def run(k_begin: int, k_end: int, dt: float, substeps: int, arrivals: np.ndarray,
        x: np.ndarray, clock: np.ndarray, body: np.ndarray, to_rotors: np.ndarray, from_rotors: np.ndarray,
        gamma: np.ndarray, top: float, com: np.ndarray,
        erring: bool, rotor_matrix: np.ndarray, scale: np.ndarray, lag: np.ndarray, tau: np.ndarray,
        lagged: np.ndarray, push_times: np.ndarray, push_rows: np.ndarray,
        normals: np.ndarray, sigmas: np.ndarray,
        agno_c: np.ndarray, agno_x: np.ndarray, agno_row: np.ndarray,
        ekf_q: np.ndarray, ekf_r: np.ndarray, ekf_p0: np.ndarray, ekf_body: np.ndarray, f_index: np.ndarray,
        ekf_x: np.ndarray, ekf_p: np.ndarray, ekf_row: np.ndarray, driver: int, offset: np.ndarray,
        pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, adm_table: np.ndarray, at_start: np.ndarray,
        gains: np.ndarray, control: np.ndarray, per_rotor: np.ndarray, lower: np.ndarray, upper: np.ndarray,
        matrix: np.ndarray, u: np.ndarray, u_q: np.ndarray,
        rec: np.ndarray, est: np.ndarray, newest: np.ndarray, cycles: np.ndarray) -> tuple[int, int]:
    """Steps k_begin..k_end - 1 of run_closed_loop (module docstring), advancing every state argument in place.

    arrivals (steps + 1,): the odometry samples arrivals[k]..arrivals[k + 1] - 1 arrive at step k (faults.DelayLine;
    k..k without latency). x (13, 1) and clock [time (s), stamp of the newest sample taken (s)]: the plant's state
    and time, and the loop's; body (5, 1) the rigid body; to_rotors, from_rotors, gamma, top: the carrier's
    actuators (allocation_kernels.carrier_produced); com [start (3), end (3), t0, ramp] (m, s): the CoM offset
    (plant.ShiftingCom; a static one starts and ends there); if ``erring`` the rotors (rotor_matrix, scale, lag,
    tau, lagged: plant_kernels.rotor_acting) act instead of the nominal; push_*: the scenario's table
    (scenario_kernels, one lane). normals (steps, 12) or none (0 rows: no noise), sigmas (12,). The AGNO observers
    (agno_kernels constants and states) and EKFs (constants, states) write newest[row] (names, 6), held in est
    (names, steps, 6); driver: the row the admittance follows, less offset (6,). pos, vel, acc (6, 1), adm_table,
    at_start: the admittance; gains (34,) and control (9, 1) [t, last t, d^, tilt filter]: the controller;
    per_rotor, lower, upper, matrix: the allocation; u (4,) the input applied since the last step and u_q (8, 1)
    the commands. rec (steps, 41): per step [eta, eta_dot, eta_meas, eta_dot_meas, u, reference eta, truth, stamp].
    cycles (names,): each estimator's CPU cycles (added). Returns (status, step): OK and k_end, or the status and
    the step it stopped at (that step only partly recorded)."""
    h = dt / substeps
    eta, eta_dot, human = np.empty(6), np.empty(6), np.empty(6)
    wrenches, uf, target = np.empty((2 * substeps + 1, 6, 1)), np.empty((4, 1)), np.empty((len(to_rotors), 1))
    z_agno, z_ekf, u_col, dts = np.empty((17, 1)), np.empty((12, 1)), np.empty((4, 1)), np.empty(1)
    wrench, signals, out, offset3 = np.empty((4, 1)), np.empty((30, 1)), np.empty((13, 1)), np.empty(3)
    noisy = len(normals) > 0
    for k in range(k_begin, k_end):
        measure_lane(x, 0, eta, eta_dot)
        for i in range(6):
            rec[k, i], rec[k, 6 + i] = eta[i], eta_dot[i]
            rec[k, 12 + i], rec[k, 18 + i] = eta[i], eta_dot[i]
            if noisy:  # scenarios.add_noise
                rec[k, 12 + i] = eta[i] + normals[k, i] * sigmas[i]
                rec[k, 18 + i] = eta_dot[i] + normals[k, 6 + i] * sigmas[6 + i]
        for i in range(4):
            rec[k, 24 + i] = u[i]
        push(push_times, push_rows, clock[0], human)  # the true wrench now (plant.true_wrench)
        _, _, _, b0, b1, b2 = body_z_and_torque(x[6, 0], x[7, 0], x[8, 0], x[9, 0], human[3], human[4], human[5])
        rec[k, 34], rec[k, 35], rec[k, 36] = human[0], human[1], human[2]
        rec[k, 37], rec[k, 38], rec[k, 39] = b0, b1, b2
        for j in range(arrivals[k], arrivals[k + 1]):  # every consumer takes sample j, measured at t_j = j dt
            sample = rec[j, 12:28]
            t, first = j * dt, j == 0
            if _refused(t, sample):
                return REFUSED, k
            dt_j = 0.0 if first else t - (j - 1) * dt  # the samples arrive in order: the last one taken was j - 1
            for i in range(16):
                z_agno[i, 0] = sample[i]
            z_agno[16, 0] = dt_j
            for n in range(len(agno_row)):
                start = _cycles()
                state = agno_x[n]
                if first:
                    state[:] = 0.0
                newest[agno_row[n]] = agno_update(state, z_agno, agno_c[n], first)[:, 0]
                cycles[agno_row[n]] += _cycles() - start
            for i in range(12):
                z_ekf[i, 0] = sample[i]
            for i in range(4):
                u_col[i, 0] = sample[12 + i]
            dts[0] = dt_j
            for n in range(len(ekf_row)):
                start = _cycles()
                if first:
                    ekf_x[n, :12, 0], ekf_x[n, 12:, 0] = sample[:12], 0.0
                    ekf_p[n, 0] = ekf_p0[n]
                    newest[ekf_row[n]] = 0.0
                else:
                    x_next, p_next, _, output = ekf_update(ekf_x[n], ekf_p[n], u_col, z_ekf, dts, ekf_body[n],
                                                           f_index, ekf_q[n], ekf_r[n])
                    ekf_x[n], ekf_p[n] = x_next, p_next
                    newest[ekf_row[n]] = output[:, 0]
                cycles[ekf_row[n]] += _cycles() - start
            # The admittance follows the driver's estimate in world channels (metrics.world_channels).
            e = newest[driver] - offset
            sf, cf = math.sin(sample[3]), math.cos(sample[3])
            st, ct = math.sin(sample[4]), math.cos(sample[4])
            wrench[0, 0], wrench[1, 0], wrench[2, 0] = e[0], e[1], e[2]
            wrench[3, 0] = -cf * st * e[3] + sf * e[4] + cf * ct * e[5]
            dts[0] = dt_j
            admittance_update(pos, vel, acc, wrench, dts, not first, at_start, adm_table)
            control[0, 0] = t
            if first:
                control[1:, 0] = 0.0
            for i in range(12):
                signals[i, 0] = sample[i]
            for i in range(6):
                signals[12 + i, 0], signals[18 + i, 0], signals[24 + i, 0] = pos[i, 0], vel[i, 0], acc[i, 0]
            control_update(control, signals, first, gains, out)
            if out[12, 0] != 0.0:
                return CONTROL_FAILED, k
            control[1:, 0] = out[4:12, 0]
            allocate_within(out[:4], per_rotor, lower, upper, matrix, u_q)
            clock[1] = t
        rec[k, 40] = clock[1]
        for i in range(6):
            rec[k, 28 + i] = pos[i, 0]
        est[:, k] = newest
        # One plant step under the commands (plant.RigidBodyPlant.step).
        carrier_produced(u_q, to_rotors, from_rotors, gamma, top, uf)
        for i in range(4):
            u[i] = uf[i, 0]
        if erring:
            carrier_forces(u_q, to_rotors, top, target)
            rotor_acting(target, rotor_matrix, scale, lag, tau, lagged, k > 0, dt, uf)
        time = clock[0]
        com_at(com[:3], com[3:6], com[6], com[7], time, offset3)  # plant.ShiftingCom.at (static: start = end)
        cx, cy = offset3[0], offset3[1]
        if cx != 0 or cy != 0:  # torque about the true CoM: tau - c x (0, 0, T)
            uf[1, 0], uf[2, 0] = uf[1, 0] - cy * uf[0, 0], uf[2, 0] + cx * uf[0, 0]
        wrenches[0, :, 0] = human
        for s in range(substeps):
            push(push_times, push_rows, time + h / 2, human)
            wrenches[2 * s + 1, :, 0] = human
            push(push_times, push_rows, time + h, human)
            wrenches[2 * s + 2, :, 0] = human
            time += h
        x[:] = rk4(x, uf, wrenches, body, h)
        clock[0] = time
    return OK, k_end
