# SAC expert on Pendulum-v1 (configs/sac_pendulum.yaml's settings, no early stop); record demos from its best
# checkpoint: python launch.py record --checkpoint runs/expert-pendulum/checkpoints/best.pt --episodes 25
# --out data/demos/pendulum-v1.npz --seed 0
job: sac
run:
  name: expert-pendulum
  total_env_steps: 20000
env:
  id: Pendulum-v1
  num_envs: 1
rollout:
  fragment_length: 50
learner:
  algorithm: sac
  train_batch_size: 200
policy:
  hidden: [64, 64]
  activation: relu
sac:
  learning_starts: 1000
  batch_size: 128
  lr: 0.001
eval:
  every_updates: 10
  episodes: 10
workers:
  num_workers: 1
