# Linear IRL (Ng & Russell 2000), finite states, known model and expert policy, on a 16x16 gridworld.
job: irl_linear
run: {name: irl_linear_gridworld, seed: 0}
env: {kind: gridworld, size: 16, slip: 0.3, discount: 0.9, horizon: 32, features: onehot}
linear: {l1: 0.5, r_max: 1.0}
