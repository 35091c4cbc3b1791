"""Tabular Q-learning on Easy21 with epsilon-greedy exploration.

``Q(S, A) <- Q(S, A) + alpha [R + gamma max_a Q(S', a) - Q(S, A)]`` (Watkins 1989; Sutton & Barto
2018, eq. 6.8). Step size constant or ``N(s, a)^-alpha_power``; epsilon constant or
``N0 / (N0 + N(s))``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from distirl.tabular.control import TabularLearner, check_exploration, check_step_size


@dataclass(frozen=True)
class QLearningConfig:
    """Q-learning hyper-parameters."""

    gamma: float = 1.0
    """Discount factor in (0, 1]."""
    alpha: float = 0.05
    """Constant step size (used when ``alpha_schedule`` is constant)."""
    alpha_schedule: Literal["constant", "visits"] = "constant"
    """``constant``: alpha; ``visits``: ``N(s, a)^-alpha_power``."""
    alpha_power: float = 1.0
    """Exponent of the visit-count step size, in (0.5, 1]."""
    epsilon: float = 0.05
    """Constant exploration probability (used when ``epsilon_schedule`` is constant)."""
    epsilon_schedule: Literal["constant", "visits"] = "constant"
    """``constant``: epsilon; ``visits``: ``epsilon_n0 / (epsilon_n0 + N(s))``."""
    epsilon_n0: float = 100.0
    """N0 of the visit-count exploration schedule."""
    init_q: float = 0.0
    """Initial action value."""

    def __post_init__(self) -> None:
        check_exploration(self)
        check_step_size(self)


class QLearning(TabularLearner):
    """Q-learning over flat lists; the dealer's play and all coins come pre-drawn in chunks."""

    def __init__(self, cfg: QLearningConfig, *, dealer_stick: int, seed: int, chunk: int = 65_536) -> None:
        super().__init__(dealer_stick=dealer_stick, seed=seed, chunk=chunk, init_q=cfg.init_q)
        self.cfg = cfg

    def _run(self, dealer: list[int], player: list[int], final: list[int]) -> int:
        cfg = self.cfg
        gamma, alpha0, power = cfg.gamma, cfg.alpha, cfg.alpha_power
        eps0, n0 = cfg.epsilon, cfg.epsilon_n0
        visit_alpha = cfg.alpha_schedule == "visits"
        visit_eps = cfg.epsilon_schedule == "visits"
        qh, qs, nh, ns = self.q_hit, self.q_stick, self.n_hit, self.n_stick
        u, coin, card = self._pool
        j, L = self._j, len(u)
        total_r = 0
        steps = 0
        for e in range(len(dealer)):
            p = player[e]
            s = (dealer[e] - 1) * 21 + p - 1
            while True:
                if j == L:
                    u, coin, card = self._pool = self.deals.steps()
                    j = 0
                eps = n0 / (n0 + nh[s] + ns[s]) if visit_eps else eps0
                if u[j] < eps:
                    a = coin[j]
                else:
                    a = 0 if qh[s] >= qs[s] else 1
                c = card[j]
                j += 1
                steps += 1
                if a == 1:  # stick: the dealer's final sum was drawn up front
                    f = final[e]
                    r = 1 if (f == 0 or f < p) else (0 if f == p else -1)
                    n = ns[s] + 1
                    ns[s] = n
                    alpha = n ** -power if visit_alpha else alpha0
                    qs[s] += alpha * (r - qs[s])
                    total_r += r
                    break
                n = nh[s] + 1
                nh[s] = n
                alpha = n ** -power if visit_alpha else alpha0
                p += c
                if p < 1 or p > 21:  # bust
                    qh[s] += alpha * (-1 - qh[s])
                    total_r -= 1
                    break
                s2 = s + c
                b = qh[s2] if qh[s2] >= qs[s2] else qs[s2]
                qh[s] += alpha * (gamma * b - qh[s])
                s = s2
        self._j = j
        self.steps += steps
        return total_r
