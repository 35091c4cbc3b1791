"""Easy21 tabular jobs: Q-learning, Monte Carlo control, SARSA(lambda), policy and value iteration.

Every learned greedy policy is scored by exact evaluation on the environment's model; the summary
compares it with the optimum found by policy iteration (gamma = 1, the game's own objective).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from distirl.config import ConfigError, RunConfig
from distirl.envs.easy21 import Easy21Model, check_dealer_stick, easy21_model
from distirl.jobs import Job, JobContext
from distirl.runs import STEP_KEYS
from distirl.tabular.dp import DPConfig, DPResult, policy_iteration, value_iteration
from distirl.tabular.exact import PolicyScore, score_policy
from distirl.tabular.mc import MonteCarloConfig, MonteCarloControl
from distirl.tabular.qlearning import QLearning, QLearningConfig
from distirl.tabular.sarsa import SarsaLambda, SarsaLambdaConfig

EASY21_ENTRY_POINT = "distirl.envs.easy21:Easy21Env"


@dataclass(frozen=True)
class Easy21EnvConfig:
    """Which Easy21 variant to solve."""

    id: str = "distirl/Easy21-v0"
    """Gymnasium id; it must be registered and be an Easy21 environment (tabular jobs need its exact model)."""
    dealer_stick: int = 17
    """The dealer sticks from this sum, in [1, 21] (17: the assignment; 16: the report's code)."""

    def __post_init__(self) -> None:
        import gymnasium

        import distirl.envs  # noqa: F401  (registers the distirl/ ids)

        if self.id not in gymnasium.registry:
            known = sorted(k for k in gymnasium.registry if k.startswith("distirl/"))
            raise ConfigError(f"env.id: unknown environment id {self.id!r}; distirl ids: {known}")
        entry = gymnasium.registry[self.id].entry_point
        if entry != EASY21_ENTRY_POINT:
            raise ConfigError(f"env.id: {self.id!r} has no exact tabular model; tabular jobs need an Easy21 id")
        check_dealer_stick(self.dealer_stick, key="env.dealer_stick")


@dataclass(frozen=True)
class TabularTrainConfig:
    """Episode budget and evaluation cadence of a sampled learner."""

    episodes: int = 1_000_000
    """Training episodes."""
    eval_every: int = 10_000
    """Score the greedy policy exactly every this many episodes (one metrics row each)."""
    target_gap: float = 0.005
    """Target: win rate within this of the optimum (0.005 = 0.5 percentage points)."""
    stop_at_target: bool = False
    """Stop as soon as the target is reached."""
    chunk: int = 65_536
    """Random numbers pre-drawn per chunk (episodes of deals, steps of coins and cards)."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ConfigError(f"train.episodes must be >= 1, got {self.episodes}")
        if self.eval_every < 1:
            raise ConfigError(f"train.eval_every must be >= 1, got {self.eval_every}")
        if not 0.0 <= self.target_gap < 1.0:
            raise ConfigError(f"train.target_gap must be in [0, 1), got {self.target_gap}")
        if self.chunk < 1:
            raise ConfigError(f"train.chunk must be >= 1, got {self.chunk}")


@dataclass(frozen=True)
class Easy21QLearningJob:
    """``job: easy21_qlearning``."""

    job: str = "easy21_qlearning"
    """Job name."""
    run: RunConfig = field(default_factory=RunConfig)
    """Run folder, seed."""
    env: Easy21EnvConfig = field(default_factory=Easy21EnvConfig)
    """Easy21 variant."""
    agent: QLearningConfig = field(default_factory=QLearningConfig)
    """Q-learning hyper-parameters."""
    train: TabularTrainConfig = field(default_factory=TabularTrainConfig)
    """Budget and evaluation."""


@dataclass(frozen=True)
class Easy21MCJob:
    """``job: easy21_mc``."""

    job: str = "easy21_mc"
    """Job name."""
    run: RunConfig = field(default_factory=RunConfig)
    """Run folder, seed."""
    env: Easy21EnvConfig = field(default_factory=Easy21EnvConfig)
    """Easy21 variant."""
    agent: MonteCarloConfig = field(default_factory=MonteCarloConfig)
    """Monte Carlo control hyper-parameters."""
    train: TabularTrainConfig = field(default_factory=TabularTrainConfig)
    """Budget and evaluation."""


@dataclass(frozen=True)
class Easy21SarsaLambdaJob:
    """``job: easy21_sarsa_lambda``."""

    job: str = "easy21_sarsa_lambda"
    """Job name."""
    run: RunConfig = field(default_factory=RunConfig)
    """Run folder, seed."""
    env: Easy21EnvConfig = field(default_factory=Easy21EnvConfig)
    """Easy21 variant."""
    agent: SarsaLambdaConfig = field(default_factory=SarsaLambdaConfig)
    """SARSA(lambda) hyper-parameters."""
    train: TabularTrainConfig = field(default_factory=TabularTrainConfig)
    """Budget and evaluation."""


@dataclass(frozen=True)
class Easy21DPJob:
    """``job: easy21_policy_iteration`` or ``easy21_value_iteration``."""

    job: str = "easy21_policy_iteration"
    """Job name."""
    run: RunConfig = field(default_factory=RunConfig)
    """Run folder."""
    env: Easy21EnvConfig = field(default_factory=Easy21EnvConfig)
    """Easy21 variant."""
    agent: DPConfig = field(default_factory=DPConfig)
    """Dynamic-programming settings."""


def optimum(model: Easy21Model) -> tuple[DPResult, PolicyScore]:
    """The optimal policy (policy iteration, gamma = 1) and its exact score."""
    result = policy_iteration(model, DPConfig(gamma=1.0))
    return result, score_policy(model, result.policy)


def _optimum_keys(best: PolicyScore) -> dict[str, float]:
    return {"optimal_win_rate": best.win_rate, "optimal_expected_return": best.expected_return}


def run_learner(cfg: Any, folder: Any, ctx: JobContext, learner_cls: type) -> dict[str, Any]:
    """Train a sampled learner, scoring its greedy policy exactly every ``eval_every`` episodes."""
    model = easy21_model(cfg.env.dealer_stick)
    best_result, best = optimum(model)
    learner = learner_cls(cfg.agent, dealer_stick=cfg.env.dealer_stick, seed=cfg.run.seed, chunk=cfg.train.chunk)
    target = best.win_rate - cfg.train.target_gap
    episodes_to_target = None
    train_s = 0.0
    score = score_policy(model, learner.greedy_policy())
    started = time.perf_counter()
    while learner.episodes < cfg.train.episodes:
        n = min(cfg.train.eval_every, cfg.train.episodes - learner.episodes)
        t = time.perf_counter()
        stats = learner.train(n)
        train_s += time.perf_counter() - t
        policy = learner.greedy_policy()
        score = score_policy(model, policy)
        agreement = float(np.mean(policy == best_result.policy))
        folder.log(learner.episodes, {**score.as_dict(), **stats, "policy_agreement": agreement})
        if episodes_to_target is None and score.win_rate >= target:
            episodes_to_target = learner.episodes
            if cfg.train.stop_at_target:
                break
        if cfg.run.max_wall_s and time.perf_counter() - started > cfg.run.max_wall_s:
            break
    np.save(folder.checkpoints / "q.npy", learner.q_table())
    np.save(folder.checkpoints / "counts.npy", learner.counts())
    hlines = {f"optimum {best.win_rate:.4f}": best.win_rate, f"target {target:.4f}": target}
    folder.plot("win_rate", hlines=hlines, title=f"{cfg.job} (dealer sticks at {cfg.env.dealer_stick}); x = episodes")
    plot_policy(folder.path / "policy.png", learner.greedy_policy(), best_result.policy, title=cfg.job)
    folder.plot("expected_return", filename="expected_return.png",
                hlines={f"optimum {best.expected_return:.4f}": best.expected_return})
    return {
        **score.as_dict(),
        **_optimum_keys(best),
        "eval_return": score.expected_return,
        "episodes": learner.episodes,
        "episodes_to_target": episodes_to_target,
        "target_win_rate": target,
        "policy_agreement": float(np.mean(learner.greedy_policy() == best_result.policy)),
        "env_steps": learner.steps,
        "train_s": train_s,
        "episodes_per_s": learner.episodes / train_s if train_s > 0 else None,
        "dealer_stick": cfg.env.dealer_stick,
    }


def plot_policy(path: Any, policy: np.ndarray, optimal: np.ndarray, *, title: str = "") -> None:
    """Greedy policy next to the optimal one over (player sum, dealer card); x marks disagreements."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 4), sharey=True)
    for ax, pol, name in ((axes[0], policy, title or "learned"), (axes[1], optimal, "optimal")):
        grid = pol.reshape(10, 21).T  # rows: player sum 1..21, columns: dealer card 1..10
        ax.imshow(grid, origin="lower", cmap="coolwarm", vmin=0, vmax=1, aspect="auto",
                  extent=(0.5, 10.5, 0.5, 21.5))
        ax.set_xlabel("dealer first card")
        ax.set_title(f"{name} (blue hit, red stick)")
    bad = np.argwhere(policy.reshape(10, 21) != optimal.reshape(10, 21))
    axes[0].scatter(bad[:, 0] + 1, bad[:, 1] + 1, marker="x", color="k", s=14)
    axes[0].set_ylabel("player sum")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run_dp(cfg: Easy21DPJob, folder: Any, ctx: JobContext) -> dict[str, Any]:
    """Policy or value iteration on the exact model, each iterate's greedy policy scored exactly."""
    model = easy21_model(cfg.env.dealer_stick)

    def log(it: int, v: np.ndarray, policy: np.ndarray) -> None:
        folder.log(it, {**score_policy(model, policy).as_dict(), "start_value": float(model.start @ v)})

    if cfg.job == "easy21_value_iteration":
        solve, reference = value_iteration, policy_iteration(model, DPConfig(gamma=cfg.agent.gamma))
        method = "policy_iteration"
    else:
        solve, reference = policy_iteration, value_iteration(model, DPConfig(gamma=cfg.agent.gamma, tol=1e-14))
        method = "value_iteration"
    t = time.perf_counter()
    solve(model, cfg.agent)  # timed without the per-iteration logging
    solve_s = time.perf_counter() - t
    result = solve(model, cfg.agent, on_iteration=log)
    score = score_policy(model, result.policy)
    best_result, best = optimum(model)
    np.save(folder.checkpoints / "v.npy", result.v)
    np.save(folder.checkpoints / "policy.npy", result.policy)
    folder.plot("win_rate", x="step", hlines={f"optimum {best.win_rate:.4f}": best.win_rate},
                title=f"{cfg.job} (dealer sticks at {cfg.env.dealer_stick}); x = iteration")
    plot_policy(folder.path / "policy.png", result.policy, best_result.policy, title=cfg.job)
    return {
        **score.as_dict(),
        **_optimum_keys(best),
        "eval_return": score.expected_return,
        "env_steps": 0,
        "episodes": 0,
        "iterations": result.iterations,
        "solve_s": solve_s,
        "gap_to_optimum": abs(score.expected_return - best.expected_return),
        "max_value_gap_to_reference": float(np.abs(result.v - reference.v).max()),
        "reference_method": method,
        "dealer_stick": cfg.env.dealer_stick,
        "gamma": cfg.agent.gamma,
    }


EASY21_KEYS = (*STEP_KEYS, "eval_return", "expected_return", "win_rate", "optimal_win_rate", "optimal_expected_return",
               "episodes", "dealer_stick")
"""The summary numbers of every Easy21 job (the exact score of its policy and of the optimum)."""
LEARNER_KEYS = (*EASY21_KEYS, "episodes_to_target", "target_win_rate", "policy_agreement", "train_s", "episodes_per_s")
"""The summary numbers of :func:`run_learner`."""
DP_KEYS = (*EASY21_KEYS, "iterations", "solve_s", "gap_to_optimum", "max_value_gap_to_reference", "gamma")
"""The summary numbers of :func:`run_dp`."""


def _learner_job(config_cls: type, learner_cls: type) -> Job:
    return Job(config_cls=config_cls, run=lambda cfg, folder, ctx: run_learner(cfg, folder, ctx, learner_cls),
               summary_keys=LEARNER_KEYS)


JOBS: dict[str, Job] = {
    "easy21_qlearning": _learner_job(Easy21QLearningJob, QLearning),
    "easy21_mc": _learner_job(Easy21MCJob, MonteCarloControl),
    "easy21_sarsa_lambda": _learner_job(Easy21SarsaLambdaJob, SarsaLambda),
    "easy21_policy_iteration": Job(config_cls=Easy21DPJob, run=run_dp, summary_keys=DP_KEYS),
    "easy21_value_iteration": Job(config_cls=Easy21DPJob, run=run_dp, summary_keys=DP_KEYS),
}
