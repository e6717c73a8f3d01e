"""
The frame store on disk: ``index.json`` plus shards of whole trajectories, read one frame at a time.

A store is a folder::

    STORE/index.json          what is in it: shards, trajectories, their sources, the preprocessing
    STORE/shard-00000.npy     frames (N, H, W, 3) uint8 of whole trajectories, one after the other
    STORE/shard-00001.npy     ...

Each shard is a plain ``.npy`` file (a short header, then the raw array), so any tool can read it. Frames are
read with ``os.pread`` at ``header + index * frame_bytes``: random access costs one system call per frame, and
the bytes read live in the page cache, not in the process (a memory map would count every frame ever touched
in the process's resident set).
"""

from __future__ import annotations

import contextlib
import json
import os
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_rank2reward.serialization import write_file_atomically

INDEX_FILE = "index.json"
STORE_FORMAT = "sb3-r2r-store"
STORE_VERSION = 1
CRC_CHUNK = 1 << 24  # bytes read at a time when checksumming a shard


class StoreError(ValueError):
    """A store that cannot be used; the message names the store or shard and the reason."""


@dataclass(frozen=True)
class TrajectoryEntry:
    """
    Where one trajectory lives in the store.

    :param source: the video file or frame folder it was decoded from (features: the same as the frames')
    :param shard: index of its shard
    :param start: its first frame's row in the shard
    :param length: its number of frames
    """

    source: str
    shard: int
    start: int
    length: int


def shard_name(index: int) -> str:
    """The file name of shard ``index``."""
    return f"shard-{index:05d}.npy"


def npy_header_size(path: Path) -> tuple[int, tuple[int, ...], np.dtype]:
    """
    Read a ``.npy`` header.

    :param path: the file
    :return: the data's byte offset, its shape and its dtype
    """
    with open(path, "rb") as file:
        version = np.lib.format.read_magic(file)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(file)
        else:
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(file)
        if fortran:
            raise ValueError("Fortran-ordered arrays are not used in stores")
        return file.tell(), tuple(shape), dtype


def file_crc32(path: Path) -> int:
    """CRC-32 of a whole file, read in chunks."""
    crc = 0
    with open(path, "rb") as file:
        while chunk := file.read(CRC_CHUNK):
            crc = zlib.crc32(chunk, crc)
    return crc


def read_index(root: Path) -> dict[str, Any]:
    """
    The parsed ``index.json`` of a store.

    :param root: the store folder
    :raises FileNotFoundError: no index (not a store)
    :raises StoreError: an unreadable or foreign index
    """
    path = root / INDEX_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{root}: not a frame store (no {INDEX_FILE}); make one with sb3-r2r index-videos")
    try:
        index = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise StoreError(f"{path}: cannot be read as a store index ({error})") from error
    if not isinstance(index, dict) or index.get("format") != STORE_FORMAT:
        raise StoreError(f"{path}: not a {STORE_FORMAT} index")
    if index.get("version") != STORE_VERSION:
        raise StoreError(f"{path}: store format version {index.get('version')}, this package reads {STORE_VERSION}")
    return index


def write_index(root: Path, index: dict[str, Any]) -> None:
    """Write ``index.json`` atomically (a temporary file, then a rename)."""
    write_file_atomically(root / INDEX_FILE, json.dumps(index, indent=1))


