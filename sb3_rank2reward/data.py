"""Expert trajectories: loading them (arrays or videos), checking them with clear errors, splitting them."""

from __future__ import annotations

import os
import warnings
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from sb3_rank2reward.reward_model import RewardModel
from sb3_rank2reward.serialization import read_json_object, unreadable_reason
from sb3_rank2reward.spaces import InputSpec
from sb3_rank2reward.video import DatasetSelection, Recording, natural_key, read_trajectories
from sb3_rank2reward.video.memory import USABLE_SHARE, available_memory, gib
from sb3_rank2reward.video.recording import HORIZON_FOLDER

Trajectories = Sequence[np.ndarray] | Sequence[Mapping[str, np.ndarray]]


def as_trajectories(
    trajectories: Trajectories | np.ndarray,
    key: str | None = None,
    min_length: int = 2,
    what: str = "expert trajectories",
    names: Sequence[str] | None = None,
    key_from_model: bool = False,
) -> tuple[list[np.ndarray], InputSpec]:
    """
    Check a set of expert trajectories and return them as a list of arrays with their common spec.

    :param trajectories: one array ``(T, *state_shape)`` per trajectory (or a stacked array
        ``(N, T, *state_shape)``), or one dict of arrays per trajectory, of which ``key`` is used
    :param key: the key of Dict observations to use
    :param min_length: the fewest frames a trajectory may have
    :param what: how to name the data in error messages
    :param names: one name per trajectory for error messages (its file, say); default ``what[i]``
    :param key_from_model: ``key`` is a network's (``spec.key``), not the caller's: plain arrays are taken as the
        key's values, and dicts are refused for a network of plain arrays (``key=None``)
    :return: the trajectories and the :class:`InputSpec` they share
    """
    if isinstance(trajectories, np.ndarray):
        if trajectories.ndim == 2:  # split, its rows would be "trajectories" of one number per state
            raise ValueError(f"{what}: got one array of shape {trajectories.shape}: pass a list of trajectories "
                             f"([array] for this one), or a stacked (N, T, {trajectories.shape[1]}) array")
        if trajectories.ndim < 2:
            raise ValueError(f"{what}: a stacked array must have shape (N, T, *state_shape), got {trajectories.shape}")
        trajectories = list(trajectories)
    if len(trajectories) == 0:
        raise ValueError(f"{what}: the set is empty, at least one trajectory is needed")
    if names is not None and len(names) != len(trajectories):
        raise ValueError(f"{what}: {len(names)} names for {len(trajectories)} trajectories")
    arrays: list[np.ndarray] = []
    spec: InputSpec | None = None
    first = ""
    for i, trajectory in enumerate(trajectories):
        name = f"{what}[{i}]" if names is None else names[i]
        array = _select(trajectory, key, name, key_from_model)
        if array.ndim < 2:
            raise ValueError(f"{name}: expected shape (T, *state_shape), got {array.shape}")
        if len(array) < min_length:
            raise ValueError(f"{name} has {len(array)} frame(s); a trajectory needs at least {min_length} to rank")
        try:
            this_spec = InputSpec.from_example(array[0], key=key)
        except ValueError as error:
            raise ValueError(f"{name}: {error}") from error
        if spec is None:
            spec, first = this_spec, name
        elif this_spec != spec:
            raise ValueError(f"{name} has states of shape {array.shape[1:]} and dtype {array.dtype}, "
                             f"but {first} has shape {spec.shape} ({spec.kind})")
        spec.check_batch(array, what=name)
        arrays.append(array)
    assert spec is not None
    return arrays, spec


def _select(trajectory: Any, key: str | None, name: str, key_from_model: bool = False) -> np.ndarray:
    if isinstance(trajectory, Mapping):
        if key is None and key_from_model:
            raise ValueError(f"{name} is a dict with keys {list(trajectory)}, but the network was fitted on plain "
                             "arrays: pass the arrays of the key it was fitted on")
        if key is None:
            raise ValueError(f"{name} is a dict with keys {list(trajectory)}; say which one to use with key=")
        if key not in trajectory:
            raise ValueError(f"{name} has no key {key!r} (keys: {list(trajectory)})")
        return np.asarray(trajectory[key])
    if key is not None and not key_from_model:
        raise ValueError(f"{name} is an array, but key={key!r} was given")
    return np.asarray(trajectory)


