"""
What a camera-reward SAC step costs, side by side with a plain one, and where the time goes.

One process, one torch thread, reach-v3 (84x84 corner2 frames, 150-step episodes), SAC from state:

1. throughput of `sb3-r2r train` (no evaluation, no checkpoint) for
   - `env`: the environment's own reward, no rendering (the baseline);
   - `rank2reward`, `--disc-input trunk`: the ranker split at its conv trunk, D an MLP on cached fp16 features;
   - `rank2reward`, `--disc-input frames`: D with a CNN of its own on stored frames;
   and the ratio of each camera-reward run's steps/s to the baseline's;
2. the per-step breakdown: render, reward, SAC gradient step, D update (per update and per step at k = 2000);
3. relabelling: seconds per full relabel of a buffer of 10k, 100k, 300k and 1M transitions (trunk features) and
   of 10k and 100k (frames; the CNN is too slow for more); for the trunk, also what scoring each batch as it is
   drawn costs per env step instead (`ScoredReplayBuffer`, one interval between updates of D), with train's D
   and with each `--narrow-disc` head (default 32x256 and 16x256);
4. the trunk run again with `--vec-env subproc --overlap`: one sub-environment process renders and scores the
   next frame while this process takes SAC's gradient step (two cores for one run);
5. the same with SBX's SAC (`--algo sbx-sac`, JAX on one thread): the env's reward, the trunk run, and the
   trunk run overlapped, each against the SB3 baseline of the same run;
6. optionally (`--concurrent 2`), two trunk runs at once, one per core: steps/s per core.

    python benchmarks/step_cost.py --ranker ~/sb3-r2r-runs/rankers/reach-v3-bce \
        --expert ~/sb3-r2r-runs/videos/reach-v3/train

Writes benchmarks/results/step_cost.json and prints a markdown table.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")
os.environ.setdefault("NPROC", "1")  # JAX's thread pool (SBX rows): one thread, as torch's

import mujoco
import numpy as np
import torch
from docs_block import write_docs_block, write_result
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_rank2reward import DiscriminatorCallback, Rank2RewardWrapper
from sb3_rank2reward.buffers import RankingCache, RewardInputBuffer, ScoredReplayBuffer, relabel, score_slots
from sb3_rank2reward.envs.metaworld import UprightRender
from sb3_rank2reward.reward import LearnedReward
from sb3_rank2reward.reward_input import CameraFrames
from sb3_rank2reward.spaces import InputSpec
from sb3_rank2reward.training import TrainConfig
from sb3_rank2reward.training.run import TrainingRun

TASK = "reach-v3"
BATCH = 256  # SAC's batch: the transitions scored per gradient step at sample time
# how often each part of a step is timed, and the steps that fill the buffer before the breakdown's SAC and D
# updates; --smoke (a CI run of every part, tests/test_benchmarks.py) makes them small
REPEATS = {"part": 200, "sac": 100, "disc": 3, "interval": TrainConfig.disc_train_freq, "fill": 1500}
SMOKE_CONFIG: dict[str, Any] = {}  # --smoke: small batches for the runs' learner and D
STEP_COST_HEADING = "## Cost of a camera-reward step"
MARK_START, MARK_END = "<!-- step-cost:start -->", "<!-- step-cost:end -->"


def add_run_options(parser: argparse.ArgumentParser, ranker_help: str, expert_help: str) -> None:
    """The options of the runs measured (:func:`config`): ranker, D's expert videos, steps, random steps."""
    parser.add_argument("--ranker", type=Path, required=True, help=ranker_help)
    parser.add_argument("--expert", type=Path, required=True, help=expert_help)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--learning-starts", type=int, default=500)


