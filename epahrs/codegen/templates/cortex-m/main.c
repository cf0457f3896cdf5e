/* Bare-metal example: run the estimator on an embedded sample sequence and print
 * every 10th estimate (quaternion times 1e7, as integers: no double arithmetic).
 * Built for the host too, so both outputs can be compared. Output via semihosting.
 */
#include <stdio.h>

#include "epahrs.h"
#include "samples.h"

static long scaled(epahrs_real v) {
    return (long)(v * (epahrs_real)10000000);
}

int main(void) {
    epahrs_config config;
    epahrs_state state;
    epahrs_real q[4];
    int i, status;
    epahrs_config_default(&config);
    config.frame = EPAHRS_FRAME_NED; /* the samples' frame (paper-sim) */
    status = epahrs_init_attitude(&state, &config, SAMPLES_Q0, SAMPLES_H);
    if (status != EPAHRS_OK) {
        printf("init: %s\n", epahrs_strerror(status));
        return 1;
    }
    for (i = 1; i < SAMPLES_N; ++i) {
        const epahrs_real *s = SAMPLES[i];
        status = epahrs_update(&state, &config, s, s + 3, s + 6, s[9]);
        if (status != EPAHRS_OK) {
            printf("update %d: %s\n", i, epahrs_strerror(status));
            return 1;
        }
        if (i % 10 == 0) {
            epahrs_get_quaternion(&state, q);
            printf("%d %ld %ld %ld %ld\n", i, scaled(q[0]), scaled(q[1]), scaled(q[2]), scaled(q[3]));
        }
    }
    printf("done %d\n", SAMPLES_N - 1);
    return 0;
}
