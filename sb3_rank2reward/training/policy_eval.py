"""Periodic evaluation during training: success (Meta-World ``info["success"]``), true and learned return."""

from __future__ import annotations

import csv
import importlib.util
import io
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback

from sb3_rank2reward.analysis.reward_video import (
    HEIGHT,
    VIDEO_FPS,
    VIDEO_PRESET,
    Curve,
    CurvePlot,
    as_rgb_frames,
    frame_width,
    reward_video_frames,
)
from sb3_rank2reward.reward import LearnedReward
from sb3_rank2reward.reward_input import CameraFrames
from sb3_rank2reward.serialization import write_file_atomically
from sb3_rank2reward.video.writer import write_video_stream
from sb3_rank2reward.wrappers import DISC_KEY, ENV_REWARD_KEY, RANKING_KEY, Rank2RewardWrapper

EVAL_COLUMNS = ("timesteps", "success_final", "success_any", "true_return", "true_return_std", "learned_return",
                "ranking_return", "disc_acc_expert", "disc_acc_policy", "episodes", "reward_episodes", "wall_seconds")
VIDEO_DIR = "videos"
"""The folder of a run's reward videos: ``step_<timesteps>.mp4``, with the curves' values in ``.json`` beside it."""
DEFAULT_VIDEO_EVERY = 5
"""``train --video``: a reward video at every this many evaluations (the rate whose cost the benchmark measures)."""
_DISC_LABELS = {"rank2reward": "a*logit D", "gail": "D", "airl": "logit D", "vice": "log D"}


class EpisodeRecording:
    """
    What one evaluation episode shows in its reward video: per step, the frame the reward sees (the preprocessed
    camera frame of a camera reward, else the environment's render) of the step's next state, the learned reward,
    its terms, the environment's reward and ``info["success"]``.

    :param env: the evaluation env (its reward's terms, its camera; it must render for rewards of states)
    """

    def __init__(self, env: Rank2RewardWrapper) -> None:
        self.env = env
        self.frames: list[np.ndarray] = []
        self.reward: list[float] = []
        self.ranking_term: list[float] = []
        self.disc_term: list[float] = []
        self.env_reward: list[float] = []
        self.success: list[bool] = []
        self.has_success = False

    def frame(self) -> np.ndarray:
        """The frame the reward sees now (the camera's last one, else a render)."""
        camera = self.env.reward_input_fn
        if isinstance(camera, CameraFrames) and camera.last_frame is not None:
            return camera.last_frame
        frame = self.env.render()
        if not isinstance(frame, np.ndarray):
            raise ValueError("a reward video of a reward of states needs an env that renders (render_mode="
                             f"'rgb_array'); render() returned {type(frame).__name__}")
        return frame

    def add(self, reward: float, info: dict[str, Any]) -> None:
        """
        Record one step, after it was taken.

        :param reward: the step's learned reward
        :param info: the step's ``info`` (with the wrapper's terms)
        """
        frame = as_rgb_frames(self.frame()[None])[0]
        if frame.shape[0] > HEIGHT:  # kept at the video's height: a large render (Pendulum's 500x500) is not held
            frame = cv2.resize(frame, (frame_width(*frame.shape[:2]), HEIGHT), interpolation=cv2.INTER_AREA)
        self.frames.append(frame)
        self.reward.append(float(reward))
        self.ranking_term.append(float(info.get(RANKING_KEY, 0.0)))
        self.disc_term.append(float(info.get(DISC_KEY, 0.0)))
        self.env_reward.append(float(info[ENV_REWARD_KEY]))
        self.has_success = self.has_success or "success" in info
        self.success.append(bool(info.get("success", False)))

    def curves(self) -> list[Curve]:
        """The curves of the video: the learned reward (and, for ``rank2reward``, its two terms), the true reward."""
        reward_fn = self.env.reward_fn
        method = reward_fn.method
        curves = [Curve("learned reward", np.array(self.reward))]
        if method == "rank2reward":
            weight = reward_fn.alpha
            curves += [Curve("log p_RF", np.array(self.ranking_term)),
                       Curve(_DISC_LABELS[method].replace("a*", f"{weight:g}*"), weight * np.array(self.disc_term))]
        return [*curves, Curve("true reward", np.array(self.env_reward), panel=1)]

    def to_json(self, timesteps: int) -> dict[str, Any]:
        """
        The values the video draws, per step (``success`` is ``None`` where the env reports none).

        :param timesteps: the run's environment steps at this evaluation
        """
        return {"timesteps": timesteps, "method": self.env.reward_fn.method, "fps": VIDEO_FPS,
                "steps": len(self.reward), "reward": self.reward, "ranking_term": self.ranking_term,
                "disc_term": self.disc_term, "env_reward": self.env_reward,
                "success": self.success if self.has_success else None}

    def write(self, path: Path, timesteps: int, keep_frames: bool = False) -> np.ndarray | None:
        """
        Write the reward video to ``path`` (mp4) and its values to ``path`` with ``.json``, each atomically.

        :param path: the video file
        :param timesteps: the run's environment steps at this evaluation (in the title)
        :param keep_frames: also return the video's frames, ``(T, H, W, 3)`` (for TensorBoard)
        :return: the frames with ``keep_frames``, else ``None``
        """
        if not self.frames:
            raise ValueError("the episode recorded no step")
        frames = np.stack(self.frames)
        success = np.array(self.success) if self.has_success else None
        plot = CurvePlot(self.curves(), len(frames), marked=success,
                         title=f"step {timesteps}" + (", success shaded" if success is not None else ""))
        kept: list[np.ndarray] = []

        def frames_kept() -> Any:
            for frame in reward_video_frames(frames, plot):
                if keep_frames:
                    kept.append(frame.copy())
                yield frame

        write_video_stream(path, frames_kept(), VIDEO_FPS, preset=VIDEO_PRESET)
        write_file_atomically(path.with_suffix(".json"), json.dumps(self.to_json(timesteps)))
        return np.stack(kept) if keep_frames else None


