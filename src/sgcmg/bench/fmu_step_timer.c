/* Times each fmi2DoStep of a native unit, called directly from C: `sgcmg bench`'s fmu figures.
 * Usage: fmu_step_timer LIBRARY GUID VR_CMD STEP N_STEPS OUT.bin
 * Loads the unit's binary, instantiates it, and for each of N_STEPS steps of STEP seconds sets the command
 * (the seed sine, 10*sin(pi*t/5) deg/s at the step's start tick) and times fmi2DoStep with the monotonic
 * clock; writes the N_STEPS durations (s, float64) to OUT.bin. */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define PI 3.14159265358979323846

#include "fmi2_abi.h"

typedef fmi2Component (*instantiate_t)(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,
                                       fmi2Boolean, fmi2Boolean);
typedef fmi2Status (*setup_t)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
typedef fmi2Status (*mode_t_)(fmi2Component);
typedef fmi2Status (*set_real_t)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Real[]);
typedef fmi2Status (*do_step_t)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
typedef void (*free_t)(fmi2Component);

static void quiet(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e, (void)n, (void)s, (void)c, (void)m;
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc != 7) {
        fprintf(stderr, "usage: %s LIBRARY GUID VR_CMD STEP N_STEPS OUT.bin\n", argv[0]);
        return 2;
    }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "%s\n", dlerror());
        return 1;
    }
    instantiate_t instantiate = (instantiate_t)dlsym(lib, "fmi2Instantiate");
    setup_t setup = (setup_t)dlsym(lib, "fmi2SetupExperiment");
    mode_t_ enter = (mode_t_)dlsym(lib, "fmi2EnterInitializationMode");
    mode_t_ leave = (mode_t_)dlsym(lib, "fmi2ExitInitializationMode");
    set_real_t set_real = (set_real_t)dlsym(lib, "fmi2SetReal");
    do_step_t do_step = (do_step_t)dlsym(lib, "fmi2DoStep");
    free_t free_instance = (free_t)dlsym(lib, "fmi2FreeInstance");
    fmi2CallbackFunctions callbacks = {quiet, calloc, free, NULL, NULL};
    fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[3]);
    double step = atof(argv[4]);
    long n = atol(argv[5]);
    double *times = malloc((size_t)n * sizeof(double));
    fmi2Component unit = instantiate("timer", fmi2CoSimulation, argv[2], "", &callbacks, fmi2False, fmi2False);
    if (unit == NULL || times == NULL) return 1;
    setup(unit, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    enter(unit);
    leave(unit);
    const double rate = 10.0 * PI / 180.0;
    for (long k = 0; k < n; k++) {
        double cmd = rate * sin(PI * ((double)k * step) / 5.0);
        set_real(unit, &vr, 1, &cmd);
        double t0 = now();
        fmi2Status status = do_step(unit, (double)k * step, step, fmi2True);
        times[k] = now() - t0;
        if (status != fmi2OK) {
            fprintf(stderr, "fmi2DoStep returned %d at step %ld\n", (int)status, k);
            return 1;
        }
    }
    free_instance(unit);
    FILE *out = fopen(argv[6], "wb");
    if (out == NULL || fwrite(times, sizeof(double), (size_t)n, out) != (size_t)n) return 1;
    fclose(out);
    return 0;
}
