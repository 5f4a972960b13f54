"""Safety filters: the projection is the constrained minimiser, the constraint holds, nominal is kept when safe."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from madr.filters import least_restrictive, minimal_change, project_halfspace
from madr.sets import Ball, Box
from madr.simulate import simulate
from madr.systems import Integrator1D, Point2D, make_system


def _brute(u0, a, b, s, key, m=200_000):
    cand = np.asarray(s.sample(key, (m,)))
    ok = cand @ a >= b
    if not ok.any():
        return None
    return np.min(np.linalg.norm(cand[ok] - u0, axis=1))


@pytest.mark.parametrize("s", [Box([-1.0, -2.0], [1.0, 0.5]), Box([-1, -1, -1], [1, 1, 1]), Ball([0.2, -0.1], 1.0),
                               Ball([0.0, 0.0, 0.0], 2.0)])
def test_projection_is_feasible_and_nearest(s):
    rng = np.random.default_rng(0)
    proj = jax.jit(lambda u0, a, b: project_halfspace(u0, a, b, s))
    for trial in range(12):
        u0 = rng.uniform(-2.5, 2.5, s.dim).astype(np.float32)
        a = rng.normal(size=s.dim).astype(np.float32)
        b = np.float32(rng.uniform(-1, 1.5))
        u = np.asarray(proj(jnp.asarray(u0), jnp.asarray(a), b))
        best = _brute(np.asarray(s.clip(u0)) if isinstance(s, Box) else u0, a, b, s, jax.random.PRNGKey(trial))
        support = float(s.support(jnp.asarray(a)))
        assert bool(s.contains(u, atol=1e-5))
        if support < b:  # no input meets it: the filter plays argmax a . u
            assert best is None or best > 0
            assert a @ u == pytest.approx(support, abs=1e-4)
            continue
        assert a @ u >= b - 1e-4
        ref = np.asarray(s.clip(u0)) if isinstance(s, Box) else u0
        assert np.linalg.norm(u - ref) <= best + 1e-3


def test_projection_keeps_feasible_input():
    s = Box([-1.0, -1.0], [1.0, 1.0])
    u0 = jnp.array([0.3, -0.2])
    assert np.allclose(project_halfspace(u0, jnp.array([1.0, 0.0]), -1.0, s), u0)
    ball = Ball([0.0, 0.0], 1.0)
    assert np.allclose(project_halfspace(u0, jnp.array([0.0, 1.0]), -0.5, ball), u0)


def _stronger_control():
    """u stronger than d: V(x, tau) = l(x) = |x| - r for every tau (player I can always hold its distance)."""
    system = Integrator1D(u_max=1.0, d_max=0.5, radius=0.5, horizon=1.0)
    value = lambda x, tau: jnp.abs(x[0]) - system.radius
    towards = lambda xs, t: -jnp.sign(xs) * 1.0  # nominal: drive into the failure set
    return system, value, towards


def test_least_restrictive_switches_at_the_threshold():
    system, value, nominal = _stronger_control()
    f = least_restrictive(system, value, nominal, threshold=0.1)
    xs = jnp.array([[1.0], [-0.55], [0.58], [-2.0]])
    u, hit = f.decide(xs, 0.0)
    assert np.array_equal(np.asarray(hit), [False, True, True, False])
    assert np.allclose(np.asarray(u)[:, 0], [-1.0, -1.0, 1.0, 1.0])  # nominal, u* (away), u* (away), nominal


def test_minimal_change_constraint_holds_and_nominal_kept_when_safe():
    system, value, nominal = _stronger_control()
    rate = 2.0
    f = minimal_change(system, value, nominal, rate=rate)
    xs = jnp.linspace(-2.0, 2.0, 401)[:, None]
    xs = xs[jnp.abs(xs[:, 0]) > 0.51]
    u, hit = f.decide(xs, 0.0)
    v = np.abs(np.asarray(xs[:, 0])) - 0.5
    # worst-case dV/dt = sign(x) u - d_max
    worst = np.sign(np.asarray(xs[:, 0])) * np.asarray(u[:, 0]) - 0.5
    assert np.all(worst >= -rate * v - 1e-5)
    slack = -1.0 - 0.5 >= -rate * v  # the nominal input already meets the constraint
    assert np.allclose(np.asarray(u[slack, 0]), np.asarray(nominal(xs[slack], 0.0))[:, 0])
    violated = -1.0 - 0.5 < -rate * v - 1e-4
    assert not np.asarray(hit)[slack].any() and np.asarray(hit)[violated].all()


@pytest.mark.parametrize("kind", ["least-restrictive", "minimal-change"])
def test_filters_play_in_simulate_and_keep_the_game_safe(kind):
    system, value, nominal = _stronger_control()
    worst_d = lambda xs, t: -jnp.sign(xs) * system.d_max  # push towards the failure set
    x0 = jnp.array([[1.5], [-1.2], [0.9], [2.0]])
    plain = simulate(system, nominal, worst_d, x0, 2.0, 0.05)
    assert np.all(np.isfinite(plain.failure_time))
    f = (least_restrictive(system, value, nominal, threshold=0.1) if kind == "least-restrictive"
         else minimal_change(system, value, nominal, rate=1.0))
    res = simulate(system, f, worst_d, x0, 2.0, 0.05)
    assert np.all(np.isinf(res.failure_time))


def test_lookahead_checks_the_next_sampled_step():
    """Held for h = 0.1 s, nominal (-1 towards the set) plus d* (-0.5) moves 0.15: at x = 0.62 (V = 0.12) the
    plain switch keeps nominal, the lookahead sees V(0.47) = -0.03 and intervenes; at x = 0.8 both keep it."""
    system, value, nominal = _stronger_control()
    xs = jnp.array([[0.62], [0.8], [-0.62]])
    _, hit_plain = least_restrictive(system, value, nominal, threshold=0.0).decide(xs, 0.0)
    u, hit = least_restrictive(system, value, nominal, threshold=0.0, lookahead=0.1).decide(xs, 0.0)
    assert np.array_equal(np.asarray(hit_plain), [False, False, False])
    assert np.array_equal(np.asarray(hit), [True, False, True])
    assert np.allclose(np.asarray(u)[:, 0], [1.0, -1.0, -1.0])  # u* away from the set, nominal, u* away


def test_lookahead_closes_the_zero_order_hold_gap():
    """At dt = 0.1 s the plain switch at threshold 0 lets one held step cross into the failure set (0.55 ->
    0.40); checking the held step first keeps every game safe, against the worst-case disturbance."""
    system, value, nominal = _stronger_control()
    worst_d = lambda xs, t: -jnp.sign(xs) * system.d_max
    x0 = jnp.array([[1.0], [-1.0], [1.3]])
    plain = simulate(system, least_restrictive(system, value, nominal), worst_d, x0, 2.0, 0.1)
    assert np.all(np.isfinite(plain.failure_time))
    ahead = simulate(system, least_restrictive(system, value, nominal, lookahead=0.1), worst_d, x0, 2.0, 0.1)
    assert np.all(np.isinf(ahead.failure_time))


def test_minimal_change_on_a_ball_input_set():
    """Point2D (Ball inputs) with the exact value: the filtered input meets the rate constraint."""
    system = Point2D(u_max=1.0, d_max=0.5)
    value = lambda x, tau: jnp.sqrt(jnp.sum(x**2) + 1e-12) - system.radius
    nominal = lambda xs, t: -xs / jnp.linalg.norm(xs, axis=1, keepdims=True)
    f = minimal_change(system, value, nominal, rate=1.0)
    xs = jax.random.uniform(jax.random.PRNGKey(0), (200, 2), minval=-2, maxval=2)
    xs = xs[jnp.linalg.norm(xs, axis=1) > 0.55]
    u, _ = f.decide(xs, 0.0)
    r = np.linalg.norm(np.asarray(xs), axis=1)
    radial = np.sum(np.asarray(xs) * np.asarray(u), axis=1) / r
    assert np.all(radial - 0.5 >= -(r - 0.5) - 1e-4)
    assert np.all(np.linalg.norm(np.asarray(u), axis=1) <= 1.0 + 1e-5)


def test_bad_filter_arguments():
    system, value, nominal = _stronger_control()
    with pytest.raises(ValueError, match="rate must be > 0"):
        minimal_change(system, value, nominal, rate=0.0)
    with pytest.raises(ValueError, match="lookahead must be >= 0"):
        least_restrictive(system, value, nominal, lookahead=-0.1)


def test_in_domain_and_domain_exits_before_the_end():
    """A run counts as having left the domain only if it left the sampling box at or before its failure step;
    periodic angles never leave it."""
    from madr.evaluate.filtering import left_domain

    s = make_system("dubins6d")
    centre = np.asarray(s.sampling_box.center, np.float32)
    spun, away = centre.copy(), centre.copy()
    spun[2] = 10.0                               # evader heading, an angle dim
    away[3] = s.sampling_box.hi[3] + 0.1         # pursuer beyond the box in x
    np.testing.assert_array_equal(np.asarray(s.in_domain(np.stack([centre, spun, away]))), [True, True, False])
    xs = np.repeat(centre[None, None], 5, axis=0).repeat(3, axis=1)    # (steps + 1 = 5, B = 3, 6)
    xs[3:, 0] = away                             # run 0 leaves at step 3, never fails
    xs[3:, 1] = away                             # run 1 leaves at step 3 but failed at step 2 (t = 0.2 s)
    xs[4, 2] = away                              # run 2 leaves at step 4 and fails there
    left, exit_t = left_domain(s, xs, np.array([np.inf, 0.2, 0.4]), dt=0.1)
    np.testing.assert_array_equal(left, [True, False, True])
    np.testing.assert_allclose(exit_t, [0.3, 0.3, 0.4])
    assert left_domain(s, xs[:3], np.full(3, np.inf), dt=0.1)[1].tolist() == [np.inf] * 3


@pytest.mark.parametrize("kind", ["least-restrictive", "minimal-change"])
def test_filters_play_u_star_outside_the_domain_they_trust(kind):
    """With ``domain`` a filter keeps the nominal input only where the value is trusted: at x = 1.0 (inside the
    box, V = 0.5, nominal kept) it does, at the same V mirrored outside a box of half-width 0.8 it plays u*."""
    system, value, nominal = _stronger_control()
    inside = lambda x: jnp.abs(x[0]) <= 0.8
    make = (lambda d: least_restrictive(system, value, nominal, threshold=0.1, domain=d)) \
        if kind == "least-restrictive" else (lambda d: minimal_change(system, value, nominal, rate=8.0, domain=d))
    xs = jnp.array([[0.75], [1.0], [-1.0]])
    _, hit_all = make(None).decide(xs, 0.0)
    u, hit = make(inside).decide(xs, 0.0)
    assert not np.asarray(hit_all).any()            # V = 0.25, 0.5, 0.5: every filter keeps the nominal input
    assert np.array_equal(np.asarray(hit), [False, True, True])
    assert np.allclose(np.asarray(u)[:, 0], [-1.0, 1.0, -1.0])  # nominal, then u* away from the failure set
    assert "outside the value's domain" in make(inside).description
    assert "outside" not in make(None).description


def test_dubins_goal_task_nominal_reaches_the_goal_when_its_line_is_clear_and_crashes_when_not():
    """The go-to-goal task is blind to the obstacle: with no wind it arrives when the straight line to the goal
    clears the obstacle (radius 0.75 m), and a start aimed through the obstacle's centre fails."""
    from madr.systems import make_system
    from madr.tasks import task_for

    s = make_system("dubins_goal3d")
    task = task_for(s)
    x0 = np.array([[-2.2, 1.8, np.arctan2(-1.8, 4.2)], [-2.2, 0.0, 0.0]], np.float32)  # line 0.96 m, 0 m off
    res = simulate(s, task.nominal, lambda xs, t: jnp.zeros((xs.shape[0], 2)), x0, task.duration, task.dt)
    reached = task.reached(res.xs).any(axis=0)
    assert reached[0] and np.isinf(res.failure_time[0])
    assert np.isfinite(res.failure_time[1])  # straight into the obstacle at the origin
    assert task.start_states(100, 0).shape == (100, 3)
