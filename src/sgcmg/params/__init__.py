"""Parameter sets: schema, presets, overrides, TOML files, the parameter table."""

from .core import Derived, Params
from .io import load, load_file, to_toml
from .overrides import dotted_keys, with_overrides
from .presets import PRESETS, preset
from .schema import SECTIONS, ParameterError
from .table import parameter_table, sanity_warnings

__all__ = [
    "Params", "Derived", "ParameterError", "SECTIONS", "PRESETS", "preset", "load", "load_file",
    "with_overrides", "to_toml", "parameter_table", "sanity_warnings", "dotted_keys",
]
