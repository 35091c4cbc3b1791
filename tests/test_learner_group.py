"""A data-parallel learner group: N members on the same global batch hold identical weights after every update,
and equal one learner's to 1e-5 (PPO, TRPO, GAIL); VAIL's beta is the same on every member. The members run as
threads of this process, each in its own gloo group."""
from __future__ import annotations

import threading
from typing import Any

import numpy as np
import pytest
import torch

from distirl.actors.learner_worker import free_port
from distirl.actors.runner import backend_kwargs
from distirl.jobs.imitation import load_job_demos, reward_learner_factory
from distirl.jobs.training import resolve_config
from distirl.nets.collective import GlooGroup, Solo, gather_rows, my_rows, reduce_gradients
from distirl.rl.offpolicy import make_learner
from distirl.rl.rollout import Sampler
from distirl.transport.channel import pack_fragments, unpack_fragments

SMALL = ["learner.train_batch_size=600", "ppo.epochs=2", "ppo.minibatch_size=75", "env.num_envs=2",
         "rollout.fragment_length=100"]
CASES = {
    "ppo": ("configs/ppo_inverted_pendulum.yaml", SMALL),
    "ppo-kl": ("configs/ppo_inverted_pendulum.yaml", SMALL + ["ppo.objective=kl_penalty", "ppo.kl_target=0.001"]),
    "trpo": ("configs/gail_trpo_hopper.yaml", ["learner.train_batch_size=400", "env.num_envs=2",
                                               "rollout.fragment_length=100", "trpo.vf_optimizer=adam",
                                               "trpo.vf_iters=2", "trpo.vf_minibatch_size=75"]),
    "trpo-lbfgs": ("configs/gail_trpo_hopper.yaml", ["learner.train_batch_size=400", "env.num_envs=2",
                                                     "rollout.fragment_length=100", "trpo.vf_iters=5"]),
    "gail": ("configs/gail_invertedpendulum.yaml", SMALL),
    "gail-normalized": ("configs/gail_invertedpendulum.yaml", SMALL + ["gail.normalize_reward=true"]),
    "airl": ("configs/airl_hopper.yaml", SMALL + ["airl.minibatch_size=75"]),
    "vail": ("configs/vail_hopper.yaml", SMALL + ["vail.minibatch_size=75", "vail.i_c=0.01", "vail.alpha_beta=0.1"]),
}


