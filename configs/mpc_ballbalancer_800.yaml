# Learned-dynamics MPC on the ball balancer (distirl/BallBalancer-v0, max return 1000): the setting that reaches
# the target of 800 in whole runs. 801.0 median of 3 seeds (810.5, 801.0, 800.2), no ball lost in 30 evaluation
# episodes (BENCHMARKS.md, "Model-based control"). Relative to configs/mpc_ballbalancer.yaml: the model sees one
# step of history (input o_t, o_{t-1}, a_{t-1}, a_t), 100 epochs per fit and 10 aggregation rounds; CEM keeps its
# mean in every population, starts at 0.2 of the action range, plans 30 decisions (1.2 s) with 16,000 sequences in
# populations of 800 and treats states beyond 90 % of the termination box as terminal; candidates are scored with
# a bfloat16 copy of the model (native on CPUs with AMX or AVX-512 BF16, emulated and slower than float32
# elsewhere). About 350 ms of planning per 40 ms decision where it was measured (CPU not recorded, likely an
# Intel Xeon with AMX); slower where bfloat16 is emulated.
# python launch.py --config configs/mpc_ballbalancer_800.yaml [--set run.seed=S]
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
  epochs: 100
  history: 1
  predict_dtype: bfloat16
planner:
  optimizer: cem
  horizon: 30
  budget: 16000
  population: 800
  replan_every: 1
  terminal_penalty: 50.0
  safety_scale: 0.9
  cem:
    keep_mean: true
    init_std: 0.2
train:
  random_episodes: 10
  iterations: 10
  episodes_per_iter: 1
  eval_episodes: 10
  heldout_episodes: 2
