"""The compiled controller math (controller.compiled) against the plain-Python reference, on
random inputs and on the states of a recorded closed-loop run."""

import numpy as np
import pytest

from controller import compiled
from controller.config import load_controller_params, load_methods
from controller.feeding_controller import NULL_SPACE_REFRESH_TICKS, FeedingController
from controller.kinematics import load_fork_chain
from controller.reactive_impedance import ForceReactivity, impedance_wrench, null_space_projector
from controller.transforms import orientation_error, rot_x, rot_z
from controller.wrench_estimation import WrenchEstimator, external_wrench_world

TOL = 1e-9


def _random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@pytest.mark.parametrize("seed", range(5))
def test_orientation_error_and_impedance_match_the_reference(seed):
    rng = np.random.default_rng(seed)
    params = load_controller_params().impedance
    imp = compiled.impedance_vector(params)
    for angle in (1e-8, 0.3, 2.0, np.pi - 1e-4, np.pi - 1e-8):  # the small-angle and near-pi branches
        R_act = _random_rotation(rng)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        R_des = (np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K) @ R_act
        out = np.empty(3)
        compiled.orientation_error(R_des, R_act, out)
        np.testing.assert_allclose(out, orientation_error(R_des, R_act), atol=1e-7 if angle > 3 else TOL)
        T_des, T = np.eye(4), np.eye(4)
        T_des[:3, :3], T_des[:3, 3] = R_des, rng.normal(size=3)
        T[:3, :3], T[:3, 3] = R_act, rng.normal(size=3)
        v_des, v = rng.normal(size=6), rng.normal(size=6)
        f = np.empty(6)
        compiled.impedance_wrench(T_des, v_des, T, v, imp, f)
        np.testing.assert_allclose(f, impedance_wrench(T_des, v_des, T, v, params), atol=1e-6 if angle > 3 else TOL)


@pytest.mark.parametrize("seed", range(5))
def test_reactivity_projector_and_wrench_estimate_match_the_reference(seed):
    rng = np.random.default_rng(seed)
    reference = ForceReactivity(integral_limit_Ns=0.05, deadband_N=0.1)
    integral = np.zeros(6)
    kP, kI = np.r_[rng.uniform(0, 10, 3), 0, 0, 0], np.r_[rng.uniform(0, 30, 3), 0, 0, 0]
    for _ in range(300):  # long enough to hit the clamp
        f = rng.normal(0.5, 1.0, 6)  # a mean push winds the integral up to its clamp
        out = np.empty(6)
        compiled.reactivity_update(f, kP, kI, integral, 0.001, 0.05, 0.1, out)
        np.testing.assert_allclose(out, reference.update(f, kP, kI, 0.001), atol=TOL)
    np.testing.assert_allclose(integral, reference.integral_mouth_Ns, atol=TOL)
    assert np.any(np.abs(integral) == 0.05)  # the clamp was reached

    J = rng.normal(size=(6, 7))
    N = np.empty((7, 7))
    compiled.null_space_projector(J, N)
    np.testing.assert_allclose(N, null_space_projector(J), atol=TOL)

    estimator = WrenchEstimator(0.03)
    estimator.bias[:] = rng.normal(0, 0.3, 6)
    R = rot_z(rng.uniform(-3, 3)) @ rot_x(rng.uniform(-3, 3))
    reading = rng.normal(size=6)
    out = np.empty(6)
    compiled.external_wrench_world(reading, estimator.bias, R, estimator.payload_mass_kg, out)
    np.testing.assert_allclose(out, estimator.external_wrench_world(reading, R), atol=TOL)


def test_the_compiled_wrench_estimate_has_the_bits_of_the_reference():
    """The phase machine's wrench (numpy, at its turns) and the compiled tick's (between them) are
    the same numbers, so a tick gives the same result whichever side estimates it; one reading and
    a batch of them too (the reader derives the logged wrench in batches)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(7)
    n = 2000
    R = Rotation.random(n, random_state=8).as_matrix()
    readings, biases = rng.normal(0, 5, (n, 6)), rng.normal(0, 0.3, (n, 6))
    masses = rng.uniform(0.0, 0.05, n)
    batch = external_wrench_world(readings, biases, R, masses)
    out = np.empty(6)
    for k in range(n):
        compiled.external_wrench_world(readings[k], biases[k], np.ascontiguousarray(R[k]), float(masses[k]), out)
        single = external_wrench_world(readings[k], biases[k], R[k], float(masses[k]))
        assert out.tobytes() == single.tobytes() == batch[k].tobytes(), k


def test_control_step_gives_the_reference_torques_on_recorded_states(gt_states):
    """Replay the states of a plain-Python run: on every tick where the phase machine did nothing
    (no event, no new plan), the compiled tick from the same controller state gives the same torques."""
    chain, params = load_fork_chain(), load_controller_params()
    controller = FeedingController(load_methods()["ours"], params, chain)
    controller.start(gt_states[0])
    compared = tared = 0
    for state in gt_states[1:]:
        before = controller.arrays.buffer.copy()
        n_events, n_plans, traj = len(controller.events), len(controller.planned), controller.trajectory_packed
        command = controller.step(state)
        if len(controller.events) != n_events or len(controller.planned) != n_plans or controller.phase.terminal:
            continue
        ctl = before.copy()
        ctl[compiled.CONTROL_LAYOUT["scalars"][0] + compiled.S_WAKE] = np.inf  # run the tick, do not wake
        status = compiled.control_step(ctl, state.t_s, state.q_rad, state.dq_rad_s, state.T_world_fork,
                                       state.J_world_fork, state.v_world_fork, state.wrench_ft_sensor,
                                       state.R_world_ft, traj, NULL_SPACE_REFRESH_TICKS)
        if status == compiled.WAKE:  # the software stop's check: the reference stopped too
            continue
        a, b, _ = compiled.CONTROL_LAYOUT["tau_Nm"]
        np.testing.assert_allclose(ctl[a:b], command.tau_Nm, atol=TOL, rtol=0, err_msg=f"t = {state.t_s}")
        a, b, _ = compiled.CONTROL_LAYOUT["integral_mouth_Ns"]
        np.testing.assert_allclose(ctl[a:b], controller.arrays.integral_mouth_Ns, atol=TOL, rtol=0)
        compared += 1
        tared += bool(controller.wrench.tared)
    assert compared > 0.9 * len(gt_states) and tared > 0.8 * compared
