/*
 * Minimal FMI 2.0 co-simulation master in plain C, for tests: a plate FMU and a controller FMU
 * from their unzipped folders, Gauss-Seidel (controller, then plate), fixed step.
 *
 *   fmi2_closed_loop <plate dir> <plate id> <plate guid> <ctrl dir> <ctrl id> <ctrl guid>
 *                    <step> <n steps> <P> <plate v_sens vrs> <ctrl v_sens vrs>
 *                    <ctrl v_act vrs> <plate v_act vrs> <plate out vrs> [p|c:vr=value ...]
 *
 * vr lists are comma-separated; prints "t out1 out2 ..." per step (%.17g). Built with
 * MinGW-w64 (and run under wine) it loads the FMUs' binaries/win64/<id>.dll instead.
 */
#include "host_platform.h"
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

typedef struct {
    void *lib;
    fmi2Component c;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
} Fmu;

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

static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static int load(Fmu *f, const char *dir, const char *id, const char *guid, const char *name) {
    char path[4096], resources[4096];
    snprintf(path, sizeof path, "%s/binaries/" FMI_PLATFORM_2 "/%s" SUFFIX, dir, id);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    f->lib = open_library(path);
    if (!f->lib) { fprintf(stderr, "loading %s: %s\n", path, library_error()); return -1; }
#define SYM(field, symbol)                                                        \
    *(void **)(&f->field) = library_symbol(f->lib, symbol);                                \
    if (!f->field) { fprintf(stderr, "missing %s\n", symbol); return -1; }
    fmi2InstantiateTYPE *instantiate;
    *(void **)(&instantiate) = library_symbol(f->lib, "fmi2Instantiate");
    if (!instantiate) return -1;
    SYM(setup, "fmi2SetupExperiment");
    SYM(enter, "fmi2EnterInitializationMode");
    SYM(exit_init, "fmi2ExitInitializationMode");
    SYM(set_real, "fmi2SetReal");
    SYM(get_real, "fmi2GetReal");
    SYM(do_step, "fmi2DoStep");
    SYM(terminate, "fmi2Terminate");
    SYM(free_instance, "fmi2FreeInstance");
    f->c = instantiate(name, fmi2CoSimulation, guid, resources, &callbacks, fmi2False,
                       fmi2False);
    return f->c ? 0 : -1;
}

static size_t parse_vrs(char *text, fmi2ValueReference *out, size_t max) {
    size_t n = 0;
    for (char *tok = strtok(text, ","); tok && n < max; tok = strtok(NULL, ","))
        out[n++] = (fmi2ValueReference)atoi(tok);
    return n;
}

#define CALL(expr)                                                                 \
    do {                                                                           \
        fmi2Status s_ = (expr);                                                    \
        if (s_ > fmi2Warning) { fprintf(stderr, "%s -> %d\n", #expr, (int)s_); return 3; } \
    } while (0)

int main(int argc, char **argv) {
    if (argc < 15) {
        fprintf(stderr, "usage: see the comment at the top of fmi2_closed_loop.c\n");
        return 1;
    }
    Fmu plate, ctrl;
    if (load(&plate, argv[1], argv[2], argv[3], "plate") || load(&ctrl, argv[4], argv[5],
                                                                 argv[6], "ctrl"))
        return 2;
    double h = atof(argv[7]);
    int steps = atoi(argv[8]);
    size_t p = (size_t)atoi(argv[9]);
    fmi2ValueReference plate_sens[32], ctrl_sens[32], ctrl_act[32], plate_act[32], out[64];
    parse_vrs(argv[10], plate_sens, 32);
    parse_vrs(argv[11], ctrl_sens, 32);
    parse_vrs(argv[12], ctrl_act, 32);
    parse_vrs(argv[13], plate_act, 32);
    size_t n_out = parse_vrs(argv[14], out, 64);

    CALL(plate.setup(plate.c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CALL(ctrl.setup(ctrl.c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CALL(plate.enter(plate.c));
    CALL(ctrl.enter(ctrl.c));
    for (int k = 15; k < argc; k++) {  /* p:vr=value or c:vr=value */
        Fmu *f = argv[k][0] == 'p' ? &plate : &ctrl;
        fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[k] + 2);
        fmi2Real v = atof(strchr(argv[k], '=') + 1);
        CALL(f->set_real(f->c, &vr, 1, &v));
    }
    CALL(plate.exit_init(plate.c));
    CALL(ctrl.exit_init(ctrl.c));
    fmi2Real buf[32], values[64];
    for (int k = 0; k < steps; k++) {
        double t = k * h;
        CALL(plate.get_real(plate.c, plate_sens, p, buf));
        CALL(ctrl.set_real(ctrl.c, ctrl_sens, p, buf));
        CALL(ctrl.do_step(ctrl.c, t, h, fmi2True));
        CALL(ctrl.get_real(ctrl.c, ctrl_act, p, buf));
        CALL(plate.set_real(plate.c, plate_act, p, buf));
        CALL(plate.do_step(plate.c, t, h, fmi2True));
        CALL(plate.get_real(plate.c, out, n_out, values));
        printf("%.17g", (k + 1) * h);
        for (size_t j = 0; j < n_out; j++) printf(" %.17g", values[j]);
        printf("\n");
    }
    CALL(ctrl.terminate(ctrl.c));
    CALL(plate.terminate(plate.c));
    ctrl.free_instance(ctrl.c);
    plate.free_instance(plate.c);
    return 0;
}
