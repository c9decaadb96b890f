"""Foods: their geometry and mass on the tines, how hard they hold, and when they break."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from bitelab_data import DataFileError, data_path, load_named_tables

SHAPES = ("round", "irregular", "cylinder", "cube")
SIZES = ("small", "medium", "large")
DEFORMABILITIES = ("robust", "rigid", "fragile")
GEOMS = ("ellipsoid", "box", "cylinder_x")
_KEYS = (
    "shape", "size", "deformability", "geom", "half_extents_m", "mass_kg", "retention_N",
    "skewer_depth_m", "friction", "break_force_N", "rgba",
)


@dataclass(frozen=True)
class FoodSpec:
    """One food as it sits on the fork (fork frame: x across tines, z out of the tip)."""

    name: str
    shape: str
    size: str
    deformability: str
    geom: str
    half_extents_m: tuple[float, float, float]
    mass_kg: float
    retention_N: float  # pull along the fork that strips the food off the tines
    skewer_depth_m: float  # how far the tines go into the food
    friction: float
    break_force_N: float  # 0: does not break
    rgba: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        where = f"food {self.name!r}"
        for field_name, allowed in (("shape", SHAPES), ("size", SIZES), ("deformability", DEFORMABILITIES), ("geom", GEOMS)):
            value = getattr(self, field_name)
            if value not in allowed:
                raise DataFileError(f"{where}: {field_name}={value!r} is not one of {list(allowed)}")
        if len(self.half_extents_m) != 3 or min(self.half_extents_m) <= 0:
            raise DataFileError(f"{where}: half_extents_m={list(self.half_extents_m)} must be 3 positive numbers")
        for field_name in ("mass_kg", "retention_N", "skewer_depth_m", "friction"):
            if getattr(self, field_name) <= 0:
                raise DataFileError(f"{where}: {field_name}={getattr(self, field_name)} must be > 0")
        if self.break_force_N < 0:
            raise DataFileError(f"{where}: break_force_N={self.break_force_N} must be >= 0")
        if self.skewer_depth_m > 2 * self.half_extents_m[2]:
            raise DataFileError(f"{where}: skewer_depth_m={self.skewer_depth_m} exceeds the food's length")

    @property
    def fragile(self) -> bool:
        return self.break_force_N > 0

    def extent_m(self, u_food: np.ndarray) -> float:
        """How far the surface reaches from the centre along the unit direction u_food (food body
        frame): the support function of the food's geom (the cylinder's axis is body x)."""
        a, u = np.asarray(self.half_extents_m), np.asarray(u_food, dtype=float)
        if self.geom == "ellipsoid":
            return float(np.linalg.norm(a * u))
        if self.geom == "box":
            return float(a @ np.abs(u))
        return float(a[0] * abs(u[0]) + a[1] * math.hypot(u[1], u[2]))

    def center_in_fork_m(self, lateral_offset_m: float = 0.0) -> np.ndarray:
        """Food centre in the fork-tip frame: the tines reach skewer_depth into it."""
        return np.array([lateral_offset_m, 0.0, self.half_extents_m[2] - self.skewer_depth_m])


def load_foods(path: Path | None = None) -> dict[str, FoodSpec]:
    """All foods of `data/foods.toml`, validated."""
    path = path or data_path("foods.toml")
    foods = {}
    for name, table in load_named_tables(path, "food", _KEYS).items():
        foods[name] = FoodSpec(
            name=name,
            shape=table["shape"],
            size=table["size"],
            deformability=table["deformability"],
            geom=table["geom"],
            half_extents_m=tuple(float(v) for v in table["half_extents_m"]),
            mass_kg=float(table["mass_kg"]),
            retention_N=float(table["retention_N"]),
            skewer_depth_m=float(table["skewer_depth_m"]),
            friction=float(table["friction"]),
            break_force_N=float(table["break_force_N"]),
            rgba=tuple(float(v) for v in table["rgba"]),
        )
    return foods


def apply_food_to_spec(spec: mujoco.MjSpec, food: FoodSpec) -> None:
    """Shape the scene's food geom as `food`."""
    geom = spec.geom("food_geom")
    hx, hy, hz = food.half_extents_m
    if food.geom == "ellipsoid":
        geom.type = mujoco.mjtGeom.mjGEOM_ELLIPSOID
        geom.size = [hx, hy, hz]
    elif food.geom == "box":
        geom.type = mujoco.mjtGeom.mjGEOM_BOX
        geom.size = [hx, hy, hz]
    else:  # cylinder lying across the tines (its axis along the fork's x)
        geom.type = mujoco.mjtGeom.mjGEOM_CYLINDER
        geom.size = [hy, hx, 0.0]
        geom.quat = [np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0]
    geom.mass = food.mass_kg
    geom.friction = [food.friction, 0.005, 0.0001]
    geom.rgba = list(food.rgba)
