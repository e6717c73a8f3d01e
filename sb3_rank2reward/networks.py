"""Networks that map a batch of states to one logit each: an encoder (MLP for vectors, CNN for images) and a head."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from sb3_rank2reward.spaces import InputSpec

# Normalised state features are clipped like VecNormalize does, so that states far from the expert data
# (policy states early in training) cannot blow up the logits.
FEATURE_CLIP = 10.0
MIN_STD = 1e-3
MAX_WIDTH = 2**16
"""The widest layer a network may have (units or channels): a config asking for more is refused on loading."""
MAX_PARAMETERS = 2**28
"""The most weights a network may have (1 GiB of float32): a config asking for more is refused before any is
allocated."""
UNSPLIT_HIDDEN_SIZES = "unsplit_hidden_sizes"
"""Key of ``NetworkConfig.extra`` for a ranker split at its trunk: the head sizes of the ranker before the split,
which a discriminator beside it takes by default (the split head's first layer is the ranker's projection)."""


@dataclass
class NetworkConfig:
    """
    Architecture of a :class:`ScoreNetwork`; saved as JSON next to the weights.

    :param spec: what the network takes as input
    :param hidden_sizes: sizes of the hidden layers of the head
    :param cnn_channels: output channels of the convolutional layers (images only)
    :param cnn_features: size of the feature vector the CNN produces (images only)
    :param random_shift: images only: in training mode, shift each image by up to this many pixels
        (replicate-pad, then random crop, as in DrQ); 0 turns it off
    :param color_jitter: images only: in training mode, scale each image's brightness, contrast and saturation
        by factors drawn from ``[1 - color_jitter, 1 + color_jitter]``; 0 turns it off
    :param rotation: images only: in training mode, rotate each image by an angle drawn from
        ``[-rotation, rotation]`` degrees (edges repeated); 0 turns it off
    :param feature_clip: vectors only: standardised features are clipped to ``[-feature_clip, feature_clip]``;
        ``None`` passes them through unclipped (e.g. a head split off an image network, which must compute
        exactly what it computed before)
    """

    spec: InputSpec
    hidden_sizes: tuple[int, ...] = (256, 256)
    cnn_channels: tuple[int, ...] = (32, 64, 64)
    cnn_features: int = 256
    random_shift: int = 0
    feature_clip: float | None = FEATURE_CLIP
    extra: dict[str, Any] = field(default_factory=dict)
    color_jitter: float = 0.0
    rotation: float = 0.0

    def __post_init__(self) -> None:
        check_augmentation(self.color_jitter, self.rotation)
        if self.spec.kind != "image" and (self.color_jitter or self.rotation):
            raise ValueError(f"color_jitter and rotation augment images, not {self.spec.kind} states")
        # refused before any weight is allocated: a config.json from elsewhere may ask for anything
        for name in ("hidden_sizes", "cnn_channels"):
            for width in getattr(self, name):
                if not isinstance(width, int | np.integer) or isinstance(width, bool) or not 1 <= width <= MAX_WIDTH:
                    raise ValueError(f"{name} must hold whole numbers from 1 to {MAX_WIDTH}, not {width!r}")
        if not isinstance(self.cnn_features, int | np.integer) or not 1 <= self.cnn_features <= MAX_WIDTH:
            raise ValueError(f"cnn_features must be a whole number from 1 to {MAX_WIDTH}, not {self.cnn_features!r}")
        if self.spec.kind == "image" and not self.cnn_channels:
            raise ValueError("cnn_channels must list at least one convolution for an image input")
        count = self.parameter_count()
        if count > MAX_PARAMETERS:
            raise ValueError(f"this network would have {count:,} weights (spec {self.spec.shape}, hidden_sizes "
                             f"{list(self.hidden_sizes)}, cnn_channels {list(self.cnn_channels)}, cnn_features "
                             f"{self.cnn_features}), more than the {MAX_PARAMETERS:,} allowed")

    def parameter_count(self) -> int:
        """How many weights the network has, computed from the sizes alone (nothing is allocated)."""
        spec, count = self.spec, 0
        if spec.kind == "image":
            n_channels, height, width = spec.channels_first_shape
            for n_out, kernel, stride in zip(self.cnn_channels, *conv_layout(height, width), strict=False):
                count += (n_channels * kernel * kernel + 1) * n_out
                height, width, n_channels = (height - kernel) // stride + 1, (width - kernel) // stride + 1, n_out
            count += (max(height, 0) * max(width, 0) * n_channels + 1) * self.cnn_features
            n_features = self.cnn_features
        else:
            n_features = int(np.prod(spec.shape, dtype=np.int64))
        sizes = [n_features * (2 if spec.goal else 1), *self.hidden_sizes, 1]
        return count + sum((n_in + 1) * n_out for n_in, n_out in itertools.pairwise(sizes))

    def to_json(self) -> dict[str, Any]:
        """The architecture as JSON data (saved in ``config.json``)."""
        return {
            "spec": self.spec.to_json(),
            "hidden_sizes": list(self.hidden_sizes),
            "cnn_channels": list(self.cnn_channels),
            "cnn_features": self.cnn_features,
            "random_shift": self.random_shift,
            "feature_clip": self.feature_clip,
            "extra": self.extra,
            **({"color_jitter": self.color_jitter} if self.color_jitter else {}),  # older readers: absent is 0
            **({"rotation": self.rotation} if self.rotation else {}),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> NetworkConfig:
        """Rebuild the architecture from :meth:`to_json`'s data."""
        return cls(
            spec=InputSpec.from_json(data["spec"]),
            hidden_sizes=tuple(data["hidden_sizes"]),
            cnn_channels=tuple(data["cnn_channels"]),
            cnn_features=int(data["cnn_features"]),
            random_shift=int(data.get("random_shift", 0)),
            feature_clip=data.get("feature_clip", FEATURE_CLIP),
            extra=dict(data.get("extra", {})),
            color_jitter=float(data.get("color_jitter", 0.0)),
            rotation=float(data.get("rotation", 0.0)),
        )


