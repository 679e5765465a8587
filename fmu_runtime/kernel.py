"""The native per-step kernels (``native/step_kernel.c``), loaded with ctypes.

The kernel is compiled by ``pip install`` (``setup.py``, an optional extension) into
``fmu_runtime/_step_kernel*.so``; inside an FMU it is part of the FMU's native binary
(``packaging.compile_front``), which the slave names with ``prefer_library``. ``library()`` is
None when there is no kernel (no C compiler at install: one warning line, then the numpy
reference runs) or when ``SMARTPLATE_KERNEL=numpy`` selects the numpy reference.

The structures mirror ``step_kernel.h``; ``bind`` keeps the numpy arrays a structure points to
alive and contiguous.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.machinery
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

ENV_SELECT = "SMARTPLATE_KERNEL"
"""Set to ``numpy`` to run the numpy reference instead of the native kernel."""
ENV_LIBRARY = "SMARTPLATE_KERNEL_LIBRARY"
"""Path of a shared library that exports the kernel (the FMU's own binary)."""

STATUS_OK, STATUS_TOO_MANY_SUBSTEPS = 0, 3  # sk_plate_step's results (step_kernel.h)
PAIR_SLOTS = 4  # SK_PAIR_SLOTS: stress terms per pair of modes, at most (step_kernel.h)
LAW_IDS = {"vvec": 1, "fbl": 2, "bsc": 3, "dvf": 4, "ppf": 5, "dob": 6, "linear": 7,
           "fxlms": 8}
"""The kernel's laws (SK_LAW_* in step_kernel.h); a law names its own in ``to_kernel``."""

_double_p = ctypes.POINTER(ctypes.c_double)
_int_p = ctypes.POINTER(ctypes.c_int)


class PlateStruct(ctypes.Structure):
    _fields_ = [
        ("n", ctypes.c_int), ("n_patches", ctypes.c_int), ("n_terms", ctypes.c_int),
        ("pair_term", _int_p), ("pair_val", _double_p),
        ("stiffness_over_mass", _double_p), ("damping_over_mass", _double_p),
        ("load_accel", _double_p), ("actuator_accel", _double_p),
        ("amplitude_weights", _double_p), ("basis", _double_p),
        ("omega_max", ctypes.c_double), ("kappa", ctypes.c_double),
        ("max_phase_step", ctypes.c_double),
        ("pulse_F", ctypes.c_double), ("pulse_t0", ctypes.c_double),
        ("pulse_T", ctypes.c_double), ("max_substeps", ctypes.c_double),
        ("work", _double_p),
        ("failed_span", ctypes.c_double), ("failed_needed", ctypes.c_double),
    ]


class ControllerStruct(ctypes.Structure):
    _fields_ = [
        ("law", ctypes.c_int), ("n", ctypes.c_int), ("n_patches", ctypes.c_int),
        ("est_filter", _double_p), ("est_gain", _double_p), ("est_phi", _double_p),
        ("est_gamma", _double_p), ("est_predicted", _double_p), ("est_current", _double_p),
        ("est_started", _int_p),
        ("force_to_voltage", _double_p), ("actuator", _double_p), ("v_limit", ctypes.c_double),
        ("slew_rate", ctypes.c_double), ("v_previous", _double_p), ("has_previous", _int_p),
        ("v", _double_p), ("u_desired", _double_p), ("u_applied", _double_p),
        ("saturated", _int_p),
        ("n_basis", ctypes.c_int), ("mapping", ctypes.c_int), ("window", ctypes.c_double),
        ("adaptation_sign", ctypes.c_double),
        ("q_eta", _double_p), ("Q_M", ctypes.c_double), ("kappa", ctypes.c_double),
        ("Phi", ctypes.c_double), ("drift", ctypes.c_int),
        ("w_max", ctypes.c_double), ("m_max", ctypes.c_double),
        ("sigma_leak", ctypes.c_double),
        ("w_eta", _double_p), ("w_m", _double_p), ("w_m_start", _double_p),
        ("driver", _double_p), ("regressor", _double_p), ("phi", _double_p),
        ("m_floor", _double_p), ("has_floor", ctypes.c_int),
        ("saturation_adaptation", ctypes.c_int), ("driver_matrix", _double_p),
        ("chi_phi", _double_p), ("chi_gamma", _double_p), ("chi", _double_p),
        ("chi_active", _int_p),
        ("Lambda", ctypes.c_double), ("K_p", ctypes.c_double),
        ("K_d", ctypes.c_double), ("c1", ctypes.c_double), ("c2", ctypes.c_double),
        ("k_ds", _double_p), ("g_v", _double_p), ("PB", _double_p),
        ("ppf_g", ctypes.c_double), ("stiffness", _double_p), ("xi", _double_p),
        ("ppf_q", _double_p), ("ppf_phi", _double_p), ("ppf_gamma", _double_p),
        ("dob_share", ctypes.c_double), ("dob_alpha", ctypes.c_double), ("mass", _double_p),
        ("d_filtered", _double_p), ("dob_d", _double_p),
        ("n_states", ctypes.c_int), ("lin_sensor", ctypes.c_int), ("lin_freeze", ctypes.c_int),
        ("lin_A", _double_p),
        ("lin_B", _double_p), ("lin_C", _double_p), ("lin_D", _double_p), ("lin_z", _double_p),
        ("lin_e", _double_p), ("lin_next", _double_p),
        ("ff_count", ctypes.c_int), ("ff_adapt_time", ctypes.c_double),
        ("ff_omega", _double_p), ("ff_gain_re", _double_p), ("ff_gain_im", _double_p),
        ("ff_w_re", _double_p), ("ff_w_im", _double_p), ("ff_phase", _double_p),
        ("est_flat", ctypes.c_int), ("flat_states", ctypes.c_int),
        ("flat_lowpass", ctypes.c_int), ("flat_observed", ctypes.c_int),
        ("flat_voltage_input", ctypes.c_int),
        ("flat_fa", _double_p), ("flat_fb", _double_p), ("flat_fc", _double_p),
        ("flat_fd", _double_p), ("flat_start_lowpass", _double_p),
        ("flat_start_state", _double_p), ("flat_W", _double_p), ("flat_H", _double_p),
        ("flat_G", _double_p), ("flat_phi", _double_p), ("flat_gamma", _double_p),
        ("flat_pick", _int_p), ("flat_predicted", _double_p), ("flat_corrected", _double_p),
        ("flat_lowpass_state", _double_p), ("flat_work", _double_p),
        ("work", _double_p),
    ]


CONTROLLER_FIELDS = frozenset(name for name, _ in ControllerStruct._fields_)
"""The field names of the kernel's controller structure."""
CONTROLLER_ARRAYS = {name: np.int32 if kind is _int_p else np.float64
                     for name, kind in ControllerStruct._fields_ if kind in (_int_p, _double_p)}
"""The array (pointer) fields of the controller structure and their element types."""

_log = logging.getLogger(__name__)
_loaded: list[ctypes.CDLL | None] = []
_preferred: list[Path] = []


def prefer_library(path: Path) -> None:
    """Look for the kernel in ``path`` first (an FMU's own binary), unless already loaded."""
    if not _loaded and path not in _preferred:
        _preferred.append(path)


def _candidates() -> list[Path]:
    explicit = os.environ.get(ENV_LIBRARY)
    if explicit:
        return [Path(explicit)]
    here = Path(__file__).resolve().parent
    return [*_preferred, *(here / f"_step_kernel{suffix}"
                           for suffix in importlib.machinery.EXTENSION_SUFFIXES)]


def _load() -> ctypes.CDLL | None:
    if os.environ.get(ENV_SELECT, "").lower() == "numpy":
        return None
    for path in _candidates():
        if path.exists() and (path not in _preferred or _exports_kernel(path)):
            try:
                lib = ctypes.CDLL(str(path))
                plate_step, controller_step = lib.sk_plate_step, lib.sk_controller_step
            except (OSError, AttributeError) as exc:
                _log.warning("native step kernel %s unusable (%s); using the numpy reference",
                             path, exc)
                return None
            stale = _layout_mismatch(lib)
            if stale:
                _log.warning("native step kernel %s was built from other sources (%s; rebuild: "
                             "pip install -e .); using the numpy reference", path, stale)
                return None
            plate_step.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double,
                                   ctypes.c_double, ctypes.c_void_p, ctypes.c_double]
            plate_step.restype = ctypes.c_int
            controller_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                                        ctypes.c_void_p]
            controller_step.restype = ctypes.c_int
            return lib
    _log.warning("native step kernel not built (no C compiler at install?); using the numpy "
                 "reference")
    return None


