"""Planning: optimisers on a quadratic with a known minimum, ABC's phases one by one, bounds, warm start,
the dynamics model on a known linear system, and the MPC cost against a one-candidate reference loop."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from distirl.planning import optimizers as O
from distirl.planning.dynamics import DynamicsConfig, DynamicsModel, prediction_errors
from distirl.planning.mpc import MPCController, PlannerConfig, sequence_cost
from distirl.planning.tasks import PlanningTask

H, A = 3, 2
LO = np.tile([-1.0, -2.0], (H, 1))
HI = np.tile([1.0, 0.5], (H, 1))
X_STAR = np.array([[0.3, -1.2], [-0.5, 0.1], [0.8, -0.4]])        # inside the bounds


def quad(x: np.ndarray) -> np.ndarray:
    return ((x - X_STAR) ** 2).sum(axis=(1, 2))


# (name, budget, population, tolerance on the cost at the returned sequence); 6 dimensions
CASES = [("rs", 20_000, 500, 0.15), ("sa", 6_000, 10, 3e-3), ("abc", 6_000, 30, 1e-3), ("cem", 3_000, 100, 1e-5)]


@pytest.mark.parametrize("name,budget,pop,tol", CASES)
def test_optimizer_finds_quadratic_minimum(name, budget, pop, tol):
    cfg = O.OptimizerConfig(name=name, budget=budget, population=pop, abc=O.ABCConfig(limit=20))
    res = O.make_optimizer(cfg).optimize(quad, LO, HI, np.random.default_rng(0))
    assert res.evaluations <= budget
    assert float(quad(res.best[None])[0]) == pytest.approx(res.cost)
    assert res.cost < tol, f"{name}: cost {res.cost} at budget {budget}"


@pytest.mark.parametrize("name", sorted(O.OPTIMIZERS))
def test_bounds_never_violated(name):
    """Every candidate ever scored lies in the box, even with an init outside it and a minimum outside it."""
    lo = np.tile([-0.3, 0.2], (H, 1))
    hi = np.tile([0.1, 0.25], (H, 1))
    seen = []

    def cost(x):
        seen.append(x.copy())
        return ((x - 5.0) ** 2).sum(axis=(1, 2))       # pushes every coordinate to its upper bound

    cfg = O.OptimizerConfig(name=name, budget=600, population=20, sa=O.SAConfig(step_scale=2.0),
                            cem=O.CEMConfig(init_std=3.0))
    res = O.make_optimizer(cfg).optimize(cost, lo, hi, np.random.default_rng(1), init=np.full((H, A), 9.0))
    allx = np.concatenate(seen)
    assert np.all(allx >= lo) and np.all(allx <= hi)
    assert sum(len(s) for s in seen) == res.evaluations <= 600
    assert np.all(res.best <= hi) and np.all(res.best >= lo)


def test_init_is_scored_and_kept_when_best():
    for name in O.OPTIMIZERS:
        cfg = O.OptimizerConfig(name=name, budget=200, population=20)
        res = O.make_optimizer(cfg).optimize(quad, LO, HI, np.random.default_rng(2), init=X_STAR)
        assert res.cost == 0.0 and np.array_equal(res.best, X_STAR), name


def test_shift_plan_matches_loop():
    plan = np.arange(12.0).reshape(6, 2)
    for k in range(7):
        out = O.shift_plan(plan, k)
        for t in range(6):
            want = plan[t + k] if t + k < 6 else plan[-1]
            assert np.array_equal(out[t], want)
    filled = O.shift_plan(plan, 2, fill=np.array([-1.0, -2.0]))
    assert np.array_equal(filled[-2:], [[-1, -2], [-1, -2]])
    with pytest.raises(ValueError, match="shift k"):
        O.shift_plan(plan, 7)


def test_sa_pieces_match_formulas():
    assert O.sa_temperature(2.0, 1e-2, 0, 10) == 2.0
    assert O.sa_temperature(2.0, 1e-2, 10, 10) == pytest.approx(2e-2)
    assert O.sa_temperature(2.0, 1e-2, 5, 10) == pytest.approx(2.0 * 0.1)
    c_old, c_new = np.array([1.0, 1.0, 1.0]), np.array([0.5, 2.0, 2.0])
    u = np.array([0.99, np.exp(-1.0 / 0.5) - 1e-9, np.exp(-1.0 / 0.5) + 1e-9])
    assert O.metropolis_accept(c_old, c_new, 0.5, u).tolist() == [True, True, False]


def test_abc_fitness_and_onlooker_choice_are_fitness_proportional():
    c = np.array([0.0, 1.0, 3.0, -2.0])
    want = np.array([1.0, 0.5, 0.25, 3.0])                         # 1/(1+f), 1+|f| for f < 0
    assert np.allclose(O.abc_fitness(c), want)
    picks = O.abc_onlooker_choice(c, 200_000, np.random.default_rng(3))
    freq = np.bincount(picks, minlength=4) / picks.size
    assert np.allclose(freq, want / want.sum(), atol=5e-3)


def test_abc_neighbour_uses_a_partner_and_phi_in_range():
    rng = np.random.default_rng(4)
    x = rng.uniform(-1, 1, (2, H, A))                               # two sources: the partner is the other
    v = O.abc_neighbours(x, np.array([0, 0, 1]), LO * 10, HI * 10, 1.0, rng)
    for n, i in enumerate([0, 0, 1]):
        phi = (v[n] - x[i]) / (x[i] - x[1 - i])
        assert np.all(np.abs(phi) <= 1.0 + 1e-12)
    v1 = O.abc_neighbours(x, np.array([0, 1]), LO, HI, 1e-9, rng)   # mr -> 0: exactly one coordinate moves
    assert [(np.abs(v1[n] - x[n]) > 0).sum() for n in range(2)] == [1, 1]


def test_abc_employed_phase_is_greedy_and_counts_trials():
    rng = np.random.default_rng(5)
    x = O.uniform(rng, LO, HI, 8)
    c = quad(x)
    trials = np.array([0, 1, 2, 3, 0, 0, 5, 0])
    x0, c0, t0 = x.copy(), c.copy(), trials.copy()
    O.abc_employed_phase(x, c, trials, LO, HI, quad, 0.5, rng)
    assert np.allclose(c, quad(x))
    improved = c < c0
    assert np.all(c <= c0)
    assert np.all(trials[improved] == 0) and np.all(trials[~improved] == t0[~improved] + 1)
    assert np.array_equal(x[~improved], x0[~improved])


def test_abc_onlooker_phase_only_improves_chosen_sources():
    rng = np.random.default_rng(6)
    x = O.uniform(rng, LO, HI, 6)
    c = quad(x)
    trials = np.zeros(6, np.int64)
    calls = []

    def cost(v):
        calls.append(len(v))
        return quad(v)

    c0 = c.copy()
    O.abc_onlooker_phase(x, c, trials, LO, HI, cost, 0.5, rng, n=12)
    assert calls == [12]
    assert np.all(c <= c0) and np.allclose(c, quad(x))
    assert trials.sum() + (c < c0).sum() >= 1


def test_abc_scout_phase_replaces_only_abandoned_sources():
    rng = np.random.default_rng(7)
    x = O.uniform(rng, LO, HI, 5)
    c = quad(x)
    trials = np.array([0, 11, 10, 30, 2])
    x0 = x.copy()
    n = O.abc_scout_phase(x, c, trials, LO, HI, quad, 10, rng)
    assert n == 2
    assert np.array_equal(x[[0, 2, 4]], x0[[0, 2, 4]])
    assert not np.any(np.all(x[[1, 3]] == x0[[1, 3]], axis=(1, 2)))
    assert np.all(x >= LO) and np.all(x <= HI) and np.allclose(c, quad(x))
    assert trials.tolist() == [0, 0, 10, 0, 2]


def test_bad_optimizer_inputs():
    with pytest.raises(ValueError, match="unknown optimizer 'pso'"):
        O.OptimizerConfig(name="pso")
    with pytest.raises(ValueError, match="population must be >= 1"):
        O.OptimizerConfig(population=0)
    with pytest.raises(ValueError, match="horizon must be >= 1"):
        PlannerConfig(horizon=0)
    with pytest.raises(ValueError, match="population must be >= 1"):
        PlannerConfig(population=0)
    with pytest.raises(ValueError, match=r"lower > upper .* index \(1, 0\)"):
        O.check_bounds(np.zeros((2, 1)), np.array([[1.0], [-1.0]]))


def _linear_data(rng, n):
    a_mat = np.array([[0.9, 0.1, 0.0], [-0.2, 0.95, 0.05], [0.0, 0.1, 0.8]])
    b_mat = np.array([[0.5, 0.0], [0.0, -0.3], [0.2, 0.1]])
    s = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
    a = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    return s, a, (s @ a_mat.T + a @ b_mat.T).astype(np.float32)


@pytest.mark.parametrize("k", [1, 3])
def test_dynamics_fits_linear_system(k):
    torch.set_num_threads(1)
    rng = np.random.default_rng(8)
    s, a, s2 = _linear_data(rng, 3000)
    model = DynamicsModel(state_dim=3, action_dim=2, seed=0,
                          config=DynamicsConfig(hidden=64, layers=2, ensemble=k, epochs=40, batch_size=128))
    model.train(s, a, s2)
    ts, ta, ts2 = _linear_data(rng, 500)
    err = ((model.predict(ts, ta) - ts2) ** 2).mean() / ts2.var(axis=0).mean()
    assert err < 2e-3, f"normalised one-step error {err}"
    _, spread = model.rollout(ts[0], ta[None, :4])
    assert spread.shape == (1, 4) and (np.all(spread > 0) if k > 1 else np.all(spread == 0))
    # weights round trip into a fresh model gives identical predictions
    other = DynamicsModel(state_dim=3, action_dim=2, config=model.config, seed=99)
    other.set_weights(model.get_weights(), version=7)
    assert other.version == 7 and np.array_equal(other.predict(ts, ta), model.predict(ts, ta))


def _small_model(seed=0, ensemble=1, predict_dtype="float32"):
    rng = np.random.default_rng(seed)
    s, a, s2 = _linear_data(rng, 300)
    cfg = DynamicsConfig(hidden=16, epochs=2, ensemble=ensemble, predict_dtype=predict_dtype)
    m = DynamicsModel(state_dim=3, action_dim=2, config=cfg, seed=seed)
    m.train(s, a, s2)
    return m


def test_prediction_errors_match_plain_loop():
    m = _small_model()
    rng = np.random.default_rng(9)
    eps = []
    for t_len in (7, 4):
        s = rng.uniform(-1, 1, (t_len + 1, 3)).astype(np.float32)
        eps.append((s, rng.uniform(-1, 1, (t_len, 2)).astype(np.float32)))
    out = prediction_errors(m, eps, 3)
    one, multi = [], []
    for s, a in eps:
        for t in range(len(a)):
            one.append(((m.predict(s[t:t + 1], a[t:t + 1])[0] - s[t + 1]) ** 2).mean())
            if t + 3 <= len(a):
                x = s[t:t + 1]
                for j in range(3):
                    x = m.predict(x, a[t + j:t + j + 1])
                multi.append(((x[0] - s[t + 3]) ** 2).mean())
    assert out["one_step_mse"] == pytest.approx(np.mean(one), rel=1e-5)
    assert out["h3_mse"] == pytest.approx(np.mean(multi), rel=1e-4)


@pytest.mark.parametrize("ensemble, unc", [(1, 0.0), (3, 0.7)])
def test_sequence_cost_matches_one_candidate_loop(ensemble, unc):
    m = _small_model(1, ensemble=ensemble)
    rng = np.random.default_rng(10)
    obs0 = np.array([0.2, -0.1, 0.3], np.float32)
    acts = rng.uniform(-1, 1, (10, 5, 2))
    # a termination bound that about half of these predicted trajectories cross
    lim = float(np.median(np.abs(m.rollout(obs0, acts)[0][:, 1:, 0]).max(axis=1)))
    task = PlanningTask(env_id="toy", reward=lambda o, a, o2: -(o2 ** 2).sum(axis=1) - 0.1 * (a ** 2).sum(axis=1),
                        done=lambda o, scale=1.0: np.abs(o[:, 0]) > lim / 0.8 * scale)
    cfg = PlannerConfig(horizon=5, budget=100, population=10, gamma=0.9, terminal_penalty=3.0, safety_scale=0.8,
                        uncertainty_penalty=unc)
    got = sequence_cost(m, task, obs0, acts, cfg)
    deaths = 0
    for p in range(10):
        s, total, alive = obs0[None].astype(np.float64), 0.0, True
        for t in range(5):
            s2t, spread = m.step_torch(torch.as_tensor(s, dtype=torch.float32),
                                       torch.as_tensor(acts[p, t:t + 1], dtype=torch.float32))
            s2 = s2t.numpy().astype(np.float64)
            if alive:
                total -= 0.9 ** t * task.reward(s, acts[p, t:t + 1], s2)[0]
                total += unc * float(spread.mean())
                if abs(s2[0, 0]) > lim:
                    deaths += 1
                    total += 3.0
                    alive = False
            s = s2
        assert got[p] == pytest.approx(total, rel=1e-5, abs=1e-6)
    assert 0 < deaths < 10                   # the termination branch is exercised both ways


class _RecordingPlanner:
    def __init__(self):
        self.inits, self.n = [], 0

    def plan(self, obs, init, rng):
        self.inits.append(None if init is None else init.copy())
        self.n += 1
        best = np.full((4, 1), float(self.n)) + np.arange(4)[:, None]     # distinct steps per plan
        return O.OptResult(best=best, cost=0.0, evaluations=10)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_controller_replans_every_k_with_shifted_warm_start(k):
    planner = _RecordingPlanner()
    ctl = MPCController(planner=planner, config=PlannerConfig(horizon=4, replan_every=k, budget=100, population=10))
    acts = [float(ctl.act(np.zeros(3))[0]) for _ in range(6)]
    assert planner.n == -(-6 // k)
    # action j of plan i is (i + 1) + j
    assert acts == [float(j // k + 1 + j % k) for j in range(6)]
    assert planner.inits[0] is None
    for i in range(1, planner.n):
        prev = np.full((4, 1), float(i)) + np.arange(4)[:, None]
        assert np.array_equal(planner.inits[i], O.shift_plan(prev, k))
    assert ctl.evaluations == 10 * planner.n and len(ctl.plan_ms) == planner.n


@pytest.mark.parametrize("keep_mean", [False, True])
def test_cem_keep_mean_scores_the_current_mean(keep_mean):
    cem = O.CEMConfig(keep_mean=keep_mean)
    cfg = O.OptimizerConfig(name="cem", budget=400, population=100, cem=cem)
    batches = []

    def cost(x):
        batches.append(x.copy())
        return quad(x)

    O.make_optimizer(cfg).optimize(cost, LO, HI, np.random.default_rng(0), None)
    mean = (LO + HI) / 2                                         # reference loop of the mean updates
    for k, x in enumerate(batches):
        if k:
            assert np.array_equal(x[0], mean) == keep_mean
        elite = x[np.argsort(quad(x))[:10]]
        mean = cem.alpha * mean + (1 - cem.alpha) * elite.mean(axis=0)
    assert len(batches) == 4


@pytest.mark.parametrize("h", [64, 63, 2])
@pytest.mark.parametrize("beta", [1.0, 2.0])
def test_colored_noise_has_unit_variance_and_a_power_law_spectrum(h, beta):
    x = O.colored_noise(np.random.default_rng(0), beta, 4000, h, 2)
    assert x.shape == (4000, h, 2)
    var = x.var(axis=0)                                 # per step and action dimension
    assert np.all(np.abs(var - 1) < 0.1)
    if h > 4:                                           # log power against log frequency has slope -beta
        power = (np.abs(np.fft.rfft(x, axis=1)) ** 2).mean(axis=(0, 2))
        f = np.fft.rfftfreq(h)
        assert np.polyfit(np.log(f[1:]), np.log(power[1:]), 1)[0] == pytest.approx(-beta, abs=0.15)
        lag1 = (x[:, 1:] * x[:, :-1]).mean()
        assert lag1 > 0.5 if beta == 2.0 else lag1 > 0.1     # coloured noise is smooth in time


def test_white_noise_is_the_plain_normal_stream():
    a = O.colored_noise(np.random.default_rng(3), 0.0, 5, 7, 2)
    np.testing.assert_array_equal(a, np.random.default_rng(3).standard_normal((5, 7, 2)))
    with pytest.raises(ValueError, match="planner.cem.noise_beta"):
        O.CEMConfig(noise_beta=-1.0)