def check_augmentation(color_jitter: float, rotation: float) -> None:
    """
    Refuse augmentation strengths no image can take.

    :param color_jitter: the largest relative change of brightness, contrast and saturation, in ``[0, 1)``
    :param rotation: the largest rotation, degrees, in ``[0, 180]``
    """
    if not 0 <= color_jitter < 1:  # NaN fails too
        raise ValueError(f"color_jitter must lie in [0, 1), not {color_jitter}")
    if not 0 <= rotation <= 180:
        raise ValueError(f"rotation must lie in [0, 180] degrees, not {rotation}")


def mlp(sizes: list[int]) -> nn.Sequential:
    """Linear layers with ReLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i, (n_in, n_out) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(n_in, n_out))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU(inplace=True))  # in place: less memory traffic when scoring large batches
    return nn.Sequential(*layers)


def random_shift(images: torch.Tensor, pad: int) -> torch.Tensor:
    """
    Shift each image of a batch ``(N, C, H, W)`` by a random offset of up to ``pad`` pixels (replicate padding).

    :param images: float images
    :param pad: the largest shift
    """
    n, c, h, w = images.shape
    padded = F.pad(images, (pad, pad, pad, pad), mode="replicate")
    dy = torch.randint(0, 2 * pad + 1, (n,))
    dx = torch.randint(0, 2 * pad + 1, (n,))
    rows = (dy[:, None] + torch.arange(h))[:, None, :, None]
    cols = (dx[:, None] + torch.arange(w))[:, None, None, :]
    return padded[torch.arange(n)[:, None, None, None], torch.arange(c)[None, :, None, None], rows, cols]


def color_jitter(images: torch.Tensor, strength: float) -> torch.Tensor:
    """
    Scale each image's brightness, contrast and saturation by random factors in ``[1 - strength, 1 + strength]``.

    :param images: float images in [0, 1], ``(N, C, H, W)``
    :param strength: the largest relative change
    """
    n = images.shape[0]
    brightness, contrast, saturation = (1 + strength * (2 * torch.rand(3, n, 1, 1, 1) - 1)).to(images.device)
    images = images * brightness
    mean = images.mean(dim=(1, 2, 3), keepdim=True)
    images = (images - mean) * contrast + mean
    gray = images.mean(dim=1, keepdim=True)
    return ((images - gray) * saturation + gray).clamp(0.0, 1.0)


def random_rotation(images: torch.Tensor, degrees: float) -> torch.Tensor:
    """
    Rotate each image about its centre by a random angle in ``[-degrees, degrees]`` (edge pixels repeated).

    :param images: float images ``(N, C, H, W)``
    :param degrees: the largest angle
    """
    angle = torch.deg2rad(degrees * (2 * torch.rand(images.shape[0]) - 1)).to(images.device)
    cos, sin, zero = torch.cos(angle), torch.sin(angle), torch.zeros_like(angle)
    theta = torch.stack([torch.stack([cos, -sin, zero], 1), torch.stack([sin, cos, zero], 1)], 1)
    grid = F.affine_grid(theta, list(images.shape), align_corners=False)
    return F.grid_sample(images, grid, padding_mode="border", align_corners=False)


def conv_layout(height: int, width: int) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The kernel sizes and strides of :class:`ImageEncoder`'s convolutions for frames of this size."""
    if min(height, width) < 36:  # small frames: a gentler first layer keeps a spatial map
        return (3, 3, 3), (2, 1, 1)
    return (8, 4, 3), (4, 2, 1)


