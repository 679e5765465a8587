/* The Python FMUs' serialized states: the payload's own phase and time, which must be the
 * header's (state_blob.h describes the header and its checks). */
#define _GNU_SOURCE

#include <locale.h>
#include <stdlib.h>
#include <string.h>

#include "front.h"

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
int payload_phase_time(const fmi2Byte *payload, size_t size, uint32_t *phase, double *time) {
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
