"""sb3-rank2reward: Rank2Reward shaped rewards learned from passive video, for Stable-Baselines3."""

from sb3_rank2reward.buffers import ScoredReplayBuffer
from sb3_rank2reward.callbacks import DiscriminatorCallback
from sb3_rank2reward.discriminator import Discriminator, DiscriminatorTrainer
from sb3_rank2reward.overlap import overlapped
from sb3_rank2reward.ranker import Ranker, evaluate_ranker, fit_ranker
from sb3_rank2reward.reward import METHODS, LearnedReward, RewardTerms
from sb3_rank2reward.spaces import InputSpec
from sb3_rank2reward.wrappers import Rank2RewardVecWrapper, Rank2RewardWrapper

__version__ = "0.1.0"

__all__ = [
    "METHODS",
    "Discriminator",
    "DiscriminatorCallback",
    "DiscriminatorTrainer",
    "InputSpec",
    "LearnedReward",
    "Rank2RewardVecWrapper",
    "Rank2RewardWrapper",
    "Ranker",
    "RewardTerms",
    "ScoredReplayBuffer",
    "evaluate_ranker",
    "fit_ranker",
    "overlapped",
]
