/* The FMI 2.0 co-simulation C interface: types, constants and the exported function
 * signatures, declared here from the standard's text so that the guard needs no
 * third-party headers. Only what the guard and its C host use is declared. */
#ifndef UVMS_FMI2_ABI_H
#define UVMS_FMI2_ABI_H

#include <stddef.h>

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

#define fmi2True 1
#define fmi2False 0

typedef enum {
    fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending
} fmi2Status;

typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;

typedef enum {
    fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated
} fmi2StatusKind;

/* The message is a printf format; arguments follow it. */
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment env, fmi2String instanceName,
                                   fmi2Status status, fmi2String category,
                                   fmi2String message, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t count, size_t size);
typedef void (*fmi2CallbackFreeMemory)(void *object);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment env, fmi2Status status);

typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocateMemory;
    fmi2CallbackFreeMemory freeMemory;
    fmi2StepFinished stepFinished;
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#ifndef FMI2_EXPORT
#define FMI2_EXPORT
#endif

/* X-macro over every co-simulation function: X(return type, name, parameters). The
 * guard uses it to declare its exports and the table of forwarded functions alike. */
#define FMI2_COSIMULATION_FUNCTIONS(X) \
    X(const char *, fmi2GetTypesPlatform, (void)) \
    X(const char *, fmi2GetVersion, (void)) \
    X(fmi2Status, fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean loggingOn, \
      size_t nCategories, const fmi2String categories[])) \
    X(fmi2Component, fmi2Instantiate, (fmi2String instanceName, fmi2Type fmuType, \
      fmi2String fmuGUID, fmi2String fmuResourceLocation, \
      const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean loggingOn)) \
    X(void, fmi2FreeInstance, (fmi2Component c)) \
    X(fmi2Status, fmi2SetupExperiment, (fmi2Component c, fmi2Boolean toleranceDefined, \
      fmi2Real tolerance, fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)) \
    X(fmi2Status, fmi2EnterInitializationMode, (fmi2Component c)) \
    X(fmi2Status, fmi2ExitInitializationMode, (fmi2Component c)) \
    X(fmi2Status, fmi2Terminate, (fmi2Component c)) \
    X(fmi2Status, fmi2Reset, (fmi2Component c)) \
    X(fmi2Status, fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
      fmi2Real value[])) \
    X(fmi2Status, fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], \
      size_t nvr, fmi2Integer value[])) \
    X(fmi2Status, fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], \
      size_t nvr, fmi2Boolean value[])) \
    X(fmi2Status, fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], \
      size_t nvr, fmi2String value[])) \
    X(fmi2Status, fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
      const fmi2Real value[])) \
    X(fmi2Status, fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], \
      size_t nvr, const fmi2Integer value[])) \
    X(fmi2Status, fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], \
      size_t nvr, const fmi2Boolean value[])) \
    X(fmi2Status, fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], \
      size_t nvr, const fmi2String value[])) \
    X(fmi2Status, fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *state)) \
    X(fmi2Status, fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate state)) \
    X(fmi2Status, fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *state)) \
    X(fmi2Status, fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate state, \
      size_t *size)) \
    X(fmi2Status, fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate state, \
      fmi2Byte serializedState[], size_t size)) \
    X(fmi2Status, fmi2DeSerializeFMUstate, (fmi2Component c, \
      const fmi2Byte serializedState[], size_t size, fmi2FMUstate *state)) \
    X(fmi2Status, fmi2GetDirectionalDerivative, (fmi2Component c, \
      const fmi2ValueReference vUnknown_ref[], size_t nUnknown, \
      const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[], \
      fmi2Real dvUnknown[])) \
    X(fmi2Status, fmi2SetRealInputDerivatives, (fmi2Component c, \
      const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[], \
      const fmi2Real value[])) \
    X(fmi2Status, fmi2GetRealOutputDerivatives, (fmi2Component c, \
      const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[], \
      fmi2Real value[])) \
    X(fmi2Status, fmi2DoStep, (fmi2Component c, fmi2Real currentCommunicationPoint, \
      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)) \
    X(fmi2Status, fmi2CancelStep, (fmi2Component c)) \
    X(fmi2Status, fmi2GetStatus, (fmi2Component c, const fmi2StatusKind s, \
      fmi2Status *value)) \
    X(fmi2Status, fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind s, \
      fmi2Real *value)) \
    X(fmi2Status, fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind s, \
      fmi2Integer *value)) \
    X(fmi2Status, fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind s, \
      fmi2Boolean *value)) \
    X(fmi2Status, fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind s, \
      fmi2String *value))

#define FMI2_DECLARE(ret, name, params) FMI2_EXPORT ret name params;
FMI2_COSIMULATION_FUNCTIONS(FMI2_DECLARE)
#undef FMI2_DECLARE

#endif
