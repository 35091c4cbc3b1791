# Learned-dynamics MPC on the ball balancer (distirl/BallBalancer-v0, 250 Hz, 1000 steps, max return 1000).
# Seed report's best MPC return: 597.5. Decisions at 25 Hz (action_repeat 10), horizon 0.8 s: the ball needs about
# 1 s to roll to the centre against its friction: with the true physics in place of the model (and no terminal cost)
# CEM at this budget scored 670-683 at 25 Hz x 0.8 s against 504-592 at 50 Hz x 0.4 s (3 episodes each,
# python -m distirl.tools.mpc_reference; docs/notes/mpc.md).
# python launch.py --config configs/mpc_ballbalancer.yaml [--set run.seed=S]: the equal-budget setting (500
# sequences per plan), 674.8 median of 3 seeds with CEM; --set planner.optimizer=rs|sa|abc compares optimisers.
# The setting that reaches the target of 800 in whole runs (801.0 median of 3 seeds) is
# configs/mpc_ballbalancer_800.yaml (BENCHMARKS.md, "Model-based control").
job: mpc
run:
  name: ""
  seed: 0
env:
  id: distirl/BallBalancer-v0
  action_repeat: 10
model:
  hidden: 256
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
  terminal_penalty: 50.0
train:
  random_episodes: 10
  iterations: 6
  episodes_per_iter: 1
  eval_episodes: 10
  heldout_episodes: 2