def config(args: argparse.Namespace, out: str, method: str, disc_input: str = "trunk", overlap: bool = False,
           algo: str = "sac", disc_hidden_sizes: list[int] | None = None) -> TrainConfig:
    return TrainConfig(env=TASK, out=out, ranker=None if method == "env" else str(args.ranker),
                       expert=None if method == "env" else str(args.expert), method=method, disc_input=disc_input,
                       algo=algo, steps=args.steps, seed=0, eval_freq=10**9, checkpoint_freq=10**9,
                       learning_starts=args.learning_starts, verbose=0, disc_hidden_sizes=disc_hidden_sizes,
                       vec_env="subproc" if overlap else "dummy", overlap=overlap, **SMOKE_CONFIG)


class LearningStartTimer(BaseCallback):
    """Notes the time at which the run's random steps end and SAC's gradient steps begin."""

    def __init__(self, learning_starts: int) -> None:
        super().__init__()
        self.learning_starts = learning_starts
        self.time: float | None = None

    def _on_step(self) -> bool:
        if self.num_timesteps == self.learning_starts:
            self.time = time.perf_counter()
        return True


def throughput(args: argparse.Namespace, method: str, disc_input: str = "trunk", overlap: bool = False,
               algo: str = "sac") -> dict[str, float]:
    """
    Environment steps per second of a whole `train` run after its setup, and of its steps after the random ones.

    The second is what a long run pays per step: the grid's 65k-step cells take 1000 random steps, this run
    ``--learning-starts`` of ``--steps``, and a random step of `env` costs no rendering and no gradient step.
    """
    with tempfile.TemporaryDirectory() as out:
        run = TrainingRun(config(args, out, method, disc_input, overlap, algo))
        try:
            timer = LearningStartTimer(args.learning_starts)
            disc_callback = run._disc_callback()
            start = time.perf_counter()
            run.model.learn(args.steps, callback=[timer] if disc_callback is None else [disc_callback, timer])
            end = time.perf_counter()
        finally:
            run.close()
            del run
            gc.collect()
    assert timer.time is not None  # learn() took more than learning_starts steps
    learning_steps = args.steps - args.learning_starts
    return {"steps": args.steps, "seconds": end - start, "steps_per_second": args.steps / (end - start),
            "learning_steps": learning_steps, "learning_seconds": end - timer.time,
            "learning_steps_per_second": learning_steps / (end - timer.time)}


def timed(fn: Callable[[], object], repeats: int) -> float:
    """Mean seconds of one call."""
    fn()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats


def breakdown(args: argparse.Namespace, disc_input: str) -> dict[str, float]:
    """Milliseconds per step of each part, measured on the objects `train` builds."""
    with tempfile.TemporaryDirectory() as out:
        run = TrainingRun(config(args, out, "rank2reward", disc_input))
        try:
            assert isinstance(run.env, DummyVecEnv)  # the default vec_env="dummy"
            env = run.env.envs[0]
            assert isinstance(env, Monitor) and isinstance(env.env, Rank2RewardWrapper)
            inner: Any = env.unwrapped  # a Meta-World SawyerXYZEnv: its attributes are not on gym.Env
            env.reset(seed=0)
            assert run.ranker is not None  # rank2reward loads the ranker
            camera = CameraFrames.for_model(run.ranker)
            reward_fn = run.reward
            task_env = env.env.env  # Monitor -> Rank2RewardWrapper -> the task env
            assert isinstance(task_env, UprightRender)  # a Meta-World task's env, without fixed_horizon
            render_ms = 1e3 * timed(task_env.render, REPEATS["part"])
            flags = inner.mujoco_renderer._get_viewer("rgb_array").scn.flags
            frame_without = task_env.render()
            flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 1  # what the frame costs with MuJoCo's reflection pass
            render_reflection_ms = 1e3 * timed(task_env.render, REPEATS["part"])
            reflection_change = float(np.abs(task_env.render().astype(np.float32) - frame_without).mean())
            flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            frame = task_env.render()
            reward_input = camera(task_env, None)

            def reward_of_frame() -> None:  # what the wrapper does with a rendered frame
                x = camera.preprocessing(frame)
                reward_fn((x if camera.encoder is None else camera.encoder(x[None])[0])[None])

            reward_ms = 1e3 * timed(reward_of_frame, REPEATS["part"])
            env_step_ms = 1e3 * timed(lambda: inner.step(inner.action_space.sample()), REPEATS["part"])
            model = run.model
            assert isinstance(model, SAC)  # train's default learner
            disc_callback = run._disc_callback()
            assert disc_callback is not None  # rank2reward trains D
            model.learn(REPEATS["fill"], callback=disc_callback)  # fills the buffer past learning_starts, one D update
            sac_ms = 1e3 * timed(lambda: model.train(gradient_steps=1, batch_size=model.batch_size), REPEATS["sac"])
            update_s = timed(lambda: _train_disc_only(disc_callback), REPEATS["disc"])
        finally:
            run.close()
            del run
            gc.collect()
    return {"render_ms": render_ms, "render_with_reflection_ms": render_reflection_ms,
            "reflection_mean_abs_pixel_change": reflection_change, "reward_ms": reward_ms,
            "env_step_ms": env_step_ms, "sac_update_ms": sac_ms,
            "disc_update_s": update_s, "disc_update_ms_per_step_at_k2000": 1e3 * update_s / 2000,
            "reward_input_bytes": int(np.asarray(reward_input).nbytes)}


