# Learned-dynamics MPC on the cart-pole swing-up (distirl/CartpoleSwing-v0, 2000 steps, max return 4000): the
# setting that swings the pole up and holds it within 0.2 rad over the second half of every evaluation episode.
# 3,454.3 median of 3 seeds (3,456.3, 3,346.8, 3,454.3), held in 30 of 30 episodes (BENCHMARKS.md,
# "Model-based control"). Relative to configs/mpc_cartpoleswing.yaml: CEM keeps its mean in every population and
# plans with 2,000 sequences in populations of 200; candidates are scored with a bfloat16 copy of the model
# (native on CPUs with AMX or AVX-512 BF16, emulated and slower than float32 elsewhere).
# python launch.py --config configs/mpc_cartpoleswing_hold.yaml [--set run.seed=S]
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
  predict_dtype: bfloat16
planner:
  optimizer: cem
  horizon: 20
  budget: 2000
  population: 200
  replan_every: 1
  terminal_penalty: 400.0
  safety_scale: 0.85
  cem:
    keep_mean: true
train:
  random_episodes: 10
  iterations: 16
  episodes_per_iter: 1
  eval_episodes: 10
  heldout_episodes: 2
