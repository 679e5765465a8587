"""Nonlinear smart thin plate: von Karman Galerkin modal model with collocated piezo patches.

Pure numpy/scipy, no FMI imports: ``PlateParams`` holds the parameters, ``PlateModel`` the
matrices, forces, outputs and the zero-order-hold integrator. The FMU glue lives elsewhere.
"""

from .model import PlateModel, PlateStepError
from .params import EPS0, PlateParams

__all__ = ["EPS0", "PlateModel", "PlateParams", "PlateStepError"]
