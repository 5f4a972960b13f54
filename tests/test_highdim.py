"""13D quadrotor and 20D drones: quaternion kinematics, thrust axis, clearance and capture geometry."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import enable_x64

from madr.mpc import integrate
from madr.systems import Drone20D, Quadrotor13D, b3, quat_multiply, rotation_matrix


def _unit(v):
    return v / np.linalg.norm(v)


def test_quaternion_kinematics_keep_the_norm_and_match_a_finite_rotation():
    s = Quadrotor13D()
    rng = np.random.default_rng(0)
    with enable_x64():
        for _ in range(10):
            q0 = _unit(rng.normal(size=4))
            w = rng.uniform(-3, 3, 3)
            x = np.zeros(13)
            x[3:7], x[10:13] = q0, w
            qdot = np.asarray(s.f(jnp.asarray(x)))[3:7]
            assert abs(q0 @ qdot) < 1e-12  # d/dt |q|^2 = 2 q . q' = 0
            # Constant body rate: q(t) = q0 (x) (cos(|w| t / 2), sin(|w| t / 2) w / |w|).
            h = 1e-6
            ang = np.linalg.norm(w)
            step = lambda t: np.asarray(quat_multiply(jnp.asarray(q0), jnp.asarray(
                np.r_[np.cos(ang * t / 2), np.sin(ang * t / 2) * w / ang])))
            np.testing.assert_allclose((step(h) - step(-h)) / (2 * h), qdot, atol=1e-8)
    # With w' = 0 (rate about one axis, no gyroscopic term) RK4 + project keeps a unit quaternion and the angle.
    x = jnp.zeros(13).at[3].set(1.0).at[12].set(2.0)
    for _ in range(50):
        x = integrate(s, x, jnp.zeros(4), jnp.zeros(6), 0.02)
    assert float(jnp.linalg.norm(x[3:7])) == pytest.approx(1.0, abs=1e-6)
    assert float(2 * jnp.arctan2(x[6], x[3])) == pytest.approx(2.0, abs=1e-4)


def test_b3_is_the_third_column_of_the_rotation_matrix():
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = jnp.asarray(_unit(rng.normal(size=4)))
        R = np.asarray(rotation_matrix(q))
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-5)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-5)
        np.testing.assert_allclose(np.asarray(b3(q)), R[:, 2], atol=1e-6)
        # R rotates vectors like q (x) (0, v) (x) q*.
        v = rng.normal(size=3)
        conj = q * jnp.array([1, -1, -1, -1])
        rv = quat_multiply(quat_multiply(q, jnp.r_[0.0, v]), conj)[1:]
        np.testing.assert_allclose(np.asarray(rv), R @ v, atol=1e-5)


def test_quadrotor_flight_envelope_is_the_min_of_its_parts():
    """With speed and altitude limits, l is the smallest of clearance, speed margin and altitude margin (brute
    force over sampled states), the reference l where both margins are slack, and every safe state is in the
    sampling box; limits outside the box are refused."""
    plain, env = Quadrotor13D(), Quadrotor13D(speed_limit=4.0, altitude_limit=2.0)
    x = np.asarray(env.sample_states(jax.random.PRNGKey(3), 4096))
    clear = np.asarray(plain.batch_boundary(jnp.asarray(x)))
    want = np.minimum(clear, np.minimum(4.0 - np.linalg.norm(x[:, 7:10], axis=1), 2.0 - np.abs(x[:, 2])))
    got = np.asarray(env.batch_boundary(jnp.asarray(x)))
    np.testing.assert_allclose(got, want, atol=1e-5)
    assert (got < clear - 1e-3).any() and (got == clear).any()
    safe = x[got > 0]
    assert len(safe) and np.all(np.linalg.norm(safe[:, 7:10], axis=1) < 4.0) and np.all(np.abs(safe[:, 2]) < 2.0)
    assert Quadrotor13D(speed_limit=5.0).speed_limit == 5.0 and plain.speed_limit is None
    with pytest.raises(ValueError, match=r"speed_limit must be in \(0, 5\] m/s"):
        Quadrotor13D(speed_limit=6.0)
    with pytest.raises(ValueError, match=r"altitude_limit must be in \(0, 3\] m"):
        Quadrotor13D(altitude_limit=0.0)


def test_quadrotor_clearance_and_encoding():
    s = Quadrotor13D()
    level = np.zeros(13)
    level[3] = 1.0
    level[0] = 2.0
    assert float(s.boundary(jnp.asarray(level))) == pytest.approx(2.0 - 0.5 - 0.17, abs=1e-5)
    # Tilted 90 deg about the radial axis x: the disk's support towards the pillar is still the full radius;
    # tilted 90 deg about y (disk plane vertical, containing y and z): its x-extent vanishes.
    about_x, about_y = level.copy(), level.copy()
    about_x[3:7] = [np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0]
    about_y[3:7] = [np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0]
    assert float(s.boundary(jnp.asarray(about_x))) == pytest.approx(2.0 - 0.5 - 0.17, abs=1e-4)
    assert float(s.boundary(jnp.asarray(about_y))) == pytest.approx(2.0 - 0.5, abs=2e-3)
    # On the pillar axis: finite value and gradient (the guarded 0/0).
    axis = level.copy()
    axis[0] = 0.0
    assert np.isfinite(float(s.boundary(jnp.asarray(axis))))
    assert np.all(np.isfinite(np.asarray(jax.grad(s.boundary)(jnp.asarray(axis)))))
    # q and -q are the same attitude: same l and same network input.
    x = np.asarray(s.sample_states(jax.random.PRNGKey(0), 8))
    flipped = x.copy()
    flipped[:, 3:7] *= -1
    np.testing.assert_allclose(s.batch_boundary(jnp.asarray(x)), s.batch_boundary(jnp.asarray(flipped)), atol=1e-6)
    np.testing.assert_allclose(jax.vmap(s.encode)(jnp.asarray(x)), jax.vmap(s.encode)(jnp.asarray(flipped)), atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(x[:, 3:7], axis=1), 1.0, atol=1e-6)


def _pair(pe, pp):
    return jnp.zeros(20).at[jnp.array([0, 4, 8])].set(jnp.asarray(pe, jnp.float32)).at[
        jnp.array([10, 14, 18])].set(jnp.asarray(pp, jnp.float32))


def test_drone_downwash_capture_geometry():
    s = Drone20D()
    cap = lambda pe, pp: float(s.capture_distance(*s.split(_pair(pe, pp))))
    # Below the pursuer the set reaches 0.75 m down; above it only the 0.25 m ball.
    assert cap([0, 0, 1.0], [0, 0, 1.6]) < 0          # 0.6 m below: inside the downwash
    assert cap([0, 0, 1.6], [0, 0, 1.0]) > 0          # 0.6 m above: free
    assert cap([0, 0, 1.0 - 0.75], [0, 0, 1.0]) == pytest.approx(0.0, abs=1e-5)
    assert cap([0, 0, 1.25], [0, 0, 1.0]) == pytest.approx(0.0, abs=1e-5)
    assert cap([0.25, 0, 1.0], [0, 0, 1.0]) == pytest.approx(0.0, abs=1e-5)
    assert cap([1.0, 0, 1.0], [0, 0, 1.0]) == pytest.approx(0.75, abs=1e-5)
    # Continuous with a continuous derivative across r_z = 0.
    f = lambda z: s.capture_distance(*s.split(_pair(jnp.stack([0.6, 0.0, 1.0 + z]), [0, 0, 1.0])))
    assert float(f(1e-4)) == pytest.approx(float(f(-1e-4)), abs=1e-6)
    assert float(jax.grad(f)(1e-4)) == pytest.approx(float(jax.grad(f)(-1e-4)), abs=1e-3)
    # The arena binds the evader only.
    x = _pair([3.9, 0, 1.0], [0, 0, 1.0])
    assert float(s.boundary(x)) == pytest.approx(0.1, abs=1e-5)
    assert float(s.boundary(_pair([0, 0, 1.0], [6.0, 0, 1.0]))) == pytest.approx(0.8, abs=1e-5)  # floor at 0.2 m


def test_drone_near_starts_are_contested_by_the_pursuer_not_the_walls():
    from madr.evaluate.matchup import initial_states, protocol_text

    s = Drone20D()
    calls = []

    def value(xs):  # any value of full states; here the capture margin itself, a 0-second "value"
        calls.append(len(xs))
        return np.asarray(jax.vmap(lambda x: s.capture_distance(*s.split(x)))(xs))

    x0, protocol = initial_states(s, "near", n=40, seed=3, value=value)
    assert protocol == "near" and x0.shape == (40, 20)
    xe, xp = jax.vmap(s.split)(jnp.asarray(x0))
    capture = np.asarray(jax.vmap(s.capture_distance)(xe, xp))
    walls = np.asarray(jax.vmap(s.arena_distance)(xe))
    pursuer_walls = np.asarray(jax.vmap(lambda p: s.arena_distance(p))(xp))  # the same box bounds the pursuer
    assert np.all((capture > 0) & (capture < 0.1)) and np.all(capture <= walls - s.near_wall)
    assert np.all(pursuer_walls >= 0)
    assert calls and set(calls) == {50 * 40}  # one batch shape for the value: a jitted value compiles once
    np.testing.assert_array_equal(x0, initial_states(s, "near", n=40, seed=3, value=value)[0])  # a seed fixes them
    assert "downwash" in protocol_text(s, "near") and "arena" in protocol_text(s, "random")
    with pytest.raises(ValueError, match="need a value"):
        initial_states(s, "near", n=4)


def test_drone_project_clips_rates_angles_and_speeds():
    s = Drone20D()
    x = jnp.asarray(np.tile([0, 5.0, 1.0, -7.0, 0, -3.0, -0.5, 3.0, 1.0, 9.0], 2))
    p = np.asarray(s.project(x))
    np.testing.assert_allclose(p[:10], [0, 2.0, 0.3, -2.0, 0, -2.0, -0.3, 2.0, 1.0, 2.0])
    np.testing.assert_allclose(p[10:], p[:10])


def test_presets_for_high_dimensional_systems_validate():
    from madr.training.config import load_preset

    for system in ("quadrotor13d", "drone20d"):
        quick, paper = load_preset(system, "quick"), load_preset(system, "paper")
        assert (paper.model.width, paper.model.depth, paper.train.batch_size, paper.train.lr) == (512, 3, 65536, 2e-5)
        assert quick.train.steps <= 10_000
    assert load_preset("quadrotor13d", "paper").train.steps == 110_000
    assert load_preset("quadrotor13d", "paper").mpc.dataset_size == 10_000
    assert load_preset("drone20d", "paper").train.steps == 250_000
    assert load_preset("drone20d", "paper").mpc.dataset_size == 30_000
