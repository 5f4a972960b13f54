"""Run configuration: dataclasses, YAML presets, validation with one-line errors.

A preset is ``<preset>.yaml`` in a preset directory (``preset_dirs``): the
user's directories first (``--preset-dir``, then ``$MADR_PRESET_PATH``,
``os.pathsep``-separated), then the presets shipped inside the package
(``madr/presets/<system>/<preset>.yaml``, package data, so editable and
regular installs find them the same way). In a user directory a preset is
``DIR/<system>/<preset>.yaml`` (``:`` of an import path written as ``.``) or
``DIR/<preset>.yaml``. Fields left out take the defaults below. Every error
names the field and what is allowed.
"""
from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from madr.mpc import WARM_STARTS
from madr.pde import OBJECTIVES
from madr.systems.registry import SystemSpecError, check_system_params, is_import_path, spec_problem
from madr.training.method import METHODS, method_sections
from madr.training.fields import (ConfigError, boolean, decay, fraction, int_at_least, one_of,  # noqa: F401
                                  parse_number, positive_float)
from madr.value.model import project_problem

COLLOCATIONS = ("uniform", "boundary")
START_STATES = ("uniform", "boundary")
LABEL_LOSSES = ("regression", "hinge")
LR_DECAYS = ("none", "cosine", "linear")
PDE_LOSSES = ("l1", "l2")
SINE_IMPLS = ("auto", "poly", "builtin")
MPC_AUTO = ("start_step", "dataset_size")


