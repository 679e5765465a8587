/* PPF's part of a standalone controller (controller_core.h), following laws/ppf.py's
 * PpfController: per mode a filter xi'' + 2 zeta_f w_f xi' + w_f^2 xi = w_f^2 q^ at
 * w_f = filter_ratio w_i, integrated exactly over each step (its zero-order hold by scipy's
 * expm algorithm), and u_i = g k_i xi_i.
 *
 * Not here: the H-infinity tuning of the filters that zeta_f = 0 or filter_ratio = 0 asks for
 * (hinf_filter_tuning: a Nelder-Mead search on a compliance peak); the FMU refuses it by name,
 * and its Python FMU has it. */
#include "controller_core.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dense.h"

struct LawData {
    double omega_f[N], zeta_f[N]; /* each mode's filter: frequency (rad/s), damping ratio */
    double xi[2 * N], q[N];       /* the filters' states [xi, xi'], the estimate they are fed */
    double phi[4 * N], gamma[2 * N];
};

LawData *law_new(void) { return (LawData *)calloc(1, sizeof(LawData)); }
void law_free(LawData *d) { free(d); }

int law_setup(ModelInstance *m, LawData *d, const double *values, char *why, size_t size) {
    const char *tuned[2] = {"zeta_f", "filter_ratio"};
    double given[2] = {values[VR_zeta_f], values[VR_filter_ratio]};
    for (int k = 0; k < 2; k++)
        if (!(given[k] > 0)) {
            snprintf(why, size, "parameter '%s' must be > 0 in this standalone FMU (0 asks for "
                     "the filters' H-infinity tuning, a numerical search its C core does not "
                     "make; its Python FMU does) (got %g)", tuned[k], given[k]);
            return -1;
        }
    sk_controller *c = &m->kernel;
    for (int i = 0; i < N; i++) {
        d->omega_f[i] = values[VR_filter_ratio] * m->plate.omega[i];
        d->zeta_f[i] = values[VR_zeta_f];
    }
    memset(d->xi, 0, sizeof d->xi);
    memset(d->q, 0, sizeof d->q);
    c->ppf_g = values[VR_g];
    c->stiffness = m->plate.stiffness;
    c->xi = d->xi;
    c->ppf_q = d->q;
    c->ppf_phi = d->phi;
    c->ppf_gamma = d->gamma;
    return 0;
}

int law_discretize(ModelInstance *m, LawData *d, double h, char *why, size_t size) {
    (void)m; (void)why; (void)size;
    for (int i = 0; i < N; i++) { /* PpfController.discretize */
        double w = d->omega_f[i], e[9];
        double aug[9] = {0.0, 1.0, 0.0, -w * w, -2 * d->zeta_f[i] * w, w * w, 0.0, 0.0, 0.0};
        for (int k = 0; k < 9; k++) aug[k] *= h;
        dense_expm3(aug, e);
        d->phi[4 * i] = e[0];
        d->phi[4 * i + 1] = e[1];
        d->phi[4 * i + 2] = e[3];
        d->phi[4 * i + 3] = e[4];
        d->gamma[2 * i] = e[2];
        d->gamma[2 * i + 1] = e[5];
    }
    return 0;
}

size_t law_state_size(void) { return 3 * N; } /* xi (2N), q (N) */

void law_save(const LawData *d, double *s) {
    for (int k = 0; k < 2 * N; k++) *s++ = d->xi[k];
    for (int i = 0; i < N; i++) *s++ = d->q[i];
}

void law_load(LawData *d, const double *s) {
    for (int k = 0; k < 2 * N; k++) d->xi[k] = *s++;
    for (int i = 0; i < N; i++) d->q[i] = *s++;
}
