# Three seeds of GAIL on Hopper-v5 (configs/gail_hopper.yaml), scored by normalised score.
# python launch.py sweep configs/sweeps/gail_hopper_seeds.yaml [--address auto]
# Each trial reserves a placement group: driver 1 CPU, learner 1 CPU, 2 rollout workers x 1 CPU (4 CPUs);
# trials run as many at once as the cluster holds (3 at once from 12 CPUs).
name: gail_hopper_seeds
base: configs/gail_hopper.yaml
params:
  run.seed: [0, 1, 2]
fixed:
  workers.learner_cpus: 1
  workers.worker_cpus: 1
metric: normalized_score
mode: max
num_samples: 1
search: variant_generator
cpus_per_trial: 1
