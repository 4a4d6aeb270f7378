/* The native unit's FMI 2.0 co-simulation interface around sgcmg's servo (sgcmg_servo.c).
 *
 * One instance holds one servo: its plant state x and controller state c (sim.layout.State and Controller),
 * the inputs set by the master, and the signals and reaction outputs at the last communication point.  A
 * communication step advances a whole number of current-loop ticks with the inputs held, one speed period
 * (or the part of one up to the next speed sample) per call of sgcmg_run_case, so a step allocates nothing.
 *
 * Statuses: a bad call (a step that is not whole ticks, a non-finite input, a value reference that does not
 * exist, a compiled-in parameter set) returns fmi2Error with its message logged, and leaves the state as it
 * was; a servo that diverges within a step returns fmi2Discard with sgcmg's message, the state back at the
 * step's start (fmi2LastSuccessfulTime), from where the master may go on with other inputs or restore a
 * saved state.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fmi2_abi.h"
#include "sgcmg_servo.h"
#include "sgcmg_unit.h"

/* How far (in ticks) a step size may sit from a whole number of ticks and still count as one (as
 * sim.stepper.TICK_TOLERANCE). */
#define TICK_TOLERANCE 1e-6

enum { PHASE_INSTANTIATED, PHASE_INITIALISING, PHASE_STEPPING, PHASE_TERMINATED };

/* Everything a saved FMU state restores. */
typedef struct {
    uint64_t magic;
    int phase;
    double t0;
    double x[SGCMG_NX];
    double c[SGCMG_NC];
    double inputs[N_INPUTS];
    double held[N_INPUTS];
    double mounting[N_MOUNTING];
    double signals[SGCMG_NS];
    double derived[N_DERIVED];
} unit_state;

typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocate;
    fmi2CallbackFreeMemory free_memory;
    fmi2ComponentEnvironment environment;
    char name[128];
    int logging;
    double dt;
    int64_t speed_div;
    unit_state s;
    int stale;               /* the signals and outputs are not yet those of the present tick (computed on a read) */
    double row[SGCMG_NS];    /* the one saved sample a speed period may write */
    int64_t status[SGCMG_NSTATUS];
    char message[2048];
} unit;

#define STATE_MAGIC 0x53474d47464d5532ULL  /* "SGMGFMU2" */

static void say(unit *u, fmi2Status status, const char *category, const char *format, ...) {
    va_list args;
    va_start(args, format);
    vsnprintf(u->message, sizeof u->message, format, args);
    va_end(args);
    if (u->logger != NULL && (u->logging || status >= fmi2Warning)) {
        u->logger(u->environment, u->name, status, category, "%s", u->message);
    }
}

static fmi2Status refuse(unit *u, const char *format, ...) {
    va_list args;
    va_start(args, format);
    vsnprintf(u->message, sizeof u->message, format, args);
    va_end(args);
    if (u->logger != NULL) {
        u->logger(u->environment, u->name, fmi2Error, "logStatusError", "%s", u->message);
    }
    return fmi2Error;
}

