"""Tests of the linear plant, speed-loop margins and PI tunings.

References: docs/parameters.md §V3 (two-inertia resonance and damping), V7
(current PI), V8 (speed PI), and closed-form margins of a sampled rigid
inertia (derived in the tests).
"""

import math

import control
import numpy as np
import pytest
from scipy import integrate

from sgcmg.analysis.linear import (
    bandwidth_for_margins,
    margin_to_json,
    modal_damping,
    rigid_plant,
    speed_loop,
    two_inertia_plant,
)
from sgcmg.control.filters import lowpass_coefficient, notch_coefficients
from sgcmg.models.two_inertia import frequencies as resonance_frequencies
from sgcmg.params.tuning import current_pi_gains, speed_pi_gains

# Seed / docs/parameters.md values (SI).
J_PW, J_HW, N, K1, J_L = 5e-5, 1e-4, 120.0, 6340.0, 0.9
J_M = J_PW + J_HW
K_VH, K_V = 2e-4, 0.05
K_T = 0.30
J_TOT = J_M + J_L / N**2  # 2.125e-4 kg m^2 at the motor (V3/V8)
FS, F_CI, F_LP = 2000.0, 1000.0, 200.0


def seed_plant():
    return two_inertia_plant(J_M, J_L, K1, N, c_m=K_VH, c_L=K_V)


# ---------------------------------------------------------------- plant


def test_v3_resonance_frequencies():
    f_a, f_r = resonance_frequencies(J_M, J_L, K1, N)
    assert f_a == pytest.approx(13.36, abs=0.005)
    assert f_r == pytest.approx(15.90, abs=0.005)


@pytest.mark.parametrize(
    "j_pw, f_r", [(0.0, 17.03), (2e-5, 16.47), (1e-4, 15.30), (5e-4, 14.04)]
)
def test_v3_resonance_table(j_pw, f_r):
    assert resonance_frequencies(j_pw + J_HW, J_L, K1, N)[1] == pytest.approx(f_r, abs=0.005)


def test_plant_poles_and_zeros_sit_at_v3_frequencies():
    # Undamped: motor_speed/torque = (J_L s^2 + K) / (s [J_m' J_L s^2 + K (J_m' + J_L)]) / N^2.
    P = two_inertia_plant(J_M, J_L, K1, N)
    g = control.tf(P[0, 0])
    f_a, f_r = resonance_frequencies(J_M, J_L, K1, N)
    poles = np.sort(np.abs(g.poles()))
    zeros = np.sort(np.abs(g.zeros()))
    assert poles[0] == pytest.approx(0.0, abs=1e-6)  # rigid-body integrator
    np.testing.assert_allclose(poles[1:], 2 * math.pi * f_r, rtol=1e-9)
    np.testing.assert_allclose(zeros, 2 * math.pi * f_a, rtol=1e-9)
    assert np.all(np.abs(g.zeros().real) < 1e-9)
    # High-frequency gain: only the motor inertia moves, w_m/T_e -> 1/(J_m s).
    w = 2 * math.pi * 500.0
    assert abs(g(1j * w)) * J_M * w == pytest.approx(1.0, rel=1e-2)


def test_plant_signals_are_named():
    P = seed_plant()
    assert P.input_labels == ["torque_em"]
    assert P.output_labels == ["motor_speed", "gimbal_rate"]
    assert P.state_labels == ["twist", "motor_speed", "gimbal_rate"]


def test_plant_steady_state_torque_balance():
    # Constant T_e: w_m = N d', T_e = c_m w_m + c_L d'/N, twist = c_L d'/K.
    P = two_inertia_plant(J_M, J_L, K1, N, c_m=K_VH, c_L=K_V, c_tw=3.0)
    T_e = 0.05
    x_ss = -np.linalg.solve(P.A, P.B[:, 0] * T_e)
    w_m = T_e / (K_VH + K_V / N**2)
    np.testing.assert_allclose(x_ss, [K_V * (w_m / N) / K1, w_m, w_m / N], rtol=1e-10)


def test_plant_low_frequency_is_the_rigid_inertia():
    # Below the mode the gear is rigid: w_m/T_e = 1/(J_tot s) with J_tot from V3.
    P = two_inertia_plant(J_M, J_L, K1, N)
    w = 2 * math.pi * 0.1
    g = P(1j * w)
    assert g[0, 0] * 1j * w * J_TOT == pytest.approx(1.0, rel=1e-3)
    assert g[1, 0] * N * 1j * w * J_TOT == pytest.approx(1.0, rel=1e-3)


def test_rigid_plant_outputs_equal():
    P = rigid_plant(0.91, c=0.05)
    g = P(1j * 2.0)
    assert g[0, 0] == g[1, 0] == pytest.approx(1 / (0.91 * 2j + 0.05))


def test_v3_modal_damping():
    # docs/parameters.md §V3 quotes 0.0020 (K_vh = 2e-4) and 0.0049 (5e-4); those
    # numbers come out of the model with the bearing viscous term off.
    assert modal_damping(J_M, J_L, K1, N, c_m=2e-4) == pytest.approx(0.0020, abs=5e-5)
    assert modal_damping(J_M, J_L, K1, N, c_m=5e-4) == pytest.approx(0.0049, abs=5e-5)


def test_modal_damping_with_bearing_matches_perturbation_formula():
    # Light damping, mode shape (motor 1, load -J_m'/J_L) in load coordinates:
    # zeta = (c_m' + c_L r^2) / (2 w_r J_m' (1 + r)),  J_m' = J_m N^2, r = J_m'/J_L.
    jm_ = J_M * N**2
    r = jm_ / J_L
    w_r = 2 * math.pi * resonance_frequencies(J_M, J_L, K1, N)[1]
    zeta = (K_VH * N**2 + K_V * r**2) / (2 * w_r * jm_ * (1 + r))
    assert zeta == pytest.approx(0.00216, abs=1e-5)
    assert modal_damping(J_M, J_L, K1, N, c_m=K_VH, c_L=K_V) == pytest.approx(zeta, rel=5e-3)


def test_plant_rejects_bad_arguments():
    with pytest.raises(ValueError, match="K"):
        two_inertia_plant(J_M, J_L, -1.0, N)
    with pytest.raises(ValueError, match="c_L"):
        two_inertia_plant(J_M, J_L, K1, N, c_L=-0.1)


# ---------------------------------------------------------------- tunings


def test_v8_speed_pi_gains():
    kp, ki = speed_pi_gains(J_TOT, K_T, 5.0)
    assert kp == pytest.approx(0.0223, abs=5e-5)
    assert ki == pytest.approx(0.175, abs=5e-4)
    kp, ki = speed_pi_gains(0.91, 2.4, 20.0)  # direct drive row
    assert kp == pytest.approx(47.6, abs=0.05)
    assert ki == pytest.approx(1497, abs=1)


def test_v7_current_pi_gains():
    kp, ki = current_pi_gains(2e-3, 1.0, 1000.0)
    assert kp == pytest.approx(12.57, abs=0.005)
    assert ki == pytest.approx(6283, abs=0.5)
    kp, ki = current_pi_gains(4e-3, 0.6, 1000.0)
    assert (kp, ki) == (pytest.approx(25.1, abs=0.05), pytest.approx(3770, abs=0.5))


# ---------------------------------------------------------------- speed loop


def _rigid_p_loop(kp, delay=0, feedback="motor"):
    # Current loop fast enough (1 MHz) to be ideal: the only dynamics left
    # are ZOH, the backward difference and the delay.
    return speed_loop(
        rigid_plant(J_TOT), K_T, kp, 0.0, FS, 1e6, None,
        feedback=feedback, N=N, compute_delay_samples=delay,
    )


