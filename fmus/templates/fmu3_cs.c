${header}
#define _DEFAULT_SOURCE 1
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

${defines}

/* the independent variable `time`: the value reference after the parameters */
#define VR_TIME NVARS

/* ------------------------------------------------------------------------ FMI 3.0 prelude of fmu_cs_common.c */
typedef fmi3Status Status;
#define ST_OK fmi3OK
#define ST_ERROR fmi3Error
#define ST_DISCARD fmi3Discard      /* do_step: a stop block ended the simulation (terminateSimulation) */
typedef fmi3ValueReference ValueRef;
#define VR_LAST VR_TIME             /* fmi3GetFloat64: the variables and the time */
#define FMI_STOP_CALL "fmi3EnterInitializationMode"
#define FMI_EXIT_CALL "fmi3ExitInitializationMode"
#define DOSTEP_AFTER_INIT_ONLY 1
#define FMI_SIZE_CALL "fmi3SerializedFMUStateSize"
#define SERIAL_MAGIC "SWFMUS3"
#define SNAPSHOT_TAG 0x53574633u
#define SERIAL_KIND "simwire FMI 3.0 FMU state"
#define GUID_WORD "instantiation token"
#define REAL_TYPE "Float64"

/* the instance's callbacks */
typedef struct {
    fmi3LogMessageCallback logger;
    fmi3InstanceEnvironment env;
} Host;

static int host_can_log(const Host *h) { return h->logger != NULL; }

/* FMI 3.0's logger takes the message itself (no format): logmsg formats it */
static void host_log(const Host *h, const char *name, Status status, const char *category, const char *text)
{
    (void) name;
    h->logger(h->env, status, category, text);
}

/* ------------------------------------------------------------------------ the step (simwire.native) */
${member}

${common}

/* ------------------------------------------------------------------------ FMI 3.0 */
const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cats[])
{
    (void) n; (void) cats;
    ((Model *) c)->logging = on;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources,
                                         fmi3Boolean visible, fmi3Boolean logging, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed, const fmi3ValueReference required[],
                                         size_t nRequired, fmi3InstanceEnvironment env,
                                         fmi3LogMessageCallback logger, fmi3IntermediateUpdateCallback update)
{
    Model *m;
    char text[512];
    (void) resources; (void) visible; (void) earlyReturnAllowed; (void) required; (void) update;
    text[0] = 0;
    if (!token || strcmp(token, MODEL_GUID) != 0)
        snprintf(text, sizeof text, "instantiation token %s does not match %s", token ? token : "(null)",
                 MODEL_GUID);
    else if (eventModeUsed)
        snprintf(text, sizeof text, "%s has no event mode (hasEventMode=\"false\"): instantiate it with "
                 "eventModeUsed = false", MODEL_NAME);
    else if (nRequired > 0)
        snprintf(text, sizeof text, "%s provides no intermediate updates (providesIntermediateUpdate="
                 "\"false\"): %lu required intermediate variables refused", MODEL_NAME,
                 (unsigned long) nRequired);
    if (text[0]) {
        if (logger) logger(env, fmi3Error, "logStatusError", text);
        return NULL;
    }
    m = new_model(name, logging);
    if (!m) return NULL;
    m->host.logger = logger;
    m->host.env = env;
    return m;
}

static fmi3Instance not_cosimulation(fmi3String name, fmi3InstanceEnvironment env, fmi3LogMessageCallback logger,
                                     const char *what)
{
    char text[256];
    (void) name;
    snprintf(text, sizeof text, "%s: %s supports co-simulation only", what, MODEL_NAME);
    if (logger) logger(env, fmi3Error, "logStatusError", text);
    return NULL;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resources,
                                          fmi3Boolean visible, fmi3Boolean logging, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback logger)
{
    (void) token; (void) resources; (void) visible; (void) logging;
    return not_cosimulation(name, env, logger, "fmi3InstantiateModelExchange");
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resources,
                                               fmi3Boolean visible, fmi3Boolean logging,
                                               fmi3InstanceEnvironment env, fmi3LogMessageCallback logger,
                                               fmi3ClockUpdateCallback clock, fmi3LockPreemptionCallback lock,
                                               fmi3UnlockPreemptionCallback unlock)
{
    (void) token; (void) resources; (void) visible; (void) logging; (void) clock; (void) lock; (void) unlock;
    return not_cosimulation(name, env, logger, "fmi3InstantiateScheduledExecution");
}

void fmi3FreeInstance(fmi3Instance c) { free(c); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDefined, fmi3Float64 tol,
                                       fmi3Float64 start, fmi3Boolean stopDefined, fmi3Float64 stop)
{
    Model *m = (Model *) c;
    (void) tolDefined; (void) tol;
    if (setup_times(m, start, stopDefined, stop, "fmi3EnterInitializationMode") != fmi3OK) return fmi3Error;
    enter_initialization(m);
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) { exit_initialization((Model *) c); return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance c) { (void) c; return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance c) { reset_values((Model *) c); return fmi3OK; }

/* every variable is a Float64 scalar: as many values as value references */
static int scalars(Model *m, const char *what, size_t nvr, size_t nValues)
{
    if (nValues == nvr) return 1;
    logmsg(m, fmi3Error, "logStatusError", "%s: %lu values for %lu value references (every variable of "
           "%s is a scalar)", what, (unsigned long) nValues, (unsigned long) nvr, MODEL_NAME);
    return 0;
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 value[],
                          size_t nValues)
{
    if (!scalars((Model *) c, "fmi3GetFloat64", nvr, nValues)) return fmi3Error;
    return get_reals((Model *) c, vr, nvr, value, "fmi3GetFloat64");
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 value[],
                          size_t nValues)
{
    if (!scalars((Model *) c, "fmi3SetFloat64", nvr, nValues)) return fmi3Error;
    return set_reals((Model *) c, vr, nvr, value, "fmi3SetFloat64");
}

/* do_step (fmu_cs_common.c, as fmi2DoStep): no events, no early return; terminateSimulation
   when a stop block of the diagram ended the simulation, and lastSuccessfulTime is where the
   FMU is (the end of the step; the stop's grid point; where it was on an error). */
fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 step, fmi3Boolean noPrior,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    Model *m = (Model *) c;
    fmi3Status st = do_step(m, t, step, "fmi3DoStep");
    const int ended = st == fmi3Discard && m->ended;
    (void) noPrior;
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    /* a stop block ended the simulation at lastSuccessfulTime: an OK step that asks to
       terminate (no early return: the importer may not allow it) */
    if (terminateSimulation) *terminateSimulation = ended ? fmi3True : fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = now(m);
    return ended ? fmi3OK : st;
}

/* ------------------------------------------------------------------------ FMU state (fmu_cs_common.c) */
fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *s) { return get_state((Model *) c, s, "fmi3GetFMUState"); }
fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState s) { return set_state((Model *) c, s, "fmi3SetFMUState"); }
fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *s) { return free_state((Model *) c, s, "fmi3FreeFMUState"); }
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState s, size_t *n)
{ return state_size((Model *) c, s, n, "fmi3SerializedFMUStateSize"); }
fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState s, fmi3Byte b[], size_t n)
{ return serialize_state((Model *) c, s, (unsigned char *) b, n, "fmi3SerializeFMUState"); }
fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte b[], size_t n, fmi3FMUState *s)
{ return deserialize_state((Model *) c, (const unsigned char *) b, n, s, "fmi3DeserializeFMUState"); }

/* ------------------------------------------------------------------------ unsupported */
/* FMPy (and other importers) bind every FMI 3.0 function: the ones this FMU does not
   provide are here, each returning fmi3Error with a logged reason. */
static fmi3Status unsupported(fmi3Instance c, const char *what)
{
    logmsg((Model *) c, fmi3Error, "logStatusError", "%s is not supported by %s (a co-simulation FMU "
           "without events, clocks or derivatives)", what, MODEL_NAME);
    return fmi3Error;
}

#define GETSET(NAME, TYPE) \
fmi3Status fmi3Get##NAME(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, TYPE v[], size_t nv) \
{ (void) vr; (void) v; (void) nv; return none((Model *) c, nvr, "fmi3Get" #NAME); } \
fmi3Status fmi3Set##NAME(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const TYPE v[], size_t nv) \
{ (void) vr; (void) v; (void) nv; return none((Model *) c, nvr, "fmi3Set" #NAME); }

GETSET(Float32, fmi3Float32)
GETSET(Int8, fmi3Int8)
GETSET(UInt8, fmi3UInt8)
GETSET(Int16, fmi3Int16)
GETSET(UInt16, fmi3UInt16)
GETSET(Int32, fmi3Int32)
GETSET(UInt32, fmi3UInt32)
GETSET(Int64, fmi3Int64)
GETSET(UInt64, fmi3UInt64)
GETSET(Boolean, fmi3Boolean)
GETSET(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, size_t sizes[],
                         fmi3Binary v[], size_t nv)
{ (void) vr; (void) sizes; (void) v; (void) nv; return none((Model *) c, nvr, "fmi3GetBinary"); }
fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const size_t sizes[],
                         const fmi3Binary v[], size_t nv)
{ (void) vr; (void) sizes; (void) v; (void) nv; return none((Model *) c, nvr, "fmi3SetBinary"); }
fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Clock v[])
{ (void) vr; (void) v; return none((Model *) c, nvr, "fmi3GetClock"); }
fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock v[])
{ (void) vr; (void) v; return none((Model *) c, nvr, "fmi3SetClock"); }

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr, size_t *n)
{ (void) vr; (void) n; return unsupported(c, "fmi3GetNumberOfVariableDependencies (see ModelStructure)"); }
fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent, size_t elementsOfDependent[],
                                       fmi3ValueReference independents[], size_t elementsOfIndependents[],
                                       fmi3DependencyKind kinds[], size_t n)
{
    (void) dependent; (void) elementsOfDependent; (void) independents; (void) elementsOfIndependents;
    (void) kinds; (void) n;
    return unsupported(c, "fmi3GetVariableDependencies (see ModelStructure)");
}

#define DERIVATIVE(NAME) \
fmi3Status fmi3Get##NAME(fmi3Instance c, const fmi3ValueReference unknowns[], size_t nUnknowns, \
                         const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], \
                         size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) \
{ \
    (void) unknowns; (void) nUnknowns; (void) knowns; (void) nKnowns; (void) seed; (void) nSeed; \
    (void) sensitivity; (void) nSensitivity; \
    return unsupported(c, "fmi3Get" #NAME); \
}

DERIVATIVE(DirectionalDerivative)
DERIVATIVE(AdjointDerivative)

fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) { return unsupported(c, "fmi3EnterConfigurationMode"); }
fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) { return unsupported(c, "fmi3ExitConfigurationMode"); }
fmi3Status fmi3EnterEventMode(fmi3Instance c) { return unsupported(c, "fmi3EnterEventMode"); }
fmi3Status fmi3EnterStepMode(fmi3Instance c) { return unsupported(c, "fmi3EnterStepMode"); }
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) { return unsupported(c, "fmi3EvaluateDiscreteStates"); }
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *needUpdate, fmi3Boolean *terminate,
                                    fmi3Boolean *nominalsChanged, fmi3Boolean *valuesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime)
{
    (void) needUpdate; (void) terminate; (void) nominalsChanged; (void) valuesChanged;
    (void) nextEventTimeDefined; (void) nextEventTime;
    return unsupported(c, "fmi3UpdateDiscreteStates");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
{ (void) vr; (void) intervals; (void) qualifiers; return none((Model *) c, nvr, "fmi3GetIntervalDecimal"); }
fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
{ (void) vr; (void) counters; (void) resolutions; (void) qualifiers; return none((Model *) c, nvr, "fmi3GetIntervalFraction"); }
fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 shifts[])
{ (void) vr; (void) shifts; return none((Model *) c, nvr, "fmi3GetShiftDecimal"); }
fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{ (void) vr; (void) counters; (void) resolutions; return none((Model *) c, nvr, "fmi3GetShiftFraction"); }
fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[])
{ (void) vr; (void) intervals; return none((Model *) c, nvr, "fmi3SetIntervalDecimal"); }
fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{ (void) vr; (void) counters; (void) resolutions; return none((Model *) c, nvr, "fmi3SetIntervalFraction"); }
fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 shifts[])
{ (void) vr; (void) shifts; return none((Model *) c, nvr, "fmi3SetShiftDecimal"); }
fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{ (void) vr; (void) counters; (void) resolutions; return none((Model *) c, nvr, "fmi3SetShiftFraction"); }

/* model exchange */
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) { return unsupported(c, "fmi3EnterContinuousTimeMode"); }
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noPrior, fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminate)
{ (void) noPrior; (void) enterEventMode; (void) terminate; return unsupported(c, "fmi3CompletedIntegratorStep"); }
fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 t) { (void) t; return unsupported(c, "fmi3SetTime"); }
fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t n)
{ (void) x; (void) n; return unsupported(c, "fmi3SetContinuousStates"); }
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 dx[], size_t n)
{ (void) dx; (void) n; return unsupported(c, "fmi3GetContinuousStateDerivatives"); }
fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 z[], size_t n)
{ (void) z; (void) n; return unsupported(c, "fmi3GetEventIndicators"); }
fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n)
{ (void) x; (void) n; return unsupported(c, "fmi3GetContinuousStates"); }
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 nominals[], size_t n)
{ (void) nominals; (void) n; return unsupported(c, "fmi3GetNominalsOfContinuousStates"); }
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n)
{ (void) n; return unsupported(c, "fmi3GetNumberOfEventIndicators"); }
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n)
{ (void) n; return unsupported(c, "fmi3GetNumberOfContinuousStates"); }

/* co-simulation and scheduled execution */
fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues)
{
    (void) vr; (void) nvr; (void) orders; (void) values; (void) nValues;
    return unsupported(c, "fmi3GetOutputDerivatives (maxOutputDerivativeOrder=\"0\")");
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clock, fmi3Float64 t)
{ (void) clock; (void) t; return unsupported(c, "fmi3ActivateModelPartition"); }
