"""
The learners ``sb3-r2r train`` offers: SB3's, sb3-contrib's TQC, and SBX's JAX ones, by their ``--algo`` name.

SBX (``pip install "sb3-rank2reward[sbx]"``) subclasses SB3's off-policy algorithm and keeps SB3's numpy replay
buffer, so the reward wrapper, ``DiscriminatorCallback`` (relabelling included), overlapped stepping and
checkpoints work with it unchanged. Its learners are named ``sbx-``: ``sbx-sac``, ``sbx-tqc``, ``sbx-crossq``.
"""

from __future__ import annotations

import os
import sys
import warnings
from typing import Any

from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_rank2reward.overlap import overlapped

ALGOS = ("sac", "td3", "tqc", "ppo", "sbx-sac", "sbx-tqc", "sbx-crossq")
ON_POLICY_ALGOS = ("ppo",)
SBX_ALGOS = tuple(a for a in ALGOS if a.startswith("sbx-"))
SBX_EXTRA = "pip install 'sb3-rank2reward[sbx]'"
# XLA's CPU client sizes its Eigen thread pool from NPROC (default: every core) when JAX first starts
JAX_THREADS_VAR = "NPROC"


def learner_class(algo: str, overlap: bool = False) -> type[BaseAlgorithm]:
    """
    The learner class of ``--algo`` (overlapped, see :func:`~sb3_rank2reward.overlap.overlapped`, if asked).

    >>> learner_class("sac").__name__, learner_class("sac", overlap=True).__name__
    ('SAC', 'OverlappedSAC')

    :param algo: one of :data:`ALGOS`
    :param overlap: the off-policy learner with overlapped stepping
    """
    if overlap:
        off_policy = learner_class(algo)
        if not issubclass(off_policy, OffPolicyAlgorithm):
            raise ValueError(f"--overlap needs an off-policy learner, not --algo {algo}")
        return overlapped(off_policy)
    if algo == "tqc":
        try:
            from sb3_contrib import TQC
        except ImportError as error:
            raise ValueError("--algo tqc needs sb3-contrib: pip install 'sb3-rank2reward[contrib]'") from error
        return TQC
    if algo in SBX_ALGOS:
        try:
            import sbx
        except ImportError as error:
            raise ValueError(f"--algo {algo} needs SBX (Stable-Baselines in JAX): {SBX_EXTRA}") from error
        sbx_learners: dict[str, type[BaseAlgorithm]] = {"sbx-sac": sbx.SAC, "sbx-tqc": sbx.TQC,
                                                        "sbx-crossq": sbx.CrossQ}
        return sbx_learners[algo]
    learners: dict[str, type[BaseAlgorithm]] = {"sac": SAC, "td3": TD3, "ppo": PPO}
    if algo not in learners:
        raise ValueError(f"--algo must be one of {ALGOS}, not {algo!r}")
    return learners[algo]


def set_jax_threads(threads: int) -> bool:
    """
    Size JAX's CPU thread pool (XLA's Eigen pool) to ``threads``, as ``torch.set_num_threads`` does torch's. XLA
    reads it once, when JAX first starts, so it only takes effect before that; a pool already made is left as
    it is, with a warning, unless the user set ``NPROC`` themselves.

    :param threads: threads, at least 1
    :return: whether the setting applies (JAX has not started yet)
    """
    if threads < 1:
        raise ValueError(f"threads must be at least 1, not {threads}")
    started = "jax" in sys.modules and _jax_backend_started()
    if started:
        if os.environ.get(JAX_THREADS_VAR) != str(threads):
            warnings.warn(f"JAX has started already, with its own thread count: {threads} thread(s) apply only to "
                          f"JAX started after this (set {JAX_THREADS_VAR}={threads} before it starts)", stacklevel=2)
        return False
    os.environ[JAX_THREADS_VAR] = str(threads)
    return True


def _jax_backend_started() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:  # a JAX without that module: take it as started (the safe answer)
        return True
    backends: Any = getattr(xla_bridge, "_backends", None)
    return bool(backends) if backends is not None else True


__all__ = ["ALGOS", "ON_POLICY_ALGOS", "SBX_ALGOS", "learner_class", "set_jax_threads"]
