# MaxEnt IRL on MountainCar-v0 (20x20 grid, model estimated from the real env), 20 scripted demos.
job: irl_maxent
run: {name: irl_maxent_mountaincar, seed: 0}
env: {kind: mountaincar}
mountaincar: {demos_path: data/demos/mountaincar_expert.npz, samples_per_cell: 50, features: onehot,
              discount: 0.99, horizon: 130, eval_episodes: 100}
maxent: {variant: finite, iterations: 200, lr: 0.05, optimizer: adam, l2: 1.0}
