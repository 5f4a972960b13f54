"""Sine, network initialisation, exact boundary condition, derivatives, residual signs."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import enable_x64

from madr.pde import hji_residual, pde_loss
from madr.systems import Integrator1D, make_system
from madr.value import SineNetwork, ValueModel, poly_cos, poly_sin, sine


def test_poly_sine_matches_sin_and_its_derivatives():
    z = jnp.linspace(-300.0, 300.0, 200_001, dtype=jnp.float32)
    zd = np.asarray(z, np.float64)
    assert np.abs(np.asarray(poly_sin(z), np.float64) - np.sin(zd)).max() < 5e-7
    assert np.abs(np.asarray(poly_cos(z), np.float64) - np.cos(zd)).max() < 5e-7
    d1 = jax.vmap(jax.grad(poly_sin))(z)
    d2 = jax.vmap(jax.grad(jax.grad(poly_sin)))(z)
    d3 = jax.vmap(jax.grad(jax.grad(jax.grad(poly_sin))))(z)
    np.testing.assert_allclose(d1, np.cos(zd), atol=5e-7)
    np.testing.assert_allclose(d2, -np.sin(zd), atol=5e-7)
    np.testing.assert_allclose(d3, -np.cos(zd), atol=5e-7)
    np.testing.assert_allclose(sine(z, "builtin"), jnp.sin(z))
    with pytest.raises(ValueError, match="sine impl"):
        sine(z, "fast")


def test_network_layout_and_deepreach_init():
    net = SineNetwork(in_dim=9, width=512, depth=3, omega0=30.0)
    params = net.init(jax.random.PRNGKey(0))
    shapes = [W.shape for W, _ in params]
    assert shapes == [(9, 512), (512, 512), (512, 512), (512, 512), (512, 1)]  # four sine layers + head
    W0 = np.asarray(params[0][0])
    assert np.abs(W0).max() <= 1 / 9 and np.abs(W0).max() > 0.9 / 9
    for W, b in params[1:]:
        bound = np.sqrt(6 / W.shape[0]) / 30
        assert np.abs(np.asarray(W)).max() <= bound and np.abs(np.asarray(W)).max() > 0.95 * bound
        assert np.abs(np.asarray(b)).max() <= 1 / np.sqrt(W.shape[0])
    # Uniform: the variance is bound^2 / 3.
    W1 = np.asarray(params[1][0])
    assert W1.var() == pytest.approx((np.sqrt(6 / 512) / 30) ** 2 / 3, rel=0.02)


@pytest.mark.parametrize("name", ["dubins6d", "point2d", "dubins_relative3d"])
def test_exact_boundary_condition(name):
    system = make_system(name)
    model = ValueModel.build(system, width=32, depth=2)
    params = model.init(jax.random.PRNGKey(1))
    xs = system.sample_states(jax.random.PRNGKey(2), 64)
    v0 = model.batch_value(params, xs, jnp.zeros(64))
    np.testing.assert_allclose(v0, system.batch_boundary(xs), atol=1e-6)
    v1 = model.batch_value(params, xs, jnp.full(64, system.horizon))
    assert not np.allclose(v1, v0)


def _assert_grads_match_central_differences(model, params, xs, taus, h=1e-6):
    """``value_and_grads``' dV/dtau and grad_x V against central differences of ``batch_value`` (float64)."""
    _, dtau, dx = model.value_and_grads(params, xs, taus)
    fd_tau = (model.batch_value(params, xs, taus + h) - model.batch_value(params, xs, taus - h)) / (2 * h)
    np.testing.assert_allclose(dtau, fd_tau, rtol=1e-5, atol=1e-6)
    n = xs.shape[1]
    for i in range(n):
        e = jnp.zeros(n).at[i].set(h)
        fd = (model.batch_value(params, xs + e, taus) - model.batch_value(params, xs - e, taus)) / (2 * h)
        np.testing.assert_allclose(dx[:, i], fd, rtol=1e-5, atol=1e-6)


def test_value_and_grads_match_finite_differences():
    system = make_system("dubins6d")
    with enable_x64():
        model = ValueModel.build(system, width=32, depth=2, sine_impl="builtin")
        params = jax.tree_util.tree_map(lambda a: a.astype(jnp.float64), model.init(jax.random.PRNGKey(3)))
        xs = system.sample_states(jax.random.PRNGKey(4), 8, jnp.float64)
        taus = jnp.linspace(0.1, 2.9, 8)
        v, _, _ = model.value_and_grads(params, xs, taus)
        np.testing.assert_allclose(v, model.batch_value(params, xs, taus), rtol=1e-12)
        _assert_grads_match_central_differences(model, params, xs, taus)


