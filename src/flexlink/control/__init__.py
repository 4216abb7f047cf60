"""Controllers: the Controller protocol, velocity-form MPC with a dense QP, ZOH discretisation."""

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
    "Controller",
    "DenseQP",
    "MPCSettings",
    "MPCStepInfo",
    "QPResult",
    "augment_velocity_form",
    "prediction_matrices",
    "zoh_discretize",
]
