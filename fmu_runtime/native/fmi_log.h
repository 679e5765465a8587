/* Logging of an FMU instance, shared by every face (the Python-backed front fmu_front.c, the
 * standalone models' FMI 2.0 and FMI 3.0 faces): messages of status Warning and worse always
 * reach the host's logger; others only with logging on, filtered by the categories given to
 * fmi2SetDebugLogging / fmi3SetDebugLogging. The statuses are FMI's (OK 0, Warning 1,
 * Discard 2, Error 3, Fatal 4: the same numbers in FMI 2.0 and 3.0); a face supplies the
 * writer that hands a message to its host's callback. */
#ifndef SMARTPLATE_FMI_LOG_H
#define SMARTPLATE_FMI_LOG_H

#include <stddef.h>

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

#define LOG_OK 0
#define LOG_WARNING 1
#define LOG_DISCARD 2
#define LOG_ERROR 3
#define LOG_FATAL 4

/* Hands one plain message to the host (env: the face's callbacks). */
typedef void log_writer(void *env, const char *instance, int status, const char *category,
                        const char *text);

typedef struct {
    log_writer *write;
    void *env;
    char *name; /* the instance name, owned */
    int logging_on;
    size_t n_categories;
    char **categories;
} LogSink;

/* A sink writing through `write(env, ...)` for the instance `name` (copied): 0, or -1. */
int log_open(LogSink *sink, log_writer *write, void *env, const char *name, int on);
void log_close(LogSink *sink);
/* The debug-logging call's arguments: 0, or -1 out of memory (logging then off). */
int log_configure(LogSink *sink, int on, size_t n, const char *const categories[]);
/* One message of `status` in `category` (NULL: logAll). */
void log_emit(const LogSink *sink, int status, const char *category, const char *text);
/* A printf-formatted message in the category of its status (logStatusError, ...). */
void log_status(const LogSink *sink, int status, const char *fmt, ...)
#if defined(__MINGW32__)
    __attribute__((format(gnu_printf, 3, 4))) /* (C99 formats: __USE_MINGW_ANSI_STDIO) */
#elif defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif
