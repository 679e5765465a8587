/* The FAT laws' part of a standalone controller (controller_core.h): FAT-VVEC, FBL and BSC
 * (CONTROLLER_LAW), following laws/fat.py: FatController.setup, derive_gains, reset_law, the
 * kernel binding, and VvecController's, FblController's or BscController's own (the linear
 * parts, the Chebyshev basis's window, zeta_add, adapt_time's gains, FBL's Lyapunov matrix, the
 * inertia estimate and its floor, the augmented error's shortfall filter; for adapt_time with the
 * restarted window, the sampled basis's spectrum by an FFT). */
#include "controller_core.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dense.h"

#define MAX_BASIS 100       /* fmu_controller.basis.MAX_BASIS */
#define Q_M_PER_Q_ETA (0.01 / 75.0) /* fmu_controller.laws.fat.Q_M_PER_Q_ETA */

struct LawData {
    /* the weights on the basis, what they adapt on, the shortfall filter */
    double w_eta[MAX_BASIS * N], w_m[MAX_BASIS * N * N], w_m_start[MAX_BASIS * N * N];
    double driver[N], regressor[N], phi[MAX_BASIS], q_eta[N], k_ds[N], m_floor[N];
    double driver_matrix[N * 2 * N], chi[2 * N], chi_phi[4 * N], chi_gamma[2 * N];
    int chi_active;
    double pb[2 * N * N];      /* FBL: P B, 2N x N */
    double shortfall_a[4 * N]; /* per mode, the loop's 2 x 2 state matrix (shortfall_dynamics) */
    sk_fat kernel;             /* the law's part of the per-step kernel */
};

LawData *law_new(void) { return (LawData *)calloc(1, sizeof(LawData)); }
void law_free(LawData *d) { free(d); }


/* The FAT laws' setup (laws/fat.py: FatController.setup, derive_gains, reset_law, the kernel
 * binding, and VvecController's or BscController's own): 0, or -1 and why. */
#define SPECTRUM_SAMPLES 4096 /* kernel_weight samples the window at window / 4096 */

/* kernel_weight for the restarted window: sum_m c_m / (1 + (omega_m tau)^2) over the harmonics
 * omega_m = 2 pi m / window of the basis sampled 4096 times per window (ChebyshevBasis.harmonics:
 * c_m the power of the m-th DFT bin summed over the basis's nb functions, doubled but for the
 * mean and the Nyquist bin), by a radix-2 FFT: 0, or -1 out of memory. */
static int restart_kernel_weight(int nb, double window, double tau, double *weight) {
    enum { M = SPECTRUM_SAMPLES, BINS = M / 2 + 1 };
    double *re = (double *)malloc(sizeof(double) * M), *im = (double *)malloc(sizeof(double) * M);
    double *power = (double *)calloc(BINS, sizeof(double));
    if (!re || !im || !power) {
        free(re);
        free(im);
        free(power);
        return -1;
    }
    int bits = 0;
    while ((1 << bits) < M) bits++;
    for (int k = 0; k < nb; k++) {
        for (int j = 0; j < M; j++) { /* bit-reversed order, then the butterflies */
            int rev = 0;
            for (int b = 0; b < bits; b++) rev |= ((j >> b) & 1) << (bits - 1 - b);
            double t = (double)j / M;
            re[rev] = cos(k * acos(fmin(1.0, fmax(-1.0, 2.0 * t - 1.0))));
            im[rev] = 0.0;
        }
        for (int len = 2; len <= M; len <<= 1)
            for (int start = 0; start < M; start += len)
                for (int j = 0; j < len / 2; j++) {
                    double angle = -2 * M_PI * j / len, wr = cos(angle), wi = sin(angle);
                    int a = start + j, b = a + len / 2;
                    double xr = re[b] * wr - im[b] * wi, xi = re[b] * wi + im[b] * wr;
                    re[b] = re[a] - xr;
                    im[b] = im[a] - xi;
                    re[a] += xr;
                    im[a] += xi;
                }
        for (int m = 0; m < BINS; m++) power[m] += pow(re[m] / M, 2) + pow(im[m] / M, 2);
    }
    double sum = 0.0;
    for (int m = 0; m < BINS; m++) {
        double c_m = (m == 0 || m == M / 2 ? 1.0 : 2.0) * power[m];
        sum += c_m / (1.0 + pow(2 * M_PI * m / window * tau, 2));
    }
    *weight = sum;
    free(re);
    free(im);
    free(power);
    return 0;
}

