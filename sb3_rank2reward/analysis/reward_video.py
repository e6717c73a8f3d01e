"""Reward videos: each frame beside its reward curves, with a cursor at the current frame.

The curves are drawn once, with OpenCV, into a background image; each video frame is then that background with a
cursor line and a dot on every curve, put beside the frame (resized to the panel's height). Drawing a frame thus
costs a copy and a few OpenCV calls, not a matplotlib figure. ``eval-ranker --video`` and ``train
--video-every`` write their videos with :func:`write_reward_video`.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from sb3_rank2reward.video.writer import write_video_stream

VIDEO_FPS = 20.0
"""Frames per second of reward videos."""
VIDEO_PRESET = "ultrafast"
"""x264's speed preset of reward videos: the fastest (larger files, about 1.5 kB a frame)."""
HEIGHT = 240
"""The height of a reward video, in pixels (frames are resized to it)."""
PLOT_WIDTH = 400
"""The width of the curves' panel, in pixels."""
COLORS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75))
"""RGB colours of the curves, in order (matplotlib's first six)."""
MARK_COLOR = (200, 240, 200)
"""RGB colour of the marked steps' background (success, in ``train``'s videos)."""
CURSOR_COLOR = (60, 60, 60)
"""RGB colour of the cursor line."""
_MARGIN_LEFT, _MARGIN_RIGHT, _MARGIN_TOP, _MARGIN_BOTTOM, _GAP = 46, 10, 22, 18, 16
_FONT = cv2.FONT_HERSHEY_SIMPLEX


@dataclass(frozen=True)
class Curve:
    """
    One curve of a reward video: a value per frame.

    :param label: its name in the legend
    :param values: one value per frame (NaN: not drawn)
    :param panel: the panel it is drawn in, counted from the top (curves of a panel share its y axis)
    """

    label: str
    values: np.ndarray
    panel: int = 0


