/* The native front's Python runtime: the FMU's resources checked before Python sees them,
 * the Python C API loaded and pointed at the build environment's interpreter where the host
 * has none, and pythonfmu's library beside this binary, whose functions the FMI 2.0 face
 * forwards to (front.h). */
#define _GNU_SOURCE

#include <ctype.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <wchar.h>

#include "front.h"

#ifdef _WIN32
/* The interpreter's pythonXY.dll and version; cmd.exe strips the outer quotes. */
#define SHELL_QUOTE '"'
#define PYTHON_QUERY                                                                        \
    "\"\"%s\" -c \"import sys, os, numpy, scipy, threadpoolctl; v = sys.version_info; "      \
    "print(os.path.join(sys.base_prefix, f'python{v[0]}{v[1]}.dll'), f'{v[0]}.{v[1]}', "     \
    "sep=chr(9))\" 2>NUL\""
#else
/* The interpreter's shared libpython and version. */
#define SHELL_QUOTE '\''
#define PYTHON_QUERY                                                                        \
    "'%s' -c 'import sys, os, sysconfig, numpy, scipy, threadpoolctl; "                      \
    "print(os.path.join(sysconfig.get_config_var(\"LIBDIR\") or \"\", "                       \
    "sysconfig.get_config_var(\"INSTSONAME\") or \"\"), "                                    \
    "\"%%d.%%d\" %% sys.version_info[:2], sep=\"\\t\")' 2>/dev/null"
#endif

PythonFmu py;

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
const char *check_fmu(const char *resources, const char *guid, char *why, size_t size,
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

int ensure_python(const char *resources, const fmi2CallbackFunctions *f, fmi2String name) {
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

int load_pythonfmu(const fmi2CallbackFunctions *f, fmi2String name) {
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
