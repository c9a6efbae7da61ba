/* Tank: a small FMI 2.0 co-simulation FMU in plain C, written for the tests as a
 * third-party FMU would be: it depends on neither pythonfmu nor this project.
 *
 * A tank fills at `inflow` (m3/s) while the Enumeration input `valve` is open:
 *
 *     volume(t_k + h) = volume(t_k) + inflow * h
 *
 * When the volume reaches `capacity` inside a step, the model has ended: fmi2DoStep
 * stops at that instant, returns fmi2Discard, and fmi2GetBooleanStatus(fmi2Terminated)
 * is true, with fmi2GetRealStatus(fmi2LastSuccessfulTime) the time the tank filled.
 *
 * Like many minimal FMUs it does not police its caller: it checks value references
 * and the GUID, nothing else (no call-sequence or NaN checks).
 *
 * Value references:  Real 0 inflow, 1 volume, 2 capacity, 3 v0;
 *                    Integer 0 steps, 1 valve (Enumeration), 2 valve_state (Enumeration);
 *                    Boolean 0 full.
 */
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;

typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum {
    fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated
} fmi2StatusKind;

typedef struct {
    void (*logger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))
#define GUID "{5b0c7a52-9d2e-4c61-8f3a-7e1d2c4b9a10}"

enum { CLOSED = 1, OPEN = 2 };

typedef struct {
    double time, inflow, volume, capacity, v0;
    int steps, valve, valve_state, full, terminated;
} State;

typedef struct {
    State s;
    char name[128];
    fmi2CallbackFunctions cb;
    int logging;
} Tank;

static void start_values(State *s)
{
    memset(s, 0, sizeof *s);
    s->capacity = 1.0;
    s->valve = OPEN;
    s->valve_state = OPEN;
}

static void say(Tank *t, fmi2Status status, const char *category, const char *text)
{
    if (t->cb.logger && (t->logging || status >= fmi2Error))
        t->cb.logger(t->cb.componentEnvironment, t->name, status, category, "%s", text);
}

static fmi2Status unknown_reference(Tank *t, const char *function, fmi2ValueReference vr)
{
    char text[160];
    snprintf(text, sizeof text, "%s: unknown value reference %u", function, vr);
    say(t, fmi2Error, "logStatusError", text);
    return fmi2Error;
}

/* ------------------------------------------------------------------ common */
EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                      const fmi2String categories[])
{
    (void)n; (void)categories;
    ((Tank *)c)->logging = on;
    return fmi2OK;
}

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                     fmi2String resources, const fmi2CallbackFunctions *cb,
                                     fmi2Boolean visible, fmi2Boolean logging)
{
    (void)resources; (void)visible;
    if (type != fmi2CoSimulation || !guid || strcmp(guid, GUID) != 0) {
        if (cb && cb->logger)
            cb->logger(cb->componentEnvironment, name, fmi2Error, "logStatusError",
                       "fmi2Instantiate: wrong GUID or FMU type");
        return NULL;
    }
    Tank *t = calloc(1, sizeof *t);
    if (!t)
        return NULL;
    strncpy(t->name, name ? name : "", sizeof t->name - 1);
    t->cb = *cb;
    t->logging = logging;
    start_values(&t->s);
    return t;
}

EXPORT void fmi2FreeInstance(fmi2Component c) { free(c); }

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolerance_defined,
                                      fmi2Real tolerance, fmi2Real start,
                                      fmi2Boolean stop_defined, fmi2Real stop)
{
    (void)tolerance_defined; (void)tolerance; (void)stop_defined; (void)stop;
    ((Tank *)c)->s.time = start;
    return fmi2OK;
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    State *s = &((Tank *)c)->s;
    s->volume = s->v0;
    s->valve_state = s->valve;
    s->full = s->volume >= s->capacity;
    return fmi2OK;
}

EXPORT fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    start_values(&((Tank *)c)->s);
    return fmi2OK;
}

/* ------------------------------------------------------------------ values */
static double *real_of(State *s, fmi2ValueReference vr)
{
    switch (vr) {
    case 0: return &s->inflow;
    case 1: return &s->volume;
    case 2: return &s->capacity;
    case 3: return &s->v0;
    default: return NULL;
    }
}

