# Maximum margin planning (Ratliff et al. 2006) on a 16x16 gridworld.
job: irl_mmp
run: {name: irl_mmp_gridworld, seed: 0}
env: {kind: gridworld, size: 16, slip: 0.3, discount: 0.9, horizon: 32, features: onehot}
demos: {n_demos: 64, expert: optimal}
mmp: {iterations: 100, lr: 0.3, l2: 0.01, loss_scale: 1.0}
