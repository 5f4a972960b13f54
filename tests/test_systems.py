"""Systems: Hamiltonians against brute force, dynamics against independent references."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import enable_x64

from madr.sets import Ball, Box
from madr.systems import SYSTEMS, Dubins6D, DubinsRelative3D, make_system, relative_pose, wrap_angle

ALL = sorted(SYSTEMS)


def dense_samples(s, n_max=1500, seed=0):
    """Dense points of an input set, including every vertex of a box."""
    if isinstance(s, Box):
        k = max(2, int(round(n_max ** (1.0 / s.dim))))
        axes = [np.linspace(lo, hi, k) for lo, hi in zip(s.lo, s.hi)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, s.dim)
    assert isinstance(s, Ball)
    g = np.random.default_rng(seed).normal(size=(n_max, s.dim))
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    return np.concatenate([s.center + s.radius * g, s.center[None]])


@pytest.mark.parametrize("name", ALL)
def test_hamiltonian_and_optimal_inputs_match_brute_force(name):
    system = make_system(name)
    key = jax.random.PRNGKey(7)
    xs = np.asarray(system.sample_states(key, 12))
    ps = np.asarray(jax.random.normal(jax.random.PRNGKey(8), xs.shape))
    us = dense_samples(system.control_set)
    ds = dense_samples(system.disturbance_set, seed=1)
    dyn = jax.jit(jax.vmap(jax.vmap(system.dynamics, in_axes=(None, None, 0)), in_axes=(None, 0, None)))
    tol = 1e-4 if isinstance(system.control_set, Box) and isinstance(system.disturbance_set, Box) else 5e-3
    for x, p in zip(xs, ps):
        m = np.asarray(dyn(x, us, ds), np.float64) @ p.astype(np.float64)  # (n_u, n_d): p . dx/dt
        brute = m.min(axis=1).max()
        h = float(system.hamiltonian(x, p))
        assert h >= brute - 1e-4 * (1 + abs(brute))
        assert h == pytest.approx(brute, abs=float(tol * (1 + np.abs(m).max())))
        u_star = system.optimal_control(x, p)
        d_star = system.optimal_disturbance(x, p)
        assert bool(system.control_set.contains(u_star)) and bool(system.disturbance_set.contains(d_star))
        # Saddle point: p . f(x, u*, d*) = H, u* is best against any d, d* best against any u.
        assert float(p @ system.dynamics(x, u_star, d_star)) == pytest.approx(h, abs=1e-4 * (1 + abs(h)))
        vs_u = np.asarray(jax.vmap(lambda u: p @ system.dynamics(x, u, d_star))(us))
        vs_d = np.asarray(jax.vmap(lambda d: p @ system.dynamics(x, u_star, d))(ds))
        assert vs_u.max() <= h + 1e-4 * (1 + abs(h))
        assert vs_d.min() >= h - 1e-4 * (1 + abs(h))


# Independent, plainly written vector fields (numpy, float64) for every system.
def _car(s, turn, v):
    return [v * np.cos(s[2]), v * np.sin(s[2]), turn]


def reference_dynamics(name, system, x, u, d):
    if name in ("dubins6d", "dubins6d_nowalls"):
        v = system.speed
        return np.array(_car(x[:3], u[0], v) + _car(x[3:], d[0], v))
    if name == "dubins_relative3d":
        v = system.speed
        xr, yr, psi = x
        return np.array([-v + v * np.cos(psi) + u[0] * yr, v * np.sin(psi) - u[0] * xr, d[0] - u[0]])
    if name in ("integrator1d", "reach_integrator1d"):
        return np.array([u[0] + d[0]])
    if name == "dubins_goal3d":
        return np.array([system.speed * np.cos(x[2]) + d[0], system.speed * np.sin(x[2]) + d[1], u[0]])
    if name == "double_integrator_goal4d":
        return np.array([x[2], x[3], u[0] + d[0], u[1] + d[1]])
    if name == "point2d":
        return np.asarray(u) + np.asarray(d)
    if name == "double_integrator2d":
        return np.array([x[1], u[0] + d[0]])
    if name in ("quadrotor13d", "quadrotor13d_goal"):
        q, v, w = x[3:7], x[7:10], x[10:13]
        qw, qx, qy, qz = q
        # q (x) (0, w) written out by components.
        qdot = 0.5 * np.array([-qx * w[0] - qy * w[1] - qz * w[2],
                               qw * w[0] + qy * w[2] - qz * w[1],
                               qw * w[1] + qz * w[0] - qx * w[2],
                               qw * w[2] + qx * w[1] - qy * w[0]])
        thrust_dir = np.array([2 * (qw * qy + qx * qz), 2 * (qy * qz - qw * qx), 1 - 2 * qx**2 - 2 * qy**2])
        vdot = u[0] * thrust_dir + np.array([0, 0, -9.8]) + d[:3]
        wdot = np.array([u[1] - 5 / 9 * w[1] * w[2], u[2] + 5 / 9 * w[0] * w[2], u[3]]) + d[3:]
        return np.concatenate([v, qdot, vdot, wdot])
    if name == "drone20d":
        def drone(s, a):
            return np.array([s[1], 9.81 * np.tan(s[2]) - 0.3 * s[1], s[3] - 4.5 * s[2], -20 * s[2] + 18 * 0.15 * a[0],
                             s[5], 9.81 * np.tan(s[6]) - 0.3 * s[5], s[7] - 4.5 * s[6], -20 * s[6] + 18 * 0.15 * a[1],
                             s[9], 0.83 * 14 * a[2] - 9.81])
        return np.concatenate([drone(x[:10], u), drone(x[10:], d)])
    raise KeyError(name)


def test_every_system_has_a_reference():
    for name in ALL:
        s = make_system(name)
        reference_dynamics(name, s, np.zeros(s.state_dim), np.zeros(s.control_dim), np.zeros(s.disturbance_dim))


@pytest.mark.parametrize("name", ALL)
def test_dynamics_and_g_w_match_reference(name):
    system = make_system(name)
    xs = np.asarray(system.sample_states(jax.random.PRNGKey(3), 20))
    us = np.asarray(system.control_set.sample(jax.random.PRNGKey(4), (20,)))
    ds = np.asarray(system.disturbance_set.sample(jax.random.PRNGKey(5), (20,)))
    for x, u, d in zip(xs, us, ds):
        ref = reference_dynamics(name, system, x, u, d)
        np.testing.assert_allclose(system.dynamics(x, u, d), ref, rtol=1e-5, atol=1e-5)
        # g and w are the input Jacobians of the full dynamics (central differences; exact for affine inputs).
        e_u = np.eye(system.control_dim)
        g_fd = np.stack([(reference_dynamics(name, system, x, u + e, d) - reference_dynamics(name, system, x, u - e, d)) / 2
                         for e in e_u], axis=1)
        e_d = np.eye(system.disturbance_dim)
        w_fd = np.stack([(reference_dynamics(name, system, x, u, d + e) - reference_dynamics(name, system, x, u, d - e)) / 2
                         for e in e_d], axis=1)
        np.testing.assert_allclose(system.g(x), g_fd, atol=1e-5)
        np.testing.assert_allclose(system.w(x), w_fd, atol=1e-5)


def _car_arc(s0, turn, v, t):
    """Closed-form Dubins arc with constant turn rate."""
    x, y, th = s0
    if abs(turn) < 1e-12:
        return np.array([x + v * t * np.cos(th), y + v * t * np.sin(th), th])
    th1 = th + turn * t
    return np.array([x + v / turn * (np.sin(th1) - np.sin(th)), y - v / turn * (np.cos(th1) - np.cos(th)), th1])


def _random_games(system, seed, n=10):
    """(x0, u, d, traj) with traj(t) the exact 6D state after t seconds of constant turn rates (float64)."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        x0 = np.asarray(system.sampling_box.sample(jax.random.PRNGKey(rng.integers(1 << 30)), (), jnp.float64))
        u, d = rng.uniform(-1.9, 1.9, 2)
        yield x0, u, d, (lambda t, x0=x0, u=u, d=d:
                         np.concatenate([_car_arc(x0[:3], u, 0.5, t), _car_arc(x0[3:], d, 0.5, t)]))


def test_dubins_dynamics_match_finite_differences_of_exact_arcs():
    system = Dubins6D()
    h = 1e-5
    with enable_x64():
        for x0, u, d, traj in _random_games(system, 0):
            fd = (traj(h) - traj(-h)) / (2 * h)
            np.testing.assert_allclose(system.dynamics(jnp.asarray(x0), jnp.array([u]), jnp.array([d])), fd, atol=1e-7)


def test_relative_reduction_is_exact():
    """d/dt relative_pose(x6(t)) along exact 6D arcs equals the 3D relative dynamics."""
    full = Dubins6D(arena=None)
    rel = DubinsRelative3D()
    h = 1e-5
    with enable_x64():
        for x0, u, d, traj in _random_games(full, 1):
            r = lambda t: np.asarray(relative_pose(jnp.asarray(traj(t))))
            fd = (r(h) - r(-h)) / (2 * h)
            fd[2] = wrap_angle(fd[2] * 2 * h) / (2 * h)
            got = rel.dynamics(jnp.asarray(r(0.0)), jnp.array([u]), jnp.array([d]))
            np.testing.assert_allclose(got, fd, atol=1e-6)
            assert float(rel.boundary(jnp.asarray(r(0.0)))) == pytest.approx(float(full.boundary(jnp.asarray(x0))), abs=1e-9)


def test_relative_pose_invariant_to_rigid_motion():
    rng = np.random.default_rng(2)
    for _ in range(20):
        x = rng.uniform([-3, -2, -np.pi] * 2, [3, 2, np.pi] * 2)
        a = rng.uniform(-np.pi, np.pi)
        t = rng.uniform(-5, 5, 2)
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        moved = x.copy()
        moved[0:2] = R @ x[0:2] + t
        moved[3:5] = R @ x[3:5] + t
        moved[2] += a
        moved[5] += a
        np.testing.assert_allclose(relative_pose(jnp.asarray(moved)), relative_pose(jnp.asarray(x)), atol=1e-4)


def test_dubins_boundary_signs():
    s = Dubins6D()
    # Far apart in the arena centre: safe, limited by the walls (evader 2 m from y walls).
    x = jnp.array([0.0, 0.0, 0.0, 2.5, 0.0, 0.0])
    assert float(s.boundary(x)) == pytest.approx(min(2.5 - 0.36, 2.0), abs=1e-5)
    # Within the capture radius: failure.
    assert float(s.boundary(jnp.array([0.0, 0.0, 0.0, 0.3, 0.0, 1.0]))) < 0
    # Evader outside the arena: failure; pursuer outside the arena: no effect.
    assert float(s.boundary(jnp.array([3.2, 0.0, 0.0, -2.0, 0.0, 0.0]))) < 0
    far = jnp.array([0.0, 0.0, 0.0, 10.0, 0.0, 0.0])
    assert float(s.boundary(far)) == pytest.approx(2.0, abs=1e-5)
    assert float(make_system("dubins6d_nowalls").boundary(far)) == pytest.approx(10.0 - 0.36, abs=1e-5)
    # Composition: the evader's input moves only the evader, the pursuer's only the pursuer.
    g, w = np.asarray(s.g(x)), np.asarray(s.w(x))
    np.testing.assert_array_equal(g[3:], 0)
    np.testing.assert_array_equal(w[:3], 0)


@pytest.mark.parametrize("name", ALL)
def test_project_wraps_angles_and_encoding_is_periodic(name):
    s = make_system(name)
    x = np.asarray(s.sample_states(jax.random.PRNGKey(11), 50))
    shifted = x.copy()
    for i in s.angle_dims:
        shifted[:, i] += 2 * np.pi * np.random.default_rng(0).integers(-3, 4, size=len(x))
    proj = np.asarray(jax.vmap(s.project)(jnp.asarray(shifted)))
    np.testing.assert_allclose(proj, x, atol=1e-4)
    for i in s.angle_dims:
        assert np.all(proj[:, i] >= -np.pi) and np.all(proj[:, i] < np.pi)
    enc = np.asarray(jax.vmap(s.encode)(jnp.asarray(x)))
    enc_shift = np.asarray(jax.vmap(s.encode)(jnp.asarray(shifted)))
    assert enc.shape == (50, s.encoding_dim)
    np.testing.assert_allclose(enc, enc_shift, atol=1e-4)
    n_lin = s.state_dim - len(s.angle_dims)
    assert np.all(np.abs(enc[:, :n_lin]) <= 1 + 1e-6)
    assert np.all(np.abs(enc[:, n_lin:]) <= 1 + 1e-6)


def test_wrap_angle_range():
    a = jnp.linspace(-20, 20, 1001)
    w = np.asarray(wrap_angle(a))
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    np.testing.assert_allclose(np.sin(w), np.sin(np.asarray(a)), atol=1e-5)


def test_make_system_errors_name_allowed_values():
    with pytest.raises(ValueError, match="unknown system 'dubins7d'.*allowed: .*dubins6d"):
        make_system("dubins7d")
    with pytest.raises(ValueError, match="unknown parameter 'sped'.*allowed: speed"):
        make_system("dubins6d", sped=0.6)
    with pytest.raises(ValueError, match="speed must be > 0"):
        make_system("dubins6d", speed=-1.0)
