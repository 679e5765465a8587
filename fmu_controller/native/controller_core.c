/*
 * A controller's model core in C (model.h), for the standalone controller FMUs: everything
 * fmu_controller.laws.ModalController sets up from its nominal plate and gains, then the same
 * per-step kernel (sk_controller_step) and the same step checks (native_step.c) the Python
 * FMU's native path runs. The law is the build's (CONTROLLER_LAW in model_config.h): DVF, DOB
 * and the three FAT laws (VVEC, FBL, BSC) so far, with the per-mode modal estimator.
 *
 * The numpy code is the reference: the nominal plate is plate_setup.c's (the plate's own
 * setup, linear), estimator.py (the modal filter and the actuators' pseudo-inverses with their
 * conditioning check, each mode's exact zero-order-hold model and its observer gains by
 * Ackermann's formula), laws/base.py (the voltage limits, damping_gains), laws/velocity.py and
 * laws/fat.py (the FAT laws' gains, FBL's Lyapunov matrix, the Chebyshev basis's window,
 * adapt_time's gains, the augmented error's shortfall filter, the inertia estimate and its
 * floor).
 * The tests compare this core with it through the FMUs to 1e-12.
 *
 * Not in this core: the sensor low-pass (sensor_lowpass_hz > 0) and the residual-mode
 * observer (observer_modes > 0), whose designs (a Butterworth filter, a steady-state Kalman
 * filter) have no C form here yet, nor VVEC's adapt_time with the restarted basis window (its
 * gains come from the spectrum of the sampled basis, an FFT). The standalone FMU refuses them
 * by name when its initialization ends; their Python FMUs run them.
 */
#include <complex.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h" /* (fmi2OK, fmi2Discard: the statuses native_step.c returns) */
#include "model.h"
#include "native_step.h"
#include "plate_setup.h"

#define CONDITION_LIMIT 1e4 /* fmu_controller.estimator.CONDITION_LIMIT */
#define MAX_BASIS 100       /* fmu_controller.basis.MAX_BASIS */
#define Q_M_PER_Q_ETA (0.01 / 75.0) /* fmu_controller.laws.fat.Q_M_PER_Q_ETA */
#define IS_FAT (CONTROLLER_LAW == SK_LAW_VVEC || CONTROLLER_LAW == SK_LAW_FBL || \
                CONTROLLER_LAW == SK_LAW_BSC)
#define MAX_STEP_SIZE 1.0   /* fmu_controller.controller_fmu.ControllerSlave.max_step_size */

struct ModelInstance {
    sk_controller kernel;
    ns_plan plan;
    double time;
    int dirty, step_failed;
    int io_of_vr[MODEL_N_VARIABLES];
    PlateStructure plate; /* the nominal (linear) plate */
    double zeta[N];
    double filter[N * P], force_to_voltage[P * N];
    double bandwidth, damping, dob_bandwidth;
    double prepared;      /* the step size the estimator is discretized for (-1: none) */
    double est_gain[3 * N], est_phi[9 * N], est_gamma[3 * N];
    double est_predicted[3 * N], est_current[3 * N];
    int est_started;
    double v_previous[P];
    int has_previous;
    double v[P], u_desired[N], u_applied[N];
    int saturated;
    double g_v[N];
    double d_filtered[N], dob_d[N];
    /* FAT-VVEC: the weights on the basis, what they adapt on, the shortfall filter */
    double w_eta[MAX_BASIS * N], w_m[MAX_BASIS * N * N], w_m_start[MAX_BASIS * N * N];
    double driver[N], regressor[N], phi[MAX_BASIS], q_eta[N], k_ds[N], m_floor[N];
    double driver_matrix[N * 2 * N], chi[2 * N], chi_phi[4 * N], chi_gamma[2 * N];
    int chi_active;
    double pb[2 * N * N];      /* FBL: P B, 2N x N */
    double shortfall_a[4 * N]; /* per mode, the loop's 2 x 2 state matrix (shortfall_dynamics) */
    double work[7 * N + N * N + P];
    double spare[1];      /* what every field of another law points at */
    int spare_int[1];
    int stepped;          /* a step was taken (before it the outputs are zero) */
};

const char *model_identifier(void) { return MODEL_IDENTIFIER; }
const char *model_guid(void) { return MODEL_GUID; }

/* predicted, current (3N each), started, v_previous (P), has_previous, v (P), u_applied (N),
 * saturated, stepped, d_filtered, dob_d (N each); with FAT: w_eta, w_m (for MAX_BASIS basis
 * functions), driver, regressor (N each), phi (MAX_BASIS), chi (2N), chi_active */
#define BASE_STATE (9 * N + 2 * P + 4)
#define FAT_STATE (MAX_BASIS * N + MAX_BASIS * N * N + 4 * N + MAX_BASIS + 1)
#define STATE_SIZE (BASE_STATE + (IS_FAT ? FAT_STATE : 0))
size_t model_state_size(void) { return STATE_SIZE; }

const ModelVariable *model_variables(size_t *count) {
    *count = MODEL_N_VARIABLES;
    return MODEL_VARIABLES;
}

ModelInstance *model_new(void) { return (ModelInstance *)calloc(1, sizeof(ModelInstance)); }

void model_free(ModelInstance *m) {
    if (!m) return;
    plate_structure_free(&m->plate);
    free(m);
}

/* ---- small dense linear algebra ----------------------------------------------------------- */

/* x = A^-1 b for the n x n a (row-major, destroyed) by Gaussian elimination with partial
 * pivoting (LAPACK's dgesv does the same): 0, or -1 if singular. */
