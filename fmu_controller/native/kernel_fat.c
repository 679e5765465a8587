/* The FAT laws' kernel (FAT-VVEC, FBL, BSC; sk_fat, law_kernel.h): the Chebyshev basis, the
 * estimates M^ and eta^, each law's command, and the weights' update with its drift
 * protection, mass floor and augmented error (numpy: fmu_controller.laws.fat). */
#include <math.h>

#include "law_kernel.h"

static double clip_unit(double x)
{
    /* np.minimum(np.maximum(x, -1), 1) */
    double lower = x > -1.0 ? x : -1.0;
    if (isnan(x)) lower = x;
    double upper = lower < 1.0 ? lower : 1.0;
    if (isnan(lower)) upper = lower;
    return upper;
}

static const sk_fat *fat_of(const sk_controller *c) { return (const sk_fat *)c->law_state; }

static void chebyshev_basis(const sk_fat *k, double t, double *phi)
{
    double tau;
    if (k->mapping == 0) {
        tau = cos(M_PI * t / k->window);
    } else {
        tau = 2.0 * fmod(t > 0.0 ? t : 0.0, k->window) / k->window - 1.0;
    }
    tau = fmin(1.0, fmax(-1.0, tau));
    double angle = acos(tau);
    for (int j = 0; j < k->n_basis; j++) phi[j] = cos((double)j * angle);
}

/* M^ (n x n, into m_hat) and eta^ (n) at the basis values phi; M^'s diagonal >= floor. */
static void fat_estimates(const sk_fat *k, int n, const double *phi, double *m_hat,
                          double *eta_hat)
{
    int nn = n * n, nb = k->n_basis;
    for (int j = 0; j < nn; j++) {
        double sum = 0.0;
        for (int b = 0; b < nb; b++) sum += phi[b] * k->w_m[b * nn + j];
        m_hat[j] = sum;
    }
    if (k->has_floor)
        for (int i = 0; i < n; i++) {
            double *d = m_hat + i * (n + 1);
            if (!(*d >= k->m_floor[i])) *d = isnan(*d) ? *d : k->m_floor[i];
        }
    for (int j = 0; j < n; j++) {
        double sum = 0.0;
        for (int b = 0; b < nb; b++) sum += phi[b] * k->w_eta[b * n + j];
        eta_hat[j] = sum;
    }
}

/* The command M^ r + eta^ of the driver and regressor the law has set, at t; its robust and
 * damping terms are the law's. m_hat and eta_hat are scratch after the command's q, q'. */
static void fat_command(const sk_controller *c, const sk_fat *k, double t, double *u)
{
    int n = c->n;
    double *m_hat = c->work + n, *eta_hat = m_hat + n * n;
    chebyshev_basis(k, t, k->phi);
    fat_estimates(k, n, k->phi, m_hat, eta_hat);
    for (int i = 0; i < n; i++) {
        double sum = 0.0;
        for (int j = 0; j < n; j++) sum += m_hat[i * n + j] * k->regressor[j];
        u[i] = sum + eta_hat[i];
    }
}

static void vvec_command(const sk_controller *c, double t, const double *q, const double *qd,
                         const double *v_sens, double *u)
{
    (void)v_sens;
    const sk_fat *k = fat_of(c);
    for (int i = 0; i < c->n; i++) {
        k->driver[i] = qd[i] + k->Lambda * q[i];
        k->regressor[i] = -k->Lambda * qd[i];
    }
    fat_command(c, k, t, u);
    for (int i = 0; i < c->n; i++)
        u[i] = u[i] - k->k_ds[i] * k->driver[i] - k->kappa * clip_unit(k->driver[i] / k->Phi);
}

static void fbl_command(const sk_controller *c, double t, const double *q, const double *qd,
                        const double *v_sens, double *u)
{
    (void)v_sens;
    const sk_fat *k = fat_of(c);
    int n = c->n;
    for (int i = 0; i < n; i++) {
        k->regressor[i] = -k->K_d * qd[i] - k->K_p * q[i];
        double sum = 0.0;
        for (int r = 0; r < n; r++) sum += k->PB[r * n + i] * q[r];
        for (int r = 0; r < n; r++) sum += k->PB[(n + r) * n + i] * qd[r];
        k->driver[i] = sum;
    }
    fat_command(c, k, t, u);
}

static void bsc_command(const sk_controller *c, double t, const double *q, const double *qd,
                        const double *v_sens, double *u)
{
    (void)v_sens;
    const sk_fat *k = fat_of(c);
    for (int i = 0; i < c->n; i++) k->driver[i] = qd[i] + k->c1 * q[i];
    for (int i = 0; i < c->n; i++)
        k->regressor[i] = -k->c1 * qd[i] - q[i] - k->c2 * k->driver[i];
    fat_command(c, k, t, u);
    for (int i = 0; i < c->n; i++) u[i] = u[i] - k->kappa * clip_unit(k->driver[i] / k->Phi);
}

static void project_columns(double *w, int rows, int cols, double bound)
{
    double total = 0.0;
    for (int j = 0; j < rows * cols; j++) total += w[j] * w[j];
    if (total <= bound * bound) return;
    for (int j = 0; j < cols; j++) {
        double square = 0.0;
        for (int r = 0; r < rows; r++) square += w[r * cols + j] * w[r * cols + j];
        if (square > bound * bound) {
            double scale = bound / sqrt(square);
            for (int r = 0; r < rows; r++) w[r * cols + j] *= scale;
        }
    }
}

