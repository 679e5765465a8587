/*
 * The FMI 2.0 Co-Simulation face of the standalone FMUs: the whole FMU in C, over one model
 * (model.h), with no run-time dependency beyond the C library and libm.
 *
 * It behaves as the Python-backed front (fmu_front.c) and the Python slave do together: the
 * FMI 2.0 state machine of fmi2_states.h (a call not allowed in the current state returns
 * fmi2Error with a logged message and changes nothing), fmi2Instantiate refuses another
 * build's GUID, and everything else a face does alike (checked sets, the build, the step and
 * the FMU's time, FMU states) is standalone_core.c's. Serialized states have the format
 * STANDALONE_STATE_FORMAT: state_blob.h's header, then the value table and the model's state.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi2_log.h"
#include "fmi2_states.h"
#include "standalone_core.h"

#define STANDALONE_STATE_FORMAT 3u

typedef struct {
    Core core;
    fmi2CallbackFunctions host;
    Phase phase;
} Instance;

#define logf_(w, status, ...) log_status(&(w)->core.log, status, __VA_ARGS__)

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

/* The model is built (initialization has ended) in these states. */
static int built(Phase phase) { return !(phase & (ST_INSTANTIATED | ST_INITIALIZATION)); }

/* ---- FMI 2.0 API ------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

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
    w->host = *functions;
    if (core_open(&w->core, 2, fmi2_log_writer, &w->host, name, logging_on) != 0) {
        free(w);
        return NULL;
    }
    w->phase = ST_INSTANTIATED;
    return w;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *w = (Instance *)c;
    if (!w) return;
    core_close(&w->core);
    free(w);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolerance_defined,
                               fmi2Real tolerance, fmi2Real start_time,
                               fmi2Boolean stop_time_defined, fmi2Real stop_time) {
    (void)tolerance_defined; /* (the step's accuracy is the model's own parameter) */
    (void)tolerance;
    ENTER(SetupExperiment);
    if (!isfinite(start_time) || (stop_time_defined && !(stop_time >= start_time))) {
        logf_(w, fmi2Error, "fmi2SetupExperiment: need a finite startTime <= stopTime "
              "(got %g, %g)", start_time, stop_time);
        return fmi2Error;
    }
    w->core.time = start_time;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENTER(EnterInitializationMode);
    w->phase = ST_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ENTER(ExitInitializationMode);
    if (core_build(&w->core) != LOG_OK) return fmi2Error; /* stays: fix the parameters */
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
    core_reset(&w->core);
    w->phase = ST_INSTANTIATED;
    return fmi2OK;
}

