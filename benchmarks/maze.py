"""
The paper's two-wall maze (reward analysis): reward landscapes before and after RL, and goal-reaching success.

20 scripted-expert demos -> state ranker -> for each (method, seed): SAC on the learned reward with
Rank2RewardWrapper + DiscriminatorCallback -> share of evaluation episodes that reach the goal. The rank2reward run
of --figure-seed also draws p_RF, D and the reward over the maze, after the first discriminator update ("before
RL": D has seen only the first, near-random states) and at the end ("after RL").

Each finished run is written to the results file at once; running the command again skips the runs it holds.
`--merge` adds the runs of other results files made with the same settings (e.g. more seeds, run in a second
process) to the table.

    python benchmarks/maze.py --methods rank2reward ranking_only gail env --seeds 0 1 2 3 4 --steps 15000
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC

from sb3_rank2reward import Discriminator, DiscriminatorCallback, Rank2RewardWrapper, Ranker, fit_ranker
from sb3_rank2reward.analysis.maze_landscape import (
    Panel,
    landscape_figure,
    maze_landscapes,
    save_png,
    visited_positions,
)
from sb3_rank2reward.envs import MAZE_ID
from sb3_rank2reward.experts import collect_maze_demos

DEMO_SEED = 1_000  # expert demos start from these reset seeds...
EVAL_SEED = 10_000  # ...and evaluation episodes from these, so that they never overlap


def evaluate(model: SAC, n_episodes: int) -> dict:
    """Deterministic episodes from fixed starts: did the point reach the goal, and where did it end."""
    env = gym.make(MAZE_ID)
    reached, final_success, final_distance, final_position = [], [], [], []
    for i in range(n_episodes):
        obs, _ = env.reset(seed=EVAL_SEED + i)
        hit, done = False, False
        while not done:
            obs, _, terminated, truncated, info = env.step(model.predict(obs, deterministic=True)[0])
            hit = hit or bool(info["success"])
            done = terminated or truncated
        reached.append(hit)
        final_success.append(bool(info["success"]))
        final_distance.append(info["distance"])
        final_position.append(obs)
    env.close()
    return {"success_rate": float(np.mean(reached)), "final_success_rate": float(np.mean(final_success)),
            "final_distance": float(np.mean(final_distance)),
            "final_position": np.mean(final_position, axis=0).round(4).tolist()}


def write_results(results: dict, path: Path) -> None:
    """Replace the results file atomically: a crash while writing keeps the runs written before."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(results, indent=2))
    os.replace(tmp, path)


