# TRPO on the Quanser BallBalancer (max return 1000), with the EI339 report's BallBalancer settings (gamma 0.995,
# tau/lambda 0.97, max KL 0.01, damping 0.1, L-BFGS value fit of 25 iterations, batch 15,000 steps).
# The report's run converged after about 200 iterations (3M steps) to 703.6. A row of its MPC-versus-TRPO
# comparison.
job: trpo
run:
  name: trpo-ballbalancer
  total_env_steps: 3000000
env:
  id: distirl/BallBalancer-v0
  num_envs: 8
rollout:
  fragment_length: 256
learner:
  algorithm: trpo
  train_batch_size: 15000
  max_policy_lag: 1
trpo:
  gamma: 0.995
  lam: 0.97
  max_kl: 0.01
  damping: 0.1
  vf_optimizer: lbfgs
  vf_iters: 25
policy:
  hidden: [64, 64]
  activation: tanh
eval:
  every_updates: 10
  episodes: 10
workers:
  num_workers: 2
