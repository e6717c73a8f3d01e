"""The settings of fitting a ranker, declared once: ``fit_ranker``, ``fit_ranker_from_store`` and the
``fit-ranker`` command's options are made from :class:`FitConfig`."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field, fields
from typing import Any

from sb3_rank2reward.checks import check_learning_rate, check_non_negative_int, check_positive_int
from sb3_rank2reward.networks import check_augmentation

RANKING_LOSSES = ("bce", "bt")
GOALS = (None, "last-frame")
STORE_GROUP = "frame store and torchrun (input a store from index-videos)"


@dataclass(frozen=True)
class FitConfig:
    """
    How a ranker is fitted; the defaults follow the authors' code (batch 96, Adam 1e-4, 5000 steps).

    Example:
        >>> FitConfig(n_steps=200).n_steps
        200
        >>> FitConfig(batch_size=0)
        Traceback (most recent call last):
        ...
        ValueError: batch_size must be a positive integer, not 0

    :param loss: ``bce`` (per-frame cross-entropy, calibrated to ``t / T``) or ``bt`` (Bradley-Terry)
    :param n_steps: gradient steps
    :param batch_size: frame pairs per gradient step (over all ranks of a data-parallel fit)
    :param learning_rate: Adam's learning rate
    :param weight_decay: Adam's weight decay
    :param hidden_sizes: hidden layers of the ranker's head
    :param random_shift: images only: random-shift augmentation, in pixels (default: 4 for images, 0 for vectors)
    :param color_jitter: images only: colour-jitter augmentation, the largest relative change of brightness,
        contrast and saturation (0.3: factors from 0.7 to 1.3); 0, the default, is none
    :param rotation: images only: rotation augmentation, the largest angle in degrees; 0, the default, is none
    :param tcn_weight: images filmed from several viewpoints at once (``record-demos --views``): the weight of a
        time-contrastive term (TCN) pulling the trunk's features of one moment seen from two views together
        and pushing those of other moments apart (InfoNCE); 0, the default, is none
    :param use_mixup: mix examples (in the head's input space) with ``lam ~ Beta(1, 1)``
    :param goal: ``last-frame`` conditions the ranker on each video's last frame (the paper's Ego4D setting);
        none by default
    :param seed: seeds initialisation, sampling and the split; the same seed gives the same ranker
    :param checkpoint_every: gradient steps between checkpoints of an interrupted fit's state
    :param log_every: record the loss every this many gradient steps
    :param val_fraction: share of the trajectories held out for validation (by ``fit-ranker``; ``fit_ranker``
        takes its held-out trajectories as given)
    :param workers: fits from a frame store: data-loader processes gathering pairs, per rank (0: in the training
        process)
    :param eval_trajectories: fits from a frame store: the training metrics use at most this many training
        trajectories (a seeded choice)
    """

    loss: str = field(default="bce", metadata={"choices": RANKING_LOSSES})
    n_steps: int = field(default=5000, metadata={"flag": "--steps"})
    batch_size: int = 96
    learning_rate: float = field(default=1e-4, metadata={"flag": "--lr"})
    weight_decay: float = 1e-4
    hidden_sizes: tuple[int, ...] = (256, 256)
    random_shift: int | None = None
    color_jitter: float = 0.0
    rotation: float = 0.0
    tcn_weight: float = 0.0
    use_mixup: bool = field(default=True, metadata={"flag": "--no-mixup", "help": "do not mix examples"})
    goal: str | None = field(default=None, metadata={"choices": GOALS[1:]})  # the option's: None is no option
    seed: int = 0
    checkpoint_every: int = 500
    log_every: int = 100
    val_fraction: float = 0.1
    workers: int = field(default=1, metadata={"group": STORE_GROUP})
    eval_trajectories: int = field(default=64, metadata={"group": STORE_GROUP})

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden_sizes", tuple(self.hidden_sizes))  # JSON and argparse give lists
        if self.loss not in RANKING_LOSSES:
            raise ValueError(f"loss must be one of {RANKING_LOSSES}, not {self.loss!r}")
        if self.goal not in GOALS:
            raise ValueError(f"goal must be None or 'last-frame', not {self.goal!r}")
        for name in ("n_steps", "batch_size", "checkpoint_every", "log_every", "eval_trajectories"):
            check_positive_int(getattr(self, name), name)
        for name in ("seed", "workers"):
            check_non_negative_int(getattr(self, name), name)
        if self.random_shift is not None:
            check_non_negative_int(self.random_shift, "random_shift")
        check_learning_rate(self.learning_rate)
        check_augmentation(self.color_jitter, self.rotation)
        if not (math.isfinite(self.tcn_weight) and self.tcn_weight >= 0):
            raise ValueError(f"tcn_weight must be at least 0, not {self.tcn_weight}")
        if not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise ValueError(f"weight_decay must be at least 0, not {self.weight_decay}")
        if not self.hidden_sizes or any(isinstance(w, bool) or not isinstance(w, numbers.Integral) or w <= 0
                                        for w in self.hidden_sizes):
            raise ValueError(f"hidden_sizes must list positive layer widths, not {list(self.hidden_sizes)}")
        if not 0 <= self.val_fraction < 1:  # NaN fails too
            raise ValueError(f"val_fraction must lie in [0, 1), not {self.val_fraction}")

    def replace(self, **changes: Any) -> FitConfig:
        """
        A copy with some settings changed, refusing names that are not settings.

        :param changes: ``FitConfig`` fields and their new values
        """
        unknown = sorted(set(changes) - {f.name for f in fields(self)})
        if unknown:
            raise TypeError(f"not fit settings: {', '.join(unknown)} (FitConfig has "
                            f"{', '.join(f.name for f in fields(self))})")
        return dataclasses.replace(self, **changes)

    def recorded(self) -> dict[str, Any]:
        """The settings a fit records in its metrics and checkpoint (those that change the ranker it gives)."""
        return {"loss": self.loss, "use_mixup": self.use_mixup, "n_steps": self.n_steps,
                "batch_size": self.batch_size, "learning_rate": self.learning_rate,
                "weight_decay": self.weight_decay, "hidden_sizes": list(self.hidden_sizes),
                "random_shift": self.random_shift, "goal": self.goal, "seed": self.seed,
                # the viewpoint settings only where used: a fit without them records what it recorded before
                **{name: getattr(self, name) for name in ("color_jitter", "rotation", "tcn_weight")
                   if getattr(self, name)}}

    def augmentations(self, kind: str) -> dict[str, Any]:
        """
        The augmentations of a network fitted with these settings (``NetworkConfig``'s fields).

        :param kind: the input's kind, ``"image"`` or ``"vector"``: the random shift is 4 pixels for images
            unless set, and vectors take no colour jitter or rotation
        """
        if kind != "image" and (self.color_jitter or self.rotation):
            raise ValueError(f"color_jitter and rotation augment images, not {kind} states")
        shift = self.random_shift if self.random_shift is not None else (4 if kind == "image" else 0)
        return {"random_shift": shift, "color_jitter": self.color_jitter, "rotation": self.rotation}


def fit_config(config: FitConfig | None, changes: dict[str, Any]) -> FitConfig:
    """
    ``config`` (default: :class:`FitConfig`'s defaults) with the keyword settings a fitting function was given.

    :param config: the settings, or ``None``
    :param changes: settings given as keywords, overriding ``config``'s
    """
    return (config or FitConfig()).replace(**changes) if changes else (config or FitConfig())
