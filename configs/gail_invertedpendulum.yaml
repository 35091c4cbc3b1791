# GAIL (PPO generator) on InvertedPendulum-v5 from 25 shipped expert trajectories
# (data/demos/invertedpendulum-v5.npz); stops at normalised score 0.9. Reward -log D (positive: on this
# task survival alone earns return, so this run exercises the pipeline more than it tests imitation;
# the sign-neutral -logit form makes the policy end episodes early once D wins).
job: gail
run:
  name: gail-invertedpendulum
  total_env_steps: 500000
  max_wall_s: 580
env:
  id: InvertedPendulum-v5
  num_envs: 8
rollout:
  fragment_length: 64
learner:
  train_batch_size: 4096
  max_policy_lag: 1
adversarial:
  disc_updates: 1
ppo:
  lr: 0.0003
  epochs: 10
  minibatch_size: 256
  gamma: 0.99
  lam: 0.95
  clip: 0.2
  vf_clip: 0.0
imitation:
  demos: data/demos/invertedpendulum-v5.npz
  num_trajectories: 25
  target_score: 0.9
gail:
  hidden: [100, 100]
  reward_form: neg_log_d
  minibatch_size: 512
eval:
  every_updates: 3
  episodes: 10
workers:
  num_workers: 2
