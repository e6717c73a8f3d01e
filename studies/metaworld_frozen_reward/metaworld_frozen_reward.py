"""
Is the moving discriminator what keeps SAC from the goal? SAC from scratch on a finished run's final reward, frozen.

A grid run's final `D` scores the goal above where its policy stops and rises on the way there
(`metaworld_goal_reward_on_policy.py --expert-after`), yet the policy did not go there while `D` was retrained
every 2000 steps. This script trains a new SAC agent on that run's ranker and final `D`, never updated (so the
reward does not move), with the run's other settings, and evaluates it as the grid does. If it reaches the goal
where the run did not, the moving reward is what held the learner back; if it does not either, the reward itself.

    python studies/metaworld_frozen_reward/metaworld_frozen_reward.py RUN --steps 30000 --out ~/sb3-r2r-runs/frozen/NAME

Writes the new run's folder (eval.csv, result.json, ...) at --out, and a copy of its result and evaluations at
studies/metaworld_frozen_reward/runs/NAME/.
"""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import asdict, replace
from pathlib import Path

import torch

from sb3_rank2reward import Discriminator
from sb3_rank2reward.training.config import TrainConfig
from sb3_rank2reward.training.run import TrainingRun

NEVER = 10**9  # D's learning_starts: no update within any run


def frozen_config(run: Path, disc: Discriminator, out: Path, steps: int) -> TrainConfig:
    """The run's settings, with its final ``disc`` never updated, for ``steps`` steps into ``out``."""
    saved = json.loads((run / "config.json").read_text())
    # a run of an earlier version may have recorded disc_input "trunk" for a D of its own CNN: take the D's own
    disc_input = "frames" if disc.spec.kind == "image" else "trunk"
    return replace(TrainConfig(**saved), out=str(out), steps=steps, disc_learning_starts=NEVER, disc_input=disc_input)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("run", type=Path, help="a finished run of `sb3-r2r train` (its config.json and final/disc)")
    parser.add_argument("--steps", type=int, default=30_000)
    parser.add_argument("--out", type=Path, required=True, help="the new run's folder (resumed if it exists)")
    parser.add_argument("--results", type=Path, default=Path("studies/metaworld_frozen_reward/runs"))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    final_disc = Discriminator.load(args.run / "final" / "disc")
    config = frozen_config(args.run, final_disc, args.out, args.steps)
    run = TrainingRun(config, resume=True)
    try:
        if not run.resuming:  # the run's final D; a resumed run has it from its own checkpoint already
            assert run.reward.disc is not None  # a method with D
            run.reward.disc.load_state_dict(final_disc.state_dict())
        result = run.train()
    finally:
        run.close()
    kept = args.results / args.out.name
    kept.mkdir(parents=True, exist_ok=True)
    shutil.copy(args.out / "eval.csv", kept / "eval.csv")
    tmp = kept / "result.json.tmp"  # a stopped script leaves no half-written result
    tmp.write_text(json.dumps({"frozen_from": str(args.run), "config": asdict(config),
                               **{k: v for k, v in result.items() if k != "config"}}, indent=1))
    tmp.replace(kept / "result.json")
    print(json.dumps({k: v for k, v in result.items() if not isinstance(v, dict)}))


if __name__ == "__main__":
    main()
