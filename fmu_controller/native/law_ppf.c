/* PPF's part of a standalone controller (controller_core.h), following laws/ppf.py's
 * PpfController: per mode a filter xi'' + 2 zeta_f w_f xi' + w_f^2 xi = w_f^2 q^ at
 * w_f = filter_ratio w_i, integrated exactly over each step (its zero-order hold by scipy's
 * expm algorithm), and u_i = g k_i xi_i. A zeta_f or filter_ratio of 0 asks for the filter's
 * H-infinity tuning (hinf_filter_tuning): the peak of the mode's compliance on ppf.py's grid of
 * frequencies minimised by scipy's Nelder-Mead, step for step. */
#include "controller_core.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dense.h"

struct LawData {
    double omega_f[N], zeta_f[N]; /* each mode's filter: frequency (rad/s), damping ratio */
    double xi[2 * N], q[N];       /* the filters' states [xi, xi'], the estimate they are fed */
    double phi[4 * N], gamma[2 * N];
    sk_ppf kernel; /* the law's part of the per-step kernel */
};

/* ---- the H-infinity tuning (ppf.py: _PEAK_GRID, _compliance_peak, hinf_filter_tuning) ---- */

#define PEAK_POINTS 6002 /* 0, and 6001 log-spaced from 0.01 to 5 (numpy.geomspace) */

static void peak_grid(double *grid) {
    double log_start = log10(0.01), log_stop = log10(5.0), step = (log_stop - log_start) / 6000;
    grid[0] = 0.0;
    for (int k = 0; k < 6001; k++) grid[1 + k] = pow(10.0, k * step + log_start);
    grid[1] = 0.01;
    grid[PEAK_POINTS - 1] = 5.0;
}

/* a / b as numpy divides complex numbers (Smith's method with the reciprocal) */
static void numpy_quotient(double ar, double ai, double br, double bi, double *re, double *im) {
    if (fabs(br) >= fabs(bi)) {
        double rat = bi / br, scl = 1.0 / (br + bi * rat);
        *re = (ar + ai * rat) * scl;
        *im = (ai - ar * rat) * scl;
    } else {
        double rat = br / bi, scl = 1.0 / (bi + br * rat);
        *re = (ar * rat + ai) * scl;
        *im = (ai * rat - ar) * scl;
    }
}

/* max over the grid of |q / f| of one mode (m = k = 1) with its filter */
static double compliance_peak(const double *grid, double ratio, double zeta_f, double g,
                              double zeta) {
    double peak = 0.0, c = 2 * zeta_f * ratio, r2 = ratio * ratio;
    for (int k = 0; k < PEAK_POINTS; k++) {
        double w = grid[k], ss = -(w * w); /* s = j w, s^2 */
        double fr, fi, qr, qi;
        numpy_quotient(r2, 0.0, (ss + 0.0) + r2, c * w, &fr, &fi);
        numpy_quotient(1.0, 0.0, (ss + 0.0) + 1.0 - g * fr, (2 * zeta) * w - g * fi, &qr, &qi);
        double magnitude = hypot(qr, qi);
        if (magnitude > peak || isnan(magnitude)) peak = magnitude;
    }
    return peak;
}

typedef struct {
    const double *grid;
    double values[2], g, zeta;
    int free[2], n_free;
} Tuning;

static double tuning_peak(const Tuning *t, const double *x) {
    double values[2] = {t->values[0], t->values[1]};
    for (int k = 0; k < t->n_free; k++) values[t->free[k]] = exp(x[k]);
    return compliance_peak(t->grid, values[0], values[1], t->g, t->zeta);
}

/* the simplex ordered by its values, stably (numpy's argsort of so few values) */
static void order_simplex(int count, int dims, double sim[3][2], double *fsim) {
    for (int a = 1; a < count; a++)
        for (int b = a; b > 0 && fsim[b] < fsim[b - 1]; b--) {
            double f = fsim[b];
            fsim[b] = fsim[b - 1];
            fsim[b - 1] = f;
            for (int k = 0; k < dims; k++) {
                double x = sim[b][k];
                sim[b][k] = sim[b - 1][k];
                sim[b - 1][k] = x;
            }
        }
}

/* scipy.optimize's Nelder-Mead (not adaptive: rho 1, chi 2, psi 0.5, sigma 0.5; the initial
 * simplex 5 % along each axis, 0.00025 for a zero; xatol 1e-6, fatol 1e-10, maxiter 2000) */
