"""Every validation rule rejects impossible input with a message naming the parameter."""

from __future__ import annotations

import pytest

from fmu_plate import PlateParams
from fmu_plate.params import ParameterError


def test_defaults_are_the_papers_plate() -> None:
    p = PlateParams()
    assert (p.a, p.b, p.h, p.E, p.rho, p.nu) == (0.40, 0.35, 3e-3, 210e9, 7800.0, 0.3)
    assert p.patch_x == pytest.approx((0.1, 0.3)) and p.patch_y == pytest.approx((0.175, 0.175))
    assert (p.load_x, p.load_y) == pytest.approx((0.2, 0.175))
    assert (p.pulse_F, p.pulse_T) == (10.0, 1.0)
    assert p.inplane == 1 and p.nonlinear


def test_positions_follow_the_plate_size() -> None:
    p = PlateParams(a=0.8, b=0.6)
    assert p.patch_x == pytest.approx((0.2, 0.6))
    assert (p.load_x, p.load_y, p.probe_x, p.probe_y) == pytest.approx((0.4, 0.3, 0.4, 0.3))


@pytest.mark.parametrize(
    ("changes", "name", "allowed"),
    [
        ({"a": 0.0}, "a", "in [0.0001, 100] m"),
        ({"b": -0.35}, "b", "in [0.0001, 100] m"),
        ({"h": -1e-3}, "h", "in [1e-06, 10] m"),
        ({"h": 0.05}, "h", "thin-plate"),
        ({"E": 0.0}, "E", "in [1e+06, 1e+13] Pa"),
        ({"rho": -1.0}, "rho", "in [1, 100000] kg/m3"),
        ({"nu": 0.5}, "nu", "(0, 0.5)"),
        ({"nu": -0.1}, "nu", "(0, 0.5)"),
        ({"nu_p": 0.7}, "nu_p", "(0, 0.5)"),
        ({"E_p": 0.0}, "E_p", "in [1e+06, 1e+13] Pa"),
        ({"eps33": 0.0}, "eps33", "F/m (got 0.0)"),
        ({"patch_h": 0.0}, "patch_h", "in [1e-06, 10] m"),
        ({"patch_a": -0.01}, "patch_a", "in [0.0001, 100] m"),
        ({"zeta": -0.01}, "zeta", "[0, 1)"),
        ({"zeta": (0.01, 0.01, 0.01)}, "zeta", "one per mode"),
        ({"q0": (0.0,) * 3}, "q0", "one per mode"),
        ({"n_modes": 0}, "n_modes", ">= 1"),
        ({"modes": ()}, "modes", "at least one"),
        ({"modes": ((0, 1),)}, "modes", "m >= 1"),
        ({"modes": ((1, 1), (1, 1))}, "modes", "without repeated"),
        ({"inplane": 2}, "inplane", "0 (movable"),
        ({"load_x": 0.5}, "load_x", "within the plate"),
        ({"load_y": -0.01}, "load_y", "must be >= 0 m"),
        ({"probe_x": 0.41}, "probe_x", "within the plate"),
        ({"patch_x": (0.005, 0.3)}, "patch_x[1]", "lies on the plate"),
        ({"patch_y": (0.175, 0.34)}, "patch_y[2]", "lies on the plate"),
        ({"patch_x": (0.1, 0.11)}, "patch_x[2]", "must not overlap"),
        ({"patch_y": (0.175,)}, "patch_y", "as many values as patch_x"),
        ({"patch_x": ()}, "patch_x", "at least one"),
        ({"pulse_T": -1.0}, "pulse_T", "[0, 1e+09] s"),
        ({"pulse_t0": -1.0}, "pulse_t0", "[0, 1e+09] s"),
        ({"max_phase_step": 2.0}, "max_phase_step", "[0.001, 1] rad"),
        # Physical bounds: each names the parameter the user set and its range.
        ({"max_phase_step": 1e-300}, "max_phase_step", "[0.001, 1] rad"),
        ({"a": 1e300}, "a", "[0.0001, 100] m"),
        ({"h": 1e-9}, "h", "[1e-06, 10] m"),
        ({"E": 1e300}, "E", "[1e+06, 1e+13] Pa"),
        ({"E_p": 1e3}, "E_p", "[1e+06, 1e+13] Pa"),
        ({"rho": 1e-300}, "rho", "[1, 100000] kg/m3"),
        ({"patch_h": 1e300}, "patch_h", "[1e-06, 10] m"),
        ({"patch_a": 1e300}, "patch_a", "[0.0001, 100] m"),
        ({"patch_a": 0.5}, "patch_a", "<= a = 0.4 m"),
        ({"d31": 1e300}, "d31", "[-1e-08, 1e-08] m/V"),
        ({"eps33": 1.0}, "eps33", "F/m"),
        ({"pulse_F": 1e12}, "pulse_F", "[-1e+09, 1e+09] N"),
        ({"pulse_T": 1e12}, "pulse_T", "[0, 1e+09] s"),
        ({"q0": 1e300}, "q0", "|q0| <= 0.03 m"),
        ({"q0": (1.0, 0.0)}, "q0", "10 plate thicknesses"),
        ({"qd0": 1e6}, "qd0", "[-1000, 1000] m/s"),
        ({"E": float("nan")}, "E", "finite"),
        ({"pulse_F": float("inf")}, "pulse_F", "finite"),
    ],
)
def test_rejects_impossible_values(changes: dict, name: str, allowed: str) -> None:
    with pytest.raises(ParameterError) as err:
        PlateParams(**changes)
    message = str(err.value)
    assert f"'{name}'" in message
    assert allowed in message
    assert name in err.value.names  # what an FMU refuses the value by, not the message


def test_the_errors_of_the_laws_name_every_parameter_their_rule_involves() -> None:
    """A rule between gains names all of them, so an FMU refuses whichever one was set."""
    from fmu_controller import make_controller

    with pytest.raises(ParameterError) as err:
        make_controller("vvec", PlateParams(), zeta_add=0.001)
    assert err.value.names == ("zeta_add", "kappa")
    assert err.value.concerns("kappa") and not err.value.concerns("K_d")
    assert str(err.value).startswith("parameter 'zeta_add' = 0.001 is below")
    with pytest.raises(ParameterError) as err:
        PlateParams(zeta=(0.01, -1.0))
    assert err.value.concerns("zeta[2]")  # an element of a per-mode parameter


def test_a_parameter_error_survives_pickling() -> None:
    """As it does when it comes back from a dask worker or another process."""
    import pickle

    with pytest.raises(ParameterError) as err:
        make_controller_with_a_bad_gain()
    copy = pickle.loads(pickle.dumps(err.value))
    assert type(copy) is type(err.value) and str(copy) == str(err.value)
    assert copy.names == err.value.names == ("zeta_add", "kappa")


def make_controller_with_a_bad_gain() -> None:
    from fmu_controller import make_controller

    make_controller("vvec", PlateParams(), zeta_add=0.001)


def test_touching_patches_are_allowed() -> None:
    p = PlateParams(patch_x=(0.1, 0.125))
    assert p.n_patches == 2


def test_with_revalidates() -> None:
    with pytest.raises(ValueError, match="'nu'"):
        PlateParams().with_(nu=0.6)
