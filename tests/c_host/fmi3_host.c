/*
 * Minimal FMI 3.0 Co-Simulation host in plain C, for tests: loads an unzipped FMU's
 * binaries/x86_64-linux/<id>.so (or, built with MinGW-w64 and run under wine, its
 * binaries/x86_64-windows/<id>.dll), sets Float64 values given as vr=value (an array's
 * reference: vr=value,value,...), steps, prints Float64 outputs (an array's reference as
 * vr:count).
 *
 *   fmi3_host <unzipped dir> <model id> <token> <step> <n steps> <out vr[:count],..>
 *             [vr=value[,value...] ...]
 *
 * Prints one line "t v1 v2 ..." per step (%.17g) and exits non-zero on any failed call.
 */
#include "host_platform.h"
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message) {
    (void)env;
    fprintf(stderr, "[%d|%s] %s\n", (int)status, category, message);
}

#define SYM(type, name)                                                     \
    type *name = (type *)library_symbol(lib, #name);                        \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }

#define CALL(expr)                                                          \
    do {                                                                    \
        fmi3Status s_ = (expr);                                             \
        if (s_ > fmi3Warning) { fprintf(stderr, "%s -> %d\n", #expr, (int)s_); return 3; } \
    } while (0)

int main(int argc, char **argv) {
    if (argc < 7) {
        fprintf(stderr, "usage: %s dir model_id token step n_steps out_vrs "
                "[vr=value[,value...]...]\n(out_vrs: vr or vr:count, comma-separated; an "
                "array's reference takes all its values)\n", argv[0]);
        return 1;
    }
    const char *dir = argv[1], *id = argv[2], *token = argv[3];
    double h = atof(argv[4]);
    int n = atoi(argv[5]);
    char path[4096], resources[4096];
    snprintf(path, sizeof path, "%s/binaries/" FMI_PLATFORM_3 "/%s" SUFFIX, dir, id);
    snprintf(resources, sizeof resources, "%s/resources/", dir);
    void *lib = open_library(path);
    if (!lib) { fprintf(stderr, "loading %s: %s\n", path, library_error()); return 2; }
    SYM(fmi3InstantiateCoSimulationTYPE, fmi3InstantiateCoSimulation);
    SYM(fmi3EnterInitializationModeTYPE, fmi3EnterInitializationMode);
    SYM(fmi3ExitInitializationModeTYPE, fmi3ExitInitializationMode);
    SYM(fmi3SetFloat64TYPE, fmi3SetFloat64);
    SYM(fmi3GetFloat64TYPE, fmi3GetFloat64);
    SYM(fmi3DoStepTYPE, fmi3DoStep);
    SYM(fmi3TerminateTYPE, fmi3Terminate);
    SYM(fmi3FreeInstanceTYPE, fmi3FreeInstance);

    fmi3Instance c = fmi3InstantiateCoSimulation("host", token, resources, fmi3False, fmi3False,
                                                 fmi3False, fmi3False, NULL, 0, NULL, logger,
                                                 NULL);
    if (!c) { fprintf(stderr, "fmi3InstantiateCoSimulation failed\n"); return 3; }

    fmi3ValueReference out[64];
    size_t n_out = 0, n_values = 0;
    for (char *tok = strtok(argv[6], ","); tok && n_out < 64; tok = strtok(NULL, ",")) {
        const char *colon = strchr(tok, ':');
        n_values += colon ? (size_t)atoi(colon + 1) : 1;
        out[n_out++] = (fmi3ValueReference)atoi(tok);
    }
    if (n_values > 64) { fprintf(stderr, "at most 64 output values\n"); return 1; }

    CALL(fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    for (int k = 7; k < argc; k++) {
        fmi3ValueReference vr = (fmi3ValueReference)atoi(argv[k]);
        const char *eq = strchr(argv[k], '=');
        if (!eq) { fprintf(stderr, "bad argument %s\n", argv[k]); return 1; }
        fmi3Float64 given[64];
        size_t count = 0;
        for (const char *s = eq + 1; count < 64; s++) { /* value[,value...]: a whole array */
            char *end;
            given[count++] = strtod(s, &end);
            if (*end != ',') break;
            s = end;
        }
        CALL(fmi3SetFloat64(c, &vr, 1, given, count));
    }
    CALL(fmi3ExitInitializationMode(c));
    fmi3Float64 values[64];
    for (int k = 0; k < n; k++) {
        fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
        fmi3Float64 last = 0.0;
        CALL(fmi3DoStep(c, k * h, h, fmi3True, &event, &terminate, &early, &last));
        CALL(fmi3GetFloat64(c, out, n_out, values, n_values));
        printf("%.17g", last);
        for (size_t j = 0; j < n_values; j++) printf(" %.17g", values[j]);
        printf("\n");
    }
    CALL(fmi3Terminate(c));
    fmi3FreeInstance(c);
    return 0;
}