HEADER = Path(__file__).resolve().parent / "native" / "step_kernel.h"


def header_digest(path: Path = HEADER) -> str:
    """The first 16 hex digits of the SHA-256 of the kernel's header (what setup.py compiles in);
    '' where the header is not shipped.
    """
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    except OSError:
        return ""


def _layout_mismatch(lib: ctypes.CDLL) -> str:
    """'' when the library was built from the header declared here, else what differs: the
    header's digest where both sides know it, and the structures' sizes always.
    """
    try:
        size, digest = lib.sk_struct_size, lib.sk_header_digest
    except AttributeError as missing:
        return f"it has no {str(missing).rsplit(' ', 1)[-1].strip(chr(39))}"
    size.argtypes, size.restype = [ctypes.c_int], ctypes.c_long
    digest.argtypes, digest.restype = [], ctypes.c_char_p
    differ = [f"{name} is {size(which)} bytes there, {ctypes.sizeof(struct)} here"
              for which, (name, struct) in enumerate((("sk_plate", PlateStruct),
                                                      ("sk_controller", ControllerStruct)))
              if size(which) != ctypes.sizeof(struct)]
    built, shipped = (digest() or b"").decode(), header_digest()
    if built and shipped and built != shipped:
        differ.insert(0, f"its step_kernel.h digest is {built}, the installed one {shipped}")
    return "; ".join(differ)


