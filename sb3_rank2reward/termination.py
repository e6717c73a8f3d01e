"""
The termination bias of always-negative rewards: a check that warns about it, and a fixed horizon that removes it.

``log p_RF(s') <= 0`` on every step, so where the environment can end an episode early (a robot falls, a
car leaves the road), ending it early is rewarded: the agent stops paying for further steps. (The same trap is
documented for GAIL's and AIRL's rewards by the ``imitation`` library.)
"""

from __future__ import annotations

import warnings
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.core import ActType, ObsType
from stable_baselines3.common.callbacks import BaseCallback

from sb3_rank2reward.checks import check_positive_int

ABSORBING_KEY = "absorbing"  # info key: the step is an absorbing step after the environment terminated


class TerminationBiasWarning(UserWarning):
    """Episodes end early while every reward is negative: ending them is rewarded."""


class FixedHorizon(gym.Wrapper[ObsType, ActType, ObsType, ActType]):
    """
    Episodes that always last ``horizon`` steps, so that ending one early pays nothing.

    When the wrapped environment terminates, the episode goes on in an absorbing state: the final observation
    (and, for camera rewards, the final rendered frame) is repeated, actions are ignored, the environment's own
    reward is 0 and ``info`` repeats the final step's info (``info["success"]`` stays as it was) with
    ``info["absorbing"] = True``; the episode is truncated at ``horizon``. A learned reward on top (put this
    wrapper inside :class:`~sb3_rank2reward.wrappers.Rank2RewardWrapper`) keeps scoring the final state on every
    remaining step, so terminating is worth exactly what staying in the final state is worth. This is the
    remedy of the ``imitation`` library (``seals``' absorb-after-done) and of DAC's absorbing states.

    Example:
        >>> env = FixedHorizon(gym.make("MountainCarContinuous-v0"))  # terminates at the flag
        >>> env.horizon
        999
        >>> # with a learned reward on top (skipped: needs gymnasium[mujoco] and a ranker of Hopper states):
        >>> env = Rank2RewardWrapper(FixedHorizon(gym.make("Hopper-v5")), ranker, disc)  # doctest: +SKIP

    :param env: the environment (its time limit, ``env.spec.max_episode_steps``, is the default horizon)
    :param horizon: the episode length, in steps (a positive integer)
    """

    def __init__(self, env: gym.Env[ObsType, ActType], horizon: int | None = None) -> None:
        super().__init__(env)
        if horizon is None:
            horizon = env.spec.max_episode_steps if env.spec is not None else None
            if horizon is None:
                raise ValueError(f"{env}: a fixed horizon needs an episode length: the env has no time limit "
                                 "(max_episode_steps); pass horizon=")
        check_positive_int(horizon, "horizon")  # 0 is no horizon, and a float would be cut silently
        self.horizon = int(horizon)
        self._t = 0
        self._final: tuple[ObsType, dict[str, Any]] | None = None
        self._final_frame: Any = None

    @property
    def absorbing(self) -> bool:
        """Whether the wrapped environment has terminated and the episode goes on in its final state."""
        return self._final is not None

    def reset(self, **kwargs: Any) -> tuple[ObsType, dict[str, Any]]:
        self._t, self._final, self._final_frame = 0, None, None
        return self.env.reset(**kwargs)

    def step(self, action: ActType) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        self._t += 1
        if self._final is not None:
            obs, info = self._final
            return obs, 0.0, False, self._t >= self.horizon, {**info, ABSORBING_KEY: True}
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated:
            self._final = (obs, dict(info))
        return obs, reward, False, bool(truncated) or self._t >= self.horizon, info

    def render(self) -> Any:
        if self._final is None:
            return self.env.render()
        if self._final_frame is None:
            self._final_frame = self.env.render()  # the state the env terminated in, rendered once
        return self._final_frame


class TerminationBiasCheck(BaseCallback):
    """
    Warn (once, with :class:`TerminationBiasWarning`) when an episode terminates before its time limit while
    every reward the learner has seen is negative: then ending episodes early is rewarded. The remedy is
    :class:`FixedHorizon` (``sb3-r2r train --fixed-horizon``).

    Example:
        >>> from stable_baselines3 import SAC
        >>> model = SAC("MlpPolicy", "MountainCarContinuous-v0", learning_starts=100)
        >>> model = model.learn(200, callback=TerminationBiasCheck())  # with DiscriminatorCallback, in a list

    :param verbose: 1 also prints the message
    """

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.max_reward = -np.inf
        self.episodes = 0
        self.terminated_early = 0
        self.warned = False

    def _on_step(self) -> bool:
        rewards, dones, infos = self.locals["rewards"], self.locals["dones"], self.locals["infos"]
        self.max_reward = max(self.max_reward, float(np.max(rewards)))
        for done, info in zip(dones, infos, strict=True):
            if done:
                self.episodes += 1
                if not info.get("TimeLimit.truncated", False):
                    self.terminated_early += 1
        if self.terminated_early and self.max_reward < 0 and not self.warned:
            self.warned = True
            message = (f"{self.terminated_early} of {self.episodes} episodes so far ended by termination, before "
                       f"the time limit, while every reward was negative (the largest {self.max_reward:.3g}): "
                       "ending an episode early is rewarded, since each further step costs reward. Use a fixed "
                       "horizon (sb3-r2r train --fixed-horizon, or sb3_rank2reward.termination.FixedHorizon)")
            warnings.warn(message, TerminationBiasWarning, stacklevel=2)
            if self.verbose:
                print(f"warning: {message}")
        return True
