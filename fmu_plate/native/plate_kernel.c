/* The smart plate's per-step kernel; see plate_kernel.h.
 *
 * Every loop mirrors the numpy reference operation by operation (same association order of
 * sums and products where numpy's is defined), so the two agree to rounding, except the
 * cubic force: it evaluates the same cubic form in another order, over the upper triangles of
 * the symmetric G'_s only. There is no state outside the structures, so identical inputs give
 * bit-identical results. */
#include "plate_kernel.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

/* ---- plate ------------------------------------------------------------------------------ */

int sk_plate_substeps(sk_plate *p, const double *y, double span, long *substeps)
{
    int n2 = 2 * p->n;
    double amplitude2 = 0.0;
    for (int i = 0; i < n2; i++) amplitude2 += y[i] * (y[i] * p->amplitude_weights[i]);
    if (!isfinite(amplitude2)) return SK_NOT_FINITE;
    double omega_eff = sqrt(p->omega_max * p->omega_max + p->kappa * amplitude2);
    double needed = span * omega_eff / p->max_phase_step;
    if (!(needed <= p->max_substeps)) { /* bounded work per step: no input makes a step hang */
        p->failed_span = span;
        p->failed_needed = needed;
        return SK_TOO_MANY_SUBSTEPS;
    }
    double count = ceil(needed - 1e-9);
    *substeps = count < 1.0 ? 1 : (long)count;
    return SK_OK;
}

_Static_assert(SK_PAIR_SLOTS == 4, "pair_sum adds four slots");

/* sum_l val[l] c[term[l]] over one pair's slots, as two independent halves */
static inline double pair_sum(const int *term, const double *val, const double *c)
{
    return (val[0] * c[term[0]] + val[1] * c[term[1]])
           + (val[2] * c[term[2]] + val[3] * c[term[3]]);
}

/* d = f(y) with the input term b (accelerations, n) held; scratch: S + 1 + 2 n doubles. */
static void plate_rhs(const sk_plate *p, const double *y, const double *b, double *d,
                      double *scratch)
{
    int n = p->n;
    const double *q = y, *qd = y + n;
    double *accel = d + n;
    for (int i = 0; i < n; i++) {
        d[i] = qd[i];
        accel[i] = -p->stiffness_over_mass[i] * q[i] - p->damping_over_mass[i] * qd[i] + b[i];
    }
    if (p->n_terms == 0) return;
    const double *basis = p->basis;
    if (basis != NULL) {  /* the cubic force acts on the sine modes' amplitudes basis q */
        double *q_sine = scratch + p->n_terms + 1 + n;
        for (int i = 0; i < n; i++) {
            double sum = 0.0;
            for (int j = 0; j < n; j++) sum += basis[i * n + j] * q[j];
            q_sine[i] = sum;
        }
        q = q_sine;
    }
    /* sigma/m = sum_s c_s G'_s q = H q with c_s = q^T G'_s q and H = sum_s c_s G'_s, both
     * over the upper triangles: pair (i, j) adds G'_s[i, j] w_ij to c_s, w_ij = (2 - delta_ij)
     * q_i q_j, and c_s G'_s[i, j] to H_ij; a fixed number of slots per pair, so no inner loop
     * of data-dependent length */
    int n_c = p->n_terms + 1;
    double *c = scratch, *sigma = c + n_c;
    for (int s = 0; s < n_c; s++) c[s] = 0.0;
    const int *term = p->pair_term;
    const double *val = p->pair_val;
    for (int i = 0; i < n; i++) {
        for (int j = i; j < n; j++) {
            double w = j == i ? q[i] * q[i] : 2.0 * (q[i] * q[j]);
            for (int l = 0; l < SK_PAIR_SLOTS; l++) c[term[l]] += val[l] * w;
            term += SK_PAIR_SLOTS;
            val += SK_PAIR_SLOTS;
        }
    }
    c[p->n_terms] = 0.0;  /* the padding's term: exactly zero whatever 0 w gave */
    /* H q with H symmetric: row i of the upper triangle serves sigma_i and, as column i of the
     * lower one, every sigma_j for j > i */
    for (int i = 0; i < n; i++) sigma[i] = 0.0;
    term = p->pair_term;
    val = p->pair_val;
    for (int i = 0; i < n; i++) {
        double sum = pair_sum(term, val, c) * q[i];
        term += SK_PAIR_SLOTS;
        val += SK_PAIR_SLOTS;
        for (int j = i + 1; j < n; j++) {
            double h = pair_sum(term, val, c);
            term += SK_PAIR_SLOTS;
            val += SK_PAIR_SLOTS;
            sum += h * q[j];
            sigma[j] += h * q[i];
        }
        sigma[i] += sum;
    }
    if (basis == NULL) {
        for (int i = 0; i < n; i++) accel[i] -= sigma[i];
        return;
    }
    for (int j = 0; j < n; j++) {  /* basis^T sigma */
        double sum = 0.0;
        for (int i = 0; i < n; i++) sum += basis[i * n + j] * sigma[i];
        accel[j] -= sum;
    }
}

