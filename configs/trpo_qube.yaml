# TRPO on the Quanser Qube (max return 6), with the EI339 report's TRPO settings (gamma 0.998,
# tau/lambda 0.97, max KL 0.01, damping 0.1, L-BFGS value fit of 25 iterations, batch 15,000 steps).
# The row of the report's MPC-versus-TRPO comparison (issue 6); not yet run to completion.
job: trpo
run:
  name: trpo-qube
  total_env_steps: 3000000
env:
  id: distirl/Qube-v0
  num_envs: 8
rollout:
  fragment_length: 256
learner:
  algorithm: trpo
  train_batch_size: 15000
  max_policy_lag: 1
trpo:
  gamma: 0.998
  lam: 0.97
  max_kl: 0.01
  damping: 0.1
  vf_optimizer: lbfgs
  vf_iters: 25
policy:
  hidden: [64, 64]
  activation: tanh
eval:
  every_updates: 5
  episodes: 10
workers:
  num_workers: 2
