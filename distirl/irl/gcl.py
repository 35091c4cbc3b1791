"""Guided cost learning (Finn, Levine & Abbeel, ICML 2016): sample-based MaxEnt IRL with a learned reward, an
importance-sampled partition function and a policy trained by entropy-regularised RL on the learned reward.

MaxEnt model of trajectories ``tau = (s_0, a_0, ..., a_{T-2}, s_{T-1})``: ``p(tau) = p_dyn(tau) exp(R_psi(tau)) / Z``
with ``R_psi(tau) = sum_t r_psi(s_t)``, ``p_dyn`` the (unknown) initial-state and transition probabilities and
``Z = sum_tau p_dyn(tau) exp(R_psi(tau))``. Samples come from the mixture of the recent policies and a
behaviour-cloned density of the demonstrations, ``q(tau) = p_dyn(tau) sum_c (n_c / N) prod_t pi_c(a_t|s_t)``; the
``p_dyn`` factors cancel in every ratio, so nothing here needs the dynamics:

- ``log Z ~ log (1/N) sum_j exp(R_psi(tau_j)) / q(tau_j)`` (Finn et al. 2016, sec. 4; computed with logsumexp);
- reward loss ``L(psi) = -(1/|D|) sum_{tau in D} R_psi(tau) + log Z`` (the negative demonstration log-likelihood);
- the lecture's discriminator ``D_psi(tau) = (exp(R_psi)/Z) / (exp(R_psi)/Z + q(tau))``, whose loss is
  ``E_p[-log D] + E_q[-log(1 - D)]`` (Finn, Christiano, Abbeel & Levine 2016, 'A Connection between GANs, IRL and
  Energy-Based Models').
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
import torch
import torch.nn.functional as F

from distirl.config import ConfigError
from distirl.irl.deep_maxent import reward_mlp
from distirl.irl.problem import IRLProblem
from distirl.irl.result import IRLResult
from distirl.irl.sampled_soft_q import TransitionBuffer, policy_entropy, soft_q_iteration
from distirl.irl.tabular_demos import sample_trajectories
from distirl.nets.optim import adam


def trajectory_log_prob(log_pi: np.ndarray, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """``sum_{t < T-1} log pi_t(a_t | s_t)`` of (M, T) trajectories: (M,); ``log_pi`` is (S, A) or (T, S, A).

    The last action does not change any state of ``tau`` and is not part of it.
    """
    T = states.shape[1]
    s, a = states[:, :-1], actions[:, :-1]
    lp = log_pi[s, a] if log_pi.ndim == 2 else log_pi[np.arange(T - 1)[None, :], s, a]
    return lp.sum(axis=1)


def mixture_log_density(log_q: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``log sum_c (n_c / N) q_c(tau)`` from component log-densities (C, ...) and samples per component (C,)."""
    counts = np.asarray(counts, dtype=np.float64)
    log_w = np.log(counts / counts.sum()).reshape((-1,) + (1,) * (log_q.ndim - 1))
    z = log_q + log_w
    m = z.max(axis=0)
    return m + np.log(np.exp(z - m).sum(axis=0))


def log_partition_estimate(R: torch.Tensor, log_q: torch.Tensor) -> torch.Tensor:
    """Importance-sampled ``log Z = log (1/N) sum_j exp(R_j) / q_j`` from N samples ``tau_j ~ q`` (logsumexp).

    Reduces the last axis: (N,) gives one estimate, (G, N) one per group (e.g. per initial state).
    """
    return torch.logsumexp(R - log_q, dim=-1) - math.log(R.shape[-1])


def gcl_reward_loss(R_demo: torch.Tensor, R_samp: torch.Tensor, log_q_samp: torch.Tensor) -> torch.Tensor:
    """``-(1/|D|) sum_D R_psi(tau) + log Z`` (Finn et al. 2016, eq. 2 with cost -R), ``Z`` importance-sampled.

    ``R_samp``/``log_q_samp`` (N,) estimate one ``Z``; (|D|, N) estimate ``Z(s_0)`` per demonstration from samples
    that start at its initial state, and the loss averages ``log Z(s_0)`` over the demonstrations.
    """
    return -R_demo.mean() + log_partition_estimate(R_samp, log_q_samp).mean()


def gcl_discriminator(R: torch.Tensor, log_q: torch.Tensor, log_Z: torch.Tensor | float) -> torch.Tensor:
    """``D = (exp(R)/Z) / (exp(R)/Z + q) = sigmoid(R - log Z - log q)``: probability that tau is a demonstration."""
    return torch.sigmoid(R - log_Z - log_q)


def gcl_discriminator_loss(R_demo: torch.Tensor, log_q_demo: torch.Tensor, R_samp: torch.Tensor,
                           log_q_samp: torch.Tensor, log_Z: torch.Tensor | float) -> torch.Tensor:
    """``E_demos[-log D] + E_samples[-log(1 - D)]`` with the discriminator of :func:`gcl_discriminator`.

    ``log_Z`` broadcasts against both: a scalar, or (|D|,) for demonstrations and (|D|, N) for their samples.
    """
    return -(F.logsigmoid(R_demo - log_Z - log_q_demo).mean() + F.logsigmoid(-(R_samp - log_Z - log_q_samp)).mean())


def importance_ess(R: np.ndarray, log_q: np.ndarray) -> float:
    """Effective sample size ``(sum w)^2 / sum w^2`` of the weights ``w = exp(R) / q``, over N (in (0, 1])."""
    lw = R - log_q
    w = np.exp(lw - lw.max())
    return float(w.sum() ** 2 / (w @ w) / len(w))


def demo_policy(states: np.ndarray, actions: np.ndarray, n_states: int, n_actions: int,
                smoothing: float) -> np.ndarray:
    """Behaviour-cloned density of the demonstrations: ``(n(s, a) + alpha) / (n(s) + A alpha)``, (S, A)."""
    counts = np.bincount((states[:, :-1] * n_actions + actions[:, :-1]).ravel(),
                         minlength=n_states * n_actions).reshape(n_states, n_actions) + smoothing
    return counts / counts.sum(axis=1, keepdims=True)


@dataclass(frozen=True)
class GCLConfig:
    """Guided cost learning settings."""

    iterations: int = 200
    """Rounds of (soft Q-iteration, policy sampling, reward update)."""
    samples_per_demo: int = 16
    """Policy trajectories sampled per round from each demonstration's initial state."""
    history: int = 5
    """Rounds of policy samples (with their policies' densities) kept in the partition estimates."""
    reward_steps: int = 1
    """Adam steps on the reward per round."""
    lr: float = 0.05
    """Adam step size of the reward."""
    l2: float = 1.0
    """Penalty ``l2/2 sum_s r(s)^2`` on the reward values, added to the loss (MaxEnt's ``maxent.l2`` for one-hot)."""
    weight_decay: float = 0.0
    """Adam weight decay on the reward network."""
    hidden: tuple[int, ...] = ()
    """Hidden widths of the reward network over state features; empty: a linear reward ``phi @ w + b``."""
    activation: Literal["relu", "tanh"] = "relu"
    """Hidden activation."""
    objective: Literal["likelihood", "discriminator"] = "likelihood"
    """'likelihood': the importance-sampled MaxEnt loss; 'discriminator': the lecture's D form and its loss."""
    demo_smoothing: float = 1.0
    """Additive smoothing alpha of the demonstrations' behaviour-cloned density in the sampling mixture."""
    buffer_size: int = 200_000
    """Replay buffer of sampled transitions for the soft Q-iteration."""
    policy_step: float = 1.0
    """Fraction of the way each soft Q table moves to its backup per round (1: a full backup)."""
    seed: int = 0
    """Seed of the reward's initial weights and of the policy's sampling."""
    log_every: int = 10
    """Record metrics every this many rounds."""
    threads: int = 1
    """torch intra-op threads while fitting (restored afterwards)."""

    def __post_init__(self) -> None:
        for key in ("iterations", "samples_per_demo", "history", "reward_steps", "buffer_size", "log_every",
                    "threads"):
            if getattr(self, key) < 1:
                raise ConfigError(f"gcl.{key} must be >= 1, got {getattr(self, key)}")
        if not self.lr > 0:
            raise ConfigError(f"gcl.lr must be > 0, got {self.lr}")
        for key in ("l2", "weight_decay"):
            if not getattr(self, key) >= 0:
                raise ConfigError(f"gcl.{key} must be >= 0, got {getattr(self, key)}")
        if not self.demo_smoothing > 0:
            raise ConfigError(f"gcl.demo_smoothing must be > 0, got {self.demo_smoothing}")
        if not 0 < self.policy_step <= 1:
            raise ConfigError(f"gcl.policy_step must lie in (0, 1], got {self.policy_step}")
        if any(h < 1 for h in self.hidden):
            raise ConfigError(f"gcl.hidden must list positive widths, got {list(self.hidden)}")


