/* The contract between a standalone model and the FMI faces (fmi2_model_face.c), as the
 * Modelica Reference FMUs' model.h: the faces know no model, a model knows no FMI.
 *
 * A model is compiled with a configuration its build generates (the variables, the mode set,
 * the GUID: fixed for the FMU). The face keeps every variable's value in one table of doubles
 * indexed by value reference (Integer and Boolean values are exact in a double), checks what a
 * host sets against the declarations below, and calls the model to build itself from the
 * table, to apply a tunable change, to step, and to save and load its state. */
#ifndef SMARTPLATE_MODEL_H
#define SMARTPLATE_MODEL_H

#include <stddef.h>

#define MV_REAL 0
#define MV_INTEGER 1
#define MV_BOOLEAN 2

#define MV_PARAMETER 0
#define MV_INPUT 1
#define MV_OUTPUT 2
#define MV_LOCAL 3

/* bounds: which of low (>= or >) and high (<= or <) apply */
#define MV_GE 1
#define MV_GT 2
#define MV_LE 4
#define MV_LT 8

typedef struct {
    const char *name;
    int type;        /* MV_REAL, MV_INTEGER, MV_BOOLEAN */
    int causality;   /* MV_PARAMETER, MV_INPUT, MV_OUTPUT, MV_LOCAL (constants) */
    int tunable;     /* a parameter that may change after initialization */
    double start;
    int bounds;      /* MV_GE | MV_LE, ... */
    double low, high;
    int n_items;     /* an option: the values 0 .. n_items - 1 */
    const char *allowed; /* the declaration's allowed values, completing "must be " */
} ModelVariable;

#define MODEL_OK 0
#define MODEL_DISCARD 1 /* the step was refused, the state kept (fmi2Discard) */
#define MODEL_ERROR 2   /* the model may be inconsistent (fmi2Error, state error) */

typedef struct ModelInstance ModelInstance;
typedef void model_logger(void *context, int status, const char *message);

/* The build's identity and variables (value reference = index). */
const char *model_identifier(void);
const char *model_guid(void);
const ModelVariable *model_variables(size_t *count);
/* The table's elements a value reference of the FMI description names, into *elements, and
 * their number: 1 for a scalar, an array's length for its first element's reference (FMI
 * 3.0), 0 for a reference the description does not declare. */
int model_elements(unsigned int vr, const int **elements);
/* doubles in the model's saved state (fixed for the build) */
size_t model_state_size(void);

ModelInstance *model_new(void);
void model_free(ModelInstance *m);
/* Build from the value table (every parameter within its declaration): 0, and the outputs
 * written into values; or -1 and why (the parameters that break a rule among several). */
int model_build(ModelInstance *m, double *values, char *why, size_t size);
/* Apply the tunable parameters of values: 0 (outputs updated), or -1 and why. */
int model_retune(ModelInstance *m, double *values, char *why, size_t size);
/* One communication step from t to t + h, inputs and outputs in values: MODEL_OK, or
 * MODEL_DISCARD / MODEL_ERROR with the reason logged through log(context, ...). */
int model_step(ModelInstance *m, double *values, double t, double h, void *context,
               model_logger *log);
void model_save(const ModelInstance *m, double *state);
/* The saved state into a built model: 0 (outputs updated), or -1 and why. */
int model_load(ModelInstance *m, double *values, const double *state, char *why, size_t size);

#endif
