"""Trainer: ground truth on a small system, determinism, resume, divergence, run directories."""
import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from madr.training.checkpoint import list_checkpoints, read_checkpoint
from madr.training.config import config_from_dict
from madr.training import RunDirError, TrainingDiverged, load_value, train


def tiny(system="integrator1d", **train_over):
    t = {"steps": 30, "batch_size": 256, "lr": 1e-3, "curriculum_steps": 20, "checkpoint_every": 10,
         "log_every": 5, "keep_checkpoints": 10}
    t.update(train_over)
    return config_from_dict({"system": system, "model": {"width": 16, "depth": 2, "omega0": 10.0}, "train": t})


def leaves(tree):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


def test_learned_value_matches_closed_form_on_integrator(tmp_path):
    """1D integrator, disturbance stronger: V = |x| - r - (d_max - u_max) tau for |x| > rate * tau.

    Near x = 0 the residual also admits the non-viscosity extension of that
    formula (a known PINN limitation at the kink of l), so the check covers
    the states whose optimal paths do not pass through the kink.
    """
    cfg = config_from_dict({"system": "integrator1d", "model": {"width": 32, "depth": 2, "omega0": 10.0},
                            "train": {"steps": 1500, "batch_size": 1024, "lr": 1e-3, "curriculum_steps": 750,
                                      "checkpoint_every": 1500, "log_every": 100}})
    train(cfg, tmp_path / "run", progress=False)
    tv = load_value(tmp_path / "run")
    xs = jnp.concatenate([jnp.linspace(-2.0, -0.75, 200), jnp.linspace(0.75, 2.0, 200)])[:, None]
    for tau in (0.25, 0.5, 1.0):
        taus = jnp.full(xs.shape[0], tau)
        err = np.abs(np.asarray(tv.value(xs, taus) - tv.system.exact_value(xs, taus)))
        assert err.max() < 0.02, (tau, err.max())
    # An untrained network of the same shape is far off: the test can fail.
    assert np.abs(np.asarray(tv.system.batch_boundary(xs) - tv.system.exact_value(xs, jnp.ones(400)))).max() > 0.4


def test_time_margin_learns_the_longer_game_and_keeps_the_horizon(tmp_path):
    """train.time_margin = 0.5: PDE times reach 1.5 T, the run's horizon stays T, and the value matches the
    closed form both at tau = T (now inside the trained interval) and at tau = 1.25 T (the longer game)."""
    cfg = config_from_dict({"system": "integrator1d", "model": {"width": 32, "depth": 2, "omega0": 10.0},
                            "train": {"steps": 1500, "batch_size": 1024, "lr": 1e-3, "curriculum_steps": 750,
                                      "checkpoint_every": 1500, "log_every": 100, "time_margin": 0.5}})
    train(cfg, tmp_path / "run", progress=False)
    tv = load_value(tmp_path / "run")
    T = tv.system.horizon
    assert T == 1.0 and tv.config.train.time_margin == 0.5
    log = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert max(r.get("tau_max", 0.0) for r in log) == pytest.approx(1.5 * T)
    xs = jnp.concatenate([jnp.linspace(-2.0, -0.75, 200), jnp.linspace(0.75, 2.0, 200)])[:, None]
    for tau in (0.5, T, 1.25 * T):
        taus = jnp.full(xs.shape[0], tau)
        err = np.abs(np.asarray(tv.value(xs, taus) - tv.system.exact_value(xs, taus)))
        assert err.max() < 0.03, (tau, err.max())


