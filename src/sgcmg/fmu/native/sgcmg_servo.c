/* sgcmg_servo.c: the servo period of sgcmg.sim.kernel in C99, law by law.
 *
 * One function per Python law or block, named after it, in the order of the block diagram:
 * the laws (models/), the plant (sim/plant.py), the integrators (sim/integrators.py), the
 * feedforward (sim/feedforward.py), the controllers (sim/controllers.py) and the servo period
 * with its hosts (sim/kernel.py).  The comment above each names the Python function it mirrors;
 * the arithmetic is written in the same order as there, so the two differ by rounding only
 * (the Python kernel lets LLVM fuse a*b + c; see sgcmg.fmu.cbuild for the choice here).
 *
 * Arrays are read through the macros of sgcmg_layout.h (P_*, X_*, C_*, S_*), never by number.
 * A plant state is a double[SGCMG_NX] with the layout of sgcmg.sim.layout.State; the integrators
 * treat it field by field in a loop, so a new state needs only its rate in plant_rhs.
 * Nothing here allocates or keeps state between calls.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "sgcmg_servo.h"

/* math.pi (M_PI is not part of C99). */
#define SGCMG_PI 3.14159265358979323846

/* The laws (one per function of models/ and control/filters.py) are file-local; a build with
   -DSGCMG_EXPORT_LAWS exports them, so that a test can call each against its Python twin. */
#ifdef SGCMG_EXPORT_LAWS
#define SGCMG_LAW
#else
#define SGCMG_LAW static
#endif

/* (theta_ref, sin, cos of n*theta_ref): the carried cogging reference (sim.plant.cogging_reference). */
typedef struct {
    double theta;
    double s;
    double c;
} cog_ref;

/* ---------------------------------------------------------------- laws: models/sensors.py */

/* models.sensors.quantise */
SGCMG_LAW double quantise(double angle, double lsb)
{
    if (lsb == 0.0)
        return angle;
    return floor(angle / lsb) * lsb;
}

/* ---------------------------------------------------------------- laws: models/friction.py */

/* models.friction.sat_sign: clip(v*inv_band, -1, 1) */
SGCMG_LAW double sat_sign(double v, double inv_band)
{
    double t = v * inv_band;
    t = (t > -1.0) ? t : -1.0;
    return (t < 1.0) ? t : 1.0;
}

/* models.friction.coulomb_viscous */
SGCMG_LAW double coulomb_viscous(double v, double coulomb, double viscous, double inv_band)
{
    return coulomb * sat_sign(v, inv_band) + viscous * v;
}

/* models.friction.stribeck_shape */
SGCMG_LAW double stribeck_shape(double w, double inv_w_s, double eps)
{
    double r = fabs(w) * inv_w_s;
    if (eps != 1.0)
        r = (eps == 2.0) ? r * r : pow(r, eps);
    /* exp(-36) < 2.4e-16: beyond it the Stribeck term is below double rounding of T_c. */
    return (r < 36.0) ? exp(-r) : 0.0;
}

/* models.friction.stribeck_torque */
SGCMG_LAW double stribeck_torque(double w, double t_c, double t_s, double inv_w_s, double eps, double k_v,
                              double inv_band)
{
    double shape = stribeck_shape(w, inv_w_s, eps);
    return (t_c + (t_s - t_c) * shape) * sat_sign(w, inv_band) + k_v * w;
}

/* models.friction.dahl_rate */
SGCMG_LAW double dahl_rate(double t_dahl, double v, double inv_k_c, double sigma, double lam)
{
    double s, z;
    if (inv_k_c == 0.0)
        return 0.0;
    if (lam == 1.0)
        return sigma * (v - t_dahl * fabs(v) * inv_k_c);
    s = (v > 0.0) ? 1.0 : ((v < 0.0) ? -1.0 : 0.0);
    z = 1.0 - t_dahl * inv_k_c * s;
    if (z >= 0.0)
        return sigma * pow(z, lam) * v;
    return -sigma * pow(-z, lam) * v;
}

/* models.friction.dahl_after */
SGCMG_LAW double dahl_after(double z, double v, double dt, double k_c, double inv_k_c, double sigma, double lam)
{
    double s, a, u0, u, base;
    if (inv_k_c == 0.0 || v == 0.0)
        return z;
    s = (v > 0.0) ? 1.0 : -1.0;
    a = sigma * fabs(v) * inv_k_c * dt;
    u0 = 1.0 - z * s * inv_k_c;
    if (!(u0 > 0.0))
        u0 = 0.0;
    if (lam == 1.0) {
        u = u0 * exp(-a);
    } else if (u0 == 0.0) {
        u = 0.0;
    } else {
        base = pow(u0, 1.0 - lam) + (lam - 1.0) * a;
        u = (base > 0.0) ? pow(base, 1.0 / (1.0 - lam)) : 0.0;
    }
    return s * k_c * (1.0 - u);
}

/* ---------------------------------------------------------------- laws: models/harmonic_drive.py */

/* models.harmonic_drive.flexspline_torque */
SGCMG_LAW double flexspline_torque(double dtheta, double dtheta_rate, double k1, double k_st, double alpha,
                                double inv_band)
{
    double t = k1 * dtheta;
    if (k_st != 0.0) {
        double a = fabs(dtheta);
        double pw = (alpha == 0.5) ? sqrt(a) : pow(a, alpha);
        t += k_st * pw * sat_sign(dtheta_rate, inv_band);
    }
    return t;
}

/* models.harmonic_drive.branch_turning_twist */
SGCMG_LAW double branch_turning_twist(double k1, double k_st, double alpha)
{
    if (alpha >= 1.0 || k_st == 0.0)
        return 0.0;
    return pow(alpha * k_st / k1, 1.0 / (1.0 - alpha));
}

/* models.harmonic_drive.branch_root */
SGCMG_LAW double branch_root(double torque, double lo, double hi, double k1, double k_st, double alpha,
                          double direction)
{
    int i;
    for (i = 0; i < 60; i++) {
        double mid = 0.5 * (lo + hi);
        if (flexspline_torque(mid, direction, k1, k_st, alpha, 1.0) < torque)
            lo = mid;
        else
            hi = mid;
    }
    return 0.5 * (lo + hi);
}