static double dot3(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static void cross3(const double *a, const double *b, double *out) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

/* H = A.w + L.g + h.s, A = J_t.1 + (J_s - J_t).s.s' + (J_g + J_m - J_t).g.g' (models.cmg_array.unit_momentum). */
static void unit_momentum(const double *w, const double *s, const double *g, double l_axial, double *out) {
    const sgcmg_unit_data *d = &SGCMG_UNIT;
    double a = d->js_minus_jt * dot3(w, s);
    double b = (d->j_g + d->j_m - d->j_t) * dot3(w, g) + l_axial;
    for (int k = 0; k < 3; k++) out[k] = d->j_t * w[k] + a * s[k] + b * g[k] + d->h * s[k];
}

/* tau = -dH/dt|_base - w x H (models.cmg_array.unit_torque). */
static void unit_torque(const double *w, const double *dw, const double *s, const double *t, const double *g,
                        double l_axial, double l_dot, double delta_rate, double *out) {
    const sgcmg_unit_data *d = &SGCMG_UNIT;
    double hi[3], gyro[3];
    unit_momentum(w, s, g, l_axial, hi);
    double ws = dot3(w, s), wt = dot3(w, t);
    double k = d->js_minus_jt * delta_rate;
    double a = d->js_minus_jt * dot3(dw, s);
    double b = (d->j_g + d->j_m - d->j_t) * dot3(dw, g) + l_dot;
    double c = d->h * delta_rate;
    cross3(w, hi, gyro);
    for (int i = 0; i < 3; i++) {
        out[i] = -(k * (t[i] * ws + s[i] * wt) + d->j_t * dw[i] + a * s[i] + b * g[i] + c * t[i]) - gyro[i];
    }
}

/* The mounting's body-frame axes: g, s0 and t0 = g x s0. */
static void body_axes(const double *m, double *g, double *s0, double *t0) {
    for (int k = 0; k < 3; k++) {
        g[k] = m[M_GIMBAL_X + k];
        s0[k] = m[M_SPIN_X + k];
    }
    cross3(g, s0, t0);
}

static void to_body(const double *g, const double *s0, const double *t0, const double *v, double *out) {
    for (int k = 0; k < 3; k++) out[k] = s0[k] * v[0] + t0[k] * v[1] + g[k] * v[2];
}

/* Signals at the present tick, and from them the momentum, the reaction torque and the output torque. */
static void publish(unit *u) {
    const sgcmg_unit_data *d = &SGCMG_UNIT;
    u->stale = 0;
    unit_state *s = &u->s;
    double *o = s->signals;
    double *out = s->derived;
    sgcmg_signals(d->p, s->x, s->c, o);
    double delta = o[S_GIMBAL_ANGLE], rate = o[S_GIMBAL_RATE];
    double cs = cos(delta), sn = sin(delta);
    double sp[3] = {cs, sn, 0.0}, tr[3] = {-sn, cs, 0.0}, ga[3] = {0.0, 0.0, 1.0};
    const double *w = &s->held[IN_BASE_RATE_X];
    const double *dw = &s->held[IN_BASE_ACCEL_X];
    double accel_g, accel_m;
    sgcmg_gimbal_accelerations(d->p, o, &accel_g, &accel_m);
    double l_axial = d->j_g * rate + d->j_m * o[S_MOTOR_SPEED];
    double l_dot = d->j_g * accel_g + d->j_m * accel_m;
    double wz = rate + w[2];
    out[D_OUTPUT_TORQUE_X] = d->h * wz * sn;
    out[D_OUTPUT_TORQUE_Y] = -d->h * wz * cs;
    out[D_OUTPUT_TORQUE_Z] = d->h * (w[1] * cs - w[0] * sn);
    unit_momentum(w, sp, ga, l_axial, &out[D_UNIT_MOMENTUM_X]);
    unit_torque(w, dw, sp, tr, ga, l_axial, l_dot, rate, &out[D_REACTION_TORQUE_X]);
    double g[3], s0[3], t0[3], sb[3];
    body_axes(s->mounting, g, s0, t0);
    to_body(g, s0, t0, &out[D_UNIT_MOMENTUM_X], &out[D_UNIT_MOMENTUM_BODY_X]);
    to_body(g, s0, t0, &out[D_REACTION_TORQUE_X], &out[D_REACTION_TORQUE_BODY_X]);
    to_body(g, s0, t0, sp, sb);
    double a = d->js_minus_jt, b = d->j_g + d->j_m - d->j_t;
    out[D_UNIT_INERTIA_BODY_XX] = d->j_t + a * sb[0] * sb[0] + b * g[0] * g[0];
    out[D_UNIT_INERTIA_BODY_YY] = d->j_t + a * sb[1] * sb[1] + b * g[1] * g[1];
    out[D_UNIT_INERTIA_BODY_ZZ] = d->j_t + a * sb[2] * sb[2] + b * g[2] * g[2];
    out[D_UNIT_INERTIA_BODY_XY] = a * sb[0] * sb[1] + b * g[0] * g[1];
    out[D_UNIT_INERTIA_BODY_XZ] = a * sb[0] * sb[2] + b * g[0] * g[2];
    out[D_UNIT_INERTIA_BODY_YZ] = a * sb[1] * sb[2] + b * g[1] * g[2];
}

static const char *const INPUT_NAMES[N_INPUTS] = {
    "gimbal_rate_cmd", "base_rate_x", "base_rate_y", "base_rate_z", "base_accel_x", "base_accel_y", "base_accel_z"};

/* 0 when every input is finite and the base rate within its range; else the refusal is logged. */
static int inputs_refused(unit *u) {
    for (int k = 0; k < N_INPUTS; k++) {
        double v = u->s.inputs[k];
        if (!isfinite(v)) {
            refuse(u, "input '%s' = %g: must be finite", INPUT_NAMES[k], v);
            return 1;
        }
        if (k >= IN_BASE_RATE_X && k <= IN_BASE_RATE_Z && fabs(v) > SGCMG_UNIT.base_rate_limit) {
            refuse(u, "input '%s' = %g rad/s: outside +-%g rad/s (the range of scenario.base_rate)", INPUT_NAMES[k], v,
                   SGCMG_UNIT.base_rate_limit);
            return 1;
        }
    }
    return 0;
}

/* 0 when the mounting's axes are unit vectors at right angles; else the refusal is logged. */
static int mounting_refused(unit *u) {
    double g[3], s0[3], t0[3];
    body_axes(u->s.mounting, g, s0, t0);
    double ng = sqrt(dot3(g, g)), ns = sqrt(dot3(s0, s0)), c = dot3(g, s0);
    if (!(fabs(ng - 1.0) <= 1e-9 && fabs(ns - 1.0) <= 1e-9)) {
        refuse(u, "mounting.gimbal_axis has length %.12g and mounting.spin_axis %.12g: both must be unit vectors "
                  "(within 1e-9) in the body frame", ng, ns);
        return 1;
    }
    if (!(fabs(c) <= 1e-9)) {
        refuse(u, "mounting.gimbal_axis . mounting.spin_axis = %.3g: the spin axis must be at right angles to the "
                  "gimbal axis (within 1e-9)", c);
        return 1;
    }
    return 0;
}

static const char *stop_cause(int64_t code) {
    return code == SGCMG_STATUS_BOUND ? "a current beyond its bound" : "a state that is no longer finite";
}

/* The unit as instantiated: the compiled-in state at t = 0, the inputs and the mounting at their starts. */
static void start(unit *u, double t0) {
    memset(&u->s, 0, sizeof u->s);
    u->s.magic = STATE_MAGIC;
    u->s.phase = PHASE_INSTANTIATED;
    u->s.t0 = t0;
    memcpy(u->s.x, SGCMG_UNIT.x0, sizeof u->s.x);
    memcpy(u->s.c, SGCMG_UNIT.c0, sizeof u->s.c);
    memcpy(u->s.inputs, SGCMG_UNIT.input_start, sizeof u->s.inputs);
    memcpy(u->s.held, SGCMG_UNIT.input_start, sizeof u->s.held);
    memcpy(u->s.mounting, SGCMG_UNIT.mounting_start, sizeof u->s.mounting);
    publish(u);
}

/* ---- life cycle ------------------------------------------------------------------------------------------ */

FMI2_EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
FMI2_EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

FMI2_EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                                          const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                          fmi2Boolean logging) {
    (void)resources;
    (void)visible;
    if (functions == NULL || functions->allocateMemory == NULL || functions->freeMemory == NULL) return NULL;
    const char *who = name != NULL ? name : "SgcmgServo";
    if (type != fmi2CoSimulation || guid == NULL || strcmp(guid, SGCMG_UNIT.guid) != 0) {
        char why[256];
        if (type != fmi2CoSimulation) {
            snprintf(why, sizeof why, "this unit is co-simulation only (fmi2CoSimulation)");
        } else {
            snprintf(why, sizeof why, "the GUID %s is not this unit's (%s): the model description and the binary "
                     "come from different builds", guid != NULL ? guid : "(none)", SGCMG_UNIT.guid);
        }
        if (functions->logger != NULL) {
            functions->logger(functions->componentEnvironment, who, fmi2Error, "logStatusError", "%s", why);
        }
        return NULL;
    }
    unit *u = (unit *)functions->allocateMemory(1, sizeof(unit));
    if (u == NULL) return NULL;
    memset(u, 0, sizeof *u);
    u->logger = functions->logger;
    u->allocate = functions->allocateMemory;
    u->free_memory = functions->freeMemory;
    u->environment = functions->componentEnvironment;
    snprintf(u->name, sizeof u->name, "%s", who);
    u->logging = logging;
    u->dt = SGCMG_UNIT.p[P_DT];
    u->speed_div = (int64_t)SGCMG_UNIT.p[P_SPEED_DIV];
    start(u, 0.0);
    return u;
}

