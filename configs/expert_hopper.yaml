# PPO expert on Hopper-v5 (target: deterministic eval return >= 3000), whose checkpoint
# `python launch.py record` turns into data/demos/hopper-v5.npz.
job: ppo
run:
  name: expert-hopper
  total_env_steps: 3000000
  checkpoint_every: 5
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
  ent_coef: 0.0
  vf_clip: 0.0
policy:
  hidden: [64, 64]
  activation: tanh
  init_log_std: 0.0
eval:
  every_updates: 10
  episodes: 10
  target_return: 3300
workers:
  num_workers: 2
