# Learned-dynamics MPC on the cart-pole swing-up (distirl/CartpoleSwing-v0, short pole, 500 Hz, 2000 steps,
# max return 4000). Seed report's best MPC return: 110.3 (it never held the pole up).
# Decisions at 25 Hz (action_repeat 20), horizon 0.8 s; planner (and random-action) voltages within +-12 V.
# With the true physics in place of the model, CEM at this budget scored 3454-3464 at 25 Hz x 20 steps and
# 3407-3451 at 50 Hz x 40 steps (3 episodes each). The seed's 500 hidden units and 200 epochs per fit: with 256
# units or 40 epochs the model was too coarse near upright to hold the pole (docs/notes/mpc.md).
# python launch.py --config configs/mpc_cartpoleswing.yaml [--set run.seed=S]: the equal-budget setting (500
# sequences per plan), 3,374.2 median of 3 seeds with CEM, pole held in 13 of 30 episodes; --set
# planner.optimizer=rs|sa|abc compares optimisers. Holding the pole within 0.2 rad in every episode (30 of 30 over
# 3 seeds) took a bigger plan: configs/mpc_cartpoleswing_hold.yaml (BENCHMARKS.md, "Model-based control").
job: mpc
run:
  name: ""
  seed: 0
env:
  id: distirl/CartpoleSwing-v0
  action_repeat: 20
  action_low: [-12.0]
  action_high: [12.0]
model:
  hidden: 500
  layers: 2
  lr: 1.0e-3
  batch_size: 512
  epochs: 200
planner:
  optimizer: cem
  horizon: 20
  budget: 500
  population: 100
  replan_every: 1
  terminal_penalty: 400.0
  safety_scale: 0.85
train:
  random_episodes: 10
  iterations: 16
  episodes_per_iter: 1
  eval_episodes: 10
  heldout_episodes: 2