static int solve(int n, double *a, double *b) {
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
            double t = b[col];
            b[col] = b[pivot];
            b[pivot] = t;
        }
        for (int r = col + 1; r < n; r++) {
            double f = a[r * n + col] / a[col * n + col];
            for (int k = col; k < n; k++) a[r * n + k] -= f * a[col * n + k];
            b[r] -= f * b[col];
        }
    }
    for (int r = n - 1; r >= 0; r--) {
        double s = b[r];
        for (int k = r + 1; k < n; k++) s -= a[r * n + k] * b[k];
        b[r] = s / a[r * n + r];
    }
    return 0;
}

/* The one-sided Jacobi SVD of the rows x cols a (rows >= cols, row-major, destroyed: it
 * becomes U Sigma): the singular values (descending) in s and V (cols x cols) in v. */
static void jacobi_svd(int rows, int cols, double *a, double *s, double *v) {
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

/* estimator.checked_pinv: the pseudo-inverse (cols x rows of `matrix`, into out) of a P x N
 * sensor or N x P actuator matrix that must have rank N, with its words for a layout that
 * cannot observe or drive the modes: 0, or -1 and why. */
static int checked_pinv(const double *matrix, int rows, int cols, const char *what,
                        double *out, char *why, size_t size) {
    /* the patches along the first axis: rows of a (patches x N) matrix */
    int transposed = cols != N;
    int r = transposed ? cols : rows, c = N;
    if (r < c) {
        snprintf(why, size, "patch layout: %d patch(es) cannot %s %d modes; at least %d "
                 "patches are needed", r, what, N, N);
        return -1;
    }
    double a[P * N], u[P * N], s[N], v[N * N];
    for (int i = 0; i < r; i++)
        for (int j = 0; j < c; j++)
            a[i * c + j] = transposed ? matrix[j * cols + i] : matrix[i * cols + j];
    memcpy(u, a, sizeof(double) * r * c);
    jacobi_svd(r, c, u, s, v);
    double cond = s[c - 1] > 0 ? s[0] / s[c - 1] : INFINITY;
    if (cond > CONDITION_LIMIT) {
        int weakest = 0;
        double least = INFINITY;
        for (int j = 0; j < c; j++) {
            double norm = 0.0;
            for (int i = 0; i < r; i++) norm += a[i * c + j] * a[i * c + j];
            if (sqrt(norm) < least) {
                least = sqrt(norm);
                weakest = j;
            }
        }
        snprintf(why, size, "patch layout cannot %s the modes: the matrix has condition number "
                 "%.3g > %g (mode (%d, %d) is nearly invisible to the patches, for example a "
                 "patch pair on one of its nodal lines); move 'patch_x'/'patch_y'", what, cond,
                 CONDITION_LIMIT, PLATE_MODE_M[weakest], PLATE_MODE_N[weakest]);
        return -1;
    }
    /* pinv(a) = V Sigma^-1 U^T (c x r); of the matrix as given: transposed back */
    for (int i = 0; i < c; i++)
        for (int k = 0; k < r; k++) {
            double sum = 0.0;
            for (int j = 0; j < c; j++) sum += v[i * c + j] * (u[k * c + j] / (s[j] * s[j]));
            if (transposed) out[k * c + i] = sum; /* pinv(a^T) = pinv(a)^T */
            else out[i * r + k] = sum;
        }
    return 0;
}

/* ---- the matrix exponential of a 4 x 4 matrix (scipy.linalg.expm's algorithm) ----------- */

static void matmul4(const double *p, const double *q, double *out) {
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) {
            double sum = 0.0;
            for (int k = 0; k < 4; k++) sum += p[i * 4 + k] * q[k * 4 + j];
            out[i * 4 + j] = sum;
        }
}

static double norm1(const double *a) { /* the largest column sum of |a| */
    double best = 0.0;
    for (int j = 0; j < 4; j++) {
        double sum = 0.0;
        for (int i = 0; i < 4; i++) sum += fabs(a[i * 4 + j]);
        if (sum > best) best = sum;
    }
    return best;
}

/* w <- |A|^T w, `times` times: with w = 1 at the start, max(w) is ||(|A|)^k||_1. */
static void spin(const double *abs_a, double *w, int times) {
    for (int t = 0; t < times; t++) {
        double next[4];
        for (int j = 0; j < 4; j++) {
            double sum = 0.0;
            for (int i = 0; i < 4; i++) sum += abs_a[i * 4 + j] * w[i];
            next[j] = sum;
        }
        for (int j = 0; j < 4; j++) w[j] = next[j];
    }
}

static double largest(const double *w) {
    double best = 0.0;
    for (int j = 0; j < 4; j++)
        if (w[j] > best) best = w[j];
    return best;
}

/* exp(a) for the 4 x 4 a: scaling and squaring with the Pade approximant of degree m and the
 * number of squarings s chosen as Al-Mohy and Higham's algorithm chooses them (SIAM J. Matrix
 * Anal. Appl. 31(3), 2009: the eta_k from exact norms of powers, the backward-error bound from
 * the 1-norms of |A|'s powers), as scipy.linalg.expm does: the same approximant, so the
 * estimator's discrete models equal the Python FMU's to rounding. */
static void expm4(const double *a, double *out) {
    static const double theta[5] = {1.495585217958292e-2, 2.539398330063230e-1,
                                    9.504178996162932e-1, 2.097847961257068e+0, 4.25};
    const double u = ldexp(1.0, -53);
    const double coeff[5] = {u * 100800.0, u * 10059033600.0, u * 4487938430976000.0,
                             u * 5914384781877411840000.0,
                             u * 113250775606021113483283660800000000.0};
    double abs_a[16], w[4] = {1.0, 1.0, 1.0, 1.0};
    for (int i = 0; i < 16; i++) abs_a[i] = fabs(a[i]);
    spin(abs_a, w, 1);
    double norm_a = largest(w);
    double a2[16], a4[16], a6[16], a8[16], a10[16];
    matmul4(a, a, a2);
    matmul4(a2, a2, a4);
    matmul4(a4, a2, a6);
    double d4 = pow(norm1(a4), 0.25), d6 = pow(norm1(a6), 1.0 / 6.0), d8 = 0.0;
    double eta1 = fmax(d4, d6), eta2 = 0.0;
    int m = 13, s = 0, lm;
#define BOUND(k, c) (lm = (int)ceil(log2(largest(w) / norm_a / (c)) / (k)), lm < 0 ? 0 : lm)
    spin(abs_a, w, 6); /* |A|^7 */
    if (eta1 < theta[0] && BOUND(6, coeff[0]) == 0) {
        m = 3;
    } else {
        spin(abs_a, w, 4); /* |A|^11 */
        if (eta1 < theta[1] && BOUND(10, coeff[1]) == 0) {
            m = 5;
        } else {
            matmul4(a4, a4, a8);
            d8 = pow(norm1(a8), 0.125);
            eta2 = fmax(d6, d8);
            spin(abs_a, w, 4); /* |A|^15 */
            if (eta2 < theta[2] && BOUND(14, coeff[2]) == 0) {
                m = 7;
            } else {
                spin(abs_a, w, 4); /* |A|^19 */
                if (eta2 < theta[3] && BOUND(18, coeff[3]) == 0) m = 9;
            }
        }
    }
    if (m == 13) {
        matmul4(a6, a4, a10);
        double d10 = pow(norm1(a10), 0.1);
        double eta4 = fmin(eta2, fmax(d8, d10));
        s = (int)ceil(log2(eta4 / theta[4]));
        s = s < 0 ? 0 : s;
        if (s) {
            for (int i = 0; i < 16; i++) abs_a[i] *= ldexp(1.0, -s);
            for (int j = 0; j < 4; j++) w[j] *= ldexp(1.0, -19 * s);
            norm_a *= ldexp(1.0, -s);
        }
        spin(abs_a, w, 8); /* |A|^27 of the scaled A */
        s += BOUND(26.0, coeff[4]);
    }
#undef BOUND
    double x[16], x2[16], x4[16], x6[16], x8[16];
    for (int i = 0; i < 16; i++) { /* the scaled powers (exact: powers of two) */
        x[i] = a[i] * ldexp(1.0, -s);
        x2[i] = a2[i] * ldexp(1.0, -2 * s);
        x4[i] = a4[i] * ldexp(1.0, -4 * s);
        x6[i] = a6[i] * ldexp(1.0, -6 * s);
        x8[i] = m == 9 ? a8[i] : 0.0;
    }
    double inner[16], v[16], u_m[16], t[16];
    /* U = A (sum of the odd coefficients' powers), V = the even ones' */
    if (m == 3) {
        for (int i = 0; i < 16; i++) {
            inner[i] = x2[i] + (i % 5 == 0 ? 60.0 : 0.0);
            v[i] = 12.0 * x2[i] + (i % 5 == 0 ? 120.0 : 0.0);
        }
    } else if (m == 5) {
        for (int i = 0; i < 16; i++) {
            inner[i] = x4[i] + 420.0 * x2[i] + (i % 5 == 0 ? 15120.0 : 0.0);
            v[i] = 30.0 * x4[i] + 3360.0 * x2[i] + (i % 5 == 0 ? 30240.0 : 0.0);
        }
    } else if (m == 7) {
        for (int i = 0; i < 16; i++) {
            inner[i] = x6[i] + 1512.0 * x4[i] + 277200.0 * x2[i] + (i % 5 == 0 ? 8648640.0 : 0.0);
            v[i] = 56.0 * x6[i] + 25200.0 * x4[i] + 1995840.0 * x2[i] +
                   (i % 5 == 0 ? 17297280.0 : 0.0);
        }
    } else if (m == 9) {
        for (int i = 0; i < 16; i++) {
            inner[i] = x8[i] + 3960.0 * x6[i] + 2162160.0 * x4[i] + 302702400.0 * x2[i] +
                       (i % 5 == 0 ? 8821612800.0 : 0.0);
            v[i] = 90.0 * x8[i] + 110880.0 * x6[i] + 30270240.0 * x4[i] + 2075673600.0 * x2[i] +
                   (i % 5 == 0 ? 17643225600.0 : 0.0);
        }
    } else {
        static const double b[13] = {
            64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
            129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
            40840800.0, 960960.0, 16380.0, 182.0};
        double high_u[16], high_v[16];
        for (int i = 0; i < 16; i++) {
            high_u[i] = x6[i] + b[11] * x4[i] + b[9] * x2[i];
            high_v[i] = b[12] * x6[i] + b[10] * x4[i] + b[8] * x2[i];
        }
        matmul4(x6, high_u, inner);
        matmul4(x6, high_v, v);
        for (int i = 0; i < 16; i++) {
            inner[i] += b[7] * x6[i] + b[5] * x4[i] + b[3] * x2[i] + (i % 5 == 0 ? b[1] : 0.0);
            v[i] += b[6] * x6[i] + b[4] * x4[i] + b[2] * x2[i] + (i % 5 == 0 ? b[0] : 0.0);
        }
    }
    matmul4(x, inner, u_m);
    /* exp(A) ~ (V - U)^-1 (V + U) = I + 2 (V - U)^-1 U, column by column */
    for (int j = 0; j < 4; j++) {
        double lhs[16], rhs[4];
        for (int i = 0; i < 16; i++) lhs[i] = v[i] - u_m[i];
        for (int i = 0; i < 4; i++) rhs[i] = u_m[i * 4 + j];
        solve(4, lhs, rhs);
        for (int i = 0; i < 4; i++) out[i * 4 + j] = 2.0 * rhs[i] + (i == j ? 1.0 : 0.0);
    }
    for (int k = 0; k < s; k++) {
        memcpy(t, out, sizeof t);
        matmul4(t, t, out);
    }
}

