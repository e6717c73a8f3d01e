"""Frozen pretrained image encoders loaded from a local file, and an on-disk cache of their features."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import logging
import os
import warnings
import zipfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from sb3_rank2reward.networks import ImageEncoder
from sb3_rank2reward.serialization import unreadable_reason
from sb3_rank2reward.spaces import InputSpec

ENCODER_FILE = "encoder.pt"
ENCODE_CHUNK = 256  # frames per forward pass
FEATURE_DTYPES = ("float32", "float16")


@dataclass(frozen=True)
class EncoderConfig:
    """
    How to rebuild and feed a frozen encoder.

    :param kind: ``"torchscript"`` (a ``torch.jit`` module file), ``"export"`` (a ``torch.export`` program,
        ``.pt2``), ``"small_cnn"`` (a state dict of this package's :class:`~sb3_rank2reward.networks.ImageEncoder`)
        or ``"conv_trunk"`` (the convolutional layers of one, without its final projection: a ranker's trunk,
        see :func:`~sb3_rank2reward.trunk.split_ranker`)
    :param mean: per-channel mean subtracted from pixels scaled to [0, 1]
    :param std: per-channel standard deviation they are divided by
    :param architecture: for ``small_cnn`` and ``conv_trunk``: ``shape`` (H, W, C), ``channels``, ``features``
    :param sha256: checksum of the weights file, checked on load
    :param feature_dtype: ``"float32"``, or ``"float16"`` to halve the memory of stored features (the encoder
        rounds its output, so every consumer sees the same values)
    """

    kind: str
    mean: tuple[float, ...] = (0.0, 0.0, 0.0)
    std: tuple[float, ...] = (1.0, 1.0, 1.0)
    architecture: dict[str, Any] = field(default_factory=dict)
    sha256: str = ""
    feature_dtype: str = "float32"

    def __post_init__(self) -> None:
        if self.feature_dtype not in FEATURE_DTYPES:
            raise ValueError(f"feature_dtype must be one of {FEATURE_DTYPES}, not {self.feature_dtype!r}")

    def to_json(self) -> dict[str, Any]:
        """The settings as JSON data (saved in a ranker's ``config.json``)."""
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> EncoderConfig:
        """Rebuild the settings from :meth:`to_json`'s data."""
        return cls(kind=data["kind"], mean=tuple(data["mean"]), std=tuple(data["std"]),
                   architecture=dict(data.get("architecture", {})), sha256=data.get("sha256", ""),
                   feature_dtype=data.get("feature_dtype", "float32"))


class FrozenEncoder:
    """
    A pretrained image encoder that is never trained: always in eval mode, no gradients.

    Example:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "encoder.ts"  # a pretrained network, as a TorchScript file
        >>> torch.jit.script(nn.Sequential(nn.Conv2d(3, 4, 8, stride=8), nn.Flatten())).save(str(path))
        >>> encoder = FrozenEncoder.from_file(path, kind="torchscript",
        ...                                   mean=(0.485, 0.456, 0.406), std=(0.229, 0.224, 0.225))
        >>> encoder(np.zeros((2, 16, 16, 3), np.uint8)).shape  # (N, H, W, 3) uint8 -> (N, D) float32
        (2, 16)

    :param module: the network, taking ``(N, 3, H, W)`` float images
    :param config: how it was built and how its input is normalised
    :param weights: the bytes of its weights file (kept to save it with the ranker)
    """

    def __init__(self, module: nn.Module, config: EncoderConfig, weights: bytes) -> None:
        # a torch.export program cannot switch modes: it keeps the one it was exported in (export in eval mode)
        with contextlib.suppress(NotImplementedError):
            module.eval()
        self.module = module
        for parameter in self.module.parameters():  # (ScriptModules have no requires_grad_)
            parameter.requires_grad = False
        self.config = config
        self.weights = weights
        self.mean = torch.tensor(config.mean, dtype=torch.float32).view(1, -1, 1, 1)
        self.std = torch.tensor(config.std, dtype=torch.float32).view(1, -1, 1, 1)

    @classmethod
    def from_file(cls, path: str | os.PathLike, kind: str = "torchscript",
                  mean: Sequence[float] = (0.0, 0.0, 0.0), std: Sequence[float] = (1.0, 1.0, 1.0),
                  architecture: dict[str, Any] | None = None) -> FrozenEncoder:
        """
        Load an encoder from a local file.

        :param path: a TorchScript file (``kind="torchscript"``) or a state dict (``kind="small_cnn"``)
        :param kind: see :class:`EncoderConfig`
        :param mean: input normalisation, per channel, of pixels in [0, 1]
        :param std: input normalisation, per channel
        :param architecture: for ``small_cnn``: ``shape`` (H, W, C), ``channels``, ``features``
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: encoder file not found")
        weights = path.read_bytes()
        config = EncoderConfig(kind, tuple(mean), tuple(std), dict(architecture or {}),
                               hashlib.sha256(weights).hexdigest())
        return cls(_build(config, weights, str(path)), config, weights)

    @classmethod
    def from_bytes(cls, config: EncoderConfig, weights: bytes, name: str) -> FrozenEncoder:
        """Rebuild from a saved config and weights, checking the checksum."""
        digest = hashlib.sha256(weights).hexdigest()
        if config.sha256 and digest != config.sha256:
            raise ValueError(f"{name}: checksum {digest[:12]} does not match the saved {config.sha256[:12]}")
        return cls(_build(config, weights, name), config, weights)

    @torch.inference_mode()
    def __call__(self, frames: np.ndarray) -> np.ndarray:
        """Features of ``(N, H, W, 3)`` uint8 frames, ``(N, D)`` of ``config.feature_dtype``, in chunks."""
        frames = np.asarray(frames)
        if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
            raise ValueError(f"the encoder takes (N, H, W, 3) uint8 frames, got {frames.shape} {frames.dtype}")
        out = []
        for i in range(0, len(frames), ENCODE_CHUNK):
            x = torch.from_numpy(np.ascontiguousarray(frames[i : i + ENCODE_CHUNK])).permute(0, 3, 1, 2)
            x = (x.float() / 255.0 - self.mean) / self.std
            out.append(self.module(x).reshape(len(x), -1).float())
        dtype = np.dtype(self.config.feature_dtype)
        return torch.cat(out).numpy().astype(dtype, copy=False) if out else np.zeros((0, 0), dtype)

    @property
    def fingerprint(self) -> str:
        """Identifies weights and normalisation (for the feature cache)."""
        return hashlib.sha256(json.dumps(self.config.to_json(), sort_keys=True).encode()).hexdigest()[:16]


def _build(config: EncoderConfig, weights: bytes, name: str) -> nn.Module:
    if config.kind in ("small_cnn", "conv_trunk"):
        required = ("shape",) if config.kind == "small_cnn" else ("shape", "channels")
        missing = " and ".join(repr(key) for key in required if key not in config.architecture)
        if missing:
            raise ValueError(f"{name}: a {config.kind!r} encoder's architecture needs {missing}"
                             ' (--encoder-arch gives it, as JSON: {"shape": [H, W, 3], "channels": [32, 64, 64], '
                             '"features": 256})')
    try:
        if config.kind == "torchscript":
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)  # still supported; torch.export is the other
                return torch.jit.load(io.BytesIO(weights), map_location="cpu")
        if config.kind == "export":
            return _load_export_program(weights).module()
        if config.kind == "small_cnn":
            arch = config.architecture
            spec = InputSpec(shape=tuple(arch["shape"]), kind="image", layout="hwc")
            module = _ChannelsFirst(ImageEncoder(spec, tuple(arch.get("channels", (32, 64, 64))),
                                                 int(arch.get("features", 256))))
            state = torch.load(io.BytesIO(weights), map_location="cpu", weights_only=True)
            module.encoder.load_state_dict(state)
            return module
        if config.kind == "conv_trunk":
            arch = config.architecture
            spec = InputSpec(shape=tuple(arch["shape"]), kind="image", layout="hwc")
            convs = ImageEncoder(spec, tuple(arch["channels"]), int(arch.get("features", 1))).convs
            convs.load_state_dict(torch.load(io.BytesIO(weights), map_location="cpu", weights_only=True))
            return convs  # (N, 3, H, W) in [0, 1] -> flattened conv map
    except Exception as error:  # torch raises many types for files it cannot read
        raise ValueError(f"{name}: cannot load it as a {config.kind!r} encoder ({error})") from error
    raise ValueError(f"{name}: unknown encoder kind {config.kind!r} (torchscript, export, small_cnn or conv_trunk)")


def _load_export_program(weights: bytes) -> torch.export.ExportedProgram:
    """A ``torch.export`` program from its bytes; a file of another kind is refused with one reason."""
    # torch.export.load logs a multi-line traceback (logger "torch.export") before raising on a file that is not
    # a .pt2 archive, and its message points at those lines: mute them and say what the file is not
    export_log = logging.getLogger("torch.export")
    level = export_log.level
    export_log.setLevel(logging.CRITICAL)
    try:
        return torch.export.load(io.BytesIO(weights))
    except (RuntimeError, zipfile.BadZipFile, KeyError) as error:
        raise ValueError("not a torch.export program, which torch.export.save writes") from error
    finally:
        export_log.setLevel(level)


class _ChannelsFirst(nn.Module):
    """Feeds normalised (N, 3, H, W) input to an ImageEncoder, bypassing its own uint8 scaling."""

    def __init__(self, encoder: ImageEncoder) -> None:
        super().__init__()
        self.encoder = encoder
        encoder.channels_last = False

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder.linear(self.encoder.convs(x))


class FeatureCache:
    """
    Encoder features of whole trajectories, on disk, keyed by file, its size and time, the preprocessing and
    the encoder, so that training again on the same videos does not encode them again.

    :param folder: where the ``.npy`` files go
    """

    def __init__(self, folder: str | os.PathLike) -> None:
        self.folder = Path(folder)

    def _path(self, source: Path, preprocessing: dict, encoder: FrozenEncoder, part: str) -> Path:
        stat = source.stat()
        named = [str(source.resolve()), stat.st_size, stat.st_mtime_ns, preprocessing, encoder.fingerprint]
        key = json.dumps([*named, part] if part else named, sort_keys=True)  # the keys of whole files as they were
        return self.folder / f"{hashlib.sha256(key.encode()).hexdigest()[:24]}.npy"

    def get(self, source: Path, preprocessing: dict, encoder: FrozenEncoder, part: str = "") -> np.ndarray | None:
        """
        The cached features of a file, or ``None`` if there are none for this file, preprocessing and encoder.

        A damaged entry (empty, cut short, not an array: a disk filled up, a copy stopped) counts as none, with
        a warning naming it: the features are computed again and :meth:`put` replaces it.

        :param source: the video or frame folder
        :param preprocessing: the preprocessing's JSON data
        :param encoder: the encoder
        :param part: which trajectory of the file (a LeRobot episode's :attr:`~.EpisodeSpan.key`; ``""``: all of it)
        """
        path = self._path(source, preprocessing, encoder, part)
        if not path.exists():
            return None
        try:
            features = np.load(path, allow_pickle=False)
            if not isinstance(features, np.ndarray) or features.ndim != 2:
                raise ValueError(f"an array of shape {getattr(features, 'shape', None)}, not (T, D)")
            return features
        except (OSError, ValueError, EOFError) as error:  # np.load raises these for files it cannot read
            warnings.warn(f"{path}: damaged feature-cache entry of {source} ({unreadable_reason(path, error)}): "
                          "encoding it again",
                          UserWarning, stacklevel=2)
            return None

    def put(self, source: Path, preprocessing: dict, encoder: FrozenEncoder, features: np.ndarray,
            part: str = "") -> None:
        """
        Cache the features of a file.

        :param source: the video or frame folder
        :param preprocessing: the preprocessing's JSON data
        :param encoder: the encoder
        :param features: its features, shape ``(T, D)``
        :param part: which trajectory of the file (see :meth:`get`)
        """
        path = self._path(source, preprocessing, encoder, part)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp.npy")
        np.save(tmp, features)
        os.replace(tmp, path)
