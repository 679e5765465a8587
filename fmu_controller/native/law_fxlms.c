/* FxLMS's part of a standalone controller (controller_core.h), following laws/fxlms.py's
 * FxlmsController: DVF's -G_v q^' under a feedforward sum_k Re(W_k e^{j w_k t}) at the
 * harmonics w_k = 2 pi k / period, the weights moved by the secondary path's pseudo-inverse
 * G_k^+ (Newton's direction) and held while a limit cuts the voltages (the kernel's FxLMS
 * law). The path is the design model's (controller_sampled_plate) with the velocity feedback
 * closed, C (z I - A_cl)^-1 B at z = e^{j w_k h}; complex matrices are solved and
 * pseudo-inverted through their real embeddings [[Re, -Im], [Im, Re]], whose SVD holds each
 * singular value of the complex matrix twice (numpy's cutoff, 1e-15 of the largest, applies
 * unchanged). */
#include "controller_core.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dense.h"

#define MAX_HARMONICS 50 /* laws/base.py's MAX_HARMONICS: n_harmonics' upper bound */
#define NX (2 * N)

struct LawData {
    double g_v[N];
    double omega[MAX_HARMONICS]; /* the references' frequencies (rad/s) */
    int count;                   /* references (0 without a period: DVF) */
    double w_re[MAX_HARMONICS * P], w_im[MAX_HARMONICS * P]; /* the weights W_k */
    double gain_re[MAX_HARMONICS * P * P], gain_im[MAX_HARMONICS * P * P]; /* G_k^+ */
    double phase[2 * MAX_HARMONICS];
    sk_fxlms kernel; /* the law's part of the per-step kernel */
};

LawData *law_new(void) { return (LawData *)calloc(1, sizeof(LawData)); }
void law_free(LawData *d) { free(d); }

int law_setup(ModelInstance *m, LawData *d, const double *values, char *why, size_t size) {
    double period = values[VR_period], adapt_time = values[VR_adapt_time];
    d->count = period > 0 ? (int)values[VR_n_harmonics] : 0; /* harmonic_frequencies */
    for (int k = 0; k < d->count; k++) d->omega[k] = 2 * M_PI * (k + 1) / period;
    if (d->count && adapt_time < 5 * period) {
        snprintf(why, size, "parameter 'adapt_time' = %g s is shorter than 5 periods (%g s): "
                 "the weights would not average over the load's cycle", adapt_time,
                 5 * period);
        return -1;
    }
    for (int i = 0; i < N; i++) d->g_v[i] = values[VR_G_v];
    memset(d->w_re, 0, sizeof d->w_re);
    memset(d->w_im, 0, sizeof d->w_im);
    sk_fxlms *c = &d->kernel;
    m->kernel.law_state = c;
    c->g_v = d->g_v;
    c->ff_count = d->count;
    c->ff_adapt_time = adapt_time;
    c->ff_omega = d->omega;
    c->ff_gain_re = d->gain_re;
    c->ff_gain_im = d->gain_im;
    c->ff_w_re = d->w_re;
    c->ff_w_im = d->w_im;
    c->ff_phase = d->phase;
    return 0;
}

/* numpy.linalg.pinv of the complex P x P g = re + j im, into out_re, out_im. */
static void complex_pinv(const double *re, const double *im, double *out_re, double *out_im) {
    enum { R = 2 * P };
    double u[R * R], s[R], v[R * R];
    for (int i = 0; i < P; i++)
        for (int j = 0; j < P; j++) {
            u[i * R + j] = u[(P + i) * R + P + j] = re[i * P + j];
            u[i * R + P + j] = -im[i * P + j];
            u[(P + i) * R + j] = im[i * P + j];
        }
    dense_jacobi_svd(R, R, u, s, v); /* u becomes U Sigma */
    double cutoff = 1e-15 * s[0];
    for (int i = 0; i < P; i++) /* pinv = V Sigma^-1 U^T: its first P columns' two blocks */
        for (int k = 0; k < P; k++) {
            double top = 0.0, bottom = 0.0;
            for (int j = 0; j < R; j++) {
                if (!(s[j] > cutoff)) continue;
                top += v[i * R + j] * (u[k * R + j] / (s[j] * s[j]));
                bottom += v[(P + i) * R + j] * (u[k * R + j] / (s[j] * s[j]));
            }
            out_re[i * P + k] = top;
            out_im[i * P + k] = bottom;
        }
}

int law_discretize(ModelInstance *m, LawData *d, double h, char *why, size_t size) {
    if (d->count == 0) return 0;
    double a[NX * NX], b[NX * P], g[NX * N], c[P * NX], closed[NX * NX];
    controller_sampled_plate(m, h, a, b, g, c);
    for (int r = 0; r < NX; r++) /* A_cl = A + B [0, -G_v F] */
        for (int col = 0; col < NX; col++) {
            double sum = 0.0;
            if (col >= N)
                for (int k = 0; k < P; k++)
                    sum += b[r * P + k] * ((-d->g_v[0]) * m->force_to_voltage[k * N + col - N]);
            closed[r * NX + col] = a[r * NX + col] + sum;
        }
    for (int k = 0; k < d->count; k++) {
        enum { E = 2 * NX };
        double system[E * E], x[E * P];
        double cos_wh = cos(d->omega[k] * h), sin_wh = sin(d->omega[k] * h);
        for (int r = 0; r < NX; r++) /* z I - A_cl, embedded */
            for (int col = 0; col < NX; col++) {
                double real = (r == col ? cos_wh : 0.0) - closed[r * NX + col];
                double imag = r == col ? sin_wh : 0.0;
                system[r * E + col] = system[(NX + r) * E + NX + col] = real;
                system[r * E + NX + col] = -imag;
                system[(NX + r) * E + col] = imag;
            }
        for (int r = 0; r < NX; r++)
            for (int j = 0; j < P; j++) {
                x[r * P + j] = b[r * P + j];
                x[(NX + r) * P + j] = 0.0;
            }
        if (dense_solve_many(E, system, x, P) != 0) {
            char step[40];
            snprintf(why, size, "FxLMS's secondary path is singular at harmonic %d (%g rad/s) "
                     "at step %s s: a pole of the closed design model there; change 'period' "
                     "or 'G_v'", k + 1, d->omega[k], plate_number(h, step));
            return -1;
        }
        double path_re[P * P], path_im[P * P];
        dense_matmul(P, NX, P, c, x, path_re);
        dense_matmul(P, NX, P, c, x + NX * P, path_im);
        complex_pinv(path_re, path_im, d->gain_re + k * P * P, d->gain_im + k * P * P);
    }
    return 0;
}

/* the weights, as many as the most harmonics make (the rest zero) */
size_t law_state_size(void) { return 2 * MAX_HARMONICS * P; }

void law_save(const LawData *d, double *s) {
    for (int k = 0; k < MAX_HARMONICS * P; k++) {
        s[k] = k < d->count * P ? d->w_re[k] : 0.0;
        s[MAX_HARMONICS * P + k] = k < d->count * P ? d->w_im[k] : 0.0;
    }
}

void law_load(LawData *d, const double *s) {
    for (int k = 0; k < d->count * P; k++) {
        d->w_re[k] = s[k];
        d->w_im[k] = s[MAX_HARMONICS * P + k];
    }
}
