"""The ``gcl`` job: guided cost learning on a tabular world, scored like the other IRL jobs and checked against
exact MaxEnt IRL (known dynamics) on the same demonstrations in the same run.

The run folder holds ``mdp.npz``, ``reward.npy`` (GCL's reward), ``maxent_reward.npy``, ``reward.png``,
``metrics.csv`` and ``learning_curve.png``; ``summary.json`` has ``evd``, ``evd_ratio`` (EVD / optimal value),
the same figures for MaxEnt (``maxent_evd``, ``maxent_evd_ratio``) and for the demonstrations' own state
visitation used as a reward (``visitation_evd_ratio``, a reference that needs no learning).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from distirl.config import ConfigError, RunConfig
from distirl.envs.tabular_mdp import MDPError
from distirl.irl.gcl import GCLConfig, GuidedCostLearning
from distirl.irl.maxent import MaxEntConfig, MaxEntIRL
from distirl.irl.problem import IRLProblem
from distirl.irl.reward_metrics import reward_correlation, score_reward
from distirl.irl.tabular_demos import empirical_svf, expert_policy, sample_trajectories
from distirl.jobs import Job
from distirl.jobs.irl import DemoSection, EnvSection, make_world
from distirl.jobs.irl_plots import plot_reward_maps
from distirl.runs import STEP_KEYS


def _default_maxent() -> MaxEntConfig:
    return MaxEntConfig(variant="finite", iterations=200, lr=0.05, optimizer="adam", l2=1.0)


@dataclass(frozen=True)
class GCLJobConfig:
    """gcl: guided cost learning, with exact MaxEnt IRL on the same demonstrations for comparison."""

    job: str = "gcl"
    """Job name."""
    run: RunConfig = field(default_factory=RunConfig)
    """Run settings; ``run.seed`` offsets the demonstrations' seed and ``gcl.seed``."""
    env: EnvSection = field(default_factory=EnvSection)
    """Tabular world (gridworld or objectworld)."""
    demos: DemoSection = field(default_factory=DemoSection)
    """Expert demonstrations."""
    gcl: GCLConfig = field(default_factory=GCLConfig)
    """Guided cost learning settings."""
    maxent: MaxEntConfig = field(default_factory=_default_maxent)
    """The exact MaxEnt IRL run for comparison (the settings of configs/irl_maxent_gridworld.yaml)."""

    def __post_init__(self) -> None:
        if self.env.kind not in ("gridworld", "objectworld"):
            raise ConfigError(f"env.kind must be 'gridworld' or 'objectworld' for job gcl, got {self.env.kind!r}")


def _fit(algorithm: Any, problem: IRLProblem) -> tuple[Any, float]:
    t0 = time.perf_counter()
    res = algorithm.fit(problem)
    return res, time.perf_counter() - t0


def run(cfg: GCLJobConfig, folder: Any, ctx: Any) -> dict[str, Any]:
    """Demonstrations, GCL and exact MaxEnt on them, EVD of both; saves the arrays and plots."""
    try:
        mdp = make_world(cfg.env)
    except MDPError as exc:
        raise ConfigError(str(exc)) from None
    pi_E = expert_policy(mdp, mdp.true_reward, kind=cfg.demos.expert, beta=cfg.demos.beta)
    demos = sample_trajectories(mdp, pi_E, cfg.demos.n_demos, mdp.horizon,
                                np.random.default_rng(cfg.run.seed + cfg.demos.seed))
    problem = IRLProblem(mdp=mdp, demos=demos)
    gcl = GuidedCostLearning(dataclasses.replace(cfg.gcl, seed=cfg.gcl.seed + cfg.run.seed))
    res, learn_s = _fit(gcl, problem)
    for h in res.history:
        folder.log(int(h["env_steps"]), {k: v for k, v in h.items() if k != "env_steps"})
    ref, maxent_s = _fit(MaxEntIRL(cfg.maxent), problem)
    m, m_ref = score_reward(mdp, res.reward), score_reward(mdp, ref.reward)
    m_vis = score_reward(mdp, empirical_svf(mdp.n_states, demos.states))
    mdp.save(str(folder.path / "mdp.npz"))
    np.save(folder.path / "reward.npy", res.reward)
    np.save(folder.path / "maxent_reward.npy", ref.reward)
    plot_reward_maps(folder.path / "reward.png", mdp, res.reward, cfg.env.size, title="gcl")
    folder.plot(["d_accuracy", "ess"], title="GCL: discriminator accuracy and importance ESS / N")
    return {
        "evd": m["evd"], "evd_relative": m["evd_relative"], "evd_ratio": m["evd_relative"],
        "reward_correlation": m["reward_correlation"], "optimal_value": m["optimal_value"],
        "maxent_evd": m_ref["evd"], "maxent_evd_ratio": m_ref["evd_relative"],
        "maxent_reward_correlation": m_ref["reward_correlation"],
        "reward_correlation_with_maxent": reward_correlation(ref.reward, res.reward),
        "visitation_evd_ratio": m_vis["evd_relative"],
        "n_demos": cfg.demos.n_demos, "learn_s": learn_s, "maxent_learn_s": maxent_s, "fit_status": res.status,
        "n_states": mdp.n_states, "n_features": mdp.n_features, **res.summary,
    }


SUMMARY_KEYS = (*STEP_KEYS, "evd", "evd_relative", "evd_ratio", "reward_correlation", "optimal_value", "maxent_evd",
                "maxent_evd_ratio", "maxent_reward_correlation", "reward_correlation_with_maxent",
                "visitation_evd_ratio", "n_demos", "learn_s", "maxent_learn_s", "n_states", "n_features",
                "gcl_log_z", "gcl_ess", "gcl_discriminator_accuracy")
"""The summary numbers of :func:`run` (``env_steps`` and the ``gcl_*`` figures are GCL's result summary)."""

JOB = Job(config_cls=GCLJobConfig, run=run, summary_keys=SUMMARY_KEYS)
