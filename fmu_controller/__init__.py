"""Vibration controllers for the smart plate: estimator, FAT laws and baselines (pure Python).

``make_controller(name, plate_params, **gains)`` builds one of the laws registered in
``registry.CONTROLLERS`` (``sorted(CONTROLLERS)`` lists their names);
``run_closed_loop`` runs it against the pure plate model. Every law is registered once
(``registry.CONTROLLERS``); the FMU glue in ``controller_fmu.py`` and the build derive the
controller FMUs from that registry.
"""

from .closed_loop import ClosedLoopResult, run_closed_loop
from .laws import CommonGains, ModalController, make_controller, parameter
from .registry import CONTROLLERS, register_law

__all__ = ["CONTROLLERS", "ClosedLoopResult", "CommonGains", "ModalController", "make_controller",
           "parameter", "register_law", "run_closed_loop"]
