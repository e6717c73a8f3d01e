"""Pendulum variants for the worker-crash tests: sub-environment 1 (reset with seed 1) fails after 30 steps."""

import os

import gymnasium as gym
from gymnasium.envs.classic_control.pendulum import PendulumEnv

CRASH_AFTER = 30  # steps of sub-environment 1


class FailingPendulum(PendulumEnv):
    """
    Pendulum whose copy seeded with 1 (sub-environment 1 of a vectorised env seeded with 0) fails.

    :param how: ``"raise"`` raises an exception, ``"die"`` ends the process with exit code 3
    """

    def __init__(self, how: str = "raise", render_mode=None) -> None:
        super().__init__(render_mode=render_mode)
        self.how, self.rank, self.steps = how, None, 0

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self.rank = seed
        return super().reset(seed=seed, options=options)

    def step(self, action):
        self.steps += 1
        if self.rank == 1 and self.steps > CRASH_AFTER:
            if self.how == "die":
                os._exit(3)
            raise RuntimeError("the simulator lost its connection")
        return super().step(action)


gym.register("FailingPendulum-v0", entry_point=FailingPendulum, max_episode_steps=200, kwargs={"how": "raise"})
gym.register("DyingPendulum-v0", entry_point=FailingPendulum, max_episode_steps=200, kwargs={"how": "die"})
