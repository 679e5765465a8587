/*
 * A controller's model core in C (model.h), for the standalone controller FMUs: everything
 * fmu_controller.laws.ModalController sets up from its nominal plate and gains for every law,
 * then the same per-step kernel and step checks (sk_controller_native_step, law_kernel.c) the
 * Python FMU's native path runs. The law's own part is its law file
 * (controller_core.h).
 *
 * The numpy code is the reference: the nominal plate is plate_setup.c's (the plate's own
 * setup, linear), estimator.py (the modal filter and the actuators' pseudo-inverses with their
 * conditioning check, each mode's exact zero-order-hold model and its observer gains by
 * Ackermann's formula; behind a sensor low-pass the roll-off estimator, rolloff.c; with
 * observer_modes > 0 the residual-mode observer, residual.c), laws/base.py (the voltage
 * limits, damping_gains). The tests compare this core with it through the FMUs to 1e-12.
 */
#include "controller_core.h"

#include <complex.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dense.h"
#include "fmi2Functions.h" /* (fmi2OK, fmi2Discard: the statuses native_step.c returns) */

#define CONDITION_LIMIT 1e4 /* fmu_controller.estimator.CONDITION_LIMIT */
#define MAX_STEP_SIZE 1.0   /* fmu_controller.controller_fmu.ControllerSlave.max_step_size */


/* predicted, current (3N each), started, v_previous (P), has_previous, v (P), u_applied (N),
 * saturated, stepped; then the law's, the roll-off estimator's, the residual-mode observer's */
#define BASE_STATE (7 * N + 2 * P + 4)
size_t model_state_size(void) {
    return BASE_STATE + law_state_size() + ROLLOFF_STATE_SIZE + RESIDUAL_STATE_SIZE;
}

ModelInstance *model_new(void) {
    ModelInstance *m = (ModelInstance *)calloc(1, sizeof(ModelInstance));
    if (m && !(m->law = law_new())) {
        free(m);
        return NULL;
    }
    return m;
}

void model_free(ModelInstance *m) {
    if (!m) return;
    plate_structure_free(&m->plate);
    rolloff_free(&m->rolloff);
    residual_free(&m->residual);
    law_free(m->law);
    free(m);
}

double controller_damping_gain(double zeta_add, double mass, double stiffness, double slope,
                               double robust) {
    double z2m = 2 * pow(zeta_add, 2) * mass;
    double total = z2m * slope + sqrt(pow(z2m * slope, 2) + 2 * z2m * stiffness);
    return total - robust;
}

int controller_checked_pinv(const double *matrix, int rows, int cols, const char *what,
                            double *out, char *why, size_t size) {
    /* the patches along the first axis: rows of a (patches x N) matrix */
    int transposed = cols != N;
    int r = transposed ? cols : rows, c = N;
    if (r < c) {
        snprintf(why, size, "patch layout: %d patch(es) cannot %s %d modes; at least %d "
                 "patches are needed", r, what, N, N);
        return -1;
    }
    double a[P * N], u[P * N], s[N], v[N * N];
    for (int i = 0; i < r; i++)
        for (int j = 0; j < c; j++)
            a[i * c + j] = transposed ? matrix[j * cols + i] : matrix[i * cols + j];
    memcpy(u, a, sizeof(double) * r * c);
    dense_jacobi_svd(r, c, u, s, v);
    double cond = s[c - 1] > 0 ? s[0] / s[c - 1] : INFINITY;
    if (cond > CONDITION_LIMIT) {
        int weakest = 0;
        double least = INFINITY;
        for (int j = 0; j < c; j++) {
            double norm = 0.0;
            for (int i = 0; i < r; i++) norm += a[i * c + j] * a[i * c + j];
            if (sqrt(norm) < least) {
                least = sqrt(norm);
                weakest = j;
            }
        }
        snprintf(why, size, "patch layout cannot %s the modes: the matrix has condition number "
                 "%.3g > %g (mode (%d, %d) is nearly invisible to the patches, for example a "
                 "patch pair on one of its nodal lines); move 'patch_x'/'patch_y'", what, cond,
                 CONDITION_LIMIT, PLATE_MODE_M[weakest], PLATE_MODE_N[weakest]);
        return -1;
    }
    /* pinv(a) = V Sigma^-1 U^T (c x r); of the matrix as given: transposed back */
    for (int i = 0; i < c; i++)
        for (int k = 0; k < r; k++) {
            double sum = 0.0;
            for (int j = 0; j < c; j++) sum += v[i * c + j] * (u[k * c + j] / (s[j] * s[j]));
            if (transposed) out[k * c + i] = sum; /* pinv(a^T) = pinv(a)^T */
            else out[i * r + k] = sum;
        }
    return 0;
}