def stack_frames(trajectories: Sequence[np.ndarray]) -> np.ndarray:
    """All frames of all trajectories, as one array ``(sum T_i, *state_shape)``."""
    return np.concatenate(list(trajectories), axis=0)


ARRAY_SUFFIXES = (".npz", ".npy")


def load_trajectory_arrays(path: Path) -> list[np.ndarray]:
    """
    Trajectories stored as arrays: an ``.npz`` file (one array per trajectory, in natural key order, or one
    stacked array ``(N, T, ...)``), an ``.npy`` file, or a folder of ``.npy`` files (one per trajectory).

    :param path: the file or folder
    """
    return load_named_trajectory_arrays(path)[0]


def load_named_trajectory_arrays(path: Path) -> tuple[list[np.ndarray], list[str]]:
    """
    :func:`load_trajectory_arrays`, with each trajectory's name for messages: its file in a folder
    (``demos/t7.npy``), its key in an ``.npz`` (``demos.npz[t7]``), its index in a stacked array
    (``demos.npy[3]``, ``demos.npz[arr_0][3]``).

    :param path: the file or folder
    :return: the trajectories and their names
    :raises ValueError: a file cannot be read, or none holds a trajectory
    """
    arrays, names = _load_named_arrays(path)
    if not arrays:
        raise ValueError(f"{path}: holds no trajectories (no arrays, or a stacked array of none)")
    return arrays, names


def _load_named_arrays(path: Path) -> tuple[list[np.ndarray], list[str]]:
    if path.is_dir():
        files = sorted(path.glob("*.npy"), key=lambda p: natural_key(p.name))
        if not files:
            raise ValueError(f"{path}: no .npy files in this folder")
        _check_fits_in_memory(path, sum(_npy_bytes(file) for file in files))
        return [_load_npy(file) for file in files], [str(file) for file in files]
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    _check_fits_in_memory(path, _npy_bytes(path) if path.suffix == ".npy" else _npz_bytes(path))
    if path.suffix == ".npy":
        array = _load_npy(path)
        if array.ndim >= 3:
            return list(array), [f"{path}[{i}]" for i in range(len(array))]
        return [array], [str(path)]
    try:
        with np.load(path, allow_pickle=False) as archive:
            keys = sorted(archive.files, key=natural_key)
            arrays = [archive[k] for k in keys]
    except NPY_ERRORS as error:
        raise ValueError(f"{path}: cannot be read as an .npz archive ({unreadable_reason(path, error)})") from error
    if len(arrays) == 1 and arrays[0].ndim >= 3:
        return list(arrays[0]), [f"{path}[{keys[0]}][{i}]" for i in range(len(arrays[0]))]
    return arrays, [f"{path}[{k}]" for k in keys]


NPY_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile)
"""What numpy raises for a file that is no array: truncated or empty (``EOFError``), garbage, a damaged zip."""


def _npy_bytes(path: Path) -> int:
    """The size of an ``.npy`` file's array, read from its header (a memory map: nothing is loaded)."""
    try:
        return int(np.load(path, mmap_mode="r", allow_pickle=False).nbytes)
    except NPY_ERRORS as error:
        raise ValueError(f"{path}: cannot be read as an .npy array ({unreadable_reason(path, error)})") from error


def _npz_bytes(path: Path) -> int:
    """The size of an ``.npz`` archive's arrays, read from their headers (nothing is decompressed)."""
    total = 0
    try:
        with zipfile.ZipFile(path) as archive:
            for member in archive.namelist():
                with archive.open(member) as file:
                    version = np.lib.format.read_magic(file)
                    read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                                   else np.lib.format.read_array_header_2_0)
                    shape, _, dtype = read_header(file)  # the header only: no data is read
                    total += int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    except NPY_ERRORS as error:
        raise ValueError(f"{path}: cannot be read as an .npz archive ({unreadable_reason(path, error)})") from error
    return total


