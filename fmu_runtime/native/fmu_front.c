/*
 * Native front of the project's FMUs: binaries/linux64/<id>.so (and, cross-compiled with
 * MinGW-w64, binaries/win64/<id>.dll; the few platform differences are in "platform" below).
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
 * Built by fmu_runtime/packaging.py with the system C compiler (and, for win64, MinGW-w64)
 * against the standard FMI 2.0 headers.
 */
#define _GNU_SOURCE
#include <ctype.h>
#include <locale.h>
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <wchar.h>

#include "fmi2Functions.h"
#include "native_step.h"

/* ---- platform: loading libraries, finding symbols and this binary's own file ------------- */

#ifdef _WIN32
#define WIN32_LEAN_AND_MEAN /* (without DDE, whose ST_ names clash with the states below) */
#include <io.h>
#include <windows.h>
#include <psapi.h>
#define popen _popen
#define pclose _pclose
#define access _access
#undef X_OK
#define X_OK 0 /* no execute bit on Windows: the CRT's _access checks existence (mode 0) */
#ifndef R_OK
#define R_OK 4
#endif
#define BINARY_SUFFIX ".dll"
#define PATH_SEPARATORS "/\\"
typedef HMODULE Library;

static Library library_open(const char *path, int global) {
    (void)global; /* a DLL's exports are found by GetProcAddress, never through a namespace */
    /* The altered search path finds the library's own dependencies in its folder. */
    return LoadLibraryExA(path, NULL, LOAD_WITH_ALTERED_SEARCH_PATH);
}

static void *library_symbol(Library library, const char *symbol) {
    return (void *)GetProcAddress(library, symbol);
}

static const char *library_error(void) {
    static char text[64];
    snprintf(text, sizeof text, "Windows error %lu", (unsigned long)GetLastError());
    return text;
}

/* The first module of the process that exports `symbol`, as dlsym(RTLD_DEFAULT) on Linux. */
static void *process_symbol(const char *symbol) {
    HMODULE modules[1024];
    DWORD needed = 0;
    if (!K32EnumProcessModules(GetCurrentProcess(), modules, sizeof modules, &needed)) return NULL;
    size_t count = needed / sizeof(HMODULE);
    if (count > sizeof modules / sizeof(HMODULE)) count = sizeof modules / sizeof(HMODULE);
    for (size_t k = 0; k < count; k++) {
        FARPROC address = GetProcAddress(modules[k], symbol);
        if (address) return (void *)address;
    }
    return NULL;
}

static int own_path(char *out, size_t size) {
    HMODULE self;
    if (!GetModuleHandleExA(GET_MODULE_HANDLE_EX_FLAG_FROM_ADDRESS |
                            GET_MODULE_HANDLE_EX_FLAG_UNCHANGED_REFCOUNT,
                            (LPCSTR)(void *)&own_path, &self)) return -1;
    DWORD n = GetModuleFileNameA(self, out, (DWORD)size);
    return n == 0 || n >= size ? -1 : 0;
}

/* The start of an absolute local path ("C:/x" or "C:\\x", also as "/C:/x" from file:///C:/x),
 * or NULL. */
static const char *local_absolute(const char *p) {
    if (p[0] == '/') p++;
    int drive = isalpha((unsigned char)p[0]) && p[1] == ':' && (p[2] == '/' || p[2] == '\\');
    return drive ? p : NULL;
}

/* pythonfmu's DLL imports python3.dll (the stable ABI), which forwards to the loaded
 * pythonXY.dll: load it from that DLL's folder, so that the import resolves to it. */
static int prepare_pythonfmu_imports(void) {
    if (GetModuleHandleA("python3.dll")) return 0;
    HMODULE python;
    if (!GetModuleHandleExA(GET_MODULE_HANDLE_EX_FLAG_FROM_ADDRESS |
                            GET_MODULE_HANDLE_EX_FLAG_UNCHANGED_REFCOUNT,
                            (LPCSTR)process_symbol("Py_IsInitialized"), &python)) return -1;
    char path[4096];
    DWORD n = GetModuleFileNameA(python, path, (DWORD)sizeof path);
    char *slash = n > 0 && n < sizeof path ? strrchr(path, '\\') : NULL;
    if (!slash || (size_t)(slash - path) + sizeof "\\python3.dll" > sizeof path) return -1;
    strcpy(slash, "\\python3.dll");
    return library_open(path, 0) ? 0 : -1;
}

