"""Sampling-based MPC labels against closed-form values; the dataset schedule; MPC-guided training."""
import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from madr.mpc import MPC, generate_dataset, integrate
from madr.systems import Integrator1D, make_system
from madr.training.checkpoint import list_checkpoints, read_checkpoint
from madr.training.config import MPCConfig, TrainConfig, config_from_dict
from madr.training.supervision import dataset_schedule
from madr.training import load_value, train
from madr.training.trainer import build_model

SYS = Integrator1D()  # u in [-0.5, 0.5], d in [-1, 1], failure |x| <= 0.5
AVOID = lambda params, x, tau: jnp.maximum(jnp.abs(x[0]) - 0.5 * tau, 0.0) - SYS.radius
X0 = jnp.array([[1.5], [-1.2], [0.9], [-1.9], [1.1]])
T0 = jnp.array([1.0, 0.5, 0.25, 0.75, 1.0])
TRUE = np.asarray(jax.vmap(lambda x, t: AVOID(None, x, t))(X0, T0))


def _mpc(perspective, **kw):
    args = dict(samples=64, iterations=8, horizon_steps=20, dt=0.05)
    args.update(kw)
    return MPC(SYS, AVOID, perspective=perspective, **args)


# Tolerances: with the exact cost to go a 5-step search is exact; over 10 steps (0.5 s, the whole remaining
# horizon for some starts) a random search rarely samples the 10-step bang-bang sequence, more so for the
# disturbance, whose optimum lies on its bound where a clipped Gaussian around 0 has little mass.
@pytest.mark.parametrize("horizon_steps,tol_u,tol_d", [(5, 0.005, 0.005), (10, 0.03, 0.2)])
def test_labels_match_the_true_value_from_both_perspectives(horizon_steps, tol_u, tol_d):
    for perspective, tol in (("control", tol_u), ("disturbance", tol_d)):
        mpc = _mpc(perspective, horizon_steps=horizon_steps)
        _, J = mpc.solve(None, jax.random.PRNGKey(0), X0, T0, 1.0)
        err = np.asarray(J) - TRUE
        assert np.abs(err).max() < tol, (perspective, err)
        # Against the optimal opponent the control's J cannot beat V, nor the disturbance's J go below it.
        if perspective == "control":
            assert np.all(err <= 1e-4)
        else:
            assert np.all(err >= -1e-4)


def test_a_policy_warm_start_makes_the_long_search_exact_and_never_loses_to_the_policy():
    # The 10-step disturbance search from the centre misses V by up to 0.2 (above); started from the exact
    # value's own gradient policy (bang-bang on the bound) both perspectives are exact, and elitism keeps
    # every label at least as good for the searcher as the policy's own closed loop.
    for perspective in ("control", "disturbance"):
        mpc = _mpc(perspective, horizon_steps=10, warm_start="policy")
        init = jax.vmap(lambda x, t: mpc.policy_sequence(None, x, t, 1.0))(X0, T0)
        policy_J = np.asarray(jax.vmap(lambda x, t, s: mpc.rollout(None, x, t, s, 1.0))(X0, T0, init))
        lab = mpc.labels(None, jax.random.PRNGKey(0), X0, T0, 1.0)
        J = np.asarray(lab.values).reshape(len(X0), -1)[:, 0]
        assert np.abs(J - TRUE).max() < 0.005, (perspective, J - TRUE)
        assert np.all(J >= policy_J) if perspective == "control" else np.all(J <= policy_J)
        # The policy pair's closed loop against the exact value is itself optimal here.
        assert np.abs(policy_J - TRUE).max() < 0.005, (perspective, policy_J - TRUE)
    with pytest.raises(ValueError, match="warm_start must be one of centre, policy"):
        _mpc("control", warm_start="best")


def test_labels_are_values_some_rollout_achieved():
    mpc = _mpc("control", horizon_steps=8)
    seqs, J = mpc.solve(None, jax.random.PRNGKey(1), X0, T0, 1.0)
    again = jax.vmap(lambda x, t, s: mpc.rollout(None, x, t, s, 1.0))(X0, T0, seqs)
    np.testing.assert_array_equal(np.asarray(again), np.asarray(J))
    lab = mpc.labels(None, jax.random.PRNGKey(1), X0, T0, 1.0)
    per = mpc.horizon_steps + 1
    v = np.asarray(lab.values).reshape(-1, per)
    np.testing.assert_array_equal(v[:, 0], np.asarray(J))  # the start state's label is the best J
    valid = np.asarray(lab.valid).reshape(-1, per)
    taus = np.asarray(lab.taus).reshape(-1, per)
    assert np.all(taus[valid] >= -1e-6)
    # Suffix labels: each state's label, re-simulated from that state with the rest of the sequence, is achieved.
    xs = np.asarray(lab.xs).reshape(-1, per, 1)
    for i in range(len(X0)):
        for h in np.flatnonzero(valid[i])[1:]:
            rest = jnp.concatenate([seqs[i, h:], jnp.zeros((h, 1))])
            sub = MPC(SYS, AVOID, perspective="control", samples=2, iterations=1, horizon_steps=mpc.horizon_steps,
                      dt=mpc.dt)
            # Same remaining steps before the cut, then the same cost to go at the same state.
            j = sub.rollout(None, jnp.asarray(xs[i, h]), jnp.asarray(taus[i, h]), rest, 1.0)
            if taus[i, h] <= (mpc.horizon_steps - h) * mpc.dt + 1e-6:
                assert float(j) == pytest.approx(float(v[i, h]), abs=1e-5)


def test_a_rollout_as_long_as_the_game_reads_the_value_only_through_the_opponent():
    """With H dt >= tau0 the label is min l along the rollout, so V + c (same gradient, same opponent)
    gives the same labels bit for bit; a shorter rollout adds V as cost to go, and its labels move."""
    shifted = lambda params, x, tau: AVOID(params, x, tau) + 0.3
    for H in (20, 10):  # 1 s covers every start's tau0; 0.5 s cuts the starts with tau0 > 0.5
        base = MPC(SYS, AVOID, perspective="control", samples=32, iterations=4, horizon_steps=H, dt=0.05)
        moved = MPC(SYS, shifted, perspective="control", samples=32, iterations=4, horizon_steps=H, dt=0.05)
        j0 = np.asarray(base.solve(None, jax.random.PRNGKey(3), X0, T0, 1.0)[1])
        j1 = np.asarray(moved.solve(None, jax.random.PRNGKey(3), X0, T0, 1.0)[1])
        reaches_end = np.asarray(T0) <= H * 0.05 + 1e-6
        np.testing.assert_array_equal(j0[reaches_end], j1[reaches_end])
        if H == 10:
            assert not reaches_end.all() and np.any(j1[~reaches_end] > j0[~reaches_end] + 0.1)


