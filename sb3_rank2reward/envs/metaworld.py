"""Meta-World v3 tasks as gymnasium environments: random initial states, the goal visible, fast upright frames."""

from __future__ import annotations

import os
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium.core import ActType, ObsType

DEFAULT_CAMERA = "corner2"
DEFAULT_FRAME_SIZE = 84  # pixels a side: what record-demos and train render unless told
# the episode length of `train` on Meta-World tasks, and so the horizon of record-demos' videos for D: the scripted
# experts succeed 36 to 118 steps in, and Meta-World's own 500 spends the budget on holding the goal
DEFAULT_EPISODE_STEPS = 150


def needs_flip(camera: str) -> bool:
    """Meta-World's corner cameras render upside down and mirrored (both axes flipped)."""
    return camera.startswith("corner")


def is_metaworld_task(name: str) -> bool:
    """Whether ``name`` is a Meta-World v3 task (``"reach-v3"``...), not a gymnasium id."""
    if not name.endswith("-v3") or "/" in name or ":" in name:
        return False
    try:
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS
    except ImportError:
        return False
    return name in ALL_V3_ENVIRONMENTS


class UprightRender(gym.Wrapper[ObsType, ActType, ObsType, ActType]):
    """
    ``render()`` returns frames the right way up (corner cameras flipped on both axes), and checks they are not
    blank. Expert videos are recorded through it and the reward's camera frames during RL come through it, so
    both see the same picture.

    :param env: a Meta-World env with ``render_mode="rgb_array"``
    :param camera: its camera name
    """

    def __init__(self, env: gym.Env[ObsType, ActType], camera: str) -> None:
        super().__init__(env)
        self.camera = camera
        self.flip = needs_flip(camera)

    def render(self) -> np.ndarray:
        frame = cast(np.ndarray, self.env.render())  # render_mode="rgb_array": one frame
        if not frame.any():
            raise RuntimeError("the renderer returned a blank frame: an old rendering env was garbage-collected after "
                               "this one started rendering; close and collect old envs (env.close(); gc.collect()) "
                               "before making new ones")
        return np.ascontiguousarray(frame[::-1, ::-1]) if self.flip else frame


class MetaWorldTask(gym.Wrapper[ObsType, ActType, ObsType, ActType]):
    """
    A Meta-World task whose goal and object positions are drawn afresh at every reset from the env's own seeded
    generator ("random initial states", as in the paper), with the goal visible in the observation.
    ``reset(seed=s)`` reseeds that generator (Meta-World itself ignores the argument), so evaluation episodes
    can start from the same states every time. With ``fixed=True`` every episode starts from the positions of
    the task variation set by ``set_task`` instead.

    :param env: a raw Meta-World v3 env on which ``set_task`` was called once
    :param seed: seeds the positions drawn at each reset
    :param fixed: keep the positions of the variation set by ``set_task`` at every reset
    """

    def __init__(self, env: gym.Env[ObsType, ActType], seed: int, fixed: bool = False) -> None:
        super().__init__(env)
        base: Any = env.unwrapped  # a Meta-World SawyerXYZEnv: its attributes are not on gym.Env
        base._partially_observable = False  # the policy sees the goal (Meta-World's "goal-observable" variant)
        base.__dict__.pop("sawyer_observation_space", None)  # a cached property: recomputed with the goal bounds
        base.observation_space = base.sawyer_observation_space
        self.observation_space = base.observation_space
        base._freeze_rand_vec = fixed
        base.seeded_rand_vec = True
        base.seed(seed)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        if seed is not None:
            base: Any = self.env.unwrapped  # Meta-World's seed(), not on gym.Env
            base.seed(seed)
        return self.env.reset(options=options)


def make_metaworld_env(
    task: str,
    seed: int = 0,
    camera: str = DEFAULT_CAMERA,
    size: int = DEFAULT_FRAME_SIZE,
    max_episode_steps: int | None = None,
    fixed_variation: int | None = None,
) -> gym.Env:
    """
    A single Meta-World v3 task (``"reach-v3"``...): goal and object positions drawn at each reset
    (:class:`MetaWorldTask`), upright ``size`` x ``size`` RGB frames from ``camera`` (:class:`UprightRender`).

    Shadows, multisampling and reflections are turned off before the first render: about 7 ms a frame instead
    of 60-77 ms. Without reflections the frames differ by 0.05 mean absolute pixel value (of 255); the other
    passes (skybox, fog, haze) change the picture and stay on. Expert videos and the reward's camera frames
    both come from here, so both have the same settings. The software renderer gets one thread per process
    (``LP_NUM_THREADS``, unless set), so that parallel workers do not oversubscribe the cores.

    :param task: the task name
    :param seed: seeds the positions drawn at each reset
    :param camera: the camera name
    :param size: frame width and height
    :param max_episode_steps: episode length (default 500, Meta-World's own)
    :param fixed_variation: every episode starts from the one task variation (goal and object positions) that
        this seed draws, whatever ``seed``; ``None``: positions drawn afresh at every reset
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("LP_NUM_THREADS", "1")  # Mesa's llvmpipe; read when the first GL context is made
    import metaworld
    import mujoco
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    if not is_metaworld_task(task):
        raise ValueError(f"{task!r} is not a Meta-World v3 task (e.g. 'reach-v3')")
    if size < 1:
        raise ValueError(f"frame size must be positive, not {size}")
    if fixed_variation is not None and not 0 <= fixed_variation < 2**32:
        raise ValueError(f"fixed_variation (--fixed-variation) must be a seed in [0, 2**32), not {fixed_variation}")
    env = ALL_V3_ENVIRONMENTS[task](render_mode="rgb_array", camera_name=camera, width=size, height=size)
    cameras = [mujoco.mj_id2name(env.model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(env.model.ncam)]
    if camera not in cameras:  # gymnasium's renderer would fall back to its free camera without a word
        env.close()
        raise ValueError(f"{task} has no camera {camera!r}; its cameras: {', '.join(cameras)}")
    variation_seed = seed if fixed_variation is None else fixed_variation
    env.set_task(metaworld.MT1(task, seed=variation_seed).train_tasks[0])  # Meta-World refuses to reset before one
    quality = env.model.vis.quality
    quality.shadowsize = 0
    quality.offsamples = 0
    # the scene exists once the off-screen viewer does; creating it now puts the flag in place before any frame
    viewer = env.mujoco_renderer._get_viewer("rgb_array")
    viewer.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    limit = min(max_episode_steps or env.max_path_length, env.max_path_length)
    return UprightRender(gym.wrappers.TimeLimit(MetaWorldTask(env, seed, fixed_variation is not None), limit), camera)
