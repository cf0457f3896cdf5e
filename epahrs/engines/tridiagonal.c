/* The smoother's normal equations (engines/smoother.py): a symmetric positive definite
 * block-tridiagonal system H d = b of N blocks of size n, solved in place by its block
 * Cholesky factorisation H = L L^T, L block lower bidiagonal, O(N n^3).
 *
 * D: the N diagonal blocks H[k, k], n x n each, column-major (entry (i, j) at i + j n);
 *    on return their Cholesky factors L_k (lower triangle).
 * O: the N - 1 blocks H[k, k + 1], column-major; on return C_{k+1} = L_k^-1 H[k, k + 1]
 *    (the factor's block below L_k is C_{k+1}^T).
 * b: the right-hand side (N n); on return the solution.
 * Returns 0, or k + 1 where block k of the factorisation is not positive definite
 * (or not finite).
 */

#include <math.h>

long tridiagonal_solve(long N, int n, double *D, double *O, double *b) {
    const long nn = (long)n * n;
    long k;
    int i, j, l;
    for (k = 0; k < N; ++k) {
        double *L = D + k * nn, *bk = b + k * n;
        if (k > 0) {
            const double *Lp = D + (k - 1) * nn, *bp = b + (k - 1) * n;
            double *C = O + (k - 1) * nn;
            for (j = 0; j < n; ++j)      /* C = L_{k-1}^-1 H[k-1, k], column by column */
                for (i = 0; i < n; ++i) {
                    double s = C[i + j * n];
                    for (l = 0; l < i; ++l) s -= Lp[i + l * n] * C[l + j * n];
                    C[i + j * n] = s / Lp[i + i * n];
                }
            for (j = 0; j < n; ++j)      /* D_k - C^T C, its lower triangle */
                for (i = j; i < n; ++i) {
                    double s = 0;
                    for (l = 0; l < n; ++l) s += C[l + i * n] * C[l + j * n];
                    L[i + j * n] -= s;
                }
            for (i = 0; i < n; ++i) {    /* b_k - C^T y_{k-1} */
                double s = 0;
                for (l = 0; l < n; ++l) s += C[l + i * n] * bp[l];
                bk[i] -= s;
            }
        }
        for (j = 0; j < n; ++j) {        /* L_k, in place */
            double d = L[j + j * n];
            for (l = 0; l < j; ++l) d -= L[j + l * n] * L[j + l * n];
            if (!(d > 0)) return k + 1;
            d = sqrt(d);
            L[j + j * n] = d;
            for (i = j + 1; i < n; ++i) {
                double s = L[i + j * n];
                for (l = 0; l < j; ++l) s -= L[i + l * n] * L[j + l * n];
                L[i + j * n] = s / d;
            }
        }
        for (i = 0; i < n; ++i) {        /* y_k = L_k^-1 (b_k - C^T y_{k-1}) */
            double s = bk[i];
            for (l = 0; l < i; ++l) s -= L[i + l * n] * bk[l];
            bk[i] = s / L[i + i * n];
        }
    }
    for (k = N - 1; k >= 0; --k) {
        const double *L = D + k * nn;
        double *bk = b + k * n;
        if (k < N - 1) {                 /* y_k - C_{k+1} x_{k+1} */
            const double *C = O + k * nn, *xn = b + (k + 1) * n;
            for (i = 0; i < n; ++i) {
                double s = 0;
                for (j = 0; j < n; ++j) s += C[i + j * n] * xn[j];
                bk[i] -= s;
            }
        }
        for (i = n - 1; i >= 0; --i) {   /* x_k = L_k^-T (...) */
            double s = bk[i];
            for (l = i + 1; l < n; ++l) s -= L[l + i * n] * bk[l];
            bk[i] = s / L[i + i * n];
        }
    }
    return 0;
}
