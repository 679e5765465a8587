/* The FMI 2.0 faces' logging writer; see fmi2_log.h. */
#include "fmi2_log.h"

#include <stdarg.h>
#include <stdio.h>

void fmi2_log_writer(void *env, const char *instance, int status, const char *category,
                     const char *text) {
    const fmi2CallbackFunctions *host = (const fmi2CallbackFunctions *)env;
    if (host && host->logger)
        host->logger(host->componentEnvironment, instance, (fmi2Status)status, category, "%s",
                     text);
}

void log_host(const fmi2CallbackFunctions *f, fmi2String name, const char *fmt, ...) {
    if (!f || !f->logger) return;
    char buf[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    f->logger(f->componentEnvironment, name, fmi2Error, "logStatusError", "%s", buf);
}
