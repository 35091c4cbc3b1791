# The report's gamma x epsilon grid (10 x 10) for every-visit Monte Carlo control, as Ray Tune trials.
# python launch.py sweep configs/sweeps/easy21_mc.yaml [--address auto]
name: easy21_mc_sweep
base: configs/easy21_mc.yaml
params:
  agent.gamma: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
  agent.epsilon: [0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7, 0.9]
fixed:
  agent.epsilon_schedule: constant
  train.episodes: 100000
  train.eval_every: 10000
metric: win_rate
mode: max
num_samples: 1
search: variant_generator
heatmap: [agent.gamma, agent.epsilon]
