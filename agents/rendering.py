"""Chooses MuJoCo's OpenGL backend before dm_control is imported, and explains failures."""

from __future__ import annotations

import ctypes.util
import os

GL_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6"


def select_gl_backend() -> str:
    """Set ``MUJOCO_GL`` if unset: ``egl`` when libEGL is found, else ``osmesa``, else ``disable``.

    Must run before ``dm_control`` is first imported (dm_control reads the
    variable once, at import). A value the user set is left alone.

    Returns:
        the value of ``MUJOCO_GL`` now in effect.
    """
    if not os.environ.get("MUJOCO_GL"):
        if ctypes.util.find_library("EGL"):
            os.environ["MUJOCO_GL"] = "egl"
        elif ctypes.util.find_library("OSMesa"):
            os.environ["MUJOCO_GL"] = "osmesa"
        else:
            # dm_control then imports, and rendering raises a RuntimeError we translate.
            os.environ["MUJOCO_GL"] = "disable"
    return os.environ["MUJOCO_GL"]


def gl_context_class() -> type:
    """MuJoCo's ``GLContext`` class for the ``MUJOCO_GL`` now in effect (``egl``, ``osmesa``, else GLFW).

    Chosen here rather than taken from ``mujoco.GLContext``, which ``mujoco``
    fixes when it is first imported — possibly before ``select_gl_backend`` ran.

    Raises:
        RuntimeError: ``MUJOCO_GL`` disables rendering.
        ImportError: the backend's libraries (or PyOpenGL) cannot be loaded.
    """
    backend = select_gl_backend().lower().strip()
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    elif backend in ("disable", "disabled", "off", "false", "0"):
        raise RuntimeError(f"MUJOCO_GL={backend!r} disables rendering (select_gl_backend chooses it when neither libEGL nor libOSMesa is found)")
    else:
        from mujoco.glfw import GLContext
    return GLContext


class RenderingUnavailableError(RuntimeError):
    """No OpenGL backend could render a MuJoCo camera."""


def rendering_error(cause: BaseException) -> RenderingUnavailableError:
    """A clear error for a failed render, naming the backend and the system packages to install."""
    return RenderingUnavailableError(
        f"MuJoCo rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} "
        f"({type(cause).__name__}: {cause}). Install the system packages {GL_PACKAGES} "
        "(e.g. apt-get install " + GL_PACKAGES + ") or set MUJOCO_GL=egl/osmesa before importing agents."
    )
