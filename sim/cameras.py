"""The robot's two RealSense cameras as MuJoCo cameras: colour and metric depth rendered offscreen,
with a stereo depth-noise model.

- `D405`: the fixed external RealSense D405 (`scan_cam` in scene.xml) that scans the food on the
  tines. Datasheet: depth 1280 x 720 at 87 x 58 deg, baseline 18 mm, ideal range 7-50 cm, depth
  RMS error < 2 % at 50 cm, default depth unit 0.1 mm. Rendered at its native 1280 x 720.
- `D435`: the RealSense D435 on the wrist mount (`wrist_cam`) that finds the face. Datasheet: colour
  1920 x 1080 at 69 x 42 deg; depth 87 x 58 deg, baseline 50 mm, depth RMS error < 2 % at 2 m,
  depth unit 1 mm. Rendered at 848 x 480 (one of its native colour modes) with the colour FOV; the
  depth image is "aligned to colour" (librealsense's rs2::align), i.e. rendered from the colour
  camera.

MuJoCo renders square pixels from the camera's vertical field of view (`fovy`), so the horizontal
FOV follows from the aspect ratio: 88.9 deg for the D405 at 16:9 (datasheet 87) and 68.3 deg for
the D435 at 848 x 480 (datasheet 69). Intrinsics `K` use OpenCV's convention (pixel centres at
integers, principal point at ((W-1)/2, (H-1)/2)); poses are of the optical frame (x right, y down,
z forward, like RealSense's `*_optical_frame`), not of MuJoCo's camera frame (y up, looking along -z).

Depth images hold z-depth along the optical axis in metres, 0 where the camera has no data (the
RealSense convention): outside the device's range or where nothing was hit.

Rendering needs an OpenGL context: set MUJOCO_GL=egl (or osmesa) before Python imports mujoco on a
machine without a display. Without one, `CameraRig.capture` raises a RuntimeError that says so.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

# The optical frame in MuJoCo's camera frame: x right (same), y down (MuJoCo: up), z forward
# (MuJoCo looks along its -z).
R_MJCAM_OPTICAL = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class StereoDepthNoise:
    """Active-stereo depth error (Intel, "Depth camera D400 series: tuning for best performance"):
    RMS error = z^2 * subpixel / (focal_px * baseline), i.e. it grows with the square of distance.

    With subpixel 0.1 px (Intel quotes 0.05-0.1 for well-textured scenes) the D405 gives 0.04 mm
    at 7 cm, 0.08 mm at 10 cm and 2.1 mm (0.4 %) at 50 cm, inside its datasheet's < 2 % at 50 cm.
    """

    baseline_m: float
    focal_px: float  # focal length of the depth stream (px) at its own resolution
    subpixel_rms_px: float
    depth_unit_m: float  # the depth stream's quantisation step
    min_z_m: float  # closer than this: no data
    max_z_m: float  # farther than this: no data

    def rms_m(self, z_m: np.ndarray | float) -> np.ndarray | float:
        return np.square(z_m) * self.subpixel_rms_px / (self.focal_px * self.baseline_m)

    def apply(self, depth_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy, quantised depth (H, W) float32; 0 outside [min_z, max_z]."""
        z = np.asarray(depth_m, dtype=np.float64)
        valid = (z >= self.min_z_m) & (z <= self.max_z_m)
        zv = z[valid]  # noise is drawn for the pixels in range only, in row-major order
        noisy = zv + rng.standard_normal(zv.shape) * self.rms_m(zv)
        out = np.zeros(z.shape, np.float32)
        out[valid] = np.round(noisy / self.depth_unit_m) * self.depth_unit_m
        return out


@dataclass(frozen=True)
class CameraDevice:
    """One RealSense as bitelab renders it."""

    name: str
    mujoco_camera: str  # the camera in scene.xml
    datasheet_width_px: int
    datasheet_height_px: int
    datasheet_hfov_deg: float
    datasheet_vfov_deg: float
    width_px: int  # rendered
    height_px: int
    depth_noise: StereoDepthNoise


def _focal_px(width_px: int, hfov_deg: float) -> float:
    return 0.5 * width_px / math.tan(math.radians(hfov_deg) / 2)


