"""Common gymnasium shell of the three Quanser simulations: timing, batch hooks, action checks.

A subclass supplies the physics as batch functions (``dynamics``, ``state_to_obs``, ``obs_to_state``,
``reward_batch``); the shell keeps the current state, the seeded RNG and the gymnasium bookkeeping.
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from distirl.envs.quanser.common import as_batch, check_integrator


class QuanserEnv(gym.Env[np.ndarray, np.ndarray]):
    """Base of the Quanser environments (gymnasium 1.x API; no rendering)."""

    metadata: dict[str, Any] = {"render_modes": []}

    #: Width of the full simulation state used by :meth:`dynamics`.
    state_dim: int = 0

    def __init__(self, *, fs: float, fs_ctrl: float, n_sub: int, integrator: str,
                 render_mode: str | None = None) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (no rendering implemented), got {render_mode!r}")
        self.render_mode = None
        self.fs = float(fs)
        """Simulation rate [Hz]."""
        self.fs_ctrl = float(fs_ctrl)
        """Control rate [Hz]."""
        self.n_sub = int(n_sub)
        """Simulation substeps per control step."""
        self.dt = 1.0 / self.fs
        """Simulation step [s]."""
        self.dt_ctrl = self.n_sub * self.dt
        """Control step [s]."""
        self.integrator = check_integrator(integrator)
        """Fixed-step integrator: ``"euler"`` (the originals' semi-implicit Euler) or ``"rk4"``."""
        self.metadata = {**self.metadata, "render_fps": self.fs_ctrl}
        self._state: np.ndarray | None = None

    # ----- batch interface (MPC) ---------------------------------------------------------------
    def dynamics(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Next full state after one control step (all substeps), ``(B, state_dim), (B, m) -> (B, state_dim)``."""
        raise NotImplementedError

    def state_to_obs(self, state: np.ndarray) -> np.ndarray:
        """Observation batch (float64) of a full-state batch."""
        raise NotImplementedError

    def obs_to_state(self, obs: np.ndarray) -> np.ndarray:
        """A full state batch consistent with an observation batch (see the subclass for what is lost)."""
        raise NotImplementedError

    def reward_batch(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> np.ndarray:
        """Per-step reward ``(B,)`` of transitions given as observations (the MPC cost uses it)."""
        raise NotImplementedError

    # ----- single-env helpers ------------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """A copy of the current full simulation state, shape ``(state_dim,)``."""
        if self._state is None:
            raise RuntimeError("call reset() before reading the state")
        return self._state.copy()

    def _check_action(self, action: Any) -> np.ndarray:
        """The action as a finite float64 ``(1, m)`` row; a ValueError names a bad shape or index."""
        m = int(self.action_space.shape[0])
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (m,):
            raise ValueError(f"action must have shape ({m},), got {np.shape(action)}")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"action has a non-finite entry at index {int(bad[0])}: {a[bad[0]]}")
        return a[None, :]

    def _initial_state_option(self, options: dict[str, Any] | None, width: int) -> np.ndarray | None:
        """``options["state"]`` as a ``(width,)`` float64 array, or None when absent."""
        if not options or options.get("state") is None:
            return None
        unknown = set(options) - {"state"}
        if unknown:
            raise ValueError(f"reset options: unknown keys {sorted(unknown)}; only 'state' is accepted")
        s = as_batch(options["state"], width, "options['state']")
        if s.shape[0] != 1:
            raise ValueError(f"options['state'] must be one state of width {width}, got shape {s.shape}")
        return s[0].copy()

    def render(self) -> None:
        """No rendering."""
        return None
