"""Named layouts of the arrays the array kernel reads and writes (see :mod:`sgcmg.sim.layout` for the idea).

Per unit: :class:`UnitGeometry` (``G[i, :]``: axes, momenta, inertias); for the
whole run: :class:`BodyParams` (``B``: the body, the controller's gains, the
steering, the schedule) and :class:`ArrayState` (``S``: the body's state, the
flight software's held outputs and counters).  The saved columns are
:data:`BODY_COLUMNS`, then :data:`UNIT_COLUMNS` for each unit, then
:data:`ARRAY_COLUMNS`, then :data:`SERVO_COLUMNS` for each unit; the first ones are the time-series columns of an array
run's ``timeseries.csv``.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["UnitGeometry", "BodyParams", "ArrayState", "GEO", "BODY", "AST", "NG", "NB", "NA",
           "BodyColumns", "UnitColumns", "ArrayColumns", "ServoColumns", "BCOL", "UCOL", "ACOL", "SCOL",
           "BODY_COLUMNS", "UNIT_COLUMNS", "ARRAY_COLUMNS", "SERVO_COLUMNS", "N_BODY_COLS", "N_UNIT_COLS",
           "N_ARRAY_COLS", "N_SERVO_COLS",
           "column_names", "REF_COLUMNS", "STATUS_BODY"]


class UnitGeometry(NamedTuple):
    """One unit, G[i, :]: the axes of {g0} in {b} (the dynamics' and the flight software's), momenta, inertias."""

    s0_x: float             # spin axis at δ = 0, the dynamics' (with misalignment)
    s0_y: float
    s0_z: float
    t0_x: float             # t0 = g × s0
    t0_y: float
    t0_z: float
    g_x: float              # gimbal axis
    g_y: float
    g_z: float
    ns0_x: float            # the same axes as the flight software knows them (nominal)
    ns0_y: float
    ns0_z: float
    nt0_x: float
    nt0_y: float
    nt0_z: float
    ng_x: float
    ng_y: float
    ng_z: float
    h: float                # rotor spin momentum h = I_w,x·Ω, N·m·s
    h_nom: float            # the flight software's h (the nominal servo's), N·m·s
    js_minus_jt: float      # J_s − J_t, kg·m²
    j_t: float              # J_t, kg·m²
    j_g: float              # J_g (rotor and gimbal on the gimbal axis, J_gwz), kg·m²
    j_m: float              # motor rotor (plus wave generator) on the gimbal axis, kg·m²
    ratio: float            # θ̇_m / δ̇ of a rigid drive: N, or 1 for direct drive


class BodyParams(NamedTuple):
    """The body, the flight software and the schedule, B[:]."""

    m0_xx: float            # J + Σ [J_t·(1 − g·gᵀ) + (J_g + J_m)·g·gᵀ]: the part of J + Σ A_i that δ does not move
    m0_yy: float
    m0_zz: float
    m0_xy: float
    m0_xz: float
    m0_yz: float
    jb_xx: float            # J, the bus alone (kg·m²)
    jb_yy: float
    jb_zz: float
    jb_xy: float
    jb_xz: float
    jb_yz: float
    jc_xx: float            # the controller's inertia J_c (kg·m²)
    jc_yy: float
    jc_zz: float
    jc_xy: float
    jc_xz: float
    jc_yz: float
    kp_xx: float            # K_p (N·m/rad)
    kp_yy: float
    kp_zz: float
    kp_xy: float
    kp_xz: float
    kp_yz: float
    kd_xx: float            # K_d (N·m·s/rad)
    kd_yy: float
    kd_zz: float
    kd_xy: float
    kd_xz: float
    kd_yz: float
    ki_xx: float            # K_i (N·m/(rad·s)); zero for the PD law
    ki_yy: float
    ki_zz: float
    ki_xy: float
    ki_xz: float
    ki_yz: float
    integral: float         # 1: the PID law (integral term and its anti-windup); 0: the PD law
    integral_limit: float   # largest |K_i·z|, N·m
    lambda0: float          # steering weight at a singularity
    mu: float               # steering weight's decay with m²
    h_ref: float            # h̄, N·m·s
    rate_limit: float       # largest gimbal-rate command, rad/s
    measure_min: float      # singularity measure below which a sample counts as near-singular
    steered: float          # 1: attitude loop and steering; 0: gimbal-rate table
    ideal: float            # 1: gimbals follow their commands exactly; 0: full servos
    fsw_div: float          # speed periods per flight-software sample
    save_div: float         # speed periods per saved row
    period: float           # speed-loop period T, s


class ArrayState(NamedTuple):
    """State of the body and the flight software, S[:]; carried from chunk to chunk."""

    q0: float               # attitude quaternion, scalar first
    q1: float
    q2: float
    q3: float
    h_x: float              # total angular momentum in {b}, J·ω + Σ H_i, N·m·s
    h_y: float
    h_z: float
    dw_x: float             # body acceleration over the last period, rad/s² (the servos' ω̇ input)
    dw_y: float
    dw_z: float
    u_x: float              # the controller's torque demand held over the flight-software sample, N·m
    u_y: float
    u_z: float
    z_x: float              # integral z of the attitude error θ_e = 2·q_e,v over the flight-software samples, rad·s
    z_y: float
    z_z: float
    integral_held_samples: float  # flight-software samples at which the anti-windup held z
    measure: float          # singularity measure at the last flight-software sample
    lam: float              # steering weight λ/h̄² used there
    limited_samples: float  # flight-software samples whose rates were scaled to the limit
    low_samples: float      # flight-software samples with m below measure_min
    measure_min_seen: float  # smallest m seen
    period_index: float     # speed periods done (global clock)


#: Columns of the flight software's reference table, ref[j, :] at each sample of a chunk.
REF_COLUMNS = ("q_0", "q_1", "q_2", "q_3", "w_x", "w_y", "w_z", "dw_x", "dw_y", "dw_z")

class BodyColumns(NamedTuple):
    """The body's saved columns, first in a row: time (s), body rate in {b} (rad/s), attitude quaternion."""

    t: float
    body_rate_x: float
    body_rate_y: float
    body_rate_z: float
    q_0: float
    q_1: float
    q_2: float
    q_3: float


