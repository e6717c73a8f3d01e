"""
How close the scripted expert of Meta-World's reach tasks brings its fingertips to the goal, the two aims side by
side: Meta-World's own (the wrist onto the goal) and `record-demos --expert-aim fingertips`.

Success on reach is the fingertips (`info["obj_to_target"]`, from Meta-World's tcp_center) within 5 cm of the goal.
For each task, aim and action noise (0, and the grid's `+noise` std 0.5), 10 episodes of 150 steps from random
task variations: the closest and the final distance, and the share of steps after step 75 (where the expert has
arrived) within 5 cm, which is what D's expert videos to the horizon show as expert states.

    python studies/reach_expert_aim/reach_expert_aim.py   # about a minute; writes reach_expert_aim.json
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

from sb3_rank2reward.envs.metaworld import make_metaworld_env
from sb3_rank2reward.experts.metaworld import EXPERT_AIMS, FINGERTIP_TASKS, aimed_expert

SUCCESS_RADIUS = 0.05  # m, Meta-World's reach success
ARRIVED = 75  # steps: the expert arrives in 30-90 (first success at 31-86 steps)


def write_result(out: Path, result: dict, table: str) -> None:
    """Write the result file and print its table (a study writes no docs page)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(table)


def measure(task: str, aim: str, noise: float, episodes: int, steps: int, seed: int) -> dict:
    """Fingertip-to-goal distances of the scripted expert's episodes (metres)."""
    env = make_metaworld_env(task, seed=seed, size=32, max_episode_steps=steps + 1)
    expert, rng = aimed_expert(task, env, aim), np.random.default_rng(seed)
    closest, final, held = [], [], []
    try:
        for _ in range(episodes):
            obs, _ = env.reset()
            distances = []
            for _ in range(steps):
                action = expert.get_action(obs)
                if noise:  # as record-demos --action-noise adds it
                    action = np.clip(action + rng.normal(0.0, noise, action.shape), -1.0, 1.0)
                obs, _, _, _, info = env.step(action)
                distances.append(info["obj_to_target"])
            closest.append(min(distances))
            final.append(distances[-1])
            held.append(float(np.mean(np.array(distances[ARRIVED:]) < SUCCESS_RADIUS)))
    finally:
        env.close()
    return {"task": task, "aim": aim, "action_noise": noise, "episodes": episodes,
            "closest_mean": float(np.mean(closest)), "final_mean": float(np.mean(final)),
            "final_max": float(np.max(final)), "within_5cm_after_arrival": float(np.mean(held))}


def table(rows: list[dict]) -> str:
    lines = ["| task | expert aims its | action noise | closest (mean) | final (mean / max) | steps within 5 cm "
             f"after step {ARRIVED} |", "|---|---|---|---|---|---|"]
    for row in rows:
        lines.append(f"| {row['task']} | {row['aim']} | {row['action_noise']:g} | {100 * row['closest_mean']:.1f} cm | "
                     f"{100 * row['final_mean']:.1f} / {100 * row['final_max']:.1f} cm | "
                     f"{100 * row['within_5cm_after_arrival']:.0f}% |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--steps", type=int, default=150, help="the grid's RL episode length")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("studies/reach_expert_aim/reach_expert_aim.json"))
    args = parser.parse_args()
    warnings.filterwarnings("ignore", module="gymnasium")  # Meta-World's observation-space warnings
    rows = [measure(task, aim, noise, args.episodes, args.steps, args.seed)
            for task in FINGERTIP_TASKS for aim in EXPERT_AIMS for noise in (0.0, 0.5)]
    write_result(args.out, {"success_radius_m": SUCCESS_RADIUS, "arrived_step": ARRIVED, "rows": rows},
                 table(rows))


if __name__ == "__main__":
    main()
