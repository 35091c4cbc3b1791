# PPO's KL-penalised surrogate with the adaptive beta (Schulman et al. 2017, section 4) on InvertedPendulum-v5,
# everything else as configs/ppo_inverted_pendulum.yaml (the clipped surrogate), its baseline.
job: ppo
run:
  name: ppo-klpen-inverted-pendulum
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
  objective: kl_penalty
  kl_beta: 1.0
  kl_target: 0.01
eval:
  every_updates: 3
  episodes: 10
  target_return: 1000
workers:
  num_workers: 2
