/* The residual-mode observer; see residual.h. Each step follows estimator.py's numpy
 * (make_estimator's model, ResidualModeObserver._discretize and step_matrices). */
#include "residual.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "controller_core.h"
#include "dense.h"

void residual_free(Residual *r) {
    plate_modes_free(&r->model);
    double **arrays[] = {&r->zeta, &r->flat.fa, &r->flat.fb, &r->flat.fc, &r->flat.fd,
                         &r->flat.start_lowpass, &r->flat.start_state, &r->flat.H, &r->flat.G,
                         &r->flat.phi, &r->flat.gamma, &r->flat.predicted, &r->flat.corrected,
                         &r->flat.lowpass_state, &r->flat.work};
    for (size_t k = 0; k < sizeof arrays / sizeof arrays[0]; k++) {
        free(*arrays[k]);
        *arrays[k] = NULL;
    }
}

/* make_estimator's model: the controlled modes, then the lowest of the others. */
static int model_modes(const Params *p, int count, int *mode_m, int *mode_n) {
    for (int i = 0; i < N; i++) {
        mode_m[i] = PLATE_MODE_M[i];
        mode_n[i] = PLATE_MODE_N[i];
    }
    if (count == N) return 0;
    int candidates = count + N;
    int *lowest_m = (int *)malloc(sizeof(int) * 2 * (size_t)candidates);
    if (!lowest_m) return -1;
    int *lowest_n = lowest_m + candidates;
    if (plate_lowest_modes(candidates, p->a, p->b, lowest_m, lowest_n) != 0) {
        free(lowest_m);
        return -1;
    }
    int k = N;
    for (int j = 0; j < candidates && k < count; j++) {
        int controlled = 0;
        for (int i = 0; i < N; i++)
            controlled |= lowest_m[j] == PLATE_MODE_M[i] && lowest_n[j] == PLATE_MODE_N[i];
        if (controlled) continue;
        mode_m[k] = lowest_m[j];
        mode_n[k] = lowest_n[j];
        k++;
    }
    free(lowest_m);
    return 0;
}

int residual_setup(Residual *r, const Params *p, int observer_modes, double bandwidth,
                   double corner_hz, int order, char *why, size_t size) {
    residual_free(r);
    memset(r, 0, sizeof *r);
    int no = observer_modes;
    r->n_model = no;
    r->bandwidth = bandwidth;
    r->corner_hz = corner_hz;
    r->order = order;
    r->n_lowpass = corner_hz > 0 ? order * P : 0;
    r->n_states = 2 * no + N + r->n_lowpass;
    int *modes = (int *)malloc(sizeof(int) * 2 * (size_t)no);
    if (!modes || model_modes(p, no, modes, modes + no) != 0) {
        free(modes);
        snprintf(why, size, "out of memory for the residual-mode observer");
        return -1;
    }
    int failed = plate_modes(&r->model, p, no, modes, modes + no, why, size);
    free(modes);
    if (failed) return -1;
    size_t ns = (size_t)r->n_states, nf = (size_t)r->n_lowpass;
    size_t sizes[] = {no, nf * nf, nf * P, P * nf, P * P, nf * P, ns * P, P * ns, ns * P, ns * ns,
                      ns * P, ns, ns, nf, 2 * P + nf};
    double **arrays[] = {&r->zeta, &r->flat.fa, &r->flat.fb, &r->flat.fc, &r->flat.fd,
                         &r->flat.start_lowpass, &r->flat.start_state, &r->flat.H, &r->flat.G,
                         &r->flat.phi, &r->flat.gamma, &r->flat.predicted, &r->flat.corrected,
                         &r->flat.lowpass_state, &r->flat.work};
    for (size_t k = 0; k < sizeof arrays / sizeof arrays[0]; k++)
        if (!(*arrays[k] = (double *)calloc(sizes[k] + 1, sizeof(double)))) {
            snprintf(why, size, "out of memory for the residual-mode observer");
            return -1;
        }
    /* a residual mode has the least damping of the controlled ones */
    double least = p->zeta[0];
    for (int i = 0; i < N; i++) {
        r->zeta[i] = p->zeta[i];
        least = fmin(least, p->zeta[i]);
    }
    for (int i = N; i < no; i++) r->zeta[i] = least;
    for (int k = 0; k < P * P; k++) r->identity[k] = k / P == k % P;
    for (int i = 0; i < N; i++) {
        r->pick[3 * i] = i;
        r->pick[3 * i + 1] = no + i;
        r->pick[3 * i + 2] = 2 * no + i;
    }
    double controlled[P * N]; /* the model's sensor columns of the controlled modes */
    for (int k = 0; k < P; k++)
        for (int i = 0; i < N; i++) controlled[k * N + i] = r->model.sensor[k * no + i];
    return controller_checked_pinv(controlled, P, N, "observe", r->filter, why, size);
}

