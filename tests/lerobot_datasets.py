"""Small LeRobot datasets written to disk as LeRobot writes them (lerobot 0.4's ``LeRobotDataset`` for v3.0, its
v2.1 layout as ``convert_dataset_v21_to_v30`` reads it): each episode encoded alone with PyAV (``g=2``,
``crf=30``, ``yuv420p``, SVT-AV1 preset 12), v3.0 files joined by the concat demuxer with stream copy, and every
episode's ``from_timestamp`` / ``to_timestamp`` the running sum of the episodes' stream durations.

Every frame tells which it is: red is ``40 + 30 * episode``, green ``30 + 12 * frame`` (see :func:`frame_identity`).
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Callable
from pathlib import Path

import av
import imageio.v3 as iio
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

V21_DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
V21_VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
V30_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
V30_VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
V30_EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
TOP = "observation.images.top"
IMAGE_TYPE = pa.struct([("bytes", pa.binary()), ("path", pa.string())])  # Hugging Face datasets' Image


def episode_frames(episode: int, length: int, size: int, camera: int = 0) -> np.ndarray:
    """The frames of one episode: flat colours that name the episode (red) and the frame (green)."""
    frames = np.empty((length, size, size, 3), np.uint8)
    for k in range(length):
        frames[k] = (40 + 30 * episode, 30 + 12 * k, 90 + 60 * camera)
    return frames


def frame_identity(frame: np.ndarray) -> tuple[int, int]:
    """``(episode, frame)`` of a decoded frame of :func:`episode_frames` (robust to lossy coding)."""
    red, green = frame[..., 0].mean(), frame[..., 1].mean()
    return round((red - 40) / 30), round((green - 30) / 12)


def encode_episode(path: Path, frames: np.ndarray, fps: int, codec: str) -> float:
    """Encode one episode as LeRobot's ``encode_video_frames`` does; :return: its stream duration, in seconds."""
    options = {"g": "2", "crf": "30"}
    if codec == "libsvtav1":
        options["preset"] = "12"
    with av.open(str(path), "w") as output:
        stream = output.add_stream(codec, fps, options=options)
        stream.pix_fmt = "yuv420p"
        stream.width, stream.height = frames.shape[2], frames.shape[1]
        for frame in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                output.mux(packet)
        for packet in stream.encode():
            output.mux(packet)
    with av.open(str(path)) as container:  # get_video_duration_in_s
        video = container.streams.video[0]
        return float(video.duration * video.time_base)


def concatenate(paths: list[Path], out: Path) -> None:
    """Join episode videos without re-encoding, as LeRobot's ``concatenate_video_files`` does."""
    listing = out.with_suffix(".ffconcat")
    listing.write_text("ffconcat version 1.0\n" + "".join(f"file '{p.resolve()}'\n" for p in paths))
    with av.open(str(listing), "r", format="concat", options={"safe": "0"}) as source, \
            av.open(str(out), "w", options={"movflags": "faststart"}) as target:
        video = source.streams.video[0]
        stream = target.add_stream_from_template(template=video, opaque=True)
        stream.time_base = video.time_base
        for packet in source.demux(video):
            if packet.dts is None:
                continue
            packet.stream = stream
            target.mux(packet)
    listing.unlink()