FMI2_EXPORT void fmi2FreeInstance(fmi2Component c) {
    unit *u = (unit *)c;
    if (u != NULL) u->free_memory(u);
}

FMI2_EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    (void)n;
    (void)categories;
    ((unit *)c)->logging = on;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolerance_defined, fmi2Real tolerance,
                                           fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    (void)tolerance_defined, (void)tolerance, (void)stop_defined, (void)stop;
    unit *u = (unit *)c;
    if (u->s.phase != PHASE_INSTANTIATED) return refuse(u, "fmi2SetupExperiment after initialisation began");
    u->s.t0 = start;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    unit *u = (unit *)c;
    if (u->s.phase != PHASE_INSTANTIATED) return refuse(u, "fmi2EnterInitializationMode called twice");
    u->s.phase = PHASE_INITIALISING;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    unit *u = (unit *)c;
    if (u->s.phase != PHASE_INITIALISING) return refuse(u, "fmi2ExitInitializationMode outside initialisation mode");
    if (mounting_refused(u) || inputs_refused(u)) return fmi2Error;
    const double *in = u->s.inputs;
    /* The inputs as the speed sample at this tick takes them, so the outputs at the start are a run's. */
    sgcmg_hold_inputs(SGCMG_UNIT.p, u->s.x, u->s.c, in[IN_GIMBAL_RATE_CMD], in[IN_BASE_RATE_X], in[IN_BASE_RATE_Y],
                      in[IN_BASE_RATE_Z], in[IN_BASE_ACCEL_Z]);
    memcpy(u->s.held, u->s.inputs, sizeof u->s.held);
    u->s.phase = PHASE_STEPPING;
    publish(u);
    say(u, fmi2OK, "logEvents", "initialised: %s", SGCMG_UNIT.description);
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2Terminate(fmi2Component c) {
    ((unit *)c)->s.phase = PHASE_TERMINATED;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    unit *u = (unit *)c;
    start(u, u->s.t0);
    return fmi2OK;
}

