/*
 * The FMI 3.0 Co-Simulation face of the standalone FMUs, over the same model core (model.h)
 * and the same shared logic (standalone_core.c) as the FMI 2.0 face: one model, two faces, as
 * the Modelica Reference FMUs have.
 *
 * What this face supports of FMI 3.0: Co-Simulation without event mode, intermediate updates
 * or early return (the model description says hasEventMode="false"); Float64, Int32 (the mode
 * constants), Int64 (enumerations) and Boolean variables with the FMI 2.0 FMU's value
 * references, and the independent variable `time` after them; FMU states, serialized behind
 * the checked header of state_blob.h (format STANDALONE3_STATE_FORMAT). Every other function
 * of the API is present and returns fmi3Error with a message.
 *
 * The state machine (FMI 3.0, section 4.2 for Co-Simulation, without event and configuration
 * modes): Instantiated -> Initialization Mode -> Step Mode -> Terminated, fmi3Reset from any
 * state, and an error state entered only when the model failed inside fmi3DoStep. A call not
 * allowed in the current state returns fmi3Error with a logged message and changes nothing.
 * fmi3DoStep that returns fmi3Discard keeps the FMU at the start of the step, in Step Mode,
 * with lastSuccessfulTime there.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "standalone_core.h"

#define STANDALONE3_STATE_FORMAT 4u

typedef enum {
    S3_INSTANTIATED = 1 << 0,
    S3_INITIALIZATION = 1 << 1,
    S3_STEP_MODE = 1 << 2,
    S3_TERMINATED = 1 << 3,
    S3_ERROR = 1 << 4,
} Phase3;

#define S3_ANY (S3_INSTANTIATED | S3_INITIALIZATION | S3_STEP_MODE | S3_TERMINATED | S3_ERROR)
#define S3_GET (S3_INITIALIZATION | S3_STEP_MODE | S3_TERMINATED | S3_ERROR)
#define S3_SET (S3_INSTANTIATED | S3_INITIALIZATION | S3_STEP_MODE)

static const char *phase3_name(Phase3 p) {
    switch (p) {
    case S3_INSTANTIATED: return "Instantiated";
    case S3_INITIALIZATION: return "Initialization Mode";
    case S3_STEP_MODE: return "Step Mode";
    case S3_TERMINATED: return "Terminated";
    case S3_ERROR: return "error";
    }
    return "unknown";
}

typedef struct {
    Core core;
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message;
    Phase3 phase;
    /* The elements a get/set call names: kept between calls and grown when a call needs more,
     * so the per-step calls allocate nothing. */
    uint32_t *elements;
    size_t capacity;
} Instance;

#define logf_(w, status, ...) log_status(&(w)->core.log, status, __VA_ARGS__)

static void fmi3_log_writer(void *env, const char *instance, int status, const char *category,
                            const char *text) {
    (void)instance; /* (FMI 3.0 messages carry no instance name: the environment says it) */
    const Instance *w = (const Instance *)env;
    if (w->log_message) w->log_message(w->environment, (fmi3Status)status, category, text);
}

static int allowed(Instance *w, int mask, const char *function) {
    if (w->phase & mask) return 1;
    logf_(w, fmi3Error, "%s is not allowed in state '%s'", function, phase3_name(w->phase));
    return 0;
}

