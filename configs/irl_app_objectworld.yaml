# Apprenticeship learning (Abbeel & Ng 2004, max-margin QP) on a 16x16 objectworld with 4 continuous features and
# exact feature expectations: matches the expert's mu_E within 1e-3 at iteration 7 (target: within 50 iterations;
# BENCHMARKS.md, "Classic inverse RL"). Feature matching is not reward recovery: the VI policy of the last
# weights has EVD 39.8 % here.
# python launch.py --config configs/irl_app_objectworld.yaml
job: irl_app
run: {name: irl_app_objectworld16, seed: 0}
env: {kind: objectworld, size: 16, features: continuous}
app: {method: max_margin, qp: unit_norm, epsilon: 0.001, max_iterations: 50}