/* models.harmonic_drive.twist_under_torque */
SGCMG_LAW double twist_under_torque(double dtheta, double torque, double dt, double k1, double k_st, double alpha,
                                 double inv_band)
{
    double r = torque - k1 * dtheta;
    double h, s, d, t, d_m, lo, hi;
    if (r == 0.0)
        return dtheta;
    h = k_st * pow(fabs(dtheta), alpha);
    if (fabs(r) <= h) {
        double target = torque / k1;
        double moved = dtheta + dt * r / (h * inv_band);
        return ((moved > target) != (dtheta > target)) ? target : moved;
    }
    /* Solved on the loading branch; the unloading branch is that branch turned through 180 degrees. */
    s = (r > 0.0) ? 1.0 : -1.0;
    d = s * dtheta;
    t = s * torque;
    d_m = branch_turning_twist(k1, k_st, alpha);
    if (d < -d_m && t <= flexspline_torque(-d_m, 1.0, k1, k_st, alpha, 1.0))
        return s * branch_root(t, d, -d_m, k1, k_st, alpha, 1.0);
    lo = (0.0 > d) ? 0.0 : d;
    hi = lo + fabs(t) / k1 + 1e-12;
    while (flexspline_torque(hi, 1.0, k1, k_st, alpha, 1.0) < t)
        hi *= 2.0;
    return s * branch_root(t, lo, hi, k1, k_st, alpha, 1.0);
}

/* models.harmonic_drive.three_slope_torque */
SGCMG_LAW double three_slope_torque(double dtheta, double branch, double k1, double k2, double k3, double t1,
                                 double t2, double loss)
{
    double x = dtheta + 0.5 * loss * branch;
    double a = fabs(x);
    double th1 = t1 / k1;
    double dt12 = t2 - t1;
    double th2 = th1 + ((dt12 > 0.0) ? dt12 : 0.0) / k2;
    double t;
    if (a <= th1)
        t = k1 * a;
    else if (a <= th2)
        t = t1 + k2 * (a - th1);
    else
        t = ((t2 > t1) ? t2 : t1) + k3 * (a - th2);
    return (x >= 0.0) ? t : -t;
}

/* models.harmonic_drive.dahl_flexspline_torque */
SGCMG_LAW double dahl_flexspline_torque(double dtheta, double z, double k)
{
    return k * dtheta + z;
}

/* ---------------------------------------------------------------- laws: models/pmsm.py */

/* models.pmsm.current_rates */
SGCMG_LAW void current_rates(double i_d, double i_q, double u_d, double u_q, double w_e, double r_s, double l_d,
                          double l_q, double inv_ld, double inv_lq, double psi_f, double *di_d, double *di_q)
{
    *di_d = (u_d - r_s * i_d + w_e * l_q * i_q) * inv_ld;
    *di_q = (u_q - r_s * i_q - w_e * (l_d * i_d + psi_f)) * inv_lq;
}

/* models.pmsm.electromagnetic_torque */
SGCMG_LAW double electromagnetic_torque(double i_d, double i_q, double p_n, double psi_f, double l_d, double l_q,
                                     double k)
{
    return k * p_n * (psi_f * i_q + (l_d - l_q) * i_d * i_q);
}

/* models.pmsm.ripple_torque */
SGCMG_LAW double ripple_torque(double t_e, double theta_m, double p_n, double ripple_frac, double ripple_order)
{
    if (ripple_frac == 0.0)
        return 0.0;
    return ripple_frac * t_e * sin(ripple_order * p_n * theta_m);
}

/* models.pmsm.SERIES_LIMIT */
#define SERIES_LIMIT 0.1

/* models.pmsm.sincos_small */
SGCMG_LAW void sincos_small(double d, double *sin_d, double *cos_d)
{
    double d2 = d * d;
    *sin_d = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (1.0 - d2 * (1.0 / 42.0))));
    *cos_d = 1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0) * (1.0 - d2 * (1.0 / 56.0))));
}

/* models.pmsm.cogging_phase: (sin, cos) of n*theta_m from those at theta_ref */
SGCMG_LAW void cogging_phase(double theta_m, double theta_ref, double sin_ref, double cos_ref, double cog_periods,
                          double *s, double *c)
{
    double d = cog_periods * (theta_m - theta_ref);
    if (fabs(d) < SERIES_LIMIT) {
        double sin_d, cos_d;
        sincos_small(d, &sin_d, &cos_d);
        *s = sin_ref * cos_d + cos_ref * sin_d;
        *c = cos_ref * cos_d - sin_ref * sin_d;
        return;
    }
    *s = sin(cog_periods * theta_m);
    *c = cos(cog_periods * theta_m);
}

/* ---------------------------------------------------------------- laws: models/gimbal.py */

/* models.gimbal.base_coupling_torque */
SGCMG_LAW double base_coupling_torque(double delta, double w_x, double w_y, double dw_z, double j_g,
                                   double js_minus_jt, double h)
{
    double c = cos(delta);
    double s = sin(delta);
    double w_s = w_x * c + w_y * s;
    double w_t = -w_x * s + w_y * c;
    return j_g * dw_z - js_minus_jt * w_s * w_t - h * w_t;
}

/* models.gimbal.output_torque */
SGCMG_LAW double output_torque(double h, double delta_rate, double w_z)
{
    return h * (delta_rate + w_z);
}

/* ---------------------------------------------------------------- laws: control/filters.py */

/* control.filters.notch_biquad: b[0..2], a[1..2] of the notch at f0 (Hz), Tustin pre-warped */
SGCMG_LAW void notch_biquad(double f0, double zeta_z, double zeta_p, double ts, double *nb0, double *nb1,
                         double *nb2, double *na1, double *na2)
{
    double w0 = 2.0 * SGCMG_PI * f0;
    double k = w0 / tan(0.5 * w0 * ts);
    double kk = k * k;
    double ww = w0 * w0;
    double den0 = kk + 2.0 * zeta_p * w0 * k + ww;
    double b1 = 2.0 * (ww - kk) / den0;
    *nb0 = (kk + 2.0 * zeta_z * w0 * k + ww) / den0;
    *nb1 = b1;
    *nb2 = (kk - 2.0 * zeta_z * w0 * k + ww) / den0;
    *na1 = b1;
    *na2 = (kk - 2.0 * zeta_p * w0 * k + ww) / den0;
}

/* ---------------------------------------------------------------- plant: sim/plant.py */

