"""The contract of a control law in modal coordinates: ``ModalController`` and its gains.

Every controller sees only the sensor voltages. Per communication step of length h at time t:

1. the shared ``ModalEstimator`` turns v_sens(t) into (q^, q^');
2. the law gives a desired modal force u_d (the FAT laws also their weight derivatives);
3. u_d becomes voltages through the pseudo-inverse of the nominal actuator matrix,
   v = B^+ u_d (paper, end of Section 4), clipped to +-v_max when v_max > 0 (and to the field
   limit E_max patch_h when E_max > 0; the lower wins), and when slew_rate > 0 kept within
   slew_rate h of the previous step's voltage (the first step is not limited);
4. the adaptive weights are integrated over the step (explicit Euler; while an actuator
   saturates or is slew-limited they are frozen, or with ``saturation_adaptation = augmented``
   keep learning on the augmented error, below), and the estimator is propagated with the modal
   force B v actually applied.

Linear models (``linear_law``, used by ``cosim.frf`` for frequency responses and margins): per
step, u_k = C z_k + D e_k and z_{k+1} = A z_k + B e_k with e = [q^; q^']. Exact for DVF and PPF;
for the FAT laws the linear equivalent at small amplitude: the robust term inside its boundary
layer (kappa / Phi on s), M^ at its start value (the M^ update is quadratic in the state), and
the eta^ update as the basis's resonator bank (``ChebyshevBasis.harmonics``): the explicit
Euler update makes eta^_k = -Q_eta h sum_{j<k} K((k - j) h) y_j, y the law's driver.

* ``zeta_add`` (VVEC, DVF, DOB): the damping ratio added to every mode. It sets the velocity
  gain per mode, so the laws' K_ds (G_v) becomes a per-mode vector: the law's linear part
  c (q' + Lambda q) (Lambda = 0 for DVF and DOB) adds damping c and stiffness c Lambda, so
  c_i = 2 z^2 m_i Lambda + sqrt((2 z^2 m_i Lambda)^2 + 4 z^2 m_i k_i), and K_ds_i = c_i - kappa/Phi
  (the robust term is linear, kappa/Phi, inside its boundary layer). The adaptation's own
  stiffness is not counted (small unless Q_eta is large).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Generic, TypeVar

import numpy as np

from fmu_plate import PlateModel, PlateParams
from fmu_plate.modes import lowest_modes
from fmu_runtime.errors import ParameterError
from fmu_runtime.parameters import check_declared, declared, parameter

from ..estimator import (
    Estimator,
    ModalEstimator,
    ResidualModeObserver,
    RollOffEstimator,
    checked_pinv,
)
from ..native_laws import KernelBinding, native_law
from ..registry import law_named


@dataclass(frozen=True)
class CommonGains:
    """Settings every controller has."""

    v_max: float = parameter(0.0, "V", "actuator saturation |v_act| <= v_max; 0 = no limit "
                             "(the paper's setting)", ge=0.0, zero_means="no saturation")
    E_max: float = parameter(0.0, "V/m", "field limit of the piezo patches: |v_act| <= E_max "
                             "patch_h (with v_max the lower limit wins); 0 = none", ge=0.0,
                             zero_means="no field limit")
    slew_rate: float = parameter(0.0, "V/s", "amplifier slew rate: |v_k - v_k-1| <= slew_rate "
                                 "h; 0 = unlimited", ge=0.0, zero_means="unlimited")
    est_bandwidth: float = parameter(2 * math.pi * 1000.0, "rad/s",
                                     "bandwidth of the modal observer (error poles)", gt=0.0)
    est_damping: float = parameter(0.7, "1", "damping ratio of the observer's error poles",
                                   gt=0.0, le=1.0)
    observer_modes: int = parameter(0, "1", "modes the estimator models: the controlled ones "
                                    "and the next lowest, residual ones, which it then tells "
                                    "apart from them (spillover protection); 0 = the controlled "
                                    "modes only", ge=0, le=96,
                                    zero_means="the controlled modes only")
    sensor_lowpass_hz: float = parameter(0.0, "Hz", "corner of a Butterworth low-pass on every "
                                         "sensor sample ahead of the estimator, which models "
                                         "it; 0 = none", ge=0.0, zero_means="no low-pass")
    sensor_lowpass_order: int = parameter(2, "1", "order of the sensor low-pass", ge=1, le=8)

    def validate(self) -> None:
        """Raise ``ParameterError`` for a gain outside its declaration or a broken rule."""
        check_declared(self)
        self.check_rules()

    def check_rules(self) -> None:
        """Rules between gains that their bounds cannot state (a law's gains may add some)."""


@dataclass(frozen=True)
class LinearLaw:
    """A law as a discrete linear system per communication step: u_k = C z_k + D e_k,
    z_{k+1} = A z_k + B e_k, with e = [q^; q^'] (2N) and u the desired modal force (N).

    ``exact`` is False for the linear equivalent of an adaptive law (see the module
    docstring).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    exact: bool = True

    @staticmethod
    def static(gain_matrix: np.ndarray) -> LinearLaw:
        """A memoryless law u = D e."""
        n2 = gain_matrix.shape[1]
        return LinearLaw(np.zeros((0, 0)), np.zeros((0, n2)),
                         np.zeros((gain_matrix.shape[0], 0)), gain_matrix)


def damping_gains(zeta_add: float, mass: np.ndarray, stiffness: np.ndarray,
                  slope: float = 0.0, robust: float = 0.0) -> np.ndarray:
    """Per-mode velocity gains c_i - robust that add the damping ratio zeta_add to each mode.

    The law's linear part c (q' + slope q) adds damping c and stiffness c slope, so
    zeta_add = c / (2 sqrt(m (k + c slope))): c = 2 z^2 m slope + sqrt((2 z^2 m slope)^2 +
    4 z^2 m k). ``robust`` is the robust term's kappa / Phi, part of c inside its boundary
    layer.
    """
    z2m = 2 * zeta_add**2 * mass
    total = z2m * slope + np.sqrt((z2m * slope) ** 2 + 2 * z2m * stiffness)
    gains = total - robust
    if np.any(gains <= 0):
        raise ParameterError("zeta_add", f"= {zeta_add:g} is below what the robust term "
                             f"kappa/Phi = {robust:g} N s/m already adds; lower 'kappa' or "
                             "raise 'zeta_add'", also=("kappa",))
    return gains


def make_estimator(plate: PlateParams, nominal: PlateModel,
                   gains: CommonGains) -> Estimator:
    """The estimator the gains ask for (``fmu_controller.estimator``): the per-mode modal
    estimator; behind a sensor low-pass (``sensor_lowpass_hz`` > 0) the roll-off estimator;
    with ``observer_modes`` > 0 the residual-mode observer (with the low-pass, if any, in its
    model).
    """
    n = nominal.n_modes
    if gains.observer_modes == 0 and gains.sensor_lowpass_hz == 0:
        return ModalEstimator(nominal.sensor, nominal.modes, nominal.omega, nominal.zeta,
                              nominal.mass, gains.est_bandwidth, gains.est_damping)
    if gains.observer_modes == 0:
        return RollOffEstimator(nominal.sensor, nominal.modes, nominal.omega, nominal.zeta,
                                nominal.mass, gains.est_bandwidth, gains.est_damping,
                                gains.sensor_lowpass_hz, gains.sensor_lowpass_order)
    if 0 < gains.observer_modes < n:
        raise ParameterError("observer_modes", f"must be 0 or at least the {n} modes the "
                             f"controller controls (got {gains.observer_modes})")
    model = nominal
    if gains.observer_modes > n:
        # the controlled modes first, then the lowest others; a residual mode is given the
        # least damping of the controlled ones (the design model knows no better)
        residual = [m for m in lowest_modes(gains.observer_modes + n, plate.a, plate.b)
                    if m not in nominal.modes][:gains.observer_modes - n]
        zeta = plate.zeta if not isinstance(plate.zeta, tuple) else \
            plate.zeta + (min(plate.zeta),) * len(residual)
        model = PlateModel(plate.with_(modes=nominal.modes + tuple(residual), zeta=zeta,
                                       q0=0.0, qd0=0.0, nonlinear=False))
    return ResidualModeObserver(model, n, gains.est_bandwidth, gains.sensor_lowpass_hz,
                                gains.sensor_lowpass_order)


MAX_HARMONICS = 50
"""The most harmonics of a period a law may track (resonators, references)."""


def harmonic_frequencies(period: float, count: int) -> np.ndarray:
    """(count,) angular frequencies 2 pi k / period, k = 1 .. count (rad/s); none without a
    period (period = 0).
    """
    if period <= 0:
        return np.zeros(0)
    return 2 * math.pi * np.arange(1, count + 1) / period


def gain_names(gains_type: type) -> list[str]:
    """The gain names of a gains dataclass, in declaration order."""
    return [p.name for p in declared(gains_type)]


@dataclass
class StepRecord:
    """What a controller did in its last step (for logging and metrics)."""

    q_hat: np.ndarray = field(default_factory=lambda: np.zeros(0))
    qd_hat: np.ndarray = field(default_factory=lambda: np.zeros(0))
    u: np.ndarray = field(default_factory=lambda: np.zeros(0))
    v: np.ndarray = field(default_factory=lambda: np.zeros(0))
    saturated: bool = False


GainsT = TypeVar("GainsT", bound=CommonGains)
"""The gains type of a law (``ModalController[VvecGains]``: ``self.gains`` is typed so)."""


class ModalController(Generic[GainsT]):
    """Estimator, force-to-voltage map and saturation around a modal control law.

    The contract of a law (a subclass), as scipy's ``OdeSolver`` states its own:

    * class attributes ``name``, ``model_identifier``, ``title`` and ``gains_type`` (a frozen
      dataclass of ``CommonGains`` whose gains are declared with
      ``fmu_runtime.parameters.parameter``: unit, description, bounds; ``check_rules`` for rules
      between gains; ``class MyLaw(ModalController[MyGains])`` types ``self.gains``), and the
      ``registry.register_law`` decorator;
    * hooks, all optional but ``command``: ``setup`` (precompute from ``self.nominal``, the
      nominal plate, and ``self.gains``), ``derive_gains`` (gains that follow from the law's
      linear parts), ``reset_law`` (its initial internal state), ``prepare(h)`` (before each
      step's command: discretizations for the step size h), ``command(t, q^, q^')`` (the
      desired modal force, N), ``adapt(t, h)`` (advance its internal state over the step, after
      the command; ``self.saturated`` and ``self.force_shortfall``, the modal force the limits
      took away, tell whether and how much the voltages were cut), ``linear_law(h)``
      (its ``LinearLaw`` per step, for frequency responses and margins; None if it has none),
      ``sensor_linear_law(h)`` (a part of it from the sensor voltages to the voltages, besides);
    * state: what ``reset_law`` creates belongs to the law, and ``law_state`` /
      ``load_law_state`` save and restore all of it (JSON-able), so a restored FMU continues
      bit-identically; the estimator, the voltages, the limits and ``self.last`` are this
      class's;
    * native step, optional: ``to_kernel()`` returns the ``KernelBinding`` with which the native
      kernel runs the law's ``prepare``, ``command`` and ``adapt`` (``native_laws``: which
      kernel law, and which of the law's public attributes it reads and advances). It is used
      only by the class that defines it or its subclasses that keep its ``command`` and
      ``adapt``; without it the numpy ``step`` runs. ``LinearModalController`` is a law given by
      its ``linear_law`` alone, which the kernel runs as it is.
    """

    # Registry metadata (see ``registry.register_law``): the short name used by the CLI and
    # ``make_controller``, the FMU's model identifier, and a one-line title.
    name: ClassVar[str] = ""
    model_identifier: ClassVar[str] = ""
    title: ClassVar[str] = ""
    gains_type: ClassVar[type[CommonGains]] = CommonGains
    # The gains a scorecard at a voltage budget tunes (``cosim score --budget-peak-v``), as
    # ``cosim tune --gains`` takes them: NAME or NAME=LOW:HIGH.
    tuning: ClassVar[tuple[str, ...]] = ()

    def __init__(self, plate: PlateParams | None = None, gains: GainsT | None = None) -> None:
        self.plate = plate if plate is not None else PlateParams()
        self.gains: GainsT = gains if gains is not None else self.gains_type()  # type: ignore[assignment]
        if not isinstance(self.gains, self.gains_type):
            raise TypeError(f"{self.name} needs {self.gains_type.__name__}")
        self.gains.validate()
        nominal = PlateModel(self.plate.with_(nonlinear=False))
        self.nominal = nominal
        self.n_modes, self.n_patches = nominal.n_modes, nominal.n_patches
        self.m_nom = nominal.mass.copy()
        self.estimator = make_estimator(self.plate, nominal, self.gains)
        self.actuator = nominal.actuator
        self.force_to_voltage = checked_pinv(nominal.actuator, "drive", nominal.modes)  # (P, N)
        limits = [v for v in (self.gains.v_max, self.gains.E_max * self.plate.patch_h) if v > 0]
        self.v_limit = min(limits) if limits else 0.0  # V; 0 = none
        self.last = StepRecord()
        self.setup()
        self.derive_gains()
        self.reset()
        # The native kernel of a law with a binding (None: this numpy step runs; set it to None
        # to run the numpy reference).
        self.kernel = native_law(self)

    # ---- to be provided by the laws ------------------------------------------------------------
    def setup(self) -> None:
        """Precompute from the nominal plate and the gains."""

    def derive_gains(self) -> None:
        """Gains that follow from the law's linear parts (after ``setup``)."""

    def reset_law(self) -> None:
        """Initial internal state of the law."""

    def command(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Desired modal force (N) from the estimated state at t."""
        raise NotImplementedError

    def adapt(self, t: float, h: float) -> None:
        """Advance the law's internal state over [t, t + h] (after ``command``)."""

    def voltages(self, t: float, q: np.ndarray, qd: np.ndarray,
                 v_sens: np.ndarray) -> np.ndarray:
        """The voltages the law asks for before the limits: the modal force of ``command``
        through the actuators' pseudo-inverse (a law in sensor space overrides this).
        """
        return self.force_to_voltage @ self.command(t, q, qd)

    def prepare(self, h: float) -> None:
        """Before the step's command: what depends on the step size h (discretizations)."""

    def linear_law(self, h: float) -> LinearLaw | None:
        """The law as a discrete linear system at step h (None: no linear model)."""
        return None

    def sensor_linear_law(self, h: float) -> LinearLaw | None:
        """A part of the law in sensor space besides ``linear_law``, as a discrete linear
        system from v_sens (P) to voltages (P) added to the modal part's (FxLMS's feedforward);
        None: none.
        """
        return None

    def to_kernel(self) -> KernelBinding | None:
        """How the native kernel runs this law (None: the numpy step runs)."""
        return None

    def law_state(self) -> dict[str, Any]:
        return {}

    def load_law_state(self, state: dict[str, Any]) -> None:
        pass

    # ---- the common step ------------------------------------------------------------------------
    def reset(self) -> None:
        self.estimator.reset()
        self.last = StepRecord()
        self.force_shortfall: np.ndarray | None = None
        self.reset_law()

    def step(self, t: float, h: float, v_sens: np.ndarray) -> np.ndarray:
        """Actuator voltages (V) to hold over [t, t + h] from the sensor voltages at t."""
        if self.kernel is not None:
            return self.kernel.step(t, h, v_sens)
        # The law's discretization for h first: a design that fails at this step size raises
        # ParameterError before any state changed (the FMUs discard such a step).
        self.prepare(h)
        q, qd = self.estimator.correct(v_sens, h)
        v_desired = self.voltages(t, q, qd, v_sens)
        v = v_desired
        saturated = False
        v_max = self.v_limit
        if v_max > 0:
            saturated = bool(np.abs(v).max() > v_max)
            v = np.minimum(np.maximum(v, -v_max), v_max)
        slew = self.gains.slew_rate
        if slew > 0 and self.last.v.size:
            previous = self.last.v
            limited = np.minimum(np.maximum(v, previous - slew * h), previous + slew * h)
            saturated = saturated or bool(np.any(limited != v))
            v = limited
        u_applied = self.actuator @ v
        self.saturated = saturated
        # The modal force the limits took away, B (v - v_desired): 0 unless a limit acted.
        self.force_shortfall = self.actuator @ (v - v_desired) if saturated else None
        self.adapt(t, h)
        self.estimator.predict(u_applied, v)
        last = self.last
        last.q_hat, last.qd_hat, last.u, last.v, last.saturated = q, qd, u_applied, v, saturated
        return v

    def state(self) -> dict[str, Any]:
        """Everything the next step depends on: the estimator, the law, and the last voltages
        (the slew limit starts from them).
        """
        return {"estimator": self.estimator.state(), "law": self.law_state(),
                "last_v": self.last.v.tolist()}

    def load_state(self, state: dict[str, Any]) -> None:
        self.estimator.load_state(state["estimator"])
        self.load_law_state(state["law"])
        if "last_v" in state:  # (states saved before the slew limit existed have none)
            self.last.v = np.array(state["last_v"], dtype=float)


class StateSpaceController(ModalController[GainsT]):
    """What the two laws given by a discrete linear model alone share: its states z
    (``n_states``, set in ``setup`` when there are any), the model for the step size
    (``state_space(h)``, checked against the sizes), z <- A z + B e after the command, the
    state save and restore, and the kernel's generic linear law. Subclass one of the two below,
    not this.
    """

    n_states: int = 0
    sensor_space = False  # False: e = [q^; q^'] -> modal force; True: e = v_sens -> voltages
    # True: a step whose voltages a limit cut propagates z <- A z without its input
    # (anti-windup: a law that integrates, as a resonator does, learns nothing it did not apply)
    freeze_on_limit = False

    def reset_law(self) -> None:
        self.state_z = np.zeros(self.n_states)
        self.error = np.zeros(self.n_patches if self.sensor_space else 2 * self.n_modes)
        self.model_step = -1.0

    def state_space(self, h: float) -> LinearLaw:
        raise NotImplementedError

    def prepare(self, h: float) -> None:
        if h != self.model_step:
            model = self.state_space(h)
            n_in, n_out = (self.n_patches, self.n_patches) if self.sensor_space else \
                (2 * self.n_modes, self.n_modes)
            nz = self.n_states
            shapes = {"A": (nz, nz), "B": (nz, n_in), "C": (n_out, nz), "D": (n_out, n_in)}
            for part, shape in shapes.items():
                if getattr(model, part).shape != shape:
                    raise ValueError(f"{type(self).__qualname__}'s linear model at h = {h:g}: "
                                     f"{part} has shape {getattr(model, part).shape}, not "
                                     f"{shape} ({self.n_modes} modes, {self.n_patches} "
                                     f"patches, n_states = {nz})")
            self.model = model
            self.model_step = h

    def output(self, error: np.ndarray) -> np.ndarray:
        """C z + D e for this step's input ``e`` (kept for ``adapt``)."""
        self.error = error
        return self.model.C @ self.state_z + self.model.D @ error

    def adapt(self, t: float, h: float) -> None:
        if self.n_states:
            if self.freeze_on_limit and self.saturated:
                self.state_z = self.model.A @ self.state_z
            else:
                self.state_z = self.model.A @ self.state_z + self.model.B @ self.error

    def state_space_binding(self) -> KernelBinding:
        """The kernel's generic linear law for this model (``to_kernel`` of the two below)."""
        def for_step(h: float) -> dict[str, Any]:
            self.prepare(h)
            m = self.model
            return {"lin_A": m.A, "lin_B": m.B, "lin_C": m.C, "lin_D": m.D}

        return KernelBinding("linear", scalars={"n_states": self.n_states,
                                                "lin_sensor": int(self.sensor_space),
                                                "lin_freeze": int(self.freeze_on_limit)},
                             arrays={"lin_e": np.zeros(self.error.size),
                                     "lin_next": np.zeros(max(self.n_states, 1))},
                             shared=(("state_z", "lin_z"),), for_step=for_step)

    def law_state(self) -> dict[str, Any]:
        return {"z": self.state_z.tolist()}  # (the input lives within one step only)

    def load_law_state(self, state: dict[str, Any]) -> None:
        z = np.array(state["z"], dtype=float)
        if z.shape != (self.n_states,):
            raise ValueError(f"the law's saved state must have {self.n_states} entries "
                             f"(got shape {z.shape})")
        self.state_z = z


class LinearModalController(StateSpaceController[GainsT]):
    """A law given by its discrete linear model alone: implement ``linear_law(h)`` (exact, the
    same state count ``n_states`` for every h; set ``n_states`` in ``setup`` when the law has
    states), and the step, the state and the native kernel follow: per step, with
    e = [q^; q^'], u = C z + D e, then z <- A z + B e.

    A limit that cuts the voltages does not reach the law's states, unless it sets
    ``freeze_on_limit`` (a law that integrates, as a resonator does: then the step's input is
    left out of the update, z <- A z).
    """

    def linear_law(self, h: float) -> LinearLaw:
        raise NotImplementedError

    def state_space(self, h: float) -> LinearLaw:
        return self.linear_law(h)

    def command(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.output(np.concatenate([q, qd]))

    def to_kernel(self) -> KernelBinding:
        return self.state_space_binding()


class SensorLinearController(StateSpaceController[GainsT]):
    """A law in sensor space, given by its discrete linear model alone: implement
    ``sensor_law(h)`` (a ``LinearLaw`` whose input is v_sens, P values, and whose output is
    the voltages v, P values; the same ``n_states`` for every h), and the step, the state and
    the native kernel follow: per step v = C z + D v_sens, then z <- A z + B v_sens.

    It is collocated control: each patch's voltage from the sensors, no modal estimate on the
    way (the estimator still runs, for the q_hat outputs and the advice, and sees the applied
    voltages). A decentralized law of this form (each patch from its own sensor) is not
    reached by the spillover a modal estimate suffers from.
    """

    sensor_space = True

    def sensor_law(self, h: float) -> LinearLaw:
        raise NotImplementedError

    def state_space(self, h: float) -> LinearLaw:
        return self.sensor_law(h)

    def command(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        raise NotImplementedError(f"{type(self).__qualname__} acts in sensor space: see "
                                  "``voltages``")

    def voltages(self, t: float, q: np.ndarray, qd: np.ndarray,
                 v_sens: np.ndarray) -> np.ndarray:
        return self.output(np.array(v_sens, dtype=float))

    def to_kernel(self) -> KernelBinding:
        return self.state_space_binding()


def make_controller(name: str, plate: PlateParams | None = None,
                    **gains: Any) -> ModalController:
    """A registered controller by name ('vvec', 'fbl', ...) with gains by keyword."""
    cls = law_named(name)
    unknown = set(gains) - set(gain_names(cls.gains_type))
    if unknown:
        raise ValueError(f"{name} has no gain(s) {sorted(unknown)}; its gains are "
                         f"{gain_names(cls.gains_type)}")
    return cls(plate, cls.gains_type(**gains))
