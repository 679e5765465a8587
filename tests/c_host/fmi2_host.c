/*
 * Minimal FMI 2.0 Co-Simulation host in plain C, for tests: loads an unzipped FMU's
 * binaries/linux64/<id>.so (or, built with MinGW-w64 and run under wine, its
 * binaries/win64/<id>.dll), sets Real values given as vr=value, steps, prints outputs.
 *
 *   fmi2_host <unzipped dir> <model id> <guid> <step> <n steps> <out vr,vr,..> [vr=value ...]
 *
 * Prints one line "t v1 v2 ..." per step (%.17g) and exits non-zero on any failed call.
 */
#include "host_platform.h"
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "[%s|%d|%s] ", name, (int)status, category);
    vfprintf(stderr, message, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

#define SYM(type, name)                                                     \
    type *name = (type *)library_symbol(lib, #name);                                 \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }

#define CALL(expr)                                                          \
    do {                                                                    \
        fmi2Status s_ = (expr);                                             \
        if (s_ > fmi2Warning) { fprintf(stderr, "%s -> %d\n", #expr, (int)s_); return 3; } \
    } while (0)

int main(int argc, char **argv) {
    if (argc < 7) {
        fprintf(stderr, "usage: %s dir model_id guid step n_steps out_vrs [vr=value...]\n",
                argv[0]);
        return 1;
    }
    const char *dir = argv[1], *id = argv[2], *guid = argv[3];
    double h = atof(argv[4]);
    int n = atoi(argv[5]);
    char path[4096], resources[4096];
    snprintf(path, sizeof path, "%s/binaries/" FMI_PLATFORM_2 "/%s" SUFFIX, dir, id);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    void *lib = open_library(path);
    if (!lib) { fprintf(stderr, "loading %s: %s\n", path, library_error()); return 2; }
    SYM(fmi2InstantiateTYPE, fmi2Instantiate);
    SYM(fmi2SetupExperimentTYPE, fmi2SetupExperiment);
    SYM(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode);
    SYM(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode);
    SYM(fmi2SetRealTYPE, fmi2SetReal);
    SYM(fmi2GetRealTYPE, fmi2GetReal);
    SYM(fmi2DoStepTYPE, fmi2DoStep);
    SYM(fmi2TerminateTYPE, fmi2Terminate);
    SYM(fmi2FreeInstanceTYPE, fmi2FreeInstance);

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("host", fmi2CoSimulation, guid, resources, &cb,
                                      fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 3; }

    fmi2ValueReference out[64];
    size_t n_out = 0;
    for (char *tok = strtok(argv[6], ","); tok && n_out < 64; tok = strtok(NULL, ","))
        out[n_out++] = (fmi2ValueReference)atoi(tok);

    CALL(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CALL(fmi2EnterInitializationMode(c));
    for (int k = 7; k < argc; k++) {
        fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[k]);
        const char *eq = strchr(argv[k], '=');
        if (!eq) { fprintf(stderr, "bad argument %s\n", argv[k]); return 1; }
        fmi2Real v = atof(eq + 1);
        CALL(fmi2SetReal(c, &vr, 1, &v));
    }
    CALL(fmi2ExitInitializationMode(c));
    fmi2Real values[64];
    for (int k = 0; k < n; k++) {
        CALL(fmi2DoStep(c, k * h, h, fmi2True));
        CALL(fmi2GetReal(c, out, n_out, values));
        printf("%.17g", (k + 1) * h);
        for (size_t j = 0; j < n_out; j++) printf(" %.17g", values[j]);
        printf("\n");
    }
    CALL(fmi2Terminate(c));
    fmi2FreeInstance(c);
    return 0;
}
