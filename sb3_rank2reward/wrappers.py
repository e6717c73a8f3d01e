"""Environment wrappers that replace the reward with the learned reward of the next state."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.core import ActType, ObsType
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from sb3_rank2reward.discriminator import Discriminator
from sb3_rank2reward.ranker import Ranker
from sb3_rank2reward.reward import LearnedReward
from sb3_rank2reward.reward_input import CameraFrames

# info keys set on every step
ENV_REWARD_KEY = "env_reward"  # the environment's own reward
RANKING_KEY = "r2r_ranking"  # log p_RF(s')
DISC_KEY = "r2r_disc"  # the discriminator term
REWARD_INPUT_KEY = "r2r_reward_input"  # what the reward was computed from (read by DiscriminatorCallback)

RewardInputFn = Callable[[gym.Env, Any], np.ndarray]
GoalFn = Callable[[gym.Env], np.ndarray]


def _make_reward(
    ranker: Ranker | None, disc: Discriminator | None, method: str | None, alpha: float | None,
    reward: LearnedReward | None
) -> LearnedReward:
    if reward is not None:
        if ranker is not None or disc is not None:
            raise ValueError("pass either reward= or ranker/disc, not both")
        # they would be dropped: a ready reward has its own
        if method is not None or alpha is not None:
            raise ValueError("method and alpha cannot be given with reward=: they are the LearnedReward's own "
                             "(pass them to LearnedReward, or pass ranker/disc instead of reward=)")
        return reward
    return LearnedReward(ranker, disc, method="rank2reward" if method is None else method,
                         alpha=1.0 if alpha is None else alpha)


class Rank2RewardWrapper(gym.Wrapper[ObsType, ActType, ObsType, ActType]):
    """
    Replace the reward of each step by the learned reward of the next state,
    ``log p_RF(s') + alpha * logit D(s')`` by default (see :class:`~sb3_rank2reward.reward.LearnedReward`).

    The reward's input is the observation (or its ``ranker.spec.key`` for Dict observations) unless
    ``reward_input_fn`` computes it otherwise: ``"camera"`` renders the environment and preprocesses the frame
    as the ranker's training frames were (:class:`~sb3_rank2reward.reward_input.CameraFrames`), for a policy that
    sees states while the reward sees video; any ``f(env, next_obs)`` works too.
    ``info`` gets ``"env_reward"``, ``"r2r_ranking"``, ``"r2r_disc"`` and ``"r2r_reward_input"``.

    Example:
        >>> from sb3_rank2reward.networks import NetworkConfig
        >>> from sb3_rank2reward.spaces import InputSpec
        >>> ranker = Ranker(NetworkConfig(InputSpec((3,), "vector"), hidden_sizes=(8,)))
        >>> disc = Discriminator.like(ranker)
        >>> env = Rank2RewardWrapper(gym.make("Pendulum-v1"), ranker, disc)
        >>> obs, _ = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> sorted(info)
        ['env_reward', 'r2r_disc', 'r2r_ranking', 'r2r_reward_input']
        >>> from stable_baselines3 import SAC
        >>> from sb3_rank2reward import DiscriminatorCallback
        >>> expert = [np.zeros((20, 3), np.float32)]  # expert states: D's positives
        >>> model = SAC("MlpPolicy", env, learning_starts=100).learn(200, callback=DiscriminatorCallback(expert))
        >>> # a ranker fitted on videos, a policy acting from states (skipped: needs a ranker of camera frames):
        >>> env = Rank2RewardWrapper(gym.make("Pendulum-v1", render_mode="rgb_array"), video_ranker, disc,
        ...                          reward_input_fn="camera")  # doctest: +SKIP

    :param env: the environment
    :param ranker: the frozen ranker
    :param disc: the discriminator, retrained during RL by :class:`~sb3_rank2reward.callbacks.DiscriminatorCallback`
    :param method: which reward (see :data:`~sb3_rank2reward.reward.METHODS`; default ``"rank2reward"``)
    :param alpha: weight of the discriminator term (default 1.0)
    :param reward_input_fn: ``f(env, next_obs) -> reward input``; ``"camera"`` for the ranker's camera input
        (``CameraFrames.for_model``); ``None`` uses the observation
    :param reward_input_space: the space of ``reward_input_fn``'s output, checked against the networks (set
        by ``"camera"``)
    :param reward: a ready :class:`LearnedReward`, instead of ``ranker``, ``disc``, ``method`` and ``alpha``
    :param goal: for goal-conditioned networks: the goal, in the form of one reward input (a preprocessed frame,
        or its features); change it with :meth:`set_goal`
    :param goal_fn: for goal-conditioned networks whose goal changes with the episode: ``f(env) -> goal`` (one
        reward input), called after every reset, such as a goal image of the episode's task variation; it is
        closed with the wrapper if it has a ``close()``
    """

    def __init__(
        self,
        env: gym.Env[ObsType, ActType],
        ranker: Ranker | None = None,
        disc: Discriminator | None = None,
        method: str | None = None,
        alpha: float | None = None,
        reward_input_fn: RewardInputFn | Literal["camera"] | None = None,
        reward_input_space: gym.Space | None = None,
        reward: LearnedReward | None = None,
        goal: np.ndarray | None = None,
        goal_fn: GoalFn | None = None,
    ) -> None:
        super().__init__(env)
        self.reward_fn = _make_reward(ranker, disc, method, alpha, reward)
        if isinstance(reward_input_fn, str):
            if reward_input_fn != "camera":
                raise ValueError(f"reward_input_fn must be a function, 'camera' or None, not {reward_input_fn!r}")
            model = self.reward_fn.input_model
            if model is None or not self.reward_fn.reads_camera:
                raise ValueError("reward_input_fn='camera' needs a ranker or discriminator fitted on video frames; "
                                 "this one was fitted on arrays, so its input is the observation")
            reward_input_fn, reward_input_space = CameraFrames.for_model(model), CameraFrames.space(model)
        self.reward_input_fn = reward_input_fn
        self.goal: np.ndarray | None = None
        self.goal_fn = goal_fn
        spec = self.reward_fn.spec
        if goal_fn is not None and goal is not None:
            raise ValueError("pass either goal= (one goal) or goal_fn= (a goal per episode), not both")
        if spec is not None and spec.goal:
            if goal is None and goal_fn is None:
                raise ValueError("the networks are goal-conditioned: pass goal= (one reward input, e.g. a frame) "
                                 "or goal_fn= (a goal per episode)")
            if goal is not None:
                self.set_goal(goal)
        elif goal_fn is not None:
            raise ValueError("goal_fn= is for goal-conditioned networks; these are not goal-conditioned")
        if spec is not None:
            if reward_input_fn is None:
                spec.check_space(env.observation_space)
            elif reward_input_space is not None:
                spec.check_space(reward_input_space, what="reward_input_space")

    @property
    def reward_input_is_observation(self) -> bool:
        """Whether the reward is computed from the observation alone (so a replay buffer holds its inputs)."""
        return self.reward_input_fn is None and self.goal is None and self.goal_fn is None

    def set_goal(self, goal: np.ndarray) -> None:
        """Set the goal that goal-conditioned networks are given from the next step on."""
        goal = np.asarray(goal)
        spec = self.reward_fn.spec
        if not (spec is not None and spec.goal):
            raise ValueError("the networks are not goal-conditioned")
        spec.check_batch(np.stack([goal, goal])[None], what="goal")
        self.goal = goal

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        if self.goal_fn is not None:  # the goal of this episode, before its first reward
            self.set_goal(self.goal_fn(self.env))
        return obs, info

    def step(self, action: ActType) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        if self.goal_fn is not None and self.goal is None:
            raise RuntimeError("goal_fn= gives each episode its goal at reset(): call reset() before step()")
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        info[ENV_REWARD_KEY] = float(env_reward)
        spec = self.reward_fn.spec
        if spec is None:  # the "env" method: the environment's reward passes through
            return obs, env_reward, terminated, truncated, info
        reward_input: np.ndarray
        if self.reward_input_fn is None:
            reward_input = spec.select(obs)
        else:
            reward_input = np.asarray(self.reward_input_fn(self.env, obs))
        if self.goal is not None:
            reward_input = np.stack([reward_input, self.goal])
        terms = self.reward_fn(reward_input[None], what="reward input")
        info[RANKING_KEY], info[DISC_KEY] = float(terms.ranking_term[0]), float(terms.disc_term[0])
        info[REWARD_INPUT_KEY] = reward_input
        return obs, float(terms.reward[0]), terminated, truncated, info

    def close(self) -> None:
        close_goal_fn = getattr(self.goal_fn, "close", None)
        if close_goal_fn is not None:
            close_goal_fn()
        super().close()

    def load_discriminator_state(self, state_dict: dict) -> None:
        """Copy new discriminator weights in (how the callback updates copies in subprocesses)."""
        if not (self.reward_fn.disc is not None):
            raise ValueError("this reward has no discriminator")
        self.reward_fn.disc.load_state_dict(state_dict)


class Rank2RewardVecWrapper(VecEnvWrapper):
    """
    The vectorised counterpart of :class:`Rank2RewardWrapper`: one batched reward for all sub-environments,
    computed in the main process. The reward's input is the observation (or its Dict key); the true final
    observation of an episode is taken from ``info["terminal_observation"]``.

    Wrap it inside ``VecNormalize`` (``VecNormalize(Rank2RewardVecWrapper(venv, ...))``), so that it sees raw
    observations.

    :param venv: the vectorised environment
    :param ranker: the frozen ranker
    :param disc: the discriminator
    :param method: which reward (see :data:`~sb3_rank2reward.reward.METHODS`; default ``"rank2reward"``)
    :param alpha: weight of the discriminator term (default 1.0)
    :param reward: a ready :class:`LearnedReward`, instead of ``ranker``, ``disc``, ``method`` and ``alpha``
    """

    reward_input_is_observation = True

    def __init__(
        self,
        venv: VecEnv,
        ranker: Ranker | None = None,
        disc: Discriminator | None = None,
        method: str | None = None,
        alpha: float | None = None,
        reward: LearnedReward | None = None,
    ) -> None:
        inner: VecEnv = venv
        while isinstance(inner, VecEnvWrapper):
            if isinstance(inner, VecNormalize):
                raise ValueError("Rank2RewardVecWrapper must wrap the raw environment, inside VecNormalize: "
                                 "VecNormalize(Rank2RewardVecWrapper(venv, ...)), so that it sees raw observations")
            inner = inner.venv
        super().__init__(venv)
        self.reward_fn = _make_reward(ranker, disc, method, alpha, reward)
        if self.reward_fn.spec is not None:
            if self.reward_fn.spec.goal:
                raise ValueError("goal-conditioned networks need a goal per episode: use Rank2RewardWrapper(goal=...)")
            self.reward_fn.spec.check_space(venv.observation_space)

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, env_rewards, dones, infos = self.venv.step_wait()
        for info, env_reward in zip(infos, env_rewards, strict=True):
            info[ENV_REWARD_KEY] = float(env_reward)
        spec = self.reward_fn.spec
        if spec is None:  # the "env" method: the environment's reward passes through
            return obs, env_rewards, dones, infos
        next_states = np.array(spec.select(obs))  # a copy: terminal observations are put in below
        for i in np.flatnonzero(dones):
            if infos[i].get("terminal_observation") is not None:
                next_states[i] = spec.select(infos[i]["terminal_observation"])
        terms = self.reward_fn(next_states, what="observations")
        for j, info in enumerate(infos):
            info[RANKING_KEY], info[DISC_KEY] = float(terms.ranking_term[j]), float(terms.disc_term[j])
            info[REWARD_INPUT_KEY] = next_states[j]
        return obs, terms.reward, dones, infos