@pytest.mark.parametrize("delay", [0, 1])
def test_sampled_rigid_p_loop_has_closed_form_margins(delay):
    # With u held over a period, theta[k+1]-theta[k] = Ts w[k] + b Ts^2 u[k]/2
    # (b = K_t/J), so the measured rate is m = b Ts (z+1) / (2 z (z-1)) u and
    # L(e^{jt}) = (kp b Ts/2) cot(t/2) e^{-j(pi/2 + (1+d) t)}, d = delay.
    # Phase -180 at t = pi/(2(1+d)); |L| = 1 at cot(t/2) = 2/(kp b Ts).
    b = K_T / J_TOT
    kp = 0.25 / (b / FS)  # kp b Ts/2 = 1/8
    loop = _rigid_p_loop(kp, delay)
    g = kp * b / FS / 2
    t_pc = math.pi / (2 * (1 + delay))
    gm_db = -20 * math.log10(g / math.tan(t_pc / 2))
    t_gc = 2 * math.atan(g)
    pm = 90.0 - math.degrees((1 + delay) * t_gc)
    assert loop.gain_margin_db == pytest.approx(gm_db, abs=0.01)
    assert loop.phase_margin_deg == pytest.approx(pm, abs=0.05)
    assert loop.crossover_hz == pytest.approx(t_gc * FS / (2 * math.pi), rel=1e-3)
    assert loop.stable


def test_gimbal_feedback_scales_loop_gain_by_ratio():
    # Rigid plant: N d' = N w_m, so the loop gain is N times larger.
    b = K_T / J_TOT
    kp = 0.25 / (b / FS) / N
    motor = _rigid_p_loop(kp * N)
    gimbal = _rigid_p_loop(kp, feedback="gimbal")
    assert gimbal.gain_margin_db == pytest.approx(motor.gain_margin_db, abs=1e-6)
    assert gimbal.phase_margin_deg == pytest.approx(motor.phase_margin_deg, abs=1e-6)


def test_rigid_pi_loop_crossover_near_design_bandwidth():
    # Continuous PI design (V8): L = (w_c/s)(1 + w_c/(4 s)) crosses at
    # x = w/w_c with x^4 = x^2 + 1/16, x = 1.029, PM = 90 - atan(1/(4x)) = 76.4 deg;
    # sampling, the low-pass and the current lag take a few degrees at 5 Hz.
    kp, ki = speed_pi_gains(J_TOT, K_T, 5.0)
    loop = speed_loop(rigid_plant(J_TOT), K_T, kp, ki, FS, F_CI, F_LP)
    x = math.sqrt((1 + math.sqrt(1.25)) / 2)
    f_c = 5.0 * x
    assert loop.crossover_hz == pytest.approx(f_c, rel=0.02)
    lag = math.degrees(2 * math.pi * f_c / FS) + math.degrees(
        math.atan(f_c / F_LP) + math.atan(f_c / F_CI)
    )
    pm_cont = 90 - math.degrees(math.atan(1 / (4 * x)))
    assert loop.phase_margin_deg == pytest.approx(pm_cont - lag, abs=1.0)
    assert loop.stable and loop.meets(6, 45)


def test_closed_loop_dc_gain_and_outputs():
    # The PI integrator forces the fed-back rate (motor units) to the reference.
    kp, ki = speed_pi_gains(J_TOT, K_T, 5.0)
    loop = speed_loop(seed_plant(), K_T, kp, ki, FS, F_CI, F_LP, N=N)
    assert loop.closed_loop.output_labels == [
        "controlled_rate", "motor_speed", "gimbal_rate", "current_ref"]
    dc = control.dcgain(loop.closed_loop)
    assert dc[0] == pytest.approx(1.0, rel=1e-9)
    assert dc[2] == pytest.approx(1.0 / N, rel=1e-9)
    # Steady current = viscous torque / K_t at 1 rad/s of motor speed.
    assert dc[3] == pytest.approx((K_VH + K_V / N**2) / K_T, rel=1e-6)
    # Gimbal feedback: N d' is driven to the reference, so d' = w_ref / N.
    loop = speed_loop(rigid_plant(J_L, c=K_V), K_T, kp * N, ki * N, FS, F_CI, F_LP,
                      feedback="gimbal", N=N)
    assert loop.stable
    dc = control.dcgain(loop.closed_loop)
    assert dc[0] == pytest.approx(1.0, rel=1e-9)
    assert dc[2] == pytest.approx(1.0 / N, rel=1e-9)


def _simulate_speed_loop(kp, ki, n_steps, delay=0):
    """Time-domain reference, independent of the kernel and of the linear model: the sampled speed loop
    (encoder difference, first-order low-pass, PI, an optional sample of delay) written out step by step,
    the plant integrated by an ODE solver between samples."""
    ts = 1 / FS
    w_ci = 2 * math.pi * F_CI
    P = seed_plant()
    A, B = np.asarray(P.A), np.asarray(P.B)[:, 0]
    a = lowpass_coefficient(F_LP, FS)

    def rhs(t, z, u):
        i_q, x, _theta = z[0], z[1:4], z[4]
        return np.concatenate([[w_ci * (u - i_q)], A @ x + B * K_T * i_q, [x[1]]])

    z = np.zeros(5)
    theta_prev, y_f, integ = 0.0, 0.0, 0.0
    queue = [0.0] * delay
    rate = []
    for _ in range(n_steps):
        rate.append(z[2])
        m = (z[4] - theta_prev) / ts
        theta_prev = z[4]
        y_f += a * (m - y_f)
        e = 1.0 - y_f
        u = kp * e + integ
        integ += ki * ts * e
        queue.append(u)
        u_applied = queue.pop(0)
        sol = integrate.solve_ivp(rhs, (0, ts), z, args=(u_applied,), method="DOP853",
                                  rtol=1e-11, atol=1e-13)
        z = sol.y[:, -1]
    return np.array(rate)


@pytest.mark.parametrize("delay", [0, 1])
def test_discrete_loop_matches_time_domain_simulation(delay):
    # The ZOH + mean-rate model must reproduce a sample-by-sample simulation
    # of the controller around the continuous plant, including the 16 Hz ring.
    kp, ki = speed_pi_gains(J_TOT, K_T, 10.0)
    n = 400
    loop = speed_loop(seed_plant(), K_T, kp, ki, FS, F_CI, F_LP, compute_delay_samples=delay)
    resp = control.forced_response(loop.closed_loop, T=np.arange(n) / FS, U=np.ones(n))
    model = resp.outputs[0]
    sim = _simulate_speed_loop(kp, ki, n, delay)
    np.testing.assert_allclose(model, sim, atol=1e-7 * np.abs(sim).max())
    assert np.abs(sim).max() > 0.5  # the step really went through


def test_seed_margins_against_dense_frequency_scan():
    # Independent of the margin routine: evaluate L(z) with python-control on
    # a dense grid and find |L| = 1 and the -180 deg crossing by bracketing.
    kp, ki = speed_pi_gains(J_TOT, K_T, 5.0)
    loop = speed_loop(seed_plant(), K_T, kp, ki, FS, F_CI, F_LP, N=N)
    w = np.geomspace(0.5, 0.999 * math.pi * FS, 40001)
    L = loop.open_loop(np.exp(1j * w / FS))
    mag = np.abs(L)
    i_gc = np.where(np.diff(np.sign(mag - 1)) != 0)[0]
    pms = (np.angle(L[i_gc], deg=True) % 360) - 180
    j = np.argmin(np.abs(pms))
    assert loop.phase_margin_deg == pytest.approx(pms[j], abs=0.05)
    assert loop.crossover_hz == pytest.approx(w[i_gc[j]] / (2 * math.pi), abs=0.01)
    i_pc = np.where((np.diff(np.sign(L.imag)) != 0) & (L.real[:-1] < 0))[0]
    gms = -20 * np.log10(mag[i_pc])
    assert loop.gain_margin_db == pytest.approx(gms[np.argmin(np.abs(gms))], abs=0.02)
    # Motor feedback is collocated: the 16 Hz mode is phase-stabilised and
    # the 5 Hz design keeps wide margins.
    assert loop.stable and loop.gain_margin_db > 30 and loop.phase_margin_deg > 70


def test_gimbal_feedback_is_unstable_without_notch():
    # Non-collocated: the 250x (48 dB) resonance peak lifts |L| above 1 with
    # the phase through -180 deg even for a 2 Hz design.
    kp, ki = speed_pi_gains(J_TOT, K_T, 2.0)
    loop = speed_loop(seed_plant(), K_T, kp, ki, FS, F_CI, F_LP, feedback="gimbal", N=N)
    assert not loop.stable
    assert not loop.meets()


def test_margins_json_maps_inf_to_none():
    assert margin_to_json(math.inf) is None
    assert margin_to_json(float("nan")) is None
    assert margin_to_json(3.5) == 3.5
    loop = _rigid_p_loop(0.1 / (K_T / J_TOT / FS))
    d = loop.margins_json()
    assert set(d) >= {"gain_margin_db", "phase_margin_deg", "crossover_hz"}
    assert all(v is None or math.isfinite(v) for k, v in d.items() if k != "stable")


def test_speed_loop_rejects_bad_arguments():
    P = seed_plant()
    with pytest.raises(ValueError, match="feedback"):
        speed_loop(P, K_T, 0.02, 0.1, FS, F_CI, F_LP, feedback="load")
    with pytest.raises(ValueError, match="compute_delay_samples"):
        speed_loop(P, K_T, 0.02, 0.1, FS, F_CI, F_LP, compute_delay_samples=-1)
    with pytest.raises(ValueError, match="speed_rate_hz"):
        speed_loop(P, K_T, 0.02, 0.1, 0.0, F_CI, F_LP)


# ---------------------------------------------------------------- bandwidth search


def test_bandwidth_for_margins_finds_closed_form_limit():
    # P-only rigid loop with kp = J w_bw / K_t: kp b Ts/2 = pi f_bw Ts, so
    # PM = 90 - 2 atan(pi f Ts) >= 45 deg gives f <= tan(22.5 deg)/(pi Ts), and
    # GM = -20 log10(pi f Ts) >= 6 dB allows more; PM sets the limit.
    def make(f):
        return _rigid_p_loop(J_TOT * 2 * math.pi * f / K_T)

    bw = bandwidth_for_margins(make, 6.0, 45.0, f_lo=10.0, f_hi=900.0, n_grid=12, rtol=1e-5)
    # rel 1e-3: the 1 MHz current lag still costs 0.015 deg at 264 Hz (0.04 %).
    assert bw == pytest.approx(math.tan(math.radians(22.5)) * FS / math.pi, rel=1e-3)
    assert make(bw).phase_margin_deg == pytest.approx(45.0, abs=0.01)
    assert bandwidth_for_margins(make, 6.0, 89.9, f_lo=10.0, f_hi=900.0, n_grid=5) is None


def test_bandwidth_for_margins_on_seed_drive():
    notch = notch_coefficients(resonance_frequencies(J_M, J_L, K1, N)[1], 25.0, 0.3, FS)

    def make(bw):
        kp, ki = speed_pi_gains(J_TOT, K_T, bw)
        return speed_loop(seed_plant(), K_T, kp, ki, FS, F_CI, F_LP, N=N, notch=notch)

    bw = bandwidth_for_margins(make, 6.0, 45.0, f_lo=2.0, f_hi=60.0, n_grid=8, rtol=1e-3)
    assert bw is not None and 2.0 < bw < 60.0
    assert make(bw).meets(6.0, 45.0)
    assert not make(bw * 1.01).meets(6.0, 45.0)
