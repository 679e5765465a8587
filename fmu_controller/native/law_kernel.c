/* The built-in control laws' per-step kernel; see law_kernel.h.
 *
 * Every loop mirrors the numpy reference operation by operation (same association order of
 * sums and products where numpy's is defined), so the two agree to rounding. There is no
 * state outside the structure, so identical inputs give bit-identical results. */
#include "law_kernel.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

/* ---- controllers ------------------------------------------------------------------------ */

static double clip_unit(double x)
{
    /* np.minimum(np.maximum(x, -1), 1) */
    double lower = x > -1.0 ? x : -1.0;
    if (isnan(x)) lower = x;
    double upper = lower < 1.0 ? lower : 1.0;
    if (isnan(lower)) upper = lower;
    return upper;
}

/* np.maximum and np.minimum: a NaN in either argument is the result */
static double np_maximum(double a, double b) { return (isnan(a) || a >= b) ? a : b; }
static double np_minimum(double a, double b) { return (isnan(a) || a <= b) ? a : b; }

static void chebyshev_basis(const sk_controller *c, double t, double *phi)
{
    double tau;
    if (c->mapping == 0) {
        tau = cos(M_PI * t / c->window);
    } else {
        tau = 2.0 * fmod(t > 0.0 ? t : 0.0, c->window) / c->window - 1.0;
    }
    tau = fmin(1.0, fmax(-1.0, tau));
    double angle = acos(tau);
    for (int k = 0; k < c->n_basis; k++) phi[k] = cos((double)k * angle);
}

/* M^ (n x n, into m_hat) and eta^ (n) at the basis values phi; M^'s diagonal >= floor. */
static void fat_estimates(const sk_controller *c, const double *phi, double *m_hat,
                          double *eta_hat)
{
    int n = c->n, nn = n * n, nb = c->n_basis;
    for (int j = 0; j < nn; j++) {
        double sum = 0.0;
        for (int k = 0; k < nb; k++) sum += phi[k] * c->w_m[k * nn + j];
        m_hat[j] = sum;
    }
    if (c->has_floor)
        for (int i = 0; i < n; i++) {
            double *d = m_hat + i * (n + 1);
            if (!(*d >= c->m_floor[i])) *d = isnan(*d) ? *d : c->m_floor[i];
        }
    for (int j = 0; j < n; j++) {
        double sum = 0.0;
        for (int k = 0; k < nb; k++) sum += phi[k] * c->w_eta[k * n + j];
        eta_hat[j] = sum;
    }
}

static void project_columns(double *w, int rows, int cols, double bound)
{
    double total = 0.0;
    for (int k = 0; k < rows * cols; k++) total += w[k] * w[k];
    if (total <= bound * bound) return;
    for (int j = 0; j < cols; j++) {
        double square = 0.0;
        for (int k = 0; k < rows; k++) square += w[k * cols + j] * w[k * cols + j];
        if (square > bound * bound) {
            double scale = bound / sqrt(square);
            for (int k = 0; k < rows; k++) w[k * cols + j] *= scale;
        }
    }
}

/* The augmented error's part of a step (numpy's FatController.adapt): the driver to adapt on,
 * driver - D chi with the filter state before the step once a limit has acted, and the filter
 * advanced over the step, driven by the shortfall (n, NULL when no limit acted). */
static const double *augmented_driver(const sk_controller *c, const double *shortfall)
{
    int n = c->n, n2 = 2 * n;
    const double *s = c->driver;
    double *chi = c->chi;
    if (*c->chi_active) {
        double *augmented = c->work + 2 * n;  /* n, free as fat_adapt's other scratch */
        for (int i = 0; i < n; i++) {
            double sum = 0.0;
            for (int j = 0; j < n2; j++) sum += c->driver_matrix[i * n2 + j] * chi[j];
            augmented[i] = s[i] - sum;
        }
        s = augmented;
    }
    if (shortfall != NULL || *c->chi_active) {
        *c->chi_active = 1;
        for (int i = 0; i < n; i++) {
            const double *f = c->chi_phi + 4 * i;
            double x0 = chi[i], x1 = chi[n + i];
            chi[i] = f[0] * x0 + f[1] * x1;
            chi[n + i] = f[2] * x0 + f[3] * x1;
            if (shortfall != NULL) {
                double scaled = shortfall[i] / c->mass[i];
                chi[i] += c->chi_gamma[2 * i] * scaled;
                chi[n + i] += c->chi_gamma[2 * i + 1] * scaled;
            }
        }
    }
    return s;
}

