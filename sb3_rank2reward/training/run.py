"""One training run of ``sb3-r2r train``: a task, a learned reward, an SB3 learner, evaluation and checkpoints."""

from __future__ import annotations

import json
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import MISSING, asdict, fields
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_rank2reward.buffers import ScoredReplayBuffer
from sb3_rank2reward.callbacks import DiscriminatorCallback
from sb3_rank2reward.data import read_ranker_expert
from sb3_rank2reward.discriminator import Discriminator
from sb3_rank2reward.envs.metaworld import DEFAULT_EPISODE_STEPS, is_metaworld_task
from sb3_rank2reward.ranker import Ranker
from sb3_rank2reward.reward import LearnedReward
from sb3_rank2reward.reward_input import CameraFrames
from sb3_rank2reward.serialization import (
    model_dir_sha256,
    reading_checkpoint_file,
    write_directory_atomically,
    write_file_atomically,
)
from sb3_rank2reward.termination import TerminationBiasCheck
from sb3_rank2reward.training.checkpoint import (
    BUFFER_FILE,
    CALLBACK_DIR,
    DISC_DIR,
    MODEL_FILE,
    CheckpointEvery,
    check_same_ranker,
)
from sb3_rank2reward.training.config import TrainConfig
from sb3_rank2reward.training.envs import expert_goal_images, make_task_env, rendered_frame_size, wrap_reward
from sb3_rank2reward.training.learners import ON_POLICY_ALGOS, learner_class
from sb3_rank2reward.training.policy_eval import (
    VIDEO_DIR,
    SuccessEvalCallback,
    expert_ranking_returns,
    plot_learning_curve,
)
from sb3_rank2reward.training.workers import CheckedSubprocVecEnv
from sb3_rank2reward.trunk import can_split, split_ranker
from sb3_rank2reward.video import Recording
from sb3_rank2reward.video.memory import USABLE_SHARE, MemoryBudgetError, available_memory, gib

CONFIG_FILE = "config.json"
RESULT_FILE = "result.json"
EVAL_FILE = "eval.csv"
CURVE_FILE = "learning_curve.png"
CHECKPOINT_DIR = "checkpoint"
FINAL_DIR = "final"
EVAL_SEED = 10_000  # evaluation episodes (and Meta-World task variations) never overlap with training ones
# settings that may change between an interrupted run and its resumption
# out: the folder may move; disc_input: a checkpoint's D of other inputs is refused on loading (_load_model)
# disc_freshness: the same rewards either way; stop_success: when to stop, not what is learned; video,
# video_every, eval_reward_episodes: what is shown or measured of the evaluations, not what is learned
RESUMABLE_CHANGES = {"steps", "verbose", "checkpoint_freq", "vec_env", "out", "disc_input", "disc_freshness",
                     "stop_success", "video", "video_every", "eval_reward_episodes"}


SHORT_EXPERT = 0.8  # warn when D's expert trajectories are shorter than this share of an episode
LARGE_BUFFER = 300_000  # from here on, D's first layer on the trunk's features is most of keeping rewards fresh
NARROW_HEAD = 32  # D's first layers this wide or narrower cost about 1 ms a step at 1M (docs/benchmarks.md)


def fresh_reward_note(disc: Discriminator | None, buffer_transitions: int) -> str | None:
    """
    A note for a run whose replay buffer is large and whose D reads the ranker's trunk features through a wide
    first layer: keeping every reward fresh then costs several ms a step (6.3 at 1M with 256; 0.95 with 16), and a
    narrower head keeps the cost near 1 ms. ``None`` where the note does not apply.

    :param disc: the run's discriminator (``None``: a reward without one)
    :param buffer_transitions: the replay buffer's capacity (0: an on-policy learner)
    """
    if disc is None or buffer_transitions < LARGE_BUFFER:
        return None
    encoder = disc.input_encoder
    width = disc.config.hidden_sizes[0] if disc.config.hidden_sizes else 0
    if encoder is None or encoder.config.kind != "conv_trunk" or width <= NARROW_HEAD:
        return None
    return (f"note: a replay buffer of {buffer_transitions:,} transitions, and D's first layer is {width} wide on the "
            f"trunk's {int(np.prod(disc.spec.shape))} features: keeping every reward fresh costs several ms a step "
            "as the buffer fills (6.3 ms at 1M with 256); --disc-hidden-sizes 16 256 costs about 1 ms there and kept "
            "D's accuracy in RL (docs/benchmarks.md, cost of a camera-reward step)")


