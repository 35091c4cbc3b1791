# PPO on Pendulum-v1's own reward at configs/gcl_pendulum.yaml's PPO settings (no entropy bonus): the scale for guided
# cost learning's env steps. Stops at an evaluation return of -253, normalised 0.9 against the shipped
# demonstrations (expert -132, random -1,346).
job: ppo
run:
  name: ppo-pendulum
  total_env_steps: 600000
  max_wall_s: 900
env:
  id: Pendulum-v1
  num_envs: 4
rollout:
  fragment_length: 256
learner:
  train_batch_size: 4096
  max_policy_lag: 1
ppo:
  lr: 0.001
  epochs: 10
  minibatch_size: 256
  gamma: 0.9
  lam: 0.95
  clip: 0.2
eval:
  every_updates: 5
  episodes: 10
  target_return: -253
workers:
  num_workers: 1
