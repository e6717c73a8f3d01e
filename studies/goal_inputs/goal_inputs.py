"""
Goal-conditioned reward inputs kept once per episode against once per transition: memory and relabel time.

The runs `sb3-r2r train` builds for a goal-conditioned reach-v3 ranker, D on its trunk features (frame and goal,
3136-d float16 each) and D with a CNN of its own (84x84 frames and goal images). For buffers of the sizes given
(one env, 150-step episodes, each its own goal), random inputs of that shape are kept two ways, side by side in
one process with one torch thread:

- shared: this package's `RewardInputBuffer`, each transition's frame (or features) and the index of its goal,
  each episode's goal kept once, relabelled by `relabel` (which encodes each goal once per chunk of the buffer
  and projects it with its half of D's first layer);
- stacked: frame and goal features stacked per transition, one contiguous array, relabelled in one pass as the
  package did before goals were shared.

Each relabel is timed `--repeats` times, the two ways in turn; the rewards of the two must be equal.

    python studies/goal_inputs/goal_inputs.py --ranker ~/sb3-r2r-runs/rankers/reach-v3-goal-bce \
        --expert ~/sb3-r2r-runs/videos/reach-v3-horizon/train

Writes studies/goal_inputs/goal_inputs.json and prints its table.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3.common.buffers import ReplayBuffer

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))  # step_cost, a suite script

from step_cost import add_run_options, config, synthetic_inputs  # type: ignore[import-not-found, unused-ignore]

from sb3_rank2reward import Ranker
from sb3_rank2reward.buffers import RankingCache, relabel
from sb3_rank2reward.training.run import TrainingRun


def write_result(out: Path, result: dict, table: str) -> None:
    """Write the result file and print its table (a study writes no docs page)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(table)


def measure(args: argparse.Namespace, disc_input: str, sizes: list[int]) -> dict:
    """Bytes kept and relabel seconds of buffers of ``sizes`` transitions, both ways, for D on ``disc_input``."""
    with tempfile.TemporaryDirectory() as out:
        run = TrainingRun(config(args, out, "rank2reward", disc_input))
        reward_fn, spec, ranker = run.reward, run.reward.spec, run.ranker
        assert ranker is not None and spec is not None and spec.goal, "a goal-conditioned ranker"
        dtype = ranker.input_dtype
        obs_space, action_space = run.env.observation_space, run.env.action_space
        run.close()
        del run
        gc.collect()
    rng = np.random.default_rng(0)
    result: dict = {"input": list(spec.shape), "dtype": str(np.dtype(dtype)), "episode_steps": 150, "sizes": {}}
    for n in sizes:
        buffer = ReplayBuffer(n, obs_space, action_space, n_envs=1)
        buffer.pos, buffer.full = 0, True
        shared = synthetic_inputs(buffer, spec, np.dtype(dtype), rng)
        stacked = np.ascontiguousarray(shared.slots(slice(None)))  # (n, 1, 2, *shape)
        ranking = RankingCache(buffer)
        ranking.known[:] = True  # as in RL: the ranker's terms are recorded when each transition is collected
        seconds: dict[str, list[float]] = {"shared": [], "stacked": []}
        for _ in range(args.repeats):
            start = time.perf_counter()
            relabel(buffer, reward_fn, shared, ranking)
            seconds["shared"].append(time.perf_counter() - start)
            from_shared = buffer.rewards.copy()
            start = time.perf_counter()
            terms = reward_fn(stacked.reshape(-1, *spec.input_shape), ranking=ranking.terms.reshape(-1), check=False)
            buffer.rewards[:] = terms.reward.reshape(n, 1)
            seconds["stacked"].append(time.perf_counter() - start)
            np.testing.assert_allclose(buffer.rewards, from_shared, rtol=0, atol=1e-5)
        assert shared.goal_ids is not None  # goal inputs
        kept = {"shared": shared.states.nbytes + shared.goal_ids.nbytes + shared.goals.nbytes,
                "stacked": stacked.nbytes}
        result["sizes"][str(n)] = {"bytes": kept, "relabel_seconds": seconds, "goals": shared.n_goals}
        print(f"{disc_input} {n}: kept {kept['shared'] / 2**20:.0f} vs {kept['stacked'] / 2**20:.0f} MiB, relabel "
              f"{min(seconds['shared']):.2f} vs {min(seconds['stacked']):.2f} s", flush=True)
        del buffer, shared, stacked, ranking
        gc.collect()
    return result


def markdown(result: dict) -> str:
    what = {"trunk": "D on the trunk features (3136-d float16)", "frames": "D with its own CNN (84x84 frames)"}
    steps = next(iter(result["disc_input"].values()))["episode_steps"]
    lines = [f"reach-v3 goal ranker, {steps}-step episodes, one torch thread; relabel: fastest of "
             f"{result['repeats']} (load average {result['load_average_before'][0]:.1f} before, "
             f"{result['load_average_after'][0]:.1f} after, on {os.cpu_count()} cores).", "",
             "| D | transitions | kept: goal once per episode | kept: goal per transition | ratio | "
             "relabel: goal once per episode | relabel: goal per transition | ratio |",
             "|---|---|---|---|---|---|---|---|"]
    for disc_input, measured in result["disc_input"].items():
        for n, row in measured["sizes"].items():
            b, s = row["bytes"], {k: min(v) for k, v in row["relabel_seconds"].items()}
            lines.append(f"| {what[disc_input]} | {int(n):,} | {b['shared'] / 2**20:,.0f} MiB | "
                         f"{b['stacked'] / 2**20:,.0f} MiB | {b['shared'] / b['stacked']:.2f} | {s['shared']:.2f} s | "
                         f"{s['stacked']:.2f} s | {s['shared'] / s['stacked']:.2f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_run_options(parser, "a goal-conditioned ranker (fit-ranker --goal last-frame)", "D's expert videos")
    parser.add_argument("--sizes", type=int, nargs="+", default=[65_000, 300_000], help="for D on trunk features")
    parser.add_argument("--frames-sizes", type=int, nargs="*", default=[65_000],
                        help="for D with its own CNN (--disc-input frames); none to skip")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("studies/goal_inputs/goal_inputs.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    if not Ranker.load(args.ranker).spec.goal:
        raise SystemExit(f"error: {args.ranker} is not goal-conditioned (fit-ranker --goal last-frame)")
    before = os.getloadavg()
    result = {"disc_input": {"trunk": measure(args, "trunk", args.sizes)}, "repeats": args.repeats}
    if args.frames_sizes:
        result["disc_input"]["frames"] = measure(args, "frames", args.frames_sizes)
    result.update(load_average_before=before, load_average_after=os.getloadavg(), torch_threads=1)
    write_result(args.out, result, markdown(result))


if __name__ == "__main__":
    main()
