/* The built-in control laws' per-step kernel (fmu_controller.laws).
 *
 * Python computes everything at initialization (observer and filter discretizations, gains)
 * and fills the structures below with pointers to its own arrays (fmu_controller.native_laws),
 * as the standalone FMU's setup (controller_core.c and its law file) does in C; a call then
 * does one communication step without allocating memory. The numpy laws are the reference
 * this kernel is tested against.
 *
 * sk_controller is what every law shares: the estimator, the force-to-voltage map, the
 * limits, the outputs of the last step (law_kernel.c). Each law family has its own structure
 * and functions, in its own file (sk_law_ops below): sk_fat (kernel_fat.c: FAT-VVEC, FBL,
 * BSC), sk_velocity (kernel_velocity.c: DVF, DOB), sk_ppf (kernel_ppf.c),
 * sk_linear (kernel_linear.c: any discrete linear law) and sk_fxlms (kernel_fxlms.c);
 * sk_controller.law names the law and law_state points at its structure.
 */
#ifndef SMARTPLATE_LAW_KERNEL_H
#define SMARTPLATE_LAW_KERNEL_H

#include <stddef.h>

#define SK_LAW_VVEC 1
#define SK_LAW_FBL 2
#define SK_LAW_BSC 3
#define SK_LAW_DVF 4
#define SK_LAW_PPF 5
#define SK_LAW_DOB 6
/* Any law given by its discrete linear model per step: u = C z + D e, z <- A z + B e with
 * e = [q^; q^'] (fmu_controller.laws.LinearModalController), or with lin_sensor = 1 the
 * voltages v = C z + D e from e = v_sens (fmu_controller.laws.SensorLinearController) */
#define SK_LAW_LINEAR 7
/* FxLMS: DVF's u = -g_v q' plus the feedforward v += sum_k Re(W_k e^{j w_k t}) per patch */
#define SK_LAW_FXLMS 8
#define SK_LAWS 9              /* the law ids are 1 .. SK_LAWS - 1 */

#define SK_DRIFT_NONE 0
#define SK_DRIFT_PROJECTION 1
#define SK_DRIFT_SIGMA 2

#define SK_SATURATION_FREEZE 0
#define SK_SATURATION_AUGMENTED 1

typedef struct {
    int law;                /* SK_LAW_* */
    const void *law_state;  /* the law's structure (sk_fat, ... as the law says) */
    int n;                  /* modes */
    int n_patches;
    /* modal estimator: filter (n x P), and per mode gain (3), Phi (3 x 3), Gamma (3) */
    const double *est_filter;
    const double *est_gain;
    const double *est_phi;
    const double *est_gamma;
    double *est_predicted;  /* n x 3 state [q, q', a] before the correction */
    double *est_current;    /* n x 3 after the correction */
    int *est_started;
    /* force to voltage and back */
    const double *force_to_voltage;  /* P x n */
    const double *actuator;          /* n x P */
    const double *mass;     /* n: nominal modal masses (DOB, and the FAT laws' chi filter) */
    double v_limit;         /* |v| <= v_limit (the lower of v_max and E_max patch_h); 0 none */
    /* slew limit |v - v_previous| <= slew_rate h (0 none), not on the first step */
    double slew_rate;
    double *v_previous;     /* P: the voltages of the last step */
    int *has_previous;      /* 0 until the first step (and after a reset) */
    /* outputs of the last step */
    double *v;              /* P */
    double *u_desired;      /* n */
    double *u_applied;      /* n */
    int *saturated;
    /* est_flat = 1: a low-passed estimator (fmu_controller.estimator.LowPassedEstimator) as one
     * linear system instead of the per-mode observers (est_gain, est_phi, est_gamma,
     * est_predicted unused). Per step, with y = v_sens: the sensor low-pass z = fc s + fd y,
     * s <- fa s + fb y (flat_lowpass states s); the correction c = p + G (W z - H p) (p the
     * flat_states predicted, W z the flat_observed signals it is corrected by); the estimate
     * [q, q', a] of mode i is c[pick[3 i + r]] (est_current); the prediction p <- Phi c + Gamma w,
     * w the applied modal force (n) or, with flat_voltage_input, the applied voltages (P). The
     * first sample starts from s = S_lp y and p = S_p y (flat_start_lowpass, flat_start_state).
     * Matrices row-major; flat_work holds P + flat_observed + flat_lowpass doubles. */
    int est_flat;
    int flat_states, flat_lowpass, flat_observed, flat_voltage_input;
    const double *flat_fa, *flat_fb, *flat_fc, *flat_fd;
    const double *flat_start_lowpass, *flat_start_state;
    const double *flat_W, *flat_H, *flat_G, *flat_phi, *flat_gamma;
    const int *flat_pick;
    double *flat_predicted, *flat_corrected, *flat_lowpass_state;
    double *flat_work;
    double *work;           /* scratch: 7 n + n^2 + n_patches doubles */
} sk_controller;

