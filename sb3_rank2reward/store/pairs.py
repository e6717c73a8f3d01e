"""Training pairs drawn from a store, one batch per step, for ``torch.utils.data`` workers."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from torch.utils.data import Dataset

from sb3_rank2reward.store.format import FrameStore


class PairBatches(Dataset):
    """
    Item ``step`` is the batch of frame pairs ``(earlier, later)`` for that step: uniform over this rank's
    trajectories, then over distinct times within the trajectory (as :class:`~sb3_rank2reward.ranker.PairSampler`).

    The draws of a step depend only on ``(seed, world_size, rank, step)``, so workers can build batches in any
    order and a resumed run draws what an uninterrupted one would. Use it with
    ``DataLoader(dataset, batch_size=None, sampler=range(first_step, n_steps), num_workers=...)``.

    :param store: the store
    :param trajectory_ids: this rank's share of the training trajectories
    :param batch_size: pairs per step (on this rank)
    :param seed: the run's seed
    :param rank: this process's rank
    :param world_size: the number of ranks
    :param goal: also return each pair's goal (its trajectory's last frame), stacked as ``(B, 2, ...)`` inputs
    """

    def __init__(self, store: FrameStore, trajectory_ids: Sequence[int], batch_size: int, seed: int,
                 rank: int = 0, world_size: int = 1, goal: bool = False) -> None:
        if len(trajectory_ids) == 0:
            raise ValueError(f"{store.root}: rank {rank} of {world_size} has no training trajectories; use fewer "
                             "ranks or a smaller validation split")
        self.store = store
        self.ids = np.asarray(trajectory_ids, dtype=np.int64)
        self.lengths = np.array([store.trajectories[i].length for i in self.ids])
        self.batch_size = batch_size
        self.seed = seed
        self.rank = rank
        self.world_size = world_size
        self.goal = goal

    def __len__(self) -> int:
        return 2**62  # one item per step; the sampler says which steps

    def __getitem__(self, step: int) -> dict[str, np.ndarray]:
        rng = np.random.default_rng([self.seed, self.world_size, self.rank, int(step)])
        pick = rng.integers(0, len(self.ids), size=self.batch_size)
        length = self.lengths[pick]
        first = rng.integers(0, length)
        second = rng.integers(0, length - 1)
        second = second + (second >= first)  # distinct from first, still uniform
        trajectories = self.ids[pick]
        earlier = self.store.gather(trajectories, np.minimum(first, second))
        later = self.store.gather(trajectories, np.maximum(first, second))
        if self.goal:
            goals = self.store.gather(trajectories, length - 1)
            earlier, later = np.stack([earlier, goals], axis=1), np.stack([later, goals], axis=1)
        return {"earlier": earlier, "later": later}