static int plate_rk4(sk_plate *p, double *y, const double *b, double span)
{
    int n2 = 2 * p->n;
    long substeps = 1;
    int status = sk_plate_substeps(p, y, span, &substeps);
    if (status != SK_OK) return status;
    double h = span / (double)substeps;
    double h2 = 0.5 * h, h6 = h / 6.0;
    /* scratch: k1..k4, tmp (2n each), the held inputs (2n, see sk_plate_step), plate_rhs's */
    double *k1 = p->work, *k2 = k1 + n2, *k3 = k2 + n2, *k4 = k3 + n2, *tmp = k4 + n2;
    double *rhs_scratch = tmp + 2 * n2;
    for (long step = 0; step < substeps; step++) {
        plate_rhs(p, y, b, k1, rhs_scratch);
        for (int i = 0; i < n2; i++) tmp[i] = y[i] + h2 * k1[i];
        plate_rhs(p, tmp, b, k2, rhs_scratch);
        for (int i = 0; i < n2; i++) tmp[i] = y[i] + h2 * k2[i];
        plate_rhs(p, tmp, b, k3, rhs_scratch);
        for (int i = 0; i < n2; i++) tmp[i] = y[i] + h * k3[i];
        plate_rhs(p, tmp, b, k4, rhs_scratch);
        for (int i = 0; i < n2; i++) y[i] = y[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    }
    return SK_OK;
}

static double plate_pulse(const sk_plate *p, double t)
{
    return (p->pulse_t0 <= t && t < p->pulse_t0 + p->pulse_T) ? p->pulse_F : 0.0;
}

/* The held input term plus the pulse at the segment's midpoint. */
static void plate_input(const sk_plate *p, const double *b, double pulse, double *out)
{
    for (int i = 0; i < p->n; i++) out[i] = pulse != 0.0 ? b[i] + p->load_accel[i] * pulse : b[i];
}

int sk_plate_step(sk_plate *p, double *y, double t, double dt, const double *v_act,
                  double f_ext)
{
    if (!(dt > 0.0)) return SK_BAD_STEP;
    int n = p->n, np = p->n_patches;
    /* b and b + pulse live after the RK4 scratch */
    double *b = p->work + 5 * 2 * n, *segment_b = b + n;
    for (int i = 0; i < n; i++) {
        double sum = 0.0;
        if (v_act != NULL)
            for (int k = 0; k < np; k++) sum += p->actuator_accel[i * np + k] * v_act[k];
        b[i] = p->load_accel[i] * f_ext + sum;
    }
    double t_end = t + dt;
    double on = p->pulse_t0, off = p->pulse_t0 + p->pulse_T;
    int on_inside = t < on && on < t_end, off_inside = t < off && off < t_end;
    if (!on_inside && !off_inside) {
        plate_input(p, b, plate_pulse(p, 0.5 * (t + t_end)), segment_b);
        return plate_rk4(p, y, segment_b, dt);
    }
    double edges[3];
    int count = 0;
    if (on_inside) edges[count++] = on;
    if (off_inside) edges[count++] = off;
    if (count == 2 && edges[1] < edges[0]) {
        double swap = edges[0];
        edges[0] = edges[1];
        edges[1] = swap;
    }
    edges[count++] = t_end;
    double start = t;
    for (int e = 0; e < count; e++) {
        double stop = edges[e];
        plate_input(p, b, plate_pulse(p, 0.5 * (start + stop)), segment_b);
        int status = plate_rk4(p, y, segment_b, stop - start);
        if (status != SK_OK) return status;
        start = stop;
    }
    return SK_OK;
}

int sk_plate_native_step(void *stepper, double *io, double t, double h, char *why,
                         size_t size)
{
    sk_plate_stepper *s = (sk_plate_stepper *)stepper;
    sk_plate *plate = s->plate;
    int n2 = 2 * plate->n;
    const double *v_act = io, *f_ext = io + plate->n_patches;
    memcpy(s->trial, s->x, (size_t)n2 * sizeof(double));
    int status = sk_plate_step(plate, s->trial, t, h, v_act, *f_ext);
    if (status == SK_TOO_MANY_SUBSTEPS) { /* as fmu_plate.model.StepTooCostly says it */
        snprintf(why, size, "a step of %g s needs %.3g RK4 substeps, more than the %d "
                 "allowed: use a communication step of at most %.3g s or a larger "
                 "max_phase_step (now %g rad) at t = %g s; the step was discarded",
                 plate->failed_span, plate->failed_needed, (int)plate->max_substeps,
                 plate->failed_span * plate->max_substeps / plate->failed_needed,
                 plate->max_phase_step, t);
        return 1;
    }
    if (status != SK_OK) {
        snprintf(why, size, "the plate state is not finite (numerical blow-up) at t = %g s; "
                 "the step was discarded", t);
        return 1;
    }
    double measure = 0.0;
    for (int i = 0; i < n2; i++) measure += s->trial[i] * (s->trial[i] * s->blow_up_weights[i]);
    if (!(measure <= 1.0)) {
        snprintf(why, size, "numerical blow-up at t = %g s: modal amplitudes beyond %g plate "
                 "thicknesses (Euclidean norm); the step was discarded and the state kept at "
                 "t = %g s", t + h, s->blow_up_thicknesses, t);
        return 1;
    }
    memcpy(s->x, s->trial, (size_t)n2 * sizeof(double));
    double *out = io + plate->n_patches + 1;
    for (int r = 0; r < s->n_outputs; r++) {
        double sum = 0.0;
        for (int i = 0; i < n2; i++) sum += s->outputs_matrix[r * n2 + i] * s->x[i];
        out[r] = sum;
    }
    return 0;
}

long sk_plate_struct_size(int which)
{
    return which == 0 ? (long)sizeof(sk_plate) : which == 1 ? (long)sizeof(sk_plate_stepper) : 0;
}

#ifndef SK_PLATE_HEADER_DIGEST
#define SK_PLATE_HEADER_DIGEST ""
#endif

const char *sk_plate_header_digest(void) { return SK_PLATE_HEADER_DIGEST; }
