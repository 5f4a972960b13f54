"""Export a learned value for deployment: serialized ``jax.export`` artefacts, ONNX models and a manifest.

``export_run(trained, out)`` writes, for a ``vanilla`` / ``mpc`` / ``madr`` run, three functions of one
state and of a batch (leading dimension ``B``, any size), all float32:

* ``value(x, tau) -> value``: ``V(x, tau)``, ``tau`` the time-to-go in seconds (0 <= tau <= T); safe set V > 0.
* ``optimal_inputs(x, tau) -> value, gradient, optimal_control, optimal_disturbance``: ``grad_x V`` and the
  value's players, ``u* = argmax_{u in U} grad V . g(x) u`` (player I, maximises) and
  ``d* = argmin_{d in D} grad V . w(x) d`` (player II, minimises).
* ``decide(x, u_nominal, tau) -> u, intervened``: the least-restrictive safety filter
  (``madr.filters.least_restrictive_rule``, the same function ``madr evaluate filter`` plays): the nominal
  input clipped to U where ``V(x, tau) > threshold`` (and, with ``trust = box``, x in the sampling box),
  else ``u*``.

Formats: ``jax`` (``<name>.<single|batch>.jaxexport``: ``jax.export`` StableHLO, the batch one with a
symbolic batch size; runs with ``jax`` alone, no madr) and ``onnx`` (``<name>.<single|batch>.onnx``, from
``jax2onnx``; runs with ``onnxruntime`` alone). The batch ONNX model applies the one-state graph to each row
with an ONNX ``Scan``: jax2onnx 0.17.1 mis-converts the batched (vmapped) gradient of some systems (a
symbolic-size ``pad``; a batched ``dot_general`` whose shapes ORT rejects), so the batch graph is built from
the one-state graph, which converts exactly. ``manifest.json`` states the game (spec, fingerprint), the
names, boxes and sets, the horizon, the network, the filter, the certificate where the run has one for this
checkpoint, every file's SHA-256, and the conventions; ``madr.deploy.load`` reads it back.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from madr import __version__
from madr.deploy import file_sha256
from madr.files import _umask, atomic_write_text, json_text
from madr.learned import LearnedValue, params_digest
from madr.tables import markdown_table
from madr.systems.provenance import _set_summary

FORMAT = "madr-export"
FORMAT_VERSION = 1
FORMATS = ("jax", "onnx")
TRUST = ("box", "everywhere")
PLATFORMS = ("cpu", "cuda", "rocm", "tpu")  # jax.export lowering targets
CONVENTIONS = {
    "tau": "time-to-go in seconds, 0 <= tau <= horizon; V(x, 0) = l(x)",
    "value": "V(x, tau) = min_d max_u min_{s <= tau} l(x(s)); safe set V > 0; failure set l(x) <= 0",
    "control": "player I, maximises V: u* = argmax_{u in U} grad V . g(x) u",
    "disturbance": "player II, minimises V: d* = argmin_{d in D} grad V . w(x) d",
    "dynamics": "dx/dt = f(x) + g(x) u + w(x) d",
    "dtype": "float32 everywhere; batch inputs have a leading dimension B of any size",
}


class ExportError(ValueError):
    """An export that cannot be made; the message is one line."""


@dataclass(frozen=True)
class Exported:
    """What ``export_run`` wrote: ``out`` and the manifest it holds."""

    out: Path
    manifest: dict = field(repr=False)

    def to_json(self) -> str:
        return json_text({"out": str(self.out), **self.manifest})

    def to_markdown(self) -> str:
        shapes = lambda specs: ", ".join(f"{a['name']} {tuple(a['shape'])}" for a in specs)
        rows = [(name, shapes(spec["inputs"]), shapes(spec["outputs"]),
                 ", ".join(f for fmt in spec["files"].values() for f in fmt.values()))
                for name, spec in self.manifest["functions"].items()]
        return markdown_table(("function", "inputs", "outputs", "files"), rows)


# ----- what a run may export ----------------------------------------------------------------------
def unfinished(trained) -> str | None:
    """Why ``trained`` is not a finished run (one phrase), or None."""
    from madr.training.method import method_class

    refinement = trained.meta.get("refine")
    if refinement is not None:
        return None if refinement.get("finished") else "its refinement has not finished (resume it with madr refine --resume)"
    total = method_class(trained.config.method).total_of(trained.config)
    if trained.step < total:
        return f"it stopped at step {trained.step} of {total} (finish it with madr train --resume)"
    return None


def check_exportable(trained) -> None:
    """``ExportError`` naming what is undefined or unfinished."""
    if not isinstance(trained, LearnedValue):
        raise ExportError(f"a {trained.config.method} run has no value function V(x, tau): its critic is Q(x, u, d) "
                          f"and its players are actors, so V, grad V, u*, d* and the value's safety filter are "
                          f"undefined; export a vanilla, mpc or madr run")
    why = unfinished(trained)
    if why:
        raise ExportError(f"the run is unfinished: {why}")


# ----- the functions ------------------------------------------------------------------------------
def functions(trained, threshold: float = 0.0, lookahead: float = 0.0, trust: str = "box") -> dict:
    """``name -> (f, inputs, outputs)``: the one-state functions and their ``(name, shape)`` specs."""
    from madr.filters import least_restrictive_rule

    if trust not in TRUST:
        raise ExportError(f"trust must be one of {', '.join(TRUST)}, got {trust!r}")
    system, model, params = trained.system, trained.model, trained.params
    n, m, k = system.state_dim, system.control_dim, system.disturbance_dim

    def value(x, tau):
        return model.value(params, x, tau)

    def optimal_inputs(x, tau):
        v, p = jax.value_and_grad(value)(x, tau)
        return v, p, system.optimal_control(x, p), system.optimal_disturbance(x, p)

    rule = least_restrictive_rule(system, value, threshold, lookahead, system.in_domain if trust == "box" else None)

    def decide(x, u_nominal, tau):
        return rule(x, u_nominal, tau)

    state, tau = ("x", (n,)), ("tau", ())
    return {
        "value": (value, [state, tau], [("value", ())]),
        "optimal_inputs": (optimal_inputs, [state, tau],
                           [("value", ()), ("gradient", (n,)), ("optimal_control", (m,)),
                            ("optimal_disturbance", (k,))]),
        "decide": (decide, [state, ("u_nominal", (m,)), tau], [("u", (m,)), ("intervened", ())]),
    }


def _jax_artefact(f: Callable, inputs, batch: bool, platforms) -> bytes:
    from jax import export

    lead = export.symbolic_shape("B") if batch else ()
    specs = [jax.ShapeDtypeStruct(tuple(lead) + tuple(shape), jnp.float32) for _, shape in inputs]
    fn = jax.vmap(f) if batch else f
    return bytes(export.export(jax.jit(fn), platforms=platforms)(*specs).serialize())


def _onnx_single(f: Callable, inputs, outputs):
    import logging

    from jax2onnx import to_onnx

    quiet = logging.getLogger("onnx_ir.serde")  # jax2onnx's IR warns about untyped shape constants it drops
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    try:
        return to_onnx(f, [tuple(shape) for _, shape in inputs], input_names=[a for a, _ in inputs],
                       output_names=[a for a, _ in outputs], model_name="madr")
    finally:
        quiet.setLevel(level)


def _onnx_batch(single, inputs, outputs):
    """The one-state graph applied to every row of the batch inputs by an ONNX ``Scan``."""
    from onnx import helper

    g = single.graph
    body = helper.make_graph(list(g.node), "one_state", list(g.input), list(g.output),
                             initializer=list(g.initializer), value_info=list(g.value_info))
    body.sparse_initializer.extend(g.sparse_initializer)
    elem = {o.name: o.type.tensor_type.elem_type for o in g.output}
    ins = [helper.make_tensor_value_info(a, i.type.tensor_type.elem_type, ["B", *shape])
           for (a, shape), i in zip(inputs, g.input)]
    outs = [helper.make_tensor_value_info(a, elem[a], ["B", *shape]) for a, shape in outputs]
    scan = helper.make_node("Scan", [a for a, _ in inputs], [a for a, _ in outputs], body=body,
                            num_scan_inputs=len(inputs))
    model = helper.make_model(helper.make_graph([scan], "batch", ins, outs), opset_imports=list(single.opset_import),
                              producer_name="madr")
    model.ir_version = single.ir_version
    model.functions.extend(single.functions)
    return model


# ----- the manifest -------------------------------------------------------------------------------
def _version(package: str) -> str | None:
    from importlib import metadata

    try:
        return f"{package} {metadata.version(package)}"
    except metadata.PackageNotFoundError:
        return None


def certificate_for(trained, path: Path) -> dict:
    """The certificate ``verify.json`` at ``path`` states, if it certifies this run's checkpoint."""
    try:
        cert = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ExportError(f"certificate {path}: not a readable verify.json ({type(exc).__name__})") from None
    if not isinstance(cert, dict) or "delta" not in cert:
        raise ExportError(f"certificate {path}: not a madr verify.json (no delta)")
    step = cert.get("step")
    if step is not None and step != trained.step:
        raise ExportError(f"certificate {path} certifies step {step}, the run's checkpoint is step {trained.step}: "
                          f"verify the run again")
    digest = cert.get("params_sha256")
    if digest is not None and digest != params_digest(trained.params):
        raise ExportError(f"certificate {path} certifies other parameters than this run's step {trained.step} "
                          f"(another run's verify.json?): verify the run again")
    keys = ("certified", "delta", "epsilon", "beta", "epsilon_hat", "k", "n", "tau", "dt", "policy", "adversary",
            "seed", "certified_volume", "uncorrected_volume", "guarantee")
    out = {key: cert.get(key) for key in keys}
    out["controller"] = out.pop("policy")
    out["covers"] = (f"states x in the sampling box with V(x, {cert.get('tau')}) >= {cert.get('delta')}, in the "
                     f"closed loop of the controller and adversary named, at steps of {cert.get('dt')} s")
    out["step"], out["params_sha256"] = step, digest
    out["source"] = Path(path).name
    if step is None or digest is None:
        out["note"] = ("this verify.json does not record the step and parameters it certified (written by an older "
                       "madr)")
    return out


