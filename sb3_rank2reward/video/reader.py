"""Reading trajectories from video files and folders of image frames, streamed and checked."""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator
from pathlib import Path

import av
import imageio.v3 as iio
import numpy as np

from sb3_rank2reward.video.encoders import FeatureCache, FrozenEncoder
from sb3_rank2reward.video.lerobot import DatasetSelection, EpisodeSpan, iter_episode_images
from sb3_rank2reward.video.memory import (
    MemoryBudgetError,
    check_corpus_memory,
    display_rotation,
    estimate_corpus,
    probe,
)
from sb3_rank2reward.video.preprocess import FramePreprocessing
from sb3_rank2reward.video.sources import IMAGE_SUFFIXES, TrajectorySource, VideoError, discover, natural_key
from sb3_rank2reward.video.trim import idle_ends


def iter_video_frames(path: Path, every: int = 1, fps: float | None = None, autorotate: bool = True,
                      report: dict | None = None, episode: EpisodeSpan | None = None) -> Iterator[np.ndarray]:
    """
    Decode a video with PyAV, one RGB ``(H, W, 3)`` uint8 frame at a time, keeping every n-th frame or
    resampling to ``fps``; raises :class:`VideoError` on corrupt and truncated files.

    :param path: the video file
    :param every: keep every n-th frame
    :param fps: keep the frames closest to a clock of this rate instead (needs timestamps)
    :param autorotate: turn each frame as the video's display matrix says (``VideoFrame.rotation``), so that it
        is upright as a player shows it
    :param report: if given, ``report["rotation"]`` is set to the counter-clockwise rotation applied, in degrees
    :param episode: decode only this LeRobot episode: the frames whose presentation times lie in its
        ``[start, end)`` (each within half a frame), seeking to the key frame before it; there must be exactly
        ``episode.length`` of them
    """
    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError) as error:
        raise VideoError(f"{path}: cannot be opened as a video ({error})") from error
    with container:
        if not container.streams.video:
            raise VideoError(f"{path}: holds no video stream")
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        expected = stream.frames  # from the container's index; 0 where the format does not say
        decoded, next_time = 0, 0.0
        first, last = -math.inf, math.inf  # the presentation times kept, within half a frame
        if episode is not None:
            half = 0.5 / episode.fps
            first, next_time = episode.start - half, episode.start
            last = math.inf if episode.end is None else episode.end - half
            if first > 0 and stream.time_base is not None:
                container.seek(int(first / stream.time_base), stream=stream, backward=True, any_frame=False)
        try:
            for frame in container.decode(stream):
                if episode is not None:
                    if frame.time is None:
                        raise VideoError(f"{path}: a frame without a timestamp, so episode {episode.index} cannot "
                                         "be cut out")
                    if frame.time < first:
                        continue
                    if frame.time >= last:
                        break
                index = decoded
                decoded += 1
                if fps is not None and frame.time is not None:
                    if frame.time + 1e-6 < next_time:
                        continue
                    next_time += 1.0 / fps
                elif index % every:
                    continue
                image = frame.to_ndarray(format="rgb24")
                rotation = display_rotation(getattr(frame, "rotation", 0)) if autorotate else 0
                if report is not None:
                    report["rotation"] = rotation
                yield np.rot90(image, rotation // 90) if rotation else image
        except av.error.FFmpegError as error:
            raise VideoError(f"{path}: corrupt after {decoded} frames ({error})") from error
        if episode is not None:  # exactly its frames: none of the next episode's, none dropped
            if decoded != episode.length:
                until = "the file's end" if episode.end is None else f"{episode.end:.3f} s"
                raise VideoError(f"{path}: episode {episode.index} has {decoded} frames from {episode.start:.3f} s "
                                 f"to {until}, but its length is {episode.length}")
        # A truncated file whose index sits at the front decodes without an error, just with fewer frames.
        elif expected > 0 and decoded < expected:
            raise VideoError(f"{path}: truncated, decoded {decoded} of the {expected} frames its index lists")


def iter_image_frames(folder: Path, every: int = 1) -> Iterator[np.ndarray]:
    """Read a folder of png/jpg frames in natural order as RGB ``(H, W, 3)`` uint8 frames."""
    files = sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")),
                   key=lambda p: natural_key(p.name))
    shape = None
    for file in files[::every]:
        try:
            image = np.asarray(iio.imread(file))
        except Exception as error:  # imageio raises several types for unreadable images
            raise VideoError(f"{file}: cannot be read as an image ({error})") from error
        if image.ndim == 2:
            image = np.repeat(image[:, :, None], 3, axis=2)
        image = image[:, :, :3].astype(np.uint8, copy=False)
        if shape is None:
            shape = image.shape
        elif image.shape != shape:
            first = files[0].name
            raise VideoError(f"{file}: frame is {image.shape[1]}x{image.shape[0]}, but {first} is "
                             f"{shape[1]}x{shape[0]}; frames of one trajectory must have one size")
        yield image


