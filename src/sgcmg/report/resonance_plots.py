"""Figures of the resonance section of the seed study (drawn from :func:`sgcmg.studies.resonance.resonance_report`)."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..analysis.evaluate import linear_plant  # noqa: E402
from ..analysis.linear import siso_response  # noqa: E402
from ..control.schedule import resonance_at_load  # noqa: E402

__all__ = ["RESONANCE_FIGURES", "resonance_figures"]

#: The figures, with their captions.
RESONANCE_FIGURES = {
    "resonance_frf": "Chirp identification of the speed-loop plant (i_q* → motor rate): estimated FRF with "
                     "its coherence against the linear model, and the fitted resonance and anti-resonance.",
    "resonance_loop": "Open speed loops of the plain harmonic drive and the compensated configurations, "
                      "at a 5 Hz bandwidth (the identification run's).",
    "resonance_load_shift": "The two-inertia resonance against the flexspline torque (tangent stiffness "
                            "K1 + α·K_st·|Δθ|^(α−1)), the seed scenarios' load range and the notch width.",
}


def _frf(p, frf_lin, frf_nl):
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True, height_ratios=[3, 1])
    plant = linear_plant(p)
    f = frf_lin["freq"]
    keep = (f >= 2) & (f <= 60)
    resp = np.array([plant(2j * math.pi * fi)[0, 0] for fi in f[keep]])
    a1.loglog(f[keep], np.abs(frf_lin["H"][keep]), label="identified, linearised plant (simulated chirp)")
    if frf_nl is not None:
        a1.loglog(f[keep], np.abs(frf_nl["H"][keep]), label="identified, full nonlinear plant at 2 deg/s", alpha=0.8)
    a1.loglog(f[keep], np.abs(resp), "k--", lw=1, label="linear model")
    a1.axvline(frf_lin["resonance_frequency_hz"], color="C0", ls=":", lw=1)
    a1.axvline(frf_lin["antiresonance_frequency_hz"], color="C0", ls=":", lw=1)
    a1.set_ylabel("|ω_m / T_e|  (rad/s per N·m)")
    a1.legend(fontsize=8)
    a1.set_title("Motor speed / motor torque: identified vs predicted")
    a2.semilogx(f[keep], frf_lin["coherence"][keep], label="linearised")
    if frf_nl is not None:
        a2.semilogx(f[keep], frf_nl["coherence"][keep], label="nonlinear")
    a2.set_ylim(0, 1.05)
    a2.set_ylabel("coherence (-)")
    a2.set_xlabel("frequency (Hz)")
    fig.tight_layout()
    return fig


def _loops(loops):
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    fr = np.geomspace(0.5, 900, 2000)
    for name, lp in loops.items():
        L = siso_response(lp.open_loop, np.exp(2j * math.pi * fr * lp.Ts))
        ax.loglog(fr, np.abs(L), label=f"{name}: GM {lp.gain_margin_db:.1f} dB, PM {lp.phase_margin_deg:.0f}°")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|L(e^{jωT})| (-)")
    ax.set_title("Speed-loop open loop at i_q* (linear plant)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _load_shift(p, shift, torques_seen):
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    t_ref = shift["reference_load_nm"]
    tt = np.geomspace(0.01 * t_ref, 20 * t_ref, 200)
    ax.semilogx(tt, [resonance_at_load(p, x)[1] for x in tt], label="f_r, tangent stiffness")
    ax.axhline(shift["f_r_unloaded_hz"], color="k", ls="--", lw=1, label="f_r with K1 alone")
    ax.axhspan(*shift["notch_band_hz"], color="C1", alpha=0.25, label="notch −3 dB band at f_r(K1)")
    for i, (name, (lo, hi)) in enumerate(torques_seen.items()):
        ax.axvspan(max(lo, tt[0]), hi, color=f"C{i + 2}", alpha=0.15, label=f"|T_cfs| seen, {name}")
    ax.set_ylim(0, min(120, 1.5 * max(resonance_at_load(p, tt[0])[1], 30)))
    ax.set_xlabel("flexspline torque |T_cfs| (N·m)")
    ax.set_ylabel("resonance (Hz)")
    ax.set_title("Resonance shift with load (K1·Δθ + K_st·|Δθ|^α)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def resonance_figures(arrays: dict, out_dir: Path) -> list[dict]:
    """Draw the three figures from ``arrays`` (the second value of ``resonance_report``) into out_dir.

    Returns ``[{"file", "caption"}, ...]`` in the order of :data:`RESONANCE_FIGURES`.
    """
    p = arrays["params"]
    figs = {"resonance_frf": _frf(p, arrays["frf_linearised"], arrays["frf_nonlinear"]),
            "resonance_loop": _loops(arrays["loops"]),
            "resonance_load_shift": _load_shift(p, arrays["load_shift"], arrays["torques_seen"])}
    out = []
    for name, fig in figs.items():
        fig.savefig(Path(out_dir) / f"{name}.png", dpi=110)
        plt.close(fig)
        out.append({"file": f"{name}.png", "caption": RESONANCE_FIGURES[name]})
    return out
