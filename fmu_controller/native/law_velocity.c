/* DVF's and DOB's part of a standalone controller (controller_core.h), following
 * laws/velocity.py: G_v on every mode, or the gains that add zeta_add; DOB's share of the
 * estimated load it cancels and the bandwidth of its low-pass. */
#include "controller_core.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define IS_DOB (CONTROLLER_LAW == SK_LAW_DOB)

struct LawData {
    double g_v[N];
    double d_filtered[N], dob_d[N]; /* DOB: the filtered load estimate, the last command's */
    double dob_bandwidth;
    sk_velocity kernel; /* the law's part of the per-step kernel */
};

LawData *law_new(void) { return (LawData *)calloc(1, sizeof(LawData)); }
void law_free(LawData *d) { free(d); }

int law_setup(ModelInstance *m, LawData *d, const double *values, char *why, size_t size) {
    (void)why; (void)size; /* (every gain alone within its declaration is a valid law) */
    const PlateStructure *ps = &m->plate;
    sk_velocity *c = &d->kernel;
    m->kernel.law_state = c;
    double zeta_add = values[VR_zeta_add];
    for (int i = 0; i < N; i++) {
        if (zeta_add > 0) d->g_v[i] = controller_damping_gain(zeta_add, ps->mass[i],
                                                              ps->stiffness[i], 0.0, 0.0);
        else d->g_v[i] = values[VR_G_v];
    }
    c->g_v = d->g_v;
    memset(d->d_filtered, 0, sizeof d->d_filtered);
    memset(d->dob_d, 0, sizeof d->dob_d);
    c->d_filtered = d->d_filtered;
    c->dob_d = d->dob_d;
#if IS_DOB
    c->dob_share = values[VR_dob_share];
    d->dob_bandwidth = values[VR_dob_bandwidth];
#endif
    return 0;
}

int law_discretize(ModelInstance *m, LawData *d, double h, char *why, size_t size) {
    (void)why; (void)size;
    (void)m;
    if (IS_DOB) d->kernel.dob_alpha = 1.0 - exp(-d->dob_bandwidth * h);
    return 0;
}

size_t law_state_size(void) { return IS_DOB ? 2 * N : 0; }

void law_save(const LawData *d, double *s) {
    if (!IS_DOB) return;
    for (int i = 0; i < N; i++) *s++ = d->d_filtered[i];
    for (int i = 0; i < N; i++) *s++ = d->dob_d[i];
}

void law_load(LawData *d, const double *s) {
    if (!IS_DOB) return;
    for (int i = 0; i < N; i++) d->d_filtered[i] = *s++;
    for (int i = 0; i < N; i++) d->dob_d[i] = *s++;
}
