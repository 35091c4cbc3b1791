# Path Consistency Learning (Nachum et al. 2017) on CartPole-v1 (discrete actions); stops at eval >= 475.
# Each version trains on the newest fragments (8 envs x 64 contiguous steps: the paths) and as many paths again
# replayed from earlier fragments (distirl/rl/pcl.py, distirl/rl/pcl_learner.py).
job: pcl
run:
  name: cartpole-pcl
  total_env_steps: 200000
env:
  id: CartPole-v1
  num_envs: 8
rollout:
  fragment_length: 64
learner:
  algorithm: pcl
  train_batch_size: 1024
workers:
  num_workers: 2
pcl:
  tau: 0.01
  rollout_length: 20
  gamma: 0.99
  pi_lr: 0.001
  v_lr: 0.003
  replay_capacity: 2048
  replay_share: 0.5
  gradient_steps: 8
eval:
  every_updates: 2
  episodes: 5
  target_return: 475
