"""The grid's methods: each variant after a '+' sign, and the options of ``train``, ``record-demos`` and
``fit-ranker`` it stands for."""

from __future__ import annotations

VARIANTS = {  # method+variant -> extra train options
    "frames": ["--disc-input", "frames"],
    "trunk": ["--disc-input", "trunk"],  # the default, named: +goal cells take frames unless +trunk (below)
    "alpha0.1": ["--alpha", "0.1"],
    "alpha0.3": ["--alpha", "0.3"],
    "mixup": ["--disc-mixup"],
    # D's update frequency (default: 20 gradient steps every 2000 env steps, as the authors' code)
    "dfreq500": ["--disc-train-freq", "500"],
    "dfreq5000": ["--disc-train-freq", "5000"],
    # D's negatives from the policy's last 5000 states, not the whole buffer: the paper's d^pi is the policy's now
    "window5000": ["--disc-policy-window", "5000"],
    # logit D floored at -2 (D >= 0.12): the states D calls the policy's are ordered by the ranking term alone
    "floor-2": ["--disc-logit-floor", "-2"],
    # WGAN-GP's gradient penalty on D, weight 10 as DAC's: logit D kept about 1-Lipschitz in the trunk features
    "gp10": ["--disc-grad-penalty", "10"],
    # D as a positive-unlabeled classifier (nnPU), a quarter of the policy's states taken to look like the expert's
    "pu0.25": ["--disc-pu-prior", "0.25"],
    # a tenth: firmer offline than 0.25 (more of the policy's late states called the policy's), nearer a plain D
    "pu0.1": ["--disc-pu-prior", "0.1"],
    # SBX's SAC (JAX), the fastest learner on this CPU: the budget grid's learner
    "sbx": ["--algo", "sbx-sac"],
    "crossq": ["--algo", "sbx-crossq"],
    "tqc": ["--algo", "sbx-tqc"],
    # the learner's gradient steps beside the sub-environment's render and reward, in two processes: a camera
    # reward's step at 1.45x the steps/s of one process (step_cost.json, SBX), on both cores (SB3's holds both
    # locks; SBX's one, two such cells at once making 1.29x the steps of one alone: studies/grid_throughput)
    "overlap": ["--vec-env", "subproc", "--overlap"],
    # the paper's authors' recipe: each reward computed once, at collection, never refreshed; D trained with mixup
    "authors": ["--disc-freshness", "collection", "--disc-mixup"],
    # D's head on the trunk features with a first layer 8x or 16x narrower than train's 256: fresh rewards at a 1M
    # buffer in 1.17 or 0.95 ms a step instead of 6.3 (step_cost.json); does RL learn as well with them?
    "dhead32x256": ["--disc-hidden-sizes", "32", "256"],
    "dhead16x256": ["--disc-hidden-sizes", "16", "256"],
    # the calibration: stop at the first evaluation with success at any step >= 0.8, the task's budget
    "stop0.8": ["--stop-success", "0.8"],
    # the reward rendered from a camera the videos were not filmed from (with +jitter: around corner2): corner4,
    # along corner2's direction from closer, to which a ranker of jittered views transfers offline (VOC 0.91), or
    # corner3, steeper, to which it does not (0.57; camera_transfer.json)
    "corner4": ["--camera", "corner4"],
    "corner3": ["--camera", "corner3"],
}
# variants of the recording: options of both record-demos and train, so videos, ranker and RL env agree; a
# method with one has videos and a ranker of its own
RECORDING_VARIANTS = {
    "topview": ["--camera", "topview"],
    "fixed": ["--fixed-variation", "0"],  # every episode from one task variation: one goal and object position
}
# variants of the expert videos only (record-demos options): own videos and ranker, the RL env unchanged
DEMO_VARIANTS = {
    "noise": ["--action-noise", "0.5"],  # the scripted expert is deterministic: vary the episodes of one variation
    # reach: the expert's fingertips, which success measures, to the goal (Meta-World's expert aims its wrist)
    "fingertips": ["--expert-aim", "fingertips"],
    "demos10": ["--episodes", "12"],  # fewer demos: 12 episodes, 10 of them to train on (default: 40, 32)
    "demos100": ["--episodes", "125"],  # the paper's 100 demos: 125 episodes, 100 of them to train on
    # each episode filmed from a random viewpoint around corner2 (record-demos' default ranges): a ranker of views
    "jitter": ["--camera-jitter"],
}
# variants of D's expert videos only (record-demos options): the default videos' ranker, D's positives recorded anew
EXPERT_VARIANTS = {
    # to the RL horizon: the default videos end 10 steps after success (about 70 of 150 steps on button-press), so
    # the policy's time at the goal after success is a state D never sees in the expert's data
    "horizon": ["--max-steps", "150", "--steps-after-success", "150"],
    # D's expert filmed from the RL camera itself, a few episodes (10: 8 to train on) and not from the ranker's
    # viewpoints: what a user with a few videos from the robot's camera gives D (`train --expert`), while the
    # ranker learns from the others. Offline, such a D calls the expert's held-out corner4 frames the expert's
    # where D of the ranker's viewpoints calls them the policy's (studies/metaworld_disc_camera)
    "d10corner4": ["--camera", "corner4", "--episodes", "10"],
}
# variants of the ranker only (fit-ranker options): the default videos, a ranker of its own
RANKER_VARIANTS = {
    # goal-conditioned: the ranker and D take each frame with the goal, the last frame of its video; in RL, the
    # scripted expert renders each episode's goal (random goals on reach: the goal is not otherwise in the frame)
    "goal": ["--goal", "last-frame"],
    # no weight decay: on jittered views Adam's L2 zeroed the conv weights in 4 of 6 fits (camera_transfer.json)
    "nowd": ["--weight-decay", "0"],
    "long": ["--steps", "6000"],  # 3x the steps (the last --steps counts): many views learn more slowly
}
KNOWN_VARIANTS = {*VARIANTS, *RECORDING_VARIANTS, *DEMO_VARIANTS, *EXPERT_VARIANTS, *RANKER_VARIANTS}
RECORD_DEMOS_OPTIONS = {**RECORDING_VARIANTS, **DEMO_VARIANTS}  # every variant's record-demos options


