"""The native step kernels against their numpy references (one truth, two implementations)."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import zipfile
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cosim.fmi import FmuInstance
from fmu_controller import CONTROLLERS, make_controller, native_laws, run_closed_loop
from fmu_controller.laws import (
    CommonGains,
    DvfController,
    LinearLaw,
    LinearModalController,
    parameter,
)
from fmu_plate import PlateModel, PlateParams
from fmu_plate import kernel_binding as plate_kernel
from fmu_plate.model import StepTooCostly
from fmu_runtime import kernel

from helpers.fmu_loops import STEP, fmu_closed_loop
from helpers.slaves import patch_slaves

pytestmark = pytest.mark.skipif(not (plate_kernel.KERNEL.available()
                                     and native_laws.KERNEL.available()),
                                reason="native kernels not built")

RTOL = 1e-12


def assert_close(native: np.ndarray, reference: np.ndarray, n: int) -> None:
    """Equal to RTOL relative to the largest amplitude and the largest velocity."""
    for part in (slice(0, n), slice(n, 2 * n)):
        scale = float(np.max(np.abs(reference[part])))
        assert np.max(np.abs(native[part] - reference[part])) <= RTOL * scale, (native,
                                                                                 reference)


def random_plate(rng: np.random.Generator, n: int, inplane: int, nonlinear: bool,
                 patch_model: int = 0) -> PlateModel:
    """A plate with randomized tunable and structural parameters."""
    n_patches = int(rng.integers(1, 4))
    size = float(rng.uniform(0.02, 0.07)) if patch_model else 25e-3
    params = PlateParams(
        n_modes=n, inplane=inplane, nonlinear=nonlinear, patch_model=patch_model,
        patch_a=size, patch_b=size,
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


@pytest.mark.parametrize("inplane", [0, 1])
def test_the_plate_with_laminate_patches_steps_as_the_numpy_reference(inplane: int) -> None:
    rng = np.random.default_rng(77 + inplane)
    for n in (1, 2, 5, 9, 14, 20):
        model = random_plate(rng, n, inplane, nonlinear=True, patch_model=1)
        assert model.native and model.basis is not None
        for _ in range(3):
            x = random_state(rng, model)
            v_act = rng.uniform(-100, 100, model.n_patches)
            t, dt = float(rng.uniform(0, 3e-3)), float(rng.choice([1e-5, 1e-4, 1e-3]))
            assert_close(model.step(x, t, dt, v_act, 0.3),
                         model.step_reference(x, t, dt, v_act, 0.3), n)


@pytest.mark.parametrize("inplane", [0, 1])
def test_the_kernels_pair_slots_hold_exactly_the_stress_matrices(inplane: int) -> None:
    model = PlateModel(PlateParams(n_modes=20, inplane=inplane))
    n, n_terms = 20, model.membrane.n_terms
    arrays = model._native.arrays
    term = arrays["pair_term"].reshape(-1, plate_kernel.PAIR_SLOTS)
    value = arrays["pair_val"].reshape(-1, plate_kernel.PAIR_SLOTS)
    rebuilt = np.zeros((n_terms + 1, n, n))  # the last: the padding's term
    for pair, (i, j) in enumerate(zip(*np.triu_indices(n), strict=True)):
        for s, g in zip(term[pair], value[pair], strict=True):
            assert rebuilt[s, i, j] == 0.0  # one slot per term and pair
            rebuilt[s, i, j] = rebuilt[s, j, i] = g
    assert not np.any(rebuilt[n_terms])
    assert np.array_equal(rebuilt[:n_terms].reshape(n_terms * n, n), model._g_accel)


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
    # finite but far too large: both refuse the step with the same message
    huge = np.array([1e6, 0, 0, 0, 0, 0])
    with pytest.raises(StepTooCostly) as native:
        model.step(huge, 0.0, 1.0)
    with pytest.raises(StepTooCostly) as reference:
        model.step_reference(huge, 0.0, 1.0)
    assert str(native.value) == str(reference.value)
    # a stretch after a pulse edge, as well
    model.retune(model.params.with_(pulse_t0=0.5))
    with pytest.raises(StepTooCostly) as native:
        model.step(np.zeros(6), 0.0, 20.0)
    with pytest.raises(StepTooCostly) as reference:
        model.step_reference(np.zeros(6), 0.0, 20.0)
    assert str(native.value) == str(reference.value)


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


STALE_KERNELS = {
    # (extra C source, what the one warning line must name)
    "without the layout check": ("", "it has no sk_plate_struct_size"),
    "with other structures": ("long sk_plate_struct_size(int which) { return 8 + which; }\n"
                              'const char *sk_plate_header_digest(void) { return ""; }\n',
                              "sk_plate is 8 bytes there"),
    "from another header": ("long sk_plate_struct_size(int which) { return which ? @S@ : @P@; }\n"
                            'const char *sk_plate_header_digest(void) '
                            '{ return "0123456789abcdef"; }\n',
                            "plate_kernel.h digest is 0123456789abcdef"),
}


@pytest.mark.parametrize("kind", list(STALE_KERNELS))
def test_a_kernel_built_from_other_sources_is_refused_not_used(tmp_path: Path, kind: str) -> None:
    """A stale build (older sources, other structures) would read its arguments wrongly and
    crash: the loader refuses it with one warning line and numpy runs."""
    import ctypes
    import shutil

    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        pytest.skip("no C compiler")
    extra, named = STALE_KERNELS[kind]
    extra = (extra.replace("@P@", str(ctypes.sizeof(plate_kernel.PlateStruct)))
             .replace("@S@", str(ctypes.sizeof(plate_kernel.StepperStruct))))
    source = tmp_path / "stale.c"
    source.write_text("int sk_plate_step(void *p, double *y, double t, double dt, "
                      "const double *v, double f) { return 0; }\n" + extra)
    library = tmp_path / "stale.so"
    subprocess.run([compiler, "-shared", "-fPIC", "-o", str(library), str(source)], check=True)
    code = ("import numpy as np\n"
            "from fmu_plate import PlateModel, PlateParams\n"
            "from fmu_plate.kernel_binding import KERNEL\n"
            "m = PlateModel(PlateParams())\n"
            "assert KERNEL.library() is None and not m.native\n"
            "x = np.full(4, 1e-4)\n"
            "assert np.array_equal(m.step(x, 0.0, 1e-4), m.step_reference(x, 0.0, 1e-4))\n")
    run = _run_python(code, SMARTPLATE_KERNEL_LIBRARY=str(library))
    assert run.returncode == 0, run.stderr[-2000:]
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "built from other sources" in lines[0], run.stderr
    assert named in lines[0], lines[0]


@pytest.mark.parametrize("binding", [plate_kernel, native_laws], ids=["plate", "laws"])
def test_the_installed_kernel_carries_the_digest_of_its_header(binding: Any) -> None:
    import ctypes

    model_kernel = binding.KERNEL
    package = model_kernel.header.parent.parent
    built_here = sorted(package.glob(f"_{model_kernel.name}*"))
    if not built_here:
        pytest.skip("no native kernel in this installation")
    lib = ctypes.CDLL(str(built_here[0]))  # the install's own build, not an FMU's binary
    digest = getattr(lib, f"{model_kernel.prefix}_header_digest")
    digest.restype = ctypes.c_char_p
    built = digest().decode()
    assert built == kernel.header_digest(model_kernel.header) and len(built) == 16


# ---- control laws ---------------------------------------------------------------------------
def random_gains(rng: np.random.Generator, gains_type: type) -> dict[str, float | int]:
    """Random valid values of the gains this test knows; any other gain keeps its default."""
    log = lambda lo, hi: float(10 ** rng.uniform(np.log10(lo), np.log10(hi)))  # noqa: E731
    samplers = {
        "v_max": lambda: float(rng.choice([0.0, rng.uniform(0.5, 20.0)])),
        "est_bandwidth": lambda: 2 * np.pi * float(rng.uniform(300, 3000)),
        "est_damping": lambda: float(rng.uniform(0.4, 1.0)),
        "Q_M": lambda: float(rng.uniform(0, 0.05)), "Q_eta": lambda: float(rng.uniform(1, 300)),
        "kappa": lambda: float(rng.uniform(0, 2)), "Phi": lambda: log(1e-4, 0.1),
        "fat_n": lambda: int(rng.integers(1, 21)), "fat_window": lambda: log(1e-3, 3.0),
        "fat_mapping": lambda: int(rng.integers(0, 2)), "drift": lambda: int(rng.integers(0, 3)),
        "w_max": lambda: log(1e-4, 1e3), "m_max": lambda: log(1e-3, 1e2),
        "sigma_leak": lambda: float(rng.uniform(0, 50)),
        "Lambda": lambda: float(rng.uniform(5, 50)), "K_ds": lambda: float(rng.uniform(50, 500)),
        "m_min_ratio": lambda: float(rng.uniform(0.05, 1.0)),
        "K_p": lambda: float(rng.choice([0.0, rng.uniform(1e3, 1e5)])),
        "K_d": lambda: float(rng.choice([0.0, rng.uniform(10, 1e3)])),
        "Theta": lambda: float(rng.uniform(0.5, 2)),
        "c1": lambda: float(rng.uniform(5, 50)), "c2": lambda: float(rng.choice([0.0, 30.0])),
        "G_v": lambda: float(rng.uniform(50, 500)), "g": lambda: float(rng.uniform(0.1, 0.9)),
        "zeta_f": lambda: float(rng.choice([0.0, rng.uniform(0.1, 0.9)])),
        "filter_ratio": lambda: float(rng.choice([0.0, rng.uniform(0.5, 2.0)])),
        "period": lambda: float(rng.choice([0.0, log(2e-3, 0.05)])),
        "n_harmonics": lambda: int(rng.integers(1, 6)), "K_r": lambda: log(1e3, 1e6),
        "zeta_r": lambda: float(rng.choice([0.0, rng.uniform(0.0, 0.2)])),
        "lqr_voltage": lambda: log(10.0, 1e3), "kf_noise": lambda: log(1e-4, 1e-2),
        "dob_bandwidth": lambda: log(10.0, 1e3), "dob_share": lambda: float(rng.uniform(0, 1)),
    }
    names = [f.name for f in dataclasses.fields(gains_type)]
    return {name: samplers[name]() for name in names if name in samplers}


Sampler = Callable[[], float]


def random_controller_pair(rng: np.random.Generator, name: str,
                           settings: dict[str, float | Sampler] | None = None
                           ) -> tuple[Any, Any]:
    """(kernel, numpy reference) controllers of one law with the same random settings;
    ``settings`` override the random gains the law has (a callable is drawn again with every
    draw)."""
    law = CONTROLLERS[name]
    for _attempt in range(500):
        n = int(rng.integers(1, 5))
        p = n + int(rng.integers(0, 2))
        plate = PlateParams(n_modes=n, zeta=float(rng.uniform(0.001, 0.05)),
                            patch_x=tuple(0.03 + 0.07 * k + float(rng.uniform(0, 0.03))
                                          for k in range(p)),
                            patch_y=tuple(float(y) for y in rng.uniform(0.03, 0.32, p)))
        values = random_gains(rng, law.gains_type)
        names = {f.name for f in dataclasses.fields(law.gains_type)}
        for key, value in (settings or {}).items():
            if key in names:  # settings the law does not have are left out
                values[key] = value() if callable(value) else value
        try:
            gains = law.gains_type(**values)
            native, reference = law(plate, gains), law(plate, gains)
        except ValueError:  # a layout that cannot observe the modes, a refused setting
            continue
        reference.kernel = None
        return native, reference
    raise AssertionError(f"no valid random {name} controller for {settings} in 500 draws")


def close_series(native: np.ndarray, reference: np.ndarray, rtol: float = RTOL) -> bool:
    scale = float(np.max(np.abs(reference))) if reference.size else 0.0
    return bool(np.max(np.abs(native - reference), initial=0.0) <= rtol * scale)


Inputs = list[tuple[float, float, np.ndarray]]


def random_inputs(rng: np.random.Generator, n_patches: int, steps: int = 150) -> Inputs:
    """(t, h, v_sens) of a run: a noisy sine of random amplitude, then step-size changes
    (each re-discretizes)."""
    amplitude = float(10 ** rng.uniform(-2, 1.5))
    sizes = (1e-4, 1e-4, 5e-5, 1e-4, 2e-4)
    t = float(rng.uniform(0, 3))
    inputs = []
    for k in range(steps):
        h = sizes[k % len(sizes)] if k > 100 else 1e-4
        v_sens = amplitude * np.sin(2 * np.pi * 180 * t + np.arange(n_patches)) \
            + 0.1 * amplitude * rng.normal(size=n_patches)
        inputs.append((t, h, v_sens))
        t += h
    return inputs


def drive(controller: Any, inputs: Inputs) -> dict[str, np.ndarray]:
    """The step records of a run: v, q_hat, qd_hat, u (one row per step) and saturated."""
    records: dict[str, list[Any]] = {"v": [], "q_hat": [], "qd_hat": [], "u": [],
                                     "saturated": []}
    for t, h, v_sens in inputs:
        controller.step(t, h, v_sens)
        last = controller.last
        for key in records:
            records[key].append(np.copy(getattr(last, key)))
    return {key: np.array(rows) for key, rows in records.items()}


def assert_kernel_matches(native: Any, reference: Any, inputs: Inputs,
                          rtol: float = RTOL) -> dict[str, np.ndarray]:
    """The kernel's run equals the numpy run (records and final state); the kernel's records."""
    assert native.kernel is not None and reference.kernel is None
    ours, theirs = drive(native, inputs), drive(reference, inputs)
    assert np.array_equal(ours["saturated"], theirs["saturated"])
    for key in ("v", "q_hat", "qd_hat", "u"):
        assert close_series(ours[key], theirs[key], rtol), key
    for key, a, b in _flat_states(native.state(), reference.state()):
        assert close_series(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol), key
    return ours


@pytest.mark.parametrize("name", ["vvec", "fbl", "bsc", "dvf", "ppf", "dob", "cppf",
                                  "resonant", "lqg", "fxlms"])
def test_law_steps_match_the_numpy_reference(name: str) -> None:
    rng = np.random.default_rng(sum(map(ord, name)))
    saturated_runs = 0
    # CPPF's voltages are small (its gain is a fraction of the whole plate's static limit)
    settings = {"v_max": lambda: float(rng.choice([0.0, rng.uniform(0.01, 0.5)]))} \
        if name == "cppf" else None
    for _ in range(8):
        native, reference = random_controller_pair(rng, name, settings)
        records = assert_kernel_matches(native, reference, random_inputs(rng, native.n_patches))
        saturated_runs += bool(records["saturated"].any())
    assert saturated_runs > 0  # saturation and anti-windup were exercised


def _without(controller: Any, **defaults: float) -> Any:
    """The same law, plate and gains with the given settings back at their defaults."""
    return type(controller)(controller.plate, dataclasses.replace(controller.gains, **defaults))


LAWS = ("vvec", "fbl", "bsc", "dvf", "ppf", "dob", "fxlms")
# Settings that change the law's gains or basis: random non-default values. Saturation stays
# off (v_max = 0) and the drift protection is the projection at its default bounds, so nothing
# masks the setting and the fast adaptations adapt_time asks for stay finite.
GAIN_SETTINGS = [
    ("vvec", "zeta_add"), ("dvf", "zeta_add"), ("dob", "zeta_add"),
    *((law, setting) for law in ("vvec", "fbl", "bsc") for setting in ("adapt_time", "period")),
    ("resonant", "period"),
]


def gain_setting(rng: np.random.Generator, setting: str) -> dict[str, float | Sampler]:
    log = lambda lo, hi: float(10 ** rng.uniform(np.log10(lo), np.log10(hi)))  # noqa: E731
    fixed: dict[str, float | Sampler] = {"v_max": 0.0, "drift": 1, "w_max": 1e3, "m_max": 1e2}
    if setting == "zeta_add":
        return {**fixed, "zeta_add": lambda: float(rng.uniform(0.02, 0.4)),
                "kappa": lambda: float(rng.uniform(0, 0.5)), "Phi": lambda: log(1e-3, 0.1)}
    if setting == "adapt_time":  # a short basis period, so the time constant spans it
        return {**fixed, "adapt_time": lambda: log(0.3, 300.0),
                "fat_window": lambda: log(1e-3, 0.05)}
    return {**fixed, "period": lambda: log(2e-3, 0.5)}


def stays_finite(controller: Any, inputs: Inputs) -> bool:
    """Whether a fresh numpy copy of the law runs ``inputs`` without an overflow."""
    copy = type(controller)(controller.plate, controller.gains)
    copy.kernel = None
    try:
        with np.errstate(over="raise", invalid="raise"):
            drive(copy, inputs)
    except FloatingPointError:
        return False
    return True


@pytest.mark.parametrize("name, setting", GAIN_SETTINGS)
def test_gain_settings_run_in_the_kernel(name: str, setting: str) -> None:
    """zeta_add, adapt_time, period: the kernel equals numpy and differs from the run without
    the setting (so the kernel cannot have ignored it)."""
    rng = np.random.default_rng(sum(map(ord, name + setting)))
    runs = 0
    for _attempt in range(40):
        native, reference = random_controller_pair(rng, name, gain_setting(rng, setting))
        assert getattr(native.gains, setting) > 0
        inputs = random_inputs(rng, native.n_patches)
        if setting == "adapt_time" and not stays_finite(native, inputs):
            continue  # near its lower bound adapt_time asks for an adaptation that overflows
        records = assert_kernel_matches(native, reference, inputs)
        plain = drive(_without(native, **{setting: 0.0}), inputs)
        scale = float(np.abs(plain["v"]).max())
        assert np.abs(records["v"] - plain["v"]).max() > 1e-6 * scale, (name, setting)
        runs += 1
        if runs == 4:
            break
    assert runs == 4


@pytest.mark.parametrize("name", LAWS)
def test_field_limit_saturates_in_the_kernel(name: str) -> None:
    """E_max below the voltages the law asks for, with a v_max above it: the kernel clips at
    E_max patch_h (the lower limit), as numpy does."""
    rng = np.random.default_rng(sum(map(ord, name)) + 1)
    for _ in range(4):
        free, _unused = random_controller_pair(rng, name, {"v_max": 0.0})
        inputs = random_inputs(rng, free.n_patches)
        peak = float(np.abs(drive(free, inputs)["v"]).max())
        limit = float(rng.uniform(0.2, 0.8)) * peak
        e_max = limit / free.plate.patch_h
        gains = dataclasses.replace(free.gains, E_max=e_max, v_max=2 * limit)
        native, reference = type(free)(free.plate, gains), type(free)(free.plate, gains)
        reference.kernel = None
        assert native.v_limit == pytest.approx(limit, rel=1e-12)
        records = assert_kernel_matches(native, reference, inputs)
        assert records["saturated"].any()
        assert np.abs(records["v"]).max() == pytest.approx(limit, rel=1e-12)
        clipped_at_v_max = drive(_without(native, E_max=0.0), inputs)
        assert np.abs(clipped_at_v_max["v"]).max() > 1.2 * limit


@pytest.mark.parametrize("name", LAWS)
def test_slew_rate_limits_in_the_kernel(name: str) -> None:
    """A slew rate below the law's voltage rate: every step after the first moves at most
    slew_rate h, the first is not limited, the limited steps count as saturated."""
    rng = np.random.default_rng(sum(map(ord, name)) + 2)
    for _ in range(4):
        free, _unused = random_controller_pair(rng, name, {"v_max": 0.0})
        inputs = random_inputs(rng, free.n_patches)
        steps = np.array([h for _t, h, _v in inputs])
        free_v = drive(free, inputs)["v"]
        fastest = float((np.abs(np.diff(free_v, axis=0)).max(axis=1) / steps[1:]).max())
        slew = float(rng.uniform(0.1, 0.5)) * fastest
        gains = dataclasses.replace(free.gains, slew_rate=slew)
        native, reference = type(free)(free.plate, gains), type(free)(free.plate, gains)
        reference.kernel = None
        records = assert_kernel_matches(native, reference, inputs)
        v = records["v"]
        assert np.array_equal(v[0], free_v[0])  # the first step is not limited
        moves = np.abs(np.diff(v, axis=0)).max(axis=1)
        assert np.all(moves <= slew * steps[1:] * (1 + 1e-9))
        assert np.any(moves >= slew * steps[1:] * (1 - 1e-9))  # the limit acted
        assert records["saturated"][1:].any()


def _random_start(controller: Any, rng: np.random.Generator) -> dict[str, Any]:
    """The law's state with random eta weights and M^ weights moved upward on T_0 (M^'s
    diagonal stays above any floor)."""
    state = controller.state()
    law = state["law"]
    law["w_eta"] = (0.1 * rng.normal(size=np.shape(law["w_eta"]))).tolist()
    w_m = np.array(law["w_m"])
    w_m[0] += 0.1 * np.abs(rng.normal(size=w_m.shape[1]))
    law["w_m"] = w_m.tolist()
    return state


@pytest.mark.parametrize("name", ["vvec", "fbl", "bsc"])
def test_sigma_leak_runs_in_the_kernel(name: str) -> None:
    """drift = sigma at random leakage rates from random weights, no limit (a frozen step does
    not leak): the kernel equals numpy (both weight sets), and differs from the run without
    drift protection far beyond the tolerance."""
    rng = np.random.default_rng(sum(map(ord, name)) + 3)
    log = lambda lo, hi: float(10 ** rng.uniform(np.log10(lo), np.log10(hi)))  # noqa: E731
    for _ in range(3):
        native, reference = random_controller_pair(
            rng, name, {"drift": 2, "sigma_leak": lambda: log(0.1, 1e3), "v_max": 0.0})
        state = _random_start(native, rng)
        native.load_state(state)
        reference.load_state(state)
        inputs = random_inputs(rng, native.n_patches)
        assert_kernel_matches(native, reference, inputs)
        plain = _without(native, drift=0)
        plain.load_state(state)
        drive(plain, inputs)
        for weights in ("w_eta", "w_m"):
            ours, theirs = getattr(native, weights), getattr(plain, weights)
            assert np.abs(ours - theirs).max() > 1e3 * RTOL * np.abs(ours).max(), weights


def _limited(free: Any, limit: str, inputs: Inputs, rng: np.random.Generator) -> Any:
    """The gains of ``free`` with ``limit`` (v_max, E_max or slew_rate) set well below what the
    unlimited law asks for over ``inputs``, so it acts on many steps."""
    v = drive(free, inputs)["v"]
    share = float(rng.uniform(0.2, 0.6))  # of the 90th percentile: a start transient's peak
    if limit == "slew_rate":              # would leave the rest of the run unlimited
        steps = np.array([h for _t, h, _v in inputs])
        rates = np.abs(np.diff(v, axis=0)).max(axis=1) / steps[1:]
        return dataclasses.replace(free.gains, slew_rate=share * float(np.quantile(rates, 0.9)))
    volts = share * float(np.quantile(np.abs(v).max(axis=1), 0.9))
    if limit == "E_max":
        return dataclasses.replace(free.gains, E_max=volts / free.plate.patch_h, v_max=2 * volts)
    return dataclasses.replace(free.gains, v_max=volts)


@pytest.mark.parametrize("limit", ["v_max", "E_max", "slew_rate"])
@pytest.mark.parametrize("name", ["vvec", "fbl", "bsc"])
def test_augmented_adaptation_runs_in_the_kernel(name: str, limit: str) -> None:
    """saturation_adaptation = augmented under each limit, from random weights and filter
    states: the kernel equals numpy (records, weights, chi), and its weights differ from the
    same run with freeze far beyond the tolerance (so the kernel cannot have ignored the
    option)."""
    rng = np.random.default_rng(sum(map(ord, name + limit)))
    runs = 0
    for _attempt in range(40):
        free, _unused = random_controller_pair(rng, name, {"v_max": 0.0})
        inputs = random_inputs(rng, free.n_patches)
        if not stays_finite(free, inputs):
            continue
        # A random start: weights and a filter state already driven by an earlier limit.
        state = _random_start(free, rng)
        law = state["law"]
        scale = np.array([[1e-6], [1e-3]]) * rng.uniform(0.1, 10.0)
        law["chi"] = (scale * rng.normal(size=(2, free.n_modes))).tolist()
        law["chi_active"] = True
        free.load_state(state)
        gains = dataclasses.replace(_limited(free, limit, inputs, rng), saturation_adaptation=1)
        native, reference = type(free)(free.plate, gains), type(free)(free.plate, gains)
        reference.kernel = None
        assert native.kernel is not None
        native.load_state(state)
        reference.load_state(state)
        records = assert_kernel_matches(native, reference, inputs)
        assert records["saturated"].sum() > 10
        assert np.any(native.chi != 0.0) and native.chi_active
        frozen = type(free)(free.plate, dataclasses.replace(gains, saturation_adaptation=0))
        frozen.load_state(state)
        drive(frozen, inputs)
        # Far outside the comparison's tolerance: freeze's weights would have failed it.
        change = np.abs(native.w_eta - frozen.w_eta).max()
        assert change > 1e3 * RTOL * np.abs(native.w_eta).max(), (name, limit)
        runs += 1
        if runs == 3:
            break
    assert runs == 3


def test_augmented_adaptation_from_rest_activates_the_filter_in_the_kernel() -> None:
    """From reset (chi = 0, inactive) the first clipped step switches the kernel's filter on,
    as numpy's; a reset switches it off again."""
    native = make_controller("vvec", PlateParams(), Q_eta=1e4, v_max=5.0,
                             saturation_adaptation=1)
    reference = make_controller("vvec", PlateParams(), Q_eta=1e4, v_max=5.0,
                                saturation_adaptation=1)
    reference.kernel = None
    rng = np.random.default_rng(11)
    for k in range(60):
        v_sens = (0.01 if k < 20 else 2.0) * rng.normal(size=2)
        assert close_series(native.step(k * 1e-4, 1e-4, v_sens),
                            reference.step(k * 1e-4, 1e-4, v_sens))
        assert native.chi_active == reference.chi_active
    assert native.chi_active and close_series(native.chi, reference.chi)
    native.reset()
    assert not native.chi_active and not native.chi.any()
    for k in range(20):  # nothing to clip: the kernel's filter must stay off after the reset
        assert not native.step(k * 1e-4, 1e-4, np.zeros(2)).any()
    assert not native.chi_active and not native.chi.any()


