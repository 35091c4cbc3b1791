# Behavioural cloning on the 25 Hopper-v5 expert trajectories (no rollouts), evaluated with the
# deterministic policy over 10 episodes: the baseline the adversarial methods are measured against.
job: bc
run:
  name: bc-hopper
env:
  id: Hopper-v5
policy:
  hidden: [64, 64]
  activation: tanh
imitation:
  demos: data/demos/hopper-v5.npz
  num_trajectories: 25
bc:
  epochs: 50
  minibatch_size: 256
  lr: 0.001
eval:
  episodes: 10
