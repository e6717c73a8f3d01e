"""LeRobot datasets as trajectories: one per episode of a camera, in the v2.0/v2.1 layout (one file per episode) or
the v3.0 layout (many episodes per file, each cut out by its timestamps or its rows).

Only the dataset's own files on disk are read; nothing is downloaded. The episode metadata and image features
of v3.0 datasets are parquet files, read with pyarrow (the ``lerobot`` extra).
"""

from __future__ import annotations

import json
import math
import os
import re
import string
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import av
import imageio.v3 as iio
import numpy as np

from sb3_rank2reward.serialization import read_json_object
from sb3_rank2reward.video.errors import VideoError

INFO_FILE = Path("meta") / "info.json"
LEGACY_EPISODES_FILE = Path("meta") / "episodes.jsonl"  # v2.0, v2.1
EPISODES_FOLDER = Path("meta") / "episodes"  # v3.0: parquet files, one row per episode
LEGACY_VERSIONS = ("v2.0", "v2.1")
SUPPORTED_VERSIONS = (*LEGACY_VERSIONS, "v3.0")
CAMERA_DTYPES = ("video", "image")
INFO_KEYS = ("codebase_version", "fps", "features")
IMAGE_ROWS_PER_BATCH = 64  # image features: rows decoded from parquet at a time
TIMESTAMP_TOLERANCE_FRAMES = 0.5  # an episode's timestamps may exceed its file by this share of a frame


