"""Tiny FMI 2.0 and 3.0 co-simulation (and model-exchange) FMUs, built from C with the
system compiler.

The tests of FMU import must not depend on FMUs produced by simwire's own exporter, so
this module writes a first-order lag in C against fmpy's FMI headers, compiles it with
``cc`` into a shared library and zips it with a model description into ``.fmu`` files.

The model (the same for both FMI versions)::

    inputs      u (Real/Float64, V), hold (Boolean: freeze the state while true)
    outputs     y = x (rad), yd = x + D*u, steps (Integer/Int32: doStep calls so far)
                FMI 3.0 also: yv = [x, 2*x] (a Float64 array of 2)
    parameters  K, T (s), D, x0 (rad), fail_time (s), tag (String)

``doStep`` advances the state exactly for an input held over the step (zero-order
hold): with ``a = exp(-h/T)``, ``x <- a*x + (1 - a)*K*u``; ``T = 0`` makes it an
integrator, ``x <- x + K*h*u``.  At and after ``fail_time`` (when >= 0) ``doStep`` logs
"simulated failure" and returns an error.  ``steps`` starts from the length of ``tag``.
Every ``instantiate``, ``terminate`` and ``freeInstance`` appends a line ``instantiate
NAME`` / ``terminate NAME`` / ``free NAME`` to the file named by the environment variable
``SIMWIRE_TEST_FMU_LOG`` (when set), so tests can count them (:func:`calls` leaves the
``terminate`` lines out unless asked).  Both versions implement the FMU state functions
(``fmi2GetFMUstate``/``Set``/``Free``, FMI 3.0 ``fmi3GetFMUState``/...: a copy of the
model's struct); :meth:`FMUFactory.lag` declares ``canGetAndSetFMUstate`` unless
``fmu_state=False`` (the other variants and the model description functions, by
default, leave it undeclared, their text as before); each state made or freed appends
``getstate NAME`` / ``freestate NAME`` to the call log.

Faulty builds of the same lag (:meth:`FMUFactory.faulty`) crash with a segmentation
fault, or hang forever, in ``doStep`` at ``fail_time`` instead of returning an error.

The model description comes in variants: ``deps`` declares the dependencies of the
outputs (``yd`` on ``u``, the others on nothing), ``nodeps`` leaves them out (so, by
FMI's default, every output depends on every input), ``nofeed`` (``feedthrough=False``)
declares that no output depends on an input (for ``yd`` an untrue declaration, which
simwire follows: ``yd`` is then read before this instant's ``u`` is set).

The *conformance* variant (:meth:`FMUFactory.conformance`, the same library) declares
more of what the C implements:

    parameters  terminate_time (s): at and after it ``doStep`` advances the whole step,
                then asks to end the simulation (FMI 2.0: returns ``fmi2Discard`` with
                ``fmi2GetBooleanStatus(fmi2Terminated)`` true and
                ``fmi2LastSuccessfulTime`` = t + h; FMI 3.0: ``terminateSimulation``,
                ``lastSuccessfulTime`` = t + h);
                x0_from_u: when nonzero, ``exitInitializationMode`` starts the state at
                ``K*u`` (a steady-state initialization from the input);
                discard_time (s, FMI 2.0): at and after it ``doStep`` returns
                ``fmi2Discard`` without asking to terminate (an error for the importer);
                K gets ``min="-5" max="5"``
    input       n (FMI 2.0 Integer, FMI 3.0 Int8), echoed by the output n_out

The *model-exchange* FMU (:meth:`FMUFactory.model_exchange`, its own library ``Decay2``
/ ``Decay3``) is a linear ODE with a state event and a time event::

    states      y' = -a*y + b*u,  w' = y          (y(0) = x0, w(0) = 0)
    input       u;  outputs y, w, crossed, jumped (discrete)
    parameters  a, b, x0, level, t_event (s), jump
    events      indicator z = y - level; in event mode ``crossed = (y > level)``;
                the time event at ``t_event`` (when >= 0, once) adds ``jump`` to y
                (valuesOfContinuousStatesChanged) and sets ``jumped = 1``

It appends ``instantiate``/``reset``/``terminate``/``free`` and ``completed`` (every
``completedIntegratorStep``) lines to the call log.

With ``loggingOn`` the lag logs ``initialized with u = U`` (status OK, category
``logAll``) when it leaves initialization mode, and ``terminating at t = T`` when it asks
to end; with logging off it logs only its errors.
"""

from __future__ import annotations

import re
import shutil
import stat
import subprocess
import zipfile
from pathlib import Path

import pytest

LOG_ENV = "SIMWIRE_TEST_FMU_LOG"
FAULTS = {"segfault": 1, "hang": 2}  # faulty builds of the lag (see compile_library)
GUID = "{5f1c3c2e-7a53-4d8e-9b35-5e1a2f0c7d21}"

# value references, shared by the C code and both model descriptions
VR = {"u": 0, "hold": 1, "y": 2, "yd": 3, "steps": 4, "K": 5, "T": 6, "D": 7, "x0": 8,
      "fail_time": 9, "yv": 10, "tag": 11, "terminate_time": 12, "x0_from_u": 13, "n": 14, "n_out": 15}

#: what opens the C of both test FMUs: the includes and the call log (``log_event``: a
#: line "WHAT NAME" in the file $SIMWIRE_TEST_FMU_LOG names, when set)
_BASE_C = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void log_event(const char *what, const char *name) {
    const char *path = getenv("SIMWIRE_TEST_FMU_LOG");
    if (!path || !*path) return;
    FILE *f = fopen(path, "a");
    if (!f) return;
    fprintf(f, "%s %s\n", what, name);
    fclose(f);
}
"""

_COMMON_C = _BASE_C + r"""
typedef struct {
    double u, x, K, T, D, x0, fail_time, terminate_time, x0_from_u, discard_time;
    int hold, steps, terminated, logging;
    long long n;
    double last_time;
    char name[256], tag[64];
    void *logger, *env;
} Lag;

static void init_lag(Lag *m, const char *name) {
    m->K = 1.0; m->T = 1.0; m->D = 0.0; m->x0 = 0.0; m->fail_time = -1.0; m->terminate_time = -1.0;
    m->discard_time = -1.0;
    strncpy(m->name, name ? name : "", sizeof(m->name) - 1);
}

static int terminates(const Lag *m, double t) {
    return m->terminate_time >= 0 && t >= m->terminate_time - 1e-12;
}

static void start_state(Lag *m) {
    m->x = m->x0_from_u != 0 ? m->K * m->u : m->x0;
}

static void set_tag(Lag *m, const char *tag) {
    strncpy(m->tag, tag ? tag : "", sizeof(m->tag) - 1);
    m->tag[sizeof(m->tag) - 1] = 0;
}

static int fails(const Lag *m, double t) { return m->fail_time >= 0 && t >= m->fail_time - 1e-12; }

static void advance(Lag *m, double h) {
    if (!m->hold) {
        if (m->T > 0) {
            double a = exp(-h / m->T);
            m->x = a * m->x + (1.0 - a) * m->K * m->u;
        } else {
            m->x += m->K * h * m->u;
        }
    }
    m->steps++;
}

#ifdef LAG_FAULT
#include <unistd.h>
/* the faulty builds: at fail_time, note it (with the pid) and crash or hang */
static void fault(Lag *m) {
    const char *path = getenv("SIMWIRE_TEST_FMU_LOG");
    FILE *f = path && *path ? fopen(path, "a") : NULL;
    if (f) { fprintf(f, "%s %s %d\n", LAG_FAULT == 1 ? "crash" : "hang", m->name, (int)getpid()); fclose(f); }
#if LAG_FAULT == 1
    volatile int *volatile nowhere = NULL;  /* volatile: a real store, kept by the compiler */
    *nowhere = 1;
#else
    for (;;) usleep(10000);        /* asleep, not spinning: the test machines are shared */
#endif
}
#define FAULT(m) fault(m)
#else
#define FAULT(m) ((void)0)
#endif

/* FMU state (get/set/free): a copy of the whole struct; an instance keeps its own name,
   logger and environment when a state is set.  "getstate NAME" / "freestate NAME" go to
   the call log, so tests can count states that are still alive. */
static void *save_lag(const Lag *m) {
    Lag *s = malloc(sizeof(Lag));
    if (!s) return NULL;
    *s = *m;
    log_event("getstate", m->name);
    return s;
}

static void load_lag(Lag *m, const Lag *s) {
    void *logger = m->logger, *env = m->env;
    int logging = m->logging;
    char name[256];
    memcpy(name, m->name, sizeof(name));
    *m = *s;
    m->logger = logger; m->env = env; m->logging = logging;
    memcpy(m->name, name, sizeof(name));
}

static void free_lag_state(const Lag *m, void *s) {
    free(s);
    log_event("freestate", m->name);
}

static double *real_ref(Lag *m, unsigned vr) {
    switch (vr) {
        case 0: return &m->u;  case 5: return &m->K;  case 6: return &m->T;
        case 7: return &m->D;  case 8: return &m->x0; case 9: return &m->fail_time;
        case 12: return &m->terminate_time; case 13: return &m->x0_from_u; case 16: return &m->discard_time;
        default: return NULL;
    }
}

static int get_real(Lag *m, unsigned vr, double *out) {
    double *p = real_ref(m, vr);
    if (p) { *out = *p; return 1; }
    if (vr == 2) { *out = m->x; return 1; }
    if (vr == 3) { *out = m->x + m->D * m->u; return 1; }
    return 0;
}
"""

#: the names the shared C parts below (:data:`_CS_SHARED_C`, :data:`_ME_SHARED_C`) spell
#: alike but the two versions do not; every other ``FMI_`` stands for ``fmi2`` / ``fmi3``
_OWN_NAMES = {2: {"FMI_Instance": "fmi2Component", "FMI_Float64": "fmi2Real",
                  "FMI_GetDerivatives": "fmi2GetDerivatives", "FMUState": "FMUstate"},
              3: {"FMI_Instance": "fmi3Instance", "FMI_Float64": "fmi3Float64",
                  "FMI_GetDerivatives": "fmi3GetContinuousStateDerivatives"}}


def _in_version(source: str, version: int) -> str:
    """A shared C part in FMI ``version``'s names (see :data:`_OWN_NAMES`)."""
    for token, name in _OWN_NAMES[version].items():
        source = source.replace(token, name)
    return source.replace("FMI_", f"fmi{version}")


#: the lag's functions that differ between the versions only in their names
_CS_SHARED_C = r"""
void FMI_FreeInstance(FMI_Instance c) {
    Lag *m = c;
    if (!m) return;
    log_event("free", m->name);
    free(m);
}
FMI_Status FMI_Terminate(FMI_Instance c) { log_event("terminate", ((Lag *)c)->name); return FMI_OK; }
FMI_Status FMI_Reset(FMI_Instance c) { Lag *m = c; char n[256]; strcpy(n, m->name); init_lag(m, n); return FMI_OK; }

FMI_Status FMI_GetFMUState(FMI_Instance c, FMI_FMUState *s) {
    if (*s) { *(Lag *)*s = *(Lag *)c; return FMI_OK; }  /* overwrite a state given back */
    *s = save_lag(c);
    return *s ? FMI_OK : FMI_Error;
}
FMI_Status FMI_SetFMUState(FMI_Instance c, FMI_FMUState s) {
    if (!s) return FMI_Error;
    load_lag(c, s);
    return FMI_OK;
}
FMI_Status FMI_FreeFMUState(FMI_Instance c, FMI_FMUState *s) {
    if (s && *s) { free_lag_state(c, *s); *s = NULL; }
    return FMI_OK;
}
"""

#: what opens the C of both test FMUs (the lag's and the model-exchange one's) for each
#: version: the header and the functions both define alike
_PROLOG_C = {2: r"""
#include "fmi2Functions.h"

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
""", 3: r"""
#include "fmi3Functions.h"

const char *fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) { return fmi3OK; }
"""}

_FMI2_C = _COMMON_C + _PROLOG_C[2] + r"""

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    Lag *m = calloc(1, sizeof(Lag));
    init_lag(m, name);
    m->logger = (void *)cb->logger;
    m->env = cb->componentEnvironment;
    m->logging = logging != 0;
    log_event("instantiate", m->name);
    return m;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stopDef, fmi2Real stop) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Lag *m = c;
    start_state(m);
    m->steps = (int)strlen(m->tag);
    if (m->logging)
        ((fmi2CallbackLogger)m->logger)(m->env, m->name, fmi2OK, "logAll", "initialized with u = %g", m->u);
    return fmi2OK;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    Lag *m = c;
    if (s != fmi2Terminated) return fmi2Discard;
    *value = m->terminated;
    return fmi2OK;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Lag *m = c;
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = m->last_time;
    return fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    for (size_t i = 0; i < n; i++) { if (vr[i] != 11) return fmi2Error; set_tag(c, v[i]); }
    return fmi2OK;
}
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    for (size_t i = 0; i < n; i++) if (!get_real(c, vr[i], &v[i])) return fmi2Error;
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    for (size_t i = 0; i < n; i++) {
        double *p = real_ref(c, vr[i]);
        if (!p) return fmi2Error;
        *p = v[i];
    }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    Lag *m = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == 4) v[i] = m->steps;
        else if (vr[i] == 14 || vr[i] == 15) v[i] = (fmi2Integer)m->n;
        else return fmi2Error;
    }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    Lag *m = c;
    for (size_t i = 0; i < n; i++) { if (vr[i] != 14) return fmi2Error; m->n = v[i]; }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    Lag *m = c;
    for (size_t i = 0; i < n; i++) { if (vr[i] != 1) return fmi2Error; v[i] = m->hold; }
    return fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    Lag *m = c;
    for (size_t i = 0; i < n; i++) { if (vr[i] != 1) return fmi2Error; m->hold = v[i] != 0; }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Lag *m = c;
    if (fails(m, t)) {
        FAULT(m);
        ((fmi2CallbackLogger)m->logger)(m->env, m->name, fmi2Error, "logStatusError",
                                        "simulated failure at t = %g", t);
        return fmi2Error;
    }
    if (m->discard_time >= 0 && t >= m->discard_time - 1e-12) {  /* a plain discard: not a request */
        m->last_time = t;
        return fmi2Discard;
    }
    advance(m, h);
    m->last_time = t + h;
    if (terminates(m, t)) {
        m->terminated = 1;
        if (m->logging)
            ((fmi2CallbackLogger)m->logger)(m->env, m->name, fmi2OK, "logAll", "terminating at t = %g", t + h);
        return fmi2Discard;
    }
    return fmi2OK;
}
""" + _in_version(_CS_SHARED_C, 2)

_FMI3_C = _COMMON_C + _PROLOG_C[3] + r"""
static void say_as(Lag *m, fmi3Status status, const char *category, const char *text) {
    if (m->logger) ((fmi3LogMessageCallback)m->logger)(m->env, status, category, text);
}
static void say(Lag *m, fmi3Status status, const char *text) { say_as(m, status, "logStatusError", text); }

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String res,
        fmi3Boolean visible, fmi3Boolean logging, fmi3Boolean eventMode, fmi3Boolean earlyReturn,
        const fmi3ValueReference req[], size_t nreq, fmi3InstanceEnvironment env,
        fmi3LogMessageCallback logger, fmi3IntermediateUpdateCallback update) {
    Lag *m = calloc(1, sizeof(Lag));
    init_lag(m, name);
    m->logger = (void *)logger;
    m->env = env;
    m->logging = logging != 0;
    log_event("instantiate", m->name);
    return m;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol,
        fmi3Float64 t0, fmi3Boolean stopDef, fmi3Float64 stop) { return fmi3OK; }
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    Lag *m = c;
    start_state(m);
    m->steps = (int)strlen(m->tag);
    if (m->logging) {
        char text[128];
        snprintf(text, sizeof(text), "initialized with u = %g", m->u);
        say_as(m, fmi3OK, "logAll", text);
    }
    return fmi3OK;
}
fmi3Status fmi3GetInt8(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Int8 v[], size_t nv) {
    Lag *m = c;
    for (size_t i = 0; i < n; i++) { if (vr[i] != 14 && vr[i] != 15) return fmi3Error; v[i] = (fmi3Int8)m->n; }
    return fmi3OK;
}
fmi3Status fmi3SetInt8(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Int8 v[], size_t nv) {
    Lag *m = c;
    for (size_t i = 0; i < n; i++) { if (vr[i] != 14) return fmi3Error; m->n = v[i]; }
    return fmi3OK;
}
fmi3Status fmi3SetString(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3String v[], size_t nv) {
    for (size_t i = 0; i < n; i++) { if (vr[i] != 11) return fmi3Error; set_tag(c, v[i]); }
    return fmi3OK;
}
fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[], size_t nv) {
    Lag *m = c;
    size_t k = 0;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == 10) {
            if (k + 2 > nv) return fmi3Error;
            v[k++] = m->x; v[k++] = 2.0 * m->x;
        } else {
            if (k >= nv || !get_real(m, vr[i], &v[k])) return fmi3Error;
            k++;
        }
    }
    return k == nv ? fmi3OK : fmi3Error;
}
fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[], size_t nv) {
    if (n != nv) return fmi3Error;
    for (size_t i = 0; i < n; i++) {
        double *p = real_ref(c, vr[i]);
        if (!p) return fmi3Error;
        *p = v[i];
    }
    return fmi3OK;
}
fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Int32 v[], size_t nv) {
    Lag *m = c;
    for (size_t i = 0; i < n; i++) { if (vr[i] != 4) return fmi3Error; v[i] = m->steps; }
    return fmi3OK;
}
fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Boolean v[], size_t nv) {
    Lag *m = c;
    for (size_t i = 0; i < n; i++) { if (vr[i] != 1) return fmi3Error; v[i] = m->hold; }
    return fmi3OK;
}
fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Boolean v[], size_t nv) {
    Lag *m = c;
    for (size_t i = 0; i < n; i++) { if (vr[i] != 1) return fmi3Error; m->hold = v[i]; }
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSetPrior,
        fmi3Boolean *eventNeeded, fmi3Boolean *terminate, fmi3Boolean *early, fmi3Float64 *last) {
    Lag *m = c;
    *eventNeeded = fmi3False; *terminate = fmi3False; *early = fmi3False; *last = t;
    if (fails(m, t)) {
        FAULT(m);
        char text[128];
        snprintf(text, sizeof(text), "simulated failure at t = %g", t);
        say(m, fmi3Error, text);
        return fmi3Error;
    }
    advance(m, h);
    *last = t + h;
    if (terminates(m, t)) {
        *terminate = fmi3True;
        if (m->logging) {
            char text[128];
            snprintf(text, sizeof(text), "terminating at t = %g", t + h);
            say_as(m, fmi3OK, "logAll", text);
        }
    }
    return fmi3OK;
}
""" + _in_version(_CS_SHARED_C, 3)

_IMPLEMENTED = {
    2: set(re.findall(r"\b(fmi2\w+)\s*\(", _FMI2_C)),
    3: set(re.findall(r"\b(fmi3\w+)\s*\(", _FMI3_C)),
}


def _stubs(version: int, header: Path, implemented: set | None = None) -> str:
    """Every other FMI function (than ``implemented``, default the lag's) as a stub
    returning an error status.

    fmpy binds every function of the standard when it loads a library, so they must all
    exist.  The stubs live in their own translation unit, without the header, so their
    (unchecked) signatures cannot clash with the declarations.
    """
    names = re.findall(rf"FMI{version}_Export\s+fmi{version}\w+TYPE\s+(fmi{version}\w+)\s*;",
                       header.read_text())
    implemented = _IMPLEMENTED[version] if implemented is None else implemented
    missing = [n for n in names if n not in implemented]
    return "".join(f"int {name}() {{ return 3; }}\n" for name in missing)


def _header_dir() -> Path:
    import fmpy
    return Path(fmpy.__file__).parent / "c-code"


def compile_library(version: int, folder: Path, fault: str | None = None) -> Path:
    """Compile the lag for FMI ``version`` (2 or 3) into ``folder``; return the library.

    ``fault`` builds a faulty lag: at ``fail_time`` its ``doStep`` writes through a null
    pointer (``"segfault"``) or sleeps forever (``"hang"``) instead of returning an error,
    after appending ``crash NAME PID`` / ``hang NAME PID`` to the call log.
    """
    defines = [f"-DLAG_FAULT={FAULTS[fault]}"] if fault else []
    return _compile(version, folder, _FMI2_C if version == 2 else _FMI3_C, f"Lag{version}",
                    f"stubs{version}.c", None, defines)


def _compile(version: int, folder: Path, source: str, name: str, stubs_name: str,
             implemented: set | None, defines: list) -> Path:
    """Compile ``source`` (as ``NAME.c``, lower case) and the stubs of every other FMI
    function (as ``stubs_name``, see :func:`_stubs`) into the library ``name`` in ``folder``."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler (cc) to build the test FMUs")
    from fmpy import sharedLibraryExtension
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    headers = _header_dir()
    main = folder / f"{name.lower()}.c"
    main.write_text(source)
    stubs = folder / stubs_name
    stubs.write_text(_stubs(version, headers / f"fmi{version}Functions.h", implemented))
    lib = folder / f"{name}{sharedLibraryExtension}"
    subprocess.run([cc, "-shared", "-fPIC", "-O2", *defines, "-I", str(headers), "-o", str(lib),
                    str(main), str(stubs), "-lm"], check=True, capture_output=True, text=True)
    return lib


# ----------------------------------------------------------------------------- model descriptions
def model_description_2(deps: bool = True, once_per_process: bool = False, feedthrough: bool = True,
                        fmu_state: bool = False) -> str:
    """The FMI 2.0 model description; ``deps`` declares the outputs' dependencies
    (``feedthrough=False``: all of them empty); ``fmu_state`` declares
    ``canGetAndSetFMUstate`` (the C implements it either way)."""
    def unknown(index, dependencies):
        attr = f' dependencies="{dependencies}"' if deps else ""
        return f'      <Unknown index="{index}"{attr}/>'
    once = "true" if once_per_process else "false"
    state = ' canGetAndSetFMUstate="true"' if fmu_state else ""
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Lag" guid="{GUID}" generationTool="simwire tests"
    variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Lag2" canHandleVariableCommunicationStepSize="true"
      canBeInstantiatedOnlyOncePerProcess="{once}"{state}/>
  <UnitDefinitions><Unit name="V"/><Unit name="rad"/><Unit name="s"/></UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.01"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous" description="input voltage"><Real start="0" unit="V"/></ScalarVariable>
    <ScalarVariable name="hold" valueReference="1" causality="input" variability="discrete"><Boolean start="false"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="2" causality="output" variability="continuous" initial="calculated"><Real unit="rad"/></ScalarVariable>
    <ScalarVariable name="yd" valueReference="3" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="steps" valueReference="4" causality="output" variability="discrete" initial="calculated"><Integer/></ScalarVariable>
    <ScalarVariable name="K" valueReference="5" causality="parameter" variability="fixed"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="T" valueReference="6" causality="parameter" variability="fixed"><Real start="1" unit="s"/></ScalarVariable>
    <ScalarVariable name="D" valueReference="7" causality="parameter" variability="fixed"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="x0" valueReference="8" causality="parameter" variability="fixed"><Real start="0" unit="rad"/></ScalarVariable>
    <ScalarVariable name="fail_time" valueReference="9" causality="parameter" variability="fixed"><Real start="-1" unit="s"/></ScalarVariable>
    <ScalarVariable name="tag" valueReference="11" causality="parameter" variability="fixed"><String start=""/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{unknown(3, "")}
{unknown(4, "1" if feedthrough else "")}
{unknown(5, "")}
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3"/>
      <Unknown index="4"/>
      <Unknown index="5"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def model_description_3(deps: bool = True, feedthrough: bool = True, fmu_state: bool = False) -> str:
    """The FMI 3.0 model description; ``deps`` declares the outputs' dependencies
    (``feedthrough=False``: all of them empty); ``fmu_state`` declares
    ``canGetAndSetFMUState`` (the C implements it either way)."""
    def output(vr, dependencies):
        attr = f' dependencies="{dependencies}"' if deps else ""
        return f'    <Output valueReference="{vr}"{attr}/>'
    state = ' canGetAndSetFMUState="true"' if fmu_state else ""
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Lag" instantiationToken="{GUID}"
    generationTool="simwire tests" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="Lag3" canHandleVariableCommunicationStepSize="true"{state}/>
  <UnitDefinitions><Unit name="V"/><Unit name="rad"/><Unit name="s"/></UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.01"/>
  <ModelVariables>
    <Float64 name="time" valueReference="100" causality="independent" variability="continuous"/>
    <Float64 name="u" valueReference="0" causality="input" variability="continuous" start="0" unit="V" description="input voltage"/>
    <Boolean name="hold" valueReference="1" causality="input" variability="discrete" start="false"/>
    <Float64 name="y" valueReference="2" causality="output" variability="continuous" unit="rad"/>
    <Float64 name="yd" valueReference="3" causality="output" variability="continuous"/>
    <Int32 name="steps" valueReference="4" causality="output" variability="discrete"/>
    <Float64 name="K" valueReference="5" causality="parameter" variability="fixed" start="1"/>
    <Float64 name="T" valueReference="6" causality="parameter" variability="fixed" start="1" unit="s"/>
    <Float64 name="D" valueReference="7" causality="parameter" variability="fixed" start="0"/>
    <Float64 name="x0" valueReference="8" causality="parameter" variability="fixed" start="0" unit="rad"/>
    <Float64 name="fail_time" valueReference="9" causality="parameter" variability="fixed" start="-1" unit="s"/>
    <Float64 name="yv" valueReference="10" causality="output" variability="continuous"><Dimension start="2"/></Float64>
    <String name="tag" valueReference="11" causality="parameter" variability="fixed"><Start value=""/></String>
  </ModelVariables>
  <ModelStructure>
{output(2, "")}
{output(3, "0" if feedthrough else "")}
{output(4, "")}
{output(10, "")}
    <InitialUnknown valueReference="2"/>
    <InitialUnknown valueReference="3"/>
    <InitialUnknown valueReference="4"/>
    <InitialUnknown valueReference="10"/>
  </ModelStructure>
</fmiModelDescription>
"""


def conformance_description(version: int, deps: bool = True) -> str:
    """The model description of the conformance variant (see the module's description):
    the lag's plus terminate_time, x0_from_u, the integer input n and its echo n_out, and
    ``min``/``max`` on K."""
    if version == 2:
        xml = model_description_2(deps)
        xml = xml.replace('<ScalarVariable name="K" valueReference="5" causality="parameter" variability="fixed">'
                          '<Real start="1"/>',
                          '<ScalarVariable name="K" valueReference="5" causality="parameter" variability="fixed">'
                          '<Real start="1" min="-5" max="5"/>')
        more = """    <ScalarVariable name="terminate_time" valueReference="12" causality="parameter" variability="fixed"><Real start="-1" unit="s"/></ScalarVariable>
    <ScalarVariable name="x0_from_u" valueReference="13" causality="parameter" variability="fixed"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="n" valueReference="14" causality="input" variability="discrete"><Integer start="0"/></ScalarVariable>
    <ScalarVariable name="n_out" valueReference="15" causality="output" variability="discrete" initial="calculated"><Integer/></ScalarVariable>
    <ScalarVariable name="discard_time" valueReference="16" causality="parameter" variability="fixed"><Real start="-1" unit="s"/></ScalarVariable>
  </ModelVariables>"""
        xml = xml.replace("  </ModelVariables>", more)
        n_out = f'      <Unknown index="15"{" dependencies=" + chr(34) + "14" + chr(34) if deps else ""}/>'
        xml = xml.replace("    </Outputs>", n_out + "\n    </Outputs>")
        xml = xml.replace("    </InitialUnknowns>", '      <Unknown index="15"/>\n    </InitialUnknowns>')
        return xml
    xml = model_description_3(deps)
    xml = xml.replace('<Float64 name="K" valueReference="5" causality="parameter" variability="fixed" start="1"/>',
                      '<Float64 name="K" valueReference="5" causality="parameter" variability="fixed" start="1" '
                      'min="-5" max="5"/>')
    more = """    <Float64 name="terminate_time" valueReference="12" causality="parameter" variability="fixed" start="-1" unit="s"/>
    <Float64 name="x0_from_u" valueReference="13" causality="parameter" variability="fixed" start="0"/>
    <Int8 name="n" valueReference="14" causality="input" variability="discrete" start="0"/>
    <Int8 name="n_out" valueReference="15" causality="output" variability="discrete"/>
  </ModelVariables>"""
    xml = xml.replace("  </ModelVariables>", more)
    n_out = f'    <Output valueReference="15"{" dependencies=" + chr(34) + "14" + chr(34) if deps else ""}/>'
    xml = xml.replace('    <InitialUnknown valueReference="2"/>',
                      n_out + '\n    <InitialUnknown valueReference="2"/>')
    xml = xml.replace("  </ModelStructure>", '    <InitialUnknown valueReference="15"/>\n  </ModelStructure>')
    return xml


def platform_dir(version: int) -> str:
    """The folder under ``binaries/`` holding this platform's library."""
    import fmpy
    return fmpy.platform if version == 2 else fmpy.platform_tuple


def write_fmu(path: Path, xml: str | None, files: dict | None = None) -> Path:
    """Zip a model description (None: leave it out) and ``{archive name: bytes or Path}``."""
    path = Path(path)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        if xml is not None:
            zf.writestr("modelDescription.xml", xml)
        for name, content in (files or {}).items():
            zf.writestr(name, content.read_bytes() if isinstance(content, Path) else content)
    return path


# ----------------------------------------------------------------------------- model exchange
#: value references of the model-exchange FMU (both FMI versions)
ME_VR = {"u": 0, "y": 1, "w": 2, "a": 3, "b": 4, "x0": 5, "level": 6, "t_event": 7, "jump": 8,
         "crossed": 9, "jumped": 10, "der_y": 11, "der_w": 12, "z": 13}
ME_GUID = "{8a0d4f6e-3c1b-4e59-a7d2-6b9e0c4f1a38}"

_ME_COMMON_C = _BASE_C + r"""
/* the model-exchange test model (see the module's description) */
typedef struct {
    double time, x[2], u, a, b, x0, level, t_event, jump, crossed, jumped;
    char name[256];
} Decay;

static void defaults(Decay *m) {
    m->time = 0; m->x[0] = m->x[1] = 0; m->u = 0; m->a = 1.0; m->b = 1.0; m->x0 = 0.0;
    m->level = 0.5; m->t_event = -1.0; m->jump = 0.0; m->crossed = 0; m->jumped = 0;
}

static Decay *new_decay(const char *name) {
    Decay *m = calloc(1, sizeof(Decay));
    defaults(m);
    strncpy(m->name, name ? name : "", sizeof(m->name) - 1);
    log_event("instantiate", m->name);
    return m;
}

static void start_decay(Decay *m) {
    m->x[0] = m->x0; m->x[1] = 0.0; m->jumped = 0; m->crossed = m->x[0] > m->level;
}

static double der(const Decay *m, int i) { return i == 0 ? -m->a * m->x[0] + m->b * m->u : m->x[0]; }
static double indicator(const Decay *m) { return m->x[0] - m->level; }
static int time_event_pending(const Decay *m) { return m->t_event >= 0 && !m->jumped; }

/* event mode: the time event adds `jump` to y (once); `crossed` follows the level */
static int update_decay(Decay *m) {
    int changed = 0;
    if (time_event_pending(m) && m->time >= m->t_event - 1e-12) {
        m->x[0] += m->jump; m->jumped = 1; changed = 1;
    }
    m->crossed = m->x[0] > m->level;
    return changed;
}

static double *ref(Decay *m, unsigned vr) {
    switch (vr) {
        case 0: return &m->u;  case 1: return &m->x[0]; case 2: return &m->x[1]; case 3: return &m->a;
        case 4: return &m->b;  case 5: return &m->x0;   case 6: return &m->level; case 7: return &m->t_event;
        case 8: return &m->jump; case 9: return &m->crossed; case 10: return &m->jumped;
        default: return NULL;
    }
}

static int get_value(Decay *m, unsigned vr, double *out) {
    double *p = ref(m, vr);
    if (p) { *out = *p; return 1; }
    if (vr == 11 || vr == 12) { *out = der(m, vr - 11); return 1; }
    if (vr == 13) { *out = indicator(m); return 1; }
    return 0;
}

static int set_value(Decay *m, unsigned vr, double v) {
    double *p = ref(m, vr);
    if (!p || vr == 9 || vr == 10) return 0;
    *p = v;
    return 1;
}
"""

#: the model-exchange functions that differ between the versions only in their names
#: (in the spelling of :func:`_in_version`)
_ME_SHARED_C = r"""
void FMI_FreeInstance(FMI_Instance c) { Decay *m = c; if (!m) return; log_event("free", m->name); free(m); }
FMI_Status FMI_ExitInitializationMode(FMI_Instance c) { start_decay(c); return FMI_OK; }
FMI_Status FMI_Terminate(FMI_Instance c) { log_event("terminate", ((Decay *)c)->name); return FMI_OK; }
FMI_Status FMI_Reset(FMI_Instance c) { Decay *m = c; log_event("reset", m->name); defaults(m); return FMI_OK; }

FMI_Status FMI_EnterEventMode(FMI_Instance c) { return FMI_OK; }
FMI_Status FMI_EnterContinuousTimeMode(FMI_Instance c) { return FMI_OK; }
FMI_Status FMI_CompletedIntegratorStep(FMI_Instance c, FMI_Boolean noSet, FMI_Boolean *enter, FMI_Boolean *term) {
    log_event("completed", ((Decay *)c)->name);
    *enter = FMI_False; *term = FMI_False;
    return FMI_OK;
}
FMI_Status FMI_SetTime(FMI_Instance c, FMI_Float64 t) { ((Decay *)c)->time = t; return FMI_OK; }
FMI_Status FMI_SetContinuousStates(FMI_Instance c, const FMI_Float64 x[], size_t nx) {
    Decay *m = c;
    if (nx != 2) return FMI_Error;
    m->x[0] = x[0]; m->x[1] = x[1];
    return FMI_OK;
}
FMI_Status FMI_GetDerivatives(FMI_Instance c, FMI_Float64 dx[], size_t nx) {
    if (nx != 2) return FMI_Error;
    dx[0] = der(c, 0); dx[1] = der(c, 1);
    return FMI_OK;
}
FMI_Status FMI_GetEventIndicators(FMI_Instance c, FMI_Float64 z[], size_t nz) {
    if (nz != 1) return FMI_Error;
    z[0] = indicator(c);
    return FMI_OK;
}
FMI_Status FMI_GetContinuousStates(FMI_Instance c, FMI_Float64 x[], size_t nx) {
    Decay *m = c;
    if (nx != 2) return FMI_Error;
    x[0] = m->x[0]; x[1] = m->x[1];
    return FMI_OK;
}
FMI_Status FMI_GetNominalsOfContinuousStates(FMI_Instance c, FMI_Float64 x[], size_t nx) {
    for (size_t i = 0; i < nx; ++i) x[i] = 1.0;
    return FMI_OK;
}
"""

_ME2_C = _ME_COMMON_C + _PROLOG_C[2] + r"""
fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    if (type != fmi2ModelExchange) return NULL;
    return new_decay(name);
}
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stopDef, fmi2Real stop) { ((Decay *)c)->time = t0; return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    for (size_t i = 0; i < n; ++i) if (!get_value(c, vr[i], &v[i])) return fmi2Error;
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    for (size_t i = 0; i < n; ++i) if (!set_value(c, vr[i], v[i])) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    Decay *m = c;
    int changed = update_decay(m);
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = changed ? fmi2True : fmi2False;
    info->nextEventTimeDefined = time_event_pending(m) ? fmi2True : fmi2False;
    info->nextEventTime = m->t_event;
    return fmi2OK;
}
""" + _in_version(_ME_SHARED_C, 2)

_ME3_C = _ME_COMMON_C + _PROLOG_C[3] + r"""
fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String res, fmi3Boolean visible,
                                          fmi3Boolean logging, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback logger) {
    return new_decay(name);
}
fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol, fmi3Float64 t0,
                                       fmi3Boolean stopDef, fmi3Float64 stop) { ((Decay *)c)->time = t0; return fmi3OK; }

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[], size_t nv) {
    if (nv != n) return fmi3Error;
    for (size_t i = 0; i < n; ++i) if (!get_value(c, vr[i], &v[i])) return fmi3Error;
    return fmi3OK;
}
fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[], size_t nv) {
    if (nv != n) return fmi3Error;
    for (size_t i = 0; i < n; ++i) if (!set_value(c, vr[i], v[i])) return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *again, fmi3Boolean *term, fmi3Boolean *nominals,
                                    fmi3Boolean *values, fmi3Boolean *timeDefined, fmi3Float64 *next) {
    Decay *m = c;
    int changed = update_decay(m);
    *again = fmi3False; *term = fmi3False; *nominals = fmi3False;
    *values = changed ? fmi3True : fmi3False;
    *timeDefined = time_event_pending(m) ? fmi3True : fmi3False;
    *next = m->t_event;
    return fmi3OK;
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) { *n = 1; return fmi3OK; }
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) { *n = 2; return fmi3OK; }
""" + _in_version(_ME_SHARED_C, 3)


def compile_me_library(version: int, folder: Path) -> Path:
    """Compile the model-exchange FMU's C for FMI ``version`` into ``folder``; return the
    library (``Decay2`` / ``Decay3``)."""
    source = _ME2_C if version == 2 else _ME3_C
    implemented = set(re.findall(rf"\b(fmi{version}\w+)\s*\(", source))
    return _compile(version, folder, source, f"Decay{version}", f"me_stubs{version}.c", implemented, [])


#: the model-exchange FMU's variables ``(name, causality, variability, start or None
#: (calculated), the state it is the derivative of or None)``: a position is the value
#: reference (:data:`ME_VR`) and, plus one, the FMI 2.0 index; ``z``, the event indicator
#: (last), is a variable in FMI 3.0 only
_ME_VARIABLES = [
    ("u", "input", "continuous", "0", None), ("y", "output", "continuous", None, None),
    ("w", "output", "continuous", None, None), ("a", "parameter", "fixed", "1", None),
    ("b", "parameter", "fixed", "1", None), ("x0", "parameter", "fixed", "0", None),
    ("level", "parameter", "fixed", "0.5", None), ("t_event", "parameter", "fixed", "-1", None),
    ("jump", "parameter", "fixed", "0", None), ("crossed", "output", "discrete", None, None),
    ("jumped", "output", "discrete", None, None), ("der(y)", "local", "continuous", None, "y"),
    ("der(w)", "local", "continuous", None, "w"), ("z", "local", "continuous", None, None),
]
#: the derivatives' dependencies (by name)
_ME_DEPENDENCIES = {"der(y)": ("u", "y"), "der(w)": ("y",)}
_ME_REF = {v[0]: vr for vr, v in enumerate(_ME_VARIABLES)}


def _attr(name: str, value) -> str:
    """`` name="value"`` (nothing for None)."""
    return "" if value is None else f' {name}="{value}"'


def _me_structure(version: int) -> tuple[list, list, list]:
    """``(outputs, derivatives, initial unknowns)`` of the model-exchange FMU: ``(reference,
    dependencies)`` pairs and references, by value reference (FMI 3.0) or index (FMI 2.0)."""
    ref = {name: vr + (version == 2) for name, vr in _ME_REF.items()}
    outputs = [(ref[v[0]], "") for v in _ME_VARIABLES if v[1] == "output"]
    derivatives = [(ref[name], " ".join(str(ref[d]) for d in deps)) for name, deps in _ME_DEPENDENCIES.items()]
    return outputs, derivatives, [r for r, _ in outputs + derivatives]


def me_description_2(cosim: bool = False) -> str:
    """The FMI 2.0 model description of the model-exchange FMU; ``cosim`` also declares a
    co-simulation interface (backed by the library's stubs: for choosing, not running)."""
    cs = '\n  <CoSimulation modelIdentifier="Decay2"/>' if cosim else ""
    variables = "".join(
        f'    <ScalarVariable name="{name}" valueReference="{vr}" causality="{causality}" '
        f'variability="{variability}"{_attr("initial", "calculated" if start is None else None)}>'
        f'<Real{_attr("start", start)}{_attr("derivative", _ME_REF[of] + 1 if of else None)}/></ScalarVariable>\n'
        for vr, (name, causality, variability, start, of) in enumerate(_ME_VARIABLES) if name != "z")
    outputs, derivatives, initial = _me_structure(2)

    def unknowns(pairs):
        return "".join(f'      <Unknown index="{i}"{_attr("dependencies", d)}/>\n' for i, d in pairs)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Decay" guid="{ME_GUID}" generationTool="simwire tests"
    variableNamingConvention="flat" numberOfEventIndicators="1">
  <ModelExchange modelIdentifier="Decay2"/>{cs}
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.01"/>
  <ModelVariables>
{variables}  </ModelVariables>
  <ModelStructure>
    <Outputs>
{unknowns(outputs)}    </Outputs>
    <Derivatives>
{unknowns(derivatives)}    </Derivatives>
    <InitialUnknowns>
{unknowns((i, None) for i in initial)}    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def me_description_3(cosim: bool = False) -> str:
    """The FMI 3.0 model description of the model-exchange FMU (see :func:`me_description_2`)."""
    cs = '\n  <CoSimulation modelIdentifier="Decay3"/>' if cosim else ""
    variables = "".join(
        f'    <Float64 name="{name}" valueReference="{vr}" causality="{causality}" '
        f'variability="{variability}"{_attr("start", start)}{_attr("derivative", _ME_REF[of] if of else None)}/>\n'
        for vr, (name, causality, variability, start, of) in enumerate(_ME_VARIABLES))
    outputs, derivatives, initial = _me_structure(3)
    structure = "".join([*(f'    <Output valueReference="{r}" dependencies="{d}"/>\n' for r, d in outputs),
                         *(f'    <ContinuousStateDerivative valueReference="{r}" dependencies="{d}"/>\n'
                           for r, d in derivatives),
                         *(f'    <InitialUnknown valueReference="{r}"/>\n' for r in initial)])
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Decay" instantiationToken="{ME_GUID}"
    generationTool="simwire tests" variableNamingConvention="flat">
  <ModelExchange modelIdentifier="Decay3"/>{cs}
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.01"/>
  <ModelVariables>
    <Float64 name="time" valueReference="100" causality="independent" variability="continuous"/>
{variables}  </ModelVariables>
  <ModelStructure>
{structure}    <EventIndicator valueReference="{_ME_REF["z"]}"/>
  </ModelStructure>
</fmiModelDescription>
"""


class FMUFactory:
    """Builds the test FMUs into one folder; each library is compiled once."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self._libs: dict = {}  # version, or (version, fault) -> library

    def library(self, version: int) -> Path:
        if version not in self._libs:
            self._libs[version] = compile_library(version, self.folder / f"build{version}")
        return self._libs[version]

    def lag(self, version: int = 2, deps: bool = True, name: str | None = None,
            once_per_process: bool = False, feedthrough: bool = True, fmu_state: bool = True) -> Path:
        """The lag FMU for FMI ``version`` with or without declared output dependencies
        (``feedthrough=False``: declared, every one empty); ``fmu_state=False`` leaves
        ``canGetAndSetFMUstate`` undeclared (false)."""
        lib = self.library(version)
        xml = (model_description_2(deps, once_per_process, feedthrough, fmu_state) if version == 2
               else model_description_3(deps, feedthrough, fmu_state))
        name = name or (f"lag{version}{'' if deps else '_nodeps'}{'' if feedthrough else '_nofeed'}"
                        f"{'_once' if once_per_process else ''}{'' if fmu_state else '_nostate'}.fmu")
        return write_fmu(self.folder / name, xml,
                         {f"binaries/{platform_dir(version)}/{lib.name}": lib})

    def model_exchange(self, version: int = 2, cosim: bool = False) -> Path:
        """The model-exchange FMU (see the module's description); ``cosim`` also declares
        a co-simulation interface (for choosing between the two, not for running it)."""
        key = ("me", version)
        if key not in self._libs:
            self._libs[key] = compile_me_library(version, self.folder / f"build_me{version}")
        lib = self._libs[key]
        xml = me_description_2(cosim) if version == 2 else me_description_3(cosim)
        return write_fmu(self.folder / f"decay{version}{'_both' if cosim else ''}.fmu", xml,
                         {f"binaries/{platform_dir(version)}/{lib.name}": lib})

    def conformance(self, version: int = 2, deps: bool = True) -> Path:
        """The conformance variant of the lag (see the module's description)."""
        lib = self.library(version)
        name = f"conf{version}{'' if deps else '_nodeps'}.fmu"
        return write_fmu(self.folder / name, conformance_description(version, deps),
                         {f"binaries/{platform_dir(version)}/{lib.name}": lib})

    def with_members(self, name: str, members: list, version: int = 2) -> Path:
        """A lag FMU (``deps``) followed by extra members ``[(archive name, bytes)]``, which
        may repeat a name (zipfile warns; the archive holds both copies)."""
        import warnings
        lib = self.library(version)
        xml = model_description_2() if version == 2 else model_description_3()
        path = self.folder / name
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "Duplicate name": on purpose
            with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
                zf.writestr("modelDescription.xml", xml)
                zf.writestr(f"binaries/{platform_dir(version)}/{lib.name}", lib.read_bytes())
                for member, content in members:
                    zf.writestr(member, content)
        return path

    def faulty(self, version: int, fault: str) -> Path:
        """The lag FMU whose ``doStep`` at ``fail_time`` crashes (``"segfault"``) or never
        returns (``"hang"``); see :func:`compile_library`."""
        key = (version, fault)
        if key not in self._libs:
            self._libs[key] = compile_library(version, self.folder / f"build{version}_{fault}", fault)
        lib = self._libs[key]
        xml = model_description_2() if version == 2 else model_description_3()
        return write_fmu(self.folder / f"lag{version}_{fault}.fmu", xml,
                         {f"binaries/{platform_dir(version)}/{lib.name}": lib})

    def other_platform(self) -> Path:
        """A sound model description, but binaries only for Windows and macOS."""
        return write_fmu(self.folder / "lag_windows_mac.fmu", model_description_2(),
                         {"binaries/win64/Lag2.dll": b"MZ not a real library",
                          "binaries/darwin64/Lag2.dylib": b"not a real library"})

    def without_model_description(self) -> Path:
        return write_fmu(self.folder / "no_md.fmu", None,
                         {f"binaries/{platform_dir(2)}/{self.library(2).name}": self.library(2)})

    def malicious(self, kind: str) -> Path:
        """A lag FMU with one hostile member: ``dotdot``, ``absolute`` or ``symlink``."""
        lib = self.library(2)
        path = self.folder / f"evil_{kind}.fmu"
        with zipfile.ZipFile(path, "w") as zf:
            zf.writestr("modelDescription.xml", model_description_2())
            zf.writestr(f"binaries/{platform_dir(2)}/{lib.name}", lib.read_bytes())
            if kind == "dotdot":
                zf.writestr("resources/../../evil.txt", b"escaped")
            elif kind == "absolute":
                zf.writestr(zipfile.ZipInfo("/tmp/simwire_evil_absolute.txt"), b"escaped")
            elif kind == "symlink":
                info = zipfile.ZipInfo("resources/link")
                info.create_system = 3  # unix: external_attr carries the file mode
                info.external_attr = (stat.S_IFLNK | 0o777) << 16
                zf.writestr(info, "/etc/passwd")
            else:
                raise ValueError(kind)
        return path


@pytest.fixture(scope="session")
def fmus(tmp_path_factory) -> FMUFactory:
    """The test FMU builder (session-wide: the C libraries are compiled once)."""
    return FMUFactory(tmp_path_factory.mktemp("fmus"))


@pytest.fixture
def fmu_log(tmp_path, monkeypatch) -> Path:
    """A file the test FMUs append ``instantiate``/``free`` lines to."""
    path = tmp_path / "fmu_calls.log"
    monkeypatch.setenv(LOG_ENV, str(path))
    return path


def calls(log: Path, terminate: bool = False) -> list[tuple[str, str]]:
    """``(event, instance name)`` lines of an FMU call log (``terminate`` lines only when
    ``terminate``)."""
    if not log.exists():
        return []
    found = [tuple(line.split(" ", 1)) for line in log.read_text().splitlines() if line]
    return [c for c in found if terminate or c[0] != "terminate"]


def lag_spec(path, blocks=None, connect=None, stop=1.0, step=0.01, name="lag", **lag):
    """A diagram spec of the FMU at ``path`` as block ``lag`` (its options ``lag``), with
    ``blocks`` and ``connect`` (e.g. :func:`constant_source` and :data:`WIRED`)."""
    spec_blocks = {"lag": {"type": "fmu", "path": str(path), **lag}}
    spec_blocks.update(blocks or {})
    return {"name": name, "time": {"stop": stop, "step": step}, "blocks": spec_blocks,
            "connect": connect or []}


def constant_source(value, name="u"):
    """A constant source ``name`` and a recorder ``rec`` (the blocks around the lag)."""
    return {name: {"type": "source.constant", "value": value}, "rec": {"type": "sink.recorder"}}


#: the lag between :func:`constant_source` and its recorder
WIRED = ["u.out -> lag.u", "lag.y -> rec.y"]


__all__ = ["FMUFactory", "fmus", "fmu_log", "calls", "VR", "LOG_ENV", "lag_spec", "constant_source", "WIRED"]
