"""Parameter sets: schema, presets, TOML files."""

from .core import Derived, Params
from .io import PRESETS, dotted_keys, load, load_file, parameter_table, preset, sanity_warnings, to_toml, with_overrides
from .schema import SECTIONS, ParameterError

__all__ = [
    "Params", "Derived", "ParameterError", "SECTIONS", "PRESETS", "preset", "load", "load_file",
    "with_overrides", "to_toml", "parameter_table", "sanity_warnings", "dotted_keys",
]
