"""The result of one simulated run: named signals, parameters, status and statistics.

Its metrics are :func:`sgcmg.analysis.evaluate.run_metrics`, its figure
:func:`sgcmg.report.plots.plot_run`; the result that :func:`sgcmg.simulate`
returns offers both as methods.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..params import Params

__all__ = ["SimulationResult"]


@dataclass
class SimulationResult:
    """Time series and bookkeeping of one run.

    Attributes
    ----------
    t : float[n]
        Sample times, s.
    signals : dict of str to float[n]
        Saved signals in SI (names in ``sgcmg.sim.layout.SIGNAL_NAMES``).
    params : Params
        The resolved parameter set, scenario included.
    success : bool
        False when the run stopped early (divergence).
    message : str
        What happened; for a stopped run the time, the state and the likely cause.
    stats : dict
        Counters (saturation and stick times in s, stick events, ticks, plant
        steps, wall time in s).
    """

    t: np.ndarray
    signals: dict
    params: Params
    success: bool = True
    message: str = ""
    stats: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def to_dataframe(self):
        """The signals as a pandas DataFrame, one row per sample (column ``t`` first)."""
        import pandas as pd  # deferred: pandas adds 0.8 s to every import of sgcmg

        cols = {"t": self.t}
        cols.update({k: v for k, v in self.signals.items() if k != "t"})
        return pd.DataFrame(cols)
