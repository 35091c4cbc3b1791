# The control for configs/gcl_pendulum.yaml: the same run with the reward never trained
# (adversarial.disc_updates: 0), so PPO climbs a randomly initialised r(s, a).
job: gcl_continuous
run:
  name: gcl-pendulum-untrained
  total_env_steps: 600000
  max_wall_s: 900
env:
  id: Pendulum-v1
  num_envs: 4
rollout:
  fragment_length: 256
learner:
  train_batch_size: 4096
  max_policy_lag: 1
adversarial:
  disc_updates: 0
ppo:
  lr: 0.001
  epochs: 10
  minibatch_size: 256
  gamma: 0.9
  lam: 0.95
  clip: 0.2
  ent_coef: 0.01
imitation:
  demos: data/demos/pendulum-v1.npz
  num_trajectories: 25
  target_score: 0.9
gcl_continuous:
  hidden: [64, 64]
  objective: discriminator
  minibatch_size: 512
eval:
  every_updates: 5
  episodes: 10
workers:
  num_workers: 1