static int *integer_of(State *s, fmi2ValueReference vr)
{
    switch (vr) {
    case 0: return &s->steps;
    case 1: return &s->valve;
    case 2: return &s->valve_state;
    default: return NULL;
    }
}

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              fmi2Real value[])
{
    for (size_t k = 0; k < n; k++) {
        double *p = real_of(&((Tank *)c)->s, vr[k]);
        if (!p)
            return unknown_reference(c, "fmi2GetReal", vr[k]);
        value[k] = *p;
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              const fmi2Real value[])
{
    for (size_t k = 0; k < n; k++) {
        double *p = real_of(&((Tank *)c)->s, vr[k]);
        if (!p)
            return unknown_reference(c, "fmi2SetReal", vr[k]);
        *p = value[k];
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 fmi2Integer value[])
{
    for (size_t k = 0; k < n; k++) {
        int *p = integer_of(&((Tank *)c)->s, vr[k]);
        if (!p)
            return unknown_reference(c, "fmi2GetInteger", vr[k]);
        value[k] = *p;
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 const fmi2Integer value[])
{
    for (size_t k = 0; k < n; k++) {
        int *p = integer_of(&((Tank *)c)->s, vr[k]);
        if (!p)
            return unknown_reference(c, "fmi2SetInteger", vr[k]);
        *p = value[k];
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 fmi2Boolean value[])
{
    for (size_t k = 0; k < n; k++) {
        if (vr[k] != 0)
            return unknown_reference(c, "fmi2GetBoolean", vr[k]);
        value[k] = ((Tank *)c)->s.full;
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 const fmi2Boolean value[])
{
    (void)value;
    return n ? unknown_reference(c, "fmi2SetBoolean", vr[0]) : fmi2OK;
}

EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                fmi2String value[])
{
    (void)value;
    return n ? unknown_reference(c, "fmi2GetString", vr[0]) : fmi2OK;
}

EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                const fmi2String value[])
{
    (void)value;
    return n ? unknown_reference(c, "fmi2SetString", vr[0]) : fmi2OK;
}

/* ------------------------------------------------------------------ state */
EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    State *copy = *state ? *state : malloc(sizeof *copy);
    if (!copy)
        return fmi2Error;
    *copy = ((Tank *)c)->s;
    *state = copy;
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    ((Tank *)c)->s = *(State *)state;
    return fmi2OK;
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    (void)c;
    free(*state);
    *state = NULL;
    return fmi2OK;
}

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    (void)c; (void)state;
    *size = sizeof(State);
    return fmi2OK;
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                        size_t size)
{
    if (size < sizeof(State)) {
        say(c, fmi2Error, "logStatusError", "fmi2SerializeFMUstate: buffer too small");
        return fmi2Error;
    }
    memcpy(bytes, state, sizeof(State));
    return fmi2OK;
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                          fmi2FMUstate *state)
{
    if (size != sizeof(State)) {
        say(c, fmi2Error, "logStatusError", "fmi2DeSerializeFMUstate: wrong size");
        return fmi2Error;
    }
    State *copy = malloc(sizeof *copy);
    if (!copy)
        return fmi2Error;
    memcpy(copy, bytes, sizeof *copy);
    *state = copy;
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                               size_t nu, const fmi2ValueReference z[],
                                               size_t nz, const fmi2Real du[], fmi2Real dz[])
{
    (void)u; (void)nu; (void)z; (void)nz; (void)du; (void)dz;
    say(c, fmi2Error, "logStatusError", "fmi2GetDirectionalDerivative: not provided");
    return fmi2Error;
}

/* ------------------------------------------------------------------ co-simulation */
EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                              size_t n, const fmi2Integer order[],
                                              const fmi2Real value[])
{
    (void)vr; (void)n; (void)order; (void)value;
    say(c, fmi2Error, "logStatusError", "fmi2SetRealInputDerivatives: not provided");
    return fmi2Error;
}

EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                               size_t n, const fmi2Integer order[],
                                               fmi2Real value[])
{
    (void)vr; (void)n; (void)order; (void)value;
    say(c, fmi2Error, "logStatusError", "fmi2GetRealOutputDerivatives: not provided");
    return fmi2Error;
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean reset)
{
    (void)reset;
    Tank *tank = c;
    State *s = &tank->s;
    if (s->terminated) {
        say(tank, fmi2Error, "logStatusError", "fmi2DoStep: the tank is full, the model ended");
        return fmi2Error;
    }
    double rate = s->valve == OPEN ? s->inflow : 0.0;
    s->valve_state = s->valve;
    s->steps += 1;
    if (rate > 0.0 && s->volume + rate * h >= s->capacity) {
        s->time = t + (s->capacity - s->volume) / rate;
        s->volume = s->capacity;
        s->full = 1;
        s->terminated = 1;
        say(tank, fmi2Discard, "logStatusDiscard", "the tank is full: the model ends here");
        return fmi2Discard;
    }
    s->volume += rate * h;
    s->time = t + h;
    return fmi2OK;
}

EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }

EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Status *value)
{
    (void)c; (void)kind; (void)value;
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real *value)
{
    if (kind != fmi2LastSuccessfulTime)
        return fmi2Discard;
    *value = ((Tank *)c)->s.time;
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind kind,
                                       fmi2Integer *value)
{
    (void)c; (void)kind; (void)value;
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind kind,
                                       fmi2Boolean *value)
{
    if (kind != fmi2Terminated)
        return fmi2Discard;
    *value = ((Tank *)c)->s.terminated;
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind kind,
                                      fmi2String *value)
{
    (void)c; (void)kind; (void)value;
    return fmi2Discard;
}
