"""Writing trajectories as H.264 videos (or GIFs), atomically."""

from __future__ import annotations

import os
from collections.abc import Iterable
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


def write_video_stream(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float = 20.0,
                       preset: str = "veryfast") -> Path:
    """
    Write ``(H, W, 3)`` uint8 frames, given one at a time, as an H.264 mp4 (or mkv/mov), encoding each as it
    comes, so that a long video is never held in memory; to a temporary name first, as :func:`write_video`.

    :param path: the video file (.mp4, .mkv or .mov)
    :param frames: the frames, all of one even width and height
    :param fps: frames per second
    :param preset: x264's speed preset (``"ultrafast"`` ... ``"veryslow"``)
    :return: ``path``
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".mkv", ".mov"):
        raise ValueError(f"{path}: write_video_stream writes .mp4, .mkv or .mov files")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        n = 0
        with av.open(str(tmp), "w", format="matroska" if suffix == ".mkv" else suffix.lstrip(".")) as container:
            stream = container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1001),
                                          options={"preset": preset})
            for frame in frames:
                if not (frame.ndim == 3 and frame.shape[-1] == 3 and frame.dtype == np.uint8):
                    raise ValueError(f"{path}: frames must be (H, W, 3) uint8, got {frame.shape} {frame.dtype}")
                if n == 0:
                    stream.width, stream.height, stream.pix_fmt = frame.shape[1], frame.shape[0], "yuv420p"
                for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")):
                    container.mux(packet)
                n += 1
            if n == 0:
                raise ValueError(f"{path}: no frames to write")
            for packet in stream.encode():
                container.mux(packet)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
