/* The resonant law's part of a standalone controller (controller_core.h), following
 * laws/resonant.py's ResonantController: velocity feedback -G_v q^' on every mode plus, per mode,
 * one resonator x'' + 2 zeta_r w_k x' + w_k^2 x = q^' at each harmonic w_k = 2 pi k / period,
 * its output phase-led by one step above the mode (the compensation), the resonators integrated
 * exactly over each step (the augmented matrix's exponential, scipy's algorithm) and frozen
 * while a limit cuts the voltages. The kernel's generic linear law runs it (linear_model.h). */
#include "controller_core.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "dense.h"
#include "linear_model.h"

#define MAX_HARMONICS 50 /* laws/base.py's MAX_HARMONICS: n_harmonics' upper bound */

struct LawData {
    LinearModel lin;
    double omega[MAX_HARMONICS]; /* the resonators' frequencies (rad/s) */
    int count;                   /* resonators per mode (0 without a period: DVF) */
    double K_r, zeta_r;
};

LawData *law_new(void) { return (LawData *)calloc(1, sizeof(LawData)); }

void law_free(LawData *d) {
    if (d) linear_model_free(&d->lin);
    free(d);
}

int law_setup(ModelInstance *m, LawData *d, const double *values, char *why, size_t size) {
    double period = values[VR_period];
    d->count = period > 0 ? (int)values[VR_n_harmonics] : 0; /* harmonic_frequencies */
    for (int k = 0; k < d->count; k++) d->omega[k] = 2 * M_PI * (k + 1) / period;
    d->K_r = values[VR_K_r];
    d->zeta_r = values[VR_zeta_r];
    if (linear_model_alloc(&d->lin, 2 * d->count * N, 2 * N, N) != 0) {
        snprintf(why, size, "out of memory for the resonators' model");
        return -1;
    }
    for (int i = 0; i < N; i++) d->lin.D[i * 2 * N + N + i] = -values[VR_G_v];
    linear_model_bind(&d->lin, &m->kernel, 0, 1);
    return 0;
}

int law_discretize(ModelInstance *m, LawData *d, double h, char *why, size_t size) {
    LinearModel *lin = &d->lin;
    int nz = lin->n_states, per_mode = 2 * d->count, size_aug = nz + 2 * N;
    for (int i = 0; i < N; i++) /* C: the resonators' outputs, each with its compensation */
        for (int k = 0; k < d->count; k++) {
            double w = d->omega[k], phase = w > m->plate.omega[i] ? -w * h : 0.0;
            lin->C[i * nz + i * per_mode + 2 * k + 1] = -d->K_r * cos(phase);
            lin->C[i * nz + i * per_mode + 2 * k] = (-d->K_r * w) * sin(phase);
        }
    if (nz == 0) return 0;
    double *aug = (double *)calloc((size_t)size_aug * size_aug, sizeof(double));
    double *e = (double *)malloc((size_t)size_aug * size_aug * sizeof(double));
    int failed = !aug || !e;
    if (!failed) {
        int row = 0;
        for (int i = 0; i < N; i++) /* continuous_filter, then the augmented matrix times h */
            for (int k = 0; k < d->count; k++, row += 2) {
                double w = d->omega[k];
                aug[row * size_aug + row + 1] = 1.0;
                aug[(row + 1) * size_aug + row] = -w * w;
                aug[(row + 1) * size_aug + row + 1] = -2 * d->zeta_r * w;
                aug[(row + 1) * size_aug + nz + N + i] = 1.0; /* driven by q^'_i */
            }
        for (int k = 0; k < size_aug * size_aug; k++) aug[k] *= h;
        failed = dense_expm(size_aug, aug, e) != 0;
    }
    if (!failed)
        for (int r = 0; r < nz; r++) {
            for (int col = 0; col < nz; col++) lin->A[r * nz + col] = e[r * size_aug + col];
            for (int col = 0; col < 2 * N; col++)
                lin->B[r * 2 * N + col] = e[r * size_aug + nz + col];
        }
    free(aug);
    free(e);
    if (failed) snprintf(why, size, "out of memory for the resonators' discretization");
    return failed ? -1 : 0;
}

/* the resonators' states, as many as the most harmonics make (the rest zero) */
size_t law_state_size(void) { return 2 * MAX_HARMONICS * N; }

void law_save(const LawData *d, double *s) {
    for (int k = 0; k < 2 * MAX_HARMONICS * N; k++) s[k] = k < d->lin.n_states ? d->lin.z[k] : 0;
}

void law_load(LawData *d, const double *s) {
    for (int k = 0; k < d->lin.n_states; k++) d->lin.z[k] = s[k];
}
