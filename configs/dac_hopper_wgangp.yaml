# Discriminator-actor-critic on Hopper-v5 with the DAC paper's discriminator schedule and penalty: configs/dac_hopper.yaml
# with one discriminator step of 100 replay rows per env step (sac.reward_rows = 100 x learner.train_batch_size) and
# the WGAN-GP penalty, (||grad logit D|| - 1)^2 on interpolates of expert and policy inputs, in place of the
# zero-centred one (which lets D separate the 200 expert transitions for good at this ratio, docs/notes/history.md).
# 4 expert trajectories subsampled 1 in 20. Target: normalised score >= 0.9 within 200k env steps.
job: dac
run:
  name: dac-hopper-wgangp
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
  lr: 0.0003
  batch_size: 256
  learning_starts: 10000
  reward_rows: 25000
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
  minibatch_size: 100
  lr: 0.001
eval:
  every_updates: 40
  episodes: 10
workers:
  num_workers: 1
