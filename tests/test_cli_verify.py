"""`madr verify` and `madr evaluate filter` end to end on a tiny run; bad arguments are one-line errors."""
import json

import pytest
import yaml

from madr.cli import main


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny")
    cfg = d / "tiny.yaml"
    cfg.write_text(yaml.safe_dump({"model": {"width": 8, "depth": 1},
                                   "train": {"steps": 6, "batch_size": 64, "curriculum_steps": 5,
                                             "checkpoint_every": 6, "log_every": 3}}))
    assert main(["train", "dubins6d", "--config", str(cfg), "--out", str(d / "run"), "--no-progress", "--quiet"]) == 0
    return d / "run"


def test_verify_writes_certificate_and_figure(tiny_run, capsys):
    code = main(["verify", str(tiny_run), "--epsilon", "0.05", "--beta", "0.01", "--n", "300", "--calibration", "200",
                 "--tau", "0.5", "--dt", "0.1", "--json", "--out", str(tiny_run / "v")])
    captured = capsys.readouterr()
    out = json.loads(captured.out)  # with progress on, stdout is still only the JSON: progress goes to stderr
    assert "calibration:" in captured.err
    assert code == (0 if out["certified"] else 1)
    assert out["n"] == 300 and 0 <= out["k"] <= 300 and out["delta"] >= 0
    assert out["certified_volume"] <= out["uncorrected_volume"]
    assert "closed loop" in out["guarantee"] and "value's own worst-case" in out["adversary"]
    assert (tiny_run / "v" / "certified_volume.png").stat().st_size > 0
    assert out["policy"].startswith("value's optimal control") and out["policy"] in out["guarantee"]


def test_verify_with_the_lookahead_policy(tiny_run, capsys):
    """The lookahead controller certifies the same way, and the guarantee names it."""
    code = main(["verify", str(tiny_run), "--epsilon", "0.05", "--beta", "0.01", "--n", "300", "--calibration", "100",
                 "--tau", "0.3", "--dt", "0.1", "--policy", "lookahead", "--json", "--no-progress",
                 "--out", str(tiny_run / "vl")])
    out = json.loads(capsys.readouterr().out)
    assert code == (0 if out["certified"] else 1)
    assert "lookahead (hold 0.2 s" in out["policy"] and "lookahead" in out["guarantee"]


