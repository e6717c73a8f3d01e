"""
A ranker of camera frames split at its convolutional trunk, so that a reward reads cached feature vectors.

The ranker is frozen once fitted. Its convolutional layers become a frozen input encoder (one pass per frame)
and the rest of it a head on their flattened output. The discriminator then reads the same feature vectors,
so its updates and the replay buffer's relabelling run small MLPs on stored features instead of a CNN on
stored frames. Held-out, a discriminator head on this conv map separates expert frames from other behaviour
as well as a discriminator with its own CNN does; the ranker's final 256-d projection does not (it keeps
little beyond progress), which is why the split is made before it.

A goal-conditioned ranker passes its frame and its goal image through the same CNN and concatenates the two
projections. Split, it reads the trunk features of both, and its first layer applies the projection to each
half (one block-diagonal layer), so it still scores exactly what it scored; a discriminator beside it reads
both feature vectors side by side.
"""

from __future__ import annotations

import hashlib
import io

import torch

from sb3_rank2reward.networks import UNSPLIT_HIDDEN_SIZES, ImageEncoder, NetworkConfig
from sb3_rank2reward.ranker import Ranker
from sb3_rank2reward.spaces import InputSpec
from sb3_rank2reward.video.encoders import EncoderConfig, FrozenEncoder

DISC_INPUTS = ("trunk", "frames")
"""What a discriminator of camera frames reads: the ranker's frozen conv map (``"trunk"``), or the frames
themselves through a CNN of its own (``"frames"``)."""


def can_split(ranker: Ranker) -> bool:
    """Whether :func:`split_ranker` applies: a ranker of HWC camera frames (and goal images) with its own CNN."""
    spec = ranker.spec
    return spec.kind == "image" and spec.layout == "hwc" and ranker.input_encoder is None


def split_ranker(ranker: Ranker, feature_dtype: str = "float16") -> Ranker:
    """
    The same ranker as a head on the flattened output of its own convolutional layers, which become its
    frozen ``input_encoder``. It scores what ``ranker`` scores (exactly, up to the rounding of the stored
    features to ``feature_dtype``), and its input is the feature vector of a frame (goal-conditioned: those of
    the frame and of its goal image, stacked).

    :param ranker: a fitted ranker of HWC camera frames (no frozen encoder of its own)
    :param feature_dtype: how the trunk's features are stored: ``"float16"`` (half the memory) or ``"float32"``
    :return: a new ranker; ``ranker`` is not changed
    """
    if not can_split(ranker):
        raise ValueError("only a ranker of HWC camera frames with its own CNN can be split at its trunk; this one "
                         f"takes {ranker.spec}" + (" through a frozen encoder" if ranker.input_encoder is not None
                                                   else ""))
    encoder = ranker.net.encoder
    assert isinstance(encoder, ImageEncoder)
    buffer = io.BytesIO()
    torch.save({k: v.detach().clone() for k, v in encoder.convs.state_dict().items()}, buffer)
    weights = buffer.getvalue()
    config = ranker.config
    trunk_config = EncoderConfig(
        kind="conv_trunk", architecture={"shape": list(ranker.spec.shape), "channels": list(config.cnn_channels)},
        sha256=hashlib.sha256(weights).hexdigest(), feature_dtype=feature_dtype)
    trunk = FrozenEncoder.from_bytes(trunk_config, weights, "the ranker's trunk")
    projection = encoder.linear[0]
    assert isinstance(projection, torch.nn.Linear)  # ImageEncoder.linear is [Linear, ReLU]
    goal = ranker.spec.goal
    halves = 2 if goal else 1  # a goal ranker projects its frame's and its goal's features alike
    head_config = NetworkConfig(InputSpec((projection.in_features,), "vector", goal=goal),
                                hidden_sizes=(halves * projection.out_features, *config.hidden_sizes),
                                feature_clip=None, extra={UNSPLIT_HIDDEN_SIZES: list(config.hidden_sizes)})
    split = Ranker(head_config, loss=ranker.loss, frame_preprocessing=ranker.frame_preprocessing)
    # the head is [projection (of each half), ReLU, *the ranker's head]: the same layers in the same order
    head = split.net.head
    first = head[0]
    assert isinstance(first, torch.nn.Linear)  # mlp() starts with a Linear
    with torch.no_grad():
        first.weight.copy_(torch.block_diag(*[projection.weight] * halves))
        first.bias.copy_(projection.bias.repeat(halves))
    for index, layer in enumerate(ranker.net.head):
        if isinstance(layer, torch.nn.Linear):
            head[index + 2].load_state_dict(layer.state_dict())
    split.offset.copy_(ranker.offset)
    split.input_encoder = trunk
    split.eval()
    return split
