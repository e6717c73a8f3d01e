"""The ranker ``u(s)``: trained offline on expert trajectories to score later frames higher."""

from __future__ import annotations

import os
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm  # not tqdm.auto: it warns in notebooks without ipywidgets

from sb3_rank2reward.data import Trajectories, as_trajectories, stack_frames
from sb3_rank2reward.metrics import value_order_correlation
from sb3_rank2reward.networks import NetworkConfig
from sb3_rank2reward.reward_model import RewardModel

RANKING_LOSSES = ("bce", "bt")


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

    def __init__(
        self, config: NetworkConfig, loss: str = "bce", frame_preprocessing: dict[str, Any] | None = None
    ) -> None:
        super().__init__(config, frame_preprocessing)
        if loss not in RANKING_LOSSES:
            raise ValueError(f"loss must be one of {RANKING_LOSSES}, not {loss!r}")
        self.loss = loss
        self.register_buffer("offset", torch.zeros(()))

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        return self.net(states) - self.offset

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


def mixup(features: list[torch.Tensor], targets: torch.Tensor, generator: torch.Generator):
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


def fit_ranker(
    trajectories: Trajectories | np.ndarray,
    key: str | None = None,
    loss: str = "bce",
    use_mixup: bool = True,
    n_steps: int = 5000,
    batch_size: int = 96,
    learning_rate: float = 1e-4,
    weight_decay: float = 1e-4,
    hidden_sizes: tuple[int, ...] = (256, 256),
    random_shift: int | None = None,
    goal: str | None = None,
    val_trajectories: Trajectories | np.ndarray | None = None,
    frame_preprocessing: dict[str, Any] | None = None,
    checkpoint_path: str | os.PathLike | None = None,
    checkpoint_every: int = 500,
    seed: int = 0,
    progress_bar: bool = True,
    log_every: int = 100,
) -> tuple[Ranker, dict[str, Any]]:
    """
    Train a ranker on expert trajectories; defaults follow the authors' code (batch 96, Adam 1e-4, 5000 steps).

    Example:
        >>> ranker, metrics = fit_ranker(expert_states, n_steps=2000)  # doctest: +SKIP
        >>> metrics["train_voc_mean"]  # doctest: +SKIP
        0.97

    :param trajectories: one array ``(T, *state_shape)`` per expert trajectory (or dicts, see ``key``)
    :param key: the key to use when trajectories are dicts of arrays (Dict observations)
    :param loss: ``"bce"`` (per-frame cross-entropy, calibrated to ``t / T``) or ``"bt"`` (Bradley-Terry)
    :param use_mixup: mix examples (in the head's input space) with ``lam ~ Beta(1, 1)``
    :param n_steps: gradient steps
    :param batch_size: pairs per step
    :param learning_rate: Adam learning rate
    :param weight_decay: Adam weight decay
    :param hidden_sizes: hidden layers of the head
    :param random_shift: images only: random-shift augmentation in pixels (default 4 for images)
    :param goal: ``"last-frame"`` conditions the ranker on each trajectory's last frame (inputs become
        ``(2, *state_shape)``: state and goal stacked, see :func:`with_goal`); ``None`` for no goal
    :param val_trajectories: held-out trajectories for the validation metrics
    :param frame_preprocessing: how raw frames were turned into these states (saved with the ranker, so that
        the reward wrapper can do the same); see :class:`~sb3_rank2reward.video.FramePreprocessing`
    :param checkpoint_path: a file to save training state to every ``checkpoint_every`` steps; if it exists,
        training resumes from it (and gives the same ranker as an uninterrupted run); removed at the end
    :param checkpoint_every: steps between checkpoints
    :param seed: seeds initialisation and sampling; the same seed gives the same ranker
    :param progress_bar: show a tqdm progress bar
    :param log_every: record the loss every this many steps
    :return: the trained, frozen ranker and a dict of training metrics
    """
    if loss not in RANKING_LOSSES:
        raise ValueError(f"loss must be one of {RANKING_LOSSES}, not {loss!r}")
    if not (n_steps > 0 and batch_size > 0):
        raise ValueError("n_steps and batch_size must be positive")
    if goal not in (None, "last-frame"):
        raise ValueError(f"goal must be None or 'last-frame', not {goal!r}")
    trajs, spec = as_trajectories(trajectories, key=key)
    if goal is not None:
        spec = spec.with_goal()
    val_trajs = None
    if val_trajectories is not None:
        val_trajs, val_spec = as_trajectories(val_trajectories, key=key, what="validation trajectories")
        if val_spec.shape != spec.shape or val_spec.kind != spec.kind:
            raise ValueError(f"validation trajectories have states {val_spec}, the training ones {spec}")
    if random_shift is None:
        random_shift = 4 if spec.kind == "image" else 0
    settings = {"loss": loss, "use_mixup": use_mixup, "n_steps": n_steps, "batch_size": batch_size,
                "learning_rate": learning_rate, "weight_decay": weight_decay, "hidden_sizes": list(hidden_sizes),
                "random_shift": random_shift, "goal": goal, "seed": seed, "n_trajectories": len(trajs),
                "n_frames": int(sum(len(t) for t in trajs)), "shape": list(spec.shape)}
    config = NetworkConfig(spec, hidden_sizes=tuple(hidden_sizes), random_shift=random_shift)
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        ranker = Ranker(config, loss=loss, frame_preprocessing=frame_preprocessing)
        if spec.kind == "vector":
            ranker.net.encoder.set_statistics(stack_frames(trajs))
        sampler = PairSampler(trajs, np.random.default_rng(seed))
        generator = torch.Generator().manual_seed(seed)
        optimizer = torch.optim.Adam(ranker.parameters(), lr=learning_rate, weight_decay=weight_decay)
        history: dict[str, list[float]] = {"step": [], "loss": [], "pair_accuracy": []}
        first_step = 0
        if checkpoint_path is not None and Path(checkpoint_path).exists():
            first_step, history = _load_checkpoint(Path(checkpoint_path), settings, ranker, optimizer, sampler,
                                                   generator)
        ranker.train()
        loop_start = time.perf_counter()
        steps = tqdm(range(first_step, n_steps), desc="fit ranker", disable=not progress_bar, initial=first_step,
                     total=n_steps)
        for step in steps:
            early_idx, late_idx, goal_idx = sampler.sample(batch_size)
            goal_idx = goal_idx if spec.goal else None
            earlier = ranker.to_tensor(sampler.inputs(early_idx, goal_idx), check=False)
            later = ranker.to_tensor(sampler.inputs(late_idx, goal_idx), check=False)
            loss_value, correct = ranking_loss(ranker, earlier, later, use_mixup, generator)
            optimizer.zero_grad()
            loss_value.backward()
            optimizer.step()
            if step % log_every == 0 or step == n_steps - 1:
                history["step"].append(step)
                history["loss"].append(loss_value.item())
                history["pair_accuracy"].append(correct.item())
                steps.set_postfix(loss=f"{loss_value.item():.4f}", acc=f"{correct.item():.3f}")
            done = step + 1
            if checkpoint_path is not None and done % checkpoint_every == 0 and done < n_steps:
                _save_checkpoint(Path(checkpoint_path), settings, done, history, ranker, optimizer, sampler,
                                 generator)
        steps.close()
        train_seconds = time.perf_counter() - loop_start
    ranker.eval()
    ranker.requires_grad_(False)
    if loss == "bt":
        starts = np.stack([with_goal(t)[0] if spec.goal else t[0] for t in trajs])
        ranker.offset.fill_(ranker.score(starts).mean())
    metrics: dict[str, Any] = {**settings, "history": history, "train_seconds": train_seconds,
                               "pairs_per_second": (n_steps - first_step) * batch_size / max(train_seconds, 1e-9)}
    metrics.update(evaluate_ranker(ranker, trajs, prefix="train_"))
    if metrics["train_score_std"] < 1e-4:
        warnings.warn("the ranker gives every training frame the same score: it learned nothing. Try a lower "
                      "learning rate, more steps or larger frames", stacklevel=2)
    if val_trajs is not None:
        metrics.update(evaluate_ranker(ranker, val_trajs, prefix="val_"))
    if checkpoint_path is not None:
        Path(checkpoint_path).unlink(missing_ok=True)
    return ranker, metrics


def _save_checkpoint(path: Path, settings: dict, step: int, history: dict, ranker: Ranker, optimizer, sampler,
                     generator: torch.Generator) -> None:
    state = {"settings": settings, "step": step, "history": history, "model": ranker.state_dict(),
             "optimizer": optimizer.state_dict(), "numpy_rng": sampler.rng.bit_generator.state,
             "torch_rng": torch.get_rng_state(), "mixup_rng": generator.get_state()}
    tmp = path.with_name(f".{path.name}.tmp")
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(state, tmp)
    os.replace(tmp, path)  # a crash while saving leaves the previous checkpoint intact


def _load_checkpoint(path: Path, settings: dict, ranker: Ranker, optimizer, sampler,
                     generator: torch.Generator) -> tuple[int, dict]:
    try:
        state = torch.load(path, weights_only=True)
    except Exception as error:  # torch raises several types for corrupt files
        raise ValueError(f"{path}: cannot resume from this checkpoint ({error})") from error
    if state["settings"] != settings:
        changed = sorted(k for k in settings if state["settings"].get(k) != settings[k])
        raise ValueError(f"{path} was written by a run with other settings or data ({', '.join(changed)}); "
                         "delete it to start afresh")
    ranker.load_state_dict(state["model"])
    optimizer.load_state_dict(state["optimizer"])
    sampler.rng.bit_generator.state = state["numpy_rng"]
    torch.set_rng_state(state["torch_rng"])
    generator.set_state(state["mixup_rng"])
    return int(state["step"]), state["history"]


def evaluate_ranker(ranker: Ranker, trajectories: list[np.ndarray], prefix: str = "") -> dict[str, float]:
    """
    VOC (Spearman correlation of score and frame index) over trajectories, ``p_RF`` at the ends, and the spread
    of scores within a trajectory (``score_std``; zero means a constant ranker).

    :param ranker: the ranker
    :param trajectories: validated trajectories
    :param prefix: prepended to each metric's name
    """
    vocs, first, last, spreads = [], [], [], []
    for trajectory in trajectories:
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
