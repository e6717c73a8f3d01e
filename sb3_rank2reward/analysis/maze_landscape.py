"""
Reward landscapes of the two-wall maze: the ranker, the discriminator and the reward on a grid of positions,
drawn as heat maps with the walls, the goal, expert paths and the states a policy visited.

Figures are built on ``matplotlib.figure.Figure`` directly, without pyplot, so nothing changes matplotlib's global
backend: the same code writes PNG files in scripts (through Agg) and shows images in notebooks.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sb3_rank2reward.discriminator import Discriminator
from sb3_rank2reward.envs.maze import TwoWallMazeEnv
from sb3_rank2reward.ranker import Ranker
from sb3_rank2reward.reward import LearnedReward
from sb3_rank2reward.serialization import write_file_atomically

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from stable_baselines3.common.buffers import ReplayBuffer

# what each landscape key holds, for titles and colour bars
LANDSCAPE_LABELS = {
    "p_rf": "p_RF(s)",
    "disc": "D(s)",
    "reward": "log p_RF(s) + alpha logit D(s)",
}


def position_grid(resolution: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """
    Cell centres of a ``resolution x resolution`` grid over the unit square.

    :param resolution: cells per side
    :return: the centres along one axis, shape ``(resolution,)``, and all positions, shape
        ``(resolution * resolution, 2)`` float32, row ``i`` of the grid at ``y = centres[i]`` (bottom row first)
    """
    if not (resolution >= 2):
        raise ValueError(f"resolution must be at least 2, not {resolution}")
    centres = (np.arange(resolution) + 0.5) / resolution
    xs, ys = np.meshgrid(centres, centres)
    return centres, np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float32)


def evaluate_on_grid(fn: Callable[[np.ndarray], np.ndarray], resolution: int = 48) -> np.ndarray:
    """
    A batched function of positions evaluated on every cell of the grid, in one call.

    :param fn: maps positions ``(n, 2)`` float32 to values ``(n,)``
    :param resolution: cells per side
    :return: values of shape ``(resolution, resolution)``, bottom row first (draw with ``origin="lower"``)
    """
    _, points = position_grid(resolution)
    values = np.asarray(fn(points), dtype=np.float64)
    if values.shape != (len(points),):
        raise ValueError(f"fn returned shape {values.shape} for {len(points)} positions; expected ({len(points)},)")
    return values.reshape(resolution, resolution)


def maze_landscapes(
    ranker: Ranker | None = None,
    disc: Discriminator | None = None,
    alpha: float = 1.0,
    resolution: int = 48,
) -> dict[str, np.ndarray]:
    """
    ``p_RF``, ``D`` and the rank2reward reward on the grid, computed by :class:`LearnedReward` (so clipped as in
    training).

    Example:
        >>> from sb3_rank2reward.networks import NetworkConfig
        >>> from sb3_rank2reward.spaces import InputSpec
        >>> ranker = Ranker(NetworkConfig(InputSpec((2,), "vector"), hidden_sizes=(16,)))  # (fitted, usually)
        >>> maps = maze_landscapes(ranker, Discriminator.like(ranker), alpha=1.0)
        >>> sorted(maps), maps["reward"].shape
        (['disc', 'p_rf', 'reward'], (48, 48))

    :param ranker: the ranker, for ``"p_rf"`` (and ``"reward"``)
    :param disc: the discriminator, for ``"disc"`` (and ``"reward"``)
    :param alpha: weight of the discriminator term in ``"reward"``
    :param resolution: cells per side
    :return: a dict with ``"p_rf"`` (with a ranker), ``"disc"`` (with a discriminator) and ``"reward"`` (with
        both), each of shape ``(resolution, resolution)``
    """
    if not (ranker is not None or disc is not None):
        raise ValueError("give a ranker, a discriminator or both")
    maps: dict[str, np.ndarray] = {}
    if ranker is not None:
        ranking = LearnedReward(ranker, None, method="ranking_only")
        maps["p_rf"] = evaluate_on_grid(lambda s: np.exp(ranking(s, what="grid positions").reward), resolution)
    if disc is not None:
        # the GAIL reward is D itself, clipped like every other use of D
        gail = LearnedReward(None, disc, method="gail")
        maps["disc"] = evaluate_on_grid(lambda s: gail(s, what="grid positions").reward, resolution)
    if ranker is not None and disc is not None:
        full = LearnedReward(ranker, disc, method="rank2reward", alpha=alpha)
        maps["reward"] = evaluate_on_grid(lambda s: full(s, what="grid positions").reward, resolution)
    return maps


def visited_positions(replay_buffer: ReplayBuffer, max_points: int | None = 3000, last: int | None = None, seed: int = 0
                      ) -> np.ndarray:
    """
    Next states stored in an SB3 replay buffer (the states a policy visited), optionally subsampled.

    :param replay_buffer: the learner's ``model.replay_buffer``
    :param max_points: keep at most this many, drawn uniformly without replacement; ``None`` keeps all
    :param last: only the most recent ``last`` transitions (per sub-environment); ``None`` for all
    :param seed: seeds the subsampling
    :return: positions, shape ``(n, 2)``
    """
    size = replay_buffer.buffer_size if replay_buffer.full else replay_buffer.pos
    # slots in order of collection: the oldest sits at ``pos`` once the buffer has wrapped
    order = (np.arange(size) + replay_buffer.pos) % size if replay_buffer.full else np.arange(size)
    if last is not None:
        order = order[-last:]
    states = replay_buffer.next_observations[order].reshape(-1, replay_buffer.next_observations.shape[-1])
    if max_points is not None and len(states) > max_points:
        states = states[np.random.default_rng(seed).choice(len(states), max_points, replace=False)]
    return np.array(states)


@dataclass
class Panel:
    """
    One heat map (or an empty maze) with overlays.

    :param title: the panel's title
    :param values: a grid from :func:`evaluate_on_grid`, or ``None`` for the bare maze
    :param expert_paths: expert trajectories of positions, drawn as lines
    :param visited: positions a policy visited, drawn as dots
    :param cmap: the colour map
    :param vmin: lower end of the colour scale (default: the data's minimum)
    :param vmax: upper end of the colour scale (default: the data's maximum)
    """

    title: str
    values: np.ndarray | None = None
    expert_paths: Sequence[np.ndarray] = field(default_factory=list)
    visited: np.ndarray | None = None
    cmap: str = "viridis"
    vmin: float | None = None
    vmax: float | None = None


def draw_maze(axis: Axes, env: TwoWallMazeEnv, panel: Panel) -> None:
    """
    Draw one panel on a matplotlib axis: heat map, walls, goal, start, expert paths, visited states.

    :param axis: a matplotlib ``Axes``
    :param env: the maze whose walls, start and goal to draw
    :param panel: what to draw
    """
    from matplotlib.patches import Circle, Rectangle

    if panel.values is not None:
        image = axis.imshow(panel.values, origin="lower", extent=(0, 1, 0, 1), cmap=panel.cmap, vmin=panel.vmin,
                            vmax=panel.vmax, interpolation="nearest")
        axis.figure.colorbar(image, ax=axis, fraction=0.046, pad=0.03)
    for wall in env.walls:
        axis.add_patch(Rectangle((wall.x_min, wall.y_min), wall.x_max - wall.x_min, wall.y_max - wall.y_min,
                                 facecolor="0.35", edgecolor="black", linewidth=0.5, zorder=3))
    axis.add_patch(Circle(tuple(env.goal), env.goal_radius, fill=False, edgecolor="limegreen", linewidth=1.5,
                          zorder=4))
    axis.plot(*env.start, marker="o", color="white", markeredgecolor="black", markersize=5, zorder=5)
    line = "white" if panel.values is not None else "tab:blue"  # white shows on heat maps, not on the bare floor
    for path in panel.expert_paths:
        axis.plot(path[:, 0], path[:, 1], color=line, linewidth=0.7, alpha=0.7, zorder=4)
    if panel.visited is not None and len(panel.visited):
        axis.scatter(panel.visited[:, 0], panel.visited[:, 1], s=3, color="red", alpha=0.5, linewidths=0,
                     zorder=4)
    axis.set_xlim(0, 1)
    axis.set_ylim(0, 1)
    axis.set_aspect("equal")
    axis.set_xticks([])
    axis.set_yticks([])
    axis.set_title(panel.title, fontsize=9)


def landscape_figure(panels: Sequence[Panel], env: TwoWallMazeEnv | None = None, ncols: int = 3,
                     panel_size: float = 3.0, title: str = "") -> Figure:
    """
    A figure of maze panels in a grid.

    Example:
        >>> p_rf = np.linspace(0, 1, 48 * 48).reshape(48, 48)  # a map from maze_landscapes
        >>> path = [np.array([[0.1, 0.1], [0.5, 0.5], [0.9, 0.9]])]  # an expert's states
        >>> figure = landscape_figure([Panel("p_RF", p_rf, expert_paths=path)])
        >>> figure_png(figure)[:4]
        b'\x89PNG'

    :param panels: the panels, row by row
    :param env: the maze (the default layout if ``None``)
    :param ncols: panels per row
    :param panel_size: inches per panel
    :param title: the figure's title
    :return: a ``matplotlib.figure.Figure``
    """
    from matplotlib.figure import Figure

    if not (len(panels) > 0):

        raise ValueError("give at least one panel")
    env = TwoWallMazeEnv() if env is None else env
    ncols = min(ncols, len(panels))
    nrows = -(-len(panels) // ncols)
    figure = Figure(figsize=(panel_size * ncols * 1.15, panel_size * nrows + (0.3 if title else 0)), dpi=100)
    axes = figure.subplots(nrows, ncols, squeeze=False)
    for axis, panel in zip(axes.ravel(), panels, strict=False):
        draw_maze(axis, env, panel)
    for axis in axes.ravel()[len(panels):]:
        axis.set_visible(False)
    if title:
        figure.suptitle(title, fontsize=10)
    figure.tight_layout()
    return figure


def figure_png(figure: Figure) -> bytes:
    """The figure as PNG bytes (rendered by Agg)."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return buffer.getvalue()


def save_png(figure: Figure, path: str | Path) -> Path:
    """
    Write the figure as a PNG file, through a temporary name so that no half-written image is left.

    :param figure: a matplotlib figure
    :param path: where to write
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_file_atomically(path, figure_png(figure))
