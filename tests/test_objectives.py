"""Reach and reach-avoid objectives: conventions on a closed-form 1D game, the grid, MPC labels, closed loops,
a learned value against the grid, and bad input."""
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from madr.cli import OBJECTIVE_NAMES, main
from madr.grid import solve_grid
from madr.mpc import MPC
from madr.objectives import OBJECTIVES, check_objective_for_system, get_objective
from madr.pde import hji_residual
from madr.policies import gradient_policy
from madr.systems import Integrator1D, ReachIntegrator1D, fingerprint, game_difference, make_system
from madr.value import ValueModel

SYS = ReachIntegrator1D()  # u_max 1, d_max 0.5, target |x| <= 0.25, wall at x = 1.5, T = 1 s


def _states(n=600, seed=0):
    rng = np.random.default_rng(seed)
    return (jnp.asarray(rng.uniform(-2, 2, (n, 1)), jnp.float32), jnp.asarray(rng.uniform(0, 1, n), jnp.float32))


def _residual(objective, fn, xs, taus):
    v = jax.vmap(fn)(xs, taus)
    dvdtau = jax.vmap(jax.grad(fn, argnums=1))(xs, taus)
    dvdx = jax.vmap(jax.grad(fn, argnums=0))(xs, taus)
    return np.asarray(hji_residual(SYS, objective, xs, v, dvdtau, dvdx))


@pytest.mark.parametrize("objective", ["reach", "reach_avoid"])
def test_closed_form_solves_the_variational_inequality_and_a_perturbed_one_does_not(objective):
    xs, taus = _states()
    exact = lambda x, t: SYS.exact_value(x, t, objective)
    # Away from the kinks (|x| = rate tau, x = 0, and where the two terms of reach-avoid cross) V is smooth.
    x, t = np.asarray(xs[:, 0]), np.asarray(taus)
    smooth = (np.abs(np.abs(x) - 0.5 * t) > 1e-3) & (np.abs(x) > 1e-3)
    assert np.abs(_residual(objective, exact, xs, taus)[smooth]).max() < 1e-5
    for size in (0.05, 0.2):
        bent = lambda x, t, size=size: exact(x, t) + size * t * jnp.sin(3.0 * x[0])
        assert np.abs(_residual(objective, bent, xs, taus)).mean() > 0.2 * size
    # Sign conventions by hand: a state in the target wins at once (V(x, 0) = h > 0), one past the wall loses.
    assert float(exact(jnp.array([0.1]), 0.0)) == pytest.approx(0.15)
    assert float(exact(jnp.array([1.0]), 0.0)) < 0  # outside the target, no time left
    assert float(exact(jnp.array([0.6]), 1.0)) == pytest.approx(0.15)  # 0.5 m/s net for 1 s: at 0.1 m
    assert float(exact(jnp.array([1.0]), 1.0)) == pytest.approx(-0.25)  # reaches 0.5 m only
    if objective == "reach_avoid":
        assert float(exact(jnp.array([1.6]), 1.0)) < 0  # starts inside the failure set (x >= 1.5)


def test_trajectory_payoff_equals_the_definitions_by_brute_force():
    rng = np.random.default_rng(3)
    for _ in range(20):
        ls, hs, later = rng.normal(size=7), rng.normal(size=7), float(rng.normal())
        running = np.minimum.accumulate(ls)
        brute = {"avoid": min(ls.min(), later), "follow": max(ls.max(), later), "reach": max(hs.max(), later),
                 "reach_avoid": max(np.max(np.minimum(hs, running)), min(running[-1], later))}
        for name, want in brute.items():
            obj = get_objective(name)
            got = obj.trajectory_payoff(jnp.asarray(ls), jnp.asarray(hs), jnp.asarray(later))
            assert float(got[0]) == pytest.approx(want, abs=1e-6), name
            no_later = obj.trajectory_payoff(jnp.asarray(ls), jnp.asarray(hs))[0]
            ends = {"avoid": ls.min(), "follow": ls.max(), "reach": hs.max(),
                    "reach_avoid": np.max(np.minimum(hs, running))}[name]
            assert float(no_later) == pytest.approx(ends, abs=1e-6), name
    assert OBJECTIVES == OBJECTIVE_NAMES  # the CLI's choices (kept import-light) are the objectives