D405 = CameraDevice(
    name="d405", mujoco_camera="scan_cam",
    datasheet_width_px=1280, datasheet_height_px=720, datasheet_hfov_deg=87.0, datasheet_vfov_deg=58.0,
    width_px=1280, height_px=720,
    depth_noise=StereoDepthNoise(baseline_m=0.018, focal_px=_focal_px(1280, 87.0), subpixel_rms_px=0.1,
                                 depth_unit_m=0.0001, min_z_m=0.07, max_z_m=0.5),
)
D435 = CameraDevice(
    name="d435", mujoco_camera="wrist_cam",
    datasheet_width_px=1920, datasheet_height_px=1080, datasheet_hfov_deg=69.0, datasheet_vfov_deg=42.0,
    width_px=848, height_px=480,
    # Depth stream 848 x 480 (Intel's recommended D435 mode): min-Z scales with resolution from
    # ~28 cm at 1280 x 720 to ~19 cm.
    depth_noise=StereoDepthNoise(baseline_m=0.050, focal_px=_focal_px(848, 87.0), subpixel_rms_px=0.1,
                                 depth_unit_m=0.001, min_z_m=0.19, max_z_m=10.0),
)
DEVICES = {d.name: d for d in (D405, D435)}


class CameraFrame(NamedTuple):
    """One exposure of a camera (ground truth of its pose and intrinsics alongside)."""

    device: str
    rgb: np.ndarray  # (H, W, 3) uint8
    depth_m: np.ndarray  # (H, W) float32, z-depth in m, 0 = no data
    K: np.ndarray  # (3, 3) intrinsics of the rendered images
    T_world_optical: np.ndarray  # (4, 4) the optical frame in the world (truth)


def intrinsics_from_fovy(fovy_deg: float, width_px: int, height_px: int) -> np.ndarray:
    """K (3, 3) of a square-pixel pinhole camera with vertical field of view `fovy_deg`."""
    f = 0.5 * height_px / math.tan(math.radians(fovy_deg) / 2)
    return np.array([[f, 0.0, (width_px - 1) / 2], [0.0, f, (height_px - 1) / 2], [0.0, 0.0, 1.0]])


def camera_intrinsics(model: mujoco.MjModel, device: CameraDevice) -> np.ndarray:
    """K (3, 3) of `device`'s MuJoCo camera at the device's rendered resolution."""
    cam = model.camera(device.mujoco_camera)
    if np.any(model.cam_sensorsize[cam.id] > 0):
        raise ValueError(f"camera {device.mujoco_camera!r} uses sensorsize/focal; bitelab expects fovy only")
    return intrinsics_from_fovy(float(model.cam_fovy[cam.id]), device.width_px, device.height_px)


def T_world_optical(model: mujoco.MjModel, data: mujoco.MjData, device: CameraDevice) -> np.ndarray:
    """Pose (4, 4) of `device`'s optical frame in the world, from the simulation (after mj_kinematics)."""
    cam = model.camera(device.mujoco_camera).id
    T = np.eye(4)
    T[:3, :3] = data.cam_xmat[cam].reshape(3, 3) @ R_MJCAM_OPTICAL
    T[:3, 3] = data.cam_xpos[cam]
    return T


def T_body_optical(model: mujoco.MjModel, device: CameraDevice) -> tuple[str, np.ndarray]:
    """(parent body name, pose (4, 4) of the optical frame in that body) from the model."""
    cam = model.camera(device.mujoco_camera)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, model.cam_quat[cam.id])
    T = np.eye(4)
    T[:3, :3] = R.reshape(3, 3) @ R_MJCAM_OPTICAL
    T[:3, 3] = model.cam_pos[cam.id]
    return model.body(model.cam_bodyid[cam.id]).name, T


def gl_error(cause: BaseException) -> RuntimeError:
    """The error to raise when no OpenGL context can be made."""
    value = os.environ.get("MUJOCO_GL")
    shown = f"MUJOCO_GL={value!r}" if value is not None else "MUJOCO_GL is not set (mujoco tried glfw, which needs a display)"
    return RuntimeError(
        f"bitelab's cameras render offscreen and could not create an OpenGL context ({shown}): "
        f"{type(cause).__name__}: {cause}. On a machine without a display, set MUJOCO_GL=egl (GPU or "
        "Mesa EGL) or MUJOCO_GL=osmesa (software) in the environment before Python starts (the Makefile "
        "exports MUJOCO_GL=egl), or run the study with perception='ground_truth'."
    )


# What an MjrContext takes from its model when it is made, apart from the assets: the visual
# settings (offscreen size, tessellation, fog, shadow clip, line width) and the extent scaling them.
_CONTEXT_VISUAL = ("global_", "quality", "map", "rgba", "headlight", "scale")
_CONTEXT_ASSETS = ("mesh_vert", "mesh_normal", "mesh_face", "mesh_texcoord", "mesh_vertadr", "mesh_faceadr",
                   "tex_data", "tex_height", "tex_width", "tex_type", "hfield_data", "hfield_size", "skin_vert")


