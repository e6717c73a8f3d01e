"""The learned reward's input when it is not the observation: camera frames, preprocessed like the training frames."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from sb3_rank2reward.reward_model import RewardModel
from sb3_rank2reward.video.encoders import FrozenEncoder
from sb3_rank2reward.video.preprocess import FramePreprocessing


class CameraFrames:
    """
    A ``reward_input_fn`` for :class:`~sb3_rank2reward.wrappers.Rank2RewardWrapper`: renders the environment
    (``render_mode="rgb_array"``) and preprocesses the frame as the model's training frames were.

    Example:
        >>> camera = CameraFrames.for_model(ranker)  # doctest: +SKIP
        >>> env = Rank2RewardWrapper(env, ranker, disc, reward_input_fn=camera,
        ...                          reward_input_space=camera.space(ranker))  # doctest: +SKIP

    With a frozen ``encoder``, the reward input is the frame's feature vector: the encoder runs once per frame
    and the replay buffer's relabelling only runs the small heads.

    :param preprocessing: crop, resize and flip of the raw frames (subsampling does not apply to live frames)
    :param encoder: the frozen encoder the model's input comes from, if any
    """

    def __init__(self, preprocessing: FramePreprocessing, encoder: FrozenEncoder | None = None) -> None:
        self.preprocessing = preprocessing
        self.encoder = encoder

    @classmethod
    def for_model(cls, model: RewardModel) -> CameraFrames:
        """The camera input of a model trained on video (its saved preprocessing and encoder)."""
        return cls(model.preprocessing, model.input_encoder)

    @staticmethod
    def space(model: RewardModel) -> gym.spaces.Box:
        """The space of the inputs the model takes (frames, or features of a frozen encoder)."""
        if model.spec.kind == "image":
            return gym.spaces.Box(0, 255, model.spec.shape, np.uint8)
        return gym.spaces.Box(-np.inf, np.inf, model.spec.shape, model.input_dtype)

    def __call__(self, env: gym.Env, obs: Any) -> np.ndarray:
        frame = env.render()
        if not isinstance(frame, np.ndarray) or frame.ndim != 3 or frame.dtype != np.uint8:
            raise ValueError("the environment must render RGB frames (render_mode='rgb_array'); "
                             f"render() returned {type(frame).__name__} {getattr(frame, 'shape', '')}")
        frame = self.preprocessing(frame)
        return frame if self.encoder is None else self.encoder(frame[None])[0]
