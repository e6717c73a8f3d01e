"""Writing trajectories as H.264 videos (or GIFs), atomically."""

from __future__ import annotations

import os
from pathlib import Path

import imageio.v3 as iio
import numpy as np


def write_video(path: str | os.PathLike, frames: np.ndarray, fps: float = 20.0) -> Path:
    """
    Write ``(T, H, W, 3)`` uint8 frames to ``path`` (H.264 for .mp4/.mkv/.mov, VP9 for .webm, GIF for .gif),
    to a temporary name first, so that no half-written file is ever left at ``path``.

    :param path: the video file
    :param frames: the frames
    :param fps: frames per second
    """
    path = Path(path)
    frames = np.asarray(frames)
    assert frames.ndim == 4 and frames.shape[-1] == 3 and frames.dtype == np.uint8, (
        f"frames must be (T, H, W, 3) uint8, got {frames.shape} {frames.dtype}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        suffix = path.suffix.lower()
        if suffix == ".gif":
            iio.imwrite(tmp, frames, duration=1000.0 / fps, loop=0)
        else:
            codec = {".webm": "libvpx-vp9", ".avi": "mpeg4"}.get(suffix, "libx264")
            iio.imwrite(tmp, frames, plugin="pyav", codec=codec, fps=fps)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