def manifest(trained, run_dir, specs: dict, files: dict, threshold, lookahead, trust, platforms, certificate) -> dict:
    from madr.systems import fingerprint
    from madr.value.network import parameter_count

    s, cfg, net = trained.system, trained.config, trained.model.network
    return {
        "format": FORMAT, "format_version": FORMAT_VERSION, "madr_version": __version__,
        "run": {"path": str(run_dir) if run_dir else None, "method": cfg.method, "objective": cfg.objective,
                "step": int(trained.step), "seed": int(cfg.train.seed)},
        "game": {"system": cfg.system, "system_params": cfg.system_params,
                 "fingerprint": trained.meta.get("system_fingerprint") or fingerprint(s)},
        "state": {"dim": s.state_dim, "names": list(s.state_names), "angle_dims": list(s.angle_dims),
                  "sampling_box": {"lo": np.asarray(s.sampling_box.lo, float).tolist(),
                                   "hi": np.asarray(s.sampling_box.hi, float).tolist()}},
        "control": {"dim": s.control_dim, "set": _set_summary(s.control_set)},
        "disturbance": {"dim": s.disturbance_dim, "set": _set_summary(s.disturbance_set)},
        "horizon": float(s.horizon),
        "network": {"width": net.width, "depth": net.depth, "omega0": net.omega0,
                    "boundary_feature": trained.model.boundary_feature,
                    "reduction_feature": trained.model.reduction is not None,
                    "project": trained.model.project,
                    "bc_scale": trained.model.bc_scale, "parameters": parameter_count(trained.params)},
        "filter": {"kind": "least-restrictive", "threshold": float(threshold), "lookahead": float(lookahead),
                   "trust": trust,
                   "rule": (f"u_nominal (clipped to U) where V(x, tau) > {threshold:g}"
                            + (f" and still after holding it {lookahead:g} s against d*" if lookahead else "")
                            + (" and x is in the sampling box" if trust == "box" else "") + "; else u*")},
        "certificate": certificate,
        "conventions": CONVENTIONS,
        "jax_platforms": list(platforms), "jax_version": jax.__version__,
        "onnx_producer": _version("jax2onnx"),
        "functions": {name: {"inputs": [{"name": a, "shape": list(sh), "dtype": "float32"} for a, sh in ins],
                             "outputs": [{"name": a, "shape": list(sh),
                                          "dtype": "bool" if a == "intervened" else "float32"} for a, sh in outs],
                             "files": files[name]}
                      for name, (_, ins, outs) in specs.items()},
        "files": {},
    }


