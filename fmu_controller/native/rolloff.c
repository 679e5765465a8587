/* The roll-off estimator's matrices; see rolloff.h. Each step follows estimator.py's numpy
 * (butterworth, sensor_lowpass, observer_gain, RollOffEstimator._discretize and step_matrices),
 * the complex quotient as CPython divides. */
#include "rolloff.h"

#include <complex.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dense.h"

void rolloff_free(RollOff *r) {
    double **arrays[] = {&r->flat.fa, &r->flat.fb, &r->flat.fc, &r->flat.fd,
                         &r->flat.start_lowpass, &r->flat.start_state, &r->flat.H, &r->flat.G,
                         &r->flat.phi, &r->flat.gamma, &r->flat.predicted, &r->flat.corrected,
                         &r->flat.lowpass_state, &r->flat.work};
    for (size_t k = 0; k < sizeof arrays / sizeof arrays[0]; k++) {
        free(*arrays[k]);
        *arrays[k] = NULL;
    }
}

int rolloff_alloc(RollOff *r, int order, double corner_hz) {
    rolloff_free(r);
    r->order = order;
    r->corner_hz = corner_hz;
    r->block = 3 + order;
    r->n_states = N * r->block;
    r->n_lowpass = order * P;
    size_t ns = (size_t)r->n_states, nf = (size_t)r->n_lowpass;
    size_t sizes[] = {nf * nf, nf * P, P * nf, P * P, nf * P, ns * P, N * ns, ns * N, ns * ns,
                      ns * N, ns, ns, nf, P + (N > P ? N : P) + nf};
    double **arrays[] = {&r->flat.fa, &r->flat.fb, &r->flat.fc, &r->flat.fd,
                         &r->flat.start_lowpass, &r->flat.start_state, &r->flat.H, &r->flat.G,
                         &r->flat.phi, &r->flat.gamma, &r->flat.predicted, &r->flat.corrected,
                         &r->flat.lowpass_state, &r->flat.work};
    for (size_t k = 0; k < sizeof arrays / sizeof arrays[0]; k++)
        if (!(*arrays[k] = (double *)calloc(sizes[k] + 1, sizeof(double)))) {
            rolloff_free(r);
            return -1;
        }
    for (int i = 0; i < N; i++)
        for (int j = 0; j < 3; j++) r->pick[3 * i + j] = r->block * i + j;
    return 0;
}

void flat_bind(sk_controller *c, const FlatArrays *a, int states, int lowpass, int observed,
               int voltage_input, const double *W, const int *pick) {
    c->est_flat = 1;
    c->flat_states = states;
    c->flat_lowpass = lowpass;
    c->flat_observed = observed;
    c->flat_voltage_input = voltage_input;
    c->flat_fa = a->fa;
    c->flat_fb = a->fb;
    c->flat_fc = a->fc;
    c->flat_fd = a->fd;
    c->flat_start_lowpass = a->start_lowpass;
    c->flat_start_state = a->start_state;
    c->flat_W = W;
    c->flat_H = a->H;
    c->flat_G = a->G;
    c->flat_phi = a->phi;
    c->flat_gamma = a->gamma;
    c->flat_pick = pick;
    c->flat_predicted = a->predicted;
    c->flat_corrected = a->corrected;
    c->flat_lowpass_state = a->lowpass_state;
    c->flat_work = a->work;
}

void rolloff_bind(RollOff *r, sk_controller *c, const double *filter) {
    flat_bind(c, &r->flat, r->n_states, r->n_lowpass, N, 0, filter, r->pick);
}

/* re + j im exactly (MinGW's complex.h has no CMPLX) */
static double complex complex_of(double re, double im) {
    double complex z;
    __real__ z = re;
    __imag__ z = im;
    return z;
}

/* a / b as CPython's complex division computes it (Smith's method) */
static double complex python_quotient(double complex a, double complex b) {
    double ar = creal(a), ai = cimag(a), br = creal(b), bi = cimag(b);
    if (fabs(br) >= fabs(bi)) {
        double ratio = bi / br, denom = br + bi * ratio;
        return complex_of((ar + ai * ratio) / denom, (ai - ar * ratio) / denom);
    }
    double ratio = br / bi, denom = br * ratio + bi;
    return complex_of((ar * ratio + ai) / denom, (ai * ratio - ar) / denom);
}

