/* A law given by its discrete linear model alone (laws/base.py's StateSpaceController): per
 * step u = C z + D e, then z <- A z + B e, with e = [q^; q^'] and u the modal forces
 * (LinearModalController), or e = v_sens and u the voltages (SensorLinearController); the
 * kernel's generic linear law runs it. The law files of such laws (law_resonant.c,
 * law_cppf.c) fill the matrices for each step size. */
#ifndef SMARTPLATE_LINEAR_MODEL_H
#define SMARTPLATE_LINEAR_MODEL_H

#include "law_kernel.h"

typedef struct {
    int n_states, n_in, n_out;
    double *A, *B, *C, *D; /* row-major: n_states^2, n_states x n_in, n_out x n_states,
                            * n_out x n_in */
    double *z, *e, *next;  /* the states, the last command's input, scratch */
    sk_linear kernel;      /* the kernel's linear law on these */
} LinearModel;

/* Zeroed matrices and states of these sizes (freed first if any): 0, or -1 out of memory. */
int linear_model_alloc(LinearModel *lin, int n_states, int n_in, int n_out);
void linear_model_free(LinearModel *lin);
/* The kernel's linear law on lin: `sensor` for a law in sensor space, `freeze` for one whose
 * states run without their input on a step a limit cut (anti-windup). */
void linear_model_bind(LinearModel *lin, sk_controller *c, int sensor, int freeze);

#endif