def _train_disc_only(callback: DiscriminatorCallback) -> None:
    """D's gradient steps of one update, without the relabel (timed separately)."""
    assert callback.trainer is not None and callback.expert is not None  # learn() has set D's trainer up
    for _ in range(callback.gradient_steps):
        callback.trainer.step(callback.expert.positives(callback.batch_size, callback.rng),
                              callback._sample_policy_states())


def synthetic_inputs(buffer: ReplayBuffer, spec: InputSpec, dtype: np.dtype, rng: np.random.Generator,
                     episode_steps: int = 150) -> RewardInputBuffer:
    """Random reward inputs of the real shape in every slot of ``buffer`` (one env); a goal per episode."""
    side = RewardInputBuffer(buffer, spec, dtype=dtype)
    n = buffer.buffer_size
    rows = max(1, min(n, 10_000, 2**30 // (8 * int(np.prod(spec.shape)))))  # at most 1 GiB of float64
    chunk = rng.random((rows, *spec.shape)) * (255 if spec.kind == "image" else 1)
    for i in range(0, n, len(chunk)):
        side.states[i : i + len(chunk), 0] = chunk[: n - i].astype(dtype)
    if spec.goal:
        goals = (rng.random((-(-n // episode_steps), *spec.shape)) * (255 if spec.kind == "image" else 1))
        ids = (np.arange(n) // episode_steps)[:, None]
        side.load_arrays({"reward_inputs": side.states, "reward_goal_ids": ids, "reward_goals": goals.astype(dtype)},
                         where="synthetic inputs")
    return side


def fresh_interval_ms(buffer: ScoredReplayBuffer, scorer: Callable[[np.ndarray], np.ndarray],
                      rng: np.random.Generator) -> float:
    """
    Milliseconds per env step that keeping every sampled reward fresh costs over one interval between updates of
    D: ``REPEATS["interval"]`` batches of ``BATCH`` drawn uniformly (SAC's one gradient step per env step), each
    scored as it is drawn with ``scorer`` set once at the interval's start, as ``DiscriminatorCallback`` sets it
    after an update (a slot scored once per update). The same draws without a scorer are timed and subtracted:
    what is left is the scoring and its bookkeeping, not SB3's own gather of the batch.

    :param buffer: a full buffer, its reward inputs beside it
    :param scorer: ``slots -> rewards``, as :func:`callback_scorer` makes it
    :param rng: draws the batches
    :return: milliseconds per env step
    """
    n = buffer.buffer_size
    draws = [rng.integers(0, n, size=BATCH) for _ in range(REPEATS["interval"])]

    def interval(score: Callable[[np.ndarray], np.ndarray] | None) -> float:
        buffer.score_slots = score  # marks every slot unscored
        start = time.perf_counter()
        for batch in draws:
            buffer._get_samples(batch)
        return time.perf_counter() - start

    interval(None)  # warm: the draws' pages of the buffer are touched once before either timing
    plain = interval(None)
    scored = interval(scorer)
    buffer.score_slots = None
    return 1000 * (scored - plain) / len(draws)


def callback_scorer(buffer: ScoredReplayBuffer, reward_fn: LearnedReward, side: RewardInputBuffer,
                    ranking: RankingCache) -> Callable[[np.ndarray], np.ndarray]:
    """
    The scorer ``DiscriminatorCallback`` sets on a ``ScoredReplayBuffer`` (its layout ``"same"``: the reward inputs
    are kept beside the buffer): slots -> their current rewards.

    :param buffer: the replay buffer
    :param reward_fn: the current reward
    :param side: the reward inputs beside ``buffer``
    :param ranking: the cached ranking terms
    :return: the scorer
    """

    def score(slots: np.ndarray) -> np.ndarray:
        return score_slots(buffer, reward_fn, slots, side, ranking).reward.reshape(len(slots), -1)

    return score


def relabel_seconds(args: argparse.Namespace, disc_input: str, sizes: list[int],
                    fresh: dict[str, float] | None = None, disc_hidden_sizes: list[int] | None = None
                    ) -> dict[str, float]:
    """
    Seconds of one full relabel of buffers of ``sizes`` transitions (synthetic inputs of the real shape); with
    ``fresh``, also the milliseconds per env step of scoring each batch as it is drawn instead
    (:func:`fresh_interval_ms`, ``ScoredReplayBuffer`` with the callback's scorer), written into it per size.
    ``disc_hidden_sizes``: D's head (default: train's).
    """
    with tempfile.TemporaryDirectory() as out:
        run = TrainingRun(config(args, out, "rank2reward", disc_input, disc_hidden_sizes=disc_hidden_sizes))
        reward_fn, spec = run.reward, run.reward.spec
        assert run.ranker is not None and spec is not None  # rank2reward: a ranker, so an input
        dtype = run.ranker.input_dtype
        obs_space, action_space = run.env.observation_space, run.env.action_space
        run.close()
        del run
        gc.collect()
    for model in (reward_fn.ranker, reward_fn.disc):  # as in RL: frozen, and left evaluating by D's trainer
        if model is not None:
            model.eval()
    rng = np.random.default_rng(0)
    result: dict[str, float] = {}
    for n in sizes:
        buffer = ScoredReplayBuffer(n, obs_space, action_space, n_envs=1)
        buffer.pos, buffer.full = 0, True
        side = synthetic_inputs(buffer, spec, dtype, rng)
        ranking = RankingCache(buffer)
        ranking.known[:] = True  # as in RL: the ranker's terms are recorded when each transition is collected
        start = time.perf_counter()
        relabel(buffer, reward_fn, side, ranking)
        result[str(n)] = time.perf_counter() - start
        print(f"  relabel {disc_input} {n}: {result[str(n)]:.2f} s", flush=True)
        if fresh is not None:
            fresh[str(n)] = fresh_interval_ms(buffer, callback_scorer(buffer, reward_fn, side, ranking), rng)
            print(f"  scored as drawn {disc_input} {n}: {fresh[str(n)]:.2f} ms per env step", flush=True)
        del buffer, side, ranking
        gc.collect()
    return result


def trunk_relabels(args: argparse.Namespace, result: dict[str, Any]) -> dict[str, dict[str, float]]:
    """
    Full relabels of the trunk features with train's D (``"trunk"``) and each ``--narrow-disc`` head
    (``"trunk 32x256"``, ...), their fresh-reward costs written into ``result["fresh_ms"]`` under the same keys.

    :param args: the script's options
    :param result: the result being made (its older layouts' keys are dropped)
    :return: seconds of each full relabel, by head and buffer size
    """
    heads: dict[str, list[int] | None] = {"trunk": None}
    heads.update({f"trunk {head}": [int(width) for width in head.split("x")] for head in args.narrow_disc})
    result["fresh_ms"] = {key: {} for key in heads}
    for key in ("sampled_ms", "sampled_ms_narrow", "fresh_ms_narrow", "narrow_disc"):  # earlier layouts
        result.pop(key, None)
    return {key: relabel_seconds(args, "trunk", args.relabel_sizes, result["fresh_ms"][key], hidden)
            for key, hidden in heads.items()}


def concurrent(args: argparse.Namespace, n: int) -> dict[str, Any]:
    """Steps/s of ``n`` trunk runs at once, each its own process with one thread."""
    command = [sys.executable, __file__, "--ranker", str(args.ranker), "--expert", str(args.expert),
               "--steps", str(args.steps), "--learning-starts", str(args.learning_starts), "--only-trunk-throughput"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "LP_NUM_THREADS": "1"}
    procs = [subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env=env) for _ in range(n)]
    rates = [json.loads(p.communicate()[0].strip().splitlines()[-1])["steps_per_second"] for p in procs]
    return {"processes": n, "steps_per_second_each": rates, "steps_per_second_total": float(sum(rates))}


def markdown(result: dict) -> str:
    """The tables of docs/benchmarks.md."""
    t, r, b = result["throughput"], result["ratio_to_env"], result["breakdown"]
    names = {"env": "`env` (SAC, the env's reward, no rendering)",
             "rank2reward_trunk": "rank2reward, `--disc-input trunk`",
             "rank2reward_frames": "rank2reward, `--disc-input frames`",
             "rank2reward_trunk_overlap": "rank2reward, trunk, `--vec-env subproc --overlap` (2 processes)",
             "env_sbx": "`env`, `--algo sbx-sac`",
             "rank2reward_trunk_sbx": "rank2reward, trunk, `--algo sbx-sac`",
             "rank2reward_trunk_sbx_overlap": "rank2reward, trunk, `--algo sbx-sac --vec-env subproc --overlap`"}
    learning = result["learning_ratio_to_env"]
    load = result["load_average_before"][0], result["load_average_after"][0]
    lines = [f"One process, one torch thread, reach-v3, {t['env']['steps']} SAC steps each (load average "
             f"{load[0]:.1f} before, {load[1]:.1f} after, on 2 cores).",
             f"The first {t['env']['steps'] - t['env']['learning_steps']} steps are random (no gradient step); "
             "the steps after them cost what each step of a long run does.",
             "", "| run | steps/s, whole run | ratio to `env` | steps/s after the random steps | ratio to `env` |",
             "|---|---|---|---|---|"]
    lines += [f"| {names[k]} | {v['steps_per_second']:.1f} | {r[k]:.2f} | {v['learning_steps_per_second']:.1f} "
              f"| {learning[k]:.2f} |" for k, v in t.items()]
    lines += ["", "Ratios are to the `env` run of SB3's SAC measured in the same invocation, one run after another "
              "(`--algo sbx-sac`: SBX's SAC in JAX, one XLA thread)."]
    lines += ["", "| per step | trunk | frames |", "|---|---|---|"]
    rows = [("render (84x84, corner2)", "render_ms", "{:.1f} ms"),
            ("render with MuJoCo's reflection pass (off in this package)", "render_with_reflection_ms", "{:.1f} ms"),
            ("mean absolute pixel change of the reflection pass", "reflection_mean_abs_pixel_change", "{:.3f}"),
            ("reward of a frame", "reward_ms", "{:.1f} ms"),
            ("env step (physics)", "env_step_ms", "{:.2f} ms"), ("SAC gradient step", "sac_update_ms", "{:.1f} ms"),
            ("D update (20 steps)", "disc_update_s", "{:.2f} s"),
            ("D update per env step at k = 2000", "disc_update_ms_per_step_at_k2000", "{:.2f} ms"),
            ("reward input stored per transition", "reward_input_bytes", "{:,} B")]
    lines += [f"| {label} | {fmt.format(b['trunk'][key])} | {fmt.format(b['frames'][key])} |"
              for label, key, fmt in rows]
    relabel = result["relabel_seconds"]
    sizes = sorted({int(n) for d in relabel.values() for n in d})
    if "relabel_load_average_before" in result:  # --relabel-only: the trunk rows measured again, on their own
        before, after = result["relabel_load_average_before"][0], result["relabel_load_average_after"][0]
        lines += ["", f"The trunk rows below were measured again on their own (`--relabel-only`, load average "
                  f"{before:.1f} before, {after:.1f} after); the frames row is from the full run."]
    lines += ["", "| full relabel of | " + " | ".join(f"{n:,} transitions" for n in sizes) + " |",
              "|---|" + "---|" * len(sizes)]
    for d, values in relabel.items():
        if d.startswith("trunk "):  # a narrower head, "trunk 32x256"
            d = f"trunk, D's head {d.split()[1].replace('x', ' x ')}"
        lines.append(f"| {d} | " + " | ".join(f"{values[str(n)]:.2f} s" if str(n) in values else "—"
                                              for n in sizes) + " |")
    if "fresh_ms" in result:  # per env step: a full relabel every k steps, or each batch scored as drawn
        k = TrainConfig.disc_train_freq
        lines += ["", f"Keeping every reward fresh, per env step (D updated every {k:,} steps, one SAC batch of "
                  f"{BATCH} per env step):", "",
                  "| D's head | how | " + " | ".join(f"{n:,} transitions" for n in sizes) + " |",
                  "|---|---|" + "---|" * len(sizes)]
        for key, fresh in result["fresh_ms"].items():
            head = "256 (train's default)" if key == "trunk" else key.split()[1].replace("x", " x ")
            full = relabel[key]
            lines.append(f"| {head} | full relabel after each update | " + " | ".join(
                f"{1000 * full[str(n)] / k:.2f} ms" if str(n) in full else "—" for n in sizes) + " |")
            lines.append(f"| {head} | each batch scored as drawn, a slot once per update | " + " | ".join(
                f"{fresh[str(n)]:.2f} ms" if str(n) in fresh else "—" for n in sizes) + " |")
    if "rank2reward_trunk_overlap" in t:
        o = t["rank2reward_trunk_overlap"]["learning_steps_per_second"]
        lines += ["", f"Overlapped (the gradient step runs while the sub-environment's process renders and scores the "
                  f"next frame): {o:.1f} steps/s after the random steps on 2 cores, {o / 2:.1f} per core."]
    if "concurrent" in result:
        c = result["concurrent"]
        lines += ["", f"{c['processes']} trunk runs at once, one per core: "
                  + ", ".join(f"{v:.1f}" for v in c["steps_per_second_each"])
                  + f" steps/s each, {c['steps_per_second_total']:.1f} in total."]
    return "\n".join(lines)


def head_widths(text: str) -> str:
    """``--narrow-disc``'s ``WIDTHxWIDTH...``, checked (positive integer widths)."""
    if not all(width.isdigit() and int(width) > 0 for width in text.split("x")):
        raise argparse.ArgumentTypeError(f"a head is positive widths joined by x, e.g. 32x256, not {text!r}")
    return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    add_run_options(parser, "a reach-v3 ranker fitted on 84x84 corner2 videos", "its training videos")
    parser.add_argument("--relabel-sizes", type=int, nargs="+", default=[10_000, 100_000, 300_000, 1_000_000])
    parser.add_argument("--frames-relabel-sizes", type=int, nargs="+", default=[10_000, 100_000])
    parser.add_argument("--concurrent", type=int, default=0, help="also run this many trunk runs at once")
    parser.add_argument("--only-trunk-throughput", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--relabel-only", action="store_true",
                        help="only measure the trunk relabel again, into the existing --out file")
    parser.add_argument("--narrow-disc", nargs="+", default=["32x256", "16x256"], type=head_widths,
                        help="narrower D heads (WIDTHxWIDTH...: --disc-hidden-sizes), measured beside train's default")
    parser.add_argument("--throughput-only", action="store_true",
                        help="only measure the throughput runs again (all of them, the baseline included), into the "
                        "existing --out file")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/step_cost.json"))
    parser.add_argument("--smoke", action="store_true", help=argparse.SUPPRESS)  # every part, timed twice
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.smoke:
        REPEATS.update(part=2, sac=2, disc=1, interval=2, fill=args.learning_starts + 10)
        SMOKE_CONFIG.update(batch_size=16, disc_batch_size=8, disc_gradient_steps=2)
    if args.only_trunk_throughput:  # a worker of --concurrent
        print(json.dumps(throughput(args, "rank2reward", "trunk")))
        return
    if args.relabel_only:  # measure the relabel again into an existing result file
        result: dict = json.loads(args.out.read_text())
        result["relabel_load_average_before"] = os.getloadavg()
        others = {key: seconds for key, seconds in result["relabel_seconds"].items() if not key.startswith("trunk")}
        result["relabel_seconds"] = {**trunk_relabels(args, result), **others}
        result["relabel_load_average_after"] = os.getloadavg()
        args.out.write_text(json.dumps(result, indent=2))
        write_docs_block(MARK_START, MARK_END, markdown(result), STEP_COST_HEADING)
        return
    load_before = os.getloadavg()
    result = json.loads(args.out.read_text()) if args.throughput_only else {}
    result.update({"task": TASK, "torch_threads": 1, "load_average_before": load_before})
    runs = {"env": ("env", "trunk", False, "sac"), "rank2reward_trunk": ("rank2reward", "trunk", False, "sac"),
            "rank2reward_frames": ("rank2reward", "frames", False, "sac"),
            "rank2reward_trunk_overlap": ("rank2reward", "trunk", True, "sac"),
            "env_sbx": ("env", "trunk", False, "sbx-sac"),
            "rank2reward_trunk_sbx": ("rank2reward", "trunk", False, "sbx-sac"),
            "rank2reward_trunk_sbx_overlap": ("rank2reward", "trunk", True, "sbx-sac")}
    result["throughput"] = {}
    for name, (method, disc_input, overlap, algo) in runs.items():
        result["throughput"][name] = throughput(args, method, disc_input, overlap, algo)
        print(f"{name}: {result['throughput'][name]['steps_per_second']:.1f} steps/s", flush=True)
    base = result["throughput"]["env"]["steps_per_second"]
    result["ratio_to_env"] = {k: v["steps_per_second"] / base for k, v in result["throughput"].items()}
    base = result["throughput"]["env"]["learning_steps_per_second"]
    result["learning_ratio_to_env"] = {k: v["learning_steps_per_second"] / base
                                       for k, v in result["throughput"].items()}
    if args.throughput_only:
        result["load_average_after"] = os.getloadavg()
        write_result(args.out, result, markdown(result), MARK_START, MARK_END, STEP_COST_HEADING)
        return
    result["breakdown"] = {d: breakdown(args, d) for d in ("trunk", "frames")}
    result["relabel_seconds"] = {**trunk_relabels(args, result),
                                 "frames": relabel_seconds(args, "frames", args.frames_relabel_sizes)}
    if args.concurrent:
        result["concurrent"] = concurrent(args, args.concurrent)
    result["load_average_after"] = os.getloadavg()
    write_result(args.out, result, markdown(result), MARK_START, MARK_END, STEP_COST_HEADING)



if __name__ == "__main__":
    main()