/* ---- variables ------------------------------------------------------------------------------------------- */

static const sgcmg_variable *variable(unit *u, fmi2ValueReference vr, sgcmg_type type) {
    static const char *const TYPES[] = {"Real", "Integer", "Boolean", "String"};
    if (vr >= (fmi2ValueReference)SGCMG_N_VARIABLES) {
        refuse(u, "value reference %u: this unit has %d variables (0 to %d)", vr, SGCMG_N_VARIABLES,
               SGCMG_N_VARIABLES - 1);
        return NULL;
    }
    const sgcmg_variable *v = &SGCMG_VARIABLES[vr];
    if (v->type != type) {
        refuse(u, "value reference %u is '%s', a %s variable, not %s", vr, v->name, TYPES[v->type], TYPES[type]);
        return NULL;
    }
    return v;
}

FMI2_EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    unit *u = (unit *)c;
    if (u->stale) publish(u);
    for (size_t k = 0; k < n; k++) {
        const sgcmg_variable *v = variable(u, vr[k], T_REAL);
        if (v == NULL) return fmi2Error;
        switch (v->kind) {
            case K_CONSTANT: value[k] = v->value; break;
            case K_MOUNTING: value[k] = u->s.mounting[v->index]; break;
            case K_INPUT: value[k] = u->s.inputs[v->index]; break;
            case K_SIGNAL: value[k] = u->s.signals[v->index]; break;
            case K_DERIVED: value[k] = u->s.derived[v->index]; break;
        }
    }
    return fmi2OK;
}

