/* The built-in control laws' per-step kernel, what every law shares (the estimator, the
 * force-to-voltage map, the limits); each law's own part is its file (law_kernel.h).
 *
 * Every loop mirrors the numpy reference operation by operation (same association order of
 * sums and products where numpy's is defined), so the two agree to rounding. There is no
 * state outside the structures, so identical inputs give bit-identical results. */
#include "law_kernel.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

/* np.maximum and np.minimum: a NaN in either argument is the result */
static double np_maximum(double a, double b) { return (isnan(a) || a >= b) ? a : b; }
static double np_minimum(double a, double b) { return (isnan(a) || a <= b) ? a : b; }

static const sk_law_ops *const LAWS[SK_LAWS] = {
    [SK_LAW_VVEC] = &sk_vvec_ops, [SK_LAW_FBL] = &sk_fbl_ops, [SK_LAW_BSC] = &sk_bsc_ops,
    [SK_LAW_DVF] = &sk_dvf_ops, [SK_LAW_DOB] = &sk_dob_ops, [SK_LAW_PPF] = &sk_ppf_ops,
    [SK_LAW_LINEAR] = &sk_linear_ops, [SK_LAW_FXLMS] = &sk_fxlms_ops,
};

/* The correction of a low-passed estimator (est_flat, law_kernel.h): est_current from v_sens. */
static void flat_correct(const sk_controller *c, const double *y)
{
    int n = c->n, np = c->n_patches, ns = c->flat_states, nf = c->flat_lowpass;
    int m = c->flat_observed;
    double *z = c->flat_work, *inner = z + np, *next = inner + m;  /* P, m, nf */
    double *p = c->flat_predicted, *s = c->flat_lowpass_state, *corr = c->flat_corrected;
    if (!*c->est_started) {
        for (int j = 0; j < nf; j++) {
            double sum = 0.0;
            for (int k = 0; k < np; k++) sum += c->flat_start_lowpass[j * np + k] * y[k];
            s[j] = sum;
        }
        for (int j = 0; j < ns; j++) {
            double sum = 0.0;
            for (int k = 0; k < np; k++) sum += c->flat_start_state[j * np + k] * y[k];
            p[j] = sum;
        }
        *c->est_started = 1;
    }
    for (int k = 0; k < np; k++) {  /* z = fc s + fd y */
        double from_state = 0.0, from_input = 0.0;
        for (int j = 0; j < nf; j++) from_state += c->flat_fc[k * nf + j] * s[j];
        for (int l = 0; l < np; l++) from_input += c->flat_fd[k * np + l] * y[l];
        z[k] = from_state + from_input;
    }
    for (int j = 0; j < nf; j++) {  /* s <- fa s + fb y */
        double from_state = 0.0, from_input = 0.0;
        for (int r = 0; r < nf; r++) from_state += c->flat_fa[j * nf + r] * s[r];
        for (int k = 0; k < np; k++) from_input += c->flat_fb[j * np + k] * y[k];
        next[j] = from_state + from_input;
    }
    if (nf > 0) memcpy(s, next, (size_t)nf * sizeof(double));
    for (int i = 0; i < m; i++) {  /* W z - H p */
        double observed = 0.0, expected = 0.0;
        for (int k = 0; k < np; k++) observed += c->flat_W[i * np + k] * z[k];
        for (int j = 0; j < ns; j++) expected += c->flat_H[i * ns + j] * p[j];
        inner[i] = observed - expected;
    }
    for (int j = 0; j < ns; j++) {
        double sum = 0.0;
        for (int i = 0; i < m; i++) sum += c->flat_G[j * m + i] * inner[i];
        corr[j] = p[j] + sum;
    }
    for (int i = 0; i < n; i++)
        for (int r = 0; r < 3; r++) c->est_current[3 * i + r] = corr[c->flat_pick[3 * i + r]];
}

/* The prediction of a low-passed estimator with the applied modal force or voltages. */
static void flat_predict(const sk_controller *c)
{
    int ns = c->flat_states, nw = c->flat_voltage_input ? c->n_patches : c->n;
    const double *w = c->flat_voltage_input ? c->v : c->u_applied;
    for (int j = 0; j < ns; j++) {
        double from_state = 0.0, from_input = 0.0;
        for (int r = 0; r < ns; r++) from_state += c->flat_phi[j * ns + r] * c->flat_corrected[r];
        for (int i = 0; i < nw; i++) from_input += c->flat_gamma[j * nw + i] * w[i];
        c->flat_predicted[j] = from_state + from_input;
    }
}

