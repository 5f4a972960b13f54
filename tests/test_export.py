"""`madr export` and `madr.deploy`: the exported V, gradient, u*, d* and filter decision equal the in-process ones
on 10,000 random states (jax.export and ONNX), the ONNX files run where JAX cannot be imported, and bad input
is one line that writes nothing."""
import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml

from madr.cli import main
from madr.deploy import DeployError, load
from madr.filters import least_restrictive
from madr.systems import make_system
from madr.training import load_value

N_STATES = 10_000


def _tiny(root, system, steps=6, checkpoint_every=6):
    cfg = root / f"{system}.yaml"
    cfg.write_text(yaml.safe_dump({"model": {"width": 16, "depth": 2},
                                   "train": {"steps": steps, "batch_size": 64, "curriculum_steps": 5,
                                             "checkpoint_every": checkpoint_every, "log_every": 3}}))
    run = root / system
    assert main(["train", system, "--config", str(cfg), "--out", str(run), "--no-progress", "--quiet"]) == 0
    return run


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A tiny dubins6d and quadrotor13d run, each exported in both formats by the command line."""
    root = tmp_path_factory.mktemp("export")
    out = {}
    for system in ("dubins6d", "quadrotor13d"):
        run = _tiny(root, system)
        assert main(["export", str(run), "--out", str(root / f"{system}-export"), "--json"]) == 0
        out[system] = (run, root / f"{system}-export")
    return out


def _reference(run, tau_fixed=None):
    """In-process V, gradient, u*, d*, the filter's decision, and the switching margins, on N_STATES states."""
    tv = load_value(run)
    s = tv.system
    xs = s.sample_states(jax.random.PRNGKey(3), N_STATES)
    taus = jax.random.uniform(jax.random.PRNGKey(4), (N_STATES,), maxval=s.horizon)
    us = 1.5 * s.control_set.sample(jax.random.PRNGKey(5), (N_STATES,))  # some outside U: the filter clips them
    v, _, p = tv.value_and_grads(xs, taus)
    a_u = jax.vmap(lambda x, q: s.g(x).T @ q)(xs, p)
    a_d = jax.vmap(lambda x, q: s.w(x).T @ q)(xs, p)
    tau = s.horizon if tau_fixed is None else tau_fixed
    flt = least_restrictive(s, lambda x, t: tv.model.value(tv.params, x, t), lambda x, t: us, tau=tau,
                            domain=s.in_domain)
    u_f, hit = flt.decide(xs, 0.0)
    v_tau = tv.value(xs, jnp.full(N_STATES, tau))
    _, _, p_tau = tv.value_and_grads(xs, jnp.full(N_STATES, tau))
    a_tau = jax.vmap(lambda x, q: s.g(x).T @ q)(xs, p_tau)
    arr = lambda t: np.asarray(t)
    return dict(system=s, xs=arr(xs), taus=arr(taus), us=arr(us), v=arr(v), p=arr(p), tau=tau,
                u=arr(jax.vmap(s.optimal_control)(xs, p)), d=arr(jax.vmap(s.optimal_disturbance)(xs, p)),
                a_u=arr(a_u), a_d=arr(a_d), u_f=arr(u_f), hit=arr(hit), v_tau=arr(v_tau), a_tau=arr(a_tau))


def _ties(a, rel=1e-4):
    """Rows where some switching function is within float32 rounding of 0 (the optimal input may flip)."""
    return np.any(np.abs(a) <= rel * (1.0 + np.abs(a).max()), axis=-1)


@pytest.mark.parametrize("system", ["dubins6d", "quadrotor13d"])
@pytest.mark.parametrize("runtime", ["onnx", "jax"])
def test_exported_functions_reproduce_the_in_process_ones(exported, system, runtime):
    run, out = exported[system]
    ref = _reference(run)
    dep = load(out, runtime=runtime, system=ref["system"])
    o = dep.optimal_inputs(ref["xs"], ref["taus"])
    v = dep.value(ref["xs"][:1000], ref["taus"][:1000])  # optimal_inputs' value covers all 10,000
    scale = 1.0 + np.abs(ref["v"]).max()
    assert np.abs(v - ref["v"][:1000]).max() <= 1e-6 * scale and np.abs(o["value"] - ref["v"]).max() <= 1e-6 * scale
    g_scale = 1.0 + np.abs(ref["p"]).max()
    assert np.abs(o["gradient"] - ref["p"]).max() <= 2e-4 * g_scale  # float32 rounding amplified by omega0 = 30
    for key, r, a in (("optimal_control", "u", "a_u"), ("optimal_disturbance", "d", "a_d")):
        differ = np.any(np.abs(o[key] - ref[r]) > 1e-5, axis=-1)
        assert not np.any(differ & ~_ties(ref[a])), key  # only where the switching function is ~0
        assert differ.mean() <= 1e-3
    u, hit = dep.decide(ref["xs"], ref["us"], ref["tau"])
    assert u.shape == ref["u_f"].shape and hit.dtype == bool
    near = (np.abs(ref["v_tau"]) <= 1e-5 * scale) | _ties(ref["a_tau"])
    assert not np.any((hit != ref["hit"]) & ~near)
    assert not np.any(np.any(np.abs(u - ref["u_f"]) > 1e-5, axis=-1) & ~near)
    assert 0 < hit.mean() < 1  # the filter both keeps and replaces nominal inputs on these states
    # One state at a time: the single-state artefacts give the same numbers.
    for i in range(3):
        assert abs(float(dep.value(ref["xs"][i], ref["taus"][i])) - ref["v"][i]) <= 1e-6 * scale
        ui, hi = dep.decide(ref["xs"][i], ref["us"][i], ref["tau"])
        assert ui.shape == (ref["system"].control_dim,) and hi.shape == ()
        if not near[i]:
            assert bool(hi) == bool(ref["hit"][i]) and np.allclose(ui, ref["u_f"][i], atol=1e-5)


