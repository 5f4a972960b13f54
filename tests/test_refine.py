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


# ----- reach and reach-avoid values: the counterexample is a loop that does not win the objective's event ------
def test_reach_avoid_counterexamples_follow_the_objectives_payoff():
    """Hand-made margins of four rollouts (steps 0..4): one enters the target (h > 0) and never fails (won);
    one enters the target and then goes non-finite (a failure, never a pass); one touches l <= 0 at step 1 and
    enters the target later (failed; kept up to step 1); one never enters the target (failed; all of it kept).
    Outcomes are the brute-force suffix payoffs max_s min(h_s, min_{k <= r <= s} l_r)."""
    from madr.objectives import get_objective
    from madr.refine import _counterexamples

    inf = np.inf
    ls = np.array([[1.0, 1.0, 1.0, 1.0], [0.8, -0.1, 0.9, 0.7], [0.6, 0.5, 0.9, 0.6], [0.5, 0.6, 0.8, 0.5],
                   [0.4, 0.7, -inf, 0.4]], np.float32)
    hs = np.array([[-0.5, -0.5, -0.5, -0.5], [-0.2, -0.3, -0.4, -0.4], [0.1, 0.2, -0.2, -0.3],
                   [0.2, 0.3, 0.1, -0.2], [0.3, 0.4, 0.2, -0.1]], np.float32)
    hs[4, 2] = np.nan  # the non-finite state of rollout 2 (its l is -inf, as madr.simulate writes it)
    xs = np.arange(5 * 4, dtype=np.float32).reshape(5, 4, 1)
    bad, (ce_x, ce_tau, ce_o) = _counterexamples(xs, ls, 1.0, 0.25, get_objective("reach_avoid"), hs)
    assert bad.tolist() == [False, True, True, True]

    def brute(j, k):
        if not np.all(np.isfinite(ls[k:, j]) & np.isfinite(hs[k:, j])):
            return -1e3
        return max(min(hs[s, j], ls[k:s + 1, j].min()) for s in range(k, 5))

    # kept: rollout 1 up to its failure at step 1, rollout 2 up to its non-finite step 4, rollout 3 all of it
    expect = [(k, j) for j, last in ((1, 1), (2, 4), (3, 4)) for k in range(last + 1)]
    got = sorted(zip(ce_x[:, 0].tolist(), ce_tau.tolist(), ce_o.tolist()))
    want = sorted((float(xs[k, j, 0]), 1.0 - 0.25 * k, brute(j, k)) for k, j in expect)
    assert len(got) == len(want)
    np.testing.assert_allclose(np.array(got), np.array(want), rtol=0, atol=1e-6)
    assert np.all(ce_o <= 0)
    # the avoid objective on the same margins: a rollout fails iff l <= 0 somewhere, kept up to its first failure
    bad_a, (xa, _, oa) = _counterexamples(xs, ls, 1.0, 0.25)
    assert bad_a.tolist() == [False, True, True, False]
    assert sorted(xa[:, 0].tolist()) == sorted(float(xs[k, j, 0]) for j, f in ((1, 1), (2, 4)) for k in range(f + 1))
    assert np.all(oa <= 0)


def test_refinement_raises_an_optimistic_reach_avoid_values_certified_share(tmp_path, capsys):
    """reach_integrator1d's reach-avoid value at T = 1 s: V > 0 on |x| < 0.75 (closed form), 37.5% of the box.
    Trained 300 steps with a curriculum of 1,500 it claims more; refined, the loop that does not enter the
    target in time is a counterexample, and the share comes back to the truth; the certificate of the refined
    run names the event, and what it certifies lies in the true set up to its epsilon."""
    import jax.numpy as jnp

    from madr import load_value
    from madr.systems.reach import ReachIntegrator1D

    cfg = tmp_path / "ra.yaml"
    cfg.write_text(yaml.safe_dump({"objective": "reach_avoid", "model": {"width": 32, "depth": 2, "omega0": 3.0},
                                   "train": {"steps": 300, "batch_size": 512, "curriculum_steps": 1500,
                                             "checkpoint_every": 300, "log_every": 100, "lr": 1.0e-3}}))
    run = tmp_path / "ra"
    assert main(["train", "reach_integrator1d", "--config", str(cfg), "--out", str(run), "--no-progress",
                 "--quiet"]) == 0
    capsys.readouterr()
    state = _refine(capsys, run, tmp_path / "ra-refined", "--rounds", "2", "--labels", "outcome")
    h = state["history"]
    assert h[0]["k"] > 100 and h[0]["uncorrected_share"] > 0.39        # optimistic: its loop loses from many
    assert h[-1]["k"] < h[0]["k"] / 10 and abs(h[-1]["certified_share"] - 0.375) < 0.01
    ckpt = read_checkpoint(list_checkpoints(tmp_path / "ra-refined")[-1][1])
    assert np.all(ckpt["extra"]["refine.pool_outcomes"] <= 1e-6)
    code = main(["verify", str(tmp_path / "ra-refined"), *SMALL, "--json", "--out", str(tmp_path / "v")])
    m = json.loads(capsys.readouterr().out)
    assert code == 0 and m["certified"] and m["objective"] == "reach_avoid" and "g < 0" in m["event"]
    tv = load_value(tmp_path / "ra-refined")
    xs = jnp.linspace(-2.0, 2.0, 40_001)[:, None]
    v = np.asarray(tv.value(xs, jnp.ones(len(xs))))
    exact = np.asarray(ReachIntegrator1D().exact_value(xs, 1.0, "reach_avoid"))
    assert np.mean((v >= m["delta"]) & (exact <= 0)) <= 0.01          # what it certifies is (nearly) won
    assert abs(np.mean(v >= m["delta"]) - 0.375) < 0.01


