/*
 * Native front of the project's Python FMUs: binaries/linux64/<id>.so (and, cross-compiled
 * with MinGW-w64, binaries/win64/<id>.dll). This file is its FMI 2.0 face: every fmi2 function.
 * Beside it, by concern (front.h declares what they share): front_platform.c (the few platform
 * differences), front_python.c (the resources' checks, the Python runtime, pythonfmu's library)
 * and front_state.c (the serialized states' payload). What it shares with the standalone FMUs'
 * face (fmi2_model_face.c): the state machine (fmi2_states.h), the calls both answer alike
 * (fmi2_calls.h), the logging (fmi_log.c, fmi2_log.c) and the state header (state_blob.c).
 *
 * pythonfmu's prebuilt binary (shipped next to this one as <id>.pythonfmu.so) runs the Python
 * model, but it (1) turns every Python error into fmi2Fatal, (2) has no FMI state machine,
 * (3) forwards log messages only when logging is on, passing them as printf formats, and (4)
 * expects the Python C API to be loaded already, which only a Python host provides; (5) it
 * crashes on resources that are not its own and accepts any GUID, and (6) it returns fmi2Fatal
 * or crashes on serialized states it cannot parse. This front forwards the FMI 2.0
 * Co-Simulation calls to it and adds:
 *
 *  - the FMI 2.0 state machine (one mask per function, as in the Modelica Reference FMUs):
 *    calls not allowed in the current state return fmi2Error with a logged message;
 *  - fmi2Instantiate checks the resource location, the resources, the GUID and the model
 *    identifier (resources/fmu_build.txt) before Python sees them, and returns NULL otherwise;
 *  - the FMU's time: fmi2DoStep from another communication point is refused, states restore
 *    it, fmi2GetRealStatus(fmi2LastSuccessfulTime) reports it;
 *  - serialized states with a checked header (magic, format, GUID, length, checksum);
 *  - fmi2Error for any call during which the Python glue logged an error-level message (the glue
 *    never raises; it logs and refuses the value or the call);
 *  - messages of status Warning and worse always reach the host's logger; others only with
 *    logging on, filtered by the categories given to fmi2SetDebugLogging;
 *  - the Python runtime for non-Python hosts: if the process has no Python C API, the libpython
 *    recorded at build time (resources/python_runtime.txt; on Windows a pythonXY.dll, with the
 *    python3.dll beside it that pythonfmu's DLL imports) is loaded with RTLD_GLOBAL and, when
 *    Python is not initialized yet, pointed at the build environment's interpreter (or the one
 *    named by SMARTPLATE_PYTHON, checked), so its standard library and site-packages are found
 *    without PYTHON* or LD_* variables; a missing interpreter is refused, never replaced;
 *  - the native per-step path (native_step.c): once the slave attaches its plan, fmi2DoStep
 *    and fmi2SetReal/fmi2GetReal of inputs and outputs run in C, without entering Python.
 *
 * Built by fmu_runtime/packaging.py (FRONT_SOURCES) with the system C compiler (and, for
 * win64, MinGW-w64) against the standard FMI 2.0 headers.
 */
#define _GNU_SOURCE
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "front.h"
#include "native_step.h"

typedef struct SavedState SavedState;

typedef struct {
    fmi2Component inner;
    LogSink log;                /* instance name and log filter, writing to host's logger */
    fmi2CallbackFunctions host; /* the host's callbacks */
    fmi2CallbackFunctions mine; /* what pythonfmu gets: our logger */
    Phase phase;
    int call_error; /* an error-level message was logged during the current call */
    void *native;   /* ns_plan of the native per-step path (native_step.c), owned by Python */
    double time;    /* the communication point the next fmi2DoStep must start from */
    char guid[GUID_SIZE];
    SavedState *states; /* the live saved states, the only pointers taken as states */
} Instance;

/* A saved state belongs to the instance that made it (its Python object is that slave's). A
 * pointer the host hands back is looked up in the instance's list before it is read, so another
 * instance's state, a freed one or a stray pointer (a host passing the state where its address
 * is due) is refused, never read; serialized bytes carry a state to another instance. */
struct SavedState {
    uint32_t phase; /* first, so that a host reading the state as the address of a state
                       finds no pointer of the list */
    double time;
    fmi2FMUstate inner;
    SavedState *next; /* the instance's list */
};