/* Integer and Boolean variables are compiled-in parameters: their value is the table's. */
static fmi2Status get_integer(unit *u, const fmi2ValueReference vr[], size_t n, int value[], sgcmg_type type) {
    for (size_t k = 0; k < n; k++) {
        const sgcmg_variable *v = variable(u, vr[k], type);
        if (v == NULL) return fmi2Error;
        value[k] = v->integer;
    }
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    return get_integer((unit *)c, vr, n, value, T_INTEGER);
}

FMI2_EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    return get_integer((unit *)c, vr, n, value, T_BOOLEAN);
}

FMI2_EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    unit *u = (unit *)c;
    for (size_t k = 0; k < n; k++) {
        const sgcmg_variable *v = variable(u, vr[k], T_STRING);
        if (v == NULL) return fmi2Error;
        value[k] = v->text;
    }
    return fmi2OK;
}

static fmi2Status compiled_in(unit *u, const sgcmg_variable *v) {
    return refuse(u, "parameter '%s' is compiled into this native unit, which refuses another value; build it again with "
                     "'sgcmg fmu ... --set %s=VALUE' (or 'sgcmg fmu --python' for a unit that takes it at run time)",
                  v->name, v->name);
}

FMI2_EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    unit *u = (unit *)c;
    for (size_t k = 0; k < n; k++) {
        const sgcmg_variable *v = variable(u, vr[k], T_REAL);
        if (v == NULL) return fmi2Error;
        if (v->kind == K_INPUT) {
            u->s.inputs[v->index] = value[k];
        } else if (v->kind == K_MOUNTING) {
            if (u->s.phase >= PHASE_STEPPING) {
                return refuse(u, "parameter '%s' is fixed: set it before initialisation ends", v->name);
            }
            u->s.mounting[v->index] = value[k];
        } else if (v->kind == K_CONSTANT) {
            if (!(value[k] == v->value)) return compiled_in(u, v);
        } else {
            return refuse(u, "'%s' is an output: it cannot be set", v->name);
        }
    }
    return fmi2OK;
}

/* A compiled-in parameter takes its own value again (an importer may set every parameter to its start), and
 * refuses another. */
static fmi2Status set_integer(unit *u, const fmi2ValueReference vr[], size_t n, const int value[], sgcmg_type type) {
    for (size_t k = 0; k < n; k++) {
        const sgcmg_variable *v = variable(u, vr[k], type);
        if (v == NULL) return fmi2Error;
        if (value[k] != v->integer && !(type == T_BOOLEAN && (value[k] != 0) == (v->integer != 0))) {
            return compiled_in(u, v);
        }
    }
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Integer value[]) {
    return set_integer((unit *)c, vr, n, value, T_INTEGER);
}

FMI2_EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Boolean value[]) {
    return set_integer((unit *)c, vr, n, value, T_BOOLEAN);
}

FMI2_EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                     const fmi2String value[]) {
    unit *u = (unit *)c;
    for (size_t k = 0; k < n; k++) {
        const sgcmg_variable *v = variable(u, vr[k], T_STRING);
        if (v == NULL) return fmi2Error;
        if (value[k] == NULL || strcmp(value[k], v->text) != 0) return compiled_in(u, v);
    }
    return fmi2OK;
}

/* ---- stepping -------------------------------------------------------------------------------------------- */

