"""RLlib PPO (new API stack) on Hopper-v5 at the peer-benchmark settings; run in .venv-rllib.

Standalone on purpose: RLlib 2.61 pins gymnasium 1.2.2, so it cannot share the project's venv.
Prints one JSON object: env steps/s over the timed iterations (the first iteration is excluded).
"""
import argparse
import json
import os
import time

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")

import ray  # noqa: E402
from ray.rllib.algorithms.ppo import PPOConfig  # noqa: E402
from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig  # noqa: E402


def steps_of(result: dict) -> int:
    return int(result["env_runners"]["num_env_steps_sampled_lifetime"])


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--iterations", type=int, default=5)
    p.add_argument("--env", default="Hopper-v5")
    args = p.parse_args()
    ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False)
    config = (
        PPOConfig()
        .environment(args.env)
        .env_runners(num_env_runners=2, num_envs_per_env_runner=1)
        .training(train_batch_size_per_learner=4096, minibatch_size=256, num_epochs=10, lr=3e-4,
                  gamma=0.99, lambda_=0.95, clip_param=0.2)
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[64, 64], fcnet_activation="tanh",
                                                   vf_share_layers=False))
    )
    algo = config.build_algo()
    start_steps = steps_of(algo.train())
    t0 = time.perf_counter()
    for _ in range(args.iterations):
        result = algo.train()
    wall = time.perf_counter() - t0
    steps = steps_of(result) - start_steps
    algo.stop()
    ray.shutdown()
    print(json.dumps({"library": "rllib", "env_steps": steps, "wall_s": wall, "env_steps_per_s": steps / wall}))


if __name__ == "__main__":
    main()
