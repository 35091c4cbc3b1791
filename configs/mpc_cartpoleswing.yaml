# Learned-dynamics MPC on the cart-pole swing-up (distirl/CartpoleSwing-v0, short pole, 500 Hz, 2000 steps,
# max return 4000). Seed report's best MPC return: 110.3 (it never held the pole up).
# Decisions at 50 Hz (action_repeat 10), horizon 0.8 s; planner voltages within +-12 V.
# python launch.py --config configs/mpc_cartpoleswing.yaml --set planner.optimizer=rs|sa|abc|cem
job: mpc
run:
  name: ""
  seed: 0
env:
  id: distirl/CartpoleSwing-v0
  action_repeat: 10
  action_low: [-12.0]
  action_high: [12.0]
model:
  hidden: 256
  layers: 2
  lr: 1.0e-3
  batch_size: 512
  epochs: 40
planner:
  optimizer: cem
  horizon: 40
  budget: 500
  population: 100
  replan_every: 1
  terminal_penalty: 400.0
  safety_scale: 0.85
train:
  random_episodes: 10
  iterations: 8
  episodes_per_iter: 1
  eval_episodes: 10
  heldout_episodes: 2
