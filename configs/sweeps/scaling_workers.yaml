# Throughput of GAIL on Hopper-v5 (configs/gail_hopper.yaml) at 1, 2 and 4 rollout workers, one trial at a
# time so that no two trials share CPUs; the report adds scaling.png (env steps/s against workers).
# python launch.py sweep configs/sweeps/scaling_workers.yaml [--address auto]
# The 4-worker trial reserves driver 1 + learner 1 + 4 x 1 CPUs: the cluster needs 6 CPUs.
name: scaling_workers
base: configs/gail_hopper.yaml
params:
  workers.num_workers: [1, 2, 4]
fixed:
  run.total_env_steps: 200000    # about 50 updates: long enough for a steady steps/s
  eval.episodes: 2               # evaluation runs on the learner whatever the workers: keep it small
  workers.learner_cpus: 1
  workers.worker_cpus: 1
metric: env_steps_per_s
mode: max
num_samples: 1
search: variant_generator
cpus_per_trial: 1
max_concurrent_trials: 1
scaling: workers.num_workers
