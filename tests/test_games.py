"""Closed-loop games: conservation, event detection, policies, and the grid-vs-grid check that ties the chain."""
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from madr import policies as P
from madr.cli import main
from madr.grid import lifted_value, solve_grid
from madr.simulate import simulate
from madr.systems import Dubins6D, fingerprint, make_system
from madr.training.config import config_from_dict
from madr.training import load_value, train


def test_dubins_speed_is_conserved_and_headings_wrapped():
    s = Dubins6D()
    x0 = s.sample_states(jax.random.PRNGKey(0), 16)
    res = simulate(s, P.random_player(s, "evader", 1), P.random_player(s, "pursuer", 2), x0, 2.0, 0.05)
    for sl in (slice(0, 2), slice(3, 5)):
        step = np.linalg.norm(np.diff(res.xs[:, :, sl], axis=0), axis=-1)
        np.testing.assert_allclose(step, 0.5 * 0.05, rtol=5e-4)  # chord of an arc: v dt (1 - (w dt)^2 / 24)
    assert np.all(res.xs[:, :, [2, 5]] >= -np.pi) and np.all(res.xs[:, :, [2, 5]] < np.pi)


def test_capture_and_exit_detection_on_hand_made_games():
    s = Dubins6D()
    zero_u, zero_d = P.constant_player(s, "evader"), P.constant_player(s, "pursuer")
    x0 = jnp.array([
        [0.0, 0.0, 0.0, 2.0, 0.0, np.pi],     # head-on at 1 m/s closing: distance 0.36 reached at t = 1.64 s
        [0.0, 0.0, 0.0, 0.3, 0.0, 0.0],       # captured at t = 0
        [2.9, 0.0, 0.0, -2.0, 1.5, np.pi],    # evader drives out of the arena (wall at x = 3) at t = 0.2 s
        [0.0, 1.0, 0.0, 0.0, -1.0, 0.0],      # parallel, 2 m apart: nothing happens
    ])
    res = simulate(s, zero_u, zero_d, x0, 3.0, 0.05)
    assert res.capture_time[0] == pytest.approx(1.65)
    assert res.failure_time[0] == pytest.approx(1.65)
    assert res.capture_time[1] == 0.0 and res.failure_time[1] == 0.0
    assert not np.isfinite(res.capture_time[2]) and 0.15 <= res.exit_time[2] <= 0.25
    assert res.failure_time[2] == res.exit_time[2]
    assert not np.isfinite(res.failure_time[3]) and not np.isfinite(res.exit_time[3])


@pytest.fixture(scope="module")
def relative_grid():
    rel = make_system("dubins_relative3d", extent=2.0, horizon=1.0)
    sol = solve_grid(rel, 41, np.linspace(0, 1.0, 3), progress=False)
    sol.settings["lifted_from"] = "dubins6d_nowalls"
    sol.settings["game"] = fingerprint(make_system("dubins6d", horizon=1.0))  # what `madr grid dubins6d` records
    return sol


def test_grid_players_agree_with_the_grid_value(relative_grid):
    """Grid evader vs grid pursuer for the grid's horizon: V_DP > 0.05 escapes, V_DP < -0.05 is caught."""
    s = make_system("dubins6d_nowalls", horizon=1.0)
    rng = np.random.default_rng(0)
    x = rng.uniform([-0.5, -0.5, -np.pi] * 2, [0.5, 0.5, np.pi] * 2, size=(4000, 6)).astype(np.float32)
    x[:, 3:5] = x[:, 0:2] + rng.uniform(-1.2, 1.2, size=(4000, 2))
    v = np.asarray(lifted_value(relative_grid, x))
    l = np.asarray(s.batch_boundary(jnp.asarray(x)))
    safe, unsafe = x[v > 0.05][:60], x[(v < -0.05) & (l > 0)][:60]
    assert len(safe) == 60 and len(unsafe) >= 30
    ev, pu = P.grid_player(s, relative_grid, "evader"), P.grid_player(s, relative_grid, "pursuer")
    r_safe = simulate(s, ev, pu, safe, 1.0, 0.05)
    r_unsafe = simulate(s, ev, pu, unsafe, 1.0, 0.05)
    assert np.isfinite(r_safe.failure_time).mean() <= 0.05
    assert np.isfinite(r_unsafe.failure_time).mean() == 1.0
    # A passive evader from the safe states is caught more often than the optimal one: the policy matters.
    r_passive = simulate(s, P.constant_player(s, "evader"), pu, safe, 1.0, 0.05)
    assert np.isfinite(r_passive.failure_time).mean() > np.isfinite(r_safe.failure_time).mean()


