/* A law given by its discrete linear model; see linear_model.h. */
#include "linear_model.h"

#include <stdlib.h>

void linear_model_free(LinearModel *lin) {
    free(lin->A);
    free(lin->B);
    free(lin->C);
    free(lin->D);
    free(lin->z);
    free(lin->e);
    free(lin->next);
    lin->A = lin->B = lin->C = lin->D = lin->z = lin->e = lin->next = NULL;
}

int linear_model_alloc(LinearModel *lin, int n_states, int n_in, int n_out) {
    linear_model_free(lin);
    size_t nz = (size_t)n_states, in = (size_t)n_in, out = (size_t)n_out;
    lin->n_states = n_states;
    lin->n_in = n_in;
    lin->n_out = n_out;
    /* (one element at least of each: a law without states still binds its pointers) */
    lin->A = (double *)calloc(nz * nz + 1, sizeof(double));
    lin->B = (double *)calloc(nz * in + 1, sizeof(double));
    lin->C = (double *)calloc(out * nz + 1, sizeof(double));
    lin->D = (double *)calloc(out * in + 1, sizeof(double));
    lin->z = (double *)calloc(nz + 1, sizeof(double));
    lin->e = (double *)calloc(in + 1, sizeof(double));
    lin->next = (double *)calloc(nz + 1, sizeof(double));
    if (lin->A && lin->B && lin->C && lin->D && lin->z && lin->e && lin->next) return 0;
    linear_model_free(lin);
    return -1;
}

void linear_model_bind(LinearModel *lin, sk_controller *controller, int sensor, int freeze) {
    sk_linear *c = &lin->kernel;
    controller->law_state = c;
    c->n_states = lin->n_states;
    c->lin_sensor = sensor;
    c->lin_freeze = freeze;
    c->lin_A = lin->A;
    c->lin_B = lin->B;
    c->lin_C = lin->C;
    c->lin_D = lin->D;
    c->lin_z = lin->z;
    c->lin_e = lin->e;
    c->lin_next = lin->next;
}
