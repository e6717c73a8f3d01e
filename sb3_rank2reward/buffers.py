"""Replay-buffer helpers: where the reward inputs of stored transitions are, relabelling, sampling."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields
from typing import Any

import numpy as np
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize
from stable_baselines3.her import HerReplayBuffer

from sb3_rank2reward.reward import LearnedReward, RewardTerms
from sb3_rank2reward.spaces import InputSpec

RELABEL_CHUNK_BYTES = 64 * 2**20  # a transposed view is copied this much at a time (64 MiB)
"""Stored states relabelled per pass where they must be copied first (images that SB3 stored transposed, or
goal-conditioned inputs, whose goals are encoded once per chunk)."""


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


class ScoredReplayBuffer(ReplayBuffer):
    """
    A replay buffer whose sampled transitions are scored with the current reward as they are drawn: the rewards
    of the slots a batch draws are rewritten by :attr:`score_slots` (which ``DiscriminatorCallback`` sets) right
    before SB3 reads them. Keeping every reward the learner trains on fresh then costs a batch's scoring per
    gradient step, whatever the buffer's size, instead of a pass over the whole buffer after each update of D.
    Without a scorer it is SB3's ``ReplayBuffer``. Pass it as ``replay_buffer_class=ScoredReplayBuffer``.

    A slot is scored once per scorer: drawn again before a new scorer is set, it keeps the reward that scorer gave
    it, so a D update's scoring costs at most one pass over the buffer (at 1M transitions and 2000 gradient steps
    of 256 between updates, 78% of the rows drawn). Setting :attr:`score_slots` (a new reward) marks every slot
    unscored, as does storing a transition in it. The slots a batch does not draw keep the reward they were last
    scored with: only what is sampled is current.
    """

    _score_slots: Callable[[np.ndarray], np.ndarray] | None = None
    _scored: np.ndarray | None = None  # per slot: holds the reward the current scorer gave it

    @property
    def score_slots(self) -> Callable[[np.ndarray], np.ndarray] | None:
        """``slots -> rewards`` of shape ``(len(slots), n_envs)``: the current reward of every transition of those
        slots. Set it again (even to the same function) whenever the reward changes: the scores are reused until
        then."""
        return self._score_slots

    @score_slots.setter
    def score_slots(self, scorer: Callable[[np.ndarray], np.ndarray] | None) -> None:
        self._score_slots = scorer
        self._scored = None if scorer is None else np.zeros(self.buffer_size, dtype=bool)

    def add(self, *args: Any, **kwargs: Any) -> None:
        if self._scored is not None:
            self._scored[self.pos] = False  # a new transition's reward is its collector's, not this scorer's
        super().add(*args, **kwargs)

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:
        if self._score_slots is not None and self._scored is not None:
            slots = np.unique(batch_inds)  # a slot drawn twice is scored once
            slots = slots[~self._scored[slots]]
            if len(slots):
                self.rewards[slots] = self._score_slots(slots)
                self._scored[slots] = True
        return super()._get_samples(batch_inds, env)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        # a saved buffer is data: the scorer is the callback's, set again on resume
        state.pop("_score_slots", None)
        state.pop("_scored", None)
        return state


def n_stored(buffer: ReplayBuffer) -> int:
    """How many time slots of the buffer hold transitions (each slot holds ``n_envs`` of them)."""
    return buffer.buffer_size if buffer.full else buffer.pos


class RewardInputBuffer:
    """
    Reward inputs of transitions, slot for slot beside a replay buffer, for rewards not computed from the
    observation (e.g. camera frames while the policy sees states).

    A goal-conditioned input (state and goal stacked) keeps each distinct goal once: an episode's transitions
    share their goal, so storing it with every transition would double the memory. A slot then holds its state
    and the index of its goal in a table, which grows (by doubling, never beyond the goals the buffer can
    hold) and drops the goals no stored transition refers to any more; :func:`relabel` encodes each goal once.

    Example:
        >>> import gymnasium as gym
        >>> from stable_baselines3.common.buffers import ReplayBuffer
        >>> box = gym.spaces.Box(-1, 1, (2,))
        >>> inputs = RewardInputBuffer(ReplayBuffer(4, box, box), InputSpec((3,), "vector", goal=True))
        >>> goal = np.ones(3)
        >>> for pos in range(4):
        ...     inputs.add(pos, [np.stack([np.full(3, pos), goal])])
        >>> inputs.slots(slice(0, 4)).shape, inputs.n_goals
        ((4, 1, 2, 3), 1)

    :param buffer: the replay buffer to mirror
    :param spec: the reward's input
    :param dtype: how the inputs are stored (default: uint8 for images, float32 for vectors); e.g. float16 for
        the features of a frozen encoder that rounds to it
    """

    FIRST_GOAL_ROWS = 64

    def __init__(self, buffer: ReplayBuffer, spec: InputSpec, dtype: np.dtype | type | None = None) -> None:
        if dtype is None:
            dtype = np.uint8 if spec.kind == "image" else np.float32
        self.buffer, self.spec = buffer, spec
        self.states = np.zeros((buffer.buffer_size, buffer.n_envs, *spec.shape), dtype=dtype)
        self.goal_ids: np.ndarray | None = None
        if spec.goal:
            self.goal_ids = np.zeros((buffer.buffer_size, buffer.n_envs), dtype=np.int64)
            self.goals = np.zeros((min(self.FIRST_GOAL_ROWS, self.max_goals), *spec.shape), dtype=dtype)
            self.n_goals = 0  # rows of ``goals`` in use
            self.current: list[int | None] = [None] * buffer.n_envs  # each sub-environment's last goal

    @property
    def max_goals(self) -> int:
        """The most goals that can be referred to at once: one per stored transition, and each env's newest."""
        return (self.buffer.buffer_size + 1) * self.buffer.n_envs

    @property
    def transition_bytes(self) -> int:
        """Bytes kept per transition: its state, and a goal input's index (the goal is its episode's, not counted)."""
        return self.states[0, 0].nbytes + (0 if self.goal_ids is None else self.goal_ids.itemsize)

    def add(self, pos: int, reward_inputs: list[np.ndarray]) -> None:
        """Store the inputs of the transitions that the replay buffer is about to write at ``pos``."""
        inputs = np.stack(reward_inputs)
        if self.goal_ids is None:
            self.states[pos] = inputs
            return
        self.states[pos] = inputs[:, 0]
        for env, goal in enumerate(inputs[:, 1]):
            self.goal_ids[pos, env] = self._goal_id(env, goal, pos)

    def _goal_id(self, env: int, goal: np.ndarray, pos: int) -> int:
        # its own goal of the last step, or another env's (one goal for all: kept once, not once per env)
        for last in dict.fromkeys([self.current[env], *self.current]):
            if last is not None and np.array_equal(self.goals[last], goal):
                self.current[env] = last
                return last
        if self.n_goals == len(self.goals):
            self._make_room(pos, env)
        self.goals[self.n_goals] = goal
        self.current[env] = self.n_goals
        self.n_goals += 1
        return self.n_goals - 1

    def _make_room(self, pos: int, env: int) -> None:
        """Drop the goals no transition refers to (nor any env's newest), then grow the table if still full."""
        assert self.goal_ids is not None
        stored = self.goal_ids[: n_stored(self.buffer)]
        referring = stored.copy()
        if pos < len(referring):  # being overwritten now: the slot's old goals (the envs before have their new one)
            referring[pos, env:] = -1
        live = np.union1d(referring[referring >= 0], [i for i in self.current if i is not None]).astype(np.int64)
        renumber = np.full(self.n_goals, -1, dtype=np.int64)
        renumber[live] = np.arange(len(live))
        # a goal dropped is only that of the slot being overwritten: -1 until the loop of add() writes its new one
        stored[...] = np.where(stored >= 0, renumber[np.maximum(stored, 0)], -1)
        self.current = [None if i is None else int(renumber[i]) for i in self.current]
        if len(live) > len(self.goals) // 2:  # keep at least half free: growth amortised over many episodes
            rows = np.zeros((min(2 * len(self.goals), self.max_goals), *self.spec.shape), dtype=self.goals.dtype)
            rows[: len(live)] = self.goals[live]
            self.goals = rows
        else:
            self.goals[: len(live)] = self.goals[live]
        self.n_goals = len(live)

    def slots(self, index: slice | np.ndarray) -> np.ndarray:
        """The inputs of the slots ``index``, shape ``(n, n_envs, *spec.input_shape)`` (a copy for goal inputs)."""
        if self.goal_ids is None:
            return self.states[index]
        return np.stack([self.states[index], self.goals[self.goal_ids[index]]], axis=2)

    def at(self, slots: np.ndarray, envs: np.ndarray) -> np.ndarray:
        """The inputs of the transitions ``(slots[i], envs[i])``, shape ``(n, *spec.input_shape)``."""
        if self.goal_ids is None:
            return self.states[slots, envs]
        return np.stack([self.states[slots, envs], self.goals[self.goal_ids[slots, envs]]], axis=1)

    def is_view(self, n: int) -> bool:
        """Whether the first ``n`` slots are read without a copy (goal inputs are stacked when read)."""
        return self.goal_ids is None

    def arrays(self) -> dict[str, np.ndarray]:
        """What a checkpoint keeps: the states, and for goal inputs each slot's goal index and the goals used."""
        if self.goal_ids is None:
            return {"reward_inputs": self.states}
        return {"reward_inputs": self.states, "reward_goal_ids": self.goal_ids,
                "reward_goals": self.goals[: self.n_goals]}

    def load_arrays(self, arrays: dict[str, np.ndarray], where: str) -> None:
        """
        Restore :meth:`arrays`' output (or, for goal inputs, the states and goals stacked per transition, as runs
        before goals were shared kept them).

        :param where: the checkpoint, named in errors
        """
        states = arrays["reward_inputs"]
        if self.goal_ids is not None and "reward_goal_ids" not in arrays:  # stacked: keep each distinct goal once
            self._check_shape(states, (*self.states.shape[:2], *self.spec.input_shape), where)
            self.states[...] = states[:, :, 0]
            self.n_goals, self.current = 0, [None] * self.buffer.n_envs
            self.goal_ids[...] = 0
            for pos in range(n_stored(self.buffer)):
                for env in range(self.buffer.n_envs):
                    self.goal_ids[pos, env] = self._goal_id(env, states[pos, env, 1], pos)
            self._continue_goals()
            return
        self._check_shape(states, self.states.shape, where)
        self.states[...] = states
        if self.goal_ids is not None:
            ids, goals = arrays["reward_goal_ids"], arrays["reward_goals"]
            self._check_shape(ids, self.goal_ids.shape, where)
            if len(goals) > self.max_goals or ids.max(initial=0) >= max(len(goals), 1):
                raise ValueError(f"{where}: saved goal indices do not match the {len(goals)} saved goals")
            self.goal_ids[...] = ids
            self.goals = np.zeros((max(len(goals), min(self.FIRST_GOAL_ROWS, self.max_goals)), *self.spec.shape),
                                  dtype=self.goals.dtype)
            self.goals[: len(goals)] = goals
            self.n_goals = len(goals)
            self._continue_goals()

    def _continue_goals(self) -> None:
        """After loading: each env's goal is that of the newest slot (the next step's goal is compared with it)."""
        assert self.goal_ids is not None
        newest = (self.buffer.pos - 1) % self.buffer.buffer_size
        stored = (self.buffer.full or self.buffer.pos > 0) and self.n_goals > 0
        self.current = [int(self.goal_ids[newest, env]) if stored else None for env in range(self.buffer.n_envs)]

    @staticmethod
    def _check_shape(array: np.ndarray, shape: tuple[int, ...], where: str) -> None:
        if array.shape != tuple(shape):
            raise ValueError(f"{where}: saved reward_inputs have shape {array.shape}, this run's buffer needs "
                             f"{tuple(shape)} (was buffer_size or n_envs changed?)")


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


class ObservationInputs:
    """
    The reward inputs of stored transitions where they are the replay buffer's next observations (no copy).

    :param buffer: the replay buffer
    :param spec: the reward's input (its Dict key, if any, picks the observation part)
    :param layout: how the next observations hold them (see :func:`observation_layout`)
    """

    def __init__(self, buffer: ReplayBuffer, spec: InputSpec, layout: str = "same") -> None:
        states = stored_observations(buffer, spec)
        self.states = np.moveaxis(states, -3, -1) if layout == "channels_first" else states

    def slots(self, index: slice | np.ndarray) -> np.ndarray:
        """The inputs of the slots ``index``, shape ``(n, n_envs, *spec.input_shape)``."""
        return self.states[index]

    def at(self, slots: np.ndarray, envs: np.ndarray) -> np.ndarray:
        """The inputs of the transitions ``(slots[i], envs[i])``, shape ``(n, *spec.input_shape)``."""
        return self.states[slots, envs]

    def is_view(self, n: int) -> bool:
        """Whether the first ``n`` slots are read without a copy (not if SB3 stored the images transposed)."""
        return bool(self.states[:n].flags.c_contiguous)


StoredInputs = RewardInputBuffer | ObservationInputs


def stored_inputs(buffer: ReplayBuffer, spec: InputSpec, reward_inputs: RewardInputBuffer | None,
                  layout: str = "same") -> StoredInputs:
    """Where the reward inputs of the stored transitions are: ``reward_inputs``, or the next observations."""
    return reward_inputs if reward_inputs is not None else ObservationInputs(buffer, spec, layout)


def stored_reward_inputs(buffer: ReplayBuffer, spec: InputSpec, reward_inputs: RewardInputBuffer | None,
                         layout: str = "same") -> np.ndarray:
    """
    The reward inputs of all stored transitions, shape ``(n_stored, n_envs, *spec.input_shape)``: a view, but
    a copy for goal-conditioned inputs kept beside the buffer (their goals are stored once per episode).

    :param buffer: the replay buffer
    :param spec: the reward's input (its Dict key, if any, picks the observation part)
    :param reward_inputs: where the inputs are kept when they are not the next observations
    :param layout: how the next observations hold them (see :func:`observation_layout`)
    """
    return stored_inputs(buffer, spec, reward_inputs, layout).slots(slice(0, n_stored(buffer)))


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

    def fill(self, n: int, inputs: StoredInputs, reward_fn: LearnedReward) -> np.ndarray:
        """The terms of the first ``n`` slots of ``inputs``, computing (once) those not recorded."""
        self.fill_slots(np.flatnonzero(~self.known[:n]), inputs, reward_fn)
        return self.terms[:n]

    def fill_slots(self, slots: np.ndarray, inputs: StoredInputs, reward_fn: LearnedReward) -> np.ndarray:
        """The terms of ``slots`` of ``inputs``, computing (once) those not recorded."""
        spec = reward_fn.spec
        assert spec is not None  # only learned rewards have ranking terms
        missing = slots[~self.known[slots]]
        if len(missing):
            flat = inputs.slots(missing).reshape(-1, *spec.input_shape)
            self.terms[missing] = reward_fn.ranking_term(flat).reshape(len(missing), -1)
            self.known[missing] = True
        return self.terms[slots]


def score_slots(
    buffer: ReplayBuffer,
    reward_fn: LearnedReward,
    slots: np.ndarray,
    reward_inputs: RewardInputBuffer | None = None,
    ranking: RankingCache | None = None,
    layout: str = "same",
) -> RewardTerms:
    """
    The current reward of every transition of the buffer's ``slots`` (all sub-environments), in one batched pass:
    what :func:`relabel` writes for the whole buffer, for those slots alone.

    :param buffer: the replay buffer
    :param reward_fn: the current reward
    :param slots: stored time slots (each holds ``n_envs`` transitions)
    :param reward_inputs: the reward inputs, when they are not the next observations
    :param ranking: cached ranking terms (then only the discriminator is evaluated)
    :param layout: how the next observations hold the inputs (see :func:`observation_layout`)
    :return: the reward terms, flat (``len(slots) * n_envs`` values, slot by slot)
    """
    spec = reward_fn.spec
    assert spec is not None  # only learned rewards are scored
    inputs = stored_inputs(buffer, spec, reward_inputs, layout)
    known = None
    if ranking is not None and reward_fn.ranker is not None:
        known = ranking.fill_slots(slots, inputs, reward_fn).reshape(-1)
    if isinstance(inputs, RewardInputBuffer) and inputs.goal_ids is not None:
        used, goal_index = np.unique(inputs.goal_ids[slots].reshape(-1), return_inverse=True)
        return reward_fn.terms_with_goals(inputs.states[slots].reshape(-1, *spec.shape), inputs.goals[used],
                                          goal_index, ranking=known)
    flat = np.ascontiguousarray(inputs.slots(slots)).reshape(-1, *spec.input_shape)
    return reward_fn(flat, what="replay buffer next states", ranking=known, check=False)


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
    n = n_stored(buffer)
    if n == 0:
        return None
    inputs = stored_inputs(buffer, spec, reward_inputs, layout)
    known = None if ranking is None or reward_fn.ranker is None else ranking.fill(n, inputs, reward_fn).reshape(-1)
    # Inputs that must be copied first (images SB3 stored transposed, goals kept once per episode) are
    # relabelled a chunk of slots at a time, not the whole buffer at once.
    shared_goals = isinstance(inputs, RewardInputBuffer) and inputs.goal_ids is not None
    if shared_goals:  # states a chunk at a time, each chunk's goals encoded once (not once per transition)
        step = max(1, RELABEL_CHUNK_BYTES // inputs.states[0].nbytes)
    else:
        step = n if inputs.is_view(n) else max(1, RELABEL_CHUNK_BYTES // inputs.slots(slice(0, 1)).nbytes)
    parts = []
    for start in range(0, n, step):
        stop = min(start + step, n)
        rows = slice(start * buffer.n_envs, stop * buffer.n_envs)
        ranking_terms = None if known is None else known[rows]
        # every stored input was validated when the wrapper scored it at collection time
        if shared_goals:
            assert isinstance(inputs, RewardInputBuffer) and inputs.goal_ids is not None
            used, goal_index = np.unique(inputs.goal_ids[start:stop].reshape(-1), return_inverse=True)
            parts.append(reward_fn.terms_with_goals(inputs.states[start:stop].reshape(-1, *spec.shape),
                                                    inputs.goals[used], goal_index, ranking=ranking_terms))
        else:
            chunk = np.ascontiguousarray(inputs.slots(slice(start, stop))).reshape(-1, *spec.input_shape)
            parts.append(reward_fn(chunk, what="replay buffer next states", ranking=ranking_terms, check=False))
    terms = parts[0] if len(parts) == 1 else RewardTerms(*(np.concatenate([getattr(p, f.name) for p in parts])
                                                           for f in fields(RewardTerms)))
    buffer.rewards[:n] = terms.reward.reshape(n, buffer.n_envs)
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
    inputs, stored = stored_inputs(buffer, spec, reward_inputs, layout), n_stored(buffer)
    if recent is not None and recent < stored * buffer.n_envs:
        slots = -(-recent // buffer.n_envs)
        # the newest slot is the one before ``pos``, in a buffer that has wrapped too
        chosen = (buffer.pos - 1 - rng.integers(0, slots, size=n)) % stored
        return inputs.at(chosen, rng.integers(0, buffer.n_envs, size=n))
    # index (slot, sub-environment) pairs as a flattened view would, without flattening (a copy, if transposed)
    flat = rng.integers(0, stored * buffer.n_envs, size=n)
    return inputs.at(flat // buffer.n_envs, flat % buffer.n_envs)