int law_setup(ModelInstance *m, LawData *d, const double *values, char *why, size_t size) {
    const PlateStructure *ps = &m->plate;
    sk_fat *c = &d->kernel;
    m->kernel.law_state = c;
    double period = values[VR_period];
    int nb = (int)values[VR_fat_n];
    int mapping = period > 0 ? 1 : (int)values[VR_fat_mapping];
    double window = period > 0 ? period : values[VR_fat_window];
    double basis_period = mapping == 0 ? 2.0 * window : window;
    double kappa = values[VR_kappa], boundary = values[VR_Phi], robust = kappa / boundary;
    /* the linear parts (linear_parts()): the driver d_p q + d_v q' the weights adapt on, and the
     * diagonal of the law's feedback on q and q' without its adaptation */
    double d_p, d_v = 1.0, feedback_q[N], feedback_qd[N], initial_mass_ratio = 0.0;
#if CONTROLLER_LAW == SK_LAW_VVEC
    double lambda = values[VR_Lambda], zeta_add = values[VR_zeta_add];
    for (int i = 0; i < N; i++) {
        d->k_ds[i] = values[VR_K_ds];
        if (zeta_add > 0) {
            d->k_ds[i] = controller_damping_gain(zeta_add, ps->mass[i], ps->stiffness[i], lambda, robust);
            if (d->k_ds[i] <= 0) {
                snprintf(why, size, "parameter 'zeta_add' = %g is below what the robust term "
                         "kappa/Phi = %g N s/m already adds; lower 'kappa' or raise 'zeta_add'",
                         zeta_add, robust);
                return -1;
            }
        }
        feedback_q[i] = 0.0 - (d->k_ds[i] + robust) * lambda;
        feedback_qd[i] = 0.0 - (d->k_ds[i] + robust);
        d->m_floor[i] = 0.0;
    }
    d_p = lambda;
    c->Lambda = lambda;
    c->has_floor = 0;
#elif CONTROLLER_LAW == SK_LAW_FBL
    /* v = -K_d q' - K_p q, the weights adapt on y = B^T P [q; q'] with A^T P + P A = -Theta I
     * for the error dynamics A = [[0, I], [-K_p I, -K_d I]]: P = P2 (x) I, P2 the 2 x 2
     * solution, in closed form (scipy's Schur method gives it to rounding) */
    double m_ref = dense_numpy_sum(ps->mass, N) / N;
    double k_d = values[VR_K_d] > 0 ? values[VR_K_d] : 300.0 / m_ref;
    double k_p = values[VR_K_p] > 0 ? values[VR_K_p] : 300.0 * 20.0 / m_ref;
    double theta = values[VR_Theta];
    (void)robust; /* (FBL's linear parts have no robust term) */
    double p12 = theta / (2 * k_p), p22 = (2 * p12 + theta) / (2 * k_d);
    double p11 = k_d * p12 + k_p * p22;
    if (!(p11 > 0 && p11 * p22 - p12 * p12 > 0)) {
        snprintf(why, size, "parameters 'K_p', 'K_d': the error dynamics are not stable (the "
                 "Lyapunov matrix P is not positive definite)");
        return -1;
    }
    for (int r = 0; r < 2 * N; r++) /* P B (2N x N) with B = [0; I] */
        for (int i = 0; i < N; i++)
            d->pb[r * N + i] = r == i ? p12 : r == N + i ? p22 : 0.0;
    int has_floor = 0;
    for (int i = 0; i < N; i++) {
        feedback_q[i] = ps->mass[i] * -k_p;
        feedback_qd[i] = ps->mass[i] * -k_d;
        d->m_floor[i] = values[VR_m_min_ratio] * ps->mass[i];
        has_floor |= d->m_floor[i] > 0;
    }
    d_p = p12;
    d_v = p22;
    c->K_p = k_p;
    c->K_d = k_d;
    c->has_floor = has_floor;
    initial_mass_ratio = 1.0;
#else /* BSC: z2 = q' + c1 q, nu = -c1 q' - q - c2 z2, the inertia estimate from the nominal */
    double c1 = values[VR_c1], c2 = values[VR_c2];
    if (!(c2 > 0)) { /* the VVEC-equivalent default: K_ds / mean(m_nom) - c1, at least 1 */
        double equivalent = 300.0 / (dense_numpy_sum(ps->mass, N) / N);
        c2 = fmax(equivalent - c1, 1.0);
    }
    int has_floor = 0;
    for (int i = 0; i < N; i++) {
        feedback_q[i] = ps->mass[i] * ((-1.0) - c2 * c1) - robust * c1;
        feedback_qd[i] = ps->mass[i] * ((-c1) - c2 * 1.0) - robust * 1.0;
        d->m_floor[i] = values[VR_m_min_ratio] * ps->mass[i];
        has_floor |= d->m_floor[i] > 0;
    }
    d_p = c1;
    c->c1 = c1;
    c->c2 = c2;
    c->has_floor = has_floor;
    initial_mass_ratio = 1.0;
#endif
    double q_m = values[VR_Q_M];
    for (int i = 0; i < N; i++) d->q_eta[i] = values[VR_Q_eta];
    double tau = values[VR_adapt_time];
    if (tau > 0) {
        if (tau < 5 * basis_period) {
            snprintf(why, size, "parameter 'adapt_time' = %g s is shorter than 5 periods of the "
                     "basis (%g s; the period is 2 fat_window for fold, the window for "
                     "restart): the adaptation's kernel does not average over it; shorten "
                     "'fat_window' or choose a longer 'adapt_time'", tau, 5 * basis_period);
            return -1;
        }
        /* adaptation_gains: Q = (k + k_fb) / (C (d_p tau - d_v)) */
        double lever = d_p * tau - d_v;
        if (lever <= 0) {
            char shortest[40];
            snprintf(shortest, sizeof shortest, "%.3g", d_v / d_p);
            snprintf(why, size, "parameter 'adapt_time' = %g s is too short: it must exceed %s "
                     "s (the sliding surface's own time constant)", tau, shortest);
            return -1;
        }
        double weight;
        if (mapping == 0) { /* kernel_weight for fold: c_0 = 1, c_k = 1/2 at k pi / window */
            double terms[MAX_BASIS];
            for (int k = 0; k < nb; k++) {
                double omega = k * M_PI / window;
                terms[k] = (k == 0 ? 1.0 : 0.5) / (1.0 + pow(omega * tau, 2));
            }
            weight = dense_numpy_sum(terms, nb);
        } else if (restart_kernel_weight(nb, window, tau, &weight) != 0) {
            snprintf(why, size, "out of memory for the basis's spectrum");
            return -1;
        }
        for (int i = 0; i < N; i++)
            d->q_eta[i] = (ps->stiffness[i] - feedback_q[i]) / (weight * lever);
        q_m = d->q_eta[0] * Q_M_PER_Q_ETA;
    }
    /* the driver [d_p I, d_v I] [q; q'], and the loop a force shortfall goes through */
    for (int i = 0; i < N; i++) {
        for (int j = 0; j < 2 * N; j++)
            d->driver_matrix[i * 2 * N + j] = j == i ? d_p : j == N + i ? d_v : 0.0;
        double stiffness = ps->stiffness[i] - feedback_q[i];
        double damping = 2.0 * m->zeta[i] * ps->omega[i] * ps->mass[i] - feedback_qd[i];
        d->shortfall_a[4 * i] = 0.0;
        d->shortfall_a[4 * i + 1] = 1.0;
        d->shortfall_a[4 * i + 2] = -stiffness / ps->mass[i];
        d->shortfall_a[4 * i + 3] = -damping / ps->mass[i];
    }
    /* reset_law: no weights but M^(0) = initial_mass_ratio M_nom, the basis at t = 0 */
    memset(d->w_eta, 0, sizeof d->w_eta);
    memset(d->w_m, 0, sizeof d->w_m);
    for (int i = 0; i < N; i++) d->w_m[i * (N + 1)] = initial_mass_ratio * ps->mass[i];
    memcpy(d->w_m_start, d->w_m, sizeof d->w_m);
    double angle = acos(fmin(1.0, fmax(-1.0, mapping == 0 ? cos(0.0) : -1.0)));
    for (int k = 0; k < nb; k++) d->phi[k] = cos(k * angle);
    c->w_eta = d->w_eta;
    c->w_m = d->w_m;
    c->w_m_start = d->w_m_start;
    c->driver = d->driver;
    c->regressor = d->regressor;
    c->phi = d->phi;
    c->q_eta = d->q_eta;
    c->k_ds = d->k_ds;
    c->m_floor = d->m_floor;
    c->driver_matrix = d->driver_matrix;
    c->chi = d->chi;
    c->chi_phi = d->chi_phi;
    c->chi_gamma = d->chi_gamma;
    c->chi_active = &d->chi_active;
    c->PB = d->pb;
    memset(d->driver, 0, sizeof d->driver);
    memset(d->regressor, 0, sizeof d->regressor);
    memset(d->chi, 0, sizeof d->chi);
    d->chi_active = 0;
    c->n_basis = nb;
    c->mapping = mapping;
    c->window = window;
    c->adaptation_sign = -1.0;
    c->Q_M = q_m;
    c->kappa = kappa;
    c->Phi = boundary;
    c->drift = (int)values[VR_drift];
    c->w_max = values[VR_w_max];
    c->m_max = values[VR_m_max];
    c->sigma_leak = values[VR_sigma_leak];
    c->saturation_adaptation = (int)values[VR_saturation_adaptation];
    return 0;
}

