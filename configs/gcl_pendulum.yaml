# Guided cost learning (Finn et al. 2016) on Pendulum-v1 from 25 shipped expert trajectories (configs/
# expert_pendulum.yaml): a learned reward r(s, a), log Z importance-sampled from the mixture of policy samples and a
# behaviour-cloned density of the demonstrations, the lecture's discriminator form as the loss, and PPO with an
# entropy bonus on r. Pendulum never terminates, so r alone decides what is learned:
# configs/gcl_pendulum_untrained.yaml (r never trained) is the control. Stops at normalised score 0.9.
job: gcl_continuous
run:
  name: gcl-pendulum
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
  disc_updates: 1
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
