"""Phone-style test clips: H.264 with a display matrix (stored sideways, shown upright) and idle ends."""

from __future__ import annotations

from pathlib import Path

import av
import numpy as np


def write_rotated_clip(path: Path, upright: np.ndarray, rotation: int = 90, fps: float = 30) -> Path:
    """
    Write frames that a player shows as ``upright``: stored turned by ``-rotation`` degrees, with a display
    matrix that turns them back by ``rotation`` degrees counter-clockwise, as phones record portrait video.

    :param path: the mp4 file
    :param upright: ``(T, H, W, 3)`` uint8 frames as they should be seen
    :param rotation: the display matrix's counter-clockwise rotation, in degrees (0, 90, 180, 270)
    :param fps: frames per second
    """
    k = rotation // 90
    stored = np.rot90(upright, -k, axes=(1, 2))
    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=fps, options={"preset": "ultrafast"})
        stream.width, stream.height, stream.pix_fmt = stored.shape[2], stored.shape[1], "yuv420p"
        if rotation:
            stream.set_display_rotation(rotation)
        for frame in stored:
            for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path


def portrait_task(length: int, width: int = 54, height: int = 96, idle_start: int = 0, idle_end: int = 0,
                  offset: int = 0) -> np.ndarray:
    """
    Upright portrait frames: a red band at the top (so that "up" can be checked) and a bright block moving
    down, still for ``idle_start`` frames before it moves and ``idle_end`` frames after.

    :param length: frames in all
    :param width: frame width, in pixels
    :param height: frame height, in pixels
    :param idle_start: frames at the start before anything moves
    :param idle_end: frames at the end after the motion stops
    :param offset: shifts the block sideways, to make videos differ
    """
    frames = np.full((length, height, width, 3), 70, np.uint8)
    frames[:, : height // 10] = (200, 40, 40)
    moving = length - idle_start - idle_end
    block = height // 6
    for t in range(length):
        progress = min(max(t - idle_start, 0), moving - 1) / max(moving - 1, 1)
        y = int(height // 8 + progress * (height - height // 8 - block - 1))
        x = (width // 4 + offset) % (width - block)
        frames[t, y : y + block, x : x + block] = 230
    return frames
