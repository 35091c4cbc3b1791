"""Easy21 (Silver's UCL assignment, as played in the EI339 report) with its exact model.

Rules: an infinite deck of cards valued 1-10 uniformly; a black card (probability 2/3) adds its
value, a red card (1/3) subtracts it. Player and dealer both start with one black card. The player
hits (action 0) or sticks (action 1); a sum below 1 or above 21 busts. After the player sticks the
dealer hits while its sum is below ``dealer_stick`` and sticks from there. Reward +1 / 0 / -1 at
the end. Reference: D. Silver, "Easy21 assignment", UCL RL course (2015); EI339 report, section 2.1.

The model over the 10 x 21 live states (dealer's first card, player's sum) is exact: the dealer's
outcome distribution is the absorption distribution of its Markov chain over sums (a linear solve,
since red cards make the chain cyclic), so dynamic programming needs no sampling.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from distirl.config import ConfigError

HIT, STICK = 0, 1
N_DEALER = 10
"""Dealer first-card values 1..10."""
N_PLAYER = 21
"""Live player sums 1..21."""
N_STATES = N_DEALER * N_PLAYER
N_ACTIONS = 2
P_BLACK = 2.0 / 3.0
STICK_MIN, STICK_MAX = 1, 21
"""Allowed range of ``dealer_stick``."""
BUST = 0
"""Index of "bust" in a dealer outcome distribution (indices 1..21 are final sums)."""


def check_dealer_stick(dealer_stick: Any, key: str = "dealer_stick") -> int:
    """Return ``dealer_stick`` if it is an integer in [1, 21]; a ConfigError naming ``key`` otherwise."""
    if isinstance(dealer_stick, bool) or not isinstance(dealer_stick, (int, np.integer)):
        raise ConfigError(f"{key} must be an integer in [{STICK_MIN}, {STICK_MAX}], got {dealer_stick!r}")
    if not STICK_MIN <= int(dealer_stick) <= STICK_MAX:
        raise ConfigError(f"{key} must be in [{STICK_MIN}, {STICK_MAX}], got {dealer_stick}")
    return int(dealer_stick)


def card_deltas() -> tuple[np.ndarray, np.ndarray]:
    """Signed card values (-10..-1, 1..10) and their probabilities (red 1/30 each, black 2/30 each)."""
    values = np.arange(1, 11)
    deltas = np.concatenate([-values[::-1], values])
    probs = np.concatenate([np.full(10, (1 - P_BLACK) / 10), np.full(10, P_BLACK / 10)])
    return deltas, probs


def state_index(dealer: int, player: int) -> int:
    """Flat index of live state (dealer first card 1..10, player sum 1..21)."""
    return (dealer - 1) * N_PLAYER + (player - 1)


@cache
def _dealer_final(dealer_stick: int) -> np.ndarray:
    deltas, probs = card_deltas()
    out = np.zeros((N_PLAYER, N_PLAYER + 1))
    for s in range(dealer_stick, N_PLAYER + 1):
        out[s - 1, s] = 1.0
    n = dealer_stick - 1  # transient sums 1..n (the dealer hits there)
    if n > 0:
        # x[s] = sum_c p_c x[s + c]; absorbing targets are bust and the sticking sums.
        T = np.zeros((n, n))
        B = np.zeros((n, N_PLAYER + 1))
        for s in range(1, n + 1):
            for c, p in zip(deltas, probs):
                t = s + int(c)
                if t < 1 or t > N_PLAYER:
                    B[s - 1, BUST] += p
                elif t <= n:
                    T[s - 1, t - 1] += p
                else:
                    B[s - 1, t] += p
        out[:n] = np.linalg.solve(np.eye(n) - T, B)
    out.setflags(write=False)
    return out


def dealer_final_distribution(dealer_stick: int) -> np.ndarray:
    """``D[s - 1, k]``: probability the dealer, now at sum s (1..21), ends at sum k (k = 0: bust)."""
    return _dealer_final(check_dealer_stick(dealer_stick))


def stick_outcomes(dealer_stick: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Win, draw and loss probabilities of sticking, each ``(10, 21)`` over (dealer card, player sum)."""
    D = dealer_final_distribution(dealer_stick)[:N_DEALER]  # dealer's first card is its sum
    cum = np.cumsum(D[:, 1:], axis=1)  # cum[:, k-1] = P(final in 1..k)
    win = np.empty((N_DEALER, N_PLAYER))
    draw = np.empty((N_DEALER, N_PLAYER))
    for p in range(1, N_PLAYER + 1):
        below = cum[:, p - 2] if p >= 2 else np.zeros(N_DEALER)
        win[:, p - 1] = D[:, BUST] + below
        draw[:, p - 1] = D[:, p]
    loss = 1.0 - win - draw
    return win, draw, loss


