"""What a reward network takes as input: an :class:`InputSpec`, and the checks that guard it."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np

IMAGE_CHANNELS = (1, 3, 4)


@dataclass(frozen=True)
class InputSpec:
    """
    Shape and kind of the states a reward network scores.

    Example:
        >>> InputSpec((84, 84, 3), "image", layout="hwc", goal=True).input_shape
        (2, 84, 84, 3)
        >>> InputSpec((3,), "vector", key="state").select({"state": [0.0, 1.0, 2.0]})
        array([0., 1., 2.])

    :param shape: shape of one state, without the batch dimension
    :param kind: ``"vector"`` (float features) or ``"image"`` (uint8 pixels)
    :param layout: for images, ``"hwc"`` or ``"chw"``; ``None`` for vectors
    :param key: the key of a Dict observation the states come from, or ``None``
    :param goal: goal-conditioned: each input is a state and a goal stacked, ``(2, *shape)``
    """

    shape: tuple[int, ...]
    kind: str
    layout: str | None = None
    key: str | None = None
    goal: bool = False

    def __post_init__(self) -> None:
        if self.kind not in ("vector", "image"):
            raise ValueError(f"kind must be 'vector' or 'image', not {self.kind!r}")
        if self.kind == "image":
            if self.layout not in ("hwc", "chw"):
                raise ValueError(f"an image needs layout 'hwc' or 'chw', not {self.layout!r}")
            if not (len(self.shape) == 3):
                raise ValueError(f"an image state has 3 dimensions, got shape {self.shape}")

    @property
    def input_shape(self) -> tuple[int, ...]:
        """Shape of one network input: ``shape``, or ``(2, *shape)`` (state, goal) when goal-conditioned."""
        return (2, *self.shape) if self.goal else self.shape

    def with_goal(self) -> InputSpec:
        """The goal-conditioned version of this spec."""
        return InputSpec(self.shape, self.kind, self.layout, self.key, goal=True)

    @property
    def channels_first_shape(self) -> tuple[int, int, int]:
        """Image shape as (C, H, W)."""
        if not (self.kind == "image"):
            raise ValueError("only images have channels")
        h_w_c = self.shape if self.layout == "hwc" else (self.shape[1], self.shape[2], self.shape[0])
        return (h_w_c[2], h_w_c[0], h_w_c[1])

    def to_json(self) -> dict[str, Any]:
        """The spec as JSON data."""
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> InputSpec:
        """Rebuild a spec from :meth:`to_json`'s data."""
        return cls(shape=tuple(data["shape"]), kind=data["kind"], layout=data.get("layout"), key=data.get("key"),
                   goal=bool(data.get("goal", False)))

    @classmethod
    def from_example(cls, state: np.ndarray, key: str | None = None) -> InputSpec:
        """Infer the spec from one state: uint8 arrays of 3 dimensions are images, the rest vectors."""
        state = np.asarray(state)
        if state.dtype == np.uint8 and state.ndim == 3:
            if state.shape[-1] in IMAGE_CHANNELS:
                layout = "hwc"
            elif state.shape[0] in IMAGE_CHANNELS:
                layout = "chw"
            else:
                raise ValueError(f"uint8 state of shape {state.shape} is neither HWC nor CHW (1, 3 or 4 channels)")
            return cls(shape=tuple(state.shape), kind="image", layout=layout, key=key)
        if not np.issubdtype(state.dtype, np.number) or state.dtype == np.uint8:
            raise ValueError(f"a state must be float features or a uint8 image (HWC or CHW), got dtype {state.dtype}")
        return cls(shape=tuple(state.shape), kind="vector", key=key)

    def check_batch(self, states: np.ndarray, what: str = "states") -> None:
        """
        Raise ``ValueError`` unless ``states`` is a batch of valid states for this spec.

        :param states: array of shape ``(batch, *input_shape)``
        :param what: how to name the array in the error message
        """
        # one state: the message names the batch axis it lacks (a goal spec's (2, ...) is read as state and goal)
        if states.shape == self.input_shape and not self.goal:
            raise ValueError(f"{what}: expected a batch of shape (batch, {', '.join(map(str, self.input_shape))}); "
                             f"got one state of shape {states.shape}: add a batch axis (states[None])")
        if states.shape[1:] != self.input_shape:
            raise ValueError(f"{what} have shape {states.shape[1:]} per state, the network expects "
                             f"{self.input_shape}" + (" (state and goal stacked)" if self.goal else ""))
        if self.kind == "image":
            if states.dtype != np.uint8:
                raise ValueError(f"{what} must be uint8 images, got dtype {states.dtype}")
        else:
            if not np.issubdtype(states.dtype, np.floating) and not np.issubdtype(states.dtype, np.integer):
                raise ValueError(f"{what} must be numeric state vectors, got dtype {states.dtype}")
            if np.issubdtype(states.dtype, np.floating) and not np.isfinite(states).all():
                bad = int(np.argwhere(~np.isfinite(states).reshape(len(states), -1).all(axis=1))[0, 0])
                raise ValueError(f"{what} contain NaN or infinite values (first at index {bad})")

    def check_space(self, space: gym.Space, what: str = "observation space") -> None:
        """
        Raise ``ValueError`` unless ``space`` yields states this spec accepts.

        :param space: the environment's observation space (a Dict space is indexed by ``key``)
        :param what: how to name the space in the error message
        """
        if isinstance(space, gym.spaces.Dict):
            if self.key is None:
                raise ValueError(f"{what} is a Dict {list(space.spaces)}, but the network was trained on plain arrays")
            if self.key not in space.spaces:
                raise ValueError(f"{what} has no key {self.key!r} (keys: {list(space.spaces)})")
            space, what = space.spaces[self.key], f"{what}[{self.key!r}]"
        elif self.key is not None:
            raise ValueError(f"the network was trained on key {self.key!r} of a Dict observation; {what} is {space}")
        if not isinstance(space, gym.spaces.Box):
            raise ValueError(f"{what} must be a Box, got {space}")
        if tuple(space.shape) != self.shape:
            raise ValueError(f"{what} has shape {space.shape}, the network was trained on {self.shape}")
        if self.kind == "image" and space.dtype != np.uint8:
            raise ValueError(f"{what} has dtype {space.dtype}, the network was trained on uint8 images")
        if self.kind == "vector" and space.dtype == np.uint8 and len(self.shape) == 3:
            raise ValueError(f"{what} holds uint8 images, the network was trained on state vectors")

    def select(self, observation: Any) -> np.ndarray:
        """Pick the network's input out of an observation (the Dict key, if any)."""
        return np.asarray(observation[self.key] if self.key is not None else observation)
