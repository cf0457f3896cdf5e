/* Fuzz target of the estimator's C API: arbitrary configs, starts and sample streams.
 *
 * The input bytes choose a preset and overwrite some config fields with arbitrary
 * values, start the estimator (epahrs_init or epahrs_init_attitude), then drive it with
 * samples (epahrs_update or epahrs_propagate) whose every number is either raw bits
 * (NaN, infinities, denormals, huge) or a plausible sensor value. It checks, and
 * aborts on a violation:
 *   - a call that returns an error leaves the state byte for byte as it was;
 *   - after every accepted call the state is finite and the quaternion unit-norm.
 *
 *   libFuzzer:  clang -fsanitize=fuzzer,address,undefined ...      (make fuzz)
 *   seeded:     cc -DEPAHRS_FUZZ_MAIN -fsanitize=address,undefined ...
 *               epahrs_fuzz EXECUTIONS SEED   (prints executions and calls accepted)
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "epahrs.h"

#ifdef EPAHRS_FLOAT
#define NORM_TOL 1e-5
#else
#define NORM_TOL 1e-12
#endif

typedef struct {
    const uint8_t *data;
    size_t left;
    int wild; /* every number may be raw bits; else one in 16 */
} bytes;

static unsigned take_byte(bytes *b) {
    if (!b->left) return 0;
    b->left--;
    return *b->data++;
}

/* A number: raw bits, a plausible value of magnitude `scale`, an extreme, or zero. */
static epahrs_real take_real(bytes *b, double scale) {
    unsigned pick = take_byte(b), kind = b->wild || pick % 16 == 0 ? pick / 16 % 4 : 1;
    epahrs_real v = 0;
    if (kind == 0) {
        unsigned char raw[sizeof v];
        size_t i;
        for (i = 0; i < sizeof v; ++i) raw[i] = (unsigned char)take_byte(b);
        memcpy(&v, raw, sizeof v);
    } else if (kind == 1) {
        int k = (int)(take_byte(b) << 8 | take_byte(b)) - 32768;
        v = (epahrs_real)(scale * k / 32768.0);
    } else if (kind == 2) {
        static const double extremes[] = {1e30, -1e30, 1e-30, 3.0e38, -1.0, 1.0, 100.0, 1e6};
        v = (epahrs_real)extremes[take_byte(b) % 8];
    }
    return v;
}

static void take_vector(bytes *b, epahrs_real *v, int n, double scale) {
    int i;
    for (i = 0; i < n; ++i) v[i] = take_real(b, scale);
}

/* The config's fields (generated from epahrs.parameters): where each is, and whether an int. */
typedef struct {
    size_t offset;
    int whole;
} field;

static const field FIELDS[] = {
    {offsetof(epahrs_config, frame), 1},
    {offsetof(epahrs_config, g0), 0},
    {offsetof(epahrs_config, solve_tol), 0},
    {offsetof(epahrs_config, solve_max_iter), 1},
    {offsetof(epahrs_config, tau_acc), 0},
    {offsetof(epahrs_config, tau_mag), 0},
    {offsetof(epahrs_config, w_mag), 0},
    {offsetof(epahrs_config, p_a), 0},
    {offsetof(epahrs_config, start_tau_acc), 0},
    {offsetof(epahrs_config, start_time), 0},
    {offsetof(epahrs_config, accel_tau), 0},
    {offsetof(epahrs_config, bias_gain), 0},
    {offsetof(epahrs_config, bias_tau), 0},
    {offsetof(epahrs_config, rest_bias), 1},
    {offsetof(epahrs_config, rest_gyr_th), 0},
    {offsetof(epahrs_config, rest_acc_th), 0},
    {offsetof(epahrs_config, bias_max), 0},
    {offsetof(epahrs_config, rest_time), 0},
    {offsetof(epahrs_config, rest_lp_tau), 0},
    {offsetof(epahrs_config, mag_norm_tol), 0},
    {offsetof(epahrs_config, mag_dip_tol), 0},
    {offsetof(epahrs_config, acc_lowpass_tau), 0},
    {offsetof(epahrs_config, gyr_range), 0},
    {offsetof(epahrs_config, acc_range), 0},
    {offsetof(epahrs_config, mag_cal), 1},
    {offsetof(epahrs_config, mag_cal_tau), 0},
    {offsetof(epahrs_config, mag_cal_norm_tol), 0},
    {offsetof(epahrs_config, mag_cal_residual), 0},
    {offsetof(epahrs_config, mag_cal_revert), 0},
    {offsetof(epahrs_config, reading_lag), 0},
};

static unsigned long accepted, rejected;
static double worst_norm_error;
static const char *last_call;   /* for the report of a violation */
static epahrs_real last_args[13];

static void report(const char *what) {
    int i;
    fprintf(stderr, "%s after %s(", what, last_call);
    for (i = 0; i < 13; ++i) fprintf(stderr, "%s%.9g", i ? ", " : "", (double)last_args[i]);
    fprintf(stderr, ")\n");
    abort();
}