/* sim.plant.load_torques: (T_fs, T_fh, T_fp, T_fg) of state x */
static void load_torques(const double *x, const double *p, double *t_fs, double *t_fh, double *t_fp,
                         double *t_fg)
{
    double w_m = x[X_MOTOR_SPEED];
    double w_g = x[X_GIMBAL_RATE];
    if (p[P_DIRECT] == 0.0) {
        double inv_n = p[P_INV_RATIO];
        if (p[P_COMPLIANCE] == 0.0)
            *t_fs = flexspline_torque(x[X_MOTOR_ANGLE] * inv_n - x[X_GIMBAL_ANGLE], w_m * inv_n - w_g,
                                      p[P_K1], p[P_K_ST], p[P_ALPHA], p[P_INV_BAND_TWIST]);
        else if (p[P_COMPLIANCE] == 1.0)
            *t_fs = three_slope_torque(x[X_MOTOR_ANGLE] * inv_n - x[X_GIMBAL_ANGLE],
                                       sat_sign(w_m * inv_n - w_g, p[P_INV_BAND_TWIST]),
                                       p[P_K1], p[P_K2], p[P_K3], p[P_T1], p[P_T2], p[P_H_LOSS]);
        else
            *t_fs = dahl_flexspline_torque(x[X_MOTOR_ANGLE] * inv_n - x[X_GIMBAL_ANGLE], x[X_HYSTERESIS_TORQUE],
                                           p[P_K1]);
        *t_fh = stribeck_torque(w_m, p[P_T_C], p[P_T_S], p[P_INV_W_S], p[P_EPS], p[P_K_VH], p[P_INV_BAND_MOTOR]);
    } else {
        *t_fs = 0.0;
        *t_fh = 0.0;
    }
    *t_fp = coulomb_viscous(w_m, p[P_TFP_C], p[P_TFP_V], p[P_INV_BAND_MOTOR]);
    *t_fg = coulomb_viscous(w_g, p[P_K_C] * p[P_COULOMB_ON], p[P_K_V], p[P_INV_BAND_BEAR]) + x[X_DAHL_TORQUE];
}

/* sim.plant.motor_torque: T_e plus cogging and ripple */
static double motor_torque(const double *x, const double *p, cog_ref ref)
{
    double t_e = electromagnetic_torque(x[X_I_D], x[X_I_Q], p[P_P_N], p[P_PSI_F], p[P_L_D], p[P_L_Q],
                                        p[P_K_TORQUE]);
    double t = t_e + ripple_torque(t_e, x[X_MOTOR_ANGLE], p[P_P_N], p[P_RIPPLE_FRAC], p[P_RIPPLE_ORDER]);
    if (p[P_COG_AMP] != 0.0) {
        double s, c;
        cogging_phase(x[X_MOTOR_ANGLE], ref.theta, ref.s, ref.c, p[P_COG_PERIODS], &s, &c);
        t += p[P_COG_AMP] * s;
    }
    return t;
}

/* sim.plant.cogging_reference */
static cog_ref cogging_reference(const double *x, const double *p)
{
    cog_ref r;
    r.theta = x[X_MOTOR_ANGLE];
    if (p[P_COG_AMP] == 0.0) {
        r.s = 0.0;
        r.c = 1.0;
        return r;
    }
    r.s = sin(p[P_COG_PERIODS] * x[X_MOTOR_ANGLE]);
    r.c = cos(p[P_COG_PERIODS] * x[X_MOTOR_ANGLE]);
    return r;
}

/* sim.plant.advance_reference */
static cog_ref advance_reference(cog_ref ref, const double *x, const double *p)
{
    cog_ref r;
    if (p[P_COG_AMP] == 0.0)
        return cogging_reference(x, p);
    r.theta = x[X_MOTOR_ANGLE];
    cogging_phase(x[X_MOTOR_ANGLE], ref.theta, ref.s, ref.c, p[P_COG_PERIODS], &r.s, &r.c);
    return r;
}

/* sim.plant.drive_accelerations: (motor accel, gimbal accel) rad/s^2 */
static void drive_accelerations(double t_e, double t_fs, double t_fh, double t_fp, double t_fg, double t_gw,
                                double direct, double inv_ratio, double inv_j_m, double inv_j_l, double *dw_m,
                                double *dw_g)
{
    if (direct == 0.0) {
        *dw_m = (t_e - t_fp - t_fh - t_fs * inv_ratio) * inv_j_m;
        *dw_g = (t_fs - t_fg - t_gw) * inv_j_l;
        return;
    }
    *dw_g = (t_e - t_fp - t_fg - t_gw) * inv_j_m;
    *dw_m = *dw_g;
}

/* sim.plant.plant_rhs: the rates k[SGCMG_NX] of state x */
static void plant_rhs(const double *x, double u_d, double u_q, double t_gw, const double *p, cog_ref ref,
                      double *k)
{
    double w_m = x[X_MOTOR_SPEED];
    double di_d, di_q, t_e, t_fs, t_fh, t_fp, t_fg, dt_dahl, dz, dw_m, dw_g;
    current_rates(x[X_I_D], x[X_I_Q], u_d, u_q, p[P_P_N] * w_m, p[P_R_S], p[P_L_D], p[P_L_Q], p[P_INV_LD],
                  p[P_INV_LQ], p[P_PSI_F], &di_d, &di_q);
    t_e = motor_torque(x, p, ref);
    load_torques(x, p, &t_fs, &t_fh, &t_fp, &t_fg);
    dt_dahl = dahl_rate(x[X_DAHL_TORQUE], x[X_GIMBAL_RATE], p[P_INV_K_C], p[P_SIGMA], p[P_LAM]);
    /* The flexspline's Dahl hysteresis: 0 under the other laws (inv_t_h = 0). */
    dz = dahl_rate(x[X_HYSTERESIS_TORQUE], w_m * p[P_INV_RATIO] - x[X_GIMBAL_RATE], p[P_INV_T_H], p[P_SIGMA_H],
                   1.0);
    drive_accelerations(t_e, t_fs, t_fh, t_fp, t_fg, t_gw, p[P_DIRECT], p[P_INV_RATIO], p[P_INV_J_M],
                        p[P_INV_J_L], &dw_m, &dw_g);
    k[X_I_D] = di_d;
    k[X_I_Q] = di_q;
    k[X_DAHL_TORQUE] = dt_dahl;
    k[X_HYSTERESIS_TORQUE] = dz;
    if (p[P_DIRECT] == 0.0) {
        k[X_MOTOR_ANGLE] = w_m;
        k[X_MOTOR_SPEED] = dw_m;
        if (p[P_LOCKED] != 0.0) {
            k[X_GIMBAL_ANGLE] = 0.0;
            k[X_GIMBAL_RATE] = 0.0;
        } else {
            k[X_GIMBAL_ANGLE] = x[X_GIMBAL_RATE];
            k[X_GIMBAL_RATE] = dw_g;
        }
        return;
    }
    if (p[P_LOCKED] != 0.0) {
        k[X_MOTOR_ANGLE] = 0.0;
        k[X_MOTOR_SPEED] = 0.0;
        k[X_GIMBAL_ANGLE] = 0.0;
        k[X_GIMBAL_RATE] = 0.0;
        return;
    }
    k[X_MOTOR_ANGLE] = x[X_GIMBAL_RATE];
    k[X_MOTOR_SPEED] = dw_g;
    k[X_GIMBAL_ANGLE] = x[X_GIMBAL_RATE];
    k[X_GIMBAL_RATE] = dw_g;
}

