"""The Quanser trio re-implemented from the published models of TU Darmstadt's ``quanser_robots``.

``QubeEnv`` (``distirl/Qube-v0``), ``BallBalancerEnv`` (``distirl/BallBalancer-v0``) and
``CartpoleSwingEnv`` (``distirl/CartpoleSwing-v0``, ``distirl/CartpoleSwingLong-v0``). Each exposes batch
``dynamics``, ``state_to_obs`` / ``obs_to_state`` and ``reward_batch`` for model-based control.
Facts and citations: ``/work/shared/QUANSER_FACTS.md``; deviations are listed in each module docstring.
"""
from __future__ import annotations

from distirl.envs.quanser.ball_balancer import BallBalancerEnv, BallBalancerParams
from distirl.envs.quanser.base import QuanserEnv
from distirl.envs.quanser.cartpole import CartpoleParams, CartpoleSwingEnv
from distirl.envs.quanser.qube import QubeEnv, QubeParams

__all__ = ["BallBalancerEnv", "BallBalancerParams", "CartpoleParams", "CartpoleSwingEnv", "QuanserEnv",
           "QubeEnv", "QubeParams"]
