"""Trimming the idle (still) frames at the start and the end of a video."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np


def frame_differences(frames: Sequence[np.ndarray]) -> np.ndarray:
    """Mean absolute difference of each frame to the next, in grey levels (0-255); ``T - 1`` values."""
    return np.array([np.abs(b.astype(np.int16) - a.astype(np.int16)).mean() for a, b in itertools.pairwise(frames)],
                    dtype=np.float64)


def idle_ends(frames: Sequence[np.ndarray], share: float) -> tuple[int, int]:
    """
    How many still frames a video has at its start and at its end.

    A step from one frame to the next counts as motion when its mean absolute difference is at least ``share``
    of the video's largest one. Relative to the video's own motion, so that neither the size of what moves nor
    the noise level of the camera sets the threshold. The kept part runs from the last still frame before the
    first motion to the frame after the last motion.

    :param frames: the (preprocessed) frames of one video
    :param share: the fraction (0 to 1) of the largest frame-to-frame change below which frames are still
    :return: the number of frames to drop at the start and at the end
    :raises ValueError: no two frames differ at all
    """
    differences = frame_differences(frames)
    if len(differences) == 0 or differences.max() == 0:
        raise ValueError("no two consecutive frames differ: nothing moves in this video")
    moving = np.flatnonzero(differences >= share * differences.max())
    return int(moving[0]), int(len(frames) - 2 - moving[-1])