class ImageEncoder(nn.Module):
    """
    A small CNN for uint8 images (HWC or CHW), scaled to [0, 1] inside.

    :param spec: an image spec
    :param channels: output channels of the three convolutions
    :param features: size of the output feature vector
    :param shift: random-shift augmentation in training mode (pixels; 0 for none)
    :param jitter: colour-jitter augmentation in training mode (see :func:`color_jitter`; 0 for none)
    :param rotation: rotation augmentation in training mode (degrees; 0 for none)
    """

    def __init__(self, spec: InputSpec, channels: tuple[int, ...], features: int, shift: int = 0,
                 jitter: float = 0.0, rotation: float = 0.0) -> None:
        super().__init__()
        self.shift, self.jitter, self.rotation = shift, jitter, rotation
        self.channels_last = spec.layout == "hwc"
        n_channels, height, width = spec.channels_first_shape
        kernels, strides = conv_layout(height, width)
        convs: list[nn.Module] = []
        n_in = n_channels
        for n_out, kernel, stride in zip(channels, kernels, strides, strict=False):
            convs += [nn.Conv2d(n_in, n_out, kernel, stride), nn.ReLU()]
            n_in = n_out
        self.convs = nn.Sequential(*convs, nn.Flatten())
        with torch.no_grad():
            try:
                n_flat = self.convs(torch.zeros(1, n_channels, height, width)).shape[1]
            except RuntimeError as error:
                raise ValueError(f"frames of {height}x{width} pixels are too small for the CNN encoder "
                                 "(resize them to 16x16 or more, e.g. --size 32)") from error
        self.linear = nn.Sequential(nn.Linear(n_flat, features), nn.ReLU())

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if self.channels_last:
            images = images.permute(0, 3, 1, 2)
        images = images.float() / 255.0
        if self.training and self.jitter > 0:
            images = color_jitter(images, self.jitter)
        if self.training and self.rotation > 0:
            images = random_rotation(images, self.rotation)
        if self.training and self.shift > 0:
            images = random_shift(images, self.shift)
        return self.linear(self.convs(images))


