"""A safety tool that cannot be fooled: opening a run or a grid runs no code, a non-finite rollout is a failure,
a kill or a full disk loses nothing, processes that disagree do not train, signals end in one line."""
import json
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
import yaml

from madr.cli import main
from madr.files import atomic_write_text, write_json
from madr.grid import GridSolution, GridSolveError, solve_game, solve_grid
from madr.simulate import simulate
from madr.systems import Integrator1D
from madr.training import RunDirError, config_from_dict, load_value, train
from madr.training.checkpoint import CorruptCheckpoint, _digest, latest_checkpoint, read_checkpoint
from madr.training.run import trim_metrics

TINY = {"system": "integrator1d", "model": {"width": 8, "depth": 1, "omega0": 5.0},
        "train": {"steps": 4, "batch_size": 32, "curriculum_steps": 2, "checkpoint_every": 2, "log_every": 2,
                  "keep_checkpoints": 5, "lr": 1e-3}}
MADR = Path(sys.executable).parent / "madr"  # the console script: sys.path as a user's shell gives it


class NanPast(Integrator1D):
    """Integrator1D whose dynamics are NaN inside the failure set (|x| < radius): a rollout that enters it goes
    NaN at the next RK4 stage, where ``min l`` would be NaN and ``NaN <= 0`` is False."""

    name = "nan_past"

    def f(self, x):
        return jnp.where(jnp.abs(x) < self.radius, jnp.nan, 0.0) * jnp.ones_like(x)


class Reciprocal(Integrator1D):
    """x' = 1/x + u + d: infinite speed at x = 0, a grid point of any odd grid over [-2, 2]."""

    name = "reciprocal"

    def f(self, x):
        return 1.0 / x


class Fast(Integrator1D):
    """Finite but enormous drift: the grid solver's CFL step collapses (the wall-clock guard's case)."""

    name = "fast"

    def f(self, x):
        return 1e7 * jnp.cos(x)


def one_error_line(capsys, code, expected_code=2, fragment=None):
    err = capsys.readouterr().err.strip()
    assert code == expected_code, err
    assert "Traceback" not in err
    lines = [l for l in err.splitlines() if l.startswith("madr: error:")]
    assert len(lines) == 1 and err.splitlines()[-1] == lines[0], err
    if fragment:
        assert fragment in lines[0], lines[0]
    return lines[0]


def snapshot(root: Path) -> dict:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def forge(run: Path, dest: Path, system: str, params: dict, checksum: bool = True) -> Path:
    """A copy of ``run`` whose checkpoint headers and config.yaml name ``system`` with ``params``, with the
    checksums recomputed: what anyone who shares a run can write."""
    import shutil

    shutil.copytree(run, dest)
    for ckpt in sorted(dest.glob("checkpoint_*.npz")):
        with np.load(ckpt) as d:
            arrays = {k: np.array(d[k]) for k in d.files}
        header = json.loads(str(arrays.pop("header")))
        header["config"] = {**header["config"], "system": system, "system_params": params}
        if checksum:
            header["sha256"] = _digest(arrays, header)
        arrays["header"] = np.asarray(json.dumps(header))
        np.savez(ckpt, **arrays)
    cfg = yaml.safe_load((dest / "config.yaml").read_text())
    (dest / "config.yaml").write_text(yaml.safe_dump({**cfg, "system": system, "system_params": params}))
    return dest


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    w = tmp_path_factory.mktemp("trust")
    train(config_from_dict(TINY), w / "run", progress=False)
    solve_game(Integrator1D(), 41, np.linspace(0.0, 1.0, 2), progress=False).save(w / "grid.npz")
    solve_game(Integrator1D(), 41, np.linspace(0.0, 1.0, 2), objective="follow", progress=False).save(w / "follow.npz")
    (w / "victim").mkdir()
    (w / "victim" / "keep.txt").write_text("mine")
    forge(w / "run", w / "rmtree", "shutil:rmtree", {"path": str(w / "victim")})
    forge(w / "run", w / "shell", "os:system", {"command": f"touch {w / 'SENTINEL'}"})
    (w / "evil.py").write_text(f"open({str(w / 'IMPORTED')!r}, 'w').close()\n"
                               "from madr.systems import Integrator1D as make\n")
    forge(w / "run", w / "evilrun", "evil:make", {})
    return w


