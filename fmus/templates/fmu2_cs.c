${header}
#define _DEFAULT_SOURCE 1
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

${defines}

/* ------------------------------------------------------------------------ the step (simwire.native) */
${member}

/* ------------------------------------------------------------------------ instance */
typedef struct {
    double r[NVARS + 1];     /* FMU variables by value reference: inputs, outputs, parameters */
    double x[N_X + 1];        /* continuous states (integrated by the solver) */
    double xd[N_XD + 1];      /* discrete states (updated on sample hits) */
    double s[N_S + 1];        /* every block's output signals */
    double p[N_P + 1];        /* the blocks' parameter rows; an FMU input is its block's row */
    double t0;               /* time of step index 0 */
    long k;                  /* current step index: t = t0 + k * H_STEP */
    long fail[5];            /* a failed step: code, step, block, block's code, time bits */
    int dirty;               /* outputs must be recomputed before they are read */
    int stepping;            /* after fmi2ExitInitializationMode */
    int failed;              /* a block failed or a state became non-finite: no more steps */
    fmi2CallbackFunctions cb;
    char name[256];
    int logging;
} Model;

static void logmsg(Model *m, fmi2Status status, const char *category, const char *fmt, ...)
{
    char text[1024];
    va_list args;
    if (!m->cb.logger || (status == fmi2OK && !m->logging)) return;
    va_start(args, fmt);
    vsnprintf(text, sizeof text, fmt, args);
    va_end(args);
    m->cb.logger(m->cb.componentEnvironment, m->name, status, category, "%s", text);
}

/* the settable parameters into their parameter columns */
static void apply_params(Model *m)
{
${apply}
}

/* the initial states, with the settable parameters that are initial states */
static void initial_states(Model *m)
{
    memcpy(m->x, X0, sizeof(double) * N_X);
    memcpy(m->xd, XD0, sizeof(double) * N_XD);
${initial}
}

/* the FMU inputs into their blocks' parameter columns */
static void gather_inputs(Model *m)
{
${gather}
}

/* the outputs of the output pass into the FMU output variables */
static void publish_outputs(Model *m)
{
${publish}
}

/* a nonzero status of the step functions: say which block failed, and when */
static fmi2Status failure(Model *m, const char *where)
{
    double when;
    long b = m->fail[2];
    memcpy(&when, &m->fail[4], sizeof when);
    m->failed = 1;
    if (b >= 0 && b < NBLOCKS)
        logmsg(m, fmi2Error, "logStatusError", "%s: block '%s' (%s) failed with code %ld at t = %.10g s "
               "(step %ld)", where, BLOCK_NAME[b], BLOCK_TYPE[b], m->fail[3], when, m->fail[1]);
    else
        logmsg(m, fmi2Error, "logStatusError", "%s failed with code %ld at step %ld", where, m->fail[0],
               m->fail[1]);
    return fmi2Error;
}

/* the output pass of the current step, from the inputs as they are now */
static fmi2Status output_pass(Model *m)
{
    gather_inputs(m);
    if (simwire_outputs(m->k, m->t0, H_STEP, m->x, m->xd, m->s, m->p, m->fail))
        return failure(m, "output pass");
    publish_outputs(m);
    m->dirty = 0;
    return fmi2OK;
}

static void reset_values(Model *m)
{
    memcpy(m->r, START, sizeof(double) * NVARS);
    memcpy(m->p, P0, sizeof(double) * N_P);
    memcpy(m->s, S0, sizeof(double) * N_S);
    memset(m->fail, 0, sizeof m->fail);
    apply_params(m);
    initial_states(m);
    m->t0 = T0;
    m->k = 0;
    m->dirty = 1;
    m->stepping = 0;
    m->failed = 0;
    (void) simwire_nx; (void) simwire_nxd; (void) simwire_ns;
}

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
    m = (Model *) calloc(1, sizeof(Model));
    if (!m) return NULL;
    if (cb) m->cb = *cb;
    snprintf(m->name, sizeof m->name, "%s", name ? name : MODEL_NAME);
    m->logging = logging;
    reset_values(m);
    return m;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDefined, fmi2Real stop)
{
    (void) tolDefined; (void) tol; (void) stopDefined; (void) stop;
    ((Model *) c)->t0 = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Model *m = (Model *) c;
    apply_params(m);
    initial_states(m);
    m->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Model *m = (Model *) c;
    apply_params(m);
    initial_states(m);
    memcpy(m->s, S0, sizeof(double) * N_S);
    m->dirty = 1;
    m->stepping = 1;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { (void) c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { reset_values((Model *) c); return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    Model *m = (Model *) c;
    size_t i;
    if (m->dirty && !m->failed && output_pass(m) != fmi2OK) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= NVARS) {
            logmsg(m, fmi2Error, "logStatusError", "fmi2GetReal: no variable with value reference %u",
                   (unsigned) vr[i]);
            return fmi2Error;
        }
        value[i] = m->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    Model *m = (Model *) c;
    size_t i;
    int params = 0;
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= NVARS || (vr[i] >= NU && vr[i] < NU + NY)) {
            logmsg(m, fmi2Error, "logStatusError", "fmi2SetReal: value reference %u is not an input "
                   "or a parameter", (unsigned) vr[i]);
            return fmi2Error;
        }
        if (KIND[vr[i]] == 2 && value[i] != m->r[vr[i]]) {
            /* the block transforms it before its C sees it (or it shapes the C): fixed at export */
            logmsg(m, fmi2Error, "logStatusError", "fmi2SetReal: parameter %s is fixed at export "
                   "(%.17g); export again with the new value (--set)", VAR_NAME[vr[i]], m->r[vr[i]]);
            return fmi2Error;
        }
        m->r[vr[i]] = value[i];
        params |= KIND[vr[i]] == 1;
    }
    if (params) {
        apply_params(m);
        if (!m->stepping) initial_states(m);
    }
    m->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real step, fmi2Boolean noPrior)
{
    Model *m = (Model *) c;
    double ratio = step / H_STEP;
    long n = lround(ratio), j;
    long k = lround((t - m->t0) / H_STEP);
    (void) noPrior;
    if (m->failed) {
        logmsg(m, fmi2Error, "logStatusError", "fmi2DoStep after a failed step");
        return fmi2Error;
    }
    if (n < 1 || fabs(ratio - (double) n) > 1e-9 * ratio) {
        logmsg(m, fmi2Error, "logStatusError", "communication step %g s is not a whole multiple of "
               "the exported diagram's step %g s", step, H_STEP);
        return fmi2Error;
    }
    if (k != m->k) {
        logmsg(m, fmi2Error, "logStatusError", "fmi2DoStep at t = %.17g s, but the FMU is at "
               "t = %.17g s", t, m->t0 + m->k * H_STEP);
        return fmi2Error;
    }
    gather_inputs(m);
    for (j = 0; j < n; j++) {
        if (simwire_outputs(m->k, m->t0, H_STEP, m->x, m->xd, m->s, m->p, m->fail))
            return failure(m, "fmi2DoStep");
        if (simwire_advance(m->k, m->t0, H_STEP, m->x, m->xd, m->s, m->p, m->fail))
            return failure(m, "fmi2DoStep");
        m->k++;
    }
    for (j = 0; j < N_X; j++) {
        if (!isfinite(m->x[j])) {
            logmsg(m, fmi2Error, "logStatusError", "a state became non-finite before t = %g s",
                   m->t0 + m->k * H_STEP);
            m->failed = 1;
            return fmi2Error;
        }
    }
    m->dirty = 1;
    return fmi2OK;
}

/* ------------------------------------------------------------------------ unsupported */
static fmi2Status none(fmi2Component c, size_t nvr, const char *what)
{
    if (nvr == 0) return fmi2OK;
    logmsg((Model *) c, fmi2Error, "logStatusError", "%s: %s has Real variables only", what, MODEL_NAME);
    return fmi2Error;
}

static fmi2Status unsupported(fmi2Component c, const char *what)
{
    logmsg((Model *) c, fmi2Error, "logStatusError", "%s is not supported by %s", what, MODEL_NAME);
    return fmi2Error;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer v[])
{ (void) vr; (void) v; return none(c, nvr, "fmi2GetInteger"); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean v[])
{ (void) vr; (void) v; return none(c, nvr, "fmi2GetBoolean"); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String v[])
{ (void) vr; (void) v; return none(c, nvr, "fmi2GetString"); }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer v[])
{ (void) vr; (void) v; return none(c, nvr, "fmi2SetInteger"); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean v[])
{ (void) vr; (void) v; return none(c, nvr, "fmi2SetBoolean"); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String v[])
{ (void) vr; (void) v; return none(c, nvr, "fmi2SetString"); }

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void) s; return unsupported(c, "fmi2GetFMUstate"); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void) s; return unsupported(c, "fmi2SetFMUstate"); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void) s; return unsupported(c, "fmi2FreeFMUstate"); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n)
{ (void) s; (void) n; return unsupported(c, "fmi2SerializedFMUstateSize"); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{ (void) s; (void) b; (void) n; return unsupported(c, "fmi2SerializeFMUstate"); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
{ (void) s; (void) b; (void) n; return unsupported(c, "fmi2DeSerializeFMUstate"); }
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
    if (s == fmi2LastSuccessfulTime) { *v = m->t0 + m->k * H_STEP; return fmi2OK; }
    return unsupported(c, "fmi2GetRealStatus");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v)
{ (void) s; (void) v; return unsupported(c, "fmi2GetIntegerStatus"); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v)
{ (void) s; (void) v; return unsupported(c, "fmi2GetBooleanStatus"); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v)
{ (void) s; (void) v; return unsupported(c, "fmi2GetStringStatus"); }
