"""The settings of one ``sb3-r2r train`` run, declared once: the ``train`` command's options are made from them."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

from sb3_rank2reward.callbacks import FRESHNESS
from sb3_rank2reward.checks import check_learning_rate
from sb3_rank2reward.discriminator import check_grad_penalty, check_pu_prior
from sb3_rank2reward.reward import METHODS, check_alpha, check_disc_logit_floor
from sb3_rank2reward.training.learners import ALGOS, ON_POLICY_ALGOS
from sb3_rank2reward.training.policy_eval import (
    DEFAULT_VIDEO_EVERY,
    check_reward_episodes,
    check_stop_success,
    check_video_every,
)
from sb3_rank2reward.trunk import DISC_INPUTS
from sb3_rank2reward.video.lerobot import DatasetSelection

VEC_ENVS = ("dummy", "subproc")


@dataclass
class TrainConfig:
    """
    Everything that defines a training run (saved as ``RUN_DIR/config.json``).

    :param env: a Meta-World v3 task (``"reach-v3"``) or a gymnasium id
    :param out: the run directory
    :param ranker: the ranker directory (needed by every method but ``env``; its input defines the reward's
        input: camera frames for rankers trained on video, the observation otherwise)
    :param method: the reward, one of :data:`~sb3_rank2reward.reward.METHODS`
    :param algo: ``sac``, ``td3``, ``tqc`` (sb3-contrib), ``ppo``, or SBX's JAX learners ``sbx-sac``, ``sbx-tqc``,
        ``sbx-crossq`` (the ``[sbx]`` extra; see :mod:`~sb3_rank2reward.training.learners`)
    :param steps: total environment steps
    :param seed: seeds the learner, the discriminator and the environments
    :param n_envs: sub-environments
    :param alpha: weight of the discriminator term of ``rank2reward``
    :param expert: expert videos or arrays for the discriminator's positives, or a LeRobot dataset (default: the
        ranker's input, with the camera and episodes it was fitted on)
    :param expert_camera_key: a LeRobot dataset ``expert``'s camera (default: its only one)
    :param expert_episodes: a LeRobot dataset ``expert``'s episodes, as ``fit-ranker --episodes`` takes them
        (default: all)
    :param max_episode_steps: episode length (default: 150 for Meta-World, the env's own otherwise)
    :param eval_freq: environment steps between evaluations
    :param eval_episodes: episodes per evaluation
    :param eval_reward_episodes: compute the learned reward in the first this many episodes of each evaluation
        only (its learned and ranking returns are theirs); the others run without it, which with a camera reward
        saves a render and a reward a step. Success and true return are every episode's. Default: every episode
    :param checkpoint_freq: environment steps between checkpoints
    :param disc_train_freq: environment steps between discriminator updates
    :param disc_gradient_steps: gradient steps per discriminator update
    :param disc_learning_starts: no discriminator update before this many steps
    :param disc_batch_size: expert and policy states per discriminator gradient step (each)
    :param disc_input: for rankers of camera frames: ``"trunk"``, the ranker is split at its convolutional
        trunk and D is an MLP on the trunk's cached features (one CNN pass per frame, cheap updates and
        relabelling; goal-conditioned: the features of the frame and of its goal image); ``"frames"``, D has a
        CNN of its own on the frames
    :param disc_mixup: train D on mixup of expert and policy states (``lam ~ Beta(1, 1)``), which keeps its
        logits graded instead of saturated
    :param disc_grad_penalty: weight of a gradient penalty on D (WGAN-GP's, as DAC uses it: ``logit D`` kept
        1-Lipschitz on the segments between expert and policy features), which keeps ``logit D`` graded where a
        plain D saturates; 0, the default, is none (the authors'). Needs ``disc_input="trunk"`` for camera rankers
    :param disc_pu_prior: train D as a positive-unlabeled classifier (Kiryo et al.'s nnPU risk): the policy's states
        are unlabeled, this share of them taken to look like the expert's, so D does not call the policy's
        expert-like states its own with certainty; 0, the default, is a plain D (the authors'). Not with
        ``disc_mixup``, nor for goal-conditioned rankers
    :param disc_logit_floor: clip ``logit D`` from below at this value (default: at ``-11.51``, D clipped at
        ``1e-5``); with a higher floor, the states D calls the policy's are ordered by the ranking term alone
    :param disc_policy_window: draw D's negatives from the policy's most recent this many states (default: the
        whole replay buffer, as the authors; on-policy learners the last 100,000)
    :param disc_hidden_sizes: hidden layers of D's head (default: the ranker's, 256 for a camera ranker's head on
        its trunk features); a narrower first layer makes D's updates and its scoring of batches cheaper
    :param disc_freshness: off-policy learners: how the rewards are kept current after each update of D, one of
        :data:`~sb3_rank2reward.callbacks.FRESHNESS` (``auto``: each batch scored as it is drawn once the buffer
        holds more transitions than the learner samples before the next update, else every stored reward
        rewritten; the same rewards either way). ``collection`` never refreshes them (the authors' code, for
        comparison)
    :param learning_starts: off-policy learners: random steps before learning
    :param learning_rate: the learner's learning rate
    :param batch_size: the learner's batch size
    :param buffer_size: replay buffer size (default: ``min(steps, 1_000_000)``)
    :param net_arch: hidden layers of the policy and value networks
    :param camera: override the recording's camera (Meta-World)
    :param frame_size: override the recording's frame size, in pixels a side (refused unless the ranker's
        network takes that size after its preprocessing, e.g. a ranker fitted with ``--size``)
    :param fixed_variation: Meta-World: start every episode from the task variation this seed draws (default:
        the recording's, i.e. that of the expert videos; without one, positions are drawn at every reset)
    :param stop_success: end the run at the first evaluation whose success at any step reaches this rate (e.g.
        0.8: the budget at which a task is learned); ``None``, the default, runs all ``steps``
    :param verbose: 1 prints evaluations and discriminator updates
    :param fixed_horizon: episodes last their full length even when the env terminates (the final state is
        kept and scored until the time limit), so that ending early is not rewarded; see
        :class:`~sb3_rank2reward.termination.FixedHorizon`. Without it, a warning is given when episodes end early
        while every reward is negative
    :param vec_env: ``"dummy"`` runs the sub-environments in this process, ``"subproc"`` one process each
    :param video: record the first episode of every 5th evaluation, and of the final one, as a reward video
        (``RUN_DIR/videos/step_<steps>.mp4``, and TensorBoard's ``eval/video`` where moviepy is installed): the
        frame the reward sees beside the learned reward, its terms and the true reward, success shaded
    :param video_every: a reward video at every this many evaluations (and the final one); giving it turns
        videos on (default with ``video``: 5)
    :param overlap: off-policy learners with ``vec_env="subproc"``: the learner's gradient steps run while the
        sub-environments step (render and reward included), so that one run keeps two cores busy; the policy
        that acts is one update behind (see :func:`~sb3_rank2reward.overlap.overlapped`)
    """

    env: str
    out: str
    ranker: str | None = None
    method: str = field(default="rank2reward", metadata={"choices": METHODS})
    algo: str = field(default="sac", metadata={"choices": ALGOS})
    steps: int = 50_000
    seed: int = 0
    n_envs: int = 1
    alpha: float = 1.0
    expert: str | None = None
    expert_camera_key: str | None = None
    expert_episodes: str | None = None
    max_episode_steps: int | None = None
    eval_freq: int = 5000
    eval_episodes: int = 10
    eval_reward_episodes: int | None = None
    checkpoint_freq: int = 10_000
    disc_train_freq: int = field(default=2000, metadata={"group": "discriminator"})
    disc_gradient_steps: int = field(default=20, metadata={"group": "discriminator"})
    disc_learning_starts: int = field(default=0, metadata={"group": "discriminator"})
    disc_batch_size: int = field(default=256, metadata={"group": "discriminator"})
    disc_input: str = field(default="trunk", metadata={"group": "discriminator", "choices": DISC_INPUTS})
    disc_mixup: bool = field(default=False, metadata={"group": "discriminator"})
    disc_grad_penalty: float = field(default=0.0, metadata={"group": "discriminator"})
    disc_pu_prior: float = field(default=0.0, metadata={"group": "discriminator"})
    disc_logit_floor: float | None = field(default=None, metadata={"group": "discriminator"})
    disc_policy_window: int | None = field(default=None, metadata={"group": "discriminator"})
    disc_hidden_sizes: list[int] | None = field(default=None, metadata={"group": "discriminator"})
    disc_freshness: str = field(default="auto", metadata={"group": "discriminator", "choices": FRESHNESS})
    learning_starts: int = field(default=1000, metadata={"group": "learner"})
    learning_rate: float = field(default=3e-4, metadata={"group": "learner", "flag": "--lr"})
    batch_size: int = field(default=256, metadata={"group": "learner"})
    buffer_size: int | None = field(default=None, metadata={"group": "learner"})
    net_arch: list[int] = field(default_factory=lambda: [256, 256], metadata={"group": "learner"})
    camera: str | None = field(default=None, metadata={"group": "camera"})
    frame_size: int | None = field(default=None, metadata={"group": "camera"})
    fixed_variation: int | None = field(default=None, metadata={"group": "camera"})
    stop_success: float | None = None
    verbose: int = 1
    fixed_horizon: bool = False
    vec_env: str = field(default="dummy", metadata={"choices": VEC_ENVS})
    overlap: bool = False
    video: bool = field(default=False, metadata={"group": "reward videos"})
    video_every: int | None = field(default=None, metadata={"group": "reward videos"})

    @property
    def video_rate(self) -> int | None:
        """Evaluations between reward videos (``None``: no videos)."""
        if self.video_every is not None:
            return self.video_every
        return DEFAULT_VIDEO_EVERY if self.video else None

    def __post_init__(self) -> None:
        for f in fields(self):
            choices = f.metadata.get("choices")
            if choices is not None and getattr(self, f.name) not in choices:
                raise ValueError(f"{f.name} must be one of {choices}, not {getattr(self, f.name)!r}")
        for name in ("steps", "n_envs", "eval_freq", "eval_episodes", "checkpoint_freq", "disc_train_freq",
                     "disc_gradient_steps", "disc_batch_size", "batch_size"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, not {getattr(self, name)}")
        for name in ("max_episode_steps", "buffer_size", "frame_size"):  # None: the default
            if getattr(self, name) is not None and getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, not {getattr(self, name)}")
        for name in ("seed", "learning_starts", "disc_learning_starts"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be at least 0, not {getattr(self, name)}")
        check_learning_rate(self.learning_rate)
        check_stop_success(self.stop_success)
        check_video_every(self.video_every)
        check_reward_episodes(self.eval_reward_episodes, self.video_rate, name="eval_reward_episodes")
        check_alpha(self.alpha)
        if any(width <= 0 for width in self.net_arch):
            raise ValueError(f"net_arch's layer widths must be positive, not {self.net_arch}")
        if self.disc_hidden_sizes is not None and (not self.disc_hidden_sizes
                                                   or any(width <= 0 for width in self.disc_hidden_sizes)):
            raise ValueError(f"disc_hidden_sizes must list positive layer widths, not {self.disc_hidden_sizes}")
        check_disc_logit_floor(self.disc_logit_floor)
        check_grad_penalty(self.disc_grad_penalty, "disc_grad_penalty")
        if self.disc_grad_penalty > 0 and self.disc_input == "frames":
            raise ValueError("disc_grad_penalty needs disc_input 'trunk': a D with a CNN of its own could rescale its "
                             "features and undo the penalty")
        check_pu_prior(self.disc_pu_prior, self.disc_mixup, "disc_pu_prior", "disc_mixup")
        if self.disc_policy_window is not None and self.disc_policy_window < self.disc_batch_size:
            raise ValueError(f"disc_policy_window must be at least disc_batch_size ({self.disc_batch_size}), "
                             f"not {self.disc_policy_window}")
        if self.overlap and (self.algo in ON_POLICY_ALGOS or self.vec_env != "subproc"):
            raise ValueError("--overlap needs an off-policy learner (--algo sac, td3, tqc, sbx-...) and --vec-env "
                             "subproc (the "
                             f"sub-environments step in their own processes), not --algo {self.algo} with --vec-env "
                             f"{self.vec_env}")
        if self.method != "env" and self.ranker is None:
            raise ValueError(f"method {self.method!r} needs --ranker (a directory written by fit-ranker)")

    def expert_selection(self) -> DatasetSelection | None:
        """The camera and episodes of a LeRobot dataset ``expert`` (``None``: none chosen)."""
        selection = DatasetSelection(self.expert_camera_key, self.expert_episodes)
        return None if selection.is_empty() else selection

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> TrainConfig:
        """Rebuild from ``asdict`` output, ignoring unknown keys."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})
