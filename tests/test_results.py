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
         "failed_failure_set_first": 0.0625, "failed_target_not_reached": 0.0355,
         "subsets": {"high_speed": "|v| > 2"}, "high_speed_n": 3, "high_speed_safe_rate": 1 / 3, "histogram": None}
    res = SafetyResult(tmp_path, "title", m, with_grid=True)
    assert res.to_markdown().splitlines() == [
        "title", "| metric | value |", "|---|---:|",
        "| sampling box both call winnable (V > 0 and V_grid > 0) | 25.00% |",
        "| success rate (reach_avoid: g < 0 at some step t_k <= tau with l > 0 at every step t = 0, dt, ..., t_k) "
        "| 90.00% |",
        "| non-finite rollouts (counted failed) | 2 |", "| value overestimated (payoff < V) | 12.50% |",
        "| cost error mean / median / 5th pct | -0.500 / +0.062 / -1.250 |",
        "| failed: the failure set touched first (l <= 0 at or before the first step with g < 0) | 6.25% |",
        "| failed: the target not entered in time, the failure set never touched | 3.55% |",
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


def test_write_report_writes_the_page_and_names_a_grid_of_another_game(integrator_run, tmp_path):
    from madr.grid import solve_game
    from madr.report import write_report
    from madr.systems import make_system
    from madr.training import load_value

    run, grid = integrator_run
    trained = load_value(run)
    other = solve_game(make_system("integrator1d", d_max=0.7), 21, [0.0, 1.0], spec="integrator1d",
                       system_params={"d_max": 0.7}, progress=False)
    with pytest.raises(ValueError, match=r"^grid: the run and the grid describe different games: disturbance_set"):
        write_report(run, tmp_path / "r.html", trained, other)
    assert not (tmp_path / "r.html").exists()
    assert write_report(run, tmp_path / "r.html", trained) == tmp_path / "r.html"
    assert (tmp_path / "r.html").read_text().startswith("<!doctype html>")


def test_exploitability_result_markdown_and_settings_by_parameter_name(integrator_run, tmp_path):
    import numpy as np

    from madr.evaluate import exploitability as Ex
    from madr.training import load_value

    with pytest.raises(ValueError) as err:
        Ex.check_settings("evader")
    assert str(err.value) == "side must be control, disturbance or both, got 'evader'"
    trained = load_value(integrator_run[0])
    for kw, msg in (({"starts": "edge"}, "starts must be one of uniform, band, got 'edge'"),
                    ({"dt": 0.3}, "tau must be a positive multiple of dt (tau 1 s, dt 0.3 s)")):
        with pytest.raises(ValueError) as err:
            Ex.evaluate_run(trained, tmp_path / "x", n=2, mpc_samples=2, mpc_iterations=1, **kw)
        assert str(err.value) == msg
    assert not (tmp_path / "x").exists()
    gap = np.array([0.5, -0.25])
    r = Ex.Exploitability("control", 2, 1.0, 0.1, 8, 2, 0.1, gap, gap, gap, 0.125, 0.375, 0.5, 0.35355, 0, 1.25)
    res = Ex.ExploitabilityResult(tmp_path, "title", {"results": [r.summary()]}, (r,))
    assert res.to_markdown().splitlines() == [
        "title", "| side (frozen player) | n | mean gap | share beaten (gap > tol) | max gap | non-finite | wall s |",
        "|---|---:|---:|---:|---:|---:|---:|",
        "| control | 2 | 0.1250 +- 0.3750 | 50.0% +- 35.4 (tol 0.1) | 0.500 | 0 | 1.2 |",
        f"details {tmp_path / 'exploitability.json'}"]


@pytest.mark.parametrize("kw,msg", [
    ({"points": 3}, "points must be >= 5 points per dimension, got 3"),
    ({"times": 1}, "times must be an integer >= 2, got 1"),
    ({"max_hours": float("nan")}, "max_hours must be > 0 hours (a finite number), got nan"),
    ({"horizon": 0.0}, "horizon must be > 0 seconds (a finite number), got 0.0"),
    ({"objective": "reach"}, "objective: objective reach needs a target g(x)"),
    ({"points": 1_000_000}, "points 1000000: estimated "),
    ({"spec": "drone20d", "points": 5}, "grid solving supports at most 4 state dims; drone20d has 20"),
])
def test_grid_solve_to_file_refuses_by_parameter_name(tmp_path, kw, msg):
    from madr.grid import solve_to_file

    spec = kw.pop("spec", "integrator1d")
    with pytest.raises(ValueError) as err:
        solve_to_file(spec, tmp_path / "g.npz", progress=False, **kw)
    assert str(err.value).startswith(msg) and "--" not in str(err.value)
    assert not (tmp_path / "g.npz").exists()


def test_grid_solve_to_file_saves_and_reports(tmp_path):
    import json

    from madr.grid import GridSolution, solve_to_file

    logged = []
    res = solve_to_file("integrator1d", tmp_path / "g.npz", points=21, times=3, params={"d_max": 0.7},
                        accuracy="low", progress=False, log=logged.append)
    assert GridSolution.load(tmp_path / "g.npz").values.shape == (3, 21)
    assert len(logged) == 1 and logged[0].startswith("estimated: about ")
    line = res.to_markdown()
    assert line.startswith("grid integrator1d: [21] (21 cells), 3 times to tau=1 s, avoid, accuracy=low: solved in ")
    assert line.endswith(f"MB -> {tmp_path / 'g.npz'}")
    rec = json.loads(res.to_json())
    assert rec["cells"] == 21 and rec["times"] == 3 and rec["horizon"] == 1.0 and rec["out"] == str(tmp_path / "g.npz")


def test_system_card_names_library_readers_unless_told_others():
    import json

    from madr.catalog import system_card

    card = system_card("dubins6d")
    lines = card.to_markdown().splitlines()
    assert lines[1] == "state: x_e, y_e, th_e, x_p, y_p, th_p"
    assert lines[3].startswith("parameters (make_system(NAME, **params)): speed=0.5, max_turn=1.9,")
    assert lines[5] == "objectives: avoid, follow (failure set l <= 0; no target g)"
    assert lines[6] == ("hooks: reduction -> dubins_relative3d (walls ignored: the relative game is wall-free); "
                        "evaluation_slice (the BRT comparison's states); brt_panels (madr.plots.plot_brt); "
                        "initial_states: near, far, random (madr.evaluate.matchup.initial_states); "
                        "evaluation_subsets (safety rates by subset, refine's failures by region); "
                        "task (madr.tasks.task_for)")
    assert "--" not in card.to_markdown()
    assert card.to_markdown(uses={"task": "a filter"}).endswith("; task (a filter)")
    rec = json.loads(card.to_json())
    assert rec["name"] == "dubins6d" and rec["hooks"][0] == ["reduction", " -> dubins_relative3d (walls ignored: "
                                                              "the relative game is wall-free)"]
    one = system_card("integrator1d").to_markdown().splitlines()
    assert one[2:] == ["sampling box: lo [-2.0], hi [2.0]", "parameters (make_system(NAME, **params)): u_max=0.5, "
                       "d_max=1.0, radius=0.5, horizon=1.0, extent=2.0", "presets: none",
                       "objectives: avoid, follow (failure set l <= 0; no target g)", "hooks: none"]


@pytest.mark.parametrize("spec,kw,msg", [
    ("drone20d", {"protocol": "near"}, "protocol near (initial states with 0 < V < 0.1 and the pursuer's downwash "
                                       "nearer than the walls by 0.5 m) needs `grid` or `initial_value` RUN"),
    ("dubins6d", {}, "dubins6d's default initial states (near: 0 < V_DP < 0.1) need `grid`; or choose `protocol` "
                     "far/random"),
])
def test_lineup_refuses_start_states_it_cannot_draw_by_parameter_name(spec, kw, msg):
    from madr.evaluate.lineup import lineup

    with pytest.raises(ValueError) as err:
        lineup(spec, ["zero"], ["zero"], n=2, **kw)
    assert str(err.value) == msg


def test_lineup_of_zero_and_random_players_and_a_start_value_of_another_game(integrator_run):
    from madr.evaluate.lineup import lineup

    g = lineup("drone20d", ["zero"], ["random", "zero"], protocol="random", n=2, seed=1)
    assert set(g.evaders) == {"zero"} and set(g.pursuers) == {"random", "zero"}
    assert g.x0.shape == (2, 20) and g.duration == g.system.horizon
    assert g.which == "2 random initial states, both players in the arena, not captured"
    run = str(integrator_run[0])
    with pytest.raises(ValueError) as err:
        lineup("drone20d", ["zero"], ["zero"], protocol="near", initial_value=run, n=2)
    assert str(err.value) == (f"initial_value describes a different game: state_dim: the players' game has 20, "
                              f"`initial_value` {run} has 1")


def test_train_result_lines_and_the_settings_a_run_starts_with(tmp_path):
    import json
    from pathlib import Path

    from madr.training import config as C
    from madr.training.run import TrainResult, settings_line

    ck = Path("runs/a/checkpoint_00000040.npz")
    done = TrainResult(Path("runs/a"), 40, 0.5, 12.25, ck)
    assert done.to_markdown() == f"done: 40 steps, final loss 5.0000e-01, wall 12.2 s, checkpoint {ck}"
    again = TrainResult(Path("runs/a"), 12, float("nan"), 0.0, ck, finished=True, unit="round")
    assert again.to_markdown() == ("runs/a is already finished (12 rounds, checkpoint checkpoint_00000040.npz); "
                                   "nothing to resume, nothing changed")
    assert json.loads(again.to_json())["final_loss"] is None
    cfg = C.config_from_dict({"system": "integrator1d", "model": {"width": 16, "depth": 1}})
    assert settings_line(cfg) == (f"method=vanilla objective=avoid net=1x16 batch={cfg.train.batch_size} "
                                  f"steps={cfg.train.steps} lr={cfg.train.lr:g} seed=0")
    assert settings_line(C.config_from_dict({"system": "dubins6d", "method": "isaacs"})).startswith(
        "method=isaacs rounds=")
