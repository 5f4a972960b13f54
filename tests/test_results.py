"""Result objects: one markdown table layout, and library errors that name parameters (the CLI names flags)."""
import pytest

from madr.evaluate import certificate as Ce
from madr.export import Exported
from madr.tables import markdown_table


def test_markdown_table_layout():
    assert markdown_table(("a", "b", "c"), [("1", "2", "3"), ("x", "y", "z")], "lr") == (
        "| a | b | c |\n|---|---:|---|\n| 1 | 2 | 3 |\n| x | y | z |")
    assert markdown_table(("only",), []) == "| only |\n|---|"
    with pytest.raises(ValueError, match="align must hold only"):
        markdown_table(("a",), [], "c")


def test_exported_markdown_is_one_row_per_function(tmp_path):
    spec = {"inputs": [{"name": "x", "shape": [6]}, {"name": "tau", "shape": []}],
            "outputs": [{"name": "v", "shape": []}],
            "files": {"jax": {"cpu": "value.jax"}, "onnx": {"any": "value.onnx"}}}
    res = Exported(tmp_path, {"functions": {"value": spec}})
    assert res.to_markdown() == ("| function | inputs | outputs | files |\n|---|---|---|---|\n"
                                 "| value | x (6,), tau () | v () | value.jax, value.onnx |")


@pytest.mark.parametrize("kw,msg", [
    ({"epsilon": 1.5}, "epsilon must be in (0, 1), got 1.5"),
    ({"beta": 0.0}, "beta must be in (0, 1), got 0.0"),
    ({"attempts": 0}, "attempts must be >= 1, got 0"),
    ({"n": 100}, "n 100 is too small for any certificate at epsilon=0.05, beta=0.01 (3 attempts): need `n` >= 112"),
    ({"policy": "greedy"}, "policy must be one of gradient, lookahead, online-mpc, got 'greedy'"),
])
def test_certificate_settings_are_refused_by_parameter_name(kw, msg):
    settings = {"epsilon": 0.05, "beta": 0.01, "n": 300, "attempts": 3, "policy": "gradient"} | kw
    with pytest.raises(ValueError) as err:
        Ce.check_settings(**settings)
    assert str(err.value) == msg and "--" not in str(err.value)


@pytest.mark.parametrize("kw,msg", [
    ({"lookahead": -1.0}, "lookahead must be None (the game's dt) or seconds >= 0, got -1.0"),
    ({"trust": "anywhere"}, "trust must be one of everywhere, box, got 'anywhere'"),
    ({"fallback": "pray"}, "fallback must be one of gradient, lookahead, online-mpc, got 'pray'"),
])
def test_filter_settings_are_refused_by_parameter_name(kw, msg):
    from madr.evaluate import filtering as Fe

    with pytest.raises(ValueError) as err:
        Fe.check_settings(**kw)
    assert str(err.value) == msg


def test_safety_markdown_of_a_reach_avoid_record_with_a_subset(tmp_path):
    from madr.evaluate.safety import SafetyResult

    m = {"n": 1000, "dt": 0.01, "disturbance": "value", "objective": "reach_avoid", "claimed_safe_fraction": 0.25,
         "starts": "V > 0 and V_grid > 0", "safe_rate": 0.9, "success_rate": 0.9, "nonfinite": 2,
         "overestimated": 0.125, "cost_error_mean": -0.5, "cost_error_p05": -1.25, "cost_error_median": 0.0625,
         "subsets": {"high_speed": "|v| > 2"}, "high_speed_n": 3, "high_speed_safe_rate": 1 / 3, "histogram": None}
    res = SafetyResult(tmp_path, "title", m, with_grid=True)
    assert res.to_markdown().splitlines() == [
        "title", "| metric | value |", "|---|---:|",
        "| sampling box both call winnable (V > 0 and V_grid > 0) | 25.00% |",
        "| success rate (reach_avoid: g < 0 at some step t_k <= tau with l > 0 at every step t = 0, dt, ..., t_k) "
        "| 90.00% |",
        "| non-finite rollouts (counted failed) | 2 |", "| value overestimated (payoff < V) | 12.50% |",
        "| cost error mean / median / 5th pct | -0.500 / +0.062 / -1.250 |",
        "| high-speed subset (|v| > 2), n = 3 | 33.33% |"]
    assert res.to_json().endswith("\n") and '"histogram": null' in res.to_json()


