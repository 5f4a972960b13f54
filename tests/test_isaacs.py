"""ISAACS baseline: Bellman target, discount schedule, squashed Gaussian, leaderboard, and a tiny game it must
learn (the controller drives away from the failure set)."""
from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from madr.baselines import isaacs as I
from madr.baselines.isaacs_config import ISAACSConfig
from madr.baselines.leaderboard import Leaderboard, pool_scores, sample_slots, select_top
from madr.baselines.sac import cube_to_set, sample_tanh_gaussian, tanh_gaussian_log_prob
from madr.sets import Ball, Box
from madr.training import config as C
from madr.training.checkpoint import read_checkpoint
from madr.training import RunDirError, load_value, train


# ----- the discounted safety Bellman target ---------------------------------------
def test_target_at_failure_is_the_margin():
    l = jnp.array([-0.3, 0.0, -2.0])
    q = jnp.array([5.0, -1.0, 3.0])
    for gamma in (0.0, 0.9, 0.999, 1.0):
        np.testing.assert_allclose(I.safety_target(l, q, gamma), l)


def test_target_safe_transitions():
    # optimistic successor: min(l, Q') = l, so y = l for every gamma
    assert float(I.safety_target(jnp.array(0.5), jnp.array(2.0), 0.9)) == pytest.approx(0.5)
    # worse successor: y = (1 - g) l + g Q'
    assert float(I.safety_target(jnp.array(0.5), jnp.array(0.1), 0.9)) == pytest.approx(0.05 + 0.09)
    assert float(I.safety_target(jnp.array(0.5), jnp.array(-0.4), 0.99)) == pytest.approx(0.005 - 0.396)
    # discount limits: gamma = 0 ignores the future, gamma = 1 is the undiscounted min over time
    assert float(I.safety_target(jnp.array(0.5), jnp.array(0.1), 0.0)) == pytest.approx(0.5)
    assert float(I.safety_target(jnp.array(0.5), jnp.array(0.1), 1.0)) == pytest.approx(0.1)


def test_target_fixed_point_on_a_chain_approaches_min_over_time():
    """Deterministic chain s0 -> s1 -> ... -> s4 (absorbing failure). Iterating the target gives the discounted
    safety value, which tends to min_t l(s_t) as gamma -> 1 and is <= l(s0) for every gamma."""
    l = jnp.array([1.0, 0.6, 0.8, 0.3, -0.2])
    for gamma in (0.9, 0.999):
        v = jnp.zeros(5)
        for _ in range(200):
            v = I.safety_target(l, jnp.r_[v[1:], v[-1]], gamma)
        want = [-0.2]
        for li in (0.3, 0.8, 0.6, 1.0):  # backwards by hand: (1 - g) l + g min(l, next)
            want.insert(0, (1 - gamma) * li + gamma * min(li, want[0]))
        np.testing.assert_allclose(v, want, rtol=1e-5, atol=1e-6)
        assert np.all(np.asarray(v) <= np.asarray(l) + 1e-6)
    np.testing.assert_allclose(v, [-0.2] * 5, atol=6e-3)  # gamma -> 1: every state inherits the failure
    assert float(I.safety_target(jnp.array(1.0), jnp.array(1.0), 0.9)) == pytest.approx(1.0)


def test_gamma_schedule_anneals_by_tenfold_steps():
    cfg = ISAACSConfig(gamma_start=0.9, gamma_end=0.999, gamma_anneal_every=100)
    got = [I.gamma_schedule(r, cfg) for r in (0, 99, 100, 199, 200, 10_000)]
    np.testing.assert_allclose(got, [0.9, 0.9, 0.99, 0.99, 0.999, 0.999])


def test_gamma_end_must_be_below_one():
    with pytest.raises(C.ConfigError, match="isaacs.gamma_end"):
        C.config_from_dict({"method": "isaacs", "isaacs": {"gamma_end": 1.0}})
    with pytest.raises(C.ConfigError, match="isaacs.envs"):
        C.config_from_dict({"method": "isaacs", "isaacs": {"envs": 0}})


