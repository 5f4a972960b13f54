"""Bad inputs and faults through the CLI, as a user meets them: one line on stderr, the right exit code, no
traceback, and no file outside the run's own directory changed."""
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

TINY = {"model": {"width": 8, "depth": 1, "omega0": 5.0},
        "train": {"steps": 6, "batch_size": 32, "curriculum_steps": 4, "checkpoint_every": 2, "log_every": 3,
                  "keep_checkpoints": 5, "lr": 1e-3}}


def madr(args, cwd, timeout=300):
    """The CLI as its own process (exit codes, locks, warnings as a user sees them)."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    cmd = [sys.executable, "-c", "import sys; from madr.cli import main; sys.exit(main())", *args]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def madr_here(args, cwd):
    """The CLI in this process, run from ``cwd``: the same ``main`` without an interpreter start per case."""
    import contextlib
    import io

    from madr.cli import main

    out, err, old = io.StringIO(), io.StringIO(), os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(list(args))
            except SystemExit as exc:  # argparse's own errors
                code = exc.code
    finally:
        os.chdir(old)
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def snapshot(root: Path, skip: Path | None = None) -> dict:
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and not (skip and (p == skip or skip in p.parents)):
            out[str(p.relative_to(root))] = p.read_bytes()
    return out


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A finished tiny run, a grid of its game, a grid of another game, and files of several kinds."""
    w = tmp_path_factory.mktemp("world")
    (w / "tiny.yaml").write_text(yaml.safe_dump(TINY))
    assert madr_here(["train", "integrator1d", "--config", "tiny.yaml", "--out", "run", "--no-progress"],
                     w).returncode == 0
    assert madr_here(["grid", "integrator1d", "--grid", "41", "--times", "2", "--out", "grid.npz", "--no-progress"],
                     w).returncode == 0
    assert madr_here(["grid", "integrator1d", "--grid", "41", "--times", "2", "--param", "d_max=0.7", "--out",
                      "other.npz", "--no-progress"], w).returncode == 0
    assert madr_here(["grid", "point2d", "--grid", "11", "--times", "2", "--out", "p2.npz", "--no-progress"],
                     w).returncode == 0
    assert madr_here(["grid", "integrator1d", "--grid", "41", "--times", "2", "--objective", "follow", "--out",
                      "follow.npz", "--no-progress"], w).returncode == 0
    from madr.grid import GridSolution

    g = GridSolution.load(w / "grid.npz")
    g.values = np.full_like(g.values, np.nan)
    g.save(w / "nan.npz")  # what a solver that went NaN would have saved before it refused to
    g = GridSolution.load(w / "grid.npz")
    del g.settings["game"]
    g.save(w / "old.npz")  # a grid from before madr recorded the game
    with np.load(w / "grid.npz") as d:
        arrays = {k: np.array(d[k]) for k in d.files}
    np.savez(w / "strings.npz", **{**arrays, "values": arrays["values"].astype(str)})
    (w / "dup.yaml").write_text("model: {width: 8}\ntrain:\n  lr: 1.0e-3\n  lr: 1.0e-2\n")
    (w / "int.yaml").write_text(yaml.safe_dump({"system": "integrator1d", **TINY}))
    (w / "list.yaml").write_text("- 1\n- 2\n")
    (w / "latin1.yaml").write_bytes("model: {width: 8}\n# caf\xe9\n".encode("latin-1"))
    (w / "notagrid.npz").write_bytes(b"PK\x03\x04 not really")
    shutil.copy(w / "grid.npz", w / "cut.npz")
    data = (w / "cut.npz").read_bytes()
    (w / "cut.npz").write_bytes(data[: len(data) // 2])
    (w / "afile").write_text("mine")
    (w / "userdir").mkdir()
    (w / "userdir" / "metrics.jsonl").write_text("my own data\n")
    (w / "userdir" / "config.yaml").write_text("my: notes\n")
    return w


CASES = [
    # id, argv, exit code, message fragment, the run directory the command may write (None: nothing)
    ("out-is-a-file", ["train", "integrator1d", "--config", "tiny.yaml", "--out", "afile"], 2, "is a file", None),
    ("out-not-a-run", ["train", "integrator1d", "--config", "tiny.yaml", "--out", "userdir"], 2,
     "not a madr run", None),
    ("existing-run-without-resume", ["train", "integrator1d", "--config", "tiny.yaml", "--out", "run"], 2,
     "already holds a run", None),
    ("config-vs-command-line", ["train", "point2d", "--config", "int.yaml", "--out", "new"], 2,
     "is for system 'integrator1d', but the command line names 'point2d'", None),
    ("yaml-top-level-list", ["train", "integrator1d", "--config", "list.yaml", "--out", "new"], 2,
     "must hold a mapping", None),
    ("yaml-not-utf8", ["train", "integrator1d", "--config", "latin1.yaml", "--out", "new"], 2, "not UTF-8", None),
    ("seed-past-32-bits", ["train", "integrator1d", "--config", "tiny.yaml", "--seed", "4294967296", "--out", "new"],
     2, "train.seed must be an integer in [0, 2**32 - 1]", None),
    ("bad-system-param-value", ["grid", "integrator1d", "--param", "u_max=fast", "--out", "g.npz"], 2,
     "u_max", None),
    ("unknown-system-param", ["grid", "integrator1d", "--param", "umax=1", "--out", "g.npz"], 2,
     "not a parameter of integrator1d", None),
    ("huge-batch-oom", ["train", "integrator1d", "--config", "tiny.yaml", "--set", "train.batch_size=100000000",
                        "--set", "model.width=4096", "--out", "new"], 1, "GiB are free", None),
    ("grid-hours", ["grid", "integrator1d", "--grid", "1000000", "--out", "g.npz"], 2, "over --max-hours", None),
    ("grid-terabytes", ["grid", "point2d", "--grid", "1000000", "--out", "g.npz"], 2, "GiB", None),
    ("grid-of-other-game", ["evaluate", "brt", "run", "--grid", "other.npz", "--samples", "100"], 2,
     "describe different games", None),
    ("plot-grid-of-other-game", ["plot", "brt", "run", "--grid", "other.npz", "--out", "plots"], 2,
     "describe different games", None),
    ("grid-of-wrong-dimension", ["evaluate", "brt", "run", "--grid", "p2.npz", "--samples", "100"], 2,
     "state_dim", None),
    ("truncated-grid", ["evaluate", "brt", "run", "--grid", "cut.npz"], 2, "not a readable madr grid", None),
    ("not-a-grid", ["evaluate", "brt", "run", "--grid", "notagrid.npz"], 2, "not a readable madr grid", None),
    ("missing-grid", ["evaluate", "brt", "run", "--grid", "nope.npz"], 2, "does not exist", None),
    ("matchup-missing-grid", ["matchup", "dubins6d", "--evaders", "zero", "--pursuers", "dp", "--grid", "nope.npz"],
     2, "does not exist", None),
    ("matchup-n-0", ["matchup", "drone20d", "--evaders", "zero", "--pursuers", "zero", "--n", "0"], 2,
     "--n must be an integer >= 1", None),
    ("matchup-dt-0", ["matchup", "drone20d", "--evaders", "zero", "--pursuers", "zero", "--dt", "0"], 2,
     "--dt must be > 0", None),
    ("matchup-duration-negative", ["matchup", "drone20d", "--evaders", "zero", "--pursuers", "zero",
                                   "--duration", "-1"], 2, "--duration must be at least one step", None),
    ("safety-dt-0", ["evaluate", "safety", "run", "--dt", "0"], 2, "--dt must be > 0", None),
    ("unknown-system", ["train", "integrator7d", "--out", "new"], 2, "unknown system 'integrator7d'", None),
    ("resume-finished", ["train", "integrator1d", "--resume", "--out", "run"], 0, None, None),
    # numbers and flags that once gave a traceback or were accepted
    ("verify-dt-nan", ["verify", "run", "--dt", "nan"], 2, "--dt must be > 0", None),
    ("verify-seed-2**64", ["verify", "run", "--seed", str(2**64)], 2, "--seed must be an integer in [0, 2**32 - 1]",
     None),
    ("verify-seed-negative", ["verify", "run", "--seed", "-1"], 2, "--seed must be an integer in [0, 2**32 - 1]", None),
    ("verify-n-not-a-number", ["verify", "run", "--n", "ten"], 2, "argument --n: invalid int value", None),
    ("verify-grid-of-other-objective", ["verify", "run", "--grid", "follow.npz", "--n", "300", "--epsilon", "0.1",
                                        "--beta", "0.01"], 2, "follow objective", None),
    ("filter-seed-negative", ["evaluate", "filter", "run", "--seed", "-1"], 2,
     "--seed must be an integer in [0, 2**32 - 1]", None),
    ("filter-rate-nan", ["evaluate", "filter", "run", "--rate", "nan"], 2, "--rate must be > 0", None),
    ("filter-duration-0", ["evaluate", "filter", "run", "--duration", "0"], 2, "--duration must be > 0", None),
    ("safety-n-1e13", ["evaluate", "safety", "run", "--n", str(10**13)], 2, "--n must be an integer <= ", None),
    ("matchup-duration-inf", ["matchup", "drone20d", "--evaders", "zero", "--pursuers", "zero", "--duration", "inf"],
     2, "--duration must be at least one step", None),
    ("coordinator-not-a-host", ["train", "integrator1d", "--out", "new", "--coordinator", "not a host",
                                "--num-processes", "2", "--process-id", "0"], 2, "--coordinator must be HOST:PORT", None),
    ("yaml-duplicate-key", ["train", "integrator1d", "--config", "dup.yaml", "--out", "new"], 2, "duplicate key 'lr'",
     None),
    ("grid-max-hours-nan", ["grid", "integrator1d", "--max-hours", "nan", "--out", "g.npz"], 2,
     "--max-hours must be > 0", None),
    ("grid-string-values", ["evaluate", "brt", "run", "--grid", "strings.npz"], 2, "must hold numbers", None),
    ("grid-all-nan", ["evaluate", "brt", "run", "--grid", "nan.npz"], 2, "not finite", None),
    ("grid-without-fingerprint", ["evaluate", "brt", "run", "--grid", "old.npz"], 2, "does not record the game", None),
    ("grid-follow-vs-avoid", ["evaluate", "brt", "run", "--grid", "follow.npz"], 2, "follow objective", None),
    ("safety-grid-of-other-objective", ["evaluate", "safety", "run", "--grid", "follow.npz", "--n", "100"], 2,
     "follow objective", None),
    ("train-reach-without-target", ["train", "integrator1d", "--config", "tiny.yaml", "--objective", "reach_avoid",
                                    "--out", "new"], 2,
     "needs a target g(x)", None),
    ("grid-reach-without-target", ["grid", "integrator1d", "--objective", "reach", "--out", "g.npz"], 2,
     "needs a target g(x)", None),
    ("grid-points-not-numbers", ["grid", "integrator1d", "--grid", "41x", "--out", "g.npz"], 2,
     "one integer or one per dimension", None),
    ("grid-points-per-dim-count", ["grid", "point2d", "--grid", "41,41,41", "--out", "g.npz"], 2,
     "--grid must be one count or 2 (one per dimension of point2d: x, y), got 41,41,41", None),
    ("grid-bounds-syntax", ["grid", "integrator1d", "--bounds", "x=-3", "--out", "g.npz"], 2,
     "--bounds: expected STATE=LO:HI", None),
    ("grid-bounds-unknown-state", ["grid", "integrator1d", "--bounds", "v=-3:3", "--out", "g.npz"], 2,
     "--bounds: 'v' is not a state of integrator1d (its states: x)", None),
    ("grid-bounds-inside-the-box", ["grid", "integrator1d", "--bounds", "x=-1:3", "--out", "g.npz"], 2,
     "must contain the sampling box's -2:2", None),
    ("grid-bounds-nan", ["grid", "integrator1d", "--bounds", "x=nan:3", "--out", "g.npz"], 2,
     "x needs finite lo < hi", None),
    ("grid-bounds-angle", ["grid", "dubins_goal3d", "--bounds", "theta=-4:4", "--out", "g.npz"], 2,
     "theta is an angle", None),
    ("grid-bounds-through-a-reduction", ["grid", "dubins6d", "--bounds", "x_e=-4:4", "--out", "g.npz"], 2,
     "solved through its reduction", None),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_cli_failure_table(world, case):
    """In this process through ``main``; ``test_cli_failure_table_as_processes`` runs a few rows as processes."""
    check_failure_case(world, case, madr_here)


AS_PROCESSES = ("out-is-a-file", "huge-batch-oom", "unknown-system", "resume-finished")


@pytest.mark.parametrize("case", [c for c in CASES if c[0] in AS_PROCESSES], ids=list(AS_PROCESSES))
def test_cli_failure_table_as_processes(world, case):
    check_failure_case(world, case, madr)


def check_failure_case(world, case, run):
    name, argv, code, fragment, own = case
    before = snapshot(world)
    res = run(argv, world)
    err = res.stderr.strip()
    assert res.returncode == code, (res.stdout, res.stderr)
    assert "Traceback" not in res.stderr
    if code:
        lines = [l for l in err.splitlines() if l.startswith("madr: error:")]
        assert len(lines) == 1 and err.splitlines()[-1] == lines[0], err
        if fragment:
            assert fragment in lines[0], lines[0]
    else:
        assert "already finished" in res.stdout
    assert snapshot(world) == before, "a file outside the run's own directory changed"
    assert not (world / "new").exists() and not (world / "g.npz").exists()


def test_second_writer_is_refused_while_the_first_trains(world, tmp_path):
    shutil.copy(world / "tiny.yaml", tmp_path / "tiny.yaml")
    cfg = dict(TINY, train={**TINY["train"], "steps": 100_000, "checkpoint_every": 100_000, "log_every": 1000})
    (tmp_path / "long.yaml").write_text(yaml.safe_dump(cfg))
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    first = subprocess.Popen([sys.executable, "-c", "import sys; from madr.cli import main; sys.exit(main())",
                              "train", "integrator1d", "--config", "long.yaml", "--out", "run", "--no-progress"],
                             cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 120
        while not (tmp_path / "run" / "metrics.jsonl").exists() and time.time() < deadline:
            time.sleep(0.2)
        assert (tmp_path / "run" / ".madr.lock").exists()
        before = snapshot(tmp_path / "run")
        second = madr(["train", "integrator1d", "--config", "long.yaml", "--out", "run", "--no-progress"], tmp_path)
        assert second.returncode == 2 and "in use by another madr process (pid" in second.stderr
        assert "Traceback" not in second.stderr
        assert snapshot(tmp_path / "run").keys() == before.keys()
    finally:
        first.kill()
        first.wait()
    # the killed process holds nothing: the directory is free again (its lock file is stale, not held)
    res = madr(["train", "integrator1d", "--config", "tiny.yaml", "--out", "run2", "--no-progress"], tmp_path)
    assert res.returncode == 0


def test_corrupt_newest_checkpoint_falls_back_and_stale_tmp_is_removed(world, tmp_path):
    from madr.training import load_value
    from madr.training.checkpoint import list_checkpoints, read_checkpoint

    run = tmp_path / "run"
    shutil.copytree(world / "run", run)
    ckpts = list_checkpoints(run)
    newest = ckpts[-1][1]
    data = bytearray(newest.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte: still a zip, wrong contents
    newest.write_bytes(bytes(data))
    with pytest.warns(UserWarning, match="skipping"):
        tv = load_value(run)
    assert tv.step == ckpts[-2][0]
    # a well-formed file whose contents changed: the stored sha256 no longer matches
    with np.load(ckpts[-2][1]) as d:
        arrays = {k: np.array(d[k]) for k in d.files}
    arrays["params_0000"] = arrays["params_0000"] + 1.0
    np.savez(newest, **arrays)
    (run / "summary.json").unlink()
    (run / ".checkpoint_00000006.npz.abc.tmp").write_bytes(b"partial")
    res = madr(["train", "integrator1d", "--resume", "--out", str(run), "--no-progress"], tmp_path)
    assert res.returncode == 0, res.stderr
    assert "skipping" in res.stderr and "checksum mismatch" in res.stderr
    assert not list(run.glob(".*.tmp"))
    a = read_checkpoint(list_checkpoints(world / "run")[-1][1])
    b = read_checkpoint(list_checkpoints(run)[-1][1])
    for x, y in zip(a["params"], b["params"]):
        np.testing.assert_array_equal(x, y)


def test_metrics_after_resume_equal_an_uninterrupted_run(tmp_path):
    """checkpoint_every (4) not a multiple of log_every (3): the loss window travels in the checkpoint."""
    import json

    from madr.training import train
    from madr.training.checkpoint import list_checkpoints
    from madr.training.config import config_from_dict

    cfg = config_from_dict({"system": "integrator1d", **TINY,
                            "train": {**TINY["train"], "steps": 12, "checkpoint_every": 4, "log_every": 3}})
    train(cfg, tmp_path / "a", progress=False)
    train(cfg, tmp_path / "b", progress=False)
    for step, path in list_checkpoints(tmp_path / "b"):
        if step > 4:
            path.unlink()
    (tmp_path / "b" / "summary.json").unlink()
    lines = (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()
    (tmp_path / "b" / "metrics.jsonl").write_text("\n".join(lines[:2]) + "\n")
    train(cfg, tmp_path / "b", resume=True, progress=False)
    strip = lambda p: [{k: v for k, v in json.loads(l).items() if k != "wall_s"} for l in p.read_text().splitlines()]
    assert strip(tmp_path / "a" / "metrics.jsonl") == strip(tmp_path / "b" / "metrics.jsonl")
