# Ray cluster-launcher config: a starting point for running distirl on more than one machine.
# `ray up cluster/ray-cluster.yaml`, then `ray job submit --address http://<head>:8265 -- python launch.py ...`.
# Not exercised by CI (no cloud here); tests/test_cluster_manifests.py checks that it parses and
# names the keys below. Fill in the provider and the node IPs for your site.
cluster_name: distirl
max_workers: 2
upscaling_speed: 1.0
idle_timeout_minutes: 10

provider:
  type: local
  head_ip: 10.0.0.1          # replace with your head node
  worker_ips: [10.0.0.2, 10.0.0.3]

auth:
  ssh_user: ubuntu

available_node_types:
  head:
    resources: {}
    node_config: {}
    min_workers: 0
    max_workers: 0
  worker:
    resources: {}
    node_config: {}
    min_workers: 2
    max_workers: 2

head_node_type: head

file_mounts:
  /home/ubuntu/distirl: .

setup_commands:
  - cd ~/distirl && python3 -m venv .venv && .venv/bin/pip install -q -e .

head_start_ray_commands:
  - ray stop
  - RAY_USAGE_STATS_ENABLED=0 ~/distirl/.venv/bin/ray start --head --port=6379 --dashboard-host=0.0.0.0 --autoscaling-config=~/ray_bootstrap_config.yaml

worker_start_ray_commands:
  - ray stop
  - RAY_USAGE_STATS_ENABLED=0 ~/distirl/.venv/bin/ray start --address=$RAY_HEAD_IP:6379
