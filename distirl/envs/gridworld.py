"""Seeded gridworld and objectworld generators with a hidden true reward, as tabular MDPs.

State index ``s = row * N + col``. Actions of the gridworld: 0 up, 1 down, 2 left, 3 right
(moving into a wall stays put); objectworld adds 4 = stay, as in Levine et al. (2011).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from distirl.envs.tabular_mdp import MDPError, TabularMDP

MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))


def grid_transitions(n: int, slip: float, n_actions: int = 4) -> np.ndarray:
    """``P[s, a, s']`` of an N x N grid: the chosen move with prob. 1 - slip, else a uniform move."""
    if n < 1:
        raise MDPError(f"grid size must be >= 1, got {n}")
    if not 0.0 <= slip <= 1.0:
        raise MDPError(f"slip must lie in [0, 1], got {slip}")
    if n_actions not in (4, 5):
        raise MDPError(f"n_actions must be 4 or 5, got {n_actions}")
    S = n * n
    move_to = np.zeros((S, n_actions), dtype=np.int64)
    for s in range(S):
        r, c = divmod(s, n)
        for a in range(n_actions):
            dr, dc = MOVES[a]
            rr, cc = r + dr, c + dc
            move_to[s, a] = rr * n + cc if 0 <= rr < n and 0 <= cc < n else s
    P = np.zeros((S, n_actions, S))
    for a in range(n_actions):
        P[np.arange(S), a, move_to[:, a]] += 1.0 - slip
        for b in range(n_actions):
            P[np.arange(S), a, move_to[:, b]] += slip / n_actions
    return P


def onehot_features(n_states: int) -> np.ndarray:
    """Identity features (S, S)."""
    return np.eye(n_states)


def coord_features(n: int) -> np.ndarray:
    """Per-cell indicator features of row and of column, (S, 2N)."""
    S = n * n
    phi = np.zeros((S, 2 * n))
    rows, cols = np.divmod(np.arange(S), n)
    phi[np.arange(S), rows] = 1.0
    phi[np.arange(S), n + cols] = 1.0
    return phi


def block_features(n: int, block: int) -> np.ndarray:
    """One indicator per ``block x block`` macrocell (Abbeel & Ng 2004, sec. 5.1), (S, ceil(N/b)^2)."""
    if block < 1:
        raise MDPError(f"block must be >= 1, got {block}")
    nb = -(-n // block)
    rows, cols = np.divmod(np.arange(n * n), n)
    phi = np.zeros((n * n, nb * nb))
    phi[np.arange(n * n), (rows // block) * nb + cols // block] = 1.0
    return phi


@dataclass(frozen=True)
class GridworldSpec:
    """An N x N gridworld with slip and rewards at chosen cells."""

    size: int = 16
    """Grid side N."""
    slip: float = 0.3
    """Probability that the move is replaced by a uniformly random one."""
    reward_cells: tuple[tuple[int, int, float], ...] = ((-1, -1, 1.0),)
    """(row, col, value) of rewarded cells; negative indices count from the far side."""
    discount: float = 0.9
    """Discount gamma."""
    horizon: int = 32
    """Trajectory length T."""
    features: str = "onehot"
    """'onehot' (S features), 'coords' (row and column indicators) or 'blocks' (macrocells)."""
    block: int = 4
    """Macrocell side for 'blocks' features and the 'random_blocks' reward."""
    reward: str = "cells"
    """'cells': rewards at ``reward_cells``; 'random_blocks': sparse random weights on macrocells
    (Abbeel & Ng 2004: each macrocell non-zero with probability ``density``, weights uniform, ||w*||_1 = 1)."""
    start: str = "uniform"
    """'uniform' over all cells or 'corner' (cell 0)."""
    seed: int = 0
    """Seed of the 'random_blocks' reward."""
    density: float = 0.1
    """Probability that a macrocell has a non-zero weight under 'random_blocks'."""


def gridworld(spec: GridworldSpec) -> TabularMDP:
    """Build the gridworld MDP with its hidden true reward."""
    n = spec.size
    S = n * n
    r = np.zeros(S)
    if spec.reward == "cells":
        for i, (row, col, val) in enumerate(spec.reward_cells):
            rr, cc = (row % n, col % n) if -n <= row < n and -n <= col < n else (None, None)
            if rr is None:
                raise MDPError(f"reward_cells[{i}] = ({row}, {col}) lies outside the {n} x {n} grid")
            r[rr * n + cc] = float(val)
    elif spec.reward == "random_blocks":
        blocks = block_features(n, spec.block)
        rng = np.random.default_rng(spec.seed)
        w = rng.random(blocks.shape[1]) * (rng.random(blocks.shape[1]) < spec.density)
        if not w.any():
            w[rng.integers(blocks.shape[1])] = 1.0
        r = blocks @ (w / w.sum())
    else:
        raise MDPError(f"reward must be 'cells' or 'random_blocks', got {spec.reward!r}")
    if spec.features == "onehot":
        phi = onehot_features(S)
    elif spec.features == "coords":
        phi = coord_features(n)
    elif spec.features == "blocks":
        phi = block_features(n, spec.block)
    else:
        raise MDPError(f"features must be 'onehot', 'coords' or 'blocks', got {spec.features!r}")
    if spec.start == "uniform":
        p0 = np.full(S, 1.0 / S)
    elif spec.start == "corner":
        p0 = np.zeros(S)
        p0[0] = 1.0
    else:
        raise MDPError(f"start must be 'uniform' or 'corner', got {spec.start!r}")
    return TabularMDP(P=grid_transitions(n, spec.slip, 4), features=phi, discount=spec.discount,
                      horizon=spec.horizon, p0=p0, true_reward=r)


@dataclass(frozen=True)
class ObjectworldSpec:
    """Objectworld of Levine, Popovic & Koltun (2011), 'Nonlinear IRL with Gaussian Processes'."""

    size: int = 16
    """Grid side N."""
    n_objects: int = 25
    """Number of objects placed on distinct random cells."""
    n_colours: int = 2
    """Number of colours C (inner and outer colour drawn from these)."""
    slip: float = 0.3
    """Probability that the move is replaced by a uniformly random one (the paper's 30% wind)."""
    discount: float = 0.9
    """Discount gamma."""
    horizon: int = 32
    """Trajectory length T."""
    features: str = "continuous"
    """'continuous': distance to the nearest object of each inner and outer colour (2C);
    'discrete': indicators 'distance < d' for d = 1..N (2CN)."""
    seed: int = 0
    """Seed of the object placement."""


def objectworld_layout(spec: ObjectworldSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Seeded objects: (cells (O,), inner colours (O,), outer colours (O,))."""
    n = spec.size
    if spec.n_objects < 1 or spec.n_objects > n * n:
        raise MDPError(f"n_objects must lie in [1, {n * n}], got {spec.n_objects}")
    if spec.n_colours < 2:
        raise MDPError(f"n_colours must be >= 2, got {spec.n_colours}")
    rng = np.random.default_rng(spec.seed)
    cells = rng.choice(n * n, size=spec.n_objects, replace=False)
    inner = rng.integers(spec.n_colours, size=spec.n_objects)
    outer = rng.integers(spec.n_colours, size=spec.n_objects)
    return cells, inner, outer


def _nearest_distance(n: int, cells: np.ndarray) -> np.ndarray:
    """Euclidean distance from every cell to the nearest of ``cells`` (inf when empty), (S,)."""
    S = n * n
    if len(cells) == 0:
        return np.full(S, np.inf)
    rows, cols = np.divmod(np.arange(S), n)
    orow, ocol = np.divmod(np.asarray(cells), n)
    d = np.hypot(rows[:, None] - orow[None, :], cols[:, None] - ocol[None, :])
    return d.min(axis=1)


def objectworld_reward(n: int, cells: np.ndarray, outer: np.ndarray) -> np.ndarray:
    """True reward: +1 within distance 3 of outer colour 0 and 2 of colour 1; -1 near 0 only; else 0."""
    d0 = _nearest_distance(n, cells[outer == 0])
    d1 = _nearest_distance(n, cells[outer == 1])
    near0 = d0 <= 3.0
    near1 = d1 <= 2.0
    return np.where(near0 & near1, 1.0, np.where(near0, -1.0, 0.0))


def objectworld_features(n: int, cells: np.ndarray, inner: np.ndarray, outer: np.ndarray,
                         n_colours: int, kind: str) -> np.ndarray:
    """Distance features to the nearest object of each inner and outer colour."""
    cap = float(n)  # a colour absent from the map is 'far'
    dists = []
    for colours in (inner, outer):
        for c in range(n_colours):
            dists.append(np.minimum(_nearest_distance(n, cells[colours == c]), cap))
    D = np.stack(dists, axis=1)
    if kind == "continuous":
        return D
    if kind == "discrete":
        thresholds = np.arange(1, n + 1)
        return (D[:, :, None] < thresholds[None, None, :]).reshape(n * n, -1).astype(np.float64)
    raise MDPError(f"objectworld features must be 'continuous' or 'discrete', got {kind!r}")


def objectworld(spec: ObjectworldSpec) -> TabularMDP:
    """Build the objectworld MDP (5 actions, uniform start) with its hidden true reward."""
    n = spec.size
    cells, inner, outer = objectworld_layout(spec)
    phi = objectworld_features(n, cells, inner, outer, spec.n_colours, spec.features)
    r = objectworld_reward(n, cells, outer)
    S = n * n
    return TabularMDP(P=grid_transitions(n, spec.slip, 5), features=phi, discount=spec.discount,
                      horizon=spec.horizon, p0=np.full(S, 1.0 / S), true_reward=r)


def cells_to_states(n: int, rows: Sequence[int], cols: Sequence[int]) -> np.ndarray:
    """State indices of (row, col) pairs, checked to lie on the N x N grid."""
    rows, cols = np.asarray(rows), np.asarray(cols)
    bad = (rows < 0) | (rows >= n) | (cols < 0) | (cols >= n)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise MDPError(f"cell index {i}: ({rows[i]}, {cols[i]}) lies outside the {n} x {n} grid")
    return rows * n + cols