def video_path(folder: Path, timesteps: int) -> Path:
    """
    The reward video of the evaluation at ``timesteps``.

    :param folder: the run's :data:`VIDEO_DIR`
    :param timesteps: the run's environment steps at the evaluation
    """
    return folder / f"step_{timesteps:09d}.mp4"


def can_log_video() -> bool:
    """Whether TensorBoard can take videos: torch's video summary needs ``moviepy.editor`` (moviepy before 2.0)."""
    try:
        return importlib.util.find_spec("moviepy.editor") is not None
    except ImportError:  # no moviepy at all
        return False


def evaluate_policy_success(
    predict: Callable[..., Any], env: Rank2RewardWrapper, n_episodes: int = 10, seed: int = 10_000,
    deterministic: bool = True, recording: EpisodeRecording | None = None, reward_episodes: int | None = None,
) -> dict[str, float]:
    """
    Run ``n_episodes`` episodes and measure them.

    ``success_final`` is the share of episodes whose last step has ``info["success"]``,
    ``success_any`` the share with a success at any step (both NaN if the env reports none); ``true_return`` is
    the return of the environment's own reward, ``learned_return`` that of the learned one and ``ranking_return``
    that of its ranking term ``log p_RF`` alone (0 for methods without one), both over the ``reward_episodes``
    episodes whose learned reward is computed (NaN where none is).

    Example (the learned reward of the first episode only, the others run on the env beneath the wrapper):
        >>> import gymnasium as gym
        >>> from sb3_rank2reward import Ranker
        >>> from sb3_rank2reward.networks import NetworkConfig
        >>> from sb3_rank2reward.spaces import InputSpec
        >>> ranker = Ranker(NetworkConfig(InputSpec((3,), "vector"), hidden_sizes=(8,)))
        >>> env = Rank2RewardWrapper(gym.make("Pendulum-v1"), ranker, method="ranking_only")
        >>> act = lambda obs, deterministic: (np.zeros(1, np.float32), None)
        >>> every = evaluate_policy_success(act, env, n_episodes=3)
        >>> first = evaluate_policy_success(act, env, n_episodes=3, reward_episodes=1)
        >>> first["true_return"] == every["true_return"], first["learned_return"] == every["learned_return"]
        (True, False)

    :param predict: ``f(obs, deterministic) -> action``, e.g. ``model.predict`` (its first output is used)
    :param env: the task env, wrapped so that it computes the learned reward
    :param n_episodes: how many episodes
    :param seed: episode ``i`` starts from ``reset(seed=seed + i)``
    :param deterministic: act deterministically
    :param recording: where the first episode's frames and rewards are recorded, for a reward video (``None``:
        none); it needs the first episode's learned reward
    :param reward_episodes: compute the learned reward (and render its camera frames) in the first this many
        episodes only, and run the others on the env the wrapper wraps, which gives the same observations,
        environment rewards and ``info``: success and true return are those of every episode either way, at a
        fraction of a camera reward's cost (``None``: every episode)
    """
    check_reward_episodes(reward_episodes, video_every=None if recording is None else 1)
    with_reward = n_episodes if reward_episodes is None else min(reward_episodes, n_episodes)
    if with_reward < n_episodes and not isinstance(env, Rank2RewardWrapper):
        # beneath a wrapper around the reward's, the episodes would lose that wrapper (a time limit, a monitor)
        raise TypeError(f"reward_episodes needs the Rank2RewardWrapper itself as the env, not {type(env).__name__}: "
                        "its episodes without the learned reward run on the env it wraps")
    finals, anys, true_returns, learned_returns, ranking_returns = [], [], [], [], []
    discrete = isinstance(env.action_space, spaces.Discrete)
    for i in range(n_episodes):
        # the wrapper returns the env's observations unchanged: beneath it, an episode is the same but unscored
        stepped: gym.Env = env if i < with_reward else env.env
        obs, _ = stepped.reset(seed=seed + i)
        info: dict[str, Any] = {}
        done, true_return, learned_return, ranking_return, success_any = False, 0.0, 0.0, 0.0, False
        while not done:
            action = predict(obs, deterministic=deterministic)[0]
            if discrete:  # predict gives a 0-d array, which a Discrete env may not take as its action
                action = int(action)
            obs, reward, terminated, truncated, info = stepped.step(action)
            if recording is not None and i == 0:
                recording.add(float(reward), info)
            true_return += info[ENV_REWARD_KEY] if i < with_reward else float(reward)
            learned_return += float(reward)
            ranking_return += info.get(RANKING_KEY, 0.0)
            success_any = success_any or bool(info.get("success", False))
            done = terminated or truncated
        finals.append(float(info["success"]) if "success" in info else math.nan)
        anys.append(float(success_any) if "success" in info else math.nan)
        true_returns.append(true_return)
        if i < with_reward:
            learned_returns.append(learned_return)
            ranking_returns.append(ranking_return)
    return {
        "success_final": float(np.mean(finals)),
        "success_any": float(np.mean(anys)),
        "true_return": float(np.mean(true_returns)),
        "true_return_std": float(np.std(true_returns)),
        "learned_return": float(np.mean(learned_returns)) if learned_returns else math.nan,
        "ranking_return": float(np.mean(ranking_returns)) if ranking_returns else math.nan,
        "episodes": n_episodes,
        "reward_episodes": with_reward,
    }


def expert_ranking_returns(reward: LearnedReward, trajectories: list[np.ndarray],
                           episode_steps: int | None = None) -> np.ndarray:
    """
    The ranking return ``sum log p_RF(s')`` of each expert trajectory: the reference for a policy's
    ``ranking_return``. A step's reward is that of its next state, so a trajectory of ``T + 1`` frames has ``T``
    steps and its first frame (the reset state) earns none, as in an episode. With ``episode_steps``, each return
    is over that many steps, as a policy's episode is: a shorter trajectory holds its last frame to the end (the
    expert stays where it finished, as ``record-demos``' ``horizon/`` videos do), a longer one is cut there. A
    policy whose ranking return is well above the expert's is at states the ranker scores higher than the
    expert's own, as a policy that games the ranker is.

    Example:
        >>> from sb3_rank2reward import Ranker
        >>> from sb3_rank2reward.networks import NetworkConfig
        >>> from sb3_rank2reward.spaces import InputSpec
        >>> reward = LearnedReward(Ranker(NetworkConfig(InputSpec((3,), "vector"), hidden_sizes=(8,))), None,
        ...                        method="ranking_only")
        >>> expert = [np.zeros((11, 3), np.float32), np.ones((21, 3), np.float32)]  # 10 and 20 steps
        >>> one = reward.ranking_term(np.ones((1, 3), np.float32))[0]
        >>> returns = expert_ranking_returns(reward, expert)
        >>> bool(np.isclose(returns[1], 20 * one, rtol=1e-5))
        True
        >>> held = expert_ranking_returns(reward, expert, episode_steps=30)  # the last frame held 10 more steps
        >>> bool(np.isclose(held[1], 30 * one, rtol=1e-5))
        True

    :param reward: the learned reward (its ranking term; zeros for methods without one)
    :param trajectories: one array of reward inputs per expert trajectory, shape ``(T + 1, *spec.shape)``
    :param episode_steps: the steps of an episode, or ``None`` for each trajectory's own length
    :return: one return per trajectory of at least 2 frames (one of a single frame has no step)
    """
    returns = []
    for trajectory in trajectories:
        if len(trajectory) < 2:
            continue
        steps = trajectory[1:] if episode_steps is None else trajectory[1:episode_steps + 1]
        terms = reward.ranking_term(steps)
        held = 0 if episode_steps is None else max(0, episode_steps - len(steps))
        returns.append(float(terms.sum()) + held * float(terms[-1]))
    return np.array(returns)