class UnitColumns(NamedTuple):
    """A unit's saved columns (suffix ``_i``): gimbal angle (rad), rate and command (rad/s), its torque on the
    body in {b} (N·m)."""

    gimbal_angle: float
    gimbal_rate: float
    gimbal_rate_cmd: float
    output_torque_x: float
    output_torque_y: float
    output_torque_z: float


class ArrayColumns(NamedTuple):
    """The array's saved columns, after every unit's: torques (N·m) and momenta (N·m·s) in {b} (the inertial
    momentum in the inertial frame), the singularity measure and the steering weight."""

    array_torque_x: float
    array_torque_y: float
    array_torque_z: float
    array_momentum_x: float
    array_momentum_y: float
    array_momentum_z: float
    torque_cmd_x: float
    torque_cmd_y: float
    torque_cmd_z: float
    control_torque_x: float
    control_torque_y: float
    control_torque_z: float
    disturbance_torque_x: float
    disturbance_torque_y: float
    disturbance_torque_z: float
    momentum_inertial_x: float
    momentum_inertial_y: float
    momentum_inertial_z: float
    singularity_measure: float
    steering_weight: float


class ServoColumns(NamedTuple):
    """The servo's own signals per unit, after the array's columns: dq currents (A), the drive's torque on the
    gimbal (the flexspline's, or the direct motor's, N·m) and the flexspline twist (rad); 0 for ideal servos."""

    i_d: float
    i_q: float
    drive_torque: float
    twist: float


BODY_COLUMNS, UNIT_COLUMNS = BodyColumns._fields, UnitColumns._fields
ARRAY_COLUMNS, SERVO_COLUMNS = ArrayColumns._fields, ServoColumns._fields
N_BODY_COLS, N_UNIT_COLS, N_ARRAY_COLS = len(BODY_COLUMNS), len(UNIT_COLUMNS), len(ARRAY_COLUMNS)
N_SERVO_COLS = len(SERVO_COLUMNS)

NG, NB, NA = len(UnitGeometry._fields), len(BodyParams._fields), len(ArrayState._fields)
GEO = UnitGeometry(*range(NG))
BODY = BodyParams(*range(NB))
AST = ArrayState(*range(NA))
#: Column numbers of a saved row by name, within each group: ``o[BCOL.q_0]``, ``o[unit_start + UCOL.gimbal_rate]``.
BCOL = BodyColumns(*range(N_BODY_COLS))
UCOL = UnitColumns(*range(N_UNIT_COLS))
ACOL = ArrayColumns(*range(N_ARRAY_COLS))
SCOL = ServoColumns(*range(N_SERVO_COLS))

#: status[0] of an array run beside the servo's codes (sim.layout.STATUS_*): the body's state became non-finite.
STATUS_BODY = 3


def column_names(n_units: int) -> list[str]:
    """The saved columns of an array of ``n_units`` units, in order (units numbered from 1)."""
    unit = [f"{name}_{i + 1}" for i in range(n_units) for name in UNIT_COLUMNS]
    servo = [f"{name}_{i + 1}" for i in range(n_units) for name in SERVO_COLUMNS]
    return list(BODY_COLUMNS) + unit + list(ARRAY_COLUMNS) + servo