static void nelder_mead(const Tuning *t, double *x0) {
    int n = t->n_free;
    double sim[3][2], fsim[3];
    for (int v = 0; v <= n; v++)
        for (int k = 0; k < n; k++) sim[v][k] = x0[k];
    for (int k = 0; k < n; k++) sim[k + 1][k] = x0[k] != 0 ? (1 + 0.05) * x0[k] : 0.00025;
    for (int v = 0; v <= n; v++) fsim[v] = tuning_peak(t, sim[v]);
    order_simplex(n + 1, n, sim, fsim);
    for (int iterations = 1; iterations < 2000; iterations++) {
        double spread = 0.0, fspread = 0.0;
        for (int v = 1; v <= n; v++) {
            for (int k = 0; k < n; k++) spread = fmax(spread, fabs(sim[v][k] - sim[0][k]));
            fspread = fmax(fspread, fabs(fsim[0] - fsim[v]));
        }
        if (spread <= 1e-6 && fspread <= 1e-10) break;
        double xbar[2] = {0.0, 0.0}, xr[2], xe[2], xc[2];
        for (int k = 0; k < n; k++) {
            for (int v = 0; v < n; v++) xbar[k] += sim[v][k];
            xbar[k] /= n;
            xr[k] = 2 * xbar[k] - sim[n][k];
        }
        double fxr = tuning_peak(t, xr);
        int shrink = 0;
        if (fxr < fsim[0]) {
            for (int k = 0; k < n; k++) xe[k] = 3 * xbar[k] - 2 * sim[n][k];
            double fxe = tuning_peak(t, xe);
            const double *take = fxe < fxr ? xe : xr;
            for (int k = 0; k < n; k++) sim[n][k] = take[k];
            fsim[n] = fxe < fxr ? fxe : fxr;
        } else if (fxr < fsim[n - 1]) {
            for (int k = 0; k < n; k++) sim[n][k] = xr[k];
            fsim[n] = fxr;
        } else {
            int outside = fxr < fsim[n];
            for (int k = 0; k < n; k++)
                xc[k] = outside ? 1.5 * xbar[k] - 0.5 * sim[n][k]
                                : 0.5 * xbar[k] + 0.5 * sim[n][k];
            double fxc = tuning_peak(t, xc);
            if (outside ? fxc <= fxr : fxc < fsim[n]) {
                for (int k = 0; k < n; k++) sim[n][k] = xc[k];
                fsim[n] = fxc;
            } else {
                shrink = 1;
            }
        }
        if (shrink)
            for (int v = 1; v <= n; v++) {
                for (int k = 0; k < n; k++) sim[v][k] = sim[0][k] + 0.5 * (sim[v][k] - sim[0][k]);
                fsim[v] = tuning_peak(t, sim[v]);
            }
        order_simplex(n + 1, n, sim, fsim);
    }
    for (int k = 0; k < n; k++) x0[k] = sim[0][k];
}

/* hinf_filter_tuning: (filter_ratio, zeta_f) for the gain g and the mode's damping zeta, a
 * value given (> 0) held */
static void hinf_filter_tuning(const double *grid, double g, double zeta, double *ratio,
                               double *zeta_f) {
    Tuning t = {.grid = grid, .values = {*ratio, *zeta_f}, .g = g, .zeta = zeta};
    const double start[2] = {log(1.0), log(0.3)};
    double x[2];
    for (int k = 0; k < 2; k++)
        if (t.values[k] <= 0.0) {
            x[t.n_free] = start[k];
            t.free[t.n_free++] = k;
        }
    if (t.n_free == 0) return;
    nelder_mead(&t, x);
    for (int k = 0; k < t.n_free; k++) t.values[t.free[k]] = exp(x[k]);
    *ratio = t.values[0];
    *zeta_f = t.values[1];
}

/* ---- the law ------------------------------------------------------------------------------ */

LawData *law_new(void) { return (LawData *)calloc(1, sizeof(LawData)); }
void law_free(LawData *d) { free(d); }

int law_setup(ModelInstance *m, LawData *d, const double *values, char *why, size_t size) {
    sk_ppf *c = &d->kernel;
    m->kernel.law_state = c;
    double ratio = values[VR_filter_ratio], zeta_f = values[VR_zeta_f];
    double *grid = NULL;
    if (!(ratio > 0) || !(zeta_f > 0)) {
        if (!(grid = (double *)malloc(sizeof(double) * PEAK_POINTS))) {
            snprintf(why, size, "out of memory for the PPF filters' tuning");
            return -1;
        }
        peak_grid(grid);
    }
    for (int i = 0; i < N; i++) {
        double r = ratio, z = zeta_f;
        if (grid) hinf_filter_tuning(grid, values[VR_g], m->zeta[i], &r, &z);
        d->omega_f[i] = r * m->plate.omega[i];
        d->zeta_f[i] = z;
    }
    free(grid);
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
        double w = d->omega_f[i];
        double a[4] = {0.0, 1.0, -w * w, -2 * d->zeta_f[i] * w}, b[2] = {0.0, w * w};
        dense_zoh2(a, b, h, d->phi + 4 * i, d->gamma + 2 * i);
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
