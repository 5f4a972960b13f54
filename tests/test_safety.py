"""Safe-rate evaluation: a well-learned small value's safe set is really safe; the CLI reports it."""
import json

from madr.cli import main
from madr.evaluate.safety import safety_metrics
from madr.training.config import config_from_dict
from madr.training import load_value, train


def test_learned_safe_set_is_safe_and_cli_reports(tmp_path, capsys):
    cfg = config_from_dict({"system": "point2d", "model": {"width": 32, "depth": 2, "omega0": 10.0},
                            "train": {"steps": 800, "batch_size": 1024, "lr": 1e-3, "curriculum_steps": 400,
                                      "checkpoint_every": 800}})
    train(cfg, tmp_path / "p", progress=False)
    tv = load_value(tmp_path / "p")
    m = safety_metrics(tv, n=2000, dt=0.01, chunk=1000)
    assert m["safe_rate"] > 0.98
    # For point2d the true value is the minimum of l along optimal play, V = |x| - r - 0.5 tau away from the
    # origin, so the cost error (actual min l - predicted V) is small.
    assert abs(m["cost_error_median"]) < 0.05
    assert len(m["_errors"]) == 2000
    code = main(["evaluate", "safety", str(tmp_path / "p"), "--n", "500", "--dt", "0.02", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert 0.0 <= out["safe_rate"] <= 1.0 and out["n"] == 500
    assert (tmp_path / "p" / "cost_error.png").exists()
    # The rollouts that left the box (the safe player runs from the disc) split the safe rate in two.
    assert 0.0 <= out["left_domain"] <= 1.0 and "_left" not in out
    if out["left_domain"] < 1.0:
        assert out["success_rate_in_domain"] >= out["safe_rate"] - out["left_domain"]
    assert main(["evaluate", "safety", str(tmp_path / "p"), "--n", "500", "--dt", "0.02"]) == 0
    table = capsys.readouterr().out
    row = f"| left the sampling box (the value's domain) outside the failure set | {100 * out['left_domain']:.2f}% |"
    assert row in table
    assert main(["evaluate", "safety", str(tmp_path / "p"), "--n", "0"]) == 2


def test_positive_states_draws_uniformly_from_the_set_and_never_accepts_nan():
    """On the 1D box [-2, 2] with V(x) = |x| - 0.5 (positive on 3 of its 4 units), the accepted share estimates
    3/4 and every state returned lies in the set, with its own value; a NaN value is never accepted; a set the
    box does not reach is one RuntimeError naming what was sought. The draws are a function of the seed."""
    import jax.numpy as jnp
    import numpy as np
    import pytest

    from madr.evaluate.safety import positive_states
    from madr.systems.simple import Integrator1D

    system = Integrator1D()
    value = lambda xs: np.abs(np.asarray(xs[:, 0])) - 0.5
    x, v, share = positive_states(system, value, 30_000, seed=3, batch=10_000)
    assert x.shape == (30_000, 1) and np.all(v > 0) and np.array_equal(v, value(x).astype(v.dtype))
    assert abs(share - 0.75) < 4 * np.sqrt(0.75 * 0.25 / 40_000)  # 4 standard errors of the drawn share
    assert abs(np.mean(x[:, 0] > 0) - 0.5) < 0.02  # both halves of the set, uniformly
    again = positive_states(system, value, 30_000, seed=3, batch=10_000)
    assert np.array_equal(again[0], x) and not np.array_equal(positive_states(system, value, 100, seed=4)[0],
                                                              x[:100])
    nan_left = lambda xs: jnp.where(xs[:, 0] < 0, jnp.nan, 1.0)
    x, _, share = positive_states(system, nan_left, 1000, batch=1000)
    assert np.all(x[:, 0] >= 0) and abs(share - 0.5) < 0.05
    with pytest.raises(RuntimeError, match="states beyond the box"):
        positive_states(system, lambda xs: np.abs(np.asarray(xs[:, 0])) - 3.0, 10, batch=100, max_rounds=3,
                        what="states beyond the box")
