# GAIL with TRPO as the generator step on Hopper-v5 (the GAIL paper's set-up): natural gradient by
# conjugate gradient on Fisher-vector products, KL radius 0.01, damping 0.1, GAE lambda 0.97, value
# fitted by L-BFGS (25 iterations, L2 1e-3) as in the EI339 seed; 8192 steps per iteration.
job: gail
run:
  name: gail-trpo-hopper
  total_env_steps: 3000000
  checkpoint_every: 10
env:
  id: Hopper-v5
  num_envs: 8
rollout:
  fragment_length: 256
learner:
  train_batch_size: 8192
  algorithm: trpo
  max_policy_lag: 1
adversarial:
  disc_updates: 2
  stop_accuracy: 0.8
  stop_permanent: false
trpo:
  gamma: 0.99
  lam: 0.97
  max_kl: 0.01
  damping: 0.1
  cg_iters: 10
  vf_optimizer: lbfgs
  vf_iters: 25
  vf_l2: 0.001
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
  every_updates: 5
  episodes: 10
workers:
  num_workers: 2
