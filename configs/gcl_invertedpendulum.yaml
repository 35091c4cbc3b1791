# Guided cost learning (Finn et al. 2016) on InvertedPendulum-v5 from 25 shipped expert trajectories: a learned
# reward r(s, a), log Z importance-sampled from the mixture of policy samples and a behaviour-cloned density of the
# demonstrations, the lecture's discriminator form as the loss, and PPO with an entropy bonus on r. Absorbing states
# on, so no sign of r pays for surviving or for falling by itself (though an untrained r already prefers one or the
# other: configs/gcl_invertedpendulum_untrained.yaml is the control). Stops at normalised score 0.9.
job: gcl_continuous
run:
  name: gcl-invertedpendulum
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
  absorbing: true
ppo:
  lr: 0.0003
  epochs: 10
  minibatch_size: 256
  gamma: 0.99
  lam: 0.95
  clip: 0.2
  vf_clip: 0.0
  ent_coef: 0.01
imitation:
  demos: data/demos/invertedpendulum-v5.npz
  num_trajectories: 25
  target_score: 0.9
gcl_continuous:
  hidden: [64, 64]
  objective: discriminator
  minibatch_size: 512
eval:
  every_updates: 3
  episodes: 10
workers:
  num_workers: 2