@pytest.mark.parametrize("argv,msg", [
    (["--epsilon", "1.5"], "--epsilon must be in (0, 1)"),
    (["--beta", "0"], "--beta must be in (0, 1)"),
    (["--n", "1000"], "need --n >= 24113"),
    (["--n", "30000", "--adversary", "nowhere"], "--adversary: adversary must be value, mpc or a run directory"),
    (["--n", "30000", "--policy", "greedy"], "--policy must be one of gradient, lookahead"),
])
def test_verify_bad_arguments_are_one_line(tiny_run, capsys, argv, msg):
    code = main(["verify", str(tiny_run), *argv, "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and msg in err


def test_evaluate_filter_table_and_figure(tiny_run, capsys):
    code = main(["evaluate", "filter", str(tiny_run), "--n", "3", "--adversary", "value,zero", "--duration", "0.5",
                 "--lookahead", "dt", "--trust", "box", "--json", "--no-progress", "--out", str(tiny_run / "f")])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    rows = out["table"]["value"]
    assert set(rows) == {"nominal", "least-restrictive", "minimal-change", "value"}
    assert 0 <= rows["minimal-change"]["intervention_share"] <= 1 and "intervention_share" not in rows["nominal"]
    for r in rows.values():
        assert 0 <= r["failed_outside"] <= min(r["left_domain"], 1 - r["safety_rate"] + 1e-9)
    assert out["meta"]["strongest_adversary"] in ("value", "zero")
    assert out["meta"]["lookahead"] == pytest.approx(out["meta"]["dt"]) and "ahead" in out["meta"]["filters"][
        "least-restrictive"]
    assert out["meta"]["trust"] == "box"
    assert all("outside the value's domain" in d for d in out["meta"]["filters"].values())
    assert (tiny_run / "f" / "filter_games.png").stat().st_size > 0


def test_filter_with_the_lookahead_fallback(tiny_run, capsys):
    """--fallback names what the filter plays where it intervenes; with the gradient fallback the filter's
    decision at a state is the nominal input or u*, with lookahead it is the lookahead's input there."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from madr import filters as F
    from madr import policies as P
    from madr.training import load_value

    code = main(["evaluate", "filter", str(tiny_run), "--n", "2", "--adversary", "value", "--duration", "0.3",
                 "--fallback", "lookahead", "--json", "--no-progress", "--out", str(tiny_run / "fl")])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["meta"]["fallback"] == "lookahead"
    assert "lookahead where it intervenes" in out["meta"]["filters"]["least-restrictive"]
    tr = load_value(tiny_run)
    s = tr.system
    xs = s.sample_states(jax.random.PRNGKey(3), 64)
    nominal = lambda x, t: jnp.zeros((x.shape[0], s.control_dim))
    look = P.value_lookahead_player(tr, "evader")
    flt = F.least_restrictive(s, F.value_of_run(tr), nominal, threshold=1e9, fallback=look, fallback_name="lookahead")
    u, hit = flt.decide(xs, 0.0)
    assert bool(np.all(hit)) and np.allclose(u, look(xs, 0.0))  # threshold above every V: always the fallback


@pytest.mark.parametrize("argv,msg", [(["--lookahead", "soon"], "--lookahead must be 'dt' or seconds >= 0"),
                                      (["--trust", "anywhere"], "--trust"),
                                      (["--fallback", "pray"], "--fallback must be one of gradient, lookahead")])
def test_evaluate_filter_bad_arguments(tiny_run, capsys, argv, msg):
    code = main(["evaluate", "filter", str(tiny_run), *argv, "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and msg in err


def test_certificate_travels_into_the_export_and_the_report_shows_every_result(tiny_run, tmp_path, capsys):
    """A verify of this checkpoint goes into the export's manifest; another step's is refused; the report is one
    page with every figure embedded (each decodes as a PNG), no address outside it, and the commands listed."""
    import base64
    import io
    import re

    from matplotlib.image import imread

    assert main(["verify", str(tiny_run), "--epsilon", "0.05", "--beta", "0.01", "--n", "300", "--calibration",
                 "100", "--tau", "0.5", "--dt", "0.1", "--json", "--no-progress", "--out", str(tiny_run / "vr")]) in (0, 1)
    cert = json.loads(capsys.readouterr().out)
    assert cert["step"] == 6
    assert main(["export", str(tiny_run), "--out", str(tiny_run / "exp"), "--format", "jax", "--certificate",
                 str(tiny_run / "vr" / "verify.json"), "--json"]) == 0
    man = json.loads(capsys.readouterr().out)
    assert man["certificate"]["delta"] == cert["delta"] and man["certificate"]["epsilon"] == 0.05
    assert man["certificate"]["controller"] == cert["policy"] and "V(x, 0.5) >=" in man["certificate"]["covers"]
    stale = tmp_path / "verify.json"
    stale.write_text(json.dumps({**cert, "step": 3}))
    assert main(["export", str(tiny_run), "--out", str(tmp_path / "e2"), "--format", "jax",
                 "--certificate", str(stale)]) == 2
    assert "certifies step 3" in capsys.readouterr().err and not (tmp_path / "e2").exists()
    other = tmp_path / "other.json"  # the same step of another network (another seed's run, say)
    other.write_text(json.dumps({**cert, "params_sha256": "0" * 64}))
    assert main(["export", str(tiny_run), "--out", str(tmp_path / "e3"), "--format", "jax",
                 "--certificate", str(other)]) == 2
    err = capsys.readouterr().err.strip()
    assert "certifies other parameters" in err and len(err.splitlines()) == 1 and not (tmp_path / "e3").exists()
    assert man["certificate"]["params_sha256"] == cert["params_sha256"] and len(cert["params_sha256"]) == 64
    assert main(["evaluate", "safety", str(tiny_run), "--n", "50", "--dt", "0.05", "--json"]) == 0
    capsys.readouterr()

    out = tmp_path / "report.html"
    assert main(["report", str(tiny_run), "--out", str(out)]) == 0
    page = out.read_text()
    for section in ("id=run", "id=commands", "id=config", "id=training", "id=certificates", "id=safety",
                    "id=exports"):
        assert section in page, section
    assert "madr verify " in page and "madr export " in page  # the commands that made the results
    shown = "certified share of the box" if cert["certified"] else "share of the box above delta (NOT certified)"
    assert shown in page  # a failed test's level is never shown as a certified share
    srcs = re.findall(r'src="([^"]*)"', page)
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert not re.search(r'(href|src)="(https?:)?//', page)
    for s in srcs:
        img = imread(io.BytesIO(base64.b64decode(s.split(",", 1)[1])), format="png")
        assert img.ndim == 3 and img.shape[0] > 50 and img.shape[1] > 50
    assert len(srcs) >= 3  # training curves, certified volume, cost-error histogram
    before = out.read_bytes()
    assert main(["report", str(tiny_run), "--out", str(out)]) == 2  # never overwritten without --force
    assert "--force" in capsys.readouterr().err and out.read_bytes() == before
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "r2.html")]) == 2
    assert capsys.readouterr().err.count("\n") == 1 and not (tmp_path / "r2.html").exists()


def test_verify_run_is_the_library_behind_madr_verify(tiny_run, tmp_path):
    """The record on disk is the result's; ``to_json`` leaves out only the level curve; errors name parameters."""
    from madr.evaluate.certificate import verify_run
    from madr.training import load_value

    trained = load_value(tiny_run)
    settings = dict(run=str(tiny_run), epsilon=0.05, beta=0.01, n=300, calibration=100, dt=0.1, progress=False)
    for kw, msg in (({"tau": 9.0}, "tau must be in (0, "), ({"adversary": "nowhere"}, "adversary: adversary must be"),
                    ({"n": 100}, "need `n` >= 112")):
        with pytest.raises(ValueError) as err:
            verify_run(trained, tmp_path / "never", **(settings | kw))
        assert msg in str(err.value) and "--" not in str(err.value)
    assert not (tmp_path / "never").exists()
    cert = verify_run(trained, tmp_path / "v", tau=0.3, **settings)
    assert json.loads((tmp_path / "v" / "verify.json").read_text()) == json.loads(json.dumps(cert.record))
    assert json.loads(cert.to_json()) == {k: v for k, v in json.loads(json.dumps(cert.record)).items() if k != "curve"}
    assert "curve" in cert.record and cert.certified == cert.record["certified"]
    lines = cert.to_markdown().splitlines()
    assert lines[0].startswith("dubins6d (") and lines[1:3] == ["| quantity | value |", "|---|---:|"]
    assert lines[-2] == cert.record["guarantee"] and lines[-1].endswith(str(tmp_path / "v" / "verify.json"))


def test_filter_evaluate_run_is_the_library_behind_madr_evaluate_filter(tiny_run, tmp_path):
    from madr.evaluate.filtering import evaluate_run
    from madr.training import load_value

    trained = load_value(tiny_run)
    with pytest.raises(ValueError, match="^adversary must be value, mpc, zero or a run directory"):
        evaluate_run(trained, tmp_path / "never", adversaries=["nowhere"], n=2, progress=False)
    assert not (tmp_path / "never").exists()
    res = evaluate_run(trained, tmp_path / "f", adversaries=["zero"], n=2, duration=0.3, lookahead=None,
                       progress=False)
    assert json.loads((tmp_path / "f" / "filter.json").read_text()) == json.loads(res.to_json())
    assert res.record["meta"]["lookahead"] == res.record["meta"]["dt"]
    lines = res.to_markdown().splitlines()
    assert lines[0].startswith("dubins6d: ") and lines[-1].endswith(str(tmp_path / "f" / "filter.md"))
    assert (tmp_path / "f" / "filter.md").read_text().strip() in res.to_markdown()
