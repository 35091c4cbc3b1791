"""Model predictive control: the cost of candidate sequences on the learned model, a planner, and the
receding-horizon controller (replan every k steps, warm start from the shifted previous plan).

Nagabandi et al. 2018, Eqn. 3: ``A_t = argmin_A sum_{t'} -r(s_t', a_t')`` over sequences of length H rolled
out through ``f_theta``; the first action (here: the first ``replan_every``) is executed.
"""
from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
import torch

from distirl.planning.dynamics import DynamicsModel, stack_history
from distirl.planning.optimizers import (
    ABCConfig,
    CEMConfig,
    Optimizer,
    OptimizerConfig,
    OptResult,
    SAConfig,
    make_optimizer,
    shift_plan,
)
from distirl.planning.tasks import PlanningTask


@dataclass(frozen=True)
class PlannerConfig:
    """Optimiser choice and the receding-horizon settings."""

    optimizer: Literal["rs", "sa", "abc", "cem"] = "cem"
    """Optimiser of action sequences (``--set planner.optimizer=rs|sa|abc|cem``)."""
    horizon: int = 20
    """Planning horizon H in decision steps."""
    budget: int = 1000
    """Candidate sequences scored per plan (keep equal when comparing optimisers)."""
    population: int = 100
    """Candidates per cost call (RS chunk, SA chains, ABC food sources, CEM samples)."""
    replan_every: int = 1
    """Execute this many actions of a plan before replanning (k)."""
    warm_start: bool = True
    """Start each plan from the previous one shifted by ``replan_every`` steps."""
    gamma: float = 1.0
    """Discount of predicted rewards inside the horizon."""
    terminal_penalty: float = 0.0
    """Cost added once when a predicted trajectory hits the task's termination test (rewards after it are 0)."""
    safety_scale: float = 1.0
    """The planner treats states outside the termination box shrunk by this factor as terminal (<= 1)."""
    uncertainty_penalty: float = 0.0
    """Cost per unit of ensemble spread (mean std of the predicted state) summed over the horizon."""
    knots: int = 0
    """0: the optimiser chooses every step's action; K in [2, horizon]: it chooses K knots, evenly spaced over
    the horizon, and the steps between them are linearly interpolated (a smaller search space)."""
    sa: SAConfig = field(default_factory=SAConfig)
    """Simulated annealing parameters."""
    abc: ABCConfig = field(default_factory=ABCConfig)
    """Artificial bee colony parameters."""
    cem: CEMConfig = field(default_factory=CEMConfig)
    """CEM parameters."""

    def __post_init__(self) -> None:
        if self.horizon < 1:
            raise ValueError(f"planner.horizon must be >= 1, got {self.horizon}")
        if self.population < 1:
            raise ValueError(f"planner.population must be >= 1, got {self.population}")
        if not 1 <= self.replan_every <= self.horizon:
            raise ValueError(f"planner.replan_every must be in [1, horizon={self.horizon}], got {self.replan_every}")
        if not 0 < self.safety_scale <= 1:
            raise ValueError(f"planner.safety_scale must be in (0, 1], got {self.safety_scale}")
        if not 0 < self.gamma <= 1:
            raise ValueError(f"planner.gamma must be in (0, 1], got {self.gamma}")
        if self.knots != 0 and not 2 <= self.knots <= self.horizon:
            raise ValueError(f"planner.knots must be 0 or in [2, horizon={self.horizon}], got {self.knots}")
        self.optimizer_config()     # budget/population checks with the planner's key names

    def unused_sections(self) -> dict[str, str]:
        """The settings of the optimisers that ``planner.optimizer`` does not pick."""
        return {name: f"planner.optimizer: {name}" for name in ("sa", "abc", "cem") if name != self.optimizer}

    def optimizer_config(self, budget: int | None = None) -> OptimizerConfig:
        """The optimiser's own config (``budget`` overrides, e.g. a restart's share)."""
        return OptimizerConfig(name=self.optimizer, budget=self.budget if budget is None else budget,
                               population=self.population, sa=self.sa, abc=self.abc, cem=self.cem)


