# bench.cluster_scaling's end-to-end run: configs/bench_hopper_ppo.yaml (PPO on Hopper-v5, batch 4096, minibatch
# 256, 10 epochs, 64x64 tanh) for 40 updates on a 3-node cluster, each learner reserving a whole 2-CPU node (two
# learners sit on two nodes and all-reduce across them) and each rollout worker one CPU. The bench runs it with
# learner.num_learners 1 and 2; a speed result, not a learning one.
job: ppo
run:
  name: bench-hopper-ppo-3node
  total_env_steps: 163840
  max_wall_s: 420
env:
  id: Hopper-v5
  num_envs: 8
rollout:
  fragment_length: 256
learner:
  train_batch_size: 4096
  max_policy_lag: 1
ppo:
  lr: 0.0003
  epochs: 10
  minibatch_size: 256
  gamma: 0.99
  lam: 0.95
policy:
  hidden: [64, 64]
  activation: tanh
eval:
  every_updates: 25
workers:
  num_workers: 2
  learner_cpus: 2
  worker_cpus: 1
