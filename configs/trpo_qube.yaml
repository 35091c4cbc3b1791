# TRPO on the Quanser Qube (max return 6), with the EI339 report's best Qube settings (gamma 0.995,
# tau/lambda 0.97, max KL 0.01, damping 0.1, L-BFGS value fit of 25 iterations, batch 18,000 steps).
# The report's Qube converged after about 300 iterations (5.4M steps) to 5.09. A row of its MPC-versus-TRPO
# comparison. Without an entropy bonus this config peaked at 2.29 (one seed); the setting that passes 5.0
# (best evaluations 5.51 and 5.52 on two seeds) is configs/trpo_qube_entropy.yaml (BENCHMARKS.md, "TRPO and PPO").
job: trpo
run:
  name: trpo-qube
  total_env_steps: 6000000
env:
  id: distirl/Qube-v0
  num_envs: 8
rollout:
  fragment_length: 256
learner:
  algorithm: trpo
  train_batch_size: 18000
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
