"""
The expert's ranking return that `sb3-r2r train` prints as the reference for the policy's, for fitted rankers:
over each ranker's own videos (which end about 10 steps after success, held at their last frame to the episode's
150 steps) and over the same episodes recorded to the horizon (`record-demos`' `horizon/` videos, D's default).
Says how much the reference depends on which videos it is taken from.

    python studies/expert_reference/expert_reference.py ~/sb3-r2r-runs/rankers/button-press-v3-bce \
        --horizon ~/sb3-r2r-runs/videos/button-press-v3-horizon/train   # -> expert_reference.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from sb3_rank2reward.data import read_ranker_expert, recorded_input
from sb3_rank2reward.envs.metaworld import DEFAULT_EPISODE_STEPS
from sb3_rank2reward.ranker import Ranker
from sb3_rank2reward.reward import LearnedReward
from sb3_rank2reward.training.policy_eval import expert_ranking_returns
from sb3_rank2reward.trunk import can_split, split_ranker


def reference(reward: LearnedReward, trajectories: list[np.ndarray], steps: int) -> dict[str, float]:
    returns = expert_ranking_returns(reward, trajectories, steps)
    return {"mean": float(returns.mean()), "std": float(returns.std()), "trajectories": len(returns),
            "median_steps": float(np.median([len(t) - 1 for t in trajectories]))}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("ranker", type=Path, help="a fitted ranker's directory")
    parser.add_argument("--horizon", help="the same episodes recorded to the horizon (record-demos' horizon/train)")
    parser.add_argument("--episode-steps", type=int, default=DEFAULT_EPISODE_STEPS)
    parser.add_argument("--out", type=Path, default=Path("studies/expert_reference/expert_reference.json"))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    ranker = Ranker.load(args.ranker)
    ranker = split_ranker(ranker) if can_split(ranker) else ranker  # as `train` scores frames
    reward = LearnedReward(ranker, None, method="ranking_only")
    # the ranker's own videos, named explicitly: beside them, horizon/ would be preferred (as for D)
    own, own_path = read_ranker_expert(args.ranker, ranker, str(recorded_input(args.ranker)[0]))
    result = {"ranker": str(args.ranker), "episode_steps": args.episode_steps,
              "own_videos": {"path": str(own_path), **reference(reward, own, args.episode_steps)}}
    if args.horizon:
        horizon, horizon_path = read_ranker_expert(args.ranker, ranker, args.horizon)
        result["horizon_videos"] = {"path": str(horizon_path), **reference(reward, horizon, args.episode_steps)}
    results = json.loads(args.out.read_text()) if args.out.is_file() else {}
    results[args.ranker.name] = result
    args.out.write_text(json.dumps(results, indent=2))
    for name in ("own_videos", "horizon_videos"):
        if name in result:
            r = result[name]
            print(f"{args.ranker.name}, {name.replace('_', ' ')} ({r['trajectories']} of {r['median_steps']:.0f} "
                  f"steps, over {args.episode_steps}): {r['mean']:.1f} ± {r['std']:.1f}")


if __name__ == "__main__":
    main()