/* sim.plant.state_is_finite */
static int state_is_finite(const double *x)
{
    int i;
    for (i = 0; i < SGCMG_NX; i++)
        if (!isfinite(x[i]))
            return 0;
    return 1;
}

/* ---------------------------------------------------------------- integrators: sim/integrators.py */

/* sim.integrators._axpy: y = x + h*k */
static void axpy(const double *x, const double *k, double h, double *y)
{
    int i;
    for (i = 0; i < SGCMG_NX; i++)
        y[i] = x[i] + h * k[i];
}

/* sim.integrators.rk4_step (rk4_scheme with _rk4_sum): x advanced in place by one step h */
static void rk4_step(double *x, double u_d, double u_q, double t_gw, const double *p, double h, cog_ref ref)
{
    double k1[SGCMG_NX], k2[SGCMG_NX], k3[SGCMG_NX], k4[SGCMG_NX], y[SGCMG_NX];
    double h6 = h / 6.0;
    int i;
    plant_rhs(x, u_d, u_q, t_gw, p, ref, k1);
    axpy(x, k1, 0.5 * h, y);
    plant_rhs(y, u_d, u_q, t_gw, p, ref, k2);
    axpy(x, k2, 0.5 * h, y);
    plant_rhs(y, u_d, u_q, t_gw, p, ref, k3);
    axpy(x, k3, h, y);
    plant_rhs(y, u_d, u_q, t_gw, p, ref, k4);
    for (i = 0; i < SGCMG_NX; i++)
        x[i] = x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
}

/* sim.integrators.heun_step: x advanced in place by one step h */
static void heun_step(double *x, double u_d, double u_q, double t_gw, const double *p, double h, cog_ref ref)
{
    double k1[SGCMG_NX], k2[SGCMG_NX], y[SGCMG_NX];
    double hh = 0.5 * h;
    int i;
    plant_rhs(x, u_d, u_q, t_gw, p, ref, k1);
    axpy(x, k1, h, y);
    plant_rhs(y, u_d, u_q, t_gw, p, ref, k2);
    for (i = 0; i < SGCMG_NX; i++)
        x[i] = x[i] + hh * (k1[i] + k2[i]);
}

/* sim.integrators.advance_tick: substeps steps of the method over one tick; returns the carried reference */
static cog_ref advance_tick(double *x, double u_d, double u_q, double t_gw, const double *p, cog_ref ref)
{
    int substeps = (int)p[P_SUBSTEPS];
    double h = p[P_DT] / substeps;
    int i;
    for (i = 0; i < substeps; i++) {
        if (p[P_METHOD] == 4.0)
            rk4_step(x, u_d, u_q, t_gw, p, h, ref);
        else
            heun_step(x, u_d, u_q, t_gw, p, h, ref);
        ref = advance_reference(ref, x, p);
    }
    return ref;
}

/* ---------------------------------------------------------------- feedforward: sim/feedforward.py */

/* sim.feedforward.ADAPT_MIN_COGGING_HZ */
#define ADAPT_MIN_COGGING_HZ 2.0

/* sim.feedforward.dahl_at_command */
static double dahl_at_command(double z, double cmd, double ts, const double *p)
{
    return dahl_after(z, cmd, ts, p[P_K_C], p[P_INV_K_C], p[P_SIGMA], p[P_LAM]);
}

/* sim.feedforward.bearing_torque_at_command */
static double bearing_torque_at_command(double cmd, double z, const double *p)
{
    return coulomb_viscous(cmd, p[P_K_C] * p[P_COULOMB_ON], p[P_K_V], p[P_INV_BAND_BEAR]) + z;
}

/* sim.feedforward.gimbal_torque_at_command */
static double gimbal_torque_at_command(double cmd, double z, const double *c, const double *p)
{
    return bearing_torque_at_command(cmd, z, p) + c[C_T_GW];
}

/* sim.feedforward.expected_twist */
static double expected_twist(double cmd, double *c, const double *p, double ts)
{
    double z = (p[P_FF_LEAD] != 0.0) ? c[C_DAHL_LEAD] : c[C_DAHL_CMD];
    double t = gimbal_torque_at_command(cmd, z, c, p);
    double d;
    if (p[P_TWIST_HYST] == 0.0)
        return p[P_FF_TWIST] * t / p[P_K1];
    d = twist_under_torque(c[C_TWIST_MODEL], t, ts, p[P_K1], p[P_K_ST], p[P_ALPHA], p[P_INV_BAND_TWIST]);
    c[C_TWIST_MODEL] = d;
    return p[P_FF_TWIST] * d;
}

/* sim.feedforward.adapt_cogging: one LMS step of the cogging coefficients */
static void adapt_cogging(double *c, const double *x, const double *p, double w_enc)
{
    double d = c[C_DOB_EST];
    double angle, phase, e;
    c[C_DOB_SLOW] += p[P_COG_HP_A] * (d - c[C_DOB_SLOW]);
    if (fabs(p[P_COG_PERIODS] * w_enc) < 2.0 * SGCMG_PI * ADAPT_MIN_COGGING_HZ)
        return;
    angle = (p[P_DIRECT] == 0.0) ? quantise(x[X_MOTOR_ANGLE], p[P_LSB_M]) : quantise(x[X_GIMBAL_ANGLE], p[P_LSB_G]);
    phase = p[P_COG_PERIODS] * (angle - p[P_COG_OBS_LAG] * w_enc);
    e = 2.0 * p[P_COG_MU] * (d - c[C_DOB_SLOW]);
    c[C_COG_A_S] -= e * sin(phase);
    c[C_COG_A_C] -= e * cos(phase);
}