/* The exit handler of release_pythonfmu is for the Linux loader: a DLL's exit handlers run when
 * it is detached, and pythonfmu's DLL (loaded after this one) is detached first, so releasing
 * its guard then would come too late. Its own detach cleans up on Windows. */
static void release_at_exit(void (*release)(void)) { (void)release; }

/* The interpreter's pythonXY.dll and version; cmd.exe strips the outer quotes. */
#define SHELL_QUOTE '"'
#define PYTHON_QUERY                                                                        \
    "\"\"%s\" -c \"import sys, os, numpy, scipy, threadpoolctl; v = sys.version_info; "      \
    "print(os.path.join(sys.base_prefix, f'python{v[0]}{v[1]}.dll'), f'{v[0]}.{v[1]}', "     \
    "sep=chr(9))\" 2>NUL\""
#else
#include <dlfcn.h>
#include <unistd.h>
#define BINARY_SUFFIX ".so"
#define PATH_SEPARATORS "/"
typedef void *Library;

static Library library_open(const char *path, int global) {
    return dlopen(path, RTLD_NOW | (global ? RTLD_GLOBAL : RTLD_LOCAL));
}

static void *library_symbol(Library library, const char *symbol) {
    return dlsym(library, symbol);
}

static const char *library_error(void) { return dlerror(); }

static void *process_symbol(const char *symbol) { return dlsym(RTLD_DEFAULT, symbol); }

static int own_path(char *out, size_t size) {
    Dl_info info;
    if (!dladdr((void *)&own_path, &info) || !info.dli_fname) return -1;
    return snprintf(out, size, "%s", info.dli_fname) < (int)size ? 0 : -1;
}

/* The start of an absolute local path, or NULL. */
static const char *local_absolute(const char *p) { return *p == '/' ? p : NULL; }

/* The libpython loaded with RTLD_GLOBAL satisfies pythonfmu's library. */
static int prepare_pythonfmu_imports(void) { return 0; }

static void release_at_exit(void (*release)(void)) { atexit(release); }

/* The interpreter's shared libpython and version. */
#define SHELL_QUOTE '\''
#define PYTHON_QUERY                                                                        \
    "'%s' -c 'import sys, os, sysconfig, numpy, scipy, threadpoolctl; "                      \
    "print(os.path.join(sysconfig.get_config_var(\"LIBDIR\") or \"\", "                       \
    "sysconfig.get_config_var(\"INSTSONAME\") or \"\"), "                                    \
    "\"%%d.%%d\" %% sys.version_info[:2], sep=\"\\t\")' 2>/dev/null"
#endif

/* The file name part of a path. */
static const char *base_name(const char *path) {
    const char *base = path;
    for (const char *p = path; *p; p++)
        if (strchr(PATH_SEPARATORS, *p)) base = p + 1;
    return base;
}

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
    X(DoStep)

static struct {
    Library handle;
#define FIELD(name) fmi2##name##TYPE *name;
    FORWARDED(FIELD)
#undef FIELD
} py;

#define GUID_SIZE 64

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
    double time;    /* the communication point the next fmi2DoStep must start from */
    char guid[GUID_SIZE];
} Instance;

typedef struct {
    uint32_t magic;
    uint32_t phase;
    double time;
    char guid[GUID_SIZE];
    const Instance *owner; /* only this instance may free it */
    fmi2FMUstate inner;
} SavedState;

#define STATE_MAGIC 0x53504c54u /* "SPLT" */

/* A serialized state: this header, then the Python slave's bytes (exact JSON that begins
 * {"phase": "<name>", "time": <repr>, ...). Every byte of the header is covered by the checksum
 * as it was received, the GUID field is the NUL-padded GUID, and the header's phase and time
 * must be the payload's own. Bytes from another build, another format, a truncated, altered
 * or inconsistent copy are refused with fmi2Error and the instance stays as it was. */
#define STATE_FORMAT 2u
typedef struct {
    uint32_t magic;
    uint32_t format;
    uint32_t phase;
    uint32_t reserved;
    double time;
    char guid[GUID_SIZE]; /* the build's GUID */
    uint64_t payload_size;
    uint64_t checksum; /* FNV-1a 64 of the header up to here and the payload */
} StateHeader;

