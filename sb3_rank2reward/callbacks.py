"""``DiscriminatorCallback``: retrains D during RL and keeps every reward the learner trains on fresh."""

from __future__ import annotations

import json
import time
import warnings
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import TrainFreq
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

from sb3_rank2reward.buffers import (
    RankingCache,
    RewardInputBuffer,
    ScoredReplayBuffer,
    check_relabel_support,
    n_stored,
    observation_layout,
    relabel,
    sample_reward_inputs,
    score_slots,
    stored_reward_inputs,
)
from sb3_rank2reward.checks import check_non_negative_int, check_positive_int
from sb3_rank2reward.data import Trajectories
from sb3_rank2reward.discriminator import (
    DiscriminatorTrainer,
    ExpertSampler,
    check_grad_penalty,
    check_penalty_applies,
    check_pu_applies,
    check_pu_prior,
)
from sb3_rank2reward.reward import LearnedReward, RewardTerms
from sb3_rank2reward.serialization import reading_checkpoint_file
from sb3_rank2reward.wrappers import DISC_KEY, RANKING_KEY, REWARD_INPUT_KEY, Rank2RewardVecWrapper, Rank2RewardWrapper

ON_POLICY_WINDOW = 100_000  # an on-policy learner keeps no buffer: the states D's negatives come from, by default
FRESHNESS = ("auto", "buffer", "sample", "collection")
"""How an off-policy learner's rewards are kept current after each update of D: ``"buffer"``, every stored
reward is rewritten; ``"sample"``, each batch is scored as it is drawn (needs a :class:`ScoredReplayBuffer`);
``"auto"``, whichever scores fewer transitions until the next update (``"buffer"`` without a
:class:`ScoredReplayBuffer`). ``"collection"`` keeps them current in no way: each reward stays the one the
wrapper computed when its transition was collected, as in the paper's authors' code, so older transitions keep
the rewards of older D's (for comparing with that recipe only)."""
STATS_SLOTS = 4096  # with scoring at sample time, the logged spreads of the terms come from this many slots


class RewardLink:
    """
    Where a training environment computes its learned reward, and how to reach it.

    ``reward_fn`` is a main-process object; ``push_disc`` copies new discriminator weights to every other copy
    (sub-environments of a ``SubprocVecEnv``, or wrappers given distinct discriminators).

    :param env: the learner's vectorised environment
    :param reward_fn: the main-process reward to train (default: the first sub-environment's; with a
        ``SubprocVecEnv`` that is a copy, so pass the one other parts of the program use, e.g. an evaluation env).
        With ``Rank2RewardVecWrapper`` only its own reward may be given
    """

    def __init__(self, env: VecEnv, reward_fn: LearnedReward | None = None) -> None:
        self.vec_wrapper = _find_vec_wrapper(env)
        if self.vec_wrapper is not None:
            if any(env.env_is_wrapped(Rank2RewardWrapper)):
                raise ValueError("both Rank2RewardVecWrapper and Rank2RewardWrapper are applied: use one of them")
            if reward_fn is not None and reward_fn is not self.vec_wrapper.reward_fn:
                # the vec wrapper's reward is the one trained: another one would stay as it is
                raise ValueError("reward_fn= is not used with Rank2RewardVecWrapper: its reward is computed in this "
                                 "process, and that one is trained; leave reward_fn out, or pass the same object "
                                 "as the wrapper's reward=")
            self.reward_fn: LearnedReward = self.vec_wrapper.reward_fn
            self.copies: list[LearnedReward] = []
            self.inputs_are_observations = True
            self.in_process = True
            return
        if not all(env.env_is_wrapped(Rank2RewardWrapper)):
            raise ValueError("the learner's environment computes no learned reward: wrap every sub-environment in "
                             "Rank2RewardWrapper, or the VecEnv in Rank2RewardVecWrapper")
        copies = env.get_attr("reward_fn")  # the objects themselves in-process, unpickled copies from subprocesses
        self.reward_fn = copies[0] if reward_fn is None else reward_fn
        for other in copies:
            mine = (self.reward_fn.method, self.reward_fn.alpha, self.reward_fn.disc_logit_floor)
            theirs = (other.method, other.alpha, other.disc_logit_floor)
            if theirs != mine:
                raise ValueError("sub-environments use different rewards (method, alpha, disc_logit_floor): "
                                 f"{mine} vs {theirs}")
        self.env = env
        self.in_process = isinstance(env.unwrapped, DummyVecEnv)
        self.stale = [i for i, r in enumerate(copies) if not self.in_process or r.disc is not self.reward_fn.disc]
        self.inputs_are_observations = all(env.get_attr("reward_input_is_observation"))

    def push_disc(self) -> None:
        """Copy the main-process discriminator's weights into the copies that do not share it."""
        if self.vec_wrapper is None and self.stale:
            disc = self.reward_fn.disc
            assert disc is not None  # only rewards with a discriminator are updated
            state = {k: v.clone() for k, v in disc.state_dict().items()}
            self.env.env_method("load_discriminator_state", state, indices=self.stale)


