"""``sb3-r2r train``: environments with the learned reward, evaluation with success rates, checkpoints."""

from sb3_rank2reward.training.config import TrainConfig
from sb3_rank2reward.training.learners import ALGOS
from sb3_rank2reward.training.policy_eval import SuccessEvalCallback, evaluate_policy_success, plot_learning_curve
from sb3_rank2reward.training.run import train

__all__ = ["ALGOS", "SuccessEvalCallback", "TrainConfig", "evaluate_policy_success", "plot_learning_curve", "train"]