/* FAT-VVEC, FBL, BSC (kernel_fat.c): the Chebyshev basis and the weights W^_eta, W^_M */
typedef struct {
    int n_basis;
    int mapping;            /* 0 fold, 1 restart */
    double window;
    double adaptation_sign;
    const double *q_eta;    /* n: W^_eta column i adapts with q_eta[i] */
    double Q_M, kappa, Phi;
    int drift;
    double w_max, m_max;
    double sigma_leak;      /* 1/s: W - W(0) decays as exp(-sigma_leak t) (drift sigma) */
    double *w_eta;          /* n_basis x n */
    double *w_m;            /* n_basis x n^2 */
    const double *w_m_start;
    double *driver;         /* n */
    double *regressor;      /* n */
    double *phi;            /* n_basis */
    const double *m_floor;  /* n */
    int has_floor;
    /* adaptation on a clipped step: 0 freeze (none), 1 augmented error; the shortfall filter
     * chi (2 x n: chi_e, chi_e') follows chi <- chi_phi chi + chi_gamma du / mass per mode
     * (chi_phi n x 4, chi_gamma n x 2, the ZOH of the law's loop around the nominal plate) and
     * the weights adapt on driver - driver_matrix [chi_e; chi_e'] (driver_matrix n x 2n) */
    int saturation_adaptation;
    const double *driver_matrix;
    const double *chi_phi;
    const double *chi_gamma;
    double *chi;
    int *chi_active;        /* 0 until a limit first acts (chi is exactly 0 until then) */
    /* gains: VVEC Lambda, k_ds (n); FBL K_p, K_d and P B (2n x n); BSC c1, c2 */
    double Lambda, K_p, K_d, c1, c2;
    const double *k_ds;
    const double *PB;
} sk_fat;

/* DVF and DOB (kernel_velocity.c): u = -g_v q' (DVF); DOB also subtracts dob_share
 * d_filtered, d = mass a^ (the estimator's force state) and d_filtered += dob_alpha
 * (d - d_filtered), dob_alpha = 1 - exp(-bandwidth h) */
typedef struct {
    const double *g_v;      /* n */
    double dob_share, dob_alpha;
    double *d_filtered;     /* n */
    double *dob_d;          /* n: d of the last command */
} sk_velocity;

/* PPF (kernel_ppf.c): g, nominal stiffness (n), filters xi (n x 2), their ZOH Phi (n x 4),
 * Gamma (n x 2) */
typedef struct {
    double ppf_g;
    const double *stiffness;
    double *xi;
    double *ppf_q;          /* n: the estimate the filters are driven by */
    const double *ppf_phi;
    const double *ppf_gamma;
} sk_ppf;

/* A discrete linear law (kernel_linear.c): n_states z, A (n_states^2), B (n_states x m),
 * C (r x n_states), D (r x m), all row-major, with m = 2n inputs e and r = n modal forces, or
 * with lin_sensor m = r = P (sensor voltages in, voltages out); lin_e (m) holds e of the last
 * command, lin_next (n_states) is scratch; with lin_freeze a step whose voltages a limit cut
 * propagates z <- A z without its input (anti-windup) */
