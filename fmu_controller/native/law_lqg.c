/* LQG's part of a standalone controller (controller_core.h), following laws/lqg.py's
 * LqgController: the design model (the nominal plate's modes, x = [q; q']) sampled with the
 * voltages and a modal force held over the step (controller_sampled_plate), the LQR and Kalman
 * gains from the two discrete algebraic Riccati equations, and the current estimator as a
 * discrete linear law from the sensor voltages to the voltages (linear_model.h):
 *     x^ = (I - L C) z + L y,  v = -K x^,  z <- (A - B K) x^.
 *
 * The Riccati equations are solved by the structure-preserving doubling algorithm (Chu, Fan,
 * Lin and Wang, 2004), where the Python law calls scipy's solve_discrete_are (a generalized
 * Schur method): the same stabilising solution, met by another rounding. Doubling's residual
 * is at rounding level; scipy's, at the weights' extremes, is up to 1e-10 of the solution, and
 * the gains differ by that much. */
#include "controller_core.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dense.h"
#include "linear_model.h"

#define NX (2 * N)          /* the design model's states */
#define NS (NX > P ? NX : P) /* the larger of the two Riccati sizes' inputs */
#define DOUBLING_STEPS 100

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

static double largest(int count, const double *x) {
    double most = 0.0;
    for (int k = 0; k < count; k++) most = fmax(most, fabs(x[k]));
    return most;
}

static int all_finite(int count, const double *x) {
    for (int k = 0; k < count; k++)
        if (!isfinite(x[k])) return 0;
    return 1;
}

/* The stabilising solution x (NX x NX) of the discrete algebraic Riccati equation
 *     A^T X A - X - A^T X B (R + B^T X B)^-1 B^T X A + Q = 0
 * (B: NX x inputs, R: inputs x inputs) by doubling: A_0 = A, G_0 = B R^-1 B^T, H_0 = Q,
 * W = I + G_k H_k, A_k+1 = A_k W^-1 A_k, G_k+1 = G_k + A_k W^-1 G_k A_k^T,
 * H_k+1 = H_k + A_k^T H_k W^-1 A_k, H_k -> X quadratically: 0, or -1 without convergence. */
static int riccati(const double *a, const double *b, int inputs, const double *q,
                   const double *r, double *x) {
    double ak[NX * NX], gk[NX * NX], hk[NX * NX], w[NX * NX], lu[NX * NX], rhs[NX * 2 * NX];
    double rb[NS * NX], rr[NS * NS], t1[NX * NX], t2[NX * NX], at[NX * NX];
    memcpy(ak, a, sizeof ak);
    memcpy(hk, q, sizeof hk);
    memcpy(rr, r, sizeof(double) * inputs * inputs);
    dense_transpose(NX, inputs, b, rb); /* R^-1 B^T */
    if (dense_solve_many(inputs, rr, rb, NX) != 0) return -1;
    dense_matmul(NX, inputs, NX, b, rb, gk);
    for (int step = 0; step < DOUBLING_STEPS; step++) {
        dense_matmul(NX, NX, NX, gk, hk, w);
        for (int k = 0; k < NX; k++) w[k * NX + k] += 1.0;
        for (int row = 0; row < NX; row++) /* [W^-1 A_k, W^-1 G_k] */
            for (int col = 0; col < NX; col++) {
                rhs[row * 2 * NX + col] = ak[row * NX + col];
                rhs[row * 2 * NX + NX + col] = gk[row * NX + col];
            }
        memcpy(lu, w, sizeof lu);
        if (dense_solve_many(NX, lu, rhs, 2 * NX) != 0) return -1;
        double wa[NX * NX], wg[NX * NX];
        for (int row = 0; row < NX; row++)
            for (int col = 0; col < NX; col++) {
                wa[row * NX + col] = rhs[row * 2 * NX + col];
                wg[row * NX + col] = rhs[row * 2 * NX + NX + col];
            }
        dense_transpose(NX, NX, ak, at);
        dense_matmul(NX, NX, NX, hk, wa, t1); /* H_k W^-1 A_k */
        dense_matmul(NX, NX, NX, at, t1, t2);
        double change = largest(NX * NX, t2);
        for (int k = 0; k < NX * NX; k++) hk[k] += t2[k];
        dense_matmul(NX, NX, NX, wg, at, t1); /* W^-1 G_k A_k^T */
        dense_matmul(NX, NX, NX, ak, t1, t2);
        for (int k = 0; k < NX * NX; k++) gk[k] += t2[k];
        dense_matmul(NX, NX, NX, ak, wa, t1);
        memcpy(ak, t1, sizeof ak);
        double size_h = largest(NX * NX, hk);
        if (!all_finite(NX * NX, hk) || !all_finite(NX * NX, gk)) return -1;
        if (change <= 1e-15 * size_h) {
            for (int row = 0; row < NX; row++) /* (symmetric to rounding: made exactly so) */
                for (int col = 0; col < NX; col++)
                    x[row * NX + col] = 0.5 * (hk[row * NX + col] + hk[col * NX + row]);
            return 0;
        }
    }
    return -1;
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
    if (riccati(a, b, P, q, r, x) != 0 || riccati(at, ct, P, w, rn, s) != 0) {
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