def test_boundary_feature_reads_l_and_keeps_the_boundary_condition_and_derivatives():
    """model.boundary_feature: l(x) is the network's last input, V(x, 0) = l(x) still holds exactly, and the
    derivatives (through the l input too) match finite differences."""
    system = make_system("dubins6d")
    with enable_x64():
        model = ValueModel.build(system, width=32, depth=2, sine_impl="builtin", boundary_feature=True)
        params = jax.tree_util.tree_map(lambda a: a.astype(jnp.float64), model.init(jax.random.PRNGKey(3)))
        assert params[0][0].shape == (1 + system.encoding_dim + 1, 32)
        xs = system.sample_states(jax.random.PRNGKey(4), 8, jnp.float64)
        z = jax.vmap(model.network_input)(xs, jnp.full(8, 1.0))
        np.testing.assert_allclose(z[:, -1], system.batch_boundary(xs), rtol=1e-12)
        np.testing.assert_allclose(model.batch_value(params, xs, jnp.zeros(8)), system.batch_boundary(xs), atol=1e-12)
        plain = ValueModel.build(system, width=32, depth=2, sine_impl="builtin")
        assert plain.network.in_dim == model.network.in_dim - 1
        taus = jnp.linspace(0.1, 2.9, 8)
        _assert_grads_match_central_differences(model, params, xs, taus)
        # The network reads the l input: moving it alone moves the output.
        z0 = model.network_input(xs[0], 1.0)
        assert abs(float(model.network.apply(params, z0.at[-1].add(0.1)) - model.network.apply(params, z0))) > 1e-4


def test_reduction_feature_reads_the_relative_pose_and_keeps_the_boundary_condition_and_derivatives():
    """model.reduction_feature: the last inputs are the reduced system's encoding of lift(x) (Dubins: the
    pursuer's pose in the evader's frame, closed form below), equal for two states that differ by a rigid
    motion of both cars; V(x, 0) = l(x) still holds; the derivatives through lift match finite differences."""
    system = make_system("dubins6d")
    with enable_x64():
        model = ValueModel.build(system, width=32, depth=2, sine_impl="builtin", boundary_feature=True,
                                 reduction_feature=True)
        assert model.network.in_dim == 1 + system.encoding_dim + 1 + 4
        assert ValueModel.input_dim(system, True, True) == model.network.in_dim
        params = jax.tree_util.tree_map(lambda a: a.astype(jnp.float64), model.init(jax.random.PRNGKey(3)))
        xs = system.sample_states(jax.random.PRNGKey(4), 8, jnp.float64)
        z = np.asarray(jax.vmap(model.network_input)(xs, jnp.full(8, 1.0)))
        x = np.asarray(xs)
        dx, dy = x[:, 3] - x[:, 0], x[:, 4] - x[:, 1]
        xr = np.cos(x[:, 2]) * dx + np.sin(x[:, 2]) * dy
        yr = -np.sin(x[:, 2]) * dx + np.cos(x[:, 2]) * dy
        psi = x[:, 5] - x[:, 2]
        np.testing.assert_allclose(z[:, -4:], np.stack([xr / 4.0, yr / 4.0, np.sin(psi), np.cos(psi)], 1),
                                   atol=1e-12)
        # A rigid motion of both cars (rotate by a, then shift) leaves the relative inputs unchanged.
        a, shift = 0.7, np.array([0.3, -0.2])
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        moved = x.copy()
        moved[:, 0:2] = x[:, 0:2] @ R.T + shift
        moved[:, 3:5] = x[:, 3:5] @ R.T + shift
        moved[:, [2, 5]] = x[:, [2, 5]] + a
        zm = np.asarray(jax.vmap(model.network_input)(jnp.asarray(moved), jnp.full(8, 1.0)))
        np.testing.assert_allclose(zm[:, -4:], z[:, -4:], atol=1e-12)
        assert np.abs(zm[:, :-5] - z[:, :-5]).max() > 0.1   # the absolute inputs do move
        np.testing.assert_allclose(model.batch_value(params, xs, jnp.zeros(8)), system.batch_boundary(xs), atol=1e-12)
        _assert_grads_match_central_differences(model, params, xs, jnp.linspace(0.1, 2.9, 8))
    with pytest.raises(ValueError, match="quadrotor13d has none"):
        ValueModel.build(make_system("quadrotor13d"), width=8, depth=1, reduction_feature=True)


