# GAIL with a PPO generator on Hopper-v5 from 4 expert trajectories subsampled 1 in 20 (about 200 transitions,
# the data of configs/dac_hopper.yaml and configs/bc_hopper_sub20.yaml), otherwise configs/gail_hopper.yaml's
# settings (reward -log D). Target: normalised score 0.9; stops there.
job: gail
run:
  name: gail-hopper-sub20
  total_env_steps: 1000000
  checkpoint_every: 10
env:
  id: Hopper-v5
  num_envs: 8
rollout:
  fragment_length: 256
learner:
  train_batch_size: 4096
  max_policy_lag: 1
adversarial:
  disc_updates: 2
  stop_accuracy: 0.8
  stop_permanent: false
ppo:
  lr: 0.0003
  epochs: 10
  minibatch_size: 128
  gamma: 0.99
  lam: 0.95
  clip: 0.2
  vf_clip: 0.0
  ent_coef: 0.001
policy:
  hidden: [64, 64]
  activation: tanh
imitation:
  demos: data/demos/hopper-v5.npz
  num_trajectories: 4
  subsample: 20
  target_score: 0.9
gail:
  hidden: [100, 100]
  reward_form: neg_log_d
  minibatch_size: 512
  lr: 0.0003
eval:
  every_updates: 10
  episodes: 10
workers:
  num_workers: 2
