"""The two-wall maze: walls, start and goal, the scripted expert, rendering, landscapes, and a tiny SAC run."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import SAC

from sb3_rank2reward import Discriminator, DiscriminatorCallback, Rank2RewardWrapper, fit_ranker
from sb3_rank2reward.analysis.maze_landscape import (
    Panel,
    evaluate_on_grid,
    figure_png,
    landscape_figure,
    maze_landscapes,
    position_grid,
    visited_positions,
)
from sb3_rank2reward.envs import GOAL, MAZE_ID, START, TwoWallMazeEnv
from sb3_rank2reward.experts import MazeExpert, collect_maze_demos, run_episode


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    # tiny networks: several threads only add contention on a small shared machine
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def maze_demos() -> dict:
    return collect_maze_demos(8, seed=1000, until_success=True)


@pytest.fixture(scope="module")
def maze_ranker(maze_demos):
    ranker, _ = fit_ranker(maze_demos["states"], n_steps=200, hidden_sizes=(32, 32), progress_bar=False)
    return ranker


def test_make_with_module_prefix_gives_time_limit_and_spaces():
    env = gym.make(f"sb3_rank2reward.envs:{MAZE_ID}")
    assert env.spec.max_episode_steps == 100
    assert env.observation_space == gym.spaces.Box(0.0, 1.0, (2,), np.float32)
    assert env.action_space.shape == (2,)
    env.reset(seed=0)
    steps, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert not terminated, "the maze never terminates an episode; the time limit cuts it"
        steps += 1
    assert steps == 100, f"episode was cut after {steps} steps, not 100"


def test_start_top_left_goal_bottom_right_and_reward_is_negative_distance():
    env = TwoWallMazeEnv(start_noise=0.0)
    obs, info = env.reset(seed=0)
    np.testing.assert_allclose(obs, START, atol=1e-6)
    assert obs[0] < 0.5 < obs[1], "the start must be top-left"
    assert GOAL[0] > 0.5 > GOAL[1], "the goal must be bottom-right"
    assert not info["success"]
    _, reward, _, _, info = env.step(np.zeros(2))
    assert reward == pytest.approx(-np.linalg.norm(np.array(START) - GOAL))
    env.position = np.array(GOAL) + 0.01
    _, reward, _, _, info = env.step(np.zeros(2))
    assert info["success"] and reward == pytest.approx(-np.sqrt(2) * 0.01)


@pytest.mark.parametrize("max_step", [0.05, 0.5, 5.0, 100.0])
def test_walls_block_motion_at_any_step_size(max_step):
    env = TwoWallMazeEnv(max_step=max_step, start_noise=0.0)
    env.reset(seed=0)
    left = env.walls[0]
    # straight right from the start: the left wall spans y = 0.9, so the point must stop at its left face
    obs, *_ = env.step(np.array([1.0, 0.0]))
    assert obs[0] < left.x_min, f"passed through the wall: x = {obs[0]}"
    if max_step >= 0.5:
        assert obs[0] == pytest.approx(left.x_min, abs=1e-5), "a large step should stop at the wall face"
    rng = np.random.default_rng(0)
    for _ in range(300):  # random large moves never end inside a wall or outside the square
        obs, *_ = env.step(rng.uniform(-1, 1, size=2))
        assert not env.in_wall(env.position[None])[0], f"inside a wall at {env.position}"
        assert np.all(obs >= 0) and np.all(obs <= 1)


def test_moves_never_cross_a_wall_between_two_positions():
    env = TwoWallMazeEnv(max_step=10.0)
    rng = np.random.default_rng(1)
    for _ in range(2000):
        position = rng.uniform(0, 1, size=2)
        if env.in_wall(position[None])[0]:
            continue
        new = env.move(position, rng.uniform(-2, 2, size=2))
        assert not env.in_wall(new[None])[0]
        for wall in env.walls:  # the x part of a move at a height the wall spans never jumps over it
            if wall.y_min <= position[1] <= wall.y_max:
                assert (position[0] < wall.x_min) == (new[0] < wall.x_min), (position, new, wall)


def test_opening_lets_the_point_pass():
    env = TwoWallMazeEnv(max_step=0.05, start_noise=0.0)
    env.reset(seed=0)
    env.position = np.array([0.2, 0.2])  # below the left wall: the bottom opening
    for _ in range(10):
        env.step(np.array([1.0, 0.0]))
    assert env.position[0] > env.walls[0].x_max, "the point should pass through the opening under the left wall"


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="goal"):
        TwoWallMazeEnv(goal=(0.33, 0.5))  # inside the left wall
    with pytest.raises(ValueError, match="max_step"):
        TwoWallMazeEnv(max_step=0.0)
    with pytest.raises(ValueError, match="finite"):
        env = TwoWallMazeEnv()
        env.reset(seed=0)
        env.step(np.array([np.nan, 0.0]))


def test_expert_reaches_the_goal_in_most_episodes():
    demos = collect_maze_demos(10, seed=0)
    assert np.mean(demos["successes"]) >= 0.9, demos["successes"]
    assert all(states.shape == (101, 2) and states.dtype == np.float32 for states in demos["states"])
    short = collect_maze_demos(3, seed=0, until_success=True)
    for states in short["states"]:
        assert 10 < len(states) < 101
        assert np.linalg.norm(states[-1] - GOAL) <= TwoWallMazeEnv().goal_radius, "a cut demo must end at the goal"


def test_run_episode_records_states_frames_and_can_stop_at_success():
    env = gym.make(MAZE_ID, render_mode="rgb_array")
    expert = MazeExpert(env.unwrapped, noise=0.0, seed=0)
    full = run_episode(env, expert, seed=3, render=True)
    assert full.states.shape == (101, 2) and full.frames.shape == (101, 64, 64, 3) and full.success
    expert.reset()
    cut = run_episode(env, expert, seed=3, until_success=True)
    n = len(cut.states)
    assert cut.frames is None and 10 < n < 101
    np.testing.assert_array_equal(cut.states, full.states[:n])  # the same start and moves, cut at the success
    assert full.total_reward < cut.total_reward < 0  # negative distances: the full episode sums more of them


def test_render_draws_walls_goal_and_point():
    env = gym.make(MAZE_ID, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 10, "the frame is blank"
    red = (frame[..., 0] > 200) & (frame[..., 1] < 80)
    rows, cols = np.nonzero(red)
    assert len(rows) > 0, "the point is not drawn"
    assert rows.mean() < 20 and cols.mean() < 20, "the point should be drawn top-left at the start"
    env.unwrapped.position = np.array(GOAL)
    moved = env.render()
    assert not np.array_equal(moved, frame), "the frame must follow the point"
    demos = collect_maze_demos(1, seed=0, render=True, max_episode_steps=5)
    assert demos["frames"][0].shape == (6, 64, 64, 3)


def test_landscape_shapes_and_values(maze_ranker):
    centres, points = position_grid(10)
    assert centres.shape == (10,) and points.shape == (100, 2)
    assert points[1, 0] > points[0, 0] and points[10, 1] > points[0, 1], "rows go up in y, columns right in x"
    grid = evaluate_on_grid(lambda s: s[:, 0] - s[:, 1], resolution=10)
    assert grid.shape == (10, 10)
    assert grid[0, -1] > grid[-1, 0], "bottom-right must be the largest x - y"
    with pytest.raises(ValueError, match="shape"):
        evaluate_on_grid(lambda s: s, resolution=4)
    disc = Discriminator.like(maze_ranker, seed=0)
    maps = maze_landscapes(maze_ranker, disc, resolution=12)
    assert set(maps) == {"p_rf", "disc", "reward"}
    for name, values in maps.items():
        assert values.shape == (12, 12) and np.all(np.isfinite(values)), name
    assert np.all((maps["p_rf"] > 0) & (maps["p_rf"] < 1)) and np.all((maps["disc"] > 0) & (maps["disc"] < 1))
    # the ranker saw the expert go from top-left to bottom-right, so the goal corner must rank above the start
    assert maps["p_rf"][1, -2] > maps["p_rf"][-2, 1]
    assert set(maze_landscapes(maze_ranker, resolution=4)) == {"p_rf"}


def test_tiny_rank2reward_sac_run_and_figure(maze_demos, maze_ranker):
    disc = Discriminator.like(maze_ranker, seed=0)
    env = Rank2RewardWrapper(gym.make(MAZE_ID), maze_ranker, disc, method="rank2reward")
    model = SAC("MlpPolicy", env, policy_kwargs=dict(net_arch=[16, 16]), learning_starts=50, batch_size=32, seed=0)
    before = {k: v.clone() for k, v in disc.state_dict().items()}
    callback = DiscriminatorCallback(maze_demos["states"], train_freq=100, gradient_steps=2, batch_size=32)
    model.learn(250, callback=callback)
    assert callback.n_updates == 2
    assert any(not np.allclose(before[k], v) for k, v in disc.state_dict().items()), "D was not trained"
    visited = visited_positions(model.replay_buffer, max_points=100)
    assert visited.shape == (100, 2)
    maps = maze_landscapes(maze_ranker, disc, resolution=8)
    figure = landscape_figure([Panel("demos", expert_paths=maze_demos["states"]),
                               Panel("reward", maps["reward"], visited=visited)])
    png = figure_png(figure)
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
