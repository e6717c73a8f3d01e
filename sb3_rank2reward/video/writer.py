"""Writing trajectories as H.264 videos (or GIFs), atomically."""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path

import av
import imageio.v3 as iio
import numpy as np


def write_video(path: str | os.PathLike, frames: np.ndarray, fps: float = 20.0, rotation: int = 0) -> Path:
    """
    Write ``(T, H, W, 3)`` uint8 frames to ``path`` (H.264 for .mp4/.mkv/.mov, VP9 for .webm, GIF for .gif),
    to a temporary name first, so that no half-written file is ever left at ``path``.

    :param path: the video file
    :param frames: the frames, as a player should show them
    :param fps: frames per second
    :param rotation: mp4/mov only: store the frames turned by ``-rotation`` degrees with a display matrix that
        turns them back by ``rotation`` degrees counter-clockwise (0, 90, 180 or 270), as phones record portrait
        video; for making test clips like a phone's
    """
    path = Path(path)
    frames = np.asarray(frames)
    if not (frames.ndim == 4 and frames.shape[-1] == 3 and frames.dtype == np.uint8):
        raise ValueError(f"{path}: frames must be (T, H, W, 3) uint8, got {frames.shape} {frames.dtype}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        suffix = path.suffix.lower()
        if rotation % 360:
            if rotation % 90 or suffix not in (".mp4", ".mov"):
                raise ValueError(f"{path}: a rotation of {rotation} degrees needs a multiple of 90 and an mp4/mov file")
            _write_rotated(tmp, frames, fps, rotation % 360)
        elif suffix == ".gif":
            iio.imwrite(tmp, frames, duration=1000.0 / fps, loop=0)
        else:
            codec = {".webm": "libvpx-vp9", ".avi": "mpeg4"}.get(suffix, "libx264")
            iio.imwrite(tmp, frames, plugin="pyav", codec=codec, fps=fps)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _write_rotated(path: Path, frames: np.ndarray, fps: float, rotation: int) -> None:
    stored = np.rot90(frames, -(rotation // 90), axes=(1, 2))
    with av.open(str(path), "w", format=path.suffix.lower().lstrip(".")) as container:
        stream = container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1001),
                                      options={"preset": "veryfast"})
        stream.width, stream.height, stream.pix_fmt = stored.shape[2], stored.shape[1], "yuv420p"
        stream.set_display_rotation(rotation)
        for frame in stored:
            for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
