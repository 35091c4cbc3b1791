# SAC on Pendulum-v1 (the quick off-policy check; the learning test uses these settings).
job: sac
run:
  name: sac-pendulum
  total_env_steps: 20000
env:
  id: Pendulum-v1
  num_envs: 1
rollout:
  fragment_length: 50
learner:
  algorithm: sac
  train_batch_size: 200
policy:
  hidden: [64, 64]
  activation: relu
sac:
  learning_starts: 1000
  batch_size: 128
  lr: 0.001
eval:
  every_updates: 10
  episodes: 5
  target_return: -200
workers:
  num_workers: 1