int law_discretize(ModelInstance *m, LawData *d, double dt, char *why, size_t size) {
    (void)why; (void)size;
    (void)m;
    if (!d->kernel.saturation_adaptation) return 0;
    for (int i = 0; i < N; i++) { /* FatController.shortfall_filter */
        const double b[2] = {0.0, 1.0};
        dense_zoh2(d->shortfall_a + 4 * i, b, dt, d->chi_phi + 4 * i, d->chi_gamma + 2 * i);
    }
    return 0;
}

/* w_eta, w_m (for MAX_BASIS basis functions), driver, regressor (N each), phi (MAX_BASIS),
 * chi (2N), chi_active */
size_t law_state_size(void) {
    return MAX_BASIS * N + MAX_BASIS * N * N + 4 * N + MAX_BASIS + 1;
}

void law_save(const LawData *d, double *s) {
    for (int k = 0; k < MAX_BASIS * N; k++) *s++ = d->w_eta[k];
    for (int k = 0; k < MAX_BASIS * N * N; k++) *s++ = d->w_m[k];
    for (int i = 0; i < N; i++) *s++ = d->driver[i];
    for (int i = 0; i < N; i++) *s++ = d->regressor[i];
    for (int k = 0; k < MAX_BASIS; k++) *s++ = d->phi[k];
    for (int k = 0; k < 2 * N; k++) *s++ = d->chi[k];
    *s++ = d->chi_active;
}

void law_load(LawData *d, const double *s) {
    for (int k = 0; k < MAX_BASIS * N; k++) d->w_eta[k] = *s++;
    for (int k = 0; k < MAX_BASIS * N * N; k++) d->w_m[k] = *s++;
    for (int i = 0; i < N; i++) d->driver[i] = *s++;
    for (int i = 0; i < N; i++) d->regressor[i] = *s++;
    for (int k = 0; k < MAX_BASIS; k++) d->phi[k] = *s++;
    for (int k = 0; k < 2 * N; k++) d->chi[k] = *s++;
    d->chi_active = *s++ != 0.0;
}