def read_eval_csv(path: str | Path) -> list[dict[str, float]]:
    """The rows of an evaluation CSV written by :class:`SuccessEvalCallback` (empty if there is none)."""
    path = Path(path)
    if not path.is_file():
        return []
    with path.open(newline="") as file:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(file)]


def write_eval_csv(path: str | Path, rows: list[dict[str, float]]) -> None:
    """Write evaluation rows, replacing the file atomically."""
    path = Path(path)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=EVAL_COLUMNS)
    writer.writeheader()
    writer.writerows({k: row.get(k, math.nan) for k in EVAL_COLUMNS} for row in rows)  # older rows lack some
    write_file_atomically(path, buffer.getvalue())


def check_stop_success(value: float | None, name: str = "stop_success") -> None:
    """Refuse a success rate to stop at outside ``(0, 1]`` (``None``: no stop)."""
    if value is not None and not (isinstance(value, int | float) and 0 < value <= 1):
        raise ValueError(f"{name} must be a success rate in (0, 1], not {value!r}")


class SuccessEvalCallback(BaseCallback):
    """
    At the first rollout end after every ``eval_freq`` environment steps, evaluate the policy with
    :func:`evaluate_policy_success`, log ``eval/*`` through the SB3 logger (TensorBoard) and append a row to
    ``csv_path``.

    The evaluation env should compute its learned reward with the discriminator being trained (the same
    :class:`~sb3_rank2reward.reward.LearnedReward`), so that the learned return is that of the current reward.

    :param eval_env: the task env wrapped in :class:`~sb3_rank2reward.wrappers.Rank2RewardWrapper`
    :param eval_freq: environment steps (summed over sub-environments) between evaluations
    :param n_episodes: episodes per evaluation
    :param csv_path: where rows go (rows already there are kept: a resumed run goes on appending)
    :param disc_stats: ``f() -> dict`` with ``acc_expert`` and ``acc_policy`` of D's last update (recorded with
        each evaluation as ``disc_acc_*``), or ``None``
    :param seed: evaluation episodes start from ``reset(seed=seed + i)``, the same at every evaluation
    :param verbose: 1 prints a line per evaluation
    :param expert_ranking_return: the expert's ranking return (:func:`expert_ranking_returns`, mean over its
        trajectories), printed beside the policy's; ``None`` for a reward without a ranking term
    :param stop_success: end training at the first evaluation whose success at any step reaches this (``None``:
        never); :attr:`stopped_at` is then that evaluation's step
    :param video_every: record the first episode of every this many evaluations (counted over the run) and of
        the final one as a reward video (:class:`EpisodeRecording`), into ``video_dir`` and, where moviepy is
        installed, TensorBoard (``eval/video``); ``None``: no videos
    :param video_dir: where the videos go (needed with ``video_every``; videos already there are kept, those of
        dropped rows removed)
    :param reward_episodes: the learned and ranking returns are those of the first this many episodes, the only
        ones whose reward is computed (:func:`evaluate_policy_success`; ``None``: every episode)
    """

    def __init__(
        self,
        eval_env: Rank2RewardWrapper,
        eval_freq: int = 5000,
        n_episodes: int = 10,
        csv_path: str | Path | None = None,
        disc_stats: Callable[[], dict[str, float]] | None = None,
        seed: int = 10_000,
        verbose: int = 0,
        expert_ranking_return: float | None = None,
        stop_success: float | None = None,
        video_every: int | None = None,
        video_dir: str | Path | None = None,
        reward_episodes: int | None = None,
    ) -> None:
        super().__init__(verbose)
        check_reward_episodes(reward_episodes, video_every)
        self.reward_episodes = reward_episodes
        if eval_freq <= 0 or n_episodes <= 0:
            raise ValueError(f"eval_freq and n_episodes must be positive, not {eval_freq} and {n_episodes}")
        check_stop_success(stop_success)
        check_video_every(video_every)
        if video_every is not None and video_dir is None:
            raise ValueError("video_every needs a video_dir to write the videos to")
        self.video_every = video_every
        self.video_dir = None if video_dir is None else Path(video_dir)
        self._tensorboard_video: bool | None = None  # decided at the first video
        self.stop_success = stop_success
        self.stopped_at: int | None = None
        self.eval_env = eval_env
        self.eval_freq = eval_freq
        self.n_episodes = n_episodes
        self.csv_path = None if csv_path is None else Path(csv_path)
        self.disc_stats = disc_stats
        self.seed = seed
        self.expert_ranking_return = expert_ranking_return
        self.rows: list[dict[str, float]] = [] if self.csv_path is None else read_eval_csv(self.csv_path)
        self.last_eval = int(self.rows[-1]["timesteps"]) if self.rows else 0
        self.start = time.perf_counter()

    def keep_rows_until(self, timesteps: int) -> None:
        """Drop rows after ``timesteps`` (a run resumed from an earlier checkpoint evaluates those steps again)."""
        self.rows = [row for row in self.rows if row["timesteps"] <= timesteps]
        self.last_eval = int(self.rows[-1]["timesteps"]) if self.rows else 0
        if self.csv_path is not None:
            write_eval_csv(self.csv_path, self.rows)
        if self.video_dir is not None and self.video_dir.is_dir():  # the videos of the dropped rows go with them
            for path in self.video_dir.glob("step_*.*"):
                step = path.stem.removeprefix("step_")
                if step.isdigit() and int(step) > timesteps and path.suffix in (".mp4", ".json"):
                    path.unlink()

    def _on_step(self) -> bool:
        return self.stopped_at is None  # False ends learn() at this step

    def _on_rollout_end(self) -> None:
        # at a rollout's end, after the discriminator callback (placed first) has updated D: the learned return
        # is that of the reward the next gradient steps train on
        if self.num_timesteps - self.last_eval >= self.eval_freq:
            self.evaluate()

    def records_video(self) -> bool:
        """
        Whether an evaluation now records a reward video: every ``video_every``-th of the run, and the final one
        (at or past the steps ``learn`` was asked for).
        """
        final = self.num_timesteps >= getattr(self.model, "_total_timesteps", 0)
        return self.video_every is not None and (final or (len(self.rows) + 1) % self.video_every == 0)

    def evaluate(self) -> dict[str, Any]:
        """Evaluate now and record the row (and the reward video, when :meth:`records_video`)."""
        recording = EpisodeRecording(self.eval_env) if self.records_video() else None
        result = evaluate_policy_success(self.model.predict, self.eval_env, self.n_episodes, seed=self.seed,
                                         recording=recording, reward_episodes=self.reward_episodes)
        if recording is not None:
            self._write_video(recording)
        previous = self.rows[-1]["wall_seconds"] if self.rows else 0.0
        stats = self.disc_stats() if self.disc_stats is not None else {}
        row = {"timesteps": float(self.num_timesteps), **result,
               **{f"disc_{k}": float(stats.get(k, math.nan)) for k in ("acc_expert", "acc_policy")},
               "wall_seconds": previous + time.perf_counter() - self.start}
        self.start = time.perf_counter()
        self.rows.append(row)
        self.last_eval = self.num_timesteps
        for key in ("success_final", "success_any", "true_return", "learned_return"):
            self.logger.record(f"eval/{key}", row[key])
        if self.csv_path is not None:
            write_eval_csv(self.csv_path, self.rows)
        if self.stop_success is not None and row["success_any"] >= self.stop_success:
            self.stopped_at = self.num_timesteps
        if self.verbose:
            ranking = ("" if self.expert_ranking_return is None else f", ranking return {row['ranking_return']:.1f} "
                       f"(the expert's {self.expert_ranking_return:.1f})")
            print(f"[eval] step {self.num_timesteps}: success final {row['success_final']:.2f} "
                  f"any {row['success_any']:.2f}, true return {row['true_return']:.1f}, "
                  f"learned return {row['learned_return']:.1f}{ranking}", flush=True)
            if self.stopped_at is not None:
                print(f"[eval] success at any step reached {self.stop_success}: training stops here", flush=True)
        return row

    def _write_video(self, recording: EpisodeRecording) -> None:
        assert self.video_dir is not None  # checked in __init__
        if self._tensorboard_video is None:
            self._tensorboard_video = can_log_video()
            if not self._tensorboard_video and self.verbose:
                print(f"note: TensorBoard gets no reward videos (its video summary needs moviepy.editor, of moviepy "
                      f"before 2.0): they are written to {self.video_dir} only", flush=True)
        path = video_path(self.video_dir, self.num_timesteps)
        frames = recording.write(path, self.num_timesteps, keep_frames=self._tensorboard_video)
        if frames is not None:
            import torch
            from stable_baselines3.common.logger import Video

            # half size: TensorBoard's writer encodes it once more, as a GIF; (1, T, C, H, W), as add_video takes it
            video = torch.from_numpy(np.ascontiguousarray(frames[:, ::2, ::2])).permute(0, 3, 1, 2)[None]
            self.logger.record("eval/video", Video(video, VIDEO_FPS), exclude=("stdout", "log", "json", "csv"))
        if self.verbose:
            print(f"[eval] reward video of the first episode: {path}", flush=True)


