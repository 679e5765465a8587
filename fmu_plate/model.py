"""The smart plate as a modal ODE: M q'' + C q' + K q + sigma(q) = B v_act + phi f(t).

State x = [q, q'] (m, m/s), q_i the amplitude of psi_i = sin(m_i pi x/a) sin(n_i pi y/b), so the
deflection is w(x, y) = sum_i q_i psi_i(x, y). Modal mass M_i = rho h a b / 4, stiffness
K_i = M_i omega_i^2 (Navier), damping C_i = 2 zeta_i omega_i M_i; sigma(q) is the exact von Karman
cubic force (``membrane.py``), B and S the piezo matrices (``piezo.py``), phi_i = psi_i(load_x,
load_y) projects the point force f(t) = f_ext + built-in pulse.

With laminate patches (``patch_model = 1``) M and K gain the patches' full mass and stiffness
matrices (``piezo.patch_matrices``); the model then runs in the plate's own modes,
q_sine = basis q (``laminate_modes``), where M and K are diagonal again and B, S, phi and the probe
are projected (basis^T), and the cubic force is basis^T sigma(basis q).

``step`` integrates one communication step with the inputs held (zero-order hold) by classical
RK4 with internal substeps no longer than ``max_phase_step / omega_eff``, omega_eff an upper bound
of the highest tangent frequency at the current amplitude, so the accuracy does not depend on the
step the caller asks for; steps are also split at the pulse's switching instants so
the discontinuous load is integrated exactly. Everything is deterministic: the same inputs give
bit-identical results.

``step`` runs the native kernel (``native/plate_kernel.c``, sparse in the stress
matrices) when it is built; ``step_reference`` is the numpy implementation it is tested against,
and ``PlateModel(params, native=False)`` (or ``SMARTPLATE_KERNEL=numpy``) selects it for
``step``.

Both refuse a step rather than run without bound or return nonsense, with a ``PlateStepError``
that says at which time: ``StepTooCostly`` (more than ``MAX_SUBSTEPS`` RK4 substeps, as the
cubic stiffening of a diverging state demands), ``StateNotFinite`` (NaN or infinite state, or
inputs that make it so) and ``AmplitudeBlowUp`` (amplitudes beyond ``BLOW_UP_W_OVER_H`` plate
thicknesses), the same bounds at which the plate FMU discards a step.
"""

from __future__ import annotations

import math

import numpy as np

from fmu_runtime import kernel as native_kernel
from fmu_runtime.errors import ParameterError

from .kernel_binding import (
    KERNEL,
    PAIR_SLOTS,
    STATUS_OK,
    STATUS_TOO_MANY_SUBSTEPS,
    PlateStruct,
)
from .membrane import Membrane
from .modes import lowest_modes, natural_frequency, shapes_at
from .params import PATCH_LAMINATE, Q0_OVER_H, PlateParams
from .piezo import actuator_matrix, patch_matrices, sensor_matrix

# The most RK4 substeps one step may take (a step spans at most three stretches, split at the
# pulse's edges): beyond it the step is refused instead of running for minutes or forever.
MAX_SUBSTEPS = 20_000
# Amplitudes beyond this many plate thicknesses are far outside von Karman plate theory: a state
# there is a numerical blow-up and the step is refused (the plate FMU discards it at the same
# bound).
BLOW_UP_W_OVER_H = 100.0


class PlateStepError(FloatingPointError):
    """The plate refused a step; ``time`` is the step's start (s). The state passed in is
    unchanged, so a caller can keep it.
    """

    def __init__(self, message: str, time: float | None = None) -> None:
        self.time = time
        super().__init__(message if time is None else f"at t = {time:g} s: {message}")


