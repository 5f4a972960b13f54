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
