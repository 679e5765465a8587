"""Do-nothing native C FMUs with exactly the variables of a given FMU (the benchmark floor).

``native_null_fmu(source, out_dir)`` reads ``source``'s model description, generates a C
implementation of FMI 2.0 Co-Simulation whose variables are a value buffer initialised with the
start values and whose ``fmi2DoStep`` does nothing, compiles it and packs it with the same model
description (model identifier ``NativeNull<identifier>``, apart from the Python do-nothing FMUs'
``Null*``). A master driving such FMUs costs what
the FMI calls alone cost: the floor every co-simulation run is reported against.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from fmu_runtime.packaging import fmi_headers

_C_TEMPLATE = r"""
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

#define N_VALUES @N@
static const double real_start[N_VALUES > 0 ? N_VALUES : 1] = {@REALS@};
static const int int_start[N_VALUES > 0 ? N_VALUES : 1] = {@INTS@};

typedef struct { double r[N_VALUES]; int i[N_VALUES]; } Values;

static void start(Values *v) {
    memcpy(v->r, real_start, sizeof v->r);
    memcpy(v->i, int_start, sizeof v->i);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                               const fmi2String cats[]) {
    (void)c; (void)on; (void)n; (void)cats; return fmi2OK;
}
fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *f,
                              fmi2Boolean visible, fmi2Boolean logging) {
    (void)name; (void)type; (void)guid; (void)resources; (void)f; (void)visible; (void)logging;
    Values *v = calloc(1, sizeof *v);
    if (v) start(v);
    return v;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real d,
                               fmi2Boolean e, fmi2Real g) {
    (void)c; (void)a; (void)b; (void)d; (void)e; (void)g; return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { start(c); return fmi2OK; }

#define ACCESS(NAME, TYPE, FIELD, DIRECTION)                                                 \
    fmi2Status NAME(fmi2Component c, const fmi2ValueReference vr[], size_t n, TYPE value[]) { \
        Values *v = c;                                                                      \
        for (size_t k = 0; k < n; k++) {                                                    \
            if (vr[k] >= N_VALUES) return fmi2Error;                                         \
            DIRECTION;                                                                      \
        }                                                                                   \
        return fmi2OK;                                                                      \
    }
ACCESS(fmi2GetReal, fmi2Real, r, value[k] = v->r[vr[k]])
ACCESS(fmi2GetInteger, fmi2Integer, i, value[k] = v->i[vr[k]])
ACCESS(fmi2GetBoolean, fmi2Boolean, i, value[k] = v->i[vr[k]])

#define STORE(NAME, TYPE, FIELD)                                                             \
    fmi2Status NAME(fmi2Component c, const fmi2ValueReference vr[], size_t n,                \
                    const TYPE value[]) {                                                    \
        Values *v = c;                                                                      \
        for (size_t k = 0; k < n; k++) {                                                    \
            if (vr[k] >= N_VALUES) return fmi2Error;                                         \
            v->FIELD[vr[k]] = value[k];                                                     \
        }                                                                                   \
        return fmi2OK;                                                                      \
    }
STORE(fmi2SetReal, fmi2Real, r)
STORE(fmi2SetInteger, fmi2Integer, i)
STORE(fmi2SetBoolean, fmi2Boolean, i)

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String value[]) {
    (void)c; (void)vr; (void)value; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String value[]) {
    (void)c; (void)vr; (void)value; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    Values *copy = *s ? *s : malloc(sizeof(Values));
    if (!copy) return fmi2Error;
    memcpy(copy, c, sizeof(Values));
    *s = copy;
    return fmi2OK;
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    memcpy(c, s, sizeof(Values)); return fmi2OK;
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)c; free(*s); *s = NULL; return fmi2OK;
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    (void)c; (void)s; *size = sizeof(Values); return fmi2OK;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)c; if (n < sizeof(Values)) return fmi2Error; memcpy(b, s, sizeof(Values));
    return fmi2OK;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s) {
    (void)c; if (n < sizeof(Values)) return fmi2Error;
    Values *copy = malloc(sizeof(Values));
    if (!copy) return fmi2Error;
    memcpy(copy, b, sizeof(Values)); *s = copy; return fmi2OK;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[],
                                        size_t na, const fmi2ValueReference b[], size_t nb,
                                        const fmi2Real d[], fmi2Real e[]) {
    (void)c; (void)a; (void)na; (void)b; (void)nb; (void)d; (void)e; return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t n, const fmi2Integer o[], const fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t n, const fmi2Integer o[], fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2Error;
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)c; (void)t; (void)h; (void)no_prior; return fmi2OK;
}
fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)c; (void)k; (void)v; return fmi2Discard;
}
"""


def _start_values(root: ET.Element) -> tuple[int, list[float], list[int]]:
    variables = root.findall("ModelVariables/ScalarVariable")
    n = 1 + max((int(sv.get("valueReference", "0")) for sv in variables), default=-1)
    reals, ints = [0.0] * n, [0] * n
    for sv in variables:
        vr, type_node = int(sv.get("valueReference", "0")), sv[0]
        value = type_node.get("start")
        if value is None:
            continue
        if type_node.tag == "Real":
            reals[vr] = float(value)
        elif type_node.tag == "Integer":
            ints[vr] = int(value)
        elif type_node.tag == "Boolean":
            ints[vr] = 1 if value in ("true", "1") else 0
    return n, reals, ints


def native_null_fmu(source: Path, out_dir: Path) -> Path:
    """Build NativeNull<identifier>.fmu in ``out_dir`` with the variables of the FMU ``source``."""
    with zipfile.ZipFile(source) as archive:
        xml = archive.read("modelDescription.xml")
    root = ET.fromstring(xml)
    cs = root.find("CoSimulation")
    assert cs is not None
    identifier = "NativeNull" + cs.get("modelIdentifier", "")
    cs.set("modelIdentifier", identifier)
    root.set("modelName", identifier)
    n, reals, ints = _start_values(root)
    code = (_C_TEMPLATE.replace("@N@", str(n))
            .replace("@REALS@", ", ".join(repr(v) for v in reals) or "0")
            .replace("@INTS@", ", ".join(str(v) for v in ints) or "0"))
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        raise RuntimeError("no C compiler found: it builds the native floor FMUs")
    target = out_dir / f"{identifier}.fmu"
    with tempfile.TemporaryDirectory() as tmp:
        c_file, library = Path(tmp) / "null.c", Path(tmp) / f"{identifier}.so"
        c_file.write_text(code)
        subprocess.run([compiler, "-shared", "-fPIC", "-O2", f"-I{fmi_headers()}", str(c_file),
                        "-o", str(library)], check=True, capture_output=True, text=True)
        with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as fmu:
            fmu.writestr("modelDescription.xml",
                         ET.tostring(root, encoding="UTF-8", xml_declaration=True))
            fmu.write(library, f"binaries/linux64/{identifier}.so")
    return target