class StepTooCostly(PlateStepError):
    """A step would need more than MAX_SUBSTEPS RK4 substeps."""

    def __init__(self, span: float, needed: float, max_phase_step: float,
                 time: float | None = None, amplitude: float = 0.0,
                 thickness: float = math.inf) -> None:
        self.span, self.needed = span, needed
        # A large amplitude makes the cubic stiffening shrink the substeps: say so, it is the
        # usual cause (a diverging loop), not the step size.
        diverging = (f" (the state's amplitude bound is {amplitude:.3g} m, "
                     f"{amplitude / thickness:.3g} plate thicknesses: a diverging loop?)"
                     if amplitude > Q0_OVER_H * thickness else "")
        # (native_step.c words the FMUs' discard the same way)
        super().__init__(
            f"a step of {span:g} s needs {needed:.3g} RK4 substeps, more than the "
            f"{MAX_SUBSTEPS} allowed{diverging}: use a communication step of at most "
            f"{span * MAX_SUBSTEPS / needed:.3g} s or a larger max_phase_step (now "
            f"{max_phase_step:g} rad)", time)


class StateNotFinite(PlateStepError):
    """The plate state is, or a step made it, NaN or infinite."""


class AmplitudeBlowUp(PlateStepError):
    """A step ended with modal amplitudes beyond BLOW_UP_W_OVER_H plate thicknesses."""


NOT_FINITE = "the plate state is not finite (numerical blow-up)"