int controller_sampled_modes(int n, const double *omega, const double *mass,
                             const double *stiffness, const double *zeta,
                             const double *actuator, const double *sensor, double h, double *a,
                             double *b, double *g, double *c) {
    int size = 3 * n + P, nx = 2 * n;
    double *aug = (double *)calloc(2 * (size_t)size * size, sizeof(double));
    if (!aug) return -1;
    double *e = aug + (size_t)size * size;
    for (int i = 0; i < n; i++) {
        double inv_m = 1.0 / mass[i];
        double damping = 2.0 * zeta[i] * omega[i] * mass[i];
        aug[i * size + n + i] = 1.0;
        aug[(n + i) * size + i] = -(stiffness[i] * inv_m);
        aug[(n + i) * size + n + i] = -(damping * inv_m);
        for (int k = 0; k < P; k++) aug[(n + i) * size + nx + k] = inv_m * actuator[i * P + k];
        aug[(n + i) * size + nx + P + i] = inv_m;
    }
    for (int k = 0; k < size * size; k++) aug[k] *= h;
    if (dense_expm(size, aug, e) != 0) {
        free(aug);
        return -1;
    }
    for (int r = 0; r < nx; r++) {
        for (int col = 0; col < nx; col++) a[r * nx + col] = e[r * size + col];
        for (int k = 0; k < P; k++) b[r * P + k] = e[r * size + nx + k];
        for (int i = 0; i < n; i++) g[r * n + i] = e[r * size + nx + P + i];
    }
    memset(c, 0, sizeof(double) * P * nx);
    for (int k = 0; k < P; k++)
        for (int i = 0; i < n; i++) c[k * nx + i] = sensor[k * n + i];
    free(aug);
    return 0;
}

void controller_sampled_plate(const ModelInstance *m, double h, double *a, double *b, double *g,
                              double *c) {
    const PlateStructure *ps = &m->plate;
    if (controller_sampled_modes(N, ps->omega, ps->mass, ps->stiffness, m->zeta, ps->actuator,
                                 ps->sensor, h, a, b, g, c) != 0) { /* (NaN: every law refuses) */
        for (int k = 0; k < 2 * N * 2 * N; k++) a[k] = NAN;
        for (int k = 0; k < 2 * N * P; k++) b[k] = NAN;
        for (int k = 0; k < 2 * N * N; k++) g[k] = NAN;
    }
}

/* ---- the estimator's discretization (estimator.ModalEstimator._discretize) ---------------- */

static void discretize(ModelInstance *m, double dt) {
    double rot = sqrt(fmax(0.0, 1 - pow(m->damping, 2)));
    double complex poles[3] = {cexp(dt * m->bandwidth * (-m->damping + rot * I)),
                               cexp(dt * m->bandwidth * (-m->damping - rot * I)),
                               cexp(dt * m->bandwidth * -1.0)};
    double scale[3] = {1.0, dt, dt * dt};
    for (int i = 0; i < N; i++) {
        double omega = m->plate.omega[i], mass = m->plate.mass[i];
        double aug[16] = {0}, e[16];
        aug[0 * 4 + 1] = 1.0;
        aug[1 * 4 + 0] = -pow(omega, 2);
        aug[1 * 4 + 1] = -2 * m->zeta[i] * omega;
        aug[1 * 4 + 2] = 1.0;
        aug[1 * 4 + 3] = 1.0 / mass;
        for (int k = 0; k < 16; k++) aug[k] *= dt;
        dense_expm4(aug, e);
        double *phi = m->est_phi + 9 * i;
        for (int r = 0; r < 3; r++) {
            for (int c = 0; c < 3; c++) phi[3 * r + c] = e[r * 4 + c];
            m->est_gamma[3 * i + r] = e[r * 4 + 3];
        }
        /* Ackermann on the scaled states: K = p(A) O^-1 e_3, A = S Phi S^-1, c = [1 0 0] */
        double a[9];
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 3; c++) a[3 * r + c] = (scale[r] * phi[3 * r + c]) * (1 / scale[c]);
        double obs[9] = {1.0, 0.0, 0.0};
        for (int c = 0; c < 3; c++) obs[3 + c] = a[c];
        for (int c = 0; c < 3; c++) obs[6 + c] = a[0] * a[c] + a[1] * a[3 + c] + a[2] * a[6 + c];
        double unit[3] = {0.0, 0.0, 1.0};
        dense_solve(3, obs, unit);
        double complex poly[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, next[9];
        for (int z = 0; z < 3; z++) {
            for (int r = 0; r < 3; r++)
                for (int c = 0; c < 3; c++) {
                    double complex sum = 0;
                    for (int k = 0; k < 3; k++)
                        sum += poly[3 * r + k] * (a[3 * k + c] - (k == c ? poles[z] : 0));
                    next[3 * r + c] = sum;
                }
            memcpy(poly, next, sizeof poly);
        }
        double k_gain[3], phi_copy[9];
        for (int r = 0; r < 3; r++) {
            double sum = 0.0;
            for (int c = 0; c < 3; c++) sum += creal(poly[3 * r + c]) * unit[c];
            k_gain[r] = sum / scale[r];
        }
        memcpy(phi_copy, phi, sizeof phi_copy);
        dense_solve(3, phi_copy, k_gain); /* L = Phi^-1 K */
        for (int r = 0; r < 3; r++) m->est_gain[3 * i + r] = k_gain[r];
    }
    m->prepared = dt;
    m->plan.prepared_step = dt;
}

/* ---- the parameters ------------------------------------------------------------------- */

/* (controller_fmu.nominal_plate; the load, probe and initial state do not enter the law) */
Params controller_nominal_plate(const double *v) {
    Params p;
    memset(&p, 0, sizeof p);
    p.a = v[VR_a]; p.b = v[VR_b]; p.h = v[VR_h]; p.E = v[VR_E]; p.rho = v[VR_rho];
    p.nu = v[VR_nu]; p.patch_a = v[VR_patch_a]; p.patch_b = v[VR_patch_b];
    p.patch_h = v[VR_patch_h]; p.E_p = v[VR_E_p]; p.rho_p = v[VR_rho_p]; p.nu_p = v[VR_nu_p];
    p.d31 = v[VR_d31]; p.eps33 = v[VR_eps33];
    p.patch_model = (int)v[VR_patch_model];
    p.load_x = p.probe_x = p.a / 2;
    p.load_y = p.probe_y = p.b / 2;
    p.max_phase_step = 0.16;
    static const double zeros[N] = {0};
    p.zeta = v + VR_zeta; p.q0 = zeros; p.qd0 = zeros;
    p.patch_x = v + VR_patch_x; p.patch_y = v + VR_patch_y;
    return p;
}

static void publish(const ModelInstance *m, double *values) {
    for (int k = 0; k < P; k++) values[VR_v_act + k] = m->stepped ? m->v[k] : 0.0;
    for (int i = 0; i < N; i++) {
        values[VR_q_hat + i] = m->stepped ? m->est_current[3 * i] : 0.0;
        values[VR_qd_hat + i] = m->stepped ? m->est_current[3 * i + 1] : 0.0;
    }
}

/* The flat estimator's fields at a spare element until the roll-off estimator binds them
 * (the kernel reads them only then; the law's setup points its own structure's fields at
 * its arrays). */
static void point_at_spare(ModelInstance *m) {
    sk_controller *c = &m->kernel;
    double *spare = m->spare;
    int *spare_int = m->spare_int;
    c->flat_fa = c->flat_fb = c->flat_fc = c->flat_fd = spare;
    c->flat_start_lowpass = c->flat_start_state = spare;
    c->flat_W = c->flat_H = c->flat_G = c->flat_phi = c->flat_gamma = spare;
    c->flat_predicted = c->flat_corrected = c->flat_lowpass_state = c->flat_work = spare;
    c->flat_pick = spare_int;
}

