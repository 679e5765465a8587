"""The law registry: a new law is one class, and everything else is derived from it."""

from __future__ import annotations

import dataclasses
import importlib
import sys
import zipfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.build import build_all, build_standalone_all
from cosim.master import CoSimulation
from cosim.reference import run_reference
from fmu_controller import CONTROLLERS, ModalController, make_controller, register_law
from fmu_controller.laws import CommonGains, parameter
from fmu_runtime.errors import ParameterError

# A user's law in a module of its own, as docs/guide/adding-a-law.md describes it.
LAW_MODULE = '''
"""Modal position and velocity feedback u = -k_p q^ - k_d q^' (a throwaway law for the registry
test): two gains, and the native kernel runs it through its linear model."""

from dataclasses import dataclass

import numpy as np

from fmu_controller import CommonGains, parameter, register_law
from fmu_controller.laws import LinearLaw, LinearModalController


@dataclass(frozen=True)
class ProportionalGains(CommonGains):
    k_p: float = parameter(1000.0, "N/m", "modal position feedback gain (k_p I)", ge=0.0)
    k_d: float = parameter(0.0, "N.s/m", "modal velocity feedback gain (k_d I)", ge=0.0)


@register_law
class ProportionalLaw(LinearModalController[ProportionalGains]):
    name = "prop"
    model_identifier = "ControllerProp"
    title = "modal position and velocity feedback (registry test)"
    gains_type = ProportionalGains

    def linear_law(self, h: float) -> LinearLaw:
        eye = np.eye(self.n_modes)
        return LinearLaw.static(np.hstack([-self.gains.k_p * eye, -self.gains.k_d * eye]))
'''


@pytest.fixture
def proportional_law(tmp_path: Path) -> Iterator[type[ModalController]]:
    """The law module written to a folder of its own, imported, and unregistered afterwards."""
    folder = tmp_path / "user_laws"
    folder.mkdir()
    (folder / "prop_law.py").write_text(LAW_MODULE)
    sys.path.insert(0, str(folder))
    try:
        module = importlib.import_module("prop_law")
        yield module.ProportionalLaw
    finally:
        CONTROLLERS.pop("prop", None)
        sys.modules.pop("prop_law", None)
        sys.path.remove(str(folder))


# (on the standalone tests' xdist worker: the standalone plate it builds is that worker's)
@pytest.mark.xdist_group("standalone")
def test_a_new_law_gets_an_fmu_that_the_master_runs(proportional_law: type[ModalController],
                                                    tmp_path: Path) -> None:
    out = tmp_path / "fmus"
    built = build_all(out, laws=[proportional_law], log=lambda _m: None)
    assert sorted(p.name for p in built) == ["ControllerProp.fmu", "Plate.fmu"]
    md = read_model_description(str(out / "ControllerProp.fmu"))
    k_p = next(v for v in md.modelVariables if v.name == "k_p")
    assert (k_p.causality, k_p.unit, float(k_p.start)) == ("parameter", "N/m", 1000.0)
    assert k_p.min == "0.0" and k_p.max is None  # the declared bound reaches the FMU
    assert "registry test" in md.description
    with zipfile.ZipFile(out / "ControllerProp.fmu") as archive:  # the law travels with it
        names = archive.namelist()
        assert any(n.startswith("resources/vendored_") and n.endswith("/prop_law.py")
                   for n in names), names
        assert any(n.startswith("resources/prop_fmu_") for n in names), names

    settings = ["ctrl.k_p=20000", "plate.q0[1]=0.0005", "pulse_F=0"]
    run = CoSimulation(out / "Plate.fmu", out / "ControllerProp.fmu", settings,
                       leave_unconnected=["f_ext"]).run(0.02, 1e-4)
    reference = run_reference("prop", settings, 0.02, 1e-4)
    for name, values in reference.columns.items():
        assert np.abs(run[name] - values).max() <= 1e-10 * np.abs(values).max(), name
    # The gain was applied: the default gain gives another trajectory.
    default = CoSimulation(out / "Plate.fmu", out / "ControllerProp.fmu", settings[1:],
                           leave_unconnected=["f_ext"]).run(0.02, 1e-4)
    assert not np.allclose(default["plate.q[1]"], run["plate.q[1]"])

    # A law without a C core goes into the standalone folder as its Python FMU, said so, and
    # runs there with the standalone plate.
    build_standalone_all(out, log=lambda _m: None)
    record = (out / "standalone" / "standalone.txt").read_text()
    assert "standalone/ControllerProp.fmu\tPython FMU, copied\t" in record
    assert not (out / "fmi3" / "ControllerProp.fmu").exists()
    standalone = out / "standalone"
    mixed = CoSimulation(standalone / "Plate.fmu", standalone / "ControllerProp.fmu", settings,
                         leave_unconnected=["f_ext"]).run(0.02, 1e-4)
    for name, values in reference.columns.items():
        assert np.abs(mixed[name] - values).max() <= 1e-10 * np.abs(values).max(), name


