"""`madr refine`: counterexample-guided refinement on the closed-form integrator.

V(x, tau) = max(|x| - (d_max - u_max) tau, 0) - radius: at T = 1 the safe set {V > 0} is |x| > 1, half of the
sampling box [-2, 2]. A correct value's certified share stays at 1/2; a value trained only up to tau = 0.2 T
(optimistic at tau = T) certifies less, and refinement brings it back; a killed refinement resumed equals the
uninterrupted one; the certificate never draws from a seed the refinement used.
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from madr.cli import main
from madr.training.checkpoint import list_checkpoints, read_checkpoint

SLOW = ["--lr", "2e-5", "--pool-share", "0.02"]  # a refinement that has not converged after 3 rounds
SMALL = ["--epsilon", "0.01", "--beta", "0.001", "--n", "3000", "--calibration", "3000", "--no-progress"]


def _train(d: Path, name: str, steps: int, curriculum: int) -> Path:
    cfg = d / f"{name}.yaml"
    cfg.write_text(yaml.safe_dump({"model": {"width": 32, "depth": 2, "omega0": 3.0},
                                   "train": {"steps": steps, "batch_size": 512, "curriculum_steps": curriculum,
                                             "checkpoint_every": steps, "log_every": 100, "lr": 1.0e-3}}))
    assert main(["train", "integrator1d", "--config", str(cfg), "--out", str(d / name), "--no-progress",
                 "--quiet"]) == 0
    return d / name


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("refine")
    return {"good": _train(d, "good", 1500, 1000), "optimistic": _train(d, "optimistic", 300, 1500), "dir": d}


def _refine(capsys, run, out, *extra, steps="200"):
    code = main(["refine", str(run), "--out", str(out), "--steps-per-round", steps, *SMALL, "--json", *extra])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return json.loads(captured.out)


def test_refinement_raises_an_optimistic_values_certified_share(runs, capsys):
    state = _refine(capsys, runs["optimistic"], runs["dir"] / "opt-refined", "--rounds", "2")
    h = state["history"]
    assert h[0]["k"] > 100 and h[0]["certified_share"] < 0.48  # the unrefined loop fails from many V >= 0 states
    assert h[0]["uncorrected_share"] > 0.55                     # because the value is optimistic at tau = T
    assert h[-1]["certified_share"] > h[0]["certified_share"] + 0.02
    assert abs(h[-1]["certified_share"] - 0.5) < 0.01 and h[-1]["k"] < h[0]["k"] / 10
    # the rounds' counterexamples are the failing trajectories: states before failure, time-to-go in [0, T]
    assert h[0]["counterexample_states"] >= h[0]["k"]
    ckpt = read_checkpoint(list_checkpoints(runs["dir"] / "opt-refined")[-1][1])
    xs, taus = ckpt["extra"]["refine.pool_xs"], ckpt["extra"]["refine.pool_taus"]
    assert len(xs) > 0 and np.all((taus >= 0) & (taus <= 1.0)) and np.all(np.abs(xs[:, 0]) <= 2.0 + 1e-6)
    outcomes = ckpt["extra"]["refine.pool_outcomes"]
    assert np.all(outcomes <= 1e-6)  # every pool state lies on a failing rollout before its failure: outcome <= 0
    assert (runs["dir"] / "opt-refined" / "refine.png").stat().st_size > 0


def test_refinement_leaves_a_correct_values_certified_share(runs, capsys):
    state = _refine(capsys, runs["good"], runs["dir"] / "good-refined", "--rounds", "2")
    shares = [h["certified_share"] for h in state["history"]]
    assert abs(shares[0] - 0.5) < 0.01 and all(abs(s - shares[0]) < 0.01 for s in shares)


def test_the_band_search_adds_counterexamples_but_never_moves_delta(runs):
    """``search`` rollouts start in 0 <= V(x, T) <= search_band; their failures join the pool, while delta, k and
    the share come from the uniform calibration alone (identical with and without the search)."""
    import jax.numpy as jnp

    from madr import load_value
    from madr.refine import Refinement, calibrate

    trained = load_value(runs["optimistic"])
    box = np.asarray(trained.system.sample_states(__import__("jax").random.PRNGKey(5), 20_000))
    base = dict(epsilon=0.01, beta=0.001, n=3000, calibration=3000)
    plain = calibrate(trained, Refinement(**base), 11, box)
    band = calibrate(trained, Refinement(**base, search=2000, search_band=0.3), 11, box)
    for key in ("delta", "k", "certified_share", "uncorrected_share", "n_calibration"):
        assert band["stats"][key] == plain["stats"][key], key
    assert band["stats"]["search"] == 2000 and band["stats"]["search_failures"] > 0
    n_plain = len(plain["pool"][0])
    assert band["stats"]["counterexample_states"] == len(band["pool"][0]) > n_plain
    np.testing.assert_array_equal(band["pool"][0][:n_plain], plain["pool"][0])  # the calibration's come first
    xs, taus = band["pool"][0][n_plain:], band["pool"][1][n_plain:]
    starts = xs[np.isclose(taus, 1.0)]                                          # tau = T: a search rollout's start
    v = np.asarray(trained.value(jnp.asarray(starts), jnp.ones(len(starts))))
    assert len(starts) == band["stats"]["search_failures"] and np.all((v >= 0) & (v <= 0.3 + 1e-6))


def test_certificate_seed_is_fresh(runs, capsys):
    out = runs["dir"] / "opt-refined"
    state = json.loads((out / "refine.json").read_text())
    used = {state["train_seed"], *(h["seed"] for h in state["history"])}
    assert state["certificate_seed"] not in used
    code = main(["verify", str(out), *SMALL, "--json", "--out", str(runs["dir"] / "v")])
    m = json.loads(capsys.readouterr().out)
    assert code in (0, 1) and m["seed"] == state["certificate_seed"] and m["refinement"]["fresh"]
    assert str(m["seed"]) in m["guarantee"] and "refined" in m["guarantee"]
    for seed in sorted(used):
        assert main(["verify", str(out), *SMALL, "--seed", str(seed)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "drew this refined run's training data" in err


def test_a_killed_refinement_resumed_equals_the_uninterrupted_one(runs, capsys, tmp_path):
    """Killed inside round 1 of 2, resumed, then extended to 3 rounds with --resume --rounds 3: the same
    rounds and bit-identical parameters as one uninterrupted 3-round refinement."""
    whole = _refine(capsys, runs["optimistic"], tmp_path / "whole", "--rounds", "3", "--patience", "5",
                    *SLOW, steps="40")
    cut = tmp_path / "cut"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "madr.cli", "refine", str(runs["optimistic"]), "--out", str(cut),
                             "--steps-per-round", "40", "--rounds", "2", "--patience", "5", *SLOW, *SMALL],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if any(s > 300 for s, _ in list_checkpoints(cut)):  # round 0 trained and saved: kill in round 1
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the refinement finished before it could be killed"
    assert not (cut / "refine.json").exists()
    two = _refine(capsys, runs["optimistic"], cut, "--rounds", "2", "--patience", "5", *SLOW, "--resume",
                  steps="40")
    assert two["stop_reason"] == "2 rounds done" and len(two["history"]) == 3
    three = _refine(capsys, runs["optimistic"], cut, "--rounds", "3", "--patience", "5", *SLOW, "--resume",
                  steps="40")
    strip = lambda hs: [{k: v for k, v in h.items() if not k.endswith("_s")} for h in hs]
    assert strip(three["history"]) == strip(whole["history"])
    a = read_checkpoint(list_checkpoints(tmp_path / "whole")[-1][1])
    b = read_checkpoint(list_checkpoints(cut)[-1][1])
    assert a["step"] == b["step"] and all(np.array_equal(x, y) for x, y in zip(a["params"], b["params"]))
    # resuming a finished refinement changes nothing; other settings than the stopping rules are refused
    before = {p.name: p.stat().st_mtime_ns for p in cut.glob("checkpoint_*.npz")}
    assert main(["refine", str(runs["optimistic"]), "--out", str(cut), "--steps-per-round", "40", "--rounds", "3",
                 "--patience", "5", *SLOW, *SMALL, "--resume"]) == 0
    assert "already finished" in capsys.readouterr().out
    assert main(["refine", str(runs["optimistic"]), "--out", str(cut), "--steps-per-round", "100", *SMALL,
                 "--resume"]) == 2
    assert "steps_per_round: run has 40, asked 100" in capsys.readouterr().err
    assert {p.name: p.stat().st_mtime_ns for p in cut.glob("checkpoint_*.npz")} == before


@pytest.mark.parametrize("argv,msg", [
    (["--target-share", "1.5"], "--target-share must be in (0, 1]"),
    (["--target-share", "0"], "--target-share must be in (0, 1]"),
    (["--rounds", "0"], "--rounds must be an integer >= 1"),
    (["--steps-per-round", "0"], "--steps-per-round must be an integer >= 1"),
    (["--pool-share", "2"], "--pool-share must be in [0, 1]"),
    (["--policy", "greedy"], "--policy must be one of gradient, lookahead, online-mpc"),
    (["--epsilon", "0"], "--epsilon must be in (0, 1)"),
    (["--n", "10"], "--n=10 is too small"),
    (["--adversary", "nowhere"], "--adversary must be value, mpc or a run directory"),
    (["--search", "-1"], "--search must be an integer >= 0"),
    (["--search-band", "0"], "--search-band must be a finite number > 0"),
])
def test_bad_refine_input_is_one_line_and_writes_nothing(runs, capsys, argv, msg):
    out = runs["dir"] / "never"
    code = main(["refine", str(runs["optimistic"]), "--out", str(out), *argv, "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and msg in err, err
    assert not out.exists()


def test_refining_against_another_games_grid_or_adversary_is_refused(runs, capsys, tmp_path):
    grid = tmp_path / "g.npz"
    assert main(["grid", "point2d", "--grid", "21", "--times", "2", "--out", str(grid), "--no-progress"]) == 0
    other = tmp_path / "other.yaml"
    other.write_text(yaml.safe_dump({"model": {"width": 8, "depth": 1},
                                     "train": {"steps": 2, "batch_size": 16, "curriculum_steps": 1,
                                               "checkpoint_every": 2, "log_every": 1}}))
    assert main(["train", "point2d", "--config", str(other), "--out", str(tmp_path / "p2"), "--no-progress",
                 "--quiet"]) == 0
    capsys.readouterr()
    for argv, msg in ((["--grid", str(grid)], "--grid: "), (["--adversary", str(tmp_path / "p2")], "different game")):
        out = tmp_path / "never"
        code = main(["refine", str(runs["optimistic"]), "--out", str(out), *argv, "--no-progress"])
        err = capsys.readouterr().err.strip()
        assert code == 2 and len(err.splitlines()) == 1 and msg in err, err
        assert not out.exists()
    # and an existing directory is not written into without --resume
    code = main(["refine", str(runs["optimistic"]), "--out", str(runs["dir"] / "opt-refined"), "--no-progress"])
    assert code == 2 and "pass --resume" in capsys.readouterr().err