# ----- squashed Gaussian -------------------------------------------------------------
def test_tanh_gaussian_log_prob_matches_numerical_density():
    """p_Y(y) = d/dy P(tanh Z <= y) = d/dy Phi((atanh y - mu) / sigma), by central differences, per dimension."""
    mu = np.array([0.3, -1.2, 0.0])
    log_std = np.array([-0.5, 0.4, -2.0])
    ys = np.array([[0.1, -0.8, 0.02], [0.9, -0.99, -0.05], [-0.6, 0.3, 0.0]])
    h = 1e-6
    phi = np.vectorize(lambda v: 0.5 * (1.0 + math.erf(v / math.sqrt(2.0))))  # standard normal CDF
    cdf = lambda y: phi((np.arctanh(y) - mu) / np.exp(log_std))
    for y in ys:
        numeric = np.sum(np.log((cdf(y + h) - cdf(y - h)) / (2 * h)))
        z = jnp.arctanh(jnp.asarray(y, jnp.float32))
        ours = float(tanh_gaussian_log_prob(z, jnp.asarray(mu, jnp.float32), jnp.asarray(log_std, jnp.float32)))
        assert ours == pytest.approx(numeric, rel=2e-3, abs=2e-3)


def test_tanh_gaussian_samples_and_extreme_preimages():
    mu, log_std = jnp.full((20_000, 1), 0.5), jnp.full((20_000, 1), -1.0)
    y, logp = sample_tanh_gaussian(jax.random.PRNGKey(0), mu, log_std)
    assert float(jnp.max(jnp.abs(y))) < 1.0
    z = np.arctanh(np.asarray(y, np.float64))
    assert abs(z.mean() - 0.5) < 0.01 and abs(z.std() - math.exp(-1.0)) < 0.01
    # the stable Jacobian stays finite where tanh saturates in float32
    far = tanh_gaussian_log_prob(jnp.array([[25.0]]), jnp.array([[25.0]]), jnp.array([[0.0]]))
    assert np.isfinite(float(far[0]))


def test_cube_to_set_maps_onto_the_input_sets():
    box = Box([-1.0, 0.0], [3.0, 2.0])
    np.testing.assert_allclose(cube_to_set(box, jnp.array([[-1.0, 1.0], [0.0, 0.0]])), [[-1.0, 2.0], [1.0, 1.0]])
    ball = Ball([1.0, -1.0], 2.0)
    y = jax.random.uniform(jax.random.PRNGKey(0), (1000, 2), minval=-1.0, maxval=1.0)
    a = cube_to_set(ball, y)
    assert bool(jnp.all(ball.contains(a)))
    # the cube's boundary lands on the sphere, directions are kept
    edge = jnp.array([[1.0, 0.3], [-0.2, -1.0], [1.0, 1.0]])
    r = jnp.linalg.norm(cube_to_set(ball, edge) - ball.center, axis=-1)
    np.testing.assert_allclose(r, 2.0, rtol=1e-6)
    d = cube_to_set(ball, edge) - ball.center
    np.testing.assert_allclose(d / jnp.linalg.norm(d, axis=-1, keepdims=True),
                               edge / jnp.linalg.norm(edge, axis=-1, keepdims=True), rtol=1e-6)


# ----- leaderboard -------------------------------------------------------------------
def test_pool_scores_from_a_hand_matrix():
    M = np.array([[1.0, 0.5, 0.0], [0.8, 0.2, 0.0], [0.9, 0.9, 0.0]])
    c, d = pool_scores(M, [True, True, True], [True, True, False])
    np.testing.assert_allclose(c, [0.75, 0.5, 0.9])
    np.testing.assert_allclose(d[:2], [1 - 0.9, 1 - 1.6 / 3])
    assert d[2] == -np.inf


def test_select_top_prefers_score_then_age():
    scores = np.array([0.5, 0.9, -np.inf, 0.5, 0.7])
    ages = np.array([3, 1, 9, 5, -1])
    np.testing.assert_array_equal(select_top(scores, ages, 3), [1, 4, 3])
    np.testing.assert_array_equal(select_top(scores, ages, 10), [1, 4, 3, 0])


def _tree(v):
    return [(np.full((2, 3), v, np.float32), np.full((3,), v, np.float32))]