/* sim.feedforward.feedforward_current: friction at the command and cogging at the encoder angle, A */
static double feedforward_current(const double *x, const double *c, const double *p, double cmd, double w_enc)
{
    double i_ff = 0.0;
    if (p[P_FF_FRIC] != 0.0) {
        double w = p[P_RATIO] * cmd;
        double t = coulomb_viscous(w, p[P_TFP_C], p[P_TFP_V], p[P_INV_BAND_MOTOR]);
        if (p[P_DIRECT] == 0.0)
            t += stribeck_torque(w, p[P_T_C], p[P_T_S], p[P_INV_W_S], p[P_EPS], p[P_K_VH], p[P_INV_BAND_MOTOR]);
        t += bearing_torque_at_command(cmd, c[C_DAHL_CMD], p) * p[P_INV_RATIO];
        i_ff += p[P_FF_FRIC] * t * p[P_INV_K_T];
    }
    if (p[P_FF_COG] != 0.0 && p[P_COG_AMP] != 0.0) {
        double angle = (p[P_DIRECT] == 0.0) ? quantise(x[X_MOTOR_ANGLE], p[P_LSB_M])
                                            : quantise(x[X_GIMBAL_ANGLE], p[P_LSB_G]);
        double phase = p[P_COG_PERIODS] * (angle + p[P_FF_COG_LEAD] * w_enc);
        i_ff -= (c[C_COG_A_S] * sin(phase) + c[C_COG_A_C] * cos(phase)) * p[P_INV_K_T];
    }
    return i_ff;
}

/* sim.feedforward.start_lost_motion */
static void start_lost_motion(double *c, const double *p, double cmd)
{
    c[C_CMD_LAST] = cmd;
    c[C_DAHL_LEAD] = c[C_DAHL_CMD];
    c[C_TWIST_MODEL] = gimbal_torque_at_command(cmd, c[C_DAHL_CMD], c, p) / p[P_K1];
    c[C_TWIST_FF_PREV] = expected_twist(cmd, c, p, 0.0);
}

/* sim.feedforward.lost_motion_reference: twist part of the motor-speed reference, rad/s */
static double lost_motion_reference(double *c, const double *p, double cmd, double ts)
{
    double cmd_ff = cmd;
    double step, step_max, w;
    if (p[P_FF_LEAD] != 0.0) {
        cmd_ff = cmd + p[P_FF_LEAD] * (cmd - c[C_CMD_LAST]) * p[P_INV_TS];
        c[C_CMD_LAST] = cmd;
        c[C_DAHL_LEAD] = dahl_at_command(c[C_DAHL_LEAD], cmd_ff, ts, p);
    }
    step = expected_twist(cmd_ff, c, p, ts) - c[C_TWIST_FF_PREV];
    step_max = p[P_TWIST_STEP_MAX];
    if (step_max != 0.0 && fabs(step) > step_max)
        step = (step > 0.0) ? step_max : -step_max;
    c[C_TWIST_FF_PREV] += step;
    w = p[P_RATIO] * step * p[P_INV_TS];
    if (step_max == 0.0)
        return w;
    c[C_TWIST_I_FF] = (w - c[C_TWIST_W_PREV]) * p[P_INV_TS] * p[P_INV_K_T] / p[P_INV_J_M];
    c[C_TWIST_W_SEEN] += p[P_LPF_A] * (c[C_TWIST_W_PREV] - c[C_TWIST_W_SEEN]);
    c[C_TWIST_W_PREV] = w;
    return c[C_TWIST_W_SEEN];
}

/* ---------------------------------------------------------------- controllers: sim/controllers.py */

/* sim.controllers.schedule_lookup: notch centre (Hz) at load torque |v| */
SGCMG_LAW double schedule_lookup(double v, const double *p)
{
    double a = fabs(v);
    int i;
    if (a <= p[SGCMG_NS_T_INDEX[0]])
        return p[SGCMG_NS_F_INDEX[0]];
    for (i = 1; i < SGCMG_NS_POINTS; i++) {
        double t_i = p[SGCMG_NS_T_INDEX[i]];
        if (a < t_i) {
            double t_lo = p[SGCMG_NS_T_INDEX[i - 1]];
            double f_lo = p[SGCMG_NS_F_INDEX[i - 1]];
            double w = (a - t_lo) / (t_i - t_lo);
            return f_lo + w * (p[SGCMG_NS_F_INDEX[i]] - f_lo);
        }
    }
    return p[SGCMG_NS_F_INDEX[SGCMG_NS_POINTS - 1]];
}

/* sim.controllers.disturbance_observer: motor-side disturbance estimate, N m */
static double disturbance_observer(double *c, const double *x, const double *p, double ts)
{
    double angle, r, i_fb, d_raw, d;
    if (p[P_DIRECT] == 0.0)
        angle = quantise(x[X_MOTOR_ANGLE], p[P_LSB_M]);
    else
        angle = quantise(x[X_GIMBAL_ANGLE], p[P_LSB_G]);
    r = (angle - c[C_DOB_ANGLE_PREV]) / ts;
    c[C_DOB_ANGLE_PREV] = angle;
    /* The feedforward current is left out: the observer is to estimate what it does not cancel. */
    i_fb = c[C_IQ_REF] - c[C_IFF] + c[C_IQ_PREV] - c[C_IFF_PREV];
    d_raw = p[P_DOB_KT] * 0.5 * i_fb - p[P_DOB_J_TS] * (r - c[C_DOB_RAW_PREV]);
    c[C_DOB_RAW_PREV] = r;
    d = c[C_DOB_EST] + p[P_DOB_A] * (d_raw - c[C_DOB_EST]);
    c[C_DOB_EST] = d;
    return d;
}

/* sim.controllers._limit_current: i_q* limited to +-i_lim, conditional integration */
static double limit_current(double *c, const double *p, double y, double err)
{
    double ts = p[P_DT] * p[P_SPEED_DIV];
    double i_lim = p[P_I_LIM];
    if (y > i_lim || y < -i_lim) {
        y = (y > 0.0) ? i_lim : -i_lim;
        c[C_CUR_SAT_SAMPLES] += 1.0;
        /* Stop integrating in the direction that deepens saturation. */
        if (err * y > 0.0)
            c[C_INT_CLAMP_SAMPLES] += 1.0;
        else
            c[C_SPEED_INT] += p[P_SPD_KI] * ts * err;
    } else {
        c[C_SPEED_INT] += p[P_SPD_KI] * ts * err;
    }
    return y;
}

/* sim.controllers.outer_rate_error: gimbal-rate error of the dual feedback's outer loop, rad/s */
static double outer_rate_error(double *c, const double *x, const double *p, double cmd, double ts)
{
    double angle = quantise(x[X_GIMBAL_ANGLE], p[P_LSB_G]);
    double raw = (angle - c[C_OUTER_ANGLE_PREV]) / ts;
    c[C_OUTER_ANGLE_PREV] = angle;
    return cmd - raw;
}

