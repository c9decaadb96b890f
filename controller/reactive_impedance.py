"""Task-space impedance control with the paper's PI force reactivity.

    tau = J^T (f - fbar_m),   fbar_m = kP * f_m + kI * int f_m dt

f is the impedance wrench from the desired pose and velocity. f_m is the wrench the tool exerts
on its surroundings (the negative of the external wrench on the fork), so subtracting fbar_m
makes the fork give way along a push: a person pushing the fork towards +x sees it move to +x.
Gains are per axis of the mouth frame; their torque parts are zero.
"""

from __future__ import annotations

import numpy as np

from controller.config import ImpedanceParams
from controller.transforms import orientation_error


def impedance_wrench(T_world_desired: np.ndarray, v_world_desired: np.ndarray, T_world_fork: np.ndarray,
                     v_world_fork: np.ndarray, params: ImpedanceParams) -> np.ndarray:
    """Spring-damper wrench (6,) [N, N m] at the fork tip, world frame."""
    e_pos = T_world_desired[:3, 3] - T_world_fork[:3, 3]
    e_rot = orientation_error(T_world_desired[:3, :3], T_world_fork[:3, :3])
    e_vel = v_world_desired - v_world_fork
    f = np.empty(6)
    f[:3] = params.stiffness_trans_N_m * e_pos + params.damping_trans_Ns_m * e_vel[:3]
    f[3:] = params.stiffness_rot_Nm_rad * e_rot + params.damping_rot_Nms_rad * e_vel[3:]
    return f


class ForceReactivity:
    """The PI term on the measured tool wrench, in the mouth frame."""

    def __init__(self, integral_limit_Ns: float, deadband_N: float, integral: np.ndarray | None = None):
        """integral: (6,) array to keep the integral in (updated in place), e.g. a ControlArrays view."""
        self.integral_mouth_Ns = np.zeros(6) if integral is None else integral
        self.integral_limit_Ns = integral_limit_Ns
        self.deadband_N = deadband_N

    def reset(self) -> None:
        self.integral_mouth_Ns[:] = 0.0

    def update(self, f_m_mouth: np.ndarray, kP: np.ndarray, kI_Hz: np.ndarray, dt_s: float) -> np.ndarray:
        """Integrate f_m over one tick and return fbar_m (6,) in the mouth frame.

        A deadband (soft threshold) keeps sensor residuals below it from winding up the integral."""
        f_m_mouth = np.sign(f_m_mouth) * np.maximum(np.abs(f_m_mouth) - self.deadband_N, 0.0)
        self.integral_mouth_Ns += f_m_mouth * dt_s
        lim = self.integral_limit_Ns
        np.minimum(np.maximum(self.integral_mouth_Ns, -lim, out=self.integral_mouth_Ns), lim, out=self.integral_mouth_Ns)
        return kP * f_m_mouth + kI_Hz * self.integral_mouth_Ns


def rotate_wrench(R_a_b: np.ndarray, wrench_b: np.ndarray) -> np.ndarray:
    """Express a wrench (6,) given in frame b in frame a (same reference point)."""
    return (R_a_b @ wrench_b.reshape(2, 3).T).T.ravel()


def null_space_projector(J_world_fork: np.ndarray) -> np.ndarray:
    """N = I - J^T (J J^T + lambda I)^-1 J (7, 7): torques through N leave the task wrench alone."""
    JJt = J_world_fork @ J_world_fork.T
    JJt[np.diag_indices(6)] += 1e-6
    return np.eye(J_world_fork.shape[1]) - J_world_fork.T @ np.linalg.solve(JJt, J_world_fork)


def joint_torques(J_world_fork: np.ndarray, wrench_world: np.ndarray, q_rad: np.ndarray, dq_rad_s: np.ndarray,
                  q_posture_rad: np.ndarray, params: ImpedanceParams, N_null: np.ndarray | None = None) -> np.ndarray:
    """tau = J^T wrench plus a posture spring projected into the task's null space (7,).

    N_null: a projector from null_space_projector; computed here if not given. The posture is a
    weak secondary task, so a caller may refresh it every few ticks."""
    if N_null is None:
        N_null = null_space_projector(J_world_fork)
    tau_posture = params.null_stiffness_Nm_rad * (q_posture_rad - q_rad) - params.null_damping_Nms_rad * dq_rad_s
    return J_world_fork.T @ wrench_world + N_null @ tau_posture
