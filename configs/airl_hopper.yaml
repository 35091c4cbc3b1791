# AIRL with a state-only reward head g(s) and shaping h(s) on Hopper-v5 (PPO generator); the policy
# is trained on softplus(f), f(s, a, s') = g(s) + gamma h(s') - h(s): the signed f itself made the
# policy fall at once on this terminating task (return ~4 after 80k steps). 25 expert trajectories.
job: airl
run:
  name: airl-hopper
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
policy:
  hidden: [64, 64]
  activation: tanh
imitation:
  demos: data/demos/hopper-v5.npz
  num_trajectories: 25
airl:
  hidden: [64, 64]
  activation: relu
  gamma: 0.99
  reward_form: softplus_f
  minibatch_size: 512
  lr: 0.0003
eval:
  every_updates: 10
  episodes: 10
workers:
  num_workers: 2
