"""The compiled trial loop against the plain-Python one, and same bytes whatever ran before."""

import subprocess
import sys

import numpy as np
import pytest

from controller.config import load_controller_params, load_methods
from controller.feeding_controller import FeedingController
from controller.kinematics import load_fork_chain
from sim.food import load_foods
from sim.person import PersonParams
from sim.world import FeedingSim
from study.trial.closed_loop import run_closed_loop
from study.log.writer import STATE_COLUMNS, StateBuffer
from study.trial.robot import SimRobot
from study.trial.runner import PHASE_INDEX, TrialSpec, run_trial

pytestmark = pytest.mark.slow  # every test here runs full trials or studies

LOOP_S = 25.0  # a whole trial: scan, face, approach, entry, the bite, the exit


def _world(method: str = "ours", food: str = "strawberry", seed: int = 0):
    chain = load_fork_chain()
    sim = FeedingSim(load_foods()[food], PersonParams.draw(np.random.default_rng(seed)), np.random.default_rng(seed))
    robot = SimRobot(sim, perception="ground_truth")
    controller = FeedingController(load_methods()[method], load_controller_params(), chain)
    controller.start(robot.reset(chain.q_nominal_rad, controller.wrist_scan, 0.0))
    return sim, robot, controller


def test_the_compiled_loop_commands_what_the_python_loop_commands():
    sim, robot, controller = _world()
    buf = StateBuffer()
    poses = run_closed_loop(sim, robot, controller, buf, confirm=lambda _: True, max_t_s=LOOP_S,
                            phase_index=PHASE_INDEX, tf_bodies=("fork", "head"), tf_every_ticks=1000)
    sim_ref, robot_ref, ref = _world()
    state = robot_ref.observe(sim_ref.current_sensors(), None)
    taus, qs, ref_poses = [], [], []
    bodies = [sim_ref.model.body(name).id for name in ("fork", "head")]
    while not ref.finished(state.t_s) and state.t_s < LOOP_S:
        state.confirmed = True
        command = ref.step(state)
        taus.append(command.tau_Nm)
        if len(taus) % 1000 == 1:  # the viewers' poses, every 1000 ticks before the step
            d = sim_ref.data
            ref_poses.append((d.time, d.xpos[bodies].copy(), d.xquat[bodies].copy()))
        state = robot_ref.step(command)
        qs.append(state.q_rad)
    assert poses.names == ("fork", "head") and len(poses.t_s) == len(ref_poses) > 10
    np.testing.assert_array_equal(poses.t_s, [t for t, _, _ in ref_poses])
    np.testing.assert_allclose(poses.p_world_m, np.array([p for _, p, _ in ref_poses]), atol=1e-9, rtol=0)
    np.testing.assert_allclose(poses.quat_wxyz, np.array([q for _, _, q in ref_poses]), atol=1e-9, rtol=0)
    a, b = STATE_COLUMNS["tau_Nm"]
    assert buf.n == len(taus)
    np.testing.assert_allclose(buf.rows[: buf.n, a:b], np.array(taus), atol=1e-9, rtol=0)
    np.testing.assert_allclose(sim.view("q_arm_rad"), qs[-1], atol=1e-12, rtol=0)
    assert [e.kind for e in controller.events] == [e.kind for e in ref.events]
    assert [e.t_s for e in controller.events] == [e.t_s for e in ref.events]
    assert controller.phase == ref.phase
    # the tares' rest samples, taken by the compiled ticks between the phase machine's turns, are the
    # Python loop's: the same bias and payload mass (a sample missed or doubled moves them by the noise)
    np.testing.assert_allclose(controller.wrench.bias, ref.wrench.bias, atol=1e-9, rtol=0)
    assert controller.wrench.payload_mass_kg == pytest.approx(ref.wrench.payload_mass_kg, abs=1e-9)


def test_a_trial_gives_the_same_bytes_alone_in_a_new_process_and_after_other_trials(tmp_path):
    """Camera perception: the renderers, the compiled models and dlib are reused within a process."""
    spec = TrialSpec("less_reactive", "cheesecake", 4)
    run_trial(TrialSpec("more_reactive", "carrot", 1), tmp_path / "other.mcap")
    run_trial(TrialSpec("ours", "cheesecake", 9), tmp_path / "same_food.mcap")
    run_trial(spec, tmp_path / "after.mcap")
    code = ("import sys; from pathlib import Path; from study.trial.runner import TrialSpec, run_trial; "
            f"run_trial(TrialSpec{tuple(spec.__dict__.values())[:3]!r}, Path(sys.argv[1]))")
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "alone.mcap")], check=True)
    assert (tmp_path / "after.mcap").read_bytes() == (tmp_path / "alone.mcap").read_bytes()