def _find_vec_wrapper(env: VecEnv) -> Rank2RewardVecWrapper | None:
    while isinstance(env, VecEnvWrapper):
        if isinstance(env, Rank2RewardVecWrapper):
            return env
        env = env.venv
    return None


class DiscriminatorCallback(BaseCallback):
    """
    Retrain the discriminator every ``train_freq`` environment steps and keep the rewards fresh.

    - Off-policy learners (SAC, TD3, DDPG, TQC, DQN, and SBX's): after each update, every reward in the replay
      buffer is recomputed from its stored next state, in ``on_rollout_end``, which SB3 calls right before
      ``train()``; so every gradient step sees the current reward. With a :class:`ScoredReplayBuffer` and a
      buffer larger than what the learner samples before the next update, each batch is scored as it is drawn
      instead (``freshness``): the same rewards, at a cost that does not grow with the buffer. The frozen ranker's
      terms are kept beside the buffer, so either way only the discriminator runs. Negatives are drawn uniformly
      from the whole buffer, as in the authors' code, or from its most recent ``policy_window`` transitions.
    - On-policy learners (PPO, A2C): returns are computed before ``on_rollout_end``, so the update happens
      there and the new D shapes the next rollout. Negatives come from the last ``policy_window`` states.

    Logs ``r2r/disc_loss``, ``r2r/disc_acc_expert``, ``r2r/disc_acc_policy``, ``r2r/ranking_term``,
    ``r2r/disc_term``, ``r2r/reward`` and ``r2r/relabel_seconds`` through the model's logger, and (off-policy)
    the spreads of both terms over the buffer at each relabel, ``r2r/ranking_term_std`` and ``r2r/disc_term_std``.

    One callback may serve several ``learn()`` calls of a model (each counts its ``train_freq`` from its own
    start, as SB3 counts steps); given another model, or a model with another replay buffer, it starts afresh
    for it: a new optimiser for D and new buffers beside the replay buffer.

    Example:
        >>> import gymnasium as gym
        >>> from stable_baselines3 import SAC
        >>> from sb3_rank2reward import Discriminator, Rank2RewardWrapper, fit_ranker
        >>> from sb3_rank2reward.experts.pendulum import collect_pendulum_demos
        >>> expert_states = collect_pendulum_demos(n_episodes=2)["states"]  # the scripted expert's
        >>> ranker, _ = fit_ranker(expert_states, n_steps=20, progress_bar=False)
        >>> env = Rank2RewardWrapper(gym.make("Pendulum-v1"), ranker, Discriminator.like(ranker))
        >>> callback = DiscriminatorCallback(expert_states, train_freq=100, gradient_steps=2, batch_size=64)
        >>> model = SAC("MlpPolicy", env, learning_starts=100).learn(300, callback=callback)
        >>> callback.n_updates
        3

    :param expert: expert states (positives): trajectories as for ``fit_ranker``, or one array of frames
    :param train_freq: environment steps (summed over sub-environments) between updates
    :param gradient_steps: gradient steps per update
    :param batch_size: expert and policy states per gradient step (each)
    :param learning_starts: no update before this many environment steps
    :param learning_rate: Adam learning rate of D
    :param weight_decay: Adam weight decay of D
    :param use_mixup: mixup of expert and policy states
    :param grad_penalty: weight of D's gradient penalty (see :class:`DiscriminatorTrainer`; 0: none)
    :param pu_prior: train D as a positive-unlabeled classifier with this class prior, the share of policy states
        taken to look like the expert's (see :class:`DiscriminatorTrainer`; 0: none)
    :param policy_window: how many of the most recent policy states (summed over sub-environments) D's negatives
        are drawn from: the policy as it is now rather than as it was (the paper's ``d^pi``). Default: the
        whole replay buffer (off-policy), the last 100,000 states (on-policy)
    :param freshness: how the rewards are kept current, one of :data:`FRESHNESS`
    :param vice_final_frames: ``method="vice"`` only: positives are the last this many frames of each expert
        trajectory
    :param seed: seeds the sampling of batches
    :param reward_fn: the learned reward to train, if the training environment's is a copy of it (see
        :class:`RewardLink`); by default the training environment's own
    :param resume_from: a folder written by :meth:`save_state`: the optimiser, counters, sampling state and
        stored reward inputs of an interrupted run are restored when training starts (the discriminator's own
        weights and the replay buffer are restored by the caller)
    :param verbose: 1 prints a line per update
    """

    def __init__(
        self,
        expert: Trajectories | np.ndarray,
        train_freq: int = 2000,
        gradient_steps: int = 20,
        batch_size: int = 256,
        learning_starts: int = 0,
        learning_rate: float = 3e-4,
        weight_decay: float = 0.0,
        use_mixup: bool = False,
        grad_penalty: float = 0.0,
        pu_prior: float = 0.0,
        policy_window: int | None = None,
        freshness: str = "auto",
        vice_final_frames: int = 5,
        seed: int = 0,
        reward_fn: LearnedReward | None = None,
        resume_from: str | Path | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        # refused here, not at the first update train_freq steps into RL
        for name, value in (("train_freq", train_freq), ("gradient_steps", gradient_steps),
                            ("batch_size", batch_size), ("vice_final_frames", vice_final_frames)):
            check_positive_int(value, name)
        check_non_negative_int(learning_starts, "learning_starts")
        check_grad_penalty(grad_penalty)
        check_pu_prior(pu_prior, use_mixup)
        if policy_window is not None:
            check_positive_int(policy_window, "policy_window")
        if policy_window is not None and policy_window < batch_size:
            raise ValueError(f"policy_window must be at least batch_size ({batch_size}), not {policy_window}")
        if freshness not in FRESHNESS:
            raise ValueError(f"freshness must be one of {FRESHNESS}, not {freshness!r}")
        self.freshness = freshness
        self.given_reward_fn = reward_fn
        self.expert_source = expert
        self.train_freq = train_freq
        self.gradient_steps = gradient_steps
        self.batch_size = batch_size
        self.learning_starts = learning_starts
        self.trainer_kwargs: dict[str, Any] = dict(learning_rate=learning_rate, weight_decay=weight_decay,
                                                   use_mixup=use_mixup, grad_penalty=grad_penalty,
                                                   pu_prior=pu_prior, seed=seed)
        self.policy_window = policy_window
        self.vice_final_frames = vice_final_frames
        self.rng = np.random.default_rng(seed)
        self.n_updates = 0
        self.last_update_step = 0
        self.last_stats: dict[str, float] = {}  # D's loss and accuracies, averaged over its last update
        self.link: RewardLink | None = None
        self.memory: object = None  # the replay buffer (off-policy) or the model (on-policy) last trained with
        self.linked_env: VecEnv | None = None  # the training env of the last learn()
        self.expert: ExpertSampler | None = None
        if reward_fn is not None and reward_fn.uses_disc:  # bad expert data fail here, before any training
            self.expert = self._expert_sampler(reward_fn)
            assert reward_fn.disc is not None  # uses_disc
            check_penalty_applies(reward_fn.disc, grad_penalty)
            check_pu_applies(reward_fn.disc, pu_prior)
        self.trainer: DiscriminatorTrainer | None = None
        self.reward_inputs: RewardInputBuffer | None = None
        self.layout = "same"  # how the replay buffer's next observations hold the reward inputs
        self.unchecked: tuple[int, np.ndarray] | None = None  # (slot, reward inputs) of the last step, not compared
        # slots the buffer held before the callback watched it, and slots written since (the first are
        # overwritten once the second reach the buffer's size)
        self.unwatched_slots, self.watched_slots = 0, 0
        self.ranking: RankingCache | None = None
        self.recent: deque[np.ndarray] = deque(maxlen=ON_POLICY_WINDOW if policy_window is None else policy_window)
        self.resume_from = None if resume_from is None else Path(resume_from)

    @property
    def reward_fn(self) -> LearnedReward:
        """The learned reward the learner's environment computes (main-process copy)."""
        if self.link is None:
            raise RuntimeError("the callback is not initialised yet: call model.learn(callback=...)")
        return self.link.reward_fn

    @property
    def _replay_buffer(self) -> ReplayBuffer:
        """The off-policy learner's replay buffer."""
        model = self.model
        assert isinstance(model, OffPolicyAlgorithm)  # only used for off-policy learners
        buffer = model.replay_buffer
        assert buffer is not None  # learn() has set the model up
        return buffer

    def _init_callback(self) -> None:
        link = RewardLink(self.training_env, self.given_reward_fn)
        # learn(reset_num_timesteps=True), SB3's default, starts the count again: so does the update schedule
        self.last_update_step = min(self.last_update_step, self.model.num_timesteps)
        memory = self.model.replay_buffer if isinstance(self.model, OffPolicyAlgorithm) else self.model
        # the same reward: the same D, or the same env of other processes (whose reward_fn is a new copy each time)
        same_reward = self.link is not None and (link.reward_fn.disc is self.reward_fn.disc or (
            not link.in_process and self.training_env is self.linked_env))
        if same_reward and self.trainer is not None and memory is self.memory:
            return  # a further learn() call of the same model: keep the optimiser, the D trained, the stored inputs
        self.memory, self.linked_env = memory, self.training_env  # another model (or buffer) gets new side buffers
        self.link = link
        if self.given_reward_fn is None and link.reward_fn.uses_disc and not link.in_process:
            warnings.warn("the sub-environments run in other processes, so the discriminator trained is a copy of "
                          "the one given to their wrappers, which stays as it was: use callback.reward_fn.disc (to "
                          "save it, say), or pass reward_fn=LearnedReward(ranker, disc, ...) to train that object",
                          stacklevel=2)
        self.trainer, self.reward_inputs, self.layout, self.unchecked, self.ranking = None, None, "same", None, None
        self.recent.clear()  # another model's states
        self.off_policy = isinstance(self.model, OffPolicyAlgorithm)
        if self.off_policy:
            check_relabel_support(self._replay_buffer)
            if self.freshness == "sample" and not isinstance(self._replay_buffer, ScoredReplayBuffer):
                raise ValueError("freshness 'sample' scores each batch as it is drawn, which needs the learner's "
                                 "replay buffer to be a ScoredReplayBuffer: pass "
                                 "replay_buffer_class=ScoredReplayBuffer to the learner")
            self._set_scorer(False)
        reward_fn = link.reward_fn
        if not reward_fn.uses_disc:
            return  # ranking_only and env: D is not part of the reward, nothing to train or relabel
        spec = reward_fn.spec
        assert spec is not None  # a reward with a discriminator has an input
        if self.expert is None or self.expert.spec != spec:
            self.expert = self._expert_sampler(reward_fn)
        assert reward_fn.disc is not None  # uses_disc
        self.trainer = DiscriminatorTrainer(reward_fn.disc, **self.trainer_kwargs)
        watched = self.off_policy and link.inputs_are_observations
        layout = observation_layout(self._replay_buffer, spec) if watched else None
        if layout is not None:
            self.layout = layout
            # stored before the callback watched: unverified until overwritten (a resumed run's count is loaded)
            self.unwatched_slots = 0 if self.resume_from is not None else n_stored(self._replay_buffer)
            self.watched_slots = 0
        if self.off_policy and layout is None:
            buffer = self._replay_buffer
            # a resumed run restores the inputs from its checkpoint (below); any other filled buffer lacks them
            if self.resume_from is None and (buffer.pos > 0 or buffer.full):
                raise ValueError("the replay buffer already holds transitions whose reward inputs were not recorded" +
                                 (" (a wrapper around the reward's wrapper changes the observations)"
                                  if link.inputs_are_observations else "") + "; start with an empty buffer")
            self.reward_inputs = self._reward_input_buffer(reward_fn)
        if self.off_policy and reward_fn.ranker is not None:
            self.ranking = RankingCache(self._replay_buffer)
        if self.resume_from is not None:
            self._load_state(self.resume_from)
            self.resume_from = None
            if self.off_policy and self.freshness != "collection":  # rewards of the restored D, before any step
                relabel(self._replay_buffer, self.reward_fn, self.reward_inputs, self.ranking, self.layout)

    def _reward_input_buffer(self, reward_fn: LearnedReward) -> RewardInputBuffer:
        """Somewhere beside the replay buffer to keep the reward inputs the wrapper reports in ``info``."""
        model = reward_fn.input_model
        assert model is not None and reward_fn.spec is not None  # the reward has a discriminator
        return RewardInputBuffer(self._replay_buffer, reward_fn.spec, dtype=model.input_dtype)

    def _check_stored_observations(self) -> None:
        """
        Compare the next observations the replay buffer stored at the last step with the inputs the wrapper
        computed the reward from. Where they differ (a wrapper around the reward's wrapper changes the
        observations, e.g. ``NormalizeObservation``), the inputs are kept beside the buffer from then on: the
        slots stored before, which matched, are copied, and the last one is taken from the wrapper's ``info``.
        """
        if self.unchecked is None:
            return
        slot, inputs = self.unchecked
        self.unchecked = None
        self.watched_slots += 1
        spec = self.reward_fn.spec
        assert spec is not None  # a reward with a discriminator has an input
        stored = stored_reward_inputs(self._replay_buffer, spec, None, self.layout)
        if slot < len(stored) and np.array_equal(stored[slot], inputs.astype(stored.dtype, copy=False)):
            return
        if self.unwatched_slots and self.watched_slots < self._replay_buffer.buffer_size:
            raise ValueError(f"the replay buffer held {self.unwatched_slots} steps of transitions stored before "
                             "DiscriminatorCallback watched it, and a wrapper around Rank2RewardWrapper changes the "
                             "observations, so their reward inputs are not known: start with an empty buffer, or "
                             "pass the callback to every learn() call")
        kept = self._reward_input_buffer(self.reward_fn)
        n = n_stored(self._replay_buffer)
        kept.states[:n] = stored
        kept.states[slot] = inputs
        self.reward_inputs = kept
        if self.verbose:
            print("[r2r] the replay buffer's observations differ from the reward's inputs (a wrapper around "
                  "Rank2RewardWrapper changes them): keeping the inputs beside the buffer")

    def _expert_sampler(self, reward_fn: LearnedReward) -> ExpertSampler:
        """D's positives, checked against the reward's input."""
        assert reward_fn.spec is not None  # a reward with a discriminator has an input
        final = self.vice_final_frames if reward_fn.method == "vice" else None
        return ExpertSampler(self.expert_source, reward_fn.spec, final_frames=final)

    def save_state(self, folder: str | Path) -> None:
        """
        Write what a resumed run needs besides D's weights and the replay buffer: the optimiser, the counters,
        the sampling RNG, the reward inputs kept beside the buffer and the cached ranking terms.

        :param folder: an existing folder (files ``callback.json``, ``disc_optimizer.pt``, ``callback_arrays.npz``)
        """
        folder = Path(folder)
        meta = {"n_updates": self.n_updates, "last_update_step": self.last_update_step,
                "rng": self.rng.bit_generator.state, "last_stats": self.last_stats,
                "unwatched_slots": self.unwatched_slots, "watched_slots": self.watched_slots}
        (folder / "callback.json").write_text(json.dumps(meta))
        if self.trainer is None:
            return
        torch.save(self.trainer.optimizer.state_dict(), folder / "disc_optimizer.pt")
        arrays: dict[str, Any] = {}  # Any: np.savez's stubs type **kwds so that no array may be named allow_pickle
        arrays["trainer_rng"] = self.trainer.generator.get_state().numpy()  # mixup's and the penalty's draws
        if self.reward_inputs is not None:
            arrays.update(self.reward_inputs.arrays())
        if self.ranking is not None:
            arrays["ranking_terms"], arrays["ranking_known"] = self.ranking.terms, self.ranking.known
        if self.recent:
            arrays["recent"] = np.stack(self.recent)
        np.savez(folder / "callback_arrays.npz", **arrays)

    def _load_state(self, folder: Path) -> None:
        with reading_checkpoint_file(folder / "callback.json"):
            meta = json.loads((folder / "callback.json").read_text())
            self.n_updates, self.last_update_step = int(meta["n_updates"]), int(meta["last_update_step"])
            self.rng.bit_generator.state = meta["rng"]
            self.last_stats = dict(meta.get("last_stats", {}))
            self.unwatched_slots = int(meta.get("unwatched_slots", 0))
            self.watched_slots = int(meta.get("watched_slots", 0))
        if self.trainer is None:
            return
        with reading_checkpoint_file(folder / "disc_optimizer.pt"):
            self.trainer.optimizer.load_state_dict(torch.load(folder / "disc_optimizer.pt", weights_only=True))
        with reading_checkpoint_file(folder / "callback_arrays.npz"), \
                np.load(folder / "callback_arrays.npz", allow_pickle=False) as file:
            kept = "reward_inputs" in file or "side_states" in file
        if kept and self.off_policy and self.reward_inputs is None:  # kept by _check_stored_observations
            self.reward_inputs = self._reward_input_buffer(self.reward_fn)
        targets: tuple[tuple[str, np.ndarray | None], ...] = (
            ("ranking_terms", None if self.ranking is None else self.ranking.terms),
            ("ranking_known", None if self.ranking is None else self.ranking.known))
        with reading_checkpoint_file(folder / "callback_arrays.npz"), \
                np.load(folder / "callback_arrays.npz", allow_pickle=False) as file:
            arrays = {name: file[name] for name, target in targets if target is not None}
            inputs = {}
            if self.reward_inputs is not None:
                # checkpoints of version 0.1.0 name the reward inputs side_states
                inputs = {"reward_inputs": file["reward_inputs" if "reward_inputs" in file else "side_states"],
                          **{name: file[name] for name in ("reward_goal_ids", "reward_goals") if name in file}}
            recent = file.get("recent")
            trainer_rng = file.get("trainer_rng")  # absent from checkpoints of earlier versions: seeded afresh
        if trainer_rng is not None:
            self.trainer.generator.set_state(torch.from_numpy(trainer_rng))
        if self.reward_inputs is not None:
            self.reward_inputs.load_arrays(inputs, where=str(folder))
        for name, target in targets:
            if target is not None:
                if arrays[name].shape != target.shape:
                    raise ValueError(f"{folder}: saved {name} have shape {arrays[name].shape}, this run's "
                                     f"buffer needs {target.shape} (was buffer_size or n_envs changed?)")
                target[...] = arrays[name]
        if recent is not None:
            self.recent.extend(recent)

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        if self.link is not None and self.link.reward_fn.is_learned and RANKING_KEY in infos[0]:
            self.logger.record_mean("r2r/ranking_term", float(np.mean([info[RANKING_KEY] for info in infos])))
            self.logger.record_mean("r2r/disc_term", float(np.mean([info[DISC_KEY] for info in infos])))
        if self.trainer is None:
            return True
        if self.off_policy:
            self._check_stored_observations()
        if self.reward_inputs is not None:
            self.reward_inputs.add(self._replay_buffer.pos, [info[REWARD_INPUT_KEY] for info in infos])
        elif self.off_policy:  # compared with what the buffer stores, at the next step
            self.unchecked = (self._replay_buffer.pos, np.stack([info[REWARD_INPUT_KEY] for info in infos]))
        if self.ranking is not None:
            self.ranking.add(self._replay_buffer.pos, [info[RANKING_KEY] for info in infos])
        elif not self.off_policy:
            self.recent.extend(info[REWARD_INPUT_KEY] for info in infos)
        return True

    def _on_training_end(self) -> None:
        # a learn() stopped by a callback returns before the buffer stores the last step: nothing to compare
        self.unchecked = None

    def _n_policy_states(self) -> int:
        if self.off_policy:
            buffer = self._replay_buffer
            return (buffer.buffer_size if buffer.full else buffer.pos) * buffer.n_envs
        return len(self.recent)

    def _on_rollout_end(self) -> None:
        if self.trainer is None:
            return
        if self.off_policy:
            self._check_stored_observations()
        due = self.num_timesteps - self.last_update_step >= self.train_freq
        if due and self.num_timesteps >= self.learning_starts and self._n_policy_states() >= self.batch_size:
            self.update_discriminator()

    def _sample_policy_states(self) -> np.ndarray:
        spec = self.reward_fn.spec
        assert spec is not None  # a reward with a discriminator has an input
        if self.off_policy:
            return sample_reward_inputs(self._replay_buffer, spec, self.reward_inputs,
                                        self.batch_size, self.rng, recent=self.policy_window, layout=self.layout)
        index = self.rng.integers(0, len(self.recent), size=self.batch_size)
        return np.stack([self.recent[i] for i in index])

    def _scores_at_sample_time(self) -> bool:
        """Whether the rewards are kept current by scoring each batch as it is drawn (see :data:`FRESHNESS`)."""
        buffer = self._replay_buffer
        if self.freshness in ("buffer", "collection") or not isinstance(buffer, ScoredReplayBuffer):
            return False
        if self.freshness == "sample":
            return True
        # transitions scored until the next update: a batch's slots (n_envs each) per gradient step, against a pass
        # over the whole buffer
        model = self.model
        assert isinstance(model, OffPolicyAlgorithm)  # only off-policy learners have a replay buffer
        train_freq = model.train_freq  # a TrainFreq once the model is set up
        frequency = train_freq.frequency if isinstance(train_freq, TrainFreq) else 1
        steps_per_rollout = frequency * buffer.n_envs
        gradient_steps = model.gradient_steps if model.gradient_steps > 0 else steps_per_rollout
        sampled = self.train_freq / steps_per_rollout * gradient_steps * model.batch_size * buffer.n_envs
        return n_stored(buffer) * buffer.n_envs > sampled

    def _set_scorer(self, on: bool) -> None:
        """Score each batch of the replay buffer with the current reward as it is drawn (or stop doing so)."""
        buffer = self._replay_buffer
        if not isinstance(buffer, ScoredReplayBuffer):
            return
        if not on:
            buffer.score_slots = None
            return

        def score(slots: np.ndarray) -> np.ndarray:  # what relabel() would write there now
            terms = score_slots(buffer, self.reward_fn, slots, self.reward_inputs, self.ranking, self.layout)
            return terms.reward.reshape(len(slots), -1)

        buffer.score_slots = score

    def update_discriminator(self) -> None:
        """Take ``gradient_steps`` steps on D, push it to every copy, and relabel the replay buffer."""
        # only called for rewards with a discriminator
        assert self.trainer is not None and self.link is not None and self.expert is not None
        spec = self.reward_fn.spec
        assert spec is not None
        history = []
        for _ in range(self.gradient_steps):
            expert = self.expert.positives(self.batch_size, self.rng)
            policy = self._sample_policy_states()
            if spec.goal:  # as the authors: half the negatives are counterfactual goals
                half = self.batch_size // 2
                policy = np.concatenate([policy[:half], self.expert.counterfactuals(self.batch_size - half, self.rng)])
            history.append(self.trainer.step(expert, policy))
        self.link.push_disc()
        self.n_updates += 1
        self.last_update_step = self.num_timesteps
        self.last_stats = {name: float(np.mean([h[name] for h in history])) for name in history[0]}
        for name, value in self.last_stats.items():
            self.logger.record(f"r2r/disc_{name}", value)
        self.logger.record("r2r/disc_updates", self.n_updates)
        if self.off_policy:
            start = time.perf_counter()
            sampled = self._scores_at_sample_time()
            self._set_scorer(sampled)
            terms: RewardTerms | None
            if sampled or self.freshness == "collection":  # the buffer is not rewritten: the spreads of a sample
                buffer = self._replay_buffer
                slots = self.rng.choice(n_stored(buffer), size=min(STATS_SLOTS, n_stored(buffer)), replace=False)
                terms = score_slots(buffer, self.reward_fn, slots, self.reward_inputs, self.ranking, self.layout)
            else:
                terms = relabel(self._replay_buffer, self.reward_fn, self.reward_inputs, self.ranking, self.layout)
            self.logger.record("r2r/relabel_seconds", time.perf_counter() - start)
            if terms is not None:
                self.logger.record("r2r/reward", float(terms.reward.mean()))
                # spreads over the buffer: where alpha * disc_term_std far exceeds ranking_term_std, D's term
                # sets the reward's ordering of states, whatever the ranker says
                self.logger.record("r2r/ranking_term_std", float(terms.ranking_term.std()))
                self.logger.record("r2r/disc_term_std", float(terms.disc_term.std()))
        if self.verbose:
            last = history[-1]
            print(f"[r2r] step {self.num_timesteps}: D update {self.n_updates}, loss {last['loss']:.3f}, "
                  f"acc expert {last['acc_expert']:.2f} policy {last['acc_policy']:.2f}")