def test_refining_a_follow_value_is_refused_in_one_line(tmp_path, capsys):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text("model: {width: 8, depth: 1}\ntrain: {steps: 4, batch_size: 16, curriculum_steps: 2, "
                   "checkpoint_every: 4}\n")
    assert main(["train", "integrator1d", "--config", str(cfg), "--objective", "follow", "--out",
                 str(tmp_path / "f"), "--no-progress", "--quiet"]) == 0
    capsys.readouterr()
    out = tmp_path / "never"
    assert main(["refine", str(tmp_path / "f"), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "objective avoid, reach, reach_avoid" in err and "follow run" in err, err
    assert not out.exists()


def test_a_madr_value_refined_without_mpc_labels_is_refined_as_a_vanilla_one(tmp_path, capsys):
    """``--no-mpc-labels``: a madr run whose MPC labels start after its training (so its network is the vanilla
    run's, bit for bit) refines to the vanilla refinement's parameters bit for bit; with its labels it refines
    elsewhere and its rounds count the labels made; the setting is recorded and a resume cannot change it."""
    import jax

    from madr import load_value

    def tiny(method):
        cfg = tmp_path / f"{method}.yaml"
        cfg.write_text(yaml.safe_dump({
            "model": {"width": 32, "depth": 2, "omega0": 3.0},
            "train": {"steps": 300, "batch_size": 512, "curriculum_steps": 1500, "checkpoint_every": 300,
                      "log_every": 100, "lr": 1.0e-3},
            "mpc": {"samples": 8, "iterations": 2, "horizon_steps": 4, "dt": 0.05, "dataset_size": 32, "chunk": 16,
                    "start_step": 10_000, "batch_size": 64}}))
        assert main(["train", "integrator1d", "--method", method, "--config", str(cfg), "--out",
                     str(tmp_path / method), "--no-progress", "--quiet"]) == 0
        return tmp_path / method

    def params(run):
        return [np.asarray(p) for p in jax.tree_util.tree_leaves(load_value(run).params)]

    vanilla, madr = tiny("vanilla"), tiny("madr")
    for a, b in zip(params(vanilla), params(madr)):
        np.testing.assert_array_equal(a, b)  # the premise: no label was made in training
    capsys.readouterr()
    one = ["--rounds", "1"]
    plain = _refine(capsys, vanilla, tmp_path / "v-refined", *one, steps="100")
    bare = _refine(capsys, madr, tmp_path / "m-bare", *one, "--no-mpc-labels", steps="100")
    labelled = _refine(capsys, madr, tmp_path / "m-labelled", *one, steps="100")
    assert plain["history"][0]["k"] > 0  # the optimistic value has counterexamples to train on
    assert bare["settings"]["mpc_labels"] is False and labelled["settings"]["mpc_labels"] is True
    assert "labels" not in bare["history"][0] and "labels" not in plain["history"][0]
    assert labelled["history"][0]["labels"]["control"] > 0 and labelled["history"][0]["labels"]["disturbance"] > 0
    for a, b in zip(params(tmp_path / "v-refined"), params(tmp_path / "m-bare")):
        np.testing.assert_array_equal(a, b)
    assert any(not np.array_equal(a, b) for a, b in zip(params(tmp_path / "m-bare"), params(tmp_path / "m-labelled")))
    code = main(["refine", str(madr), "--out", str(tmp_path / "m-bare"), "--resume", "--rounds", "2", *SMALL])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "mpc_labels" in err


def test_rounds_closer_than_min_gain_tie_and_the_result_warns(runs, capsys):
    """min_gain is a share of the box: where every round's share lies within it of the best, the selection cannot
    tell them apart (it keeps the latest), and the result says so; it says nothing where a round is more than
    min_gain below the best, or where the shares are all equal."""
    from madr.refine import select_round, tied_rounds

    small = [{"certified_share": s} for s in (0.0004, 0.0009, 0.0007)]  # a 13D-sized set under the default
    assert select_round(small, 0.002) == 2 and "tie and the latest round is kept" in tied_rounds(small, 0.002)
    assert select_round(small, 1e-4) == 1 and tied_rounds(small, 1e-4) is None
    assert tied_rounds([{"certified_share": 0.3}] * 3, 0.002) is None and tied_rounds(small[:1], 0.002) is None
    code = main(["refine", str(runs["good"]), "--out", str(runs["dir"] / "good-tied"), "--steps-per-round", "200",
                 *SMALL, "--json", "--rounds", "2", "--min-gain", "0.05"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    shares = [h["certified_share"] for h in json.loads(captured.out)["history"]]
    assert 0 < max(shares) - min(shares) <= 0.05, shares  # a correct value: its shares move by sampling only
    assert captured.err.count("madr: warning: the 3 rounds' estimated certified shares") == 1, captured.err
    assert "min_gain 0.05" in captured.err and json.loads(captured.out)["selected_round"] == 2
