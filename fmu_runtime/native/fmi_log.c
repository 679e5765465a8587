/* Logging of an FMU instance; see fmi_log.h. */
#define _GNU_SOURCE
#include "fmi_log.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static char *copy_text(const char *text) {
    size_t size = strlen(text) + 1;
    char *copy = (char *)malloc(size);
    if (copy) memcpy(copy, text, size);
    return copy;
}

int log_open(LogSink *sink, log_writer *write, void *env, const char *name, int on) {
    memset(sink, 0, sizeof *sink);
    sink->write = write;
    sink->env = env;
    sink->name = copy_text(name ? name : "");
    sink->logging_on = on ? 1 : 0;
    return sink->name ? 0 : -1;
}

static void clear_categories(LogSink *sink) {
    for (size_t k = 0; k < sink->n_categories; k++) free(sink->categories[k]);
    free(sink->categories);
    sink->categories = NULL;
    sink->n_categories = 0;
}

void log_close(LogSink *sink) {
    clear_categories(sink);
    free(sink->name);
    sink->name = NULL;
}

int log_configure(LogSink *sink, int on, size_t n, const char *const categories[]) {
    clear_categories(sink);
    sink->logging_on = on ? 1 : 0;
    if (n == 0) return 0;
    sink->categories = (char **)calloc(n, sizeof(char *));
    if (!sink->categories) {
        sink->logging_on = 0;
        return -1;
    }
    sink->n_categories = n;
    for (size_t k = 0; k < n; k++) {
        sink->categories[k] = copy_text(categories[k] ? categories[k] : "");
        if (!sink->categories[k]) {
            clear_categories(sink);
            sink->logging_on = 0;
            return -1;
        }
    }
    return 0;
}

static int category_enabled(const LogSink *sink, const char *category) {
    if (!sink->logging_on) return 0;
    if (sink->n_categories == 0) return 1;
    for (size_t k = 0; k < sink->n_categories; k++) {
        if (strcmp(sink->categories[k], "logAll") == 0) return 1;
        if (category && strcmp(sink->categories[k], category) == 0) return 1;
    }
    return 0;
}

void log_emit(const LogSink *sink, int status, const char *category, const char *text) {
    if (!sink->write) return;
    if (status < LOG_WARNING && !category_enabled(sink, category)) return;
    sink->write(sink->env, sink->name, status, category ? category : "logAll", text);
}

void log_status(const LogSink *sink, int status, const char *fmt, ...) {
    char buf[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    const char *category = status == LOG_ERROR ? "logStatusError"
                         : status == LOG_WARNING ? "logStatusWarning"
                         : status == LOG_DISCARD ? "logStatusDiscard"
                         : status == LOG_FATAL ? "logStatusFatal" : "logAll";
    log_emit(sink, status, category, buf);
}
