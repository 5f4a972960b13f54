from madr.training.config import ConfigError, RunConfig, apply_overrides, config_from_dict, load_preset
from madr.training.trainer import (
    RunDirError, TrainedValue, TrainingDiverged, TrainResult, build_model, load_value, make_train_step, train,
)

__all__ = [
    "ConfigError", "RunConfig", "RunDirError", "TrainResult", "TrainedValue", "TrainingDiverged",
    "apply_overrides", "build_model", "config_from_dict", "load_preset", "load_value", "make_train_step", "train",
]
