/* Positive position feedback's kernel (sk_ppf, law_kernel.h; numpy:
 * fmu_controller.laws.ppf.PpfController): u = g k xi, each mode's filter driven by q^. */
#include "law_kernel.h"

static const sk_ppf *ppf_of(const sk_controller *c) { return (const sk_ppf *)c->law_state; }

static void ppf_command(const sk_controller *c, double t, const double *q, const double *qd,
                        const double *v_sens, double *u)
{
    (void)t, (void)qd, (void)v_sens;
    const sk_ppf *k = ppf_of(c);
    for (int i = 0; i < c->n; i++) {
        k->ppf_q[i] = q[i];
        u[i] = k->ppf_g * k->stiffness[i] * k->xi[2 * i];
    }
}

/* the filters over the step (their zero-order-hold model) */
static void ppf_update(const sk_controller *c, double h, int saturated, const double *v_desired,
                       const double *v_sens)
{
    (void)h, (void)saturated, (void)v_desired, (void)v_sens;
    const sk_ppf *k = ppf_of(c);
    for (int i = 0; i < c->n; i++) {
        const double *f = k->ppf_phi + 4 * i;
        double x0 = k->xi[2 * i], x1 = k->xi[2 * i + 1];
        k->xi[2 * i] = (f[0] * x0 + f[1] * x1) + k->ppf_gamma[2 * i] * k->ppf_q[i];
        k->xi[2 * i + 1] = (f[2] * x0 + f[3] * x1) + k->ppf_gamma[2 * i + 1] * k->ppf_q[i];
    }
}

const sk_law_ops sk_ppf_ops = {ppf_command, NULL, ppf_update};
