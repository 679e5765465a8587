/* The FMUs' native per-step path: fmi2DoStep and the inputs' and outputs' fmi2SetReal/
 * fmi2GetReal without entering Python.
 *
 * When an instance is initialized, its Python slave builds a plan (fmu_runtime/native_io.py):
 * its model's step function and the structure it steps (the model's kernel), a value buffer
 * for its inputs and outputs, its time and flags, all in memory the slave owns, and hands it
 * to the front with smartplate_native_attach during that call. From then on the front serves
 * those calls here; every other call still goes to Python, which first takes the buffer's
 * values back (the ``dirty`` flag says when) and afterwards returns its own. A standalone
 * FMU's core steps the same plan in C. Nothing here knows a model. */
#ifndef SMARTPLATE_NATIVE_STEP_H
#define SMARTPLATE_NATIVE_STEP_H

#include <stddef.h>

/* A model's step (the contract its kernel implements, e.g. plate_kernel.h, law_kernel.h):
 * advance ``model`` over [t, t + h] from the inputs io[0 .. n_inputs) and write the outputs
 * after them; 0, or 1 to discard the step, with the reason in why (size bytes). */
typedef int ns_model_step(void *model, double *io, double t, double h, char *why, size_t size);

typedef struct {
    ns_model_step *step;
    void *model;              /* what step advances */
    double *io;               /* inputs, then outputs */
    int n_inputs, n_outputs;
    const int *io_of_vr;      /* value reference -> index in io, or -1 */
    int n_vr;
    double *time;             /* the slave's time */
    int *dirty;               /* set here: Python must read io, time and flags back */
    int *step_failed;         /* set here on fmi2Discard */
    /* 0: any step size; else the model is prepared for this one only (to 1e-12 relative: a
     * sampled-data law's discretization), other sizes (and a negative value, not prepared yet)
     * go to Python, which prepares the model and updates the plan */
    double prepared_step;
} ns_plan;

typedef void ns_logger(void *instance, int status, const char *message);

/* The front points this at its instance's plan slot before each call into Python, so that
 * smartplate_native_attach (called by Python during that call) knows the instance. */
extern __thread void **ns_attach_slot;
int smartplate_native_attach(void *plan);

/* 1 if served (all references inputs, finite values / all in io), 0 to go to Python. */
int ns_set_real(ns_plan *p, const unsigned int vr[], size_t n, const double value[]);
int ns_get_real(const ns_plan *p, const unsigned int vr[], size_t n, double value[]);
/* fmi2Status of the step, or -1 to let Python do it. */
int ns_do_step(ns_plan *p, double t, double h, void *instance, ns_logger *log);

#endif