/* estimator.butterworth for one channel: a (order x order), b, c (order), d; its poles (the
 * sections' in order, each pair z then its conjugate, as LAPACK lists eigenvalues). */
static void butterworth(int order, double corner_hz, double dt, double *a, double *b, double *c,
                        double *d, double complex *poles) {
    double fs = 1.0 / dt, warped = 2 * fs * tan(M_PI * corner_hz / fs);
    double complex digital[ROLLOFF_MAX_ORDER];
    for (int k = 0; k < order; k++) {
        double angle = M_PI * (2 * k + order + 1) / (2 * order);
        double complex s = complex_of(warped * cos(angle), warped * sin(angle));
        digital[k] = python_quotient(complex_of(2 * fs + creal(s), cimag(s)),
                                     complex_of(2 * fs - creal(s), -cimag(s)));
    }
    int n = 0, count = 0;
    double ss[ROLLOFF_MAX_ORDER * ROLLOFF_MAX_ORDER];
    memset(a, 0, sizeof(double) * order * order);
    *d = 1.0;
    for (int pass = 0; pass < 2; pass++) /* the conjugate pairs, then the real pole */
        for (int k = 0; k < order; k++) {
            double complex z = digital[k];
            int pair = cimag(z) > 1e-12;
            if (pass == 0 ? !pair : !(fabs(cimag(z)) <= 1e-12)) continue;
            int m = pair ? 2 : 1;
            double sa[4], sb[2], sc[2], sd;
            if (pair) {
                double a1 = -2 * creal(z), a2 = pow(hypot(creal(z), cimag(z)), 2);
                double b0 = (1 + a1 + a2) / 4;
                sa[0] = -a1; sa[1] = -a2; sa[2] = 1.0; sa[3] = 0.0;
                sb[0] = 1.0; sb[1] = 0.0;
                sc[0] = 2 * b0 - a1 * b0; sc[1] = b0 - a2 * b0;
                sd = b0;
                poles[count++] = z;
                poles[count++] = conj(z);
            } else {
                double b0 = (1 - creal(z)) / 2;
                sa[0] = creal(z); sb[0] = 1.0; sc[0] = b0 + creal(z) * b0; sd = b0;
                poles[count++] = creal(z);
            }
            /* the section after the ones before: [[a, 0], [sb c, sa]], [b; sb d], [sd c, sc] */
            int size = n + m;
            memset(ss, 0, sizeof(double) * size * size);
            for (int r = 0; r < n; r++)
                for (int col = 0; col < n; col++) ss[r * size + col] = a[r * order + col];
            for (int r = 0; r < m; r++) {
                for (int col = 0; col < n; col++) ss[(n + r) * size + col] = sb[r] * c[col];
                for (int col = 0; col < m; col++) ss[(n + r) * size + n + col] = sa[r * m + col];
                b[n + r] = sb[r] * *d;
            }
            for (int col = 0; col < n; col++) c[col] = sd * c[col];
            for (int col = 0; col < m; col++) c[n + col] = sc[col];
            *d = sd * *d;
            n = size;
            for (int r = 0; r < n; r++)
                for (int col = 0; col < n; col++) a[r * order + col] = ss[r * size + col];
        }
}

int sensor_lowpass(int order, double corner_hz, double dt, double *fa, double *fb, double *fc,
                   double *fd, double complex *poles, char *why, size_t size) {
    int nf = order * P;
    double nyquist = 0.5 / dt;
    if (!(corner_hz < nyquist)) {
        snprintf(why, size, "parameter 'sensor_lowpass_hz' = %g Hz must be below the Nyquist "
                 "frequency 1 / (2 h) = %g Hz of the step h = %g s; lower it or shorten the "
                 "step", corner_hz, nyquist, dt);
        return -1;
    }
    double a[ROLLOFF_MAX_ORDER * ROLLOFF_MAX_ORDER], b[ROLLOFF_MAX_ORDER];
    double c[ROLLOFF_MAX_ORDER], d;
    double complex unused[ROLLOFF_MAX_ORDER];
    butterworth(order, corner_hz, dt, a, b, c, &d, poles ? poles : unused);
    memset(fa, 0, sizeof(double) * nf * nf);
    memset(fb, 0, sizeof(double) * nf * P);
    memset(fc, 0, sizeof(double) * P * nf);
    memset(fd, 0, sizeof(double) * P * P);
    for (int ch = 0; ch < P; ch++) { /* kron(I_P, .) */
        for (int i = 0; i < order; i++) {
            for (int j = 0; j < order; j++)
                fa[(ch * order + i) * nf + ch * order + j] = a[i * order + j];
            fb[(ch * order + i) * P + ch] = b[i];
            fc[ch * nf + ch * order + i] = c[i];
        }
        fd[ch * P + ch] = d;
    }
    return 0;
}