def init_reward(n_features: int, cfg: GCLConfig) -> torch.nn.Module:
    """The reward network (float64), seeded; its output layer starts at zero, so the first policy is uniform."""
    torch.manual_seed(cfg.seed)
    net = reward_mlp(n_features, cfg.hidden, cfg.activation).double()
    torch.nn.init.zeros_(net[-1].weight)
    torch.nn.init.zeros_(net[-1].bias)
    return net


def grouped_log_q(policies: list[np.ndarray], log_pi_demo: np.ndarray, states: np.ndarray, actions: np.ndarray,
                  per_round: int) -> tuple[np.ndarray, np.ndarray]:
    """Log mixture densities of (G, N, T) grouped trajectories: (all components, policies only), each (G, N).

    The last trajectory of each group is its demonstration; the others came ``per_round`` from each policy.
    """
    G, N, T = states.shape
    flat_s, flat_a = states.reshape(G * N, T), actions.reshape(G * N, T)
    comps = np.stack([trajectory_log_prob(lp, flat_s, flat_a).reshape(G, N) for lp in policies + [log_pi_demo]])
    counts = [per_round] * len(policies)
    return mixture_log_density(comps, counts + [1]), mixture_log_density(comps[:-1], counts)


class GuidedCostLearning:
    """GCL on a tabular problem: the learner runs the MDP as a simulator (reset to a demonstration's initial state,
    step a policy) and never reads its transition probabilities."""

    config_cls: ClassVar[type] = GCLConfig
    requires: ClassVar[frozenset[str]] = frozenset({"demos"})

    def __init__(self, cfg: GCLConfig) -> None:
        self.cfg = cfg

    def fit(self, problem: IRLProblem) -> IRLResult:
        """Learn a reward from the demonstrations; ``summary['env_steps']`` counts the simulator's transitions."""
        problem.require(self.requires, "guided cost learning")
        threads = torch.get_num_threads()
        torch.set_num_threads(self.cfg.threads)
        try:
            return self._fit(problem)
        finally:
            torch.set_num_threads(threads)

    def _fit(self, problem: IRLProblem) -> IRLResult:
        cfg, mdp, demos = self.cfg, problem.mdp, problem.demos
        S, A, T, M, k = mdp.n_states, mdp.n_actions, demos.length, demos.n, cfg.samples_per_demo
        rng = np.random.default_rng(cfg.seed)
        phi = torch.as_tensor(mdp.features, dtype=torch.float64)
        net = init_reward(mdp.n_features, cfg)
        opt = adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        buffer = TransitionBuffer(n_states=S, n_actions=A, capacity=cfg.buffer_size)
        buffer.add(demos.states, demos.actions)
        log_pi_D = np.log(demo_policy(demos.states, demos.actions, S, A, cfg.demo_smoothing))
        starts = np.repeat(demos.states[:, 0], k)
        d_states = torch.as_tensor(demos.states)
        rounds: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque(maxlen=cfg.history)
        Q, env_steps, history = None, 0, []
        for it in range(cfg.iterations):
            with torch.no_grad():
                r = net(phi).squeeze(-1).numpy()
            Q, pi = soft_q_iteration(r, *buffer.arrays(), n_actions=A, horizon=T, Q_prev=Q, step=cfg.policy_step)
            batch = sample_trajectories(mdp, pi, M * k, T, rng, start=starts)  # the simulator: reset, step pi
            env_steps += buffer.add(batch.states, batch.actions)
            rounds.append((batch.states.reshape(M, k, T), batch.actions.reshape(M, k, T), np.log(pi)))
            states = np.concatenate([b[0] for b in rounds] + [demos.states[:, None]], axis=1)
            actions = np.concatenate([b[1] for b in rounds] + [demos.actions[:, None]], axis=1)
            log_q, log_q_pol = grouped_log_q([b[2] for b in rounds], log_pi_D, states, actions, k)
            x_states, lq, lq_pol = torch.as_tensor(states), torch.as_tensor(log_q), torch.as_tensor(log_q_pol)
            for _ in range(cfg.reward_steps):
                r_t = net(phi).squeeze(-1)
                R_all, R_demo = r_t[x_states].sum(dim=-1), r_t[d_states].sum(dim=-1)
                if cfg.objective == "likelihood":
                    loss = gcl_reward_loss(R_demo, R_all, lq)
                else:
                    log_Z = log_partition_estimate(R_all, lq)
                    loss = gcl_discriminator_loss(R_demo, lq_pol[:, -1], R_all[:, :-1], lq_pol[:, :-1], log_Z[:, None])
                    # the demonstration term broadcasts log_Z (G,) against (G,); samples against (G, N - 1)
                loss = loss + 0.5 * cfg.l2 * (r_t * r_t).sum()
                opt.zero_grad()
                loss.backward()
                opt.step()
            if it % cfg.log_every == 0 or it == cfg.iterations - 1:
                history.append(_metrics(it, net, phi, states, log_q, log_q_pol, pi, float(loss.detach()), env_steps))
        with torch.no_grad():
            reward = net(phi).squeeze(-1).numpy().copy()
        last = history[-1]
        summary = {"env_steps": env_steps, "gcl_log_z": last["log_z"], "gcl_ess": last["ess"],
                   "gcl_discriminator_accuracy": last["d_accuracy"]}
        return IRLResult(reward=reward, history=tuple(history), summary=summary, info={"net": net, "policy": pi})