def test_safety_markdown_reports_success_from_starts_deeper_inside_the_grid_set(tmp_path):
    from madr.evaluate.safety import SafetyResult

    m = {"n": 1000, "dt": 0.01, "disturbance": "value", "objective": "avoid", "claimed_safe_fraction": 0.5,
         "starts": "V > 0 and V_grid > 0", "safe_rate": 0.98, "success_rate": 0.98, "nonfinite": 0,
         "overestimated": 0.5, "cost_error_mean": 0.0, "cost_error_p05": -0.25, "cost_error_median": 0.0,
         "inside_margins": [{"margin": 0.05, "share": 0.75, "success_rate": 0.995},
                            {"margin": 0.1, "share": 0.0, "success_rate": None}], "histogram": None}
    lines = SafetyResult(tmp_path, "title", m, with_grid=True).to_markdown().splitlines()
    assert lines[-2:] == ["| safe rate from the starts with V_grid > 0.05 (75.0% of them) | 99.50% |",
                          "| safe rate from the starts with V_grid > 0.1 (0.0% of them) | - |"]


def test_a_learned_value_is_told_from_an_isaacs_agent_by_its_members():
    from dataclasses import fields
    from types import SimpleNamespace

    from madr.baselines.isaacs import ISAACSAgent
    from madr.learned import LearnedValue, require_learned_value
    from madr.training import TrainedValue

    assert {"model", "params"} <= {f.name for f in fields(TrainedValue)}
    assert not {"model", "params"} & {f.name for f in fields(ISAACSAgent)}
    common = dict(config=SimpleNamespace(method="isaacs"), system=None, step=0, meta={}, value=lambda xs, taus: xs)
    agent, learned = SimpleNamespace(**common), SimpleNamespace(**common, model=object(), params=[])
    assert isinstance(learned, LearnedValue) and not isinstance(agent, LearnedValue)
    assert require_learned_value(learned, "anything") is learned
    with pytest.raises(ValueError) as err:
        require_learned_value(agent, "online MPC needs a learned value function")
    assert str(err.value) == "online MPC needs a learned value function; a isaacs run has none"
    with pytest.raises(KeyError, match="verify needs a learned value; runs/a is a isaacs run"):
        require_learned_value(agent, "verify needs a learned value", "runs/a", KeyError)


@pytest.fixture(scope="module")
def integrator_run(tmp_path_factory):
    """A 6-step integrator1d run and a 21-point grid of its game."""
    from madr.grid import solve_game
    from madr.systems import make_system
    from madr.training import config as C
    from madr.training import train

    d = tmp_path_factory.mktemp("integrator")
    cfg = C.config_from_dict({"system": "integrator1d", "model": {"width": 8, "depth": 1},
                              "train": {"steps": 6, "batch_size": 32, "curriculum_steps": 4, "checkpoint_every": 6,
                                        "log_every": 3}})
    train(cfg, d / "run", progress=False)
    grid = solve_game(make_system("integrator1d"), 21, [0.0, 1.0], spec="integrator1d", progress=False)
    return d / "run", grid


def test_report_of_a_1d_run_with_a_grid_has_the_metrics_and_warns_of_the_panels(integrator_run):
    from madr.report import build_report
    from madr.training import load_value

    run, grid = integrator_run
    warnings = []
    page = build_report(run, load_value(run), grid, warn=warnings.append)
    assert "id=brt" in page and "false_safe" in page
    assert warnings == ["BRT panels not drawn (integrator1d (1D) declares no 2D slices for BRT figures (brt_panels))"]
