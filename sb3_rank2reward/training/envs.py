"""Training and evaluation environments for ``sb3-r2r train``: the task, its camera, and the learned reward."""

from __future__ import annotations

import importlib
import os
import sys
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium.core import ActType, ObsType

from sb3_rank2reward.envs.metaworld import DEFAULT_CAMERA, DEFAULT_FRAME_SIZE, is_metaworld_task, make_metaworld_env
from sb3_rank2reward.experts.metaworld import ExpertGoalFrames
from sb3_rank2reward.reward import LearnedReward
from sb3_rank2reward.reward_input import CameraFrames
from sb3_rank2reward.termination import FixedHorizon
from sb3_rank2reward.training.learners import ON_POLICY_ALGOS
from sb3_rank2reward.video import FramePreprocessing, Recording
from sb3_rank2reward.wrappers import Rank2RewardWrapper


class ResizeRender(gym.Wrapper[ObsType, ActType, ObsType, ActType]):
    """
    ``render()`` returns frames resized to ``size`` x ``size``, as ``sb3-r2r record-demos`` resized them before
    writing the expert videos (the same resize function), so that live frames match recorded ones.

    :param env: an env with ``render_mode="rgb_array"``
    :param size: the recorded frame size
    """

    def __init__(self, env: gym.Env[ObsType, ActType], size: int) -> None:
        super().__init__(env)
        self.resize = FramePreprocessing(size=(size, size))

    def render(self) -> np.ndarray:
        return self.resize(cast(np.ndarray, self.env.render()))  # render_mode="rgb_array": one frame


def import_env_module(env_id: str) -> None:
    """
    Import the module of a ``"module:Id"`` env id (which registers the id), from the Python path or else from
    the current folder, so that ``sb3-r2r train --env my_task:MyTask-v0`` works beside ``my_task.py``.

    :param env_id: a gymnasium id; ids without a module are left alone
    :raises ValueError: the module cannot be found; the message says where it was looked for
    """
    if ":" not in env_id:
        return
    module = env_id.split(":")[0]
    if _imported(module):
        return
    if os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
        if _imported(module):
            return
    raise ValueError(f"{env_id}: no module {module!r} on the Python path or in the current folder ({os.getcwd()}); "
                     f"run from the folder holding {module}.py or add it to PYTHONPATH")


def _imported(module: str) -> bool:
    """Import ``module``; ``False`` if it is not there (a module it imports that is missing raises as it is)."""
    try:
        importlib.import_module(module)
    except ModuleNotFoundError as error:
        if error.name != module.split(".")[0]:
            raise
        return False
    return True


def make_task_env(
    env_id: str,
    seed: int = 0,
    render: bool = False,
    recording: Recording | None = None,
    max_episode_steps: int | None = None,
    **make_kwargs: Any,
) -> gym.Env:
    """
    The task environment: a Meta-World v3 task (upright frames from the recording's camera and size) or any
    registered gymnasium id (``"module:Id"`` ids import their module first).

    :param env_id: a Meta-World task (``"reach-v3"``) or a gymnasium id
    :param seed: seeds Meta-World's task variations (gymnasium envs are seeded at reset)
    :param render: whether frames are rendered (``render_mode="rgb_array"``)
    :param recording: how the expert videos were recorded: camera, frame size and Meta-World task variation
    :param max_episode_steps: episode length (``None``: the environment's default)
    :param make_kwargs: passed to ``gym.make`` (gymnasium ids only)
    """
    camera = recording.camera if recording is not None and recording.camera else DEFAULT_CAMERA
    frame_size = rendered_frame_size(env_id, recording)
    if is_metaworld_task(env_id):
        assert frame_size is not None  # Meta-World renders at a size of its own otherwise
        return make_metaworld_env(env_id, seed=seed, camera=camera, size=frame_size,
                                  fixed_variation=recording.fixed_variation if recording is not None else None,
                                  max_episode_steps=max_episode_steps)
    if recording is not None and recording.fixed_variation is not None:
        raise ValueError(f"{env_id}: a fixed task variation applies to Meta-World tasks only")
    if max_episode_steps is not None:
        make_kwargs["max_episode_steps"] = max_episode_steps
    import_env_module(env_id)
    try:
        env = gym.make(env_id, render_mode="rgb_array" if render else None, **make_kwargs)
    except gym.error.Error as error:  # unknown ids, versions and render modes
        raise ValueError(f"{env_id}: {error}") from error
    if render and frame_size:
        env = ResizeRender(env, frame_size)
    return env