/* sim.controllers.speed_loop: one speed-loop sample */
static void speed_loop(double *c, const double *x, const double *p, double cmd, double inj)
{
    double n = p[P_RATIO];
    double ts = p[P_DT] * p[P_SPEED_DIV];
    double angle, scale, raw, rate, w_ref, e_o, err, u, y, i_ff, band;
    double nb0, nb1, nb2, na1, na2;
    int twist_ff, stuck;
    if (p[P_GIMBAL_FEEDBACK] == 0.0) {
        angle = quantise(x[X_MOTOR_ANGLE], p[P_LSB_M]);
        scale = 1.0;
    } else {
        angle = quantise(x[X_GIMBAL_ANGLE], p[P_LSB_G]);
        scale = n;
    }
    raw = (angle - c[C_ENC_PREV]) / ts * scale;
    c[C_ENC_PREV] = angle;
    rate = c[C_RATE_EST] + p[P_LPF_A] * (raw - c[C_RATE_EST]);
    c[C_RATE_EST] = rate;
    if (p[P_TORQUE_MODE] != 0.0) {
        y = cmd + inj;
        if (y > p[P_I_LIM] || y < -p[P_I_LIM]) {
            y = (y > 0.0) ? p[P_I_LIM] : -p[P_I_LIM];
            c[C_CUR_SAT_SAMPLES] += 1.0;
        }
        c[C_IQ_PREV] = c[C_IQ_REF];
        c[C_IQ_REF] = y;
        return;
    }
    w_ref = n * cmd;
    e_o = 0.0;
    if (p[P_DUAL] != 0.0) {
        e_o = outer_rate_error(c, x, p, cmd, ts);
        w_ref += n * c[C_OUTER_INT];
    }
    twist_ff = p[P_FF_TWIST] != 0.0;
    if (twist_ff && c[C_FF_STARTED] == 0.0) {
        c[C_FF_STARTED] = 1.0;
        start_lost_motion(c, p, cmd);
    }
    if (twist_ff || p[P_FF_FRIC] != 0.0)
        c[C_DAHL_CMD] = dahl_at_command(c[C_DAHL_CMD], cmd, ts, p);
    if (twist_ff)
        w_ref += lost_motion_reference(c, p, cmd, ts);
    err = w_ref - rate;
    u = p[P_SPD_KP] * err + c[C_SPEED_INT];
    nb0 = p[P_NB0];
    nb1 = p[P_NB1];
    nb2 = p[P_NB2];
    na1 = p[P_NA1];
    na2 = p[P_NA2];
    if (p[P_DOB_EST_ON] != 0.0) {
        double d_hat = disturbance_observer(c, x, p, ts);
        if (p[P_DOB_ON] != 0.0)
            u += p[P_DOB_GAIN] * d_hat;
        if (p[P_NS_ON] != 0.0) {
            /* Flexspline torque: what the observer sees beyond the nominal motor and mesh friction, times N. */
            double t_f = (stribeck_torque(rate, p[P_T_C], p[P_T_S], p[P_INV_W_S], p[P_EPS], p[P_K_VH],
                                          p[P_INV_BAND_MOTOR])
                          + coulomb_viscous(rate, p[P_TFP_C], p[P_TFP_V], p[P_INV_BAND_MOTOR]));
            /* d_hat leaves out what the feedforward cancels; the load estimate needs the whole disturbance. */
            double d_all = d_hat + p[P_DOB_KT] * 0.5 * (c[C_IFF] + c[C_IFF_PREV]);
            double load = c[C_LOAD_EST] + p[P_NS_LOAD_A] * (n * (d_all - t_f) - c[C_LOAD_EST]);
            double f0;
            c[C_LOAD_EST] = load;
            f0 = schedule_lookup(load, p);
            c[C_NOTCH_F0] = f0;
            notch_biquad(f0, p[P_NS_ZZ], p[P_NS_ZP], ts, &nb0, &nb1, &nb2, &na1, &na2);
        }
    }
    /* Notch as a transposed direct-form-II biquad (identity when off). */
    y = nb0 * u + c[C_NOTCH_S1];
    c[C_NOTCH_S1] = nb1 * u - na1 * y + c[C_NOTCH_S2];
    c[C_NOTCH_S2] = nb2 * u - na2 * y;
    if (inj != 0.0)
        y += inj;
    if (p[P_COG_MU] != 0.0)
        adapt_cogging(c, x, p, raw);
    i_ff = 0.0;
    if (p[P_FF_FRIC] != 0.0 || p[P_FF_COG] != 0.0) {
        i_ff = feedforward_current(x, c, p, cmd, raw);
        y += i_ff;
    }
    if (twist_ff && p[P_TWIST_STEP_MAX] != 0.0)
        /* Kept out of i_ff: it accelerates the motor inertia and cancels no disturbance. */
        y += c[C_TWIST_I_FF];
    y = limit_current(c, p, y, err);
    if (p[P_DUAL] != 0.0 && -p[P_I_LIM] < y && y < p[P_I_LIM])
        c[C_OUTER_INT] += p[P_OUTER_KI] * ts * e_o;
    c[C_IQ_PREV] = c[C_IQ_REF];
    c[C_IQ_REF] = y;
    c[C_IFF_PREV] = c[C_IFF];
    c[C_IFF] = i_ff;
    /* Stick bookkeeping: the gimbal nearly at rest while commanded to move. */
    band = 1.0 / p[P_INV_BAND_BEAR];
    stuck = fabs(x[X_GIMBAL_RATE]) < band && fabs(cmd) > 10.0 * band;
    if (stuck) {
        c[C_STICK_SAMPLES] += 1.0;
        if (c[C_STUCK] == 0.0)
            c[C_STICK_EVENTS] += 1.0;
    }
    c[C_STUCK] = stuck ? 1.0 : 0.0;
}

/* models.sensors: SplitMix64's finaliser (Steele, Lea & Flood, OOPSLA 2014), wrapping unsigned arithmetic */
#define SPLITMIX_GOLDEN UINT64_C(0x9E3779B97F4A7C15)
static uint64_t mix64(uint64_t z)
{
    z = (z ^ (z >> 30)) * UINT64_C(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94D049BB133111EB);
    return z ^ (z >> 31);
}