def _flat_states(a: Any, b: Any, key: str = "") -> list[tuple[str, Any, Any]]:
    if isinstance(a, dict):
        return [item for k in a for item in _flat_states(a[k], b[k], f"{key}.{k}")]
    return [(key, a, b)]


# The low-passed estimators' numpy step multiplies matrices in BLAS, with its own summation
# order and fused multiply-adds, which the kernel's loops cannot follow; the per-mode estimator's
# elementwise arithmetic they do (RTOL). Measured over these draws: 5e-12 on the records and
# 1.2e-10 on the states at worst (FBL behind the roll-off, whose force state integrates them).
RTOL_LOW_PASSED = 1e-9
LOW_PASSED = {
    "roll-off": lambda rng: {"sensor_lowpass_hz": lambda: float(rng.uniform(150, 1500)),
                             "sensor_lowpass_order": lambda: int(rng.integers(1, 6))},
    "residual-mode observer": lambda rng: {
        "observer_modes": lambda: int(rng.integers(5, 9)),
        "sensor_lowpass_hz": lambda: float(rng.choice([0.0, rng.uniform(300, 2000)]))},
}


@pytest.mark.parametrize("kind", list(LOW_PASSED))
@pytest.mark.parametrize("name", ["dvf", "vvec", "fbl", "ppf", "dob", "fxlms", "resonant"])
def test_the_low_passed_estimators_run_in_the_kernel(name: str, kind: str) -> None:
    """The roll-off estimator and the residual-mode observer (with and without its low-pass)
    step in the kernel, as the law does, and equal their numpy step."""
    from fmu_controller.estimator import ResidualModeObserver, RollOffEstimator

    rng = np.random.default_rng(sum(map(ord, name + kind)))
    expected = RollOffEstimator if kind == "roll-off" else ResidualModeObserver
    runs = 0
    for _attempt in range(20):
        native, reference = random_controller_pair(rng, name, LOW_PASSED[kind](rng))
        assert isinstance(native.estimator, expected)
        inputs = random_inputs(rng, native.n_patches)
        if not stays_finite(native, inputs):
            continue  # random gains the residual-mode observer's loop runs away with
        assert_kernel_matches(native, reference, inputs, RTOL_LOW_PASSED)
        runs += 1
        if runs == 3:
            break
    assert runs == 3


@pytest.mark.parametrize("kind", list(LOW_PASSED))
def test_a_low_passed_estimators_state_restores_bit_identically_in_the_kernel(
        kind: str) -> None:
    settings = {"sensor_lowpass_hz": 200.0, "sensor_lowpass_order": 4,
                "observer_modes": 0 if kind == "roll-off" else 6}
    params = PlateParams()
    native = make_controller("dvf", params, **settings)
    assert native.kernel is not None
    rng = np.random.default_rng(11)
    inputs = rng.normal(size=(200, 2))
    for k in range(100):
        native.step(k * 1e-4, 1e-4, inputs[k])
    saved = native.state()
    first = np.array([native.step(k * 1e-4, 1e-4, inputs[k]).copy() for k in range(100, 200)])
    fresh = make_controller("dvf", params, **settings)
    fresh.load_state(saved)
    again = np.array([fresh.step(k * 1e-4, 1e-4, inputs[k]).copy() for k in range(100, 200)])
    assert np.array_equal(first, again)
    native.reset()
    reference = make_controller("dvf", params, **settings)
    reference.kernel = None
    ours, theirs = (np.array([c.step(k * 1e-4, 1e-4, inputs[k]).copy() for k in range(50)])
                    for c in (native, reference))
    assert close_series(ours, theirs, RTOL_LOW_PASSED)


