/* Small dense linear algebra; see dense.h. */
#include "dense.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* x = A^-1 b for the n x n a (row-major, destroyed) by Gaussian elimination with partial
 * pivoting (LAPACK's dgesv does the same): 0, or -1 if singular. */
int dense_solve(int n, double *a, double *b) { return dense_solve_many(n, a, b, 1); }

int dense_solve_many(int n, double *a, double *b, int cols) {
    for (int col = 0; col < n; col++) {
        int pivot = col;
        for (int r = col + 1; r < n; r++)
            if (fabs(a[r * n + col]) > fabs(a[pivot * n + col])) pivot = r;
        if (a[pivot * n + col] == 0.0) return -1;
        if (pivot != col) {
            for (int k = 0; k < n; k++) {
                double t = a[col * n + k];
                a[col * n + k] = a[pivot * n + k];
                a[pivot * n + k] = t;
            }
            for (int j = 0; j < cols; j++) {
                double t = b[col * cols + j];
                b[col * cols + j] = b[pivot * cols + j];
                b[pivot * cols + j] = t;
            }
        }
        for (int r = col + 1; r < n; r++) {
            double f = a[r * n + col] / a[col * n + col];
            for (int k = col; k < n; k++) a[r * n + k] -= f * a[col * n + k];
            for (int j = 0; j < cols; j++) b[r * cols + j] -= f * b[col * cols + j];
        }
    }
    for (int j = 0; j < cols; j++)
        for (int r = n - 1; r >= 0; r--) {
            double s = b[r * cols + j];
            for (int k = r + 1; k < n; k++) s -= a[r * n + k] * b[k * cols + j];
            b[r * cols + j] = s / a[r * n + r];
        }
    return 0;
}

void dense_matmul(int rows, int inner, int cols, const double *a, const double *b,
                  double *out) {
    for (int r = 0; r < rows; r++)
        for (int c = 0; c < cols; c++) {
            double s = 0.0;
            for (int k = 0; k < inner; k++) s += a[r * inner + k] * b[k * cols + c];
            out[r * cols + c] = s;
        }
}

void dense_transpose(int rows, int cols, const double *a, double *out) {
    for (int r = 0; r < rows; r++)
        for (int c = 0; c < cols; c++) out[c * rows + r] = a[r * cols + c];
}

/* The one-sided Jacobi SVD of the rows x cols a (rows >= cols, row-major, destroyed: it
 * becomes U Sigma): the singular values (descending) in s and V (cols x cols) in v. */
void dense_jacobi_svd(int rows, int cols, double *a, double *s, double *v) {
    for (int i = 0; i < cols * cols; i++) v[i] = 0.0;
    for (int i = 0; i < cols; i++) v[i * cols + i] = 1.0;
    for (int sweep = 0; sweep < 60; sweep++) {
        int rotated = 0;
        for (int p = 0; p < cols; p++)
            for (int q = p + 1; q < cols; q++) {
                double alpha = 0.0, beta = 0.0, gamma = 0.0;
                for (int k = 0; k < rows; k++) {
                    alpha += a[k * cols + p] * a[k * cols + p];
                    beta += a[k * cols + q] * a[k * cols + q];
                    gamma += a[k * cols + p] * a[k * cols + q];
                }
                if (fabs(gamma) <= 1e-17 * sqrt(alpha * beta) || gamma == 0.0) continue;
                rotated = 1;
                double zeta = (beta - alpha) / (2.0 * gamma);
                double t = (zeta >= 0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                double c = 1.0 / sqrt(1.0 + t * t), sn = c * t;
                for (int k = 0; k < rows; k++) {
                    double x = a[k * cols + p], y = a[k * cols + q];
                    a[k * cols + p] = c * x - sn * y;
                    a[k * cols + q] = sn * x + c * y;
                }
                for (int k = 0; k < cols; k++) {
                    double x = v[k * cols + p], y = v[k * cols + q];
                    v[k * cols + p] = c * x - sn * y;
                    v[k * cols + q] = sn * x + c * y;
                }
            }
        if (!rotated) break;
    }
    for (int j = 0; j < cols; j++) {
        double sum = 0.0;
        for (int k = 0; k < rows; k++) sum += a[k * cols + j] * a[k * cols + j];
        s[j] = sqrt(sum);
    }
    for (int i = 0; i < cols; i++) { /* descending, as LAPACK's */
        int best = i;
        for (int j = i + 1; j < cols; j++)
            if (s[j] > s[best]) best = j;
        if (best == i) continue;
        double t = s[i];
        s[i] = s[best];
        s[best] = t;
        for (int k = 0; k < rows; k++) {
            t = a[k * cols + i];
            a[k * cols + i] = a[k * cols + best];
            a[k * cols + best] = t;
        }
        for (int k = 0; k < cols; k++) {
            t = v[k * cols + i];
            v[k * cols + i] = v[k * cols + best];
            v[k * cols + best] = t;
        }
    }
}

/* numpy's sum of a short vector (pairwise: eight running sums for 8 <= n <= 128), so a sum
 * of many terms rounds as the reference's does. */
double dense_numpy_sum(const double *x, int n) {
    if (n < 8) {
        double sum = 0.0;
        for (int k = 0; k < n; k++) sum += x[k];
        return sum;
    }
    double r[8];
    for (int j = 0; j < 8; j++) r[j] = x[j];
    int k;
    for (k = 8; k < n - (n % 8); k += 8)
        for (int j = 0; j < 8; j++) r[j] += x[k + j];
    double sum = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
    for (; k < n; k++) sum += x[k];
    return sum;
}

/* ---- the matrix exponential (scipy.linalg.expm's algorithm) --------------------------------- */

static void matmul(int n, const double *p, const double *q, double *out) {
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double sum = 0.0;
            for (int k = 0; k < n; k++) sum += p[i * n + k] * q[k * n + j];
            out[i * n + j] = sum;
        }
}

static double norm1(int n, const double *a) { /* the largest column sum of |a| */
    double best = 0.0;
    for (int j = 0; j < n; j++) {
        double sum = 0.0;
        for (int i = 0; i < n; i++) sum += fabs(a[i * n + j]);
        if (sum > best) best = sum;
    }
    return best;
}

/* w <- |A|^T w, `times` times: with w = 1 at the start, max(w) is ||(|A|)^k||_1. */
static void spin(int n, const double *abs_a, double *w, double *next, int times) {
    for (int t = 0; t < times; t++) {
        for (int j = 0; j < n; j++) {
            double sum = 0.0;
            for (int i = 0; i < n; i++) sum += abs_a[i * n + j] * w[i];
            next[j] = sum;
        }
        for (int j = 0; j < n; j++) w[j] = next[j];
    }
}

static double largest(int n, const double *w) {
    double best = 0.0;
    for (int j = 0; j < n; j++)
        if (w[j] > best) best = w[j];
    return best;
}

int dense_expm(int n, const double *a, double *out) {
    static const double theta[5] = {1.495585217958292e-2, 2.539398330063230e-1,
                                    9.504178996162932e-1, 2.097847961257068e+0, 4.25};
    const double u = ldexp(1.0, -53);
    const double coeff[5] = {u * 100800.0, u * 10059033600.0, u * 4487938430976000.0,
                             u * 5914384781877411840000.0,
                             u * 113250775606021113483283660800000000.0};
    size_t nn = (size_t)n * n;
    int any = 0;
    for (size_t i = 0; i < nn; i++) any |= a[i] != 0.0;
    if (!any) { /* (scipy: the exponential of a zero matrix is the identity) */
        for (size_t i = 0; i < nn; i++) out[i] = i / n == i % n ? 1.0 : 0.0;
        return 0;
    }
    /* |A|, A^2, A^4, A^6, A^8, A^10, the scaled powers, U, V, two scratch; w and next */
    double *work = (double *)malloc(sizeof(double) * (17 * nn + 2 * (size_t)n));
    if (!work) return -1;
    double *abs_a = work, *a2 = work + nn, *a4 = work + 2 * nn, *a6 = work + 3 * nn;
    double *a8 = work + 4 * nn, *a10 = work + 5 * nn, *x = work + 6 * nn, *x2 = work + 7 * nn;
    double *x4 = work + 8 * nn, *x6 = work + 9 * nn, *x8 = work + 10 * nn;
    double *inner = work + 11 * nn, *v = work + 12 * nn, *u_m = work + 13 * nn;
    double *t = work + 14 * nn, *high_u = work + 15 * nn, *high_v = work + 16 * nn;
    double *w = work + 17 * nn, *next = w + n;
    for (size_t i = 0; i < nn; i++) abs_a[i] = fabs(a[i]);
    for (int j = 0; j < n; j++) w[j] = 1.0;
    spin(n, abs_a, w, next, 1);
    double norm_a = largest(n, w);
    matmul(n, a, a, a2);
    matmul(n, a2, a2, a4);
    matmul(n, a4, a2, a6);
    double d4 = pow(norm1(n, a4), 0.25), d6 = pow(norm1(n, a6), 1.0 / 6.0), d8 = 0.0;
    double eta1 = fmax(d4, d6), eta2 = 0.0;
    int m = 13, s = 0, lm;
#define BOUND(k, c) (lm = (int)ceil(log2(largest(n, w) / norm_a / (c)) / (k)), lm < 0 ? 0 : lm)
    spin(n, abs_a, w, next, 6); /* |A|^7 */
    if (eta1 < theta[0] && BOUND(6, coeff[0]) == 0) {
        m = 3;
    } else {
        spin(n, abs_a, w, next, 4); /* |A|^11 */
        if (eta1 < theta[1] && BOUND(10, coeff[1]) == 0) {
            m = 5;
        } else {
            matmul(n, a4, a4, a8);
            d8 = pow(norm1(n, a8), 0.125);
            eta2 = fmax(d6, d8);
            spin(n, abs_a, w, next, 4); /* |A|^15 */
            if (eta2 < theta[2] && BOUND(14, coeff[2]) == 0) {
                m = 7;
            } else {
                spin(n, abs_a, w, next, 4); /* |A|^19 */
                if (eta2 < theta[3] && BOUND(18, coeff[3]) == 0) m = 9;
            }
        }
    }
    if (m == 13) {
        matmul(n, a6, a4, a10);
        double d10 = pow(norm1(n, a10), 0.1);
        double eta4 = fmin(eta2, fmax(d8, d10));
        s = (int)ceil(log2(eta4 / theta[4]));
        s = s < 0 ? 0 : s;
        if (s) {
            for (size_t i = 0; i < nn; i++) abs_a[i] *= ldexp(1.0, -s);
            for (int j = 0; j < n; j++) w[j] *= ldexp(1.0, -19 * s);
            norm_a *= ldexp(1.0, -s);
        }
        spin(n, abs_a, w, next, 8); /* |A|^27 of the scaled A */
        s += BOUND(26.0, coeff[4]);
    }
#undef BOUND
    for (size_t i = 0; i < nn; i++) { /* the scaled powers (exact: powers of two) */
        x[i] = a[i] * ldexp(1.0, -s);
        x2[i] = a2[i] * ldexp(1.0, -2 * s);
        x4[i] = a4[i] * ldexp(1.0, -4 * s);
        x6[i] = a6[i] * ldexp(1.0, -6 * s);
        x8[i] = m == 9 ? a8[i] : 0.0;
    }
    /* U = A (sum of the odd coefficients' powers), V = the even ones' */
#define EYE(value) (i / n == i % n ? (value) : 0.0)
    if (m == 3) {
        for (size_t i = 0; i < nn; i++) {
            inner[i] = x2[i] + EYE(60.0);
            v[i] = 12.0 * x2[i] + EYE(120.0);
        }
    } else if (m == 5) {
        for (size_t i = 0; i < nn; i++) {
            inner[i] = x4[i] + 420.0 * x2[i] + EYE(15120.0);
            v[i] = 30.0 * x4[i] + 3360.0 * x2[i] + EYE(30240.0);
        }
    } else if (m == 7) {
        for (size_t i = 0; i < nn; i++) {
            inner[i] = x6[i] + 1512.0 * x4[i] + 277200.0 * x2[i] + EYE(8648640.0);
            v[i] = 56.0 * x6[i] + 25200.0 * x4[i] + 1995840.0 * x2[i] + EYE(17297280.0);
        }
    } else if (m == 9) {
        for (size_t i = 0; i < nn; i++) {
            inner[i] = x8[i] + 3960.0 * x6[i] + 2162160.0 * x4[i] + 302702400.0 * x2[i] +
                       EYE(8821612800.0);
            v[i] = 90.0 * x8[i] + 110880.0 * x6[i] + 30270240.0 * x4[i] + 2075673600.0 * x2[i] +
                   EYE(17643225600.0);
        }
    } else {
        static const double b[13] = {
            64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
            129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
            40840800.0, 960960.0, 16380.0, 182.0};
        for (size_t i = 0; i < nn; i++) {
            high_u[i] = x6[i] + b[11] * x4[i] + b[9] * x2[i];
            high_v[i] = b[12] * x6[i] + b[10] * x4[i] + b[8] * x2[i];
        }
        matmul(n, x6, high_u, inner);
        matmul(n, x6, high_v, v);
        for (size_t i = 0; i < nn; i++) {
            inner[i] += b[7] * x6[i] + b[5] * x4[i] + b[3] * x2[i] + EYE(b[1]);
            v[i] += b[6] * x6[i] + b[4] * x4[i] + b[2] * x2[i] + EYE(b[0]);
        }
    }
#undef EYE
    matmul(n, x, inner, u_m);
    /* exp(A) ~ (V - U)^-1 (V + U) = I + 2 (V - U)^-1 U, column by column (t: V - U, high_u:
     * the column) */
    for (int j = 0; j < n; j++) {
        for (size_t i = 0; i < nn; i++) t[i] = v[i] - u_m[i];
        for (int i = 0; i < n; i++) high_u[i] = u_m[i * n + j];
        dense_solve(n, t, high_u);
        for (int i = 0; i < n; i++) out[i * n + j] = 2.0 * high_u[i] + (i == j ? 1.0 : 0.0);
    }
    for (int k = 0; k < s; k++) {
        memcpy(t, out, sizeof(double) * nn);
        matmul(n, t, t, out);
    }
    free(work);
    return 0;
}

void dense_expm3(const double *a, double *out) {
    double padded[16] = {0}, e[16];
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) padded[4 * r + c] = a[3 * r + c];
    dense_expm4(padded, e);
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) out[3 * r + c] = e[4 * r + c];
}

void dense_zoh2(const double *a, const double *b, double h, double *phi, double *gamma) {
    double aug[9] = {a[0] * h, a[1] * h, b[0] * h, a[2] * h, a[3] * h, b[1] * h, 0.0, 0.0, 0.0};
    double e[9];
    dense_expm3(aug, e);
    phi[0] = e[0];
    phi[1] = e[1];
    phi[2] = e[3];
    phi[3] = e[4];
    gamma[0] = e[2];
    gamma[1] = e[5];
}

void dense_expm4(const double *a, double *out) {
    /* (the work of a 4 x 4 exponential is small enough that an allocation cannot fail in
     * practice; should it, the result is NaN, which every step check refuses) */
    if (dense_expm(4, a, out) != 0)
        for (int i = 0; i < 16; i++) out[i] = NAN;
}

/* ---- the discrete algebraic Riccati equation ----------------------------------------------- */

static double max_abs(size_t count, const double *x) {
    double most = 0.0;
    for (size_t k = 0; k < count; k++) most = fmax(most, fabs(x[k]));
    return most;
}

static int all_finite(size_t count, const double *x) {
    for (size_t k = 0; k < count; k++)
        if (!isfinite(x[k])) return 0;
    return 1;
}

int dense_riccati(int n, int inputs, const double *a, const double *b, const double *q,
                  const double *r, double *x) {
    size_t nn = (size_t)n * n;
    /* ak gk hk w lu t1 t2 at wa wg, rhs (n x 2n), rb (inputs x n), rr (inputs^2) */
    double *heap = (double *)malloc(sizeof(double) * (12 * nn + (size_t)inputs * n +
                                                      (size_t)inputs * inputs + 1));
    if (!heap) return -1;
    double *ak = heap, *gk = ak + nn, *hk = gk + nn, *w = hk + nn, *lu = w + nn, *t1 = lu + nn,
           *t2 = t1 + nn, *at = t2 + nn, *wa = at + nn, *wg = wa + nn, *rhs = wg + nn,
           *rb = rhs + 2 * nn, *rr = rb + (size_t)inputs * n;
    int status = -1;
    memcpy(ak, a, sizeof(double) * nn);
    memcpy(hk, q, sizeof(double) * nn);
    memcpy(rr, r, sizeof(double) * inputs * inputs);
    dense_transpose(n, inputs, b, rb); /* R^-1 B^T */
    if (dense_solve_many(inputs, rr, rb, n) != 0) goto done;
    dense_matmul(n, inputs, n, b, rb, gk);
    for (int step = 0; step < DENSE_DOUBLING_STEPS; step++) {
        dense_matmul(n, n, n, gk, hk, w);
        for (int k = 0; k < n; k++) w[k * n + k] += 1.0;
        for (int row = 0; row < n; row++) /* [W^-1 A_k, W^-1 G_k] */
            for (int col = 0; col < n; col++) {
                rhs[row * 2 * n + col] = ak[row * n + col];
                rhs[row * 2 * n + n + col] = gk[row * n + col];
            }
        memcpy(lu, w, sizeof(double) * nn);
        if (dense_solve_many(n, lu, rhs, 2 * n) != 0) goto done;
        for (int row = 0; row < n; row++)
            for (int col = 0; col < n; col++) {
                wa[row * n + col] = rhs[row * 2 * n + col];
                wg[row * n + col] = rhs[row * 2 * n + n + col];
            }
        dense_transpose(n, n, ak, at);
        dense_matmul(n, n, n, hk, wa, t1); /* H_k W^-1 A_k */
        dense_matmul(n, n, n, at, t1, t2);
        double change = max_abs(nn, t2);
        for (size_t k = 0; k < nn; k++) hk[k] += t2[k];
        dense_matmul(n, n, n, wg, at, t1); /* W^-1 G_k A_k^T */
        dense_matmul(n, n, n, ak, t1, t2);
        for (size_t k = 0; k < nn; k++) gk[k] += t2[k];
        dense_matmul(n, n, n, ak, wa, t1);
        memcpy(ak, t1, sizeof(double) * nn);
        double size_h = max_abs(nn, hk);
        if (!all_finite(nn, hk) || !all_finite(nn, gk)) goto done;
        if (change <= 1e-15 * size_h) {
            for (int row = 0; row < n; row++) /* (symmetric to rounding: made exactly so) */
                for (int col = 0; col < n; col++)
                    x[row * n + col] = 0.5 * (hk[row * n + col] + hk[col * n + row]);
            status = 0;
            goto done;
        }
    }
done:
    free(heap);
    return status;
}
