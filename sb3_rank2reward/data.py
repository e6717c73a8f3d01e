"""Expert trajectories given as arrays: validation with clear errors, and flattening into a set of frames."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from sb3_rank2reward.spaces import InputSpec

Trajectories = Sequence[np.ndarray] | Sequence[Mapping[str, np.ndarray]]


def as_trajectories(
    trajectories: Trajectories | np.ndarray,
    key: str | None = None,
    min_length: int = 2,
    what: str = "expert trajectories",
) -> tuple[list[np.ndarray], InputSpec]:
    """
    Check a set of expert trajectories and return them as a list of arrays with their common spec.

    :param trajectories: one array ``(T, *state_shape)`` per trajectory (or a stacked array
        ``(N, T, *state_shape)``), or one dict of arrays per trajectory, of which ``key`` is used
    :param key: the key of Dict observations to use
    :param min_length: the fewest frames a trajectory may have
    :param what: how to name the data in error messages
    :return: the trajectories and the :class:`InputSpec` they share
    """
    if isinstance(trajectories, np.ndarray):
        if trajectories.ndim < 2:
            raise ValueError(f"{what}: a stacked array must have shape (N, T, *state_shape), got {trajectories.shape}")
        trajectories = list(trajectories)
    if len(trajectories) == 0:
        raise ValueError(f"{what}: the set is empty, at least one trajectory is needed")
    arrays: list[np.ndarray] = []
    spec: InputSpec | None = None
    for i, trajectory in enumerate(trajectories):
        name = f"{what}[{i}]"
        array = _select(trajectory, key, name)
        if array.ndim < 2:
            raise ValueError(f"{name}: expected shape (T, *state_shape), got {array.shape}")
        if len(array) < min_length:
            raise ValueError(f"{name} has {len(array)} frame(s); a trajectory needs at least {min_length} to rank")
        try:
            this_spec = InputSpec.from_example(array[0], key=key)
        except ValueError as error:
            raise ValueError(f"{name}: {error}") from error
        if spec is None:
            spec = this_spec
        elif this_spec != spec:
            raise ValueError(f"{name} has states of shape {array.shape[1:]} and dtype {array.dtype}, "
                             f"but {what}[0] has shape {spec.shape} ({spec.kind})")
        spec.check_batch(array, what=name)
        arrays.append(array)
    assert spec is not None
    return arrays, spec


def _select(trajectory: Any, key: str | None, name: str) -> np.ndarray:
    if isinstance(trajectory, Mapping):
        if key is None:
            raise ValueError(f"{name} is a dict with keys {list(trajectory)}; say which one to use with key=")
        if key not in trajectory:
            raise ValueError(f"{name} has no key {key!r} (keys: {list(trajectory)})")
        return np.asarray(trajectory[key])
    if key is not None:
        raise ValueError(f"{name} is an array, but key={key!r} was given")
    return np.asarray(trajectory)


def stack_frames(trajectories: Sequence[np.ndarray]) -> np.ndarray:
    """All frames of all trajectories, as one array ``(sum T_i, *state_shape)``."""
    return np.concatenate(list(trajectories), axis=0)