def test_rollouts_stop_at_the_end_of_the_game_and_equal_the_full_scan():
    """The rollout and the policy warm start compute only the steps a start's time-to-go leaves in the game
    (``held_scan``; under ``vmap`` the rows' largest); the full H-step scan they replace, written out here, gives
    the same states and inputs up to float rounding (XLA compiles the loop's arithmetic a little differently:
    here at most a few float32 ulps), and every step past the game's end is the last state held exactly: a 3D
    reach-avoid car, a random network, opponent at the remaining time-to-go, starts with 0 to all 40 steps left
    in one batch."""
    cfg = config_from_dict({"system": "dubins_goal3d", "objective": "reach_avoid", "model": {"width": 32, "depth": 2}})
    system, model = build_model(cfg)
    params = model.init(jax.random.PRNGKey(0))
    mpc = MPC(system, model.value, perspective="disturbance", objective="reach_avoid", samples=4, iterations=2,
              horizon_steps=40, dt=0.1, opponent_time="remaining", warm_start="policy")
    H, dt = mpc.horizon_steps, mpc.dt
    x0 = system.sample_states(jax.random.PRNGKey(1), 6)
    tau0 = jnp.array([0.0, 0.1, 0.7, 2.3, 3.9, 4.0])  # 0, 1, 7, 23, 39 and 40 steps
    tau_opp = jnp.float32(4.0)

    def full_states(x, t, seq):
        n = jnp.round(t / dt).astype(jnp.int32)
        body = lambda c, inp: (lambda xn: (xn, xn))(mpc._step(params, c, inp[1], inp[0], t, tau_opp, n))
        return jax.lax.scan(body, x, (jnp.arange(H), seq))[1]

    def full_policy(x, t):
        n = jnp.round(t / dt).astype(jnp.int32)

        def body(c, h):
            p = jax.grad(mpc.value, argnums=1)(params, c, jnp.maximum(t - h * dt, 0.0))
            own = system.disturbance_set.clip(system.optimal_disturbance(c, p))
            return mpc._step(params, c, own, h, t, tau_opp, n), own
        return jax.lax.scan(body, x, jnp.arange(H))[1]

    # Each row its own number of steps (the default), or the batch's largest for all (as ``labels`` does).
    policy = jax.jit(jax.vmap(lambda x, t: mpc.policy_sequence(params, x, t, tau_opp)))(x0, tau0)
    together = jax.jit(jax.vmap(lambda x, t: mpc.policy_sequence(params, x, t, tau_opp, 40)))(x0[:5], tau0[:5])
    np.testing.assert_allclose(np.asarray(policy), np.asarray(jax.jit(jax.vmap(full_policy))(x0, tau0)), rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(together), np.asarray(policy[:5]), rtol=0, atol=1e-6)
    seqs = policy + 0.3 * jax.random.normal(jax.random.PRNGKey(2), policy.shape)
    record = jax.jit(jax.vmap(lambda x, t, s: mpc.rollout(params, x, t, s, tau_opp, record=True)))
    J, lab = record(x0, tau0, seqs)
    full = np.asarray(jax.jit(jax.vmap(full_states))(x0, tau0, seqs))
    np.testing.assert_allclose(np.asarray(lab.xs[:, 1:]), full, rtol=0, atol=1e-5)
    J_t, lab_t = jax.jit(jax.vmap(lambda x, t, s: mpc.rollout(params, x, t, s, tau_opp, True, 39)))(x0[:5], tau0[:5], seqs[:5])
    np.testing.assert_allclose(np.asarray(lab_t.xs), np.asarray(lab.xs[:5]), rtol=0, atol=1e-5)
    np.testing.assert_allclose(np.asarray(J_t), np.asarray(J[:5]), rtol=0, atol=1e-5)
    for i, t in enumerate(np.asarray(tau0)):  # past the end: the held state, exactly
        n = int(round(t / dt))
        np.testing.assert_array_equal(np.asarray(lab.xs[i, n:]), np.broadcast_to(np.asarray(lab.xs[i, n]), lab.xs[i, n:].shape))
        assert np.abs(np.asarray(policy[i, n + 1:]) - np.asarray(policy[i, min(n + 1, H - 1)])).max(initial=0) == 0
    np.testing.assert_array_equal(np.asarray(lab.xs[:, 0]), np.asarray(x0))
    # One row alone (no vmap: its own number of steps) gives the batch's row.
    J3, lab3 = jax.jit(lambda x, t, s: mpc.rollout(params, x, t, s, tau_opp, record=True))(x0[3], tau0[3], seqs[3])
    assert float(J3) == float(J[3])
    np.testing.assert_array_equal(np.asarray(lab3.xs), np.asarray(lab.xs[3]))
    # More steps than the horizon count as the horizon (the 40-step start), none as none.
    J_over, lab_over = jax.jit(lambda x, t, s: mpc.rollout(params, x, t, s, tau_opp, True, 50))(x0[5], tau0[5], seqs[5])
    np.testing.assert_array_equal(np.asarray(lab_over.xs), np.asarray(lab.xs[5]))
    # A start with no step left is its own state throughout.
    np.testing.assert_array_equal(np.asarray(lab.xs[0]), np.broadcast_to(np.asarray(x0[0]), lab.xs[0].shape))


def test_mppi_and_sbmpc_agree_on_a_trivial_problem():
    a = _mpc("control", mode="sbmpc", horizon_steps=5).solve(None, jax.random.PRNGKey(2), X0, T0, 1.0)[1]
    b = _mpc("control", mode="mppi", temperature=0.005, horizon_steps=5).solve(None, jax.random.PRNGKey(2), X0, T0, 1.0)[1]
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=0.03)


def test_follow_objective_labels():
    s = Integrator1D(u_max=1.0, d_max=0.5)  # control stronger: V_follow = |x| - r + 0.5 tau
    follow = lambda params, x, tau: jnp.abs(x[0]) - s.radius + 0.5 * tau
    mpc = MPC(s, follow, perspective="control", objective="follow", samples=64, iterations=8, horizon_steps=5, dt=0.05)
    _, J = mpc.solve(None, jax.random.PRNGKey(3), X0, T0, 1.0)
    expected = np.abs(np.asarray(X0[:, 0])) - s.radius + 0.5 * np.asarray(T0)
    np.testing.assert_allclose(np.asarray(J), expected, atol=0.03)


def test_rk4_step_is_exact_for_constant_inputs_and_projects_angles():
    d6 = make_system("dubins6d")
    x = jnp.array([0.0, 0.0, 3.1, 1.0, 1.0, -3.1])
    nxt = integrate(d6, x, jnp.array([1.0]), jnp.array([-1.0]), 0.1)
    assert -np.pi <= float(nxt[2]) < np.pi and -np.pi <= float(nxt[5]) < np.pi
    y = integrate(SYS, jnp.array([0.2]), jnp.array([0.5]), jnp.array([-1.0]), 0.1, "euler")
    assert float(y[0]) == pytest.approx(0.15)


def test_dataset_generation_respects_time_lattice_and_padding():
    mpc = _mpc("control", horizon_steps=4, samples=8, iterations=2)
    d = generate_dataset(mpc, None, jax.random.PRNGKey(4), n_starts=7, tau_max=0.6, tau_opp=0.6, chunk=3)
    steps = d["taus"] / mpc.dt
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-4)
    assert d["taus"].max() <= 0.6 + 1e-6 and d["taus"].min() >= -1e-6
    assert 7 <= d["values"].size <= 7 * 5
    assert d["xs"].shape == (d["values"].size, 1)


def test_a_dataset_does_not_depend_on_its_chunks_and_keeps_the_starts_order():
    """Each start's noise is keyed by its index and the starts are labelled sorted by time-to-go, so chunks of
    7, 3 or 2 starts (padded differently) give the same labels, start by start in the starts' order; a start's
    first label is its own state."""
    mpc = _mpc("control", horizon_steps=6, samples=8, iterations=3)
    key = jax.random.PRNGKey(5)
    runs = [generate_dataset(mpc, None, key, n_starts=7, tau_max=0.6, tau_opp=0.6, chunk=c) for c in (7, 3, 2)]
    for d in runs[1:]:
        for name in ("xs", "taus", "values"):
            np.testing.assert_allclose(d[name], runs[0][name], rtol=0, atol=1e-6)
    starts = (np.asarray(X0), np.asarray([0.3, 0.0, 0.15, 0.6, 0.45]))
    one = MPC(SYS, AVOID, perspective="control", samples=8, iterations=3, horizon_steps=6, dt=0.05,
              trajectory_labels=False)
    d = generate_dataset(one, None, key, n_starts=5, tau_max=0.6, tau_opp=0.6, chunk=2, starts=starts)
    np.testing.assert_array_equal(d["xs"], starts[0])
    np.testing.assert_allclose(d["taus"], starts[1], atol=1e-7)


def test_dataset_schedule():
    t = TrainConfig(steps=1200, curriculum_steps=1000)
    sched = dataset_schedule(t, MPCConfig(start_step=100, refresh_tau=0.2), horizon=1.0)
    assert sched[0] == (100, pytest.approx(0.1))
    assert [k for k, _ in sched] == [100, 300, 500, 700, 900]
    assert all(b[1] - a[1] == pytest.approx(0.2) for a, b in zip(sched, sched[1:]))
    fine = dataset_schedule(t, MPCConfig(start_step=100, refresh_tau=0.2, finetune_refresh_every=100), horizon=1.0)
    assert [k for k, _ in fine][-3:] == [1000, 1100] or [k for k, _ in fine][-2:] == [1000, 1100]
    assert all(tau == 1.0 for k, tau in fine if k >= 1000)
    assert dataset_schedule(t, MPCConfig(start_step=5000), horizon=1.0) == []


def _tiny_madr(method="madr", **mpc):
    m = {"samples": 8, "iterations": 2, "horizon_steps": 4, "dt": 0.05, "dataset_size": 32, "chunk": 16,
         "start_step": 5, "refresh_tau": 0.4, "batch_size": 64}
    m.update(mpc)
    return config_from_dict({"system": "dubins6d", "method": method, "model": {"width": 16, "depth": 1},
                             "train": {"steps": 24, "batch_size": 128, "lr": 1e-3, "curriculum_steps": 16,
                                       "checkpoint_every": 8, "log_every": 4, "keep_checkpoints": 5},
                             "mpc": m})