/* estimator.observer_gain: K with the eigenvalues of A - K c at the poles (Ackermann). */
static int observer_gain(int n, const double *a, const double *c, const double complex *poles,
                         double *k_gain) {
    double obs[11 * 11], unit[11];
    double complex poly[11 * 11], next[11 * 11];
    for (int col = 0; col < n; col++) obs[col] = c[col];
    for (int row = 1; row < n; row++)
        for (int col = 0; col < n; col++) {
            double sum = 0.0;
            for (int j = 0; j < n; j++) sum += obs[(row - 1) * n + j] * a[j * n + col];
            obs[row * n + col] = sum;
        }
    for (int k = 0; k < n * n; k++) poly[k] = k / n == k % n ? 1.0 : 0.0;
    for (int p = 0; p < n; p++) {
        for (int row = 0; row < n; row++)
            for (int col = 0; col < n; col++) {
                double complex sum = 0.0;
                for (int j = 0; j < n; j++)
                    sum += poly[row * n + j] * (a[j * n + col] - (j == col ? poles[p] : 0.0));
                next[row * n + col] = sum;
            }
        memcpy(poly, next, sizeof(double complex) * n * n);
    }
    for (int k = 0; k < n; k++) unit[k] = k == n - 1 ? 1.0 : 0.0;
    if (dense_solve(n, obs, unit) != 0) return -1;
    for (int row = 0; row < n; row++) {
        double sum = 0.0;
        for (int j = 0; j < n; j++) sum += creal(poly[row * n + j]) * unit[j];
        k_gain[row] = sum;
    }
    return 0;
}