def check_reward_episodes(value: int | None, video_every: int | None = None, name: str = "reward_episodes") -> None:
    """
    Refuse a number of evaluation episodes to compute the learned reward in below 0, or 0 with reward videos.

    :param value: the episodes (``None``: every one)
    :param video_every: the evaluations between reward videos (``None``: no videos)
    :param name: the setting's name, for the message
    """
    if value is None:
        return
    if isinstance(value, bool) or not (isinstance(value, int) and value >= 0):
        raise ValueError(f"{name} must be at least 0 (episodes whose learned reward is computed), not {value!r}")
    if value == 0 and video_every is not None:
        raise ValueError(f"{name} 0 computes no learned reward, which a reward video shows: give it 1 or more")


def check_video_every(value: int | None, name: str = "video_every") -> None:
    """Refuse a number of evaluations between reward videos below 1 (``None``: no videos)."""
    if value is not None and not (isinstance(value, int) and value >= 1):
        raise ValueError(f"{name} must be at least 1 (a video at every this many evaluations), not {value!r}")


def plot_learning_curve(rows: list[dict[str, float]], title: str = "",
                        expert_ranking_return: float | None = None) -> bytes:
    """
    PNG of success (final step and any step) and true return against environment steps; with
    ``expert_ranking_return``, also the ranking return beside the expert's.

    :param rows: evaluation rows (see :data:`EVAL_COLUMNS`)
    :param title: the figure's title
    :param expert_ranking_return: the expert's ranking return (a line across the third panel), or ``None``
    """
    from matplotlib.figure import Figure  # not pyplot: the global backend (e.g. a notebook's) stays as it is

    steps = [r["timesteps"] for r in rows]
    panels = 2 if expert_ranking_return is None else 3
    fig = Figure(figsize=(4.5 * panels, 3.2))
    axes = fig.subplots(1, panels)
    ax_success, ax_return = axes[0], axes[1]
    ax_success.plot(steps, [r["success_final"] for r in rows], marker="o", label="success at final step")
    ax_success.plot(steps, [r["success_any"] for r in rows], marker=".", linestyle="--", label="success at any step")
    ax_success.set(xlabel="environment steps", ylabel="success rate", ylim=(-0.05, 1.05))
    ax_success.legend(fontsize=8)
    ax_return.plot(steps, [r["true_return"] for r in rows], marker="o", label="true return")
    ax_return.set(xlabel="environment steps", ylabel="true return")
    if expert_ranking_return is not None:
        ax_ranking = axes[2]
        # rows of an eval.csv written before the column existed lack it
        ax_ranking.plot(steps, [r.get("ranking_return", math.nan) for r in rows], marker="o", label="the policy's")
        ax_ranking.axhline(expert_ranking_return, color="gray", linestyle="--", label="the expert's")
        ax_ranking.set(xlabel="environment steps", ylabel="ranking return")
        ax_ranking.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    out = io.BytesIO()
    fig.savefig(out, format="png", dpi=100)
    return out.getvalue()