static void check_accepted(const epahrs_state *s) {
    epahrs_real q[4];
    double norm;
    size_t i;
    for (i = 0; i < EPAHRS_NX; ++i) {
        if (!isfinite(s->x[i])) report("non-finite state");
    }
    for (i = 0; i < EPAHRS_NS; ++i) {
        if (!isfinite(s->s[i])) report("non-finite state");
    }
    epahrs_get_quaternion(s, q);
    norm = sqrt((double)q[0] * q[0] + (double)q[1] * q[1] + (double)q[2] * q[2] + (double)q[3] * q[3]);
    if (fabs(norm - 1) > worst_norm_error) worst_norm_error = fabs(norm - 1);
    if (!(fabs(norm - 1) <= NORM_TOL)) report("|q| not 1");
    accepted++;
}

static void check_rejected(const epahrs_state *before, const epahrs_state *after, int status) {
    (void)status;
    if (memcmp(before, after, sizeof *before) != 0) report("rejected call changed the state");
    rejected++;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    bytes b;
    epahrs_config c;
    epahrs_state s, before;
    epahrs_real v[13];
    unsigned n_override, i;
    int status;
    b.data = data;
    b.left = size;
    b.wild = (int)(take_byte(&b) % 2);
    switch (take_byte(&b) % 2) {
    case 0: epahrs_config_default(&c); break;
    default: epahrs_config_scenarios(&c); break;
    }
    n_override = take_byte(&b) % 4;
    for (i = 0; i < n_override; ++i) {
        const field *f = &FIELDS[take_byte(&b) % (sizeof FIELDS / sizeof FIELDS[0])];
        if (f->whole) *(epahrs_real *)((char *)&c + f->offset) = (epahrs_real)((int)take_byte(&b) % 8 - 2); /* in and out of range */
        else *(epahrs_real *)((char *)&c + f->offset) = take_real(&b, 10.0);
    }
    memset(&s, 0, sizeof s);
    if (take_byte(&b) % 2) {
        take_vector(&b, v, 6, 20.0);
        last_call = "epahrs_init";
        memcpy(last_args, v, sizeof v);
        status = epahrs_init(&s, &c, v, take_byte(&b) % 4 ? v + 3 : NULL); /* NULL: no magnetometer */
    } else {
        take_vector(&b, v, 7, 1.0);
        last_call = "epahrs_init_attitude";
        memcpy(last_args, v, sizeof v);
        status = epahrs_init_attitude(&s, &c, v, v + 4);
    }
    if (status != EPAHRS_OK) return 0;
    check_accepted(&s);
    while (b.left > 0) {
        unsigned mode = take_byte(&b) % 8;
        take_vector(&b, v, 3, 10.0);       /* gyro, rad/s */
        take_vector(&b, v + 3, 3, 30.0);   /* accelerometer, m/s^2 */
        take_vector(&b, v + 6, 3, 60.0);   /* magnetometer, uT */
        v[9] = take_real(&b, 0.05);         /* dt, s */
        if (!b.wild && v[9] < 0) v[9] = -v[9];
        before = s;
        last_call = mode == 0   ? "epahrs_propagate"
                    : mode == 1 ? "epahrs_update (mag NULL)"
                    : mode == 2 ? "epahrs_update_imu"
                                : "epahrs_update";
        memcpy(last_args, v, sizeof v);
        status = mode == 0   ? epahrs_propagate(&s, &c, v, v[9])
                 : mode == 2 ? epahrs_update_imu(&s, &c, v, v + 3, v[9])
                             : epahrs_update(&s, &c, v, v + 3, mode == 1 ? NULL : v + 6, v[9]);
        if (status == EPAHRS_OK) check_accepted(&s);
        else check_rejected(&before, &s, status);
    }
    return 0;
}

#ifdef EPAHRS_FUZZ_MAIN
/* Seeded driver: random inputs (xorshift64*), up to 4 KB each. */
static uint64_t next_random(uint64_t *x) {
    *x ^= *x >> 12;
    *x ^= *x << 25;
    *x ^= *x >> 27;
    return *x * 2685821657736338717ULL;
}

int main(int argc, char **argv) {
    static uint8_t buf[4096];
    unsigned long execs, e;
    uint64_t state;
    if (argc != 3) {
        fprintf(stderr, "usage: %s EXECUTIONS SEED\n", argv[0]);
        return 2;
    }
    execs = strtoul(argv[1], NULL, 10);
    state = strtoull(argv[2], NULL, 10) * 0x9E3779B97F4A7C15ULL + 1;
    for (e = 0; e < execs; ++e) {
        size_t n = (size_t)(next_random(&state) % sizeof buf), i;
        for (i = 0; i < n; ++i) buf[i] = (uint8_t)(next_random(&state) >> 56);
        LLVMFuzzerTestOneInput(buf, n);
    }
    printf("executions %lu accepted %lu rejected %lu worst_norm_error %.3g\n", execs, accepted, rejected,
           worst_norm_error);
    return 0;
}
#endif
