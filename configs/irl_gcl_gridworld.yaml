# Guided cost learning (Finn, Levine & Abbeel 2016) on a 16x16 gridworld with 30% slip, 64 demonstrations, without
# the transition model: a linear reward over one-hot state features, log Z(s_0) importance-sampled from the policy's
# trajectories (restarted at each demonstration's initial state) mixed with the demonstrations, and a policy from
# soft Q-iteration on sampled transitions. Exact MaxEnt IRL runs on the same demonstrations for comparison
# (summary.json: evd_ratio next to maxent_evd_ratio). Target: evd_ratio < 5 %.
# python launch.py --config configs/irl_gcl_gridworld.yaml
job: gcl
run: {name: irl_gcl_gridworld, seed: 0}
env: {kind: gridworld, size: 16, slip: 0.3, discount: 0.9, horizon: 32, features: onehot}
demos: {n_demos: 64, expert: optimal}
gcl: {iterations: 200, samples_per_demo: 16, history: 5, reward_steps: 1, lr: 0.05, l2: 1.0, hidden: [],
      objective: likelihood, demo_smoothing: 1.0}
maxent: {variant: finite, iterations: 200, lr: 0.05, optimizer: adam, l2: 1.0}