FMI2_EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real current, fmi2Real size, fmi2Boolean no_set_prior) {
    (void)no_set_prior;
    unit *u = (unit *)c;
    unit_state *s = &u->s;
    if (s->phase != PHASE_STEPPING) return refuse(u, "fmi2DoStep before initialisation ended (call "
                                                     "fmi2ExitInitializationMode first), or after fmi2Terminate");
    int64_t tick0 = (int64_t)s->c[C_TICK];
    double here = s->t0 + (double)tick0 * u->dt;
    if (!(fabs(current - here) <= 0.5 * u->dt)) {
        return refuse(u, "communication point %.17g s: the unit is at %.9g s (restore a saved FMU state to go back)",
                      current, here);
    }
    double ticks = size / u->dt;
    double whole = floor(ticks + 0.5);
    if (!isfinite(size) || size <= 0.0) {
        return refuse(u, "communication step size %g s: must be positive and finite; allowed: a whole multiple of "
                         "one tick, %.6g s", size, u->dt);
    }
    if (whole < 1.0) {
        return refuse(u, "communication step size %.6g s is shorter than one tick (%.6g ticks); allowed: a whole "
                         "multiple of one tick, %.6g s", size, ticks, u->dt);
    }
    if (fabs(ticks - whole) > TICK_TOLERANCE) {
        return refuse(u, "communication step size %.6g s is %.6g ticks, not a whole number; allowed: a whole "
                         "multiple of one tick, %.6g s", size, ticks, u->dt);
    }
    if (inputs_refused(u)) return fmi2Error;
    int64_t n = (int64_t)whole;
    double x0[SGCMG_NX], c0[SGCMG_NC];
    memcpy(x0, s->x, sizeof x0);
    memcpy(c0, s->c, sizeof c0);
    const double *in = s->inputs;
    double base[4] = {in[IN_BASE_RATE_X], in[IN_BASE_RATE_Y], in[IN_BASE_RATE_Z], in[IN_BASE_ACCEL_Z]};
    double cmd = in[IN_GIMBAL_RATE_CMD];
    int64_t done = 0;
    while (done < n) {
        int64_t tick = tick0 + done;
        int64_t k = u->speed_div - tick % u->speed_div;
        if (k > n - done) k = n - done;
        if (sgcmg_run_case(SGCMG_UNIT.p, s->x, s->c, &cmd, base, NULL, k, u->row, u->status) != 0) {
            double t_stop = s->t0 + (double)u->status[1] * u->dt;
            double t_state = s->t0 + (double)u->status[2] * u->dt;
            char state[1024];
            size_t used = 0;
            for (int i = 0; i < SGCMG_NX && used < sizeof state; i++) {
                int w = snprintf(state + used, sizeof state - used, "%s%s = %.6g", i ? ", " : "",
                                 SGCMG_UNIT.state_names[i], s->x[i]);
                if (w < 0) break;
                used += (size_t)w;
            }
            const char *cause = stop_cause(u->status[0]);
            memcpy(s->x, x0, sizeof x0);
            memcpy(s->c, c0, sizeof c0);
            u->status[0] = u->status[1] = u->status[2] = 0;
            say(u, fmi2Discard, "logStatusDiscard",
                "step from t = %.9g s: the servo diverged at t = %.9g s (%s); last finite state at t = %.9g s: %s. "
                "The unit is back at t = %.9g s", current, t_stop, cause, t_state, state, here);
            return fmi2Discard;
        }
        done += k;
    }
    memcpy(s->held, s->inputs, sizeof s->held);
    u->stale = 1;  /* the outputs follow on the first read: a master that reads none pays nothing for them */
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2CancelStep(fmi2Component c) {
    return refuse((unit *)c, "fmi2CancelStep: this unit steps synchronously; there is no step to cancel");
}

FMI2_EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Status *value) {
    (void)kind;
    (void)c;
    *value = fmi2OK;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real *value) {
    unit *u = (unit *)c;
    if (kind != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = u->s.t0 + u->s.c[C_TICK] * u->dt;  /* a stopped step leaves the unit at its start */
    return fmi2OK;
}

/* No integer or string status is defined for a synchronous co-simulation unit. */
FMI2_EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Integer *value) {
    (void)c, (void)kind, (void)value;
    return fmi2Discard;
}

