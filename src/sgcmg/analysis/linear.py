"""Linear models of the gimbal servo and the one discrete speed-loop builder (python-control).

Plant (:mod:`sgcmg.models.two_inertia` gives its equations): the two-inertia
model of motor, harmonic drive and gimbal with friction linearised to viscous
terms, or for direct drive one rigid inertia
``(J_m + J_L) d2d/dt2 = T_e - (c_m + c_L) d'`` with ``w_m = d'``.

Speed loop (all rates in motor units, rad/s at the motor), sampled at f_s,
exactly the kernel's (:mod:`sgcmg.sim.controllers`)::

    e = w_ref - w_f
    u_pi = kp e + I,        I[k+1] = I[k] + ki Ts e[k]      (forward Euler)
    i_q* = notch(u_pi + DOB) delayed by compute_delay_samples
    i_q / i_q* = w_ci / (s + w_ci),   T_e = K_t i_q         (continuous, ZOH input)
    w_meas[k] = (theta[k] - theta[k-1]) / Ts                (backward difference of angle)
    w_f[k] = w_f[k-1] + a (w_meas[k] - w_f[k-1])            (rate low-pass)

For gimbal feedback ``theta = N delta`` (the gimbal encoder angle times N);
the optional disturbance observer reads the motor encoder
(:mod:`sgcmg.control.observer`).

Dual feedback: the PI above runs on the motor encoder and its reference is
corrected by an outer integral loop on the gimbal encoder (motor units)::

    w_ref,in = w_ref + I_o,   I_o[k+1] = I_o[k] + w_o Ts (w_ref - N r_g[k])
    r_g[k] = (delta[k] - delta[k-1]) / Ts                   (no low-pass)

The backward difference of the sampled angle is modelled exactly: it is
the mean rate over the last speed period, ``(1/Ts) * integral of w dt``,
which the ZOH discretisation of the plant augmented with the angle state
gives without approximation. The angle itself is not kept as a state (it
would be a pole at z = 1 cancelled by the difference); the measurement
``w_meas`` is a state instead. See :func:`speed_loop`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import control
import numpy as np

from .._checks import require_nonnegative_finite, require_positive_finite
from ..control.filters import lowpass_coefficient
from ..models.two_inertia import state_matrices

__all__ = [
    "two_inertia_plant",
    "rigid_plant",
    "modal_damping",
    "SpeedLoop",
    "speed_loop",
    "dob_transfer_functions",
    "loop_margins",
    "siso_response",
    "bandwidth_for_margins",
    "margin_to_json",
]

_INPUTS = ["torque_em"]
_OUTPUTS = ["motor_speed", "gimbal_rate"]


def _two_inertia_matrices(J_m, J_L, K, N, c_m, c_L, c_tw):
    return state_matrices(
        require_positive_finite("J_m", J_m), require_positive_finite("J_L", J_L),
        require_positive_finite("K", K), require_positive_finite("N", N),
        require_nonnegative_finite("c_m", c_m), require_nonnegative_finite("c_L", c_L),
        require_nonnegative_finite("c_tw", c_tw))


def two_inertia_plant(J_m: float, J_L: float, K: float, N: float, c_m: float = 0.0, c_L: float = 0.0,
                      c_tw: float = 0.0) -> control.StateSpace:
    """Two-inertia model of motor, harmonic drive and gimbal (:mod:`sgcmg.models.two_inertia`).

    Parameters
    ----------
    J_m : float
        Motor-side inertia J_pw + J_hw (kg m^2, motor shaft).
    J_L : float
        Gimbal-axis inertia J_gwz (kg m^2).
    K : float
        Flexspline stiffness K1, output side (N m/rad).
    N : float
        Reduction ratio N_hdt (dimensionless).
    c_m : float, optional
        Motor-side viscous coefficient, motor viscous + mesh K_vh
        (N m s/rad, motor shaft).
    c_L : float, optional
        Gimbal bearing viscous coefficient K_v (N m s/rad).
    c_tw : float, optional
        Viscous damping of the flexspline twist (N m s/rad, output side).

    Returns
    -------
    control.StateSpace
        Continuous, input ``torque_em`` T_e (N m); outputs ``motor_speed``
        w_m and ``gimbal_rate`` d' (rad/s); states ``twist``
        ``theta_m/N - delta`` (rad), ``motor_speed``, ``gimbal_rate``.
    """
    A, B, C, D = _two_inertia_matrices(J_m, J_L, K, N, c_m, c_L, c_tw)
    return control.ss(
        A, B, C, D,
        inputs=_INPUTS, outputs=_OUTPUTS,
        states=["twist", "motor_speed", "gimbal_rate"],
        name="two_inertia_plant",
    )


def rigid_plant(J: float, c: float = 0.0) -> control.StateSpace:
    """Rigid (direct-drive) gimbal: ``J d2d/dt2 = T_e - c d'``.

    Parameters
    ----------
    J : float
        Total inertia J_m + J_L (kg m^2).
    c : float, optional
        Total viscous coefficient c_m + c_L (N m s/rad).

    Returns
    -------
    control.StateSpace
        Input ``torque_em`` (N m); outputs ``motor_speed`` and
        ``gimbal_rate`` (rad/s), both equal to d'; one state ``gimbal_rate``.
    """
    J = require_positive_finite("J", J)
    c = require_nonnegative_finite("c", c)
    return control.ss(
        [[-c / J]], [[1.0 / J]], [[1.0], [1.0]], [[0.0], [0.0]],
        inputs=_INPUTS, outputs=_OUTPUTS, states=["gimbal_rate"],
        name="rigid_plant",
    )


def modal_damping(J_m: float, J_L: float, K: float, N: float, c_m: float = 0.0, c_L: float = 0.0,
                  c_tw: float = 0.0) -> float:
    """Damping ratio of the resonance from the plant eigenvalues.

    ``zeta = -Re(lambda) / |lambda|`` of the eigenvalue with the largest
    imaginary part of :func:`two_inertia_plant`'s A matrix.

    Parameters
    ----------
    J_m, J_L, K, N, c_m, c_L, c_tw : float
        As in :func:`two_inertia_plant`.

    Returns
    -------
    float
        zeta (dimensionless); 1.0 if the mode is overdamped (real eigenvalues).
    """
    A, *_ = _two_inertia_matrices(J_m, J_L, K, N, c_m, c_L, c_tw)
    lam = np.linalg.eigvals(A)
    lam_r = lam[np.argmax(lam.imag)]
    if lam_r.imag <= 0.0:
        return 1.0
    return float(-lam_r.real / abs(lam_r))


def margin_to_json(value: float) -> float | None:
    """Map a margin or frequency to a JSON-safe value: inf or nan -> None."""
    value = float(value)
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class SpeedLoop:
    """Discrete speed loop and its stability margins.

    Attributes
    ----------
    open_loop : control.StateSpace
        L(z), loop broken at the plant input (current reference i_q*): the
        response from i_q* back round to the PI output with the sign of the
        summing junction removed; ``1 + L`` is the return difference.
    closed_loop : control.StateSpace
        From ``rate_ref`` w_ref (rad/s, motor units) to ``controlled_rate``
        (the sampled true rate that is fed back, motor units: w_m, or
        N d' for gimbal feedback), ``motor_speed``, ``gimbal_rate`` (rad/s)
        and ``current_ref`` (A).
    gain_margin_db : float
        Gain margin (dB); ``inf`` if the phase never crosses -180 deg. Taken
        at the phase crossover whose margin is closest to 0 dB, so it is
        negative where lowering the gain would destabilise the loop.
    phase_margin_deg : float
        Phase margin (deg) at the gain crossover with the smallest |PM|;
        ``inf`` if |L| never crosses 1.
    crossover_hz : float
        Gain-crossover frequency of that phase margin (Hz); ``nan`` if none.
    stability_margin : float
        Minimum distance of L(e^{jwTs}) from -1 (1/max|S|).
    stable : bool
        Whether all closed-loop poles lie strictly inside the unit circle.
    Ts : float
        Speed-loop period (s).
    outer_open_loop : control.StateSpace or None
        Dual feedback: L_o(z), the outer gimbal-rate loop broken at its
        integrator's output (motor units), the inner loop closed; None otherwise.
    outer_gain_margin_db, outer_phase_margin_deg, outer_crossover_hz : float or None
        The margins (dB, deg) and gain crossover (Hz) of ``outer_open_loop``.
    noise_loop : control.StateSpace or None
        Dual feedback: from rate noise added to the fed-back measurements,
        inputs ``noise_fb`` (the gimbal encoder's rate times N) and
        ``noise_motor`` (the motor encoder's rate), rad/s motor units, to
        ``gimbal_rate`` (rad/s); None otherwise.
    """

    open_loop: control.StateSpace
    closed_loop: control.StateSpace
    gain_margin_db: float
    phase_margin_deg: float
    crossover_hz: float
    stability_margin: float
    stable: bool
    Ts: float
    outer_open_loop: control.StateSpace | None = None
    outer_gain_margin_db: float | None = None
    outer_phase_margin_deg: float | None = None
    outer_crossover_hz: float | None = None
    noise_loop: control.StateSpace | None = None

    def meets(self, gm_min_db: float = 6.0, pm_min_deg: float = 45.0) -> bool:
        """True if the closed loop is stable and both margins meet the limits (with dual feedback, at the
        plant input and at the outer loop's break both)."""
        ok = self.stable and self.gain_margin_db >= gm_min_db and self.phase_margin_deg >= pm_min_deg
        if self.outer_open_loop is not None:
            ok = ok and self.outer_gain_margin_db >= gm_min_db and self.outer_phase_margin_deg >= pm_min_deg
        return bool(ok)

    def margins_json(self) -> dict[str, float | None]:
        """Margins as a JSON-safe dict (inf/nan -> None)."""
        return {
            "gain_margin_db": margin_to_json(self.gain_margin_db),
            "phase_margin_deg": margin_to_json(self.phase_margin_deg),
            "crossover_hz": margin_to_json(self.crossover_hz),
            "stability_margin": margin_to_json(self.stability_margin),
            "stable": self.stable,
        }


def dob_transfer_functions(J_n: float, K_t: float, f_q: float, fs: float, beta: float = 1.0):
    """The observer's two transfer functions to the compensating current (A), discrete at f_s.

    Returns
    -------
    from_current, from_rate : control.TransferFunction
        ``i*_comp = from_current·i* + from_rate·r`` (r: raw motor rate, rad/s).
    """
    Ts = 1.0 / fs
    a = lowpass_coefficient(f_q, fs)
    q = control.tf([a, 0.0], [1.0, a - 1.0], Ts)
    from_current = beta * q * control.tf([0.5, 0.5], [1.0, 0.0, 0.0], Ts)
    from_rate = -beta * J_n / (K_t * Ts) * q * control.tf([1.0, -1.0], [1.0, 0.0], Ts)
    return from_current, from_rate


def _discrete_plant_two_outputs(plant, K_t, w_ci, Ts, feedback, N):
    """ZOH model from i_q* to [fed-back rate measurement, motor-rate measurement, motor speed, gimbal rate].

    Both measurements are backward differences of the sampled angles, modelled
    exactly as the mean rate over the last period (see :func:`speed_loop`).
    """
    Ap, Bp, Cp = (np.asarray(m, float) for m in (plant.A, plant.B, plant.C))
    n = Ap.shape[0]
    c_fb = Cp[0] if feedback == "motor" else N * Cp[1]  # dual: the outer loop's gimbal encoder
    c_m = Cp[0]
    # Continuous augmented state [i_q, x_p, θ_fb, θ_m].
    A = np.zeros((n + 3, n + 3))
    A[0, 0] = -w_ci
    A[1:n + 1, 0] = K_t * Bp[:, 0]
    A[1:n + 1, 1:n + 1] = Ap
    A[n + 1, 1:n + 1] = c_fb
    A[n + 2, 1:n + 1] = c_m
    B = np.zeros((n + 3, 1))
    B[0, 0] = w_ci
    disc = control.sample_system(control.ss(A, B, np.eye(n + 3), np.zeros((n + 3, 1))), Ts, method="zoh")
    Phi, Gam = np.asarray(disc.A), np.asarray(disc.B)
    nx = n + 1
    # States [i_q, x_p, r_fb, r_m]; the angles are replaced by their differences / Ts.
    Ad = np.zeros((nx + 2, nx + 2))
    Ad[:nx, :nx] = Phi[:nx, :nx]
    Ad[nx, :nx] = Phi[nx, :nx] / Ts
    Ad[nx + 1, :nx] = Phi[nx + 1, :nx] / Ts
    Bd = np.zeros((nx + 2, 1))
    Bd[:nx, 0] = Gam[:nx, 0]
    Bd[nx, 0] = Gam[nx, 0] / Ts
    Bd[nx + 1, 0] = Gam[nx + 1, 0] / Ts
    Cd = np.zeros((4, nx + 2))
    Cd[0, nx] = 1.0
    Cd[1, nx + 1] = 1.0
    Cd[2, 1:nx] = Cp[0]
    Cd[3, 1:nx] = Cp[1]
    return control.ss(Ad, Bd, Cd, np.zeros((4, 1)), Ts, inputs=["current_ref_applied"],
                      outputs=["rate_meas", "rate_meas_motor", "motor_speed", "gimbal_rate"], name="plant_d")


def _delay_block(samples: int, Ts: float) -> control.StateSpace:
    """z**-samples as a state-space block (the identity for 0)."""
    if samples == 0:
        return control.ss([], [], [], [[1.0]], Ts)
    A = np.eye(samples, k=-1)
    B = np.zeros((samples, 1))
    B[0, 0] = 1.0
    C = np.zeros((1, samples))
    C[0, -1] = 1.0
    return control.ss(A, B, C, [[0.0]], Ts)


def speed_loop(
    plant: control.StateSpace,
    K_t: float,
    kp: float,
    ki: float,
    speed_rate_hz: float,
    current_bandwidth_hz: float,
    rate_filter_hz: float | None,
    feedback: Literal["motor", "gimbal", "dual"] = "motor",
    N: float = 1.0,
    notch: tuple[np.ndarray, np.ndarray] | None = None,
    dob: tuple[float, float, float] | None = None,
    compute_delay_samples: int = 0,
    outer_gain: float = 0.0,
) -> SpeedLoop:
    """The discrete speed loop with its optional notch and disturbance observer, and its margins.

    The continuous plant plus the first-order current loop is discretised
    with a zero-order hold at the speed period ``Ts = 1/speed_rate_hz``.
    The rate measurement is the backward difference of the sampled encoder
    angle, modelled exactly as the mean rate over the last period (see the
    module docstring), then the low-pass ``a z/(z - 1 + a)``, the PI
    ``kp + ki Ts/(z - 1)``, the observer's compensation added to the PI
    output, the notch, and ``z**-compute_delay_samples``.

    Parameters
    ----------
    plant : control.StateSpace
        Continuous plant from :func:`two_inertia_plant` or :func:`rigid_plant`
        (input T_e in N m, outputs motor_speed and gimbal_rate in rad/s).
    K_t : float
        Torque constant (N m/A).
    kp : float
        Speed PI proportional gain (A/(rad/s), motor units).
    ki : float
        Speed PI integral gain (A/rad, motor units), >= 0 (0: a P controller).
    speed_rate_hz : float
        Speed-loop sampling rate f_s (Hz).
    current_bandwidth_hz : float
        Closed current-loop bandwidth (Hz), ``w_ci = 2 pi f``.
    rate_filter_hz : float or None
        Rate low-pass corner f_lp (Hz); None for no filter.
    feedback : {'motor', 'gimbal', 'dual'}
        Fed-back rate: the motor encoder (w_m), the gimbal encoder times N, or
        both (the PI on the motor encoder, the outer integral loop on the
        gimbal encoder; see the module docstring).
    N : float, optional
        Ratio used to scale the gimbal feedback to motor units (-).
    notch : (b, a) or None
        Biquad on i_q*, coefficients in ``z**-1`` at f_s
        (:func:`sgcmg.control.filters.notch_coefficients`).
    dob : (J_n, f_q, beta) or None
        Observer nominal inertia (kg·m², motor shaft), bandwidth (Hz) and
        feedback fraction (-) (:mod:`sgcmg.control.observer`); None for none.
    compute_delay_samples : int, optional
        Whole speed periods between sampling and applying i_q* (>= 0).
    outer_gain : float, optional
        Integral gain w_o of the outer gimbal-rate loop (1/s, > 0 with
        ``feedback='dual'``, unused otherwise).

    Returns
    -------
    SpeedLoop
        ``open_loop`` is L(z) broken at i_q* (the observer's internal use of
        i_q* closed inside the controller); ``closed_loop`` from ``rate_ref``
        to ``controlled_rate``, ``motor_speed``, ``gimbal_rate``, ``current_ref``;
        with dual feedback also the outer loop broken at its integrator's
        output and ``noise_loop``.

    Raises
    ------
    ValueError
        For out-of-range arguments; the message names the argument.
    """
    K_t = require_positive_finite("K_t", K_t)
    kp = require_positive_finite("kp", kp)
    ki = require_nonnegative_finite("ki", ki)
    fs = require_positive_finite("speed_rate_hz", speed_rate_hz)
    f_ci = require_positive_finite("current_bandwidth_hz", current_bandwidth_hz)
    N = require_positive_finite("N", N)
    if feedback not in ("motor", "gimbal", "dual"):
        raise ValueError(f"feedback must be 'motor', 'gimbal' or 'dual', got {feedback!r}")
    dual = feedback == "dual"
    if dual:
        outer_gain = require_positive_finite("outer_gain", outer_gain)
    if int(compute_delay_samples) != compute_delay_samples or compute_delay_samples < 0:
        raise ValueError(f"compute_delay_samples must be an integer >= 0, got {compute_delay_samples!r}")
    if not isinstance(plant, control.StateSpace) or not plant.isctime(strict=True):
        raise ValueError("plant must be a continuous-time control.StateSpace")
    if plant.ninputs != 1 or plant.noutputs != 2:
        raise ValueError("plant must have 1 input (torque_em) and 2 outputs "
                         f"(motor_speed, gimbal_rate), got {plant.ninputs} and {plant.noutputs}")
    if dob is not None:
        J_n, f_q, beta = dob
        require_positive_finite("dob J_n", J_n)
        require_positive_finite("dob f_q", f_q)
        require_nonnegative_finite("dob beta", beta)
    Ts = 1.0 / fs
    plant_d = _discrete_plant_two_outputs(plant, K_t, 2.0 * math.pi * f_ci, Ts, feedback, N)
    if rate_filter_hz is None:
        lpf = control.ss([], [], [], [[1.0]], Ts)
    else:
        a = lowpass_coefficient(require_positive_finite("rate_filter_hz", rate_filter_hz), fs)
        lpf = control.ss(control.tf([a, 0.0], [1.0, a - 1.0], Ts))
    # With the dual feedback the PI's rate estimate comes from the motor encoder.
    lpf = control.ss(lpf, inputs=["rate_meas_motor" if dual else "rate_meas"], outputs=["rate_filt"], name="lpf")
    if ki == 0.0:
        # A P-only controller: kp (z-1)/(z-1) would leave an uncontrollable integrator at z = 1.
        pi = control.ss([], [], [], [[kp]], Ts)
    else:
        pi = control.ss(control.tf([kp, ki * Ts - kp], [1.0, -1.0], Ts))
    pi = control.ss(pi, inputs=["error"], outputs=["current_pi"], name="pi")
    if notch is None:
        nf = control.ss([], [], [], [[1.0]], Ts)
    else:
        b, a_n = (np.asarray(v, float) for v in notch)
        if b.shape != (3,) or a_n.shape != (3,) or a_n[0] == 0.0:
            raise ValueError("notch must be (b, a), two length-3 arrays with a[0] != 0")
        nf = control.ss(control.tf(b, a_n, Ts))
    nf = control.ss(nf, inputs=["current_sum"], outputs=["current_ref"], name="notch")
    delay = control.ss(_delay_block(int(compute_delay_samples), Ts), inputs=["current_ref"],
                       outputs=["current_ref_delayed"], name="delay")
    err_inputs = ["rate_ref", "outer_corr", "-rate_filt"] if dual else ["rate_ref", "-rate_filt"]
    ctrl_blocks = [lpf, pi, nf, delay, control.summing_junction(inputs=err_inputs, output="error", dt=Ts, name="err")]
    if dual:
        ctrl_blocks.append(control.summing_junction(inputs=["rate_ref", "-rate_meas"], output="outer_error", dt=Ts,
                                                    name="outer_err"))
        outer = control.ss(control.tf([outer_gain * Ts], [1.0, -1.0], Ts), inputs=["outer_error"],
                           outputs=["outer_corr"], name="outer")
    if dob is None:
        # The motor-rate input is unused without the observer (a zero gain keeps the signal defined).
        ctrl_blocks += [control.ss([], [], [], [[0.0]], Ts, inputs=["rate_meas_motor"], outputs=["comp_r"],
                                   name="dob_r"),
                        control.summing_junction(inputs=["current_pi", "comp_r"], output="current_sum", dt=Ts,
                                                 name="add")]
    else:
        f_cur, f_rate = dob_transfer_functions(J_n, K_t, f_q, fs, beta)
        # The observer reads the controller's own output i_q* (a copy of the notch output).
        ctrl_blocks += [
            control.ss(f_cur, inputs=["current_ref"], outputs=["comp_i"], name="dob_i"),
            control.ss(f_rate, inputs=["rate_meas_motor"], outputs=["comp_r"], name="dob_r"),
            control.summing_junction(inputs=["current_pi", "comp_i", "comp_r"], output="current_sum", dt=Ts,
                                     name="add"),
        ]
    ctrl = control.interconnect(ctrl_blocks + ([outer] if dual else []),
                                inputs=["rate_ref", "rate_meas", "rate_meas_motor"],
                                outputs=["current_ref_delayed"], check_unused=False, name="controller")
    # Open loop at i_q*: L = −K_y·P_y (the sign of the summing junction removed), K_y the
    # controller from the two measurements.
    open_loop = control.ss(-control.series(plant_d[0:2, 0], ctrl[0, 1:3]))
    ctrl_cl = control.ss(ctrl, inputs=["rate_ref", "rate_meas", "rate_meas_motor"], outputs=["current_ref_applied"])
    weights = [[0.0, 1.0]] if feedback == "motor" else [[N, 0.0]]
    sel = control.ss([], [], [], weights, Ts, inputs=["gimbal_rate", "motor_speed"], outputs=["controlled_rate"],
                     name="select")
    closed_loop = control.interconnect([plant_d, ctrl_cl, sel], inputs=["rate_ref"],
                                       outputs=["controlled_rate", "motor_speed", "gimbal_rate", "current_ref_applied"],
                                       check_unused=False, name="speed_loop")
    closed_loop = control.ss(closed_loop, outputs=["controlled_rate", "motor_speed", "gimbal_rate", "current_ref"],
                             name="speed_loop")
    stable = bool(np.all(np.abs(closed_loop.poles()) < 1.0))
    gm, pm, sm, _wpc, wgc = loop_margins(open_loop)
    loop = SpeedLoop(open_loop=open_loop, closed_loop=closed_loop, gain_margin_db=gm, phase_margin_deg=pm,
                     crossover_hz=wgc / (2.0 * math.pi), stability_margin=sm, stable=stable, Ts=Ts)
    if not dual:
        return loop
    return _with_outer_loop(loop, plant_d, ctrl_blocks, outer, ctrl_cl, Ts)


def _with_outer_loop(loop: SpeedLoop, plant_d, ctrl_blocks, outer, ctrl_cl, Ts: float) -> SpeedLoop:
    """``loop`` with the dual feedback's outer loop broken at its integrator's output, its margins and the
    closed loop from the two measurements' noise to the gimbal rate; ``ctrl_cl`` is the whole controller
    from (rate_ref, rate_meas, rate_meas_motor) to the applied current reference."""
    # The controller with the outer integrator's output an input: the inner loop the outer one closes.
    inner = control.interconnect(ctrl_blocks, inputs=["outer_corr", "rate_ref", "rate_meas", "rate_meas_motor"],
                                 outputs=["current_ref_delayed", "outer_error"], check_unused=False, name="inner")
    inner = control.ss(inner, outputs=["current_ref_applied", "outer_error"])
    seen = control.interconnect([plant_d, inner], inputs=["outer_corr", "rate_ref"], outputs=["outer_error"],
                                check_unused=False, name="inner_loop")
    # L_o = −C_o·T (the outer junction's sign removed), T from the correction to the outer error.
    outer_open = control.ss(-control.series(seen[0, 0], outer))
    gm, pm, _sm, _wpc, wgc = loop_margins(outer_open)
    plant_n = control.ss(plant_d, outputs=["rate_true", "rate_true_motor", "motor_speed", "gimbal_rate"])
    noisy = [control.summing_junction(inputs=["rate_true", "noise_fb"], output="rate_meas", dt=Ts, name="n_fb"),
             control.summing_junction(inputs=["rate_true_motor", "noise_motor"], output="rate_meas_motor", dt=Ts,
                                      name="n_m")]
    noise = control.interconnect([plant_n, ctrl_cl] + noisy, inputs=["rate_ref", "noise_fb", "noise_motor"],
                                 outputs=["gimbal_rate"], check_unused=False, name="noise_loop")
    return dataclasses.replace(loop, outer_open_loop=outer_open, outer_gain_margin_db=gm, outer_phase_margin_deg=pm,
                               outer_crossover_hz=wgc / (2.0 * math.pi), noise_loop=control.ss(noise[0, 1:3]))


def _frequency_grid(L: control.StateSpace) -> np.ndarray:
    """Frequencies (rad/s) on which the margins of L are searched.

    A log grid from 1 mHz to just below Nyquist, refined around every
    lightly damped pole and zero of L: the harmonic-drive mode has
    zeta ~ 0.002, a half-power width of ~0.06 Hz, which a plain log grid
    would step over.
    """
    w_nyq = math.pi / L.dt
    w = [np.geomspace(2.0 * math.pi * 1e-3, 0.999999 * w_nyq, 1200)]
    roots = np.concatenate([L.poles(), L.zeros()])
    roots = roots[np.abs(roots) > 1e-12]
    s = np.log(roots.astype(complex)) / L.dt
    for s_i in s[s.imag > 0.0]:
        w_n = abs(s_i)
        zeta = max(-s_i.real / w_n, 1e-5)
        if zeta < 0.3 and w_n < w_nyq:
            w.append(w_n * (1.0 + zeta * np.linspace(-30.0, 30.0, 121)))
    w = np.concatenate(w)
    return np.unique(w[(w > 0.0) & (w < w_nyq)])


def siso_response(L: control.StateSpace, z: np.ndarray) -> np.ndarray:
    """``C (zI - A)^-1 B + D`` of a SISO state-space model at points ``z``."""
    A, B, C, D = (np.asarray(m, float) for m in (L.A, L.B, L.C, L.D))
    M = z[:, None, None] * np.eye(A.shape[0]) - A
    x = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (z.size,) + B.shape))
    return (C @ x)[:, 0, 0] + D[0, 0]


def loop_margins(L: control.StateSpace) -> tuple[float, float, float, float, float]:
    """Margins of a discrete SISO loop: (gm_db, pm_deg, sm, w_pc, w_gc).

    The polynomial method of ``stability_margins`` loses the crossings of
    loops whose poles cluster near z = 1 (a 2 kHz loop around a 16 Hz mode),
    so the exact response L(exp(j w Ts)) on :func:`_frequency_grid` is
    handed to it as frequency data. It returns the gain margin closest to
    0 dB and the phase margin of smallest magnitude over all crossings,
    which is the conservative reading when the resonance peak makes |L|
    cross 1 several times.
    """
    w = _frequency_grid(L)
    resp = siso_response(L, np.exp(1j * w * L.dt))
    mag = np.abs(resp)
    phase_deg = np.degrees(np.unwrap(np.angle(resp)))
    gm, pm, sm, wpc, wgc, _wms = control.stability_margins((mag, phase_deg, w))
    gm = float(gm)
    gm_db = math.inf if math.isinf(gm) else (
        -math.inf if gm == 0.0 else 20.0 * math.log10(gm)
    )
    return gm_db, float(pm), float(sm), float(wpc), float(wgc)


def bandwidth_for_margins(
    make_loop: Callable[[float], SpeedLoop],
    gm_min_db: float = 6.0,
    pm_min_deg: float = 45.0,
    f_lo: float = 0.5,
    f_hi: float = 100.0,
    n_grid: int = 30,
    rtol: float = 1e-3,
) -> float | None:
    """Highest design bandwidth whose loop is stable and meets both margins.

    Method: evaluate ``make_loop`` on ``n_grid`` log-spaced bandwidths in
    ``[f_lo, f_hi]``; take the highest grid point that passes
    (:meth:`SpeedLoop.meets`); if a higher grid point exists, bisect (in log
    frequency) between it and the next grid point, which fails, until the
    bracket is narrower than ``rtol`` relative. A passing band narrower
    than one grid step (a factor ``(f_hi/f_lo)**(1/(n_grid-1))``) above
    the found one can be missed.

    Parameters
    ----------
    make_loop : callable
        ``make_loop(bandwidth_hz) -> SpeedLoop``; typically retunes the PI
        with :func:`sgcmg.params.tuning.speed_pi_gains` and calls
        :func:`speed_loop`.
    gm_min_db : float, optional
        Minimum gain margin (dB).
    pm_min_deg : float, optional
        Minimum phase margin (deg).
    f_lo, f_hi : float, optional
        Search range of the design bandwidth (Hz), ``0 < f_lo < f_hi``.
    n_grid : int, optional
        Number of scan points (>= 2).
    rtol : float, optional
        Relative width of the final bracket.

    Returns
    -------
    float or None
        The bandwidth (Hz, the argument of ``make_loop``, not the measured
        crossover); ``f_hi`` if the top of the range passes; None if no grid
        point passes.
    """
    f_lo = require_positive_finite("f_lo", f_lo)
    f_hi = require_positive_finite("f_hi", f_hi)
    if f_hi <= f_lo:
        raise ValueError(f"f_hi must be > f_lo = {f_lo:g} Hz, got {f_hi:g}")
    if int(n_grid) < 2:
        raise ValueError(f"n_grid must be an integer >= 2, got {n_grid!r}")
    rtol = require_positive_finite("rtol", rtol)

    def ok(f: float) -> bool:
        return make_loop(f).meets(gm_min_db, pm_min_deg)

    grid = np.geomspace(f_lo, f_hi, int(n_grid))
    passing = [i for i, f in enumerate(grid) if ok(float(f))]
    if not passing:
        return None
    i = passing[-1]
    if i == len(grid) - 1:
        return float(f_hi)
    lo, hi = float(grid[i]), float(grid[i + 1])
    while hi / lo - 1.0 > rtol:
        mid = math.sqrt(lo * hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo
