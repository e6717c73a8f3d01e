"""
Frozen-encoder features of a store, computed once, split across ranks, and kept as a store of their own.

``STORE/features/<fingerprint>/`` mirrors the frame store shard by shard (feature shard ``i`` holds the
features of frame shard ``i``, rows in the same order), with its own ``index.json`` (kind ``"features"``) and
the encoder's weights, so training on it reads feature vectors and never decodes or reads a frame.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from sb3_rank2reward.distributed import DistInfo, barrier
from sb3_rank2reward.store.format import INDEX_FILE, FrameStore, file_crc32, npy_header_size, read_index, write_index
from sb3_rank2reward.store.indexing import write_shard
from sb3_rank2reward.video.encoders import ENCODER_FILE, EncoderConfig, FrozenEncoder

FEATURES_DIR = "features"
ENCODER_CONFIG_KEY = "encoder"


def features_path(store_root: str | os.PathLike, encoder: FrozenEncoder) -> Path:
    """Where the features of ``encoder`` for a store go: ``STORE/features/<encoder fingerprint>``."""
    return Path(store_root) / FEATURES_DIR / encoder.fingerprint


def _shard_done(path: Path, n_frames: int) -> bool:
    """A feature shard already written by an earlier (interrupted) run, with the right number of rows."""
    if not path.is_file():
        return False
    try:
        _, shape, dtype = npy_header_size(path)
    except (OSError, ValueError, SyntaxError):
        return False
    return len(shape) >= 1 and shape[0] == n_frames and dtype == np.float32


def encode_store(store: FrameStore, encoder: FrozenEncoder, info: DistInfo | None = None,
                 progress: bool = True) -> Path:
    """
    Compute a frozen encoder's features of every frame of a store; rank ``r`` of ``N`` encodes shards
    ``r, r + N, ...``. Each feature shard is written atomically and an interrupted run resumes where it
    stopped; rank 0 writes the feature store's index once all ranks are done. The feature store must be on a
    filesystem all ranks share (or run this on one node and copy the folder).

    :param store: a frame store
    :param encoder: the frozen encoder
    :param info: this process's place in a data-parallel run (``None``: alone)
    :param progress: print a line per shard on rank 0
    :return: the feature store's folder
    """
    info = info or DistInfo()
    if store.kind != "frames":
        raise ValueError(f"{store.root}: features are computed from a frame store, this is a {store.kind} store")
    out = features_path(store.root, encoder)
    if (out / INDEX_FILE).is_file() and read_index(out).get("complete"):
        return out
    out.mkdir(parents=True, exist_ok=True)
    shards = store.index["shards"]
    by_shard: dict[int, list[int]] = {}
    for i, entry in enumerate(store.trajectories):
        by_shard.setdefault(entry.shard, []).append(i)
    for shard in range(info.rank, len(shards), info.world_size):
        path = out / shards[shard]["file"]
        if _shard_done(path, shards[shard]["n_frames"]):
            continue
        ids = sorted(by_shard.get(shard, []), key=lambda i: store.trajectories[i].start)
        features = [encoder(frames).astype(np.float32) for frames in store.iter_trajectories(ids)]
        write_shard(path, features)
        if progress and info.is_main:
            print(f"rank {info.rank}: encoded {path}", flush=True)
    barrier(info, "encoding the store")
    if info.is_main:
        feature_shards: list[dict[str, Any]] = []
        dim: tuple[int, ...] | None = None
        for shard in shards:
            path = out / shard["file"]
            _, shape, _ = npy_header_size(path)
            dim = shape[1:]
            feature_shards.append({"file": shard["file"], "n_frames": shard["n_frames"],
                                   "bytes": path.stat().st_size, "crc32": file_crc32(path)})
        tmp = out / f".{ENCODER_FILE}.tmp"
        tmp.write_bytes(encoder.weights)
        os.replace(tmp, out / ENCODER_FILE)
        assert dim is not None  # a store has at least one shard
        write_index(out, {**store.index, "kind": "features", "shape": list(dim), "dtype": "float32",
                          "shards": feature_shards, "frame_store": str(store.root.resolve()),
                          ENCODER_CONFIG_KEY: encoder.config.to_json(), "complete": True})
    barrier(info, "writing the feature index")
    return out


def load_store_encoder(store: FrameStore) -> FrozenEncoder | None:
    """The frozen encoder a feature store was computed with (``None`` for a frame store)."""
    if store.kind != "features":
        return None
    file = store.root / ENCODER_FILE
    if not file.is_file():
        raise FileNotFoundError(f"{file} is missing: {store.root} is a feature store and needs its encoder")
    return FrozenEncoder.from_bytes(EncoderConfig.from_json(store.index[ENCODER_CONFIG_KEY]), file.read_bytes(),
                                    str(file))