def is_lerobot_dataset(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a LeRobot dataset: a folder with ``meta/info.json``."""
    return (Path(path) / INFO_FILE).is_file()


@dataclass(frozen=True)
class DatasetSelection:
    """
    What of a LeRobot dataset a command reads (``--camera-key``, ``--episodes``).

    :param camera_key: the camera feature (``observation.images.top``); ``None``: the dataset's only camera
    :param episodes: the episodes: ``"0:40"`` (0 to 39), ``"3,5,9"``, ``"0:10,20:30"``, or the name of one of
        the dataset's ``splits`` (``"train"``); ``None``: all
    """

    camera_key: str | None = None
    episodes: str | None = None

    def is_empty(self) -> bool:
        """Whether nothing is selected (the whole of a one-camera dataset)."""
        return self.camera_key is None and self.episodes is None

    def to_json(self) -> dict[str, str | None]:
        """As saved with a ranker (its input's selection)."""
        return {"camera_key": self.camera_key, "episodes": self.episodes}

    @classmethod
    def from_json(cls, data: dict[str, Any] | None) -> DatasetSelection:
        """The selection :meth:`to_json` saved (``None``: none)."""
        data = data or {}
        return cls(camera_key=data.get("camera_key"), episodes=data.get("episodes"))


@dataclass(frozen=True)
class EpisodeSpan:
    """
    Where one episode of one camera lies in a LeRobot dataset.

    :param file: the mp4 (``video`` features) or parquet file (``image`` features) holding its frames
    :param dtype: the camera feature's dtype, ``"video"`` or ``"image"``
    :param dataset: the dataset folder
    :param camera_key: the camera feature
    :param index: the episode index
    :param length: its number of frames, as the episode metadata says
    :param fps: the dataset's frame rate
    :param width: frame width, in pixels (from ``info.json``)
    :param height: frame height, in pixels
    :param start: video: the episode's first frame's time in the file, in seconds (v3.0 ``from_timestamp``)
    :param end: video: the time just past its last frame (``to_timestamp``); ``None``: the file's end
    :param shared_file: the file holds other episodes too (v3.0): images are picked by their ``episode_index``
    """

    file: Path
    dtype: str
    dataset: Path
    camera_key: str
    index: int
    length: int
    fps: float
    width: int
    height: int
    start: float = 0.0
    end: float | None = None
    shared_file: bool = False

    @property
    def key(self) -> str:
        """What tells this episode from the file's others (for caches keyed by file)."""
        return f"{self.camera_key}/episode {self.index}"


def _need_pyarrow(what: Path) -> Any:
    try:
        import pyarrow.parquet as pq
    except ImportError as error:
        raise VideoError(f"{what}: reading a LeRobot dataset's parquet files needs pyarrow: pip install "
                         "'sb3-rank2reward[lerobot]'") from error
    return pq


def read_info(root: Path) -> dict[str, Any]:
    """
    A dataset's ``meta/info.json``, checked for what reading it needs.

    :param root: the dataset folder
    :raises VideoError: naming the file: a key missing, a ``codebase_version`` not supported, no camera
    """
    path = root / INFO_FILE
    info = read_json_object(path, "a LeRobot dataset's info")
    missing = [key for key in INFO_KEYS if key not in info]
    if missing:
        raise VideoError(f"{path}: no {', '.join(repr(k) for k in missing)} key (a LeRobot info.json has "
                         f"{', '.join(INFO_KEYS)})")
    version = info["codebase_version"]
    if version not in SUPPORTED_VERSIONS:
        raise VideoError(f"{path}: codebase_version {version!r} is not supported (supported: "
                         f"{', '.join(SUPPORTED_VERSIONS)})")
    fps = info["fps"]
    if not isinstance(fps, int | float) or isinstance(fps, bool) or not math.isfinite(fps) or fps <= 0:
        raise VideoError(f"{path}: fps must be a positive number, not {fps!r}")
    if not isinstance(info["features"], dict):
        raise VideoError(f"{path}: features must be a JSON object, not {json.dumps(info['features'])[:40]}")
    return info


def camera_keys(info: dict[str, Any]) -> list[str]:
    """The camera features of a dataset: those of dtype ``video`` or ``image``, in ``info.json``'s order."""
    return [key for key, feature in info["features"].items()
            if isinstance(feature, dict) and feature.get("dtype") in CAMERA_DTYPES]


def choose_camera(root: Path, info: dict[str, Any], camera_key: str | None) -> str:
    """
    The camera to read: ``camera_key``, or the dataset's only one.

    :raises VideoError: no camera, several and none chosen, or an unknown key; the message lists the keys
    """
    keys = camera_keys(info)
    listed = ", ".join(keys)
    if not keys:
        raise VideoError(f"{root / INFO_FILE}: no camera (no feature of dtype video or image)")
    if camera_key is None:
        if len(keys) > 1:
            raise VideoError(f"{root}: {len(keys)} cameras ({listed}): choose one with --camera-key")
        return keys[0]
    if camera_key not in keys:
        raise VideoError(f"{root}: no camera {camera_key!r} (the cameras: {listed})")
    return camera_key


def frame_size(feature: dict[str, Any]) -> tuple[int, int]:
    """``(width, height)`` of a camera feature, from its ``shape`` and ``names`` (``height``, ``width``, ...)."""
    shape = [int(n) for n in feature.get("shape", [])]
    names = [str(n).lower() for n in feature.get("names") or []]
    if len(shape) != 3:
        return 0, 0
    if "height" in names and "width" in names and len(names) == 3:
        return shape[names.index("width")], shape[names.index("height")]
    return (shape[1], shape[0]) if shape[2] in (1, 3, 4) else (shape[2], shape[1])  # HWC, else CHW


def select_episodes(root: Path, spec: str | None, available: Sequence[int], splits: Any) -> list[int]:
    """
    The episodes ``--episodes`` names, in the dataset's order.

    >>> select_episodes(Path("d"), "0:3,7", range(10), {})
    [0, 1, 2, 7]
    >>> select_episodes(Path("d"), "train", range(10), {"train": "0:2"})
    [0, 1]

    :param root: the dataset, for messages
    :param spec: ranges ``a:b`` (``a`` to ``b - 1``) and indices, comma-separated, or a split's name; ``None``: all
    :param available: the dataset's episode indices
    :param splits: ``info.json``'s ``splits`` (``{"train": "0:50"}``)
    :raises ValueError: a malformed spec, or episodes the dataset does not hold
    """
    if spec is None:
        return list(available)
    text = spec.strip()
    if isinstance(splits, dict) and text in splits:
        text = str(splits[text])
    wanted: set[int] = set()
    for part in (p.strip() for p in text.split(",")):
        match = re.fullmatch(r"(\d+)\s*:\s*(\d+)|(\d+)", part)
        if match is None:
            names = f" or a split ({', '.join(splits)})" if isinstance(splits, dict) and splits else ""
            raise ValueError(f"--episodes {spec!r}: expected ranges a:b and indices, comma-separated (0:40 or "
                             f"3,5,9){names}")
        if match.group(3) is not None:
            wanted.add(int(match.group(3)))
        else:
            low, high = int(match.group(1)), int(match.group(2))
            if high <= low:
                raise ValueError(f"--episodes {spec!r}: the range {part} holds no episode (a:b is a to b - 1)")
            wanted.update(range(low, high))
    have = set(available)
    absent = sorted(wanted - have)
    if absent:
        shown = ", ".join(map(str, absent[:5])) + (f" and {len(absent) - 5} more" if len(absent) > 5 else "")
        raise ValueError(f"{root}: --episodes {spec!r} names episodes the dataset does not hold ({shown}); it holds "
                         f"{len(have)}, {min(have, default=0)} to {max(have, default=-1)}")
    return [i for i in available if i in wanted]


def _legacy_episodes(root: Path) -> list[dict[str, Any]]:
    path = root / LEGACY_EPISODES_FILE
    if not path.is_file():
        raise VideoError(f"{path}: not found (a v2 LeRobot dataset lists its episodes there)")
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as error:
            raise VideoError(f"{path}: line {number} is not JSON ({error})") from error
        if not isinstance(row, dict) or not {"episode_index", "length"} <= row.keys():
            raise VideoError(f"{path}: line {number} lacks episode_index or length")
        rows.append(row)
    return rows


def _v3_episodes(root: Path, columns: list[str]) -> list[dict[str, Any]]:
    folder = root / EPISODES_FOLDER
    files = sorted(folder.glob("chunk-*/file-*.parquet")) if folder.is_dir() else []
    if not files:
        raise VideoError(f"{folder}: no episode metadata (chunk-*/file-*.parquet) found")
    pq = _need_pyarrow(files[0])
    rows: list[dict[str, Any]] = []
    for file in files:
        try:
            parquet = pq.ParquetFile(file)
            absent = [c for c in columns if c not in parquet.schema_arrow.names]
            if absent:
                raise VideoError(f"{file}: no column {', '.join(absent)} in the episode metadata")
            for batch in parquet.iter_batches(columns=columns):  # the named columns only: not the stats
                rows.extend(batch.to_pylist())
        except (OSError, ValueError) as error:  # pyarrow's errors for damaged files derive from these
            if isinstance(error, VideoError):
                raise
            raise VideoError(f"{file}: cannot be read as parquet ({error})") from error
    return sorted(rows, key=lambda r: r["episode_index"])


def _format_path(info: dict[str, Any], template_key: str, root: Path, **fields: Any) -> Path:
    template = info.get(template_key)
    if not isinstance(template, str) or not template:
        raise VideoError(f"{root / INFO_FILE}: no {template_key!r} template (needed for this camera)")
    try:
        return root / template.format(**fields)
    except (KeyError, IndexError, ValueError) as error:
        named = [name for _, name, _, _ in string.Formatter().parse(template) if name]
        raise VideoError(f"{root / INFO_FILE}: {template_key} {template!r} names {', '.join(named)}, of which "
                         f"{error} is not one of a {info['codebase_version']} dataset's "
                         f"({', '.join(sorted(fields))})") from error


def video_duration(path: Path) -> float:
    """
    Duration of a video file in seconds, from its header (as LeRobot measures an episode's video).

    :raises VideoError: the file cannot be opened as a video
    """
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise VideoError(f"{path}: holds no video stream")
            stream = container.streams.video[0]
            if stream.duration is not None and stream.time_base is not None:
                return float(stream.duration * stream.time_base)
            if container.duration is not None:
                return container.duration / av.time_base
    except (av.error.FFmpegError, OSError) as error:
        raise VideoError(f"{path}: cannot be opened as a video ({error})") from error
    raise VideoError(f"{path}: its header gives no duration")


def dataset_episodes(root: str | os.PathLike, selection: DatasetSelection
                     ) -> tuple[list[EpisodeSpan], list[VideoError]]:
    """
    The selected episodes of the selected camera of a LeRobot dataset, each checked against its file.

    Every episode's file must exist, and a v3.0 episode's ``from_timestamp`` / ``to_timestamp`` must lie within
    its file (headers only are read: nothing is decoded).

    :param root: the dataset folder
    :param selection: camera and episodes
    :return: the episodes, in index order, and those that cannot be read (their file missing, their timestamps
        outside it)
    :raises VideoError: an ``info.json`` or episode table that cannot be used, naming the file and the reason
    """
    root = Path(root)
    info = read_info(root)
    key = choose_camera(root, info, selection.camera_key)
    feature = info["features"][key]
    dtype = feature["dtype"]
    fps = float(info["fps"])
    width, height = frame_size(feature)
    legacy = info["codebase_version"] in LEGACY_VERSIONS
    if legacy:
        rows = _legacy_episodes(root)
    else:
        columns = ["episode_index", "length"] + (
            [f"videos/{key}/chunk_index", f"videos/{key}/file_index", f"videos/{key}/from_timestamp",
             f"videos/{key}/to_timestamp"] if dtype == "video" else ["data/chunk_index", "data/file_index"])
        rows = _v3_episodes(root, columns)
    by_index = {int(row["episode_index"]): row for row in rows}
    chosen = select_episodes(root, selection.episodes, sorted(by_index), info.get("splits"))
    chunks_size = int(info.get("chunks_size") or 1000)
    spans: list[EpisodeSpan] = []
    problems: list[VideoError] = []
    durations: dict[Path, float] = {}
    for index in chosen:
        row = by_index[index]
        common = {"dtype": dtype, "dataset": root, "camera_key": key, "index": index, "length": int(row["length"]),
                  "fps": fps, "width": width, "height": height}
        if legacy:
            names = {"episode_chunk": index // chunks_size, "episode_index": index, "video_key": key}
        else:
            prefix = f"videos/{key}" if dtype == "video" else "data"
            names = {"chunk_index": int(row[f"{prefix}/chunk_index"]), "file_index": int(row[f"{prefix}/file_index"]),
                     "video_key": key}
        template = "video_path" if dtype == "video" else "data_path"
        file = _format_path(info, template, root, **names)
        if not file.is_file():
            problems.append(VideoError(f"{file}: not found: the {template} {info[template]!r} of {root / INFO_FILE} "
                                       f"points there for episode {index} of {key}"))
            continue
        if dtype == "image":
            spans.append(EpisodeSpan(file, shared_file=not legacy, **common))
            continue
        if legacy:
            spans.append(EpisodeSpan(file, **common))
            continue
        start, end = float(row[f"videos/{key}/from_timestamp"]), float(row[f"videos/{key}/to_timestamp"])
        try:
            if file not in durations:
                durations[file] = video_duration(file)
        except VideoError as error:
            problems.append(error)
            continue
        duration, tolerance = durations[file], TIMESTAMP_TOLERANCE_FRAMES / fps
        if not (0 <= start < end <= duration + tolerance):
            problems.append(VideoError(
                f"{file}: episode {index} of {key} runs from {start:.3f} s to {end:.3f} s (from_timestamp, "
                f"to_timestamp in {root / EPISODES_FOLDER}), outside the file's 0 to {duration:.3f} s"))
            continue
        spans.append(EpisodeSpan(file, start=start, end=end, shared_file=True, **common))
    return spans, problems


def iter_episode_images(span: EpisodeSpan, every: int = 1) -> Iterator[np.ndarray]:
    """
    The frames of an ``image`` feature's episode, decoded from its parquet file a batch of rows at a time, as RGB
    ``(H, W, 3)`` uint8 frames, every n-th kept; raises :class:`VideoError` unless it holds ``span.length``.

    :param span: the episode
    :param every: keep every n-th frame
    """
    pq = _need_pyarrow(span.file)
    found = 0
    try:
        parquet = pq.ParquetFile(span.file)
        if span.camera_key not in parquet.schema_arrow.names:
            raise VideoError(f"{span.file}: no column {span.camera_key!r}")
        for group in range(parquet.num_row_groups):
            episodes = None
            if span.shared_file:  # the episode's rows only, found from the small episode_index column
                episodes = parquet.read_row_group(group, columns=["episode_index"]).column(0).to_numpy()
                if not (episodes == span.index).any():
                    continue
            row = 0
            for batch in parquet.iter_batches(batch_size=IMAGE_ROWS_PER_BATCH, row_groups=[group],
                                              columns=[span.camera_key]):
                cells = batch.column(0)
                for j in range(len(cells)):
                    if episodes is None or episodes[row + j] == span.index:
                        if found % every == 0:
                            yield _decode_image(span, cells[j].as_py(), found)
                        found += 1
                row += len(cells)
    except (OSError, ValueError) as error:  # pyarrow's errors for damaged files derive from these
        if isinstance(error, VideoError):
            raise
        raise VideoError(f"{span.file}: cannot be read as parquet ({error})") from error
    if found != span.length:
        raise VideoError(f"{span.file}: episode {span.index} has {found} rows of {span.camera_key}, but its "
                         f"length is {span.length}")


def _decode_image(span: EpisodeSpan, cell: Any, frame: int) -> np.ndarray:
    """One image cell: a struct of ``bytes`` (png, jpeg) and ``path``, as Hugging Face datasets store images."""
    data = cell.get("bytes") if isinstance(cell, dict) else cell
    if not data and isinstance(cell, dict) and cell.get("path"):
        image_path = Path(cell["path"])
        data = (image_path if image_path.is_absolute() else span.dataset / image_path).read_bytes()
    if not isinstance(data, bytes | bytearray) or not data:
        raise VideoError(f"{span.file}: frame {frame} of episode {span.index} holds no image bytes")
    try:
        image = np.asarray(iio.imread(bytes(data)))
    except Exception as error:  # imageio raises several types for unreadable images
        raise VideoError(f"{span.file}: frame {frame} of episode {span.index} cannot be read as an image "
                         f"({error})") from error
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    return image[:, :, :3].astype(np.uint8, copy=False)
