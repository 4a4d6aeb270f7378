"""Figure of an array run: attitude error, body rate, gimbal rates, torques and the singularity measure."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["plot_array_run"]

DEG = 180.0 / math.pi


def plot_array_run(result, path=None):
    """Five panels: attitude error (deg), body rate (deg/s), gimbal rates and commands (deg/s), array and
    commanded torque (N·m), singularity measure (-).

    Parameters
    ----------
    result : ArraySimulationResult
    path : path-like, optional
        Where to save the PNG; the figure is closed after saving.
    """
    t = result.t
    ap = result.params
    fig, ax = plt.subplots(5, 1, figsize=(9, 12), sharex=True, constrained_layout=True)
    ax[0].set_title(f"{ap.n_units}-unit {ap.array.geometry} array, {ap.array.servo_mode} servos, "
                    f"{ap.manoeuvre.kind} ({ap.source})")
    if ap.steered:
        err = result.vector("attitude_error") * DEG
        for j, c in enumerate("xyz"):
            ax[0].plot(t, err[:, j], lw=0.9, label=f"θ_e,{c}")
        ax[0].set_ylabel("attitude error [deg]")
        ax[0].legend(loc="best", ncol=3)
    else:
        ax[0].text(0.5, 0.5, "gimbal table: no attitude reference", transform=ax[0].transAxes, ha="center")
        ax[0].set_ylabel("attitude error [deg]")
    w = result.vector("body_rate") * DEG
    for j, c in enumerate("xyz"):
        ax[1].plot(t, w[:, j], lw=0.9, label=f"ω_{c}")
    ax[1].set_ylabel("body rate [deg/s]")
    ax[1].legend(loc="best", ncol=3)
    rate, cmd = result.unit("gimbal_rate") * DEG, result.unit("gimbal_rate_cmd") * DEG
    for i in range(ap.n_units):
        line, = ax[2].plot(t, rate[:, i], lw=0.9, label=f"unit {i + 1}")
        ax[2].plot(t, cmd[:, i], "--", lw=0.7, color=line.get_color())
    ax[2].set_ylabel("gimbal rate (-- command) [deg/s]")
    ax[2].legend(loc="best", ncol=min(ap.n_units, 4))
    tau, tau_c = result.vector("array_torque"), result.vector("torque_cmd")
    for j, c in enumerate("xyz"):
        line, = ax[3].plot(t, tau[:, j], lw=0.9, label=f"τ_{c}")
        ax[3].plot(t, tau_c[:, j], "--", lw=0.7, color=line.get_color())
    ax[3].set_ylabel("array torque (-- commanded) [N·m]")
    ax[3].legend(loc="best", ncol=3)
    ax[4].plot(t, result["singularity_measure"], lw=1.0, label="m = √det(A·Aᵀ)/h̄³")
    ax[4].axhline(ap.steering.singular_measure_min, color="0.5", ls=":", label="steering.singular_measure_min")
    ax[4].set_ylabel("singularity measure [-]")
    ax[4].set_xlabel("time [s]")
    ax[4].legend(loc="best")
    for a in ax:
        a.grid(True, alpha=0.3)
    if path is not None:
        fig.savefig(path, dpi=100)
        plt.close(fig)
    return fig
