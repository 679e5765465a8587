/*
 * Native front of the project's FMUs (Linux): binaries/linux64/<id>.so.
 *
 * pythonfmu's prebuilt binary (shipped next to this one as <id>.pythonfmu.so) runs the Python
 * model, but it (1) turns every Python error into fmi2Fatal, (2) has no FMI state machine,
 * (3) forwards log messages only when logging is on, passing them as printf formats, and (4)
 * expects the Python C API to be loaded already, which only a Python host provides. This front
 * forwards every FMI 2.0 Co-Simulation call to it and adds:
 *
 *  - the FMI 2.0 state machine of the Modelica Reference FMUs: calls not allowed in the current
 *    state return fmi2Error with a logged message;
 *  - fmi2Error for any call during which the Python glue logged an error-level message (the glue
 *    never raises; it logs and refuses the value or the call);
 *  - messages of status Warning and worse always reach the host's logger; others only with
 *    logging on, filtered by the categories given to fmi2SetDebugLogging;
 *  - the Python runtime for non-Python hosts: if the process has no Python C API, the libpython
 *    recorded at build time (resources/python_runtime.txt) is loaded with RTLD_GLOBAL and, when
 *    Python is not initialized yet, pointed at the build environment's interpreter, so its
 *    standard library and site-packages are found without PYTHON* or LD_* variables.
 *
 * Built by cosim/build.py with the system C compiler against the standard FMI 2.0 headers.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <wchar.h>

#include "fmi2Functions.h"
#include "native_step.h"

/* The states of FMI 2.0 Co-Simulation (section 4.2.4) this FMU can be in. fmi2DoStep is
 * synchronous, so stepInProgress and stepCanceled are never entered; start/end and fatal are
 * not instances. */
typedef enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INITIALIZATION = 1 << 1,
    ST_STEP_COMPLETE = 1 << 2,
    ST_STEP_FAILED = 1 << 3,
    ST_TERMINATED = 1 << 4,
    ST_ERROR = 1 << 5,
} Phase;

#define ST_ANY (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | ST_STEP_FAILED | \
                ST_TERMINATED | ST_ERROR)

/* The states in which each FMI function may be called: the table of section 4.2.4, one mask
 * per function, as in the Modelica Reference FMUs. A call outside its mask returns fmi2Error
 * with a logged message and changes nothing.
 *
 * After fmi2Error. Section 2.1.3: "the simulation cannot be continued with this FMU instance";
 * the host may restore a state saved before (fmi2SetFMUstate) or must call fmi2Reset or
 * fmi2FreeInstance. In state error the table therefore allows exactly: fmi2GetReal/Integer/
 * Boolean/String, fmi2GetDirectionalDerivative and fmi2GetRealOutputDerivatives (to inspect
 * the failure), fmi2GetFMUstate, fmi2SetFMUstate, fmi2FreeFMUstate and the serialization
 * functions (to go back to a saved state), fmi2SetDebugLogging, fmi2Reset and
 * fmi2FreeInstance. Not fmi2Terminate (only from stepComplete or stepFailed), fmi2SetXXX,
 * fmi2DoStep or fmi2GetXXXStatus.
 * This FMU enters state error only when a call failed inside the model (fmi2DoStep), where the
 * model may be left inconsistent. A call it refuses before touching anything (not allowed in
 * the state, a bad argument, a value not applied, a state not restored) returns fmi2Error but
 * leaves the instance exactly as it was, in its state: a host that follows 2.1.3 stops there
 * anyway, and one that corrects the call can go on. A failed fmi2ExitInitializationMode stays
 * in initialization mode, so parameters can be corrected. */
#define MASK_fmi2SetDebugLogging ST_ANY
#define MASK_fmi2SetupExperiment ST_INSTANTIATED
#define MASK_fmi2EnterInitializationMode ST_INSTANTIATED
#define MASK_fmi2ExitInitializationMode ST_INITIALIZATION
#define MASK_fmi2Terminate (ST_STEP_COMPLETE | ST_STEP_FAILED)
#define MASK_fmi2Reset ST_ANY
#define MASK_fmi2GetReal (ST_INITIALIZATION | ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED | \
                          ST_ERROR)
