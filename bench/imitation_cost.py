"""Cost of imitation over plain RL: seconds per learner iteration on one fixed Hopper-v5 batch.

PPO alone vs PPO + GAIL vs PPO + VAIL (and TRPO, TRPO + GAIL), at the settings of the shipped configs (batch 4096;
PPO as ``configs/gail_hopper.yaml`` has it: 10 epochs x minibatch 128, its ``ppo.compile``; GAIL 2 and VAIL 3
discriminator passes with minibatch 512; 25 expert trajectories). Interleaved repetitions, median per variant, ratio
to PPO measured in the same run; also the admission's log-probability audit of the same batch
(:mod:`distirl.rl.behaviour`) as a share of each variant's update. Usage: ``python -m bench.imitation_cost
[--reps 5]``; the last line printed is one JSON object.
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import statistics
import time

from distirl.config import REPO_ROOT, load_yaml
from distirl.config import build as build_config
from distirl.data.demos import load_demos
from distirl.envs.make import EnvConfig, spaces_of
from distirl.irl.adversarial import AdversarialConfig
from distirl.irl.gail import GAILConfig
from distirl.irl.vail import VAILConfig
from distirl.jobs.imitation import make_reward_learner
from distirl.nets.policy import PolicyConfig
from distirl.rl.behaviour import fragment_log_probs
from distirl.rl.learner import Learner, LearnerConfig
from distirl.rl.ppo import PPOConfig
from distirl.rl.rollout import RolloutConfig, Sampler
from distirl.rl.trpo import TRPOConfig


def build(variant: str, env: EnvConfig, policy: PolicyConfig, expert) -> Learner:
    """A learner for one variant: '<algorithm>' or '<algorithm>+<reward learner>'."""
    algo, _, irl = variant.partition("+")
    obs_space, act_space = spaces_of(env)
    extra = {}
    if irl:
        cfg = {"gail": GAILConfig(minibatch_size=512), "vail": VAILConfig(minibatch_size=512)}[irl]
        schedule = AdversarialConfig(disc_updates={"gail": 2, "vail": 3}[irl])
        extra = dict(reward_learner=functools.partial(make_reward_learner, irl, obs_dim=obs_space.shape[0],
                                                      act_dim=act_space.shape[0], discrete=False, config=cfg,
                                                      schedule=schedule, expert=expert, seed=0))
    learner_cfg = LearnerConfig(algorithm=algo, train_batch_size=4096, max_policy_lag=10**9)
    ppo = build_config(PPOConfig, load_yaml(REPO_ROOT / "configs/gail_hopper.yaml")["ppo"], prefix="ppo")
    return Learner(env=env, policy=policy, ppo=ppo,
                   trpo=TRPOConfig(), learner=learner_cfg, **extra)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--reps", type=int, default=5)
    args = p.parse_args()
    env = EnvConfig(id="Hopper-v5", num_envs=8)
    policy = PolicyConfig(hidden=(64, 64))
    expert = load_demos("data/demos/hopper-v5.npz").transitions()
    sampler = Sampler(env=env, policy=policy, rollout=RolloutConfig(fragment_length=512), actor_id=0, seed=0)
    fragment = sampler.sample()
    sampler.close()
    variants = ["ppo", "ppo+gail", "ppo+vail", "trpo", "trpo+gail"]
    learners = {v: build(v, env, policy, expert) for v in variants}
    times: dict[str, list[float]] = {v: [] for v in variants}
    audit: list[float] = []
    for _ in range(args.reps):
        for v in variants:
            learner = learners[v]
            honest = dataclasses.replace(fragment, policy_version=learner.version,
                                         log_probs=fragment_log_probs(learner.policy, fragment))
            t0 = time.perf_counter()
            learner.check_behaviour(honest)
            audit.append(time.perf_counter() - t0)
            learner.add(fragment)
            t0 = time.perf_counter()
            learner.update()
            times[v].append(time.perf_counter() - t0)
    med = {v: statistics.median(t) for v, t in times.items()}
    audit_s = statistics.median(audit)
    out = {"machine": "2-core CPU, shared", "batch": fragment.num_steps, "reps": args.reps,
           "median_s_per_iteration": {v: round(m, 3) for v, m in med.items()},
           "ratio_to_ppo": {v: round(m / med["ppo"], 3) for v, m in med.items()},
           "ratio_trpo_gail_to_trpo": round(med["trpo+gail"] / med["trpo"], 3),
           "audit_s_per_batch": round(audit_s, 5),
           "audit_share_of_update": {v: round(audit_s / m, 4) for v, m in med.items()}}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
