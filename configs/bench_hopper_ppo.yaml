# PPO on Hopper-v5 at the settings the peer benchmark uses for every library
# (train batch 4096, minibatch 256, 10 epochs, 64x64 tanh networks).
job: ppo
run:
  name: bench-hopper-ppo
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
  minibatch_size: 256
  gamma: 0.99
  lam: 0.95
policy:
  hidden: [64, 64]
  activation: tanh
eval:
  every_updates: 25
workers:
  num_workers: 2
