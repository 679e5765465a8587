/*
 * The FMI 2.0 Co-Simulation face of the standalone FMUs: the whole FMU in C, over one model
 * (model.h), with no run-time dependency beyond the C library and libm.
 *
 * It is the Python-backed front's behaviour (fmu_front.c and the Python slave together), kept
 * in one place for every standalone model:
 *
 *  - the FMI 2.0 state machine (fmi2_states.h): calls not allowed in the current state return
 *    fmi2Error with a logged message and change nothing;
 *  - fmi2Instantiate checks the GUID (the build's, fixed in the binary) and refuses another;
 *  - every set is checked before anything is applied, all values of a call or none: type,
 *    finite Reals, causality (outputs and constants cannot be set), fixed parameters only
 *    before initialization ends, each parameter against its declared range (the message names
 *    it and the range); a tunable change while stepping is applied by the model, which may
 *    refuse it (a rule among several parameters), and then nothing of the call is applied;
 *  - fmi2ExitInitializationMode builds the model; a refusal names the parameters and stays in
 *    initialization mode, so they can be corrected;
 *  - the FMU's time: fmi2DoStep from another communication point is refused, states restore
 *    it, fmi2GetRealStatus(fmi2LastSuccessfulTime) reports it;
 *  - FMU states: the value table, phase, time and the model's state, in memory or serialized
 *    behind the checked header of state_blob.h (format STANDALONE_STATE_FORMAT, the payload the
 *    value table and the model state as doubles), restored all or nothing.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi2_log.h"
#include "fmi2_states.h"
#include "model.h"
#include "state_blob.h"

#define STANDALONE_STATE_FORMAT 3u

typedef struct {
    LogSink log;
    Phase phase;
    double time;
    double *values;       /* one per variable, by value reference */
    size_t n_values;
    const ModelVariable *variables;
    ModelInstance *model; /* built at the end of initialization */
    char guid[GUID_SIZE];
} Instance;

typedef struct {
    uint32_t magic;
    uint32_t phase;
    double time;
    const Instance *owner; /* only this instance may free it */
    double *values;        /* n_values, then model_state_size() */
} SavedState;

#define logf_(w, status, ...) log_status(&(w)->log, status, __VA_ARGS__)

static int allowed(Instance *w, int mask, const char *function) {
    if (w->phase & mask) return 1;
    logf_(w, fmi2Error, "%s is not allowed in state '%s'", function, phase_name(w->phase));
    return 0;
}

