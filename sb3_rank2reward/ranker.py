"""The ranker ``u(s)``: trained offline on expert trajectories to score later frames higher."""

from __future__ import annotations

import math
import os
import time
import warnings
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from tqdm import tqdm  # not tqdm.auto: it warns in notebooks without ipywidgets

from sb3_rank2reward.data import Trajectories, as_trajectories, stack_frames
from sb3_rank2reward.fit_config import RANKING_LOSSES, FitConfig, fit_config
from sb3_rank2reward.metrics import value_order_correlation
from sb3_rank2reward.networks import NetworkConfig
from sb3_rank2reward.reward_model import RewardModel
from sb3_rank2reward.serialization import unreadable_reason


class Ranker(RewardModel):
    """
    Progress estimator: ``u(s)`` is a logit and ``p_RF(s) = sigmoid(u(s))``.

    With the ``"bt"`` loss the score is shifted so that start frames score 0 (``p_RF = 0.5``), because a
    Bradley-Terry model only fixes differences of scores.

    :param config: the network's architecture
    :param loss: the loss it was (or will be) trained with, ``"bce"`` or ``"bt"``
    :param frame_preprocessing: see :class:`~sb3_rank2reward.reward_model.RewardModel`
    """

    kind = "ranker"
    offset: torch.Tensor  # a registered buffer: the Bradley-Terry anchor

    def __init__(
        self, config: NetworkConfig, loss: str = "bce", frame_preprocessing: dict[str, Any] | None = None
    ) -> None:
        super().__init__(config, frame_preprocessing)
        if loss not in RANKING_LOSSES:
            raise ValueError(f"loss must be one of {RANKING_LOSSES}, not {loss!r}")
        self.loss = loss
        self.register_buffer("offset", torch.zeros(()))

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        return self.net(states) - self.logit_offset

    @property
    def logit_offset(self) -> torch.Tensor:
        """The Bradley-Terry anchor taken off the network's output."""
        return self.offset

    @torch.inference_mode()
    def progress(self, states: np.ndarray | torch.Tensor) -> np.ndarray:
        """``p_RF(s) = sigmoid(u(s))`` for a batch of states."""
        return torch.sigmoid(self.score(states)).numpy()

    def extra_config(self) -> dict[str, Any]:
        return {**super().extra_config(), "loss": self.loss}

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> Ranker:
        return cls(NetworkConfig.from_json(config["network"]), loss=config["loss"],
                   frame_preprocessing=config.get("frame_preprocessing"))


