"""
Overlapped stepping: an off-policy learner's gradient steps run while its sub-environments step.

With a camera reward, a step of the environment (physics, a render, the learned reward) costs about as much as
SAC's gradient step. In SB3 the two run one after the other. With the sub-environments in their own processes
(a ``SubprocVecEnv``), :func:`overlapped` makes the learner send the actions first, run the gradient steps
that are due while the sub-environments work, and only then wait for their results.

What changes: the policy that acts at step ``t + 1`` is the one before the gradient steps of step ``t`` (one
``train_freq``'s worth, one gradient step with SAC's defaults), which ran while step ``t + 1`` was being
taken. Every gradient step still samples a buffer holding every transition collected so far, with every reward
current: a discriminator update happens in a callback, after the gradient steps that precede it, and before
those that follow it.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any, TypeVar

from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

AlgoT = TypeVar("AlgoT", bound=OffPolicyAlgorithm)
SelfOverlapped = TypeVar("SelfOverlapped", bound="_Overlapped")


class OverlapVecEnv(VecEnvWrapper):
    """
    A VecEnv that runs a pending piece of work between sending the actions and waiting for the results.

    :param venv: the sub-environments, best in their own processes (``SubprocVecEnv``): in this process the
        work cannot overlap with anything
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.pending: Callable[[], None] | None = None

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        work, self.pending = self.pending, None
        if work is not None:  # the sub-environments are stepping meanwhile
            work()
        return self.venv.step_wait()


class _Overlapped(OffPolicyAlgorithm):
    """The methods :func:`overlapped` adds to an off-policy learner."""

    env: VecEnv | None
    _deferred: tuple[int, int] | None

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._deferred = None
        super().__init__(*args, **kwargs)
        if self.env is not None:
            self.env = self._overlap(self.env)

    @staticmethod
    def _overlap(env: VecEnv) -> OverlapVecEnv:
        if isinstance(env, OverlapVecEnv):
            return env
        if isinstance(env.unwrapped, DummyVecEnv):
            warnings.warn("overlapped stepping gains nothing with sub-environments in this process (DummyVecEnv): "
                          "use a SubprocVecEnv", UserWarning, stacklevel=3)
        return OverlapVecEnv(env)

    def set_env(self, env: Any, force_reset: bool = True) -> None:
        super().set_env(env, force_reset)
        assert self.env is not None  # set_env sets it
        self.env = self._overlap(self.env)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """Defer the gradient steps: they run during the next environment step (or at the end of ``learn``)."""
        self._run_deferred()  # two calls in a row without a step between them (no rollout): keep their order
        self._deferred = (gradient_steps, batch_size)
        assert isinstance(self.env, OverlapVecEnv)  # every env this learner is given is wrapped
        self.env.pending = self._run_deferred

    def _run_deferred(self) -> None:
        deferred, self._deferred = self._deferred, None
        if deferred is not None:
            self._train_now(*deferred)

    def _train_now(self, gradient_steps: int, batch_size: int) -> None:
        super().train(gradient_steps, batch_size)

    def learn(self: SelfOverlapped, *args: Any, **kwargs: Any) -> SelfOverlapped:
        model = super().learn(*args, **kwargs)
        self._run_deferred()  # the last gradient steps, due after the last step
        return model

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_deferred"]


_CLASSES: dict[type[OffPolicyAlgorithm], type[OffPolicyAlgorithm]] = {}


def overlapped(algo: type[AlgoT]) -> type[AlgoT]:
    """
    The off-policy learner ``algo`` with overlapped stepping (see the module's docstring).

    Its saved files are those of ``algo``: either class loads them.

    Example:
        >>> from stable_baselines3 import SAC
        >>> from stable_baselines3.common.env_util import make_vec_env
        >>> from stable_baselines3.common.vec_env import SubprocVecEnv
        >>> from sb3_rank2reward import overlapped
        >>> env = make_vec_env("Pendulum-v1", n_envs=1, seed=0, vec_env_cls=SubprocVecEnv)
        >>> model = overlapped(SAC)("MlpPolicy", env, learning_starts=50, batch_size=32).learn(80)
        >>> type(model).__name__, model.num_timesteps, model._n_updates
        ('OverlappedSAC', 80, 30)
        >>> env.close()

    :param algo: an off-policy SB3 learner class (SAC, TD3, DDPG, TQC...)
    :return: its subclass (the same class object for the same ``algo``)
    """
    if not (isinstance(algo, type) and issubclass(algo, OffPolicyAlgorithm)):
        raise TypeError(f"overlapped stepping needs an off-policy learner (SAC, TD3, DDPG, TQC), not {algo!r}")
    if issubclass(algo, _Overlapped):
        return algo
    if algo not in _CLASSES:
        _CLASSES[algo] = type(f"Overlapped{algo.__name__}", (_Overlapped, algo), {"__module__": __name__})
    return _CLASSES[algo]  # type: ignore[return-value]


__all__ = ["OverlapVecEnv", "overlapped"]
