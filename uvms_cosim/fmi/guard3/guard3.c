/* FMI 3.0 contract layer in front of pythonfmu3's binary.
 *
 * pythonfmu3 0.3.4's library accepts any instantiation token, calls in any state,
 * sets of outputs and non-finite values, leaves eventHandlingNeeded and earlyReturn
 * of fmi3DoStep unset, drops the start time of fmi3EnterInitializationMode, reports
 * every Python exception as fmi3Fatal after releasing the instance's Python objects
 * (which any later call then reuses), and leaves libpython unresolved so that C hosts
 * cannot load it. This library is what the host loads as
 * binaries/x86_64-linux/<modelIdentifier>.so: it starts the builder's Python, or the
 * runtime a standalone FMU carries, when the host runs none (embedded_python.c),
 * checks every call against the FMI 3.0 co-simulation state machine and the variable
 * table generated from the declarations (guard3_model.h), answers violations with
 * fmi3Error and a log message, and forwards valid calls to pythonfmu3's library,
 * renamed to GUARD_FORWARD_LIBRARY next to it.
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

#include "fmi3Functions.h"
#include "embedded_python.h"

enum { GUARD_FLOAT64, GUARD_INT32, GUARD_BOOLEAN };
enum { GUARD_PARAMETER, GUARD_INPUT, GUARD_OUTPUT, GUARD_INDEPENDENT };

typedef struct {
    const char *name;
    unsigned char type, causality;
    unsigned size; /* number of scalar values: the array's dimension, or 1 */
} guard_variable;

#include "guard3_model.h"

static const char *const TYPE_NAMES[] = {"Float64", "Int32", "Boolean"};

/* ------------------------------------------------------------------------------------
 * Loading: the interpreter, then pythonfmu3's library.
 * ---------------------------------------------------------------------------------- */

static struct {
    fmi3InstantiateCoSimulationTYPE *InstantiateCoSimulation;
    fmi3FreeInstanceTYPE *FreeInstance;
    fmi3SetDebugLoggingTYPE *SetDebugLogging;
    fmi3EnterInitializationModeTYPE *EnterInitializationMode;
    fmi3ExitInitializationModeTYPE *ExitInitializationMode;
    fmi3TerminateTYPE *Terminate;
    fmi3ResetTYPE *Reset;
    fmi3DoStepTYPE *DoStep;
    fmi3GetFloat64TYPE *GetFloat64;
    fmi3SetFloat64TYPE *SetFloat64;
    fmi3GetInt32TYPE *GetInt32;
    fmi3SetInt32TYPE *SetInt32;
    fmi3GetBooleanTYPE *GetBoolean;
    fmi3SetBooleanTYPE *SetBoolean;
    fmi3GetFMUStateTYPE *GetFMUState;
    fmi3SetFMUStateTYPE *SetFMUState;
    fmi3FreeFMUStateTYPE *FreeFMUState;
    fmi3SerializedFMUStateSizeTYPE *SerializedFMUStateSize;
    fmi3SerializeFMUStateTYPE *SerializeFMUState;
    fmi3DeserializeFMUStateTYPE *DeserializeFMUState;
} forward;

#define FORWARDED_FUNCTIONS(X) \
    X(InstantiateCoSimulation) X(FreeInstance) X(SetDebugLogging) \
    X(EnterInitializationMode) X(ExitInitializationMode) X(Terminate) X(Reset) X(DoStep) \
    X(GetFloat64) X(SetFloat64) X(GetInt32) X(SetInt32) X(GetBoolean) X(SetBoolean) \
    X(GetFMUState) X(SetFMUState) X(FreeFMUState) X(SerializedFMUStateSize) \
    X(SerializeFMUState) X(DeserializeFMUState)

/* A call into pythonfmu3's library, from a thread that has a Python thread state. */
#define INNER(function) (embedded_python_attach(), forward.function)

/* The host's interpreter, or one started from this FMU's runtime (GUARD_STANDALONE:
 * bundled under resources/) or the builder's Python. */
static const char *const HOME_PATHS[] = {GUARD_HOME_PATHS};
static const embedded_python_build PYTHON = EMBEDDED_PYTHON_BUILD(HOME_PATHS);

static int resolve_forward(void *lib, const char *path, char *error, size_t size)
{
#define GUARD_RESOLVE(name) \
    if (embedded_python_symbol(lib, path, "fmi3" #name, (void **)&forward.name, error, \
                               size)) \
        return -1;
    FORWARDED_FUNCTIONS(GUARD_RESOLVE)
#undef GUARD_RESOLVE
    return 0;
}

/* ------------------------------------------------------------------------------------
 * Instances and the co-simulation state machine (FMI 3.0, section 4.2.4).
 * ---------------------------------------------------------------------------------- */

typedef enum {
    INSTANTIATED, INITIALIZATION_MODE, STEP_MODE, TERMINATED, ERROR, N_STATES
} state_t;

static const char *const STATE_NAMES[N_STATES] = {
    "Instantiated", "Initialization Mode", "Step Mode (after initialization)", "Terminated",
    "Error"};

#define S(state) (1u << (state))
#define ANY_STATE (S(N_STATES) - 1u)
#define GUARD_MAGIC 0x46474433u
#define STATE_MAGIC 0x46535433u

typedef struct {
    unsigned magic;
    char *name;
    char *resources;
    fmi3Boolean visible, logging_on;
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log;
    fmi3Instance inner;
    /* pythonfmu3 releases its Python objects when Python raises without forgetting
     * them: any later call into that instance, freeing included, reuses freed memory. */
    int inner_broken;
    state_t state;
    double time;
} instance_t;

/* An FMU state: pythonfmu3's, and the guard's own part of the instance. */
typedef struct {
    unsigned magic;
    fmi3FMUState inner;
    state_t state;
    double time;
} guard_state_t;

static instance_t *instance_of(fmi3Instance c)
{
    instance_t *g = c;
    return g && g->magic == GUARD_MAGIC ? g : NULL;
}

static void say_v(fmi3LogMessageCallback log, fmi3InstanceEnvironment environment,
                  fmi3Status status, const char *format, va_list args)
{
    if (!log)
        return;
    char message[1024];
    vsnprintf(message, sizeof message, format, args);
    log(environment, status, status == fmi3OK ? "logAll" : "logStatusError", message);
}

__attribute__((format(printf, 4, 5)))
static void say(fmi3LogMessageCallback log, fmi3InstanceEnvironment environment,
                fmi3Status status, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    say_v(log, environment, status, format, args);
    va_end(args);
}

/* Logs why a call is refused; returns fmi3Error, the status of every refusal. */
__attribute__((format(printf, 2, 3)))
static fmi3Status reject(instance_t *g, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    say_v(g->log, g->environment, fmi3Error, format, args);
    va_end(args);
    return fmi3Error;
}

static int allowed(instance_t *g, const char *function, unsigned states)
{
    if (states & S(g->state)) {
        if (g->state == ERROR && g->inner_broken) {
            reject(g, "%s: the Python model of instance '%s' failed earlier, so only "
                      "fmi3Reset and fmi3FreeInstance are possible", function, g->name);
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
    reject(g, "%s is not allowed in state %s of instance '%s'; it is allowed in: %s",
           function, STATE_NAMES[g->state], g->name, list);
    return 0;
}

/* Result of a forwarded call: fmi3Error and fmi3Fatal from pythonfmu3 mean Python
 * raised (its messages have been logged); the guard reports fmi3Error instead. */
static fmi3Status forwarded(instance_t *g, const char *function, fmi3Status status)
{
    if (status == fmi3Error || status == fmi3Fatal) {
        g->inner_broken = 1;
        g->state = ERROR;
        say(g->log, g->environment, fmi3Error, "%s failed in the Python model of instance "
            "'%s' (see the messages before this one); it can now only be reset or freed",
            function, g->name);
        return fmi3Error;
    }
    return status;
}

static fmi3Instance instantiate_forward(instance_t *g)
{
    return INNER(InstantiateCoSimulation)(g->name, GUARD_TOKEN, g->resources, g->visible,
                                          g->logging_on, fmi3False, fmi3False, NULL, 0,
                                          g->environment, g->log, NULL);
}

static void free_instance(instance_t *g)
{
    g->magic = 0;
    free(g->name);
    free(g->resources);
    free(g);
}

static int live_instances;

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)earlyReturnAllowed; /* this FMU never returns early */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate; /* nor calls back during a step */
    const char *name = instanceName && *instanceName ? instanceName : "";
#define REFUSE(...) do { \
        say(logMessage, instanceEnvironment, fmi3Error, __VA_ARGS__); return NULL; } while (0)
    if (!*name)
        REFUSE("fmi3InstantiateCoSimulation: instanceName must be a non-empty string");
    if (!instantiationToken || strcmp(instantiationToken, GUARD_TOKEN) != 0)
        REFUSE("fmi3InstantiateCoSimulation: instance '%s': instantiationToken '%s' is "
               "not this FMU's '%s' (another build of %s?)", name,
               instantiationToken ? instantiationToken : "(null)", GUARD_TOKEN,
               GUARD_MODEL_IDENTIFIER);
    if (eventModeUsed)
        REFUSE("fmi3InstantiateCoSimulation: instance '%s': eventModeUsed, but this FMU "
               "has no event mode (hasEventMode is false)", name);
    if (nRequiredIntermediateVariables)
        REFUSE("fmi3InstantiateCoSimulation: instance '%s': %zu required intermediate "
               "variables, but this FMU provides no intermediate update", name,
               nRequiredIntermediateVariables);
    if (!resourcePath || !*resourcePath)
        REFUSE("fmi3InstantiateCoSimulation: instance '%s': resourcePath is empty; "
               "expected the FMU's resources folder", name);
    char error[PATH_MAX + 512];
    if (embedded_python_start_build(&PYTHON, error, sizeof error) != 0)
        REFUSE("fmi3InstantiateCoSimulation: instance '%s': %s", name, error);
    /* Loaded on first use, so that a failure can be told through the host's logger. */
    if (!embedded_python_load_forward(GUARD_FORWARD_LIBRARY, resolve_forward, error,
                                      sizeof error))
        REFUSE("fmi3InstantiateCoSimulation: instance '%s': %s", name, error);
#undef REFUSE
    instance_t *g = calloc(1, sizeof *g);
    if (!g)
        return NULL;
    g->magic = GUARD_MAGIC;
    g->name = strdup(name);
    g->resources = strdup(resourcePath);
    g->visible = visible;
    g->logging_on = loggingOn;
    g->environment = instanceEnvironment;
    g->log = logMessage;
    g->state = INSTANTIATED;
    if (!g->name || !g->resources) {
        free_instance(g);
        return NULL;
    }
    g->inner = instantiate_forward(g);
    if (!g->inner) {
        say(logMessage, instanceEnvironment, fmi3Error, "fmi3InstantiateCoSimulation: "
            "instance '%s': the Python model could not be created", name);
        free_instance(g);
        return NULL;
    }
    __atomic_add_fetch(&live_instances, 1, __ATOMIC_SEQ_CST);
    if (loggingOn)
        say(logMessage, instanceEnvironment, fmi3OK, "fmi3InstantiateCoSimulation: "
            "instance '%s' runs on %s", name, embedded_python_origin());
    return g;
}

fmi3Instance fmi3InstantiateModelExchange(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage)
{
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    say(logMessage, instanceEnvironment, fmi3Error, "fmi3InstantiateModelExchange: "
        "instance '%s': %s is a co-simulation FMU only", instanceName ? instanceName : "",
        GUARD_MODEL_IDENTIFIER);
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    say(logMessage, instanceEnvironment, fmi3Error, "fmi3InstantiateScheduledExecution: "
        "instance '%s': %s is a co-simulation FMU only", instanceName ? instanceName : "",
        GUARD_MODEL_IDENTIFIER);
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c)
{
    instance_t *g = instance_of(c);
    if (!g)
        return;
    /* A broken pythonfmu3 instance is deliberately leaked: freeing it releases its
     * Python objects a second time. */
    if (!g->inner_broken)
        INNER(FreeInstance)(g->inner);
    free_instance(g);
    if (!__atomic_sub_fetch(&live_instances, 1, __ATOMIC_SEQ_CST))
        embedded_python_detach();
}

