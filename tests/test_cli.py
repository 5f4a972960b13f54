"""CLI: config validation errors are one line naming the field; train writes a run directory."""
import json

import pytest
import yaml

from madr.cli import main
from madr.training.config import (ConfigError, apply_overrides, available_presets, config_from_dict, load_preset,
                                  parse_overrides)
from madr.systems import SYSTEMS


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_systems_lists_dimensions_and_horizons(capsys):
    code, out, _ = run_cli(capsys, "systems")
    assert code == 0
    lines = out.splitlines()
    assert lines[0].split()[:5] == ["system", "state", "control", "disturbance", "horizon_s"]
    row = next(l for l in lines if l.startswith("dubins6d "))
    assert row.split()[1:5] == ["6", "1", "1", "3"]
    assert "quick,paper" in row or "paper,quick" in row
    assert len(lines) == 1 + len(SYSTEMS)


@pytest.mark.parametrize("data,field", [
    ({"model": {"widht": 64}}, "unknown field 'model.widht' (allowed: width, depth"),
    ({"model": {"width": -5}}, "model.width must be an integer >= 1, got -5"),
    ({"model": {"boundary_feature": 1}}, "model.boundary_feature must be true or false, got 1"),
    ({"mpc": {"trajectory_labels": "yes"}}, "mpc.trajectory_labels must be true or false, got 'yes'"),
    ({"system": "dubins7d"}, "system must be one of"),
    ({"train": {"lr": "fast"}}, "train.lr must be a positive number"),
    ({"train": {"lr_decay": "step"}}, "train.lr_decay must be one of none, cosine, linear"),
    ({"objective": "reach-around"}, "objective must be one of avoid, follow, reach, reach_avoid"),
    ({"system_params": {"sped": 1.0}}, "unknown field 'system_params.sped' for dubins6d (allowed: speed"),
    ({"learning_rate": 1}, "unknown field 'learning_rate'"),
])
def test_config_errors_name_the_field(data, field):
    with pytest.raises(ConfigError) as exc:
        config_from_dict(data)
    msg = str(exc.value)
    assert field in msg and "\n" not in msg


def test_cli_config_error_is_one_line_without_traceback(capsys, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"model": {"width": -5}}))
    code, _, err = run_cli(capsys, "train", "dubins6d", "--config", str(bad), "--out", str(tmp_path / "r"))
    assert code == 2
    assert err.strip() == "madr: error: model.width must be an integer >= 1, got -5"
    code, _, err = run_cli(capsys, "train", "dubins6d", "--set", "train.batch_size=0", "--out", str(tmp_path / "r"))
    assert code == 2 and "train.batch_size must be an integer >= 1, got 0" in err
    assert not (tmp_path / "r").exists()
    code, _, err = run_cli(capsys, "train", "quadrotor13d", "--set", "model.reduction_feature=true",
                           "--out", str(tmp_path / "r"))
    assert code == 2 and err.strip().splitlines()[-1] == (
        "madr: error: model.reduction_feature needs a system with a reduction() hook; quadrotor13d has none "
        "(allowed: false)")
    assert not (tmp_path / "r").exists()


def test_presets_load_and_paper_matches_the_paper():
    presets = available_presets("dubins6d")
    assert {"quick", "paper"} <= set(presets)
    for preset in presets:
        load_preset("dubins6d", preset)
    paper = load_preset("dubins6d", "paper")
    assert (paper.model.width, paper.model.depth, paper.train.batch_size, paper.train.lr, paper.train.steps) == \
        (512, 3, 65536, 2e-5, 150_000)
    with pytest.raises(ConfigError, match="no preset 'huge' for dubins6d"):
        load_preset("dubins6d", "huge")
    assert apply_overrides(paper, {"train.steps": 7}).train.steps == 7


@pytest.mark.parametrize("system", ["dubins_goal3d", "double_integrator_goal4d"])
def test_warm_search_is_the_screened_variant_of_warm_refresh(system):
    """SYSTEM/warm_search is warm_refresh with the overrides its stored runs were trained with
    (reach_avoid.json budget warm_refresh+search100x10_steps16k) and the value read projected."""
    from madr.training.config import run_config

    def cfg(preset, overrides):
        return run_config(system, "madr", preset=preset, overrides=overrides).to_dict()

    screened = {"mpc.samples": 100, "mpc.iterations": 10, "train.steps": 16000}
    assert cfg("warm_search", {}) == cfg("warm_refresh", screened | {"model.project": "read"})
    curriculum = {"dubins_goal3d": 6000, "double_integrator_goal4d": 5000}[system]
    assert cfg("warm_search", {})["train"]["curriculum_steps"] == curriculum  # the curriculum still ends there


