# SAC on Hopper-v5 at Stable-Baselines3's MuJoCo settings (bench.sac_baseline runs SB3's SAC from this file).
# Target: deterministic eval return >= 3000 within 300k env steps.
job: sac
run:
  name: sac-hopper
  total_env_steps: 300000
  checkpoint_every: 40
env:
  id: Hopper-v5
  num_envs: 1
rollout:
  fragment_length: 50
learner:
  algorithm: sac
  train_batch_size: 250
policy:
  hidden: [256, 256]
  activation: relu
sac:
  lr: 0.0003
  gamma: 0.99
  tau: 0.005
  batch_size: 256
  buffer_size: 1000000
  learning_starts: 10000
  updates_per_step: 1.0
eval:
  every_updates: 40
  episodes: 10
workers:
  num_workers: 1