void residual_bind(Residual *r, sk_controller *c) {
    flat_bind(c, &r->flat, r->n_states, r->n_lowpass, P, 1, r->identity, r->pick);
}

int residual_discretize(Residual *r, double dt, char *why, size_t size) {
    int no = r->n_model, nx = 2 * no, nf = r->n_lowpass, ns = r->n_states, res = no - N;
    const PlateModes *model = &r->model;
    FlatArrays *f = &r->flat;
    if (nf && sensor_lowpass(r->order, r->corner_hz, dt, f->fa, f->fb, f->fc, f->fd, NULL, why,
                             size) != 0)
        return -1;
    if (!nf)
        for (int k = 0; k < P * P; k++) r->flat.fd[k] = r->identity[k];
    size_t nss = (size_t)ns * ns;
    /* a b g c (the sampled plate), q, scale, column, then phi_s q_s h_s, cov, ct hc, inner inv */
    double *heap = (double *)calloc((size_t)nx * nx + (size_t)nx * P + (size_t)nx * no +
                                        (size_t)P * nx + 4 * nss + 3 * (size_t)ns * P +
                                        2 * (size_t)ns + (size_t)no + 2 * P * P + 1,
                                    sizeof(double));
    if (!heap) {
        snprintf(why, size, "out of memory for the residual-mode observer");
        return -1;
    }
    double *a = heap, *b = a + (size_t)nx * nx, *g = b + (size_t)nx * P,
           *c = g + (size_t)nx * no, *q = c + (size_t)P * nx, *phi_s = q + nss,
           *q_s = phi_s + nss, *cov = q_s + nss, *h_s = cov + nss, *ct = h_s + (size_t)ns * P,
           *hc = ct + (size_t)ns * P, *scale = hc + (size_t)ns * P, *column = scale + ns,
           *inner = column + no, *inv = inner + P * P;
    int status = -1;
    if (controller_sampled_modes(no, model->omega, model->mass, model->stiffness, r->zeta,
                                 model->actuator, model->sensor, dt, a, b, g, c) != 0) {
        snprintf(why, size, "out of memory for the residual-mode observer");
        goto done;
    }
    double *phi = r->flat.phi, *gamma = r->flat.gamma, *h = r->flat.H;
    memset(phi, 0, sizeof(double) * nss);
    memset(gamma, 0, sizeof(double) * ns * P);
    memset(h, 0, sizeof(double) * P * ns);
    for (int row = 0; row < nx; row++) {
        for (int col = 0; col < nx; col++) phi[row * ns + col] = a[row * nx + col];
        /* a = d / m of the controlled modes, held over the step: the force m a through G */
        for (int i = 0; i < N; i++) phi[row * ns + nx + i] = g[row * no + i] * model->mass[i];
        for (int k = 0; k < P; k++) gamma[row * P + k] = b[row * P + k];
    }
    for (int i = 0; i < N; i++) phi[(nx + i) * ns + nx + i] = 1.0;
    for (int k = 0; k < P; k++) {
        for (int col = 0; col < nx; col++) { /* fd C, or C */
            double sum = 0.0;
            for (int l = 0; l < P; l++) sum += r->flat.fd[k * P + l] * c[l * nx + col];
            h[k * ns + col] = nf ? sum : c[k * nx + col];
        }
        for (int j = 0; j < nf; j++) h[k * ns + nx + N + j] = r->flat.fc[k * nf + j];
    }
    for (int j = 0; j < nf; j++) {
        for (int col = 0; col < nx; col++) { /* fb C */
            double sum = 0.0;
            for (int l = 0; l < P; l++) sum += r->flat.fb[j * P + l] * c[l * nx + col];
            phi[(nx + N + j) * ns + col] = sum;
        }
        for (int l = 0; l < nf; l++) phi[(nx + N + j) * ns + nx + N + l] = r->flat.fa[j * nf + l];
    }
    /* the weights (estimator.py's docstring), densities made per-step variances */
    const double r_c = 1.0, w = r->bandwidth;
    for (int j = 0; j < no; j++) {
        double sum = 0.0;
        for (int k = 0; k < P; k++) sum += model->sensor[k * no + j] * model->sensor[k * no + j];
        column[j] = sqrt(sum);
    }
    double most = 0.0; /* a mode the sensors barely see is weighted at SENSED_FLOOR */
    for (int j = 0; j < no; j++) most = fmax(most, column[j]);
    for (int j = 0; j < no; j++) column[j] = fmax(column[j], RESIDUAL_SENSED_FLOOR * most);
    for (int i = 0; i < N; i++)
        q[(nx + i) * ns + nx + i] = pow(w, 6) * r_c / (column[i] * column[i]) * dt;
    for (int row = 0; row < nx; row++) /* g_res diag g_res^T, g_res = G_res m_res */
        for (int col = 0; col < nx; col++) {
            double sum = 0.0;
            for (int j = 0; j < res; j++) {
                double density = pow(w, 4) * r_c / (column[N + j] * column[N + j]) / dt;
                double mass = model->mass[N + j];
                sum += (g[row * no + N + j] * mass) * density * (g[col * no + N + j] * mass);
            }
            q[row * ns + col] = sum;
        }
    double noise[P * P];
    for (int k = 0; k < P * P; k++) noise[k] = r->identity[k] * r_c / dt;
    /* scaled states (volts at each sensor, volts per step, ...) condition the equation */
    for (int j = 0; j < no; j++) {
        scale[j] = column[j];
        scale[no + j] = column[j] * dt;
    }
    for (int i = 0; i < N; i++) scale[nx + i] = column[i] * dt * dt;
    for (int j = 0; j < nf; j++) scale[nx + N + j] = 1.0;
    for (int row = 0; row < ns; row++) {
        for (int col = 0; col < ns; col++) { /* phi_s^T and q_s */
            phi_s[col * ns + row] = phi[row * ns + col] * scale[row] / scale[col];
            q_s[row * ns + col] = q[row * ns + col] * scale[row] * scale[col];
        }
        for (int k = 0; k < P; k++) h_s[row * P + k] = h[k * ns + row] / scale[row]; /* h_s^T */
    }
    if (dense_riccati(ns, P, phi_s, h_s, q_s, noise, cov) != 0) {
        char step[40];
        snprintf(why, size, "parameters 'observer_modes', 'sensor_lowpass_hz', 'est_bandwidth': "
                 "the residual-mode observer has no stabilising Kalman gain at step %s s (the "
                 "doubling iteration did not converge)", plate_number(dt, step));
        goto done;
    }
    /* gain_s = cov h_s^T (h_s cov h_s^T + r)^-1, gain = gain_s / scale */
    dense_matmul(ns, ns, P, cov, h_s, ct);
    for (int k = 0; k < P; k++)
        for (int l = 0; l < P; l++) {
            double sum = 0.0;
            for (int j = 0; j < ns; j++) sum += h_s[j * P + k] * ct[j * P + l];
            inner[k * P + l] = sum + noise[k * P + l];
        }
    memcpy(inv, r->identity, sizeof(double) * P * P);
    if (dense_solve_many(P, inner, inv, P) != 0) {
        snprintf(why, size, "parameters 'observer_modes', 'sensor_lowpass_hz', 'est_bandwidth': "
                 "the residual-mode observer's innovation covariance is singular");
        goto done;
    }
    dense_matmul(ns, P, P, ct, inv, hc);
    for (int row = 0; row < ns; row++)
        for (int k = 0; k < P; k++) r->flat.G[row * P + k] = hc[row * P + k] / scale[row];
    /* step_matrices: the first sample's states, the low-pass settled on it */
    memset(r->flat.start_state, 0, sizeof(double) * ns * P);
    for (int i = 0; i < N; i++)
        for (int k = 0; k < P; k++) r->flat.start_state[i * P + k] = r->filter[i * P + k];
    if (nf) {
        double *lhs = phi_s; /* (scratch) */
        for (int j = 0; j < nf * nf; j++) lhs[j] = (j / nf == j % nf) - r->flat.fa[j];
        memcpy(r->flat.start_lowpass, r->flat.fb, sizeof(double) * nf * P);
        if (dense_solve_many(nf, lhs, r->flat.start_lowpass, P) != 0) {
            snprintf(why, size, "parameter 'sensor_lowpass_hz': the low-pass has no settled "
                     "state at step %g s", dt);
            goto done;
        }
        memcpy(r->flat.start_state + (size_t)(ns - nf) * P, r->flat.start_lowpass,
               sizeof(double) * nf * P);
    }
    status = 0;
done:
    free(heap);
    return status;
}

void residual_save(const Residual *r, double *state) {
    for (int k = 0; k < RESIDUAL_STATE_SIZE; k++) state[k] = 0.0;
    for (int k = 0; k < r->n_states; k++) state[k] = r->flat.predicted[k];
    for (int k = 0; k < r->n_lowpass; k++) state[r->n_states + k] = r->flat.lowpass_state[k];
}

void residual_load(Residual *r, const double *state) {
    for (int k = 0; k < r->n_states; k++) r->flat.predicted[k] = state[k];
    for (int k = 0; k < r->n_lowpass; k++) r->flat.lowpass_state[k] = state[r->n_states + k];
}