LOADS = [  # every command that opens a run; RUN is replaced by the forged run
    ["evaluate", "safety", "RUN", "--n", "10", "--dt", "0.1"],
    ["evaluate", "brt", "RUN", "--grid", "grid.npz", "--samples", "100"],
    ["plot", "brt", "RUN", "--grid", "grid.npz", "--out", "plots"],
    ["verify", "RUN", "--n", "300", "--epsilon", "0.1", "--beta", "0.01", "--no-progress"],
    ["verify", "run", "--adversary", "RUN", "--n", "300", "--epsilon", "0.1", "--beta", "0.01", "--no-progress",
     "--out", "ELSEWHERE"],
    ["evaluate", "filter", "RUN", "--n", "5", "--no-progress"],
    ["matchup", "integrator1d", "--evaders", "zero", "--pursuers", "zero", "--runs", "RUN", "--initial", "random",
     "--no-progress", "--out", "m"],
]


@pytest.mark.parametrize("forged", ["rmtree", "shell"])
@pytest.mark.parametrize("argv", LOADS, ids=[" ".join(a[:2]) for a in LOADS])
def test_opening_a_forged_run_runs_no_code(world, forged, argv, capsys, monkeypatch, tmp_path):
    """Refused in one line, or (an adversary run, opened with the certified run's own system object, so its
    recorded spec is never built) used as the arrays it holds; either way nothing it names runs."""
    monkeypatch.chdir(world)
    before = snapshot(world)
    code = main([str(world / forged) if a == "RUN" else str(tmp_path) if a == "ELSEWHERE" else a for a in argv])
    if "--adversary" in argv:
        assert code in (0, 1), capsys.readouterr().err  # 1: not certified at this tiny n
    else:
        one_error_line(capsys, code)
    assert not (world / "SENTINEL").exists()
    assert (world / "victim" / "keep.txt").read_text() == "mine"
    assert snapshot(world) == before


def test_load_value_refuses_recorded_import_paths_and_takes_the_callers(world):
    with pytest.raises(RunDirError, match="does not import code named in a file"):
        load_value(world / "shell")
    with pytest.raises(RunDirError, match="does not import code named in a file"):
        load_value(world / "rmtree" / "checkpoint_00000004.npz")
    assert not (world / "SENTINEL").exists() and (world / "victim").is_dir()
    # the caller's own system object opens it (and is checked against the recorded game)
    assert load_value(world / "shell", system=Integrator1D()).step == 4
    with pytest.raises(RunDirError, match="different game"):
        load_value(world / "shell", system=Integrator1D(d_max=0.7))


def test_a_py_file_beside_a_run_is_imported_only_when_the_user_names_it(world):
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    args = [str(MADR), "evaluate", "safety", "evilrun", "--n", "10", "--dt", "0.1"]
    res = subprocess.run(args, cwd=world, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    assert "evil:make" in res.stderr and "--system evil:make" in res.stderr
    assert not (world / "IMPORTED").exists()
    # positive control: named on the command line, the user's module is imported and the run opens
    res = subprocess.run(args + ["--system", "evil:make", "--json"], cwd=world, env=env, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert (world / "IMPORTED").exists()
    (world / "IMPORTED").unlink()
    assert json.loads(res.stdout)["n"] == 10


def test_the_checksum_covers_the_header_and_config_yaml_must_agree(world, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(world / "run", run)
    ckpt = latest_checkpoint(run)
    with np.load(ckpt) as d:
        arrays = {k: np.array(d[k]) for k in d.files}
    header = json.loads(str(arrays["header"]))
    header["config"]["train"]["lr"] = 0.5  # an edit of the header alone
    arrays["header"] = np.asarray(json.dumps(header))
    np.savez(ckpt, **arrays)
    with pytest.raises(CorruptCheckpoint, match="checksum mismatch"):
        read_checkpoint(ckpt)
    shutil.rmtree(run)
    shutil.copytree(world / "run", run)
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    cfg["train"]["lr"] = 0.5
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(RunDirError, match="config.yaml and checkpoint_00000004.npz disagree.*train.lr"):
        load_value(run)


# ----- non-finite is failure ----------------------------------------------------------------------------
def _optimal(system):
    control = lambda xs, t: system.u_max * jnp.sign(xs)
    adversary = lambda xs, t: -system.d_max * jnp.sign(xs)
    return control, adversary


def test_a_game_that_goes_nan_certifies_no_more_than_the_clean_one():
    from madr.evaluate.verify import certify, rollout_min_l

    reports = {}
    for system in (Integrator1D(), NanPast()):
        value = lambda xs: system.exact_value(xs, 1.0) + 0.3  # over-optimistic: some V >= 0 states fail
        u, d = _optimal(system)
        reports[system.name] = certify(system, value, u, d, epsilon=0.05, beta=1e-3, n=1000, n_cal=1000, tau=1.0,
                                       dt=0.05, attempts=2, seed=0, progress=False, volume_samples=20_000)
        # negative control: the raw running minimum of l along the NaN game is NaN, which `<= 0` misses
        if system.name == "nan_past":
            xs = jnp.asarray([[0.9]])
            raw = simulate(system, u, d, xs, 1.0, 0.05).xs[:, 0, 0]
            assert np.isnan(raw).any()
            assert float(rollout_min_l(system, u, d, 1.0, 0.05)(xs)[0]) == -np.inf
    clean, nan = reports["integrator1d"], reports["nan_past"]
    assert nan["certified_volume"] <= clean["certified_volume"] + 1e-12
    assert nan["delta"] >= clean["delta"] - 1e-12
    assert clean["nonfinite_rollouts"] == 0 and clean["calibration_nonfinite"] == 0
    assert nan["calibration_nonfinite"] > 0 and nan["calibration_violations"] >= nan["calibration_nonfinite"]
    assert nan["calibration_violations"] == clean["calibration_violations"]


def test_games_count_nonfinite_runs_as_failures_and_report_them():
    from madr.evaluate.matchup import play_matchups

    system = NanPast()
    u, d = _optimal(system)
    x0 = np.array([[0.9], [1.9], [-0.7]], np.float32)  # the first and last reach the failure set, the middle not
    res = simulate(system, u, d, x0, 1.0, 0.05)
    assert np.isfinite(res.failure_time).tolist() == [True, False, True]
    assert np.isfinite(res.nonfinite_time).tolist() == [True, False, True]
    assert np.all(res.nonfinite_time[[0, 2]] >= res.failure_time[[0, 2]])
    table, _ = play_matchups(system, {"u": u}, {"d": d}, x0, 1.0, 0.05, progress=False)
    assert table["capture_rate"]["u"]["d"] == pytest.approx(200 / 3)
    assert table["nonfinite"]["u"]["d"] == 2


# ----- grids: wrong truth refused ---------------------------------------------------------------------------
def test_an_unrecorded_grid_is_accepted_only_when_asked_and_verify_checks_its_grid_first(world, tmp_path, capsys,
                                                                                          monkeypatch):
    """(The refusals of wrong grids are rows of tests/test_failures.py's table.)"""
    monkeypatch.chdir(world)
    g = GridSolution.load(world / "grid.npz")
    del g.settings["game"]
    g.save(tmp_path / "old.npz")
    one_error_line(capsys, main(["evaluate", "brt", "run", "--grid", str(tmp_path / "old.npz")]),
                   fragment="does not record the game")
    assert main(["evaluate", "brt", "run", "--grid", str(tmp_path / "old.npz"), "--allow-unrecorded-grid",
                 "--samples", "200", "--json"]) == 0
    out = capsys.readouterr()
    assert "records no game fingerprint" in out.err and json.loads(out.out)["iou"] > 0.5
    t0 = time.perf_counter()  # verify refuses a wrong grid before its first rollout
    one_error_line(capsys, main(["verify", "run", "--grid", "follow.npz", "--n", "300", "--epsilon", "0.1",
                                 "--beta", "0.01", "--no-progress"]), fragment="follow objective")
    assert not (world / "run" / "verify").exists() and time.perf_counter() - t0 < 30


def test_grid_solver_refuses_nonfinite_dynamics_and_holds_its_clock(tmp_path, capsys):
    with pytest.raises(GridSolveError, match="not finite at the grid state|passed its limit"):
        solve_grid(Reciprocal(), 41, [0.0, 1.0], progress=False, max_seconds=5.0)
    with pytest.raises(GridSolveError, match="not finite at the grid state"):
        solve_grid(NanPast(), 41, [0.0, 1.0], progress=False)
    t0 = time.perf_counter()
    with pytest.raises(GridSolveError, match="passed its limit of 2 s"):
        solve_grid(Fast(), 41, [0.0, 1.0], progress=False, max_seconds=2.0)
    assert time.perf_counter() - t0 < 30


# ----- nothing lost on a kill or a full disk -----------------------------------------------------------------
def _metrics_lines(n: int) -> list[str]:
    return [json.dumps({"step": k, "loss": 1.0 / k, "pad": "x" * 200}) for k in range(1, n + 1)]


def test_a_kill_while_trimming_metrics_loses_no_line(tmp_path):
    path = tmp_path / "metrics.jsonl"
    lines = _metrics_lines(20_000)  # about 4.5 MB: one trim takes a while
    path.write_text("".join(l + "\n" for l in lines))
    code = (f"import pathlib, sys\nfrom madr.training.run import trim_metrics\n"
            f"path = pathlib.Path({str(path)!r})\ntrim_metrics(path, 10**9)\nprint('trimming', flush=True)\n"
            f"while True:\n    trim_metrics(path, 10**9)\n")
    rng = random.Random(0)
    for _ in range(4):
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "trimming"  # imports done: from here on it trims in a loop
        time.sleep(rng.uniform(0.0, 0.3))
        proc.kill()
        proc.wait()
        assert path.read_text().splitlines() == lines
    # A SIGKILL that lands inside a write leaves its temporary (no handler runs); the next run removes it.
    from madr.training.checkpoint import remove_stale_temporaries

    left = set(tmp_path.glob(".*.tmp"))
    assert set(remove_stale_temporaries(tmp_path)) == left and not list(tmp_path.glob(".*.tmp"))
    trim_metrics(path, 10)  # and the trim itself keeps steps < 10 plus the record at 10
    assert [json.loads(l)["step"] for l in path.read_text().splitlines()] == list(range(1, 11))


def _full_disk(fn_code: str, limit: int, cwd: Path):
    """Run ``fn_code`` in a process whose files may not grow past ``limit`` bytes (a full disk, as the writer
    sees it: the write fails with EFBIG)."""
    code = ("import resource, signal\nsignal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
            f"resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))\n" + fn_code)
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_a_full_disk_leaves_the_old_file_whole_and_no_partial_file(tmp_path):
    lines = _metrics_lines(100)
    (tmp_path / "metrics.jsonl").write_text("".join(l + "\n" for l in lines))
    write_json(tmp_path / "verify.json", {"certified": True, "delta": 0.5})
    res = _full_disk("from madr.training.run import trim_metrics\nfrom pathlib import Path\n"
                     "trim_metrics(Path('metrics.jsonl'), 50)\n", 4096, tmp_path)
    assert res.returncode != 0 and "File too large" in res.stderr
    assert (tmp_path / "metrics.jsonl").read_text().splitlines() == lines
    res = _full_disk("from madr.files import write_json\nwrite_json('verify.json', {'pad': 'x' * 100000})\n",
                     4096, tmp_path)
    assert res.returncode != 0
    assert json.loads((tmp_path / "verify.json").read_text()) == {"certified": True, "delta": 0.5}
    assert not list(tmp_path.glob(".*.tmp"))


def test_outputs_respect_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644
        os.umask(0o077)
        atomic_write_text(tmp_path / "b.txt", "x")
        assert (tmp_path / "b.txt").stat().st_mode & 0o777 == 0o600
    finally:
        os.umask(old)


def test_a_figure_that_cannot_be_written_keeps_the_results(world, tmp_path, capsys, monkeypatch):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(world / "run", run)
    (run / "cost_error.png").mkdir()  # the histogram's path is taken: the figure fails, the table does not
    assert main(["evaluate", "safety", str(run), "--n", "20", "--dt", "0.1", "--json"]) == 0
    out = capsys.readouterr()
    assert "figure not written" in out.err and json.loads(out.out)["histogram"] is None


# ----- several processes -------------------------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_processes_that_disagree_are_refused_and_a_missing_peer_fails_fast(world, tmp_path):
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump({k: v for k, v in TINY.items() if k != "system"}))
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "MADR_JOIN_TIMEOUT_S": "40"}  # both start: room on a loaded CI
    port = _free_port()
    base = [str(MADR), "train", "integrator1d", "--config", "tiny.yaml", "--out", "two", "--no-progress",
            "--coordinator", f"localhost:{port}", "--num-processes", "2"]
    procs = [subprocess.Popen(base + ["--process-id", str(i), "--seed", str(i)], cwd=tmp_path, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 2, err
        assert "madr: error: the processes of this job disagree" in err and "Traceback" not in err
    assert not (tmp_path / "two").exists()
    t0 = time.perf_counter()
    res = subprocess.run(base + ["--process-id", "0"], cwd=tmp_path, env={**env, "MADR_JOIN_TIMEOUT_S": "8"},
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and time.perf_counter() - t0 < 60
    err = res.stderr.strip().splitlines()
    assert err[-1].startswith("madr: error: not every process joined") and not any("@" in l for l in err), err


# ----- signals ----------------------------------------------------------------------------------------------
SIGNALLED = [
    ["train", "integrator1d", "--config", "tiny.yaml", "--steps", "400", "--out", "sig", "--no-progress"],
    ["verify", "RUN", "--n", "20000", "--epsilon", "0.01", "--beta", "0.001", "--no-progress"],
    ["matchup", "drone20d", "--evaders", "zero", "--pursuers", "random", "--n", "2000", "--no-progress",
     "--out", "m"],
]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_ends_a_command_with_one_line(world, tmp_path, sig):
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump({k: v for k, v in TINY.items() if k != "system"}))
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    rng = random.Random(int(sig))
    for argv in SIGNALLED:
        argv = [str(world / "run") if a == "RUN" else a for a in argv]
        p = subprocess.Popen([str(MADR), *argv], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
        time.sleep(rng.uniform(3.0, 5.0))
        p.send_signal(sig)
        _, err = p.communicate(timeout=120)
        if p.returncode in (0, 1) and "madr: error: " not in err:
            continue  # finished before the signal (verify: 1 = not certified)
        assert p.returncode == (130 if sig == signal.SIGINT else 143), (argv[0], p.returncode, err[-2000:])
        assert err.strip().splitlines()[-1].startswith("madr: error: "), err[-2000:]
        assert "Traceback" not in err
        assert not list(tmp_path.rglob(".*.tmp"))


def _computing_with_signal_handlers() -> subprocess.Popen:
    """A Python process with madr's signal handlers, inside one long compiled call (minutes) when this returns."""
    code = ("import numpy as np, jax, jax.numpy as jnp\n"
            "from madr.cli import install_signal_handlers\n"
            "install_signal_handlers()\n"
            "m = jnp.eye(256) * 0.5\n"
            "f = jax.jit(lambda x: jax.lax.fori_loop(0, 10_000_000, lambda i, a: jnp.tanh(a @ m + 1.0), x))\n"
            "print('computing', flush=True)\n"
            "print(np.asarray(f(jnp.ones((256, 256))))[0, 0])\n")
    p = subprocess.Popen([sys.executable, "-c", code], env={**os.environ, "JAX_PLATFORMS": "cpu"},
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "computing"
    time.sleep(2.0)  # compiled and computing
    return p


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_ends_the_command_inside_a_long_compiled_call(sig):
    """Python runs a signal handler only between the main thread's bytecodes; waiting on a long XLA computation
    (``np.asarray`` of a pending result) is one call, so without the watcher thread this process ran on for the
    whole computation (measured: still running 15 s after SIGTERM). With it, one line and the exit code at once."""
    p = _computing_with_signal_handlers()
    t0 = time.perf_counter()
    p.send_signal(sig)
    try:
        out, err = p.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        pytest.fail("the process was still running 20 s after the signal")
    assert time.perf_counter() - t0 < 5.0
    assert p.returncode == (130 if sig == signal.SIGINT else 143), err
    assert err.strip().splitlines() == [f"madr: error: {'interrupted' if sig == signal.SIGINT else 'terminated'}; "
                                        "nothing was left half-written"], err
    assert out == ""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_ends_the_command_when_no_one_reads_its_stderr(sig):
    """A parent killed before its ``madr`` child (a harness, a closed terminal) leaves the child's stderr a pipe
    with no reader: writing the one line fails (EPIPE). The process must leave all the same; before, the thread
    that failed died holding the leaving lock and the other waited on it for ever (measured: a ``madr train``
    asleep at 0% CPU long after SIGTERM, and this test still running 20 s after the signal)."""
    p = _computing_with_signal_handlers()
    p.stderr.close()  # no reader left: the child's line to stderr cannot be written
    t0 = time.perf_counter()
    p.send_signal(sig)
    try:
        p.wait(timeout=20)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
        pytest.fail("the process was still running 20 s after the signal")
    assert time.perf_counter() - t0 < 5.0
    assert p.returncode == (130 if sig == signal.SIGINT else 143)
    assert p.stdout.read() == ""


# ----- edges (the one-line table for bad numbers and flags is tests/test_failures.py's CASES) ---------------------
def test_a_header_that_does_not_fit_its_arrays_and_odd_metrics_lines(world, tmp_path, capsys):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(world / "run", run)
    for ckpt in run.glob("checkpoint_*.npz"):  # a wider network recorded than stored, checksum recomputed
        with np.load(ckpt) as d:
            arrays = {k: np.array(d[k]) for k in d.files}
        header = json.loads(str(arrays.pop("header")))
        header["config"]["model"]["width"] = 16
        header["sha256"] = _digest(arrays, header)
        arrays["header"] = np.asarray(json.dumps(header))
        np.savez(ckpt, **arrays)
    (run / "config.yaml").unlink()
    one_error_line(capsys, main(["evaluate", "safety", str(run), "--n", "10"]), fragment="do not fit")
    run2 = tmp_path / "run2"
    shutil.copytree(world / "run", run2)
    with open(run2 / "metrics.jsonl", "a") as fh:
        fh.write("[1, 2]\n\"text\"\n")
    assert main(["plot", "training", str(run2)]) == 0
    assert (run2 / "training.png").is_file()
