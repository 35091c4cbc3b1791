# Deep MaxEnt IRL (Wulfmeier et al. 2016) on a 16x16 gridworld with 30% slip and one-hot state features, with the
# demonstration curve (1, 4, 16, 64, 256 demonstrations, 3 demonstration seeds each). At 64 demonstrations:
# EVD 0.06 % of the optimal value (mean of 3 seeds; target < 5 %; BENCHMARKS.md, "Classic inverse RL"). The same
# settings as the deep MaxEnt 16x16 gridworld entry of python -m bench.irl evd.
# python launch.py --config configs/irl_deep_maxent_gridworld.yaml
job: irl_deep_maxent
run: {name: irl_deep_maxent_gridworld, seed: 0}
env: {kind: gridworld, size: 16, slip: 0.3, discount: 0.9, horizon: 32, features: onehot, n_objects: 25}
demos: {n_demos: 64, expert: optimal}
deep: {hidden: [64, 64], activation: relu, iterations: 200, lr: 0.01, weight_decay: 0.001, reward_l2: 1.0}
curve: {demo_counts: [1, 4, 16, 64, 256], seeds: 3}
