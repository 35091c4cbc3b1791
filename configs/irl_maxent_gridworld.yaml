# MaxEnt IRL (Ziebart et al. 2008), finite horizon, on a 16x16 gridworld with 30% slip.
# Add the demonstration curve with: --set curve.demo_counts=[1,4,16,64,256]
job: irl_maxent
run: {name: irl_maxent_gridworld, seed: 0}
env: {kind: gridworld, size: 16, slip: 0.3, discount: 0.9, horizon: 32, features: onehot}
demos: {n_demos: 64, expert: optimal}
maxent: {variant: finite, iterations: 200, lr: 0.05, optimizer: adam, l2: 1.0}