/* models.sensors._unit_uniform: the top 53 bits as a uniform number in (0, 1) */
static double unit_uniform(uint64_t z)
{
    return ((double)(z >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}

/* models.sensors.counter_normal: the counter-th standard normal sample of stream key (Box–Muller) */
SGCMG_LAW double counter_normal(double key, int64_t counter)
{
    uint64_t start = mix64((uint64_t)key + SPLITMIX_GOLDEN);
    uint64_t z = start + (uint64_t)(2 * counter + 1) * SPLITMIX_GOLDEN;
    double u1 = unit_uniform(mix64(z));
    double u2 = unit_uniform(mix64(z + SPLITMIX_GOLDEN));
    return sqrt(-2.0 * log(u1)) * cos(2.0 * 3.141592653589793 * u2);
}

/* sim.controllers.current_loop: dq PI with decoupling and the SVPWM voltage limit, on the measured i_q */
static void current_loop(double *c, const double *x, const double *p, int64_t tick)
{
    double dt = p[P_DT];
    double w_e = p[P_P_N] * x[X_MOTOR_SPEED];
    double i_q = p[P_I_Q_SENSOR_GAIN] * x[X_I_Q] + p[P_I_Q_SENSOR_OFFSET];  /* what the loop's sensor reads */
    if (p[P_I_Q_SENSOR_NOISE] != 0.0)
        i_q += p[P_I_Q_SENSOR_NOISE] * counter_normal(p[P_NOISE_KEY], tick);
    double e_d = -x[X_I_D];
    double e_q = c[C_IQ_REF] - i_q;
    double u_d = p[P_CUR_KP] * e_d + c[C_INT_D] - w_e * p[P_L_Q] * i_q;
    double u_q = p[P_CUR_KP] * e_q + c[C_INT_Q] + w_e * (p[P_L_D] * x[X_I_D] + p[P_PSI_F]);
    double mag2 = u_d * u_d + u_q * u_q;
    double v_lim = p[P_V_LIM];
    if (mag2 > v_lim * v_lim) {
        double s = v_lim / sqrt(mag2);
        u_d *= s;
        u_q *= s;
        c[C_VOLT_SAT_TICKS] += 1.0;
    } else {
        c[C_INT_D] += p[P_CUR_KI] * dt * e_d;
        c[C_INT_Q] += p[P_CUR_KI] * dt * e_q;
    }
    c[C_U_D] = u_d;
    c[C_U_Q] = u_q;
}

/* ---------------------------------------------------------------- the servo period: sim/kernel.py */

/* sim.kernel.save_sample: the signals of state x at time t into o */
static void save_sample(double *o, const double *x, const double *c, const double *p, double t, cog_ref ref)
{
    double t_fs, t_fh, t_fp, t_fg;
    load_torques(x, p, &t_fs, &t_fh, &t_fp, &t_fg);
    o[S_T] = t;
    o[S_GIMBAL_RATE_CMD] = c[C_CMD];
    o[S_GIMBAL_RATE] = x[X_GIMBAL_RATE];
    o[S_GIMBAL_ANGLE] = x[X_GIMBAL_ANGLE];
    o[S_MOTOR_SPEED] = x[X_MOTOR_SPEED];
    o[S_MOTOR_ANGLE] = x[X_MOTOR_ANGLE];
    o[S_I_D] = x[X_I_D];
    o[S_I_Q] = x[X_I_Q];
    o[S_U_D] = c[C_U_D];
    o[S_U_Q] = c[C_U_Q];
    o[S_TORQUE_EM] = motor_torque(x, p, ref);
    o[S_FLEXSPLINE_TORQUE] = t_fs;
    o[S_TWIST] = (p[P_DIRECT] == 0.0) ? x[X_MOTOR_ANGLE] * p[P_INV_RATIO] - x[X_GIMBAL_ANGLE] : 0.0;
    o[S_BEARING_FRICTION] = t_fg;
    o[S_MESH_FRICTION] = t_fh;
    o[S_DAHL_TORQUE] = x[X_DAHL_TORQUE];
    o[S_OUTPUT_TORQUE] = output_torque(p[P_H], x[X_GIMBAL_RATE], c[C_W_Z]);
    o[S_IQ_REF] = c[C_IQ_REF];
    o[S_RATE_ESTIMATE] = c[C_RATE_EST] * p[P_INV_RATIO];
    o[S_MOTOR_FRICTION] = t_fp;
    o[S_BASE_TORQUE] = c[C_T_GW];
    o[S_DISTURBANCE_ESTIMATE] = c[C_DOB_EST];
    o[S_LOAD_TORQUE_ESTIMATE] = c[C_LOAD_EST];
    o[S_NOTCH_FREQUENCY] = c[C_NOTCH_F0];
    o[S_COGGING_ESTIMATE] = hypot(c[C_COG_A_S], c[C_COG_A_C]);
    o[S_HYSTERESIS_TORQUE] = x[X_HYSTERESIS_TORQUE];
}

/* sim.kernel.hold_inputs: the command and, when coupled, T_gw and w_z held over the speed period */
static void hold_inputs(double *c, const double *x, const double *p, double cmd, int coupled, double w_x,
                        double w_y, double w_z, double dw_z)
{
    c[C_CMD] = cmd;
    if (coupled) {
        c[C_T_GW] = p[P_COUPLING] * base_coupling_torque(x[X_GIMBAL_ANGLE], w_x, w_y, dw_z, p[P_J_G],
                                                         p[P_JS_MINUS_JT], p[P_H]);
        c[C_W_Z] = w_z;
    }
}

/* sim.kernel.servo_period: one speed period, or the part of it from tick to tick + n.  x and ref are
   updated in place (on a stop, to the state and reference the Python function returns); returns 0 on a stop. */
static int servo_period(double *c, double *x, const double *p, cog_ref *ref, int64_t tick, int64_t n, double cmd,
                        int coupled, double w_x, double w_y, double w_z, double dw_z, double inj, int64_t save_div,
                        int64_t *to_save, double *out, int64_t *n_saved, int64_t *status)
{
    int64_t speed_div = (int64_t)p[P_SPEED_DIV];
    double x_start[SGCMG_NX];
    int64_t k;
    if (tick % speed_div == 0) {
        int finite;
        hold_inputs(c, x, p, cmd, coupled, w_x, w_y, w_z, dw_z);
        finite = state_is_finite(x);
        if (!finite || fabs(x[X_I_D]) > p[P_I_BOUND] || fabs(x[X_I_Q]) > p[P_I_BOUND]) {
            status[0] = finite ? SGCMG_STATUS_BOUND : SGCMG_STATUS_NONFINITE;
            status[1] = tick;
            status[2] = tick;
            return 0;
        }
        if ((tick / speed_div) % ANCHOR_SPEED_SAMPLES == 0) /* counted from the run's start */
            *ref = cogging_reference(x, p);
        speed_loop(c, x, p, cmd, inj);
    }
    memcpy(x_start, x, sizeof x_start);
    for (k = 0; k < n; k++) {
        current_loop(c, x, p, tick + k);
        if (*to_save == 0) {
            *to_save = save_div;
            save_sample(out + (*n_saved) * SGCMG_NS, x, c, p, (double)(tick + k) * p[P_DT], *ref);
            *n_saved += 1;
        }
        *to_save -= 1;
        *ref = advance_tick(x, c[C_U_D], c[C_U_Q], c[C_T_GW], p, *ref);
    }
    if (!state_is_finite(x)) {
        /* The state reported is the call's start, which was finite. */
        status[0] = SGCMG_STATUS_NONFINITE;
        status[1] = tick + n;
        status[2] = tick;
        memcpy(x, x_start, sizeof x_start);
        return 0;
    }
    return 1;
}

/* sim.kernel.run_case */
int sgcmg_run_case(const double *p_row, double *xs, double *c, const double *cmd, const double *base,
                   const double *inj, int64_t n_ticks, double *out, int64_t *status)
{
    /* A private copy of the packed row, as the Python kernel's packed tuple: the compiler then knows
       that no store to c, x or out changes a parameter, and keeps them out of memory round trips. */
    double p[SGCMG_NP];
    int64_t speed_div = (int64_t)p_row[P_SPEED_DIV];
    int64_t save_div = (int64_t)p_row[P_SAVE_DIV];
    int moving_base = base != NULL;
    int injecting = inj != NULL;
    int64_t tick0 = (int64_t)c[C_TICK];
    double x[SGCMG_NX];
    cog_ref ref;
    int64_t to_save = (save_div - tick0 % save_div) % save_div; /* ticks until the next saved sample */
    int64_t n_saved = 0;
    int64_t done = 0;
    int64_t j = 0; /* speed sample within the chunk */
    memcpy(p, p_row, sizeof p);
    memcpy(x, xs, sizeof x);
    ref.theta = c[C_COG_REF_THETA];
    ref.s = c[C_COG_REF_SIN];
    ref.c = c[C_COG_REF_COS];
    while (done < n_ticks) {
        int64_t tick = tick0 + done;
        int64_t n = speed_div - tick % speed_div;
        double u = 0.0, w_x = 0.0, w_y = 0.0, w_z = 0.0, dw_z = 0.0, i_inj = 0.0;
        if (n_ticks - done < n)
            n = n_ticks - done;
        if (tick % speed_div == 0) {
            u = cmd[j];
            if (moving_base) {
                w_x = base[4 * j];
                w_y = base[4 * j + 1];
                w_z = base[4 * j + 2];
                dw_z = base[4 * j + 3];
            }
            if (injecting)
                i_inj = inj[j];
            j += 1;
        }
        if (!servo_period(c, x, p, &ref, tick, n, u, moving_base, w_x, w_y, w_z, dw_z, i_inj, save_div, &to_save,
                          out, &n_saved, status)) {
            done = status[1] - tick0;
            break;
        }
        done += n;
    }
    memcpy(xs, x, sizeof x);
    c[C_COG_REF_THETA] = ref.theta;
    c[C_COG_REF_SIN] = ref.s;
    c[C_COG_REF_COS] = ref.c;
    c[C_TICK] = (double)(tick0 + done);
    return (int)status[0];
}

/* sim.stepper._signals_at */
void sgcmg_signals(const double *p, const double *xs, const double *c, double *o)
{
    cog_ref ref;
    ref.theta = c[C_COG_REF_THETA];
    ref.s = c[C_COG_REF_SIN];
    ref.c = c[C_COG_REF_COS];
    save_sample(o, xs, c, p, c[C_TICK] * p[P_DT], ref);
}

/* sim.stepper._hold_inputs_at */
void sgcmg_hold_inputs(const double *p, const double *xs, double *c, double cmd, double w_x, double w_y,
                       double w_z, double dw_z)
{
    hold_inputs(c, xs, p, cmd, 1, w_x, w_y, w_z, dw_z);
}

/* sim.array_kernel.gimbal_accelerations */
void sgcmg_gimbal_accelerations(const double *p, const double *o, double *gimbal_accel, double *motor_accel)
{
    drive_accelerations(o[S_TORQUE_EM], o[S_FLEXSPLINE_TORQUE], o[S_MESH_FRICTION], o[S_MOTOR_FRICTION],
                        o[S_BEARING_FRICTION], o[S_BASE_TORQUE], p[P_DIRECT], p[P_INV_RATIO], p[P_INV_J_M],
                        p[P_INV_J_L], motor_accel, gimbal_accel);
}

static int refuse(char *why, int n, const char *reason)
{
    if (why != NULL && n > 0) {
        size_t len = strlen(reason);
        if (len > (size_t)(n - 1))
            len = (size_t)(n - 1);
        memcpy(why, reason, len);
        why[len] = '\0';
    }
    return 0;
}

/* Every option of sgcmg.sim.pack is ported; what is refused is a code that pack_params never writes. */
int sgcmg_supported(const double *p, char *why, int n)
{
    if (p[P_METHOD] != 4.0 && p[P_METHOD] != 2.0)
        return refuse(why, n, "solver.method: packed code is neither 4 (rk4) nor 2 (heun)");
    if (p[P_COMPLIANCE] != 0.0 && p[P_COMPLIANCE] != 1.0 && p[P_COMPLIANCE] != 2.0)
        return refuse(why, n, "harmonic_drive.compliance_model: packed code is not 0, 1 or 2");
    if (!(p[P_SPEED_DIV] >= 1.0) || p[P_SPEED_DIV] != floor(p[P_SPEED_DIV]))
        return refuse(why, n, "speed_div: not a whole number of ticks >= 1");
    if (!(p[P_SAVE_DIV] >= 1.0) || p[P_SAVE_DIV] != floor(p[P_SAVE_DIV]))
        return refuse(why, n, "save_div: not a whole number of ticks >= 1");
    if (!(p[P_SUBSTEPS] >= 1.0) || p[P_SUBSTEPS] != floor(p[P_SUBSTEPS]))
        return refuse(why, n, "solver.substeps: not a whole number >= 1");
    if (why != NULL && n > 0)
        why[0] = '\0';
    return 1;
}