def read_trajectory(source: TrajectorySource, preprocessing: FramePreprocessing | None = None,
                    report: dict | None = None) -> np.ndarray:
    """
    All frames of one trajectory, preprocessed, as ``(T, H, W, 3)`` uint8, checked for the usual defects.

    Frames are decoded, turned upright, cropped and resized one at a time: a full-resolution frame is never
    kept.

    :param source: the video or frame folder
    :param preprocessing: subsampling, orientation, crop, resize, flip, trimming of idle ends
    :param report: if given, filled with what was done: ``rotation`` (degrees, counter-clockwise), ``frames``
        (kept), and with trimming ``trimmed`` (frames dropped at the start and at the end)
    :raises VideoError: corrupt, truncated, empty, one-frame or blank trajectories
    """
    preprocessing = preprocessing or FramePreprocessing()
    report = {} if report is None else report
    report["rotation"] = 0
    raw: Iterator[np.ndarray]
    if source.kind in ("video", "lerobot-video"):
        raw = iter_video_frames(source.path, preprocessing.every, preprocessing.fps, preprocessing.autorotate,
                                report, episode=source.episode)
    elif source.kind == "lerobot-image" and source.episode is not None:
        raw = iter_episode_images(source.episode, preprocessing.every)
    else:
        raw = iter_image_frames(source.path, preprocessing.every)
    try:
        frames = [preprocessing(frame) for frame in raw]
    except VideoError:
        raise
    except ValueError as error:
        raise VideoError(f"{source.name}: {error}") from error
    if not frames:
        raise VideoError(f"{source.name}: no frames")
    if len(frames) < 2:
        raise VideoError(f"{source.name}: only one frame (after subsampling); a trajectory needs two to rank")
    blank = [i for i, frame in enumerate(frames) if not frame.any()]
    if blank:
        raise VideoError(f"{source.name}: frame {blank[0]} is blank (all black) - a truncated or damaged file "
                         f"({len(blank)} blank frames in all)")
    if preprocessing.trim_idle is not None:
        try:
            start, end = idle_ends(frames, preprocessing.trim_idle)
        except ValueError as error:
            raise VideoError(f"{source.name}: cannot trim idle ends, {error}") from error
        frames = frames[start : len(frames) - end]
        report["trimmed"] = [start, end]
    report["frames"] = len(frames)
    return np.stack(frames)


