"""
Does a trained policy exploit the ranking term? For runs of `sb3-r2r train` on Meta-World: the final policy and
the scripted expert, 10 deterministic episodes each from the same new start states, in the env the run trained
in (live camera frames through the run's ranker). Per episode: the ranking return (the sum of `log p_RF(s')`),
the true return, success at any step, where the hand ends against the task's object (obs[4:7]: the button,
the drawer handle, the puck), and the distance Meta-World's success test measures (``info["obj_to_target"]``:
fingertips to goal on reach, button or handle to its goal), at the end and at its closest. A policy whose
ranking return is above the expert's while it fails the task has found states the ranker scores higher than the
demonstrations' own: the spurious optimum that `D` is there to remove.

    python studies/metaworld_policy_check/metaworld_policy_check.py RUN [RUN ...]   # writes metaworld_policy_check.json
"""

from __future__ import annotations

import argparse
import gc
import json
import os
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import SAC

from sb3_rank2reward import Ranker
from sb3_rank2reward.experts.metaworld import aimed_expert
from sb3_rank2reward.reward import LearnedReward
from sb3_rank2reward.training.envs import make_task_env, wrap_reward
from sb3_rank2reward.video import Recording
from sb3_rank2reward.wrappers import ENV_REWARD_KEY

START_SEED = 20_000  # start states used by neither training nor the runs' own evaluations
STEPS = (20, 60, 150)  # steps at which the per-step ranking term is reported


def episodes(run: Path, n: int) -> dict[str, dict]:
    """The final policy's and the expert's episodes in the run's own env, from the same start states."""
    config = json.loads((run / "config.json").read_text())
    ranker_dir = Path(config["ranker"])
    recording = Recording.load(ranker_dir)
    env = wrap_reward(make_task_env(config["env"], seed=START_SEED, render=True, recording=recording,
                                    max_episode_steps=150),
                      LearnedReward(Ranker.load(ranker_dir), None, "ranking_only"))
    model = SAC.load(run / "final" / "model.zip", device="cpu")
    expert = aimed_expert(config["env"], env, recording.expert_aim if recording else None)  # the videos' expert
    out = {}
    try:
        for who in ("policy", "expert"):
            rows = []
            for episode in range(n):
                obs, _ = env.reset(seed=START_SEED + episode)
                ranking, true_return, success, done, to_target = [], 0.0, False, False, []
                while not done:
                    action = model.predict(obs, deterministic=True)[0] if who == "policy" else expert.get_action(obs)
                    obs, reward, terminated, truncated, info = env.step(action)
                    ranking.append(float(reward))
                    true_return += float(info[ENV_REWARD_KEY])
                    success = success or bool(info["success"])
                    to_target.append(float(info["obj_to_target"]))  # what Meta-World's success test measures
                    done = terminated or truncated
                rows.append({"ranking_return": sum(ranking), "true_return": true_return, "success_any": success,
                             "log_p_rf_at": {str(s): ranking[s - 1] for s in STEPS if s <= len(ranking)},
                             "hand": obs[:3].tolist(), "object": obs[4:7].tolist(),
                             "hand_object_cm": float(np.linalg.norm(obs[:3] - obs[4:7]) * 100),
                             "to_target_cm_end": to_target[-1] * 100, "to_target_cm_min": min(to_target) * 100})
            out[who] = {"episodes": rows}
    finally:
        env.close()
        del env
        gc.collect()  # an old rendering context collected later would blank the next env's frames
    # the grid names a run's folder METHOD/seedN, METHOD with its variants (rank2reward+alpha0.1)
    return {"run": str(run), "name": run.parent.name, "task": config["env"], "method": config["method"],
            "alpha": config.get("alpha"), "seed": config["seed"], **out}


def summary(result: dict) -> list[str]:
    lines = []
    for who in ("policy", "expert"):
        rows = result[who]["episodes"]
        ranking = np.array([r["ranking_return"] for r in rows])
        at = {s: np.mean([r["log_p_rf_at"][str(s)] for r in rows]) for s in STEPS}
        lines.append(f"| {result['task']} | {result['name']} seed {result['seed']} | {who} | "
                     f"{ranking.mean():.1f} ± {ranking.std():.1f} | "
                     + " / ".join(f"{at[s]:.2f}" for s in STEPS) + " | "
                     f"{np.mean([r['true_return'] for r in rows]):.0f} | "
                     f"{np.mean([r['success_any'] for r in rows]):.1f} | "
                     f"{np.mean([r['hand_object_cm'] for r in rows]):.1f} | "
                     f"{np.mean([r['to_target_cm_end'] for r in rows]):.1f} / "
                     f"{np.mean([r['to_target_cm_min'] for r in rows]):.1f} |")
    return lines


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("runs", nargs="+", type=Path, help="run directories of `sb3-r2r train` (with final/)")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--out", type=Path, default=Path("studies/metaworld_policy_check/metaworld_policy_check.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = [episodes(run, args.episodes) for run in args.runs]
    print("| task | run | who | ranking return | log p_RF at step " + " / ".join(map(str, STEPS))
          + " | true return | success (any step) | hand to object at the end (cm) "
          + "| success distance at the end / closest (cm) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for result in results:
        print("\n".join(summary(result)))
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    tmp.write_text(json.dumps(results, indent=2))
    os.replace(tmp, args.out)
