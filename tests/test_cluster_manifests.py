"""The cluster starting points parse and point at this project's entry point."""
from __future__ import annotations

import shlex
import subprocess
from pathlib import Path

import yaml

from distirl.cli import train_parser


def test_cluster_launcher_yaml_has_the_required_sections():
    cfg = yaml.safe_load(Path("cluster/ray-cluster.yaml").read_text())
    for key in ("cluster_name", "provider", "available_node_types", "head_node_type",
                "setup_commands", "head_start_ray_commands", "worker_start_ray_commands"):
        assert key in cfg, key
    assert cfg["head_node_type"] in cfg["available_node_types"]


def test_kuberay_rayjob_entrypoint_is_a_valid_launch_command():
    job = yaml.safe_load(Path("cluster/kuberay-rayjob.yaml").read_text())
    assert (job["apiVersion"], job["kind"]) == ("ray.io/v1", "RayJob")
    argv = shlex.split(job["spec"]["entrypoint"])
    assert argv[:2] == ["python", "/app/launch.py"]
    args = train_parser().parse_args(argv[2:])
    assert Path(args.config.replace("/app/", "")).is_file()
    assert job["spec"]["rayClusterSpec"]["headGroupSpec"]["template"]["spec"]["containers"]


def test_local_cluster_script_rejects_unknown_commands():
    out = subprocess.run(["bash", "cluster/local.sh", "sideways"], capture_output=True, text=True)
    assert out.returncode == 2 and "usage" in out.stderr
