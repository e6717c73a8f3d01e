"""
Does D's term point toward the task on the states the policy visits? For finished `sb3-r2r train` runs on
Meta-World with D on the ranker's trunk features: the replay buffer's next states (the 39-d env state) and the
trunk features kept beside it, read from the run's last checkpoint. Discriminators are scored on the buffer's
most recent states, against how far those states are from finishing the task (hand to the task's object, or
object to goal), and on the held-out expert videos:

- ``as trained``: the run's own D at its last checkpoint;
- ``plain`` and ``mixup``: a fresh D trained on the final buffer (negatives uniform over all of it) with
  the run's own schedule of gradient steps (updates x steps per update), with and without mixup;
- ``plain, last N`` (``--windows N ...``): as ``plain``, negatives from the buffer's last N states only (the
  policy as it ends, ``train --disc-policy-window N``);
- ``plain, gradient penalty W`` (``--grad-penalties W ...``): as ``plain``, with the gradient penalty of weight W
  (``train --disc-grad-penalty W``);
- ``positive-unlabeled, prior P`` (``--pu-priors P ...``): as ``plain``, trained as a positive-unlabeled
  classifier with class prior P (``train --disc-pu-prior P``).

A D whose term is flat or unrelated to the task on policy states leaves `rank2reward` with its ranking term
alone, however accurate D is. The ranking term's own correlation is shown beside it.

    python studies/metaworld_disc_probe/metaworld_disc_probe.py RUN [RUN ...] [--windows N ...] [--grad-penalties W ...]
        [--pu-priors P ...] [--only-new]   # adds to studies/metaworld_disc_probe/metaworld_disc_probe.json
"""

from __future__ import annotations

import argparse
import json
import pickle
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from sb3_rank2reward import Ranker
from sb3_rank2reward.buffers import n_stored
from sb3_rank2reward.data import read_expert, read_ranker_expert
from sb3_rank2reward.discriminator import Discriminator, DiscriminatorTrainer, ExpertSampler
from sb3_rank2reward.reward import LearnedReward
from sb3_rank2reward.trunk import split_ranker

RECENT = 10_000  # the buffer's last transitions: the states of the policy as it ends
# how far a state is from done, from Meta-World's 39-d observation: hand obs[0:3], object obs[4:7], goal obs[36:39]
DISTANCES = {
    "reach-v3": ("hand to goal", lambda s: np.linalg.norm(s[:, 0:3] - s[:, 36:39], axis=1)),
    "button-press-v3": ("hand to button", lambda s: np.linalg.norm(s[:, 0:3] - s[:, 4:7], axis=1)),
    "drawer-open-v3": ("hand to handle", lambda s: np.linalg.norm(s[:, 0:3] - s[:, 4:7], axis=1)),
    "push-v3": ("puck to goal", lambda s: np.linalg.norm(s[:, 4:7] - s[:, 36:39], axis=1)),
}


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Rank correlation (ties broken by order: the terms here are continuous)."""
    ranks_a, ranks_b = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ranks_a, ranks_b)[0, 1])


def other_inputs(ranker: Ranker) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
    """What else a D could read, computed from the cached conv map (64x7x7 flattened) of the ranker's trunk."""
    projection = ranker.net.head[0]
    assert isinstance(projection, torch.nn.Linear)  # the split ranker's head starts with the trunk's projection

    @torch.inference_mode()
    def pooled(f: np.ndarray) -> np.ndarray:
        maps = torch.as_tensor(f, dtype=torch.float32).reshape(len(f), 64, 7, 7)
        return torch.nn.functional.max_pool2d(maps, 2).flatten(1).numpy()

    @torch.inference_mode()
    def projected(f: np.ndarray) -> np.ndarray:
        return torch.relu(projection(torch.as_tensor(f, dtype=torch.float32))).numpy()

    return {"pooled conv map (576)": pooled, "projection (256)": projected}