#define MASK_fmi2GetInteger MASK_fmi2GetReal
#define MASK_fmi2GetBoolean MASK_fmi2GetReal
#define MASK_fmi2GetString MASK_fmi2GetReal
#define MASK_fmi2SetReal (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE)
#define MASK_fmi2SetInteger MASK_fmi2SetReal
#define MASK_fmi2SetBoolean MASK_fmi2SetReal
#define MASK_fmi2SetString MASK_fmi2SetReal
#define MASK_fmi2GetFMUstate ST_ANY
#define MASK_fmi2SetFMUstate ST_ANY
#define MASK_fmi2FreeFMUstate ST_ANY
#define MASK_fmi2SerializedFMUstateSize ST_ANY
#define MASK_fmi2SerializeFMUstate ST_ANY
#define MASK_fmi2DeSerializeFMUstate ST_ANY
#define MASK_fmi2GetDirectionalDerivative MASK_fmi2GetReal
#define MASK_fmi2SetRealInputDerivatives MASK_fmi2SetReal
#define MASK_fmi2GetRealOutputDerivatives (ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED | \
                                           ST_ERROR)
#define MASK_fmi2DoStep ST_STEP_COMPLETE
#define MASK_fmi2CancelStep 0 /* stepInProgress only, which a synchronous doStep never enters */
#define MASK_fmi2GetStatus (ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED)
#define MASK_fmi2GetRealStatus MASK_fmi2GetStatus
#define MASK_fmi2GetIntegerStatus MASK_fmi2GetStatus
#define MASK_fmi2GetBooleanStatus MASK_fmi2GetStatus
#define MASK_fmi2GetStringStatus MASK_fmi2GetStatus

static const char *phase_name(Phase p) {
    switch (p) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INITIALIZATION: return "initialization mode";
    case ST_STEP_COMPLETE: return "step complete";
    case ST_STEP_FAILED: return "step failed (after fmi2Discard)";
    case ST_TERMINATED: return "terminated";
    case ST_ERROR: return "error";
    }
    return "unknown";
}

/* ---- the pythonfmu library ------------------------------------------------------------ */

/* The FMI functions forwarded to pythonfmu's library (fmi2<name>, of type fmi2<name>TYPE). */
#define FORWARDED(X)                                                                        \
    X(Instantiate) X(FreeInstance) X(SetupExperiment) X(EnterInitializationMode)            \
    X(ExitInitializationMode) X(Terminate) X(Reset)                                         \
    X(GetReal) X(GetInteger) X(GetBoolean) X(GetString)                                     \
    X(SetReal) X(SetInteger) X(SetBoolean) X(SetString)                                     \
    X(GetFMUstate) X(SetFMUstate) X(FreeFMUstate)                                           \
    X(SerializedFMUstateSize) X(SerializeFMUstate) X(DeSerializeFMUstate)                   \
    X(DoStep) X(GetStatus) X(GetRealStatus) X(GetIntegerStatus) X(GetBooleanStatus)         \
    X(GetStringStatus)

static struct {
    void *handle;
#define FIELD(name) fmi2##name##TYPE *name;
    FORWARDED(FIELD)
#undef FIELD
} py;

typedef struct {
    fmi2Component inner;
    fmi2CallbackFunctions host;
    fmi2CallbackFunctions mine;
    char *name;
    Phase phase;
    int logging_on;
    size_t n_categories;
    char **categories;
    int call_error; /* an error-level message was logged during the current call */
    void *native;   /* ns_plan of the native per-step path (native_step.c), owned by Python */
} Instance;

typedef struct {
    uint32_t magic;
    uint32_t phase;
    fmi2FMUstate inner;
} SavedState;

