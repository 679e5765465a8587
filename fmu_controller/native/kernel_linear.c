/* A discrete linear law's kernel (sk_linear, law_kernel.h; numpy:
 * fmu_controller.laws.LinearModalController and SensorLinearController): u = C z + D e from
 * e = [q^; q^'], or with lin_sensor the voltages v = C z + D e from e = v_sens; then
 * z <- A z + B e (without B e on a step a limit cut, with lin_freeze). */
#include <string.h>

#include "law_kernel.h"

static const sk_linear *linear_of(const sk_controller *c)
{
    return (const sk_linear *)c->law_state;
}

static void linear_command(const sk_controller *c, double t, const double *q, const double *qd,
                           const double *v_sens, double *u)
{
    (void)t;
    const sk_linear *k = linear_of(c);
    int n = c->n, nz = k->n_states;
    if (k->lin_sensor) { /* the voltages come from the sensor voltages (linear_voltages) */
        memcpy(k->lin_e, v_sens, (size_t)c->n_patches * sizeof(double));
        for (int i = 0; i < n; i++) u[i] = 0.0;
        return;
    }
    for (int i = 0; i < n; i++) {
        k->lin_e[i] = q[i];
        k->lin_e[n + i] = qd[i];
    }
    for (int i = 0; i < n; i++) {
        double from_state = 0.0, from_error = 0.0;
        for (int j = 0; j < nz; j++) from_state += k->lin_C[i * nz + j] * k->lin_z[j];
        for (int j = 0; j < 2 * n; j++) from_error += k->lin_D[i * 2 * n + j] * k->lin_e[j];
        u[i] = from_state + from_error;
    }
}

/* a sensor law's voltages replace the (zero) force's */
static void linear_voltages(const sk_controller *c, double *v)
{
    const sk_linear *k = linear_of(c);
    if (!k->lin_sensor) return;
    int np = c->n_patches, nz = k->n_states;
    for (int p = 0; p < np; p++) {
        double from_state = 0.0, from_error = 0.0;
        for (int j = 0; j < nz; j++) from_state += k->lin_C[p * nz + j] * k->lin_z[j];
        for (int l = 0; l < np; l++) from_error += k->lin_D[p * np + l] * k->lin_e[l];
        v[p] = from_state + from_error;
    }
}

static void linear_update(const sk_controller *c, double h, int saturated,
                          const double *v_desired, const double *v_sens)
{
    (void)h, (void)v_desired, (void)v_sens;
    const sk_linear *k = linear_of(c);
    int nz = k->n_states, m = k->lin_sensor ? c->n_patches : 2 * c->n;
    int driven = !(saturated && k->lin_freeze);
    for (int j = 0; j < nz; j++) {
        double from_state = 0.0, from_error = 0.0;
        for (int r = 0; r < nz; r++) from_state += k->lin_A[j * nz + r] * k->lin_z[r];
        for (int i = 0; driven && i < m; i++) from_error += k->lin_B[j * m + i] * k->lin_e[i];
        k->lin_next[j] = from_state + from_error;
    }
    if (nz > 0) memcpy(k->lin_z, k->lin_next, (size_t)nz * sizeof(double));
}

const sk_law_ops sk_linear_ops = {linear_command, linear_voltages, linear_update};
