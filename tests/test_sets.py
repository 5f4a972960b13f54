import jax
import jax.numpy as jnp
import numpy as np
import pytest

from madr.sets import Ball, Box


def test_box_extreme_point_matches_brute_force():
    box = Box([-1.0, 0.5, -2.0], [2.0, 1.5, -1.0])
    # Dense grid over the box: the maximiser of a linear function is a vertex.
    axes = [np.linspace(lo, hi, 21) for lo, hi in zip(box.lo, box.hi)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    dirs = np.asarray(jax.random.normal(jax.random.PRNGKey(0), (50, 3)))
    ext = np.asarray(box.extreme_point(dirs))
    brute = (dirs @ grid.T).max(axis=1)
    np.testing.assert_allclose((dirs * ext).sum(-1), brute, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(box.support(dirs), brute, rtol=1e-6, atol=1e-6)


def test_box_sample_clip_contains():
    box = Box([-1.0, 0.0], [1.0, 4.0])
    s = np.asarray(box.sample(jax.random.PRNGKey(1), (20000,)))
    assert s.shape == (20000, 2)
    assert bool(jnp.all(box.contains(s)))
    np.testing.assert_allclose(s.mean(0), box.center, atol=0.05)
    np.testing.assert_allclose(s.std(0), (box.hi - box.lo) / np.sqrt(12), rtol=0.03)
    a = np.array([[5.0, -3.0], [0.2, 2.0]])
    c = np.asarray(box.clip(a))
    np.testing.assert_allclose(c, [[1.0, 0.0], [0.2, 2.0]])
    np.testing.assert_allclose(box.clip(c), c)


def test_ball_extreme_point_matches_brute_force():
    ball = Ball([0.5, -1.0], 2.0)
    theta = np.linspace(0, 2 * np.pi, 20001)
    boundary = ball.center + 2.0 * np.stack([np.cos(theta), np.sin(theta)], -1)
    interior = np.asarray(ball.sample(jax.random.PRNGKey(2), (5000,)))
    pts = np.concatenate([boundary, interior])
    dirs = np.asarray(jax.random.normal(jax.random.PRNGKey(3), (40, 2)))
    ext = np.asarray(ball.extreme_point(dirs))
    brute = (dirs @ pts.T).max(axis=1)
    got = (dirs * ext).sum(-1)
    assert np.all(got >= brute - 1e-5)
    np.testing.assert_allclose(got, brute, rtol=1e-5, atol=1e-5)
    assert bool(jnp.all(ball.contains(ext)))


def test_ball_zero_direction_and_gradient_are_finite():
    ball = Ball([0.0, 0.0, 0.0], 1.0)
    np.testing.assert_allclose(ball.extreme_point(jnp.zeros(3)), np.zeros(3))
    g = jax.grad(lambda p: ball.support(p))(jnp.zeros(3))
    assert bool(jnp.all(jnp.isfinite(g)))


def test_ball_sample_is_uniform_in_volume_and_clip_projects():
    ball = Ball([1.0, 1.0, 1.0], 0.5)
    s = np.asarray(ball.sample(jax.random.PRNGKey(4), (40000,)))
    r = np.linalg.norm(s - ball.center, axis=-1)
    assert r.max() <= 0.5 + 1e-6
    # In 3D, P(r < R/2) = 1/8 for a uniform ball.
    assert abs((r < 0.25).mean() - 0.125) < 0.01
    far = np.array([[3.0, 1.0, 1.0]])
    np.testing.assert_allclose(ball.clip(far), [[1.5, 1.0, 1.0]], atol=1e-6)
    inside = np.array([[1.1, 1.0, 0.9]])
    np.testing.assert_allclose(ball.clip(inside), inside)


def test_set_validation_errors():
    with pytest.raises(ValueError, match="lo <= hi"):
        Box([1.0], [0.0])
    with pytest.raises(ValueError, match="same length"):
        Box([0.0, 0.0], [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="radius must be >= 0"):
        Ball([0.0], -1.0)
    with pytest.raises(ValueError, match="finite"):
        Box([0.0], [np.inf])
