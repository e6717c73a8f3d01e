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
        >>> # skipped: needs a ranker fitted on video, and an env that renders
        >>> camera = CameraFrames.for_model(ranker)  # doctest: +SKIP
        >>> env = Rank2RewardWrapper(env, ranker, disc, reward_input_fn=camera,
        ...                          reward_input_space=camera.space(ranker))  # doctest: +SKIP

    With a frozen ``encoder``, the reward input is the frame's feature vector: the encoder runs once per frame
    and the replay buffer's relabelling only runs the small heads.

    :param preprocessing: crop, resize and flip of the raw frames (subsampling does not apply to live frames)
    :param encoder: the frozen encoder the model's input comes from, if any
    :param frame_size: ``(width, height)`` in pixels that preprocessed frames must have (``None``: any)
    """

    def __init__(self, preprocessing: FramePreprocessing, encoder: FrozenEncoder | None = None,
                 frame_size: tuple[int, int] | None = None) -> None:
        self.preprocessing = preprocessing
        self.encoder = encoder
        self.frame_size = frame_size
        self.last_frame: np.ndarray | None = None
        """The last preprocessed frame (before the encoder): what the reward saw, for reward videos."""

    @classmethod
    def for_model(cls, model: RewardModel) -> CameraFrames:
        """The camera input of a model trained on video (its saved preprocessing, encoder and frame size)."""
        return cls(model.preprocessing, model.input_encoder, cls.network_frame_size(model))

    @staticmethod
    def space(model: RewardModel) -> gym.spaces.Box:
        """The space of the inputs the model takes (frames, or features of a frozen encoder)."""
        if model.spec.kind == "image":
            return gym.spaces.Box(0, 255, model.spec.shape, np.uint8)
        return gym.spaces.Box(-np.inf, np.inf, model.spec.shape, model.input_dtype)

    @staticmethod
    def network_frame_size(model: RewardModel) -> tuple[int, int] | None:
        """``(width, height)`` of the frames the model's network (or its frozen encoder) takes, where known."""
        if model.spec.kind == "image":
            height, width = model.spec.shape[1:] if model.spec.layout == "chw" else model.spec.shape[:2]
            return (int(width), int(height))
        # a frozen encoder of a known architecture saves its (height, width, channels)
        shape = model.input_encoder.config.architecture.get("shape") if model.input_encoder is not None else None
        return (int(shape[1]), int(shape[0])) if shape else None

    @classmethod
    def check_frame_size(cls, model: RewardModel, width: int, height: int) -> None:
        """
        Refuse a camera whose frames the model cannot take after its preprocessing.

        :param model: the ranker or discriminator fed by the camera
        :param width: the rendered frames' width, in pixels
        :param height: their height, in pixels
        """
        expected = cls.network_frame_size(model)
        got = model.preprocessing.output_size(width, height)
        if expected is not None and got != expected:
            raise ValueError(_size_mismatch(width, height, got, expected))

    def __call__(self, env: gym.Env, obs: Any) -> np.ndarray:
        return self.from_frame(env.render())

    def from_frame(self, frame: Any) -> np.ndarray:
        """
        The reward input of one raw frame, as :meth:`__call__` makes it from a render (used for goal images too).

        :param frame: an ``(H, W, 3)`` uint8 RGB frame, as the environment renders it
        """
        if not isinstance(frame, np.ndarray) or frame.ndim != 3 or frame.dtype != np.uint8:
            raise ValueError("the environment must render RGB frames (render_mode='rgb_array'); "
                             f"render() returned {type(frame).__name__} {getattr(frame, 'shape', '')}")
        raw_height, raw_width = frame.shape[:2]
        frame = self.preprocessing(frame)
        if self.frame_size is not None and (frame.shape[1], frame.shape[0]) != self.frame_size:
            raise ValueError(_size_mismatch(raw_width, raw_height, (frame.shape[1], frame.shape[0]), self.frame_size))
        self.last_frame = frame
        return frame if self.encoder is None else self.encoder(frame[None])[0]


def _size_mismatch(width: int, height: int, got: tuple[int, int], expected: tuple[int, int]) -> str:
    resized = "" if (width, height) == got else f", {got[0]}x{got[1]} after the model's preprocessing"
    return (f"the camera renders {width}x{height} frames{resized}, but the model takes {expected[0]}x{expected[1]} "
            "(its training frames' size): render at that size (train: --frame-size, or leave it out to take the "
            "recording's), or fit the model with --size to resize every frame")
