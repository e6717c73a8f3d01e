"""Fitting a ranker from a store with bounded memory, alone or data-parallel (``torchrun``, DDP)."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader
from tqdm import tqdm

from sb3_rank2reward.distributed import DistInfo, barrier, broadcast_object, guarded, step_seed
from sb3_rank2reward.fit_config import FitConfig, fit_config
from sb3_rank2reward.networks import NetworkConfig
from sb3_rank2reward.ranker import (
    Ranker,
    RankerTrainer,
    evaluate_ranker,
    load_fit_checkpoint,
    save_fit_checkpoint,
    warn_if_constant,
)
from sb3_rank2reward.spaces import InputSpec
from sb3_rank2reward.store.format import FrameStore, LazyTrajectories
from sb3_rank2reward.store.pairs import PairBatches

STATS_CHUNK = 65536  # feature vectors per chunk when computing standardisation statistics


def _feature_statistics(store: FrameStore, ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation of feature vectors over trajectories, one trajectory in memory at a time."""
    total, total_sq, n = 0.0, 0.0, 0
    for array in store.iter_trajectories(ids):
        flat = array.reshape(len(array), -1).astype(np.float64)
        total = total + flat.sum(0)
        total_sq = total_sq + (flat**2).sum(0)
        n += len(flat)
    mean = np.asarray(total / n)
    return mean, np.sqrt(np.maximum(np.asarray(total_sq / n) - mean**2, 0.0))


def fit_ranker_from_store(
    store: FrameStore,
    train_ids: Sequence[int],
    val_ids: Sequence[int] = (),
    config: FitConfig | None = None,
    *,
    frame_preprocessing: dict[str, Any] | None = None,
    checkpoint_path: str | os.PathLike | None = None,
    progress_bar: bool = True,
    info: DistInfo | None = None,
    **settings: Any,
) -> tuple[Ranker, dict[str, Any]]:
    """
    Train a ranker on a store's trajectories, reading frames as pairs are drawn (memory does not grow with the
    store). Under ``torchrun`` every rank calls this with the same arguments: each draws ``batch_size /
    world_size`` pairs per step from its own share of the training trajectories, seeded per rank and step, and
    ``DistributedDataParallel`` averages the gradients, so a step sees ``batch_size`` pairs whatever the
    number of ranks. Only rank 0 writes the checkpoint; ``checkpoint_path`` may be resumed with any number of
    ranks. The settings are those of :func:`~sb3_rank2reward.ranker.fit_ranker`, with ``workers`` and
    ``eval_trajectories`` besides.

    :param store: the store (frames, or features from a frozen encoder)
    :param train_ids: indices of the training trajectories in the store
    :param val_ids: indices of held-out trajectories, evaluated by rank 0 at the end
    :param config: how to fit (:class:`~sb3_rank2reward.fit_config.FitConfig`; default: its defaults);
        ``batch_size`` counts pairs over all ranks (a multiple of the number of ranks)
    :param frame_preprocessing: saved with the ranker (the store's preprocessing)
    :param checkpoint_path: training state saved here every ``checkpoint_every`` steps and resumed from
    :param progress_bar: show a tqdm progress bar on rank 0
    :param info: this process's place in a data-parallel run (see
        :func:`~sb3_rank2reward.distributed.init_distributed`); ``None`` runs alone on the CPU
    :param settings: :class:`~sb3_rank2reward.fit_config.FitConfig` fields overriding ``config``'s
    :return: the trained, frozen ranker (on the CPU, on every rank) and its metrics (evaluated on rank 0 only)
    """
    info = info or DistInfo()
    fit = fit_config(config, settings)
    if fit.tcn_weight:
        raise ValueError("tcn_weight (--tcn-weight): a fit from a frame store does not pair an episode's views; fit "
                         "from the folder of videos record-demos --views wrote")
    n_steps, batch_size, seed, workers = fit.n_steps, fit.batch_size, fit.seed, fit.workers
    if batch_size % info.world_size:
        raise ValueError(f"batch size {batch_size} does not split evenly over {info.world_size} ranks; use a "
                         f"multiple of {info.world_size}")
    train_ids = [int(i) for i in train_ids]
    val_ids = [int(i) for i in val_ids]
    if any(store.trajectories[i].length < 2 for i in train_ids):
        raise ValueError(f"{store.root}: a training trajectory has fewer than 2 frames")
    example = store.gather(np.array([train_ids[0]]), np.array([0]))[0]
    spec = InputSpec.from_example(example)
    if fit.goal is not None:
        spec = spec.with_goal()
    augmentations = fit.augmentations(spec.kind)
    fit_record = {**fit.recorded(), "random_shift": augmentations["random_shift"],
                  "n_trajectories": len(train_ids),
                  "n_frames": int(sum(store.trajectories[i].length for i in train_ids)), "shape": list(spec.shape)}
    device = torch.device(info.device)
    network = NetworkConfig(spec, hidden_sizes=fit.hidden_sizes, **augmentations)
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        torch.manual_seed(seed)
        ranker = Ranker(network, loss=fit.loss, frame_preprocessing=frame_preprocessing)
        if spec.kind == "vector":
            mean, std = _feature_statistics(store, train_ids)
            ranker.net.set_statistics(np.stack([mean - std, mean + std]))  # exactly this mean and std
        ranker.to(device)
        trainer = RankerTrainer(ranker, fit.learning_rate, fit.weight_decay, fit.use_mixup, fit.log_every)
        checkpoint = None if checkpoint_path is None else Path(checkpoint_path)
        state = load_fit_checkpoint(checkpoint, fit_record) if checkpoint is not None and info.is_main else None
        state = broadcast_object(state, info, "loading the checkpoint")
        first_step = 0
        if state is not None:
            ranker.load_state_dict(state["model"])
            trainer.optimizer.load_state_dict(state["optimizer"])
            first_step, trainer.history = int(state["step"]), state["history"]
        if info.distributed:
            pair_loss = trainer.loss_module
            trainer.loss_module = guarded(lambda: DistributedDataParallel(
                pair_loss, device_ids=[device.index] if device.type == "cuda" else None), info, "start-up")
        share = train_ids[info.rank :: info.world_size]
        batches = PairBatches(store, share, batch_size // info.world_size, seed, info.rank, info.world_size,
                              goal=spec.goal)
        loader = DataLoader(batches, batch_size=None, sampler=range(first_step, n_steps), num_workers=workers,
                            prefetch_factor=4 if workers else None, pin_memory=device.type == "cuda")
        generator = torch.Generator()
        ranker.train()
        loop_start, cpu_start = time.perf_counter(), time.process_time()
        steps = tqdm(range(first_step, n_steps), desc="fit ranker", disable=not (progress_bar and info.is_main),
                     initial=first_step, total=n_steps)
        for step, batch in zip(steps, loader, strict=False):
            seed_now = step_seed(seed, info, step)
            torch.manual_seed(seed_now)  # random shifts
            generator.manual_seed(seed_now + 1)  # mixup and pair order
            earlier = batch["earlier"].to(device, non_blocking=True)
            later = batch["later"].to(device, non_blocking=True)
            recorded = guarded(partial(trainer.step, step, n_steps - 1, earlier, later, generator), info,
                               f"step {step}")
            if recorded is not None:
                steps.set_postfix(loss=f"{recorded[0]:.4f}", acc=f"{recorded[1]:.3f}")
            done = step + 1
            if checkpoint is not None and done % fit.checkpoint_every == 0 and done < n_steps:
                trainer.check_finite(done)  # on every rank (the same weights): never a diverged checkpoint
                if info.is_main:
                    save_fit_checkpoint(checkpoint, {"settings": fit_record, "step": done,
                                                     "history": trainer.history, "model": ranker.state_dict(),
                                                     "optimizer": trainer.optimizer.state_dict()})
        steps.close()
        train_seconds = time.perf_counter() - loop_start
        train_cpu_seconds = time.process_time() - cpu_start  # this rank's own CPU time (with workers=0: all)
        barrier(info)
    trainer.check_finite(n_steps)
    starts = None
    if fit.loss == "bt":
        starts = np.stack([store.gather(np.array([i, i]), np.array([0, store.trajectories[i].length - 1]))
                           if spec.goal else store.gather(np.array([i]), np.array([0]))[0] for i in train_ids])
    trainer.freeze(starts)
    history = trainer.history
    pairs = (n_steps - first_step) * batch_size
    metrics: dict[str, Any] = {**fit_record, "history": history, "train_seconds": train_seconds,
                               "pairs_per_second": pairs / max(train_seconds, 1e-9), "world_size": info.world_size,
                               "train_cpu_seconds": train_cpu_seconds,
                               "first_step": first_step, "workers": workers}
    if not info.is_main:
        return ranker, metrics
    rng = np.random.default_rng(seed)
    chosen = sorted(rng.choice(train_ids, size=min(fit.eval_trajectories, len(train_ids)), replace=False).tolist())
    metrics["train_eval_trajectories"] = len(chosen)
    metrics.update(evaluate_ranker(ranker, LazyTrajectories(store, chosen), prefix="train_", check=False))
    warn_if_constant(metrics)
    if val_ids:
        metrics.update(evaluate_ranker(ranker, LazyTrajectories(store, val_ids), prefix="val_", check=False))
    if checkpoint is not None:
        checkpoint.unlink(missing_ok=True)
    return ranker, metrics