def _exports_kernel(path: Path) -> bool:
    """Whether a binary has the kernel (an FMU binary without it: the Windows one, say)."""
    try:
        return hasattr(ctypes.CDLL(str(path)), "sk_plate_step")
    except OSError:
        return False


def library() -> ctypes.CDLL | None:
    """The kernel library, loaded once; None selects the numpy reference."""
    if not _loaded:
        _loaded.append(_load())
    return _loaded[0]


def available() -> bool:
    return library() is not None


def pointer(array: np.ndarray, kind: Any = ctypes.c_double) -> Any:
    """A ctypes pointer to a C-contiguous array (kept alive by the caller)."""
    if not array.flags.c_contiguous:
        raise ValueError("kernel arrays must be C-contiguous")
    return ctypes.cast(array.ctypes.data, ctypes.POINTER(kind))


def doubles(values: Any) -> np.ndarray:
    """A fresh C-contiguous float64 copy."""
    return np.array(values, dtype=np.float64, order="C", copy=True)


class Bound:
    """A ctypes structure plus the arrays it points to (kept alive here)."""

    def __init__(self, struct: ctypes.Structure) -> None:
        self.struct = struct
        self.arrays: dict[str, np.ndarray] = {}
        self.address = ctypes.addressof(struct)

    def set_array(self, name: str, array: np.ndarray) -> np.ndarray:
        """Point field ``name`` at ``array`` (float64 or int32, C-contiguous)."""
        kind = ctypes.c_int if array.dtype == np.int32 else ctypes.c_double
        if array.dtype not in (np.float64, np.int32):
            raise TypeError(f"kernel field {name}: unsupported dtype {array.dtype}")
        self.arrays[name] = array
        setattr(self.struct, name, pointer(array, kind))
        return array
