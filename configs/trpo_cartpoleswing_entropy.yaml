# TRPO on the Quanser CartpoleSwing in the report's long (10,000-step, max return 20,000) episodes, with the
# report's settings (as configs/trpo_cartpoleswing.yaml) plus an entropy bonus of 0.005, 4M env steps and an
# evaluation every 10 updates. Strongly seed-dependent: seed 1 passed 9,000 on four evaluations (best 9,120.2,
# kept in checkpoints/best.pt; training return at most 8,484.8), seed 0 never swung up (BENCHMARKS.md, "TRPO and PPO").
# python launch.py --config configs/trpo_cartpoleswing_entropy.yaml --workers 2 [--set run.seed=S]
job: trpo
run:
  name: trpo-cartpoleswing-entropy
  total_env_steps: 4000000
env:
  id: distirl/CartpoleSwing-v0
  max_episode_steps: 10000
  num_envs: 8
rollout:
  fragment_length: 256
learner:
  algorithm: trpo
  train_batch_size: 15000
  max_policy_lag: 1
trpo:
  gamma: 0.998
  lam: 0.97
  max_kl: 0.01
  damping: 0.1
  vf_optimizer: lbfgs
  vf_iters: 25
  ent_coef: 0.005
policy:
  hidden: [64, 64]
  activation: tanh
eval:
  every_updates: 10
  episodes: 10
workers:
  num_workers: 2
