"""Vectorised Easy21 card draws for the tabular learners: random numbers pre-drawn in chunks.

The deck is infinite, so the dealer's cards are independent of the player's: the dealer's whole
play for a chunk of episodes is simulated up front with numpy (one vector step per card), and the
Python learning loop only reads the player's cards and the exploration coins from flat lists.
"""
from __future__ import annotations

import numpy as np

from distirl.envs.easy21 import N_PLAYER, P_BLACK, check_dealer_stick


def signed_cards(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` Easy21 draws: value uniform in 1..10, positive (black) with probability 2/3."""
    values = rng.integers(1, 11, size=n)
    return np.where(rng.random(n) < P_BLACK, values, -values)


def dealer_play(first: np.ndarray, dealer_stick: int, rng: np.random.Generator) -> np.ndarray:
    """Final dealer sums for a batch of first cards (0 where the dealer busts); it hits below ``dealer_stick``."""
    s = np.asarray(first, dtype=np.int64).copy()
    active = np.nonzero(s < dealer_stick)[0]
    while active.size:
        s[active] += signed_cards(rng, active.size)
        sa = s[active]
        active = active[(sa >= 1) & (sa < dealer_stick)]
    s[(s < 1) | (s > N_PLAYER)] = 0
    return s


class Easy21Deals:
    """Source of pre-drawn randomness for Easy21 episodes, refilled a chunk at a time."""

    def __init__(self, *, dealer_stick: int, seed: int, chunk: int = 65_536) -> None:
        if chunk < 1:
            raise ValueError(f"chunk must be >= 1, got {chunk}")
        self.dealer_stick = check_dealer_stick(dealer_stick)
        self.rng = np.random.default_rng(seed)
        self.chunk = chunk

    def starts(self, n: int) -> tuple[list[int], list[int], list[int]]:
        """For ``n`` episodes: dealer first cards, player first cards, dealer final sums (0 = bust)."""
        dealer = self.rng.integers(1, 11, size=n)
        player = self.rng.integers(1, 11, size=n)
        final = dealer_play(dealer, self.dealer_stick, self.rng)
        return dealer.tolist(), player.tolist(), final.tolist()

    def steps(self) -> tuple[list[float], list[int], list[int]]:
        """One chunk of per-step randomness: exploration uniforms, random actions, player cards."""
        n = self.chunk
        return self.rng.random(n).tolist(), self.rng.integers(0, 2, size=n).tolist(), signed_cards(self.rng, n).tolist()