static uint64_t fnv1a(uint64_t hash, const void *data, size_t size) {
    const unsigned char *p = (const unsigned char *)data;
    for (size_t k = 0; k < size; k++) hash = (hash ^ p[k]) * 0x100000001b3ull;
    return hash;
}

static uint64_t state_checksum(const StateHeader *header, const void *payload) {
    uint64_t hash = fnv1a(0xcbf29ce484222325ull, header, offsetof(StateHeader, checksum));
    return fnv1a(hash, payload, (size_t)header->payload_size);
}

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

/* fmuResourceLocation as a local directory: file:///abs, file://localhost/abs, file:/abs or a
 * plain absolute path, percent-decoded. Anything else (another host, http://, a relative path)
 * is refused: the resources must be readable files on this machine. */
static const char *resource_path(const char *uri, char *out, size_t size) {
    if (!uri || !uri[0]) return "fmuResourceLocation is missing";
    const char *p = uri;
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (strncmp(p, "localhost/", 10) == 0) p += 9;
        if (*p != '/') return "fmuResourceLocation names another host (only file:///path, "
                              "file://localhost/path and plain paths are supported)";
    } else if (strncmp(p, "file:", 5) == 0) {
        p += 5;
    } else if (strstr(p, "://")) {
        return "fmuResourceLocation is not a file URI (only file:///path, "
               "file://localhost/path and plain paths are supported)";
    }
    p = local_absolute(p);
    if (!p) return "fmuResourceLocation must be an absolute path or file URI";
    size_t n = 0;
    while (*p) {
        if (n + 1 >= size) return "fmuResourceLocation is too long";
        if (p[0] == '%' && isxdigit((unsigned char)p[1]) && isxdigit((unsigned char)p[2])) {
            char hex[3] = {p[1], p[2], 0};
            out[n++] = (char)strtol(hex, NULL, 16);
            p += 3;
        } else {
            out[n++] = *p++;
        }
    }
    out[n] = 0;
    while (n > 1 && out[n - 1] == '/') out[--n] = 0;
    return NULL;
}

/* The whole of a small text file, NUL-terminated (free it), or NULL. */
static char *read_text(const char *path, size_t limit) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    char *text = (char *)malloc(limit + 1);
    size_t n = text ? fread(text, 1, limit, f) : 0;
    int complete = text && feof(f);
    fclose(f);
    if (!complete) {
        free(text);
        return NULL;
    }
    text[n] = 0;
    return text;
}

/* The value of `key` in a "key<TAB>value" file, into out. */
static int record_value(const char *text, const char *key, char *out, size_t size) {
    size_t n = strlen(key);
    for (const char *line = text; line && *line;) {
        const char *next = strchr(line, '\n');
        if (strncmp(line, key, n) == 0 && line[n] == '\t') {
            const char *value = line + n + 1;
            size_t len = strcspn(value, "\r\n");
            if (len >= size) return -1;
            memcpy(out, value, len);
            out[len] = 0;
            return 0;
        }
        line = next ? next + 1 : NULL;
    }
    return -1;
}

/* This binary's model identifier: its file name without ".so" (".dll"). */
static int own_identifier(char *out, size_t size) {
    char path[4096];
    if (own_path(path, sizeof path) != 0) return -1;
    const char *base = base_name(path);
    const char *dot = strrchr(base, '.');
    if (!dot || (size_t)(dot - base) >= size) return -1;
    memcpy(out, base, (size_t)(dot - base));
    out[dot - base] = 0;
    return 0;
}

/* Everything fmi2Instantiate is given must belong to this FMU before Python sees it: the
 * resources folder with the FMU script and the build record (written with the model
 * description's GUID and model identifier), that GUID, and this binary's model identifier.
 * Returns a message or NULL. */
