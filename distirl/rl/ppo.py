"""Proximal policy optimisation (Schulman et al. 2017): the clipped surrogate L^CLIP, or the KL-penalised surrogate
L^KLPEN with a fixed or adaptive coefficient beta (the paper's section 4)."""
from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch

from distirl.nets.collective import Collective, Solo, my_rows, reduce_gradients, reduce_scalars, share_mean
from distirl.nets.optim import adam, clip_grad_norm
from distirl.nets.policy import ActorCritic
from distirl.rl.gae import standardize_advantages
from distirl.types import Batch


@dataclass(frozen=True)
class PPOConfig:
    """Hyper-parameters of the PPO update."""

    lr: float = 3e-4
    """Adam step size."""
    gamma: float = 0.99
    """Discount factor."""
    lam: float = 0.95
    """GAE lambda."""
    objective: Literal["clip", "kl_penalty"] = "clip"
    """``clip``: L^CLIP = E[min(rho A, clip(rho, 1 - eps, 1 + eps) A)]. ``kl_penalty``: L^KLPEN = E[rho A - beta
    KL[pi_old(.|s), pi(.|s)]], pi_old the policy before the update, the KL exact (:func:`kl_penalty_loss`)."""
    clip: float = 0.2
    """Surrogate clip range epsilon (``clip``; with ``kl_penalty`` it only sets the reported clip fraction)."""
    kl_beta: float = 1.0
    """The KL coefficient beta of ``kl_penalty`` at the start of a run (the paper's 1)."""
    kl_target: float = 0.01
    """d_targ of the adaptive beta: after each update with d = E[KL[pi_old, pi]], beta is halved when d < d_targ /
    1.5 and doubled when d > 1.5 d_targ (:func:`adapt_kl_beta`); 0 keeps beta fixed."""
    vf_clip: float = 0.2
    """Value clip range around the old values; 0 disables value clipping."""
    vf_coef: float = 0.5
    """Weight of the value loss."""
    ent_coef: float = 0.0
    """Weight of the entropy bonus."""
    epochs: int = 10
    """Passes over each batch."""
    minibatch_size: int = 64
    """Transitions per gradient step."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip, a finite number > 0: every minibatch step clips (there is no "off" value; 0 would
    zero the gradients and a negative one flip them). A large value such as 1e9 leaves gradients as they are."""
    normalize_advantages: bool = True
    """Standardise advantages per minibatch."""
    target_kl: float = 0.0
    """Stop the epochs early when the approximate KL exceeds this; 0 disables."""
    weight_decay: float = 0.0
    """L2 penalty on the critic's weights (the GAIL seed used 1e-3)."""
    compile: bool = False
    """Run each minibatch's loss through ``torch.compile`` (generated C++ for its forward and backward: about 1.6x
    less time per minibatch step on 64 x 64 networks, after some 20 s of compiling once per process). Checked
    against the eager loss and gradients on the first minibatch; where compiling fails or disagrees, the update
    goes on eagerly (``ppo_compiled`` = 0 in the metrics)."""

    def __post_init__(self) -> None:
        if not 0.0 < self.gamma <= 1.0 or not 0.0 <= self.lam <= 1.0:
            raise ValueError(f"ppo.gamma must be in (0, 1] and ppo.lam in [0, 1], got {self.gamma}, {self.lam}")
        if self.epochs < 1 or self.minibatch_size < 1:
            raise ValueError("ppo.epochs and ppo.minibatch_size must be >= 1")
        if not (self.clip > 0 and self.lr > 0):      # written so that NaN fails too
            raise ValueError(f"ppo.clip and ppo.lr must be > 0, got {self.clip}, {self.lr}")
        if self.objective not in ("clip", "kl_penalty"):
            raise ValueError(f"ppo.objective must be clip or kl_penalty, got {self.objective!r}")
        if not (0 < self.kl_beta < float("inf") and 0 <= self.kl_target < float("inf")):
            raise ValueError(f"ppo.kl_beta must be > 0 and ppo.kl_target >= 0, got {self.kl_beta}, {self.kl_target}")
        if not 0 < self.max_grad_norm < float("inf"):
            raise ValueError(f"ppo.max_grad_norm must be a finite number > 0 (PPO always clips the gradient norm), "
                             f"got {self.max_grad_norm}")


def clipped_surrogate_loss(log_probs: torch.Tensor, old_log_probs: torch.Tensor, advantages: torch.Tensor,
                           clip: float, rows: int | None = None) -> torch.Tensor:
    """L^CLIP = -E[min(rho * A, clip(rho, 1 - eps, 1 + eps) * A)], rho = pi / pi_old; the expectation over
    ``rows`` rows (default: these), of which these are a share (:func:`~distirl.nets.collective.share_mean`)."""
    ratio = torch.exp(log_probs - old_log_probs)
    terms = torch.min(ratio * advantages, torch.clamp(ratio, 1 - clip, 1 + clip) * advantages)
    return -share_mean(terms, rows or len(terms))


def kl_penalty_loss(log_probs: torch.Tensor, old_log_probs: torch.Tensor, advantages: torch.Tensor,
                    kl: torch.Tensor, beta: torch.Tensor | float, rows: int | None = None) -> torch.Tensor:
    """-L^KLPEN = -E[rho * A - beta * KL[pi_old(.|s), pi(.|s)]], rho = pi / pi_old, ``kl`` per row (``rows`` as in
    :func:`clipped_surrogate_loss`)."""
    terms = torch.exp(log_probs - old_log_probs) * advantages - beta * kl
    return -share_mean(terms, rows or len(terms))


def adapt_kl_beta(beta: float, kl: float, target: float) -> float:
    """The paper's rule: beta / 2 when the update's mean KL d < d_targ / 1.5, beta * 2 when d > 1.5 d_targ, else
    beta; beta as it is when ``target`` is 0 (fixed) or ``kl`` is not finite."""
    if target <= 0 or not np.isfinite(kl):
        return beta
    if kl < target / 1.5:
        return beta / 2
    if kl > target * 1.5:
        return beta * 2
    return beta


def clipped_value_loss(values: torch.Tensor, old_values: torch.Tensor, returns: torch.Tensor,
                       clip: float, rows: int | None = None) -> torch.Tensor:
    """0.5 * E[max((V - R)^2, (V_old + clip(V - V_old, -c, c) - R)^2)]; plain MSE when clip is 0 (``rows`` as in
    :func:`clipped_surrogate_loss`)."""
    terms = (values - returns) ** 2
    if clip > 0:
        terms = torch.max(terms, (old_values + torch.clamp(values - old_values, -clip, clip) - returns) ** 2)
    return 0.5 * share_mean(terms, rows or len(terms))


def standardize_minibatches(adv: torch.Tensor, m: int) -> torch.Tensor:
    """``adv`` (in minibatch order) with every consecutive block of ``m`` rows, the last maybe shorter, standardised
    over itself (:func:`~distirl.rl.gae.standardize_advantages` of each minibatch), the full blocks in one pass."""
    k = len(adv) // m
    full = adv[:k * m].view(k, m)
    parts = [((full - full.mean(1, keepdim=True)) / (full.std(1, keepdim=True) + 1e-8)).reshape(-1) if m > 1
             else adv[:k * m]]
    if len(adv) > k * m:
        parts.append(standardize_advantages(adv[k * m:]))
    return torch.cat(parts)


def ppo_minibatch_loss(policy: ActorCritic, config: PPOConfig, x: torch.Tensor, actions: torch.Tensor,
                       old_log_probs: torch.Tensor, advantages: torch.Tensor, returns: torch.Tensor,
                       old_values: torch.Tensor, rows: int, old_out: torch.Tensor | None = None,
                       old_log_std: torch.Tensor | None = None, beta: torch.Tensor | None = None
                       ) -> tuple[torch.Tensor, torch.Tensor]:
    """L = L^CLIP (or -L^KLPEN) + c_v L^V - c_e H on this member's share of a minibatch of ``rows`` rows (every tensor
    holds this member's rows; advantages standardised over the whole minibatch, :func:`standardize_minibatches`);
    also the detached metrics [policy loss, L^V, H, approx KL, clip fraction] of the share, each a part of the
    minibatch's mean. ``kl_penalty`` needs pi_old's actor outputs ``old_out`` (and ``old_log_std``) and ``beta``."""
    out = policy.actor(x)
    lp, ent_rows = policy.log_prob_entropy_of(out, actions)
    if config.objective == "kl_penalty":
        pl = kl_penalty_loss(lp, old_log_probs, advantages, policy.kl_from(old_out, old_log_std, out), beta, rows)
    else:
        pl = clipped_surrogate_loss(lp, old_log_probs, advantages, config.clip, rows=rows)
    vl = clipped_value_loss(policy.value(x), old_values, returns, config.vf_clip, rows=rows)
    ent = share_mean(ent_rows, rows)
    loss = pl + config.vf_coef * vl - config.ent_coef * ent
    with torch.no_grad():
        log_ratio = lp - old_log_probs
        ratio = log_ratio.exp()
        kl = share_mean((ratio - 1) - log_ratio, rows)
        clip_frac = share_mean(((ratio - 1).abs() > config.clip).float(), rows)
        metrics = torch.stack([pl, vl, ent, kl, clip_frac]).detach()
    return loss, metrics


