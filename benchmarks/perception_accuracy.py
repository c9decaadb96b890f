"""Perception accuracy and cost: mouth localisation and food-scan offsets over seeded participants
and head poses, with the simulated RealSense cameras.

For each participant (seed, food, skewering offset, sensor noise) the arm is put at the scan pose
and the D405 scan runs; then at the face pose, for each head pose (frontal first, then seeded
yaw/pitch/shifts of the head), the D435 face detection runs. Errors are against the simulation's
ground truth: the mouth_center site, and the offsets from the food's exact box in the mouth frame at
the entry (the scan keeps the tines too, as the paper's cloud does; that shows up in the error for
foods narrower than the tines).

    MUJOCO_GL=egl .venv/bin/python benchmarks/perception_accuracy.py [--participants 8] [--poses 5] [--trials 1]

Prints median and 95th percentile of the errors and the perception time per trial (rendering plus
processing of one scan and one face capture); `--trials N` also times N full trials per
perception mode.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controller.config import load_controller_params, load_methods  # noqa: E402
from controller.feeding_controller import FeedingController  # noqa: E402
from controller.ik import solve_ik  # noqa: E402
from controller.kinematics import T_flange_fork, forward_kinematics, load_fork_chain  # noqa: E402
from controller.mouth_detection import dlib_models  # noqa: E402
from controller.targeting import (R_WORLD_MOUTH_EXPECTED, R_world_fork_at_entry, entry_offsets,  # noqa: E402
                                  perceive_food, perceive_mouth)
from controller.types import FoodScan  # noqa: E402
from sim.food import FoodSpec, load_foods  # noqa: E402
from sim.person import PersonParams  # noqa: E402
from sim.world import FeedingSim  # noqa: E402
from study.trial.robot import SimRobot  # noqa: E402

NECK = ("neck_x", "neck_y", "neck_z", "neck_pitch", "neck_yaw")
HEAD_POSE_RANGE = np.array([0.02, 0.02, 0.02, 0.2, 0.3])  # m, m, m, rad, rad: uniform +- these


def q_arm_for(chain, p_world_tip: np.ndarray, q_wrist: np.ndarray) -> np.ndarray:
    """Arm joints (7,) putting the fork tip at `p_world_tip`, nominal flange orientation."""
    R = forward_kinematics(chain, np.r_[chain.q_nominal_rad, 0, 0]).T_world_flange[:3, :3] @ T_flange_fork(chain, q_wrist)[:3, :3]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p_world_tip
    res = solve_ik(chain, T, np.r_[chain.q_nominal_rad, q_wrist], wrist_fixed=True)
    if not res.converged[0]:
        raise RuntimeError(f"IK did not reach {p_world_tip}")
    return res.q_rad[0, :7]


def true_box_mouth(food: FoodSpec, lateral_m: float, R_mouth_fork: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact axis-aligned box (lo, hi) of the food in the mouth frame at the entry (food frame = fork frame)."""
    a = np.asarray(food.half_extents_m)
    R = R_mouth_fork
    if food.geom == "ellipsoid":
        half = np.sqrt(((R * a) ** 2).sum(axis=1))
    elif food.geom == "box":
        half = (np.abs(R) * a).sum(axis=1)
    else:  # cylinder along the fork's x: half length a[0], radius a[1]
        e = R[:, 0]
        half = np.abs(e) * a[0] + a[1] * np.sqrt(np.clip(1 - e**2, 0, None))
    c = R @ food.center_in_fork_m(lateral_m)
    return c - half, c + half


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--participants", type=int, default=8)
    ap.add_argument("--poses", type=int, default=5, help="head poses per participant (the first is frontal)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trials", type=int, default=0, help="also time this many full trials per perception mode")
    args = ap.parse_args()

    chain, params = load_fork_chain(), load_controller_params()
    ctl = FeedingController(load_methods()["ours"], params, chain)
    foods = load_foods()
    names = sorted(foods)
    q_scan = q_arm_for(chain, np.asarray(params.poses.scan_tip_m), ctl.wrist_scan)
    q_face = q_arm_for(chain, ctl.face_tip_m(), ctl.wrist_face)
    R_entry = R_world_fork_at_entry(chain, R_WORLD_MOUTH_EXPECTED, ctl.wrist_entry)
    R_mouth_fork = R_WORLD_MOUTH_EXPECTED.T @ R_entry
    clearance = params.trajectory.top_clearance_m

    t = time.perf_counter()
    dlib_models()
    t_dlib = time.perf_counter() - t

    mouth_err, mouth_err_xy, failures, offset_err, times = [], [], [], [], []
    for i in range(args.participants):
        rng = np.random.default_rng(args.seed + i)
        food = foods[names[int(rng.integers(len(names)))]]
        sim = FeedingSim(food, PersonParams.draw(rng), rng)
        robot = SimRobot(sim, perception="camera")
        lateral = float(rng.normal(0.0, 0.003))
        sim.reset(q_scan, ctl.wrist_scan, lateral)
        t0 = time.perf_counter()
        cap = robot.capture("scan")
        t1 = time.perf_counter()
        scan = perceive_food(cap)
        t2 = time.perf_counter()
        off = entry_offsets(scan, R_entry, R_WORLD_MOUTH_EXPECTED, clearance)
        lo, hi = true_box_mouth(food, lateral, R_mouth_fork)
        true = entry_offsets(FoodScan(np.array([lo, hi]) @ R_mouth_fork, 2, "geometry"), R_entry, R_WORLD_MOUTH_EXPECTED, clearance)
        offset_err.append([off.x_m - true.x_m, off.y_m - true.y_m])
        print(f"participant {i}: {food.name:13s} skewered {lateral * 1000:+.1f} mm, {scan.n_points} points, "
              f"offset error x {offset_err[-1][0] * 1000:+.2f} y {offset_err[-1][1] * 1000:+.2f} mm")
        face_times = []
        for j in range(args.poses):
            sim.reset(q_face, ctl.wrist_face, lateral)
            pose = np.zeros(5) if j == 0 else rng.uniform(-1, 1, 5) * HEAD_POSE_RANGE
            for name, value in zip(NECK, pose):
                sim.data.qpos[sim.model.joint(name).qposadr[0]] = value
            mujoco.mj_forward(sim.model, sim.data)
            t3 = time.perf_counter()
            cap = robot.capture("face")
            t4 = time.perf_counter()
            est = perceive_mouth(cap)
            t5 = time.perf_counter()
            face_times.append((t4 - t3, t5 - t4))
            T_true = sim.T_world_mouth()
            if not est.ok:
                failures.append((i, j, est.reason))
                print(f"  head pose {j} {np.round(pose, 3).tolist()}: FAILED ({est.reason})")
                continue
            err = est.p_world_mouth_m - T_true[:3, 3]
            err_mouth = T_true[:3, :3].T @ err
            mouth_err.append(float(np.linalg.norm(err)))
            mouth_err_xy.append(float(np.linalg.norm(err_mouth[:2])))
            print(f"  head pose {j} {np.round(pose, 3).tolist()}: mouth error {mouth_err[-1] * 1000:.1f} mm "
                  f"(mouth frame x {err_mouth[0] * 1000:+.1f} y {err_mouth[1] * 1000:+.1f} z {err_mouth[2] * 1000:+.1f})")
        robot.close()
        # per trial: one scan and one face capture (the first face capture pays for its renderer)
        times.append([t1 - t0, t2 - t1, face_times[0][0], face_times[0][1]])

    mouth_err, mouth_err_xy = np.array(mouth_err) * 1000, np.array(mouth_err_xy) * 1000
    off_abs = np.abs(np.array(offset_err)) * 1000
    times = np.array(times)
    n_faces = args.participants * args.poses
    print()
    print(f"mouth localisation ({len(mouth_err)} of {n_faces} detections; {len(failures)} refused):")
    print(f"  3D error     median {np.median(mouth_err):.1f} mm   p95 {np.percentile(mouth_err, 95):.1f} mm")
    print(f"  in the face  median {np.median(mouth_err_xy):.1f} mm   p95 {np.percentile(mouth_err_xy, 95):.1f} mm  (mouth x, y)")
    print(f"scan offsets ({args.participants} scans), |error| against the food's exact box:")
    print(f"  x  median {np.median(off_abs[:, 0]):.2f} mm   p95 {np.percentile(off_abs[:, 0], 95):.2f} mm")
    print(f"  y  median {np.median(off_abs[:, 1]):.2f} mm   p95 {np.percentile(off_abs[:, 1], 95):.2f} mm")
    print("perception time per trial (median over participants, s):")
    print(f"  scan: render {np.median(times[:, 0]):.3f} + point cloud {np.median(times[:, 1]):.3f}; "
          f"face: render {np.median(times[:, 2]):.3f} + detection {np.median(times[:, 3]):.3f}; "
          f"total {np.median(times.sum(axis=1)):.3f}")
    print(f"  once per process: dlib models {t_dlib:.2f} s")

    if args.trials:
        from study.trial.runner import TrialSpec, run_trial

        for mode in ("ground_truth", "camera"):
            walls = []
            for k in range(args.trials):
                t = time.perf_counter()
                run_trial(TrialSpec("ours", "strawberry", args.seed + k), None, perception=mode)
                walls.append(time.perf_counter() - t)
            print(f"full trial, perception={mode}: {np.median(walls):.2f} s wall (median of {args.trials})")


if __name__ == "__main__":
    main()