@pytest.mark.parametrize("objective", ["reach", "reach_avoid"])
def test_grid_matches_the_closed_form(objective):
    sol = solve_grid(SYS, 201, np.linspace(0.0, 1.0, 5), objective=objective, progress=False)
    xs = jnp.asarray(sol.axes[0][:, None])
    np.testing.assert_allclose(sol.values[0], np.asarray(SYS.exact_value(xs, 0.0, objective)), atol=1e-6)
    err = np.abs(sol.values[-1] - np.asarray(SYS.exact_value(xs, 1.0, objective)))
    assert err.max() < 0.03 and err.mean() < 0.01  # numerical diffusion at the kinks, dx = 0.02


def test_a_grid_on_a_wider_domain_knows_the_game_beyond_the_box(tmp_path):
    """``madr grid --bounds x=-3:3``: the grid spans the given range (the box is [-2, 2]) at the requested points,
    and its value matches the closed form there too, beyond the box where a grid on the box has no states."""
    from madr.grid import GridSolution

    out = tmp_path / "wide.npz"
    assert main(["grid", "reach_integrator1d", "--objective", "reach_avoid", "--grid", "301", "--bounds", "x=-3:3",
                 "--times", "3", "--out", str(out), "--no-progress"]) == 0
    sol = GridSolution.load(out)
    x = sol.axes[0]
    assert len(x) == 301 and x[0] == pytest.approx(-3.0) and x[-1] == pytest.approx(3.0)
    assert sol.settings["domain_lo"] == [-3.0] and sol.settings["domain_hi"] == [3.0]
    err = np.abs(sol.values[-1] - np.asarray(SYS.exact_value(jnp.asarray(x[:, None]), 1.0, "reach_avoid")))
    beyond = np.abs(x) > 2.0
    assert beyond.sum() > 90 and err.max() < 0.03 and err.mean() < 0.01 and err[beyond].max() < 0.03


def test_value_model_boundary_condition_is_the_objectives_terminal_value():
    model = ValueModel.build(SYS, width=16, depth=1, objective="reach_avoid", boundary_feature=True)
    params = model.init(jax.random.PRNGKey(0))
    xs, _ = _states(50)
    v0 = np.asarray(model.batch_value(params, xs, jnp.zeros(50)))
    l, h = SYS.wall - np.asarray(xs[:, 0]), SYS.radius - np.abs(np.asarray(xs[:, 0]))
    np.testing.assert_allclose(v0, np.minimum(l, h), atol=1e-6)
    with pytest.raises(ValueError, match="needs a target"):
        ValueModel.build(Integrator1D(), width=8, depth=1, objective="reach")


@pytest.mark.parametrize("objective", ["avoid", "reach", "reach_avoid"])
def test_projected_value_keeps_the_bounds_and_is_nowhere_further_from_the_closed_form(objective):
    """model.project: V = backward(l, h, V_raw) lies in the objective's bounds (avoid V <= l, reach V >= h,
    reach-avoid min(h, l) <= V <= l), equals V_raw where V_raw already does, keeps V(x, 0) exact, and, since the
    exact value is in those bounds, is at every state at most as far from it as the raw network."""
    xs, taus = _states(800, seed=4)
    raw_model = ValueModel.build(SYS, width=32, depth=2, omega0=10.0, bc_scale=3.0, objective=objective)
    proj_model = ValueModel.build(SYS, width=32, depth=2, omega0=10.0, bc_scale=3.0, objective=objective,
                                  project=True)
    params = raw_model.init(jax.random.PRNGKey(7))
    nn = jax.vmap(lambda x, t: raw_model.network.apply(params, raw_model.network_input(x, t)))(xs, taus)
    (w, b) = params[-1]
    params = params[:-1] + [(w, b - nn.mean())]  # centre the network's output: it breaks the bounds half the time
    raw = np.asarray(raw_model.batch_value(params, xs, taus))
    proj = np.asarray(proj_model.batch_value(params, xs, taus))
    x = np.asarray(xs[:, 0])
    l, h = SYS.wall - x, SYS.radius - np.abs(x)
    lo, hi = {"avoid": (-np.inf, l), "reach": (h, np.inf), "reach_avoid": (np.minimum(h, l), l)}[objective]
    assert np.all(proj >= lo - 1e-6) and np.all(proj <= hi + 1e-6)
    inside = (raw >= lo) & (raw <= hi)
    assert 0.05 < inside.mean() < 0.95  # this random network breaks the bounds somewhere, keeps them elsewhere
    np.testing.assert_array_equal(proj[inside], raw[inside])
    exact = np.asarray(SYS.exact_value(xs, taus, objective))
    assert np.all(np.abs(proj - exact) <= np.abs(raw - exact) + 1e-6)
    assert np.abs(proj - exact).mean() < np.abs(raw - exact).mean()
    v0 = np.asarray(proj_model.batch_value(params, xs, jnp.zeros_like(taus)))
    np.testing.assert_allclose(v0, np.asarray(SYS.exact_value(xs, 0.0, objective)), atol=1e-6)
    # Off (the default), the output is the raw network's, bit for bit, as before the option existed.
    nn = jax.vmap(lambda x, t: raw_model.network.apply(params, raw_model.network_input(x, t)))(xs, taus)
    np.testing.assert_array_equal(raw, np.asarray(jax.vmap(raw_model.terminal)(xs) + 3.0 * taus * nn))


