/* Batch entry point of a model's host library (compiled beside its generated C by
 * epahrs.codegen.build, not part of it): the rule of `epahrs run` over n samples with
 * times t (s, double), each through the same epahrs_update (epahrs_update_imu without a
 * magnetometer reading) / epahrs_propagate as the per-sample path, so the results are
 * the same bit for bit. A sample is updated; if that is refused, bridged by the gyro
 * (epahrs_propagate); if that is refused too, skipped, the estimate carried forward. dt is the time since the last accepted
 * sample, *t_last (in and out, so a log can be processed in pieces). Arrays are
 * row-major: n rows of 3 (gyr, acc, mag; a magnetometer row of three NaN is a sample
 * without one, mag NULL), out x n rows of EPAHRS_NX and sig (unless
 * NULL) n rows of EPAHRS_NS, the signals. outcome[k]: 0 updated, 1 bridged, 2 skipped.
 * Returns the number of bad samples. */
#include "epahrs.h"

#include <string.h>

/* The size of the state's array of constants, for the ctypes driver's struct. */
long epahrs_batch_nc(void);
long epahrs_batch_nc(void) {
    return (long)(sizeof(((epahrs_state *)0)->c) / sizeof(epahrs_real));
}

long epahrs_batch_log(epahrs_state *s, const epahrs_config *c, long n, const double *t, const epahrs_real *gyr,
                      const epahrs_real *acc, const epahrs_real *mag, double *t_last, epahrs_real *x,
                      epahrs_real *sig, signed char *outcome);
long epahrs_batch_log(epahrs_state *s, const epahrs_config *c, long n, const double *t, const epahrs_real *gyr,
                      const epahrs_real *acc, const epahrs_real *mag, double *t_last, epahrs_real *x,
                      epahrs_real *sig, signed char *outcome) {
    long k, bad = 0;
    for (k = 0; k < n; ++k) {
        epahrs_real dt = (epahrs_real)(t[k] - *t_last);
        const epahrs_real *m = mag + 3 * k;
        if (m[0] != m[0] && m[1] != m[1] && m[2] != m[2]) m = NULL; /* three NaN: no magnetometer reading */
        outcome[k] = 0;
        if ((m ? epahrs_update(s, c, gyr + 3 * k, acc + 3 * k, m, dt)
               : epahrs_update_imu(s, c, gyr + 3 * k, acc + 3 * k, dt)) != EPAHRS_OK) {
            outcome[k] = epahrs_propagate(s, c, gyr + 3 * k, dt) == EPAHRS_OK ? 1 : 2;
            bad++;
        }
        if (outcome[k] != 2) *t_last = t[k];
        memcpy(x + (size_t)EPAHRS_NX * (size_t)k, s->x, sizeof s->x);
        if (sig) memcpy(sig + (size_t)EPAHRS_NS * (size_t)k, s->s, EPAHRS_NS * sizeof *s->s);
    }
    return bad;
}

/* The outputs (EPAHRS_OUTPUTS, each by its getter) at n estimates x (rows of EPAHRS_NX)
 * with the field h: rows of EPAHRS_NOUT into out, the outputs in their order. */
long epahrs_batch_outputs(const epahrs_config *c, const epahrs_real *h, long n, const epahrs_real *x,
                          epahrs_real *out);
long epahrs_batch_outputs(const epahrs_config *c, const epahrs_real *h, long n, const epahrs_real *x,
                          epahrs_real *out) {
    epahrs_state s;
    long k;
    size_t at;
    memset(&s, 0, sizeof s);
    memcpy(s.h, h, sizeof s.h);
    for (k = 0; k < n; ++k) {
        memcpy(s.x, x + (size_t)EPAHRS_NX * (size_t)k, sizeof s.x);
        at = (size_t)EPAHRS_NOUT * (size_t)k;
#define EPAHRS_GET(name, size) epahrs_get_##name(&s, c, out + at); at += size;
        EPAHRS_OUTPUTS(EPAHRS_GET)
#undef EPAHRS_GET
    }
    (void)c, (void)out, (void)at;
    return n;
}
