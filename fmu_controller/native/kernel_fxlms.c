/* FxLMS's kernel (sk_fxlms, law_kernel.h; numpy: fmu_controller.laws.fxlms): DVF's velocity
 * feedback plus a feedforward per patch, sum_k Re(W_k e^{j w_k t}), whose weights learn
 * through the path's pseudo-inverses while no limit cuts the voltages. */
#include <math.h>

#include "law_kernel.h"

static const sk_fxlms *fxlms_of(const sk_controller *c)
{
    return (const sk_fxlms *)c->law_state;
}

static void fxlms_command(const sk_controller *c, double t, const double *q, const double *qd,
                          const double *v_sens, double *u)
{
    (void)q, (void)v_sens;
    const sk_fxlms *k = fxlms_of(c);
    for (int i = 0; i < c->n; i++) u[i] = -k->g_v[i] * qd[i];
    for (int j = 0; j < k->ff_count; j++) {
        k->ff_phase[2 * j] = cos(k->ff_omega[j] * t);
        k->ff_phase[2 * j + 1] = sin(k->ff_omega[j] * t);
    }
}

static void fxlms_voltages(const sk_controller *c, double *v)
{
    const sk_fxlms *k = fxlms_of(c);
    int np = c->n_patches;
    for (int p = 0; p < np; p++) {
        double feedforward = 0.0;
        for (int j = 0; j < k->ff_count; j++)
            feedforward += k->ff_w_re[j * np + p] * k->ff_phase[2 * j]
                           - k->ff_w_im[j * np + p] * k->ff_phase[2 * j + 1];
        v[p] += feedforward;
    }
}

static void fxlms_update(const sk_controller *c, double h, int saturated,
                         const double *v_desired, const double *v_sens)
{
    (void)v_desired;
    if (saturated) return; /* the weights learn nothing from a command that was not applied */
    const sk_fxlms *k = fxlms_of(c);
    int np = c->n_patches;
    double step = 2 * h / k->ff_adapt_time;
    for (int j = 0; j < k->ff_count; j++) {
        double cos_t = k->ff_phase[2 * j], sin_t = k->ff_phase[2 * j + 1];
        const double *g_re = k->ff_gain_re + j * np * np, *g_im = k->ff_gain_im + j * np * np;
        for (int p = 0; p < np; p++) {
            double re = 0.0, im = 0.0;
            for (int l = 0; l < np; l++) { /* G_k^+ (v_sens e^{-j w_k t}) */
                double e_re = v_sens[l] * cos_t, e_im = -(v_sens[l] * sin_t);
                re += g_re[p * np + l] * e_re - g_im[p * np + l] * e_im;
                im += g_re[p * np + l] * e_im + g_im[p * np + l] * e_re;
            }
            k->ff_w_re[j * np + p] -= step * re;
            k->ff_w_im[j * np + p] -= step * im;
        }
    }
}

const sk_law_ops sk_fxlms_ops = {fxlms_command, fxlms_voltages, fxlms_update};
