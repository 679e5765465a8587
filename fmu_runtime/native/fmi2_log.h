/* Logging of an FMI 2.0 instance, shared by the Python-backed front (fmu_front.c) and the
 * standalone models' face (fmi2_model_face.c): messages of status Warning and worse always
 * reach the host's logger; others only with logging on, filtered by the categories given to
 * fmi2SetDebugLogging. */
#ifndef SMARTPLATE_FMI2_LOG_H
#define SMARTPLATE_FMI2_LOG_H

#include <stddef.h>

#include "fmi2Functions.h"

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

typedef struct {
    fmi2CallbackFunctions host;
    char *name; /* the instance name, owned */
    int logging_on;
    size_t n_categories;
    char **categories;
} LogSink;

/* A sink for the host's callbacks and instance name (copied): 0, or -1 out of memory. */
int log_open(LogSink *sink, const fmi2CallbackFunctions *host, const char *name, int on);
void log_close(LogSink *sink);
/* fmi2SetDebugLogging's arguments: 0, or -1 out of memory (logging then off). */
int log_configure(LogSink *sink, int on, size_t n, const fmi2String categories[]);
/* One message of `status` in `category` (NULL: logAll), passed to the host as a plain "%s". */
void log_emit(const LogSink *sink, fmi2Status status, const char *category, const char *text);
/* A printf-formatted message in the category of its status (logStatusError, ...). */
void log_status(const LogSink *sink, fmi2Status status, const char *fmt, ...)
#if defined(__MINGW32__)
    __attribute__((format(gnu_printf, 3, 4))) /* (C99 formats: __USE_MINGW_ANSI_STDIO) */
#elif defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;
/* An error message to the host's logger before an instance exists. */
void log_host(const fmi2CallbackFunctions *f, fmi2String name, const char *fmt, ...);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif
