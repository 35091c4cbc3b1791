# Learned-dynamics MPC on the Qube swing-up (distirl/Qube-v0, 100 Hz, 600 steps, max return 6).
# Seed report's best MPC return: 3.1. Decisions at 50 Hz (action_repeat 2), horizon 0.5 s.
# python launch.py --config configs/mpc_qube.yaml --set planner.optimizer=rs|sa|abc|cem
job: mpc
run:
  name: ""
  seed: 0
env:
  id: distirl/Qube-v0
  action_repeat: 2
model:
  hidden: 256
  layers: 2
  lr: 1.0e-3
  batch_size: 512
  epochs: 40
planner:
  optimizer: cem
  horizon: 25
  budget: 500
  population: 100
  replan_every: 1
  terminal_penalty: 1.0
  safety_scale: 0.75
train:
  random_episodes: 10
  iterations: 12
  episodes_per_iter: 1
  eval_episodes: 10
  heldout_episodes: 2
