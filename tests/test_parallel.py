"""Data parallelism (``madr.parallel``): 4 CPU devices against 1, and a 2-process ``jax.distributed`` run.

Device counts are fixed when JAX starts, so the multi-device checks run in
subprocesses (``--xla_force_host_platform_device_count``) with this
process's environment (PYTHONPATH included). Sizes are tiny: these check
the arithmetic and the plumbing, not speed.
"""
import json
import os
import shutil
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest
import yaml

from madr import parallel as par
from madr.training.checkpoint import list_checkpoints, read_checkpoint
from madr.training.config import ConfigError, config_from_dict
from madr.training import load_value, train
from madr.training.trainer import training_mesh

# mpc.loss l2: with l1, labels that are the network's own cost to go (the last state of a cut
# trajectory) give err = V - label = rounding noise and a gradient sign(err) dV/dtheta of random
# sign, so runs on different device counts part ways after one MPC step (not a sharding error).
TINY = {"system": "dubins6d", "method": "mpc", "model": {"width": 32, "depth": 2, "omega0": 10.0},
        "train": {"steps": 10, "batch_size": 64, "lr": 1e-3, "curriculum_steps": 10},
        "mpc": {"samples": 8, "iterations": 2, "horizon_steps": 4, "dt": 0.05, "dataset_size": 14, "chunk": 6,
                "batch_size": 32, "start_step": 0, "refresh_tau": 10.0, "loss": "l2"}}


def _env(devices: int | None = None) -> dict:
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    flags = [f for f in env.get("XLA_FLAGS", "").split() if "xla_force_host_platform_device_count" not in f]
    if devices:
        flags.append(f"--xla_force_host_platform_device_count={devices}")
    env["XLA_FLAGS"] = " ".join(flags)
    return env


def _python(code: str, devices: int, timeout: float = 300) -> dict:
    """Run ``code`` in a fresh interpreter with ``devices`` CPU devices; it prints one JSON line last."""
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=_env(devices), capture_output=True,
                         text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


FOUR_VS_ONE = """
    import json, jax, jax.numpy as jnp, numpy as np
    from madr import parallel as par
    from madr.training.config import config_from_dict
    from madr.training.trainer import build_model, make_optimizer, make_train_step, make_supervised_step
    from madr.training.supervision import MPCSupervisor
    assert jax.device_count() == 4
    cfg = config_from_dict(%s)
    system, model = build_model(cfg)
    runs = {}
    for n in (1, 4):
        mesh = par.make_mesh(n)
        opt = make_optimizer(cfg.train)
        p = model.init(jax.random.PRNGKey(0))
        s = opt.init(p)
        p, s = par.put((p, s), mesh)
        sup = MPCSupervisor(cfg, model, mesh)
        sup.generate(p, 0, 0.5)
        step = make_train_step(cfg, model, opt, mesh)
        sstep = make_supervised_step(cfg, model, opt, sup, mesh)
        losses = []
        for k in range(3):
            p, s, m = step(p, s, jnp.asarray(k, jnp.int32))
            losses.append(float(m["loss"]))
        for k in range(3, 6):
            p, s, m = sstep(p, s, jnp.asarray(k, jnp.int32), sup.data)
            losses.append(float(m["loss"]))
        runs[n] = dict(losses=losses, params=[np.asarray(x) for x in jax.tree_util.tree_leaves(p)],
                       data=sup.state_arrays(), sharding=str(jax.tree_util.tree_leaves(p)[0].sharding))
    a, b = runs[1], runs[4]
    print(json.dumps({
        "losses": [a["losses"], b["losses"]],
        "param_diff": max(float(np.max(np.abs(x - y))) for x, y in zip(a["params"], b["params"])),
        "param_scale": max(float(np.max(np.abs(x))) for x in a["params"]),
        "label_diff": {k: float(np.max(np.abs(a["data"][k] - b["data"][k]))) for k in a["data"]},
        "labels": int(a["data"]["control.count"]), "sharding": b["sharding"]}))
"""


# The focus options (madr.training.focus): the candidate pool (32 + 4 x 32 = 160) split over the devices.
TINY_FOCUS = {**TINY, "train": {**TINY["train"], "collocation": "boundary"},
              "mpc": {**TINY["mpc"], "start_states": "boundary", "label_loss": "hinge"}}


@pytest.mark.parametrize("cfg", [TINY, TINY_FOCUS], ids=["paper", "focus"])
def test_four_devices_match_one_device(cfg):
    """Same global batch: a few PDE and PDE + MPC steps on 4 devices give 1 device's losses and
    parameters to float32 rounding, and the MPC dataset (chunk 6: padded to 8 for the split) is the same."""
    r = _python(FOUR_VS_ONE % repr(cfg), devices=4)
    assert "'data': 4" in r["sharding"] and "P()" in r["sharding"]  # replicated over the 4-device mesh
    np.testing.assert_allclose(r["losses"][1], r["losses"][0], rtol=1e-5, atol=1e-7)
    assert r["param_diff"] <= 1e-5 * r["param_scale"], r
    assert r["labels"] > 14  # trajectory labels: several per start
    assert max(r["label_diff"].values()) <= 1e-5, r["label_diff"]