/* exp(a) of a 3 x 3 matrix: as the 4 x 4 one padded with a zero row and column (the padding
 * changes no norm of any power, so the algorithm chooses as it does for the 3 x 3 matrix). */
static void expm3(const double *a, double *out) {
    double padded[16] = {0}, e[16];
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) padded[4 * r + c] = a[3 * r + c];
    expm4(padded, e);
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) out[3 * r + c] = e[4 * r + c];
}

/* ---- the estimator's discretization (estimator.ModalEstimator._discretize) ---------------- */

static void discretize(ModelInstance *m, double dt) {
    double rot = sqrt(fmax(0.0, 1 - pow(m->damping, 2)));
    double complex poles[3] = {cexp(dt * m->bandwidth * (-m->damping + rot * I)),
                               cexp(dt * m->bandwidth * (-m->damping - rot * I)),
                               cexp(dt * m->bandwidth * -1.0)};
    double scale[3] = {1.0, dt, dt * dt};
    for (int i = 0; i < N; i++) {
        double omega = m->plate.omega[i], mass = m->plate.mass[i];
        double aug[16] = {0}, e[16];
        aug[0 * 4 + 1] = 1.0;
        aug[1 * 4 + 0] = -pow(omega, 2);
        aug[1 * 4 + 1] = -2 * m->zeta[i] * omega;
        aug[1 * 4 + 2] = 1.0;
        aug[1 * 4 + 3] = 1.0 / mass;
        for (int k = 0; k < 16; k++) aug[k] *= dt;
        expm4(aug, e);
        double *phi = m->est_phi + 9 * i;
        for (int r = 0; r < 3; r++) {
            for (int c = 0; c < 3; c++) phi[3 * r + c] = e[r * 4 + c];
            m->est_gamma[3 * i + r] = e[r * 4 + 3];
        }
        /* Ackermann on the scaled states: K = p(A) O^-1 e_3, A = S Phi S^-1, c = [1 0 0] */
        double a[9];
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 3; c++) a[3 * r + c] = (scale[r] * phi[3 * r + c]) * (1 / scale[c]);
        double obs[9] = {1.0, 0.0, 0.0};
        for (int c = 0; c < 3; c++) obs[3 + c] = a[c];
        for (int c = 0; c < 3; c++) obs[6 + c] = a[0] * a[c] + a[1] * a[3 + c] + a[2] * a[6 + c];
        double unit[3] = {0.0, 0.0, 1.0};
        solve(3, obs, unit);
        double complex poly[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, next[9];
        for (int z = 0; z < 3; z++) {
            for (int r = 0; r < 3; r++)
                for (int c = 0; c < 3; c++) {
                    double complex sum = 0;
                    for (int k = 0; k < 3; k++)
                        sum += poly[3 * r + k] * (a[3 * k + c] - (k == c ? poles[z] : 0));
                    next[3 * r + c] = sum;
                }
            memcpy(poly, next, sizeof poly);
        }
        double k_gain[3], phi_copy[9];
        for (int r = 0; r < 3; r++) {
            double sum = 0.0;
            for (int c = 0; c < 3; c++) sum += creal(poly[3 * r + c]) * unit[c];
            k_gain[r] = sum / scale[r];
        }
        memcpy(phi_copy, phi, sizeof phi_copy);
        solve(3, phi_copy, k_gain); /* L = Phi^-1 K */
        for (int r = 0; r < 3; r++) m->est_gain[3 * i + r] = k_gain[r];
    }
    if (CONTROLLER_LAW == SK_LAW_DOB) m->kernel.dob_alpha = 1.0 - exp(-m->dob_bandwidth * dt);
    if (IS_FAT && m->kernel.saturation_adaptation) /* FatController.shortfall_filter */
        for (int i = 0; i < N; i++) {
            const double *a = m->shortfall_a + 4 * i;
            double aug[9] = {a[0] * dt, a[1] * dt, 0.0, a[2] * dt, a[3] * dt, 1.0 * dt,
                             0.0, 0.0, 0.0}, e[9];
            expm3(aug, e);
            m->chi_phi[4 * i] = e[0];
            m->chi_phi[4 * i + 1] = e[1];
            m->chi_phi[4 * i + 2] = e[3];
            m->chi_phi[4 * i + 3] = e[4];
            m->chi_gamma[2 * i] = e[2];
            m->chi_gamma[2 * i + 1] = e[5];
        }
    m->prepared = dt;
    m->plan.prepared_step = dt;
}

/* ---- the parameters ------------------------------------------------------------------- */

