"""The version of sgcmg (one place; the package, the benchmark and the FMU read it)."""

__version__ = "0.2.0"
