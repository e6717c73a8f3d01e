"""
rl-zoo3 integration: a wrapper and a callback that a hyperparameter file builds from paths.

rl-zoo3 calls ``env_wrapper`` entries as ``Wrapper(env, **kwargs)`` once per sub-environment (training and
evaluation environments alike) and ``callback`` entries as ``Callback(**kwargs)``, so both take directories
and files rather than objects:

```yaml
Pendulum-v1:
  env_wrapper:
    - sb3_rank2reward.zoo.Rank2RewardZooWrapper:
        ranker_dir: runs/pendulum/ranker
  callback:
    - sb3_rank2reward.zoo.ZooDiscriminatorCallback:
        expert: runs/pendulum/demos/train
        train_freq: 1000
```

Each sub-environment loads its own discriminator; after each update, the callback copies the trained weights
into every other copy of the training environment (``RewardLink``), so every sub-environment computes the
current reward. See ``docs/zoo.md``.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_rank2reward.callbacks import DiscriminatorCallback, RewardLink
from sb3_rank2reward.data import is_array_input, load_trajectory_arrays, read_expert
from sb3_rank2reward.discriminator import Discriminator
from sb3_rank2reward.ranker import Ranker
from sb3_rank2reward.reward import LearnedReward
from sb3_rank2reward.serialization import check_model_dir_replaceable
from sb3_rank2reward.video.encoders import ENCODER_FILE
from sb3_rank2reward.wrappers import Rank2RewardWrapper


def expand_path(path: str | os.PathLike) -> Path:
    """
    A path from a hyperparameter file, with ``~`` and environment variables (``$RUN`` or ``${RUN}``) expanded.

    :param path: the path as written
    """
    expanded = os.path.expandvars(os.path.expanduser(str(path)))
    if "$" in expanded:
        raise ValueError(f"{path}: an environment variable in this path is not set")
    return Path(expanded)


class Rank2RewardZooWrapper(Rank2RewardWrapper):
    """
    A :class:`~sb3_rank2reward.wrappers.Rank2RewardWrapper` built from saved directories (rl-zoo3's ``env_wrapper``).

    The ranker is loaded from ``ranker_dir``; the discriminator from ``disc_dir`` if given, else a fresh one
    like the ranker (:meth:`~sb3_rank2reward.discriminator.Discriminator.like`, seeded by ``disc_seed``, so
    that every sub-environment starts from the same weights). Rankers trained on video take camera frames:
    the environment must then render (``env_kwargs: {render_mode: rgb_array}``), and the frames are
    preprocessed as the ranker's training frames were.

    Example:
        >>> import tempfile
        >>> from sb3_rank2reward import fit_ranker
        >>> runs = Path(tempfile.mkdtemp())
        >>> ranker, _ = fit_ranker([np.linspace(-1, 1, 60, dtype=np.float32)[:, None] * [1, 1, 1]], n_steps=20,
        ...                        progress_bar=False)
        >>> _ = ranker.save(runs / "ranker")  # what sb3-r2r fit-ranker writes
        >>> env = Rank2RewardZooWrapper(gym.make("Pendulum-v1"), ranker_dir=str(runs / "ranker"))
        >>> obs, _ = env.reset(seed=0)
        >>> sorted(env.step(env.action_space.sample())[-1])
        ['env_reward', 'r2r_disc', 'r2r_ranking', 'r2r_reward_input']

    :param env: the environment (rl-zoo3 passes each sub-environment, already inside its ``Monitor``)
    :param ranker_dir: a directory written by :meth:`~sb3_rank2reward.reward_model.RewardModel.save` of a ranker;
        ``None`` for rewards without a ranking term (``gail``, ``airl``), which then need ``disc_dir``
    :param disc_dir: a saved discriminator to start from; ``None`` for a fresh one
    :param method: which reward (see :data:`~sb3_rank2reward.reward.METHODS`)
    :param alpha: weight of the discriminator term of ``rank2reward``
    :param disc_seed: seeds a fresh discriminator's initial weights
    :param disc_hidden_sizes: hidden layers of a fresh discriminator's head (default: the ranker's)
    """

    def __init__(
        self,
        env: gym.Env,
        ranker_dir: str | None = None,
        disc_dir: str | None = None,
        method: str = "rank2reward",
        alpha: float = 1.0,
        disc_seed: int = 0,
        disc_hidden_sizes: list[int] | None = None,
    ) -> None:
        ranker = None if ranker_dir is None else Ranker.load(expand_path(ranker_dir))
        disc = None
        if disc_dir is not None:
            disc = Discriminator.load(expand_path(disc_dir))
        elif ranker is not None:
            sizes = None if disc_hidden_sizes is None else tuple(disc_hidden_sizes)
            disc = Discriminator.like(ranker, hidden_sizes=sizes, seed=disc_seed)
        if ranker is None and disc is None and method != "env":
            raise ValueError(f"method {method!r} needs ranker_dir (a saved ranker) or disc_dir (a saved discriminator)")
        reward = LearnedReward(ranker, disc, method=method, alpha=alpha)
        super().__init__(env, reward=reward, reward_input_fn="camera" if reward.reads_camera else None)


class ZooDiscriminatorCallback(DiscriminatorCallback):
    """
    A :class:`~sb3_rank2reward.callbacks.DiscriminatorCallback` that reads the expert states from a path.

    For rl-zoo3's ``callback``; it can also save the trained discriminator when training ends.

    ``expert`` is read as ``sb3-r2r fit-ranker`` reads its input: ``.npz`` / ``.npy`` arrays (or a folder of
    ``.npy`` files) right away; a folder of videos when training starts, preprocessed (and encoded) as the
    reward's networks expect.

    Example:
        >>> import tempfile
        >>> demos = Path(tempfile.mkdtemp())
        >>> np.save(demos / "episode_0.npy", np.zeros((20, 3), np.float32))  # expert states, one file each
        >>> callback = ZooDiscriminatorCallback(str(demos), train_freq=1000)
        >>> callback.train_freq
        1000

    :param expert: the expert data: arrays or a folder of videos
    :param save_dir: where to save the discriminator when training ends (``None``: not saved); reload it with
        ``disc_dir`` of :class:`Rank2RewardZooWrapper`, e.g. to evaluate or continue
    :param skip_bad: videos only: warn about bad files and go on without them
    :param kwargs: the options of :class:`~sb3_rank2reward.callbacks.DiscriminatorCallback` (``train_freq``,
        ``gradient_steps``, ``batch_size``, ...)
    """

    def __init__(self, expert: str, save_dir: str | None = None, skip_bad: bool = False, **kwargs: Any) -> None:
        self.expert_path = expand_path(expert)
        if not self.expert_path.exists():
            raise FileNotFoundError(f"{self.expert_path}: expert data for the discriminator not found")
        self.skip_bad = skip_bad
        arrays = load_trajectory_arrays(self.expert_path) if is_array_input(self.expert_path) else None
        # None for videos: _init_callback reads them, once the networks' preprocessing is known
        super().__init__(arrays, **kwargs)  # type: ignore[arg-type]
        self.save_dir = None if save_dir is None else expand_path(save_dir)
        if self.save_dir is not None:  # refused now, not after the training
            check_model_dir_replaceable(self.save_dir, "discriminator", (ENCODER_FILE,))

    def _init_callback(self) -> None:
        if self.expert_source is None:  # videos: read now, with the preprocessing the reward's networks expect
            self.expert_source = self._read_videos(RewardLink(self.training_env).reward_fn)
        super()._init_callback()

    def _read_videos(self, reward: LearnedReward) -> list[np.ndarray]:
        if reward.input_model is None:
            return []  # method "env": nothing to train
        return read_expert(self.expert_path, reward.input_model, skip_bad=self.skip_bad)

    def _on_training_end(self) -> None:
        if self.save_dir is not None and self.link is not None and self.reward_fn.disc is not None:
            try:
                self.reward_fn.disc.save(self.save_dir)
            except FileExistsError as error:  # something appeared there during training: D is kept elsewhere
                warnings.warn(str(error), stacklevel=2)  # raising here would lose the agent rl-zoo3 saves next
