"""
Reward quality without RL: per-frame reward curves of videos (VOC), reward videos (each frame beside its
curve), the maze's reward landscapes.

Layer: analysis. Imports the reward models, the reward, ``envs`` (the maze) and video I/O; imported by
``fitting``, training and the CLI.
"""
