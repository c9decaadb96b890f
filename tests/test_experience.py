"""Experience measures against closed-form answers."""

from types import SimpleNamespace

import numpy as np
import pytest

from sim.person import Person
from sim.experience import (JERK_RATE_HZ, PERSONAL_SPACE_RADIUS_M, REST_MARGIN_S, experience_measures, fork_jerk_rms,
                            personal_space_intrusion_m, robot_insertion_m)

DT = 0.001


REST_S = 0.5  # at rest before and after the move


def minimum_jerk_line(distance_m: float, duration_s: float, rest_s: float = REST_S) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times, positions (N, 3) along x, and the analytic jerk (N,) of a minimum-jerk move between rests."""
    t = np.arange(0.0, duration_s + 2 * rest_s, DT)
    tau = np.clip((t - rest_s) / duration_s, 0.0, 1.0)
    x = distance_m * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    moving = (tau > 0.0) & (tau < 1.0)
    jerk = np.where(moving, distance_m / duration_s**3 * 60.0 * (1.0 - 6.0 * tau + 6.0 * tau**2), 0.0)
    return t, np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1), jerk


def test_rms_jerk_of_a_minimum_jerk_move_is_26_8_D_over_T_cubed():
    # Flash & Hogan 1985: over the move, RMS jerk = 60 / sqrt(5) D / T^3 = 26.83 D / T^3. What counts
    # is the move and up to REST_MARGIN_S (plus a jerk sample's two 50 ms blocks) of the rests on
    # either side, around where it is faster than a waiting fork: its slow ends, where the jerk is
    # largest, belong to it. So the value lies between that figure diluted by those margins (and the
    # 20 Hz averaging, < 5 %) and the figure itself.
    d, T = 0.1, 2.0
    t, p, _ = minimum_jerk_line(d, T, rest_s=3.0)
    over_the_move = 60.0 / np.sqrt(5.0) * d / T**3
    diluted = over_the_move * np.sqrt(T / (T + 2 * (REST_MARGIN_S + 2 / JERK_RATE_HZ))) * 0.95
    assert diluted < fork_jerk_rms(t, p) < over_the_move


def test_a_fork_that_waits_longer_is_not_a_smoother_one():
    short_t, short_p, _ = minimum_jerk_line(0.1, 2.0, rest_s=0.5)
    long_t, long_p, _ = minimum_jerk_line(0.1, 2.0, rest_s=3.0)
    assert fork_jerk_rms(long_t, long_p) == pytest.approx(fork_jerk_rms(short_t, short_p), rel=0.01)
    # a second move after a 3 s wait: the two moves' jerk, not the wait's zeros
    t, p, _ = minimum_jerk_line(0.1, 2.0, rest_s=1.5)
    twice_t = np.arange(2 * len(t)) * DT
    twice_p = np.concatenate([p, p + p[-1]])
    assert fork_jerk_rms(twice_t, twice_p) == pytest.approx(fork_jerk_rms(short_t, short_p), rel=0.02)


def test_a_move_shorter_than_the_rest_margins_is_measured_whole():
    """A path of fewer 20 Hz blocks than the moving window (2 x REST_MARGIN_S) still gives the
    jerk of the move (a 0.3 s stretch of a trial's exit, say): all of it is within the margin."""
    t, p, jerk = minimum_jerk_line(0.02, 0.3, rest_s=0.0)
    assert len(t) * DT < 2 * REST_MARGIN_S
    expected = float(np.sqrt(np.mean(jerk ** 2)))
    assert fork_jerk_rms(t, p, np.ones(len(t), bool)) == pytest.approx(expected, rel=0.35)
    assert fork_jerk_rms(t, p, np.ones(len(t), bool)) == fork_jerk_rms(t, p)


def test_only_the_jerk_near_the_face_counts():
    t, p, jerk = minimum_jerk_line(0.1, 2.0)
    near = (t > 1.0) & (t < 2.0)  # the middle half of the move
    expected = float(np.sqrt(np.mean(jerk[near] ** 2)))
    assert fork_jerk_rms(t, p, near) == pytest.approx(expected, rel=0.05)
    # what happens far away does not count: shake the path outside the near window
    shaken = p.copy()
    far = (t < 0.85) | (t > 2.15)  # a jerk sample spans 4 blocks of 50 ms around its middle
    shaken[far, 1] += 0.002 * np.sin(2 * np.pi * 3.0 * t[far])
    assert fork_jerk_rms(t, shaken, near) == pytest.approx(fork_jerk_rms(t, p, near), rel=0.05)
    assert fork_jerk_rms(t, shaken) > 2.0 * fork_jerk_rms(t, p)


def _approach(fork_z_m: np.ndarray, mouth_z_m: np.ndarray):
    """Fork tip and mouth moving along the world's x, the mouth's z (out of the mouth) being -x:
    positions along -x (towards the robot) per tick, 1 kHz."""
    t = np.arange(len(fork_z_m)) * 0.001
    tip = np.zeros((len(t), 3))
    mouth = np.zeros((len(t), 3))
    tip[:, 0], mouth[:, 0] = -fork_z_m, -mouth_z_m
    z_out = np.tile([-1.0, 0.0, 0.0], (len(t), 1))
    return t, tip, mouth, z_out


def test_the_robot_inserting_the_fork_counts_the_head_taking_it_does_not():
    ramp = np.linspace(0.0, 1.0, 2000)
    # the fork comes from 3 cm in front of the lips to 2 cm past them; the mouth is still
    t, tip, mouth, z = _approach(0.03 - 0.05 * ramp, np.zeros(2000))
    assert robot_insertion_m(t, tip, mouth, z) == pytest.approx(0.02, abs=0.002)
    # the fork stands 3 cm in front of the lips; the person leans in 5 cm (2 cm past the tines' tip)
    t, tip, mouth, z = _approach(np.full(2000, 0.03), 0.05 * ramp)
    assert robot_insertion_m(t, tip, mouth, z) == pytest.approx(0.0, abs=1e-9)
    # the fork going in and out again: only the way in counts; after the bite nothing counts
    path = 0.03 - 0.05 * np.r_[ramp, ramp[::-1]]
    t, tip, mouth, z = _approach(path, np.zeros(4000))
    assert robot_insertion_m(t, tip, mouth, z) == pytest.approx(0.02, abs=0.002)
    assert robot_insertion_m(t, tip, mouth, z, until_t_s=1.6) == pytest.approx(0.01, abs=0.002)  # 1 cm in by then


def test_personal_space_is_carried_with_the_person():
    """The same 5 cm closing counts the same whether the arm comes closer or the person leans in."""
    lean = np.linspace(0.0, 0.05, 50)[:, None] * np.array([1.0, 0.0, 0.0])  # towards the arm, along +x
    still_mouth = np.zeros((50, 3))
    arm_still = np.tile([[[0.40, 0.0, 0.0], [0.60, 0.0, 0.0]]], (50, 1, 1))  # two link origins, 40 and 60 cm away
    arm_coming = arm_still - lean[:, None, :]
    assert personal_space_intrusion_m(arm_still, still_mouth) == pytest.approx(PERSONAL_SPACE_RADIUS_M - 0.40, abs=1e-12)
    assert personal_space_intrusion_m(arm_coming, still_mouth) == pytest.approx(PERSONAL_SPACE_RADIUS_M - 0.35, abs=1e-12)
    assert personal_space_intrusion_m(arm_still, lean) == pytest.approx(PERSONAL_SPACE_RADIUS_M - 0.35, abs=1e-12)
    # an arm outside the zone intrudes by nothing; no samples, nothing
    assert personal_space_intrusion_m(arm_still + np.array([0.2, 0.0, 0.0]), lean) == 0.0
    assert personal_space_intrusion_m(np.zeros((0, 6, 3)), np.zeros((0, 3))) == 0.0



def test_jitter_leaves_out_the_ticks_the_teeth_hold_the_fork_back():
    # 2 s moving near the mouth: 3 mm off the plan while free, then 1 s held back 5 cm by the bite
    n = 2000
    t = np.arange(n) * DT
    plan = np.zeros((n, 3))
    fork = plan + np.array([0.003, 0.0, 0.0])
    held = t >= 1.0
    fork[held] = plan[held] + np.array([0.0, 0.0, -0.05])
    contacts = SimpleNamespace(groups=("lip", "teeth", "palate", "face"), peak_N=np.zeros(4), impulse_Ns=np.zeros(4),
                               window_peak_N=np.zeros(4), window_started=False)
    m = experience_measures(
        t_s=t, moving=np.ones(n, bool), p_fork_m=fork, p_fork_desired_m=plan, p_mouth_m=np.zeros((n, 3)),
        z_mouth_out=np.tile([0.0, 0.0, 1.0], (n, 1)), p_mouth_rest_m=np.zeros(3), contacts=contacts,
        held_by_teeth=held, arm_points_m=np.ones((3, 2, 3)), arm_mouth_m=np.zeros((3, 3)), arrival_t_s=None,
        bite_t_s=None, pull_off_force_N=0.0, pull_off_impulse_Ns=0.0, bite_load_N=0.0, success=True)
    assert m["fork_jitter_unheld_rms_m"] == pytest.approx(0.003, rel=1e-9)
    assert m["fork_jitter_rms_m"] == pytest.approx(np.sqrt((0.003**2 + 0.05**2) / 2), rel=1e-9)  # the plan's view
