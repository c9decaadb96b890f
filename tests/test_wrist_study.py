"""The wrist-joint study (analysis/wrist_study.py): sampler, comfort cost, outputs, validation."""

import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from analysis.wrist_study import (CHAINS, R_WORLD_FORK_LEVEL, ComfortModel, arm_skeleton_world, comfort_cost,
                                  fork_orientation, load_wrist_study_config, run_wrist_study, sample_feeding_poses)
from bitelab_data import DataFileError, data_path
from controller.config import load_controller_params
from controller.ik import fixed_mount_wrist_rad, nominal_q_rad
from controller.kinematics import forward_kinematics, load_fork_chain
from controller.targeting import R_WORLD_MOUTH_EXPECTED

N_SMALL = 40


@pytest.fixture(scope="module")
def chain():
    return load_fork_chain()


@pytest.fixture(scope="module")
def config():
    return load_wrist_study_config()


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    return run_wrist_study(tmp_path_factory.mktemp("wrist"), n_poses=N_SMALL, seed=3)


def test_level_fork_pitched_by_the_entry_pitch_is_the_controllers_entry_pose(chain):
    pitch = load_controller_params().trajectory.entry_pitch_rad
    q = nominal_q_rad(chain, fixed_mount_wrist_rad(pitch))
    R_fk = forward_kinematics(chain, q).T_world_fork[:3, :3]
    # atol: data/robot.toml gives q_nominal_rad to 6 decimals (pi/4 as 0.785398).
    np.testing.assert_allclose(fork_orientation(np.array(0.0), np.array(pitch), np.array(0.0)), R_fk, atol=1e-6)
    np.testing.assert_allclose(R_WORLD_FORK_LEVEL @ [0, 0, 1], [1, 0, 0])  # the fork points at the person


def test_sampler_stays_in_its_ranges_and_is_seeded(config):
    d = config.poses
    p_mouth = np.array([0.78, 0.0, 0.42])
    poses = sample_feeding_poses(d, p_mouth, R_WORLD_MOUTH_EXPECTED, 2000, np.random.default_rng(0))
    half = np.array(d.head_position_half_range_m)
    assert np.all(np.abs(poses.p_world_mouth_m - p_mouth) <= half + 1e-12)
    p_mouth_tip = (poses.T_world_fork[:, :3, 3] - poses.p_world_mouth_m) @ R_WORLD_MOUTH_EXPECTED  # world -> mouth
    assert np.all(np.abs(p_mouth_tip[:, 0]) <= d.lateral_half_range_m + 1e-12)
    assert np.all(np.abs(p_mouth_tip[:, 1]) <= d.vertical_half_range_m + 1e-12)
    assert np.all((p_mouth_tip[:, 2] >= d.depth_min_m - 1e-12) & (p_mouth_tip[:, 2] <= d.depth_max_m + 1e-12))
    z_fork = poses.T_world_fork[:, :3, 2]  # roll leaves the fork's axis alone: elevation = pitch, azimuth = yaw
    elevation, azimuth = np.arcsin(z_fork[:, 2]), np.arctan2(z_fork[:, 1], z_fork[:, 0])
    assert np.all((elevation >= d.pitch_min_rad - 1e-9) & (elevation <= d.pitch_max_rad + 1e-9))
    assert np.all(np.abs(azimuth) <= d.yaw_half_range_rad + 1e-9)
    # The ranges are used, not just respected (uniform draws reach near their ends).
    assert p_mouth_tip[:, 2].min() < d.depth_min_m + 0.01 and elevation.max() > d.pitch_max_rad - 0.02
    again = sample_feeding_poses(d, p_mouth, R_WORLD_MOUTH_EXPECTED, 2000, np.random.default_rng(0))
    other = sample_feeding_poses(d, p_mouth, R_WORLD_MOUTH_EXPECTED, 2000, np.random.default_rng(1))
    np.testing.assert_array_equal(poses.T_world_fork, again.T_world_fork)
    assert not np.allclose(poses.T_world_fork, other.T_world_fork)