def features(dtype: str, size: int, fps: int, codec: str, cameras: int) -> dict:
    """``info.json``'s features: cameras (``observation.images.*``), a state, and LeRobot's default ones."""
    found: dict = {}
    for camera in range(cameras):
        feature: dict = {"dtype": dtype, "shape": [size, size, 3], "names": ["height", "width", "channels"]}
        if dtype == "video":
            feature["info"] = {"video.height": size, "video.width": size, "video.codec": codec.removeprefix("lib")
                               .replace("svtav1", "av1"), "video.pix_fmt": "yuv420p", "video.is_depth_map": False,
                               "video.fps": fps, "video.channels": 3, "has_audio": False}
        found[camera_key(camera)] = feature
    found["observation.state"] = {"dtype": "float32", "shape": [2], "names": ["x", "y"]}
    for name, kind in (("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
                       ("index", "int64"), ("task_index", "int64")):
        found[name] = {"dtype": kind, "shape": [1], "names": None}
    return found


def camera_key(camera: int) -> str:
    """The feature name of camera ``camera`` (0: ``observation.images.top``)."""
    return TOP if camera == 0 else f"observation.images.side{camera}"


def _data_table(episodes: list[tuple[int, np.ndarray]], start: int, fps: int, dtype: str, cameras: list[np.ndarray]
                ) -> pa.Table:
    episode, frames = episodes[0]
    n = len(frames)
    columns: dict = {"observation.state": pa.array([[0.0, float(k)] for k in range(n)], pa.list_(pa.float32())),
                     "timestamp": pa.array([k / fps for k in range(n)], pa.float32()),
                     "frame_index": pa.array(range(n), pa.int64()),
                     "episode_index": pa.array([episode] * n, pa.int64()),
                     "index": pa.array(range(start, start + n), pa.int64()),
                     "task_index": pa.array([0] * n, pa.int64())}
    if dtype == "image":
        for camera, camera_frames in enumerate(cameras):
            columns[camera_key(camera)] = pa.array(
                [{"bytes": iio.imwrite("<bytes>", f, extension=".png"), "path": None} for f in camera_frames],
                IMAGE_TYPE)
    return pa.table(columns)


def write_dataset(root: Path, version: str = "v3.0", lengths: tuple[int, ...] = (12, 15, 10), fps: int = 10,
                  size: int = 32, codec: str = "h264", dtype: str = "video", cameras: int = 1,
                  frames_of: Callable[[int, int, int, int], np.ndarray] = episode_frames) -> Path:
    """
    Write a LeRobot dataset of ``len(lengths)`` episodes at ``root``.

    :param version: ``"v2.1"`` (one file per episode) or ``"v3.0"`` (all episodes in one file per camera)
    :param lengths: each episode's frames
    :param codec: ``"h264"`` or ``"libsvtav1"`` (AV1)
    :param dtype: the cameras' feature dtype, ``"video"`` or ``"image"`` (frames inside the parquet files)
    :param cameras: how many cameras
    :param frames_of: ``frames_of(episode, length, size, camera)``, the frames of one episode
    :return: ``root``
    """
    meta = root / "meta"
    meta.mkdir(parents=True)
    v3 = version == "v3.0"
    total = sum(lengths)
    info: dict = {"codebase_version": version, "robot_type": "so100", "total_episodes": len(lengths),
                  "total_frames": total, "total_tasks": 1, "chunks_size": 1000, "fps": fps,
                  "splits": {"train": f"0:{len(lengths)}"}}
    if v3:
        info.update(data_files_size_in_mb=100, video_files_size_in_mb=200, data_path=V30_DATA_PATH,
                    video_path=V30_VIDEO_PATH if dtype == "video" else None)
    else:
        info.update(total_videos=len(lengths) * cameras if dtype == "video" else 0, total_chunks=1,
                    data_path=V21_DATA_PATH, video_path=V21_VIDEO_PATH if dtype == "video" else None)
    info["features"] = features(dtype, size, fps, codec, cameras)
    (meta / "info.json").write_text(json.dumps(info, indent=4))
    frames = [[frames_of(e, n, size, c) for e, n in enumerate(lengths)] for c in range(cameras)]
    rows: list[dict] = []
    start = 0
    writer = None
    scratch = Path(tempfile.mkdtemp(dir=root))
    durations = [[0.0] * len(lengths) for _ in range(cameras)]
    for e, n in enumerate(lengths):
        if dtype == "video":
            for c in range(cameras):
                target = scratch / f"{c}-{e}.mp4" if v3 else root / V21_VIDEO_PATH.format(
                    episode_chunk=0, video_key=camera_key(c), episode_index=e)
                target.parent.mkdir(parents=True, exist_ok=True)
                durations[c][e] = encode_episode(target, frames[c][e], fps, codec)
        table = _data_table([(e, frames[0][e])], start, fps, dtype, [frames[c][e] for c in range(cameras)])
        if v3:
            path = root / V30_DATA_PATH.format(chunk_index=0, file_index=0)
            path.parent.mkdir(parents=True, exist_ok=True)
            writer = writer or pq.ParquetWriter(path, schema=table.schema, compression="snappy", use_dictionary=True)
            writer.write_table(table)  # one row group per episode, as LeRobot writes them
        else:
            path = root / V21_DATA_PATH.format(episode_chunk=0, episode_index=e)
            path.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(table, path)
        row: dict = {"episode_index": e, "tasks": ["pick the cube"], "length": n}
        if v3:
            row.update({"data/chunk_index": 0, "data/file_index": 0, "dataset_from_index": start,
                        "dataset_to_index": start + n})
            if dtype == "video":
                for c in range(cameras):
                    key = camera_key(c)
                    row.update({f"videos/{key}/chunk_index": 0, f"videos/{key}/file_index": 0,
                                f"videos/{key}/from_timestamp": sum(durations[c][:e]),
                                f"videos/{key}/to_timestamp": sum(durations[c][: e + 1])})
            row.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
        rows.append(row)
        start += n
    if writer is not None:
        writer.close()
    if v3:
        if dtype == "video":
            for c in range(cameras):
                out = root / V30_VIDEO_PATH.format(video_key=camera_key(c), chunk_index=0, file_index=0)
                out.parent.mkdir(parents=True, exist_ok=True)
                concatenate([scratch / f"{c}-{e}.mp4" for e in range(len(lengths))], out)
        episodes = root / V30_EPISODES_PATH.format(chunk_index=0, file_index=0)
        episodes.parent.mkdir(parents=True)
        pq.write_table(pa.Table.from_pylist(rows), episodes)
        pq.write_table(pa.table({"task_index": [0], "task": ["pick the cube"]}), meta / "tasks.parquet")
    else:
        (meta / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        (meta / "tasks.jsonl").write_text(json.dumps({"task_index": 0, "task": "pick the cube"}) + "\n")
    for leftover in scratch.iterdir():
        leftover.unlink()
    scratch.rmdir()
    return root
