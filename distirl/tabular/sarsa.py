"""SARSA(lambda) on Easy21 with eligibility traces (accumulating or replacing).

``delta = R + gamma Q(S', A') - Q(S, A)``; ``e(S, A) += 1`` (or ``= 1``); for every traced pair
``Q += alpha delta e`` and ``e *= gamma lambda``. Sutton & Barto (2018), section 12.7. Traces
are kept only for the pairs visited in the current episode, which is exact since all others are 0.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from distirl.config import ConfigError
from distirl.tabular.control import TabularLearner, check_exploration, check_step_size


@dataclass(frozen=True)
class SarsaLambdaConfig:
    """SARSA(lambda) hyper-parameters."""

    gamma: float = 1.0
    """Discount factor in (0, 1]."""
    lam: float = 0.5
    """Trace decay lambda in [0, 1]."""
    trace: Literal["accumulating", "replacing"] = "accumulating"
    """How a revisited pair's trace is bumped: ``+= 1`` or ``= 1``."""
    alpha: float = 0.05
    """Constant step size (used when ``alpha_schedule`` is constant)."""
    alpha_schedule: Literal["constant", "visits"] = "visits"
    """``constant``: alpha; ``visits``: ``N(s, a)^-alpha_power`` per updated pair."""
    alpha_power: float = 1.0
    """Exponent of the visit-count step size, in (0.5, 1]."""
    epsilon: float = 0.05
    """Constant exploration probability (used when ``epsilon_schedule`` is constant)."""
    epsilon_schedule: Literal["constant", "visits"] = "visits"
    """``constant``: epsilon; ``visits``: ``epsilon_n0 / (epsilon_n0 + N(s))`` (GLIE)."""
    epsilon_n0: float = 100.0
    """N0 of the visit-count exploration schedule."""
    init_q: float = 0.0
    """Initial action value."""

    def __post_init__(self) -> None:
        check_exploration(self)
        check_step_size(self)
        if not 0.0 <= self.lam <= 1.0:
            raise ConfigError(f"lam must be in [0, 1], got {self.lam}")


class SarsaLambda(TabularLearner):
    """SARSA(lambda) over flat lists; the dealer's play comes pre-drawn in chunks."""

    def __init__(self, cfg: SarsaLambdaConfig, *, dealer_stick: int, seed: int, chunk: int = 65_536) -> None:
        super().__init__(dealer_stick=dealer_stick, seed=seed, chunk=chunk, init_q=cfg.init_q)
        self.cfg = cfg

    def _run(self, dealer: list[int], player: list[int], final: list[int]) -> int:
        cfg = self.cfg
        gamma, alpha0, power, decay = cfg.gamma, cfg.alpha, cfg.alpha_power, cfg.gamma * cfg.lam
        eps0, n0 = cfg.epsilon, cfg.epsilon_n0
        visit_alpha = cfg.alpha_schedule == "visits"
        visit_eps = cfg.epsilon_schedule == "visits"
        replacing = cfg.trace == "replacing"
        q = (self.q_hit, self.q_stick)
        n = (self.n_hit, self.n_stick)
        u, coin, card = self._pool
        j, L = self._j, len(u)
        total_r = 0
        steps = 0
        for e in range(len(dealer)):
            p = player[e]
            s = (dealer[e] - 1) * 21 + p - 1
            if j == L:
                u, coin, card = self._pool = self.deals.steps()
                j = 0
            eps = n0 / (n0 + n[0][s] + n[1][s]) if visit_eps else eps0
            a = coin[j] if u[j] < eps else (0 if q[0][s] >= q[1][s] else 1)
            j += 1
            traced: list[tuple[int, int]] = []
            traces: list[float] = []
            while True:
                steps += 1
                n[a][s] += 1
                pair = (a, s)
                if replacing and pair in traced:
                    traces[traced.index(pair)] = 1.0
                else:
                    traced.append(pair)
                    traces.append(1.0)
                if a == 1:
                    f = final[e]
                    r = 1 if (f == 0 or f < p) else (0 if f == p else -1)
                    delta = r - q[1][s]
                    done = True
                else:
                    if j == L:
                        u, coin, card = self._pool = self.deals.steps()
                        j = 0
                    p += card[j]
                    if p < 1 or p > 21:
                        r = -1
                        delta = -1 - q[0][s]
                        done = True
                        j += 1
                    else:
                        s2 = s + card[j]
                        eps = n0 / (n0 + n[0][s2] + n[1][s2]) if visit_eps else eps0
                        a2 = coin[j] if u[j] < eps else (0 if q[0][s2] >= q[1][s2] else 1)
                        j += 1
                        delta = gamma * q[a2][s2] - q[0][s]
                        done = False
                for i, (ta, ts) in enumerate(traced):
                    alpha = n[ta][ts] ** -power if visit_alpha else alpha0
                    q[ta][ts] += alpha * delta * traces[i]
                    traces[i] *= decay
                if done:
                    total_r += r
                    break
                s, a = s2, a2
        self._j = j
        self.steps += steps
        return total_r