def check_action_space(env_id: str, algo: str) -> None:
    """
    Refuse, before a run is built, an off-policy learner for an env it cannot act in: the off-policy learners
    act in a ``Box`` (continuous actions) only; PPO acts in any space.

    :param env_id: a Meta-World task (always a ``Box``) or a gymnasium id
    :param algo: the ``--algo``
    """
    if algo in ON_POLICY_ALGOS or is_metaworld_task(env_id):
        return
    env = make_task_env(env_id)
    try:
        space = env.action_space
    finally:
        env.close()
    if not isinstance(space, gym.spaces.Box):
        raise ValueError(f"--algo {algo} needs continuous actions (a Box action space), but {env_id} has {space}: "
                         "--algo ppo acts in it (the off-policy learners take Box actions only)")


def rendered_frame_size(env_id: str, recording: Recording | None) -> int | None:
    """
    The width and height, in pixels, of the frames :func:`make_task_env` renders (``None``: the env's own).

    :param env_id: a Meta-World task or a gymnasium id
    :param recording: how the expert videos were recorded (its frame size, if any)
    """
    frame_size = recording.frame_size if recording is not None else None
    return frame_size or (DEFAULT_FRAME_SIZE if is_metaworld_task(env_id) else None)


class ExpertGoalImages:
    """
    A ``goal_fn`` for :class:`~sb3_rank2reward.wrappers.Rank2RewardWrapper` on a Meta-World task: each episode's
    goal is the last frame of the scripted expert's video of its task variation
    (:class:`~sb3_rank2reward.experts.metaworld.ExpertGoalFrames`), preprocessed as the camera's frames are.

    :param frames: the goal frames of the task
    :param camera: the reward's camera input (its preprocessing and encoder)
    """

    def __init__(self, frames: ExpertGoalFrames, camera: CameraFrames) -> None:
        self.frames, self.camera = frames, camera

    def __call__(self, env: gym.Env) -> np.ndarray:
        return self.camera.from_frame(self.frames(env))

    def close(self) -> None:
        """Close the goal frames' shadow env."""
        self.frames.close()


def expert_goal_images(env_id: str, reward: LearnedReward, recording: Recording | None, horizon: int = 0
                       ) -> ExpertGoalImages | None:
    """
    Goal images for a goal-conditioned reward (``None`` for others): Meta-World tasks only, whose scripted expert
    renders the goal of each task variation as the expert videos show it.

    :param env_id: the task
    :param reward: the learned reward
    :param recording: how the expert videos were recorded (camera and frame size)
    :param horizon: the goal is the expert's frame at this step, if later than 10 steps after its first success
        (the end of the discriminator's expert videos of ``record-demos --horizon``)
    :raises ValueError: a goal-conditioned reward on a task that is not a Meta-World one, or read from its
        observation
    """
    spec = reward.spec
    if spec is None or not spec.goal:
        return None
    model = reward.input_model
    if not is_metaworld_task(env_id) or model is None or not reward.reads_camera:
        raise ValueError(f"{env_id}: the ranker is goal-conditioned, so each episode needs a goal image; train makes "
                         "them for Meta-World tasks only (the scripted expert renders each episode's goal). Elsewhere "
                         "pass Rank2RewardWrapper(goal_fn=...) from Python")
    camera = recording.camera if recording is not None and recording.camera else DEFAULT_CAMERA
    size = rendered_frame_size(env_id, recording)
    assert size is not None  # Meta-World tasks render at a size of ours
    aim = recording.expert_aim if recording is not None else None  # the videos' expert
    return ExpertGoalImages(ExpertGoalFrames(env_id, camera=camera, size=size, horizon=horizon, aim=aim),
                            CameraFrames.for_model(model))


def wrap_reward(env: gym.Env, reward: LearnedReward, fixed_horizon: bool = False,
                horizon: int | None = None, goal_fn: ExpertGoalImages | None = None) -> Rank2RewardWrapper:
    """
    Put the learned reward on ``env``: from camera frames (preprocessed as the networks' training frames were)
    for networks fitted on video, from the observation otherwise (:attr:`LearnedReward.reads_camera`).

    :param env: the task environment (rendering, for camera rewards)
    :param reward: the learned reward (or ``method="env"``)
    :param fixed_horizon: episodes last ``horizon`` steps even when the env terminates (see
        :class:`~sb3_rank2reward.termination.FixedHorizon`), so that ending early is not rewarded
    :param horizon: the episode length for ``fixed_horizon`` (default: the env's time limit)
    :param goal_fn: each episode's goal, for goal-conditioned rewards (:func:`expert_goal_images`)
    """
    if fixed_horizon:
        env = FixedHorizon(env, horizon)
    return Rank2RewardWrapper(env, reward=reward, reward_input_fn="camera" if reward.reads_camera else None,
                              goal_fn=goal_fn)
