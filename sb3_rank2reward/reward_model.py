"""What the ranker and the discriminator share: a scoring network over states, batched scoring, save and load."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch
from torch import nn

from sb3_rank2reward.networks import NetworkConfig, ScoreNetwork
from sb3_rank2reward.serialization import CONFIG_FILE, load_model_dir, save_model_dir
from sb3_rank2reward.spaces import InputSpec
from sb3_rank2reward.video.encoders import ENCODER_FILE, EncoderConfig, FrozenEncoder
from sb3_rank2reward.video.preprocess import FramePreprocessing

SelfRewardModel = TypeVar("SelfRewardModel", bound="RewardModel")

# States per forward pass when scoring large batches: small enough that activations stay in cache (4096
# vectors scored 1M states 1.5x faster than 65536 on 2 cores) and image batches stay within memory. Wide
# vectors (a conv trunk's 3136 features) get fewer per pass: about 2M values, 2x faster than 4096 rows of them.
SCORE_CHUNK = {"vector": 4096, "image": 256}
VALUES_PER_CHUNK = 2**21


class RewardModel(nn.Module):
    """
    A network that gives each state one logit, with a JSON + weights persistence format.

    :param config: the network's architecture
    :param frame_preprocessing: for models of camera frames, how raw frames become inputs (JSON of
        :class:`~sb3_rank2reward.video.FramePreprocessing`), so that the reward wrapper does the same
    """

    kind: ClassVar[str] = "reward_model"

    def __init__(self, config: NetworkConfig, frame_preprocessing: dict[str, Any] | None = None) -> None:
        super().__init__()
        self.config = config
        self.frame_preprocessing = frame_preprocessing
        self.input_encoder: FrozenEncoder | None = None  # turns frames into this model's input, if any
        self.net = ScoreNetwork(config)

    @property
    def spec(self) -> InputSpec:
        """What the model takes as input."""
        return self.config.spec

    @property
    def preprocessing(self) -> FramePreprocessing:
        """How raw frames become this model's inputs (the saved :attr:`frame_preprocessing`, parsed)."""
        return FramePreprocessing.from_json(self.frame_preprocessing)

    @property
    def reads_frames(self) -> bool:
        """Whether the model was trained on video frames, so that during RL its input comes from the camera."""
        return self.frame_preprocessing is not None or self.input_encoder is not None

    @property
    def input_dtype(self) -> np.dtype:
        """The dtype of this model's inputs: uint8 frames, a frozen encoder's features, or float32 vectors."""
        if self.spec.kind == "image":
            return np.dtype(np.uint8)
        if self.input_encoder is not None:
            return np.dtype(self.input_encoder.config.feature_dtype)
        return np.dtype(np.float32)

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        """:return: one logit per state, shape ``(batch,)``, with gradients"""
        return self.net(states)

    def to_tensor(self, states: np.ndarray | torch.Tensor, what: str = "states", check: bool = True) -> torch.Tensor:
        """
        Turn a batch of states into a tensor for this model, checking shape, dtype and finiteness.

        :param states: array or tensor of shape ``(batch, *spec.shape)``
        :param what: how to name the array in error messages
        :param check: validate the batch (skip only for data validated before)
        """
        if isinstance(states, torch.Tensor):
            if check:  # checked as an array would be (a CPU tensor's array is a view, not a copy)
                self.spec.check_batch(states.detach().cpu().numpy(), what=what)
            return states
        states = np.asarray(states)
        if check:
            self.spec.check_batch(states, what=what)
        if states.dtype == np.float64:
            states = states.astype(np.float32)
        return torch.from_numpy(np.ascontiguousarray(states))

    @torch.inference_mode()
    def score(self, states: np.ndarray | torch.Tensor, what: str = "states", check: bool = True) -> torch.Tensor:
        """
        Logits of a batch of states, without gradients, in chunks of bounded size.

        :param states: array or tensor of shape ``(batch, *spec.shape)``
        :param what: how to name the array in error messages
        :param check: validate the batch (see :meth:`to_tensor`)
        :return: float32 tensor of shape ``(batch,)``
        """
        tensor = self.to_tensor(states, what=what, check=check)
        if len(tensor) == 0:  # nothing to score (the encoders cannot reshape an empty batch)
            return torch.zeros(0)
        chunk = self._score_chunk(self.spec.input_shape)
        with self._evaluating():
            if len(tensor) <= chunk:
                return self(tensor)
            return torch.cat([self(tensor[i : i + chunk]) for i in range(0, len(tensor), chunk)])

    def _score_chunk(self, shape: tuple[int, ...]) -> int:
        """States scored per pass: a bounded number of values for vectors, of frames for images."""
        chunk = SCORE_CHUNK[self.spec.kind]
        if self.spec.kind == "vector":
            chunk = max(256, min(chunk, VALUES_PER_CHUNK // max(1, int(np.prod(shape)))))
        return chunk

    @contextlib.contextmanager
    def _evaluating(self) -> Iterator[None]:
        """Eval mode (no augmentation) while scoring, each layer's own mode afterwards."""
        modes = [(module, module.training) for module in self.modules()]
        if not any(training for _, training in modes):
            yield  # already evaluating: setting the mode of every layer again costs more than a small batch's pass
            return
        self.eval()
        try:
            yield
        finally:
            for module, training in modes:  # not self.train(...): a layer left in eval (a frozen part) stays so
                module.training = training

    @torch.inference_mode()
    def score_with_goals(self, states: np.ndarray, goals: np.ndarray, goal_index: np.ndarray) -> torch.Tensor:
        """
        Logits of states each with one of a few goals: what :meth:`score` gives ``(states[i], goals[goal_index[i]])``
        stacked, to float rounding, with each goal encoded once. For inputs validated before (a replay buffer's).

        :param states: array of shape ``(n, *spec.shape)``
        :param goals: array of shape ``(k, *spec.shape)``
        :param goal_index: each state's goal, integers in ``[0, k)``, shape ``(n,)``
        :return: float32 tensor of shape ``(n,)``
        """
        states_t, goals_t = self.to_tensor(states, check=False), self.to_tensor(goals, check=False)
        if len(states_t) == 0:
            return torch.zeros(0)
        chunk = self._score_chunk(self.spec.shape)
        with self._evaluating():
            parts = torch.cat([self.net.goal_part(goals_t[i : i + chunk]) for i in range(0, len(goals_t), chunk)])
            index = torch.from_numpy(np.asarray(goal_index, dtype=np.int64))
            return torch.cat([self.net.forward_with_goal_part(states_t[i : i + chunk], parts[index[i : i + chunk]])
                              for i in range(0, len(states_t), chunk)]) - self.logit_offset

    @property
    def logit_offset(self) -> torch.Tensor | float:
        """What :meth:`forward` takes off the network's output (0; a ranker's Bradley-Terry anchor)."""
        return 0.0

    def extra_config(self) -> dict[str, Any]:
        """Settings beyond the architecture that are saved (JSON-serialisable)."""
        encoder = None if self.input_encoder is None else self.input_encoder.config.to_json()
        return {"frame_preprocessing": self.frame_preprocessing, "input_encoder": encoder}

    def save(self, path: str | os.PathLike, extra_files: dict[str, Any] | None = None,
             replaces: Collection[str] = ()) -> Path:
        """
        Save to a directory (``config.json`` + ``weights.pt``), atomically.

        :param path: the directory; an existing one is replaced only if it is an earlier save of this kind, holding
            no file but those this save writes or ``replaces`` names (else ``FileExistsError``, nothing changed)
        :param extra_files: more files to write with it, ``{name: bytes or JSON data}``, e.g. metrics or plots
        :param replaces: files an earlier save there may hold beyond this one's (paths relative to ``path``)
        """
        config = {"network": self.config.to_json(), **self.extra_config()}
        files = dict(extra_files or {})
        if self.input_encoder is not None:
            files[ENCODER_FILE] = self.input_encoder.weights
        return save_model_dir(path, self.kind, config, self.state_dict(), files, replaces={ENCODER_FILE, *replaces})

    @classmethod
    def from_config(cls: type[SelfRewardModel], config: dict[str, Any]) -> SelfRewardModel:
        """Build an untrained model from a saved config."""
        return cls(NetworkConfig.from_json(config["network"]), frame_preprocessing=config.get("frame_preprocessing"))

    @classmethod
    def load(cls: type[SelfRewardModel], path: str | os.PathLike) -> SelfRewardModel:
        """
        Load a model saved by :meth:`save`; never unpickles code.

        :param path: the directory
        """
        config, state_dict = load_model_dir(path, cls.kind)
        try:
            model = cls.from_config(config)
            FramePreprocessing.from_json(model.frame_preprocessing)  # parsed now: bad settings are named with the file
        except (KeyError, TypeError, AttributeError, ValueError) as error:
            raise ValueError(f"{Path(path) / CONFIG_FILE}: not a {cls.kind}'s settings ({type(error).__name__}: "
                             f"{error})") from error
        try:
            model.load_state_dict(state_dict)
        except RuntimeError as error:  # torch lists every mismatched tensor, one per line: keep the first
            lines = " ".join(str(error).strip().splitlines()[:2])[:300]
            raise ValueError(f"{path}: the weights do not fit the saved config ({lines})") from error
        if config.get("input_encoder"):
            file = Path(path) / ENCODER_FILE
            if not file.is_file():
                raise FileNotFoundError(f"{file} is missing: {path} was saved with a frozen input encoder")
            model.input_encoder = FrozenEncoder.from_bytes(EncoderConfig.from_json(config["input_encoder"]),
                                                           file.read_bytes(), str(file))
        model.eval()
        return model
