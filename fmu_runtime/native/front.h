/* What the files of the native front share: fmu_front.c (the FMI 2.0 face: state machine,
 * logging, the calls), front_platform.c (loading libraries, this binary's file, the resource
 * location), front_python.c (the FMU's resources, the Python runtime and pythonfmu's library)
 * and front_state.c (the serialized state's header and checks). Everything declared here is
 * internal to the binary (hidden on ELF platforms, so that no host library can interpose it). */
#ifndef SMARTPLATE_FRONT_H
#define SMARTPLATE_FRONT_H

#include <stddef.h>
#include <stdint.h>

#include "fmi2Functions.h"
#include "fmi2_log.h"
#include "state_blob.h"

/* ---- platform ------------------------------------------------------------------------------ */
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
#else
#include <dlfcn.h>
#include <unistd.h>
#define BINARY_SUFFIX ".so"
#define PATH_SEPARATORS "/"
typedef void *Library;
#endif

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

Library library_open(const char *path, int global);
void *library_symbol(Library library, const char *symbol);
const char *library_error(void);
/* The first module of the process that exports `symbol` (dlsym(RTLD_DEFAULT) on Linux). */
void *process_symbol(const char *symbol);
/* This binary's own file. */
int own_path(char *out, size_t size);
/* The start of an absolute local path, or NULL. */
const char *local_absolute(const char *p);
/* Whatever pythonfmu's library needs loaded before it (Windows: python3.dll). */
int prepare_pythonfmu_imports(void);
/* Run `release` at process exit where the loader's order needs it (Linux). */
void release_at_exit(void (*release)(void));
/* The file name part of a path. */
const char *base_name(const char *path);
/* fmuResourceLocation as a local directory into out; a message, or NULL. */
const char *resource_path(const char *uri, char *out, size_t size);

#include "fmi2_states.h"

/* ---- the Python runtime and pythonfmu's library (front_python.c) ------------------------- */

/* The FMI functions forwarded to pythonfmu's library (fmi2<name>, of type fmi2<name>TYPE). */
#define FORWARDED(X)                                                                        \
    X(Instantiate) X(FreeInstance) X(SetupExperiment) X(EnterInitializationMode)            \
    X(ExitInitializationMode) X(Terminate) X(Reset)                                         \
    X(GetReal) X(GetInteger) X(GetBoolean) X(GetString)                                     \
    X(SetReal) X(SetInteger) X(SetBoolean) X(SetString)                                     \
    X(GetFMUstate) X(SetFMUstate) X(FreeFMUstate)                                           \
    X(SerializedFMUstateSize) X(SerializeFMUstate) X(DeSerializeFMUstate)                   \
    X(DoStep)

typedef struct {
    Library handle;
#define FIELD(name) fmi2##name##TYPE *name;
    FORWARDED(FIELD)
#undef FIELD
} PythonFmu;

extern PythonFmu py; /* loaded once per process (load_pythonfmu) */

/* Whether `resources` and `guid` belong to this FMU (the build's GUID into build_guid): a
 * message in why, or NULL. */
const char *check_fmu(const char *resources, const char *guid, char *why, size_t size,
                      char *build_guid);
/* The Python C API in the process, initialized or ready to be: 0, or -1 (logged). */
int ensure_python(const char *resources, const fmi2CallbackFunctions *f, fmi2String name);
/* pythonfmu's library beside this binary, its functions in `py`: 0, or -1 (logged). */
int load_pythonfmu(const fmi2CallbackFunctions *f, fmi2String name);

/* ---- serialized states (front_state.c; the header: state_blob.h) ------------------------- */

/* The Python FMUs' payload is the slave's exact JSON, which begins
 * {"phase": "<name>", "time": <repr>, ...; the header's phase and time must be the payload's. */
#define STATE_FORMAT 2u

/* The phase and time the payload itself records: 0 and both filled, or -1. */
int payload_phase_time(const fmi2Byte *payload, size_t size, uint32_t *phase, double *time);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif
