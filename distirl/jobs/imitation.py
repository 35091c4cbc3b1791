"""Imitation jobs on the actor-learner spine: GAIL, VAIL, AIRL (reward learner on the learner, its
schedule in the ``adversarial`` section, PPO or TRPO policy step), behavioural cloning, and recording
demonstrations from a checkpoint.

Every input is validated before any actor starts: the demonstration file (fields, NaN, emptiness,
spaces against the config's env) and an optional warm-start checkpoint (its architecture).
"""
from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from distirl.actors.resume import check_resume_checkpoint
from distirl.actors.runner import RL_SUMMARY_KEYS, RLJobConfig, run_rl_job
from distirl.config import REPO_ROOT, ConfigError, RunConfig
from distirl.data.demos import (
    MINARI_PREFIX,
    DemoError,
    DemoSet,
    Transitions,
    check_out_path,
    normalized_score,
    random_return,
    record_demos,
    save_demos,
)
from distirl.data.minari_io import load_demo_source
from distirl.envs.make import EnvConfig, make_env, spaces_of
from distirl.irl.absorbing import AbsorbingRewardLearner
from distirl.irl.adversarial import AdversarialConfig, AdversarialRewardLearner
from distirl.irl.airl import AIRL, AIRLConfig
from distirl.irl.bc import BC, BCConfig
from distirl.irl.gail import GAIL, GAILConfig
from distirl.irl.gcl_continuous import GCLContinuous, GCLContinuousConfig
from distirl.irl.vail import VAIL, VAILConfig
from distirl.jobs import Job
from distirl.nets.checkpoint import load_checkpoint
from distirl.nets.policy import ActorCritic, PolicyConfig
from distirl.nets.squashed import PolicyKind, make_policy
from distirl.rl.evaluation import EvalConfig
from distirl.rl.offpolicy import OFF_POLICY, policy_kind
from distirl.runs import STEP_KEYS, evaluations


@dataclass(frozen=True)
class ImitationConfig:
    """Which demonstrations, how many, and how the policy starts."""

    demos: str = "data/demos/invertedpendulum-v5.npz"
    """Demonstration file (.npz, see :mod:`distirl.data.demo_files`); relative paths resolve from the
    working directory, then from the repository root. ``minari:<dataset id>`` reads that dataset from the
    local Minari store (``MINARI_DATASETS_PATH``; never downloaded) and validates it the same way."""
    num_trajectories: int = 0
    """Use the first this many trajectories; 0 uses all. A count above the file's number of trajectories is a
    ConfigError."""
    bc_warm_start: bool = False
    """Pre-train the policy by behavioural cloning (the ``bc`` section) before the first rollout."""
    init_checkpoint: str = ""
    """Start the policy from this checkpoint (``checkpoints/last.pt`` of a run with the same policy shape)."""
    target_score: float = 0.0
    """Stop once an evaluation reaches this normalised score; 0 keeps ``eval.target_return``."""
    subsample: int = 1
    """Keep every this many expert transitions of each trajectory, from a random start (1 keeps all; the
    GAIL and DAC papers' few-demonstration protocol uses 20)."""

    def __post_init__(self) -> None:
        if self.num_trajectories < 0 or self.target_score < 0 or self.subsample < 1:
            raise ValueError("imitation.num_trajectories and imitation.target_score must be >= 0 and "
                             "imitation.subsample >= 1")


REWARD_SECTION = {"gail": "gail", "vail": "vail", "airl": "airl", "dac": "gail", "gcl_continuous": "gcl_continuous"}
"""Each adversarial job's reward learner, by its config section (DAC trains GAIL's discriminator)."""


@dataclass(frozen=True)
class ImitationJobConfig(RLJobConfig):
    """An adversarial imitation job: the job name (gail, vail, airl, gcl_continuous) picks the reward learner;
    ``dac`` is GAIL's discriminator with SAC or TD3 on a replay buffer (discriminator-actor-critic)."""

    job: str = "gail"
    imitation: ImitationConfig = ImitationConfig()
    adversarial: AdversarialConfig = AdversarialConfig()
    gail: GAILConfig = GAILConfig()
    vail: VAILConfig = VAILConfig()
    airl: AIRLConfig = AIRLConfig()
    gcl_continuous: GCLContinuousConfig = GCLContinuousConfig()
    bc: BCConfig = BCConfig()

    def __post_init__(self) -> None:
        super().__post_init__()
        off_policy = self.learner.algorithm in OFF_POLICY
        if self.learner.algorithm == "pcl":
            raise ValueError(f"job {self.job!r} cannot train learner.algorithm: pcl (the PCL learner takes no "
                             "reward learner); use job: pcl")
        if self.job == "dac" and not off_policy:
            raise ValueError(f"job 'dac' needs learner.algorithm: sac or td3, got {self.learner.algorithm!r}")
        if self.job != "dac" and off_policy:
            raise ValueError(f"{self.job} trains an on-policy learner (learner.algorithm: ppo or trpo); "
                             f"with learner.algorithm: {self.learner.algorithm} use job: dac")
        if off_policy and (self.imitation.bc_warm_start or self.imitation.init_checkpoint):
            raise ValueError("imitation.bc_warm_start and imitation.init_checkpoint start an on-policy policy; "
                             "job 'dac' starts from scratch")

    def unused_sections(self) -> dict[str, str]:
        """The policy optimiser ``learner.algorithm`` does not pick and the reward learners the job is not."""
        return super().unused_sections() | {name: f"job: {name}" for name in ("gail", "vail", "airl", "gcl_continuous")
                                            if name != REWARD_SECTION[self.job]}


@dataclass(frozen=True)
class BCJobConfig:
    """Behavioural cloning on the demonstrations, evaluated like every other job."""

    job: str = "bc"
    run: RunConfig = RunConfig()
    env: EnvConfig = EnvConfig()
    policy: PolicyConfig = PolicyConfig()
    imitation: ImitationConfig = ImitationConfig()
    bc: BCConfig = BCConfig()
    eval: EvalConfig = EvalConfig()


def resolve_path(path: str) -> Path:
    """``path`` from the working directory, else from the repository root."""
    p = Path(path)
    return p if p.is_absolute() or p.exists() else REPO_ROOT / p


def load_job_demos(env: EnvConfig, imitation: ImitationConfig) -> DemoSet:
    """The demonstrations, validated against the env's spaces; ConfigError naming key and file otherwise."""
    obs_space, act_space = spaces_of(env)
    try:
        source = imitation.demos if imitation.demos.startswith(MINARI_PREFIX) else resolve_path(imitation.demos)
        demos = load_demo_source(source, obs_space=obs_space, act_space=act_space, env_id=env.id)
    except DemoError as exc:
        raise ConfigError(f"key 'imitation.demos': {exc}") from None
    if imitation.num_trajectories > demos.num_trajectories:
        raise ConfigError(f"key 'imitation.num_trajectories': {imitation.num_trajectories} trajectories asked, but "
                          f"{demos.source} (imitation.demos) has {demos.num_trajectories} trajectories; ask for at "
                          f"most {demos.num_trajectories} (0 uses all)")
    return demos.head(imitation.num_trajectories) if imitation.num_trajectories else demos


def expert_transitions(demos: DemoSet, imitation: ImitationConfig, seed: int) -> Transitions:
    """The expert transitions after ``imitation.subsample``; a ConfigError naming the key when they number fewer
    than the trajectories used (less than one kept per trajectory: the losses then average over next to nothing,
    or over nothing and turn NaN)."""
    expert = demos.transitions(imitation.subsample, seed)
    if len(expert) < demos.num_trajectories:
        shortest = int(demos.lengths.min())
        raise ConfigError(f"key 'imitation.subsample': {imitation.subsample} keeps {len(expert)} expert transitions "
                          f"of {demos.num_transitions} in {demos.num_trajectories} trajectories of {demos.source}; "
                          f"at least one per trajectory ({demos.num_trajectories}) is needed: use a subsample "
                          f"<= {shortest} (the shortest trajectory's length)")
    return expert


def load_checkpoint_weights(path: str, env: EnvConfig, policy: PolicyConfig,
                            kind: PolicyKind = "gaussian") -> dict[str, np.ndarray]:
    """Policy weights of a checkpoint, checked against the config's architecture and actor ``kind`` (ConfigError
    otherwise)."""
    p = resolve_path(path)
    if not p.is_file():
        raise ConfigError(f"checkpoint not found: {p}")
    try:
        weights = load_checkpoint(p.read_bytes(), str(p))["weights"]
    except Exception as exc:  # any unreadable file is a config problem here
        raise ConfigError(f"{p}: not a distirl checkpoint ({type(exc).__name__}: {exc})") from None
    try:
        make_policy(*spaces_of(env), policy, kind).set_weights(weights)
    except ValueError as exc:
        raise ConfigError(f"{p}: checkpoint of another architecture than policy {policy} on {env.id}: {exc}") from None
    return weights


def make_reward_learner(name: str, *, obs_dim: int, act_dim: int, discrete: bool, config: Any,
                        schedule: AdversarialConfig, expert: Transitions,
                        seed: int) -> AdversarialRewardLearner | AbsorbingRewardLearner:
    """The reward learner of job ``name`` (gail, vail, airl, gcl_continuous; dac's is GAIL's), trained on
    ``schedule``, on absorbing-state transitions when ``schedule.absorbing``."""
    cls = {"gail": GAIL, "vail": VAIL, "airl": AIRL, "gcl_continuous": GCLContinuous}[REWARD_SECTION[name]]
    make = functools.partial(cls, act_dim=act_dim, config=config, schedule=schedule, discrete=discrete, seed=seed)
    if schedule.absorbing:
        return AbsorbingRewardLearner(make, expert=expert, obs_dim=obs_dim, obs_clip=config.obs_clip,
                                      normalize_inputs=getattr(config, "normalize_inputs", True))  # GAIL's option
    return make(obs_dim=obs_dim, expert=expert)


def reward_learner_factory(cfg: ImitationJobConfig, expert: Transitions) -> Callable[[], Any]:
    """A zero-argument factory of the job's reward learner on ``expert`` (it travels to a learner actor)."""
    obs_space, act_space = spaces_of(cfg.env)
    discrete = isinstance(act_space, gym.spaces.Discrete)
    act_dim = int(act_space.n) if discrete else int(act_space.shape[0])
    return functools.partial(make_reward_learner, cfg.job, obs_dim=int(obs_space.shape[0]), act_dim=act_dim,
                             discrete=discrete, config=getattr(cfg, REWARD_SECTION[cfg.job]),
                             schedule=cfg.adversarial, expert=expert, seed=cfg.run.seed)


def init_policy(policy: ActorCritic, *, weights: dict[str, np.ndarray] | None, bc: BCConfig | None,
                expert: Transitions | None, seed: int) -> dict[str, float]:
    """Load warm-start weights and/or run behavioural cloning on the fresh policy."""
    if weights is not None:
        policy.set_weights(weights)
    if bc is not None and expert is not None:
        return BC(policy, bc, seed=seed).fit(expert)
    return {}


def scores(rows: list[dict[str, Any]], rand: float, expert: float, threshold: float = 0.9) -> dict[str, Any]:
    """Normalised scores over the logged evaluations (:func:`~distirl.runs.evaluations`); env steps of the first
    evaluated policy at ``threshold`` and the seconds of training when its result was logged."""
    evals = evaluations(rows)
    out: dict[str, Any] = {"steps_to_0.9": None, "wall_s_to_0.9": None}
    for steps, ret, wall in evals:
        if normalized_score(ret, rand, expert) >= threshold:
            out["steps_to_0.9"], out["wall_s_to_0.9"] = steps, None if math.isnan(wall) else wall
            break
    if evals:
        out["best_normalized_score"] = max(normalized_score(ret, rand, expert) for _, ret, _ in evals)
    return out


DISCRIMINATOR_KEYS = ("expert_acc", "policy_acc", "disc_loss")
"""The reward learner's figures an adversarial job's summary carries (its last logged ones)."""
BOTTLENECK_KEYS = ("kl", "beta")
"""VAIL's too: the information bottleneck's KL and its multiplier."""
IMITATION_KEYS = (*RL_SUMMARY_KEYS, "expert_return", "random_return", "demo_trajectories", "demo_transitions",
                  "expert_transitions", "normalized_score", "best_normalized_score", "steps_to_0.9", "wall_s_to_0.9",
                  *DISCRIMINATOR_KEYS)
"""The summary numbers of :func:`run_imitation_job`."""
BC_KEYS = (*STEP_KEYS, "eval_return", "bc_loss", "bc_nll", "bc_action_error", "expert_return", "random_return",
           "fit_s", "normalized_score", "demo_trajectories")
"""The summary numbers of :func:`run_bc_job` (the ``bc_*`` figures are :meth:`distirl.irl.bc.BC.fit`'s)."""


def run_imitation_job(cfg: ImitationJobConfig, folder: Any, ctx: Any) -> dict[str, Any]:
    """Validate demos and checkpoint, wire the reward learner into the learner, train, score."""
    demos = load_job_demos(cfg.env, cfg.imitation)
    weights = load_checkpoint_weights(cfg.imitation.init_checkpoint, cfg.env, cfg.policy) \
        if cfg.imitation.init_checkpoint else None
    expert = expert_transitions(demos, cfg.imitation, cfg.run.seed)
    expert_ret = float(demos.returns().mean())
    rand = demos.meta.get("random_return")
    if rand is None:
        env = make_env(cfg.env)
        rand = random_return(env, 10, cfg.run.seed + cfg.eval.seed_offset)
        env.close()
    if cfg.imitation.target_score > 0:
        target = rand + cfg.imitation.target_score * (expert_ret - rand)
        cfg = replace(cfg, eval=replace(cfg.eval, target_return=target))
    factory = reward_learner_factory(cfg, expert)
    policy_init = None
    if weights is not None or cfg.imitation.bc_warm_start:
        policy_init = functools.partial(init_policy, weights=weights, seed=cfg.run.seed,
                                        bc=cfg.bc if cfg.imitation.bc_warm_start else None, expert=expert)
    extra: dict[str, Any] = dict(reward_learner=factory)
    if policy_init is not None:
        extra["policy_init"] = policy_init
    summary = run_rl_job(cfg, folder, ctx, learner_extra=extra)
    summary.update(expert_return=expert_ret, random_return=rand, demo_trajectories=demos.num_trajectories,
                   demo_transitions=demos.num_transitions, expert_transitions=len(expert),
                   demos=str(cfg.imitation.demos),
                   normalized_score=normalized_score(summary["eval_return"], rand, expert_ret),
                   **scores(folder.rows, rand, expert_ret))
    last = {}
    for row in folder.rows:
        last.update({k: v for k, v in row.items() if k in DISCRIMINATOR_KEYS + BOTTLENECK_KEYS
                     and isinstance(v, (int, float))})
    summary.update(last)
    folder.plot("eval_return", x="step", hlines={"expert": expert_ret, "random": rand},
                title=f"{cfg.job} ({cfg.learner.algorithm}) on {cfg.env.id}")
    return summary


def run_bc_job(cfg: BCJobConfig, folder: Any, ctx: Any) -> dict[str, Any]:
    """Behavioural cloning in this process (no actors needed): fit, evaluate, score."""
    from distirl.rl.learner import Learner, LearnerConfig
    from distirl.rl.ppo import PPOConfig

    demos = load_job_demos(cfg.env, cfg.imitation)
    expert = expert_transitions(demos, cfg.imitation, cfg.run.seed)
    t0 = time.perf_counter()
    learner = Learner(env=cfg.env, policy=cfg.policy, ppo=PPOConfig(), learner=LearnerConfig(),
                      evaluation=cfg.eval, seed=cfg.run.seed)
    metrics = BC(learner.policy, cfg.bc, seed=cfg.run.seed).fit(expert)
    fit_s = time.perf_counter() - t0
    ret = learner.evaluate()
    rand = demos.meta.get("random_return")
    rand = float("nan") if rand is None else float(rand)           # null or absent: not known
    expert_ret = float(demos.returns().mean())
    folder.log(0, metrics | {"eval_return": ret, "fit_s": fit_s})
    (folder.checkpoints / "last.pt").write_bytes(learner.state())
    return metrics | {"eval_return": ret, "expert_return": expert_ret, "random_return": rand, "fit_s": fit_s,
                      "normalized_score": normalized_score(ret, rand, expert_ret), "env_steps": 0,
                      "demo_trajectories": demos.num_trajectories, "env_id": cfg.env.id}


