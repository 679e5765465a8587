/* What the plain C hosts of the tests need to load an FMU's binary on Linux (dlopen) or, built
 * with MinGW-w64 and run under wine, on Windows (LoadLibrary); FMI_PLATFORM_2 and _3 are the
 * binaries/ folder names of FMI 2.0 and 3.0. */
#ifndef SMARTPLATE_TEST_HOST_PLATFORM_H
#define SMARTPLATE_TEST_HOST_PLATFORM_H

#ifdef _WIN32
#include <windows.h>
#define FMI_PLATFORM_2 "win64"
#define FMI_PLATFORM_3 "x86_64-windows"
#define SUFFIX ".dll"
#define open_library(path) ((void *)LoadLibraryA(path))
#define library_symbol(lib, name) ((void *)GetProcAddress((HMODULE)(lib), name))
#define library_error() "LoadLibrary failed"
#else
#include <dlfcn.h>
#define FMI_PLATFORM_2 "linux64"
#define FMI_PLATFORM_3 "x86_64-linux"
#define SUFFIX ".so"
#define open_library(path) dlopen(path, RTLD_NOW | RTLD_LOCAL)
#define library_symbol(lib, name) dlsym(lib, name)
#define library_error() dlerror()
#endif

#endif
