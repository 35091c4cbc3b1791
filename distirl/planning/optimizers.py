"""Optimisers of action sequences for MPC: random shooting, simulated annealing, artificial bee colony, CEM.

One interface (:meth:`Optimizer.optimize`): a cost over a ``(P, H, A)`` batch of action sequences returning
``(P,)`` (lower is better), element-wise bounds ``lower, upper`` of shape ``(H, A)``, an evaluation budget
(candidate sequences scored per call) and an optional initial sequence (the shifted previous plan). Every
optimiser scores whole populations per cost call, so a model scores P candidates in one forward pass per
horizon step. Candidates never leave the bounds. The seed (EI339 report, section 3.2) evaluates one candidate
at a time; here the same algorithms run on populations.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

CostFn = Callable[[np.ndarray], np.ndarray]
"""Cost of a ``(P, H, A)`` batch of action sequences, ``(P,)``; lower is better."""


@dataclass(frozen=True)
class SAConfig:
    """Simulated annealing (Kirkpatrick et al. 1983) on ``population`` parallel chains."""

    step_scale: float = 0.1
    """Std of the Gaussian move as a fraction of ``upper - lower``."""
    t0_scale: float = 1.0
    """Initial temperature as a multiple of the std of the initial chains' costs."""
    final_ratio: float = 1e-3
    """Final temperature over initial; the geometric cooling factor follows from the iteration count."""
    anneal_step: bool = True
    """Shrink the move std with the temperature, ``step_k = step_scale sqrt(T_k / T_0)`` (fast annealing)."""

    def __post_init__(self) -> None:
        if self.step_scale <= 0 or self.t0_scale <= 0 or not 0 < self.final_ratio <= 1:
            raise ValueError(f"planner.sa: need step_scale > 0, t0_scale > 0, 0 < final_ratio <= 1, got {self}")


@dataclass(frozen=True)
class ABCConfig:
    """Artificial bee colony (Karaboga 2005); ``population`` food sources."""

    limit: int = 10
    """Abandonment limit: a source not improved this many times is replaced by a scout."""
    modification_rate: float = 0.1
    """Chance that each coordinate of a source is perturbed by a move (at least one always is)."""

    def __post_init__(self) -> None:
        if self.limit < 1 or not 0 < self.modification_rate <= 1:
            raise ValueError(f"planner.abc: need limit >= 1 and 0 < modification_rate <= 1, got {self}")


@dataclass(frozen=True)
class CEMConfig:
    """Cross-entropy method with elites (Rubinstein 1999; as in PETS, Chua et al. 2018)."""

    elite_fraction: float = 0.1
    """Fraction of each population kept as elites."""
    init_std: float = 0.5
    """Initial std as a fraction of ``upper - lower``."""
    alpha: float = 0.1
    """Smoothing: new = alpha * old + (1 - alpha) * elite statistics."""
    min_std: float = 1e-3
    """Std floor as a fraction of ``upper - lower``."""
    keep_mean: bool = False
    """Score the current mean as one sample of every population after the first (as iCEM, Pinneri et al. 2020,
    keeps the mean), so the smooth mean plan can win over the best noisy sample."""
    noise_beta: float = 0.0
    """Exponent of the samples' noise spectrum ``1/f^beta`` along the horizon (iCEM's coloured noise; 0: white,
    2: Brownian-like, temporally smooth sequences)."""

    def __post_init__(self) -> None:
        if not 0 < self.elite_fraction <= 1 or self.init_std <= 0 or not 0 <= self.alpha < 1 or self.min_std < 0:
            raise ValueError(f"planner.cem: bad parameters {self}")
        if not 0 <= self.noise_beta <= 4:
            raise ValueError(f"planner.cem.noise_beta must be in [0, 4], got {self.noise_beta}")


@dataclass(frozen=True)
class OptimizerConfig:
    """Which optimiser, its population and evaluation budget per plan."""

    name: str = "cem"
    """Registry name: ``rs``, ``sa``, ``abc`` or ``cem``."""
    budget: int = 1000
    """Candidate sequences scored per plan (equal across optimisers for comparisons)."""
    population: int = 100
    """Candidates per cost call (RS chunk, SA chains, ABC food sources, CEM samples)."""
    sa: SAConfig = field(default_factory=SAConfig)
    """Simulated annealing parameters."""
    abc: ABCConfig = field(default_factory=ABCConfig)
    """Artificial bee colony parameters."""
    cem: CEMConfig = field(default_factory=CEMConfig)
    """CEM parameters."""

    def __post_init__(self) -> None:
        if self.name not in OPTIMIZERS:
            raise ValueError(f"planner.optimizer: unknown optimizer {self.name!r}; known: {sorted(OPTIMIZERS)}")
        if self.population < 1:
            raise ValueError(f"planner.population must be >= 1, got {self.population}")
        if self.budget < self.population:
            raise ValueError(f"planner.budget ({self.budget}) must be >= planner.population ({self.population})")
        if self.name == "abc" and self.population < 2:
            raise ValueError("planner.population must be >= 2 for abc (a move needs a partner source)")


