/* The smart plate's per-step kernel.
 *
 * Python (fmu_plate.model) computes everything at initialization (stress-function matrices,
 * piezo matrices) and fills sk_plate with pointers to its own arrays, as the standalone FMU's
 * setup (plate_setup.c) does in C; a call then does one communication step without allocating
 * memory. The numpy step in fmu_plate.model is the reference this kernel is tested against
 * (fmu_plate.kernel_binding loads it with ctypes).
 */
#ifndef SMARTPLATE_PLATE_KERNEL_H
#define SMARTPLATE_PLATE_KERNEL_H

#include <stddef.h>

/* Status codes of the kernels. */
#define SK_OK 0
#define SK_NOT_FINITE 1      /* the state is not finite (numerical blow-up) */
#define SK_BAD_STEP 2        /* step size not > 0 */
#define SK_TOO_MANY_SUBSTEPS 3 /* a stretch needs more than max_substeps RK4 substeps */

#define SK_PAIR_SLOTS 4      /* stress terms per pair of modes, at most (sk_plate) */

/* The plate: y' = [q'; -(K/M) q - (C/M) q' - sigma(q)/M + b], b = (B v + phi f) / M held over
 * the step, classical RK4 with substeps sized from the amplitude (fmu_plate.model). */
typedef struct {
    int n;                 /* modes */
    int n_patches;
    int n_terms;           /* S, stress terms; 0 for the linear plate */
    /* G'_s = G_s sqrt(4/m) (membrane.py, g_stacked) is symmetric, and on a pair i <= j of
     * modes at most SK_PAIR_SLOTS of the G'_s are non-zero (the four cosine terms (|m_i -+ m_j|,
     * |n_i -+ n_j|); for i = j two of them vanish and the two uniform stresses take their place).
     * So G' is kept pair by pair, the n (n + 1) / 2 pairs i <= j numbered row by row: slot l of
     * pair p holds G'_s[i, j] = pair_val[SK_PAIR_SLOTS p + l] of the term
     * s = pair_term[SK_PAIR_SLOTS p + l]; unused slots hold 0 of the term S, which the kernel
     * keeps at zero. */
    const int *pair_term;
    const double *pair_val;
    const double *stiffness_over_mass;  /* K_i / M_i, n */
    const double *damping_over_mass;    /* C_i / M_i, n */
    const double *load_accel;           /* phi_i / M_i, n */
    const double *actuator_accel;       /* B_ik / M_i, n x P row-major */
    const double *amplitude_weights;    /* 2n: 1 for q, 1/omega^2 for q' */
    /* NULL, or the plate's modes in the sine modes (laminate patches, fmu_plate.model): n x n
     * row-major, the cubic force is then basis^T sigma(basis q) */
    const double *basis;
    double omega_max;
    double kappa;
    double max_phase_step;
    double pulse_F, pulse_t0, pulse_T;
    double max_substeps;   /* the most RK4 substeps one stretch may take */
    double *work;          /* scratch: 14 n + S + 1 doubles */
    /* after SK_TOO_MANY_SUBSTEPS: the stretch (s) and the substeps it needed */
    double failed_span, failed_needed;
} sk_plate;

int sk_plate_substeps(sk_plate *p, const double *y, double span, long *substeps);
int sk_plate_step(sk_plate *p, double *y, double t, double dt, const double *v_act,
                  double f_ext);

/* The plate's step as the FMUs' native per-step path calls it (native_step.h): the state x
 * (2n) advances on a trial copy, and a step whose x^T diag(blow_up_weights) x > 1 is
 * discarded; io holds the inputs [v_act (P), f_ext], then the outputs
 * outputs_matrix (n_outputs x 2n) x. */
typedef struct {
    sk_plate *plate;
    double *x, *trial;
    const double *outputs_matrix;
    int n_outputs;
    const double *blow_up_weights;
    double blow_up_thicknesses;
} sk_plate_stepper;

/* 0, or 1 with the reason in why: the step was discarded (ns_model_step, native_step.h) */
int sk_plate_native_step(void *stepper, double *io, double t, double h, char *why,
                         size_t size);

/* sizeof(sk_plate) for which = 0, sizeof(sk_plate_stepper) for 1, else 0: the loader compares
 * them with its own declarations, so a kernel built from other sources (a stale build) is
 * refused instead of reading its structures wrongly. */
long sk_plate_struct_size(int which);

/* The SHA-256 (first 16 hex digits) of this header the library was compiled from, as the
 * install's build defines it (SK_PLATE_HEADER_DIGEST); "" when the build did not (an FMU's
 * binary, compiled together with its Python): then only the structure sizes are checked. */
const char *sk_plate_header_digest(void);

#endif
