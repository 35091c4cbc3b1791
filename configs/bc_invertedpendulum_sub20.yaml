# Behavioural cloning on 4 InvertedPendulum-v5 expert trajectories subsampled 1 in 20 (about 200 transitions):
# the few-demonstration baseline beside DAC and GAIL on the same data.
job: bc
run:
  name: bc-invertedpendulum-sub20
env:
  id: InvertedPendulum-v5
policy:
  hidden: [64, 64]
  activation: tanh
imitation:
  demos: data/demos/invertedpendulum-v5.npz
  num_trajectories: 4
  subsample: 20
bc:
  epochs: 200
  minibatch_size: 64
  lr: 0.001
eval:
  episodes: 10