class PairSampler:
    """
    Samples frame pairs ``(earlier, later)`` from the same trajectory, uniformly over trajectories and times.

    The trajectories are indexed where they are, not concatenated, so that fitting needs no second copy of a
    large corpus of frames.

    :param trajectories: validated trajectories
    :param rng: the random generator
    """

    def __init__(self, trajectories: list[np.ndarray], rng: np.random.Generator) -> None:
        self.trajectories = trajectories
        self.lengths = np.array([len(t) for t in trajectories])
        self.starts = np.concatenate([[0], np.cumsum(self.lengths)[:-1]])
        self.rng = rng

    def sample(self, batch_size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:return: global indices (over all frames in order) of the earlier and the later frame of each pair,
        and of the last frame of its trajectory (its goal)"""
        trajectory = self.rng.integers(0, len(self.lengths), size=batch_size)
        length = self.lengths[trajectory]
        first = self.rng.integers(0, length)
        second = self.rng.integers(0, length - 1)
        second = second + (second >= first)  # distinct from first, still uniform
        start = self.starts[trajectory]
        return start + np.minimum(first, second), start + np.maximum(first, second), start + length - 1

    def inputs(self, index: np.ndarray, goal_index: np.ndarray | None) -> np.ndarray:
        """Frames at global ``index``, stacked with the goal frames at ``goal_index`` when goal-conditioned."""
        if goal_index is None:
            return self._gather(index)
        return np.stack([self._gather(index), self._gather(goal_index)], axis=1)

    def _gather(self, index: np.ndarray) -> np.ndarray:
        trajectory = np.searchsorted(self.starts, index, side="right") - 1
        time_step = index - self.starts[trajectory]
        return np.stack([self.trajectories[i][t] for i, t in zip(trajectory, time_step, strict=True)])


def with_goal(trajectory: np.ndarray, goal: np.ndarray | None = None) -> np.ndarray:
    """Pair every frame of a trajectory with a goal (default: its own last frame), shape ``(T, 2, ...)``."""
    goal = trajectory[-1] if goal is None else goal
    return np.stack([trajectory, np.broadcast_to(goal, trajectory.shape)], axis=1)


def mixup(features: list[torch.Tensor], targets: torch.Tensor,
          generator: torch.Generator) -> tuple[list[torch.Tensor], torch.Tensor]:
    """
    Mix each example with a random partner: ``lam * x + (1 - lam) * x[perm]``, ``lam ~ Beta(1, 1)``.

    :param features: tensors of shape ``(batch, d)`` mixed with the same weights (e.g. both frames of a pair)
    :param targets: soft targets of shape ``(batch,)``
    :param generator: the random generator
    """
    batch = len(targets)
    lam = torch.rand(batch, generator=generator).to(targets.device)  # Beta(1, 1) is uniform
    perm = torch.randperm(batch, generator=generator).to(targets.device)
    mixed = [lam[:, None] * f + (1 - lam[:, None]) * f[perm] for f in features]
    return mixed, lam * targets + (1 - lam) * targets[perm]


def ranking_loss(
    ranker: Ranker, earlier: torch.Tensor, later: torch.Tensor, use_mixup: bool, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """
    The training loss of one batch of pairs.

    ``"bce"`` (the authors' code): each frame's logit gets its own cross-entropy, target 0 for the earlier and
    1 for the later frame. ``"bt"`` (the paper): Bradley-Terry, ``P(later > earlier) = sigmoid(u_l - u_e)``.

    :return: the loss and the fraction of pairs ranked in the right order
    """
    net = ranker.net
    f_early, f_late = net.head_input(earlier), net.head_input(later)
    with torch.no_grad():
        correct = (net.head(f_late) > net.head(f_early)).float().mean()
    if ranker.loss == "bce":
        features = torch.cat([f_early, f_late])
        targets = torch.cat([torch.zeros(len(f_early)), torch.ones(len(f_late))]).to(f_early.device)
        if use_mixup:
            (features,), targets = mixup([features], targets, generator)
        loss = F.binary_cross_entropy_with_logits(net.head(features).squeeze(-1), targets)
    else:
        # Present each pair in a random order so that both labels occur, which makes mixup meaningful.
        swap = (torch.rand(len(f_early), generator=generator) < 0.5).to(f_early.device)
        first = torch.where(swap[:, None], f_late, f_early)
        second = torch.where(swap[:, None], f_early, f_late)
        targets = (~swap).float()  # 1 where the second frame is the later one
        if use_mixup:
            (first, second), targets = mixup([first, second], targets, generator)
        logits = (net.head(second) - net.head(first)).squeeze(-1)
        loss = F.binary_cross_entropy_with_logits(logits, targets)
    return loss, correct


TCN_TEMPERATURE = 0.1
"""The temperature of the time-contrastive term's InfoNCE, over cosine similarities of trunk features."""


def time_contrastive_loss(ranker: Ranker, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
    """
    TCN's multi-view term as InfoNCE: the trunk features of row ``i`` of ``first`` and ``second`` (one moment of
    one episode, filmed from two viewpoints) are pulled together, those of the other rows (other moments, other
    episodes) pushed apart; symmetric in the two views.

    :param ranker: the ranker being trained
    :param first: frames of the moments from one view, as the ranker takes them
    :param second: the same moments from another view
    """
    a = F.normalize(ranker.net.head_input(first), dim=1)
    b = F.normalize(ranker.net.head_input(second), dim=1)
    logits = a @ b.T / TCN_TEMPERATURE
    labels = torch.arange(len(a), device=a.device)
    return 0.5 * (F.cross_entropy(logits, labels) + F.cross_entropy(logits.T, labels))


class ViewPairSampler:
    """
    Samples moments of episodes filmed from several viewpoints at once: two distinct views of one episode at one
    frame index, uniformly over episodes and times.

    :param trajectories: the training trajectories
    :param groups: the indices into ``trajectories`` of each episode's views (two or more each, of one length)
    :param rng: the random generator
    """

    def __init__(self, trajectories: list[np.ndarray], groups: Sequence[Sequence[int]],
                 rng: np.random.Generator) -> None:
        self.groups = [list(g) for g in groups]
        for group in self.groups:
            if len(group) < 2 or len({len(trajectories[i]) for i in group}) != 1:
                raise ValueError(f"views of one episode must be two or more trajectories of one length, not "
                                 f"{[len(trajectories[i]) for i in group]} frames")
        if not self.groups:
            raise ValueError("tcn_weight (--tcn-weight) needs episodes filmed from two viewpoints at once "
                             "(record-demos --views 2: NAME_IIII.view0.mp4, NAME_IIII.view1.mp4)")
        self.trajectories, self.rng = trajectories, rng

    def sample(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """:return: ``n`` frames from one view and the same moments from another"""
        first, second = [], []
        for g in self.rng.integers(0, len(self.groups), size=n):
            group = self.groups[g]
            a, b = self.rng.choice(len(group), size=2, replace=False)
            t = self.rng.integers(0, len(self.trajectories[group[0]]))
            first.append(self.trajectories[group[a]][t])
            second.append(self.trajectories[group[b]][t])
        return np.stack(first), np.stack(second)


def view_groups(names: Sequence[str]) -> list[list[int]]:
    """
    The indices of the trajectories that are views of one episode, from ``record-demos --views`` file names
    (``NAME_IIII.viewV.mp4`` in one folder): groups of two or more.

    Example:
        >>> view_groups(["a/x_0001.view0.mp4", "a/x_0002.mp4", "a/x_0001.view1.mp4"])
        [[0, 2]]

    :param names: the trajectories' file names
    """
    groups: dict[str, list[int]] = {}
    for i, name in enumerate(names):
        path = Path(str(name))
        stem, dot, view = path.stem.rpartition(".view")
        if dot and view.isdigit():
            groups.setdefault(str(path.parent / stem), []).append(i)
    return [g for g in groups.values() if len(g) > 1]


class PairLoss(nn.Module):
    """
    :func:`ranking_loss` as a module's ``forward``, so that ``DistributedDataParallel`` can wrap it.

    :param ranker: the ranker being trained
    :param use_mixup: mix examples in the head's input space
    :param tcn_weight: the weight of :func:`time_contrastive_loss` on the views given (0: none)
    """

    def __init__(self, ranker: Ranker, use_mixup: bool, tcn_weight: float = 0.0) -> None:
        super().__init__()
        self.ranker = ranker
        self.use_mixup = use_mixup
        self.tcn_weight = tcn_weight

    def forward(self, earlier: torch.Tensor, later: torch.Tensor, generator: torch.Generator,
                views: tuple[torch.Tensor, torch.Tensor] | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """:return: the loss of a batch of pairs (and of the views' moments, with a TCN weight) and the share
        ranked in the right order"""
        loss, correct = ranking_loss(self.ranker, earlier, later, self.use_mixup, generator)
        if views is not None and self.tcn_weight:
            loss = loss + self.tcn_weight * time_contrastive_loss(self.ranker, *views)
        return loss, correct


class RankerTrainer:
    """
    Gradient steps of a ranker on batches of (earlier, later) frame pairs, and the record of its losses; the
    counterpart of :class:`~sb3_rank2reward.discriminator.DiscriminatorTrainer`. :func:`fit_ranker` (arrays in
    memory) and ``fit_ranker_from_store`` (a frame store, data-parallel) both train through it.

    :param ranker: the ranker to train
    :param learning_rate: Adam learning rate
    :param weight_decay: Adam weight decay
    :param use_mixup: mix examples in the head's input space with ``lam ~ Beta(1, 1)``
    :param log_every: record the loss every this many steps (and at the last one)
    :param tcn_weight: the weight of the time-contrastive term on the views :meth:`step` is given (0: none)
    """

    def __init__(self, ranker: Ranker, learning_rate: float = 1e-4, weight_decay: float = 1e-4,
                 use_mixup: bool = True, log_every: int = 100, tcn_weight: float = 0.0) -> None:
        self.ranker = ranker
        self.optimizer = torch.optim.Adam(ranker.parameters(), lr=learning_rate, weight_decay=weight_decay)
        self.loss_module: nn.Module = PairLoss(ranker, use_mixup, tcn_weight)  # may be wrapped, e.g. in DDP
        self.log_every = log_every
        self.history: dict[str, list[float]] = {"step": [], "loss": [], "pair_accuracy": []}

    def step(self, step: int, last_step: int, earlier: torch.Tensor, later: torch.Tensor,
             generator: torch.Generator, views: tuple[torch.Tensor, torch.Tensor] | None = None
             ) -> tuple[float, float] | None:
        """
        One gradient step on a batch of pairs.

        :param step: this step's index
        :param last_step: the index of the run's last step (always recorded)
        :param earlier: the earlier frames of the pairs, as the ranker takes them
        :param later: the later frames
        :param generator: draws mixup weights and pair orders
        :param views: one batch of moments from two viewpoints, for the time-contrastive term
        :return: the loss and the share of pairs ranked in the right order, on the steps that are recorded
        """
        loss_value, correct = self.loss_module(earlier, later, generator, views)
        self.optimizer.zero_grad()
        loss_value.backward()  # DDP averages the gradients over ranks here
        self.optimizer.step()
        if step % self.log_every and step != last_step:
            return None
        self.history["step"].append(step)
        self.history["loss"].append(loss_value.item())
        self.history["pair_accuracy"].append(correct.item())
        self.check_finite(step + 1)
        return self.history["loss"][-1], self.history["pair_accuracy"][-1]

    def check_finite(self, step: int) -> None:
        """
        Stop a run that diverged: a ``ValueError`` naming the learning rate once a weight is NaN or infinite (the
        weights are the same on every rank of a data-parallel run, so all stop together). Checked on recorded
        steps, before a checkpoint is written (so the last one written is a good one) and at the end.

        :param step: the steps done so far, for the message
        """
        finite = torch.stack([torch.isfinite(p).all() for p in self.ranker.parameters()]).all()
        if not bool(finite):
            rate = self.optimizer.param_groups[0]["lr"]
            raise ValueError(f"the ranker's training diverged (its weights became NaN or infinite by step {step}): "
                             f"the learning rate {rate:g} is likely too high; try a lower one (--lr)")

    def freeze(self, starts: np.ndarray | None = None) -> Ranker:
        """
        End training: the ranker on the CPU in eval mode without gradients; for ``"bt"`` anchored so that the
        trajectories' first frames score 0 on average (Bradley-Terry fixes scores only up to a shift).

        :param starts: the training trajectories' first frames, as the ranker takes them (needed for ``"bt"``)
        """
        ranker = self.ranker.cpu().eval()
        ranker.requires_grad_(False)
        if ranker.loss == "bt":
            if starts is None:
                raise ValueError("a Bradley-Terry ranker needs its trajectories' first frames to be anchored")
            ranker.offset.fill_(ranker.score(starts).mean())
        return ranker


def save_fit_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Write a training checkpoint atomically: a crash while saving leaves the previous one intact."""
    tmp = path.with_name(f".{path.name}.tmp")
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_fit_checkpoint(path: Path, settings: dict[str, Any]) -> dict[str, Any] | None:
    """
    A training checkpoint written by a run with the same ``settings``, or ``None`` if there is none.

    :raises ValueError: the file is corrupt, or a run with other settings or data wrote it
    """
    if not path.exists():
        return None
    try:
        state = torch.load(path, weights_only=True)
    except Exception as error:  # torch raises several types for corrupt files
        raise ValueError(f"{path}: cannot resume from this checkpoint ({unreadable_reason(path, error)})") from error
    if not isinstance(state, dict):
        raise ValueError(f"{path}: cannot resume from this checkpoint (it holds a {type(state).__name__}, not a "
                         "fit's state)")
    if state.get("settings") != settings:
        old = state.get("settings", {})
        changed = sorted(k for k in settings if old.get(k) != settings[k])
        raise ValueError(f"{path} was written by a run with other settings or data ({', '.join(changed)}); "
                         "delete it to start afresh")
    return state


def warn_if_constant(metrics: dict[str, Any]) -> None:
    """
    Warn when the fitted ranker scores every training frame the same (``train_score_std`` about 0); refuse one
    whose scores are not finite (a ``ValueError``: training diverged).
    """
    if not math.isfinite(metrics["train_score_std"]):
        raise ValueError(f"the ranker's training diverged (its scores of the training frames are NaN or infinite): "
                         f"the learning rate {metrics['learning_rate']:g} is likely too high; try a lower one (--lr)")
    if metrics["train_score_std"] < 1e-4:
        warnings.warn("the ranker gives every training frame the same score: it learned nothing. If its loss "
                      f"stayed at ln 2 = 0.693, the weight decay ({metrics['weight_decay']:g}) can have zeroed its "
                      "weights while the loss gave no gradient: refit with --weight-decay 0. Otherwise try a lower "
                      "learning rate, more steps or larger frames", stacklevel=3)

def fit_ranker(
    trajectories: Trajectories | np.ndarray,
    config: FitConfig | None = None,
    *,
    key: str | None = None,
    val_trajectories: Trajectories | np.ndarray | None = None,
    frame_preprocessing: dict[str, Any] | None = None,
    checkpoint_path: str | os.PathLike | None = None,
    progress_bar: bool = True,
    view_groups: Sequence[Sequence[int]] | None = None,
    **settings: Any,
) -> tuple[Ranker, dict[str, Any]]:
    """
    Train a ranker on expert trajectories, with the settings of ``config`` (defaults: the authors' code).

    Example:
        >>> states = [np.linspace(0, 1, 40, dtype=np.float32)[:, None] * [1.0, -1.0] for _ in range(4)]
        >>> ranker, metrics = fit_ranker(states, n_steps=200, progress_bar=False)
        >>> metrics["train_voc_mean"] > 0.9
        True

    :param trajectories: one array ``(T, *state_shape)`` per expert trajectory (or dicts, see ``key``)
    :param config: how to fit (:class:`~sb3_rank2reward.fit_config.FitConfig`; default: its defaults)
    :param key: the key to use when trajectories are dicts of arrays (Dict observations)
    :param val_trajectories: held-out trajectories for the validation metrics
    :param frame_preprocessing: how raw frames were turned into these states (saved with the ranker, so that
        the reward wrapper can do the same); see :class:`~sb3_rank2reward.video.FramePreprocessing`
    :param checkpoint_path: a file to save training state to every ``checkpoint_every`` steps; if it exists,
        training resumes from it (and gives the same ranker as an uninterrupted run); removed at the end
    :param progress_bar: show a tqdm progress bar
    :param view_groups: the indices into ``trajectories`` of each episode filmed from several viewpoints at
        once (see :func:`view_groups`), for the time-contrastive term of ``tcn_weight``
    :param settings: :class:`~sb3_rank2reward.fit_config.FitConfig` fields overriding ``config``'s
        (``n_steps=2000``, ``goal="last-frame"``, ...)
    :return: the trained, frozen ranker and a dict of training metrics
    """
    fit = fit_config(config, settings)
    trajs, spec = as_trajectories(trajectories, key=key)
    if fit.goal is not None:
        spec = spec.with_goal()
    val_trajs = None
    if val_trajectories is not None:
        val_trajs, val_spec = as_trajectories(val_trajectories, key=key, what="validation trajectories")
        if val_spec.shape != spec.shape or val_spec.kind != spec.kind:
            raise ValueError(f"validation trajectories have states {val_spec}, the training ones {spec}")
    augmentations = fit.augmentations(spec.kind)
    if fit.tcn_weight and (spec.kind != "image" or fit.goal is not None):
        raise ValueError("tcn_weight (--tcn-weight): a term on the trunk's image features, for rankers of camera "
                         "frames without a goal")
    fit_record = {**fit.recorded(), "random_shift": augmentations["random_shift"], "n_trajectories": len(trajs),
                  "n_frames": int(sum(len(t) for t in trajs)), "shape": list(spec.shape)}
    network = NetworkConfig(spec, hidden_sizes=fit.hidden_sizes, **augmentations)
    n_steps, batch_size, checkpoint_every = fit.n_steps, fit.batch_size, fit.checkpoint_every
    with torch.random.fork_rng():
        torch.manual_seed(fit.seed)
        ranker = Ranker(network, loss=fit.loss, frame_preprocessing=frame_preprocessing)
        if spec.kind == "vector":
            ranker.net.set_statistics(stack_frames(trajs))
        sampler = PairSampler(trajs, np.random.default_rng(fit.seed))
        # the views' own generator: a fit without the term samples the pairs it sampled before
        view_sampler = ViewPairSampler(trajs, view_groups or [], np.random.default_rng([fit.seed, 3])) \
            if fit.tcn_weight else None
        generator = torch.Generator().manual_seed(fit.seed)
        trainer = RankerTrainer(ranker, fit.learning_rate, fit.weight_decay, fit.use_mixup, fit.log_every,
                                fit.tcn_weight)
        first_step = 0
        checkpoint = None if checkpoint_path is None else Path(checkpoint_path)
        state = None if checkpoint is None else load_fit_checkpoint(checkpoint, fit_record)
        if state is not None:
            ranker.load_state_dict(state["model"])
            trainer.optimizer.load_state_dict(state["optimizer"])
            sampler.rng.bit_generator.state = state["numpy_rng"]
            if view_sampler is not None:
                view_sampler.rng.bit_generator.state = state["views_rng"]
            torch.set_rng_state(state["torch_rng"])
            generator.set_state(state["mixup_rng"])
            first_step, trainer.history = int(state["step"]), state["history"]
        ranker.train()
        loop_start = time.perf_counter()
        steps = tqdm(range(first_step, n_steps), desc="fit ranker", disable=not progress_bar, initial=first_step,
                     total=n_steps)
        for step in steps:
            early_idx, late_idx, goal_idx = sampler.sample(batch_size)
            goals = goal_idx if spec.goal else None
            earlier = ranker.to_tensor(sampler.inputs(early_idx, goals), check=False)
            later = ranker.to_tensor(sampler.inputs(late_idx, goals), check=False)
            views = None
            if view_sampler is not None:
                first, second = view_sampler.sample(max(batch_size // 3, 2))  # a third of the ranking batch
                views = (ranker.to_tensor(first, check=False), ranker.to_tensor(second, check=False))
            recorded = trainer.step(step, n_steps - 1, earlier, later, generator, views)
            if recorded is not None:
                steps.set_postfix(loss=f"{recorded[0]:.4f}", acc=f"{recorded[1]:.3f}")
            done = step + 1
            if checkpoint is not None and done % checkpoint_every == 0 and done < n_steps:
                trainer.check_finite(done)  # never a diverged checkpoint: the last good one stays
                save_fit_checkpoint(checkpoint, {
                    "settings": fit_record, "step": done, "history": trainer.history, "model": ranker.state_dict(),
                    "optimizer": trainer.optimizer.state_dict(), "numpy_rng": sampler.rng.bit_generator.state,
                    "torch_rng": torch.get_rng_state(), "mixup_rng": generator.get_state(),
                    **({"views_rng": view_sampler.rng.bit_generator.state} if view_sampler else {})})
        steps.close()
        train_seconds = time.perf_counter() - loop_start
    trainer.check_finite(n_steps)
    trainer.freeze(np.stack([with_goal(t)[0] if spec.goal else t[0] for t in trajs]))
    history = trainer.history
    metrics: dict[str, Any] = {**fit_record, "history": history, "train_seconds": train_seconds,
                               "pairs_per_second": (n_steps - first_step) * batch_size / max(train_seconds, 1e-9)}
    metrics.update(evaluate_ranker(ranker, trajs, prefix="train_", check=False))
    warn_if_constant(metrics)
    if val_trajs is not None:
        metrics.update(evaluate_ranker(ranker, val_trajs, prefix="val_", check=False))
    if checkpoint_path is not None:
        Path(checkpoint_path).unlink(missing_ok=True)
    return ranker, metrics


def _checked_trajectories(ranker: Ranker, trajectories: Trajectories | np.ndarray) -> Iterator[np.ndarray]:
    """
    The trajectories, each checked as fit_ranker checks them (an empty set, 1-frame trajectories, states the
    ranker does not take) as it is reached: a lazy sequence is read one trajectory at a time.
    """
    def checked(batch: Trajectories | np.ndarray, name: str | None) -> list[np.ndarray]:
        arrays, spec = as_trajectories(batch, key=ranker.spec.key, what="trajectories",
                                       names=None if name is None else [name], key_from_model=True)
        if spec.shape != ranker.spec.shape or spec.kind != ranker.spec.kind:
            raise ValueError(f"{name or 'trajectories'} have states of shape {spec.shape} ({spec.kind}), the "
                             f"ranker takes {ranker.spec.shape} ({ranker.spec.kind})")
        return arrays

    if isinstance(trajectories, np.ndarray) or len(trajectories) == 0:  # in memory already, or nothing to read
        yield from checked(trajectories, None)
        return
    for i, trajectory in enumerate(trajectories):
        yield from checked(cast(Trajectories, [trajectory]), f"trajectories[{i}]")


def evaluate_ranker(ranker: Ranker, trajectories: Trajectories | np.ndarray, prefix: str = "",
                    check: bool = True) -> dict[str, float]:
    """
    VOC (Spearman correlation of score and frame index) over trajectories, ``p_RF`` at the ends, and the spread
    of scores within a trajectory (``score_std``; zero means a constant ranker).

    :param ranker: the ranker
    :param trajectories: trajectories of the ranker's states, as for :func:`fit_ranker` (dicts of Dict
        observations are read at the ranker's key)
    :param prefix: prepended to each metric's name
    :param check: validate the trajectories (skip only for trajectories validated before, e.g. a fit's own)
    """
    arrays: Iterable[np.ndarray] = _checked_trajectories(ranker, trajectories) if check \
        else cast(Sequence[np.ndarray], trajectories)  # validated before: arrays of the ranker's states
    vocs, first, last, spreads = [], [], [], []
    for trajectory in arrays:
        scores = ranker.score(with_goal(trajectory) if ranker.spec.goal else trajectory).numpy()
        spreads.append(float(scores.std()))
        vocs.append(value_order_correlation(scores))
        first.append(1 / (1 + np.exp(-scores[0])))
        last.append(1 / (1 + np.exp(-scores[-1])))
    return {
        f"{prefix}voc_mean": float(np.mean(vocs)),
        f"{prefix}voc_std": float(np.std(vocs)),
        f"{prefix}progress_first_frame": float(np.mean(first)),
        f"{prefix}progress_last_frame": float(np.mean(last)),
        f"{prefix}score_std": float(np.mean(spreads)),
    }
