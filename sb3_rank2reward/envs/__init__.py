"""
Small environments for examples and benchmarks, registered with gymnasium on import.

``gym.make("sb3_rank2reward.envs:sb3_rank2reward/TwoWallMaze-v0")`` works without importing this package first:
gymnasium 1.x imports the module named before the colon, then looks the id after it up in its registry.

Layer: environments. Imports nothing of the package; imported by the experts, analysis, training and the CLI.
"""

import gymnasium as gym

from sb3_rank2reward.envs.maze import GOAL, START, TwoWallMazeEnv, Wall

MAZE_ID = "sb3_rank2reward/TwoWallMaze-v0"

if MAZE_ID not in gym.registry:  # re-importing (e.g. importlib.reload) must not register twice
    gym.register(id=MAZE_ID, entry_point="sb3_rank2reward.envs.maze:TwoWallMazeEnv", max_episode_steps=100)

__all__ = ["GOAL", "MAZE_ID", "START", "TwoWallMazeEnv", "Wall"]
