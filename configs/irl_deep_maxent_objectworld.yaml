# Deep MaxEnt IRL (Wulfmeier et al. 2016) on a 16x16 objectworld (Levine et al. 2011), continuous features.
job: irl_deep_maxent
run: {name: irl_deep_maxent_objectworld, seed: 0}
env: {kind: objectworld, size: 16, slip: 0.3, discount: 0.9, horizon: 32, features: continuous, n_objects: 25}
demos: {n_demos: 64, expert: optimal}
deep: {hidden: [32, 32], activation: relu, iterations: 200, lr: 0.01, weight_decay: 0.001, reward_l2: 0.01}
