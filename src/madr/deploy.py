"""Run an exported value (``madr export``) with NumPy and one runtime: ``onnxruntime`` or ``jax``.

``load(DIR, runtime="onnx")`` imports neither JAX nor the rest of madr (only ``madr.game_identity``, NumPy
only), so it runs on a robot that has ``onnxruntime`` and nothing else of the training stack::

    from madr.deploy import load
    policy = load("export/", fingerprint=expected)      # refuses another game's artefacts
    u, intervened = policy.decide(x, u_nominal, tau)     # one state (n,) or a batch (B, n)

Conventions (also in ``manifest.json``): ``tau`` is the time-to-go in seconds; the safe set is ``V > 0``;
``u`` (player I) maximises V, ``d`` (player II) minimises it; everything is float32. Every file's SHA-256 is
checked against the manifest on load.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from madr.game_identity import game_difference

RUNTIMES = ("onnx", "jax")


class DeployError(ValueError):
    """An export directory that cannot be used as asked; the message is one line."""


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes, read in blocks (the manifest's checksum; ``madr export`` writes it)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_manifest(directory) -> dict:
    d = Path(directory)
    try:
        man = json.loads((d / "manifest.json").read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DeployError(f"{d}: no readable manifest.json ({type(exc).__name__}); is it a madr export?") from None
    if not isinstance(man, dict) or man.get("format") != "madr-export":
        raise DeployError(f"{d}/manifest.json is not a madr export manifest")
    if man.get("format_version") != 1:
        raise DeployError(f"{d}: export format version {man.get('format_version')!r}; this madr reads version 1")
    return man


class Deployed:
    """The exported functions of one run. Each takes one state ``x`` (n,) or a batch (B, n); ``tau`` a number
    or (B,). ``value`` -> V; ``optimal_inputs`` -> dict of value, gradient, optimal_control,
    optimal_disturbance; ``decide(x, u_nominal, tau)`` -> (u, intervened)."""

    def __init__(self, directory, manifest: dict, runtime: str, threads: int | None = None):
        self.directory, self.manifest, self.runtime = Path(directory), manifest, runtime
        self.state_dim = int(manifest["state"]["dim"])
        self.control_dim = int(manifest["control"]["dim"])
        self._threads = threads
        self._calls: dict = {}

    # ----- the runtimes ----------------------------------------------------------------------------
    def _call(self, name: str, kind: str):
        key = (name, kind)
        if key not in self._calls:
            files = self.manifest["functions"][name]["files"]
            if self.runtime not in files:
                raise DeployError(f"{self.directory} has no {self.runtime} artefacts (it has "
                                  f"{', '.join(files) or 'none'}); load(..., runtime=...) one of those")
            path = self.directory / files[self.runtime][kind]
            self._calls[key] = self._onnx(path) if self.runtime == "onnx" else self._jax(path)
        return self._calls[key]

    def _onnx(self, path: Path):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        if self._threads is not None:
            opts.intra_op_num_threads = opts.inter_op_num_threads = int(self._threads)
        session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        names = [i.name for i in session.get_inputs()]
        return lambda *args: session.run(None, dict(zip(names, args)))

    def _jax(self, path: Path):
        import jax
        from jax import export

        call = jax.jit(export.deserialize(bytearray(path.read_bytes())).call)
        return lambda *args: [np.asarray(o) for o in jax.tree_util.tree_leaves(call(*args))]

    # ----- inputs ------------------------------------------------------------------------------------
    def _inputs(self, x, tau, u=None):
        x = np.asarray(x, np.float32)
        if x.ndim not in (1, 2) or x.shape[-1] != self.state_dim:
            raise DeployError(f"x must have shape ({self.state_dim},) or (B, {self.state_dim}), got {x.shape}")
        batch = x.ndim == 2
        tau = np.asarray(tau, np.float32)
        if batch:
            tau = np.broadcast_to(tau, x.shape[:1]).astype(np.float32) if tau.ndim == 0 else tau
        if tau.shape != x.shape[:-1]:
            raise DeployError(f"tau must be a number{' or shape (B,)' if batch else ''}, got shape {tau.shape}")
        if not np.all(np.isfinite(x)) or not np.all(np.isfinite(tau)):
            raise DeployError("x and tau must be finite")
        args = [np.asarray(x, np.float32, order="C")]
        if u is not None:
            u = np.asarray(u, np.float32)
            if u.shape != x.shape[:-1] + (self.control_dim,):
                raise DeployError(f"u_nominal must have shape {x.shape[:-1] + (self.control_dim,)}, got {u.shape}")
            args.append(np.asarray(u, np.float32, order="C"))
        args.append(np.asarray(tau, np.float32, order="C"))
        return ("batch" if batch else "single"), args

    # ----- the functions ----------------------------------------------------------------------------
    def value(self, x, tau):
        kind, args = self._inputs(x, tau)
        return self._call("value", kind)(*args)[0]

    def optimal_inputs(self, x, tau) -> dict:
        kind, args = self._inputs(x, tau)
        outs = self._call("optimal_inputs", kind)(*args)
        return dict(zip(("value", "gradient", "optimal_control", "optimal_disturbance"), outs))

    def gradient(self, x, tau):
        return self.optimal_inputs(x, tau)["gradient"]

    def optimal_control(self, x, tau):
        return self.optimal_inputs(x, tau)["optimal_control"]

    def optimal_disturbance(self, x, tau):
        return self.optimal_inputs(x, tau)["optimal_disturbance"]

    def decide(self, x, u_nominal, tau):
        """``(u, intervened)``: the least-restrictive filter's input and whether it replaced the nominal one."""
        kind, args = self._inputs(x, tau, u_nominal)
        u, hit = self._call("decide", kind)(*args)
        return u, np.asarray(hit, bool)

    def __repr__(self) -> str:
        m = self.manifest
        return (f"Deployed({m['game']['system']}, {m['run']['method']} step {m['run']['step']}, "
                f"runtime={self.runtime})")


def load(directory, runtime: str = "onnx", system=None, fingerprint: dict | None = None,
         threads: int | None = None) -> Deployed:
    """Open an export directory. ``system`` (a madr ``System``, needs JAX) or ``fingerprint`` (a game
    fingerprint dict, e.g. from another manifest) names the game the caller expects: another game is refused
    (``DeployError``, one line naming the difference). ``threads``: onnxruntime's thread count (None: its
    default; 1 is best for single-state latency)."""
    if runtime not in RUNTIMES:
        raise DeployError(f"runtime must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
    d = Path(directory)
    man = read_manifest(d)
    for name, digest in man.get("files", {}).items():
        path = d / name
        if not path.is_file():
            raise DeployError(f"{d}: {name} is missing (the manifest lists it)")
        if file_sha256(path) != digest:
            raise DeployError(f"{d}: {name} does not match its SHA-256 in the manifest (changed after export)")
    if system is not None:
        from madr.systems import fingerprint as game_fingerprint

        fingerprint = game_fingerprint(system)
    if fingerprint is not None:
        diff = game_difference(man["game"].get("fingerprint"), fingerprint, ("export", "expected game"))
        if diff:
            raise DeployError(f"{d} holds another game than the one expected: {diff}")
    return Deployed(d, man, runtime, threads)
