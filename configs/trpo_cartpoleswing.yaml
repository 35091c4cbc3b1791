# TRPO on the Quanser CartpoleSwing, short pole, in the long (10,000-step, 20 s, max return 20,000) episodes of
# the report's CartpoleSwingShort-v0, with its TRPO settings (gamma 0.998, tau/lambda 0.97, max KL 0.01,
# damping 0.1, L-BFGS value fit of 25 iterations, batch 15,000 steps). The report's training return passed 9000
# at about 100 iterations (1.5M steps) without holding the pole up. A row of its MPC-versus-TRPO comparison.
# Without an entropy bonus this config reached 255.0 at best (one seed, 2M steps); with an entropy bonus and 4M
# steps, configs/trpo_cartpoleswing_entropy.yaml, one of two seeds passed 9,000 (BENCHMARKS.md, "TRPO and PPO").
job: trpo
run:
  name: trpo-cartpoleswing
  total_env_steps: 2000000
env:
  id: distirl/CartpoleSwing-v0
  max_episode_steps: 10000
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
  every_updates: 20
  episodes: 10
workers:
  num_workers: 2