def landscape_panels(maps: dict, alpha: float, paths: list, visited: np.ndarray, when: str,
                     reward_range: tuple[float, float]) -> list[Panel]:
    """The D and reward panels of one moment of training."""
    return [Panel(f"D(s), {when}", maps["disc"], paths, visited, vmin=0, vmax=1),
            Panel(f"reward log p_RF + {alpha:g} logit D, {when}", maps["reward"], paths, visited, "magma",
                  *reward_range)]


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--methods", nargs="+", default=["rank2reward", "ranking_only", "gail", "env"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--steps", type=int, default=6000, help="SAC environment steps per run")
    parser.add_argument("--demos", type=int, default=20)
    parser.add_argument("--ranker-steps", type=int, default=3000)
    parser.add_argument("--alpha", type=float, default=1.0)
    parser.add_argument("--disc-freq", type=int, default=500, help="environment steps between D updates")
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--figure-seed", type=int, default=0, help="the rank2reward run whose landscapes are drawn")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/maze.json"))
    parser.add_argument("--figure", type=Path, default=Path("docs/images/maze_landscape.png"))
    parser.add_argument("--work-dir", type=Path, default=Path("runs/maze"), help="where the ranker is kept")
    parser.add_argument("--merge", nargs="*", type=Path, default=[],
                        help="results files of the same settings whose runs the table includes too")
    args = parser.parse_args()
    torch.set_num_threads(1)  # one core; SAC's small networks gain nothing from more threads here

    # Settings that every run in the results file must share: resuming with other settings would mix results.
    config = {"steps": args.steps, "demos": args.demos, "ranker_steps": args.ranker_steps, "alpha": args.alpha,
              "disc_freq": args.disc_freq, "eval_episodes": args.eval_episodes, "demo_seed": DEMO_SEED,
              "eval_seed": EVAL_SEED, "sac": {"learning_rate": 1e-3, "net_arch": [64, 64]}}
    results: dict[str, Any] = {"config": config, "runs": []}
    if args.out.exists():
        results = json.loads(args.out.read_text())
        if results["config"] != config:
            raise SystemExit(f"{args.out} holds runs made with other settings ({results['config']}); "
                             "delete it or pass --out to start afresh")
    done = {(r["method"], r["seed"]) for r in results["runs"]}
    start = time.perf_counter()

    # 1. Expert demos: full 100-step episodes (the expert waits at the goal), successful ones only, as the paper's.
    demos = collect_maze_demos(args.demos, seed=DEMO_SEED, successful_only=True)
    paths = demos["states"]
    print(f"{len(paths)} demos, {np.mean([len(p) for p in paths]):.1f} states each")

    # 2. The ranker, fitted once and kept, so that a resumed benchmark uses the very same one.
    ranker_dir = args.work_dir / f"ranker-{args.demos}demos-{args.ranker_steps}steps"
    if ranker_dir.exists():
        ranker = Ranker.load(ranker_dir)
    else:
        ranker, metrics = fit_ranker(paths, n_steps=args.ranker_steps, seed=0, progress_bar=False)
        ranker.save(ranker_dir)
        print(f"ranker: VOC {metrics['train_voc_mean']:.3f}, {metrics['train_seconds']:.0f} s")

    # 3. SAC on each learned reward, per seed.
    for method in args.methods:
        for seed in args.seeds:
            if (method, seed) in done:
                continue
            run_start, run_cpu = time.perf_counter(), time.process_time()
            disc = Discriminator.like(ranker, seed=seed)
            env = Rank2RewardWrapper(gym.make(MAZE_ID), ranker, disc, method=method, alpha=args.alpha)
            model = SAC("MlpPolicy", env, learning_rate=1e-3, policy_kwargs=dict(net_arch=[64, 64]), seed=seed)
            assert model.replay_buffer is not None  # SAC makes its buffer on construction
            callback = DiscriminatorCallback(paths, train_freq=args.disc_freq, seed=seed)
            # Two calls to learn() (the second continues the first) stop right after the first D update, where
            # the "before RL" landscape is taken; the runs of every method are split alike.
            model.learn(args.disc_freq, callback=callback)
            drawing = method == "rank2reward" and seed == args.figure_seed
            if drawing:
                before_maps = maze_landscapes(ranker, disc, alpha=args.alpha)
                before_visited = visited_positions(model.replay_buffer)
            model.learn(args.steps - args.disc_freq, callback=callback, reset_num_timesteps=False)
            seconds = time.perf_counter() - run_start
            row = {"method": method, "seed": seed, **evaluate(model, args.eval_episodes),
                   "disc_updates": callback.n_updates, "seconds": seconds,
                   "cpu_seconds": time.process_time() - run_cpu, "steps_per_second": args.steps / seconds}
            if drawing:
                after_maps = maze_landscapes(ranker, disc, alpha=args.alpha)
                after_visited = visited_positions(model.replay_buffer, last=2000)  # the last 20 episodes
                both = np.concatenate([before_maps["reward"], after_maps["reward"]])
                reward_range = (float(both.min()), float(both.max()))  # one colour scale before and after
                before = landscape_panels(before_maps, args.alpha, paths, before_visited, "before RL", reward_range)
                after = landscape_panels(after_maps, args.alpha, paths, after_visited, "after RL", reward_range)
                panels = [Panel("(a) 20 expert demos", expert_paths=paths), *before,
                          Panel("(b) p_RF(s) (fixed)", before_maps["p_rf"], paths, vmin=0, vmax=1), *after]
                title = (f"rank2reward, seed {seed}: D and reward after the first D update ({args.disc_freq} steps) "
                         f"and after {args.steps} steps; red: states the policy visited")
                save_png(landscape_figure(panels, ncols=3, title=title), args.figure)
                row["figure"] = str(args.figure)
            results["runs"].append(row)
            write_results(results, args.out)
            print(json.dumps(row), flush=True)

    # 4. The table: success rate over evaluation episodes, mean ± std over seeds, and per seed.
    results["machine"] = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch threads 1"
    results["summary"] = {}
    runs = list(results["runs"])
    for path in args.merge:
        other = json.loads(path.read_text())
        if other["config"] != config:
            raise SystemExit(f"{path} holds runs made with other settings ({other['config']}); it cannot be merged")
        runs += [r for r in other["runs"] if (r["method"], r["seed"]) not in {(m["method"], m["seed"]) for m in runs}]
    results["summary_includes"] = [str(path) for path in args.merge]
    cpu = sum(r["cpu_seconds"] for r in runs)
    print(f"{time.perf_counter() - start:.0f} s in this call; {args.steps} SAC steps per run; "
          f"{cpu / 60:.1f} CPU minutes over all {len(runs)} runs")
    print("| method | seeds | success rate, mean ± std over seeds | per seed | final distance |")
    print("|---|---|---|---|---|")
    for method in args.methods:
        rows = sorted((r for r in runs if r["method"] == method), key=lambda r: r["seed"])
        rates = np.array([r["success_rate"] for r in rows])
        distance = np.mean([r["final_distance"] for r in rows])
        results["summary"][method] = {"seeds": [r["seed"] for r in rows], "success_mean": float(rates.mean()),
                                      "success_std": float(rates.std()), "per_seed": rates.tolist(),
                                      "final_distance": float(distance)}
        per_seed = ", ".join(f"{rate:.2f}" for rate in rates)
        print(f"| {method} | {len(rows)} | {rates.mean():.2f} ± {rates.std():.2f} | {per_seed} | {distance:.2f} |")
    write_results(results, args.out)