def train_fresh(expert: list[np.ndarray], negatives: np.ndarray, steps: int, batch: int, use_mixup: bool,
                seed: int, like: Discriminator | None = None, grad_penalty: float = 0.0,
                pu_prior: float = 0.0) -> Discriminator:
    """
    A fresh D, ``steps`` gradient steps on expert vs. uniform ``negatives``: of ``like``'s architecture, or a
    vector D standardised by the expert's statistics.
    """
    if like is None:
        disc = Discriminator.from_expert(expert, seed=seed)
    else:
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            disc = Discriminator(like.config)
        disc.input_encoder = like.input_encoder
    trainer = DiscriminatorTrainer(disc, use_mixup=use_mixup, grad_penalty=grad_penalty, pu_prior=pu_prior, seed=seed)
    sampler, rng = ExpertSampler(expert, disc.spec), np.random.default_rng(seed)
    for _ in range(steps):
        trainer.step(sampler.positives(batch, rng), negatives[rng.integers(len(negatives), size=batch)])
    return disc


def probe(run: Path, seed: int, windows: list[int], grad_penalties: list[float], pu_priors: list[float],
          only_new: bool = False) -> dict:
    config = json.loads((run / "config.json").read_text())
    task, checkpoint = config["env"], run / "checkpoint"
    ranker = split_ranker(Ranker.load(config["ranker"]))
    expert, _ = read_ranker_expert(config["ranker"], ranker, config.get("expert"))
    held_out = np.concatenate(read_expert(Path(config.get("expert") or "").parent / "test", ranker)) \
        if config.get("expert") else None
    with np.load(checkpoint / "callback" / "callback_arrays.npz") as arrays:
        features = arrays["reward_inputs"][:, 0]
    with open(checkpoint / "replay_buffer.pkl", "rb") as f:  # the run's own file, written by SB3
        buffer = pickle.load(f)
    n = n_stored(buffer)
    chronological = (np.arange(n) + buffer.pos) % n if buffer.full else np.arange(n)  # a full buffer has wrapped
    states, features = buffer.next_observations[chronological, 0], features[chronological]
    ranking = LearnedReward(ranker, None, "ranking_only").ranking_term(features)  # gail's runs keep no cache of it
    recent = slice(max(0, n - RECENT), n)
    name, distance = DISTANCES[task]
    done_ness = -distance(states[recent])  # higher is closer to done
    done_all = -distance(states)
    meta = json.loads((checkpoint / "callback" / "callback.json").read_text())
    steps = int(meta["n_updates"]) * int(config["disc_gradient_steps"])
    batch = int(config["disc_batch_size"])
    trained = Discriminator.load(checkpoint / "disc")
    # each input once: (expert trajectories, buffer features, held-out expert frames)
    views = {"": (expert, features, held_out)}
    for input_name, transform in other_inputs(ranker).items():
        views[input_name] = ([transform(e) for e in expert], transform(features),
                             None if held_out is None else transform(held_out))
    discs = {"as trained": (trained, views[""])}
    for label, use_mixup in (("plain", False), ("mixup", True)):
        for input_name, view in views.items():
            if only_new and (use_mixup or input_name):  # the plain D stays, as the others' reference
                continue
            like = trained if input_name == "" else None  # the run's own architecture on its own input
            discs[f"{label}, {input_name}" if input_name else label] = (
                train_fresh(view[0], view[1], steps, batch, use_mixup, seed, like=like), view)
    for window in windows:
        discs[f"plain, last {window}"] = (train_fresh(expert, features[-window:], steps, batch, False, seed,
                                                      like=trained), views[""])
    for weight in grad_penalties:
        discs[f"plain, gradient penalty {weight:g}"] = (
            train_fresh(expert, features, steps, batch, False, seed, like=trained, grad_penalty=weight), views[""])
    for prior in pu_priors:
        discs[f"positive-unlabeled, prior {prior:g}"] = (
            train_fresh(expert, features, steps, batch, False, seed, like=trained, pu_prior=prior), views[""])
    out = {"run": str(run), "task": task, "method": config["method"], "alpha": config["alpha"],
           "buffer_states": int(n), "recent_states": int(recent.stop - recent.start), "distance": name,
           "ranking_term": {"mean": float(ranking[recent].mean()),
                            "p5_p95": [float(x) for x in np.percentile(ranking[recent], [5, 95])],
                            "spearman_vs_closeness": spearman(ranking[recent], done_ness),
                            "spearman_vs_closeness_all": spearman(ranking, done_all)},
           "discriminators": {}}
    for label, (disc, (_, view_features, view_held_out)) in discs.items():
        reward = LearnedReward(None, disc, "airl")  # logit D alone; rank correlations hold for gail's D too
        term_all = reward.disc_term(view_features)
        term = term_all[recent]
        row = {"policy_acc": float((term < 0).mean()), "disc_term_mean": float(term.mean()),
               "disc_term_p5_p95": [float(x) for x in np.percentile(term, [5, 95])],
               "spearman_vs_closeness": spearman(term, done_ness),
               "spearman_vs_closeness_all": spearman(term_all, done_all),
               "reward_spearman_vs_closeness": spearman(ranking[recent] + config["alpha"] * term, done_ness)}
        if view_held_out is not None:
            expert_term = reward.disc_term(view_held_out)
            row.update(expert_test_acc=float((expert_term > 0).mean()), expert_test_term_mean=float(expert_term.mean()))
        out["discriminators"][label] = row
        print(f"{run.name} {config['method']} {label}: " + ", ".join(
            f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()), flush=True)
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders of finished `sb3-r2r train` runs")
    parser.add_argument("--seed", type=int, default=0, help="seeds the fresh discriminators")
    parser.add_argument("--windows", nargs="*", type=int, default=[],
                        help="also fresh Ds with negatives from the buffer's last N states, for each N")
    parser.add_argument("--pu-priors", nargs="*", type=float, default=[],
                        help="also fresh Ds trained as positive-unlabeled classifiers with class prior P, for each P")
    parser.add_argument("--only-new", action="store_true",
                        help="of the Ds probed by default, only the run's own and the plain one (the entries of a run "
                             "probed before are kept, the new Ds added to them)")
    parser.add_argument("--out", type=Path, default=Path("studies/metaworld_disc_probe/metaworld_disc_probe.json"))
    parser.add_argument("--grad-penalties", nargs="*", type=float, default=[],
                        help="also fresh Ds trained with a gradient penalty of weight W, for each W")
    args = parser.parse_args()
    torch.set_num_threads(1)
    # the runs probed before stay in the file; a run probed again replaces its entry
    kept = json.loads(args.out.read_text()) if args.out.is_file() else {"commands": [], "results": []}
    commands = kept["commands"]
    windows = f" --windows {' '.join(map(str, args.windows))}" if args.windows else ""
    penalties = f" --grad-penalties {' '.join(f'{w:g}' for w in args.grad_penalties)}" if args.grad_penalties else ""
    priors = f" --pu-priors {' '.join(f'{p:g}' for p in args.pu_priors)}" if args.pu_priors else ""
    commands.append("python studies/metaworld_disc_probe/metaworld_disc_probe.py "
                    + " ".join(str(r) for r in args.runs) + windows
                    + penalties + priors + (" --only-new" if args.only_new else ""))
    results = {entry["run"]: entry for entry in kept["results"]}
    for run in args.runs:
        entry = probe(run, args.seed, args.windows, args.grad_penalties, args.pu_priors, args.only_new)
        if args.only_new and entry["run"] in results:  # the Ds probed before stay; the new ones join them
            results[entry["run"]]["discriminators"].update(entry["discriminators"])
        else:
            results[entry["run"]] = entry
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(json.dumps({"commands": commands, "results": list(results.values())}, indent=1))
    tmp.replace(args.out)
