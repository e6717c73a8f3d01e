"""Sub-environments in their own processes whose crashes name the sub-environment, not a broken pipe."""

from __future__ import annotations

import signal
import traceback
from collections.abc import Callable
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import SubprocVecEnv

ERROR_KEY = "r2r_worker_error"  # info key a sub-environment's exception travels back in


class EnvWorkerError(RuntimeError):
    """A sub-environment raised an exception or its process died; the message names it."""


class ReportErrors(gym.Wrapper):
    """
    In a worker process: an exception in ``step`` or ``reset`` is sent back to the main process (in ``info``)
    instead of ending the worker with a traceback the main process never sees.

    :param env: the sub-environment, with all its wrappers
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)

    def _error(self, what: str, error: BaseException) -> dict[str, str]:
        frame = traceback.extract_tb(error.__traceback__)[-1]
        return {ERROR_KEY: f"raised {type(error).__name__}: {error} (in {what}, at {frame.filename}:{frame.lineno})"}

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        try:
            return self.env.step(action)
        except Exception as error:  # any exception of the user's env is reported, then training stops
            return self.observation_space.sample(), 0.0, False, False, self._error("step", error)

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        try:
            return self.env.reset(**kwargs)
        except Exception as error:
            return self.observation_space.sample(), self._error("reset", error)


class _Reporting:
    """
    A picklable env factory that puts :class:`ReportErrors` around what ``make`` returns, in a worker process
    with one torch thread (its reward scores one frame at a time: more threads only compete with the learner's).
    """

    def __init__(self, make: Callable[[], gym.Env]) -> None:
        self.make = make

    def __call__(self) -> gym.Env:
        import torch

        torch.set_num_threads(1)
        return ReportErrors(self.make())


class CheckedSubprocVecEnv(SubprocVecEnv):
    """
    A :class:`~stable_baselines3.common.vec_env.SubprocVecEnv` whose failures are clear: a sub-environment
    that raises, or whose process dies (killed, out of memory, a crash in native code), stops training with
    an :class:`EnvWorkerError` naming the sub-environment and what happened; closing afterwards does not hang.
    Each worker process uses one torch thread.

    :param env_fns: one factory per sub-environment
    :param name: what the sub-environments are, for messages (e.g. the env id)
    :param start_method: multiprocessing start method (default: SB3's, forkserver where available)
    """

    def __init__(self, env_fns: list[Callable[[], gym.Env]], name: str = "env", start_method: str | None = None
                 ) -> None:
        self.name = name
        super().__init__([_Reporting(fn) for fn in env_fns], start_method=start_method)

    def _label(self, index: int) -> str:
        return f"sub-environment {index} of {len(self.remotes)} ({self.name})"

    def _raise_reported(self, infos: Any) -> None:
        for index, info in enumerate(infos):
            if info and ERROR_KEY in info:
                raise EnvWorkerError(f"{self._label(index)} {info[ERROR_KEY]}")

    def _raise_died(self, cause: BaseException) -> None:
        self.waiting = False
        for process in self.processes:
            process.join(timeout=1.0)
        for index, process in enumerate(self.processes):
            code = process.exitcode
            if code is not None:
                if code < 0:
                    how = f"was killed by signal {signal.Signals(-code).name}"
                    if -code == signal.SIGKILL:
                        how += " (out of memory?)"
                else:
                    how = f"died with exit code {code}"
                raise EnvWorkerError(f"{self._label(index)} {how}") from cause
        raise EnvWorkerError(f"a sub-environment of {self.name} stopped answering ({cause!r})") from cause

    def step_async(self, actions: np.ndarray) -> None:
        try:
            super().step_async(actions)
        except (EOFError, OSError) as error:
            self._raise_died(error)

    def step_wait(self):
        try:
            result = super().step_wait()
        except (EOFError, OSError) as error:
            self._raise_died(error)
        self._raise_reported(result[3])
        self._raise_reported(self.reset_infos)
        return result

    def reset(self):
        try:
            obs = super().reset()
        except (EOFError, OSError) as error:
            self._raise_died(error)
        self._raise_reported(self.reset_infos)
        return obs

    def close(self) -> None:
        if self.closed:
            return
        try:
            super().close()
        except (EOFError, OSError):  # a dead worker: stop the others without waiting for answers
            for process in self.processes:
                if process.is_alive():
                    process.terminate()
                process.join(timeout=5.0)
            for remote in self.remotes:
                remote.close()
            self.closed = True
