# Learned-dynamics MPC on Pendulum-v1 (quick sanity; target mean return >= -250).
# python launch.py --config configs/mpc_pendulum.yaml --set planner.optimizer=rs|sa|abc|cem
job: mpc
run:
  name: ""
  seed: 0
env:
  id: Pendulum-v1
  action_repeat: 1
model:
  hidden: 128
  layers: 2
  lr: 1.0e-3
  batch_size: 512
  epochs: 40
planner:
  optimizer: cem
  horizon: 20
  budget: 500
  population: 100
  replan_every: 1
train:
  random_episodes: 5
  iterations: 3
  episodes_per_iter: 1
  eval_episodes: 10
  heldout_episodes: 2
