"""Training: configs and presets, checkpoints, the methods, and the one run loop.

``train(cfg, out, system=None)`` and ``load_value(path, system=None)`` are
the entry points; ``system`` may be any ``madr.systems.System`` object.
"""
from madr.training.config import ConfigError, RunConfig, apply_overrides, config_from_dict, load_preset
from madr.training.method import METHODS, Method, OutOfMemory, RunDirError, TrainingDiverged
from madr.training.run import TrainResult, load_value, train
from madr.training.trainer import TrainedValue, build_model, make_train_step

__all__ = [
    "ConfigError", "METHODS", "Method", "OutOfMemory", "RunConfig", "RunDirError", "TrainResult", "TrainedValue",
    "TrainingDiverged", "apply_overrides", "build_model", "config_from_dict", "load_preset", "load_value",
    "make_train_step", "train",
]
