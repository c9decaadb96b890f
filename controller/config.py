"""Validated controller configuration: methods (data/methods.toml) and parameters (data/controller.toml)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from enum import StrEnum
from pathlib import Path

import numpy as np

from bitelab_data import DataFileError, data_path, load_named_tables, load_toml, require_keys
from controller.types import ExitTrigger, Feeder

_METHOD_KEYS = ("label", "entry_kP", "entry_kI_Hz", "exit_kP", "exit_kI_Hz", "entry_depth_m", "bite_timeout_s", "exit_on", "feeder",
                "exit_delay_s")


@dataclass(frozen=True)
class MethodConfig:
    """A feeding method: the phased reactivity gains (mouth frame) and where the fork stops."""

    name: str
    label: str
    entry_kP: tuple[float, ...]
    entry_kI_Hz: tuple[float, ...]
    exit_kP: tuple[float, ...]
    exit_kI_Hz: tuple[float, ...]
    entry_depth_m: float
    bite_timeout_s: float
    exit_on: ExitTrigger = ExitTrigger.BITE
    feeder: Feeder = Feeder.ROBOT
    exit_delay_s: float = 0.0  # from the bite's detection to the start of the exit (a human's reaction)

    def __post_init__(self) -> None:
        where = f"method {self.name!r}"
        for name, kind in (("feeder", Feeder), ("exit_on", ExitTrigger)):
            value = getattr(self, name)
            if value not in {k.value for k in kind}:
                raise DataFileError(f"{where}: {name}={value!r} is not one of {[k.value for k in kind]}")
            object.__setattr__(self, name, kind(value))  # (from the TOML or a trial record: a plain string)
        for f in ("entry_kP", "entry_kI_Hz", "exit_kP", "exit_kI_Hz"):
            v = getattr(self, f)
            if len(v) != 6:
                raise DataFileError(f"{where}: {f} must have 6 entries [fx, fy, fz, tx, ty, tz], got {len(v)}")
            if any(x < 0 for x in v):
                raise DataFileError(f"{where}: {f}={list(v)} must be >= 0 (a negative gain pushes back on a push)")
            if any(x != 0 for x in v[3:]):
                raise DataFileError(f"{where}: {f} torque parts must be 0 (the paper), got {list(v[3:])}")
        if not -0.1 <= self.entry_depth_m <= 0.03:
            raise DataFileError(f"{where}: entry_depth_m={self.entry_depth_m} must be in [-0.1, 0.03] m")
        if not 0 < self.bite_timeout_s <= 30:
            raise DataFileError(f"{where}: bite_timeout_s={self.bite_timeout_s} must be in (0, 30] s")
        if not 0 <= self.exit_delay_s <= 2:
            raise DataFileError(f"{where}: exit_delay_s={self.exit_delay_s} must be in [0, 2] s")

    @property
    def in_mouth(self) -> bool:
        return self.entry_depth_m > 0

    def to_table(self) -> dict:
        """The method as a [method.NAME] table of methods.toml (what load_methods reads back)."""
        table = {k: getattr(self, k) for k in _METHOD_KEYS}
        return {k: (list(v) if isinstance(v, tuple) else str(v) if isinstance(v, StrEnum) else v)
                for k, v in table.items()}


def _methods_of(path: Path) -> dict[str, MethodConfig]:
    out = {}
    for name, t in load_named_tables(path, "method", _METHOD_KEYS).items():
        out[name] = MethodConfig(
            name=name,
            label=str(t["label"]),
            **{k: tuple(float(x) for x in t[k]) for k in ("entry_kP", "entry_kI_Hz", "exit_kP", "exit_kI_Hz")},
            entry_depth_m=float(t["entry_depth_m"]),
            bite_timeout_s=float(t["bite_timeout_s"]),
            exit_on=str(t["exit_on"]),
            feeder=str(t["feeder"]),
            exit_delay_s=float(t["exit_delay_s"]),
        )
    return out


def load_methods(path: Path | None = None, extra: Sequence[Path] = ()) -> dict[str, MethodConfig]:
    """All methods of data/methods.toml (or `path`), then the [method.NAME] tables of each `extra`
    file (e.g. a tuned method from `bitelab tune`), validated; an extra name may not redefine one."""
    out = _methods_of(path or data_path("methods.toml"))
    for file in extra:
        for name, method in _methods_of(Path(file)).items():
            if name in out:
                raise DataFileError(f"{file}: [method.{name}] is already defined; an added method needs a new name "
                                    f"(taken: {', '.join(sorted(out))})")
            out[name] = method
    return out


@dataclass(frozen=True)
class ImpedanceParams:
    stiffness_trans_N_m: float
    stiffness_rot_Nm_rad: float
    damping_trans_Ns_m: float
    damping_rot_Nms_rad: float
    null_stiffness_Nm_rad: float
    null_damping_Nms_rad: float
    integral_limit_Ns: float
    force_deadband_N: float


@dataclass(frozen=True)
class TrajectoryParams:
    arc_radius_m: float
    arc_angle_rad: float
    pre_entry_standoff_m: float
    entry_pitch_rad: float
    arc_start_pitch_rad: float
    lower_after_entry_m: float
    top_clearance_m: float
    move_low_s: float
    arc_s: float
    settle_s: float
    entry_s: float
    lower_s: float
    exit_straight_s: float
    exit_arc_s: float
    scan_move_s: float
    face_move_s: float
    capture_settle_s: float
    face_retries: int


@dataclass(frozen=True)
class PoseParams:
    scan_tip_m: tuple[float, float, float]
    expected_mouth_m: tuple[float, float, float]
    face_camera_standoff_m: float
    wrist_camera_in_mount_m: tuple[float, float, float]


@dataclass(frozen=True)
class SafeStopParams:
    """What the arm does after the software stop or the e-stop: the Cartesian impedance's
    stiffness scaled down (damping by its square root, so the damping ratio stays), its set point
    backing out along the mouth's z (out of the mouth) by retract_m over retract_s (minimum jerk);
    the trial goes on for hold_s after the stop. The defaults are bitelab's behaviour before
    this existed (and that of trial files without it): hold the stop pose rigidly, end at once."""
    stiffness_scale: float = 1.0
    retract_m: float = 0.0
    retract_s: float = 1.0
    hold_s: float = 0.0

    def __post_init__(self) -> None:
        if not 0 < self.stiffness_scale <= 1:
            raise DataFileError(f"controller.toml: [safe_stop] stiffness_scale={self.stiffness_scale} must be in (0, 1]")
        if self.retract_m < 0 or self.hold_s < 0 or self.retract_s <= 0:
            raise DataFileError(f"controller.toml: [safe_stop] needs retract_m >= 0 ({self.retract_m}), "
                                f"retract_s > 0 ({self.retract_s}) and hold_s >= 0 ({self.hold_s})")


@dataclass(frozen=True)
class ControllerParams:
    impedance: ImpedanceParams
    trajectory: TrajectoryParams
    poses: PoseParams
    bite_force_threshold_N: float
    safety_force_limit_N: float
    safe_stop: SafeStopParams = SafeStopParams()

    def __post_init__(self) -> None:
        for group in (self.impedance, self.trajectory):
            for f in fields(group):
                v = getattr(group, f.name)
                if v < 0:
                    raise DataFileError(f"controller.toml: {f.name}={v} must be >= 0")
        if not 0 < self.bite_force_threshold_N < self.safety_force_limit_N:
            raise DataFileError(
                f"controller.toml: need 0 < bite force_threshold_N ({self.bite_force_threshold_N}) "
                f"< safety force_limit_N ({self.safety_force_limit_N})")


def _section(cls, table: dict, where: str):
    names = tuple(f.name for f in fields(cls))
    require_keys(table, names, where)
    kw = {}
    for f in fields(cls):
        v = table[f.name]
        kw[f.name] = tuple(float(x) for x in v) if isinstance(v, list) else (int(v) if f.type == "int" else float(v))
    return cls(**kw)


def load_controller_params(path: Path | None = None) -> ControllerParams:
    """data/controller.toml, validated."""
    path = path or data_path("controller.toml")
    t = load_toml(path)
    try:
        return ControllerParams(
            impedance=_section(ImpedanceParams, t["impedance"], f"{path}: [impedance]"),
            trajectory=_section(TrajectoryParams, t["trajectory"], f"{path}: [trajectory]"),
            poses=_section(PoseParams, t["poses"], f"{path}: [poses]"),
            bite_force_threshold_N=float(t["bite"]["force_threshold_N"]),
            safety_force_limit_N=float(t["safety"]["force_limit_N"]),
            safe_stop=_section(SafeStopParams, t["safe_stop"], f"{path}: [safe_stop]"),
        )
    except KeyError as e:
        raise DataFileError(f"{path}: missing section or key {e}") from None


def gains_6(values: tuple[float, ...]) -> np.ndarray:
    return np.asarray(values, dtype=float)
