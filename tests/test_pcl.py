"""Path Consistency Learning: the consistency C against a plain loop and at episode ends, C = 0 at the soft optimum,
the paper's gradients, convergence to V* and pi* of soft value iteration on a tabular MDP, and the PCL learner on the
actor-learner spine (serial run, summary keys, checkpoints, rollback of a non-finite update)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from torch import nn

from distirl.envs.make import EnvConfig
from distirl.envs.tabular_mdp import TabularMDP
from distirl.irl.maxent import soft_value_iteration_discounted
from distirl.jobs import JobContext, get_job
from distirl.jobs.training import run_training
from distirl.nets.checkpoint import CheckpointError, load_checkpoint
from distirl.nets.policy import PolicyConfig
from distirl.rl.learner import LearnerConfig
from distirl.rl.pcl import PCL, PCLConfig, path_consistency, pcl_objective
from distirl.rl.pcl_learner import PCLLearner, replayed_paths
from distirl.types import Fragment


def consistency_reference(V, V_next, r, log_pi, term, trunc, gamma, tau, d):
    """C(s_{i:i+d}) by the paper's definition, one start and one step at a time."""
    T, N = r.shape
    C = np.zeros((T, N))
    for n in range(N):
        for i in range(T):
            c, j = -V[i, n], 0
            while True:
                t = i + j
                c += gamma ** j * (r[t, n] - tau * log_pi[t, n])
                if term[t, n]:
                    break                                             # V = 0 after a terminal state
                if trunc[t, n] or j == d - 1 or t == T - 1:
                    c += gamma ** (j + 1) * V_next[t, n]             # bootstrap from V(s') of the true next state
                    break
                j += 1
            C[i, n] = c
    return C


@pytest.mark.parametrize("d", [1, 3, 40])
def test_consistency_matches_reference_loop(d):
    rng = np.random.default_rng(d)
    T, N = 12, 5
    V, V_next, r, lp = (rng.normal(size=(T, N)) for _ in range(4))
    term, trunc = rng.random((T, N)) < 0.15, rng.random((T, N)) < 0.1
    trunc &= ~term
    got = path_consistency(*(torch.as_tensor(x) for x in (V, V_next, r, lp, term, trunc)), gamma=0.9, tau=0.3, d=d)
    np.testing.assert_allclose(got.numpy(), consistency_reference(V, V_next, r, lp, term, trunc, 0.9, 0.3, d),
                               atol=1e-12)


def test_consistency_at_episode_ends_by_hand():
    """One path of 4 steps, d = 2, gamma = 0.5, tau = 0, rewards 1: a terminal step has no bootstrap, a truncation
    and the path's last step bootstrap from V(s')."""
    V = torch.tensor([[10.0], [20.0], [30.0], [40.0]])
    V_next = torch.tensor([[20.0], [99.0], [40.0], [8.0]])   # step 1 terminated: its V(s') must not be read
    r, lp = torch.ones(4, 1), torch.zeros(4, 1)
    term = torch.tensor([[False], [True], [False], [False]])
    C = path_consistency(V, V_next, r, lp, term, torch.zeros_like(term), gamma=0.5, tau=0.0, d=2)
    assert C[:, 0].tolist() == [-10 + 1 + 0.5, -20 + 1, -30 + 1 + 0.5 + 0.25 * 8, -40 + 1 + 0.5 * 8]
    trunc = torch.tensor([[False], [True], [False], [False]])              # the same step cut by a time limit
    C = path_consistency(V, V_next, r, lp, torch.zeros_like(term), trunc, gamma=0.5, tau=0.0, d=2)
    assert C[:2, 0].tolist() == [-10 + 1 + 0.5 + 0.25 * 99, -20 + 1 + 0.5 * 99]


