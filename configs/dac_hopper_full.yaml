# configs/dac_hopper.yaml's settings (the paper's WGAN-GP penalty on interpolates, the actor's step size halved every
# 100k gradient steps) on all 25 shipped expert trajectories, none subsampled (24,611 transitions; the regime that
# favours behavioural cloning). Target: normalised score >= 0.9 within 200k env steps.
job: dac
run:
  name: dac-hopper-full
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
  num_trajectories: 25
  subsample: 1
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
