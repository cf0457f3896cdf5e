/* Batch entry points of the host library (compiled beside the generated C by
 * epahrs.codegen.loader, not part of generated_c/): whole arrays in one call, each
 * sample through the same epahrs_update / epahrs_propagate as the per-sample path, so
 * the results are the same bit for bit. Arrays are row-major: n rows of 3 (gyr, acc,
 * mag), out x n rows of 7 ([q, a]) and bias n rows of 3. */
#include "epahrs.h"

static void store(const epahrs_state *s, long k, epahrs_real *x, epahrs_real *bias) {
    epahrs_get_quaternion(s, x + 7 * k);
    epahrs_get_acceleration(s, x + 7 * k + 4);
    epahrs_get_bias(s, bias + 3 * k);
}

/* n updates with the given dt; stops at the first one refused and returns its status
 * (EPAHRS_OK when none is), *done the number of samples updated (the state is that
 * after them). */
int epahrs_batch_update(epahrs_state *s, const epahrs_config *c, long n, const epahrs_real *gyr,
                        const epahrs_real *acc, const epahrs_real *mag, const epahrs_real *dt,
                        epahrs_real *x, epahrs_real *bias, long *done) {
    long k;
    for (k = 0; k < n; ++k) {
        int status = epahrs_update(s, c, gyr + 3 * k, acc + 3 * k, mag + 3 * k, dt[k]);
        if (status != EPAHRS_OK) {
            *done = k;
            return status;
        }
        store(s, k, x, bias);
    }
    *done = n;
    return EPAHRS_OK;
}

/* The rule of `epahrs run` over n samples with times t (s, double): each sample is
 * updated; if that is refused, bridged by the gyro (epahrs_propagate); if that is
 * refused too, skipped, the estimate carried forward. dt is the time since the last
 * accepted sample, *t_last (in and out, so a log can be processed in pieces).
 * outcome[k]: 0 updated, 1 bridged, 2 skipped. Returns the number of bad samples. */
long epahrs_batch_log(epahrs_state *s, const epahrs_config *c, long n, const double *t, const epahrs_real *gyr,
                      const epahrs_real *acc, const epahrs_real *mag, double *t_last, epahrs_real *x,
                      epahrs_real *bias, signed char *outcome) {
    long k, bad = 0;
    for (k = 0; k < n; ++k) {
        epahrs_real dt = (epahrs_real)(t[k] - *t_last);
        outcome[k] = 0;
        if (epahrs_update(s, c, gyr + 3 * k, acc + 3 * k, mag + 3 * k, dt) != EPAHRS_OK) {
            outcome[k] = epahrs_propagate(s, c, gyr + 3 * k, dt) == EPAHRS_OK ? 1 : 2;
            bad++;
        }
        if (outcome[k] != 2) *t_last = t[k];
        store(s, k, x, bias);
    }
    return bad;
}
