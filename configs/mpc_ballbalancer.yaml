# Learned-dynamics MPC on the ball balancer (distirl/BallBalancer-v0, 250 Hz, 1000 steps, max return 1000).
# Seed report's best MPC return: 597.5. Decisions at 25 Hz (action_repeat 10), horizon 0.8 s: the ball needs about
# 1 s to roll to the centre against its friction: with the true physics in place of the model (and no terminal cost)
# CEM at this budget scored 670-683 at 25 Hz x 0.8 s against 504-592 at 50 Hz x 0.4 s (3 episodes each,
# python -m distirl.bench.mpc_reference; BENCHMARKS.md).
# python launch.py --config configs/mpc_ballbalancer.yaml --set planner.optimizer=rs|sa|abc|cem
# (the comparison table's equal budget of 500 sequences). The best whole runs so far (target 800; BENCHMARKS.md
# "Larger plans" and "BallBalancer: an ensemble of three"), 799.1 median of 3 seeds: --set planner.cem.keep_mean=true
#   --set planner.budget=8000 --set planner.population=800 --set planner.horizon=30 --set planner.cem.init_std=0.2
#   --set model.predict_dtype=bfloat16 --set model.epochs=100 --set train.iterations=10
# (with --set model.ensemble=3 at 4,000 sequences: 800.2 on seeds 0-2, 797.3 on 5 seeds). Above 800 on 5 seeds
# (803.9; BENCHMARKS.md "BallBalancer: the planner, not the model, is the limit"): whole runs at 4,000 sequences,
# population 400, with --set model.history=1, their saved models replanned at --set planner.budget=16000
# --set planner.population=800 --set planner.safety_scale=0.9 (python -m distirl.bench.mpc_reference --model ...)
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
