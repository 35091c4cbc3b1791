# bench.learners' cluster-sized batch: configs/gail_hopper.yaml with the batch a 16-worker cluster feeds (65,536 env
# steps per update, PPO and discriminator minibatches of 8,192). For update throughput of 1 and 2 learners
# (python -m bench.learners); not a learning result.
job: gail
run:
  name: bench-gail-hopper-cluster
  total_env_steps: 3000000
  checkpoint_every: 10
env:
  id: Hopper-v5
  num_envs: 8
rollout:
  fragment_length: 256
learner:
  train_batch_size: 65536
  max_policy_lag: 1
adversarial:
  disc_updates: 2
  stop_accuracy: 0.8
  stop_permanent: false
ppo:
  lr: 0.0003
  epochs: 10
  minibatch_size: 8192
  gamma: 0.99
  lam: 0.95
  clip: 0.2
  vf_clip: 0.0
  ent_coef: 0.001
  compile: true        # as configs/gail_hopper.yaml
policy:
  hidden: [64, 64]
  activation: tanh
imitation:
  demos: data/demos/hopper-v5.npz
  num_trajectories: 25
gail:
  hidden: [100, 100]
  reward_form: neg_log_d
  minibatch_size: 8192
  lr: 0.0003
eval:
  every_updates: 10
  episodes: 10
workers:
  num_workers: 2
