"""MountainCar-v0 on the IRL seeds' 20 x 20 (position x velocity) grid.

- Discretisation as in the seed: ``s = position_idx + velocity_idx * 20``; state 400 is an absorbing
  goal state that every terminating transition enters.
- A tabular MDP whose ``P`` is estimated from samples of the real environment: for each cell and
  action, start states drawn uniformly in the cell are stepped once with the real dynamics.
- A scripted energy-pumping expert (push in the direction of the velocity) recording demonstrations
  of ``(position, velocity, action)`` in the seed's layout, ``(20, 130, 3)``.

Record the committed demonstrations with
``python -m distirl.envs.mountaincar record --out data/demos/mountaincar_expert.npz``.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from distirl.envs.tabular_mdp import MDPError, TabularMDP

N_BINS = 20
POS_LOW, POS_HIGH = -1.2, 0.6
VEL_LOW, VEL_HIGH = -0.07, 0.07
N_CELLS = N_BINS * N_BINS
GOAL = N_CELLS
N_STATES = N_CELLS + 1
N_ACTIONS = 3
DEMO_SHAPE = (20, 130, 3)


def cell_width() -> tuple[float, float]:
    """Width of one cell in position and velocity."""
    return (POS_HIGH - POS_LOW) / N_BINS, (VEL_HIGH - VEL_LOW) / N_BINS


def discretise(obs: np.ndarray, *, name: str = "obs", tol: float = 1e-6) -> np.ndarray:
    """Cell index of (..., 2) observations; values outside the grid raise naming the array and index."""
    obs = np.asarray(obs, dtype=np.float64)
    if obs.shape[-1] != 2:
        raise MDPError(f"array '{name}' must end in (position, velocity), got shape {obs.shape}")
    pos, vel = obs[..., 0], obs[..., 1]
    bad = ~((pos >= POS_LOW - tol) & (pos <= POS_HIGH + tol) & (vel >= VEL_LOW - tol) & (vel <= VEL_HIGH + tol))
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise MDPError(f"array '{name}' index {idx}: (position, velocity) = ({pos[idx]:.4g}, {vel[idx]:.4g}) "
                       f"lies outside the grid [{POS_LOW}, {POS_HIGH}] x [{VEL_LOW}, {VEL_HIGH}]")
    dp, dv = cell_width()
    pi = np.clip(((pos - POS_LOW) / dp).astype(np.int64), 0, N_BINS - 1)
    vi = np.clip(((vel - VEL_LOW) / dv).astype(np.int64), 0, N_BINS - 1)
    return pi + vi * N_BINS


def cell_centres() -> np.ndarray:
    """(400, 2) centre (position, velocity) of every cell, in state-index order."""
    dp, dv = cell_width()
    s = np.arange(N_CELLS)
    return np.stack([POS_LOW + (s % N_BINS + 0.5) * dp, VEL_LOW + (s // N_BINS + 0.5) * dv], axis=1)


def mountaincar_features(kind: str, n_rbf: int = 5) -> np.ndarray:
    """Features over the 401 states: 'onehot' (401) or 'rbf' (n_rbf^2 Gaussians + a goal indicator)."""
    if kind == "onehot":
        return np.eye(N_STATES)
    if kind == "rbf":
        c = cell_centres()
        z = (c - [POS_LOW, VEL_LOW]) / [POS_HIGH - POS_LOW, VEL_HIGH - VEL_LOW]  # in [0, 1]^2
        g = np.linspace(0, 1, n_rbf)
        mu = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
        sigma = 1.0 / (n_rbf - 1)
        phi = np.exp(-((z[:, None, :] - mu[None]) ** 2).sum(-1) / (2 * sigma ** 2))
        out = np.zeros((N_STATES, phi.shape[1] + 1))
        out[:N_CELLS, :-1] = phi
        out[GOAL, -1] = 1.0
        return out
    raise MDPError(f"mountaincar features must be 'onehot' or 'rbf', got {kind!r}")


def _make_env(seed: int | None = None):
    import gymnasium

    env = gymnasium.make("MountainCar-v0")
    if seed is not None:
        env.reset(seed=seed)
    return env


def sample_cell_transitions(cells: Sequence[int], samples_per_cell: int, seed: int) -> np.ndarray:
    """Counts ``C[i, a, s']`` from stepping the real env from uniform points of ``cells[i]``; seeded per cell."""
    env = _make_env(seed)
    raw = env.unwrapped
    dp, dv = cell_width()
    counts = np.zeros((len(cells), N_ACTIONS, N_STATES))
    for i, s in enumerate(cells):
        rng = np.random.default_rng([seed, int(s)])  # per-cell stream: any split of cells agrees
        p_lo, v_lo = POS_LOW + (s % N_BINS) * dp, VEL_LOW + (s // N_BINS) * dv
        for a in range(N_ACTIONS):
            for _ in range(samples_per_cell):
                raw.state = np.array([p_lo + rng.random() * dp, v_lo + rng.random() * dv])
                obs, _, terminated, _, _ = raw.step(a)
                counts[i, a, GOAL if terminated else int(discretise(obs))] += 1
    env.close()
    return counts


def reset_distribution(n: int, seed: int) -> np.ndarray:
    """Empirical p0 over the 401 states from ``n`` resets of the real env."""
    env = _make_env()
    cells = [int(discretise(env.reset(seed=seed + i)[0])) for i in range(n)]
    env.close()
    return np.bincount(cells, minlength=N_STATES) / n


@dataclass(frozen=True)
class MountainCarSpec:
    """How to build the tabular MountainCar model."""

    samples_per_cell: int = 50
    """Real-env transitions sampled per (cell, action)."""
    features: str = "onehot"
    """'onehot' or 'rbf'."""
    n_rbf: int = 5
    """RBF centres per dimension for 'rbf'."""
    discount: float = 0.99
    """Discount gamma (the seed's 0.99)."""
    horizon: int = 130
    """Trajectory length T (the seed's demonstration length)."""
    seed: int = 0
    """Seed of the sampled start points and resets."""


def mdp_from_counts(counts: np.ndarray, p0: np.ndarray, spec: MountainCarSpec) -> TabularMDP:
    """Normalise transition counts (400, 3, 401) into the MDP; the goal is absorbing, reward -1 per step."""
    P = np.zeros((N_STATES, N_ACTIONS, N_STATES))
    tot = counts.sum(axis=2, keepdims=True)
    if np.any(tot == 0):
        raise MDPError("array 'counts' has a (cell, action) with no samples")
    P[:N_CELLS] = counts / tot
    P[GOAL, :, GOAL] = 1.0
    r = np.full(N_STATES, -1.0)
    r[GOAL] = 0.0
    return TabularMDP(P=P, features=mountaincar_features(spec.features, spec.n_rbf), discount=spec.discount,
                      horizon=spec.horizon, p0=p0, true_reward=r)


def estimate_mountaincar_mdp(spec: MountainCarSpec) -> TabularMDP:
    """Serial estimate of the tabular model from the real environment."""
    counts = sample_cell_transitions(range(N_CELLS), spec.samples_per_cell, spec.seed)
    return mdp_from_counts(counts, reset_distribution(1000, spec.seed), spec)


def energy_pumping_action(obs: np.ndarray) -> int:
    """Scripted expert: push right when moving right (or at rest), left otherwise."""
    return 2 if obs[1] >= 0 else 0


def record_expert_demos(n: int = DEMO_SHAPE[0], length: int = DEMO_SHAPE[1],
                        seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Record (n, length, 3) rows of (position, velocity, action taken there), the episode lengths and
    returns. After the goal the rows repeat the terminal observation with action 1 (no push)."""
    env = _make_env()
    demos = np.zeros((n, length, 3))
    lengths = np.zeros(n, dtype=np.int64)
    returns = np.zeros(n)
    for i in range(n):
        obs, _ = env.reset(seed=seed + i)
        t, done = 0, False
        while not done and t < length:
            a = energy_pumping_action(obs)
            demos[i, t] = (obs[0], obs[1], a)
            obs, r, terminated, truncated, _ = env.step(a)
            returns[i] += r
            done = terminated or truncated
            t += 1
        lengths[i] = t
        demos[i, t:] = (obs[0], obs[1], 1)
    env.close()
    return demos, lengths, returns


def load_expert_demos(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read ``demos`` (M, T, 3) and ``lengths`` (M,), validated (:func:`load_expert_file`; ``returns`` optional)."""
    demos, lengths, _ = load_expert_file(path, need_returns=False)
    return demos, lengths


def load_expert_file(path: str | Path, *, need_returns: bool = True
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Read and validate a file of :func:`main`'s ``record``: ``demos`` (M, T, 3) real (position, velocity,
    action) rows inside the grid, with actions in {0, 1, 2}; ``lengths`` (M,) integers in [0, T]; ``returns`` (M,)
    finite reals (None when absent and not ``need_returns``). Read without unpickling; an MDPError names the file
    and the array otherwise."""
    from distirl.data.demos import read_npz

    p = Path(path)
    if not p.is_file():
        raise MDPError(f"demonstration file not found: {p}")
    z = read_npz(p, "not a MountainCar demonstrations .npz (arrays demos, lengths, returns of "
                 "`python -m distirl.envs.mountaincar record`)", exc_type=MDPError,
                 keys=("demos", "lengths", "returns"))
    if "demos" not in z or "lengths" not in z:
        raise MDPError(f"{p}: expected arrays 'demos' and 'lengths', found {sorted(z)}")
    demos, lengths, returns = z["demos"], z["lengths"], z.get("returns")
    if demos.ndim != 3 or demos.shape[2] != 3:
        raise MDPError(f"{p}: array 'demos' must have shape (M, T, 3), got {demos.shape}")
    if lengths.shape != (demos.shape[0],):
        raise MDPError(f"{p}: array 'lengths' must have shape ({demos.shape[0]},), got {lengths.shape}")
    if demos.dtype.kind not in "fiu":
        raise MDPError(f"{p}: array 'demos' must hold real numbers, got dtype {demos.dtype}")
    if lengths.dtype.kind not in "iu":
        raise MDPError(f"{p}: array 'lengths' must hold integers, got dtype {lengths.dtype}")
    bad = np.flatnonzero((lengths < 0) | (lengths > demos.shape[1]))
    if len(bad):
        raise MDPError(f"{p}: array 'lengths' index {int(bad[0])}: {int(lengths[bad[0]])} outside [0, "
                       f"{demos.shape[1]}] (T of 'demos')")
    if not np.isfinite(demos).all():
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(demos))[0])
        raise MDPError(f"{p}: array 'demos' has a NaN or inf at index {idx}")
    acts = demos[..., 2]
    off = ~np.isin(acts, np.arange(N_ACTIONS)) & (np.arange(demos.shape[1])[None, :] < lengths[:, None])
    if off.any():
        idx = tuple(int(i) for i in np.argwhere(off)[0])
        raise MDPError(f"{p}: array 'demos' index {idx + (2,)}: action {acts[idx]:g} is not one of 0, 1, 2")
    discretise(demos[..., :2], name="demos")
    if returns is None:
        if need_returns:
            raise MDPError(f"{p}: missing array 'returns' (M,) of the expert's episode returns; found {sorted(z)}")
    elif returns.shape != lengths.shape or returns.dtype.kind not in "fiu" or not np.isfinite(returns).all():
        raise MDPError(f"{p}: array 'returns' must hold {lengths.shape[0]} finite reals (one per demonstration), "
                       f"got {returns.dtype} of shape {returns.shape}"
                       + (" with NaN or inf" if returns.dtype.kind in "fiu" and returns.shape == lengths.shape else ""))
    return demos, lengths, returns


def demos_to_states(demos: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """State and action indices (M, T); steps at or after an episode's end sit in the goal state."""
    states = discretise(demos[..., :2], name="demos")
    actions = demos[..., 2].astype(np.int64)
    after = np.arange(demos.shape[1])[None, :] >= lengths[:, None]
    reached = lengths < demos.shape[1]
    states = np.where(after & reached[:, None], GOAL, states)
    return states, np.where(after, 1, actions)


def evaluate_table_policy(actions: np.ndarray, episodes: int = 100, seed: int = 10_000) -> np.ndarray:
    """True returns of ``a = actions[cell(obs)]`` on the real MountainCar-v0 (200-step limit)."""
    env = _make_env()
    out = np.zeros(episodes)
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        done = False
        while not done:
            obs, r, terminated, truncated, _ = env.step(int(actions[int(discretise(obs))]))
            out[i] += r
            done = terminated or truncated
    env.close()
    return out


def rollout_states(actions: np.ndarray, episodes: int, length: int, seed: int) -> np.ndarray:
    """State indices (episodes, length) of the table policy on the real env; the goal after the end."""
    env = _make_env()
    out = np.full((episodes, length), GOAL, dtype=np.int64)
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        for t in range(length):
            out[i, t] = int(discretise(obs))
            obs, _, terminated, truncated, _ = env.step(int(actions[out[i, t]]))
            if terminated or truncated:
                break
    env.close()
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``record --out FILE``: write the scripted expert's demonstrations."""
    p = argparse.ArgumentParser(prog="python -m distirl.envs.mountaincar")
    sub = p.add_subparsers(dest="cmd", required=True)
    rec = sub.add_parser("record", help="record scripted energy-pumping demonstrations")
    rec.add_argument("--out", default="data/demos/mountaincar_expert.npz")
    rec.add_argument("--n", type=int, default=DEMO_SHAPE[0])
    rec.add_argument("--length", type=int, default=DEMO_SHAPE[1])
    rec.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    demos, lengths, returns = record_expert_demos(args.n, args.length, args.seed)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, demos=demos, lengths=lengths, returns=returns, seed=args.seed)
    print(f"{args.out}: demos {demos.shape}, mean return {returns.mean():.1f}, lengths {lengths.min()}-{lengths.max()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
