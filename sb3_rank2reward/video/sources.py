"""Finding trajectories on disk: video files and folders of image frames, in natural order, and the episodes of a
LeRobot dataset."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from sb3_rank2reward.video.errors import VideoError
from sb3_rank2reward.video.lerobot import DatasetSelection, EpisodeSpan, dataset_episodes, is_lerobot_dataset

VIDEO_SUFFIXES = frozenset({".mp4", ".webm", ".mkv", ".avi", ".mov", ".gif"})
IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg"})
PASSED_OVER_SUFFIXES = frozenset({".json", ".txt", ".md", ".npy", ".npz", ".csv"})  # notes and side data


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
    One trajectory on disk: a video file, a folder of image frames, or one episode of a LeRobot dataset's camera.

    :param path: the file or folder (for an episode: the video or parquet file holding its frames)
    :param kind: ``"video"``, ``"frames"``, ``"lerobot-video"`` or ``"lerobot-image"``
    :param episode: for the two LeRobot kinds, which episode of the file and where its frames lie
    """

    path: Path
    kind: str
    episode: EpisodeSpan | None = None

    @property
    def name(self) -> str:
        """The path (and the episode), as named in messages and stores: unique to the trajectory."""
        return str(self.path) if self.episode is None else f"{self.path} (episode {self.episode.index})"


def discover(root: str | os.PathLike, selection: DatasetSelection | None = None
             ) -> tuple[list[TrajectorySource], list[VideoError]]:
    """
    Find the trajectories under ``root``: each video file is one, each folder holding image files is one; in a
    LeRobot dataset (a folder with ``meta/info.json``), each selected episode of the selected camera is one.

    Folders are searched recursively, in natural order. Hidden files, notes and side data (json, txt, md, npy,
    npz, csv) are passed over; any other file is reported as not being a video.

    :param root: a folder, a single video file, or a LeRobot dataset
    :param selection: a LeRobot dataset's camera and episodes (refused for other input, where it would be ignored)
    :return: the trajectories found, and the problems met (files that are neither videos nor frames; a
        dataset's episodes whose files are missing or whose timestamps lie outside their file)
    """
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"{root}: no such file or folder")
    if is_lerobot_dataset(root):
        spans, bad = dataset_episodes(root, selection or DatasetSelection())
        return [TrajectorySource(span.file, f"lerobot-{span.dtype}", span) for span in spans], bad
    if selection is not None and not selection.is_empty():
        raise ValueError(f"{root}: not a LeRobot dataset (no meta/info.json): --camera-key and --episodes apply to "
                         "LeRobot datasets only")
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
