"""The fixed-gain disturbance-observer baseline: it holds a quasi-static load, DVF does not."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.metrics import attenuation_db, rms
from cosim.scenarios import SCENARIOS
from fmu_controller import make_controller, run_closed_loop
from fmu_plate import PlateModel

STEP = 1e-4


@pytest.mark.slow  # three 1.5 s closed loops
def test_dob_removes_the_quasi_static_deflection_that_dvf_leaves() -> None:
    params = SCENARIOS["paper"].plate_params()  # 10 N for 1 s, then released
    open_loop = run_closed_loop(PlateModel(params), None, 1.5, STEP)
    loaded = (open_loop.t > 0.3) & (open_loop.t < 1.0)
    released = open_loop.t > 1.0

    def attenuation(law: str, mask: np.ndarray, **gains: float) -> float:
        result = run_closed_loop(PlateModel(params), make_controller(law, params, **gains), 1.5,
                                 STEP)
        return attenuation_db(rms(result.q[mask]), rms(open_loop.q[mask]))

    assert attenuation("dob", loaded) < -40.0
    assert attenuation("dvf", loaded) > -1.0
    # dob_share = 0 is DVF: the cancellation is what holds the load.
    assert attenuation("dob", loaded, dob_share=0.0) > -1.0
    assert attenuation("dob", released) < -6.0  # it still damps the ring-down


def test_dob_gains_are_checked() -> None:
    for gains, name in [({"dob_share": 1.5}, "dob_share"),
                        ({"dob_bandwidth": 0.0}, "dob_bandwidth"), ({"G_v": -1.0}, "G_v")]:
        with pytest.raises(ValueError, match=f"'{name}'"):
            make_controller("dob", SCENARIOS["paper"].plate_params(), **gains)


@pytest.mark.parametrize("native", [False, True])
def test_dob_without_cancellation_is_dvf_with_the_same_gain(native: bool) -> None:
    """DOB's feedback is DVF's: with dob_share = 0 both give the same voltages, bit for bit
    (numpy, and each law's kernel); with a share they differ."""
    params = SCENARIOS["paper"].plate_params()
    rng = np.random.default_rng(5)
    inputs = rng.normal(scale=0.5, size=(300, params.n_patches))
    runs = {}
    for key, law, gains in [("dvf", "dvf", {}), ("dob", "dob", {"dob_share": 0.0}),
                            ("shared", "dob", {"dob_share": 0.5})]:
        controller = make_controller(law, params, G_v=150.0, **gains)
        if native and controller.kernel is None:
            pytest.skip("native kernel not built")
        if not native:
            controller.kernel = None
        runs[key] = np.array([controller.step(k * STEP, STEP, v).copy()
                              for k, v in enumerate(inputs)])
    assert np.abs(runs["dvf"]).max() > 0
    assert np.array_equal(runs["dob"], runs["dvf"])
    assert not np.allclose(runs["shared"], runs["dvf"])