/* ---- values ------------------------------------------------------------------------------ */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       fmi2Real value[]) {
    ENTER(GetReal);
    if (n == 0) return fmi2OK;
    NEED(vr, "fmi2GetReal");
    NEED(value, "fmi2GetReal");
    return (fmi2Status)core_get(&w->core, vr, n, MV_REAL, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real value[]) {
    ENTER(SetReal);
    if (n == 0) return fmi2OK;
    NEED(vr, "fmi2SetReal");
    NEED(value, "fmi2SetReal");
    return (fmi2Status)core_set(&w->core, vr, n, MV_REAL, value, built(w->phase),
                                w->phase == ST_STEP_COMPLETE);
}

/* Integer and Boolean values through the table's doubles. */
#define CONVERTED(Type, ctype, kind, convert)                                               \
    fmi2Status fmi2Get##Type(fmi2Component c, const fmi2ValueReference vr[], size_t n,      \
                             ctype value[]) {                                               \
        ENTER(Get##Type);                                                                  \
        if (n == 0) return fmi2OK;                                                          \
        NEED(vr, "fmi2Get" #Type);                                                          \
        NEED(value, "fmi2Get" #Type);                                                       \
        double *got = core_doubles(&w->core, n);                                            \
        if (!got) return fmi2Error;                                                         \
        int s = core_get(&w->core, vr, n, kind, got);                                       \
        for (size_t k = 0; s == LOG_OK && k < n; k++) value[k] = (ctype)got[k];             \
        return (fmi2Status)s;                                                               \
    }                                                                                       \
    fmi2Status fmi2Set##Type(fmi2Component c, const fmi2ValueReference vr[], size_t n,      \
                             const ctype value[]) {                                         \
        ENTER(Set##Type);                                                                  \
        if (n == 0) return fmi2OK;                                                          \
        NEED(vr, "fmi2Set" #Type);                                                          \
        NEED(value, "fmi2Set" #Type);                                                       \
        double *given = core_doubles(&w->core, n);                                          \
        if (!given) return fmi2Error;                                                       \
        for (size_t k = 0; k < n; k++) given[k] = convert(value[k]);                        \
        int s = core_set(&w->core, vr, n, kind, given, built(w->phase),                     \
                         w->phase == ST_STEP_COMPLETE);                                     \
        return (fmi2Status)s;                                                               \
    }
#define AS_DOUBLE(v) ((double)(v))
#define AS_TRUTH(v) ((v) ? 1.0 : 0.0)
CONVERTED(Integer, fmi2Integer, MV_INTEGER, AS_DOUBLE)
CONVERTED(Boolean, fmi2Boolean, MV_BOOLEAN, AS_TRUTH)

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String value[]) {
    (void)vr; (void)value;
    ENTER(GetString);
    if (n == 0) return fmi2OK;
    logf_(w, fmi2Error, "this FMU has no String variables");
    return fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String value[]) {
    (void)vr; (void)value;
    ENTER(SetString);
    if (n == 0) return fmi2OK;
    logf_(w, fmi2Error, "this FMU has no String variables");
    return fmi2Error;
}

/* ---- FMU states --------------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER(GetFMUstate);
    NEED(state, "fmi2GetFMUstate");
    Snapshot *given = (Snapshot *)*state;
    if (given && !core_own(&w->core, given)) {
        logf_(w, fmi2Error, "fmi2GetFMUstate: *FMUstate is not a state of this instance");
        return fmi2Error;
    }
    Snapshot *saved = core_save(&w->core, given, (uint32_t)w->phase, built(w->phase));
    if (!saved) return fmi2Error;
    *state = saved;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    ENTER(SetFMUstate);
    Snapshot *saved = core_own(&w->core, state);
    if (!saved) {
        logf_(w, fmi2Error, "fmi2SetFMUstate: not a state of this instance (build %s); the "
              "instance is unchanged", w->core.guid);
        return fmi2Error;
    }
    if (core_restore(&w->core, saved, built((Phase)saved->phase)) != LOG_OK) return fmi2Error;
    w->phase = (Phase)saved->phase;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER(FreeFMUstate);
    if (!state || !*state) return fmi2OK;
    Snapshot *saved = core_own(&w->core, *state);
    if (!saved) {
        core_refuse_free(&w->core, state);
        return fmi2Error;
    }
    core_free_snapshot(&w->core, saved);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    ENTER(SerializedFMUstateSize);
    NEED(size, "fmi2SerializedFMUstateSize");
    if (!core_own(&w->core, state)) {
        logf_(w, fmi2Error, "fmi2SerializedFMUstateSize: not a state of this instance");
        return fmi2Error;
    }
    *size = core_serialized_size(&w->core);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte data[],
                                 size_t size) {
    ENTER(SerializeFMUstate);
    Snapshot *saved = core_own(&w->core, state);
    if (!saved || !data) {
        logf_(w, fmi2Error, "fmi2SerializeFMUstate: invalid state or buffer");
        return fmi2Error;
    }
    if (size != core_serialized_size(&w->core)) {
        logf_(w, fmi2Error, "fmi2SerializeFMUstate: the buffer must have the size "
              "fmi2SerializedFMUstateSize gave (%zu bytes, got %zu)",
              core_serialized_size(&w->core), size);
        return fmi2Error;
    }
    core_serialize(&w->core, saved, STANDALONE_STATE_FORMAT, (unsigned char *)data);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte data[], size_t size,
                                   fmi2FMUstate *state) {
    ENTER(DeSerializeFMUstate);
    NEED(state, "fmi2DeSerializeFMUstate");
    Snapshot *given = (Snapshot *)*state; /* replaced, as fmi2GetFMUstate replaces it */
    if (given && !core_own(&w->core, given)) {
        logf_(w, fmi2Error, "fmi2DeSerializeFMUstate: *FMUstate is not a state of this "
              "instance (free it with its own instance, or pass NULL); nothing was restored");
        return fmi2Error;
    }
    const char *problem = NULL;
    Snapshot *saved = core_deserialize(&w->core, (const unsigned char *)data, size,
                                       STANDALONE_STATE_FORMAT, ST_ANY, given, &problem);
    if (!saved) {
        if (problem)
            logf_(w, fmi2Error, "fmi2DeSerializeFMUstate: the bytes are %s; nothing was "
                  "restored", problem);
        return fmi2Error;
    }
    *state = saved;
    return fmi2OK;
}

/* ---- stepping ------------------------------------------------------------------------------ */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)no_prior;
    ENTER(DoStep);
    int failed = 0;
    int s = core_step(&w->core, "fmi2DoStep", t, h, &failed);
    if (s == LOG_DISCARD) w->phase = ST_STEP_FAILED;
    if (failed) w->phase = ST_ERROR; /* (a refused call leaves the state as it was) */
    return (fmi2Status)s;
}

#define FACE_TIME(w) ((w)->core.time)
#define FACE_LOG(w) (&(w)->core.log)
#include "fmi2_calls.h"