#define STATE_MAGIC 0x53504c54u /* "SPLT" */
#define HEADER_SIZE 8

/* ---- logging ---------------------------------------------------------------------------- */

static int category_enabled(const Instance *w, const char *category) {
    if (!w->logging_on) return 0;
    if (w->n_categories == 0) return 1;
    for (size_t k = 0; k < w->n_categories; k++) {
        if (strcmp(w->categories[k], "logAll") == 0) return 1;
        if (category && strcmp(w->categories[k], category) == 0) return 1;
    }
    return 0;
}

static void emit(Instance *w, fmi2Status status, const char *category, const char *text) {
    if (!w->host.logger) return;
    if (status < fmi2Warning && !category_enabled(w, category)) return;
    w->host.logger(w->host.componentEnvironment, w->name, status,
                   category ? category : "logAll", "%s", text);
}

static void logf_(Instance *w, fmi2Status status, const char *fmt, ...) {
    char buf[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    const char *category = status == fmi2Error ? "logStatusError"
                         : status == fmi2Warning ? "logStatusWarning"
                         : status == fmi2Discard ? "logStatusDiscard"
                         : status == fmi2Fatal ? "logStatusFatal" : "logAll";
    emit(w, status, category, buf);
}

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
    emit(w, status, category, buf);
}

/* ---- loading Python and the pythonfmu library ---------------------------------------------- */

static void log_host(const fmi2CallbackFunctions *f, fmi2String name, const char *fmt, ...) {
    if (!f || !f->logger) return;
    char buf[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    f->logger(f->componentEnvironment, name, fmi2Error, "logStatusError", "%s", buf);
}

/* file:///abs/path or file:/abs/path -> /abs/path, percent-decoded */
static int uri_to_path(const char *uri, char *out, size_t size) {
    if (!uri) return -1;
    const char *p = uri;
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (strncmp(p, "localhost", 9) == 0) p += 9;
    } else if (strncmp(p, "file:", 5) == 0) {
        p += 5;
    }
    size_t n = 0;
    while (*p && n + 1 < size) {
        if (p[0] == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            out[n++] = (char)strtol(hex, NULL, 16);
            p += 3;
        } else {
            out[n++] = *p++;
        }
    }
    out[n] = 0;
    while (n > 1 && out[n - 1] == '/') out[--n] = 0;
    return 0;
}

static int read_runtime(const char *resources, char *libpython, char *executable, size_t size) {
    char path[4096];
    snprintf(path, sizeof path, "%s/python_runtime.txt", resources);
    FILE *f = fopen(path, "r");
    if (!f) return -1;
    char line[4096];
    libpython[0] = executable[0] = 0;
    while (fgets(line, sizeof line, f)) {
        line[strcspn(line, "\r\n")] = 0;
        char *tab = strchr(line, '\t');
        if (!tab) continue;
        *tab = 0;
        if (strcmp(line, "libpython") == 0) snprintf(libpython, size, "%s", tab + 1);
        if (strcmp(line, "executable") == 0) snprintf(executable, size, "%s", tab + 1);
    }
    fclose(f);
    return libpython[0] && executable[0] ? 0 : -1;
}

