/* CPPF's part of a standalone controller (controller_core.h), following laws/ppf.py's
 * CppfController: on each patch a bank of filters of its own sensor voltage, one per design
 * mode, xi'' + 2 zeta_f w_f xi' + w_f^2 xi = w_f^2 v_sens at w_f = filter_ratio w_i, fed back as
 * v = -kappa sum_i xi_i with kappa = g / (N lambda_max(-G_0)), G_0 the static sensor gain of
 * 1600 modes of the nominal plate (plate_static_loop_gain); the filters integrated exactly over
 * each step. The kernel's generic linear law runs it in sensor space (linear_model.h). */
#include "controller_core.h"

#include <stdio.h>
#include <stdlib.h>

#include "dense.h"
#include "linear_model.h"

#define STATIC_TERMS 1600 /* fmu_plate.piezo.STATIC_TERMS */

struct LawData {
    LinearModel lin;
    double omega_f[N], zeta_f, kappa;
};

LawData *law_new(void) { return (LawData *)calloc(1, sizeof(LawData)); }

void law_free(LawData *d) {
    if (d) linear_model_free(&d->lin);
    free(d);
}

int law_setup(ModelInstance *m, LawData *d, const double *values, char *why, size_t size) {
    Params nominal = controller_nominal_plate(values);
    double largest = plate_static_loop_gain(&nominal, STATIC_TERMS);
    d->kappa = values[VR_g] / (N * largest); /* V/V */
    d->zeta_f = values[VR_zeta_f];
    for (int i = 0; i < N; i++) d->omega_f[i] = values[VR_filter_ratio] * m->plate.omega[i];
    if (linear_model_alloc(&d->lin, 2 * N * P, P, P) != 0) {
        snprintf(why, size, "out of memory for the filters' model");
        return -1;
    }
    linear_model_bind(&d->lin, &m->kernel, 1, 0);
    return 0;
}

int law_discretize(ModelInstance *m, LawData *d, double h, char *why, size_t size) {
    (void)m; (void)why; (void)size;
    LinearModel *lin = &d->lin;
    int nz = lin->n_states;
    for (int i = 0; i < N; i++) { /* one filter per design mode: its zero-order hold */
        double w = d->omega_f[i], phi[4], gamma[2];
        double a[4] = {0.0, 1.0, -w * w, -2 * d->zeta_f * w}, b[2] = {0.0, w * w};
        dense_zoh2(a, b, h, phi, gamma);
        for (int k = 0; k < P; k++) { /* the same bank on every patch (kron(I_P, .)) */
            int row = 2 * N * k + 2 * i;
            lin->A[row * nz + row] = phi[0];
            lin->A[row * nz + row + 1] = phi[1];
            lin->A[(row + 1) * nz + row] = phi[2];
            lin->A[(row + 1) * nz + row + 1] = phi[3];
            lin->B[row * P + k] = gamma[0];
            lin->B[(row + 1) * P + k] = gamma[1];
            lin->C[k * nz + row] = -d->kappa; /* v_k = -kappa sum_i xi_ki */
        }
    }
    return 0;
}

size_t law_state_size(void) { return 2 * N * P; } /* the filters' states */

void law_save(const LawData *d, double *s) {
    for (int k = 0; k < 2 * N * P; k++) s[k] = d->lin.z[k];
}

void law_load(LawData *d, const double *s) {
    for (int k = 0; k < 2 * N * P; k++) d->lin.z[k] = s[k];
}