def brute_force_comfort(chain, q, p_mouth, model: ComfortModel, samples=4000):
    """The comfort integral of one configuration by a dense, loop-by-loop reading of the definition."""
    skeleton = arm_skeleton_world(chain, q[None])[0]
    R = R_WORLD_MOUTH_EXPECTED
    head = p_mouth + R @ np.array(model.head_centre_in_mouth_m)
    eyes = p_mouth + R @ np.array(model.eyes_in_mouth_m)
    gaze = R @ np.array([0.0, -math.sin(model.gaze_down_rad), math.cos(model.gaze_down_rad)])
    total = 0.0
    for a, b in zip(skeleton[:-1], skeleton[1:]):
        length = np.linalg.norm(b - a)
        for t in (np.arange(samples) + 0.5) / samples:
            p = a + t * (b - a)
            s = min(1.0, max(0.0, (model.head_radius_m + model.personal_space_depth_m - np.linalg.norm(p - head))
                                  / model.personal_space_depth_m))
            ray = p - eyes
            theta = math.acos(max(-1.0, min(1.0, ray @ gaze / np.linalg.norm(ray))))
            v = min(1.0, max(0.0, 1.0 - theta / model.view_half_angle_rad))
            total += s * (1.0 + model.view_weight * v) * length / samples
    return total


@pytest.mark.slow
def test_comfort_cost_matches_its_definition(chain, config, study):
    q = study.ik["with_wrist"].q_rad[:2]
    p_mouth = study.poses.p_world_mouth_m[:2]
    model = replace(config.comfort, samples_per_segment=64)
    cost = comfort_cost(chain, q, p_mouth, R_WORLD_MOUTH_EXPECTED, model)
    for i in range(2):
        expected = brute_force_comfort(chain, q[i], p_mouth[i], model)
        assert cost.total_m[i] == pytest.approx(expected, rel=2e-3)
    np.testing.assert_allclose(cost.total_m, cost.personal_space_m + model.view_weight * cost.in_view_m)
    assert np.all(cost.in_view_m <= cost.personal_space_m + 1e-12)


def test_comfort_cost_is_zero_far_from_the_head_and_grows_nearer(chain, config):
    q = nominal_q_rad(chain, fixed_mount_wrist_rad(0.26))[None]
    far = comfort_cost(chain, q, np.array([[3.0, 0.0, 0.42]]), R_WORLD_MOUTH_EXPECTED, config.comfort)
    assert far.total_m[0] == 0.0
    mid = comfort_cost(chain, q, np.array([[0.65, 0.0, 0.42]]), R_WORLD_MOUTH_EXPECTED, config.comfort)
    near = comfort_cost(chain, q, np.array([[0.5, 0.0, 0.42]]), R_WORLD_MOUTH_EXPECTED, config.comfort)
    assert 0.0 < mid.total_m[0] < near.total_m[0]


def test_study_solves_the_sampled_poses_and_fk_gives_them(chain, study):
    for name in CHAINS:
        r = study.ik[name]
        ok = r.converged
        assert ok.mean() > 0.95, f"{name}: only {ok.sum()} of {N_SMALL} sampled feeding poses solved"
        T_fk = forward_kinematics(chain, r.q_rad[ok]).T_world_fork
        assert np.max(np.linalg.norm(T_fk[:, :3, 3] - study.poses.T_world_fork[ok, :3, 3], axis=1)) < 1e-4
        assert np.all(r.q_rad >= chain.q_min_rad) and np.all(r.q_rad <= chain.q_max_rad)
    np.testing.assert_array_equal(study.ik["without_wrist"].q_rad[:, 7:],
                                  np.broadcast_to(fixed_mount_wrist_rad(0.26), (N_SMALL, 2)))