def test_leaderboard_prunes_to_the_best_k():
    b = Leaderboard(_tree(0.0), k=2)
    assert b.update(_tree(1.0), np.array([-np.inf, -np.inf, 0.4]), round_idx=10)  # empty board: joins
    assert b.update(_tree(2.0), np.array([0.4, -np.inf, 0.6]), round_idx=20)
    np.testing.assert_allclose(b.scores, [0.6, 0.4])
    assert b.params[0][0][0, 0, 0] == 2.0 and b.params[0][0][1, 0, 0] == 1.0
    # a weaker candidate is pruned; scores are re-evaluated against the new pool each time
    assert not b.update(_tree(3.0), np.array([0.7, 0.5, 0.1]), round_idx=30)
    np.testing.assert_allclose(b.scores, [0.7, 0.5])
    assert b.params[0][0][0, 0, 0] == 2.0
    # a stronger one replaces the worst
    assert b.update(_tree(4.0), np.array([0.7, 0.5, 0.8]), round_idx=40)
    assert [b.params[0][0][i, 0, 0] for i in range(2)] == [4.0, 2.0]
    np.testing.assert_array_equal(b.joined, [40, 20])
    np.testing.assert_allclose(jax.tree_util.tree_leaves(b.best())[0], 4.0)
    # state round-trip
    c = Leaderboard(_tree(0.0), k=2)
    c.restore(b.state_arrays("board.x"), "board.x")
    np.testing.assert_array_equal(c.params[0][0], b.params[0][0])
    np.testing.assert_array_equal(c.joined, b.joined)


def test_sample_slots_draws_filled_slots_or_the_current_actor():
    key = jax.random.PRNGKey(3)
    empty = sample_slots(key, 1000, np.zeros(4, bool), 0.2)
    assert bool(jnp.all(empty == 4))
    filled = np.array([True, False, True, False])
    s = np.asarray(sample_slots(key, 20_000, filled, 0.25))
    assert set(np.unique(s)) == {0, 2, 4}
    assert abs(np.mean(s == 4) - 0.25) < 0.015
    assert abs(np.mean(s == 0) - 0.375) < 0.015
    assert bool(jnp.all(sample_slots(key, 100, filled, 1.0) == 4))


# ----- a tiny game ISAACS must solve --------------------------------------------------
TINY = {"system": "integrator1d", "system_params": {"u_max": 1.0, "d_max": 0.3, "horizon": 2.0}, "method": "isaacs",
        "train": {"seed": 0, "keep_checkpoints": 3},
        "isaacs": {"rounds": 600, "envs": 16, "env_steps": 4, "updates": 8, "warmup_rounds": 10, "eval_every": 200,
                   "gamma_anneal_every": 200, "buffer_size": 20_000, "critic_width": 64, "actor_width": 64,
                   "dt": 0.1, "episode_steps": 50, "eval_states": 64, "checkpoint_every": 300, "log_every": 100}}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("isaacs") / "run"
    cfg = C.config_from_dict(TINY)
    result = train(cfg, out, progress=False)
    return out, result


def test_isaacs_learns_the_obviously_safe_action(tiny_run):
    """x' = u + d with |u| <= 1 > |d| <= 0.3, failure |x| <= 0.5: the safe control drives away from 0, the
    disturbance towards it, and the safety value of a safe state is its margin l(x) = |x| - 0.5."""
    out, _ = tiny_run
    agent = load_value(out)
    assert isinstance(agent, I.ISAACSAgent)
    xs = jnp.array([[-1.5], [-1.0], [-0.7], [0.7], [1.0], [1.5]])
    u = np.asarray(agent.policy("evader")(xs, 0.0))[:, 0]
    assert np.all(u[:3] < -0.5) and np.all(u[3:] > 0.5), u
    v = np.asarray(agent.value(xs, None))
    np.testing.assert_allclose(v, np.abs(np.asarray(xs[:, 0])) - 0.5, atol=0.1)
    assert float(agent.value(jnp.array([[0.1]]))[0]) < 0
    d = np.asarray(agent.policy("pursuer")(jnp.array([[-1.0], [1.0]]), 0.0))[:, 0]
    assert d[0] > 0 > d[1], d  # pushes towards the failure set