@pytest.mark.parametrize("system", ["dubins_goal3d", "double_integrator_goal4d"])
def test_warm_long_is_warm_search_trained_as_its_stored_runs_were(system):
    """SYSTEM/warm_long is warm_refresh with the overrides of its stored runs (reach_avoid.json budget
    warm_refresh+search100x10_steps24k) and the value read projected: warm_search with 24,000 steps."""
    from madr.training.config import run_config

    def cfg(preset, overrides):
        return run_config(system, "madr", preset=preset, overrides=overrides).to_dict()

    screened = {"mpc.samples": 100, "mpc.iterations": 10, "train.steps": 24000}
    assert cfg("warm_long", {}) == cfg("warm_refresh", screened | {"model.project": "read"})
    assert cfg("warm_long", {}) == cfg("warm_search", {"train.steps": 24000})
    curriculum = {"dubins_goal3d": 6000, "double_integrator_goal4d": 5000}[system]
    assert cfg("warm_long", {})["train"]["curriculum_steps"] == curriculum


def test_parse_overrides_reads_values_as_a_user_writes_them():
    got = parse_overrides(["train.lr=1e-4", "model.width=256", "model.project=read", "system_params.arena=null",
                           "mpc.auto=[]", " train.seed =3", "note=a=b"])
    assert got == {"train.lr": 1e-4, "model.width": 256, "model.project": "read", "system_params.arena": None,
                   "mpc.auto": [], "train.seed": 3, "note": "a=b"}
    assert type(got["train.lr"]) is float and type(got["model.width"]) is int  # YAML 1.1 reads 1e-4 as a string
    with pytest.raises(ConfigError, match=r"^expected FIELD=VALUE \(e\.g\. train\.lr=1e-4 or extent=2\.5\), got 'lr'$"):
        parse_overrides(["lr"])


def test_inherit_merges_field_by_field_down_a_chain_and_refuses_a_cycle(tmp_path):
    d = tmp_path / "presets" / "dubins6d"
    d.mkdir(parents=True)
    (d / "a.yaml").write_text("inherit: dubins6d/quick\ntrain: {steps: 7}\n")
    (d / "b.yaml").write_text("inherit: dubins6d/a\ntrain: {lr: 0.5}\nmpc: {samples: 3}\n")
    quick, b = load_preset("dubins6d", "quick"), load_preset("dubins6d", "b", [tmp_path / "presets"])
    assert (b.train.steps, b.train.lr, b.mpc.samples) == (7, 0.5, 3)
    assert (b.train.batch_size, b.mpc.iterations, b.model) == (quick.train.batch_size, quick.mpc.iterations,
                                                              quick.model)
    (d / "a.yaml").write_text("inherit: dubins6d/b\n")
    with pytest.raises(ConfigError, match="inherit forms a cycle: dubins6d/b -> dubins6d/a -> dubins6d/b"):
        load_preset("dubins6d", "b", [tmp_path / "presets"])
    (d / "a.yaml").write_text("inherit: quick\n")
    with pytest.raises(ConfigError, match="inherit must name one preset as SYSTEM/PRESET, got 'quick'"):
        load_preset("dubins6d", "a", [tmp_path / "presets"])


def test_steps_option_scales_the_curriculum(capsys, tmp_path):
    code, _, _ = run_cli(capsys, "train", "point2d", "--config", str(_tiny_yaml(tmp_path)), "--steps", "4",
                         "--param", "radius=0.4", "--out", str(tmp_path / "s"), "--no-progress")
    assert code == 0
    saved = yaml.safe_load((tmp_path / "s" / "config.yaml").read_text())
    assert saved["train"]["steps"] == 4 and saved["train"]["curriculum_steps"] == 3  # 10/12 of the run
    assert saved["system_params"] == {"radius": 0.4}  # --param, spelled as madr grid spells it


def test_train_param_refuses_a_field_or_an_unknown_name_in_one_line(capsys, tmp_path):
    for item, says in (("train.lr=1e-3", "--param: 'train.lr' is not a system parameter name"),
                       ("nosuch=1", "nosuch")):
        code, _, err = run_cli(capsys, "train", "point2d", "--config", str(_tiny_yaml(tmp_path)), "--param", item,
                               "--out", str(tmp_path / "p"), "--no-progress")
        assert code == 2 and says in err and len(err.strip().splitlines()) == 1, err
        assert not (tmp_path / "p").exists()


