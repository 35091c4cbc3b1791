# Tabular Q-learning on Easy21 (dealer sticks at 17), scored by exact evaluation of the greedy policy.
job: easy21_qlearning
run:
  name: easy21_qlearning
  seed: 0
env:
  id: distirl/Easy21-v0
  dealer_stick: 17
agent:
  gamma: 1.0
  alpha_schedule: visits   # alpha = N(s, a)^-0.8
  alpha_power: 0.8
  epsilon_schedule: constant
  epsilon: 0.5             # off-policy: heavy exploration costs nothing in the greedy policy
train:
  episodes: 1000000
  eval_every: 10000
  target_gap: 0.005