def sequence_cost(model: DynamicsModel, task: PlanningTask, obs0: np.ndarray, actions: np.ndarray,
                  config: PlannerConfig) -> np.ndarray:
    """Cost ``(P,)`` of action sequences ``(P, H, A)`` from the model state ``obs0`` (the observation, followed by
    the model's history if it has one): ``-sum_t gamma^t r_t`` on the model's prediction, rewards counted while no
    predicted state has terminated, plus the configured penalties.

    The model steps the whole population once per horizon step; rewards and terminations are then computed for
    all ``P x H`` predicted transitions in one call each."""
    p, h, a_dim = actions.shape
    d_obs = model.state_dim
    s = torch.as_tensor(np.broadcast_to(np.asarray(obs0, np.float32), (p, model.z_dim)).copy())
    a_t = torch.as_tensor(np.asarray(actions, np.float32))
    states, spreads = [s[:, :d_obs]], []
    for t in range(h):
        s, spread = model.step_torch(s, a_t[:, t])
        states.append(s[:, :d_obs])
        if config.uncertainty_penalty:
            spreads.append(spread)
    traj = torch.stack(states, dim=1).numpy().astype(np.float64)             # (P, H + 1, D)
    d = traj.shape[2]
    nxt = traj[:, 1:].reshape(p * h, d)
    r = task.reward(traj[:, :-1].reshape(p * h, d), actions.reshape(p * h, a_dim).astype(np.float64), nxt)
    r = np.asarray(r, np.float64).reshape(p, h)
    alive = np.ones((p, h), bool)           # alive[:, t]: no predicted state before step t's has terminated
    cost = np.zeros(p, np.float64)
    if task.done is not None:
        died = np.asarray(task.done(nxt, config.safety_scale), bool).reshape(p, h)
        alive[:, 1:] = np.cumsum(died, axis=1)[:, :-1] == 0
        cost += config.terminal_penalty * (died & alive).sum(axis=1)
    cost -= ((config.gamma ** np.arange(h)) * np.where(alive, r, 0.0)).sum(axis=1)
    if config.uncertainty_penalty:
        u = torch.stack(spreads, dim=1).mean(dim=2).numpy().astype(np.float64)  # (P, H)
        cost += config.uncertainty_penalty * np.where(alive, u, 0.0).sum(axis=1)
    return cost


def knot_matrix(horizon: int, knots: int) -> np.ndarray:
    """``W (H, K)``: the plan ``W @ x`` interpolates knots ``x (K, A)`` placed at steps ``linspace(0, H - 1, K)``
    linearly (each row is a convex combination of two neighbouring knots)."""
    t_k = np.linspace(0.0, horizon - 1, knots)
    w = np.zeros((horizon, knots))
    for t in range(horizon):
        j = min(int(np.searchsorted(t_k, t, side="right")) - 1, knots - 2)
        f = (t - t_k[j]) / (t_k[j + 1] - t_k[j])
        w[t, j], w[t, j + 1] = 1.0 - f, f
    return w


class SequenceSpace:
    """What the optimiser searches: the H actions themselves, or ``planner.knots`` knots that
    :func:`knot_matrix` interpolates. Knots inside the bounds give plans inside them."""

    def __init__(self, config: PlannerConfig, lower: np.ndarray, upper: np.ndarray) -> None:
        h, k = config.horizon, config.knots
        self.w = knot_matrix(h, k) if k else None
        self.w_pinv = np.linalg.pinv(self.w) if k else None
        rows = k or h
        self.lower = np.broadcast_to(lower, (rows, len(lower))).copy()
        self.upper = np.broadcast_to(upper, (rows, len(upper))).copy()

    def expand(self, x: np.ndarray) -> np.ndarray:
        """Plans ``(P, H, A)`` of searched points ``(P, rows, A)``."""
        return x if self.w is None else np.einsum("hk,pka->pha", self.w, x)

    def encode(self, plan: np.ndarray | None) -> np.ndarray | None:
        """The searched point whose plan is nearest ``plan (H, A)`` in least squares (a warm start; the optimiser
        clips it to the bounds)."""
        if plan is None or self.w is None:
            return plan
        return self.w_pinv @ plan

    def search(self, optimizer: Optimizer, cost: Callable[[np.ndarray], np.ndarray], init: np.ndarray | None,
               rng: np.random.Generator) -> OptResult:
        """Run ``optimizer`` on plan costs ``cost((P, H, A)) -> (P,)`` in this space; the result is a plan."""
        res = optimizer.optimize(lambda x: cost(self.expand(x)), self.lower, self.upper, rng, self.encode(init))
        return OptResult(best=self.expand(res.best[None])[0], cost=res.cost, evaluations=res.evaluations)