/* The weights over one step; shortfall (n) is the force a limit took away, NULL if none. */
static void fat_adapt(const sk_controller *c, double h, const double *shortfall)
{
    int n = c->n, nn = n * n, nb = c->n_basis;
    const double *phi = c->phi, *s = c->driver, *r = c->regressor;
    if (c->saturation_adaptation == SK_SATURATION_AUGMENTED) s = augmented_driver(c, shortfall);
    /* as numpy groups them: (sign h phi_k) (q_eta_j s_j) and (sign h Q_M phi_k) (s_i r_j) */
    double a_eta = c->adaptation_sign * h, a_m = c->adaptation_sign * h * c->Q_M;
    double *driven = c->work + n;  /* n: q_eta_j s_j (the command's scratch is free by now) */
    if (c->drift == SK_DRIFT_SIGMA) {
        /* the leak at the rate sigma_leak (1/s), exact over the step */
        double kept = exp(-c->sigma_leak * h), leak = 1.0 - kept;
        for (int k = 0; k < nb * n; k++) c->w_eta[k] *= kept;
        for (int k = 0; k < nb * nn; k++) c->w_m[k] -= leak * (c->w_m[k] - c->w_m_start[k]);
    }
    for (int j = 0; j < n; j++) driven[j] = c->q_eta[j] * s[j];
    for (int k = 0; k < nb; k++) {
        double step_eta = a_eta * phi[k], step_m = a_m * phi[k];
        double *w_eta = c->w_eta + k * n, *w_m = c->w_m + k * nn;
        for (int j = 0; j < n; j++) w_eta[j] += step_eta * driven[j];
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) w_m[i * n + j] += step_m * (s[i] * r[j]);
    }
    if (c->drift == SK_DRIFT_PROJECTION) {
        project_columns(c->w_eta, nb, n, c->w_max);
        project_columns(c->w_m, nb, nn, c->m_max);
    }
    if (c->has_floor) {
        double *deficit = c->work;  /* n */
        int any = 0;
        for (int i = 0; i < n; i++) {
            double sum = 0.0;
            for (int k = 0; k < nb; k++) sum += phi[k] * c->w_m[k * nn + i * (n + 1)];
            deficit[i] = c->m_floor[i] - sum;
            if (deficit[i] > 0) any = 1;
        }
        if (any) {
            double pp = 0.0;
            for (int k = 0; k < nb; k++) pp += phi[k] * phi[k];
            for (int k = 0; k < nb; k++) {
                double weight = phi[k] / pp;
                for (int i = 0; i < n; i++)
                    c->w_m[k * nn + i * (n + 1)] += weight * (deficit[i] > 0.0 ? deficit[i] : 0.0);
            }
        }
    }
}

/* u (n) of the law from the estimate (q, qd) at t; FAT laws also set phi, driver, regressor,
 * DOB its d. */
static void law_command(const sk_controller *c, double t, const double *q, const double *qd,
                        double *u)
{
    int n = c->n;
    if (c->law == SK_LAW_DVF || c->law == SK_LAW_FXLMS) {
        for (int i = 0; i < n; i++) u[i] = -c->g_v[i] * qd[i];
        if (c->law == SK_LAW_FXLMS)
            for (int k = 0; k < c->ff_count; k++) {
                c->ff_phase[2 * k] = cos(c->ff_omega[k] * t);
                c->ff_phase[2 * k + 1] = sin(c->ff_omega[k] * t);
            }
        return;
    }
    if (c->law == SK_LAW_DOB) {
        for (int i = 0; i < n; i++) {
            c->dob_d[i] = c->mass[i] * c->est_current[3 * i + 2];
            u[i] = -c->g_v[i] * qd[i] - c->dob_share * c->d_filtered[i];
        }
        return;
    }
    if (c->law == SK_LAW_LINEAR) {
        int nz = c->n_states;
        for (int i = 0; i < n; i++) {
            c->lin_e[i] = q[i];
            c->lin_e[n + i] = qd[i];
        }
        for (int i = 0; i < n; i++) {
            double from_state = 0.0, from_error = 0.0;
            for (int j = 0; j < nz; j++) from_state += c->lin_C[i * nz + j] * c->lin_z[j];
            for (int k = 0; k < 2 * n; k++) from_error += c->lin_D[i * 2 * n + k] * c->lin_e[k];
            u[i] = from_state + from_error;
        }
        return;
    }
    if (c->law == SK_LAW_PPF) {
        for (int i = 0; i < n; i++) {
            c->ppf_q[i] = q[i];
            u[i] = c->ppf_g * c->stiffness[i] * c->xi[2 * i];
        }
        return;
    }
    double *m_hat = c->work + n, *eta_hat = m_hat + n * n;
    double *driver = c->driver, *regressor = c->regressor;
    for (int i = 0; i < n; i++) {
        if (c->law == SK_LAW_VVEC) {
            driver[i] = qd[i] + c->Lambda * q[i];
            regressor[i] = -c->Lambda * qd[i];
        } else if (c->law == SK_LAW_FBL) {
            regressor[i] = -c->K_d * qd[i] - c->K_p * q[i];
            double sum = 0.0;
            for (int r = 0; r < n; r++) sum += c->PB[r * n + i] * q[r];
            for (int r = 0; r < n; r++) sum += c->PB[(n + r) * n + i] * qd[r];
            driver[i] = sum;
        } else { /* BSC */
            driver[i] = qd[i] + c->c1 * q[i];
        }
    }
    if (c->law == SK_LAW_BSC)
        for (int i = 0; i < n; i++) regressor[i] = -c->c1 * qd[i] - q[i] - c->c2 * driver[i];
    chebyshev_basis(c, t, c->phi);
    fat_estimates(c, c->phi, m_hat, eta_hat);
    for (int i = 0; i < n; i++) {
        double sum = 0.0;
        for (int j = 0; j < n; j++) sum += m_hat[i * n + j] * regressor[j];
        u[i] = sum + eta_hat[i];
        if (c->law == SK_LAW_VVEC)
            u[i] = u[i] - c->k_ds[i] * driver[i] - c->kappa * clip_unit(driver[i] / c->Phi);
        else if (c->law == SK_LAW_BSC)
            u[i] = u[i] - c->kappa * clip_unit(driver[i] / c->Phi);
    }
}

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
    int n = c->n, np = c->n_patches;
    double *q_m = c->work + 3 * n + n * n;  /* n, after the command's scratch */
    double *shortfall = c->work + 6 * n + n * n, *v_desired = shortfall + n;  /* n, P */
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
    int sensor_law = c->law == SK_LAW_LINEAR && c->lin_sensor;
    if (sensor_law) { /* the voltages straight from the sensor voltages */
        int nz = c->n_states;
        memcpy(c->lin_e, v_sens, (size_t)np * sizeof(double));
        for (int k = 0; k < np; k++) {
            double from_state = 0.0, from_error = 0.0;
            for (int j = 0; j < nz; j++) from_state += c->lin_C[k * nz + j] * c->lin_z[j];
            for (int l = 0; l < np; l++) from_error += c->lin_D[k * np + l] * c->lin_e[l];
            v_desired[k] = from_state + from_error;
        }
        for (int i = 0; i < n; i++) c->u_desired[i] = 0.0;
    } else {
        law_command(c, t, q, qd, c->u_desired);
    }
    /* force to voltage, saturation, slew limit, applied force */
    int saturated = 0;
    double largest = 0.0;
    for (int k = 0; k < np; k++) {
        double sum;
        if (sensor_law) {
            sum = v_desired[k];
        } else {
            sum = 0.0;
            for (int i = 0; i < n; i++) sum += c->force_to_voltage[k * n + i] * c->u_desired[i];
            if (c->law == SK_LAW_FXLMS) {
                double feedforward = 0.0;
                for (int j = 0; j < c->ff_count; j++)
                    feedforward += c->ff_w_re[j * np + k] * c->ff_phase[2 * j]
                                   - c->ff_w_im[j * np + k] * c->ff_phase[2 * j + 1];
                sum += feedforward;
            }
        }
        c->v[k] = sum;
        v_desired[k] = sum;
        double magnitude = fabs(sum);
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
    /* adaptation */
    if (c->law == SK_LAW_VVEC || c->law == SK_LAW_FBL || c->law == SK_LAW_BSC) {
        if (!saturated) {
            fat_adapt(c, h, NULL);
        } else if (c->saturation_adaptation == SK_SATURATION_AUGMENTED) {
            /* the modal force the limits took away, B (v - v_desired) */
            for (int i = 0; i < n; i++) {
                double sum = 0.0;
                for (int k = 0; k < np; k++)
                    sum += c->actuator[i * np + k] * (c->v[k] - v_desired[k]);
                shortfall[i] = sum;
            }
            fat_adapt(c, h, shortfall);
        } /* else freeze: no learning from a force that was not applied */
    } else if (c->law == SK_LAW_PPF) {
        for (int i = 0; i < n; i++) {
            const double *f = c->ppf_phi + 4 * i;
            double x0 = c->xi[2 * i], x1 = c->xi[2 * i + 1];
            c->xi[2 * i] = (f[0] * x0 + f[1] * x1) + c->ppf_gamma[2 * i] * c->ppf_q[i];
            c->xi[2 * i + 1] = (f[2] * x0 + f[3] * x1) + c->ppf_gamma[2 * i + 1] * c->ppf_q[i];
        }
    } else if (c->law == SK_LAW_DOB) { /* the low-pass runs whether clipped or not, as numpy */
        for (int i = 0; i < n; i++)
            c->d_filtered[i] = c->d_filtered[i] + c->dob_alpha * (c->dob_d[i] - c->d_filtered[i]);
    } else if (c->law == SK_LAW_FXLMS) {
        if (!saturated) { /* the weights learn nothing from a command that was not applied */
            double step = 2 * h / c->ff_adapt_time;
            for (int j = 0; j < c->ff_count; j++) {
                double cos_t = c->ff_phase[2 * j], sin_t = c->ff_phase[2 * j + 1];
                const double *g_re = c->ff_gain_re + j * np * np, *g_im = c->ff_gain_im + j * np * np;
                for (int k = 0; k < np; k++) {
                    double re = 0.0, im = 0.0;
                    for (int l = 0; l < np; l++) { /* G_k^+ (v_sens e^{-j w_k t}) */
                        double e_re = v_sens[l] * cos_t, e_im = -(v_sens[l] * sin_t);
                        re += g_re[k * np + l] * e_re - g_im[k * np + l] * e_im;
                        im += g_re[k * np + l] * e_im + g_im[k * np + l] * e_re;
                    }
                    c->ff_w_re[j * np + k] -= step * re;
                    c->ff_w_im[j * np + k] -= step * im;
                }
            }
        }
    } else if (c->law == SK_LAW_LINEAR) {
        int nz = c->n_states, m = c->lin_sensor ? np : 2 * n;
        int driven = !(saturated && c->lin_freeze);
        for (int j = 0; j < nz; j++) {
            double from_state = 0.0, from_error = 0.0;
            for (int r = 0; r < nz; r++) from_state += c->lin_A[j * nz + r] * c->lin_z[r];
            for (int k = 0; driven && k < m; k++) from_error += c->lin_B[j * m + k] * c->lin_e[k];
            c->lin_next[j] = from_state + from_error;
        }
        if (nz > 0) memcpy(c->lin_z, c->lin_next, (size_t)nz * sizeof(double));
    }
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
    sk_controller_step(c, t, h, io);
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
    return which == 0 ? (long)sizeof(sk_controller) : 0;
}

#ifndef SK_LAW_HEADER_DIGEST
#define SK_LAW_HEADER_DIGEST ""
#endif

const char *sk_controller_header_digest(void) { return SK_LAW_HEADER_DIGEST; }