static fmi2Status free_state(Instance *w, SavedState *saved);

/* ---- logging ---------------------------------------------------------------------------- */

#define logf_(w, status, ...) log_status(&(w)->log, status, __VA_ARGS__)

/* pythonfmu passes each message as a printf format without arguments (the Python glue escapes
 * '%'); formatting it here hands the host a plain string. */
static void inner_logger(fmi2ComponentEnvironment env, fmi2String instance_name,
                         fmi2Status status, fmi2String category, fmi2String message, ...) {
    (void)instance_name;
    Instance *w = (Instance *)env;
    if (!w) return;
    char buf[16384];
    va_list ap;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message ? message : "", ap);
    va_end(ap);
    if (status >= fmi2Error) w->call_error = 1;
    log_emit(&w->log, status, category, buf);
}

/* ---- call helpers ---------------------------------------------------------------------------- */

static int allowed(Instance *w, int mask, const char *function) {
    if (w->phase & mask) return 1;
    logf_(w, fmi2Error, "%s is not allowed in state '%s'", function, phase_name(w->phase));
    return 0;
}

static fmi2Status finish(Instance *w, fmi2Status status) {
    if (w->call_error && status < fmi2Error) status = fmi2Error;
    w->call_error = 0;
    return status;
}

/* Start of fmi2<F>: the instance, the pythonfmu library, and MASK_fmi2<F>. */
#define ENTER(F)                                                                           \
    Instance *w = (Instance *)c;                                                           \
    if (!w || !py.handle) return fmi2Error;                                                \
    if (!allowed(w, MASK_fmi2##F, "fmi2" #F)) return fmi2Error;                            \
    w->call_error = 0

#define NEED(pointer, function)                                                            \
    if (!(pointer)) {                                                                      \
        logf_(w, fmi2Error, "%s: argument %s must not be NULL", function, #pointer);       \
        return fmi2Error;                                                                  \
    }

/* ---- the native per-step path (native_step.c) ----------------------------------------------- */

/* Around the calls into Python during which the slave (re)attaches its plan. */
#define ATTACHING(w, call) (ns_attach_slot = &(w)->native, (call)); ns_attach_slot = NULL

static void native_log(void *instance, int status, const char *message) {
    logf_((Instance *)instance, (fmi2Status)status, "%s", message);
}

/* Inputs and outputs from the value buffer; 0: not served natively, ask Python. */
static int native_get_Real(Instance *w, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    return w->native && ns_get_real((ns_plan *)w->native, vr, n, v);
}
static int native_set_Real(Instance *w, const fmi2ValueReference vr[], size_t n,
                           const fmi2Real v[]) {
    return w->native && ns_set_real((ns_plan *)w->native, vr, n, v);
}
#define NOT_NATIVE(Type, ctype, qualifier)                                                  \
    static int native_get_##Type(Instance *w, const fmi2ValueReference vr[], size_t n,      \
                                 qualifier ctype v[]) {                                     \
        (void)w; (void)vr; (void)n; (void)v;                                                \
        return 0;                                                                           \
    }
NOT_NATIVE(Integer, fmi2Integer, )
NOT_NATIVE(Boolean, fmi2Boolean, )
NOT_NATIVE(String, fmi2String, )
#undef NOT_NATIVE
#define NOT_NATIVE(Type, ctype)                                                             \
    static int native_set_##Type(Instance *w, const fmi2ValueReference vr[], size_t n,      \
                                 const ctype v[]) {                                         \
        (void)w; (void)vr; (void)n; (void)v;                                                \
        return 0;                                                                           \
    }
NOT_NATIVE(Integer, fmi2Integer)
NOT_NATIVE(Boolean, fmi2Boolean)
NOT_NATIVE(String, fmi2String)
#undef NOT_NATIVE

/* ---- FMI 2.0 API -------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resource_location,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean logging_on) {
    if (!functions || !functions->logger) return NULL; /* the standard requires a logger */
    if (!name || !name[0]) {
        log_host(functions, "", "fmi2Instantiate: instanceName must be a non-empty string");
        return NULL;
    }
    if (type != fmi2CoSimulation) {
        log_host(functions, name, "fmi2Instantiate: this FMU supports Co-Simulation only");
        return NULL;
    }
    char resources[4096], why[8192], build_guid[GUID_SIZE] = {0};
    const char *problem = resource_path(resource_location, resources, sizeof resources);
    if (!problem) problem = check_fmu(resources, guid, why, sizeof why, build_guid);
    if (problem) {
        log_host(functions, name, "fmi2Instantiate: %s", problem);
        return NULL;
    }
    if (ensure_python(resources, functions, name) != 0) return NULL;
    if (load_pythonfmu(functions, name) != 0) return NULL;

    Instance *w = (Instance *)calloc(1, sizeof *w);
    if (!w) return NULL;
    w->host = *functions;
    if (log_open(&w->log, fmi2_log_writer, &w->host, name, logging_on) != 0) {
        free(w);
        return NULL;
    }
    w->mine = *functions;
    w->mine.logger = inner_logger;
    w->mine.stepFinished = NULL;
    w->mine.componentEnvironment = w;
    w->phase = ST_INSTANTIATED;
    memcpy(w->guid, build_guid, GUID_SIZE);
    /* pythonfmu gets the checked, decoded path: it only strips "file://" and decodes "%20". */
    w->inner = py.Instantiate(name, type, guid, resources, &w->mine, visible, fmi2True);
    if (!w->inner) {
        logf_(w, fmi2Error, "fmi2Instantiate: the Python model could not be instantiated");
        log_close(&w->log);
        free(w);
        return NULL;
    }
    w->call_error = 0;
    return w;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *w = (Instance *)c;
    if (!w) return;
    /* After the exit handler released pythonfmu (a host freeing instances from its own static
     * destructors), the Python side is gone: only our part is left to free. */
    while (w->states) free_state(w, w->states);
    if (py.handle) py.FreeInstance(w->inner);
    log_close(&w->log);
    free(w);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolerance_defined,
                               fmi2Real tolerance, fmi2Real start_time,
                               fmi2Boolean stop_time_defined, fmi2Real stop_time) {
    ENTER(SetupExperiment);
    if (!isfinite(start_time) || (stop_time_defined && !(stop_time >= start_time))) {
        logf_(w, fmi2Error, "fmi2SetupExperiment: need a finite startTime <= stopTime "
              "(got %g, %g)", start_time, stop_time);
        return fmi2Error;
    }
    fmi2Status s = finish(w, py.SetupExperiment(w->inner, tolerance_defined, tolerance,
                                                start_time, stop_time_defined, stop_time));
    if (s <= fmi2Warning) w->time = start_time;
    return s;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENTER(EnterInitializationMode);
    fmi2Status s = finish(w, py.EnterInitializationMode(w->inner));
    if (s <= fmi2Warning) w->phase = ST_INITIALIZATION;
    return s;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ENTER(ExitInitializationMode);
    fmi2Status s = ATTACHING(w, finish(w, py.ExitInitializationMode(w->inner)));
    if (s <= fmi2Warning) w->phase = ST_STEP_COMPLETE; /* else: fix parameters and retry */
    return s;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ENTER(Terminate);
    fmi2Status s = finish(w, py.Terminate(w->inner));
    w->phase = ST_TERMINATED;
    return s;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ENTER(Reset);
    w->native = NULL; /* pythonfmu answers with a new slave object, which attaches anew */
    fmi2Status s = finish(w, py.Reset(w->inner));
    if (s <= fmi2Warning) {
        w->phase = ST_INSTANTIATED;
        w->time = 0.0;
    }
    return s;
}