static int ensure_python(const char *resources, const fmi2CallbackFunctions *f, fmi2String name) {
    char libpython[4096], executable[4096];
    int have_api = dlsym(RTLD_DEFAULT, "Py_IsInitialized") != NULL;
    if (have_api) {
        int (*is_initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
        if (is_initialized()) return 0; /* a Python host, or one that started Python itself */
    }
    if (read_runtime(resources, libpython, executable, sizeof libpython) != 0) {
        log_host(f, name, "cannot read %s/python_runtime.txt (the Python runtime this FMU was "
                 "built with)", resources);
        return -1;
    }
    if (!have_api && !dlopen(libpython, RTLD_NOW | RTLD_GLOBAL)) {
        log_host(f, name, "cannot load the Python runtime %s: %s. This FMU needs the Python it "
                 "was built with (see its documentation)", libpython, dlerror());
        return -1;
    }
    int (*is_initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    wchar_t *(*decode)(const char *, size_t *) =
        (wchar_t * (*)(const char *, size_t *)) dlsym(RTLD_DEFAULT, "Py_DecodeLocale");
    void (*set_program_name)(const wchar_t *) =
        (void (*)(const wchar_t *))dlsym(RTLD_DEFAULT, "Py_SetProgramName");
    if (!is_initialized || !decode || !set_program_name) {
        log_host(f, name, "the Python runtime %s lacks the C API this FMU needs", libpython);
        return -1;
    }
    if (!is_initialized()) {
        /* Python derives sys.prefix (and so the build environment's site-packages, through its
         * pyvenv.cfg) from the program name. The string must outlive the interpreter. */
        static wchar_t *program = NULL;
        if (!program) program = decode(executable, NULL);
        if (program) set_program_name(program);
    }
    return 0;
}

/* pythonfmu's library resets its interpreter guard (a static std::shared_ptr) from a destructor
 * that, at process exit, runs after the static itself was destroyed: a use after free that
 * corrupts the heap of C hosts. The library cannot be unloaded (C++ unique symbols make it
 * NODELETE), so this exit handler, registered after the library's statics and so run before
 * their destructors, releases the guard in time; the late destructor then finds it empty. */
static void release_pythonfmu(void) {
    if (!py.handle) return;
    void (*finalize)(void) = (void (*)(void))dlsym(py.handle, "finalizePythonInterpreter");
    memset(&py, 0, sizeof py);
    if (finalize) finalize();
}

static int load_pythonfmu(const fmi2CallbackFunctions *f, fmi2String name) {
    if (py.handle) return 0;
    Dl_info info;
    if (!dladdr((void *)&load_pythonfmu, &info) || !info.dli_fname) {
        log_host(f, name, "cannot locate this FMU's binary");
        return -1;
    }
    char path[4096];
    snprintf(path, sizeof path, "%s", info.dli_fname);
    char *dot = strrchr(path, '.');
    if (!dot || strcmp(dot, ".so") != 0) {
        log_host(f, name, "unexpected binary name %s", path);
        return -1;
    }
    snprintf(dot, sizeof path - (size_t)(dot - path), ".pythonfmu.so");
    py.handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!py.handle) {
        log_host(f, name, "cannot load %s: %s", path, dlerror());
        return -1;
    }
#define LOAD(fn)                                                                            \
    *(void **)(&py.fn) = dlsym(py.handle, "fmi2" #fn);                                      \
    if (!py.fn) {                                                                           \
        log_host(f, name, "%s has no symbol fmi2" #fn, path);                               \
        return -1;                                                                          \
    }
    FORWARDED(LOAD)
#undef LOAD
    atexit(release_pythonfmu);
    return 0;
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
    if (!functions) return NULL;
    if (!name || !name[0]) {
        log_host(functions, "", "fmi2Instantiate: instanceName must be a non-empty string");
        return NULL;
    }
    if (type != fmi2CoSimulation) {
        log_host(functions, name, "fmi2Instantiate: this FMU supports Co-Simulation only");
        return NULL;
    }
    char resources[4096];
    if (!resource_location || uri_to_path(resource_location, resources, sizeof resources) != 0) {
        log_host(functions, name, "fmi2Instantiate: fmuResourceLocation is missing");
        return NULL;
    }
    if (ensure_python(resources, functions, name) != 0) return NULL;
    if (load_pythonfmu(functions, name) != 0) return NULL;

    Instance *w = (Instance *)calloc(1, sizeof *w);
    if (!w) return NULL;
    w->host = *functions;
    w->mine = *functions;
    w->mine.logger = inner_logger;
    w->mine.stepFinished = NULL;
    w->mine.componentEnvironment = w;
    w->name = strdup(name);
    w->logging_on = logging_on ? 1 : 0;
    w->phase = ST_INSTANTIATED;
    w->inner = py.Instantiate(name, type, guid, resource_location, &w->mine, visible, fmi2True);
    if (!w->inner) {
        logf_(w, fmi2Error, "fmi2Instantiate: the Python model could not be instantiated");
        free(w->name);
        free(w);
        return NULL;
    }
    w->call_error = 0;
    return w;
}

static void clear_categories(Instance *w) {
    for (size_t k = 0; k < w->n_categories; k++) free(w->categories[k]);
    free(w->categories);
    w->categories = NULL;
    w->n_categories = 0;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *w = (Instance *)c;
    if (!w) return;
    /* After the exit handler released pythonfmu (a host freeing instances from its own static
     * destructors), the Python side is gone: only our part is left to free. */
    if (py.handle) py.FreeInstance(w->inner);
    clear_categories(w);
    free(w->name);
    free(w);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                               const fmi2String categories[]) {
    ENTER(SetDebugLogging);
    if (n > 0 && !categories) {
        logf_(w, fmi2Error, "fmi2SetDebugLogging: categories must not be NULL");
        return fmi2Error;
    }
    clear_categories(w);
    w->logging_on = on ? 1 : 0;
    if (n > 0) {
        w->categories = (char **)calloc(n, sizeof(char *));
        for (size_t k = 0; k < n; k++) w->categories[k] = strdup(categories[k] ? categories[k] : "");
        w->n_categories = n;
    }
    return fmi2OK;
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
    return finish(w, py.SetupExperiment(w->inner, tolerance_defined, tolerance, start_time,
                                        stop_time_defined, stop_time));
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
    if (s <= fmi2Warning) w->phase = ST_INSTANTIATED;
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

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER(GetFMUstate);
    NEED(state, "fmi2GetFMUstate");
    SavedState *saved = (SavedState *)*state;
    if (saved && saved->magic != STATE_MAGIC) {
        logf_(w, fmi2Error, "fmi2GetFMUstate: *FMUstate is not a state of this FMU");
        return fmi2Error;
    }
    if (!saved) {
        saved = (SavedState *)calloc(1, sizeof *saved);
        if (!saved) return fmi2Error;
        saved->magic = STATE_MAGIC;
    } else if (saved->inner) {
        py.FreeFMUstate(w->inner, &saved->inner);
        saved->inner = NULL;
    }
    fmi2Status s = finish(w, py.GetFMUstate(w->inner, &saved->inner));
    if (s > fmi2Warning) {
        if (!*state) free(saved);
        return s;
    }
    saved->phase = (uint32_t)w->phase;
    *state = saved;
    return s;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    ENTER(SetFMUstate);
    SavedState *saved = (SavedState *)state;
    if (!saved || saved->magic != STATE_MAGIC || !saved->inner) {
        logf_(w, fmi2Error, "fmi2SetFMUstate: not a (complete) state of this FMU");
        return fmi2Error;
    }
    fmi2Status s = ATTACHING(w, finish(w, py.SetFMUstate(w->inner, saved->inner)));
    if (s <= fmi2Warning) w->phase = (Phase)saved->phase;
    return s;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER(FreeFMUstate);
    if (!state || !*state) return fmi2OK;
    SavedState *saved = (SavedState *)*state;
    if (saved->magic != STATE_MAGIC) {
        logf_(w, fmi2Error, "fmi2FreeFMUstate: not a state of this FMU");
        return fmi2Error;
    }
    fmi2Status s = fmi2OK;
    if (saved->inner) s = finish(w, py.FreeFMUstate(w->inner, &saved->inner));
    saved->magic = 0;
    free(saved);
    *state = NULL;
    return s;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    ENTER(SerializedFMUstateSize);
    NEED(size, "fmi2SerializedFMUstateSize");
    SavedState *saved = (SavedState *)state;
    if (!saved || saved->magic != STATE_MAGIC || !saved->inner) {
        logf_(w, fmi2Error, "fmi2SerializedFMUstateSize: not a (complete) state of this FMU");
        return fmi2Error;
    }
    size_t inner_size = 0;
    fmi2Status s = finish(w, py.SerializedFMUstateSize(w->inner, saved->inner, &inner_size));
    *size = inner_size + HEADER_SIZE;
    return s;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte data[],
                                 size_t size) {
    ENTER(SerializeFMUstate);
    SavedState *saved = (SavedState *)state;
    if (!saved || saved->magic != STATE_MAGIC || !saved->inner || !data ||
        size < HEADER_SIZE) {
        logf_(w, fmi2Error, "fmi2SerializeFMUstate: invalid state or buffer");
        return fmi2Error;
    }
    uint32_t header[2] = {STATE_MAGIC, saved->phase};
    memcpy(data, header, HEADER_SIZE);
    return finish(w, py.SerializeFMUstate(w->inner, saved->inner, data + HEADER_SIZE,
                                          size - HEADER_SIZE));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte data[], size_t size,
                                   fmi2FMUstate *state) {
    ENTER(DeSerializeFMUstate);
    NEED(state, "fmi2DeSerializeFMUstate");
    uint32_t header[2];
    if (!data || size < HEADER_SIZE) {
        logf_(w, fmi2Error, "fmi2DeSerializeFMUstate: buffer too short");
        return fmi2Error;
    }
    memcpy(header, data, HEADER_SIZE);
    if (header[0] != STATE_MAGIC || !(header[1] & ST_ANY)) {
        logf_(w, fmi2Error, "fmi2DeSerializeFMUstate: not a serialized state of this FMU");
        return fmi2Error;
    }
    SavedState *saved = (SavedState *)calloc(1, sizeof *saved);
    if (!saved) return fmi2Error;
    saved->magic = STATE_MAGIC;
    saved->phase = header[1];
    fmi2Status s = finish(w, py.DeSerializeFMUstate(w->inner, data + HEADER_SIZE,
                                                    size - HEADER_SIZE, &saved->inner));
    if (s > fmi2Warning) {
        free(saved);
        return s;
    }
    *state = saved;
    return s;
}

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

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    ENTER(DoStep);
    if (!isfinite(t) || !isfinite(h) || !(h > 0)) {
        logf_(w, fmi2Error, "fmi2DoStep: need a finite currentCommunicationPoint and a "
              "communicationStepSize > 0 (got %g, %g)", t, h);
        return fmi2Error;
    }
    int native = w->native ? ns_do_step((ns_plan *)w->native, t, h, w, native_log) : -1;
    fmi2Status s = native >= 0 ? (fmi2Status)native
                               : ATTACHING(w, finish(w, py.DoStep(w->inner, t, h, no_prior)));
    if (s == fmi2Discard) w->phase = ST_STEP_FAILED;
    else if (s >= fmi2Error) w->phase = ST_ERROR;
    return s;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    ENTER(CancelStep); /* refused in every state: fmi2DoStep never returns fmi2Pending */
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Status *value) {
    ENTER(GetStatus);
    NEED(value, "fmi2GetStatus");
    return finish(w, py.GetStatus(w->inner, kind, value));
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real *value) {
    ENTER(GetRealStatus);
    NEED(value, "fmi2GetRealStatus");
    return finish(w, py.GetRealStatus(w->inner, kind, value));
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Integer *value) {
    ENTER(GetIntegerStatus);
    NEED(value, "fmi2GetIntegerStatus");
    return finish(w, py.GetIntegerStatus(w->inner, kind, value));
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Boolean *value) {
    ENTER(GetBooleanStatus);
    NEED(value, "fmi2GetBooleanStatus");
    return finish(w, py.GetBooleanStatus(w->inner, kind, value));
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind kind, fmi2String *value) {
    ENTER(GetStringStatus);
    NEED(value, "fmi2GetStringStatus");
    return finish(w, py.GetStringStatus(w->inner, kind, value));
}
