"""Writes rendered frames as a GIF or MP4 video, atomically."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

SUPPORTED_EXTENSIONS = (".gif", ".mp4")


def write_video(frames: np.ndarray, path: Path, fps: float) -> Path:
    """Write frames to ``path`` as a ``.gif`` (Pillow) or ``.mp4`` (H.264 via imageio-ffmpeg).

    The file appears complete or not at all: it is written to a temporary file
    in the same folder, fsynced and renamed over ``path``.

    Args:
        frames: RGB frames, uint8 (F, H, W, 3), rows top to bottom.
        path: destination; its extension picks the format.
        fps: frames per second (> 0). MP4 pads an odd height or width by one
            pixel (H.264 in yuv420p needs even sizes). GIF stores frame durations in 1/100 s, so
            its rate is rounded to that; Pillow also merges identical consecutive
            frames of a GIF into one longer frame.
    Returns:
        the path written.
    Raises:
        ValueError: an unsupported extension (the message names the supported
            ones), bad frames or fps, or ``.mp4`` without a working imageio-ffmpeg.
    """
    path = Path(path)
    extension = path.suffix.lower()
    if extension not in SUPPORTED_EXTENSIONS:
        raise ValueError(f"write_video: unsupported extension {path.suffix!r} of {path}; "
                         f"supported: {', '.join(SUPPORTED_EXTENSIONS)}")
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.shape[0] < 1 or frames.dtype != np.uint8:
        raise ValueError(f"write_video: frames must be uint8 (F, H, W, 3) with F >= 1, got {frames.dtype} {frames.shape}")
    if not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"write_video: fps must be a positive number, got {fps!r}")

    path.parent.mkdir(parents=True, exist_ok=True)
    # The temporary file keeps the extension (ffmpeg picks the container from it), and the writer
    # creates it, so it gets the mode every other output gets (0o666 less the umask; mkstemp's is 0o600).
    temporary = path.with_name(f".{path.stem}.tmp-{os.getpid()}{extension}")
    try:
        if extension == ".gif":
            _write_gif(frames, temporary, fps)
        else:
            _write_mp4(frames, temporary, fps)
        with open(temporary, "rb+") as written:
            os.fsync(written.fileno())
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)
    return path


def _write_gif(frames: np.ndarray, path: Path, fps: float) -> None:
    import imageio.v3 as iio

    iio.imwrite(path, frames, extension=".gif", duration=1000.0 / fps, loop=0)


def _write_mp4(frames: np.ndarray, path: Path, fps: float) -> None:
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (the plugin ships its own ffmpeg binary)
    except ImportError as error:
        raise ValueError(f"write_video: .mp4 needs the imageio-ffmpeg package ({error}); "
                         "install it (pip install imageio-ffmpeg) or write a .gif") from error
    try:
        # yuv420p (playable everywhere) needs even sizes: pad an odd height or
        # width by repeating the last row/column rather than let imageio rescale.
        height, width = frames.shape[1:3]
        frames = np.pad(frames, ((0, 0), (0, height % 2), (0, width % 2), (0, 0)), mode="edge")
        imageio.mimwrite(path, frames, format="FFMPEG", fps=float(fps), codec="libx264",
                         pixelformat="yuv420p", macro_block_size=1, quality=8)
    except Exception as error:  # ffmpeg failures surface as RuntimeError, OSError, BrokenPipeError
        raise ValueError(f"write_video: writing {path.name} with imageio-ffmpeg failed ({type(error).__name__}: "
                         f"{error}); write a .gif instead, or reinstall imageio-ffmpeg") from error


def write_rollout_video(agent, batches: list, conditions: list[int], path: Path, camera: str,
                        height: int = 240, width: int = 320) -> Path:
    """Replay every rollout of ``batches`` offscreen with ``agent.render_frames`` (a
    ``agents.rollout.MujocoAgent``) and write them one after another at the control rate.

    Args:
        batches: rollouts, one ``SampleBatch`` per entry of ``conditions``.
        conditions: the condition each batch was sampled from.
        path: ``.mp4`` or ``.gif``.
        camera: a camera of the scene.
    """
    frames = [agent.render_frames(batch.X[n], condition, height=height, width=width, camera=camera)
              for batch, condition in zip(batches, conditions) for n in range(batch.N)]
    return write_video(np.concatenate(frames), Path(path), fps=1.0 / agent.dt)