def test_same_seed_same_loss_curve_and_parameters(tmp_path):
    cfg = tiny("dubins6d")
    a = train(cfg, tmp_path / "a", progress=False)
    b = train(cfg, tmp_path / "b", progress=False)
    ma = (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()
    mb = (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()
    strip = lambda lines: [{k: v for k, v in json.loads(l).items() if k != "wall_s"} for l in lines]
    assert strip(ma) == strip(mb)
    assert a.final_loss == b.final_loss
    for x, y in zip(leaves(load_value(tmp_path / "a").params), leaves(load_value(tmp_path / "b").params)):
        np.testing.assert_array_equal(x, y)
    c = train(config_from_dict({**cfg.to_dict(), "train": {**cfg.to_dict()["train"], "seed": 1}}), tmp_path / "c",
              progress=False)
    assert c.final_loss != a.final_loss


def test_resume_after_kill_equals_uninterrupted(tmp_path):
    cfg = tiny("dubins6d")
    train(cfg, tmp_path / "full", progress=False)
    # A run killed just after its step-10 checkpoint: later checkpoints never written,
    # metrics written past the checkpoint, a half-written temporary file left behind.
    shutil.copytree(tmp_path / "full", tmp_path / "killed")
    for step, path in list_checkpoints(tmp_path / "killed"):
        if step > 10:
            path.unlink()
    (tmp_path / "killed" / "summary.json").unlink()
    (tmp_path / "killed" / ".checkpoint_00000020.npz.abc.tmp").write_bytes(b"partial")
    with open(tmp_path / "killed" / "metrics.jsonl", "a") as fh:
        fh.write('{"step": 99, "loss": 1.0')  # cut mid-line
    train(cfg, tmp_path / "killed", resume=True, progress=False)
    full, resumed = load_value(tmp_path / "full"), load_value(tmp_path / "killed")
    assert resumed.step == full.step == 30
    for x, y in zip(leaves(full.params), leaves(resumed.params)):
        np.testing.assert_array_equal(x, y)
    a = read_checkpoint(list_checkpoints(tmp_path / "full")[-1][1])
    b = read_checkpoint(list_checkpoints(tmp_path / "killed")[-1][1])
    for x, y in zip(a["opt"], b["opt"]):
        np.testing.assert_array_equal(x, y)
    steps = [json.loads(l)["step"] for l in (tmp_path / "killed" / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(5, 31, 5))


def test_resume_and_fresh_run_guards(tmp_path):
    cfg = tiny()
    with pytest.raises(RunDirError, match="nothing to resume"):
        train(cfg, tmp_path / "r", resume=True, progress=False)
    train(cfg, tmp_path / "r", progress=False)
    with pytest.raises(RunDirError, match="already holds a run"):
        train(cfg, tmp_path / "r", progress=False)
    other = tiny(lr=5e-4)
    with pytest.raises(RunDirError, match="train.lr: run has 0.001, asked 0.0005"):
        train(other, tmp_path / "r", resume=True, progress=False)


def test_divergence_is_reported_and_not_saved(tmp_path):
    cfg = tiny("dubins6d", lr=1e8, steps=200, checkpoint_every=1)
    with pytest.raises(TrainingDiverged, match="Last good checkpoint"):
        train(cfg, tmp_path / "nan", progress=False)
    saved = list_checkpoints(tmp_path / "nan")
    for _, path in saved:
        assert all(np.all(np.isfinite(a)) for a in read_checkpoint(path)["params"])
    lines = [json.loads(l) for l in (tmp_path / "nan" / "metrics.jsonl").read_text().splitlines()]
    assert lines[-1]["event"] == "diverged"


def test_checkpoint_records_config_objective_and_is_atomic(tmp_path):
    cfg = config_from_dict({**tiny().to_dict(), "objective": "follow"})
    train(cfg, tmp_path / "f", progress=False)
    ckpts = list_checkpoints(tmp_path / "f")
    assert [s for s, _ in ckpts] == [10, 20, 30]
    head = read_checkpoint(ckpts[-1][1])
    assert head["step"] == 30 and head["meta"]["objective"] == "follow"
    assert config_from_dict(head["config"]) == cfg
    assert not list((tmp_path / "f").glob("*.tmp"))
    tv = load_value(ckpts[0][1])
    assert tv.step == 10 and tv.config.objective == "follow"


def test_tensorboard_scalars_of_a_run_and_of_a_resumed_run_have_no_duplicate_step(tmp_path):
    """TensorBoard's own reader finds the JSONL scalars; a run killed after logging past its last checkpoint,
    resumed, has each step once, with the values of the uninterrupted run."""
    import json

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    def scalars(run):
        ea = EventAccumulator(str(run / "tensorboard"), size_guidance={"scalars": 0})
        ea.Reload()
        return {tag: [(e.step, e.value) for e in ea.Scalars(tag)] for tag in ea.Tags()["scalars"]}

    cfg = tiny(steps=20, checkpoint_every=10, log_every=5)
    train(cfg, tmp_path / "a", progress=False, tensorboard=True)
    whole = scalars(tmp_path / "a")
    jsonl = [json.loads(line) for line in (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()]
    assert [s for s, _ in whole["train/loss"]] == [r["step"] for r in jsonl if "event" not in r] == [5, 10, 15, 20]
    assert {"train/loss", "train/tau_max", "train/lr", "train/wall_s"} <= set(whole)
    assert np.allclose([v for _, v in whole["train/loss"]], [r["loss"] for r in jsonl if "event" not in r])

    # Killed after logging step 15 but before the checkpoint at 20: remove what the kill would not have written.
    train(cfg, tmp_path / "b", progress=False, tensorboard=True)
    b = tmp_path / "b"
    (b / "checkpoint_00000020.npz").unlink()
    (b / "summary.json").unlink()
    lines = (b / "metrics.jsonl").read_text().splitlines()
    (b / "metrics.jsonl").write_text("\n".join(lines[:3]) + "\n")  # steps 5, 10, 15 were logged
    train(cfg, b, resume=True, progress=False)  # no flag: the run's tensorboard directory goes on
    resumed = scalars(b)
    assert set(resumed) == set(whole)
    for tag, points in resumed.items():
        steps = [s for s, _ in points]
        assert steps == sorted(set(steps)), tag  # every step once
        if not tag.endswith("wall_s"):
            assert points == whole[tag], tag
