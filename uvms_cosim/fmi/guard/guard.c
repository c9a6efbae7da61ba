/* FMI 2.0 contract layer in front of pythonfmu's binary.
 *
 * pythonfmu's library accepts calls the standard forbids (wrong GUID, doStep before
 * initialization, setting outputs, unknown value references, non-finite inputs ...),
 * reports every Python exception as fmi2Fatal, and leaves libpython unresolved so that
 * C hosts cannot load it. This library is what the host loads as
 * binaries/linux64/<modelIdentifier>.so: it checks every call against the FMI 2.0
 * co-simulation state machine and the variable table generated from the declarations
 * (guard_model.h), answers violations with fmi2Error and a log message, and forwards
 * valid calls to pythonfmu's library, renamed to GUARD_FORWARD_LIBRARY next to it.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define FMI2_EXPORT __attribute__((visibility("default")))
#include "fmi2_abi.h"
#include "embedded_python.h"

enum { GUARD_REAL, GUARD_INTEGER, GUARD_BOOLEAN, GUARD_STRING };
enum { GUARD_PARAMETER, GUARD_INPUT, GUARD_OUTPUT, GUARD_OTHER };
enum { GUARD_FIXED, GUARD_TUNABLE, GUARD_CHANGING };

typedef struct {
    const char *name;
    unsigned char type, causality, variability;
} guard_variable;

#include "guard_model.h"

static const char *const TYPE_NAMES[] = {"Real", "Integer", "Boolean", "String"};

/* ------------------------------------------------------------------------------------
 * Loading: libpython into global scope, then pythonfmu's library.
 * ---------------------------------------------------------------------------------- */

#define GUARD_DECLARE_POINTER(ret, name, params) ret(*name) params;
static struct {
    FMI2_COSIMULATION_FUNCTIONS(GUARD_DECLARE_POINTER)
} forward;
#undef GUARD_DECLARE_POINTER

/* A call into pythonfmu's library, from a thread that has a Python thread state. */
#define INNER(function) (embedded_python_attach(), forward.function)

/* The interpreter pythonfmu's library runs on: the host's, or one started from this
 * FMU's runtime (GUARD_STANDALONE: bundled under resources/) or the builder's Python. */
static const char *const HOME_PATHS[] = {GUARD_HOME_PATHS};
static const embedded_python_build PYTHON = EMBEDDED_PYTHON_BUILD(HOME_PATHS);

