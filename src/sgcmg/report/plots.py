"""The figure of a single run (``signals.png``): rates in deg/s, currents in A, torques in N·m."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..analysis.metrics import rate_error_split  # noqa: E402

__all__ = ["plot_run", "zoom_window"]

DEG = 180.0 / math.pi
#: Length of the zoomed view, in periods of the fastest line a user looks for (the resonance or 16 Hz).
ZOOM_PERIODS = 8.0


def zoom_window(t: np.ndarray, cmd: np.ndarray, start: float, f_line: float) -> tuple[float, float]:
    """A short window (s) that shows the error's waveform: ``ZOOM_PERIODS`` periods of ``f_line`` (Hz),
    centred on the last command zero crossing after ``start`` if there is one, else at the end of the run."""
    width = ZOOM_PERIODS / f_line
    steady = t >= start
    s = np.signbit(cmd[steady])
    crossings = t[steady][1:][s[1:] != s[:-1]]
    centre = float(crossings[-1]) if crossings.size else float(t[-1]) - 0.5 * width
    lo = max(float(t[0]), min(centre - 0.5 * width, float(t[-1]) - width))
    return lo, lo + width


def _robust_limits(y: np.ndarray) -> tuple[float, float]:
    """Axis limits from the 0.1–99.9 percentiles with a margin: one start-up spike does not set the scale."""
    lo, hi = np.percentile(y, [0.1, 99.9])
    pad = 0.15 * (hi - lo) or 1e-12
    return float(lo - pad), float(hi + pad)


def plot_run(result, path=None):
    """Six panels: gimbal rate and command; the steady rate error with its low-frequency part; a zoom of
    the error; motor speed; the q current; the torques on the gimbal.  Saved as PNG when ``path`` is given.

    Parameters
    ----------
    result : SimulationResult
    path : path-like, optional
        Where to save the PNG; the figure is closed after saving.
    """
    t = result.t
    p = result.params
    d = p.derived()
    cmd, rate = result["gimbal_rate_cmd"], result["gimbal_rate"]
    err = rate - cmd
    start = min(p.metrics.start, 0.5 * float(t[-1]))
    steady = t >= start
    fs = (t.size - 1) / (t[-1] - t[0]) if t.size > 1 else 1.0
    low = rate_error_split(err, fs, p.metrics.split_frequency)[0] if t.size > 16 else err
    f_line = d.resonance_frequency if p.harmonic else max(p.metrics.split_frequency * 4, 10.0)
    z0, z1 = zoom_window(t, cmd, start, f_line)
    zoom = (t >= z0) & (t <= z1)

    fig, ax = plt.subplots(3, 2, figsize=(11, 9), constrained_layout=True)
    fig.suptitle(f"{p.drive.kind} drive, scenario '{p.scenario.name}', speed loop {p.control.speed_bandwidth:g} Hz "
                 f"({p.source})")
    a = ax[0, 0]
    a.plot(t, cmd * DEG, "k--", lw=1, label="command")
    a.plot(t, rate * DEG, lw=0.8, label="gimbal rate")
    a.set_ylabel("gimbal rate (deg/s)")
    a.legend(loc="best", fontsize=8)
    a.set_title("gimbal rate")

    a = ax[0, 1]
    a.plot(t[steady], err[steady] * DEG, lw=0.4, color="C0", alpha=0.6, label="error")
    a.plot(t[steady], low[steady] * DEG, lw=1.2, color="C3", label=f"below {p.metrics.split_frequency:g} Hz")
    a.set_ylim(*_robust_limits(err[steady] * DEG))
    a.axvspan(z0, z1, color="0.85", zorder=0, label="zoom (right, middle)")
    a.set_ylabel("rate error δ̇ − δ̇_cmd (deg/s)")
    a.set_title(f"rate error after the start-up (t ≥ {start:g} s)")
    a.legend(loc="best", fontsize=8)

    a = ax[1, 1]
    a.plot(t[zoom], err[zoom] * DEG, lw=1, color="C0", label="error")
    a.plot(t[zoom], low[zoom] * DEG, lw=1.2, color="C3", label=f"below {p.metrics.split_frequency:g} Hz")
    a.set_ylabel("rate error (deg/s)")
    a.set_title(f"zoom: {z1 - z0:.2g} s ({ZOOM_PERIODS:g} periods of {f_line:.3g} Hz)")
    a.legend(loc="best", fontsize=8)

    a = ax[1, 0]
    a.plot(t, result["motor_speed"] * DEG, lw=0.8, color="C2")
    a.set_ylabel("motor speed (deg/s)")
    a.set_title(f"motor speed (N = {d.ratio:g} × gimbal rate)" if p.harmonic else "motor speed (= gimbal rate)")

    a = ax[2, 0]
    a.plot(t, result["i_q"], lw=0.6, color="C1", label="i_q")
    a.plot(t, result["iq_ref"], lw=0.6, color="k", alpha=0.5, label="i_q*")
    a.set_ylabel("q current (A)")
    a.set_title("motor current")
    a.legend(loc="best", fontsize=8)

    a = ax[2, 1]
    for name, label in (("flexspline_torque", "flexspline T_cfs"), ("bearing_friction", "bearing T_fg"),
                        ("base_torque", "base coupling T_gw")):
        if np.any(result[name] != 0):
            a.plot(t, result[name], lw=0.6, label=label)
    a.set_ylabel("torque on the gimbal (N·m)")
    a.set_title("torques")
    if a.lines:
        a.legend(loc="best", fontsize=8)
    for a in ax.ravel():
        a.grid(True, alpha=0.3)
        a.set_xlabel("time (s)")
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig
