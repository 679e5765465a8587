"""The completed model descriptions: SI units, types, options, bounds and starts, checked
against an independent derivation of the SI dimensions and against the glue's own variables."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest

from cosim.build import controller_recipe, plate_recipe
from cosim.system import structure_for
from fmu_controller.registry import CONTROLLERS
from fmu_runtime.packaging import QUANTITIES, UNITS

# SI base dimensions, and derived units by their definitions (BIPM SI brochure, table 4).
BASE = {"kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "A": {"A": 1}, "rad": {"rad": 1}}
DERIVED = {
    "N": "kg.m/s2",  # newton
    "Pa": "N/m2",  # pascal
    "J": "N.m",  # joule
    "W": "J/s",  # watt
    "C": "A.s",  # coulomb
    "V": "W/A",  # volt
    "F": "C/V",  # farad
    "Hz": "1/s",  # hertz
}
# Real variables whose dimension has no consistent SI expression (documented on the gain).
UNITLESS_BY_DESIGN: set[str] = set()


def dimension(unit: str) -> dict[str, int]:
    """SI base exponents of a unit written like 'N.s/m', 'kg/m3', '1/s2', 'F/m'."""
    out: dict[str, int] = {}

    def add(term: str, sign: int) -> None:
        match = re.fullmatch(r"([A-Za-z]+)(\d*)", term)
        if term == "1":
            return
        assert match, term
        name, power = match.group(1), int(match.group(2) or 1)
        base = BASE.get(name) or dimension(DERIVED[name])
        for key, exponent in base.items():
            out[key] = out.get(key, 0) + sign * power * exponent

    numerator, _, denominator = unit.partition("/")
    for term in numerator.split("."):
        add(term, 1)
    for term in denominator.split(".") if denominator else []:
        add(term, -1)
    return {k: v for k, v in out.items() if v}


@pytest.mark.parametrize("unit", sorted(UNITS))
def test_unit_table_matches_the_si_definitions(unit: str) -> None:
    assert UNITS[unit] == dimension(unit)


def recipes() -> dict[str, object]:
    structure = structure_for()
    out = {"Plate": plate_recipe(structure)}
    for law in CONTROLLERS.values():
        out[law.model_identifier] = controller_recipe(law, structure)
    return out


def model_description(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as archive:
        return ET.fromstring(archive.read("modelDescription.xml"))


@pytest.mark.parametrize("identifier", ["Plate", *[c.model_identifier
                                                   for c in CONTROLLERS.values()]])
def test_model_description_matches_the_glue(fmu_dir: Path, identifier: str) -> None:
    root = model_description(fmu_dir / f"{identifier}.fmu")
    specs = {s.name: s for s in recipes()[identifier].variables()}  # type: ignore[attr-defined]
    units = {u.get("name"): u for u in root.iter("Unit")}
    for name, unit in units.items():
        base = {k: int(v) for k, v in unit.find("BaseUnit").attrib.items()}  # type: ignore[union-attr]
        assert base == dimension(name), name
    types = {t.get("name"): t[0] for t in root.iter("SimpleType")}
    seen = set()
    for sv in root.iter("ScalarVariable"):
        name = sv.get("name")
        spec = specs[name]
        seen.add(name)
        node = sv[0]
        assert (sv.get("causality"), sv.get("variability")) == (spec.causality,
                                                                 spec.variability), name
        if spec.enumeration:
            assert node.tag == "Enumeration" and node.get("declaredType") == spec.enumeration
            items = [(i.get("name"), int(i.get("value"))) for i in types[spec.enumeration]]
            assert items == [(item, k) for k, (item, _) in enumerate(spec.items)], name
        else:
            assert node.tag == spec.kind, name
        parse = float if spec.kind == "Real" else int
        bounds = [parse(node.get(k)) if node.get(k) is not None else None
                  for k in ("min", "max")]
        assert bounds == [spec.min, spec.max], name
        if node.get("start") is not None:
            start = node.get("start")
            value = {"Real": float, "Integer": int}.get(spec.kind, lambda t: t == "true")(start)
            assert value == spec.start, name
            if bounds[0] is not None:
                assert value >= bounds[0], name
            if bounds[1] is not None:
                assert value <= bounds[1], name
        if spec.kind == "Real":
            assert node.get("unit") == spec.unit, name
            if spec.causality == "parameter" and name not in UNITLESS_BY_DESIGN:
                assert spec.unit is not None, f"parameter {name} has no unit"
            if spec.unit in QUANTITIES:
                declared = types[node.get("declaredType")]
                assert declared.get("quantity") == QUANTITIES[spec.unit][0]
                assert declared.get("unit") == spec.unit
                display = QUANTITIES[spec.unit][1]
                if display is not None:
                    assert declared.get("displayUnit") == display[0]
                    shown = units[spec.unit].find("DisplayUnit")
                    assert shown is not None and shown.get("name") == display[0]
                    assert float(shown.get("factor")) == display[1]  # type: ignore[arg-type]
    assert seen == set(specs)
    assert "smartplate-cosim" in root.get("generationTool", "")
    assert "pythonfmu" in root.get("generationTool", "")
    assert root.get("copyright") and root.get("license") == "MIT"
    with zipfile.ZipFile(fmu_dir / f"{identifier}.fmu") as archive:
        assert archive.read("model.png")[:8] == b"\x89PNG\r\n\x1a\n"


def test_options_are_set_by_name_or_number(fmu_dir: Path) -> None:
    from cosim.master import ConfigurationError, CoSimulation

    def q1(*settings: str) -> float:
        run = CoSimulation(fmu_dir / "Plate.fmu", None, ["pulse_F=200", *settings],
                           leave_unconnected=["f_ext"]).run(0.01, 1e-4)
        return float(run["plate.q[1]"][-1])

    immovable = q1()  # the default
    assert q1("inplane=movable") == q1("inplane=0") != immovable
    with pytest.raises(ConfigurationError, match=r"inplane is Enumeration: '2' is not one of "
                                                 r"movable \(0\), immovable \(1\)"):
        q1("inplane=2")