static const char *check_fmu(const char *resources, const char *guid, char *why, size_t size,
                             char *build_guid) {
    struct stat st;
    if (stat(resources, &st) != 0 || !S_ISDIR(st.st_mode)) {
        snprintf(why, size, "the resource folder %s does not exist", resources);
        return why;
    }
    char path[4200];
    snprintf(path, sizeof path, "%s/slavemodule.txt", resources);
    char *module = read_text(path, 256);
    if (!module) {
        snprintf(why, size, "%s holds no FMU resources (no slavemodule.txt): pass the FMU's "
                 "resources folder", resources);
        return why;
    }
    module[strcspn(module, "\r\n")] = 0;
    snprintf(path, sizeof path, "%s/%s.py", resources, module);
    int script_ok = module[0] && strchr(module, '/') == NULL && access(path, R_OK) == 0;
    free(module);
    if (!script_ok) {
        snprintf(why, size, "%s lacks the FMU script named in slavemodule.txt", resources);
        return why;
    }
    snprintf(path, sizeof path, "%s/fmu_build.txt", resources);
    char *record = read_text(path, 4096);
    char md_guid[GUID_SIZE] = {0}, md_id[256], my_id[256]; /* padding is serialized */
    int ok = record && record_value(record, "guid", md_guid, sizeof md_guid) == 0 &&
             record_value(record, "modelIdentifier", md_id, sizeof md_id) == 0;
    free(record);
    if (!ok) {
        snprintf(why, size, "%s/fmu_build.txt (this build's GUID and model identifier) is "
                 "missing or incomplete", resources);
        return why;
    }
    if (own_identifier(my_id, sizeof my_id) != 0 || strcmp(my_id, md_id) != 0) {
        snprintf(why, size, "%s belongs to FMU '%s', not to this binary '%s'", resources, md_id,
                 my_id);
        return why;
    }
    if (!guid || strcmp(guid, md_guid) != 0) {
        snprintf(why, size, "fmuGUID %s does not match this FMU's GUID %s (the model "
                 "description the host read belongs to another build)", guid ? guid : "(null)",
                 md_guid);
        return why;
    }
    memcpy(build_guid, md_guid, GUID_SIZE);
    return NULL;
}

static int read_runtime(const char *resources, char *libpython, char *executable, char *version,
                        size_t size) {
    char path[4200];
    snprintf(path, sizeof path, "%s/python_runtime.txt", resources);
    FILE *f = fopen(path, "r");
    if (!f) return -1;
    char line[4096];
    libpython[0] = executable[0] = version[0] = 0;
    while (fgets(line, sizeof line, f)) {
        line[strcspn(line, "\r\n")] = 0;
        char *tab = strchr(line, '\t');
        if (!tab) continue;
        *tab = 0;
        if (strcmp(line, "libpython") == 0) snprintf(libpython, size, "%s", tab + 1);
        if (strcmp(line, "executable") == 0) snprintf(executable, size, "%s", tab + 1);
        if (strcmp(line, "version") == 0) snprintf(version, size, "%s", tab + 1);
    }
    fclose(f);
    return libpython[0] && executable[0] && version[0] ? 0 : -1;
}

/* "3.11.7" -> "3.11" */
static void major_minor(const char *version, char *out, size_t size) {
    snprintf(out, size, "%s", version);
    char *dot = strchr(out, '.');
    if (dot) dot = strchr(dot + 1, '.');
    if (dot) *dot = 0;
}

#define PYTHON_ENV "SMARTPLATE_PYTHON"

/* The interpreter named by SMARTPLATE_PYTHON: its libpython, after checking that it is the
 * version the FMU was built with and that numpy, scipy and threadpoolctl import. Returns a
 * message or NULL. */
static const char *python_from_env(const char *exe, const char *built, char *libpython,
                                   size_t size, char *why, size_t why_size) {
    if (strchr(exe, SHELL_QUOTE) || access(exe, X_OK) != 0) {
        snprintf(why, why_size, PYTHON_ENV "=%s is not an executable Python interpreter", exe);
        return why;
    }
    char cmd[4400];
    snprintf(cmd, sizeof cmd, PYTHON_QUERY, exe);
    FILE *p = popen(cmd, "r");
    char line[4200] = "";
    if (p) {
        if (!fgets(line, sizeof line, p)) line[0] = 0;
        if (pclose(p) != 0) line[0] = 0;
    }
    line[strcspn(line, "\r\n")] = 0;
    char *tab = strchr(line, '\t');
    if (!tab) {
        snprintf(why, why_size, PYTHON_ENV "=%s: this interpreter cannot import numpy, "
                 "scipy and threadpoolctl", exe);
        return why;
    }
    *tab = 0;
    char wanted[64];
    major_minor(built, wanted, sizeof wanted);
    if (strcmp(tab + 1, wanted) != 0) {
        snprintf(why, why_size, PYTHON_ENV "=%s is Python %s, but this FMU was built with "
                 "Python %s", exe, tab + 1, wanted);
        return why;
    }
    snprintf(libpython, size, "%s", line);
    return NULL;
}

