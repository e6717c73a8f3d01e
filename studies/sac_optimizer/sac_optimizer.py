"""
Cost of one SAC gradient step with torch's Adam implementations, side by side: the default (a loop over the
parameters on the CPU), ``foreach`` and ``fused``. SAC as `train` builds it for Meta-World (39-d state, 4-d
action, 256x256 networks, batch 256), one torch thread, on a buffer of random transitions; the variants run
in turn, twice each, so that a change in the machine's load shows as a spread.

    python studies/sac_optimizer/sac_optimizer.py --out studies/sac_optimizer/sac_optimizer.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC

VARIANTS = {"default": {}, "foreach": {"foreach": True}, "fused": {"fused": True}}


class RandomStates(gym.Env):
    """Meta-World's shapes with random states: the gradient step's cost does not depend on their values."""

    observation_space = gym.spaces.Box(-1, 1, (39,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (4,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        return self.observation_space.sample(), 0.0, False, False, {}


def ms_per_gradient_step(optimizer_kwargs: dict, steps: int) -> float:
    model = SAC("MlpPolicy", RandomStates(), learning_starts=0, batch_size=256, seed=0,
                policy_kwargs={"net_arch": [256, 256], "optimizer_kwargs": optimizer_kwargs})
    model.learn(300)  # fills the buffer and warms up
    start = time.perf_counter()
    model.train(gradient_steps=steps, batch_size=256)
    return (time.perf_counter() - start) / steps * 1e3


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--steps", type=int, default=500, help="gradient steps per measurement")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("studies/sac_optimizer/sac_optimizer.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    times: dict[str, list[float]] = {name: [] for name in VARIANTS}
    for _ in range(args.rounds):
        for name, kwargs in VARIANTS.items():
            times[name].append(ms_per_gradient_step(kwargs, args.steps))
    base = float(np.mean(times["default"]))
    result = {name: {"ms_per_gradient_step": values, "ratio_to_default": float(np.mean(values)) / base}
              for name, values in times.items()}
    for name, values in times.items():
        print(f"{name}: {', '.join(f'{v:.2f}' for v in values)} ms per gradient step "
              f"({result[name]['ratio_to_default']:.2f} of the default)")
    args.out.write_text(json.dumps({"torch": torch.__version__, "threads": 1, "steps": args.steps,
                                    "variants": result}, indent=2))