def test_madr_training_resumes_bit_for_bit_and_logs_datasets(tmp_path):
    cfg = _tiny_madr(balance="gradnorm")
    train(cfg, tmp_path / "full", progress=False)
    lines = [json.loads(l) for l in (tmp_path / "full" / "metrics.jsonl").read_text().splitlines()]
    events = [l for l in lines if l.get("event") == "dataset"]
    assert [e["step"] for e in events] == [k for k, _ in dataset_schedule(cfg.train, cfg.mpc, 3.0)]
    assert set(events[0]["labels"]) == {"control", "disturbance"}
    assert all("mpc_loss" in l for l in lines if "event" not in l and l["step"] > 5)
    ck = read_checkpoint(list_checkpoints(tmp_path / "full")[-1][1])
    assert {"control.xs", "disturbance.values"} <= set(ck["extra"])
    shutil.copytree(tmp_path / "full", tmp_path / "killed")
    for step, path in list_checkpoints(tmp_path / "killed"):
        if step > 8:
            path.unlink()
    train(cfg, tmp_path / "killed", resume=True, progress=False)
    a, b = load_value(tmp_path / "full"), load_value(tmp_path / "killed")
    for x, y in zip(jax.tree_util.tree_leaves(a.params), jax.tree_util.tree_leaves(b.params)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    resumed_events = [json.loads(l)["step"] for l in (tmp_path / "killed" / "metrics.jsonl").read_text().splitlines()
                      if "event" in l]
    assert resumed_events == [e["step"] for e in events]


def test_vanilla_ignores_the_mpc_section(tmp_path):
    train(_tiny_madr("vanilla"), tmp_path / "v", progress=False)
    lines = (tmp_path / "v" / "metrics.jsonl").read_text()
    assert "dataset" not in lines and "mpc_loss" not in lines
    assert read_checkpoint(list_checkpoints(tmp_path / "v")[-1][1])["extra"] == {}


def test_mpc_method_uses_the_control_perspective_only(tmp_path):
    train(_tiny_madr("mpc"), tmp_path / "m", progress=False)
    ck = read_checkpoint(list_checkpoints(tmp_path / "m")[-1][1])
    assert any(k.startswith("control.") for k in ck["extra"])
    assert not any(k.startswith("disturbance.") for k in ck["extra"])


def test_an_mpc_schedule_left_out_is_sized_from_the_run_and_labelling_shows_progress(tmp_path, capsys):
    """A config with no mpc: section (the tutorial's) gets the presets' proportions, not the paper's 20,000
    starts at step 1,000: a 60-step madr run labels 16 starts per perspective from step 5 and finishes in
    seconds; the progress bar names the labels as they come; --steps re-sizes them; a field set by hand and
    the presets' own numbers are kept."""
    import time

    import yaml

    from madr.cli import main
    from madr.training.config import load_preset, run_config

    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump({"model": {"width": 16, "depth": 2, "omega0": 10.0},
                                   "train": {"steps": 60, "batch_size": 128, "curriculum_steps": 40,
                                             "checkpoint_every": 60, "log_every": 20}}))
    t0 = time.perf_counter()
    assert main(["train", "integrator1d", "--method", "madr", "--config", str(cfg), "--out", str(tmp_path / "r")]) == 0
    wall = time.perf_counter() - t0
    err = capsys.readouterr().err
    saved = yaml.safe_load((tmp_path / "r" / "config.yaml").read_text())["mpc"]
    assert (saved["start_step"], saved["dataset_size"], saved["auto"]) == (5, 16, ["start_step", "dataset_size"])
    events = [json.loads(l) for l in (tmp_path / "r" / "metrics.jsonl").read_text().splitlines() if '"event"' in l]
    assert events and events[0]["step"] == 5 and all(e["labels"]["control"] > 0 for e in events)
    assert "MPC control labels 16/16" in err and "MPC disturbance labels 16/16" in err
    assert wall < 90, wall
    longer = run_config("integrator1d", "madr", config_file=cfg, steps=600)
    assert (longer.mpc.start_step, longer.mpc.dataset_size, longer.train.curriculum_steps) == (50, 40, 400)
    hand = run_config("integrator1d", "madr", config_file=cfg, steps=600, overrides={"mpc.dataset_size": 7})
    assert (hand.mpc.start_step, hand.mpc.dataset_size, hand.mpc.auto) == (50, 7, ["start_step"])
    quick = load_preset("dubins6d", "quick")
    assert (quick.mpc.start_step, quick.mpc.dataset_size, quick.mpc.auto) == (500, 400, [])