def _metrics(it: int, net: torch.nn.Module, phi: torch.Tensor, states: np.ndarray, log_q: np.ndarray,
             log_q_pol: np.ndarray, pi: np.ndarray, loss: float, env_steps: int) -> dict[str, float]:
    """One logged row: loss, mean log Z(s_0), importance ESS, discriminator accuracy, returns, policy entropy."""
    with torch.no_grad():
        r = net(phi).squeeze(-1).numpy()
    R = r[states].sum(axis=-1)
    log_z = log_partition_estimate(torch.as_tensor(R), torch.as_tensor(log_q))
    D = gcl_discriminator(torch.as_tensor(R), torch.as_tensor(log_q_pol), log_z[:, None]).numpy()
    acc = 0.5 * float((D[:, -1] > 0.5).mean() + (D[:, :-1] <= 0.5).mean())
    ess = float(np.mean([importance_ess(R[g], log_q[g]) for g in range(R.shape[0])]))
    return {"iteration": it, "loss": loss, "log_z": float(log_z.mean()), "ess": ess, "d_accuracy": acc,
            "demo_return": float(R[:, -1].mean()), "policy_return": float(R[:, :-1].mean()),
            "policy_entropy": policy_entropy(pi, states[:, :-1].reshape(-1, states.shape[-1])), "env_steps": env_steps}