def test_onnx_runs_where_jax_cannot_be_imported(exported, tmp_path):
    run, out = exported["dubins6d"]
    ref = _reference(run)
    np.savez(tmp_path / "states.npz", xs=ref["xs"][:500], us=ref["us"][:500], taus=ref["taus"][:500])
    script = f"""
import sys, importlib.abc
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('jax', 'jaxlib', 'optax', 'hj_reachability'):
            raise ImportError('blocked: ' + name)
sys.meta_path.insert(0, Block())
import numpy as np
from madr.deploy import load
d = np.load({str(tmp_path / 'states.npz')!r})
dep = load({str(out)!r}, runtime='onnx')
u, hit = dep.decide(d['xs'], d['us'], {ref['tau']!r})
o = dep.optimal_inputs(d['xs'], d['taus'])
assert not any(m.split('.')[0] in ('jax', 'jaxlib') for m in sys.modules)
np.savez({str(tmp_path / 'out.npz')!r}, u=u, hit=hit, v=o['value'], g=o['gradient'])
"""
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    got = np.load(tmp_path / "out.npz")
    near = (np.abs(ref["v_tau"][:500]) <= 1e-5) | _ties(ref["a_tau"][:500])
    assert not np.any((got["hit"] != ref["hit"][:500]) & ~near)
    assert np.abs(got["v"] - ref["v"][:500]).max() <= 1e-5
    assert np.abs(got["g"] - ref["p"][:500]).max() <= 2e-4 * (1 + np.abs(ref["p"]).max())


def test_manifest_states_the_game_and_refuses_another(exported, tmp_path):
    _, out = exported["dubins6d"]
    man = json.loads((out / "manifest.json").read_text())
    assert man["game"]["system"] == "dubins6d" and man["state"]["dim"] == 6 and len(man["state"]["names"]) == 6
    assert man["horizon"] > 0 and man["control"]["set"]["type"] in ("Box", "Ball")
    assert man["filter"]["trust"] == "box" and man["network"]["width"] == 16 and man["certificate"] is None
    assert set(man["files"]) == {f for spec in man["functions"].values() for fmt in spec["files"].values()
                                 for f in fmt.values()}
    # Another game: a changed parameter, or another system's fingerprint.
    with pytest.raises(DeployError, match="another game") as e:
        load(out, system=make_system("dubins6d", capture_radius=0.9))
    assert "\n" not in str(e.value)
    quad = json.loads((exported["quadrotor13d"][1] / "manifest.json").read_text())["game"]["fingerprint"]
    with pytest.raises(DeployError, match="state_dim"):
        load(out, fingerprint=quad)
    # A file changed after export is refused.
    import shutil
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    blob = bytearray((copy / "decide.single.onnx").read_bytes())
    blob[-1] ^= 1
    (copy / "decide.single.onnx").write_bytes(bytes(blob))
    with pytest.raises(DeployError, match="SHA-256"):
        load(copy)
    with pytest.raises(DeployError, match=r"x must have shape \(6,\)"):
        load(out).value(np.zeros(5), 1.0)


def test_bad_exports_are_one_line_and_write_nothing(exported, tmp_path, capsys):
    run, out = exported["dubins6d"]
    before = sorted(p.name for p in out.iterdir())
    assert main(["export", str(run), "--out", str(out)]) == 2  # not empty: nothing overwritten
    assert sorted(p.name for p in out.iterdir()) == before
    err = capsys.readouterr().err
    assert "not an empty directory" in err and err.count("\n") == 1
    # An unfinished run: its newest checkpoint is step 3 of 6.
    part = _tiny(tmp_path, "dubins6d", steps=6, checkpoint_every=3)
    (part / "checkpoint_00000006.npz").unlink()
    assert main(["export", str(part), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "unfinished" in err and "step 3 of 6" in err and err.count("\n") == 1
    assert not (tmp_path / "x").exists() and not any(p.name.startswith(".x.") for p in tmp_path.iterdir())
    for flags, what in ((["--trust", "nowhere"], "--trust"), (["--format", "tf"], "--format")):
        assert main(["export", str(run), "--out", str(tmp_path / "y"), *flags]) == 2
        assert what in capsys.readouterr().err and not (tmp_path / "y").exists()
