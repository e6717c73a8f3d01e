"""A waypoint controller for :class:`~sb3_rank2reward.envs.TwoWallMazeEnv`, and demos recorded from it."""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np

from sb3_rank2reward.envs import MAZE_ID
from sb3_rank2reward.envs.maze import TwoWallMazeEnv
from sb3_rank2reward.experts.rollout import Episode, episodes_to_demos, run_episode

# Through the bottom opening of the left wall, then the top opening of the right wall (default layout).
DEFAULT_WAYPOINTS = ((0.335, 0.2), (0.665, 0.8))


class MazeExpert:
    """
    Head for each waypoint in turn at full speed, then for the goal, and stay there; plus Gaussian action noise.

    Call :meth:`reset` at the start of every episode: the expert remembers which waypoint it is heading for.

    :param env: the maze (its ``goal`` and ``max_step`` are read)
    :param waypoints: the points to pass, in order, before the goal
    :param reach: a waypoint counts as passed within this distance
    :param noise: standard deviation of the action noise
    :param seed: seeds the noise
    """

    def __init__(
        self,
        env: TwoWallMazeEnv,
        waypoints: Sequence[tuple[float, float]] = DEFAULT_WAYPOINTS,
        reach: float = 0.04,
        noise: float = 0.1,
        seed: int = 0,
    ) -> None:
        self.targets = [np.array(w, dtype=np.float64) for w in waypoints] + [env.goal.copy()]
        self.max_step = env.max_step
        self.reach = reach
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.index = 0

    def reset(self) -> None:
        """Start again from the first waypoint."""
        self.index = 0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """:param obs: the position :return: the action, shape ``(2,)``, float32 in ``[-1, 1]``"""
        position = np.asarray(obs, dtype=np.float64)
        while self.index < len(self.targets) - 1 and np.linalg.norm(self.targets[self.index] - position) < self.reach:
            self.index += 1
        # full speed towards the target, or exactly onto it when it is less than one step away
        action = (self.targets[self.index] - position) / self.max_step
        action = action / max(1.0, np.abs(action).max())
        action = action + self.rng.normal(0.0, self.noise, size=2)
        return np.clip(action, -1.0, 1.0).astype(np.float32)


def collect_maze_demos(
    n_episodes: int,
    seed: int = 0,
    render: bool = False,
    noise: float = 0.1,
    max_episode_steps: int = 100,
    successful_only: bool = False,
    until_success: bool = False,
) -> dict[str, list]:
    """
    Record episodes of the scripted expert in the two-wall maze.

    Example:
        >>> demos = collect_maze_demos(20, seed=1000)
        >>> len(demos["states"]), demos["states"][0].shape
        (20, (101, 2))

    :param n_episodes: how many episodes to return
    :param seed: episode ``i`` starts from ``reset(seed=seed + i)`` (the noise is seeded by ``seed`` too)
    :param render: also record rendered RGB frames (64x64)
    :param noise: standard deviation of the expert's action noise
    :param max_episode_steps: steps per episode
    :param successful_only: keep only episodes that reach the goal (trying further start seeds until there are
        ``n_episodes``), as the paper's demos
    :param until_success: end each episode at its first success, so that a demo shows the task being done and
        not the expert waiting at the goal (most frames of a 100-step episode otherwise)
    :return: ``{"states": [(T + 1, 2) float32], "returns": [float], "successes": [bool],
        "frames": [(T + 1, 64, 64, 3) uint8]}`` (``frames`` only when rendering); states include the initial one
    """
    if not (n_episodes > 0):
        raise ValueError(f"n_episodes must be positive, not {n_episodes}")
    env = gym.make(MAZE_ID, render_mode="rgb_array" if render else None, max_episode_steps=max_episode_steps)
    maze = env.unwrapped
    assert isinstance(maze, TwoWallMazeEnv)
    expert = MazeExpert(maze, noise=noise, seed=seed)
    kept: list[Episode] = []
    episode = 0
    try:
        while len(kept) < n_episodes:
            if episode >= 10 * n_episodes:
                raise RuntimeError(f"the expert reached the goal in only {len(kept)} of {episode} "
                                   "episodes; lower the noise")
            expert.reset()
            run = run_episode(env, expert, seed + episode, render, until_success)
            episode += 1
            if run.success or not successful_only:
                kept.append(run)
    finally:
        env.close()
    return episodes_to_demos(kept, with_successes=True)
