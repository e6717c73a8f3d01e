"""How much memory a corpus of videos takes once decoded, checked against what the machine has before decoding."""

from __future__ import annotations

import contextlib
import math
import os
import resource
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import av
import imageio.v3 as iio
import numpy as np

from sb3_rank2reward.video.lerobot import DatasetSelection, iter_episode_images
from sb3_rank2reward.video.preprocess import FramePreprocessing
from sb3_rank2reward.video.sources import IMAGE_SUFFIXES, TrajectorySource, VideoError, discover

GIB = 1024**3
USABLE_SHARE = 0.8  # of the available memory, the most a corpus (and training on it) may plan to use
DEFAULT_SIZE = 84  # frames larger than LARGE_FRAME pixels on a side are resized to this when no size is given
LARGE_FRAME = 128


class MemoryBudgetError(ValueError):
    """A corpus that would not fit in memory once decoded; the message gives the numbers and the fix."""


@dataclass(frozen=True)
class SourceInfo:
    """
    What a trajectory holds, read from its header (and first frame) without decoding it all.

    :param frames: number of frames (from the index, or duration times frame rate; an estimate for some formats)
    :param width: width of a frame as a player shows it, in pixels (after the display rotation)
    :param height: height, in pixels
    :param duration: length in seconds (``None`` for frame folders and unknown durations)
    :param rotation: counter-clockwise rotation of the video's display matrix, in degrees (0, 90, 180, 270)
    """

    frames: int
    width: int
    height: int
    duration: float | None = None
    rotation: int = 0


def display_rotation(degrees: float | None) -> int:
    """A display-matrix angle (counter-clockwise degrees, any sign) as one of 0, 90, 180 and 270."""
    return round((degrees or 0) / 90.0) % 4 * 90