const char *fmi3GetVersion(void)
{
    return fmi3Version;
}

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, "fmi3SetDebugLogging", ANY_STATE))
        return fmi3Error;
    if (nCategories && !categories)
        return reject(g, "fmi3SetDebugLogging: categories is NULL with nCategories = %zu",
                      nCategories);
    for (size_t i = 0; i < nCategories; i++) {
        int known = 0;
        for (int k = 0; k < GUARD_N_LOG_CATEGORIES; k++)
            known |= categories[i] && strcmp(categories[i], GUARD_LOG_CATEGORIES[k]) == 0;
        if (!known)
            return reject(g, "fmi3SetDebugLogging: unknown log category '%s'",
                          categories[i] ? categories[i] : "(null)");
    }
    g->logging_on = loggingOn;
    return forwarded(g, "fmi3SetDebugLogging",
                     INNER(SetDebugLogging)(g->inner, loggingOn, nCategories, categories));
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, "fmi3EnterInitializationMode", S(INSTANTIATED)))
        return fmi3Error;
    if (toleranceDefined && !(isfinite(tolerance) && tolerance > 0))
        return reject(g, "fmi3EnterInitializationMode: tolerance %g must be finite and > 0",
                      tolerance);
    if (!isfinite(startTime))
        return reject(g, "fmi3EnterInitializationMode: startTime %g must be finite",
                      startTime);
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime > startTime))
        return reject(g, "fmi3EnterInitializationMode: stopTime %.17g must be finite and "
                         "after startTime %.17g", stopTime, startTime);
    /* pythonfmu3 drops the start time: the guard hands it to the model as a set of the
     * independent variable before initialization, a set it refuses to hosts. */
    if (startTime != 0.0) {
        const fmi3ValueReference time_vr = GUARD_N_VARIABLES - 1;
        fmi3Status set = forwarded(g, "fmi3EnterInitializationMode",
                                   INNER(SetFloat64)(g->inner, &time_vr, 1, &startTime, 1));
        if (set > fmi3Warning)
            return set;
    }
    fmi3Status status = forwarded(g, "fmi3EnterInitializationMode",
                                  INNER(EnterInitializationMode)(
                                      g->inner, toleranceDefined, tolerance, startTime,
                                      stopTimeDefined, stopTime));
    if (status <= fmi3Warning) {
        g->state = INITIALIZATION_MODE;
        g->time = startTime;
    }
    return status;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, "fmi3ExitInitializationMode", S(INITIALIZATION_MODE)))
        return fmi3Error;
    fmi3Status status = forwarded(g, "fmi3ExitInitializationMode",
                                  INNER(ExitInitializationMode)(g->inner));
    if (status <= fmi3Warning)
        g->state = STEP_MODE;
    return status;
}

static double time_tolerance(double t) { return 1e-9 * fmax(1.0, fabs(t)); }

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, "fmi3DoStep", S(STEP_MODE)))
        return fmi3Error;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        return reject(g, "fmi3DoStep: an output argument is NULL");
    const double t = currentCommunicationPoint, h = communicationStepSize;
    if (!(isfinite(h) && h > 0))
        return reject(g, "fmi3DoStep: communicationStepSize must be finite and > 0, got %g",
                      h);
    if (!(isfinite(t) && fabs(t - g->time) <= time_tolerance(g->time)))
        return reject(g, "fmi3DoStep: currentCommunicationPoint %.17g is not the current "
                         "time %.17g of instance '%s' (the start time, advanced by each "
                         "completed step)", t, g->time, g->name);
    /* pythonfmu3 sets neither of these two. */
    *eventHandlingNeeded = fmi3False;
    *earlyReturn = fmi3False;
    *terminateSimulation = fmi3False;
    *lastSuccessfulTime = t;
    fmi3Status status = forwarded(g, "fmi3DoStep",
                                  INNER(DoStep)(g->inner, t, h,
                                                noSetFMUStatePriorToCurrentPoint,
                                                eventHandlingNeeded, terminateSimulation,
                                                earlyReturn, lastSuccessfulTime));
    if (status <= fmi3Warning) {
        /* Anchored to the host's time, which was just checked against ours, so that
         * rounding does not accumulate between host and FMU over long runs. */
        g->time = t + h;
        *lastSuccessfulTime = t + h;
    }
    return status;
}

fmi3Status fmi3Terminate(fmi3Instance c)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, "fmi3Terminate", S(STEP_MODE)))
        return fmi3Error;
    fmi3Status status = forwarded(g, "fmi3Terminate", INNER(Terminate)(g->inner));
    if (status <= fmi3Warning)
        g->state = TERMINATED;
    return status;
}

fmi3Status fmi3Reset(fmi3Instance c)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    fmi3Status status = fmi3OK;
    if (g->inner_broken) {
        /* pythonfmu3's own reset would reuse the released objects: start a new one. */
        fmi3Instance fresh = instantiate_forward(g);
        if (!fresh)
            return reject(g, "fmi3Reset: the Python model of instance '%s' could not be "
                             "created again", g->name);
        g->inner = fresh;
        g->inner_broken = 0;
    } else {
        status = forwarded(g, "fmi3Reset", INNER(Reset)(g->inner));
        if (status > fmi3Warning)
            return status;
    }
    g->state = INSTANTIATED;
    g->time = 0.0;
    return status;
}

/* ------------------------------------------------------------------------------------
 * Variable access.
 * ---------------------------------------------------------------------------------- */

#define GET_STATES (S(INITIALIZATION_MODE) | S(STEP_MODE) | S(TERMINATED) | S(ERROR))
#define SET_STATES (S(INSTANTIATED) | S(INITIALIZATION_MODE) | S(STEP_MODE))