/* The nominal plate: the controller's plate parameters, the others at the plate's defaults
 * (controller_fmu.nominal_plate; the load, probe and initial state do not enter the law). */
static Params nominal_of(const double *v) {
    Params p;
    memset(&p, 0, sizeof p);
    p.a = v[VR_a]; p.b = v[VR_b]; p.h = v[VR_h]; p.E = v[VR_E]; p.rho = v[VR_rho];
    p.nu = v[VR_nu]; p.patch_a = v[VR_patch_a]; p.patch_b = v[VR_patch_b];
    p.patch_h = v[VR_patch_h]; p.E_p = v[VR_E_p]; p.rho_p = v[VR_rho_p]; p.nu_p = v[VR_nu_p];
    p.d31 = v[VR_d31]; p.eps33 = v[VR_eps33];
    p.patch_model = (int)v[VR_patch_model];
    p.load_x = p.probe_x = p.a / 2;
    p.load_y = p.probe_y = p.b / 2;
    p.max_phase_step = 0.16;
    static const double zeros[N] = {0};
    p.zeta = v + VR_zeta; p.q0 = zeros; p.qd0 = zeros;
    p.patch_x = v + VR_patch_x; p.patch_y = v + VR_patch_y;
    return p;
}

static void publish(const ModelInstance *m, double *values) {
    for (int k = 0; k < P; k++) values[VR_v_act + k] = m->stepped ? m->v[k] : 0.0;
    for (int i = 0; i < N; i++) {
        values[VR_q_hat + i] = m->stepped ? m->est_current[3 * i] : 0.0;
        values[VR_qd_hat + i] = m->stepped ? m->est_current[3 * i + 1] : 0.0;
    }
}

/* laws/base.damping_gains for one mode: the gain c - robust that adds the damping ratio
 * zeta_add to a mode of mass m and stiffness k when the law's linear part is c (q' + slope q). */
#if CONTROLLER_LAW != SK_LAW_BSC && CONTROLLER_LAW != SK_LAW_FBL /* (they have no zeta_add) */
static double damping_gain(double zeta_add, double mass, double stiffness, double slope,
                           double robust) {
    double z2m = 2 * pow(zeta_add, 2) * mass;
    double total = z2m * slope + sqrt(pow(z2m * slope, 2) + 2 * z2m * stiffness);
    return total - robust;
}
#endif

#if IS_FAT
/* numpy's sum of a short vector (pairwise: eight running sums for 8 <= n <= 128), so a sum
 * of many terms rounds as the reference's does. */
