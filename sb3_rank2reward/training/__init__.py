"""``sb3-r2r train``: environments with the learned reward, evaluation with success rates, checkpoints."""

from sb3_rank2reward.training.evaluation import SuccessEvalCallback, evaluate_policy_success, plot_learning_curve
from sb3_rank2reward.training.run import ALGOS, TrainConfig, train

__all__ = ["ALGOS", "SuccessEvalCallback", "TrainConfig", "evaluate_policy_success", "plot_learning_curve", "train"]
