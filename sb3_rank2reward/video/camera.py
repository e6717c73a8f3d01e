"""Camera frames as the reward's input, preprocessed exactly as the ranker's training frames were."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from sb3_rank2reward.base import RewardModel
from sb3_rank2reward.video.preprocess import FramePreprocessing


class CameraFrames:
    """
    A ``reward_input_fn`` for :class:`~sb3_rank2reward.wrappers.Rank2RewardWrapper`: renders the environment
    (``render_mode="rgb_array"``) and preprocesses the frame as the model's training frames were.

    Example:
        >>> camera = CameraFrames.for_model(ranker)  # doctest: +SKIP
        >>> env = Rank2RewardWrapper(env, ranker, disc, reward_input_fn=camera,
        ...                          reward_input_space=camera.space(ranker))  # doctest: +SKIP

    :param preprocessing: crop, resize and flip of the raw frames (subsampling does not apply to live frames)
    """

    def __init__(self, preprocessing: FramePreprocessing) -> None:
        self.preprocessing = preprocessing

    @classmethod
    def for_model(cls, model: RewardModel) -> CameraFrames:
        """The camera input of a model trained on video (its saved ``frame_preprocessing``)."""
        return cls(FramePreprocessing.from_json(model.frame_preprocessing))

    @staticmethod
    def space(model: RewardModel) -> gym.spaces.Box:
        """The space of the frames the model takes."""
        return gym.spaces.Box(0, 255, model.spec.shape, np.uint8)

    def __call__(self, env: gym.Env, obs: Any) -> np.ndarray:
        frame = env.render()
        if not isinstance(frame, np.ndarray) or frame.ndim != 3 or frame.dtype != np.uint8:
            raise ValueError("the environment must render RGB frames (render_mode='rgb_array'); "
                             f"render() returned {type(frame).__name__} {getattr(frame, 'shape', '')}")
        return self.preprocessing(frame)
