"""Tiny FMI 2.0 and 3.0 co-simulation FMUs, built from C with the system compiler.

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
Every ``instantiate`` and ``freeInstance`` appends a line ``instantiate NAME`` /
``free NAME`` to the file named by the environment variable ``SIMWIRE_TEST_FMU_LOG``
(when set), so tests can count them.

Faulty builds of the same lag (:meth:`FMUFactory.faulty`) crash with a segmentation
fault, or hang forever, in ``doStep`` at ``fail_time`` instead of returning an error.

The model description comes in variants: ``deps`` declares the dependencies of the
outputs (``yd`` on ``u``, the others on nothing), ``nodeps`` leaves them out.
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
      "fail_time": 9, "yv": 10, "tag": 11}

_COMMON_C = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    double u, x, K, T, D, x0, fail_time;
    int hold, steps;
    char name[256], tag[64];
    void *logger, *env;
} Lag;

static void init_lag(Lag *m, const char *name) {
    m->K = 1.0; m->T = 1.0; m->D = 0.0; m->x0 = 0.0; m->fail_time = -1.0;
    strncpy(m->name, name ? name : "", sizeof(m->name) - 1);
}

static void log_event(const char *what, const char *name) {
    const char *path = getenv("SIMWIRE_TEST_FMU_LOG");
    if (!path || !*path) return;
    FILE *f = fopen(path, "a");
    if (!f) return;
    fprintf(f, "%s %s\n", what, name);
    fclose(f);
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

static double *real_ref(Lag *m, unsigned vr) {
    switch (vr) {
        case 0: return &m->u;  case 5: return &m->K;  case 6: return &m->T;
        case 7: return &m->D;  case 8: return &m->x0; case 9: return &m->fail_time;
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

_FMI2_C = _COMMON_C + r"""
#include "fmi2Functions.h"

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    Lag *m = calloc(1, sizeof(Lag));
    init_lag(m, name);
    m->logger = (void *)cb->logger;
    m->env = cb->componentEnvironment;
    log_event("instantiate", m->name);
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    Lag *m = c;
    if (!m) return;
    log_event("free", m->name);
    free(m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stopDef, fmi2Real stop) { return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Lag *m = c;
    m->x = m->x0;
    m->steps = (int)strlen(m->tag);
    return fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    for (size_t i = 0; i < n; i++) { if (vr[i] != 11) return fmi2Error; set_tag(c, v[i]); }
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { Lag *m = c; char n[256]; strcpy(n, m->name); init_lag(m, n); return fmi2OK; }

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
    for (size_t i = 0; i < n; i++) { if (vr[i] != 4) return fmi2Error; v[i] = m->steps; }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) { return n ? fmi2Error : fmi2OK; }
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
    advance(m, h);
    return fmi2OK;
}
"""

_FMI3_C = _COMMON_C + r"""
#include "fmi3Functions.h"

static void say(Lag *m, fmi3Status status, const char *text) {
    if (m->logger) ((fmi3LogMessageCallback)m->logger)(m->env, status, "logStatusError", text);
}

const char *fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) { return fmi3OK; }

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String res,
        fmi3Boolean visible, fmi3Boolean logging, fmi3Boolean eventMode, fmi3Boolean earlyReturn,
        const fmi3ValueReference req[], size_t nreq, fmi3InstanceEnvironment env,
        fmi3LogMessageCallback logger, fmi3IntermediateUpdateCallback update) {
    Lag *m = calloc(1, sizeof(Lag));
    init_lag(m, name);
    m->logger = (void *)logger;
    m->env = env;
    log_event("instantiate", m->name);
    return m;
}