# FxLMS sends its feedforward only with a period (the paper's first mode's, about 1/162 s)
RESTORE_GAINS: dict[str, dict[str, float]] = {"fxlms": {"period": 1 / 162.0, "n_harmonics": 2}}


@pytest.mark.parametrize("name", ["vvec", "ppf", "dob", "fxlms"])
def test_law_state_restore_and_reset_reach_the_kernel(name: str) -> None:
    params = PlateParams()
    gains = RESTORE_GAINS.get(name, {})
    native = make_controller(name, params, **gains)
    rng = np.random.default_rng(3)
    inputs = rng.normal(size=(200, 2))
    for k in range(100):
        native.step(k * 1e-4, 1e-4, inputs[k])
    saved = native.state()
    first = [native.step(k * 1e-4, 1e-4, inputs[k]).copy() for k in range(100, 200)]
    fresh = make_controller(name, params, **gains)
    fresh.load_state(saved)
    again = [fresh.step(k * 1e-4, 1e-4, inputs[k]).copy() for k in range(100, 200)]
    assert np.array_equal(np.array(first), np.array(again))
    native.load_state(saved)  # the same instance, after the kernel stepped it on
    assert np.array_equal(np.array([native.step(k * 1e-4, 1e-4, inputs[k]).copy()
                                    for k in range(100, 200)]), np.array(first))
    native.reset()
    reference = make_controller(name, params, **gains)
    reference.kernel = None
    for k in range(50):
        assert close_series(native.step(k * 1e-4, 1e-4, inputs[k]),
                            reference.step(k * 1e-4, 1e-4, inputs[k]))


