/* The velocity feedback laws' kernel (DVF, DOB; sk_velocity, law_kernel.h; numpy:
 * fmu_controller.laws.velocity). */
#include "law_kernel.h"

static const sk_velocity *velocity_of(const sk_controller *c)
{
    return (const sk_velocity *)c->law_state;
}

static void dvf_command(const sk_controller *c, double t, const double *q, const double *qd,
                        const double *v_sens, double *u)
{
    (void)t, (void)q, (void)v_sens;
    const sk_velocity *k = velocity_of(c);
    for (int i = 0; i < c->n; i++) u[i] = -k->g_v[i] * qd[i];
}

static void dob_command(const sk_controller *c, double t, const double *q, const double *qd,
                        const double *v_sens, double *u)
{
    (void)t, (void)q, (void)v_sens;
    const sk_velocity *k = velocity_of(c);
    for (int i = 0; i < c->n; i++) {
        k->dob_d[i] = c->mass[i] * c->est_current[3 * i + 2];
        u[i] = -k->g_v[i] * qd[i] - k->dob_share * k->d_filtered[i];
    }
}

/* the low-pass of the estimated load runs whether the limits cut the voltages or not, as in
 * numpy */
static void dob_update(const sk_controller *c, double h, int saturated, const double *v_desired,
                       const double *v_sens)
{
    (void)h, (void)saturated, (void)v_desired, (void)v_sens;
    const sk_velocity *k = velocity_of(c);
    for (int i = 0; i < c->n; i++)
        k->d_filtered[i] = k->d_filtered[i] + k->dob_alpha * (k->dob_d[i] - k->d_filtered[i]);
}

const sk_law_ops sk_dvf_ops = {dvf_command, NULL, NULL};
const sk_law_ops sk_dob_ops = {dob_command, NULL, dob_update};