def laminate_modes(p: PlateParams, modes: tuple[tuple[int, int], ...], omega: np.ndarray,
                   mass: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The linear modes of the plate with laminate patches, in the basis of the sine ``modes``
    (whose frequencies ``omega`` and equal modal masses ``mass`` are the bare plate's): the
    frequencies (rad/s) and the basis, column i the amplitudes of the sine modes in mode i.

    The generalised eigenproblem (K + dK) x = omega^2 (M + dM) x (Rayleigh-Ritz on the sine
    modes), solved through the Cholesky factor of M + dM, with the columns scaled to the bare
    plate's modal mass, basis^T (M + dM) basis = diag(mass), so the modal equations keep their
    form. Mode i is the one mostly made of sine mode i (the largest absolute components taken
    first, so the labels stay those of ``modes`` even where the patches reorder two
    frequencies), and its sine-mode i component is positive. numpy alone: the plate FMU loads
    no scipy.
    """
    dm, dk = patch_matrices(p, modes)
    factor = np.linalg.cholesky(np.diag(mass) + dm)  # M + dM = L L^T
    inverse = np.linalg.inv(factor)
    eigenvalues, unit = np.linalg.eigh(inverse @ (np.diag(mass * omega**2) + dk) @ inverse.T)
    vectors = inverse.T @ unit  # vectors^T (M + dM) vectors = I
    order = np.empty(len(modes), dtype=int)
    weight = np.abs(vectors)
    for _ in modes:  # the largest remaining component pairs a sine mode with a plate mode
        sine, plate = np.unravel_index(np.argmax(weight), weight.shape)
        order[sine] = plate
        weight[sine, :] = -1.0
        weight[:, plate] = -1.0
    basis = vectors[:, order] * np.sqrt(mass)[None, :]
    basis *= np.sign(np.diag(basis))[None, :]
    return np.sqrt(eigenvalues[order]), basis


def _per_mode(value: float | tuple[float, ...], n: int) -> np.ndarray:
    if isinstance(value, tuple):
        return np.array(value, dtype=float)
    return np.full(n, float(value))


class PlateModel:
    """Modal model of the simply supported von Karman plate with collocated piezo pairs."""

    def __init__(self, params: PlateParams | None = None, native: bool = True) -> None:
        p = params if params is not None else PlateParams()
        self.params = p
        self.modes = p.modes if p.modes is not None else lowest_modes(p.n_modes, p.a, p.b)
        n = self.n_modes = len(self.modes)
        self.n_patches = p.n_patches
        rho_h = p.rho * p.h
        self.omega = np.array([natural_frequency(m, k, p.a, p.b, p.D, rho_h)
                               for m, k in self.modes])
        self.mass = np.full(n, rho_h * p.a * p.b / 4.0)
        # basis: the plate's modes as columns of sine-mode amplitudes, q_sine = basis @ q
        # (None: the sine modes themselves, as with ideal patches)
        self.basis: np.ndarray | None = None
        if p.patch_model == PATCH_LAMINATE:
            self.omega, self.basis = laminate_modes(p, self.modes, self.omega, self.mass)
        self.stiffness = self.mass * self.omega**2
        # The membrane coupling is structural: built once, only for the nonlinear model.
        self.nonlinear = bool(p.nonlinear)
        self.membrane = (Membrane(self.modes, p.a, p.b, p.h, p.E, p.nu, p.inplane)
                         if self.nonlinear else None)
        self.actuator = self._to_modes(actuator_matrix(p, self.modes))  # (N, P), N per V
        self.sensor = self._to_modes(sensor_matrix(p, self.modes).T).T  # (P, N), V per m
        # Substeps are sized from the highest frequency of the tangent system, bounded by
        # omega_eff^2 = omega_max^2 + kappa |q|^2 (the cubic force stiffens the plate: at W/h = 1
        # the tangent frequency is about three times the linear one).
        self.omega_max = float(self.omega.max())
        self._amplitude_weights = np.concatenate([np.ones(n), 1.0 / self.omega**2])
        self._kappa = 0.0
        if self.membrane is not None:
            self._kappa = 12.0 * self.membrane.stiffening_bound() / float(self.mass.min())
            if self.basis is not None:  # |q_sine| <= |basis| |q|, twice in the tangent
                self._kappa *= float(np.linalg.norm(self.basis, 2)) ** 4
            self._g_accel = self.membrane.g_stacked * math.sqrt(4.0 / float(self.mass[0]))
        # One weighted square after each step: |q|^2 / limit^2 plus a vanishing weight on q' so
        # that a NaN or an infinite velocity fails the test as well.
        limit = BLOW_UP_W_OVER_H * p.h
        self._blow_up_weights = np.concatenate([np.full(n, 1.0 / limit**2), np.full(n, 1e-300)])
        self._native_lib = KERNEL.library() if native else None
        if self._native_lib is not None:
            self._init_native()
        self.retune(p)

    def retune(self, p: PlateParams) -> None:
        """Apply the tunable parameters of ``p`` (damping, load, pulse, probe)."""
        self.params = p
        self.zeta = _per_mode(p.zeta, self.n_modes)
        self.damping = 2.0 * self.zeta * self.omega * self.mass
        self.load_shape = self._to_modes(shapes_at(self.modes, p.a, p.b, p.load_x, p.load_y))
        self.probe_shape = self._to_modes(shapes_at(self.modes, p.a, p.b, p.probe_x, p.probe_y))
        inv_m = 1.0 / self.mass
        n = self.n_modes
        self._linear = np.zeros((2 * n, 2 * n))
        self._linear[:n, n:] = np.eye(n)
        self._linear[n:, :n] = -np.diag(self.stiffness * inv_m)
        self._linear[n:, n:] = -np.diag(self.damping * inv_m)
        # Input terms in state space: d(q')/dt gets (B v + phi f) / m.
        self._load_y = np.concatenate([np.zeros(n), self.load_shape * inv_m])
        self._actuator_y = np.vstack([np.zeros_like(self.actuator),
                                      self.actuator * inv_m[:, None]])
        # All outputs at once: [v_sens; q; q'; w_probe] = outputs_matrix @ y.
        self.outputs_matrix = np.vstack([np.hstack([self.sensor, np.zeros_like(self.sensor)]),
                                         np.eye(2 * n),
                                         np.concatenate([self.probe_shape, np.zeros(n)])])
        if self._native_lib is not None:
            self._retune_native()

    def _to_modes(self, sine: np.ndarray) -> np.ndarray:
        """basis^T @ ``sine``: a quantity per sine mode (rows) as one per mode of the plate."""
        return sine if self.basis is None else self.basis.T @ sine

    # ---- native kernel ------------------------------------------------------------------
    @property
    def native(self) -> bool:
        """Whether ``step`` runs the native kernel."""
        return self._native_lib is not None

    @property
    def native_address(self) -> int:
        """Address of the kernel's structure (``sk_plate``), for the FMU's native front."""
        return self._native_address

    def _init_native(self) -> None:
        """The kernel's structure: the structural arrays, the non-zero entries of G', scratch."""
        n, p = self.n_modes, self.n_patches
        bound = self._native = native_kernel.Bound(PlateStruct())
        s = bound.struct
        s.n, s.n_patches = n, p
        n_terms = self.membrane.n_terms if self.membrane is not None else 0
        s.n_terms = n_terms
        if self.membrane is not None:
            # G'_s is symmetric and sparse: per pair of modes i <= j the few terms that are
            # non-zero on it (plate_kernel.h), padded with zeros for the term S.
            g = self._g_accel.reshape(n_terms, n, n)
            upper_i, upper_j = np.triu_indices(n)  # the pairs i <= j, row by row
            on_pair = g[:, upper_i, upper_j].T  # (pairs, S)
            counts = np.count_nonzero(on_pair, axis=1)
            slots = PAIR_SLOTS
            if counts.max() > slots:
                raise ParameterError("modes", f"give a pair of modes {counts.max()} stress "
                                     f"terms, more than the {slots} the native kernel provides",
                                     also=("n_modes",))
            pair_term = np.full((len(upper_i), slots), n_terms, dtype=np.int32)
            pair_val = np.zeros((len(upper_i), slots))
            pairs, terms = np.nonzero(on_pair)  # grouped by pair
            slot = np.arange(len(pairs)) - np.repeat(np.cumsum(counts) - counts, counts)
            pair_term[pairs, slot] = terms
            pair_val[pairs, slot] = on_pair[pairs, terms]
            bound.set_array("pair_term", pair_term.ravel())
            bound.set_array("pair_val", pair_val.ravel())
        else:
            bound.set_array("pair_term", np.zeros(1, dtype=np.int32))
            bound.set_array("pair_val", np.zeros(1))
        bound.set_array("stiffness_over_mass", native_kernel.doubles(self.stiffness / self.mass))
        bound.set_array("amplitude_weights", native_kernel.doubles(self._amplitude_weights))
        s.omega_max, s.kappa = self.omega_max, self._kappa
        if self.basis is not None:
            bound.set_array("basis", native_kernel.doubles(self.basis))
        bound.set_array("work", np.zeros(14 * n + n_terms + 1))
        self._native_y = np.zeros(2 * n)
        self._native_v = np.zeros(p)
        self._native_y_address = self._native_y.ctypes.data
        self._native_v_address = self._native_v.ctypes.data
        self._native_address = bound.address
        self._native_step = self._native_lib.sk_plate_step

    def _retune_native(self) -> None:
        bound, p = self._native, self.params
        s = bound.struct
        bound.set_array("damping_over_mass", native_kernel.doubles(self.damping / self.mass))
        bound.set_array("load_accel", native_kernel.doubles(self._load_y[self.n_modes:]))
        bound.set_array("actuator_accel",
                        native_kernel.doubles(self._actuator_y[self.n_modes:]))
        s.max_phase_step, s.max_substeps = p.max_phase_step, MAX_SUBSTEPS
        s.pulse_F, s.pulse_t0, s.pulse_T = p.pulse_F, p.pulse_t0, p.pulse_T

    # ---- matrices (paper Eq. 11a) -------------------------------------------------------
    @property
    def M(self) -> np.ndarray:
        return np.diag(self.mass)

    @property
    def K(self) -> np.ndarray:
        return np.diag(self.stiffness)

    @property
    def C(self) -> np.ndarray:
        return np.diag(self.damping)

    # ---- forces -------------------------------------------------------------------------
    def restoring_force(self, q: np.ndarray) -> np.ndarray:
        """Cubic von Karman force sigma(q) (N); zero when ``nonlinear`` is off."""
        if self.membrane is None:
            return np.zeros(self.n_modes)
        q = np.asarray(q, dtype=float)
        if self.basis is None:
            return self.membrane.force(q)
        return self.basis.T @ self.membrane.force(self.basis @ q)

    def pulse(self, t: float) -> float:
        """Built-in rectangular pulse: pulse_F on [pulse_t0, pulse_t0 + pulse_T), else 0 (N)."""
        p = self.params
        return p.pulse_F if p.pulse_t0 <= t < p.pulse_t0 + p.pulse_T else 0.0

    def modal_force(self, t: float, v_act: np.ndarray | None = None,
                    f_ext: float = 0.0) -> np.ndarray:
        """Generalised force B v_act + phi (f_ext + pulse(t)) (N)."""
        force = self.load_shape * (f_ext + self.pulse(t))
        if v_act is not None:
            force = force + self.actuator @ np.asarray(v_act, dtype=float)
        return force

    def derivative(self, t: float, x: np.ndarray, v_act: np.ndarray | None = None,
                   f_ext: float = 0.0) -> np.ndarray:
        """dx/dt for x = [q, q'] (for reference solvers such as scipy's solve_ivp)."""
        n = self.n_modes
        q, v = x[:n], x[n:]
        f = self.modal_force(t, v_act, f_ext)
        acc = (f - self.damping * v - self.stiffness * q - self.restoring_force(q)) / self.mass
        return np.concatenate([v, acc])

    # ---- time stepping ------------------------------------------------------------------
    def initial_state(self) -> np.ndarray:
        """[q0, qd0] from the parameters."""
        p = self.params
        return np.concatenate([_per_mode(p.q0, self.n_modes), _per_mode(p.qd0, self.n_modes)])

    def step(self, x: np.ndarray, t: float, dt: float, v_act: np.ndarray | None = None,
             f_ext: float = 0.0) -> np.ndarray:
        """State at t + dt from state ``x`` at t, inputs held over the step."""
        if self._native_lib is None:
            return self.step_reference(x, t, dt, v_act, f_ext)
        if not dt > 0.0:
            raise ValueError(f"step size must be > 0 (got {dt!r})")
        y = self._native_y
        y[:] = x
        v_address = None
        if v_act is not None:
            self._native_v[:] = v_act
            v_address = self._native_v_address
        status = self._native_step(self._native_address, self._native_y_address, float(t),
                                   float(dt), v_address, float(f_ext))
        if status == STATUS_TOO_MANY_SUBSTEPS:
            s = self._native.struct
            raise StepTooCostly(s.failed_span, s.failed_needed, self.params.max_phase_step, t,
                                self._amplitude_bound(np.asarray(x, dtype=float)),
                                self.params.h)
        if status != STATUS_OK:
            raise StateNotFinite(NOT_FINITE, t)
        return self._checked(y.copy(), t, dt, v_act, f_ext)

    def step_reference(self, x: np.ndarray, t: float, dt: float,
                       v_act: np.ndarray | None = None, f_ext: float = 0.0) -> np.ndarray:
        """``step`` in numpy: the readable reference of the native kernel."""
        if not dt > 0.0:
            raise ValueError(f"step size must be > 0 (got {dt!r})")
        # b = d(y)/dt from the held inputs: [0; (B v + phi f) / m]
        b = self._load_y * f_ext
        if v_act is not None:
            b = b + self._actuator_y @ np.asarray(v_act, dtype=float)
        t_end = t + dt
        p = self.params
        on, off = p.pulse_t0, p.pulse_t0 + p.pulse_T
        y = np.array(x, dtype=float)
        try:
            if not (t < on < t_end or t < off < t_end):  # the common case: no switching inside
                pulse = self.pulse(0.5 * (t + t_end))
                y = self._rk4(y, b + self._load_y * pulse if pulse else b, dt)
            else:
                start = t
                for stop in [*sorted(e for e in (on, off) if t < e < t_end), t_end]:
                    y = self._rk4(y, b + self._load_y * self.pulse(0.5 * (start + stop)),
                                  stop - start)
                    start = stop
        except StepTooCostly as exc:  # the same words as the kernel's, with the time
            raise StepTooCostly(exc.span, exc.needed, p.max_phase_step, t,
                                self._amplitude_bound(np.asarray(x, dtype=float)), p.h) from None
        except StateNotFinite:
            raise StateNotFinite(NOT_FINITE, t) from None
        return self._checked(y, t, dt, v_act, f_ext)

    def _amplitude_bound(self, y: np.ndarray) -> float:
        """sqrt(sum_i q_i^2 + (q'_i / omega_i)^2) (m): the amplitude ``substeps`` sizes for."""
        return math.sqrt(float(y @ (y * self._amplitude_weights)))

    def _checked(self, y: np.ndarray, t: float, dt: float, v_act: np.ndarray | None,
                 f_ext: float) -> np.ndarray:
        """``y``, the state after the step from t, unless it is not finite or blew up."""
        if y.dot(y * self._blow_up_weights) <= 1.0:  # False for NaN too
            return y
        if not np.all(np.isfinite(y)):
            inputs = [] if math.isfinite(f_ext) else ["f_ext"]
            if v_act is not None and not np.all(np.isfinite(v_act)):
                inputs.insert(0, "v_act")
            cause = f": the input {' and '.join(inputs)} is not finite" if inputs else ""
            raise StateNotFinite(f"the plate state became not finite in the step to "
                                 f"t = {t + dt:g} s (numerical blow-up){cause}", t)
        n = self.n_modes
        raise AmplitudeBlowUp(f"numerical blow-up: the step to t = {t + dt:g} s ends with modal "
                              f"amplitudes {y[:n]} m, beyond {BLOW_UP_W_OVER_H:g} plate "
                              "thicknesses (Euclidean norm)", t)

    def substeps(self, y: np.ndarray, span: float) -> int:
        """Number of RK4 substeps for ``span`` seconds starting from the state y = [q, q'].

        The amplitude the step can reach is bounded by the linear oscillators' amplitudes,
        sum_i q_i^2 + (q'_i / omega_i)^2 (the cubic stiffening only lowers it), so a step that
        starts near a zero crossing is sized for the peak it will reach.
        """
        amplitude2 = float(y @ (y * self._amplitude_weights))
        if not math.isfinite(amplitude2):
            raise StateNotFinite(NOT_FINITE)
        omega_eff = math.sqrt(self.omega_max**2 + self._kappa * amplitude2)
        needed = span * omega_eff / self.params.max_phase_step
        if not needed <= MAX_SUBSTEPS:  # bounded work per step: no input makes a step hang
            raise StepTooCostly(span, needed, self.params.max_phase_step)
        return max(1, math.ceil(needed - 1e-9))

    def _rk4(self, y: np.ndarray, b: np.ndarray, span: float) -> np.ndarray:
        """Classical RK4 on y = [q, q'] with the input term b held; returns the new y."""
        n = self.n_modes
        substeps = self.substeps(y, span)
        h = span / substeps
        h2, h6 = 0.5 * h, h / 6.0
        lin = self._linear  # [[0, I], [-K/M, -C/M]]
        if self.membrane is not None:
            # sigma(q)/m = ((G'q) q) G'q with G' = G sqrt(4/m): all modal masses are equal.
            g, shape, basis = self._g_accel, self.membrane.term_shape, self.basis

            def f(yy: np.ndarray) -> np.ndarray:
                qq = yy[:n] if basis is None else basis @ yy[:n]  # sine-mode amplitudes
                gq = (g @ qq).reshape(shape)
                d = lin @ yy + b
                sigma = (gq @ qq) @ gq
                d[n:] -= sigma if basis is None else basis.T @ sigma
                return d
        else:
            def f(yy: np.ndarray) -> np.ndarray:
                return lin @ yy + b

        for _ in range(substeps):
            k1 = f(y)
            k2 = f(y + h2 * k1)
            k3 = f(y + h2 * k2)
            k4 = f(y + h * k3)
            y = y + h6 * (k1 + 2.0 * (k2 + k3) + k4)
        return y

    # ---- outputs ------------------------------------------------------------------------
    def sensor_voltages(self, x: np.ndarray) -> np.ndarray:
        """Open-circuit sensor voltages S q (V)."""
        return self.sensor @ x[: self.n_modes]

    def deflection(self, q: np.ndarray, x: float, y: float) -> float:
        """w(x, y) = sum_i q_i psi_i(x, y) (m)."""
        p = self.params
        return float(self._to_modes(shapes_at(self.modes, p.a, p.b, x, y)) @ q)

    def probe(self, x: np.ndarray) -> float:
        """Deflection at (probe_x, probe_y) (m)."""
        return float(self.probe_shape @ x[: self.n_modes])

    def energies(self, x: np.ndarray) -> dict[str, float]:
        """Kinetic, bending and membrane energy (J); membrane is zero in the linear model."""
        n = self.n_modes
        q, v = x[:n], x[n:]
        membrane = 0.0
        if self.membrane is not None:
            membrane = self.membrane.energy(q if self.basis is None else self.basis @ q)
        return {"kinetic": 0.5 * float(self.mass @ v**2),
                "bending": 0.5 * float(self.stiffness @ q**2),
                "membrane": membrane}

    def total_energy(self, x: np.ndarray) -> float:
        return sum(self.energies(x).values())