class CurvePlot:
    """
    The curves of a video, drawn once: panels stacked vertically, one y range each, frames along x.

    :param curves: the curves, each with one value per frame
    :param n_frames: the frames of the video
    :param width: the plot's width, in pixels
    :param height: the plot's height, in pixels
    :param marked: a flag per frame whose background is shaded in every panel (``None``: none)
    :param title: a line of text at the top
    """

    def __init__(self, curves: Sequence[Curve], n_frames: int, width: int = PLOT_WIDTH, height: int = HEIGHT,
                 marked: np.ndarray | None = None, title: str = "") -> None:
        if n_frames < 1:
            raise ValueError(f"a reward video needs at least one frame, not {n_frames}")
        for curve in curves:
            if len(curve.values) != n_frames:
                raise ValueError(f"curve {curve.label!r} has {len(curve.values)} values for {n_frames} frames")
        self.curves = list(curves)
        self.n_frames = n_frames
        self.width, self.height = width, height
        n_panels = 1 + max((c.panel for c in self.curves), default=0)
        inner = height - _MARGIN_TOP - _MARGIN_BOTTOM - _GAP * (n_panels - 1)
        panel_height = inner // n_panels
        if panel_height < 10:
            raise ValueError(f"{n_panels} panels do not fit in {height} pixels")
        self.x0, self.x1 = _MARGIN_LEFT, width - _MARGIN_RIGHT
        self.panels = [(_MARGIN_TOP + i * (panel_height + _GAP), _MARGIN_TOP + i * (panel_height + _GAP)
                        + panel_height) for i in range(n_panels)]
        self.ranges = [self._range([c.values for c in self.curves if c.panel == i]) for i in range(n_panels)]
        self.background = self._draw(marked, title)

    @staticmethod
    def _range(values: list[np.ndarray]) -> tuple[float, float]:
        finite = np.concatenate([np.asarray(v, float) for v in values]) if values else np.zeros(0)
        finite = finite[np.isfinite(finite)]
        if not len(finite):
            return (-1.0, 1.0)
        low, high = float(finite.min()), float(finite.max())
        pad = 0.05 * (high - low) if high > low else max(abs(low) * 0.05, 0.5)
        return (low - pad, high + pad)

    def x(self, frame: int | np.ndarray) -> np.ndarray:
        """
        The pixel column of frame ``frame`` (or of each of an array of frames).

        :param frame: a frame index, from 0
        """
        share = np.asarray(frame, float) / max(self.n_frames - 1, 1)
        return np.rint(self.x0 + share * (self.x1 - self.x0)).astype(int)

    def y(self, panel: int, value: float | np.ndarray) -> np.ndarray:
        """
        The pixel row of ``value`` in panel ``panel``.

        :param panel: the panel, from the top
        :param value: a value (or an array of them) on the panel's y axis
        """
        top, bottom = self.panels[panel]
        low, high = self.ranges[panel]
        share = (np.asarray(value, float) - low) / (high - low)
        return np.rint(bottom - share * (bottom - top)).astype(int)

    def _draw(self, marked: np.ndarray | None, title: str) -> np.ndarray:
        image = np.full((self.height, self.width, 3), 255, np.uint8)
        frames = np.arange(self.n_frames)
        xs = self.x(frames)
        half = max((self.x1 - self.x0) / max(self.n_frames - 1, 1) / 2, 0.5)
        for top, bottom in self.panels:
            if marked is not None:
                for frame in np.flatnonzero(np.asarray(marked, bool)):
                    cv2.rectangle(image, (int(xs[frame] - half), top), (int(np.ceil(xs[frame] + half)), bottom),
                                  MARK_COLOR, thickness=-1)
            cv2.rectangle(image, (self.x0 - 3, top - 3), (self.x1 + 3, bottom + 3), (160, 160, 160), 1)  # clear of data
        for i, ((top, bottom), (low, high)) in enumerate(zip(self.panels, self.ranges, strict=True)):
            digits = next((d for d in range(3, 9) if f"{low:.{d}g}" != f"{high:.{d}g}"), 9)  # two distinct labels
            cv2.putText(image, f"{high:.{digits}g}", (2, top + 8), _FONT, 0.3, (90, 90, 90), 1, cv2.LINE_AA)
            cv2.putText(image, f"{low:.{digits}g}", (2, bottom), _FONT, 0.3, (90, 90, 90), 1, cv2.LINE_AA)
            legend_x = self.x0 + 4
            for j, curve in enumerate(self.curves):
                if curve.panel != i:
                    continue
                color = COLORS[j % len(COLORS)]
                ys = self.y(i, curve.values)
                finite = np.isfinite(np.asarray(curve.values, float))
                points = np.stack([xs, ys], axis=1)[finite].astype(np.int32)
                if len(points) > 1:
                    cv2.polylines(image, [points.reshape(-1, 1, 2)], False, color, 1, cv2.LINE_AA)
                elif len(points):
                    cv2.circle(image, tuple(int(v) for v in points[0]), 1, color, -1)
                cv2.putText(image, curve.label, (legend_x, top + 10), _FONT, 0.33, color, 1, cv2.LINE_AA)
                legend_x += 8 + cv2.getTextSize(curve.label, _FONT, 0.33, 1)[0][0]
        cv2.putText(image, title, (self.x0, 13), _FONT, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(image, "frame", (self.x1 - 34, self.height - 3), _FONT, 0.3, (90, 90, 90), 1, cv2.LINE_AA)
        return image

    def with_cursor(self, frame: int) -> np.ndarray:
        """
        The plot with the cursor at frame ``frame``: a vertical line, and a dot on each curve at its value.

        :param frame: the frame index, from 0
        """
        image = self.background.copy()
        x = int(self.x(frame))
        cv2.line(image, (x, self.panels[0][0]), (x, self.panels[-1][1]), CURSOR_COLOR, 1)
        for j, curve in enumerate(self.curves):
            value = float(curve.values[frame])
            if np.isfinite(value):
                cv2.circle(image, (x, int(self.y(curve.panel, value))), 3, COLORS[j % len(COLORS)], -1, cv2.LINE_AA)
        return image


def as_rgb_frames(frames: np.ndarray) -> np.ndarray:
    """
    Frames as ``(T, H, W, 3)`` uint8: channel-first frames are transposed, one channel is repeated, floats in
    ``[0, 1]`` are scaled to ``[0, 255]``.

    :param frames: ``(T, H, W, C)`` or ``(T, C, H, W)`` frames with 1 or 3 channels
    """
    frames = np.asarray(frames)
    if frames.ndim != 4:
        raise ValueError(f"frames must be (T, H, W, C) or (T, C, H, W), got shape {frames.shape}")
    if frames.shape[-1] not in (1, 3) and frames.shape[1] in (1, 3):
        frames = frames.transpose(0, 2, 3, 1)
    if frames.shape[-1] == 1:
        frames = np.repeat(frames, 3, axis=-1)
    if frames.shape[-1] != 3:
        raise ValueError(f"frames must have 1 or 3 channels, got shape {frames.shape}")
    if frames.dtype != np.uint8:
        scale = 255.0 if float(np.nanmax(frames, initial=0)) <= 1.0 else 1.0
        frames = np.clip(frames * scale, 0, 255).astype(np.uint8)
    return frames


def frame_width(height: int, width: int, panel_height: int = HEIGHT) -> int:
    """
    The (even) width, in pixels, a ``height`` x ``width`` frame gets at the panel's height.

    :param height: the frame's height, in pixels
    :param width: the frame's width, in pixels
    :param panel_height: the video's height, in pixels
    """
    return max(2, 2 * round(width * panel_height / height / 2))


def reward_video_frames(frames: np.ndarray, plot: CurvePlot) -> Iterator[np.ndarray]:
    """
    The frames of a reward video, one at a time: frame ``t`` (resized to the plot's height) beside the plot with
    its cursor at ``t``. Each is the same array, overwritten for the next: copy one to keep it.

    :param frames: ``(T, H, W, 3)`` uint8 frames (see :func:`as_rgb_frames`), ``T`` the plot's frames
    :param plot: the curves
    """
    if len(frames) != plot.n_frames:
        raise ValueError(f"{len(frames)} frames for a plot of {plot.n_frames}")
    height = plot.height
    width = frame_width(frames.shape[1], frames.shape[2], height)
    upscale = frames.shape[1] < height
    out = np.empty((height, width + plot.width, 3), np.uint8)
    for t, frame in enumerate(frames):
        out[:, :width] = cv2.resize(frame, (width, height),
                                    interpolation=cv2.INTER_NEAREST if upscale else cv2.INTER_AREA)
        out[:, width:] = plot.with_cursor(t)
        yield out


def write_reward_video(path: str | os.PathLike, frames: np.ndarray, curves: Sequence[Curve], fps: float = VIDEO_FPS,
                       marked: np.ndarray | None = None, title: str = "") -> Path:
    """
    Write a reward video (mp4, H.264): each frame beside the curves, a cursor at the current frame; atomically.

    :param path: the video file
    :param frames: one frame per value of the curves: ``(T, H, W, C)`` or ``(T, C, H, W)``
    :param curves: the curves, each with ``T`` values
    :param fps: frames per second
    :param marked: a flag per frame whose background is shaded (success), or ``None``
    :param title: a line of text above the curves
    """
    frames = as_rgb_frames(frames)
    plot = CurvePlot(curves, len(frames), marked=marked, title=title)
    return write_video_stream(path, reward_video_frames(frames, plot), fps, preset=VIDEO_PRESET)


def video_file_names(names: Sequence[str]) -> list[str]:
    """
    A distinct file name (``<stem>.mp4``, characters other than letters, digits, ``.``, ``-`` and ``_`` made
    ``_``) for each video name (a path); repeated stems get ``-2``, ``-3``, ...

    >>> video_file_names(["a/clip.mp4", "b/clip.mp4", "c d.mov"])
    ['clip.mp4', 'clip-2.mp4', 'c_d.mp4']

    :param names: the videos' names (their files)
    """
    seen: dict[str, int] = {}
    files = []
    for name in names:
        stem = re.sub(r"[^\w.-]", "_", Path(name).stem) or "video"
        seen[stem] = seen.get(stem, 0) + 1
        files.append(f"{stem}.mp4" if seen[stem] == 1 else f"{stem}-{seen[stem]}.mp4")
    return files


def write_ranker_videos(folder: Path, result: dict[str, Any], frames: Sequence[np.ndarray],
                        fps: float = VIDEO_FPS) -> list[Path]:
    """
    ``eval-ranker --video``: per held-out video, a reward video of its frames beside its reward curve
    (``log p_RF``), and for goal-conditioned rankers the curve under another video's goal (``reward_other_goal``).

    :param folder: where the videos go (one file per video, named by :func:`video_file_names`)
    :param result: what :func:`~sb3_rank2reward.analysis.reward_curves.reward_curves` returns for the videos
    :param frames: the frames of each video, in the order of ``result["videos"]``
    :param fps: frames per second
    :return: the files written
    """
    videos = result["videos"]
    if len(frames) != len(videos):
        raise ValueError(f"{len(frames)} frame arrays for {len(videos)} videos")
    paths = []
    for video, video_frames, file in zip(videos, frames, video_file_names([v["name"] for v in videos]), strict=True):
        curves = [Curve("log p_RF", np.array(video["reward"]))]
        if "reward_other_goal" in video:
            curves.append(Curve("another video's goal", np.array(video["reward_other_goal"])))
        title = f"{Path(video['name']).name}  VOC {video['voc']:.2f}"
        paths.append(write_reward_video(folder / file, video_frames, curves, fps, title=title))
    return paths
