"""Building a store: decode and preprocess a video corpus once, streaming, into shards of whole trajectories."""

from __future__ import annotations

import io
import os
import sys
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sb3_rank2reward.store.format import (
    INDEX_FILE,
    STORE_FORMAT,
    STORE_VERSION,
    StoreError,
    read_index,
    shard_name,
    write_index,
)
from sb3_rank2reward.video.lerobot import DatasetSelection
from sb3_rank2reward.video.preprocess import FramePreprocessing
from sb3_rank2reward.video.reader import read_trajectory
from sb3_rank2reward.video.sources import VideoError, discover

DEFAULT_SHARD_MB = 256.0


def check_preprocessing(store: str | os.PathLike, stored: dict[str, Any] | None, asked: dict[str, Any]) -> None:
    """
    Refuse a store whose frames were preprocessed otherwise than a command asks.

    :param store: the store, as named in the message
    :param stored: the store's preprocessing (JSON)
    :param asked: the command's preprocessing (JSON)
    :raises StoreError: naming each setting that differs
    """
    stored = FramePreprocessing.from_json(stored).to_json()
    asked = FramePreprocessing.from_json(asked).to_json()
    changed = [f"{k}: store {stored[k]!r}, asked {asked[k]!r}" for k in asked if stored.get(k) != asked[k]]
    if changed:
        raise StoreError(f"{store}: its frames were preprocessed with other settings ({'; '.join(changed)}); "
                         "index the videos again into a new store, or drop the options")


def write_shard(path: Path, frames: list[np.ndarray]) -> tuple[int, int]:
    """Write trajectories as one ``.npy`` shard, atomically; :return: its size in bytes and CRC-32."""
    n = sum(len(f) for f in frames)
    header = {"descr": np.lib.format.dtype_to_descr(frames[0].dtype), "fortran_order": False,
              "shape": (n, *frames[0].shape[1:])}
    tmp = path.with_name(f".{path.name}.tmp")
    head = io.BytesIO()
    np.lib.format.write_array_header_1_0(head, header)
    crc = zlib.crc32(head.getvalue())
    with open(tmp, "wb") as file:
        file.write(head.getvalue())
        for array in frames:
            data = np.ascontiguousarray(array).data
            crc = zlib.crc32(data, crc)
            file.write(data)
        file.flush()
        os.fsync(file.fileno())
    os.replace(tmp, path)  # a shard is there complete or not at all
    return path.stat().st_size, crc


@dataclass
class IndexReport:
    """
    What one indexing run did.

    :param new_trajectories: trajectories added by this run
    :param new_frames: frames added by this run
    :param seconds: wall time of decoding, preprocessing and writing
    :param skipped: bad sources passed over (with ``skip_bad``), as messages
    :param resumed: the store already held trajectories from an earlier run
    """

    new_trajectories: int = 0
    new_frames: int = 0
    seconds: float = 0.0
    skipped: list[str] = field(default_factory=list)
    resumed: bool = False


def index_videos(
    root: str | os.PathLike,
    out: str | os.PathLike,
    preprocessing: FramePreprocessing | None = None,
    skip_bad: bool = False,
    shard_mb: float = DEFAULT_SHARD_MB,
    progress: bool = True,
    selection: DatasetSelection | None = None,
) -> IndexReport:
    """
    Decode and preprocess every trajectory under ``root`` into a store at ``out``, one trajectory in memory
    at a time plus the shard being filled.

    Each shard is written to a temporary file and renamed, and the index is rewritten (atomically) after each
    shard, so an interrupted run loses at most the shard it was filling: running it again resumes, skipping
    the sources already stored. Running it again after adding videos adds them.

    :param root: folder of videos and frame folders, or a LeRobot dataset (see
        :func:`~sb3_rank2reward.video.discover`)
    :param out: the store folder
    :param preprocessing: applied to every frame; must match the store's if it exists
    :param skip_bad: warn and pass over bad files instead of stopping at the first one
    :param shard_mb: a shard is closed once it holds this many MiB (whole trajectories, so it may hold more)
    :param progress: print one line per shard written to stderr
    :param selection: the camera and episodes of a LeRobot dataset ``root``
    :return: what this run did
    """
    if not shard_mb > 0:
        raise ValueError(f"shard_mb (--shard-mb) must be positive, not {shard_mb}")
    preprocessing = preprocessing or FramePreprocessing()
    settings = preprocessing.to_json()
    out = Path(out)
    sources, problems = discover(root, selection)
    if problems and not skip_bad:
        raise problems[0]
    report = IndexReport(skipped=[str(p) for p in problems])
    if (out / INDEX_FILE).exists():
        index = read_index(out)
        if index["kind"] != "frames":
            raise StoreError(f"{out}: a {index['kind']} store, not a frame store")
        check_preprocessing(out, index["preprocessing"], settings)
        report.resumed = bool(index["trajectories"])
    else:
        if out.is_dir() and any(out.iterdir()):
            raise StoreError(f"{out}: exists and is not a store (no {INDEX_FILE}); give a new or empty folder")
        index = {"format": STORE_FORMAT, "version": STORE_VERSION, "kind": "frames", "shape": None, "dtype": "uint8",
                 "preprocessing": settings, "source_root": str(Path(root).resolve()), "shards": [],
                 "trajectories": [], "skipped": [], "complete": False}
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob(".shard-*.tmp"):  # the shard an interrupted run was writing
        stale.unlink()
    done = {t["source"] for t in index["trajectories"]} | {s["source"] for s in index["skipped"]}
    todo = [s for s in sources if s.name not in done]
    index["complete"] = False
    write_index(out, index)
    limit = shard_mb * 2**20
    pending: list[np.ndarray] = []
    pending_entries: list[dict[str, Any]] = []
    start = time.perf_counter()

    def flush() -> None:
        shard = len(index["shards"])
        path = out / shard_name(shard)
        size, crc = write_shard(path, pending)
        n = sum(len(f) for f in pending)
        index["shards"].append({"file": path.name, "n_frames": n, "bytes": size, "crc32": crc})
        for entry in pending_entries:
            entry["shard"] = shard
        index["trajectories"].extend(pending_entries)
        write_index(out, index)
        if progress:
            print(f"wrote {path} ({len(pending)} trajectories, {n} frames, {size / 2**20:.0f} MiB)", file=sys.stderr)
        pending.clear()
        pending_entries.clear()

    pending_bytes = 0
    for source in todo:
        try:
            frames = read_trajectory(source, preprocessing)
            if index["shape"] is None:
                index["shape"] = list(frames.shape[1:])
            elif list(frames.shape[1:]) != index["shape"]:
                raise VideoError(f"{source.name}: frames of shape {frames.shape[1:]}, but the store holds "
                                 f"{tuple(index['shape'])}; pass --size to resize all")
        except VideoError as error:
            if not skip_bad:
                raise
            report.skipped.append(str(error))
            index["skipped"].append({"source": source.name, "error": str(error)})
            continue
        row = sum(len(f) for f in pending)
        pending.append(frames)
        pending_entries.append({"source": source.name, "shard": -1, "start": row, "length": len(frames)})
        pending_bytes += frames.nbytes
        report.new_trajectories += 1
        report.new_frames += len(frames)
        if pending_bytes >= limit:
            flush()
            pending_bytes = 0
    if pending:
        flush()
    if not index["trajectories"]:
        raise VideoError(f"{root}: no readable videos or frame folders found" +
                         (f" ({len(report.skipped)} bad files skipped)" if report.skipped else ""))
    index["complete"] = True
    write_index(out, index)
    report.seconds = time.perf_counter() - start
    return report
