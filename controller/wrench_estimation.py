"""From raw F/T readings to the external wrench on the fork.

The reading r (sensor frame) is bias + the payload's weight + the external wrench. We estimate
the payload mass from two readings at rest in different orientations (the fork's own mass is
the prior until then), re-zero the bias at rest before each motion (tare), and remove the
payload's weight at the current orientation every tick. Torques are only tared.
"""

from __future__ import annotations

import numpy as np

GRAVITY_WORLD_M_S2 = np.array([0.0, 0.0, -9.81])


def external_wrench_world(reading_ft: np.ndarray, bias_ft: np.ndarray, R_world_ft: np.ndarray,
                          payload_mass_kg: np.ndarray | float) -> np.ndarray:
    """External wrench (..., 6) [N, N m] on the fork, world axes, from readings (..., 6) in the
    sensor frame, their bias (..., 6), the sensor's orientation (..., 3, 3) and the payload mass
    (...): R (r_f - b_f - R^T m g) and R (r_t - b_t), gravity along world -z. Broadcasts over the
    leading axes, with the same bits for one reading as for many, and as controller.compiled's twin."""
    r = np.asarray(reading_ft, dtype=float) - bias_ft
    R = np.asarray(R_world_ft, dtype=float)
    weight_z = GRAVITY_WORLD_M_S2[2] * np.asarray(payload_mass_kg, dtype=float)[..., None]
    force_ft = r[..., :3] - R[..., 2, :] * weight_z  # R^T (m g) = m g_z R[2, :]
    return np.concatenate([_rotate(R, force_ft), _rotate(R, r[..., 3:])], axis=-1)


def _rotate(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R v for (..., 3, 3) and (..., 3), each row's products summed left to right: the order of the
    compiled tick (a BLAS product's order, and so its last bit, depends on the CPU's kernel)."""
    return R[..., 0] * v[..., 0, None] + R[..., 1] * v[..., 1, None] + R[..., 2] * v[..., 2, None]


class WrenchEstimator:
    def __init__(self, payload_mass_prior_kg: float, bias: np.ndarray | None = None):
        """bias: (6,) array to keep the bias in (updated in place), e.g. a ControlArrays view."""
        self.payload_mass_kg = payload_mass_prior_kg
        self.bias = np.zeros(6) if bias is None else bias
        self.tared = False
        self._samples: list[tuple[np.ndarray, np.ndarray]] = []
        self._calibration: list[tuple[np.ndarray, np.ndarray]] = []

    def add_rest_sample(self, reading: np.ndarray, R_world_ft: np.ndarray) -> None:
        """Collect a reading taken at rest (averaged by the next `tare`)."""
        self._samples.append((reading.copy(), R_world_ft.copy()))

    def tare(self, remember_for_calibration: bool = False) -> None:
        """Re-zero with the collected rest samples: afterwards the external wrench reads ~0."""
        if not self._samples:
            return
        r = np.mean([s[0] for s in self._samples], axis=0)
        R = self._samples[-1][1]
        self._samples.clear()
        if remember_for_calibration:
            self._calibration.append((r, R))
            if len(self._calibration) >= 2:
                self._estimate_mass()
        self.bias[:] = r - np.concatenate([self._weight_in_sensor(R), np.zeros(3)])
        self.tared = True

    def _estimate_mass(self) -> None:
        (r1, R1), (r2, R2) = self._calibration[-2:]
        a = R1.T @ GRAVITY_WORLD_M_S2 - R2.T @ GRAVITY_WORLD_M_S2
        denom = float(a @ a)
        if denom > 1.0:  # orientations differ enough to tell weight from bias
            self.payload_mass_kg = max(0.0, float(a @ (r1[:3] - r2[:3])) / denom)

    def _weight_in_sensor(self, R_world_ft: np.ndarray) -> np.ndarray:
        return R_world_ft.T @ (self.payload_mass_kg * GRAVITY_WORLD_M_S2)

    def external_wrench_world(self, reading: np.ndarray, R_world_ft: np.ndarray) -> np.ndarray:
        """External wrench (6,) [N, N m] applied to the fork by its surroundings, world axes."""
        return external_wrench_world(reading, self.bias, R_world_ft, self.payload_mass_kg)