def context_key(model: mujoco.MjModel) -> str:
    """A digest of what MuJoCo's render context keeps of `model`: models with the same key draw the
    same pixels through one context. The foods' scenes differ only in the food geom, a primitive
    the scene describes anew every frame, so they share a key."""
    h = hashlib.sha256(np.float64(model.stat.extent).tobytes())
    h.update(np.array([model.nmesh, model.ntex, model.nhfield, model.nskin, model.nflex]).tobytes())  # what MjvScene sizes by
    for group in _CONTEXT_VISUAL:
        settings = getattr(model.vis, group)
        for name in sorted(n for n in dir(settings) if not n.startswith("_")):
            h.update(name.encode() + np.asarray(getattr(settings, name)).tobytes())
    for name in _CONTEXT_ASSETS:
        h.update(name.encode() + np.ascontiguousarray(getattr(model, name, np.zeros(0))).tobytes())
    kept = np.isin(model.geom_type, (mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_MESH, mujoco.mjtGeom.mjGEOM_HFIELD))
    for array in (model.geom_type[kept], model.geom_size[kept], model.geom_dataid[kept]):
        h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()


class _SceneRenderer(mujoco.Renderer):
    """mujoco.Renderer that draws any model with its context's key (`context_key`): MuJoCo's
    renderer describes the scene and converts depth with the model it was made for, and making its
    context is what costs (~0.25 s under software rendering, against ~25 ms to draw a frame)."""

    def draw_model(self, model: mujoco.MjModel) -> None:
        self._model = model


# Renderers of this process, one per device and context key, shared by the rigs of all models with that key.
_RENDERERS: dict[tuple[str, str], _SceneRenderer] = {}


class CameraRig:
    """Offscreen renderers for the devices of one model, made on first use, closed by `close()`.
    Rigs of models with the same `context_key` (every food's scene) share their renderers.

    Renders without MuJoCo's shadows and reflections (a depth camera sees geometry, and they cost
    most of the software-rendering time) and without sites.
    """

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.key = context_key(model)
        self._option = mujoco.MjvOption()
        self._option.sitegroup[:] = 0

    def __enter__(self) -> "CameraRig":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close the renderers of this rig's key (the next capture of any rig with the key makes them anew)."""
        for slot in [slot for slot in _RENDERERS if slot[1] == self.key]:
            _RENDERERS.pop(slot).close()

    def _renderer(self, device: CameraDevice) -> _SceneRenderer:
        r = _RENDERERS.get((device.name, self.key))
        if r is None:
            r = _RENDERERS[(device.name, self.key)] = self._new_renderer(device)
        r.draw_model(self.model)
        return r

    def _new_renderer(self, device: CameraDevice) -> _SceneRenderer:
        vis = self.model.vis.global_
        # Visual-only: make MuJoCo's offscreen buffer big enough for the device (scene.xml should
        # already ask for 1280 x 720).
        vis.offwidth = max(int(vis.offwidth), device.width_px)
        vis.offheight = max(int(vis.offheight), device.height_px)
        try:
            # The smallest font atlas: bitelab draws no text, and the default one is most of the
            # context's set-up time under software rendering.
            r = _SceneRenderer(self.model, device.height_px, device.width_px, font_scale=mujoco.mjtFontScale.mjFONTSCALE_50)
        except Exception as e:  # FatalError, AttributeError, RuntimeError: whatever the GL backend raises
            raise gl_error(e) from e
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
            r.scene.flags[flag] = False
        return r

    def capture(self, device: CameraDevice, data: mujoco.MjData, rng: np.random.Generator | None,
                *, rgb: bool = True) -> CameraFrame:
        """Render `device` at the current state of `data`; depth noise from `rng` (None: exact depth)."""
        r = self._renderer(device)
        image = np.zeros((device.height_px, device.width_px, 3), np.uint8)
        if rgb:
            r.disable_depth_rendering()
            r.update_scene(data, device.mujoco_camera, scene_option=self._option)
            image = r.render()
        r.enable_depth_rendering()
        r.update_scene(data, device.mujoco_camera, scene_option=self._option)
        depth = r.render()
        r.disable_depth_rendering()
        noise = device.depth_noise
        if rng is None:
            valid = (depth >= noise.min_z_m) & (depth <= noise.max_z_m)
            depth = np.where(valid, depth, 0.0).astype(np.float32)
        else:
            depth = noise.apply(depth, rng)
        return CameraFrame(device.name, image, depth, camera_intrinsics(self.model, device),
                           T_world_optical(self.model, data, device))
