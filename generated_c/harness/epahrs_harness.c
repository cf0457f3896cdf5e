/* Host harness: run the estimator of the model epahrs on a CSV of samples, write
 * a CSV of estimates.
 *
 *   epahrs_harness [--scenarios] [--q0 W X Y Z --h HX HY HZ] < samples.csv > estimates.csv
 *
 * Input rows: gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,mag_x,mag_y,mag_z,dt (a header row
 * that does not start with a number is skipped; mag_x..z all nan: no magnetometer). The config is the model's defaults,
 * or one of its presets. Row 0 starts the estimator (epahrs_init from its acc/mag, or
 * epahrs_init_attitude from the given --q0/--h); every later row is one update.
 * Output: one row per input row: the state (q (4), acceleration (3)), the signals (time (1), acc_n (3), gyr_lp (3), acc_lp (3), rest_t (1), head_w (1), bias (3), mag_norm (1), mag_dip (1), mag_fit_t (1), mag_fit_mu (3), mag_fit_cov (6), mag_fit_nu (1), mag_fit_d (3), mag_fit_e (1), mag_first (6), mag_held (4), mag_miss_t (1), mag_offset (3), mag_cal_state (1), acc_free (3)), the
 * status.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "epahrs.h"

static int parse_row(const char *line, epahrs_real v[10]) {
    const char *p = line;
    char *end;
    int i;
    for (i = 0; i < 10; ++i) {
        v[i] = (epahrs_real)strtod(p, &end);
        if (end == p) return 0;
        p = end;
        while (*p == ',' || *p == ' ' || *p == '\t') ++p;
    }
    return 1;
}

static void print_row(const epahrs_state *s, int status) {
    int i;
    for (i = 0; i < EPAHRS_NX; ++i) printf("%.17g,", (double)s->x[i]);
    for (i = 0; i < EPAHRS_NS; ++i) printf("%.17g,", (double)s->s[i]);
    printf("%d\n", status);
}

int main(int argc, char **argv) {
    epahrs_config config;
    epahrs_state state;
    epahrs_real q0[4] = {1, 0, 0, 0}, h[3] = {1, 0, 0}, v[10];
    char line[1024];
    int i, have_q0 = 0, have_h = 0, started = 0, status;
    epahrs_config_default(&config);
    for (i = 1; i < argc; ++i) {
        if (0) {
        } else if (!strcmp(argv[i], "--scenarios")) {
            epahrs_config_scenarios(&config);
        } else if (!strcmp(argv[i], "--q0") && i + 4 < argc) {
            int k;
            for (k = 0; k < 4; ++k) q0[k] = (epahrs_real)atof(argv[++i]);
            have_q0 = 1;
        } else if (!strcmp(argv[i], "--h") && i + 3 < argc) {
            int k;
            for (k = 0; k < 3; ++k) h[k] = (epahrs_real)atof(argv[++i]);
            have_h = 1;
        } else {
            fprintf(stderr, "usage: %s [--scenarios] [--q0 W X Y Z --h HX HY HZ] < in.csv > out.csv\n",
                    argv[0]);
            return 2;
        }
    }
    if (have_q0 != have_h) {
        fprintf(stderr, "epahrs_harness: --q0 and --h go together\n");
        return 2;
    }
    while (fgets(line, sizeof line, stdin)) {
        const epahrs_real *mag;
        if (!parse_row(line, v)) continue;
        mag = v[6] != v[6] && v[7] != v[7] && v[8] != v[8] ? NULL : v + 6; /* three nan: no reading */
        if (!started) {
            status = have_q0 ? epahrs_init_attitude(&state, &config, q0, h)
                             : epahrs_init(&state, &config, v + 3, mag);
            if (status != EPAHRS_OK) {
                fprintf(stderr, "epahrs_harness: init: %s\n", epahrs_strerror(status));
                return 1;
            }
            started = 1;
        } else {
            status = mag ? epahrs_update(&state, &config, v, v + 3, mag, v[9])
                         : epahrs_update_imu(&state, &config, v, v + 3, v[9]);
        }
        print_row(&state, status);
    }
    return started ? 0 : 1;
}
