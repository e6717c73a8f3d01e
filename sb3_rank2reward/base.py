"""Deprecated: :class:`RewardModel` lives in :mod:`sb3_rank2reward.reward_model`."""

import warnings

from sb3_rank2reward.reward_model import RewardModel

warnings.warn("sb3_rank2reward.base is deprecated: import RewardModel from sb3_rank2reward.reward_model",
              DeprecationWarning, stacklevel=2)

__all__ = ["RewardModel"]
