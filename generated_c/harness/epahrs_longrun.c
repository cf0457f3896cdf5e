/* Long-run harness: N updates on a synthetic stream, the figures of a long mission.
 *
 *   epahrs_longrun UPDATES [SEED]
 *
 * The stream (285.7 Hz, NED, dip 60 deg) is made here in double: the body turns with
 * a smooth random rate (sums of sines, up to ~1.5 rad/s) for 60 s, then rests for
 * 20 s, over and over; the gyro adds a constant bias and white noise, the
 * accelerometer a small translational acceleration and noise, the magnetometer noise.
 * The estimator of the model epahrs (this build's precision, its default config)
 * starts with epahrs_init on the first sample. Printed: updates, rejected calls,
 * non-finite estimates, the largest | |q| - 1 |, the attitude error (the largest after
 * the first minute, and the RMS) and, for a model with a gyro-bias block or signal
 * named bias, the largest |bias| component and the bias error at the end.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include "epahrs.h"

#define HAS_BIAS 1 /* the model has a block or signal bias (rad/s) */

#define RATE_HZ 285.7
#define PI 3.14159265358979323846

static uint64_t rng = 88172645463325252ULL;

static double uniform(void) {
    rng ^= rng >> 12;
    rng ^= rng << 25;
    rng ^= rng >> 27;
    return (double)((rng * 2685821657736338717ULL) >> 11) / 9007199254740992.0;
}

static double gauss(void) {
    double u = uniform() + 1e-300, v = uniform();
    return sqrt(-2 * log(u)) * cos(2 * PI * v);
}

/* v_body = C(q) v_N for q (body -> N, scalar first). */
static void to_body(const double q[4], const double v[3], double out[3]) {
    double w = q[0], x = -q[1], y = -q[2], z = -q[3];
    double t[3] = {2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])};
    out[0] = v[0] + w * t[0] + (y * t[2] - z * t[1]);
    out[1] = v[1] + w * t[1] + (z * t[0] - x * t[2]);
    out[2] = v[2] + w * t[2] + (x * t[1] - y * t[0]);
}

/* q <- q (x) exp(w dt / 2), renormalised. */
static void turn(double q[4], const double w[3], double dt) {
    double a = 0.5 * dt * sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    double s = a > 0 ? sin(a) / a * 0.5 * dt : 0.5 * dt, e[4], r[4], n;
    int i;
    e[0] = cos(a); e[1] = s * w[0]; e[2] = s * w[1]; e[3] = s * w[2];
    r[0] = q[0] * e[0] - q[1] * e[1] - q[2] * e[2] - q[3] * e[3];
    r[1] = q[0] * e[1] + q[1] * e[0] + q[2] * e[3] - q[3] * e[2];
    r[2] = q[0] * e[2] - q[1] * e[3] + q[2] * e[0] + q[3] * e[1];
    r[3] = q[0] * e[3] + q[1] * e[2] - q[2] * e[1] + q[3] * e[0];
    n = sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3]);
    for (i = 0; i < 4; ++i) q[i] = r[i] / n;
}

/* Angle (deg) between two attitudes. */
static double angle_deg(const double q[4], const epahrs_real e[4]) {
    double d = fabs(q[0] * e[0] + q[1] * e[1] + q[2] * e[2] + q[3] * e[3]);
    return 2 * acos(d > 1 ? 1 : d) * 180 / PI;
}

int main(int argc, char **argv) {
    const double dt = 1 / RATE_HZ, g[3] = {0, 0, 9.81}, dip = 60 * PI / 180;
    const double h[3] = {cos(dip), 0, sin(dip)}, bias[3] = {0.01, -0.02, 0.005};
    double q[4] = {1, 0, 0, 0}, freq[3][3], phase[3][3], amp[3][3];
    double max_norm_dev = 0, max_bias = 0, max_err = 0, sum_err2 = 0;
    unsigned long n, k, rejected = 0, nonfinite = 0, scored = 0;
    epahrs_config config;
    epahrs_state state;
    epahrs_real gyr[3], acc[3], mag[3], qe[4], be[3];
    int i, j, started = 0;
    if (argc < 2 || argc > 3) {
        fprintf(stderr, "usage: %s UPDATES [SEED]\n", argv[0]);
        return 2;
    }
    n = strtoul(argv[1], NULL, 10);
    if (argc == 3) rng ^= strtoull(argv[2], NULL, 10) * 0x9E3779B97F4A7C15ULL;
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) {
            freq[i][j] = 0.05 + 0.5 * uniform();
            phase[i][j] = 2 * PI * uniform();
            amp[i][j] = 0.5 * uniform();
        }
    epahrs_config_default(&config);
    config.frame = EPAHRS_FRAME_NED; /* the stream's gravity g = [0, 0, 9.81] */
    for (k = 0; k <= n; ++k) {
        double t = k * dt, w[3] = {0, 0, 0}, a[3] = {0, 0, 0}, f[3], fb[3], hb[3], norm, err;
        int moving = fmod(t, 80.0) < 60.0;
        for (i = 0; i < 3 && moving; ++i) {
            for (j = 0; j < 3; ++j) w[i] += amp[i][j] * sin(2 * PI * freq[i][j] * t + phase[i][j]);
            a[i] = 0.3 * sin(2 * PI * 0.2 * t + i);
        }
        turn(q, w, dt);
        for (i = 0; i < 3; ++i) f[i] = a[i] - g[i];
        to_body(q, f, fb);
        to_body(q, h, hb);
        for (i = 0; i < 3; ++i) {
            gyr[i] = (epahrs_real)(w[i] + bias[i] + 0.003 * gauss());
            acc[i] = (epahrs_real)(fb[i] + 0.03 * gauss());
            mag[i] = (epahrs_real)(50 * (hb[i] + 0.01 * gauss()));
        }
        if (!started) {
            if (epahrs_init(&state, &config, acc, mag) != EPAHRS_OK) return 1;
            started = 1;
            continue;
        }
        if (epahrs_update(&state, &config, gyr, acc, mag, (epahrs_real)dt) != EPAHRS_OK) {
            rejected++;
            continue;
        }
        epahrs_get_quaternion(&state, qe);
#if HAS_BIAS
        epahrs_get_bias(&state, be);
        for (i = 0; i < 3; ++i)
            if (fabs(be[i]) > max_bias) max_bias = fabs(be[i]);
#endif
        norm = sqrt((double)qe[0] * qe[0] + (double)qe[1] * qe[1] + (double)qe[2] * qe[2] + (double)qe[3] * qe[3]);
        if (!isfinite(norm)) {
            nonfinite++;
            continue;
        }
        if (fabs(norm - 1) > max_norm_dev) max_norm_dev = fabs(norm - 1);
        if (t > 60) {
            err = angle_deg(q, qe);
            if (err > max_err) max_err = err;
            sum_err2 += err * err;
            scored++;
        }
    }
    printf("updates %lu hours %.2f rejected %lu nonfinite %lu max_norm_deviation %.3g max_error_deg %.3f "
           "rms_error_deg %.3f", n, n * dt / 3600, rejected, nonfinite, max_norm_dev, max_err,
           scored ? sqrt(sum_err2 / scored) : 0.0);
#if HAS_BIAS
    printf(" max_abs_bias %.4g final_bias_error %.4g", max_bias,
           sqrt((be[0] - bias[0]) * (be[0] - bias[0]) + (be[1] - bias[1]) * (be[1] - bias[1]) +
                (be[2] - bias[2]) * (be[2] - bias[2])));
#else
    (void)max_bias, (void)be;
#endif
    printf("\n");
    return 0;
}
