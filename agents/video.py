"""Videos of rollouts: frames written as a GIF or MP4 atomically, captions drawn on them, a grid of
episodes, and a poster PNG of each episode's last frame."""

from __future__ import annotations

import os
from dataclasses import dataclass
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


VIDEO_LAYOUTS = ("sequence", "grid")
#: Seconds the last frame of an episode is held, with its outcome, before the next one starts.
OUTCOME_HOLD_SECONDS = 1.0


@dataclass(frozen=True)
class Caption:
    """What the overlay of one episode says: ``title`` on every frame (with the step), ``outcome`` on its
    last frame, in green for a success and red otherwise."""

    title: str
    outcome: str
    success: bool


def captioned(frames: np.ndarray, caption: Caption, hold: int) -> np.ndarray:
    """The episode's frames (F, H, W, 3) with the caption drawn on, the last one repeated ``hold`` times
    more: (F + hold, H, W, 3) uint8."""
    from PIL import Image, ImageDraw, ImageFont

    count, height, width = frames.shape[:3]
    size = max(9, height // 20)
    font = ImageFont.load_default(size=size)
    out = np.empty((count + hold, height, width, 3), dtype=np.uint8)
    for f in range(count + hold):
        step = min(f, count - 1)
        image = Image.fromarray(frames[step])
        draw = ImageDraw.Draw(image)
        text = f"{caption.title}   step {step + 1}/{count}"
        draw.rectangle((0, 0, width, size + 6), fill=(20, 20, 20))
        draw.text((4, 2), text, fill=(240, 240, 240), font=font)
        if f >= count - 1:  # the outcome, from the episode's last frame on
            colour = (30, 150, 60) if caption.success else (190, 40, 40)
            draw.rectangle((0, height - size - 8, width, height), fill=colour)
            draw.text((4, height - size - 5), caption.outcome, fill=(255, 255, 255), font=font)
        out[f] = np.asarray(image)
    return out


def grid(clips: list[np.ndarray]) -> np.ndarray:
    """Clips (F_i, H, W, 3) side by side in a near-square grid, each holding its last frame until the
    longest ends: (max F_i, rows · H, columns · W, 3), empty cells black."""
    count = len(clips)
    columns = int(np.ceil(np.sqrt(count)))
    rows = int(np.ceil(count / columns))
    frames, height, width = max(c.shape[0] for c in clips), clips[0].shape[1], clips[0].shape[2]
    out = np.zeros((frames, rows * height, columns * width, 3), dtype=np.uint8)
    for i, clip in enumerate(clips):
        r, c = divmod(i, columns)
        held = np.concatenate([clip, np.repeat(clip[-1:], frames - clip.shape[0], axis=0)])
        out[:, r * height:(r + 1) * height, c * width:(c + 1) * width] = held
    return out


def poster_paths(path: Path, count: int) -> list[Path]:
    """Where :func:`write_clips` puts the last frame of each of ``count`` episodes:
    ``<stem>_episode<NN>.png`` beside the video."""
    path = Path(path)
    return [path.with_name(f"{path.stem}_episode{i:02d}.png") for i in range(count)]


def write_clips(clips: list[np.ndarray], path: Path, fps: float, captions: list[Caption] | None = None,
                layout: str = "sequence") -> Path:
    """Write episodes' frames (each (F, H, W, 3) uint8) as one video at ``fps``: one after another
    (``layout="sequence"``) or side by side (``"grid"``), each captioned (``captions``, one per
    clip, its outcome held for :data:`OUTCOME_HOLD_SECONDS`); each clip's last frame also goes to a
    PNG (:func:`poster_paths`)."""
    from PIL import Image

    if layout not in VIDEO_LAYOUTS:
        raise ValueError(f"video layout must be one of {', '.join(VIDEO_LAYOUTS)}, got {layout!r}")
    if captions is not None:
        if len(captions) != len(clips):
            raise ValueError(f"{len(captions)} captions for {len(clips)} rollouts")
        hold = int(round(OUTCOME_HOLD_SECONDS * fps))
        clips = [captioned(clip, caption, hold) for clip, caption in zip(clips, captions)]
    frames = np.concatenate(clips) if layout == "sequence" else grid(clips)
    written = write_video(frames, Path(path), fps=fps)
    for clip, poster in zip(clips, poster_paths(path, len(clips))):
        Image.fromarray(clip[-1]).save(poster)
    return written
