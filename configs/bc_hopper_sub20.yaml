# Behavioural cloning on 4 Hopper-v5 expert trajectories subsampled 1 in 20 (about 200 transitions; no rollouts):
# the few-demonstration baseline beside configs/dac_hopper.yaml on the same data.
job: bc
run:
  name: bc-hopper-sub20
env:
  id: Hopper-v5
policy:
  hidden: [64, 64]
  activation: tanh
imitation:
  demos: data/demos/hopper-v5.npz
  num_trajectories: 4
  subsample: 20
bc:
  epochs: 200
  minibatch_size: 64
  lr: 0.001
eval:
  episodes: 10
