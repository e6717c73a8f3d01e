"""Replay-buffer helpers: where the reward inputs of stored transitions are, relabelling, sampling."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.her import HerReplayBuffer

from sb3_rank2reward.reward import LearnedReward, RewardTerms
from sb3_rank2reward.spaces import InputSpec

RELABEL_CHUNK_BYTES = 64 * 2**20  # a transposed view is copied this much at a time (64 MiB)
"""Stored states relabelled per pass where they must be copied first (images that SB3 stored transposed)."""


def check_relabel_support(buffer: ReplayBuffer) -> None:
    """Refuse replay buffers whose stored rewards cannot be rewritten from stored next states."""
    name = type(buffer).__name__
    if isinstance(buffer, HerReplayBuffer):
        raise ValueError(f"{name} recomputes rewards from goals when it samples; it cannot hold a learned reward "
                         "that changes over time. Use a plain ReplayBuffer")
    if getattr(buffer, "optimize_memory_usage", False):
        raise ValueError("optimize_memory_usage=True stores next states by overwriting the next slot, so the final "
                         "state of an episode is lost and rewards cannot be recomputed from it. "
                         "Use optimize_memory_usage=False")
    if not isinstance(buffer, (ReplayBuffer, DictReplayBuffer)):
        raise ValueError(f"unsupported replay buffer {name}")


def n_stored(buffer: ReplayBuffer) -> int:
    """How many time slots of the buffer hold transitions (each slot holds ``n_envs`` of them)."""
    return buffer.buffer_size if buffer.full else buffer.pos


class RewardInputBuffer:
    """
    Reward inputs of transitions, slot for slot beside a replay buffer, for rewards not computed from the
    observation (e.g. camera frames while the policy sees states).

    :param buffer: the replay buffer to mirror
    :param spec: the reward's input
    :param dtype: how the inputs are stored (default: uint8 for images, float32 for vectors); e.g. float16 for
        the features of a frozen encoder that rounds to it
    """

    def __init__(self, buffer: ReplayBuffer, spec: InputSpec, dtype: np.dtype | type | None = None) -> None:
        if dtype is None:
            dtype = np.uint8 if spec.kind == "image" else np.float32
        self.states = np.zeros((buffer.buffer_size, buffer.n_envs, *spec.input_shape), dtype=dtype)
        self.spec = spec

    def add(self, pos: int, reward_inputs: list[np.ndarray]) -> None:
        """Store the inputs of the transitions that the replay buffer is about to write at ``pos``."""
        self.states[pos] = np.stack(reward_inputs)


def stored_observations(buffer: ReplayBuffer, spec: InputSpec) -> np.ndarray:
    """The next observations (or their Dict key's part) of every slot of the buffer, as SB3 stores them."""
    next_obs = buffer.next_observations
    return next_obs[spec.key] if spec.key is not None else next_obs


def observation_layout(buffer: ReplayBuffer, spec: InputSpec) -> str | None:
    """
    How the buffer's next observations hold the reward's inputs: ``"same"``; ``"channels_first"`` where SB3's
    ``VecTransposeImage`` stored channels-last images channels first; ``None`` where they cannot be the inputs
    (another shape: a wrapper around the reward's wrapper changes the observations).
    """
    shape = stored_observations(buffer, spec).shape[2:]
    if shape == spec.input_shape:
        return "same"
    if spec.kind == "image" and spec.layout == "hwc" and shape == spec.channels_first_shape:
        return "channels_first"
    return None


def stored_reward_inputs(buffer: ReplayBuffer, spec: InputSpec, reward_inputs: RewardInputBuffer | None,
                         layout: str = "same") -> np.ndarray:
    """
    The reward inputs of all stored transitions, shape ``(n_stored, n_envs, *spec.input_shape)`` (a view, no copy).

    :param buffer: the replay buffer
    :param spec: the reward's input (its Dict key, if any, picks the observation part)
    :param reward_inputs: where the inputs are kept when they are not the next observations
    :param layout: how the next observations hold them (see :func:`observation_layout`)
    """
    n = n_stored(buffer)
    if reward_inputs is not None:
        return reward_inputs.states[:n]
    states = stored_observations(buffer, spec)[:n]
    return np.moveaxis(states, -3, -1) if layout == "channels_first" else states


class RankingCache:
    """
    The ranking term ``log p_RF(s')`` of every stored transition, slot for slot beside a replay buffer. The
    ranker is frozen, so a transition's term never changes: relabelling then only runs the discriminator.

    :param buffer: the replay buffer to mirror
    """

    def __init__(self, buffer: ReplayBuffer) -> None:
        self.terms = np.zeros((buffer.buffer_size, buffer.n_envs), dtype=np.float32)
        self.known = np.zeros(buffer.buffer_size, dtype=bool)

    def add(self, pos: int, terms: list[float]) -> None:
        """Record the terms the wrapper computed for the transitions about to be written at ``pos``."""
        self.terms[pos] = terms
        self.known[pos] = True

    def fill(self, states: np.ndarray, reward_fn: LearnedReward) -> np.ndarray:
        """The terms of the first ``len(states)`` slots, computing (once) those not recorded."""
        n, spec = len(states), reward_fn.spec
        assert spec is not None  # only learned rewards have ranking terms
        missing = np.flatnonzero(~self.known[:n])
        if len(missing):
            flat = states[missing].reshape(-1, *spec.input_shape)
            self.terms[missing] = reward_fn.ranking_term(flat).reshape(len(missing), -1)
            self.known[missing] = True
        return self.terms[:n]


def relabel(
    buffer: ReplayBuffer,
    reward_fn: LearnedReward,
    reward_inputs: RewardInputBuffer | None = None,
    ranking: RankingCache | None = None,
    layout: str = "same",
) -> RewardTerms | None:
    """
    Rewrite every stored reward with the current reward function of the stored next state, in one batched pass.

    :param buffer: the replay buffer (rewritten in place)
    :param reward_fn: the current reward
    :param reward_inputs: the reward inputs, when they are not the next observations
    :param ranking: cached ranking terms (then only the discriminator is evaluated)
    :param layout: how the next observations hold the inputs (see :func:`observation_layout`)
    :return: the new reward terms, flat, or ``None`` if the buffer is empty
    """
    spec = reward_fn.spec
    assert spec is not None  # only learned rewards are relabelled
    states = stored_reward_inputs(buffer, spec, reward_inputs, layout)
    if len(states) == 0:
        return None
    known = None if ranking is None or reward_fn.ranker is None else ranking.fill(states, reward_fn).reshape(-1)
    # A transposed view is copied a chunk of slots at a time, not the whole buffer at once.
    slot_bytes = states[0].nbytes
    step = len(states) if states.flags.c_contiguous else max(1, RELABEL_CHUNK_BYTES // slot_bytes)
    parts = []
    for start in range(0, len(states), step):
        chunk = np.ascontiguousarray(states[start:start + step]).reshape(-1, *spec.input_shape)
        rows = slice(start * buffer.n_envs, start * buffer.n_envs + len(chunk))
        # every stored input was validated when the wrapper scored it at collection time
        parts.append(reward_fn(chunk, what="replay buffer next states", ranking=None if known is None else known[rows],
                               check=False))
    terms = parts[0] if len(parts) == 1 else RewardTerms(*(np.concatenate([getattr(p, f.name) for p in parts])
                                                           for f in fields(RewardTerms)))
    buffer.rewards[: len(states)] = terms.reward.reshape(len(states), buffer.n_envs)
    return terms


def sample_reward_inputs(
    buffer: ReplayBuffer,
    spec: InputSpec,
    reward_inputs: RewardInputBuffer | None,
    n: int,
    rng: np.random.Generator,
    recent: int | None = None,
    layout: str = "same",
) -> np.ndarray:
    """
    ``n`` reward inputs drawn uniformly from the stored transitions, shape ``(n, *spec.input_shape)``.

    :param recent: draw from the most recent this many transitions only (counted over sub-environments, rounded
        up to whole time slots); default: from all of them
    :param layout: how the next observations hold the inputs (see :func:`observation_layout`)
    """
    states = stored_reward_inputs(buffer, spec, reward_inputs, layout)
    if recent is not None and recent < states.shape[0] * buffer.n_envs:
        slots = -(-recent // buffer.n_envs)
        # the newest slot is the one before ``pos``, in a buffer that has wrapped too
        chosen = (buffer.pos - 1 - rng.integers(0, slots, size=n)) % len(states)
        return states[chosen, rng.integers(0, buffer.n_envs, size=n)]
    # index (slot, sub-environment) pairs as a flattened view would, without flattening (a copy, if transposed)
    flat = rng.integers(0, len(states) * buffer.n_envs, size=n)
    return states[flat // buffer.n_envs, flat % buffer.n_envs]
