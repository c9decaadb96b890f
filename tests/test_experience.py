"""Experience measures against closed-form answers."""

import numpy as np
import pytest

from sim.experience import fork_jerk_rms

DT = 0.001


REST_S = 0.5  # at rest before and after the move


def minimum_jerk_line(distance_m: float, duration_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times, positions (N, 3) along x, and the analytic jerk (N,) of a minimum-jerk move between rests."""
    t = np.arange(0.0, duration_s + 2 * REST_S, DT)
    tau = np.clip((t - REST_S) / duration_s, 0.0, 1.0)
    x = distance_m * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    moving = (tau > 0.0) & (tau < 1.0)
    jerk = np.where(moving, distance_m / duration_s**3 * 60.0 * (1.0 - 6.0 * tau + 6.0 * tau**2), 0.0)
    return t, np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1), jerk


def test_rms_jerk_of_a_minimum_jerk_move_is_26_8_D_over_T_cubed():
    # Flash & Hogan 1985: over the move, RMS jerk = 60 / sqrt(5) D / T^3 = 26.83 D / T^3; the rests
    # around it dilute the mean square by T / (T + 2 REST_S).
    d, T = 0.1, 2.0
    t, p, _ = minimum_jerk_line(d, T)
    expected = 60.0 / np.sqrt(5.0) * d / T**3 * np.sqrt(T / (T + 2 * REST_S))
    assert fork_jerk_rms(t, p) == pytest.approx(expected, rel=0.05)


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