def test_trainer_on_four_devices_checks_batch_and_records_devices(tmp_path):
    code = f"""
        import json
        from madr.training.config import config_from_dict, ConfigError
        from madr.training import train, load_value
        cfg = config_from_dict({TINY!r})
        r = train(cfg, {str(tmp_path / 'run')!r}, progress=False)
        bad = cfg.to_dict(); bad["train"]["batch_size"] = 66
        try:
            train(config_from_dict(bad), {str(tmp_path / 'bad')!r}, progress=False)
            err = None
        except ConfigError as e:
            err = str(e)
        print(json.dumps({{"devices": load_value({str(tmp_path / 'run')!r}).meta.get("devices"), "err": err}}))
    """
    r = _python(code, devices=4)
    assert r["devices"] == 4
    assert r["err"] == ("config error: train.batch_size (66) must be a multiple of the number of devices (4); "
                        "change it or set train.devices to a divisor of it")


def test_devices_field_and_flags_are_checked():
    assert config_from_dict({"train": {"devices": 2}}).train.devices == 2
    assert config_from_dict({}).train.devices == "all"
    for bad in ("two", 0, True, 1.5):
        with pytest.raises(ConfigError, match=r"train.devices must be 'all' or an integer >= 1"):
            config_from_dict({"train": {"devices": bad}})
    with pytest.raises(ConfigError, match=r"asked for 5 devices, only 1 available"):
        training_mesh(config_from_dict({"train": {"devices": 5}}))
    assert training_mesh(config_from_dict({})) is None  # one device: the plain jit path
    with pytest.raises(ValueError, match="go together"):
        par.initialize(coordinator="localhost:1234")
    with pytest.raises(ValueError, match=r"process_id must be in \[0, 2\)"):
        par.initialize("localhost:1234", 2, 2)


def test_train_flags_error_is_one_line(capsys):
    from madr.cli import main

    assert main(["train", "dubins6d", "--out", "runs/never", "--coordinator", "localhost:1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "madr: error: --coordinator, --num-processes and --process-id go together (or none: cluster autodetect)"


def test_cluster_detection_from_environment():
    assert not par.cluster_detected({})
    assert not par.cluster_detected({"SLURM_NTASKS": "1", "SLURM_STEP_NODELIST": "n1"})  # one task
    assert not par.cluster_detected({"SLURM_NTASKS": "4"})  # sbatch shell, not an srun step
    assert par.cluster_detected({"SLURM_NTASKS": "4", "SLURM_STEP_NODELIST": "n[1-2]"})
    assert par.cluster_detected({"OMPI_COMM_WORLD_SIZE": "2", "OMPI_MCA_orte_hnp_uri": "x"})
    assert par.cluster_detected({"JAX_COORDINATOR_ADDRESS": "10.0.0.1:1234"})


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _two_processes(cfg_file: Path, out: Path, resume: bool = False):
    """``madr train`` as a 2-process jax.distributed job on localhost (one CPU device each)."""
    port = _free_port()
    cmd = [sys.executable, "-m", "madr.cli", "train", "dubins6d", "--method", "mpc", "--config", str(cfg_file),
           "--out", str(out), "--coordinator", f"localhost:{port}", "--num-processes", "2"]
    if resume:
        cmd.append("--resume")
    procs = [subprocess.Popen(cmd + ["--process-id", str(i)], env=_env(1), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for i in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (o, e) in zip(procs, outs):
        assert p.returncode == 0, e[-3000:]
    return outs


def test_two_processes_train_checkpoint_and_resume(tmp_path):
    """jax.distributed on localhost: 2 processes x 1 device train, process 0 alone writes the run
    directory and the progress bar, a resume from a mid-run checkpoint reaches the uninterrupted
    parameters bit for bit, and both match a one-device run to float32 rounding."""
    cfg = config_from_dict({**TINY, "train": {**TINY["train"], "steps": 8, "checkpoint_every": 4,
                                              "log_every": 2, "keep_checkpoints": 10},
                            "mpc": {**TINY["mpc"], "start_step": 2}})
    cfg_file = tmp_path / "cfg.yaml"
    cfg_file.write_text(yaml.safe_dump(cfg.to_dict()))
    outs = _two_processes(cfg_file, tmp_path / "full")
    assert "%|" in outs[0][1] and "%|" not in outs[1][1]  # progress bar on process 0 only
    assert "done: 8 steps" in outs[0][0] and "done:" not in outs[1][0]  # (Gloo prints its own line)
    full = tmp_path / "full"
    assert [s for s, _ in list_checkpoints(full)] == [4, 8]
    lines = [json.loads(l) for l in (full / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in lines if "loss" in r] == [2, 4, 6, 8]  # written once
    assert read_checkpoint(full / "checkpoint_00000008.npz")["meta"]["devices"] == 2
    assert json.loads((full / "summary.json").read_text())["datasets"] == 1

    killed = tmp_path / "killed"
    shutil.copytree(full, killed)
    for step, path in list_checkpoints(killed):
        if step > 4:
            path.unlink()
    (killed / "summary.json").unlink()
    _two_processes(cfg_file, killed, resume=True)
    a, b = load_value(full), load_value(killed)
    assert b.step == 8
    for x, y in zip(jax.tree_util.tree_leaves(a.params), jax.tree_util.tree_leaves(b.params)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))

    train(cfg, tmp_path / "one", progress=False)  # this process: one device, the plain path
    c = load_value(tmp_path / "one")
    for x, y in zip(jax.tree_util.tree_leaves(a.params), jax.tree_util.tree_leaves(c.params)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-4, atol=1e-5)
