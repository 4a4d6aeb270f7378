/* The native FMU's unit: its compiled-in servo (sgcmg_unit.c, written by `sgcmg fmu` from a parameter set)
 * and the table of its FMI variables in value-reference order.  The servo itself is sgcmg_servo.c. */
#ifndef SGCMG_UNIT_H
#define SGCMG_UNIT_H

#include <stdint.h>

#include "sgcmg_layout.h"

/* Inputs held over a communication step, in this order. */
enum {
    IN_GIMBAL_RATE_CMD, IN_BASE_RATE_X, IN_BASE_RATE_Y, IN_BASE_RATE_Z,
    IN_BASE_ACCEL_X, IN_BASE_ACCEL_Y, IN_BASE_ACCEL_Z, N_INPUTS
};

/* Outputs computed from the signals at a communication point, in this order ({g0} unless _BODY). */
enum {
    D_OUTPUT_TORQUE_X, D_OUTPUT_TORQUE_Y, D_OUTPUT_TORQUE_Z,
    D_UNIT_MOMENTUM_X, D_UNIT_MOMENTUM_Y, D_UNIT_MOMENTUM_Z,
    D_REACTION_TORQUE_X, D_REACTION_TORQUE_Y, D_REACTION_TORQUE_Z,
    D_UNIT_MOMENTUM_BODY_X, D_UNIT_MOMENTUM_BODY_Y, D_UNIT_MOMENTUM_BODY_Z,
    D_REACTION_TORQUE_BODY_X, D_REACTION_TORQUE_BODY_Y, D_REACTION_TORQUE_BODY_Z,
    D_UNIT_INERTIA_BODY_XX, D_UNIT_INERTIA_BODY_YY, D_UNIT_INERTIA_BODY_ZZ,
    D_UNIT_INERTIA_BODY_XY, D_UNIT_INERTIA_BODY_XZ, D_UNIT_INERTIA_BODY_YZ,
    N_DERIVED
};

/* The mounting, settable until initialisation ends: gimbal axis g and spin axis s0 (at delta = 0) in the body frame. */
enum { M_GIMBAL_X, M_GIMBAL_Y, M_GIMBAL_Z, M_SPIN_X, M_SPIN_Y, M_SPIN_Z, N_MOUNTING };

typedef enum { T_REAL, T_INTEGER, T_BOOLEAN, T_STRING } sgcmg_type;

typedef enum {
    K_CONSTANT,  /* a parameter compiled into the unit (FMI calculatedParameter): value, integer or text */
    K_MOUNTING,  /* index into the mounting */
    K_INPUT,     /* index into the inputs */
    K_SIGNAL,    /* index into the signals (sgcmg_layout.h, S_*) */
    K_DERIVED    /* index into the derived outputs (D_*) */
} sgcmg_kind;

typedef struct {
    const char *name;
    sgcmg_type type;
    sgcmg_kind kind;
    int index;
    double value;
    int integer;
    const char *text;
} sgcmg_variable;

typedef struct {
    const char *guid;
    const char *description;
    double p[SGCMG_NP];              /* packed parameters (sim.layout.Packed) */
    double x0[SGCMG_NX];             /* plant state at t = 0 */
    double c0[SGCMG_NC];             /* controller state at t = 0 */
    double input_start[N_INPUTS];
    double mounting_start[N_MOUNTING];
    double base_rate_limit;          /* largest |base rate| component, rad/s */
    double h;                        /* rotor spin momentum, N.m.s */
    double j_t;                      /* transverse inertia J_t (rotor and gimbal), kg.m2 */
    double j_g;                      /* gimbal-axis inertia J_gwz, kg.m2 */
    double j_m;                      /* motor rotor (and wave generator) inertia, kg.m2 */
    double js_minus_jt;              /* J_s - J_t, kg.m2 */
    const char *state_names[SGCMG_NX];
} sgcmg_unit_data;

extern const sgcmg_unit_data SGCMG_UNIT;
extern const sgcmg_variable SGCMG_VARIABLES[];
extern const int SGCMG_N_VARIABLES;

#endif
