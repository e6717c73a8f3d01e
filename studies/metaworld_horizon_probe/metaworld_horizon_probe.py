"""
Does D punish the goal itself when the expert's videos end soon after success? The default expert videos end 10
steps after the first success (about 70 of the RL episode's 150 steps on button-press), so a policy that presses
the button and holds it spends most of its episode in states that are rare in the expert's data. For finished
`sb3-r2r train` runs on button-press-v3 with D on the ranker's trunk features, this trains fresh Ds on the run's
final replay buffer (negatives uniform over all of it, the run's own schedule of gradient steps), once with the
run's expert videos and once with videos recorded to the RL horizon, and compares D's logit on the buffer's
states where the button is pressed (Meta-World's success test: button to goal within 0.02 along y) with its
logit on the rest.

    python studies/metaworld_horizon_probe/metaworld_horizon_probe.py RUN [RUN ...] --horizon-expert VIDEOS/train
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "metaworld_disc_probe"))  # the study it builds on

from metaworld_disc_probe import train_fresh  # type: ignore[import-not-found, unused-ignore]

from sb3_rank2reward import Ranker
from sb3_rank2reward.buffers import n_stored
from sb3_rank2reward.data import read_expert, read_ranker_expert
from sb3_rank2reward.discriminator import Discriminator
from sb3_rank2reward.reward import LearnedReward
from sb3_rank2reward.trunk import split_ranker


def pressed(states: np.ndarray) -> np.ndarray:
    """button-press-v3's success test on the 39-d state: the button (obs[4:7]) within 0.02 of the goal along y."""
    return np.abs(states[:, 5] - states[:, 37]) <= 0.02


def probe(run: Path, horizon_expert: Path, seed: int) -> dict:
    config = json.loads((run / "config.json").read_text())
    if config["env"] != "button-press-v3":
        raise SystemExit(f"error: {run}: button-press-v3 runs only, not {config['env']}")
    checkpoint = run / "checkpoint"
    ranker = split_ranker(Ranker.load(config["ranker"]))
    experts = {"run's expert videos": read_ranker_expert(config["ranker"], ranker, config.get("expert"))[0],
               "videos to the RL horizon": read_expert(horizon_expert, ranker)}
    with np.load(checkpoint / "callback" / "callback_arrays.npz") as arrays:
        features = arrays["reward_inputs"][:, 0]
    with open(checkpoint / "replay_buffer.pkl", "rb") as f:  # the run's own file, written by SB3
        buffer = pickle.load(f)
    n = n_stored(buffer)
    states, features = buffer.next_observations[:n, 0], features[:n]
    at_goal = pressed(states)
    meta = json.loads((checkpoint / "callback" / "callback.json").read_text())
    steps = int(meta["n_updates"]) * int(config["disc_gradient_steps"])
    batch = int(config["disc_batch_size"])
    like = Discriminator.load(checkpoint / "disc")
    ranking = LearnedReward(ranker, None, "ranking_only").ranking_term(features)
    out = {"run": str(run), "method": config["method"], "buffer_states": int(n),
           "pressed_share_of_buffer": float(at_goal.mean()),
           "ranking_term": {"pressed": float(ranking[at_goal].mean()), "not_pressed": float(ranking[~at_goal].mean())},
           "discriminators": {}}
    for label, expert in experts.items():
        disc = train_fresh(expert, features, steps, batch, False, seed, like=like)
        logit = LearnedReward(None, disc, "airl").disc_term(features)
        lengths = [len(e) for e in expert]
        row = {"expert_frames": sum(lengths), "mean_video_frames": float(np.mean(lengths)),
               "logit_pressed": float(logit[at_goal].mean()), "logit_not_pressed": float(logit[~at_goal].mean()),
               "policy_acc_pressed": float((logit[at_goal] < 0).mean()),
               "policy_acc_not_pressed": float((logit[~at_goal] < 0).mean())}
        row["pressed_minus_not"] = row["logit_pressed"] - row["logit_not_pressed"]
        out["discriminators"][label] = row
        print(f"{run}: {label}: " + ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}"
                                              for k, v in row.items()), flush=True)
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders of finished `sb3-r2r train` runs")
    parser.add_argument("--horizon-expert", type=Path, required=True,
                        help="expert videos recorded to the RL horizon (record-demos --steps-after-success 150)")
    parser.add_argument("--seed", type=int, default=0, help="seeds the fresh discriminators")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "metaworld_horizon_probe.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = [probe(run, args.horizon_expert, args.seed) for run in args.runs]
    command = "python studies/metaworld_horizon_probe/metaworld_horizon_probe.py " + " ".join(map(str, args.runs)) + \
        f" --horizon-expert {args.horizon_expert}"
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(json.dumps({"command": command, "results": results}, indent=1))
    tmp.replace(args.out)