def test_input_lattice_and_lookahead_minimax_against_brute_force():
    """The lattice holds a box's corners and centre; the lookahead evader maximises, over the lattice, the
    worst next value over the other side's lattice (brute force with the closed-form 1D step x + (u + d) h),
    and the pursuer minimises the best; both push the right way on V = |x| - r."""
    from madr.sets import Box
    from madr.systems import Integrator1D

    lat = np.asarray(P.input_lattice(Box([-1.0, 0.0], [1.0, 2.0]), 3))
    assert lat.shape == (9, 2) and {tuple(r) for r in lat} >= {(-1.0, 0.0), (1.0, 2.0), (0.0, 1.0)}
    with pytest.raises(ValueError, match="exceed 729; use fewer levels"):
        P.input_lattice(Box([-1.0] * 7, [1.0] * 7), 3)
    s = Integrator1D(u_max=1.0, d_max=0.5, radius=0.5)
    h = 0.1
    value = lambda x, t: jnp.abs(x[0]) - s.radius + 0.3 * jnp.sin(3.0 * x[0])  # not monotone: the choice matters
    xs = np.linspace(-2.0, 2.0, 41, dtype=np.float32)[:, None]
    u = np.asarray(P.lookahead_policy(s, value, "evader", h)(jnp.asarray(xs), 0.0))[:, 0]
    d = np.asarray(P.lookahead_policy(s, value, "pursuer", h)(jnp.asarray(xs), 0.0))[:, 0]
    cu, cd = np.array([-1.0, 0.0, 1.0]), np.array([-0.5, 0.0, 0.5])
    v = lambda x: np.abs(x) - s.radius + 0.3 * np.sin(3.0 * x)
    nxt = v(xs[:, :, None] + (cu[None, :, None] + cd[None, None, :]) * h)  # (B, U, D)
    np.testing.assert_allclose(nxt.min(2)[np.arange(41), np.searchsorted(cu, u)], nxt.min(2).max(1), atol=1e-5)
    np.testing.assert_allclose(nxt.max(1)[np.arange(41), np.searchsorted(cd, d)], nxt.max(1).min(1), atol=1e-5)
    plain = lambda x, t: jnp.abs(x[0]) - s.radius
    far = jnp.array([[1.5], [-1.5]])
    np.testing.assert_allclose(P.lookahead_policy(s, plain, "evader", h)(far, 0.0)[:, 0], [1.0, -1.0])
    np.testing.assert_allclose(P.lookahead_policy(s, plain, "pursuer", h)(far, 0.0)[:, 0], [-0.5, 0.5])
    with pytest.raises(ValueError, match="hold must be > 0"):
        P.lookahead_policy(s, plain, "evader", 0.0)


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    out = {}
    for method, objective in (("madr", "avoid"), ("madr", "follow"), ("vanilla", "avoid")):
        cfg = config_from_dict({"system": "dubins6d", "method": method, "objective": objective,
                                "model": {"width": 16, "depth": 1},
                                "train": {"steps": 6, "batch_size": 64, "curriculum_steps": 6, "checkpoint_every": 6},
                                "mpc": {"samples": 4, "iterations": 1, "horizon_steps": 2, "dataset_size": 8,
                                        "start_step": 2, "refresh_tau": 5.0, "batch_size": 16}})
        run = root / f"{method}_{objective}"
        train(cfg, run, progress=False)
        out[(method, objective)] = run
    return out


def test_follow_pursuer_switches_on_the_avoid_gradient(tiny_runs):
    s = Dubins6D()
    avoid, follow = load_value(tiny_runs[("madr", "avoid")]), load_value(tiny_runs[("madr", "follow")])
    xs = s.sample_states(jax.random.PRNGKey(3), 64)
    d_avoid = np.asarray(P.value_player(avoid, "pursuer")(xs, 0.0))
    d_follow = np.asarray(P.value_player(follow, "pursuer")(xs, 0.0))
    np.testing.assert_array_equal(np.asarray(P.follow_pursuer(s, avoid, follow, eps=0.0)(xs, 0.0)), d_avoid)
    np.testing.assert_array_equal(np.asarray(P.follow_pursuer(s, avoid, follow, eps=1e9)(xs, 0.0)), d_follow)
    p = jax.vmap(jax.grad(avoid.model.value, argnums=1), (None, 0, None))(avoid.params, xs, 3.0)
    gain = np.abs(1.9 * np.asarray(p[:, 5]))  # |min_d p . w d| for the pursuer's turn rate
    eps = float(np.median(gain))
    mixed = np.asarray(P.follow_pursuer(s, avoid, follow, eps=eps)(xs, 0.0))
    np.testing.assert_array_equal(mixed[gain >= eps * (1 + 1e-5)], d_avoid[gain >= eps * (1 + 1e-5)])
    np.testing.assert_array_equal(mixed[gain < eps * (1 - 1e-5)], d_follow[gain < eps * (1 - 1e-5)])