def test_isaacs_run_directory(tiny_run):
    out, result = tiny_run
    recs = [json.loads(l) for l in (out / "metrics.jsonl").read_text().splitlines()]
    boards = [r for r in recs if r.get("event") == "leaderboard"]
    assert [r["step"] for r in boards] == [200, 400, 600]
    assert all(np.shape(r["safe_rate_matrix"]) == (5, 5) for r in boards)
    logs = [r for r in recs if "event" not in r]
    assert [r["step"] for r in logs] == [100, 200, 300, 400, 500, 600]
    assert logs[-1]["gamma"] == pytest.approx(0.999) and logs[0]["gamma"] == pytest.approx(0.9)
    assert logs[-1]["env_steps"] == 600 * 16 * 4
    saved = read_checkpoint(result.checkpoint)
    assert saved["step"] == 600 and saved["meta"]["method"] == "isaacs"
    assert int(saved["extra"]["buffer.size"]) == 20_000  # full: the ring buffer wrapped
    assert int(saved["extra"]["buffer.ptr"]) == (600 * 16 * 4) % 20_000
    assert saved["extra"]["board.ctrl.filled"].sum() >= 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["updates"] == (600 - 10) * 8


def test_isaacs_resume_reproduces_an_uninterrupted_run(tmp_path):
    """Kill after round 20 (drop the newest checkpoint), resume: round 40 is bit-identical, replay buffer,
    environments and leaderboards included; a second run from scratch is identical too (determinism)."""
    import shutil

    data = json.loads(json.dumps(TINY))
    data["isaacs"].update(rounds=40, eval_every=15, checkpoint_every=20, gamma_anneal_every=20, warmup_rounds=5)
    cfg = C.config_from_dict(data)
    train(cfg, tmp_path / "straight", progress=False)
    shutil.copytree(tmp_path / "straight", tmp_path / "resumed")
    (tmp_path / "resumed" / "checkpoint_00000040.npz").unlink()
    with pytest.raises(RunDirError, match="already holds"):
        train(cfg, tmp_path / "resumed", progress=False)
    with pytest.raises(RunDirError, match="isaacs.rounds"):
        train(C.apply_overrides(cfg, {"isaacs.rounds": 50}), tmp_path / "resumed", resume=True, progress=False)
    train(cfg, tmp_path / "resumed", resume=True, progress=False)
    train(cfg, tmp_path / "again", progress=False)
    straight = read_checkpoint(tmp_path / "straight" / "checkpoint_00000040.npz")
    for other in ("resumed", "again"):
        ck = read_checkpoint(tmp_path / other / "checkpoint_00000040.npz")
        for x, y in zip(straight["params"] + straight["opt"], ck["params"] + ck["opt"]):
            np.testing.assert_array_equal(x, y)
        for k in straight["extra"]:
            np.testing.assert_array_equal(straight["extra"][k], ck["extra"][k])
    steps = [json.loads(l)["step"] for l in (tmp_path / "resumed" / "metrics.jsonl").read_text().splitlines()]
    assert steps == sorted(steps) and steps.count(40) == 1 + 1  # one log line, one leaderboard event at 40


# ----- command line: train, then the same players and evaluations as every method -------
def test_cli_isaacs_train_matchup_and_safety(tmp_path, capsys):
    import yaml

    from madr.cli import main

    cfg = {"system": "dubins6d", "method": "isaacs",
           "isaacs": {"rounds": 12, "envs": 8, "env_steps": 2, "updates": 2, "warmup_rounds": 2, "eval_every": 6,
                      "buffer_size": 1000, "critic_width": 16, "actor_width": 16, "eval_states": 16,
                      "checkpoint_every": 6, "log_every": 6}}
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    run = tmp_path / "run"
    assert main(["train", "dubins6d", "--method", "isaacs", "--config", str(tmp_path / "c.yaml"), "--out", str(run),
                 "--steps", "12", "--no-progress"]) == 0
    out, err = capsys.readouterr()
    assert "method=isaacs rounds=12" in err and "done: 12 steps" in out
    assert sorted(p.name for p in run.glob("checkpoint_*.npz")) == ["checkpoint_00000006.npz",
                                                                   "checkpoint_00000012.npz"]
    code = main(["matchup", "dubins6d", "--evaders", "isaacs,zero", "--pursuers", "isaacs,zero", "--runs", str(run),
                 "--initial", "far", "--n", "4", "--out", str(tmp_path / "m"), "--json", "--no-progress"])
    out, _ = capsys.readouterr()
    assert code == 0
    table = json.loads(out)["capture_rate"]
    assert set(table) == {"isaacs", "zero"} and set(table["isaacs"]) == {"isaacs", "zero"}
    assert main(["plot", "training", str(run), "--out", str(tmp_path / "t.png")]) == 0
    assert (tmp_path / "t.png").stat().st_size > 10_000
    capsys.readouterr()
    code = main(["evaluate", "safety", str(run), "--n", "64", "--dt", "0.05", "--json"])
    out, _ = capsys.readouterr()
    assert code == 0 and 0.0 <= json.loads(out)["safe_rate"] <= 1.0
    assert main(["evaluate", "safety", str(run), "--n", "8", "--disturbance", "mpc"]) == 2
    assert "needs a learned value function" in capsys.readouterr().err
    assert main(["matchup", "dubins6d", "--evaders", "isaacs", "--pursuers", "online-mpc", "--runs", str(run),
                 "--initial", "far", "--n", "2", "--out", str(tmp_path / "m2")]) == 2


