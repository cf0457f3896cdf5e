/* Host timing harness of `epahrs perf` (not part of generated_c/): wall time of
 * epahrs_update over a batch, through the compiled library. */
#define _POSIX_C_SOURCE 199309L
#include <time.h>

#include "epahrs.h"

/* Start at q0 (no start-up ramp), run the n rows (gyr, acc, mag, dt) `repeats`
 * times; ns[r] gets the nanoseconds per update of repeat r, *iterations the solver
 * steps of the last repeat. Returns the number of failed updates. */
int epahrs_time_batch(const double *rows, long n, const double q0[4], const double h[3], int repeats,
                      double *ns, long *iterations) {
    epahrs_config config;
    epahrs_state state;
    struct timespec t0, t1;
    long i;
    int r, failures = 0;
    epahrs_config_default(&config);
    config.frame = EPAHRS_FRAME_NED; /* the samples' frame (paper-sim) */
    config.start_time = 0;
    for (r = 0; r < repeats; ++r) {
        if (epahrs_init_attitude(&state, &config, q0, h) != EPAHRS_OK) return -1;
        *iterations = 0;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (i = 0; i < n; ++i) {
            const double *s = rows + 10 * i;
            failures += epahrs_update(&state, &config, s, s + 3, s + 6, s[9]) != EPAHRS_OK;
            *iterations += epahrs_get_iterations(&state);
        }
        clock_gettime(CLOCK_MONOTONIC, &t1);
        ns[r] = ((double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec)) / (double)n;
    }
    return failures;
}