# ----- the export ---------------------------------------------------------------------------------
def check_out(out: Path) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ExportError(f"out {out} exists and is not an empty directory: choose a new one (nothing is "
                          f"overwritten)")


def export_run(trained, out, run_dir=None, formats=FORMATS, threshold: float = 0.0, lookahead: float = 0.0,
               trust: str = "box", platforms=("cpu",), certificate: Path | None = None,
               progress: Callable[[str], None] | None = None) -> Exported:
    """Write the artefacts of ``trained`` (a loaded value run) into ``out`` (new or empty), atomically: the
    files are made in a temporary directory beside ``out`` and renamed into place at the end."""
    out = Path(out)
    check_exportable(trained)
    check_out(out)
    formats = tuple(formats)
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise ExportError(f"format must be one or more of {', '.join(FORMATS)}, got {','.join(formats) or 'none'}")
    if not np.isfinite(threshold) or not (np.isfinite(lookahead) and lookahead >= 0):
        raise ExportError(f"threshold must be finite and `lookahead` a finite number of seconds >= 0, got "
                          f"{threshold}, {lookahead}")
    unknown = [p for p in platforms if p not in PLATFORMS]
    if unknown or not platforms:
        raise ExportError(f"platforms must be one or more of {', '.join(PLATFORMS)}, got {','.join(platforms) or 'none'}")
    cert = None
    if certificate is not None:
        cert = certificate_for(trained, certificate)
    elif run_dir is not None and (Path(run_dir) / "verify" / "verify.json").is_file():
        try:
            cert = certificate_for(trained, Path(run_dir) / "verify" / "verify.json")
        except ExportError as exc:
            if progress:
                progress(f"no certificate exported: {exc}")
    specs = functions(trained, threshold, lookahead, trust)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        files: dict = {name: {} for name in specs}
        for name, (f, ins, outs) in specs.items():
            for fmt in formats:
                if progress:
                    progress(f"export {name} ({fmt})")
                if fmt == "jax":
                    for kind, batch in (("single", False), ("batch", True)):
                        (tmp / f"{name}.{kind}.jaxexport").write_bytes(_jax_artefact(f, ins, batch, platforms))
                else:
                    single = _onnx_single(f, ins, outs)
                    (tmp / f"{name}.single.onnx").write_bytes(single.SerializeToString())
                    (tmp / f"{name}.batch.onnx").write_bytes(_onnx_batch(single, ins, outs).SerializeToString())
                ext = "jaxexport" if fmt == "jax" else "onnx"
                files[name][fmt] = {kind: f"{name}.{kind}.{ext}" for kind in ("single", "batch")}
        man = manifest(trained, run_dir, specs, files, threshold, lookahead, trust, platforms, cert)
        man["files"] = {p.name: file_sha256(p) for p in sorted(tmp.iterdir())}
        atomic_write_text(tmp / "manifest.json", json_text(man))
        os.chmod(tmp, 0o777 & ~_umask())
        if out.exists():
            out.rmdir()  # empty, checked above
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return Exported(out, man)
