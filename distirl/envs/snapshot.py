"""Environment state as plain data (numbers, strings, lists, dicts, numpy arrays), so that a checkpoint can hold a
running episode and a restored copy steps on bit for bit.

Supported: gymnasium's classic control (CartPole, Pendulum, Acrobot, MountainCar, MountainCarContinuous), gymnasium's
MuJoCo environments and this project's Quanser and Easy21 environments, under the wrappers ``gymnasium.make`` adds
(TimeLimit, OrderEnforcing, PassiveEnvChecker). Each snapshot holds the simulator state, the env's ``np_random``
state and each wrapper's counters. Any other environment or wrapper is a :class:`SnapshotError` naming the env id.
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

_PYTHON_STATE: dict[str, tuple[str, ...]] = {
    "gymnasium.envs.classic_control.cartpole.CartPoleEnv": ("state", "steps_beyond_terminated"),
    "gymnasium.envs.classic_control.pendulum.PendulumEnv": ("state", "last_u"),
    "gymnasium.envs.classic_control.acrobot.AcrobotEnv": ("state",),
    "gymnasium.envs.classic_control.mountain_car.MountainCarEnv": ("state",),
    "gymnasium.envs.classic_control.continuous_mountain_car.Continuous_MountainCarEnv": ("state",),
    "distirl.envs.quanser.qube.QubeEnv": ("_state",),
    "distirl.envs.quanser.ball_balancer.BallBalancerEnv": ("_state",),
    "distirl.envs.quanser.cartpole.CartpoleSwingEnv": ("_state",),
    "distirl.envs.easy21.Easy21Env": ("_dealer", "_player", "_done"),
}
"""Per supported base env (by qualified class name): the attributes that hold its whole episode state."""

_WRAPPER_STATE: dict[str, tuple[str, ...]] = {
    "gymnasium.wrappers.common.TimeLimit": ("_elapsed_steps",),
    "gymnasium.wrappers.common.OrderEnforcing": ("_has_reset",),
    "gymnasium.wrappers.common.PassiveEnvChecker": ("checked_reset", "checked_step", "checked_render",
                                                    "checked_data_reuse"),
}
"""Per supported wrapper: the attributes that change while it runs."""

_MUJOCO_PACKAGE = "gymnasium.envs.mujoco."

MUJOCO_KINEMATICS = ("xpos", "xquat", "xmat", "xipos", "ximat", "xanchor", "xaxis", "geom_xpos", "geom_xmat",
                     "site_xpos", "site_xmat", "cam_xpos", "cam_xmat", "light_xpos", "light_xdir", "subtree_com",
                     "cdof", "cinert", "cvel", "cdof_dot", "cacc", "cfrc_int", "cfrc_ext", "subtree_linvel",
                     "subtree_angmom", "ten_length", "actuator_length", "actuator_velocity", "actuator_force",
                     "qfrc_bias", "qfrc_passive", "qfrc_actuator", "qfrc_constraint", "qacc", "sensordata",
                     "energy")
"""mjData fields of fixed size left over from the last step, besides the integration state. Some envs read them
before they step (Ant and Humanoid their body positions), so a restored copy must hold them too."""


class SnapshotError(ValueError):
    """An environment (or a wrapper around it) whose state cannot be captured exactly."""


def _name(obj: Any) -> str:
    cls = type(obj)
    return f"{cls.__module__}.{cls.__qualname__}"


def _env_id(env: gym.Env) -> str:
    spec = getattr(env, "spec", None)
    return spec.id if spec is not None else _name(env.unwrapped)


def _plain(value: Any) -> Any:
    """A copy of ``value`` as plain data (arrays copied, tuples as lists, numpy scalars as Python numbers)."""
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise SnapshotError(f"not plain data: {type(value).__name__}")


def _layers(env: gym.Env) -> tuple[list[gym.Wrapper], gym.Env]:
    """The wrappers from the outside in, and the base env; a SnapshotError names an unsupported one."""
    wrappers: list[gym.Wrapper] = []
    while isinstance(env, gym.Wrapper):
        if _name(env) not in _WRAPPER_STATE:
            raise SnapshotError(f"env {_env_id(env)!r}: cannot snapshot the state of wrapper {_name(env)}")
        wrappers.append(env)
        env = env.env
    return wrappers, env


def _is_mujoco(base: gym.Env) -> bool:
    return type(base).__module__.startswith(_MUJOCO_PACKAGE) and hasattr(base, "data") and hasattr(base, "model")


def _check_supported(env: gym.Env, base: gym.Env) -> None:
    if _name(base) not in _PYTHON_STATE and not _is_mujoco(base):
        raise SnapshotError(f"env {_env_id(env)!r}: cannot snapshot the state of {_name(base)} (supported: gymnasium "
                            "classic control and MuJoCo envs, the distirl Quanser and Easy21 envs)")


def _mujoco_state(base: Any) -> dict[str, Any]:
    import mujoco

    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    flat = np.empty(mujoco.mj_stateSize(base.model, spec), np.float64)
    mujoco.mj_getState(base.model, base.data, flat, spec)
    kinematics = {f: getattr(base.data, f).copy() for f in MUJOCO_KINEMATICS if hasattr(base.data, f)}
    return {"integration": flat, "kinematics": kinematics}


def _set_mujoco_state(base: Any, state: dict[str, Any], env_id: str) -> None:
    import mujoco

    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    flat = np.asarray(state["integration"], np.float64)
    if flat.shape != (mujoco.mj_stateSize(base.model, spec),):
        raise SnapshotError(f"env {env_id!r}: MuJoCo state of size {flat.size}, this model's is "
                            f"{mujoco.mj_stateSize(base.model, spec)}")
    mujoco.mj_setState(base.model, base.data, flat, spec)
    for field, value in state["kinematics"].items():
        getattr(base.data, field)[...] = value


def env_state(env: gym.Env) -> dict[str, Any]:
    """The state of a reset ``env`` as plain data: simulator, ``np_random`` and wrappers (see the module doc); a
    :class:`SnapshotError` names the env id when it is not supported."""
    wrappers, base = _layers(env)
    _check_supported(env, base)
    try:
        return _capture(env, wrappers, base)
    except SnapshotError as exc:
        raise SnapshotError(f"env {_env_id(env)!r}: {exc}") from None


def _capture(env: gym.Env, wrappers: list[gym.Wrapper], base: Any) -> dict[str, Any]:
    out: dict[str, Any] = {
        "id": _env_id(env), "env": _name(base),
        "wrappers": [[_name(w), {a: _plain(getattr(w, a)) for a in _WRAPPER_STATE[_name(w)]}] for w in wrappers],
        "np_random": base.np_random.bit_generator.state, "np_random_seed": int(base.np_random_seed),
    }
    if _is_mujoco(base):
        out["mujoco"] = _mujoco_state(base)
    else:
        out["attributes"] = {a: _plain(getattr(base, a)) for a in _PYTHON_STATE[_name(base)]}
    return out


def set_env_state(env: gym.Env, state: dict[str, Any]) -> None:
    """Restore :func:`env_state` output into ``env``, an instance of the same id; a :class:`SnapshotError` when
    the env, a wrapper or the model differs."""
    wrappers, base = _layers(env)
    _check_supported(env, base)
    env_id = _env_id(env)
    if state["id"] != env_id or state["env"] != _name(base):
        raise SnapshotError(f"env {env_id!r}: the snapshot is of {state['id']!r} ({state['env']})")
    names = [name for name, _ in state["wrappers"]]
    if names != [_name(w) for w in wrappers]:
        raise SnapshotError(f"env {env_id!r}: the snapshot's wrappers {names} differ from this env's "
                            f"{[_name(w) for w in wrappers]}")
    for w, (_, attrs) in zip(wrappers, state["wrappers"]):
        for a, v in attrs.items():
            setattr(w, a, v)
        if getattr(w, "checked_step", False):   # the checker's one-off data-reuse check: nothing to compare with
            w._previous_data, w.checked_data_reuse = None, True
    base.np_random.bit_generator.state = state["np_random"]
    base._np_random_seed = int(state["np_random_seed"])
    if "mujoco" in state:
        _set_mujoco_state(base, state["mujoco"], env_id)
    else:
        for a, v in state["attributes"].items():
            setattr(base, a, v.copy() if isinstance(v, np.ndarray) else v)
