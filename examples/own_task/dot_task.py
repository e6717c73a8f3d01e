"""
A custom gymnasium environment for ``sb3-r2r train --env dot_task:DotToTarget-v0``: importing this module registers
``DotToTarget-v0``.

A red dot must reach the green target. The policy observes the dot's position ``(x, y)`` (a ``Box``, so SB3's
``MlpPolicy`` fits); the camera (``render_mode="rgb_array"``) shows the arena in portrait, as the phone clips do;
``info["success"]`` says whether the dot is on the target. The environment's own reward (``-distance``) is only
used to evaluate: the agent trains on the reward learned from the clips.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class DotToTarget(gym.Env):
    """
    A dot in the square ``[-1, 1]^2`` must reach a fixed target within ``max_steps`` steps.

    :param render_mode: ``"rgb_array"`` for camera frames (the learned reward needs them), or ``None``
    :param width: width of a rendered frame, in pixels
    :param height: height of a rendered frame, in pixels (portrait by default, like the clips)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}
    TARGET = np.array([0.5, 0.5])
    SPEED = 0.1  # the largest move per step along each axis
    RADIUS = 0.15  # success: the dot is this close to the target

    def __init__(self, render_mode: str | None = None, width: int = 54, height: int = 96) -> None:
        self.render_mode, self.width, self.height = render_mode, width, height
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.pos = np.zeros(2)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.pos = self.np_random.uniform(-1.0, 1.0, size=2)
        while self.distance() < 0.6:  # start away from the target
            self.pos = self.np_random.uniform(-1.0, 1.0, size=2)
        return self.pos.astype(np.float32), {}

    def distance(self) -> float:
        """Distance from the dot to the target."""
        return float(np.linalg.norm(self.pos - self.TARGET))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.pos = np.clip(self.pos + self.SPEED * np.clip(action, -1.0, 1.0), -1.0, 1.0)
        info = {"success": self.distance() < self.RADIUS}
        return self.pos.astype(np.float32), -self.distance(), False, False, info

    def render(self) -> np.ndarray:
        w, h = self.width, self.height
        image = np.full((h, w, 3), 40, dtype=np.uint8)  # dark grey arena
        tx, ty = self._pixel(self.TARGET)
        ax, ay = int(self.RADIUS * w / 2) + 1, int(self.RADIUS * h / 2) + 1  # the target's half axes, in pixels
        top, left = max(ty - ay, 0), max(tx - ax, 0)
        rows, cols = np.ogrid[top : ty + ay + 1, left : tx + ax + 1]
        disk = ((cols - tx) / (w / 2)) ** 2 + ((rows - ty) / (h / 2)) ** 2 <= self.RADIUS**2
        image[top : ty + ay + 1, left : tx + ax + 1][disk] = (60, 200, 60)  # the green target
        dx, dy = self._pixel(self.pos)
        rx, ry = max(w // 20, 1), max(h // 40, 1)
        image[max(dy - ry, 0) : dy + ry + 1, max(dx - rx, 0) : dx + rx + 1] = (230, 50, 50)  # red dot
        return image

    def _pixel(self, xy: np.ndarray) -> tuple[int, int]:
        """(column, row) of a point; y points up."""
        return round((xy[0] + 1) / 2 * (self.width - 1)), round((1 - xy[1]) / 2 * (self.height - 1))


def expert_action(obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A scripted expert: heads for the target at 60% speed, with noise."""
    direction = np.clip((DotToTarget.TARGET - obs) / DotToTarget.SPEED, -1.0, 1.0)
    return np.clip(0.6 * direction + rng.normal(0.0, 0.2, size=2), -1.0, 1.0).astype(np.float32)


# gymnasium types entry_point as a callable taking only **kwargs, which rejects any class with named parameters
gym.register(id="DotToTarget-v0", entry_point=DotToTarget, max_episode_steps=40)  # type: ignore[arg-type]
