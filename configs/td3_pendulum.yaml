# TD3 on Pendulum-v1 (the quick check of the deterministic off-policy learner; the learning test uses these
# settings).
job: td3
run:
  name: td3-pendulum
  total_env_steps: 20000
env:
  id: Pendulum-v1
  num_envs: 1
rollout:
  fragment_length: 50
learner:
  algorithm: td3
  train_batch_size: 200
policy:
  hidden: [64, 64]
  activation: relu
td3:
  learning_starts: 1000
  batch_size: 128
  lr: 0.001
eval:
  every_updates: 10
  episodes: 5
  target_return: -200
workers:
  num_workers: 1