def _setup(case: str) -> tuple[dict[str, Any], list]:
    """Learner arguments (a reward learner for the imitation jobs) and one global batch of fragments."""
    config, sets = CASES[case]
    _, cfg = resolve_config(config, sets)
    extra = None
    if hasattr(cfg, "imitation"):
        expert = load_job_demos(cfg.env, cfg.imitation).transitions(cfg.imitation.subsample, 0)
        extra = dict(reward_learner=reward_learner_factory(cfg, expert))
    learner_kwargs, sampler_kwargs = backend_kwargs(cfg, 1, extra)
    sampler = Sampler(**sampler_kwargs[0])
    fragments = [sampler.sample() for _ in range(cfg.learner.train_batch_size // sampler.sample().num_steps)]
    sampler.close()
    return learner_kwargs, fragments


def _train(n: int, learner_kwargs: dict[str, Any], fragments: list, updates: int = 2,
           shares: list[float] | None = None) -> list[Any]:
    """n members (one when n is 1, no collective), each given the whole batch ``updates`` times; ``shares``: fixed
    unequal shares of every split instead of shares that follow the members' pace."""
    learners = [make_learner(**learner_kwargs) for _ in range(n)]    # seeded alike: identical at the start
    address = f"127.0.0.1:{free_port('127.0.0.1')}"
    errors: list[BaseException] = []

    def member(r: int) -> None:
        try:
            if n > 1:
                group = GlooGroup(address, r, n, timeout_s=60, balance=shares is None)
                if shares is not None:
                    group.rows.shares = shares
                learners[r].join(group)
            for _ in range(updates):
                for f in fragments:
                    learners[r].add(f)
                learners[r].update()
        except BaseException as exc:  # surfaced in the test thread
            errors.append(exc)

    threads = [threading.Thread(target=member, args=(r,)) for r in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not errors, errors
    return learners


def _flat(tree: Any) -> np.ndarray:
    """Every float tensor / array of a state tree but its optimisers', in key order, as one vector."""
    if isinstance(tree, dict):      # networks only: an optimiser's state only appears after its first step
        parts = [_flat(tree[k]) for k in sorted(tree, key=str) if k != "optimizer"]
        return np.concatenate(parts) if parts else np.zeros(0)
    if isinstance(tree, (list, tuple)):
        parts = [_flat(x) for x in tree]
        return np.concatenate(parts) if parts else np.zeros(0)
    if isinstance(tree, torch.Tensor) and tree.is_floating_point():
        return tree.detach().double().reshape(-1).numpy()
    if isinstance(tree, np.ndarray) and np.issubdtype(tree.dtype, np.floating):
        return tree.astype(np.float64).reshape(-1)
    return np.zeros(0)


def _state(learner: Any) -> dict[str, np.ndarray]:
    out = {"policy": _flat(learner.weights())}
    if getattr(learner.algorithm.config, "objective", "") == "kl_penalty":     # beta, adapted after each update
        out["kl_beta"] = np.array([learner.algorithm.kl_beta])
    if learner.reward_learner is not None:
        out["reward_learner"] = _flat(learner.reward_learner.state())
    return out


@pytest.mark.parametrize("case", ["ppo", "ppo-kl", "trpo", "trpo-lbfgs", "gail", "gail-normalized", "airl"])
def test_two_learners_hold_one_learners_weights(case):
    learner_kwargs, fragments = _setup(case)
    one = _state(_train(1, learner_kwargs, fragments)[0])
    a, b = (_state(m) for m in _train(2, learner_kwargs, fragments))
    start = _state(make_learner(**learner_kwargs))
    for key in one:
        np.testing.assert_array_equal(a[key], b[key], err_msg=f"{key}: the members differ")
        assert np.abs(one[key] - start[key]).max() > 1e-3, f"{key}: the update moved nothing"
        np.testing.assert_allclose(a[key], one[key], rtol=1e-5, atol=1e-5, err_msg=f"{key}: N = 2 != N = 1")


@pytest.mark.parametrize("case", ["ppo", "ppo-kl", "trpo", "gail"])
def test_unequal_shares_give_one_learners_weights(case):
    """Shares of 30 % and 70 % of every minibatch and whole-batch pass (as a balanced group may split them)."""
    learner_kwargs, fragments = _setup(case)
    one = _state(_train(1, learner_kwargs, fragments)[0])
    a, b = (_state(m) for m in _train(2, learner_kwargs, fragments, shares=[0.3, 0.7]))
    for key in one:
        np.testing.assert_array_equal(a[key], b[key], err_msg=f"{key}: the members differ")
        np.testing.assert_allclose(a[key], one[key], rtol=1e-5, atol=1e-5, err_msg=f"{key}: N = 2 != N = 1")


def test_vail_members_share_beta_and_weights():
    learner_kwargs, fragments = _setup("vail")
    a, b = _train(2, learner_kwargs, fragments)
    beta0 = make_learner(**learner_kwargs).reward_learner.beta
    assert a.reward_learner.beta == b.reward_learner.beta != beta0
    for key, value in _state(a).items():
        np.testing.assert_array_equal(value, _state(b)[key], err_msg=key)


def test_gradient_sum_over_shares_is_the_full_minibatch_mean():
    """reduce_gradients over 3 members' shares (sum / m) == the gradient of the mean over all m rows."""
    torch.manual_seed(0)
    w = torch.nn.Parameter(torch.randn(4))
    x = torch.randn(10, 4)
    (x @ w).pow(2).mean().backward()
    want = w.grad.clone()
    address = f"127.0.0.1:{free_port('127.0.0.1')}"
    got: dict[int, torch.Tensor] = {}

    def member(r: int) -> None:
        group = GlooGroup(address, r, 3, timeout_s=30)
        p = torch.nn.Parameter(w.detach().clone())
        rows = x[my_rows(10, group)]
        ((rows @ p).pow(2).sum() / 10).backward()
        reduce_gradients([p], group)
        got[r] = p.grad

    threads = [threading.Thread(target=member, args=(r,)) for r in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert sorted(got) == [0, 1, 2] and [my_rows(10, Solo())] == [slice(0, 10)]
    for r in range(3):
        torch.testing.assert_close(got[r], want, rtol=1e-6, atol=1e-6)


def test_gather_rows_splits_a_whole_batch_pass_and_every_member_gets_all_rows():
    """gather_rows over 3 members: each computes only its share (7 rows: 2, 2, 3), all get the whole (7, 2) result in
    order, the same as one member computing every row."""
    x = np.arange(14, dtype=np.float32).reshape(7, 2)
    want = gather_rows(lambda r: x[r] * 2, 7, Solo())
    np.testing.assert_array_equal(want, x * 2)
    address = f"127.0.0.1:{free_port('127.0.0.1')}"
    got: dict[int, np.ndarray] = {}
    asked: dict[int, int] = {}

    def member(r: int) -> None:
        group = GlooGroup(address, r, 3, timeout_s=30)

        def fn(rows: slice) -> np.ndarray:
            asked[r] = len(x[rows])
            return x[rows] * 2
        got[r] = gather_rows(fn, 7, group)

    threads = [threading.Thread(target=member, args=(r,)) for r in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert asked == {0: 2, 1: 2, 2: 3}
    for r in range(3):
        np.testing.assert_array_equal(got[r], want)


def test_fragments_survive_the_gather_buffer_and_a_cut_one_is_refused():
    _, fragments = _setup("ppo")
    buf = pack_fragments(fragments[:2])
    back = unpack_fragments(buf)
    assert len(back) == 2 and all(np.array_equal(x.obs, y.obs) and x.seq == y.seq for x, y in zip(back, fragments))
    assert unpack_fragments(pack_fragments([])) == []
    with pytest.raises(ValueError, match="bad_pack"):
        unpack_fragments(buf[:-3])


def test_a_member_lost_mid_update_leaves_the_survivor_as_it_was_before_the_step():
    """Member 1 fails after two gradient steps of an update; member 0's next collective times out and
    group_step rolls it back to the state from before the step (both had taken two optimiser steps)."""
    from distirl.actors.learner_worker import group_step

    learner_kwargs, fragments = _setup("ppo")
    learners = [make_learner(**learner_kwargs) for _ in range(2)]
    before = _state(learners[0])["policy"]
    address = f"127.0.0.1:{free_port('127.0.0.1')}"
    errors: dict[int, BaseException] = {}

    def member(r: int) -> None:
        group = GlooGroup(address, r, 2, timeout_s=3)
        learners[r].join(group)
        if r == 1:
            calls = {"n": 0}
            real = group.all_reduce_sum

            def dies_on_the_fourth(flat: torch.Tensor) -> None:
                calls["n"] += 1
                if calls["n"] == 4:     # 1 for the gather's sizes, then 2 gradient steps, then lost
                    raise RuntimeError("member 1 is lost")
                real(flat)

            group.all_reduce_sum = dies_on_the_fourth
        try:
            group_step(learners[r], group, fragments[r::2], max_bytes=1 << 30)
        except RuntimeError as exc:
            errors[r] = exc

    threads = [threading.Thread(target=member, args=(r,)) for r in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert set(errors) == {0, 1}, errors                           # the survivor's collective failed too
    for learner in learners:
        np.testing.assert_array_equal(_state(learner)["policy"], before)
        assert learner.version == 0 and learner.pending_steps == 0


@pytest.mark.ray
def test_a_two_learner_group_on_ray_trains_in_step_and_survives_losing_a_member(ray_session):
    from distirl.actors.runner import make_backend

    _, cfg = resolve_config("configs/cartpole_ppo.yaml", ["learner.train_batch_size=1024", "learner.num_learners=2",
                                                          "workers.step_timeout_s=2", "ppo.epochs=2",
                                                          "learner.balance_rows=true"])     # shares that move
    backend = make_backend(cfg, num_workers=2, serial=False, address=None)

    def weights() -> list[np.ndarray]:
        return [_flat(ray_session.get(m.get_weights.remote())[1]) for m in backend.learners.members]

    try:
        metrics = []
        for _ in range(3):
            metrics.append(backend.train_step())
            backend.broadcast()
            a, b = weights()
            np.testing.assert_array_equal(a, b)
        assert [m["policy_version"] for m in metrics] == [1, 2, 3] and metrics[-1]["num_learners"] == 2
        assert all(m["batch_steps"] >= 1024 for m in metrics)        # the global batch, gathered from both shards
        assert metrics[-1]["admitted_fragments"] >= 3 * 1024 // 500  # summed over both members' sockets
        backend.state()
        ray_session.kill(backend.learners.members[1], no_restart=False)
        versions = []
        for _ in range(3):
            versions.append(backend.train_step()["policy_version"])
            backend.broadcast()
        a, b = weights()
        np.testing.assert_array_equal(a, b)                          # the new member rejoined from member 0
        assert versions == [4, 5, 6] and backend.learner_restarts == 1
        assert np.isfinite(backend.evaluate(1))
    finally:
        backend.close()


def test_a_serial_run_refuses_a_learner_group_and_sac_refuses_one():
    from distirl.actors.runner import make_backend
    from distirl.config import ConfigError

    _, cfg = resolve_config("configs/cartpole_ppo.yaml", ["learner.num_learners=2"])
    with pytest.raises(ConfigError, match="learner.num_learners: 2 needs Ray"):
        make_backend(cfg, num_workers=1, serial=True, address=None)
    with pytest.raises(ConfigError, match="learner.num_learners"):
        resolve_config("configs/sac_pendulum.yaml", ["learner.num_learners=2"])


class _Work:
    """A collective's handle that completes after ``polls`` polls, then ``wait()`` returns or raises ``error``."""

    def __init__(self, polls: int, error: Exception | None = None) -> None:
        self.polls, self.error, self.waited = polls, error, 0

    def is_completed(self) -> bool:
        self.polls -= 1
        return self.polls < 0

    def wait(self) -> bool:
        self.waited += 1
        if self.error is not None:
            raise self.error
        return True


def test_finish_polls_then_waits_and_a_collectives_error_reaches_the_caller():
    from distirl.nets.collective import finish

    done = _Work(polls=3)
    finish(done, poll_s=5.0)
    assert done.polls == -1 and done.waited == 1          # seen complete by polling, then wait() once
    stuck = _Work(polls=10**9)
    finish(stuck, poll_s=0.01)
    assert stuck.waited == 1 and stuck.polls > 0           # gave up polling after poll_s and blocked in wait()
    with pytest.raises(RuntimeError, match="peer lost"):
        finish(_Work(polls=0, error=RuntimeError("peer lost")), poll_s=1.0)


def test_rebalance_moves_to_the_split_at_which_members_finish_together():
    """Work proportional to rows at speeds v: busy_r = share_r / v_r; rate 1 gives shares v / sum(v) at once, a
    smaller rate part of the way (geometrically), and the bounds clip a share to [0.5, 1.5] of an equal one."""
    from distirl.nets.collective import boundaries, rebalance

    speeds, shares = [3.0, 1.0, 2.0], [1 / 3] * 3
    busy = [s / v for s, v in zip(shares, speeds)]
    np.testing.assert_allclose(rebalance(shares, busy, 1.0, (0.1, 3.0)), [0.5, 1 / 6, 1 / 3], rtol=1e-12)
    half = rebalance(shares, busy, 0.5, (0.1, 3.0))
    want = np.sqrt([3.0, 1.0, 2.0]) / np.sqrt([3.0, 1.0, 2.0]).sum()
    np.testing.assert_allclose(half, want, rtol=1e-12)
    clipped = rebalance([0.5, 0.5], [0.1, 10.0], 1.0, (0.5, 1.5))
    assert clipped[0] > clipped[1] >= 0.25 - 1e-12 and sum(clipped) == pytest.approx(1.0)
    for m in (1, 7, 10, 8192, 65536):
        cuts = boundaries(m, [0.41, 0.26, 0.33])
        assert cuts[0] == 0 and cuts[-1] == m and cuts == sorted(cuts)
        assert cuts[1:3] == [int(m * 0.41), int(m * 0.67)]
        assert boundaries(m, [1 / 3] * 3) == [r * m // 3 for r in range(3)] + [m]


@pytest.mark.parametrize("balance", [True, False])
def test_shares_follow_a_slower_member_and_stay_equal_when_not_balancing(balance):
    """Member 1 takes twice as long per row; balanced shares settle near 2 : 1 (the split at which both arrive
    together) and are the same on both members; with ``balance=False`` every split stays 500 / 500."""
    import time

    address = f"127.0.0.1:{free_port('127.0.0.1')}"
    seen: dict[int, tuple[list[float], list[int]]] = {}

    def member(r: int) -> None:
        group = GlooGroup(address, r, 2, timeout_s=30, balance=balance)
        sizes = []
        for _ in range(40):
            rows = group.split(1000)
            sizes.append(rows.stop - rows.start)
            time.sleep((rows.stop - rows.start) * (10e-6 if r == 0 else 20e-6))
            group.all_reduce_sum(torch.zeros(3))
        seen[r] = (group.rows.shares, sizes)

    threads = [threading.Thread(target=member, args=(r,)) for r in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    (shares0, sizes0), (shares1, sizes1) = seen[0], seen[1]
    assert shares0 == shares1 and all(a + b == 1000 for a, b in zip(sizes0, sizes1))
    if balance:
        assert shares0[0] == pytest.approx(2 / 3, abs=0.05) and abs(sizes0[-1] - 667) <= 70
    else:
        assert sizes0 == [500] * 40 and shares0 == [0.5, 0.5]
