from madr.value.model import ValueModel
from madr.value.network import SineNetwork, parameter_count
from madr.value.sine import poly_cos, poly_sin, sine

__all__ = ["SineNetwork", "ValueModel", "parameter_count", "poly_cos", "poly_sin", "sine"]