def test_tables_and_files(study):
    s = study.summary.set_index("chain")
    assert list(s.index) == list(CHAINS)
    for name in CHAINS:
        r = study.ik[name]
        assert s.loc[name, "failed"] == int((~r.converged).sum())
        assert s.loc[name, "failed"] == s.loc[name, "failed_stalled"] + s.loc[name, "failed_max_iterations"]
        # Averages are over the poses both chains solved, recomputed here from the IK answers.
        dq = np.abs(r.q_rad[study.common, :7] - load_fork_chain().q_nominal_rad).mean(axis=0)
        np.testing.assert_allclose([s.loc[name, f"J{i}_rad"] for i in range(1, 8)], dq, rtol=1e-12)
        np.testing.assert_allclose(s.loc[name, "shoulder_J1_J2_rad"], dq[:2].mean(), rtol=1e-12)
        np.testing.assert_allclose(s.loc[name, "forearm_wrist_J5_J7_rad"], dq[4:].mean(), rtol=1e-12)
        assert s.loc[name, "comfort_max_m"] >= s.loc[name, "comfort_mean_m"] > 0
    assert math.isnan(s.loc["without_wrist", "scoop_rad"])
    assert len(study.joint_displacement) == 14
    assert set(study.joint_displacement["joint"]) == {f"J{i}" for i in range(1, 8)}
    for key in ("table_md", "table_csv", "joints_csv", "comfort_csv", "figure_png", "figure_pdf", "report_md"):
        assert study.paths[key].is_file() and study.paths[key].stat().st_size > 0, key
    assert study.paths["figure_png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert study.paths["figure_pdf"].read_bytes()[:5] == b"%PDF-"
    pd.testing.assert_frame_equal(pd.read_csv(study.paths["table_csv"]).set_index("chain")[["failed"]],
                                  s[["failed"]])
    report = study.paths["report_md"].read_text()
    for needle in ("0.0001 m", "0.001 rad", "Belkhale", "shoulder (J1-J2)", "wrist_study.png", "stalled"):
        assert needle in report


def test_same_seed_same_bytes(tmp_path):
    a = run_wrist_study(tmp_path / "a", n_poses=8, seed=11)
    b = run_wrist_study(tmp_path / "b", n_poses=8, seed=11)
    for key in ("table_md", "table_csv", "joints_csv", "comfort_csv", "report_md", "figure_png", "figure_pdf"):
        assert a.paths[key].read_bytes() == b.paths[key].read_bytes(), key


@pytest.mark.parametrize("kwargs, message", [
    ({"n_poses": 0}, r"n_poses=0 must be in \[1, 100000\]"),
    ({"n_poses": -5}, r"n_poses=-5 must be in \[1, 100000\]"),
    ({"n_poses": 2.5}, r"n_poses=2.5 must be an integer in \[1, 100000\]"),
    ({"n_poses": True}, r"n_poses=True must be an integer"),
    ({"seed": -1}, r"seed=-1 must be an integer >= 0"),
])
def test_bad_arguments_name_the_value_and_the_range(tmp_path, kwargs, message):
    with pytest.raises(ValueError, match=message):
        run_wrist_study(tmp_path, **kwargs)


def test_out_dir_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "file.txt"
    f.write_text("x")
    with pytest.raises(ValueError, match="is not a directory"):
        run_wrist_study(f, n_poses=1)


def test_bad_distribution_file_names_the_value(tmp_path):
    text = data_path("wrist_poses.toml").read_text().replace("depth_max_m = 0.15", "depth_max_m = -0.05")
    bad = tmp_path / "wrist_poses.toml"
    bad.write_text(text)
    with pytest.raises(DataFileError, match=r"depth_max_m \(-0.05\)"):
        load_wrist_study_config(bad)
    missing = tmp_path / "missing_key.toml"
    missing.write_text(data_path("wrist_poses.toml").read_text().replace("view_weight = 1.0", ""))
    with pytest.raises(DataFileError, match="view_weight"):
        load_wrist_study_config(missing)