static int ensure_python(const char *resources, const fmi2CallbackFunctions *f, fmi2String name) {
    char libpython[4096], executable[4096], version[64], why[8192];
    int have_api = process_symbol("Py_IsInitialized") != NULL;
    if (have_api) {
        int (*is_initialized)(void) = (int (*)(void))process_symbol("Py_IsInitialized");
        if (is_initialized()) return 0; /* a Python host, or one that started Python itself */
    }
    if (read_runtime(resources, libpython, executable, version, sizeof libpython) != 0) {
        log_host(f, name, "cannot read %s/python_runtime.txt (the Python runtime this FMU was "
                 "built with)", resources);
        return -1;
    }
    /* Never another Python than the recorded one or the one the user names: a Python found
     * some other way would run with other packages, or fail far from the cause. */
    const char *chosen = getenv(PYTHON_ENV);
    if (chosen && chosen[0]) {
        if (python_from_env(chosen, version, libpython, sizeof libpython, why, sizeof why)) {
            log_host(f, name, "%s", why);
            return -1;
        }
        snprintf(executable, sizeof executable, "%s", chosen);
    } else if (access(executable, X_OK) != 0 || (!have_api && access(libpython, R_OK) != 0)) {
        log_host(f, name, "the Python this FMU was built with is missing: %s (interpreter) or "
                 "%s (libpython) does not exist. Set the environment variable " PYTHON_ENV
                 " to a Python %s interpreter with numpy, scipy and threadpoolctl, or "
                 "rebuild the FMU",
                 executable, libpython, version);
        return -1;
    }
    if (!have_api && !library_open(libpython, 1)) {
        log_host(f, name, "cannot load the Python runtime %s: %s", libpython, library_error());
        return -1;
    }
    int (*is_initialized)(void) = (int (*)(void))process_symbol("Py_IsInitialized");
    wchar_t *(*decode)(const char *, size_t *) =
        (wchar_t * (*)(const char *, size_t *)) process_symbol("Py_DecodeLocale");
    void (*set_program_name)(const wchar_t *) =
        (void (*)(const wchar_t *))process_symbol("Py_SetProgramName");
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
    void (*finalize)(void) = (void (*)(void))library_symbol(py.handle,
                                                             "finalizePythonInterpreter");
    memset(&py, 0, sizeof py);
    if (finalize) finalize();
}