FMI2_EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Boolean *value) {
    (void)c;
    if (kind != fmi2Terminated) return fmi2Discard;
    *value = fmi2False;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind kind, fmi2String *value) {
    (void)c, (void)kind, (void)value;
    return fmi2Discard;
}

FMI2_EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                                   const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)n, (void)order, (void)value;
    return refuse((unit *)c, "fmi2SetRealInputDerivatives: this unit holds its inputs over a step "
                             "(canInterpolateInputs is false)");
}

FMI2_EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                                    const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)n, (void)order, (void)value;
    return refuse((unit *)c, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder is 0)");
}

FMI2_EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference unknown[], size_t nu,
                                                    const fmi2ValueReference known[], size_t nk, const fmi2Real dv[],
                                                    fmi2Real df[]) {
    (void)unknown, (void)nu, (void)known, (void)nk, (void)dv, (void)df;
    return refuse((unit *)c, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative is false)");
}

/* ---- FMU state ------------------------------------------------------------------------------------------- */

FMI2_EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    unit *u = (unit *)c;
    if (u->stale) publish(u);
    unit_state *saved = (unit_state *)*state;
    if (saved == NULL) {
        saved = (unit_state *)u->allocate(1, sizeof(unit_state));
        if (saved == NULL) return refuse(u, "fmi2GetFMUstate: no memory for a state of %zu bytes", sizeof(unit_state));
        *state = saved;
    }
    *saved = u->s;
    return fmi2OK;
}

static int state_refused(unit *u, const unit_state *s) {
    if (s == NULL || s->magic != STATE_MAGIC) {
        refuse(u, "the FMU state given is not one of this unit's (saved by fmi2GetFMUstate or fmi2DeSerializeFMUstate "
                  "of a unit built from the same sources)");
        return 1;
    }
    return 0;
}

FMI2_EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    unit *u = (unit *)c;
    if (state_refused(u, (const unit_state *)state)) return fmi2Error;
    u->s = *(const unit_state *)state;
    u->stale = 1;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    unit *u = (unit *)c;
    if (state != NULL && *state != NULL) {
        u->free_memory(*state);
        *state = NULL;
    }
    return fmi2OK;
}

/* A serialised state is the state's bytes after the unit's GUID (so that another build's state is refused). */
#define GUID_BYTES 64

FMI2_EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    (void)c;
    (void)state;
    *size = GUID_BYTES + sizeof(unit_state);
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    unit *u = (unit *)c;
    if (state_refused(u, (const unit_state *)state)) return fmi2Error;
    if (size < GUID_BYTES + sizeof(unit_state)) {
        return refuse(u, "fmi2SerializeFMUstate: %zu bytes given, %zu needed", size, GUID_BYTES + sizeof(unit_state));
    }
    memset(bytes, 0, GUID_BYTES);
    strncpy(bytes, SGCMG_UNIT.guid, GUID_BYTES - 1);
    memcpy(bytes + GUID_BYTES, state, sizeof(unit_state));
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                               fmi2FMUstate *state) {
    unit *u = (unit *)c;
    if (size != GUID_BYTES + sizeof(unit_state) || strncmp(bytes, SGCMG_UNIT.guid, GUID_BYTES) != 0) {
        return refuse(u, "fmi2DeSerializeFMUstate: %zu bytes that are not a state of this unit (GUID %s)", size,
                      SGCMG_UNIT.guid);
    }
    unit_state *saved = (unit_state *)*state;
    if (saved == NULL) {
        saved = (unit_state *)u->allocate(1, sizeof(unit_state));
        if (saved == NULL) return refuse(u, "fmi2DeSerializeFMUstate: no memory for a state");
        *state = saved;
    }
    memcpy(saved, bytes + GUID_BYTES, sizeof(unit_state));
    return state_refused(u, saved) ? fmi2Error : fmi2OK;
}