def test_matchup_command_writes_tables_and_figures(tiny_runs, relative_grid, tmp_path, capsys):
    g = tmp_path / "g.npz"
    relative_grid.save(g)
    runs = [str(r) for r in tiny_runs.values()]
    code = main(["matchup", "dubins6d", "--evaders", "dp,madr,vanilla", "--pursuers", "dp,madr-follow,madr,vanilla,zero",
                 "--grid", str(g), "--runs", *runs, "--n", "8", "--duration", "1.0", "--out", str(tmp_path / "m"),
                 "--json", "--no-progress"])
    assert code == 0
    table = json.loads(capsys.readouterr().out)
    assert set(table["capture_rate"]) == {"dp", "madr", "vanilla"}
    assert set(table["capture_rate"]["dp"]) == {"dp", "madr-follow", "madr", "vanilla", "zero"}
    assert all(0 <= v <= 100 for row in table["capture_rate"].values() for v in row.values())
    for name in ("capture_rate.csv", "capture_rate.md", "time_to_capture.csv", "capture_rate.png", "games.png"):
        assert (tmp_path / "m" / name).exists()
    assert main(["matchup", "dubins6d", "--evaders", "sac", "--grid", str(g), "--runs", *runs]) == 2
    assert "unknown player 'sac'" in capsys.readouterr().err
    assert main(["matchup", "dubins6d", "--evaders", "isaacs", "--grid", str(g), "--runs", *runs]) == 2
    assert "player isaacs needs a run with method isaacs" in capsys.readouterr().err
    # Long games from far-apart states keep the stationary policies past the training horizon.
    code = main(["matchup", "dubins6d", "--evaders", "madr,dp-walls", "--pursuers", "madr-follow", "--grid", str(g),
                 "--runs", *runs, "--initial", "far", "--n", "2", "--duration", "8", "--out", str(tmp_path / "long"),
                 "--json", "--no-progress"])
    assert code == 0
    long = json.loads(capsys.readouterr().out)
    assert set(long["capture_rate"]) == {"madr", "dp-walls"}
    # Lookahead players of a run and of the grid; the grid one is lookahead_policy on grid_value.
    code = main(["matchup", "dubins6d", "--evaders", "vanilla-lookahead,dp-walls-lookahead", "--pursuers",
                 "dp-lookahead", "--grid", str(g), "--runs", *runs, "--n", "4", "--duration", "0.5",
                 "--out", str(tmp_path / "look"), "--json", "--no-progress"])
    assert code == 0
    assert set(json.loads(capsys.readouterr().out)["capture_rate"]) == {"vanilla-lookahead", "dp-walls-lookahead"}
    from madr.evaluate.players import LOOKAHEAD_HOLD, make_player

    s6 = make_system("dubins6d")
    xs = jnp.asarray(s6.sample_states(jax.random.PRNGKey(2), 16))
    walls = P.grid_value(s6, relative_grid, walls=True)
    np.testing.assert_array_equal(
        make_player("dp-walls-lookahead", "evader", s6, relative_grid)(xs, 0.0),
        P.lookahead_policy(s6, lambda x, t: walls(x), "evader", LOOKAHEAD_HOLD)(xs, 0.0))
    assert main(["matchup", "dubins6d", "--evaders", "dp-lookahead", "--runs", *runs]) == 2
    assert "player dp-lookahead needs --grid" in capsys.readouterr().err
    png = tmp_path / "games.png"
    assert main(["plot", "game", "dubins6d", "--evaders", "madr", "--pursuers", "dp,madr-follow", "--grid", str(g),
                 "--runs", *runs, "--n", "2", "--duration", "1.0", "--out", str(png), "--no-progress"]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="needs a game with an arena"):
        P.grid_player(make_system("dubins6d_nowalls"), relative_grid, "evader", walls=True)


def test_drone_matchup_from_random_states(tmp_path, capsys):
    """Any pursuit-evasion game with an arena plays matchups from random in-arena states."""
    from madr.evaluate.matchup import random_initial_states

    s = make_system("drone20d")
    x0 = random_initial_states(s, 20, seed=0)
    assert x0.shape == (20, 20) and np.all(np.asarray(s.batch_boundary(jnp.asarray(x0))) > 0)
    code = main(["matchup", "drone20d", "--evaders", "zero,random", "--pursuers", "zero,random", "--n", "6",
                 "--out", str(tmp_path / "d"), "--json", "--no-progress"])
    assert code == 0
    table = json.loads(capsys.readouterr().out)
    assert set(table["capture_rate"]["zero"]) == {"zero", "random"}
    assert (tmp_path / "d" / "games.png").exists()


def test_drone_near_starts_by_a_learned_value(tmp_path, capsys):
    """Where no grid exists, --initial-value RUN picks near starts by that run's V(x, T); a missing value and a
    run of another game are refused in one line."""
    import yaml

    tiny = {"model": {"width": 8, "depth": 1, "omega0": 5.0},
            "train": {"steps": 4, "batch_size": 32, "curriculum_steps": 2, "checkpoint_every": 4, "log_every": 2}}
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(tiny))
    run = tmp_path / "drone"
    assert main(["train", "drone20d", "--config", str(tmp_path / "tiny.yaml"), "--out", str(run), "--no-progress"]) == 0
    capsys.readouterr()
    out = tmp_path / "near"
    code = main(["matchup", "drone20d", "--evaders", "zero", "--pursuers", "zero", "--n", "5", "--initial", "near",
                 "--initial-value", str(run), "--out", str(out), "--no-progress"])
    text = capsys.readouterr().out
    assert code == 0 and "0 < V < 0.1" in text and f"V: vanilla run {run}, step 4" in text, text
    trained = load_value(run)
    s = trained.system
    starts = np.load(out / "initial_states.npz")  # the starts every pairing played, kept with the tables
    x0 = starts["x0"]
    assert x0.shape == (5, 20) and "downwash" in str(starts["protocol"])
    v = np.asarray(trained.value(jnp.asarray(x0), jnp.full(len(x0), s.horizon)))
    assert np.all((v > 0) & (v < 0.1))
    assert main(["matchup", "drone20d", "--evaders", "zero", "--pursuers", "zero", "--n", "5", "--initial", "near",
                 "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    assert "needs --grid or --initial-value RUN" in capsys.readouterr().err
    from madr.evaluate.matchup import initial_states  # the same protocol from Python: the seed picks the starts

    at_T = jax.jit(lambda xs: trained.value(xs, jnp.full(xs.shape[0], s.horizon, jnp.float32)))
    value = lambda xs: np.asarray(at_T(jnp.asarray(xs, jnp.float32)))
    np.testing.assert_array_equal(initial_states(s, "near", 5, 0, value=value)[0], x0)
    assert not np.array_equal(initial_states(s, "near", 5, 1, value=value)[0], x0)
    assert not (tmp_path / "x").exists()


def test_matchup_and_game_figure_on_a_plain_system(tmp_path, capsys):
    """A game that is not pursuit-evasion: matchup writes its tables (the path figure is skipped with a warning),
    plot game is refused in one line before any game is played."""
    from madr.systems import Integrator1D, register_system

    class Line(Integrator1D):
        name = "line"
        initial_state_protocols = ("random",)

        def initial_states(self, protocol, n, seed, value=None, reduction_options=None):
            return np.random.default_rng(seed).uniform(-2.0, 2.0, (n, 1)).astype(np.float32)

    register_system("line_game", Line)
    code = main(["matchup", "line_game", "--evaders", "zero,random", "--pursuers", "zero", "--n", "5",
                 "--out", str(tmp_path / "m"), "--no-progress"])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert (tmp_path / "m" / "capture_rate.csv").exists() and (tmp_path / "m" / "capture_rate.png").exists()
    assert "figure not written" in out.err and not (tmp_path / "m" / "games.png").exists()
    code = main(["plot", "game", "line_game", "--evaders", "zero", "--pursuers", "zero", "--out",
                 str(tmp_path / "g.png"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.splitlines()[-1].startswith("madr: error: game figures need a pursuit-evasion game")
    assert len(err.splitlines()) == 1 and not (tmp_path / "g.png").exists()