typedef struct {
    int n_states;
    int lin_sensor;
    int lin_freeze;
    const double *lin_A;
    const double *lin_B;
    const double *lin_C;
    const double *lin_D;
    double *lin_z;
    double *lin_e;
    double *lin_next;
} sk_linear;

/* FxLMS (kernel_fxlms.c): DVF's u = -g_v q' (g_v n), and ff_count harmonics w_k (ff_omega),
 * complex weights W_k = ff_w_re + j ff_w_im (ff_count x P, row-major), the path's
 * pseudo-inverses G_k^+ (ff_gain_re, ff_gain_im, ff_count x P x P); ff_phase (2 ff_count)
 * holds cos, sin of w_k t of the last command. While no limit cuts the voltages,
 * W_k -= (2 h / ff_adapt_time) G_k^+ v_sens e^{-j w_k t} */
typedef struct {
    const double *g_v;
    int ff_count;
    double ff_adapt_time;
    const double *ff_omega;
    const double *ff_gain_re;
    const double *ff_gain_im;
    double *ff_w_re;
    double *ff_w_im;
    double *ff_phase;
} sk_fxlms;

/* One communication step: the estimate, the law's voltages (c->v) and its adaptation; 0, or
 * -1 (nothing done) when c->law names no law */
int sk_controller_step(const sk_controller *c, double t, double h, const double *v_sens);

/* ---- the contract of a law's kernel (sk_controller_step calls these, in this order) ---- */

typedef struct {
    /* u (n) from the estimate (q, qd) at t (a law that drives the voltages straight from the
     * sensor voltages sets u = 0 and keeps v_sens) */
    void (*command)(const sk_controller *c, double t, const double *q, const double *qd,
                    const double *v_sens, double *u);
    /* NULL, or the voltages v (P) after the force-to-voltage map, before the limits: a
     * feedforward added, or a sensor law's own voltages */
    void (*voltages)(const sk_controller *c, double *v);
    /* after the limits (saturated: they cut the voltages v_desired): adaptation, filters,
     * the law's state over the step */
    void (*update)(const sk_controller *c, double h, int saturated, const double *v_desired,
                   const double *v_sens);
} sk_law_ops;

extern const sk_law_ops sk_vvec_ops, sk_fbl_ops, sk_bsc_ops;  /* kernel_fat.c */
extern const sk_law_ops sk_dvf_ops, sk_dob_ops;                /* kernel_velocity.c */
extern const sk_law_ops sk_ppf_ops;                            /* kernel_ppf.c */
extern const sk_law_ops sk_linear_ops;                         /* kernel_linear.c */
extern const sk_law_ops sk_fxlms_ops;                          /* kernel_fxlms.c */

/* The law's step as the FMUs' native per-step path calls it (native_step.h): io holds the
 * inputs v_sens (P), then the outputs v_act (P), q_hat (n), qd_hat (n); 0, or 1 with the
 * reason in why when the voltages are not finite (the step is discarded). */
int sk_controller_native_step(void *controller, double *io, double t, double h, char *why,
                              size_t size);

/* sizeof(sk_controller) for which = 0, of sk_fat, sk_velocity, sk_ppf, sk_linear,
 * sk_fxlms for 1 .. 5, else 0 (the loader's check, as plate_kernel.h's). */
long sk_controller_struct_size(int which);
/* The structure the law (SK_LAW_*) reads its law_state as, by its number above (1 sk_fat ..
 * 5 sk_fxlms); 0 for no such law. */
int sk_law_structure(int law);

/* The SHA-256 (first 16 hex digits) of this header, as the install's build defines it
 * (SK_LAW_HEADER_DIGEST); "" in an FMU's binary. */
const char *sk_controller_header_digest(void);

#endif
