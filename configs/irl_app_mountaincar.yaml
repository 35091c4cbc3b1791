# Apprenticeship learning on MountainCar-v0: VI on the estimated 20x20 model as the RL step,
# Monte Carlo feature expectations from real-env rollouts, 20 scripted demos.
job: irl_app
run: {name: irl_app_mountaincar, seed: 0}
env: {kind: mountaincar}
mountaincar: {demos_path: data/demos/mountaincar_expert.npz, samples_per_cell: 50, features: onehot,
              discount: 0.99, horizon: 130, mc_rollouts: 20, eval_episodes: 100, app_policy: closest}
app: {method: max_margin, qp: unit_norm, epsilon: 0.001, max_iterations: 30}