def _tiny_yaml(tmp_path):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump({"model": {"width": 8, "depth": 1},
                                   "train": {"steps": 12, "batch_size": 64, "curriculum_steps": 10,
                                             "checkpoint_every": 6, "log_every": 3}}))
    return cfg


def test_cli_train_writes_run_directory_and_resumes(capsys, tmp_path):
    cfg = _tiny_yaml(tmp_path)
    out = tmp_path / "run"
    code, stdout, _ = run_cli(capsys, "train", "point2d", "--config", str(cfg), "--out", str(out), "--no-progress")
    assert code == 0 and "done: 12 steps" in stdout
    names = sorted(p.name for p in out.iterdir())
    assert names == ["checkpoint_00000006.npz", "checkpoint_00000012.npz", "commands.jsonl", "config.yaml",
                     "metrics.jsonl", "summary.json"]
    assert [json.loads(l)["step"] for l in (out / "metrics.jsonl").read_text().splitlines()] == [3, 6, 9, 12]
    (cmd,) = [json.loads(l) for l in (out / "commands.jsonl").read_text().splitlines()]
    assert cmd["command"].startswith("madr train point2d --config ") and cmd["exit_code"] == 0
    code, _, err = run_cli(capsys, "train", "point2d", "--config", str(cfg), "--out", str(out), "--no-progress")
    assert code == 2 and "already holds a run" in err
    # Resuming a finished run says so and changes nothing (summary.json keeps its final loss).
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    code, stdout, _ = run_cli(capsys, "train", "point2d", "--resume", "--out", str(out), "--no-progress")
    assert code == 0 and "already finished (12 steps" in stdout
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    code, _, err = run_cli(capsys, "train", "point2d", "--resume", "--out", str(out), "--steps", "20", "--no-progress")
    assert code == 2 and "train.steps: run has 12, asked 20" in err
    code, stdout, _ = run_cli(capsys, "plot", "training", str(out))
    assert code == 0 and (out / "training.png").stat().st_size > 10_000
    code, _, err = run_cli(capsys, "plot", "training", str(tmp_path))
    assert code == 2 and "no metrics.jsonl" in err


def test_config_file_for_another_system_is_refused(capsys, tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({"system": "integrator1d"}))
    code, _, err = run_cli(capsys, "train", "point2d", "--config", str(cfg), "--out", str(tmp_path / "r"))
    assert code == 2 and "is for system 'integrator1d', but the command line names 'point2d'" in err
    assert not (tmp_path / "r").exists()


def test_unknown_import_path_is_one_line(capsys, tmp_path):
    code, _, err = run_cli(capsys, "train", "no_such_pkg.games:Game", "--out", str(tmp_path / "r"))
    assert code == 2 and "no preset 'quick' for no_such_pkg.games:Game" in err
    code, _, err = run_cli(capsys, "grid", "no_such_pkg.games:Game", "--out", str(tmp_path / "g.npz"))
    assert code == 2 and err.count("\n") == 1 and "cannot import module 'no_such_pkg.games'" in err


MADR_TINY = {"method": "madr", "model": {"width": 8, "depth": 1},
             "train": {"steps": 4, "batch_size": 32, "curriculum_steps": 2, "checkpoint_every": 2, "log_every": 2},
             "mpc": {"samples": 4, "iterations": 1, "horizon_steps": 2, "dt": 0.1, "dataset_size": 8, "chunk": 8,
                     "start_step": 1, "batch_size": 8}}