#define ENTER(F)                                                                           \
    Instance *w = (Instance *)c;                                                           \
    if (!w) return fmi2Error;                                                              \
    if (!allowed(w, MASK_fmi2##F, "fmi2" #F)) return fmi2Error

#define NEED(pointer, function)                                                            \
    if (!(pointer)) {                                                                      \
        logf_(w, fmi2Error, "%s: argument %s must not be NULL", function, #pointer);       \
        return fmi2Error;                                                                  \
    }

static void model_log(void *context, int status, const char *message) {
    logf_((Instance *)context, (fmi2Status)status, "%s", message);
}

/* A number as Python's repr writes it (the shortest text that reads back exactly), so the
 * messages read as the Python FMUs' do. */
static void number_text(double value, char *out, size_t size) {
    for (int digits = 1; digits <= 17; digits++) {
        snprintf(out, size, "%.*g", digits, value);
        if (strtod(out, NULL) == value) break;
    }
    if (isfinite(value) && !strpbrk(out, ".eEn")) strncat(out, ".0", size - strlen(out) - 1);
}

static int built(const Instance *w) {
    return !(w->phase & (ST_INSTANTIATED | ST_INITIALIZATION));
}

/* ---- values ------------------------------------------------------------------------------ */

/* Why `value` is outside the declaration of parameter `v`, into why; 0 if it is inside. */
static int out_of_range(const ModelVariable *v, double value, char *why, size_t size) {
    int inside = (!(v->bounds & MV_GE) || value >= v->low) &&
                 (!(v->bounds & MV_GT) || value > v->low) &&
                 (!(v->bounds & MV_LE) || value <= v->high) &&
                 (!(v->bounds & MV_LT) || value < v->high) &&
                 (v->n_items == 0 || (value >= 0 && value < v->n_items));
    if (inside) return 0;
    char got[40];
    if (v->type == MV_REAL) number_text(value, got, sizeof got);
    else snprintf(got, sizeof got, "%.0f", value);
    /* the base name, as the declaration's error names a per-mode element by its index */
    snprintf(why, size, "parameter '%s' must be %s (got %s)", v->name, v->allowed, got);
    return 1;
}

/* Every parameter of `values` within its declaration: 0, or -1 and why. */
static int check_all(const Instance *w, const double *values, char *why, size_t size) {
    for (size_t k = 0; k < w->n_values; k++)
        if (w->variables[k].causality == MV_PARAMETER &&
            out_of_range(&w->variables[k], values[k], why, size))
            return -1;
    return 0;
}

static const char *type_name(int type) {
    return type == MV_REAL ? "Real" : type == MV_INTEGER ? "Integer" : "Boolean";
}

static const char *causality_name(int causality) {
    return causality == MV_OUTPUT ? "output" : causality == MV_LOCAL ? "local" : "input";
}

/* One value of an fmi2SetXXX call, checked and converted: 0, or -1 and why. */
static int checked(const Instance *w, fmi2ValueReference vr, int type, double value,
                   double *out, char *why, size_t size) {
    if (vr >= w->n_values || w->variables[vr].type != type) {
        snprintf(why, size, "value reference %u is not a variable of type %s", vr,
                 type_name(type));
        return -1;
    }
    const ModelVariable *v = &w->variables[vr];
    if (type == MV_REAL && !isfinite(value)) {
        char got[40];
        number_text(value, got, sizeof got);
        snprintf(why, size, "%s '%s' must be a finite number (got %s); the value was not "
                 "applied", v->causality == MV_INPUT ? "input" : "parameter", v->name,
                 isnan(value) ? "nan" : value > 0 ? "inf" : "-inf");
        return -1;
    }
    if (v->causality != MV_PARAMETER && v->causality != MV_INPUT) {
        snprintf(why, size, "'%s' is an %s and cannot be set", v->name,
                 causality_name(v->causality));
        return -1;
    }
    if (v->causality == MV_PARAMETER && !v->tunable &&
        !(w->phase & (ST_INSTANTIATED | ST_INITIALIZATION))) {
        snprintf(why, size, "parameter '%s' is fixed after initialization; set it before "
                 "fmi2ExitInitializationMode (or fmi2Reset the instance)", v->name);
        return -1;
    }
    if (v->causality == MV_PARAMETER && out_of_range(v, value, why, size)) {
        strncat(why, "; the value was not applied", size - strlen(why) - 1);
        return -1;
    }
    *out = value;
    return 0;
}

/* One fmi2SetXXX call: every value checked, then all applied or none (the messages are the
 * Python FMUs' words). */
static fmi2Status set_values(Instance *w, const fmi2ValueReference vr[], size_t n, int type,
                             const double value[]) {
    char why[1024];
    double *trial = (double *)malloc(w->n_values * sizeof(double));
    if (!trial) return fmi2Error;
    memcpy(trial, w->values, w->n_values * sizeof(double));
    int tuned = 0;
    for (size_t k = 0; k < n; k++) {
        double converted;
        if (checked(w, vr[k], type, value[k], &converted, why, sizeof why) != 0) {
            logf_(w, fmi2Error, "%s%s", why, n == 1 ? "" : " (nor any other value of this call)");
            free(trial);
            return fmi2Error;
        }
        trial[vr[k]] = converted;
        tuned |= w->variables[vr[k]].causality == MV_PARAMETER;
    }
    /* A tunable change while stepping: the model applies it or refuses all of the call. */
    if (tuned && w->phase == ST_STEP_COMPLETE &&
        model_retune(w->model, trial, why, sizeof why) != 0) {
        model_retune(w->model, w->values, why + strlen(why), 0); /* (back to the old values) */
        logf_(w, fmi2Error, "%s; the value was not applied", why);
        free(trial);
        return fmi2Error;
    }
    memcpy(w->values, trial, w->n_values * sizeof(double));
    free(trial);
    return fmi2OK;
}

/* ---- FMI 2.0 API ------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

static void reset_values(Instance *w) {
    for (size_t k = 0; k < w->n_values; k++) w->values[k] = w->variables[k].start;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resource_location,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean logging_on) {
    (void)resource_location; /* (the model needs no resources: all of it is in this binary) */
    (void)visible;
    if (!functions || !functions->logger) return NULL; /* the standard requires a logger */
    if (!name || !name[0]) {
        log_host(functions, "", "fmi2Instantiate: instanceName must be a non-empty string");
        return NULL;
    }
    if (type != fmi2CoSimulation) {
        log_host(functions, name, "fmi2Instantiate: this FMU supports Co-Simulation only");
        return NULL;
    }
    if (!guid || strcmp(guid, model_guid()) != 0) {
        log_host(functions, name, "fmi2Instantiate: the GUID %s is not this FMU's (%s %s): "
                 "the model description and the binary come from different builds",
                 guid ? guid : "(NULL)", model_identifier(), model_guid());
        return NULL;
    }
    Instance *w = (Instance *)calloc(1, sizeof *w);
    if (!w) return NULL;
    if (log_open(&w->log, functions, name, logging_on) != 0) {
        free(w);
        return NULL;
    }
    w->variables = model_variables(&w->n_values);
    w->values = (double *)calloc(w->n_values, sizeof(double));
    if (!w->values) {
        log_close(&w->log);
        free(w);
        return NULL;
    }
    reset_values(w);
    strncpy(w->guid, model_guid(), GUID_SIZE - 1);
    w->phase = ST_INSTANTIATED;
    return w;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *w = (Instance *)c;
    if (!w) return;
    model_free(w->model);
    free(w->values);
    log_close(&w->log);
    free(w);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                               const fmi2String categories[]) {
    ENTER(SetDebugLogging);
    if (n > 0 && !categories) {
        logf_(w, fmi2Error, "fmi2SetDebugLogging: categories must not be NULL");
        return fmi2Error;
    }
    if (log_configure(&w->log, on, n, categories) != 0) {
        logf_(w, fmi2Error, "fmi2SetDebugLogging: out of memory; logging is off");
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolerance_defined,
                               fmi2Real tolerance, fmi2Real start_time,
                               fmi2Boolean stop_time_defined, fmi2Real stop_time) {
    (void)tolerance_defined; /* (the step's accuracy is max_phase_step's) */
    (void)tolerance;
    ENTER(SetupExperiment);
    if (!isfinite(start_time) || (stop_time_defined && !(stop_time >= start_time))) {
        logf_(w, fmi2Error, "fmi2SetupExperiment: need a finite startTime <= stopTime "
              "(got %g, %g)", start_time, stop_time);
        return fmi2Error;
    }
    w->time = start_time;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENTER(EnterInitializationMode);
    w->phase = ST_INITIALIZATION;
    return fmi2OK;
}

/* A model built from `values`, or NULL with why. */
static ModelInstance *built_model(const Instance *w, double *values, char *why, size_t size) {
    if (check_all(w, values, why, size) != 0) return NULL;
    ModelInstance *m = model_new();
    if (!m) {
        snprintf(why, size, "out of memory");
        return NULL;
    }
    if (model_build(m, values, why, size) != 0) {
        model_free(m);
        return NULL;
    }
    return m;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ENTER(ExitInitializationMode);
    char why[1024];
    ModelInstance *m = built_model(w, w->values, why, sizeof why);
    if (!m) { /* stays in initialization mode: the parameters can be corrected */
        logf_(w, fmi2Error, "invalid parameters: %s", why);
        return fmi2Error;
    }
    model_free(w->model);
    w->model = m;
    w->phase = ST_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ENTER(Terminate);
    w->phase = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ENTER(Reset);
    model_free(w->model);
    w->model = NULL;
    reset_values(w);
    w->phase = ST_INSTANTIATED;
    w->time = 0.0;
    return fmi2OK;
}

static fmi2Status get_values(Instance *w, const char *function, const fmi2ValueReference vr[],
                             size_t n, int type, double out[]) {
    for (size_t k = 0; k < n; k++) {
        if (vr[k] >= w->n_values || w->variables[vr[k]].type != type) {
            logf_(w, fmi2Error, "%s: value reference %u is not a variable of type %s",
                  function, vr[k], type_name(type));
            return fmi2Error;
        }
        out[k] = w->values[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       fmi2Real value[]) {
    ENTER(GetReal);
    if (n == 0) return fmi2OK;
    NEED(vr, "fmi2GetReal");
    NEED(value, "fmi2GetReal");
    return get_values(w, "fmi2GetReal", vr, n, MV_REAL, value);
}

#define GET_CONVERTED(Type, ctype, kind)                                                    \
    fmi2Status fmi2Get##Type(fmi2Component c, const fmi2ValueReference vr[], size_t n,      \
                             ctype value[]) {                                               \
        ENTER(Get##Type);                                                                  \
        if (n == 0) return fmi2OK;                                                          \
        NEED(vr, "fmi2Get" #Type);                                                          \
        NEED(value, "fmi2Get" #Type);                                                       \
        double *got = (double *)malloc(n * sizeof(double));                                 \
        if (!got) return fmi2Error;                                                         \
        fmi2Status s = get_values(w, "fmi2Get" #Type, vr, n, kind, got);                    \
        for (size_t k = 0; s == fmi2OK && k < n; k++) value[k] = (ctype)got[k];             \
        free(got);                                                                          \
        return s;                                                                           \
    }
GET_CONVERTED(Integer, fmi2Integer, MV_INTEGER)
GET_CONVERTED(Boolean, fmi2Boolean, MV_BOOLEAN)

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real value[]) {
    ENTER(SetReal);
    if (n == 0) return fmi2OK;
    NEED(vr, "fmi2SetReal");
    NEED(value, "fmi2SetReal");
    return set_values(w, vr, n, MV_REAL, value);
}

#define SET_CONVERTED(Type, ctype, kind, convert)                                           \
    fmi2Status fmi2Set##Type(fmi2Component c, const fmi2ValueReference vr[], size_t n,      \
                             const ctype value[]) {                                         \
        ENTER(Set##Type);                                                                  \
        if (n == 0) return fmi2OK;                                                          \
        NEED(vr, "fmi2Set" #Type);                                                          \
        NEED(value, "fmi2Set" #Type);                                                       \
        double *given = (double *)malloc(n * sizeof(double));                               \
        if (!given) return fmi2Error;                                                       \
        for (size_t k = 0; k < n; k++) given[k] = convert(value[k]);                        \
        fmi2Status s = set_values(w, vr, n, kind, given);                  \
        free(given);                                                                        \
        return s;                                                                           \
    }
#define AS_DOUBLE(v) ((double)(v))
#define AS_TRUTH(v) ((v) ? 1.0 : 0.0)
SET_CONVERTED(Integer, fmi2Integer, MV_INTEGER, AS_DOUBLE)
SET_CONVERTED(Boolean, fmi2Boolean, MV_BOOLEAN, AS_TRUTH)

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String value[]) {
    (void)vr; (void)value;
    ENTER(GetString);
    if (n == 0) return fmi2OK;
    logf_(w, fmi2Error, "fmi2GetString: this FMU has no String variables");
    return fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String value[]) {
    (void)vr; (void)value;
    ENTER(SetString);
    if (n == 0) return fmi2OK;
    logf_(w, fmi2Error, "fmi2SetString: this FMU has no String variables");
    return fmi2Error;
}

/* ---- FMU states --------------------------------------------------------------------------- */

static size_t saved_count(const Instance *w) { return w->n_values + model_state_size(); }

static SavedState *own_state(Instance *w, fmi2FMUstate state) {
    SavedState *saved = (SavedState *)state;
    return saved && saved->magic == STATE_MAGIC && saved->owner == w ? saved : NULL;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER(GetFMUstate);
    NEED(state, "fmi2GetFMUstate");
    SavedState *saved = (SavedState *)*state;
    if (saved && !own_state(w, saved)) {
        logf_(w, fmi2Error, "fmi2GetFMUstate: *FMUstate is not a state of this instance");
        return fmi2Error;
    }
    if (!saved) {
        saved = (SavedState *)calloc(1, sizeof *saved);
        if (!saved) return fmi2Error;
        saved->values = (double *)calloc(saved_count(w), sizeof(double));
        if (!saved->values) {
            free(saved);
            return fmi2Error;
        }
        saved->magic = STATE_MAGIC;
        saved->owner = w;
    }
    memcpy(saved->values, w->values, w->n_values * sizeof(double));
    if (built(w)) model_save(w->model, saved->values + w->n_values);
    else memset(saved->values + w->n_values, 0, model_state_size() * sizeof(double));
    saved->phase = (uint32_t)w->phase;
    saved->time = w->time;
    *state = saved;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    ENTER(SetFMUstate);
    SavedState *saved = own_state(w, state);
    if (!saved) {
        logf_(w, fmi2Error, "fmi2SetFMUstate: not a state of this instance (build %s); the "
              "instance is unchanged", w->guid);
        return fmi2Error;
    }
    ModelInstance *m = NULL;
    double *values = (double *)malloc(w->n_values * sizeof(double));
    if (!values) return fmi2Error;
    memcpy(values, saved->values, w->n_values * sizeof(double));
    if (!(saved->phase & (ST_INSTANTIATED | ST_INITIALIZATION))) { /* all or nothing */
        char why[1024];
        m = built_model(w, values, why, sizeof why);
        if (!m || model_load(m, values, saved->values + w->n_values, why, sizeof why) != 0) {
            logf_(w, fmi2Error, "the FMU state was not restored (%s); the instance is "
                  "unchanged", why);
            model_free(m);
            free(values);
            return fmi2Error;
        }
    }
    memcpy(w->values, values, w->n_values * sizeof(double));
    free(values);
    model_free(w->model);
    w->model = m;
    w->phase = (Phase)saved->phase;
    w->time = saved->time;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER(FreeFMUstate);
    if (!state || !*state) return fmi2OK;
    SavedState *saved = own_state(w, *state);
    if (!saved) {
        logf_(w, fmi2Error, "fmi2FreeFMUstate: not a state of this instance (it was made by "
              "another instance or FMU); nothing was freed");
        return fmi2Error;
    }
    saved->magic = 0;
    free(saved->values);
    free(saved);
    *state = NULL;
    return fmi2OK;
}

static size_t payload_size(const Instance *w) { return saved_count(w) * sizeof(double); }

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    ENTER(SerializedFMUstateSize);
    NEED(size, "fmi2SerializedFMUstateSize");
    if (!own_state(w, state)) {
        logf_(w, fmi2Error, "fmi2SerializedFMUstateSize: not a state of this instance");
        return fmi2Error;
    }
    *size = sizeof(StateHeader) + payload_size(w);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte data[],
                                 size_t size) {
    ENTER(SerializeFMUstate);
    SavedState *saved = own_state(w, state);
    if (!saved || !data) {
        logf_(w, fmi2Error, "fmi2SerializeFMUstate: invalid state or buffer");
        return fmi2Error;
    }
    if (size != sizeof(StateHeader) + payload_size(w)) {
        logf_(w, fmi2Error, "fmi2SerializeFMUstate: the buffer must have the size "
              "fmi2SerializedFMUstateSize gave (%zu bytes, got %zu)",
              sizeof(StateHeader) + payload_size(w), size);
        return fmi2Error;
    }
    StateHeader header;
    memset(&header, 0, sizeof header);
    header.magic = STATE_MAGIC;
    header.format = STANDALONE_STATE_FORMAT;
    header.phase = saved->phase;
    header.time = saved->time;
    memcpy(header.guid, w->guid, GUID_SIZE); /* (NUL-padded) */
    header.payload_size = payload_size(w);
    memcpy(data + sizeof header, saved->values, payload_size(w));
    header.checksum = state_checksum(&header, data + sizeof header);
    memcpy(data, &header, sizeof header);
    return fmi2OK;
}

/* Why the payload's values are not a state of this FMU, or NULL. */
static const char *payload_problem(const Instance *w, const double *values) {
    for (size_t k = 0; k < w->n_values; k++) {
        double v = values[k];
        int type = w->variables[k].type;
        if (!isfinite(v)) return "inconsistent (a value is not finite)";
        if (type == MV_INTEGER && v != floor(v)) return "inconsistent (an Integer is not one)";
        if (type == MV_BOOLEAN && v != 0.0 && v != 1.0)
            return "inconsistent (a Boolean is not one)";
    }
    for (size_t k = 0; k < model_state_size(); k++)
        if (!isfinite(values[w->n_values + k])) return "inconsistent (its model state is not "
                                                       "finite)";
    return NULL;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte data[], size_t size,
                                   fmi2FMUstate *state) {
    ENTER(DeSerializeFMUstate);
    NEED(state, "fmi2DeSerializeFMUstate");
    SavedState *given = (SavedState *)*state; /* replaced, as fmi2GetFMUstate replaces it */
    if (given && !own_state(w, given)) {
        logf_(w, fmi2Error, "fmi2DeSerializeFMUstate: *FMUstate is not a state of this "
              "instance (free it with its own instance, or pass NULL); nothing was restored");
        return fmi2Error;
    }
    StateHeader header;
    const char *problem = state_problem(data, size, STANDALONE_STATE_FORMAT, w->guid, &header);
    if (!problem && header.payload_size != payload_size(w))
        problem = "not a state of this FMU's variables (its length does not match)";
    double *values = NULL;
    if (!problem) {
        values = (double *)malloc(payload_size(w));
        if (!values) return fmi2Error;
        memcpy(values, data + sizeof header, payload_size(w));
        problem = payload_problem(w, values);
    }
    if (problem) {
        logf_(w, fmi2Error, "fmi2DeSerializeFMUstate: the bytes are %s; nothing was restored",
              problem);
        free(values);
        return fmi2Error;
    }
    SavedState *saved = given;
    if (saved) {
        free(saved->values);
    } else {
        saved = (SavedState *)calloc(1, sizeof *saved);
        if (!saved) {
            free(values);
            return fmi2Error;
        }
        saved->magic = STATE_MAGIC;
        saved->owner = w;
    }
    saved->values = values;
    saved->phase = header.phase;
    saved->time = header.time;
    *state = saved;
    return fmi2OK;
}

/* ---- what this FMU does not provide ----------------------------------------------------- */

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                        size_t nu, const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    ENTER(GetDirectionalDerivative);
    logf_(w, fmi2Error, "fmi2GetDirectionalDerivative is not supported "
          "(providesDirectionalDerivative=false)");
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    ENTER(SetRealInputDerivatives);
    logf_(w, fmi2Error, "fmi2SetRealInputDerivatives is not supported (canInterpolateInputs="
          "false): inputs are held constant over a step");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    ENTER(GetRealOutputDerivatives);
    logf_(w, fmi2Error, "fmi2GetRealOutputDerivatives is not supported "
          "(maxOutputDerivativeOrder=0)");
    return fmi2Error;
}

/* ---- stepping ------------------------------------------------------------------------------ */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)no_prior;
    ENTER(DoStep);
    if (!isfinite(t) || !isfinite(h) || !(h > 0)) {
        logf_(w, fmi2Error, "fmi2DoStep: need a finite currentCommunicationPoint and a "
              "communicationStepSize > 0 (got %g, %g)", t, h);
        return fmi2Error;
    }
    /* The state is at w->time: a step from elsewhere would integrate the wrong interval.
     * Rounding of t = k h is fine. */
    if (fabs(t - w->time) > 1e-9 * fmax(1.0, fabs(w->time))) {
        logf_(w, fmi2Error, "fmi2DoStep: currentCommunicationPoint %.17g differs from this "
              "FMU's time %.17g (restore a state with fmi2SetFMUstate to go back); nothing was "
              "done", t, w->time);
        return fmi2Error;
    }
    int status = model_step(w->model, w->values, t, h, w, model_log);
    if (status == MODEL_OK) {
        w->time = t + h;
        return fmi2OK;
    }
    w->phase = status == MODEL_DISCARD ? ST_STEP_FAILED : ST_ERROR;
    return status == MODEL_DISCARD ? fmi2Discard : fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    ENTER(CancelStep); /* refused in every state: fmi2DoStep never returns fmi2Pending */
    return fmi2Error;
}

/* fmi2Get*Status: as the Python-backed front answers them (fmu_front.c says why). */
static fmi2Status no_status(Instance *w, const char *function, fmi2StatusKind kind) {
    logf_(w, fmi2Discard, "%s: no status of kind %d (fmi2DoStep is synchronous; available: "
          "fmi2GetRealStatus(fmi2LastSuccessfulTime), fmi2GetBooleanStatus(fmi2Terminated))",
          function, (int)kind);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Status *value) {
    ENTER(GetStatus);
    NEED(value, "fmi2GetStatus");
    return no_status(w, "fmi2GetStatus", kind);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real *value) {
    ENTER(GetRealStatus);
    NEED(value, "fmi2GetRealStatus");
    if (kind != fmi2LastSuccessfulTime) return no_status(w, "fmi2GetRealStatus", kind);
    *value = w->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Integer *value) {
    ENTER(GetIntegerStatus);
    NEED(value, "fmi2GetIntegerStatus");
    return no_status(w, "fmi2GetIntegerStatus", kind);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Boolean *value) {
    ENTER(GetBooleanStatus);
    NEED(value, "fmi2GetBooleanStatus");
    if (kind != fmi2Terminated) return no_status(w, "fmi2GetBooleanStatus", kind);
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind kind, fmi2String *value) {
    ENTER(GetStringStatus);
    NEED(value, "fmi2GetStringStatus");
    return no_status(w, "fmi2GetStringStatus", kind);
}