def test_model_project_is_a_config_field_that_reaches_the_model_and_refuses_anything_else():
    from madr.training.config import ConfigError, config_from_dict
    from madr.training.trainer import build_model

    base = {"system": "reach_integrator1d", "objective": "reach_avoid", "method": "vanilla",
            "model": {"width": 8, "depth": 1}}
    assert build_model(config_from_dict(base))[1].project is False
    assert build_model(config_from_dict({**base, "model": {"width": 8, "depth": 1, "project": True}}))[1].project
    read = build_model(config_from_dict({**base, "model": {"width": 8, "depth": 1, "project": "read"}}))[1]
    assert read.project == "read" and read.fitted.project is False
    for bad in ("yes", 1, 0.0):
        with pytest.raises(ConfigError, match=rf"^config error: model\.project must be true, false or read, "
                                              rf"got {bad!r}$"):
            config_from_dict({**base, "model": {"width": 8, "depth": 1, "project": bad}})
    with pytest.raises(ValueError, match="project must be true, false or read"):
        ValueModel.build(SYS, width=8, depth=1, objective="reach_avoid", project="clip")


def test_a_value_read_projected_has_the_projected_value_and_the_raw_networks_derivatives():
    """model.project: read: V is the projected value bit for bit; grad_x V and dV/dtau (what u*, d*, the filters
    and the residual read) are the raw network's bit for bit, also where the clip is active and a projected
    value's gradient would be a margin's; the model it is fitted as is the raw one."""
    xs, taus = _states(800, seed=5)
    build = lambda project: ValueModel.build(SYS, width=32, depth=2, omega0=10.0, bc_scale=3.0,
                                             objective="reach_avoid", project=project)
    raw_model, proj_model, read_model = build(False), build(True), build("read")
    params = raw_model.init(jax.random.PRNGKey(7))
    nn = jax.vmap(lambda x, t: raw_model.network.apply(params, raw_model.network_input(x, t)))(xs, taus)
    (w, b) = params[-1]
    params = params[:-1] + [(w, b - nn.mean())]  # centred: the clip is active on part of the states
    raw, proj, read = (tuple(np.asarray(a) for a in m.value_and_grads(params, xs, taus))
                       for m in (raw_model, proj_model, read_model))
    np.testing.assert_array_equal(read[0], proj[0])
    np.testing.assert_array_equal(read[1], raw[1])
    np.testing.assert_array_equal(read[2], raw[2])
    clipped = raw[0] != proj[0]
    assert 0.05 < clipped.mean() < 0.95
    assert np.any(proj[2][clipped] != raw[2][clipped])  # there the projected value's gradient is another one
    u_read = jax.vmap(SYS.optimal_control)(xs, jnp.asarray(read[2]))
    u_raw = jax.vmap(SYS.optimal_control)(xs, jnp.asarray(raw[2]))
    np.testing.assert_array_equal(np.asarray(u_read), np.asarray(u_raw))
    assert read_model.fitted == raw_model and proj_model.fitted is proj_model and raw_model.fitted is raw_model


def test_a_run_with_project_read_trains_as_the_raw_run_and_reads_projected(tmp_path):
    """Training with model.project: read is training with project: false to the last bit (parameters, optimiser
    state, MPC labels); the loaded run reads the projected value."""
    from madr.training import load_value, train
    from madr.training.checkpoint import read_checkpoint
    from madr.training.config import config_from_dict

    def run(project):
        cfg = config_from_dict({"system": "reach_integrator1d", "objective": "reach_avoid", "method": "madr",
                                "model": {"width": 16, "depth": 1, "omega0": 10.0, "project": project},
                                "train": {"steps": 40, "batch_size": 128, "curriculum_steps": 30,
                                          "checkpoint_every": 40, "log_every": 20, "seed": 0},
                                "mpc": {"samples": 8, "iterations": 2, "horizon_steps": 4, "dt": 0.05,
                                        "dataset_size": 32, "chunk": 32, "start_step": 10, "refresh_tau": 0.5,
                                        "batch_size": 32}})
        return train(cfg, tmp_path / str(project), progress=False).checkpoint

    ckpt_raw, ckpt_read = run(False), run("read")
    a, b = read_checkpoint(ckpt_raw), read_checkpoint(ckpt_read)
    leaves = lambda t: jax.tree_util.tree_leaves(t)
    assert sorted(a["extra"]) == sorted(b["extra"])
    for key in ("params", "opt", "extra"):
        la, lb = leaves(a[key]), leaves(b[key])
        assert len(la) == len(lb) > 0
        for x, y in zip(la, lb):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert any(k.endswith(".values") for k in a["extra"])  # the MPC labels are among what is compared
    xs, taus = _states(400, seed=6)
    raw_v, read_v = (np.asarray(load_value(c).value(xs, taus)) for c in (ckpt_raw, ckpt_read))
    l, h = SYS.wall - np.asarray(xs[:, 0]), SYS.radius - np.abs(np.asarray(xs[:, 0]))
    np.testing.assert_array_equal(read_v, np.minimum(l, np.maximum(h, raw_v)))


def test_mpc_labels_of_the_exact_value_are_the_exact_value():
    exact = lambda params, x, tau: SYS.exact_value(x, tau, "reach_avoid")
    x0 = jnp.asarray(np.linspace(-1.9, 1.9, 40)[:, None], jnp.float32)
    t0 = jnp.full(40, 0.5, jnp.float32)
    want = np.asarray(SYS.exact_value(x0, 0.5, "reach_avoid"))
    # A label is a best response to the value-gradient opponent: the control's bounds V from above, the
    # disturbance's from below; equal to V where that opponent plays its optimum all along (outside the
    # plateau |x| < 0.25 of V(., 0.5), where grad V = 0 leaves the opponent's input arbitrary).
    away = np.abs(np.asarray(x0[:, 0])) > 0.7
    for perspective, sign in (("control", 1), ("disturbance", -1)):
        mpc = MPC(SYS, exact, perspective=perspective, objective="reach_avoid", samples=64, iterations=6,
                  horizon_steps=5, dt=0.05)
        _, J = mpc.solve(None, jax.random.PRNGKey(1), x0, t0, 0.5)
        assert np.all(sign * (np.asarray(J) - want) > -0.03)
        np.testing.assert_allclose(np.asarray(J)[away], want[away], atol=0.03)
    # The labels along the rollout are the payoffs of their own suffixes.
    mpc = MPC(SYS, exact, objective="reach_avoid", samples=16, iterations=2, horizon_steps=5, dt=0.05)
    J, lab = mpc.rollout(None, x0[5], t0[5], jnp.zeros((5, 1)), 0.5, record=True)
    assert float(J) == float(lab.values[0])


def test_closed_loop_of_the_exact_value_wins_where_v_is_positive_and_loses_where_negative():
    from madr.evaluate.verify import rollout_payoff

    exact = lambda x, t: SYS.exact_value(x, jnp.clip(1.0 - t, 0.0, 1.0), "reach_avoid")
    grad = lambda xs, t: jax.vmap(jax.grad(lambda x: exact(x, t)))(xs)
    u, d = gradient_policy(SYS, grad, "evader"), gradient_policy(SYS, grad, "pursuer")
    run = rollout_payoff(SYS, u, d, 1.0, 0.01, "reach_avoid")
    x0 = jnp.asarray(np.linspace(-1.95, 1.95, 400)[:, None], jnp.float32)
    v = np.asarray(SYS.exact_value(x0, 1.0, "reach_avoid"))
    payoff = np.asarray(run(x0))
    assert np.all(payoff[v > 0.03] > 0) and np.all(payoff[v < -0.03] <= 0)
    # Non-finite is failure: a state that is NaN from the start never succeeds.
    assert np.isneginf(np.asarray(run(jnp.asarray([[np.nan]], jnp.float32)))).all()


def test_rollout_outcome_splits_failures_as_brute_force_does():
    """Both players hold constant inputs, so x(t) = x0 + (u + d) t exactly: the first step inside the
    target (|x| < 0.25), the first on the wall (x >= 1.5) and the steps outside a domain |x| < 0.5 are known,
    and with them which came first and which rollouts left the domain off the wall."""
    from madr.rollout import rollout_outcome, rollout_payoff

    dt, T, rate = 0.01, 1.0, 0.5  # u = +1, d = -0.5: the state drifts right at 0.5 m/s
    u = lambda x, t: jnp.ones((x.shape[0], 1), x.dtype)
    d = lambda x, t: jnp.full((x.shape[0], 1), -0.5, x.dtype)
    x0 = np.linspace(-1.9515, 1.9485, 300)  # off the thresholds at every step
    x0j = jnp.asarray(x0[:, None], jnp.float32)
    domain = lambda xs: jnp.abs(xs[:, 0]) < 0.5
    payoff, failed_first, left = (np.asarray(a) for a in rollout_outcome(SYS, u, d, T, dt, "reach_avoid", domain)(x0j))
    xs = x0[None, :] + rate * dt * np.arange(101)[:, None]
    first = lambda m: np.where(m.any(axis=0), np.argmax(m, axis=0), np.inf)
    t_reach, t_fail = first(np.abs(xs) < SYS.radius), first(xs >= SYS.wall)
    np.testing.assert_array_equal(payoff > 0, t_reach < t_fail)
    np.testing.assert_array_equal(failed_first, np.isfinite(t_fail) & (t_fail <= t_reach))
    kinds = [(payoff > 0).sum(), failed_first.sum(), ((payoff <= 0) & ~failed_first).sum()]
    assert all(k > 20 for k in kinds) and sum(kinds) == 300, kinds  # all three outcomes occur
    exits = ((np.abs(xs) >= 0.5) & (xs < SYS.wall)).any(axis=0)  # outside the domain, off the wall, at some step
    np.testing.assert_array_equal(left, exits)
    ok = payoff > 0
    assert (left & ok).sum() > 5 and (~left & ok).sum() > 5 and (left & ~ok).sum() > 5  # an exit decides nothing
    # The payoff is rollout_payoff's to the bit (the carried exits change nothing in it); reach ignores the
    # failure set; the default domain is the sampling box [-2, 2], which no rollout here leaves off the wall.
    np.testing.assert_array_equal(payoff, np.asarray(rollout_payoff(SYS, u, d, T, dt, "reach_avoid")(x0j)))
    reach = rollout_outcome(SYS, u, d, T, dt, "reach")(x0j)
    assert not np.asarray(reach.failed_first).any() and not np.asarray(reach.left_domain).any()
    np.testing.assert_array_equal(np.asarray(reach.payoff) > 0, np.isfinite(t_reach))
    # Avoid (no target): its payoff is min_t l, rollout_payoff's to the bit; every failure touched the wall.
    avoid = rollout_outcome(SYS, u, d, T, dt, "avoid", domain)(x0j)
    np.testing.assert_array_equal(np.asarray(avoid.payoff), np.asarray(rollout_payoff(SYS, u, d, T, dt, "avoid")(x0j)))
    np.testing.assert_array_equal(np.asarray(avoid.failed_first), np.isfinite(t_fail))
    np.testing.assert_array_equal(np.asarray(avoid.left_domain), exits)


