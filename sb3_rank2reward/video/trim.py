"""Trimming the idle (still) frames at the start and the end of a video."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np


def frame_differences(frames: Sequence[np.ndarray]) -> np.ndarray:
    """Mean absolute difference of each frame to the next, in grey levels (0-255); ``T - 1`` values."""
    return np.array([np.abs(b.astype(np.int16) - a.astype(np.int16)).mean()
                     for a, b in itertools.pairwise(frames)])


def idle_ends(frames: Sequence[np.ndarray], threshold: float) -> tuple[int, int]:
    """
    How many still frames a video has at its start and at its end.

    The kept part runs from the last still frame before the first change of at least ``threshold`` to the frame
    after the last such change.

    :param frames: the (preprocessed) frames of one video
    :param threshold: the smallest mean absolute difference between consecutive frames that counts as motion,
        in grey levels
    :return: the number of frames to drop at the start and at the end; ``(0, 0)`` if nothing ever moves
    """
    moving = np.flatnonzero(frame_differences(frames) >= threshold)
    if len(moving) == 0:
        return 0, 0
    return int(moving[0]), int(len(frames) - 2 - moving[-1])
