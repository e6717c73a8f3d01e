"""Finding trajectories on disk: video files and folders of image frames, in natural order."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

VIDEO_SUFFIXES = frozenset({".mp4", ".webm", ".mkv", ".avi", ".mov", ".gif"})
IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg"})
PASSED_OVER_SUFFIXES = frozenset({".json", ".txt", ".md", ".npy", ".npz", ".csv"})  # notes and side data


class VideoError(ValueError):
    """A trajectory that cannot be used; the message names the file and the reason."""


def natural_key(name: str) -> list:
    """
    Sort key under which ``frame_2`` comes before ``frame_10``.

    Example:
        >>> sorted(["frame_10.png", "frame_2.png", "Frame_1.png"], key=natural_key)
        ['Frame_1.png', 'frame_2.png', 'frame_10.png']
    """
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


@dataclass(frozen=True)
class TrajectorySource:
    """
    One trajectory on disk: a video file, or a folder of image frames.

    :param path: the file or folder
    :param kind: ``"video"`` or ``"frames"``
    """

    path: Path
    kind: str

    @property
    def name(self) -> str:
        """The path, as named in messages."""
        return str(self.path)


def discover(root: str | os.PathLike) -> tuple[list[TrajectorySource], list[VideoError]]:
    """
    Find the trajectories under ``root``: each video file is one, each folder holding image files is one.

    Folders are searched recursively, in natural order. Hidden files, notes and side data (json, txt, md, npy,
    npz, csv) are passed over; any other file is reported as not being a video.

    :param root: a folder, or a single video file
    :return: the trajectories found, and the problems met (files that are neither videos nor frames)
    """
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"{root}: no such file or folder")
    if root.is_file():
        if root.suffix.lower() not in VIDEO_SUFFIXES:
            raise VideoError(f"{root}: not a video file (expected one of {sorted(VIDEO_SUFFIXES)})")
        return [TrajectorySource(root, "video")], []
    sources: list[TrajectorySource] = []
    problems: list[VideoError] = []
    _walk(root, sources, problems)
    return sources, problems


def _walk(folder: Path, sources: list[TrajectorySource], problems: list[VideoError]) -> None:
    entries = sorted((p for p in folder.iterdir() if not p.name.startswith(".")), key=lambda p: natural_key(p.name))
    images = [p for p in entries if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
    if images:
        sources.append(TrajectorySource(folder, "frames"))
    for entry in entries:
        if entry.is_dir():
            _walk(entry, sources, problems)
        elif entry.suffix.lower() in VIDEO_SUFFIXES:
            sources.append(TrajectorySource(entry, "video"))
        elif entry.suffix.lower() not in IMAGE_SUFFIXES and entry.suffix.lower() not in PASSED_OVER_SUFFIXES:
            problems.append(VideoError(f"{entry}: not a video or image file (suffix {entry.suffix or 'none'!r})"))