@dataclass(frozen=True)
class OptResult:
    """Best sequence found by one :meth:`Optimizer.optimize` call."""

    best: np.ndarray
    """(H, A) best action sequence."""
    cost: float
    """Its cost."""
    evaluations: int
    """Candidate sequences scored."""


def check_bounds(lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds as float64 ``(H, A)`` arrays with ``lower <= upper``; a ValueError names the first bad index."""
    lo, hi = np.asarray(lower, np.float64), np.asarray(upper, np.float64)
    if lo.shape != hi.shape or lo.ndim != 2:
        raise ValueError(f"bounds must both have shape (H, A), got lower {lo.shape} and upper {hi.shape}")
    bad = np.argwhere(~(lo <= hi))
    if bad.size:
        idx = tuple(int(i) for i in bad[0])
        raise ValueError(f"bounds: lower > upper (or NaN) at index {idx}: {lo[idx]} > {hi[idx]}")
    return lo, hi


def colored_noise(rng: np.random.Generator, beta: float, n: int, h: int, a: int) -> np.ndarray:
    """``(n, h, a)`` Gaussian noise of unit variance per step whose power spectrum along ``h`` is ``~ 1/f^beta``
    (Timmer and Koenig 1995: random Fourier coefficients scaled by ``f^(-beta/2)``, the zero frequency given the
    lowest nonzero one's scale); ``beta = 0`` is plain white noise."""
    if beta == 0 or h < 2:
        return rng.standard_normal((n, h, a))
    f = np.fft.rfftfreq(h)
    s = np.maximum(f, f[1]) ** (-beta / 2)
    re, im = rng.standard_normal((n, a, f.size)), rng.standard_normal((n, a, f.size))
    im[..., 0] = 0.0                                     # the zero and (even h) Nyquist terms are real
    if h % 2 == 0:
        im[..., -1] = 0.0
    # variance of each irfft output: the real terms count once, the complex ones twice (re and im, both sides)
    mid = s[1:-1] if h % 2 == 0 else s[1:]
    var = s[0] ** 2 + 4 * (mid ** 2).sum() + (s[-1] ** 2 if h % 2 == 0 else 0.0)
    x = np.fft.irfft((re + 1j * im) * s, n=h, axis=-1) * (h / np.sqrt(var))
    return np.moveaxis(x, -1, 1)


def uniform(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray, n: int) -> np.ndarray:
    """``n`` sequences drawn uniformly inside the bounds, ``(n, H, A)``."""
    return lo + (hi - lo) * rng.random((n, *lo.shape))


def shift_plan(plan: np.ndarray, k: int, fill: np.ndarray | None = None) -> np.ndarray:
    """Warm start: drop the first ``k`` steps of ``plan`` (H, A) and append ``k`` copies of ``fill``
    (default: the last action), so step t of the result is step t + k of the old plan."""
    h = plan.shape[0]
    if not 0 <= k <= h:
        raise ValueError(f"shift k must be in [0, {h}], got {k}")
    tail = plan[-1] if fill is None else np.asarray(fill, plan.dtype).reshape(plan.shape[1:])
    return np.concatenate([plan[k:], np.broadcast_to(tail, (k, *plan.shape[1:]))], axis=0)


class _Tracker:
    """Counts evaluations against the budget and keeps the best candidate seen."""

    def __init__(self, cost: CostFn, budget: int) -> None:
        self.cost, self.budget, self.used = cost, budget, 0
        self.best: np.ndarray | None = None
        self.best_cost = np.inf

    @property
    def left(self) -> int:
        return self.budget - self.used

    def __call__(self, x: np.ndarray) -> np.ndarray:
        c = np.asarray(self.cost(x), np.float64).reshape(-1)
        if c.shape[0] != x.shape[0]:
            raise ValueError(f"cost returned {c.shape[0]} values for {x.shape[0]} candidates")
        c = np.where(np.isfinite(c), c, np.inf)
        self.used += x.shape[0]
        i = int(np.argmin(c))
        if c[i] < self.best_cost or self.best is None:
            self.best, self.best_cost = x[i].copy(), float(c[i])
        return c

    def result(self) -> OptResult:
        return OptResult(best=self.best, cost=self.best_cost, evaluations=self.used)


class Optimizer:
    """Base: ``optimize(cost, lower, upper, rng, init) -> OptResult`` within ``config.budget`` evaluations."""

    def __init__(self, config: OptimizerConfig) -> None:
        self.config = config

    def optimize(self, cost: CostFn, lower: np.ndarray, upper: np.ndarray, rng: np.random.Generator,
                 init: np.ndarray | None = None) -> OptResult:
        """Best sequence found; ``init`` (H, A), clipped to the bounds, is among the first candidates."""
        lo, hi = check_bounds(lower, upper)
        if init is not None:
            init = np.clip(np.asarray(init, np.float64).reshape(lo.shape), lo, hi)
        track = _Tracker(cost, self.config.budget)
        self._run(track, lo, hi, rng, init)
        return track.result()

    def _first(self, rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray, n: int,
               init: np.ndarray | None) -> np.ndarray:
        x = uniform(rng, lo, hi, n)
        if init is not None:
            x[0] = init
        return x

    def _run(self, track: _Tracker, lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator,
             init: np.ndarray | None) -> None:
        raise NotImplementedError


class RandomShooting(Optimizer):
    """Random shooting (Nagabandi et al. 2018): ``budget`` uniform sequences, keep the best."""

    def _run(self, track, lo, hi, rng, init) -> None:
        first = True
        while track.left > 0:
            n = min(self.config.population, track.left)
            track(self._first(rng, lo, hi, n, init if first else None))
            first = False


def sa_temperature(t0: float, final_ratio: float, k: int, n: int) -> float:
    """Geometric cooling ``T_k = T_0 * alpha^k`` with ``alpha = final_ratio^(1 / n)`` (``T_n = final_ratio T_0``)."""
    return t0 * final_ratio ** (k / max(n, 1))


def metropolis_accept(c_old: np.ndarray, c_new: np.ndarray, temperature: float, u: np.ndarray) -> np.ndarray:
    """Metropolis rule: accept if ``c_new <= c_old`` or ``u < exp(-(c_new - c_old) / T)``."""
    with np.errstate(over="ignore", invalid="ignore"):
        p = np.exp(-(c_new - c_old) / max(temperature, 1e-300))
    return (c_new <= c_old) | (u < p)


def gaussian_move(x: np.ndarray, lo: np.ndarray, hi: np.ndarray, scale: float, rng: np.random.Generator
                  ) -> np.ndarray:
    """Bounded Gaussian move: ``clip(x + scale (hi - lo) N(0, I), lo, hi)``."""
    return np.clip(x + scale * (hi - lo) * rng.standard_normal(x.shape), lo, hi)


class SimulatedAnnealing(Optimizer):
    """``population`` annealing chains in parallel: Gaussian moves, Metropolis acceptance, geometric cooling."""

    def _run(self, track, lo, hi, rng, init) -> None:
        cfg, p = self.config.sa, self.config.population
        x = self._first(rng, lo, hi, p, init)
        c = track(x)
        n_iter = track.left // p
        finite = c[np.isfinite(c)]
        t0 = cfg.t0_scale * (float(np.std(finite)) if finite.size > 1 else 1.0) + 1e-12
        for k in range(n_iter):
            temp = sa_temperature(t0, cfg.final_ratio, k, n_iter)
            step = cfg.step_scale * (np.sqrt(temp / t0) if cfg.anneal_step else 1.0)
            y = gaussian_move(x, lo, hi, step, rng)
            cy = track(y)
            acc = metropolis_accept(c, cy, temp, rng.random(p))
            x[acc], c[acc] = y[acc], cy[acc]


def abc_fitness(cost: np.ndarray) -> np.ndarray:
    """Karaboga's fitness: ``1 / (1 + f)`` for ``f >= 0``, ``1 + |f|`` otherwise (``inf`` cost -> 0)."""
    with np.errstate(divide="ignore"):
        return np.where(cost >= 0, 1.0 / (1.0 + np.maximum(cost, 0.0)), 1.0 + np.abs(cost))


def abc_neighbours(x: np.ndarray, idx: np.ndarray, lo: np.ndarray, hi: np.ndarray, mr: float,
                   rng: np.random.Generator) -> np.ndarray:
    """Candidates ``v_ij = x_ij + phi_ij (x_ij - x_kj)``, ``phi ~ U(-1, 1)``, partner ``k != i``, on a random
    subset of coordinates j (each with probability ``mr``, at least one), clipped to the bounds."""
    n, sn = idx.shape[0], x.shape[0]
    k = rng.integers(0, sn - 1, n)
    k = k + (k >= idx)                                      # partner != i
    xi, xk = x[idx], x[k]
    flat = xi.reshape(n, -1)
    mask = rng.random(flat.shape) < mr
    mask[np.arange(n), rng.integers(0, flat.shape[1], n)] = True
    phi = rng.uniform(-1.0, 1.0, flat.shape)
    v = flat + mask * phi * (flat - xk.reshape(n, -1))
    return np.clip(v.reshape(xi.shape), lo, hi)


def abc_greedy(x: np.ndarray, c: np.ndarray, trials: np.ndarray, idx: np.ndarray, v: np.ndarray,
               cv: np.ndarray) -> None:
    """Greedy selection in place: source ``idx[n]`` takes ``v[n]`` if it is better, else its trial count grows.

    Several candidates for one source (onlookers) are applied in order.
    """
    for n, i in enumerate(idx):
        if cv[n] < c[i]:
            x[i], c[i], trials[i] = v[n], cv[n], 0
        else:
            trials[i] += 1


def abc_employed_phase(x, c, trials, lo, hi, cost: CostFn, mr: float, rng) -> None:
    """Employed bees: one neighbour per source, greedy selection (in place)."""
    idx = np.arange(x.shape[0])
    v = abc_neighbours(x, idx, lo, hi, mr, rng)
    abc_greedy(x, c, trials, idx, v, cost(v))


def abc_onlooker_choice(c: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` sources chosen with probability ``p_i = fit_i / sum_j fit_j`` (fitness-proportional)."""
    fit = abc_fitness(c)
    total = fit.sum()
    p = fit / total if total > 0 else np.full(c.shape, 1.0 / c.shape[0])
    return rng.choice(c.shape[0], size=n, p=p)


def abc_onlooker_phase(x, c, trials, lo, hi, cost: CostFn, mr: float, rng, n: int | None = None) -> None:
    """Onlooker bees: ``n`` (default: one per source) fitness-proportional picks, neighbour, greedy (in place)."""
    idx = abc_onlooker_choice(c, x.shape[0] if n is None else n, rng)
    v = abc_neighbours(x, idx, lo, hi, mr, rng)
    abc_greedy(x, c, trials, idx, v, cost(v))


def abc_scout_phase(x, c, trials, lo, hi, cost: CostFn, limit: int, rng) -> int:
    """Scouts: every source with ``trials > limit`` is replaced by a uniform random one; returns how many."""
    idx = np.flatnonzero(trials > limit)
    if idx.size:
        x[idx] = uniform(rng, lo, hi, idx.size)
        c[idx] = cost(x[idx])
        trials[idx] = 0
    return int(idx.size)


class ArtificialBeeColony(Optimizer):
    """Karaboga (2005): employed, onlooker and scout phases over ``population`` food sources."""

    def _run(self, track, lo, hi, rng, init) -> None:
        cfg, sn = self.config.abc, self.config.population
        x = self._first(rng, lo, hi, sn, init)
        c = track(x)
        trials = np.zeros(sn, np.int64)
        while track.left >= sn:
            abc_employed_phase(x, c, trials, lo, hi, track, cfg.modification_rate, rng)
            n_onl = min(sn, track.left)
            if n_onl > 0:
                abc_onlooker_phase(x, c, trials, lo, hi, track, cfg.modification_rate, rng, n_onl)
            over = np.flatnonzero(trials > cfg.limit)
            if over.size and track.left >= over.size:
                abc_scout_phase(x, c, trials, lo, hi, track, cfg.limit, rng)


class CrossEntropyMethod(Optimizer):
    """CEM: sample from a clipped diagonal Gaussian, refit mean and std to the elites, smoothed."""

    def _run(self, track, lo, hi, rng, init) -> None:
        cfg, p = self.config.cem, self.config.population
        width = hi - lo
        mean = (lo + hi) / 2 if init is None else init.copy()
        std = cfg.init_std * width
        n_elite = max(1, int(round(cfg.elite_fraction * p)))
        first = True
        while track.left > 0:
            n = min(p, track.left)
            noise = (colored_noise(rng, cfg.noise_beta, n, *lo.shape) if lo.ndim == 2
                     else rng.standard_normal((n, *lo.shape)))
            x = np.clip(mean + std * noise, lo, hi)
            if (first and init is not None) or (not first and cfg.keep_mean):
                x[0] = mean             # the warm start at first, then (keep_mean) the current mean competes
            first = False
            c = track(x)
            elite = x[np.argsort(c)[:min(n_elite, n)]]
            mean = cfg.alpha * mean + (1 - cfg.alpha) * elite.mean(axis=0)
            std = np.maximum(cfg.alpha * std + (1 - cfg.alpha) * elite.std(axis=0), cfg.min_std * width)


OPTIMIZERS: dict[str, type[Optimizer]] = {
    "rs": RandomShooting,
    "sa": SimulatedAnnealing,
    "abc": ArtificialBeeColony,
    "cem": CrossEntropyMethod,
}
"""Registry of optimisers by config name."""


def make_optimizer(config: OptimizerConfig) -> Optimizer:
    """The optimiser named by ``config.name``."""
    return OPTIMIZERS[config.name](config)