int sk_controller_step(const sk_controller *c, double t, double h, const double *v_sens)
{
    if (c->law <= 0 || c->law >= SK_LAWS || !LAWS[c->law]) return -1; /* (no such law) */
    int n = c->n, np = c->n_patches;
    const sk_law_ops *law = LAWS[c->law];
    double *q_m = c->work + 3 * n + n * n;  /* n, after the command's scratch */
    double *v_desired = c->work + 7 * n + n * n;  /* P, after the law's scratch */
    double *pred = c->est_predicted, *cur = c->est_current;
    /* estimator correction */
    if (c->est_flat) {
        flat_correct(c, v_sens);
    } else {
        for (int i = 0; i < n; i++) {
            double sum = 0.0;
            for (int k = 0; k < np; k++) sum += c->est_filter[i * np + k] * v_sens[k];
            q_m[i] = sum;
        }
        if (!*c->est_started) {
            for (int i = 0; i < n; i++) {
                pred[3 * i] = q_m[i];
                pred[3 * i + 1] = 0.0;
                pred[3 * i + 2] = 0.0;
            }
            *c->est_started = 1;
        }
        for (int i = 0; i < n; i++) {
            double innovation = q_m[i] - pred[3 * i];
            for (int r = 0; r < 3; r++)
                cur[3 * i + r] = pred[3 * i + r] + c->est_gain[3 * i + r] * innovation;
        }
    }
    /* the law; q and q' are strided in cur, so copy them */
    double *q = c->work + 4 * n + n * n, *qd = q + n;
    for (int i = 0; i < n; i++) {
        q[i] = cur[3 * i];
        qd[i] = cur[3 * i + 1];
    }
    law->command(c, t, q, qd, v_sens, c->u_desired);
    /* force to voltage (and the law's own part of the voltages), saturation, slew limit,
     * applied force */
    for (int k = 0; k < np; k++) {
        double sum = 0.0;
        for (int i = 0; i < n; i++) sum += c->force_to_voltage[k * n + i] * c->u_desired[i];
        c->v[k] = sum;
    }
    if (law->voltages != NULL) law->voltages(c, c->v);
    int saturated = 0;
    double largest = 0.0;
    for (int k = 0; k < np; k++) {
        v_desired[k] = c->v[k];
        double magnitude = fabs(c->v[k]);
        if (k == 0 || magnitude > largest || isnan(magnitude)) largest = magnitude;
    }
    double limit = c->v_limit;
    if (limit > 0) {
        saturated = largest > limit;
        for (int k = 0; k < np; k++) {
            double v = c->v[k];
            if (!isnan(v)) c->v[k] = v > limit ? limit : (v < -limit ? -limit : v);
        }
    }
    if (c->slew_rate > 0 && *c->has_previous) {
        double reach = c->slew_rate * h;
        for (int k = 0; k < np; k++) {
            double v = c->v[k], previous = c->v_previous[k];
            double limited = np_minimum(np_maximum(v, previous - reach), previous + reach);
            if (limited != v) saturated = 1;  /* NaN != NaN as well, like numpy's != */
            c->v[k] = limited;
        }
    }
    memcpy(c->v_previous, c->v, (size_t)np * sizeof(double));
    *c->has_previous = 1;
    *c->saturated = saturated;
    for (int i = 0; i < n; i++) {
        double sum = 0.0;
        for (int k = 0; k < np; k++) sum += c->actuator[i * np + k] * c->v[k];
        c->u_applied[i] = sum;
    }
    /* the law's adaptation and filters over the step */
    if (law->update != NULL) law->update(c, h, saturated, v_desired, v_sens);
    /* estimator prediction with the applied force */
    if (c->est_flat) {
        flat_predict(c);
        return 0;
    }
    for (int i = 0; i < n; i++) {
        const double *f = c->est_phi + 9 * i;
        const double *x = cur + 3 * i;
        for (int r = 0; r < 3; r++)
            pred[3 * i + r] = (f[3 * r] * x[0] + f[3 * r + 1] * x[1] + f[3 * r + 2] * x[2])
                              + c->est_gamma[3 * i + r] * c->u_applied[i];
    }
    return 0;
}

int sk_controller_native_step(void *controller, double *io, double t, double h, char *why,
                              size_t size)
{
    const sk_controller *c = (const sk_controller *)controller;
    if (sk_controller_step(c, t, h, io) != 0) {
        snprintf(why, size, "the kernel has no law %d; the step was discarded", c->law);
        return 1;
    }
    double square = 0.0;
    for (int k = 0; k < c->n_patches; k++) square += c->v[k] * c->v[k];
    if (!isfinite(square)) {
        snprintf(why, size, "the control law produced non-finite voltages at t = %g s "
                 "(adaptive weights diverged?); the step was discarded", t);
        return 1;
    }
    double *out = io + c->n_patches;
    for (int k = 0; k < c->n_patches; k++) out[k] = c->v[k];
    for (int i = 0; i < c->n; i++) {
        out[c->n_patches + i] = c->est_current[3 * i];
        out[c->n_patches + c->n + i] = c->est_current[3 * i + 1];
    }
    return 0;
}

long sk_controller_struct_size(int which)
{
    static const long sizes[] = {sizeof(sk_controller), sizeof(sk_fat), sizeof(sk_velocity),
                                 sizeof(sk_ppf), sizeof(sk_linear), sizeof(sk_fxlms)};
    return which >= 0 && which < (int)(sizeof sizes / sizeof sizes[0]) ? sizes[which] : 0;
}

int sk_law_structure(int law)
{
    switch (law) {
    case SK_LAW_VVEC: case SK_LAW_FBL: case SK_LAW_BSC: return 1;  /* sk_fat */
    case SK_LAW_DVF: case SK_LAW_DOB: return 2;                    /* sk_velocity */
    case SK_LAW_PPF: return 3;                                     /* sk_ppf */
    case SK_LAW_LINEAR: return 4;                                  /* sk_linear */
    case SK_LAW_FXLMS: return 5;                                   /* sk_fxlms */
    default: return 0;
    }
}

#ifndef SK_LAW_HEADER_DIGEST
#define SK_LAW_HEADER_DIGEST ""
#endif

const char *sk_controller_header_digest(void) { return SK_LAW_HEADER_DIGEST; }
