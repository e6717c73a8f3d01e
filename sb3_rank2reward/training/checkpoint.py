"""Checkpoints of a training run (learner, replay buffer, discriminator, callback state), written atomically."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_rank2reward.callbacks import DiscriminatorCallback
from sb3_rank2reward.serialization import read_json_object, write_directory_atomically

MODEL_FILE = "model.zip"
BUFFER_FILE = "replay_buffer.pkl"
DISC_DIR = "disc"
CALLBACK_DIR = "callback"
RANKER_FILE = "ranker.json"
"""The digest of the ranker the checkpoint's rewards, and the features cached beside its buffer, came from."""


def save_checkpoint(folder: Path, model: BaseAlgorithm, disc_callback: DiscriminatorCallback | None,
                    ranker_sha256: str | None = None) -> Path:
    """
    Write ``folder`` (replacing it only once the new one is complete): the SB3 model zip (no reward networks in
    it), its replay buffer, the discriminator, the discriminator callback's state and the ranker's digest.

    :param folder: the checkpoint directory
    :param model: the learner
    :param disc_callback: the callback that trains D, if the method has one
    :param ranker_sha256: the digest of the ranker the rewards come from (``None``: a reward without one)
    """

    def fill(tmp: Path) -> None:
        if ranker_sha256 is not None:
            (tmp / RANKER_FILE).write_text(json.dumps({"sha256": ranker_sha256}))
        model.save(tmp / MODEL_FILE)
        if isinstance(model, OffPolicyAlgorithm):
            model.save_replay_buffer(tmp / BUFFER_FILE)
        if disc_callback is not None and disc_callback.link is not None:
            (tmp / CALLBACK_DIR).mkdir()
            disc_callback.save_state(tmp / CALLBACK_DIR)
            if disc_callback.reward_fn.disc is not None:
                disc_callback.reward_fn.disc.save(tmp / DISC_DIR)

    return write_directory_atomically(folder, fill)


def check_same_ranker(folder: Path, ranker: str, ranker_sha256: str) -> None:
    """
    Refuse to resume from ``folder`` with a ranker other than the one its rewards came from: its replay buffer
    holds that ranker's rewards (and its trunk's features), so going on would train on two rewards at once. A
    checkpoint written before digests were kept is not checked.

    :param folder: the checkpoint directory
    :param ranker: the ranker directory of the resumed run, for the message
    :param ranker_sha256: its digest
    :raises ValueError: the checkpoint's ranker was another one
    """
    file = folder / RANKER_FILE
    if not file.is_file():
        return
    saved = read_json_object(file, "a checkpoint's ranker digest").get("sha256")
    if saved != ranker_sha256:
        raise ValueError(f"{ranker}: not the ranker {folder} was trained with (sha256 {str(saved)[:12]}..., this one "
                         f"{ranker_sha256[:12]}...): its replay buffer holds the other ranker's rewards; resume with "
                         "that ranker, or start the run anew in another --out")


class CheckpointEvery(BaseCallback):
    """
    Save a checkpoint at the first rollout end after every ``save_freq`` environment steps, then call
    ``after_save`` (e.g. to redraw the learning curve).

    :param folder: the checkpoint directory (one, replaced each time)
    :param save_freq: environment steps between checkpoints
    :param disc_callback: the discriminator callback whose state goes with the checkpoint
    :param after_save: called with the number of environment steps after each checkpoint
    :param ranker_sha256: the digest of the ranker the rewards come from, kept with each checkpoint
    """

    def __init__(self, folder: str | Path, save_freq: int, disc_callback: DiscriminatorCallback | None = None,
                 after_save: Callable[[int], None] | None = None, ranker_sha256: str | None = None) -> None:
        super().__init__()
        if not (save_freq > 0):
            raise ValueError("save_freq must be positive")
        self.folder = Path(folder)
        self.save_freq = save_freq
        self.disc_callback = disc_callback
        self.after_save = after_save
        self.ranker_sha256 = ranker_sha256
        self.last_save = 0

    def _on_training_start(self) -> None:
        self.last_save = self.num_timesteps

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        # at the end of a rollout every collected transition is in the buffer (and, with the discriminator
        # callback placed before this one, D's update and the relabelling are done)
        if self.num_timesteps - self.last_save >= self.save_freq:
            self.save()

    def save(self) -> None:
        """Write the checkpoint now."""
        save_checkpoint(self.folder, self.model, self.disc_callback, self.ranker_sha256)
        self.last_save = self.num_timesteps
        if self.after_save is not None:
            self.after_save(self.num_timesteps)