def deterministic_mdp(S=6, A=3, gamma=0.9, seed=0):
    """A random MDP with deterministic transitions (where the paper's consistency holds path by path)."""
    rng = np.random.default_rng(seed)
    P = np.zeros((S, A, S))
    P[np.arange(S)[:, None], np.arange(A)[None, :], rng.integers(0, S, (S, A))] = 1.0
    return TabularMDP(P=P, features=np.eye(S), discount=gamma, horizon=10, p0=np.full(S, 1 / S)), rng.random(S)


def soft_optimum(mdp, r, tau):
    """V* = tau log sum_a exp(Q*/tau) and pi* = exp((Q* - V*)/tau), from soft value iteration at temperature 1 on
    r / tau (the soft values scale as V_tau(r) = tau V_1(r / tau))."""
    pi, V = soft_value_iteration_discounted(mdp, r / tau, tol=1e-13)
    return tau * V, pi


def sample_paths(mdp, r, policy_probs, rng, *, n, T):
    """n paths of T steps from p0 under per-state action probabilities (S, A), time-major."""
    succ = mdp.P.argmax(-1)
    s = rng.choice(mdp.n_states, size=n, p=mdp.p0)
    states, actions, next_states = (np.zeros((T, n), np.int64) for _ in range(3))
    for t in range(T):
        cdf = policy_probs[s].cumsum(-1)
        a = (rng.random((n, 1)) > cdf).sum(-1).clip(max=mdp.n_actions - 1)
        states[t], actions[t], next_states[t] = s, a, succ[s, a]
        s = succ[s, a]
    return states, actions, next_states, r[states]


def test_soft_optimum_has_zero_consistency_along_any_path():
    mdp, r = deterministic_mdp()
    tau = 0.4
    V, pi = soft_optimum(mdp, r, tau)
    rng = np.random.default_rng(1)
    s, a, s2, rew = sample_paths(mdp, r, np.full((6, 3), 1 / 3), rng, n=20, T=15)
    no = np.zeros(s.shape, bool)
    C = path_consistency(*(torch.as_tensor(x) for x in (V[s], V[s2], rew, np.log(pi[s, a]), no, no)),
                         gamma=mdp.discount, tau=tau, d=4)
    assert float(C.abs().max()) < 1e-9
    C = path_consistency(*(torch.as_tensor(x) for x in (V[s], V[s2], rew, np.log(pi[s, a]), no, no)),
                         gamma=mdp.discount, tau=tau * 1.1, d=4)                # another temperature's optimum
    assert float(C.abs().max()) > 1e-2


class TabularModel(nn.Module):
    """One-hot parameterisation: logits theta[s, a] and values phi[s] (float64), on integer states."""

    def __init__(self, S: int, A: int) -> None:
        super().__init__()
        self.actor = nn.Parameter(torch.zeros(S, A, dtype=torch.float64))
        self.critic = nn.Parameter(torch.zeros(S, dtype=torch.float64))

    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        return obs.reshape(-1).long()

    def distribution(self, x: torch.Tensor) -> torch.distributions.Categorical:
        return torch.distributions.Categorical(logits=self.actor[x])

    def log_prob(self, dist: torch.distributions.Categorical, actions: torch.Tensor) -> torch.Tensor:
        return dist.log_prob(actions)

    def value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic[x]


def tabular_paths(mdp, r, probs, rng, *, n, T):
    s, a, s2, rew = sample_paths(mdp, r, probs, rng, n=n, T=T)
    no = torch.zeros(s.shape, dtype=torch.bool)
    return {"obs": torch.as_tensor(s[..., None]), "next_obs": torch.as_tensor(s2[..., None]),
            "actions": torch.as_tensor(a), "rewards": torch.as_tensor(rew), "terminated": no, "truncated": no}


