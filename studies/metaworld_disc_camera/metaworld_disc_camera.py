"""
Under a camera the videos were not filmed from, does D tell expert from policy, or one camera from another?
For a finished `sb3-r2r train` run whose reward was rendered from such a camera (the grid's `+corner4` cells):
the expert's videos D was trained on, their held-out test videos, videos of the same scripted expert filmed
from the run's own camera (``--camera-videos``), and the policy's states from the run's last checkpoint (its
replay buffer and the trunk features kept beside it). The camera videos' ``test/`` episodes are scored;
their ``train/`` episodes are one D's expert. Discriminators:

- ``as trained``: the run's own D at its last checkpoint;
- ``plain, INPUT``: a fresh D trained as in the run (expert videos against uniform buffer states, the run's
  own number of gradient steps), on each input a D could read: the trunk's conv map (train's D), that map
  max-pooled 2x2 (576), the ranker's 256-d projection, or the ranker's own term alone (1-d);
- ``plain, D's expert filmed from the run's camera``: as ``plain`` on the conv map, its expert the camera
  videos' ``train/`` episodes instead of the run's videos (what a user with a few videos from the robot's
  camera can give D through ``train --expert``).

Each is scored on the expert's frames from the run's camera: a D that reads behaviour calls them expert; a D that
reads the camera calls them policy. Within the run's camera, the ``AUC`` columns say whether D's term still
orders the expert's frames above the policy's, and the Spearman column whether it orders the policy's own last
states by closeness to the handle (a constant offset of the term does not change what SAC learns; its order does).

    python studies/metaworld_disc_camera/metaworld_disc_camera.py RUN [RUN ...] --camera-videos DIR [--seed 0]
        # writes studies/metaworld_disc_camera/result.json
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from sb3_rank2reward import Ranker
from sb3_rank2reward.buffers import n_stored
from sb3_rank2reward.data import read_expert, read_ranker_expert
from sb3_rank2reward.discriminator import Discriminator
from sb3_rank2reward.reward import LearnedReward
from sb3_rank2reward.trunk import split_ranker

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "metaworld_disc_probe"))
from metaworld_disc_probe import DISTANCES, RECENT, other_inputs, spearman, train_fresh


def auc(positives: np.ndarray, negatives: np.ndarray) -> float:
    """P(a positive scores above a negative), ties counted half: 0.5 when the term cannot tell them apart."""
    ordered = np.sort(negatives)
    below = np.searchsorted(ordered, positives, side="left")
    tied = np.searchsorted(ordered, positives, side="right") - below
    return float((below + 0.5 * tied).sum() / (len(positives) * len(negatives)))


def probe(run: Path, camera_videos: Path, seed: int) -> dict:
    config = json.loads((run / "config.json").read_text())
    task, checkpoint = config["env"], run / "checkpoint"
    ranker = split_ranker(Ranker.load(config["ranker"]))
    expert, _ = read_ranker_expert(config["ranker"], ranker, config["expert"])
    held_out = np.concatenate(read_expert(Path(config["expert"]).parent / "test", ranker))
    camera_expert = read_expert(camera_videos / "train", ranker)
    new_camera = np.concatenate(read_expert(camera_videos / "test", ranker))
    with np.load(checkpoint / "callback" / "callback_arrays.npz") as arrays:
        features = arrays["reward_inputs"][:, 0]
    with open(checkpoint / "replay_buffer.pkl", "rb") as f:  # the run's own file, written by SB3
        buffer = pickle.load(f)
    n = n_stored(buffer)
    chronological = (np.arange(n) + buffer.pos) % n if buffer.full else np.arange(n)
    states, features = buffer.next_observations[chronological, 0], features[chronological]
    recent = slice(max(0, n - RECENT), n)
    name, distance = DISTANCES[task]
    done_ness = -distance(states[recent])  # higher is closer to done
    meta = json.loads((checkpoint / "callback" / "callback.json").read_text())
    steps, batch = int(meta["n_updates"]) * int(config["disc_gradient_steps"]), int(config["disc_batch_size"])

    ranking = LearnedReward(ranker, None, "ranking_only")
    transforms: dict[str, Callable[[np.ndarray], np.ndarray]] = {"conv map (3136, train's D)": lambda f: f,
                                                                  **other_inputs(ranker)}
    transforms["ranking term alone (1)"] = lambda f: ranking.ranking_term(f).astype(np.float32)[:, None]
    views = {label: ([t(e) for e in expert], t(features), t(held_out), t(new_camera))
             for label, t in transforms.items()}

    def row(term_of: Callable[[np.ndarray], np.ndarray], view: tuple) -> dict:
        _, policy, held, camera = view
        policy_term, held_term, camera_term = term_of(policy)[recent], term_of(held), term_of(camera)
        return {"policy_called_policy": float((policy_term < 0).mean()),
                "expert_held_out_called_expert": float((held_term > 0).mean()),
                "expert_new_camera_called_expert": float((camera_term > 0).mean()),
                "term_mean_policy": float(policy_term.mean()), "term_mean_expert_held_out": float(held_term.mean()),
                "term_mean_expert_new_camera": float(camera_term.mean()),
                "auc_expert_new_camera_vs_policy": auc(camera_term, policy_term),
                "auc_expert_held_out_vs_expert_new_camera": auc(held_term, camera_term),
                "spearman_policy_vs_closeness": spearman(policy_term, done_ness)}

    rows: dict[str, dict] = {}
    log_sigmoid = views["ranking term alone (1)"]
    rows["ranking term (the reward's other part)"] = row(lambda x: x[:, 0], log_sigmoid)
    # the ranking term is a log-probability (<= 0): "called expert" makes no sense for it
    for key in ("policy_called_policy", "expert_held_out_called_expert", "expert_new_camera_called_expert"):
        rows["ranking term (the reward's other part)"][key] = None
    trained = Discriminator.load(checkpoint / "disc")
    rows["as trained"] = row(LearnedReward(None, trained, "airl").disc_term, views["conv map (3136, train's D)"])
    for label, view in views.items():
        like = trained if label.startswith("conv map") else None  # the run's own architecture on its own input
        disc = train_fresh(view[0], view[1], steps, batch, False, seed, like=like)
        rows[f"plain, {label}"] = row(LearnedReward(None, disc, "airl").disc_term, view)
    conv_map = views["conv map (3136, train's D)"]
    disc = train_fresh(camera_expert, conv_map[1], steps, batch, False, seed, like=trained)
    rows["plain, conv map, D's expert filmed from the run's camera"] = row(
        LearnedReward(None, disc, "airl").disc_term, conv_map)
    for label, r in rows.items():
        print(f"{label}: " + ", ".join(f"{k} {v:.3f}" for k, v in r.items() if v is not None), flush=True)
    return {"run": str(run), "task": task, "camera": config["camera"], "expert": config["expert"],
            "camera_videos": str(camera_videos), "buffer_states": int(n), "recent_states": RECENT,
            "distance": name, "d_gradient_steps": steps, "expert_new_camera_frames": len(new_camera),
            "expert_held_out_frames": len(held_out), "camera_expert_episodes": len(camera_expert), "rows": rows}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("runs", nargs="+", type=Path,
                        help="run folders of finished `sb3-r2r train` runs with D on the trunk, one camera")
    parser.add_argument("--camera-videos", type=Path, required=True,
                        help="record-demos folder (train/, test/) of the same expert filmed from the runs' camera")
    parser.add_argument("--seed", type=int, default=0, help="seeds the fresh discriminators")
    parser.add_argument("--out", type=Path, default=Path("studies/metaworld_disc_camera/result.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = [probe(run, args.camera_videos, args.seed) for run in args.runs]
    command = " ".join(["python studies/metaworld_disc_camera/metaworld_disc_camera.py", *map(str, args.runs),
                        "--camera-videos", str(args.camera_videos), "--seed", str(args.seed)])
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(json.dumps({"command": command, "results": results}, indent=1))
    tmp.replace(args.out)
