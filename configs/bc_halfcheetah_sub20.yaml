# Behavioural cloning on 4 HalfCheetah-v5 expert trajectories subsampled 1 in 20 (200 transitions; no rollouts):
# the few-demonstration baseline beside configs/dac_halfcheetah.yaml and configs/gail_halfcheetah_sub20.yaml.
job: bc
run:
  name: bc-halfcheetah-sub20
env:
  id: HalfCheetah-v5
policy:
  hidden: [64, 64]
  activation: tanh
imitation:
  demos: data/demos/halfcheetah-v5.npz
  num_trajectories: 4
  subsample: 20
bc:
  epochs: 200
  minibatch_size: 64
  lr: 0.001
eval:
  episodes: 10