static double numpy_sum(const double *x, int n) {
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

/* The FAT laws' setup (laws/fat.py: FatController.setup, derive_gains, reset_law, the kernel
 * binding, and VvecController's or BscController's own): 0, or -1 and why. */
static int fat_setup(ModelInstance *m, const double *values, char *why, size_t size) {
    const PlateStructure *ps = &m->plate;
    sk_controller *c = &m->kernel;
    double period = values[VR_period];
    int nb = (int)values[VR_fat_n];
    int mapping = period > 0 ? 1 : (int)values[VR_fat_mapping];
    double window = period > 0 ? period : values[VR_fat_window];
    double basis_period = mapping == 0 ? 2.0 * window : window;
    double kappa = values[VR_kappa], boundary = values[VR_Phi], robust = kappa / boundary;
    /* the linear parts (linear_parts()): the driver d_p q + d_v q' the weights adapt on, and the
     * diagonal of the law's feedback on q and q' without its adaptation */
    double d_p, d_v = 1.0, feedback_q[N], feedback_qd[N], initial_mass_ratio = 0.0;
#if CONTROLLER_LAW == SK_LAW_VVEC
    double lambda = values[VR_Lambda], zeta_add = values[VR_zeta_add];
    for (int i = 0; i < N; i++) {
        m->k_ds[i] = values[VR_K_ds];
        if (zeta_add > 0) {
            m->k_ds[i] = damping_gain(zeta_add, ps->mass[i], ps->stiffness[i], lambda, robust);
            if (m->k_ds[i] <= 0) {
                snprintf(why, size, "parameter 'zeta_add' = %g is below what the robust term "
                         "kappa/Phi = %g N s/m already adds; lower 'kappa' or raise 'zeta_add'",
                         zeta_add, robust);
                return -1;
            }
        }
        feedback_q[i] = 0.0 - (m->k_ds[i] + robust) * lambda;
        feedback_qd[i] = 0.0 - (m->k_ds[i] + robust);
        m->m_floor[i] = 0.0;
    }
    d_p = lambda;
    c->Lambda = lambda;
    c->has_floor = 0;
#elif CONTROLLER_LAW == SK_LAW_FBL
    /* v = -K_d q' - K_p q, the weights adapt on y = B^T P [q; q'] with A^T P + P A = -Theta I
     * for the error dynamics A = [[0, I], [-K_p I, -K_d I]]: P = P2 (x) I, P2 the 2 x 2
     * solution, in closed form (scipy's Schur method gives it to rounding) */
    double m_ref = numpy_sum(ps->mass, N) / N;
    double k_d = values[VR_K_d] > 0 ? values[VR_K_d] : 300.0 / m_ref;
    double k_p = values[VR_K_p] > 0 ? values[VR_K_p] : 300.0 * 20.0 / m_ref;
    double theta = values[VR_Theta];
    (void)robust; /* (FBL's linear parts have no robust term) */
    double p12 = theta / (2 * k_p), p22 = (2 * p12 + theta) / (2 * k_d);
    double p11 = k_d * p12 + k_p * p22;
    if (!(p11 > 0 && p11 * p22 - p12 * p12 > 0)) {
        snprintf(why, size, "parameters 'K_p', 'K_d': the error dynamics are not stable (the "
                 "Lyapunov matrix P is not positive definite)");
        return -1;
    }
    for (int r = 0; r < 2 * N; r++) /* P B (2N x N) with B = [0; I] */
        for (int i = 0; i < N; i++)
            m->pb[r * N + i] = r == i ? p12 : r == N + i ? p22 : 0.0;
    int has_floor = 0;
    for (int i = 0; i < N; i++) {
        feedback_q[i] = ps->mass[i] * -k_p;
        feedback_qd[i] = ps->mass[i] * -k_d;
        m->m_floor[i] = values[VR_m_min_ratio] * ps->mass[i];
        has_floor |= m->m_floor[i] > 0;
    }
    d_p = p12;
    d_v = p22;
    c->K_p = k_p;
    c->K_d = k_d;
    c->has_floor = has_floor;
    initial_mass_ratio = 1.0;
#else /* BSC: z2 = q' + c1 q, nu = -c1 q' - q - c2 z2, the inertia estimate from the nominal */
    double c1 = values[VR_c1], c2 = values[VR_c2];
    if (!(c2 > 0)) { /* the VVEC-equivalent default: K_ds / mean(m_nom) - c1, at least 1 */
        double equivalent = 300.0 / (numpy_sum(ps->mass, N) / N);
        c2 = fmax(equivalent - c1, 1.0);
    }
    int has_floor = 0;
    for (int i = 0; i < N; i++) {
        feedback_q[i] = ps->mass[i] * ((-1.0) - c2 * c1) - robust * c1;
        feedback_qd[i] = ps->mass[i] * ((-c1) - c2 * 1.0) - robust * 1.0;
        m->m_floor[i] = values[VR_m_min_ratio] * ps->mass[i];
        has_floor |= m->m_floor[i] > 0;
    }
    d_p = c1;
    c->c1 = c1;
    c->c2 = c2;
    c->has_floor = has_floor;
    initial_mass_ratio = 1.0;
#endif
    double q_m = values[VR_Q_M];
    for (int i = 0; i < N; i++) m->q_eta[i] = values[VR_Q_eta];
    double tau = values[VR_adapt_time];
    if (tau > 0) {
        if (tau < 5 * basis_period) {
            snprintf(why, size, "parameter 'adapt_time' = %g s is shorter than 5 periods of the "
                     "basis (%g s; the period is 2 fat_window for fold, the window for "
                     "restart): the adaptation's kernel does not average over it; shorten "
                     "'fat_window' or choose a longer 'adapt_time'", tau, 5 * basis_period);
            return -1;
        }
        if (mapping != 0) {
            snprintf(why, size, "parameter 'adapt_time' must be 0 with the restarted basis "
                     "window (fat_mapping = 1 or period > 0) in this standalone FMU (its gains "
                     "come from the sampled basis's spectrum, which its C core does not "
                     "compute; its Python FMU does) (got %g)", tau);
            return -1;
        }
        /* adaptation_gains: Q = (k + k_fb) / (C (d_p tau - d_v)) */
        double lever = d_p * tau - d_v;
        if (lever <= 0) {
            char shortest[40];
            snprintf(shortest, sizeof shortest, "%.3g", d_v / d_p);
            snprintf(why, size, "parameter 'adapt_time' = %g s is too short: it must exceed %s "
                     "s (the sliding surface's own time constant)", tau, shortest);
            return -1;
        }
        /* kernel_weight for fold: c_0 = 1, c_k = 1/2 at omega_k = k pi / window */
        double terms[MAX_BASIS];
        for (int k = 0; k < nb; k++) {
            double omega = k * M_PI / window;
            terms[k] = (k == 0 ? 1.0 : 0.5) / (1.0 + pow(omega * tau, 2));
        }
        double weight = numpy_sum(terms, nb);
        for (int i = 0; i < N; i++)
            m->q_eta[i] = (ps->stiffness[i] - feedback_q[i]) / (weight * lever);
        q_m = m->q_eta[0] * Q_M_PER_Q_ETA;
    }
    /* the driver [d_p I, d_v I] [q; q'], and the loop a force shortfall goes through */
    for (int i = 0; i < N; i++) {
        for (int j = 0; j < 2 * N; j++)
            m->driver_matrix[i * 2 * N + j] = j == i ? d_p : j == N + i ? d_v : 0.0;
        double stiffness = ps->stiffness[i] - feedback_q[i];
        double damping = 2.0 * m->zeta[i] * ps->omega[i] * ps->mass[i] - feedback_qd[i];
        m->shortfall_a[4 * i] = 0.0;
        m->shortfall_a[4 * i + 1] = 1.0;
        m->shortfall_a[4 * i + 2] = -stiffness / ps->mass[i];
        m->shortfall_a[4 * i + 3] = -damping / ps->mass[i];
    }
    /* reset_law: no weights but M^(0) = initial_mass_ratio M_nom, the basis at t = 0 */
    memset(m->w_eta, 0, sizeof m->w_eta);
    memset(m->w_m, 0, sizeof m->w_m);
    for (int i = 0; i < N; i++) m->w_m[i * (N + 1)] = initial_mass_ratio * ps->mass[i];
    memcpy(m->w_m_start, m->w_m, sizeof m->w_m);
    double angle = acos(fmin(1.0, fmax(-1.0, mapping == 0 ? cos(0.0) : -1.0)));
    for (int k = 0; k < nb; k++) m->phi[k] = cos(k * angle);
    c->n_basis = nb;
    c->mapping = mapping;
    c->window = window;
    c->adaptation_sign = -1.0;
    c->Q_M = q_m;
    c->kappa = kappa;
    c->Phi = boundary;
    c->drift = (int)values[VR_drift];
    c->w_max = values[VR_w_max];
    c->m_max = values[VR_m_max];
    c->sigma_leak = values[VR_sigma_leak];
    c->saturation_adaptation = (int)values[VR_saturation_adaptation];
    return 0;
}
#endif

int model_build(ModelInstance *m, double *values, char *why, size_t size) {
    if (values[VR_observer_modes] != 0) {
        snprintf(why, size, "parameter 'observer_modes' must be 0 in this standalone FMU (the "
                 "residual-mode observer's Kalman design is not in its C core; its Python FMU "
                 "has it) (got %.0f)", values[VR_observer_modes]);
        return -1;
    }
    if (values[VR_sensor_lowpass_hz] != 0) {
        char got[40];
        snprintf(why, size, "parameter 'sensor_lowpass_hz' must be 0 in this standalone FMU "
                 "(the sensor low-pass's Butterworth design is not in its C core; its Python "
                 "FMU has it) (got %s)", plate_number(values[VR_sensor_lowpass_hz], got));
        return -1;
    }
    Params p = nominal_of(values);
    if (plate_validate(&p, why, size) != 0) return -1;
    PlateStructure *ps = &m->plate;
    if (plate_structure(ps, &p, 0, why, size) != 0) return -1;
    for (int i = 0; i < N; i++) m->zeta[i] = p.zeta[i];
    if (checked_pinv(ps->sensor, P, N, "observe", m->filter, why, size) != 0 ||
        checked_pinv(ps->actuator, N, P, "drive", m->force_to_voltage, why, size) != 0)
        return -1;
    m->bandwidth = values[VR_est_bandwidth];
    m->damping = values[VR_est_damping];
    double v_max = values[VR_v_max], field = values[VR_E_max] * p.patch_h, limit = 0.0;
    if (v_max > 0) limit = v_max;
    if (field > 0) limit = limit > 0 ? fmin(limit, field) : field;
    sk_controller *c = &m->kernel;
    memset(c, 0, sizeof *c);
#if IS_FAT
    if (fat_setup(m, values, why, size) != 0) return -1;
#else
    /* the law's gains (laws/velocity.py): G_v on every mode, or what adds zeta_add */
    double zeta_add = values[VR_zeta_add];
    for (int i = 0; i < N; i++) {
        if (zeta_add > 0) m->g_v[i] = damping_gain(zeta_add, ps->mass[i], ps->stiffness[i],
                                                   0.0, 0.0);
        else m->g_v[i] = values[VR_G_v];
    }
#endif
    c->law = CONTROLLER_LAW;
    c->n = N;
    c->n_patches = P;
    c->est_filter = m->filter;
    c->est_gain = m->est_gain;
    c->est_phi = m->est_phi;
    c->est_gamma = m->est_gamma;
    c->est_predicted = m->est_predicted;
    c->est_current = m->est_current;
    c->est_started = &m->est_started;
    c->force_to_voltage = m->force_to_voltage;
    c->actuator = ps->actuator;
    c->v_limit = limit;
    c->slew_rate = values[VR_slew_rate];
    c->v_previous = m->v_previous;
    c->has_previous = &m->has_previous;
    c->v = m->v;
    c->u_desired = m->u_desired;
    c->u_applied = m->u_applied;
    c->saturated = &m->saturated;
    c->g_v = m->g_v;
    c->mass = ps->mass;
    c->d_filtered = m->d_filtered;
    c->dob_d = m->dob_d;
#ifdef VR_dob_share
    c->dob_share = values[VR_dob_share];
    m->dob_bandwidth = values[VR_dob_bandwidth];
#endif
    c->work = m->work;
    /* every other law's field at a spare element (the kernel reads only its law's) */
    double *spare = m->spare;
    int *spare_int = m->spare_int;
    c->q_eta = c->w_m_start = c->m_floor = c->driver_matrix = c->chi_phi = c->chi_gamma = spare;
    c->w_eta = c->w_m = c->driver = c->regressor = c->phi = c->chi = spare;
    c->k_ds = c->PB = c->stiffness = c->ppf_phi = c->ppf_gamma = spare;
    c->xi = c->ppf_q = spare;
    c->lin_A = c->lin_B = c->lin_C = c->lin_D = spare;
    c->lin_z = c->lin_e = c->lin_next = spare;
    c->ff_omega = c->ff_gain_re = c->ff_gain_im = spare;
    c->ff_w_re = c->ff_w_im = c->ff_phase = spare;
    c->flat_fa = c->flat_fb = c->flat_fc = c->flat_fd = spare;
    c->flat_start_lowpass = c->flat_start_state = spare;
    c->flat_W = c->flat_H = c->flat_G = c->flat_phi = c->flat_gamma = spare;
    c->flat_predicted = c->flat_corrected = c->flat_lowpass_state = c->flat_work = spare;
    c->flat_pick = spare_int;
    c->chi_active = spare_int;
#if IS_FAT
    c->w_eta = m->w_eta;
    c->w_m = m->w_m;
    c->w_m_start = m->w_m_start;
    c->driver = m->driver;
    c->regressor = m->regressor;
    c->phi = m->phi;
    c->q_eta = m->q_eta;
    c->k_ds = m->k_ds;
    c->m_floor = m->m_floor;
    c->driver_matrix = m->driver_matrix;
    c->chi = m->chi;
    c->chi_phi = m->chi_phi;
    c->chi_gamma = m->chi_gamma;
    c->chi_active = &m->chi_active;
    c->PB = m->pb;
#endif
    /* native_step.c's controller step, on the value table: inputs v_sens, then outputs */
    for (int k = 0; k < MODEL_N_VARIABLES; k++) m->io_of_vr[k] = -1;
    for (int k = 0; k < VR_qd_hat + N; k++) m->io_of_vr[k] = k;
    ns_plan *plan = &m->plan;
    plan->kind = NS_CONTROLLER;
    plan->kernel = c;
    plan->n_inputs = P;
    plan->n_outputs = P + 2 * N;
    plan->io_of_vr = m->io_of_vr;
    plan->n_vr = MODEL_N_VARIABLES;
    plan->time = &m->time;
    plan->dirty = &m->dirty;
    plan->step_failed = &m->step_failed;
    m->prepared = -1.0;
    plan->prepared_step = -1.0;
    publish(m, values);
    return 0;
}

int model_retune(ModelInstance *m, double *values, char *why, size_t size) {
    (void)m; (void)values; (void)why; (void)size; /* (a controller has no tunable parameter) */
    return 0;
}

int model_step(ModelInstance *m, double *values, double t, double h, void *context,
               model_logger *log) {
    if (h > MAX_STEP_SIZE) { /* the host may retry with shorter steps */
        char message[256], got[40];
        snprintf(message, sizeof message, "communication step size %s s is longer than this "
                 "FMU's limit of %g s; nothing was done", plate_number(h, got), MAX_STEP_SIZE);
        log(context, fmi2Discard, message);
        return MODEL_DISCARD;
    }
    /* A step size that differs from the prepared one by rounding only keeps the
     * discretization (native_step.c); another one is discretized anew. */
    if (!(fabs(h - m->prepared) <= 1e-12 * m->prepared)) discretize(m, h);
    m->plan.io = values;
    int status = ns_do_step(&m->plan, t, h, context, log);
    m->stepped = 1;
    return status == fmi2OK ? MODEL_OK : status == fmi2Discard ? MODEL_DISCARD : MODEL_ERROR;
}

void model_save(const ModelInstance *m, double *state) {
    double *s = state;
    for (int k = 0; k < 3 * N; k++) *s++ = m->est_predicted[k];
    for (int k = 0; k < 3 * N; k++) *s++ = m->est_current[k];
    *s++ = m->est_started;
    for (int k = 0; k < P; k++) *s++ = m->v_previous[k];
    *s++ = m->has_previous;
    for (int k = 0; k < P; k++) *s++ = m->v[k];
    for (int i = 0; i < N; i++) *s++ = m->u_applied[i];
    *s++ = m->saturated;
    *s++ = m->stepped;
    for (int i = 0; i < N; i++) *s++ = m->d_filtered[i];
    for (int i = 0; i < N; i++) *s++ = m->dob_d[i];
#if IS_FAT
    for (int k = 0; k < MAX_BASIS * N; k++) *s++ = m->w_eta[k];
    for (int k = 0; k < MAX_BASIS * N * N; k++) *s++ = m->w_m[k];
    for (int i = 0; i < N; i++) *s++ = m->driver[i];
    for (int i = 0; i < N; i++) *s++ = m->regressor[i];
    for (int k = 0; k < MAX_BASIS; k++) *s++ = m->phi[k];
    for (int k = 0; k < 2 * N; k++) *s++ = m->chi[k];
    *s++ = m->chi_active;
#endif
}

int model_load(ModelInstance *m, double *values, const double *state, char *why, size_t size) {
    for (int k = 0; k < STATE_SIZE; k++)
        if (!isfinite(state[k])) {
            snprintf(why, size, "its controller state is not finite");
            return -1;
        }
    const double *s = state;
    for (int k = 0; k < 3 * N; k++) m->est_predicted[k] = *s++;
    for (int k = 0; k < 3 * N; k++) m->est_current[k] = *s++;
    m->est_started = *s++ != 0.0;
    for (int k = 0; k < P; k++) m->v_previous[k] = *s++;
    m->has_previous = *s++ != 0.0;
    for (int k = 0; k < P; k++) m->v[k] = *s++;
    for (int i = 0; i < N; i++) m->u_applied[i] = *s++;
    m->saturated = *s++ != 0.0;
    m->stepped = *s++ != 0.0;
    for (int i = 0; i < N; i++) m->d_filtered[i] = *s++;
    for (int i = 0; i < N; i++) m->dob_d[i] = *s++;
#if IS_FAT
    for (int k = 0; k < MAX_BASIS * N; k++) m->w_eta[k] = *s++;
    for (int k = 0; k < MAX_BASIS * N * N; k++) m->w_m[k] = *s++;
    for (int i = 0; i < N; i++) m->driver[i] = *s++;
    for (int i = 0; i < N; i++) m->regressor[i] = *s++;
    for (int k = 0; k < MAX_BASIS; k++) m->phi[k] = *s++;
    for (int k = 0; k < 2 * N; k++) m->chi[k] = *s++;
    m->chi_active = *s++ != 0.0;
#endif
    publish(m, values);
    return 0;
}
