"""
``sb3-r2r train``: its settings (``TrainConfig``), the learners, environments with the learned reward,
evaluation with success rates, reward videos of evaluation episodes, checkpoints.

Layer: applications. Imports every layer below (the reward, the SB3 glue, environments, experts, analysis);
imported by the CLI only.
"""

from sb3_rank2reward.training.config import TrainConfig
from sb3_rank2reward.training.learners import ALGOS
from sb3_rank2reward.training.policy_eval import SuccessEvalCallback, evaluate_policy_success, plot_learning_curve
from sb3_rank2reward.training.run import train

__all__ = ["ALGOS", "SuccessEvalCallback", "TrainConfig", "evaluate_policy_success", "plot_learning_curve", "train"]
