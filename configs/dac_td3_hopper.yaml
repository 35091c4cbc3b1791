# Discriminator-actor-critic on Hopper-v5 with TD3 as the policy learner, as the DAC paper's reference runs it
# (Kostrikov et al. 2019: 400 x 300 actor and critics, Adam 1e-3, batch 100, exploration noise 0.1, 1,000 random
# steps); the discriminator, absorbing states and data as configs/dac_hopper.yaml (4 expert trajectories
# subsampled 1 in 20). Target: normalised score >= 0.9 within 200k env steps.
job: dac
run:
  name: dac-td3-hopper
  total_env_steps: 200000
  checkpoint_every: 40
env:
  id: Hopper-v5
  num_envs: 1
rollout:
  fragment_length: 50
learner:
  algorithm: td3
  train_batch_size: 250
policy:
  hidden: [400, 300]
  activation: relu
td3:
  lr: 0.001
  batch_size: 100
  learning_starts: 1000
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
  lr: 0.001
eval:
  every_updates: 40
  episodes: 10
workers:
  num_workers: 1
