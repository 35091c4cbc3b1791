# Every-visit Monte Carlo control (step 1/N) on Easy21 (dealer sticks at 17).
job: easy21_mc
run:
  name: easy21_mc
  seed: 0
env:
  id: distirl/Easy21-v0
  dealer_stick: 17
agent:
  gamma: 1.0
  epsilon_schedule: constant
  epsilon: 0.1
train:
  episodes: 1000000
  eval_every: 10000
  target_gap: 0.005