def _check_fits_in_memory(path: Path, n_bytes: int) -> None:
    """Refuse arrays larger than the usable share of the memory this process can still allocate, before loading."""
    limit = USABLE_SHARE * available_memory()
    if n_bytes > limit:
        raise ValueError(f"{path}: its arrays need {gib(n_bytes)}, more than the {gib(limit)} "
                         f"({USABLE_SHARE:.0%}) of the memory available; train from a subset, or from videos "
                         "through a frame store")


def _load_npy(path: Path) -> np.ndarray:
    try:
        return np.load(path, allow_pickle=False)
    except NPY_ERRORS as error:
        raise ValueError(f"{path}: cannot be read as an .npy array ({unreadable_reason(path, error)})") from error


def is_array_input(path: Path) -> bool:
    """Whether ``path`` holds trajectories as arrays (``.npz``, ``.npy``, or a folder of ``.npy`` files), not videos."""
    return path.suffix in ARRAY_SUFFIXES or (path.is_dir() and any(path.glob("*.npy")))


def split_trajectories(n: int, fraction: float, seed: int, names: Sequence[str]) -> tuple[list[int], list[int]]:
    """
    Indices of a seeded train / validation split of ``n`` trajectories (at least one of each where ``fraction > 0``).

    :param n: the number of trajectories
    :param fraction: share held out for validation (0: none)
    :param seed: seeds the split
    :param names: the trajectories' names, for messages
    :return: sorted train indices and validation indices
    """
    if not 0 <= fraction < 1:
        raise ValueError(f"the validation share (--val-fraction) must lie in [0, 1), not {fraction}")
    if n == 0:
        raise ValueError("no trajectories to split")
    if fraction == 0:
        return list(range(n)), []
    if n < 2:
        raise ValueError(f"{names[0]}: only one trajectory; a validation split needs two (or --val-fraction 0)")
    order = np.random.default_rng(seed).permutation(n)
    n_val = min(max(1, round(fraction * n)), n - 1)
    return sorted(order[n_val:].tolist()), sorted(order[:n_val].tolist())


def recorded_input(ranker_dir: str | os.PathLike) -> tuple[Path, int | None]:
    """
    The input a ranker was fitted on, as ``metrics.json`` records it: relative to the ranker directory (so that
    a ranker and its videos can be copied together), else the absolute path it had.

    :param ranker_dir: the ranker directory
    :return: the path and the number of trajectories found there at fitting time (``None`` if not recorded)
    :raises FileNotFoundError: neither path exists; the message names ``--expert``
    """
    ranker_dir = Path(ranker_dir)
    metrics_file = ranker_dir / "metrics.json"
    metrics = read_json_object(metrics_file, "a ranker's metrics") if metrics_file.is_file() else {}
    recorded = [metrics[k] for k in ("input", "input_absolute") if isinstance(metrics.get(k), str) and metrics[k]]
    if not recorded:
        raise ValueError(f"{ranker_dir}: the ranker does not record its training input; pass --expert")
    candidates = [ranker_dir / p if not Path(p).is_absolute() else Path(p) for p in recorded]
    for candidate in candidates:
        if candidate.exists():
            return candidate, metrics.get("input_trajectories")
    raise FileNotFoundError(
        f"{ranker_dir}: the expert data it was fitted on is not here (looked for "
        + " and ".join(str(c) for c in dict.fromkeys(candidates))
        + "); pass --expert with the expert videos or arrays for the discriminator")


