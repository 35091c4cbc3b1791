# PPO on Hopper-v5 for 1M env steps with the clipped surrogate (the expert's settings, configs/expert_hopper.yaml):
# the baseline of configs/ppo_hopper_klpen.yaml, which differs only in ppo.objective (BENCHMARKS.md, "TRPO and PPO").
job: ppo
run:
  name: ppo-hopper-clip
  total_env_steps: 1000000
env:
  id: Hopper-v5
  num_envs: 8
rollout:
  fragment_length: 256
learner:
  train_batch_size: 4096
  max_policy_lag: 1
ppo:
  lr: 0.0003
  epochs: 10
  minibatch_size: 128
  gamma: 0.99
  lam: 0.95
  clip: 0.2
  objective: clip
  ent_coef: 0.0
  vf_clip: 0.0
policy:
  hidden: [64, 64]
  activation: tanh
  init_log_std: 0.0
eval:
  every_updates: 10
  episodes: 10
workers:
  num_workers: 2
