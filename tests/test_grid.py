"""Grid ground truth (hj_reachability) against closed-form values, both objectives; the Dubins lift."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from madr.cli import main
from madr.grid import GridSolution, lifted_value, solve_grid
from madr.systems import Dubins6D, Integrator1D, make_system, relative_pose


def _grid_states(sol):
    return np.stack(np.meshgrid(*sol.axes, indexing="ij"), -1).reshape(-1, len(sol.axes))


def test_avoid_grid_matches_closed_form_integrator():
    s = Integrator1D()  # disturbance stronger: V = max(|x| - 0.5 tau, 0) - r
    sol = solve_grid(s, 201, np.linspace(0, 1, 5), progress=False)
    x = _grid_states(sol)
    inner = np.abs(x[:, 0]) < 1.6
    for k, tau in enumerate(sol.taus):
        err = np.abs(sol.values[k].ravel() - np.asarray(s.exact_value(jnp.asarray(x), tau)))[inner]
        assert err.max() < 0.02 and err.mean() < 1e-3, (tau, err.max(), err.mean())
    np.testing.assert_allclose(sol.values[0].ravel(), np.asarray(s.batch_boundary(jnp.asarray(x))), atol=1e-6)


def test_follow_grid_matches_closed_form_integrator():
    s = Integrator1D(u_max=1.0, d_max=0.5)  # control stronger: V_follow = |x| - r + 0.5 tau
    sol = solve_grid(s, 201, np.linspace(0, 1, 5), objective="follow", progress=False)
    x = _grid_states(sol)[:, 0]
    inner = np.abs(x) < 1.4
    for k, tau in enumerate(sol.taus):
        err = np.abs(sol.values[k] - (np.abs(x) - s.radius + 0.5 * tau))[inner]
        assert err.max() < 0.02, (tau, err.max())
    # The avoid value of the same game is just l: the residual conventions differ only in the min/max.
    avoid = solve_grid(s, 201, np.linspace(0, 1, 5), progress=False)
    np.testing.assert_allclose(avoid.values[-1][inner], (np.abs(x) - s.radius)[inner], atol=0.02)


def test_ball_input_sets_on_the_grid():
    s = make_system("point2d")
    sol = solve_grid(s, 61, np.linspace(0, 1, 3), progress=False)
    x = _grid_states(sol)
    inner = np.linalg.norm(x, axis=1) < 1.5
    err = np.abs(sol.values[-1].ravel() - np.asarray(s.exact_value(jnp.asarray(x), 1.0)))[inner]
    assert err.mean() < 3e-3 and err.max() < 0.06


def test_solution_round_trip_and_interpolation(tmp_path):
    s = make_system("double_integrator2d")
    sol = solve_grid(s, 41, np.linspace(0, 1, 3), progress=False)
    sol.save(tmp_path / "g.npz")
    back = GridSolution.load(tmp_path / "g.npz")
    np.testing.assert_array_equal(back.values, sol.values)
    assert back.periodic == sol.periodic and back.settings["shape"] == [41, 41]
    # Interpolation reproduces node values exactly.
    x = _grid_states(sol)[::37]
    np.testing.assert_allclose(back.interpolate(x), sol.values[-1].ravel()[::37], atol=1e-5)


def test_dubins_lift_matches_relative_grid_and_is_rigid_motion_invariant(tmp_path):
    rel = make_system("dubins_relative3d", extent=1.5)
    sol = solve_grid(rel, 25, np.linspace(0, 0.5, 3), progress=False)
    sol.settings["lifted_from"] = "dubins6d_nowalls"
    rng = np.random.default_rng(0)
    x6 = rng.uniform([-1, -1, -np.pi] * 2, [1, 1, np.pi] * 2, size=(50, 6)).astype(np.float32)
    x6[:, 3:5] = x6[:, 0:2] + rng.uniform(-0.7, 0.7, size=(50, 2))
    v6 = np.asarray(lifted_value(sol, x6))
    vr = np.asarray(sol.interpolate(jax.vmap(relative_pose)(jnp.asarray(x6))))
    np.testing.assert_allclose(v6, vr, atol=1e-6)
    a, t = 0.9, np.array([2.0, -1.0])
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    moved = x6.copy()
    moved[:, 0:2] = x6[:, 0:2] @ R.T + t
    moved[:, 3:5] = x6[:, 3:5] @ R.T + t
    moved[:, [2, 5]] += a
    np.testing.assert_allclose(np.asarray(lifted_value(sol, moved)), v6, atol=2e-3)
    # At tau = 0 the lifted value is l of the wall-free game (up to interpolation).
    l6 = np.asarray(Dubins6D(arena=None).batch_boundary(jnp.asarray(x6)))
    np.testing.assert_allclose(np.asarray(lifted_value(sol, x6, 0)), l6, atol=0.05)


def test_grid_cli(tmp_path, capsys):
    out = tmp_path / "di.npz"
    assert main(["grid", "double_integrator2d", "--grid", "21", "--times", "3", "--out", str(out), "--no-progress"]) == 0
    assert "solved in" in capsys.readouterr().out
    assert GridSolution.load(out).values.shape == (3, 21, 21)
    assert main(["grid", "dubins6d", "--grid", "3", "--out", str(out)]) == 2
    assert "--grid must be >= 5" in capsys.readouterr().err


def test_dubins_relative_grid_converges():
    """Unsafe volume on the paper's slice at tau = 0.5 s changes by < 0.2 percentage points from 31 to 41 nodes."""
    from madr.evaluate.brt import dubins_slice_states

    x6, _ = dubins_slice_states(61, 24)
    rel = make_system("dubins_relative3d", extent=2.0)
    vols, vals = [], []
    for n in (31, 41):
        sol = solve_grid(rel, n, [0.0, 0.25, 0.5], progress=False)
        sol.settings["lifted_from"] = "dubins6d_nowalls"
        v = np.asarray(lifted_value(sol, x6))
        vals.append(v)
        vols.append(np.mean(v <= 0))
    assert abs(vols[0] - vols[1]) < 2e-3, vols
    near = np.abs(vals[1]) < 0.5
    assert np.abs(vals[0] - vals[1])[near].mean() < 0.01
    # The tube contains the capture disc (pi 0.36^2 / 9 = 4.52% of the slice) and grows with time.
    assert vols[1] > np.pi * 0.36**2 / 9
