"""The native step kernels against their numpy references (one truth, two implementations)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from fmu_plate import PlateModel, PlateParams
from fmu_runtime import kernel

pytestmark = pytest.mark.skipif(not kernel.available(), reason="native kernel not built")

RTOL = 1e-12


def assert_close(native: np.ndarray, reference: np.ndarray, n: int) -> None:
    """Equal to RTOL relative to the largest amplitude and the largest velocity."""
    for part in (slice(0, n), slice(n, 2 * n)):
        scale = float(np.max(np.abs(reference[part])))
        assert np.max(np.abs(native[part] - reference[part])) <= RTOL * scale, (native,
                                                                                 reference)


def random_plate(rng: np.random.Generator, n: int, inplane: int, nonlinear: bool) -> PlateModel:
    """A plate with randomized tunable and structural parameters."""
    n_patches = int(rng.integers(1, 4))
    params = PlateParams(
        n_modes=n, inplane=inplane, nonlinear=nonlinear,
        a=float(rng.uniform(0.3, 0.5)), b=float(rng.uniform(0.25, 0.4)),
        h=float(rng.uniform(2e-3, 4e-3)),
        zeta=tuple(float(z) for z in rng.uniform(0.001, 0.05, n)),
        # patches 80 mm apart in x, so they never overlap
        patch_x=tuple(0.06 + 0.08 * k + float(rng.uniform(0, 0.02)) for k in range(n_patches)),
        patch_y=tuple(float(y) for y in rng.uniform(0.05, 0.2, n_patches)),
        load_x=float(rng.uniform(0.05, 0.25)), load_y=float(rng.uniform(0.05, 0.2)),
        pulse_F=float(rng.uniform(-20, 20)), pulse_t0=float(rng.uniform(0, 1e-3)),
        pulse_T=float(rng.uniform(0, 2e-3)), max_phase_step=float(rng.uniform(0.05, 0.5)))
    return PlateModel(params)


def random_state(rng: np.random.Generator, model: PlateModel) -> np.ndarray:
    n = model.n_modes
    amplitude = model.params.h * rng.uniform(0.01, 1.0)
    q = rng.normal(size=n) * amplitude
    return np.concatenate([q, rng.normal(size=n) * amplitude * model.omega])


@pytest.mark.parametrize("nonlinear", [True, False])
@pytest.mark.parametrize("inplane", [0, 1])
def test_plate_step_matches_the_numpy_reference(inplane: int, nonlinear: bool) -> None:
    rng = np.random.default_rng(1000 * inplane + nonlinear)
    for n in range(1, 21):
        model = random_plate(rng, n, inplane, nonlinear)
        assert model.native
        for _ in range(3):
            x = random_state(rng, model)
            v_act = rng.uniform(-100, 100, model.n_patches)
            f_ext = float(rng.uniform(-5, 5))
            # Random windows: before, across one or both pulse edges, inside, after.
            t = float(rng.uniform(0, 3e-3))
            dt = float(rng.choice([1e-5, 1e-4, 1e-3]))
            native = model.step(x, t, dt, v_act, f_ext)
            reference = model.step_reference(x, t, dt, v_act, f_ext)
            assert_close(native, reference, n)
            assert not np.array_equal(native, x)


def test_pulse_switching_inside_a_step_matches() -> None:
    model = PlateModel(PlateParams(n_modes=6, pulse_F=15.0, pulse_t0=2e-4, pulse_T=3e-4))
    x = np.zeros(12)
    for t, dt in [(1e-4, 2e-4), (3e-4, 4e-4), (0.0, 1e-3), (2e-4, 3e-4)]:
        native = model.step(x, t, dt, None, 0.5)
        reference = model.step_reference(x, t, dt, None, 0.5)
        assert_close(native, reference, 6)
        assert np.any(native != 0.0)
    # A window wholly outside the pulse sees no load: nothing moves from rest.
    assert np.array_equal(model.step(x, 6e-4, 1e-4), np.zeros(12))


def test_retuned_parameters_reach_the_kernel() -> None:
    params = PlateParams(n_modes=4)
    model = PlateModel(params)
    x = np.concatenate([np.full(4, 1e-4), np.zeros(4)])
    before = model.step(x, 0.0, 1e-3)
    model.retune(params.with_(zeta=0.2, pulse_F=-3.0, load_x=0.1))
    after = model.step(x, 0.0, 1e-3)
    assert not np.allclose(before, after)
    assert_close(after, model.step_reference(x, 0.0, 1e-3), 4)


def test_identical_inputs_give_bit_identical_steps() -> None:
    model = PlateModel(PlateParams(n_modes=12))
    rng = np.random.default_rng(5)
    x = random_state(rng, model)
    v = rng.normal(size=model.n_patches)
    first = model.step(x, 0.0, 1e-4, v, 1.0)
    other = PlateModel(PlateParams(n_modes=12))
    for _ in range(3):
        assert np.array_equal(model.step(x, 0.0, 1e-4, v, 1.0), first)
        assert np.array_equal(other.step(x, 0.0, 1e-4, v, 1.0), first)


def test_kernel_errors_are_the_references_errors() -> None:
    model = PlateModel(PlateParams(n_modes=3))
    with pytest.raises(ValueError, match="step size must be > 0"):
        model.step(np.zeros(6), 0.0, 0.0)
    bad = np.array([np.nan, 0, 0, 0, 0, 0])
    with pytest.raises(FloatingPointError, match="not finite"):
        model.step(bad, 0.0, 1e-4)
    with pytest.raises(FloatingPointError, match="not finite"):
        model.step_reference(bad, 0.0, 1e-4)
    # finite but far too large: the reference would loop for ever, the kernel refuses
    with pytest.raises(FloatingPointError):
        model.step(np.array([1e6, 0, 0, 0, 0, 0]), 0.0, 1.0)


def test_native_flag_selects_the_reference() -> None:
    assert not PlateModel(PlateParams(), native=False).native


def _run_python(code: str, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, **env}, timeout=120)


def test_without_the_kernel_numpy_runs_after_one_warning_line() -> None:
    code = ("import numpy as np\n"
            "from fmu_plate import PlateModel, PlateParams\n"
            "m = PlateModel(PlateParams(n_modes=3)); m2 = PlateModel(PlateParams(n_modes=2))\n"
            "x = np.full(6, 1e-4)\n"
            "assert not m.native and not m2.native\n"
            "assert np.array_equal(m.step(x, 0.0, 1e-4), m.step_reference(x, 0.0, 1e-4))\n")
    missing = _run_python(code, SMARTPLATE_KERNEL_LIBRARY="/nonexistent/kernel.so")
    assert missing.returncode == 0, missing.stderr
    lines = missing.stderr.strip().splitlines()
    assert len(lines) == 1 and "numpy reference" in lines[0], missing.stderr
    selected = _run_python(code, SMARTPLATE_KERNEL="numpy")
    assert selected.returncode == 0 and selected.stderr == "", selected.stderr