def warn_if_expert_ends_early(expert: list[np.ndarray], episode_steps: int | None) -> None:
    """
    Warn when D's expert trajectories are much shorter than the learner's episodes.

    States the policy reaches after the expert's videos have ended (such as holding the goal once the task is
    done) are then rare among D's positives, and its term penalizes them: on Meta-World button-press, videos
    that end 10 steps after success against 150-step episodes. Only episodes that run on after the task is done
    are concerned.

    :param expert: D's expert trajectories (one array of states or features each)
    :param episode_steps: the learner's episode length in steps (``None``: unknown, no check)
    """
    if episode_steps is None or not expert:
        return
    frames = float(np.median([len(e) for e in expert]))
    if frames < SHORT_EXPERT * (episode_steps + 1):
        warnings.warn(f"the discriminator's expert trajectories are {frames:.0f} frames long (median) while episodes "
                      f"run {episode_steps} steps: if an episode goes on after the task is done, D counts the "
                      "states after the videos end as the policy's and its term penalizes holding the goal. "
                      "Pass --expert videos that run as long as an episode (Meta-World: record-demos --horizon "
                      f"{episode_steps} writes them to OUT/horizon/, which train takes by default)", UserWarning,
                      stacklevel=2)


def goal_horizon(expert: list[np.ndarray] | None, episode_steps: int | None) -> int:
    """
    The step at which an episode's goal image is taken, to look like the last frames of D's expert videos: the
    episode length where those run as long as an episode (``record-demos --horizon``), else 0 (10 steps after
    the expert's first success, where the ranker's videos end).

    :param expert: D's expert trajectories (``None``: no D)
    :param episode_steps: the learner's episode length in steps (``None``: unknown)
    """
    if not expert or episode_steps is None:
        return 0
    frames = float(np.median([len(e) for e in expert]))
    return episode_steps if frames >= SHORT_EXPERT * (episode_steps + 1) else 0


def _max_episode_steps(config: TrainConfig) -> int | None:
    if config.max_episode_steps is None and is_metaworld_task(config.env):
        return DEFAULT_EPISODE_STEPS
    return config.max_episode_steps


def _recording(config: TrainConfig) -> Recording:
    saved = Recording.load(config.ranker) if config.ranker else None
    variation = config.fixed_variation if config.fixed_variation is not None else (
        saved.fixed_variation if saved else None)
    return Recording(env=config.env, camera=config.camera or (saved.camera if saved else None),
                     frame_size=config.frame_size or (saved.frame_size if saved else None), fixed_variation=variation,
                     expert_aim=saved.expert_aim if saved else None)  # goal images come from the videos' expert