static int resolve_forward(void *lib, const char *path, char *error, size_t size)
{
#define GUARD_RESOLVE(ret, name, params) \
    if (embedded_python_symbol(lib, path, #name, (void **)&forward.name, error, size)) \
        return -1;
    FMI2_COSIMULATION_FUNCTIONS(GUARD_RESOLVE)
#undef GUARD_RESOLVE
    return 0;
}

/* ------------------------------------------------------------------------------------
 * Instances and the co-simulation state machine (FMI 2.0, section 4.2.4).
 * ---------------------------------------------------------------------------------- */

typedef enum {
    INSTANTIATED, INITIALIZATION_MODE, STEP_COMPLETE, STEP_FAILED, TERMINATED, ERROR,
    N_STATES
} state_t;

static const char *const STATE_NAMES[N_STATES] = {
    "instantiated", "initializationMode", "stepComplete", "stepFailed", "terminated",
    "error"};

#define S(state) (1u << (state))
#define ANY_STATE (S(N_STATES) - 1u)

#define GUARD_MAGIC 0x46474431u

typedef struct {
    unsigned magic;
    char *name;
    char *resources;  /* plain path given to pythonfmu, kept to re-instantiate it */
    fmi2Boolean visible;
    fmi2CallbackFunctions host;
    /* pythonfmu logs through these, so that its messages pass the guard's filter;
     * pythonfmu keeps a pointer to them, hence they live in the instance. */
    fmi2CallbackFunctions to_forward;
    fmi2Component inner;
    /* pythonfmu releases its Python objects when Python raises, without forgetting
     * them: any later call into that instance, freeing included, reuses freed memory. */
    int inner_broken;
    state_t state;
    int experiment_set, stop_defined;
    double time, stop;
    int logging_on;
    unsigned char category_on[GUARD_N_LOG_CATEGORIES + 1];
    int any_category;
} instance_t;

static instance_t *instance_of(fmi2Component c)
{
    instance_t *g = c;
    return g && g->magic == GUARD_MAGIC ? g : NULL;
}

static const char *status_category(fmi2Status status)
{
    switch (status) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

static int category_enabled(const instance_t *g, const char *category)
{
    if (!g->logging_on)
        return 0;
    if (g->any_category)
        return 1;
    for (int k = 0; k < GUARD_N_LOG_CATEGORIES; k++)
        if (g->category_on[k] && (!strcmp(GUARD_LOG_CATEGORIES[k], "logAll")
                                  || (category && !strcmp(GUARD_LOG_CATEGORIES[k], category))))
            return 1;
    return 0;
}

static void vreport(const instance_t *g, fmi2Status status, const char *format,
                    va_list args)
{
    char text[2048];
    vsnprintf(text, sizeof text, format, args);
    /* Errors and warnings are always reported; debug logging only filters the rest. */
    if (status >= fmi2Warning || category_enabled(g, status_category(status)))
        g->host.logger(g->host.componentEnvironment, g->name, status,
                       status_category(status), "%s", text);
}

__attribute__((format(printf, 3, 4)))
static void report(const instance_t *g, fmi2Status status, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vreport(g, status, format, args);
    va_end(args);
}

/* Reports a violation and returns fmi2Error. The instance is then in the FMI error
 * state, from which only fmi2Reset and fmi2FreeInstance lead on (and fmi2Get* for
 * diagnosis). */
__attribute__((format(printf, 2, 3)))
static fmi2Status reject(instance_t *g, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vreport(g, fmi2Error, format, args);
    va_end(args);
    g->state = ERROR;
    return fmi2Error;
}

/* pythonfmu hands over finished text with no arguments, so the message is passed on
 * verbatim rather than as a format: a '%' in a Python message must not read varargs. */
static void log_from_forward(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                             fmi2String category, fmi2String message, ...)
{
    const instance_t *g = env;
    (void)name;
    /* The guard never reports fmi2Fatal: a failing Python model leaves this instance
     * unusable, but others and the process are fine, which is fmi2Error. */
    if (status == fmi2Fatal)
        status = fmi2Error;
    if (!category || !*category)
        category = status_category(status);
    if ((status >= fmi2Warning && status != fmi2Pending) || category_enabled(g, category))
        g->host.logger(g->host.componentEnvironment, g->name, status, category, "%s",
                       message ? message : "");
}

static int allowed(instance_t *g, const char *function, unsigned states)
{
    if (states & S(g->state)) {
        if (g->state == ERROR && g->inner_broken) {
            reject(g, "%s: the Python model failed earlier, so only fmi2Reset and "
                      "fmi2FreeInstance are possible", function);
            return 0;
        }
        return 1;
    }
    char list[256] = "";
    for (int s = 0; s < N_STATES; s++)
        if (states & S(s)) {
            if (list[0])
                strcat(list, ", ");
            strcat(list, STATE_NAMES[s]);
        }
    reject(g, "%s is not allowed in state %s%s; it is allowed in: %s", function,
           STATE_NAMES[g->state],
           g->state == ERROR ? " (after an earlier fmi2Error)" : "", list);
    return 0;
}

/* Result of a forwarded call: fmi2Error and fmi2Fatal from pythonfmu mean Python
 * raised (its messages have been logged); the guard reports fmi2Error instead. */
static fmi2Status forwarded(instance_t *g, const char *function, fmi2Status status)
{
    if (status == fmi2Error || status == fmi2Fatal) {
        g->inner_broken = 1;
        g->state = ERROR;
        report(g, fmi2Error, "%s failed in the Python model (see the messages before this "
                             "one); the instance can now only be reset or freed", function);
        return fmi2Error;
    }
    return status;
}

/* ------------------------------------------------------------------------------------
 * Instantiation.
 * ---------------------------------------------------------------------------------- */

static int hex_digit(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* fmuResourceLocation as a plain directory path, since pythonfmu only strips "file://"
 * and decodes "%20". Accepts file:///p, file://localhost/p, file:/p and, leniently, a
 * plain path; without one, the resources folder next to this binary. */
static char *resource_path(fmi2String location)
{
    char buffer[PATH_MAX + 32];
    const char *p = location;
    if (!p || !*p) {
        snprintf(buffer, sizeof buffer, "%s/../../resources", embedded_python_binary_dir());
        p = buffer;
    } else if (!strncmp(p, "file://localhost/", 17)) {
        p += 16;
    } else if (!strncmp(p, "file://", 7)) {
        p += 7;
    } else if (!strncmp(p, "file:", 5)) {
        p += 5;
    }
    if (*p != '/')
        return NULL;
    char *path = malloc(strlen(p) + 1), *out = path;
    if (!path)
        return NULL;
    for (; *p; p++) {
        if (p[0] == '%' && hex_digit(p[1]) >= 0 && hex_digit(p[2]) >= 0) {
            *out++ = (char)(hex_digit(p[1]) * 16 + hex_digit(p[2]));
            p += 2;
        } else {
            *out++ = *p;
        }
    }
    while (out > path + 1 && out[-1] == '/')
        out--;
    *out = '\0';
    return path;
}

static int live_instances;

static void free_instance(instance_t *g)
{
    g->magic = 0;
    free(g->name);
    free(g->resources);
    free(g);
}

static fmi2Component instantiate_forward(instance_t *g)
{
    return INNER(fmi2Instantiate)(g->name, fmi2CoSimulation, GUARD_GUID, g->resources,
                                   &g->to_forward, g->visible, fmi2True);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    if (!functions || !functions->logger)
        return NULL;  /* nothing to report through */
    instance_t *g = calloc(1, sizeof *g);
    if (!g)
        return NULL;
    g->host = *functions;
    g->name = strdup(instanceName && *instanceName ? instanceName : "?");
    g->logging_on = loggingOn == fmi2True;
    g->any_category = 1;
    g->visible = visible;
    if (!g->name)
        goto fail;
    if (!instanceName || !*instanceName) {
        report(g, fmi2Error, "fmi2Instantiate: instanceName must be a non-empty string");
        goto fail;
    }
    if (fmuType != fmi2CoSimulation) {
        report(g, fmi2Error, "fmi2Instantiate: instance '%s': fmuType %d is not supported; "
                             "this FMU provides only fmi2CoSimulation (%d)",
               g->name, (int)fmuType, (int)fmi2CoSimulation);
        goto fail;
    }
    if (!fmuGUID || strcmp(fmuGUID, GUARD_GUID)) {
        report(g, fmi2Error, "fmi2Instantiate: instance '%s': fmuGUID '%s' does not match "
                             "this FMU's GUID '%s' (modelDescription.xml of model %s)",
               g->name, fmuGUID ? fmuGUID : "(null)", GUARD_GUID, GUARD_MODEL_IDENTIFIER);
        goto fail;
    }
    g->resources = resource_path(fmuResourceLocation);
    char probe[PATH_MAX + 32];
    snprintf(probe, sizeof probe, "%s/slavemodule.txt", g->resources ? g->resources : "");
    if (!g->resources || access(probe, R_OK)) {
        report(g, fmi2Error, "fmi2Instantiate: instance '%s': fmuResourceLocation '%s' is "
                             "not the resources folder of this FMU (a file: URI of the "
                             "folder that holds slavemodule.txt)",
               g->name, fmuResourceLocation ? fmuResourceLocation : "(null)");
        goto fail;
    }
    char python_error[2 * PATH_MAX + 512];
    if (embedded_python_start_build(&PYTHON, python_error, sizeof python_error)) {
        report(g, fmi2Error, "fmi2Instantiate: instance '%s': %s", g->name, python_error);
        goto fail;
    }
    report(g, fmi2OK, "fmi2Instantiate: instance '%s' runs on %s", g->name,
           embedded_python_origin());
    /* Loaded on first use, so that a failure can be told through the host's logger. */
    if (!embedded_python_load_forward(GUARD_FORWARD_LIBRARY, resolve_forward, python_error,
                                      sizeof python_error)) {
        report(g, fmi2Error, "fmi2Instantiate: instance '%s': %s", g->name, python_error);
        goto fail;
    }
    g->to_forward = (fmi2CallbackFunctions){log_from_forward, functions->allocateMemory,
                                            functions->freeMemory, NULL, g};
    g->magic = GUARD_MAGIC;
    g->inner = instantiate_forward(g);
    if (!g->inner) {
        report(g, fmi2Error, "fmi2Instantiate: instance '%s': the Python model could not "
                             "be created (see the messages before this one)", g->name);
        goto fail;
    }
    g->state = INSTANTIATED;
    __atomic_add_fetch(&live_instances, 1, __ATOMIC_SEQ_CST);
    return g;
fail:
    free_instance(g);
    return NULL;
}

void fmi2FreeInstance(fmi2Component c)
{
    instance_t *g = instance_of(c);
    if (!g)
        return;
    /* A broken pythonfmu instance is deliberately leaked: freeing it releases its
     * Python objects a second time. */
    if (!g->inner_broken)
        INNER(fmi2FreeInstance)(g->inner);
    free_instance(g);
    /* The last instance gone: this thread's Python state goes too (other threads'
     * go when they end, or when they free the last instance). */
    if (!__atomic_sub_fetch(&live_instances, 1, __ATOMIC_SEQ_CST))
        embedded_python_detach();
}

fmi2Status fmi2Reset(fmi2Component c)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    fmi2Status status = fmi2OK;
    if (g->inner_broken) {
        /* pythonfmu's own reset would reuse the released objects: start a new one. */
        fmi2Component fresh = instantiate_forward(g);
        if (!fresh) {
            report(g, fmi2Error, "fmi2Reset: the Python model could not be created again");
            return fmi2Error;
        }
        g->inner = fresh;
        g->inner_broken = 0;
    } else {
        status = forwarded(g, "fmi2Reset", INNER(fmi2Reset)(g->inner));
        if (status > fmi2Warning)
            return status;
    }
    g->state = INSTANTIATED;
    g->experiment_set = g->stop_defined = 0;
    g->time = 0.0;
    return status;
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    if (nCategories && !categories)
        return reject(g, "fmi2SetDebugLogging: categories is NULL but nCategories is %zu",
                      nCategories);
    unsigned char on[GUARD_N_LOG_CATEGORIES + 1] = {0};
    for (size_t i = 0; i < nCategories; i++) {
        int k = 0;
        while (k < GUARD_N_LOG_CATEGORIES
               && !(categories[i] && !strcmp(categories[i], GUARD_LOG_CATEGORIES[k])))
            k++;
        if (k == GUARD_N_LOG_CATEGORIES) {
            char known[512] = "";
            for (int j = 0; j < GUARD_N_LOG_CATEGORIES; j++)
                snprintf(known + strlen(known), sizeof known - strlen(known), "%s%s",
                         j ? ", " : "", GUARD_LOG_CATEGORIES[j]);
            return reject(g, "fmi2SetDebugLogging: unknown log category '%s'; the "
                             "categories of this FMU are: %s",
                          categories[i] ? categories[i] : "(null)", known);
        }
        on[k] = 1;
    }
    g->logging_on = loggingOn == fmi2True;
    g->any_category = nCategories == 0;
    memcpy(g->category_on, on, sizeof on);
    return fmi2OK;
}

const char *fmi2GetTypesPlatform(void) { return "default"; }

const char *fmi2GetVersion(void) { return "2.0"; }

/* ------------------------------------------------------------------------------------
 * Initialization, stepping, termination.
 * ---------------------------------------------------------------------------------- */

static double time_tolerance(double t) { return 1e-9 * fmax(1.0, fabs(t)); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    if (!allowed(g, "fmi2SetupExperiment", S(INSTANTIATED)))
        return fmi2Error;
    if (!isfinite(startTime))
        return reject(g, "fmi2SetupExperiment: startTime %g is not finite", startTime);
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime))
        return reject(g, "fmi2SetupExperiment: stopTime %.17g must be finite and not before "
                         "startTime %.17g", stopTime, startTime);
    if (toleranceDefined && !(isfinite(tolerance) && tolerance > 0))
        return reject(g, "fmi2SetupExperiment: tolerance %g must be finite and > 0",
                      tolerance);
    fmi2Status status = forwarded(g, "fmi2SetupExperiment",
                                  INNER(fmi2SetupExperiment)(g->inner, toleranceDefined,
                                                              tolerance, startTime,
                                                              stopTimeDefined, stopTime));
    if (status <= fmi2Warning) {
        g->experiment_set = 1;
        g->time = startTime;
        g->stop_defined = stopTimeDefined == fmi2True;
        g->stop = stopTime;
    }
    return status;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    if (!allowed(g, "fmi2EnterInitializationMode", S(INSTANTIATED)))
        return fmi2Error;
    if (!g->experiment_set)
        return reject(g, "fmi2EnterInitializationMode: fmi2SetupExperiment must be called "
                         "first (state instantiated)");
    fmi2Status status = forwarded(g, "fmi2EnterInitializationMode",
                                  INNER(fmi2EnterInitializationMode)(g->inner));
    if (status <= fmi2Warning)
        g->state = INITIALIZATION_MODE;
    return status;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    if (!allowed(g, "fmi2ExitInitializationMode", S(INITIALIZATION_MODE)))
        return fmi2Error;
    fmi2Status status = forwarded(g, "fmi2ExitInitializationMode",
                                  INNER(fmi2ExitInitializationMode)(g->inner));
    if (status <= fmi2Warning)
        g->state = STEP_COMPLETE;
    return status;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    if (!allowed(g, "fmi2DoStep", S(STEP_COMPLETE)))
        return fmi2Error;
    const double t = currentCommunicationPoint, h = communicationStepSize;
    if (!(isfinite(h) && h > 0))
        return reject(g, "fmi2DoStep: communicationStepSize must be finite and > 0, got %g",
                      h);
    if (!(isfinite(t) && fabs(t - g->time) <= time_tolerance(g->time)))
        return reject(g, "fmi2DoStep: currentCommunicationPoint %.17g is not the current "
                         "time %.17g of instance '%s' (the start time, advanced by each "
                         "completed step)", t, g->time, g->name);
    if (g->stop_defined && t + h - g->stop > time_tolerance(g->stop))
        return reject(g, "fmi2DoStep: the step from %.17g by %.17g passes the stopTime "
                         "%.17g given to fmi2SetupExperiment", t, h, g->stop);
    fmi2Status status = forwarded(g, "fmi2DoStep",
                                  INNER(fmi2DoStep)(g->inner, t, h,
                                                     noSetFMUStatePriorToCurrentPoint));
    if (status <= fmi2Warning) {
        /* Anchored to the host's time, which was just checked against ours, so that
         * rounding does not accumulate between host and FMU over long runs. */
        g->time = t + h;
    } else if (status == fmi2Discard) {
        g->state = STEP_FAILED;
    }
    return status;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    return reject(g, "fmi2CancelStep: only allowed while a step is pending, and fmi2DoStep "
                     "of this FMU never returns fmi2Pending");
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    if (!allowed(g, "fmi2Terminate", S(STEP_COMPLETE) | S(STEP_FAILED)))
        return fmi2Error;
    fmi2Status status = forwarded(g, "fmi2Terminate", INNER(fmi2Terminate)(g->inner));
    if (status <= fmi2Warning)
        g->state = TERMINATED;
    return status;
}

/* ------------------------------------------------------------------------------------
 * Variable access.
 * ---------------------------------------------------------------------------------- */

#define GET_STATES \
    (S(INITIALIZATION_MODE) | S(STEP_COMPLETE) | S(STEP_FAILED) | S(TERMINATED) | S(ERROR))
#define SET_STATES (S(INSTANTIATED) | S(INITIALIZATION_MODE) | S(STEP_COMPLETE))

static fmi2Status check_references(instance_t *g, const char *function, int type,
                                   const fmi2ValueReference vr[], size_t nvr,
                                   const void *values)
{
    if (nvr && (!vr || !values))
        return reject(g, "%s: vr or value is NULL with nvr = %zu", function, nvr);
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= GUARD_N_VARIABLES)
            return reject(g, "%s: unknown value reference %u; this FMU has value "
                             "references 0 to %d", function, vr[i], GUARD_N_VARIABLES - 1);
        const guard_variable *v = &GUARD_VARIABLES[vr[i]];
        if (v->type != type)
            return reject(g, "%s: '%s' (value reference %u) is of type %s; use "
                             "fmi2Get%s/fmi2Set%s", function, v->name, vr[i],
                          TYPE_NAMES[v->type], TYPE_NAMES[v->type], TYPE_NAMES[v->type]);
    }
    return fmi2OK;
}

