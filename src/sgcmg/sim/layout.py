"""Column layouts of the packed arrays shared by the packer and the kernel.

Each layout is defined once here as a tuple of names; the integer constants
the kernel indexes with are generated from it, so a name and its column can
never disagree.  Numba reads module-level integers as compile-time constants.
"""

#: Packed parameters P[case, :], SI.
PARAM_NAMES = (
    "direct",            # 0: harmonic drive, 1: direct drive
    "inv_ratio",         # 1/N
    "ratio",             # N (1 for direct drive)
    "k1", "k_st", "alpha",
    "inv_j_m",           # 1/(J_pw + J_hw)  (direct: 1/(J_pw + J_gwz))
    "inv_j_l",           # 1/J_gwz
    "t_c", "t_s", "inv_w_s", "eps", "k_vh",
    "r_s", "l_d", "l_q", "inv_ld", "inv_lq", "psi_f", "p_n", "k_torque",
    "tfp_c", "tfp_v",
    "cog_amp", "cog_periods", "ripple_frac", "ripple_order",
    "k_c", "inv_k_c", "k_v", "sigma", "lam", "coulomb_on",
    "h", "j_g", "js_minus_jt",
    "dt", "substeps", "rk_order",
    "v_lim", "i_lim",
    "cur_kp", "cur_ki", "spd_kp", "spd_ki",
    "speed_div", "save_div",
    "gimbal_feedback", "lsb_m", "lsb_g", "lpf_a",
    "nb0", "nb1", "nb2", "na1", "na2",
    "inv_band_bear", "inv_band_motor", "inv_band_twist",
    "i_bound",
    "cmd_row", "base_row",
    # Resonance compensation (sgcmg.control.compensation); all zero = off.
    "dob_est_on",        # 1: run the motor-side disturbance observer
    "dob_on",            # 1: add its estimate to i_q* (friction/cogging/ripple compensation)
    "dob_a",             # observer low-pass coefficient a_q = 1 − exp(−2π f_q T_s)
    "dob_kt",            # K_t of the observer's torque model, N·m/A
    "dob_j_ts",          # J_n / T_s, nominal inertia over the speed period, kg·m²/s
    "dob_gain",          # β / K_t, A/(N·m)
    "ns_on",             # 1: notch centre scheduled on the estimated load torque
    "ns_zz", "ns_zp",    # notch zero and pole damping ratios
    "ns_load_a",         # low-pass coefficient of the load-torque estimate
    "ns_t0", "ns_t1", "ns_t2", "ns_t3", "ns_t4", "ns_t5", "ns_t6", "ns_t7",  # |T_cfs| breakpoints, N·m
    "ns_f0", "ns_f1", "ns_f2", "ns_f3", "ns_f4", "ns_f5", "ns_f6", "ns_f7",  # notch centre there, Hz
    "inj_row",           # row of the injected current-reference table (−1: none)
    "ff_fric",           # friction feedforward fraction (0: off)
    "ff_cog",            # cogging feedforward fraction (0: off)
    "inv_k_t",           # 1/K_t, A/(N·m)
    "ff_cog_lead",       # anti-cogging lead τ, s
    "ff_twist",          # twist (lost-motion) feedforward fraction (0: off)
    "inv_ts",            # 1/T_s, speed-loop rate, Hz
    "cog_mu",            # LMS step of the cogging coefficients, 1/(τ_a·f_s) (0: fixed table)
    "cog_obs_lag",       # delay of the observer estimate behind the encoder angle, s
    "cog_hp_a",          # low-pass coefficient of the slow part removed from the estimate
    "ff_lead",           # lead of the twist model on the command, s
    "twist_hyst",        # 1: the twist feedforward solves the hysteretic flexspline law
    "twist_step_max",    # largest change of the expected twist per speed sample, rad (0: none)
)

#: Breakpoints of the notch schedule (ns_t*, ns_f*).
NS_POINTS = 8

#: Plant state X[case, :].
STATE_NAMES = ("i_d", "i_q", "motor_angle", "motor_speed", "gimbal_angle", "gimbal_rate", "dahl_torque")

#: Controller and bookkeeping state C[case, :].
CTRL_NAMES = (
    "tick",              # ticks done (global clock)
    "speed_int",         # speed PI integrator, A
    "int_d", "int_q",    # current PI integrators, V
    "u_d", "u_q",        # voltages applied over the current tick, V
    "iq_ref",            # current reference, A
    "enc_prev",          # previous quantised feedback angle, rad
    "rate_est",          # filtered rate estimate, rad/s (motor units)
    "notch_s1", "notch_s2",
    "t_gw",              # base-coupling torque held over the speed period, N·m
    "w_z",               # base rate about the gimbal axis, rad/s
    "cmd",               # gimbal-rate command held over the speed period, rad/s
    "volt_sat_ticks", "cur_sat_samples", "int_clamp_samples",
    "stick_events", "stick_samples", "stuck",
    "dob_angle_prev",    # previous quantised motor angle seen by the observer, rad
    "dob_raw_prev",      # previous raw motor rate, rad/s
    "dob_est",           # disturbance estimate d̂ (motor side), N·m
    "iq_prev",           # current reference of the sample before the last, A
    "load_est",          # low-passed flexspline-torque estimate, N·m (output side)
    "notch_f0",          # notch centre in use, Hz (0 when not scheduled)
    "iff",               # feedforward part of iq_ref, A
    "iff_prev",          # feedforward part of iq_prev, A
    "dahl_cmd",          # bearing Dahl torque expected at the commanded rate (feedforward model), N·m
    "ff_started",        # 1 once the twist feedforward has seen a command
    "twist_ff_prev",     # expected twist of the previous speed sample, rad
    "cog_a_s", "cog_a_c",  # cogging feedforward coefficients of sin and cos n·θ, N·m
    "dob_slow",          # slow part of the observer estimate, N·m
    "cog_ref_theta", "cog_ref_sin", "cog_ref_cos",  # carried cogging reference (sim.kernel.run_case)
    "twist_model",       # twist of the hysteretic feedforward model, before the ff_twist fraction, rad
    "cmd_last",          # command of the previous speed sample, rad/s (the feedforward lead)
    "dahl_lead",         # bearing Dahl torque at the led command (the twist model's), N·m
    "twist_w_prev",      # twist part of the speed reference of the previous sample, rad/s (motor)
    "twist_w_seen",      # that part as the rate estimate shows it (one sample late, low-passed), rad/s
    "twist_i_ff",        # motor-inertia current of the twist ramp, A
)

#: Saved signals out[case, sample, :], SI; the spec's columns first.
SIGNAL_NAMES = (
    "t", "gimbal_rate_cmd", "gimbal_rate", "gimbal_angle", "motor_speed", "motor_angle",
    "i_d", "i_q", "u_d", "u_q", "torque_em", "flexspline_torque", "twist",
    "bearing_friction", "mesh_friction", "dahl_torque", "output_torque",
    "iq_ref", "rate_estimate", "motor_friction", "base_torque",
    "disturbance_estimate", "load_torque_estimate", "notch_frequency", "cogging_estimate",
)

#: Status codes of a case, status[case, 0]; status[case, 1] holds the tick.
STATUS_OK, STATUS_NONFINITE, STATUS_BOUND = 0, 1, 2

for _i, _n in enumerate(PARAM_NAMES):
    globals()["P_" + _n.upper()] = _i
for _i, _n in enumerate(STATE_NAMES):
    globals()["X_" + _n.upper()] = _i
for _i, _n in enumerate(CTRL_NAMES):
    globals()["C_" + _n.upper()] = _i
for _i, _n in enumerate(SIGNAL_NAMES):
    globals()["S_" + _n.upper()] = _i
del _i, _n

NP, NX, NC, NS = len(PARAM_NAMES), len(STATE_NAMES), len(CTRL_NAMES), len(SIGNAL_NAMES)
