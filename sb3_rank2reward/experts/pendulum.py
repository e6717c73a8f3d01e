"""An energy-based swing-up controller for gymnasium's ``Pendulum-v1``, and demos recorded from it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from sb3_rank2reward.experts.rollout import episodes_to_demos, run_episode

# Pendulum-v1 dynamics: theta_ddot = 3 g / (2 l) sin(theta) + 3 / (m l^2) u, with g = 10, m = l = 1.
GRAVITY_GAIN = 15.0
TORQUE_GAIN = 3.0
MAX_TORQUE = 2.0


class PendulumExpert:
    """
    Swing-up by energy pumping, then a PD balance near the top (``theta = 0`` is upright).

    The energy ``E = theta_dot^2 / 2 + 15 (cos theta - 1)`` is 0 upright at rest; far from the top the
    controller pushes along the velocity until ``E`` reaches 0, near it a PD law holds the pendulum up.

    :param energy_gain: gain of the swing-up law
    :param kp: proportional gain of the balance law
    :param kd: derivative gain of the balance law
    :param balance_angle: |theta| (radians) under which the balance law takes over
    """

    def __init__(self, energy_gain: float = 1.0, kp: float = 10.0, kd: float = 2.0, balance_angle: float = 0.6):
        self.energy_gain = energy_gain
        self.kp = kp
        self.kd = kd
        self.balance_angle = balance_angle

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """:param obs: ``[cos theta, sin theta, theta_dot]`` :return: the torque, shape ``(1,)``"""
        cos, sin, theta_dot = (float(x) for x in obs)
        theta = np.arctan2(sin, cos)
        if abs(theta) < self.balance_angle:
            torque = -self.kp * theta - self.kd * theta_dot
        else:
            energy = 0.5 * theta_dot**2 + GRAVITY_GAIN * (cos - 1.0)
            direction = np.sign(theta_dot) if abs(theta_dot) > 1e-3 else 1.0
            torque = -self.energy_gain * energy * direction
        return np.array([np.clip(torque, -MAX_TORQUE, MAX_TORQUE)], dtype=np.float32)


def collect_pendulum_demos(
    n_episodes: int,
    seed: int = 0,
    render: bool = False,
    expert: PendulumExpert | None = None,
    max_episode_steps: int = 200,
) -> dict[str, list]:
    """
    Record expert episodes of ``Pendulum-v1``.

    :param n_episodes: how many episodes
    :param seed: episode ``i`` starts from ``reset(seed=seed + i)``
    :param render: also record rendered RGB frames (needs pygame: ``gymnasium[classic-control]``)
    :param expert: the controller; :class:`PendulumExpert` by default
    :param max_episode_steps: steps per episode
    :return: ``{"states": [(T + 1, 3) arrays], "returns": [float], "frames": [(T + 1, H, W, 3) uint8]}``
        (``frames`` only when rendering); states include the initial one
    """
    expert = expert or PendulumExpert()
    env = gym.make("Pendulum-v1", render_mode="rgb_array" if render else None, max_episode_steps=max_episode_steps)
    try:
        episodes = [run_episode(env, expert, seed + i, render) for i in range(n_episodes)]
    finally:
        env.close()
    return episodes_to_demos(episodes)