void fmi3FreeInstance(fmi3Instance c) {
    Lag *m = c;
    if (!m) return;
    log_event("free", m->name);
    free(m);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol,
        fmi3Float64 t0, fmi3Boolean stopDef, fmi3Float64 stop) { return fmi3OK; }
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    Lag *m = c;
    m->x = m->x0;
    m->steps = (int)strlen(m->tag);
    return fmi3OK;
}
fmi3Status fmi3SetString(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3String v[], size_t nv) {
    for (size_t i = 0; i < n; i++) { if (vr[i] != 11) return fmi3Error; set_tag(c, v[i]); }
    return fmi3OK;
}
fmi3Status fmi3Terminate(fmi3Instance c) { return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance c) { Lag *m = c; char n[256]; strcpy(n, m->name); init_lag(m, n); return fmi3OK; }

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
    return fmi3OK;
}
"""

_IMPLEMENTED = {
    2: set(re.findall(r"\b(fmi2\w+)\s*\(", _FMI2_C)),
    3: set(re.findall(r"\b(fmi3\w+)\s*\(", _FMI3_C)),
}


def _stubs(version: int, header: Path) -> str:
    """Every other FMI function as a stub returning an error status.

    fmpy binds every function of the standard when it loads a library, so they must all
    exist.  The stubs live in their own translation unit, without the header, so their
    (unchecked) signatures cannot clash with the declarations.
    """
    names = re.findall(rf"FMI{version}_Export\s+fmi{version}\w+TYPE\s+(fmi{version}\w+)\s*;",
                       header.read_text())
    missing = [n for n in names if n not in _IMPLEMENTED[version]]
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
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler (cc) to build the test FMUs")
    from fmpy import sharedLibraryExtension
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    headers = _header_dir()
    main = folder / f"lag{version}.c"
    main.write_text(_FMI2_C if version == 2 else _FMI3_C)
    stubs = folder / f"stubs{version}.c"
    stubs.write_text(_stubs(version, headers / f"fmi{version}Functions.h"))
    lib = folder / f"Lag{version}{sharedLibraryExtension}"
    defines = [f"-DLAG_FAULT={FAULTS[fault]}"] if fault else []
    subprocess.run([cc, "-shared", "-fPIC", "-O2", *defines, "-I", str(headers), "-o", str(lib),
                    str(main), str(stubs), "-lm"], check=True, capture_output=True, text=True)
    return lib


# ----------------------------------------------------------------------------- model descriptions
def model_description_2(deps: bool = True, once_per_process: bool = False) -> str:
    """The FMI 2.0 model description; ``deps`` declares the outputs' dependencies."""
    def unknown(index, dependencies):
        attr = f' dependencies="{dependencies}"' if deps else ""
        return f'      <Unknown index="{index}"{attr}/>'
    once = "true" if once_per_process else "false"
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Lag" guid="{GUID}" generationTool="simwire tests"
    variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Lag2" canHandleVariableCommunicationStepSize="true"
      canBeInstantiatedOnlyOncePerProcess="{once}"/>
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
{unknown(4, "1")}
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


def model_description_3(deps: bool = True) -> str:
    """The FMI 3.0 model description; ``deps`` declares the outputs' dependencies."""
    def output(vr, dependencies):
        attr = f' dependencies="{dependencies}"' if deps else ""
        return f'    <Output valueReference="{vr}"{attr}/>'
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Lag" instantiationToken="{GUID}"
    generationTool="simwire tests" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="Lag3" canHandleVariableCommunicationStepSize="true"/>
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
{output(3, "0")}
{output(4, "")}
{output(10, "")}
    <InitialUnknown valueReference="2"/>
    <InitialUnknown valueReference="3"/>
    <InitialUnknown valueReference="4"/>
    <InitialUnknown valueReference="10"/>
  </ModelStructure>
</fmiModelDescription>
"""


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
            once_per_process: bool = False) -> Path:
        """The lag FMU for FMI ``version`` with or without declared output dependencies."""
        lib = self.library(version)
        xml = model_description_2(deps, once_per_process) if version == 2 else model_description_3(deps)
        name = name or f"lag{version}{'' if deps else '_nodeps'}{'_once' if once_per_process else ''}.fmu"
        return write_fmu(self.folder / name, xml,
                         {f"binaries/{platform_dir(version)}/{lib.name}": lib})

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


def calls(log: Path) -> list[tuple[str, str]]:
    """``(event, instance name)`` lines of an FMU call log."""
    if not log.exists():
        return []
    return [tuple(line.split(" ", 1)) for line in log.read_text().splitlines() if line]


__all__ = ["FMUFactory", "fmus", "fmu_log", "calls", "VR", "LOG_ENV"]