def test_a_law_without_a_kernel_runs_its_numpy_step() -> None:
    class SofterDvf(DvfController):
        def command(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
            return 0.5 * super().command(t, q, qd)

    params = PlateParams()
    softer, dvf = SofterDvf(params), make_controller("dvf", params)
    assert softer.kernel is None and dvf.kernel is not None
    v_sens = np.array([0.3, -0.2])
    dvf.step(0.0, 1e-4, v_sens)
    softer.step(0.0, 1e-4, v_sens)
    v_dvf, v_softer = dvf.step(1e-4, 1e-4, v_sens), softer.step(1e-4, 1e-4, v_sens)
    assert np.any(v_dvf != 0) and np.allclose(v_softer, 0.5 * v_dvf, rtol=1e-12)


@dataclasses.dataclass(frozen=True)
class LowPassGains(CommonGains):
    gain: float = parameter(200.0, "N.s/m", "velocity feedback gain", gt=0.0)
    tau: float = parameter(2e-3, "s", "time constant of the velocity's low-pass", gt=0.0)


class LowPassVelocityFeedback(LinearModalController):
    """u = -gain z, z the velocity estimate through a first-order low-pass: a law with one
    state per mode, given by its linear model alone (exact for a held input)."""

    gains_type = LowPassGains

    def setup(self) -> None:
        self.n_states = self.n_modes

    def linear_law(self, h: float) -> LinearLaw:
        g, n = self.gains, self.n_modes
        kept = np.exp(-h / g.tau)
        eye = np.eye(n)
        return LinearLaw(kept * eye, np.hstack([0 * eye, (1 - kept) * eye]), -g.gain * eye,
                         np.zeros((n, 2 * n)))


def test_a_linear_law_with_states_runs_in_the_kernel() -> None:
    """Any law given by its linear model runs natively: states, step-size changes (each
    re-discretizes), saturation, and a restored state, against its numpy step."""
    rng = np.random.default_rng(17)
    for n in (1, 2, 4):
        plate = PlateParams(n_modes=n, patch_x=tuple(0.05 + 0.08 * k for k in range(n)),
                            patch_y=tuple(0.1 + 0.04 * k for k in range(n)))
        gains = LowPassGains(gain=float(rng.uniform(50, 500)), tau=float(rng.uniform(1e-4, 1e-2)),
                             v_max=float(rng.choice([0.0, 2.0])))
        native, reference = (LowPassVelocityFeedback(plate, gains) for _ in range(2))
        reference.kernel = None
        inputs = random_inputs(rng, n)
        assert_kernel_matches(native, reference, inputs)
        assert np.any(native.state_z != 0)
        saved = native.state()
        first = drive(native, inputs[:20])["v"]
        native.load_state(saved)
        assert np.array_equal(drive(native, inputs[:20])["v"], first)


def test_a_binding_that_names_no_kernel_law_is_refused() -> None:
    class Unknown(LowPassVelocityFeedback):
        def to_kernel(self) -> Any:
            binding = super().to_kernel()
            binding.law = "lqg"
            return binding

    with pytest.raises(ValueError, match="kernel law 'lqg'; the kernel has"):
        Unknown(PlateParams())


def test_an_instance_adaptation_sign_reaches_the_kernel() -> None:
    native, reference = make_controller("vvec", Q_eta=3e4), make_controller("vvec", Q_eta=3e4)
    reference.kernel = None
    for controller in (native, reference):
        controller.adaptation_sign = +1.0
    rng = np.random.default_rng(9)
    for k in range(100):
        v_sens = rng.normal(size=2)
        assert close_series(native.step(k * 1e-4, 1e-4, v_sens),
                            reference.step(k * 1e-4, 1e-4, v_sens))
    assert close_series(native.w_eta, reference.w_eta) and np.any(native.w_eta != 0)


# ---- inside the FMUs ------------------------------------------------------------------------
@pytest.mark.parametrize("fmu_name", ["Plate", "ControllerVVEC"])
def test_fmus_carry_the_kernel_and_a_single_threaded_blas(fmu_dir: Path, tmp_path: Path,
                                                         fmu_name: str) -> None:
    """From its own resources (this installation invisible, as in a C host), an FMU steps with
    the kernel compiled into its binary, and numpy's BLAS runs one thread."""
    import site

    site_packages = [p for p in site.getsitepackages() if Path(p).exists()]
    target = tmp_path / fmu_name
    with zipfile.ZipFile(fmu_dir / f"{fmu_name}.fmu") as archive:
        archive.extractall(target)
        assert not [n for n in archive.namelist()
                    if n.startswith("resources/") and n.endswith((".so", ".pyd"))]
    resources = target / "resources"
    binary = target / "binaries" / "linux64" / f"{fmu_name}.so"
    module = (resources / "slavemodule.txt").read_text().strip()
    script = f"""
import sys
sys.path[:0] = [{str(resources)!r}] + {site_packages!r}
import {module} as m
cls = getattr(m, {fmu_name!r})
inst = cls(instance_name="x", resources={str(resources)!r})
inst.setup_experiment(0.0, None, None)
inst.enter_initialization_mode()
inst.exit_initialization_mode()
assert inst.do_step(0.0, 1e-4), [str(m.msg) for m in inst.log_queue]
bindings = [m for name, m in sys.modules.items()
            if name.endswith(("fmu_plate.kernel_binding", "fmu_controller.native_laws"))]
assert len(bindings) == {1 if fmu_name == "Plate" else 2}, bindings
for binding in bindings:
    assert binding.KERNEL.library()._name == {str(binary)!r}, binding.KERNEL.library()
native = inst.model.native if hasattr(inst, "model") else inst.controller.kernel is not None
assert native
from threadpoolctl import threadpool_info
blas = [p for p in threadpool_info() if p["user_api"] == "blas"]
assert blas and all(p["num_threads"] == 1 for p in blas), blas
print("ok")
"""
    result = subprocess.run([sys.executable, "-S", "-c", script], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr[-2000:]


@pytest.mark.parametrize("identifier, law, parameters", [
    ("ControllerDOB", "dob", {}),
    ("ControllerDOB", "dob", {"slew_rate": 2e5, "E_max": 2e6, "dob_share": 0.7}),
    ("ControllerVVEC", "vvec", {"zeta_add": 0.2, "adapt_time": 0.5, "fat_window": 0.02,
                                "slew_rate": 2e5}),
    ("ControllerVVEC", "vvec", {"saturation_adaptation": 1, "Q_eta": 1e4, "v_max": 150.0}),
    ("ControllerFBL", "fbl", {"saturation_adaptation": 1, "Q_eta": 1e4, "E_max": 2e5}),
    ("ControllerBSC", "bsc", {"saturation_adaptation": 1, "Q_eta": 1e4, "slew_rate": 2e5}),
    ("ControllerFXLMS", "fxlms", {"period": 0.006, "n_harmonics": 3, "adapt_time": 0.05,
                                  "slew_rate": 2e5}),
])
def test_fmu_state_restore_on_the_native_path_is_bit_identical(
        fmu_dir: Path, plate_fmu: Path, monkeypatch: pytest.MonkeyPatch, identifier: str,
        law: str, parameters: dict[str, float]) -> None:
    """DOB's filter state, the augmented error's filter state and the slew limit's previous
    voltages are saved and restored by the FMU state (same instance and a fresh one) and
    continue bit-identically on the native path; the FMU applies the settings as the numpy law
    does."""
    python_steps: Counter[str] = Counter()

    def wrap(do_step: Callable[..., Any]) -> Callable[..., Any]:
        def counted(self: Any, t: float, h: float) -> bool:
            python_steps[f"{type(self).__name__} {t:.4f}"] += 1
            return do_step(self, t, h)
        return counted

    saved_at = 12  # while the slew rate limits the voltages
    ctrl_fmu = fmu_dir / f"{identifier}.fmu"
    with FmuInstance(plate_fmu, "plate") as plate, FmuInstance(ctrl_fmu, "ctrl") as ctrl, \
            FmuInstance(ctrl_fmu, "fresh") as fresh:
        patch_slaves(monkeypatch, "do_step", wrap)
        plate.initialize()
        ctrl.initialize(parameters=parameters)
        fresh.initialize(parameters=parameters)
        start = fmu_closed_loop(plate, ctrl, saved_at)
        plate_state, ctrl_state = plate.get_state(), ctrl.get_state()
        blob = ctrl.serialize_state(ctrl_state)
        reference = fmu_closed_loop(plate, ctrl, 100, t0=saved_at * STEP)
        plate.set_state(plate_state)
        ctrl.set_state(ctrl.deserialize_state(blob))
        again = fmu_closed_loop(plate, ctrl, 100, t0=saved_at * STEP)
        plate.set_state(plate_state)
        fresh.set_state(fresh.deserialize_state(blob))
        elsewhere = fmu_closed_loop(plate, fresh, 100, t0=saved_at * STEP)
    assert np.array_equal(reference, again) and np.array_equal(reference, elsewhere)
    # A restore rebuilds the model, which discretizes in its first step: that step and the
    # very first run in Python (from the restored state), every other step natively.
    assert python_steps == Counter({f"{identifier} 0.0000": 1,
                                    f"{identifier} {saved_at * STEP:.4f}": 2}), python_steps
    params = PlateParams()
    numpy_law = make_controller(law, params, **parameters)
    numpy_law.kernel = None
    pure = run_closed_loop(PlateModel(params), numpy_law, (saved_at + 100) * STEP, STEP)
    expected = np.column_stack([pure.q[1:], pure.qd[1:], pure.v_act[:-1]])
    got = np.vstack([start, reference])
    for kind in ([0, 1], [2, 3], [4, 5]):  # q, q', v, each to its largest value (by symmetry
        # the paper's load hardly excites mode 2: rounding noise)
        scale = np.abs(expected[:, kind]).max()
        assert np.all(np.abs(got[:, kind] - expected[:, kind]) <= RTOL * scale), (law, kind)
    if "slew_rate" in parameters:
        moves = np.abs(np.diff(got[:, 4:], axis=0)).max(axis=1)
        reach = parameters["slew_rate"] * STEP
        assert np.all(moves <= reach * (1 + 1e-9)) and moves[saved_at] >= reach * (1 - 1e-9)
    if "E_max" in parameters:
        assert np.abs(got[:, 4:]).max() == pytest.approx(parameters["E_max"] * params.patch_h)
    if parameters.get("saturation_adaptation"):
        assert pure.saturated[:saved_at].any()  # the filter was running when the state was saved
        frozen_law = make_controller(law, params, **{**parameters, "saturation_adaptation": 0})
        frozen_law.kernel = None
        frozen = run_closed_loop(PlateModel(params), frozen_law, (saved_at + 100) * STEP, STEP)
        assert np.abs(frozen.v_act[:-1] - pure.v_act[:-1]).max() > 1e-6 * np.abs(
            pure.v_act).max()  # the option took effect


KERNEL_STRUCTURES = [(plate_kernel.HEADER, "sk_plate"), (plate_kernel.HEADER, "sk_plate_stepper"),
                     *((native_laws.HEADER, name) for name in native_laws.KERNEL.structs),
                     (Path(kernel.__file__).parent / "native" / "native_step.h", "ns_plan")]


@pytest.mark.parametrize("header, struct", KERNEL_STRUCTURES,
                         ids=[name for _, name in KERNEL_STRUCTURES])
def test_the_structures_read_from_the_headers_have_the_c_compilers_layout(
        tmp_path: Path, header: Path, struct: str) -> None:
    """Every field at the offset and of the size the C compiler gives it: a structure whose
    total size still matched (two pointers swapped, an int for a double's place) would pass the
    loader's size check and read the wrong memory."""
    import ctypes
    import shutil

    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        pytest.skip("no C compiler")
    binding = kernel.structure(header, struct)
    fields = [name for name, _ in binding._fields_]
    lines = [f'    printf("%zu %zu\\n", offsetof({struct}, {name}), '
             f"sizeof(((({struct} *)0)->{name})));" for name in fields]
    source = tmp_path / "layout.c"
    source.write_text(f'#include <stddef.h>\n#include <stdio.h>\n#include "{header.name}"\n'
                      "int main(void) {\n" + "\n".join(lines)
                      + f'\n    printf("%zu\\n", sizeof({struct}));\n    return 0;\n}}\n')
    program = tmp_path / "layout"
    subprocess.run([compiler, f"-I{header.parent}", str(source), "-o", str(program)],
                   check=True)
    printed = subprocess.run([str(program)], capture_output=True, text=True,
                             check=True).stdout.split("\n")
    expected = [f"{getattr(binding, name).offset} {getattr(binding, name).size}"
                for name in fields]
    assert printed[:len(fields)] == expected
    assert int(printed[len(fields)]) == ctypes.sizeof(binding)


@pytest.mark.parametrize("declaration, named", [
    ("float gain;", "gain: type float"),
    ("double **rows;", "rows: pointers to pointers"),
    ("struct { int a; } inner;", "no 'typedef struct"),
    ("double gains[3];", "cannot read the declarator 'gains\\[3\\]'"),
])
def test_a_header_declaration_the_binding_cannot_read_is_refused_by_name(
        declaration: str, named: str) -> None:
    with pytest.raises(ValueError, match=named):
        kernel.header_fields(f"typedef struct {{\n    int n;\n    {declaration}\n}} s;\n", "s")


def test_the_header_reader_takes_every_declarator_of_a_line() -> None:
    import ctypes

    fields = kernel.header_fields("typedef struct {\n  const double *a, *b; /* two */\n"
                                  "  int n, m;\n  long k;\n  other_t *link;\n} s;\n", "s")
    double_p, int_ = ctypes.POINTER(ctypes.c_double), ctypes.c_int
    assert fields == [("a", double_p), ("b", double_p), ("n", int_), ("m", int_),
                      ("k", ctypes.c_long), ("link", ctypes.c_void_p)]


def test_every_kernel_law_is_bound_to_the_structure_its_c_functions_read() -> None:
    """A law's fields go to the structure LAW_STRUCTS names; the kernel's functions cast
    law_state to their own, which the library reports per law (by its place in the
    structures' size check)."""
    import ctypes

    structure = native_laws.KERNEL.library().sk_law_structure
    structure.argtypes, structure.restype = [ctypes.c_int], ctypes.c_int
    assert set(native_laws.LAW_STRUCTS) == set(native_laws.LAW_IDS)
    order = list(native_laws.KERNEL.structs)  # sk_controller_struct_size's numbering
    for law, law_id in native_laws.LAW_IDS.items():
        assert structure(law_id) == order.index(native_laws.LAW_STRUCTS[law]), law
    assert structure(0) == 0 and structure(max(native_laws.LAW_IDS.values()) + 1) == 0


def test_a_binding_that_names_a_field_no_structure_has_is_refused_by_name() -> None:
    from fmu_controller.native_laws import KernelBinding, NativeLaw

    controller = make_controller("dvf", PlateParams())
    with pytest.raises(ValueError, match="sk_controller and sk_velocity have no field 'w_eta'"):
        NativeLaw(controller, KernelBinding("dvf", scalars={"w_eta": 1.0}),
                  native_laws.KERNEL.library())


def test_a_discretization_that_fails_leaves_the_kernel_to_be_prepared_again() -> None:
    """A design that fails at a new step size (raised while the kernel is being prepared for
    it) must not leave half of that step size's matrices behind: the step after it, at the
    old size, is the one an uninterrupted controller takes."""
    from fmu_runtime.errors import ParameterError

    plate = PlateParams()
    failing, reference = make_controller("dvf", plate), make_controller("dvf", plate)
    sensed = np.random.default_rng(2).normal(0.0, 0.3, (4, 2))
    h = 1e-4
    for k in range(2):
        assert np.array_equal(failing.step(k * h, h, sensed[k]),
                              reference.step(k * h, h, sensed[k]))

    def refused(step: float) -> dict:
        raise ParameterError("G_v", f"no design at {step:g} s")

    failing.kernel.binding.for_step = refused
    with pytest.raises(ParameterError, match="no design at 0.0002 s"):
        failing.step(2 * h, 2 * h, sensed[2])
    failing.kernel.binding.for_step = None
    for k in range(2, 4):
        assert np.array_equal(failing.step(k * h, h, sensed[k]),
                              reference.step(k * h, h, sensed[k]))


def test_a_structure_naming_no_law_is_refused_not_stepped() -> None:
    """A structure whose law id the kernel has no law for (a binding gone wrong) is refused
    with an error, in a subprocess: read as a law it would crash the process."""
    code = ("import numpy as np\n"
            "from fmu_controller import make_controller\n"
            "from fmu_plate import PlateParams\n"
            "c = make_controller('dvf', PlateParams())\n"
            "c.kernel.bound.struct.law = 99\n"
            "try:\n"
            "    c.step(0.0, 1e-4, np.zeros(2))\n"
            "except RuntimeError as exc:\n"
            "    print(exc)\n")
    run = _run_python(code)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip() == "the native kernel has no law 99"
