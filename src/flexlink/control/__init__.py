"""Controllers: the Controller protocol, velocity-form MPC with a dense QP, ZOH discretisation,
closed-loop poles."""

from flexlink.control.analysis import ClosedLoopPoles, closed_loop_matrix, closed_loop_poles
from flexlink.control.discretize import zoh_discretize
from flexlink.control.mpc import MPC, MPCStepInfo, augment_velocity_form, prediction_matrices
from flexlink.control.protocol import Controller
from flexlink.control.qp import QP_SOLVERS, DenseQP, QPResult
from flexlink.control.settings import PAPER_OUTPUT_WEIGHTS, TERMINAL_OPTIONS, MPCSettings

__all__ = [
    "MPC",
    "PAPER_OUTPUT_WEIGHTS",
    "QP_SOLVERS",
    "TERMINAL_OPTIONS",
    "ClosedLoopPoles",
    "Controller",
    "DenseQP",
    "MPCSettings",
    "MPCStepInfo",
    "QPResult",
    "augment_velocity_form",
    "closed_loop_matrix",
    "closed_loop_poles",
    "prediction_matrices",
    "zoh_discretize",
]