static fmi2Status check_get(instance_t *g, const char *function, int type,
                            const fmi2ValueReference vr[], size_t nvr, const void *values)
{
    if (!allowed(g, function, GET_STATES))
        return fmi2Error;
    return check_references(g, function, type, vr, nvr, values);
}

static fmi2Status check_set(instance_t *g, const char *function, int type,
                            const fmi2ValueReference vr[], size_t nvr, const void *values)
{
    if (!allowed(g, function, SET_STATES))
        return fmi2Error;
    if (check_references(g, function, type, vr, nvr, values) != fmi2OK)
        return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        const guard_variable *v = &GUARD_VARIABLES[vr[i]];
        if (v->causality == GUARD_OUTPUT || v->causality == GUARD_OTHER)
            return reject(g, "%s: '%s' (value reference %u) is %s; only inputs (from "
                             "instantiation until fmi2Terminate) and parameters (before "
                             "fmi2ExitInitializationMode) can be set", function, v->name,
                          vr[i], v->causality == GUARD_OUTPUT ? "an output" : "not settable");
        if (v->causality == GUARD_PARAMETER && v->variability != GUARD_TUNABLE
            && g->state == STEP_COMPLETE)
            return reject(g, "%s: '%s' (value reference %u) is a fixed parameter; it can be "
                             "set only in states instantiated and initializationMode, not in "
                             "%s", function, v->name, vr[i], STATE_NAMES[g->state]);
        if (type == GUARD_REAL && !isfinite(((const fmi2Real *)values)[i]))
            return reject(g, "%s: value %g for '%s' (value reference %u) is not finite; only "
                             "finite Real values are accepted", function,
                          ((const fmi2Real *)values)[i], v->name, vr[i]);
        if (type == GUARD_BOOLEAN) {
            fmi2Boolean b = ((const fmi2Boolean *)values)[i];
            if (b != fmi2True && b != fmi2False)
                return reject(g, "%s: value %d for '%s' (value reference %u) is neither "
                                 "fmi2True (1) nor fmi2False (0)", function, b, v->name, vr[i]);
        }
        if (type == GUARD_STRING && !((const fmi2String *)values)[i])
            return reject(g, "%s: NULL string for '%s' (value reference %u)", function,
                          v->name, vr[i]);
    }
    return fmi2OK;
}