class FrameStore:
    """
    A store opened for reading: cheap random access to single frames of any trajectory.

    Opening checks every shard's size and header against the index (truncated and corrupt shards raise a
    :class:`StoreError` naming the shard); :meth:`verify` also checks their checksums. File handles are opened
    lazily in each process, so a store can be handed to ``torch.utils.data`` workers.

    :param root: the store folder
    :param verify: also check each shard's CRC-32 (reads every byte)
    """

    def __init__(self, root: str | os.PathLike, verify: bool = False) -> None:
        self.root = Path(root)
        if not self.root.exists():
            raise FileNotFoundError(f"{self.root}: no such store")
        self.index = read_index(self.root)
        if not self.index.get("complete", False):
            raise StoreError(f"{self.root}: indexing did not finish; run the same index-videos command again to "
                             "resume it")
        try:
            self.kind: str = self.index["kind"]
            self.shape: tuple[int, ...] = tuple(self.index["shape"])
            self.dtype = np.dtype(self.index["dtype"])
            self.trajectories = [TrajectoryEntry(**t) for t in self.index["trajectories"]]
            shards = [(s["file"], int(s["n_frames"]), int(s["bytes"])) for s in self.index["shards"]]
        except (KeyError, TypeError, ValueError) as error:
            raise StoreError(f"{self.root / INDEX_FILE}: damaged store index "
                             f"({type(error).__name__}: {error})") from error
        self.frame_bytes = int(np.prod(self.shape)) * self.dtype.itemsize
        self._offsets: list[int] = []
        for i, shard in enumerate(self.index["shards"]):
            self._offsets.append(self._check_shard(i, shard))
        for i, entry in enumerate(self.trajectories):
            if not (0 <= entry.shard < len(shards) and entry.start + entry.length <= shards[entry.shard][1]):
                raise StoreError(f"{self.root / INDEX_FILE}: trajectory {i} ({entry.source}) lies outside its shard")
        if verify:
            self.verify()
        self._fds: dict[int, int] = {}
        self._pid = os.getpid()

    @property
    def preprocessing(self) -> dict[str, Any] | None:
        """The frame preprocessing the frames were made with (JSON of ``FramePreprocessing``)."""
        return self.index.get("preprocessing")

    @property
    def n_frames(self) -> int:
        """Frames (or feature vectors) in the store."""
        return sum(t.length for t in self.trajectories)

    @property
    def sources(self) -> list[str]:
        """The source of each trajectory, in order."""
        return [t.source for t in self.trajectories]

    def _shard_path(self, i: int) -> Path:
        return self.root / self.index["shards"][i]["file"]

    def _check_shard(self, i: int, shard: dict[str, Any]) -> int:
        path = self._shard_path(i)
        if not path.is_file():
            raise StoreError(f"{path}: shard missing from the store")
        size = path.stat().st_size
        if size != shard["bytes"]:
            raise StoreError(f"{path}: truncated or damaged shard: {size} bytes, the index says {shard['bytes']}")
        try:
            offset, shape, dtype = npy_header_size(path)
        except (OSError, ValueError, SyntaxError) as error:
            raise StoreError(f"{path}: corrupt shard header ({error})") from error
        expected = (shard["n_frames"], *self.shape)
        if shape != expected or dtype != self.dtype:
            raise StoreError(f"{path}: corrupt shard: holds {shape} {dtype}, the index says {expected} {self.dtype}")
        if offset + shard["n_frames"] * self.frame_bytes != size:
            raise StoreError(f"{path}: corrupt shard: {size} bytes do not fit its header")
        return offset

    def verify(self) -> None:
        """Check every shard's CRC-32 against the index; raises :class:`StoreError` naming a damaged shard."""
        for i, shard in enumerate(self.index["shards"]):
            path = self._shard_path(i)
            if file_crc32(path) != shard["crc32"]:
                raise StoreError(f"{path}: corrupt shard: its checksum does not match the index")

    def _fd(self, shard: int) -> int:
        if self._pid != os.getpid():  # a forked worker: open its own handles
            self._fds, self._pid = {}, os.getpid()
        fd = self._fds.get(shard)
        if fd is None:
            fd = self._fds[shard] = os.open(self._shard_path(shard), os.O_RDONLY)
        return fd

    def _read_rows(self, shard: int, row: int, out: np.ndarray) -> None:
        """Read ``len(out)`` consecutive rows of a shard into ``out`` (one system call, no extra copy)."""
        nbytes = out.nbytes
        offset = self._offsets[shard] + row * self.frame_bytes
        # ndarray implements the buffer protocol; numpy's stubs declare __buffer__ only for Python >= 3.12
        read = os.preadv(self._fd(shard), [out.reshape(-1).view(np.uint8)], offset)  # type: ignore[list-item]
        if read != nbytes:
            raise StoreError(f"{self._shard_path(shard)}: truncated shard: rows {row}..{row + len(out)} cannot be "
                             "read")

    def gather(self, trajectories: np.ndarray, times: np.ndarray) -> np.ndarray:
        """
        One frame per ``(trajectory, time)`` pair, e.g. a batch of pair members.

        :param trajectories: trajectory indices, shape ``(n,)``
        :param times: frame indices within each, shape ``(n,)``
        :return: array ``(n, *shape)``
        """
        out = np.empty((len(trajectories), *self.shape), dtype=self.dtype)
        for k, (i, t) in enumerate(zip(trajectories, times, strict=True)):
            entry = self.trajectories[int(i)]
            if not 0 <= t < entry.length:
                raise IndexError(f"frame {t} of trajectory {i}, which has {entry.length}")
            self._read_rows(entry.shard, entry.start + int(t), out[k : k + 1])
        return out

    def trajectory(self, i: int) -> np.ndarray:
        """All frames of trajectory ``i``, read in one go, ``(T, *shape)``."""
        entry = self.trajectories[i]
        out = np.empty((entry.length, *self.shape), dtype=self.dtype)
        self._read_rows(entry.shard, entry.start, out)
        return out

    def iter_trajectories(self, ids: Sequence[int] | None = None) -> Iterator[np.ndarray]:
        """Trajectories one at a time (all, or those in ``ids``), so that memory holds one at a time."""
        for i in range(len(self.trajectories)) if ids is None else ids:
            yield self.trajectory(int(i))

    def close(self) -> None:
        """Close the file handles of this process."""
        if self._pid == os.getpid():
            for fd in self._fds.values():
                os.close(fd)
        self._fds = {}

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_fds"] = {}
        return state

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # interpreter shutdown
            self.close()


class LazyTrajectories(Sequence):
    """
    A sequence of a store's trajectories that reads each one when it is asked for, for functions that take a
    list of trajectories (evaluation, reward curves) without holding them all in memory.

    :param store: the store
    :param ids: which trajectories, in order
    """

    def __init__(self, store: FrameStore, ids: Sequence[int]) -> None:
        self.store = store
        self.ids = list(ids)

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return LazyTrajectories(self.store, self.ids[k])
        return self.store.trajectory(self.ids[k])