def read_expert(path: str | os.PathLike, model: RewardModel, skip_bad: bool = False,
                selection: DatasetSelection | None = None) -> list[np.ndarray]:
    """
    Expert trajectories for a discriminator, as ``model`` takes them: arrays as they are; videos decoded with the
    model's saved preprocessing and encoded by its frozen encoder, if it has one. Still ends are kept even where
    the preprocessing trims them for ranking (``trim_idle``): a still end is the expert holding the goal, the very
    state ``D`` must count as the expert's.

    :param path: arrays (see :func:`load_trajectory_arrays`), a folder of videos or a LeRobot dataset
    :param model: the network the trajectories are for (a ranker or a discriminator)
    :param skip_bad: videos only: warn about bad files and go on without them
    :param selection: a LeRobot dataset's camera and episodes
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: expert data not found")
    if is_array_input(path):
        return load_trajectory_arrays(path)
    preprocessing = replace(model.preprocessing, trim_idle=None)
    frame_shape, hint = expected_frame_shape(model)
    frames, _, _ = read_trajectories(path, preprocessing, skip_bad=skip_bad, encoder=model.input_encoder,
                                     frame_shape=frame_shape, frame_shape_hint=hint, selection=selection)
    return frames


def expected_frame_shape(model: RewardModel) -> tuple[tuple[int, ...] | None, str]:
    """
    The ``(height, width, channels)`` that videos for ``model`` must decode to, and what to do about a video of
    another size; ``None`` where the model reads encoder features or non-image states.

    :param model: a fitted ranker or discriminator
    """
    spec = model.spec
    if model.input_encoder is not None or spec.kind != "image" or spec.layout != "hwc":
        return None, ""
    if model.preprocessing.size is not None:  # every video is resized to the model's size already
        return spec.shape, ""
    return spec.shape, ("the network reads frames at the size its ranker was fitted on (fit-ranker had no "
                        "--size): use videos of that size, or fit the ranker again with --size to resize them all")


def discriminator_expert_path(ranker_dir: str | os.PathLike, expert: str | None = None) -> tuple[Path, int | None]:
    """
    Where a discriminator beside a ranker takes its expert trajectories from: ``expert`` if given; else the
    input the ranker was fitted on (:func:`recorded_input`) or, where ``record-demos`` wrote the same episodes
    run on to the RL horizon beside it (``OUT/horizon/train`` for ``OUT/train``), those: holding the goal after
    success is then among the expert's states.

    :param ranker_dir: the ranker's directory
    :param expert: expert videos or arrays to use instead
    :return: the path, and the number of trajectories the ranker found in its input (``None``: not recorded, or
        ``expert`` given)
    """
    if expert is not None:
        return Path(expert), None
    path, expected = recorded_input(ranker_dir)
    recording = Recording.load(path.parent)
    horizon = path.parent / HORIZON_FOLDER / path.name
    if recording is not None and recording.horizon and horizon.is_dir():
        return horizon, expected
    return path, expected


def read_ranker_expert(ranker_dir: str | os.PathLike, ranker: RewardModel, expert: str | None = None,
                       selection: DatasetSelection | None = None) -> tuple[list[np.ndarray], Path]:
    """
    Expert trajectories for a discriminator beside a ranker (from :func:`discriminator_expert_path`), read as the
    ranker reads its input, still ends kept (:func:`read_expert`).

    :param ranker_dir: the ranker's directory
    :param ranker: the loaded ranker (or the head of its split)
    :param expert: expert videos or arrays to use instead
    :param selection: a LeRobot dataset ``expert``'s camera and episodes (default without ``expert``: those the
        ranker was fitted on, as its ``metrics.json`` records them)
    :return: the trajectories, and the path they were read from
    """
    path, expected = discriminator_expert_path(ranker_dir, expert)
    if expert is None and selection is None:
        metrics_file = Path(ranker_dir) / "metrics.json"
        if metrics_file.is_file():
            recorded = read_json_object(metrics_file, "a ranker's metrics").get("input_selection")
            selection = DatasetSelection.from_json(recorded) if isinstance(recorded, dict) else None
    frames = read_expert(path, ranker, selection=selection)
    if expected is not None and len(frames) != expected:
        warnings.warn(f"{path}: {len(frames)} expert trajectories, but the ranker was fitted on {expected}; pass "
                      "--expert if these are not the right ones", stacklevel=2)
    return frames, path
