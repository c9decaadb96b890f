"""The controller's 1 kHz math compiled with numba: the same laws as reactive_impedance,
wrench_estimation, transforms.orientation_error and Trajectory.sample, on preallocated arrays.

The plain-Python functions stay the reference (and what a reader reads first); these twins are
what the trial loop calls once per tick, and tests hold them to the reference within 1e-9.
Everything is compiled with `cache=True` and without `fastmath`, so a process pays the compile
once, later processes load it from disk, and results stay bit-for-bit reproducible.

Array contract of `control_torques` (world frame = robot base, units in the names):
    q_rad (7,), dq_rad_s (7,), T_world_fork (4, 4), J_world_fork (6, 7), v_world_fork (6,)
    wrench_ext_world (6,)           external wrench on the fork (see external_wrench_world)
    T_desired (4, 4), v_desired (6,) the impedance set point
    gains (6, 2)                    columns kP, kI [Hz] per mouth-frame axis
    integral_mouth_Ns (6,)          the PI integral, updated in place
    R_world_mouth (3, 3), q_posture_rad (7,)
    N_null (7, 7)                   the posture projector, refreshed in place every `refresh` ticks
    counters (2,) int64             [ticks since start, tared (0/1)]
    imp (8,)                        ImpedanceParams as impedance_vector() packs them
    tau_Nm (7,)                     output
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from controller.config import ImpedanceParams

JIT = dict(cache=True, nogil=True)


def impedance_vector(params: ImpedanceParams) -> np.ndarray:
    """ImpedanceParams as the (8,) array the kernels take, in field order."""
    return np.array([params.stiffness_trans_N_m, params.stiffness_rot_Nm_rad, params.damping_trans_Ns_m,
                     params.damping_rot_Nms_rad, params.null_stiffness_Nm_rad, params.null_damping_Nms_rad,
                     params.integral_limit_Ns, params.force_deadband_N])


@njit(**JIT)
def so3_log_single(R: np.ndarray, out: np.ndarray) -> None:
    """transforms.so3_log for one rotation matrix (3, 3) -> out (3,)."""
    cos_angle = min(1.0, max(-1.0, (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0))
    angle = math.acos(cos_angle)
    sin_angle = math.sin(angle)
    small = sin_angle < 1e-6
    if small and angle > 1.0:  # near pi: the axis from the symmetric part
        k = 0
        best = (R[0, 0] + 1.0) / 2.0
        for i in range(1, 3):
            if (R[i, i] + 1.0) / 2.0 > best:
                best = (R[i, i] + 1.0) / 2.0
                k = i
        s = math.sqrt(max(best, 1e-12))
        for i in range(3):
            m_ik = (R[i, k] + (1.0 if i == k else 0.0)) / 2.0
            out[i] = m_ik / s * math.pi
        return
    scale = 0.5 + angle * angle / 12.0 if small else angle / (2.0 * sin_angle)
    out[0] = (R[2, 1] - R[1, 2]) * scale
    out[1] = (R[0, 2] - R[2, 0]) * scale
    out[2] = (R[1, 0] - R[0, 1]) * scale


@njit(**JIT)
def orientation_error(R_world_desired: np.ndarray, R_world_actual: np.ndarray, out: np.ndarray) -> None:
    """transforms.orientation_error: world rotation vector (3,) from actual to desired, into out."""
    R = R_world_desired @ R_world_actual.T
    cos_angle = max(-1.0, min(1.0, (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) * 0.5))
    if cos_angle < -0.999:
        so3_log_single(R, out)
        return
    angle = math.acos(cos_angle)
    sin_angle = math.sin(angle)
    scale = 0.5 + angle * angle / 12.0 if sin_angle < 1e-6 else angle / (2.0 * sin_angle)
    out[0] = (R[2, 1] - R[1, 2]) * scale
    out[1] = (R[0, 2] - R[2, 0]) * scale
    out[2] = (R[1, 0] - R[0, 1]) * scale


@njit(**JIT)
def impedance_wrench(T_world_desired, v_world_desired, T_world_fork, v_world_fork, imp, out) -> None:
    """reactive_impedance.impedance_wrench into out (6,) [N, N m], world frame."""
    e_rot = np.empty(3)
    orientation_error(T_world_desired[:3, :3], T_world_fork[:3, :3], e_rot)
    for i in range(3):
        out[i] = imp[0] * (T_world_desired[i, 3] - T_world_fork[i, 3]) + imp[2] * (v_world_desired[i] - v_world_fork[i])
        out[3 + i] = imp[1] * e_rot[i] + imp[3] * (v_world_desired[3 + i] - v_world_fork[3 + i])


@njit(**JIT)
def reactivity_update(f_m_mouth, gains, integral_mouth_Ns, dt_s, limit_Ns, deadband_N, out) -> None:
    """ForceReactivity.update: integrate the deadbanded f_m (6,) and write fbar_m (6,) into out."""
    for i in range(6):
        f = f_m_mouth[i]
        mag = max(abs(f) - deadband_N, 0.0)
        f = math.copysign(mag, f) if f != 0.0 else 0.0
        integral_mouth_Ns[i] = min(max(integral_mouth_Ns[i] + f * dt_s, -limit_Ns), limit_Ns)
        out[i] = gains[i, 0] * f + gains[i, 1] * integral_mouth_Ns[i]


@njit(**JIT)
def null_space_projector(J_world_fork: np.ndarray, out: np.ndarray) -> None:
    """reactive_impedance.null_space_projector into out (7, 7)."""
    JJt = J_world_fork @ J_world_fork.T
    for i in range(6):
        JJt[i, i] += 1e-6
    out[:, :] = np.eye(J_world_fork.shape[1]) - J_world_fork.T @ np.linalg.solve(JJt, J_world_fork)


@njit(**JIT)
def external_wrench_world(reading, bias, R_world_ft, payload_mass_kg, out) -> None:
    """WrenchEstimator.external_wrench_world into out (6,): the wrench on the fork, world axes."""
    weight_world = np.array([0.0, 0.0, -9.81 * payload_mass_kg])
    f_s = np.empty(3)
    t_s = np.empty(3)
    for i in range(3):
        # R^T (m g): the payload's weight in the sensor frame
        f_s[i] = reading[i] - bias[i] - (R_world_ft[0, i] * weight_world[0] + R_world_ft[1, i] * weight_world[1]
                                         + R_world_ft[2, i] * weight_world[2])
        t_s[i] = reading[3 + i] - bias[3 + i]
    out[:3] = R_world_ft @ f_s
    out[3:] = R_world_ft @ t_s


@njit(**JIT)
def sample_index(t_rel_s: float, dt_s: float, n: int) -> int:
    """Trajectory.sample: the sample at t_rel_s (round half to even, held at the ends)."""
    return int(min(max(np.rint(t_rel_s / dt_s), 0.0), n - 1))


@njit(**JIT)
def desired_from_trajectory(k, p_world_m, R_world_fork, v_world_m_s, w_world_rad_s, q_wrist_rad, quat_wxyz,
                            T_desired, v_desired, q_wrist_target, quat_desired) -> None:
    """FeedingController._desired_from_trajectory for sample k, in place."""
    held = k == p_world_m.shape[0] - 1
    for i in range(3):
        for j in range(3):
            T_desired[i, j] = R_world_fork[k, i, j]
        T_desired[i, 3] = p_world_m[k, i]
        v_desired[i] = 0.0 if held else v_world_m_s[k, i]
        v_desired[3 + i] = 0.0 if held else w_world_rad_s[k, i]
    T_desired[3, 0] = T_desired[3, 1] = T_desired[3, 2] = 0.0
    T_desired[3, 3] = 1.0
    q_wrist_target[0] = q_wrist_rad[k, 0]
    q_wrist_target[1] = q_wrist_rad[k, 1]
    quat_desired[:] = quat_wxyz[k]


@njit(**JIT)
def control_torques(q_rad, dq_rad_s, T_world_fork, J_world_fork, v_world_fork, wrench_ext_world, T_desired,
                    v_desired, gains, integral_mouth_Ns, R_world_mouth, q_posture_rad, N_null, counters, imp,
                    dt_s, refresh_ticks, tau_Nm) -> None:
    """FeedingController._torques: impedance, PI force reactivity once tared, posture in the null space."""
    f = np.empty(6)
    impedance_wrench(T_desired, v_desired, T_world_fork, v_world_fork, imp, f)
    if counters[1]:
        # f_m: the wrench the tool exerts on its surroundings, mouth frame
        f_m = np.empty(6)
        f_m[:3] = -(R_world_mouth.T @ wrench_ext_world[:3])
        f_m[3:] = -(R_world_mouth.T @ wrench_ext_world[3:])
        fbar = np.empty(6)
        reactivity_update(f_m, gains, integral_mouth_Ns, dt_s, imp[6], imp[7], fbar)
        f[:3] -= R_world_mouth @ fbar[:3]
        f[3:] -= R_world_mouth @ fbar[3:]
    if counters[0] % refresh_ticks == 0:
        null_space_projector(J_world_fork, N_null)
    counters[0] += 1
    tau_posture = imp[4] * (q_posture_rad - q_rad) - imp[5] * dq_rad_s
    tau_Nm[:] = J_world_fork.T @ f + N_null @ tau_posture
