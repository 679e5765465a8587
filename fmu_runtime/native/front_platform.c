/* The native front's platform layer: loading libraries, finding symbols, this binary's own
 * file, and the resource location as a local path (front.h). Linux uses dlopen/dladdr;
 * Windows (MinGW-w64), LoadLibrary and GetModuleHandleEx. */
#define _GNU_SOURCE

#include <ctype.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "front.h"

#ifdef _WIN32
Library library_open(const char *path, int global) {
    (void)global; /* a DLL's exports are found by GetProcAddress, never through a namespace */
    /* The altered search path finds the library's own dependencies in its folder. */
    return LoadLibraryExA(path, NULL, LOAD_WITH_ALTERED_SEARCH_PATH);
}

void *library_symbol(Library library, const char *symbol) {
    return (void *)GetProcAddress(library, symbol);
}

const char *library_error(void) {
    static char text[64];
    snprintf(text, sizeof text, "Windows error %lu", (unsigned long)GetLastError());
    return text;
}

/* The first module of the process that exports `symbol`, as dlsym(RTLD_DEFAULT) on Linux. */
void *process_symbol(const char *symbol) {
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

int own_path(char *out, size_t size) {
    HMODULE self;
    if (!GetModuleHandleExA(GET_MODULE_HANDLE_EX_FLAG_FROM_ADDRESS |
                            GET_MODULE_HANDLE_EX_FLAG_UNCHANGED_REFCOUNT,
                            (LPCSTR)(void *)&own_path, &self)) return -1;
    DWORD n = GetModuleFileNameA(self, out, (DWORD)size);
    return n == 0 || n >= size ? -1 : 0;
}

/* The start of an absolute local path ("C:/x" or "C:\\x", also as "/C:/x" from file:///C:/x),
 * or NULL. */
const char *local_absolute(const char *p) {
    if (p[0] == '/') p++;
    int drive = isalpha((unsigned char)p[0]) && p[1] == ':' && (p[2] == '/' || p[2] == '\\');
    return drive ? p : NULL;
}

/* pythonfmu's DLL imports python3.dll (the stable ABI), which forwards to the loaded
 * pythonXY.dll: load it from that DLL's folder, so that the import resolves to it. */
int prepare_pythonfmu_imports(void) {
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
void release_at_exit(void (*release)(void)) { (void)release; }
#else
Library library_open(const char *path, int global) {
    return dlopen(path, RTLD_NOW | (global ? RTLD_GLOBAL : RTLD_LOCAL));
}

void *library_symbol(Library library, const char *symbol) {
    return dlsym(library, symbol);
}

const char *library_error(void) { return dlerror(); }

void *process_symbol(const char *symbol) { return dlsym(RTLD_DEFAULT, symbol); }

int own_path(char *out, size_t size) {
    Dl_info info;
    if (!dladdr((void *)&own_path, &info) || !info.dli_fname) return -1;
    return snprintf(out, size, "%s", info.dli_fname) < (int)size ? 0 : -1;
}

/* The start of an absolute local path, or NULL. */
const char *local_absolute(const char *p) { return *p == '/' ? p : NULL; }

/* The libpython loaded with RTLD_GLOBAL satisfies pythonfmu's library. */
int prepare_pythonfmu_imports(void) { return 0; }

void release_at_exit(void (*release)(void)) { atexit(release); }
#endif

/* The file name part of a path. */
const char *base_name(const char *path) {
    const char *base = path;
    for (const char *p = path; *p; p++)
        if (strchr(PATH_SEPARATORS, *p)) base = p + 1;
    return base;
}

/* fmuResourceLocation as a local directory: file:///abs, file://localhost/abs, file:/abs or a
 * plain absolute path, percent-decoded. Anything else (another host, http://, a relative path)
 * is refused: the resources must be readable files on this machine. */
const char *resource_path(const char *uri, char *out, size_t size) {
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

