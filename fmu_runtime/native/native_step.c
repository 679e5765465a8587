/* The FMUs' native per-step path; see native_step.h. */
#include "native_step.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"

#ifndef SMARTPLATE_STANDALONE /* (a standalone FMU steps its own plan: no Python attaches one) */
__thread void **ns_attach_slot = NULL;

int smartplate_native_attach(void *plan)
{
    if (!ns_attach_slot) return -1; /* not called from within a call of the front */
    *ns_attach_slot = plan;
    return 0;
}
#endif

int ns_set_real(ns_plan *p, const unsigned int vr[], size_t n, const double value[])
{
    for (size_t k = 0; k < n; k++) {
        if (vr[k] >= (unsigned int)p->n_vr) return 0;
        int slot = p->io_of_vr[vr[k]];
        if (slot < 0 || slot >= p->n_inputs || !isfinite(value[k])) return 0;
    }
    for (size_t k = 0; k < n; k++) p->io[p->io_of_vr[vr[k]]] = value[k];
    *p->dirty = 1;
    return 1;
}

int ns_get_real(const ns_plan *p, const unsigned int vr[], size_t n, double value[])
{
    for (size_t k = 0; k < n; k++)
        if (vr[k] >= (unsigned int)p->n_vr || p->io_of_vr[vr[k]] < 0) return 0;
    for (size_t k = 0; k < n; k++) value[k] = p->io[p->io_of_vr[vr[k]]];
    return 1;
}

static int discard(ns_plan *p, void *instance, ns_logger *log, const char *message)
{
    log(instance, fmi2Discard, message);
    *p->step_failed = 1;
    *p->dirty = 1;
    return fmi2Discard;
}

static int plate_step(ns_plan *p, double t, double h, void *instance, ns_logger *log)
{
    sk_plate *plate = (sk_plate *)p->kernel;
    int n2 = 2 * plate->n;
    const double *v_act = p->io, *f_ext = p->io + plate->n_patches;
    char message[512];
    memcpy(p->trial, p->x, (size_t)n2 * sizeof(double));
    int status = sk_plate_step(plate, p->trial, t, h, v_act, *f_ext);
    if (status == SK_TOO_MANY_SUBSTEPS) { /* as fmu_plate.model.StepTooCostly says it */
        snprintf(message, sizeof message, "a step of %g s needs %.3g RK4 substeps, more than "
                 "the %d allowed: use a communication step of at most %.3g s or a larger "
                 "max_phase_step (now %g rad) at t = %g s; the step was discarded",
                 plate->failed_span, plate->failed_needed, (int)plate->max_substeps,
                 plate->failed_span * plate->max_substeps / plate->failed_needed,
                 plate->max_phase_step, t);
        return discard(p, instance, log, message);
    }
    if (status != SK_OK) {
        snprintf(message, sizeof message, "the plate state is not finite (numerical blow-up) "
                 "at t = %g s; the step was discarded", t);
        return discard(p, instance, log, message);
    }
    double measure = 0.0;
    for (int i = 0; i < n2; i++) measure += p->trial[i] * (p->trial[i] * p->blow_up_weights[i]);
    if (!(measure <= 1.0)) {
        snprintf(message, sizeof message,
                 "numerical blow-up at t = %g s: modal amplitudes beyond %g plate thicknesses "
                 "(Euclidean norm); the step was discarded and the state kept at t = %g s",
                 t + h, p->blow_up_thicknesses, t);
        return discard(p, instance, log, message);
    }
    memcpy(p->x, p->trial, (size_t)n2 * sizeof(double));
    double *out = p->io + p->n_inputs;
    for (int r = 0; r < p->n_outputs; r++) {
        double sum = 0.0;
        for (int i = 0; i < n2; i++) sum += p->outputs_matrix[r * n2 + i] * p->x[i];
        out[r] = sum;
    }
    return fmi2OK;
}

static int controller_step(ns_plan *p, double t, double h, void *instance, ns_logger *log)
{
    const sk_controller *c = (const sk_controller *)p->kernel;
    sk_controller_step(c, t, h, p->io);
    double square = 0.0;
    for (int k = 0; k < c->n_patches; k++) square += c->v[k] * c->v[k];
    if (!isfinite(square)) {
        char message[256];
        snprintf(message, sizeof message, "the control law produced non-finite voltages at "
                 "t = %g s (adaptive weights diverged?); the step was discarded", t);
        return discard(p, instance, log, message);
    }
    /* outputs: v_act[k], q_hat[i], qd_hat[i] */
    double *out = p->io + p->n_inputs;
    for (int k = 0; k < c->n_patches; k++) out[k] = c->v[k];
    for (int i = 0; i < c->n; i++) {
        out[c->n_patches + i] = c->est_current[3 * i];
        out[c->n_patches + c->n + i] = c->est_current[3 * i + 1];
    }
    return fmi2OK;
}

int ns_do_step(ns_plan *p, double t, double h, void *instance, ns_logger *log)
{
    /* A step size that differs from the prepared one by rounding only (a master counting
     * time in integer nanoseconds, like libcosim) keeps the discretization. */
    if (p->kind == NS_CONTROLLER && !(fabs(h - p->prepared_step) <= 1e-12 * p->prepared_step))
        return -1;
    /* (the front has checked that t is this FMU's time) */
    *p->dirty = 1;
    int status = p->kind == NS_PLATE ? plate_step(p, t, h, instance, log)
                                     : controller_step(p, t, h, instance, log);
    if (status == fmi2OK) *p->time = t + h;
    return status;
}
