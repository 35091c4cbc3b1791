# configs/gail_hopper_sub20.yaml (GAIL + PPO from 4 Hopper-v5 trajectories subsampled 1 in 20) with absorbing
# states and the sign-neutral reward -logit D: the few-demonstration survival-bias check.
job: gail
run:
  name: gail-hopper-sub20-absorbing
  total_env_steps: 1000000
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
  absorbing: true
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
  num_trajectories: 4
  subsample: 20
  target_score: 0.9
gail:
  hidden: [100, 100]
  reward_form: logit
  minibatch_size: 512
  lr: 0.0003
eval:
  every_updates: 10
  episodes: 10
workers:
  num_workers: 2
