"""The FAT laws' adaptation under actuator limits: freeze (anti-windup) against the augmented
error (``saturation_adaptation``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.fmi import FmuInstance
from cosim.metrics import attenuation_db, rms, window_mask
from cosim.scenarios import SCENARIOS
from fmu_controller import make_controller, run_closed_loop
from fmu_controller.laws import SATURATION_AUGMENTED, SATURATION_FREEZE
from fmu_plate import PlateModel, PlateParams

STEP = 1e-4
# The repetitive FAT-VVEC of benchmarks/fat_periodic.py on the `periodic` load.
REPETITIVE = {"Lambda": 200.0, "Q_eta": 3e4, "fat_n": 30}


def periodic_run(stop_time: float, **gains: float) -> tuple[float, object]:
    """(attenuation dB over the scenario's window, controller) of FAT-VVEC on `periodic`."""
    scenario = SCENARIOS["periodic"]
    params, force = scenario.plate_params(), scenario.f_ext()
    controller = make_controller("vvec", params, period=scenario.period, **REPETITIVE, **gains)
    result = run_closed_loop(PlateModel(params), controller, stop_time, STEP, force)
    open_loop = run_closed_loop(PlateModel(params), None, stop_time, STEP, force)
    mask = window_mask(open_loop.t, scenario.window_start)
    return attenuation_db(rms(result.q[mask]), rms(open_loop.q[mask])), controller


def test_the_option_is_validated_and_an_enumeration_of_the_fmus() -> None:
    with pytest.raises(ValueError, match="'saturation_adaptation'"):
        make_controller("vvec", PlateParams(), saturation_adaptation=2)
    from fmu_controller.controller_fmu import controller_variables
    from fmu_controller.registry import law_named

    for law in ("vvec", "fbl", "bsc"):
        specs = {s.name: s for s in controller_variables(law_named(law), [(1, 1), (2, 1)], 2,
                                                         PlateParams())}
        spec = specs["saturation_adaptation"]
        assert spec.start == SATURATION_FREEZE
        assert [name for name, _ in spec.items] == ["freeze", "augmented"]
    with pytest.raises(ValueError, match="no gain"):
        make_controller("dvf", PlateParams(), saturation_adaptation=1)


def test_augmented_equals_freeze_exactly_when_no_limit_acts() -> None:
    scenario = SCENARIOS["periodic"]
    params, force = scenario.plate_params(), scenario.f_ext()
    runs = []
    for mode in (SATURATION_FREEZE, SATURATION_AUGMENTED):
        controller = make_controller("vvec", params, period=scenario.period, v_max=1e4,
                                     saturation_adaptation=mode, **REPETITIVE)
        controller.kernel = None  # both on the numpy reference: bit-identity is the law's
        runs.append((run_closed_loop(PlateModel(params), controller, 0.2, STEP, force),
                     controller))
    (frozen, a), (augmented, b) = runs
    assert not frozen.saturated.any() and np.abs(frozen.v_act).max() > 100.0
    assert np.array_equal(frozen.q, augmented.q) and np.array_equal(frozen.v_act,
                                                                     augmented.v_act)
    assert np.array_equal(a.w_eta, b.w_eta) and not b.chi.any()


@pytest.mark.parametrize("law", ["vvec", "fbl", "bsc"])
def test_augmented_keeps_learning_on_clipped_steps(law: str) -> None:
    """Q_eta = 1e5, v_max = 150 V (the paper's plate and pulse): freeze keeps the weights on
    every clipped step; augmented moves them there, and its filter state is driven."""
    params = PlateParams()
    plate = PlateModel(params)
    controller = make_controller(law, params, Q_eta=1e5, v_max=150.0,
                                 saturation_adaptation=SATURATION_AUGMENTED)
    x = plate.initial_state()
    moved_while_clipped = []
    for k in range(3000):
        before = controller.w_eta.copy()
        v = controller.step(k * STEP, STEP, plate.sensor_voltages(x))
        if controller.last.saturated:
            moved_while_clipped.append(np.abs(controller.w_eta - before).max())
        x = plate.step(x, k * STEP, STEP, v)
    assert len(moved_while_clipped) > 100
    assert np.median(moved_while_clipped) > 0.0
    assert np.abs(controller.chi).max() > 0.0


def test_the_augmented_driver_is_the_driver_of_the_unclipped_loop() -> None:
    """A second method for the shortfall filter: on the linear plate without adaptation
    (Q_eta = Q_M = 0) and without the robust term, superposition holds, so s - D chi of the
    clipped loop must equal s of the same loop without the limit."""
    params = SCENARIOS["sine"].plate_params().with_(nonlinear=False)
    force = SCENARIOS["sine"].f_ext()
    gains = {"Q_eta": 0.0, "Q_M": 0.0, "kappa": 0.0}

    def drivers(**limit: float) -> tuple[np.ndarray, np.ndarray, int]:
        plate = PlateModel(params)
        controller = make_controller("vvec", params, saturation_adaptation=1, **gains, **limit)
        d = controller.linear_parts()[0]
        x = plate.initial_state()
        s, augmented, clipped = [], [], 0
        for k in range(3000):
            chi = controller.chi.copy()  # the filter state the step's update sees
            v = controller.step(k * STEP, STEP, plate.sensor_voltages(x))
            clipped += controller.last.saturated
            s.append(controller.driver.copy())
            augmented.append(controller.driver - d @ chi.ravel())
            x = plate.step(x, k * STEP, STEP, v, force(k * STEP))
        return np.array(s), np.array(augmented), clipped

    free, _, none_clipped = drivers()
    clipped, augmented, n_clipped = drivers(v_max=40.0)
    assert none_clipped == 0 and n_clipped > 300
    effect = np.abs(clipped - free).max()
    assert effect > 0.2 * np.abs(free).max()  # the limit changes the loop markedly
    # What is left is the sampling of the loop (the filter is the continuous-time loop).
    assert np.abs(augmented - free).max() < 0.05 * effect


def test_state_save_and_restore_carries_the_shortfall_filter() -> None:
    params = PlateParams()
    plate = PlateModel(params)
    controller = make_controller("vvec", params, Q_eta=1e4, v_max=150.0,
                                 saturation_adaptation=SATURATION_AUGMENTED)
    x = plate.initial_state()
    for k in range(500):
        x = plate.step(x, k * STEP, STEP, controller.step(k * STEP, STEP,
                                                          plate.sensor_voltages(x)))
    assert np.abs(controller.chi).max() > 0.0
    saved, x_saved = controller.state(), x.copy()

    def continue_from(c: object, x: np.ndarray) -> np.ndarray:
        out = []
        for k in range(500, 700):
            v = c.step(k * STEP, STEP, plate.sensor_voltages(x))  # type: ignore[attr-defined]
            out.append(v)
            x = plate.step(x, k * STEP, STEP, v)
        return np.array(out)

    reference = continue_from(controller, x)
    fresh = make_controller("vvec", params, Q_eta=1e4, v_max=150.0,
                            saturation_adaptation=SATURATION_AUGMENTED)
    fresh.load_state(saved)
    fresh.last.v = np.zeros(2)
    assert np.array_equal(continue_from(fresh, x_saved), reference)


def test_augmented_learns_where_a_slew_limit_stalls_freeze() -> None:
    """An amplifier slew limit of 2e5 V/s on `periodic`: it acts on most steps, so freeze
    hardly learns; the augmented error keeps learning and damps the plate far better."""
    frozen, _ = periodic_run(1.0, slew_rate=2e5)
    augmented, _ = periodic_run(1.0, slew_rate=2e5, saturation_adaptation=1)
    assert augmented < frozen - 8.0, (augmented, frozen)


def test_augmented_beats_freeze_where_v_max_clips_most_steps() -> None:
    """`periodic` with v_max = 100 V (the unclipped loop peaks near 550 V, three quarters of the
    steps clip): same gains, same limit. A small gain (1.4 dB measured): clipping this deep
    leaves little to learn; where clipping is occasional freeze is as good or better
    (benchmarks/fat_periodic.py)."""
    frozen, _ = periodic_run(1.0, v_max=100.0)
    augmented, _ = periodic_run(1.0, v_max=100.0, saturation_adaptation=1)
    assert augmented < frozen - 0.7, (augmented, frozen)


def test_no_windup_over_a_long_clipped_run_with_the_projection_at_the_loads_size() -> None:
    """`sine` with v_max = 200 V, where the demand stays above the limit on most steps. The
    unclipped loop's weights are about 1 N; with the projection bound w_max = 2 N the weights
    and the filter stay bounded over 5 s and the vibration does not grow. With the loose
    default bound (1e3 N) the weights wind up in the same run: the augmented error alone does
    not bound them when the demand is infeasible."""
    scenario = SCENARIOS["sine"]
    params, force = scenario.plate_params(), scenario.f_ext()
    per_second = round(1.0 / STEP)

    def run(**gains: float) -> tuple[object, object]:
        controller = make_controller("vvec", params, period=scenario.period, v_max=200.0,
                                     saturation_adaptation=SATURATION_AUGMENTED,
                                     **REPETITIVE, **gains)
        return run_closed_loop(PlateModel(params), controller, 5.0, STEP, force), controller

    result, controller = run(w_max=2.0)
    assert result.saturated.mean() > 0.5
    assert np.all(np.isfinite(result.q)) and np.abs(controller.chi).max() < 0.1
    seconds = [rms(result.q[k * per_second:(k + 1) * per_second]) for k in range(5)]
    assert seconds[-1] < 1.3 * seconds[1], seconds
    _, loose = run()
    assert loose.weight_norm() > 5.0  # the contrast: the projection is what bounds them


def test_fmu_runs_the_augmented_adaptation(fmu_dir: Path, plate_fmu: Path) -> None:
    path = fmu_dir / "ControllerVVEC.fmu"
    variables = {v.name: v for v in read_model_description(str(path)).modelVariables}
    assert variables["saturation_adaptation"].declaredType.name == "SaturationAdaptation"
    gains = {"Q_eta": 1e4, "v_max": 150.0, "saturation_adaptation": SATURATION_AUGMENTED}
    sens, act = ("v_sens[1]", "v_sens[2]"), ("v_act[1]", "v_act[2]")
    with FmuInstance(plate_fmu, "plate") as plate, FmuInstance(path, "ctrl") as ctrl:
        plate.initialize()
        ctrl.initialize(parameters=gains)
        got = []
        for k in range(400):
            ctrl.set_reals([ctrl.vr(n) for n in sens], plate.get_reals([plate.vr(n)
                                                                        for n in sens]))
            ctrl.do_step(k * STEP, STEP)
            v = ctrl.get_reals([ctrl.vr(n) for n in act])
            plate.set_reals([plate.vr(n) for n in act], v)
            plate.do_step(k * STEP, STEP)
            got.append(v)
    params = PlateParams()
    numpy_law = make_controller("vvec", params, **gains)
    numpy_law.kernel = None  # the reference: the FMU steps in its native kernel
    pure = run_closed_loop(PlateModel(params), numpy_law, 400 * STEP, STEP)
    frozen = run_closed_loop(PlateModel(params),
                             make_controller("vvec", params, Q_eta=1e4, v_max=150.0),
                             400 * STEP, STEP)
    assert pure.saturated.any()
    assert np.allclose(np.array(got), pure.v_act[:-1], rtol=1e-12, atol=1e-9)
    assert not np.allclose(pure.v_act, frozen.v_act)  # the option took effect
