# Policy iteration on the exact Easy21 model (dealer sticks at 17).
job: easy21_policy_iteration
run:
  name: easy21_policy_iteration
env:
  id: distirl/Easy21-v0
  dealer_stick: 17
agent:
  gamma: 1.0