/* Checks the references of a get or set of `type` and that `nValues` is the number of
 * scalar values they hold. */
static fmi3Status check_references(instance_t *g, const char *function, int type,
                                   const fmi3ValueReference vr[], size_t nvr,
                                   const void *values, size_t nValues)
{
    if (nvr && (!vr || !values))
        return reject(g, "%s: valueReferences or values is NULL with nValueReferences = "
                         "%zu", function, nvr);
    size_t expected = 0;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= GUARD_N_VARIABLES)
            return reject(g, "%s: unknown value reference %u; this FMU has value "
                             "references 0 to %d", function, vr[i], GUARD_N_VARIABLES - 1);
        const guard_variable *v = &GUARD_VARIABLES[vr[i]];
        if (v->type != type)
            return reject(g, "%s: '%s' (value reference %u) is of type %s; use "
                             "fmi3Get%s/fmi3Set%s", function, v->name, vr[i],
                          TYPE_NAMES[v->type], TYPE_NAMES[v->type], TYPE_NAMES[v->type]);
        expected += v->size;
    }
    if (nValues != expected)
        return reject(g, "%s: nValues = %zu, but the variables hold %zu values", function,
                      nValues, expected);
    return fmi3OK;
}

static fmi3Status check_settable(instance_t *g, const char *function,
                                 const fmi3ValueReference vr[], size_t nvr)
{
    for (size_t i = 0; i < nvr; i++) {
        const guard_variable *v = &GUARD_VARIABLES[vr[i]];
        if (v->causality == GUARD_OUTPUT || v->causality == GUARD_INDEPENDENT)
            return reject(g, "%s: '%s' (value reference %u) is %s and cannot be set",
                          function, v->name, vr[i],
                          v->causality == GUARD_OUTPUT ? "an output" :
                          "the independent variable");
        if (v->causality == GUARD_PARAMETER && g->state == STEP_MODE)
            return reject(g, "%s: '%s' (value reference %u) is a fixed parameter and "
                             "cannot be set after initialization", function, v->name, vr[i]);
    }
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, "fmi3GetFloat64", GET_STATES)
        || check_references(g, "fmi3GetFloat64", GUARD_FLOAT64, vr, nvr, values, nValues))
        return fmi3Error;
    return forwarded(g, "fmi3GetFloat64",
                     INNER(GetFloat64)(g->inner, vr, nvr, values, nValues));
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, "fmi3SetFloat64", SET_STATES)
        || check_references(g, "fmi3SetFloat64", GUARD_FLOAT64, vr, nvr, values, nValues)
        || check_settable(g, "fmi3SetFloat64", vr, nvr))
        return fmi3Error;
    size_t k = 0;
    for (size_t i = 0; i < nvr; i++)
        for (unsigned e = 0; e < GUARD_VARIABLES[vr[i]].size; e++, k++)
            if (!isfinite(values[k]))
                return reject(g, "fmi3SetFloat64: '%s' element %u (value reference %u) "
                                 "must be finite, got %g", GUARD_VARIABLES[vr[i]].name,
                              e + 1, vr[i], values[k]);
    return forwarded(g, "fmi3SetFloat64",
                     INNER(SetFloat64)(g->inner, vr, nvr, values, nValues));
}

fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Int32 values[], size_t nValues)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, "fmi3GetInt32", GET_STATES)
        || check_references(g, "fmi3GetInt32", GUARD_INT32, vr, nvr, values, nValues))
        return fmi3Error;
    return forwarded(g, "fmi3GetInt32", INNER(GetInt32)(g->inner, vr, nvr, values, nValues));
}

fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Int32 values[], size_t nValues)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, "fmi3SetInt32", SET_STATES)
        || check_references(g, "fmi3SetInt32", GUARD_INT32, vr, nvr, values, nValues)
        || check_settable(g, "fmi3SetInt32", vr, nvr))
        return fmi3Error;
    return forwarded(g, "fmi3SetInt32", INNER(SetInt32)(g->inner, vr, nvr, values, nValues));
}

fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Boolean values[], size_t nValues)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, "fmi3GetBoolean", GET_STATES)
        || check_references(g, "fmi3GetBoolean", GUARD_BOOLEAN, vr, nvr, values, nValues))
        return fmi3Error;
    return forwarded(g, "fmi3GetBoolean",
                     INNER(GetBoolean)(g->inner, vr, nvr, values, nValues));
}

fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, "fmi3SetBoolean", SET_STATES)
        || check_references(g, "fmi3SetBoolean", GUARD_BOOLEAN, vr, nvr, values, nValues)
        || check_settable(g, "fmi3SetBoolean", vr, nvr))
        return fmi3Error;
    return forwarded(g, "fmi3SetBoolean",
                     INNER(SetBoolean)(g->inner, vr, nvr, values, nValues));
}

/* Accessors of the types this FMU has no variable of: nothing to get or set. */
static fmi3Status no_variable_of_type(fmi3Instance c, const char *function,
                                      const char *type, size_t nvr)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, function, ANY_STATE))
        return fmi3Error;
    if (nvr)
        return reject(g, "%s: this FMU has no %s variable", function, type);
    return fmi3OK;
}

#define GUARD_NO_TYPE(T, C) \
    fmi3Status fmi3Get##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                          C values[], size_t nValues) \
    { (void)vr, (void)values, (void)nValues; \
      return no_variable_of_type(c, "fmi3Get" #T, #T, nvr); } \
    fmi3Status fmi3Set##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                          const C values[], size_t nValues) \
    { (void)vr, (void)values, (void)nValues; \
      return no_variable_of_type(c, "fmi3Set" #T, #T, nvr); }

GUARD_NO_TYPE(Float32, fmi3Float32)
GUARD_NO_TYPE(Int8, fmi3Int8)
GUARD_NO_TYPE(UInt8, fmi3UInt8)
GUARD_NO_TYPE(Int16, fmi3Int16)
GUARD_NO_TYPE(UInt16, fmi3UInt16)
GUARD_NO_TYPE(UInt32, fmi3UInt32)
GUARD_NO_TYPE(Int64, fmi3Int64)
GUARD_NO_TYPE(UInt64, fmi3UInt64)
GUARD_NO_TYPE(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    (void)vr, (void)valueSizes, (void)values, (void)nValues;
    return no_variable_of_type(c, "fmi3GetBinary", "Binary", nvr);
}

fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues)
{
    (void)vr, (void)valueSizes, (void)values, (void)nValues;
    return no_variable_of_type(c, "fmi3SetBinary", "Binary", nvr);
}

fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Clock values[])
{
    (void)vr, (void)values;
    return no_variable_of_type(c, "fmi3GetClock", "Clock", nvr);
}

fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[])
{
    (void)vr, (void)values;
    return no_variable_of_type(c, "fmi3SetClock", "Clock", nvr);
}

/* ------------------------------------------------------------------------------------
 * FMU state: pythonfmu3's, wrapped with the guard's mode and time, so that restoring
 * a state restores what the guard allows next.
 * ---------------------------------------------------------------------------------- */

#define STATE_STATES (S(INITIALIZATION_MODE) | S(STEP_MODE) | S(TERMINATED))
enum { STATE_HEADER = 16 }; /* magic and mode (4 bytes each), time (8 bytes) */

static guard_state_t *state_of(instance_t *g, const char *function, fmi3FMUState s)
{
    guard_state_t *w = s;
    if (!w || w->magic != STATE_MAGIC) {
        reject(g, "%s: not an FMU state of this FMU", function);
        return NULL;
    }
    return w;
}

fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *FMUState)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, "fmi3GetFMUState", STATE_STATES | S(INSTANTIATED)))
        return fmi3Error;
    if (!FMUState)
        return reject(g, "fmi3GetFMUState: FMUState is NULL");
    guard_state_t *w = *FMUState;
    int fresh = !w;
    if (fresh) {
        if (!(w = calloc(1, sizeof *w)))
            return reject(g, "fmi3GetFMUState: out of memory");
        w->magic = STATE_MAGIC;
    } else if (!(w = state_of(g, "fmi3GetFMUState", w))) {
        return fmi3Error;
    }
    fmi3FMUState inner = NULL;
    fmi3Status status = forwarded(g, "fmi3GetFMUState", INNER(GetFMUState)(g->inner, &inner));
    if (status > fmi3Warning) {
        if (fresh)
            free(w);
        return status;
    }
    /* pythonfmu3 overwrites a state passed back to it without releasing what it held. */
    if (w->inner)
        INNER(FreeFMUState)(g->inner, &w->inner);
    w->inner = inner;
    w->state = g->state;
    w->time = g->time;
    *FMUState = w;
    return status;
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState FMUState)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, "fmi3SetFMUState", STATE_STATES | S(INSTANTIATED)))
        return fmi3Error;
    guard_state_t *w = state_of(g, "fmi3SetFMUState", FMUState);
    if (!w)
        return fmi3Error;
    fmi3Status status = forwarded(g, "fmi3SetFMUState", INNER(SetFMUState)(g->inner, w->inner));
    if (status <= fmi3Warning) {
        g->state = w->state;
        g->time = w->time;
    }
    return status;
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *FMUState)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!FMUState || !*FMUState)
        return fmi3OK;
    guard_state_t *w = state_of(g, "fmi3FreeFMUState", *FMUState);
    if (!w)
        return fmi3Error;
    fmi3Status status = fmi3OK;
    if (!g->inner_broken)
        status = forwarded(g, "fmi3FreeFMUState", INNER(FreeFMUState)(g->inner, &w->inner));
    w->magic = 0;
    free(w);
    *FMUState = NULL;
    return status;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState FMUState, size_t *size)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, "fmi3SerializedFMUStateSize", ANY_STATE))
        return fmi3Error;
    guard_state_t *w = state_of(g, "fmi3SerializedFMUStateSize", FMUState);
    if (!w || !size)
        return w ? reject(g, "fmi3SerializedFMUStateSize: size is NULL") : fmi3Error;
    size_t inner = 0;
    fmi3Status status = forwarded(g, "fmi3SerializedFMUStateSize",
                                  INNER(SerializedFMUStateSize)(g->inner, w->inner, &inner));
    if (status <= fmi3Warning)
        *size = STATE_HEADER + inner;
    return status;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, "fmi3SerializeFMUState", ANY_STATE))
        return fmi3Error;
    guard_state_t *w = state_of(g, "fmi3SerializeFMUState", FMUState);
    if (!w)
        return fmi3Error;
    /* pythonfmu3 copies `size` bytes whatever the state's length: more reads past it. */
    size_t inner = 0;
    fmi3Status status = forwarded(g, "fmi3SerializeFMUState",
                                  INNER(SerializedFMUStateSize)(g->inner, w->inner, &inner));
    if (status > fmi3Warning)
        return status;
    if (!serializedState || size != STATE_HEADER + inner)
        return reject(g, "fmi3SerializeFMUState: a buffer of %zu bytes for a state of %zu "
                         "bytes; fmi3SerializedFMUStateSize gives the size", size,
                      STATE_HEADER + inner);
    const unsigned magic = STATE_MAGIC, mode = (unsigned)w->state;
    memcpy(serializedState, &magic, 4);
    memcpy(serializedState + 4, &mode, 4);
    memcpy(serializedState + 8, &w->time, 8);
    return forwarded(g, "fmi3SerializeFMUState",
                     INNER(SerializeFMUState)(g->inner, w->inner,
                                              serializedState + STATE_HEADER, inner));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    if (!allowed(g, "fmi3DeserializeFMUState", ANY_STATE))
        return fmi3Error;
    unsigned magic = 0, mode = 0;
    if (serializedState && size >= STATE_HEADER) {
        memcpy(&magic, serializedState, 4);
        memcpy(&mode, serializedState + 4, 4);
    }
    if (magic != STATE_MAGIC || mode >= (unsigned)ERROR || !FMUState)
        return reject(g, "fmi3DeserializeFMUState: these %zu bytes are not a serialized "
                         "FMU state of %s", size, GUARD_MODEL_IDENTIFIER);
    guard_state_t *w = calloc(1, sizeof *w);
    if (!w)
        return reject(g, "fmi3DeserializeFMUState: out of memory");
    fmi3Status status = forwarded(g, "fmi3DeserializeFMUState",
                                  INNER(DeserializeFMUState)(g->inner,
                                                             serializedState + STATE_HEADER,
                                                             size - STATE_HEADER, &w->inner));
    if (status > fmi3Warning) {
        free(w);
        return status;
    }
    w->magic = STATE_MAGIC;
    w->state = (state_t)mode;
    memcpy(&w->time, serializedState + 8, 8);
    if (*FMUState)
        fmi3FreeFMUState(c, FMUState);
    *FMUState = w;
    return status;
}

