# Discriminator-actor-critic on InvertedPendulum-v5 from 4 shipped expert trajectories subsampled 1 in 20
# (200 transitions): SAC on a replay buffer whose rewards the GAIL discriminator relabels at sampling time,
# absorbing states on (the pole falling leads to a learned absorbing state, so surviving earns nothing by itself).
job: dac
run:
  name: dac-invertedpendulum
  total_env_steps: 30000
env:
  id: InvertedPendulum-v5
  num_envs: 1
rollout:
  fragment_length: 50
learner:
  algorithm: sac
  train_batch_size: 250
policy:
  hidden: [64, 64]
  activation: relu
sac:
  learning_starts: 1000
  batch_size: 256
  lr: 0.001
adversarial:
  disc_updates: 1
  absorbing: true
imitation:
  demos: data/demos/invertedpendulum-v5.npz
  num_trajectories: 4
  subsample: 20
  target_score: 0.9
gail:
  hidden: [100, 100]
  reward_form: logit
  grad_penalty: 10.0
  lr: 0.001
eval:
  every_updates: 8
  episodes: 10
workers:
  num_workers: 1