def cores_needed(method: str) -> int:
    """
    The core locks a cell holds: two for SB3's ``+overlap`` (learner and sub-environment in two processes), else
    one. Two overlapped SBX cells at once make 1.29x the steps of one alone (studies/grid_throughput), so an
    overlapped SBX cell takes one lane's core and shares both with the other lane's cell.
    """
    options = split_method(method)[1]
    algo = options[options.index("--algo") + 1] if "--algo" in options else "sac"
    return 2 if "--overlap" in options and not algo.startswith("sbx-") else 1


def split_method(method: str) -> tuple[str, list[str], tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """
    ``"rank2reward+fixed+alpha0.1"`` -> the base method, its extra train options, its recording variants, its
    variants of D's expert videos and its ranker variants.
    """
    name, *variants = method.split("+")
    extra, recording, expert, ranker = [], [], [], []
    for variant in variants:
        if variant in RANKER_VARIANTS:
            ranker.append(variant)
        elif variant in EXPERT_VARIANTS:
            expert.append(variant)
        elif variant in RECORDING_VARIANTS:
            recording.append(variant)
            extra += RECORDING_VARIANTS[variant]
        elif variant in DEMO_VARIANTS:
            recording.append(variant)
        elif variant in VARIANTS:
            extra += VARIANTS[variant]
        else:
            raise SystemExit(f"error: unknown variant {variant!r} of {method!r} (known: {sorted(KNOWN_VARIANTS)})")
    if "goal" in ranker and "--disc-input" not in extra:
        # the grid's first +goal cells ran when a goal-conditioned ranker was not split: D had a CNN of its own.
        # They keep that meaning; +goal+trunk is D on the trunk features of frame and goal (train's default now)
        extra += VARIANTS["frames"]
    return name, extra, tuple(sorted(recording)), tuple(sorted(expert)), tuple(sorted(ranker))


def unknown_variants(method: str) -> list[str]:
    """The variants of ``method`` this copy of the grid does not know."""
    return [variant for variant in method.split("+")[1:] if variant not in KNOWN_VARIANTS]
