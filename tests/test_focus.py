"""Putting the work near the zero level set: the sampler's law, the hinge loss, the config fields."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from madr.training import focus, train, load_value
from madr.training.config import ConfigError, config_from_dict
from madr.training.supervision import MPCSupervisor, label_error
from madr.training.trainer import build_model, sample_batch


def test_near_boundary_keeps_the_uniform_share_and_weights_by_exp_abs_v():
    """Closed form: x ~ U(-1, 1), v = |x| - 0.5, so |v| ~ U(0, 0.5). Picks by weight exp(-|v|/b) from a
    pool 20x larger have |v| with density prop. to exp(-|v|/b): P(|v| < 0.1) = (1 - e^-2) / (1 - e^-10)
    for b = 0.05 (uniform: 0.2), and the counts in [0, .05) and [.05, .1) have ratio e."""
    n, share, band = 1000, 0.2, 0.05
    pool = focus.pool_size(n, 20, share)
    assert pool == 200 + 20 * 800
    xs = jax.random.uniform(jax.random.PRNGKey(0), (pool,), minval=-1.0, maxval=1.0)
    v = jnp.abs(xs) - 0.5
    idx = np.asarray(focus.near_boundary(jax.random.PRNGKey(1), v, n, band, share))
    assert idx.shape == (n,) and len(set(idx.tolist())) == n  # without replacement
    np.testing.assert_array_equal(idx[:200], np.arange(200))  # the uniform share, untouched
    a = np.abs(np.asarray(v)[idx[200:]])
    expected = (1 - np.exp(-2)) / (1 - np.exp(-10))
    assert abs(np.mean(a < 0.1) - expected) < 0.04, np.mean(a < 0.1)
    ratio = np.sum(a < 0.05) / np.sum((a >= 0.05) & (a < 0.1))
    assert abs(ratio - np.e) < 0.5, ratio
    # The uniform share is as uniform as the pool: about 20% of it within 0.1 of the boundary.
    assert abs(np.mean(np.abs(np.asarray(v)[idx[:200]]) < 0.1) - 0.2) < 0.08
    with pytest.raises(ValueError, match="too small"):
        focus.near_boundary(jax.random.PRNGKey(1), v[:500], n, band, share)


def test_hinge_label_error_is_zero_inside_the_bracket():
    v = jnp.array([0.0, 0.0, 0.0])
    label = jnp.array([-0.3, 0.0, 0.4])
    np.testing.assert_allclose(label_error(v, label, "control", "regression"), [0.3, 0.0, -0.4])
    # Control labels bound V from above: only V above the label is an error.
    np.testing.assert_allclose(label_error(v, label, "control", "hinge"), [0.3, 0.0, 0.0])
    # Disturbance labels bound V from below: only V below the label is an error.
    np.testing.assert_allclose(label_error(v, label, "disturbance", "hinge"), [0.0, 0.0, -0.4])


def test_boundary_collocation_concentrates_where_the_value_is_small():
    cfg = config_from_dict({"system": "dubins6d", "train": {
        "batch_size": 2048, "collocation": "boundary", "collocation_pool": 8, "collocation_band": 0.05,
        "collocation_uniform_share": 0.25, "curriculum_steps": 10}})
    system, _ = build_model(cfg)
    value = lambda xs, taus: jnp.linalg.norm(xs[:, 3:5] - xs[:, 0:2], axis=1) - 1.0  # closed form, no network
    xs, taus, tau_max = sample_batch(system, cfg.train, jnp.asarray(10), value=value)
    assert xs.shape == (2048, 6) and taus.shape == (2048,) and float(tau_max) == pytest.approx(system.horizon)
    assert float(jnp.min(taus)) >= 0 and float(jnp.max(taus)) <= system.horizon
    near = np.abs(np.asarray(value(xs, taus))) < 0.1
    uni_cfg = config_from_dict({**cfg.to_dict(), "train": {**cfg.to_dict()["train"], "collocation": "uniform"}})
    ux, ut, _ = sample_batch(system, uni_cfg.train, jnp.asarray(10))
    near_uniform = np.abs(np.asarray(value(ux, ut))) < 0.1
    # 3/4 of the batch is picked from 8 candidates each: at most 8 x the uniform share near the boundary.
    assert near.mean() > 4 * near_uniform.mean() and near.mean() < 8 * near_uniform.mean() + 0.05, \
        (near_uniform.mean(), near.mean())
    assert np.all((np.asarray(xs) >= system.sampling_box.lo - 1e-6) & (np.asarray(xs) <= system.sampling_box.hi + 1e-6))


def test_boundary_mpc_starts_have_small_learned_values():
    cfg = config_from_dict({"system": "integrator1d", "method": "madr", "model": {"width": 16, "depth": 2},
                            "mpc": {"dataset_size": 64, "start_states": "boundary", "start_pool": 8,
                                    "start_band": 0.05, "start_uniform_share": 0.25, "dt": 0.05}})
    _, model = build_model(cfg)
    sup = MPCSupervisor(cfg, model)
    params = model.init(jax.random.PRNGKey(0))
    x0, tau0 = sup.starts(params, jax.random.PRNGKey(3), 0.5)
    assert x0.shape == (64, 1) and tau0.shape == (64,)
    steps = np.asarray(tau0) / 0.05
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-4)  # on the dt lattice
    assert float(jnp.max(tau0)) <= 0.5 + 1e-6
    v = np.abs(np.asarray(model.batch_value(params, x0, tau0)))
    from madr.mpc import uniform_starts
    ux, ut = uniform_starts(model.system, jax.random.split(jax.random.PRNGKey(4)), 512, 0.5, 0.05)
    vu = np.abs(np.asarray(model.batch_value(params, ux, ut)))
    assert np.median(v[16:]) < 0.5 * np.median(vu), (np.median(v[16:]), np.median(vu))
    uniform_cfg = config_from_dict({**cfg.to_dict(), "mpc": {**cfg.to_dict()["mpc"], "start_states": "uniform"}})
    assert MPCSupervisor(uniform_cfg, model).starts(params, jax.random.PRNGKey(3), 0.5) is None


def test_time_margin_draws_times_to_go_past_the_horizon():
    """tau ~ U(0, (1 + m) T min(1, k / curriculum_steps)): after the curriculum, a share m / (1 + m) of the
    PDE times lies beyond T (the horizon itself is unchanged); halfway, tau_max = (1 + m) T / 2."""
    m = 0.25
    cfg = config_from_dict({"system": "dubins6d", "train": {"batch_size": 20000, "curriculum_steps": 10,
                                                            "time_margin": m}})
    system, _ = build_model(cfg)
    T = system.horizon
    _, taus, tau_max = sample_batch(system, cfg.train, jnp.asarray(10))
    taus = np.asarray(taus)
    assert float(tau_max) == pytest.approx((1 + m) * T) and system.horizon == T
    assert taus.min() >= 0 and taus.max() <= (1 + m) * T and taus.max() > T + 0.2 * m * T
    assert abs(np.mean(taus > T) - m / (1 + m)) < 0.015
    _, half, half_max = sample_batch(system, cfg.train, jnp.asarray(5))
    assert float(half_max) == pytest.approx((1 + m) * T / 2) and float(jnp.max(half)) <= (1 + m) * T / 2
    plain = config_from_dict({"system": "dubins6d", "train": {"batch_size": 20000, "curriculum_steps": 10}})
    _, taus0, max0 = sample_batch(system, plain.train, jnp.asarray(10))
    assert float(max0) == pytest.approx(T) and float(jnp.max(taus0)) <= T


@pytest.mark.parametrize("field,value,allowed", [
    ("train.collocation", "band", "uniform, boundary"),
    ("train.collocation_band", 0, "positive"),
    ("train.collocation_uniform_share", 1.5, "[0, 1]"),
    ("mpc.start_states", "near", "uniform, boundary"),
    ("mpc.start_pool", 0, ">= 1"),
    ("mpc.label_loss", "l1", "regression, hinge"),
    ("train.time_margin", -0.1, "[0, 1]"),
])
def test_focus_fields_are_validated(field, value, allowed):
    section, name = field.split(".")
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")) as exc:
        config_from_dict({section: {name: value}})
    assert allowed in str(exc.value) and "\n" not in str(exc.value)


def test_focused_madr_trains_deterministically(tmp_path):
    """All three options together on Dubins, tiny: runs, and the same seed gives the same parameters."""
    cfg = config_from_dict({
        "system": "dubins6d", "method": "madr", "model": {"width": 16, "depth": 2, "omega0": 10.0},
        "train": {"steps": 12, "batch_size": 128, "curriculum_steps": 10, "checkpoint_every": 12, "log_every": 4,
                  "collocation": "boundary"},
        "mpc": {"samples": 4, "iterations": 2, "horizon_steps": 2, "dt": 0.05, "dataset_size": 16, "chunk": 16,
                "start_step": 4, "batch_size": 32, "start_states": "boundary", "label_loss": "hinge"}})
    a = train(cfg, tmp_path / "a", progress=False)
    b = train(cfg, tmp_path / "b", progress=False)
    assert np.isfinite(a.final_loss) and a.final_loss == b.final_loss
    for x, y in zip(jax.tree_util.tree_leaves(load_value(tmp_path / "a").params),
                    jax.tree_util.tree_leaves(load_value(tmp_path / "b").params)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_focus_preset_is_the_measured_configuration():
    """The shipped `focus` preset is what benchmarks/frontier.py measured as madr-focus-lfeat-margin-rel at the
    medium budget: the medium preset plus the three focus fields, the boundary and reduction features and the
    time margin, nothing else."""
    from madr.training.config import load_preset

    focus_cfg, medium = load_preset("dubins6d", "focus").to_dict(), load_preset("dubins6d", "medium").to_dict()
    diff = {(s, k) for s in ("model", "train", "mpc", "isaacs") for k in medium[s] if focus_cfg[s][k] != medium[s][k]}
    assert diff == {("train", "collocation"), ("mpc", "start_states"), ("mpc", "label_loss"),
                    ("model", "boundary_feature"), ("model", "reduction_feature"), ("train", "time_margin")}
    assert focus_cfg["train"]["time_margin"] == 0.25
    assert focus_cfg["model"]["boundary_feature"] is True and focus_cfg["model"]["reduction_feature"] is True
    assert (focus_cfg["train"]["collocation"], focus_cfg["mpc"]["start_states"], focus_cfg["mpc"]["label_loss"]) == \
        ("boundary", "boundary", "hinge")
