"""Analysis: metrics of a run, spectra, the linearised servo, frequency-response identification."""

from .metrics import compute_metrics, rate_error_split, zero_crossings
from .spectrum import amplitude_spectrum, find_peak

__all__ = ["compute_metrics", "rate_error_split", "zero_crossings", "amplitude_spectrum", "find_peak"]
