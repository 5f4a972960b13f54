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
