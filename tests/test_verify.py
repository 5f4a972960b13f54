"""Scenario bound arithmetic against brute-force binomial sums, and certificates on a closed-form game."""
import math
from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from madr import policies as P
from madr.evaluate import scenario as S
from madr.evaluate.verify import certify, choose_level
from madr.systems import Integrator1D


def brute_cdf(k, n, p):
    """Exact P(Bin(n, p) <= k) in rational arithmetic."""
    p = Fraction(p)
    return float(sum(math.comb(n, i) * p**i * (1 - p) ** (n - i) for i in range(k + 1)))


@pytest.mark.parametrize("n,k,p", [(10, 0, 0.1), (10, 3, 0.25), (50, 7, 0.05), (200, 0, 0.01), (300, 12, 0.02),
                                   (1000, 40, 0.03), (25, 24, 0.9)])
def test_binomial_cdf_matches_brute_force(n, k, p):
    assert S.binomial_cdf(k, n, p) == pytest.approx(brute_cdf(k, n, p), rel=1e-10, abs=1e-300)


@pytest.mark.parametrize("n,k,beta", [(100, 0, 1e-3), (100, 5, 1e-3), (1000, 10, 1e-6), (500, 50, 0.05),
                                      (30_000, 3, 1e-10), (2000, 0, 1e-10)])
def test_epsilon_solves_the_tail_equation(n, k, beta):
    eps = S.scenario_epsilon(n, k, beta)
    # At eps the exact tail is (just) at most beta; a hair below it, the tail exceeds beta.
    if n <= 2000:
        assert brute_cdf(k, n, eps) <= beta * (1 + 1e-9)
        assert brute_cdf(k, n, eps * (1 - 1e-6)) > beta
    assert S.binomial_cdf(k, n, eps) == pytest.approx(beta, rel=1e-6)


def test_epsilon_closed_form_k0_and_monotone():
    assert S.scenario_epsilon(1000, 0, 1e-6) == pytest.approx(1 - 1e-6 ** (1 / 1000), rel=1e-12)
    eps = [S.scenario_epsilon(5000, k, 1e-6) for k in range(0, 30, 3)]
    assert all(a < b for a, b in zip(eps, eps[1:]))
    assert S.scenario_epsilon(5000, 10, 1e-9) > S.scenario_epsilon(5000, 10, 1e-3)


def test_min_samples_and_max_violations():
    n = S.min_samples(1e-3, 1e-10)
    assert S.scenario_epsilon(n, 0, 1e-10) <= 1e-3 < S.scenario_epsilon(n - 1, 0, 1e-10)
    assert n == 23015
    kmax = S.max_violations(100_000, 1e-3, 1e-10)
    assert S.scenario_epsilon(100_000, kmax, 1e-10) <= 1e-3 < S.scenario_epsilon(100_000, kmax + 1, 1e-10)
    assert S.max_violations(1000, 1e-3, 1e-10) == -1


@pytest.mark.parametrize("bad", [dict(n=0, k=0, beta=0.1), dict(n=10, k=11, beta=0.1), dict(n=10, k=1, beta=1.0)])
def test_bad_arguments(bad):
    with pytest.raises(ValueError):
        S.scenario_epsilon(**bad)


def test_choose_level_excludes_the_violations():
    v = np.array([0.01, 0.02, 0.03, 0.5, 0.6, 0.7])
    bad = np.array([True, False, True, False, False, False])
    assert choose_level(v, bad, 0.0, 100, 0) == pytest.approx(np.nextafter(0.03, 1))
    assert choose_level(v, np.zeros(6, bool), 0.0, 100, 0) == 0.0


def _players(system, shift):
    value = lambda x, tau: system.exact_value(x, tau) + shift
    grad = jax.grad(value)
    T = system.horizon
    g = lambda xs, t: jax.vmap(lambda x: grad(x, jnp.clip(T - t, 0.0, T)))(xs)
    u = P.gradient_policy(system, g, "evader")
    d = P.gradient_policy(system, g, "pursuer")
    return (lambda xs: jax.vmap(lambda x: value(x, T))(xs)), u, d


@pytest.mark.parametrize("shift", [0.0, 0.2])
def test_certificate_removes_false_safe_states(shift):
    """Exact value: delta ~ 0. Shifted up by 0.2: delta ~ 0.2, and the certified set has no false-safe states."""
    system = Integrator1D(u_max=0.5, d_max=1.0, radius=0.5, horizon=1.0, extent=2.0)
    vb, u, d = _players(system, shift)
    out = certify(system, vb, u, d, epsilon=0.01, beta=1e-6, n=3000, dt=0.05, chunk=3000, volume_samples=20_000,
                  progress=False)
    assert out["certified"] and out["epsilon_hat"] <= 0.01
    xs = np.linspace(-2, 2, 40_001)[:, None].astype(np.float32)
    v_true = np.asarray(system.exact_value(jnp.asarray(xs), 1.0))
    learned = np.asarray(vb(jnp.asarray(xs)))
    false_safe_raw = np.mean((learned >= 0) & (v_true <= 0))
    false_safe_cert = np.mean((learned >= out["delta"]) & (v_true <= 0))
    if shift == 0.0:
        assert out["delta"] < 1e-3 and out["k"] == 0
        assert out["certified_volume"] == pytest.approx(out["uncorrected_volume"], abs=1e-3)
    else:
        assert false_safe_raw > 0.05
        assert 0.19 <= out["delta"] <= 0.2 + 1e-6
        assert false_safe_cert < 1e-3
        assert out["certified_volume"] < out["uncorrected_volume"]


def test_too_few_samples_names_the_n_needed():
    system = Integrator1D()
    vb, u, d = _players(system, 0.0)
    with pytest.raises(ValueError, match=r"need n >= 23015"):
        certify(system, vb, u, d, epsilon=1e-3, beta=1e-10, n=1000, attempts=1, progress=False)
    with pytest.raises(ValueError, match="epsilon must be in"):
        certify(system, vb, u, d, epsilon=1.5, progress=False)


def test_a_failed_test_never_reads_as_a_certified_share(tmp_path):
    """The printed certificate calls the share above delta certified only when the test passed."""
    from madr.evaluate.certificate import Certificate

    system = Integrator1D(u_max=0.5, d_max=1.0, radius=0.5, horizon=1.0, extent=2.0)
    vb, u, d = _players(system, 0.2)
    out = certify(system, vb, u, d, epsilon=0.01, beta=1e-6, n=3000, dt=0.05, chunk=3000, volume_samples=20_000,
                  progress=False)
    passed = Certificate(tmp_path, "t", {**out, "guarantee": "g", "figure": None}).to_markdown()
    failed = Certificate(tmp_path, "t", {**out, "certified": False, "guarantee": "g", "figure": None}).to_markdown()
    assert "box share, certified V >= delta" in passed and "NOT certified" not in passed
    assert "box share, V >= delta (NOT certified)" in failed and "certified V >= delta" not in failed
