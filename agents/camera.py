"""Headless RGB images of a fixed MuJoCo camera: the sensor of a visuomotor policy.

``CameraRenderer`` owns one OpenGL context (EGL, else OSMesa; see
``agents.rendering``) and one ``MjvScene``, created once and reused for every
frame: a 64×64 frame is a scene update, one draw and one pixel read-back.
It is used instead of ``mujoco.Renderer`` (which re-copies the scene flags and
allocates a flipped copy per frame) and of dm_control's ``Physics.render``
(slower still; see ``benchmarks/bench_rendering.py``), and because it can write a
frame straight into a channels-first batch buffer with one copy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np

from agents.rendering import gl_context_class, rendering_error
from gps.checks import not_empty, require
from gps.config import Config


#: The camera a config names unless told otherwise: the Panda scene's fixed ``workspace`` camera.
DEFAULT_CAMERA = "workspace"


@dataclass(frozen=True)
class CameraConfig(Config):
    """Images a policy sees.

    Args:
        height: image height, pixels.
        width: image width, pixels.
        camera: name of a camera of the MuJoCo model (the Panda scene has ``workspace``).
    """

    height: int = 64
    width: int = 64
    camera: str = DEFAULT_CAMERA

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("height", "width"):
            value = getattr(self, name)
            require(1 <= value <= 4096, f"CameraConfig.{name} must be an int in [1, 4096] pixels, got {value!r}")
        not_empty("CameraConfig.camera", self.camera)

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """Channels-first shape of one image, (3, H, W)."""
        return (3, self.height, self.width)


def camera_id(model: mujoco.MjModel, camera: str) -> int:
    """The id of the named camera; ValueError naming it and listing the model's cameras."""
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if cam < 0:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
        raise ValueError(f"camera {camera!r} is not in the model; its cameras are {names}")
    return cam


def project_to_pixels(model: mujoco.MjModel, data: mujoco.MjData, camera: str, points: np.ndarray,
                      height: int, width: int) -> np.ndarray:
    """Pixel coordinates of world points in an image of a fixed camera (pinhole, as MuJoCo renders it).

    Args:
        points: world positions, metres, (..., 3).
        height, width: the image size, pixels.
    Returns:
        (..., 2): (column, row) in pixels, origin at the top-left corner of the
        top-left pixel, rows growing downwards; points behind the camera give NaN.
        Uses ``data.cam_xpos``/``cam_xmat``: run ``mj_kinematics`` and ``mj_camlight`` first.
    """
    cam = camera_id(model, camera)
    position, rotation = data.cam_xpos[cam], data.cam_xmat[cam].reshape(3, 3)
    local = (np.asarray(points, dtype=np.float64) - position) @ rotation  # camera frame: x right, y up, looks along -z
    depth = -local[..., 2]
    focal = 0.5 * height / np.tan(np.radians(model.cam_fovy[cam]) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        column = 0.5 * width + focal * local[..., 0] / depth
        row = 0.5 * height - focal * local[..., 1] / depth
    pixels = np.stack([column, row], axis=-1)
    pixels[depth <= 0] = np.nan
    return pixels


class CameraRenderer:
    """Renders one fixed camera of a model into uint8 RGB images, reusing one GL context.

    Only the geometry groups MuJoCo shows by default are drawn; shadows,
    reflections and fog are switched off for speed.

    Args:
        model: the MuJoCo model (kept by reference: geometry and colours are read at each frame).
        config: image size and camera name.
    Raises:
        ValueError: the camera is not in the model (the message lists its cameras),
            or the image is larger than the model's offscreen buffer.
        agents.rendering.RenderingUnavailableError: no OpenGL backend works;
            names the system packages to install.
    """

    def __init__(self, model: mujoco.MjModel, config: CameraConfig = CameraConfig(), extra_geoms: int = 0) -> None:
        self.config = config
        self.height, self.width = config.height, config.width
        self._model = model
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = camera_id(model, config.camera)
        buffer = (model.vis.global_.offwidth, model.vis.global_.offheight)
        if self.width > buffer[0] or self.height > buffer[1]:
            raise ValueError(
                f"image {self.width}×{self.height} exceeds the model's offscreen buffer {buffer[0]}×{buffer[1]} "
                "(raise visual/global offwidth/offheight)"
            )
        self._gl_context = None
        self._context = None
        try:
            self._gl_context = gl_context_class()(self.width, self.height)
            self._gl_context.make_current()
            self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        except Exception as error:  # the GL stack raises many types (ImportError, RuntimeError, OSError, GLError)
            self.close()
            raise rendering_error(error) from error
        self._scene = mujoco.MjvScene(model, maxgeom=max(100, 2 * model.ngeom + 2 * model.nsite) + int(extra_geoms))
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_FOG):
            self._scene.flags[flag] = 0
        self._option = mujoco.MjvOption()
        self._viewport = mujoco.MjrRect(0, 0, self.width, self.height)
        self._bottom_up = np.empty((self.height, self.width, 3), dtype=np.uint8)  # OpenGL's row order

    def render(self, data: mujoco.MjData, out: np.ndarray | None = None,
               decorate: Callable[[mujoco.MjvScene], None] | None = None) -> np.ndarray:
        """The camera image of ``data``'s current kinematics (``xpos``/``xmat``; run ``mj_kinematics`` first).

        Camera and light poses are refreshed here (``mj_camlight``, a few µs),
        since ``mj_kinematics`` alone leaves them stale.

        Args:
            out: optional destination, uint8, (H, W, 3) or channels-first (3, H, W),
                e.g. a slice of a batch buffer; written with one copy.
            decorate: adds drawing-only geoms to the scene before it is drawn (a video's floor grid,
                a success radius): the model, and so the physics and every policy image, stay as
                they are.
        Returns:
            ``out``, or a new uint8 (H, W, 3) array; rows top to bottom.
        """
        if self._context is None:
            raise RuntimeError("CameraRenderer.render called after close()")
        mujoco.mj_camlight(self._model, data)
        self._gl_context.make_current()  # another renderer's context may be current
        mujoco.mjv_updateScene(self._model, data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        if decorate is not None:
            decorate(self._scene)
        mujoco.mjr_render(self._viewport, self._scene, self._context)
        mujoco.mjr_readPixels(self._bottom_up, None, self._viewport, self._context)
        image = self._bottom_up[::-1]
        if out is None:
            return image.copy()
        if out.shape == (3, self.height, self.width):
            image = image.transpose(2, 0, 1)
        elif out.shape != (self.height, self.width, 3):
            raise ValueError(f"out must be ({self.height}, {self.width}, 3) or (3, {self.height}, {self.width}), "
                             f"got {out.shape}")
        np.copyto(out, image)
        return out

    def close(self) -> None:
        """Free the GL resources; safe to call twice."""
        if self._context is not None:
            self._gl_context.make_current()
            self._context.free()
        self._context = None
        if self._gl_context is not None:
            self._gl_context.free()
        self._gl_context = None

    def __enter__(self) -> "CameraRenderer":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # the GL library may already be unloaded at interpreter exit
            pass
