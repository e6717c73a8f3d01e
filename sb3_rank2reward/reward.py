"""The learned reward of a transition, a pure batched function of its next state ``s'``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from sb3_rank2reward.discriminator import Discriminator
from sb3_rank2reward.ranker import Ranker
from sb3_rank2reward.reward_model import RewardModel
from sb3_rank2reward.spaces import InputSpec

# p_RF and D are clipped to [EPS, 1 - EPS] as in the authors' code, so every term stays finite.
EPS = 1e-5
LOGIT_CLIP = math.log((1 - EPS) / EPS)  # about 11.51

METHODS = ("rank2reward", "ranking_only", "gail", "airl", "vice", "env")
"""The reward methods :class:`LearnedReward` computes, by name."""
DISC_METHODS = ("rank2reward", "gail", "airl", "vice")  # the methods whose reward contains D


def check_disc_logit_floor(floor: float | None) -> None:
    """
    Refuse a floor for ``logit D`` outside ``[-LOGIT_CLIP, LOGIT_CLIP)`` (``None``, no floor, is fine).

    :param floor: the lowest value of ``logit D`` in the reward
    """
    if floor is not None and not -LOGIT_CLIP <= floor < LOGIT_CLIP:
        raise ValueError(f"disc_logit_floor must lie in [{-LOGIT_CLIP:.2f}, {LOGIT_CLIP:.2f}), not {floor}")


def check_alpha(alpha: float) -> None:
    """
    Refuse a weight of the discriminator term that is not a finite number (NaN or infinite, every reward would be).

    :param alpha: the weight of ``logit D`` in ``rank2reward``
    """
    if not math.isfinite(alpha):
        raise ValueError(f"alpha must be a finite number, not {alpha}")


def check_networks(ranker: Ranker | None, disc: Discriminator | None) -> None:
    """
    Refuse a ranker that is not a :class:`Ranker` or a discriminator that is not a :class:`Discriminator`
    (both are scoring networks alike: passed the wrong way round, D's training would overwrite the ranker).

    :param ranker: the ranker, or ``None``
    :param disc: the discriminator, or ``None``
    """
    for name, model, kind in (("ranker", ranker, Ranker), ("disc", disc, Discriminator)):
        if model is not None and not isinstance(model, kind):
            swapped = isinstance(ranker, Discriminator) and isinstance(disc, Ranker)
            raise TypeError(f"{name} must be a {kind.__name__}, got {type(model).__name__}"
                            + (" (were ranker and disc swapped?)" if swapped else ""))


@dataclass
class RewardTerms:
    """
    The reward of a batch of states and its parts (float32 arrays of shape ``(batch,)``).

    :param reward: the total reward
    :param ranking_term: ``log p_RF(s')``, or zeros where the method has no ranking term
    :param disc_term: the discriminator term (``logit D`` or ``D``), or zeros where the method has none
    """

    reward: np.ndarray
    ranking_term: np.ndarray
    disc_term: np.ndarray


class LearnedReward:
    """
    ``r(s') = log p_RF(s') + alpha * logit D(s')`` and the baselines that reuse its parts, selected by name:

    - ``"rank2reward"``: ``log sigmoid(u(s')) + alpha * logit D(s')`` (the paper's equation for r-hat);
    - ``"ranking_only"``: ``log sigmoid(u(s'))``, the paper's ablation without the discriminator;
    - ``"gail"``: ``D(s')``, the GAIL baseline as the paper's authors coded it (Ho & Ermon, 2016, with a
      state-only discriminator);
    - ``"airl"``: ``logit D(s') = log D - log(1 - D)``, the state-only AIRL baseline (Fu et al., 2018, "Learning
      robust rewards with adversarial inverse reinforcement learning"; the state-only reward of its section 5);
    - ``"vice"``: ``log D(s')`` where D separates the final frames of expert trajectories (examples of success)
      from policy states (Fu et al., 2018, "Variational inverse control with events", reward ``log p(e=1|s)``;
      :class:`~sb3_rank2reward.callbacks.DiscriminatorCallback` draws its positives from the last frames only);
    - ``"env"``: the environment's own reward (oracle); no network is evaluated.

    ``p_RF`` and ``D`` are clipped to ``[1e-5, 1 - 1e-5]``. One forward pass per network scores a whole batch.

    Example:
        >>> from sb3_rank2reward.networks import NetworkConfig
        >>> config = NetworkConfig(InputSpec((3,), "vector"), hidden_sizes=(8,))
        >>> ranker = Ranker(config)
        >>> reward = LearnedReward(ranker, Discriminator.like(ranker), method="rank2reward", alpha=0.5)
        >>> terms = reward(np.zeros((4, 3), dtype=np.float32))
        >>> terms.reward.shape, terms.reward.dtype, bool((terms.ranking_term <= 0).all())
        ((4,), dtype('float32'), True)

    :param ranker: the frozen ranker (needed by ``rank2reward`` and ``ranking_only``)
    :param disc: the discriminator (needed by ``rank2reward``, ``gail`` and ``airl``)
    :param method: one of :data:`METHODS`
    :param alpha: weight of the discriminator term in ``rank2reward``
    :param disc_logit_floor: clip ``logit D`` from below at this value (default: ``-11.51``, the clip of ``D`` at
        ``1e-5``). A floor above it stops D's term from ranking the states D already calls the policy's: those all
        get the floor, and only the ranking term orders them
    """

    def __init__(
        self,
        ranker: Ranker | None,
        disc: Discriminator | None,
        method: str = "rank2reward",
        alpha: float = 1.0,
        disc_logit_floor: float | None = None,
    ) -> None:
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, not {method!r}")
        check_disc_logit_floor(disc_logit_floor)
        check_alpha(alpha)
        check_networks(ranker, disc)
        self.method = method
        self.alpha = float(alpha)
        self.disc_logit_floor = None if disc_logit_floor is None else float(disc_logit_floor)
        self.uses_ranker = method in ("rank2reward", "ranking_only")
        self.uses_disc = method in DISC_METHODS
        if self.uses_ranker and ranker is None:
            raise ValueError(f"method {method!r} needs a ranker")
        if self.uses_disc and disc is None:
            raise ValueError(f"method {method!r} needs a discriminator")
        self.ranker = ranker if self.uses_ranker else None
        self.disc = disc if self.uses_disc else None
        if self.ranker is not None and self.disc is not None and self.ranker.spec != self.disc.spec:
            raise ValueError(f"ranker takes {self.ranker.spec} but the discriminator takes {self.disc.spec}")

    @property
    def input_model(self) -> RewardModel | None:
        """The network whose input is the reward's input (the ranker, else the discriminator; ``None`` for ``env``)."""
        return self.ranker if self.ranker is not None else self.disc

    @property
    def spec(self) -> InputSpec | None:
        """What the reward takes as input (``None`` for ``env``)."""
        model = self.input_model
        return None if model is None else model.spec

    @property
    def reads_camera(self) -> bool:
        """Whether the reward is computed from camera frames (networks fitted on video), not the observation."""
        model = self.input_model
        return model is not None and model.reads_frames

    @property
    def is_learned(self) -> bool:
        """Whether the reward comes from networks (every method but ``env``)."""
        return self.method != "env"

    def __call__(self, next_states: np.ndarray, what: str = "states", ranking: np.ndarray | None = None,
                 check: bool = True) -> RewardTerms:
        """
        Reward of a batch of next states.

        :param next_states: array of shape ``(batch, *spec.input_shape)``
        :param what: how to name the array in error messages
        :param ranking: the ranking terms of these states if known already (the ranker is frozen, so they never
            change); then only the discriminator is evaluated
        :param check: validate the batch's shape, dtype and finiteness (skip only for inputs validated before,
            e.g. a replay buffer's, each checked when its transition was collected)
        """
        if not self.is_learned:
            raise ValueError("the 'env' method passes the environment's reward through; there is nothing to compute")
        model = self.input_model
        assert model is not None  # a learned reward has a network
        states = model.to_tensor(next_states, what=what, check=check)
        if ranking is None:
            ranking = self.ranking_term(states, check=False)  # checked (or not, as asked) just above
        return self._terms(ranking, self.disc_term(states, check=False))

    def terms_with_goals(self, states: np.ndarray, goals: np.ndarray, goal_index: np.ndarray,
                         ranking: np.ndarray | None = None) -> RewardTerms:
        """
        Reward of goal-conditioned next states whose goals are shared: what calling the reward gives the states
        stacked with ``goals[goal_index]``, to float rounding, each goal encoded once. For inputs validated
        before (a replay buffer's).

        :param states: the states, shape ``(n, *spec.shape)``
        :param goals: the goals, shape ``(k, *spec.shape)``
        :param goal_index: each state's goal, shape ``(n,)``
        :param ranking: the ranking terms of these states if known already
        """
        if ranking is None:
            ranking = (np.zeros(len(states), dtype=np.float32) if self.ranker is None else
                       self._ranking(self.ranker.score_with_goals(states, goals, goal_index)))
        disc = (np.zeros(len(states), dtype=np.float32) if self.disc is None else
                self._disc(self.disc.score_with_goals(states, goals, goal_index)))
        return self._terms(ranking, disc)

    def _terms(self, ranking: np.ndarray, disc: np.ndarray) -> RewardTerms:
        # for the baselines exactly one of the two terms is non-zero
        weight = np.float32(self.alpha) if self.method == "rank2reward" else np.float32(1.0)
        return RewardTerms(reward=(ranking + weight * disc).astype(np.float32), ranking_term=ranking, disc_term=disc)

    @staticmethod
    def _ranking(logit: torch.Tensor) -> np.ndarray:
        return F.logsigmoid(logit.clamp(-LOGIT_CLIP, LOGIT_CLIP)).numpy()

    def _disc(self, logit: torch.Tensor) -> np.ndarray:
        low = -LOGIT_CLIP if self.disc_logit_floor is None else self.disc_logit_floor
        logit = logit.clamp(low, LOGIT_CLIP)
        if self.method == "gail":
            return torch.sigmoid(logit).numpy()
        if self.method == "vice":
            return F.logsigmoid(logit).numpy()
        return logit.numpy()

    def ranking_term(self, states: np.ndarray | torch.Tensor, check: bool = True) -> np.ndarray:
        """
        ``log p_RF(s')`` (zeros for methods without it).

        :param states: a batch of next states
        :param check: validate the batch (see :meth:`RewardModel.to_tensor`)
        """
        if self.ranker is None:
            return np.zeros(len(states), dtype=np.float32)
        return self._ranking(self.ranker.score(states, check=check))

    def disc_term(self, states: np.ndarray | torch.Tensor, check: bool = True) -> np.ndarray:
        """
        ``logit D(s')`` (``D(s')`` for ``gail``, ``log D(s')`` for ``vice``; zeros without a discriminator).

        :param states: a batch of next states
        :param check: validate the batch (see :meth:`RewardModel.to_tensor`)
        """
        if self.disc is None:
            return np.zeros(len(states), dtype=np.float32)
        return self._disc(self.disc.score(states, check=check))