def test_policy_and_value_gradients_are_the_papers_updates():
    """-dO/dtheta = tau C sum_j gamma^j grad log pi(a_{i+j}|s_{i+j}) and -dO/dphi = C (grad V(s_i) - gamma^k grad
    V(s_{i+k})), summed over starts and divided by their number (eq. 14), against autograd of O_PCL."""
    mdp, r = deterministic_mdp(S=4, A=3, seed=2)
    model = TabularModel(4, 3)
    torch.manual_seed(0)
    with torch.no_grad():
        model.actor.normal_()
        model.critic.normal_()
    tau, gamma, d = 0.7, mdp.discount, 3
    algo = PCL(model, PCLConfig(tau=tau, gamma=gamma, rollout_length=d))
    paths = tabular_paths(mdp, r, np.full((4, 3), 1 / 3), np.random.default_rng(3), n=3, T=7)
    C, _ = algo.consistency(paths)
    pcl_objective(C).backward()
    auto_theta, auto_phi = model.actor.grad.clone(), model.critic.grad.clone()
    s, a = paths["obs"][..., 0], paths["actions"]
    T, N = s.shape
    theta, phi = torch.zeros_like(auto_theta), torch.zeros_like(auto_phi)
    for n in range(N):
        for i in range(T):
            k = min(d, T - i)                           # no episode ends here: only the path's own end cuts
            for j in range(k):
                grad_log_pi = -torch.softmax(model.actor[s[i + j, n]].detach(), -1)
                grad_log_pi[a[i + j, n]] += 1.0
                theta[s[i + j, n]] += tau * C[i, n].detach() * gamma ** j * grad_log_pi
            phi[s[i, n]] += C[i, n].detach()
            phi[paths["next_obs"][i + k - 1, n, 0]] -= C[i, n].detach() * gamma ** k
    torch.testing.assert_close(-auto_theta, theta / (T * N))
    torch.testing.assert_close(-auto_phi, phi / (T * N))


def test_tabular_pcl_converges_to_the_soft_optimum():
    """Trained on sampled paths (half from the current policy, half uniform), one-hot PCL reaches V* and pi* of soft
    value iteration: max |V - V*| and the largest total variation between pi(.|s) and pi*(.|s) within margins
    (measured over sampling seeds 4-7: at most 1.8e-4 and 7e-6 after 400 steps; the bounds leave a factor of 25)."""
    mdp, r = deterministic_mdp()
    tau = 0.5
    V_star, pi_star = soft_optimum(mdp, r, tau)
    model = TabularModel(6, 3)
    algo = PCL(model, PCLConfig(tau=tau, gamma=mdp.discount, rollout_length=3))
    rng = np.random.default_rng(4)
    steps = 400
    for step in range(steps):
        for group in algo.optimizer.param_groups:       # Adam's step from 0.5 down to 0.01
            group["lr"] = 0.5 * 0.02 ** (step / steps)
        probs = torch.softmax(model.actor.detach(), -1).numpy()
        on, off = (tabular_paths(mdp, r, p, rng, n=16, T=10) for p in (probs, np.full((6, 3), 1 / 3)))
        algo.update({k: torch.cat([on[k], off[k]], 1) for k in on})
    V = model.critic.detach().numpy()
    pi = torch.softmax(model.actor.detach(), -1).numpy()
    assert np.abs(V - V_star).max() < 5e-3, (V, V_star)
    assert 0.5 * np.abs(pi - pi_star).sum(-1).max() < 2e-4, (pi, pi_star)


# ---- the learner on the actor-learner spine ----

SMOKE = ["run.total_env_steps=2048", "learner.train_batch_size=512", "env.num_envs=2", "rollout.fragment_length=64",
         "eval.episodes=1", "eval.every_updates=2", "pcl.gradient_steps=2"]


