"""The scripted experts of Meta-World v3 tasks, as recorders of demonstration videos."""

from __future__ import annotations

import gc
import warnings
from collections.abc import Iterator
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_rank2reward.envs.camera import CameraPose, ViewSampler, named_camera_pose, set_camera_pose
from sb3_rank2reward.envs.metaworld import DEFAULT_CAMERA, DEFAULT_FRAME_SIZE, make_metaworld_env

EXPERT_AIMS = ("wrist", "fingertips")  # where the scripted expert of a reach task puts the goal
# tasks whose success is the fingertips (Meta-World's tcp_center) within 5 cm of the goal, whose scripted expert
# moves the wrist (the observation's hand position, 4.5 cm above the fingertips) onto the goal
FINGERTIP_TASKS = ("reach-v3", "reach-wall-v3")


def expert_policy(task: str) -> Any:
    """The scripted expert of a Meta-World task."""
    from metaworld.policies import ENV_POLICY_MAP

    if task not in ENV_POLICY_MAP:
        raise ValueError(f"no scripted expert for {task!r}; tasks with one: {sorted(ENV_POLICY_MAP)}")
    return ENV_POLICY_MAP[task]()  # type: ignore[abstract]  # the map holds concrete subclasses of Policy


class FingertipExpert:
    """
    The scripted expert of a reach task aimed so that its fingertips, not its wrist, end at the goal.

    Meta-World's reach experts move the hand position of the observation (the wrist) onto the goal, while
    success measures the fingertips, 4.5 cm below it: the stock expert ends 4.1 cm from the goal on average (up to
    4.8), just inside the 5 cm success needs, so a policy that imitates its videos to within a centimetre may
    fail. This one shows the same expert the goal shifted by the wrist's offset from the fingertips, read from the
    env at each step.

    :param task: a task of :data:`FINGERTIP_TASKS`
    :param env: the env the expert acts in (any wrappers around a Meta-World task)
    :raises ValueError: another task, whose expert's goal is not where the fingertips go
    """

    def __init__(self, task: str, env: gym.Env) -> None:
        check_expert_aim(task, "fingertips")
        self.policy = expert_policy(task)
        self.base: Any = env.unwrapped  # a SawyerXYZEnv: tcp_center is not on gym.Env

    def get_action(self, obs: np.ndarray) -> np.ndarray:
        """The expert's action, with the goal (the observation's last 3 values) moved by wrist minus fingertips."""
        shifted = np.array(obs, dtype=np.float64)
        shifted[-3:] += shifted[:3] - np.asarray(self.base.tcp_center)
        return self.policy.get_action(shifted)


def check_expert_aim(task: str, aim: str | None) -> None:
    """
    Refuse an aim :func:`aimed_expert` does not know, or ``"fingertips"`` on a task outside :data:`FINGERTIP_TASKS`.

    :param task: the Meta-World task
    :param aim: one of :data:`EXPERT_AIMS`, or ``None`` (``"wrist"``)
    :raises ValueError: naming the aim and the reason
    """
    if aim is not None and aim not in EXPERT_AIMS:
        raise ValueError(f"unknown expert aim {aim!r} (known: {', '.join(EXPERT_AIMS)})")
    if aim == "fingertips" and task not in FINGERTIP_TASKS:
        raise ValueError(f"expert aim 'fingertips': reach tasks only ({', '.join(FINGERTIP_TASKS)}), whose success is "
                         f"the fingertips at the goal, not {task}")


def aimed_expert(task: str, env: gym.Env, aim: str | None = None) -> Any:
    """
    The scripted expert of ``task`` acting in ``env``: Meta-World's own (``aim="wrist"``) or, on reach tasks,
    :class:`FingertipExpert` (``aim="fingertips"``).

    :param task: the Meta-World task
    :param env: the env the expert acts in
    :param aim: one of :data:`EXPERT_AIMS`; ``None`` (a recording's ``expert_aim`` before it existed): ``"wrist"``
    """
    check_expert_aim(task, aim)
    return FingertipExpert(task, env) if aim == "fingertips" else expert_policy(task)


