"""
Scripted experts that make demonstration trajectories for tests, examples and the demo.

Layer: environments and experts. Imports only ``envs``; imported by ``demo``, training and the CLI.
"""

from sb3_rank2reward.experts.maze import MazeExpert, collect_maze_demos
from sb3_rank2reward.experts.pendulum import PendulumExpert, collect_pendulum_demos
from sb3_rank2reward.experts.rollout import Episode, run_episode

__all__ = ["Episode", "MazeExpert", "PendulumExpert", "collect_maze_demos", "collect_pendulum_demos", "run_episode"]
