"""The bodies' shapes, for viewers that do not read MJCF: each visible geom of a body as a
primitive in the body's frame, and as points on its surface.

Pure functions of a compiled MjModel; sampling is deterministic (no random draws), so the same
scene gives the same points.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

GOLDEN_ANGLE_RAD = np.pi * (3.0 - np.sqrt(5.0))
_KINDS = {mujoco.mjtGeom.mjGEOM_SPHERE: "sphere", mujoco.mjtGeom.mjGEOM_ELLIPSOID: "ellipsoid",
          mujoco.mjtGeom.mjGEOM_BOX: "box", mujoco.mjtGeom.mjGEOM_CAPSULE: "capsule",
          mujoco.mjtGeom.mjGEOM_CYLINDER: "cylinder", mujoco.mjtGeom.mjGEOM_MESH: "mesh"}  # planes left out


class GeomShape(NamedTuple):
    """One geom: MuJoCo's `size` (half sizes; radius and half length for capsules and cylinders,
    along the geom's z), its pose in its body's frame and its colour."""

    body: str
    name: str
    kind: str  # sphere, ellipsoid, box, capsule, cylinder or mesh
    size: np.ndarray  # (3,)
    p_body_m: np.ndarray  # (3,) the geom's centre in the body frame
    quat_body_wxyz: np.ndarray  # (4,)
    rgba: np.ndarray  # (4,) in 0..1
    mesh_vertices_m: np.ndarray | None = None  # (V, 3) in the geom frame, meshes only


def geom_rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    """A geom's colour: its material's if it has one (MuJoCo draws that), else its own."""
    mat = model.geom_matid[g]
    return np.array(model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g], dtype=float)


def geom_shapes(model: mujoco.MjModel, bodies: tuple[str, ...]) -> list[GeomShape]:
    """The visible (alpha > 0) geoms of `bodies`, in their order in the model."""
    ids = {model.body(name).id: name for name in bodies}
    out = []
    for g in range(model.ngeom):
        body, kind = ids.get(int(model.geom_bodyid[g])), _KINDS.get(int(model.geom_type[g]))
        rgba = geom_rgba(model, g)
        if body is None or kind is None or rgba[3] <= 0:
            continue
        vertices = None
        if kind == "mesh":
            mesh = model.geom_dataid[g]
            vertices = np.array(model.mesh_vert[model.mesh_vertadr[mesh]:model.mesh_vertadr[mesh] + model.mesh_vertnum[mesh]])
        out.append(GeomShape(body, model.geom(g).name, kind, np.array(model.geom_size[g]), np.array(model.geom_pos[g]),
                             np.array(model.geom_quat[g]), rgba, vertices))
    return out


def _sphere_directions(n: int) -> np.ndarray:
    """n nearly even unit vectors (a Fibonacci lattice)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    r = np.sqrt(1.0 - z * z)
    phi = GOLDEN_ANGLE_RAD * k
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


MIN_POINTS_PER_GEOM = 24  # a box's 8 corners and its edges' midpoints, about: a tine still reads as a shape


def _count(area_m2: float, spacing_m: float, max_points: int) -> int:
    return int(np.clip(area_m2 / spacing_m**2, MIN_POINTS_PER_GEOM, max_points))


def _box_points(half: np.ndarray, spacing_m: float, max_points: int) -> np.ndarray:
    area = 8 * (half[0] * half[1] + half[1] * half[2] + half[0] * half[2])
    per_face = max(2, int(np.sqrt(_count(area, spacing_m, max_points) / 6)))
    u = np.linspace(-1.0, 1.0, per_face)
    a, b = (m.ravel() for m in np.meshgrid(u, u))
    faces = []
    for axis in range(3):
        i, j = [k for k in range(3) if k != axis]
        for sign in (-1.0, 1.0):
            p = np.zeros((len(a), 3))
            p[:, axis], p[:, i], p[:, j] = sign, a, b
            faces.append(p)
    return np.concatenate(faces) * half


def _round_points(radius: float, half_length: float, spacing_m: float, max_points: int, capped: bool) -> np.ndarray:
    """A cylinder (flat caps) or a capsule (half spheres) along z."""
    side_area, end_area = 4 * np.pi * radius * half_length, (4 if not capped else 2) * np.pi * radius**2
    n = _count(side_area + end_area, spacing_m, max_points)
    n_side = int(n * side_area / (side_area + end_area))
    rings = max(2, int(np.sqrt(n_side * half_length / (np.pi * radius))))
    per_ring = max(6, n_side // rings)
    phi = np.arange(per_ring) * 2 * np.pi / per_ring
    z = np.linspace(-half_length, half_length, rings)
    side = np.stack([np.tile(radius * np.cos(phi), rings), np.tile(radius * np.sin(phi), rings), np.repeat(z, per_ring)], 1)
    ends = _sphere_directions(max(12, n - len(side)))
    if capped:  # discs: the sphere's directions flattened onto the caps
        ends = np.stack([radius * ends[:, 0], radius * ends[:, 1], np.sign(ends[:, 2]) * half_length], axis=1)
    else:
        ends = radius * ends + np.outer(np.sign(ends[:, 2]), [0.0, 0.0, half_length])
    return np.concatenate([side, ends])


def surface_points_body_m(shape: GeomShape, spacing_m: float = 0.012, max_points: int = 300) -> np.ndarray:
    """(N, 3) points on a geom's surface in its body's frame, about `spacing_m` apart
    (at least MIN_POINTS_PER_GEOM, at most `max_points`; a mesh: its vertices, thinned to at most
    `max_points`). The defaults are a viewer's choice: 1.2 cm, a third of a Panda link's radius,
    and 300 points for a link keep the 15 bodies near 5,000 points, ~30 kB a trial compressed."""
    s = shape.size
    if shape.kind == "mesh":
        v = shape.mesh_vertices_m
        local = v[:: max(1, int(np.ceil(len(v) / max_points)))]
    elif shape.kind in ("sphere", "ellipsoid"):
        half = np.repeat(s[0], 3) if shape.kind == "sphere" else s
        # Knud Thomsen's approximation of an ellipsoid's surface (p = 1.6, within ~1 %)
        area = 4 * np.pi * ((half[0] * half[1]) ** 1.6 + (half[0] * half[2]) ** 1.6 + (half[1] * half[2]) ** 1.6) ** (1 / 1.6) / 3 ** (1 / 1.6)
        local = _sphere_directions(_count(area, spacing_m, max_points)) * half
    elif shape.kind == "box":
        local = _box_points(s, spacing_m, max_points)
    else:
        local = _round_points(s[0], s[1], spacing_m, max_points, capped=shape.kind == "cylinder")
    R = Rotation.from_quat(shape.quat_body_wxyz, scalar_first=True).as_matrix()
    return local @ R.T + shape.p_body_m
