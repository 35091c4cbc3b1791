# Value iteration on the exact Easy21 model (dealer sticks at 17).
job: easy21_value_iteration
run:
  name: easy21_value_iteration
env:
  id: distirl/Easy21-v0
  dealer_stick: 17
agent:
  gamma: 1.0
  tol: 1.0e-12