def read_trajectories(
    root: str | Path,
    preprocessing: FramePreprocessing | None = None,
    skip_bad: bool = False,
    encoder: FrozenEncoder | None = None,
    cache: FeatureCache | None = None,
    memory_limit: int | None = None,
    training_batch: int | None = None,
    reports: list[dict] | None = None,
    frame_shape: tuple[int, ...] | None = None,
    frame_shape_hint: str = "",
    selection: DatasetSelection | None = None,
) -> tuple[list[np.ndarray], list[TrajectorySource], list[VideoError]]:
    """
    Read every trajectory under ``root`` (see :func:`discover`; each episode of a LeRobot dataset is one), one at
    a time.

    Before anything is decoded, the size of the decoded corpus is estimated from the files' headers and checked
    against ``memory_limit``; a corpus that would not fit is refused with the numbers. With an ``encoder``,
    each trajectory is encoded as soon as it is decoded and only its features are kept, so a corpus larger than
    memory can be used; with a ``cache`` too, features already computed are not decoded or encoded again.

    :param root: folder of videos and frame folders
    :param preprocessing: applied to every frame
    :param skip_bad: warn and pass over bad files instead of raising on the first one
    :param encoder: a frozen encoder turning frames into feature vectors
    :param cache: where encoder features are kept between runs
    :param memory_limit: bytes the decoded corpus may take (default: 80% of the memory available)
    :param training_batch: count the memory of training the default CNN with this many pairs per step too
    :param reports: if given, one dict per trajectory kept is appended (see :func:`read_trajectory`)
    :param frame_shape: without an encoder, the ``(height, width, channels)`` every frame must have after
        ``preprocessing`` (a fitted ranker's input, say); a video of another size is a bad file
    :param frame_shape_hint: appended to the message about such a video: what to do about it
    :param selection: the camera and episodes of a LeRobot dataset ``root`` (see :func:`discover`)
    :return: the frame (or feature) arrays, their sources, and the problems passed over
    :raises MemoryBudgetError: the decoded corpus would not fit (a ``ValueError``)
    """
    preprocessing = preprocessing or FramePreprocessing()
    sources, problems = discover(root, selection)
    if problems and not skip_bad:
        raise problems[0]
    # Headers only: the decoded size does not depend on the orientation, and finding the rotation means decoding
    # a frame (PyAV reports it per frame), which cost 15% of reading a corpus of 100-frame videos.
    infos = []
    for source in list(sources):
        try:
            infos.append(probe(source, autorotate=False))
        except VideoError as error:
            if not skip_bad:
                raise
            problems.append(error)
            sources.remove(source)
    batch = None if encoder is not None else training_batch
    try:
        check_corpus_memory(root, estimate_corpus(infos, preprocessing, batch), memory_limit,
                            one_at_a_time=encoder is not None)
    except MemoryBudgetError:
        if not preprocessing.autorotate:
            raise
        # the same verdict, with the frame sizes in the message as a player shows them
        upright = [probe(source, autorotate=True) for source in sources]
        check_corpus_memory(root, estimate_corpus(upright, preprocessing, batch), memory_limit,
                            one_at_a_time=encoder is not None)
        raise
    frames, kept = [], []
    settings = preprocessing.to_json()
    for source in sources:
        report: dict = {"name": source.name}
        part = "" if source.episode is None else source.episode.key
        try:
            cached = None if cache is None or encoder is None else cache.get(source.path, settings, encoder, part)
            if cached is not None:
                frames.append(cached)
            elif encoder is not None:
                features = encoder(read_trajectory(source, preprocessing, report))
                if cache is not None:
                    cache.put(source.path, settings, encoder, features, part)
                frames.append(features)
            else:
                trajectory = read_trajectory(source, preprocessing, report)
                if frame_shape is not None and trajectory.shape[1:] != tuple(frame_shape):
                    raise VideoError(f"{source.name}: frames of shape {trajectory.shape[1:]}, expected "
                                     f"{tuple(frame_shape)}" + (f"; {frame_shape_hint}" if frame_shape_hint else ""))
                frames.append(trajectory)
            kept.append(source)
            if reports is not None:
                reports.append(report)
        except VideoError as error:
            if not skip_bad:
                raise
            problems.append(error)
    for problem in problems:
        warnings.warn(f"skipped: {problem}", stacklevel=2)
    if not frames:
        raise VideoError(f"{root}: no readable videos or frame folders found" +
                         (f" ({len(problems)} bad files skipped)" if problems else ""))
    shapes = {f.shape[1:] for f in frames}
    if len(shapes) > 1:
        first = frames[0].shape[1:]
        odd = next(i for i, f in enumerate(frames) if f.shape[1:] != first)
        raise VideoError(f"{kept[odd].name}: frames of shape {frames[odd].shape[1:]}, but {kept[0].name} has "
                         f"{first}; resize all to one size (fit-ranker --size)")
    return frames, kept, problems
