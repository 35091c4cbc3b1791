# GAIL + PPO on InvertedPendulum-v5 from 4 expert trajectories subsampled 1 in 20 (about 200 transitions), with the
# shipped reward -log D (positive: surviving earns return before D has learned anything).
job: gail
run:
  name: gail-invertedpendulum-sub20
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
  num_trajectories: 4
  subsample: 20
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
