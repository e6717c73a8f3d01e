"""Reward quality without RL: how well a ranker's reward follows progress through held-out videos."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_rank2reward.metrics import pearson, roc_auc, value_order_correlation
from sb3_rank2reward.ranker import Ranker, with_goal
from sb3_rank2reward.reward import LearnedReward


def reward_curves(ranker: Ranker, trajectories: Sequence[np.ndarray], names: Sequence[str]) -> dict[str, Any]:
    """
    Per trajectory, the reward of each frame (``log p_RF``) and how well it follows progress.

    Metrics per trajectory: ``voc`` (Spearman correlation with the frame index), ``pearson_t`` (Pearson
    correlation of ``p_RF`` with ``t / T``) and ``increasing`` (share of steps where the reward goes up);
    the summary gives their mean and standard deviation over trajectories. For goal-conditioned rankers each
    video is given its own last frame as goal, and ``goal_auc`` is the AUC of rewards with the true goal against
    rewards with the goal of another video (counterfactual): the last frame of the next video, whose rewards are
    kept per video as ``reward_other_goal`` (and its name as ``other_goal``).

    :param ranker: the ranker
    :param trajectories: frame arrays, preprocessed as the ranker expects
    :param names: a name per trajectory (its file)
    """
    if not (len(trajectories) == len(names) > 0):
        raise ValueError("one name per trajectory, at least one trajectory")
    reward_fn = LearnedReward(ranker, None, method="ranking_only")
    goal = ranker.spec.goal
    per_video, true_goal, other_goal = [], [], []
    for i, (name, frames) in enumerate(zip(names, trajectories, strict=True)):
        inputs = with_goal(frames) if goal else frames
        log_p = reward_fn(inputs, what=f"frames of {name}").reward
        counterfactual = None
        if goal and len(trajectories) > 1:
            other = trajectories[(i + 1) % len(trajectories)][-1]
            counterfactual = reward_fn(with_goal(frames, other)).reward
            true_goal.append(log_p)
            other_goal.append(counterfactual)
        p = np.exp(log_p)
        t = np.arange(len(frames)) / max(len(frames) - 1, 1)
        per_video.append({
            "name": str(name),
            "n_frames": len(frames),
            "voc": value_order_correlation(log_p),
            "pearson_t": pearson(p, t),
            "increasing": float(np.mean(np.diff(log_p) > 0)),
            "reward": log_p.tolist(),
            **({} if counterfactual is None else {"reward_other_goal": counterfactual.tolist(),
                                                  "other_goal": str(names[(i + 1) % len(names)])}),
        })
    summary: dict[str, Any] = {"n_videos": len(per_video)}
    for key in ("voc", "pearson_t", "increasing"):
        values = np.array([v[key] for v in per_video])
        summary[f"{key}_mean"], summary[f"{key}_std"] = float(values.mean()), float(values.std())
    if true_goal:
        summary["goal_auc"] = roc_auc(np.concatenate(true_goal), np.concatenate(other_goal))
    return {"summary": summary, "videos": per_video}


def voc_per_viewpoint(result: dict[str, Any], poses: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """
    VOC of :func:`reward_curves`' videos grouped by the viewpoint each was filmed from (a recording's
    ``camera_poses``, by file name), worst viewpoint first; videos without a pose are left out.

    :param result: what :func:`reward_curves` returned
    :param poses: the recording's ``camera_poses``
    :return: per viewpoint its ``label``, ``camera``, azimuth/elevation/distance offsets, ``n_videos`` and ``voc_mean``
    """
    groups: dict[str, list[dict[str, Any]]] = {}
    for video in result["videos"]:
        pose = poses.get(Path(video["name"]).name)
        if pose is not None:
            groups.setdefault(str(pose.get("label", pose["camera"])), []).append({**video, "pose": pose})
    rows = []
    for label, videos in groups.items():
        offset = videos[0]["pose"].get("offset", {})
        rows.append({"label": label, "camera": videos[0]["pose"]["camera"],
                     **{k: offset.get(k, 0.0) for k in ("azimuth", "elevation", "distance")},
                     "n_videos": len(videos), "voc_mean": float(np.mean([v["voc"] for v in videos]))})
    return sorted(rows, key=lambda row: row["voc_mean"])


def viewpoint_line(rows: list[dict[str, Any]], shown: int = 4) -> str:
    """
    One line of VOC per viewpoint: each of a few, or the spread and the worst of many.

    :param rows: :func:`voc_per_viewpoint`'s
    :param shown: list each viewpoint up to this many
    """
    if len(rows) <= shown:
        return "VOC per viewpoint: " + "; ".join(f"{r['label']} {r['voc_mean']:.3f} ({r['n_videos']})" for r in rows)
    vocs = np.array([r["voc_mean"] for r in rows])
    return (f"VOC per viewpoint ({len(rows)} viewpoints): min {vocs.min():.3f}, median {np.median(vocs):.3f}, max "
            f"{vocs.max():.3f}; worst {rows[0]['label']}")


def plot_reward_curves(result: dict[str, Any], title: str = "", max_curves: int = 12) -> bytes:
    """
    A PNG of reward curves (reward against normalised time), one line per video.

    :param result: what :func:`reward_curves` returns
    :param title: the figure's title
    :param max_curves: draw at most this many videos
    """
    from matplotlib.figure import Figure  # not pyplot: the global backend (e.g. a notebook's) stays as it is

    figure = Figure(figsize=(6, 4), dpi=100)
    axis = figure.add_subplot()
    for video in result["videos"][:max_curves]:
        reward = np.array(video["reward"])
        axis.plot(np.linspace(0, 1, len(reward)), reward, alpha=0.8, label=f"VOC {video['voc']:.2f}")
    summary = result["summary"]
    axis.set_xlabel("t / T")
    axis.set_ylabel("log p_RF (reward)")
    axis.set_title(f"{title}  VOC {summary['voc_mean']:.2f} ± {summary['voc_std']:.2f}".strip())
    if len(result["videos"]) <= 6:
        axis.legend(fontsize=7)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return buffer.getvalue()