class TrainingRun:
    """
    Build (or restore) everything a run needs and train it; see :func:`train`.

    :param config: the run's settings
    :param resume: continue from ``RUN_DIR/checkpoint`` if it exists
    """

    def __init__(self, config: TrainConfig, resume: bool = False) -> None:
        self.config = config
        self.out = Path(config.out)
        new_run = self._check_run_dir(resume)
        torch.manual_seed(config.seed)
        self.ranker = Ranker.load(config.ranker) if config.ranker else None
        if self.ranker is not None and config.disc_input == "trunk" and can_split(self.ranker):
            self.ranker = split_ranker(self.ranker)
        self.recording = _recording(config)
        self.reward = self._reward()
        # which ranker the rewards come from: kept with each checkpoint and in result.json
        self.ranker_sha256 = model_dir_sha256(config.ranker) if config.ranker and self.reward.is_learned else None
        render = self.reward.reads_camera
        steps = self.episode_steps = _max_episode_steps(config)
        # D's expert trajectories, read before anything is made: a bad path fails here
        self.disc_expert_trajectories, self.disc_expert = self._read_disc_expert()
        self._warn_of_unseen_camera()
        # goal-conditioned rewards: each episode's goal image, like the last frames of D's expert videos
        horizon = goal_horizon(self.disc_expert_trajectories, steps)
        eval_goals = expert_goal_images(config.env, self.reward, self.recording, horizon)  # refuses other tasks
        if eval_goals is not None and config.verbose:
            end = f"step {horizon}" if horizon else "10 steps after its first success"
            print(f"goals: each episode's goal image is the scripted expert's frame at {end} from the episode's "
                  "task variation", flush=True)

        def make(rank: int) -> Callable[[], gym.Env]:
            def thunk() -> gym.Env:
                env = make_task_env(config.env, seed=config.seed * 100 + rank, render=render,
                                    recording=self.recording, max_episode_steps=steps)
                goals = expert_goal_images(config.env, self.reward, self.recording, horizon)
                return Monitor(wrap_reward(env, self.reward, config.fixed_horizon, steps, goal_fn=goals))
            return thunk

        thunks = [make(i) for i in range(config.n_envs)]
        try:
            self.env = (CheckedSubprocVecEnv(thunks, name=config.env) if config.vec_env == "subproc"
                        else DummyVecEnv(thunks))
        except BaseException:
            if eval_goals is not None:
                eval_goals.close()
            raise
        try:  # a run that fails to start closes what it opened and leaves its --out as it was
            self.env.seed(config.seed)
            # the evaluation env computes the same reward, with the same D: in this process, it is the one trained
            # reward videos of a reward of states show the env's render: the evaluation env renders then
            eval_render = render or config.video_rate is not None
            self.eval_env = wrap_reward(make_task_env(config.env, seed=EVAL_SEED + config.seed, render=eval_render,
                                                      recording=self.recording, max_episode_steps=steps),
                                        self.reward, config.fixed_horizon, steps, goal_fn=eval_goals)
            if render:
                self._check_frame_size()
            self.checkpoint = self.out / CHECKPOINT_DIR
            self.resuming = resume and (self.checkpoint / MODEL_FILE).is_file()
            self.model = self._load_model() if self.resuming else self._new_model()
            self.disc_callback = self._disc_callback()  # checks D's expert states
            self._check_reward_input_memory()
            if self.model.num_timesteps > config.steps:
                raise ValueError(f"{self.out} has run {self.model.num_timesteps} steps already: --steps must be at "
                                 f"least that, not {config.steps}")
            # the expert's ranking return: the reference for the policy's (a policy far above it games the ranker)
            self.expert_ranking = self._expert_ranking()
            self._write_config(new_run)
        except BaseException:
            self.close()
            raise

    def _check_run_dir(self, resume: bool) -> bool:
        """Refuse an --out this run may not use; ``True`` for a new run (no config there yet)."""
        saved_file = self.out / CONFIG_FILE
        new = asdict(self.config)
        exists = saved_file.is_file()  # looked at once: a run that starts there after this is caught on writing
        if exists:
            if not resume:
                raise ValueError(f"{self.out} holds a run already: pass --resume to continue it, or another --out")
            try:
                saved = json.loads(saved_file.read_text())
            except json.JSONDecodeError as error:
                raise ValueError(f"{saved_file} is not valid JSON ({error}): it is not a run's config") from error
            # a setting added after the run was started is absent from its config: it ran with the default
            saved = {**{f.name: f.default for f in fields(TrainConfig) if f.default is not MISSING}, **saved}
            changed = {k for k in new if k not in RESUMABLE_CHANGES and saved.get(k) != new[k]}
            if changed:
                raise ValueError(f"{self.out}: --resume with different settings: "
                                 + ", ".join(f"{k} {saved.get(k)!r} -> {new[k]!r}" for k in sorted(changed)))
        return not exists

    def _check_frame_size(self) -> None:
        """Refuse, before anything is written, a camera whose frames the ranker and D cannot take."""
        size = rendered_frame_size(self.config.env, self.recording)
        if size is None:  # the env's own size: one frame of the evaluation env says it
            self.eval_env.reset(seed=EVAL_SEED + self.config.seed)
            frame = np.asarray(self.eval_env.render())
            height, width = frame.shape[:2]
        else:
            height = width = size
        model = self.reward.input_model  # the camera computes its input (ranker and D take the same)
        assert model is not None  # a reward that reads the camera has a network
        try:
            CameraFrames.check_frame_size(model, width, height)
        except ValueError as error:
            raise ValueError(f"{self.config.ranker}: {error}") from None

    def _write_config(self, new_run: bool) -> None:
        """Write config.json; a new run's must still be the first one there (another run may have started)."""
        self.out.mkdir(parents=True, exist_ok=True)
        text = json.dumps(asdict(self.config), indent=2)
        if not new_run:
            write_file_atomically(self.out / CONFIG_FILE, text)
            return
        tmp = write_file_atomically(self.out / f".{CONFIG_FILE}.new-{os.getpid()}", text)
        try:
            os.link(tmp, self.out / CONFIG_FILE)  # fails if another run took this --out since the check
        except FileExistsError as error:
            raise ValueError(f"{self.out} holds a run already: another run started there meanwhile") from error
        finally:
            tmp.unlink()

    def _reward(self) -> LearnedReward:
        config = self.config
        if config.method == "env":
            return LearnedReward(None, None, method="env")
        assert self.ranker is not None  # TrainConfig requires --ranker for every method but env
        hidden = None if config.disc_hidden_sizes is None else tuple(config.disc_hidden_sizes)
        disc = (Discriminator.like(self.ranker, hidden_sizes=hidden, seed=config.seed)
                if config.method != "ranking_only" else None)
        return LearnedReward(self.ranker, disc, method=config.method, alpha=config.alpha,
                             disc_logit_floor=config.disc_logit_floor)

    def _algo_kwargs(self) -> dict[str, Any]:
        config = self.config
        kwargs: dict[str, Any] = dict(learning_rate=config.learning_rate, seed=config.seed, verbose=0,
                                      policy_kwargs=dict(net_arch=list(config.net_arch)),
                                      tensorboard_log=str(self.out / "tb"))
        if config.algo in ON_POLICY_ALGOS:
            # SB3's 2048 steps per rollout, unless the whole run is shorter
            n_steps = max(16, min(2048, config.steps // config.n_envs))
            return {**kwargs, "n_steps": n_steps, "batch_size": min(config.batch_size, n_steps * config.n_envs)}
        kwargs.update(batch_size=config.batch_size, learning_starts=config.learning_starts,
                      buffer_size=self._buffer_transitions())
        if self.reward.uses_disc and not isinstance(self.env.observation_space, gym.spaces.Dict):
            kwargs["replay_buffer_class"] = ScoredReplayBuffer  # batches scored as drawn, once that is cheaper
        if config.algo == "td3":
            shape = self.env.action_space.shape
            assert shape is not None  # TD3 acts in a Box
            n_actions = shape[0]
            kwargs["action_noise"] = NormalActionNoise(np.zeros(n_actions), 0.1 * np.ones(n_actions))
        return kwargs

    def _new_model(self) -> BaseAlgorithm:
        return learner_class(self.config.algo, self.config.overlap)("MlpPolicy", self.env, **self._algo_kwargs())

    def _load_model(self) -> BaseAlgorithm:
        if self.ranker_sha256 is not None:
            assert self.config.ranker is not None  # a digest is taken of the run's ranker
            check_same_ranker(self.checkpoint, self.config.ranker, self.ranker_sha256)
        saved_disc = None
        if self.reward.disc is not None:  # checked before the (large) replay buffer is read
            saved_disc = Discriminator.load(self.checkpoint / DISC_DIR)
            if saved_disc.spec != self.reward.disc.spec:
                was = "frames" if saved_disc.spec.kind == "image" else "trunk"
                raise ValueError(f"{self.checkpoint / DISC_DIR}: the checkpoint's discriminator takes "
                                 f"{saved_disc.spec}, this run's would take {self.reward.disc.spec}: resume with the "
                                 f"inputs it was trained on (--disc-input {was}), or start again in a new --out")
        cls = learner_class(self.config.algo, self.config.overlap)
        kwargs: dict[str, Any] = {"tensorboard_log": str(self.out / "tb")}
        with reading_checkpoint_file(self.checkpoint / MODEL_FILE):
            model = cls.load(self.checkpoint / MODEL_FILE, env=self.env, **kwargs)
        if isinstance(model, OffPolicyAlgorithm):
            if not (self.checkpoint / BUFFER_FILE).is_file():
                raise FileNotFoundError(f"{self.checkpoint / BUFFER_FILE} is missing: the checkpoint is incomplete")
            with reading_checkpoint_file(self.checkpoint / BUFFER_FILE):
                model.load_replay_buffer(self.checkpoint / BUFFER_FILE)
        if self.reward.disc is not None and saved_disc is not None:
            self.reward.disc.load_state_dict(saved_disc.state_dict())
        return model

    def _warn_of_unseen_camera(self) -> None:
        """One warning each where the ranker's videos, or D's, were not filmed from the reward's camera."""
        if not self.reward.reads_camera:
            return
        camera, messages = self.recording.camera, []
        ranker_videos = Recording.load(self.config.ranker) if self.config.ranker else None
        if ranker_videos:
            messages.append(ranker_videos.unseen_camera(camera))
        disc_videos = Recording.find(self.disc_expert) if self.disc_expert else None
        if disc_videos:
            messages.append(disc_videos.unseen_camera(
                camera, videos="D's expert videos",
                consequence=f"D learns to tell the cameras apart, not the behaviour; give D videos filmed from "
                            f"{camera} (--expert), or train with --method ranking_only"))
        for message in filter(None, messages):
            warnings.warn(message, UserWarning, stacklevel=3)

    def _read_disc_expert(self) -> tuple[list[np.ndarray] | None, Path | None]:
        """D's expert trajectories and where they were read from (``None, None`` for a reward without D)."""
        if not self.reward.uses_disc:
            return None, None
        config = self.config
        assert config.ranker is not None and self.ranker is not None  # a reward with D has a ranker
        expert, path = read_ranker_expert(config.ranker, self.ranker, config.expert, config.expert_selection())
        return expert, path.resolve()

    def _episode_steps(self) -> int | None:
        """The episodes' length in steps: the run's, or the evaluation env's time limit (``None``: none)."""
        spec = self.eval_env.spec
        return self.episode_steps or (spec.max_episode_steps if spec is not None else None)

    def _expert_ranking(self) -> dict[str, Any] | None:
        """
        The expert's ranking return (:func:`expert_ranking_returns`, over an episode's steps) of the expert
        trajectories D takes (read for this alone for ``ranking_only``): its mean and std over the trajectories,
        their number, their median steps and the episodes'. ``None`` for a reward without the ranking term, a
        goal-conditioned one (each state's goal is its episode's), or expert trajectories that cannot be scored
        (a warning says why; the run goes on).
        """
        reward, config = self.reward, self.config
        if reward.ranker is None or reward.ranker.spec.goal:
            return None
        trajectories, where = self.disc_expert_trajectories, ""
        try:
            if trajectories is None:  # ranking_only: without D its expert was not read (nor checked)
                assert config.ranker is not None and self.ranker is not None  # a ranking term has a ranker
                trajectories, path = read_ranker_expert(config.ranker, self.ranker, config.expert,
                                                        config.expert_selection())
                where = f"{path}: "
            returns = expert_ranking_returns(reward, trajectories, self._episode_steps())
            if not len(returns):
                raise ValueError("no expert trajectory has a step (each is a single frame)")
        except (OSError, ValueError) as error:  # only a reference: the run goes on without it
            warnings.warn(f"no expert reference for the ranking return: {where}{error}", stacklevel=2)
            return None
        steps = float(np.median([len(t) - 1 for t in trajectories if len(t) > 1]))
        reference = {"mean": float(returns.mean()), "std": float(returns.std()), "trajectories": len(returns),
                     "median_steps": steps, "episode_steps": self._episode_steps()}
        if config.verbose:
            episodes = reference["episode_steps"]
            over = "" if not episodes or steps == episodes else (
                f", {'held at their last frame' if steps < episodes else 'cut'} to the episodes' {episodes}")
            print(f"expert reference: ranking return {reference['mean']:.1f} ± {reference['std']:.1f} over "
                  f"{len(returns)} expert trajectories of {steps:.0f} steps (median){over}", flush=True)
        return reference

    def _buffer_transitions(self) -> int:
        """The replay buffer's capacity (0 for on-policy learners): never more than the run's steps need."""
        config = self.config
        if config.algo in ON_POLICY_ALGOS:
            return 0
        # the replay buffer (and the camera frames kept beside it) never needs more room than the run's steps
        buffer_size = config.buffer_size or min(config.steps, 1_000_000)
        return max(1, buffer_size // config.n_envs) * config.n_envs

    def _disc_callback(self) -> DiscriminatorCallback | None:
        expert, path = self.disc_expert_trajectories, self.disc_expert
        if expert is None or path is None:
            return None
        config = self.config
        if config.verbose:
            print(f"discriminator: {len(expert)} expert trajectories from {self.disc_expert} "
                  f"(median {np.median([len(e) for e in expert]):.0f} frames); {self._disc_input_line()}", flush=True)
            if (note := fresh_reward_note(self.reward.disc, self._buffer_transitions())) is not None:
                print(note, flush=True)
        if config.method != "vice":  # vice's positives are the final frames alone
            warn_if_expert_ends_early(expert, self._episode_steps())
        try:  # checks the expert states against D's input, before the run writes anything
            return DiscriminatorCallback(
                expert, reward_fn=self.reward,
                train_freq=config.disc_train_freq,
                gradient_steps=config.disc_gradient_steps, batch_size=config.disc_batch_size,
                learning_starts=config.disc_learning_starts, use_mixup=config.disc_mixup,
                grad_penalty=config.disc_grad_penalty, pu_prior=config.disc_pu_prior, seed=config.seed,
                policy_window=config.disc_policy_window, freshness=config.disc_freshness,
                resume_from=self.checkpoint / CALLBACK_DIR if self.resuming else None, verbose=config.verbose)
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from None

    def _disc_input_line(self) -> str:
        """What D reads, for the verbose output: the ranker's trunk features, frames through its own CNN, states."""
        disc = self.reward.disc
        assert disc is not None  # called for rewards with D
        spec, encoder = disc.spec, disc.input_encoder
        goal = " of the frame and of its goal image" if spec.goal else ""
        if encoder is not None and encoder.config.kind == "conv_trunk":
            return f"it reads the ranker's trunk features{goal} ({int(np.prod(spec.shape))} values each)"
        if encoder is not None:
            return f"it reads the frozen encoder's features{goal} ({int(np.prod(spec.shape))} values each)"
        if spec.kind == "image":
            return "its own CNN reads the frames" + (" and their goal images" if spec.goal else "")
        return "it reads the states" + (" and their goals" if spec.goal else "")

    def _check_reward_input_memory(self) -> None:
        """
        Refuse, before anything is written, a run whose reward inputs kept beside the replay buffer (camera frames
        or features, for D's updates and relabelling) would not fit in :data:`USABLE_SHARE` of the memory
        available once the buffer is full.
        """
        model = self.reward.input_model
        buffer = getattr(self.model, "replay_buffer", None)
        if self.disc_callback is None or buffer is None or model is None or not self.reward.reads_camera:
            return  # no D to retrain, an on-policy learner, or a reward read from the observation (SB3 keeps it)
        slots = buffer.buffer_size * buffer.n_envs
        per_slot = int(np.prod(model.spec.shape)) * model.input_dtype.itemsize
        if model.spec.goal:  # a goal is kept once per episode, with an index per transition
            per_slot += 8 + per_slot // (self.episode_steps or 1)
        available = available_memory()
        limit = int(USABLE_SHARE * available)
        if slots * per_slot <= limit:
            return
        what = ("a frame" if model.spec.kind == "image" else "a feature vector") + (
            " and its share of its episode's goal image" + ("'s" if model.spec.kind != "image" else "")
            if model.spec.goal else "")
        have = f"{gib(limit)} that may be used ({USABLE_SHARE:.0%} of the {gib(available)} available)"
        fix = f"lower --buffer-size to at most {limit // per_slot} transitions"
        if self.config.disc_input == "frames" and self.ranker is not None and can_split(self.ranker):
            fix += ", or keep the ranker's trunk features instead of frames (--disc-input trunk)"
        raise MemoryBudgetError(f"the reward inputs kept beside the replay buffer for the discriminator would take "
                                f"{gib(slots * per_slot)} ({slots} transitions of {per_slot / 1024:.1f} KiB, {what} "
                                f"each), more than the {have}: {fix}")

    def _write_progress(self, rows: list[dict[str, float]]) -> None:
        if rows:
            write_file_atomically(self.out / CURVE_FILE, plot_learning_curve(
                rows, title=f"{self.config.env}, {self.config.method}, seed {self.config.seed}",
                expert_ranking_return=self._expert_ranking_mean()))

    def _expert_ranking_mean(self) -> float | None:
        return None if self.expert_ranking is None else self.expert_ranking["mean"]

    def train(self) -> dict[str, Any]:
        """Train until ``config.steps`` environment steps, evaluating and checkpointing; returns the result."""
        config = self.config
        start = time.perf_counter()
        disc_callback = self.disc_callback
        stats = None if disc_callback is None else (lambda: disc_callback.last_stats)
        evaluation = SuccessEvalCallback(self.eval_env, eval_freq=config.eval_freq, n_episodes=config.eval_episodes,
                                         csv_path=self.out / EVAL_FILE, disc_stats=stats,
                                         seed=EVAL_SEED, expert_ranking_return=self._expert_ranking_mean(),
                                         stop_success=config.stop_success, verbose=config.verbose,
                                         video_every=config.video_rate, video_dir=self.out / VIDEO_DIR,
                                         reward_episodes=config.eval_reward_episodes)
        evaluation.keep_rows_until(self.model.num_timesteps)
        checkpoint = CheckpointEvery(self.checkpoint, config.checkpoint_freq, disc_callback,
                                     after_save=lambda _: self._write_progress(evaluation.rows),
                                     ranker_sha256=self.ranker_sha256)
        bias_check = None if config.fixed_horizon or not self.reward.is_learned else TerminationBiasCheck(verbose=0)
        callbacks: list[BaseCallback] = [c for c in (disc_callback, evaluation, checkpoint, bias_check)
                                         if c is not None]
        remaining = config.steps - self.model.num_timesteps
        if remaining > 0:
            self.model.learn(remaining, callback=CallbackList(callbacks), reset_num_timesteps=not self.resuming,
                             tb_log_name=f"{config.method}_seed{config.seed}")
        else:  # resumed at its last step (finished, or stopped between the last checkpoint and the final files)
            for callback in (evaluation, checkpoint):
                callback.init_callback(self.model)
                callback.on_training_start({}, {})
        stopped = evaluation.stopped_at is not None  # stopped by stop_success: that evaluation is the final one
        if not stopped and (not evaluation.rows or evaluation.rows[-1]["timesteps"] < self.model.num_timesteps):
            evaluation.evaluate()  # the final policy is always evaluated
        if remaining > 0:  # else the checkpoint it resumed from is the model as it is
            checkpoint.save()
        self._write_progress(evaluation.rows)
        self._save_final()
        result = {"config": asdict(config), "final": evaluation.rows[-1], "evaluations": evaluation.rows,
                  "disc_expert": None if self.disc_expert is None else str(self.disc_expert),
                  "ranker_sha256": self.ranker_sha256, "expert_ranking_return": self.expert_ranking,
                  "stopped_at_success": evaluation.stopped_at,
                  "seconds_this_session": time.perf_counter() - start}
        write_file_atomically(self.out / RESULT_FILE, json.dumps(result, indent=2))
        return result

    def _save_final(self) -> None:
        def fill(folder: Path) -> None:
            self.model.save(folder / MODEL_FILE)
            if self.reward.disc is not None:  # the main process's reward, whose D the callback trains
                self.reward.disc.save(folder / DISC_DIR)

        write_directory_atomically(self.out / FINAL_DIR, fill)

    def close(self) -> None:
        """Close the environments and collect them (an old rendering context collected later blanks new frames)."""
        import gc

        self.env.close()
        eval_env = getattr(self, "eval_env", None)  # absent if the run failed to start before making it
        if eval_env is not None:
            eval_env.close()
        gc.collect()


def train(config: TrainConfig, resume: bool = False) -> dict[str, Any]:
    """
    Train an SB3 learner on a learned reward and evaluate it as it goes.

    Writes into ``config.out``: ``config.json``, ``eval.csv`` (one row per evaluation), ``learning_curve.png``,
    TensorBoard logs (``tb/``), ``checkpoint/`` (replaced every ``checkpoint_freq`` steps), ``final/`` (model zip
    and discriminator) and ``result.json``; with ``video`` or ``video_every``, reward videos in ``videos/``.

    Example:
        >>> # skipped: needs a ranker directory (sb3-r2r fit-ranker) and minutes of training
        >>> train(TrainConfig(env="reach-v3", ranker="runs/ranker", out="runs/reach-r2r", steps=20_000))
        ... # doctest: +SKIP

    :param config: the run's settings
    :param resume: continue an interrupted run from its last checkpoint
    :return: the final evaluation and all of them
    """
    run = TrainingRun(config, resume=resume)
    try:
        return run.train()
    finally:
        run.close()
