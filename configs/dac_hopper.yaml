# Discriminator-actor-critic on Hopper-v5 (Kostrikov et al. 2019): SAC at configs/sac_hopper.yaml's settings but the
# reference's step sizes (Adam 1e-3, the actor's halved every 100k gradient steps), the GAIL discriminator (the paper's
# WGAN-GP penalty on interpolates, reward -logit D) relabelling replay samples, absorbing states, 4 expert trajectories
# subsampled 1 in 20. Target: normalised score >= 0.9 within 200k env steps.
job: dac
run:
  name: dac-hopper
  total_env_steps: 200000
  checkpoint_every: 40
env:
  id: Hopper-v5
  num_envs: 1
rollout:
  fragment_length: 50
learner:
  algorithm: sac
  train_batch_size: 250
policy:
  hidden: [256, 256]
  activation: relu
sac:
  lr: 0.001
  batch_size: 256
  learning_starts: 10000
  actor_lr_halving: 100000
adversarial:
  disc_updates: 1
  absorbing: true
imitation:
  demos: data/demos/hopper-v5.npz
  num_trajectories: 4
  subsample: 20
  target_score: 0.9
gail:
  hidden: [100, 100]
  reward_form: logit
  grad_penalty: 10.0
  grad_penalty_form: interpolates
  lr: 0.001
eval:
  every_updates: 40
  episodes: 10
workers:
  num_workers: 1