def test_environment_transitions_are_the_systems_rk4_steps():
    """The replay buffer holds (x, y_u, y_d, l(x), x') with x' = RK4(x, u(y_u), d(y_d)) of the madr system, and
    environments restart after a failed state."""
    from madr.mpc import integrate
    from madr.systems import make_system

    system = make_system("dubins6d")
    ic = ISAACSConfig(envs=32, env_steps=6, buffer_size=1000, critic_width=8, actor_width=8, dt=0.05,
                        episode_steps=1000)
    nets = I.ISAACSNets(system, ic)
    learner = nets.init(jax.random.PRNGKey(0))
    opt = I._opt_init(I._optimizers(ic), learner)
    board = Leaderboard(learner["dstb"], 2)
    pool, _ = board.pool(learner["dstb"])
    env = I.reset_envs(system, jax.random.PRNGKey(1), ic.envs, board.filled, 0.5)
    buf = I.empty_buffer(system, ic.buffer_size)
    round_fn = I.make_round(nets, ic)
    for explore in (True, False):
        _, _, buf, env, _ = round_fn(learner, opt, buf, env, jax.tree_util.tree_map(jnp.asarray, pool),
                                     jnp.asarray(board.filled), jax.random.PRNGKey(2), jnp.float32(0.9),
                                     explore=explore, update=False)
    n = int(buf["size"])
    assert n == 2 * 6 * 32
    x, yu, yd, l, x2 = (np.asarray(buf[k][:n]) for k in ("x", "yu", "yd", "l", "x2"))
    u = cube_to_set(system.control_set, jnp.asarray(yu))
    d = cube_to_set(system.disturbance_set, jnp.asarray(yd))
    want = jax.vmap(lambda a, b, c: integrate(system, a, b, c, 0.05))(jnp.asarray(x), u, d)
    np.testing.assert_allclose(x2, want, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(l, system.batch_boundary(jnp.asarray(x)), rtol=1e-6, atol=1e-6)
    assert np.all(np.abs(np.asarray(u)) <= 1.9 + 1e-6)
    # environment k's next stored state continues its trajectory unless it failed (then it restarts)
    E = 32
    assert (l[:-E] <= 0).sum() > 10  # the sampling box reaches past the arena walls: many starts fail
    for s in range(n // E - 1):
        cont = l[s * E:(s + 1) * E] > 0
        np.testing.assert_array_equal(x[(s + 1) * E:(s + 2) * E][cont], x2[s * E:(s + 1) * E][cont])
        assert not np.any(np.all(x[(s + 1) * E:(s + 2) * E][~cont] == x2[s * E:(s + 1) * E][~cont], axis=1))


def test_export_of_an_isaacs_run_names_what_is_undefined(tiny_run, tmp_path, capsys):
    from madr.cli import main

    out, _ = tiny_run
    assert main(["export", str(out), "--out", str(tmp_path / "exp")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no value function V(x, tau)" in err and "critic is Q(x, u, d)" in err
    assert "u*, d*" in err and not (tmp_path / "exp").exists()


def test_exploitability_of_the_isaacs_actors(tiny_run, tmp_path, capsys):
    """ISAACS's frozen actors (no value gradient) are searched against like a value's players; the prediction
    is the critic's safety value."""
    from madr.cli import main

    out, _ = tiny_run
    assert main(["evaluate", "exploitability", str(out), "--n", "8", "--mpc-samples", "8", "--mpc-iterations", "2",
                 "--dt", "0.1", "--side", "control", "--out", str(tmp_path / "ex"), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["method"] == "isaacs" and "actors" in rec["players"]
    (r,) = rec["results"]
    assert r["side"] == "control" and r["n"] == 8 and math.isfinite(r["mean_gap"])
