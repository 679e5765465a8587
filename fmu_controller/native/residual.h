/* The residual-mode observer of a standalone controller (fmu_controller.estimator.
 * ResidualModeObserver, observer_modes > 0): a steady-state Kalman filter of the sensor
 * voltages on a linear plate of more modes than the controller controls (the controlled modes,
 * then the next lowest ones, the residual modes) and the sensor low-pass, if any, driven by
 * the applied voltages. The kernel runs it as its flat estimator (est_flat, law_kernel.h);
 * this file makes the model (plate_modes, for the mode set chosen at run time), its
 * discretization and the Kalman gain (dense_riccati). */
#ifndef SMARTPLATE_RESIDUAL_H
#define SMARTPLATE_RESIDUAL_H

#include <stddef.h>

#include "law_kernel.h"
#include "model.h"
#include "plate_setup.h"
#include "rolloff.h"

#define RESIDUAL_MAX_MODES 96      /* observer_modes' upper bound (laws/base.py) */
#define RESIDUAL_SENSED_FLOOR 1e-6 /* estimator.SENSED_FLOOR */
/* the largest state it saves: the predicted states and the low-pass's */
#define RESIDUAL_STATE_SIZE (2 * RESIDUAL_MAX_MODES + N + 2 * ROLLOFF_MAX_ORDER * P)

typedef struct {
    int n_model, order, n_lowpass, n_states; /* n_states = 2 n_model + N + n_lowpass */
    double corner_hz, bandwidth;             /* (corner_hz 0: no low-pass) */
    PlateModes model;                        /* the controlled modes first */
    double *zeta;                            /* n_model */
    double filter[N * P];                    /* the first sample's modal filter */
    double identity[P * P];                  /* the correction reads the low-passed sensors */
    FlatArrays flat;
    int pick[3 * N];
} Residual;

/* The observer of `observer_modes` (N <= observer_modes <= RESIDUAL_MAX_MODES) modes on the
 * nominal plate p (its N zeta), with the sensor low-pass of corner_hz (0: none) and `order`:
 * 0, or -1 and why (in the Python FMU's words). Free it with residual_free, also after a
 * failure. */
int residual_setup(Residual *r, const Params *p, int observer_modes, double bandwidth,
                   double corner_hz, int order, char *why, size_t size);
void residual_free(Residual *r);
/* The kernel's flat estimator on r. */
void residual_bind(Residual *r, sk_controller *c);
/* The matrices and the Kalman gain for the step dt: 0, or -1 and why. */
int residual_discretize(Residual *r, double dt, char *why, size_t size);
void residual_save(const Residual *r, double *state);
void residual_load(Residual *r, const double *state);

#endif