def probe(source: TrajectorySource, autorotate: bool = True) -> SourceInfo:
    """
    Frame count, upright frame size and duration of a video file, frame folder or LeRobot episode (from the
    dataset's metadata).

    :param source: the trajectory
    :param autorotate: report the size as a player shows it (the display matrix applied)
    """
    path, episode = source.path, source.episode
    if episode is not None and episode.width and episode.height:
        return SourceInfo(episode.length, episode.width, episode.height, episode.length / episode.fps)
    if episode is not None and source.kind == "lerobot-image":  # no shape in info.json: the first frame's
        first = next(iter_episode_images(episode, every=episode.length + 1), None)
        if first is None:
            raise VideoError(f"{source.name}: no frames")
        height, width = first.shape[:2]
        return SourceInfo(episode.length, width, height, episode.length / episode.fps)
    if source.kind == "frames":
        files = [p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")]
        try:
            shape = np.asarray(iio.imread(min(files))).shape
        except Exception as error:  # imageio raises several types for unreadable images
            raise VideoError(f"{min(files)}: cannot be read as an image ({error})") from error
        return SourceInfo(len(files), shape[1], shape[0])
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise VideoError(f"{path}: holds no video stream")
            stream = container.streams.video[0]
            width, height = stream.codec_context.width, stream.codec_context.height
            duration = None
            if stream.duration is not None and stream.time_base is not None:
                duration = float(stream.duration * stream.time_base)
            elif container.duration is not None:
                duration = container.duration / 1e6
            frames = stream.frames if episode is None else episode.length
            if episode is not None:
                duration = episode.length / episode.fps
            rate = stream.average_rate or stream.guessed_rate
            if not frames and duration and rate:
                frames = math.ceil(duration * float(rate))
            rotation = 0
            if autorotate:
                first = next(container.decode(stream), None)
                rotation = display_rotation(getattr(first, "rotation", 0)) if first is not None else 0
    except (av.error.FFmpegError, OSError) as error:
        raise VideoError(f"{path}: cannot be opened as a video ({error})") from error
    if rotation in (90, 270):
        width, height = height, width
    return SourceInfo(int(frames or 0), width, height, duration, rotation)


def output_size(info: SourceInfo, preprocessing: FramePreprocessing) -> tuple[int, int]:
    """``(width, height)`` of a frame after ``preprocessing``'s crop and resize."""
    if preprocessing.size is not None:
        width, height = preprocessing.size
        return width, height
    if preprocessing.crop is not None:
        return preprocessing.crop[2], preprocessing.crop[3]
    return info.width, info.height


def kept_frames(info: SourceInfo, preprocessing: FramePreprocessing) -> int:
    """How many of a trajectory's frames ``preprocessing`` keeps (before trimming idle ends)."""
    if preprocessing.fps is not None and info.duration:
        return min(info.frames, math.ceil(info.duration * preprocessing.fps) + 1)
    return math.ceil(info.frames / preprocessing.every)


def cnn_training_bytes(width: int, height: int, batch_size: int, channels: Sequence[int] = (32, 64, 64),
                       features: int = 256) -> int:
    """
    Rough memory of one training step of the default CNN ranker on frames of ``width`` x ``height``: the float
    inputs and convolution outputs of both frames of each pair, their gradients, and the first linear layer
    with its gradient and Adam's two moments.

    :param width: frame width, in pixels
    :param height: frame height, in pixels
    :param batch_size: pairs per step
    :param channels: output channels of the convolutions
    :param features: size of the CNN's feature vector
    """
    kernels, strides = ((3, 3, 3), (2, 1, 1)) if min(width, height) < 36 else ((8, 4, 3), (4, 2, 1))
    h, w, per_image = height, width, 3 * height * width
    for n_out, kernel, stride in zip(channels, kernels, strides, strict=False):
        h, w = max((h - kernel) // stride + 1, 1), max((w - kernel) // stride + 1, 1)
        per_image += 2 * n_out * h * w  # convolution and ReLU outputs
    activations = 2 * batch_size * per_image * 4 * 2  # float32, forward and backward
    linear = channels[-1] * h * w * features * 4 * 4  # weights, gradient, Adam's m and v
    return activations + linear


def available_memory() -> int:
    """
    Bytes this process can still allocate: the least of the system's available memory, the cgroup (container)
    limit and the address-space limit (``ulimit -v``), each less what is in use.
    """
    candidates = []
    try:
        with open("/proc/meminfo") as file:
            for line in file:
                if line.startswith("MemAvailable:"):
                    candidates.append(int(line.split()[1]) * 1024)
    except OSError:
        with contextlib.suppress(ValueError, OSError, AttributeError):
            candidates.append(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    cgroup = Path("/sys/fs/cgroup")
    try:
        limit = (cgroup / "memory.max").read_text().strip()
        if limit != "max":
            candidates.append(int(limit) - int((cgroup / "memory.current").read_text()))
    except (OSError, ValueError):
        pass
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        used = 0
        try:
            with open("/proc/self/status") as file:
                used = next(int(line.split()[1]) * 1024 for line in file if line.startswith("VmSize:"))
        except (OSError, StopIteration):
            pass
        candidates.append(soft - used)
    return max(min(candidates), 0) if candidates else 1 << 62


@dataclass(frozen=True)
class CorpusEstimate:
    """
    The decoded size of a corpus, and of training the default CNN on it.

    :param n_trajectories: trajectories counted
    :param n_frames: frames kept after subsampling
    :param frame_size: ``(width, height)`` of the kept frames, in pixels (of the largest, where they differ)
    :param frame_bytes: bytes of all kept frames (uint8)
    :param largest_bytes: bytes of the largest trajectory's frames
    :param training_bytes: bytes of one CNN training step (0 where no CNN is trained on the frames)
    """

    n_trajectories: int
    n_frames: int
    frame_size: tuple[int, int]
    frame_bytes: int
    largest_bytes: int
    training_bytes: int = 0

    @property
    def total_bytes(self) -> int:
        """Frames plus training."""
        return self.frame_bytes + self.training_bytes


def estimate_corpus(infos: Sequence[SourceInfo], preprocessing: FramePreprocessing,
                    batch_size: int | None = None) -> CorpusEstimate:
    """
    Estimate the memory of a corpus before decoding it.

    :param infos: what :func:`probe` found for each trajectory
    :param preprocessing: the subsampling, crop and resize that will be applied
    :param batch_size: pairs per ranker training step, to count the CNN's training memory (``None``: frames only)
    """
    sizes = [output_size(info, preprocessing) for info in infos]
    per_trajectory = [kept_frames(info, preprocessing) * w * h * 3 for info, (w, h) in zip(infos, sizes, strict=True)]
    width, height = max(sizes, key=lambda s: s[0] * s[1]) if sizes else (0, 0)
    training = cnn_training_bytes(width, height, batch_size) if batch_size and sizes else 0
    return CorpusEstimate(len(infos), sum(kept_frames(i, preprocessing) for i in infos), (width, height),
                          sum(per_trajectory), max(per_trajectory, default=0), training)


def check_corpus_memory(root: str | Path, estimate: CorpusEstimate, limit: int | None = None,
                        one_at_a_time: bool = False) -> None:
    """
    Refuse a corpus that would not fit, before decoding it.

    :param root: the folder, as named in the message
    :param estimate: from :func:`estimate_corpus`
    :param limit: bytes the corpus may use (default: :data:`USABLE_SHARE` of :func:`available_memory`)
    :param one_at_a_time: only one trajectory's frames are held at once (a frozen encoder keeps features only)
    :raises MemoryBudgetError: with the numbers and the options that make the corpus smaller
    """
    available = None
    if limit is None:
        available = available_memory()
        limit = int(USABLE_SHARE * available)
    else:
        limit = int(limit)
    frames = estimate.largest_bytes if one_at_a_time else estimate.frame_bytes
    need = frames + estimate.training_bytes
    if need <= limit:
        return
    width, height = estimate.frame_size
    parts = f"{gib(frames)} of frames"
    if estimate.training_bytes:
        parts += f" and {gib(estimate.training_bytes)} to train the CNN on them"
    have = (f"{gib(limit)} may be used ({USABLE_SHARE:.0%} of the {gib(available)} available)"
            if available is not None else f"the limit is {gib(limit)}")
    if estimate.training_bytes > frames:
        fix = (f"The CNN's memory grows with the frame size: make the frames smaller with --size (e.g. --size "
               f"{DEFAULT_SIZE}) or --crop, or train on fewer pairs a step with --batch-size")
    else:
        fix = (f"Make the frames smaller with --size (e.g. --size {DEFAULT_SIZE}) or --crop, keep fewer with "
               "--every N or --fps F, or decode them once into an on-disk frame store (sb3-r2r index-videos "
               "VIDEOS --out STORE) and fit from it with bounded memory")
    raise MemoryBudgetError(
        f"{root}: {estimate.n_trajectories} trajectories, {estimate.n_frames} frames of {width}x{height} pixels "
        f"would need about {gib(need)} ({parts}), but {have}. {fix}")


def gib(n_bytes: float) -> str:
    """A byte count as GiB for messages (two decimals below 1 GiB)."""
    return f"{n_bytes / GIB:.2f} GiB" if n_bytes < GIB else f"{n_bytes / GIB:.1f} GiB"


def with_default_size(preprocessing: FramePreprocessing, path: str | Path, selection: DatasetSelection | None = None
                      ) -> tuple[FramePreprocessing, str | None]:
    """
    The preprocessing with a frame size added where none is given and the videos' frames are large (over
    :data:`LARGE_FRAME` pixels on a side, judged from the first readable video under ``path``).

    :param preprocessing: the preprocessing asked for
    :param path: the videos
    :param selection: the camera and episodes of a LeRobot dataset ``path``
    :return: the preprocessing to use, and a note for the user when a size was added (else ``None``)
    """
    if preprocessing.size is not None:
        return preprocessing, None
    width = height = 0
    for source in discover(path, selection)[0]:  # the first readable one; the bad ones are reported when read
        try:
            width, height = output_size(probe(source, preprocessing.autorotate), preprocessing)
            break
        except VideoError:
            continue
    if max(width, height) <= LARGE_FRAME:
        return preprocessing, None
    note = (f"no --size given: frames of {width}x{height} pixels are resized to {DEFAULT_SIZE}x{DEFAULT_SIZE} "
            "(the CNN is built for small frames; pass --size to choose)")
    return FramePreprocessing(**{**preprocessing.to_json(), "size": (DEFAULT_SIZE, DEFAULT_SIZE)}), note