class Planner(Protocol):
    """Finds an action sequence from an observation: local, or spread over planner actors."""

    def plan(self, obs: np.ndarray, init: np.ndarray | None, rng: np.random.Generator) -> OptResult: ...


class LocalPlanner:
    """Optimiser and model in this process; the whole population is scored in one batch per horizon step."""

    def __init__(self, *, model: DynamicsModel, task: PlanningTask, config: PlannerConfig, lower: np.ndarray,
                 upper: np.ndarray) -> None:
        self.model, self.task, self.config = model, task, config
        self.space = SequenceSpace(config, lower, upper)
        self.optimizer = make_optimizer(config.optimizer_config())

    def plan(self, obs: np.ndarray, init: np.ndarray | None, rng: np.random.Generator,
             budget: int | None = None) -> OptResult:
        """Best sequence from ``obs`` within the budget (``budget`` overrides the config's)."""
        def cost(x: np.ndarray) -> np.ndarray:
            return sequence_cost(self.model, self.task, obs, x, self.config)

        opt = self.optimizer if budget is None else make_optimizer(self.config.optimizer_config(budget))
        return self.space.search(opt, cost, init, rng)


def check_action_bounds(lower: np.ndarray, upper: np.ndarray, action_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Finite ``(A,)`` bounds matching the action space; a ValueError names the problem."""
    lo, hi = np.asarray(lower, np.float64).reshape(-1), np.asarray(upper, np.float64).reshape(-1)
    if lo.shape != (action_dim,) or hi.shape != (action_dim,):
        raise ValueError(f"planner bounds have shapes {lo.shape}, {hi.shape}; the action space has {action_dim} dims")
    bad = np.flatnonzero(~(np.isfinite(lo) & np.isfinite(hi) & (lo < hi)))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"planner bounds: need finite lower < upper, index {i} has [{lo[i]}, {hi[i]}]")
    return lo, hi


class MPCController:
    """Receding horizon: replan every ``replan_every`` decisions, warm-started by the shifted previous plan.

    With ``history = h > 0`` (the model's) the planner is given the model state of :func:`stack_history`, built
    from this episode's observations and its ``action_dim``-dimensional actions."""

    def __init__(self, *, planner: Planner, config: PlannerConfig, seed: int = 0, history: int = 0,
                 action_dim: int = 0) -> None:
        if history < 0:
            raise ValueError(f"MPCController: history must be >= 0, got {history}")
        if history > 0 and action_dim < 1:
            raise ValueError(f"MPCController: history {history} needs action_dim >= 1, got {action_dim}")
        self.planner, self.config = planner, config
        self.history, self.action_dim = history, action_dim
        self.rng = np.random.default_rng(seed)
        self.plan_ms: list[float] = []
        self.evaluations = 0
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Forget the current plan (episode start); a ``seed`` restarts the planner's random draws from it."""
        if seed is not None:
            self.rng = np.random.default_rng([seed, 2])
        self._plan: np.ndarray | None = None
        self._index = 0
        # this episode's last h + 1 observations and h actions (for the history)
        self._obs: deque[np.ndarray] = deque(maxlen=self.history + 1)
        self._actions: deque[np.ndarray] = deque(maxlen=max(self.history, 1))

    def _model_state(self, obs: np.ndarray) -> np.ndarray:
        if self.history == 0:
            return obs
        self._obs.append(obs)
        h = self.history
        acts = np.stack(self._actions) if self._actions else np.zeros((0, self.action_dim), np.float32)
        return stack_history(np.stack(self._obs), acts, h)[-1]

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action for ``obs`` (A,), replanning when the current plan's k actions are spent."""
        k = self.config.replan_every
        z = self._model_state(np.asarray(obs, np.float32))
        if self._plan is None or self._index >= k:
            init = None
            if self._plan is not None and self.config.warm_start:
                init = shift_plan(self._plan, self._index)
            t0 = time.perf_counter()
            res = self.planner.plan(z, init, self.rng)
            self.plan_ms.append(1e3 * (time.perf_counter() - t0))
            self.evaluations += res.evaluations
            self._plan, self._index = res.best, 0
        a = self._plan[self._index].astype(np.float32)
        self._index += 1
        if self.history:
            self._actions.append(a)
        return a
