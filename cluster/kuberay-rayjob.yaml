# KubeRay RayJob: runs one distirl training job on a fresh RayCluster and tears it down after.
# `kubectl apply -f cluster/kuberay-rayjob.yaml` (KubeRay operator >= 1.1). Build an image with
# this repository installed (`pip install -e .` in /app) and set it below. Not run by CI; a test
# checks that it parses and that the entrypoint is a launch.py command.
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: distirl-ppo
spec:
  entrypoint: python /app/launch.py --config /app/configs/bench_hopper_ppo.yaml --workers 4 --address auto --out /tmp/runs
  shutdownAfterJobFinishes: true
  ttlSecondsAfterFinished: 600
  runtimeEnvYAML: |
    env_vars:
      RAY_USAGE_STATS_ENABLED: "0"
  rayClusterSpec:
    rayVersion: "2.61.0"
    headGroupSpec:
      rayStartParams:
        dashboard-host: "0.0.0.0"
      template:
        spec:
          containers:
            - name: ray-head
              image: distirl:latest
              resources:
                limits: {cpu: "2", memory: 8Gi}
                requests: {cpu: "2", memory: 8Gi}
    workerGroupSpecs:
      - groupName: rollout
        replicas: 2
        minReplicas: 2
        maxReplicas: 2
        rayStartParams: {}
        template:
          spec:
            containers:
              - name: ray-worker
                image: distirl:latest
                resources:
                  limits: {cpu: "2", memory: 4Gi}
                  requests: {cpu: "2", memory: 4Gi}