def test_serial_pcl_run_trains_end_to_end_and_declares_its_summary_keys(tmp_path):
    folder = run_training("configs/pcl_cartpole.yaml", SMOKE + ["run.name=pcl"], out=tmp_path,
                          ctx=JobContext(serial=True, progress=False))
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["policy_version"] == 4 and summary["env_steps"] == 2048
    job = get_job("pcl")
    undeclared = [k for k, v in summary.items() if isinstance(v, (int, float)) and not isinstance(v, bool)
                  and not job.reports(k)]
    assert not undeclared
    ckpt = load_checkpoint((folder / "checkpoints" / "last.pt").read_bytes())
    assert ckpt["gradient_steps"] == 8 and ckpt["replay"]["rewards"].shape == (2048 // 64, 64)
    header = (folder / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"pcl_loss", "consistency_abs", "replay_size"} <= set(header)


def test_resume_continues_a_serial_pcl_run(tmp_path):
    serial = JobContext(serial=True, progress=False)
    folder = run_training("configs/pcl_cartpole.yaml", SMOKE + ["run.name=pcl", "run.total_env_steps=1024"],
                          out=tmp_path, ctx=serial)
    run_training(None, ["run.total_env_steps=2048"], out=None,
                 ctx=JobContext(serial=True, progress=False, resume=folder))
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["env_steps"] == 2048 and summary["policy_version"] == 4


def cartpole_fragment(seq: int, T: int = 16, M: int = 2, reward: float = 1.0) -> Fragment:
    rng = np.random.default_rng(seq)
    obs = rng.normal(size=(T, M, 4)).astype(np.float32)
    done = np.zeros((T, M), bool)
    done[T // 2, 0] = True
    return Fragment(obs=obs, next_obs=np.roll(obs, -1, 0), actions=rng.integers(0, 2, (T, M)),
                    rewards=np.full((T, M), reward, np.float32), terminated=done, truncated=np.zeros((T, M), bool),
                    log_probs=np.full((T, M), -0.69, np.float32), values=np.zeros((T, M), np.float32),
                    episode_returns=np.zeros(0, np.float32), episode_lengths=np.zeros(0, np.int64),
                    policy_version=0, actor_id=0, seq=seq)


def small_learner(**pcl) -> PCLLearner:
    return PCLLearner(env=EnvConfig(id="CartPole-v1", num_envs=2), policy=PolicyConfig(hidden=(16,)),
                      learner=LearnerConfig(algorithm="pcl", train_batch_size=32),
                      pcl=PCLConfig(rollout_length=4, gradient_steps=2, **pcl))


def test_checkpoint_restores_networks_optimiser_replay_and_rng():
    a = small_learner()
    for seq in range(3):
        a.add(cartpole_fragment(seq))
        a.update()
    assert len(a.replay) == 6 and replayed_paths(2, 0.5) == 2
    b = small_learner()
    b.load_state(a.state())
    for x, y in zip(a.policy.parameters(), b.policy.parameters()):
        assert torch.equal(x, y)
    assert b.version == 3 and b.gradient_steps == 6
    for f in ("obs", "actions", "terminated"):
        np.testing.assert_array_equal(a.replay.arrays[f], b.replay.arrays[f])
    for x in (a, b):                                   # the same next update, replay sample included
        x.add(cartpole_fragment(9))
    assert a.update()["pcl_loss"] == b.update()["pcl_loss"]
    ppo_like = load_checkpoint(a.state()) | {"optimizer": {}}
    del ppo_like["pcl"]
    with pytest.raises(CheckpointError, match="key 'optimizer'"):
        small_learner().load_state_tree(ppo_like, "ckpt")


def test_nonfinite_update_is_rolled_back_and_its_paths_are_not_replayed():
    learner = small_learner()
    learner.add(cartpole_fragment(0))
    learner.update()
    before = learner.weights()
    learner.add(cartpole_fragment(1, reward=3e38))              # C^2 overflows float32
    metrics = learner.update()
    assert metrics["nonfinite_updates"] == 1 and learner.version == 2 and len(learner.replay) == 2
    for k, v in learner.weights().items():
        np.testing.assert_array_equal(v, before[k])
    learner.add(cartpole_fragment(2))
    assert np.isfinite(learner.update()["pcl_loss"])


def test_config_errors_name_the_key():
    with pytest.raises(ValueError, match=r"pcl\.replay_share"):
        PCLConfig(replay_share=1.0)
    with pytest.raises(ValueError, match=r"pcl\.rollout_length"):
        PCLConfig(rollout_length=0)
    with pytest.raises(ValueError, match=r"pcl\.tau"):
        PCLConfig(tau=float("nan"))
