"""System structure files for other co-simulation tools: SSP 1.0 and OSP.

``export_ssp`` writes an SSP 1.0 package: ``SystemStructure.ssd`` (components, connectors,
connections, parameter values, default experiment with the Open Simulation Platform's
fixed-step annotation) plus the FMUs under ``resources/``. fmpy.ssp reads it, libcosim runs it.
``export_osp`` writes an ``OspSystemStructure.xml`` with the FMUs beside it, for libcosim and the
OSP tools. Both describe the same system as ``cosim run``: plate ``v_sens[k]`` -> controller
``v_sens[k]``, controller ``v_act[k]`` -> plate ``v_act[k]``, with the same parameter values.

The parameter values reach each tool differently: the SSD binds them inline (libcosim applies
them); fmpy.ssp ignores an SSD's bindings, so the package also carries them as a standalone
``resources/parameters.ssv`` to pass as ``parameter_set``; the OSP file sets them as initial
values. Every external master tested steps in Jacobi order (``ORDERING_NOTE``). The FMUs in an
export declare their options as Integers (``options_as_integers``: libcosim ignores FMI 2.0
Enumerations). The values are checked by the FMUs themselves (through their initialization)
before anything is written, once per export: ``export_ssp_and_osp`` writes both files from one
``ExportedSystem``. The SSD tells libcosim how many worker threads to step the FMUs in
(``worker_threads``, default 0: the FMUs step in the calling thread, see ``export_ssp``); an
OSP file has no place for that, so libcosim uses its default pool there.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Sequence
from pathlib import Path
from xml.etree import ElementTree as ET

from .fmi import access_type, model_description
from .master import CoSimulation
from .system import (
    CTRL,
    PLATE,
    Assignment,
    ConfigurationError,
    connections,
    resolve_assignments,
    variable_kinds,
)

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_SSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
OSP = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
SSV_RESOURCE = "resources/parameters.ssv"

ORDERING_NOTE = (
    "External masters step every FMU from the outputs of the previous step (Jacobi ordering: "
    "one step of delay in the loop); cosim run's default is Gauss-Seidel (controller then plate, "
    "no delay), so the results differ by about 2 % in q[1]. To reproduce an external master, "
    "run cosim with --ordering jacobi.")


class ExportedSystem:
    """The two FMUs, their connections and resolved parameter values, checked in the FMUs.

    Building one instantiates each FMU once (``CoSimulation.check_setup``); pass it to
    ``export_ssp`` and ``export_osp`` as ``system`` to write both files from one check.
    """

    def __init__(self, plate_fmu: str | Path, controller_fmu: str | Path,
                 parameters: Sequence[str] = (), step: float = 1e-4,
                 stop_time: float = 2.0) -> None:
        self.fmus = {PLATE: Path(plate_fmu), CTRL: Path(controller_fmu)}
        if self.fmus[PLATE].name == self.fmus[CTRL].name:  # one resources/ folder holds both
            raise ConfigurationError(f"the controller FMU {controller_fmu} has the plate's file "
                                     f"name {self.fmus[PLATE].name}; rename it")
        self.variables = {key: {v.name: v for v in model_description(path).modelVariables}
                          for key, path in self.fmus.items()}
        causalities = {key: {n: v.causality for n, v in vs.items()}
                       for key, vs in self.variables.items()}
        # (source element, source variable, target element, target variable)
        self.connections = connections(causalities[PLATE], causalities[CTRL])
        sens = [c for c in self.connections if c[0] == PLATE]
        act = [c for c in self.connections if c[0] == CTRL]
        if not sens or len(sens) != len(act):
            raise ConfigurationError(f"{plate_fmu} and {controller_fmu} connect {len(sens)} "
                                     f"v_sens and {len(act)} v_act variables: they must match "
                                     "and be at least one (same --patches)")
        self.values: dict[str, dict[str, tuple[str, object]]] = {PLATE: {}, CTRL: {}}
        kinds = {key: variable_kinds(vs.values()) for key, vs in self.variables.items()}
        for key, name, value in resolve_assignments([Assignment.parse(p) for p in parameters],
                                                    kinds):
            self.values[key][name] = (kinds[key][name][0], value)
        # What cosim run refuses, the export refuses: the times, the FMUs' fit (patch counts,
        # modes, connections) and every value in the FMUs themselves, before a file exists.
        CoSimulation(plate_fmu, controller_fmu, parameters,
                     leave_unconnected=["f_ext"]).check_setup(stop_time, step)

    def connectors(self, key: str) -> list[tuple[str, str]]:
        """(name, kind) of every connected variable of one element."""
        out = []
        for src, src_var, dst, dst_var in self.connections:
            if src == key:
                out.append((src_var, "output"))
            if dst == key:
                out.append((dst_var, "input"))
        return sorted(set(out))


def _literal(kind: str, value: object) -> str:
    if kind == "Boolean":
        return "true" if value else "false"
    return repr(value) if kind == "Real" else str(value)


def export_ssp(path: str | Path, plate_fmu: str | Path, controller_fmu: str | Path,
               parameters: Sequence[str] = (), step: float = 1e-4, stop_time: float = 2.0,
               name: str = "SmartPlate", worker_threads: int | None = 0) -> Path:
    """Write an SSP 1.0 package (.ssp) of the plate and controller.

    ``worker_threads`` becomes libcosim's ``numWorkerThreads`` (None: libcosim's default, one
    thread fewer than the cores). With worker threads libcosim hands every step of every FMU to
    a thread and waits for it: several context switches per step, which cost more than the
    step of these FMUs itself (a few microseconds) and vary with where the scheduler puts the
    threads; in the calling thread (0) libcosim steps them faster and steadily.
    """
    _check_worker_threads(worker_threads)
    system = ExportedSystem(plate_fmu, controller_fmu, parameters, step, stop_time)
    return _write_ssp(path, system, step, stop_time, name, worker_threads)


def export_osp(out_dir: str | Path, plate_fmu: str | Path, controller_fmu: str | Path,
               parameters: Sequence[str] = (), step: float = 1e-4,
               stop_time: float | None = None) -> Path:
    """Write OspSystemStructure.xml and copy the FMUs beside it."""
    system = ExportedSystem(plate_fmu, controller_fmu, parameters, step,
                            stop_time if stop_time is not None else step)
    return _write_osp(out_dir, system, step, stop_time)


def export_ssp_and_osp(ssp_path: str | Path, osp_dir: str | Path, plate_fmu: str | Path,
                       controller_fmu: str | Path, parameters: Sequence[str] = (),
                       step: float = 1e-4, stop_time: float = 2.0, name: str = "SmartPlate",
                       worker_threads: int | None = 0) -> tuple[Path, Path]:
    """``export_ssp`` and ``export_osp`` of one system, its values checked in the FMUs once;
    returns (the .ssp package, the OspSystemStructure.xml).
    """
    _check_worker_threads(worker_threads)
    system = ExportedSystem(plate_fmu, controller_fmu, parameters, step, stop_time)
    return (_write_ssp(ssp_path, system, step, stop_time, name, worker_threads),
            _write_osp(osp_dir, system, step, stop_time))


def c_host_warnings(fmu: str | Path) -> list[str]:
    """Why a C host (libcosim, ecos, a C master) may not load this FMU, or nothing: a plain
    pythonfmu binary does not link libpython, so outside a Python host it needs libpython
    preloaded (the project's FMUs carry a native front that loads it).
    """
    try:
        with zipfile.ZipFile(fmu) as archive:
            names = set(archive.namelist())
    except (OSError, zipfile.BadZipFile):
        return []  # the export's own checks say what is wrong with the file
    if "resources/slavemodule.txt" in names and "resources/python_runtime.txt" not in names:
        return [f"{Path(fmu).name} is a plain pythonfmu FMU: C hosts (libcosim, ecos, a C "
                "master) load it only with libpython preloaded (LD_PRELOAD=<libpython3.x.so>), "
                "else it fails with an undefined Python symbol; fmpy and other Python hosts "
                "run it as it is"]
    return []


def _check_worker_threads(worker_threads: object) -> None:
    if worker_threads is not None and (isinstance(worker_threads, bool)
                                       or not isinstance(worker_threads, int)
                                       or worker_threads < 0):
        raise ConfigurationError(f"worker_threads must be None or an integer >= 0, got "
                                 f"{worker_threads!r}")


def _write_ssp(path: str | Path, system: ExportedSystem, step: float, stop_time: float,
               name: str, worker_threads: int | None) -> Path:
    for prefix, uri in (("ssd", SSD), ("ssc", SSC), ("ssv", SSV), ("osp", OSP_SSP)):
        ET.register_namespace(prefix, uri)
    root = ET.Element(f"{{{SSD}}}SystemStructureDescription", {"name": name, "version": "1.0"})
    sys_el = ET.SubElement(root, f"{{{SSD}}}System", {"name": name})
    elements = ET.SubElement(sys_el, f"{{{SSD}}}Elements")
    for key, fmu in system.fmus.items():
        comp = ET.SubElement(elements, f"{{{SSD}}}Component", {
            "name": key, "type": "application/x-fmu-sharedlibrary",
            "source": f"resources/{fmu.name}"})
        conns = ET.SubElement(comp, f"{{{SSD}}}Connectors")
        for var, kind in system.connectors(key):
            c = ET.SubElement(conns, f"{{{SSD}}}Connector", {"name": var, "kind": kind})
            ET.SubElement(c, f"{{{SSC}}}Real")
        if system.values[key]:
            bindings = ET.SubElement(comp, f"{{{SSD}}}ParameterBindings")
            binding = ET.SubElement(bindings, f"{{{SSD}}}ParameterBinding")
            pvalues = ET.SubElement(binding, f"{{{SSD}}}ParameterValues")
            pset = ET.SubElement(pvalues, f"{{{SSV}}}ParameterSet",
                                 {"version": "1.0", "name": f"{key}_parameters"})
            params = ET.SubElement(pset, f"{{{SSV}}}Parameters")
            for var, (kind, value) in system.values[key].items():
                p = ET.SubElement(params, f"{{{SSV}}}Parameter", {"name": var})
                ET.SubElement(p, f"{{{SSV}}}{access_type(kind)}", {"value": _literal(kind, value)})
    connections = ET.SubElement(sys_el, f"{{{SSD}}}Connections")
    for src, src_var, dst, dst_var in system.connections:
        ET.SubElement(connections, f"{{{SSD}}}Connection", {
            "startElement": src, "startConnector": src_var,
            "endElement": dst, "endConnector": dst_var})
    experiment = ET.SubElement(root, f"{{{SSD}}}DefaultExperiment",
                               {"startTime": "0", "stopTime": repr(float(stop_time))})
    annotations = ET.SubElement(experiment, f"{{{SSD}}}Annotations")
    annotation = ET.SubElement(annotations, f"{{{SSC}}}Annotation",
                               {"type": "com.opensimulationplatform"})
    algorithm = ET.SubElement(annotation, f"{{{OSP_SSP}}}Algorithm")
    fixed_step = {"baseStepSize": repr(float(step))}
    if worker_threads is not None:
        fixed_step["numWorkerThreads"] = str(worker_threads)
    ET.SubElement(algorithm, f"{{{OSP_SSP}}}FixedStepAlgorithm", fixed_step)
    ET.indent(root)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("SystemStructure.ssd",
                         ET.tostring(root, encoding="UTF-8", xml_declaration=True))
        archive.writestr(SSV_RESOURCE, _parameter_values_file(system, name))
        for fmu in system.fmus.values():
            archive.writestr(f"resources/{fmu.name}", options_as_integers(fmu))
    tmp.replace(path)
    return path


def options_as_integers(fmu: Path) -> bytes:
    """The FMU's bytes with its Enumeration options declared as plain Integers.

    libcosim ignores FMI 2.0 Enumeration variables (it can neither set nor read them, and an
    OSP file that sets one is refused), while every FMI tool accesses an Enumeration as an
    Integer anyway; the copies in an export therefore declare the options (``inplane``,
    ``drift``, ...) as Integers with the same value references, bounds and start values. The
    GUID and everything else are unchanged.
    """
    buffer = io.BytesIO()
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info.filename)
            if info.filename == "modelDescription.xml":
                root = ET.fromstring(data)
                for sv in root.iter("ScalarVariable"):
                    if sv[0].tag == "Enumeration":
                        sv[0].tag = "Integer"
                        sv[0].attrib.pop("declaredType", None)
                data = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
            dst.writestr(info, data)
    return buffer.getvalue()


def _parameter_values_file(system: ExportedSystem, name: str) -> bytes:
    """A standalone SSV file with every value under its component path (``plate.pulse_F``).

    The SSD binds the same values inline, which libcosim applies; fmpy.ssp ignores an SSD's
    ParameterBindings and takes values only as ``simulate_ssp(..., parameter_set=...)``, which
    this file gives it: ``read_ssv(ssp, resource="resources/parameters.ssv")``.
    """
    root = ET.Element(f"{{{SSV}}}ParameterSet", {"version": "1.0", "name": f"{name}_parameters"})
    params = ET.SubElement(root, f"{{{SSV}}}Parameters")
    for key, values in system.values.items():
        for var, (kind, value) in values.items():
            p = ET.SubElement(params, f"{{{SSV}}}Parameter", {"name": f"{key}.{var}"})
            ET.SubElement(p, f"{{{SSV}}}{access_type(kind)}", {"value": _literal(kind, value)})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _write_osp(out_dir: str | Path, system: ExportedSystem, step: float,
               stop_time: float | None) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ET.register_namespace("", OSP)
    root = ET.Element(f"{{{OSP}}}OspSystemStructure", {"version": "0.1"})
    ET.SubElement(root, f"{{{OSP}}}StartTime").text = "0.0"
    if stop_time is not None:
        ET.SubElement(root, f"{{{OSP}}}EndTime").text = repr(float(stop_time))
    ET.SubElement(root, f"{{{OSP}}}BaseStepSize").text = repr(float(step))
    ET.SubElement(root, f"{{{OSP}}}Algorithm").text = "fixedStep"
    simulators = ET.SubElement(root, f"{{{OSP}}}Simulators")
    for key, fmu in system.fmus.items():
        (out / fmu.name).write_bytes(options_as_integers(fmu))
        sim = ET.SubElement(simulators, f"{{{OSP}}}Simulator", {"name": key, "source": fmu.name})
        if system.values[key]:
            initial = ET.SubElement(sim, f"{{{OSP}}}InitialValues")
            for var, (kind, value) in system.values[key].items():
                iv = ET.SubElement(initial, f"{{{OSP}}}InitialValue", {"variable": var})
                ET.SubElement(iv, f"{{{OSP}}}{access_type(kind)}",
                              {"value": _literal(kind, value)})
    connections = ET.SubElement(root, f"{{{OSP}}}Connections")
    for src, src_var, dst, dst_var in system.connections:
        vc = ET.SubElement(connections, f"{{{OSP}}}VariableConnection")
        ET.SubElement(vc, f"{{{OSP}}}Variable", {"simulator": src, "name": src_var,
                                                 "causality": "output"})
        ET.SubElement(vc, f"{{{OSP}}}Variable", {"simulator": dst, "name": dst_var,
                                                 "causality": "input"})
    ET.indent(root)
    path = out / "OspSystemStructure.xml"
    path.write_bytes(ET.tostring(root, encoding="UTF-8", xml_declaration=True))
    return path