def checkpoint_policy(checkpoint: str | Path) -> tuple[Any, Any]:
    """The resolved config of a run folder and its policy with the weights of ``checkpoint``
    (``runs/<name>/checkpoints/<file>.pt``; the run's config.yaml is read); ConfigError naming the file otherwise."""
    from distirl.jobs.training import resolve_config

    ckpt = Path(checkpoint)
    if not ckpt.is_file():
        raise ConfigError(f"--checkpoint {ckpt}: the checkpoint file does not exist"
                          + (" (it is a folder; give runs/<name>/checkpoints/<file>.pt)" if ckpt.is_dir() else ""))
    config_path = ckpt.parent.parent / "config.yaml"
    if not config_path.is_file():
        raise ConfigError(f"--checkpoint {ckpt}: no config.yaml at {config_path} (expected runs/<name>/checkpoints/)")
    _, cfg = resolve_config(config_path)
    kind = policy_kind(cfg.learner.algorithm)             # a SAC, TD3 or DAC run's off-policy actor
    policy = make_policy(*spaces_of(cfg.env), cfg.policy, kind)
    policy.set_weights(load_checkpoint_weights(str(ckpt), cfg.env, cfg.policy, kind))
    return cfg, policy


def record(checkpoint: str | Path, *, episodes: int, out: str | Path | None = None, seed: int = 0,
           stochastic: bool = False, minari_id: str | None = None) -> tuple[Path, str]:
    """``launch.py record``: ``episodes`` episodes of a checkpoint's policy (its mean action unless ``stochastic``)
    saved to the .npz ``out`` and/or the local Minari dataset ``minari_id``; returns the .npz (else the
    dataset's folder) and a one-line description."""
    if episodes < 1:
        raise ConfigError(f"--episodes must be >= 1, got {episodes}")
    if out is None and not minari_id:
        raise ConfigError("record needs --out FILE.npz, --minari-id ID or both")
    if minari_id:
        from distirl.data.minari_io import check_dataset_id

        try:                                    # before recording: extra installed, id well formed and free
            check_dataset_id(minari_id, exists=False)
        except DemoError as exc:
            raise ConfigError(f"--minari-id {minari_id}: {exc}") from None
    if out is not None:
        try:                                    # before recording: a writable file path
            check_out_path(out, "--out")
        except DemoError as exc:
            raise ConfigError(str(exc)) from None
    cfg, policy = checkpoint_policy(checkpoint)
    env = make_env(cfg.env)
    command = (f"python launch.py record --checkpoint {checkpoint} --episodes {episodes}"
               + (f" --out {out}" if out is not None else "") + (f" --minari-id {minari_id}" if minari_id else "")
               + f" --seed {seed}" + (" --stochastic" if stochastic else ""))
    try:
        demos = record_demos(policy, env, env_id=cfg.env.id, episodes=episodes, seed=seed,
                             command=command, deterministic=not stochastic)
    finally:
        env.close()
    written = []
    path = None
    if out is not None:
        path = save_demos(demos, out)
        written.append(f"{path} ({path.stat().st_size / 1e6:.2f} MB)")
    if minari_id:
        from distirl.data.minari_io import check_dataset_id, to_minari

        try:
            to_minari(demos, minari_id)
        except DemoError as exc:
            raise ConfigError(f"--minari-id {minari_id}: {exc}") from None
        folder = check_dataset_id(minari_id, exists=True)
        path = path or folder
        written.append(f"{MINARI_PREFIX}{minari_id} ({folder})")
    r = demos.returns()
    return Path(path), (f"recorded {demos.num_trajectories} episodes, {demos.num_transitions} steps, return "
                        f"{r.mean():.1f} +- {r.std():.1f} (random {demos.meta['random_return']:.1f}) -> "
                        + " and ".join(written))


# --resume restores the checkpoint's reward learner state into a fresh one of the job's kind before anything is written
JOBS = {name: Job(config_cls=ImitationJobConfig, run=run_imitation_job, workers="workers.num_workers",
                  check_resume=functools.partial(check_resume_checkpoint, reward_learner=lambda cfg: (
                      reward_learner_factory(cfg, expert_transitions(load_job_demos(cfg.env, cfg.imitation),
                                                                     cfg.imitation, cfg.run.seed))())),
                  summary_keys=IMITATION_KEYS + (BOTTLENECK_KEYS if name == "vail" else ()))
        for name in ("gail", "vail", "airl", "dac", "gcl_continuous")}
# bc fits in one go: no check_resume, --resume is refused
JOBS["bc"] = Job(config_cls=BCJobConfig, run=run_bc_job, summary_keys=BC_KEYS)
