"""Classic IRL jobs: irl_linear, irl_app, irl_mmp, irl_maxent, irl_deep_maxent.

Tabular runs (gridworld, objectworld) score the learned reward by expected value difference and
reward correlation and save ``mdp.npz`` and ``reward.npy``; MountainCar runs train a policy on the
learned reward and report its true return on the real MountainCar-v0.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from distirl.config import ConfigError, RunConfig
from distirl.envs.gridworld import GridworldSpec, ObjectworldSpec, gridworld, objectworld
from distirl.envs.tabular_mdp import MDPError, TabularMDP
from distirl.irl.app import APPConfig
from distirl.irl.deep_maxent import DeepMaxEntConfig
from distirl.irl.exact_mdp import optimal_policy
from distirl.irl.linear import LinearIRLConfig
from distirl.irl.maxent import MaxEntConfig
from distirl.irl.mmp import MMPConfig
from distirl.irl.problem import IRLProblem
from distirl.irl.registry import IRLAlgorithm, make_irl
from distirl.irl.result import IRLResult
from distirl.irl.reward_metrics import score_reward
from distirl.irl.tabular_demos import expert_policy, feature_counts, sample_trajectories
from distirl.jobs import Job
from distirl.jobs.irl_plots import plot_mountaincar_maps, plot_reward_maps, write_evd_curve
from distirl.types import TabularDemonstrations


@dataclass(frozen=True)
class EnvSection:
    """Which tabular world to build."""

    kind: Literal["gridworld", "objectworld", "mountaincar"] = "gridworld"
    """World type."""
    size: int = 16
    """Grid side N (gridworld, objectworld)."""
    slip: float = 0.3
    """Probability of a random move."""
    discount: float = 0.9
    """Discount gamma of the tabular worlds (MountainCar uses mountaincar.discount)."""
    horizon: int = 32
    """Demonstration length T (MountainCar uses mountaincar.horizon)."""
    features: str = "onehot"
    """Gridworld: onehot | coords | blocks; objectworld: continuous | discrete."""
    block: int = 4
    """Macrocell side for gridworld 'blocks' features / 'random_blocks' reward."""
    reward: str = "cells"
    """Gridworld reward: cells | random_blocks."""
    reward_cells: tuple[tuple[int, int, float], ...] = ((-1, -1, 1.0),)
    """Gridworld (row, col, value) rewards."""
    density: float = 0.1
    """Gridworld 'random_blocks' density."""
    n_objects: int = 25
    """Objectworld objects."""
    n_colours: int = 2
    """Objectworld colours."""
    seed: int = 0
    """Seed of the world layout / random reward."""


@dataclass(frozen=True)
class DemoSection:
    """Expert demonstrations on tabular worlds."""

    n_demos: int = 64
    """Number of trajectories."""
    expert: Literal["optimal", "boltzmann"] = "optimal"
    """Expert type under the true reward."""
    beta: float = 10.0
    """Boltzmann inverse temperature."""
    seed: int = 0
    """Seed of the sampled trajectories (offset by the run seed)."""


@dataclass(frozen=True)
class CurveSection:
    """EVD / correlation against the number of demonstrations (writes evd.png, evd_table.csv)."""

    demo_counts: tuple[int, ...] = ()
    """Demonstration counts to sweep, e.g. [1, 4, 16, 64, 256]; empty skips the curve."""
    seeds: int = 3
    """Demonstration seeds per count."""


@dataclass(frozen=True)
class MountainCarSection:
    """MountainCar-v0 runs (env.kind = mountaincar)."""

    demos_path: str = "data/demos/mountaincar_expert.npz"
    """Scripted expert demonstrations (python -m distirl.envs.mountaincar record)."""
    samples_per_cell: int = 50
    """Real-env transitions per (cell, action) for the estimated model."""
    estimator: Literal["serial", "ray"] = "serial"
    """Estimate the model in this process or over Ray actors."""
    features: Literal["onehot", "rbf"] = "onehot"
    """State features."""
    n_rbf: int = 5
    """RBF centres per dimension."""
    discount: float = 0.99
    """Discount (the seed's 0.99)."""
    horizon: int = 130
    """Demonstration length (the seed's 130)."""
    mc_rollouts: int = 20
    """APP: real-env rollouts per learner for Monte Carlo feature expectations (0 = exact on the model)."""
    eval_episodes: int = 100
    """Evaluation episodes on the real env."""
    app_policy: Literal["closest", "last"] = "closest"
    """APP's evaluated policy: the learner whose feature expectations are closest to the expert's
    (Abbeel & Ng, sec. 3) or the VI policy of the last weights; both are reported."""


@dataclass(frozen=True)
class _Base:
    job: str = ""
    """Job name."""
    run: RunConfig = field(default_factory=RunConfig)
    """Run settings."""
    env: EnvSection = field(default_factory=EnvSection)
    """World."""
    demos: DemoSection = field(default_factory=DemoSection)
    """Demonstrations (tabular worlds)."""
    curve: CurveSection = field(default_factory=CurveSection)
    """Demonstration-count curve."""
    mountaincar: MountainCarSection = field(default_factory=MountainCarSection)
    """MountainCar settings."""

    def unused_sections(self) -> dict[str, str]:
        """The MountainCar settings, unless the world is MountainCar."""
        return {} if self.env.kind == "mountaincar" else {"mountaincar": "env.kind: mountaincar"}


@dataclass(frozen=True)
class LinearJobConfig(_Base):
    """irl_linear: Ng & Russell's LP from the expert's (known) policy."""

    linear: LinearIRLConfig = field(default_factory=LinearIRLConfig)
    """LP settings."""


@dataclass(frozen=True)
class APPJobConfig(_Base):
    """irl_app: apprenticeship learning."""

    app: APPConfig = field(default_factory=APPConfig)
    """APP settings (``app.expert_mu``: the expert's feature expectations exact or from the demonstrations)."""


@dataclass(frozen=True)
class MMPJobConfig(_Base):
    """irl_mmp: maximum margin planning."""

    mmp: MMPConfig = field(default_factory=MMPConfig)
    """MMP settings."""


@dataclass(frozen=True)
class MaxEntJobConfig(_Base):
    """irl_maxent: MaxEnt IRL with a linear reward."""

    maxent: MaxEntConfig = field(default_factory=MaxEntConfig)
    """MaxEnt settings."""


@dataclass(frozen=True)
class DeepMaxEntJobConfig(_Base):
    """irl_deep_maxent: MaxEnt IRL with an MLP reward."""

    deep: DeepMaxEntConfig = field(default_factory=DeepMaxEntConfig)
    """Deep MaxEnt settings."""


def make_world(env: EnvSection) -> TabularMDP:
    """Build the gridworld or objectworld of an env section."""
    if env.kind == "gridworld":
        return gridworld(GridworldSpec(size=env.size, slip=env.slip, reward_cells=env.reward_cells,
                                       discount=env.discount, horizon=env.horizon, features=env.features,
                                       block=env.block, reward=env.reward, seed=env.seed, density=env.density))
    if env.kind == "objectworld":
        feats = env.features if env.features != "onehot" else "continuous"
        return objectworld(ObjectworldSpec(size=env.size, n_objects=env.n_objects, n_colours=env.n_colours,
                                           slip=env.slip, discount=env.discount, horizon=env.horizon,
                                           features=feats, seed=env.seed))
    raise ConfigError(f"env.kind {env.kind!r} is not a tabular world")


#: job name -> (name in distirl.irl.registry, the job config's field holding the algorithm's settings)
JOB_ALGORITHMS: dict[str, tuple[str, str]] = {
    "irl_linear": ("linear", "linear"), "irl_app": ("app", "app"), "irl_mmp": ("mmp", "mmp"),
    "irl_maxent": ("maxent", "maxent"), "irl_deep_maxent": ("deep_maxent", "deep")}


def algorithm_for(cfg: Any) -> IRLAlgorithm:
    """The job's IRL algorithm, built from its own config section."""
    if cfg.job not in JOB_ALGORITHMS:
        raise ConfigError(f"unknown IRL job {cfg.job!r}; known: {sorted(JOB_ALGORITHMS)}")
    name, section = JOB_ALGORITHMS[cfg.job]
    return make_irl(name, getattr(cfg, section))


def _log_history(folder: Any, res: IRLResult) -> list[str]:
    cols: list[str] = []
    for i, h in enumerate(res.history):
        row = {k: v for k, v in h.items() if isinstance(v, (int, float)) and k != "iteration"}
        cols += [k for k in row if k not in cols]
        folder.log(int(h.get("iteration", i)), row)
    return cols


def run_tabular(cfg: Any, folder: Any) -> dict[str, Any]:
    """Gridworld / objectworld run: demos, learn, score, save arrays and plots, optional curve."""
    mdp = make_world(cfg.env)
    pi_E = expert_policy(mdp, mdp.true_reward, kind=cfg.demos.expert, beta=cfg.demos.beta)
    seed = cfg.run.seed + cfg.demos.seed
    demos = sample_trajectories(mdp, pi_E, cfg.demos.n_demos, mdp.horizon, np.random.default_rng(seed))
    algorithm = algorithm_for(cfg)
    t0 = time.perf_counter()
    res = algorithm.fit(IRLProblem(mdp=mdp, demos=demos, expert_policy=pi_E))
    learn_s = time.perf_counter() - t0
    metrics = score_reward(mdp, res.reward)
    cols = _log_history(folder, res)
    mdp.save(str(folder.path / "mdp.npz"))
    np.save(folder.path / "reward.npy", res.reward)
    plot_reward_maps(folder.path / "reward.png", mdp, res.reward, cfg.env.size, title=cfg.job)
    if cols:
        folder.plot([c for c in cols if c in ("objective", "t", "grad_norm", "subgrad_norm")][:2] or cols[:1])
    summary: dict[str, Any] = {
        "evd": metrics["evd"], "evd_relative": metrics["evd_relative"],
        "reward_correlation": metrics["reward_correlation"], "optimal_value": metrics["optimal_value"],
        "n_demos": cfg.demos.n_demos, "learn_s": learn_s,
        "fit_status": res.status, "n_states": mdp.n_states, "n_features": mdp.n_features,
    }
    summary.update(res.summary)
    if cfg.curve.demo_counts:
        summary["curve"] = run_curve(cfg, algorithm, mdp, pi_E, folder)
    return summary


def run_curve(cfg: Any, algorithm: IRLAlgorithm, mdp: TabularMDP, pi_E: np.ndarray,
              folder: Any) -> list[dict[str, float]]:
    """EVD and correlation against the number of demonstrations; writes evd.png and evd_table.csv."""
    rows = []
    for n in cfg.curve.demo_counts:
        for k in range(cfg.curve.seeds):
            rng = np.random.default_rng(cfg.run.seed + 7919 * (k + 1) + n)
            demos = sample_trajectories(mdp, pi_E, n, mdp.horizon, rng)
            m = score_reward(mdp, algorithm.fit(IRLProblem(mdp=mdp, demos=demos, expert_policy=pi_E)).reward)
            rows.append({"n_demos": n, "seed": k, "evd": m["evd"], "evd_relative": m["evd_relative"],
                         "reward_correlation": m["reward_correlation"]})
    return write_evd_curve(folder.path, rows, title=f"{cfg.job} on {cfg.env.kind} {cfg.env.size}x{cfg.env.size}")


def run_mountaincar(cfg: Any, folder: Any, ctx: Any) -> dict[str, Any]:
    """MountainCar: estimated model, scripted demos, learned reward, VI policy, real-env return."""
    from distirl.envs import mountaincar as mc

    m = cfg.mountaincar
    algorithm = algorithm_for(cfg)
    if "expert_policy" in algorithm.requires:
        raise ConfigError(f"{cfg.job} does not run on env.kind=mountaincar: it needs the expert's policy, "
                          "and MountainCar runs have demonstrations only")
    spec = mc.MountainCarSpec(samples_per_cell=m.samples_per_cell, features=m.features, n_rbf=m.n_rbf,
                              discount=m.discount, horizon=m.horizon, seed=cfg.run.seed)
    try:                    # every array checked before the model is estimated and anything is written
        raw, lengths, expert = mc.load_expert_file(m.demos_path)
    except MDPError as exc:
        raise ConfigError(f"key 'mountaincar.demos_path': {exc}") from None
    t0 = time.perf_counter()
    if m.estimator == "ray" and not ctx.serial:
        from distirl.actors.mdp_estimation import estimate_counts_ray

        counts = estimate_counts_ray(spec.samples_per_cell, spec.seed, workers=ctx.num_workers(2),
                                     address=ctx.address)
    else:
        counts = mc.sample_cell_transitions(range(mc.N_CELLS), spec.samples_per_cell, spec.seed)
    mdp = mc.mdp_from_counts(counts, mc.reset_distribution(1000, spec.seed), spec)
    model_s = time.perf_counter() - t0
    states, actions = mc.demos_to_states(raw[:, :m.horizon], np.minimum(lengths, m.horizon))
    demos = TabularDemonstrations(states=states, actions=actions)
    mu_fn = None
    if m.mc_rollouts > 0:
        def mu_fn(pi: np.ndarray) -> np.ndarray:
            roll = mc.rollout_states(pi.argmax(axis=1), m.mc_rollouts, m.horizon, 50_000 + cfg.run.seed)
            return feature_counts(mdp.features, roll, mdp.discount)
    t1 = time.perf_counter()
    res = algorithm.fit(IRLProblem(mdp=mdp, demos=demos, feature_expectations=mu_fn))
    learn_s = time.perf_counter() - t1
    _log_history(folder, res)
    policy = optimal_policy(mdp, res.reward).argmax(axis=1)
    extra: dict[str, Any] = {}
    if res.policy is not None:  # the algorithm's own pick (APP): evaluate it and the reward's VI policy
        closest = res.policy.argmax(axis=1)
        other = mc.evaluate_table_policy(closest if m.app_policy == "last" else policy, m.eval_episodes,
                                         seed=10_000 + cfg.run.seed)
        extra[f"true_return_{'closest' if m.app_policy == 'last' else 'last'}"] = float(other.mean())
        policy = closest if m.app_policy == "closest" else policy
    t2 = time.perf_counter()
    returns = mc.evaluate_table_policy(policy, m.eval_episodes, seed=10_000 + cfg.run.seed)
    eval_s = time.perf_counter() - t2
    mdp.save(str(folder.path / "mdp.npz"))
    np.save(folder.path / "reward.npy", res.reward)
    np.save(folder.path / "policy.npy", policy)
    plot_mountaincar_maps(folder.path / "reward.png", res.reward, states, title=cfg.job)
    summary = {"true_return": float(returns.mean()), "true_return_std": float(returns.std()),
               "eval_episodes": int(m.eval_episodes), "expert_return": float(expert.mean()),
               "n_demos": int(raw.shape[0]), "model_s": model_s, "learn_s": learn_s, "eval_s": eval_s,
               "model_transitions": int(counts.sum()), "fit_status": res.status,
               "evd": None, "evd_relative": None, "reward_correlation": None, **extra}
    summary.update(res.summary)
    return summary


def run(cfg: Any, folder: Any, ctx: Any) -> dict[str, Any]:
    """Entry point shared by the five IRL jobs."""
    try:
        if cfg.env.kind == "mountaincar":
            return run_mountaincar(cfg, folder, ctx)
        return run_tabular(cfg, folder)
    except MDPError as exc:
        raise ConfigError(str(exc)) from None


WORLD_KEYS = ("evd", "evd_relative", "reward_correlation", "optimal_value", "n_demos", "learn_s", "n_states",
              "n_features")
"""The summary numbers of a gridworld or objectworld run (:func:`run_tabular`)."""
MOUNTAINCAR_KEYS = ("true_return", "true_return_std", "eval_episodes", "expert_return", "n_demos", "model_s",
                    "learn_s", "eval_s", "model_transitions")
"""The summary numbers of a MountainCar run (:func:`run_mountaincar`: every job but irl_linear)."""
APP_KEYS = ("iterations", "rl_steps", "t", "feature_match_error", "true_return_*")
"""APP's own (its result's summary) and, on MountainCar, ``true_return_<closest|last>``: the policy it did not pick."""

JOBS = {
    "irl_linear": Job(config_cls=LinearJobConfig, run=run, summary_keys=WORLD_KEYS),
    "irl_app": Job(config_cls=APPJobConfig, run=run, summary_keys=WORLD_KEYS + MOUNTAINCAR_KEYS + APP_KEYS),
    "irl_mmp": Job(config_cls=MMPJobConfig, run=run, summary_keys=WORLD_KEYS + MOUNTAINCAR_KEYS),
    "irl_maxent": Job(config_cls=MaxEntJobConfig, run=run, summary_keys=WORLD_KEYS + MOUNTAINCAR_KEYS),
    "irl_deep_maxent": Job(config_cls=DeepMaxEntJobConfig, run=run, summary_keys=WORLD_KEYS + MOUNTAINCAR_KEYS),
}
