"""Figures of a single run."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_run"]

DEG = 180.0 / math.pi


def plot_run(result, path=None):
    """Four panels: gimbal rate and command, rate error, motor speed and currents, torques.

    Parameters
    ----------
    result : SimulationResult
    path : path-like, optional
        Where to save the PNG; the figure is closed after saving.
    """
    t = result.t
    p = result.params
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True, constrained_layout=True)
    ax[0].plot(t, result["gimbal_rate_cmd"] * DEG, "k--", lw=1, label="command")
    ax[0].plot(t, result["gimbal_rate"] * DEG, lw=1, label="gimbal rate")
    ax[0].set_ylabel("gimbal rate [deg/s]")
    ax[0].legend(loc="best")
    ax[0].set_title(f"{p.drive.kind} drive, scenario '{p.scenario.name}' ({p.source})")
    err = (result["gimbal_rate"] - result["gimbal_rate_cmd"]) * DEG
    ax[1].plot(t, err, lw=0.8)
    ax[1].set_ylabel("rate error [deg/s]")
    ax[1].axvline(p.metrics.start, color="0.6", ls=":", label="metrics start")
    ax[1].legend(loc="best")
    ax[2].plot(t, result["motor_speed"], lw=1, label="motor speed [rad/s]")
    ax2 = ax[2].twinx()
    ax2.plot(t, result["i_q"], "C1", lw=0.8, label="i_q [A]")
    ax2.set_ylabel("i_q [A]", color="C1")
    ax[2].set_ylabel("motor speed [rad/s]")
    for name, label in (("flexspline_torque", "flexspline T_cfs"), ("bearing_friction", "bearing T_fg"),
                        ("base_torque", "base coupling T_gw")):
        if np.any(result[name] != 0):
            ax[3].plot(t, result[name], lw=0.8, label=label)
    ax[3].set_ylabel("torque [N·m]")
    ax[3].set_xlabel("time [s]")
    ax[3].legend(loc="best")
    for a in ax:
        a.grid(True, alpha=0.3)
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig
