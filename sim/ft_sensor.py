"""ATI Mini45 force/torque sensor model: the MuJoCo reading plus bias and noise, in counts.

Datasheet (ATI Mini45, SI-145-5 calibration): resolution 1/16 N (Fx, Fy), 1/16 N (Fz),
1/752 N m (torques). We model white noise with a standard deviation of half a count and a
per-trial bias drawn once (uncompensated offsets after power-up, of the order of tenths of N),
which is why the controller tares the sensor before it moves. Like the sensor's own output (ATI
reports integer counts, its "counts per force" and "counts per torque" being the reciprocal of
the resolution), the reading is a whole number of counts: round(value * counts_per_unit) /
counts_per_unit, so nothing finer than the resolution reaches the controller or the log. The reading follows ATI's
convention, the wrench the fork side applies to the sensor: the negative of MuJoCo's force and torque
sensors (the parent's wrench on the child), converted in sim.kernels.read_sensors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FTSensorModel:
    force_noise_std_N: float = 0.03
    torque_noise_std_Nm: float = 0.0007
    force_bias_std_N: float = 0.3
    torque_bias_std_Nm: float = 0.005
    force_counts_per_N: float = 16.0
    torque_counts_per_Nm: float = 752.0

    def __post_init__(self) -> None:
        for name in ("force_noise_std_N", "torque_noise_std_Nm", "force_bias_std_N", "torque_bias_std_Nm"):
            if getattr(self, name) < 0:
                raise ValueError(f"FTSensorModel.{name}={getattr(self, name)} must be >= 0")
        for name in ("force_counts_per_N", "torque_counts_per_Nm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"FTSensorModel.{name}={getattr(self, name)} must be > 0")

    def draw_bias(self, rng: np.random.Generator) -> np.ndarray:
        """One trial's bias (6,)."""
        return np.concatenate(
            [rng.normal(0, self.force_bias_std_N, 3), rng.normal(0, self.torque_bias_std_Nm, 3)]
        )

    def noise_std(self) -> np.ndarray:
        return np.array([self.force_noise_std_N] * 3 + [self.torque_noise_std_Nm] * 3)

    def counts_per_unit(self) -> np.ndarray:
        """(6,) counts per N (forces) and per N m (torques): one count is the resolution."""
        return np.array([self.force_counts_per_N] * 3 + [self.torque_counts_per_Nm] * 3)

