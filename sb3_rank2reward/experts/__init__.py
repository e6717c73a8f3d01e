"""Scripted experts that make demonstration trajectories for tests, examples and the demo."""

from sb3_rank2reward.experts.pendulum import PendulumExpert, collect_pendulum_demos

__all__ = ["PendulumExpert", "collect_pendulum_demos"]