/* ------------------------------------------------------------------------------------
 * What this co-simulation FMU does not provide.
 * ---------------------------------------------------------------------------------- */

static fmi3Status not_provided(fmi3Instance c, const char *function, const char *why)
{
    instance_t *g = instance_of(c);
    if (!g)
        return fmi3Error;
    return reject(g, "%s: %s", function, why);
}

#define NO_EVENT_MODE "this FMU has no event mode (hasEventMode is false)"
#define NO_CLOCKS "this FMU has no clocks"
#define CO_SIMULATION_ONLY "this FMU is a co-simulation FMU only"
#define NO_DERIVATIVES "this FMU provides no partial derivatives"

fmi3Status fmi3EnterEventMode(fmi3Instance c)
{
    return not_provided(c, "fmi3EnterEventMode", NO_EVENT_MODE);
}

fmi3Status fmi3EnterStepMode(fmi3Instance c)
{
    return not_provided(c, "fmi3EnterStepMode", NO_EVENT_MODE);
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime)
{
    (void)discreteStatesNeedUpdate, (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged, (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined, (void)nextEventTime;
    return not_provided(c, "fmi3UpdateDiscreteStates", NO_EVENT_MODE);
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance c)
{
    return not_provided(c, "fmi3EnterConfigurationMode",
                        "this FMU has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance c)
{
    return not_provided(c, "fmi3ExitConfigurationMode",
                        "this FMU has no structural parameters");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr,
                                               size_t *nDependencies)
{
    (void)vr, (void)nDependencies;
    return not_provided(c, "fmi3GetNumberOfVariableDependencies",
                        "the dependencies are in modelDescription.xml");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies)
{
    (void)dependent, (void)elementIndicesOfDependent, (void)independents;
    (void)elementIndicesOfIndependents, (void)dependencyKinds, (void)nDependencies;
    return not_provided(c, "fmi3GetVariableDependencies",
                        "the dependencies are in modelDescription.xml");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[],
                                        size_t nSensitivity)
{
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed;
    (void)sensitivity, (void)nSensitivity;
    return not_provided(c, "fmi3GetDirectionalDerivative", NO_DERIVATIVES);
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed;
    (void)sensitivity, (void)nSensitivity;
    return not_provided(c, "fmi3GetAdjointDerivative", NO_DERIVATIVES);
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[],
                                    size_t nvr, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues)
{
    (void)vr, (void)nvr, (void)orders, (void)values, (void)nValues;
    return not_provided(c, "fmi3GetOutputDerivatives", NO_DERIVATIVES);
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
{
    (void)vr, (void)nvr, (void)intervals, (void)qualifiers;
    return not_provided(c, "fmi3GetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[],
                                   size_t nvr, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[])
{
    (void)vr, (void)nvr, (void)counters, (void)resolutions, (void)qualifiers;
    return not_provided(c, "fmi3GetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 shifts[])
{
    (void)vr, (void)nvr, (void)shifts;
    return not_provided(c, "fmi3GetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return not_provided(c, "fmi3GetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[])
{
    (void)vr, (void)nvr, (void)intervals;
    return not_provided(c, "fmi3SetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[],
                                   size_t nvr, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return not_provided(c, "fmi3SetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[])
{
    (void)vr, (void)nvr, (void)shifts;
    return not_provided(c, "fmi3SetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return not_provided(c, "fmi3SetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c)
{
    return not_provided(c, "fmi3EvaluateDiscreteStates", NO_CLOCKS);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference, (void)activationTime;
    return not_provided(c, "fmi3ActivateModelPartition", NO_CLOCKS);
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c)
{
    return not_provided(c, "fmi3EnterContinuousTimeMode", CO_SIMULATION_ONLY);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    return not_provided(c, "fmi3CompletedIntegratorStep", CO_SIMULATION_ONLY);
}

fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time)
{
    (void)time;
    return not_provided(c, "fmi3SetTime", CO_SIMULATION_ONLY);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    (void)continuousStates, (void)nContinuousStates;
    return not_provided(c, "fmi3SetContinuousStates", CO_SIMULATION_ONLY);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    (void)derivatives, (void)nContinuousStates;
    return not_provided(c, "fmi3GetContinuousStateDerivatives", CO_SIMULATION_ONLY);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators)
{
    (void)eventIndicators, (void)nEventIndicators;
    return not_provided(c, "fmi3GetEventIndicators", CO_SIMULATION_ONLY);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    (void)continuousStates, (void)nContinuousStates;
    return not_provided(c, "fmi3GetContinuousStates", CO_SIMULATION_ONLY);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 nominals[],
                                             size_t nContinuousStates)
{
    (void)nominals, (void)nContinuousStates;
    return not_provided(c, "fmi3GetNominalsOfContinuousStates", CO_SIMULATION_ONLY);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *nEventIndicators)
{
    (void)nEventIndicators;
    return not_provided(c, "fmi3GetNumberOfEventIndicators", CO_SIMULATION_ONLY);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *nContinuousStates)
{
    (void)nContinuousStates;
    return not_provided(c, "fmi3GetNumberOfContinuousStates", CO_SIMULATION_ONLY);
}
