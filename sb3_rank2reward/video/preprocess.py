"""Frame preprocessing shared by training and the reward wrapper: subsampling, orientation, trimming, crop, resize."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from numbers import Real
from typing import Any

import cv2
import numpy as np


@dataclass(frozen=True)
class FramePreprocessing:
    """
    How raw frames become ranker inputs; saved with the ranker so that the reward wrapper does the same.

    Example:
        >>> frame = np.zeros((120, 160, 3), dtype=np.uint8)
        >>> FramePreprocessing(crop=(20, 0, 120, 120), size=(64, 64))(frame).shape
        (64, 64, 3)

    :param every: keep every n-th frame of a video (1 keeps all)
    :param fps: instead of ``every``, resample to this many frames per second (videos with timestamps only)
    :param crop: ``(x, y, width, height)`` of the region to keep, in source pixels, applied before resizing
    :param size: ``(width, height)`` to resize to, or ``None`` to keep the (cropped) size
    :param flip: turn frames upside down and mirror them (both axes), e.g. for Meta-World's corner cameras
    :param autorotate: videos only: turn frames as their display matrix says (phone videos), so that they are
        upright as a player shows them; crop coordinates are then a player's coordinates. Live camera frames are
        never rotated.
    :param trim_idle: videos only: drop the still frames at the start and the end of each video: those whose
        change to the next frame (mean absolute difference, on the preprocessed frames) is below this share
        (0 to 1, e.g. 0.1) of the video's largest change; ``None`` keeps every frame
    """

    every: int = 1
    fps: float | None = None
    crop: tuple[int, int, int, int] | None = None
    size: tuple[int, int] | None = None
    flip: bool = False
    autorotate: bool = True
    trim_idle: float | None = None

    def __post_init__(self) -> None:
        for name in ("every", "fps", "crop", "size", "trim_idle"):  # numbers, or (for crop and size) lists of them
            value = getattr(self, name)
            values = value if isinstance(value, tuple | list) else (value,)
            if value is not None and not all(isinstance(v, Real) and not isinstance(v, bool) for v in values):
                raise ValueError(f"{name} must be {'numbers' if values is value else 'a number'}, not {value!r}")
        if not (self.every >= 1):
            raise ValueError(f"every must be >= 1, got {self.every}")
        if not (self.fps is None or 0 < self.fps < math.inf):  # NaN fails too
            raise ValueError(f"fps must be a positive finite frame rate, got {self.fps}")
        if not (self.crop is None or (len(self.crop) == 4 and min(self.crop[:2]) >= 0 and min(self.crop[2:]) > 0)):
            raise ValueError(f"crop must be (x, y, width, height) in pixels, x and y at least 0, width and height "
                             f"positive, not {self.crop}")
        if not (self.size is None or (len(self.size) == 2 and min(self.size) > 0)):
            raise ValueError(f"size must be (width, height) in pixels, both positive, not {self.size}")
        if self.trim_idle is not None and not 0 < self.trim_idle < 1:
            raise ValueError(f"trim_idle must be a share between 0 and 1 of a video's largest frame-to-frame change, "
                             f"got {self.trim_idle}")

    def __call__(self, frame: np.ndarray) -> np.ndarray:
        """Crop, resize and flip one ``(H, W, 3)`` uint8 frame."""
        if self.crop is not None:
            x, y, w, h = self.crop
            if y + h > frame.shape[0] or x + w > frame.shape[1]:
                raise ValueError(f"crop {self.crop} does not fit a frame of {frame.shape[1]}x{frame.shape[0]} pixels")
            frame = frame[y : y + h, x : x + w]
        if self.size is not None and (frame.shape[1], frame.shape[0]) != tuple(self.size):
            frame = cv2.resize(frame, tuple(self.size), interpolation=cv2.INTER_AREA)
        if self.flip:
            frame = frame[::-1, ::-1]
        return np.ascontiguousarray(frame)

    def output_size(self, width: int, height: int) -> tuple[int, int]:
        """
        ``(width, height)`` of what a ``width`` x ``height`` frame becomes, in pixels.

        >>> FramePreprocessing(crop=(20, 0, 120, 100)).output_size(160, 120)
        (120, 100)
        """
        if self.size is not None:
            return (int(self.size[0]), int(self.size[1]))
        if self.crop is not None:
            return (int(self.crop[2]), int(self.crop[3]))
        return (width, height)

    def batch(self, frames: np.ndarray) -> np.ndarray:
        """Apply to a batch ``(N, H, W, 3)``."""
        return np.stack([self(f) for f in frames]) if len(frames) else frames

    def to_json(self) -> dict[str, Any]:
        """The settings as JSON data (saved in a ranker's ``config.json``)."""
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any] | None) -> FramePreprocessing:
        """Rebuild the settings from :meth:`to_json`'s data (``None``: no preprocessing)."""
        if not isinstance(data, dict | None):
            raise ValueError(f"frame preprocessing settings must be a JSON object, not {data!r}")
        if data is not None and "autorotate" not in data:
            data = {**data, "autorotate": False}  # saved before videos were turned upright: keep reading them so
        data = dict(data or {})
        for key in ("crop", "size"):
            if isinstance(data.get(key), list):
                data[key] = tuple(data[key])
        unknown = sorted(set(data) - {f.name for f in fields(cls)})
        if unknown:
            raise ValueError(f"frame preprocessing settings have unknown keys {unknown}")
        return cls(**data)
