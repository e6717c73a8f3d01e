"""Scripted experts that make demonstration trajectories for tests, examples and the demo."""

from sb3_rank2reward.experts.maze import MazeExpert, collect_maze_demos
from sb3_rank2reward.experts.pendulum import PendulumExpert, collect_pendulum_demos

__all__ = ["MazeExpert", "PendulumExpert", "collect_maze_demos", "collect_pendulum_demos"]
