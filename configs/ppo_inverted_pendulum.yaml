# PPO on InvertedPendulum-v5 with 2 rollout workers (the spine's acceptance job: eval return >= 950 in < 5 min).
job: ppo
run:
  name: ppo-inverted-pendulum
  total_env_steps: 500000
  max_wall_s: 290
env:
  id: InvertedPendulum-v5
  num_envs: 8
rollout:
  fragment_length: 64
learner:
  train_batch_size: 4096
  max_policy_lag: 1
ppo:
  lr: 0.0003
  epochs: 10
  minibatch_size: 256
  gamma: 0.99
  lam: 0.95
  clip: 0.2
eval:
  every_updates: 3
  episodes: 10
  target_return: 1000
workers:
  num_workers: 2