int model_build(ModelInstance *m, double *values, char *why, size_t size) {
    int observer_modes = (int)values[VR_observer_modes];
    m->observes = observer_modes > 0;
    m->rolls_off = !m->observes && values[VR_sensor_lowpass_hz] > 0;
    if (m->rolls_off && rolloff_alloc(&m->rolloff, (int)values[VR_sensor_lowpass_order],
                                      values[VR_sensor_lowpass_hz]) != 0) {
        snprintf(why, size, "out of memory for the roll-off estimator");
        return -1;
    }
    Params p = controller_nominal_plate(values);
    if (plate_validate(&p, why, size) != 0) return -1;
    PlateStructure *ps = &m->plate;
    plate_structure_free(ps); /* (a build again after a failed initialization) */
    if (plate_structure(ps, &p, 0, why, size) != 0) return -1;
    for (int i = 0; i < N; i++) m->zeta[i] = p.zeta[i];
    if (m->observes) { /* (estimator.make_estimator) */
        if (observer_modes < N) {
            snprintf(why, size, "parameter 'observer_modes' must be 0 or at least the %d modes "
                     "the controller controls (got %d)", N, observer_modes);
            return -1;
        }
        if (residual_setup(&m->residual, &p, observer_modes, values[VR_est_bandwidth],
                           values[VR_sensor_lowpass_hz], (int)values[VR_sensor_lowpass_order],
                           why, size) != 0)
            return -1;
    }
    if (controller_checked_pinv(ps->sensor, P, N, "observe", m->filter, why, size) != 0 ||
        controller_checked_pinv(ps->actuator, N, P, "drive", m->force_to_voltage, why, size) != 0)
        return -1;
    m->bandwidth = values[VR_est_bandwidth];
    m->damping = values[VR_est_damping];
    double v_max = values[VR_v_max], field = values[VR_E_max] * p.patch_h, limit = 0.0;
    if (v_max > 0) limit = v_max;
    if (field > 0) limit = limit > 0 ? fmin(limit, field) : field;
    sk_controller *c = &m->kernel;
    memset(c, 0, sizeof *c);
    c->law = CONTROLLER_LAW;
    c->n = N;
    c->n_patches = P;
    c->est_filter = m->filter;
    c->est_gain = m->est_gain;
    c->est_phi = m->est_phi;
    c->est_gamma = m->est_gamma;
    c->est_predicted = m->est_predicted;
    c->est_current = m->est_current;
    c->est_started = &m->est_started;
    c->force_to_voltage = m->force_to_voltage;
    c->actuator = ps->actuator;
    c->v_limit = limit;
    c->slew_rate = values[VR_slew_rate];
    c->v_previous = m->v_previous;
    c->has_previous = &m->has_previous;
    c->v = m->v;
    c->u_desired = m->u_desired;
    c->u_applied = m->u_applied;
    c->saturated = &m->saturated;
    c->mass = ps->mass;
    c->work = m->work;
    point_at_spare(m);
    if (m->rolls_off) rolloff_bind(&m->rolloff, c, m->filter);
    if (m->observes) residual_bind(&m->residual, c);
    if (law_setup(m, m->law, values, why, size) != 0) return -1;
    /* the law's native step on the value table: inputs v_sens, then outputs */
    for (int k = 0; k < MODEL_N_VARIABLES; k++) m->io_of_vr[k] = -1;
    for (int k = 0; k < VR_qd_hat + N; k++) m->io_of_vr[k] = k;
    ns_plan *plan = &m->plan;
    plan->step = sk_controller_native_step;
    plan->model = c;
    plan->n_inputs = P;
    plan->n_outputs = P + 2 * N;
    plan->io_of_vr = m->io_of_vr;
    plan->n_vr = MODEL_N_VARIABLES;
    plan->time = &m->time;
    plan->dirty = &m->dirty;
    plan->step_failed = &m->step_failed;
    m->prepared = -1.0;
    plan->prepared_step = -1.0;
    publish(m, values);
    return 0;
}

