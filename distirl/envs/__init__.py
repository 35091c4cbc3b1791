"""Environments of this project, registered with gymnasium under the ``distirl/`` namespace.

Importing this package registers the ids; the environment modules load lazily on ``make``.
"""
from __future__ import annotations

import gymnasium

#: id -> (entry point, max_episode_steps or None, default kwargs)
ENV_SPECS: dict[str, tuple[str, int | None, dict]] = {
    "distirl/Easy21-v0": ("distirl.envs.easy21:Easy21Env", None, {}),
    "distirl/Qube-v0": ("distirl.envs.quanser.qube:QubeEnv", 600, {}),
    "distirl/BallBalancer-v0": ("distirl.envs.quanser.ball_balancer:BallBalancerEnv", 1000, {}),
    "distirl/CartpoleSwing-v0": ("distirl.envs.quanser.cartpole:CartpoleSwingEnv", 2000, {"long_pole": False}),
    "distirl/CartpoleSwingLong-v0": ("distirl.envs.quanser.cartpole:CartpoleSwingEnv", 10000, {"long_pole": True}),
}


def register_all() -> None:
    """Register every id in ``ENV_SPECS`` once."""
    for env_id, (entry, steps, kwargs) in ENV_SPECS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry, max_episode_steps=steps, kwargs=dict(kwargs))


register_all()
