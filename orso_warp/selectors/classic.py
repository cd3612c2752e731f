"""Classic bandits over reward candidates: EXP3, UCB, explore-then-commit, epsilon-greedy, round
robin, and the Eureka-style naive baseline.

EXP3 and UCB measure their gains / bonus in the metric unit of :meth:`Selector.metric_scale` (the
metric's range unless ``scale="absolute"``); the others only compare means, so no unit enters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from orso_warp.selectors.base import Selector, check_count, check_scale


@dataclass
class EXP3Config:
    """Constants of EXP3."""

    eta: float = 0.1
    """Exploration mix and learning rate (Auer et al.'s gamma), in (0, 1]."""
    scale: str = "relative"
    """"relative": gains in units of the metric's range (declared, else observed); "absolute": raw."""

    def validate(self) -> None:
        """eta must be a probability mix weight."""
        if not 0 < self.eta <= 1:
            raise ValueError(f"eta must be in (0, 1], got {self.eta}")
        check_scale(self.scale)


class EXP3(Selector):
    """EXP3 with importance-weighted gains measured in units of the metric's range.

    Rule (orso.md): xhat_i = u / p_i, w_i <- w_i exp(eta xhat_i / K), p = (1-eta) w/sum(w) + eta/K;
    round robin first, then sample from p.

    Scale: task metrics come in arbitrary units and offsets (speed ~1, episode length 400..1000), so a
    raw gain makes eta meaningless (the authors' exp overflows and is clipped at 1e100). We feed EXP3
    x = (u - lo) / s, (lo, s) from :meth:`Selector.metric_scale` (the declared range, else the
    smallest finite utility seen and the range seen so far: x in [0, 1], EXP3's textbook reward
    range, invariant to affine changes of the metric); ``scale="absolute"`` feeds the raw u.
    So that past and present gains share units when lo/s move, we keep the raw sums
    S_i = sum pulls u / p_i and Z_i = sum pulls / p_i and form log w_i = eta (S_i - lo Z_i) / (K s)
    at use time; p is a softmax of log w, so no clip is needed. Retired arms get p = 0 and the eta
    floor is shared among live arms. Split mode draws every block of a step from the same p (the one
    at the step's first select); an update for ``pulls`` blocks counts as that many draws.

    With eta = 0.1 EXP3 learns slowly (log-weight gap grows by eta/K per step per unit of normalised
    gap), so it needs on the order of K / (eta * gap) steps to concentrate.
    """

    name = "exp3"
    Config = EXP3Config

    def __init__(self, num_arms: int, seed: int = 0, metric_range: tuple[float, float] | None = None,
                 **constants: Any) -> None:
        """See :class:`Selector`; constants are :class:`EXP3Config` fields."""
        super().__init__(num_arms, seed, metric_range, **constants)
        self._sum_u = np.zeros(self.num_arms)
        self._sum_n = np.zeros(self.num_arms)
        self._p_step: np.ndarray | None = None

    def probabilities(self) -> np.ndarray:
        """(K,) current sampling distribution p (zero on retired arms)."""
        eta, alive = self.cfg.eta, self._alive
        logw = self._logw()
        w = np.where(alive, np.exp(logw - logw[alive].max()), 0.0)
        return np.where(alive, (1.0 - eta) * w / w.sum() + eta / alive.sum(), 0.0)

    def _logw(self) -> np.ndarray:
        """(K,) log-weights eta * (importance-weighted gain in metric units) / K."""
        lo, s = self.metric_scale()
        return self.cfg.eta * (self._sum_u - lo * self._sum_n) / (self.num_arms * s)

    def _select(self, pending: np.ndarray) -> int:
        """Round robin (random order) until every live arm was played, then a draw from p."""
        if pending.sum() == 0 or self._p_step is None:
            self._p_step = self.probabilities()
        untried = self._untried(pending)
        if untried.any():
            return self._pick(untried)
        return int(self._rng.choice(self.num_arms, p=self._p_step))

    def _after_update(self, arm: int, utility: float, pulls: int) -> None:
        """Add the importance-weighted gain under the step's p."""
        if math.isnan(utility):
            return
        p = self._p_step if self._p_step is not None else self.probabilities()
        self._sum_u[arm] += pulls * utility / p[arm]
        self._sum_n[arm] += pulls / p[arm]

    def _on_retire(self, arm: int) -> None:
        """Drop the retired arm from the cached step distribution (renormalise the rest)."""
        if self._p_step is not None:
            q = self._p_step.copy()
            q[arm] = 0.0
            self._p_step = q / q.sum() if q.sum() > 0 else None

    def _extra_state(self) -> dict:
        """p and w normalised to max 1."""
        alive = self._alive
        if not alive.any():
            return {"p": np.zeros(self.num_arms).tolist(), "w": np.zeros(self.num_arms).tolist()}
        logw = self._logw()
        w = np.where(alive, np.exp(logw - logw[alive].max()), 0.0)
        return {"p": self.probabilities().tolist(), "w": w.tolist()}

    def _extra_state_dict(self) -> dict:
        """Raw gain sums and the cached step distribution."""
        return {
            "sum_u": self._sum_u.tolist(),
            "sum_n": self._sum_n.tolist(),
            "p_step": None if self._p_step is None else self._p_step.tolist(),
        }

    def _load_extra(self, extra: dict) -> None:
        """Restore gain sums and cached p."""
        self._sum_u = np.asarray(extra["sum_u"], dtype=np.float64)
        self._sum_n = np.asarray(extra["sum_n"], dtype=np.float64)
        self._p_step = None if extra["p_step"] is None else np.asarray(extra["p_step"], dtype=np.float64)


@dataclass
class UCBConfig:
    """Constants of UCB."""

    alpha: float = 1.0
    """Bonus multiplier, in metric units s (UCB1 with rewards in [0, 1] is alpha = 1 with s = 1)."""
    scale: str = "relative"
    """"relative": s = the metric's range (declared, else observed); "absolute": s = 1."""

    def validate(self) -> None:
        """alpha must be non-negative (0 is greedy)."""
        if not self.alpha >= 0:
            raise ValueError(f"alpha must be >= 0, got {self.alpha}")
        check_scale(self.scale)


class UCB(Selector):
    """UCB1: argmax mean_i + alpha s sqrt(2 ln t / n_i), t = pulls so far; untried arms first.

    s is the metric unit (:meth:`Selector.metric_scale`): with the metric's range as unit, alpha = 1
    is UCB1 for rewards in [0, 1].

    Pending blocks count as tentative pulls in both n_i and t, so a split step spreads over arms
    whose bonus would win after the earlier blocks.
    """

    name = "ucb"
    Config = UCBConfig

    def _select(self, pending: np.ndarray) -> int:
        """Untried (random order) first, then the highest upper confidence bound."""
        untried = self._untried(pending)
        if untried.any():
            return self._pick(untried)
        n = (self._count + pending).astype(np.float64)
        t = max(1.0, float(self._pulls.sum() + pending.sum()))
        # An arm whose pulls all gave NaN has n = 0: infinite bonus, it has told us nothing yet.
        width = np.sqrt(2.0 * math.log(t) / np.maximum(n, 1.0))
        bonus = np.where(n > 0, self.cfg.alpha * self.metric_scale()[1] * width, np.inf)
        with np.errstate(invalid="ignore"):  # a retired arm's -inf mean + inf bonus: masked out below
            ucb = self._mean + bonus
        return self._argmax_random(ucb, self._alive)


@dataclass
class ETCConfig:
    """Constants of explore-then-commit."""

    n_explore: int = 3
    """Pulls per arm in the exploration phase."""

    def validate(self) -> None:
        """At least one exploration pull per arm."""
        check_count("n_explore", self.n_explore)


class ETC(Selector):
    """Explore-then-commit: round robin until each live arm has n_explore pulls, then argmax mean forever.

    The commitment is made once, from the means when exploration really ends (pending blocks do
    not count; a tentative argmax is used for them); a retired committed arm triggers a recommit.
    """

    name = "etc"
    Config = ETCConfig

    def __init__(self, num_arms: int, seed: int = 0, metric_range: tuple[float, float] | None = None,
                 **constants: Any) -> None:
        """See :class:`Selector`; constants are :class:`ETCConfig` fields."""
        super().__init__(num_arms, seed, metric_range, **constants)
        self._committed = -1

    def _select(self, pending: np.ndarray) -> int:
        """Least-pulled live arm while exploring, else the committed arm."""
        alive, k = self._alive, self.cfg.n_explore
        if (self._pulls + pending)[alive].min() < k:
            return self._least_pulled(pending)
        if self._committed < 0 or self._retired[self._committed]:
            arm = self._argmax_random(self._mean, alive)
            if self._pulls[alive].min() < k:
                return arm  # exploration ends only once the pending blocks report back
            self._committed = arm
        return self._committed

    def _extra_state(self) -> dict:
        """The committed arm (-1 while exploring)."""
        return {"committed": self._committed}

    def _load_extra(self, extra: dict) -> None:
        """Restore the commitment."""
        self._committed = int(extra["committed"])


@dataclass
class EpsilonGreedyConfig:
    """Constants of epsilon-greedy."""

    eps: float = 0.1
    """Probability of a uniformly random live arm."""

    def validate(self) -> None:
        """eps is a probability."""
        if not 0 <= self.eps <= 1:
            raise ValueError(f"eps must be in [0, 1], got {self.eps}")


class EpsilonGreedy(Selector):
    """Untried arms first, then argmax mean with prob 1-eps, else a uniform live arm.

    Pending blocks only matter for the untried phase (a greedy rule has no count to spread by).
    """

    name = "eps_greedy"
    Config = EpsilonGreedyConfig

    def _select(self, pending: np.ndarray) -> int:
        """Untried first, then explore with probability eps, else exploit."""
        untried = self._untried(pending)
        if untried.any():
            return self._pick(untried)
        if self._rng.random() < self.cfg.eps:
            return self._pick(self._alive)
        return self._argmax_random(self._mean, self._alive)


class RoundRobin(Selector):
    """Cycle through live arms in index order (fewest pulls + pending first, lowest index on ties)."""

    name = "round_robin"

    def _select(self, pending: np.ndarray) -> int:
        """Lowest-index live arm with the fewest pulls, pending included."""
        load = np.where(self._alive, self._pulls + pending, np.iinfo(np.int64).max)
        return int(np.argmin(load))


@dataclass
class NaiveConfig:
    """Constants of the Eureka-style naive baseline."""

    steps_per_arm: int = 100
    """Pulls (selection-step blocks) per arm = one full training; 100 since a step is n_iters // 100."""

    def validate(self) -> None:
        """At least one pull per arm."""
        check_count("steps_per_arm", self.steps_per_arm)


class Naive(Selector):
    """Eureka-style: train arm 0 for steps_per_arm pulls, then arm 1, ...; then keep the best.

    Best = highest single-step utility seen (``default_rule = "paper"``: Eureka keeps the run with
    the best task score). A retired arm forfeits the rest of its turn. Pending blocks fill the
    current arm's turn before the next one.
    """

    name = "naive"
    Config = NaiveConfig
    default_rule = "paper"

    def _select(self, pending: np.ndarray) -> int:
        """The first live arm (index order) whose turn is not full, else the best arm."""
        load = self._pulls + pending
        for k in range(self.num_arms):
            if self._alive[k] and load[k] < self.cfg.steps_per_arm:
                return k
        best = self.best_arm()
        # Every live arm gave only NaN utilities: nothing to rank, keep spreading compute.
        return best if best is not None else self._least_pulled(pending)

    def _extra_state(self) -> dict:
        """Max utility per arm."""
        return {"max": self._max.tolist()}

    def _extra_state_dict(self) -> dict:
        """Max is already in the base state."""
        return {}