#define ENTER(F, mask)                                                                      \
    Instance *w = (Instance *)instance;                                                     \
    if (!w) return fmi3Error;                                                               \
    if (!allowed(w, mask, "fmi3" #F)) return fmi3Error

#define NEED(pointer, function)                                                             \
    if (!(pointer)) {                                                                       \
        logf_(w, fmi3Error, "%s: argument %s must not be NULL", function, #pointer);        \
        return fmi3Error;                                                                   \
    }

static int built(Phase3 phase) { return !(phase & (S3_INSTANTIATED | S3_INITIALIZATION)); }

/* The value reference of the independent variable `time`: after the model's variables. */
static fmi3ValueReference time_reference(const Instance *w) {
    return (fmi3ValueReference)w->core.n_values;
}

/* ---- life cycle ------------------------------------------------------------------------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String name, fmi3String token, fmi3String resource_path, fmi3Boolean visible,
    fmi3Boolean logging_on, fmi3Boolean event_mode_used, fmi3Boolean early_return_allowed,
    const fmi3ValueReference required_intermediate[], size_t n_required,
    fmi3InstanceEnvironment environment, fmi3LogMessageCallback log_message,
    fmi3IntermediateUpdateCallback intermediate_update) {
    (void)resource_path; /* (the model needs no resources: all of it is in this binary) */
    (void)visible; (void)early_return_allowed; (void)required_intermediate;
    (void)intermediate_update; /* (no intermediate variables are declared) */
    const char *problem = NULL;
    if (!name || !name[0]) problem = "instanceName must be a non-empty string";
    else if (!token || strcmp(token, model_guid()) != 0)
        problem = "the instantiationToken is not this FMU's: the model description and the "
                  "binary come from different builds";
    else if (event_mode_used)
        problem = "this FMU has no event mode (hasEventMode=\"false\"): eventModeUsed must be "
                  "false";
    else if (n_required > 0) problem = "this FMU has no intermediate variables";
    if (problem) {
        if (log_message) log_message(environment, fmi3Error, "logStatusError", problem);
        return NULL;
    }
    Instance *w = (Instance *)calloc(1, sizeof *w);
    if (!w) return NULL;
    w->environment = environment;
    w->log_message = log_message;
    if (core_open(&w->core, 3, fmi3_log_writer, w, name, logging_on) != 0) {
        free(w);
        return NULL;
    }
    w->phase = S3_INSTANTIATED;
    return w;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token,
                                          fmi3String resource_path, fmi3Boolean visible,
                                          fmi3Boolean logging_on,
                                          fmi3InstanceEnvironment environment,
                                          fmi3LogMessageCallback log_message) {
    (void)name; (void)token; (void)resource_path; (void)visible; (void)logging_on;
    if (log_message)
        log_message(environment, fmi3Error, "logStatusError",
                    "this FMU supports Co-Simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String name, fmi3String token, fmi3String resource_path, fmi3Boolean visible,
    fmi3Boolean logging_on, fmi3InstanceEnvironment environment,
    fmi3LogMessageCallback log_message, fmi3ClockUpdateCallback clock_update,
    fmi3LockPreemptionCallback lock, fmi3UnlockPreemptionCallback unlock) {
    (void)name; (void)token; (void)resource_path; (void)visible; (void)logging_on;
    (void)clock_update; (void)lock; (void)unlock;
    if (log_message)
        log_message(environment, fmi3Error, "logStatusError",
                    "this FMU supports Co-Simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    Instance *w = (Instance *)instance;
    if (!w) return;
    core_close(&w->core);
    free(w->elements);
    free(w);
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean on, size_t n,
                               const fmi3String categories[]) {
    ENTER(SetDebugLogging, S3_ANY);
    if (n > 0 && !categories) {
        logf_(w, fmi3Error, "fmi3SetDebugLogging: categories must not be NULL");
        return fmi3Error;
    }
    if (log_configure(&w->core.log, on, n, categories) != 0) {
        logf_(w, fmi3Error, "fmi3SetDebugLogging: out of memory; logging is off");
        return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean tolerance_defined,
                                       fmi3Float64 tolerance, fmi3Float64 start_time,
                                       fmi3Boolean stop_time_defined, fmi3Float64 stop_time) {
    (void)tolerance_defined; /* (the step's accuracy is the model's own parameter) */
    (void)tolerance;
    ENTER(EnterInitializationMode, S3_INSTANTIATED);
    if (!isfinite(start_time) || (stop_time_defined && !(stop_time >= start_time))) {
        logf_(w, fmi3Error, "fmi3EnterInitializationMode: need a finite startTime <= stopTime "
              "(got %g, %g)", start_time, stop_time);
        return fmi3Error;
    }
    w->core.time = start_time;
    w->phase = S3_INITIALIZATION;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ENTER(ExitInitializationMode, S3_INITIALIZATION);
    if (core_build(&w->core) != LOG_OK) return fmi3Error; /* stays: fix the parameters */
    w->phase = S3_STEP_MODE;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ENTER(Terminate, S3_STEP_MODE);
    w->phase = S3_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    ENTER(Reset, S3_ANY);
    core_reset(&w->core);
    w->phase = S3_INSTANTIATED;
    return fmi3OK;
}

/* ---- values ------------------------------------------------------------------------------ */

/* Room for n elements in the instance's buffer: 0, or -1 (logged) out of memory. */
static int reserve(Instance *w, size_t n, const char *function) {
    if (n <= w->capacity) return 0;
    uint32_t *elements = (uint32_t *)realloc(w->elements, n * sizeof *elements);
    if (!elements) {
        logf_(w, fmi3Error, "%s: out of memory", function);
        return -1;
    }
    w->elements = elements;
    w->capacity = n;
    return 0;
}

/* The table's elements the references name, in order, in the instance's buffer (valid until
 * the next call): an array's reference (its first element's, model_elements) stands for all
 * its elements, `time`'s for itself. NULL, logged, when a reference names no variable or
 * n_values is not the number of values the references hold. */
static uint32_t *elements_of(Instance *w, const fmi3ValueReference vr[], size_t n,
                             size_t n_values, const char *function) {
    size_t total = 0;
    for (size_t k = 0; k < n; k++) {
        const int *elements;
        int count = vr[k] == time_reference(w) ? 1 : model_elements(vr[k], &elements);
        if (count == 0) {
            logf_(w, fmi3Error, "%s: value reference %u is not a variable of this FMU",
                  function, (unsigned)vr[k]);
            return NULL;
        }
        total += (size_t)count;
    }
    if (total != n_values) {
        logf_(w, fmi3Error, "%s: %zu values for %zu value references, which hold %zu (an "
              "array's reference holds all its elements)", function, n_values, n, total);
        return NULL;
    }
    if (reserve(w, total ? total : 1, function) != 0) return NULL;
    uint32_t *out = w->elements;
    size_t next = 0;
    for (size_t k = 0; k < n; k++) {
        const int *elements;
        if (vr[k] == time_reference(w)) {
            out[next++] = vr[k];
            continue;
        }
        int count = model_elements(vr[k], &elements);
        for (int e = 0; e < count; e++) out[next++] = (uint32_t)elements[e];
    }
    return out;
}

/* Whether every element is an Integer of the kind FMI 3.0 reads it as: Int64 for an
 * enumeration, Int32 for the others (a message and 0 if not). */
static int integer_kind(Instance *w, const uint32_t element[], size_t n, int enumeration,
                        const char *function) {
    for (size_t k = 0; k < n; k++) {
        const ModelVariable *v = element[k] < w->core.n_values
                                     ? &w->core.variables[element[k]] : NULL;
        if (!v || v->type != MV_INTEGER || (v->n_items > 0) != enumeration) {
            logf_(w, fmi3Error, "%s: %s is not a variable of type %s", function,
                  v ? v->name : "time", enumeration ? "Enumeration (Int64)" : "Int32");
            return 0;
        }
    }
    return 1;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                          fmi3Float64 values[], size_t n_values) {
    ENTER(GetFloat64, S3_GET);
    if (n == 0) return fmi3OK;
    NEED(vr, "fmi3GetFloat64");
    NEED(values, "fmi3GetFloat64");
    uint32_t *element = elements_of(w, vr, n, n_values, "fmi3GetFloat64");
    if (!element) return fmi3Error;
    int s = LOG_OK;
    for (size_t k = 0; s == LOG_OK && k < n_values; k++) {
        if (element[k] == time_reference(w)) values[k] = w->core.time;
        else s = core_get(&w->core, &element[k], 1, MV_REAL, &values[k]);
    }
    return (fmi3Status)s;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                          const fmi3Float64 values[], size_t n_values) {
    ENTER(SetFloat64, S3_SET);
    if (n == 0) return fmi3OK;
    NEED(vr, "fmi3SetFloat64");
    NEED(values, "fmi3SetFloat64");
    for (size_t k = 0; k < n; k++)
        if (vr[k] == time_reference(w)) {
            logf_(w, fmi3Error, "'time' is the independent variable and cannot be set");
            return fmi3Error;
        }
    uint32_t *element = elements_of(w, vr, n, n_values, "fmi3SetFloat64");
    if (!element) return fmi3Error;
    int s = core_set(&w->core, element, n_values, MV_REAL, values, built(w->phase),
                     w->phase == S3_STEP_MODE);
    return (fmi3Status)s;
}

/* Int32, Int64 (enumerations) and Boolean values through the table's doubles. */
#define CONVERTED(Type, ctype, kind, check, convert)                                        \
    fmi3Status fmi3Get##Type(fmi3Instance instance, const fmi3ValueReference vr[],          \
                             size_t n, ctype values[], size_t n_values) {                   \
        ENTER(Get##Type, S3_GET);                                                           \
        if (n == 0) return fmi3OK;                                                          \
        NEED(vr, "fmi3Get" #Type);                                                          \
        NEED(values, "fmi3Get" #Type);                                                      \
        uint32_t *element = elements_of(w, vr, n, n_values, "fmi3Get" #Type);               \
        if (!element) return fmi3Error;                                                     \
        double *got = core_doubles(&w->core, n_values);                                     \
        int s = !got || !check(w, element, n_values, "fmi3Get" #Type)                       \
                    ? LOG_ERROR : core_get(&w->core, element, n_values, kind, got);         \
        for (size_t k = 0; s == LOG_OK && k < n_values; k++) values[k] = (ctype)got[k];     \
        return (fmi3Status)s;                                                               \
    }                                                                                       \
    fmi3Status fmi3Set##Type(fmi3Instance instance, const fmi3ValueReference vr[],          \
                             size_t n, const ctype values[], size_t n_values) {             \
        ENTER(Set##Type, S3_SET);                                                           \
        if (n == 0) return fmi3OK;                                                          \
        NEED(vr, "fmi3Set" #Type);                                                          \
        NEED(values, "fmi3Set" #Type);                                                      \
        uint32_t *element = elements_of(w, vr, n, n_values, "fmi3Set" #Type);               \
        if (!element) return fmi3Error;                                                     \
        double *given = core_doubles(&w->core, n_values);                                   \
        int s = LOG_ERROR;                                                                  \
        if (given && check(w, element, n_values, "fmi3Set" #Type)) {                        \
            for (size_t k = 0; k < n_values; k++) given[k] = convert(values[k]);            \
            s = core_set(&w->core, element, n_values, kind, given, built(w->phase),         \
                         w->phase == S3_STEP_MODE);                                         \
        }                                                                                   \
        return (fmi3Status)s;                                                               \
    }
#define AS_DOUBLE(v) ((double)(v))
#define AS_TRUTH(v) ((v) ? 1.0 : 0.0)
#define INT32_KIND(w, e, n, f) integer_kind(w, e, n, 0, f)
#define INT64_KIND(w, e, n, f) integer_kind(w, e, n, 1, f)
#define ANY_KIND(w, e, n, f) ((void)(w), (void)(e), (void)(n), (void)(f), 1)
CONVERTED(Int32, fmi3Int32, MV_INTEGER, INT32_KIND, AS_DOUBLE)
CONVERTED(Int64, fmi3Int64, MV_INTEGER, INT64_KIND, AS_DOUBLE)
CONVERTED(Boolean, fmi3Boolean, MV_BOOLEAN, ANY_KIND, AS_TRUTH)

/* The types this FMU has no variable of. */
#define NO_VARIABLES(Type, ctype)                                                           \
    fmi3Status fmi3Get##Type(fmi3Instance instance, const fmi3ValueReference vr[],          \
                             size_t n, ctype values[], size_t n_values) {                   \
        (void)vr; (void)values; (void)n_values;                                             \
        ENTER(Get##Type, S3_GET);                                                           \
        if (n == 0) return fmi3OK;                                                          \
        logf_(w, fmi3Error, "this FMU has no " #Type " variables");                         \
        return fmi3Error;                                                                   \
    }                                                                                       \
    fmi3Status fmi3Set##Type(fmi3Instance instance, const fmi3ValueReference vr[],          \
                             size_t n, const ctype values[], size_t n_values) {             \
        (void)vr; (void)values; (void)n_values;                                             \
        ENTER(Set##Type, S3_SET);                                                           \
        if (n == 0) return fmi3OK;                                                          \
        logf_(w, fmi3Error, "this FMU has no " #Type " variables");                         \
        return fmi3Error;                                                                   \
    }
NO_VARIABLES(Float32, fmi3Float32)
NO_VARIABLES(Int8, fmi3Int8)
NO_VARIABLES(UInt8, fmi3UInt8)
NO_VARIABLES(Int16, fmi3Int16)
NO_VARIABLES(UInt16, fmi3UInt16)
NO_VARIABLES(UInt32, fmi3UInt32)
NO_VARIABLES(UInt64, fmi3UInt64)
NO_VARIABLES(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                         size_t sizes[], fmi3Binary values[], size_t n_values) {
    (void)vr; (void)sizes; (void)values; (void)n_values;
    ENTER(GetBinary, S3_GET);
    if (n == 0) return fmi3OK;
    logf_(w, fmi3Error, "this FMU has no Binary variables");
    return fmi3Error;
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                         const size_t sizes[], const fmi3Binary values[], size_t n_values) {
    (void)vr; (void)sizes; (void)values; (void)n_values;
    ENTER(SetBinary, S3_SET);
    if (n == 0) return fmi3OK;
    logf_(w, fmi3Error, "this FMU has no Binary variables");
    return fmi3Error;
}

/* ---- FMU states --------------------------------------------------------------------------- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *state) {
    ENTER(GetFMUState, S3_ANY);
    NEED(state, "fmi3GetFMUState");
    Snapshot *given = (Snapshot *)*state;
    if (given && !core_own(&w->core, given)) {
        logf_(w, fmi3Error, "fmi3GetFMUState: *FMUState is not a state of this instance");
        return fmi3Error;
    }
    Snapshot *saved = core_save(&w->core, given, (uint32_t)w->phase, built(w->phase));
    if (!saved) return fmi3Error;
    *state = saved;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState state) {
    ENTER(SetFMUState, S3_ANY);
    Snapshot *saved = core_own(&w->core, state);
    if (!saved) {
        logf_(w, fmi3Error, "fmi3SetFMUState: not a state of this instance (build %s); the "
              "instance is unchanged", w->core.guid);
        return fmi3Error;
    }
    if (core_restore(&w->core, saved, built((Phase3)saved->phase)) != LOG_OK) return fmi3Error;
    w->phase = (Phase3)saved->phase;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *state) {
    ENTER(FreeFMUState, S3_ANY);
    if (!state || !*state) return fmi3OK;
    Snapshot *saved = core_own(&w->core, *state);
    if (!saved) {
        core_refuse_free(&w->core, state);
        return fmi3Error;
    }
    core_free_snapshot(&w->core, saved);
    *state = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState state,
                                      size_t *size) {
    ENTER(SerializedFMUStateSize, S3_ANY);
    NEED(size, "fmi3SerializedFMUStateSize");
    if (!core_own(&w->core, state)) {
        logf_(w, fmi3Error, "fmi3SerializedFMUStateSize: not a state of this instance");
        return fmi3Error;
    }
    *size = core_serialized_size(&w->core);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState state, fmi3Byte data[],
                                 size_t size) {
    ENTER(SerializeFMUState, S3_ANY);
    Snapshot *saved = core_own(&w->core, state);
    if (!saved || !data) {
        logf_(w, fmi3Error, "fmi3SerializeFMUState: invalid state or buffer");
        return fmi3Error;
    }
    if (size != core_serialized_size(&w->core)) {
        logf_(w, fmi3Error, "fmi3SerializeFMUState: the buffer must have the size "
              "fmi3SerializedFMUStateSize gave (%zu bytes, got %zu)",
              core_serialized_size(&w->core), size);
        return fmi3Error;
    }
    core_serialize(&w->core, saved, STANDALONE3_STATE_FORMAT, data);
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte data[], size_t size,
                                   fmi3FMUState *state) {
    ENTER(DeserializeFMUState, S3_ANY);
    NEED(state, "fmi3DeserializeFMUState");
    const char *problem = NULL;
    /* (FMI 3.0: *FMUState is only an output, which a host need not have initialized: a new
     * state, never a read of what it points to) */
    Snapshot *saved = core_deserialize(&w->core, data, size, STANDALONE3_STATE_FORMAT, S3_ANY,
                                       NULL, &problem);
    if (!saved) {
        if (problem)
            logf_(w, fmi3Error, "fmi3DeserializeFMUState: the bytes are %s; nothing was "
                  "restored", problem);
        return fmi3Error;
    }
    *state = saved;
    return fmi3OK;
}

/* ---- stepping ------------------------------------------------------------------------------ */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 t, fmi3Float64 h,
                      fmi3Boolean no_prior, fmi3Boolean *event_handling_needed,
                      fmi3Boolean *terminate_simulation, fmi3Boolean *early_return,
                      fmi3Float64 *last_successful_time) {
    (void)no_prior;
    ENTER(DoStep, S3_STEP_MODE);
    NEED(event_handling_needed, "fmi3DoStep");
    NEED(terminate_simulation, "fmi3DoStep");
    NEED(early_return, "fmi3DoStep");
    NEED(last_successful_time, "fmi3DoStep");
    int failed = 0;
    int s = core_step(&w->core, "fmi3DoStep", t, h, &failed);
    if (failed) w->phase = S3_ERROR; /* (a refused call leaves the state as it was) */
    *event_handling_needed = fmi3False;
    *terminate_simulation = fmi3False;
    *early_return = fmi3False;
    *last_successful_time = w->core.time;
    return (fmi3Status)s;
}

/* ---- what this FMU does not provide ----------------------------------------------------- */

static fmi3Status unsupported(fmi3Instance instance, const char *function, const char *why) {
    Instance *w = (Instance *)instance;
    if (!w) return fmi3Error;
    logf_(w, fmi3Error, "%s is not supported: %s", function, why);
    return fmi3Error;
}

#define NO_MODE "this FMU has no event, configuration or continuous-time mode (Co-Simulation " \
                "only, hasEventMode=\"false\")"
#define NO_CLOCKS "this FMU has no clocks"

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterEventMode", NO_MODE);
}
fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterStepMode", NO_MODE);
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterConfigurationMode", "this FMU has no structural "
                       "parameters (the mode set and the patches are fixed when it is built)");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3ExitConfigurationMode", "this FMU has no structural "
                       "parameters");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return unsupported(instance, "fmi3EvaluateDiscreteStates", NO_MODE);
}
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *need_update,
                                    fmi3Boolean *terminate, fmi3Boolean *nominals_changed,
                                    fmi3Boolean *values_changed, fmi3Boolean *next_defined,
                                    fmi3Float64 *next_time) {
    (void)need_update; (void)terminate; (void)nominals_changed; (void)values_changed;
    (void)next_defined; (void)next_time;
    return unsupported(instance, "fmi3UpdateDiscreteStates", NO_MODE);
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    return unsupported(instance, "fmi3EnterContinuousTimeMode", NO_MODE);
}
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean no_prior,
                                       fmi3Boolean *enter_event_mode, fmi3Boolean *terminate) {
    (void)no_prior; (void)enter_event_mode; (void)terminate;
    return unsupported(instance, "fmi3CompletedIntegratorStep", NO_MODE);
}
fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    return unsupported(instance, "fmi3SetTime", NO_MODE);
}
fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 states[],
                                   size_t n) {
    (void)states; (void)n;
    return unsupported(instance, "fmi3SetContinuousStates", NO_MODE);
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t n) {
    (void)derivatives; (void)n;
    return unsupported(instance, "fmi3GetContinuousStateDerivatives", NO_MODE);
}
fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 indicators[], size_t n) {
    (void)indicators; (void)n;
    return unsupported(instance, "fmi3GetEventIndicators", NO_MODE);
}
fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 states[], size_t n) {
    (void)states; (void)n;
    return unsupported(instance, "fmi3GetContinuousStates", NO_MODE);
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t n) {
    (void)nominals; (void)n;
    return unsupported(instance, "fmi3GetNominalsOfContinuousStates", NO_MODE);
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n) {
    (void)n;
    return unsupported(instance, "fmi3GetNumberOfEventIndicators", NO_MODE);
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n) {
    (void)n;
    return unsupported(instance, "fmi3GetNumberOfContinuousStates", NO_MODE);
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[],
                                    size_t n, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t n_values) {
    (void)vr; (void)n; (void)orders; (void)values; (void)n_values;
    return unsupported(instance, "fmi3GetOutputDerivatives", "maxOutputDerivativeOrder is 0");
}
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance,
                                        const fmi3ValueReference unknowns[], size_t n_unknowns,
                                        const fmi3ValueReference knowns[], size_t n_knowns,
                                        const fmi3Float64 seed[], size_t n_seed,
                                        fmi3Float64 sensitivity[], size_t n_sensitivity) {
    (void)unknowns; (void)n_unknowns; (void)knowns; (void)n_knowns; (void)seed; (void)n_seed;
    (void)sensitivity; (void)n_sensitivity;
    return unsupported(instance, "fmi3GetDirectionalDerivative",
                       "providesDirectionalDerivatives is false");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t n_unknowns, const fmi3ValueReference knowns[],
                                    size_t n_knowns, const fmi3Float64 seed[], size_t n_seed,
                                    fmi3Float64 sensitivity[], size_t n_sensitivity) {
    (void)unknowns; (void)n_unknowns; (void)knowns; (void)n_knowns; (void)seed; (void)n_seed;
    (void)sensitivity; (void)n_sensitivity;
    return unsupported(instance, "fmi3GetAdjointDerivative",
                       "providesAdjointDerivatives is false");
}
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference vr,
                                               size_t *n) {
    (void)vr; (void)n;
    return unsupported(instance, "fmi3GetNumberOfVariableDependencies",
                       "the dependencies are those of the model description");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t element_of_dependent[],
                                       fmi3ValueReference independents[],
                                       size_t element_of_independents[],
                                       fmi3DependencyKind kinds[], size_t n) {
    (void)dependent; (void)element_of_dependent; (void)independents;
    (void)element_of_independents; (void)kinds; (void)n;
    return unsupported(instance, "fmi3GetVariableDependencies",
                       "the dependencies are those of the model description");
}
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                        fmi3Clock values[]) {
    (void)vr; (void)n; (void)values;
    return unsupported(instance, "fmi3GetClock", NO_CLOCKS);
}
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                        const fmi3Clock values[]) {
    (void)vr; (void)n; (void)values;
    return unsupported(instance, "fmi3SetClock", NO_CLOCKS);
}
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t n, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)vr; (void)n; (void)intervals; (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalDecimal", NO_CLOCKS);
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t n, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)vr; (void)n; (void)counters; (void)resolutions; (void)qualifiers;
    return unsupported(instance, "fmi3GetIntervalFraction", NO_CLOCKS);
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                               fmi3Float64 shifts[]) {
    (void)vr; (void)n; (void)shifts;
    return unsupported(instance, "fmi3GetShiftDecimal", NO_CLOCKS);
}
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr; (void)n; (void)counters; (void)resolutions;
    return unsupported(instance, "fmi3GetShiftFraction", NO_CLOCKS);
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t n, const fmi3Float64 intervals[]) {
    (void)vr; (void)n; (void)intervals;
    return unsupported(instance, "fmi3SetIntervalDecimal", NO_CLOCKS);
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t n, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)vr; (void)n; (void)counters; (void)resolutions;
    return unsupported(instance, "fmi3SetIntervalFraction", NO_CLOCKS);
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                               const fmi3Float64 shifts[]) {
    (void)vr; (void)n; (void)shifts;
    return unsupported(instance, "fmi3SetShiftDecimal", NO_CLOCKS);
}
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr; (void)n; (void)counters; (void)resolutions;
    return unsupported(instance, "fmi3SetShiftFraction", NO_CLOCKS);
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clock,
                                      fmi3Float64 activation_time) {
    (void)clock; (void)activation_time;
    return unsupported(instance, "fmi3ActivateModelPartition", "this FMU has no scheduled "
                       "execution");
}
