/* The FMI 2.0 faces' side of fmi_log.h: their host's logger as a LogSink writer, and a message
 * to it before an instance exists. */
#ifndef SMARTPLATE_FMI2_LOG_H
#define SMARTPLATE_FMI2_LOG_H

#include "fmi2Functions.h"
#include "fmi_log.h"

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

/* env: the instance's copy of the host's fmi2CallbackFunctions. */
void fmi2_log_writer(void *env, const char *instance, int status, const char *category,
                     const char *text);
/* An error message to the host's logger before an instance exists. */
void log_host(const fmi2CallbackFunctions *f, fmi2String name, const char *fmt, ...);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif
