"""Episodes per second of Easy21 Q-learning: this project's loop against the EI339 report's loop.

The baseline re-implements the report's code (section 2.1-2.2): an ``Easy21`` class drawing each
card with ``np.random``, the dealer playing card by card, and a Q table in a Python dict keyed by
the state tuple, updated ``Q[s][a] = (1 - alpha) Q[s][a] + alpha (r + gamma max Q.get(s', (0,)))``.
Both run single process, same hyper-parameters, interleaved in one process; the median of
``--runs`` runs of each is reported with the ratio. The last printed line is one JSON object.

    python -m bench.easy21 [--runs 5] [--episodes 500000] [--baseline-episodes 20000]
"""
from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from collections.abc import Sequence

import numpy as np

from distirl.tabular.qlearning import QLearning, QLearningConfig


class ReportEasy21:
    """The report's environment: one ``np.random`` call per card value and colour."""

    def __init__(self, dealer_stick: int = 17) -> None:
        self.dealer_stick = dealer_stick

    def draw_card(self) -> tuple[int, str]:
        value = np.random.randint(1, 11)
        color = "black" if np.random.rand() < 2 / 3 else "red"
        return value, color

    def draw_one_card(self, score: int) -> int:
        value, color = self.draw_card()
        return score + value if color == "black" else score - value

    def dealer_turn(self, score: int) -> int:
        while not self.go_bust(score) and score < self.dealer_stick:
            score = self.draw_one_card(score)
        return score

    def go_bust(self, score: int) -> bool:
        return score < 1 or score > 21

    def step(self, state: tuple[int, int], action: int) -> tuple[tuple[int, int], int, bool]:
        dealer_score, player_score = state
        if action == 1:  # stick
            dealer_score = self.dealer_turn(dealer_score)
            terminal = True
            next_state = (dealer_score, player_score)
            if self.go_bust(dealer_score):
                reward = 1
            elif dealer_score == player_score:
                reward = 0
            else:
                reward = int((player_score - dealer_score) / np.abs(player_score - dealer_score))
        else:  # hit
            player_score = self.draw_one_card(player_score)
            next_state = (dealer_score, player_score)
            if self.go_bust(player_score):
                reward, terminal = -1, True
            else:
                reward, terminal = 0, False
        return next_state, reward, terminal


def report_qlearning(episodes: int, *, alpha: float, epsilon: float, gamma: float, seed: int) -> dict:
    """The report's Q-learning loop (without its per-step print), dict keyed by state."""
    np.random.seed(seed)
    game = ReportEasy21()
    Q = {(d, p): np.zeros(2) for d in np.arange(1, 11) for p in np.arange(1, 22)}
    Q = {(int(d), int(p)): v for (d, p), v in Q.items()}
    for _ in range(episodes):
        state = (np.random.randint(1, 11), np.random.randint(1, 11))
        terminal = False
        while not terminal:
            if np.random.rand() < epsilon:
                action = np.random.randint(2)
            else:
                action = np.argmax(Q[state])
            state_new, reward, terminal = game.step(state, action)
            Q[state][action] = (1 - alpha) * Q[state][action] + alpha * (
                reward + gamma * max(Q.get(state_new, (0,))))
            state = state_new
    return Q


def _time(fn, *args, **kwargs) -> float:
    t = time.perf_counter()
    fn(*args, **kwargs)
    return time.perf_counter() - t


def run(runs: int, episodes: int, baseline_episodes: int) -> dict:
    """Interleaved timings of both loops; medians and the ratio."""
    alpha, epsilon, gamma = 0.01, 0.008, 1.0  # the report's best TD run
    cfg = QLearningConfig(gamma=gamma, alpha=alpha, epsilon=epsilon)
    visits = QLearningConfig(alpha_schedule="visits", alpha_power=0.8, epsilon=0.5)  # configs/easy21_qlearning.yaml
    base, fast, shipped = [], [], []
    for r in range(runs):
        base.append(baseline_episodes / _time(report_qlearning, baseline_episodes, alpha=alpha, epsilon=epsilon,
                                               gamma=gamma, seed=r))
        fast.append(episodes / _time(QLearning(cfg, dealer_stick=17, seed=r).train, episodes))
        shipped.append(episodes / _time(QLearning(visits, dealer_stick=17, seed=r).train, episodes))
    b, f, s = statistics.median(base), statistics.median(fast), statistics.median(shipped)
    return {
        "bench": "easy21_qlearning_episodes_per_s",
        "baseline_report_dict_loop": round(b, 1),
        "vectorised_same_hyperparameters": round(f, 1),
        "vectorised_shipped_config": round(s, 1),
        "ratio": round(f / b, 2),
        "ratio_shipped_config": round(s / b, 2),
        "runs": runs,
        "episodes_per_run": episodes,
        "baseline_episodes_per_run": baseline_episodes,
        "all_baseline": [round(x, 1) for x in base],
        "all_vectorised": [round(x, 1) for x in fast],
        "machine": f"{platform.machine()} {platform.python_implementation()} {platform.python_version()}",
    }


def main(argv: Sequence[str] | None = None) -> dict:
    """Parse arguments, run, print the figures (JSON on the last line)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--episodes", type=int, default=500_000)
    p.add_argument("--baseline-episodes", type=int, default=20_000)
    a = p.parse_args(argv)
    out = run(a.runs, a.episodes, a.baseline_episodes)
    print(f"report loop {out['baseline_report_dict_loop']:.0f} ep/s, "
          f"vectorised {out['vectorised_same_hyperparameters']:.0f}"
          f" ep/s: {out['ratio']:.1f}x")
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