def mpc_auto_values(steps: int) -> dict:
    """MPC schedule sized from a run's length, as the shipped presets size it: the first dataset after a
    twelfth of the steps (quick: 500 of 6,000), ``steps / 15`` start states a dataset, 16 to 20,000 (quick:
    400). A config that leaves these out gets them, so a short run does not pay the paper's 20,000 starts."""
    return {"start_step": steps // 12, "dataset_size": min(20_000, max(16, steps // 15))}


def _system_spec(name, v):
    return spec_problem(v, name)


def _seed(name, v):
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**32:
        return f"{name} must be an integer in [0, 2**32 - 1] (JAX's PRNGKey takes 32 bits), got {v!r}"


def _int_or_auto(lo):
    check_int = int_at_least(lo)

    def check(name, v):
        if v is not None and check_int(name, v):
            return f"{name} must be an integer >= {lo}, or left out (sized from train.steps), got {v!r}"
    return check


def _auto_fields(name, v):
    if not isinstance(v, list) or any(f not in MPC_AUTO for f in v):
        return f"{name} must be a list of fields sized from train.steps ({', '.join(MPC_AUTO)}), got {v!r}"


def _devices(name, v):
    if v != "all" and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
        return f"{name} must be 'all' or an integer >= 1, got {v!r}"


@dataclass
class ModelConfig:
    """Sine network: ``depth`` hidden width x width layers after the input layer."""

    width: int = field(default=512, metadata={"check": int_at_least(1)})
    depth: int = field(default=3, metadata={"check": int_at_least(1)})
    omega0: float = field(default=30.0, metadata={"check": positive_float})
    bc_scale: float = field(default=1.0, metadata={"check": positive_float})
    sine: str = field(default="auto", metadata={"check": one_of(SINE_IMPLS)})
    # Feed l(x) to the network as one more input (madr.value.model); false is DeepReach's input.
    boundary_feature: bool = field(default=False, metadata={"check": boolean})
    # Feed the system's reduced state (its reduction() hook, e.g. Dubins' relative pose) as more inputs.
    reduction_feature: bool = field(default=False, metadata={"check": boolean})
    # Project V onto its objective's bounds, min(l, max(h, V)) for reach-avoid (madr.value.model); false: raw V;
    # read: trained raw, V read projected, its gradient (u*, d*) the raw network's.
    project: bool | str = field(default=False, metadata={"check": project_problem})


@dataclass
class TrainConfig:
    """Optimisation and curriculum; ``curriculum_steps`` is when tau_max reaches ``(1 + time_margin) T``."""

    steps: int = field(default=150_000, metadata={"check": int_at_least(1)})
    batch_size: int = field(default=65_536, metadata={"check": int_at_least(1)})
    lr: float = field(default=2e-5, metadata={"check": positive_float})
    lr_decay: str = field(default="none", metadata={"check": one_of(LR_DECAYS)})
    lr_final_fraction: float = field(default=0.1, metadata={"check": fraction})
    curriculum_steps: int = field(default=150_000, metadata={"check": int_at_least(1)})
    pde_loss: str = field(default="l1", metadata={"check": one_of(PDE_LOSSES)})
    seed: int = field(default=0, metadata={"check": _seed})
    checkpoint_every: int = field(default=1000, metadata={"check": int_at_least(1)})
    keep_checkpoints: int = field(default=2, metadata={"check": int_at_least(1)})
    log_every: int = field(default=100, metadata={"check": int_at_least(1)})
    devices: str | int = field(default="all", metadata={"check": _devices})  # data-parallel mesh (madr.parallel)
    # Where the PDE points go (madr.training.focus): "uniform" (DeepReach), or "boundary": a share
    # collocation_uniform_share stays uniform, the rest is drawn from collocation_pool x as many uniform
    # candidates with weight exp(-|V_theta(x, tau)| / collocation_band), without replacement.
    collocation: str = field(default="uniform", metadata={"check": one_of(COLLOCATIONS)})
    collocation_band: float = field(default=0.1, metadata={"check": positive_float})
    collocation_pool: int = field(default=4, metadata={"check": int_at_least(1)})
    collocation_uniform_share: float = field(default=0.5, metadata={"check": fraction})
    # PDE times-to-go reach (1 + time_margin) T instead of T (the horizon T itself is unchanged): tau = T is
    # then inside the trained time interval, not at its edge, where the learned tube keeps growing after the
    # true one has stopped. MPC labels stay in [0, T]. Measured (docs/experiments/2026-12-14-frontier.md): +0.0077 safe IOU on
    # Dubins at medium (its tube converges long before T); -2.5 pp worst-case safe rate on the quadrotor.
    time_margin: float = field(default=0.0, metadata={"check": fraction})


@dataclass
class MPCConfig:
    """Sampling-based MPC supervision (methods ``mpc`` and ``madr``); ignored by ``vanilla``.

    Datasets: first at ``start_step``, then each time the curriculum's tau_max
    grows by ``refresh_tau`` seconds (H_R); start times on the dt lattice in
    [0, tau_max], opponent gradient at tau_max. Loss = PDE + lambda * MPC with
    lambda = ``weight`` (``balance: fixed``) or ``weight * |grad PDE| / |grad MPC|``
    (``balance: gradnorm``).
    """

    samples: int = field(default=100, metadata={"check": int_at_least(2)})
    iterations: int = field(default=10, metadata={"check": int_at_least(1)})
    horizon_steps: int = field(default=10, metadata={"check": int_at_least(1)})
    dt: float = field(default=0.02, metadata={"check": positive_float})
    integrator: str = field(default="rk4", metadata={"check": one_of(("rk4", "euler"))})
    mode: str = field(default="sbmpc", metadata={"check": one_of(("sbmpc", "mppi"))})
    temperature: float = field(default=0.1, metadata={"check": positive_float})
    std_decay: float = field(default=0.7, metadata={"check": decay})
    opponent_time: str = field(default="curriculum", metadata={"check": one_of(("curriculum", "remaining"))})
    trajectory_labels: bool = field(default=True, metadata={"check": boolean})
    # The search's first nominal and incumbent: "centre" (paper: the input set's centre) or "policy" (the
    # optimising player's own value-gradient closed loop, which the label then never falls below, madr.mpc).
    warm_start: str = field(default="centre", metadata={"check": one_of(WARM_STARTS)})
    # Left out (None): sized from train.steps like the presets (see mpc_auto_values), and named in ``auto``.
    dataset_size: int | None = field(default=None, metadata={"check": _int_or_auto(1)})
    chunk: int = field(default=500, metadata={"check": int_at_least(1)})
    refresh_tau: float = field(default=0.2, metadata={"check": positive_float})
    start_step: int | None = field(default=None, metadata={"check": _int_or_auto(0)})
    finetune_refresh_every: int = field(default=0, metadata={"check": int_at_least(0)})
    batch_size: int = field(default=8192, metadata={"check": int_at_least(1)})
    loss: str = field(default="l1", metadata={"check": one_of(PDE_LOSSES)})
    weight: float = field(default=1.0, metadata={"check": positive_float})
    balance: str = field(default="fixed", metadata={"check": one_of(("fixed", "gradnorm"))})
    # Where the MPC starts (madr.training.focus): "uniform" (paper) or "boundary", drawn like
    # train.collocation "boundary" with V_theta at each start's own time-to-go.
    start_states: str = field(default="uniform", metadata={"check": one_of(START_STATES)})
    start_band: float = field(default=0.1, metadata={"check": positive_float})
    start_pool: int = field(default=8, metadata={"check": int_at_least(1)})
    start_uniform_share: float = field(default=0.2, metadata={"check": fraction})
    # How labels enter the loss: "regression" (paper: |V - label|) or "hinge": a control-perspective
    # label is an upper bound on V (it best-responds to a fixed pursuer), a disturbance-perspective
    # label a lower bound, so only V > label (control) and V < label (disturbance) are penalised.
    label_loss: str = field(default="regression", metadata={"check": one_of(LABEL_LOSSES)})
    # The fields above that were left out and are sized from train.steps (re-sized when --steps changes it).
    auto: list = field(default_factory=list, metadata={"check": _auto_fields})


@dataclass
class _CoreConfig:
    system: str = field(default="dubins6d", metadata={"check": _system_spec})
    system_params: dict = field(default_factory=dict)
    objective: str = field(default="avoid", metadata={"check": one_of(OBJECTIVES)})
    method: str = field(default="vanilla", metadata={"check": one_of(tuple(METHODS))})
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    mpc: MPCConfig = field(default_factory=MPCConfig)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


_METHOD_SECTIONS = method_sections()
# A run's config: the core's fields and sections, then each registered method's own sections (ISAACS's
# ``isaacs:``), every one present in every config (with its defaults), so a config file means the same run
# whichever method it names.
RunConfig = dataclasses.make_dataclass(
    "RunConfig", [(name, cls, field(default_factory=cls)) for name, cls in _METHOD_SECTIONS.items()],
    bases=(_CoreConfig,))
RunConfig.__module__ = __name__
RunConfig.__doc__ = "A run's whole configuration (``config_from_dict`` validates one; ``to_dict`` is its YAML)."
_SECTIONS = {"model": ModelConfig, "train": TrainConfig, "mpc": MPCConfig, **_METHOD_SECTIONS}


def _build(cls, data: Any, prefix: str):
    if not isinstance(data, dict):
        raise ConfigError(f"config error: {prefix.rstrip('.') or 'config'} must be a mapping, got {type(data).__name__}")
    names = [f.name for f in dataclasses.fields(cls)]
    for key in data:
        if key not in names:
            raise ConfigError(f"config error: unknown field '{prefix}{key}' (allowed: {', '.join(names)})")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        value = data[f.name]
        if f.name in _SECTIONS:
            value = _build(_SECTIONS[f.name], value, f"{prefix}{f.name}.")
        elif isinstance(f.default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        elif isinstance(f.default, (int, float)) and not isinstance(f.default, bool) and isinstance(value, str):
            value = parse_number(value)  # YAML 1.1 reads 1e-4 as a string
        check = f.metadata.get("check")
        if check is not None:
            msg = check(f"{prefix}{f.name}", value)
            if msg:
                raise ConfigError(f"config error: {msg}")
        kwargs[f.name] = value
    return cls(**kwargs)


def config_from_dict(data: dict) -> RunConfig:
    """Validate a nested dict into a RunConfig (raises ConfigError with a one-line message)."""
    cfg = _build(RunConfig, data, "")
    auto = [f for f in MPC_AUTO if getattr(cfg.mpc, f) is None or f in cfg.mpc.auto]
    if auto:  # sized from train.steps (a field named in mpc.auto is re-sized: train.steps may have changed)
        sized = mpc_auto_values(cfg.train.steps)
        cfg = dataclasses.replace(cfg, mpc=dataclasses.replace(cfg.mpc, auto=auto, **{f: sized[f] for f in auto}))
    if not isinstance(cfg.system_params, dict):
        raise ConfigError("config error: system_params must be a mapping of constructor arguments")
    for name in _METHOD_SECTIONS:  # a method's checks across the fields of its own section
        problem = getattr(getattr(cfg, name), "problem", None)
        msg = problem(f"{name}.") if problem else None
        if msg:
            raise ConfigError(f"config error: {msg}")
    if not is_import_path(cfg.system):  # an import path is checked when the system is built
        try:
            check_system_params(cfg.system, cfg.system_params, "system_params")
        except SystemSpecError as exc:
            raise ConfigError(f"config error: {exc}") from None
    return cfg


def check_model_for_system(cfg: RunConfig, system) -> None:
    """The fields that depend on the system (one-line ``ConfigError``): ``objective`` reach and reach_avoid
    need the system's ``target(x)``, ``model.reduction_feature`` its ``reduction()`` hook."""
    from madr.objectives import check_objective_for_system

    try:
        check_objective_for_system(cfg.objective, system)
    except ValueError as exc:
        raise ConfigError(f"config error: {exc}") from None
    if cfg.model.reduction_feature:
        from madr.value.model import feature_reduction

        try:
            feature_reduction(system)
        except ValueError as exc:
            raise ConfigError(f"config error: {exc}") from None


def package_preset_dir() -> Path:
    """The presets shipped with madr (package data)."""
    from importlib.resources import files

    return Path(str(files("madr") / "presets"))


def preset_dirs(extra=()) -> list[Path]:
    """Directories searched for presets, in order: ``extra``, ``$MADR_PRESET_PATH`` (and the older
    ``$MADR_CONFIG_DIR``), then the package's own."""
    dirs = [Path(d) for d in extra]
    for var in ("MADR_PRESET_PATH", "MADR_CONFIG_DIR"):
        dirs += [Path(d) for d in os.environ.get(var, "").split(os.pathsep) if d]
    return dirs + [package_preset_dir()]


def _system_key(system: str) -> str:
    return system.replace(":", ".")


def _candidates(system: str, preset: str, extra=()) -> list[Path]:
    out = []
    for d in preset_dirs(extra):
        out.append(d / _system_key(system) / f"{preset}.yaml")
        if d != package_preset_dir():
            out.append(d / f"{preset}.yaml")
    return out


def preset_path(system: str, preset: str, extra=()) -> Path | None:
    """The first existing preset file for ``system`` named ``preset``, or None."""
    return next((p for p in _candidates(system, preset, extra) if p.is_file()), None)


def available_presets(system: str, extra=()) -> list[str]:
    names = set()
    for d in preset_dirs(extra):
        sub = d / _system_key(system)
        if sub.is_dir():
            names.update(p.stem for p in sub.glob("*.yaml"))
    return sorted(names)


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a mapping with the same key twice (plain YAML keeps the last one
    silently, so a config could say two things and mean one)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (line {key_node.start_mark.line + 1})", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def safe_load_unique(stream):
    """``yaml.safe_load`` that refuses duplicate keys (``yaml.YAMLError``)."""
    return yaml.load(stream, Loader=_UniqueKeyLoader)


def load_yaml(path: Path) -> dict:
    """A YAML file whose top level is a mapping (an empty file is ``{}``); one-line ``ConfigError`` otherwise
    (duplicate keys included)."""
    try:
        with open(path, encoding="utf-8") as fh:
            data = safe_load_unique(fh)
    except yaml.YAMLError as exc:
        raise ConfigError(f"config error: {path} is not valid YAML ({str(exc).splitlines()[0]})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"config error: {path} is not UTF-8 text") from None
    except OSError as exc:
        raise ConfigError(f"config error: cannot read {path} ({exc.strerror})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config error: {path} must hold a mapping of config fields at its top level, "
                          f"got a {type(data).__name__}")
    return data


def load_preset(system: str, preset: str, dirs=()) -> RunConfig:
    """The preset ``preset`` for ``system`` (a name or an import path) from ``dirs`` or the package."""
    problem = spec_problem(system)
    if problem:
        raise ConfigError(f"config error: {problem}")
    path = preset_path(system, preset, dirs)
    if path is None:
        have = available_presets(system, dirs)
        where = ", ".join(str(d) for d in preset_dirs(dirs)[:-1]) or "none given"
        raise ConfigError(
            f"config error: no preset {preset!r} for {system} (available: {', '.join(have) or 'none'}; "
            f"searched `preset_dirs`/MADR_PRESET_PATH ({where}) and the package; or give a config file, `config_file`)")
    data = _inherited(load_yaml(path), path, dirs, (f"{system}/{preset}",))
    data.setdefault("system", system)
    if data["system"] != system:
        raise ConfigError(f"config error: {path} is for system {data['system']!r}, not {system!r}")
    return config_from_dict(data)


def _merged(base: dict, over: dict) -> dict:
    out = dict(base)
    for key, value in over.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _inherited(data: dict, path: Path, dirs=(), chain: tuple[str, ...] = ()) -> dict:
    """A preset's fields over those of the preset its ``inherit: SYSTEM/PRESET`` names (found like any preset,
    so a user's directory may hold either), field by field, down a chain of any length; a chain that comes back
    to a preset it has passed is refused. ``chain``: the presets passed so far, the one loaded first."""
    if "inherit" not in data:
        return data
    name = data.pop("inherit")
    if not isinstance(name, str) or name.count("/") != 1:
        raise ConfigError(f"config error: {path}: inherit must name one preset as SYSTEM/PRESET, got {name!r}")
    if name in chain:
        raise ConfigError(f"config error: {path}: inherit forms a cycle: {' -> '.join(chain + (name,))}")
    base_path = preset_path(*name.split("/"), dirs)
    if base_path is None:
        raise ConfigError(f"config error: {path}: inherit names {name!r}, which is no preset")
    base = _inherited(load_yaml(base_path), base_path, dirs, chain + (name,))
    base.pop("system", None)
    return _merged(base, data)


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``FIELD=VALUE`` items (``madr train --set``, ``madr grid --param``) as ``{field: value}``, each value read as
    YAML, numbers as a user writes them (YAML 1.1 reads ``1e-4`` as a string; here it is the number)."""
    out = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"expected FIELD=VALUE (e.g. train.lr=1e-4 or extent=2.5), got {item!r}")
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            value = raw
        out[key.strip()] = parse_number(value) if isinstance(value, str) else value
    return out


def apply_overrides(cfg: RunConfig, overrides: dict[str, Any]) -> RunConfig:
    """Apply dotted overrides such as {'train.steps': 100}; revalidates the whole config."""
    data = cfg.to_dict()
    for dotted, value in overrides.items():
        node = data
        parts = dotted.split(".")
        for part in parts[:-1]:
            if not isinstance(node.get(part), dict):
                raise ConfigError(f"config error: unknown field {dotted!r}")
            node = node[part]
        node[parts[-1]] = value
        if parts[0] == "mpc" and parts[-1] in data["mpc"].get("auto", []):  # set by hand: no longer sized
            data["mpc"]["auto"] = [f for f in data["mpc"]["auto"] if f != parts[-1]]
    return config_from_dict(data)


def save_config(cfg: RunConfig, path: Path) -> None:
    from madr.files import atomic_write_text

    atomic_write_text(path, yaml.safe_dump(cfg.to_dict(), sort_keys=False))


def steps_overrides(cfg: RunConfig, method: str, steps: int, overrides: dict | None = None) -> dict:
    """Overrides that set a run's length to ``steps`` (ISAACS: rounds), keeping the preset's curriculum shape:
    tau_max reaches the horizon at the same fraction of the run (unless ``train.curriculum_steps`` is given).
    MPC fields sized from train.steps (``mpc.auto``) are re-sized with it; a preset's own numbers are kept."""
    overrides = dict(overrides or {})
    length = METHODS[method].length
    overrides[length] = steps
    if length != "train.steps":  # a method of its own length (ISAACS: rounds) has no curriculum to keep
        return overrides
    if "train.curriculum_steps" not in overrides:
        frac = min(1.0, cfg.train.curriculum_steps / cfg.train.steps)
        overrides["train.curriculum_steps"] = max(1, round(frac * steps))
    return overrides


def run_config(system: str, method: str | None = None, preset: str = "quick", preset_dirs=(), config_file=None,
               resume_dir=None, overrides: dict | None = None, steps: int | None = None) -> RunConfig:
    """The config ``madr train`` runs: a run's own (``resume_dir``), a config file, or a preset; then the
    method (``None``: the one that config names), ``overrides`` (dotted fields) and ``steps`` (see
    ``steps_overrides``). A config file or run that names another system than ``system`` is refused; a
    resumed run keeps its own method (another one is refused as a config difference when training starts)."""
    overrides = dict(overrides or {})
    if resume_dir is not None:
        cfg_file = Path(resume_dir) / "config.yaml"
        if not cfg_file.is_file():
            raise ConfigError(f"nothing to resume: {cfg_file} does not exist")
        cfg = config_from_dict(load_yaml(cfg_file))
        if cfg.system != system:
            raise ConfigError(f"`resume_dir`: {resume_dir} is a {cfg.system} run, not {system}")
    elif config_file:
        data = load_yaml(Path(config_file))
        data.setdefault("system", system)
        if data["system"] != system:
            raise ConfigError(f"`config_file` {config_file} is for system {data['system']!r}, but the command line "
                              f"names {system!r}")
        cfg = config_from_dict(data)
    else:
        cfg = load_preset(system, preset, preset_dirs)
    method = cfg.method if method is None else method
    if method != cfg.method:
        overrides["method"] = method
    if steps is not None:
        if resume_dir is not None:
            overrides[METHODS[method].length] = steps
        else:
            overrides = steps_overrides(cfg, method, steps, overrides)
    return apply_overrides(cfg, overrides) if overrides else cfg