def compiled_graphs() -> int:
    """Graphs ``torch.compile`` has built in this process so far (-1 where torch does not count them)."""
    try:
        from torch._dynamo.utils import counters
        return int(counters["stats"]["unique_graphs"])
    except Exception:                   # a private counter: absent in some torch builds
        return -1


class PPO:
    """PPO update on an :class:`ActorCritic`; ``update(batch) -> metrics``. In a learner group (``collective``)
    every member holds the whole batch and computes the gradient of its share of each minibatch."""

    def __init__(self, policy: ActorCritic, config: PPOConfig = PPOConfig(), seed: int = 0,
                 collective: Collective = Solo()) -> None:
        self.policy = policy
        self.config = config
        self.collective = collective
        actor_params = [p for n, p in policy.named_parameters() if not n.startswith("critic")]
        self.optimizer = adam(
            [{"params": actor_params}, {"params": policy.critic.parameters(), "weight_decay": config.weight_decay}],
            lr=config.lr, eps=1e-5)
        self.rng = np.random.default_rng(seed)
        self.kl_beta = config.kl_beta           # the KL coefficient of ``kl_penalty``, adapted after each update
        self.loss_fn = ppo_minibatch_loss
        self.compiled = config.compile          # False once compiling failed or disagreed with the eager loss
        self.checked = False                    # a compiled minibatch was compared with the eager one

    def update(self, batch: Batch) -> dict[str, float]:
        """Minibatch epochs of clipped-surrogate updates on ``batch``. Each epoch permutes the batch once and gathers
        it in that order; a step takes its minibatch as slices of the gathered tensors: this member's share of the rows
        (:func:`~distirl.nets.collective.my_rows`, which a learner group sizes step by step) and every row's advantage
        (a minibatch is standardised as a whole)."""
        cfg, pol = self.config, self.policy
        device = pol.device
        columns = (pol.normalize(batch.obs), *(torch.as_tensor(a, device=device) for a in (
            batch.actions, batch.log_probs, batch.advantages, batch.returns, batch.values)))
        n = len(batch)
        penalty, extra = cfg.objective == "kl_penalty", ()
        if penalty:                             # pi_old: the actor's outputs before this update's first step
            with torch.no_grad():
                columns = (*columns, pol.actor(columns[0]))
            old_log_std = None if pol.discrete else pol.log_std.detach().clone()
            extra = (old_log_std, torch.tensor(self.kl_beta, dtype=torch.float32, device=device))
        starts = range(0, n, cfg.minibatch_size)
        names = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac")
        stats: list[list[float]] = []
        stopped = False
        params = list(pol.parameters())
        for _ in range(cfg.epochs):
            order = torch.as_tensor(self.rng.permutation(n), device=device)
            # index_select: about 10x faster on this kind of CPU than indexing with a tensor (c[order])
            gathered = [c.index_select(0, order) for c in columns]
            if cfg.normalize_advantages:
                gathered[3] = standardize_minibatches(gathered[3], cfg.minibatch_size)
            for start in starts:
                m = min(cfg.minibatch_size, n - start)
                share = my_rows(m, self.collective)
                mine = slice(start + share.start, start + share.stop)
                rows = [c[mine] for c in gathered]
                args = (*rows[:6], m, rows[6], *extra) if penalty else (*rows, m)
                metrics = self.minibatch_gradients(params, *args)
                stats.append(reduce_gradients(params, self.collective, metrics.tolist()))
                clip_grad_norm(params, cfg.max_grad_norm)
                self.optimizer.step()
            epoch_kl = [s[3] for s in stats[-max(1, -(-n // cfg.minibatch_size)):]]
            if cfg.target_kl > 0 and np.mean(epoch_kl) > cfg.target_kl:
                stopped = True
                break
        out = {k: float(v) for k, v in zip(names, np.mean(stats, axis=0))}
        out["early_stop"] = float(stopped)
        if penalty:
            out["kl_beta"] = self.kl_beta       # the beta this update used
            out["policy_kl"] = self.mean_kl(columns[0], columns[6], old_log_std)
            self.kl_beta = adapt_kl_beta(self.kl_beta, out["policy_kl"], cfg.kl_target)
        if cfg.compile:
            out["ppo_compiled"] = float(self.compiled)
        if not pol.discrete:
            out["log_std"] = float(pol.log_std.mean().item())
        return out

    def mean_kl(self, x: torch.Tensor, old_out: torch.Tensor, old_log_std: torch.Tensor | None) -> float:
        """d = E[KL[pi_old(.|s), pi(.|s)]] over the whole batch ``x`` with the updated policy, each member of a
        learner group computing its share of the rows, so that every member adapts beta alike."""
        rows = my_rows(len(x), self.collective)
        with torch.no_grad():
            part = self.policy.kl_from(old_out[rows], old_log_std, self.policy.actor(x[rows])).sum()
        return reduce_scalars([part], self.collective)[0] / len(x)

    def state(self) -> dict[str, float]:
        """What an update changes besides the networks and the optimiser: the KL coefficient beta."""
        return {"kl_beta": self.kl_beta}

    def load_state(self, state: dict[str, float]) -> None:
        """Restore :meth:`state`."""
        self.kl_beta = float(state["kl_beta"])

    def minibatch_gradients(self, params: list[torch.nn.Parameter], *args: Any) -> torch.Tensor:
        """The gradients of :func:`ppo_minibatch_loss` on ``args`` into ``params``; its metrics. Compiled where
        ``config.compile`` holds and it works (every call that compiles a graph is compared with the eager loss)."""
        if self.compiled and self.loss_fn is ppo_minibatch_loss:
            self.loss_fn = torch.compile(ppo_minibatch_loss, dynamic=None)
        if self.compiled:
            try:                            # compilers fail in many ways (no C++ toolchain, an unsupported op)
                before = compiled_graphs()      # dynamic=None: a second size (a group's moving shares, a short
                                                # last minibatch) compiles one graph for any number of rows
                loss, metrics = self._backward(self.loss_fn, params, args)
                if not self.checked or compiled_graphs() != before:     # the first call, and one that compiled
                    self._check_compiled(params, args, loss, metrics)      # a graph: compare with the eager loss
                return metrics
            except Exception as err:        # any failure of the fast path means: go on eagerly
                warnings.warn(f"ppo.compile: compiling the PPO loss failed here, going on without it ({err!r:.300})",
                              RuntimeWarning, stacklevel=2)
                self.compiled, self.loss_fn = False, ppo_minibatch_loss
        return self._backward(ppo_minibatch_loss, params, args)[1]

    def _backward(self, fn: Callable[..., tuple[torch.Tensor, torch.Tensor]], params: list[torch.nn.Parameter],
                  args: tuple[Any, ...]) -> tuple[torch.Tensor, torch.Tensor]:
        for p in params:
            p.grad = None
        loss, metrics = fn(self.policy, self.config, *args)
        loss.backward()
        return loss, metrics

    def _check_compiled(self, params: list[torch.nn.Parameter], args: tuple[Any, ...], loss: torch.Tensor,
                        metrics: torch.Tensor) -> None:
        """Recompute the minibatch eagerly; the compiled loss, metrics and gradients must agree (then keep them)."""
        grads = [None if p.grad is None else p.grad.clone() for p in params]
        eager_loss, eager_metrics = self._backward(ppo_minibatch_loss, params, args)
        same = torch.allclose(loss.detach(), eager_loss.detach(), rtol=1e-4, atol=1e-6) and torch.allclose(
            metrics, eager_metrics, rtol=1e-4, atol=1e-6) and all(
            (g is None) == (p.grad is None) and (g is None or torch.allclose(g, p.grad, rtol=1e-3, atol=1e-6))
            for g, p in zip(grads, params))
        if not same:
            raise RuntimeError("the compiled loss or its gradients differ from the eager ones")
        for p, g in zip(params, grads):
            p.grad = g
        self.checked = True
