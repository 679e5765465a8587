/* What the standalone models' FMI faces (fmi2_model_face.c, fmi3_model_face.c) share, as the
 * Reference FMUs share their cosimulation.c: the value table by value reference, the checks of
 * every set (type, finite Reals, causality, fixed parameters only before initialization ends,
 * each parameter against its declared range, a tunable change applied by the model or refused
 * whole), the build, the step with the FMU's time, and saved states, in memory and serialized
 * behind the checked header of state_blob.h (the payload: the value table and the model's
 * state, as doubles). The messages are the Python FMUs' words. A face keeps the FMI state
 * machine of its standard and says which calls are allowed; the core knows no FMI version. */
#ifndef SMARTPLATE_STANDALONE_CORE_H
#define SMARTPLATE_STANDALONE_CORE_H

#include <stddef.h>
#include <stdint.h>

#include "fmi_log.h"
#include "model.h"
#include "state_blob.h"

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

typedef struct Snapshot Snapshot;

typedef struct {
    LogSink log;
    double time;
    double *values;        /* one per variable, by value reference */
    size_t n_values;
    const ModelVariable *variables;
    ModelInstance *model;  /* built at the end of initialization, else NULL */
    char guid[GUID_SIZE];  /* the build's GUID (FMI 3.0: instantiation token), NUL-padded */
    int fmi_version;       /* 2 or 3: the messages name that standard's calls */
    Snapshot *snapshots;   /* the live saved states, the only pointers taken as states */
    double *trial;         /* n_values: a tunable change tried on the model before it is kept */
    double *doubles;       /* the faces' conversions (core_doubles), kept between calls */
    size_t n_doubles;
} Core;

/* A saved state belongs to the instance that made it. A pointer the host hands back is looked
 * up in that instance's list before it is read, so another instance's state, a freed one or a
 * stray pointer (a host passing the state where its address is due) is refused, never read. */
struct Snapshot {
    uint32_t phase;        /* the face's state, one bit: first, so that a host reading the
                              state as the address of a state finds no pointer of the list */
    double time;
    double *values;        /* n_values, then model_state_size() */
    Snapshot *next;        /* the instance's list */
};

/* 0, or -1 out of memory (nothing to close). */
int core_open(Core *c, int fmi_version, log_writer *write, void *env, const char *name,
              int logging_on);
/* Everything the instance holds, its saved states included. */
void core_close(Core *c);
/* The start values, no model, time 0. */
void core_reset(Core *c);

/* An fmi<>Set<Type> call, all values or none: LOG_OK or LOG_ERROR (logged). `locked`: the
 * initialization has ended (fixed parameters refused); `stepping`: the model is built and
 * steps (a tunable change is applied to it). */
int core_set(Core *c, const uint32_t vr[], size_t n, int type, const double value[], int locked,
             int stepping);
/* Room for n doubles, kept by the instance until the next call (a face converting Integers
 * and Booleans): NULL, logged, out of memory. */
double *core_doubles(Core *c, size_t n);
/* An fmi<>Get<Type> call: LOG_OK or LOG_ERROR (logged). */
int core_get(Core *c, const uint32_t vr[], size_t n, int type, double out[]);
/* The end of initialization: the model built from the table, LOG_OK or LOG_ERROR (logged). */
int core_build(Core *c);
/* One step from t (this FMU's time, within rounding) by h > 0: LOG_OK, LOG_DISCARD or
 * LOG_ERROR (logged; `function` names the call in the messages). *failed: the model failed
 * inside the step and may be inconsistent (the face's error state), not a refused call. */
int core_step(Core *c, const char *function, double t, double h, int *failed);

/* The instance's state into `reuse` (one of its own) or a new snapshot; NULL out of memory. */
Snapshot *core_save(Core *c, Snapshot *reuse, uint32_t phase, int built);
/* Whether `state` is a live snapshot of this instance (found by address, never read): it, or
 * NULL. */
Snapshot *core_own(const Core *c, const void *state);
/* A snapshot back, all or nothing (the model rebuilt when `built`): LOG_OK or LOG_ERROR. */
int core_restore(Core *c, const Snapshot *s, int built);
/* Logs why an fmi<>FreeFMUState was refused: `given` (the host's pointer to a state) names no
 * live state of this instance, or is itself one (a state handed where its address is due). */
void core_refuse_free(Core *c, const void *given);
/* Frees one of the instance's snapshots (NULL: nothing). */
void core_free_snapshot(Core *c, Snapshot *s);
size_t core_serialized_size(const Core *c);
void core_serialize(const Core *c, const Snapshot *s, uint32_t format, unsigned char *data);
/* A snapshot from serialized bytes (into `reuse`, one of this instance's, or a new one), or
 * NULL with the reason in *problem (NULL too: out of memory). */
Snapshot *core_deserialize(Core *c, const unsigned char *data, size_t size, uint32_t format,
                           uint32_t valid_phases, Snapshot *reuse, const char **problem);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif
