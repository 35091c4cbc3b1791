"""Every-visit Monte Carlo control on Easy21 with step size 1/N(s, a).

After each episode, for every visit t: ``N(S_t, A_t) += 1``, ``Q(S_t, A_t) += (G_t - Q(S_t, A_t)) /
N(S_t, A_t)`` with ``G_t = gamma^(T - 1 - t) R_T`` (Easy21 pays only at the end). Sutton & Barto
(2018), section 5.3 (every-visit variant, incremental mean as in section 2.4); EI339 report, 2.3.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from distirl.tabular.control import TabularLearner, check_exploration


@dataclass(frozen=True)
class MonteCarloConfig:
    """Every-visit Monte Carlo control hyper-parameters (the step size is always 1/N(s, a))."""

    gamma: float = 1.0
    """Discount factor in (0, 1]."""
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


class MonteCarloControl(TabularLearner):
    """Every-visit MC control over flat lists; the dealer's play comes pre-drawn in chunks."""

    def __init__(self, cfg: MonteCarloConfig, *, dealer_stick: int, seed: int, chunk: int = 65_536) -> None:
        super().__init__(dealer_stick=dealer_stick, seed=seed, chunk=chunk, init_q=cfg.init_q)
        self.cfg = cfg

    def _run(self, dealer: list[int], player: list[int], final: list[int]) -> int:
        cfg = self.cfg
        gamma, eps0, n0 = cfg.gamma, cfg.epsilon, cfg.epsilon_n0
        visit_eps = cfg.epsilon_schedule == "visits"
        qh, qs, nh, ns = self.q_hit, self.q_stick, self.n_hit, self.n_stick
        u, coin, card = self._pool
        j, L = self._j, len(u)
        total_r = 0
        steps = 0
        for e in range(len(dealer)):
            p = player[e]
            s = (dealer[e] - 1) * 21 + p - 1
            hits: list[int] = []  # states where the player hit, in order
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
                if a == 1:
                    f = final[e]
                    r = 1 if (f == 0 or f < p) else (0 if f == p else -1)
                    n = ns[s] + 1
                    ns[s] = n
                    qs[s] += (r - qs[s]) / n
                    g = r * gamma
                    break
                hits.append(s)
                p += c
                if p < 1 or p > 21:
                    r = -1
                    g = -1.0
                    break
                s += c
            # hits were visited before the terminal step: G_t = gamma^(T-1-t) r, newest first
            for t in range(len(hits) - 1, -1, -1):
                x = hits[t]
                n = nh[x] + 1
                nh[x] = n
                qh[x] += (g - qh[x]) / n
                g *= gamma
            total_r += r
            steps += len(hits) + (1 if a == 1 else 0)
        self._j = j
        self.steps += steps
        return total_r