#define GETTER(Type, ctype)                                                                 \
    fmi2Status fmi2Get##Type(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,    \
                             ctype value[]) {                                               \
        ENTER(Get##Type);                                                                  \
        if (nvr == 0) return fmi2OK;                                                        \
        NEED(vr, "fmi2Get" #Type);                                                          \
        NEED(value, "fmi2Get" #Type);                                                       \
        if (native_get_##Type(w, vr, nvr, value)) return fmi2OK;                            \
        return finish(w, py.Get##Type(w->inner, vr, nvr, value));                          \
    }

#define SETTER(Type, ctype)                                                                 \
    fmi2Status fmi2Set##Type(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,    \
                             const ctype value[]) {                                         \
        ENTER(Set##Type);                                                                  \
        if (nvr == 0) return fmi2OK;                                                        \
        NEED(vr, "fmi2Set" #Type);                                                          \
        NEED(value, "fmi2Set" #Type);                                                       \
        if (native_set_##Type(w, vr, nvr, value)) return fmi2OK;                            \
        return finish(w, py.Set##Type(w->inner, vr, nvr, value));                          \
    }

GETTER(Real, fmi2Real)
GETTER(Integer, fmi2Integer)
GETTER(Boolean, fmi2Boolean)
GETTER(String, fmi2String)
SETTER(Real, fmi2Real)
SETTER(Integer, fmi2Integer)
SETTER(Boolean, fmi2Boolean)
SETTER(String, fmi2String)

static SavedState *own_state(const Instance *w, const void *state) {
    if (!state) return NULL;
    for (SavedState *s = w->states; s; s = s->next)
        if (s == state) return s;
    return NULL;
}

static SavedState *new_state(Instance *w) {
    SavedState *s = (SavedState *)calloc(1, sizeof *s);
    if (!s) return NULL;
    s->next = w->states;
    w->states = s;
    return s;
}

/* Unlinks and frees one of the instance's states, its Python object first (if Python is still
 * there: a host freeing instances from its own static destructors). */
static fmi2Status free_state(Instance *w, SavedState *saved) {
    fmi2Status s = fmi2OK;
    if (saved->inner && py.handle) s = finish(w, py.FreeFMUstate(w->inner, &saved->inner));
    for (SavedState **link = &w->states; *link; link = &(*link)->next) {
        if (*link == saved) {
            *link = saved->next;
            break;
        }
    }
    free(saved);
    return s;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER(GetFMUstate);
    NEED(state, "fmi2GetFMUstate");
    SavedState *saved = (SavedState *)*state;
    if (saved && !own_state(w, saved)) {
        logf_(w, fmi2Error, "fmi2GetFMUstate: *FMUstate is not a state of this instance");
        return fmi2Error;
    }
    fmi2FMUstate inner = NULL;
    fmi2Status s = finish(w, py.GetFMUstate(w->inner, &inner));
    if (s > fmi2Warning || !inner) {
        if (inner) py.FreeFMUstate(w->inner, &inner);
        return s > fmi2Warning ? s : fmi2Error;
    }
    if (!saved) {
        saved = new_state(w);
        if (!saved) {
            py.FreeFMUstate(w->inner, &inner);
            return fmi2Error;
        }
    } else if (saved->inner) { /* overwrite the given state, only once the new one exists */
        py.FreeFMUstate(w->inner, &saved->inner);
    }
    saved->inner = inner;
    saved->phase = (uint32_t)w->phase;
    saved->time = w->time;
    *state = saved;
    return s;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    ENTER(SetFMUstate);
    SavedState *saved = own_state(w, state);
    if (!saved) {
        logf_(w, fmi2Error, "fmi2SetFMUstate: not a state of this instance (build %s); the "
              "instance is unchanged", w->guid);
        return fmi2Error;
    }
    /* The Python slave restores all or nothing: on an error the instance is as it was. */
    fmi2Status s = ATTACHING(w, finish(w, py.SetFMUstate(w->inner, saved->inner)));
    if (s <= fmi2Warning) {
        w->phase = (Phase)saved->phase;
        w->time = saved->time;
    }
    return s;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER(FreeFMUstate);
    if (!state || !*state) return fmi2OK;
    SavedState *saved = own_state(w, *state);
    /* Freeing another instance's state would hand its Python object to the wrong slave. */
    if (!saved) {
        if (own_state(w, state))
            logf_(w, fmi2Error, "fmi2FreeFMUstate: given a state where the address of a state "
                  "(fmi2FMUstate*) is due; nothing was freed");
        else
            logf_(w, fmi2Error, "fmi2FreeFMUstate: not a state of this instance (it was made "
                  "by another instance or FMU, or freed already); nothing was freed");
        return fmi2Error;
    }
    *state = NULL;
    return free_state(w, saved);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    ENTER(SerializedFMUstateSize);
    NEED(size, "fmi2SerializedFMUstateSize");
    SavedState *saved = own_state(w, state);
    if (!saved) {
        logf_(w, fmi2Error, "fmi2SerializedFMUstateSize: not a state of this instance");
        return fmi2Error;
    }
    size_t inner_size = 0;
    fmi2Status s = finish(w, py.SerializedFMUstateSize(w->inner, saved->inner, &inner_size));
    *size = inner_size + sizeof(StateHeader);
    return s;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte data[],
                                 size_t size) {
    ENTER(SerializeFMUstate);
    SavedState *saved = own_state(w, state);
    if (!saved || !data || size < sizeof(StateHeader)) {
        logf_(w, fmi2Error, "fmi2SerializeFMUstate: invalid state or buffer");
        return fmi2Error;
    }
    size_t inner_size = 0;
    fmi2Status s = finish(w, py.SerializedFMUstateSize(w->inner, saved->inner, &inner_size));
    if (s > fmi2Warning) return s;
    if (size != inner_size + sizeof(StateHeader)) {
        logf_(w, fmi2Error, "fmi2SerializeFMUstate: the buffer must have the size "
              "fmi2SerializedFMUstateSize gave (%zu bytes, got %zu)",
              inner_size + sizeof(StateHeader), size);
        return fmi2Error;
    }
    StateHeader header;
    memset(&header, 0, sizeof header);
    header.magic = STATE_MAGIC;
    header.format = STATE_FORMAT;
    header.phase = saved->phase;
    header.time = saved->time;
    memcpy(header.guid, w->guid, GUID_SIZE);
    header.payload_size = inner_size;
    fmi2Byte *payload = data + sizeof header;
    s = finish(w, py.SerializeFMUstate(w->inner, saved->inner, payload, inner_size));
    if (s > fmi2Warning) return s;
    header.checksum = state_checksum(&header, payload);
    memcpy(data, &header, sizeof header);
    return s;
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
    uint32_t payload_phase = 0;
    double payload_time = 0.0;
    const char *problem = state_problem(data, size, STATE_FORMAT, w->guid, ST_ANY, &header);
    if (!problem && (payload_phase_time(data + sizeof header, (size_t)header.payload_size,
                                        &payload_phase, &payload_time) != 0 ||
                     payload_phase != header.phase || payload_time != header.time))
        problem = "inconsistent (the header's state or time is not the payload's)";
    if (problem) {
        logf_(w, fmi2Error, "fmi2DeSerializeFMUstate: the bytes are %s; nothing was restored",
              problem);
        return fmi2Error;
    }
    SavedState *saved = new_state(w);
    if (!saved) return fmi2Error;
    saved->phase = header.phase;
    saved->time = header.time;
    fmi2Status s = finish(w, py.DeSerializeFMUstate(w->inner, data + sizeof header,
                                                    (size_t)header.payload_size, &saved->inner));
    if (s > fmi2Warning || !saved->inner) {
        free_state(w, saved);
        return s > fmi2Warning ? s : fmi2Error;
    }
    if (given) fmi2FreeFMUstate(c, state);
    *state = saved;
    return s;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    ENTER(DoStep);
    if (!isfinite(t) || !isfinite(h) || !(h > 0)) {
        logf_(w, fmi2Error, "fmi2DoStep: need a finite currentCommunicationPoint and a "
              "communicationStepSize > 0 (got %g, %g)", t, h);
        return fmi2Error;
    }
    /* The state is at w->time: a step from elsewhere (a master that lost track, or went back
     * without fmi2SetFMUstate) would integrate the wrong interval. Rounding of t = k h is fine. */
    if (fabs(t - w->time) > 1e-9 * fmax(1.0, fabs(w->time))) {
        logf_(w, fmi2Error, "fmi2DoStep: currentCommunicationPoint %.17g differs from this "
              "FMU's time %.17g (restore a state with fmi2SetFMUstate to go back); nothing was "
              "done", t, w->time);
        return fmi2Error;
    }
    int native = w->native ? ns_do_step((ns_plan *)w->native, t, h, w, native_log) : -1;
    fmi2Status s = native >= 0 ? (fmi2Status)native
                               : ATTACHING(w, finish(w, py.DoStep(w->inner, t, h, no_prior)));
    if (s <= fmi2Warning) w->time = t + h;
    else if (s == fmi2Discard) w->phase = ST_STEP_FAILED;
    else w->phase = ST_ERROR;
    return s;
}

#define FACE_TIME(w) ((w)->time)
#define FACE_LOG(w) (&(w)->log)
#include "fmi2_calls.h"