def test_method_unset_means_the_configs_method(tmp_path, capsys):
    """Regression: --method used to default to vanilla and override the config file's (and a resumed run's)."""
    from madr.training.config import run_config
    from madr.training.checkpoint import read_checkpoint, latest_checkpoint

    (tmp_path / "madr.yaml").write_text(yaml.safe_dump(MADR_TINY))
    assert run_config("integrator1d", None, config_file=tmp_path / "madr.yaml").method == "madr"
    assert run_config("integrator1d", "vanilla", config_file=tmp_path / "madr.yaml").method == "vanilla"
    code, _, err = run_cli(capsys, "train", "integrator1d", "--config", str(tmp_path / "madr.yaml"), "--out",
                           str(tmp_path / "run"), "--steps", "2", "--no-progress")
    assert code == 0, err
    assert yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())["method"] == "madr"
    assert read_checkpoint(latest_checkpoint(tmp_path / "run"))["meta"]["method"] == "madr"
    # --resume of a madr run without --method continues it as madr (here: already finished, nothing changes)
    assert run_config("integrator1d", None, resume_dir=tmp_path / "run").method == "madr"
    code, out, err = run_cli(capsys, "train", "integrator1d", "--resume", "--out", str(tmp_path / "run"),
                             "--no-progress")
    assert code == 0 and "already finished" in out, err
    # another method on resume is a config difference, refused in one line
    code, _, err = run_cli(capsys, "train", "integrator1d", "--resume", "--method", "vanilla", "--out",
                           str(tmp_path / "run"), "--no-progress")
    assert code == 2 and "method: run has 'madr', asked 'vanilla'" in err, err


def test_systems_card_lists_parameters_presets_and_hooks(capsys):
    assert main(["systems", "dubins6d"]) == 0
    out = capsys.readouterr().out
    assert "capture_radius=0.36" in out and "presets: focus, medium, paper, quick" in out
    assert "reduction -> dubins_relative3d" in out and "task (evaluate filter)" in out
    assert main(["systems", "dubins6d_nowalls"]) == 0
    out = capsys.readouterr().out
    assert "arena" not in out.split("parameters")[1].split("\n")[0] and "(exact)" in out
    assert main(["systems", "nosuch"]) == 2 and "unknown system 'nosuch'" in capsys.readouterr().err


def test_every_argument_of_every_command_says_what_it_is():
    """--help describes each positional and flag of each command (units and defaults where they apply)."""
    import argparse

    from madr.cli import build_parser

    def arguments(parser, path):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, child in action.choices.items():
                    yield from arguments(child, f"{path} {name}")
            elif not isinstance(action, argparse._HelpAction):
                yield path, action

    found = list(arguments(build_parser(), "madr"))
    assert len(found) > 150  # every command's arguments were reached
    bare = [f"{path} {'/'.join(a.option_strings) or a.dest}" for path, a in found if not (a.help or "").strip()]
    assert not bare, bare


def test_a_method_is_named_once_and_owns_its_section_and_length():
    """``madr.training.method.METHODS`` is the one list of methods: the config's allowed values, the CLI's
    ``--method`` choices and the run players all come from it; a method's own config section (ISAACS's
    ``isaacs:``) lives with the method, is in every config with its defaults, and is checked across its
    fields; ``--steps`` sets the field the method names as its length."""
    import dataclasses

    from madr.baselines.isaacs_config import ISAACSConfig
    from madr.cli import build_parser
    from madr.evaluate.players import RUN_PLAYERS
    from madr.training.config import RunConfig, run_config
    from madr.training.method import METHODS, Method, method_class, method_sections, mpc_perspectives

    names = tuple(METHODS)
    assert names == ("vanilla", "mpc", "madr", "isaacs") and RUN_PLAYERS == names
    train = next(a for a in build_parser()._subparsers._group_actions[0].choices["train"]._actions
                 if a.dest == "method")
    assert tuple(train.choices) == names
    with pytest.raises(ConfigError, match=r"method must be one of vanilla, mpc, madr, isaacs, got 'sac'"):
        config_from_dict({"method": "sac"})
    for name in names:
        assert issubclass(method_class(name), Method)
    assert [mpc_perspectives(n) for n in names] == [(), ("control",), ("control", "disturbance"), ()]
    assert method_sections() == {"isaacs": ISAACSConfig}
    assert [f.name for f in dataclasses.fields(RunConfig)][-1] == "isaacs"
    assert config_from_dict({}).isaacs == ISAACSConfig()  # present, with its defaults, whatever the method
    with pytest.raises(ConfigError, match=r"isaacs.gamma_end \(0.5\) must be >= isaacs.gamma_start \(0.9\)"):
        config_from_dict({"isaacs": {"gamma_end": 0.5}})
    with pytest.raises(ConfigError, match=r"isaacs.gamma_end must be < 1"):
        config_from_dict({"method": "isaacs", "isaacs": {"gamma_end": 1.0}})
    isaacs = run_config("dubins6d", "isaacs", steps=7)
    assert isaacs.isaacs.rounds == 7 and isaacs.train.steps == load_preset("dubins6d", "quick").train.steps
    assert run_config("dubins6d", "madr", steps=7).train.steps == 7
