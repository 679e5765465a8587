/* The FMUs' native per-step path; see native_step.h. */
#include "native_step.h"

#include <math.h>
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

int ns_do_step(ns_plan *p, double t, double h, void *instance, ns_logger *log)
{
    /* A step size that differs from the prepared one by rounding only (a master counting
     * time in integer nanoseconds, like libcosim) keeps the discretization. */
    if (p->prepared_step != 0.0 && !(fabs(h - p->prepared_step) <= 1e-12 * p->prepared_step))
        return -1;
    /* (the front has checked that t is this FMU's time) */
    *p->dirty = 1;
    char why[512];
    if (p->step(p->model, p->io, t, h, why, sizeof why) != 0) {
        log(instance, fmi2Discard, why);
        *p->step_failed = 1;
        return fmi2Discard;
    }
    *p->time = t + h;
    return fmi2OK;
}
