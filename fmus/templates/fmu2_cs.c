${header}
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

${defines}

/* ------------------------------------------------------------------------ instance */
typedef struct {
    double r[NVARS + 1];     /* FMU variables by value reference: inputs, outputs, parameters */
    double x[NX + 1];        /* continuous states (integrated by the solver) */
    double xd[NXD + 1];      /* discrete states (updated on sample hits) */
    double sig[NSIG + 1];    /* signals: FMU inputs, then every block's outputs */
    double M[NM + 1];        /* the blocks' matrices and limits, realized from the parameters */
    double t0;               /* time of step index 0 */
    long long k;             /* current step index: t = t0 + k * H_STEP */
    int dirty;               /* outputs must be recomputed before they are read */
    int stepping;            /* after fmi2ExitInitializationMode */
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

/* y = P x + Q u  (P: rows x nx, Q: rows x nu, row-major) */
static void affine(double *y, const double *P, const double *x, int rows, int nx,
                   const double *Q, const double *u, int nu)
{
    int i, j;
    for (i = 0; i < rows; i++) {
        double s = 0.0;
        for (j = 0; j < nx; j++) s += P[i * nx + j] * x[j];
        for (j = 0; j < nu; j++) s += Q[i * nu + j] * u[j];
        y[i] = s;
    }
}

static double clip(double v, double lo, double hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

/* ------------------------------------------------------------------------ the blocks */
${blocks}

/* matrices from the current parameter values (the same realization as simwire's blocks) */
static void realize(Model *m)
{
    const double *r = m->r;
    (void) r;
${realize}
}

static void initial_states(Model *m)
{
    const double *r = m->r;
    (void) r;
${initial}
}

/* the FMU inputs into the signal buffer */
static void gather_inputs(Model *m)
{
${gather}
}

/* the output pass of step k, in feedthrough order: discrete blocks on their hits only */
static void output_pass(Model *m, long long k)
{
    (void) k;
    gather_inputs(m);
${major}
${publish}
}

/* outputs of the static and continuous blocks for solver stage states x */
static void stage(Model *m, const double *x)
{
    (void) x;
${minor}
}

static void derivatives(Model *m, const double *x, double *dx)
{
    (void) x; (void) dx;
${derivs}
}

/* discrete updates of step k (all from the values before the update) */
static void updates(Model *m, long long k)
{
    (void) k;
${updates}
}

/* one solver step of the continuous states, discrete outputs and FMU inputs held */
static void solver_step(Model *m)
{
#if NX > 0
    const double h = H_STEP;
    double k1[NX], k2[NX], k3[NX], k4[NX], xs[NX];
    int i;
    derivatives(m, m->x, k1);
#if SOLVER == 0 /* euler */
    for (i = 0; i < NX; i++) m->x[i] = m->x[i] + h * k1[i];
    (void) k2; (void) k3; (void) k4; (void) xs;
#elif SOLVER == 1 /* heun */
    for (i = 0; i < NX; i++) xs[i] = m->x[i] + h * k1[i];
    stage(m, xs);
    derivatives(m, xs, k2);
    for (i = 0; i < NX; i++) m->x[i] = m->x[i] + (0.5 * h) * (k1[i] + k2[i]);
    (void) k3; (void) k4;
#else /* rk4, as simwire's master: x + h/6 (k1 + 2 (k2 + k3) + k4) */
    for (i = 0; i < NX; i++) xs[i] = m->x[i] + (0.5 * h) * k1[i];
    stage(m, xs);
    derivatives(m, xs, k2);
    for (i = 0; i < NX; i++) xs[i] = m->x[i] + (0.5 * h) * k2[i];
    stage(m, xs);
    derivatives(m, xs, k3);
    for (i = 0; i < NX; i++) xs[i] = m->x[i] + h * k3[i];
    stage(m, xs);
    derivatives(m, xs, k4);
    for (i = 0; i < NX; i++) m->x[i] = m->x[i] + (h / 6.0) * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
#endif
#else
    (void) m;
#endif
}

static void reset_values(Model *m)
{
    memcpy(m->r, START, sizeof(double) * NVARS);
    memset(m->x, 0, sizeof m->x);
    memset(m->xd, 0, sizeof m->xd);
    memset(m->sig, 0, sizeof m->sig);
    realize(m);
    initial_states(m);
    m->t0 = T0;
    m->k = 0;
    m->dirty = 1;
    m->stepping = 0;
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
    realize(m);
    initial_states(m);
    m->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Model *m = (Model *) c;
    realize(m);
    initial_states(m);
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
    if (m->dirty) {
        output_pass(m, m->k);
        m->dirty = 0;
    }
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
        m->r[vr[i]] = value[i];
        params |= vr[i] >= NU + NY;
    }
    if (params) {
        realize(m);
        if (!m->stepping) initial_states(m);
    }
    m->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real step, fmi2Boolean noPrior)
{
    Model *m = (Model *) c;
    double ratio = step / H_STEP;
    long long n = llround(ratio), j;
    long long k = llround((t - m->t0) / H_STEP);
    (void) noPrior;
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
    for (j = 0; j < n; j++) {
        output_pass(m, m->k);
        updates(m, m->k);
        solver_step(m);
        m->k++;
    }
    for (j = 0; j < NX; j++) {
        if (!isfinite(m->x[j])) {
            logmsg(m, fmi2Error, "logStatusError", "a state became non-finite before t = %g s",
                   m->t0 + m->k * H_STEP);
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
