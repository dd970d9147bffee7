${header}
#define _DEFAULT_SOURCE 1
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

${defines}

/* ------------------------------------------------------------------------ FMI 2.0 prelude of fmu_cs_common.c */
typedef fmi2Status Status;
#define ST_OK fmi2OK
#define ST_ERROR fmi2Error
#define ST_DISCARD fmi2Discard      /* do_step: a stop block ended the simulation */
typedef fmi2ValueReference ValueRef;
#define VR_LAST (NVARS - 1)         /* fmi2GetReal: the variables */
#define FMI_STOP_CALL "fmi2SetupExperiment"
#define FMI_EXIT_CALL "fmi2ExitInitializationMode"
#define DOSTEP_AFTER_INIT_ONLY 0
#define FMI_SIZE_CALL "fmi2SerializedFMUstateSize"
#define SERIAL_MAGIC "SWFMUST"
#define SNAPSHOT_TAG 0x53574653u
#define SERIAL_KIND "simwire FMU state"
#define GUID_WORD "GUID"
#define REAL_TYPE "Real"

/* the instance's callbacks */
typedef struct {
    fmi2CallbackFunctions cb;
} Host;

static int host_can_log(const Host *h) { return h->cb.logger != NULL; }

static void host_log(const Host *h, const char *name, Status status, const char *category, const char *text)
{
    h->cb.logger(h->cb.componentEnvironment, name, status, category, "%s", text);
}

/* ------------------------------------------------------------------------ the step (simwire.native) */
${member}

${common}

/* ------------------------------------------------------------------------ FMI 2.0 */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[])
{
    (void) n; (void) cats;
    ((Model *) c)->logging = on;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging)
{
    Model *m;
    (void) location; (void) visible;
    if (type != fmi2CoSimulation) {
        if (cb && cb->logger) cb->logger(cb->componentEnvironment, name, fmi2Error, "logStatusError",
                                         "%s supports co-simulation only", MODEL_NAME);
        return NULL;
    }
    if (!guid || strcmp(guid, MODEL_GUID) != 0) {
        if (cb && cb->logger) cb->logger(cb->componentEnvironment, name, fmi2Error, "logStatusError",
                                         "GUID %s does not match %s", guid ? guid : "(null)", MODEL_GUID);
        return NULL;
    }
    m = new_model(name, logging);
    if (m && cb) m->host.cb = *cb;
    return m;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDefined, fmi2Real stop)
{
    (void) tolDefined; (void) tol;
    return setup_times((Model *) c, start, stopDefined, stop, "fmi2SetupExperiment");
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { enter_initialization((Model *) c); return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { exit_initialization((Model *) c); return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { (void) c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { reset_values((Model *) c); return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{ return get_reals((Model *) c, vr, nvr, value, "fmi2GetReal"); }
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{ return set_reals((Model *) c, vr, nvr, value, "fmi2SetReal"); }

/* do_step (fmu_cs_common.c): any positive communication step, the diagram's step grid kept */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real step, fmi2Boolean noPrior)
{
    (void) noPrior;
    return do_step((Model *) c, t, step, "fmi2DoStep");
}

/* ------------------------------------------------------------------------ FMU state (fmu_cs_common.c) */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { return get_state((Model *) c, s, "fmi2GetFMUstate"); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { return set_state((Model *) c, s, "fmi2SetFMUstate"); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { return free_state((Model *) c, s, "fmi2FreeFMUstate"); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n)
{ return state_size((Model *) c, s, n, "fmi2SerializedFMUstateSize"); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{ return serialize_state((Model *) c, s, (unsigned char *) b, n, "fmi2SerializeFMUstate"); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
{ return deserialize_state((Model *) c, (const unsigned char *) b, n, s, "fmi2DeSerializeFMUstate"); }

/* ------------------------------------------------------------------------ unsupported */
static fmi2Status unsupported(fmi2Component c, const char *what)
{
    logmsg((Model *) c, fmi2Error, "logStatusError", "%s is not supported by %s", what, MODEL_NAME);
    return fmi2Error;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer v[])
{ (void) vr; (void) v; return none((Model *) c, nvr, "fmi2GetInteger"); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean v[])
{ (void) vr; (void) v; return none((Model *) c, nvr, "fmi2GetBoolean"); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String v[])
{ (void) vr; (void) v; return none((Model *) c, nvr, "fmi2GetString"); }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer v[])
{ (void) vr; (void) v; return none((Model *) c, nvr, "fmi2SetInteger"); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean v[])
{ (void) vr; (void) v; return none((Model *) c, nvr, "fmi2SetBoolean"); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String v[])
{ (void) vr; (void) v; return none((Model *) c, nvr, "fmi2SetString"); }

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[])
{ (void) u; (void) nu; (void) z; (void) nz; (void) dv; (void) dz; return unsupported(c, "fmi2GetDirectionalDerivative"); }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{ (void) vr; (void) nvr; (void) order; (void) value; return unsupported(c, "fmi2SetRealInputDerivatives"); }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{ (void) vr; (void) nvr; (void) order; (void) value; return unsupported(c, "fmi2GetRealOutputDerivatives"); }
fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v)
{ (void) s; (void) v; return unsupported(c, "fmi2GetStatus"); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v)
{
    Model *m = (Model *) c;
    if (s == fmi2LastSuccessfulTime) { *v = now(m); return fmi2OK; }
    return unsupported(c, "fmi2GetRealStatus");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v)
{ (void) s; (void) v; return unsupported(c, "fmi2GetIntegerStatus"); }
/* fmi2Terminated: whether a stop block ended the simulation (fmi2DoStep returned
   fmi2Discard); fmi2LastSuccessfulTime (above) is then where */
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v)
{
    Model *m = (Model *) c;
    if (s == fmi2Terminated) { *v = m->ended ? fmi2True : fmi2False; return fmi2OK; }
    return unsupported(c, "fmi2GetBooleanStatus");
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v)
{ (void) s; (void) v; return unsupported(c, "fmi2GetStringStatus"); }
