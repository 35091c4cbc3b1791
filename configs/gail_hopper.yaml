# GAIL with a PPO generator on Hopper-v5 from 25 expert trajectories (data/demos/hopper-v5.npz,
# expert return 3408). Reward -log D (the seed's form: positive, so it carries a survival bonus on
# this terminating task; the sign-neutral -logit form makes the policy end episodes early once D
# wins). Discriminator: 100x100 tanh (seed), 2 passes per iteration, skipped while it already
# classifies both sides above 0.8 (the seed's threshold, as a skip rather than a permanent stop).
# The PPO loss runs compiled (ppo.compile: some 20 s of compiling at the start, eager where it fails).
job: gail
run:
  name: gail-hopper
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
  compile: true        # torch.compile of the minibatch loss where it works here (eager otherwise)
policy:
  hidden: [64, 64]
  activation: tanh
imitation:
  demos: data/demos/hopper-v5.npz
  num_trajectories: 25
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
