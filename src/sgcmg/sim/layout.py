"""Named layouts of the arrays the packer fills and the kernel reads.

Each layout is a ``NamedTuple`` class written out field by field, so the names
are in the source for readers, linters and IDEs, and the lengths derive from
them.  The kernel reads the packed parameters as a ``Packed`` tuple
(``q.k1``), the plant state as a ``State`` tuple (``x.gimbal_rate``), and
indexes the controller state and the saved signals through the instances
``CTRL`` and ``SIG`` whose fields hold their own column numbers
(``c[CTRL.speed_int]``, ``o[SIG.gimbal_rate]``).  Numba folds all of them
into constants.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

__all__ = [
    "Packed", "State", "Controller", "Signals", "CTRL", "SIG", "PARAM", "STATE",
    "PARAM_NAMES", "STATE_NAMES", "CTRL_NAMES", "SIGNAL_NAMES", "NP", "NX", "NC", "NS",
    "NS_POINTS", "STATUS_OK", "STATUS_NONFINITE", "STATUS_BOUND", "pack_named",
]


class Packed(NamedTuple):
    """Packed parameters of one case, P[case, :]; SI, derived once by :mod:`sgcmg.sim.pack`."""

    direct: float            # 0: harmonic drive, 1: direct drive
    inv_ratio: float         # 1/N
    ratio: float             # N (1 for direct drive)
    k1: float                # flexspline stiffness K1, N·m/rad
    k_st: float              # hysteresis coefficient K_st, N·m/rad^α
    alpha: float             # hysteresis exponent α
    inv_j_m: float           # 1/(J_pw + J_hw), direct drive 1/(J_pw + J_gwz), 1/(kg·m²)
    inv_j_l: float           # 1/J_gwz, 1/(kg·m²)
    t_c: float               # mesh Coulomb torque T_c, N·m
    t_s: float               # mesh Stribeck torque T_s, N·m
    inv_w_s: float           # 1/θ̇_s, s/rad
    eps: float               # Stribeck exponent ε
    k_vh: float              # mesh viscous K_vh, N·m·s/rad
    r_s: float               # phase resistance, Ω
    l_d: float               # d inductance, H
    l_q: float               # q inductance, H
    inv_ld: float            # 1/L_d, 1/H
    inv_lq: float            # 1/L_q, 1/H
    psi_f: float             # magnet flux linkage, Wb
    p_n: float               # pole pairs
    k_torque: float          # 3/2 (amplitude-invariant) or 1 (power-invariant)
    tfp_c: float             # motor Coulomb friction, N·m
    tfp_v: float             # motor viscous friction, N·m·s/rad
    cog_amp: float           # cogging amplitude, N·m
    cog_periods: float       # cogging periods per revolution
    ripple_frac: float       # torque ripple fraction of T_e
    ripple_order: float      # ripple harmonic per electrical revolution
    k_c: float               # bearing Coulomb K_c, N·m
    inv_k_c: float           # 1/K_c (0: no Dahl torque), 1/(N·m)
    k_v: float               # bearing viscous K_v, N·m·s/rad
    sigma: float             # Dahl rest stiffness σ, N·m/rad
    lam: float               # Dahl exponent λ
    coulomb_on: float        # 1: the 'sum' reading adds K_c·sign(δ̇) to the Dahl torque
    h: float                 # rotor angular momentum h, N·m·s
    j_g: float               # J_gwz, kg·m²
    js_minus_jt: float       # J_s − J_t, kg·m²
    coupling: float          # fraction of the base-coupling torque the gimbal axis feels (1: the physics)
    locked: float            # 1: the gimbal clamped to the base (bench test), 0: free
    dt: float                # tick (current-loop period), s
    substeps: float          # plant steps per tick
    method: float            # plant integrator: 4 RK4, 2 Heun
    v_lim: float             # largest |u_dq|, V
    i_lim: float             # largest |i_q*|, A
    cur_kp: float            # current PI, V/A
    cur_ki: float            # current PI, V/(A·s)
    spd_kp: float            # speed PI, A·s/rad (motor units)
    spd_ki: float            # speed PI, A/rad
    torque_mode: float       # 1: speed loop open, i_q* = the input (A); 0: speed loop closed
    speed_div: float         # ticks per speed sample
    save_div: float          # ticks per saved sample
    gimbal_feedback: float   # 1: rate from the gimbal encoder, 0: from the motor encoder
    lsb_m: float             # motor encoder count, rad (0: ideal)
    lsb_g: float             # gimbal encoder count, rad (0: ideal)
    lpf_a: float             # rate low-pass coefficient
    nb0: float               # notch biquad b0 (identity when off)
    nb1: float
    nb2: float
    na1: float
    na2: float
    inv_band_bear: float     # 1/bearing speed band, s/rad
    inv_band_motor: float    # 1/motor speed band, s/rad
    inv_band_twist: float    # 1/twist-rate band, s/rad
    i_bound: float           # divergence bound on |i_d|, |i_q|, A
    cmd_row: float           # row of the command table
    base_row: float          # row of the base-motion table (−1: none)
    inj_row: float           # row of the injected-current table (−1: none)
    dob_est_on: float        # 1: run the motor-side disturbance observer
    dob_on: float            # 1: add its estimate to i_q*
    dob_a: float             # observer low-pass coefficient a_q = 1 − exp(−2π f_q T_s)
    dob_kt: float            # K_t of the observer's torque model, N·m/A
    dob_j_ts: float          # J_n / T_s, kg·m²/s
    dob_gain: float          # β / K_t, A/(N·m)
    ns_on: float             # 1: notch centre scheduled on the estimated load torque
    ns_zz: float             # notch zero damping ratio
    ns_zp: float             # notch pole damping ratio
    ns_load_a: float         # low-pass coefficient of the load-torque estimate
    ns_t0: float             # |T_cfs| breakpoints of the schedule, N·m
    ns_t1: float
    ns_t2: float
    ns_t3: float
    ns_t4: float
    ns_t5: float
    ns_t6: float
    ns_t7: float
    ns_f0: float             # notch centre at each breakpoint, Hz
    ns_f1: float
    ns_f2: float
    ns_f3: float
    ns_f4: float
    ns_f5: float
    ns_f6: float
    ns_f7: float
    ff_fric: float           # friction feedforward fraction (0: off)
    ff_cog: float            # cogging feedforward fraction (0: off)
    inv_k_t: float           # 1/K_t, A/(N·m)
    ff_cog_lead: float       # anti-cogging lead τ, s
    ff_twist: float          # twist (lost-motion) feedforward fraction (0: off)
    inv_ts: float            # speed-loop rate 1/T_s, Hz
    cog_mu: float            # LMS step of the cogging coefficients, 1/(τ_a·f_s) (0: fixed table)
    cog_obs_lag: float       # delay of the observer estimate behind the encoder angle, s
    cog_hp_a: float          # low-pass coefficient of the slow part removed from the estimate
    ff_lead: float           # lead of the twist model on the command, s
    twist_hyst: float        # 1: the twist feedforward solves the hysteretic flexspline law
    twist_step_max: float    # largest change of the expected twist per speed sample, rad (0: none)
    dual: float              # 1: an outer gimbal-rate loop (gimbal encoder) around the motor-encoder PI
    outer_ki: float          # integral gain ω_o of the outer gimbal-rate loop, 1/s (0 without it)
    compliance: float        # flexspline law: 0 the seed's (k1, k_st, alpha), 1 three-slope, 2 Dahl (k1, z)
    k2: float                # three-slope stiffness K2 (T1…T2), N·m/rad
    k3: float                # three-slope stiffness K3 (beyond T2), N·m/rad
    t1: float                # three-slope breakpoint torque T1, N·m
    t2: float                # three-slope breakpoint torque T2, N·m
    h_loss: float            # three-slope hysteresis loss H_L, rad
    inv_t_h: float           # 1/T_h of the flexspline's Dahl hysteresis (0: none), 1/(N·m)
    sigma_h: float           # initial stiffness σ of the flexspline's Dahl hysteresis, N·m/rad
    i_q_sensor_offset: float  # offset of the q-current sensor the current loop reads, A (0: ideal)
    i_q_sensor_gain: float   # gain of the q-current sensor the current loop reads (1: ideal)
    i_q_sensor_noise: float  # 1-sigma white noise of that sensor, a sample per current-loop tick, A (0: none)
    noise_key: float         # key of the sensor's noise stream (sensors.noise_seed, a whole number)


class State(NamedTuple):
    """Plant state X[case, :]."""

    i_d: float               # A
    i_q: float               # A
    motor_angle: float       # θ_m, rad
    motor_speed: float       # ω_m, rad/s
    gimbal_angle: float      # δ, rad
    gimbal_rate: float       # δ̇, rad/s
    dahl_torque: float       # T_dah, N·m
    hysteresis_torque: float  # z of the flexspline's Dahl law, N·m (0 under the other laws)


class Controller(NamedTuple):
    """Controller and bookkeeping state C[case, :] (all floats)."""

    tick: float              # ticks done (global clock)
    speed_int: float         # speed PI integrator, A
    int_d: float             # current PI integrators, V
    int_q: float
    u_d: float               # voltages applied over the current tick, V
    u_q: float
    iq_ref: float            # current reference, A
    enc_prev: float          # previous quantised feedback angle, rad
    rate_est: float          # filtered rate estimate, rad/s (motor units)
    notch_s1: float          # notch states
    notch_s2: float
    t_gw: float              # base-coupling torque held over the speed period, N·m
    w_z: float               # base rate about the gimbal axis, rad/s
    cmd: float               # input held over the speed period: rate command rad/s, or i_q* A in torque mode
    volt_sat_ticks: float    # counters
    cur_sat_samples: float
    int_clamp_samples: float
    stick_events: float
    stick_samples: float
    stuck: float
    dob_angle_prev: float    # previous quantised motor angle seen by the observer, rad
    dob_raw_prev: float      # previous raw motor rate, rad/s
    dob_est: float           # disturbance estimate d̂ (motor side), N·m
    iq_prev: float           # current reference of the sample before the last, A
    load_est: float          # low-passed flexspline-torque estimate, N·m (output side)
    notch_f0: float          # notch centre in use, Hz (0 when not scheduled)
    iff: float               # feedforward part of iq_ref, A
    iff_prev: float          # feedforward part of iq_prev, A
    dahl_cmd: float          # bearing Dahl torque expected at the commanded rate, N·m
    ff_started: float        # 1 once the twist feedforward has seen a command
    twist_ff_prev: float     # expected twist of the previous speed sample, rad
    cog_a_s: float           # cogging feedforward coefficients of sin and cos n·θ, N·m
    cog_a_c: float
    dob_slow: float          # slow part of the observer estimate, N·m
    cog_ref_theta: float     # carried cogging reference (sim.plant.cogging_reference)
    cog_ref_sin: float
    cog_ref_cos: float
    twist_model: float       # twist of the hysteretic feedforward model, before the ff_twist fraction, rad
    cmd_last: float          # command of the previous speed sample, rad/s (the feedforward lead)
    dahl_lead: float         # bearing Dahl torque at the led command (the twist model's), N·m
    twist_w_prev: float      # twist part of the speed reference of the previous sample, rad/s (motor)
    twist_w_seen: float      # that part as the rate estimate shows it (one sample late, low-passed), rad/s
    twist_i_ff: float        # motor-inertia current of the twist ramp, A
    outer_int: float         # outer-loop integrator I_o: correction of the gimbal-rate reference, rad/s (gimbal)
    outer_angle_prev: float  # previous quantised gimbal angle seen by the outer loop, rad


class Signals(NamedTuple):
    """Saved signals out[case, sample, :], SI; the time-series columns of the file format first."""

    t: float
    gimbal_rate_cmd: float
    gimbal_rate: float
    gimbal_angle: float
    motor_speed: float
    motor_angle: float
    i_d: float
    i_q: float
    u_d: float
    u_q: float
    torque_em: float
    flexspline_torque: float
    twist: float
    bearing_friction: float
    mesh_friction: float
    dahl_torque: float
    output_torque: float
    iq_ref: float
    rate_estimate: float
    motor_friction: float
    base_torque: float
    disturbance_estimate: float
    load_torque_estimate: float
    notch_frequency: float
    cogging_estimate: float
    hysteresis_torque: float


PARAM_NAMES: tuple[str, ...] = Packed._fields
STATE_NAMES: tuple[str, ...] = State._fields
CTRL_NAMES: tuple[str, ...] = Controller._fields
SIGNAL_NAMES: tuple[str, ...] = Signals._fields
NP, NX, NC, NS = len(PARAM_NAMES), len(STATE_NAMES), len(CTRL_NAMES), len(SIGNAL_NAMES)

#: Column numbers by name: ``c[CTRL.speed_int]``, ``o[SIG.gimbal_rate]``, ``P[i, PARAM.k1]``, ``X[i, STATE.i_q]``.
CTRL = Controller(*range(NC))
SIG = Signals(*range(NS))
PARAM = Packed(*range(NP))
STATE = State(*range(NX))

#: Breakpoints of the notch schedule (ns_t*, ns_f*).
NS_POINTS = 8

#: Status codes of a case, status[case, 0]; status[case, 1] holds the tick of the stop, status[case, 2] the tick of
#: the state the kernel returns (for a non-finite stop the last finite state, earlier than the stop).
STATUS_OK, STATUS_NONFINITE, STATUS_BOUND = 0, 1, 2
#: Entries of a case's status row.
NSTATUS = 3


def pack_named(layout: type, values: Mapping[str, float], packer: str) -> np.ndarray:
    """The row float[len(layout._fields)] of the named layout ``layout`` (a ``NamedTuple`` class) from
    ``values`` by name; every layout (the servo's and the array's) is packed through here.

    Raises
    ------
    KeyError
        For a field of the layout that ``values`` lacks or a name that is not a field, naming both sides
        (``packer``, the function that builds ``values``, and the layout).
    """
    missing = [n for n in layout._fields if n not in values]
    extra = [n for n in values if n not in layout._fields]
    if missing or extra:
        raise KeyError(f"{packer} and {layout.__module__}.{layout.__qualname__} disagree: missing {missing}, "
                       f"not in the layout {extra}")
    return np.array(layout(**values), dtype=float)