def _analytic_case(u_max, d_max):
    """Integrator1D values in closed form, away from x = 0 (|x| > rate * tau)."""
    s = Integrator1D(u_max=u_max, d_max=d_max, radius=0.5)
    rate = d_max - u_max
    xs = jnp.concatenate([jnp.linspace(-2.0, -1.2, 20), jnp.linspace(1.2, 2.0, 20)])[:, None]
    taus = jnp.linspace(0.0, 1.0, 40)
    avoid = lambda x, t: jnp.abs(x[0]) - s.radius - max(rate, 0.0) * t     # V = min_s l
    follow = lambda x, t: jnp.abs(x[0]) - s.radius + max(-rate, 0.0) * t   # V = max_s l
    return s, xs, taus, avoid, follow


def _residual(system, objective, fn, xs, taus):
    v = jax.vmap(fn)(xs, taus)
    dtau = jax.vmap(jax.grad(fn, argnums=1))(xs, taus)
    dx = jax.vmap(jax.grad(fn, argnums=0))(xs, taus)
    return np.asarray(hji_residual(system, objective, xs, v, dtau, dx))


@pytest.mark.parametrize("u_max,d_max", [(0.5, 1.0), (1.0, 0.5)])
def test_residual_signs_on_analytic_values(u_max, d_max):
    system, xs, taus, avoid, follow = _analytic_case(u_max, d_max)
    # The true values solve their own variational inequality...
    np.testing.assert_allclose(_residual(system, "avoid", avoid, xs, taus), 0.0, atol=1e-6)
    np.testing.assert_allclose(_residual(system, "follow", follow, xs, taus), 0.0, atol=1e-6)
    # ...and not the other one, except where both coincide (V = l when the min/max is at s = 0).
    if d_max > u_max:  # avoid value shrinks; follow value stays l
        r = _residual(system, "follow", avoid, xs, taus)
        assert np.all(r[taus > 0.05] < -1e-3)      # V < l: the follow VI's min picks V - l < 0
        r = _residual(system, "avoid", follow, xs, taus)
        assert np.all(r > 0.4)                     # dV/dtau - H = 0 - (u - d) > 0
    else:
        r = _residual(system, "avoid", follow, xs, taus)
        assert np.all(r[taus > 0.05] > 1e-3)       # V > l violates the avoid VI
    # A value that decays too fast: max{dV/dtau - H, V - l} = max{-3 - (u - d), -3 tau} < 0.
    fast = lambda x, t: jnp.abs(x[0]) - system.radius - 3.0 * t
    r = _residual(system, "avoid", fast, xs, taus)
    expected = np.maximum(-3.0 - (u_max - d_max), -3.0 * np.asarray(taus))
    np.testing.assert_allclose(r, expected, atol=1e-6)
    assert float(pde_loss(jnp.asarray(r), "l1")) == pytest.approx(np.abs(expected).mean(), rel=1e-5)
    assert float(pde_loss(jnp.asarray(r), "l2")) == pytest.approx((expected**2).mean(), rel=1e-5)


def test_residual_rejects_unknown_objective():
    system, xs, taus, avoid, _ = _analytic_case(0.5, 1.0)
    with pytest.raises(ValueError, match="objective must be one of avoid, follow, reach, reach_avoid"):
        _residual(system, "reach-around", avoid, xs, taus)
    with pytest.raises(ValueError, match="needs a target"):  # integrator1d declares no target
        _residual(system, "reach", avoid, xs, taus)


def test_value_and_its_gradients_are_bit_for_bit_the_formula_stored_runs_were_trained_with():
    """V = l(x) + c tau NN(tau / T, encode(x), l(x)), with l computed once for the input and once for the sum: a
    refactor that shares the two (one V0 node) sums the gradients through l in another order, which changes
    every trained run with a curved l (dubins_goal3d's discs) in its last bits and then its published numbers."""
    system = make_system("dubins_goal3d")
    model = ValueModel.build(system, width=32, depth=2, omega0=10.0, boundary_feature=True, objective="reach_avoid")
    params = model.init(jax.random.PRNGKey(5))
    xs = system.sample_states(jax.random.PRNGKey(6), 256)
    taus = jnp.linspace(0.0, system.horizon, 256)

    def formula(params, x, tau):
        nn = model.network.apply(params, model.network_input(x, tau))
        return model.terminal(x) + model.bc_scale * tau * nn

    v, dtau, dx = jax.jit(model.value_and_grads)(params, xs, taus)
    one = lambda params, x, tau: jax.value_and_grad(formula, argnums=(2, 1))(params, x, tau)
    ref = jax.jit(jax.vmap(one, in_axes=(None, 0, 0)))(params, xs, taus)
    np.testing.assert_array_equal(v, ref[0])
    np.testing.assert_array_equal(dtau, ref[1][0])
    np.testing.assert_array_equal(dx, ref[1][1])