@pytest.mark.parametrize("objective", ["avoid", "reach_avoid"])
def test_rollout_outcome_payoff_is_rollout_payoffs_on_a_nonlinear_game(objective):
    """The 4D double integrator with players that are smooth functions of the state (sines of products; RK4's
    weighted sums are multiply-adds XLA could contract differently once the domain exits are carried): the
    payoffs agree to the bit, and the exits are those of the brute-force trajectories (``madr.simulate``) from
    the sampling box, whose speeds |v| <= 1.5 m/s the players can exceed."""
    from madr.rollout import rollout_outcome, rollout_payoff
    from madr.simulate import simulate
    from madr.systems.registry import make_system

    system = make_system("double_integrator_goal4d")
    u = lambda x, t: system.accel * jnp.sin(jnp.stack([3.0 * x[:, 2] + x[:, 0] * x[:, 1] + t,
                                                       2.0 * x[:, 3] - x[:, 0] * t], axis=1))
    d = lambda x, t: system.push * jnp.cos(jnp.stack([x[:, 1] * x[:, 2], x[:, 0] + x[:, 3] * t], axis=1))
    x0 = system.sample_states(jax.random.PRNGKey(3), 400)
    T, dt = float(system.horizon), 0.01
    out = rollout_outcome(system, u, d, T, dt, objective)(x0)
    payoff = rollout_payoff(system, u, d, T, dt, objective)(x0)
    np.testing.assert_array_equal(np.asarray(out.payoff), np.asarray(payoff))
    xs = jnp.asarray(simulate(system, u, d, x0, T, dt).xs)  # (steps + 1, B, n)
    l = np.asarray(jax.vmap(system.batch_boundary)(xs))
    exits = (~np.asarray(system.in_domain(xs)) & (l > 0)).any(axis=0)
    np.testing.assert_array_equal(np.asarray(out.left_domain), exits)
    assert 0 < exits.sum() < len(exits)  # some leave the box, some do not


def test_a_learned_reach_avoid_value_agrees_with_the_grid(tmp_path):
    from madr.evaluate.brt import brt_metrics
    from madr.training import load_value, train
    from madr.training.config import config_from_dict

    cfg = config_from_dict({"system": "reach_integrator1d", "objective": "reach_avoid", "method": "vanilla",
                            "model": {"width": 64, "depth": 2, "omega0": 10.0},
                            "train": {"steps": 1500, "batch_size": 512, "lr": 1e-3, "curriculum_steps": 1200,
                                      "checkpoint_every": 1500, "log_every": 500, "seed": 0}})
    res = train(cfg, tmp_path / "run", progress=False)
    grid = solve_grid(SYS, 201, np.linspace(0.0, 1.0, 3), objective="reach_avoid", progress=False)
    from madr.systems.provenance import fingerprint as fp

    grid.settings["game"] = fp(SYS)
    m = brt_metrics(load_value(res.checkpoint), grid)
    assert m["iou"] >= 0.98, m


def test_reach_objectives_need_a_target_and_isaacs_refuses_them(tmp_path, capsys):
    with pytest.raises(ValueError) as exc:
        check_objective_for_system("reach_avoid", Integrator1D())
    assert "needs a target" in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(ValueError, match="objective must be one of avoid, follow, reach, reach_avoid"):
        get_objective("reach-around")
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text("model: {width: 8, depth: 1}\ntrain: {steps: 4, batch_size: 16, curriculum_steps: 2}\n")
    out = tmp_path / "out"
    for argv in (["train", "integrator1d", "--config", str(cfg), "--objective", "reach", "--out", str(out / "r")],
                 ["grid", "integrator1d", "--objective", "reach_avoid", "--grid", "21", "--out", str(out / "g.npz")],
                 ["train", "reach_integrator1d", "--config", str(cfg), "--objective", "reach", "--method", "isaacs",
                  "--out", str(out / "r")]):
        assert main(argv) == 2
        err = [line for line in capsys.readouterr().err.strip().splitlines() if line.startswith("madr: error:")]
        assert len(err) == 1, err  # one line (after the training banner, where there is one)
        assert ("needs a target" in err[0]) or ("avoid objective only" in err[0])
        assert not out.exists()


def test_the_target_is_part_of_the_game():
    a, b = fingerprint(ReachIntegrator1D()), fingerprint(ReachIntegrator1D(radius=0.4))
    assert "target" in game_difference(a, b)
    assert game_difference(a, fingerprint(ReachIntegrator1D())) is None
    assert "target_probe" not in fingerprint(Integrator1D())  # systems without a target keep their fingerprints
    for name in ("dubins_goal3d", "double_integrator_goal4d", "quadrotor13d_goal"):
        s = make_system(name)
        xs = s.sample_states(jax.random.PRNGKey(0), 256)
        assert s.has_target and np.isfinite(np.asarray(s.batch_target(xs))).all()
        assert json.dumps(fingerprint(s))
