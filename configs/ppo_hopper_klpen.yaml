# PPO on Hopper-v5 for 1M env steps with the KL-penalised surrogate and the adaptive beta of Schulman et al. 2017
# (section 4: d_targ 0.01, beta halved below d_targ / 1.5 and doubled above 1.5 d_targ), everything else as
# configs/ppo_hopper_clip.yaml, its baseline (BENCHMARKS.md, "TRPO and PPO").
job: ppo
run:
  name: ppo-hopper-klpen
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
  minibatch_size: 128
  gamma: 0.99
  lam: 0.95
  clip: 0.2
  objective: kl_penalty
  kl_beta: 1.0
  kl_target: 0.01
  ent_coef: 0.0
  vf_clip: 0.0
policy:
  hidden: [64, 64]
  activation: tanh
  init_log_std: 0.0
eval:
  every_updates: 10
  episodes: 10
workers:
  num_workers: 2
