"""``run_episode``: one episode of a state-feedback controller, with the states (and frames) it went through."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np


@dataclass
class Episode:
    """
    What one episode went through.

    :param states: ``(T + 1, obs_dim)`` float32 observations, the initial one included
    :param frames: ``(T + 1, H, W, 3)`` uint8 rendered frames, or ``None`` when not rendered
    :param total_reward: the sum of the environment's rewards
    :param success: whether ``info["success"]`` was true at some step (``False`` for envs without it)
    """

    states: np.ndarray
    frames: np.ndarray | None
    total_reward: float
    success: bool


def episodes_to_demos(episodes: list[Episode], with_successes: bool = False) -> dict[str, list]:
    """
    The dict of lists the demo collectors return.

    :param episodes: the recorded episodes
    :param with_successes: include ``"successes"``
    :return: ``"states"`` and ``"returns"``, ``"successes"`` if asked, ``"frames"`` if the episodes were rendered
    """
    demos: dict[str, list] = {"states": [e.states for e in episodes], "returns": [e.total_reward for e in episodes]}
    if with_successes:
        demos["successes"] = [e.success for e in episodes]
    if episodes and episodes[0].frames is not None:
        demos["frames"] = [e.frames for e in episodes]
    return demos


def run_episode(
    env: gym.Env,
    policy: Callable[[np.ndarray], np.ndarray],
    seed: int,
    render: bool = False,
    until_success: bool = False,
) -> Episode:
    """
    Run ``policy`` from ``env.reset(seed=seed)`` until the episode ends.

    Example:
        >>> env = gym.make("Pendulum-v1")
        >>> episode = run_episode(env, lambda obs: np.zeros(1, dtype=np.float32), seed=0)
        >>> episode.states.shape
        (201, 3)

    :param env: the environment (made with ``render_mode="rgb_array"`` when rendering)
    :param policy: maps an observation to an action
    :param seed: the reset seed
    :param render: also record ``env.render()`` after the reset and after every step
    :param until_success: end the episode at its first success
    :return: the episode's states, frames, total reward and success
    """
    obs, _ = env.reset(seed=seed)
    states, frames = [obs], [env.render()] if render else []
    total, success, done = 0.0, False, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        states.append(obs)
        if render:
            frames.append(env.render())
        total += float(reward)
        success = success or bool(info.get("success", False))
        done = terminated or truncated or (until_success and success)
    return Episode(np.array(states, dtype=np.float32), np.array(frames, dtype=np.uint8) if render else None,
                   total, success)
