/* The plate's setup in C, shared by the standalone FMUs' model cores (plate_core.c, and a
 * controller's nominal plate): the rules among its parameters (params.py's validate, in its
 * words), the Navier frequencies and modal masses (modes.py), the laminate patches' modes
 * (model.laminate_modes), the exact membrane coupling as the kernel's pair table and the
 * substep bound kappa (membrane.py, model.py) and the piezo matrices (piezo.py). N and P are
 * the build's mode and patch counts (model_config.h). */
#ifndef SMARTPLATE_PLATE_SETUP_H
#define SMARTPLATE_PLATE_SETUP_H

#include <stddef.h>

#include "model_config.h"

#define N PLATE_N_MODES
#define P PLATE_N_PATCHES
#define Q0_OVER_H 10.0 /* fmu_plate.params.Q0_OVER_H */
#define PATCH_LAMINATE 1

/* The plate's parameters (SI), per-mode and per-patch ones pointing into the value table. */
typedef struct {
    double a, b, h, E, rho, nu, patch_a, patch_b, patch_h, E_p, rho_p, nu_p, d31, eps33;
    double pulse_F, pulse_t0, pulse_T, load_x, load_y, probe_x, probe_y, max_phase_step;
    int nonlinear, inplane, patch_model;
    const double *zeta, *q0, *qd0, *patch_x, *patch_y;
} Params;

/* What the setup computes from the parameters. */
typedef struct {
    double omega[N], mass[N], stiffness[N];
    double *basis;          /* N x N: the plate's modes in the sine modes, or NULL (ideal) */
    double actuator[N * P]; /* basis^T B, N per V */
    double sensor[P * N];   /* V per m */
    int n_terms;            /* stress terms (0: linear) */
    int *pair_term;         /* the kernel's pair table (plate_kernel.h) */
    double *pair_val;
    double kappa;           /* the substep bound's stiffening coefficient */
} PlateStructure;

/* A linear plate's modes for a mode set chosen at run time (a controller's residual-mode
 * observer models more modes than the build's): fmu_plate.PlateModel's frequencies, masses,
 * laminate modes and piezo matrices of a linear plate with these modes. */
typedef struct {
    int n;
    double *omega, *mass, *stiffness; /* n */
    double *basis;                    /* n x n, or NULL (ideal patches) */
    double *actuator;                 /* n x P, N per V */
    double *sensor;                   /* P x n, V per m */
} PlateModes;

/* The rules among several parameters (each alone within its declaration): 0, or -1 and why. */
int plate_validate(const Params *p, char *why, size_t size);
/* Frequencies, masses, the laminate modes, the piezo matrices and, with `nonlinear`, the
 * membrane's pair table and kappa: 0, or -1 and why (free it with plate_structure_free). */
int plate_structure(PlateStructure *s, const Params *p, int nonlinear, char *why, size_t size);
void plate_structure_free(PlateStructure *s);
/* The linear plate of the `count` modes (mode_m[i], mode_n[i]): 0, or -1 and why (free it with
 * plate_modes_free, also after a failure). */
int plate_modes(PlateModes *s, const Params *p, int count, const int *mode_m,
                const int *mode_n, char *why, size_t size);
void plate_modes_free(PlateModes *s);
/* modes.lowest_modes: the `count` modes of lowest frequency of the a x b plate, ascending, ties
 * broken by (m, n): 0, or -1 out of memory. */
int plate_lowest_modes(int count, double a, double b, int *mode_m, int *mode_n);
/* lambda_max(-(G_0 + G_0^T) / 2), G_0 (P x P, V/V) the static sensor gain of the simply
 * supported bare plate summed over the sine modes inside the ellipse of `n_terms` lattice
 * points (piezo.static_sensor_gain): the static loop gain that bounds collocated feedback. */
double plate_static_loop_gain(const Params *p, int n_terms);
/* out (N x cols) = basis^T in (N x cols): quantities per sine mode as per plate mode. */
void plate_to_modes(const PlateStructure *s, const double *in, int cols, double *out);
/* alpha_i = m_i pi / a, beta_i = n_i pi / b (1/m). */
double plate_alpha(int i, const Params *p);
double plate_beta(int i, const Params *p);
/* A number as Python's repr writes it (the messages read as params.py's). */
const char *plate_number(double value, char out[40]);

#endif