def iter_metaworld_demos(
    task: str,
    n_episodes: int,
    seed: int = 0,
    camera: str = DEFAULT_CAMERA,
    size: int = DEFAULT_FRAME_SIZE,
    max_steps: int = 200,
    steps_after_success: int = 10,
    max_attempts: int | None = None,
    fixed_variation: int | None = None,
    action_noise: float = 0.0,
    horizon: int = 0,
    aim: str = "wrist",
    viewpoints: ViewSampler | None = None,
) -> Iterator[dict]:
    """
    Record successful scripted-expert episodes one at a time, as they are made: frames (correctly oriented) and
    states. Only the episode being recorded is held in memory.

    An episode's video for the ranker ends ``steps_after_success`` steps after the first success (at ``max_steps``
    at the latest); an episode with no success by ``max_steps`` is dropped. With a ``horizon``, a successful
    episode then runs on to that many steps (if it has not yet), for the discriminator's expert videos: states
    such as holding the goal, which an RL episode of that length reaches. The scripted experts are deterministic:
    from one task variation (``fixed_variation``) every episode is the same unless ``action_noise`` varies them.
    The noise of the steps past the ranker's end comes from a generator of its own, so the ranker's frames do not
    depend on ``horizon``.

    :param task: the Meta-World task
    :param n_episodes: successful episodes wanted
    :param seed: seeds the task variations
    :param camera: the camera
    :param size: frame size
    :param max_steps: the most steps an episode may take
    :param steps_after_success: steps recorded after the first success
    :param max_attempts: give up after this many episodes (default ``3 * n_episodes``), with a ``ValueError``
    :param fixed_variation: every episode starts from this seed's one task variation (see
        :func:`~sb3_rank2reward.envs.metaworld.make_metaworld_env`); ``None``: positions drawn at each reset
    :param action_noise: standard deviation of Gaussian noise added to each expert action (actions range over
        [-1, 1]; the sum is clipped to that range), seeded by ``seed``; 0: the expert as scripted
    :param horizon: run each successful episode on to at least this many steps (0: end it with the ranker's video)
    :param aim: ``"wrist"``: Meta-World's expert; ``"fingertips"``: on reach tasks, :class:`FingertipExpert`
    :param viewpoints: film each episode from the viewpoints these draw (``camera`` moved; several at once with
        more than one view) instead of from ``camera`` itself. Only where the episode is filmed from changes:
        its states and actions are those of a recording without them
    :return: yields one dict per episode with ``frames`` ``(T, size, size, 3)`` uint8, ``states`` ``(T, 39)``,
        ``success_step`` and ``ranker_frames``, the length of the ranker's video (``frames[:ranker_frames]``;
        ``T`` itself without a ``horizon``); with ``viewpoints``, also ``views``, the frames of each view
        (``frames`` is the first), and ``poses``, their :class:`~sb3_rank2reward.envs.camera.CameraPose`
    """
    if not np.isfinite(action_noise) or action_noise < 0:
        raise ValueError(f"action_noise must be a finite number >= 0, got {action_noise}")
    if max_steps < 1:  # no episode could succeed: it would try 3 * n_episodes of them first
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    if steps_after_success < 0:
        raise ValueError(f"steps_after_success must be >= 0, got {steps_after_success}")
    if horizon < 0:
        raise ValueError(f"horizon must be >= 0 steps, got {horizon}")
    check_expert_aim(task, aim)  # before an env is made
    rng, rng_past_end = np.random.default_rng(seed), np.random.default_rng([seed, 1])
    env = make_metaworld_env(task, seed=seed, camera=camera, size=size,
                             max_episode_steps=max(max_steps, horizon) + 1, fixed_variation=fixed_variation)
    policy = aimed_expert(task, env, aim)
    assert isinstance(env.action_space, gym.spaces.Box)  # Meta-World's actions: a Box, [-1, 1] per dimension
    low, high = env.action_space.low, env.action_space.high
    base_env: Any = env.unwrapped  # a SawyerXYZEnv: model and data are not on gym.Env
    base_pose = named_camera_pose(base_env.model, base_env.data, camera) if viewpoints is not None else None
    recorded = 0

    try:
        for _ in range(max_attempts or 3 * n_episodes):
            if recorded == n_episodes:
                break
            poses = [] if viewpoints is None or base_pose is None else viewpoints.poses(recorded, base_pose)
            obs, _ = env.reset()
            frames: list[Any] = [_render_views(env, poses)]
            states, success_step, ranker_steps = [obs], None, max_steps
            for step in range(max(max_steps, horizon)):
                action = policy.get_action(obs)
                if action_noise > 0:
                    noise = (rng if step < ranker_steps else rng_past_end).normal(0.0, action_noise, action.shape)
                    action = np.clip(action + noise, low, high)
                obs, _, terminated, truncated, info = env.step(action)
                frames.append(_render_views(env, poses))
                states.append(obs)
                if success_step is None and info["success"]:
                    success_step = step + 1
                    ranker_steps = min(success_step + steps_after_success, max_steps)
                if success_step is None and step + 1 >= max_steps:
                    break
                if success_step is not None and step + 1 >= max(ranker_steps, horizon):
                    break
                if terminated or truncated:
                    break
            if success_step is None:
                continue
            recorded += 1
            views = [np.stack([step[v] for step in frames]) for v in range(len(frames[0]))]
            yield {"frames": views[0], "states": np.stack(states).astype(np.float32),
                   "success_step": success_step, "ranker_frames": min(ranker_steps + 1, len(frames)),
                   **({"views": views, "poses": poses} if poses else {})}
    finally:
        env.close()
        del env
        gc.collect()  # an old rendering context collected later would blank the next env's frames
    if recorded < n_episodes:
        raise ValueError(f"{task}: only {recorded} of {n_episodes} expert episodes succeeded within {max_steps} "
                         f"steps ({max_attempts or 3 * n_episodes} tried); allow more steps (--max-steps) or less "
                         "action noise (--action-noise)")