class VectorEncoder(nn.Module):
    """
    Standardises state vectors with statistics of the expert data (buffers, saved with the weights).

    :param spec: a vector spec
    :param clip: standardised features are clipped to ``[-clip, clip]`` (``None``: not clipped)
    """

    mean: torch.Tensor  # registered buffers (nn.Module.__getattr__ types them as Tensor | Module)
    std: torch.Tensor

    def __init__(self, spec: InputSpec, clip: float | None = FEATURE_CLIP) -> None:
        super().__init__()
        self.clip = clip
        n_features = int(np.prod(spec.shape))
        self.register_buffer("mean", torch.zeros(n_features))
        self.register_buffer("std", torch.ones(n_features))
        self.n_features = n_features

    def set_statistics(self, states: np.ndarray) -> None:
        """Fit the standardisation to a set of states, shape ``(n, *spec.shape)``."""
        flat = torch.as_tensor(np.asarray(states, dtype=np.float32).reshape(len(states), -1))
        self.mean.copy_(flat.mean(0))
        self.std.copy_(flat.std(0, unbiased=False).clamp_min(MIN_STD))

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        flat = states.reshape(states.shape[0], -1)
        if bool((self.mean == 0).all()) and bool((self.std == 1).all()):
            # nothing to standardise (a conv trunk's features, as D reads them beside a split ranker): two passes
            # over the batch fewer, which count where a replay batch of wide inputs is scored as it is drawn
            own = flat.to(torch.float32, copy=True)  # a tensor of its own: the caller's is never clipped or returned
            return own if self.clip is None else own.clamp_(-self.clip, self.clip)
        # one new tensor, then in place: wide inputs are memory-bound here
        standardised = flat.float().sub_(self.mean) if flat.dtype != torch.float32 else flat - self.mean
        standardised.div_(self.std)
        return standardised if self.clip is None else standardised.clamp_(-self.clip, self.clip)


class ScoreNetwork(nn.Module):
    """
    Maps a batch of states to one logit per state: ``encoder -> MLP head -> scalar``.

    :param config: the architecture
    """

    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        self.config = config
        spec = config.spec
        if spec.kind == "image":
            self.encoder: nn.Module = ImageEncoder(spec, config.cnn_channels, config.cnn_features, config.random_shift,
                                                   config.color_jitter, config.rotation)
            n_features = config.cnn_features
        else:
            self.encoder = VectorEncoder(spec, config.feature_clip)
            n_features = self.encoder.n_features
        self.goal = spec.goal
        # goal-conditioned: one shared encoder for state and goal, their features concatenated
        self.head = mlp([n_features * (2 if spec.goal else 1), *config.hidden_sizes, 1])

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        """:return: logits of shape ``(batch,)``"""
        return self.head(self.head_input(states)).squeeze(-1)

    def set_statistics(self, states: np.ndarray) -> None:
        """Vector inputs: standardise with the mean and standard deviation of ``states`` (:class:`VectorEncoder`)."""
        if not isinstance(self.encoder, VectorEncoder):
            raise ValueError("only networks of vector states standardise their inputs")
        self.encoder.set_statistics(states)

    def goal_part(self, goals: torch.Tensor) -> torch.Tensor:
        """
        Goal-conditioned: the goals' share of the head's first layer, its bias included, shape ``(k, hidden)``.
        The first layer is linear in the concatenated features, so a goal shared by many states is encoded and
        projected once (:meth:`forward_with_goal_part`).

        :param goals: a batch of goals, shape ``(k, *spec.shape)``
        """
        first, d = self._first_layer()
        return torch.addmm(first.bias, self.encoder(goals), first.weight[:, d:].T)

    def forward_with_goal_part(self, states: torch.Tensor, goal_part: torch.Tensor) -> torch.Tensor:
        """
        Logits of states with the goals whose :meth:`goal_part` is given, row for row: what :meth:`forward` gives
        the states and goals stacked, to float rounding.

        :param states: a batch of states, shape ``(n, *spec.shape)``
        :param goal_part: each state's goal part, shape ``(n, hidden)``
        :return: logits of shape ``(n,)``
        """
        first, d = self._first_layer()
        return self.head[1:](torch.addmm(goal_part, self.encoder(states), first.weight[:, :d].T)).squeeze(-1)

    def _first_layer(self) -> tuple[nn.Linear, int]:
        first = self.head[0]
        if not (self.goal and isinstance(first, nn.Linear)):
            raise ValueError("only goal-conditioned networks have a goal part")
        return first, first.in_features // 2

    def head_input(self, states: torch.Tensor) -> torch.Tensor:
        """The features the head sees, e.g. for mixup in feature space."""
        if not self.goal:
            return self.encoder(states)
        features = self.encoder(states.flatten(0, 1))  # (batch * 2, d): states and goals in one pass
        return features.reshape(states.shape[0], -1)