@dataclass(frozen=True)
class Easy21Model:
    """Exact tabular model over the 210 live states; probability mass missing from ``P`` ends the game."""

    dealer_stick: int
    """The dealer sticks from this sum."""
    P: np.ndarray
    """``(S, A, S)`` transition probabilities between live states (S = 210, A = 2)."""
    R: np.ndarray
    """``(S, A)`` expected immediate reward."""
    W: np.ndarray
    """``(S, A)`` probability that this step ends the game with a win (+1)."""
    start: np.ndarray
    """``(S,)`` start distribution: dealer and player first cards uniform in 1..10."""
    block_size: int = N_PLAYER
    """``P`` is block-diagonal in blocks of this many states (the dealer's card never changes)."""

    def __post_init__(self) -> None:
        S, A = N_STATES, N_ACTIONS
        for name, arr, shape in (("P", self.P, (S, A, S)), ("R", self.R, (S, A)), ("W", self.W, (S, A)),
                                 ("start", self.start, (S,))):
            if arr.shape != shape:
                raise ValueError(f"Easy21Model.{name}: expected shape {shape}, got {arr.shape}")
        if not np.isclose(self.start.sum(), 1.0):
            raise ValueError(f"Easy21Model.start sums to {self.start.sum()}, not 1")


@cache
def _model(dealer_stick: int) -> Easy21Model:
    deltas, probs = card_deltas()
    P = np.zeros((N_STATES, N_ACTIONS, N_STATES))
    R = np.zeros((N_STATES, N_ACTIONS))
    W = np.zeros((N_STATES, N_ACTIONS))
    win, draw, loss = stick_outcomes(dealer_stick)
    for d in range(1, N_DEALER + 1):
        for p in range(1, N_PLAYER + 1):
            s = state_index(d, p)
            for c, q in zip(deltas, probs):
                t = p + int(c)
                if 1 <= t <= N_PLAYER:
                    P[s, HIT, state_index(d, t)] += q
                else:
                    R[s, HIT] -= q
            R[s, STICK] = win[d - 1, p - 1] - loss[d - 1, p - 1]
            W[s, STICK] = win[d - 1, p - 1]
    start = np.zeros(N_STATES)
    for d in range(1, 11):
        for p in range(1, 11):
            start[state_index(d, p)] = 1.0 / 100
    for arr in (P, R, W, start):
        arr.setflags(write=False)
    return Easy21Model(dealer_stick=dealer_stick, P=P, R=R, W=W, start=start)


def easy21_model(dealer_stick: int = 17) -> Easy21Model:
    """The exact model of Easy21 with the dealer sticking from ``dealer_stick`` (cached, read-only)."""
    return _model(check_dealer_stick(dealer_stick))


class Easy21Env(gymnasium.Env):
    """Easy21 as a gymnasium environment; observation ``(dealer_first_card, player_sum)``.

    After a player bust the observation's player sum is 0 (the true sum is ``info["player_sum"]``);
    after a stick ``info["dealer_sum"]`` holds the dealer's final sum. ``reset(options={"state":
    (d, p)})`` starts from a chosen live state instead of the random deal.
    """

    metadata = {"render_modes": []}

    def __init__(self, dealer_stick: int = 17, render_mode: str | None = None) -> None:
        self.dealer_stick = check_dealer_stick(dealer_stick)
        self.render_mode = render_mode
        self.observation_space = spaces.MultiDiscrete([N_DEALER + 1, N_PLAYER + 1])
        self.action_space = spaces.Discrete(N_ACTIONS)
        self._dealer = 0
        self._player = 0
        self._done = True

    @property
    def model(self) -> Easy21Model:
        """Exact transition and reward model of this variant."""
        return easy21_model(self.dealer_stick)

    def _card(self) -> int:
        value = int(self.np_random.integers(1, 11))
        return value if self.np_random.random() < P_BLACK else -value

    def _obs(self, player: int) -> np.ndarray:
        return np.array([self._dealer, player], dtype=np.int64)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        state = (options or {}).get("state")
        if state is not None:
            d, p = (int(x) for x in state)
            if not (1 <= d <= N_DEALER and 1 <= p <= N_PLAYER):
                raise ValueError(f"reset options['state'] = {state!r}: dealer must be in 1..10, player in 1..21")
            self._dealer, self._player = d, p
        else:
            self._dealer = int(self.np_random.integers(1, 11))
            self._player = int(self.np_random.integers(1, 11))
        self._done = False
        return self._obs(self._player), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self._done:
            raise RuntimeError("Easy21Env.step called on a finished game; call reset() first")
        if not self.action_space.contains(action):
            raise ValueError(f"Easy21Env.step: action {action!r} is not 0 (hit) or 1 (stick)")
        if int(action) == HIT:
            self._player += self._card()
            if 1 <= self._player <= N_PLAYER:
                return self._obs(self._player), 0.0, False, False, {}
            self._done = True
            return self._obs(0), -1.0, True, False, {"player_sum": self._player}
        dealer = self._dealer
        while 1 <= dealer < self.dealer_stick:
            dealer += self._card()
        self._done = True
        if dealer < 1 or dealer > N_PLAYER or dealer < self._player:
            reward = 1.0
        elif dealer == self._player:
            reward = 0.0
        else:
            reward = -1.0
        return self._obs(self._player), reward, True, False, {"dealer_sum": dealer, "player_sum": self._player}