def _render_views(env: gym.Env, poses: list[CameraPose]) -> list[np.ndarray]:
    """
    The frames of every view, the named camera moved to each pose in turn (its own frame alone without poses);
    the env is not stepped.

    :param env: a Meta-World task env
    :param poses: the viewpoints
    """
    if not poses:
        return [np.asarray(env.render())]
    base: Any = env.unwrapped  # a SawyerXYZEnv: model and data are not on gym.Env
    frames = []
    for pose in poses:
        set_camera_pose(base.model, base.data, pose)
        frames.append(np.asarray(env.render()))
    return frames


def record_metaworld_demos(task: str, n_episodes: int, **kwargs: Any) -> list[dict]:
    """
    The episodes of :func:`iter_metaworld_demos`, as a list (all of them in memory).

    :param task: the Meta-World task
    :param n_episodes: successful episodes wanted
    :param kwargs: see :func:`iter_metaworld_demos`
    """
    return list(iter_metaworld_demos(task, n_episodes, **kwargs))


class ExpertGoalFrames:
    """
    The goal image of each episode of a Meta-World task env, for goal-conditioned rewards: the last frame of the
    scripted expert's video of the episode's own task variation, recorded as :func:`iter_metaworld_demos`
    records one (without action noise).

    A second ("shadow") env takes the task env's variation (goal and object positions, Meta-World's
    ``_last_rand_vec``), starts where the task env starts, and the expert drives it. Only the last frame is
    rendered: about 1 ms per expert step on reach-v3.

    Example:
        >>> env = make_metaworld_env("reach-v3", seed=0)
        >>> goals = ExpertGoalFrames("reach-v3")
        >>> obs, _ = env.reset()
        >>> goals(env).shape
        (84, 84, 3)

    :param task: the Meta-World task
    :param camera: the camera (the task env's)
    :param size: frame size in pixels (the task env's)
    :param max_steps: the most steps the expert takes before its first success counts as failed
    :param steps_after_success: the steps the video runs on after the first success
    :param horizon: run on to at least this many steps (0: end with the ranker's video); the discriminator's
        expert videos of ``record-demos --horizon`` end there
    :param aim: the expert of the videos (see :func:`aimed_expert`): ``"fingertips"`` for videos of
        ``record-demos --expert-aim fingertips`` (a recording's ``expert_aim``)
    """

    def __init__(self, task: str, camera: str = DEFAULT_CAMERA, size: int = DEFAULT_FRAME_SIZE,
                 max_steps: int = 200, steps_after_success: int = 10, horizon: int = 0,
                 aim: str | None = None) -> None:
        if steps_after_success < 0 or horizon < 0 or max_steps < 1:
            raise ValueError(f"steps_after_success ({steps_after_success}) and horizon ({horizon}) must be >= 0 and "
                             f"max_steps ({max_steps}) >= 1")
        self.task, self.max_steps, self.horizon = task, max_steps, horizon
        self.steps_after_success = steps_after_success
        check_expert_aim(task, aim)  # before the shadow env is made
        self.shadow = make_metaworld_env(task, camera=camera, size=size,
                                         max_episode_steps=max(max_steps, horizon) + 1)
        self.policy = aimed_expert(task, self.shadow, aim)
        shadow_base: Any = self.shadow.unwrapped  # a SawyerXYZEnv: its attributes are not on gym.Env
        shadow_base._freeze_rand_vec = True  # reset() keeps the variation copied in
        self.shadow_base = shadow_base
        self.last_success_step: int | None = None  # of the last goal made (None: the expert did not succeed)
        self.failures = 0  # goals made from an expert that did not succeed

    def __call__(self, env: gym.Env) -> np.ndarray:
        """
        The goal frame of the episode ``env`` has just started (call it after ``env.reset()``). Where the expert
        does not succeed within ``max_steps`` from this variation, its frame there is the goal, with a warning
        (the first time), and :attr:`failures` counts it: a run goes on rather than stop at one such episode.

        :param env: the task env, a Meta-World task (any wrappers around it)
        """
        base: Any = env.unwrapped
        if not hasattr(base, "_last_rand_vec"):
            raise ValueError(f"{type(base).__name__} is not a Meta-World env: no task variation to copy")
        self.shadow_base._last_rand_vec = np.array(base._last_rand_vec)
        obs, _ = self.shadow.reset()
        success_step, end = None, self.max_steps
        for step in range(max(self.max_steps, self.horizon)):
            obs, _, terminated, truncated, info = self.shadow.step(self.policy.get_action(obs))
            if success_step is None and info["success"]:
                success_step = step + 1
                end = max(min(success_step + self.steps_after_success, self.max_steps), self.horizon)
            if success_step is None and step + 1 >= self.max_steps:
                break
            if (success_step is not None and step + 1 >= end) or terminated or truncated:
                break
        if success_step is None:
            if not self.failures:
                warnings.warn(f"{self.task}: the scripted expert did not succeed within {self.max_steps} steps from "
                              "this episode's task variation; its frame there is the episode's goal image (counted "
                              "in ExpertGoalFrames.failures, warned once)", RuntimeWarning, stacklevel=2)
            self.failures += 1
        self.last_success_step = success_step
        return np.asarray(self.shadow.render())

    def close(self) -> None:
        """Close the shadow env and collect it (an old rendering context collected later blanks new frames)."""
        self.shadow.close()
        gc.collect()
