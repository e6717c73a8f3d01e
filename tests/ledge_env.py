"""A tiny env that can terminate early, for the termination-bias tests: ``Ledge-v0``."""

import gymnasium as gym
import numpy as np

HORIZON = 30


class Ledge(gym.Env):
    """A walk on a ledge: the position moves by 0.3 * action; stepping past +-1 ends the episode (a fall)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode=None) -> None:
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = 0.0
        return np.array([self.x], np.float32), {}

    def step(self, action):
        self.x += 0.3 * float(np.clip(action[0], -1, 1))
        fell = abs(self.x) > 1
        return np.array([self.x], np.float32), 1.0, fell, False, {"success": not fell}

    def render(self):
        frame = np.zeros((8, 8, 3), np.uint8)
        frame[:, int(np.clip((self.x + 1) / 2 * 7, 0, 7))] = 255
        return frame


gym.register("Ledge-v0", entry_point=Ledge, max_episode_steps=HORIZON)
