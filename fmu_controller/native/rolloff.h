/* The roll-off estimator of a standalone controller (fmu_controller.estimator.RollOffEstimator,
 * sensor_lowpass_hz > 0): a digital Butterworth on every sensor sample, and per mode a current
 * observer of [q, q', a, the low-pass's states driven by q] corrected by the low-passed modal
 * signal, its error poles the modal estimator's three and the low-pass's own. The kernel runs
 * it as its flat estimator (est_flat, law_kernel.h); this file makes its matrices. */
#ifndef SMARTPLATE_ROLLOFF_H
#define SMARTPLATE_ROLLOFF_H

#include <stddef.h>

#include "model.h"
#include "plate_setup.h"
#include "law_kernel.h"

#define ROLLOFF_MAX_ORDER 8 /* sensor_lowpass_order's upper bound */
/* the largest state it saves: the predicted states and the low-pass's */
#define ROLLOFF_STATE_SIZE (N * (3 + ROLLOFF_MAX_ORDER) + ROLLOFF_MAX_ORDER * P)

/* The arrays of a low-passed estimator the kernel runs as its flat estimator (est_flat,
 * law_kernel.h: the fields of the same names there), owned by the estimator that fills them. */
typedef struct {
    double *fa, *fb, *fc, *fd; /* the low-pass on the P sensors (kron(I_P, .)) */
    double *start_lowpass, *start_state, *H, *G, *phi, *gamma;
    double *predicted, *corrected, *lowpass_state, *work;
} FlatArrays;

/* The kernel's flat estimator on these arrays: `states` predicted states, `lowpass` low-pass
 * states, corrected by the `observed` signals W z (W observed x P), the prediction driven by
 * the voltages (`voltage_input`) or the modal forces; mode i's estimate at pick[3 i ..]. */
void flat_bind(sk_controller *c, const FlatArrays *a, int states, int lowpass, int observed,
               int voltage_input, const double *W, const int *pick);

typedef struct {
    int order, block, n_states, n_lowpass; /* block = 3 + order states per mode */
    double corner_hz;
    FlatArrays flat;
    int pick[3 * N];
} RollOff;

/* estimator.sensor_lowpass: the digital Butterworth of `order` at corner_hz for the step dt
 * on each of the P sensors (kron(I_P, .): fa nf x nf, fb nf x P, fc P x nf, fd P x P, nf =
 * order P) and one channel's poles (order of them, or poles NULL): 0, or -1 and why (a corner
 * not below the Nyquist frequency, in the Python FMU's words). */
int sensor_lowpass(int order, double corner_hz, double dt, double *fa, double *fb, double *fc,
                   double *fd, double _Complex *poles, char *why, size_t size);
/* Its arrays for `order` (freed first if any): 0, or -1 out of memory. */
int rolloff_alloc(RollOff *r, int order, double corner_hz);
void rolloff_free(RollOff *r);
/* The kernel's flat estimator on r (its modal filter `filter`, N x P). */
void rolloff_bind(RollOff *r, sk_controller *c, const double *filter);
/* The matrices for the step dt (the per-mode ZOH models est_phi, est_gamma made, N of each):
 * 0, or -1 and why (a corner not below the Nyquist frequency, in the Python FMU's words). */
int rolloff_discretize(RollOff *r, const double *est_phi, const double *est_gamma,
                       const double *filter, double bandwidth, double damping, double dt,
                       char *why, size_t size);
void rolloff_save(const RollOff *r, double *state);
void rolloff_load(RollOff *r, const double *state);

#endif
