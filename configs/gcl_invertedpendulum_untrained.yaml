# The control of configs/gcl_invertedpendulum.yaml: the same run with the reward network never trained
# (adversarial.disc_updates: 0), so r(s, a) stays at its random initial weights. What this run scores is what the
# pipeline (absorbing states, PPO's entropy bonus) earns on InvertedPendulum without any learned reward.
job: gcl_continuous
run:
  name: gcl-invertedpendulum-untrained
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
  disc_updates: 0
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