static int load_pythonfmu(const fmi2CallbackFunctions *f, fmi2String name) {
    if (py.handle) return 0;
    char path[4096];
    if (own_path(path, sizeof path) != 0) {
        log_host(f, name, "cannot locate this FMU's binary");
        return -1;
    }
    char *dot = strrchr(path, '.');
    if (!dot || strcmp(dot, BINARY_SUFFIX) != 0) {
        log_host(f, name, "unexpected binary name %s", path);
        return -1;
    }
    snprintf(dot, sizeof path - (size_t)(dot - path), ".pythonfmu" BINARY_SUFFIX);
    if (prepare_pythonfmu_imports() != 0) {
        log_host(f, name, "cannot load the Python runtime's python3 library for %s", path);
        return -1;
    }
    py.handle = library_open(path, 0);
    if (!py.handle) {
        log_host(f, name, "cannot load %s: %s", path, library_error());
        return -1;
    }
#define LOAD(fn)                                                                            \
    *(void **)(&py.fn) = library_symbol(py.handle, "fmi2" #fn);                             \
    if (!py.fn) {                                                                           \
        log_host(f, name, "%s has no symbol fmi2" #fn, path);                               \
        return -1;                                                                          \
    }
    FORWARDED(LOAD)
#undef LOAD
    release_at_exit(release_pythonfmu);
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
    w->mine = *functions;
    w->mine.logger = inner_logger;
    w->mine.stepFinished = NULL;
    w->mine.componentEnvironment = w;
    w->name = strdup(name);
    w->logging_on = logging_on ? 1 : 0;
    w->phase = ST_INSTANTIATED;
    memcpy(w->guid, build_guid, GUID_SIZE);
    /* pythonfmu gets the checked, decoded path: it only strips "file://" and decodes "%20". */
    w->inner = py.Instantiate(name, type, guid, resources, &w->mine, visible, fmi2True);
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

static SavedState *own_state(Instance *w, fmi2FMUstate state) {
    SavedState *saved = (SavedState *)state;
    if (!saved || saved->magic != STATE_MAGIC || !saved->inner) return NULL;
    return memcmp(saved->guid, w->guid, GUID_SIZE) == 0 ? saved : NULL;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER(GetFMUstate);
    NEED(state, "fmi2GetFMUstate");
    SavedState *saved = (SavedState *)*state;
    if (saved && (saved->magic != STATE_MAGIC || saved->owner != w)) {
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
        saved = (SavedState *)calloc(1, sizeof *saved);
        if (!saved) {
            py.FreeFMUstate(w->inner, &inner);
            return fmi2Error;
        }
        saved->magic = STATE_MAGIC;
    } else if (saved->inner) { /* overwrite the given state, only once the new one exists */
        py.FreeFMUstate(w->inner, &saved->inner);
    }
    saved->inner = inner;
    saved->phase = (uint32_t)w->phase;
    saved->time = w->time;
    saved->owner = w;
    memcpy(saved->guid, w->guid, GUID_SIZE);
    *state = saved;
    return s;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    ENTER(SetFMUstate);
    SavedState *saved = own_state(w, state);
    if (!saved) {
        logf_(w, fmi2Error, "fmi2SetFMUstate: not a state of this FMU (build %s); the instance "
              "is unchanged", w->guid);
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
    SavedState *saved = (SavedState *)*state;
    /* Freeing another instance's state would hand its Python object to the wrong slave. */
    if (saved->magic != STATE_MAGIC || saved->owner != w) {
        logf_(w, fmi2Error, "fmi2FreeFMUstate: not a state of this instance (it was made by "
              "another instance or FMU); nothing was freed");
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
    SavedState *saved = own_state(w, state);
    if (!saved) {
        logf_(w, fmi2Error, "fmi2SerializedFMUstateSize: not a state of this FMU");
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

static int one_phase(uint32_t phase) {
    return phase != 0 && (phase & (phase - 1)) == 0 && (phase & ~(uint32_t)ST_ANY) == 0;
}

/* The GUID field holds exactly this build's GUID, NUL-padded: no byte of it is ignored. */
static int guid_field_is(const char field[GUID_SIZE], const char *guid) {
    return memcmp(field, guid, GUID_SIZE) == 0;
}

/* A JSON number followed by ',' into *value, whatever the host's LC_NUMERIC (strtod reads the
 * locale's decimal point, which a host may have made ',' or a multi-byte character such as
 * U+066B). Returns 0, or -1. */
static int json_number(const char *text, double *value) {
    size_t n = strspn(text, "+-0123456789.eE");
    if (n == 0 || n >= 64 || text[n] != ',') return -1;
    const struct lconv *conv = localeconv();
    const char *point = conv && conv->decimal_point && conv->decimal_point[0]
                            ? conv->decimal_point : ".";
    size_t point_size = strlen(point);
    char number[64 + 16];
    size_t m = 0;
    for (size_t i = 0; i < n; i++) {
        const char *piece = text[i] == '.' ? point : text + i;
        size_t piece_size = text[i] == '.' ? point_size : 1;
        if (m + piece_size >= sizeof number) return -1;
        memcpy(number + m, piece, piece_size);
        m += piece_size;
    }
    number[m] = 0;
    char *after = NULL;
    *value = strtod(number, &after);
    return after == number + m ? 0 : -1;
}

/* The phase and time the payload itself records, from its fixed opening
 * {"phase": "<name>", "time": <number>, (the slave writes these keys first and refuses a
 * payload that repeats a key). Returns 0 and fills both, or -1. */
static int payload_phase_time(const fmi2Byte *payload, size_t size, uint32_t *phase,
                              double *time) {
    static const char open[] = "{\"phase\": \"", mid[] = "\", \"time\": ";
    char text[128];
    size_t n = size < sizeof text - 1 ? size : sizeof text - 1;
    memcpy(text, payload, n);
    text[n] = 0;
    if (strncmp(text, open, sizeof open - 1) != 0) return -1;
    const char *name = text + sizeof open - 1;
    const char *end = strchr(name, '"');
    if (!end) return -1;
    *phase = 0;
    for (uint32_t p = 1; p & ST_ANY; p <<= 1) {
        const char *known = phase_name((Phase)p);
        if (strlen(known) == (size_t)(end - name) && strncmp(known, name, end - name) == 0)
            *phase = p;
    }
    if (!*phase || strncmp(end, mid, sizeof mid - 1) != 0) return -1;
    return json_number(end + sizeof mid - 1, time);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte data[], size_t size,
                                   fmi2FMUstate *state) {
    ENTER(DeSerializeFMUstate);
    NEED(state, "fmi2DeSerializeFMUstate");
    SavedState *given = (SavedState *)*state; /* replaced, as fmi2GetFMUstate replaces it */
    if (given && (given->magic != STATE_MAGIC || given->owner != w)) {
        logf_(w, fmi2Error, "fmi2DeSerializeFMUstate: *FMUstate is not a state of this "
              "instance (free it with its own instance, or pass NULL); nothing was restored");
        return fmi2Error;
    }
    StateHeader header;
    const char *problem = NULL;
    uint32_t payload_phase = 0;
    double payload_time = 0.0;
    if (!data || size < sizeof header) {
        problem = "too short to be a state of this FMU";
    } else {
        memcpy(&header, data, sizeof header);
        if (header.magic != STATE_MAGIC) problem = "not a serialized state of this FMU";
        else if (header.format != STATE_FORMAT) problem = "a state of another format version";
        else if (header.payload_size != size - sizeof header)
            problem = "truncated or padded (its length does not match)";
        else if (header.checksum != state_checksum(&header, data + sizeof header))
            problem = "altered (its checksum does not match)";
        else if (!guid_field_is(header.guid, w->guid))
            problem = "a state of another build of this FMU (another GUID)";
        else if (header.reserved != 0 || !one_phase(header.phase) || !isfinite(header.time))
            problem = "inconsistent (state or time)";
        else if (payload_phase_time(data + sizeof header, (size_t)header.payload_size,
                                    &payload_phase, &payload_time) != 0 ||
                 payload_phase != header.phase || payload_time != header.time)
            problem = "inconsistent (the header's state or time is not the payload's)";
    }
    if (problem) {
        logf_(w, fmi2Error, "fmi2DeSerializeFMUstate: the bytes are %s; nothing was restored",
              problem);
        return fmi2Error;
    }
    SavedState *saved = (SavedState *)calloc(1, sizeof *saved);
    if (!saved) return fmi2Error;
    saved->magic = STATE_MAGIC;
    saved->phase = header.phase;
    saved->time = header.time;
    saved->owner = w;
    memcpy(saved->guid, w->guid, GUID_SIZE);
    fmi2Status s = finish(w, py.DeSerializeFMUstate(w->inner, data + sizeof header,
                                                    (size_t)header.payload_size, &saved->inner));
    if (s > fmi2Warning || !saved->inner) {
        if (saved->inner) py.FreeFMUstate(w->inner, &saved->inner);
        free(saved);
        return s > fmi2Warning ? s : fmi2Error;
    }
    if (given) fmi2FreeFMUstate(c, state);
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

fmi2Status fmi2CancelStep(fmi2Component c) {
    ENTER(CancelStep); /* refused in every state: fmi2DoStep never returns fmi2Pending */
    return fmi2Error;
}

/* fmi2Get*Status (FMI 2.0 section 4.2.3): fmi2DoStep is synchronous and never returns
 * fmi2Pending, so fmi2DoStepStatus and fmi2PendingStatus have nothing to report (fmi2Discard);
 * fmi2LastSuccessfulTime is the end of the last completed step (the FMU's time), and
 * fmi2Terminated is false: after a discarded step the FMU does not ask to end the simulation
 * (a master may restore a state and retry). Other kinds do not exist for a type: fmi2Discard. */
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
