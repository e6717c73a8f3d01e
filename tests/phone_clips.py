"""Phone-style test frames: upright portrait frames with a marked top and still ends."""

from __future__ import annotations

import numpy as np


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
