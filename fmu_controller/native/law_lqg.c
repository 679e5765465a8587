/* LQG's part of a standalone controller (controller_core.h), following laws/lqg.py's
 * LqgController: the design model (the nominal plate's modes, x = [q; q']) sampled with the
 * voltages and a modal force held over the step (controller_sampled_plate), the LQR and Kalman
 * gains from the two discrete algebraic Riccati equations, and the current estimator as a
 * discrete linear law from the sensor voltages to the voltages (linear_model.h):
 *     x^ = (I - L C) z + L y,  v = -K x^,  z <- (A - B K) x^.
 *
 * The Riccati equations are solved by doubling (dense_riccati), where the Python law refines
 * scipy's Schur solution by Newton's method: both reach the stabilising solution to rounding. */
#include "controller_core.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dense.h"
#include "linear_model.h"

#define NX (2 * N) /* the design model's states */

struct LawData {
    LinearModel lin;
    double deflection, voltage, force, noise;
};

LawData *law_new(void) { return (LawData *)calloc(1, sizeof(LawData)); }

void law_free(LawData *d) {
    if (d) linear_model_free(&d->lin);
    free(d);
}

int law_setup(ModelInstance *m, LawData *d, const double *values, char *why, size_t size) {
    d->deflection = values[VR_lqr_deflection];
    d->voltage = values[VR_lqr_voltage];
    d->force = values[VR_kf_force];
    d->noise = values[VR_kf_noise];
    if (linear_model_alloc(&d->lin, NX, P, P) != 0) {
        snprintf(why, size, "out of memory for LQG's model");
        return -1;
    }
    linear_model_bind(&d->lin, &m->kernel, 1, 0);
    return 0;
}

int law_discretize(ModelInstance *m, LawData *d, double h, char *why, size_t size) {
    double a[NX * NX], b[NX * P], g[NX * N], c[P * NX];
    controller_sampled_plate(m, h, a, b, g, c);
    double q[NX * NX], r[P * P], x[NX * NX], w[NX * NX], rn[P * P], s[NX * NX];
    memset(q, 0, sizeof q);
    memset(r, 0, sizeof r);
    memset(rn, 0, sizeof rn);
    double deflection2 = pow(d->deflection, 2), force2 = pow(d->force, 2);
    for (int i = 0; i < N; i++) { /* Bryson's weights */
        q[i * NX + i] = 1.0 / deflection2;
        q[(N + i) * NX + N + i] = (1.0 / pow(m->plate.omega[i], 2)) / deflection2;
    }
    for (int k = 0; k < P; k++) {
        r[k * P + k] = 1.0 / pow(d->voltage, 2);
        rn[k * P + k] = pow(d->noise, 2);
    }
    double gt[N * NX], at[NX * NX], ct[NX * P];
    dense_transpose(NX, N, g, gt);
    dense_matmul(NX, N, NX, g, gt, w);
    for (int k = 0; k < NX * NX; k++) w[k] *= force2;
    dense_transpose(NX, NX, a, at);
    dense_transpose(P, NX, c, ct);
    if (dense_riccati(NX, P, a, b, q, r, x) != 0 || dense_riccati(NX, P, at, ct, w, rn, s) != 0) {
        char step[40];
        snprintf(why, size, "parameters 'lqr_deflection', 'lqr_voltage', 'kf_force', "
                 "'kf_noise': the Riccati equations have no stabilising solution at step %s s "
                 "(the doubling iteration did not converge); move the weights toward their "
                 "defaults", plate_number(h, step));
        return -1;
    }
    /* K = (R + B^T X B)^-1 B^T X A (P x NX) */
    double bt[P * NX], btx[P * NX], lhs[P * P], k_gain[P * NX];
    dense_transpose(NX, P, b, bt);
    dense_matmul(P, NX, NX, bt, x, btx);
    dense_matmul(P, NX, P, btx, b, lhs);
    for (int k = 0; k < P * P; k++) lhs[k] += r[k];
    dense_matmul(P, NX, NX, btx, a, k_gain);
    if (dense_solve_many(P, lhs, k_gain, NX) != 0) goto singular;
    /* L = S C^T (C S C^T + R_n)^-1 (NX x P): L^T = (C S C^T + R_n)^-T C S^T */
    double sct[NX * P], inner[P * P], innert[P * P], lt[P * NX], ell[NX * P];
    dense_matmul(NX, NX, P, s, ct, sct);
    dense_matmul(P, NX, P, c, sct, inner);
    for (int k = 0; k < P * P; k++) inner[k] += rn[k];
    dense_transpose(P, P, inner, innert);
    dense_transpose(NX, P, sct, lt);
    if (dense_solve_many(P, innert, lt, NX) != 0) goto singular;
    dense_transpose(P, NX, lt, ell);
    /* the law: correct = I - L C, closed = A - B K */
    double correct[NX * NX], closed[NX * NX], bk[NX * NX];
    dense_matmul(NX, P, NX, ell, c, correct);
    for (int k = 0; k < NX * NX; k++) correct[k] = -correct[k];
    for (int k = 0; k < NX; k++) correct[k * NX + k] += 1.0;
    dense_matmul(NX, P, NX, b, k_gain, bk);
    for (int k = 0; k < NX * NX; k++) closed[k] = a[k] - bk[k];
    LinearModel *lin = &d->lin;
    dense_matmul(NX, NX, NX, closed, correct, lin->A);
    dense_matmul(NX, NX, P, closed, ell, lin->B);
    dense_matmul(P, NX, NX, k_gain, correct, lin->C);
    dense_matmul(P, NX, P, k_gain, ell, lin->D);
    for (int k = 0; k < P * NX; k++) lin->C[k] = -lin->C[k];
    for (int k = 0; k < P * P; k++) lin->D[k] = -lin->D[k];
    return 0;
singular:
    snprintf(why, size, "parameters 'lqr_deflection', 'lqr_voltage', 'kf_force', 'kf_noise': "
             "LQG's gains are singular at these weights; move them toward their defaults");
    return -1;
}

size_t law_state_size(void) { return NX; } /* the design model's state estimate z */

void law_save(const LawData *d, double *state) {
    for (int k = 0; k < NX; k++) state[k] = d->lin.z[k];
}

void law_load(LawData *d, const double *state) {
    for (int k = 0; k < NX; k++) d->lin.z[k] = state[k];
}
