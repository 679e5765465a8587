/* A standalone controller's model core (model.h): what every law shares, in C. The law's own
 * part (its gains, what changes with the step size, its state) is a law file behind the
 * contract below, one per law family: law_velocity.c (DVF, DOB), law_fat.c (FAT-VVEC, FBL,
 * BSC), law_ppf.c (PPF), law_fxlms.c (FxLMS), and on linear_model.c law_resonant.c,
 * law_cppf.c and law_lqg.c (the resonant law, CPPF and LQG). The build compiles this core with the
 * law's file and CONTROLLER_LAW (model_config.h) naming the law. */
#ifndef SMARTPLATE_CONTROLLER_CORE_H
#define SMARTPLATE_CONTROLLER_CORE_H

#include <stddef.h>

#include "model.h"
#include "native_step.h"
#include "plate_setup.h"
#include "residual.h"
#include "rolloff.h"
#include "law_kernel.h"

typedef struct LawData LawData; /* a law's own setup and state (its law file) */

struct ModelInstance {
    sk_controller kernel;
    ns_plan plan;
    double time;
    int dirty, step_failed;
    int io_of_vr[MODEL_N_VARIABLES];
    PlateStructure plate; /* the nominal (linear) plate */
    double zeta[N];
    double filter[N * P], force_to_voltage[P * N];
    double bandwidth, damping;
    double prepared;      /* the step size the estimator is discretized for (-1: none) */
    double est_gain[3 * N], est_phi[9 * N], est_gamma[3 * N];
    double est_predicted[3 * N], est_current[3 * N];
    int est_started;
    double v_previous[P];
    int has_previous;
    double v[P], u_desired[N], u_applied[N];
    int saturated;
    double work[7 * N + N * N + P];
    double spare[1];      /* what the flat estimator's fields point at until bound */
    int spare_int[1];
    int stepped;          /* a step was taken (before it the outputs are zero) */
    int rolls_off;        /* sensor_lowpass_hz > 0: the roll-off estimator instead */
    RollOff rolloff;
    int observes;         /* observer_modes > 0: the residual-mode observer instead */
    Residual residual;
    LawData *law;
};

/* ---- the contract every law file implements ------------------------------------------------ */

LawData *law_new(void); /* zeroed; NULL when out of memory */
void law_free(LawData *d);
/* The law's gains from the value table (every parameter within its declaration; the nominal
 * plate, the estimator's poles and the limits are set), its fields of m->kernel pointed at
 * d's arrays, its state reset: 0, or -1 and why (in the Python FMU's words). */
int law_setup(ModelInstance *m, LawData *d, const double *values, char *why, size_t size);
/* What changes with the step size h, after the estimator's discretization: 0, or -1 and why. */
int law_discretize(ModelInstance *m, LawData *d, double h, char *why, size_t size);
/* The law's state: its size in doubles (fixed for the build), saved, loaded (finite). */
size_t law_state_size(void);
void law_save(const LawData *d, double *state);
void law_load(LawData *d, const double *state);

/* ---- shared by the laws -------------------------------------------------------------------- */

/* The nominal plate of the value table: the controller's plate parameters, the others at the
 * plate's defaults. */
Params controller_nominal_plate(const double *values);
/* estimator.checked_pinv: the pseudo-inverse (cols x rows, into out) of a P x N sensor or an
 * N x P actuator matrix that must have rank N, in its words for a layout that cannot `what`
 * ("observe", "drive") the modes: 0, or -1 and why. */
int controller_checked_pinv(const double *matrix, int rows, int cols, const char *what,
                            double *out, char *why, size_t size);
/* estimator.sampled_plate of a linear plate's n modes (each's omega, mass, stiffness, zeta;
 * actuator n x P, sensor P x n): a (2n x 2n), b (2n x P), g (2n x n), c (P x 2n), as below:
 * 0, or -1 out of memory. */
int controller_sampled_modes(int n, const double *omega, const double *mass,
                             const double *stiffness, const double *zeta,
                             const double *actuator, const double *sensor, double h, double *a,
                             double *b, double *g, double *c);
/* estimator.sampled_plate: the nominal plate's modes, x = [q; q'], sampled with the voltages
 * and a modal force held over h (exact: scipy's expm algorithm): x <- a x + b v + g f,
 * v_sens = c x; a (2N x 2N), b (2N x P), g (2N x N), c (P x 2N), row-major. */
void controller_sampled_plate(const ModelInstance *m, double h, double *a, double *b, double *g,
                              double *c);
/* laws/base.damping_gains for one mode: the gain c - robust that adds the damping ratio
 * zeta_add to a mode of mass m and stiffness k when the law's linear part is c (q' + slope q). */
double controller_damping_gain(double zeta_add, double mass, double stiffness, double slope,
                               double robust);

#endif