int model_retune(ModelInstance *m, double *values, char *why, size_t size) {
    (void)m; (void)values; (void)why; (void)size; /* (a controller has no tunable parameter) */
    return 0;
}

int model_step(ModelInstance *m, double *values, double t, double h, void *context,
               model_logger *log) {
    char message[512];
    if (h > MAX_STEP_SIZE) { /* the host may retry with shorter steps */
        char got[40];
        snprintf(message, sizeof message, "communication step size %s s is longer than this "
                 "FMU's limit of %g s; nothing was done", plate_number(h, got), MAX_STEP_SIZE);
        log(context, fmi2Discard, message);
        return MODEL_DISCARD;
    }
    /* A step size that differs from the prepared one by rounding only keeps the
     * discretization (native_step.c); another one is discretized anew. */
    if (!(fabs(h - m->prepared) <= 1e-12 * m->prepared)) {
        discretize(m, h);
        if ((m->rolls_off && rolloff_discretize(&m->rolloff, m->est_phi, m->est_gamma, m->filter,
                                                m->bandwidth, m->damping, h, message,
                                                sizeof message) != 0) ||
            (m->observes && residual_discretize(&m->residual, h, message, sizeof message) != 0) ||
            law_discretize(m, m->law, h, message, sizeof message) != 0) {
            m->prepared = -1.0; /* (nothing was stepped: the next call discretizes again) */
            m->plan.prepared_step = -1.0;
            log(context, fmi2Discard, message);
            return MODEL_DISCARD;
        }
    }
    m->plan.io = values;
    int status = ns_do_step(&m->plan, t, h, context, log);
    m->stepped = 1;
    return status == fmi2OK ? MODEL_OK : status == fmi2Discard ? MODEL_DISCARD : MODEL_ERROR;
}

void model_save(const ModelInstance *m, double *state) {
    double *s = state;
    for (int k = 0; k < 3 * N; k++) *s++ = m->est_predicted[k];
    for (int k = 0; k < 3 * N; k++) *s++ = m->est_current[k];
    *s++ = m->est_started;
    for (int k = 0; k < P; k++) *s++ = m->v_previous[k];
    *s++ = m->has_previous;
    for (int k = 0; k < P; k++) *s++ = m->v[k];
    for (int i = 0; i < N; i++) *s++ = m->u_applied[i];
    *s++ = m->saturated;
    *s++ = m->stepped;
    law_save(m->law, s);
    s += law_state_size();
    if (m->rolls_off) rolloff_save(&m->rolloff, s);
    else for (int k = 0; k < ROLLOFF_STATE_SIZE; k++) s[k] = 0.0;
    s += ROLLOFF_STATE_SIZE;
    if (m->observes) residual_save(&m->residual, s);
    else for (int k = 0; k < RESIDUAL_STATE_SIZE; k++) s[k] = 0.0;
}

int model_load(ModelInstance *m, double *values, const double *state, char *why, size_t size) {
    for (size_t k = 0; k < model_state_size(); k++)
        if (!isfinite(state[k])) {
            snprintf(why, size, "its controller state is not finite");
            return -1;
        }
    const double *s = state;
    for (int k = 0; k < 3 * N; k++) m->est_predicted[k] = *s++;
    for (int k = 0; k < 3 * N; k++) m->est_current[k] = *s++;
    m->est_started = *s++ != 0.0;
    for (int k = 0; k < P; k++) m->v_previous[k] = *s++;
    m->has_previous = *s++ != 0.0;
    for (int k = 0; k < P; k++) m->v[k] = *s++;
    for (int i = 0; i < N; i++) m->u_applied[i] = *s++;
    m->saturated = *s++ != 0.0;
    m->stepped = *s++ != 0.0;
    law_load(m->law, s);
    s += law_state_size();
    if (m->rolls_off) rolloff_load(&m->rolloff, s);
    s += ROLLOFF_STATE_SIZE;
    if (m->observes) residual_load(&m->residual, s);
    publish(m, values);
    return 0;
}
