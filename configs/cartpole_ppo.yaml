# PPO on CartPole-v1 (discrete actions); the serial-mode learning test uses these settings.
job: ppo
run:
  name: cartpole-ppo
  total_env_steps: 150000
env:
  id: CartPole-v1
  num_envs: 8
rollout:
  fragment_length: 64
learner:
  train_batch_size: 1024
ppo:
  lr: 0.001
  epochs: 4
  minibatch_size: 256
  ent_coef: 0.0
  gamma: 0.99
  lam: 0.95
eval:
  every_updates: 5
  episodes: 5
  target_return: 490