/* The augmented error's part of a step (numpy's FatController.adapt): the driver to adapt on,
 * driver - D chi with the filter state before the step once a limit has acted, and the filter
 * advanced over the step, driven by the shortfall (n, NULL when no limit acted). */
static const double *augmented_driver(const sk_controller *c, const sk_fat *k,
                                      const double *shortfall)
{
    int n = c->n, n2 = 2 * n;
    const double *s = k->driver;
    double *chi = k->chi;
    if (*k->chi_active) {
        double *augmented = c->work + 2 * n;  /* n, free as fat_adapt's other scratch */
        for (int i = 0; i < n; i++) {
            double sum = 0.0;
            for (int j = 0; j < n2; j++) sum += k->driver_matrix[i * n2 + j] * chi[j];
            augmented[i] = s[i] - sum;
        }
        s = augmented;
    }
    if (shortfall != NULL || *k->chi_active) {
        *k->chi_active = 1;
        for (int i = 0; i < n; i++) {
            const double *f = k->chi_phi + 4 * i;
            double x0 = chi[i], x1 = chi[n + i];
            chi[i] = f[0] * x0 + f[1] * x1;
            chi[n + i] = f[2] * x0 + f[3] * x1;
            if (shortfall != NULL) {
                double scaled = shortfall[i] / c->mass[i];
                chi[i] += k->chi_gamma[2 * i] * scaled;
                chi[n + i] += k->chi_gamma[2 * i + 1] * scaled;
            }
        }
    }
    return s;
}

/* The weights over one step; shortfall (n) is the force a limit took away, NULL if none. */
static void fat_adapt(const sk_controller *c, const sk_fat *k, double h,
                      const double *shortfall)
{
    int n = c->n, nn = n * n, nb = k->n_basis;
    const double *phi = k->phi, *s = k->driver, *r = k->regressor;
    if (k->saturation_adaptation == SK_SATURATION_AUGMENTED)
        s = augmented_driver(c, k, shortfall);
    /* as numpy groups them: (sign h phi_k) (q_eta_j s_j) and (sign h Q_M phi_k) (s_i r_j) */
    double a_eta = k->adaptation_sign * h, a_m = k->adaptation_sign * h * k->Q_M;
    double *driven = c->work + n;  /* n: q_eta_j s_j (the command's scratch is free by now) */
    if (k->drift == SK_DRIFT_SIGMA) {
        /* the leak at the rate sigma_leak (1/s), exact over the step */
        double kept = exp(-k->sigma_leak * h), leak = 1.0 - kept;
        for (int j = 0; j < nb * n; j++) k->w_eta[j] *= kept;
        for (int j = 0; j < nb * nn; j++) k->w_m[j] -= leak * (k->w_m[j] - k->w_m_start[j]);
    }
    for (int j = 0; j < n; j++) driven[j] = k->q_eta[j] * s[j];
    for (int b = 0; b < nb; b++) {
        double step_eta = a_eta * phi[b], step_m = a_m * phi[b];
        double *w_eta = k->w_eta + b * n, *w_m = k->w_m + b * nn;
        for (int j = 0; j < n; j++) w_eta[j] += step_eta * driven[j];
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) w_m[i * n + j] += step_m * (s[i] * r[j]);
    }
    if (k->drift == SK_DRIFT_PROJECTION) {
        project_columns(k->w_eta, nb, n, k->w_max);
        project_columns(k->w_m, nb, nn, k->m_max);
    }
    if (k->has_floor) {
        double *deficit = c->work;  /* n */
        int any = 0;
        for (int i = 0; i < n; i++) {
            double sum = 0.0;
            for (int b = 0; b < nb; b++) sum += phi[b] * k->w_m[b * nn + i * (n + 1)];
            deficit[i] = k->m_floor[i] - sum;
            if (deficit[i] > 0) any = 1;
        }
        if (any) {
            double pp = 0.0;
            for (int b = 0; b < nb; b++) pp += phi[b] * phi[b];
            for (int b = 0; b < nb; b++) {
                double weight = phi[b] / pp;
                for (int i = 0; i < n; i++)
                    k->w_m[b * nn + i * (n + 1)] += weight * (deficit[i] > 0.0 ? deficit[i] : 0.0);
            }
        }
    }
}

static void fat_update(const sk_controller *c, double h, int saturated, const double *v_desired,
                       const double *v_sens)
{
    (void)v_sens;
    const sk_fat *k = fat_of(c);
    int n = c->n, np = c->n_patches;
    if (!saturated) {
        fat_adapt(c, k, h, NULL);
    } else if (k->saturation_adaptation == SK_SATURATION_AUGMENTED) {
        /* the modal force the limits took away, B (v - v_desired) */
        double *shortfall = c->work + 6 * n + n * n;  /* n */
        for (int i = 0; i < n; i++) {
            double sum = 0.0;
            for (int j = 0; j < np; j++)
                sum += c->actuator[i * np + j] * (c->v[j] - v_desired[j]);
            shortfall[i] = sum;
        }
        fat_adapt(c, k, h, shortfall);
    } /* else freeze: no learning from a force that was not applied */
}

const sk_law_ops sk_vvec_ops = {vvec_command, NULL, fat_update};
const sk_law_ops sk_fbl_ops = {fbl_command, NULL, fat_update};
const sk_law_ops sk_bsc_ops = {bsc_command, NULL, fat_update};
