/* What the standalone models' faces share; see standalone_core.h. */
#include "standalone_core.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define logf_(c, status, ...) log_status(&(c)->log, status, __VA_ARGS__)

/* A number as Python's repr writes it (the shortest text that reads back exactly), so the
 * messages read as the Python FMUs' do. */
static void number_text(double value, char *out, size_t size) {
    if (!isfinite(value)) {
        snprintf(out, size, "%s", isnan(value) ? "nan" : value > 0 ? "inf" : "-inf");
        return;
    }
    for (int digits = 1; digits <= 17; digits++) {
        snprintf(out, size, "%.*g", digits, value);
        if (strtod(out, NULL) == value) break;
    }
    if (!strpbrk(out, ".eEn")) strncat(out, ".0", size - strlen(out) - 1);
}

int core_open(Core *c, int fmi_version, log_writer *write, void *env, const char *name,
              int logging_on) {
    memset(c, 0, sizeof *c);
    c->fmi_version = fmi_version;
    if (log_open(&c->log, write, env, name, logging_on) != 0) return -1;
    c->variables = model_variables(&c->n_values);
    c->values = (double *)calloc(c->n_values, sizeof(double));
    c->trial = (double *)calloc(c->n_values, sizeof(double));
    if (!c->values || !c->trial) {
        free(c->values);
        free(c->trial);
        log_close(&c->log);
        return -1;
    }
    strncpy(c->guid, model_guid(), GUID_SIZE - 1);
    core_reset(c);
    return 0;
}

void core_close(Core *c) {
    while (c->snapshots) core_free_snapshot(c, c->snapshots);
    model_free(c->model);
    c->model = NULL;
    free(c->values);
    c->values = NULL;
    free(c->trial);
    c->trial = NULL;
    free(c->doubles);
    c->doubles = NULL;
    c->n_doubles = 0;
    log_close(&c->log);
}

void core_reset(Core *c) {
    model_free(c->model);
    c->model = NULL;
    for (size_t k = 0; k < c->n_values; k++) c->values[k] = c->variables[k].start;
    c->time = 0.0;
}

/* ---- values ------------------------------------------------------------------------------ */

/* Why `value` is outside the declaration of parameter `v`, into why; 0 if it is inside. */
static int out_of_range(const ModelVariable *v, double value, char *why, size_t size) {
    int inside = (!(v->bounds & MV_GE) || value >= v->low) &&
                 (!(v->bounds & MV_GT) || value > v->low) &&
                 (!(v->bounds & MV_LE) || value <= v->high) &&
                 (!(v->bounds & MV_LT) || value < v->high) &&
                 (v->n_items == 0 || (value >= 0 && value < v->n_items));
    if (inside) return 0;
    char got[40];
    if (v->type == MV_REAL) number_text(value, got, sizeof got);
    else snprintf(got, sizeof got, "%.0f", value);
    snprintf(why, size, "parameter '%s' must be %s (got %s)", v->name, v->allowed, got);
    return 1;
}

/* Every parameter of `values` within its declaration: 0, or -1 and why. */
static int check_all(const Core *c, const double *values, char *why, size_t size) {
    for (size_t k = 0; k < c->n_values; k++)
        if (c->variables[k].causality == MV_PARAMETER &&
            out_of_range(&c->variables[k], values[k], why, size))
            return -1;
    return 0;
}

static const char *type_name(int type) {
    return type == MV_REAL ? "Real" : type == MV_INTEGER ? "Integer" : "Boolean";
}

static const char *causality_name(int causality) {
    return causality == MV_OUTPUT ? "output" : causality == MV_LOCAL ? "local" : "input";
}

/* One value of a set call, checked: 0, or -1 and why. */
static int checked(const Core *c, uint32_t vr, int type, double value, int locked, char *why,
                   size_t size) {
    if (vr >= c->n_values || c->variables[vr].type != type) {
        snprintf(why, size, "value reference %u is not a variable of type %s", (unsigned)vr,
                 type_name(type));
        return -1;
    }
    const ModelVariable *v = &c->variables[vr];
    if (type == MV_REAL && !isfinite(value)) {
        char got[40];
        number_text(value, got, sizeof got);
        snprintf(why, size, "%s '%s' must be a finite number (got %s); the value was not "
                 "applied", v->causality == MV_INPUT ? "input" : "parameter", v->name, got);
        return -1;
    }
    if (v->causality != MV_PARAMETER && v->causality != MV_INPUT) {
        snprintf(why, size, "'%s' is an %s and cannot be set", v->name,
                 causality_name(v->causality));
        return -1;
    }
    if (v->causality == MV_PARAMETER && !v->tunable && locked) {
        const char *fmi = c->fmi_version == 3 ? "fmi3" : "fmi2";
        snprintf(why, size, "parameter '%s' is fixed after initialization; set it before "
                 "%sExitInitializationMode (or %sReset the instance)", v->name, fmi, fmi);
        return -1;
    }
    if (v->causality == MV_PARAMETER && out_of_range(v, value, why, size)) {
        strncat(why, "; the value was not applied", size - strlen(why) - 1);
        return -1;
    }
    return 0;
}

int core_set(Core *c, const uint32_t vr[], size_t n, int type, const double value[], int locked,
             int stepping) {
    char why[1024];
    int tuned = 0;
    for (size_t k = 0; k < n; k++) { /* every value checked before any is written */
        if (checked(c, vr[k], type, value[k], locked, why, sizeof why) != 0) {
            logf_(c, LOG_ERROR, "%s%s", why, n == 1 ? "" : " (nor any other value of this call)");
            return LOG_ERROR;
        }
        tuned |= c->variables[vr[k]].causality == MV_PARAMETER;
    }
    if (!(tuned && stepping)) { /* (the per-step inputs: written in place) */
        for (size_t k = 0; k < n; k++) c->values[vr[k]] = value[k];
        return LOG_OK;
    }
    /* A tunable change while stepping: the model applies it or refuses all of the call. */
    memcpy(c->trial, c->values, c->n_values * sizeof(double));
    for (size_t k = 0; k < n; k++) c->trial[vr[k]] = value[k];
    if (model_retune(c->model, c->trial, why, sizeof why) != 0) {
        char ignored[8];
        model_retune(c->model, c->values, ignored, sizeof ignored); /* back to the old values */
        logf_(c, LOG_ERROR, "%s; the value was not applied", why);
        return LOG_ERROR;
    }
    memcpy(c->values, c->trial, c->n_values * sizeof(double));
    return LOG_OK;
}

double *core_doubles(Core *c, size_t n) {
    if (n <= c->n_doubles) return c->doubles;
    double *grown = (double *)realloc(c->doubles, n * sizeof(double));
    if (!grown) {
        logf_(c, LOG_ERROR, "out of memory");
        return NULL;
    }
    c->doubles = grown;
    c->n_doubles = n;
    return grown;
}

int core_get(Core *c, const uint32_t vr[], size_t n, int type, double out[]) {
    for (size_t k = 0; k < n; k++) {
        if (vr[k] >= c->n_values || c->variables[vr[k]].type != type) {
            logf_(c, LOG_ERROR, "value reference %u is not a variable of type %s",
                  (unsigned)vr[k], type_name(type));
            return LOG_ERROR;
        }
        out[k] = c->values[vr[k]];
    }
    return LOG_OK;
}

/* ---- build and step ------------------------------------------------------------------------ */

/* A model built from `values`, or NULL with why. */
static ModelInstance *built_model(const Core *c, double *values, char *why, size_t size) {
    if (check_all(c, values, why, size) != 0) return NULL;
    ModelInstance *m = model_new();
    if (!m) {
        snprintf(why, size, "out of memory");
        return NULL;
    }
    if (model_build(m, values, why, size) != 0) {
        model_free(m);
        return NULL;
    }
    return m;
}

int core_build(Core *c) {
    char why[1024];
    ModelInstance *m = built_model(c, c->values, why, sizeof why);
    if (!m) {
        logf_(c, LOG_ERROR, "invalid parameters: %s", why);
        return LOG_ERROR;
    }
    model_free(c->model);
    c->model = m;
    return LOG_OK;
}

static void model_log(void *context, int status, const char *message) {
    logf_((Core *)context, status, "%s", message);
}

int core_step(Core *c, const char *function, double t, double h, int *failed) {
    *failed = 0;
    if (!isfinite(t) || !isfinite(h) || !(h > 0)) {
        logf_(c, LOG_ERROR, "%s: need a finite currentCommunicationPoint and a "
              "communicationStepSize > 0 (got %g, %g)", function, t, h);
        return LOG_ERROR;
    }
    /* The state is at c->time: a step from elsewhere would integrate the wrong interval.
     * Rounding of t = k h is fine. */
    if (fabs(t - c->time) > 1e-9 * fmax(1.0, fabs(c->time))) {
        logf_(c, LOG_ERROR, "%s: currentCommunicationPoint %.17g differs from this FMU's time "
              "%.17g (restore a state with %s to go back); nothing was done", function, t,
              c->time, c->fmi_version == 3 ? "fmi3SetFMUState" : "fmi2SetFMUstate");
        return LOG_ERROR;
    }
    int status = model_step(c->model, c->values, t, h, c, model_log);
    if (status == MODEL_OK) c->time = t + h;
    *failed = status == MODEL_ERROR;
    return status == MODEL_OK ? LOG_OK : status == MODEL_DISCARD ? LOG_DISCARD : LOG_ERROR;
}

/* ---- saved states -------------------------------------------------------------------------- */

static size_t saved_count(const Core *c) { return c->n_values + model_state_size(); }

Snapshot *core_own(const Core *c, const void *state) {
    if (!state) return NULL;
    for (Snapshot *s = c->snapshots; s; s = s->next)
        if (s == state) return s;
    return NULL;
}

static Snapshot *listed(Core *c, Snapshot *s) {
    s->next = c->snapshots;
    c->snapshots = s;
    return s;
}

static Snapshot *new_snapshot(Core *c) {
    Snapshot *s = (Snapshot *)calloc(1, sizeof *s);
    if (!s) return NULL;
    s->values = (double *)calloc(saved_count(c), sizeof(double));
    if (!s->values) {
        free(s);
        return NULL;
    }
    return listed(c, s);
}

Snapshot *core_save(Core *c, Snapshot *reuse, uint32_t phase, int built) {
    Snapshot *s = reuse ? reuse : new_snapshot(c);
    if (!s) return NULL;
    memcpy(s->values, c->values, c->n_values * sizeof(double));
    if (built) model_save(c->model, s->values + c->n_values);
    else memset(s->values + c->n_values, 0, model_state_size() * sizeof(double));
    s->phase = phase;
    s->time = c->time;
    return s;
}

int core_restore(Core *c, const Snapshot *s, int built) {
    ModelInstance *m = NULL;
    double *values = (double *)malloc(c->n_values * sizeof(double));
    if (!values) return LOG_ERROR;
    memcpy(values, s->values, c->n_values * sizeof(double));
    if (built) { /* all or nothing: the new model first */
        char why[1024];
        m = built_model(c, values, why, sizeof why);
        if (!m || model_load(m, values, s->values + c->n_values, why, sizeof why) != 0) {
            logf_(c, LOG_ERROR, "the FMU state was not restored (%s); the instance is "
                  "unchanged", why);
            model_free(m);
            free(values);
            return LOG_ERROR;
        }
    }
    memcpy(c->values, values, c->n_values * sizeof(double));
    free(values);
    model_free(c->model);
    c->model = m;
    c->time = s->time;
    return LOG_OK;
}

void core_refuse_free(Core *c, const void *given) {
    int v3 = c->fmi_version == 3;
    const char *function = v3 ? "fmi3FreeFMUState" : "fmi2FreeFMUstate";
    if (core_own(c, given))
        logf_(c, LOG_ERROR, "%s: given a state where the address of a state (%s*) is due; "
              "nothing was freed", function, v3 ? "fmi3FMUState" : "fmi2FMUstate");
    else
        logf_(c, LOG_ERROR, "%s: not a state of this instance (it was made by another instance "
              "or FMU, or freed already); nothing was freed", function);
}

void core_free_snapshot(Core *c, Snapshot *s) {
    for (Snapshot **link = &c->snapshots; *link; link = &(*link)->next) {
        if (*link == s) {
            *link = s->next;
            free(s->values);
            free(s);
            return;
        }
    }
}

static size_t payload_size(const Core *c) { return saved_count(c) * sizeof(double); }

size_t core_serialized_size(const Core *c) { return sizeof(StateHeader) + payload_size(c); }

void core_serialize(const Core *c, const Snapshot *s, uint32_t format, unsigned char *data) {
    StateHeader header;
    memset(&header, 0, sizeof header);
    header.magic = STATE_MAGIC;
    header.format = format;
    header.phase = s->phase;
    header.time = s->time;
    memcpy(header.guid, c->guid, GUID_SIZE); /* (NUL-padded) */
    header.payload_size = payload_size(c);
    memcpy(data + sizeof header, s->values, payload_size(c));
    header.checksum = state_checksum(&header, data + sizeof header);
    memcpy(data, &header, sizeof header);
}

/* Why the payload's values are not a state of this FMU, or NULL. */
static const char *payload_problem(const Core *c, const double *values) {
    for (size_t k = 0; k < c->n_values; k++) {
        double v = values[k];
        int type = c->variables[k].type;
        if (!isfinite(v)) return "inconsistent (a value is not finite)";
        if (type == MV_INTEGER && v != floor(v)) return "inconsistent (an Integer is not one)";
        if (type == MV_BOOLEAN && v != 0.0 && v != 1.0)
            return "inconsistent (a Boolean is not one)";
    }
    for (size_t k = 0; k < model_state_size(); k++)
        if (!isfinite(values[c->n_values + k]))
            return "inconsistent (its model state is not finite)";
    return NULL;
}

Snapshot *core_deserialize(Core *c, const unsigned char *data, size_t size, uint32_t format,
                           uint32_t valid_phases, Snapshot *reuse, const char **problem) {
    StateHeader header;
    *problem = state_problem(data, size, format, c->guid, valid_phases, &header);
    if (!*problem && header.payload_size != payload_size(c))
        *problem = "not a state of this FMU's variables (its length does not match)";
    if (*problem) return NULL;
    double *values = (double *)malloc(payload_size(c));
    if (!values) return NULL;
    memcpy(values, data + sizeof header, payload_size(c));
    *problem = payload_problem(c, values);
    Snapshot *s = *problem ? NULL : reuse ? reuse : (Snapshot *)calloc(1, sizeof *s);
    if (!s) {
        free(values);
        return NULL;
    }
    if (s != reuse) listed(c, s);
    free(s->values);
    s->values = values;
    s->phase = header.phase;
    s->time = header.time;
    return s;
}
