# VAIL (variational discriminator bottleneck) with a PPO generator on Hopper-v5 from 25 expert
# trajectories. Seed settings: hidden 100, z 4, I_c 0.5, alpha_beta 1e-4, 3 discriminator passes per
# iteration; beta follows dual ascent and is kept across updates. Reward -log D(mu(s, a)).
job: vail
run:
  name: vail-hopper
  total_env_steps: 3000000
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
  disc_updates: 3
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
  num_trajectories: 25
vail:
  hidden: 100
  z_size: 4
  i_c: 0.5
  alpha_beta: 0.0001
  reward_form: neg_log_d
  minibatch_size: 512
  lr: 0.0003
eval:
  every_updates: 10
  episodes: 10
workers:
  num_workers: 2
