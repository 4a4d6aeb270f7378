"""The harmonic-drive resonance: predicted, identified, notched, compensated (issue 5).

What this module answers, each from the parameter set (nothing hand-typed):

* :func:`predicted_resonance` — f_a, f_r and ζ of the linearised two-inertia
  plant (parameters.md V3);
* :func:`frf_test` — a frequency-response test on the *nonlinear simulation*:
  a logarithmic chirp added to the current reference i_q* (the kernel's
  injection input), the plant FRF i_q* → ω_m estimated by the indirect
  closed-loop method ``H = G_ry / G_ru`` (r the injected current, u the
  applied i_q*, y the motor speed; disturbances and encoder noise are
  uncorrelated with r, so the feedback does not bias it), coherence, and the
  resonance / anti-resonance with damping fitted by
  :func:`sgcmg.analysis.frf.fit_resonance`;
* :func:`worst_margins` — the margins of any configuration (notch, scheduled
  notch, disturbance observer) from :func:`sgcmg.analysis.evaluate.linear_speed_loop`;
* :func:`load_shift` — how far the tangent-stiffness resonance moves over
  the flexspline-torque range of the seed's two scenarios, against the
  notch width;
* :func:`resonance_report` — all of it as one JSON-ready dict plus PNG
  figures for the paper report.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
from scipy import signal

from ..analysis.evaluate import linear_plant, linear_speed_loop
from ..analysis.frf import fit_resonance
from ..analysis.linear import margin_to_json, modal_damping
from ..control import compensation as comp
from ..control.filters import notch_coefficients
from ..params import Params, preset, with_overrides

__all__ = [
    "linearised",
    "predicted_resonance",
    "frf_test",
    "load_shift",
    "resonance_report",
    "FIGURES",
]

#: Figure names returned by :func:`resonance_report` (PNG bytes under ``report["figures"]``).
FIGURES = ("resonance_frf", "resonance_loop", "resonance_load_shift")


def linearised(p: Params) -> Params:
    """``p`` with every nonlinearity of the plant off: the linearised plant as a simulation.

    Hysteresis K_st, mesh Coulomb/Stribeck, motor Coulomb, bearing Coulomb and
    Dahl, cogging and ripple are set to 0; inertias, K1, N and the viscous
    terms (K_vh, motor viscous, K_v) stay, which is exactly
    :func:`sgcmg.analysis.evaluate.linear_plant`.
    """
    return with_overrides(p, {
        "harmonic_drive.hysteresis_coeff": 0.0, "harmonic_drive.coulomb_torque": 0.0,
        "harmonic_drive.stribeck_torque": 0.0, "motor.coulomb_torque": 0.0, "bearing.coulomb_torque": 0.0,
        "motor.cogging_torque": 0.0, "motor.ripple_fraction": 0.0,
    }, origin="linearised (studies.resonance)")


def predicted_resonance(p: Params) -> dict:
    """Anti-resonance, resonance (Hz) and open-loop modal damping of the linearised plant."""
    d = p.derived()
    c_m = p.motor.viscous_coeff + p.harmonic_drive.viscous_coeff
    zeta = modal_damping(d.motor_side_inertia, d.load_inertia, p.harmonic_drive.stiffness, d.ratio,
                         c_m=c_m, c_L=p.bearing.viscous_coeff)
    return {"antiresonance_frequency_hz": d.antiresonance_frequency,
            "resonance_frequency_hz": d.resonance_frequency, "resonance_damping": zeta}


def _chirp_injection(start: float, T: float, f0: float, f1: float, amplitude: float):
    k = math.log(f1 / f0)

    def f(t):
        tau = np.asarray(t, float) - start
        on = (tau >= 0.0) & (tau <= T)
        tau_c = np.clip(tau, 0.0, T)
        return np.where(on, amplitude * np.sin(2 * math.pi * f0 * T * (np.exp(k * tau_c / T) - 1.0) / k), 0.0)

    return f


def frf_test(p: Params, *, f0: float = 2.0, f1: float = 60.0, amplitude: float = 0.2, duration: float = 120.0,
             settle: float = 3.0, segment: float = 30.0, band: tuple[float, float] = (5.0, 40.0)) -> dict:
    """Identify the drive's resonance from a chirp into i_q* of the nonlinear simulation.

    Parameters
    ----------
    p : Params
        The configuration, run in its own scenario (the operating point: e.g.
        the seed's constant 2 deg/s), for ``settle + duration`` seconds.
    f0, f1 : float
        Chirp start and end frequency, Hz.
    amplitude : float
        Chirp amplitude, A (current reference).
    duration : float
        Chirp length, s.
    settle : float
        Time before the chirp starts, s (start-up transient, not analysed).
    segment : float
        Welch segment length, s (frequency resolution 1/segment).
    band : (float, float)
        Search band of the fit, Hz.

    Returns
    -------
    dict
        ``freq`` (Hz), ``H`` (motor speed per motor torque, rad/s per N·m,
        complex), ``coherence`` (of the injected current and the motor
        speed), and the fit: ``resonance_frequency_hz``,
        ``resonance_damping``, ``antiresonance_frequency_hz``,
        ``antiresonance_damping``.
    """
    from ..sim.engine import simulate

    p_run = with_overrides(p, {"scenario.duration": settle + duration + 0.5}, origin="frf test")
    inj = _chirp_injection(settle, duration, f0, f1, amplitude)
    res = simulate(p_run, current_injection=inj)
    fs = p.solver.save_rate
    w = (res.t >= settle) & (res.t <= settle + duration)
    r = inj(res.t[w])
    y = res["motor_speed"][w]
    u = res["iq_ref"][w]
    kw = dict(fs=fs, window="hann", nperseg=int(segment * fs), detrend="linear")
    freq, g_ry = signal.csd(r, y, **kw)
    _, g_ru = signal.csd(r, u, **kw)
    _, g_rr = signal.welch(r, **kw)
    _, g_yy = signal.welch(y, **kw)
    with np.errstate(divide="ignore", invalid="ignore"):
        H = g_ry / g_ru / p.derived().torque_constant
        coh = np.nan_to_num(np.abs(g_ry) ** 2 / (g_rr * g_yy))
    fit = fit_resonance(freq, H, coh, band[0], band[1])
    return {"freq": freq, "H": H, "coherence": coh, **fit}


def _margins(loop) -> dict:
    return {"gain_margin_db": margin_to_json(loop.gain_margin_db),
            "phase_margin_deg": margin_to_json(loop.phase_margin_deg),
            "crossover_hz": margin_to_json(loop.crossover_hz), "stable": loop.stable}


def plant_at_resonance(p: Params, f_r: float):
    """The linear two-inertia plant of ``p`` with the stiffness that puts its resonance at f_r (Hz).

    The frozen-parameter plant of a load at which the tangent stiffness gives f_r.
    """
    from ..analysis.linear import two_inertia_plant

    d = p.derived()
    k = (2 * math.pi * f_r) ** 2 / (1.0 / d.load_inertia + 1.0 / (d.motor_side_inertia * d.ratio**2))
    return two_inertia_plant(d.motor_side_inertia, d.load_inertia, k, d.ratio,
                             c_m=p.motor.viscous_coeff + p.harmonic_drive.viscous_coeff, c_L=p.bearing.viscous_coeff)


def schedule_loops(p: Params) -> list:
    """Frozen-parameter loops of a scheduled notch: at each breakpoint of the schedule the plant
    stiffened to the tangent stiffness there and the notch at its centre there."""
    centres = sorted(set(comp.notch_schedule_table(p)[1]))
    return [linear_speed_loop(p, f, plant=plant_at_resonance(p, f)) for f in centres]


def worst_margins(p: Params) -> dict:
    """Margins of ``p``'s loop on the linear plant; for a scheduled notch the worst over
    :func:`schedule_loops` (each centre with the plant at the load that gives it)."""
    if not (p.filters.notch and p.filters.notch_schedule):
        return _margins(linear_speed_loop(p))
    loops = schedule_loops(p)
    out = {"gain_margin_db": min(lp.gain_margin_db for lp in loops),
           "phase_margin_deg": min(lp.phase_margin_deg for lp in loops),
           "crossover_hz": None, "stable": all(lp.stable for lp in loops)}
    return {k: margin_to_json(v) if isinstance(v, float) else v for k, v in out.items()}


def closed_loop_mode(loop, f_lo: float = 5.0, f_hi: float = 40.0) -> dict | None:
    """Frequency (Hz) and damping of the least-damped closed-loop pole pair in [f_lo, f_hi]."""
    z = loop.closed_loop.poles().astype(complex)
    z = z[np.abs(z) > 1e-12]
    s = np.log(z) / loop.Ts
    s = s[(s.imag > 0) & (np.abs(s) > 2 * math.pi * f_lo) & (np.abs(s) < 2 * math.pi * f_hi)]
    if s.size == 0:
        return None
    zeta = -s.real / np.abs(s)
    i = int(np.argmin(zeta))
    return {"frequency_hz": float(np.abs(s[i]) / (2 * math.pi)), "damping": float(zeta[i])}


def load_shift(p: Params, torque_range: tuple[float, float] | None = None) -> dict:
    """The resonance under load (tangent stiffness of K1·Δθ + K_st·|Δθ|^α) against the notch width.

    Parameters
    ----------
    p : Params
        Harmonic-drive configuration.
    torque_range : (float, float), optional
        Smallest and largest |T_cfs| of the scenarios, N·m (default: 5 % of and
        twice :func:`sgcmg.control.compensation.reference_load_torque`).

    Returns
    -------
    dict
        ``f_r_unloaded_hz`` (K1 alone), ``f_r_at_min_load_hz``,
        ``f_r_at_max_load_hz``, ``f_r_at_reference_load_hz``, the notch band
        ``notch_band_hz`` (−3 dB points of the notch at the unloaded f_r) and
        ``outside_notch`` (True if the load range moves f_r out of it).
    """
    t_ref = comp.reference_load_torque(p)
    lo, hi = torque_range if torque_range is not None else (0.05 * t_ref, 2.0 * t_ref)
    f_r0 = p.derived().resonance_frequency
    w = p.filters.notch_width * math.sqrt(max(1.0 - 2.0 * 10 ** (-p.filters.notch_depth / 10.0), 0.0))
    band = (f_r0 * (math.sqrt(1 + (w / 2) ** 2) - w / 2), f_r0 * (math.sqrt(1 + (w / 2) ** 2) + w / 2))
    f_lo_load = comp.resonance_at_load(p, hi)[1]
    f_hi_load = comp.resonance_at_load(p, lo)[1]
    return {
        "f_r_unloaded_hz": f_r0,
        "load_range_nm": [lo, hi],
        "reference_load_nm": t_ref,
        "f_r_at_reference_load_hz": comp.resonance_at_load(p, t_ref)[1],
        "f_r_at_max_load_hz": f_lo_load,
        "f_r_at_min_load_hz": f_hi_load,
        "notch_band_hz": list(band),
        "outside_notch": bool(f_hi_load > band[1] or f_lo_load < band[0]),
    }


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def _figures(p, frf_lin, frf_nl, loops, shift, torques_seen) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs = {}
    # Identified vs predicted FRF.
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
    a2.set_ylabel("coherence")
    a2.set_xlabel("frequency (Hz)")
    fig.tight_layout()
    figs["resonance_frf"] = _png(fig)

    # Open loops.
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    fr = np.geomspace(0.5, 900, 2000)
    for name, lp in loops.items():
        z = np.exp(2j * math.pi * fr * lp.Ts)
        from ..analysis.linear import _siso_response

        L = _siso_response(lp.open_loop, z)
        ax.loglog(fr, np.abs(L), label=f"{name}: GM {lp.gain_margin_db:.1f} dB, PM {lp.phase_margin_deg:.0f}°")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|L(e^{jωT})|")
    ax.set_title("Speed-loop open loop at i_q* (linear plant)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    figs["resonance_loop"] = _png(fig)

    # Resonance vs load.
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    t_ref = shift["reference_load_nm"]
    tt = np.geomspace(0.01 * t_ref, 20 * t_ref, 200)
    ax.semilogx(tt, [comp.resonance_at_load(p, x)[1] for x in tt], label="f_r, tangent stiffness")
    ax.axhline(shift["f_r_unloaded_hz"], color="k", ls="--", lw=1, label="f_r with K1 alone")
    ax.axhspan(*shift["notch_band_hz"], color="C1", alpha=0.25, label="notch −3 dB band at f_r(K1)")
    for i, (name, (lo, hi)) in enumerate(torques_seen.items()):
        ax.axvspan(max(lo, tt[0]), hi, color=f"C{i + 2}", alpha=0.15, label=f"|T_cfs| seen, {name}")
    ax.set_ylim(0, min(120, 1.5 * max(comp.resonance_at_load(p, tt[0])[1], 30)))
    ax.set_xlabel("flexspline torque |T_cfs| (N·m)")
    ax.set_ylabel("resonance (Hz)")
    ax.set_title("Resonance shift with load (K1·Δθ + K_st·|Δθ|^α)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    figs["resonance_load_shift"] = _png(fig)
    return figs


def resonance_report(p: Params | None = None, *, out_dir: str | Path | None = None, figures: bool = True,
                     frf_duration: float = 120.0, nonlinear_frf: bool = True,
                     torques_seen: dict | None = None) -> dict:
    """Numbers (and figures) of issue 5 for the paper report.

    Parameters
    ----------
    p : Params, optional
        Harmonic-drive configuration (default: preset ``seed-harmonic``).
    out_dir : path, optional
        Where to write the figures as ``<name>.png`` (see :data:`FIGURES`).
    figures : bool
        Make the figures (PNG bytes under ``"figures"``).
    frf_duration : float
        Chirp length of each FRF test, s.
    nonlinear_frf : bool
        Also identify on the full nonlinear plant (at the constant 2 deg/s).
    torques_seen : dict, optional
        ``{scenario: (min |T_cfs|, max |T_cfs|)}`` (N·m) from the study's runs;
        default: from two short plain runs (constant and sine).

    Returns
    -------
    dict
        JSON-ready except ``figures``: ``predicted``, ``identified_linearised``,
        ``identified_nonlinear``, ``identified_vs_predicted_error``,
        ``notch`` (design and margins, from the predicted and the identified
        f_r), ``margins`` (per configuration), ``closed_loop_mode``,
        ``load_shift``, ``notch_schedule``, ``observer``.
    """
    from .variants import compensation_variants

    p = preset("seed-harmonic") if p is None else p
    p_const = with_overrides(p, {"scenario.name": "constant"}, origin="resonance report")
    pred = predicted_resonance(p)
    frf_lin = frf_test(linearised(p_const), duration=frf_duration)
    frf_nl = frf_test(p_const, duration=frf_duration) if nonlinear_frf else None

    def fit_only(fr):
        return None if fr is None else {k: v for k, v in fr.items() if k not in ("freq", "H", "coherence")}

    ident = fit_only(frf_lin)
    err = abs(ident["resonance_frequency_hz"] / pred["resonance_frequency_hz"] - 1.0)
    err_a = abs(ident["antiresonance_frequency_hz"] / pred["antiresonance_frequency_hz"] - 1.0)

    base = with_overrides(p, {"filters.notch": False, "filters.notch_schedule": False,
                              "compensation.strategy": "none"}, origin="resonance report")
    configs = {"harmonic": base}
    configs.update({label: transform(base) for label, transform in compensation_variants()})
    notch_pred = with_overrides(base, {"filters.notch": True}, origin="resonance report")
    notch_ident = with_overrides(base, {"filters.notch": True,
                                        "filters.notch_frequency": ident["resonance_frequency_hz"]},
                                 origin="resonance report")
    configs["harmonic+notch (static, predicted f_r)"] = notch_pred
    configs["harmonic+notch (static, identified f_r)"] = notch_ident
    loops = {k: linear_speed_loop(v) for k, v in configs.items()}
    margins = {k: worst_margins(v) for k, v in configs.items()}
    modes = {k: closed_loop_mode(lp) for k, lp in loops.items()}
    fs = p.control.speed_loop_rate
    b, a = notch_coefficients(pred["resonance_frequency_hz"], p.filters.notch_depth, p.filters.notch_width, fs)

    if torques_seen is None:
        from ..sim.engine import simulate_batch

        runs = simulate_batch([with_overrides(base, {"scenario.name": s, "scenario.duration": 12.0})
                               for s in ("constant", "sine")], signals=["flexspline_torque"])
        torques_seen = {}
        for s, r in zip(("constant", "sine"), runs):
            tq = np.abs(r["flexspline_torque"][r.t >= 2.0])
            torques_seen[s] = (float(np.percentile(tq, 1)), float(tq.max()))
    lo = min(v[0] for v in torques_seen.values())
    hi = max(v[1] for v in torques_seen.values())
    shift = load_shift(p, (max(lo, 1e-6), hi))
    sched_t, sched_f = comp.notch_schedule_table(p)

    report = {
        "predicted": pred,
        "identified_linearised": ident,
        "identified_nonlinear": fit_only(frf_nl),
        "identified_vs_predicted_error": {"resonance": err, "antiresonance": err_a},
        "notch": {
            "centre_predicted_hz": pred["resonance_frequency_hz"],
            "centre_identified_hz": ident["resonance_frequency_hz"],
            "depth_db": p.filters.notch_depth, "width": p.filters.notch_width, "fs_hz": fs,
            "b": [float(v) for v in b], "a": [float(v) for v in a],
        },
        "margins": margins,
        "closed_loop_mode": modes,
        "load_shift": {**shift, "torques_seen_nm": {k: list(v) for k, v in torques_seen.items()}},
        "notch_schedule": {"torque_nm": [float(v) for v in sched_t], "centre_hz": [float(v) for v in sched_f]},
        "observer": {"nominal_inertia": comp.observer_nominal_inertia(with_overrides(base, {"compensation.strategy": "dob"})),
                     "bandwidth_hz": comp.observer_bandwidth(base)},
    }
    if figures:
        shown = {k: loops[k] for k in loops if "static, identified" not in k}
        report["figures"] = _figures(p, frf_lin, frf_nl, shown, shift, torques_seen)
        if out_dir is not None:
            out = Path(out_dir)
            out.mkdir(parents=True, exist_ok=True)
            for name, png in report["figures"].items():
                (out / f"{name}.png").write_bytes(png)
    return report