def test_the_new_law_runs_natively_through_its_linear_model(
        proportional_law: type[ModalController]) -> None:
    """The law states its linear model and nothing else; the native kernel runs it (the
    generic linear law) with the numpy step's results."""
    from fmu_controller.native_laws import KERNEL

    if not KERNEL.available():
        pytest.skip("native kernel not built")
    native = make_controller("prop", k_p=3e4, k_d=40.0, v_max=5.0)
    reference = make_controller("prop", k_p=3e4, k_d=40.0, v_max=5.0)
    reference.kernel = None
    assert native.kernel is not None
    rng = np.random.default_rng(4)
    for k in range(300):
        v_sens = 0.5 * np.sin(2 * np.pi * 90 * k * 1e-4 + np.arange(2)) + 0.05 * rng.normal(size=2)
        ours, theirs = native.step(k * 1e-4, 1e-4, v_sens), reference.step(k * 1e-4, 1e-4, v_sens)
        assert np.max(np.abs(ours - theirs)) <= 1e-12 * max(np.max(np.abs(theirs)), 1e-300)
    assert native.last.saturated or np.max(np.abs(native.last.v)) > 0


def test_gains_are_checked_against_their_declaration(proportional_law: type[ModalController]
                                                     ) -> None:
    with pytest.raises(ParameterError, match="parameter 'k_d' must be >= 0 N.s/m"):
        make_controller("prop", k_d=-1.0)


def test_position_feedback_stiffens_the_first_mode(proportional_law: type[ModalController]
                                                   ) -> None:
    """Physics of the throwaway law, against the closed form: with 2 modes and 2 patches the
    actuator matrix is invertible, so u = -k q^ adds k to each modal stiffness and the free
    first mode rings at sqrt((K_1 + k) / M_1)."""
    from fmu_controller import run_closed_loop
    from fmu_plate import PlateModel, PlateParams

    params = PlateParams(pulse_F=0.0, q0=(5e-7, 0.0), nonlinear=False, zeta=0.0)
    plate = PlateModel(params)
    k = 2e4
    loop = run_closed_loop(plate, make_controller("prop", params, k_p=k,
                                                  est_bandwidth=2 * np.pi * 4000), 0.2, 1e-5)
    crossings = np.flatnonzero(np.diff(np.signbit(loop.q[:, 0])))
    measured = 0.5 * (len(crossings) - 1) / (loop.t[crossings[-1]] - loop.t[crossings[0]])
    expected = np.sqrt((plate.stiffness[0] + k) / plate.mass[0]) / (2 * np.pi)
    assert measured == pytest.approx(expected, rel=0.01)


def test_registration_checks_the_metadata() -> None:
    @dataclasses.dataclass(frozen=True)
    class Bare(CommonGains):
        k: float = 1.0  # no unit or description

    class NoMetadata(ModalController):
        name = "bare"
        model_identifier = "ControllerBare"
        title = "a law whose gain has no metadata"
        gains_type = Bare

    with pytest.raises(ValueError, match="gain .k. is not declared"):
        register_law(NoMetadata)

    @dataclasses.dataclass(frozen=True)
    class Described(CommonGains):
        k: float = parameter(1.0, "N/m", "a gain")

    class Taken(ModalController):
        name = "dvf"
        model_identifier = "ControllerDVF"
        title = "a second DVF"
        gains_type = Described

    with pytest.raises(ValueError, match="name 'dvf' is taken.*model_identifier"):
        register_law(Taken)
    assert "bare" not in CONTROLLERS and CONTROLLERS["dvf"] is not Taken
