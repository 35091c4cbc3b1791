"""What the off-policy actor-critics (SAC, TD3) share: the settings of the replay buffer and of the update, and the
target networks' Polyak step."""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn


@dataclass(frozen=True)
class OffPolicyConfig:
    """Replay buffer, replay ratio and optimiser settings (defaults: Stable-Baselines3's for MuJoCo)."""

    section: ClassVar[str] = "offpolicy"
    """The config section that holds these settings (named in errors)."""

    lr: float = 3e-4
    """Adam step size of every network (and of SAC's temperature)."""
    actor_lr_halving: int = 0
    """The actor's step size is halved every this many gradient steps (the DAC reference's schedule: 100,000);
    0 keeps it at ``lr``."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak rate of the target networks."""
    batch_size: int = 256
    """Transitions per gradient step."""
    buffer_size: int = 1_000_000
    """Replay capacity in transitions."""
    learning_starts: int = 10_000
    """No gradient step before the buffer holds this many transitions; the workers take uniform random actions
    for their share of these first steps."""
    updates_per_step: float = 1.0
    """Gradient steps per environment step received (the replay ratio), whatever the worker count."""
    checkpoint_buffer: bool = True
    """Checkpoints hold the replay buffer (a resumed run continues with its data); False keeps them small and a
    resumed run refills the buffer from scratch."""
    reward_rows: int = 0
    """Replay rows drawn (uniformly) as the policy batch of each reward-learner schedule, one per policy version
    (DAC's discriminator: one pass of ``gail.minibatch_size`` steps over them); 0: ``learner.train_batch_size``.
    The DAC reference's one discriminator step of 100 per env step is ``100 * learner.train_batch_size`` here."""
    reward_window: int = 0
    """Those rows come from the newest this many transitions in the buffer, so the discriminator tells the expert
    from the recent policies rather than from every policy since the start; 0: from the whole buffer (the DAC
    reference)."""

    def __post_init__(self) -> None:
        s = self.section
        if not 0.0 < self.gamma <= 1.0 or not 0.0 < self.tau <= 1.0:
            raise ValueError(f"{s}.gamma and {s}.tau must be in (0, 1], got {self.gamma}, {self.tau}")
        if self.lr <= 0 or self.updates_per_step <= 0:
            raise ValueError(f"{s}.lr and {s}.updates_per_step must be > 0")
        if self.actor_lr_halving < 0:
            raise ValueError(f"{s}.actor_lr_halving must be >= 0 (0: constant), got {self.actor_lr_halving}")
        if self.reward_rows < 0 or self.reward_window < 0:
            raise ValueError(f"{s}.reward_rows and {s}.reward_window must be >= 0, got {self.reward_rows}, "
                             f"{self.reward_window}")
        if self.batch_size < 1 or self.buffer_size < self.batch_size or self.learning_starts < 0:
            raise ValueError(f"{s}.batch_size ({self.batch_size}) must be >= 1 and at most {s}.buffer_size "
                             f"({self.buffer_size}); {s}.learning_starts must be >= 0")


def halved_lr(lr: float, step: int, every: int) -> float:
    """Staircase decay: ``lr * 0.5 ** floor(step / every)``; ``every = 0`` keeps ``lr``."""
    return lr if every == 0 else lr * 0.5 ** (step // every)


@torch.no_grad()
def polyak_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """theta' <- (1 - tau) theta' + tau theta."""
    targets = list(target.parameters())
    torch._foreach_mul_(targets, 1.0 - tau)
    torch._foreach_add_(targets, list(source.parameters()), alpha=tau)