int rolloff_discretize(RollOff *r, const double *est_phi, const double *est_gamma,
                       const double *filter, double bandwidth, double damping, double dt,
                       char *why, size_t size) {
    int order = r->order, k = r->block, ns = r->n_states, nf = r->n_lowpass;
    double complex poles[3 + ROLLOFF_MAX_ORDER];
    FlatArrays *f = &r->flat;
    if (sensor_lowpass(order, r->corner_hz, dt, f->fa, f->fb, f->fc, f->fd, poles + 3, why,
                       size) != 0)
        return -1;
    /* one channel's */
    double fa[ROLLOFF_MAX_ORDER * ROLLOFF_MAX_ORDER], fb[ROLLOFF_MAX_ORDER];
    double fc[ROLLOFF_MAX_ORDER], fd = r->flat.fd[0];
    for (int i = 0; i < order; i++) {
        for (int j = 0; j < order; j++) fa[i * order + j] = r->flat.fa[i * nf + j];
        fb[i] = r->flat.fb[i * P];
        fc[i] = r->flat.fc[i];
    }
    double rot = sqrt(fmax(0.0, 1 - pow(damping, 2))); /* estimator_poles */
    poles[0] = cexp(dt * bandwidth * (-damping + rot * I));
    poles[1] = cexp(dt * bandwidth * (-damping - rot * I));
    poles[2] = cexp(dt * bandwidth * -1.0);
    double scale[3 + ROLLOFF_MAX_ORDER];
    scale[0] = 1.0;
    scale[1] = dt;
    scale[2] = dt * dt;
    for (int j = 0; j < order; j++) scale[3 + j] = 1.0;
    memset(r->flat.phi, 0, sizeof(double) * ns * ns);
    memset(r->flat.gamma, 0, sizeof(double) * ns * N);
    memset(r->flat.G, 0, sizeof(double) * ns * N);
    memset(r->flat.H, 0, sizeof(double) * N * ns);
    for (int i = 0; i < N; i++) {
        double block[11 * 11], row[11], a_s[11 * 11], c_s[11], k_gain[11];
        memset(block, 0, sizeof block);
        for (int rr = 0; rr < 3; rr++)
            for (int cc = 0; cc < 3; cc++) block[rr * k + cc] = est_phi[9 * i + 3 * rr + cc];
        for (int j = 0; j < order; j++) {
            block[(3 + j) * k] = fb[j];
            for (int l = 0; l < order; l++) block[(3 + j) * k + 3 + l] = fa[j * order + l];
        }
        row[0] = fd;
        row[1] = row[2] = 0.0;
        for (int j = 0; j < order; j++) row[3 + j] = fc[j];
        for (int rr = 0; rr < k; rr++) {
            for (int cc = 0; cc < k; cc++)
                a_s[rr * k + cc] = block[rr * k + cc] * scale[rr] / scale[cc];
            c_s[rr] = row[rr] / scale[rr];
        }
        if (observer_gain(k, a_s, c_s, poles, k_gain) != 0) goto singular;
        for (int rr = 0; rr < k; rr++) k_gain[rr] /= scale[rr];
        double lu[11 * 11];
        memcpy(lu, block, sizeof(double) * k * k);
        if (dense_solve(k, lu, k_gain) != 0) goto singular; /* the gain L of K = A L */
        for (int rr = 0; rr < k; rr++) {
            for (int cc = 0; cc < k; cc++)
                r->flat.phi[(k * i + rr) * ns + k * i + cc] = block[rr * k + cc];
            r->flat.G[(k * i + rr) * N + i] = k_gain[rr];
            r->flat.H[i * ns + k * i + rr] = row[rr];
        }
        for (int rr = 0; rr < 3; rr++) r->flat.gamma[(k * i + rr) * N + i] = est_gamma[3 * i + rr];
    }
    { /* step_matrices: the first sample's low-pass and predicted states, settled on it */
        double lhs[ROLLOFF_MAX_ORDER * ROLLOFF_MAX_ORDER], settled[ROLLOFF_MAX_ORDER];
        for (int j = 0; j < order; j++) {
            for (int l = 0; l < order; l++) lhs[j * order + l] = (j == l) - fa[j * order + l];
            settled[j] = fb[j];
        }
        if (dense_solve(order, lhs, settled) != 0) goto singular;
        memset(r->flat.start_state, 0, sizeof(double) * ns * P);
        for (int i = 0; i < N; i++)
            for (int ch = 0; ch < P; ch++) {
                r->flat.start_state[(k * i) * P + ch] = filter[i * P + ch];
                for (int j = 0; j < order; j++)
                    r->flat.start_state[(k * i + 3 + j) * P + ch] = settled[j] * filter[i * P + ch];
            }
        double *big = (double *)malloc(sizeof(double) * nf * nf);
        if (!big) goto singular;
        for (int j = 0; j < nf * nf; j++) big[j] = (j / nf == j % nf) - r->flat.fa[j];
        memcpy(r->flat.start_lowpass, r->flat.fb, sizeof(double) * nf * P);
        int failed = dense_solve_many(nf, big, r->flat.start_lowpass, P);
        free(big);
        if (failed) goto singular;
    }
    return 0;
singular:
    snprintf(why, size, "the roll-off estimator's observer cannot be placed at step %g s "
             "(sensor_lowpass_hz = %g Hz, est_bandwidth = %g rad/s); change them", dt,
             r->corner_hz, bandwidth);
    return -1;
}

void rolloff_save(const RollOff *r, double *state) {
    for (int k = 0; k < ROLLOFF_STATE_SIZE; k++) state[k] = 0.0;
    for (int k = 0; k < r->n_states; k++) state[k] = r->flat.predicted[k];
    for (int k = 0; k < r->n_lowpass; k++) state[r->n_states + k] = r->flat.lowpass_state[k];
}

void rolloff_load(RollOff *r, const double *state) {
    for (int k = 0; k < r->n_states; k++) r->flat.predicted[k] = state[k];
    for (int k = 0; k < r->n_lowpass; k++) r->flat.lowpass_state[k] = state[r->n_states + k];
}
