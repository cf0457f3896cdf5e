/* Instruction-count benchmark of the model's library: BENCH_UPDATES calls of
 * epahrs_update on the embedded samples (the first samples of paper-sim), bracketed by
 * calls of epahrs_bench_mark() (found by address in a QEMU execution trace) and
 * countable by callgrind (--toggle-collect=epahrs_update); with -DBENCH_IMU, calls of
 * epahrs_update_imu (the samples without their magnetometer reading). The estimator
 * starts at the true attitude, every other block at 0, without a start-up ramp (a start_time
 * parameter set to 0): the updates counted are those of tracking. The first update,
 * between the first two marks, also computes what depends only on dt (again only when
 * dt changes): the BENCH_UPDATES after it, between the last two marks, are the steady
 * cost. */
#include "epahrs.h"
#include "samples.h"

#include <string.h>

#ifndef BENCH_UPDATES
#define BENCH_UPDATES 10
#endif

void epahrs_bench_mark(void);
__attribute__((noinline)) void epahrs_bench_mark(void) {
    __asm volatile("" ::: "memory");
}

int main(void) {
    epahrs_config config;
    epahrs_state state;
    epahrs_real x[EPAHRS_NX];
    int i, failures = 0;
    epahrs_config_default(&config);
    config.frame = EPAHRS_FRAME_NED; /* the samples' frame (paper-sim) */
    config.start_time = 0; /* tracking: no start-up ramp */
    memset(x, 0, sizeof x);
    memcpy(x + 0, SAMPLES_Q_TRUE, sizeof SAMPLES_Q_TRUE);
    if (epahrs_init_state(&state, &config, x, SAMPLES_H) != EPAHRS_OK) return 1;
    epahrs_bench_mark();
    for (i = 1; i <= BENCH_UPDATES + 1; ++i) {
        const epahrs_real *s = SAMPLES[i];
#ifdef BENCH_NEW_DT /* a new dt at every update (a jittery clock): the constants each time */
        epahrs_real dt = s[9] * (i % 2 ? (epahrs_real)1.02 : (epahrs_real)0.98);
#else
        epahrs_real dt = s[9];
#endif
#ifdef BENCH_IMU /* no magnetometer (6D): epahrs_update_imu */
        failures += epahrs_update_imu(&state, &config, s, s + 3, dt) != EPAHRS_OK;
#else
        failures += epahrs_update(&state, &config, s, s + 3, s + 6, dt) != EPAHRS_OK;
#endif
        if (i == 1) epahrs_bench_mark();
    }
    epahrs_bench_mark();
    return failures;
}
