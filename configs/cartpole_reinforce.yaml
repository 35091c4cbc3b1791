# REINFORCE (reward-to-go, learned value baseline) on CartPole-v1 (discrete actions); stops at eval >= 475.
# Fragments of 128 steps cut episodes; the reward-to-go bootstraps from the baseline there
# (distirl/rl/reinforce.py). The serial-mode learning test uses these settings.
job: reinforce
run:
  name: cartpole-reinforce
  total_env_steps: 150000
env:
  id: CartPole-v1
  num_envs: 8
rollout:
  fragment_length: 128
learner:
  algorithm: reinforce
  train_batch_size: 2048
reinforce:
  lr: 0.005
  gamma: 0.99
  baseline: true
  vf_lr: 0.001
  vf_iters: 80
  normalize_advantages: true
eval:
  every_updates: 2
  episodes: 5
  target_return: 475