#define GUARD_GET(Name, TYPE, ctype) \
    fmi2Status fmi2Get##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                             ctype value[]) \
    { \
        instance_t *g = instance_of(c); \
        if (!g) \
            return fmi2Error; \
        if (check_get(g, "fmi2Get" #Name, TYPE, vr, nvr, value) != fmi2OK) \
            return fmi2Error; \
        if (!nvr) \
            return fmi2OK; \
        return forwarded(g, "fmi2Get" #Name, INNER(fmi2Get##Name)(g->inner, vr, nvr, value)); \
    }

#define GUARD_SET(Name, TYPE, ctype) \
    fmi2Status fmi2Set##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                             const ctype value[]) \
    { \
        instance_t *g = instance_of(c); \
        if (!g) \
            return fmi2Error; \
        if (check_set(g, "fmi2Set" #Name, TYPE, vr, nvr, value) != fmi2OK) \
            return fmi2Error; \
        if (!nvr) \
            return fmi2OK; \
        return forwarded(g, "fmi2Set" #Name, INNER(fmi2Set##Name)(g->inner, vr, nvr, value)); \
    }

GUARD_GET(Real, GUARD_REAL, fmi2Real)
GUARD_GET(Integer, GUARD_INTEGER, fmi2Integer)
GUARD_GET(Boolean, GUARD_BOOLEAN, fmi2Boolean)
GUARD_GET(String, GUARD_STRING, fmi2String)
GUARD_SET(Real, GUARD_REAL, fmi2Real)
GUARD_SET(Integer, GUARD_INTEGER, fmi2Integer)
GUARD_SET(Boolean, GUARD_BOOLEAN, fmi2Boolean)
GUARD_SET(String, GUARD_STRING, fmi2String)

/* ------------------------------------------------------------------------------------
 * Status inquiry: answered here, since the guard owns time and state.
 * ---------------------------------------------------------------------------------- */

#define STATUS_STATES (S(STEP_COMPLETE) | S(STEP_FAILED) | S(TERMINATED))

static fmi2Status status_kind_rejected(instance_t *g, const char *function, int kind)
{
    return reject(g, "%s: status kind %d is not provided; this FMU answers "
                     "fmi2GetRealStatus(fmi2LastSuccessfulTime) and "
                     "fmi2GetBooleanStatus(fmi2Terminated)", function, kind);
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    (void)value;
    if (!allowed(g, "fmi2GetStatus", STATUS_STATES))
        return fmi2Error;
    return status_kind_rejected(g, "fmi2GetStatus", (int)s);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    if (!allowed(g, "fmi2GetRealStatus", STATUS_STATES))
        return fmi2Error;
    if (s != fmi2LastSuccessfulTime || !value)
        return status_kind_rejected(g, "fmi2GetRealStatus", (int)s);
    *value = g->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    (void)value;
    if (!allowed(g, "fmi2GetIntegerStatus", STATUS_STATES))
        return fmi2Error;
    return status_kind_rejected(g, "fmi2GetIntegerStatus", (int)s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    if (!allowed(g, "fmi2GetBooleanStatus", STATUS_STATES))
        return fmi2Error;
    if (s != fmi2Terminated || !value)
        return status_kind_rejected(g, "fmi2GetBooleanStatus", (int)s);
    *value = fmi2False;  /* the Python models never ask to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    (void)value;
    if (!allowed(g, "fmi2GetStringStatus", STATUS_STATES))
        return fmi2Error;
    return status_kind_rejected(g, "fmi2GetStringStatus", (int)s);
}

/* ------------------------------------------------------------------------------------
 * Capabilities that modelDescription.xml does not claim.
 * ---------------------------------------------------------------------------------- */

static fmi2Status unsupported(fmi2Component c, const char *function, const char *why)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    return reject(g, "%s is not supported by this FMU (%s in modelDescription.xml)",
                  function, why);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown;
    (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative",
                       "providesDirectionalDerivative is false");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs is false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder is 0");
}

/* ------------------------------------------------------------------------------------
 * FMU state: wrapped so that the guard's own time and state travel with pythonfmu's.
 * ---------------------------------------------------------------------------------- */

#define STATE_MAGIC 0x46475354u

typedef struct {
    unsigned magic;
    state_t state;
    int experiment_set, stop_defined;
    double time, stop;
    fmi2FMUstate inner;
} saved_t;

/* Serialized form: the guard's fields as text (doubles exact in hexadecimal), a NUL,
 * then pythonfmu's bytes. */
#define SAVED_WRITE "uvms-guard %d %d %d %a %a"
#define SAVED_READ "uvms-guard %d %d %d %la %la"

static saved_t *saved_of(fmi2FMUstate state)
{
    saved_t *s = state;
    return s && s->magic == STATE_MAGIC ? s : NULL;
}

#define STATE_STATES (ANY_STATE)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    if (!GUARD_CAN_GET_AND_SET_FMU_STATE)
        return unsupported(c, "fmi2GetFMUstate", "canGetAndSetFMUstate is false");
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    if (!allowed(g, "fmi2GetFMUstate", STATE_STATES))
        return fmi2Error;
    if (!state)
        return reject(g, "fmi2GetFMUstate: state is NULL");
    saved_t *s = saved_of(*state);
    if (*state && !s)
        return reject(g, "fmi2GetFMUstate: *state is neither NULL nor a state of this FMU");
    if (!s && !(s = calloc(1, sizeof *s)))
        return reject(g, "fmi2GetFMUstate: out of memory");
    if (s->inner)
        INNER(fmi2FreeFMUstate)(g->inner, &s->inner);  /* pythonfmu overwrites, not updates */
    s->inner = NULL;
    fmi2Status status = forwarded(g, "fmi2GetFMUstate",
                                  INNER(fmi2GetFMUstate)(g->inner, &s->inner));
    if (status > fmi2Warning) {
        if (!*state)
            free(s);
        return status;
    }
    *s = (saved_t){STATE_MAGIC, g->state, g->experiment_set, g->stop_defined, g->time, g->stop,
                   s->inner};
    *state = s;
    return status;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    if (!GUARD_CAN_GET_AND_SET_FMU_STATE)
        return unsupported(c, "fmi2SetFMUstate", "canGetAndSetFMUstate is false");
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    if (!allowed(g, "fmi2SetFMUstate", STATE_STATES))
        return fmi2Error;
    const saved_t *s = saved_of(state);
    if (!s)
        return reject(g, "fmi2SetFMUstate: not a state of this FMU");
    fmi2Status status = forwarded(g, "fmi2SetFMUstate",
                                  INNER(fmi2SetFMUstate)(g->inner, s->inner));
    if (status <= fmi2Warning) {
        g->state = s->state;
        g->experiment_set = s->experiment_set;
        g->stop_defined = s->stop_defined;
        g->time = s->time;
        g->stop = s->stop;
    }
    return status;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    if (!GUARD_CAN_GET_AND_SET_FMU_STATE)
        return unsupported(c, "fmi2FreeFMUstate", "canGetAndSetFMUstate is false");
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    if (!state || !*state)
        return fmi2OK;
    saved_t *s = saved_of(*state);
    if (!s)
        return reject(g, "fmi2FreeFMUstate: not a state of this FMU");
    fmi2Status status = fmi2OK;
    if (!g->inner_broken && s->inner)
        status = forwarded(g, "fmi2FreeFMUstate",
                           INNER(fmi2FreeFMUstate)(g->inner, &s->inner));
    s->magic = 0;
    free(s);
    *state = NULL;
    return status;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    if (!GUARD_CAN_SERIALIZE_FMU_STATE)
        return unsupported(c, "fmi2SerializedFMUstateSize", "canSerializeFMUstate is false");
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    if (!allowed(g, "fmi2SerializedFMUstateSize", STATE_STATES))
        return fmi2Error;
    const saved_t *s = saved_of(state);
    if (!s || !size)
        return reject(g, "fmi2SerializedFMUstateSize: not a state of this FMU, or size is NULL");
    size_t inner_size = 0;
    fmi2Status status = forwarded(g, "fmi2SerializedFMUstateSize",
                                  INNER(fmi2SerializedFMUstateSize)(g->inner, s->inner,
                                                                     &inner_size));
    if (status > fmi2Warning)
        return status;
    int header = snprintf(NULL, 0, SAVED_WRITE, (int)s->state, s->experiment_set,
                          s->stop_defined, s->time, s->stop);
    *size = (size_t)header + 1 + inner_size;
    return status;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state,
                                 fmi2Byte serializedState[], size_t size)
{
    if (!GUARD_CAN_SERIALIZE_FMU_STATE)
        return unsupported(c, "fmi2SerializeFMUstate", "canSerializeFMUstate is false");
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    if (!allowed(g, "fmi2SerializeFMUstate", STATE_STATES))
        return fmi2Error;
    const saved_t *s = saved_of(state);
    if (!s || !serializedState)
        return reject(g, "fmi2SerializeFMUstate: not a state of this FMU, or no buffer");
    int header = snprintf(serializedState, size, SAVED_WRITE, (int)s->state,
                          s->experiment_set, s->stop_defined, s->time, s->stop);
    if (header < 0 || (size_t)header + 1 > size)
        return reject(g, "fmi2SerializeFMUstate: buffer of %zu bytes is too small", size);
    return forwarded(g, "fmi2SerializeFMUstate",
                     INNER(fmi2SerializeFMUstate)(g->inner, s->inner,
                                                   serializedState + header + 1,
                                                   size - (size_t)header - 1));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *state)
{
    if (!GUARD_CAN_SERIALIZE_FMU_STATE)
        return unsupported(c, "fmi2DeSerializeFMUstate", "canSerializeFMUstate is false");
    instance_t *g = instance_of(c);
    if (!g)
        return fmi2Error;
    if (!allowed(g, "fmi2DeSerializeFMUstate", STATE_STATES))
        return fmi2Error;
    const char *end = serializedState ? memchr(serializedState, '\0', size) : NULL;
    saved_t read = {STATE_MAGIC, 0, 0, 0, 0.0, 0.0, NULL};
    int phase = -1;
    if (!end || !state
        || sscanf(serializedState, SAVED_READ, &phase, &read.experiment_set,
                  &read.stop_defined, &read.time, &read.stop) != 5
        || phase < 0 || phase >= N_STATES)
        return reject(g, "fmi2DeSerializeFMUstate: the bytes are not a serialized state of "
                         "this FMU");
    read.state = (state_t)phase;
    size_t header = (size_t)(end - serializedState) + 1;
    fmi2Status status = forwarded(g, "fmi2DeSerializeFMUstate",
                                  INNER(fmi2DeSerializeFMUstate)(g->inner,
                                                                  serializedState + header,
                                                                  size - header, &read.inner));
    if (status > fmi2Warning)
        return status;
    saved_t *s = malloc(sizeof *s);
    if (!s)
        return reject(g, "fmi2DeSerializeFMUstate: out of memory");
    *s = read;
    *state = s;
    return status;
}
