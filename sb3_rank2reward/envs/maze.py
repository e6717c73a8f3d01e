"""``TwoWallMazeEnv``: the paper's continuous 2-D two-wall maze, where the state is the point's position."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

# Float margin kept between the point and a wall face, so that a blocked point is strictly outside the wall.
CONTACT_MARGIN = 1e-6


@dataclass(frozen=True)
class Wall:
    """
    An axis-aligned rectangle the point cannot enter, ``[x_min, x_max] x [y_min, y_max]``.

    :param x_min: left edge
    :param x_max: right edge
    :param y_min: bottom edge
    :param y_max: top edge
    """

    x_min: float
    x_max: float
    y_min: float
    y_max: float

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Whether each point of ``points`` (shape ``(..., 2)``) lies inside the wall (edges included)."""
        x, y = points[..., 0], points[..., 1]
        return (x >= self.x_min) & (x <= self.x_max) & (y >= self.y_min) & (y <= self.y_max)


# The unit square with two vertical walls: the left one hangs from the top (opening at the bottom), the right one
# stands on the floor (opening at the top), so the only way from the top-left to the bottom-right is an S.
DEFAULT_WALLS = (Wall(0.31, 0.36, 0.4, 1.0), Wall(0.64, 0.69, 0.0, 0.6))
START = (0.1, 0.9)
GOAL = (0.9, 0.1)


def _sweep(start: float, stop: float, lo: float, hi: float) -> float:
    """Where a 1-D move from ``start`` to ``stop`` ends if the interval ``[lo, hi]`` blocks it."""
    if start < lo <= stop:
        return lo - CONTACT_MARGIN
    if start > hi >= stop:
        return hi + CONTACT_MARGIN
    return stop


class TwoWallMazeEnv(gym.Env):
    """
    A point in the unit square moves around two walls from the top-left corner to a goal at the bottom-right.

    - observation: the position ``(x, y)``, ``Box(0, 1, (2,), float32)``, ``y`` pointing up;
    - action: a velocity ``Box(-1, 1, (2,))``, scaled by ``max_step`` (the largest move per axis and step);
    - walls: a move is split into its x part, then its y part, and each part stops at the first wall face (or
      the border) it would cross, so the point slides along walls and never passes through one, however
      large the step;
    - reward: ``-||position - goal||``, the negative Euclidean distance to the goal (the ``env`` oracle of the
      benchmarks). It ignores the walls, so greedy descent runs into the first wall: a deceptive dense reward;
    - ``info["success"]``: the point is within ``goal_radius`` of the goal; episodes do not end there, they
      are cut by the time limit (``max_episode_steps=100`` when made through gymnasium).

    Registered on import of :mod:`sb3_rank2reward.envs` as ``sb3_rank2reward/TwoWallMaze-v0``; gymnasium can
    import the package itself when the id names it before a colon.

    Example:
        >>> import gymnasium as gym
        >>> env = gym.make("sb3_rank2reward.envs:sb3_rank2reward/TwoWallMaze-v0", render_mode="rgb_array")
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, env.render().shape
        ((2,), (64, 64, 3))

    :param max_step: the largest move along each axis in one step
    :param start: the start position
    :param goal: the goal position
    :param goal_radius: how close to the goal counts as success
    :param start_noise: the start is drawn uniformly within this distance per axis of ``start``
    :param walls: the walls (the defaults reproduce the paper's layout)
    :param render_mode: ``None`` or ``"rgb_array"``
    :param image_size: side in pixels of rendered frames
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        max_step: float = 0.1,
        start: tuple[float, float] = START,
        goal: tuple[float, float] = GOAL,
        goal_radius: float = 0.15,
        start_noise: float = 0.02,
        walls: tuple[Wall, ...] = DEFAULT_WALLS,
        render_mode: str | None = None,
        image_size: int = 64,
    ) -> None:
        if not (max_step > 0):
            raise ValueError(f"max_step must be positive, not {max_step}")
        if not (goal_radius > 0):
            raise ValueError(f"goal_radius must be positive, not {goal_radius}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', not {render_mode!r}")
        if not (image_size >= 8):
            raise ValueError(f"image_size must be at least 8 pixels, not {image_size}")
        self.max_step = float(max_step)
        self.start = np.array(start, dtype=np.float64)
        self.goal = np.array(goal, dtype=np.float64)
        self.goal_radius = float(goal_radius)
        self.start_noise = float(start_noise)
        self.walls = tuple(walls)
        for name, point in (("start", self.start), ("goal", self.goal)):
            if not (np.all(point >= 0) and np.all(point <= 1)) or self.in_wall(point[None])[0]:
                raise ValueError(f"{name} {tuple(point)} must lie in the unit square and outside every wall")
        self.render_mode = render_mode
        self.image_size = int(image_size)
        self.observation_space = spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.position = self.start.copy()
        self._background: np.ndarray | None = None

    def in_wall(self, points: np.ndarray) -> np.ndarray:
        """Whether each point of ``points`` (shape ``(..., 2)``) lies inside a wall."""
        points = np.asarray(points)
        inside = np.zeros(points.shape[:-1], dtype=bool)
        for wall in self.walls:
            inside |= wall.contains(points)
        return inside

    def move(self, position: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """
        Where the point ends when it tries to move by ``delta`` from ``position`` (x first, then y).

        :param position: the current position, outside every wall
        :param delta: the attempted displacement
        """
        x, y = float(position[0]), float(position[1])
        new_x = min(max(x + float(delta[0]), 0.0), 1.0)
        for wall in self.walls:  # the x move only meets walls whose y span holds the point
            if wall.y_min <= y <= wall.y_max:
                new_x = _sweep(x, new_x, wall.x_min, wall.x_max)
        new_y = min(max(y + float(delta[1]), 0.0), 1.0)
        for wall in self.walls:
            if wall.x_min <= new_x <= wall.x_max:
                new_y = _sweep(y, new_y, wall.y_min, wall.y_max)
        return np.array([new_x, new_y])

    def distance_to_goal(self) -> float:
        """Euclidean distance from the point to the goal."""
        return float(np.linalg.norm(self.position - self.goal))

    def _obs(self) -> np.ndarray:
        return self.position.astype(np.float32)

    def _info(self) -> dict[str, Any]:
        distance = self.distance_to_goal()
        return {"success": distance <= self.goal_radius, "distance": distance}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        noise = self.np_random.uniform(-self.start_noise, self.start_noise, size=2)
        self.position = np.clip(self.start + noise, 0.0, 1.0)
        if self.in_wall(self.position[None])[0]:
            self.position = self.start.copy()
        return self._obs(), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64).reshape(2)
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite, got {action}")
        self.position = self.move(self.position, np.clip(action, -1.0, 1.0) * self.max_step)
        info = self._info()
        return self._obs(), -info["distance"], False, False, info

    def render(self) -> np.ndarray | None:
        """An ``(image_size, image_size, 3)`` uint8 frame: white floor, grey walls, green goal, red point."""
        if self.render_mode != "rgb_array":
            return None
        if self._background is None:
            self._background = self._draw_background()
        frame = self._background.copy()
        centres = self._pixel_centres()
        dot = np.linalg.norm(centres - self.position, axis=-1) <= max(0.03, 1.5 / self.image_size)
        frame[dot] = (220, 30, 30)
        return frame

    def _pixel_centres(self) -> np.ndarray:
        # row 0 is the top of the image, where y = 1
        coords = (np.arange(self.image_size) + 0.5) / self.image_size
        xs, ys = np.meshgrid(coords, coords[::-1])
        return np.stack([xs, ys], axis=-1)

    def _draw_background(self) -> np.ndarray:
        centres = self._pixel_centres()
        frame = np.full((self.image_size, self.image_size, 3), 255, dtype=np.uint8)
        frame[np.linalg.norm(centres - self.goal, axis=-1) <= self.goal_radius] = (60, 180, 75)
        frame[self.in_wall(centres)] = (90, 90, 90)
        return frame
