/* sgcmg_servo.h: the servo of a single-gimbal CMG, in C99 (a port of sgcmg.sim.kernel).
 *
 * The arrays are those of the Python kernel, with the layouts of sgcmg_layout.h (generated
 * from sgcmg.sim.layout): p[SGCMG_NP] packed parameters (sgcmg.sim.pack.pack_params),
 * xs[SGCMG_NX] plant state, c[SGCMG_NC] controller state, o[SGCMG_NS] saved signals, all SI.
 * Every function is reentrant: it keeps no state of its own and allocates nothing.
 */
#ifndef SGCMG_SERVO_H
#define SGCMG_SERVO_H

#include <stdint.h>

#include "sgcmg_layout.h"

#ifdef __cplusplus
extern "C" {
#endif

/* As sim.kernel.run_case: advance one servo by n_ticks. p[SGCMG_NP], xs[SGCMG_NX] and c[SGCMG_NC] as the
   Python arrays; cmd[n_speed] the input at each speed sample in the chunk; base: n_speed*4 doubles (w_x, w_y,
   w_z, dw_z per speed sample) or NULL for a base that does not move; inj[n_speed] or NULL; out: rows of
   SGCMG_NS doubles, one per saved sample (as many as multiples of save_div among the chunk's ticks), may be
   NULL only if none is due; status[SGCMG_NSTATUS] as the Python status row. Returns status[0]. */
/* status is written only on a stop, as in Python: zero it before the first call, and after a stop
   restore xs and c before calling again. A chunk may start and end at any tick; the speed and saved
   samples stay on the multiples of speed_div and save_div of the tick clock c[C_TICK]. */
int sgcmg_run_case(const double *p, double *xs, double *c, const double *cmd, const double *base,
                   const double *inj, int64_t n_ticks, double *out, int64_t *status);

/* As stepper._signals_at: the signals of state xs and controller c (cogging ref read from c) at time
   c[C_TICK]*dt into o[SGCMG_NS]. */
void sgcmg_signals(const double *p, const double *xs, const double *c, double *o);

/* As stepper._hold_inputs_at (kernel.hold_inputs with coupled = true). */
void sgcmg_hold_inputs(const double *p, const double *xs, double *c, double cmd, double w_x, double w_y,
                       double w_z, double dw_z);

/* As array_kernel.gimbal_accelerations: (gimbal accel, motor accel) rad/s^2 from a signal row o[SGCMG_NS]. */
void sgcmg_gimbal_accelerations(const double *p, const double *o, double *gimbal_accel, double *motor_accel);

/* 1 when this port runs every option the packed row p[SGCMG_NP] asks for; otherwise 0, with a one-line
   reason in why[n] (NUL-terminated, truncated to n - 1 characters; why may be NULL). */
int sgcmg_supported(const double *p, char *why, int n);

#ifdef __cplusplus
}
#endif

#endif
