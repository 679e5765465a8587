/* The FMUs' native per-step path: fmi2DoStep and the inputs' and outputs' fmi2SetReal/
 * fmi2GetReal without entering Python.
 *
 * When an instance is initialized, its Python slave builds a plan (fmu_runtime/native_io.py):
 * the kernel structure of its model (step_kernel.h), a value buffer for its inputs and outputs,
 * its time and flags, all in memory the slave owns, and hands it to the front with
 * smartplate_native_attach during that call. From then on the front serves those calls here;
 * every other call still goes to Python, which first takes the buffer's values back (the
 * ``dirty`` flag says when) and afterwards returns its own. */
#ifndef SMARTPLATE_NATIVE_STEP_H
#define SMARTPLATE_NATIVE_STEP_H

#include <stddef.h>

#include "step_kernel.h"

#define NS_PLATE 1
#define NS_CONTROLLER 2

typedef struct {
    int kind;                 /* NS_PLATE or NS_CONTROLLER */
    void *kernel;             /* sk_plate or sk_controller */
    double *io;               /* inputs, then outputs */
    int n_inputs, n_outputs;
    const int *io_of_vr;      /* value reference -> index in io, or -1 */
    int n_vr;
    double *time;             /* the slave's time */
    int *dirty;               /* set here: Python must read io, time and flags back */
    int *step_failed;         /* set here on fmi2Discard */
    /* plate: state x (2n) stepped on a trial copy; outputs = outputs_matrix (n_outputs x 2n) x;
     * a step whose x^T diag(blow_up_weights) x > 1 is discarded */
    double *x, *trial;
    const double *outputs_matrix;
    const double *blow_up_weights;
    double blow_up_thicknesses;
    /* controller: the kernel is discretized for this step size (to 1e-12 relative; other
     * sizes go to Python, which discretizes and updates the plan) */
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
