# TRPO on the Quanser Qube (max return 6) with the EI339 report's Qube settings (as configs/trpo_qube.yaml) plus an
# entropy bonus of 0.01 in the surrogate. Two seeds passed the report's 5.09 from about 3M steps: best evaluations
# 5.51 and 5.52 (kept in checkpoints/best.pt), final 5.43 and 5.02 (BENCHMARKS.md, "TRPO and PPO").
# python launch.py --config configs/trpo_qube_entropy.yaml --workers 2 [--set run.seed=S]
job: trpo
run:
  name: trpo-qube-entropy
  total_env_steps: 6000000
env:
  id: distirl/Qube-v0
  num_envs: 8
rollout:
  fragment_length: 256
learner:
  algorithm: trpo
  train_batch_size: 18000
  max_policy_lag: 1
trpo:
  gamma: 0.995
  lam: 0.97
  max_kl: 0.01
  damping: 0.1
  vf_optimizer: lbfgs
  vf_iters: 25
  ent_coef: 0.01
policy:
  hidden: [64, 64]
  activation: tanh
eval:
  every_updates: 10
  episodes: 10
workers:
  num_workers: 2
